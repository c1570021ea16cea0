/* libFuzzer harness: legacy VTK reader (hg_mesh_read_vtk). */
#include "tests/fuzz/fuzz_common.h"
#include "mesh/io.h"

int fuzz_vtk_input(const uint8_t *data, size_t size) {
    const char *path = fuzz_scratch(".vtk");
    if (fuzz_write(path, data, size)) return 0;
    hg_clear_error();
    hg_mesh *m = hg_mesh_read_vtk(path);
    fuzz_check_message(!m);
    hg_mesh_free(m);
    unlink(path);
    return 0;
}

#ifndef FUZZ_NO_MAIN
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return fuzz_vtk_input(data, size); }
#endif
