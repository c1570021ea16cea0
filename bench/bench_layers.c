/* Speed of the volumetric and graph layers on the shapes the valve models use, float32, best
 * of several runs:
 *   grid_sample_64c3_{fwd,bwd,fwd_bwd}_ms   one scaling-and-squaring step: a (1,3,64^3) field
 *                                  sampled at identity + field (align_corners, zeros); bwd
 *                                  = gradients to both the field and the grid
 *   grid_sample_squaring_s7_fwd_bwd_ms  7 such steps (d = d + grid_sample(d, id + d)), forward
 *                                  and backward through the tape
 *   sample_points_19k_c224_fwd_bwd_ms   features (1,224,32^3) sampled at 19086 points, both grads
 *   instance_norm_16c_64_fwd_bwd_ms      (1,16,64^3), no affine
 *   graph_conv_19k_227x128_fwd_bwd_ms    19086 nodes, ~57k edges, 227 -> 128, all gradients
 * Run with OPENBLAS_NUM_THREADS=1 (make bench does); OpenMP uses OMP_NUM_THREADS. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "nn/nn.h"

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static void die(const char *what) {
    fprintf(stderr, "bench_layers: %s: %s\n", what, hg_error());
    exit(1);
}

static void seed_ones(hg_ctx *c, hg_tensor *out) {
    hg_tensor *s = hg_tensor_new(c->step, out->dtype, out->ndim, out->shape);
    if (!s) die("seed");
    hg_tensor_fill(s, 1.0);
    if (hg_backward_with(c, out, s)) die("backward");
}

typedef struct best { double fwd, bwd, total; } best;
static void keep_best(best *b, double f, double w) {
    if (f < b->fwd) b->fwd = f;
    if (w < b->bwd) b->bwd = w;
    if (f + w < b->total) b->total = f + w;
}

int main(void) {
    hg_ctx *c = hg_ctx_new(0, 0);
    hg_arena *p = hg_arena_new("bench", (size_t)2 << 30);
    if (!c || !p) die("context");
    hg_rng r;
    hg_rng_seed(&r, 1);
    const int reps = 5;

    /* grid_sample: one squaring step on a 64^3 x 3 field of ~1 voxel displacements */
    {
        const int64_t S = 64;
        hg_tensor *d = hg_tensor_new(p, HG_F32, HG_SHAPE(1, 3, S, S, S));
        hg_tensor_uniform(d, &r, -0.03, 0.03);
        hg_tensor *id = hg_identity_grid3d(c, HG_F32, S, S, S, true);
        hg_tensor *idp = hg_tensor_copy(p, id);
        hg_tensor *grid = hg_tensor_new(p, HG_F32, HG_SHAPE(1, S, S, S, 3));
        for (int64_t i = 0; i < S * S * S; i++)
            for (int k = 0; k < 3; k++)
                hg_tensor_set(grid, i * 3 + k, hg_tensor_get(idp, i * 3 + k) + hg_tensor_get(d, k * S * S * S + i));
        if (hg_tensor_requires_grad(p, d) || hg_tensor_requires_grad(p, grid)) die("requires_grad");
        best b = {1e30, 1e30, 1e30};
        for (int it = 0; it < reps + 1; it++) {
            hg_ctx_reset(c);
            double t0 = now();
            hg_tensor *out = hg_grid_sample3d(c, d, grid, true, HG_PAD_ZEROS);
            if (!out) die("grid_sample3d");
            double t1 = now();
            seed_ones(c, out);
            double t2 = now();
            if (it) keep_best(&b, t1 - t0, t2 - t1);
        }
        printf("grid_sample_64c3_fwd_ms: %.2f ms\n", 1e3 * b.fwd);
        printf("grid_sample_64c3_bwd_ms: %.2f ms\n", 1e3 * b.bwd);
        printf("grid_sample_64c3_fwd_bwd_ms: %.2f ms\n", 1e3 * b.total);

        /* 7 squarings through the tape: d <- d + grid_sample(d, id + d) (grid from the field's
         * channels: the permute is done here by hand, as the B-spline code must do too) */
        best s7 = {1e30, 1e30, 1e30};
        for (int it = 0; it < 3; it++) {
            hg_ctx_reset(c);
            hg_tensor *idc = hg_identity_grid3d(c, HG_F32, S, S, S, true);
            double t0 = now();
            hg_tensor *cur = d;
            for (int s = 0; s < 7; s++) {
                int perm[5] = {0, 2, 3, 4, 1};
                hg_tensor *dg = hg_permute(c, cur, perm);
                hg_tensor *g = hg_add(c, dg, idc);
                hg_tensor *smp = hg_grid_sample3d(c, cur, g, true, HG_PAD_ZEROS);
                cur = hg_add(c, cur, smp);
                if (!cur) die("squaring");
            }
            double t1 = now();
            seed_ones(c, cur);
            double t2 = now();
            if (it) keep_best(&s7, t1 - t0, t2 - t1);
        }
        printf("grid_sample_squaring_s7_fwd_bwd_ms: %.1f ms\n", 1e3 * s7.total);
    }

    /* sample_points: decoder features at the template's nodes */
    {
        hg_tensor *vol = hg_tensor_new(p, HG_F32, HG_SHAPE(1, 224, 32, 32, 32));
        hg_tensor *pts = hg_tensor_new(p, HG_F32, HG_SHAPE(1, 19086, 3));
        hg_tensor_uniform(vol, &r, -1, 1);
        hg_tensor_uniform(pts, &r, -0.9, 0.9);
        if (hg_tensor_requires_grad(p, vol) || hg_tensor_requires_grad(p, pts)) die("requires_grad");
        best b = {1e30, 1e30, 1e30};
        for (int it = 0; it < reps + 1; it++) {
            hg_ctx_reset(c);
            double t0 = now();
            hg_tensor *out = hg_sample_points3d(c, vol, pts, true, HG_PAD_ZEROS);
            if (!out) die("sample_points3d");
            double t1 = now();
            seed_ones(c, out);
            double t2 = now();
            if (it) keep_best(&b, t1 - t0, t2 - t1);
        }
        printf("sample_points_19k_c224_fwd_bwd_ms: %.2f ms\n", 1e3 * b.total);
    }

    /* instance norm at the U-Net's first level */
    {
        hg_tensor *x = hg_tensor_new(p, HG_F32, HG_SHAPE(1, 16, 64, 64, 64));
        hg_tensor_uniform(x, &r, -1, 1);
        if (hg_tensor_requires_grad(p, x)) die("requires_grad");
        best b = {1e30, 1e30, 1e30};
        for (int it = 0; it < reps + 1; it++) {
            hg_ctx_reset(c);
            double t0 = now();
            hg_tensor *out = hg_instance_norm3d(c, x, NULL, NULL, 1e-5);
            if (!out) die("instance_norm3d");
            double t1 = now();
            seed_ones(c, out);
            double t2 = now();
            if (it) keep_best(&b, t1 - t0, t2 - t1);
        }
        printf("instance_norm_16c_64_fwd_bwd_ms: %.2f ms\n", 1e3 * b.total);
    }

    /* graph conv: the GCN variant's first layer on a mesh-sized graph (~3 edges per node) */
    {
        const int64_t V = 19086, E = 3 * V, Fin = 227, Fout = 128;
        int64_t *e = hg_arena_alloc(p, sizeof(int64_t) * (size_t)(2 * E));
        for (int64_t k = 0; k < E; k++) {
            int64_t u = (int64_t)hg_rng_below(&r, (uint64_t)V);
            e[2 * k] = u;
            e[2 * k + 1] = (u + 1 + (int64_t)hg_rng_below(&r, 40)) % V; /* local, like a mesh */
        }
        hg_graph *g = hg_graph_from_edges(p, V, e, E);
        hg_tensor *x = hg_tensor_new(p, HG_F32, HG_SHAPE(V, Fin));
        hg_tensor *w0 = hg_tensor_new(p, HG_F32, HG_SHAPE(Fout, Fin)), *w1 = hg_tensor_new(p, HG_F32, HG_SHAPE(Fout, Fin));
        hg_tensor *b0 = hg_tensor_zeros(p, HG_F32, HG_SHAPE(Fout)), *b1 = hg_tensor_zeros(p, HG_F32, HG_SHAPE(Fout));
        if (!g || !x || !w0 || !w1 || !b0 || !b1) die("graph setup");
        hg_tensor_uniform(x, &r, -1, 1);
        hg_tensor_normal(w0, &r, 0, 0.01);
        hg_tensor_normal(w1, &r, 0, 0.01);
        hg_tensor *all[5] = {x, w0, b0, w1, b1};
        for (int k = 0; k < 5; k++) if (hg_tensor_requires_grad(p, all[k])) die("requires_grad");
        best b = {1e30, 1e30, 1e30};
        for (int it = 0; it < reps + 1; it++) {
            hg_ctx_reset(c);
            double t0 = now();
            hg_tensor *out = hg_graph_conv(c, g, x, w0, b0, w1, b1);
            if (!out) die("graph_conv");
            double t1 = now();
            seed_ones(c, out);
            double t2 = now();
            if (it) keep_best(&b, t1 - t0, t2 - t1);
        }
        printf("graph_conv_19k_227x128_fwd_bwd_ms: %.2f ms\n", 1e3 * b.total);
    }
    hg_ctx_free(c);
    hg_arena_free(p);
    return 0;
}
