/* The untangler (losses/untangle.c through apps/valve/fe_ready.c): a closed template with a
 * patch of leaflet nodes pushed through the leaflet (inverted elements) and one with a fold
 * in the wall becomes a mesh whose every hex has Verdict scaled Jacobian >= 0.2 and passes
 * the FEA pre-check, with the base surface kept where it was and the nodes away from the
 * fold untouched; a valid mesh is left bit for bit; bad input is refused. */
#include "testutil.h"
#include "test_sys.h"
#include "apps/valve/cli.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/template.h"
#include "mesh/fea/fea.h"
#include "mesh/io.h"
#include "mesh/quality.h"
#include "mesh/topology.h"
#include "tensor/error.h"

static hg_mesh *closed_template(void) {
    valve_template_params p;
    valve_template_defaults(&p);
    return valve_template_build(&p, 0.0);
}

/* unit outward normals of surface `name` at its nodes (area-weighted), NAN elsewhere */
static double *surface_normals(const hg_mesh *m, const char *name) {
    double *n = calloc(3 * (size_t)m->n_nodes, sizeof(double));
    const hg_mesh_surface *s = OK_PTR(hg_mesh_find_surface(m, name));
    for (int64_t i = 0; i < s->n; i++) {
        int64_t q[4];
        assert_int_equal(hg_mesh_face_nodes(m, s->elem[i], s->face[i], q), 4);
        const double *p0 = m->nodes + 3 * q[0], *p1 = m->nodes + 3 * q[1], *p2 = m->nodes + 3 * q[2], *p3 = m->nodes + 3 * q[3];
        double a[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]}, b[3] = {p3[0] - p1[0], p3[1] - p1[1], p3[2] - p1[2]};
        double c[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
        for (int k = 0; k < 4; k++)
            for (int j = 0; j < 3; j++) n[3 * q[k] + j] += c[j];
    }
    for (int64_t v = 0; v < m->n_nodes; v++) {
        double len = sqrt(n[3 * v] * n[3 * v] + n[3 * v + 1] * n[3 * v + 1] + n[3 * v + 2] * n[3 * v + 2]);
        for (int j = 0; j < 3; j++) n[3 * v + j] = len > 0 ? n[3 * v + j] / len : NAN;
    }
    return n;
}

/* Push the nodes of surface `name` within `radius` of its node nearest to the surface's
 * centroid by `depth` against its outward normal, with a smooth (cosine) falloff. Returns how
 * many nodes moved. */
static int64_t push_through(hg_mesh *m, const char *name, double radius, double depth) {
    double *n = surface_normals(m, name), c[3] = {0, 0, 0};
    int64_t cnt = 0, centre = -1, moved = 0;
    for (int64_t v = 0; v < m->n_nodes; v++)
        if (!isnan(n[3 * v])) { for (int j = 0; j < 3; j++) c[j] += m->nodes[3 * v + j]; cnt++; }
    for (int j = 0; j < 3; j++) c[j] /= (double)cnt;
    double best = INFINITY;
    for (int64_t v = 0; v < m->n_nodes; v++) {
        if (isnan(n[3 * v])) continue;
        double d = 0;
        for (int j = 0; j < 3; j++) d += (m->nodes[3 * v + j] - c[j]) * (m->nodes[3 * v + j] - c[j]);
        if (d < best) { best = d; centre = v; }
    }
    double o[3];
    memcpy(o, m->nodes + 3 * centre, sizeof o);
    for (int64_t v = 0; v < m->n_nodes; v++) {
        if (isnan(n[3 * v])) continue;
        double d = 0;
        for (int j = 0; j < 3; j++) d += (m->nodes[3 * v + j] - o[j]) * (m->nodes[3 * v + j] - o[j]);
        d = sqrt(d);
        if (d >= radius) continue;
        double w = depth * 0.5 * (1 + cos(M_PI * d / radius));
        for (int j = 0; j < 3; j++) m->nodes[3 * v + j] -= w * n[3 * v + j];
        moved++;
    }
    free(n);
    return moved;
}

static void quality_of(const hg_mesh *m, double *min_sj, int64_t *inverted) {
    double *sj = malloc(sizeof(double) * (size_t)m->n_elems);
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj));
    *min_sj = INFINITY;
    *inverted = 0;
    for (int64_t e = 0; e < m->n_elems; e++) {
        double q = sj[e] > 1 ? -1 : sj[e];
        *min_sj = fmin(*min_sj, q);
        *inverted += q <= 0;
    }
    free(sj);
}

static void check_repair(hg_mesh *tpl, hg_mesh *m, const char *surface, int64_t expect_min_inverted) {
    hg_mesh *raw = OK_PTR(hg_mesh_clone(m));
    double sj0, sj1;
    int64_t inv0, inv1;
    quality_of(m, &sj0, &inv0);
    assert_true(inv0 >= expect_min_inverted);
    hg_fea_mesh_check chk;
    assert_int_equal(hg_fea_check_mesh(m, 0.2, &chk), -1);   /* refused before */
    hg_untangle_stats st;
    unsigned char *remaining = malloc((size_t)m->n_elems);
    OK_INT(valve_untangle(m, tpl, 0.2, &st, remaining));
    valve_untangle_print(stderr, surface, &st);
    quality_of(m, &sj1, &inv1);
    assert_int_equal(inv1, 0);
    assert_true(sj1 >= 0.2);
    assert_int_equal(st.inverted_before, inv0);
    assert_int_equal(st.inverted_after, 0);
    assert_near(st.worst_before, sj0, 1e-12);
    assert_near(st.worst_after, sj1, 1e-12);
    assert_int_equal(st.bad_after, 0);
    for (int64_t e = 0; e < m->n_elems; e++) assert_int_equal(remaining[e], 0);
    OK_INT(hg_fea_check_mesh(m, 0.2, &chk));                  /* accepted after */
    assert_int_equal(chk.n_poor, 0);
    /* local: most nodes did not move at all; the base surface stayed (normal motion small) */
    double *n = surface_normals(raw, surface), max_normal = 0, max_shift = 0, sum = 0;
    int64_t moved = 0;
    for (int64_t v = 0; v < m->n_nodes; v++) {
        double d[3], len = 0;
        for (int j = 0; j < 3; j++) { d[j] = m->nodes[3 * v + j] - raw->nodes[3 * v + j]; len += d[j] * d[j]; }
        len = sqrt(len);
        moved += len > 0;
        sum += len;
        max_shift = fmax(max_shift, len);
        if (!isnan(n[3 * v])) max_normal = fmax(max_normal, fabs(d[0] * n[3 * v] + d[1] * n[3 * v + 1] + d[2] * n[3 * v + 2]));
    }
    assert_int_equal(moved, st.moved);
    assert_near(st.max_shift, max_shift, 1e-12);
    assert_near(st.mean_shift, sum / (double)m->n_nodes, 1e-12);
    assert_true(moved < m->n_nodes / 20);
    print_message("%s: %lld nodes moved, max shift %.3f mm, max normal motion of the base surface %.4f mm\n", surface,
                  (long long)moved, max_shift, max_normal);
    assert_true(max_normal < 0.08);
    free(n);
    free(remaining);
    hg_mesh_free(raw);
}

static void test_untangle_pushed_leaflet(void **state) {
    hg_mesh *tpl = OK_PTR(closed_template()), *m = OK_PTR(hg_mesh_clone(tpl));
    /* base (ventricular) nodes pushed 1.5 leaflet thicknesses through to the aortic side */
    assert_true(push_through(m, "leaflet1_base", 3.0, 0.9) > 10);
    check_repair(tpl, m, "leaflet1_base", 10);
    hg_mesh_free(m);
    hg_mesh_free(tpl);
}

static void test_untangle_folded_wall(void **state) {
    hg_mesh *tpl = OK_PTR(closed_template()), *m = OK_PTR(hg_mesh_clone(tpl));
    /* the lumen pushed outwards through the wall (2 layers, 1.5 mm) */
    assert_true(push_through(m, "wall_base", 3.0, 2.2) > 10);
    check_repair(tpl, m, "wall_base", 10);
    hg_mesh_free(m);
    hg_mesh_free(tpl);
}

static void test_valid_mesh_untouched(void **state) {
    hg_mesh *tpl = OK_PTR(closed_template()), *m = OK_PTR(hg_mesh_clone(tpl));
    hg_untangle_stats st;
    OK_INT(valve_untangle(m, tpl, 0.2, &st, NULL));
    assert_int_equal(st.moved, 0);
    assert_int_equal(st.bad_before, 0);
    assert_memory_equal(m->nodes, tpl->nodes, sizeof(double) * 3 * (size_t)m->n_nodes);
    /* a threshold above the template's own worst element: those elements are named */
    double sj;
    int64_t inv;
    quality_of(tpl, &sj, &inv);
    unsigned char *remaining = calloc((size_t)m->n_elems, 1);
    int rc = valve_untangle(m, tpl, 0.99, &st, remaining);
    assert_true(rc == 0 || rc == 1);
    if (rc == 1) {
        int64_t n = 0;
        for (int64_t e = 0; e < m->n_elems; e++) n += remaining[e];
        assert_int_equal(n, st.bad_after);
        assert_true(st.worst_after >= sj - 1e-12);            /* never worse than what it got */
    }
    free(remaining);
    /* valve untangle with that threshold: the best mesh is written, the elements left are
       named, exit status 1 */
    char dir[] = "/tmp/hg_untangle_XXXXXX", in[64], out[64], written[96];
    assert_non_null(mkdtemp(dir));
    snprintf(in, sizeof in, "%s/tpl.inp", dir);
    snprintf(out, sizeof out, "%s/out", dir);
    snprintf(written, sizeof written, "%s/tpl.inp", out);
    OK_INT(hg_mesh_write_inp(tpl, in, NULL));
    const char *argv[] = {"untangle", "--out", out, "--min-quality", "0.99", in};
    assert_int_equal(cmd_untangle(6, (char **)argv), rc == 1 ? CLI_FAIL : CLI_OK);
    hg_mesh *back = OK_PTR(hg_mesh_read_inp(written));
    assert_int_equal(back->n_elems, tpl->n_elems);
    hg_mesh_free(back);
    test_sh_ok("rm -rf '%s'", dir);
    hg_mesh_free(m);
    hg_mesh_free(tpl);
}

/* A network's mesh is rarely a template with one fold: most of its leaflet hexes are poor
 * (hundreds below 0.3) and a fold sits among them. The closed template with one leaflet
 * replaced by a network's (tests/fixtures/untangle_leaflet.py: case 0070 of the preset U-Net
 * + wARAP model; 49 hexes below 0.2, worst 0.107): with only the hexes below the threshold
 * aiming at the template, the repair pushes their poor neighbours below it round the leaflet
 * and does not reach 0.2 (7 left, worst 0.163); the default (the hexes near it too, then the
 * other targets) does. */
static void test_untangle_fold_among_poor_hexes(void **state) {
    hg_mesh *tpl = OK_PTR(closed_template()), *m = OK_PTR(hg_mesh_clone(tpl));
    hg_arena *a = hg_arena_new("fixture", 1 << 20);
    hg_tensor *rows = OK_PTR(load_npy(a, "tests/fixtures/untangle_leaflet2_case0070.npy", HG_F64));
    assert_int_equal(rows->ndim, 2);
    assert_int_equal(rows->shape[1], 4);
    const double *r = rows->data;
    for (int64_t i = 0; i < rows->shape[0]; i++) {
        int64_t v = (int64_t)r[4 * i];
        assert_true(v >= 0 && v < m->n_nodes);
        memcpy(m->nodes + 3 * v, r + 4 * i + 1, 3 * sizeof(double));
    }
    double sj0;
    int64_t inv0;
    quality_of(m, &sj0, &inv0);
    assert_true(sj0 < 0.2);
    for (int variant = 0; variant < 2; variant++) {
        hg_mesh *x = OK_PTR(hg_mesh_clone(m));
        hg_untangle_opts o = hg_untangle_defaults();
        if (variant == 0) o.rest_margin = 0;   /* one attempt, only the hexes below aim at rest */
        hg_untangle_stats st;
        int rc = valve_untangle_with(x, tpl, &o, &st, NULL);
        print_message("rest_margin %.1f: %lld -> %lld hexes below 0.2, worst %.3f -> %.3f, %d attempt(s), %.2f s\n",
                      o.rest_margin, (long long)st.bad_before, (long long)st.bad_after, st.worst_before, st.worst_after,
                      st.attempts, st.seconds);
        double sj1;
        int64_t inv1;
        quality_of(x, &sj1, &inv1);
        assert_near(st.worst_after, sj1, 1e-12);
        assert_int_equal(inv1, 0);
        if (variant == 0) {      /* the fixture is the hard case it claims to be */
            assert_int_equal(rc, 1);
            assert_int_equal(st.attempts, 1);
            assert_true(sj1 < 0.2);
        } else {
            assert_int_equal(rc, 0);
            assert_true(sj1 >= 0.2);
        }
        hg_mesh_free(x);
    }
    hg_arena_free(a);
    hg_mesh_free(m);
    hg_mesh_free(tpl);
}

static void test_untangle_bad_input(void **state) {
    hg_mesh *tpl = OK_PTR(closed_template()), *m = OK_PTR(hg_mesh_clone(tpl));
    m->nodes[3 * 17 + 1] = NAN;
    assert_int_equal(valve_untangle(m, tpl, 0.2, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "node 18 has a non-finite coordinate"));
    m->nodes[3 * 17 + 1] = tpl->nodes[3 * 17 + 1];
    for (int k = 0; k < 4; k++) {
        double q = (double[]){0, 1, -0.5, 2}[k];
        assert_int_equal(valve_untangle(m, tpl, q, NULL, NULL), -1);
        assert_non_null(strstr(hg_error(), "min_quality"));
    }
    double q;
    assert_false(valve_parse_min_quality("0", &q));
    assert_false(valve_parse_min_quality("1", &q));
    assert_false(valve_parse_min_quality("nan", &q));
    assert_false(valve_parse_min_quality("0.2x", &q));
    assert_true(valve_parse_min_quality("0.3", &q) && q == 0.3);
    /* other topology: a coarse template, or one element's nodes changed */
    valve_template_params p;
    valve_template_defaults(&p);
    OK_INT(valve_template_set(&p, "wall_circ=36"));
    hg_mesh *coarse = OK_PTR(valve_template_build(&p, 0.0));
    assert_int_equal(valve_untangle(coarse, tpl, 0.2, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "not the template's topology"));
    int64_t t = m->elems[8 * 5];
    m->elems[8 * 5] = m->elems[8 * 5 + 1];
    m->elems[8 * 5 + 1] = t;
    assert_int_equal(valve_check_topology(m, tpl, "x.inp"), -1);
    assert_non_null(strstr(hg_error(), "x.inp: element 6"));
    hg_mesh_free(coarse);
    hg_mesh_free(m);
    hg_mesh_free(tpl);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_untangle_pushed_leaflet),
        cmocka_unit_test(test_untangle_folded_wall),
        cmocka_unit_test(test_valid_mesh_untouched),
        cmocka_unit_test(test_untangle_bad_input),
        cmocka_unit_test(test_untangle_fold_among_poor_hexes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
