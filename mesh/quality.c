/* Element quality as VTK's vtkMeshQuality computes it (Verdict library definitions).
 * Degenerate cases follow Verdict (checked against VTK 9.1): a zero-length corner edge or
 * principal axis makes the hex scaled Jacobian VERDICT_DBL_MAX (1e30), a zero principal axis
 * makes the skew 1e30, a tet whose corner length products vanish gives 1e30. */
#include "mesh/quality.h"
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"

/* Verdict's own limits (verdict.h), not the C library's. */
#define VERDICT_DBL_MIN 1.0e-30
#define VERDICT_DBL_MAX 1.0e30

typedef struct vec3 { double x, y, z; } vec3;

static vec3 sub(const double a[3], const double b[3]) { return (vec3){a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
static vec3 add(vec3 a, vec3 b) { return (vec3){a.x + b.x, a.y + b.y, a.z + b.z}; }
static double dot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static vec3 cross(vec3 a, vec3 b) {
    return (vec3){a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
static double len2(vec3 a) { return dot(a, a); }

/* Principal axes of the hex (Verdict's calc_hex_efg): sums of the 4 parallel edges. */
static void hex_axes(const double p[8][3], vec3 *x1, vec3 *x2, vec3 *x3) {
    *x1 = add(add(sub(p[1], p[0]), sub(p[2], p[3])), add(sub(p[5], p[4]), sub(p[6], p[7])));
    *x2 = add(add(sub(p[3], p[0]), sub(p[2], p[1])), add(sub(p[7], p[4]), sub(p[6], p[5])));
    *x3 = add(add(sub(p[4], p[0]), sub(p[5], p[1])), add(sub(p[6], p[2]), sub(p[7], p[3])));
}

/* Corner k: its three edges (a, b, c) such that a.(b x c) > 0 for a positive hex. */
static const int hex_corner[8][4] = {
    {0, 1, 3, 4}, {1, 2, 0, 5}, {2, 3, 1, 6}, {3, 0, 2, 7},
    {4, 7, 5, 0}, {5, 4, 6, 1}, {6, 5, 7, 2}, {7, 6, 4, 3},
};

double hg_mesh_hex_scaled_jacobian(const double p[8][3]) {
    vec3 x1, x2, x3;
    hex_axes(p, &x1, &x2, &x3);
    /* Centre: the Jacobian of the trilinear map at (0,0,0), normalized. */
    double l1 = len2(x1), l2 = len2(x2), l3 = len2(x3);
    if (l1 <= VERDICT_DBL_MIN || l2 <= VERDICT_DBL_MIN || l3 <= VERDICT_DBL_MIN) return VERDICT_DBL_MAX;
    double min_sj = dot(x1, cross(x2, x3)) / sqrt(l1 * l2 * l3);
    for (int k = 0; k < 8; k++) {
        const int *c = hex_corner[k];
        vec3 a = sub(p[c[1]], p[c[0]]), b = sub(p[c[2]], p[c[0]]), d = sub(p[c[3]], p[c[0]]);
        double la = len2(a), lb = len2(b), ld = len2(d);
        if (la <= VERDICT_DBL_MIN || lb <= VERDICT_DBL_MIN || ld <= VERDICT_DBL_MIN)
            return VERDICT_DBL_MAX; /* collapsed edge */
        double sj = dot(a, cross(b, d)) / sqrt(la * lb * ld);
        if (sj < min_sj) min_sj = sj;
    }
    return min_sj > 0 ? fmin(min_sj, VERDICT_DBL_MAX) : fmax(min_sj, -VERDICT_DBL_MAX);
}

double hg_mesh_hex_skew(const double p[8][3]) {
    vec3 x[3];
    hex_axes(p, &x[0], &x[1], &x[2]);
    for (int k = 0; k < 3; k++) {
        double l = sqrt(len2(x[k]));
        if (l <= VERDICT_DBL_MIN) return VERDICT_DBL_MAX;
        x[k] = (vec3){x[k].x / l, x[k].y / l, x[k].z / l};
    }
    double s = fmax(fabs(dot(x[0], x[1])), fmax(fabs(dot(x[0], x[2])), fabs(dot(x[1], x[2]))));
    return s > 0 ? fmin(s, VERDICT_DBL_MAX) : 0;
}

double hg_mesh_tet_scaled_jacobian(const double p[4][3]) {
    vec3 e01 = sub(p[1], p[0]), e12 = sub(p[2], p[1]), e20 = sub(p[0], p[2]);
    vec3 e03 = sub(p[3], p[0]), e13 = sub(p[3], p[1]), e23 = sub(p[3], p[2]);
    double jac = dot(e03, cross(e20, e01)); /* = 6 V, positive for a right-handed tet */
    /* Largest product of the three edge lengths meeting at a corner. */
    double corner[4] = {
        len2(e01) * len2(e20) * len2(e03), len2(e01) * len2(e12) * len2(e13),
        len2(e12) * len2(e20) * len2(e23), len2(e03) * len2(e13) * len2(e23),
    };
    double mx = corner[0];
    for (int k = 1; k < 4; k++) mx = fmax(mx, corner[k]);
    double lp = fmax(sqrt(mx), fabs(jac));
    if (lp < VERDICT_DBL_MIN) return VERDICT_DBL_MAX;
    /* sqrt(2): a regular tet's corner has a.(b x c) = |a||b||c| / sqrt(2). */
    return sqrt(2.0) * jac / lp;
}

int hg_mesh_quality(const hg_mesh *m, hg_mesh_quality_metric metric, double *out) {
    if (!m) return hg_fail("mesh_quality: NULL mesh");
    if (metric != HG_MESH_Q_SCALED_JACOBIAN && metric != HG_MESH_Q_SKEW)
        return hg_fail("mesh_quality: unknown metric %d", (int)metric);
    if (m->type == HG_MESH_TET4 && metric == HG_MESH_Q_SKEW)
        return hg_fail("mesh_quality: skew is defined for hexes only (mesh is tet4)");
    if (m->type != HG_MESH_HEX8 && m->type != HG_MESH_TET4)
        return hg_fail("mesh_quality: hex8 or tet4 mesh needed (got %s)", hg_mesh_elem_type_name(m->type));
    int npe = hg_mesh_nodes_per_elem(m->type);
    for (int64_t e = 0; e < m->n_elems; e++) {
        double p[8][3];
        for (int k = 0; k < npe; k++) {
            int64_t v = m->elems[e * npe + k];
            if (v < 0 || v >= m->n_nodes)
                return hg_fail("mesh_quality: element %lld uses node %lld of %lld", (long long)e,
                               (long long)v, (long long)m->n_nodes);
            memcpy(p[k], m->nodes + 3 * v, sizeof p[k]);
        }
        if (m->type == HG_MESH_TET4) out[e] = hg_mesh_tet_scaled_jacobian((const double(*)[3])p);
        else if (metric == HG_MESH_Q_SKEW) out[e] = hg_mesh_hex_skew((const double(*)[3])p);
        else out[e] = hg_mesh_hex_scaled_jacobian((const double(*)[3])p);
    }
    return 0;
}

hg_mesh_stats hg_mesh_stats_of(const double *values, const int64_t *ids, int64_t n) {
    hg_mesh_stats s = {0};
    if (n <= 0) return s;
    s.min = DBL_MAX, s.max = -DBL_MAX;
    double sum = 0;
    for (int64_t i = 0; i < n; i++) {
        double v = values[ids ? ids[i] : i];
        sum += v;
        s.min = fmin(s.min, v);
        s.max = fmax(s.max, v);
        s.n_negative += v < 0;
    }
    s.count = n;
    s.mean = sum / (double)n;
    /* Two passes: the variance of values near 1 loses nothing to cancellation. */
    double ss = 0;
    for (int64_t i = 0; i < n; i++) {
        double d = values[ids ? ids[i] : i] - s.mean;
        ss += d * d;
    }
    s.std = sqrt(ss / (double)n);
    return s;
}

int hg_mesh_quality_summaries(const hg_mesh *m, hg_mesh_quality_metric metric, hg_mesh_quality_summary *rows) {
    double *q = malloc((size_t)(m->n_elems ? m->n_elems : 1) * sizeof *q);
    if (!q) return hg_fail("mesh_quality_summaries: out of memory");
    if (hg_mesh_quality(m, metric, q)) {
        free(q);
        return -1;
    }
    rows[0].name = "all";
    rows[0].stats = hg_mesh_stats_of(q, NULL, m->n_elems);
    for (int s = 0; s < m->n_elsets; s++) {
        rows[1 + s].name = m->elsets[s].name;
        rows[1 + s].stats = hg_mesh_stats_of(q, m->elsets[s].ids, m->elsets[s].n);
    }
    free(q);
    return 1 + m->n_elsets;
}

int hg_mesh_quality_print(FILE *f, const hg_mesh *m) {
    int n = 1 + m->n_elsets;
    hg_mesh_quality_summary *sj = malloc((size_t)n * sizeof *sj), *sk = malloc((size_t)n * sizeof *sk);
    int rc = -1;
    bool hex = m->type == HG_MESH_HEX8;
    if (!sj || !sk) { hg_fail("mesh_quality_print: out of memory"); goto done; }
    if (hg_mesh_quality_summaries(m, HG_MESH_Q_SCALED_JACOBIAN, sj) < 0) goto done;
    if (hex && hg_mesh_quality_summaries(m, HG_MESH_Q_SKEW, sk) < 0) goto done;
    fprintf(f, "%-16s %9s  %-22s %-22s %9s %9s\n", "set", "elements", "1-SJ mean (std)",
            hex ? "skew mean (std)" : "", "SJ min", "inverted");
    for (int r = 0; r < n; r++) {
        const hg_mesh_stats *a = &sj[r].stats;
        char c1[64], c2[64] = "";
        /* 1 - SJ has the same std as SJ; its mean is 1 - mean(SJ). */
        snprintf(c1, sizeof c1, "%.4f (%.4f)", 1 - a->mean, a->std);
        if (hex) snprintf(c2, sizeof c2, "%.4f (%.4f)", sk[r].stats.mean, sk[r].stats.std);
        fprintf(f, "%-16s %9lld  %-22s %-22s %9.4f %9lld\n", sj[r].name, (long long)a->count, c1, c2,
                a->count ? a->min : 0.0, (long long)a->n_negative);
    }
    rc = 0;
done:
    free(sj);
    free(sk);
    return rc;
}
