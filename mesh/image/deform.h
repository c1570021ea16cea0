/* Smooth random deformations: cubic B-spline displacement fields on a regular control grid.
 *
 *   u(x) = sum_{a,b,c} coef[a,b,c] B(tx - a) B(ty - b) B(tz - c),   t = (x - origin) / spacing
 *
 * with B the centred cubic B-spline (support [-2, 2]); coefficients beyond the grid count as
 * zero, so u is C2 everywhere and fades out outside the grid. The map phi(x) = x + u(x) is a
 * diffeomorphism when the field's Lipschitz constant L is below 1; then its inverse at a
 * point p is the fixed point of y <- p - u(y), which converges like L^k.
 *
 * A warped image and a warped mesh agree when the image is resampled through phi
 * (dst(x) = src(phi(x))) and the mesh nodes are moved by phi^-1. */
#ifndef HG_MESH_DEFORM_H
#define HG_MESH_DEFORM_H
#include <stdint.h>
#include "../../tensor/rng.h"
#include "volume.h"

typedef struct hg_bspline_field {
    int64_t n[3];        /* control points per axis (x fastest) */
    double origin[3];    /* world position (mm) of control point (0, 0, 0) */
    double spacing;      /* mm between control points, every axis */
    double *coef;        /* (n[2], n[1], n[0], 3) displacement coefficients, mm */
} hg_bspline_field;

/* A zero field whose control grid covers the box [lo, hi] (mm) with one control point to
 * spare beyond each face; spacing > 0 mm. NULL (hg_error) on bad input. */
hg_bspline_field *hg_bspline_field_new(const double lo[3], const double hi[3], double spacing);
void hg_bspline_field_free(hg_bspline_field *f);

/* Coefficients drawn N(0, amplitude^2) mm independently (storage order, x component first),
 * then scaled down if needed so that hg_bspline_field_max_jacobian_norm(f, 4) <= max_lipschitz
 * (in (0, 1): keeps phi invertible and the fixed-point inverse contractive). Returns the
 * scale applied (1 if none), or -1. */
double hg_bspline_field_randomize(hg_bspline_field *f, hg_rng *r, double amplitude, double max_lipschitz);
/* Scale the coefficients down, if needed, so that the sharp Lipschitz estimate
 * (hg_bspline_field_max_jacobian_norm, 4 per cell) is at most max_lipschitz in (0, 1). Returns
 * the scale applied (1 if none), or -1. */
double hg_bspline_field_limit_lipschitz(hg_bspline_field *f, double max_lipschitz);

/* A rigorous but loose upper bound of the spectral norm of the Jacobian of u anywhere: the
 * Frobenius norm of the per-entry bounds max |coef difference along the axis| / spacing (the
 * derivative of a cubic B-spline series is a quadratic B-spline series of those differences,
 * whose weights are a partition of unity). */
double hg_bspline_field_lipschitz_bound(const hg_bspline_field *f);
/* The largest spectral norm of the Jacobian of u over a lattice of per_cell^3 points in every
 * control cell (per_cell >= 1): a sharp estimate of the Lipschitz constant (the Jacobian is a
 * smooth piecewise polynomial), not a bound. */
double hg_bspline_field_max_jacobian_norm(const hg_bspline_field *f, int per_cell);

/* u(x) (mm) and, if J is not NULL, its Jacobian J[q][d] = du_q / dx_d. */
void hg_bspline_field_eval(const hg_bspline_field *f, const double x[3], double u[3], double J[3][3]);

/* Solve y + u(y) = p by fixed-point iteration y <- p - u(y) from y = p, until a step is below
 * tol (mm) or max_iter steps. Returns the number of steps, or -1 (hg_error) when it did not
 * converge (field not contractive there). */
int hg_bspline_field_invert(const hg_bspline_field *f, const double p[3], double y[3], double tol, int max_iter);
/* The same for n points (n, 3), in parallel; out may equal in. Returns 0 or -1. */
int hg_bspline_field_invert_points(const hg_bspline_field *f, int64_t n, const double *in, double *out,
                                   double tol, int max_iter);
/* out = in + u(in) for n points (n, 3); out may equal in. */
void hg_bspline_field_apply_points(const hg_bspline_field *f, int64_t n, const double *in, double *out);

/* dst(x) = src(x + u(x)) for every voxel centre x of dst (world mm through dst's affine),
 * trilinear in src; `outside` where phi(x) falls outside src's outer voxel centres. */
int hg_volume_warp(const hg_volume *src, hg_volume *dst, const hg_bspline_field *f, double outside);

/* A random smooth deformation applied consistently to an image and to points (e.g. mesh
 * nodes; B-spline augmentation): a field over src's world bounding box (control spacing
 * `spacing` mm, drawn by hg_bspline_field_randomize(amplitude, max_lipschitz)), the image
 * resampled through phi into dst (dst's own grid, often a copy of src's), the points moved by
 * phi^-1 into pts_out (may equal pts), so whatever the image showed at q it shows at
 * phi^-1(q). Returns the field (hg_bspline_field_free), or NULL (hg_error). */
hg_bspline_field *hg_deform_image_and_points(const hg_volume *src, hg_volume *dst, int64_t n, const double *pts,
                                             double *pts_out, hg_rng *r, double spacing, double amplitude,
                                             double max_lipschitz, double outside);

#endif
