/* Speed of conv3d / conv_transpose3d on the U-Net's shapes (REFERENCE.md section 1), float32,
 * batch 1, against raw OpenBLAS sgemm measured in the same run.
 *   sgemm_gflops                   cblas_sgemm 2048^3
 *   conv3d_<cin>x<cout>[s2|_1x1]_<size>_{fwd,bwd}_gflops   one layer, one thread; bwd = input + weight
 *                                  gradients (2x the forward's FLOPs), except the first layer
 *                                  (1 input channel), whose input needs no gradient
 *   conv_transpose3d_bspline_{fwd,bwd}_{ms,gflops}  the B-spline field: 3 ch, groups 3,
 *                                  10^3 -> 73^3, kernel 29, stride 8 (bwd: to the control points
 *                                  only, the kernel is a constant)
 *   conv3d_suite_gflops            forward + backward of every conv of the U-Net at 64^3 (with
 *                                  multiplicity), total FLOPs / total time, one thread
 *                                  (conv3d_suite_fwd_s / _bwd_s: its seconds)
 *   conv3d_suite_mt_gflops         the same with OpenMP's thread count (OMP_NUM_THREADS, the
 *                                  conv kernels' default, see conv_internal.h), wall time
 * One-thread figures use the thread's CPU time (see now()), the _mt ones wall time.
 * HG_BENCH_VERBOSE=1 prints every layer of the suite to stderr. Run with
 * OPENBLAS_NUM_THREADS=1 (make bench does). */
#include <cblas.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "nn/nn.h"
#include "nn/conv_internal.h" /* hg_conv_set_threads */

/* Single-thread figures are timed in the thread's CPU time, so that other processes on a
 * shared machine (time slicing) do not count; with more threads, wall time. On a quiet
 * machine the two agree. */
static bool wall_clock;
static double now(void) {
    struct timespec t;
    clock_gettime(wall_clock ? CLOCK_MONOTONIC : CLOCK_THREAD_CPUTIME_ID, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static void die(const char *what) {
    fprintf(stderr, "bench_conv: %s: %s\n", what, hg_error());
    exit(1);
}

static double sgemm_gflops(void) {
    const int n = 2048;
    float *a = malloc(sizeof(float) * n * n), *b = malloc(sizeof(float) * n * n),
          *c = malloc(sizeof(float) * n * n);
    for (int i = 0; i < n * n; i++) a[i] = (float)(i % 7) * 0.1f, b[i] = (float)(i % 5) * 0.1f;
    double best = 1e30;
    for (int r = 0; r < 3; r++) {
        double t0 = now();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, n, n, n, 1, a, n, b, n, 0, c, n);
        double t = now() - t0;
        if (t < best) best = t;
    }
    free(a), free(b), free(c);
    return 2.0 * n * n * n / best * 1e-9;
}

typedef struct layer {
    int cin, cout, k, stride, size; /* size: input D = H = W */
    int count;                      /* times it appears in the U-Net forward */
    bool input_grad;                /* does the U-Net need d/dx of it */
} layer;

static double layer_flops(const layer *l) {
    double so = l->size / l->stride;
    return 2.0 * l->cin * l->cout * pow(l->k, 3) * so * so * so;
}

typedef struct timing { double fwd, bwd; } timing;

/* Best of `reps` forward and backward times of one layer. */
static timing time_layer(hg_ctx *c, hg_arena *ar, hg_rng *r, const layer *l, int reps) {
    size_t mark = hg_arena_mark(ar);
    hg_tensor *x = hg_tensor_new(ar, HG_F32, HG_SHAPE(1, l->cin, l->size, l->size, l->size));
    hg_tensor *w = hg_tensor_new(ar, HG_F32, HG_SHAPE(l->cout, l->cin, l->k, l->k, l->k));
    if (!x || !w) die("alloc");
    hg_tensor_uniform(x, r, -1, 1);
    hg_init_kaiming_uniform(w, r, (int64_t)l->cin * l->k * l->k * l->k);
    if (hg_tensor_requires_grad(ar, w) || (l->input_grad && hg_tensor_requires_grad(ar, x))) die("grad");
    hg_conv_args a = HG_CONV_ARGS(l->stride, l->k / 2);
    timing best = {1e30, 1e30};
    for (int i = 0; i < reps; i++) {
        double t0 = now();
        hg_tensor *y = hg_conv3d(c, x, w, NULL, a);
        double t1 = now();
        if (!y) die("conv3d");
        hg_tensor *seed = hg_tensor_new(c->step, HG_F32, y->ndim, y->shape);
        if (!seed) die("seed");
        hg_tensor_fill(seed, 1e-3);
        double t2 = now();
        if (hg_backward_with(c, y, seed)) die("backward");
        double t3 = now();
        best.fwd = fmin(best.fwd, t1 - t0);
        best.bwd = fmin(best.bwd, t3 - t2);
        hg_ctx_reset(c);
    }
    hg_arena_release(ar, mark);
    return best;
}

int main(void) {
    hg_ctx *c = hg_ctx_new(0, 0);
    hg_arena *ar = hg_arena_new("bench", (size_t)1 << 32);
    if (!c || !ar) die("context");
    hg_rng r;
    hg_rng_seed(&r, 1);
    printf("sgemm_gflops: %.1f GFLOP/s\n", sgemm_gflops());
    /* Everything on one thread (as sgemm and PyTorch's reference figures), except the last
     * suite pass. */
    const int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    hg_conv_set_threads(1);

    /* The U-Net's convs at 64^3, base 16 (torch_step.py), with their multiplicity. */
    static const layer unet[] = {
        {1, 16, 3, 1, 64, 1, false},  /* c1_1 */
        {16, 16, 3, 1, 64, 2, true},  /* c1_2, lc1 */
        {16, 32, 3, 2, 64, 1, true},  /* c2 */
        {32, 32, 3, 1, 32, 2, true},  /* n2 twice */
        {32, 64, 3, 2, 32, 1, true},  /* c3 */
        {64, 64, 3, 1, 16, 2, true},  /* n3 twice */
        {64, 128, 3, 2, 16, 1, true}, /* c4 */
        {128, 128, 3, 1, 8, 2, true}, /* n4 twice */
        {128, 256, 3, 2, 8, 1, true}, /* c5 */
        {256, 256, 3, 1, 4, 2, true}, /* n5 twice */
        {256, 128, 3, 1, 8, 1, true}, /* l0u (after upsampling) */
        {128, 128, 1, 1, 8, 1, true}, /* l0 */
        {256, 256, 3, 1, 8, 1, true}, /* l1c */
        {256, 128, 1, 1, 8, 1, true}, /* l1 */
        {128, 64, 3, 1, 16, 1, true}, /* l1u */
        {128, 128, 3, 1, 16, 1, true}, /* l2c */
        {128, 64, 1, 1, 16, 1, true}, /* l2 */
        {64, 32, 3, 1, 32, 1, true},  /* l2u */
        {64, 64, 3, 1, 32, 1, true},  /* l3c */
        {64, 32, 1, 1, 32, 1, true},  /* l3 */
        {32, 16, 3, 1, 64, 1, true},  /* l3u */
        {32, 32, 3, 1, 64, 1, true},  /* l4c */
        {32, 3, 1, 1, 64, 1, true},   /* l4 */
        {128, 3, 1, 1, 16, 1, true},  /* ds2 */
        {64, 3, 1, 1, 32, 1, true},   /* ds3 */
    };
    const int n_unet = sizeof unet / sizeof unet[0];

    /* Single layers (best of 2). */
    static const int shown[] = {0, 1, 2, 3, 21, 5, 15, 12, 9, 22, 11};
    for (size_t i = 0; i < sizeof shown / sizeof shown[0]; i++) {
        const layer *l = &unet[shown[i]];
        timing t = time_layer(c, ar, &r, l, 2);
        double f = layer_flops(l);
        char name[64];
        snprintf(name, sizeof name, "conv3d_%dx%d%s_%d", l->cin, l->cout,
                 l->k == 1 ? "_1x1" : l->stride == 2 ? "s2" : "", l->size);
        printf("%s_fwd_gflops: %.1f GFLOP/s\n", name, f / t.fwd * 1e-9);
        printf("%s_bwd_gflops: %.1f GFLOP/s\n", name, (l->input_grad ? 2 : 1) * f / t.bwd * 1e-9);
    }

    /* The B-spline field. */
    {
        size_t mark = hg_arena_mark(ar);
        double k1[32] = {0}, tmp[32];
        int L = 8;
        for (int i = 0; i < 8; i++) k1[i] = 1;
        for (int o = 0; o < 3; o++) {
            memset(tmp, 0, sizeof tmp);
            for (int i = 0; i < L; i++)
                for (int j = 0; j < 8; j++) tmp[i + j] += k1[i] / 8;
            L += 7;
            memcpy(k1, tmp, sizeof tmp);
        }
        hg_tensor *w = hg_tensor_new(ar, HG_F32, HG_SHAPE(3, 1, L, L, L));
        for (int ch = 0; ch < 3; ch++)
            for (int i = 0; i < L; i++)
                for (int j = 0; j < L; j++)
                    for (int l = 0; l < L; l++)
                        hg_tensor_set(w, ((ch * L + i) * L + j) * L + l, k1[i] * k1[j] * k1[l]);
        hg_tensor *x = hg_tensor_new(ar, HG_F32, HG_SHAPE(1, 3, 10, 10, 10));
        hg_tensor_uniform(x, &r, -1, 1);
        if (hg_tensor_requires_grad(ar, x)) die("grad");
        hg_conv_args a = {{8, 8, 8}, {14, 14, 14}, {0, 0, 0}, 3};
        double bf = 1e30, bb = 1e30;
        for (int i = 0; i < 2; i++) {
            double t0 = now();
            hg_tensor *y = hg_conv_transpose3d(c, x, w, NULL, a);
            double t1 = now();
            if (!y) die("conv_transpose3d");
            hg_tensor *seed = hg_tensor_new(c->step, HG_F32, y->ndim, y->shape);
            hg_tensor_fill(seed, 1e-3);
            double t2 = now();
            if (hg_backward_with(c, y, seed)) die("backward");
            double t3 = now();
            bf = fmin(bf, t1 - t0), bb = fmin(bb, t3 - t2);
            hg_ctx_reset(c);
        }
        /* useful work: every control point times every tap, 2 FLOPs (the depthwise loops skip
         * taps that fall outside the 73^3 output, so this slightly overstates) */
        double f = 2.0 * 3 * 1000 * (double)L * L * L;
        printf("conv_transpose3d_bspline_fwd_ms: %.1f ms\n", bf * 1e3);
        printf("conv_transpose3d_bspline_bwd_ms: %.1f ms\n", bb * 1e3);
        printf("conv_transpose3d_bspline_fwd_gflops: %.1f GFLOP/s\n", f / bf * 1e-9);
        printf("conv_transpose3d_bspline_bwd_gflops: %.1f GFLOP/s\n", f / bb * 1e-9);
        hg_arena_release(ar, mark);
    }

    /* The whole U-Net's conv work, forward + backward, each layer once per appearance: on one
     * thread, then with OpenMP's thread count (the kernels split their outputs). */
    const bool verbose = getenv("HG_BENCH_VERBOSE") != NULL;
    for (int pass = 0; pass < 2; pass++) {
        omp_set_num_threads(pass == 0 ? 1 : threads);
        hg_conv_set_threads(pass == 0 ? 1 : threads);
        wall_clock = pass == 1;
        double flops = 0, fwd_flops = 0, fwd_secs = 0, bwd_secs = 0;
        for (int i = 0; i < n_unet; i++) {
            const layer *l = &unet[i];
            for (int k = 0; k < l->count; k++) {
                timing t = time_layer(c, ar, &r, l, 1);
                double f = layer_flops(l);
                fwd_flops += f;
                flops += f * (l->input_grad ? 3 : 2);
                fwd_secs += t.fwd;
                bwd_secs += t.bwd;
                if (verbose)
                    fprintf(stderr, "  %3d->%-3d k%d s%d %2d^3: fwd %6.1f ms  bwd %6.1f ms\n", l->cin,
                            l->cout, l->k, l->stride, l->size, t.fwd * 1e3, t.bwd * 1e3);
            }
        }
        const char *tag = pass == 0 ? "" : "_mt";
        if (pass == 0) printf("conv3d_suite_fwd_gflop: %.1f GFLOP\n", fwd_flops * 1e-9);
        else printf("conv3d_suite_mt_threads: %d threads\n", threads);
        printf("conv3d_suite%s_fwd_s: %.3f s\n", tag, fwd_secs);
        printf("conv3d_suite%s_bwd_s: %.3f s\n", tag, bwd_secs);
        printf("conv3d_suite%s_gflops: %.1f GFLOP/s\n", tag, flops / (fwd_secs + bwd_secs) * 1e-9);
    }
    omp_set_num_threads(threads);
    hg_conv_set_threads(0);
    wall_clock = false;
    hg_arena_free(ar);
    hg_ctx_free(c);
    return 0;
}
