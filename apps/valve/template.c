/* The procedural aortic-valve template (template.h; geometry explained in docs/template.md).
 *
 * Construction, in a local frame (z = root axis, z = 0 at the hinge nadirs), then moved to
 * the centre:
 *  1. Wall: a periodic structured grid (theta, z) of inner-surface points, radius
 *     R(theta, z) = base profile (annulus -> sinotubular junction) + one sinus bulge per
 *     sector, which is zero on and below that sector's hinge curve and at the junction;
 *     extruded outwards along the grid normals in wall_layers layers.
 *  2. Leaflet k, between commissures k and k+1: a structured grid (u across, v from the
 *     attached edge to the free edge). The attached edge (v = 0) is the hinge curve, a
 *     half-ellipse in (angle, height) on the wall, evaluated ON the wall's discrete inner
 *     surface. The free edge (v = 1) depends on the opening: closed, two straight lines from
 *     the tips to the centre along the coaptation lines (offset by half the gap, filleted at
 *     the centre); open, an arc near the wall; in between, blended linearly. Each grid
 *     line u = const is a cubic Hermite curve from the hinge (leaving the wall near its
 *     inward normal) to the free edge. The tips are cut (u = 0 and u = 1 join the hinge to
 *     the free edge tip_cut below / inside the commissure) so that no element degenerates
 *     where the two edges would meet.
 *  3. Thickness: towards the aortic side along the grid normal, except near the attached
 *     edge, where the direction turns into the wall's tangent plane so that the attached
 *     side face lies on the wall (its nodes are evaluated on the wall surface again). */
#include "apps/valve/template.h"
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include "mesh/extrude.h"
#include "tensor/error.h"

#define PI 3.14159265358979323846
/* Smoothing passes over the wall thickness directions (see build_wall). */
enum { WALL_NORMAL_SMOOTHING = 8 };
/* The free edge rejoins the coaptation line within TIP_DECAY * tip_cut of the tip. */
#define TIP_DECAY 1.0

/* ---- parameters ---------------------------------------------------------------------------- */

void valve_template_defaults(valve_template_params *p) {
    *p = (valve_template_params){
        .annulus_radius = 12.0,
        .stj_radius = 13.0,
        .sinus_bulge = 4.0,
        .commissure_height = 18.5,
        .stj_height = 20.0,
        .inflow_length = 4.0,
        .outflow_length = 4.0,
        .wall_thickness = 1.8,
        .leaflet_thickness = 0.6,
        .coaptation_gap = 0.4,
        .coaptation_height = 13.0,
        .belly = 1.0,
        .coapt_vertical = 0.6,
        .fillet_radius = 1.2,
        .hinge_angle_max = 30.0,
        .hinge_grading = 0.5,
        .tip_cut = 2.5,
        .tip_shift = 1.0,
        .open_radius = 10.5,
        .open_drop = 1.0,
        .center_x = 31.5, .center_y = 31.5, .center_z = 31.5,
        .rotation_deg = 90.0,
        .wall_circ = 96,
        .wall_axial = 20,
        .wall_layers = 2,
        .leaflet_nu = 65,
        .leaflet_nv = 33,
        .leaflet_layers = 1,
    };
}

#define P_D(f, unit, help) {#f, unit, help, 0, offsetof(valve_template_params, f)}
#define P_I(f, help) {#f, "", help, 1, offsetof(valve_template_params, f)}
static const valve_template_param_info param_table[] = {
    P_D(annulus_radius, "mm", "inner radius at the basal ring (hinge nadirs) and below"),
    P_D(stj_radius, "mm", "inner radius at the sinotubular junction and above"),
    P_D(sinus_bulge, "mm", "extra inner radius in the middle of each sinus of Valsalva"),
    P_D(commissure_height, "mm", "commissures (tops of the hinge curves) above the nadir"),
    P_D(stj_height, "mm", "sinotubular junction above the nadir (> commissure_height)"),
    P_D(inflow_length, "mm", "wall below the nadir"),
    P_D(outflow_length, "mm", "wall above the sinotubular junction"),
    P_D(wall_thickness, "mm", "aortic wall thickness"),
    P_D(leaflet_thickness, "mm", "leaflet thickness"),
    P_D(coaptation_gap, "mm", "closed: gap between neighbouring leaflets"),
    P_D(coaptation_height, "mm", "closed: central coaptation point above the nadir"),
    P_D(belly, "", "leaflet belly: Hermite tangent length / chord length"),
    P_D(coapt_vertical, "", "closed: 0 straight, 1 vertical arrival at the free edge"),
    P_D(fillet_radius, "mm", "closed: rounding of the free edge at the centre"),
    P_D(hinge_angle_max, "deg", "max angle of the leaflet to the wall normal at the hinge"),
    P_D(hinge_grading, "", "hinge node spacing: 0 uniform, k: tips (1-k), middle (1+k)"),
    P_D(tip_cut, "mm", "leaflet tips end this far below/inside the commissure"),
    P_D(tip_shift, "mm", "leaflet tips sit this far into their sector"),
    P_D(open_radius, "mm", "open: radius of the free edge in the middle of a leaflet"),
    P_D(open_drop, "mm", "open: free edge middle below the commissures"),
    P_D(center_x, "mm", "x of the root axis"),
    P_D(center_y, "mm", "y of the root axis"),
    P_D(center_z, "mm", "z of the middle of the wall"),
    P_D(rotation_deg, "deg", "angle of commissure 1 about z, from +x towards +y"),
    P_I(wall_circ, "wall nodes around (multiple of 3)"),
    P_I(wall_axial, "wall nodes along the axis"),
    P_I(wall_layers, "hex layers through the wall"),
    P_I(leaflet_nu, "leaflet nodes from commissure to commissure (odd)"),
    P_I(leaflet_nv, "leaflet nodes from the attached edge to the free edge"),
    P_I(leaflet_layers, "hex layers through a leaflet"),
};
#undef P_D
#undef P_I
enum { N_PARAMS = (int)(sizeof param_table / sizeof param_table[0]) };

int valve_template_param_count(void) { return N_PARAMS; }
const valve_template_param_info *valve_template_param_at(int i) {
    return i >= 0 && i < N_PARAMS ? &param_table[i] : NULL;
}
double valve_template_param_get(const valve_template_params *p, int i) {
    const valve_template_param_info *pi = valve_template_param_at(i);
    if (!pi) return NAN;
    const char *base = (const char *)p + pi->offset;
    return pi->is_int ? (double)*(const int *)base : *(const double *)base;
}

void valve_template_print_params(FILE *f, const valve_template_params *p) {
    for (int i = 0; i < N_PARAMS; i++) {
        const valve_template_param_info *pi = &param_table[i];
        fprintf(f, "  %-18s %8g %-3s %s\n", pi->name, valve_template_param_get(p, i), pi->unit, pi->help);
    }
}

int valve_template_set(valve_template_params *p, const char *assignment) {
    const char *eq = strchr(assignment, '=');
    if (!eq || eq == assignment)
        return hg_fail("template parameter '%s': expected name=value", assignment);
    size_t len = (size_t)(eq - assignment);
    for (int i = 0; i < N_PARAMS; i++) {
        const valve_template_param_info *pi = &param_table[i];
        if (strlen(pi->name) != len || strncmp(pi->name, assignment, len)) continue;
        const char *val = eq + 1;
        char *end;
        if (pi->is_int) {
            long v = strtol(val, &end, 10);
            if (end == val || *end || v < -1000000 || v > 1000000)
                return hg_fail("template parameter %s: '%s' is not an integer", pi->name, val);
            *(int *)((char *)p + pi->offset) = (int)v;
        } else {
            double v = strtod(val, &end);
            if (end == val || *end || !isfinite(v))
                return hg_fail("template parameter %s: '%s' is not a finite number", pi->name, val);
            *(double *)((char *)p + pi->offset) = v;
        }
        return 0;
    }
    return hg_fail("template parameter '%.*s': unknown (valve template --help lists them)",
                   (int)len, assignment);
}

int valve_template_check(const valve_template_params *p) {
#define NEED(cond, ...) do { if (!(cond)) return hg_fail("template parameters: " __VA_ARGS__); } while (0)
    for (int i = 0; i < N_PARAMS; i++)
        NEED(isfinite(valve_template_param_get(p, i)), "%s is not finite", param_table[i].name);
    NEED(p->annulus_radius > 2 && p->stj_radius > 2, "radii must exceed 2 mm");
    NEED(p->sinus_bulge >= 0 && p->sinus_bulge < p->annulus_radius, "sinus_bulge must be in [0, annulus_radius)");
    NEED(p->commissure_height > 2, "commissure_height must exceed 2 mm");
    NEED(p->stj_height > p->commissure_height, "stj_height (%g) must exceed commissure_height (%g)",
         p->stj_height, p->commissure_height);
    NEED(p->inflow_length > 0 && p->outflow_length > 0, "inflow_length and outflow_length must be > 0");
    NEED(p->wall_thickness > 0 && p->wall_thickness < p->annulus_radius / 2, "wall_thickness out of range");
    NEED(p->leaflet_thickness > 0 && p->leaflet_thickness < p->tip_cut,
         "leaflet_thickness must be in (0, tip_cut)");
    NEED(p->coaptation_gap > 0 && p->coaptation_gap < 2, "coaptation_gap must be in (0, 2) mm");
    NEED(p->coaptation_height > 0 && p->coaptation_height < p->commissure_height,
         "coaptation_height must be in (0, commissure_height)");
    NEED(p->belly > 0 && p->belly <= 2, "belly must be in (0, 2]");
    NEED(p->coapt_vertical >= 0 && p->coapt_vertical <= 1, "coapt_vertical must be in [0, 1]");
    NEED(p->fillet_radius > p->leaflet_thickness && p->fillet_radius < p->tip_cut * 2,
         "fillet_radius must be in (leaflet_thickness, 2 tip_cut)");
    NEED(p->hinge_grading >= 0 && p->hinge_grading < 0.9, "hinge_grading must be in [0, 0.9)");
    NEED(p->hinge_angle_max >= 0 && p->hinge_angle_max <= 80, "hinge_angle_max must be in [0, 80] deg");
    NEED(p->tip_cut > 0 && p->tip_cut < p->commissure_height / 3 &&
         p->tip_cut < fmin(p->annulus_radius, p->stj_radius) / 3, "tip_cut out of range");
    NEED(p->tip_shift >= 0 && p->tip_shift <= p->tip_cut, "tip_shift must be in [0, tip_cut]");
    NEED(p->open_radius > 2 && p->open_radius < fmin(p->annulus_radius, p->stj_radius) - p->leaflet_thickness,
         "open_radius must be in (2, min radius - leaflet_thickness)");
    NEED(p->open_drop >= 0 && p->open_drop < p->commissure_height / 2, "open_drop out of range");
    NEED(p->wall_circ >= 12 && p->wall_circ % 3 == 0, "wall_circ must be a multiple of 3, >= 12");
    NEED(p->wall_axial >= 4, "wall_axial must be >= 4");
    NEED(p->wall_layers >= 1 && p->wall_layers <= 16, "wall_layers must be in 1..16");
    NEED(p->leaflet_nu >= 5 && p->leaflet_nu % 2 == 1, "leaflet_nu must be odd, >= 5");
    NEED(p->leaflet_nv >= 3, "leaflet_nv must be >= 3");
    NEED(p->leaflet_layers >= 1 && p->leaflet_layers <= 16, "leaflet_layers must be in 1..16");
#undef NEED
    return 0;
}

void valve_template_counts(const valve_template_params *p, int64_t *n_nodes, int64_t *n_elems) {
    int64_t wn = (int64_t)p->wall_circ * p->wall_axial * (p->wall_layers + 1);
    int64_t we = (int64_t)p->wall_circ * (p->wall_axial - 1) * p->wall_layers;
    int64_t ln = (int64_t)p->leaflet_nu * p->leaflet_nv * (p->leaflet_layers + 1);
    int64_t le = (int64_t)(p->leaflet_nu - 1) * (p->leaflet_nv - 1) * p->leaflet_layers;
    if (n_nodes) *n_nodes = wn + 3 * ln;
    if (n_elems) *n_elems = we + 3 * le;
}

/* ---- geometry ------------------------------------------------------------------------------ */

typedef struct { double x, y, z; } v3;
static v3 v3_add(v3 a, v3 b) { return (v3){a.x + b.x, a.y + b.y, a.z + b.z}; }
static v3 v3_sub(v3 a, v3 b) { return (v3){a.x - b.x, a.y - b.y, a.z - b.z}; }
static v3 v3_scale(v3 a, double s) { return (v3){a.x * s, a.y * s, a.z * s}; }
static double v3_dot(v3 a, v3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static double v3_norm(v3 a) { return sqrt(v3_dot(a, a)); }
static v3 v3_unit(v3 a) { double n = v3_norm(a); return n > 0 ? v3_scale(a, 1 / n) : a; }
static v3 v3_lerp(v3 a, v3 b, double t) { return v3_add(a, v3_scale(v3_sub(b, a), t)); }
static double smoothstep(double t) { t = t < 0 ? 0 : t > 1 ? 1 : t; return t * t * (3 - 2 * t); }

/* Everything the builder derives from the parameters. */
typedef struct geom {
    const valve_template_params *p;
    double theta0;          /* angle of commissure 1 (rad) */
    double z_in, dz;        /* wall rows: z_in + j dz, j = 0 .. wall_axial-1 (local z) */
    int row_commissure;     /* wall row at commissure_height */
    double half_angle;      /* A: hinge curve spans local angles [-A, A] of its sector */
    double psi0;            /* hinge curve parameter at the cut tips */
    double gap_half;        /* half the coaptation gap */
    const double *wall_inner; /* (wall_axial, wall_circ, 3) inner nodes, local frame */
} geom;

/* Base radius profile: annulus radius up to the nadir, a smooth rise to the STJ, STJ radius. */
static double base_radius(const valve_template_params *p, double z) {
    return p->annulus_radius + (p->stj_radius - p->annulus_radius) * smoothstep(z / p->stj_height);
}

/* Height of the hinge curve of a sector at local angle a (0 = sinus middle). */
static double hinge_height(const geom *g, double a) {
    double A = g->half_angle, r = a / A;
    if (fabs(r) >= 1) return g->p->commissure_height;
    return g->p->commissure_height * (1 - sqrt(1 - r * r));
}

/* Local angle within the sector of angle theta, in [-60, 60) degrees (rad), and the sector. */
static double sector_angle(const geom *g, double theta, int *sector) {
    double t = theta - g->theta0 - PI / 3;            /* sector 0 centred at theta0 + 60 deg */
    double w = 2 * PI / 3;
    double k = floor((t + PI / 3) / w);
    if (sector) *sector = ((int)k % 3 + 3) % 3;
    return t - k * w;
}

/* Analytic inner radius of the wall. */
static double wall_radius(const geom *g, double theta, double z) {
    const valve_template_params *p = g->p;
    double r = base_radius(p, z);
    double a = sector_angle(g, theta, NULL);
    double zh = hinge_height(g, a);
    if (z > zh && z < p->stj_height) {
        double s = (z - zh) / (p->stj_height - zh);
        r += p->sinus_bulge * cos(1.5 * a) * sin(PI * s);
    }
    return r;
}

static v3 wall_analytic(const geom *g, double theta, double z) {
    double r = wall_radius(g, theta, z);
    return (v3){r * cos(theta), r * sin(theta), z};
}

/* Point of the wall's DISCRETE inner surface at (theta, z): bilinear in the inner-node grid,
 * so it lies exactly on a face of the wall's first hex layer. Also returns that cell. */
static v3 wall_point(const geom *g, double theta, double z, int *cell_i, int *cell_j) {
    int nc = g->p->wall_circ, nz = g->p->wall_axial;
    double fi = (theta - g->theta0) / (2 * PI) * nc;
    fi -= floor(fi / nc) * nc;
    double fj = (z - g->z_in) / g->dz;
    if (fj < 0) fj = 0;
    if (fj > nz - 1) fj = nz - 1;
    int i0 = (int)floor(fi), j0 = (int)floor(fj);
    if (i0 >= nc) i0 = nc - 1;
    if (j0 >= nz - 1) j0 = nz - 2;
    double s = fi - i0, t = fj - j0;
    int i1 = (i0 + 1) % nc;
    const double *w = g->wall_inner;
    v3 c[4];
    int ii[4] = {i0, i1, i1, i0}, jj[4] = {j0, j0, j0 + 1, j0 + 1};
    for (int k = 0; k < 4; k++) {
        const double *q = w + 3 * ((int64_t)jj[k] * nc + ii[k]);
        c[k] = (v3){q[0], q[1], q[2]};
    }
    if (cell_i) *cell_i = i0;
    if (cell_j) *cell_j = j0;
    return v3_add(v3_add(v3_scale(c[0], (1 - s) * (1 - t)), v3_scale(c[1], s * (1 - t))),
                  v3_add(v3_scale(c[2], s * t), v3_scale(c[3], (1 - s) * t)));
}

/* Hinge curve of the sector centred at angle phi, parameter psi in [psi0, pi - psi0]:
 * local angle -A cos(psi), height Hc (1 - sin(psi)). Returns (theta, z). */
static void hinge_param(const geom *g, double phi, double psi, double *theta, double *z) {
    *theta = phi - g->half_angle * cos(psi);
    *z = g->p->commissure_height * (1 - sin(psi));
}

/* Free edge point of a leaflet in its local frame (x along the sector bisector, y towards
 * increasing angle), u in [0, 1], at opening s. */
static v3 free_edge_local(const geom *g, double u, double s) {
    const valve_template_params *p = g->p;
    double d = g->gap_half, rho = p->fillet_radius;
    /* closed: along the coaptation line of commissure k (angle -60 deg), offset by d into the
     * sector, from the tip (tip_cut inside the wall) towards the centre, where the two lines
     * of the leaflet meet at 120 deg: that corner is rounded with radius rho, else the
     * thickness (towards the inside of the corner) would fold the elements there. */
    double rc = base_radius(p, p->commissure_height);
    double s0 = rc * cos(asin(d / rc)) - p->tip_cut;       /* along the line, at the tip */
    double sc = d / sqrt(3.0);                              /* where the offset lines meet */
    double cx = 0.5, cy = -sqrt(3.0) / 2, px = sqrt(3.0) / 2, py = 0.5;
    double lam_t = rho / sqrt(3.0);                         /* tangent point before the corner */
    double l_arm = (s0 - sc) - lam_t, l_half = l_arm + rho * PI / 6;
    double w = fabs(1 - 2 * u);                             /* 1 at the tips, 0 mid-leaflet */
    double ell = (1 - w) * l_half;                          /* path length from the tip */
    double xc, yc;
    if (ell <= l_arm) {
        /* the tip itself sits tip_cut into the sector (so the cut from the hinge runs
         * up, in and sideways: at ~90 deg to the hinge's and both free edges' directions);
         * the free edge joins the coaptation line within 2 tip_cut */
        double along = s0 - ell;
        double side = d + p->tip_shift * (1 - smoothstep(ell / (TIP_DECAY * p->tip_cut)));
        xc = along * cx + side * px;
        yc = along * cy + side * py;
    } else {                                                /* on the fillet arc */
        double ox = d / (sqrt(3.0) / 2) + rho / (sqrt(3.0) / 2);  /* arc centre on the x axis */
        double beta = (ell - l_arm) / rho;                  /* 0 .. pi/6 */
        double a0 = -5 * PI / 6;                            /* direction centre -> tangent pt */
        xc = ox + rho * cos(a0 - beta);
        yc = rho * sin(a0 - beta);
    }
    if (u > 0.5) yc = -yc;
    const double e = 0.25;                                  /* rounds the height profile too */
    double wz = (sqrt(w * w + e * e) - e) / (sqrt(1 + e * e) - e);
    double zc = p->coaptation_height + (p->commissure_height - p->coaptation_height) * wz;
    if (s <= 0) return (v3){xc, yc, zc};
    /* open: an arc from the same tips, radius open_radius mid-leaflet */
    double xt = s0 * cx + (d + p->tip_shift) * px, yt = s0 * cy + (d + p->tip_shift) * py;   /* the tip */
    double r_tip = sqrt(xt * xt + yt * yt), a_tip = atan2(yt, xt);
    double ao = a_tip * (1 - 2 * u);
    double ro = r_tip + (p->open_radius - r_tip) * sin(PI * u);
    double zo = p->commissure_height - p->open_drop * sin(PI * u);
    /* in between: a straight blend of the two points; both lie in the leaflet's convex
     * 120 deg wedge, so every intermediate does too (no leaflet enters its neighbours') */
    return (v3){xc + (ro * cos(ao) - xc) * s, yc + (ro * sin(ao) - yc) * s, zc + (zo - zc) * s};
}

/* ---- building ------------------------------------------------------------------------------- */

static int add_range_elset(hg_mesh *m, const char *name, int64_t first, int64_t n) {
    int64_t *ids = malloc((size_t)(n ? n : 1) * sizeof *ids);
    if (!ids) return hg_fail("template: out of memory");
    for (int64_t k = 0; k < n; k++) ids[k] = first + k;
    int rc = hg_mesh_add_elset(m, name, ids, n);
    free(ids);
    return rc;
}

static int build_wall(hg_mesh *m, hg_mesh_block *wb, geom *g, double *inner) {
    const valve_template_params *p = g->p;
    int nc = p->wall_circ, nz = p->wall_axial;
    for (int j = 0; j < nz; j++)
        for (int i = 0; i < nc; i++) {
            double th = g->theta0 + 2 * PI * i / nc, z = g->z_in + j * g->dz;
            double r = wall_radius(g, th, z);
            double *q = inner + 3 * ((int64_t)j * nc + i);
            q[0] = r * cos(th); q[1] = r * sin(th); q[2] = z;
        }
    int64_t ng = (int64_t)nc * nz;
    double *dir = malloc((size_t)ng * 3 * sizeof *dir);
    if (!dir) return hg_fail("template: out of memory");
    int rc = hg_mesh_grid_normals(nc, nz, true, inner, dir);
    /* The inner surface has creases (the sinus floor along each hinge curve, the
     * commissural ridges): straight offsets would converge behind a concave crease and
     * squeeze the outer layer. Smoothing the directions a few times spreads that out. */
    double *tmp = malloc((size_t)ng * 3 * sizeof *tmp);
    if (!tmp) rc = hg_fail("template: out of memory");
    for (int it = 0; !rc && it < WALL_NORMAL_SMOOTHING; it++) {
        for (int j = 0; j < nz; j++)
            for (int i = 0; i < nc; i++) {
                int jm = j > 0 ? j - 1 : j, jp = j < nz - 1 ? j + 1 : j;
                const double *c = dir + 3 * ((int64_t)j * nc + i);
                const double *a = dir + 3 * ((int64_t)j * nc + (i + nc - 1) % nc);
                const double *b = dir + 3 * ((int64_t)j * nc + (i + 1) % nc);
                const double *d = dir + 3 * ((int64_t)jm * nc + i), *e = dir + 3 * ((int64_t)jp * nc + i);
                double *o = tmp + 3 * ((int64_t)j * nc + i), len = 0;
                for (int k = 0; k < 3; k++) {
                    o[k] = 0.5 * c[k] + 0.125 * (a[k] + b[k] + d[k] + e[k]);
                    len += o[k] * o[k];
                }
                len = sqrt(len);
                for (int k = 0; k < 3; k++) o[k] /= len;
            }
        memcpy(dir, tmp, (size_t)ng * 3 * sizeof *dir);
    }
    free(tmp);
    /* the two end rings stay planar (clean boundary conditions): no axial component there */
    for (int j = 0; j < nz; j += nz - 1)
        for (int i = 0; i < nc; i++) {
            double *d = dir + 3 * ((int64_t)j * nc + i), len = hypot(d[0], d[1]);
            d[0] /= len; d[1] /= len; d[2] = 0;
        }
    for (int64_t k = 0; k < 3 * ng; k++) dir[k] *= p->wall_thickness;
    *wb = (hg_mesh_block){.nu = nc, .nv = nz, .layers = p->wall_layers, .periodic_u = true};
    if (!rc) rc = hg_mesh_block_extrude(m, wb, inner, dir, NULL);
    free(dir);
    if (!rc && wb->flipped) rc = hg_fail("template: wall normals point inwards (internal error)");
    return rc;
}

static v3 v3_cross(v3 a, v3 b) {
    return (v3){a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

/* Rotate unit vector a towards unit vector b by at most max_angle (rad), in their plane. */
static v3 turn_towards(v3 a, v3 b, double max_angle) {
    double c = v3_dot(a, b);
    c = c > 1 ? 1 : c < -1 ? -1 : c;
    double ang = acos(c);
    if (ang <= max_angle) return b;
    v3 perp = v3_sub(b, v3_scale(a, c));
    double pn = v3_norm(perp);
    if (pn < 1e-12) return a;
    perp = v3_scale(perp, 1 / pn);
    return v3_add(v3_scale(a, cos(max_angle)), v3_scale(perp, sin(max_angle)));
}

/* The leaflet's surface curve at u in [0, 1] (commissure k to k+1) in the sector centred at
 * angle phi: from the hinge point H (on the wall's discrete inner surface; cells gets its wall
 * cell and that of top, the attached side's upper point, when not NULL) to the free edge
 * point F, a cubic Hermite with tangents T0, T1 (docs/template.md, "Leaflet surface"). */
typedef struct leaflet_curve { v3 H, T0, F, T1, top; } leaflet_curve;

static leaflet_curve curve_at(const geom *g, double phi, double u, double opening, int *cells) {
    const valve_template_params *p = g->p;
    const double t = p->leaflet_thickness, cph = cos(phi), sph = sin(phi);
    leaflet_curve lc;
    /* graded: slower near the tips, so the hinge and free edge nodes advance at similar
     * speeds there (the grid stays close to orthogonal in the narrow tip regions) */
    double gu = u - p->hinge_grading * sin(2 * PI * u) / (2 * PI);
    double psi = g->psi0 + (PI - 2 * g->psi0) * gu;
    double th, zh;
    hinge_param(g, phi, psi, &th, &zh);
    v3 H = wall_point(g, th, zh, cells ? &cells[0] : NULL, cells ? &cells[1] : NULL);
    /* wall tangents at H (of the smooth analytic surface, over a step of about the
     * leaflet thickness: directions must vary smoothly along the hinge, the faceted
     * discrete surface's do not), outward normal, hinge tangent */
    const double ez = t, eth = t / wall_radius(g, th, zh);
    v3 Wth = v3_scale(v3_sub(wall_analytic(g, th + eth, zh), wall_analytic(g, th - eth, zh)), 0.5 / eth);
    v3 Wz = v3_scale(v3_sub(wall_analytic(g, th, zh + ez), wall_analytic(g, th, zh - ez)), 0.5 / ez);
    v3 nw = v3_unit(v3_cross(Wth, Wz));
    double dth = g->half_angle * sin(psi), dzh = -p->commissure_height * cos(psi);
    v3 Th = v3_unit(v3_add(v3_scale(Wth, dth), v3_scale(Wz, dzh)));
    /* e: in the wall, perpendicular to the hinge, towards the sinus side (the aorta) */
    v3 e = v3_unit(v3_cross(nw, Th));
    /* top of the attached side: the wall point t along e (solve Wth a + Wz b = t e) */
    double a11 = v3_dot(Wth, Wth), a12 = v3_dot(Wth, Wz), a22 = v3_dot(Wz, Wz);
    double b1 = t * v3_dot(Wth, e), b2 = t * v3_dot(Wz, e), det = a11 * a22 - a12 * a12;
    double da = (b1 * a22 - b2 * a12) / det, db = (a11 * b2 - a12 * b1) / det;
    lc.top = wall_point(g, th + da, zh + db, cells ? &cells[2] : NULL, cells ? &cells[3] : NULL);
    /* free edge point and the Hermite curve H -> F: it leaves the wall within
     * hinge_angle_max of the wall's inward normal (perpendicular to the hinge), and
     * reaches the closed free edge turned towards vertical (coaptation) */
    v3 fl = free_edge_local(g, u, opening);
    v3 F = {fl.x * cph - fl.y * sph, fl.x * sph + fl.y * cph, fl.z};
    v3 C = v3_sub(F, H);
    double L = v3_norm(C);
    v3 ch = v3_scale(C, 1 / L);
    /* aim: closed, horizontally inwards (the belly sags below the chord); open, the
     * chord; whichever it is, kept within hinge_angle_max of the wall's inward normal */
    v3 aim = v3_lerp(v3_unit((v3){-cos(th), -sin(th), 0}), ch, opening);
    v3 D0 = turn_towards(v3_scale(nw, -1), v3_unit(aim), p->hinge_angle_max * PI / 180);
    D0 = v3_unit(v3_sub(D0, v3_scale(Th, v3_dot(D0, Th))));
    v3 D1 = v3_unit(v3_lerp(ch, (v3){0, 0, 1}, p->coapt_vertical * (1 - opening)));
    lc.H = H, lc.F = F;
    lc.T0 = v3_scale(D0, p->belly * L), lc.T1 = v3_scale(D1, p->belly * L);
    return lc;
}

static v3 curve_point(const leaflet_curve *c, double v) {
    if (v <= 0) return c->H;
    double v2 = v * v, v3c = v2 * v;
    double h00 = 2 * v3c - 3 * v2 + 1, h10 = v3c - 2 * v2 + v, h01 = -2 * v3c + 3 * v2, h11 = v3c - v2;
    return v3_add(v3_add(v3_scale(c->H, h00), v3_scale(c->T0, h10)), v3_add(v3_scale(c->F, h01), v3_scale(c->T1, h11)));
}

static v3 surface_point(const geom *g, double phi, double u, double v, double opening) {
    leaflet_curve c = curve_at(g, phi, u, opening, NULL);
    return curve_point(&c, v);
}

/* The u of row v + dv on the grid line through (u, v) that crosses the rows at right angles
 * (the orthogonal trajectory: du/dv = -(S_u . S_v) / |S_u|^2), weighted by w in [0, 1]. */
static double orthogonal_step(const geom *g, double phi, double u, double v, double dv, double opening, double w) {
    const double h = 1e-4;
    double ua = u - h < 0 ? 0 : u - h, ub = u + h > 1 ? 1 : u + h;
    double va = v - h < 0 ? 0 : v - h, vb = v + h > 1 ? 1 : v + h;
    v3 Su = v3_scale(v3_sub(surface_point(g, phi, ub, v, opening), surface_point(g, phi, ua, v, opening)), 1 / (ub - ua));
    v3 Sv = v3_scale(v3_sub(surface_point(g, phi, u, vb, opening), surface_point(g, phi, u, va, opening)), 1 / (vb - va));
    return u - w * v3_dot(Su, Sv) / v3_dot(Su, Su) * dv;
}

/* Leaflet k (0-based) between commissures k and k+1. hinge_cells gets, per u node, the wall
 * cells (i, j) of its attached base point and of its attached top point. */
static int build_leaflet(hg_mesh *m, hg_mesh_block *lb, const geom *g, int k, double opening,
                         int64_t node0, int64_t elem0, int *hinge_cells) {
    const valve_template_params *p = g->p;
    int nu = p->leaflet_nu, nv = p->leaflet_nv;
    int64_t ng = (int64_t)nu * nv;
    double phi = g->theta0 + (2 * k + 1) * PI / 3;       /* sector bisector */
    double *base = malloc((size_t)ng * 3 * sizeof *base);
    double *nrm = malloc((size_t)ng * 3 * sizeof *nrm);
    double *dir = malloc((size_t)ng * 3 * sizeof *dir);
    v3 *attach_top = malloc((size_t)nu * sizeof *attach_top);
    int rc = 0;
    if (!base || !nrm || !dir || !attach_top) { rc = hg_fail("template: out of memory"); goto done; }
    double t = p->leaflet_thickness;
    /* The base grid: row j = 0 on the hinge at the graded u_i; each later row j at v_j on the
     * curves through u_ij. Closed, u_ij = u_i (the curves are the grid lines). Opening, the
     * grid lines bend from those curves towards the orthogonal trajectories of the rows
     * (by the opening, and tapered to none at the tips, which stay on their cuts): the open
     * leaflet's curves meet the rows at up to 25 deg off square in the belly otherwise, the
     * cause of its lower scaled Jacobians (docs/template.md). */
    double *uij = malloc((size_t)nu * sizeof *uij);
    if (!uij) { rc = hg_fail("template: out of memory"); goto done; }
    for (int i = 0; i < nu; i++) {
        uij[i] = (double)i / (nu - 1);
        leaflet_curve lc = curve_at(g, phi, uij[i], opening, &hinge_cells[4 * i]);
        attach_top[i] = lc.top;
        double *q = base + 3 * i;
        q[0] = lc.H.x; q[1] = lc.H.y; q[2] = lc.H.z;
    }
    for (int j = 1; j < nv; j++) {
        double v = (double)j / (nv - 1), dv = 1.0 / (nv - 1);
        for (int i = 0; i < nu; i++) {
            double u0 = (double)i / (nu - 1);
            if (opening > 0 && i > 0 && i < nu - 1)
                uij[i] = orthogonal_step(g, phi, uij[i], v - dv, dv, opening, opening * sin(PI * u0));
            v3 S = surface_point(g, phi, uij[i], v, opening);
            double *q = base + 3 * ((int64_t)j * nu + i);
            q[0] = S.x; q[1] = S.y; q[2] = S.z;
        }
        for (int i = 1; i < nu; i++)
            if (!(uij[i] > uij[i - 1])) {
                free(uij);
                rc = hg_fail("template: leaflet %d: its grid lines cross at opening %g (internal error)", k + 1, opening);
                goto done;
            }
    }
    free(uij);
    if ((rc = hg_mesh_grid_normals(nu, nv, false, base, nrm))) goto done;
    /* thickness directions: the grid normal (towards the aorta = dP/du x dP/dv), turned into
     * the wall near the attached edge, blended over a distance of two thicknesses */
    double blend = 2 * t;
    for (int i = 0; i < nu; i++) {
        const double *q0 = base + 3 * i;
        v3 H = {q0[0], q0[1], q0[2]};
        v3 ew = v3_sub(attach_top[i], H);             /* in-wall direction, length ~t */
        v3 ewu = v3_unit(ew);
        double dist = 0;
        for (int j = 0; j < nv; j++) {
            const double *q = base + 3 * ((int64_t)j * nu + i);
            if (j > 0) {
                const double *qp = q - 3 * nu;
                dist += v3_norm((v3){q[0] - qp[0], q[1] - qp[1], q[2] - qp[2]});
            }
            const double *nn = nrm + 3 * ((int64_t)j * nu + i);
            v3 N = {nn[0], nn[1], nn[2]};
            v3 d;
            if (j == 0) d = ew;
            else d = v3_scale(v3_unit(v3_lerp(ewu, N, smoothstep(dist / blend))), t);
            double *o = dir + 3 * ((int64_t)j * nu + i);
            o[0] = d.x; o[1] = d.y; o[2] = d.z;
        }
    }
    *lb = (hg_mesh_block){.nu = nu, .nv = nv, .layers = p->leaflet_layers, .node0 = node0, .elem0 = elem0};
    if ((rc = hg_mesh_block_extrude(m, lb, base, dir, NULL))) goto done;
    if (lb->flipped) rc = hg_fail("template: leaflet %d thickness points to the ventricle (internal error)", k + 1);
done:
    free(base); free(nrm); free(dir); free(attach_top);
    return rc;
}

/* Wall inner faces (and their nodes) that carry leaflet k's attached nodes; cells[] are
 * the wall cells (i, j) the builder evaluated those nodes in (2 per hinge point). */
static int add_hinge_sets(hg_mesh *m, const hg_mesh_block *wb, const int *cells, int n_pts, int k) {
    int64_t *elem = malloc((size_t)n_pts * sizeof *elem), n = 0;
    int64_t *nodes = malloc((size_t)n_pts * 4 * sizeof *nodes), nn = 0;
    int8_t *faces = malloc((size_t)n_pts);
    int rc = 0;
    if (!elem || !nodes || !faces) { rc = hg_fail("template: out of memory"); goto done; }
    for (int q = 0; q < n_pts; q++) {
        int64_t e = hg_mesh_block_elem(wb, cells[2 * q], cells[2 * q + 1], 0);
        int seen = 0;
        for (int64_t r = 0; r < n && !seen; r++) seen = elem[r] == e;
        if (seen) continue;
        elem[n] = e;
        faces[n++] = hg_mesh_block_face(wb, HG_MESH_SIDE_BASE);
        for (int a = 0; a < 4; a++) {            /* the base quad = the inner face */
            int64_t id = m->elems[8 * e + a];
            int dup = 0;
            for (int64_t r = 0; r < nn && !dup; r++) dup = nodes[r] == id;
            if (!dup) nodes[nn++] = id;
        }
    }
    char name[32];
    snprintf(name, sizeof name, "wall_hinge%d", k + 1);
    if (!(rc = hg_mesh_add_surface(m, name, elem, faces, n))) rc = hg_mesh_add_nset(m, name, nodes, nn);
done:
    free(elem); free(nodes); free(faces);
    return rc;
}

/* The wall's inner faces split by the hinge curves, for the FEA loads of the paper (16 kPa
 * on the aortic side: sinuses and above; 10 kPa on the ventricular side: below the hinges,
 * the interleaflet triangles and the inflow tract). A face goes by its centre. */
static int add_wall_sides(hg_mesh *m, const hg_mesh_block *wb, const geom *g) {
    int nc = wb->nu, nz = wb->nv;
    int64_t n = (int64_t)nc * (nz - 1), na = 0, nv = 0;
    int64_t *aor = malloc((size_t)n * sizeof *aor), *ven = malloc((size_t)n * sizeof *ven);
    int8_t *face = malloc((size_t)n);
    int rc = 0;
    if (!aor || !ven || !face) { rc = hg_fail("template: out of memory"); goto done; }
    for (int j = 0; j < nz - 1; j++)
        for (int i = 0; i < nc; i++) {
            double th = g->theta0 + 2 * PI * (i + 0.5) / nc, z = g->z_in + (j + 0.5) * g->dz;
            int64_t e = hg_mesh_block_elem(wb, i, j, 0);
            if (z > hinge_height(g, sector_angle(g, th, NULL))) aor[na++] = e;
            else ven[nv++] = e;
        }
    memset(face, hg_mesh_block_face(wb, HG_MESH_SIDE_BASE), (size_t)n);
    if (!(rc = hg_mesh_add_surface(m, "wall_inner_aortic", aor, face, na)))
        rc = hg_mesh_add_surface(m, "wall_inner_ventricular", ven, face, nv);
done:
    free(aor); free(ven); free(face);
    return rc;
}

hg_mesh *valve_template_build(const valve_template_params *p, double opening) {
    if (!p) { hg_fail("valve_template_build: NULL parameters"); return NULL; }
    if (!(opening >= 0 && opening <= 1)) {
        hg_fail("valve_template_build: opening %g outside [0, 1]", opening);
        return NULL;
    }
    if (valve_template_check(p)) return NULL;
    geom g = {.p = p};
    g.theta0 = p->rotation_deg * PI / 180;
    /* wall rows: uniform, one of them exactly at the commissures (the landmark node) */
    double z_lo = -p->inflow_length, z_hi = p->stj_height + p->outflow_length;
    g.dz = (z_hi - z_lo) / (p->wall_axial - 1);
    g.row_commissure = (int)lround((p->commissure_height - z_lo) / g.dz);
    if (g.row_commissure < 1) g.row_commissure = 1;
    if (g.row_commissure > p->wall_axial - 2) g.row_commissure = p->wall_axial - 2;
    g.z_in = p->commissure_height - g.row_commissure * g.dz;
    g.gap_half = p->coaptation_gap / 2;
    double rc = base_radius(p, p->commissure_height);
    g.half_angle = PI / 3 - asin(g.gap_half / rc);
    g.psi0 = asin(p->tip_cut / p->commissure_height);

    int64_t n_nodes, n_elems;
    valve_template_counts(p, &n_nodes, &n_elems);
    hg_mesh *m = hg_mesh_new(n_nodes, HG_MESH_HEX8, n_elems);
    double *inner = malloc((size_t)p->wall_circ * p->wall_axial * 3 * sizeof *inner);
    int *hinge_cells[3] = {NULL, NULL, NULL};   /* per leaflet: (i, j) of 2 points per hinge node */
    for (int k = 0; k < 3; k++) hinge_cells[k] = malloc((size_t)p->leaflet_nu * 4 * sizeof(int));
    if (!m || !inner || !hinge_cells[0] || !hinge_cells[1] || !hinge_cells[2]) {
        if (m) hg_fail("template: out of memory");
        goto fail;
    }
    snprintf(m->elem_name, sizeof m->elem_name, "C3D8I");
    g.wall_inner = inner;

    hg_mesh_block wb, lb[3];
    if (build_wall(m, &wb, &g, inner)) goto fail;
    int64_t node0 = hg_mesh_block_n_nodes(&wb), elem0 = hg_mesh_block_n_elems(&wb);
    for (int k = 0; k < 3; k++) {
        if (build_leaflet(m, &lb[k], &g, k, opening, node0, elem0, hinge_cells[k])) goto fail;
        node0 += hg_mesh_block_n_nodes(&lb[k]);
        elem0 += hg_mesh_block_n_elems(&lb[k]);
    }

    /* sets and surfaces */
    if (add_range_elset(m, "wall", wb.elem0, hg_mesh_block_n_elems(&wb))) goto fail;
    char name[40];
    for (int k = 0; k < 3; k++) {
        snprintf(name, sizeof name, "leaflet%d", k + 1);
        if (add_range_elset(m, name, lb[k].elem0, hg_mesh_block_n_elems(&lb[k]))) goto fail;
    }
    for (int k = 0; k < 3; k++) {
        int64_t id = hg_mesh_block_node(&wb, k * p->wall_circ / 3, g.row_commissure, 0);
        snprintf(name, sizeof name, "commissure%d", k + 1);
        if (hg_mesh_add_nset(m, name, &id, 1)) goto fail;
    }
    for (int k = 0; k < 3; k++) {
        int64_t id = hg_mesh_block_node(&lb[k], (p->leaflet_nu - 1) / 2, 0, 0);
        snprintf(name, sizeof name, "hinge%d", k + 1);
        if (hg_mesh_add_nset(m, name, &id, 1)) goto fail;
    }
    if (hg_mesh_block_add_side_nset(m, &wb, HG_MESH_SIDE_V0, "inflow_ring") ||
        hg_mesh_block_add_side_nset(m, &wb, HG_MESH_SIDE_V1, "outflow_ring"))
        goto fail;
    for (int k = 0; k < 3; k++) {
        snprintf(name, sizeof name, "leaflet%d_attached", k + 1);
        if (hg_mesh_block_add_side_nset(m, &lb[k], HG_MESH_SIDE_V0, name)) goto fail;
        if (add_hinge_sets(m, &wb, hinge_cells[k], 2 * p->leaflet_nu, k)) goto fail;
    }
    if (hg_mesh_block_add_surface(m, &wb, HG_MESH_SIDE_BASE, "wall_base") ||
        hg_mesh_block_add_surface(m, &wb, HG_MESH_SIDE_BASE, "wall_inner") ||
        hg_mesh_block_add_surface(m, &wb, HG_MESH_SIDE_TOP, "wall_outer") || add_wall_sides(m, &wb, &g))
        goto fail;
    for (int k = 0; k < 3; k++) {
        snprintf(name, sizeof name, "leaflet%d_base", k + 1);
        if (hg_mesh_block_add_surface(m, &lb[k], HG_MESH_SIDE_BASE, name)) goto fail;
        snprintf(name, sizeof name, "leaflet%d_ventricular", k + 1);
        if (hg_mesh_block_add_surface(m, &lb[k], HG_MESH_SIDE_BASE, name)) goto fail;
        snprintf(name, sizeof name, "leaflet%d_aortic", k + 1);
        if (hg_mesh_block_add_surface(m, &lb[k], HG_MESH_SIDE_TOP, name)) goto fail;
    }
    /* to world coordinates: the wall's middle at the centre */
    double zmid = 0.5 * (g.z_in + g.z_in + (p->wall_axial - 1) * g.dz);
    for (int64_t n = 0; n < m->n_nodes; n++) {
        m->nodes[3 * n] += p->center_x;
        m->nodes[3 * n + 1] += p->center_y;
        m->nodes[3 * n + 2] += p->center_z - zmid;
    }
    free(inner);
    for (int k = 0; k < 3; k++) free(hinge_cells[k]);
    return m;
fail:
    free(inner);
    for (int k = 0; k < 3; k++) free(hinge_cells[k]);
    hg_mesh_free(m);
    return NULL;
}
