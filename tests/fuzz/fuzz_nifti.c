/* libFuzzer harness: NIfTI-1 reader (hg_volume_read_nifti, through libniftiio), .nii files. */
#include "tests/fuzz/fuzz_common.h"
#include "mesh/image/volume.h"

int fuzz_nifti_input(const uint8_t *data, size_t size) {
    const char *path = fuzz_scratch(".nii");
    if (fuzz_write(path, data, size)) return 0;
    hg_clear_error();
    hg_volume *v = hg_volume_read_nifti(path);
    fuzz_check_message(!v);
    hg_volume_free(v);
    unlink(path);
    return 0;
}

#ifndef FUZZ_NO_MAIN
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return fuzz_nifti_input(data, size); }
#endif
