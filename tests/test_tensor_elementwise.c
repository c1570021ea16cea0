/* Elementwise ops: float64 gradchecks (broadcasting shapes, scalar operands, kinks), float32
 * forward against float64, values against hand computation, the parallel path against the
 * serial one, and error messages. */
#include "test_tensor_ops.h"

enum { B_ADD, B_SUB, B_MUL, B_DIV };
static const char *bin_names[] = {"add", "sub", "mul", "div"};
static hg_tensor *f_binary(hg_ctx *c, hg_tensor *const *in, void *u, int which) {
    switch (which) {
    case B_ADD: return hg_add(c, in[0], in[1]);
    case B_SUB: return hg_sub(c, in[0], in[1]);
    case B_MUL: return hg_mul(c, in[0], in[1]);
    case B_DIV: return hg_div(c, in[0], in[1]);
    }
    return NULL;
}
/* The same tensor on both sides: both gradient contributions must add up. */
static hg_tensor *f_mul_self(hg_ctx *c, hg_tensor *const *in, void *u) { return hg_mul(c, in[0], in[0]); }

/* Binary ops over the broadcasting cases: same shape, (3,1,4) with (2,4), a scalar of shape
 * () on either side, (N,C) with (C), (N,1) with (1,C), and a 1-element 1-d tensor; each case
 * with the operands swapped too (division only with the divisor away from 0). */
static void test_binary_broadcast_gradcheck(void **state) {
    fx F = fx_new(1);
    struct { int nda; int64_t sa[3]; int ndb; int64_t sb[3]; } cases[] = {
        {2, {3, 4}, 2, {3, 4}},   {3, {3, 1, 4}, 2, {2, 4}}, {0, {0}, 2, {2, 3}},
        {2, {2, 3}, 0, {0}},      {2, {5, 3}, 1, {3}},       {2, {4, 1}, 2, {1, 3}},
        {1, {1}, 3, {2, 2, 2}},   {3, {2, 1, 3}, 3, {1, 4, 1}},
    };
    const int all[] = {B_ADD, B_SUB, B_MUL, B_DIV};
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        hg_tensor *a = rand_tensor(F.a, &F.r, HG_F64, cases[k].nda, cases[k].sa, -2, 2);
        /* b away from 0 so that division is well conditioned */
        hg_tensor *b = rand_tensor(F.a, &F.r, HG_F64, cases[k].ndb, cases[k].sb, 0.5, 2);
        char name[64];
        snprintf(name, sizeof name, "binary case %zu", k);
        check_ops(name, f_binary, NULL, 4, all, bin_names, 2, (hg_tensor *[]){a, b}, NULL);
        snprintf(name, sizeof name, "binary case %zu swapped", k);
        check_ops(name, f_binary, NULL, 3, all, bin_names, 2, (hg_tensor *[]){b, a}, NULL);
    }
    hg_tensor *x = RAND(&F, -2, 2, 3, 4);
    check_op(f_mul_self, 1, &x, NULL);
    fx_free(&F);
}

/* Values and output shape of (3,1,4) + (2,4) by hand: out[i,j,k] = a[i,0,k] + b[j,k]. */
static void test_broadcast_values(void **state) {
    fx F = fx_new(2);
    hg_tensor *a = RAND(&F, -1, 1, 3, 1, 4), *b = RAND(&F, -1, 1, 2, 4);
    hg_tensor *y = OK_PTR(hg_add(F.c, a, b));
    assert_int_equal(y->ndim, 3);
    assert_int_equal(y->shape[0], 3);
    assert_int_equal(y->shape[1], 2);
    assert_int_equal(y->shape[2], 4);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 2; j++)
            for (int k = 0; k < 4; k++)
                assert_near(hg_tensor_get(y, (i * 2 + j) * 4 + k), hg_tensor_get(a, i * 4 + k) + hg_tensor_get(b, j * 4 + k), 0);
    /* the gradient of the broadcast operand is the sum over the broadcast dim */
    OK_INT(hg_tensor_requires_grad(F.a, a));
    OK_INT(hg_tensor_requires_grad(F.a, b));
    y = OK_PTR(hg_add(F.c, a, b));
    OK_INT(hg_backward(F.c, OK_PTR(hg_sum(F.c, y))));
    for (int i = 0; i < a->numel; i++) assert_near(hg_tensor_get(a->grad, i), 2, 0);
    for (int i = 0; i < b->numel; i++) assert_near(hg_tensor_get(b->grad, i), 3, 0);
    fx_free(&F);
}

/* Above HG_PAR_MIN elements the kernels run on threads: same values as the serial formula. */
static void test_parallel_path(void **state) {
    fx F = fx_new(3);
    hg_tensor *a = RAND(&F, -1, 1, 300, 257), *b = RAND(&F, 0.5, 1, 257);
    OK_INT(hg_tensor_requires_grad(F.a, a));
    OK_INT(hg_tensor_requires_grad(F.a, b));
    hg_tensor *y = OK_PTR(hg_mul(F.c, a, b));
    for (int64_t i = 0; i < y->numel; i += 97)
        assert_near(hg_tensor_get(y, i), hg_tensor_get(a, i) * hg_tensor_get(b, i % 257), 0);
    hg_tensor *z = OK_PTR(hg_tanh(F.c, y));
    OK_INT(hg_backward(F.c, OK_PTR(hg_sum(F.c, z))));
    for (int64_t j = 0; j < 257; j += 13) {
        double s = 0;
        for (int64_t r = 0; r < 300; r++) {
            double t = tanh(hg_tensor_get(a, r * 257 + j) * hg_tensor_get(b, j));
            s += (1 - t * t) * hg_tensor_get(a, r * 257 + j);
        }
        assert_near(hg_tensor_get(b->grad, j), s, 1e-10 * (1 + fabs(s)));
    }
    for (int64_t i = 0; i < a->numel; i += 101) {
        double t = tanh(hg_tensor_get(a, i) * hg_tensor_get(b, i % 257));
        assert_near(hg_tensor_get(a->grad, i), (1 - t * t) * hg_tensor_get(b, i % 257), 1e-14);
    }
    fx_free(&F);
}

typedef struct unary_arg { int which; double p, q; } unary_arg;
enum { U_SCALE, U_ADDS, U_NEG, U_EXP, U_LOG, U_SQRT, U_POW, U_ABS, U_CLAMP, U_RELU, U_LEAKY,
       U_SIGMOID, U_TANH };
static hg_tensor *f_unary(hg_ctx *c, hg_tensor *const *in, void *user) {
    const unary_arg *u = user;
    hg_tensor *x = in[0];
    switch (u->which) {
    case U_SCALE: return hg_scale(c, x, u->p);
    case U_ADDS: return hg_add_scalar(c, x, u->p);
    case U_NEG: return hg_neg(c, x);
    case U_EXP: return hg_exp(c, x);
    case U_LOG: return hg_log(c, x);
    case U_SQRT: return hg_sqrt(c, x);
    case U_POW: return hg_pow(c, x, u->p);
    case U_ABS: return hg_abs(c, x);
    case U_CLAMP: return hg_clamp(c, x, u->p, u->q);
    case U_RELU: return hg_relu(c, x);
    case U_LEAKY: return hg_leaky_relu(c, x, u->p);
    case U_SIGMOID: return hg_sigmoid(c, x);
    case U_TANH: return hg_tanh(c, x);
    }
    return NULL;
}

/* The unary cases, grouped below by the input range they need. */
static const unary_arg unary_cases[] = {
    {U_SCALE, -2.5, 0}, {U_ADDS, 3.25, 0}, {U_NEG, 0, 0},   {U_POW, 2, 0},   {U_POW, 3, 0},
    {U_EXP, 0, 0},      {U_TANH, 0, 0},    {U_LOG, 0, 0},   {U_SQRT, 0, 0},  {U_POW, 0.5, 0},
    {U_POW, -1.5, 0},   {U_POW, 0, 0},     {U_SIGMOID, 0, 0}, {U_ABS, 0, 0}, {U_RELU, 0, 0},
    {U_LEAKY, 0.1, 0},  {U_CLAMP, -0.5, 0.7}, {U_CLAMP, -INFINITY, 0.3},
};
static const char *unary_names[] = {"scale", "add_scalar", "neg", "pow 2", "pow 3", "exp", "tanh",
                                    "log", "sqrt", "pow 0.5", "pow -1.5", "pow 0", "sigmoid", "abs",
                                    "relu", "leaky_relu", "clamp", "clamp (-inf, 0.3]"};
static hg_tensor *f_unary_case(hg_ctx *c, hg_tensor *const *in, void *user, int which) {
    return f_unary(c, in, (void *)&unary_cases[which]);
}

static void test_unary_gradcheck(void **state) {
    fx F = fx_new(4);
    struct { double lo, hi, kink; int n; int ops[6]; } groups[] = {
        {-2, 2, 0, 5, {0, 1, 2, 3, 4}},
        {-3, 3, 0, 2, {5, 6}},
        {0.3, 3, 0, 5, {7, 8, 9, 10, 11}},
        {-6, 6, 0, 1, {12}},
        /* kinks: random points are almost surely off them; the filter covers the rest */
        {-2, 2, 1e-3, 5, {13, 14, 15, 16, 17}},
    };
    for (size_t k = 0; k < sizeof groups / sizeof groups[0]; k++) {
        hg_tensor *x = RAND(&F, groups[k].lo, groups[k].hi, 4, 5);
        hg_gc_opts o = {.kink = groups[k].kink};
        check_ops("unary", f_unary_case, NULL, groups[k].n, groups[k].ops, unary_names, 1, &x, &o);
    }
    fx_free(&F);
}

/* Exactly on the kink the rules follow torch: relu'(0) = 0, |x|'(0) = 0, leaky_relu'(0) =
 * slope, clamp passes the gradient at the bounds. */
static void test_kink_conventions(void **state) {
    fx F = fx_new(5);
    hg_tensor *x = OK_PTR(hg_tensor_from(F.a, HG_F64, HG_SHAPE(3), (double[]){-1, 0, 1}));
    OK_INT(hg_tensor_requires_grad(F.a, x));
    struct { int which; double p, q; double g[3]; } cases[] = {
        {U_RELU, 0, 0, {0, 0, 1}},
        {U_ABS, 0, 0, {-1, 0, 1}},
        {U_LEAKY, 0.2, 0, {0.2, 0.2, 1}},
        {U_CLAMP, -1, 1, {1, 1, 1}},
        {U_CLAMP, 0, 0.5, {0, 1, 0}},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        hg_tensor_zero_grad(x);
        unary_arg u = {cases[k].which, cases[k].p, cases[k].q};
        hg_tensor *y = OK_PTR(f_unary(F.c, &x, &u));
        OK_INT(hg_backward(F.c, OK_PTR(hg_sum(F.c, y))));
        for (int i = 0; i < 3; i++) assert_near(hg_tensor_get(x->grad, i), cases[k].g[i], 0);
        hg_ctx_reset(F.c);
    }
    fx_free(&F);
}

/* Stable sigmoid at extremes (no overflow, no NaN); values against formulas. */
static void test_unary_values(void **state) {
    fx F = fx_new(6);
    hg_tensor *x = OK_PTR(hg_tensor_from(F.a, HG_F32, HG_SHAPE(4), (double[]){-200, -1, 0.5, 200}));
    hg_tensor *s = OK_PTR(hg_sigmoid(F.c, x));
    assert_near(hg_tensor_get(s, 0), 0, 1e-30);
    assert_near(hg_tensor_get(s, 1), 1 / (1 + exp(1.0)), 1e-7);
    assert_near(hg_tensor_get(s, 3), 1, 0);
    hg_tensor *p = OK_PTR(hg_pow(F.c, x, 2));
    assert_near(hg_tensor_get(p, 1), 1, 0);
    assert_near(hg_tensor_get(p, 2), 0.25, 0);
    hg_tensor *cl = OK_PTR(hg_clamp(F.c, x, -1, INFINITY));
    assert_near(hg_tensor_get(cl, 0), -1, 0);
    assert_near(hg_tensor_get(cl, 3), 200, 0);
    hg_tensor *l = OK_PTR(hg_leaky_relu(F.c, x, 0.01));
    assert_near(hg_tensor_get(l, 0), -2, 1e-6);
    fx_free(&F);
}

static hg_tensor *f_where(hg_ctx *c, hg_tensor *const *in, void *u) { return hg_where(c, in[0], in[1], in[2]); }

/* where with a (3,1) condition against (1,4) and (3,4) operands; cond held constant. */
static void test_where(void **state) {
    fx F = fx_new(7);
    hg_tensor *cond = OK_PTR(hg_tensor_from(F.a, HG_F64, HG_SHAPE(3, 1), (double[]){1, 0, 2}));
    hg_tensor *a = RAND(&F, -1, 1, 1, 4), *b = RAND(&F, -1, 1, 3, 4);
    hg_tensor *in[3] = {cond, a, b};
    hg_gc_opts o = {.constant_mask = 1};
    check_op_opts("where", f_where, 3, in, NULL, &o);
    hg_tensor *y = OK_PTR(hg_where(F.c, cond, a, b));
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 4; j++)
            assert_near(hg_tensor_get(y, i * 4 + j), i != 1 ? hg_tensor_get(a, j) : hg_tensor_get(b, i * 4 + j), 0);
    /* a float32 condition selects float64 operands too */
    hg_tensor *c32 = to_f32(F.a, cond);
    hg_tensor *y2 = OK_PTR(hg_where(F.c, c32, a, b));
    assert_close(y2, y, 0, 0);
    fx_free(&F);
}

static hg_tensor *f_cast_roundtrip(hg_ctx *c, hg_tensor *const *in, void *u) {
    hg_tensor *x = in[0], *x64 = hg_cast(c, x, HG_F64);
    return hg_cast(c, hg_mul(c, x64, hg_cast(c, x, HG_F64)), x->dtype);
}

/* cast: values convert; the gradient comes back in the input's dtype. */
static void test_cast(void **state) {
    fx F = fx_new(8);
    hg_tensor *x = RAND(&F, -1, 1, 2, 3);
    check_op(f_cast_roundtrip, 1, &x, NULL);
    hg_tensor *x32 = to_f32(F.a, x);
    OK_INT(hg_tensor_requires_grad(F.a, x32));
    hg_tensor *w = RAND(&F, -1, 1, 2, 3);
    hg_tensor *y = OK_PTR(hg_cast(F.c, x32, HG_F64));
    assert_int_equal(y->dtype, HG_F64);
    for (int i = 0; i < 6; i++) assert_near(hg_tensor_get(y, i), hg_tensor_get(x32, i), 0);
    OK_INT(hg_backward(F.c, OK_PTR(hg_sum(F.c, OK_PTR(hg_mul(F.c, y, w))))));
    assert_int_equal(x32->grad->dtype, HG_F32);
    for (int i = 0; i < 6; i++) assert_near(hg_tensor_get(x32->grad, i), (float)hg_tensor_get(w, i), 0);
    fx_free(&F);
}

static void test_errors(void **state) {
    fx F = fx_new(9);
    hg_tensor *a = RAND(&F, -1, 1, 2, 3), *b = RAND(&F, -1, 1, 4), *a32 = to_f32(F.a, a);
    EXPECT_FAIL(hg_add(F.c, a, b), "add: shapes (2, 3) and (4) do not broadcast");
    EXPECT_FAIL(hg_mul(F.c, a, a32), "mul: dtype mismatch (float64 vs float32)");
    EXPECT_FAIL(hg_div(F.c, a32, b), "dtype mismatch");
    EXPECT_FAIL(hg_where(F.c, a, a, b), "where: shapes (2, 3), (2, 3) and (4) do not broadcast");
    EXPECT_FAIL(hg_where(F.c, a, a, a32), "where: dtype mismatch");
    EXPECT_FAIL(hg_clamp(F.c, a, 1, -1), "clamp: bounds [1, -1]");
    EXPECT_FAIL(hg_cast(F.c, a, (hg_dtype)7), "cast: unknown dtype");
    EXPECT_NULL_PROPAGATES(hg_add(F.c, NULL, a));
    EXPECT_NULL_PROPAGATES(hg_sub(F.c, a, NULL));
    EXPECT_NULL_PROPAGATES(hg_where(F.c, NULL, a, a));
    EXPECT_NULL_PROPAGATES(hg_exp(F.c, NULL));
    EXPECT_NULL_PROPAGATES(hg_scale(F.c, NULL, 2));
    EXPECT_NULL_PROPAGATES(hg_pow(F.c, NULL, 2));
    EXPECT_NULL_PROPAGATES(hg_clamp(F.c, NULL, 0, 1));
    EXPECT_NULL_PROPAGATES(hg_leaky_relu(F.c, NULL, 0.1));
    EXPECT_NULL_PROPAGATES(hg_cast(F.c, NULL, HG_F32));
    /* a chain is checked once at its end */
    EXPECT_FAIL(hg_exp(F.c, hg_tanh(F.c, hg_add(F.c, a, b))), "do not broadcast");
    fx_free(&F);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_binary_broadcast_gradcheck),
        cmocka_unit_test(test_broadcast_values),
        cmocka_unit_test(test_parallel_path),
        cmocka_unit_test(test_unary_gradcheck),
        cmocka_unit_test(test_kink_conventions),
        cmocka_unit_test(test_unary_values),
        cmocka_unit_test(test_where),
        cmocka_unit_test(test_cast),
        cmocka_unit_test(test_errors),
    };
    return cmocka_run_group_tests_name("tensor_elementwise", tests, NULL, NULL);
}
