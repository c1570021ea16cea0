/* train_step_s: one full training step of the U-Net + wARAP configuration at the paper's scale
 * (64^3 image, base 16, the default template, 10,000 points sampled each way), the work that
 * ../shared/peers/torch_step.py times in PyTorch; the peer is run in the same session when
 * /usr/bin/python3 has torch, on as many threads as ours (train_step_threads: OpenMP's count,
 * given to the conv kernels too), and the ratio printed.
 * train_step_stage_<stage>_s: the median step split into its stages: U-Net forward and
 * backward, B-spline field + scaling and squaring, sampling the field at the template nodes,
 * Chamfer (surface sampling, the ground truth's points, the distances), ARAP (wARAP's two
 * ARAP terms and its softmax weights, with the Chamfer distances to the templates they need
 * counted as Chamfer), Adam; fwd + bwd for the stages after the U-Net. Forward stages are
 * timed between their calls, the loss's two by its nodes (hg_ctx.profile), backward stages by
 * their nodes. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>
#include "apps/valve/model.h"
#include "apps/valve/phantom.h"
#include "apps/valve/util.h"
#include "mesh/topology.h"
#include "nn/conv_internal.h" /* hg_conv_set_threads */
#include "tensor/op.h" /* hg_node, the op table */
#include "tensor/optim.h"
#include <omp.h>

enum { ST_UNET_FWD, ST_UNET_BWD, ST_BSPLINE, ST_NODES, ST_CHAMFER, ST_ARAP, ST_ADAM, ST_OTHER, N_STAGES };
static const char *stage_names[N_STAGES] = {"unet_fwd", "unet_bwd", "bspline_squaring", "node_sampling",
                                            "chamfer", "arap", "adam", "other"};

/* The peers' folder: HG_PEERS_DIR, or ../shared/peers (from the project root). */
static double peer_seconds(int threads) {
    const char *dir = getenv("HG_PEERS_DIR") ? getenv("HG_PEERS_DIR") : "../shared/peers";
    char script[4200], cmd[4400];
    snprintf(script, sizeof script, "%s/torch_step.py", dir);
    if (access("/usr/bin/python3", X_OK) || access(script, R_OK)) return -1;
    snprintf(cmd, sizeof cmd, "cd '%s' && OPENBLAS_NUM_THREADS=1 /usr/bin/python3 torch_step.py %d 4 2>/dev/null", dir,
             threads);
    FILE *p = popen(cmd, "r");
    if (!p) return -1;
    char line[256];
    double total = -1;
    while (fgets(line, sizeof line, p))
        if (!strncmp(line, "total:", 6)) total = strtod(line + 6, NULL);
    pclose(p);
    return total;
}

int main(void) {
    phantom_config pcfg;
    phantom_default_config(&pcfg);
    phantom_case pc;
    if (phantom_generate(&pcfg, 1, &pc)) { fprintf(stderr, "bench_app: %s\n", hg_error()); return 1; }
    valve_config cfg;
    valve_config_defaults(&cfg);            /* unet + warap, 64^3, base 16, sigma 3, 7 squarings */
    cfg.points_wall = 4000;                 /* 4000 + 3 x 2000 = 10,000 points each way */
    cfg.points_leaflet = 2000;
    valve_templates tpl;
    valve_model m;
    hg_rng r;
    hg_rng_seed(&r, 1);
    if (valve_templates_builtin(&tpl, 64, pc.image->affine, 10000) || valve_model_init(&m, &cfg, &tpl, &r)) {
        fprintf(stderr, "bench_app: %s\n", hg_error());
        return 1;
    }
    hg_adam *adam = hg_adam_new(m.params, cfg.lr);
    hg_ctx *c = hg_ctx_new(0, 0);
    valve_case cs = {0};
    cs.image = pc.image;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char name[64];
        snprintf(name, sizeof name, "%s_base", valve_components[k]);
        int64_t *map = NULL;
        cs.gt[k] = hg_mesh_extract_surface(pc.gt, hg_mesh_find_surface(pc.gt, name), &map);
        free(map);
    }
    /* ours on OpenMP's thread count, conv kernels included; the peer gets the same */
    const int threads = omp_get_max_threads();
    hg_conv_set_threads(threads);
    enum { STEPS = 4 };
    double t[STEPS], st[STEPS][N_STAGES];
    c->profile = true;
    for (int s = 0; s < STEPS; s++) {
        double *sg = st[s];
        memset(sg, 0, sizeof st[s]);
        double t0 = valve_now();
        hg_profile_mark(c);
        /* valve_model_forward's U-Net branch, stage by stage */
        const valve_templates *tp = m.tpl;
        const double half = (cfg.image_size - 1) / 2.0;
        hg_unet_out u;
        valve_forward f = {0};
        hg_tensor *gt[VALVE_N_COMP], *loss = NULL;
        int rc = hg_unet_forward(c, &m.unet, valve_image_tensor(c, cs.image), &r, &u);
        hg_node *end_unet = c->tape;
        double t1 = valve_now();
        hg_tensor *d = rc ? NULL : hg_scaling_squaring(c, hg_bspline_dense(c, &m.bspline, hg_bspline_control_points(c, &m.bspline, u.field)),
                                                   cfg.squarings, m.bspline.image_grid);
        hg_node *end_bspline = c->tape;
        double t2 = valve_now();
        hg_tensor *disp = hg_reshape(c, hg_sample_points3d(c, d, tp->x0_norm, true, HG_PAD_ZEROS), HG_SHAPE(tp->n_nodes, 3));
        f.field = hg_scale(c, d, half);
        f.X = hg_add(c, tp->x0_vox, hg_scale(c, disp, half));
        hg_node *end_nodes = c->tape;
        double t3 = valve_now();
        rc = rc || !f.X || valve_gt_points(c, &cs, &cfg, &r, tpl.world_to_voxel, gt);
        double t4 = valve_now();
        hg_profile_mark(c);
        if (!rc) loss = valve_loss(c, &m, &f, gt, &r, NULL);
        hg_node *end_loss = c->tape;
        double t5 = valve_now();
        if (rc || !loss || hg_backward(c, loss)) {
            fprintf(stderr, "bench_app: %s\n", hg_error());
            return 1;
        }
        double t6 = valve_now();
        if (hg_adam_step(adam)) {
            fprintf(stderr, "bench_app: %s\n", hg_error());
            return 1;
        }
        double t7 = valve_now();
        sg[ST_UNET_FWD] = t1 - t0;
        sg[ST_BSPLINE] = t2 - t1;
        sg[ST_NODES] = t3 - t2;
        sg[ST_CHAMFER] = t4 - t3; /* the ground truth's points */
        sg[ST_ADAM] = t7 - t6;
        /* the nodes newest to oldest: the loss's, the node sampling's, the B-spline's, the U-Net's */
        double bwd_total = 0;
        int stage = -1;
        for (hg_node *n = end_loss; n; n = n->prev) {
            if (n == end_nodes) stage = ST_NODES;
            else if (n == end_bspline) stage = ST_BSPLINE;
            else if (n == end_unet) stage = ST_UNET_BWD;
            int here = stage >= 0 ? stage : (n->op == HG_OP_ARAP || n->op == HG_OP_WARAP) ? ST_ARAP : ST_CHAMFER;
            if (stage < 0) sg[here] += n->fwd_seconds; /* the loss's forward, op by op */
            sg[here] += n->bwd_seconds;
            bwd_total += n->bwd_seconds;
        }
        sg[ST_OTHER] = (t5 - t4) + (t6 - t5) - bwd_total; /* the loss's and backward's remainder */
        for (hg_node *n = end_loss; n && n != end_nodes; n = n->prev) sg[ST_OTHER] -= n->fwd_seconds;
        hg_params_zero_grad(m.params);
        hg_ctx_reset(c);
        t[s] = valve_now() - t0;
    }
    /* the median step (the first warms up) and its stages */
    int order[STEPS - 1];
    for (int s = 1; s < STEPS; s++) order[s - 1] = s;
    for (int i = 0; i < STEPS - 1; i++)
        for (int j = i + 1; j < STEPS - 1; j++)
            if (t[order[j]] < t[order[i]]) { int k = order[i]; order[i] = order[j]; order[j] = k; }
    const int med = order[(STEPS - 1) / 2];
    double ours = t[med];
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    printf("train_step_threads: %d threads\n", threads);
    printf("train_step_s: %.3f s\n", ours);
    for (int k = 0; k < N_STAGES; k++) printf("train_step_stage_%s_s: %.3f s\n", stage_names[k], st[med][k]);
    printf("train_step_peak_rss_mb: %.0f MB\n", ru.ru_maxrss / 1024.0);
    double peer = peer_seconds(threads);
    if (peer > 0) {
        printf("torch_train_step_s: %.3f s\n", peer);
        printf("train_step_speedup_vs_torch: %.2f x\n", peer / ours);
    } else {
        printf("torch_train_step_s: unavailable (needs /usr/bin/python3 with torch and ../shared/peers or HG_PEERS_DIR)\n");
    }
    for (int k = 0; k < VALVE_N_COMP; k++) hg_mesh_free(cs.gt[k]);
    hg_ctx_free(c);
    hg_adam_free(adam);
    valve_model_free(&m);
    valve_templates_free(&tpl);
    phantom_case_free(&pc);
    return 0;
}
