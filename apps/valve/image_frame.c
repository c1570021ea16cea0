/* valve predict's image checks: intensities, then the voxel frame against the checkpoint's. */
#include "apps/valve/image_frame.h"
#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "apps/valve/util.h"
#include "mesh/image/preprocess.h"
#include "tensor/error.h"

static int json_mat4(const cJSON *rows, double A[4][4]) {
    if (!cJSON_IsArray(rows) || cJSON_GetArraySize(rows) != 4) return -1;
    for (int r = 0; r < 4; r++) {
        const cJSON *row = cJSON_GetArrayItem(rows, r);
        if (!cJSON_IsArray(row) || cJSON_GetArraySize(row) != 4) return -1;
        for (int c = 0; c < 4; c++) {
            const cJSON *x = cJSON_GetArrayItem(row, c);
            if (!cJSON_IsNumber(x) || !isfinite(x->valuedouble)) return -1;
            A[r][c] = x->valuedouble;
        }
    }
    return 0;
}

static double max_abs_diff(const double A[4][4], const double B[4][4], int col0, int col1) {
    double m = 0;
    for (int r = 0; r < 3; r++)
        for (int c = col0; c <= col1; c++) m = fmax(m, fabs(A[r][c] - B[r][c]));
    return m;
}

int valve_image_model_frame(const char *path, const hg_volume *img, double M[4][4], char *note, size_t n) {
    memcpy(M, img->affine, sizeof(double[4][4]));
    char tp[4200];
    valve_transform_path(path, tp, sizeof tp);
    if (access(tp, F_OK)) { snprintf(note, n, "its own affine"); return 0; }
    char *txt = valve_read_text(tp);
    if (!txt) return -1;
    cJSON *root = cJSON_Parse(txt);
    free(txt);
    double S[4][4], V[4][4];
    int have = root && !json_mat4(cJSON_GetObjectItemCaseSensitive(root, "voxel_to_scanner"), S) &&
               !json_mat4(cJSON_GetObjectItemCaseSensitive(root, "voxel_to_aligned"), V);
    cJSON_Delete(root);
    if (!have) return hg_fail("%s: not a valve prep transform file (no voxel_to_scanner and voxel_to_aligned)", tp);
    if (max_abs_diff(S, img->affine, 0, 3) > 1e-4) {
        snprintf(note, n, "its own affine (%s belongs to another image: its voxel_to_scanner differs)", tp);
        return 0;
    }
    double Vinv[4][4];
    if (hg_affine4_invert(V, Vinv)) return hg_fail("%s: voxel_to_aligned is singular", tp);
    memcpy(M, V, sizeof V);
    snprintf(note, n, "voxel_to_aligned of %s", tp);
    return 1;
}

/* "32x32x32, 2 x 2 x 2 mm, axes -x +y +z" */
static void describe(int64_t nx, int64_t ny, int64_t nz, const double A[4][4], char *buf, size_t n) {
    char axes[3][16];
    double s[3];
    for (int c = 0; c < 3; c++) {
        s[c] = sqrt(A[0][c] * A[0][c] + A[1][c] * A[1][c] + A[2][c] * A[2][c]);
        int big = 0;
        for (int r = 1; r < 3; r++) if (fabs(A[r][c]) > fabs(A[big][c])) big = r;
        double cosine = s[c] > 0 ? A[big][c] / s[c] : 0;
        snprintf(axes[c], sizeof axes[c], "%c%c%s", cosine < 0 ? '-' : '+', "xyz"[big], fabs(cosine) < 0.9999 ? "(oblique)" : "");
    }
    snprintf(buf, n, "%lldx%lldx%lld, %.3g x %.3g x %.3g mm, axes %s %s %s", (long long)nx, (long long)ny, (long long)nz,
             s[0], s[1], s[2], axes[0], axes[1], axes[2]);
}

hg_volume *valve_image_for_model(const valve_run *r, const char *path, char *decision, size_t n) {
    hg_volume *img = hg_volume_read_nifti(path);
    if (!img) return NULL;
    /* intensities */
    const int64_t nv = img->nx * img->ny * img->nz;
    double lo = INFINITY, hi = -INFINITY, sum = 0;
    for (int64_t t = 0; t < nv; t++) {
        double x = img->data[t];
        if (!isfinite(x)) {
            hg_volume_free(img);
            hg_fail("%s: voxel %lld is %g: refused", path, (long long)t, x);
            return NULL;
        }
        lo = fmin(lo, x), hi = fmax(hi, x), sum += x;
    }
    if (lo < -0.01 || hi > 1.01) {
        hg_volume_free(img);
        hg_fail("%s: refused: intensities span [%g, %g], the model takes [0, 1] (HU windowed as in training): "
                "raw HU? window it with valve prep", path, lo, hi);
        return NULL;
    }
    if (hi - lo < 0.01) {
        hg_volume_free(img);
        hg_fail("%s: refused: constant image (%g): nothing to mesh", path, lo);
        return NULL;
    }
    /* frame */
    const double (*F)[4] = r->tpl.voxel_to_world;
    const int64_t S = r->cfg.image_size;
    double M[4][4], Minv[4][4], model_to_image[4][4], out_affine[4][4];
    char source[4400], was[160], want[160];
    if (valve_image_model_frame(path, img, M, source, sizeof source) < 0 ||
        (hg_affine4_invert(M, Minv) && hg_fail("%s: singular voxel frame", path))) {
        hg_volume_free(img);
        return NULL;
    }
    hg_affine4_mul(img->affine, Minv, model_to_image);
    hg_affine4_mul(model_to_image, (const double (*)[4])F, out_affine);
    double voxel = sqrt(F[0][0] * F[0][0] + F[1][0] * F[1][0] + F[2][0] * F[2][0]);
    describe(img->nx, img->ny, img->nz, M, was, sizeof was);
    describe(S, S, S, (const double (*)[4])F, want, sizeof want);
    double stats_mean = sum / (double)nv;
    if (img->nx == S && img->ny == S && img->nz == S && max_abs_diff(M, F, 0, 2) <= 1e-4 * voxel &&
        max_abs_diff(M, F, 3, 3) <= 1e-3) {
        /* its voxels are the model's: its own affine places them in its world */
        snprintf(decision, n, "%s: frame as the checkpoint's (%s; through %s); intensities [%.3g, %.3g], mean %.3g: used as is",
                 path, want, source, lo, hi, stats_mean);
        return img;
    }
    /* resample into the checkpoint's frame in the model world: hg_prep_resample samples through
     * the input's affine, set to M, so model voxel -> model world (F) -> image voxel (M^-1);
     * the result's affine then places the model's voxels in the image's world */
    memcpy(img->affine, M, sizeof M);
    const int64_t size[3] = {S, S, S};
    double inside = 0;
    hg_volume *out = hg_prep_resample(img, size, F, 0.0, 1.0, 1, &inside);
    hg_volume_free(img);
    if (!out) {
        char msg[512];
        snprintf(msg, sizeof msg, "%s", hg_error());
        hg_fail("%s: %s", path, msg);
        return NULL;
    }
    if (inside < 0.8) {
        hg_volume_free(out);
        hg_fail("%s: refused: in the checkpoint's frame (%s) only %.0f %% of the model's voxels fall inside the image "
                "(%s, through %s)", path, want, 100 * inside, was, source);
        return NULL;
    }
    memcpy(out->affine, out_affine, sizeof out_affine);
    snprintf(decision, n, "%s: frame %s (through %s) differs from the checkpoint's (%s): resampled into it "
             "(%.0f %% inside); intensities [%.3g, %.3g], mean %.3g", path, was, source, want, 100 * inside, lo, hi,
             stats_mean);
    return out;
}
