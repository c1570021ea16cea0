/* Scalar volumes with a voxel-to-world affine. */
#include "mesh/image/volume.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"

volume *volume_new(int64_t nx, int64_t ny, int64_t nz) {
    if (nx <= 0 || ny <= 0 || nz <= 0 || nx > (1 << 20) || ny > (1 << 20) || nz > (1 << 20)) {
        hg_fail("volume_new: bad size %lld x %lld x %lld", (long long)nx, (long long)ny, (long long)nz);
        return NULL;
    }
    volume *v = calloc(1, sizeof *v);
    if (v) v->data = calloc((size_t)(nx * ny * nz), sizeof(float));
    if (!v || !v->data) {
        free(v);
        hg_fail("volume_new: out of memory for %lld x %lld x %lld", (long long)nx, (long long)ny,
                (long long)nz);
        return NULL;
    }
    v->nx = nx, v->ny = ny, v->nz = nz;
    for (int r = 0; r < 4; r++) v->affine[r][r] = 1;
    return v;
}

void volume_free(volume *v) {
    if (!v) return;
    free(v->data);
    free(v);
}

volume *volume_clone(const volume *v) {
    if (!v) return NULL;
    volume *c = volume_new(v->nx, v->ny, v->nz);
    if (!c) return NULL;
    memcpy(c->data, v->data, (size_t)(v->nx * v->ny * v->nz) * sizeof(float));
    memcpy(c->affine, v->affine, sizeof c->affine);
    return c;
}

void volume_voxel_to_world(const volume *v, const double ijk[3], double xyz[3]) {
    for (int r = 0; r < 3; r++)
        xyz[r] = v->affine[r][0] * ijk[0] + v->affine[r][1] * ijk[1] + v->affine[r][2] * ijk[2] +
                 v->affine[r][3];
}

/* Solve A ijk = xyz - t with the 3x3 part A by Cramer's rule (the affine's last row is
 * (0 0 0 1) by construction). */
int volume_world_to_voxel(const volume *v, const double xyz[3], double ijk[3]) {
    const double (*a)[4] = v->affine;
    double b[3] = {xyz[0] - a[0][3], xyz[1] - a[1][3], xyz[2] - a[2][3]};
    double c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1];
    double c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2];
    double c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
    double det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    double scale = fabs(a[0][0]) + fabs(a[1][1]) + fabs(a[2][2]) + fabs(a[0][1]) + fabs(a[0][2]) +
                   fabs(a[1][0]) + fabs(a[1][2]) + fabs(a[2][0]) + fabs(a[2][1]);
    if (!(fabs(det) > 1e-12 * scale * scale * scale))
        return hg_fail("volume_world_to_voxel: singular affine (det %g)", det);
    /* inverse = adjugate / det */
    double inv[3][3] = {
        {c00, a[0][2] * a[2][1] - a[0][1] * a[2][2], a[0][1] * a[1][2] - a[0][2] * a[1][1]},
        {c01, a[0][0] * a[2][2] - a[0][2] * a[2][0], a[0][2] * a[1][0] - a[0][0] * a[1][2]},
        {c02, a[0][1] * a[2][0] - a[0][0] * a[2][1], a[0][0] * a[1][1] - a[0][1] * a[1][0]},
    };
    for (int r = 0; r < 3; r++) ijk[r] = (inv[r][0] * b[0] + inv[r][1] * b[1] + inv[r][2] * b[2]) / det;
    return 0;
}
