/* NIfTI-1 volumes: read through zlib (every error detected, sizes bounded before allocating)
 * and interpreted by Debian's libniftiio; written by libniftiio. Any scalar datatype in,
 * float32 out. */
#include <errno.h>
#include <float.h>
#include <math.h>
#include <nifti1_io.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>
#include <sys/stat.h>
#include "tensor/atomic_file.h"
#include "mesh/image/volume.h"
#include "tensor/error.h"
#include <zlib.h>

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

/* Limits of what is read, so that a corrupt or hostile header is a message and not a huge
 * allocation: at most 2^28 voxels (512 x 512 x 1024, 1 GiB as float32), header extensions up
 * to 64 MiB, voxel sizes (the affine's column lengths) in [1e-4, 1e4] in the file's units. */
#define NIFTI_MAX_VOXELS ((int64_t)1 << 28)
#define NIFTI_MAX_OFFSET ((int64_t)64 << 20)
#define NIFTI_MIN_VOXEL_SIZE 1e-4
#define NIFTI_MAX_VOXEL_SIZE 1e4
/* A .nii.gz may decompress to a little more than its header describes (padding); beyond
 * this much more it is refused unread (a gzip bomb would otherwise take minutes; a file
 * written by nibabel or libniftiio has no byte beyond its voxels). */
#define NIFTI_MAX_TRAILING ((int64_t)1 << 20)

/* What the header says about the file's layout, checked in 64-bit arithmetic. */
typedef struct nifti_layout {
    bool swap;
    int16_t dim[8], datatype;
    int nbyper;
    int64_t nvox, offset, need; /* need = offset + nvox * nbyper bytes */
    double scl_slope, scl_inter;
} nifti_layout;

/* The checks libniftiio makes on a header and more, done first on the raw bytes so that a
 * bad header gets one message naming the file (libniftiio prints its own "** ERROR" lines,
 * tolerates a wrong sizeof_hdr and casts a float vox_offset to int unchecked). */
static int check_header(const char *path, const unsigned char h[348], nifti_layout *L) {
    int32_t sizeof_hdr;
    memcpy(&sizeof_hdr, h, 4);
    L->swap = sizeof_hdr != 348;
    if (L->swap) sizeof_hdr = (int32_t)__builtin_bswap32((uint32_t)sizeof_hdr);
    if (sizeof_hdr != 348) return hg_fail("%s: not a NIfTI-1 file (sizeof_hdr is not 348)", path);
    if (memcmp(h + 344, "n+1", 4))
        return hg_fail("%s: not a single-file NIfTI-1 image (magic is not \"n+1\": a .hdr/.img pair or "
                       "ANALYZE 7.5?); .nii and .nii.gz are read", path);
    float f[3]; /* vox_offset, scl_slope, scl_inter */
    memcpy(L->dim, h + 40, sizeof L->dim);
    memcpy(&L->datatype, h + 70, 2);
    memcpy(f, h + 108, sizeof f);
    if (L->swap) {
        for (int d = 0; d < 8; d++) L->dim[d] = (int16_t)__builtin_bswap16((uint16_t)L->dim[d]);
        L->datatype = (int16_t)__builtin_bswap16((uint16_t)L->datatype);
        nifti_swap_4bytes(3, f);
    }
    float vox_offset = f[0];
    L->scl_slope = f[1], L->scl_inter = f[2]; /* libniftiio sets non-finite ones to 0 */
    const int16_t *dim = L->dim;
    if (dim[0] < 1 || dim[0] > 7) return hg_fail("%s: bad NIfTI header: dim[0] = %d (1 to 7)", path, dim[0]);
    for (int d = 1; d <= dim[0]; d++)
        if (dim[d] < 1) return hg_fail("%s: bad NIfTI header: dim[%d] = %d", path, d, dim[d]);
    for (int d = 4; d <= dim[0]; d++)
        if (dim[d] > 1)
            return hg_fail("%s: %d-dimensional image (dim[%d] = %d); only 3D volumes are supported", path,
                           dim[0], d, dim[d]);
    if (dim[0] < 3)
        return hg_fail("%s: %d-dimensional image; a 3D volume is expected", path, dim[0]);
    if (!supported_type(L->datatype))
        return hg_fail("%s: unsupported NIfTI datatype %s (%d); scalar integers and float32/64 are read", path,
                       nifti_datatype_string(L->datatype), L->datatype);
    int swapsize;
    nifti_datatype_sizes(L->datatype, &L->nbyper, &swapsize);
    if (!(vox_offset >= 352 && vox_offset <= (float)NIFTI_MAX_OFFSET) || vox_offset != floorf(vox_offset))
        return hg_fail("%s: bad NIfTI header: vox_offset %g (an integer from 352 to %lld)", path, (double)vox_offset,
                       (long long)NIFTI_MAX_OFFSET);
    L->offset = (int64_t)vox_offset;
    L->nvox = (int64_t)dim[1] * dim[2] * dim[3]; /* < 2^45: no overflow */
    L->need = L->offset + L->nvox * L->nbyper;
    return 0;
}

/* n bytes of g into buf; 0, or -1 with the zlib error (corrupt data, a bad CRC). *got says
 * how many came (fewer at the end of the file). */
static int gz_read_all(const char *path, gzFile g, void *buf, size_t n, size_t *got) {
    *got = 0;
    while (*got < n) {
        unsigned chunk = n - *got > (1u << 30) ? 1u << 30 : (unsigned)(n - *got);
        int r = gzread(g, (char *)buf + *got, chunk);
        if (r < 0) {
            int err;
            const char *msg = gzerror(g, &err);
            size_t n_path = strlen(path); /* zlib's message starts "<path>: " */
            if (!strncmp(msg, path, n_path) && !strncmp(msg + n_path, ": ", 2)) msg += n_path + 2;
            return hg_fail("%s: corrupt gzip data (zlib: %s)", path, msg);
        }
        if (r == 0) break;
        *got += (size_t)r;
    }
    return 0;
}

/* The file's voxel bytes (need - offset of them) after the header: the whole stream is read
 * through zlib (plain files pass unchanged), a gzip stream to its end so that its CRC and
 * length are checked. NULL + hg_error on a short, corrupt or overlong file. */
static unsigned char *read_voxel_bytes(const char *path, gzFile g, const nifti_layout *L) {
    size_t got;
    unsigned char skip[65536];
    for (int64_t left = L->offset - 348; left > 0;) { /* the extensions: not used */
        size_t n = left > (int64_t)sizeof skip ? sizeof skip : (size_t)left;
        if (gz_read_all(path, g, skip, n, &got)) return NULL;
        if (got < n) {
            hg_fail("%s: file truncated: it ends inside the header extensions (vox_offset %lld)", path,
                    (long long)L->offset);
            return NULL;
        }
        left -= (int64_t)n;
    }
    /* Grown as the data comes, so a short file with a big header allocates what it holds. */
    size_t want = (size_t)(L->need - L->offset), have = 0, cap = want < (1u << 20) ? want : 1u << 20;
    unsigned char *buf = malloc(cap ? cap : 1);
    if (!buf) { hg_fail("%s: out of memory", path); return NULL; }
    while (have < want) {
        if (have == cap) {
            cap = cap * 2 < want ? cap * 2 : want;
            unsigned char *b = realloc(buf, cap);
            if (!b) { free(buf); hg_fail("%s: out of memory", path); return NULL; }
            buf = b;
        }
        if (gz_read_all(path, g, buf + have, cap - have, &got)) { free(buf); return NULL; }
        have += got;
        if (have < cap) break;
    }
    if (have < want) {
        hg_fail("%s: file truncated: %lld bytes, the header needs %lld (%d x %d x %d %s)", path,
                (long long)(L->offset + (int64_t)have), (long long)L->need, L->dim[1], L->dim[2], L->dim[3],
                nifti_datatype_string(L->datatype));
        free(buf);
        return NULL;
    }
    if (!gzdirect(g)) { /* read on to the gzip trailer: the CRC is checked there */
        int64_t extra = 0;
        while (extra <= NIFTI_MAX_TRAILING) {
            if (gz_read_all(path, g, skip, sizeof skip, &got)) { free(buf); return NULL; }
            if (!got) break;
            extra += (int64_t)got;
        }
        if (extra > NIFTI_MAX_TRAILING) {
            hg_fail("%s: decompresses to more than %lld bytes beyond the %lld its header describes (a gzip bomb?)",
                    path, (long long)NIFTI_MAX_TRAILING, (long long)L->need);
            free(buf);
            return NULL;
        }
    }
    return buf;
}

/* The affine's voxel sizes (column lengths) in range, else a message naming where it came from. */
static int check_voxel_sizes(const char *path, const double A[4][4], const char *from) {
    double s[3];
    for (int c = 0; c < 3; c++) s[c] = sqrt(A[0][c] * A[0][c] + A[1][c] * A[1][c] + A[2][c] * A[2][c]);
    for (int c = 0; c < 3; c++)
        if (!(s[c] >= NIFTI_MIN_VOXEL_SIZE && s[c] <= NIFTI_MAX_VOXEL_SIZE))
            return hg_fail("%s: voxel size %g x %g x %g (from the %s) is outside [%g, %g]", path, s[0], s[1], s[2],
                           from, NIFTI_MIN_VOXEL_SIZE, NIFTI_MAX_VOXEL_SIZE);
    return 0;
}

/* Voxels to float32 with scl_slope / scl_inter: every value must be finite and fit float32. */
static int convert_voxels(const char *path, const nifti_layout *L, unsigned char *raw, double slope, double inter,
                          float *out) {
    if (L->swap && L->nbyper > 1) nifti_swap_Nbytes((size_t)L->nvox, L->nbyper, raw);
    for (int64_t i = 0; i < L->nvox; i++) {
        double x = nifti_value(raw, L->datatype, (size_t)i), y = slope * x + inter;
        if (!isfinite(x)) return hg_fail("%s: voxel %lld is not finite (NaN or Inf)", path, (long long)i);
        if (!(fabs(y) <= FLT_MAX)) {
            if (slope == 1 && inter == 0)
                return hg_fail("%s: voxel %lld is %g, beyond the float32 range", path, (long long)i, x);
            return hg_fail("%s: voxel %lld is %g x scl_slope %g + scl_inter %g = %g, beyond the float32 range",
                           path, (long long)i, x, slope, inter, y);
        }
        out[i] = (float)y;
    }
    return 0;
}

hg_volume *hg_volume_read_nifti(const char *path) {
    struct stat st;
    if (!path || stat(path, &st) != 0) {
        hg_fail("%s: cannot open NIfTI file: %s", path ? path : "(null)", strerror(errno));
        return NULL;
    }
    if (S_ISDIR(st.st_mode)) {
        hg_fail("%s: a directory, not a NIfTI file", path);
        return NULL;
    }
    if (!S_ISREG(st.st_mode)) {
        hg_fail("%s: not a regular file", path);
        return NULL;
    }
    gzFile g = gzopen(path, "rb");
    if (!g) {
        hg_fail("%s: cannot open NIfTI file: %s", path, strerror(errno ? errno : ENOMEM));
        return NULL;
    }
    gzbuffer(g, 1 << 17);
    hg_volume *v = NULL;
    nifti_image *nim = NULL;
    unsigned char *raw = NULL;
    nifti_layout L;
    union { unsigned char b[348]; nifti_1_header h; } hdr;
    size_t got;
    if (gz_read_all(path, g, hdr.b, sizeof hdr.b, &got)) goto done;
    if (got < sizeof hdr.b) {
        hg_fail("%s: not a NIfTI-1 file: %zu bytes, a header takes 348 (truncated, or not gzip?)", path, got);
        goto done;
    }
    if (check_header(path, hdr.b, &L)) goto done;
    if (gzdirect(g) && (int64_t)st.st_size < L.need) { /* a plain file: its size is known */
        hg_fail("%s: file truncated: %lld bytes, the header needs %lld (%d x %d x %d %s)", path,
                (long long)st.st_size, (long long)L.need, L.dim[1], L.dim[2], L.dim[3],
                nifti_datatype_string(L.datatype));
        goto done;
    }
    if (L.nvox > NIFTI_MAX_VOXELS) {
        hg_fail("%s: %d x %d x %d = %lld voxels, more than the %lld read", path, L.dim[1], L.dim[2], L.dim[3],
                (long long)L.nvox, (long long)NIFTI_MAX_VOXELS);
        goto done;
    }
    if (!(raw = read_voxel_bytes(path, g, &L))) goto done;
    int zerr = gzclose_r(g);
    g = NULL;
    if (zerr != Z_OK) {
        hg_fail("%s: corrupt or truncated gzip data (zlib error %d)", path, zerr);
        goto done;
    }
    /* The header's meaning (qform quaternions, sform, pixdim, byte order) from libniftiio. */
    nifti_set_debug_level(0); /* our messages say what went wrong; keep stderr quiet */
    nim = nifti_convert_nhdr2nim(hdr.h, path);
    if (!nim) {
        hg_fail("%s: not a readable NIfTI-1 header", path);
        goto done;
    }
    /* scl_slope 0 or NaN means "no scaling" (nibabel writes NaN); an infinite one is corrupt. */
    double slope = L.scl_slope, inter = L.scl_inter;
    if (isinf(slope) || (slope != 0 && !isnan(slope) && isinf(inter))) {
        hg_fail("%s: scl_slope %g / scl_inter %g are not finite", path, slope, inter);
        goto done;
    }
    if (slope == 0 || isnan(slope)) slope = 1, inter = 0;
    if (isnan(inter)) inter = 0;
    v = hg_volume_new(L.dim[1], L.dim[2], L.dim[3]);
    if (!v) {
        hg_fail("%s: %s", path, hg_error());
        goto done;
    }
    if (convert_voxels(path, &L, raw, slope, inter, v->data)) goto fail;

    mat44 A;
    const char *from;
    if (nim->sform_code > 0) A = nim->sto_xyz, from = "sform";
    else if (nim->qform_code > 0) A = nim->qto_xyz, from = "qform";
    else {
        memset(&A, 0, sizeof A);
        A.m[0][0] = nim->dx > 0 ? nim->dx : 1;
        A.m[1][1] = nim->dy > 0 ? nim->dy : 1;
        A.m[2][2] = nim->dz > 0 ? nim->dz : 1;
        A.m[3][3] = 1;
        from = "pixdim";
    }
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            v->affine[r][c] = A.m[r][c];
            if (!isfinite(v->affine[r][c])) {
                hg_fail("%s: non-finite voxel-to-world affine (the %s)", path, from);
                goto fail;
            }
        }
    if (check_voxel_sizes(path, v->affine, from)) goto fail;
    double ijk[3] = {0, 0, 0}, xyz[3];
    if (hg_volume_world_to_voxel(v, ijk, xyz) != 0) {
        hg_fail("%s: singular voxel-to-world affine (the %s)", path, from);
        goto fail;
    }
    goto done;
fail:
    hg_volume_free(v);
    v = NULL;
done:
    if (g) gzclose_r(g);
    free(raw);
    if (nim) nifti_image_free(nim);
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

int hg_volume_write_nifti(const hg_volume *v, const char *path) {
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
