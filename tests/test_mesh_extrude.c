/* Structured hex blocks (mesh/extrude.h): node/element layout, orientation, face ids,
 * surfaces and node sets, grid normals, bad input. */
#include "testutil.h"
#include "mesh/extrude.h"
#include "mesh/quality.h"

/* C3D8 faces, 0-based node positions within the element (mesh.h). */
static const int FACE_NODES[6][4] = {{0, 1, 2, 3}, {4, 7, 6, 5}, {0, 4, 5, 1},
                                     {1, 5, 6, 2}, {2, 6, 7, 3}, {3, 7, 4, 0}};

/* A flat nu x nv grid in the plane z = 0, spacing hx, hy. */
static double *flat_grid(int nu, int nv, double hx, double hy) {
    double *p = malloc((size_t)nu * nv * 3 * sizeof *p);
    for (int j = 0; j < nv; j++)
        for (int i = 0; i < nu; i++) {
            double *q = p + 3 * (j * nu + i);
            q[0] = i * hx; q[1] = j * hy; q[2] = 0;
        }
    return p;
}
static double *const_dir(int n, double x, double y, double z) {
    double *d = malloc((size_t)n * 3 * sizeof *d);
    for (int k = 0; k < n; k++) { d[3 * k] = x; d[3 * k + 1] = y; d[3 * k + 2] = z; }
    return d;
}

static double elem_sj(const hg_mesh *m, int64_t e) {
    double p[8][3];
    for (int a = 0; a < 8; a++) memcpy(p[a], m->nodes + 3 * m->elems[8 * e + a], sizeof p[a]);
    return hg_mesh_hex_scaled_jacobian(p);
}

static void test_flat_block_layout_and_orientation(void **state) {
    int nu = 4, nv = 3, L = 2;
    double *base = flat_grid(nu, nv, 1.0, 2.0), *dir = const_dir(nu * nv, 0, 0, 3.0);
    hg_mesh *m = OK_PTR(hg_mesh_extrude_grid(nu, nv, false, L, base, dir, NULL));
    assert_int_equal(m->n_nodes, nu * nv * (L + 1));
    assert_int_equal(m->n_elems, (nu - 1) * (nv - 1) * L);
    hg_mesh_block b = {.nu = nu, .nv = nv, .layers = L};
    /* node (i, j, l) = base + l/L dir */
    for (int l = 0; l <= L; l++)
        for (int j = 0; j < nv; j++)
            for (int i = 0; i < nu; i++) {
                const double *x = m->nodes + 3 * hg_mesh_block_node(&b, i, j, l);
                assert_near(x[0], i * 1.0, 1e-15);
                assert_near(x[1], j * 2.0, 1e-15);
                assert_near(x[2], l * 1.5, 1e-15);
            }
    /* every hex is a box: scaled Jacobian exactly 1 (positive orientation) */
    for (int64_t e = 0; e < m->n_elems; e++) assert_near(elem_sj(m, e), 1.0, 1e-12);
    /* cell (1, 1, 1): corners in VTK order */
    const int64_t *e = m->elems + 8 * hg_mesh_block_elem(&b, 1, 1, 1);
    assert_int_equal(e[0], hg_mesh_block_node(&b, 1, 1, 1));
    assert_int_equal(e[1], hg_mesh_block_node(&b, 2, 1, 1));
    assert_int_equal(e[2], hg_mesh_block_node(&b, 2, 2, 1));
    assert_int_equal(e[3], hg_mesh_block_node(&b, 1, 2, 1));
    assert_int_equal(e[6], hg_mesh_block_node(&b, 2, 2, 2));
    const hg_mesh_surface *s = OK_PTR(hg_mesh_find_surface(m, "base"));
    assert_int_equal(s->n, (nu - 1) * (nv - 1));
    for (int64_t k = 0; k < s->n; k++) assert_int_equal(s->face[k], 1);
    assert_non_null(hg_mesh_find_elset(m, "block"));
    hg_mesh_free(m);
    free(base);
    free(dir);
}

/* Every node of the faces on `side` satisfies pred (checked through the face table). */
static void check_side(const hg_mesh *m, const hg_mesh_block *b, hg_mesh_block_side side, int axis, double value,
                       int64_t expect_n) {
    int64_t n = hg_mesh_block_side_faces(b, side, NULL, NULL);
    assert_int_equal(n, expect_n);
    int64_t *el = malloc((size_t)(n ? n : 1) * sizeof *el);
    int8_t *fa = malloc((size_t)(n ? n : 1));
    hg_mesh_block_side_faces(b, side, el, fa);
    for (int64_t k = 0; k < n; k++) {
        assert_true(fa[k] >= 1 && fa[k] <= 6);
        for (int c = 0; c < 4; c++) {
            const double *x = m->nodes + 3 * m->elems[8 * el[k] + FACE_NODES[fa[k] - 1][c]];
            if (fabs(x[axis] - value) > 1e-12)
                fail_msg("side %d face %lld (id %d): node coordinate %d = %g, expected %g", (int)side,
                         (long long)k, fa[k], axis, x[axis], value);
        }
    }
    free(el);
    free(fa);
}

static void test_side_faces_both_orientations(void **state) {
    int nu = 5, nv = 4, L = 2;
    for (int flip = 0; flip < 2; flip++) {
        double *base = flat_grid(nu, nv, 1.0, 1.0);
        /* against dP/du x dP/dv = +z: the block must walk its quads the other way round */
        double *dir = const_dir(nu * nv, 0, 0, flip ? -2.0 : 2.0);
        hg_mesh_block b = {.nu = nu, .nv = nv, .layers = L};
        hg_mesh *m = OK_PTR(hg_mesh_new(hg_mesh_block_n_nodes(&b), HG_MESH_HEX8, hg_mesh_block_n_elems(&b)));
        OK_INT(hg_mesh_block_extrude(m, &b, base, dir, NULL));
        assert_int_equal(b.flipped, flip);
        for (int64_t e = 0; e < m->n_elems; e++) assert_near(elem_sj(m, e), 1.0, 1e-12);
        check_side(m, &b, HG_MESH_SIDE_BASE, 2, 0.0, (nu - 1) * (nv - 1));
        check_side(m, &b, HG_MESH_SIDE_TOP, 2, flip ? -2.0 : 2.0, (nu - 1) * (nv - 1));
        check_side(m, &b, HG_MESH_SIDE_U0, 0, 0.0, (nv - 1) * L);
        check_side(m, &b, HG_MESH_SIDE_U1, 0, nu - 1.0, (nv - 1) * L);
        check_side(m, &b, HG_MESH_SIDE_V0, 1, 0.0, (nu - 1) * L);
        check_side(m, &b, HG_MESH_SIDE_V1, 1, nv - 1.0, (nu - 1) * L);
        /* side node sets */
        OK_INT(hg_mesh_block_add_side_nset(m, &b, HG_MESH_SIDE_V1, "v1"));
        OK_INT(hg_mesh_block_add_side_nset(m, &b, HG_MESH_SIDE_TOP, "top"));
        const hg_mesh_set *v1 = OK_PTR(hg_mesh_find_nset(m, "v1")), *top = OK_PTR(hg_mesh_find_nset(m, "top"));
        assert_int_equal(v1->n, nu * (L + 1));
        assert_int_equal(top->n, nu * nv);
        for (int64_t k = 0; k < v1->n; k++) assert_near(m->nodes[3 * v1->ids[k] + 1], nv - 1.0, 1e-12);
        for (int64_t k = 0; k < top->n; k++) assert_near(m->nodes[3 * top->ids[k] + 2], flip ? -2.0 : 2.0, 1e-12);
        OK_INT(hg_mesh_block_add_surface(m, &b, HG_MESH_SIDE_U1, "u1"));
        assert_int_equal(OK_PTR(hg_mesh_find_surface(m, "u1"))->n, (nv - 1) * L);
        hg_mesh_free(m);
        free(base);
        free(dir);
    }
}

static void test_periodic_tube(void **state) {
    /* a tube of radius 10, extruded outwards by 2 in 2 layers with graded fractions */
    int nu = 24, nv = 6, L = 2;
    double *base = malloc((size_t)nu * nv * 3 * sizeof *base), *nrm = malloc((size_t)nu * nv * 3 * sizeof *nrm);
    for (int j = 0; j < nv; j++)
        for (int i = 0; i < nu; i++) {
            double th = 2 * M_PI * i / nu, *q = base + 3 * (j * nu + i);
            q[0] = 10 * cos(th); q[1] = 10 * sin(th); q[2] = j;
        }
    OK_INT(hg_mesh_grid_normals(nu, nv, true, base, nrm));
    for (int k = 0; k < nu * nv; k++) {   /* outward radial, exactly (symmetric differences) */
        const double *q = base + 3 * k, *n = nrm + 3 * k;
        double r = hypot(q[0], q[1]);
        assert_near(n[0], q[0] / r, 1e-12);
        assert_near(n[1], q[1] / r, 1e-12);
        assert_near(n[2], 0, 1e-12);
        for (int c = 0; c < 3; c++) nrm[3 * k + c] *= 2.0;
    }
    const double frac[3] = {0, 0.3, 1};
    hg_mesh *m = OK_PTR(hg_mesh_extrude_grid(nu, nv, true, L, base, nrm, frac));
    assert_int_equal(m->n_elems, nu * (nv - 1) * L);   /* the seam closes the tube */
    hg_mesh_block b = {.nu = nu, .nv = nv, .layers = L, .periodic_u = true};
    assert_near(hypot(m->nodes[3 * hg_mesh_block_node(&b, 3, 2, 1)], m->nodes[3 * hg_mesh_block_node(&b, 3, 2, 1) + 1]),
                10.6, 1e-12);
    /* the seam cell joins i = nu-1 to i = 0 */
    const int64_t *e = m->elems + 8 * hg_mesh_block_elem(&b, nu - 1, 0, 0);
    assert_int_equal(e[0], hg_mesh_block_node(&b, nu - 1, 0, 0));
    assert_int_equal(e[1], hg_mesh_block_node(&b, 0, 0, 0));
    for (int64_t k = 0; k < m->n_elems; k++) {
        double sj = elem_sj(m, k);
        assert_true(sj > 0.95 && sj <= 1.0 + 1e-12);
    }
    assert_int_equal(hg_mesh_block_side_faces(&b, HG_MESH_SIDE_U0, NULL, NULL), 0); /* no u sides */
    hg_mesh_free(m);
    free(base);
    free(nrm);
}

static void test_bad_input(void **state) {
    double *base = flat_grid(3, 3, 1, 1), *dir = const_dir(9, 0, 0, 1);
    assert_null(hg_mesh_extrude_grid(1, 3, false, 1, base, dir, NULL));
    assert_non_null(strstr(hg_error(), "bad grid"));
    assert_null(hg_mesh_extrude_grid(3, 3, false, 0, base, dir, NULL));
    const double bad_frac[3] = {0, 0.7, 0.5};
    assert_null(hg_mesh_extrude_grid(3, 3, false, 2, base, dir, bad_frac));
    assert_non_null(strstr(hg_error(), "fractions"));
    base[4] = NAN;
    assert_null(hg_mesh_extrude_grid(3, 3, false, 1, base, dir, NULL));
    assert_non_null(strstr(hg_error(), "non-finite"));
    base[4] = 1;
    /* a block that does not fit its mesh */
    hg_mesh *m = OK_PTR(hg_mesh_new(10, HG_MESH_HEX8, 4));
    hg_mesh_block b = {.nu = 3, .nv = 3, .layers = 1};
    assert_int_equal(hg_mesh_block_extrude(m, &b, base, dir, NULL), -1);
    assert_non_null(strstr(hg_error(), "does not fit"));
    hg_mesh_free(m);
    /* coincident points: no normal */
    double same[12] = {0};
    double n[12];
    assert_int_equal(hg_mesh_grid_normals(2, 2, false, same, n), -1);
    free(base);
    free(dir);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_flat_block_layout_and_orientation),
        cmocka_unit_test(test_side_faces_both_orientations),
        cmocka_unit_test(test_periodic_tube),
        cmocka_unit_test(test_bad_input),
    };
    return cmocka_run_group_tests_name("mesh_extrude", tests, NULL, NULL);
}
