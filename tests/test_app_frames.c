/* Image frames from scan to mesh (issue 19): a DICOM series through valve prep equals its NIfTI
 * twin; the prepped image is in scanner mm and the template's landmarks land on the scan's
 * anatomy through it; valve predict writes meshes on the scan (scanner mm, SPACE=RAS); and
 * predict brings a mis-framed image (flipped axis, 2 mm voxels) into the checkpoint's frame or
 * refuses it (raw HU). A tiny 32^3 checkpoint (one training step) is made in the setup.
 * Fixtures: tests/fixtures/dicom_series.py (pydicom + nibabel). With HG_FRAMES_KEEP=1 the
 * outputs stay in /tmp/hg_test_frames_PID for the VTK + nibabel cross-check
 * tests/fixtures/frames_check.py. */
#include "testutil.h"
#include "test_sys.h"
#include <cjson/cJSON.h>
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/dataset.h"
#include "apps/valve/eval.h"
#include "apps/valve/image_frame.h"
#include "apps/valve/run.h"
#include "apps/valve/template.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "mesh/io.h"
#include "mesh/image/preprocess.h"
#include "mesh/image/render.h"
#include "test_app_tiny.h"

#define FIX "tests/fixtures/dicom/"

static char root[256], data[300], ckpt[400];

static int setup(void **state) {
    snprintf(root, sizeof root, "/tmp/hg_test_frames_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    const char *ph[] = {"phantoms", "--out", data, "--n", "3", "--split", "1,1,1", "--size", "32",
                        "--supersample", "1", "--label-cell", "0.5", "--seed", "3"};
    if (test_call(cmd_phantoms, 15, ph)) return -1;
    valve_config cfg;
    tiny_config(&cfg, "unet", "warap");
    cfg.max_steps = 1;
    char run[320];
    snprintf(run, sizeof run, "%s/run", root);
    snprintf(ckpt, sizeof ckpt, "%s/last.safetensors", run);
    return valve_train(&cfg, data, run, false, true);
}

/* HG_FRAMES_KEEP=1 keeps the folder (printed) for tests/fixtures/frames_check.py */
static int teardown(void **state) {
    if (getenv("HG_FRAMES_KEEP")) { printf("kept %s\n", root); return 0; }
    return test_sh("rm -rf %s", root);
}

static void read_mat(const cJSON *root_, const char *key, double A[4][4]) {
    const cJSON *rows = cJSON_GetObjectItemCaseSensitive(root_, key);
    if (!rows) fail_msg("transform file lacks %s", key);
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) A[r][c] = cJSON_GetArrayItem(cJSON_GetArrayItem(rows, r), c)->valuedouble;
}

static cJSON *read_json(const char *path) {
    char *txt = OK_PTR(valve_read_text(path));
    cJSON *j = OK_PTR(cJSON_Parse(txt));
    free(txt);
    return j;
}

/* valve prep IN --landmarks LM --out OUT --size 32 (the tiny checkpoint's frame) */
static void prep(const char *in, const char *lm, const char *out) {
    const char *a[] = {"prep", in, "--landmarks", lm, "--out", out, "--size", "32"};
    assert_int_equal(test_call(cmd_prep, 8, a), CLI_OK);
}

static void assert_same_prep(const char *a, const char *b) {
    hg_volume *va = OK_PTR(hg_volume_read_nifti(a)), *vb = OK_PTR(hg_volume_read_nifti(b));
    assert_int_equal(va->nx * va->ny * va->nz, vb->nx * vb->ny * vb->nz);
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) assert_near(va->affine[r][c], vb->affine[r][c], 1e-4);
    double worst = 0;
    for (int64_t t = 0; t < va->nx * va->ny * va->nz; t++) worst = fmax(worst, fabs(va->data[t] - vb->data[t]));
    if (worst > 1e-4) fail_msg("%s and %s differ by %g", a, b, worst);
    hg_volume_free(va);
    hg_volume_free(vb);
}

static void test_prep_dicom_equals_nifti(void **state) {
    char o1[400], o2[400], lm[400];
    /* the oblique series with its landmarks (three balls) */
    snprintf(o1, sizeof o1, "%s/ob_dcm.nii.gz", root);
    snprintf(o2, sizeof o2, "%s/ob_nii.nii.gz", root);
    prep(FIX "oblique", FIX "oblique_landmarks.json", o1);
    prep(FIX "oblique.nii.gz", FIX "oblique_landmarks.json", o2);
    assert_same_prep(o1, o2);
    /* the shuffled axial series, landmarks around its centre (RAS: the volume spans x in
     * [-16.5, 17.6], y in [-16.9, 20.3], z in [-101.25, -66.75]) */
    snprintf(lm, sizeof lm, "%s/axial_lm.json", root);
    FILE *f = OK_PTR(fopen(lm, "w"));
    fputs("{\"points\": [[12.0, 1.5, -80.0], [-8.0, 12.0, -84.0], [-6.0, -9.0, -88.0]]}\n", f);
    fclose(f);
    snprintf(o1, sizeof o1, "%s/ax_dcm.nii.gz", root);
    snprintf(o2, sizeof o2, "%s/ax_nii.nii.gz", root);
    prep(FIX "shuffled", lm, o1);
    prep(FIX "axial.nii.gz", lm, o2);
    assert_same_prep(o1, o2);
    /* a refused series: prep fails with the reader's line, writes nothing */
    snprintf(o1, sizeof o1, "%s/gap.nii.gz", root);
    const char *a[] = {"prep", FIX "gap", "--landmarks", lm, "--out", o1};
    assert_int_equal(test_call(cmd_prep, 6, a), CLI_FAIL);
    assert_int_not_equal(access(o1, F_OK), 0);
}

/* the template's commissure nodes, in the model world (aligned frame) */
static void template_commissures(double c[3][3]) {
    valve_template_params p;
    valve_template_defaults(&p);
    hg_mesh *t = OK_PTR(valve_template_build(&p, 0));
    const char *names[3] = {"commissure1", "commissure2", "commissure3"};
    for (int k = 0; k < 3; k++) {
        const hg_mesh_set *s = OK_PTR(hg_mesh_find_nset(t, names[k]));
        memcpy(c[k], t->nodes + 3 * s->ids[0], sizeof(double[3]));
    }
    hg_mesh_free(t);
}

static void test_prepped_oblique_scan_is_in_scanner_mm(void **state) {
    char out[400], tj[400];
    snprintf(out, sizeof out, "%s/ob.nii.gz", root);
    snprintf(tj, sizeof tj, "%s/ob.transform.json", root);
    prep(FIX "oblique", FIX "oblique_landmarks.json", out);
    hg_volume *img = OK_PTR(hg_volume_read_nifti(out));
    cJSON *t = read_json(tj), *l = read_json(FIX "oblique_landmarks.json");
    double v2s[4][4], v2a[4][4], a2v[4][4];
    read_mat(t, "voxel_to_scanner", v2s);
    read_mat(t, "voxel_to_aligned", v2a);
    /* the image's affine is voxel -> scanner (oblique), not the aligned frame */
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) assert_near(img->affine[r][c], v2s[r][c], 1e-5);
    assert_true(fabs(img->affine[0][1]) > 0.05 && fabs(img->affine[2][0]) > 0.05);
    /* the template's commissures, through the image's voxels, land on the balls (scanner
     * RAS mm), where both the prepped image and the original scan are bright */
    double c[3][3];
    template_commissures(c);
    OK_INT(hg_affine4_invert(v2a, a2v));
    hg_volume *scan = OK_PTR(hg_volume_read_nifti(FIX "oblique.nii.gz"));
    const cJSON *pts = cJSON_GetObjectItemCaseSensitive(l, "points");
    for (int k = 0; k < 3; k++) {
        double vox[3], world[3];
        hg_affine4_apply(a2v, c[k], vox);
        hg_volume_voxel_to_world(img, vox, world);
        for (int d = 0; d < 3; d++)
            assert_near(world[d], cJSON_GetArrayItem(cJSON_GetArrayItem(pts, k), d)->valuedouble, 1e-4);
        double in_prep = hg_volume_sample_world(img, world, -1), in_scan = hg_volume_sample_world(scan, world, -1);
        if (!(in_prep > 0.9) || !(in_scan > 1000))
            fail_msg("commissure %d at (%g %g %g): prepped %g, scan %g HU: not on the ball", k, world[0], world[1],
                     world[2], in_prep, in_scan);
    }
    hg_volume_free(scan);
    hg_volume_free(img);
    cJSON_Delete(t);
    cJSON_Delete(l);
}

static hg_mesh *predict_path(valve_run *run, hg_ctx *c, const char *path, char *decision, size_t n) {
    hg_volume *img = valve_image_for_model(run, path, decision, n);
    if (!img) fail_msg("%s", hg_error());
    hg_mesh *m = OK_PTR(valve_run_predict(run, c, img, path, NULL));
    hg_volume_free(img);
    return m;
}

static void assert_same_nodes(const hg_mesh *a, const hg_mesh *b, const double map[4][4], double tol) {
    assert_int_equal(a->n_nodes, b->n_nodes);
    double worst = 0;
    for (int64_t i = 0; i < a->n_nodes; i++) {
        double q[3];
        if (map) hg_affine4_apply(map, b->nodes + 3 * i, q);
        else memcpy(q, b->nodes + 3 * i, sizeof q);
        for (int d = 0; d < 3; d++) worst = fmax(worst, fabs(a->nodes[3 * i + d] - q[d]));
    }
    if (worst > tol) fail_msg("nodes differ by %g mm", worst);
}

static void test_predict_on_prepped_scan_lands_in_scanner_mm(void **state) {
    char out[400], tj[400], aligned[400], pred[400], vtu[500], dec[9000];
    snprintf(out, sizeof out, "%s/ob.nii.gz", root);
    snprintf(tj, sizeof tj, "%s/ob.transform.json", root);
    snprintf(aligned, sizeof aligned, "%s/ob_aligned.nii.gz", root);
    prep(FIX "oblique", FIX "oblique_landmarks.json", out);
    cJSON *t = read_json(tj);
    double v2a[4][4], a2s[4][4];
    read_mat(t, "voxel_to_aligned", v2a);
    read_mat(t, "aligned_to_scanner", a2s);
    cJSON_Delete(t);
    /* the same voxels in the model's world, no transform file: predict uses them as is */
    hg_volume *img = OK_PTR(hg_volume_read_nifti(out));
    memcpy(img->affine, v2a, sizeof v2a);
    OK_INT(hg_volume_write_nifti(img, aligned));
    hg_volume_free(img);
    valve_run run;
    OK_INT(valve_run_load(&run, ckpt));
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_mesh *ms = predict_path(&run, c, out, dec, sizeof dec);
    assert_non_null(strstr(dec, "used as is"));
    assert_non_null(strstr(dec, "ob.transform.json"));
    hg_mesh *ma = predict_path(&run, c, aligned, dec, sizeof dec);
    assert_non_null(strstr(dec, "used as is"));
    /* the prepped scan's mesh = the model-frame mesh carried to the scanner */
    assert_same_nodes(ms, ma, a2s, 1e-4);
    /* valve predict writes that mesh, tagged RAS for Slicer */
    snprintf(pred, sizeof pred, "%s/pred", root);
    const char *pr[] = {"predict", "--checkpoint", ckpt, "--out", pred, "--no-preview", out};
    assert_int_equal(test_call(cmd_predict, 7, pr), CLI_OK);
    snprintf(vtu, sizeof vtu, "%s/ob.vtu", pred);
    hg_mesh *back = OK_PTR(hg_mesh_read_vtu(vtu));
    assert_same_nodes(back, ms, NULL, 1e-9);
    char *txt = OK_PTR(valve_read_text(vtu));
    assert_non_null(strstr(txt, "<Array type=\"String\" Name=\"SPACE\" NumberOfTuples=\"1\" format=\"ascii\">\n        82 65 83 0\n"));
    free(txt);
    hg_mesh_free(back);
    hg_mesh_free(ms);
    hg_mesh_free(ma);
    hg_ctx_free(c);
    valve_run_free(&run);
}

static void test_misframed_images(void **state) {
    char img[400], path[400], dec[9000];
    snprintf(img, sizeof img, "%s/case_0000/image.nii.gz", data);
    hg_volume *v = OK_PTR(hg_volume_read_nifti(img));
    const int64_t S = v->nx;
    valve_run run;
    OK_INT(valve_run_load(&run, ckpt));
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_mesh *direct = predict_path(&run, c, img, dec, sizeof dec);
    assert_non_null(strstr(dec, "used as is"));

    /* flipped x axis, same world: resampled back exactly, the same mesh */
    hg_volume *f = OK_PTR(hg_volume_clone(v));
    for (int64_t k = 0; k < S; k++)
        for (int64_t j = 0; j < S; j++)
            for (int64_t i = 0; i < S; i++) *hg_volume_at(f, i, j, k) = *hg_volume_at(v, S - 1 - i, j, k);
    for (int r = 0; r < 3; r++) {
        f->affine[r][3] += f->affine[r][0] * (double)(S - 1);
        f->affine[r][0] = -f->affine[r][0];
    }
    snprintf(path, sizeof path, "%s/flipped.nii.gz", root);
    OK_INT(hg_volume_write_nifti(f, path));
    hg_volume *back = valve_image_for_model(&run, path, dec, sizeof dec);
    if (!back) fail_msg("%s", hg_error());
    assert_non_null(strstr(dec, "axes -x +y +z"));
    assert_non_null(strstr(dec, "resampled into it"));
    for (int64_t t = 0; t < S * S * S; t++) assert_near(back->data[t], v->data[t], 1e-5);
    for (int r = 0; r < 4; r++)
        for (int k = 0; k < 4; k++) assert_near(back->affine[r][k], v->affine[r][k], 1e-9);
    hg_volume_free(back);
    hg_mesh *mf = predict_path(&run, c, path, dec, sizeof dec);
    assert_same_nodes(mf, direct, NULL, 1e-4);
    hg_mesh_free(mf);
    hg_volume_free(f);

    /* 2 mm voxels over twice the field of view, same centre: resampled to 1 mm, a mesh of the
     * right size (meshed as is, its nodes would spread twice as far) */
    hg_volume *coarse = OK_PTR(hg_volume_new(S, S, S));
    double centre[3], mid[3] = {(S - 1) / 2.0, (S - 1) / 2.0, (S - 1) / 2.0};
    hg_volume_voxel_to_world(v, mid, centre);
    for (int d = 0; d < 3; d++) {
        coarse->affine[d][d] = 2;
        coarse->affine[d][3] = centre[d] - 2 * mid[d];
    }
    for (int64_t k = 0; k < S; k++)
        for (int64_t j = 0; j < S; j++)
            for (int64_t i = 0; i < S; i++) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3];
                hg_volume_voxel_to_world(coarse, ijk, x);
                *hg_volume_at(coarse, i, j, k) = (float)hg_volume_sample_world(v, x, 0);
            }
    snprintf(path, sizeof path, "%s/coarse.nii.gz", root);
    OK_INT(hg_volume_write_nifti(coarse, path));
    hg_mesh *mc = predict_path(&run, c, path, dec, sizeof dec);
    assert_non_null(strstr(dec, "2 x 2 x 2 mm"));
    assert_non_null(strstr(dec, "resampled into it"));
    double ext_d[3], ext_c[3];
    for (int d = 0; d < 3; d++) {
        double lo = INFINITY, hi = -INFINITY, lo2 = INFINITY, hi2 = -INFINITY;
        for (int64_t i = 0; i < direct->n_nodes; i++) {
            lo = fmin(lo, direct->nodes[3 * i + d]), hi = fmax(hi, direct->nodes[3 * i + d]);
            lo2 = fmin(lo2, mc->nodes[3 * i + d]), hi2 = fmax(hi2, mc->nodes[3 * i + d]);
        }
        ext_d[d] = hi - lo, ext_c[d] = hi2 - lo2;
        if (fabs(ext_c[d] - ext_d[d]) > 0.1 * ext_d[d])
            fail_msg("axis %d: the 2 mm image's mesh spans %g mm, the 1 mm image's %g mm", d, ext_c[d], ext_d[d]);
    }
    hg_mesh_free(mc);
    /* the same 2 mm voxels but only a corner of the model's field of view: refused */
    for (int d = 0; d < 3; d++) coarse->affine[d][3] += 40;
    snprintf(path, sizeof path, "%s/offside.nii.gz", root);
    OK_INT(hg_volume_write_nifti(coarse, path));
    assert_null(valve_image_for_model(&run, path, dec, sizeof dec));
    assert_non_null(strstr(hg_error(), "offside.nii.gz: refused"));
    assert_non_null(strstr(hg_error(), "fall inside the image"));
    hg_volume_free(coarse);

    /* raw HU: refused in one line, by valve predict too (nothing written for it) */
    hg_volume *hu = OK_PTR(hg_volume_clone(v));
    for (int64_t t = 0; t < S * S * S; t++) hu->data[t] = hu->data[t] * 800 - 100;
    snprintf(path, sizeof path, "%s/raw_hu.nii.gz", root);
    OK_INT(hg_volume_write_nifti(hu, path));
    hg_volume_free(hu);
    assert_null(valve_image_for_model(&run, path, dec, sizeof dec));
    assert_non_null(strstr(hg_error(), "raw_hu.nii.gz: refused: intensities span [-100, "));
    assert_non_null(strstr(hg_error(), "raw HU?"));
    assert_null(strchr(hg_error(), '\n'));
    char pred[400], inp[500];
    snprintf(pred, sizeof pred, "%s/pred_hu", root);
    const char *pr[] = {"predict", "--checkpoint", ckpt, "--out", pred, "--no-preview", path};
    assert_int_equal(test_call(cmd_predict, 7, pr), CLI_FAIL);
    snprintf(inp, sizeof inp, "%s/raw_hu.inp", pred);
    assert_int_not_equal(access(inp, F_OK), 0);

    hg_mesh_free(direct);
    hg_volume_free(v);
    hg_ctx_free(c);
    valve_run_free(&run);
}


static cJSON *json_mat(const double A[4][4]) {
    cJSON *rows = cJSON_CreateArray();
    for (int r = 0; r < 4; r++) {
        cJSON *row = cJSON_CreateArray();
        for (int c = 0; c < 4; c++) cJSON_AddItemToArray(row, cJSON_CreateNumber(A[r][c]));
        cJSON_AddItemToArray(rows, row);
    }
    return rows;
}

static void write_json(const char *path, cJSON *j) {
    char *txt = OK_PTR(cJSON_Print(j));
    FILE *f = OK_PTR(fopen(path, "w"));
    fputs(txt, f);
    fclose(f);
    free(txt);
}

/* A phantom case carried rigidly into a "scanner" frame, with the transform file valve prep
 * would write, loads as the original case: image in the model frame, meshes and landmarks
 * carried back. */
static void test_prepped_case_loads_in_model_frame(void **state) {
    char src[400], dst[400], p[500], q[500];
    snprintf(src, sizeof src, "%s/case_0001", data);
    snprintf(dst, sizeof dst, "%s/scan_case", root);
    assert_int_equal(mkdir(dst, 0755), 0);
    /* T: rotation of 0.7 rad about (1, 2, 2)/3, then a shift */
    double T[4][4] = {{0}}, ax[3] = {1.0 / 3, 2.0 / 3, 2.0 / 3}, th = 0.7, t[3] = {112.5, -60.25, 31};
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) {
            double K = (r == c) ? 0 : ((r + 1) % 3 == c ? -ax[3 - r - c] : ax[3 - r - c]);
            T[r][c] = (r == c) * cos(th) + (1 - cos(th)) * ax[r] * ax[c] + sin(th) * K;
        }
        T[r][3] = t[r];
    }
    T[3][3] = 1;
    snprintf(p, sizeof p, "%s/image.nii.gz", src);
    hg_volume *v = OK_PTR(hg_volume_read_nifti(p));
    double F[4][4], TF[4][4];
    memcpy(F, v->affine, sizeof F);
    hg_affine4_mul(T, F, TF);
    memcpy(v->affine, TF, sizeof TF);
    snprintf(q, sizeof q, "%s/image.nii.gz", dst);
    OK_INT(hg_volume_write_nifti(v, q));
    hg_volume_free(v);
    cJSON *tj = cJSON_CreateObject();
    cJSON_AddItemToObject(tj, "voxel_to_scanner", json_mat(TF));
    cJSON_AddItemToObject(tj, "voxel_to_aligned", json_mat(F));
    snprintf(q, sizeof q, "%s/image.transform.json", dst);
    write_json(q, tj);
    cJSON_Delete(tj);
    for (int k = 0; k < VALVE_N_COMP; k++) {
        snprintf(p, sizeof p, "%s/gt_%s.vtk", src, valve_components[k]);
        hg_mesh *m = OK_PTR(hg_mesh_read(p));
        for (int64_t i = 0; i < m->n_nodes; i++) hg_affine4_apply(T, m->nodes + 3 * i, m->nodes + 3 * i);
        snprintf(q, sizeof q, "%s/gt_%s.vtk", dst, valve_components[k]);
        OK_INT(hg_mesh_write(m, q, NULL));
        hg_mesh_free(m);
    }
    snprintf(p, sizeof p, "%s/landmarks.json", src);
    cJSON *lj = read_json(p), *l = cJSON_GetObjectItemCaseSensitive(lj, "landmarks"), *e;
    cJSON_ArrayForEach(e, l) {
        cJSON *xyz = cJSON_IsObject(e) ? cJSON_GetObjectItemCaseSensitive(e, "xyz") : e;
        double x[3];
        for (int d = 0; d < 3; d++) x[d] = cJSON_GetArrayItem(xyz, d)->valuedouble;
        hg_affine4_apply(T, x, x);
        for (int d = 0; d < 3; d++) cJSON_SetNumberValue(cJSON_GetArrayItem(xyz, d), x[d]);
    }
    snprintf(q, sizeof q, "%s/landmarks.json", dst);
    write_json(q, lj);
    cJSON_Delete(lj);

    valve_case a, b;
    char ia[500], ib[500], ga[500], gb[500], la[500], lb[500];
    snprintf(ia, sizeof ia, "%s/image.nii.gz", src);
    snprintf(ib, sizeof ib, "%s/image.nii.gz", dst);
    snprintf(ga, sizeof ga, "%s", src);
    snprintf(gb, sizeof gb, "%s", dst);
    snprintf(la, sizeof la, "%s/landmarks.json", src);
    snprintf(lb, sizeof lb, "%s/landmarks.json", dst);
    OK_INT(valve_case_load(&a, "a", ia, ga, la));
    OK_INT(valve_case_load(&b, "b", ib, gb, lb));
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            assert_near(b.image->affine[r][c], a.image->affine[r][c], 1e-6);
            assert_near(b.world_to_voxel[r][c], a.world_to_voxel[r][c], 1e-6);
        }
    /* (1e-4 mm: NIfTI stores the scanner affine in float32) */
    for (int k = 0; k < VALVE_N_COMP; k++) {
        assert_int_equal(a.gt[k]->n_nodes, b.gt[k]->n_nodes);
        for (int64_t i = 0; i < 3 * a.gt[k]->n_nodes; i++) assert_near(b.gt[k]->nodes[i], a.gt[k]->nodes[i], 1e-4);
    }
    for (int k = 0; k < VALVE_N_LANDMARKS; k++)
        for (int d = 0; d < 3; d++) assert_near(b.landmarks[k][d], a.landmarks[k][d], 1e-4);
    valve_case_free(&b);
    /* a transform file of another image is not applied */
    tj = cJSON_CreateObject();
    cJSON_AddItemToObject(tj, "voxel_to_scanner", json_mat(F));
    cJSON_AddItemToObject(tj, "voxel_to_aligned", json_mat(F));
    snprintf(q, sizeof q, "%s/image.transform.json", dst);
    write_json(q, tj);
    cJSON_Delete(tj);
    OK_INT(valve_case_load(&b, "b", ib, NULL, NULL));
    assert_near(b.image->affine[0][3], TF[0][3], 1e-6);
    valve_case_free(&b);
    /* a broken one is an error naming it */
    FILE *f = OK_PTR(fopen(q, "w"));
    fputs("{\"voxel_to_scanner\": 3}", f);
    fclose(f);
    assert_int_equal(valve_case_load(&b, "b", ib, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "image.transform.json: not a valve prep transform file"));
    valve_case_free(&a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_prep_dicom_equals_nifti),
        cmocka_unit_test(test_prepped_oblique_scan_is_in_scanner_mm),
        cmocka_unit_test(test_predict_on_prepped_scan_lands_in_scanner_mm),
        cmocka_unit_test(test_misframed_images),
        cmocka_unit_test(test_prepped_case_loads_in_model_frame),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
