/* valve prep: CT preprocessing (window, 1 mm resampling, landmark alignment, crop). */
#include "tensor/atomic_file.h"
#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cli.h"
#include "mesh/image/dicom.h"
#include "mesh/mesh.h"
#include "mesh/image/preprocess.h"
#include "mesh/image/volume.h"
#include "template.h"
#include "util.h"
#include "tensor/error.h"
#include "tensor/text.h"

static void prep_help(FILE *f) {
    fprintf(f,
            "usage: valve prep IN --landmarks L.json --out OUT.nii[.gz]\n"
            "                  [--window LO,HI] [--size V] [--names A,B,C] [--no-antialias]\n"
            "IN: a NIfTI file (.nii, .nii.gz), a DICOM CT series folder (one series; slices\n"
            "ordered by position; gaps, mixed series and gantry tilt refused) or one DICOM file.\n"
            "Windows the HU to [LO,HI] -> [0,1] (default -100,700), resamples to 1 mm (trilinear,\n"
            "through the input's affine), aligns rigidly by three landmarks onto the default\n"
            "valve template's (their centroid, plane normal and first direction), crops V^3\n"
            "(default 64) centred on the template. OUT's affine (sform and qform, code scanner)\n"
            "maps its voxels to the input's world (scanner RAS mm), so meshes predicted on it\n"
            "lie on the input scan. Also writes OUT's stem + .transform.json: voxel_to_scanner\n"
            "(= OUT's affine), voxel_to_aligned (the voxels in the template's frame, which\n"
            "valve predict checks against the model's), aligned_to_scanner, and inverses\n"
            "(4x4, row-major).\n"
            "  L.json: {\"landmarks\": {NAME: {\"xyz\": [x,y,z]} | [x,y,z], ...}} (as written by\n"
            "          valve phantoms), {\"points\": [[x,y,z] x3]}, or a bare array of 3 points;\n"
            "          scanner mm\n"
            "  --names A,B,C  which named landmarks (default commissure1,commissure2,commissure3;\n"
            "                 hinge1,hinge2,hinge3 also work)\n"
            "  --no-antialias no Gaussian prefilter on input axes finer than 1 mm\n");
}

static int read_point(const cJSON *v, double p[3]) {
    if (cJSON_IsObject(v)) v = cJSON_GetObjectItemCaseSensitive(v, "xyz");
    if (!cJSON_IsArray(v) || cJSON_GetArraySize(v) != 3) return -1;
    for (int d = 0; d < 3; d++) {
        const cJSON *x = cJSON_GetArrayItem(v, d);
        if (!cJSON_IsNumber(x) || !isfinite(x->valuedouble)) return -1;
        p[d] = x->valuedouble;
    }
    return 0;
}

/* Three landmarks from a JSON file; 0 or -1 (hg_error naming the file and the problem). */
static int read_landmarks(const char *path, char names[3][64], double lm[3][3]) {
    cJSON *root = hg_json_read(path, 64 << 20); /* binary bytes, duplicate keys refused */
    if (!root) return -1;
    int rc = 0;
    const cJSON *arr = cJSON_IsArray(root) ? root : cJSON_GetObjectItemCaseSensitive(root, "points");
    const cJSON *named = cJSON_GetObjectItemCaseSensitive(root, "landmarks");
    if (cJSON_IsObject(named)) {
        for (int k = 0; k < 3 && !rc; k++) {
            const cJSON *v = cJSON_GetObjectItemCaseSensitive(named, names[k]);
            if (!v) rc = hg_fail("%s: no landmark '%s'", path, names[k]);
            else if (read_point(v, lm[k])) rc = hg_fail("%s: landmark '%s' is not [x, y, z]", path, names[k]);
        }
    } else if (cJSON_IsArray(arr)) {
        if (cJSON_GetArraySize(arr) != 3) rc = hg_fail("%s: %d points, expected 3", path, cJSON_GetArraySize(arr));
        for (int k = 0; k < 3 && !rc; k++)
            if (read_point(cJSON_GetArrayItem(arr, k), lm[k])) rc = hg_fail("%s: point %d is not [x, y, z]", path, k);
    } else {
        rc = hg_fail("%s: no \"landmarks\" object or \"points\" array", path);
    }
    cJSON_Delete(root);
    return rc;
}

static cJSON *json_mat4(const double A[4][4]) {
    cJSON *rows = cJSON_CreateArray();
    for (int r = 0; r < 4; r++) {
        cJSON *row = cJSON_CreateArray();
        for (int c = 0; c < 4; c++) cJSON_AddItemToArray(row, cJSON_CreateNumber(A[r][c]));
        cJSON_AddItemToArray(rows, row);
    }
    return rows;
}

int cmd_prep(int argc, char **argv) {
    const char *cmd = "prep", *in_path = NULL, *lm_path = NULL, *out_path = NULL;
    hg_prep_opts o = hg_prep_default_opts();
    char names[3][64] = {"commissure1", "commissure2", "commissure3"};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v;
        if (cli_is_help(a)) { prep_help(stdout); return CLI_OK; }
        if (!strcmp(a, "--landmarks")) {
            if (!(lm_path = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
        } else if (!strcmp(a, "--out")) {
            if (!(out_path = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
        } else if (!strcmp(a, "--window")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            char *end;
            o.window_lo = strtod(v, &end);
            if (end == v || *end != ',') return cli_usage(cmd, "--window %s: expected LO,HI", v);
            const char *h = end + 1;
            o.window_hi = strtod(h, &end);
            if (end == h || *end != '\0' || !(o.window_hi > o.window_lo) || !isfinite(o.window_lo) || !isfinite(o.window_hi))
                return cli_usage(cmd, "--window %s: expected LO,HI with HI > LO", v);
        } else if (!strcmp(a, "--size")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &o.size) || o.size < 8 || o.size > 512) return cli_usage(cmd, "--size %s: expected 8..512", v);
        } else if (!strcmp(a, "--names")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (sscanf(v, "%63[^,],%63[^,],%63s", names[0], names[1], names[2]) != 3)
                return cli_usage(cmd, "--names %s: expected three comma-separated names", v);
        } else if (!strcmp(a, "--no-antialias")) {
            o.antialias = 0;
        } else if (a[0] == '-' && a[1] != '\0') {
            return cli_usage(cmd, "unknown option %s", a);
        } else if (!in_path) {
            in_path = a;
        } else {
            return cli_usage(cmd, "unexpected argument %s", a);
        }
    }
    if (!in_path) return cli_usage(cmd, "an input image (IN.nii[.gz] or a DICOM folder/file) is required");
    if (!lm_path) return cli_usage(cmd, "--landmarks L.json is required");
    if (!out_path) return cli_usage(cmd, "--out OUT.nii[.gz] is required");

    /* the reference frame: the default template's landmarks of the same names */
    valve_template_params tp;
    valve_template_defaults(&tp);
    hg_mesh *tm = valve_template_build(&tp, 0.0);
    if (!tm) return cli_fail(cmd, "template: %s", hg_error());
    for (int k = 0; k < 3; k++) {
        const hg_mesh_set *ns = hg_mesh_find_nset(tm, names[k]);
        if (!ns || ns->n < 1) {
            hg_mesh_free(tm);
            return cli_usage(cmd, "--names: the template has no landmark '%s'", names[k]);
        }
        memcpy(o.reference[k], tm->nodes + 3 * ns->ids[0], sizeof(double[3]));
    }
    hg_mesh_free(tm);
    o.use_reference = 1;
    o.cube_center[0] = tp.center_x;
    o.cube_center[1] = tp.center_y;
    o.cube_center[2] = tp.center_z;

    double lm[3][3];
    if (read_landmarks(lm_path, names, lm)) return cli_fail(cmd, "%s", hg_error());
    double s2a_check[4][4]; /* collinear landmarks are the landmarks file's fault */
    if (hg_prep_alignment(lm, &o, s2a_check)) return cli_fail(cmd, "%s: %s", lm_path, hg_error());
    hg_volume *in = hg_volume_is_dicom(in_path) ? hg_volume_read_dicom(in_path) : hg_volume_read_nifti(in_path);
    if (!in) return cli_fail(cmd, "%s", hg_error());
    double v2s[4][4], a2s[4][4], s2a[4][4], s2v[4][4];
    hg_volume *out = hg_prep_ct(in, lm, &o, v2s, a2s);
    hg_volume_free(in);
    if (!out) return cli_fail(cmd, "%s: %s", in_path, hg_error());
    hg_affine4_invert(a2s, s2a);
    hg_affine4_invert(v2s, s2v);
    /* the image is written in the scanner's frame; its voxels in the aligned (template)
     * frame go to the transform file */
    double v2a[4][4];
    memcpy(v2a, out->affine, sizeof v2a);
    memcpy(out->affine, v2s, sizeof v2s);
    /* the image and its transform JSON: one set, renamed into place together (util.h) */
    valve_outputs outs;
    if (valve_outputs_begin(&outs, NULL) || hg_volume_write_nifti(out, out_path)) {
        valve_outputs_end(&outs, false);
        hg_volume_free(out);
        return cli_fail(cmd, "%s", hg_error());
    }
    hg_volume_free(out);
    cJSON *root = cJSON_CreateObject();
    cJSON_AddStringToObject(root, "input", in_path);
    cJSON_AddStringToObject(root, "landmarks_file", lm_path);
    cJSON_AddStringToObject(root, "convention", "row-major 4x4; [x y z 1]^T column vectors; mm; voxel = (i, j, k) of the output");
    cJSON_AddStringToObject(root, "image_frame", "scanner: the image's affine is voxel_to_scanner");
    cJSON_AddItemToObject(root, "voxel_to_scanner", json_mat4(v2s));
    cJSON_AddItemToObject(root, "voxel_to_aligned", json_mat4(v2a));
    cJSON_AddItemToObject(root, "aligned_to_scanner", json_mat4(a2s));
    cJSON_AddItemToObject(root, "scanner_to_aligned", json_mat4(s2a));
    cJSON_AddItemToObject(root, "scanner_to_voxel", json_mat4(s2v));
    double win[2] = {o.window_lo, o.window_hi};
    cJSON *w = cJSON_CreateArray();
    for (int k = 0; k < 2; k++) cJSON_AddItemToArray(w, cJSON_CreateNumber(win[k]));
    cJSON_AddItemToObject(root, "window", w);
    cJSON_AddNumberToObject(root, "size", o.size);
    cJSON_AddNumberToObject(root, "spacing_mm", o.spacing);
    cJSON *lms = cJSON_CreateObject();
    for (int k = 0; k < 3; k++) {
        cJSON *e = cJSON_CreateObject(), *sc = cJSON_CreateArray(), *al = cJSON_CreateArray();
        double q[3];
        hg_affine4_apply(s2a, lm[k], q);
        for (int d = 0; d < 3; d++) {
            cJSON_AddItemToArray(sc, cJSON_CreateNumber(lm[k][d]));
            cJSON_AddItemToArray(al, cJSON_CreateNumber(q[d]));
        }
        cJSON_AddItemToObject(e, "scanner", sc);
        cJSON_AddItemToObject(e, "aligned", al);
        cJSON_AddItemToObject(lms, names[k], e);
    }
    cJSON_AddItemToObject(root, "landmarks", lms);
    char *txt = cJSON_Print(root);
    cJSON_Delete(root);
    char path[4200];
    valve_transform_path(out_path, path, sizeof path);
    int bad = txt ? hg_write_text_atomic(path, txt) : hg_fail("%s: out of memory", path);
    free(txt);
    if (valve_outputs_end(&outs, !bad) || bad) return cli_fail(cmd, "%s", hg_error());
    return CLI_OK;
}
