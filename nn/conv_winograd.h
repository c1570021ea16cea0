/* Winograd F(2x2x2, 3x3x3) for the stride-1 3x3x3 correlations, written once for float and
 * double (conv.c includes this file after conv_kernels.h, with `real`, SFX, CONV_FN and GEMM
 * defined). Private to nn/conv.c.
 *
 * 1-D F(2,3): two outputs of a 3-tap correlation from four inputs d with four products,
 *     y = A^T [(G g) . (B^T d)],
 *     B^T d = (d0 - d2, d1 + d2, d2 - d1, d1 - d3)
 *     G g   = (g0, (g0 + g1 + g2) / 2, (g0 - g1 + g2) / 2, g2)
 *     A^T m = (m0 + m1 + m2, m1 - m2 - m3).
 * In 3-D the transforms act along each axis: a tile of 2x2x2 outputs reads a 4x4x4 input
 * patch (origin 2 t - p), and for every one of the 64 transform points xi the channel sums are
 * one product: M[xi] (cout_g, T) = U[xi] (cout_g, cin_g) @ V[xi] (cin_g, T) over T tiles.
 * 8 products per output instead of 27; the transforms add O(64) flops per tile and channel.
 * All transform coefficients are 0, +-1, +-1/2: the results equal the direct sums to a few
 * ulps times the number of terms.
 *
 * The weight gradient is this product's adjoint: with Gy[xi] = A gy A (gy's tile: 2x2x2,
 * zero beyond the output), dU[xi] (cout_g, cin_g) = sum over tiles Gy[xi] V[xi]^T, and
 * gw += G^T dU G along each axis, i.e. per axis dg = (u0 + (u1 + u2) / 2, (u1 - u2) / 2,
 * (u1 + u2) / 2 + u3).
 *
 * Tiles run in slabs of whole tile rows (td, th) sized to keep V and M in cache; the transforms
 * are separable passes vectorised along the tile index tw; the 64 products of a slab are split
 * between the threads (each product and each output is one thread's, so the result does not
 * depend on the thread count). */

/* The 1-D transforms of n tiles at once, one array per transform point (pointer arguments:
 * GCC honours restrict there, not on the block-scope pointers these loops had, which left the
 * passes scalar -- most of the transforms' time):
 *   bt:  (e0, e1, e2, e3) -> (e0 - e2, e1 + e2, e2 - e1, e1 - e3)     B^T, the input's
 *   at:  (m0, m1, m2, m3) -> (m0 + m1 + m2, m1 - m2 - m3)             A^T, the output's
 *   a:   (e0, e1)         -> (e0, e0 + e1, e0 - e1, -e1)              A, the output gradient's */
static inline __attribute__((always_inline)) void CONV_FN(wino_bt)(
    int64_t n, const real *restrict e0, const real *restrict e1, const real *restrict e2,
    const real *restrict e3, real *restrict o0, real *restrict o1, real *restrict o2, real *restrict o3) {
    for (int64_t i = 0; i < n; i++)
        o0[i] = e0[i] - e2[i], o1[i] = e1[i] + e2[i], o2[i] = e2[i] - e1[i], o3[i] = e1[i] - e3[i];
}
static inline __attribute__((always_inline)) void CONV_FN(wino_at)(
    int64_t n, const real *restrict m0, const real *restrict m1, const real *restrict m2,
    const real *restrict m3, real *restrict o0, real *restrict o1) {
    for (int64_t i = 0; i < n; i++) o0[i] = m0[i] + m1[i] + m2[i], o1[i] = m1[i] - m2[i] - m3[i];
}
static inline __attribute__((always_inline)) void CONV_FN(wino_a)(
    int64_t n, const real *restrict e0, const real *restrict e1, real *restrict o0, real *restrict o1,
    real *restrict o2, real *restrict o3) {
    for (int64_t i = 0; i < n; i++) o0[i] = e0[i], o1[i] = e0[i] + e1[i], o2[i] = e0[i] - e1[i], o3[i] = -e1[i];
}

/* The whole-tile-row slab [r0, r1) of tile rows r = td nTh + th: V (64, cin_g, Tp) with
 * tile index t = (r - r0) nTw + tw, zero in the pad lanes [T, Tp). x_g (cin_g, D, H, W). */
CONV_CLONES static void CONV_FN(wino_input)(const hg_conv_geom *g, const real *xg, int64_t r0, int64_t r1, int64_t nTh,
                                int64_t nTw, int64_t Tp, real *V, real *rows, int nt) {
    const int64_t cin_g = g->cin / g->groups, T = (r1 - r0) * nTw;
    /* rows: per thread 130 nTw + 4: rw (dd, hh, c, tw), the w-transform of the patch rows,
     * rh (dd, b, c, tw), the h-transform of those, and pr, one padded input row */
#pragma omp parallel for num_threads(nt) schedule(static)
    for (int64_t ci = 0; ci < cin_g; ci++) {
        real *rw = rows + (int64_t)omp_get_thread_num() * (130 * nTw + 4), *rh = rw + 64 * nTw, *pr = rh + 64 * nTw;
        for (int64_t r = r0; r < r1; r++) {
            const int64_t td = r / nTh, th = r % nTh, t0 = (r - r0) * nTw;
            for (int dd = 0; dd < 4; dd++)
                for (int hh = 0; hh < 4; hh++) {
                    const int64_t id = 2 * td - g->pd + dd, ih = 2 * th - g->ph + hh;
                    real *restrict o = rw + (dd * 4 + hh) * 4 * nTw; /* c at o + c nTw */
                    if (id < 0 || id >= g->D || ih < 0 || ih >= g->H) {
                        memset(o, 0, sizeof(real) * 4 * (size_t)nTw);
                        continue;
                    }
                    /* the row zero-padded into pr: input iw at pr[iw + pw], 2 nTw + 2 wide */
                    const real *src = xg + ((ci * g->D + id) * g->H + ih) * g->W;
                    const int64_t n_in = g->W < 2 * nTw + 2 - g->pw ? g->W : 2 * nTw + 2 - g->pw;
                    for (int64_t k = 0; k < g->pw; k++) pr[k] = 0;
                    memcpy(pr + g->pw, src, sizeof(real) * (size_t)n_in);
                    for (int64_t k = g->pw + n_in; k < 2 * nTw + 2; k++) pr[k] = 0;
                    for (int64_t tw = 0; tw < nTw; tw++) {
                        const real d0 = pr[2 * tw], d1 = pr[2 * tw + 1], d2 = pr[2 * tw + 2], d3 = pr[2 * tw + 3];
                        o[0 * nTw + tw] = d0 - d2;
                        o[1 * nTw + tw] = d1 + d2;
                        o[2 * nTw + tw] = d2 - d1;
                        o[3 * nTw + tw] = d1 - d3;
                    }
                }
            /* along h: rh (dd, b, c, tw); then along d: V[(a, b, c), ci, t0 + tw] */
            for (int dd = 0; dd < 4; dd++)
                for (int c = 0; c < 4; c++) {
                    const real *q = rw + (dd * 16 + c) * nTw; /* hh at q + hh 4 nTw */
                    real *o = rh + (dd * 16 + c) * nTw;       /* b at o + b 4 nTw */
                    CONV_FN(wino_bt)(nTw, q, q + 4 * nTw, q + 8 * nTw, q + 12 * nTw, o, o + 4 * nTw, o + 8 * nTw,
                                     o + 12 * nTw);
                }
            for (int bc = 0; bc < 16; bc++) {
                const real *q = rh + bc * nTw; /* dd at q + dd 16 nTw */
                real *v = V + (bc * cin_g + ci) * Tp + t0; /* a at v + a 16 cin_g Tp */
                const int64_t vs = 16 * cin_g * Tp;
                CONV_FN(wino_bt)(nTw, q, q + 16 * nTw, q + 32 * nTw, q + 48 * nTw, v, v + vs, v + 2 * vs, v + 3 * vs);
            }
        }
        for (int xi = 0; xi < 64; xi++)
            memset(V + ((int64_t)xi * cin_g + ci) * Tp + T, 0, sizeof(real) * (size_t)(Tp - T));
    }
}

/* y_g (cout_g, Do, Ho, Wo) = beta y + A^T M A for the slab's tiles; M (64, cout_g, Tp).
 * Per (co, tile row) along d, h (rows of nTw tiles, vectorised), then w (two outputs per
 * tile, interleaved into y's row). tmp: per thread 130 nTw + 4. */
CONV_CLONES static void CONV_FN(wino_output)(const hg_conv_geom *g, const real *M, int64_t r0, int64_t r1, int64_t nTh,
                                 int64_t nTw, int64_t Tp, real *yg, real beta, real *tmp, int nt) {
    const int64_t cout_g = g->cout / g->groups;
#pragma omp parallel for num_threads(nt) schedule(static)
    for (int64_t co = 0; co < cout_g; co++) {
        real *s1 = tmp + (int64_t)omp_get_thread_num() * (130 * nTw + 4), *s2 = s1 + 32 * nTw; /* (i, bc, tw), (i, j, c, tw) */
        for (int64_t r = r0; r < r1; r++) {
            const int64_t td = r / nTh, th = r % nTh, t0 = (r - r0) * nTw;
            const real *m = M + co * Tp + t0; /* xi at m + xi cout_g Tp */
            const int64_t xs = cout_g * Tp;
            for (int bc = 0; bc < 16; bc++) { /* along d */
                CONV_FN(wino_at)(nTw, m + bc * xs, m + (16 + bc) * xs, m + (32 + bc) * xs, m + (48 + bc) * xs,
                                 s1 + bc * nTw, s1 + (16 + bc) * nTw);
            }
            for (int i = 0; i < 2; i++)
                for (int c = 0; c < 4; c++) { /* along h */
                    const real *q0 = s1 + (i * 16 + c) * nTw;
                    CONV_FN(wino_at)(nTw, q0, q0 + 4 * nTw, q0 + 8 * nTw, q0 + 12 * nTw,
                                     s2 + ((i * 2 + 0) * 4 + c) * nTw, s2 + ((i * 2 + 1) * 4 + c) * nTw);
                }
            for (int i = 0; i < 2; i++) {
                const int64_t od = 2 * td + i;
                if (od >= g->Do) continue;
                for (int j = 0; j < 2; j++) {
                    const int64_t oh = 2 * th + j;
                    if (oh >= g->Ho) continue;
                    const real *restrict q = s2 + (i * 2 + j) * 4 * nTw; /* c at q + c nTw */
                    real *restrict dst = yg + ((co * g->Do + od) * g->Ho + oh) * g->Wo;
                    const int64_t full = g->Wo / 2; /* tiles with both outputs inside */
                    if (beta == 0)
                        for (int64_t tw = 0; tw < full; tw++) {
                            dst[2 * tw] = q[tw] + q[nTw + tw] + q[2 * nTw + tw];
                            dst[2 * tw + 1] = q[nTw + tw] - q[2 * nTw + tw] - q[3 * nTw + tw];
                        }
                    else
                        for (int64_t tw = 0; tw < full; tw++) {
                            dst[2 * tw] = beta * dst[2 * tw] + (q[tw] + q[nTw + tw] + q[2 * nTw + tw]);
                            dst[2 * tw + 1] = beta * dst[2 * tw + 1] + (q[nTw + tw] - q[2 * nTw + tw] - q[3 * nTw + tw]);
                        }
                    if (full < nTw) { /* odd Wo: the last tile's first output */
                        const real v = q[full] + q[nTw + full] + q[2 * nTw + full];
                        dst[2 * full] = beta == 0 ? v : beta * dst[2 * full] + v;
                    }
                }
            }
        }
    }
}

/* U[xi] (cout_g, cin_g) = G g G^T of the group's weight w_g (cout_g, cin_g, 3, 3, 3); per
 * output channel into tmp (64, cin_g) first, so that U is written row by row. */
static void CONV_FN(wino_weight)(const hg_conv_geom *g, const real *wg, real *U, real *tmp) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    for (int64_t co = 0; co < cout_g; co++) {
        for (int64_t ci = 0; ci < cin_g; ci++) {
            const real *k = wg + (co * cin_g + ci) * 27;
            real t1[4][9], t2[4][4][3];
            for (int hw = 0; hw < 9; hw++) { /* along d */
                const real g0 = k[hw], g1 = k[9 + hw], g2 = k[18 + hw];
                t1[0][hw] = g0, t1[1][hw] = (g0 + g1 + g2) / 2, t1[2][hw] = (g0 - g1 + g2) / 2, t1[3][hw] = g2;
            }
            for (int a = 0; a < 4; a++)
                for (int w = 0; w < 3; w++) { /* along h */
                    const real g0 = t1[a][w], g1 = t1[a][3 + w], g2 = t1[a][6 + w];
                    t2[a][0][w] = g0, t2[a][1][w] = (g0 + g1 + g2) / 2, t2[a][2][w] = (g0 - g1 + g2) / 2, t2[a][3][w] = g2;
                }
            for (int a = 0; a < 4; a++)
                for (int b = 0; b < 4; b++) { /* along w */
                    const real g0 = t2[a][b][0], g1 = t2[a][b][1], g2 = t2[a][b][2];
                    const real u[4] = {g0, (g0 + g1 + g2) / 2, (g0 - g1 + g2) / 2, g2};
                    for (int c = 0; c < 4; c++) tmp[((a * 4 + b) * 4 + c) * cin_g + ci] = u[c];
                }
        }
        for (int xi = 0; xi < 64; xi++)
            memcpy(U + ((int64_t)xi * cout_g + co) * cin_g, tmp + (int64_t)xi * cin_g, sizeof(real) * (size_t)cin_g);
    }
}

/* M (cout, Tp) = U (cout, cin) @ V (cin, Tp): one transform point's channel sums */
static void CONV_FN(wino_product)(const real *U, const real *V, real *M, int64_t cout, int64_t cin, int64_t Tp) {
    GEMM(false, false, cout, Tp, cin, U, cin, V, Tp, 0, M, Tp);
}

/* Tile rows per slab: V and M (or Gy) of a slab within about 8 MiB but at least 512 tiles
 * for the GEMMs (narrower ones waste their packing), within 2 MiB (about the L2) but at least
 * 64 tiles for the AVX-512 products (`fast`). */
static int64_t CONV_FN(wino_slab_rows)(const hg_conv_geom *g, int64_t nTw, int64_t rows, bool fast) {
    const int64_t per_row = 64 * (g->cin + g->cout) / g->groups * nTw * (int64_t)sizeof(real);
    const int64_t budget = fast ? (int64_t)2 << 20 : (int64_t)8 << 20, min_tiles = fast ? 64 : 512;
    int64_t n = budget / (per_row > 0 ? per_row : 1), n_min = (min_tiles + nTw - 1) / nTw;
    if (n < n_min) n = n_min;
    return n < rows ? n : rows;
}

/* y (N, cout, Do, Ho, Wo) = beta y + conv(x, w) for a stride-1 3x3x3 g (conv_winograd_applies). */
static int CONV_FN(wino_gather)(const hg_conv_geom *g, const real *x, const real *w, real *y, real beta,
                                hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t nTd = (g->Do + 1) / 2, nTh = (g->Ho + 1) / 2, nTw = (g->Wo + 1) / 2, rows = nTd * nTh;
#if WINO_FAST
    bool fast = hg_conv_avx512_wino_usable(cin_g, cout_g);
#else
    bool fast = false;
#endif
    const int64_t sr = CONV_FN(wino_slab_rows)(g, nTw, rows, fast), Tp = (sr * nTw + 15) / 16 * 16;
    const int64_t S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const int nt = hg_conv_threads(2.0 * 8 * cin_g * cout_g * (double)S_out);
    fast = fast && cin_g * Tp < INT32_MAX;
    size_t mark = hg_arena_mark(scratch);
    real *U = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cout_g * cin_g) * (fast ? 2 : 1));
    real *V = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cin_g * Tp));
    real *M = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cout_g * Tp));
    real *rw = hg_arena_alloc(scratch, sizeof(real) * (size_t)((130 * nTw + 4) * nt));
    if (!U || !V || !M || !rw) return -1;
    conv_winograd_count();
    for (int64_t grp = 0; grp < g->groups; grp++) {
        CONV_FN(wino_weight)(g, w + grp * cout_g * cin_g * 27, U, M);
        real *U8 = U + 64 * cout_g * cin_g; /* fast: U packed for the AVX-512 products */
#if WINO_FAST
        if (fast) hg_conv_avx512_wino_pack(U, cout_g, cin_g, U8);
#endif
        for (int64_t n = 0; n < g->N; n++) {
            const real *xg = x + (n * g->cin + grp * cin_g) * S_in;
            real *yg = y + (n * g->cout + grp * cout_g) * S_out;
            for (int64_t r0 = 0; r0 < rows; r0 += sr) {
                const int64_t r1 = r0 + sr < rows ? r0 + sr : rows;
                CONV_FN(wino_input)(g, xg, r0, r1, nTh, nTw, Tp, V, rw, nt);
                /* the 64 products, each one thread's */
#if WINO_FAST
                if (fast) hg_conv_avx512_wino_products(U8, V, M, cout_g, cin_g, Tp, nt);
                else
#endif
#pragma omp parallel for num_threads(nt) schedule(static)
                for (int xi = 0; xi < 64; xi++)
                    CONV_FN(wino_product)(U + (int64_t)xi * cout_g * cin_g, V + (int64_t)xi * cin_g * Tp,
                                          M + (int64_t)xi * cout_g * Tp, cout_g, cin_g, Tp);
                (void)U8;
                CONV_FN(wino_output)(g, M, r0, r1, nTh, nTw, Tp, yg, beta, rw, nt);
            }
        }
    }
    hg_arena_release(scratch, mark);
    return 0;
}

#if WINO_FAST
/* The fused route (conv.c): U once per call, packed, then hg_conv_avx512_wino_fused. */
static int CONV_FN(wino_fused)(const hg_conv_geom *g, const real *x, const real *w, real *y, real beta,
                               hg_arena *scratch) {
    const int64_t cin = g->cin, cout = g->cout;
    size_t mark = hg_arena_mark(scratch);
    real *U = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cout * cin) * 2);
    real *tmp = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)cin);
    if (!U || !tmp) return -1;
    conv_winograd_count();
    CONV_FN(wino_weight)(g, w, U, tmp);
    hg_conv_avx512_wino_pack(U, cout, cin, U + 64 * cout * cin);
    int rc = hg_conv_avx512_wino_fused(g, x, U + 64 * cout * cin, y, beta, scratch);
    hg_arena_release(scratch, mark);
    return rc;
}
#endif

/* Gy[xi] (cout_g, Tp) = A gy A for the slab's tiles (zeros beyond the output and in the pad
 * lanes): per axis (e0, e1) -> (e0, e0 + e1, e0 - e1, -e1). gy_g (cout_g, Do, Ho, Wo).
 * Per (co, tile row): w (de-interleaving gy's rows), then h, then d, vectorised over the
 * tiles of the row. tmp: per thread 130 nTw + 4. */
CONV_CLONES static void CONV_FN(wino_grad_output)(const hg_conv_geom *g, const real *gyg, int64_t r0, int64_t r1, int64_t nTh,
                                      int64_t nTw, int64_t Tp, real *Gy, real *tmp, int nt) {
    const int64_t cout_g = g->cout / g->groups, T = (r1 - r0) * nTw, xs = cout_g * Tp;
#pragma omp parallel for num_threads(nt) schedule(static)
    for (int64_t co = 0; co < cout_g; co++) {
        real *s1 = tmp + (int64_t)omp_get_thread_num() * (130 * nTw + 4), *s2 = s1 + 16 * nTw; /* (i, j, c, tw), (i, b, c, tw) */
        for (int64_t r = r0; r < r1; r++) {
            const int64_t td = r / nTh, th = r % nTh, t0 = (r - r0) * nTw;
            for (int i = 0; i < 2; i++)
                for (int j = 0; j < 2; j++) { /* along w */
                    const int64_t od = 2 * td + i, oh = 2 * th + j;
                    real *restrict o = s1 + (i * 2 + j) * 4 * nTw;
                    if (od >= g->Do || oh >= g->Ho) {
                        memset(o, 0, sizeof(real) * 4 * (size_t)nTw);
                        continue;
                    }
                    const real *restrict src = gyg + ((co * g->Do + od) * g->Ho + oh) * g->Wo;
                    const int64_t full = g->Wo / 2;
                    for (int64_t tw = 0; tw < full; tw++) {
                        const real e0 = src[2 * tw], e1 = src[2 * tw + 1];
                        o[tw] = e0, o[nTw + tw] = e0 + e1, o[2 * nTw + tw] = e0 - e1, o[3 * nTw + tw] = -e1;
                    }
                    if (full < nTw) {
                        const real e0 = src[2 * full];
                        o[full] = e0, o[nTw + full] = e0, o[2 * nTw + full] = e0, o[3 * nTw + full] = 0;
                    }
                }
            for (int i = 0; i < 2; i++)
                for (int c = 0; c < 4; c++) { /* along h */
                    real *o = s2 + (i * 16 + c) * nTw; /* b at o + b 4 nTw */
                    CONV_FN(wino_a)(nTw, s1 + ((i * 2 + 0) * 4 + c) * nTw, s1 + ((i * 2 + 1) * 4 + c) * nTw, o,
                                    o + 4 * nTw, o + 8 * nTw, o + 12 * nTw);
                }
            real *dst = Gy + co * Tp + t0;
            for (int bc = 0; bc < 16; bc++) { /* along d */
                CONV_FN(wino_a)(nTw, s2 + bc * nTw, s2 + (16 + bc) * nTw, dst + bc * xs, dst + (16 + bc) * xs,
                                dst + (32 + bc) * xs, dst + (48 + bc) * xs);
            }
        }
        for (int xi = 0; xi < 64; xi++)
            memset(Gy + (int64_t)xi * xs + co * Tp + T, 0, sizeof(real) * (size_t)(Tp - T));
    }
}

/* gw_g (cout_g, cin_g, 3, 3, 3) += G^T dU[xi] G along each axis, per axis
 * dg = (u0 + (u1 + u2) / 2, (u1 - u2) / 2, (u1 + u2) / 2 + u3); dU (64, cout_g, cin_g);
 * tmp: 64 cin_g. */
static void CONV_FN(wino_weight_adjoint)(const hg_conv_geom *g, const real *dU, real *gwg, real *tmp) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    for (int64_t co = 0; co < cout_g; co++) {
        real *rows_co = tmp; /* (64, cin_g): dU's rows of co, read row by row */
        for (int xi = 0; xi < 64; xi++)
            memcpy(rows_co + (int64_t)xi * cin_g, dU + ((int64_t)xi * cout_g + co) * cin_g, sizeof(real) * (size_t)cin_g);
        for (int64_t ci = 0; ci < cin_g; ci++) {
            real t1[3][16], t2[3][3][4];
            for (int bc = 0; bc < 16; bc++) { /* along d */
                real u[4];
                for (int a = 0; a < 4; a++) u[a] = rows_co[(int64_t)(a * 16 + bc) * cin_g + ci];
                t1[0][bc] = u[0] + (u[1] + u[2]) / 2, t1[1][bc] = (u[1] - u[2]) / 2, t1[2][bc] = (u[1] + u[2]) / 2 + u[3];
            }
            for (int kd = 0; kd < 3; kd++)
                for (int c = 0; c < 4; c++) { /* along h */
                    const real u0 = t1[kd][c], u1 = t1[kd][4 + c], u2 = t1[kd][8 + c], u3 = t1[kd][12 + c];
                    t2[kd][0][c] = u0 + (u1 + u2) / 2, t2[kd][1][c] = (u1 - u2) / 2, t2[kd][2][c] = (u1 + u2) / 2 + u3;
                }
            real *k = gwg + (co * cin_g + ci) * 27;
            for (int kd = 0; kd < 3; kd++)
                for (int kh = 0; kh < 3; kh++) { /* along w */
                    const real *u = t2[kd][kh];
                    k[(kd * 3 + kh) * 3 + 0] += u[0] + (u[1] + u[2]) / 2;
                    k[(kd * 3 + kh) * 3 + 1] += (u[1] - u[2]) / 2;
                    k[(kd * 3 + kh) * 3 + 2] += (u[1] + u[2]) / 2 + u[3];
                }
        }
    }
}

#if WINO_FAST
/* The fused route's weight gradient (conv.c): dU from hg_conv_avx512_wino_fused_wgrad, then
 * gw += G^T dU G. */
static int CONV_FN(wino_fused_wgrad)(const hg_conv_geom *g, const real *x, const real *gy, real *gw,
                                     hg_arena *scratch) {
    size_t mark = hg_arena_mark(scratch);
    real *dU = hg_arena_calloc(scratch, sizeof(real) * 64 * (size_t)(g->cout * g->cin));
    real *tmp = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)g->cin);
    if (!dU || !tmp) return -1;
    conv_winograd_count();
    int rc = hg_conv_avx512_wino_fused_wgrad(g, x, gy, dU, scratch);
    if (!rc) CONV_FN(wino_weight_adjoint)(g, dU, gw, tmp);
    hg_arena_release(scratch, mark);
    return rc;
}
#endif

/* gw (cout, cin_g, 3, 3, 3) += d/dw of sum(gy * conv(x, w)) for a stride-1 3x3x3 g. */
static int CONV_FN(wino_weight_grad)(const hg_conv_geom *g, const real *x, const real *gy, real *gw,
                                     hg_arena *scratch) {
    const int64_t cin_g = g->cin / g->groups, cout_g = g->cout / g->groups;
    const int64_t nTd = (g->Do + 1) / 2, nTh = (g->Ho + 1) / 2, nTw = (g->Wo + 1) / 2, rows = nTd * nTh;
#if WINO_FAST
    bool fast = hg_conv_avx512_wino_usable(cin_g, cout_g);
#else
    bool fast = false;
#endif
    const int64_t sr = CONV_FN(wino_slab_rows)(g, nTw, rows, fast), Tp = (sr * nTw + 15) / 16 * 16;
    const int64_t S_in = g->D * g->H * g->W, S_out = g->Do * g->Ho * g->Wo;
    const int nt = hg_conv_threads(2.0 * 8 * cin_g * cout_g * (double)S_out);
    fast = fast && cin_g * Tp < INT32_MAX;
    size_t mark = hg_arena_mark(scratch);
    real *dU = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cout_g * cin_g));
    real *V = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cin_g * Tp));
    real *Gy = hg_arena_alloc(scratch, sizeof(real) * 64 * (size_t)(cout_g * Tp));
    real *rw = hg_arena_alloc(scratch, sizeof(real) * (size_t)((130 * nTw + 4) * nt));
    if (!dU || !V || !Gy || !rw) return -1;
    conv_winograd_count();
    for (int64_t grp = 0; grp < g->groups; grp++) {
        memset(dU, 0, sizeof(real) * 64 * (size_t)(cout_g * cin_g));
        for (int64_t n = 0; n < g->N; n++) {
            const real *xg = x + (n * g->cin + grp * cin_g) * S_in;
            const real *gyg = gy + (n * g->cout + grp * cout_g) * S_out;
            for (int64_t r0 = 0; r0 < rows; r0 += sr) {
                const int64_t r1 = r0 + sr < rows ? r0 + sr : rows;
                CONV_FN(wino_input)(g, xg, r0, r1, nTh, nTw, Tp, V, rw, nt);
                CONV_FN(wino_grad_output)(g, gyg, r0, r1, nTh, nTw, Tp, Gy, rw, nt);
                /* dU[xi] += Gy[xi] V[xi]^T: 64 products, each one thread's */
#if WINO_FAST
                if (fast) hg_conv_avx512_wino_products_t(Gy, V, dU, cout_g, cin_g, Tp, nt);
                else
#endif
#pragma omp parallel for num_threads(nt) schedule(static)
                for (int xi = 0; xi < 64; xi++)
                    GEMM(false, true, cout_g, cin_g, Tp, Gy + (int64_t)xi * cout_g * Tp, Tp,
                         V + (int64_t)xi * cin_g * Tp, Tp, 1, dU + (int64_t)xi * cout_g * cin_g, cin_g);
            }
        }
        /* gw += G^T dU G along each axis */
        CONV_FN(wino_weight_adjoint)(g, dU, gw + grp * cout_g * cin_g * 27, Gy);
    }
    hg_arena_release(scratch, mark);
    return 0;
}

