#include "apps/valve/augment.h"
#include "mesh/image/deform.h"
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
