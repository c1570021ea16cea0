/* Helpers shared by the tests/test_mesh_*.c binaries: temporary files and error messages
 * (a structured hex grid is hg_mesh_box, mesh/model.h). Header-only, included after
 * testutil.h. */
#ifndef HG_TEST_MESH_UTIL_H
#define HG_TEST_MESH_UTIL_H
#include <unistd.h>
#include "mesh/mesh.h"
#include "mesh/model.h"

/* A path under /tmp unique to this process: /tmp/hg_mesh_<pid>_<name>. */
static inline const char *tmp_path(const char *name) {
    static char buf[8][256];
    static int k = 0;
    char *p = buf[k++ % 8];
    snprintf(p, 256, "/tmp/hg_mesh_%d_%s", (int)getpid(), name);
    return p;
}

static inline const char *write_text(const char *name, const char *text) {
    const char *p = tmp_path(name);
    FILE *f = fopen(p, "w");
    if (!f) fail_msg("cannot write %s", p);
    fputs(text, f);
    fclose(f);
    return p;
}

static inline bool file_exists(const char *p) { return access(p, F_OK) == 0; }

/* Error message must contain every one of the given fragments. */
static inline void assert_error_has(const char *a, const char *b) {
    const char *e = hg_error();
    if (!strstr(e, a) || (b && !strstr(e, b)))
        fail_msg("error '%s' should mention '%s'%s%s", e, a, b ? " and " : "", b ? b : "");
}

#endif
