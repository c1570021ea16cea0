/* conv3d and conv_transpose3d (PyTorch semantics), forward and backward.
 *
 * Both are one correlation geometry `hg_conv_geom` (conv_internal.h) and its adjoints:
 *   conv3d            y  = gather(x, w)     gx += scatter(gy, w)   gw += weight_grad(x, gy)
 *   conv_transpose3d  y  = scatter(x, w)    gx += gather(gy, w)    gw += weight_grad(gy, x)
 * where for the transposed conv the correlation runs from its output space (the "x" of the
 * geometry) to its input space: conv_transpose3d is exactly the input-gradient of the conv3d
 * that maps y's shape to x's shape with the same weight, stride and padding.
 *
 * scatter is never W^T @ gy + col2im (a GEMM whose inner dimension is only cout/groups, and a
 * column matrix the size of the kernel times the input); it runs as gathers: with stride 1 one
 * correlation with the flipped, per-group transposed weight (padding k - 1 - p), with stride s
 * one such correlation per phase of the input grid (run_input_grad).
 *
 * Kernels, by case (run_gather / run_weight_grad / run_input_grad):
 *   depthwise (cin = cout = groups, e.g. the B-spline field)   direct loops (conv_kernels.h)
 *   float32 3x3x3 stride 1 padding 1, one group, output even    fused Winograd F(2,3)
 *   and a multiple of 16 wide, cout a multiple of 8, AVX-512F   (conv_avx512.c; the input
 *   (the weight gradient: cin 16-128, cout a multiple of 16)    gradient of a stride-1 conv is
 *                                                               such a correlation too)
 *   3x3x3 stride 1, >= 8 channels in and out per group,        slab Winograd F(2,3)
 *   when forced (HG_CONV_WINOGRAD=1)                            (conv_winograd.h)
 *   float32, kernel > 1x1x1, CPU with AVX-512F                  direct kernels (conv_avx512.c)
 *   otherwise (float64, 1x1x1, no AVX-512)                      im2col tiles + OpenBLAS GEMM
 *                                                               (1x1x1 stride 1: GEMM on x)
 *
 * Inputs on the tape: (x, w) or (x, w, bias) -- bias is optional, so the ops are variadic
 * (arity -1 in ops.def). */
#include "nn/nn.h"
#include "nn/conv_internal.h"
#include "tensor/op.h"
#include <cblas.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* What the backward needs besides its inputs. */
typedef struct conv_params {
    hg_conv_args args;
    bool transposed;
    bool has_bias;
} conv_params;

static inline int64_t conv_kvol(const hg_conv_geom *g) { return g->kd * g->kh * g->kw; }

static inline bool conv_is_pointwise(const hg_conv_geom *g) {
    return conv_kvol(g) == 1 && g->sd == 1 && g->sh == 1 && g->sw == 1 && g->pd == 0 &&
           g->ph == 0 && g->pw == 0 && g->D == g->Do && g->H == g->Ho && g->W == g->Wo;
}

static inline int64_t ceil_div(int64_t a, int64_t b) { /* b > 0, any sign of a */
    return a >= 0 ? (a + b - 1) / b : -((-a) / b);
}

/* Output columns ow in [lo, hi) whose tap iw = ow s - p + k lies inside [0, W). */
static inline void conv_valid_range(int64_t Wo, int64_t W, int64_t s, int64_t p, int64_t k,
                                    int64_t *lo, int64_t *hi) {
    int64_t a = ceil_div(p - k, s), b = ceil_div(W + p - k, s);
    if (a < 0) a = 0;
    if (b > Wo) b = Wo;
    if (b < a) b = a;
    *lo = a;
    *hi = b;
}

/* Output rows per im2col tile: the column tile (Kg x rows Wo) is kept to about half of a
 * 1 MiB L2 so that the GEMM reads what im2col just wrote from cache. */
#define CONV_TILE_BYTES (512 * 1024)
static inline int64_t conv_tile_rows(const hg_conv_geom *g, int64_t Kg, size_t es) {
    int64_t per_row = Kg * g->Wo * (int64_t)es, rows = g->Do * g->Ho;
    int64_t tr = CONV_TILE_BYTES / (per_row > 0 ? per_row : 1);
    if (tr < 1) tr = 1;
    return tr < rows ? tr : rows;
}

/* Row-major GEMM C (M,N) = A' B' + beta C with A' = A or A^T, B' = B or B^T. */
static inline void gemm_f32(bool ta, bool tb, int64_t M, int64_t N, int64_t K, const float *A,
                            int64_t lda, const float *B, int64_t ldb, float beta, float *C,
                            int64_t ldc) {
    cblas_sgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans,
                (int)M, (int)N, (int)K, 1.0f, A, (int)lda, B, (int)ldb, beta, C, (int)ldc);
}
static inline void gemm_f64(bool ta, bool tb, int64_t M, int64_t N, int64_t K, const double *A,
                            int64_t lda, const double *B, int64_t ldb, double beta, double *C,
                            int64_t ldc) {
    cblas_dgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans,
                (int)M, (int)N, (int)K, 1.0, A, (int)lda, B, (int)ldb, beta, C, (int)ldc);
}

/* The depthwise loops get an AVX-512 clone, picked at load time where the CPU has it. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define CONV_CLONES __attribute__((target_clones("avx512f", "default")))
#else
#define CONV_CLONES
#endif

static inline bool conv_is_depthwise(const hg_conv_geom *g) {
    return g->cin == g->groups && g->cout == g->groups;
}

/* Winograd F(2,3) (conv_winograd.h) for the stride-1 3x3x3 correlations with >= 8 channels
 * in and out per group: 8 multiplies per output instead of 27, the transforms' additions on
 * top. Two routes:
 * - fused (float32, AVX-512; hg_conv_avx512_wino_fused and _wgrad): blocks of tiles through
 *   the input transform, the products and the output transform while they stay in cache. The
 *   default for the layers it takes (padding 1, even output extents, Wo a multiple of 16: the
 *   U-Net's 64^3, 32^3 and 16^3 layers), forward, input and weight gradients: 1.3-2.1x the
 *   direct kernels on one thread (README, "Speed").
 * - slab (any dtype; wino_gather, wino_weight_grad): thousands of tiles per stage, V and M
 *   through memory. On 2026-12-16 it measured 0.2x-1.0x of the direct kernels' speed on the
 *   U-Net's layers (one thread): the transforms' memory traffic (V is 8x the input) cost more
 *   than the multiplies saved. So it runs only when forced (hg_conv_use_winograd(true),
 *   HG_CONV_WINOGRAD=1), for the layers the fused route does not take.
 * HG_CONV_WINOGRAD=0 or hg_conv_use_winograd(false): direct kernels only.
 * Exact to float32 rounding (tests/test_nn_conv.c). */
enum { WINO_OFF, WINO_FORCED, WINO_AUTO };
static int winograd_state = -1; /* -1: not decided yet */
static int64_t n_winograd;
void hg_conv_use_winograd(bool on) { winograd_state = on ? WINO_FORCED : WINO_OFF; }
void hg_conv_winograd_auto(void) { winograd_state = WINO_AUTO; }
int64_t hg_conv_winograd_calls(void) { return n_winograd; }
static void conv_winograd_count(void) { n_winograd++; }
static int winograd_mode(void) {
    if (winograd_state < 0) {
        const char *e = getenv("HG_CONV_WINOGRAD");
        winograd_state = !e || !*e ? WINO_AUTO : strcmp(e, "1") == 0 ? WINO_FORCED : strcmp(e, "0") == 0 ? WINO_OFF : WINO_AUTO;
    }
    return winograd_state;
}
/* the slab route, forced only */
static bool conv_winograd_applies(const hg_conv_geom *g) {
    return winograd_mode() == WINO_FORCED && g->kd == 3 && g->kh == 3 && g->kw == 3 && g->sd == 1 &&
           g->sh == 1 && g->sw == 1 && g->cin / g->groups >= 8 && g->cout / g->groups >= 8 && g->Do >= 2 &&
           g->Ho >= 2 && g->Wo >= 2;
}
static bool conv_winograd_fused(const hg_conv_geom *g, hg_dtype dt) {
    return dt == HG_F32 && winograd_mode() != WINO_OFF && hg_conv_avx512_wino_fused_usable(g);
}

#define real float
#define SFX f32
#define WINO_FAST 1 /* the AVX-512 products where usable */
#include "conv_kernels.h"
#include "conv_winograd.h"
#undef WINO_FAST
#undef real
#undef SFX
#undef CONV_CAT_
#undef CONV_CAT
#undef CONV_FN
#undef GEMM
#define real double
#define SFX f64
#define WINO_FAST 0
#include "conv_kernels.h"
#include "conv_winograd.h"
#undef WINO_FAST
#undef real
#undef SFX
#undef CONV_CAT_
#undef CONV_CAT
#undef CONV_FN
#undef GEMM

/* ---- dtype dispatch of the three kernels ----------------------------------------------- */
static int run_gather(const hg_conv_geom *g, hg_dtype dt, const void *x, const void *w, void *y,
                      double beta, hg_arena *s) {
    if (conv_is_depthwise(g)) {
        if (dt == HG_F32) dw_gather_f32(g, x, w, y, (float)beta);
        else dw_gather_f64(g, x, w, y, beta);
        return 0;
    }
    if (conv_winograd_fused(g, dt)) return wino_fused_f32(g, x, w, y, (float)beta, s);
    if (conv_winograd_applies(g))
        return dt == HG_F32 ? wino_gather_f32(g, x, w, y, (float)beta, s) : wino_gather_f64(g, x, w, y, beta, s);
    if (dt == HG_F32 && hg_conv_avx512_usable(g, false))
        return hg_conv_gather_avx512(g, x, w, y, (float)beta, s);
    return dt == HG_F32 ? gather_f32(g, x, w, y, (float)beta, s) : gather_f64(g, x, w, y, beta, s);
}
static int run_weight_grad(const hg_conv_geom *g, hg_dtype dt, const void *x, const void *gy,
                           void *gw, hg_arena *s) {
    if (conv_is_depthwise(g)) {
        if (dt == HG_F32) dw_weight_grad_f32(g, x, gy, gw);
        else dw_weight_grad_f64(g, x, gy, gw);
        return 0;
    }
    if (conv_winograd_fused(g, dt) && hg_conv_avx512_wino_fused_wgrad_usable(g)) return wino_fused_wgrad_f32(g, x, gy, gw, s);
    if (conv_winograd_applies(g))
        return dt == HG_F32 ? wino_weight_grad_f32(g, x, gy, gw, s) : wino_weight_grad_f64(g, x, gy, gw, s);
    if (dt == HG_F32 && hg_conv_avx512_usable(g, true)) return hg_conv_weight_grad_avx512(g, x, gy, gw, s);
    return dt == HG_F32 ? weight_grad_f32(g, x, gy, gw, s) : weight_grad_f64(g, x, gy, gw, s);
}

/* gx += d/dx of the correlation g, applied to gy, as gathers (long GEMM inner dimension, and
 * the AVX-512 kernels apply), never as W^T @ gy + col2im.
 * With y[o] = sum_k w[k] xpad[s o + k], the adjoint is gxpad[j] = sum_{s o + k = j} w[k] gy[o].
 * Split j by phase, j = s m + a (0 <= a < s): then k = s t + a, o = m - t, t in [0, T_a),
 * T_a = #{k < K : k = a mod s}, and
 *     gxpad_a[m] = sum_t w[s t + a] gy[m - t] = sum_t' w[s (T_a - 1 - t') + a] gyp[m + t'],
 * a stride-1 correlation of gy padded by T_a - 1 with the reversed sub-kernel, for m in
 * [0, Do + T_a - 1); it lands at gx[s m + a - p]. Per group, the channel roles swap (gy's
 * cout channels in, cin out). Stride 1 with p <= K - 1 is one phase whose output is gx itself
 * (padding K - 1 - p): accumulated in place. Otherwise each phase goes through a temporary. */
static int run_input_grad(const hg_conv_geom *g, hg_dtype dt, const void *gy, const void *w,
                          void *gx, hg_arena *s) {
    const size_t es = hg_dtype_size(dt);
    const int64_t k[3] = {g->kd, g->kh, g->kw}, st[3] = {g->sd, g->sh, g->sw};
    const int64_t pad[3] = {g->pd, g->ph, g->pw}, osz[3] = {g->Do, g->Ho, g->Wo};
    const int64_t cout_g = g->cout / g->groups;
    if (conv_is_depthwise(g)) { /* direct: each gy point adds w times itself to its window */
        if (dt == HG_F32) dw_scatter_f32(g, gy, w, gx);
        else dw_scatter_f64(g, gy, w, gx);
        return 0;
    }
    bool in_place = true, strided = false;
    for (int i = 0; i < 3; i++) in_place &= st[i] == 1 && pad[i] <= k[i] - 1, strided |= st[i] > 1;
    if (strided && dt == HG_F32 && hg_conv_avx512_usable(g, false))
        return hg_conv_input_grad_avx512(g, gy, w, gx, s);
    int64_t a[3];
    for (a[0] = 0; a[0] < g->sd; a[0]++)
        for (a[1] = 0; a[1] < g->sh; a[1]++)
            for (a[2] = 0; a[2] < g->sw; a[2]++) {
                int64_t T[3], M[3];
                bool empty = false;
                for (int i = 0; i < 3; i++) {
                    T[i] = (k[i] - a[i] + st[i] - 1) / st[i];
                    M[i] = osz[i] + T[i] - 1;
                    empty |= T[i] < 1;
                }
                if (empty) continue; /* a kernel shorter than the stride: no tap reaches it */
                hg_conv_geom ph = {
                    .N = g->N, .groups = g->groups,
                    .cin = g->cout, .D = g->Do, .H = g->Ho, .W = g->Wo,
                    .cout = g->cin, .kd = T[0], .kh = T[1], .kw = T[2],
                    .sd = 1, .sh = 1, .sw = 1,
                };
                if (in_place) {
                    ph.pd = k[0] - 1 - pad[0], ph.ph = k[1] - 1 - pad[1], ph.pw = k[2] - 1 - pad[2];
                    ph.Do = g->D, ph.Ho = g->H, ph.Wo = g->W;
                } else {
                    ph.pd = T[0] - 1, ph.ph = T[1] - 1, ph.pw = T[2] - 1;
                    ph.Do = M[0], ph.Ho = M[1], ph.Wo = M[2];
                }
                size_t mark = hg_arena_mark(s);
                void *wf = hg_arena_alloc(s, es * (size_t)(g->cin * cout_g * T[0] * T[1] * T[2]));
                int64_t tn = in_place ? 0 : g->N * g->cin * M[0] * M[1] * M[2];
                void *t = in_place ? gx : hg_arena_alloc(s, es * (size_t)tn);
                if (!wf || !t) return -1;
                if (dt == HG_F32) phase_weight_f32(g, a, T, w, wf);
                else phase_weight_f64(g, a, T, w, wf);
                if (run_gather(&ph, dt, gy, wf, t, in_place ? 1.0 : 0.0, s)) return -1;
                if (!in_place) {
                    if (dt == HG_F32) add_phase_f32(g, a, M, t, gx);
                    else add_phase_f64(g, a, M, t, gx);
                }
                hg_arena_release(s, mark);
            }
    return 0;
}

/* ---- argument checking ------------------------------------------------------------------ */
static bool args_ok(const char *op, const hg_conv_args *a, bool transposed) {
    for (int i = 0; i < 3; i++) {
        if (a->stride[i] < 1) { hg_fail("%s: stride[%d] = %d, must be >= 1", op, i, a->stride[i]); return false; }
        if (a->pad[i] < 0) { hg_fail("%s: pad[%d] = %d, must be >= 0", op, i, a->pad[i]); return false; }
        if (a->output_pad[i] < 0 || (transposed && a->output_pad[i] >= a->stride[i])) {
            hg_fail("%s: output_pad[%d] = %d, must be >= 0 and < stride (%d)", op, i,
                    a->output_pad[i], a->stride[i]);
            return false;
        }
        if (!transposed && a->output_pad[i] != 0) {
            hg_fail("%s: output_pad is for the transposed conv only", op);
            return false;
        }
    }
    if (a->groups < 1) { hg_fail("%s: groups = %d, must be >= 1", op, a->groups); return false; }
    return true;
}

/* Checks shared by both ops: 5-D x and w, matching dtypes, bias (C) of the right size. */
static bool tensors_ok(const char *op, const hg_tensor *x, const hg_tensor *w, const hg_tensor *bias,
                       int64_t cout, int groups) {
    char s1[96], s2[96];
    if (x->ndim != 5) {
        hg_fail("%s: input must be 5-D (N, C, D, H, W), got %s", op, hg_tensor_shape_str(x, s1, sizeof s1));
        return false;
    }
    if (w->ndim != 5) {
        hg_fail("%s: weight must be 5-D, got %s", op, hg_tensor_shape_str(w, s1, sizeof s1));
        return false;
    }
    if (w->dtype != x->dtype || (bias && bias->dtype != x->dtype)) {
        hg_fail("%s: dtype mismatch: input %s, weight %s%s%s", op, hg_dtype_name(x->dtype),
                hg_dtype_name(w->dtype), bias ? ", bias " : "", bias ? hg_dtype_name(bias->dtype) : "");
        return false;
    }
    if (x->shape[1] < 1 || cout < 1) {
        hg_fail("%s: needs at least one input and one output channel (input %s, weight %s)", op,
                hg_tensor_shape_str(x, s1, sizeof s1), hg_tensor_shape_str(w, s2, sizeof s2));
        return false;
    }
    if (x->shape[1] % groups) {
        hg_fail("%s: input channels %lld not divisible by groups %d", op, (long long)x->shape[1], groups);
        return false;
    }
    if (cout % groups) {
        hg_fail("%s: output channels %lld not divisible by groups %d", op, (long long)cout, groups);
        return false;
    }
    if (bias && (bias->ndim != 1 || bias->shape[0] != cout)) {
        hg_fail("%s: bias must have shape (%lld), got %s", op, (long long)cout,
                hg_tensor_shape_str(bias, s2, sizeof s2));
        return false;
    }
    for (int i = 2; i < 5; i++)
        if (w->shape[i] < 1) {
            hg_fail("%s: empty kernel %s", op, hg_tensor_shape_str(w, s1, sizeof s1));
            return false;
        }
    return true;
}

static conv_params *make_params(hg_ctx *c, hg_conv_args a, bool transposed, bool has_bias) {
    conv_params *p = hg_alloc(c, sizeof *p);
    if (p) *p = (conv_params){a, transposed, has_bias};
    return p;
}

/* The correlation of conv3d(x, w): x space -> y space. */
static hg_conv_geom conv3d_geom(const hg_tensor *x, const hg_tensor *w, const hg_conv_args *a,
                                const int64_t out_sp[3]) {
    return (hg_conv_geom){
        .N = x->shape[0], .groups = a->groups,
        .cin = x->shape[1], .D = x->shape[2], .H = x->shape[3], .W = x->shape[4],
        .cout = w->shape[0], .Do = out_sp[0], .Ho = out_sp[1], .Wo = out_sp[2],
        .kd = w->shape[2], .kh = w->shape[3], .kw = w->shape[4],
        .sd = a->stride[0], .sh = a->stride[1], .sw = a->stride[2],
        .pd = a->pad[0], .ph = a->pad[1], .pw = a->pad[2],
    };
}

/* The correlation whose adjoint is conv_transpose3d(x, w) -> y: it maps y space (cout
 * channels) to x space (cin channels) with weight w (cin, cout_g, k) read as (cout', cin'_g, k). */
static hg_conv_geom convT_geom(const hg_tensor *x, const hg_tensor *w, const hg_conv_args *a,
                               const int64_t out_sp[3], int64_t cout) {
    return (hg_conv_geom){
        .N = x->shape[0], .groups = a->groups,
        .cin = cout, .D = out_sp[0], .H = out_sp[1], .W = out_sp[2],
        .cout = x->shape[1], .Do = x->shape[2], .Ho = x->shape[3], .Wo = x->shape[4],
        .kd = w->shape[2], .kh = w->shape[3], .kw = w->shape[4],
        .sd = a->stride[0], .sh = a->stride[1], .sw = a->stride[2],
        .pd = a->pad[0], .ph = a->pad[1], .pw = a->pad[2],
    };
}

static void add_bias(hg_dtype dt, hg_tensor *y, const hg_tensor *b) {
    int64_t S = y->shape[2] * y->shape[3] * y->shape[4];
    if (dt == HG_F32) add_bias_f32(y->data, b->data, y->shape[0], y->shape[1], S);
    else add_bias_f64(y->data, b->data, y->shape[0], y->shape[1], S);
}
static void bias_grad(hg_dtype dt, const hg_tensor *gy, hg_tensor *gb) {
    int64_t S = gy->shape[2] * gy->shape[3] * gy->shape[4];
    if (dt == HG_F32) bias_grad_f32(gy->data, gb->data, gy->shape[0], gy->shape[1], S);
    else bias_grad_f64(gy->data, gb->data, gy->shape[0], gy->shape[1], S);
}

/* ---- conv3d ------------------------------------------------------------------------------ */
/* x (N,Cin,D,H,W), w (Cout,Cin/g,kD,kH,kW), bias (Cout) or NULL -> y (N,Cout,Do,Ho,Wo) */
hg_tensor *hg_conv3d(hg_ctx *c, hg_tensor *x, hg_tensor *w, hg_tensor *bias, hg_conv_args a) {
    static const char *op = "conv3d";
    if (!x || !w) return NULL;
    if (a.groups == 0) a.groups = 1;
    if (!args_ok(op, &a, false) || !tensors_ok(op, x, w, bias, w->shape[0], a.groups)) return NULL;
    if (w->shape[1] * a.groups != x->shape[1]) {
        char s1[96], s2[96];
        hg_fail("%s: weight %s expects %lld input channels (groups %d), input is %s", op,
                hg_tensor_shape_str(w, s1, sizeof s1), (long long)(w->shape[1] * a.groups), a.groups,
                hg_tensor_shape_str(x, s2, sizeof s2));
        return NULL;
    }
    int64_t sp[3];
    for (int i = 0; i < 3; i++) {
        int64_t span = x->shape[2 + i] + 2 * a.pad[i] - w->shape[2 + i];
        if (span < 0) {
            char s1[96], s2[96];
            hg_fail("%s: kernel %s larger than padded input %s (pad %d)", op,
                    hg_tensor_shape_str(w, s1, sizeof s1), hg_tensor_shape_str(x, s2, sizeof s2), a.pad[i]);
            return NULL;
        }
        sp[i] = span / a.stride[i] + 1;
    }
    hg_tensor *y = hg_out(c, x->dtype, HG_SHAPE(x->shape[0], w->shape[0], sp[0], sp[1], sp[2]));
    if (!y) return NULL;
    hg_conv_geom g = conv3d_geom(x, w, &a, sp);
    if (y->numel && x->numel && run_gather(&g, x->dtype, x->data, w->data, y->data, 0.0, c->scratch))
        return NULL;
    if (y->numel && !x->numel) memset(y->data, 0, hg_dtype_size(y->dtype) * (size_t)y->numel);
    if (bias) add_bias(x->dtype, y, bias);
    conv_params *p = make_params(c, a, false, bias != NULL);
    if (!p) return NULL;
    hg_tensor *in[3] = {x, w, bias};
    return hg_record(c, HG_OP_CONV3D, y, bias ? 3 : 2, in, p);
}

/* y = gather(x, w) + b:  gx = scatter(gy, w),  gw = gy @ col(x)^T,  gb = sum of gy. */
void hg_conv3d_backward(hg_ctx *c, hg_node *n) {
    const conv_params *p = n->params;
    hg_tensor *x = n->in[0], *w = n->in[1], *gy = n->out->grad;
    hg_conv_geom g = conv3d_geom(x, w, &p->args, &n->out->shape[2]);
    hg_tensor *gx = hg_grad(c, x), *gw = hg_grad(c, w);
    if (gx && run_input_grad(&g, x->dtype, gy->data, w->data, gx->data, c->scratch)) return;
    if (gw && run_weight_grad(&g, x->dtype, x->data, gy->data, gw->data, c->scratch)) return;
    if (p->has_bias) {
        hg_tensor *gb = hg_grad(c, n->in[2]);
        if (gb) bias_grad(x->dtype, gy, gb);
    }
}

/* ---- conv_transpose3d ---------------------------------------------------------------------- */
/* x (N,Cin,D,H,W), w (Cin,Cout/g,kD,kH,kW), bias (Cout) or NULL -> y (N,Cout,Do,Ho,Wo) */
hg_tensor *hg_conv_transpose3d(hg_ctx *c, hg_tensor *x, hg_tensor *w, hg_tensor *bias, hg_conv_args a) {
    static const char *op = "conv_transpose3d";
    if (!x || !w) return NULL;
    if (a.groups == 0) a.groups = 1;
    if (!args_ok(op, &a, true)) return NULL;
    int64_t cout = w->ndim == 5 ? w->shape[1] * a.groups : 0;
    if (!tensors_ok(op, x, w, bias, cout, a.groups)) return NULL;
    if (w->shape[0] != x->shape[1]) {
        char s1[96], s2[96];
        hg_fail("%s: weight %s expects %lld input channels, input is %s", op,
                hg_tensor_shape_str(w, s1, sizeof s1), (long long)w->shape[0],
                hg_tensor_shape_str(x, s2, sizeof s2));
        return NULL;
    }
    int64_t sp[3];
    for (int i = 0; i < 3; i++) {
        sp[i] = (x->shape[2 + i] - 1) * a.stride[i] - 2 * a.pad[i] + w->shape[2 + i] + a.output_pad[i];
        if (sp[i] < 1) {
            char s1[96], s2[96];
            hg_fail("%s: output size %lld along axis %d for input %s, weight %s, pad %d", op,
                    (long long)sp[i], 2 + i, hg_tensor_shape_str(x, s1, sizeof s1),
                    hg_tensor_shape_str(w, s2, sizeof s2), a.pad[i]);
            return NULL;
        }
    }
    hg_tensor *y = hg_tensor_zeros(c->step, x->dtype, HG_SHAPE(x->shape[0], cout, sp[0], sp[1], sp[2]));
    if (!y) return NULL;
    hg_conv_geom g = convT_geom(x, w, &a, sp, cout);
    if (x->numel && run_input_grad(&g, x->dtype, x->data, w->data, y->data, c->scratch)) return NULL;
    if (bias) add_bias(x->dtype, y, bias);
    conv_params *p = make_params(c, a, true, bias != NULL);
    if (!p) return NULL;
    hg_tensor *in[3] = {x, w, bias};
    return hg_record(c, HG_OP_CONV_TRANSPOSE3D, y, bias ? 3 : 2, in, p);
}

/* y = scatter_g(x, w) + b, the adjoint of the correlation g (y space -> x space):
 * gx = gather_g(gy, w),  gw = x @ col_g(gy)^T (weight_grad with the roles of x and gy swapped),
 * gb = sum of gy. */
void hg_conv_transpose3d_backward(hg_ctx *c, hg_node *n) {
    const conv_params *p = n->params;
    hg_tensor *x = n->in[0], *w = n->in[1], *gy = n->out->grad, *y = n->out;
    hg_conv_geom g = convT_geom(x, w, &p->args, &y->shape[2], y->shape[1]);
    hg_tensor *gx = hg_grad(c, x), *gw = hg_grad(c, w);
    if (gx && run_gather(&g, x->dtype, gy->data, w->data, gx->data, 1.0, c->scratch)) return;
    if (gw && run_weight_grad(&g, x->dtype, gy->data, x->data, gw->data, c->scratch)) return;
    if (p->has_bias) {
        hg_tensor *gb = hg_grad(c, n->in[2]);
        if (gb) bias_grad(x->dtype, gy, gb);
    }
}
