/* CT preprocessing: window, resample, align by landmarks, crop. */
#include "mesh/image/preprocess.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"
#include "tensor/geom3.h"
#include "mesh/image/render.h"

hg_prep_opts hg_prep_default_opts(void) {
    hg_prep_opts o = {.window_lo = -100, .window_hi = 700, .size = 64, .spacing = 1,
                   .center = {0, 0, 0}, .azimuth_rad = 0, .use_reference = 0, .cube_center = {0, 0, 0},
                   .antialias = 1};
    return o;
}

int hg_prep_window(hg_volume *v, double lo, double hi) {
    if (!v || !v->data) return hg_fail("prep_window: no volume");
    if (!(hi > lo)) return hg_fail("prep_window: window [%g, %g] is empty", lo, hi);
    int64_t n = v->nx * v->ny * v->nz;
    const double inv = 1.0 / (hi - lo);
    #pragma omp parallel for schedule(static)
    for (int64_t t = 0; t < n; t++) {
        double x = (v->data[t] - lo) * inv;
        v->data[t] = (float)(x > 0 ? (x < 1 ? x : 1) : 0); /* NaN -> 0 */
    }
    return 0;
}

static double norm3(const double a[3]) { return sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]); }

int hg_prep_landmark_frame(const double lm[3][3], const double center[3], double azimuth_rad,
                           double scanner_to_aligned[4][4]) {
    double c[3], d1[3], d2[3], n[3], e[3];
    for (int q = 0; q < 3; q++) {
        if (!isfinite(lm[0][q]) || !isfinite(lm[1][q]) || !isfinite(lm[2][q]))
            return hg_fail("prep_landmark_frame: landmark coordinates are not finite");
        c[q] = (lm[0][q] + lm[1][q] + lm[2][q]) / 3;
        d1[q] = lm[1][q] - lm[0][q];
        d2[q] = lm[2][q] - lm[0][q];
    }
    hg_cross3(d1, d2, n);
    double scale = norm3(d1) * norm3(d2), nn = norm3(n);
    if (!(nn > 1e-6 * scale) || !(scale > 0))
        return hg_fail("prep_landmark_frame: the three landmarks are collinear (or coincide)");
    for (int q = 0; q < 3; q++) n[q] /= nn;
    /* in-plane direction of the first landmark from the centroid */
    double r0[3] = {lm[0][0] - c[0], lm[0][1] - c[1], lm[0][2] - c[2]};
    double along = r0[0] * n[0] + r0[1] * n[1] + r0[2] * n[2];
    for (int q = 0; q < 3; q++) e[q] = r0[q] - along * n[q];
    double ne = norm3(e);
    if (!(ne > 1e-9 * sqrt(scale))) return hg_fail("prep_landmark_frame: the first landmark sits at the centroid");
    for (int q = 0; q < 3; q++) e[q] /= ne;
    /* scanner basis (e, n x e, n) -> aligned basis (a, z x a, z), a = (cos az, sin az, 0) */
    double f[3], a[3] = {cos(azimuth_rad), sin(azimuth_rad), 0}, z[3] = {0, 0, 1}, b[3];
    hg_cross3(n, e, f);
    hg_cross3(z, a, b);
    double Q[3][3];
    for (int r = 0; r < 3; r++)
        for (int s = 0; s < 3; s++) Q[r][s] = a[r] * e[s] + b[r] * f[s] + z[r] * n[s];
    memset(scanner_to_aligned, 0, sizeof(double[4][4]));
    for (int r = 0; r < 3; r++) {
        for (int s = 0; s < 3; s++) scanner_to_aligned[r][s] = Q[r][s];
        scanner_to_aligned[r][3] = center[r] - (Q[r][0] * c[0] + Q[r][1] * c[1] + Q[r][2] * c[2]);
    }
    scanner_to_aligned[3][3] = 1;
    return 0;
}

int hg_prep_alignment(const double lm[3][3], const hg_prep_opts *o, double scanner_to_aligned[4][4]) {
    if (!o->use_reference) return hg_prep_landmark_frame(lm, o->center, o->azimuth_rad, scanner_to_aligned);
    /* both landmark triples to the canonical frame (centroid 0, normal +z, first on +x) */
    const double zero[3] = {0, 0, 0};
    double scan_to_canon[4][4], ref_to_canon[4][4], canon_to_ref[4][4];
    if (hg_prep_landmark_frame(lm, zero, 0, scan_to_canon)) return -1;
    if (hg_prep_landmark_frame(o->reference, zero, 0, ref_to_canon)) {
        char msg[256];
        snprintf(msg, sizeof msg, "%s", hg_error());
        return hg_fail("reference landmarks: %s", msg);
    }
    if (hg_affine4_invert(ref_to_canon, canon_to_ref)) return hg_fail("prep_alignment: singular reference frame");
    hg_affine4_mul(canon_to_ref, scan_to_canon, scanner_to_aligned);
    return 0;
}

/* Trilinear interpolation at continuous voxel coordinates; 0 outside the outer voxel centres
 * (*inside = 0 then, else 1). */
static double sample_trilinear(const hg_volume *v, const double ijk[3], int *inside) {
    const int64_t n[3] = {v->nx, v->ny, v->nz};
    int64_t i0[3];
    double f[3];
    for (int d = 0; d < 3; d++) {
        double x = ijk[d];
        if (!(x >= -1e-9 && x <= (double)(n[d] - 1) + 1e-9)) { *inside = 0; return 0; }
        x = x < 0 ? 0 : (x > (double)(n[d] - 1) ? (double)(n[d] - 1) : x);
        double fl = floor(x);
        i0[d] = (int64_t)fl;
        f[d] = x - fl;
        if (i0[d] >= n[d] - 1) {
            i0[d] = n[d] - 1;
            f[d] = 0;
        }
    }
    double acc = 0;
    for (int c = 0; c < 8; c++) {
        int o[3] = {c & 1, (c >> 1) & 1, (c >> 2) & 1};
        double w = 1;
        for (int d = 0; d < 3; d++) w *= o[d] ? f[d] : 1 - f[d];
        if (w == 0) continue;
        int64_t ii = i0[0] + o[0], jj = i0[1] + o[1], kk = i0[2] + o[2];
        acc += w * v->data[(kk * v->ny + jj) * v->nx + ii];
    }
    *inside = 1;
    return acc;
}

hg_volume *hg_prep_resample(const hg_volume *in, const int64_t size[3], const double voxel_to_world[4][4],
                            double window_lo, double window_hi, int antialias, double *inside_fraction) {
    if (!in || !in->data || in->nx <= 0 || in->ny <= 0 || in->nz <= 0) {
        hg_fail("prep_resample: empty input volume");
        return NULL;
    }
    if (!(window_hi > window_lo)) {
        hg_fail("prep_resample: window [%g, %g] is empty", window_lo, window_hi);
        return NULL;
    }
    double in_inv[4][4], v2in[4][4];
    if (hg_affine4_invert(in->affine, in_inv)) { hg_fail("prep_resample: the input's affine is singular"); return NULL; }
    hg_volume *out = hg_volume_new(size[0], size[1], size[2]);
    if (!out) return NULL;
    memcpy(out->affine, voxel_to_world, sizeof out->affine);
    /* output voxel -> world -> input voxel, one affine; the output's voxel size (its
     * smallest axis) sets the prefilter */
    hg_affine4_mul(in_inv, voxel_to_world, v2in);
    double spacing = INFINITY;
    for (int d = 0; d < 3; d++)
        spacing = fmin(spacing, sqrt(voxel_to_world[0][d] * voxel_to_world[0][d] + voxel_to_world[1][d] * voxel_to_world[1][d] +
                                     voxel_to_world[2][d] * voxel_to_world[2][d]));
    /* The input region the output samples: the bounding box of its corners in input voxels,
     * plus the prefilter's reach, windowed into a small copy (a CT may hold 10^8 voxels, the
     * cube needs a few million at most). */
    double sigma_vox[3] = {0, 0, 0};
    int64_t in_n[3] = {in->nx, in->ny, in->nz}, i0[3], i1[3];
    int64_t n_inside = 0;
    int empty = 0;
    for (int d = 0; d < 3; d++) {
        double s_in = sqrt(in->affine[0][d] * in->affine[0][d] + in->affine[1][d] * in->affine[1][d] +
                           in->affine[2][d] * in->affine[2][d]);
        if (antialias && s_in < spacing) sigma_vox[d] = sqrt(spacing * spacing - s_in * s_in) / 2.3548 / s_in;
        double margin = ceil(4 * sigma_vox[d]) + 2; /* in double: a tiny voxel makes it huge */
        double lo_c = INFINITY, hi_c = -INFINITY;
        for (int c = 0; c < 8; c++) {
            double ijk[3] = {(c & 1) ? (double)(size[0] - 1) : 0, (c & 2) ? (double)(size[1] - 1) : 0,
                             (c & 4) ? (double)(size[2] - 1) : 0}, q[3];
            hg_affine4_apply(v2in, ijk, q);
            lo_c = fmin(lo_c, q[d]);
            hi_c = fmax(hi_c, q[d]);
        }
        /* clamped to the input in double before the casts (any double may come out of v2in) */
        double a = floor(lo_c) - margin, b = ceil(hi_c) + margin, top = (double)(in_n[d] - 1);
        if (!(a <= top && b >= 0)) { empty = 1; continue; } /* misses the input (or NaN) */
        i0[d] = (int64_t)fmax(0, a);
        i1[d] = (int64_t)fmin(top, b);
    }
    if (empty) goto done; /* the output misses the input: all zeros */
    {
        hg_volume *sub = hg_volume_new(i1[0] - i0[0] + 1, i1[1] - i0[1] + 1, i1[2] - i0[2] + 1);
        if (!sub) { hg_volume_free(out); return NULL; }
        const double lo = window_lo, inv = 1.0 / (window_hi - window_lo);
        /* sub (nz', ny', nx'), windowed */
        #pragma omp parallel for collapse(2) schedule(static)
        for (int64_t k = 0; k < sub->nz; k++)
            for (int64_t j = 0; j < sub->ny; j++)
                for (int64_t i = 0; i < sub->nx; i++) {
                    double x = (in->data[((k + i0[2]) * in->ny + (j + i0[1])) * in->nx + (i + i0[0])] - lo) * inv;
                    sub->data[(k * sub->ny + j) * sub->nx + i] = (float)(x > 0 ? (x < 1 ? x : 1) : 0); /* NaN -> 0 */
                }
        if (hg_volume_gaussian_blur_voxels(sub, sigma_vox)) { hg_volume_free(sub); hg_volume_free(out); return NULL; }
        /* out (size[2], size[1], size[0]) */
        #pragma omp parallel for collapse(2) schedule(static) reduction(+ : n_inside)
        for (int64_t k = 0; k < size[2]; k++)
            for (int64_t j = 0; j < size[1]; j++)
                for (int64_t i = 0; i < size[0]; i++) {
                    double ijk[3] = {(double)i, (double)j, (double)k}, src[3];
                    int inside;
                    hg_affine4_apply(v2in, ijk, src);
                    for (int d = 0; d < 3; d++) src[d] -= (double)i0[d];
                    out->data[(k * size[1] + j) * size[0] + i] = (float)sample_trilinear(sub, src, &inside);
                    n_inside += inside;
                }
        hg_volume_free(sub);
    }
done:
    if (inside_fraction) *inside_fraction = (double)n_inside / (double)(size[0] * size[1] * size[2]);
    return out;
}

hg_volume *hg_prep_ct(const hg_volume *in, const double lm[3][3], const hg_prep_opts *o,
                      double voxel_to_scanner[4][4], double aligned_to_scanner[4][4]) {
    if (!in || !in->data || in->nx <= 0 || in->ny <= 0 || in->nz <= 0) {
        hg_fail("prep_ct: empty input volume");
        return NULL;
    }
    if (!o) { hg_fail("prep_ct: no options"); return NULL; }
    if (!(o->window_hi > o->window_lo)) {
        hg_fail("prep_ct: window [%g, %g] is empty", o->window_lo, o->window_hi);
        return NULL;
    }
    if (o->size < 1 || o->size > 1024 || !(o->spacing > 0)) {
        hg_fail("prep_ct: output size %d and spacing %g mm, expected 1..1024 and > 0", o->size, o->spacing);
        return NULL;
    }
    double s2a[4][4], a2s[4][4], in_inv[4][4];
    if (hg_prep_alignment(lm, o, s2a)) return NULL;
    if (hg_affine4_invert(s2a, a2s)) { hg_fail("prep_ct: singular landmark frame"); return NULL; }
    if (hg_affine4_invert(in->affine, in_inv)) { hg_fail("prep_ct: the input's affine is singular"); return NULL; }
    /* the cube in the aligned frame, then in the scanner */
    double v2a[4][4] = {{0}}, v2s[4][4];
    for (int d = 0; d < 3; d++) {
        v2a[d][d] = o->spacing;
        v2a[d][3] = o->cube_center[d] - o->spacing * (o->size - 1) / 2.0;
    }
    v2a[3][3] = 1;
    hg_affine4_mul(a2s, v2a, v2s);
    const int64_t n[3] = {o->size, o->size, o->size};
    hg_volume *out = hg_prep_resample(in, n, v2s, o->window_lo, o->window_hi, o->antialias, NULL);
    if (!out) return NULL;
    memcpy(out->affine, v2a, sizeof v2a);
    if (voxel_to_scanner) memcpy(voxel_to_scanner, v2s, sizeof v2s);
    if (aligned_to_scanner) memcpy(aligned_to_scanner, a2s, sizeof a2s);
    return out;
}
