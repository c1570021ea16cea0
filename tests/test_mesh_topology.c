/* Mesh container and topology: sets, edges, hex -> tets, faces and boundaries, extracted
 * surfaces with their node maps, node sets, sub-meshes. */
#include "testutil.h"
#include "test_mesh_util.h"
#include "mesh/quality.h"
#include "mesh/topology.h"

static void test_new_clone_sets(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 1, 1, (const double[3]){2, 1, 1}, NULL));
    assert_int_equal(m->n_nodes, 12);
    assert_int_equal(m->n_elems, 2);
    int64_t ids[] = {1};
    OK_INT(hg_mesh_add_elset(m, "Leaflet1", ids, 1));
    int64_t nodes[] = {0, 11};
    OK_INT(hg_mesh_add_nset(m, "ring", nodes, 2));
    int64_t el[] = {0, 1};
    int8_t fc[] = {1, 2};
    OK_INT(hg_mesh_add_surface(m, "leaflet1_base", el, fc, 2));
    /* Names are case-insensitive, as in Abaqus. */
    assert_non_null(hg_mesh_find_elset(m, "LEAFLET1"));
    assert_null(hg_mesh_find_elset(m, "ring"));
    assert_non_null(hg_mesh_find_nset(m, "ring"));
    assert_non_null(hg_mesh_find_surface(m, "LEAFLET1_BASE"));
    /* Out of range ids and bad faces are refused. */
    int64_t bad[] = {2};
    assert_int_equal(hg_mesh_add_elset(m, "x", bad, 1), -1);
    assert_error_has("out of range", NULL);
    int8_t badf[] = {7};
    assert_int_equal(hg_mesh_add_surface(m, "y", el, badf, 1), -1);
    assert_error_has("face 7", NULL);
    hg_mesh *c = OK_PTR(hg_mesh_clone(m));
    assert_int_equal(c->n_elsets, 1);
    assert_int_equal(c->nsets[0].ids[1], 11);
    assert_int_equal(c->surfaces[0].face[1], 2);
    assert_memory_equal(c->nodes, m->nodes, 12 * 3 * sizeof(double));
    assert_memory_equal(c->elems, m->elems, 16 * sizeof(int64_t));
    double lo[3], hi[3];
    OK_INT(hg_mesh_bbox(c, lo, hi));
    assert_near(hi[0], 2, 0);
    assert_near(lo[2], 0, 0);
    hg_mesh_free(c);
    hg_mesh_free(m);
    assert_null(hg_mesh_new(-1, HG_MESH_HEX8, 0));
    assert_null(hg_mesh_new(3, HG_MESH_POINTS, 1));
}

static void test_edges(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 1, 1, (const double[3]){2, 1, 1}, NULL));
    int64_t ne;
    int64_t *e = OK_PTR(hg_mesh_edges(m, &ne));
    /* 2 cubes sharing a face: 12 + 12 - 4 shared edges = 20. */
    assert_int_equal(ne, 20);
    for (int64_t i = 0; i < ne; i++) {
        assert_true(e[2 * i] < e[2 * i + 1]);
        if (i) assert_true(e[2 * i - 2] < e[2 * i] || (e[2 * i - 2] == e[2 * i] && e[2 * i - 1] < e[2 * i + 1]));
        /* Every edge is an axis-aligned unit segment (no face diagonals). */
        double d = 0;
        for (int k = 0; k < 3; k++) {
            double x = m->nodes[3 * e[2 * i] + k] - m->nodes[3 * e[2 * i + 1] + k];
            d += x * x;
        }
        assert_near(d, 1, 0);
    }
    free(e);
    hg_mesh *t = OK_PTR(hg_mesh_tetrahedralize(m));
    e = OK_PTR(hg_mesh_edges(t, &ne));
    /* Per cube: 12 edges + 6 face diagonals + 1 body diagonal; shared face: 4 edges + 1 diagonal. */
    assert_int_equal(ne, 2 * 19 - 5);
    free(e);
    hg_mesh_free(t);
    hg_mesh_free(m);
}

static void test_hex_to_tets(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 2, 1, (const double[3]){2, 2, 1}, NULL));
    int64_t set[] = {1, 3};
    OK_INT(hg_mesh_add_elset(m, "odd", set, 2));
    int64_t nt;
    int64_t *t = OK_PTR(hg_mesh_hex_to_tets(m, &nt));
    assert_int_equal(nt, 24);
    /* The 6 tets of a cube are positive, share the diagonal 0-6 and fill its volume. */
    for (int64_t h = 0; h < 4; h++) {
        double vol = 0;
        for (int k = 0; k < 6; k++) {
            const int64_t *c = t + (6 * h + k) * 4;
            assert_int_equal(c[0], m->elems[8 * h + 0]);
            assert_int_equal(c[3], m->elems[8 * h + 6]);
            double p[4][3];
            for (int j = 0; j < 4; j++) memcpy(p[j], m->nodes + 3 * c[j], sizeof p[j]);
            double a[3], b[3], d[3];
            for (int q = 0; q < 3; q++) a[q] = p[1][q] - p[0][q], b[q] = p[2][q] - p[0][q], d[q] = p[3][q] - p[0][q];
            double v6 = a[0] * (b[1] * d[2] - b[2] * d[1]) - a[1] * (b[0] * d[2] - b[2] * d[0]) + a[2] * (b[0] * d[1] - b[1] * d[0]);
            assert_true(v6 > 0);
            assert_true(hg_mesh_tet_scaled_jacobian((const double(*)[3])p) > 0);
            vol += v6 / 6;
        }
        assert_near(vol, 1, 1e-14);
    }
    hg_mesh *tm = OK_PTR(hg_mesh_tetrahedralize(m));
    assert_int_equal(tm->type, HG_MESH_TET4);
    assert_memory_equal(tm->elems, t, 24 * 4 * sizeof(int64_t));
    const hg_mesh_set *odd = OK_PTR(hg_mesh_find_elset(tm, "odd"));
    assert_int_equal(odd->n, 12);
    assert_int_equal(odd->ids[0], 6);
    assert_int_equal(odd->ids[11], 23);
    free(t);
    hg_mesh_free(tm);
    /* Not a hex mesh: a clear error. */
    hg_mesh *q = OK_PTR(hg_mesh_new(4, HG_MESH_QUAD4, 1));
    assert_null(hg_mesh_hex_to_tets(q, &nt));
    assert_error_has("hex8", "quad4");
    hg_mesh_free(q);
    hg_mesh_free(m);
}

/* Outward normal of a face (Newell's method) dotted with (face centre - element centre). */
static double outwardness(const hg_mesh *m, int64_t e, const int64_t *fn, int n) {
    double nrm[3] = {0, 0, 0}, fc[3] = {0, 0, 0}, ec[3] = {0, 0, 0};
    for (int k = 0; k < n; k++) {
        const double *a = m->nodes + 3 * fn[k], *b = m->nodes + 3 * fn[(k + 1) % n];
        nrm[0] += (a[1] - b[1]) * (a[2] + b[2]);
        nrm[1] += (a[2] - b[2]) * (a[0] + b[0]);
        nrm[2] += (a[0] - b[0]) * (a[1] + b[1]);
        for (int d = 0; d < 3; d++) fc[d] += a[d] / n;
    }
    int npe = hg_mesh_nodes_per_elem(m->type);
    for (int k = 0; k < npe; k++)
        for (int d = 0; d < 3; d++) ec[d] += m->nodes[3 * m->elems[e * npe + k] + d] / npe;
    return nrm[0] * (fc[0] - ec[0]) + nrm[1] * (fc[1] - ec[1]) + nrm[2] * (fc[2] - ec[2]);
}

static void test_faces_outward(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(1, 1, 1, (const double[3]){1, 1, 1}, NULL));
    for (int f = 1; f <= 6; f++) {
        int64_t fn[4];
        assert_int_equal(hg_mesh_face_nodes(m, 0, f, fn), 4);
        assert_true(outwardness(m, 0, fn, 4) > 0);
    }
    /* Abaqus C3D8 numbering: face 1 = nodes 1-2-3-4 (bottom), 3 = 1-5-6-2 (y = 0). */
    int loc[4];
    assert_int_equal(hg_mesh_face_local(HG_MESH_HEX8, 1, loc), 4);
    assert_int_equal(loc[0], 0); assert_int_equal(loc[2], 2);
    assert_int_equal(hg_mesh_face_local(HG_MESH_HEX8, 3, loc), 4);
    assert_int_equal(loc[1], 4); assert_int_equal(loc[3], 1);
    assert_int_equal(hg_mesh_face_local(HG_MESH_HEX8, 7, loc), -1);
    hg_mesh *t = OK_PTR(hg_mesh_tetrahedralize(m));
    for (int64_t e = 0; e < t->n_elems; e++)
        for (int f = 1; f <= 4; f++) {
            int64_t fn[4];
            assert_int_equal(hg_mesh_face_nodes(t, e, f, fn), 3);
            assert_true(outwardness(t, e, fn, 3) > 0);
        }
    hg_mesh_free(t);
    hg_mesh_free(m);
}

static void test_boundary(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(3, 2, 2, (const double[3]){3, 2, 2}, NULL));
    hg_mesh_surface b;
    OK_INT(hg_mesh_boundary_surface(m, NULL, &b));
    assert_int_equal(b.n, 2 * (3 * 2 + 3 * 2 + 2 * 2));
    for (int64_t i = 0; i < b.n; i++) {
        int64_t fn[4];
        assert_int_equal(hg_mesh_face_nodes(m, b.elem[i], b.face[i], fn), 4);
        /* The face centre lies on the box's surface. */
        double x = 0, y = 0, z = 0;
        for (int k = 0; k < 4; k++) x += m->nodes[3 * fn[k]] / 4, y += m->nodes[3 * fn[k] + 1] / 4, z += m->nodes[3 * fn[k] + 2] / 4;
        assert_true(x == 0 || x == 3 || y == 0 || y == 2 || z == 0 || z == 2);
        if (i) assert_true(b.elem[i - 1] < b.elem[i] || (b.elem[i - 1] == b.elem[i] && b.face[i - 1] < b.face[i]));
    }
    hg_mesh_surface_clear(&b);
    /* Boundary of one element set: a 1x1x1 sub-block has 6 faces. */
    int64_t one[] = {4};
    hg_mesh_set s = {"one", one, 1};
    OK_INT(hg_mesh_boundary_surface(m, &s, &b));
    assert_int_equal(b.n, 6);
    hg_mesh_surface_clear(&b);
    OK_INT(hg_mesh_add_boundary_surface(m, "skin", NULL));
    assert_int_equal(hg_mesh_find_surface(m, "skin")->n, 32);
    /* Tet meshes: the 6-tet split of a cube has 12 boundary triangles. */
    hg_mesh *c = OK_PTR(hg_mesh_box(1, 1, 1, (const double[3]){1, 1, 1}, NULL));
    hg_mesh *t = OK_PTR(hg_mesh_tetrahedralize(c));
    OK_INT(hg_mesh_boundary_surface(t, NULL, &b));
    assert_int_equal(b.n, 12);
    hg_mesh_surface_clear(&b);
    hg_mesh_free(t);
    hg_mesh_free(c);
    hg_mesh_free(m);
}

static void test_extract_surface_and_gather(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(2, 2, 1, (const double[3]){2, 2, 1}, NULL));
    /* The base surface: the bottom faces (face 1) of all 4 elements. */
    int64_t el[] = {0, 1, 2, 3};
    int8_t fc[] = {1, 1, 1, 1};
    OK_INT(hg_mesh_add_surface(m, "leaflet1_base", el, fc, 4));
    int64_t *map = NULL;
    hg_mesh *s = OK_PTR(hg_mesh_extract_surface(m, hg_mesh_find_surface(m, "leaflet1_base"), &map));
    assert_int_equal(s->type, HG_MESH_QUAD4);
    assert_int_equal(s->n_elems, 4);
    assert_int_equal(s->n_nodes, 9);
    for (int64_t i = 0; i < s->n_nodes; i++) {
        assert_true(map[i] >= 0 && map[i] < m->n_nodes);
        assert_memory_equal(s->nodes + 3 * i, m->nodes + 3 * map[i], 3 * sizeof(double));
        assert_near(s->nodes[3 * i + 2], 0, 0);
    }
    /* Outward = -z for the bottom: every face's normal points down. */
    for (int64_t f = 0; f < 4; f++) {
        const int64_t *c = s->elems + 4 * f;
        const double *a = s->nodes + 3 * c[0], *b = s->nodes + 3 * c[1], *d = s->nodes + 3 * c[3];
        double nz = (b[0] - a[0]) * (d[1] - a[1]) - (b[1] - a[1]) * (d[0] - a[0]);
        assert_true(nz < 0);
        /* The surface's connectivity is the volume's through the map. */
        int64_t fn[4];
        hg_mesh_face_nodes(m, el[f], 1, fn);
        for (int k = 0; k < 4; k++) assert_int_equal(map[c[k]], fn[k]);
    }
    /* Gather deformed volume positions into the surface. */
    double *def = malloc((size_t)m->n_nodes * 3 * sizeof *def), *out = malloc((size_t)s->n_nodes * 3 * sizeof *out);
    for (int64_t i = 0; i < 3 * m->n_nodes; i++) def[i] = m->nodes[i] * 2 + 1;
    hg_mesh_gather_nodes(def, map, s->n_nodes, out);
    for (int64_t i = 0; i < 3 * s->n_nodes; i++) assert_near(out[i], s->nodes[i] * 2 + 1, 0);
    free(def);
    free(out);
    free(map);
    hg_mesh_free(s);
    /* A tet mesh's surface is made of triangles. */
    hg_mesh *t = OK_PTR(hg_mesh_tetrahedralize(m));
    hg_mesh_surface b;
    OK_INT(hg_mesh_boundary_surface(t, NULL, &b));
    s = OK_PTR(hg_mesh_extract_surface(t, &b, NULL));
    assert_int_equal(s->type, HG_MESH_TRI3);
    assert_int_equal(s->n_elems, b.n);
    hg_mesh_free(s);
    hg_mesh_surface_clear(&b);
    hg_mesh_free(t);
    hg_mesh_free(m);
}

static void test_node_sets_labels_submesh(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(3, 1, 1, (const double[3]){3, 1, 1}, NULL));
    int64_t a[] = {0}, b[] = {2, 1};
    OK_INT(hg_mesh_add_elset(m, "wall", a, 1));
    OK_INT(hg_mesh_add_elset(m, "leaflet1", b, 2));
    int64_t nodes[] = {0, 3, 15};
    OK_INT(hg_mesh_add_nset(m, "pins", nodes, 3));
    int64_t el[] = {0, 1, 2};
    int8_t fc[] = {1, 2, 1};
    OK_INT(hg_mesh_add_surface(m, "base", el, fc, 3));
    int64_t n;
    int64_t *ns = OK_PTR(hg_mesh_elset_nodes(m, hg_mesh_find_elset(m, "leaflet1"), &n));
    assert_int_equal(n, 12);
    for (int64_t i = 1; i < n; i++) assert_true(ns[i - 1] < ns[i]);
    assert_int_equal(ns[0], 1);
    free(ns);
    ns = OK_PTR(hg_mesh_surface_nodes(m, hg_mesh_find_surface(m, "base"), &n));
    assert_int_equal(n, 12); /* bottom of 0, top of 1, bottom of 2: no node shared */
    free(ns);
    int32_t lab[3];
    const char *names[] = {"leaflet1", "wall"};
    OK_INT(hg_mesh_elset_labels(m, names, 2, lab));
    assert_int_equal(lab[0], 1);
    assert_int_equal(lab[1], 0);
    assert_int_equal(lab[2], 0);
    const char *missing[] = {"nope"};
    assert_int_equal(hg_mesh_elset_labels(m, missing, 1, lab), -1);
    assert_error_has("nope", NULL);
    int64_t *back = NULL;
    hg_mesh *s = OK_PTR(hg_mesh_submesh(m, hg_mesh_find_elset(m, "leaflet1"), &back));
    assert_int_equal(s->n_elems, 2);
    assert_int_equal(s->n_nodes, 12);
    assert_int_equal(s->elem_ids[0], 2); /* elements 1 and 2, file ids 2 and 3, in order */
    assert_int_equal(s->elem_ids[1], 3);
    for (int64_t e = 0; e < 2; e++)
        for (int k = 0; k < 8; k++) assert_int_equal(back[s->elems[8 * e + k]], m->elems[8 * (e + 1) + k]);
    for (int64_t i = 0; i < s->n_nodes; i++) assert_int_equal(s->node_ids[i], back[i] + 1);
    assert_null(hg_mesh_find_elset(s, "wall")); /* empty after restriction: dropped */
    assert_int_equal(hg_mesh_find_elset(s, "leaflet1")->n, 2);
    const hg_mesh_set *pins = OK_PTR(hg_mesh_find_nset(s, "pins"));
    assert_int_equal(pins->n, 2); /* node 0 = (0,0,0) is dropped; 3 = (3,0,0), 15 = (3,1,1) stay */
    assert_int_equal(back[pins->ids[0]], 3);
    assert_int_equal(back[pins->ids[1]], 15);
    const hg_mesh_surface *base = OK_PTR(hg_mesh_find_surface(s, "base"));
    assert_int_equal(base->n, 2);
    assert_int_equal(base->elem[0], 0);
    assert_int_equal(base->face[0], 2);
    free(back);
    hg_mesh_free(s);
    hg_mesh_free(m);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_new_clone_sets),
        cmocka_unit_test(test_edges),
        cmocka_unit_test(test_hex_to_tets),
        cmocka_unit_test(test_faces_outward),
        cmocka_unit_test(test_boundary),
        cmocka_unit_test(test_extract_surface_and_gather),
        cmocka_unit_test(test_node_sets_labels_submesh),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
