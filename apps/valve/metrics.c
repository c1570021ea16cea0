#include "apps/valve/metrics.h"
#include "losses/losses.h"
#include "mesh/quality.h"
#include "mesh/topology.h"
#include "tensor/rng.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>

double *valve_surface_points(const hg_mesh *s, int64_t n, uint64_t seed) {
    hg_rng r;
    hg_rng_seed(&r, seed);
    double *p = malloc(sizeof(double) * 3 * (size_t)n);
    if (!p) { hg_fail("metrics: out of memory"); return NULL; }
    if (s->type != HG_MESH_QUAD4 && s->type != HG_MESH_TRI3) {
        if (s->n_nodes == 0) { free(p); hg_fail("metrics: an empty point set"); return NULL; }
        for (int64_t i = 0; i < n; i++) memcpy(p + 3 * i, s->nodes + 3 * hg_rng_below(&r, (uint64_t)s->n_nodes), 3 * sizeof(double));
        return p;
    }
    /* area-weighted, in double: the same op as training's point sampling */
    hg_arena *a = hg_arena_new("surface points", (size_t)1 << 30);
    if (!a) { free(p); return NULL; }
    hg_ctx *c = hg_ctx_in(a);
    hg_tensor *verts = c ? hg_tensor_wrap(a, HG_F64, HG_SHAPE(s->n_nodes, 3), s->nodes) : NULL;
    hg_tensor *pts = verts ? hg_sample_surface(c, verts, s->elems, s->n_elems, hg_mesh_nodes_per_elem(s->type), n, &r, NULL) : NULL;
    if (pts) memcpy(p, pts->data, sizeof(double) * 3 * (size_t)n);
    hg_ctx_free(c);
    hg_arena_free(a);
    if (!pts) { free(p); return NULL; }
    return p;
}

int valve_case_metrics_compute(const hg_mesh *pred, const valve_case *gt, const int64_t landmark_nodes[VALVE_N_LANDMARKS],
                               int64_t n_points, uint64_t seed, valve_case_metrics *out) {
    memset(out, 0, sizeof *out);
    hg_arena *scratch = hg_arena_new("metrics", (size_t)1 << 30);
    double *sj = malloc(sizeof(double) * (size_t)pred->n_elems), *sk = malloc(sizeof(double) * (size_t)pred->n_elems);
    int rc = -1;
    if (!scratch || !sj || !sk) goto done;
    if (hg_mesh_quality(pred, HG_MESH_Q_SCALED_JACOBIAN, sj) || hg_mesh_quality(pred, HG_MESH_Q_SKEW, sk)) goto done;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const hg_mesh_set *es = hg_mesh_find_elset(pred, valve_components[k]);
        char name[64];
        snprintf(name, sizeof name, "%s_base", valve_components[k]);
        const hg_mesh_surface *s = hg_mesh_find_surface(pred, name);
        if (!es || !s) { hg_fail("metrics: the prediction lacks element set %s or surface %s", valve_components[k], name); goto done; }
        if (!gt->gt[k]) { hg_fail("metrics: %s has no ground truth for %s", gt->name, valve_components[k]); goto done; }
        double jac = 0, skew = 0;
        for (int64_t i = 0; i < es->n; i++) {
            jac += 1 - sj[es->ids[i]];
            skew += sk[es->ids[i]];
            out->inverted[k] += sj[es->ids[i]] < 0;
        }
        out->one_minus_jac[k] = jac / (double)es->n;
        out->skew[k] = skew / (double)es->n;
        int64_t *map = NULL;
        hg_mesh *surf = hg_mesh_extract_surface(pred, s, &map);
        free(map);
        if (!surf) goto done;
        double *a = valve_surface_points(surf, n_points, seed + 2 * (uint64_t)k);
        double *b = valve_surface_points(gt->gt[k], n_points, seed + 2 * (uint64_t)k + 1);
        hg_mesh_free(surf);
        double *d2a = malloc(sizeof(double) * (size_t)n_points), *d2b = malloc(sizeof(double) * (size_t)n_points);
        int bad = !a || !b || !d2a || !d2b || hg_nearest(scratch, b, n_points, a, n_points, NULL, d2a) ||
                  hg_nearest(scratch, a, n_points, b, n_points, NULL, d2b);
        if (!bad) {
            double sa = 0, sb = 0, ma = 0, mb = 0;
            for (int64_t i = 0; i < n_points; i++) {
                double da = sqrt(d2a[i]), db = sqrt(d2b[i]);
                sa += da; sb += db;
                if (da > ma) ma = da;
                if (db > mb) mb = db;
            }
            out->cd[k] = (sa / (double)n_points + sb / (double)n_points) / 2;
            out->hd[k] = fmax(ma, mb);
        }
        free(a); free(b); free(d2a); free(d2b);
        if (bad) goto done;
    }
    for (int l = 0; l < VALVE_N_LANDMARKS; l++) {
        if (!gt->has_landmarks) { out->corr[l] = NAN; continue; }
        const double *x = pred->nodes + 3 * landmark_nodes[l], *y = gt->landmarks[l];
        out->corr[l] = sqrt((x[0] - y[0]) * (x[0] - y[0]) + (x[1] - y[1]) * (x[1] - y[1]) + (x[2] - y[2]) * (x[2] - y[2]));
    }
    rc = 0;
done:
    free(sj);
    free(sk);
    hg_arena_free(scratch);
    return rc;
}
