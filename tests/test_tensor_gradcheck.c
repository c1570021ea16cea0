/* hg_gradcheck's diagnostics: a non-deterministic function is refused with an error that says
 * so, and a check that skips most coordinates warns on stderr. */
#include "testutil.h"
#include <unistd.h>

/* sum(x^2) + noise: the noise a fresh random draw on each call (the mistake of a loss that
 * samples points with a generator that keeps running), or the same draw on every call. */
typedef struct noisy { hg_rng rng; bool reseed; double amplitude; } noisy;

static hg_tensor *f_noisy(hg_ctx *c, hg_tensor *const *in, void *user) {
    noisy *n = user;
    if (n->reseed) hg_rng_seed(&n->rng, 7);
    hg_tensor *s = hg_sum(c, hg_mul(c, in[0], in[0]));
    return hg_add_scalar(c, s, n->amplitude * hg_rng_uniform(&n->rng));
}

static void test_nondeterministic_refused(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_tensor *x = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(4), (double[]){0.5, -1, 2, 0.25}));
    noisy n = {.amplitude = 1e-3};
    hg_rng_seed(&n.rng, 1);
    hg_gc_opts o = {.kink = 1e-2};
    hg_gc_result res;
    /* without the check the kink test skips every coordinate and the check "passes" */
    assert_int_equal(hg_gradcheck(f_noisy, 1, &x, &n, &o, &res), -1);
    assert_non_null(strstr(hg_error(), "not deterministic"));
    assert_int_equal(res.checked, 0);
    /* also without the kink test (where it would fail on noise, naming no cause) */
    assert_int_equal(hg_gradcheck(f_noisy, 1, &x, &n, NULL, &res), -1);
    assert_non_null(strstr(hg_error(), "not deterministic"));
    /* the same noise on every call is a constant: checked and passing */
    n.reseed = true;
    assert_int_equal(hg_gradcheck(f_noisy, 1, &x, &n, &o, &res), 0);
    assert_int_equal(res.checked, 4);
    /* noise at rounding level (1e-17 relative) is not non-determinism */
    n.reseed = false;
    n.amplitude = 1e-16;
    assert_int_equal(hg_gradcheck(f_noisy, 1, &x, &n, NULL, &res), 0);
    hg_arena_free(a);
}

/* Run hg_gradcheck with stderr captured into buf. */
static int gradcheck_capturing(hg_gc_fn f, hg_tensor *x, const hg_gc_opts *o, hg_gc_result *res,
                               char *buf, size_t n) {
    char path[64];
    snprintf(path, sizeof path, "/tmp/hg_gradcheck_%d.err", (int)getpid());
    FILE *cap = fopen(path, "w+");
    if (!cap) fail_msg("cannot open %s", path);
    fflush(stderr);
    int saved = dup(2);
    dup2(fileno(cap), 2);
    int s = hg_gradcheck(f, 1, &x, NULL, o, res);
    fflush(stderr);
    dup2(saved, 2);
    close(saved);
    rewind(cap);
    size_t got = fread(buf, 1, n - 1, cap);
    buf[got] = 0;
    fclose(cap);
    remove(path);
    return s;
}

/* |x| elementwise, built from the engine's ops (a kink at 0) */
static hg_tensor *f_abs(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_abs(c, in[0]); }

static void test_mostly_skipped_warns(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    char err[512];
    hg_gc_opts o = {.kink = 1e-3};
    hg_gc_result res;
    /* 3 of 4 coordinates at the kink: skipped, and said so */
    hg_tensor *x = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(4), (double[]){0, 0, 1.5, 0}));
    assert_int_equal(gradcheck_capturing(f_abs, x, &o, &res, err, sizeof err), 0);
    assert_int_equal(res.skipped, 3);
    assert_int_equal(res.checked, 1);
    if (!strstr(err, "hexgrad: warning: gradcheck skipped 3 of 4 coordinates"))
        fail_msg("stderr was '%s'", err);
    assert_non_null(strstr(err, "kinks"));
    /* 1 of 4: no warning */
    x = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(4), (double[]){0, -2, 1.5, 3}));
    assert_int_equal(gradcheck_capturing(f_abs, x, &o, &res, err, sizeof err), 0);
    assert_int_equal(res.skipped, 1);
    assert_string_equal(err, "");
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_nondeterministic_refused),
        cmocka_unit_test(test_mostly_skipped_warns),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
