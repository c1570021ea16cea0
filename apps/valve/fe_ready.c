#include "apps/valve/fe_ready.h"
#include "apps/valve/dataset.h"
#include "apps/valve/model.h"
#include "mesh/quality.h"
#include "mesh/topology.h"
#include "tensor/error.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>

int valve_check_topology(const mesh *m, const mesh *tpl, const char *name) {
    if (m->type != MESH_HEX8) return hg_fail("%s: not a hexahedral mesh (the template's elements are hexahedra)", name);
    if (m->n_nodes != tpl->n_nodes || m->n_elems != tpl->n_elems)
        return hg_fail("%s: %lld nodes and %lld elements, the template has %lld and %lld: not the template's topology",
                       name, (long long)m->n_nodes, (long long)m->n_elems, (long long)tpl->n_nodes,
                       (long long)tpl->n_elems);
    for (int64_t i = 0; i < 8 * m->n_elems; i++)
        if (m->elems[i] != tpl->elems[i])
            return hg_fail("%s: element %lld has other nodes than the template's: not the template's topology", name,
                           (long long)(m->elem_ids ? m->elem_ids[i / 8] : i / 8 + 1));
    return 0;
}

static double scaled_jacobian(const double p[8][3], void *user) { return mesh_hex_scaled_jacobian(p); }

bool valve_parse_min_quality(const char *s, double *q) {
    char *end;
    double v = strtod(s, &end);
    if (end == s || *end || !(v > 0 && v < 1)) return false;
    *q = v;
    return true;
}

int valve_untangle(mesh *m, const mesh *tpl, double min_quality, hg_untangle_stats *st, unsigned char *remaining) {
    if (valve_check_topology(m, tpl, "mesh")) return -1;
    for (int64_t i = 0; i < 3 * m->n_nodes; i++)
        if (!isfinite(m->nodes[i]))
            return hg_fail("node %lld has a non-finite coordinate", (long long)(m->node_ids ? m->node_ids[i / 3] : i / 3 + 1));
    /* the base surfaces as quads (outward node order; the untangler ignores the winding) */
    int64_t n_quads = 0;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char sname[64];
        snprintf(sname, sizeof sname, "%s_base", valve_components[k]);
        const mesh_surface *s = mesh_find_surface(m, sname);
        if (s) n_quads += s->n;
    }
    int64_t *quads = malloc(sizeof(int64_t) * 4 * (size_t)(n_quads + 1));
    if (!quads) return hg_fail("out of memory");
    n_quads = 0;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char sname[64];
        snprintf(sname, sizeof sname, "%s_base", valve_components[k]);
        const mesh_surface *s = mesh_find_surface(m, sname);
        for (int64_t i = 0; s && i < s->n; i++)
            if (mesh_face_nodes(m, s->elem[i], s->face[i], quads + 4 * n_quads) == 4) n_quads++;
    }
    hg_untangle_opts o = hg_untangle_defaults();
    o.min_quality = min_quality;
    o.quality = scaled_jacobian;
    int rc = hg_untangle_hex(tpl->nodes, m->nodes, m->n_nodes, m->elems, m->n_elems, quads, n_quads, &o, st, remaining);
    free(quads);
    return rc;
}

static const char *component_of(const mesh *m, int64_t e) {
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const mesh_set *s = mesh_find_elset(m, valve_components[k]);
        for (int64_t i = 0; s && i < s->n; i++)
            if (s->ids[i] == e) return s->name;
    }
    return "";
}

void valve_untangle_print(FILE *f, const char *name, const hg_untangle_stats *st) {
    fprintf(f,
            "%s: worst scaled Jacobian raw %.3f -> written %.3f, inverted elements %lld -> %lld, node shift mean "
            "%.4f / max %.3f mm (%lld nodes moved), %.2f s\n",
            name, st->worst_before, st->worst_after, (long long)st->inverted_before, (long long)st->inverted_after,
            st->mean_shift, st->max_shift, (long long)st->moved, st->seconds);
}

void valve_untangle_print_remaining(FILE *f, const char *name, const mesh *m, double min_quality,
                                    const hg_untangle_stats *st, const unsigned char *remaining) {
    if (!st->bad_after || !remaining) return;
    fprintf(f, "%s: %lld elements below scaled Jacobian %g remain (the best mesh found is written):", name,
            (long long)st->bad_after, min_quality);
    for (int64_t e = 0, shown = 0; e < m->n_elems; e++) {
        if (!remaining[e]) continue;
        if (shown++ == 20) { fprintf(f, " ..."); break; }
        double p[8][3];
        for (int k = 0; k < 8; k++) memcpy(p[k], m->nodes + 3 * m->elems[8 * e + k], sizeof p[k]);
        fprintf(f, " %lld (%s) %.3f", (long long)(m->elem_ids ? m->elem_ids[e] : e + 1), component_of(m, e),
                mesh_hex_scaled_jacobian(p));
    }
    fputc('\n', f);
}

int valve_make_fe_ready(mesh *m, const mesh *tpl, const char *cmd, const char *name, double min_quality, bool raw) {
    if (raw) {
        double *sj = malloc(sizeof(double) * (size_t)m->n_elems);
        if (!sj) return hg_fail("out of memory");
        if (mesh_quality(m, MESH_Q_SCALED_JACOBIAN, sj)) { free(sj); return hg_fail("%s: %s", name, hg_error()); }
        double worst = INFINITY;
        int64_t inverted = 0;
        for (int64_t e = 0; e < m->n_elems; e++) {
            double q = sj[e] > 1 ? -1 : sj[e];    /* Verdict's 1e30: degenerate */
            worst = fmin(worst, q);
            inverted += q <= 0;
        }
        free(sj);
        printf("%s: raw mesh (not untangled): worst scaled Jacobian %.3f, %lld inverted elements\n", name, worst,
               (long long)inverted);
        return 0;
    }
    unsigned char *remaining = malloc((size_t)m->n_elems);
    if (!remaining) return hg_fail("out of memory");
    hg_untangle_stats st;
    int rc = valve_untangle(m, tpl, min_quality, &st, remaining);
    if (rc < 0) {
        char msg[1024];
        snprintf(msg, sizeof msg, "%s", hg_error());
        free(remaining);
        return hg_fail("%s: %s", name, msg);
    }
    valve_untangle_print(stdout, name, &st);
    char who[4200];
    snprintf(who, sizeof who, "valve %s: %s", cmd, name);
    if (rc == 1) valve_untangle_print_remaining(stderr, who, m, min_quality, &st, remaining);
    free(remaining);
    return rc;
}

hg_tet_rest *valve_validity_rest(arena *a, const valve_templates *t) {
    const mesh *m = t->closed;
    int64_t n_tets = HG_VALIDITY_TETS_PER_HEX * m->n_elems;
    double *x = malloc(sizeof(double) * 3 * (size_t)m->n_nodes);
    int64_t *tets = malloc(sizeof(int64_t) * 4 * (size_t)n_tets);
    hg_tet_rest *r = NULL;
    if (x && tets) {
        for (int64_t i = 0; i < 3 * m->n_nodes; i++) x[i] = tensor_get(t->x0_vox, i);
        hg_hex_validity_tets(m->elems, m->n_elems, tets);
        r = hg_tet_rest_new(a, x, m->n_nodes, tets, n_tets);
    } else {
        hg_fail("out of memory");
    }
    free(x);
    free(tets);
    return r;
}
