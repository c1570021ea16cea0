/* The FEA pre-check (mesh/fea/fea.h): inverted and degenerate hexes found before ccx is run. */
#include "mesh/fea/fea.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "mesh/quality.h"
#include "tensor/error.h"

static const char *component_of(const hg_mesh *m, int64_t e) {
    for (int s = 0; s < m->n_elsets; s++) {
        if (m->elsets[s].n >= m->n_elems && m->n_elsets > 1) continue;   /* EALL-like sets */
        for (int64_t k = 0; k < m->elsets[s].n; k++)
            if (m->elsets[s].ids[k] == e) return m->elsets[s].name;
    }
    return "";
}

/* Sort key: degenerate (Verdict's 1e30) elements are the worst of all. */
static double badness_key(double sj) { return sj > 1.5 || !isfinite(sj) ? -INFINITY : sj; }

int hg_fea_check_mesh(const hg_mesh *m, double warn_below, hg_fea_mesh_check *out) {
    if (!m || !out) return hg_fail("FEA mesh check: NULL argument");
    memset(out, 0, sizeof *out);
    if (m->type != HG_MESH_HEX8)
        return hg_fail("FEA mesh check: hexahedral meshes only (got %s)", hg_mesh_elem_type_name(m->type));
    double *sj = malloc((size_t)(m->n_elems ? m->n_elems : 1) * sizeof *sj);
    if (!sj) return hg_fail("FEA mesh check: out of memory");
    if (hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj)) {
        free(sj);
        return -1;
    }
    out->min_scaled_jacobian = INFINITY;
    for (int64_t e = 0; e < m->n_elems; e++) {
        double q = sj[e];
        if (q > 1.5 || !isfinite(q)) out->n_degenerate++;
        else if (q <= 0) out->n_inverted++;
        else if (q < warn_below) out->n_poor++;
        if (q <= 1.5 && isfinite(q) && q < out->min_scaled_jacobian) out->min_scaled_jacobian = q;
        /* keep the five worst, sorted ascending by badness_key */
        double key = badness_key(q);
        int pos = out->n_worst;
        while (pos > 0 && key < badness_key(out->worst[pos - 1].scaled_jacobian)) pos--;
        if (pos >= 5) continue;
        int last = out->n_worst < 5 ? out->n_worst : 4;
        for (int k = last; k > pos; k--) out->worst[k] = out->worst[k - 1];
        out->worst[pos] = (hg_fea_elem_quality){.elem = e, .scaled_jacobian = q,
                                             .id = m->elem_ids ? (long long)m->elem_ids[e] : (long long)e + 1};
        if (out->n_worst < 5) out->n_worst++;
    }
    free(sj);
    for (int k = 0; k < out->n_worst; k++) out->worst[k].component = component_of(m, out->worst[k].elem);
    if (out->n_inverted || out->n_degenerate) {
        char list[1024] = "";
        size_t used = 0;
        for (int k = 0; k < out->n_worst && used < sizeof list; k++) {
            const hg_fea_elem_quality *w = &out->worst[k];
            if (w->scaled_jacobian > 0 && w->scaled_jacobian <= 1.5) break;   /* only the bad ones */
            int len = w->scaled_jacobian > 1.5
                          ? snprintf(list + used, sizeof list - used, "%selement %lld (%s): degenerate",
                                     k ? ", " : "", w->id, w->component[0] ? w->component : "no set")
                          : snprintf(list + used, sizeof list - used, "%selement %lld (%s): %.4g",
                                     k ? ", " : "", w->id, w->component[0] ? w->component : "no set",
                                     w->scaled_jacobian);
            if (len > 0) used += (size_t)len;
        }
        return hg_fail("mesh not fit for FEA: %lld inverted and %lld degenerate elements "
                       "(scaled Jacobian <= 0); worst: %s",
                       (long long)out->n_inverted, (long long)out->n_degenerate, list);
    }
    return 0;
}

void hg_fea_print_worst(FILE *f, const hg_fea_mesh_check *c) {
    for (int k = 0; k < c->n_worst; k++) {
        const hg_fea_elem_quality *w = &c->worst[k];
        if (w->scaled_jacobian > 1.5) fprintf(f, "%selement %lld (%s): degenerate", k ? ", " : "", w->id, w->component);
        else fprintf(f, "%selement %lld (%s): %.4f", k ? ", " : "", w->id, w->component, w->scaled_jacobian);
    }
    fputc('\n', f);
}
