/* Scalar volumes with a voxel-to-world affine. */
#include "mesh/image/volume.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"
#include "tensor/geom3.h"

hg_volume *hg_volume_new(int64_t nx, int64_t ny, int64_t nz) {
    if (nx <= 0 || ny <= 0 || nz <= 0 || nx > (1 << 20) || ny > (1 << 20) || nz > (1 << 20)) {
        hg_fail("volume_new: bad size %lld x %lld x %lld", (long long)nx, (long long)ny, (long long)nz);
        return NULL;
    }
    hg_volume *v = calloc(1, sizeof *v);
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

void hg_volume_free(hg_volume *v) {
    if (!v) return;
    free(v->data);
    free(v);
}

hg_volume *hg_volume_clone(const hg_volume *v) {
    if (!v) return NULL;
    hg_volume *c = hg_volume_new(v->nx, v->ny, v->nz);
    if (!c) return NULL;
    memcpy(c->data, v->data, (size_t)(v->nx * v->ny * v->nz) * sizeof(float));
    memcpy(c->affine, v->affine, sizeof c->affine);
    return c;
}

void hg_volume_voxel_to_world(const hg_volume *v, const double ijk[3], double xyz[3]) {
    hg_affine4_apply(v->affine, ijk, xyz);
}

/* Solve A ijk = xyz - t with the 3x3 part A by Cramer's rule (the affine's last row is
 * (0 0 0 1) by construction): ijk = adj(A) (xyz - t) / det A. */
int hg_volume_world_to_voxel(const hg_volume *v, const double xyz[3], double ijk[3]) {
    const double (*a)[4] = v->affine;
    double b[3] = {xyz[0] - a[0][3], xyz[1] - a[1][3], xyz[2] - a[2][3]};
    const double m[9] = {a[0][0], a[0][1], a[0][2], a[1][0], a[1][1], a[1][2], a[2][0], a[2][1], a[2][2]};
    double det = hg_det3(m);
    double scale = fabs(a[0][0]) + fabs(a[1][1]) + fabs(a[2][2]) + fabs(a[0][1]) + fabs(a[0][2]) +
                   fabs(a[1][0]) + fabs(a[1][2]) + fabs(a[2][0]) + fabs(a[2][1]);
    if (!(fabs(det) > 1e-12 * scale * scale * scale))
        return hg_fail("volume_world_to_voxel: singular affine (det %g)", det);
    double adj[9];
    hg_adj3(m, adj);
    for (int r = 0; r < 3; r++) ijk[r] = (adj[3 * r] * b[0] + adj[3 * r + 1] * b[1] + adj[3 * r + 2] * b[2]) / det;
    return 0;
}

/* ---- 4x4 affines ---------------------------------------------------------------------- */

void hg_affine4_mul(const double A[4][4], const double B[4][4], double C[4][4]) {
    double T[4][4];
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            double s = 0;
            for (int k = 0; k < 4; k++) s += A[r][k] * B[k][c];
            T[r][c] = s;
        }
    memcpy(C, T, sizeof T);
}

void hg_affine4_apply(const double A[4][4], const double p[3], double q[3]) {
    double t[3];
    for (int r = 0; r < 3; r++) t[r] = A[r][0] * p[0] + A[r][1] * p[1] + A[r][2] * p[2] + A[r][3];
    memcpy(q, t, sizeof t);
}

int hg_affine4_invert(const double A[4][4], double B[4][4]) {
    const double m[9] = {A[0][0], A[0][1], A[0][2], A[1][0], A[1][1], A[1][2], A[2][0], A[2][1], A[2][2]};
    double det = hg_det3(m);
    if (!(fabs(det) > 1e-300) || !isfinite(det)) return -1;
    double M[9];
    hg_inv3(m, det, M);
    double T[4][4] = {{0}};
    for (int r = 0; r < 3; r++) {
        for (int s = 0; s < 3; s++) T[r][s] = M[3 * r + s];
        T[r][3] = -(M[3 * r] * A[0][3] + M[3 * r + 1] * A[1][3] + M[3 * r + 2] * A[2][3]);
    }
    T[3][3] = 1;
    memcpy(B, T, sizeof T);
    return 0;
}
