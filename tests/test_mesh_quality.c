/* Element quality against hand-worked values and against VTK 9.1's vtkMeshQuality
 * (fixtures from tests/fixtures/mesh_quality_vtk.py). */
#include "testutil.h"
#include "test_mesh_util.h"
#include "mesh/quality.h"

static const double cube[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                  {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};

static void copy_cube(double p[8][3]) { memcpy(p, cube, sizeof cube); }

static void test_unit_cube(void **state) {
    assert_near(hg_mesh_hex_scaled_jacobian(cube), 1.0, 1e-15);
    assert_near(hg_mesh_hex_skew(cube), 0.0, 1e-15);
    /* A box of any size and a rotation keep both values. */
    double p[8][3];
    double c = cos(0.7), s = sin(0.7);
    for (int k = 0; k < 8; k++) {
        double x = 3 * cube[k][0], y = 0.5 * cube[k][1], z = 7 * cube[k][2];
        p[k][0] = c * x - s * y + 10, p[k][1] = s * x + c * y - 4, p[k][2] = z;
    }
    assert_near(hg_mesh_hex_scaled_jacobian((const double(*)[3])p), 1.0, 1e-14);
    assert_near(hg_mesh_hex_skew((const double(*)[3])p), 0.0, 1e-14);
}

static void test_sheared_hex(void **state) {
    /* Top face moved by 0.5 in x: the vertical edges become (0.5, 0, 1); at each corner
     * a.(b x c) = 1 with |b| or |c| = sqrt(1.25), so the scaled Jacobian is 1/sqrt(1.25);
     * the axes X1 = (4,0,0), X3 = (2,0,4) give skew |X1^.X3^| = 2/sqrt(20) = 1/sqrt(5). */
    double p[8][3];
    copy_cube(p);
    for (int k = 4; k < 8; k++) p[k][0] += 0.5;
    assert_near(hg_mesh_hex_scaled_jacobian((const double(*)[3])p), 1 / sqrt(1.25), 1e-14);
    assert_near(hg_mesh_hex_skew((const double(*)[3])p), 1 / sqrt(5.0), 1e-14);
}

static void test_twisted_hex(void **state) {
    /* Top face rotated by t about the centre line: the corner edges stay unit and the axes
     * stay orthogonal (skew 0); corner 0: a = (1,0,0), b = (0,1,0), vertical edge
     * (0.5 + (c x - s y) - 0, ...) with x = y = -0.5 -> its direction gives the minimum. */
    double t = M_PI / 6, c = cos(t), s = sin(t);
    double p[8][3];
    copy_cube(p);
    for (int k = 4; k < 8; k++) {
        double x = p[k][0] - 0.5, y = p[k][1] - 0.5;
        p[k][0] = 0.5 + c * x - s * y, p[k][1] = 0.5 + s * x + c * y;
    }
    /* Corner 0: edges (1,0,0), (0,1,0), d = P4 - P0 = (0.5 + (-c + s)/2, 0.5 + (-s - c)/2, 1):
     * a.(b x d) = d_z = 1, so SJ0 = 1/|d|; by symmetry every bottom corner gives the same
     * and the top corners too; the centre is 1 (axes orthogonal). */
    double dx = 0.5 + (-c + s) / 2, dy = 0.5 + (-s - c) / 2;
    double expect = 1 / sqrt(dx * dx + dy * dy + 1);
    assert_near(hg_mesh_hex_scaled_jacobian((const double(*)[3])p), expect, 1e-14);
    assert_near(hg_mesh_hex_skew((const double(*)[3])p), 0.0, 1e-14);
}

static void test_inverted_hex(void **state) {
    /* Mirror image (z -> -z): every corner has a.(b x c) = -1: scaled Jacobian -1. */
    double p[8][3];
    copy_cube(p);
    for (int k = 0; k < 8; k++) p[k][2] = -p[k][2];
    assert_near(hg_mesh_hex_scaled_jacobian((const double(*)[3])p), -1.0, 1e-15);
    /* Node 6 pushed inside past the diagonal: corner 6 folds, negative. */
    copy_cube(p);
    p[6][0] = p[6][1] = 0.3, p[6][2] = 0.2;
    assert_true(hg_mesh_hex_scaled_jacobian((const double(*)[3])p) < 0);
    /* Collapsed edge: Verdict returns its VERDICT_DBL_MAX (1e30), as VTK shows. */
    copy_cube(p);
    memcpy(p[1], p[0], sizeof p[0]);
    assert_near(hg_mesh_hex_scaled_jacobian((const double(*)[3])p), 1e30, 0);
}

static void test_tet_regular_and_inverted(void **state) {
    double t[4][3] = {{0, 0, 0}, {1, 0, 0}, {0.5, sqrt(3) / 2, 0}, {0.5, sqrt(3) / 6, sqrt(2.0 / 3.0)}};
    assert_near(hg_mesh_tet_scaled_jacobian((const double(*)[3])t), 1.0, 1e-14);
    double u[4][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    /* Right-corner tet: jac = 1, corner 0 product 1, corners 1..3: 1*sqrt2*sqrt2 = 2 -> sqrt2/2. */
    assert_near(hg_mesh_tet_scaled_jacobian((const double(*)[3])u), sqrt(2.0) / 2, 1e-14);
    double tmp[3];
    memcpy(tmp, u[1], sizeof tmp), memcpy(u[1], u[2], sizeof tmp), memcpy(u[2], tmp, sizeof tmp);
    assert_near(hg_mesh_tet_scaled_jacobian((const double(*)[3])u), -sqrt(2.0) / 2, 1e-14);
}

static void test_against_vtk(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("q", 1 << 20));
    hg_tensor *hp = load_npy(a, "tests/fixtures/mesh/quality_hex_points.npy", HG_F64);
    hg_tensor *sj = load_npy(a, "tests/fixtures/mesh/quality_hex_sj.npy", HG_F64);
    hg_tensor *sk = load_npy(a, "tests/fixtures/mesh/quality_hex_skew.npy", HG_F64);
    hg_tensor *tp = load_npy(a, "tests/fixtures/mesh/quality_tet_points.npy", HG_F64);
    hg_tensor *tj = load_npy(a, "tests/fixtures/mesh/quality_tet_sj.npy", HG_F64);
    int64_t nh = hp->shape[0], nt = tp->shape[0];
    assert_true(nh >= 20 && nt >= 10);
    const double *P = hp->data;
    int n_neg = 0;
    for (int64_t e = 0; e < nh; e++) {
        const double(*p)[3] = (const double(*)[3])(P + 24 * e);
        double want = ((const double *)sj->data)[e];
        n_neg += want < 0;
        double got = hg_mesh_hex_scaled_jacobian(p);
        if (fabs(got - want) > 1e-12 * fmax(1, fabs(want))) fail_msg("hex %lld scaled Jacobian %.15g, VTK %.15g", (long long)e, got, want);
        got = hg_mesh_hex_skew(p);
        want = ((const double *)sk->data)[e];
        if (fabs(got - want) > 1e-12 * fmax(1, fabs(want))) fail_msg("hex %lld skew %.15g, VTK %.15g", (long long)e, got, want);
    }
    assert_true(n_neg >= 3); /* the fixture covers inverted elements */
    assert_near(((const double *)sj->data)[nh - 2], 1e30, 0); /* and degenerate ones */
    for (int64_t e = 0; e < nt; e++) {
        double got = hg_mesh_tet_scaled_jacobian((const double(*)[3])((const double *)tp->data + 12 * e));
        double want = ((const double *)tj->data)[e];
        if (fabs(got - want) > 1e-12 * fmax(1, fabs(want))) fail_msg("tet %lld scaled Jacobian %.15g, VTK %.15g", (long long)e, got, want);
    }
    hg_arena_free(a);
}

static void test_mesh_arrays_and_summaries(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(3, 2, 1, (const double[3]){3, 2, 1}, NULL));
    /* Shear the top layer of nodes of the last column: elements 2 and 5 change. */
    for (int64_t v = 0; v < m->n_nodes; v++)
        if (m->nodes[3 * v + 2] == 1 && m->nodes[3 * v] == 3) m->nodes[3 * v] += 0.5;
    int64_t right[] = {2, 5}, left[] = {0, 1, 3, 4};
    OK_INT(hg_mesh_add_elset(m, "right", right, 2));
    OK_INT(hg_mesh_add_elset(m, "left", left, 4));
    double q[6], s[6];
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, q));
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SKEW, s));
    for (int e = 0; e < 6; e++) {
        const double(*p)[3];
        double pts[8][3];
        for (int k = 0; k < 8; k++) memcpy(pts[k], m->nodes + 3 * m->elems[8 * e + k], sizeof pts[k]);
        p = (const double(*)[3])pts;
        assert_near(q[e], hg_mesh_hex_scaled_jacobian(p), 0);
        assert_near(s[e], hg_mesh_hex_skew(p), 0);
    }
    assert_near(q[0], 1, 1e-15);
    assert_true(q[2] < 1 && q[2] > 0.5);
    hg_mesh_quality_summary rows[3];
    assert_int_equal(hg_mesh_quality_summaries(m, HG_MESH_Q_SCALED_JACOBIAN, rows), 3);
    assert_string_equal(rows[0].name, "all");
    assert_int_equal(rows[0].stats.count, 6);
    assert_string_equal(rows[1].name, "right");
    assert_near(rows[1].stats.mean, q[2], 1e-15);
    assert_near(rows[1].stats.std, 0, 1e-15);
    assert_near(rows[2].stats.min, 1, 1e-15);
    double mean = (4 + 2 * q[2]) / 6;
    double var = (4 * (1 - mean) * (1 - mean) + 2 * (q[2] - mean) * (q[2] - mean)) / 6;
    assert_near(rows[0].stats.mean, mean, 1e-15);
    assert_near(rows[0].stats.std, sqrt(var), 1e-15);
    assert_near(rows[0].stats.min, q[2], 0);
    assert_near(rows[0].stats.max, 1, 1e-15);
    assert_int_equal(rows[0].stats.n_negative, 0);
    /* Push the outer corner node of element 0 through the element: it folds and is counted
     * as inverted (that node belongs to element 0 only). */
    for (int d = 0; d < 3; d++) m->nodes[3 * m->elems[0] + d] = 0.9;
    assert_int_equal(hg_mesh_quality_summaries(m, HG_MESH_Q_SCALED_JACOBIAN, rows), 3);
    assert_int_equal(rows[0].stats.n_negative, 1);
    assert_int_equal(rows[2].stats.n_negative, 1);
    /* The printed table holds one line per set with the inverted count. */
    FILE *f = tmpfile();
    OK_INT(hg_mesh_quality_print(f, m));
    rewind(f);
    char line[256];
    int lines = 0;
    bool saw_left = false;
    while (fgets(line, sizeof line, f)) {
        lines++;
        if (!strncmp(line, "left", 4)) {
            saw_left = true;
            assert_non_null(strstr(line, "        1\n")); /* inverted column */
        }
    }
    fclose(f);
    assert_int_equal(lines, 4);
    assert_true(saw_left);
    hg_mesh_stats st = hg_mesh_stats_of(q, NULL, 0);
    assert_int_equal(st.count, 0);
    /* Skew is not defined for tets: a clear error. */
    hg_mesh *t = OK_PTR(hg_mesh_new(4, HG_MESH_TET4, 1));
    for (int k = 0; k < 4; k++) t->elems[k] = k;
    assert_int_equal(hg_mesh_quality(t, HG_MESH_Q_SKEW, q), -1);
    assert_error_has("skew", "hex");
    hg_mesh_free(t);
    hg_mesh_free(m);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_unit_cube),
        cmocka_unit_test(test_sheared_hex),
        cmocka_unit_test(test_twisted_hex),
        cmocka_unit_test(test_inverted_hex),
        cmocka_unit_test(test_tet_regular_and_inverted),
        cmocka_unit_test(test_against_vtk),
        cmocka_unit_test(test_mesh_arrays_and_summaries),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
