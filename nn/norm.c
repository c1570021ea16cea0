/* Instance normalization, channel dropout and nearest upsampling of volumes (N,C,D,H,W), with
 * PyTorch's semantics (InstanceNorm3d, Dropout3d, Upsample(mode="nearest")). */
#include "nn.h"
#include "tensor/op.h"
#include <math.h>
#include <string.h>

static int check_volume(const char *op, const hg_tensor *x, const char *what) {
    if (x->ndim != 5) {
        char s[96];
        return hg_fail("%s: %s must be (N,C,D,H,W), got shape %s", op, what,
                       hg_tensor_shape_str(x, s, sizeof s));
    }
    return 0;
}

/* ---- the per-(n, c) passes of instance norm ---------------------------------------------------
 * Each (n, c) is S voxels, one thread's. The passes below are its loops, written once for
 * both ops (instance_norm3d, and the fused instance_norm_lrelu3d) and cloned for AVX-512 where
 * the CPU has it (the portable build is SSE2: these mixed float / double loops ran scalar, and
 * instance norm took about as long as the U-Net's convolutions' forward). Sums run in
 * NORM_LANES interleaved partial sums (lane j takes the terms i = j mod NORM_LANES) added in
 * lane order at the end: independent chains that vectorise, in an order that depends on S
 * alone, never on the thread count. No FMA contraction (-std=c11), so a clone and the portable
 * code give the same bits. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define NORM_CLONES __attribute__((target_clones("avx512f", "default")))
#else
#define NORM_CLONES
#endif
#define NORM_LANES 16

static double lanes_total(const double part[NORM_LANES]) {
    double s = 0;
    for (int j = 0; j < NORM_LANES; j++) s += part[j];
    return s;
}

/* mean and 1 / sqrt(biased variance + eps) of the S values x, in double (two passes) */
NORM_CLONES static void channel_stats(hg_dtype dt, const void *x, int64_t S, double eps,
                                      double *mean, double *rstd) {
    HG_DISPATCH(dt, {
        const real *xp = x;
        const int64_t body = S - S % NORM_LANES;
        double part[NORM_LANES] = {0};
        for (int64_t i = 0; i < body; i += NORM_LANES)
            for (int j = 0; j < NORM_LANES; j++) part[j] += xp[i + j];
        for (int64_t i = body; i < S; i++) part[i - body] += xp[i];
        const double mu = lanes_total(part) / (double)S;
        memset(part, 0, sizeof part);
        for (int64_t i = 0; i < body; i += NORM_LANES)
            for (int j = 0; j < NORM_LANES; j++) {
                const double d = xp[i + j] - mu;
                part[j] += d * d;
            }
        for (int64_t i = body; i < S; i++) {
            const double d = xp[i] - mu;
            part[i - body] += d * d;
        }
        *mean = mu;
        *rstd = 1.0 / sqrt(lanes_total(part) / (double)S + eps);
    });
}

/* y = (real)(a x + b), then with `lrelu` z = y > 0 ? y : slope y (written to out) */
NORM_CLONES static void channel_affine(hg_dtype dt, const void *x, int64_t S, double a, double b,
                                       bool lrelu, double slope, void *out) {
    HG_DISPATCH(dt, {
        const real *xp = x, sl = (real)slope;
        real *op = out;
        for (int64_t i = 0; i < S; i++) {
            const real y = (real)(a * xp[i] + b);
            op[i] = !lrelu || y > 0 ? y : sl * y;
        }
    });
}

/* The backward's two sums over the S voxels: s_g = sum gy, s_gx = sum gy xhat with
 * xhat = (x - mu) r, where gy = gz, or with `lrelu` the leaky ReLU's gradient
 * gy = y > 0 ? gz : slope gz at the fused forward's y = (real)(r x - mu r). */
#define GRAD_SUMS_TERM(i, lane)                                                                 \
    do {                                                                                        \
        const real y = (real)(a * xp[i] + b), gy = !lrelu || y > 0 ? gp[i] : sl * gp[i];       \
        pg[lane] += gy;                                                                         \
        pgx[lane] += gy * ((xp[i] - mu) * r);                                                   \
    } while (0)
NORM_CLONES static void channel_grad_sums(hg_dtype dt, const void *x, const void *gz, int64_t S,
                                          double mu, double r, bool lrelu, double slope,
                                          double *s_g, double *s_gx) {
    HG_DISPATCH(dt, {
        const real *xp = x, *gp = gz, sl = (real)slope;
        const double a = r, b = 0.0 - mu * a;
        const int64_t body = S - S % NORM_LANES;
        double pg[NORM_LANES] = {0}, pgx[NORM_LANES] = {0};
        for (int64_t i = 0; i < body; i += NORM_LANES)
            for (int j = 0; j < NORM_LANES; j++) GRAD_SUMS_TERM(i + j, j);
        for (int64_t i = body; i < S; i++) GRAD_SUMS_TERM(i, i - body);
        *s_g = lanes_total(pg);
        *s_gx = lanes_total(pgx);
    });
}
#undef GRAD_SUMS_TERM

/* gx += r (g gy - mean_gxhat - xhat mean_gxhat_xhat), gy as in channel_grad_sums */
NORM_CLONES static void channel_grad(hg_dtype dt, const void *x, const void *gz, int64_t S,
                                     double mu, double r, double g, double mean_gxhat,
                                     double mean_gxhat_xhat, bool lrelu, double slope, void *gx) {
    HG_DISPATCH(dt, {
        const real *xp = x, *gp = gz, sl = (real)slope;
        real *gxp = gx;
        const double a = r, b = 0.0 - mu * a;
        for (int64_t i = 0; i < S; i++) {
            const real y = (real)(a * xp[i] + b), gy = !lrelu || y > 0 ? gp[i] : sl * gp[i];
            const double xhat = (xp[i] - mu) * r;
            gxp[i] += (real)(r * (g * gy - mean_gxhat - xhat * mean_gxhat_xhat));
        }
    });
}

/* ---- instance_norm3d -------------------------------------------------------------------- */

/* What the backward needs: per (n, c) the mean and 1/sqrt(var + eps) of the forward, and
 * where gamma and beta sit among the node's inputs (-1: absent). */
typedef struct inorm_saved {
    int64_t N, C, S;          /* S = D*H*W */
    int gamma_in, beta_in;
    double *mean, *rstd;      /* (N*C) */
} inorm_saved;

static int check_channel_vector(const char *what, const hg_tensor *v, const hg_tensor *x) {
    char s[96];
    if (v->ndim != 1 || v->shape[0] != x->shape[1])
        return hg_fail("instance_norm3d: %s must have shape (%lld), got %s", what,
                       (long long)x->shape[1], hg_tensor_shape_str(v, s, sizeof s));
    if (v->dtype != x->dtype)
        return hg_fail("instance_norm3d: %s is %s, x is %s", what, hg_dtype_name(v->dtype),
                       hg_dtype_name(x->dtype));
    return 0;
}

/* x (N,C,D,H,W), gamma (C) or NULL, beta (C) or NULL -> y (N,C,D,H,W):
 *   y = gamma[c] * (x - mean_nc) / sqrt(var_nc + eps) + beta[c],
 * mean and biased variance over the S = D*H*W voxels of each (n, c), accumulated in double. */
hg_tensor *hg_instance_norm3d(hg_ctx *c, hg_tensor *x, hg_tensor *gamma, hg_tensor *beta, double eps) {
    if (!x) return NULL;
    if (check_volume("instance_norm3d", x, "x")) return NULL;
    if (gamma && check_channel_vector("gamma", gamma, x)) return NULL;
    if (beta && check_channel_vector("beta", beta, x)) return NULL;
    if (!(eps >= 0) || !isfinite(eps)) { hg_fail("instance_norm3d: eps must be finite and >= 0, got %g", eps); return NULL; }
    const int64_t N = x->shape[0], C = x->shape[1], S = x->shape[2] * x->shape[3] * x->shape[4];
    if (S == 0) { hg_fail("instance_norm3d: x has no voxels"); return NULL; }
    hg_tensor *y = hg_out(c, x->dtype, x->ndim, x->shape);
    inorm_saved *sv = hg_alloc(c, sizeof *sv);
    double *mean = hg_alloc(c, sizeof(double) * (size_t)(N * C + 1));
    double *rstd = hg_alloc(c, sizeof(double) * (size_t)(N * C + 1));
    if (!y || !sv || !mean || !rstd) return NULL;
    int bad = 0;
    HG_DISPATCH(x->dtype, {
        const real *xd = x->data;
        const real *gd = gamma ? gamma->data : NULL, *bd = beta ? beta->data : NULL;
        real *yd = y->data;
        _Pragma("omp parallel for schedule(dynamic, 1) reduction(|:bad)")
        for (int64_t nc = 0; nc < N * C; nc++) {
            const real *xp = xd + nc * S;
            real *yp = yd + nc * S;
            double mu, r;
            channel_stats(x->dtype, xp, S, eps, &mu, &r);
            if (!isfinite(mu) || !isfinite(r)) bad = 1;
            mean[nc] = mu;
            rstd[nc] = r;
            int64_t ch = nc % C;
            /* y = a x + b with a = gamma r, b = beta - mu a */
            double a = (gd ? gd[ch] : 1.0) * r, b = (bd ? bd[ch] : 0.0) - mu * a;
            channel_affine(x->dtype, xp, S, a, b, false, 0, yp);
        }
    });
    if (bad) { hg_fail("instance_norm3d: x has NaN or Inf values (or zero variance with eps 0)"); return NULL; }
    hg_tensor *in[3] = {x};
    int n_in = 1;
    *sv = (inorm_saved){N, C, S, -1, -1, mean, rstd};
    if (gamma) { sv->gamma_in = n_in; in[n_in++] = gamma; }
    if (beta) { sv->beta_in = n_in; in[n_in++] = beta; }
    return hg_record(c, HG_OP_INSTANCE_NORM3D, y, n_in, in, sv);
}

/* With xhat = (x - mu) r, r = (var + eps)^-1/2, and gxhat = gy gamma, per (n, c) over S voxels:
 *   d mu / d x_j = 1/S,   d r / d x_j = -r^3 (x_j - mu) / S = -r^2 xhat_j / S,
 *   d xhat_i / d x_j = r (delta_ij - 1/S) - r xhat_i xhat_j / S,
 * so gx_j = sum_i gxhat_i d xhat_i / d x_j = r (gxhat_j - mean(gxhat) - xhat_j mean(gxhat xhat)).
 * gamma and beta: ggamma[c] = sum_{n,i} gy xhat, gbeta[c] = sum_{n,i} gy. */
void hg_instance_norm3d_backward(hg_ctx *c, hg_node *n) {
    const inorm_saved *sv = n->params;
    hg_tensor *x = n->in[0], *gy = n->out->grad;
    hg_tensor *gamma = sv->gamma_in >= 0 ? n->in[sv->gamma_in] : NULL;
    hg_tensor *beta = sv->beta_in >= 0 ? n->in[sv->beta_in] : NULL;
    hg_tensor *gx = hg_grad(c, x);
    hg_tensor *ggamma = gamma ? hg_grad(c, gamma) : NULL, *gbeta = beta ? hg_grad(c, beta) : NULL;
    const int64_t N = sv->N, C = sv->C, S = sv->S;
    size_t mark = hg_arena_mark(c->scratch);
    /* per (n, c) sums of gy and gy xhat, reduced over n afterwards (no races) */
    double *sum_gy = hg_arena_alloc(c->scratch, sizeof(double) * (size_t)(N * C));
    double *sum_gy_xhat = hg_arena_alloc(c->scratch, sizeof(double) * (size_t)(N * C));
    if (!sum_gy || !sum_gy_xhat) { hg_arena_release(c->scratch, mark); return; }
    HG_DISPATCH(x->dtype, {
        const real *xd = x->data, *gyd = gy->data;
        const real *gd = gamma ? gamma->data : NULL;
        real *gxd = gx ? gx->data : NULL;
        _Pragma("omp parallel for schedule(dynamic, 1)")
        for (int64_t nc = 0; nc < N * C; nc++) {
            const real *xp = xd + nc * S, *gp = gyd + nc * S;
            const double mu = sv->mean[nc], r = sv->rstd[nc];
            double s_g, s_gx;
            channel_grad_sums(x->dtype, xp, gp, S, mu, r, false, 0, &s_g, &s_gx);
            sum_gy[nc] = s_g;
            sum_gy_xhat[nc] = s_gx;
            if (!gxd) continue;
            const double g = gd ? gd[nc % C] : 1.0;
            const double mean_gxhat = g * s_g / (double)S, mean_gxhat_xhat = g * s_gx / (double)S;
            channel_grad(x->dtype, xp, gp, S, mu, r, g, mean_gxhat, mean_gxhat_xhat, false, 0,
                         gxd + nc * S);
        }
        for (int64_t ch = 0; ch < C; ch++) {
            double a = 0, b = 0;
            for (int64_t k = 0; k < N; k++) { a += sum_gy_xhat[k * C + ch]; b += sum_gy[k * C + ch]; }
            if (ggamma) ((real *)ggamma->data)[ch] += (real)a;
            if (gbeta) ((real *)gbeta->data)[ch] += (real)b;
        }
    });
    hg_arena_release(c->scratch, mark);
}

/* ---- instance_norm3d + leaky_relu, fused ------------------------------------------------------
 * z = leaky_relu(instance_norm3d(x)) (no gamma, beta: the U-Net's pairs), the same arithmetic
 * as the two ops (equal bit for bit, output and gradient) in one pass over the volume each
 * way, without the normalized volume in memory: the backward recomputes it. */
typedef struct inorm_lrelu_saved {
    int64_t N, C, S;
    double slope;
    double *mean, *rstd; /* (N*C) */
} inorm_lrelu_saved;

/* x (N,C,D,H,W) -> z (N,C,D,H,W): y = (x - mean_nc) rstd_nc, z = y > 0 ? y : slope y. */
hg_tensor *hg_instance_norm_lrelu3d(hg_ctx *c, hg_tensor *x, double eps, double slope) {
    if (!x) return NULL;
    if (check_volume("instance_norm_lrelu3d", x, "x")) return NULL;
    if (!(eps >= 0) || !isfinite(eps)) { hg_fail("instance_norm_lrelu3d: eps must be finite and >= 0, got %g", eps); return NULL; }
    if (!isfinite(slope)) { hg_fail("instance_norm_lrelu3d: slope must be finite, got %g", slope); return NULL; }
    const int64_t N = x->shape[0], C = x->shape[1], S = x->shape[2] * x->shape[3] * x->shape[4];
    if (S == 0) { hg_fail("instance_norm_lrelu3d: x has no voxels"); return NULL; }
    hg_tensor *z = hg_out(c, x->dtype, x->ndim, x->shape);
    inorm_lrelu_saved *sv = hg_alloc(c, sizeof *sv);
    double *mean = hg_alloc(c, sizeof(double) * (size_t)(N * C + 1));
    double *rstd = hg_alloc(c, sizeof(double) * (size_t)(N * C + 1));
    if (!z || !sv || !mean || !rstd) return NULL;
    int bad = 0;
    HG_DISPATCH(x->dtype, {
        const real *xd = x->data;
        real *zd = z->data;
        _Pragma("omp parallel for schedule(dynamic, 1) reduction(|:bad)")
        for (int64_t nc = 0; nc < N * C; nc++) {
            const real *xp = xd + nc * S;
            real *zp = zd + nc * S;
            double mu, r;
            channel_stats(x->dtype, xp, S, eps, &mu, &r);
            if (!isfinite(mu) || !isfinite(r)) bad = 1;
            mean[nc] = mu;
            rstd[nc] = r;
            const double a = r, b = 0.0 - mu * a; /* instance_norm3d's y = a x + b, gamma 1, beta 0 */
            channel_affine(x->dtype, xp, S, a, b, true, slope, zp);
        }
    });
    if (bad) { hg_fail("instance_norm_lrelu3d: x has NaN or Inf values (or zero variance with eps 0)"); return NULL; }
    *sv = (inorm_lrelu_saved){N, C, S, slope, mean, rstd};
    return hg_record(c, HG_OP_INSTANCE_NORM_LRELU3D, z, 1, &x, sv);
}

/* gy = gz (y > 0 ? 1 : slope) with y recomputed as the forward made it, then instance_norm3d's
 * rule (gamma 1): gx = r (gy - mean(gy) - xhat mean(gy xhat)). */
void hg_instance_norm_lrelu3d_backward(hg_ctx *c, hg_node *n) {
    const inorm_lrelu_saved *sv = n->params;
    hg_tensor *x = n->in[0], *gx = hg_grad(c, x);
    if (!gx) return;
    const int64_t N = sv->N, C = sv->C, S = sv->S;
    HG_DISPATCH(x->dtype, {
        const real *xd = x->data, *gzd = n->out->grad->data;
        real *gxd = gx->data;
        _Pragma("omp parallel for schedule(dynamic, 1)")
        for (int64_t nc = 0; nc < N * C; nc++) {
            const real *xp = xd + nc * S, *gp = gzd + nc * S;
            const double mu = sv->mean[nc], r = sv->rstd[nc];
            double s_g, s_gx;
            channel_grad_sums(x->dtype, xp, gp, S, mu, r, true, sv->slope, &s_g, &s_gx);
            channel_grad(x->dtype, xp, gp, S, mu, r, 1.0, s_g / (double)S, s_gx / (double)S, true,
                         sv->slope, gxd + nc * S);
        }
    });
}

/* ---- dropout3d ---------------------------------------------------------------------------- */

/* The factor of every (n, c): 0 for a dropped channel, 1/(1-p) for a kept one. */
typedef struct dropout_saved { int64_t NC, S; double *factor; } dropout_saved;

/* x (N,C,D,H,W) -> (N,C,D,H,W). One Bernoulli draw per (n, c) in that order: dropped with
 * probability p. p = 1 drops everything (PyTorch returns zeros); p = 0 and eval are identity. */
hg_tensor *hg_dropout3d(hg_ctx *c, hg_tensor *x, double p, hg_rng *rng) {
    if (!x) return NULL;
    if (check_volume("dropout3d", x, "x")) return NULL;
    if (!(p >= 0 && p <= 1)) { hg_fail("dropout3d: p must be in [0, 1], got %g", p); return NULL; }
    if (!c->training || p == 0) return x;
    if (!rng) { hg_fail("dropout3d: training mode needs a generator (rng is NULL)"); return NULL; }
    const int64_t NC = x->shape[0] * x->shape[1], S = x->numel / (NC ? NC : 1);
    hg_tensor *y = hg_out(c, x->dtype, x->ndim, x->shape);
    dropout_saved *sv = hg_alloc(c, sizeof *sv);
    double *factor = hg_alloc(c, sizeof(double) * (size_t)(NC + 1));
    if (!y || !sv || !factor) return NULL;
    const double keep_scale = p < 1 ? 1.0 / (1.0 - p) : 0.0;
    for (int64_t k = 0; k < NC; k++) factor[k] = hg_rng_bernoulli(rng, p) ? 0.0 : keep_scale;
    HG_DISPATCH(x->dtype, {
        const real *xd = x->data;
        real *yd = y->data;
        _Pragma("omp parallel for schedule(static)")
        for (int64_t k = 0; k < NC; k++) {
            const real f = (real)factor[k];
            for (int64_t i = 0; i < S; i++) yd[k * S + i] = xd[k * S + i] * f;
        }
    });
    *sv = (dropout_saved){NC, S, factor};
    return hg_record(c, HG_OP_DROPOUT3D, y, 1, &x, sv);
}

/* y = f_nc x, so gx = f_nc gy with the forward's own factors. */
void hg_dropout3d_backward(hg_ctx *c, hg_node *n) {
    const dropout_saved *sv = n->params;
    hg_tensor *gx = hg_grad(c, n->in[0]);
    if (!gx) return;
    const int64_t NC = sv->NC, S = sv->S;
    HG_DISPATCH(gx->dtype, {
        const real *gy = n->out->grad->data;
        real *g = gx->data;
        _Pragma("omp parallel for schedule(static)")
        for (int64_t k = 0; k < NC; k++) {
            const real f = (real)sv->factor[k];
            for (int64_t i = 0; i < S; i++) g[k * S + i] += gy[k * S + i] * f;
        }
    });
}

/* ---- upsample_nearest3d ----------------------------------------------------------------- */

typedef struct upsample_saved { int scale; } upsample_saved;

/* x (N,C,D,H,W) -> (N,C,sD,sH,sW), y[n,c,d,h,w] = x[n,c,d/s,h/s,w/s]
 * (PyTorch's nearest with an integer scale_factor: src = floor(dst / s)). */
hg_tensor *hg_upsample_nearest3d(hg_ctx *c, hg_tensor *x, int scale) {
    if (!x) return NULL;
    if (check_volume("upsample_nearest3d", x, "x")) return NULL;
    if (scale < 1 || scale > 1024) { hg_fail("upsample_nearest3d: scale must be in [1, 1024], got %d", scale); return NULL; }
    const int64_t NC = x->shape[0] * x->shape[1], D = x->shape[2], H = x->shape[3], W = x->shape[4];
    const int64_t s = scale, Do = D * s, Ho = H * s, Wo = W * s;
    hg_tensor *y = hg_out(c, x->dtype, HG_SHAPE(x->shape[0], x->shape[1], Do, Ho, Wo));
    upsample_saved *sv = hg_alloc(c, sizeof *sv);
    if (!y || !sv) return NULL;
    HG_DISPATCH(x->dtype, {
        const real *xd = x->data;
        real *yd = y->data;
        _Pragma("omp parallel for collapse(2) schedule(static)")
        for (int64_t k = 0; k < NC; k++)
            for (int64_t od = 0; od < Do; od++)
                for (int64_t oh = 0; oh < Ho; oh++) {
                    const real *src = xd + ((k * D + od / s) * H + oh / s) * W;
                    real *dst = yd + ((k * Do + od) * Ho + oh) * Wo;
                    if (oh % s) { /* the row above, again */
                        memcpy(dst, dst - Wo, sizeof(real) * (size_t)Wo);
                        continue;
                    }
                    if (s == 2) /* the U-Net's case, without a division per voxel */
                        for (int64_t w = 0; w < W; w++) dst[2 * w] = dst[2 * w + 1] = src[w];
                    else
                        for (int64_t ow = 0; ow < Wo; ow++) dst[ow] = src[ow / s];
                }
    });
    sv->scale = scale;
    return hg_record(c, HG_OP_UPSAMPLE_NEAREST3D, y, 1, &x, sv);
}

/* Every input voxel feeds an s x s x s block of the output: its gradient is the block's sum
 * (a gather per input voxel, so threads never write the same element). */
void hg_upsample_nearest3d_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *x = n->in[0], *gx = hg_grad(c, x);
    if (!gx) return;
    const int64_t s = ((const upsample_saved *)n->params)->scale;
    const int64_t NC = x->shape[0] * x->shape[1], D = x->shape[2], H = x->shape[3], W = x->shape[4];
    const int64_t Ho = H * s, Wo = W * s;
    HG_DISPATCH(x->dtype, {
        const real *gy = n->out->grad->data;
        real *g = gx->data;
        _Pragma("omp parallel for collapse(2) schedule(static)")
        for (int64_t k = 0; k < NC; k++)
            for (int64_t d = 0; d < D; d++)
                for (int64_t h = 0; h < H; h++)
                    for (int64_t w = 0; w < W; w++) {
                        real acc = 0;
                        for (int64_t a = 0; a < s; a++)
                            for (int64_t b = 0; b < s; b++) {
                                const real *row = gy + ((k * D * s + d * s + a) * Ho + h * s + b) * Wo + w * s;
                                for (int64_t e = 0; e < s; e++) acc += row[e];
                            }
                        g[((k * D + d) * H + h) * W + w] += acc;
                    }
    });
}
