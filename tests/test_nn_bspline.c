/* The diffeomorphic B-spline transform: kernel, partition of unity, PyTorch parity of the whole
 * chain (control points, transposed conv, crop, scaling and squaring, sampling at points) and
 * a float64 gradcheck of it. */
#include "testutil.h"
#include "nn/bspline.h"

#define FX "tests/fixtures/nn_bspline/"

static void test_kernel1d_matches_torch_and_sums_to_sigma(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_tensor *ref = load_npy(a, FX "kernel1d.npy", HG_F64);
    double k[64];
    int n = hg_bspline_kernel1d(4, 3, k);
    assert_int_equal(n, ref->numel);
    double s = 0;
    for (int i = 0; i < n; i++) { assert_near(k[i], hg_tensor_get(ref, i), 1e-12); s += k[i]; }
    assert_near(s, 4.0, 1e-12);
    /* Partition of unity at stride sigma: the shifted copies sum to 1 everywhere. */
    n = hg_bspline_kernel1d(8, 3, k);
    assert_int_equal(n, 29);
    for (int i = 0; i < 8; i++) {
        double u = 0;
        for (int j = i; j < n; j += 8) u += k[j];
        assert_near(u, 1.0, 1e-12);
    }
    hg_arena_free(a);
}

/* Constant control points give that constant wherever every control point within the
 * kernel's reach exists (partition of unity in 3-D). With 16 voxels, spacing 4 and a kernel
 * of half-width 6, those are voxels 4..11 of each axis; nearer the border the grid has no
 * control point beyond the image (AirLab's layout) and the sum falls short of 1. */
static void test_constant_control_points_give_constant_flow(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 28, 1 << 28));
    hg_bspline b;
    OK_INT(hg_bspline_init(&b, c->step, HG_F64, (int64_t[]){16, 16, 16}, (int[]){4, 4, 4}, 3));
    assert_int_equal(b.cp[0], 6);
    hg_tensor *cp = OK_PTR(hg_tensor_new(c->step, HG_F64, HG_SHAPE(1, 3, 6, 6, 6)));
    for (int64_t i = 0; i < cp->numel; i++) hg_tensor_set(cp, i, 0.1 * (double)(1 + i / 216));
    hg_tensor *flow = OK_PTR(hg_bspline_dense(c, &b, cp));
    assert_int_equal(flow->shape[2], 16);
    int interior = 0, short_of_one = 0;
    for (int64_t i = 0; i < flow->numel; i++) {
        int64_t x = i % 16, y = i / 16 % 16, z = i / 256 % 16;
        double expect = 0.1 * (double)(1 + i / 4096), got = hg_tensor_get(flow, i);
        if (x >= 4 && x < 12 && y >= 4 && y < 12 && z >= 4 && z < 12) {
            assert_near(got, expect, 1e-12);
            interior++;
        } else {
            short_of_one += got < expect - 1e-9;
        }
    }
    assert_int_equal(interior, 3 * 512);
    assert_true(short_of_one > 0); /* the border really is different: the test sees both */
    hg_ctx_free(c);
}

typedef struct { hg_bspline b; hg_tensor *pts; int steps; } chain_args;

static hg_tensor *chain(hg_ctx *c, hg_tensor *const *in, void *user) {
    chain_args *u = user;
    hg_tensor *cp = hg_bspline_control_points(c, &u->b, in[0]);
    hg_tensor *flow = hg_bspline_dense(c, &u->b, cp);
    hg_tensor *d = hg_scaling_squaring(c, flow, u->steps, u->b.image_grid);
    hg_tensor *pts = hg_reshape(c, u->pts, HG_SHAPE(1, u->pts->shape[0], 3));
    return hg_sample_points3d(c, d, pts, true, HG_PAD_ZEROS);
}

static void test_chain_matches_torch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 28, 1 << 28));
    hg_arena *a = c->step;
    chain_args u = {.steps = 3};
    OK_INT(hg_bspline_init(&u.b, a, HG_F64, (int64_t[]){16, 16, 16}, (int[]){4, 4, 4}, 3));
    hg_tensor *field = load_npy(a, FX "field.npy", HG_F64);
    u.pts = load_npy(a, FX "points.npy", HG_F64);
    hg_tensor *w = load_npy(a, FX "weights.npy", HG_F64);
    OK_INT(hg_tensor_requires_grad(a, field));
    hg_tensor *cp = OK_PTR(hg_bspline_control_points(c, &u.b, field));
    assert_close(cp, load_npy(a, FX "control_points.npy", HG_F64), 1e-10, 1e-12);
    hg_tensor *flow = OK_PTR(hg_bspline_dense(c, &u.b, cp));
    assert_close(flow, load_npy(a, FX "flow.npy", HG_F64), 1e-10, 1e-12);
    hg_tensor *d = OK_PTR(hg_scaling_squaring(c, flow, 3, u.b.image_grid));
    assert_close(d, load_npy(a, FX "disp_field.npy", HG_F64), 1e-10, 1e-12);
    hg_tensor *disp = OK_PTR(hg_sample_points3d(c, d, hg_reshape(c, u.pts, HG_SHAPE(1, 50, 3)), true, HG_PAD_ZEROS));
    assert_close(disp, load_npy(a, FX "disp.npy", HG_F64), 1e-10, 1e-12);
    hg_tensor *seed = OK_PTR(hg_reshape(c, w, HG_SHAPE(1, 50, 3)));
    OK_INT(hg_backward_with(c, disp, seed));
    assert_close(field->grad, load_npy(a, FX "field_grad.npy", HG_F64), 1e-9, 1e-12);
    hg_ctx_free(c);
}

static void test_chain_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 28));
    hg_rng r; hg_rng_seed(&r, 5);
    chain_args u = {.steps = 2};
    OK_INT(hg_bspline_init(&u.b, a, HG_F64, (int64_t[]){8, 8, 8}, (int[]){4, 4, 4}, 3));
    hg_tensor *field = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 3, 8, 8, 8), -0.2, 0.2);
    u.pts = rand_tensor(a, &r, HG_F64, HG_SHAPE(7, 3), -0.7, 0.7);
    hg_gc_opts o = {.max_coords = 200, .kink = 1e-3};
    GRADCHECK(chain, 1, &field, &u, &o);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_kernel1d_matches_torch_and_sums_to_sigma),
        cmocka_unit_test(test_constant_control_points_give_constant_flow),
        cmocka_unit_test(test_chain_matches_torch),
        cmocka_unit_test(test_chain_gradcheck),
    };
    return cmocka_run_group_tests_name("nn_bspline", tests, NULL, NULL);
}
