/* A mesh-deformation model written against the installed library only: a structured hex box
 * is fitted to points on an ellipsoid by moving its nodes, with
 *     loss = Chamfer(points sampled on the box's boundary, target points) + w * ARAP(box)
 * (ARAP against the box's own rest shape keeps the cells from folding). Then the loss's
 * gradient is checked against finite differences, the fitted mesh's quality is reported and
 * the mesh is written as .vtu.
 *
 *     cc fit_ellipsoid.c $(pkg-config --cflags --libs hexgrad) -o fit_ellipsoid
 *     ./fit_ellipsoid [out.vtu] [steps (600)]
 *
 * Exit status 0 when the fit reduced the Chamfer distance at least tenfold, no element is
 * inverted, the gradient check passed and the file was written. */
#include <hexgrad/hexgrad.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

enum { CELLS = 6, N_TARGET = 1500, N_SAMPLES = 1000 };
static const double AXES[3] = {1.3, 0.9, 0.6};  /* the ellipsoid's semi-axes */
static const double W_ARAP = 0.2;
static const double PI = 3.14159265358979323846;

/* What the loss needs besides the node positions: constants, made once. */
typedef struct fit_problem {
    hg_tensor *target;     /* (N_TARGET, 3) points on the ellipsoid */
    const int64_t *faces;  /* (n_faces, 4) boundary quads of the box */
    int64_t n_faces;
    const hg_tet_rest *rest; /* the box's tets at rest, for ARAP */
    uint64_t seed;         /* the surface samples of one evaluation */
} fit_problem;

/* X (V, 3) -> shape (). The sampling generator is seeded from the problem on every call, so
 * that the loss is a deterministic function of X (hg_gradcheck refuses one that is not). */
static hg_tensor *fit_loss(hg_ctx *c, hg_tensor *X, const fit_problem *p) {
    hg_rng rng;
    hg_rng_seed(&rng, p->seed);
    hg_tensor *pts = hg_sample_surface(c, X, p->faces, p->n_faces, 4, N_SAMPLES, &rng, NULL);
    hg_tensor *cham = hg_chamfer(c, pts, p->target, NULL);
    return hg_add(c, cham, hg_scale(c, hg_arap(c, X, p->rest), W_ARAP));
}
static hg_tensor *fit_loss_of(hg_ctx *c, hg_tensor *const *in, void *user) {
    return fit_loss(c, in[0], user);
}

/* The Chamfer term alone, for the report. */
static double chamfer_of(hg_ctx *c, hg_tensor *X, const fit_problem *p) {
    hg_rng rng;
    hg_rng_seed(&rng, p->seed);
    bool was = hg_set_grad_enabled(c, false);
    hg_tensor *cham = hg_chamfer(c, hg_sample_surface(c, X, p->faces, p->n_faces, 4, N_SAMPLES, &rng, NULL),
                                 p->target, NULL);
    hg_set_grad_enabled(c, was);
    double v = cham ? hg_tensor_item(cham) : NAN;
    hg_ctx_reset(c);
    return v;
}

static int fail(const char *what) {
    fprintf(stderr, "fit_ellipsoid: %s: %s\n", what, hg_error());
    return 1;
}

int main(int argc, char **argv) {
    const char *out_path = argc > 1 ? argv[1] : "fit_ellipsoid.vtu";
    int steps = argc > 2 ? atoi(argv[2]) : 600;
    if (steps < 1) { fprintf(stderr, "fit_ellipsoid: steps must be a positive integer\n"); return 2; }

    hg_ctx *c = hg_ctx_new(0, 0);
    hg_arena *keep = hg_arena_new("problem", (size_t)1 << 26);
    if (!c || !keep) return fail("set-up");
    /* the box [-1, 1]^3 in CELLS^3 hexes, its boundary quads and its tets */
    hg_mesh *box = hg_mesh_box(CELLS, CELLS, CELLS, (const double[]){2, 2, 2}, (const double[]){-1, -1, -1});
    if (!box) return fail("hg_mesh_box");
    fit_problem prob = {.seed = 1};
    int64_t n_tets;
    int64_t *tets = hg_mesh_tets(keep, box, &n_tets);
    prob.faces = hg_mesh_boundary_faces(keep, box, &prob.n_faces, NULL);
    if (!tets || !prob.faces) return fail("topology");
    if (!(prob.rest = hg_tet_rest_new(keep, box->nodes, box->n_nodes, tets, n_tets))) return fail("rest shape");
    /* target: points on the ellipsoid, directions uniform on the sphere */
    hg_rng rng;
    hg_rng_seed(&rng, 2026);
    if (!(prob.target = hg_tensor_new(keep, HG_F64, HG_SHAPE(N_TARGET, 3)))) return fail("target");
    for (int i = 0; i < N_TARGET; i++) {
        double z = 2 * hg_rng_uniform(&rng) - 1, phi = 2 * PI * hg_rng_uniform(&rng), r = sqrt(1 - z * z);
        const double d[3] = {r * cos(phi), r * sin(phi), z};
        for (int k = 0; k < 3; k++) hg_tensor_set(prob.target, 3 * i + k, AXES[k] * d[k]);
    }

    /* the model's parameters: the node positions, starting at the box */
    hg_params *params = hg_params_new(HG_F64, 0);
    hg_tensor *X = params ? hg_param_new(params, "nodes", HG_SHAPE(box->n_nodes, 3)) : NULL;
    hg_tensor *X0 = hg_mesh_nodes_to_tensor(keep, box, HG_F64);
    if (!X || !X0) return fail("parameters");
    for (int64_t i = 0; i < X->numel; i++) hg_tensor_set(X, i, hg_tensor_get(X0, i));
    double cham_start = chamfer_of(c, X, &prob);

    hg_adam *opt = hg_adam_new(params, 0.01);
    if (!opt) return fail("optimizer");
    for (int step = 0; step < steps; step++) {
        prob.seed = 1000 + (uint64_t)step;   /* fresh surface samples each step */
        hg_tensor *loss = fit_loss(c, X, &prob);
        if (!loss || hg_backward(c, loss) || hg_adam_step(opt)) return fail("step");
        if (step % 100 == 0 || step == steps - 1) printf("step %4d  loss %.6f\n", step, hg_tensor_item(loss));
        hg_params_zero_grad(params);
        hg_ctx_reset(c);
    }
    prob.seed = 1;
    double cham_end = chamfer_of(c, X, &prob);
    printf("chamfer: %.6f at the box, %.6f fitted\n", cham_start, cham_end);

    /* the loss's gradient at the fitted nodes against central differences (an even spread of
     * 60 coordinates; Chamfer's nearest-neighbour switches are kinks: skipped) */
    hg_gc_opts gc = {.max_coords = 60, .kink = 1e-3};
    hg_gc_result gr;
    int gc_status = hg_gradcheck(fit_loss_of, 1, &X, &prob, &gc, &gr);
    if (gc_status) fprintf(stderr, "fit_ellipsoid: gradcheck: %s\n", hg_error());
    printf("gradcheck: %s (%lld coordinates checked, %lld skipped, max error %.2e)\n",
           gc_status ? "FAILED" : "ok", (long long)gr.checked, (long long)gr.skipped, gr.max_abs_err);

    /* the fitted mesh: quality, then the file */
    if (hg_mesh_nodes_from_tensor(box, X)) return fail("nodes");
    printf("quality of the fitted mesh:\n");
    if (hg_mesh_quality_print(stdout, box)) return fail("quality");
    double *sj = malloc((size_t)box->n_elems * sizeof *sj);
    if (!sj || hg_mesh_quality(box, HG_MESH_Q_SCALED_JACOBIAN, sj)) return fail("quality");
    int64_t inverted = 0;
    for (int64_t e = 0; e < box->n_elems; e++) inverted += sj[e] <= 0;
    hg_mesh_array quality = {"scaled_jacobian", 1, sj};
    hg_mesh_vtk_opts vo = {.binary = true, .n_cell = 1, .cell = &quality};
    int wrote = hg_mesh_write_vtu(box, out_path, &vo);
    if (wrote) fail(out_path);
    else printf("wrote %s (%lld nodes, %lld hexes)\n", out_path, (long long)box->n_nodes, (long long)box->n_elems);

    int ok = !wrote && gc_status == 0 && gr.checked > 0 && inverted == 0 && cham_end < 0.1 * cham_start;
    if (!ok) fprintf(stderr, "fit_ellipsoid: the fit did not succeed (%lld inverted elements)\n", (long long)inverted);
    free(sj);
    hg_adam_free(opt);
    hg_params_free(params);
    hg_mesh_free(box);
    hg_arena_free(keep);
    hg_ctx_free(c);
    return ok ? 0 : 1;
}
