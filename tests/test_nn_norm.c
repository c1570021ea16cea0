/* nn/norm.c: instance_norm3d, dropout3d, upsample_nearest3d. Float64 gradchecks, PyTorch
 * fixtures (tests/fixtures/nn_layers.py) in float32, dropout's train/eval behaviour, mask
 * reproducibility and scaling rule, error cases. */
#include "testutil.h"
#include "nn/nn.h"

#define FIX "tests/fixtures/nn_layers/"

static hg_tensor *fixture(hg_arena *a, const char *name) {
    char path[256];
    snprintf(path, sizeof path, FIX "%s.npy", name);
    return load_npy(a, path, HG_F32);
}

/* ---- instance_norm3d ---------------------------------------------------------------------- */

typedef struct inorm_case { bool gamma, beta; double eps; } inorm_case;

static hg_tensor *f_inorm(hg_ctx *c, hg_tensor *const *in, void *user) {
    const inorm_case *k = user;
    int i = 1;
    hg_tensor *g = k->gamma ? in[i++] : NULL;
    hg_tensor *b = k->beta ? in[i++] : NULL;
    return hg_instance_norm3d(c, in[0], g, b, k->eps);
}

static void test_inorm_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 21);
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 3, 2, 3, 4), -2, 3);
    hg_tensor *g = rand_tensor(a, &r, HG_F64, HG_SHAPE(3), 0.5, 1.5);
    hg_tensor *b = rand_tensor(a, &r, HG_F64, HG_SHAPE(3), -1, 1);
    inorm_case cases[4] = {{true, true, 1e-5}, {false, false, 1e-5}, {true, false, 1e-3}, {false, true, 0.1}};
    for (int k = 0; k < 4; k++) {
        hg_tensor *in[3] = {x};
        int n = 1;
        if (cases[k].gamma) in[n++] = g;
        if (cases[k].beta) in[n++] = b;
        hg_gc_opts o = {.eps = 1e-6, .atol = 1e-8, .rtol = 1e-6};
        GRADCHECK(f_inorm, n, in, &cases[k], &o);
    }
    hg_arena_free(a);
}

/* Normalized per (n, c): mean 0 and biased variance var / (var + eps). */
static void test_inorm_statistics(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 22);
    hg_tensor *x = rand_tensor(c->step, &r, HG_F32, HG_SHAPE(1, 2, 8, 8, 8), 100, 104); /* big offset */
    hg_tensor *y = OK_PTR(hg_instance_norm3d(c, x, NULL, NULL, 1e-5));
    for (int ch = 0; ch < 2; ch++) {
        double s = 0, ss = 0;
        for (int64_t i = 0; i < 512; i++) { double v = hg_tensor_get(y, ch * 512 + i); s += v; ss += v * v; }
        assert_near(s / 512, 0, 1e-5);
        assert_near(ss / 512, 1, 1e-4); /* var of U(100,104) is 4/3 >> eps */
    }
    hg_ctx_free(c);
}

static void test_inorm_pytorch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_arena *a = c->step;
    hg_tensor *x = fixture(a, "inorm_x"), *g = fixture(a, "inorm_gamma"), *b = fixture(a, "inorm_beta");
    hg_tensor *gy = fixture(a, "inorm_gy");
    OK_INT(hg_tensor_requires_grad(a, x));
    OK_INT(hg_tensor_requires_grad(a, g));
    OK_INT(hg_tensor_requires_grad(a, b));
    hg_tensor *y = OK_PTR(hg_instance_norm3d(c, x, g, b, 1e-5));
    assert_close(y, fixture(a, "inorm_y"), 1e-4, 1e-5);
    OK_INT(hg_backward_with(c, y, gy));
    assert_close(x->grad, fixture(a, "inorm_gx"), 1e-4, 1e-5);
    assert_close(g->grad, fixture(a, "inorm_ggamma"), 1e-4, 1e-5);
    assert_close(b->grad, fixture(a, "inorm_gbeta"), 1e-4, 1e-5);
    hg_tensor_zero_grad(x);
    hg_tensor *y2 = OK_PTR(hg_instance_norm3d(c, x, NULL, NULL, 1e-5));
    assert_close(y2, fixture(a, "inorm_plain_y"), 1e-4, 1e-5);
    OK_INT(hg_backward_with(c, y2, gy));
    assert_close(x->grad, fixture(a, "inorm_plain_gx"), 1e-4, 1e-5);
    hg_ctx_free(c);
}

static void test_inorm_errors(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *x = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 3, 2, 2, 2)));
    hg_tensor *x4 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(3, 2, 2, 2)));
    hg_tensor *g2 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2)));
    hg_tensor *g64 = OK_PTR(hg_tensor_zeros(c->step, HG_F64, HG_SHAPE(3)));
    assert_null(hg_instance_norm3d(c, x4, NULL, NULL, 1e-5));
    assert_non_null(strstr(hg_error(), "(N,C,D,H,W)"));
    assert_null(hg_instance_norm3d(c, x, g2, NULL, 1e-5));
    assert_non_null(strstr(hg_error(), "gamma must have shape (3)"));
    assert_null(hg_instance_norm3d(c, x, NULL, g64, 1e-5));
    assert_non_null(strstr(hg_error(), "beta is float64"));
    assert_null(hg_instance_norm3d(c, x, NULL, NULL, -1));
    assert_non_null(strstr(hg_error(), "eps"));
    hg_tensor_set(x, 3, NAN);
    assert_null(hg_instance_norm3d(c, x, NULL, NULL, 1e-5));
    assert_non_null(strstr(hg_error(), "NaN"));
    assert_null(hg_instance_norm3d(c, NULL, NULL, NULL, 1e-5));
    hg_ctx_free(c);
}

/* ---- dropout3d ------------------------------------------------------------------------------ */

/* ---- instance_norm3d + leaky_relu, fused ---------------------------------------------------- */
static hg_tensor *f_inorm_lrelu(hg_ctx *c, hg_tensor *const *in, void *user) {
    return hg_instance_norm_lrelu3d(c, in[0], 1e-5, 0.01);
}
static hg_tensor *f_inorm_then_lrelu(hg_ctx *c, hg_tensor *const *in, void *user) {
    return hg_leaky_relu(c, hg_instance_norm3d(c, in[0], NULL, NULL, 1e-5), 0.01);
}

/* The fused op against the two ops it replaces: the same bits, forward and gradient, in both
 * dtypes (also with volumes large enough for the parallel paths); a float64 gradcheck; and
 * its bad-input errors. */
static void test_inorm_lrelu_is_the_composition(void **state) {
    hg_rng r;
    hg_rng_seed(&r, 71);
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 26));
    for (int dt = 0; dt < 2; dt++)
        for (int big = 0; big < 2; big++) {
            const hg_dtype t = dt ? HG_F32 : HG_F64;
            hg_tensor *x = big ? rand_tensor(a, &r, t, HG_SHAPE(1, 6, 20, 18, 22), -2, 3)
                            : rand_tensor(a, &r, t, HG_SHAPE(2, 3, 4, 3, 5), -2, 3);
            thread_run fused = thread_run_once(f_inorm_lrelu, 1, &x, NULL);
            thread_run both = thread_run_once(f_inorm_then_lrelu, 1, &x, NULL);
            assert_int_equal(fused.n, both.n);
            if (memcmp(fused.bytes, both.bytes, (size_t)fused.n))
                fail_msg("dtype %d, big %d: the fused op differs from instance_norm3d + leaky_relu", dt, big);
            free(fused.bytes);
            free(both.bytes);
        }
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 2, 3, 4, 3), -1, 1);
    hg_gc_opts o = {.eps = 1e-6, .atol = 1e-7, .rtol = 1e-6, .kink = 1e-3};
    GRADCHECK(f_inorm_lrelu, 1, &x, NULL, &o);
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    assert_null(hg_instance_norm_lrelu3d(c, OK_PTR(rand_tensor(a, &r, HG_F32, HG_SHAPE(2, 3, 4), 0, 1)), 1e-5, 0.01));
    assert_non_null(strstr(hg_error(), "instance_norm_lrelu3d"));
    assert_null(hg_instance_norm_lrelu3d(c, x, -1, 0.01));
    assert_null(hg_instance_norm_lrelu3d(c, x, 1e-5, NAN));
    hg_tensor *bad = OK_PTR(hg_tensor_copy(a, x));
    hg_tensor_set(bad, 3, NAN);
    assert_null(hg_instance_norm_lrelu3d(c, bad, 1e-5, 0.01));
    hg_ctx_free(c);
    hg_arena_free(a);
}

static void test_dropout_eval_is_identity(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 31);
    hg_tensor *x = rand_tensor(c->step, &r, HG_F32, HG_SHAPE(2, 3, 2, 2, 2), -1, 1);
    OK_INT(hg_tensor_requires_grad(c->step, x));
    c->training = false;
    hg_rng before = r;
    assert_ptr_equal(hg_dropout3d(c, x, 0.4, &r), x);
    assert_int_equal(c->n_nodes, 0);
    assert_memory_equal(&before, &r, sizeof r); /* no numbers drawn */
    c->training = true;
    assert_ptr_equal(hg_dropout3d(c, x, 0.0, &r), x); /* p = 0: nothing to drop */
    hg_ctx_free(c);
}

/* Each (n, c) channel is either all zero or exactly x / (1 - p); about p of them are zero. */
static void test_dropout_train_rule_and_rate(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    c->training = true;
    hg_rng r; hg_rng_seed(&r, 32);
    const int64_t N = 4, C = 250, S = 8;
    hg_tensor *x = rand_tensor(c->step, &r, HG_F32, HG_SHAPE(N, C, 2, 2, 2), 0.5, 1.5);
    hg_tensor *y = OK_PTR(hg_dropout3d(c, x, 0.4, &r));
    const float scale = (float)(1.0 / 0.6);
    int64_t dropped = 0;
    for (int64_t k = 0; k < N * C; k++) {
        bool zero = hg_tensor_get(y, k * S) == 0;
        dropped += zero;
        for (int64_t i = 0; i < S; i++) {
            float xv = (float)hg_tensor_get(x, k * S + i);
            assert_near(hg_tensor_get(y, k * S + i), zero ? 0.0f : xv * scale, 0);
        }
    }
    /* 1000 draws of p = 0.4: mean 400, sd 15.5; 5 sd either side */
    assert_in_range(dropped, 322, 478);
    hg_ctx_free(c);
}

/* The same seed gives the same channels; another seed other channels. */
static void test_dropout_mask_reproducible(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    c->training = true;
    hg_rng r; hg_rng_seed(&r, 33);
    hg_tensor *x = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(2, 32, 1, 2, 2), 0.5, 1.5);
    hg_rng r1, r2, r3;
    hg_rng_seed(&r1, 7); hg_rng_seed(&r2, 7); hg_rng_seed(&r3, 8);
    hg_tensor *y1 = OK_PTR(hg_dropout3d(c, x, 0.5, &r1));
    hg_tensor *y2 = OK_PTR(hg_dropout3d(c, x, 0.5, &r2));
    hg_tensor *y3 = OK_PTR(hg_dropout3d(c, x, 0.5, &r3));
    assert_close(y1, y2, 0, 0);
    assert_memory_equal(&r1, &r2, sizeof r1);
    int64_t differ = 0;
    for (int64_t i = 0; i < x->numel; i += 4) differ += (hg_tensor_get(y1, i) == 0) != (hg_tensor_get(y3, i) == 0);
    assert_true(differ > 0);
    /* p = 1: everything dropped */
    hg_tensor *z = OK_PTR(hg_dropout3d(c, x, 1.0, &r1));
    for (int64_t i = 0; i < z->numel; i++) assert_near(hg_tensor_get(z, i), 0, 0);
    hg_ctx_free(c);
}

/* The backward applies the forward's own mask: the function reseeds its generator, so every
 * gradcheck evaluation draws the same mask. */
static hg_tensor *f_dropout(hg_ctx *c, hg_tensor *const *in, void *user) {
    hg_rng r;
    hg_rng_seed(&r, *(uint64_t *)user);
    bool was = c->training;
    c->training = true;
    hg_tensor *y = hg_dropout3d(c, in[0], 0.3, &r);
    c->training = was;
    return y;
}

static void test_dropout_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_rng r; hg_rng_seed(&r, 34);
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 6, 2, 1, 2), -1, 1);
    uint64_t seed = 5;
    GRADCHECK(f_dropout, 1, &x, &seed, NULL);
    /* and the mask does drop something there, so the check is not of the identity */
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *y = OK_PTR(f_dropout(c, &x, &seed));
    int64_t zeros = 0;
    for (int64_t i = 0; i < y->numel; i++) zeros += hg_tensor_get(y, i) == 0;
    assert_true(zeros > 0 && zeros < y->numel);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* PyTorch's rule: its kept channels are x / (1 - p), the same factor as ours, its dropped
 * channels all zero. */
static void test_dropout_pytorch_scaling(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    c->training = true;
    hg_tensor *x = fixture(c->step, "dropout_x"), *yt = fixture(c->step, "dropout_y");
    hg_rng r; hg_rng_seed(&r, 35);
    hg_tensor *y = OK_PTR(hg_dropout3d(c, x, 0.4, &r));
    const int64_t NC = x->shape[0] * x->shape[1], S = x->numel / NC;
    int kept_both = 0;
    for (int64_t k = 0; k < NC; k++) {
        bool t_kept = hg_tensor_get(yt, k * S) != 0, o_kept = hg_tensor_get(y, k * S) != 0;
        for (int64_t i = 0; i < S; i++) {
            double xv = hg_tensor_get(x, k * S + i);
            if (!t_kept) assert_near(hg_tensor_get(yt, k * S + i), 0, 0);
            if (t_kept && o_kept) assert_near(hg_tensor_get(y, k * S + i), hg_tensor_get(yt, k * S + i), 1e-6 * fabs(xv));
        }
        kept_both += t_kept && o_kept;
    }
    assert_true(kept_both > 0);
    hg_ctx_free(c);
}

static void test_dropout_errors(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    c->training = true;
    hg_rng r; hg_rng_seed(&r, 36);
    hg_tensor *x = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 2, 2, 2, 2)));
    hg_tensor *x3 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 2, 2)));
    assert_null(hg_dropout3d(c, x, 1.5, &r));
    assert_non_null(strstr(hg_error(), "p must be in [0, 1]"));
    assert_null(hg_dropout3d(c, x, NAN, &r));
    assert_null(hg_dropout3d(c, x, 0.5, NULL));
    assert_non_null(strstr(hg_error(), "rng"));
    assert_null(hg_dropout3d(c, x3, 0.5, &r));
    assert_non_null(strstr(hg_error(), "(N,C,D,H,W)"));
    assert_null(hg_dropout3d(c, NULL, 0.5, &r));
    hg_ctx_free(c);
}

/* ---- upsample_nearest3d --------------------------------------------------------------------- */

static hg_tensor *f_upsample(hg_ctx *c, hg_tensor *const *in, void *user) {
    return hg_upsample_nearest3d(c, in[0], *(int *)user);
}

static void test_upsample_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_rng r; hg_rng_seed(&r, 41);
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 2, 2, 3, 2), -1, 1);
    for (int s = 1; s <= 3; s++) GRADCHECK(f_upsample, 1, &x, &s, NULL);
    hg_arena_free(a);
}

static void test_upsample_pytorch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_arena *a = c->step;
    const char *tags[2] = {"up2", "up3"};
    for (int k = 0; k < 2; k++) {
        char name[64];
        snprintf(name, sizeof name, "%s_x", tags[k]);
        hg_tensor *x = fixture(a, name);
        OK_INT(hg_tensor_requires_grad(a, x));
        hg_tensor *y = OK_PTR(hg_upsample_nearest3d(c, x, k + 2));
        snprintf(name, sizeof name, "%s_y", tags[k]);
        hg_tensor *yt = fixture(a, name);
        assert_int_equal(y->shape[2], yt->shape[2]);
        assert_int_equal(y->shape[4], yt->shape[4]);
        assert_close(y, yt, 0, 0);
        snprintf(name, sizeof name, "%s_gy", tags[k]);
        OK_INT(hg_backward_with(c, y, fixture(a, name)));
        snprintf(name, sizeof name, "%s_gx", tags[k]);
        assert_close(x->grad, fixture(a, name), 1e-5, 1e-6);
    }
    hg_ctx_free(c);
}

static void test_upsample_errors(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *x = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 2, 2, 2, 2)));
    hg_tensor *x2 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 2)));
    assert_null(hg_upsample_nearest3d(c, x, 0));
    assert_non_null(strstr(hg_error(), "scale"));
    assert_null(hg_upsample_nearest3d(c, x2, 2));
    assert_non_null(strstr(hg_error(), "(N,C,D,H,W)"));
    assert_null(hg_upsample_nearest3d(c, NULL, 2));
    hg_ctx_free(c);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_inorm_gradcheck),
        cmocka_unit_test(test_inorm_statistics),
        cmocka_unit_test(test_inorm_pytorch),
        cmocka_unit_test(test_inorm_errors),
        cmocka_unit_test(test_inorm_lrelu_is_the_composition),
        cmocka_unit_test(test_dropout_eval_is_identity),
        cmocka_unit_test(test_dropout_train_rule_and_rate),
        cmocka_unit_test(test_dropout_mask_reproducible),
        cmocka_unit_test(test_dropout_gradcheck),
        cmocka_unit_test(test_dropout_pytorch_scaling),
        cmocka_unit_test(test_dropout_errors),
        cmocka_unit_test(test_upsample_gradcheck),
        cmocka_unit_test(test_upsample_pytorch),
        cmocka_unit_test(test_upsample_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
