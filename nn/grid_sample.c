/* Trilinear sampling of volumes at arbitrary points (torch.nn.functional.grid_sample, 5-D,
 * mode="bilinear") and the grids that drive it (affine_grid, the identity grid).
 *
 * Coordinates are normalized to [-1, 1] per axis; a point's last dimension is (x, y, z) and
 * indexes (W, H, D). Along an axis of `size` voxels the pixel coordinate is
 *   align_corners:  pix = (c + 1) / 2 (size - 1)     (-1 and 1 are the centres of the end voxels)
 *   otherwise:      pix = ((c + 1) size - 1) / 2     (-1 and 1 are the outer faces)
 * computed in the input's precision exactly as PyTorch writes it, so that points on voxel
 * boundaries fall on the same side. Padding "zeros" reads 0 outside the volume; "border"
 * clamps pix to [0, size-1] first, and the clamped coordinate has zero gradient (PyTorch's
 * clip_coordinates_set_grad: also exactly at pix <= 0 and pix >= size-1).
 * Trilinear: with i0 = floor(pix), f = pix - i0 per axis, the 8 corners (i0 + d), d in {0,1}^3,
 * weigh prod_axes (d ? f : 1 - f); corners outside the volume contribute nothing. */
#include "nn.h"
#include "tensor/op.h"
#include <math.h>
#include <string.h>

/* One sample point resolved against a volume: its 8 corners and their weights. */
typedef struct tri_point {
    int64_t off[8];        /* voxel offset within one channel; corner k = 4 dz + 2 dy + dx */
    double w[8];           /* trilinear weight of corner k */
    unsigned inside;       /* bit k: corner k lies in the volume (others are skipped) */
    double wx[2], wy[2], wz[2]; /* per-axis weights (1 - f, f), for the grid gradient */
    double mx, my, mz;     /* d pix / d coordinate per axis; 0 where border-clamped */
} tri_point;

/* The geometry of one sampling call, saved for its backward. Output element (n, p, ch) sits at
 * n out_sN + p out_sP + ch out_sC: grid_sample writes (N,C,P), sample_points (N,P,C). */
typedef struct gs_args {
    int64_t N, C, D, H, W, P;
    int64_t out_sN, out_sP, out_sC;
    bool align_corners;
    hg_padding pad;
    double mult_x, mult_y, mult_z; /* d pix / d coordinate along W, H, D */
} gs_args;

/* pix of coordinate c along an axis of `size` voxels, computed in the precision of `real`. */
#define UNNORMALIZE(real, c, size, align)                                                    \
    ((align) ? (double)((((c) + 1) / 2) * (real)((size) - 1))                                   \
             : (double)((((c) + 1) * (real)(size) - 1) / 2))
static inline double unnormalize_mult(int64_t size, bool align) {
    return align ? (double)(size - 1) / 2 : (double)size / 2;
}

/* Border padding: clamp to [0, size-1]; the gradient is cut where clamped (<= 0, >= size-1). */
static inline double clip_coordinate(double pix, int64_t size, double *mult) {
    if (pix <= 0) { *mult = 0; return 0; }
    if (pix >= (double)(size - 1)) { *mult = 0; return (double)(size - 1); }
    return pix;
}

/* v limited to [-2, size + 1] (v is not NaN here; fmin/fmax would be libm calls). */
static inline double clamp_outside(double v, int64_t size) {
    const double hi = (double)size + 1;
    return v < -2.0 ? -2.0 : v > hi ? hi : v;
}

/* floor() for |v| < 2^62 without a libm call (baseline x86-64 has no rounding instruction). */
static inline int64_t floor_int(double v) {
    int64_t i = (int64_t)v; /* truncates toward zero */
    return i - (v < (double)i);
}

/* Resolve the pixel coordinates (ix, iy, iz) of one point; t->mx, my, mz hold d pix/d coord
 * on entry and are zeroed where border padding clamps. Infinite pix (a huge coordinate that
 * overflowed) is simply far outside; NaN (only from a NaN or Inf coordinate, which the caller
 * reports as an error) is put outside too, so nothing here is undefined. */
static inline void resolve(const gs_args *a, double ix, double iy, double iz, tri_point *t) {
    if (isnan(ix) || isnan(iy) || isnan(iz)) ix = iy = iz = -2;
    if (a->pad == HG_PAD_BORDER) {
        ix = clip_coordinate(ix, a->W, &t->mx);
        iy = clip_coordinate(iy, a->H, &t->my);
        iz = clip_coordinate(iz, a->D, &t->mz);
    } else {
        /* Zeros: beyond one voxel outside, every corner is outside anyway; clamping there
         * changes nothing and keeps floor() in integer range for any input. */
        ix = clamp_outside(ix, a->W);
        iy = clamp_outside(iy, a->H);
        iz = clamp_outside(iz, a->D);
    }
    const int64_t x0 = floor_int(ix), y0 = floor_int(iy), z0 = floor_int(iz);
    const double fx = ix - (double)x0, fy = iy - (double)y0, fz = iz - (double)z0;
    t->wx[0] = 1 - fx; t->wx[1] = fx;
    t->wy[0] = 1 - fy; t->wy[1] = fy;
    t->wz[0] = 1 - fz; t->wz[1] = fz;
    /* which of the two planes along each axis lie in the volume */
    const unsigned bx = (unsigned)(x0 >= 0 && x0 < a->W) | (unsigned)(x0 + 1 >= 0 && x0 + 1 < a->W) << 1;
    const unsigned by = (unsigned)(y0 >= 0 && y0 < a->H) | (unsigned)(y0 + 1 >= 0 && y0 + 1 < a->H) << 1;
    const unsigned bz = (unsigned)(z0 >= 0 && z0 < a->D) | (unsigned)(z0 + 1 >= 0 && z0 + 1 < a->D) << 1;
    const int64_t base = (z0 * a->H + y0) * a->W + x0, HW = a->H * a->W;
    t->inside = 0;
    for (int k = 0; k < 8; k++) {
        const int dx = k & 1, dy = k >> 1 & 1, dz = k >> 2;
        t->w[k] = t->wz[dz] * t->wy[dy] * t->wx[dx];
        t->off[k] = base + dz * HW + dy * a->W + dx; /* only read where inside */
        t->inside |= (bx >> dx & by >> dy & bz >> dz & 1u) << k;
    }
}

/* Point p of batch item n: read its coordinates from pts (N,P,3) and resolve it (a statement
 * expression: the unnormalization must run in the precision `real`). Its value is false when
 * a coordinate is NaN or infinite. */
#define RESOLVE_POINT(real, a, pts, n, p, t)                                                  \
    ({                                                                                        \
        const real *q_ = (pts) + ((n) * (a)->P + (p)) * 3;                                    \
        const bool al_ = (a)->align_corners;                                                  \
        (t)->mx = (a)->mult_x;                                                                \
        (t)->my = (a)->mult_y;                                                                \
        (t)->mz = (a)->mult_z;                                                                \
        resolve((a), UNNORMALIZE(real, q_[0], (a)->W, al_), UNNORMALIZE(real, q_[1], (a)->H, al_), \
                UNNORMALIZE(real, q_[2], (a)->D, al_), (t));                                  \
        isfinite(q_[0]) && isfinite(q_[1]) && isfinite(q_[2]);                                \
    })

/* The AVX-512 forward and backward (float32, zeros padding, up to 4 channels), on by default
 * where the CPU has it; hg_grid_sample_use_simd(false) forces the scalar path (tests compare
 * the two). */
static int simd_state = -1; /* -1: not decided yet */
void hg_grid_sample_use_simd(bool on) {
#if defined(__x86_64__) && defined(__GNUC__)
    simd_state = on && __builtin_cpu_supports("avx512f");
#else
    (void)on;
    simd_state = 0;
#endif
}

/* Where the vector paths run: a displacement field's few channels (the scaling and
 * squaring's); at many channels (sample_points of 224 features) 8-lane gathers are slower. */
static bool simd_on(const hg_tensor *vol, const gs_args *a) {
    if (simd_state < 0) hg_grid_sample_use_simd(true);
    return simd_state == 1 && vol->dtype == HG_F32 && a->pad == HG_PAD_ZEROS && a->C <= 4 &&
           a->D * a->H * a->W < ((int64_t)1 << 30);
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define GS_SIMD 1
/* pix of 8 float coordinates along an axis of `size` voxels (UNNORMALIZE in float), clamped
 * to [-2, size + 1] as clamp_outside does. */
__attribute__((target("avx512f"))) static inline __m512d pix8(__m256 c, int64_t size, bool align) {
    const __m256 one = _mm256_set1_ps(1), two = _mm256_set1_ps(2);
    const __m256 f = align ? _mm256_mul_ps(_mm256_div_ps(_mm256_add_ps(c, one), two), _mm256_set1_ps((float)(size - 1)))
                           : _mm256_div_ps(_mm256_sub_ps(_mm256_mul_ps(_mm256_add_ps(c, one), _mm256_set1_ps((float)size)), one), two);
    return _mm512_min_pd(_mm512_max_pd(_mm512_cvtps_pd(f), _mm512_set1_pd(-2.0)), _mm512_set1_pd((double)size + 1));
}
/* floor(v) as a double (floor_int's arithmetic: truncate, one less where that rounded up),
 * and the two planes' "in [0, size)" masks. */
__attribute__((target("avx512f"))) static inline __m512d floor8(__m512d v, int64_t size, __mmask8 in[2]) {
    const __m512d t = _mm512_cvtepi32_pd(_mm512_cvttpd_epi32(v)), one = _mm512_set1_pd(1);
    const __m512d f = _mm512_mask_sub_pd(t, _mm512_cmp_pd_mask(v, t, _CMP_LT_OQ), t, one);
    const __m512d zero = _mm512_setzero_pd(), sz = _mm512_set1_pd((double)size), f1 = _mm512_add_pd(f, one);
    in[0] = _mm512_cmp_pd_mask(f, zero, _CMP_GE_OQ) & _mm512_cmp_pd_mask(f, sz, _CMP_LT_OQ);
    in[1] = _mm512_cmp_pd_mask(f1, zero, _CMP_GE_OQ) & _mm512_cmp_pd_mask(f1, sz, _CMP_LT_OQ);
    return f;
}
/* resolve() for 8 points, zeros padding, lane by lane the scalar operations in their order
 * (so the same bits); corner k's offsets as int32 in the low 8 lanes of off[k]. */
typedef struct tri8 {
    __m512d w[8], wx[2], wy[2], wz[2];
    __m512i off[8];
    __mmask8 inside[8];
} tri8;

/* Points q8[0..24) (x, y, z each) resolved into t; false if a coordinate is not finite
 * (the caller runs the scalar path, which reports it). Needs D H W < 2^30. */
__attribute__((target("avx512f"))) static bool resolve8(const gs_args *a, const float *q8, tri8 *t) {
    const __m256i idx3 = _mm256_setr_epi32(0, 3, 6, 9, 12, 15, 18, 21);
    const __m256 cx = _mm256_i32gather_ps(q8, idx3, 4), cy = _mm256_i32gather_ps(q8 + 1, idx3, 4),
                 cz = _mm256_i32gather_ps(q8 + 2, idx3, 4);
    /* c - c is 0 exactly when c is finite */
    const __m256 fin = _mm256_and_ps(_mm256_and_ps(_mm256_cmp_ps(_mm256_sub_ps(cx, cx), _mm256_setzero_ps(), _CMP_EQ_OQ),
                                                   _mm256_cmp_ps(_mm256_sub_ps(cy, cy), _mm256_setzero_ps(), _CMP_EQ_OQ)),
                                     _mm256_cmp_ps(_mm256_sub_ps(cz, cz), _mm256_setzero_ps(), _CMP_EQ_OQ));
    if (_mm256_movemask_ps(fin) != 0xff) return false;
    const bool al = a->align_corners;
    const __m512d ix = pix8(cx, a->W, al), iy = pix8(cy, a->H, al), iz = pix8(cz, a->D, al);
    __mmask8 bx[2], by[2], bz[2];
    const __m512d x0 = floor8(ix, a->W, bx), y0 = floor8(iy, a->H, by), z0 = floor8(iz, a->D, bz);
    const __m512d one = _mm512_set1_pd(1);
    const __m512d fx = _mm512_sub_pd(ix, x0), fy = _mm512_sub_pd(iy, y0), fz = _mm512_sub_pd(iz, z0);
    t->wx[0] = _mm512_sub_pd(one, fx), t->wx[1] = fx;
    t->wy[0] = _mm512_sub_pd(one, fy), t->wy[1] = fy;
    t->wz[0] = _mm512_sub_pd(one, fz), t->wz[1] = fz;
    const __m256i W = _mm256_set1_epi32((int)a->W), HW = _mm256_set1_epi32((int)(a->H * a->W));
    const __m256i base = _mm256_add_epi32(
        _mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(_mm512_cvttpd_epi32(z0), _mm256_set1_epi32((int)a->H)),
                                            _mm512_cvttpd_epi32(y0)), W),
        _mm512_cvttpd_epi32(x0));
    for (int k = 0; k < 8; k++) {
        const int dx = k & 1, dy = k >> 1 & 1, dz = k >> 2;
        t->w[k] = _mm512_mul_pd(_mm512_mul_pd(t->wz[dz], t->wy[dy]), t->wx[dx]);
        __m256i o = base;
        if (dz) o = _mm256_add_epi32(o, HW);
        if (dy) o = _mm256_add_epi32(o, W);
        if (dx) o = _mm256_add_epi32(o, _mm256_set1_epi32(1));
        t->off[k] = _mm512_castsi256_si512(o);
        t->inside[k] = bx[dx] & by[dy] & bz[dz];
    }
    return true;
}

/* v_k of 8 points in channel vc, as doubles (0 where corner k is outside; lanes 8-15 of the
 * 16-lane gather masked off). */
__attribute__((target("avx512f"))) static inline __m512d corner8(const tri8 *t, int k, const float *vc) {
    const __m512 g = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), t->inside[k], t->off[k], vc, 4);
    return _mm512_cvtps_pd(_mm512_castps512_ps256(g));
}

/* sample_forward for points q8 (8 of batch item n, float32, zeros padding): per channel the
 * sum over the inside corners k = 0..7 of w_k v_k, in k order. False as resolve8. */
__attribute__((target("avx512f"))) static bool forward8_f32(const gs_args *a, const float *vn, const float *q8, float *on) {
    tri8 t;
    if (!resolve8(a, q8, &t)) return false;
    const int64_t DHW = a->D * a->H * a->W;
    for (int64_t ch = 0; ch < a->C; ch++) {
        const float *vc = vn + ch * DHW;
        __m512d acc = _mm512_setzero_pd();
        for (int k = 0; k < 8; k++)
            acc = _mm512_mask_add_pd(acc, t.inside[k], acc, _mm512_mul_pd(t.w[k], corner8(&t, k, vc)));
        float r[8];
        _mm256_storeu_ps(r, _mm512_cvtpd_ps(acc));
        for (int l = 0; l < 8; l++) on[l * a->out_sP + ch * a->out_sC] = r[l];
    }
    return true;
}

/* sample_backward for points q8 (8 of batch item n, float32, zeros padding, C <= 4): the
 * grid gradient (gq8, or NULL) summed per lane in the scalar order (channel, corner), and the
 * scatter into gvn (or NULL) done point by point in the scalar order (point, channel, corner)
 * from products computed 8 at a time. False as resolve8. */
__attribute__((target("avx512f"))) static bool backward8_f32(const gs_args *a, const float *vn, const float *q8,
                                                             const float *gon, float *gvn, float *gq8) {
    tri8 t;
    if (!resolve8(a, q8, &t)) return false;
    const int64_t DHW = a->D * a->H * a->W;
    __m512d dwx[8], dwy[8], dwz[8];
    for (int k = 0; k < 8; k++) {
        const int dx = k & 1, dy = k >> 1 & 1, dz = k >> 2;
        dwx[k] = _mm512_mul_pd(_mm512_mul_pd(_mm512_set1_pd(dx ? 1 : -1), t.wy[dy]), t.wz[dz]);
        dwy[k] = _mm512_mul_pd(_mm512_mul_pd(_mm512_set1_pd(dy ? 1 : -1), t.wx[dx]), t.wz[dz]);
        dwz[k] = _mm512_mul_pd(_mm512_mul_pd(_mm512_set1_pd(dz ? 1 : -1), t.wx[dx]), t.wy[dy]);
    }
    __m512d gix = _mm512_setzero_pd(), giy = gix, giz = gix;
    float prod[4][8][8]; /* (channel, corner, lane): (float)(w_k g) */
    for (int64_t ch = 0; ch < a->C; ch++) {
        float g8[8];
        for (int l = 0; l < 8; l++) g8[l] = gon[l * a->out_sP + ch * a->out_sC];
        const __m512d g = _mm512_cvtps_pd(_mm256_loadu_ps(g8));
        const float *vc = vn + ch * DHW;
        for (int k = 0; k < 8; k++) {
            if (gvn) _mm256_storeu_ps(prod[ch][k], _mm512_cvtpd_ps(_mm512_mul_pd(t.w[k], g)));
            if (gq8) {
                const __m512d vg = _mm512_mul_pd(corner8(&t, k, vc), g);
                const __mmask8 m = t.inside[k];
                gix = _mm512_mask_add_pd(gix, m, gix, _mm512_mul_pd(vg, dwx[k]));
                giy = _mm512_mask_add_pd(giy, m, giy, _mm512_mul_pd(vg, dwy[k]));
                giz = _mm512_mask_add_pd(giz, m, giz, _mm512_mul_pd(vg, dwz[k]));
            }
        }
    }
    if (gvn) {
        int32_t off[8][8];
        for (int k = 0; k < 8; k++) _mm256_storeu_si256((__m256i *)off[k], _mm512_castsi512_si256(t.off[k]));
        for (int l = 0; l < 8; l++)
            for (int64_t ch = 0; ch < a->C; ch++) {
                float *gvc = gvn + ch * DHW;
                for (int k = 0; k < 8; k++)
                    if (t.inside[k] >> l & 1) gvc[off[k][l]] += prod[ch][k][l];
            }
    }
    if (gq8) {
        float rx[8], ry[8], rz[8];
        _mm256_storeu_ps(rx, _mm512_cvtpd_ps(_mm512_mul_pd(_mm512_set1_pd(a->mult_x), gix)));
        _mm256_storeu_ps(ry, _mm512_cvtpd_ps(_mm512_mul_pd(_mm512_set1_pd(a->mult_y), giy)));
        _mm256_storeu_ps(rz, _mm512_cvtpd_ps(_mm512_mul_pd(_mm512_set1_pd(a->mult_z), giz)));
        for (int l = 0; l < 8; l++) {
            gq8[l * 3 + 0] += rx[l];
            gq8[l * 3 + 1] += ry[l];
            gq8[l * 3 + 2] += rz[l];
        }
    }
    return true;
}
#endif

/* vol (N,C,D,H,W), pts (N,P,3) -> out at the strides of `a`. Returns false if a coordinate
 * is not finite. OpenMP over blocks of 8 of the N*P points: each writes only its own outputs;
 * a block within one batch item goes to forward8_f32 where it applies. */
static bool sample_forward(const gs_args *a, const hg_tensor *vol, const hg_tensor *pts, hg_tensor *out) {
    const int64_t NP = a->N * a->P, DHW = a->D * a->H * a->W, C = a->C;
    const bool simd = simd_on(vol, a);
    (void)simd; /* unused where there is no vector path */
    int bad = 0;
    HG_DISPATCH(vol->dtype, {
        const real *v = vol->data, *q = pts->data;
        real *o = out->data;
        _Pragma("omp parallel for schedule(static) reduction(|:bad)")
        for (int64_t blk = 0; blk < (NP + 7) / 8; blk++)
        for (int64_t np = blk * 8; np < NP && np < blk * 8 + 8; np++) {
            const int64_t n = np / a->P, p = np % a->P;
#ifdef GS_SIMD
            if (simd && np == blk * 8 && np + 8 <= NP && (np + 7) / a->P == n &&
                forward8_f32(a, (const float *)v + n * C * DHW, (const float *)q + np * 3,
                             (float *)o + n * a->out_sN + p * a->out_sP))
                break; /* the whole block done */
#endif
            tri_point t;
            if (!RESOLVE_POINT(real, a, q, n, p, &t)) bad = 1;
            const real *vn = v + n * C * DHW;
            real *on = o + n * a->out_sN + p * a->out_sP;
            if (t.inside == 0xffu) { /* the common case: the whole cell is inside */
                for (int64_t ch = 0; ch < C; ch++) {
                    const real *vc = vn + ch * DHW;
                    double acc = 0;
                    for (int k = 0; k < 8; k++) acc += t.w[k] * vc[t.off[k]];
                    on[ch * a->out_sC] = (real)acc;
                }
                continue;
            }
            for (int64_t ch = 0; ch < C; ch++) {
                const real *vc = vn + ch * DHW;
                double acc = 0;
                for (int k = 0; k < 8; k++)
                    if (t.inside >> k & 1) acc += t.w[k] * vc[t.off[k]];
                on[ch * a->out_sC] = (real)acc;
            }
        }
    });
    return !bad;
}

/* The scatter into g vol runs in GS_CHUNKS chunks of points, a number fixed whatever the
 * thread count; beyond this total size of their private buffers, in one chunk. */
#define GS_CHUNKS 4
#define GS_PRIVATE_BYTES_MAX ((size_t)256 << 20)

/* out = sum_k w_k v[off_k], so
 *   g vol[off_k] += w_k g out                       (a scatter: points may collide)
 *   g pix_x = sum_ch g out_ch sum_k v_k (dx_k ? +1 : -1) wy_k wz_k   (and likewise y, z)
 *   g coord = (d pix / d coord) g pix.
 * The points are split into GS_CHUNKS fixed chunks (threads take whole chunks); chunk 0 adds
 * into g vol directly, chunk b > 0 into a private buffer, and the buffers are added to g vol
 * in chunk order at the end: no atomics, and the same sums whatever the thread count. The
 * grid gradient of a point is written by the chunk that owns the point. */
static void sample_backward(hg_ctx *c, const gs_args *a, const hg_tensor *vol, const hg_tensor *pts,
                            const hg_tensor *gout, hg_tensor *gvol, hg_tensor *gpts) {
    const int64_t NP = a->N * a->P, DHW = a->D * a->H * a->W, C = a->C;
    const int64_t vol_numel = a->N * C * DHW;
    int n_chunks = NP >= 4096 ? GS_CHUNKS : 1; /* a function of the sizes alone */
    const bool simd = simd_on(vol, a);
    (void)simd; /* unused where there is no vector path */
    size_t mark = hg_arena_mark(c->scratch);
    void *priv = NULL;
    if (gvol && n_chunks > 1) {
        /* beyond the cap (or if scratch is short) the scatter runs as one chunk instead */
        size_t bytes = (size_t)vol_numel * hg_dtype_size(vol->dtype) * (size_t)(n_chunks - 1);
        if (bytes > GS_PRIVATE_BYTES_MAX || !(priv = hg_arena_calloc(c->scratch, bytes))) n_chunks = 1;
    }
    HG_DISPATCH(vol->dtype, {
        const real *v = vol->data, *q = pts->data, *go = gout->data;
        real *gv = gvol ? gvol->data : NULL, *gq = gpts ? gpts->data : NULL;
        real *bufs = priv;
        _Pragma("omp parallel")
        {
            _Pragma("omp for schedule(static)")
            for (int chunk = 0; chunk < n_chunks; chunk++) {
                real *acc_v = !gv ? NULL : chunk == 0 ? gv : bufs + (int64_t)(chunk - 1) * vol_numel;
                const int64_t np0 = NP * chunk / n_chunks, np1 = NP * (chunk + 1) / n_chunks;
                for (int64_t np = np0; np < np1; np++) {
                    const int64_t n = np / a->P, p = np % a->P;
#ifdef GS_SIMD
                    if (simd && np + 8 <= np1 && (np + 7) / a->P == n &&
                        backward8_f32(a, (const float *)v + n * C * DHW, (const float *)q + np * 3,
                                      (const float *)go + n * a->out_sN + p * a->out_sP,
                                      acc_v ? (float *)acc_v + n * C * DHW : NULL,
                                      gq ? (float *)gq + np * 3 : NULL)) {
                        np += 7; /* the 8 points done */
                        continue;
                    }
#endif
                    tri_point t;
                    RESOLVE_POINT(real, a, q, n, p, &t);
                    const real *vn = v + n * C * DHW, *gon = go + n * a->out_sN + p * a->out_sP;
                    /* d w_k / d pix along x, y, z: (dx ? +1 : -1) wy wz, and likewise */
                    double dwx[8], dwy[8], dwz[8];
                    for (int k = 0; k < 8; k++) {
                        const int dx = k & 1, dy = k >> 1 & 1, dz = k >> 2;
                        dwx[k] = (dx ? 1 : -1) * t.wy[dy] * t.wz[dz];
                        dwy[k] = (dy ? 1 : -1) * t.wx[dx] * t.wz[dz];
                        dwz[k] = (dz ? 1 : -1) * t.wx[dx] * t.wy[dy];
                    }
                    double gix = 0, giy = 0, giz = 0;
                    for (int64_t ch = 0; ch < C; ch++) {
                        const double g = gon[ch * a->out_sC];
                        const real *vc = vn + ch * DHW;
                        real *gvc = acc_v ? acc_v + (n * C + ch) * DHW : NULL;
                        for (int k = 0; k < 8; k++) {
                            if (!(t.inside >> k & 1)) continue;
                            if (gvc) gvc[t.off[k]] += (real)(t.w[k] * g);
                            if (gq) {
                                const double vg = vc[t.off[k]] * g;
                                gix += vg * dwx[k];
                                giy += vg * dwy[k];
                                giz += vg * dwz[k];
                            }
                        }
                    }
                    if (gq) {
                        real *gp = gq + (n * a->P + p) * 3;
                        gp[0] += (real)(t.mx * gix);
                        gp[1] += (real)(t.my * giy);
                        gp[2] += (real)(t.mz * giz);
                    }
                }
            }
            /* implicit barrier: every private buffer is complete */
            if (bufs) {
                _Pragma("omp for schedule(static)")
                for (int64_t i = 0; i < vol_numel; i++) {
                    real s = 0;
                    for (int b = 0; b < n_chunks - 1; b++) s += bufs[(int64_t)b * vol_numel + i];
                    gv[i] += s;
                }
            }
        }
    });
    hg_arena_release(c->scratch, mark);
}

static int check_sampling(const char *op, const hg_tensor *vol, const hg_tensor *pts, int pts_ndim,
                          const char *pts_desc, hg_padding pad) {
    char s[96], s2[96];
    if (vol->ndim != 5)
        return hg_fail("%s: input must be (N,C,D,H,W), got shape %s", op, hg_tensor_shape_str(vol, s, sizeof s));
    if (pts->ndim != pts_ndim || pts->shape[0] != vol->shape[0] || pts->shape[pts_ndim - 1] != 3)
        return hg_fail("%s: %s must be %s with N = %lld, got shape %s (input %s)", op,
                       pts_ndim == 5 ? "grid" : "pts", pts_desc, (long long)vol->shape[0],
                       hg_tensor_shape_str(pts, s, sizeof s), hg_tensor_shape_str(vol, s2, sizeof s2));
    if (pts->dtype != vol->dtype)
        return hg_fail("%s: input is %s, %s is %s", op, hg_dtype_name(vol->dtype),
                       pts_ndim == 5 ? "grid" : "pts", hg_dtype_name(pts->dtype));
    if (vol->shape[2] < 1 || vol->shape[3] < 1 || vol->shape[4] < 1)
        return hg_fail("%s: input has an empty spatial dimension %s", op, hg_tensor_shape_str(vol, s, sizeof s));
    if (pad != HG_PAD_ZEROS && pad != HG_PAD_BORDER)
        return hg_fail("%s: unknown padding mode %d", op, (int)pad);
    return 0;
}

static hg_tensor *sample(hg_ctx *c, hg_op op, const char *name, hg_tensor *vol, hg_tensor *pts, gs_args *a,
                         hg_tensor *out) {
    if (!out) return NULL;
    a->mult_x = unnormalize_mult(a->W, a->align_corners);
    a->mult_y = unnormalize_mult(a->H, a->align_corners);
    a->mult_z = unnormalize_mult(a->D, a->align_corners);
    if (!sample_forward(a, vol, pts, out)) {
        hg_fail("%s: the %s has NaN or Inf coordinates", name, op == HG_OP_GRID_SAMPLE3D ? "grid" : "point list");
        return NULL;
    }
    return hg_record(c, op, out, 2, (hg_tensor *[]){vol, pts}, a);
}

/* input (N,C,D,H,W), grid (N,Do,Ho,Wo,3) -> (N,C,Do,Ho,Wo) */
hg_tensor *hg_grid_sample3d(hg_ctx *c, hg_tensor *input, hg_tensor *grid, bool align_corners, hg_padding pad) {
    if (!input || !grid) return NULL;
    if (check_sampling("grid_sample3d", input, grid, 5, "(N,Do,Ho,Wo,3)", pad)) return NULL;
    gs_args *a = hg_alloc(c, sizeof *a);
    if (!a) return NULL;
    const int64_t N = input->shape[0], C = input->shape[1];
    const int64_t P = grid->shape[1] * grid->shape[2] * grid->shape[3];
    *a = (gs_args){N, C, input->shape[2], input->shape[3], input->shape[4], P,
                   C * P, 1, P, align_corners, pad, 0, 0, 0};
    hg_tensor *out = hg_out(c, input->dtype, HG_SHAPE(N, C, grid->shape[1], grid->shape[2], grid->shape[3]));
    return sample(c, HG_OP_GRID_SAMPLE3D, "grid_sample3d", input, grid, a, out);
}

/* vol (N,C,D,H,W), pts (N,P,3) -> (N,P,C) */
hg_tensor *hg_sample_points3d(hg_ctx *c, hg_tensor *vol, hg_tensor *pts, bool align_corners, hg_padding pad) {
    if (!vol || !pts) return NULL;
    if (check_sampling("sample_points3d", vol, pts, 3, "(N,P,3)", pad)) return NULL;
    gs_args *a = hg_alloc(c, sizeof *a);
    if (!a) return NULL;
    const int64_t N = vol->shape[0], C = vol->shape[1], P = pts->shape[1];
    *a = (gs_args){N, C, vol->shape[2], vol->shape[3], vol->shape[4], P,
                   P * C, C, 1, align_corners, pad, 0, 0, 0};
    hg_tensor *out = hg_out(c, vol->dtype, HG_SHAPE(N, P, C));
    return sample(c, HG_OP_SAMPLE_POINTS3D, "sample_points3d", vol, pts, a, out);
}

/* The backward of both sampling ops (they differ only in the output strides kept in gs_args). */
void hg_grid_sample3d_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *gvol = hg_grad(c, n->in[0]), *gpts = hg_grad(c, n->in[1]);
    if (!gvol && !gpts) return;
    sample_backward(c, n->params, n->in[0], n->in[1], n->out->grad, gvol, gpts);
}

/* ---- affine_grid3d, identity_grid3d ----------------------------------------------------- */

/* Normalized coordinate of voxel i of n along an axis, as PyTorch's linspace_from_neg_one:
 * linspace(-1, 1, n) (computed from both ends, in the output precision), scaled by (n-1)/n
 * without align_corners; a single voxel sits at 0. */
#define BASE_COORD(real, i, n, align)                                                          \
    ({                                                                                         \
        real v_;                                                                               \
        if ((n) <= 1) v_ = 0;                                                                  \
        else {                                                                                 \
            const real step_ = (real)2 / (real)((n) - 1);                                      \
            v_ = (i) < (n) / 2 ? (real)-1 + step_ * (real)(i) : (real)1 - step_ * (real)((n) - (i) - 1); \
            if (!(align)) v_ = v_ * (real)((n) - 1) / (real)(n);                               \
        }                                                                                      \
        v_;                                                                                    \
    })

typedef struct affine_saved { int64_t D, H, W; bool align_corners; } affine_saved;

static int check_grid_size(const char *op, int64_t D, int64_t H, int64_t W) {
    if (D < 1 || H < 1 || W < 1 || D > (1 << 20) || H > (1 << 20) || W > (1 << 20))
        return hg_fail("%s: grid size %lld x %lld x %lld is not valid", op, (long long)D,
                       (long long)H, (long long)W);
    return 0;
}

/* theta (N,3,4) -> grid (N,D,H,W,3): grid[n,d,h,w,i] = theta[n,i,:] . (x_w, y_h, z_d, 1). */
hg_tensor *hg_affine_grid3d(hg_ctx *c, hg_tensor *theta, int64_t D, int64_t H, int64_t W, bool align_corners) {
    if (!theta) return NULL;
    char s[96];
    if (theta->ndim != 3 || theta->shape[1] != 3 || theta->shape[2] != 4) {
        hg_fail("affine_grid3d: theta must be (N,3,4), got shape %s", hg_tensor_shape_str(theta, s, sizeof s));
        return NULL;
    }
    if (check_grid_size("affine_grid3d", D, H, W)) return NULL;
    const int64_t N = theta->shape[0];
    hg_tensor *grid = hg_out(c, theta->dtype, HG_SHAPE(N, D, H, W, 3));
    affine_saved *sv = hg_alloc(c, sizeof *sv);
    if (!grid || !sv) return NULL;
    HG_DISPATCH(theta->dtype, {
        const real *th = theta->data;
        real *g = grid->data;
        _Pragma("omp parallel for collapse(2) schedule(static)")
        for (int64_t n = 0; n < N; n++)
            for (int64_t d = 0; d < D; d++) {
                const real *t = th + n * 12;
                const real z = BASE_COORD(real, d, D, align_corners);
                for (int64_t h = 0; h < H; h++) {
                    const real y = BASE_COORD(real, h, H, align_corners);
                    real *row = g + (((n * D + d) * H + h) * W) * 3;
                    for (int64_t w = 0; w < W; w++) {
                        const real x = BASE_COORD(real, w, W, align_corners);
                        for (int i = 0; i < 3; i++)
                            row[w * 3 + i] = t[i * 4 + 0] * x + t[i * 4 + 1] * y + t[i * 4 + 2] * z + t[i * 4 + 3];
                    }
                }
            }
    });
    *sv = (affine_saved){D, H, W, align_corners};
    return hg_record(c, HG_OP_AFFINE_GRID3D, grid, 1, &theta, sv);
}

/* grid = base theta^T, so g theta[n,i,k] = sum_p g grid[n,p,i] base[p,k] with base = (x,y,z,1). */
void hg_affine_grid3d_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *theta = n->in[0], *gtheta = hg_grad(c, theta);
    if (!gtheta) return;
    const affine_saved *sv = n->params;
    const int64_t N = theta->shape[0], D = sv->D, H = sv->H, W = sv->W;
    const bool align = sv->align_corners;
    HG_DISPATCH(theta->dtype, {
        const real *gg = n->out->grad->data;
        real *gt = gtheta->data;
        /* per plane d its 12 sums, added in plane order (the same whatever the threads) */
        size_t mark = hg_arena_mark(c->scratch);
        double *plane = hg_arena_alloc(c->scratch, sizeof(double) * 12 * (size_t)D);
        if (!plane) return;
        for (int64_t b = 0; b < N; b++) {
            _Pragma("omp parallel for schedule(static)")
            for (int64_t d = 0; d < D; d++) {
                double *acc = plane + 12 * d;
                for (int k = 0; k < 12; k++) acc[k] = 0;
                const double z = BASE_COORD(real, d, D, align);
                for (int64_t h = 0; h < H; h++) {
                    const double y = BASE_COORD(real, h, H, align);
                    const real *row = gg + (((b * D + d) * H + h) * W) * 3;
                    for (int64_t w = 0; w < W; w++) {
                        const double x = BASE_COORD(real, w, W, align);
                        for (int i = 0; i < 3; i++) {
                            const double g = row[w * 3 + i];
                            acc[i * 4 + 0] += g * x;
                            acc[i * 4 + 1] += g * y;
                            acc[i * 4 + 2] += g * z;
                            acc[i * 4 + 3] += g;
                        }
                    }
                }
            }
            double acc[12] = {0};
            for (int64_t d = 0; d < D; d++)
                for (int k = 0; k < 12; k++) acc[k] += plane[12 * d + k];
            for (int k = 0; k < 12; k++) gt[b * 12 + k] += (real)acc[k];
        }
        hg_arena_release(c->scratch, mark);
    });
}

/* (1,D,H,W,3): grid[0,d,h,w] = (x_w, y_h, z_d), what affine_grid gives for the identity. */
hg_tensor *hg_identity_grid3d(hg_ctx *c, hg_dtype dt, int64_t D, int64_t H, int64_t W, bool align_corners) {
    if (check_grid_size("identity_grid3d", D, H, W)) return NULL;
    if (dt != HG_F32 && dt != HG_F64) { hg_fail("identity_grid3d: unknown dtype %d", (int)dt); return NULL; }
    hg_tensor *grid = hg_out(c, dt, HG_SHAPE(1, D, H, W, 3));
    if (!grid) return NULL;
    HG_DISPATCH(dt, {
        real *g = grid->data;
        _Pragma("omp parallel for schedule(static)")
        for (int64_t d = 0; d < D; d++)
            for (int64_t h = 0; h < H; h++)
                for (int64_t w = 0; w < W; w++) {
                    real *e = g + ((d * H + h) * W + w) * 3;
                    e[0] = BASE_COORD(real, w, W, align_corners);
                    e[1] = BASE_COORD(real, h, H, align_corners);
                    e[2] = BASE_COORD(real, d, D, align_corners);
                }
    });
    return grid;
}
