/* Checkpoints that bin/valve must refuse, naming the file, with one stderr line and exit 1:
 * numeric metadata that is not a count (`step` "abc", "-5", 20 digits; `best_step` beyond
 * `step`; `best_val` NaN; `step` disagreeing with `adam.step`; `adam.step` 99999999999999999999),
 * a NaN weight, a flipped bit (the CRC-32 of the tensor), a key twice in __metadata__; through
 * `train --resume` and `predict --checkpoint`. The run folder is a real tiny run (32^3, U-Net
 * base 2, one step); after each refusal last.safetensors is as it was and no *.tmp is left.
 * The sanitizer build and valgrind run two of the cases (adam.step overflowing, which UBSan caught in
 * hg_adam_step; a flipped bit), the metadata parsers' other cases being the same code. */
#include "testutil.h"
#include "test_sys.h"
#include "nn/checkpoint.h"
#include "test_st_rewrite.h"
#include <sys/stat.h>
#include <sys/wait.h>
#include <fcntl.h>
#include <unistd.h>

static char root[256], data[300], run[300], valve[64];

/* A copy of the run folder with last.safetensors changed by `change` (st_rewrite's arguments,
 * or flip: one bit of the data section). */
typedef struct variant {
    const char *key, *value;   /* metadata to set */
    bool poison, flip, dup_meta;
    const char *expect;        /* in the message */
    bool san;                  /* also in the sanitizer build (each bin/valve-san run takes ~15 s
                                * of CPU: loading the data set and the templates) */
} variant;

static void make_variant(const variant *v, const char *dir) {
    char last[600], src[400];
    test_sh_ok("rm -rf '%s' && cp -r '%s' '%s'", dir, run, dir);
    snprintf(src, sizeof src, "%s/last.safetensors", run);
    snprintf(last, sizeof last, "%s/last.safetensors", dir);
    hg_st_file *f = OK_PTR(hg_st_read(src));
    const char *param = NULL;
    for (int i = 0; i < f->n_tensors && !param; i++)
        if (strncmp(f->tensors[i].name, "adam.", 5)) param = f->tensors[i].name;
    char name[256];
    snprintf(name, sizeof name, "%s", param);
    size_t data_at = (size_t)((const unsigned char *)f->tensors[0].data - f->bytes);
    hg_st_free(f);
    if (v->key || v->poison) st_rewrite(src, last, v->key, v->value, v->poison ? name : NULL, NAN);
    if (v->flip || v->dup_meta) {
        size_t n = 0;
        char *raw = test_slurp(src, &n);
        if (v->flip) raw[data_at + 2] ^= 0x04;
        if (v->dup_meta) { /* a second "format" key, first in __metadata__: header rebuilt */
            uint64_t h;
            memcpy(&h, raw, 8);
            const char *key = "\"__metadata__\":{", *dup = "\"format\":\"x\",";
            char *m = strstr(raw + 8, key);
            assert_true(m && m < raw + 8 + h);
            size_t at = (size_t)(m - raw) + strlen(key), k = strlen(dup);
            char *out = malloc(n + k);
            uint64_t h2 = h + k;
            memcpy(out, &h2, 8);
            memcpy(out + 8, raw + 8, at - 8);
            memcpy(out + at, dup, k);
            memcpy(out + at + k, raw + at, n - at);
            free(raw);
            raw = out;
            n += k;
        }
        FILE *o = fopen(last, "wb");
        fwrite(raw, 1, n, o);
        fclose(o);
        free(raw);
    }
}

static void check_refusal(const char *what, const char **argv, const char *dir, const char *file, const char *expect) {
    char err[400];
    snprintf(err, sizeof err, "%s/stderr", root);
    size_t n0 = 0, n1 = 0;
    char last[400];
    snprintf(last, sizeof last, "%s/last.safetensors", dir);
    char *before = test_slurp(last, &n0);
    int rc = test_run(argv, err);
    size_t ne;
    char *msg = test_slurp(err, &ne);
    int lines = 0;
    for (char *p = msg; *p; p++) lines += *p == '\n';
    char *after = test_slurp(last, &n1);
    bool tmp_left = test_sh("find '%s' -name '*.tmp' | grep -q .", dir) == 0;
    if (rc != 1 || lines != 1 || !strstr(msg, file) || !strstr(msg, expect) || n0 != n1 || memcmp(before, after, n0) ||
        tmp_left || strstr(msg, "runtime error"))
        fail_msg("%s: exit %d, %d lines, tmp left %d, expected \"%s\" naming %s; stderr: %s", what, rc, lines,
                 tmp_left, expect, file, msg);
    free(msg);
    free(before);
    free(after);
}

static void test_refused(void **state) {
    const variant vs[] = {
        {"step", "abc", .expect = "metadata step \"abc\" is not an integer"},
        {"step", "-5", .expect = "metadata step -5 is out of range"},
        {"step", "99999999999999999999", .expect = "out of range"},
        {"step", "2", .expect = "adam.step"},
        {"best_step", "7", .expect = "best_step 7 is out of range"},
        {"best_val", "nan", .expect = "best_val \"nan\" is not a number"},
        {"adam.step", "99999999999999999999", .expect = "adam.step 99999999999999999999 is out of range", .san = true},
        {.poison = true, .expect = "element 0 is nan"},
        {.flip = true, .expect = "fails its checksum", .san = true},
        {.dup_meta = true, .expect = "\"format\" appears twice"},
    };
    char img[400];
    snprintf(img, sizeof img, "%s/case_0000/image.nii.gz", data);
    const char *b = getenv("HG_BUILD_DIR");
    const char *vg = getenv("VALGRIND");
    bool san = (b && strstr(b, "san")) || (vg && !strcmp(vg, "1")); /* the slow builds: a subset */
    for (size_t k = 0; k < sizeof vs / sizeof vs[0]; k++) {
        if (san && !vs[k].san) continue;
        char dir[400], last[420], out[420];
        snprintf(dir, sizeof dir, "%s/run_%zu", root, k);
        snprintf(last, sizeof last, "%s/last.safetensors", dir);
        snprintf(out, sizeof out, "%s/pred_%zu", root, k);
        make_variant(&vs[k], dir);
        const char *train[] = {valve, "train", "--data", data, "--out", dir, "--resume", "--quiet", NULL};
        check_refusal(vs[k].expect, train, dir, last, vs[k].expect);
        /* predict reads the weights (not the training state) */
        if (vs[k].poison || vs[k].flip || vs[k].dup_meta) {
            const char *pred[] = {valve, "predict", "--checkpoint", last, "--out", out, "--no-preview", img, NULL};
            check_refusal(vs[k].expect, pred, dir, last, vs[k].expect);
            struct stat st;
            assert_true(stat(out, &st) != 0 || S_ISDIR(st.st_mode));
        }
    }
}

static int setup(void **state) {
    const char *b = getenv("HG_BUILD_DIR");
    snprintf(valve, sizeof valve, "%s", b && strstr(b, "san") ? "bin/valve-san" : "bin/valve");
    struct stat st;
    if (stat(valve, &st)) { fprintf(stderr, "%s is not built\n", valve); return -1; }
    snprintf(root, sizeof root, "/tmp/hg_test_app_checkpoint_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    snprintf(run, sizeof run, "%s/run", root);
    if (mkdir(root, 0755)) return -1;
    char err[400];
    snprintf(err, sizeof err, "%s/setup.log", root);
    const char *ph[] = {valve, "phantoms", "--out", data, "--n", "2", "--split", "1,1,0", "--size", "32",
                  "--supersample", "1", "--label-cell", "0.5", "--seed", "11", NULL};
    const char *tr[] = {valve, "train", "--data", data, "--out", run, "--image-size", "32", "--base-filters", "2",
                  "--sigma", "4", "--squarings", "3", "--points-wall", "400", "--points-leaflet", "150",
                  "--max-steps", "1", "--checkpoint-every", "1", "--threads", "1", "--quiet", NULL};
    if (test_run(ph, err) || test_run(tr, err)) { fprintf(stderr, "setup failed: see %s\n", err); return -1; }
    return 0;
}

static int teardown(void **state) { return test_rm_rf(root); }

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_refused)};
    return cmocka_run_group_tests(tests, setup, teardown);
}
