#include "apps/valve/fe_ready.h"
#include "apps/valve/dataset.h"
#include "apps/valve/model.h"
#include "apps/valve/stats.h"
#include "mesh/quality.h"
#include "mesh/topology.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>

int valve_check_topology(const hg_mesh *m, const hg_mesh *tpl, const char *name) {
    if (m->type != HG_MESH_HEX8) return hg_fail("%s: not a hexahedral mesh (the template's elements are hexahedra)", name);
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

static double scaled_jacobian(const double p[8][3], void *user) { return hg_mesh_hex_scaled_jacobian(p); }

bool valve_parse_min_quality(const char *s, double *q) {
    char *end;
    double v = strtod(s, &end);
    if (end == s || *end || !(v > 0 && v < 1)) return false;
    *q = v;
    return true;
}

int valve_untangle(hg_mesh *m, const hg_mesh *tpl, double min_quality, hg_untangle_stats *st, unsigned char *remaining) {
    hg_untangle_opts o = hg_untangle_defaults();
    o.min_quality = min_quality;
    return valve_untangle_with(m, tpl, &o, st, remaining);
}

int valve_untangle_with(hg_mesh *m, const hg_mesh *tpl, const hg_untangle_opts *opts, hg_untangle_stats *st,
                        unsigned char *remaining) {
    if (valve_check_topology(m, tpl, "mesh")) return -1;
    for (int64_t i = 0; i < 3 * m->n_nodes; i++)
        if (!isfinite(m->nodes[i]))
            return hg_fail("node %lld has a non-finite coordinate", (long long)(m->node_ids ? m->node_ids[i / 3] : i / 3 + 1));
    /* the base surfaces as quads (outward node order; the untangler ignores the winding) */
    int64_t n_quads = 0;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char sname[64];
        snprintf(sname, sizeof sname, "%s_base", valve_components[k]);
        const hg_mesh_surface *s = hg_mesh_find_surface(m, sname);
        if (s) n_quads += s->n;
    }
    int64_t *quads = malloc(sizeof(int64_t) * 4 * (size_t)(n_quads + 1));
    if (!quads) return hg_fail("out of memory");
    n_quads = 0;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char sname[64];
        snprintf(sname, sizeof sname, "%s_base", valve_components[k]);
        const hg_mesh_surface *s = hg_mesh_find_surface(m, sname);
        for (int64_t i = 0; s && i < s->n; i++)
            if (hg_mesh_face_nodes(m, s->elem[i], s->face[i], quads + 4 * n_quads) == 4) n_quads++;
    }
    hg_untangle_opts o = *opts;
    if (!o.quality) o.quality = scaled_jacobian;
    int rc = hg_untangle_hex(tpl->nodes, m->nodes, m->n_nodes, m->elems, m->n_elems, quads, n_quads, &o, st, remaining);
    free(quads);
    return rc;
}

static const char *component_of(const hg_mesh *m, int64_t e) {
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const hg_mesh_set *s = hg_mesh_find_elset(m, valve_components[k]);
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

void valve_untangle_print_remaining(FILE *f, const char *name, const hg_mesh *m, double min_quality,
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
                hg_mesh_hex_scaled_jacobian(p));
    }
    fputc('\n', f);
}

int valve_make_fe_ready(hg_mesh *m, const hg_mesh *tpl, const char *cmd, const char *name, double min_quality, bool raw) {
    if (raw) {
        int64_t inverted;
        double worst = valve_worst_scaled_jacobian(m, &inverted);
        if (isnan(worst)) return hg_fail("%s: %s", name, hg_error());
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

hg_tet_rest *valve_validity_rest(hg_arena *a, const valve_templates *t) {
    const hg_mesh *m = t->closed;
    int64_t n_tets = HG_VALIDITY_TETS_PER_HEX * m->n_elems;
    double *x = malloc(sizeof(double) * 3 * (size_t)m->n_nodes);
    int64_t *tets = malloc(sizeof(int64_t) * 4 * (size_t)n_tets);
    hg_tet_rest *r = NULL;
    if (x && tets) {
        for (int64_t i = 0; i < 3 * m->n_nodes; i++) x[i] = hg_tensor_get(t->x0_vox, i);
        hg_hex_validity_tets(m->elems, m->n_elems, tets);
        r = hg_tet_rest_new(a, x, m->n_nodes, tets, n_tets);
    } else {
        hg_fail("out of memory");
    }
    free(x);
    free(tets);
    return r;
}

double valve_worst_scaled_jacobian(const hg_mesh *m, int64_t *inverted) {
    double *sj = malloc(sizeof(double) * (size_t)m->n_elems), worst = INFINITY;
    *inverted = 0;
    if (!sj) { hg_fail("out of memory"); return NAN; }
    if (hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj)) { free(sj); return NAN; }
    for (int64_t e = 0; e < m->n_elems; e++) {
        double q = sj[e] > 1 ? -1 : sj[e];    /* Verdict's 1e30: degenerate */
        worst = fmin(worst, q);
        *inverted += q <= 0;
    }
    free(sj);
    return worst;
}

int valve_fe_case_compute(hg_mesh *pred, const hg_mesh *tpl, double min_quality, valve_fe_case *out) {
    memset(out, 0, sizeof *out);
    hg_untangle_stats st;
    int rc = valve_untangle(pred, tpl, min_quality, &st, NULL);
    if (rc < 0) return -1;
    *out = (valve_fe_case){st.worst_before, st.worst_after, st.inverted_before, st.inverted_after, st.bad_after,
                           st.mean_shift, st.max_shift, st.seconds};
    return 0;
}

char *valve_fe_report(const char *const *labels, int n_models, const valve_fe_case *const *fe,
                      const double *const *cd_raw, const double *const *cd_written, int n_cases, double min_quality) {
    size_t cap = 1 << 16, len = 0;
    char *md = malloc(cap);
    double *a = malloc(sizeof(double) * (size_t)(n_cases + 1));
    if (!md || !a) { free(md); free(a); return NULL; }
    md[0] = 0;
#define OUT(...) do { if (len < cap) len += (size_t)snprintf(md + len, cap - len, __VA_ARGS__); } while (0)
    OUT("\nFE-ready meshes (valve predict's default: every element's scaled Jacobian >= %g), raw = the network's "
        "mesh, written = after the untangling:\n\n"
        "| model | mesh | worst scaled Jacobian per case, mean(std) | min | cases with an inverted element | "
        "cases below %g |\n|---|---|---|---|---|---|\n", min_quality, min_quality);
    for (int m = 0; m < n_models; m++) {
        if (!fe[m]) continue;
        for (int w = 0; w < 2; w++) {
            int inv = 0, below = 0;
            double mn = INFINITY;
            for (int i = 0; i < n_cases; i++) {
                a[i] = w ? fe[m][i].worst_written : fe[m][i].worst_raw;
                mn = fmin(mn, a[i]);
                inv += (w ? fe[m][i].inverted_written : fe[m][i].inverted_raw) > 0;
                below += a[i] < min_quality;
            }
            valve_meanstd s = valve_mean_std(a, n_cases);
            OUT("| %s | %s | %.3f(%.3f) | %.3f | %d / %d | %d / %d |\n", labels[m], w ? "written" : "raw", s.mean,
                s.std, mn, inv, n_cases, below, n_cases);
        }
    }
    OUT("\nWhat the untangling costs: CD written - raw per case (mm; CD as in Table 1, mean over components; "
        "paired two-sided t-test of the per-case CD, raw vs written), node shift (mm) and time per mesh:\n\n"
        "| model | CD change mean(std) | max | p | mean node shift | max node shift | seconds mean (max) |\n"
        "|---|---|---|---|---|---|---|\n");
    for (int m = 0; m < n_models; m++) {
        if (!fe[m]) continue;
        double mx = -INFINITY, shift = 0, shift_max = 0, sec = 0, sec_max = 0;
        for (int i = 0; i < n_cases; i++) {
            a[i] = cd_written[m][i] - cd_raw[m][i];
            mx = fmax(mx, a[i]);
            shift += fe[m][i].mean_shift / n_cases;
            shift_max = fmax(shift_max, fe[m][i].max_shift);
            sec += fe[m][i].seconds / n_cases;
            sec_max = fmax(sec_max, fe[m][i].seconds);
        }
        valve_meanstd s = valve_mean_std(a, n_cases);
        valve_ttest t = valve_ttest_paired(cd_written[m], cd_raw[m], n_cases);
        OUT("| %s | %+.4f(%.4f) | %+.4f | %.2g | %.4f | %.3f | %.2f (%.2f) |\n", labels[m], s.mean, s.std, mx, t.p,
            shift, shift_max, sec, sec_max);
    }
#undef OUT
    free(a);
    return md;
}

int valve_eval_write_fe_csv(const char *path, const char *const *labels, int n_models, const valve_fe_case *const *fe,
                            const double *const *cd_raw, const double *const *cd_written, const valve_case *cases,
                            int n_cases) {
    hg_afile f;
    if (!hg_afile_open(&f, path, "w")) return -1;
    fprintf(f.f, "model,case,worst_sj_raw,worst_sj_written,inverted_raw,inverted_written,remaining,cd_raw_mm,"
                 "cd_written_mm,mean_shift_mm,max_shift_mm,seconds\n");
    for (int m = 0; m < n_models; m++)
        for (int i = 0; fe[m] && i < n_cases; i++) {
            const valve_fe_case *q = &fe[m][i];
            fprintf(f.f, "%s,%s,%.6f,%.6f,%lld,%lld,%lld,%.6f,%.6f,%.6f,%.6f,%.3f\n", labels[m], cases[i].name,
                    q->worst_raw, q->worst_written, (long long)q->inverted_raw, (long long)q->inverted_written,
                    (long long)q->remaining, cd_raw[m][i], cd_written[m][i], q->mean_shift, q->max_shift, q->seconds);
        }
    return hg_afile_commit(&f);
}
