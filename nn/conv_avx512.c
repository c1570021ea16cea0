/* AVX-512 direct convolution kernels for float32: the forward of any conv with a kernel larger
 * than 1x1x1 (strided or not), the input gradient (stride 1: a stride-1 correlation with the
 * flipped weight, through gather; strided: hg_conv_input_grad_avx512, phase by phase) and the
 * weight gradient. Chosen at run time when the CPU has AVX-512F; conv.c falls back to im2col
 * + OpenBLAS otherwise.
 *
 * Why: OpenBLAS runs its AVX2 (Haswell) sgemm here, while the cores execute two 512-bit FMAs
 * per cycle; and im2col costs a full write + read of a column matrix Kg times the output.
 * Direct kernels read the input in place: the input of one sample and group is copied once
 * into a zero-padded block xp (channels, Dq, Hq, Wq) (polyphase for strides, see `padded`),
 * and an output plane od is computed on the padded plane's grid, flattened: position
 * q = oh Wq + ow, q in [0, Lp) (Lp = Ho Wq rounded up to 16). The tap r = (ci, kd, kh, kw) of
 * output q then reads xp at
 *     od P + q + off[r],   off[r] = ci CS + kd P + kh Wq + kw   (stride 1; P = Hq Wq),
 * the same offset for every q: sixteen consecutive outputs read sixteen consecutive inputs,
 * one unaligned vector load. Lanes with ow >= Wo (or q >= Ho Wq) are computed and dropped
 * (Wq / Wo extra work: 3 % at 64^3, 12 % at 16^3, 25 % at 8^3, 2x at 4^3).
 *
 * gather      y[co, od, q] = sum_r w[co, r] xp[od P + q + off[r]]
 *             register tile: 8 output channels x 3 vectors of 16 positions (24 accumulators;
 *             per tap 3 loads + 8 broadcasts for 24 FMAs); channels padded to 8 with zeros.
 * weight_grad gw[co, r] += sum_{od, q} gyp[co, od, q] xp[od P + q + off[r]]
 *             with gy copied to the same padded plane layout, zeros in the dropped lanes;
 *             register tile: 4 channels x 6 taps (24 accumulators of 16 partial sums, per
 *             vector 4 + 6 loads for 24 FMAs), over blocks of ~2048 positions.
 * Small planes (4^3, 8^3: most lanes would be dropped) with >= 32 channels use twins that
 * vectorise over 16 output channels instead (gather_channels_avx512, weight_grad_channels_avx512).
 * Threads (OpenMP; 1 unless HG_CONV_THREADS says more, see hg_conv_threads): gather splits output
 * planes, weight_grad chunks of 4-channel blocks; OpenBLAS is not involved. */
#include "nn/conv_internal.h"
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX512_BUILD 1
#else
#define HAVE_AVX512_BUILD 0
#endif

static int simd_state = -1; /* -1: not decided yet */
static int64_t n_calls;     /* kernels run, for tests that must know which path ran */

int64_t hg_conv_avx512_calls(void) { return n_calls; }

void hg_conv_use_simd(bool on) {
#if HAVE_AVX512_BUILD
    simd_state = on && __builtin_cpu_supports("avx512f");
#else
    (void)on;
    simd_state = 0;
#endif
}

static bool simd_on(void) {
    if (simd_state < 0) {
        const char *e = getenv("HG_CONV_SIMD");
        hg_conv_use_simd(!(e && strcmp(e, "0") == 0));
    }
    return simd_state == 1;
}

/* Threads for the conv kernels: OpenMP's count (omp_get_max_threads: --threads, or
 * OMP_NUM_THREADS, or all cores) unless HG_CONV_THREADS or hg_conv_set_threads says otherwise.
 * Both vCPUs of this 2-vCPU machine: ~1.5x the conv rate of one when the machine is idle
 * (202 against 135 GFLOP/s for the U-Net's suite); on a machine whose other processes keep
 * the CPUs busy, two threads can be slower than one (a parallel region ends in a barrier that
 * waits for a preempted thread): run with --threads 1 (or HG_CONV_THREADS=1) there. The
 * results do not depend on the count (threads split outputs, never the terms of a sum). */
static int n_threads = -1;

void hg_conv_set_threads(int n) { n_threads = n > 0 ? n : -1; }

int hg_conv_threads(double flops) {
    if (flops < 4e6) return 1; /* small work does not pay for the fork */
    if (n_threads > 0) return n_threads;
    const char *e = getenv("HG_CONV_THREADS");
    return e && atoi(e) > 0 ? atoi(e) : omp_get_max_threads();
}

/* The padded layout of one sample and group. With stride s > 1 along an axis, the padded
 * input is split into its s phases (polyphase form): phase a holds the padded positions
 * s i + a at i, so that output o's tap k, at padded position s o + k, is phase k mod s at
 * o + k / s -- again consecutive inputs for consecutive outputs. A strided correlation is thus
 * a stride-1 correlation over cin_g x (phases) channels, with the tap list picking phases. */
typedef struct padded {
    int64_t Dq, Hq, Wq;         /* per-phase grid: ceil((D + 2 pd) / sd), ... */
    int64_t nph;                /* sd sh sw phases per channel */
    int64_t P, Lp;              /* P = Hq Wq (plane), Lp = Ho Wq rounded up to 16 */
    int64_t CS;                 /* stride of one (channel, phase) grid: Dq P */
    int64_t size;               /* floats in xp, with a tail for the dropped lanes' reads */
} padded;

static padded padded_layout(const hg_conv_geom *g) {
    padded p;
    p.Dq = (g->D + 2 * g->pd + g->sd - 1) / g->sd;
    p.Hq = (g->H + 2 * g->ph + g->sh - 1) / g->sh;
    p.Wq = (g->W + 2 * g->pw + g->sw - 1) / g->sw;
    p.nph = g->sd * g->sh * g->sw;
    p.P = p.Hq * p.Wq;
    p.Lp = (g->Ho * p.Wq + 15) / 16 * 16;
    p.CS = p.Dq * p.P;
    /* the furthest read is (C - 1) CS + (Dq - 1) P + Lp - 1 + ((kh - 1) / sh) Wq + (kw - 1) / sw
     * with C = cin_g nph; less than C CS + 16 + kw since Lp - 1 + ((kh - 1) / sh) Wq < P + 15 */
    p.size = (g->cin / g->groups) * p.nph * p.CS + 32 + g->kw;
    return p;
}

bool hg_conv_avx512_usable(const hg_conv_geom *g, bool weight_grad) {
    if (!simd_on()) return false;
    (void)weight_grad;
    int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    if (g->kd * g->kh * g->kw == 1) return false; /* pointwise: a plain sgemm already */
    if (g->Do < 1 || g->Ho < 1 || g->Wo < 1) return false;
    /* offsets into the padded blocks are 32-bit: x's block, and gy's block padded by
     * ceil(k / s) - 1 for the strided input gradient */
    padded p = padded_layout(g);
    int64_t td = (g->kd + g->sd - 1) / g->sd, th = (g->kh + g->sh - 1) / g->sh,
            tw = (g->kw + g->sw - 1) / g->sw;
    int64_t gy_block = cout_g * (g->Do + 2 * td) * (g->Ho + 2 * th) * (g->Wo + 2 * tw) + 64;
    return p.size + p.Lp < INT32_MAX && gy_block < INT32_MAX &&
           cin_g * g->kd * g->kh * g->kw < INT32_MAX;
}

#if HAVE_AVX512_BUILD

/* xp (cin_g, phases, Dq, Hq, Wq) = x_g (cin_g, D, H, W) zero-padded, in polyphase form:
 * phase (a, b, c) at (i, j, l) holds padded position (sd i + a, sh j + b, sw l + c). Every
 * float of xp is written once (no memset of the whole block first), and the loops follow the
 * source rows in order, each row read once for its sw phases. */
__attribute__((target("avx512f"))) static void pad_input(const hg_conv_geom *g, const padded *p,
                                                          const float *x, float *xp, int nt) {
    const int64_t cin_g = g->cin / g->groups;
#pragma omp parallel for num_threads(nt) schedule(static)
    for (int64_t ci = 0; ci < cin_g; ci++)
        for (int64_t i = 0; i < p->Dq; i++)
            for (int64_t a = 0; a < g->sd; a++) {
                int64_t d = g->sd * i + a - g->pd;
                bool d_in = d >= 0 && d < g->D;
                for (int64_t j = 0; j < p->Hq; j++)
                    for (int64_t b = 0; b < g->sh; b++) {
                        int64_t h = g->sh * j + b - g->ph;
                        bool in = d_in && h >= 0 && h < g->H;
                        const float *src = in ? x + ((ci * g->D + d) * g->H + h) * g->W - g->pw : NULL;
                        for (int64_t c = 0; c < g->sw; c++) {
                            float *row = xp + (ci * p->nph + (a * g->sh + b) * g->sw + c) * p->CS +
                                         i * p->P + j * p->Wq;
                            if (!in) {
                                memset(row, 0, sizeof(float) * (size_t)p->Wq);
                                continue;
                            }
                            /* columns l whose source w = sw l + c - pw lies in [0, W) */
                            int64_t l0 = g->pw > c ? (g->pw - c + g->sw - 1) / g->sw : 0;
                            int64_t l1 = (g->W + g->pw - c + g->sw - 1) / g->sw;
                            if (l1 > p->Wq) l1 = p->Wq;
                            if (l1 < l0) l1 = l0;
                            for (int64_t l = 0; l < l0; l++) row[l] = 0;
                            if (g->sw == 1)
                                memcpy(row + l0, src + l0, sizeof(float) * (size_t)(l1 - l0));
                            else if (g->sw == 2) /* the U-Net's strides: a constant one vectorises */
                                for (int64_t l = l0; l < l1; l++) row[l] = src[2 * l + c];
                            else
                                for (int64_t l = l0; l < l1; l++) row[l] = src[g->sw * l + c];
                            for (int64_t l = l1; l < p->Wq; l++) row[l] = 0;
                        }
                    }
            }
    int64_t body = cin_g * p->nph * p->CS;
    memset(xp + body, 0, sizeof(float) * (size_t)(p->size - body));
}

/* off[r] for r = (ci, kd, kh, kw) in weight order: phase (kd mod sd, ...) at (kd / sd, ...). */
static void tap_offsets(const hg_conv_geom *g, const padded *p, int32_t *off) {
    int64_t cin_g = g->cin / g->groups, r = 0;
    for (int64_t ci = 0; ci < cin_g; ci++)
        for (int64_t kd = 0; kd < g->kd; kd++)
            for (int64_t kh = 0; kh < g->kh; kh++)
                for (int64_t kw = 0; kw < g->kw; kw++) {
                    int64_t phase = ((kd % g->sd) * g->sh + kh % g->sh) * g->sw + kw % g->sw;
                    off[r++] = (int32_t)((ci * p->nph + phase) * p->CS + (kd / g->sd) * p->P +
                                         (kh / g->sh) * p->Wq + kw / g->sw);
                }
}

/* 8 channels x NV vectors: yb[j ys + 16 v ...] = sum_r wp[8 r + j] xb[off[r] + 16 v ...] */
static inline __attribute__((always_inline, target("avx512f"))) void
gather_tile(int NV, const float *xb, const int32_t *off, int64_t K, const float *wp, float *yb,
            int64_t ys) {
    __m512 acc[8][3];
    for (int j = 0; j < 8; j++)
        for (int v = 0; v < NV; v++) acc[j][v] = _mm512_setzero_ps();
    for (int64_t r = 0; r < K; r++) {
        const float *xr = xb + off[r];
        const float *wr = wp + 8 * r;
        __m512 xv[3];
        for (int v = 0; v < NV; v++) xv[v] = _mm512_loadu_ps(xr + 16 * v);
        for (int j = 0; j < 8; j++) {
            __m512 wj = _mm512_set1_ps(wr[j]);
            for (int v = 0; v < NV; v++) acc[j][v] = _mm512_fmadd_ps(wj, xv[v], acc[j][v]);
        }
    }
    for (int j = 0; j < 8; j++)
        for (int v = 0; v < NV; v++) _mm512_storeu_ps(yb + j * ys + 16 * v, acc[j][v]);
}
__attribute__((target("avx512f"))) static void gather_tile3(const float *xb, const int32_t *off, int64_t K, const float *wp, float *yb, int64_t ys) { gather_tile(3, xb, off, K, wp, yb, ys); }
__attribute__((target("avx512f"))) static void gather_tile2(const float *xb, const int32_t *off, int64_t K, const float *wp, float *yb, int64_t ys) { gather_tile(2, xb, off, K, wp, yb, ys); }
__attribute__((target("avx512f"))) static void gather_tile1(const float *xb, const int32_t *off, int64_t K, const float *wp, float *yb, int64_t ys) { gather_tile(1, xb, off, K, wp, yb, ys); }
/* The tile at the start of a run of `left` positions (a multiple of 16): 3 vectors, or what
 * is left of the run. */
static void gather_tile_at(const float *xb, const int32_t *off, int64_t K, const float *wp, float *yb,
                           int64_t ys, int64_t left) {
    if (left >= 48) gather_tile3(xb, off, K, wp, yb, ys);
    else if (left >= 32) gather_tile2(xb, off, K, wp, yb, ys);
    else gather_tile1(xb, off, K, wp, yb, ys);
}

/* dst (cout_p / B, Kg, B) <- w_g (cout_g, Kg): for one tap, B channels' weights side by side,
 * zeros for the padding channels cout_g..cout_p. A transpose; rows are read in order. (Where
 * the planes are tiny -- 4^3 -- there are only ~64 FMAs per weight, and this pass is a
 * noticeable part of the conv.) */
static void pack_weights(const float *wg, int64_t cout_g, int64_t cout_p, int64_t Kg, int B,
                         float *dst) {
    for (int64_t cb = 0; cb < cout_p / B; cb++)
        for (int64_t j = 0; j < B; j++) {
            const int64_t co = cb * B + j;
            float *d = dst + cb * Kg * B + j;
            if (co >= cout_g)
                for (int64_t r = 0; r < Kg; r++) d[r * B] = 0;
            else
                for (int64_t r = 0; r < Kg; r++) d[r * B] = wg[co * Kg + r];
        }
}

/* ---- channel-vectorised gather, for small planes --------------------------------------------
 * On a 4^3 or 8^3 plane the flattened-plane layout computes mostly dropped lanes (Lp = 32 for
 * 16 outputs at 4^3). There the channels are many (128, 256), so vectorise over 16 output
 * channels instead: a tile is 32 channels x 12 output points anywhere in the volume (each with
 * its own base offset into xp), every lane useful:
 *     acc[j][v] += w[r, 32 cb + 16 v ...] * xp[base_j + off[r]]     (per tap 2 loads,
 *                                                                     12 broadcasts, 24 FMAs) */
#define CV_NP 12
static inline __attribute__((always_inline, target("avx512f"))) void
cv_tile(const float *const *xj, const int32_t *off, int64_t K, const float *wq, float *tmp) {
    __m512 acc[CV_NP][2];
    for (int j = 0; j < CV_NP; j++) acc[j][0] = acc[j][1] = _mm512_setzero_ps();
    for (int64_t r = 0; r < K; r++) {
        const __m512 w0 = _mm512_loadu_ps(wq + 32 * r), w1 = _mm512_loadu_ps(wq + 32 * r + 16);
        const int32_t o = off[r];
        for (int j = 0; j < CV_NP; j++) {
            __m512 xv = _mm512_set1_ps(xj[j][o]);
            acc[j][0] = _mm512_fmadd_ps(w0, xv, acc[j][0]);
            acc[j][1] = _mm512_fmadd_ps(w1, xv, acc[j][1]);
        }
    }
    for (int j = 0; j < CV_NP; j++) {
        _mm512_storeu_ps(tmp + 32 * j, acc[j][0]);
        _mm512_storeu_ps(tmp + 32 * j + 16, acc[j][1]);
    }
}
__attribute__((target("avx512f"))) static void cv_tile12(const float *const *xj, const int32_t *off,
                                                         int64_t K, const float *wq, float *tmp) {
    cv_tile(xj, off, K, wq, tmp);
}

/* Is the flattened-plane layout wasteful enough (and are there channels enough) to vectorise
 * over channels instead? */
static bool use_channel_vectors(const hg_conv_geom *g, const padded *p) {
    return g->cout / g->groups >= 32 && (double)g->Ho * g->Wo < 0.85 * (double)p->Lp;
}

static int gather_channels_avx512(const hg_conv_geom *g, const padded *p, const float *x,
                                  const float *w, float *y, float beta, hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t Kg = cin_g * g->kd * g->kh * g->kw;
    const int64_t S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const int64_t cout_p = (cout_g + 31) / 32 * 32, n_cb = cout_p / 32;
    const int64_t n_tiles = (S_out + CV_NP - 1) / CV_NP;
    const int nt = hg_conv_threads(2.0 * Kg * cout_p * S_out);
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p->size);
    float *wq = hg_arena_alloc(scratch, sizeof(float) * (size_t)(cout_p * Kg));
    int32_t *off = hg_arena_alloc(scratch, sizeof(int32_t) * (size_t)Kg);
    int64_t *base = hg_arena_alloc(scratch, sizeof(int64_t) * (size_t)(n_tiles * CV_NP));
    float *tmps = hg_arena_alloc(scratch, sizeof(float) * (size_t)(nt * CV_NP * 32));
    if (!xp || !wq || !off || !base || !tmps) return -1;
    n_calls++;
    tap_offsets(g, p, off);
    /* output point -> its origin in xp; the last tile is filled up with the last point */
    for (int64_t i = 0; i < n_tiles * CV_NP; i++) {
        int64_t o = i < S_out ? i : S_out - 1, od = o / (g->Ho * g->Wo), oh = o / g->Wo % g->Ho;
        base[i] = od * p->P + oh * p->Wq + o % g->Wo;
    }
    for (int64_t grp = 0; grp < g->groups; grp++) {
        pack_weights(w + grp * cout_g * Kg, cout_g, cout_p, Kg, 32, wq);
        for (int64_t n = 0; n < g->N; n++) {
            pad_input(g, p, x + (n * g->cin + grp * cin_g) * S_in, xp, nt);
            float *yg = y + (n * g->cout + grp * cout_g) * S_out;
#pragma omp parallel for collapse(2) num_threads(nt) schedule(dynamic, 1)
            for (int64_t cb = 0; cb < n_cb; cb++)
                for (int64_t t = 0; t < n_tiles; t++) {
                    float *tmp = tmps + omp_get_thread_num() * CV_NP * 32;
                    const float *xj[CV_NP];
                    for (int j = 0; j < CV_NP; j++) xj[j] = xp + base[t * CV_NP + j];
                    cv_tile12(xj, off, Kg, wq + cb * Kg * 32, tmp);
                    for (int64_t j = 0; j < CV_NP && t * CV_NP + j < S_out; j++)
                        for (int64_t c = 0; c < 32 && cb * 32 + c < cout_g; c++) {
                            float *dst = yg + (cb * 32 + c) * S_out + t * CV_NP + j;
                            *dst = beta == 0 ? tmp[32 * j + c] : beta * *dst + tmp[32 * j + c];
                        }
                }
        }
    }
    hg_arena_release(scratch, mark);
    return 0;
}

int hg_conv_gather_avx512(const hg_conv_geom *g, const float *x, const float *w, float *y, float beta,
                          hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t Kg = cin_g * g->kd * g->kh * g->kw;
    const int64_t S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const padded p = padded_layout(g);
    if (use_channel_vectors(g, &p)) return gather_channels_avx512(g, &p, x, w, y, beta, scratch);
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p.size);
    /* channels padded to a multiple of 8 with zero weights (computed, never stored) */
    const int64_t cout_p = (cout_g + 7) / 8 * 8, n_cb = cout_p / 8;
    float *wp = hg_arena_alloc(scratch, sizeof(float) * (size_t)(cout_p * Kg));
    const int nt = hg_conv_threads(2.0 * Kg * cout_p * p.Lp * g->Do);
    float *yplanes = hg_arena_alloc(scratch, sizeof(float) * (size_t)(nt * cout_p * p.Lp));
    int32_t *off = hg_arena_alloc(scratch, sizeof(int32_t) * (size_t)Kg);
    if (!xp || !wp || !yplanes || !off) return -1;
    n_calls++;
    tap_offsets(g, &p, off);
    /* blocks of 8 channels first when the whole weight does not stay in L1/L2 anyway */
    const bool channels_outer = cout_p * Kg * 4 > 64 * 1024;
    for (int64_t grp = 0; grp < g->groups; grp++) {
        pack_weights(w + grp * cout_g * Kg, cout_g, cout_p, Kg, 8, wp);
        for (int64_t n = 0; n < g->N; n++) {
            pad_input(g, &p, x + (n * g->cin + grp * cin_g) * S_in, xp, nt);
            float *yg = y + (n * g->cout + grp * cout_g) * S_out;
            /* output planes are independent: split them over the threads */
#pragma omp parallel for num_threads(nt) schedule(dynamic, 1)
            for (int64_t od = 0; od < g->Do; od++) {
                float *yplane = yplanes + omp_get_thread_num() * cout_p * p.Lp;
                const float *xb = xp + od * p.P;
                for (int64_t outer = 0; outer < (channels_outer ? n_cb : 1); outer++)
                    for (int64_t q0 = 0; q0 < p.Lp; q0 += 48)
                        for (int64_t cb = channels_outer ? outer : 0;
                             cb < (channels_outer ? outer + 1 : n_cb); cb++) {
                            gather_tile_at(xb + q0, off, Kg, wp + cb * Kg * 8, yplane + cb * 8 * p.Lp + q0,
                                           p.Lp, p.Lp - q0);
                        }
                /* keep the lanes ow < Wo of the plane */
                for (int64_t co = 0; co < cout_g; co++)
                    for (int64_t oh = 0; oh < g->Ho; oh++) {
                        const float *src = yplane + co * p.Lp + oh * p.Wq;
                        float *dst = yg + ((co * g->Do + od) * g->Ho + oh) * g->Wo;
                        if (beta == 0) memcpy(dst, src, sizeof(float) * (size_t)g->Wo);
                        else
                            for (int64_t ow = 0; ow < g->Wo; ow++) dst[ow] = beta * dst[ow] + src[ow];
                    }
            }
        }
    }
    hg_arena_release(scratch, mark);
    return 0;
}

/* gx += d/dx of the strided correlation g applied to gy (conv.c's run_input_grad explains the
 * phases): phase a of gx is a stride-1 correlation of gy, padded by T_a - 1, with the reversed
 * sub-kernel w[s t + a]. Here gy is padded once, by Tmax - 1 = ceil(k / s) - 1, for all phases
 * (phase a reads it shifted by Tmax - T_a), and each output plane is added straight into its
 * strided place in gx. Threads take planes md of the phase grid, and for one md run every
 * phase, so that the gx planes s md + a - p they fill (theirs alone) stay in cache. */
typedef struct phase_plan {
    int64_t a[3], T[3], M[3]; /* phase, sub-kernel size, output extent (Do + T - 1, ...) */
    int64_t K, Lq;            /* taps cout_g T^3; positions per plane, rounded up to 16 */
    int64_t m0, m1;           /* columns m with l = sw m + a - pw inside [0, W) */
    float *wp;                /* (cin_p / 8, K, 8) reversed sub-kernel */
    int32_t *off;             /* K tap offsets into the padded gy */
} phase_plan;

__attribute__((target("avx512f"))) int hg_conv_input_grad_avx512(const hg_conv_geom *g, const float *gy, const float *w, float *gx,
                           hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t k[3] = {g->kd, g->kh, g->kw}, st[3] = {g->sd, g->sh, g->sw};
    const int64_t osz[3] = {g->Do, g->Ho, g->Wo};
    int64_t Tmax[3];
    for (int i = 0; i < 3; i++) Tmax[i] = (k[i] + st[i] - 1) / st[i];
    /* the stride-1 correlation over gy (cout channels in, cin out) with the largest sub-kernel */
    hg_conv_geom a = {
        .N = g->N, .groups = g->groups,
        .cin = g->cout, .D = g->Do, .H = g->Ho, .W = g->Wo,
        .cout = g->cin, .Do = g->Do + Tmax[0] - 1, .Ho = g->Ho + Tmax[1] - 1, .Wo = g->Wo + Tmax[2] - 1,
        .kd = Tmax[0], .kh = Tmax[1], .kw = Tmax[2],
        .sd = 1, .sh = 1, .sw = 1,
        .pd = Tmax[0] - 1, .ph = Tmax[1] - 1, .pw = Tmax[2] - 1,
    };
    const padded p = padded_layout(&a);
    const int64_t cin_p = (cin_g + 7) / 8 * 8, n_cb = cin_p / 8;
    const int64_t S_y = g->Do * g->Ho * g->Wo, S_x = g->D * g->H * g->W;
    const int64_t nph = g->sd * g->sh * g->sw;
    const int nt = hg_conv_threads(2.0 * cout_g * k[0] * k[1] * k[2] * cin_p * p.Lp * a.Do / (double)nph);
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p.size);
    float *yplanes = hg_arena_alloc(scratch, sizeof(float) * (size_t)(nt * cin_p * p.Lp));
    phase_plan *plans = hg_arena_alloc(scratch, sizeof(phase_plan) * (size_t)nph);
    if (!xp || !yplanes || !plans) return -1;
    /* the non-empty phases, in order (a0, a1, a2) */
    int64_t n_plans = 0;
    for (int64_t a0 = 0; a0 < g->sd; a0++)
        for (int64_t a1 = 0; a1 < g->sh; a1++)
            for (int64_t a2 = 0; a2 < g->sw; a2++) {
                phase_plan *pl = &plans[n_plans];
                const int64_t ph[3] = {a0, a1, a2};
                bool empty = false;
                for (int i = 0; i < 3; i++) {
                    pl->a[i] = ph[i];
                    pl->T[i] = (k[i] - ph[i] + st[i] - 1) / st[i];
                    pl->M[i] = osz[i] + pl->T[i] - 1;
                    empty |= pl->T[i] < 1;
                }
                if (empty) continue; /* a kernel shorter than the stride: no tap reaches it */
                pl->K = cout_g * pl->T[0] * pl->T[1] * pl->T[2];
                pl->Lq = (pl->M[1] * p.Wq + 15) / 16 * 16;
                pl->m0 = g->pw > a2 ? (g->pw - a2 + g->sw - 1) / g->sw : 0;
                pl->m1 = (g->W + g->pw - a2 + g->sw - 1) / g->sw;
                if (pl->m1 > pl->M[2]) pl->m1 = pl->M[2];
                pl->wp = hg_arena_alloc(scratch, sizeof(float) * (size_t)(cin_p * pl->K));
                pl->off = hg_arena_alloc(scratch, sizeof(int32_t) * (size_t)pl->K);
                if (!pl->wp || !pl->off) return -1;
                int64_t r = 0;
                for (int64_t co = 0; co < cout_g; co++)
                    for (int64_t td = 0; td < pl->T[0]; td++)
                        for (int64_t th = 0; th < pl->T[1]; th++)
                            for (int64_t tw = 0; tw < pl->T[2]; tw++)
                                pl->off[r++] = (int32_t)(co * p.CS + (td + Tmax[0] - pl->T[0]) * p.P +
                                                         (th + Tmax[1] - pl->T[1]) * p.Wq + tw + Tmax[2] - pl->T[2]);
                n_plans++;
            }
    n_calls++;
    for (int64_t grp = 0; grp < g->groups; grp++) {
        /* each phase's reversed sub-kernel, tap r = (co, td, th, tw), 8 input channels side by
         * side; read in w's order (co, then ci, then the taps: one small block per co) */
        for (int64_t q = 0; q < n_plans; q++) {
            phase_plan *pl = &plans[q];
            if (cin_p != cin_g) memset(pl->wp, 0, sizeof(float) * (size_t)(cin_p * pl->K));
            for (int64_t co = 0; co < cout_g; co++) {
                const float *wc = w + (grp * cout_g + co) * cin_g * k[0] * k[1] * k[2];
                int64_t r = co * pl->T[0] * pl->T[1] * pl->T[2];
                for (int64_t td = 0; td < pl->T[0]; td++)
                    for (int64_t th = 0; th < pl->T[1]; th++)
                        for (int64_t tw = 0; tw < pl->T[2]; tw++, r++) {
                            int64_t kd = g->sd * (pl->T[0] - 1 - td) + pl->a[0];
                            int64_t kh = g->sh * (pl->T[1] - 1 - th) + pl->a[1];
                            int64_t kw = g->sw * (pl->T[2] - 1 - tw) + pl->a[2];
                            const float *src = wc + (kd * k[1] + kh) * k[2] + kw;
                            for (int64_t ci = 0; ci < cin_g; ci++)
                                pl->wp[((ci / 8) * pl->K + r) * 8 + ci % 8] = src[ci * k[0] * k[1] * k[2]];
                        }
            }
        }
        for (int64_t n = 0; n < g->N; n++) {
            pad_input(&a, &p, gy + (n * g->cout + grp * cout_g) * S_y, xp, nt);
            float *gxg = gx + (n * g->cin + grp * cin_g) * S_x;
            /* plane md of phase a lands on gx plane i = sd md + a0 - pd: one (md, a0) each */
#pragma omp parallel for num_threads(nt) schedule(dynamic, 1)
            for (int64_t md = 0; md < a.Do; md++) {
                float *yplane = yplanes + omp_get_thread_num() * cin_p * p.Lp;
                const float *xb = xp + md * p.P;
                for (int64_t q = 0; q < n_plans; q++) {
                    const phase_plan *pl = &plans[q];
                    int64_t i = g->sd * md + pl->a[0] - g->pd;
                    if (md >= pl->M[0] || i < 0 || i >= g->D) continue;
                    for (int64_t q0 = 0; q0 < pl->Lq; q0 += 48)
                        for (int64_t cb = 0; cb < n_cb; cb++) {
                            gather_tile_at(xb + q0, pl->off, pl->K, pl->wp + cb * pl->K * 8,
                                           yplane + cb * 8 * p.Lp + q0, p.Lp, pl->Lq - q0);
                        }
                    for (int64_t ci = 0; ci < cin_g; ci++)
                        for (int64_t mh = 0; mh < pl->M[1]; mh++) {
                            int64_t j = g->sh * mh + pl->a[1] - g->ph;
                            if (j < 0 || j >= g->H) continue;
                            const float *src = yplane + ci * p.Lp + mh * p.Wq;
                            float *dst = gxg + ((ci * g->D + i) * g->H + j) * g->W + pl->a[2] - g->pw;
                            if (g->sw == 2)
                                for (int64_t m = pl->m0; m < pl->m1; m++) dst[2 * m] += src[m];
                            else
                                for (int64_t m = pl->m0; m < pl->m1; m++) dst[g->sw * m] += src[m];
                        }
                }
            }
        }
    }
    hg_arena_release(scratch, mark);
    return 0;
}

/* 4 channels x NR taps over positions [0, len) (a multiple of 16) of a block:
 * acc[j][t] += gyb[j gs + q] xb[off[t] + q]; then gw[j Kg + t] += sum of acc lanes.
 * The block is `planes` output planes: gy plane stride Lp (within gs), x plane stride P. */
static inline __attribute__((always_inline, target("avx512f"))) void
wgrad_tile(int NR, const float *xb, const int32_t *off, const float *gyb, int64_t gs,
           int64_t planes, int64_t P, int64_t Lp, int64_t len, float *gw, int64_t Kg) {
    __m512 acc[4][6];
    for (int j = 0; j < 4; j++)
        for (int t = 0; t < NR; t++) acc[j][t] = _mm512_setzero_ps();
    for (int64_t d = 0; d < planes; d++) {
        const float *xd = xb + d * P, *gd = gyb + d * Lp;
        const float *xr[6];
        for (int t = 0; t < NR; t++) xr[t] = xd + off[t];
        for (int64_t q = 0; q < len; q += 16) {
            __m512 gv[4];
            for (int j = 0; j < 4; j++) gv[j] = _mm512_loadu_ps(gd + j * gs + q);
            for (int t = 0; t < NR; t++) {
                __m512 xv = _mm512_loadu_ps(xr[t] + q);
                for (int j = 0; j < 4; j++) acc[j][t] = _mm512_fmadd_ps(gv[j], xv, acc[j][t]);
            }
        }
    }
    for (int j = 0; j < 4; j++)
        for (int t = 0; t < NR; t++) gw[j * Kg + t] += _mm512_reduce_add_ps(acc[j][t]);
}
#define WGRAD_TILE(NR)                                                                          \
    __attribute__((target("avx512f"))) static void wgrad_tile##NR(                              \
        const float *xb, const int32_t *off, const float *gyb, int64_t gs, int64_t planes,     \
        int64_t P, int64_t Lp, int64_t len, float *gw, int64_t Kg) {                           \
        wgrad_tile(NR, xb, off, gyb, gs, planes, P, Lp, len, gw, Kg);                          \
    }
WGRAD_TILE(6)
WGRAD_TILE(5)
WGRAD_TILE(4)
WGRAD_TILE(3)
WGRAD_TILE(2)
WGRAD_TILE(1)
#undef WGRAD_TILE

/* 4 channels x all K taps, 6 at a time: gw[j ldg + r] += ... (wgrad_tile's arguments) */
static void wgrad_taps(const float *xb, const int32_t *off, int64_t K, const float *gyb, int64_t gs,
                       int64_t planes, int64_t P, int64_t Lp, int64_t len, float *gw, int64_t ldg) {
    for (int64_t r = 0; r < K; r += 6) {
        switch (K - r < 6 ? K - r : 6) {
        case 6: wgrad_tile6(xb, off + r, gyb, gs, planes, P, Lp, len, gw + r, ldg); break;
        case 5: wgrad_tile5(xb, off + r, gyb, gs, planes, P, Lp, len, gw + r, ldg); break;
        case 4: wgrad_tile4(xb, off + r, gyb, gs, planes, P, Lp, len, gw + r, ldg); break;
        case 3: wgrad_tile3(xb, off + r, gyb, gs, planes, P, Lp, len, gw + r, ldg); break;
        case 2: wgrad_tile2(xb, off + r, gyb, gs, planes, P, Lp, len, gw + r, ldg); break;
        default: wgrad_tile1(xb, off + r, gyb, gs, planes, P, Lp, len, gw + r, ldg); break;
        }
    }
}

/* Channel-vectorised weight gradient, for small planes (see gather_channels_avx512): a tile is
 * 32 channels x 12 taps, accumulated over every output point with no dropped lanes and no
 * horizontal sums (a lane is a channel):
 *     acc[j][v] += gyT[pos, 32 cb + 16 v ...] * xp[base_pos + off[r0 + j]]
 * with gy transposed to gyT (cout_p / 32, S_out, 32). */
static inline __attribute__((always_inline, target("avx512f"))) void
cv_wgrad_tile(const float *const *xt, const int64_t *base, int64_t S, const float *gyT, float *tmp) {
    __m512 acc[CV_NP][2];
    for (int j = 0; j < CV_NP; j++) acc[j][0] = acc[j][1] = _mm512_setzero_ps();
    for (int64_t q = 0; q < S; q++) {
        const __m512 g0 = _mm512_loadu_ps(gyT + 32 * q), g1 = _mm512_loadu_ps(gyT + 32 * q + 16);
        const int64_t b = base[q];
        for (int j = 0; j < CV_NP; j++) {
            __m512 xv = _mm512_set1_ps(xt[j][b]);
            acc[j][0] = _mm512_fmadd_ps(g0, xv, acc[j][0]);
            acc[j][1] = _mm512_fmadd_ps(g1, xv, acc[j][1]);
        }
    }
    for (int j = 0; j < CV_NP; j++) {
        _mm512_storeu_ps(tmp + 32 * j, acc[j][0]);
        _mm512_storeu_ps(tmp + 32 * j + 16, acc[j][1]);
    }
}
__attribute__((target("avx512f"))) static void cv_wgrad_tile12(const float *const *xt, const int64_t *base,
                                                               int64_t S, const float *gyT, float *tmp) {
    cv_wgrad_tile(xt, base, S, gyT, tmp);
}

static int weight_grad_channels_avx512(const hg_conv_geom *g, const padded *p, const float *x,
                                       const float *gy, float *gw, hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t Kg = cin_g * g->kd * g->kh * g->kw;
    const int64_t S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const int64_t cout_p = (cout_g + 31) / 32 * 32, n_cb = cout_p / 32;
    const int64_t n_rt = (Kg + CV_NP - 1) / CV_NP;
    const int nt = hg_conv_threads(2.0 * Kg * cout_p * S_out);
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p->size);
    float *gyT = hg_arena_alloc(scratch, sizeof(float) * (size_t)(cout_p * S_out));
    int32_t *off = hg_arena_alloc(scratch, sizeof(int32_t) * (size_t)Kg);
    int64_t *base = hg_arena_alloc(scratch, sizeof(int64_t) * (size_t)S_out);
    float *tmps = hg_arena_alloc(scratch, sizeof(float) * (size_t)(nt * CV_NP * 32));
    if (!xp || !gyT || !off || !base || !tmps) return -1;
    n_calls++;
    tap_offsets(g, p, off);
    for (int64_t o = 0; o < S_out; o++) {
        int64_t od = o / (g->Ho * g->Wo), oh = o / g->Wo % g->Ho;
        base[o] = od * p->P + oh * p->Wq + o % g->Wo;
    }
    for (int64_t n = 0; n < g->N; n++)
        for (int64_t grp = 0; grp < g->groups; grp++) {
            pad_input(g, p, x + (n * g->cin + grp * cin_g) * S_in, xp, nt);
            const float *gyg = gy + (n * g->cout + grp * cout_g) * S_out;
            for (int64_t cb = 0; cb < n_cb; cb++) /* gyT: 32 channels of a point side by side */
                for (int64_t o = 0; o < S_out; o++)
                    for (int64_t c = 0; c < 32; c++) {
                        int64_t co = cb * 32 + c;
                        gyT[(cb * S_out + o) * 32 + c] = co < cout_g ? gyg[co * S_out + o] : 0;
                    }
            float *gwg = gw + grp * cout_g * Kg;
            /* tiles own disjoint (channel, tap) blocks of gw */
#pragma omp parallel for collapse(2) num_threads(nt) schedule(dynamic, 1)
            for (int64_t cb = 0; cb < n_cb; cb++)
                for (int64_t rt = 0; rt < n_rt; rt++) {
                    float *tmp = tmps + omp_get_thread_num() * CV_NP * 32;
                    const float *xt[CV_NP];
                    for (int j = 0; j < CV_NP; j++) { /* the last tile repeats its last tap */
                        int64_t r = rt * CV_NP + j < Kg ? rt * CV_NP + j : Kg - 1;
                        xt[j] = xp + off[r];
                    }
                    cv_wgrad_tile12(xt, base, S_out, gyT + cb * S_out * 32, tmp);
                    for (int64_t c = 0; c < 32 && cb * 32 + c < cout_g; c++)
                        for (int64_t j = 0; j < CV_NP && rt * CV_NP + j < Kg; j++)
                            gwg[(cb * 32 + c) * Kg + rt * CV_NP + j] += tmp[32 * j + c];
                }
        }
    hg_arena_release(scratch, mark);
    return 0;
}

/* Positions per weight-gradient block: 4 rows of gy x 2048 floats = 32 KiB (L1). */
#define WGRAD_BLOCK 2048

int hg_conv_weight_grad_avx512(const hg_conv_geom *g, const float *x, const float *gy, float *gw,
                               hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t Kg = cin_g * g->kd * g->kh * g->kw;
    const int64_t S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const padded p = padded_layout(g);
    if (use_channel_vectors(g, &p)) return weight_grad_channels_avx512(g, &p, x, gy, gw, scratch);
    /* gyp (cout_g, Do, Lp): gy on the padded plane grid, zero in the dropped lanes */
    const int64_t gs = g->Do * p.Lp;
    /* channels padded to a multiple of 4 with zero gy; their gradient goes to a scratch gw */
    const int64_t cout_p = (cout_g + 3) / 4 * 4;
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p.size);
    float *gyp = hg_arena_alloc(scratch, sizeof(float) * (size_t)(cout_p * gs));
    int32_t *off = hg_arena_alloc(scratch, sizeof(int32_t) * (size_t)Kg);
    float *gwt = cout_p == cout_g ? NULL : hg_arena_alloc(scratch, sizeof(float) * (size_t)(cout_p * Kg));
    if (!xp || !gyp || !off || (cout_p != cout_g && !gwt)) return -1;
    const int nt = hg_conv_threads(2.0 * Kg * cout_p * gs);
    n_calls++;
    tap_offsets(g, &p, off);
    /* Blocks of about WGRAD_BLOCK positions: several planes when planes are small, pieces of
     * a plane when it is large. A tile re-reads its 4 gy rows of the block once per 6 taps,
     * so they should stay in L1, and it reduces its 24 accumulators once per block, so the
     * block should be long. */
    int64_t planes = 1, qlen = p.Lp;
    if (p.Lp <= WGRAD_BLOCK) planes = WGRAD_BLOCK / p.Lp;
    else {
        int64_t pieces = (p.Lp + WGRAD_BLOCK - 1) / WGRAD_BLOCK;
        qlen = (p.Lp / pieces + 15) / 16 * 16;
    }
    for (int64_t n = 0; n < g->N; n++)
        for (int64_t grp = 0; grp < g->groups; grp++) {
            pad_input(g, &p, x + (n * g->cin + grp * cin_g) * S_in, xp, nt);
            const float *gyg = gy + (n * g->cout + grp * cout_g) * S_out;
            /* every float of gyp written once: gy rows, zeros in the dropped lanes and in the
             * padding channels */
#pragma omp parallel for num_threads(nt) schedule(static)
            for (int64_t co = 0; co < cout_p; co++)
                for (int64_t od = 0; od < g->Do; od++) {
                    float *plane = gyp + co * gs + od * p.Lp;
                    if (co >= cout_g) {
                        memset(plane, 0, sizeof(float) * (size_t)p.Lp);
                        continue;
                    }
                    for (int64_t oh = 0; oh < g->Ho; oh++) {
                        float *row = plane + oh * p.Wq;
                        memcpy(row, gyg + ((co * g->Do + od) * g->Ho + oh) * g->Wo,
                               sizeof(float) * (size_t)g->Wo);
                        for (int64_t ow = g->Wo; ow < p.Wq; ow++) row[ow] = 0;
                    }
                    for (int64_t q = g->Ho * p.Wq; q < p.Lp; q++) plane[q] = 0;
                }
            float *gwg = gwt ? gwt : gw + grp * cout_g * Kg;
            if (gwt) memset(gwt, 0, sizeof(float) * (size_t)(cout_p * Kg));
            /* Threads take chunks of 4-channel blocks (disjoint rows of gw), a few chunks per
             * thread handed out dynamically (a thread preempted on a shared machine does not
             * hold the others up); a chunk walks all position blocks with its channel blocks
             * innermost, so that the x block it reads stays in cache. */
            const int64_t n_cb = cout_p / 4;
            const int64_t n_chunks = nt == 1 ? 1 : (n_cb < 4 * nt ? n_cb : 4 * nt);
#pragma omp parallel for num_threads(nt) schedule(dynamic, 1)
            for (int64_t chunk = 0; chunk < n_chunks; chunk++) {
                const int64_t cb_lo = n_cb * chunk / n_chunks, cb_hi = n_cb * (chunk + 1) / n_chunks;
                for (int64_t d0 = 0; d0 < g->Do; d0 += planes) {
                    int64_t nd = d0 + planes <= g->Do ? planes : g->Do - d0;
                    for (int64_t q0 = 0; q0 < p.Lp; q0 += qlen) {
                        int64_t len = q0 + qlen <= p.Lp ? qlen : p.Lp - q0;
                        const float *xb = xp + d0 * p.P + q0;
                        for (int64_t cb = 4 * cb_lo; cb < 4 * cb_hi; cb += 4)
                            wgrad_taps(xb, off, Kg, gyp + cb * gs + d0 * p.Lp + q0, gs, nd, p.P, p.Lp,
                                       len, gwg + cb * Kg, Kg);
                    }
                }
            }
            if (gwt) {
                float *dst = gw + grp * cout_g * Kg;
                for (int64_t i = 0; i < cout_g * Kg; i++) dst[i] += gwt[i];
            }
        }
    hg_arena_release(scratch, mark);
    return 0;
}

/* ---- the products of Winograd F(2,3) (conv_winograd.h), float32 -------------------------------
 * For every transform point xi (64): M[xi] (cout, Tp) = U[xi] (cout, cin) @ V[xi] (cin, Tp) with
 * gather's register tile (8 channels x 48 tiles; tap r = input channel r, at offset r Tp), and
 * dU[xi] (cout, cin) += Gy[xi] (cout, Tp) V[xi] (cin, Tp)^T with weight_grad's (4 channels x
 * 6 input channels over the Tp tiles). cout a multiple of 8, Tp of 16; no packing per call
 * (the GEMM's was most of the time on these short products). */
bool hg_conv_avx512_wino_usable(int64_t cin, int64_t cout) {
    return simd_on() && cout % 8 == 0 && cin <= 4096; /* off[] on the stack */
}

/* U8 (64, cout / 8, cin, 8) <- U (64, cout, cin): 8 channels' weights side by side */
void hg_conv_avx512_wino_pack(const float *U, int64_t cout, int64_t cin, float *U8) {
    for (int xi = 0; xi < 64; xi++)
        pack_weights(U + (int64_t)xi * cout * cin, cout, cout, cin, 8, U8 + (int64_t)xi * cout * cin);
}

void hg_conv_avx512_wino_products(const float *U8, const float *V, float *M, int64_t cout, int64_t cin,
                                  int64_t Tp, int nt) {
    n_calls++;
    int32_t off[4096];
    for (int64_t r = 0; r < cin; r++) off[r] = (int32_t)(r * Tp);
#pragma omp parallel for collapse(2) num_threads(nt) schedule(static)
    for (int xi = 0; xi < 64; xi++)
        for (int64_t cb = 0; cb < cout / 8; cb++) {
            const float *u = U8 + ((int64_t)xi * cout + cb * 8) * cin, *v = V + (int64_t)xi * cin * Tp;
            float *m = M + ((int64_t)xi * cout + cb * 8) * Tp;
            for (int64_t q0 = 0; q0 < Tp; q0 += 48) gather_tile_at(v + q0, off, cin, u, m + q0, Tp, Tp - q0);
        }
}

void hg_conv_avx512_wino_products_t(const float *Gy, const float *V, float *dU, int64_t cout, int64_t cin,
                                    int64_t Tp, int nt) {
    n_calls++;
    int32_t off[4096];
    for (int64_t r = 0; r < cin; r++) off[r] = (int32_t)(r * Tp);
#pragma omp parallel for collapse(2) num_threads(nt) schedule(static)
    for (int xi = 0; xi < 64; xi++)
        for (int64_t cb = 0; cb < cout / 4; cb++) {
            const float *gyb = Gy + ((int64_t)xi * cout + cb * 4) * Tp, *v = V + (int64_t)xi * cin * Tp;
            float *du = dU + ((int64_t)xi * cout + cb * 4) * cin;
            wgrad_taps(v, off, cin, gyb, Tp, 1, 0, 0, Tp, du, cin);
        }
}

/* ---- fused Winograd F(2,3): blocks of tiles through all three stages in cache ----------------
 * The stride-1 3x3x3 correlations with padding 1 whose output is even in every extent and a
 * multiple of 16 wide (the U-Net's 64^3, 32^3 and 16^3 layers; nTw = Wo / 2 tiles a row, a
 * multiple of 8, so that a vector holds 16 tiles of one tile row or 8 of each of two). Tiles
 * run in blocks of R whole tile rows (td, th), NT = R nTw tiles, and each block goes through
 *   input transform  V (64, cin, NT) = B^T d B of each tile's 4x4x4 patch of xp,
 *   products         M (64, 8, NT)   = U[xi] (8 channels, cin) @ V[xi], 8 channels at a time,
 *   output transform y (8 channels, 2x2x2 per tile) = beta y + A^T M A,
 * while V (about 256 KiB) and M (8 channels' share, 64-128 KiB) stay in L2. The slab version
 * (conv_winograd.h) wrote V and M for thousands of tiles and read them back from memory: 8x
 * the input and the output each way, which cost more than the multiplies it saved.
 * xp is the input zero-padded by 1 (pad_input); tile (td, th, tw) reads xp at
 * (2 td + dd, 2 th + hh, 2 tw + k), dd, hh, k in [0, 4), and writes y at (2 td + i, 2 th + j,
 * 2 tw + k), i, j, k in [0, 2). Transform point xi = (a 4 + b) 4 + c: a along d, b along h,
 * c along w, as wino_weight's U. */
bool hg_conv_avx512_wino_fused_usable(const hg_conv_geom *g) {
    return simd_on() && g->groups == 1 && g->kd == 3 && g->kh == 3 && g->kw == 3 && g->sd == 1 &&
           g->sh == 1 && g->sw == 1 && g->pd == 1 && g->ph == 1 && g->pw == 1 && g->Do % 2 == 0 &&
           g->Ho % 2 == 0 && g->Wo % 16 == 0 && g->Do / 2 * (g->Ho / 2) * (g->Wo / 2) % 16 == 0 &&
           g->cout % 8 == 0 && g->cin >= 8 && g->cin <= 4096 && padded_layout(g).size < INT32_MAX;
}

/* The offset of tile t's origin (tiles in order (td, th, tw), nTw a row) in a volume of
 * plane stride P and row stride R: (2 td, 2 th, 2 tw) */
static inline int64_t tile_origin(int64_t t, int64_t nTh, int64_t nTw, int64_t P, int64_t R) {
    const int64_t r = t / nTw, td = r / nTh, th = r % nTh, tw = t % nTw;
    return 2 * td * P + 2 * th * R + 2 * tw;
}

/* The even and odd floats of (lo, hi): the 16 tiles' first and second columns along w. */
static inline __attribute__((always_inline, target("avx512f"))) void
even_odd(__m512 lo, __m512 hi, __m512 *even, __m512 *odd) {
    const __m512i ev = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const __m512i od = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
    *even = _mm512_permutex2var_ps(lo, ev, hi);
    *odd = _mm512_permutex2var_ps(lo, od, hi);
}

/* V[xi ... stride vs] (16 tiles) <- B^T d B of the 16 patches: 8 tiles of a tile row at xa
 * (xp at the first one's origin; plane stride P, row stride Wq) and 8 at xb (xa + 16 when
 * the row goes on, another row's origin when rows are 8 tiles long). Along w: the patch rows'
 * four columns, d_k for the 16 tiles, are the even and odd floats of (xa[0, 16), xb[0, 16))
 * and (xa[2, 18), xb[2, 18)). */
static inline __attribute__((always_inline, target("avx512f"))) void
wino_input16(const float *xa, const float *xb, int64_t P, int64_t Wq, float *v, int64_t vs) {
    __m512 t[4][4][4]; /* [dd][b][c] */
    for (int dd = 0; dd < 4; dd++) {
        __m512 e[4][4]; /* [hh][c] */
        for (int hh = 0; hh < 4; hh++) {
            const float *pa = xa + dd * P + hh * Wq, *pb = xb + dd * P + hh * Wq;
            __m512 d0, d1, d2, d3;
            even_odd(_mm512_loadu_ps(pa), _mm512_loadu_ps(pb), &d0, &d1);
            even_odd(_mm512_loadu_ps(pa + 2), _mm512_loadu_ps(pb + 2), &d2, &d3);
            e[hh][0] = _mm512_sub_ps(d0, d2), e[hh][1] = _mm512_add_ps(d1, d2);
            e[hh][2] = _mm512_sub_ps(d2, d1), e[hh][3] = _mm512_sub_ps(d1, d3);
        }
        for (int c = 0; c < 4; c++) { /* along h */
            t[dd][0][c] = _mm512_sub_ps(e[0][c], e[2][c]), t[dd][1][c] = _mm512_add_ps(e[1][c], e[2][c]);
            t[dd][2][c] = _mm512_sub_ps(e[2][c], e[1][c]), t[dd][3][c] = _mm512_sub_ps(e[1][c], e[3][c]);
        }
    }
    for (int b = 0; b < 4; b++)
        for (int c = 0; c < 4; c++) { /* along d */
            float *o = v + (b * 4 + c) * vs;
            _mm512_storeu_ps(o, _mm512_sub_ps(t[0][b][c], t[2][b][c]));
            _mm512_storeu_ps(o + 16 * vs, _mm512_add_ps(t[1][b][c], t[2][b][c]));
            _mm512_storeu_ps(o + 32 * vs, _mm512_sub_ps(t[2][b][c], t[1][b][c]));
            _mm512_storeu_ps(o + 48 * vs, _mm512_sub_ps(t[1][b][c], t[3][b][c]));
        }
}

/* The 16 tiles' 2x2x2 outputs (8 at ya, 8 at yb: see wino_input16; plane stride S, row
 * stride Wo) = beta y + A^T M A, M the 16 tiles' 64 points at m (stride ms). Along w each
 * tile's two outputs are interleaved into the row: 16 consecutive floats per 8 tiles. */
static inline __attribute__((always_inline, target("avx512f"))) void
wino_output16(const float *m, int64_t ms, float *ya, float *yb, int64_t S, int64_t Wo, float beta) {
    const __m512i il0 = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
    const __m512i il1 = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
    __m512 s[2][4][4]; /* [i][b][c] */
    for (int b = 0; b < 4; b++)
        for (int c = 0; c < 4; c++) { /* along d */
            const float *q = m + (b * 4 + c) * ms;
            const __m512 m0 = _mm512_loadu_ps(q), m1 = _mm512_loadu_ps(q + 16 * ms);
            const __m512 m2 = _mm512_loadu_ps(q + 32 * ms), m3 = _mm512_loadu_ps(q + 48 * ms);
            s[0][b][c] = _mm512_add_ps(_mm512_add_ps(m0, m1), m2);
            s[1][b][c] = _mm512_sub_ps(_mm512_sub_ps(m1, m2), m3);
        }
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) {
            __m512 u[4];
            for (int c = 0; c < 4; c++) /* along h */
                u[c] = j == 0 ? _mm512_add_ps(_mm512_add_ps(s[i][0][c], s[i][1][c]), s[i][2][c])
                              : _mm512_sub_ps(_mm512_sub_ps(s[i][1][c], s[i][2][c]), s[i][3][c]);
            const __m512 o0 = _mm512_add_ps(_mm512_add_ps(u[0], u[1]), u[2]); /* along w */
            const __m512 o1 = _mm512_sub_ps(_mm512_sub_ps(u[1], u[2]), u[3]);
            __m512 lo = _mm512_permutex2var_ps(o0, il0, o1), hi = _mm512_permutex2var_ps(o0, il1, o1);
            float *da = ya + i * S + j * Wo, *db = yb + i * S + j * Wo;
            if (beta != 0) {
                const __m512 bv = _mm512_set1_ps(beta);
                lo = _mm512_fmadd_ps(bv, _mm512_loadu_ps(da), lo);
                hi = _mm512_fmadd_ps(bv, _mm512_loadu_ps(db), hi);
            }
            _mm512_storeu_ps(da, lo);
            _mm512_storeu_ps(db, hi);
        }
}

/* y (N, cout, Do, Ho, Wo) = beta y + conv(x, w) for hg_conv_avx512_wino_fused_usable(g), the
 * weight given transformed and packed (U8: (64, cout / 8, cin, 8), hg_conv_avx512_wino_pack). */
__attribute__((target("avx512f"))) int hg_conv_avx512_wino_fused(const hg_conv_geom *g, const float *x,
                                                                 const float *U8, float *y, float beta,
                                                                 hg_arena *scratch) {
    const int64_t cin = g->cin, cout = g->cout, S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const int64_t nTh = g->Ho / 2, nTw = g->Wo / 2, rows = g->Do / 2 * nTh;
    /* R tile rows a block: V (64, cin, NT) within about 256 KiB, half the L2 (measured on the
     * U-Net's layers, one thread: 512 KiB was up to 15 % slower, 128 KiB about the same) */
    int64_t R = 1024 / (cin * nTw);
    if (R < 1) R = 1;
    if (R > rows) R = rows;
    if (nTw % 16) R = (R + 1) / 2 * 2; /* 8-tile rows in pairs: NT a multiple of 16 */
    const int64_t NT = R * nTw, n_blocks = (rows + R - 1) / R;
    /* Strides of V (64, cin, NT) and M (64, 8, NT): a channel row NT + 16 floats, a transform
     * point 64 bytes past a multiple of 4 KiB, so that the 64 points of a tile (one store or
     * load each in the transforms) fall in 64 different L1 sets, not all in one. */
    const int64_t NTp = NT + 16, vs = (cin * NTp + 1023) / 1024 * 1024 + 16, ms = (8 * NTp + 1023) / 1024 * 1024 + 16;
    const padded p = padded_layout(g);
    const int nt = hg_conv_threads(2.0 * 8 * cin * cout * (double)S_out);
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p.size);
    const size_t per_thread = 64 * (size_t)(vs + ms); /* V, M */
    float *bufs = hg_arena_alloc(scratch, sizeof(float) * per_thread * (size_t)nt);
    int32_t *off = hg_arena_alloc(scratch, sizeof(int32_t) * (size_t)cin);
    if (!xp || !bufs || !off) return -1;
    n_calls++;
    for (int64_t r = 0; r < cin; r++) off[r] = (int32_t)(r * NTp); /* channel r of V[xi] */
    for (int64_t n = 0; n < g->N; n++) {
        pad_input(g, &p, x + n * cin * S_in, xp, nt);
        float *yn = y + n * cout * S_out;
#pragma omp parallel for num_threads(nt) schedule(dynamic, 1)
        for (int64_t blk = 0; blk < n_blocks; blk++) {
            float *V = bufs + per_thread * (size_t)omp_get_thread_num(), *M = V + 64 * vs;
            const int64_t r0 = blk * R, nr = r0 + R <= rows ? R : rows - r0, T = nr * nTw;
            for (int64_t t0 = 0; t0 < T; t0 += 16) {
                const int64_t xa = tile_origin(t0 + r0 * nTw, nTh, nTw, p.P, p.Wq);
                const int64_t xb = tile_origin(t0 + 8 + r0 * nTw, nTh, nTw, p.P, p.Wq);
                for (int64_t ci = 0; ci < cin; ci++)
                    wino_input16(xp + ci * p.CS + xa, xp + ci * p.CS + xb, p.P, p.Wq, V + ci * NTp + t0, vs);
            }
            for (int64_t cb = 0; cb < cout / 8; cb++) {
                for (int xi = 0; xi < 64; xi++)
                    for (int64_t q0 = 0; q0 < T; q0 += 48)
                        gather_tile_at(V + xi * vs + q0, off, cin, U8 + (xi * cout + cb * 8) * cin,
                                       M + xi * ms + q0, NTp, T - q0);
                for (int64_t t0 = 0; t0 < T; t0 += 16) {
                    const int64_t ya = tile_origin(t0 + r0 * nTw, nTh, nTw, g->Ho * g->Wo, g->Wo);
                    const int64_t yb = tile_origin(t0 + 8 + r0 * nTw, nTh, nTw, g->Ho * g->Wo, g->Wo);
                    for (int64_t j = 0; j < 8; j++) {
                        float *yc = yn + (cb * 8 + j) * S_out;
                        wino_output16(M + j * NTp + t0, ms, yc + ya, yc + yb, g->Ho * g->Wo, g->Wo, beta);
                    }
                }
            }
        }
    }
    hg_arena_release(scratch, mark);
    return 0;
}

/* ---- fused Winograd F(2,3) weight gradient ---------------------------------------------------
 * dU[xi] (cout, cin) += sum over tiles Gy[xi] (cout, t) V[xi] (cin, t), the adjoint of the
 * products (conv_winograd.h turns dU into gw), in blocks of 16 tiles (one vector of a tile
 * row): V from the input transform, 16 channels at a time, transposed to VT (64, 16 tiles,
 * cin) so that a vector holds 16 input channels and the sum over tiles needs no horizontal
 * adds; Gy = A gy A per output channel. Register tile: CO output channels x cin / 16 vectors
 * (16 accumulators), a broadcast of Gy and cin / 16 loads of VT per tile, added into dU once
 * per block. The blocks alternate between two partial sums of dU, each one thread's, added in
 * a fixed order at the end: the same bits on one thread and on two. */
bool hg_conv_avx512_wino_fused_wgrad_usable(const hg_conv_geom *g) {
    return hg_conv_avx512_wino_fused_usable(g) && g->cin % 16 == 0 && g->cin <= 128 && g->cout % 16 == 0;
}

/* dst[j ds + i] = src[i ss + j], i, j < 16 */
static inline __attribute__((always_inline, target("avx512f"))) void
transpose16(const float *src, int64_t ss, float *dst, int64_t ds) {
    __m512 r[16], t[16];
    for (int i = 0; i < 16; i++) r[i] = _mm512_loadu_ps(src + i * ss);
    for (int i = 0; i < 8; i++) {
        t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
    }
    for (int i = 0; i < 4; i++) {
        r[4 * i] = _mm512_shuffle_ps(t[4 * i], t[4 * i + 2], 0x44);
        r[4 * i + 1] = _mm512_shuffle_ps(t[4 * i], t[4 * i + 2], 0xEE);
        r[4 * i + 2] = _mm512_shuffle_ps(t[4 * i + 1], t[4 * i + 3], 0x44);
        r[4 * i + 3] = _mm512_shuffle_ps(t[4 * i + 1], t[4 * i + 3], 0xEE);
    }
    for (int h = 0; h < 2; h++)
        for (int i = 0; i < 4; i++) {
            t[8 * h + i] = _mm512_shuffle_f32x4(r[8 * h + i], r[8 * h + i + 4], 0x88);
            t[8 * h + i + 4] = _mm512_shuffle_f32x4(r[8 * h + i], r[8 * h + i + 4], 0xDD);
        }
    for (int i = 0; i < 8; i++) {
        r[i] = _mm512_shuffle_f32x4(t[i], t[i + 8], 0x88);
        r[i + 8] = _mm512_shuffle_f32x4(t[i], t[i + 8], 0xDD);
    }
    for (int i = 0; i < 16; i++) _mm512_storeu_ps(dst + i * ds, r[i]);
}

/* G[xi gs] (16 tiles) <- A gy A, the tiles' gy at ga (8 tiles) and gb (8; see wino_input16;
 * plane stride S, row stride Wo); per axis (e0, e1) -> (e0, e0 + e1, e0 - e1, -e1); along w
 * the tiles' two outputs are the even and odd floats of (ga[0, 16), gb[0, 16)). */
static inline __attribute__((always_inline, target("avx512f"))) void
wino_grad_output16(const float *ga, const float *gb, int64_t S, int64_t Wo, float *G, int64_t gs) {
    const __m512 zero = _mm512_setzero_ps();
    __m512 w[2][2][4], h[2][4][4]; /* [i][j][c], [i][b][c] */
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) { /* along w */
            __m512 e0, e1;
            even_odd(_mm512_loadu_ps(ga + i * S + j * Wo), _mm512_loadu_ps(gb + i * S + j * Wo), &e0, &e1);
            w[i][j][0] = e0, w[i][j][1] = _mm512_add_ps(e0, e1);
            w[i][j][2] = _mm512_sub_ps(e0, e1), w[i][j][3] = _mm512_sub_ps(zero, e1);
        }
    for (int i = 0; i < 2; i++)
        for (int c = 0; c < 4; c++) { /* along h */
            const __m512 e0 = w[i][0][c], e1 = w[i][1][c];
            h[i][0][c] = e0, h[i][1][c] = _mm512_add_ps(e0, e1);
            h[i][2][c] = _mm512_sub_ps(e0, e1), h[i][3][c] = _mm512_sub_ps(zero, e1);
        }
    for (int b = 0; b < 4; b++)
        for (int c = 0; c < 4; c++) { /* along d */
            const __m512 e0 = h[0][b][c], e1 = h[1][b][c];
            float *o = G + (b * 4 + c) * gs;
            _mm512_storeu_ps(o, e0);
            _mm512_storeu_ps(o + 16 * gs, _mm512_add_ps(e0, e1));
            _mm512_storeu_ps(o + 32 * gs, _mm512_sub_ps(e0, e1));
            _mm512_storeu_ps(o + 48 * gs, _mm512_sub_ps(zero, e1));
        }
}

/* du (cout, cin) += G (cout x 16 tiles, row stride 16) VT (16 tiles x cin): CO channels x NCV
 * vectors of input channels at a time */
static inline __attribute__((always_inline, target("avx512f"))) void
wino_wgrad_product(int NCV, const float *G, const float *VT, float *du, int64_t cout) {
    const int CO = 16 / NCV, cin = 16 * NCV;
    for (int64_t co0 = 0; co0 < cout; co0 += CO) {
        __m512 acc[16];
        for (int k = 0; k < CO * NCV; k++) acc[k] = _mm512_setzero_ps();
        for (int t = 0; t < 16; t++) {
            __m512 vt[8];
            for (int v = 0; v < NCV; v++) vt[v] = _mm512_loadu_ps(VT + t * cin + 16 * v);
            for (int j = 0; j < CO; j++) {
                const __m512 gv = _mm512_set1_ps(G[(co0 + j) * 16 + t]);
                for (int v = 0; v < NCV; v++) acc[j * NCV + v] = _mm512_fmadd_ps(gv, vt[v], acc[j * NCV + v]);
            }
        }
        for (int j = 0; j < CO; j++)
            for (int v = 0; v < NCV; v++) {
                float *d = du + (co0 + j) * cin + 16 * v;
                _mm512_storeu_ps(d, _mm512_add_ps(_mm512_loadu_ps(d), acc[j * NCV + v]));
            }
    }
}
#define WINO_WGRAD_PRODUCT(NCV)                                                                  \
    __attribute__((target("avx512f"))) static void wino_wgrad_product##NCV(                      \
        const float *G, const float *VT, float *du, int64_t cout) {                              \
        wino_wgrad_product(NCV, G, VT, du, cout);                                                \
    }
WINO_WGRAD_PRODUCT(1)
WINO_WGRAD_PRODUCT(2)
WINO_WGRAD_PRODUCT(4)
WINO_WGRAD_PRODUCT(8)
#undef WINO_WGRAD_PRODUCT

/* dU (64, cout, cin) += the weight gradient's products for hg_conv_avx512_wino_fused_wgrad_usable(g) */
__attribute__((target("avx512f"))) int hg_conv_avx512_wino_fused_wgrad(const hg_conv_geom *g, const float *x,
                                                                       const float *gy, float *dU,
                                                                       hg_arena *scratch) {
    enum { PARTS = 2 };
    const int64_t cin = g->cin, cout = g->cout, S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const int64_t nTh = g->Ho / 2, nTw = g->Wo / 2, n_vec = g->Do / 2 * nTh * nTw / 16;
    /* V16 (64, 16 channels, 16 tiles), VT (64, 16 tiles, cin), G (64, cout, 16 tiles); the
     * strides put a tile's 64 points in different L1 sets (see hg_conv_avx512_wino_fused) */
    const int64_t v16s = 16 * 16 + 16, vts = 16 * cin + 16, gs = 16 * cout + 16, du_n = 64 * cout * cin;
    const padded p = padded_layout(g);
    const int nt = hg_conv_threads(2.0 * 8 * cin * cout * (double)S_out) > 1 ? PARTS : 1;
    size_t mark = hg_arena_mark(scratch);
    float *xp = hg_arena_alloc(scratch, sizeof(float) * (size_t)p.size);
    const size_t per_part = 64 * (size_t)(v16s + vts + gs) + (size_t)du_n;
    float *bufs = hg_arena_alloc(scratch, sizeof(float) * per_part * PARTS);
    if (!xp || !bufs) return -1;
    n_calls++;
    for (int k = 0; k < PARTS; k++) memset(bufs + per_part * k + 64 * (v16s + vts + gs), 0, sizeof(float) * (size_t)du_n);
    for (int64_t n = 0; n < g->N; n++) {
        pad_input(g, &p, x + n * cin * S_in, xp, nt);
        const float *gyn = gy + n * cout * S_out;
#pragma omp parallel for num_threads(nt) schedule(static, 1)
        for (int part = 0; part < PARTS; part++) {
            float *V16 = bufs + per_part * part, *VT = V16 + 64 * v16s, *G = VT + 64 * vts, *du = G + 64 * gs;
            for (int64_t vec = part; vec < n_vec; vec += PARTS) {
                const int64_t xa = tile_origin(16 * vec, nTh, nTw, p.P, p.Wq);
                const int64_t xb = tile_origin(16 * vec + 8, nTh, nTw, p.P, p.Wq);
                const int64_t ga = tile_origin(16 * vec, nTh, nTw, g->Ho * g->Wo, g->Wo);
                const int64_t gb = tile_origin(16 * vec + 8, nTh, nTw, g->Ho * g->Wo, g->Wo);
                for (int64_t cg = 0; cg < cin; cg += 16) {
                    for (int64_t c = 0; c < 16; c++)
                        wino_input16(xp + (cg + c) * p.CS + xa, xp + (cg + c) * p.CS + xb, p.P, p.Wq, V16 + c * 16,
                                     v16s);
                    for (int xi = 0; xi < 64; xi++) transpose16(V16 + xi * v16s, 16, VT + xi * vts + cg, cin);
                }
                for (int64_t co = 0; co < cout; co++)
                    wino_grad_output16(gyn + co * S_out + ga, gyn + co * S_out + gb, g->Ho * g->Wo, g->Wo, G + co * 16, gs);
                for (int xi = 0; xi < 64; xi++) {
                    const float *Gx = G + xi * gs, *VTx = VT + xi * vts;
                    float *dux = du + xi * cout * cin;
                    if (cin == 16) wino_wgrad_product1(Gx, VTx, dux, cout);
                    else if (cin == 32) wino_wgrad_product2(Gx, VTx, dux, cout);
                    else if (cin == 64) wino_wgrad_product4(Gx, VTx, dux, cout);
                    else wino_wgrad_product8(Gx, VTx, dux, cout);
                }
            }
        }
    }
    const float *du0 = bufs + 64 * (v16s + vts + gs), *du1 = du0 + per_part;
    for (int64_t i = 0; i < du_n; i++) dU[i] += du0[i] + du1[i];
    hg_arena_release(scratch, mark);
    return 0;
}

#else /* no AVX-512 in this build: never chosen (hg_conv_avx512_usable is false) */

int hg_conv_gather_avx512(const hg_conv_geom *g, const float *x, const float *w, float *y, float beta,
                          hg_arena *scratch) {
    (void)g, (void)x, (void)w, (void)y, (void)beta, (void)scratch;
    return hg_fail("conv3d: AVX-512 kernels not built");
}
int hg_conv_weight_grad_avx512(const hg_conv_geom *g, const float *x, const float *gy, float *gw,
                               hg_arena *scratch) {
    (void)g, (void)x, (void)gy, (void)gw, (void)scratch;
    return hg_fail("conv3d: AVX-512 kernels not built");
}
int hg_conv_input_grad_avx512(const hg_conv_geom *g, const float *gy, const float *w, float *gx,
                              hg_arena *scratch) {
    (void)g, (void)gy, (void)w, (void)gx, (void)scratch;
    return hg_fail("conv3d: AVX-512 kernels not built");
}

bool hg_conv_avx512_wino_fused_usable(const hg_conv_geom *g) {
    (void)g;
    return false;
}
int hg_conv_avx512_wino_fused(const hg_conv_geom *g, const float *x, const float *U8, float *y, float beta,
                              hg_arena *scratch) {
    (void)g, (void)x, (void)U8, (void)y, (void)beta, (void)scratch;
    return hg_fail("conv3d: AVX-512 kernels not built");
}
bool hg_conv_avx512_wino_fused_wgrad_usable(const hg_conv_geom *g) {
    (void)g;
    return false;
}
int hg_conv_avx512_wino_fused_wgrad(const hg_conv_geom *g, const float *x, const float *gy, float *dU,
                                    hg_arena *scratch) {
    (void)g, (void)x, (void)gy, (void)dU, (void)scratch;
    return hg_fail("conv3d: AVX-512 kernels not built");
}
bool hg_conv_avx512_wino_usable(int64_t cin, int64_t cout) {
    (void)cin, (void)cout;
    return false;
}
void hg_conv_avx512_wino_pack(const float *U, int64_t cout, int64_t cin, float *U8) {
    (void)U, (void)cout, (void)cin, (void)U8;
}
void hg_conv_avx512_wino_products(const float *U8, const float *V, float *M, int64_t cout, int64_t cin,
                                  int64_t Tp, int nt) {
    (void)U8, (void)V, (void)M, (void)cout, (void)cin, (void)Tp, (void)nt;
}
void hg_conv_avx512_wino_products_t(const float *Gy, const float *V, float *dU, int64_t cout, int64_t cin,
                                    int64_t Tp, int nt) {
    (void)Gy, (void)V, (void)dU, (void)cout, (void)cin, (void)Tp, (void)nt;
}

#endif
