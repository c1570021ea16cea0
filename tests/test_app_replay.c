/* Replays the fuzz corpora and the crashers found by the fuzzers (every file under tests/fuzz/<reader>/),
 * without libFuzzer: every file goes through the same harness code as `make fuzz`
 * (tests/fuzz/fuzz_<reader>.c), which aborts on a reader failing without a message or
 * breaking its contract; under `make SAN=1 test` ASan/UBSan check every input too. */
#include "testutil.h"
#include "test_sys.h"
#include <dirent.h>
#define FUZZ_NO_MAIN
#include "tests/fuzz/fuzz_inp.c"
#include "tests/fuzz/fuzz_vtk.c"
#include "tests/fuzz/fuzz_vtu.c"
#include "tests/fuzz/fuzz_nifti.c"
#include "tests/fuzz/fuzz_safetensors.c"
#include "tests/fuzz/fuzz_checkpoint.c"
#include "tests/fuzz/fuzz_config.c"
#include "tests/fuzz/fuzz_landmarks.c"
#include "tests/fuzz/fuzz_manifest.c"
#include "tests/fuzz/fuzz_cli.c"

typedef int (*harness)(const uint8_t *, size_t);

/* Feed every regular file of tests/fuzz/<reader>/ to the harness; returns how many. */
static int replay(const char *reader, harness h) {
    char dir[256];
    snprintf(dir, sizeof dir, "tests/fuzz/%s", reader);
    DIR *d = opendir(dir);
    if (!d) fail_msg("no corpus directory %s", dir);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        if (e->d_name[0] == '.') continue;
        char p[600];
        snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
        struct stat st;
        if (stat(p, &st) || !S_ISREG(st.st_mode)) continue;
        size_t size = 0;
        uint8_t *b = (uint8_t *)test_slurp(p, &size);
        if (!b) fail_msg("cannot read %s", p);
        h(b, size);
        free(b);
        n++;
    }
    closedir(d);
    return n;
}

#define REPLAY(reader, min_files)                                                         \
    static void test_replay_##reader(void **state) {                                      \
        int n = replay(#reader, fuzz_##reader##_input);                                   \
        if (n < (min_files)) fail_msg("corpus %s has %d files, expected %d or more", #reader, n, min_files); \
        print_message("  %s: %d inputs replayed\n", #reader, n);                          \
    }
REPLAY(inp, 3)
REPLAY(vtk, 3)
REPLAY(vtu, 3)
REPLAY(nifti, 3)
REPLAY(safetensors, 2)
REPLAY(checkpoint, 2)
REPLAY(config, 2)
REPLAY(landmarks, 1)
REPLAY(manifest, 2)
REPLAY(cli, 9)

static int cleanup(void **state) {
    /* the manifest harness's scratch case directory, the command-line harness's folder */
    const char *dirs[] = {fuzz_dir, fuzz_cli_dir};
    for (int k = 0; k < 2; k++)
        if (dirs[k][0]) {
            if (test_rm_rf(dirs[k])) return -1;
        }
    return 0;
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_replay_inp),        cmocka_unit_test(test_replay_vtk),
        cmocka_unit_test(test_replay_vtu),        cmocka_unit_test(test_replay_nifti),
        cmocka_unit_test(test_replay_safetensors), cmocka_unit_test(test_replay_checkpoint),
        cmocka_unit_test(test_replay_config),     cmocka_unit_test(test_replay_landmarks),
        cmocka_unit_test(test_replay_manifest),   cmocka_unit_test(test_replay_cli),
    };
    return cmocka_run_group_tests(tests, NULL, cleanup);
}
