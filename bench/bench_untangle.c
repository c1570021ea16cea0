/* untangle_9792_s: valve predict's FE-ready step (apps/valve/fe_ready.c -> hg_untangle_hex)
 * on the default closed template (9,792 hexes) folded by a smooth deformation: four Gaussian
 * pushes (one into each leaflet's belly, one into the wall), each steep enough to fold the
 * mesh over itself. One thread; the median wall time of 3 runs. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "apps/valve/fe_ready.h"
#include "apps/valve/template.h"
#include "mesh/quality.h"
#include "tensor/error.h"

/* u(x) = A exp(-|x - c|^2 / (2 s^2)) d: folds where A d . grad g < -1, i.e. A / s > 1.65 */
static void push(hg_mesh *m, const double c[3], const double d[3], double A, double s) {
    for (int64_t v = 0; v < m->n_nodes; v++) {
        double *p = m->nodes + 3 * v, r2 = 0;
        for (int i = 0; i < 3; i++) r2 += (p[i] - c[i]) * (p[i] - c[i]);
        double g = A * exp(-r2 / (2 * s * s));
        for (int i = 0; i < 3; i++) p[i] += g * d[i];
    }
}

/* the node of a component nearest to the centroid of its nodes (on the curved sheet) */
static void centroid(const hg_mesh *m, const char *elset, double c[3]) {
    const hg_mesh_set *s = hg_mesh_find_elset(m, elset);
    double g[3] = {0, 0, 0}, best = INFINITY;
    for (int64_t i = 0; i < s->n; i++)
        for (int k = 0; k < 8; k++)
            for (int j = 0; j < 3; j++) g[j] += m->nodes[3 * m->elems[8 * s->ids[i] + k] + j] / (8.0 * (double)s->n);
    for (int64_t i = 0; i < s->n; i++) {
        const double *q = m->nodes + 3 * m->elems[8 * s->ids[i]];
        double d = (q[0] - g[0]) * (q[0] - g[0]) + (q[1] - g[1]) * (q[1] - g[1]) + (q[2] - g[2]) * (q[2] - g[2]);
        if (d < best) { best = d; memcpy(c, q, 3 * sizeof(double)); }
    }
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(void) {
    valve_template_params p;
    valve_template_defaults(&p);
    hg_mesh *tpl = valve_template_build(&p, 0.0);
    if (!tpl) { fprintf(stderr, "bench_untangle: %s\n", hg_error()); return 1; }
    hg_mesh *folded = hg_mesh_clone(tpl);
    double axis[3] = {p.center_x, p.center_y, 0};
    for (int k = 1; k <= 3; k++) {
        char name[16];
        snprintf(name, sizeof name, "leaflet%d", k);
        double c[3], d[3];
        centroid(tpl, name, c);
        /* along the leaflet (axially and towards the axis): compresses the sheet in its
           plane until it folds */
        double r = hypot(c[0] - axis[0], c[1] - axis[1]);
        d[0] = -0.5 * (c[0] - axis[0]) / r, d[1] = -0.5 * (c[1] - axis[1]) / r, d[2] = -0.866;
        push(folded, c, d, 5.0, 1.5);
    }
    double cw[3] = {p.center_x + p.annulus_radius + 0.9, p.center_y, p.center_z}, dw[3] = {0, 0.6, 0.8};
    push(folded, cw, dw, 5.0, 1.5);
    double best[3];
    hg_untangle_stats st = {0};
    for (int run = 0; run < 3; run++) {
        hg_mesh *m = hg_mesh_clone(folded);
        int rc = valve_untangle(m, tpl, VALVE_MIN_QUALITY_DEFAULT, &st, NULL);
        if (rc) {
            fprintf(stderr, "bench_untangle: %s\n", rc < 0 ? hg_error() : "some elements stayed below 0.2");
            return 1;
        }
        best[run] = st.seconds;
        hg_mesh_free(m);
    }
    qsort(best, 3, sizeof *best, cmp);
    printf("untangle_9792_s: %.3f s\n", best[1]);
    printf("untangle_9792_inverted_before: %lld elements\n", (long long)st.inverted_before);
    printf("untangle_9792_worst_after: %.3f scaled Jacobian (worst before %.3f)\n", st.worst_after, st.worst_before);
    printf("untangle_9792_nodes_moved: %lld nodes (max shift %.3f mm)\n", (long long)st.moved, st.max_shift);
    hg_mesh_free(folded);
    hg_mesh_free(tpl);
    return 0;
}
