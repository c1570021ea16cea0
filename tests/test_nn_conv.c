/* nn/conv.c and nn/init.c: conv3d and conv_transpose3d against a direct (loop) reference over
 * many geometries (every kernel path: pointwise, im2col gather, flipped-weight gather, col2im
 * scatter), float64 gradchecks of input, weight and bias, PyTorch fixtures (outputs and all
 * gradients), the B-spline field's shape, argument errors, and the initialisers. */
#include "testutil.h"
#include "nn/nn.h"
#include "tensor/op.h"
#include "nn/conv_internal.h" /* hg_conv_use_simd: compare the AVX-512 and portable paths */

#define FIX "tests/fixtures/nn_conv/"

/* ---- direct reference ---------------------------------------------------------------------- */
typedef struct conv_case {
    bool transposed;
    int64_t N, cin, cout, D, H, W, k[3];
    hg_conv_args a;
    bool bias;
} conv_case;

static int64_t out_size(const conv_case *t, int i) {
    int64_t in = i == 0 ? t->D : i == 1 ? t->H : t->W;
    if (t->transposed) return (in - 1) * t->a.stride[i] - 2 * t->a.pad[i] + t->k[i] + t->a.output_pad[i];
    return (in + 2 * t->a.pad[i] - t->k[i]) / t->a.stride[i] + 1;
}

/* y = conv(x, w) + b by definition (double accumulation), as a fresh tensor. conv3d gathers
 * y[n,co,o] = sum w[co,ci,k] x[n, g cin_g + ci, o s - p + k]; the transposed conv scatters
 * y[n, g cout_g + co, i s - p + k] += x[n, ci, i] w[ci, co, k]. */
static hg_tensor *reference(hg_arena *ar, const conv_case *t, const hg_tensor *x, const hg_tensor *w,
                            const hg_tensor *b) {
    int64_t Do = out_size(t, 0), Ho = out_size(t, 1), Wo = out_size(t, 2);
    int G = t->a.groups ? t->a.groups : 1;
    int64_t cin_g = t->cin / G, cout_g = t->cout / G;
    hg_tensor *y = hg_tensor_zeros(ar, HG_F64, HG_SHAPE(t->N, t->cout, Do, Ho, Wo));
    const int *s = t->a.stride, *p = t->a.pad;
    for (int64_t n = 0; n < t->N; n++)
        for (int g = 0; g < G; g++)
            for (int64_t ci = 0; ci < cin_g; ci++)
                for (int64_t co = 0; co < cout_g; co++)
                    for (int64_t kd = 0; kd < t->k[0]; kd++)
                        for (int64_t kh = 0; kh < t->k[1]; kh++)
                            for (int64_t kw = 0; kw < t->k[2]; kw++) {
                                int64_t ic = g * cin_g + ci, oc = g * cout_g + co;
                                double wv = t->transposed
                                    ? hg_tensor_get(w, (((ic * cout_g + co) * t->k[0] + kd) * t->k[1] + kh) * t->k[2] + kw)
                                    : hg_tensor_get(w, (((oc * cin_g + ci) * t->k[0] + kd) * t->k[1] + kh) * t->k[2] + kw);
                                /* loop over the "small" side: outputs (conv) or inputs (transposed) */
                                int64_t A = t->transposed ? t->D : Do, B = t->transposed ? t->H : Ho,
                                        C = t->transposed ? t->W : Wo;
                                for (int64_t i = 0; i < A; i++)
                                    for (int64_t j = 0; j < B; j++)
                                        for (int64_t l = 0; l < C; l++) {
                                            int64_t u = i * s[0] - p[0] + kd, v = j * s[1] - p[1] + kh,
                                                    q = l * s[2] - p[2] + kw;
                                            if (t->transposed) {
                                                if (u < 0 || u >= Do || v < 0 || v >= Ho || q < 0 || q >= Wo) continue;
                                                double xv = hg_tensor_get(x, (((n * t->cin + ic) * t->D + i) * t->H + j) * t->W + l);
                                                int64_t yi = (((n * t->cout + oc) * Do + u) * Ho + v) * Wo + q;
                                                hg_tensor_set(y, yi, hg_tensor_get(y, yi) + xv * wv);
                                            } else {
                                                if (u < 0 || u >= t->D || v < 0 || v >= t->H || q < 0 || q >= t->W) continue;
                                                double xv = hg_tensor_get(x, (((n * t->cin + ic) * t->D + u) * t->H + v) * t->W + q);
                                                int64_t yi = (((n * t->cout + oc) * Do + i) * Ho + j) * Wo + l;
                                                hg_tensor_set(y, yi, hg_tensor_get(y, yi) + xv * wv);
                                            }
                                        }
                            }
    if (b)
        for (int64_t i = 0; i < y->numel; i++)
            hg_tensor_set(y, i, hg_tensor_get(y, i) + hg_tensor_get(b, (i / (Do * Ho * Wo)) % t->cout));
    return y;
}

static hg_tensor *run_op(hg_ctx *c, const conv_case *t, hg_tensor *x, hg_tensor *w, hg_tensor *b) {
    return t->transposed ? hg_conv_transpose3d(c, x, w, b, t->a) : hg_conv3d(c, x, w, b, t->a);
}

static void make_inputs(hg_arena *ar, hg_rng *r, const conv_case *t, hg_dtype dt, hg_tensor **x,
                        hg_tensor **w, hg_tensor **b) {
    int G = t->a.groups ? t->a.groups : 1;
    *x = rand_tensor(ar, r, dt, HG_SHAPE(t->N, t->cin, t->D, t->H, t->W), -1, 1);
    if (t->transposed)
        *w = rand_tensor(ar, r, dt, HG_SHAPE(t->cin, t->cout / G, t->k[0], t->k[1], t->k[2]), -1, 1);
    else
        *w = rand_tensor(ar, r, dt, HG_SHAPE(t->cout, t->cin / G, t->k[0], t->k[1], t->k[2]), -1, 1);
    *b = t->bias ? rand_tensor(ar, r, dt, HG_SHAPE(t->cout), -1, 1) : NULL;
}

#define ARGS(s0, s1, s2, p0, p1, p2, o0, o1, o2, g) ((hg_conv_args){{s0, s1, s2}, {p0, p1, p2}, {o0, o1, o2}, g})

static const conv_case cases[] = {
    /* conv3d: pointwise, k3 pad 1, stride 2, groups, even kernels, anisotropic everything */
    {false, 2, 4, 3, 3, 4, 5, {1, 1, 1}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), true},
    {false, 1, 3, 4, 5, 5, 5, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 3, 2, 5, 6, 4, {3, 3, 3}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), true},
    {false, 2, 2, 4, 7, 6, 5, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 1), true},
    {false, 1, 3, 6, 4, 5, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 3), true},
    {false, 1, 4, 4, 4, 4, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 2), false},
    {false, 1, 2, 3, 6, 5, 6, {2, 2, 2}, ARGS(2, 2, 2, 0, 0, 0, 0, 0, 0, 1), false},
    {false, 1, 2, 2, 5, 5, 6, {2, 4, 1}, ARGS(1, 1, 1, 1, 2, 0, 0, 0, 0, 1), true},
    {false, 1, 2, 3, 7, 6, 8, {3, 2, 3}, ARGS(2, 1, 3, 1, 0, 2, 0, 0, 0, 1), true},
    {false, 1, 3, 3, 5, 4, 4, {1, 1, 1}, ARGS(2, 2, 1, 0, 1, 0, 0, 0, 0, 3), false},
    {false, 1, 1, 2, 3, 3, 3, {3, 3, 3}, ARGS(1, 1, 1, 3, 3, 3, 0, 0, 0, 1), false}, /* pad > k - 1 */
    {false, 2, 3, 3, 4, 5, 4, {3, 2, 3}, ARGS(1, 2, 1, 1, 0, 1, 0, 0, 0, 3), true},  /* depthwise, N 2 */
    /* conv_transpose3d */
    {true, 1, 3, 2, 3, 4, 3, {1, 1, 1}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), true},
    {true, 2, 3, 4, 3, 3, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},
    {true, 1, 2, 3, 3, 3, 3, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 1, 0, 1, 1), false},
    {true, 1, 3, 6, 3, 2, 3, {3, 3, 3}, ARGS(2, 2, 2, 0, 0, 0, 0, 0, 0, 3), true},
    {true, 1, 4, 4, 3, 3, 3, {2, 2, 2}, ARGS(2, 2, 2, 0, 0, 0, 1, 1, 1, 2), false},
    {true, 1, 2, 2, 3, 4, 2, {2, 3, 4}, ARGS(1, 2, 3, 0, 1, 1, 0, 1, 2, 1), true},
    {true, 1, 3, 3, 2, 2, 2, {5, 5, 5}, ARGS(4, 4, 4, 2, 2, 2, 0, 0, 0, 3), false},
    {true, 2, 2, 2, 3, 2, 3, {4, 3, 5}, ARGS(3, 2, 4, 1, 1, 2, 1, 0, 2, 2), true},
    {true, 1, 1, 1, 5, 4, 5, {2, 2, 2}, ARGS(1, 1, 1, 2, 1, 2, 0, 0, 0, 1), false}, /* pad > k - 1 */
};
#define N_CASES (sizeof cases / sizeof cases[0])

/* Forward against the reference in both dtypes, for every case; and the float32 gradients
 * (whichever kernels float32 takes here: AVX-512 or im2col + sgemm) against the float64 ones,
 * which the gradchecks below verify. */
static hg_tensor *to_dtype(hg_arena *ar, const hg_tensor *t, hg_dtype dt) {
    if (!t) return NULL;
    hg_tensor *o = hg_tensor_new(ar, dt, t->ndim, t->shape);
    for (int64_t i = 0; i < t->numel; i++) hg_tensor_set(o, i, hg_tensor_get(t, i));
    return o;
}

static void test_forward_matches_reference(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 26));
    hg_rng r;
    hg_rng_seed(&r, 7);
    for (size_t i = 0; i < N_CASES; i++) {
        const conv_case *t = &cases[i];
        hg_tensor *x64, *w64, *b64;
        make_inputs(ar, &r, t, HG_F64, &x64, &w64, &b64);
        hg_tensor *ref = reference(ar, t, x64, w64, b64);
        hg_tensor *seed64 = rand_tensor(ar, &r, HG_F64, ref->ndim, ref->shape, -1, 1);
        hg_tensor *grads[2][3] = {{NULL}};
        for (int d = 0; d < 2; d++) {
            hg_dtype dt = d ? HG_F64 : HG_F32;
            hg_tensor *x = to_dtype(ar, x64, dt), *w = to_dtype(ar, w64, dt), *b = to_dtype(ar, b64, dt);
            OK_INT(hg_tensor_requires_grad(ar, x));
            OK_INT(hg_tensor_requires_grad(ar, w));
            if (b) OK_INT(hg_tensor_requires_grad(ar, b));
            hg_tensor *y = OK_PTR(run_op(c, t, x, w, b));
            assert_true(hg_tensor_same_shape(y, ref));
            assert_int_equal(y->dtype, dt);
            if (dt == HG_F64) assert_close(y, ref, 1e-12, 1e-12);
            else assert_close(y, ref, 1e-5, 1e-5);
            OK_INT(hg_backward_with(c, y, to_dtype(ar, seed64, dt)));
            grads[d][0] = x->grad, grads[d][1] = w->grad, grads[d][2] = b ? b->grad : NULL;
            hg_ctx_reset(c);
        }
        for (int k = 0; k < 3; k++)
            if (grads[1][k]) assert_close_arrays("f32 grad vs f64", grads[1][k]->numel, grads[0][k], grads[1][k], 1e-5, 1e-5);
    }
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* ---- gradchecks ------------------------------------------------------------------------------ */
static hg_tensor *f_conv(hg_ctx *c, hg_tensor *const *in, void *user) {
    const conv_case *t = user;
    return run_op(c, t, in[0], in[1], t->bias ? in[2] : NULL);
}

static void check_case(const conv_case *t, uint64_t seed, int64_t max_coords) {
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 26));
    hg_rng r;
    hg_rng_seed(&r, seed);
    hg_tensor *x, *w, *b;
    make_inputs(ar, &r, t, HG_F64, &x, &w, &b);
    hg_tensor *in[3] = {x, w, b};
    /* conv is linear in each input, so central differences have no truncation error: a large
     * step keeps rounding noise far below the tolerance */
    hg_gc_opts o = {.eps = 1e-3, .atol = 1e-10, .rtol = 1e-8, .max_coords = max_coords, .seed = seed};
    GRADCHECK(f_conv, t->bias ? 3 : 2, in, (void *)t, &o);
    hg_arena_free(ar);
}

static void test_gradcheck_all_cases(void **state) {
    for (size_t i = 0; i < N_CASES; i++) check_case(&cases[i], 100 + i, 0);
}

/* The B-spline field's transposed conv at small size: 3 channels, groups 3, stride = spacing
 * 8, the cubic kernel of width 4 * 8 - 3 = 29, padding 14. */
static int bspline1d(int sigma, int order, double *k) {
    int len = sigma;
    for (int i = 0; i < sigma; i++) k[i] = 1;
    for (int o = 0; o < order; o++) { /* full convolution with a box of sigma ones, / sigma */
        double tmp[64] = {0};
        for (int i = 0; i < len; i++)
            for (int j = 0; j < sigma; j++) tmp[i + j] += k[i] / sigma;
        len += sigma - 1;
        memcpy(k, tmp, sizeof(double) * (size_t)len);
    }
    return len;
}

static hg_tensor *bspline_weight(hg_arena *ar, hg_dtype dt, int sigma, int order) {
    double k[64];
    int L = bspline1d(sigma, order, k);
    hg_tensor *w = hg_tensor_new(ar, dt, HG_SHAPE(3, 1, L, L, L));
    for (int ch = 0; ch < 3; ch++)
        for (int i = 0; i < L; i++)
            for (int j = 0; j < L; j++)
                for (int l = 0; l < L; l++)
                    hg_tensor_set(w, ((ch * L + i) * L + j) * L + l, k[i] * k[j] * k[l]);
    return w;
}

static void test_gradcheck_bspline_stride8(void **state) {
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 26));
    hg_rng r;
    hg_rng_seed(&r, 99);
    hg_tensor *w = bspline_weight(ar, HG_F64, 8, 3);
    assert_int_equal(w->shape[2], 29);
    hg_tensor *x = rand_tensor(ar, &r, HG_F64, HG_SHAPE(1, 3, 3, 2, 3), -1, 1);
    static conv_case t = {true, 1, 3, 3, 3, 2, 3, {29, 29, 29}, ARGS(8, 8, 8, 14, 14, 14, 0, 0, 0, 3), false};
    hg_tensor *in[2] = {x, w};
    hg_gc_opts o = {.eps = 1e-3, .atol = 1e-10, .rtol = 1e-6, .max_coords = 300, .seed = 5};
    GRADCHECK(f_conv, 2, in, &t, &o);
    /* and the forward by definition */
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 28));
    hg_tensor *y = OK_PTR(hg_conv_transpose3d(c, x, w, NULL, t.a));
    assert_close(y, reference(ar, &t, x, w, NULL), 1e-12, 1e-14);
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* The real field: cp = 64/8 + 2 = 10 control points per axis -> (10-1) 8 - 28 + 29 = 73 per
 * axis, and the kernel is a partition of unity at stride 8: all-ones control points give
 * exactly 1 wherever every one of the output's taps has a control point, i.e. at outputs u
 * with u + 14 - 8 i in [0, 28] only for i in [0, 9]: u in [7, 65]. */
static void test_bspline_field_shape_and_unity(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 28, 1 << 30));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 26));
    for (int d = 0; d < 2; d++) {
        hg_dtype dt = d ? HG_F64 : HG_F32;
        hg_tensor *w = bspline_weight(ar, dt, 8, 3);
        hg_tensor *x = OK_PTR(hg_tensor_new(ar, dt, HG_SHAPE(1, 3, 10, 10, 10)));
        hg_tensor_fill(x, 1.0);
        hg_conv_args a = {{8, 8, 8}, {14, 14, 14}, {0, 0, 0}, 3};
        hg_tensor *y = OK_PTR(hg_conv_transpose3d(c, x, w, NULL, a));
        assert_int_equal(y->ndim, 5);
        assert_int_equal(y->shape[1], 3);
        for (int i = 2; i < 5; i++) assert_int_equal(y->shape[i], 73);
        double worst = 0;
        for (int ch = 0; ch < 3; ch++)
            for (int i = 7; i <= 65; i += 3)
                for (int j = 7; j <= 65; j += 2)
                    for (int l = 7; l <= 65; l++) {
                        double v = hg_tensor_get(y, ((ch * 73 + i) * 73 + j) * 73 + l);
                        if (fabs(v - 1) > worst) worst = fabs(v - 1);
                    }
        if (!(worst < (d ? 1e-12 : 1e-5))) fail_msg("partition of unity off by %g", worst);
        /* and just outside, a control point is missing: less than 1 */
        assert_true(hg_tensor_get(y, (7 * 73 + 7) * 73 + 6) < 1 - 1e-6);
        hg_ctx_reset(c);
    }
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* ---- PyTorch fixtures --------------------------------------------------------------------- */
typedef struct fixture {
    const char *name;
    bool transposed;
    hg_conv_args a;
} fixture;

static const fixture fixtures[] = {
    {"c_aniso_g2_f32", false, ARGS(1, 2, 1, 1, 0, 2, 0, 0, 0, 2)},
    {"c_dw_s2_f64", false, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 3)},
    {"c_1x1_f32", false, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1)},
    {"c_k2_s2_f32", false, ARGS(2, 2, 2, 0, 0, 0, 0, 0, 0, 1)},
    {"c_k3_f64", false, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1)},
    {"t_s2_g2_f32", true, ARGS(2, 2, 2, 1, 1, 1, 1, 0, 1, 2)},
    {"t_s1_f32", true, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1)},
    {"t_bspline_f64", true, ARGS(4, 4, 4, 6, 6, 6, 0, 0, 0, 3)},
    {"t_bspline_f32", true, ARGS(4, 4, 4, 6, 6, 6, 0, 0, 0, 3)},
};

static hg_tensor *fixture_tensor(hg_arena *ar, const char *name, const char *what, hg_dtype dt,
                                 bool required) {
    char path[256];
    snprintf(path, sizeof path, FIX "%s_%s.npy", name, what);
    if (!required) {
        FILE *f = fopen(path, "rb");
        if (!f) return NULL;
        fclose(f);
    }
    return load_npy(ar, path, dt);
}

/* Relative closeness scaled by the largest reference value (sums of many terms of either sign:
 * single elements can be near zero while their rounding error is that of the whole sum). */
static void assert_close_scaled(const char *what, const hg_tensor *got, const hg_tensor *ref, double rtol) {
    double scale = 0;
    for (int64_t i = 0; i < ref->numel; i++) scale = fmax(scale, fabs(hg_tensor_get(ref, i)));
    assert_close_arrays(what, ref->numel, got, ref, rtol, rtol * scale);
}

static void test_pytorch_fixtures(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 26));
    for (size_t i = 0; i < sizeof fixtures / sizeof fixtures[0]; i++) {
        const fixture *f = &fixtures[i];
        hg_dtype dt = strstr(f->name, "f64") ? HG_F64 : HG_F32;
        double rtol = dt == HG_F64 ? 1e-12 : 1e-5;
        hg_tensor *x = fixture_tensor(ar, f->name, "x", dt, true);
        hg_tensor *w = fixture_tensor(ar, f->name, "w", dt, true);
        hg_tensor *b = fixture_tensor(ar, f->name, "b", dt, false);
        hg_tensor *gy = fixture_tensor(ar, f->name, "gy", dt, true);
        OK_INT(hg_tensor_requires_grad(ar, x));
        OK_INT(hg_tensor_requires_grad(ar, w));
        if (b) OK_INT(hg_tensor_requires_grad(ar, b));
        hg_tensor *y = OK_PTR(f->transposed ? hg_conv_transpose3d(c, x, w, b, f->a)
                                         : hg_conv3d(c, x, w, b, f->a));
        assert_close_scaled(f->name, y, fixture_tensor(ar, f->name, "y", dt, true), rtol);
        OK_INT(hg_backward_with(c, y, gy));
        assert_close_scaled("gx", x->grad, fixture_tensor(ar, f->name, "gx", dt, true), rtol);
        assert_close_scaled("gw", w->grad, fixture_tensor(ar, f->name, "gw", dt, true), rtol);
        if (b) assert_close_scaled("gb", b->grad, fixture_tensor(ar, f->name, "gb", dt, true), rtol);
        hg_ctx_reset(c);
    }
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* ---- the AVX-512 kernels against the portable im2col + GEMM path (float32) ------------------- */
static const conv_case simd_cases[] = {
    {false, 2, 8, 16, 7, 6, 9, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},
    {false, 1, 16, 8, 9, 8, 7, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 1), true},
    {false, 1, 3, 8, 6, 5, 7, {3, 3, 3}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), false},
    {false, 1, 16, 16, 5, 7, 6, {3, 3, 3}, ARGS(2, 1, 2, 1, 1, 1, 0, 0, 0, 2), true},
    {false, 1, 8, 8, 6, 7, 8, {2, 2, 2}, ARGS(2, 2, 2, 0, 0, 0, 0, 0, 0, 1), false},
    {false, 1, 8, 8, 6, 5, 6, {5, 5, 5}, ARGS(1, 1, 1, 2, 2, 2, 0, 0, 0, 1), true},
    {false, 1, 8, 8, 4, 6, 5, {1, 3, 3}, ARGS(1, 1, 1, 0, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 8, 4, 4, 20, 37, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* wide rows */
    {false, 1, 1, 16, 6, 6, 6, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 16, 16, 12, 11, 13, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true}, /* threaded */
    {false, 1, 16, 24, 12, 11, 13, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 16, 32, 20, 20, 20, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 1), false}, /* threaded */
    {false, 1, 16, 40, 4, 4, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true}, /* small planes: */
    {false, 2, 32, 32, 4, 5, 3, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* vectors over */
    {false, 1, 8, 32, 7, 5, 6, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 1), false}, /* channels */
    {false, 1, 64, 64, 8, 8, 8, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 2), false}, /* threaded */
    {true, 1, 8, 8, 4, 5, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},
    {true, 1, 16, 8, 3, 4, 3, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 1, 0, 1, 1), false},
};

typedef struct conv_result { hg_tensor *y, *gx, *gw, *gb; } conv_result;

static conv_result forward_backward(hg_ctx *c, hg_arena *ar, const conv_case *t, hg_tensor *x,
                                    hg_tensor *w, hg_tensor *b, const hg_tensor *seed) {
    x->grad = w->grad = NULL;
    if (b) b->grad = NULL;
    OK_INT(hg_tensor_requires_grad(ar, x));
    OK_INT(hg_tensor_requires_grad(ar, w));
    if (b) OK_INT(hg_tensor_requires_grad(ar, b));
    conv_result res;
    res.y = hg_tensor_copy(ar, OK_PTR(run_op(c, t, x, w, b)));
    OK_INT(hg_backward_with(c, OK_PTR(run_op(c, t, x, w, b)), seed));
    res.gx = x->grad, res.gw = w->grad, res.gb = b ? b->grad : NULL;
    hg_ctx_reset(c);
    return res;
}

static void test_simd_matches_portable(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 27));
    hg_rng r;
    hg_rng_seed(&r, 21);
    bool have = __builtin_cpu_supports("avx512f");
    for (size_t i = 0; i < sizeof simd_cases / sizeof simd_cases[0]; i++) {
        const conv_case *t = &simd_cases[i];
        hg_tensor *x, *w, *b;
        make_inputs(ar, &r, t, HG_F32, &x, &w, &b);
        hg_tensor *ref = reference(ar, t, x, w, b);
        hg_tensor *seed = rand_tensor(ar, &r, HG_F32, ref->ndim, ref->shape, -1, 1);
        hg_conv_use_simd(false);
        int64_t calls0 = hg_conv_avx512_calls();
        conv_result slow = forward_backward(c, ar, t, x, w, b, seed);
        assert_int_equal(hg_conv_avx512_calls(), calls0);
        hg_conv_use_simd(true);
        conv_result fast = forward_backward(c, ar, t, x, w, b, seed);
        if (have) assert_true(hg_conv_avx512_calls() > calls0); /* at least one kernel ran */
        assert_close_scaled("y vs reference", fast.y, ref, 1e-5);
        assert_close_scaled("y", fast.y, slow.y, 1e-5);
        assert_close_scaled("gx", fast.gx, slow.gx, 1e-5);
        assert_close_scaled("gw", fast.gw, slow.gw, 1e-5);
        if (b) assert_close_scaled("gb", fast.gb, slow.gb, 1e-6);
    }
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* ---- Winograd F(2,3) against the direct kernels -------------------------------------------------
 * Every stride-1 3x3x3 layer of the U-Net (base 16: its channel pairs, at its own resolution
 * for the small ones, at 12^3 - 32^3 for the 64^3 and 32^3 ones, whose sums have the same
 * length: cin 27 terms per output whatever the resolution): forward,
 * input gradient (a Winograd correlation with the flipped weight) and weight gradient within
 * 1e-4 of the largest value, float32; plus odd sizes, padding 0 and 2, groups, conv_transpose3d. */
static const conv_case wino_cases[] = {
    {false, 1, 16, 16, 12, 12, 12, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* c1_2, lc1 */
    {false, 1, 32, 16, 12, 12, 12, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l3u */
    {false, 1, 32, 32, 32, 32, 32, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l4c, n2 */
    {false, 1, 64, 32, 12, 12, 12, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l2u */
    {false, 1, 64, 64, 12, 12, 12, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* n3, l3c */
    {false, 1, 128, 64, 16, 16, 16, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l1u */
    {false, 1, 128, 128, 16, 16, 16, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l2c */
    {false, 1, 128, 128, 8, 8, 8, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* n4 */
    {false, 1, 256, 128, 8, 8, 8, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l0u */
    {false, 1, 256, 256, 8, 8, 8, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l1c */
    {false, 1, 256, 256, 4, 4, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* n5 */
    /* the fused route (Wo a multiple of 16: 16, 32 and 64 wide, half, one and two vectors of tiles a row) */
    {false, 1, 16, 16, 4, 6, 64, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* c1_2, lc1 */
    {false, 2, 32, 16, 6, 4, 64, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},  /* l3u */
    {false, 1, 64, 32, 4, 8, 32, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l2u */
    {false, 1, 64, 64, 6, 6, 32, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* n3, l3c */
    {false, 1, 128, 64, 6, 6, 16, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* l1u: 8-tile rows */
    {false, 1, 64, 64, 4, 2, 16, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* n3: one tile row a layer */
    {false, 1, 8, 8, 4, 4, 64, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},    /* base 8's c1_2 */
    {false, 2, 8, 12, 7, 6, 9, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},  /* odd sizes */
    {false, 1, 9, 8, 7, 8, 5, {3, 3, 3}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), false},  /* pad 0 */
    {false, 1, 8, 10, 5, 6, 7, {3, 3, 3}, ARGS(1, 1, 1, 2, 2, 2, 0, 0, 0, 1), false}, /* pad 2 */
    {false, 1, 16, 32, 6, 5, 7, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 2), false}, /* groups */
    {true, 1, 8, 16, 5, 6, 5, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},
};
static void test_winograd_matches_direct(void **state) {
    hg_conv_use_winograd(true);
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 28, 1 << 28));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 28));
    hg_rng r;
    hg_rng_seed(&r, 25);
    for (size_t i = 0; i < sizeof wino_cases / sizeof wino_cases[0]; i++) {
        const conv_case *t = &wino_cases[i];
        hg_tensor *x, *w, *b;
        make_inputs(ar, &r, t, HG_F32, &x, &w, &b);
        int64_t ysh[5] = {t->N, t->cout, out_size(t, 0), out_size(t, 1), out_size(t, 2)};
        hg_tensor *seed = rand_tensor(ar, &r, HG_F32, 5, ysh, -1, 1);
        hg_conv_use_winograd(false);
        int64_t calls0 = hg_conv_winograd_calls();
        conv_result direct = forward_backward(c, ar, t, x, w, b, seed);
        assert_int_equal(hg_conv_winograd_calls(), calls0);
        hg_conv_use_winograd(true);
        conv_result wino = forward_backward(c, ar, t, x, w, b, seed);
        if (hg_conv_winograd_calls() != calls0 + 4) /* forward (twice), input and weight gradients */
            fail_msg("case %zu: %lld Winograd runs, expected 4", i, (long long)(hg_conv_winograd_calls() - calls0));
        char what[64];
        snprintf(what, sizeof what, "case %zu: y", i);
        assert_close_scaled(what, wino.y, direct.y, 1e-4);
        snprintf(what, sizeof what, "case %zu: gx", i);
        assert_close_scaled(what, wino.gx, direct.gx, 1e-4);
        snprintf(what, sizeof what, "case %zu: gw", i);
        assert_close_scaled(what, wino.gw, direct.gw, 1e-4);
        if (b) assert_close_scaled("gb", wino.gb, direct.gb, 1e-6);
        hg_arena_reset(ar);
    }
    hg_conv_winograd_auto();
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* By default the fused route takes the layers it applies to (and nothing else): 4 runs for
 * forward_backward's two forwards, input and weight gradients, none for a 12^3 layer; its
 * results within 1e-4 of the direct kernels'. */
static void test_winograd_default_route(void **state) {
    if (!__builtin_cpu_supports("avx512f")) skip();
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 26));
    hg_rng r;
    hg_rng_seed(&r, 26);
    static const conv_case cases[] = {
        {false, 1, 16, 16, 4, 6, 64, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},
        {false, 1, 16, 16, 12, 12, 12, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},
    };
    for (int i = 0; i < 2; i++) {
        hg_tensor *x, *w, *b;
        make_inputs(ar, &r, &cases[i], HG_F32, &x, &w, &b);
        int64_t ysh[5] = {1, 16, out_size(&cases[i], 0), out_size(&cases[i], 1), out_size(&cases[i], 2)};
        hg_tensor *seed = rand_tensor(ar, &r, HG_F32, 5, ysh, -1, 1);
        hg_conv_use_winograd(false);
        conv_result direct = forward_backward(c, ar, &cases[i], x, w, b, seed);
        hg_conv_winograd_auto();
        int64_t calls0 = hg_conv_winograd_calls();
        conv_result fused = forward_backward(c, ar, &cases[i], x, w, b, seed);
        assert_int_equal(hg_conv_winograd_calls() - calls0, i == 0 ? 4 : 0);
        assert_close_scaled("y", fused.y, direct.y, 1e-4);
        assert_close_scaled("gx", fused.gx, direct.gx, 1e-4);
        assert_close_scaled("gw", fused.gw, direct.gw, 1e-4);
        hg_arena_reset(ar);
    }
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* Winograd in float64 passes the same gradchecks as the direct path (eps 1e-3: conv is linear)
 * and matches the direct reference to 1e-12. */
static void test_winograd_gradcheck(void **state) {
    hg_conv_use_winograd(true);
    static const conv_case small[] = {
        {false, 1, 8, 8, 4, 5, 3, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), true},
        {false, 1, 8, 9, 3, 4, 5, {3, 3, 3}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), false},
        {true, 1, 9, 8, 3, 3, 4, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},
    };
    for (size_t i = 0; i < sizeof small / sizeof small[0]; i++) {
        int64_t calls0 = hg_conv_winograd_calls();
        check_case(&small[i], 300 + i, 200);
        assert_true(hg_conv_winograd_calls() > calls0);
        hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 24));
        hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
        hg_rng r;
        hg_rng_seed(&r, 400 + i);
        hg_tensor *x, *w, *b;
        make_inputs(ar, &r, &small[i], HG_F64, &x, &w, &b);
        assert_close_scaled("float64 forward", OK_PTR(run_op(c, &small[i], x, w, b)),
                            reference(ar, &small[i], x, w, b), 1e-12);
        hg_ctx_free(c);
        hg_arena_free(ar);
    }
    hg_conv_winograd_auto();
}

/* Every kernel (AVX-512, Winograd and portable) gives the same bits on 1 and 2
 * threads: threads split outputs, never the terms of one sum. The AVX-512 cases, the tiny
 * U-Net's (base 2: channels padded) and the B-spline field's depthwise stride-8 conv. */
static const conv_case thread_cases[] = {
    {false, 1, 2, 2, 32, 32, 32, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 2, 4, 32, 32, 32, {3, 3, 3}, ARGS(2, 2, 2, 1, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 32, 32, 2, 2, 2, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false},
    {false, 1, 4, 3, 32, 32, 32, {1, 1, 1}, ARGS(1, 1, 1, 0, 0, 0, 0, 0, 0, 1), false},
    {true, 1, 3, 3, 6, 6, 6, {29, 29, 29}, ARGS(8, 8, 8, 14, 14, 14, 0, 0, 0, 3), false},
    {false, 1, 16, 16, 6, 8, 32, {3, 3, 3}, ARGS(1, 1, 1, 1, 1, 1, 0, 0, 0, 1), false}, /* fused Winograd */
};
static void test_threads_give_the_same_bits(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 28, 1 << 28));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 28));
    hg_rng r;
    hg_rng_seed(&r, 23);
    const size_t n_simd = sizeof simd_cases / sizeof simd_cases[0];
    const size_t n_thr = sizeof thread_cases / sizeof thread_cases[0];
    for (int simd = 0; simd < 3; simd++) /* portable, AVX-512, AVX-512 with Winograd */
        for (size_t i = 0; i < n_simd + n_thr; i++) {
            const conv_case *t = i < n_simd ? &simd_cases[i] : &thread_cases[i - n_simd];
            hg_conv_use_simd(simd > 0);
            hg_conv_use_winograd(simd == 2);
            hg_tensor *x, *w, *b;
            make_inputs(ar, &r, t, HG_F32, &x, &w, &b);
            int64_t ysh[5] = {t->N, t->cout, out_size(t, 0), out_size(t, 1), out_size(t, 2)};
            hg_tensor *seed = rand_tensor(ar, &r, HG_F32, 5, ysh, -1, 1);
            hg_conv_set_threads(1);
            conv_result one = forward_backward(c, ar, t, x, w, b, seed);
            hg_conv_set_threads(2);
            conv_result two = forward_backward(c, ar, t, x, w, b, seed);
            const hg_tensor *got[4] = {two.y, two.gx, two.gw, two.gb}, *want[4] = {one.y, one.gx, one.gw, one.gb};
            for (int k = 0; k < 4; k++)
                if (want[k] && memcmp(got[k]->data, want[k]->data, sizeof(float) * (size_t)want[k]->numel))
                    fail_msg("case %zu (simd %d): %s differs between 1 and 2 threads", i, simd,
                             (const char *[]){"y", "gx", "gw", "gb"}[k]);
            hg_arena_reset(ar);
        }
    hg_conv_use_simd(true);
    hg_conv_winograd_auto();
    hg_conv_set_threads(0);
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* Gradients reach only what requires them; a bias-less conv records two inputs. */
static void test_recording(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_rng r;
    hg_rng_seed(&r, 3);
    hg_tensor *x = rand_tensor(ar, &r, HG_F32, HG_SHAPE(1, 2, 4, 4, 4), -1, 1);
    hg_tensor *w = rand_tensor(ar, &r, HG_F32, HG_SHAPE(3, 2, 3, 3, 3), -1, 1);
    OK_INT(hg_tensor_requires_grad(ar, w));
    hg_tensor *y = OK_PTR(hg_conv3d(c, x, w, NULL, HG_CONV_ARGS(1, 1)));
    assert_int_equal(c->n_nodes, 1);
    assert_int_equal(y->node->n_in, 2);
    hg_tensor *seed = OK_PTR(hg_tensor_new(ar, HG_F32, y->ndim, y->shape));
    hg_tensor_fill(seed, 1.0);
    OK_INT(hg_backward_with(c, y, seed));
    assert_null(x->grad);
    assert_non_null(w->grad);
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* ---- errors ---------------------------------------------------------------------------------- */
#define EXPECT_FAIL(expr, needle)                                                          \
    do {                                                                                   \
        assert_null(expr);                                                                 \
        if (!strstr(hg_error(), needle)) fail_msg("error '%s' lacks '%s'", hg_error(), needle); \
    } while (0)

static void test_errors(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_tensor *x = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(1, 4, 5, 5, 5)));
    hg_tensor *x4 = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(4, 5, 5, 5)));
    hg_tensor *xd = OK_PTR(hg_tensor_zeros(ar, HG_F64, HG_SHAPE(1, 4, 5, 5, 5)));
    hg_tensor *w = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(6, 4, 3, 3, 3)));
    hg_tensor *wg = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(6, 2, 3, 3, 3)));
    hg_tensor *wbig = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(6, 4, 7, 3, 3)));
    hg_tensor *b5 = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(5)));
    hg_conv_args a = HG_CONV_ARGS(1, 1);
    assert_null(hg_conv3d(c, NULL, w, NULL, a));
    EXPECT_FAIL(hg_conv3d(c, x4, w, NULL, a), "5-D");
    EXPECT_FAIL(hg_conv3d(c, xd, w, NULL, a), "dtype");
    EXPECT_FAIL(hg_conv3d(c, x, wg, NULL, a), "input channels");
    EXPECT_FAIL(hg_conv3d(c, x, w, b5, a), "bias");
    EXPECT_FAIL(hg_conv3d(c, x, w, NULL, HG_CONV_ARGS(0, 1)), "stride");
    EXPECT_FAIL(hg_conv3d(c, x, w, NULL, HG_CONV_ARGS(1, -1)), "pad");
    EXPECT_FAIL(hg_conv3d(c, x, wbig, NULL, HG_CONV_ARGS(1, 0)), "larger than");
    /* an empty batch is fine, both ways */
    hg_tensor *xe = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(0, 4, 5, 5, 5)));
    OK_INT(hg_tensor_requires_grad(ar, xe));
    hg_tensor *ye = OK_PTR(hg_conv3d(c, xe, w, NULL, a));
    assert_int_equal(ye->shape[0], 0);
    assert_int_equal(ye->shape[1], 6);
    OK_INT(hg_backward_with(c, ye, OK_PTR(hg_tensor_zeros(ar, HG_F32, ye->ndim, ye->shape))));
    hg_tensor *x0 = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(1, 0, 5, 5, 5)));
    hg_tensor *w0 = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(6, 0, 3, 3, 3)));
    EXPECT_FAIL(hg_conv3d(c, x0, w0, NULL, a), "at least one");
    hg_conv_args g3 = a;
    g3.groups = 3;
    EXPECT_FAIL(hg_conv3d(c, x, w, NULL, g3), "divisible");
    hg_conv_args op = a;
    op.output_pad[1] = 1;
    EXPECT_FAIL(hg_conv3d(c, x, w, NULL, op), "output_pad");
    /* transposed: w (Cin, Cout/g, k) */
    hg_tensor *wt = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(4, 2, 3, 3, 3)));
    hg_tensor *wt_bad = OK_PTR(hg_tensor_zeros(ar, HG_F32, HG_SHAPE(3, 2, 3, 3, 3)));
    EXPECT_FAIL(hg_conv_transpose3d(c, x, wt_bad, NULL, a), "input channels");
    EXPECT_FAIL(hg_conv_transpose3d(c, x, wt, NULL, op), "output_pad"); /* >= stride 1 */
    EXPECT_FAIL(hg_conv_transpose3d(c, x, wt, b5, a), "bias");
    EXPECT_FAIL(hg_conv_transpose3d(c, xd, wt, NULL, a), "dtype");
    EXPECT_FAIL(hg_conv_transpose3d(c, x, wt, NULL, HG_CONV_ARGS(1, 4)), "output size");
    hg_tensor *y = OK_PTR(hg_conv_transpose3d(c, x, wt, NULL, a));
    assert_int_equal(y->shape[1], 2);
    hg_ctx_free(c);
    hg_arena_free(ar);
}

/* ---- init ------------------------------------------------------------------------------------ */
static void test_init(void **state) {
    hg_arena *ar = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_rng r;
    hg_rng_seed(&r, 11);
    hg_tensor *w = OK_PTR(hg_tensor_new(ar, HG_F32, HG_SHAPE(16, 8, 3, 3, 3)));
    int64_t fan_in = 8 * 27;
    hg_init_kaiming_uniform(w, &r, fan_in);
    double bound = 1 / sqrt((double)fan_in), mx = 0, s2 = 0;
    for (int64_t i = 0; i < w->numel; i++) {
        double v = hg_tensor_get(w, i);
        mx = fmax(mx, fabs(v));
        s2 += v * v;
    }
    assert_true(mx <= bound && mx > 0.98 * bound);
    /* variance of U(-b, b) is b^2 / 3 */
    assert_near(s2 / (double)w->numel, bound * bound / 3, 0.05 * bound * bound / 3);
    hg_tensor *u = OK_PTR(hg_tensor_new(ar, HG_F64, HG_SHAPE(10000)));
    hg_init_uniform(u, &r, -1e-3, 1e-3);
    double m = 0;
    for (int64_t i = 0; i < u->numel; i++) {
        assert_true(fabs(hg_tensor_get(u, i)) <= 1e-3);
        m += hg_tensor_get(u, i);
    }
    assert_near(m / 10000, 0, 2e-5);
    hg_init_normal(u, &r, 0.5, 0.01);
    m = 0, s2 = 0;
    for (int64_t i = 0; i < u->numel; i++) m += hg_tensor_get(u, i);
    m /= 10000;
    for (int64_t i = 0; i < u->numel; i++) s2 += pow(hg_tensor_get(u, i) - m, 2);
    assert_near(m, 0.5, 5e-4);
    assert_near(sqrt(s2 / 9999), 0.01, 5e-4);
    hg_arena_free(ar);
}

int main(void) {
    /* run the kernels' threaded paths (outputs split between 2 threads) unless told otherwise */
    setenv("HG_CONV_THREADS", "2", 0);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_forward_matches_reference),
        cmocka_unit_test(test_gradcheck_all_cases),
        cmocka_unit_test(test_gradcheck_bspline_stride8),
        cmocka_unit_test(test_bspline_field_shape_and_unity),
        cmocka_unit_test(test_pytorch_fixtures),
        cmocka_unit_test(test_simd_matches_portable),
        cmocka_unit_test(test_threads_give_the_same_bits),
        cmocka_unit_test(test_winograd_matches_direct),
        cmocka_unit_test(test_winograd_default_route),
        cmocka_unit_test(test_winograd_gradcheck),
        cmocka_unit_test(test_recording),
        cmocka_unit_test(test_errors),
        cmocka_unit_test(test_init),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
