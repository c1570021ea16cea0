/* PyTorch parity of core ops: outputs and gradients of sum(w * out) against the values written
 * by tests/fixtures/tensor_parity.py (torch 1.13, float64): float64 to 1e-12 relative,
 * float32 to 1e-5 relative (of the output's scale; float64 adds 1e-3 of it for cancellation). */
#include "test_tensor_ops.h"

#define FIX "tests/fixtures/tensor/"

typedef hg_tensor *(*expr_fn)(hg_ctx *c, hg_tensor *const *in);

static hg_tensor *e_softmax1(hg_ctx *c, hg_tensor *const *in) { return hg_softmax(c, in[0], 1); }
static hg_tensor *e_softmax0(hg_ctx *c, hg_tensor *const *in) { return hg_softmax(c, in[0], -2); }
static hg_tensor *e_lse1(hg_ctx *c, hg_tensor *const *in) { return hg_logsumexp(c, in[0], 1, true); }
static hg_tensor *e_lse_big0(hg_ctx *c, hg_tensor *const *in) { return hg_logsumexp(c, in[0], 0, false); }
/* a * b / (b + 3) - a + exp(b) */
static hg_tensor *e_bcast(hg_ctx *c, hg_tensor *const *in) {
    hg_tensor *a = in[0], *b = in[1];
    return hg_add(c, hg_sub(c, hg_div(c, hg_mul(c, a, b), hg_add_scalar(c, b, 3)), a), hg_exp(c, b));
}
/* clamp(leaky_relu(2 tanh(u) + sigmoid(u) - 0.7, 0.1), -0.5, 0.9) */
static hg_tensor *e_act(hg_ctx *c, hg_tensor *const *in) {
    hg_tensor *u = in[0];
    hg_tensor *t = hg_add_scalar(c, hg_add(c, hg_scale(c, hg_tanh(c, u), 2), hg_sigmoid(c, u)), -0.7);
    return hg_clamp(c, hg_leaky_relu(c, t, 0.1), -0.5, 0.9);
}
/* relu(A B)^2 + sqrt(|A B|) */
static hg_tensor *e_mm(hg_ctx *c, hg_tensor *const *in) {
    hg_tensor *ab = hg_matmul(c, in[0], in[1]);
    return hg_add(c, hg_pow(c, hg_relu(c, ab), 2), hg_sqrt(c, hg_abs(c, ab)));
}

static void compare(const char *what, const hg_tensor *got, const hg_tensor *want, double rtol) {
    assert_true(hg_tensor_same_shape(got, want) || got->numel == want->numel);
    double scale = 0;
    for (int64_t i = 0; i < want->numel; i++) scale = fmax(scale, fabs(hg_tensor_get(want, i)));
    for (int64_t i = 0; i < want->numel; i++) {
        double g = hg_tensor_get(got, i), w = hg_tensor_get(want, i);
        if (!(fabs(g - w) <= rtol * (fabs(w) + (got->dtype == HG_F32 ? 1 : 1e-3) * scale)))
            fail_msg("%s (%s): element %lld is %.17g, torch %.17g", what, hg_dtype_name(got->dtype),
                     (long long)i, g, w);
    }
}

/* Load inputs name_in[i], run the expression in both dtypes, compare out and gradients. */
static void parity(const char *name, expr_fn f, int n_in, const char *const *inputs) {
    hg_arena *a = OK_PTR(hg_arena_new("fixtures", 1 << 24));
    char path[256];
    for (int dt = 0; dt < 2; dt++) {
        hg_dtype t = dt ? HG_F64 : HG_F32;
        hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
        hg_tensor *in[4];
        for (int i = 0; i < n_in; i++) {
            snprintf(path, sizeof path, FIX "%s.npy", inputs[i]);
            in[i] = load_npy(a, path, t);
            OK_INT(hg_tensor_requires_grad(a, in[i]));
        }
        snprintf(path, sizeof path, FIX "%s_w.npy", name);
        hg_tensor *w = load_npy(a, path, t);
        snprintf(path, sizeof path, FIX "%s_out.npy", name);
        hg_tensor *want = load_npy(a, path, HG_F64);
        hg_tensor *out = OK_PTR(f(c, in));
        double rtol = dt ? 1e-12 : 1e-5;
        compare(name, out, want, rtol);
        hg_tensor *seed = OK_PTR(hg_reshape(c, w, out->ndim, out->shape));
        OK_INT(hg_backward_with(c, out, seed));
        for (int i = 0; i < n_in; i++) {
            snprintf(path, sizeof path, FIX "%s_grad%d.npy", name, i);
            char what[96];
            snprintf(what, sizeof what, "%s gradient %d", name, i);
            compare(what, in[i]->grad, load_npy(a, path, HG_F64), rtol);
        }
        hg_ctx_free(c);
    }
    hg_arena_free(a);
}

static void test_softmax(void **state) {
    parity("softmax1", e_softmax1, 1, (const char *[]){"softmax_x"});
    parity("softmax0", e_softmax0, 1, (const char *[]){"softmax_x"});
}
static void test_logsumexp(void **state) {
    parity("lse1", e_lse1, 1, (const char *[]){"softmax_x"});
    parity("lse_big0", e_lse_big0, 1, (const char *[]){"lse_big_x"});
}
static void test_broadcast_arithmetic(void **state) {
    parity("bcast", e_bcast, 2, (const char *[]){"bcast_a", "bcast_b"});
}
static void test_activations(void **state) { parity("act", e_act, 1, (const char *[]){"act_x"}); }
static void test_matmul_chain(void **state) { parity("mm", e_mm, 2, (const char *[]){"mm_a", "mm_b"}); }

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_softmax),
        cmocka_unit_test(test_logsumexp),
        cmocka_unit_test(test_broadcast_arithmetic),
        cmocka_unit_test(test_activations),
        cmocka_unit_test(test_matmul_chain),
    };
    return cmocka_run_group_tests_name("tensor_parity", tests, NULL, NULL);
}
