/* nn/grid_sample.c: grid_sample3d, sample_points3d, affine_grid3d, identity_grid3d.
 * Float64 gradchecks for every align/padding mode with points inside, outside and across the
 * border; the one-sided gradients PyTorch gives on voxel boundaries; PyTorch fixtures
 * (tests/fixtures/nn_layers.py) in float32; error cases. */
#include "testutil.h"
#include "nn/nn.h"

#define FIX "tests/fixtures/nn_layers/"

static hg_tensor *fixture(hg_arena *a, const char *name) {
    char path[256];
    snprintf(path, sizeof path, FIX "%s.npy", name);
    return load_npy(a, path, HG_F32);
}
static hg_tensor *fixture2(hg_arena *a, const char *tag, const char *name) {
    char s[128];
    snprintf(s, sizeof s, "%s_%s", tag, name);
    return fixture(a, s);
}

typedef struct gs_mode { bool align; hg_padding pad; } gs_mode;
static const gs_mode all_modes[4] = {{true, HG_PAD_ZEROS}, {true, HG_PAD_BORDER},
                                     {false, HG_PAD_ZEROS}, {false, HG_PAD_BORDER}};

static hg_tensor *f_grid_sample(hg_ctx *c, hg_tensor *const *in, void *user) {
    const gs_mode *m = user;
    return hg_grid_sample3d(c, in[0], in[1], m->align, m->pad);
}
static hg_tensor *f_sample_points(hg_ctx *c, hg_tensor *const *in, void *user) {
    const gs_mode *m = user;
    return hg_sample_points3d(c, in[0], in[1], m->align, m->pad);
}

/* Random points over [-1.4, 1.4]^3: inside, partly outside (one corner layer in), wholly
 * outside, and (border) clamped. Trilinear is linear along each axis inside a cell, so the
 * kink filter only ever skips coordinates within eps of a cell boundary. */
static void test_grid_sample_gradcheck_all_modes(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_rng r; hg_rng_seed(&r, 11);
    hg_tensor *vol = rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 2, 3, 4, 5), -1, 1);
    hg_tensor *grid = rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 2, 3, 2, 3), -1.4, 1.4);
    for (int m = 0; m < 4; m++) {
        gs_mode mode = all_modes[m];
        hg_gc_opts o = {.eps = 1e-6, .atol = 1e-8, .rtol = 1e-6, .kink = 1e-4};
        hg_gc_result res;
        if (hg_gradcheck(f_grid_sample, 2, (hg_tensor *[]){vol, grid}, &mode, &o, &res) != 0)
            fail_msg("gradcheck grid_sample3d (align %d, pad %d): %s", mode.align, mode.pad, hg_error());
        assert_int_equal(res.checked + res.skipped, 240 + 72);
        assert_true(res.skipped <= 2); /* random points are not on cell boundaries */
    }
    hg_arena_free(a);
}

static void test_sample_points_gradcheck_all_modes(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_rng r; hg_rng_seed(&r, 12);
    hg_tensor *vol = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 3, 4, 3, 5), -1, 1);
    hg_tensor *pts = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 17, 3), -1.3, 1.3);
    for (int m = 0; m < 4; m++) {
        gs_mode mode = all_modes[m];
        hg_gc_opts o = {.kink = 1e-4};
        GRADCHECK(f_sample_points, 2, ((hg_tensor *[]){vol, pts}), &mode, &o);
    }
    hg_arena_free(a);
}

/* sample_points is grid_sample on a (N,1,1,P,3) grid with the output transposed to (N,P,C). */
static void test_sample_points_is_grid_sample(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 13);
    hg_tensor *vol = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(2, 3, 4, 5, 6), -1, 1);
    hg_tensor *pts = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(2, 10, 3), -1.2, 1.2);
    hg_tensor *grid = hg_tensor_wrap(c->step, HG_F64, HG_SHAPE(2, 1, 1, 10, 3), pts->data);
    for (int m = 0; m < 4; m++) {
        hg_tensor *s = OK_PTR(hg_sample_points3d(c, vol, pts, all_modes[m].align, all_modes[m].pad));
        hg_tensor *g = OK_PTR(hg_grid_sample3d(c, vol, grid, all_modes[m].align, all_modes[m].pad));
        assert_int_equal(s->ndim, 3);
        assert_int_equal(s->shape[1], 10);
        assert_int_equal(s->shape[2], 3);
        for (int64_t n = 0; n < 2; n++)
            for (int64_t p = 0; p < 10; p++)
                for (int64_t ch = 0; ch < 3; ch++)
                    assert_near(hg_tensor_get(s, (n * 10 + p) * 3 + ch), hg_tensor_get(g, (n * 3 + ch) * 10 + p), 0);
    }
    hg_ctx_free(c);
}

/* Analytic d out / d grid at one point, through the tape. */
static double grid_grad_at(hg_ctx *c, hg_tensor *vol, double xyz[3], int axis, bool align, hg_padding pad) {
    hg_tensor *pts = hg_tensor_from(c->step, HG_F64, HG_SHAPE(1, 1, 3), xyz);
    hg_tensor_requires_grad(c->step, pts);
    hg_tensor *out = hg_sample_points3d(c, vol, pts, align, pad);
    if (!out || hg_backward(c, out)) fail_msg("sample_points3d: %s", hg_error());
    return hg_tensor_get(pts->grad, axis);
}
static double value_at(hg_ctx *c, hg_tensor *vol, double xyz[3], bool align, hg_padding pad) {
    hg_tensor *pts = hg_tensor_from(c->step, HG_F64, HG_SHAPE(1, 1, 3), xyz);
    hg_tensor *out = hg_sample_points3d(c, vol, pts, align, pad);
    if (!out) fail_msg("sample_points3d: %s", hg_error());
    return hg_tensor_item(out);
}

/* On a cell boundary (integer pix) PyTorch's floor puts the point in the cell to the right,
 * so the grid gradient is the right-hand slope; border padding gives 0 where it clamps,
 * including exactly at the end voxels (pix <= 0 or >= size - 1). */
static void test_boundary_points_like_pytorch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 14);
    hg_tensor *vol = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(1, 1, 5, 5, 5), -1, 1);
    const double h = 1e-7;
    /* align_corners, 5 voxels: pix = 2 (c + 1); c = -0.5 is pix 1, c = 1 is pix 4 (the end) */
    for (int axis = 0; axis < 3; axis++) {
        double p[3] = {0.13, -0.31, 0.27};
        p[axis] = -0.5;
        double right_slope;
        { double q[3] = {p[0], p[1], p[2]}; q[axis] += h;
          right_slope = (value_at(c, vol, q, true, HG_PAD_ZEROS) - value_at(c, vol, p, true, HG_PAD_ZEROS)) / h; }
        assert_near(grid_grad_at(c, vol, p, axis, true, HG_PAD_ZEROS), right_slope, 1e-6);
        assert_near(grid_grad_at(c, vol, p, axis, true, HG_PAD_BORDER), right_slope, 1e-6);
        /* the last voxel centre: zeros takes the slope towards the zero outside, border 0 */
        p[axis] = 1.0;
        double q[3] = {p[0], p[1], p[2]}; q[axis] += h;
        double out_slope = (value_at(c, vol, q, true, HG_PAD_ZEROS) - value_at(c, vol, p, true, HG_PAD_ZEROS)) / h;
        assert_near(grid_grad_at(c, vol, p, axis, true, HG_PAD_ZEROS), out_slope, 1e-6);
        assert_true(fabs(out_slope) > 1e-3);
        assert_near(grid_grad_at(c, vol, p, axis, true, HG_PAD_BORDER), 0, 0);
        p[axis] = -1.0; /* pix 0: border clamps (gradient 0), zeros takes the inner slope */
        double q2[3] = {p[0], p[1], p[2]}; q2[axis] += h;
        double in_slope = (value_at(c, vol, q2, true, HG_PAD_ZEROS) - value_at(c, vol, p, true, HG_PAD_ZEROS)) / h;
        assert_near(grid_grad_at(c, vol, p, axis, true, HG_PAD_ZEROS), in_slope, 1e-6);
        assert_near(grid_grad_at(c, vol, p, axis, true, HG_PAD_BORDER), 0, 0);
        /* align_corners false: pix = ((c + 1) 5 - 1) / 2; c = -0.2 is pix 1.5, c = 0 pix 2 */
        p[axis] = 0.0;
        double q3[3] = {p[0], p[1], p[2]}; q3[axis] += h;
        double s3 = (value_at(c, vol, q3, false, HG_PAD_ZEROS) - value_at(c, vol, p, false, HG_PAD_ZEROS)) / h;
        assert_near(grid_grad_at(c, vol, p, axis, false, HG_PAD_ZEROS), s3, 1e-6);
    }
    /* values: the voxel centre itself at integer pix, zero far outside (zeros), the edge
     * voxel far outside (border) */
    double centre[3] = {-0.5, 0.0, 0.5}; /* pix (1, 2, 3) */
    assert_near(value_at(c, vol, centre, true, HG_PAD_ZEROS), hg_tensor_get(vol, (3 * 5 + 2) * 5 + 1), 1e-15);
    double far[3] = {3.0, -7.0, 0.0};
    assert_near(value_at(c, vol, far, true, HG_PAD_ZEROS), 0, 0);
    assert_near(value_at(c, vol, far, true, HG_PAD_BORDER), hg_tensor_get(vol, (2 * 5 + 0) * 5 + 4), 1e-15);
    hg_ctx_free(c);
}

/* Half a voxel outside: trilinear blends with zero (zeros) or repeats the edge (border). */
static void test_outside_blend(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *vol = OK_PTR(hg_tensor_zeros(c->step, HG_F64, HG_SHAPE(1, 1, 1, 1, 3)));
    hg_tensor_set(vol, 0, 2.0); hg_tensor_set(vol, 1, 4.0); hg_tensor_set(vol, 2, 8.0);
    /* align_corners true, W = 3: pix = c + 1; c = -1.5 is pix -0.5; on D = H = 1 any c is pix 0 */
    double p[3] = {-1.5, 0.3, -0.7};
    assert_near(value_at(c, vol, p, true, HG_PAD_ZEROS), 1.0, 1e-15);
    assert_near(value_at(c, vol, p, true, HG_PAD_BORDER), 2.0, 1e-15);
    /* align_corners false, W = 3: pix = (3 (c + 1) - 1) / 2; c = 1 is pix 2.5 */
    double q[3] = {1.0, 0.0, 0.0};
    /* D = H = 1 with align false: pix = 0 at c = 0 */
    assert_near(value_at(c, vol, q, false, HG_PAD_ZEROS), 4.0, 1e-15);
    assert_near(value_at(c, vol, q, false, HG_PAD_BORDER), 8.0, 1e-15);
    hg_ctx_free(c);
}

/* The identity grid samples every voxel centre exactly, in both align modes. */
static void test_identity_grid_reproduces_volume(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 15);
    hg_tensor *vol = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(1, 2, 4, 5, 6), -1, 1);
    for (int m = 0; m < 4; m++) {
        hg_tensor *g = OK_PTR(hg_identity_grid3d(c, HG_F64, 4, 5, 6, all_modes[m].align));
        assert_int_equal(g->ndim, 5);
        assert_int_equal(g->shape[0], 1);
        assert_int_equal(g->shape[4], 3);
        assert_false(g->requires_grad);
        hg_tensor *out = OK_PTR(hg_grid_sample3d(c, vol, g, all_modes[m].align, all_modes[m].pad));
        assert_close(out, vol, 0, 1e-12);
    }
    hg_ctx_free(c);
}

static hg_tensor *f_affine(hg_ctx *c, hg_tensor *const *in, void *user) {
    const int64_t *s = user; /* D, H, W, align */
    return hg_affine_grid3d(c, in[0], s[0], s[1], s[2], s[3] != 0);
}

static void test_affine_grid_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_rng r; hg_rng_seed(&r, 16);
    hg_tensor *theta = rand_tensor(a, &r, HG_F64, HG_SHAPE(2, 3, 4), -1, 1);
    int64_t sizes[4][4] = {{3, 4, 5, 1}, {3, 4, 5, 0}, {1, 2, 3, 1}, {2, 1, 3, 0}};
    for (int k = 0; k < 4; k++) GRADCHECK(f_affine, 1, &theta, sizes[k], NULL);
    hg_arena_free(a);
}

/* affine_grid with the identity theta is the identity grid, exactly. */
static void test_affine_identity_matches_identity_grid(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *theta = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 3, 4)));
    for (int i = 0; i < 3; i++) hg_tensor_set(theta, i * 4 + i, 1);
    for (int al = 0; al < 2; al++) {
        hg_tensor *g1 = OK_PTR(hg_affine_grid3d(c, theta, 7, 4, 9, al));
        hg_tensor *g2 = OK_PTR(hg_identity_grid3d(c, HG_F32, 7, 4, 9, al));
        assert_close(g1, g2, 0, 0);
    }
    hg_ctx_free(c);
}

/* ---- PyTorch parity (float32) ------------------------------------------------------------ */

static void run_gs_fixture(const char *tag, bool align, hg_padding pad) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_arena *a = c->step;
    hg_tensor *vol = fixture2(a, tag, "vol"), *grid = fixture2(a, tag, "grid");
    hg_tensor *gy = fixture2(a, tag, "gy"), *y = fixture2(a, tag, "y");
    hg_tensor *gvol = fixture2(a, tag, "gvol"), *ggrid = fixture2(a, tag, "ggrid");
    OK_INT(hg_tensor_requires_grad(a, vol));
    OK_INT(hg_tensor_requires_grad(a, grid));
    hg_tensor *out = OK_PTR(hg_grid_sample3d(c, vol, grid, align, pad));
    assert_close(out, y, 1e-4, 1e-6);
    OK_INT(hg_backward_with(c, out, gy));
    assert_close(vol->grad, gvol, 1e-4, 1e-5);
    assert_close(grid->grad, ggrid, 1e-4, 1e-5);
    hg_ctx_free(c);
}
static void test_grid_sample_pytorch_ac_zeros(void **state) { run_gs_fixture("gs_ac_zeros", true, HG_PAD_ZEROS); }
static void test_grid_sample_pytorch_ac_border(void **state) { run_gs_fixture("gs_ac_border", true, HG_PAD_BORDER); }
static void test_grid_sample_pytorch_nac_zeros(void **state) { run_gs_fixture("gs_nac_zeros", false, HG_PAD_ZEROS); }
static void test_grid_sample_pytorch_nac_border(void **state) { run_gs_fixture("gs_nac_border", false, HG_PAD_BORDER); }

static void test_sample_points_pytorch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_arena *a = c->step;
    hg_tensor *vol = fixture(a, "sp_vol"), *pts = fixture(a, "sp_pts");
    OK_INT(hg_tensor_requires_grad(a, vol));
    OK_INT(hg_tensor_requires_grad(a, pts));
    hg_tensor *out = OK_PTR(hg_sample_points3d(c, vol, pts, true, HG_PAD_ZEROS));
    assert_close(out, fixture(a, "sp_y"), 1e-4, 1e-6);
    OK_INT(hg_backward_with(c, out, fixture(a, "sp_gy")));
    assert_close(vol->grad, fixture(a, "sp_gvol"), 1e-4, 1e-5);
    assert_close(pts->grad, fixture(a, "sp_gpts"), 1e-4, 1e-5);
    hg_ctx_free(c);
}

static void test_affine_grid_pytorch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_arena *a = c->step;
    const char *tags[4] = {"ag_ac_a", "ag_ac_b", "ag_nac_a", "ag_nac_b"};
    const int64_t size[2][3] = {{4, 5, 6}, {1, 3, 2}};
    for (int k = 0; k < 4; k++) {
        hg_tensor *theta = fixture(a, "ag_theta");
        OK_INT(hg_tensor_requires_grad(a, theta));
        bool align = k < 2;
        const int64_t *s = size[k % 2];
        hg_tensor *g = OK_PTR(hg_affine_grid3d(c, theta, s[0], s[1], s[2], align));
        assert_close(g, fixture2(a, tags[k], "y"), 1e-5, 1e-6);
        OK_INT(hg_backward_with(c, g, fixture2(a, tags[k], "gy")));
        assert_close(theta->grad, fixture2(a, tags[k], "gtheta"), 1e-4, 1e-5);
    }
    hg_ctx_free(c);
}

/* ---- errors ------------------------------------------------------------------------------- */

static void test_errors(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *vol = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 2, 3, 3, 3)));
    hg_tensor *grid = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 2, 2, 2, 3)));
    hg_tensor *grid2 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 2, 2, 2, 2)));
    hg_tensor *gridN = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 2, 2, 2, 3)));
    hg_tensor *grid64 = OK_PTR(hg_tensor_zeros(c->step, HG_F64, HG_SHAPE(1, 2, 2, 2, 3)));
    hg_tensor *vol4 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 3, 3, 3)));
    assert_null(hg_grid_sample3d(c, vol, grid2, true, HG_PAD_ZEROS));
    assert_non_null(strstr(hg_error(), "grid must be (N,Do,Ho,Wo,3)"));
    assert_null(hg_grid_sample3d(c, vol, gridN, true, HG_PAD_ZEROS));
    assert_non_null(strstr(hg_error(), "N = 1"));
    assert_null(hg_grid_sample3d(c, vol, grid64, true, HG_PAD_ZEROS));
    assert_non_null(strstr(hg_error(), "float64"));
    assert_null(hg_grid_sample3d(c, vol4, grid, true, HG_PAD_ZEROS));
    assert_non_null(strstr(hg_error(), "(N,C,D,H,W)"));
    assert_null(hg_grid_sample3d(c, vol, grid, true, (hg_padding)7));
    assert_non_null(strstr(hg_error(), "padding"));
    hg_tensor_set(grid, 5, NAN);
    assert_null(hg_grid_sample3d(c, vol, grid, true, HG_PAD_BORDER));
    assert_non_null(strstr(hg_error(), "NaN"));
    hg_tensor_set(grid, 5, INFINITY);
    assert_null(hg_grid_sample3d(c, vol, grid, false, HG_PAD_ZEROS));
    assert_non_null(strstr(hg_error(), "Inf"));
    for (int m = 0; m < 4; m++) { /* huge but finite (the pixel coordinate overflows float): outside */
        hg_tensor_set(grid, 5, m % 2 ? -3.0e38 : 3.0e38);
        hg_tensor *o = OK_PTR(hg_grid_sample3d(c, vol, grid, all_modes[m].align, all_modes[m].pad));
        for (int64_t i = 0; i < o->numel; i++) assert_true(isfinite(hg_tensor_get(o, i)));
    }
    hg_tensor *pts = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 4, 2)));
    assert_null(hg_sample_points3d(c, vol, pts, true, HG_PAD_ZEROS));
    assert_non_null(strstr(hg_error(), "pts must be (N,P,3)"));
    assert_null(hg_grid_sample3d(c, NULL, grid, true, HG_PAD_ZEROS));
    assert_null(hg_sample_points3d(c, vol, NULL, true, HG_PAD_ZEROS));
    hg_tensor *theta = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 3, 3)));
    assert_null(hg_affine_grid3d(c, theta, 2, 2, 2, true));
    assert_non_null(strstr(hg_error(), "(N,3,4)"));
    hg_tensor *theta2 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 3, 4)));
    assert_null(hg_affine_grid3d(c, theta2, 0, 2, 2, true));
    assert_non_null(strstr(hg_error(), "grid size"));
    assert_null(hg_identity_grid3d(c, HG_F32, 2, -1, 2, true));
    assert_null(hg_affine_grid3d(c, NULL, 2, 2, 2, true));
    hg_ctx_free(c);
}

/* The backward scatters many points into few voxels (collisions everywhere): g vol, g pts and
 * the affine grid's g theta are equal bit for bit on 1, 2 and 3 threads. */
static hg_tensor *f_sample_zeros(hg_ctx *c, hg_tensor *const *in, void *user) {
    return hg_sample_points3d(c, in[0], in[1], true, HG_PAD_ZEROS);
}
static hg_tensor *f_grid_border(hg_ctx *c, hg_tensor *const *in, void *user) {
    return hg_grid_sample3d(c, in[0], in[1], false, HG_PAD_BORDER);
}
static hg_tensor *f_affine_big(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_affine_grid3d(c, in[0], 40, 36, 44, false); }
static void test_backward_thread_invariant(void **state) {
    for (int dt = 0; dt < 2; dt++) {
        const hg_dtype t = dt ? HG_F32 : HG_F64;
        hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 26));
        hg_rng r; hg_rng_seed(&r, 21);
        hg_tensor *vol = rand_tensor(a, &r, t, HG_SHAPE(1, 3, 12, 10, 11), -1, 1);
        hg_tensor *pts = rand_tensor(a, &r, t, HG_SHAPE(1, 30000, 3), -1.1, 1.1);
        assert_thread_invariant("sample_points3d", f_sample_zeros, 2, (hg_tensor *[]){vol, pts}, NULL);
        hg_tensor *grid = rand_tensor(a, &r, t, HG_SHAPE(1, 16, 20, 24, 3), -1.1, 1.1);
        assert_thread_invariant("grid_sample3d", f_grid_border, 2, (hg_tensor *[]){vol, grid}, NULL);
        hg_tensor *theta = rand_tensor(a, &r, t, HG_SHAPE(2, 3, 4), -1, 1);
        assert_thread_invariant("affine_grid3d", f_affine_big, 1, &theta, NULL);
        hg_arena_free(a);
    }
}

/* The AVX-512 forward and backward (float32, zeros padding) against the scalar path, bit for
 * bit (outputs, the volume's and the points' gradients): blocks of 8 points with cells inside,
 * straddling and beyond the border, exact cell faces and +-1, batch items whose point count
 * is not a multiple of 8, more than 4096 points (the backward's chunks), a NaN (reported, as
 * the scalar path does), both layouts, both align modes, 1 and 3 channels. */
static void test_simd_is_scalar(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 27));
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 5);
    const float special[] = {-1, 1, 0, -1.4f, 1.4f, 0.5f, -0.6f, 1.0f / 3};
    for (int chans = 1; chans <= 3; chans += 2) {
        hg_tensor *vol = rand_tensor(a, &r, HG_F32, HG_SHAPE(2, chans, 5, 6, 7), -1, 1);
        hg_tensor *grid = rand_tensor(a, &r, HG_F32, HG_SHAPE(2, 9, 21, 13, 3), -1.4, 1.4); /* 2457 points each */
        float *g = grid->data;
        for (int i = 0; i < 300; i++) g[i * 7 % grid->numel] = special[i % 8];
        hg_tensor *pts = rand_tensor(a, &r, HG_F32, HG_SHAPE(2, 61, 3), -1.2, 1.2);
        assert_int_equal(hg_tensor_requires_grad(a, vol), 0);
        assert_int_equal(hg_tensor_requires_grad(a, grid), 0);
        assert_int_equal(hg_tensor_requires_grad(a, pts), 0);
        for (int al = 0; al < 2; al++)
            for (int which = 0; which < 2; which++) {
                hg_tensor *at = which ? pts : grid, *y[2], *gv[2], *gp[2];
                for (int simd = 0; simd < 2; simd++) {
                    hg_grid_sample_use_simd(simd);
                    hg_tensor_zero_grad(vol);
                    hg_tensor_zero_grad(at);
                    y[simd] = OK_PTR(which ? hg_sample_points3d(c, vol, pts, al, HG_PAD_ZEROS)
                                           : hg_grid_sample3d(c, vol, grid, al, HG_PAD_ZEROS));
                    hg_rng sr; hg_rng_seed(&sr, 9);
                    hg_tensor *seed = rand_tensor(c->step, &sr, HG_F32, y[simd]->ndim, y[simd]->shape, -1, 1);
                    assert_int_equal(hg_backward_with(c, y[simd], seed), 0);
                    gv[simd] = OK_PTR(hg_tensor_copy(a, vol->grad));
                    gp[simd] = OK_PTR(hg_tensor_copy(a, at->grad));
                }
                assert_memory_equal(y[0]->data, y[1]->data, sizeof(float) * (size_t)y[0]->numel);
                assert_memory_equal(gv[0]->data, gv[1]->data, sizeof(float) * (size_t)gv[0]->numel);
                assert_memory_equal(gp[0]->data, gp[1]->data, sizeof(float) * (size_t)gp[0]->numel);
                double sum = 0, gsum = 0;
                for (int64_t i = 0; i < y[1]->numel; i++) sum += fabs(hg_tensor_get(y[1], i));
                for (int64_t i = 0; i < gp[1]->numel; i++) gsum += fabs(hg_tensor_get(gp[1], i));
                assert_true(sum > 1 && gsum > 1); /* not all zero */
                hg_ctx_reset(c);
            }
        g[20] = NAN;
        hg_grid_sample_use_simd(true);
        assert_null(hg_grid_sample3d(c, vol, grid, true, HG_PAD_ZEROS));
        assert_non_null(strstr(hg_error(), "grid_sample3d"));
        hg_ctx_reset(c);
    }
    hg_ctx_free(c);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_grid_sample_gradcheck_all_modes),
        cmocka_unit_test(test_backward_thread_invariant),
        cmocka_unit_test(test_simd_is_scalar),
        cmocka_unit_test(test_sample_points_gradcheck_all_modes),
        cmocka_unit_test(test_sample_points_is_grid_sample),
        cmocka_unit_test(test_boundary_points_like_pytorch),
        cmocka_unit_test(test_outside_blend),
        cmocka_unit_test(test_identity_grid_reproduces_volume),
        cmocka_unit_test(test_affine_grid_gradcheck),
        cmocka_unit_test(test_affine_identity_matches_identity_grid),
        cmocka_unit_test(test_grid_sample_pytorch_ac_zeros),
        cmocka_unit_test(test_grid_sample_pytorch_ac_border),
        cmocka_unit_test(test_grid_sample_pytorch_nac_zeros),
        cmocka_unit_test(test_grid_sample_pytorch_nac_border),
        cmocka_unit_test(test_sample_points_pytorch),
        cmocka_unit_test(test_affine_grid_pytorch),
        cmocka_unit_test(test_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
