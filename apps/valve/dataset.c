#include "apps/valve/dataset.h"
#include "apps/valve/image_frame.h"
#include "apps/valve/util.h"
#include "mesh/io.h"
#include "mesh/image/preprocess.h"
#include "tensor/error.h"
#include "tensor/text.h"
#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

const char *const valve_components[VALVE_N_COMP] = {"wall", "leaflet1", "leaflet2", "leaflet3"};
const char *const valve_landmarks[VALVE_N_LANDMARKS] = {"commissure1", "commissure2", "commissure3",
                                                         "hinge1", "hinge2", "hinge3"};

int valve_read_landmarks(const char *path, double lm[VALVE_N_LANDMARKS][3]) {
    cJSON *root = hg_json_read(path, 64 << 20); /* binary bytes, duplicate keys refused */
    if (!root) return -1;
    cJSON *l = cJSON_GetObjectItemCaseSensitive(root, "landmarks");
    if (!cJSON_IsObject(l)) { cJSON_Delete(root); return hg_fail("%s: no \"landmarks\" object", path); }
    for (int k = 0; k < VALVE_N_LANDMARKS; k++) {
        cJSON *e = cJSON_GetObjectItemCaseSensitive(l, valve_landmarks[k]);
        cJSON *xyz = cJSON_IsObject(e) ? cJSON_GetObjectItemCaseSensitive(e, "xyz") : e;
        if (!cJSON_IsArray(xyz) || cJSON_GetArraySize(xyz) != 3) {
            cJSON_Delete(root);
            return hg_fail("%s: landmark %s needs \"xyz\": [x, y, z]", path, valve_landmarks[k]);
        }
        for (int d = 0; d < 3; d++) {
            cJSON *v = cJSON_GetArrayItem(xyz, d);
            if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble)) {
                cJSON_Delete(root);
                return hg_fail("%s: landmark %s: not a finite number", path, valve_landmarks[k]);
            }
            lm[k][d] = v->valuedouble;
        }
    }
    cJSON_Delete(root);
    return 0;
}

void valve_case_free(valve_case *c) {
    hg_volume_free(c->image);
    for (int k = 0; k < VALVE_N_COMP; k++) hg_mesh_free(c->gt[k]);
    memset(c, 0, sizeof *c);
}

int valve_case_load(valve_case *c, const char *name, const char *image, const char *gt_dir,
                    const char *landmarks) {
    memset(c, 0, sizeof *c);
    snprintf(c->name, sizeof c->name, "%s", name);
    c->image = hg_volume_read_nifti(image);
    if (!c->image) return -1;
    /* A prepped scan (valve prep's transform file beside it): its files are in scanner mm;
     * the case is carried into the aligned frame, the model's world (docs/frames.md). */
    double v2a[4][4], s2v[4][4], scanner_to_model[4][4];
    char note[4400];
    int prepped = valve_image_model_frame(image, c->image, v2a, note, sizeof note);
    if (prepped < 0) { valve_case_free(c); return -1; }
    if (prepped) {
        if (hg_affine4_invert(c->image->affine, s2v)) {
            valve_case_free(c);
            return hg_fail("%s: the voxel-to-world affine is singular", image);
        }
        hg_affine4_mul(v2a, s2v, scanner_to_model);
        memcpy(c->image->affine, v2a, sizeof v2a);
    }
    if (hg_affine4_invert(c->image->affine, c->world_to_voxel)) {
        valve_case_free(c);
        return hg_fail("%s: the voxel-to-world affine is singular", image);
    }
    for (int64_t i = 0, n = c->image->nx * c->image->ny * c->image->nz; i < n; i++)
        if (!isfinite(c->image->data[i])) {
            valve_case_free(c);
            return hg_fail("%s: voxel %lld is not finite (%g)", image, (long long)i, (double)c->image->data[i]);
        }
    if (gt_dir) {
        for (int k = 0; k < VALVE_N_COMP; k++) {
            char path[4200];
            if ((size_t)snprintf(path, sizeof path, "%s/gt_%s.vtk", gt_dir, valve_components[k]) >= sizeof path) {
                valve_case_free(c);
                return hg_fail("%s: path too long", gt_dir);
            }
            c->gt[k] = hg_mesh_read(path);
            if (!c->gt[k]) { valve_case_free(c); return -1; }
            if (c->gt[k]->n_nodes == 0) {
                valve_case_free(c);
                return hg_fail("%s: the ground truth has no points", path);
            }
            for (int64_t i = 0; prepped && i < c->gt[k]->n_nodes; i++)
                hg_affine4_apply(scanner_to_model, c->gt[k]->nodes + 3 * i, c->gt[k]->nodes + 3 * i);
        }
    }
    if (landmarks) {
        if (valve_read_landmarks(landmarks, c->landmarks)) { valve_case_free(c); return -1; }
        for (int k = 0; prepped && k < VALVE_N_LANDMARKS; k++) hg_affine4_apply(scanner_to_model, c->landmarks[k], c->landmarks[k]);
        c->has_landmarks = true;
    }
    return 0;
}

void valve_dataset_free(valve_dataset *d) {
    for (int i = 0; i < d->n; i++) valve_case_free(&d->cases[i]);
    free(d->cases);
    memset(d, 0, sizeof *d);
}

int valve_dataset_load(valve_dataset *d, const char *dir, const char *split, int size) {
    memset(d, 0, sizeof *d);
    snprintf(d->root, sizeof d->root, "%s", dir);
    char path[4200];
    snprintf(path, sizeof path, "%s/manifest.json", dir);
    cJSON *root = hg_json_read(path, 256 << 20);
    if (!root) return -1;
    cJSON *cases = cJSON_GetObjectItemCaseSensitive(root, "cases");
    if (!cJSON_IsArray(cases)) { cJSON_Delete(root); return hg_fail("%s: no \"cases\" array", path); }
    int n = cJSON_GetArraySize(cases);
    d->cases = calloc((size_t)(n ? n : 1), sizeof *d->cases);
    if (!d->cases) { cJSON_Delete(root); return hg_fail("%s: out of memory", path); }
    int rc = 0;
    cJSON *e;
    cJSON_ArrayForEach(e, cases) {
        cJSON *nm = cJSON_GetObjectItemCaseSensitive(e, "name"), *sp = cJSON_GetObjectItemCaseSensitive(e, "split");
        if (!cJSON_IsString(nm) || !cJSON_IsString(sp) || strlen(nm->valuestring) >= 64 ||
            !nm->valuestring[0] || strchr(nm->valuestring, '/') || !strcmp(nm->valuestring, ".") ||
            !strcmp(nm->valuestring, "..")) {
            rc = hg_fail("%s: a case without a valid \"name\" and \"split\"", path);
            break;
        }
        if (strcmp(split, "all") && strcmp(split, sp->valuestring)) continue;
        char cdir[4096], img[4200], lm[4200];
        if ((size_t)snprintf(cdir, sizeof cdir, "%s/%s", dir, nm->valuestring) >= sizeof cdir) { rc = hg_fail("%s: path too long", path); break; }
        snprintf(img, sizeof img, "%s/image.nii.gz", cdir);
        snprintf(lm, sizeof lm, "%s/landmarks.json", cdir);
        valve_case *c = &d->cases[d->n];
        if (valve_case_load(c, nm->valuestring, img, cdir, access(lm, R_OK) == 0 ? lm : NULL)) { rc = -1; break; }
        snprintf(c->dir, sizeof c->dir, "%s", cdir);
        d->n++;
        if (size > 0 && (c->image->nx != size || c->image->ny != size || c->image->nz != size)) {
            rc = hg_fail("%s: image is %lldx%lldx%lld, the model takes %d^3", img, (long long)c->image->nx,
                         (long long)c->image->ny, (long long)c->image->nz, size);
            break;
        }
    }
    cJSON_Delete(root);
    if (!rc && d->n == 0) rc = hg_fail("%s: no case in split '%s'", path, split);
    if (rc) valve_dataset_free(d);
    return rc;
}
