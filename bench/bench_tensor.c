/* Core-op speed: raw cblas_sgemm against the same product through hg_matmul (graph recording
 * on, inputs requiring grad), measured in the same run with the two interleaved so that noise
 * from a shared machine hits both alike; best of several runs. Also elementwise add
 * throughput (same-shape and broadcast). Prints one `name: value unit` per line. */
#include <cblas.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "tensor/rng.h"
#include "tensor/tensor.h"

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int fail(const char *what) {
    fprintf(stderr, "bench_tensor: %s: %s\n", what, hg_error());
    return 1;
}

int main(void) {
    enum { N = 2048, RUNS = 5 };
    hg_arena *a = hg_arena_new("bench", (size_t)1 << 30);
    hg_ctx *c = hg_ctx_new(0, 0);
    if (!a || !c) return fail("setup");
    hg_rng r;
    hg_rng_seed(&r, 1);
    hg_tensor *A = hg_tensor_new(a, HG_F32, HG_SHAPE(N, N)), *B = hg_tensor_new(a, HG_F32, HG_SHAPE(N, N));
    hg_tensor *C = hg_tensor_zeros(a, HG_F32, HG_SHAPE(N, N));
    if (!A || !B || !C) return fail("alloc");
    hg_tensor_uniform(A, &r, -1, 1);
    hg_tensor_uniform(B, &r, -1, 1);
    if (hg_tensor_requires_grad(a, A) || hg_tensor_requires_grad(a, B)) return fail("requires_grad");

    /* warm-up: page in C and the step arena's output block, let OpenBLAS start */
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, N, N, N, 1, A->data, N, B->data, N, 0, C->data, N);
    if (!hg_matmul(c, A, B)) return fail("hg_matmul");
    hg_ctx_reset(c);

    double best_raw = 1e30, best_eng = 1e30;
    for (int run = 0; run < RUNS; run++) {
        for (int which = 0; which < 2; which++) { /* alternate which goes first */
            bool engine = (which + run) % 2;
            double t0 = now();
            if (engine) {
                hg_tensor *y = hg_matmul(c, A, B);
                if (!y || !y->node) return fail("hg_matmul did not record its node");
            } else {
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, N, N, N, 1, A->data, N, B->data,
                            N, 0, C->data, N);
            }
            double t = now() - t0;
            hg_ctx_reset(c);
            if (engine && t < best_eng) best_eng = t;
            if (!engine && t < best_raw) best_raw = t;
        }
    }
    double flop = 2.0 * N * N * N;
    printf("sgemm_gflops: %.1f GFLOP/s\n", flop / best_raw * 1e-9);
    printf("engine_matmul_gflops: %.1f GFLOP/s\n", flop / best_eng * 1e-9);
    printf("engine_matmul_ratio: %.3f\n", best_raw / best_eng);

    /* elementwise (no recording): (2048, 2048) + (2048, 2048), and (2048, 2048) + (2048) broadcast; bytes = 2 reads + 1 write */
    hg_tensor *x = hg_detach(c, A), *bias = hg_tensor_new(a, HG_F32, HG_SHAPE(N));
    if (!x || !bias) return fail("alloc");
    hg_tensor_uniform(bias, &r, -1, 1);
    double best_add = 1e30, best_bc = 1e30;
    for (int run = 0; run < RUNS; run++) {
        size_t mark = hg_arena_mark(c->step);
        double t0 = now();
        hg_tensor *s = hg_add(c, x, B);
        double t1 = now();
        hg_tensor *bc = hg_add(c, x, bias);
        double t2 = now();
        if (!s || !bc) return fail("hg_add");
        hg_arena_release(c->step, mark);
        if (t1 - t0 < best_add) best_add = t1 - t0;
        if (t2 - t1 < best_bc) best_bc = t2 - t1;
    }
    double bytes = 3.0 * 4 * N * N;
    printf("elementwise_add_gbps: %.2f GB/s\n", bytes / best_add * 1e-9);
    printf("elementwise_bcast_add_gbps: %.2f GB/s\n", bytes / best_bc * 1e-9);
    hg_ctx_free(c);
    hg_arena_free(a);
    return 0;
}
