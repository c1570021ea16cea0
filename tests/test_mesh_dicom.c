/* DICOM series through DCMTK (mesh/dicom.cc): the series written by pydicom
 * (tests/fixtures/dicom_series.py) read to the same volume and affine as the NIfTI files that
 * script wrote with nibabel from the same array (position order, not name order; per-slice
 * rescale; oblique orientation; LPS -> RAS), and the refusals name the offending file; a slice
 * cut short at any length is refused (GDCM, tried first, aborted on such files). */
#include "testutil.h"
#include <sys/stat.h>
#include <unistd.h>
#include "mesh/image/dicom.h"
#include "mesh/image/volume.h"

#define FIX "tests/fixtures/dicom/"

static void assert_same_volume(const hg_volume *a, const hg_volume *b, double vtol, double atol) {
    assert_int_equal(a->nx, b->nx);
    assert_int_equal(a->ny, b->ny);
    assert_int_equal(a->nz, b->nz);
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++)
            if (fabs(a->affine[r][c] - b->affine[r][c]) > atol)
                fail_msg("affine[%d][%d]: %.9g vs %.9g", r, c, a->affine[r][c], b->affine[r][c]);
    int64_t n = a->nx * a->ny * a->nz;
    for (int64_t t = 0; t < n; t++)
        if (fabs(a->data[t] - b->data[t]) > vtol) fail_msg("voxel %lld: %g vs %g", (long long)t, a->data[t], b->data[t]);
}

static void check_series(const char *dir, const char *nifti) {
    hg_volume *d = OK_PTR(hg_volume_read_dicom(dir)), *n = OK_PTR(hg_volume_read_nifti(nifti));
    /* HU are whole or half integers: exact; the affine within the decimals the files store */
    assert_same_volume(d, n, 0, 1e-4);
    hg_volume_free(d);
    hg_volume_free(n);
}

static void test_axial_matches_nifti(void **state) {
    check_series(FIX "axial", FIX "axial.nii.gz");
    hg_volume *v = OK_PTR(hg_volume_read_dicom(FIX "axial"));
    assert_int_equal(v->nx, 32);
    assert_int_equal(v->nz, 24);
    /* RAS: DICOM x (L) and y (P) negated; columns 1.1 mm, rows 1.2 mm, slices 1.5 mm */
    assert_near(v->affine[0][0], -1.1, 1e-9);
    assert_near(v->affine[1][1], -1.2, 1e-9);
    assert_near(v->affine[2][2], 1.5, 1e-9);
    assert_near(v->affine[0][3], 17.6, 1e-9);
    assert_near(v->affine[1][3], 20.3, 1e-9);
    assert_near(v->affine[2][3], -101.25, 1e-9);
    /* the script's formula: -150 + 6 i - 4 j + 31.5 k + 20 ((i j) mod 7); odd slices are
     * stored with slope 0.5 / intercept -1000, even ones with 1 / -1024 */
    for (int k = 0; k < 24; k += 5)
        for (int j = 0; j < 32; j += 7)
            for (int i = 0; i < 32; i += 3)
                assert_near(*hg_volume_at(v, i, j, k), -150.0 + 6 * i - 4 * j + 31.5 * k + 20 * ((i * j) % 7), 0);
    hg_volume_free(v);
}

static void test_shuffled_names_sorted_by_position(void **state) {
    check_series(FIX "shuffled", FIX "axial.nii.gz");
}

static void test_oblique_matches_nifti(void **state) {
    check_series(FIX "oblique", FIX "oblique.nii.gz");
    hg_volume *v = OK_PTR(hg_volume_read_dicom(FIX "oblique"));
    /* a rotation times the voxel sizes: off-diagonal terms, column norms 1.1, 1.2, 1.5 */
    const double want[3] = {1.1, 1.2, 1.5};
    for (int c = 0; c < 3; c++) {
        double s = 0;
        for (int r = 0; r < 3; r++) s += v->affine[r][c] * v->affine[r][c];
        assert_near(sqrt(s), want[c], 1e-6);
    }
    assert_true(fabs(v->affine[0][1]) > 0.1 && fabs(v->affine[2][0]) > 0.1);
    hg_volume_free(v);
}

static void test_single_file(void **state) {
    assert_int_equal(hg_volume_is_dicom(FIX "single.dcm"), 1);
    assert_int_equal(hg_volume_is_dicom(FIX "axial"), 1);
    assert_int_equal(hg_volume_is_dicom(FIX "axial.nii.gz"), 0);
    assert_int_equal(hg_volume_is_dicom("/nonexistent"), 0);
    hg_volume *s = OK_PTR(hg_volume_read_dicom(FIX "single.dcm")), *n = OK_PTR(hg_volume_read_nifti(FIX "axial.nii.gz"));
    assert_int_equal(s->nz, 1);
    for (int j = 0; j < 32; j++)
        for (int i = 0; i < 32; i++) assert_near(*hg_volume_at(s, i, j, 0), *hg_volume_at(n, i, j, 4), 0);
    /* in-plane axes and the origin = the series' voxel (0, 0, 4) */
    double ijk[3] = {0, 0, 4}, o[3];
    hg_volume_voxel_to_world(n, ijk, o);
    for (int r = 0; r < 3; r++) {
        assert_near(s->affine[r][0], n->affine[r][0], 1e-6); /* the NIfTI's are float32 */
        assert_near(s->affine[r][1], n->affine[r][1], 1e-6);
        assert_near(s->affine[r][3], o[r], 1e-6);
    }
    /* one slice: dz from the file (SliceThickness 1.5 mm) */
    assert_near(s->affine[2][2], 1.5, 1e-9);
    hg_volume_free(s);
    hg_volume_free(n);
}

static void refused(const char *path, const char *file, const char *what) {
    hg_clear_error();
    hg_volume *v = hg_volume_read_dicom(path);
    if (v) { hg_volume_free(v); fail_msg("%s was read", path); }
    const char *e = hg_error();
    if (!strstr(e, file) || !strstr(e, what)) fail_msg("%s: message \"%s\" lacks \"%s\" or \"%s\"", path, e, file, what);
    assert_null(strchr(e, '\n'));
}

static void test_refusals(void **state) {
    refused(FIX "gap", "gap/IM0004.dcm", "a gap");
    refused(FIX "mixed", "mixed/IM0004.dcm", "one series");
    refused(FIX "mixed_orient", "mixed_orient/IM0002.dcm", "ImageOrientationPatient differs");
    refused(FIX "mixed_size", "mixed_size/IM0003.dcm", "10 rows x 8 columns");
    refused(FIX "tilt", "tilt/IM0001.dcm", "gantry tilt");
    refused(FIX "tilt", "tilt/IM0001.dcm", "GantryDetectorTilt 12");
    refused("/nonexistent/dir", "/nonexistent/dir", "no such file");
    refused(FIX "oblique_landmarks.json", "oblique_landmarks.json", "not a readable DICOM file");
    /* an empty folder; a folder with a stray text file */
    char dir[128], f[200];
    snprintf(dir, sizeof dir, "/tmp/hg_test_dicom_%d", (int)getpid());
    assert_int_equal(mkdir(dir, 0755), 0);
    refused(dir, dir, "no DICOM files");
    snprintf(f, sizeof f, "%s/notes.txt", dir);
    FILE *fp = fopen(f, "w");
    fputs("not an image\n", fp);
    fclose(fp);
    refused(dir, "notes.txt", "not a readable DICOM file");
    unlink(f);
    /* a slice cut short anywhere: refused (the whole file reads) */
    FILE *in = OK_PTR(fopen(FIX "axial/IM0001.dcm", "rb"));
    unsigned char buf[8192];
    size_t size = fread(buf, 1, sizeof buf, in);
    fclose(in);
    assert_true(size > 3000 && size < sizeof buf);
    snprintf(f, sizeof f, "%s/cut.dcm", dir);
    for (size_t len = 0; len <= size; len += len < 200 ? 1 : 7) {
        size_t l = len > size ? size : len;
        fp = OK_PTR(fopen(f, "wb"));
        fwrite(buf, 1, l, fp);
        fclose(fp);
        hg_clear_error();
        hg_volume *v = hg_volume_read_dicom(f);
        if (l < size && v) fail_msg("%s cut to %zu of %zu bytes was read", f, l, size);
        if (!v && !strstr(hg_error(), "cut.dcm")) fail_msg("cut to %zu: \"%s\"", l, hg_error());
        hg_volume_free(v);
    }
    fp = OK_PTR(fopen(f, "wb"));
    fwrite(buf, 1, size, fp);
    fclose(fp);
    hg_volume_free(OK_PTR(hg_volume_read_dicom(f)));
    unlink(f);
    rmdir(dir);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_axial_matches_nifti),
        cmocka_unit_test(test_shuffled_names_sorted_by_position),
        cmocka_unit_test(test_oblique_matches_nifti),
        cmocka_unit_test(test_single_file),
        cmocka_unit_test(test_refusals),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
