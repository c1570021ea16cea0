/* The cost of data parallelism (make MPI=1 bench: run under mpirun, docs/mpi.md): the
 * allreduce of the U-Net's flat gradient buffer (base 16: 7,124,560 floats, 28.5 MB) next to
 * a data-parallel training step at the paper's scale (64^3, U-Net + wARAP, 10,000 points each
 * way; one sample per rank, then the allreduce, the 1/N scaling and Adam, as cmd_train.c).
 *   mpi_ranks, mpi_grad_floats
 *   mpi_allreduce_s        median of 10 allreduces of the gradient buffer alone
 *   mpi_allreduce_gbps     its bus bandwidth, 2 (N-1)/N bytes / time (a ring's traffic)
 *   mpi_step_s             median data-parallel step (slowest rank), allreduce included
 *   mpi_step_allreduce_s   the allreduce inside those steps
 *   mpi_allreduce_share    allreduce / step */
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "apps/valve/dist.h"
#include "apps/valve/model.h"
#include "apps/valve/phantom.h"
#include "apps/valve/util.h"
#include "mesh/topology.h"
#include "tensor/optim.h"

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}
static double median(double *t, int n) {
    qsort(t, (size_t)n, sizeof t[0], cmp);
    return t[n / 2];
}
static double slowest(double t) { /* the job waits for its slowest rank */
    MPI_Allreduce(MPI_IN_PLACE, &t, 1, MPI_DOUBLE, MPI_MAX, MPI_COMM_WORLD);
    return t;
}
static int die(const char *what) {
    fprintf(stderr, "bench_mpi (rank %d): %s: %s\n", valve_dist_rank(), what, hg_error());
    valve_dist_abort(1);
}

int main(int argc, char **argv) {
    if (valve_dist_init(&argc, &argv)) return die("MPI");
    int rank = valve_dist_rank(), n = valve_dist_size();
    phantom_config pcfg;
    phantom_default_config(&pcfg);
    phantom_case pc;
    if (phantom_generate(&pcfg, 1 + (uint64_t)rank, &pc)) return die("phantom");
    valve_config cfg;
    valve_config_defaults(&cfg); /* unet + warap, 64^3, base 16, sigma 3, 7 squarings */
    cfg.points_wall = 4000;      /* 4000 + 3 x 2000 = 10,000 points each way */
    cfg.points_leaflet = 2000;
    valve_templates tpl;
    valve_model m;
    hg_rng r;
    hg_rng_seed(&r, 1);
    if (valve_templates_builtin(&tpl, 64, pc.image->affine, 10000) || valve_model_init(&m, &cfg, &tpl, &r))
        return die("model");
    hg_params *P = m.params;
    hg_adam *adam = hg_adam_new(P, cfg.lr);
    hg_ctx *c = hg_ctx_new(0, 0);
    if (!adam || !c) return die("setup");

    /* the allreduce alone, on a gradient-sized buffer */
    enum { REPS = 10, STEPS = 4 };
    float *g = P->grad;
    for (int64_t i = 0; i < P->numel; i++) g[i] = 1e-3f * (float)((i + rank) % 97);
    double ta[REPS];
    for (int k = 0; k < REPS; k++) {
        valve_dist_barrier();
        double t0 = valve_now();
        if (valve_dist_allreduce_sum(g, g, P->numel, HG_F32)) return die("allreduce");
        ta[k] = slowest(valve_now() - t0);
    }
    hg_params_zero_grad(P);

    valve_case cs = {0};
    cs.image = pc.image;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char name[64];
        snprintf(name, sizeof name, "%s_base", valve_components[k]);
        int64_t *map = NULL;
        cs.gt[k] = hg_mesh_extract_surface(pc.gt, hg_mesh_find_surface(pc.gt, name), &map);
        free(map);
    }
    double ts[STEPS], tr[STEPS];
    for (int s = 0; s < STEPS; s++) {
        valve_dist_barrier();
        double t0 = valve_now();
        valve_forward f;
        hg_tensor *gt[VALVE_N_COMP], *loss;
        if (valve_model_forward(c, &m, valve_image_tensor(c, cs.image), &r, &f) ||
            valve_gt_points(c, &cs, &cfg, &r, tpl.world_to_voxel, gt) || !(loss = valve_loss(c, &m, &f, gt, &r, NULL)) ||
            hg_backward(c, loss))
            return die("step");
        double t1 = valve_now();
        if (valve_dist_allreduce_sum(g, g, P->numel, HG_F32)) return die("allreduce");
        double t2 = valve_now();
        for (int64_t i = 0; i < P->numel; i++) g[i] /= (float)n;
        if (hg_adam_step(adam)) return die("adam");
        hg_params_zero_grad(P);
        hg_ctx_reset(c);
        ts[s] = slowest(valve_now() - t0);
        tr[s] = slowest(t2 - t1); /* includes waiting for the slowest rank's backward */
    }
    double a = median(ta, REPS), step = median(ts + 1, STEPS - 1), step_ar = median(tr + 1, STEPS - 1);
    if (rank == 0) {
        double bytes = 4.0 * (double)P->numel;
        printf("mpi_ranks: %d ranks\n", n);
        printf("mpi_grad_floats: %lld floats\n", (long long)P->numel);
        printf("mpi_allreduce_s: %.4f s\n", a);
        printf("mpi_allreduce_gbps: %.2f GB/s\n", n > 1 ? 2.0 * (n - 1) / n * bytes / a / 1e9 : 0.0);
        printf("mpi_step_s: %.3f s\n", step);
        printf("mpi_step_allreduce_s: %.4f s\n", step_ar);
        printf("mpi_allreduce_share: %.1f %%\n", 100 * a / step);
    }
    for (int k = 0; k < VALVE_N_COMP; k++) hg_mesh_free(cs.gt[k]);
    hg_ctx_free(c);
    hg_adam_free(adam);
    valve_model_free(&m);
    valve_templates_free(&tpl);
    phantom_case_free(&pc);
    valve_dist_finalize();
    return 0;
}
