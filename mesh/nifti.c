/* NIfTI-1 volumes through Debian's libniftiio: any scalar datatype in, float32 out. */
#include <errno.h>
#include <math.h>
#include <nifti1_io.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>
#include <sys/stat.h>
#include "tensor/atomic_file.h"
#include "mesh/volume.h"
#include "tensor/error.h"

/* Voxel value v of a libniftiio buffer of datatype dt as a double; 0 for an unknown type
 * (the caller checks the type first). */
static double nifti_value(const void *data, int dt, size_t v) {
    switch (dt) {
    case DT_UINT8: return ((const uint8_t *)data)[v];
    case DT_INT8: return ((const int8_t *)data)[v];
    case DT_INT16: return ((const int16_t *)data)[v];
    case DT_UINT16: return ((const uint16_t *)data)[v];
    case DT_INT32: return ((const int32_t *)data)[v];
    case DT_UINT32: return ((const uint32_t *)data)[v];
    case DT_INT64: return (double)((const int64_t *)data)[v];
    case DT_UINT64: return (double)((const uint64_t *)data)[v];
    case DT_FLOAT32: return ((const float *)data)[v];
    case DT_FLOAT64: return ((const double *)data)[v];
    default: return 0;
    }
}

static int supported_type(int dt) {
    return dt == DT_UINT8 || dt == DT_INT8 || dt == DT_INT16 || dt == DT_UINT16 || dt == DT_INT32 ||
           dt == DT_UINT32 || dt == DT_INT64 || dt == DT_UINT64 || dt == DT_FLOAT32 || dt == DT_FLOAT64;
}

/* Bytes in the file after decompression, counting up to `limit` (reading stops there). */
static size_t file_bytes(const char *path, size_t limit) {
    znzFile f = znzopen(path, "rb", 1);
    if (znz_isnull(f)) return 0;
    char buf[65536];
    size_t total = 0, n;
    while (total < limit && (n = znzread(buf, 1, sizeof buf, f)) > 0) total += n;
    znzclose(f);
    return total;
}

/* The checks libniftiio makes on a header, done first so that a bad header gets one message
 * naming the file (libniftiio prints its own "** ERROR" lines to stderr whatever the debug
 * level) and so that a header libniftiio tolerates (a wrong sizeof_hdr) is still refused. */
static int check_header(const char *path) {
    znzFile f = znzopen(path, "rb", 1);
    if (znz_isnull(f)) return hg_fail("%s: cannot open NIfTI file", path);
    unsigned char h[348];
    size_t got = znzread(h, 1, sizeof h, f);
    znzclose(f);
    if (got < sizeof h)
        return hg_fail("%s: not a NIfTI-1 file: %zu bytes, a header takes 348 (truncated, or not gzip?)", path, got);
    int32_t sizeof_hdr;
    memcpy(&sizeof_hdr, h, 4);
    bool swap = sizeof_hdr != 348;
    if (swap) sizeof_hdr = (int32_t)__builtin_bswap32((uint32_t)sizeof_hdr);
    if (sizeof_hdr != 348) return hg_fail("%s: not a NIfTI-1 file (sizeof_hdr is not 348)", path);
    int16_t dim[8], datatype;
    memcpy(dim, h + 40, sizeof dim);
    memcpy(&datatype, h + 70, 2);
    if (swap) {
        for (int d = 0; d < 8; d++) dim[d] = (int16_t)__builtin_bswap16((uint16_t)dim[d]);
        datatype = (int16_t)__builtin_bswap16((uint16_t)datatype);
    }
    if (dim[0] < 1 || dim[0] > 7) return hg_fail("%s: bad NIfTI header: dim[0] = %d (1 to 7)", path, dim[0]);
    for (int d = 1; d <= dim[0]; d++)
        if (dim[d] < 1) return hg_fail("%s: bad NIfTI header: dim[%d] = %d", path, d, dim[d]);
    if (!supported_type(datatype))
        return hg_fail("%s: unsupported NIfTI datatype %s (%d); scalar integers and float32/64 are read", path,
                       nifti_datatype_string(datatype), datatype);
    return 0;
}

/* Index of the first NaN / Inf among the nvox float32/64 voxels stored at `offset` in path
 * (libniftiio silently reads them as 0, so look at the bytes), or -1 when all are finite. */
static int64_t first_nonfinite(const char *path, size_t offset, size_t nvox, int dt, bool swap) {
    int size = dt == DT_FLOAT32 ? 4 : 8;
    znzFile f = znzopen(path, "rb", 1);
    if (znz_isnull(f)) return -1;
    if (znzseek(f, (long)offset, SEEK_SET) < 0) { znzclose(f); return -1; }
    unsigned char buf[65536];
    size_t done = 0, n;
    int64_t bad = -1;
    while (bad < 0 && done < nvox && (n = znzread(buf, (size_t)size, sizeof buf / (size_t)size, f)) > 0) {
        for (size_t i = 0; i < n && done + i < nvox; i++) {
            unsigned char *b = buf + i * (size_t)size;
            if (swap)
                for (int l = 0, r = size - 1; l < r; l++, r--) { unsigned char t = b[l]; b[l] = b[r]; b[r] = t; }
            double x;
            if (size == 4) { float v; memcpy(&v, b, 4); x = v; }
            else memcpy(&x, b, 8);
            if (!isfinite(x)) { bad = (int64_t)(done + i); break; }
        }
        done += n;
    }
    znzclose(f);
    return bad;
}

volume *volume_read_nifti(const char *path) {
    struct stat st;
    if (!path || stat(path, &st) != 0) {
        hg_fail("%s: cannot open NIfTI file: %s", path ? path : "(null)", strerror(errno));
        return NULL;
    }
    if (S_ISDIR(st.st_mode)) {
        hg_fail("%s: a directory, not a NIfTI file", path);
        return NULL;
    }
    if (check_header(path)) return NULL;
    nifti_set_debug_level(0); /* our messages say what went wrong; keep stderr quiet */
    nifti_image *nim = nifti_image_read(path, 0);
    if (!nim) {
        hg_fail("%s: not a readable NIfTI-1 file (bad or truncated header)", path);
        return NULL;
    }
    volume *v = NULL;
    /* 3D only: dims beyond the third must be 1 (a 4D file with one time point is fine). */
    for (int d = 4; d <= nim->ndim && d <= 7; d++)
        if (nim->dim[d] > 1) {
            hg_fail("%s: %d-dimensional image (dim[%d] = %d); only 3D volumes are supported", path,
                    nim->ndim, d, nim->dim[d]);
            goto done;
        }
    if (nim->ndim < 3 || nim->nx < 1 || nim->ny < 1 || nim->nz < 1) {
        hg_fail("%s: %d-dimensional image (%d x %d x %d); a 3D volume is expected", path, nim->ndim,
                nim->nx, nim->ny, nim->nz);
        goto done;
    }
    if (!supported_type(nim->datatype)) {
        hg_fail("%s: unsupported NIfTI datatype %s (%d); scalar integers and float32/64 are read",
                path, nifti_datatype_string(nim->datatype), nim->datatype);
        goto done;
    }
    /* libniftiio accepts a short data block silently: count the (decompressed) bytes. */
    size_t need = (size_t)nim->iname_offset + (size_t)nim->nvox * (size_t)nim->nbyper;
    size_t have = file_bytes(nim->iname ? nim->iname : path, need);
    if (have < need) {
        hg_fail("%s: file truncated: %zu bytes, the header needs %zu (%d x %d x %d %s)", path, have,
                need, nim->nx, nim->ny, nim->nz, nifti_datatype_string(nim->datatype));
        goto done;
    }
    if (nim->datatype == DT_FLOAT32 || nim->datatype == DT_FLOAT64) {
        int64_t bad = first_nonfinite(nim->iname ? nim->iname : path, (size_t)nim->iname_offset, (size_t)nim->nvox,
                                      nim->datatype, nim->byteorder != nifti_short_order());
        if (bad >= 0) {
            hg_fail("%s: voxel %lld is not finite (NaN or Inf)", path, (long long)bad);
            goto done;
        }
    }
    if (nifti_image_load(nim) != 0 || !nim->data) {
        hg_fail("%s: cannot read the voxel data (file truncated?)", path);
        goto done;
    }
    v = volume_new(nim->nx, nim->ny, nim->nz);
    if (!v) goto done;
    /* scl_slope 0 means "no scaling" in NIfTI-1. */
    double slope = nim->scl_slope, inter = nim->scl_inter;
    if (slope == 0 || !isfinite(slope)) slope = 1, inter = 0;
    if (!isfinite(inter)) inter = 0;
    size_t n = (size_t)(v->nx * v->ny * v->nz);
    for (size_t i = 0; i < n; i++) v->data[i] = (float)(slope * nifti_value(nim->data, nim->datatype, i) + inter);

    mat44 A;
    if (nim->sform_code > 0) A = nim->sto_xyz;
    else if (nim->qform_code > 0) A = nim->qto_xyz;
    else {
        memset(&A, 0, sizeof A);
        A.m[0][0] = nim->dx > 0 ? nim->dx : 1;
        A.m[1][1] = nim->dy > 0 ? nim->dy : 1;
        A.m[2][2] = nim->dz > 0 ? nim->dz : 1;
        A.m[3][3] = 1;
    }
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            v->affine[r][c] = A.m[r][c];
            if (!isfinite(v->affine[r][c])) {
                hg_fail("%s: non-finite voxel-to-world affine", path);
                volume_free(v);
                v = NULL;
                goto done;
            }
        }
    double ijk[3] = {0, 0, 0}, xyz[3];
    if (volume_world_to_voxel(v, ijk, xyz) != 0) {
        hg_fail("%s: singular voxel-to-world affine", path);
        volume_free(v);
        v = NULL;
    }
done:
    nifti_image_free(nim);
    return v;
}

/* The file's bytes, gzip'ed (zlib, gzip wrapper) into a malloc'd buffer; NULL when out of memory. */
static unsigned char *gzip_bytes(const unsigned char *const *parts, const size_t *sizes, int n_parts, size_t *out_n) {
    z_stream z;
    memset(&z, 0, sizeof z);
    if (deflateInit2(&z, 6, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) != Z_OK) return NULL;
    size_t total = 0;
    for (int k = 0; k < n_parts; k++) total += sizes[k];
    size_t cap = deflateBound(&z, (uLong)total) + 64;
    unsigned char *out = malloc(cap);
    int rc = out ? Z_OK : Z_MEM_ERROR;
    z.next_out = out;
    z.avail_out = (uInt)cap;
    for (int k = 0; k < n_parts && rc == Z_OK; k++) {
        z.next_in = (Bytef *)parts[k];
        z.avail_in = (uInt)sizes[k];
        rc = deflate(&z, k == n_parts - 1 ? Z_FINISH : Z_NO_FLUSH);
        if (k == n_parts - 1) rc = rc == Z_STREAM_END ? Z_OK : Z_BUF_ERROR;
    }
    *out_n = z.total_out;
    deflateEnd(&z);
    if (rc != Z_OK) { free(out); return NULL; }
    return out;
}

int volume_write_nifti(const volume *v, const char *path) {
    if (!v || !path) return hg_fail("volume_write_nifti: NULL volume or path");
    size_t plen = strlen(path);
    bool gz = plen > 7 && !strcmp(path + plen - 7, ".nii.gz");
    if (!gz && !(plen > 4 && !strcmp(path + plen - 4, ".nii")))
        return hg_fail("%s: a NIfTI file name must end in .nii or .nii.gz", path);
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++)
            if (!isfinite(v->affine[r][c])) return hg_fail("%s: non-finite affine, not written", path);
    nifti_set_debug_level(0);
    int dims[8] = {3, (int)v->nx, (int)v->ny, (int)v->nz, 1, 1, 1, 1};
    nifti_image *nim = nifti_make_new_nim(dims, DT_FLOAT32, 0);
    if (!nim) return hg_fail("%s: libniftiio could not create an image", path);
    mat44 A;
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) A.m[r][c] = (float)v->affine[r][c];
    nim->sform_code = NIFTI_XFORM_SCANNER_ANAT;
    nim->sto_xyz = A;
    nim->sto_ijk = nifti_mat44_inverse(A);
    /* The qform is a rotation + voxel sizes + qfac: the nearest one to A (exact without shear). */
    float qb, qc, qd, qx, qy, qz, dx, dy, dz, qfac;
    nifti_mat44_to_quatern(A, &qb, &qc, &qd, &qx, &qy, &qz, &dx, &dy, &dz, &qfac);
    nim->qform_code = NIFTI_XFORM_SCANNER_ANAT;
    nim->quatern_b = qb, nim->quatern_c = qc, nim->quatern_d = qd;
    nim->qoffset_x = qx, nim->qoffset_y = qy, nim->qoffset_z = qz;
    nim->qfac = qfac;
    nim->dx = nim->pixdim[1] = dx;
    nim->dy = nim->pixdim[2] = dy;
    nim->dz = nim->pixdim[3] = dz;
    nim->qto_xyz = nifti_quatern_to_mat44(qb, qc, qd, qx, qy, qz, dx, dy, dz, qfac);
    nim->qto_ijk = nifti_mat44_inverse(nim->qto_xyz);
    nim->xyz_units = NIFTI_UNITS_MM;
    nim->scl_slope = 1, nim->scl_inter = 0;
    nim->nifti_type = NIFTI_FTYPE_NIFTI1_1;
    nim->iname_offset = 352;
    /* libniftiio makes the header; the bytes go through the one output mechanism (an exclusive
     * temporary, every write error seen, fsync, rename), not through its own file I/O, which
     * follows links and reports no write error (a full disk left a truncated .nii.gz). */
    struct nifti_1_header hdr = nifti_convert_nim2nhdr(nim);
    nifti_image_free(nim);
    hdr.vox_offset = 352;
    memcpy(hdr.magic, "n+1", 4);
    static const unsigned char no_extension[4] = {0, 0, 0, 0};
    const unsigned char *parts[3] = {(const unsigned char *)&hdr, no_extension, (const unsigned char *)v->data};
    size_t sizes[3] = {sizeof hdr, 4, (size_t)(v->nx * v->ny * v->nz) * sizeof(float)};
    unsigned char *packed = NULL;
    size_t packed_n = 0;
    if (gz && !(packed = gzip_bytes(parts, sizes, 3, &packed_n))) return hg_fail("%s: out of memory", path);
    hg_afile out;
    if (!hg_afile_open(&out, path, "wb")) { free(packed); return -1; }
    bool ok = gz ? fwrite(packed, 1, packed_n, out.f) == packed_n
                 : fwrite(parts[0], 1, sizes[0], out.f) == sizes[0] && fwrite(parts[1], 1, sizes[1], out.f) == sizes[1] &&
                       fwrite(parts[2], 1, sizes[2], out.f) == sizes[2];
    int e = errno;
    free(packed);
    if (!ok) {
        hg_afile_abort(&out);
        return hg_fail("%s: write failed (disk full?): %s", path, strerror(e ? e : EIO));
    }
    return hg_afile_commit(&out);
}
