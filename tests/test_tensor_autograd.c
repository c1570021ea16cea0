/* The engine's core: arenas, tensor creation, recording, the tape, custom ops, gradcheck
 * itself (it must catch planted wrong gradients), the op table. */
#include "testutil.h"
#include "tensor/op.h"

/* y = x^3 (elementwise) as a custom op, with a correct or a deliberately wrong backward. */
typedef enum { RULE_RIGHT, RULE_SIGN, RULE_MISSING_TERM, RULE_OFF_1PCT } rule_kind;

static rule_kind planted = RULE_RIGHT;

static void cube_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *x = n->in[0], *gx = hg_grad(c, x);
    const double *xd = x->data, *gy = n->out->grad->data;
    double *g = gx->data;
    for (int64_t i = 0; i < x->numel; i++) {
        double d = 3 * xd[i] * xd[i];
        switch (planted) {
        case RULE_RIGHT: break;
        case RULE_SIGN: d = -d; break;
        case RULE_MISSING_TERM: d = 2 * xd[i] * xd[i]; break; /* a dropped term of the product rule */
        case RULE_OFF_1PCT: d *= 1.01; break;
        }
        g[i] += d * gy[i];
    }
}

static hg_tensor *cube(hg_ctx *c, hg_tensor *x) {
    hg_tensor *y = hg_out(c, x->dtype, x->ndim, x->shape);
    if (!y) return NULL;
    for (int64_t i = 0; i < x->numel; i++) {
        double v = hg_tensor_get(x, i);
        hg_tensor_set(y, i, v * v * v);
    }
    return hg_record_custom(c, "cube", cube_backward, y, 1, &x, NULL);
}

static hg_tensor *f_cube(hg_ctx *c, hg_tensor *const *in, void *user) { return cube(c, in[0]); }

static void test_gradcheck_accepts_right_rule(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_rng r; hg_rng_seed(&r, 1);
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(3, 4), -2, 2);
    planted = RULE_RIGHT;
    GRADCHECK(f_cube, 1, &x, NULL, NULL);
    hg_arena_free(a);
}

static void test_gradcheck_catches_planted_errors(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_rng r; hg_rng_seed(&r, 2);
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(5), 0.5, 2);
    rule_kind kinds[] = {RULE_SIGN, RULE_MISSING_TERM, RULE_OFF_1PCT};
    for (size_t k = 0; k < 3; k++) {
        planted = kinds[k];
        hg_gc_result res;
        assert_int_equal(hg_gradcheck(f_cube, 1, &x, NULL, NULL, &res), 1);
        assert_int_equal(res.failed, 5);
        assert_non_null(strstr(hg_error(), "analytic"));
    }
    planted = RULE_RIGHT;
    hg_arena_free(a);
}

static void test_gradcheck_rejects_float32(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_tensor *x = OK_PTR(hg_tensor_zeros(a, HG_F32, HG_SHAPE(2)));
    assert_int_equal(hg_gradcheck(f_cube, 1, &x, NULL, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "float64"));
    hg_arena_free(a);
}

/* A kink: |x| at 0 is skipped by the kink filter instead of failing. */
static void abs_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *x = n->in[0], *gx = hg_grad(c, x);
    for (int64_t i = 0; i < x->numel; i++) {
        double v = hg_tensor_get(x, i);
        ((double *)gx->data)[i] += (v >= 0 ? 1 : -1) * hg_tensor_get(n->out->grad, i); /* 1 at the kink */
    }
}
static hg_tensor *f_abs(hg_ctx *c, hg_tensor *const *in, void *user) {
    hg_tensor *x = in[0], *y = hg_out(c, HG_F64, x->ndim, x->shape);
    for (int64_t i = 0; i < x->numel; i++) hg_tensor_set(y, i, fabs(hg_tensor_get(x, i)));
    return hg_record_custom(c, "abs", abs_backward, y, 1, &x, NULL);
}
static void test_gradcheck_kink_filter(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_tensor *x = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(3), (double[]){-1, 0, 2}));
    hg_gc_result res;
    assert_int_equal(hg_gradcheck(f_abs, 1, &x, NULL, NULL, &res), 1); /* numeric 0 vs analytic 1 */
    hg_gc_opts o = {.kink = 1e-3};
    assert_int_equal(hg_gradcheck(f_abs, 1, &x, NULL, &o, &res), 0);
    assert_int_equal(res.skipped, 1);
    assert_int_equal(res.checked, 2);
    hg_arena_free(a);
}

static void test_arena_high_water_and_reset(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    void *p = OK_PTR(hg_arena_alloc(a, 1000));
    assert_int_equal((uintptr_t)p % 64, 0);
    size_t m = hg_arena_mark(a);
    OK_PTR(hg_arena_alloc(a, 5000));
    size_t hw = a->high_water;
    hg_arena_release(a, m);
    assert_int_equal(a->used, m);
    OK_PTR(hg_arena_alloc(a, 5000));
    assert_int_equal(a->high_water, hw); /* same allocations, same peak */
    hg_arena_reset(a);
    assert_int_equal(a->used, 0);
    assert_null(hg_arena_alloc(a, 2 << 20)); /* over the reservation: an error, not a crash */
    assert_non_null(strstr(hg_error(), "reservation"));
    hg_arena_free(a);
}

static void test_tensor_errors(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    assert_null(hg_tensor_new(a, HG_F32, 7, (int64_t[]){1, 1, 1, 1, 1, 1, 1}));
    assert_non_null(strstr(hg_error(), "at most 6"));
    assert_null(hg_tensor_new(a, HG_F32, 1, (int64_t[]){-3}));
    assert_non_null(strstr(hg_error(), "negative"));
    hg_arena_free(a);
}

/* Only inputs that require grad get one; a node is recorded only when some input needs it;
 * no-grad mode records nothing; a loss with more than one element is refused. */
static void test_recording_rules(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_arena *a = OK_PTR(hg_arena_new("p", 1 << 20));
    hg_tensor *x = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(2), (double[]){1, 2}));
    hg_tensor *k = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(2), (double[]){3, 4}));
    OK_INT(hg_tensor_requires_grad(a, x));
    hg_tensor *y = OK_PTR(cube(c, k));
    assert_false(y->requires_grad);
    assert_int_equal(c->n_nodes, 0);
    hg_set_grad_enabled(c, false);
    y = OK_PTR(cube(c, x));
    assert_int_equal(c->n_nodes, 0);
    hg_set_grad_enabled(c, true);
    y = OK_PTR(cube(c, x));
    assert_int_equal(c->n_nodes, 1);
    assert_int_equal(hg_backward(c, y), -1);
    assert_non_null(strstr(hg_error(), "one element"));
    hg_tensor *seed = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(2), (double[]){1, 1}));
    OK_INT(hg_backward_with(c, y, seed));
    assert_near(hg_tensor_get(x->grad, 0), 3.0, 1e-12);
    assert_near(hg_tensor_get(x->grad, 1), 12.0, 1e-12);
    /* Gradients accumulate. */
    y = OK_PTR(cube(c, x));
    OK_INT(hg_backward_with(c, y, seed));
    assert_near(hg_tensor_get(x->grad, 1), 24.0, 1e-12);
    hg_tensor_zero_grad(x);
    assert_near(hg_tensor_get(x->grad, 1), 0.0, 0);
    /* Detach cuts the graph. */
    hg_tensor *d = OK_PTR(hg_detach(c, x));
    assert_false(d->requires_grad);
    assert_ptr_equal(d->data, x->data);
    hg_ctx_reset(c);
    assert_int_equal(c->n_nodes, 0);
    assert_null(c->tape);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* A rule that leaves a gradient of the wrong shape is caught after it runs. */
static void bad_shape_backward(hg_ctx *c, hg_node *n) {
    n->in[0]->grad = hg_tensor_zeros(c->step, HG_F64, HG_SHAPE(3));
}
static void test_gradient_shape_is_checked(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_arena *a = OK_PTR(hg_arena_new("p", 1 << 20));
    hg_tensor *x = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(2)));
    x->requires_grad = true; /* no buffer yet: the rule makes a wrong one */
    hg_tensor *y = OK_PTR(hg_out(c, HG_F64, HG_SHAPE(1)));
    y = OK_PTR(hg_record_custom(c, "bad", bad_shape_backward, y, 1, &x, NULL));
    assert_int_equal(hg_backward(c, y), -1);
    assert_non_null(strstr(hg_error(), "backward of bad: gradient of input 0 has shape (3)"));
    hg_ctx_free(c);
    hg_arena_free(a);
}

static void test_rng_reproducible(void **state) {
    hg_rng a, b;
    hg_rng_seed(&a, 42); hg_rng_seed(&b, 42);
    for (int i = 0; i < 100; i++) assert_int_equal(hg_rng_u64(&a), hg_rng_u64(&b));
    double s = 0, s2 = 0; int n = 200000, hits = 0;
    for (int i = 0; i < n; i++) { double z = hg_rng_normal(&a); s += z; s2 += z * z; hits += hg_rng_bernoulli(&a, 0.3); }
    assert_true(fabs(s / n) < 0.01);
    assert_true(fabs(s2 / n - 1) < 0.02);
    assert_true(fabs((double)hits / n - 0.3) < 0.005);
    for (int i = 0; i < 1000; i++) { double u = hg_rng_uniform(&a); assert_true(u >= 0 && u < 1); }
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_gradcheck_accepts_right_rule),
        cmocka_unit_test(test_gradcheck_catches_planted_errors),
        cmocka_unit_test(test_gradcheck_rejects_float32),
        cmocka_unit_test(test_gradcheck_kink_filter),
        cmocka_unit_test(test_arena_high_water_and_reset),
        cmocka_unit_test(test_tensor_errors),
        cmocka_unit_test(test_recording_rules),
        cmocka_unit_test(test_gradient_shape_is_checked),
        cmocka_unit_test(test_rng_reproducible),
    };
    return cmocka_run_group_tests_name("tensor_autograd", tests, NULL, NULL);
}
