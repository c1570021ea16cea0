/* tensor/geom3.h: cross product, 3x3 determinant, adjugate, cofactor matrix and inverse on
 * matrices with known answers and on random ones (products with the matrix give det I / I). */
#include "testutil.h"
#include "tensor/geom3.h"

static void matmul3(const double *a, const double *b, double *c) {
    for (int r = 0; r < 3; r++)
        for (int k = 0; k < 3; k++) c[3 * r + k] = a[3 * r] * b[k] + a[3 * r + 1] * b[3 + k] + a[3 * r + 2] * b[6 + k];
}

static void test_cross(void **state) {
    const double x[3] = {1, 0, 0}, y[3] = {0, 1, 0};
    double z[3];
    hg_cross3(x, y, z);
    assert_true(z[0] == 0 && z[1] == 0 && z[2] == 1);
    hg_cross3(y, x, z);
    assert_true(z[0] == 0 && z[1] == 0 && z[2] == -1);
    const double a[3] = {1.5, -2, 0.25}, b[3] = {0.5, 3, -4};
    double c[3], c_alias[3] = {a[0], a[1], a[2]};
    hg_cross3(a, b, c);
    assert_near(c[0], -2 * -4 - 0.25 * 3, 1e-15);
    assert_near(c[1], 0.25 * 0.5 - 1.5 * -4, 1e-15);
    assert_near(c[2], 1.5 * 3 - -2 * 0.5, 1e-15);
    assert_near(c[0] * a[0] + c[1] * a[1] + c[2] * a[2], 0, 1e-14);
    assert_near(c[0] * b[0] + c[1] * b[1] + c[2] * b[2], 0, 1e-14);
    hg_cross3(c_alias, b, c_alias); /* the output may be an input */
    assert_memory_equal(c_alias, c, sizeof c);
}

static void test_det_adj_inv_known(void **state) {
    const double m[9] = {2, 0, 1, 1, 3, 0, 0, 1, 4};   /* det = 2 (12 - 0) - 0 + 1 (1 - 0) = 25 */
    assert_true(hg_det3(m) == 25);
    const double adj_expected[9] = {12, 1, -3, -4, 8, 1, 1, -2, 6};
    double adj[9], cof[9], inv[9];
    hg_adj3(m, adj);
    assert_memory_equal(adj, adj_expected, sizeof adj);
    hg_cofactor3(m, cof);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) assert_true(cof[3 * r + c] == adj[3 * c + r]);
    hg_inv3(m, 25, inv);
    for (int k = 0; k < 9; k++) assert_true(inv[k] == adj_expected[k] / 25);
    /* a row swap flips the sign of the determinant */
    const double swapped[9] = {1, 3, 0, 2, 0, 1, 0, 1, 4};
    assert_true(hg_det3(swapped) == -25);
}

static void test_random_inverse(void **state) {
    hg_rng r;
    hg_rng_seed(&r, 7);
    for (int t = 0; t < 100; t++) {
        double m[9], adj[9], inv[9], p[9];
        for (int k = 0; k < 9; k++) m[k] = 2 * hg_rng_uniform(&r) - 1 + (k % 4 == 0 ? 2 : 0);
        double det = hg_det3(m);
        assert_true(fabs(det) > 1e-3);
        hg_adj3(m, adj);
        matmul3(m, adj, p);
        for (int k = 0; k < 9; k++) assert_near(p[k], k % 4 == 0 ? det : 0, 1e-12 * (1 + fabs(det)));
        hg_inv3(m, det, inv);
        matmul3(inv, m, p);
        for (int k = 0; k < 9; k++) assert_near(p[k], k % 4 == 0 ? 1 : 0, 1e-12);
    }
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_cross),
        cmocka_unit_test(test_det_adj_inv_known),
        cmocka_unit_test(test_random_inverse),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
