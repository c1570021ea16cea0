/* A scalar 3D image (CT volume, label map) with its voxel-to-world affine.
 * Storage: x (i) fastest, then y (j), then z (k) -- NIfTI order -- so the data is, without a
 * copy, a tensor (1, 1, nz, ny, nx) = (N, C, D, H, W), and grid_sample's (x, y, z) grid
 * coordinates index (i, j, k). World coordinates are mm (scanner/RAS as the file says). */
#ifndef HG_VOLUME_H
#define HG_VOLUME_H
#include <stdint.h>

typedef struct hg_volume {
    int64_t nx, ny, nz;
    float *data;            /* nx*ny*nz, index (k*ny + j)*nx + i */
    double affine[4][4];    /* world = affine * (i, j, k, 1)^T */
} hg_volume;

/* Zero-filled, identity affine (1 mm voxels at the origin). NULL (hg_error) on failure. */
hg_volume *hg_volume_new(int64_t nx, int64_t ny, int64_t nz);
void hg_volume_free(hg_volume *v);
static inline float *hg_volume_at(hg_volume *v, int64_t i, int64_t j, int64_t k) {
    return v->data + (k * v->ny + j) * v->nx + i;
}
void hg_volume_voxel_to_world(const hg_volume *v, const double ijk[3], double xyz[3]);
int hg_volume_world_to_voxel(const hg_volume *v, const double xyz[3], double ijk[3]); /* -1: singular */
hg_volume *hg_volume_clone(const hg_volume *v);

/* 4x4 affines as the volume's (row-major, last row 0 0 0 1); outputs may alias inputs. */
void hg_affine4_mul(const double A[4][4], const double B[4][4], double C[4][4]); /* C = A B */
int hg_affine4_invert(const double A[4][4], double B[4][4]);               /* -1: singular */
void hg_affine4_apply(const double A[4][4], const double p[3], double q[3]); /* q = A (p, 1) */

/* NIfTI-1 .nii / .nii.gz (single file, magic "n+1"), read through zlib, the header
 * interpreted by libniftiio. The affine is the sform when sform_code > 0, else the qform
 * (qform_code > 0), else the voxel sizes (pixdim) on the diagonal. Any datatype is read
 * (ints, float32/64) and converted to float with scl_slope / scl_inter applied (slope 0 or
 * NaN = none). 3D only; 4D with nt = 1 is accepted. NULL + hg_error() naming the file on a
 * missing file, a bad header (dims, datatype, vox_offset), more than 2^28 voxels, a short
 * file, a zlib error (corrupt stream, bad CRC or length), a gzip stream going on more than
 * 1 MiB past the data, a voxel that is not finite or does not fit float32 once scaled, an
 * infinite scl_slope / scl_inter, a non-finite or singular affine, or a voxel size outside
 * [1e-4, 1e4]. */
hg_volume *hg_volume_read_nifti(const char *path);
/* Writes float32 with sform = v->affine and the qform nearest to it (exact unless the affine
 * has shear), codes 1 = scanner; gzipped when path ends in .nii.gz (libniftiio makes the
 * header, zlib the gzip stream in memory). Written through tensor/atomic_file.h ("<path>.tmp",
 * created exclusively, every write error seen, fsync, rename), so a failure or a full disk
 * leaves nothing partial. 0 or -1. */
int hg_volume_write_nifti(const hg_volume *v, const char *path);

#endif
