/* matmul and bmm: values against a naive triple loop, gradchecks (including leading batch dims
 * and operands that do not require grad), float32 against float64, zero-size edges, errors. */
#include "test_tensor_ops.h"

static hg_tensor *f_matmul(hg_ctx *c, hg_tensor *const *in, void *u) { return hg_matmul(c, in[0], in[1]); }
static hg_tensor *f_bmm(hg_ctx *c, hg_tensor *const *in, void *u) { return hg_bmm(c, in[0], in[1]); }

/* C[b, i, j] = sum_k A[b, i, k] B[b, k, j] (B shared when bstride = 0) */
static void naive(const hg_tensor *A, const hg_tensor *B, int64_t nb, int64_t m, int64_t k, int64_t n,
                  int64_t bstride, double *C) {
    for (int64_t b = 0; b < nb; b++)
        for (int64_t i = 0; i < m; i++)
            for (int64_t j = 0; j < n; j++) {
                double s = 0;
                for (int64_t p = 0; p < k; p++)
                    s += hg_tensor_get(A, (b * m + i) * k + p) * hg_tensor_get(B, b * bstride + p * n + j);
                C[(b * m + i) * n + j] = s;
            }
}

static void test_matmul_values_and_grad(void **state) {
    fx F = fx_new(1);
    hg_tensor *a = RAND(&F, -1, 1, 5, 3), *b = RAND(&F, -1, 1, 3, 4);
    hg_tensor *y = OK_PTR(hg_matmul(F.c, a, b));
    assert_int_equal(y->shape[0], 5);
    assert_int_equal(y->shape[1], 4);
    double want[20];
    naive(a, b, 1, 5, 3, 4, 0, want);
    for (int i = 0; i < 20; i++) assert_near(hg_tensor_get(y, i), want[i], 1e-14);
    hg_tensor *in[2] = {a, b};
    check_op(f_matmul, 2, in, NULL);
    /* one operand constant: its gradient is neither needed nor made */
    hg_gc_opts o = {.constant_mask = 2};
    check_op_opts("matmul, b constant", f_matmul, 2, in, NULL, &o);
    o.constant_mask = 1;
    check_op_opts("matmul, a constant", f_matmul, 2, in, NULL, &o);
    fx_free(&F);
}

/* (2, 3, 4, 5) @ (5, 2): leading dims fold into M. */
static void test_matmul_leading_dims(void **state) {
    fx F = fx_new(2);
    hg_tensor *a = RAND(&F, -1, 1, 2, 3, 4, 5), *b = RAND(&F, -1, 1, 5, 2);
    hg_tensor *y = OK_PTR(hg_matmul(F.c, a, b));
    assert_int_equal(y->ndim, 4);
    assert_int_equal(y->shape[2], 4);
    assert_int_equal(y->shape[3], 2);
    double want[48];
    naive(a, b, 1, 24, 5, 2, 0, want);
    for (int i = 0; i < 48; i++) assert_near(hg_tensor_get(y, i), want[i], 1e-14);
    hg_tensor *in[2] = {a, b};
    check_op(f_matmul, 2, in, NULL);
    fx_free(&F);
}

static void test_bmm(void **state) {
    fx F = fx_new(3);
    hg_tensor *a = RAND(&F, -1, 1, 3, 4, 2), *b = RAND(&F, -1, 1, 3, 2, 5);
    hg_tensor *y = OK_PTR(hg_bmm(F.c, a, b));
    double want[60];
    naive(a, b, 3, 4, 2, 5, 10, want);
    for (int i = 0; i < 60; i++) assert_near(hg_tensor_get(y, i), want[i], 1e-14);
    hg_tensor *in[2] = {a, b};
    check_op(f_bmm, 2, in, NULL);
    hg_gc_opts o = {.constant_mask = 1};
    check_op_opts("bmm, a constant", f_bmm, 2, in, NULL, &o);
    fx_free(&F);
}

/* A product used twice (x @ x with x square): both gradient terms accumulate. */
static hg_tensor *f_square(hg_ctx *c, hg_tensor *const *in, void *u) { return hg_matmul(c, in[0], in[0]); }
static void test_matmul_shared_operand(void **state) {
    fx F = fx_new(4);
    hg_tensor *x = RAND(&F, -1, 1, 4, 4);
    check_op(f_square, 1, &x, NULL);
    fx_free(&F);
}

/* K = 0 gives zeros; M = 0 or N = 0 give empty outputs; nothing reaches BLAS with bad sizes. */
static void test_zero_sizes(void **state) {
    fx F = fx_new(5);
    hg_tensor *a = OK_PTR(hg_tensor_zeros(F.a, HG_F32, HG_SHAPE(3, 0))), *b = OK_PTR(hg_tensor_zeros(F.a, HG_F32, HG_SHAPE(0, 2)));
    hg_tensor *y = OK_PTR(hg_matmul(F.c, a, b));
    assert_int_equal(y->numel, 6);
    for (int i = 0; i < 6; i++) assert_near(hg_tensor_get(y, i), 0, 0);
    hg_tensor *e = OK_PTR(hg_tensor_zeros(F.a, HG_F32, HG_SHAPE(0, 3)));
    hg_tensor *w = OK_PTR(hg_tensor_zeros(F.a, HG_F32, HG_SHAPE(3, 2)));
    assert_int_equal(OK_PTR(hg_matmul(F.c, e, w))->numel, 0);
    fx_free(&F);
}

static void test_errors(void **state) {
    fx F = fx_new(6);
    hg_tensor *a = RAND(&F, -1, 1, 2, 3), *b = RAND(&F, -1, 1, 4, 2), *v = RAND(&F, -1, 1, 3);
    EXPECT_FAIL(hg_matmul(F.c, a, b), "matmul: inner dims differ: (2, 3) @ (4, 2)");
    EXPECT_FAIL(hg_matmul(F.c, v, b), "matmul: needs (..., M, K) @ (K, N), got (3) @ (4, 2)");
    EXPECT_FAIL(hg_matmul(F.c, a, to_f32(F.a, b)), "matmul: dtype mismatch");
    hg_tensor *a3 = RAND(&F, -1, 1, 2, 3, 4), *b3 = RAND(&F, -1, 1, 3, 4, 5), *c3 = RAND(&F, -1, 1, 2, 5, 5);
    EXPECT_FAIL(hg_bmm(F.c, a3, b3), "bmm: needs (B, M, K) @ (B, K, N), got (2, 3, 4) @ (3, 4, 5)");
    EXPECT_FAIL(hg_bmm(F.c, a3, c3), "bmm: inner dims differ");
    EXPECT_FAIL(hg_bmm(F.c, a, b), "bmm: needs");
    EXPECT_NULL_PROPAGATES(hg_matmul(F.c, NULL, a));
    EXPECT_NULL_PROPAGATES(hg_bmm(F.c, a3, NULL));
    fx_free(&F);
}

/* float32 through sgemm agrees with float64 through dgemm at float32 precision. */
static void test_float32(void **state) {
    fx F = fx_new(7);
    hg_tensor *a = RAND(&F, -1, 1, 17, 33), *b = RAND(&F, -1, 1, 33, 9);
    hg_tensor *in[2] = {a, b};
    check_f32_forward("matmul", f_matmul, 2, in, NULL, 2e-6);
    hg_tensor *a3 = RAND(&F, -1, 1, 2, 7, 5), *b3 = RAND(&F, -1, 1, 2, 5, 3);
    hg_tensor *in3[2] = {a3, b3};
    check_f32_forward("bmm", f_bmm, 2, in3, NULL, 2e-6);
    fx_free(&F);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_matmul_values_and_grad),
        cmocka_unit_test(test_matmul_leading_dims),
        cmocka_unit_test(test_bmm),
        cmocka_unit_test(test_matmul_shared_operand),
        cmocka_unit_test(test_zero_sizes),
        cmocka_unit_test(test_errors),
        cmocka_unit_test(test_float32),
    };
    return cmocka_run_group_tests_name("tensor_linalg", tests, NULL, NULL);
}
