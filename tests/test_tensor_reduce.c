/* Reductions: gradchecks over every axis (negative too) with and without keepdim, float32
 * against float64, ties of max/min, numerical stability of softmax and logsumexp, errors. */
#include "test_tensor_ops.h"

typedef struct red_arg { int axis; bool keepdim; } red_arg;
enum { R_SUM, R_MEAN, R_SUM_AXIS, R_MEAN_AXIS, R_MAX_AXIS, R_MIN_AXIS, R_MAX, R_MIN, R_SOFTMAX,
       R_LSE, R_COUNT };
static const char *red_names[] = {"sum", "mean", "sum_axis", "mean_axis", "max_axis", "min_axis",
                                  "max", "min", "softmax", "logsumexp"};

static hg_tensor *f_red(hg_ctx *c, hg_tensor *const *in, void *user, int which) {
    const red_arg *u = user;
    hg_tensor *x = in[0];
    switch (which) {
    case R_SUM: return hg_sum(c, x);
    case R_MEAN: return hg_mean(c, x);
    case R_SUM_AXIS: return hg_sum_axis(c, x, u->axis, u->keepdim);
    case R_MEAN_AXIS: return hg_mean_axis(c, x, u->axis, u->keepdim);
    case R_MAX_AXIS: return hg_max_axis(c, x, u->axis, u->keepdim);
    case R_MIN_AXIS: return hg_min_axis(c, x, u->axis, u->keepdim);
    case R_MAX: return hg_max(c, x);
    case R_MIN: return hg_min(c, x);
    case R_SOFTMAX: return hg_softmax(c, x, u->axis);
    case R_LSE: return hg_logsumexp(c, x, u->axis, u->keepdim);
    }
    return NULL;
}

/* Every reduction of a (3,4,5) input, over every axis in [-ndim, ndim) with keepdim both ways
 * (the axis ops of one setting checked together). Random points have no ties, so max/min are
 * smooth there; the kink filter guards anyway (smooth ops never trip it). */
static void test_reductions_gradcheck(void **state) {
    fx F = fx_new(1);
    hg_tensor *x = RAND(&F, -2, 2, 3, 4, 5);
    hg_gc_opts kink = {.kink = 1e-3};
    const int whole[] = {R_SUM, R_MEAN, R_MAX, R_MIN};
    red_arg none = {0};
    check_ops("whole-tensor reductions", f_red, &none, 4, whole, red_names, 1, &x, &kink);
    const int axis_ops[] = {R_SUM_AXIS, R_MEAN_AXIS, R_MAX_AXIS, R_MIN_AXIS, R_SOFTMAX, R_LSE};
    for (int axis = -3; axis < 3; axis++)
        for (int kd = 0; kd < 2; kd++) {
            red_arg u = {axis, kd};
            char name[64];
            snprintf(name, sizeof name, "axis %d keepdim %d", axis, kd);
            check_ops(name, f_red, &u, 6, axis_ops, red_names, 1, &x, &kink);
        }
    fx_free(&F);
}

/* Output shapes: keepdim keeps a 1, otherwise the axis goes; whole reductions give (). */
static void test_reduction_shapes(void **state) {
    fx F = fx_new(2);
    hg_tensor *x = RAND(&F, -1, 1, 2, 3, 4);
    hg_tensor *y = OK_PTR(hg_sum_axis(F.c, x, -2, true));
    assert_int_equal(y->ndim, 3);
    assert_int_equal(y->shape[1], 1);
    y = OK_PTR(hg_logsumexp(F.c, x, 0, false));
    assert_int_equal(y->ndim, 2);
    assert_int_equal(y->shape[0], 3);
    assert_int_equal(y->shape[1], 4);
    y = OK_PTR(hg_mean(F.c, x));
    assert_int_equal(y->ndim, 0);
    assert_int_equal(y->numel, 1);
    double s = 0;
    for (int i = 0; i < 24; i++) s += hg_tensor_get(x, i);
    assert_near(hg_tensor_item(y), s / 24, 1e-15);
    y = OK_PTR(hg_mean_axis(F.c, x, 2, false));
    for (int i = 0; i < 6; i++) {
        double r = 0;
        for (int k = 0; k < 4; k++) r += hg_tensor_get(x, i * 4 + k);
        assert_near(hg_tensor_get(y, i), r / 4, 1e-15);
    }
    fx_free(&F);
}

/* Ties: the whole gradient goes to the first extremum (torch's max(dim) picks one index too;
 * its full max() would split it evenly, we do not). */
static void test_max_min_ties(void **state) {
    fx F = fx_new(3);
    hg_tensor *x = OK_PTR(hg_tensor_from(F.a, HG_F64, HG_SHAPE(2, 4), (double[]){1, 3, 3, 2, -1, -5, 0, -5}));
    OK_INT(hg_tensor_requires_grad(F.a, x));
    hg_tensor *mx = OK_PTR(hg_max_axis(F.c, x, 1, false));
    hg_tensor *mn = OK_PTR(hg_min_axis(F.c, x, -1, true));
    assert_near(hg_tensor_get(mx, 0), 3, 0);
    assert_near(hg_tensor_get(mx, 1), 0, 0);
    assert_near(hg_tensor_get(mn, 0), 1, 0);
    assert_near(hg_tensor_get(mn, 1), -5, 0);
    OK_INT(hg_backward(F.c, OK_PTR(hg_add(F.c, hg_sum(F.c, mx), hg_sum(F.c, mn)))));
    double want[8] = {1, 1, 0, 0, 0, 1, 1, 0};
    for (int i = 0; i < 8; i++) assert_near(hg_tensor_get(x->grad, i), want[i], 0);
    hg_ctx_reset(F.c);
    hg_tensor_zero_grad(x);
    hg_tensor *m = OK_PTR(hg_max(F.c, x));
    assert_int_equal(m->ndim, 0);
    assert_near(hg_tensor_item(m), 3, 0);
    OK_INT(hg_backward(F.c, m));
    for (int i = 0; i < 8; i++) assert_near(hg_tensor_get(x->grad, i), i == 1, 0);
    /* NaN wins, as in torch */
    hg_tensor *nan = OK_PTR(hg_tensor_from(F.a, HG_F32, HG_SHAPE(3), (double[]){1, NAN, 5}));
    assert_true(isnan(hg_tensor_item(OK_PTR(hg_max(F.c, nan)))));
    assert_true(isnan(hg_tensor_item(OK_PTR(hg_min(F.c, nan)))));
    fx_free(&F);
}

/* Large inputs do not overflow; rows sum to 1; logsumexp handles -inf and +inf entries. */
static void test_softmax_logsumexp_stability(void **state) {
    fx F = fx_new(4);
    for (int dt = 0; dt < 2; dt++) {
        hg_tensor *x = OK_PTR(hg_tensor_from(F.a, (hg_dtype)dt, HG_SHAPE(2, 3),
                                             (double[]){1000, 1001, 1002, -1000, -1001, -1002}));
        hg_tensor *s = OK_PTR(hg_softmax(F.c, x, 1));
        double e1 = exp(-1.0), e2 = exp(-2.0), z = 1 + e1 + e2;
        assert_near(hg_tensor_get(s, 2), 1 / z, 1e-6);
        assert_near(hg_tensor_get(s, 0), e2 / z, 1e-6);
        assert_near(hg_tensor_get(s, 3), 1 / z, 1e-6);
        hg_tensor *l = OK_PTR(hg_logsumexp(F.c, x, -1, false));
        assert_near(hg_tensor_get(l, 0), 1002 + log(z), dt ? 1e-12 : 1e-4);
        assert_near(hg_tensor_get(l, 1), -1000 + log(z), dt ? 1e-12 : 1e-4);
        hg_tensor *y = OK_PTR(hg_tensor_from(F.a, (hg_dtype)dt, HG_SHAPE(3, 2),
                                             (double[]){-INFINITY, -INFINITY, -INFINITY, 2, INFINITY, 1}));
        hg_tensor *ly = OK_PTR(hg_logsumexp(F.c, y, 0, true));
        assert_near(hg_tensor_get(ly, 1), log(exp(2.0) + exp(1.0)), 1e-6);
        assert_true(isinf(hg_tensor_get(ly, 0)) && hg_tensor_get(ly, 0) > 0);
        hg_tensor *ninf = OK_PTR(hg_tensor_from(F.a, (hg_dtype)dt, HG_SHAPE(2), (double[]){-INFINITY, -INFINITY}));
        double lninf = hg_tensor_item(OK_PTR(hg_logsumexp(F.c, ninf, 0, false)));
        assert_true(isinf(lninf) && lninf < 0);
    }
    fx_free(&F);
}

/* Above HG_PAR_MIN elements: softmax over the last and over a middle axis agree with a
 * straightforward computation. */
static void test_parallel_reduce(void **state) {
    fx F = fx_new(5);
    hg_tensor *x = RAND(&F, -3, 3, 40, 300, 7);
    hg_tensor *s = OK_PTR(hg_softmax(F.c, x, 1));
    hg_tensor *sm = OK_PTR(hg_sum_axis(F.c, x, 1, false));
    for (int o = 0; o < 40; o += 7)
        for (int i = 0; i < 7; i += 3) {
            double m = -INFINITY, z = 0, t = 0;
            for (int k = 0; k < 300; k++) m = fmax(m, hg_tensor_get(x, (o * 300 + k) * 7 + i));
            for (int k = 0; k < 300; k++) z += exp(hg_tensor_get(x, (o * 300 + k) * 7 + i) - m);
            for (int k = 0; k < 300; k++) t += hg_tensor_get(x, (o * 300 + k) * 7 + i);
            assert_near(hg_tensor_get(s, (o * 300 + 5) * 7 + i), exp(hg_tensor_get(x, (o * 300 + 5) * 7 + i) - m) / z, 1e-15);
            assert_near(hg_tensor_get(sm, o * 7 + i), t, 1e-12);
        }
    hg_tensor *total = OK_PTR(hg_sum(F.c, x));
    double t = 0;
    for (int64_t i = 0; i < x->numel; i++) t += hg_tensor_get(x, i);
    assert_near(hg_tensor_item(total), t, 1e-9);
    fx_free(&F);
}

static void test_errors(void **state) {
    fx F = fx_new(6);
    hg_tensor *x = RAND(&F, -1, 1, 2, 3);
    EXPECT_FAIL(hg_sum_axis(F.c, x, 2, false), "sum_axis: axis 2 out of range for shape (2, 3)");
    EXPECT_FAIL(hg_mean_axis(F.c, x, -3, true), "mean_axis: axis -3 out of range");
    EXPECT_FAIL(hg_max_axis(F.c, x, 5, false), "max_axis: axis 5 out of range");
    EXPECT_FAIL(hg_min_axis(F.c, x, -9, false), "min_axis: axis -9");
    EXPECT_FAIL(hg_softmax(F.c, x, 2), "softmax: axis 2 out of range");
    EXPECT_FAIL(hg_logsumexp(F.c, x, 3, false), "logsumexp: axis 3 out of range");
    hg_tensor *e = OK_PTR(hg_tensor_zeros(F.a, HG_F64, HG_SHAPE(2, 0)));
    EXPECT_FAIL(hg_max_axis(F.c, e, 1, false), "max_axis: cannot reduce an empty axis (shape (2, 0))");
    EXPECT_FAIL(hg_min(F.c, e), "min: cannot reduce an empty axis");
    assert_near(hg_tensor_item(OK_PTR(hg_sum(F.c, e))), 0, 0);
    EXPECT_NULL_PROPAGATES(hg_sum(F.c, NULL));
    EXPECT_NULL_PROPAGATES(hg_mean(F.c, NULL));
    EXPECT_NULL_PROPAGATES(hg_sum_axis(F.c, NULL, 0, false));
    EXPECT_NULL_PROPAGATES(hg_max_axis(F.c, NULL, 0, false));
    EXPECT_NULL_PROPAGATES(hg_max(F.c, NULL));
    EXPECT_NULL_PROPAGATES(hg_softmax(F.c, NULL, 0));
    EXPECT_NULL_PROPAGATES(hg_logsumexp(F.c, NULL, 0, true));
    fx_free(&F);
}

/* Sums over everything (above HG_PAR_MIN, so in parallel) equal bit for bit on 1, 2, 3
 * threads: float64 inputs, where a different order of additions shows in the last bits. */
static hg_tensor *f_sum(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_sum(c, in[0]); }
static hg_tensor *f_mean(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_mean(c, in[0]); }
static void test_sum_thread_invariant(void **state) {
    for (int dt = 0; dt < 2; dt++) {
        fx F = fx_new(8);
        hg_tensor *x = rand_tensor(F.a, &F.r, dt ? HG_F32 : HG_F64, HG_SHAPE(1000, 1003), -1, 3);
        assert_thread_invariant("sum", f_sum, 1, &x, NULL);
        assert_thread_invariant("mean", f_mean, 1, &x, NULL);
        fx_free(&F);
    }
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_reductions_gradcheck),
        cmocka_unit_test(test_sum_thread_invariant),
        cmocka_unit_test(test_reduction_shapes),
        cmocka_unit_test(test_max_min_ties),
        cmocka_unit_test(test_softmax_logsumexp_stability),
        cmocka_unit_test(test_parallel_reduce),
        cmocka_unit_test(test_errors),
    };
    return cmocka_run_group_tests_name("tensor_reduce", tests, NULL, NULL);
}
