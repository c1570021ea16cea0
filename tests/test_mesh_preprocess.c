/* CT preprocessing: window, landmark frame, and the whole pipeline on a synthetic anisotropic,
 * rotated scan whose landmarks (bright blobs) must come out where the alignment puts them,
 * with transforms that map output points back to the scanner. */
#include "testutil.h"
#include "tensor/geom3.h"
#include "mesh/image/preprocess.h"
#include "mesh/image/volume.h"

static void rot_xyz(double ax, double ay, double az, double R[3][3]) {
    double cx = cos(ax), sx = sin(ax), cy = cos(ay), sy = sin(ay), cz = cos(az), sz = sin(az);
    double Rx[3][3] = {{1, 0, 0}, {0, cx, -sx}, {0, sx, cx}}, Ry[3][3] = {{cy, 0, sy}, {0, 1, 0}, {-sy, 0, cy}},
           Rz[3][3] = {{cz, -sz, 0}, {sz, cz, 0}, {0, 0, 1}}, T[3][3];
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            T[r][c] = 0;
            for (int k = 0; k < 3; k++) T[r][c] += Ry[r][k] * Rx[k][c];
        }
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            R[r][c] = 0;
            for (int k = 0; k < 3; k++) R[r][c] += Rz[r][k] * T[k][c];
        }
}

static void test_window(void **state) {
    hg_volume *v = OK_PTR(hg_volume_new(4, 1, 1));
    float vals[4] = {-500, 0, 300, 2000};
    memcpy(v->data, vals, sizeof vals);
    OK_INT(hg_prep_window(v, -100, 700));
    assert_near(v->data[0], 0, 0);
    assert_near(v->data[1], 0.125, 1e-7);
    assert_near(v->data[2], 0.5, 1e-7);
    assert_near(v->data[3], 1, 0);
    v->data[0] = NAN;
    OK_INT(hg_prep_window(v, 0, 1));
    assert_near(v->data[0], 0, 0);
    assert_int_equal(hg_prep_window(v, 5, 5), -1);
    assert_non_null(strstr(hg_error(), "window"));
    hg_volume_free(v);
}

static void test_landmark_frame(void **state) {
    const double lm[3][3] = {{10, 2, 3}, {4, 9, 1}, {-3, 1, 6}}, center[3] = {1, -2, 5};
    const double az = 0.6;
    double T[4][4], q[3][3];
    OK_INT(hg_prep_landmark_frame(lm, center, az, T));
    /* rotation part is orthonormal with det +1 */
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            double s = T[0][r] * T[0][c] + T[1][r] * T[1][c] + T[2][r] * T[2][c];
            assert_near(s, r == c, 1e-12);
        }
    assert_near(hg_det3((const double[9]){T[0][0], T[0][1], T[0][2], T[1][0], T[1][1], T[1][2], T[2][0], T[2][1], T[2][2]}),
                1, 1e-12);
    for (int i = 0; i < 3; i++) hg_affine4_apply(T, lm[i], q[i]);
    for (int d = 0; d < 3; d++) assert_near((q[0][d] + q[1][d] + q[2][d]) / 3, center[d], 1e-12);
    for (int i = 0; i < 3; i++) assert_near(q[i][2], center[2], 1e-12); /* plane -> z = const */
    assert_near(atan2(q[0][1] - center[1], q[0][0] - center[0]), az, 1e-12);
    /* counter-clockwise order seen from +z: the normal went to +z */
    double cr = (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[1][1] - q[0][1]) * (q[2][0] - q[0][0]);
    assert_true(cr > 0);
    const double line[3][3] = {{0, 0, 0}, {1, 1, 1}, {2, 2, 2}};
    assert_int_equal(hg_prep_landmark_frame(line, center, 0, T), -1);
    assert_non_null(strstr(hg_error(), "collinear"));
}

/* A scan in "scanner" coordinates: rotated axes, voxels 0.7 x 0.8 x 2.0 mm. */
static hg_volume *rotated_scan(double R[3][3]) {
    hg_volume *v = hg_volume_new(110, 100, 45);
    if (!v) return NULL;
    rot_xyz(0.3, -0.2, 0.9, R);
    const double sp[3] = {0.7, 0.8, 2.0}, t[3] = {-20, 15, -30};
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) v->affine[r][c] = R[r][c] * sp[c];
        v->affine[r][3] = t[r];
    }
    return v;
}

/* A linear HU function of scanner position: trilinear resampling reproduces it exactly. */
static double linear_hu(const double x[3]) { return 300 + 4 * x[0] - 3 * x[1] + 2 * x[2]; }

static void test_resampling_is_exact_on_linear_images(void **state) {
    double R[3][3];
    hg_volume *in = OK_PTR(rotated_scan(R));
    for (int64_t k = 0; k < in->nz; k++)
        for (int64_t j = 0; j < in->ny; j++)
            for (int64_t i = 0; i < in->nx; i++) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3];
                hg_volume_voxel_to_world(in, ijk, x);
                *hg_volume_at(in, i, j, k) = (float)linear_hu(x);
            }
    /* the landmarks: any non-collinear triple inside the scan */
    double c0[3] = {55, 50, 22}, lm[3][3];
    hg_volume_voxel_to_world(in, c0, lm[0]);
    for (int d = 0; d < 3; d++) { lm[1][d] = lm[0][d] + (d == 0 ? 8 : 1); lm[2][d] = lm[0][d] + (d == 1 ? 7 : -2); }
    hg_prep_opts o = hg_prep_default_opts();
    o.window_lo = -2000; o.window_hi = 2000; o.size = 24;
    o.antialias = 0; /* plain trilinear: exact everywhere inside the scan */
    double v2s[4][4];
    hg_volume *out = OK_PTR(hg_prep_ct(in, lm, &o, v2s, NULL));
    assert_int_equal(out->nx, 24);
    int inside = 0;
    for (int64_t k = 0; k < 24; k++)
        for (int64_t j = 0; j < 24; j++)
            for (int64_t i = 0; i < 24; i++) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3], src[3];
                hg_affine4_apply(v2s, ijk, x);
                float got = *hg_volume_at(out, i, j, k);
                if (hg_volume_world_to_voxel(in, x, src) == 0 && src[0] > 0.01 && src[1] > 0.01 && src[2] > 0.01 &&
                    src[0] < in->nx - 1.01 && src[1] < in->ny - 1.01 && src[2] < in->nz - 1.01) {
                    assert_near(got, (linear_hu(x) + 2000) / 4000, 2e-6);
                    inside++;
                }
            }
    assert_true(inside > 5000);
    hg_volume_free(out);
    /* with the prefilter a linear image stays linear away from the scan's faces (the kernel
     * is symmetric and sums to one; at the faces edges are replicated) */
    o.antialias = 1;
    out = OK_PTR(hg_prep_ct(in, lm, &o, v2s, NULL));
    int deep = 0;
    for (int64_t k = 0; k < 24; k++)
        for (int64_t j = 0; j < 24; j++)
            for (int64_t i = 0; i < 24; i++) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3], src[3];
                hg_affine4_apply(v2s, ijk, x);
                if (hg_volume_world_to_voxel(in, x, src) == 0 && src[0] > 4 && src[1] > 4 && src[2] > 4 &&
                    src[0] < in->nx - 5 && src[1] < in->ny - 5 && src[2] < in->nz - 5) {
                    assert_near(*hg_volume_at(out, i, j, k), (linear_hu(x) + 2000) / 4000, 2e-6);
                    deep++;
                }
            }
    assert_true(deep > 5000);
    hg_volume_free(out);
    hg_volume_free(in);
}

/* A 0.25 mm scan of stripes 0.5 mm apart: resampled to 1 mm without a prefilter they alias
 * into a coarse pattern; with it they average out. */
static void test_antialias(void **state) {
    hg_volume *in = OK_PTR(hg_volume_new(200, 200, 200));
    for (int d = 0; d < 3; d++) { in->affine[d][d] = 0.25; in->affine[d][3] = -25; }
    for (int64_t k = 0; k < 200; k++)
        for (int64_t j = 0; j < 200; j++)
            for (int64_t i = 0; i < 200; i++) {
                double x = 0.25 * i - 25 + 0.3 * (0.25 * k - 25); /* oblique stripes */
                *hg_volume_at(in, i, j, k) = (float)(300 + 300 * sin(2 * M_PI * x / 0.5));
            }
    const double lm[3][3] = {{10, 0, 0}, {-5, 8.66, 0}, {-5, -8.66, 0}};
    hg_prep_opts o = hg_prep_default_opts();
    o.size = 30; o.azimuth_rad = 0.37; /* an oblique resampling grid */
    double sd[2];
    for (int aa = 0; aa < 2; aa++) {
        o.antialias = aa;
        hg_volume *out = OK_PTR(hg_prep_ct(in, lm, &o, NULL, NULL));
        double s = 0, s2 = 0;
        int cnt = 0;
        for (int64_t k = 5; k < 25; k++)
            for (int64_t j = 5; j < 25; j++)
                for (int64_t i = 5; i < 25; i++) {
                    double v = *hg_volume_at(out, i, j, k);
                    s += v; s2 += v * v; cnt++;
                }
        sd[aa] = sqrt(fmax(0, s2 / cnt - (s / cnt) * (s / cnt)));
        assert_near(s / cnt, 0.5, aa ? 0.01 : 0.1); /* 300 HU in [-100, 700] */
        hg_volume_free(out);
    }
    print_message("stripes: output std %.4f without, %.4f with the prefilter\n", sd[0], sd[1]);
    assert_true(sd[0] > 0.1);
    assert_true(sd[1] < 0.01);
    hg_volume_free(in);
}

static void test_pipeline_places_landmarks(void **state) {
    double R[3][3];
    hg_volume *in = OK_PTR(rotated_scan(R));
    /* three landmarks 12 mm from their centroid in a tilted plane, as bright Gaussian blobs */
    double mid[3] = {54.5, 49.5, 22}, cen[3], lm[3][3];
    hg_volume_voxel_to_world(in, mid, cen); /* the middle of the scan */
    double e1[3] = {0.8, 0.6, 0}, e2[3] = {-0.36, 0.48, 0.8}; /* orthonormal, tilted plane */
    double ang[3] = {0.0, 2.2, 4.1};
    for (int t = 0; t < 3; t++)
        for (int d = 0; d < 3; d++) lm[t][d] = cen[d] + 12 * (cos(ang[t]) * e1[d] + sin(ang[t]) * e2[d]);
    for (int64_t k = 0; k < in->nz; k++)
        for (int64_t j = 0; j < in->ny; j++)
            for (int64_t i = 0; i < in->nx; i++) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3], hu = -50;
                hg_volume_voxel_to_world(in, ijk, x);
                for (int t = 0; t < 3; t++) {
                    double d2 = 0;
                    for (int d = 0; d < 3; d++) d2 += (x[d] - lm[t][d]) * (x[d] - lm[t][d]);
                    hu += 1500 * exp(-d2 / (2 * 2.5 * 2.5));
                }
                *hg_volume_at(in, i, j, k) = (float)hu;
            }
    hg_prep_opts o = hg_prep_default_opts();
    o.window_lo = -100; o.window_hi = 1900;
    o.center[2] = 4; o.azimuth_rad = M_PI / 2;
    double v2s[4][4], a2s[4][4];
    hg_volume *out = OK_PTR(hg_prep_ct(in, lm, &o, v2s, a2s));
    assert_int_equal(out->nx, 64); assert_int_equal(out->nz, 64);
    /* expected aligned positions, from the in-plane coordinates (a, b) of each landmark about
     * the landmarks' centroid in the basis (e1, e2): rotated so the first is at azimuth 90
     * degrees, in plane z = 4 (the plane's normal e1 x e2 -> +z) */
    double lc[3] = {0, 0, 0}, a[3], b[3];
    for (int t = 0; t < 3; t++)
        for (int d = 0; d < 3; d++) lc[d] += lm[t][d] / 3;
    for (int t = 0; t < 3; t++) {
        a[t] = b[t] = 0;
        for (int d = 0; d < 3; d++) { a[t] += (lm[t][d] - lc[d]) * e1[d]; b[t] += (lm[t][d] - lc[d]) * e2[d]; }
    }
    double rot = M_PI / 2 - atan2(b[0], a[0]);
    for (int t = 0; t < 3; t++) {
        double want[3] = {cos(rot) * a[t] - sin(rot) * b[t], sin(rot) * a[t] + cos(rot) * b[t], 4}, back[3];
        /* the transforms map it back to the scanner landmark */
        hg_affine4_apply(a2s, want, back);
        for (int d = 0; d < 3; d++) assert_near(back[d], lm[t][d], 1e-9);
        double vox[3] = {want[0] + 31.5, want[1] + 31.5, want[2] + 31.5};
        hg_affine4_apply(v2s, vox, back);
        for (int d = 0; d < 3; d++) assert_near(back[d], lm[t][d], 1e-6);
        /* the blob's intensity centroid in the output sits there */
        double sw = 0, cx[3] = {0, 0, 0};
        for (int64_t k = 0; k < 64; k++)
            for (int64_t j = 0; j < 64; j++)
                for (int64_t i = 0; i < 64; i++) {
                    double p[3] = {i - 31.5, j - 31.5, k - 31.5}, d2 = 0;
                    for (int d = 0; d < 3; d++) d2 += (p[d] - want[d]) * (p[d] - want[d]);
                    if (d2 > 36) continue;
                    double w = *hg_volume_at(out, i, j, k) - 0.025; /* minus the background (-50 HU) */
                    if (w <= 0) continue;
                    sw += w;
                    for (int d = 0; d < 3; d++) cx[d] += w * p[d];
                }
        assert_true(sw > 0);
        for (int d = 0; d < 3; d++) assert_near(cx[d] / sw, want[d], 0.35);
        /* and the peak value is near the blob's windowed height */
        int64_t ii = (int64_t)lround(vox[0]), jj = (int64_t)lround(vox[1]), kk = (int64_t)lround(vox[2]);
        assert_true(*hg_volume_at(out, ii, jj, kk) > 0.55);
    }
    /* far from everything: the background; outside the scan: 0 */
    assert_near(*hg_volume_at(out, 32, 32, 32), 0.025, 0.02);
    hg_volume_free(out);
    /* bad input */
    o.window_hi = o.window_lo;
    assert_null(hg_prep_ct(in, lm, &o, v2s, a2s));
    assert_non_null(strstr(hg_error(), "window"));
    hg_volume_free(in);
}

/* Congruent triples: aligning a rigidly moved copy onto the original undoes the motion. */
/* Absurd voxel sizes reach hg_prep_ct only from code (the NIfTI reader refuses them), but must
 * not overflow there: 1e-30 mm voxels (a huge prefilter, input coordinates near 1e31) and
 * 1e30 mm ones give an all-zero cube or an error, no undefined behaviour (the sanitizer build
 * runs this). */
static void test_absurd_voxel_sizes(void **state) {
    const double lm[3][3] = {{10, 0, 0}, {-5, 8.66, 0}, {-5, -8.66, 0}};
    const double sizes[] = {1e-30, 1e30, 1e-300};
    for (int t = 0; t < 3; t++) {
        hg_volume *in = OK_PTR(hg_volume_new(4, 4, 4));
        for (int64_t i = 0; i < 64; i++) in->data[i] = 500;
        in->affine[0][0] = sizes[t];
        in->affine[0][3] = -100; /* the cube lies on the far positive side of voxel 0 */
        hg_prep_opts o = hg_prep_default_opts();
        o.size = 8;
        hg_volume *out = hg_prep_ct(in, lm, &o, NULL, NULL);
        if (out) {
            for (int64_t i = 0; i < 8 * 8 * 8; i++) assert_true(isfinite(out->data[i]));
            hg_volume_free(out);
        }
        hg_volume_free(in);
    }
}

static void test_reference_alignment(void **state) {
    const double ref[3][3] = {{12, 1, 20}, {-5, 10, 21}, {-6, -9, 19}};
    double R[3][3], t[3] = {14, -7, 30}, lm[3][3];
    rot_xyz(0.4, 1.1, -2.0, R);
    for (int i = 0; i < 3; i++)
        for (int r = 0; r < 3; r++) lm[i][r] = R[r][0] * ref[i][0] + R[r][1] * ref[i][1] + R[r][2] * ref[i][2] + t[r];
    hg_prep_opts o = hg_prep_default_opts();
    o.use_reference = 1;
    memcpy(o.reference, ref, sizeof ref);
    o.cube_center[0] = 1; o.cube_center[1] = 2; o.cube_center[2] = 20;
    double T[4][4];
    OK_INT(hg_prep_alignment(lm, &o, T));
    for (int r = 0; r < 3; r++) { /* T = [R^T, -R^T t] */
        for (int c = 0; c < 3; c++) assert_near(T[r][c], R[c][r], 1e-12);
        assert_near(T[r][3], -(R[0][r] * t[0] + R[1][r] * t[1] + R[2][r] * t[2]), 1e-10);
    }
    /* the output cube is centred on cube_center: its middle voxel maps there */
    hg_volume *in = OK_PTR(hg_volume_new(8, 8, 8));
    for (int d = 0; d < 3; d++) in->affine[d][3] = lm[0][d] - 4;
    o.size = 5;
    double v2s[4][4], a2s[4][4], mid[3] = {2, 2, 2}, got[3], want[3];
    hg_volume *out = OK_PTR(hg_prep_ct(in, lm, &o, v2s, a2s));
    hg_affine4_apply(v2s, mid, got);
    hg_affine4_apply(a2s, o.cube_center, want);
    for (int d = 0; d < 3; d++) assert_near(got[d], want[d], 1e-9);
    hg_volume_free(out);
    hg_volume_free(in);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_window),
        cmocka_unit_test(test_landmark_frame),
        cmocka_unit_test(test_resampling_is_exact_on_linear_images),
        cmocka_unit_test(test_pipeline_places_landmarks),
        cmocka_unit_test(test_reference_alignment),
        cmocka_unit_test(test_antialias),
        cmocka_unit_test(test_absurd_voxel_sizes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
