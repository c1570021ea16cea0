/* Cubic B-spline displacement fields: partition of unity, Jacobian vs finite differences,
 * the Lipschitz bound really bounds, the inverse by fixed-point iteration is accurate,
 * determinism per seed, image warping agrees with the field. */
#include "testutil.h"
#include "mesh/image/deform.h"
#include "mesh/image/volume.h"

static const double box_lo[3] = {-32, -30, -28}, box_hi[3] = {32, 30, 28};

static void test_partition_of_unity(void **state) {
    hg_bspline_field *f = OK_PTR(hg_bspline_field_new(box_lo, box_hi, 8.0));
    assert_true(f->n[0] >= 11 && f->n[1] >= 10 && f->n[2] >= 10);
    int64_t total = f->n[0] * f->n[1] * f->n[2];
    for (int64_t t = 0; t < total; t++) {
        f->coef[3 * t] = 1.5; f->coef[3 * t + 1] = -0.5; f->coef[3 * t + 2] = 2.0;
    }
    hg_rng r; hg_rng_seed(&r, 5);
    for (int t = 0; t < 100; t++) {
        double x[3], u[3], J[3][3];
        for (int d = 0; d < 3; d++) x[d] = box_lo[d] + (box_hi[d] - box_lo[d]) * hg_rng_uniform(&r);
        hg_bspline_field_eval(f, x, u, J);
        assert_near(u[0], 1.5, 1e-12); assert_near(u[1], -0.5, 1e-12); assert_near(u[2], 2.0, 1e-12);
        for (int q = 0; q < 3; q++)
            for (int d = 0; d < 3; d++) assert_near(J[q][d], 0.0, 1e-12);
    }
    /* far outside the grid the field is zero */
    double far[3] = {200, 0, 0}, u[3];
    hg_bspline_field_eval(f, far, u, NULL);
    assert_near(u[0], 0, 0);
    hg_bspline_field_free(f);
    assert_null(hg_bspline_field_new(box_lo, box_hi, 0));
    assert_non_null(strstr(hg_error(), "spacing"));
}

static void test_jacobian_and_lipschitz(void **state) {
    hg_bspline_field *f = OK_PTR(hg_bspline_field_new(box_lo, box_hi, 10.0));
    hg_rng r; hg_rng_seed(&r, 6);
    double scale = hg_bspline_field_randomize(f, &r, 4.0, 0.45);
    assert_true(scale > 0 && scale < 1); /* 4 mm draws at 10 mm spacing need scaling down */
    double L = hg_bspline_field_max_jacobian_norm(f, 4), bound = hg_bspline_field_lipschitz_bound(f);
    assert_near(L, 0.45, 1e-9);
    double worst_fro = 0, worst_spec = 0, umax = 0;
    for (int t = 0; t < 3000; t++) {
        double x[3], u[3], J[3][3];
        for (int d = 0; d < 3; d++) x[d] = box_lo[d] - 10 + (box_hi[d] - box_lo[d] + 20) * hg_rng_uniform(&r);
        hg_bspline_field_eval(f, x, u, J);
        double fro = 0;
        for (int q = 0; q < 3; q++)
            for (int d = 0; d < 3; d++) fro += J[q][d] * J[q][d];
        worst_fro = fmax(worst_fro, sqrt(fro));
        /* spectral norm: max |J v| over many unit v (a lower estimate) */
        for (int s = 0; s < 20; s++) {
            double v[3] = {hg_rng_normal(&r), hg_rng_normal(&r), hg_rng_normal(&r)}, n = 0, Jv2 = 0;
            for (int d = 0; d < 3; d++) n += v[d] * v[d];
            for (int q = 0; q < 3; q++) {
                double s1 = 0;
                for (int d = 0; d < 3; d++) s1 += J[q][d] * v[d];
                Jv2 += s1 * s1;
            }
            worst_spec = fmax(worst_spec, sqrt(Jv2 / n));
        }
        umax = fmax(umax, sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]));
        if (t < 50) { /* central differences of u */
            for (int d = 0; d < 3; d++) {
                double xp[3] = {x[0], x[1], x[2]}, xm[3] = {x[0], x[1], x[2]}, up[3], um[3];
                xp[d] += 1e-5; xm[d] -= 1e-5;
                hg_bspline_field_eval(f, xp, up, NULL);
                hg_bspline_field_eval(f, xm, um, NULL);
                for (int q = 0; q < 3; q++) assert_near(J[q][d], (up[q] - um[q]) / 2e-5, 1e-7);
            }
        }
    }
    assert_true(worst_fro <= bound);       /* the rigorous bound holds */
    assert_true(worst_spec <= 1.05 * L);   /* the lattice estimate is sharp */
    assert_true(worst_spec > 0.6 * L);
    assert_true(umax > 0.5);               /* about a mm of displacement or more */
    hg_bspline_field_free(f);
}

static void test_inverse_is_accurate(void **state) {
    hg_bspline_field *f = OK_PTR(hg_bspline_field_new(box_lo, box_hi, 12.0));
    hg_rng r; hg_rng_seed(&r, 8);
    hg_bspline_field_randomize(f, &r, 3.0, 0.45);
    enum { N = 500 };
    double *p = malloc(sizeof(double) * 3 * N), *y = malloc(sizeof(double) * 3 * N), *back = malloc(sizeof(double) * 3 * N);
    for (int t = 0; t < 3 * N; t++) p[t] = -30 + 60 * hg_rng_uniform(&r);
    OK_INT(hg_bspline_field_invert_points(f, N, p, y, 1e-12, 200));
    hg_bspline_field_apply_points(f, N, y, back);
    double worst = 0, moved = 0;
    for (int t = 0; t < 3 * N; t++) {
        worst = fmax(worst, fabs(back[t] - p[t]));
        moved = fmax(moved, fabs(y[t] - p[t]));
    }
    assert_true(worst < 1e-9); /* the brief asks < 1e-6 mm */
    assert_true(moved > 0.5);
    /* single-point API agrees and reports its iteration count */
    double one[3];
    int it = hg_bspline_field_invert(f, p, one, 1e-12, 200);
    assert_true(it > 1 && it < 200);
    for (int d = 0; d < 3; d++) assert_near(one[d], y[d], 1e-11);
    /* in place */
    memcpy(back, p, sizeof(double) * 3 * N);
    OK_INT(hg_bspline_field_invert_points(f, N, back, back, 1e-12, 200));
    for (int t = 0; t < 3 * N; t++) assert_near(back[t], y[t], 1e-11);
    /* a field that is not contractive fails loudly instead of returning garbage */
    int64_t total = f->n[0] * f->n[1] * f->n[2] * 3;
    for (int64_t t = 0; t < total; t++) f->coef[t] = 40.0 * (hg_rng_uniform(&r) - 0.5);
    assert_int_equal(hg_bspline_field_invert_points(f, N, p, y, 1e-12, 50), -1);
    assert_non_null(strstr(hg_error(), "converge"));
    free(p); free(y); free(back);
    hg_bspline_field_free(f);
}

static void test_random_field_deterministic(void **state) {
    hg_bspline_field *a = OK_PTR(hg_bspline_field_new(box_lo, box_hi, 16.0));
    hg_bspline_field *b = OK_PTR(hg_bspline_field_new(box_lo, box_hi, 16.0));
    hg_rng r1, r2; hg_rng_seed(&r1, 42); hg_rng_seed(&r2, 42);
    hg_bspline_field_randomize(a, &r1, 2.0, 0.45);
    hg_bspline_field_randomize(b, &r2, 2.0, 0.45);
    size_t bytes = sizeof(double) * 3 * (size_t)(a->n[0] * a->n[1] * a->n[2]);
    assert_memory_equal(a->coef, b->coef, bytes);
    hg_rng_seed(&r2, 43);
    hg_bspline_field_randomize(b, &r2, 2.0, 0.45);
    assert_true(memcmp(a->coef, b->coef, bytes) != 0);
    /* 1 mm at 16 mm spacing is mild: not rescaled */
    hg_rng_seed(&r1, 42);
    assert_near(hg_bspline_field_randomize(a, &r1, 1.0, 0.9), 1.0, 0);
    assert_int_equal((int)hg_bspline_field_randomize(a, &r1, 2.0, 1.5), -1);
    hg_bspline_field_free(a);
    hg_bspline_field_free(b);
}

static void test_warp_matches_field(void **state) {
    hg_volume *src = OK_PTR(hg_volume_new(40, 40, 40)), *dst = OK_PTR(hg_volume_new(40, 40, 40));
    for (int d = 0; d < 3; d++) { src->affine[d][3] = -19.5; dst->affine[d][3] = -19.5; }
    /* a linear image: trilinear interpolation of it is exact */
    for (int64_t k = 0; k < 40; k++)
        for (int64_t j = 0; j < 40; j++)
            for (int64_t i = 0; i < 40; i++) *hg_volume_at(src, i, j, k) = (float)(0.25 * i + 0.5 * j - 0.125 * k);
    double lo[3] = {-20, -20, -20}, hi[3] = {20, 20, 20};
    hg_bspline_field *f = OK_PTR(hg_bspline_field_new(lo, hi, 10.0));
    hg_rng r; hg_rng_seed(&r, 9);
    hg_bspline_field_randomize(f, &r, 2.0, 0.4);
    OK_INT(hg_volume_warp(src, dst, f, -100));
    int checked = 0;
    for (int64_t k = 0; k < 40; k += 3)
        for (int64_t j = 0; j < 40; j += 3)
            for (int64_t i = 0; i < 40; i += 3) {
                double x[3] = {i - 19.5, j - 19.5, k - 19.5}, u[3];
                hg_bspline_field_eval(f, x, u, NULL);
                double s[3] = {i + u[0], j + u[1], k + u[2]};
                float got = *hg_volume_at(dst, i, j, k);
                if (s[0] < 0 || s[1] < 0 || s[2] < 0 || s[0] > 39 || s[1] > 39 || s[2] > 39) {
                    assert_true(got == -100.0f);
                } else {
                    assert_near(got, 0.25 * s[0] + 0.5 * s[1] - 0.125 * s[2], 2e-5);
                    checked++;
                }
            }
    assert_true(checked > 1000);
    hg_bspline_field_free(f);
    hg_volume_free(src);
    hg_volume_free(dst);
}

/* An image feature at q ends up at phi^-1(q), where the points go. */
static void test_image_and_points_stay_consistent(void **state) {
    hg_volume *src = OK_PTR(hg_volume_new(48, 48, 48)), *dst = OK_PTR(hg_volume_new(48, 48, 48));
    for (int d = 0; d < 3; d++) { src->affine[d][3] = -23.5; dst->affine[d][3] = -23.5; }
    const double q[3] = {3.2, -4.1, 2.7};
    for (int64_t k = 0; k < 48; k++)
        for (int64_t j = 0; j < 48; j++)
            for (int64_t i = 0; i < 48; i++) {
                double d2 = pow(i - 23.5 - q[0], 2) + pow(j - 23.5 - q[1], 2) + pow(k - 23.5 - q[2], 2);
                *hg_volume_at(src, i, j, k) = (float)exp(-d2 / (2 * 1.5 * 1.5));
            }
    hg_rng r; hg_rng_seed(&r, 21);
    double moved[3];
    hg_bspline_field *f = OK_PTR(hg_deform_image_and_points(src, dst, 1, q, moved, &r, 12.0, 4.0, 0.4, 0.0));
    double shift = sqrt(pow(moved[0] - q[0], 2) + pow(moved[1] - q[1], 2) + pow(moved[2] - q[2], 2));
    double sw = 0, c[3] = {0, 0, 0};
    for (int64_t k = 0; k < 48; k++)
        for (int64_t j = 0; j < 48; j++)
            for (int64_t i = 0; i < 48; i++) {
                double w = *hg_volume_at(dst, i, j, k);
                sw += w;
                c[0] += w * (i - 23.5); c[1] += w * (j - 23.5); c[2] += w * (k - 23.5);
            }
    double err = sqrt(pow(c[0] / sw - moved[0], 2) + pow(c[1] / sw - moved[1], 2) + pow(c[2] / sw - moved[2], 2));
    print_message("blob moved %.2f mm; its centroid is %.3f mm from phi^-1(q)\n", shift, err);
    /* the blob itself is warped (its centroid moves to second order in the field's
     * curvature), so not exact; but phi(q), the wrong direction, is 2 x shift away */
    assert_true(shift > 1.0);
    assert_true(err < 0.3 && err < shift / 4);
    hg_bspline_field_free(f);
    assert_null(hg_deform_image_and_points(src, dst, 1, q, moved, &r, 0.0, 4.0, 0.4, 0.0));
    hg_volume_free(src);
    hg_volume_free(dst);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_partition_of_unity),
        cmocka_unit_test(test_jacobian_and_lipschitz),
        cmocka_unit_test(test_inverse_is_accurate),
        cmocka_unit_test(test_random_field_deterministic),
        cmocka_unit_test(test_warp_matches_field),
        cmocka_unit_test(test_image_and_points_stay_consistent),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
