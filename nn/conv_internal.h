/* Private to nn/conv*.c: the correlation geometry shared by the portable im2col + GEMM
 * kernels (conv.c, conv_kernels.h) and the AVX-512 direct kernels (conv_avx512.c). */
#ifndef HG_CONV_INTERNAL_H
#define HG_CONV_INTERNAL_H
#include <stdbool.h>
#include <stdint.h>
#include "../tensor/tensor.h"

/* One correlation: x (N, cin, D, H, W) -> y (N, cout, Do, Ho, Wo), weight (cout, cin_g, k):
 *   y[n, co, o] = sum_{ci in co's group, k} w[co, ci, k] x[n, ci, o * s - p + k] */
typedef struct conv_geom {
    int64_t N, groups;
    int64_t cin, D, H, W;
    int64_t cout, Do, Ho, Wo;
    int64_t kd, kh, kw;
    int64_t sd, sh, sw;
    int64_t pd, ph, pw;
} conv_geom;

/* AVX-512 direct kernels (float32, any stride, kernel > 1x1x1, cout_g a multiple of 8 for
 * gather / 4 for weight_grad). conv_avx512_usable() says whether this CPU and geometry can take them. */
bool conv_avx512_usable(const conv_geom *g, bool weight_grad);
/* y = beta y + conv(x, w) */
int conv_gather_avx512(const conv_geom *g, const float *x, const float *w, float *y, float beta,
                       arena *scratch);
/* gx += d/dx of sum(gy * conv(x, w)) for a strided g, all phases from one padded gy */
int conv_input_grad_avx512(const conv_geom *g, const float *gy, const float *w, float *gx,
                           arena *scratch);
/* gw += d/dw of sum(gy * conv(x, w)) */
int conv_weight_grad_avx512(const conv_geom *g, const float *x, const float *gy, float *gw,
                            arena *scratch);

/* Threads for a kernel of `flops` work (OpenMP, outputs split between threads): 1 by default,
 * HG_CONV_THREADS=n or hg_conv_set_threads(n) for more (n <= 0: back to the default); 1 for
 * small work whatever the setting. */
int conv_threads(double flops);
void hg_conv_set_threads(int n);

/* Switch the AVX-512 kernels off (false) or back on where supported (true); for tests and
 * benchmarks comparing both paths. The environment variable HG_CONV_SIMD=0 does the same. */
void hg_conv_use_simd(bool on);
/* How many AVX-512 kernel runs so far (tests check that the fast path really ran). */
int64_t conv_avx512_calls(void);

#endif
