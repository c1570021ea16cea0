/* Cubic B-spline displacement fields: evaluation, random draws, inversion, image warping. */
#include "mesh/image/deform.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"
#include "tensor/geom3.h"
#include "mesh/image/render.h"

hg_bspline_field *hg_bspline_field_new(const double lo[3], const double hi[3], double spacing) {
    if (!(spacing > 0) || !isfinite(spacing)) {
        hg_fail("bspline_field_new: spacing %g mm, expected > 0", spacing);
        return NULL;
    }
    hg_bspline_field *f = calloc(1, sizeof *f);
    if (!f) { hg_fail("bspline_field_new: out of memory"); return NULL; }
    int64_t total = 3;
    for (int d = 0; d < 3; d++) {
        if (!(hi[d] >= lo[d]) || !isfinite(lo[d]) || !isfinite(hi[d])) {
            free(f);
            hg_fail("bspline_field_new: box axis %d is [%g, %g]", d, lo[d], hi[d]);
            return NULL;
        }
        f->origin[d] = lo[d] - spacing;
        f->n[d] = (int64_t)ceil((hi[d] - lo[d]) / spacing) + 3;
        total *= f->n[d];
    }
    if (total > ((int64_t)1 << 28)) {
        free(f);
        hg_fail("bspline_field_new: %lld coefficients is too many (spacing %g mm)", (long long)total, spacing);
        return NULL;
    }
    f->spacing = spacing;
    f->coef = calloc((size_t)total, sizeof(double));
    if (!f->coef) { free(f); hg_fail("bspline_field_new: out of memory"); return NULL; }
    return f;
}

void hg_bspline_field_free(hg_bspline_field *f) {
    if (!f) return;
    free(f->coef);
    free(f);
}

/* Coefficient (a, b, c) component q; zero beyond the grid. */
static inline double coef_at(const hg_bspline_field *f, int64_t a, int64_t b, int64_t c, int q) {
    if (a < 0 || b < 0 || c < 0 || a >= f->n[0] || b >= f->n[1] || c >= f->n[2]) return 0;
    return f->coef[((c * f->n[1] + b) * f->n[0] + a) * 3 + q];
}

double hg_bspline_field_lipschitz_bound(const hg_bspline_field *f) {
    /* D[q][d] = max over the grid (and its zero border) of |coef(+1 along d) - coef| / h */
    double D[3][3] = {{0}};
    for (int64_t c = -1; c < f->n[2]; c++)
        for (int64_t b = -1; b < f->n[1]; b++)
            for (int64_t a = -1; a < f->n[0]; a++)
                for (int q = 0; q < 3; q++) {
                    double here = coef_at(f, a, b, c, q);
                    D[q][0] = fmax(D[q][0], fabs(coef_at(f, a + 1, b, c, q) - here));
                    D[q][1] = fmax(D[q][1], fabs(coef_at(f, a, b + 1, c, q) - here));
                    D[q][2] = fmax(D[q][2], fabs(coef_at(f, a, b, c + 1, q) - here));
                }
    double s = 0;
    for (int q = 0; q < 3; q++)
        for (int d = 0; d < 3; d++) s += D[q][d] * D[q][d];
    return sqrt(s) / f->spacing;
}

/* Spectral norm of a 3x3 matrix: sqrt of the largest eigenvalue of the symmetric A = J^T J,
 * in closed form (trigonometric solution of the characteristic cubic). */
static double spectral_norm3(const double J[3][3]) {
    double A[3][3];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) A[r][c] = J[0][r] * J[0][c] + J[1][r] * J[1][c] + J[2][r] * J[2][c];
    double p1 = A[0][1] * A[0][1] + A[0][2] * A[0][2] + A[1][2] * A[1][2];
    double q = (A[0][0] + A[1][1] + A[2][2]) / 3;
    double p2 = (A[0][0] - q) * (A[0][0] - q) + (A[1][1] - q) * (A[1][1] - q) + (A[2][2] - q) * (A[2][2] - q) + 2 * p1;
    if (!(p2 > 1e-300)) return sqrt(fmax(0, q)); /* A = q I */
    double p = sqrt(p2 / 6), B[9];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) B[3 * r + c] = (A[r][c] - (r == c ? q : 0)) / p;
    double detB = hg_det3(B);
    double rr = detB / 2;
    rr = rr < -1 ? -1 : (rr > 1 ? 1 : rr);
    double top = q + 2 * p * cos(acos(rr) / 3);
    return sqrt(fmax(0, top));
}

double hg_bspline_field_max_jacobian_norm(const hg_bspline_field *f, int per_cell) {
    if (per_cell < 1) per_cell = 1;
    /* the field is non-zero over control cells -2 .. n+1 (support of the border points) */
    const int64_t cells[3] = {f->n[0] + 3, f->n[1] + 3, f->n[2] + 3};
    const int64_t total = cells[0] * cells[1] * cells[2];
    double worst = 0;
    #pragma omp parallel for schedule(static) reduction(max : worst)
    for (int64_t t = 0; t < total; t++) {
        int64_t c[3] = {t % cells[0] - 2, (t / cells[0]) % cells[1] - 2, t / (cells[0] * cells[1]) - 2};
        for (int a = 0; a < per_cell; a++)
            for (int b = 0; b < per_cell; b++)
                for (int e = 0; e < per_cell; e++) {
                    int off[3] = {a, b, e};
                    double x[3], u[3], J[3][3];
                    for (int d = 0; d < 3; d++)
                        x[d] = f->origin[d] + f->spacing * (c[d] + (per_cell == 1 ? 0.5 : off[d] / (per_cell - 1.0)));
                    hg_bspline_field_eval(f, x, u, J);
                    worst = fmax(worst, spectral_norm3(J));
                }
    }
    return worst;
}

double hg_bspline_field_randomize(hg_bspline_field *f, hg_rng *r, double amplitude, double max_lipschitz) {
    if (!f || !r) return hg_fail("bspline_field_randomize: no field or generator");
    if (!(amplitude >= 0) || !(max_lipschitz > 0 && max_lipschitz < 1))
        return hg_fail("bspline_field_randomize: amplitude %g mm and max_lipschitz %g, expected >= 0 and in (0, 1)",
                       amplitude, max_lipschitz);
    int64_t total = f->n[0] * f->n[1] * f->n[2] * 3;
    for (int64_t t = 0; t < total; t++) f->coef[t] = amplitude * hg_rng_normal(r);
    return hg_bspline_field_limit_lipschitz(f, max_lipschitz);
}

double hg_bspline_field_limit_lipschitz(hg_bspline_field *f, double max_lipschitz) {
    if (!f || !(max_lipschitz > 0 && max_lipschitz < 1))
        return hg_fail("bspline_field_limit_lipschitz: no field, or max_lipschitz %g not in (0, 1)", max_lipschitz);
    int64_t total = f->n[0] * f->n[1] * f->n[2] * 3;
    double L = hg_bspline_field_max_jacobian_norm(f, 4), scale = 1;
    if (L > max_lipschitz) {
        scale = max_lipschitz / L;
        for (int64_t t = 0; t < total; t++) f->coef[t] *= scale;
    }
    return scale;
}

/* Cubic B-spline weights of the four control points base-1 .. base+2 at fraction u in [0,1),
 * and their derivatives with respect to u. */
static inline void cubic_weights(double u, double w[4], double dw[4]) {
    double u2 = u * u, u3 = u2 * u, v = 1 - u;
    w[0] = v * v * v / 6;
    w[1] = (3 * u3 - 6 * u2 + 4) / 6;
    w[2] = (-3 * u3 + 3 * u2 + 3 * u + 1) / 6;
    w[3] = u3 / 6;
    dw[0] = -v * v / 2;
    dw[1] = (9 * u2 - 12 * u) / 6;
    dw[2] = (-9 * u2 + 6 * u + 3) / 6;
    dw[3] = u2 / 2;
}

void hg_bspline_field_eval(const hg_bspline_field *f, const double x[3], double u[3], double J[3][3]) {
    double w[3][4], dw[3][4];
    int64_t base[3];
    const double h = f->spacing;
    for (int d = 0; d < 3; d++) {
        double t = (x[d] - f->origin[d]) / h, fl = floor(t);
        base[d] = (int64_t)fl - 1;
        cubic_weights(t - fl, w[d], dw[d]);
    }
    u[0] = u[1] = u[2] = 0;
    if (!J && base[0] >= 0 && base[1] >= 0 && base[2] >= 0 && base[0] + 3 < f->n[0] && base[1] + 3 < f->n[1] &&
        base[2] + 3 < f->n[2]) {
        /* the common case, all 64 coefficients inside the grid: no bounds checks (the hot
         * loop of phantom rendering) */
        const int64_t sy = f->n[0] * 3, sz = f->n[1] * sy;
        const double *k0 = f->coef + base[2] * sz + base[1] * sy + base[0] * 3;
        for (int c = 0; c < 4; c++)
            for (int b = 0; b < 4; b++) {
                const double *k = k0 + c * sz + b * sy, wbc = w[2][c] * w[1][b];
                double s0 = 0, s1 = 0, s2 = 0;
                for (int a = 0; a < 4; a++) {
                    s0 += w[0][a] * k[3 * a];
                    s1 += w[0][a] * k[3 * a + 1];
                    s2 += w[0][a] * k[3 * a + 2];
                }
                u[0] += wbc * s0;
                u[1] += wbc * s1;
                u[2] += wbc * s2;
            }
        return;
    }
    if (J) memset(J, 0, sizeof(double[3][3]));
    for (int c = 0; c < 4; c++) {
        int64_t cc = base[2] + c;
        if (cc < 0 || cc >= f->n[2]) continue;
        for (int b = 0; b < 4; b++) {
            int64_t bb = base[1] + b;
            if (bb < 0 || bb >= f->n[1]) continue;
            for (int a = 0; a < 4; a++) {
                int64_t aa = base[0] + a;
                if (aa < 0 || aa >= f->n[0]) continue;
                const double *k = f->coef + ((cc * f->n[1] + bb) * f->n[0] + aa) * 3;
                double wt = w[0][a] * w[1][b] * w[2][c];
                u[0] += wt * k[0];
                u[1] += wt * k[1];
                u[2] += wt * k[2];
                if (J) {
                    double g[3] = {dw[0][a] * w[1][b] * w[2][c] / h, w[0][a] * dw[1][b] * w[2][c] / h,
                                   w[0][a] * w[1][b] * dw[2][c] / h};
                    for (int q = 0; q < 3; q++)
                        for (int d = 0; d < 3; d++) J[q][d] += g[d] * k[q];
                }
            }
        }
    }
}

int hg_bspline_field_invert(const hg_bspline_field *f, const double p[3], double y[3], double tol, int max_iter) {
    double cur[3] = {p[0], p[1], p[2]};
    for (int it = 1; it <= max_iter; it++) {
        double u[3], next[3], step = 0;
        hg_bspline_field_eval(f, cur, u, NULL);
        for (int d = 0; d < 3; d++) {
            next[d] = p[d] - u[d];
            step = fmax(step, fabs(next[d] - cur[d]));
            cur[d] = next[d];
        }
        if (!isfinite(step)) break;
        if (step <= tol) {
            memcpy(y, cur, sizeof cur);
            return it;
        }
    }
    memcpy(y, cur, sizeof cur);
    return hg_fail("bspline_field_invert: no convergence to %g mm in %d steps at (%g, %g, %g)", tol, max_iter,
                   p[0], p[1], p[2]);
}

int hg_bspline_field_invert_points(const hg_bspline_field *f, int64_t n, const double *in, double *out,
                                   double tol, int max_iter) {
    int bad = 0;
    #pragma omp parallel for schedule(static) reduction(| : bad)
    for (int64_t t = 0; t < n; t++) {
        double p[3] = {in[3 * t], in[3 * t + 1], in[3 * t + 2]}, y[3];
        if (hg_bspline_field_invert(f, p, y, tol, max_iter) < 0) bad = 1;
        memcpy(out + 3 * t, y, sizeof y);
    }
    if (bad) return hg_fail("bspline_field_invert_points: some points did not converge to %g mm in %d steps", tol, max_iter);
    return 0;
}

void hg_bspline_field_apply_points(const hg_bspline_field *f, int64_t n, const double *in, double *out) {
    #pragma omp parallel for schedule(static)
    for (int64_t t = 0; t < n; t++) {
        double u[3];
        hg_bspline_field_eval(f, in + 3 * t, u, NULL);
        for (int d = 0; d < 3; d++) out[3 * t + d] = in[3 * t + d] + u[d];
    }
}

int hg_volume_warp(const hg_volume *src, hg_volume *dst, const hg_bspline_field *f, double outside) {
    if (!src || !dst || !f || !src->data || !dst->data) return hg_fail("volume_warp: missing volume or field");
    /* (nz, ny, nx) voxels of dst */
    #pragma omp parallel for collapse(2) schedule(static)
    for (int64_t k = 0; k < dst->nz; k++)
        for (int64_t j = 0; j < dst->ny; j++)
            for (int64_t i = 0; i < dst->nx; i++) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3], u[3];
                hg_volume_voxel_to_world(dst, ijk, x);
                hg_bspline_field_eval(f, x, u, NULL);
                for (int d = 0; d < 3; d++) x[d] += u[d];
                dst->data[(k * dst->ny + j) * dst->nx + i] = (float)hg_volume_sample_world(src, x, outside);
            }
    return 0;
}

hg_bspline_field *hg_deform_image_and_points(const hg_volume *src, hg_volume *dst, int64_t n, const double *pts,
                                             double *pts_out, hg_rng *r, double spacing, double amplitude,
                                             double max_lipschitz, double outside) {
    if (!src || !dst || !src->data || !dst->data || (n > 0 && (!pts || !pts_out)) || !r) {
        hg_fail("deform_image_and_points: missing volume, points or generator");
        return NULL;
    }
    /* world bounding box of src's voxel centres */
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int c = 0; c < 8; c++) {
        double ijk[3] = {(c & 1) ? (double)(src->nx - 1) : 0, (c & 2) ? (double)(src->ny - 1) : 0,
                         (c & 4) ? (double)(src->nz - 1) : 0}, x[3];
        hg_volume_voxel_to_world(src, ijk, x);
        for (int d = 0; d < 3; d++) { lo[d] = fmin(lo[d], x[d]); hi[d] = fmax(hi[d], x[d]); }
    }
    hg_bspline_field *f = hg_bspline_field_new(lo, hi, spacing);
    if (!f) return NULL;
    if (hg_bspline_field_randomize(f, r, amplitude, max_lipschitz) < 0 || hg_volume_warp(src, dst, f, outside) ||
        (n > 0 && hg_bspline_field_invert_points(f, n, pts, pts_out, 1e-12, 500))) {
        hg_bspline_field_free(f);
        return NULL;
    }
    return f;
}
