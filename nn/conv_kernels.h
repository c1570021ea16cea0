/* The portable convolution kernels, written once for float and double: conv.c includes this
 * file twice with `real` and SFX defined (SFX = f32 | f64). Private to nn/conv.c.
 *
 * Everything is phrased for one correlation geometry `hg_conv_geom` (conv_internal.h):
 *   y[n, co, o] = sum_{ci in group, k} w[co, ci, k] x[n, ci, o * s - p + k]
 * x (N, cin, D, H, W) is the gathered-from space, y (N, cout, Do, Ho, Wo) the GEMM output.
 * Per sample and group this is the product Y_g (cout_g, S_out) = W_g (cout_g, Kg) @ col,
 * col = im2col(x_g) (Kg = cin_g kD kH kW, S_out). col is never built whole: it is built for a
 * tile of output rows (a row = one (od, oh) pair, Wo wide) sized to stay in cache, in the
 * scratch arena. The kernels below are the forward and its adjoint for the weight:
 *   gather:       Y  = beta Y + W @ col(X)            (conv forward)
 *   weight_grad:  gW += gY @ col(X)^T                 (d/dW)
 * the pieces conv.c uses to run the adjoint for X as gathers (phase_weight, add_phase), the
 * depthwise loops (dw_*), and bias. */

#define CONV_CAT_(a, b) a##b
#define CONV_CAT(a, b) CONV_CAT_(a, b)
#define CONV_FN(name) CONV_CAT(name, CONV_CAT(_, SFX))
#define GEMM CONV_CAT(gemm_, SFX)

/* col (Kg, (r1 - r0) Wo) <- x_g (cin_g, D, H, W) for output rows [r0, r1); zeros where the
 * kernel reaches into the padding. Row k of col = (ci, kd, kh, kw) in weight order. */
static void CONV_FN(im2col)(const hg_conv_geom *g, const real *x, int64_t r0, int64_t r1,
                            real *col) {
    const int64_t T = (r1 - r0) * g->Wo, cin_g = g->cin / g->groups;
    int64_t krow = 0;
    for (int64_t ci = 0; ci < cin_g; ci++)
        for (int64_t kd = 0; kd < g->kd; kd++)
            for (int64_t kh = 0; kh < g->kh; kh++)
                for (int64_t kw = 0; kw < g->kw; kw++, krow++) {
                    int64_t lo, hi;
                    conv_valid_range(g->Wo, g->W, g->sw, g->pw, kw, &lo, &hi);
                    real *dst = col + krow * T;
                    for (int64_t r = r0; r < r1; r++, dst += g->Wo) {
                        int64_t od = r / g->Ho, oh = r - od * g->Ho;
                        int64_t id = od * g->sd - g->pd + kd, ih = oh * g->sh - g->ph + kh;
                        if (id < 0 || id >= g->D || ih < 0 || ih >= g->H) {
                            memset(dst, 0, sizeof(real) * (size_t)g->Wo);
                            continue;
                        }
                        const real *src = x + ((ci * g->D + id) * g->H + ih) * g->W - g->pw + kw;
                        for (int64_t ow = 0; ow < lo; ow++) dst[ow] = 0;
                        if (g->sw == 1)
                            memcpy(dst + lo, src + lo, sizeof(real) * (size_t)(hi - lo));
                        else
                            for (int64_t ow = lo; ow < hi; ow++) dst[ow] = src[ow * g->sw];
                        for (int64_t ow = hi; ow < g->Wo; ow++) dst[ow] = 0;
                    }
                }
}

/* y (N, cout, Do, Ho, Wo) = beta y + conv(x (N, cin, D, H, W), w (cout, cin_g, kD, kH, kW)). */
static int CONV_FN(gather)(const hg_conv_geom *g, const real *x, const real *w, real *y,
                           real beta, hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t Kg = cin_g * conv_kvol(g), S_in = g->D * g->H * g->W;
    const int64_t S_out = g->Do * g->Ho * g->Wo, rows = g->Do * g->Ho;
    const bool pointwise = conv_is_pointwise(g);
    const int64_t tr = conv_tile_rows(g, Kg, sizeof(real));
    size_t mark = hg_arena_mark(scratch);
    real *col = pointwise ? NULL : hg_arena_alloc(scratch, sizeof(real) * (size_t)(Kg * tr * g->Wo));
    if (!pointwise && !col) return -1;
    for (int64_t n = 0; n < g->N; n++)
        for (int64_t grp = 0; grp < g->groups; grp++) {
            const real *xg = x + (n * g->cin + grp * cin_g) * S_in;
            const real *wg = w + grp * cout_g * Kg;
            real *yg = y + (n * g->cout + grp * cout_g) * S_out;
            if (pointwise) { /* col is x itself: one GEMM (cout_g, cin_g) @ (cin_g, S) */
                GEMM(false, false, cout_g, S_out, cin_g, wg, Kg, xg, S_in, beta, yg, S_out);
                continue;
            }
            for (int64_t r0 = 0; r0 < rows; r0 += tr) {
                int64_t r1 = r0 + tr < rows ? r0 + tr : rows, T = (r1 - r0) * g->Wo;
                CONV_FN(im2col)(g, xg, r0, r1, col);
                GEMM(false, false, cout_g, T, Kg, wg, Kg, col, T, beta, yg + r0 * g->Wo, S_out);
            }
        }
    hg_arena_release(scratch, mark);
    return 0;
}

/* gw (cout_g, ldw) += gy (cout_g, S; rows ldy apart) @ x (cin_g, S; rows ldx apart)^T for a
 * pointwise conv with a thin side (e.g. 32 -> 3 channels): as dot products over chunks of S
 * that stay in cache. OpenBLAS is slow on that shape (M = 3, N = 32, K = 262144). */
#define PW_CHUNK 2048
CONV_CLONES static void CONV_FN(pointwise_wgrad)(const real *gy, int64_t ldy, const real *x,
                                                 int64_t ldx, real *gw, int64_t ldw,
                                                 int64_t cout_g, int64_t cin_g, int64_t S) {
    for (int64_t s0 = 0; s0 < S; s0 += PW_CHUNK) {
        const int64_t n = S - s0 < PW_CHUNK ? S - s0 : PW_CHUNK;
        for (int64_t co = 0; co < cout_g; co++) {
            const real *g = gy + co * ldy + s0;
            for (int64_t ci = 0; ci < cin_g; ci++) {
                const real *v = x + ci * ldx + s0;
                real acc = 0;
#pragma omp simd reduction(+ : acc)
                for (int64_t i = 0; i < n; i++) acc += g[i] * v[i];
                gw[co * ldw + ci] += acc;
            }
        }
    }
}

/* gw (cout, cin_g, kD, kH, kW) += sum_n gy_n (cout_g, S_out) @ col(x_n)^T, per group. */
static int CONV_FN(weight_grad)(const hg_conv_geom *g, const real *x, const real *gy, real *gw,
                                hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t Kg = cin_g * conv_kvol(g), S_in = g->D * g->H * g->W;
    const int64_t S_out = g->Do * g->Ho * g->Wo, rows = g->Do * g->Ho;
    const bool pointwise = conv_is_pointwise(g);
    const int64_t tr = conv_tile_rows(g, Kg, sizeof(real));
    size_t mark = hg_arena_mark(scratch);
    real *col = pointwise ? NULL : hg_arena_alloc(scratch, sizeof(real) * (size_t)(Kg * tr * g->Wo));
    if (!pointwise && !col) return -1;
    for (int64_t n = 0; n < g->N; n++)
        for (int64_t grp = 0; grp < g->groups; grp++) {
            const real *xg = x + (n * g->cin + grp * cin_g) * S_in;
            const real *gyg = gy + (n * g->cout + grp * cout_g) * S_out;
            real *gwg = gw + grp * cout_g * Kg;
            if (pointwise && (cout_g < 16 || cin_g < 16)) {
                CONV_FN(pointwise_wgrad)(gyg, S_out, xg, S_in, gwg, Kg, cout_g, cin_g, S_out);
                continue;
            }
            if (pointwise) {
                GEMM(false, true, cout_g, cin_g, S_out, gyg, S_out, xg, S_in, 1, gwg, Kg);
                continue;
            }
            for (int64_t r0 = 0; r0 < rows; r0 += tr) {
                int64_t r1 = r0 + tr < rows ? r0 + tr : rows, T = (r1 - r0) * g->Wo;
                CONV_FN(im2col)(g, xg, r0, r1, col);
                GEMM(false, true, cout_g, Kg, T, gyg + r0 * g->Wo, S_out, col, T, 1, gwg, Kg);
            }
        }
    hg_arena_release(scratch, mark);
    return 0;
}

/* The adjoint weight of phase (ad, ah, aw) of the correlation g (see run_input_grad in conv.c):
 * wf (cin, cout_g, Td, Th, Tw) with, per group,
 *   wf[ci, co, t] = w[co, ci, s (T - 1 - t) + a]   (per axis: the taps k = a mod s, reversed). */
static void CONV_FN(phase_weight)(const hg_conv_geom *g, const int64_t a[3], const int64_t T[3],
                                  const real *w, real *wf) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups, kv = conv_kvol(g);
    const bool whole = T[0] == g->kd && T[1] == g->kh && T[2] == g->kw; /* stride 1: a flip */
    for (int64_t grp = 0; grp < g->groups; grp++)
        for (int64_t co = 0; co < cout_g; co++)
            for (int64_t ci = 0; ci < cin_g; ci++) {
                const real *src = w + ((grp * cout_g + co) * cin_g + ci) * kv;
                real *dst = wf + ((grp * cin_g + ci) * cout_g + co) * T[0] * T[1] * T[2];
                if (whole) {
                    for (int64_t k = 0; k < kv; k++) dst[k] = src[kv - 1 - k];
                    continue;
                }
                for (int64_t td = 0; td < T[0]; td++)
                    for (int64_t th = 0; th < T[1]; th++)
                        for (int64_t tw = 0; tw < T[2]; tw++) {
                            int64_t kd = g->sd * (T[0] - 1 - td) + a[0];
                            int64_t kh = g->sh * (T[1] - 1 - th) + a[1];
                            int64_t kw = g->sw * (T[2] - 1 - tw) + a[2];
                            *dst++ = src[(kd * g->kh + kh) * g->kw + kw];
                        }
            }
}

/* gx (N, cin, D, H, W) at i = s m + a - p  +=  t (N, cin, Md, Mh, Mw) at m, where in range. */
static void CONV_FN(add_phase)(const hg_conv_geom *g, const int64_t a[3], const int64_t M[3],
                               const real *t, real *gx) {
    /* m along W with 0 <= sw m + a - pw < W */
    int64_t m0 = g->pw > a[2] ? (g->pw - a[2] + g->sw - 1) / g->sw : 0;
    int64_t m1 = (g->W + g->pw - a[2] + g->sw - 1) / g->sw;
    if (m1 > M[2]) m1 = M[2];
    for (int64_t nc = 0; nc < g->N * g->cin; nc++)
        for (int64_t md = 0; md < M[0]; md++) {
            int64_t i = g->sd * md + a[0] - g->pd;
            if (i < 0 || i >= g->D) continue;
            for (int64_t mh = 0; mh < M[1]; mh++) {
                int64_t j = g->sh * mh + a[1] - g->ph;
                if (j < 0 || j >= g->H) continue;
                const real *src = t + ((nc * M[0] + md) * M[1] + mh) * M[2];
                real *dst = gx + ((nc * g->D + i) * g->H + j) * g->W + a[2] - g->pw;
                for (int64_t mw = m0; mw < m1; mw++) dst[g->sw * mw] += src[mw];
            }
        }
}

/* ---- depthwise (one input and one output channel per group: cin_g = cout_g = 1) ----------------
 * No GEMM to speak of (its inner dimension would be the kernel volume alone), so direct loops:
 * for every output point and kernel row (kd, kh), the taps kw are consecutive in x whatever
 * the stride, so each row is a short contiguous dot product or axpy (vectorised). This is the
 * B-spline field's transposed conv: kernel 29^3, stride 8. */

#ifndef DW_LANES
#define DW_LANES 32 /* partial sums per output in dw_gather: two AVX-512 vectors of floats */
#endif

/* kernel taps [lo, hi) along one axis that land inside [0, n) from origin i0 = o s - p */
static inline void CONV_FN(dw_taps)(int64_t i0, int64_t k, int64_t n, int64_t *lo, int64_t *hi) {
    *lo = i0 < 0 ? -i0 : 0;
    *hi = n - i0 < k ? n - i0 : k;
    if (*hi < *lo) *hi = *lo;
}

/* y[n, c, o] = beta y + sum_k w[c, k] x[n, c, o s - p + k] */
CONV_CLONES static void CONV_FN(dw_gather)(const hg_conv_geom *g, const real *x, const real *w,
                                           real *y, real beta) {
    const int64_t kv = conv_kvol(g);
    const int nt = hg_conv_threads(2.0 * g->N * g->cin * g->Do * g->Ho * g->Wo * kv);
    /* every output point is independent */
#pragma omp parallel for collapse(2) num_threads(nt) schedule(static)
    for (int64_t nc = 0; nc < g->N * g->cin; nc++)
        for (int64_t od = 0; od < g->Do; od++) {
            const real *xc = x + nc * g->D * g->H * g->W, *wc = w + (nc % g->cin) * kv;
            real *yc = y + nc * g->Do * g->Ho * g->Wo;
            for (int64_t oh = 0; oh < g->Ho; oh++)
                for (int64_t ow = 0; ow < g->Wo; ow++) {
                    int64_t i0 = od * g->sd - g->pd, j0 = oh * g->sh - g->ph, l0 = ow * g->sw - g->pw;
                    int64_t d0, d1, h0, h1, w0, w1;
                    CONV_FN(dw_taps)(i0, g->kd, g->D, &d0, &d1);
                    CONV_FN(dw_taps)(j0, g->kh, g->H, &h0, &h1);
                    CONV_FN(dw_taps)(l0, g->kw, g->W, &w0, &w1);
                    /* per-lane partial sums across all rows, reduced once per output */
                    real part[DW_LANES] = {0};
                    for (int64_t kd = d0; kd < d1; kd++)
                        for (int64_t kh = h0; kh < h1; kh++) {
                            const real *xr = xc + ((i0 + kd) * g->H + j0 + kh) * g->W + l0;
                            const real *wr = wc + (kd * g->kh + kh) * g->kw;
                            for (int64_t c0 = w0; c0 < w1; c0 += DW_LANES) {
                                int64_t n = w1 - c0 < DW_LANES ? w1 - c0 : DW_LANES;
                                for (int64_t i = 0; i < n; i++) part[i] += wr[c0 + i] * xr[c0 + i];
                            }
                        }
                    real acc = 0;
                    for (int i = 0; i < DW_LANES; i++) acc += part[i];
                    real *yo = yc + (od * g->Ho + oh) * g->Wo + ow;
                    *yo = beta == 0 ? acc : beta * *yo + acc; /* y may be uninitialised */
                }
        }
}

/* gx[n, c, o s - p + k] += w[c, k] gy[n, c, o]  (the adjoint of dw_gather for x) */
CONV_CLONES static void CONV_FN(dw_scatter)(const hg_conv_geom *g, const real *gy, const real *w,
                                            real *gx) {
    const int64_t kv = conv_kvol(g);
    const int nt = hg_conv_threads(2.0 * g->N * g->cin * g->Do * g->Ho * g->Wo * kv);
    /* channels write disjoint parts of gx (windows of one channel overlap) */
#pragma omp parallel for num_threads(nt) schedule(static)
    for (int64_t nc = 0; nc < g->N * g->cin; nc++) {
        real *xc = gx + nc * g->D * g->H * g->W;
        const real *wc = w + (nc % g->cin) * kv, *yc = gy + nc * g->Do * g->Ho * g->Wo;
        for (int64_t od = 0; od < g->Do; od++)
            for (int64_t oh = 0; oh < g->Ho; oh++)
                for (int64_t ow = 0; ow < g->Wo; ow++) {
                    int64_t i0 = od * g->sd - g->pd, j0 = oh * g->sh - g->ph, l0 = ow * g->sw - g->pw;
                    int64_t d0, d1, h0, h1, w0, w1;
                    CONV_FN(dw_taps)(i0, g->kd, g->D, &d0, &d1);
                    CONV_FN(dw_taps)(j0, g->kh, g->H, &h0, &h1);
                    CONV_FN(dw_taps)(l0, g->kw, g->W, &w0, &w1);
                    const real v = yc[(od * g->Ho + oh) * g->Wo + ow];
                    for (int64_t kd = d0; kd < d1; kd++)
                        for (int64_t kh = h0; kh < h1; kh++) {
                            real *xr = xc + ((i0 + kd) * g->H + j0 + kh) * g->W + l0;
                            const real *wr = wc + (kd * g->kh + kh) * g->kw;
#pragma omp simd
                            for (int64_t kw = w0; kw < w1; kw++) xr[kw] += v * wr[kw];
                        }
                }
    }
}

/* gw[c, k] += sum_{n, o} gy[n, c, o] x[n, c, o s - p + k] */
CONV_CLONES static void CONV_FN(dw_weight_grad)(const hg_conv_geom *g, const real *x, const real *gy,
                                                real *gw) {
    const int64_t kv = conv_kvol(g);
    const int nt = hg_conv_threads(2.0 * g->N * g->cin * g->Do * g->Ho * g->Wo * kv);
    /* channels own their rows of gw; the samples of one channel run in order */
#pragma omp parallel for num_threads(nt) schedule(static)
    for (int64_t ch = 0; ch < g->cin; ch++) {
        real *wc = gw + ch * kv;
        for (int64_t n = 0; n < g->N; n++) {
            const int64_t nc = n * g->cin + ch;
            const real *xc = x + nc * g->D * g->H * g->W, *yc = gy + nc * g->Do * g->Ho * g->Wo;
            for (int64_t od = 0; od < g->Do; od++)
                for (int64_t oh = 0; oh < g->Ho; oh++)
                    for (int64_t ow = 0; ow < g->Wo; ow++) {
                        int64_t i0 = od * g->sd - g->pd, j0 = oh * g->sh - g->ph, l0 = ow * g->sw - g->pw;
                        int64_t d0, d1, h0, h1, w0, w1;
                        CONV_FN(dw_taps)(i0, g->kd, g->D, &d0, &d1);
                        CONV_FN(dw_taps)(j0, g->kh, g->H, &h0, &h1);
                        CONV_FN(dw_taps)(l0, g->kw, g->W, &w0, &w1);
                        const real v = yc[(od * g->Ho + oh) * g->Wo + ow];
                        for (int64_t kd = d0; kd < d1; kd++)
                            for (int64_t kh = h0; kh < h1; kh++) {
                                const real *xr = xc + ((i0 + kd) * g->H + j0 + kh) * g->W + l0;
                                real *wr = wc + (kd * g->kh + kh) * g->kw;
#pragma omp simd
                                for (int64_t kw = w0; kw < w1; kw++) wr[kw] += v * xr[kw];
                            }
                    }
        }
    }
}

/* y (N, C, S) += b (C) */
static void CONV_FN(add_bias)(real *y, const real *b, int64_t N, int64_t C, int64_t S) {
    for (int64_t n = 0; n < N; n++)
        for (int64_t ch = 0; ch < C; ch++) {
            real v = b[ch], *row = y + (n * C + ch) * S;
            for (int64_t i = 0; i < S; i++) row[i] += v;
        }
}

/* gb (C) += sum over n and space of gy (N, C, S) */
static void CONV_FN(bias_grad)(const real *gy, real *gb, int64_t N, int64_t C, int64_t S) {
    for (int64_t ch = 0; ch < C; ch++) {
        double acc = 0;
        for (int64_t n = 0; n < N; n++) {
            const real *row = gy + (n * C + ch) * S;
            for (int64_t i = 0; i < S; i++) acc += row[i];
        }
        gb[ch] += (real)acc;
    }
}

/* (CONV_FN and GEMM stay defined for conv_winograd.h; conv.c undefines them.) */
