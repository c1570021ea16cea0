/* Private to nn/conv*.c: the correlation geometry shared by the portable im2col + GEMM
 * kernels (conv.c, conv_kernels.h) and the AVX-512 direct kernels (conv_avx512.c). */
#ifndef HG_CONV_INTERNAL_H
#define HG_CONV_INTERNAL_H
#include <stdbool.h>
#include <stdint.h>
#include "../tensor/tensor.h"

/* One correlation: x (N, cin, D, H, W) -> y (N, cout, Do, Ho, Wo), weight (cout, cin_g, k):
 *   y[n, co, o] = sum_{ci in co's group, k} w[co, ci, k] x[n, ci, o * s - p + k] */
typedef struct hg_conv_geom {
    int64_t N, groups;
    int64_t cin, D, H, W;
    int64_t cout, Do, Ho, Wo;
    int64_t kd, kh, kw;
    int64_t sd, sh, sw;
    int64_t pd, ph, pw;
} hg_conv_geom;

/* AVX-512 direct kernels (float32, any stride, kernel > 1x1x1, cout_g a multiple of 8 for
 * gather / 4 for weight_grad). hg_conv_avx512_usable() says whether this CPU and geometry can take them. */
bool hg_conv_avx512_usable(const hg_conv_geom *g, bool weight_grad);
/* y = beta y + conv(x, w) */
int hg_conv_gather_avx512(const hg_conv_geom *g, const float *x, const float *w, float *y, float beta,
                          hg_arena *scratch);
/* gx += d/dx of sum(gy * conv(x, w)) for a strided g, all phases from one padded gy */
int hg_conv_input_grad_avx512(const hg_conv_geom *g, const float *gy, const float *w, float *gx,
                              hg_arena *scratch);
/* gw += d/dw of sum(gy * conv(x, w)) */
int hg_conv_weight_grad_avx512(const hg_conv_geom *g, const float *x, const float *gy, float *gw,
                               hg_arena *scratch);

/* The 64 channel products of Winograd F(2,3) (conv_winograd.h) with the AVX-512 register
 * tiles, float32; usable when cout is a multiple of 8 (and the CPU has AVX-512F).
 *   products:   M[xi] (cout, Tp) = U[xi] (cout, cin) @ V[xi] (cin, Tp), U packed by wino_pack
 *   products_t: dU[xi] (cout, cin) += Gy[xi] (cout, Tp) V[xi] (cin, Tp)^T
 * Tp a multiple of 16; each output is one thread's. */
bool hg_conv_avx512_wino_usable(int64_t cin, int64_t cout);
void hg_conv_avx512_wino_pack(const float *U, int64_t cout, int64_t cin, float *U8);
void hg_conv_avx512_wino_products(const float *U8, const float *V, float *M, int64_t cout, int64_t cin,
                                  int64_t Tp, int nt);
void hg_conv_avx512_wino_products_t(const float *Gy, const float *V, float *dU, int64_t cout, int64_t cin,
                                    int64_t Tp, int nt);
/* Fused Winograd F(2,3), float32 (conv_avx512.c): y = beta y + conv(x, w) in blocks of tiles
 * that go through the input transform, the products and the output transform in cache; for
 * the stride-1, padding-1 3x3x3 correlations with even output extents, Wo a multiple of 16,
 * cout a multiple of 8, one group (usable() says). U8 is the transformed weight, packed by
 * hg_conv_avx512_wino_pack. */
bool hg_conv_avx512_wino_fused_usable(const hg_conv_geom *g);
int hg_conv_avx512_wino_fused(const hg_conv_geom *g, const float *x, const float *U8, float *y, float beta,
                              hg_arena *scratch);
/* Its weight gradient's products: dU (64, cout, cin) += sum over tiles Gy[xi] V[xi]^T, for
 * the geometries above with cin 16, 32, 64 or 128 and cout a multiple of 16 (usable() says). */
bool hg_conv_avx512_wino_fused_wgrad_usable(const hg_conv_geom *g);
int hg_conv_avx512_wino_fused_wgrad(const hg_conv_geom *g, const float *x, const float *gy, float *dU,
                                    hg_arena *scratch);

/* Threads for a kernel of `flops` work (OpenMP, outputs split between threads): OpenMP's
 * count (omp_get_max_threads) by default, HG_CONV_THREADS=n or hg_conv_set_threads(n) for
 * another (n <= 0: back to the default); 1 for small work whatever the setting. */
int hg_conv_threads(double flops);
void hg_conv_set_threads(int n);

/* Switch the AVX-512 kernels off (false) or back on where supported (true); for tests and
 * benchmarks comparing both paths. The environment variable HG_CONV_SIMD=0 does the same. */
void hg_conv_use_simd(bool on);
/* Winograd F(2,3) for the stride-1 3x3x3 correlations (see conv.c). By default ("auto") the
 * fused float32 route runs where it applies (faster than the direct kernels there);
 * hg_conv_use_winograd(true) (HG_CONV_WINOGRAD=1) adds the slab route wherever F(2,3)
 * applies, and false (HG_CONV_WINOGRAD=0) switches both off; hg_conv_winograd_auto() goes back to the default. For tests and
 * benchmarks comparing it with the direct kernels. hg_conv_winograd_calls(): its runs so far. */
void hg_conv_use_winograd(bool on);
void hg_conv_winograd_auto(void);
int64_t hg_conv_winograd_calls(void);
/* How many AVX-512 kernel runs so far (tests check that the fast path really ran). */
int64_t hg_conv_avx512_calls(void);

#endif
