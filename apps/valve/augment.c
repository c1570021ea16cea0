#include "apps/valve/augment.h"
#include "mesh/image/deform.h"
#include "nn/bspline.h"
#include <math.h>
#include "tensor/error.h"
#include <stdio.h>
#include <string.h>

int valve_augment(const valve_case *src, hg_rng *r, double spacing_mm, double amplitude_mm, bool uniform,
                  valve_case *dst, int64_t n_points, double *points) {
    memset(dst, 0, sizeof *dst);
    const hg_volume *v = src->image;
    /* the field covers the image's world bounding box */
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    for (int corner = 0; corner < 8; corner++) {
        double ijk[3] = {corner & 1 ? (double)v->nx - 1 : 0, corner & 2 ? (double)v->ny - 1 : 0,
                         corner & 4 ? (double)v->nz - 1 : 0}, xyz[3];
        hg_volume_voxel_to_world(v, ijk, xyz);
        for (int d = 0; d < 3; d++) { if (xyz[d] < lo[d]) lo[d] = xyz[d]; if (xyz[d] > hi[d]) hi[d] = xyz[d]; }
    }
    hg_bspline_field *f = hg_bspline_field_new(lo, hi, spacing_mm);
    if (!f) return -1;
    int rc = -1;
    if (uniform) {
        int64_t total = f->n[0] * f->n[1] * f->n[2] * 3;
        for (int64_t t = 0; t < total; t++) f->coef[t] = amplitude_mm * (2 * hg_rng_uniform(r) - 1);
        if (hg_bspline_field_limit_lipschitz(f, 0.4) < 0) goto done;
    } else if (hg_bspline_field_randomize(f, r, amplitude_mm, 0.4) < 0) {
        goto done;
    }
    snprintf(dst->name, sizeof dst->name, "%s", src->name);
    memcpy(dst->world_to_voxel, src->world_to_voxel, sizeof dst->world_to_voxel);
    dst->image = hg_volume_clone(v);
    if (!dst->image || hg_volume_warp(v, dst->image, f, 0.0)) goto done;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        if (!src->gt[k]) continue;
        dst->gt[k] = hg_mesh_clone(src->gt[k]);
        if (!dst->gt[k]) goto done;
        if (hg_bspline_field_invert_points(f, dst->gt[k]->n_nodes, dst->gt[k]->nodes, dst->gt[k]->nodes, 1e-6, 100))
            goto done;
    }
    dst->has_landmarks = src->has_landmarks;
    if (src->has_landmarks &&
        hg_bspline_field_invert_points(f, VALVE_N_LANDMARKS, &src->landmarks[0][0], &dst->landmarks[0][0], 1e-6, 100))
        goto done;
    if (n_points > 0 && hg_bspline_field_invert_points(f, n_points, points, points, 1e-6, 100)) goto done;
    rc = 0;
done:
    hg_bspline_field_free(f);
    if (rc) {
        hg_fail("augmentation of %s: %s", src->name, hg_error());
        valve_case_free(dst);
    }
    return rc;
}

/* Points (n x 3, world mm, in place) moved by a displacement field d (1,3,D,H,W; grid units,
 * align_corners) of src's image: p += d(p), the displacement taken back through the voxel
 * frame (the positions stay in double). */
static int move_points(hg_ctx *c, const valve_case *src, hg_tensor *d, int64_t n, double *p) {
    if (n <= 0) return 0;
    const hg_volume *v = src->image;
    const double half[3] = {(double)(v->nx - 1) / 2, (double)(v->ny - 1) / 2, (double)(v->nz - 1) / 2};
    hg_tensor *g = hg_tensor_new(c->step, HG_F32, HG_SHAPE(1, n, 3));
    if (!g) return hg_fail("out of memory");
    float *gd = g->data;
    for (int64_t i = 0; i < n; i++) {
        double ijk[3];
        hg_affine4_apply(src->world_to_voxel, p + 3 * i, ijk);
        for (int a = 0; a < 3; a++) gd[3 * i + a] = (float)(ijk[a] / half[a] - 1);
    }
    hg_tensor *u = hg_sample_points3d(c, d, g, true, HG_PAD_ZEROS); /* (1, n, 3) */
    if (!u) return -1;
    const float *ud = u->data;
    for (int64_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) {
            double shift = 0;
            for (int b = 0; b < 3; b++) shift += v->affine[a][b] * ud[3 * i + b] * half[b];
            p[3 * i + a] += shift;
        }
    return 0;
}

int valve_augment_diffeomorphic(hg_ctx *c, const valve_case *src, hg_rng *r, int sigma, double amplitude_mm,
                                bool uniform, int squarings, valve_case *dst, int64_t n_points, double *points) {
    memset(dst, 0, sizeof *dst);
    const hg_volume *v = src->image;
    const int64_t size[3] = {v->nz, v->ny, v->nx}; /* D, H, W */
    const int sig[3] = {sigma, sigma, sigma};
    bool was_grad = hg_set_grad_enabled(c, false);
    int rc = -1;
    hg_bspline b;
    if (hg_bspline_init(&b, c->step, HG_F32, size, sig, 3)) goto done;
    /* control points in grid units ([-1, 1] across the image): amplitude_mm in each axis'
     * voxels (channel 0 is x = W) */
    hg_tensor *cp = hg_tensor_new(c->step, HG_F32, HG_SHAPE(1, 3, b.cp[0], b.cp[1], b.cp[2]));
    if (!cp) { hg_fail("out of memory"); goto done; }
    const int64_t per = b.cp[0] * b.cp[1] * b.cp[2], n_ax[3] = {v->nx, v->ny, v->nz};
    float *cd = cp->data;
    for (int a = 0; a < 3; a++) {
        double mm = sqrt(v->affine[0][a] * v->affine[0][a] + v->affine[1][a] * v->affine[1][a] +
                         v->affine[2][a] * v->affine[2][a]);
        double h = amplitude_mm / mm / ((double)(n_ax[a] - 1) / 2);
        for (int64_t t = 0; t < per; t++)
            cd[a * per + t] = (float)(h * (uniform ? 2 * hg_rng_uniform(r) - 1 : hg_rng_normal(r)));
    }
    hg_tensor *fwd = hg_scaling_squaring(c, hg_bspline_dense(c, &b, cp), squarings, b.image_grid);
    hg_tensor *inv = hg_scaling_squaring(c, hg_bspline_dense(c, &b, hg_scale(c, cp, -1)), squarings, b.image_grid);
    static const int to_grid[5] = {0, 2, 3, 4, 1};
    hg_tensor *img = hg_tensor_wrap(c->step, HG_F32, HG_SHAPE(1, 1, v->nz, v->ny, v->nx), v->data);
    hg_tensor *warped = fwd && inv && img ? hg_grid_sample3d(c, img, hg_add(c, hg_permute(c, fwd, to_grid),
                                                                             b.image_grid), true, HG_PAD_ZEROS)
                                          : NULL;
    if (!warped) goto done;
    snprintf(dst->name, sizeof dst->name, "%s", src->name);
    memcpy(dst->world_to_voxel, src->world_to_voxel, sizeof dst->world_to_voxel);
    if (!(dst->image = hg_volume_clone(v))) goto done;
    memcpy(dst->image->data, warped->data, sizeof(float) * (size_t)(v->nx * v->ny * v->nz));
    for (int k = 0; k < VALVE_N_COMP; k++) {
        if (!src->gt[k]) continue;
        if (!(dst->gt[k] = hg_mesh_clone(src->gt[k])) || move_points(c, src, inv, dst->gt[k]->n_nodes, dst->gt[k]->nodes))
            goto done;
    }
    dst->has_landmarks = src->has_landmarks;
    memcpy(dst->landmarks, src->landmarks, sizeof dst->landmarks);
    if (src->has_landmarks && move_points(c, src, inv, VALVE_N_LANDMARKS, &dst->landmarks[0][0])) goto done;
    if (move_points(c, src, inv, n_points, points)) goto done;
    rc = 0;
done:
    hg_set_grad_enabled(c, was_grad);
    if (rc) {
        hg_fail("augmentation of %s: %s", src->name, hg_error());
        valve_case_free(dst);
    }
    return rc;
}
