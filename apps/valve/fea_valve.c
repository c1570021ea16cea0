/* Valve-closure loads, materials and constraints (apps/valve/fea_valve.h). */
#include "apps/valve/fea_valve.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "mesh/topology.h"
#include "tensor/error.h"

const char *const valve_fea_components[4] = {"wall", "leaflet1", "leaflet2", "leaflet3"};

static const char *const aortic_surf[3] = {"leaflet1_aortic", "leaflet2_aortic", "leaflet3_aortic"};
static const char *const ventr_surf[3] = {"leaflet1_ventricular", "leaflet2_ventricular", "leaflet3_ventricular"};
static const char *const attached_nset[3] = {"leaflet1_attached", "leaflet2_attached", "leaflet3_attached"};
static const char *const hinge_surf[3] = {"wall_hinge1", "wall_hinge2", "wall_hinge3"};
static const char *const material_name[4] = {"WALL_NEOHOOKE", "LEAFLET1_NEOHOOKE", "LEAFLET2_NEOHOOKE",
                                             "LEAFLET3_NEOHOOKE"};

void valve_fea_defaults(valve_fea_params *p) {
    *p = (valve_fea_params){
        .elem_name = "C3D8I",
        .p_aortic = 0.016,
        .p_ventricular = 0.010,
        .wall_young = 2.0, .wall_poisson = 0.45,
        .leaflet_young = 5.0, .leaflet_poisson = 0.45,
        .contact_stiffness = 50.0,
        .friction = 0.1, .stick_slope = 5.0,   /* why: docs/fea.md, "Convergence" */
        .tie_tolerance = 1.0,
        .density = 1.1e-9,
        /* The pre-step is on by default: predicted leaflets are wavy, and where a bump faces
           the aorta the pressure must invert it, a local snap-through at which the static
           step alone stalls (docs/fea.md, "Wavy leaflets"). Damping 20000/s: overdamped well
           beyond the leaflets' lowest bending modes. It and 5000/s carry the coarse open
           template through its snap-through to the same equilibrium; on the full-size one
           5000/s stalled in the snap and 20000/s went on slowly (docs/fea.md, "Open valves").
           ccx caps the increments near 0.004 s once contact is active: the ramp is some 30
           increments. */
        .prestep = {.on = true, .period = 0.1, .damping = 20000, .initial = 0.002, .max_inc = 0.004,
                    .max_increments = 1000},
        /* Where the ramp ends with the leaflets still moving, the static step may start outside
           Newton's basin at the full load: its first increment is cut back, and smaller
           increments of a load that is already full do not help. Held 0.1 s the motion settles
           (case 0058, docs/fea.md, "The hand-over"). */
        .retry_hold = 0.1,
        .step = hg_fea_step_default(),
    };
}

bool valve_fea_may_retry(const valve_fea_params *p) {
    return p->prestep.on && p->prestep.hold == 0 && p->retry_hold > 0;
}

void valve_fea_neo_hooke(double young, double poisson, double *c10, double *d1) {
    double mu = young / (2 * (1 + poisson));
    double bulk = young / (3 * (1 - 2 * poisson));
    *c10 = mu / 2;
    *d1 = 2 / bulk;
}

static void face_centroid_normal(const hg_mesh *m, int64_t e, int face, double c[3], double n[3]) {
    int64_t v[4];
    int k = hg_mesh_face_nodes(m, e, face, v); /* outward order */
    c[0] = c[1] = c[2] = 0;
    for (int a = 0; a < k; a++)
        for (int d = 0; d < 3; d++) c[d] += m->nodes[3 * v[a] + d] / k;
    const double *p0 = &m->nodes[3 * v[0]], *p1 = &m->nodes[3 * v[1]], *p2 = &m->nodes[3 * v[2]],
                 *p3 = &m->nodes[3 * v[k == 4 ? 3 : 0]];
    /* normal of a quad: cross product of its diagonals (of a tri: of two edges) */
    double a[3], b[3];
    for (int d = 0; d < 3; d++) {
        a[d] = p2[d] - p0[d];
        b[d] = (k == 4 ? p3[d] - p1[d] : p1[d] - p0[d]);
    }
    if (k == 4) {
        n[0] = a[1] * b[2] - a[2] * b[1];
        n[1] = a[2] * b[0] - a[0] * b[2];
        n[2] = a[0] * b[1] - a[1] * b[0];
    } else {
        n[0] = b[1] * a[2] - b[2] * a[1];
        n[1] = b[2] * a[0] - b[0] * a[2];
        n[2] = b[0] * a[1] - b[1] * a[0];
    }
    double len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    if (len > 0) for (int d = 0; d < 3; d++) n[d] /= len;
}

/* Hinge samples: for every aortic face of a leaflet that touches one of its attached nodes, the
 * mean of those attached nodes (a point on the hinge curve) and the face's outward normal
 * (pointing into the aorta). */
typedef struct hinge_sample { double p[3], n[3]; } hinge_sample;

static int split_wall_inner(hg_mesh *m, valve_fea_model *out) {
    const hg_mesh_surface *inner = hg_mesh_find_surface(m, "wall_inner");
    if (!inner) inner = hg_mesh_find_surface(m, "wall_base");
    if (!inner) return hg_fail("valve FEA: the mesh has no surface 'wall_inner' (nor 'wall_base')");
    unsigned char *attached = calloc((size_t)m->n_nodes, 1);
    int64_t cap = 0;
    for (int k = 0; k < 3; k++) cap += hg_mesh_find_surface(m, aortic_surf[k])->n;
    hinge_sample *hs = malloc((size_t)(cap ? cap : 1) * sizeof *hs);
    int64_t *el_a = malloc((size_t)(inner->n ? inner->n : 1) * sizeof *el_a);
    int64_t *el_v = malloc((size_t)(inner->n ? inner->n : 1) * sizeof *el_v);
    int8_t *fa = malloc((size_t)(inner->n ? inner->n : 1));
    int8_t *fv = malloc((size_t)(inner->n ? inner->n : 1));
    int rc = -1;
    if (!attached || !hs || !el_a || !el_v || !fa || !fv) { hg_fail("valve FEA: out of memory"); goto done; }
    int64_t ns = 0;
    for (int k = 0; k < 3; k++) {
        const hg_mesh_set *att = hg_mesh_find_nset(m, attached_nset[k]);
        for (int64_t i = 0; i < att->n; i++)
            if (att->ids[i] >= 0 && att->ids[i] < m->n_nodes) attached[att->ids[i]] = 1;
        const hg_mesh_surface *s = hg_mesh_find_surface(m, aortic_surf[k]);
        for (int64_t i = 0; i < s->n; i++) {
            int64_t v[4];
            int nv = hg_mesh_face_nodes(m, s->elem[i], s->face[i], v);
            if (nv < 0) { hg_fail("valve FEA: %s: bad face %d of element %lld", aortic_surf[k], s->face[i], (long long)s->elem[i]); goto done; }
            double p[3] = {0, 0, 0};
            int n_att = 0;
            for (int a = 0; a < nv; a++)
                if (attached[v[a]]) {
                    n_att++;
                    for (int d = 0; d < 3; d++) p[d] += m->nodes[3 * v[a] + d];
                }
            if (!n_att) continue;
            double c[3];
            face_centroid_normal(m, s->elem[i], s->face[i], c, hs[ns].n);
            for (int d = 0; d < 3; d++) hs[ns].p[d] = p[d] / n_att;
            ns++;
        }
    }
    if (ns == 0) { hg_fail("valve FEA: no leaflet aortic face touches an attached node: cannot find the hinges"); goto done; }
    int64_t na = 0, nvn = 0;
    for (int64_t i = 0; i < inner->n; i++) {
        double c[3], n[3];
        face_centroid_normal(m, inner->elem[i], inner->face[i], c, n);
        /* nearest hinge sample decides the side */
        int64_t best = 0;
        double bd = INFINITY;
        for (int64_t j = 0; j < ns; j++) {
            double d2 = 0;
            for (int d = 0; d < 3; d++) d2 += (c[d] - hs[j].p[d]) * (c[d] - hs[j].p[d]);
            if (d2 < bd) { bd = d2; best = j; }
        }
        double side = 0;
        for (int d = 0; d < 3; d++) side += (c[d] - hs[best].p[d]) * hs[best].n[d];
        if (side >= 0) { el_a[na] = inner->elem[i]; fa[na++] = inner->face[i]; }
        else { el_v[nvn] = inner->elem[i]; fv[nvn++] = inner->face[i]; }
    }
    if (na == 0 || nvn == 0) {
        hg_fail("valve FEA: the hinge curves do not split the wall's lumen surface (%lld aortic, %lld ventricular faces)",
                (long long)na, (long long)nvn);
        goto done;
    }
    /* re-running on a mesh that has them already (e.g. read back from a deck): replace nothing */
    if (!hg_mesh_find_surface(m, "fea_wall_aortic") && hg_mesh_add_surface(m, "fea_wall_aortic", el_a, fa, na)) goto done;
    if (!hg_mesh_find_surface(m, "fea_wall_ventricular") && hg_mesh_add_surface(m, "fea_wall_ventricular", el_v, fv, nvn)) goto done;
    out->n_wall_aortic = na;
    out->n_wall_ventricular = nvn;
    rc = 0;
done:
    free(attached);
    free(hs);
    free(el_a);
    free(el_v);
    free(fa);
    free(fv);
    return rc;
}

/* Contact surface of leaflet k: its ventricular faces plus its rim (the boundary faces that are
 * neither aortic nor ventricular nor on the tied hinge edge: the free edge and the tips), so
 * that the surface wraps round the free edge where neighbouring leaflets meet; a slave point
 * sliding over a bare surface edge made Newton oscillate there. */
static int add_contact_surface(hg_mesh *m, int k, const char *name) {
    const hg_mesh_set *el = hg_mesh_find_elset(m, valve_fea_components[1 + k]);
    const hg_mesh_surface *ven = hg_mesh_find_surface(m, ventr_surf[k]), *aor = hg_mesh_find_surface(m, aortic_surf[k]);
    const hg_mesh_set *att = hg_mesh_find_nset(m, attached_nset[k]);
    hg_mesh_surface bnd = {0};
    if (hg_mesh_boundary_surface(m, el, &bnd)) return -1;
    int64_t cap = bnd.n + ven->n;
    int64_t *elem = malloc((size_t)(cap ? cap : 1) * sizeof *elem);
    int8_t *face = malloc((size_t)(cap ? cap : 1));
    unsigned char *is_att = calloc((size_t)m->n_nodes, 1);
    int rc = -1;
    if (!elem || !face || !is_att) { hg_fail("valve FEA: out of memory"); goto done; }
    for (int64_t i = 0; i < att->n; i++) is_att[att->ids[i]] = 1;
    int64_t n = 0;
    for (int64_t i = 0; i < ven->n; i++) { elem[n] = ven->elem[i]; face[n++] = ven->face[i]; }
    for (int64_t i = 0; i < bnd.n; i++) {
        bool listed = false;
        for (int side = 0; side < 2 && !listed; side++) {
            const hg_mesh_surface *s = side ? aor : ven;
            for (int64_t j = 0; j < s->n; j++)
                if (s->elem[j] == bnd.elem[i] && s->face[j] == bnd.face[i]) { listed = true; break; }
        }
        if (listed) continue;
        int64_t v[4];
        int nv = hg_mesh_face_nodes(m, bnd.elem[i], bnd.face[i], v), n_att = 0;
        for (int a = 0; a < nv; a++) n_att += is_att[v[a]];
        if (n_att == nv) continue;   /* the hinge edge: tied to the wall */
        elem[n] = bnd.elem[i];
        face[n++] = bnd.face[i];
    }
    rc = hg_mesh_find_surface(m, name) ? 0 : hg_mesh_add_surface(m, name, elem, face, n);
done:
    hg_mesh_surface_clear(&bnd);
    free(elem);
    free(face);
    free(is_att);
    return rc;
}

static const char *const contact_surf[3] = {"fea_leaflet1_contact", "fea_leaflet2_contact", "fea_leaflet3_contact"};

int valve_fea_prepare(hg_mesh *m, const valve_fea_params *p, valve_fea_model *out) {
    if (!m || !p || !out) return hg_fail("valve FEA: NULL argument");
    memset(out, 0, sizeof *out);
    if (m->type != HG_MESH_HEX8)
        return hg_fail("valve FEA: the mesh has %s elements, hexahedra expected", hg_mesh_elem_type_name(m->type));
    /* everything the template defines and the analysis uses */
    for (int c = 0; c < 4; c++)
        if (!hg_mesh_find_elset(m, valve_fea_components[c]))
            return hg_fail("valve FEA: element set '%s' missing (a mesh with the template's sets is needed)",
                           valve_fea_components[c]);
    const char *nsets[2] = {"inflow_ring", "outflow_ring"};
    for (int i = 0; i < 2; i++)
        if (!hg_mesh_find_nset(m, nsets[i])) return hg_fail("valve FEA: node set '%s' missing", nsets[i]);
    for (int k = 0; k < 3; k++) {
        if (!hg_mesh_find_surface(m, aortic_surf[k])) return hg_fail("valve FEA: surface '%s' missing", aortic_surf[k]);
        if (!hg_mesh_find_surface(m, ventr_surf[k])) return hg_fail("valve FEA: surface '%s' missing", ventr_surf[k]);
        if (!hg_mesh_find_surface(m, hinge_surf[k])) return hg_fail("valve FEA: surface '%s' missing", hinge_surf[k]);
        if (!hg_mesh_find_nset(m, attached_nset[k])) return hg_fail("valve FEA: node set '%s' missing", attached_nset[k]);
    }
    if (split_wall_inner(m, out)) return -1;

    for (int c = 0; c < 4; c++) {
        hg_fea_material *a = &out->materials[c];
        a->name = material_name[c];
        a->elset = valve_fea_components[c];
        a->kind = HG_FEA_NEO_HOOKE;
        a->density = p->density;
        if (c == 0) valve_fea_neo_hooke(p->wall_young, p->wall_poisson, &a->c10, &a->d1);
        else valve_fea_neo_hooke(p->leaflet_young, p->leaflet_poisson, &a->c10, &a->d1);
        out->print_elsets[c] = valve_fea_components[c];
    }
    out->fixes[0] = (hg_fea_fix){"inflow_ring", 1, 3};
    out->fixes[1] = (hg_fea_fix){"outflow_ring", 1, 3};
    int np = 0;
    for (int k = 0; k < 3; k++) {
        out->pressures[np++] = (hg_fea_pressure){aortic_surf[k], p->p_aortic};
        out->pressures[np++] = (hg_fea_pressure){ventr_surf[k], p->p_ventricular};
    }
    out->pressures[np++] = (hg_fea_pressure){"fea_wall_aortic", p->p_aortic};
    out->pressures[np++] = (hg_fea_pressure){"fea_wall_ventricular", p->p_ventricular};
    const char *const *csurf = ventr_surf;
    if (p->contact_rim) {
        for (int k = 0; k < 3; k++)
            if (add_contact_surface(m, k, contact_surf[k])) return -1;
        csurf = contact_surf;
    }
    for (int k = 0; k < 3; k++) {
        out->contacts[k] = (hg_fea_contact){csurf[k], csurf[(k + 1) % 3]};
        out->ties[k] = (hg_fea_tie){attached_nset[k], hinge_surf[k], p->tie_tolerance};
    }
    out->model = (hg_fea_model){
        .heading = "hexgrad valve closure: 16 kPa aortic / 10 kPa ventricular (paper section 3.4)",
        .elem_name = p->elem_name,
        .n_materials = 4, .materials = out->materials,
        .n_fixes = 2, .fixes = out->fixes,
        .n_pressures = np, .pressures = out->pressures,
        .n_contacts = 3, .contacts = out->contacts,
        .contact_stiffness = p->contact_stiffness,
        .friction = p->friction, .stick_slope = p->stick_slope,
        .n_ties = 3, .ties = out->ties,
        .prestep = p->prestep,
        .step = p->step,
        .n_print_elsets = 4, .print_elsets = out->print_elsets,
        .print_displacements = true,
        .print_frequency = 100000,   /* the final state only: the .dat stays small */
        .frd = false,
    };
    return 0;
}
