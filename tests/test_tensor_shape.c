/* Shape ops: views share storage (reshape, leading-axis slice), gradchecks of every op
 * (negative axes, repeated indices), values against index arithmetic, float32 against
 * float64, and errors. */
#include "test_tensor_ops.h"

typedef struct shp_arg {
    int which, axis;
    int ndim;
    int64_t shape[HG_MAX_DIMS];
    int perm[HG_MAX_DIMS];
    int64_t start, stop;
    const int64_t *idx;
    int64_t n;
} shp_arg;
enum { S_RESHAPE, S_PERMUTE, S_SLICE, S_EXPAND, S_INDEX_SELECT, S_GATHER, S_SCATTER_ADD };

static hg_tensor *f_shape(hg_ctx *c, hg_tensor *const *in, void *user) {
    const shp_arg *u = user;
    hg_tensor *x = in[0];
    switch (u->which) {
    case S_RESHAPE: return hg_reshape(c, x, u->ndim, u->shape);
    case S_PERMUTE: return hg_permute(c, x, u->perm);
    case S_SLICE: return hg_slice(c, x, u->axis, u->start, u->stop);
    case S_EXPAND: return hg_expand(c, x, u->ndim, u->shape);
    case S_INDEX_SELECT: return hg_index_select(c, x, u->axis, u->idx, u->n);
    case S_GATHER: return hg_gather(c, x, u->axis, u->idx, u->ndim, u->shape);
    case S_SCATTER_ADD: return hg_scatter_add(c, x, u->axis, u->idx, u->n);
    }
    return NULL;
}

/* Several settings of f_shape checked as one group: user is an array of shp_arg. */
static hg_tensor *f_shape_case(hg_ctx *c, hg_tensor *const *in, void *user, int which) {
    return f_shape(c, in, &((shp_arg *)user)[which]);
}
static const int first4[] = {0, 1, 2, 3};

static void test_reshape_is_a_view(void **state) {
    fx F = fx_new(1);
    hg_tensor *x = RAND(&F, -1, 1, 2, 3, 4);
    OK_INT(hg_tensor_requires_grad(F.a, x));
    hg_tensor *y = OK_PTR(hg_reshape(F.c, x, HG_SHAPE(4, -1)));
    assert_ptr_equal(y->data, x->data);
    assert_int_equal(y->shape[1], 6);
    assert_int_equal(F.c->n_nodes, 1);
    shp_arg u = {.which = S_RESHAPE, .ndim = 2, .shape = {6, 4}};
    check_op_opts("reshape", f_shape, 1, &x, &u, NULL);
    /* the gradient goes through the view to the input, reshaped back */
    hg_tensor *w = RAND(&F, -1, 1, 4, 6);
    OK_INT(hg_backward(F.c, OK_PTR(hg_sum(F.c, OK_PTR(hg_mul(F.c, y, w))))));
    for (int i = 0; i < 24; i++) assert_near(hg_tensor_get(x->grad, i), hg_tensor_get(w, i), 0);
    fx_free(&F);
}

static void test_slice_views_and_copies(void **state) {
    fx F = fx_new(2);
    hg_tensor *x = RAND(&F, -1, 1, 5, 3, 4);
    hg_tensor *lead = OK_PTR(hg_slice(F.c, x, 0, 1, 4));
    assert_ptr_equal(lead->data, (double *)x->data + 12); /* leading axis: a view */
    assert_int_equal(lead->shape[0], 3);
    hg_tensor *mid = OK_PTR(hg_slice(F.c, x, -2, 1, -1)); /* axis 1, [1, 2) */
    assert_int_equal(mid->shape[1], 1);
    for (int i = 0; i < 5; i++)
        for (int k = 0; k < 4; k++) assert_near(hg_tensor_get(mid, i * 4 + k), hg_tensor_get(x, (i * 3 + 1) * 4 + k), 0);
    shp_arg cases[] = {{.which = S_SLICE, .axis = 0, .start = 1, .stop = 4},
                       {.which = S_SLICE, .axis = 1, .start = 0, .stop = 2},
                       {.which = S_SLICE, .axis = 2, .start = 1, .stop = 4},
                       {.which = S_SLICE, .axis = -1, .start = -3, .stop = 4}};
    const char *names[] = {"slice axis 0", "slice axis 1", "slice axis 2", "slice axis -1 from -3"};
    check_ops("slice", f_shape_case, cases, 4, first4, names, 1, &x, NULL);
    /* a leading-axis slice of a tensor whose leading dims are 1 is still a view */
    hg_tensor *y = RAND(&F, -1, 1, 1, 6, 2);
    assert_ptr_equal(OK_PTR(hg_slice(F.c, y, 1, 2, 5))->data, (double *)y->data + 4);
    fx_free(&F);
}

static void test_permute(void **state) {
    fx F = fx_new(3);
    hg_tensor *x = RAND(&F, -1, 1, 2, 3, 4);
    shp_arg u = {.which = S_PERMUTE, .perm = {2, 0, 1}};
    hg_tensor *y = OK_PTR(f_shape(F.c, &x, &u));
    assert_int_equal(y->shape[0], 4);
    assert_int_equal(y->shape[1], 2);
    assert_int_equal(y->shape[2], 3);
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 3; j++)
            for (int k = 0; k < 4; k++)
                assert_near(hg_tensor_get(y, (k * 2 + i) * 3 + j), hg_tensor_get(x, (i * 3 + j) * 4 + k), 0);
    shp_arg cases[] = {u, {.which = S_PERMUTE, .perm = {-1, 1, 0}}};
    const char *names[] = {"permute (2, 0, 1)", "permute (-1, 1, 0)"};
    check_ops("permute", f_shape_case, cases, 2, first4, names, 1, &x, NULL);
    fx_free(&F);
}

static hg_tensor *f_concat(hg_ctx *c, hg_tensor *const *in, void *u) { return hg_concat(c, 3, in, *(int *)u); }

static void test_concat_split(void **state) {
    fx F = fx_new(4);
    hg_tensor *in[3] = {RAND(&F, -1, 1, 2, 1, 3), RAND(&F, -1, 1, 2, 4, 3), RAND(&F, -1, 1, 2, 2, 3)};
    int axis = 1;
    hg_tensor *y = OK_PTR(hg_concat(F.c, 3, in, axis));
    assert_int_equal(y->shape[1], 7);
    assert_near(hg_tensor_get(y, (1 * 7 + 5) * 3 + 2), hg_tensor_get(in[2], (1 * 2 + 0) * 3 + 2), 0);
    check_op_opts("concat", f_concat, 3, in, &axis, NULL);
    axis = -2;
    check_op_opts("concat -2", f_concat, 3, in, &axis, NULL);
    hg_tensor *same[3] = {RAND(&F, -1, 1, 2, 3), RAND(&F, -1, 1, 2, 3), RAND(&F, -1, 1, 2, 3)};
    for (axis = 0; axis < 2; axis++) check_op_opts("concat same", f_concat, 3, same, &axis, NULL);
    /* split undoes concat */
    hg_tensor *parts[3];
    OK_INT(hg_split(F.c, y, 1, 3, (int64_t[]){1, 4, 2}, parts));
    for (int k = 0; k < 3; k++) assert_close(parts[k], in[k], 0, 0);
    assert_int_equal(hg_split(F.c, y, 1, 2, (int64_t[]){1, 4}, parts), -1);
    assert_non_null(strstr(hg_error(), "split: 2 pieces of total size 5 do not cover axis 1 of (2, 7, 3)"));
    assert_null(parts[0]);
    fx_free(&F);
}

/* split's pieces are slices: the gradient of the pieces used reaches the input. */
static hg_tensor *f_split_use(hg_ctx *c, hg_tensor *const *in, void *u) {
    hg_tensor *p[3];
    if (hg_split(c, in[0], -1, 3, (int64_t[]){2, 1, 3}, p)) return NULL;
    /* piece 1 unused: its part of the gradient stays 0 */
    return hg_concat(c, 2, (hg_tensor *[]){hg_mul(c, p[0], p[0]), hg_exp(c, p[2])}, -1);
}
static void test_split_gradcheck(void **state) {
    fx F = fx_new(5);
    hg_tensor *x = RAND(&F, -1, 1, 3, 6);
    check_op(f_split_use, 1, &x, NULL);
    fx_free(&F);
}

static void test_expand(void **state) {
    fx F = fx_new(6);
    hg_tensor *x = RAND(&F, -1, 1, 3, 1);
    shp_arg u = {.which = S_EXPAND, .ndim = 3, .shape = {2, 3, 4}};
    hg_tensor *y = OK_PTR(f_shape(F.c, &x, &u));
    for (int i = 0; i < 24; i++) assert_near(hg_tensor_get(y, i), hg_tensor_get(x, i / 4 % 3), 0);
    shp_arg cases[] = {u, {.which = S_EXPAND, .ndim = 2, .shape = {-1, 5}}};
    const char *names[] = {"expand to (2, 3, 4)", "expand to (-1, 5)"};
    check_ops("expand", f_shape_case, cases, 2, first4, names, 1, &x, NULL);
    hg_tensor *s = RAND(&F, -1, 1, 1);
    shp_arg big = {.which = S_EXPAND, .ndim = 2, .shape = {300, 200}};
    check_f32_forward("expand big", f_shape, 1, &s, &big, 1e-7);
    fx_free(&F);
}

static void test_index_ops(void **state) {
    fx F = fx_new(7);
    hg_tensor *x = RAND(&F, -1, 1, 3, 4, 2);
    const int64_t idx[] = {3, 0, 3, 1, 3}; /* repeats: gradients add up */
    shp_arg sel = {.which = S_INDEX_SELECT, .axis = 1, .idx = idx, .n = 5};
    hg_tensor *y = OK_PTR(f_shape(F.c, &x, &sel));
    assert_int_equal(y->shape[1], 5);
    for (int o = 0; o < 3; o++)
        for (int k = 0; k < 5; k++)
            for (int i = 0; i < 2; i++)
                assert_near(hg_tensor_get(y, (o * 5 + k) * 2 + i), hg_tensor_get(x, (o * 4 + idx[k]) * 2 + i), 0);

    /* scatter_add along axis 1 of size 4 into 3 slots (slot 1 gets two rows, slot 0 none) */
    const int64_t into[] = {2, 1, 1, 2};
    shp_arg sc = {.which = S_SCATTER_ADD, .axis = -2, .idx = into, .n = 3};
    hg_tensor *z = OK_PTR(f_shape(F.c, &x, &sc));
    assert_int_equal(z->shape[1], 3);
    for (int o = 0; o < 3; o++)
        for (int i = 0; i < 2; i++) {
            assert_near(hg_tensor_get(z, (o * 3 + 0) * 2 + i), 0, 0);
            assert_near(hg_tensor_get(z, (o * 3 + 1) * 2 + i),
                        hg_tensor_get(x, (o * 4 + 1) * 2 + i) + hg_tensor_get(x, (o * 4 + 2) * 2 + i), 1e-15);
        }
    shp_arg cases[] = {sel, {.which = S_INDEX_SELECT, .axis = -3, .idx = (const int64_t[]){2, 2, 0}, .n = 3}, sc};
    const char *names[] = {"index_select axis 1", "index_select axis -3", "scatter_add axis -2"};
    check_ops("index ops", f_shape_case, cases, 3, first4, names, 1, &x, NULL);
    fx_free(&F);
}

/* torch.gather: out[i][j][k] = x[i][idx[i][j][k]][k] along axis 1, idx smaller than x. */
static void test_gather(void **state) {
    fx F = fx_new(8);
    hg_tensor *x = RAND(&F, -1, 1, 3, 4, 5);
    int64_t idx[2 * 6 * 3];
    for (int e = 0; e < 36; e++) idx[e] = (int64_t)hg_rng_below(&F.r, 4);
    shp_arg g = {.which = S_GATHER, .axis = 1, .ndim = 3, .shape = {2, 6, 3}, .idx = idx};
    hg_tensor *y = OK_PTR(f_shape(F.c, &x, &g));
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 6; j++)
            for (int k = 0; k < 3; k++) {
                int64_t e = (i * 6 + j) * 3 + k;
                assert_near(hg_tensor_get(y, e), hg_tensor_get(x, (i * 4 + idx[e]) * 5 + k), 0);
            }
    int64_t idx2[3 * 4 * 2];
    for (int e = 0; e < 24; e++) idx2[e] = (int64_t)hg_rng_below(&F.r, 5);
    shp_arg last = {.which = S_GATHER, .axis = -1, .ndim = 3, .shape = {3, 4, 2}, .idx = idx2};
    shp_arg cases[] = {g, last};
    const char *names[] = {"gather axis 1", "gather axis -1"};
    check_ops("gather", f_shape_case, cases, 2, first4, names, 1, &x, NULL);
    fx_free(&F);
}

static void test_errors(void **state) {
    fx F = fx_new(9);
    hg_tensor *x = RAND(&F, -1, 1, 2, 3), *y32 = to_f32(F.a, RAND(&F, -1, 1, 2, 3));
    EXPECT_FAIL(hg_reshape(F.c, x, HG_SHAPE(4, 2)), "reshape: (2, 3) has 6 elements, the new shape 8");
    EXPECT_FAIL(hg_reshape(F.c, x, HG_SHAPE(-1, 4)), "reshape: cannot infer dim 0");
    EXPECT_FAIL(hg_reshape(F.c, x, HG_SHAPE(-1, -1)), "only one -1");
    EXPECT_FAIL(hg_permute(F.c, x, (int[]){0, 0}), "permute: entry 1 (0) of the permutation is repeated");
    EXPECT_FAIL(hg_permute(F.c, x, (int[]){0, 2}), "out of range");
    EXPECT_FAIL(hg_slice(F.c, x, 1, 2, 5), "slice: [2, 5) out of range for axis 1 of (2, 3)");
    EXPECT_FAIL(hg_slice(F.c, x, 2, 0, 1), "slice: axis 2 out of range");
    EXPECT_FAIL(hg_concat(F.c, 2, (hg_tensor *[]){x, y32}, 0), "concat: dtype mismatch");
    EXPECT_FAIL(hg_concat(F.c, 2, (hg_tensor *[]){x, RAND(&F, 0, 1, 2, 4)}, 0),
                "concat: tensor 1 has shape (2, 4), tensor 0 (2, 3): only axis 0 may differ");
    EXPECT_FAIL(hg_concat(F.c, 0, NULL, 0), "concat: needs at least one tensor");
    EXPECT_FAIL(hg_expand(F.c, x, HG_SHAPE(2, 4)), "expand: cannot expand (2, 3) to size 4 in dim 1");
    EXPECT_FAIL(hg_expand(F.c, x, HG_SHAPE(3)), "expand: cannot expand (2, 3) to 1 dims");
    EXPECT_FAIL(hg_index_select(F.c, x, 1, (int64_t[]){0, 3}, 2),
                "index_select: index 3 (entry 1) out of range [0, 3) for axis 1 of (2, 3)");
    EXPECT_FAIL(hg_index_select(F.c, x, 1, (int64_t[]){-1}, 1), "index_select: index -1");
    EXPECT_FAIL(hg_scatter_add(F.c, x, 0, (int64_t[]){0, 5}, 2), "scatter_add: index 5 (entry 1) out of range [0, 2)");
    EXPECT_FAIL(hg_gather(F.c, x, 1, (int64_t[]){0, 1, 7, 0}, HG_SHAPE(2, 2)), "gather: index 7 (entry 2)");
    EXPECT_FAIL(hg_gather(F.c, x, 1, (int64_t[]){0, 0, 0}, HG_SHAPE(3, 1)), "gather: index shape must have 2 dims");
    EXPECT_FAIL(hg_gather(F.c, x, 4, (int64_t[]){0}, HG_SHAPE(1, 1)), "gather: axis 4 out of range");
    EXPECT_NULL_PROPAGATES(hg_reshape(F.c, NULL, HG_SHAPE(2)));
    EXPECT_NULL_PROPAGATES(hg_permute(F.c, NULL, (int[]){0}));
    EXPECT_NULL_PROPAGATES(hg_slice(F.c, NULL, 0, 0, 1));
    EXPECT_NULL_PROPAGATES(hg_concat(F.c, 2, (hg_tensor *[]){x, NULL}, 0));
    EXPECT_NULL_PROPAGATES(hg_expand(F.c, NULL, HG_SHAPE(2)));
    EXPECT_NULL_PROPAGATES(hg_index_select(F.c, NULL, 0, (int64_t[]){0}, 1));
    EXPECT_NULL_PROPAGATES(hg_gather(F.c, NULL, 0, (int64_t[]){0}, HG_SHAPE(1)));
    EXPECT_NULL_PROPAGATES(hg_scatter_add(F.c, NULL, 0, (int64_t[]){0}, 1));
    hg_tensor *parts[2];
    hg_clear_error();
    assert_int_equal(hg_split(F.c, NULL, 0, 2, (int64_t[]){1, 1}, parts), -1);
    assert_string_equal(hg_error(), "");
    fx_free(&F);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_reshape_is_a_view),
        cmocka_unit_test(test_slice_views_and_copies),
        cmocka_unit_test(test_permute),
        cmocka_unit_test(test_concat_split),
        cmocka_unit_test(test_split_gradcheck),
        cmocka_unit_test(test_expand),
        cmocka_unit_test(test_index_ops),
        cmocka_unit_test(test_gather),
        cmocka_unit_test(test_errors),
    };
    return cmocka_run_group_tests_name("tensor_shape", tests, NULL, NULL);
}
