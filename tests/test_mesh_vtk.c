/* VTK files: our writers read back by our readers (every format and element kind), files
 * written by meshio 5.0 and VTK 9.1 (tests/fixtures/mesh_vtk_fixtures.py), and bad files.
 * With HG_MESH_KEEP=DIR the written files are also left in DIR, for checking them with
 * meshio / VTK (done once: see the note at the end of this file). */
#include "testutil.h"
#include "test_mesh_util.h"
#include "test_sys.h"
#include "mesh/io.h"
#include "mesh/quality.h"
#include "mesh/topology.h"

#define FIX "tests/fixtures/mesh/"

static void keep_copy(const char *path, const char *name) {
    const char *dir = getenv("HG_MESH_KEEP");
    if (!dir) return;
    char dst[512];
    snprintf(dst, sizeof dst, "%s/%s", dir, name);
    FILE *in = fopen(path, "rb"), *out = fopen(dst, "wb");
    if (in && out) {
        char buf[65536];
        size_t n;
        while ((n = fread(buf, 1, sizeof buf, in))) fwrite(buf, 1, n, out);
    }
    if (in) fclose(in);
    if (out) fclose(out);
}

static void assert_same_geometry(const hg_mesh *a, const hg_mesh *b, double tol) {
    assert_int_equal(a->type, b->type);
    assert_int_equal(a->n_nodes, b->n_nodes);
    assert_int_equal(a->n_elems, b->n_elems);
    for (int64_t i = 0; i < 3 * a->n_nodes; i++) assert_near(a->nodes[i], b->nodes[i], tol);
    assert_memory_equal(a->elems, b->elems, (size_t)(a->n_elems * hg_mesh_nodes_per_elem(a->type)) * sizeof(int64_t));
}

/* Write m in every format, read each back, compare. */
static void round_trip_all(const hg_mesh *m, const char *tag, const hg_mesh_vtk_opts *data) {
    char name[64];
    const char *ext[] = {".vtu", ".vtu", ".vtk"};
    for (int k = 0; k < 3; k++) {
        hg_mesh_vtk_opts o = data ? *data : (hg_mesh_vtk_opts){0};
        o.binary = k == 1;
        snprintf(name, sizeof name, "%s%s%s", tag, k == 1 ? "_b64" : "", ext[k]);
        const char *p = tmp_path(name);
        OK_INT(hg_mesh_write(m, p, &o));
        keep_copy(p, name);
        char tmp[300];
        snprintf(tmp, sizeof tmp, "%s.tmp", p);
        assert_false(file_exists(tmp));
        hg_mesh *r = OK_PTR(hg_mesh_read(p));
        assert_same_geometry(m, r, 0);
        hg_mesh_free(r);
        remove(p);
    }
}

static void test_round_trips(void **state) {
    hg_mesh *h = OK_PTR(hg_mesh_box(3, 2, 2, (const double[3]){3, 2, 2}, NULL));
    for (int64_t i = 0; i < 3 * h->n_nodes; i++) h->nodes[i] = h->nodes[i] * 1.1 + 0.1 / 3; /* full digits */
    int64_t w[] = {0, 1, 2}, l[] = {5, 6};
    OK_INT(hg_mesh_add_elset(h, "wall", w, 3));
    OK_INT(hg_mesh_add_elset(h, "leaflet1", l, 2));
    double *q = malloc((size_t)h->n_elems * sizeof *q), *disp = malloc((size_t)h->n_nodes * 3 * sizeof *disp);
    OK_INT(hg_mesh_quality(h, HG_MESH_Q_SCALED_JACOBIAN, q));
    for (int64_t i = 0; i < 3 * h->n_nodes; i++) disp[i] = 0.01 * (double)i;
    hg_mesh_array cell[] = {{"scaled_jacobian", 1, q}}, point[] = {{"displacement", 3, disp}};
    hg_mesh_vtk_opts data = {.n_cell = 1, .cell = cell, .n_point = 1, .point = point, .elset_labels = true};
    round_trip_all(h, "hex", &data);
    round_trip_all(h, "hex_plain", NULL);
    hg_mesh *t = OK_PTR(hg_mesh_tetrahedralize(h));
    round_trip_all(t, "tet", NULL);
    hg_mesh_surface b;
    OK_INT(hg_mesh_boundary_surface(h, NULL, &b));
    hg_mesh *s = OK_PTR(hg_mesh_extract_surface(h, &b, NULL));
    round_trip_all(s, "quad", NULL);
    hg_mesh_surface_clear(&b);
    OK_INT(hg_mesh_boundary_surface(t, NULL, &b));
    hg_mesh *st = OK_PTR(hg_mesh_extract_surface(t, &b, NULL));
    round_trip_all(st, "tri", NULL);
    hg_mesh_surface_clear(&b);
    hg_mesh *c = OK_PTR(hg_mesh_new(7, HG_MESH_POINTS, 0));
    for (int64_t i = 0; i < 21; i++) c->nodes[i] = sin((double)i) * 10;
    round_trip_all(c, "cloud", NULL);
    hg_mesh_free(c);
    hg_mesh_free(st);
    hg_mesh_free(s);
    hg_mesh_free(t);
    free(q);
    free(disp);
    hg_mesh_free(h);
}

/* A fixture file against its expected points and cells. */
static void check_fixture(const char *file, const char *geom, hg_mesh_elem_type type, double tol) {
    hg_arena *a = OK_PTR(hg_arena_new("fx", 1 << 20));
    char pp[256], pc[256], path[256];
    snprintf(path, sizeof path, FIX "%s", file);
    snprintf(pp, sizeof pp, FIX "vtk_%s_points.npy", geom);
    snprintf(pc, sizeof pc, FIX "vtk_%s_cells.npy", geom);
    hg_tensor *P = load_npy(a, pp, HG_F64), *C = load_npy(a, pc, HG_F64);
    hg_mesh *m = hg_mesh_read(path);
    if (!m) fail_msg("%s: %s", file, hg_error());
    if (m->type != type) fail_msg("%s: read as %s", file, hg_mesh_elem_type_name(m->type));
    assert_int_equal(m->n_nodes, P->shape[0]);
    for (int64_t i = 0; i < 3 * m->n_nodes; i++) assert_near(m->nodes[i], ((double *)P->data)[i], tol);
    if (type != HG_MESH_POINTS) {
        assert_int_equal(m->n_elems, C->shape[0]);
        assert_int_equal(hg_mesh_nodes_per_elem(type), C->shape[1]);
        for (int64_t i = 0; i < C->numel; i++)
            if (m->elems[i] != (int64_t)((double *)C->data)[i])
                fail_msg("%s: connectivity entry %lld is %lld, expected %lld", file, (long long)i,
                         (long long)m->elems[i], (long long)((double *)C->data)[i]);
    } else {
        assert_int_equal(m->n_elems, 0);
    }
    hg_mesh_free(m);
    hg_arena_free(a);
}

static void test_fixtures_from_meshio_and_vtk(void **state) {
    check_fixture("surf_tri_meshio.vtk", "tri", HG_MESH_TRI3, 0);       /* legacy 5.1, meshio */
    check_fixture("surf_tri_meshio.vtu", "tri", HG_MESH_TRI3, 0);       /* XML ascii */
    check_fixture("surf_tri_meshio_b64.vtu", "tri", HG_MESH_TRI3, 0);   /* XML base64, UInt32 headers */
    check_fixture("surf_mixed_vtk.vtk", "mixed", HG_MESH_TRI3, 0);      /* POLYDATA tris + quad */
    check_fixture("surf_quad_vtk_bin.vtk", "quad", HG_MESH_QUAD4, 0);     /* legacy BINARY */
    check_fixture("hex_vtk.vtk", "hex", HG_MESH_HEX8, 0);               /* legacy 5.1 with cell data */
    check_fixture("hex_vtk_bin.vtk", "hex", HG_MESH_HEX8, 0);
    check_fixture("hex_vtk_appended.vtu", "hex", HG_MESH_HEX8, 0);      /* appended raw */
    check_fixture("hex_vtk_appended64.vtu", "hex", HG_MESH_HEX8, 0);    /* appended base64, UInt64 */
    check_fixture("hex_vtk_inline.vtu", "hex", HG_MESH_HEX8, 0);        /* inline base64 by VTK */
    /* VTK's ASCII writers print about 11 significant digits. */
    check_fixture("cloud_vtk.vtp", "cloud", HG_MESH_POINTS, 1e-9);         /* PolyData vertices */
    check_fixture("cloud_vtk.vtk", "cloud", HG_MESH_POINTS, 1e-9);         /* points only */
}

static void test_compressed_refused(void **state) {
    hg_clear_error();
    assert_null(hg_mesh_read(FIX "surf_tri_meshio_zlib.vtu"));
    assert_error_has("surf_tri_meshio_zlib.vtu", "compressed");
    assert_error_has("vtkZLibDataCompressor", "compression=None");
}

static void expect_bad(const char *name, const char *text, const char *a, const char *b) {
    const char *p = write_text(name, text);
    hg_clear_error();
    hg_mesh *m = hg_mesh_read(p);
    if (m) { hg_mesh_free(m); fail_msg("%s: read a bad file", name); }
    assert_error_has(p, NULL);
    assert_error_has(a, b);
    remove(p);
}

static void test_bad_files(void **state) {
    const char *head = "# vtk DataFile Version 4.2\nt\nASCII\nDATASET UNSTRUCTURED_GRID\n";
    char buf[1024];
    snprintf(buf, sizeof buf, "%sPOINTS 4 double\n0 0 0 1 0 0 0 1 0\n", head);
    expect_bad("trunc.vtk", buf, ":7:", "ends inside a data block");
    snprintf(buf, sizeof buf, "%sPOINTS 3 double\n0 0 0 1 0 0 0 1 0\nCELLS 1 4\n3 0 1 2\nCELL_TYPES 2\n5 5\n", head);
    expect_bad("types.vtk", buf, "CELL_TYPES has 2 entries", "1 cells");
    snprintf(buf, sizeof buf, "%sPOINTS 3 double\n0 0 0 1 0 0 0 1 0\nCELLS 1 4\n3 0 1 7\nCELL_TYPES 1\n5\n", head);
    expect_bad("index.vtk", buf, "uses point 7", "of 3");
    snprintf(buf, sizeof buf, "%sPOINTS 3 double\n0 0 0 1 0 0 0 1 0\nCELLS 1 4\n4 0 1 2\nCELL_TYPES 1\n5\n", head);
    expect_bad("overrun.vtk", buf, "overruns", NULL);
    /* early records longer than the count leaves them (size - n): found by fuzzing */
    snprintf(buf, sizeof buf, "%sPOINTS 4 double\n0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 4 8\n6 0 1 2 3 0 1\n0\n", head);
    expect_bad("overrun2.vtk", buf, "record 0 overruns", NULL);
    snprintf(buf, sizeof buf, "%sPOINTS 4 double\n0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 1 5\n4 0 1 2 3\nCELL_TYPES 1\n5\n", head);
    expect_bad("count.vtk", buf, "VTK type 5", "4 points");
    snprintf(buf, sizeof buf, "%sPOINTS 3 double\n0 0 0 nan 0 0 0 1 0\n", head);
    expect_bad("nan.vtk", buf, "non-finite", NULL);
    expect_bad("grid.vtk", "# vtk DataFile Version 3.0\nt\nASCII\nDATASET STRUCTURED_POINTS\n", ":4:", "STRUCTURED_POINTS");
    expect_bad("nothdr.vtk", "hello\n", ":1:", "not a legacy VTK file");
    expect_bad("short.vtu",
               "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\"><UnstructuredGrid><Piece NumberOfPoints=\"2\" "
               "NumberOfCells=\"0\"><Points><DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n"
               "0 0 0 1 1\n</DataArray></Points></Piece></UnstructuredGrid></VTKFile>\n",
               ":1:", "5 values, 6 expected");
    expect_bad("b64.vtu",
               "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\"><UnstructuredGrid><Piece NumberOfPoints=\"1\" "
               "NumberOfCells=\"0\"><Points><DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"binary\">\n"
               "GAAAAAAAAAAAAA\n</DataArray></Points></Piece></UnstructuredGrid></VTKFile>\n",
               "Points", "bytes of data");
    expect_bad("image.vtu", "<VTKFile type=\"ImageData\">\n", "ImageData", "not read");
    hg_clear_error();
    assert_null(hg_mesh_read("/nonexistent/x.vtu"));
    assert_error_has("/nonexistent/x.vtu", "cannot open");
    assert_null(hg_mesh_read("x.stl"));
    assert_error_has("x.stl", "unknown mesh format");
}

/* Every prefix of every fixture (cut every few bytes) reads as a mesh or fails with a message
 * naming the file: never a crash or an out-of-bounds read (run under ASan by make SAN=1). */
static void test_truncated_prefixes(void **state) {
    const char *files[] = {"surf_tri_meshio.vtk", "surf_tri_meshio.vtu", "surf_tri_meshio_b64.vtu",
                           "surf_quad_vtk_bin.vtk", "hex_vtk.vtk", "hex_vtk_bin.vtk",
                           "hex_vtk_appended.vtu", "hex_vtk_appended64.vtu", "hex_vtk_inline.vtu",
                           "cloud_vtk.vtp"};
    for (size_t f = 0; f < sizeof files / sizeof *files; f++) {
        char src[256];
        snprintf(src, sizeof src, FIX "%s", files[f]);
        FILE *in = fopen(src, "rb");
        assert_non_null(in);
        static char buf[1 << 16];
        size_t n = fread(buf, 1, sizeof buf, in);
        fclose(in);
        const char *ext = strrchr(files[f], '.');
        char name[64];
        snprintf(name, sizeof name, "cut%s", ext);
        const char *p = tmp_path(name);
        int failed = 0;
        for (size_t cut = 0; cut < n; cut += 1 + cut / 40) {
            FILE *out = fopen(p, "wb");
            fwrite(buf, 1, cut, out);
            fclose(out);
            hg_clear_error();
            hg_mesh *m = hg_mesh_read(p);
            if (m) { hg_mesh_free(m); continue; }
            failed++;
            if (!strstr(hg_error(), p))
                fail_msg("%s cut at %zu bytes: error '%s' does not name the file", files[f], cut, hg_error());
        }
        assert_true(failed > 0);
        remove(p);
    }
}

static void test_writers_leave_nothing_partial(void **state) {
    hg_mesh *m = OK_PTR(hg_mesh_box(1, 1, 1, (const double[3]){1, 1, 1}, NULL));
    m->elems[3] = 99;
    const char *p = tmp_path("bad.vtu");
    remove(p);
    assert_int_equal(hg_mesh_write_vtu(m, p, NULL), -1);
    assert_error_has(p, "node 99");
    assert_false(file_exists(p));
    assert_int_equal(hg_mesh_write_vtk(m, tmp_path("bad.vtk"), NULL), -1);
    assert_false(file_exists(tmp_path("bad.vtk")));
    m->elems[3] = 3;
    assert_int_equal(hg_mesh_write_vtu(m, "/nonexistent/dir/x.vtu", NULL), -1);
    assert_error_has("/nonexistent/dir/x.vtu", "cannot write");
    hg_mesh_free(m);
}

/* The file's text, valid until the next call. */
static const char *read_all(const char *p) {
    static char *last;
    free(last);
    return last = OK_PTR(test_slurp(p, NULL));
}

/* The "component" cell array and its "component:NAME" legend: in the file (as VTK and meshio
 * see them: tests/fixtures/mesh_check_ours.py), and read back as the same element sets. */
static void test_components_round_trip(void **state) {
    hg_mesh *h = OK_PTR(hg_mesh_box(3, 2, 2, (const double[3]){3, 2, 2}, NULL)); /* 12 hexes */
    int64_t w[] = {0, 1, 2, 7}, l1[] = {5, 6}, l2[] = {11, 3};
    OK_INT(hg_mesh_add_elset(h, "wall", w, 4));
    OK_INT(hg_mesh_add_elset(h, "leaflet1", l1, 2));
    OK_INT(hg_mesh_add_elset(h, "leaflet2", l2, 2));
    double q[12];
    for (int e = 0; e < 12; e++) q[e] = 0.5 + e;
    hg_mesh_array cell[] = {{"scaled_jacobian", 1, q}};
    const char *names[] = {"comp.vtu", "comp_b64.vtu", "comp.vtk"};
    for (int k = 0; k < 3; k++) {
        hg_mesh_vtk_opts o = {.binary = k == 1, .n_cell = 1, .cell = cell, .elset_labels = true};
        const char *p = tmp_path(names[k]);
        OK_INT(hg_mesh_write(h, p, &o));
        keep_copy(p, names[k]);
        const char *text = read_all(p);
        if (k < 2) {
            assert_non_null(strstr(text, "<DataArray type=\"Int32\" Name=\"component\""));
            assert_non_null(strstr(text, "Name=\"component:leaflet2\" NumberOfTuples=\"1\" format=\"ascii\">2<"));
            assert_null(strstr(text, "\"elset\""));
        } else {
            assert_non_null(strstr(text, "FIELD FieldData 3\ncomponent:wall 1 1 int\n0\n"));
            assert_non_null(strstr(text, "SCALARS component int 1\nLOOKUP_TABLE default\n0\n0\n0\n2\n"));
        }
        hg_mesh *r = hg_mesh_read(p);
        if (!r) fail_msg("%s: %s", names[k], hg_error());
        assert_same_geometry(h, r, 0);
        assert_int_equal(r->n_elsets, 3);
        for (int s = 0; s < 3; s++) {
            assert_string_equal(r->elsets[s].name, h->elsets[s].name);
            assert_int_equal(r->elsets[s].n, h->elsets[s].n);
        }
        /* read back in element order */
        int64_t w_sorted[] = {0, 1, 2, 7}, l2_sorted[] = {3, 11};
        assert_memory_equal(r->elsets[0].ids, w_sorted, sizeof w_sorted);
        assert_memory_equal(r->elsets[2].ids, l2_sorted, sizeof l2_sorted);
        hg_mesh_free(r);
        remove(p);
    }
    /* without the option: neither the array nor the legend, and no sets read back */
    const char *p = tmp_path("nocomp.vtu");
    OK_INT(hg_mesh_write(h, p, &(hg_mesh_vtk_opts){.n_cell = 1, .cell = cell}));
    assert_null(strstr(read_all(p), "component"));
    hg_mesh *r = OK_PTR(hg_mesh_read(p));
    assert_int_equal(r->n_elsets, 0);
    hg_mesh_free(r);
    remove(p);
    /* a set name an array name cannot carry is refused, nothing written */
    free(h->elsets[1].name);
    h->elsets[1].name = strdup("leaflet 1");
    p = tmp_path("badname.vtu");
    hg_clear_error();
    assert_int_equal(hg_mesh_write(h, p, &(hg_mesh_vtk_opts){.elset_labels = true}), -1);
    assert_error_has("badname.vtu", "leaflet 1");
    assert_false(file_exists(p));
    hg_mesh_free(h);
}

/* A deck's set of every element (EALL, first) is a component only where no other set is. */
static void test_components_all_set(void **state) {
    hg_mesh *h = OK_PTR(hg_mesh_box(3, 2, 2, (const double[3]){3, 2, 2}, NULL));
    int64_t all[12], a[] = {0, 1, 2, 3, 4, 5}, b[] = {6, 7, 8, 9, 10};
    for (int e = 0; e < 12; e++) all[e] = e;
    OK_INT(hg_mesh_add_elset(h, "EALL", all, 12));
    OK_INT(hg_mesh_add_elset(h, "wall", a, 6));
    OK_INT(hg_mesh_add_elset(h, "leaflet1", b, 5));
    const char *p = tmp_path("eall.vtu");
    OK_INT(hg_mesh_write(h, p, &(hg_mesh_vtk_opts){.elset_labels = true}));
    const char *text = read_all(p);
    assert_non_null(strstr(text, "component:wall\" NumberOfTuples=\"1\" format=\"ascii\">1<"));
    assert_non_null(strstr(text, "component:EALL\" NumberOfTuples=\"1\" format=\"ascii\">0<")); /* element 11 */
    hg_mesh *r = OK_PTR(hg_mesh_read(p));
    assert_int_equal(r->n_elsets, 3);
    assert_string_equal(r->elsets[0].name, "EALL");
    assert_int_equal(r->elsets[0].n, 1);
    assert_int_equal(r->elsets[0].ids[0], 11);
    assert_int_equal(r->elsets[1].n, 6);
    assert_int_equal(r->elsets[2].n, 5);
    hg_mesh_free(r);
    /* the partial sets cover every element: no EALL in the legend */
    int64_t b2[] = {6, 7, 8, 9, 10, 11};
    free(h->elsets[2].ids);
    h->elsets[2].ids = malloc(sizeof b2);
    memcpy(h->elsets[2].ids, b2, sizeof b2);
    h->elsets[2].n = 6;
    OK_INT(hg_mesh_write(h, p, &(hg_mesh_vtk_opts){.elset_labels = true}));
    assert_null(strstr(read_all(p), "EALL"));
    r = OK_PTR(hg_mesh_read(p));
    assert_int_equal(r->n_elsets, 2);
    assert_string_equal(r->elsets[0].name, "wall");
    hg_mesh_free(r);
    remove(p);
    hg_mesh_free(h);
}

/* A component index without a legend entry, and a legend value that is not an index. */
static void test_components_bad_legend(void **state) {
    const char *head = "# vtk DataFile Version 4.2\nt\nASCII\nDATASET UNSTRUCTURED_GRID\n";
    const char *geom = "POINTS 8 double\n0 0 0 1 0 0 1 1 0 0 1 0 0 0 1 1 0 1 1 1 1 0 1 1\n"
                       "CELLS 1 9\n8 0 1 2 3 4 5 6 7\nCELL_TYPES 1\n12\n";
    char buf[1024];
    snprintf(buf, sizeof buf, "%sFIELD FieldData 1\ncomponent:wall 1 1 int\n0\n%sCELL_DATA 1\n"
             "SCALARS q double\nLOOKUP_TABLE default\n0.5\nSCALARS component int 1\nLOOKUP_TABLE default\n3\n", head, geom);
    expect_bad("nolegend.vtk", buf, "cell 0 has component 3", "component:NAME");
    snprintf(buf, sizeof buf, "%sFIELD FieldData 1\ncomponent:wall 1 1 double\n0.5\n%s", head, geom);
    expect_bad("legend.vtk", buf, "component:wall", "not a component index");
    /* a legend with the cell array in a CELL_DATA FIELD (as VTK itself writes it) */
    snprintf(buf, sizeof buf, "%sFIELD FieldData 1\ncomponent:wall 1 1 int\n0\n%sCELL_DATA 1\n"
             "FIELD FieldData 1\ncomponent 1 1 int\n0\nMETADATA\nINFORMATION 0\n\n", head, geom);
    const char *p = write_text("vtkfield.vtk", buf);
    hg_mesh *m = OK_PTR(hg_mesh_read(p));
    remove(p);
    assert_int_equal(m->n_elsets, 1);
    assert_string_equal(m->elsets[0].name, "wall");
    assert_int_equal(m->elsets[0].n, 1);
    hg_mesh_free(m);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trips),
        cmocka_unit_test(test_fixtures_from_meshio_and_vtk),
        cmocka_unit_test(test_compressed_refused),
        cmocka_unit_test(test_bad_files),
        cmocka_unit_test(test_truncated_prefixes),
        cmocka_unit_test(test_writers_leave_nothing_partial),
        cmocka_unit_test(test_components_round_trip),
        cmocka_unit_test(test_components_bad_legend),
        cmocka_unit_test(test_components_all_set),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
