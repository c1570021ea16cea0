/* libFuzzer harness: XML VTK reader, .vtu and .vtp (hg_mesh_read_vtu). */
#include "tests/fuzz/fuzz_common.h"
#include "mesh/io.h"

int fuzz_vtu_input(const uint8_t *data, size_t size) {
    const char *path = fuzz_scratch(".vtu");
    if (fuzz_write(path, data, size)) return 0;
    hg_clear_error();
    hg_mesh *m = hg_mesh_read_vtu(path);
    fuzz_check_message(!m);
    hg_mesh_free(m);
    unlink(path);
    return 0;
}

#ifndef FUZZ_NO_MAIN
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return fuzz_vtu_input(data, size); }
#endif
