/* Mesh conveniences for model authors (mesh/model.h): the structured box, its boundary faces as
 * an index array, nodes <-> tensors, the tets of a solid mesh. */
#include "testutil.h"
#include "test_mesh_util.h"
#include "mesh/model.h"
#include "mesh/quality.h"
#include "mesh/topology.h"

static double tet_volume(const double *X, const int64_t *t) {
    const double *a = X + 3 * t[0], *b = X + 3 * t[1], *c = X + 3 * t[2], *d = X + 3 * t[3];
    double u[3], v[3], w[3];
    for (int i = 0; i < 3; i++) { u[i] = b[i] - a[i]; v[i] = c[i] - a[i]; w[i] = d[i] - a[i]; }
    return (u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0]) +
            u[2] * (v[0] * w[1] - v[1] * w[0])) / 6;
}

static void test_box(void **state) {
    const double size[3] = {2, 3, 4}, origin[3] = {-1, 0, 5};
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 3, 4, size, origin));
    assert_int_equal(m->type, HG_MESH_HEX8);
    assert_int_equal(m->n_nodes, 3 * 4 * 5);
    assert_int_equal(m->n_elems, 24);
    /* node (i, j, k) = i + 3 (j + 4 k) sits at origin + (i, j, k) (unit cells here) */
    const double *p = m->nodes + 3 * (1 + 3 * (2 + 4 * 3));
    assert_near(p[0], 0, 1e-15);
    assert_near(p[1], 2, 1e-15);
    assert_near(p[2], 8, 1e-15);
    double lo[3], hi[3];
    OK_INT(hg_mesh_bbox(m, lo, hi));
    for (int a = 0; a < 3; a++) {
        assert_near(lo[a], origin[a], 1e-15);
        assert_near(hi[a], origin[a] + size[a], 1e-15);
    }
    /* every cell a positive unit cube: scaled Jacobian exactly 1 */
    double q[24];
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, q));
    for (int e = 0; e < 24; e++) assert_near(q[e], 1, 1e-12);
    /* its boundary as the surface "boundary": 2 (2*3 + 3*4 + 4*2) faces */
    const hg_mesh_surface *s = hg_mesh_find_surface(m, "boundary");
    assert_non_null(s);
    assert_int_equal(s->n, 2 * (6 + 12 + 8));
    hg_mesh_free(m);
    /* anisotropic cells, default origin */
    m = OK_PTR(hg_mesh_box(4, 1, 2, (const double[]){1, 1, 1}, NULL));
    p = m->nodes + 3 * (m->n_nodes - 1);
    assert_near(p[0], 1, 1e-15);
    assert_near(p[1], 1, 1e-15);
    assert_near(p[2], 1, 1e-15);
    assert_near(m->nodes[3], 0.25, 1e-15);
    hg_mesh_free(m);
}

static void test_box_bad_input(void **state) {
    assert_null(hg_mesh_box(0, 1, 1, (const double[]){1, 1, 1}, NULL));
    assert_error_has("0 x 1 x 1 cells", NULL);
    assert_null(hg_mesh_box(1, 1, 1, (const double[]){1, -1, 1}, NULL));
    assert_error_has("size must be positive", NULL);
    assert_null(hg_mesh_box(1, 1, 1, (const double[]){1, NAN, 1}, NULL));
    assert_error_has("size must be positive", NULL);
    assert_null(hg_mesh_box(1, 1, 1, (const double[]){1, 1, 1}, (const double[]){0, INFINITY, 0}));
    assert_error_has("origin", NULL);
    assert_null(hg_mesh_box(100000, 1, 1, (const double[]){1, 1, 1}, NULL));
    assert_error_has("too many", NULL);
}

static void test_boundary_faces(void **state) {
    hg_arena *a = hg_arena_new("test", 1 << 24);
    const double size[3] = {2, 2, 2};
    hg_mesh *m = OK_PTR(hg_mesh_box(3, 2, 2, size, NULL));
    int64_t nf;
    int k;
    int64_t *f = OK_PTR(hg_mesh_boundary_faces(a, m, &nf, &k));
    assert_int_equal(k, 4);
    assert_int_equal(nf, 2 * (3 * 2 + 2 * 2 + 2 * 3));
    double area = 0;
    for (int64_t i = 0; i < nf; i++) {
        /* each face lies on one side of the box, and its normal (right-hand rule over
         * 0-1-2) points away from the centre (1, 1, 1) */
        const double *p0 = m->nodes + 3 * f[4 * i], *p1 = m->nodes + 3 * f[4 * i + 1],
                     *p2 = m->nodes + 3 * f[4 * i + 2];
        double u[3], v[3], n[3], cen[3] = {0, 0, 0};
        for (int d = 0; d < 3; d++) { u[d] = p1[d] - p0[d]; v[d] = p2[d] - p0[d]; }
        n[0] = u[1] * v[2] - u[2] * v[1]; n[1] = u[2] * v[0] - u[0] * v[2]; n[2] = u[0] * v[1] - u[1] * v[0];
        for (int j = 0; j < 4; j++)
            for (int d = 0; d < 3; d++) cen[d] += m->nodes[3 * f[4 * i + j] + d] / 4;
        int on_side = 0;
        for (int d = 0; d < 3; d++) on_side += fabs(cen[d]) < 1e-12 || fabs(cen[d] - 2) < 1e-12;
        assert_int_equal(on_side, 1);
        double out = 0;
        for (int d = 0; d < 3; d++) out += n[d] * (cen[d] - 1);
        assert_true(out > 0);
        area += sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    }
    assert_near(area, 6 * 4, 1e-12); /* the cells are parallelograms: |n| is the face area */
    /* a tet mesh: triangles, 2 per quad of the box's surface */
    hg_mesh *t = OK_PTR(hg_mesh_tetrahedralize(m));
    f = OK_PTR(hg_mesh_boundary_faces(a, t, &nf, &k));
    assert_int_equal(k, 3);
    assert_int_equal(nf, 2 * 2 * (3 * 2 + 2 * 2 + 2 * 3));
    /* a surface mesh has no boundary faces */
    hg_mesh *q = OK_PTR(hg_mesh_new(4, HG_MESH_QUAD4, 1));
    assert_null(hg_mesh_boundary_faces(a, q, &nf, &k));
    assert_error_has("hex8 or tet4", NULL);
    hg_mesh_free(q);
    hg_mesh_free(t);
    hg_mesh_free(m);
    hg_arena_free(a);
}

static void test_nodes_tensor(void **state) {
    hg_arena *a = hg_arena_new("test", 1 << 24);
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 1, 1, (const double[]){0.3, 0.7, 1.1}, (const double[]){1, 2, 3}));
    for (int dt = HG_F32; dt <= HG_F64; dt++) {
        hg_tensor *x = OK_PTR(hg_mesh_nodes_to_tensor(a, m, (hg_dtype)dt));
        assert_int_equal(x->ndim, 2);
        assert_int_equal(x->shape[0], m->n_nodes);
        assert_int_equal(x->shape[1], 3);
        assert_int_equal(x->dtype, dt);
        assert_false(x->requires_grad);
        for (int64_t i = 0; i < x->numel; i++)
            assert_near(hg_tensor_get(x, i), m->nodes[i], dt == HG_F64 ? 0 : 1e-6 * fabs(m->nodes[i]));
    }
    /* back: the mesh takes the tensor's values */
    hg_tensor *y = OK_PTR(hg_mesh_nodes_to_tensor(a, m, HG_F64));
    for (int64_t i = 0; i < y->numel; i++) hg_tensor_set(y, i, 0.5 * (double)i - 3);
    OK_INT(hg_mesh_nodes_from_tensor(m, y));
    for (int64_t i = 0; i < y->numel; i++) assert_near(m->nodes[i], 0.5 * (double)i - 3, 0);
    /* wrong shape and non-finite values are refused, the mesh unchanged */
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(m->n_nodes, 2)));
    assert_int_equal(hg_mesh_nodes_from_tensor(m, bad), -1);
    assert_error_has("(12, 2)", NULL);
    hg_tensor_set(y, 7, NAN);
    hg_tensor_set(y, 0, 99);
    assert_int_equal(hg_mesh_nodes_from_tensor(m, y), -1);
    assert_error_has("node 2 is not finite", NULL);
    assert_near(m->nodes[0], -3, 0);
    hg_mesh_free(m);
    hg_arena_free(a);
}

static void test_tets(void **state) {
    hg_arena *a = hg_arena_new("test", 1 << 24);
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 2, 1, (const double[]){1, 2, 0.5}, NULL));
    int64_t nt;
    int64_t *t = OK_PTR(hg_mesh_tets(a, m, &nt));
    assert_int_equal(nt, 6 * m->n_elems);
    double vol = 0;
    for (int64_t i = 0; i < nt; i++) {
        double v = tet_volume(m->nodes, t + 4 * i);
        assert_true(v > 0);
        vol += v;
    }
    assert_near(vol, 1.0, 1e-12); /* the tets fill the box */
    /* the same split as hg_mesh_hex_to_tets */
    int64_t n2;
    int64_t *t2 = OK_PTR(hg_mesh_hex_to_tets(m, &n2));
    assert_int_equal(n2, nt);
    assert_memory_equal(t, t2, (size_t)nt * 4 * sizeof *t);
    free(t2);
    /* a tet mesh gives its elements */
    hg_mesh *tm = OK_PTR(hg_mesh_tetrahedralize(m));
    int64_t *t3 = OK_PTR(hg_mesh_tets(a, tm, &n2));
    assert_int_equal(n2, tm->n_elems);
    assert_memory_equal(t3, tm->elems, (size_t)n2 * 4 * sizeof *t3);
    hg_mesh *q = OK_PTR(hg_mesh_new(4, HG_MESH_QUAD4, 1));
    assert_null(hg_mesh_tets(a, q, &n2));
    assert_error_has("hex8 or tet4", NULL);
    hg_mesh_free(q);
    hg_mesh_free(tm);
    hg_mesh_free(m);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_box),
        cmocka_unit_test(test_box_bad_input),
        cmocka_unit_test(test_boundary_faces),
        cmocka_unit_test(test_nodes_tensor),
        cmocka_unit_test(test_tets),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
