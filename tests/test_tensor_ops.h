/* Shared checks for the core-op tests (test_tensor_elementwise/reduce/linalg/shape.c).
 *
 * check_op(f, inputs...) runs the two checks every op gets:
 *   1. float64 gradcheck of f at the given inputs (tolerances tight enough that a dropped
 *      term or a sign error fails; kinks filtered by opts->kink or avoided by the inputs);
 *   2. float32 forward equals float64 forward within float32 precision: the same inputs
 *      rounded to float32 go through f and are compared to the float64 result relative to
 *      the output's scale. */
#ifndef TEST_TENSOR_OPS_H
#define TEST_TENSOR_OPS_H
#include "testutil.h"

/* A float32 copy of a float64 tensor in arena a. */
static inline hg_tensor *to_f32(hg_arena *a, const hg_tensor *t) {
    hg_tensor *r = hg_tensor_new(a, HG_F32, t->ndim, t->shape);
    for (int64_t i = 0; i < t->numel; i++) hg_tensor_set(r, i, hg_tensor_get(t, i));
    return r;
}

/* |y32 - y64| <= rtol (|y64| + max|y64|): float32 rounding of inputs and arithmetic, measured
 * against the output's scale (sums of mixed signs can cancel). */
static inline void check_f32_forward(const char *name, hg_gc_fn f, int n, hg_tensor *const *in64,
                                     void *user, double rtol) {
    hg_ctx *c = hg_ctx_new(1 << 24, 1 << 24);
    hg_arena *a = hg_arena_new("f32", 1 << 24);
    hg_tensor *in32[8];
    for (int i = 0; i < n; i++) in32[i] = to_f32(a, in64[i]);
    hg_tensor *y64 = f(c, in64, user);
    if (!y64) fail_msg("%s: float64 forward failed: %s", name, hg_error());
    hg_tensor *y32 = f(c, in32, user);
    if (!y32) fail_msg("%s: float32 forward failed: %s", name, hg_error());
    assert_int_equal(y32->dtype, HG_F32);
    assert_int_equal(y64->dtype, HG_F64);
    assert_true(hg_tensor_same_shape(y32, y64));
    double scale = 0;
    for (int64_t i = 0; i < y64->numel; i++) scale = fmax(scale, fabs(hg_tensor_get(y64, i)));
    for (int64_t i = 0; i < y64->numel; i++) {
        double u = hg_tensor_get(y32, i), v = hg_tensor_get(y64, i);
        if (!(fabs(u - v) <= rtol * (fabs(v) + scale)))
            fail_msg("%s: float32 element %lld is %.9g, float64 %.9g", name, (long long)i, u, v);
    }
    hg_ctx_free(c);
    hg_arena_free(a);
}

static inline void check_op_opts(const char *name, hg_gc_fn f, int n, hg_tensor *const *in, void *user,
                                 const hg_gc_opts *opts) {
    hg_gc_result r;
    int s = hg_gradcheck(f, n, in, user, opts, &r);
    if (s != 0) fail_msg("gradcheck %s: %s", name, hg_error());
    assert_true(r.checked > 0);
    check_f32_forward(name, f, n, in, user, 2e-6);
}
#define check_op(f, n, in, user) check_op_opts(#f, (f), (n), (in), (user), NULL)

/* Several ops on the same inputs checked as one function (their outputs flattened and
 * concatenated): one gradcheck instead of many, which matters under ASan where each gradcheck
 * costs ~0.5 s. If the joint check fails, each op is checked alone to name the culprit. */
typedef hg_tensor *(*which_fn)(hg_ctx *c, hg_tensor *const *in, void *user, int which);
typedef struct op_group {
    which_fn f;
    void *user;
    int n_ops;
    const int *ops;
    int only;           /* -1: all ops; else index into ops */
} op_group;

static inline hg_tensor *op_group_eval(hg_ctx *c, hg_tensor *const *in, void *u) {
    const op_group *g = u;
    hg_tensor *parts[32];
    int m = 0;
    for (int i = 0; i < g->n_ops && m < 32; i++) {
        if (g->only >= 0 && i != g->only) continue;
        parts[m++] = hg_reshape(c, g->f(c, in, g->user, g->ops[i]), HG_SHAPE(-1));
    }
    return m == 1 ? parts[0] : hg_concat(c, m, parts, 0);
}

static inline void check_ops(const char *name, which_fn f, void *user, int n_ops, const int *ops,
                             const char *const *op_names, int n, hg_tensor *const *in,
                             const hg_gc_opts *opts) {
    op_group g = {f, user, n_ops, ops, -1};
    hg_gc_result r;
    int s = hg_gradcheck(op_group_eval, n, in, &g, opts, &r);
    if (s != 0) {
        char joint[1024];
        snprintf(joint, sizeof joint, "%s", hg_error());
        for (g.only = 0; g.only < n_ops; g.only++)
            if (hg_gradcheck(op_group_eval, n, in, &g, opts, &r) != 0)
                fail_msg("gradcheck %s, op %s: %s", name, op_names[ops[g.only]], hg_error());
        fail_msg("gradcheck %s (jointly): %s", name, joint);
    }
    assert_true(r.checked > 0);
    for (g.only = 0; g.only < n_ops; g.only++) { /* op by op: each against its own scale */
        char what[128];
        snprintf(what, sizeof what, "%s, op %s", name, op_names[ops[g.only]]);
        check_f32_forward(what, op_group_eval, n, in, &g, 2e-6);
    }
}

/* Every error case: the op returned NULL and the message contains `what`. */
#define EXPECT_FAIL(expr, what)                                                            \
    do {                                                                                   \
        hg_clear_error();                                                                  \
        if ((expr) != NULL) fail_msg("%s did not fail", #expr);                            \
        if (!strstr(hg_error(), (what)))                                                   \
            fail_msg("%s: message \"%s\" lacks \"%s\"", #expr, hg_error(), (what));        \
    } while (0)

/* NULL in, NULL out, message untouched. */
#define EXPECT_NULL_PROPAGATES(expr)                                                       \
    do {                                                                                   \
        hg_clear_error();                                                                  \
        if ((expr) != NULL) fail_msg("%s: a NULL input gave a result", #expr);             \
        assert_string_equal(hg_error(), "");                                               \
    } while (0)

/* A fixture for one test: a context and an arena for inputs, seeded generator. */
typedef struct fx { hg_ctx *c; hg_arena *a; hg_rng r; } fx;
static inline fx fx_new(uint64_t seed) {
    fx f = {hg_ctx_new(1 << 24, 1 << 24), hg_arena_new("inputs", 1 << 24), {{0}}};
    assert_non_null(f.c);
    assert_non_null(f.a);
    hg_rng_seed(&f.r, seed);
    return f;
}
static inline void fx_free(fx *f) {
    hg_ctx_free(f->c);
    hg_arena_free(f->a);
}
/* A float64 input of the given shape, uniform in [lo, hi). */
#define RAND(F, lo, hi, ...) rand_tensor((F)->a, &(F)->r, HG_F64, HG_SHAPE(__VA_ARGS__), (lo), (hi))

#endif
