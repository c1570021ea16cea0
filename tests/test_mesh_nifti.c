/* NIfTI volumes: files written by nibabel (tests/fixtures/mesh_nifti_fixture.py) read with the
 * right values (scl_slope/inter applied) and affine (sform preferred over qform), our files
 * read back, and bad files failing clearly. With HG_MESH_KEEP=DIR a written file is left in
 * DIR for the nibabel check in the fixture script. */
#include "testutil.h"
#include "test_mesh_util.h"
#include "mesh/image/volume.h"

#define FIX "tests/fixtures/mesh/"

static void check_against(const hg_volume *v, const char *values, const char *affine, double vtol, double atol) {
    hg_arena *a = OK_PTR(hg_arena_new("nii", 1 << 20));
    hg_tensor *val = load_npy(a, values, HG_F64), *aff = load_npy(a, affine, HG_F64);
    assert_int_equal(val->numel, v->nx * v->ny * v->nz);
    for (int64_t i = 0; i < val->numel; i++) assert_near(v->data[i], ((double *)val->data)[i], vtol);
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) assert_near(v->affine[r][c], ((double *)aff->data)[4 * r + c], atol);
    hg_arena_free(a);
}

static void test_read_nibabel_int16_sform(void **state) {
    hg_volume *v = OK_PTR(hg_volume_read_nifti(FIX "nifti_int16.nii.gz"));
    assert_int_equal(v->nx, 5);
    assert_int_equal(v->ny, 4);
    assert_int_equal(v->nz, 3);
    /* Values: raw * 0.5 - 3, exact in float; the sform (not the qform = 2 I) is the affine. */
    check_against(v, FIX "nifti_int16_values.npy", FIX "nifti_int16_affine.npy", 0, 1e-6);
    /* x fastest: voxel (i,j,k) = raw[i][j][k] = (i*12 + j*3 + k) * 7 - 100 before scaling. */
    assert_near(*hg_volume_at(v, 4, 1, 2), ((4 * 12 + 1 * 3 + 2) * 7 - 100) * 0.5 - 3, 0);
    double ijk[3] = {1, 2, 1}, xyz[3], back[3];
    hg_volume_voxel_to_world(v, ijk, xyz);
    OK_INT(hg_volume_world_to_voxel(v, xyz, back));
    for (int d = 0; d < 3; d++) assert_near(back[d], ijk[d], 1e-12);
    hg_volume_free(v);
}

/* The same image written big-endian by nibabel: header fields and voxels byte-swapped. */
static void test_read_big_endian(void **state) {
    hg_volume *v = OK_PTR(hg_volume_read_nifti(FIX "nifti_int16_be.nii.gz"));
    check_against(v, FIX "nifti_int16_values.npy", FIX "nifti_int16_affine.npy", 0, 1e-6);
    hg_volume_free(v);
}

static void test_read_qform_only_and_4d(void **state) {
    hg_volume *v = OK_PTR(hg_volume_read_nifti(FIX "nifti_qform.nii"));
    assert_int_equal(v->nx, 3);
    /* float64 data in, float out; the qform (a permutation with a flip) is the affine. */
    check_against(v, FIX "nifti_qform_values.npy", FIX "nifti_qform_affine.npy", 1e-4, 1e-5);
    hg_volume_free(v);
    v = OK_PTR(hg_volume_read_nifti(FIX "nifti_4d_t1.nii.gz"));
    assert_int_equal(v->nz, 2);
    assert_near(*hg_volume_at(v, 2, 1, 1), 2 * 6 + 1 * 2 + 1, 0); /* arange over (3,3,2), C order */
    hg_volume_free(v);
}

static void test_write_read_round_trip(void **state) {
    hg_volume *v = OK_PTR(hg_volume_new(6, 5, 4));
    for (int64_t i = 0; i < 6 * 5 * 4; i++) v->data[i] = (float)(sin((double)i) * 1000);
    /* Rotation about z and x, anisotropic voxels, translation: representable as a qform too. */
    double cz = cos(0.4), sz = sin(0.4), cx = cos(-0.2), sx = sin(-0.2);
    double R[3][3] = {{cz, -sz * cx, sz * sx}, {sz, cz * cx, -cz * sx}, {0, sx, cx}};
    double vox[3] = {0.7, 1.3, 2.1}, t[3] = {-50.25, 12.5, 100};
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) v->affine[r][c] = R[r][c] * vox[c];
        v->affine[r][3] = t[r];
    }
    const char *names[] = {"rt.nii.gz", "rt.nii"};
    for (int k = 0; k < 2; k++) {
        const char *p = tmp_path(names[k]);
        OK_INT(hg_volume_write_nifti(v, p));
        if (getenv("HG_MESH_KEEP") && k == 0) {
            char dst[512];
            snprintf(dst, sizeof dst, "%s/hg_nifti_check.nii.gz", getenv("HG_MESH_KEEP"));
            OK_INT(hg_volume_write_nifti(v, dst));
        }
        hg_volume *r = OK_PTR(hg_volume_read_nifti(p));
        assert_int_equal(r->nx, 6);
        assert_int_equal(r->nz, 4);
        assert_memory_equal(r->data, v->data, 6 * 5 * 4 * sizeof(float));
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) assert_near(r->affine[i][j], v->affine[i][j], 1e-5 * (1 + fabs(v->affine[i][j])));
        hg_volume_free(r);
        remove(p);
    }
    /* Nothing partial and a clear message for an impossible target. */
    assert_int_equal(hg_volume_write_nifti(v, "/nonexistent/dir/x.nii.gz"), -1);
    assert_error_has("/nonexistent/dir/x.nii.gz", NULL);
    assert_int_equal(hg_volume_write_nifti(v, tmp_path("x.img")), -1);
    assert_error_has(".nii", NULL);
    v->affine[0][0] = NAN;
    const char *p = tmp_path("nan.nii");
    assert_int_equal(hg_volume_write_nifti(v, p), -1);
    assert_error_has("non-finite", NULL);
    assert_false(file_exists(p));
    assert_false(file_exists(tmp_path("nan.nii.tmp")));
    hg_volume_free(v);
}

static void test_bad_files(void **state) {
    hg_clear_error();
    assert_null(hg_volume_read_nifti(FIX "nifti_4d_t2.nii.gz"));
    assert_error_has("nifti_4d_t2.nii.gz", "only 3D");
    assert_null(hg_volume_read_nifti("/nonexistent/ct.nii.gz"));
    assert_error_has("/nonexistent/ct.nii.gz", "cannot open");
    const char *p = write_text("junk.nii", "this is not a nifti file at all, not even close to 348 bytes\n");
    assert_null(hg_volume_read_nifti(p));
    assert_error_has(p, "NIfTI");
    remove(p);
    /* A header cut short of its data. */
    FILE *in = fopen(FIX "nifti_qform.nii", "rb");
    unsigned char buf[400];
    size_t n = fread(buf, 1, sizeof buf, in);
    fclose(in);
    assert_true(n == 400);
    p = tmp_path("cut.nii");
    FILE *out = fopen(p, "wb");
    fwrite(buf, 1, 400, out);
    fclose(out);
    assert_null(hg_volume_read_nifti(p));
    assert_error_has(p, "truncated");
    remove(p);
    assert_null(hg_volume_new(0, 4, 4));
    assert_error_has("bad size", NULL);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_read_nibabel_int16_sform),
        cmocka_unit_test(test_read_big_endian),
        cmocka_unit_test(test_read_qform_only_and_4d),
        cmocka_unit_test(test_write_read_round_trip),
        cmocka_unit_test(test_bad_files),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
