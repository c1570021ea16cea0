/* CalculiX decks (mesh/fea/fea.h): the analysis deck a mesh and a model description make. */
#include "mesh/fea/fea.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "mesh/io.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"

/* CalculiX stops with "*ERROR in splitline" beyond 16 entries on a data line. */
enum { FEA_PER_LINE = 16 };

hg_fea_step hg_fea_step_default(void) {
    return (hg_fea_step){.nlgeom = true, .max_increments = 100, .initial = 0.1, .period = 1.0,
                      .min_inc = 1e-5, .max_inc = 0.25};
}

/* ---- deck ----------------------------------------------------------------------------- */

static bool has_elset(const hg_mesh *m, const char *name) {
    if (!name) return false;
    for (int s = 0; s < m->n_elsets; s++)
        if (!strcasecmp(m->elsets[s].name, name)) return true;
    return false;
}
static bool has_nset(const hg_mesh *m, const char *name) {
    if (!name) return false;
    for (int s = 0; s < m->n_nsets; s++)
        if (!strcasecmp(m->nsets[s].name, name)) return true;
    return false;
}
static const hg_mesh_surface *find_surface_ci(const hg_mesh *m, const char *name) {
    if (!name) return NULL;
    for (int s = 0; s < m->n_surfaces; s++)
        if (!strcasecmp(m->surfaces[s].name, name)) return &m->surfaces[s];
    return NULL;
}

static int check_model(const hg_mesh *m, const hg_fea_model *md) {
    if (!m || !md) return hg_fail("FEA deck: NULL mesh or model");
    if (m->type != HG_MESH_HEX8)
        return hg_fail("FEA deck: hexahedral meshes only (got %s)", hg_mesh_elem_type_name(m->type));
    if (m->n_elems == 0) return hg_fail("FEA deck: the mesh has no elements");
    const char *en = md->elem_name ? md->elem_name : "C3D8I";
    if (strcasecmp(en, "C3D8") && strcasecmp(en, "C3D8I") && strcasecmp(en, "C3D8R"))
        return hg_fail("FEA deck: element type '%s' is not a linear hexahedron (C3D8, C3D8I, C3D8R)", en);
    if (md->n_materials < 1 || !md->materials) return hg_fail("FEA deck: no material");
    for (int i = 0; i < md->n_materials; i++) {
        const hg_fea_material *a = &md->materials[i];
        if (!a->name || !a->name[0]) return hg_fail("FEA deck: material %d has no name", i);
        if (!has_elset(m, a->elset))
            return hg_fail("FEA deck: material %s: element set '%s' not in the mesh", a->name,
                           a->elset ? a->elset : "(null)");
        if (a->kind == HG_FEA_NEO_HOOKE) {
            if (!(a->c10 > 0) || !isfinite(a->c10))
                return hg_fail("FEA deck: material %s: neo-Hooke C10 = %g must be > 0", a->name, a->c10);
            /* ccx silently replaces D1 = 0 (incompressible) by its own value: demand one */
            if (!(a->d1 > 0) || !isfinite(a->d1))
                return hg_fail("FEA deck: material %s: neo-Hooke D1 = %g must be > 0", a->name, a->d1);
        } else if (a->kind == HG_FEA_LINEAR_ELASTIC) {
            if (!(a->young > 0) || !isfinite(a->young) || !(a->poisson > -1 && a->poisson < 0.5))
                return hg_fail("FEA deck: material %s: E = %g, nu = %g out of range", a->name,
                               a->young, a->poisson);
        } else {
            return hg_fail("FEA deck: material %s: unknown kind %d", a->name, (int)a->kind);
        }
        if (!(a->density >= 0) || !isfinite(a->density))
            return hg_fail("FEA deck: material %s: density %g must be >= 0", a->name, a->density);
        if (md->prestep.on && !(a->density > 0))
            return hg_fail("FEA deck: material %s: a damped pre-step needs a density > 0", a->name);
    }
    for (int i = 0; i < md->n_fixes; i++) {
        const hg_fea_fix *b = &md->fixes[i];
        if (!has_nset(m, b->nset))
            return hg_fail("FEA deck: boundary condition on node set '%s' not in the mesh",
                           b->nset ? b->nset : "(null)");
        if (b->dof_first < 1 || b->dof_last > 3 || b->dof_first > b->dof_last)
            return hg_fail("FEA deck: boundary condition on %s: dofs %d..%d (1..3 expected)", b->nset,
                           b->dof_first, b->dof_last);
    }
    for (int i = 0; i < md->n_pressures; i++) {
        const hg_fea_pressure *p = &md->pressures[i];
        if (!find_surface_ci(m, p->surface))
            return hg_fail("FEA deck: pressure on surface '%s' not in the mesh", p->surface ? p->surface : "(null)");
        if (!isfinite(p->value)) return hg_fail("FEA deck: pressure on %s is not finite", p->surface);
    }
    for (int i = 0; i < md->n_contacts; i++) {
        const hg_fea_contact *c = &md->contacts[i];
        if (!find_surface_ci(m, c->slave) || !find_surface_ci(m, c->master))
            return hg_fail("FEA deck: contact pair %s / %s: surface not in the mesh",
                           c->slave ? c->slave : "(null)", c->master ? c->master : "(null)");
    }
    if (md->n_contacts && !(md->contact_stiffness > 0))
        return hg_fail("FEA deck: contact stiffness %g must be > 0", md->contact_stiffness);
    if (!(md->friction >= 0) || !isfinite(md->friction))
        return hg_fail("FEA deck: friction coefficient %g must be >= 0", md->friction);
    if (md->n_contacts && md->friction > 0 && !(md->stick_slope > 0 && isfinite(md->stick_slope)))
        return hg_fail("FEA deck: stick slope %g must be > 0 with friction", md->stick_slope);
    for (int i = 0; i < md->n_ties; i++) {
        const hg_fea_tie *t = &md->ties[i];
        if (!has_nset(m, t->slave_nset) || !find_surface_ci(m, t->master_surface))
            return hg_fail("FEA deck: tie %s -> %s: node set or surface not in the mesh",
                           t->slave_nset ? t->slave_nset : "(null)",
                           t->master_surface ? t->master_surface : "(null)");
    }
    for (int i = 0; i < md->n_print_elsets; i++)
        if (!has_elset(m, md->print_elsets[i]))
            return hg_fail("FEA deck: output element set '%s' not in the mesh", md->print_elsets[i]);
    const hg_fea_step *s = &md->step;
    if (s->max_increments < 1 || !(s->initial > 0) || !(s->period > 0) || !(s->min_inc > 0) ||
        !(s->max_inc >= s->min_inc) || s->initial > s->period || s->min_inc > s->initial ||
        !(s->correction_tol >= 0 && s->correction_tol < 1))
        return hg_fail("FEA deck: bad step (increments %d, initial %g, period %g, min %g, max %g, correction "
                       "tolerance %g)", s->max_increments, s->initial, s->period, s->min_inc, s->max_inc,
                       s->correction_tol);
    const hg_fea_prestep *d = &md->prestep;
    if (d->on && (!(d->period > 0) || !isfinite(d->period) || !(d->hold >= 0) || !isfinite(d->hold) ||
                  !(d->damping >= 0) || !isfinite(d->damping) || !(d->initial > 0) || d->initial > d->period ||
                  !(d->max_inc >= d->initial) || d->max_inc > d->period + d->hold || d->max_increments < 1))
        return hg_fail("FEA deck: bad damped pre-step (period %g, hold %g, damping %g, initial %g, max %g, "
                       "increments %d)", d->period, d->hold, d->damping, d->initial, d->max_inc, d->max_increments);
    return 0;
}

static void write_loads(FILE *f, const hg_fea_model *md, const char *amplitude) {
    if (!md->n_pressures) return;
    if (amplitude) fprintf(f, "*DSLOAD, AMPLITUDE=%s\n", amplitude);
    else fprintf(f, "*DSLOAD\n");
    for (int i = 0; i < md->n_pressures; i++)
        fprintf(f, "%s, P, %.9g\n", md->pressures[i].surface, md->pressures[i].value);
}

/* Everything after the mesh: node surfaces, materials, sections, constraints, the step. */
static void write_model(FILE *f, const hg_mesh *m, const hg_fea_model *md) {
    if (md->print_displacements) {
        fprintf(f, "** all nodes, for *NODE PRINT\n*NSET, NSET=FEA_NALL\n");
        for (int64_t v = 0; v < m->n_nodes; v++)
            fprintf(f, "%lld%s", (long long)(m->node_ids ? m->node_ids[v] : v + 1),
                    (v + 1) % FEA_PER_LINE == 0 || v + 1 == m->n_nodes ? "\n" : ", ");
    }
    fprintf(f, "** ---- materials ----\n");
    for (int i = 0; i < md->n_materials; i++) {
        const hg_fea_material *a = &md->materials[i];
        fprintf(f, "*MATERIAL, NAME=%s\n", a->name);
        if (a->kind == HG_FEA_NEO_HOOKE)
            fprintf(f, "** neo-Hooke: shear modulus %.6g, bulk modulus %.6g\n"
                       "*HYPERELASTIC, NEO HOOKE\n%.9g, %.9g\n", 2 * a->c10, 2 / a->d1, a->c10, a->d1);
        else
            fprintf(f, "*ELASTIC\n%.9g, %.9g\n", a->young, a->poisson);
        if (a->density > 0) fprintf(f, "*DENSITY\n%.9g\n", a->density);
        fprintf(f, "*SOLID SECTION, ELSET=%s, MATERIAL=%s\n", a->elset, a->name);
    }
    if (md->n_fixes) {
        fprintf(f, "** ---- boundary conditions ----\n*BOUNDARY\n");
        for (int i = 0; i < md->n_fixes; i++)
            fprintf(f, "%s, %d, %d, 0.\n", md->fixes[i].nset, md->fixes[i].dof_first, md->fixes[i].dof_last);
    }
    for (int i = 0; i < md->n_ties; i++) {
        const hg_fea_tie *t = &md->ties[i];
        /* ccx ties a node surface (slave) to a face surface (master) */
        fprintf(f, "** tie %d: nodes of %s glued to faces of %s\n", i + 1, t->slave_nset, t->master_surface);
        fprintf(f, "*SURFACE, NAME=FEA_TIE%d_SLAVE, TYPE=NODE\n%s\n", i + 1, t->slave_nset);
        if (t->tolerance > 0) fprintf(f, "*TIE, NAME=FEA_TIE%d, POSITION TOLERANCE=%.6g\n", i + 1, t->tolerance);
        else fprintf(f, "*TIE, NAME=FEA_TIE%d\n", i + 1);
        fprintf(f, "FEA_TIE%d_SLAVE, %s\n", i + 1, t->master_surface);
    }
    if (md->n_contacts) {
        fprintf(f, "** ---- contact: penalty, linear pressure-overclosure%s ----\n"
                   "*SURFACE INTERACTION, NAME=FEA_CONTACT\n"
                   "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n%.9g\n",
                md->friction > 0 ? ", Coulomb friction" : "", md->contact_stiffness);
        if (md->friction > 0) fprintf(f, "*FRICTION\n%.9g, %.9g\n", md->friction, md->stick_slope);
        for (int i = 0; i < md->n_contacts; i++)
            fprintf(f, "*CONTACT PAIR, INTERACTION=FEA_CONTACT, TYPE=SURFACE TO SURFACE\n%s, %s\n",
                    md->contacts[i].slave, md->contacts[i].master);
    }
    const hg_fea_step *s = &md->step;
    const hg_fea_prestep *d = &md->prestep;
    if (d->on) {
        /* ccx takes *AMPLITUDE and *DAMPING only before the first step; a static step ignores
           the damping. The amplitude's time is the step time: ramp, then hold. */
        double total = d->period + d->hold;
        fprintf(f, "** ---- damped dynamic pre-step: the loads ramped and held, overdamped, past limit points ----\n"
                   "*AMPLITUDE, NAME=FEA_PRESTEP\n0., 0., %.9g, 1.",
                d->period);
        if (d->hold > 0) fprintf(f, ", %.9g, 1.", total);
        fprintf(f, "\n*DAMPING, ALPHA=%.9g, BETA=0\n*STEP%s, INC=%d\n*DYNAMIC, ALPHA=-0.3\n%.9g, %.9g, %.9g, %.9g\n",
                d->damping, s->nlgeom ? ", NLGEOM" : "", d->max_increments, d->initial, total, total * 1e-6,
                d->max_inc);
        write_loads(f, md, "FEA_PRESTEP");
        fprintf(f, "*END STEP\n");
    }
    fprintf(f, "** ---- step%s ----\n*STEP%s, INC=%d\n*STATIC\n%.9g, %.9g, %.9g, %.9g\n",
            d->on ? ": static equilibrium at the full load, from the pre-step's end" : "",
            s->nlgeom ? ", NLGEOM" : "", s->max_increments, s->initial, s->period, s->min_inc, s->max_inc);
    if (s->correction_tol > 0) /* R_n, ccx's default, then C_n */
        fprintf(f, "*CONTROLS, PARAMETERS=FIELD, FIELD=DISPLACEMENT\n0.005, %.9g\n", s->correction_tol);
    write_loads(f, md, NULL);
    char freq[32] = "";
    if (md->print_frequency > 1) snprintf(freq, sizeof freq, ", FREQUENCY=%d", md->print_frequency);
    int n_print = md->n_print_elsets ? md->n_print_elsets : md->n_materials;
    for (int i = 0; i < n_print; i++)
        fprintf(f, "*EL PRINT, ELSET=%s%s\nS\n",
                md->n_print_elsets ? md->print_elsets[i] : md->materials[i].elset, freq);
    if (md->print_displacements) fprintf(f, "*NODE PRINT, NSET=FEA_NALL%s\nU\n", freq);
    if (md->frd) fprintf(f, "*NODE FILE\nU\n*EL FILE\nS\n");
    fprintf(f, "*END STEP\n");
}

int hg_fea_write_deck(const hg_mesh *m, const hg_fea_model *md, const char *path) {
    if (!path) return hg_fail("FEA deck: NULL path");
    if (check_model(m, md)) return -1;
    for (int64_t i = 0; i < 3 * m->n_nodes; i++)
        if (!isfinite(m->nodes[i]))
            return hg_fail("%s: node %lld has a non-finite coordinate, deck not written", path,
                           (long long)(i / 3));
    hg_mesh_inp_opts io = {.heading = md->heading ? md->heading : "hexgrad FEA",
                        .elem_name = md->elem_name ? md->elem_name : "C3D8I"};
    hg_afile out;
    if (!hg_afile_open(&out, path, "w")) return -1;
    if (hg_mesh_write_inp_stream(out.f, m, path, &io)) {
        hg_afile_abort(&out);
        return -1;
    }
    write_model(out.f, m, md);
    return hg_afile_commit(&out);
}
