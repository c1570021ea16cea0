/* The procedural aortic-valve template: aortic root wall with three sinuses of Valsalva and
 * three leaflets, linear hexahedra, in a closed (coapting) and an open state that share one
 * topology and node numbering; `opening` in [0,1] interpolates between them (0 = closed).
 * Geometry, parameters and their sources: docs/template.md.
 *
 * Frame: the root's axis is z (inflow at low z, outflow at high z), mm, centred on
 * (center_x, center_y, center_z) so that it sits inside a 64 mm cube (a 64^3 image at 1 mm).
 *
 * What the built mesh holds (0-based indices; the .inp writer makes them 1-based):
 *   elsets   "wall", "leaflet1", "leaflet2", "leaflet3" (disjoint, cover every element)
 *   nsets    "commissure1..3"  one wall node each: inner surface at the top of the hinge curves
 *            "hinge1..3"       one leaflet node each: the nadir of leaflet k's attached edge
 *            "inflow_ring", "outflow_ring"   wall nodes (all layers) at the two ends
 *            "leaflet<k>_attached"  leaflet k's nodes on its attached edge (all layers); they
 *                              lie exactly on faces of "wall_inner": tie them in FEA
 *                              (*TIE, slave = this nset, master = wall_hinge<k> / wall_inner)
 *            "wall_hinge<k>"   the wall inner-surface nodes of the faces those nodes sit on
 *   surfaces "wall_base" (= "wall_inner": the lumen side, extruded outwards), "wall_outer",
 *            "wall_inner_aortic" / "wall_inner_ventricular" (the inner faces above / below
 *            the hinge curves: the two pressure regions of the paper's closure FEA),
 *            "wall_hinge<k>" (the wall inner faces carrying leaflet k's attached nodes),
 *            "leaflet<k>_base" (= "leaflet<k>_ventricular", extruded towards the aorta),
 *            "leaflet<k>_aortic".
 * Element order: wall first, then leaflet1, leaflet2, leaflet3; node order the same. */
#ifndef VALVE_TEMPLATE_H
#define VALVE_TEMPLATE_H
#include <stdio.h>
#include "mesh/mesh.h"

typedef struct valve_template_params {
    /* aortic root (mm; heights measured from the hinge nadirs = basal ring) */
    double annulus_radius;      /* inner radius at the basal ring (and below: inflow tract) */
    double stj_radius;          /* inner radius at the sinotubular junction (and above) */
    double sinus_bulge;         /* extra inner radius in the middle of each sinus */
    double commissure_height;   /* top of the hinge curves (commissures) above the nadir */
    double stj_height;          /* sinotubular junction above the nadir */
    double inflow_length;       /* wall below the nadir */
    double outflow_length;      /* wall above the sinotubular junction */
    double wall_thickness;
    /* leaflets */
    double leaflet_thickness;
    double coaptation_gap;      /* closed: gap between neighbouring leaflets' faces */
    double coaptation_height;   /* closed: height of the central coaptation point */
    double belly;               /* Hermite tangent length at hinge and free edge / chord */
    double coapt_vertical;      /* closed: 0 straight, 1 vertical arrival at the free edge */
    double fillet_radius;       /* closed: rounding of the free edge at the centre */
    double hinge_angle_max;     /* deg: max angle between leaflet and wall normal at the hinge */
    double hinge_grading;       /* hinge node spacing: 0 uniform, k: tips (1-k), middle (1+k) */
    double tip_cut;             /* leaflet tips cut this far from the commissure (no sliver) */
    double tip_shift;           /* leaflet tips sit this far into their sector */
    double open_radius;         /* open: radius of the free edge in the middle of a leaflet */
    double open_drop;           /* open: free edge middle this much below the commissures */
    /* placement */
    double center_x, center_y, center_z;
    double rotation_deg;        /* angle of commissure 1 about z (from +x towards +y) */
    /* resolution */
    int wall_circ;              /* nodes around the wall (multiple of 3) */
    int wall_axial;             /* nodes along the wall */
    int wall_layers;            /* hex layers through the wall */
    int leaflet_nu;             /* nodes from commissure to commissure (odd: a nadir node) */
    int leaflet_nv;             /* nodes from the attached edge to the free edge */
    int leaflet_layers;         /* hex layers through a leaflet */
} valve_template_params;

void valve_template_defaults(valve_template_params *p);
/* "name=value" (a field name above); 0, or -1 with hg_error naming the problem. */
int valve_template_set(valve_template_params *p, const char *assignment);
/* Ranges and consistency (e.g. coaptation below the commissures); 0 or -1 (hg_error). */
int valve_template_check(const valve_template_params *p);
/* The parameter table (for --help and docs): name, default, unit, description. */
typedef struct valve_template_param_info {
    const char *name, *unit, *help;
    int is_int;
    size_t offset;              /* into valve_template_params */
} valve_template_param_info;
int valve_template_param_count(void);
const valve_template_param_info *valve_template_param_at(int i);
double valve_template_param_get(const valve_template_params *p, int i);
void valve_template_print_params(FILE *f, const valve_template_params *p);

/* Node and element counts for these parameters (the same for every opening). */
void valve_template_counts(const valve_template_params *p, int64_t *n_nodes, int64_t *n_elems);

/* Build the template at `opening` (0 = closed, 1 = open, in between: interpolated leaflets;
 * the wall does not move). NULL (hg_error) on bad parameters or opening outside [0,1]. */
hg_mesh *valve_template_build(const valve_template_params *p, double opening);

#endif
