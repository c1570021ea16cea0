/* The valve-closure analysis (paper section 3.4) on a mesh with the template's sets and
 * surfaces (apps/valve/template.h): which surface carries which pressure, the materials of
 * wall and leaflets, the fixed rings, leaflet-to-wall ties and leaflet-leaflet contact, as a
 * generic mesh/fea/fea.h model. Choices and their sources: docs/fea.md.
 *
 *   materials  wall: neo-Hooke from E = 2 MPa, nu = 0.45; leaflets: neo-Hooke from E = 5 MPa,
 *              nu = 0.45 (isotropic post-transition modulus of Hamid, Sabbah & Stein 1985)
 *   fixed      "inflow_ring" and "outflow_ring": all three displacements
 *   ties       "leaflet<k>_attached" nodes glued to the faces of "wall_hinge<k>"
 *   contact    leaflet<k>_ventricular <-> leaflet<k+1>_ventricular (the faces that meet in
 *              coaptation), surface to surface, linear penalty
 *   pressure   16 kPa on "leaflet<k>_aortic" and on the wall's lumen faces on the aortic side
 *              of the hinge curves (sinuses and above: surface "fea_wall_aortic", added);
 *              10 kPa on "leaflet<k>_ventricular" and on the lumen faces below the hinges
 *              (intervalvular fibrosa / outflow tract: "fea_wall_ventricular", added).
 *              Both ramp together, so the net 6 kPa on each leaflet comes from the aorta,
 *              onto its concave side, stretching it like a hammock (this converges; loading
 *              the convex ventricular side alone buckles it). */
#ifndef VALVE_FEA_VALVE_H
#define VALVE_FEA_VALVE_H
#include "mesh/fea/fea.h"
#include "mesh/mesh.h"

typedef struct valve_fea_params {
    const char *elem_name;        /* C3D8I (default), C3D8, C3D8R */
    double p_aortic;              /* MPa: 0.016 */
    double p_ventricular;         /* MPa: 0.010 */
    double wall_young, wall_poisson;
    double leaflet_young, leaflet_poisson;
    double contact_stiffness;     /* MPa/mm */
    double friction, stick_slope; /* leaflet-leaflet Coulomb friction (0: none), MPa/mm */
    double tie_tolerance;         /* mm */
    bool contact_rim;             /* contact surfaces: ventricular faces + free edge and tips
                                     ("fea_leaflet<k>_contact") instead of ventricular only */
    double density;               /* t/mm^3 of wall and leaflets: 1.1e-9 (soft tissue) */
    hg_fea_prestep prestep;       /* damped dynamic pre-step (docs/fea.md, "Open valves") */
    double retry_hold;            /* s: when the static step's first increment after a pre-step
                                     without hold is cut back, run again with this hold (0: no
                                     retry; docs/fea.md, "The hand-over") */
    hg_fea_step step;
} valve_fea_params;

void valve_fea_defaults(valve_fea_params *p);

/* Does a run with p stop at a failed hand-over from the pre-step and run again held
 * (pre-step on, no hold of its own, retry_hold > 0)? */
bool valve_fea_may_retry(const valve_fea_params *p);

/* Neo-Hooke C10, D1 matching a small-strain E, nu: mu = E / (2 (1 + nu)) = 2 C10,
 * K = E / (3 (1 - 2 nu)) = 2 / D1. */
void valve_fea_neo_hooke(double young, double poisson, double *c10, double *d1);

/* The model and the storage it points into (names point into static strings or the mesh). */
typedef struct valve_fea_model {
    hg_fea_material materials[4];
    hg_fea_fix fixes[2];
    hg_fea_pressure pressures[8];
    hg_fea_contact contacts[3];
    hg_fea_tie ties[3];
    const char *print_elsets[4];
    hg_fea_model model;
    int64_t n_wall_aortic, n_wall_ventricular;   /* lumen faces on each side of the hinges */
} valve_fea_model;

/* Checks that m has the template's sets and surfaces, adds the surfaces
 * "fea_wall_aortic" / "fea_wall_ventricular" (the split of "wall_inner" by the hinge curves:
 * a lumen face is aortic when it lies on the aortic-normal side of the nearest leaflet
 * face at the hinge) and fills *out. 0, or -1 with hg_error naming what is missing. */
int valve_fea_prepare(hg_mesh *m, const valve_fea_params *p, valve_fea_model *out);

/* The component element sets, in report order. */
extern const char *const valve_fea_components[4];

#endif
