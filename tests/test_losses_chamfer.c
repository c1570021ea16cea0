/* Exact nearest neighbours (k-d tree vs brute force on hard sets), Chamfer distance against
 * torch.cdist fixtures for every option, float64 gradchecks, errors, Hausdorff. */
#include "testutil.h"
#include "losses/losses.h"

#define FIX "tests/fixtures/losses/"

static void check_knn(hg_arena *scratch, const double *p, int64_t n, const double *q, int64_t m) {
    int64_t *i1 = malloc(sizeof(int64_t) * (size_t)m), *i2 = malloc(sizeof(int64_t) * (size_t)m);
    double *d1 = malloc(sizeof(double) * (size_t)m), *d2 = malloc(sizeof(double) * (size_t)m);
    OK_INT(hg_nearest(scratch, p, n, q, m, i1, d1));
    hg_nearest_brute(p, n, q, m, i2, d2);
    for (int64_t j = 0; j < m; j++) {
        if (i1[j] != i2[j] || d1[j] != d2[j])
            fail_msg("query %lld: tree %lld (%.17g), brute %lld (%.17g)", (long long)j, (long long)i1[j], d1[j], (long long)i2[j], d2[j]);
    }
    /* both directions at once: q's nearest in p must be the same, and p's nearest in q brute force */
    int64_t *i3 = malloc(sizeof(int64_t) * (size_t)n), *i4 = malloc(sizeof(int64_t) * (size_t)n);
    double *d3 = malloc(sizeof(double) * (size_t)n), *d4 = malloc(sizeof(double) * (size_t)n);
    OK_INT(hg_nearest2(scratch, q, m, p, n, i1, d1, i3, d3));
    hg_nearest_brute(q, m, p, n, i4, d4);
    for (int64_t j = 0; j < m; j++)
        if (i1[j] != i2[j] || d1[j] != d2[j]) fail_msg("nearest2 a->b query %lld differs", (long long)j);
    for (int64_t j = 0; j < n; j++)
        if (i3[j] != i4[j] || d3[j] != d4[j]) fail_msg("nearest2 b->a query %lld: %lld vs %lld", (long long)j, (long long)i3[j], (long long)i4[j]);
    free(i1); free(i2); free(d1); free(d2); free(i3); free(i4); free(d3); free(d4);
}

static void test_knn_exact(void **state) {
    hg_arena *s = OK_PTR(hg_arena_new("scratch", 1 << 26));
    hg_rng r; hg_rng_seed(&r, 1);
    enum { N = 3000, M = 2000 };
    double *p = malloc(sizeof(double) * 3 * N), *q = malloc(sizeof(double) * 3 * M);
    /* random */
    for (int i = 0; i < 3 * N; i++) p[i] = hg_rng_uniform(&r);
    for (int i = 0; i < 3 * M; i++) q[i] = hg_rng_uniform(&r) * 1.4 - 0.2;
    check_knn(s, p, N, q, M);
    /* duplicates: every point four times, queries on the points (distance 0, ties) */
    for (int i = 0; i < N; i++)
        for (int d = 0; d < 3; d++) p[3 * i + d] = p[3 * (i % (N / 4)) + d];
    for (int j = 0; j < M; j++)
        for (int d = 0; d < 3; d++) q[3 * j + d] = p[3 * (j % N) + d];
    check_knn(s, p, N, q, M);
    /* coplanar integer grid: many exactly equal distances */
    for (int i = 0; i < N; i++) { p[3 * i] = i % 60; p[3 * i + 1] = i / 60; p[3 * i + 2] = 0; }
    for (int j = 0; j < M; j++) { q[3 * j] = (j % 50) + 0.5; q[3 * j + 1] = (j / 50) + 0.5; q[3 * j + 2] = (j % 3) - 1; }
    check_knn(s, p, N, q, M);
    /* all points identical */
    for (int i = 0; i < 3 * N; i++) p[i] = 0.25;
    check_knn(s, p, N, q, 100);
    /* one point */
    check_knn(s, q, 1, p, 50);
    /* points far apart: clusters at +-1e6, queries everywhere */
    for (int i = 0; i < N; i++)
        for (int d = 0; d < 3; d++) p[3 * i + d] = (i % 2 ? 1e6 : -1e6) + hg_rng_normal(&r);
    for (int j = 0; j < M; j++)
        for (int d = 0; d < 3; d++) q[3 * j + d] = hg_rng_normal(&r) * 1e6;
    check_knn(s, p, N, q, M);
    /* a line */
    for (int i = 0; i < N; i++) { p[3 * i] = hg_rng_uniform(&r); p[3 * i + 1] = p[3 * i + 2] = 1; }
    check_knn(s, p, N, q, M);
    /* errors */
    assert_int_equal(hg_nearest(s, p, 0, q, 1, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "empty"));
    p[5] = NAN;
    assert_int_equal(hg_nearest(s, p, N, q, 1, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "point 1"));
    assert_int_equal(s->used, 0);  /* scratch released on every path */
    free(p); free(q);
    hg_arena_free(s);
}

typedef struct cfg { const char *name; hg_chamfer_opts o; } cfg;
static const cfg configs[] = {
    {"sq_mean_mean", {0}},
    {"eu_mean_mean", {.euclidean = true}},
    {"sq_sum_sum", {.point_reduction = HG_REDUCE_SUM, .batch_reduction = HG_REDUCE_SUM}},
    {"sq_mean_none", {.batch_reduction = HG_REDUCE_NONE}},
    {"sq_mean_mean_single", {.single_directional = true}},
};

static void test_chamfer_torch_parity(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    char path[256];
    for (size_t k = 0; k < sizeof configs / sizeof configs[0]; k++)
        for (int dt = 0; dt < 2; dt++) {
            hg_dtype t = dt ? HG_F32 : HG_F64;
            double rt = dt ? 1e-4 : 1e-12, at = dt ? 1e-6 : 1e-14;
            hg_tensor *x = load_npy(a, FIX "chamfer_x.npy", t), *y = load_npy(a, FIX "chamfer_y.npy", t);
            OK_INT(hg_tensor_requires_grad(a, x));
            OK_INT(hg_tensor_requires_grad(a, y));
            snprintf(path, sizeof path, FIX "chamfer_%s_loss.npy", configs[k].name);
            hg_tensor *want = load_npy(a, path, HG_F64);
            hg_tensor *L = OK_PTR(hg_chamfer(c, x, y, &configs[k].o));
            assert_close(L, want, rt, at);
            /* the fixture's seed is 1, 2, ... over the output elements */
            hg_tensor *seed = hg_tensor_new(a, t, L->ndim, L->shape);
            for (int64_t i = 0; i < seed->numel; i++) hg_tensor_set(seed, i, (double)(i + 1));
            OK_INT(hg_backward_with(c, L, seed));
            snprintf(path, sizeof path, FIX "chamfer_%s_gx.npy", configs[k].name);
            assert_close(x->grad, load_npy(a, path, HG_F64), rt, at);
            snprintf(path, sizeof path, FIX "chamfer_%s_gy.npy", configs[k].name);
            assert_close(y->grad, load_npy(a, path, HG_F64), rt, at);
            hg_ctx_reset(c);
        }
    hg_ctx_free(c);
    hg_arena_free(a);
}

static hg_tensor *f_chamfer(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_chamfer(c, in[0], in[1], user); }

static void test_chamfer_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 2);
    hg_tensor *in[2] = {rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 9, 3), -1, 1), rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 13, 3), -1, 1)};
    hg_gc_opts o = {.kink = 1e-3};
    for (size_t k = 0; k < sizeof configs / sizeof configs[0]; k++) {
        hg_chamfer_opts co = configs[k].o;
        GRADCHECK(f_chamfer, 2, in, &co, &o);
    }
    /* unbatched (P, 3) clouds, euclidean sums */
    hg_tensor *u[2] = {rand_tensor(a, &r, HG_F64, HG_SHAPE(7, 3), -1, 1), rand_tensor(a, &r, HG_F64, HG_SHAPE(5, 3), -1, 1)};
    hg_chamfer_opts eu = {.euclidean = true, .point_reduction = HG_REDUCE_SUM};
    GRADCHECK(f_chamfer, 2, u, &eu, &o);
    hg_arena_free(a);
}

static void test_chamfer_indices_and_errors(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    const double xs[6] = {0, 0, 0, 10, 0, 0}, ys[9] = {9, 0, 0, 1, 0, 0, 0, 2, 0};
    hg_tensor *x = hg_tensor_from(a, HG_F64, HG_SHAPE(2, 3), xs), *y = hg_tensor_from(a, HG_F64, HG_SHAPE(3, 3), ys);
    int64_t nx[2], ny[3];
    hg_chamfer_opts o = {.nn_x = nx, .nn_y = ny};
    hg_tensor *L = OK_PTR(hg_chamfer(c, x, y, &o));
    assert_int_equal(nx[0], 1); assert_int_equal(nx[1], 0);
    assert_int_equal(ny[0], 1); assert_int_equal(ny[1], 0); assert_int_equal(ny[2], 0);
    assert_near(hg_tensor_item(L), (1 + 1) / 2.0 + (1 + 1 + 4) / 3.0, 1e-15);
    /* identical clouds: 0, and a zero gradient even for the euclidean distance */
    OK_INT(hg_tensor_requires_grad(a, x));
    hg_chamfer_opts eu = {.euclidean = true};
    L = OK_PTR(hg_chamfer(c, x, x, &eu));
    assert_near(hg_tensor_item(L), 0, 0);
    OK_INT(hg_backward(c, L));
    for (int i = 0; i < 6; i++) assert_near(hg_tensor_get(x->grad, i), 0, 0);
    /* errors: empty cloud, NaN, shape, dtype, batch */
    hg_tensor *empty = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(0, 3)));
    assert_null(hg_chamfer(c, empty, y, NULL));
    assert_non_null(strstr(hg_error(), "empty"));
    hg_tensor *nan = hg_tensor_copy(a, y);
    hg_tensor_set(nan, 4, NAN);
    assert_null(hg_chamfer(c, x, nan, NULL));
    assert_non_null(strstr(hg_error(), "non-finite"));
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(4, 2)));
    assert_null(hg_chamfer(c, x, bad, NULL));
    assert_non_null(strstr(hg_error(), "(N, P, 3)"));
    hg_tensor *f32 = OK_PTR(hg_tensor_zeros(a, HG_F32, HG_SHAPE(3, 3)));
    assert_null(hg_chamfer(c, x, f32, NULL));
    assert_non_null(strstr(hg_error(), "float32"));
    hg_tensor *b2 = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(2, 3, 3))), *b3 = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(3, 3, 3)));
    assert_null(hg_chamfer(c, b2, b3, NULL));
    assert_non_null(strstr(hg_error(), "clouds"));
    hg_chamfer_opts badred = {.point_reduction = HG_REDUCE_NONE};
    assert_null(hg_chamfer(c, x, y, &badred));
    assert_null(hg_chamfer(c, NULL, y, NULL));
    assert_int_equal(c->scratch->used, 0);
    hg_ctx_free(c);
    hg_arena_free(a);
}

static void test_hausdorff(void **state) {
    hg_arena *s = OK_PTR(hg_arena_new("scratch", 1 << 22));
    const double A[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0}, B[6] = {0, 0, 0, 0, 0, 5};
    double ab, ba;
    OK_INT(hg_hausdorff(s, A, 3, B, 2, &ab, &ba));
    assert_near(ab, 1, 1e-15);   /* (1,0,0) and (0,1,0) are 1 from the origin */
    assert_near(ba, 5, 1e-15);   /* (0,0,5) is 5 from the origin */
    assert_int_equal(hg_hausdorff(s, A, 0, B, 2, &ab, &ba), -1);
    assert_non_null(strstr(hg_error(), "empty"));
    hg_arena_free(s);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_knn_exact),
        cmocka_unit_test(test_chamfer_torch_parity),
        cmocka_unit_test(test_chamfer_gradcheck),
        cmocka_unit_test(test_chamfer_indices_and_errors),
        cmocka_unit_test(test_hausdorff),
    };
    return cmocka_run_group_tests_name("losses_chamfer", tests, NULL, NULL);
}
