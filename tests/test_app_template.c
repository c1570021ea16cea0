/* The valve template (apps/valve/template.h) and the `valve template` / `valve quality`
 * commands: counts, topology shared by all openings, sets and landmarks where they belong,
 * element quality at every opening, no leaflet crossing its neighbours or the wall. */
#include "testutil.h"
#include "test_sys.h"
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/template.h"
#include "mesh/io.h"
#include "mesh/quality.h"

#define PI 3.14159265358979323846

static valve_template_params defaults(void) {
    valve_template_params p;
    valve_template_defaults(&p);
    return p;
}

static double angle_of(const valve_template_params *p, const double *x) {
    return atan2(x[1] - p->center_y, x[0] - p->center_x);
}
static double wrap(double a) { return a - 2 * PI * floor((a + PI) / (2 * PI)); }   /* (-pi, pi] */

static void test_counts_and_components(void **state) {
    valve_template_params p = defaults();
    int64_t nn, ne;
    valve_template_counts(&p, &nn, &ne);
    hg_mesh *m = OK_PTR(valve_template_build(&p, 0.0));
    assert_int_equal(m->n_nodes, nn);
    assert_int_equal(m->n_elems, ne);
    /* close to the paper's 19,086 nodes and 9,792 hexes */
    assert_true(nn > 18000 && nn < 20000);
    assert_true(ne > 9500 && ne < 10100);
    assert_int_equal(m->type, HG_MESH_HEX8);
    /* components: disjoint, covering every element, sizes from the resolution */
    const char *names[4] = {"wall", "leaflet1", "leaflet2", "leaflet3"};
    unsigned char *owner = calloc((size_t)ne, 1);
    for (int c = 0; c < 4; c++) {
        const hg_mesh_set *s = OK_PTR(hg_mesh_find_elset(m, names[c]));
        int64_t expect = c == 0 ? (int64_t)p.wall_circ * (p.wall_axial - 1) * p.wall_layers
                                : (int64_t)(p.leaflet_nu - 1) * (p.leaflet_nv - 1) * p.leaflet_layers;
        assert_int_equal(s->n, expect);
        for (int64_t k = 0; k < s->n; k++) {
            assert_true(s->ids[k] >= 0 && s->ids[k] < ne);
            if (owner[s->ids[k]]) fail_msg("element %lld in %s and another component", (long long)s->ids[k], names[c]);
            owner[s->ids[k]] = (unsigned char)(c + 1);
        }
    }
    for (int64_t e = 0; e < ne; e++) assert_true(owner[e] != 0);
    /* leaflets share no node with the wall or with each other (tied in FEA, see docs) */
    int *node_owner = calloc((size_t)nn, sizeof *node_owner);
    for (int64_t e = 0; e < ne; e++)
        for (int a = 0; a < 8; a++) {
            int64_t v = m->elems[8 * e + a];
            if (node_owner[v] && node_owner[v] != owner[e]) fail_msg("node %lld shared by two components", (long long)v);
            node_owner[v] = owner[e];
        }
    /* inside the 64 mm cube of the image */
    for (int64_t v = 0; v < nn; v++)
        for (int k = 0; k < 3; k++) assert_true(m->nodes[3 * v + k] > 1 && m->nodes[3 * v + k] < 62);
    free(owner);
    free(node_owner);
    hg_mesh_free(m);
}

static void test_same_topology_at_every_opening(void **state) {
    valve_template_params p = defaults();
    hg_mesh *c = OK_PTR(valve_template_build(&p, 0.0));
    const double openings[] = {0.3, 1.0};
    for (int o = 0; o < 2; o++) {
        hg_mesh *m = OK_PTR(valve_template_build(&p, openings[o]));
        assert_int_equal(m->n_nodes, c->n_nodes);
        assert_int_equal(m->n_elems, c->n_elems);
        assert_memory_equal(m->elems, c->elems, (size_t)c->n_elems * 8 * sizeof(int64_t));
        assert_int_equal(m->n_elsets, c->n_elsets);
        assert_int_equal(m->n_nsets, c->n_nsets);
        assert_int_equal(m->n_surfaces, c->n_surfaces);
        for (int s = 0; s < c->n_nsets; s++) {
            assert_string_equal(m->nsets[s].name, c->nsets[s].name);
            assert_int_equal(m->nsets[s].n, c->nsets[s].n);
            assert_memory_equal(m->nsets[s].ids, c->nsets[s].ids, (size_t)c->nsets[s].n * sizeof(int64_t));
        }
        for (int s = 0; s < c->n_surfaces; s++) {
            assert_string_equal(m->surfaces[s].name, c->surfaces[s].name);
            assert_int_equal(m->surfaces[s].n, c->surfaces[s].n);
            assert_memory_equal(m->surfaces[s].face, c->surfaces[s].face, (size_t)c->surfaces[s].n);
        }
        /* the wall and the attached leaflet nodes do not move; the free edges do */
        int64_t wall_nodes = (int64_t)p.wall_circ * p.wall_axial * (p.wall_layers + 1);
        assert_memory_equal(m->nodes, c->nodes, (size_t)wall_nodes * 3 * sizeof(double));
        for (int k = 1; k <= 3; k++) {
            char name[32];
            snprintf(name, sizeof name, "leaflet%d_attached", k);
            const hg_mesh_set *s = OK_PTR(hg_mesh_find_nset(m, name));
            for (int64_t q = 0; q < s->n; q++)
                for (int a = 0; a < 3; a++)
                    assert_near(m->nodes[3 * s->ids[q] + a], c->nodes[3 * s->ids[q] + a], 1e-12);
        }
        double moved = 0;
        for (int64_t v = wall_nodes; v < c->n_nodes; v++)
            moved = fmax(moved, hypot(hypot(m->nodes[3 * v] - c->nodes[3 * v], m->nodes[3 * v + 1] - c->nodes[3 * v + 1]),
                                      m->nodes[3 * v + 2] - c->nodes[3 * v + 2]));
        assert_true(moved > 3.0);   /* leaflets swing by millimetres */
        hg_mesh_free(m);
    }
    hg_mesh_free(c);
}

/* Every element's scaled Jacobian > 0.5 (none inverted) from closed to open. */
static void test_quality_at_every_opening(void **state) {
    valve_template_params p = defaults();
    for (int o = 0; o <= 10; o++) {
        double opening = o / 10.0;
        hg_mesh *m = OK_PTR(valve_template_build(&p, opening));
        double *sj = malloc((size_t)m->n_elems * sizeof *sj), *skew = malloc((size_t)m->n_elems * sizeof *skew);
        OK_INT(hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj));
        OK_INT(hg_mesh_quality(m, HG_MESH_Q_SKEW, skew));
        for (int64_t e = 0; e < m->n_elems; e++) {
            if (!(sj[e] > 0.5)) fail_msg("opening %.1f: element %lld scaled Jacobian %.3f", opening, (long long)e, sj[e]);
            if (!(skew[e] < 0.7)) fail_msg("opening %.1f: element %lld skew %.3f", opening, (long long)e, skew[e]);
        }
        free(sj);
        free(skew);
        hg_mesh_free(m);
    }
}

/* The open leaflets' elements are no worse than the closed ones' (their grid lines follow
 * the rows' orthogonal trajectories, template.c): mean 1 - scaled Jacobian and skew of the
 * leaflet elements, open <= closed, and the open values measured after that change (0.040,
 * 0.145; before it 0.079 and 0.287 against the closed 0.056 and 0.254). */
static void leaflet_means(const hg_mesh *m, double *one_minus_sj, double *skew_mean) {
    double *sj = malloc((size_t)m->n_elems * sizeof *sj), *sk = malloc((size_t)m->n_elems * sizeof *sk);
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj));
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SKEW, sk));
    const hg_mesh_set *wall = OK_PTR(hg_mesh_find_elset(m, "wall"));
    double a = 0, b = 0;
    int64_t n = 0;
    for (int64_t e = wall->n; e < m->n_elems; e++, n++) a += 1 - sj[e], b += sk[e]; /* wall first */
    *one_minus_sj = a / (double)n;
    *skew_mean = b / (double)n;
    free(sj);
    free(sk);
}

static void test_open_leaflets_as_good_as_closed(void **state) {
    valve_template_params p = defaults();
    hg_mesh *c = OK_PTR(valve_template_build(&p, 0.0)), *o = OK_PTR(valve_template_build(&p, 1.0));
    double jc, sc, jo, so;
    leaflet_means(c, &jc, &sc);
    leaflet_means(o, &jo, &so);
    if (!(jo <= jc && so <= sc)) fail_msg("open leaflets 1 - SJ %.4f skew %.4f, closed %.4f %.4f", jo, so, jc, sc);
    assert_true(jo < 0.045 && so < 0.16);
    assert_near(jc, 0.0556, 5e-4); /* the closed template is unchanged */
    hg_mesh_free(c);
    hg_mesh_free(o);
}

/* The radius of the wall's discrete inner surface at the angle and height of x, from the
 * inner node grid (wall nodes come first: node (i, j) of layer 0 is j * wall_circ + i). */
static double wall_inner_radius(const hg_mesh *m, const valve_template_params *p, const double *x) {
    int nc = p->wall_circ, nz = p->wall_axial;
    double th0 = angle_of(p, m->nodes);
    double fi = wrap(angle_of(p, x) - th0) / (2 * PI) * nc;
    if (fi < 0) fi += nc;
    double z0 = m->nodes[2], dz = m->nodes[3 * nc + 2] - z0;
    double fj = (x[2] - z0) / dz;
    int i0 = (int)floor(fi), j0 = (int)floor(fj);
    if (j0 < 0 || j0 >= nz - 1) return NAN;
    double s = fi - i0, t = fj - j0, r[4];
    int ii[4] = {i0 % nc, (i0 + 1) % nc, (i0 + 1) % nc, i0 % nc}, jj[4] = {j0, j0, j0 + 1, j0 + 1};
    for (int k = 0; k < 4; k++) {
        const double *q = m->nodes + 3 * ((int64_t)jj[k] * nc + ii[k]);
        r[k] = hypot(q[0] - p->center_x, q[1] - p->center_y);
    }
    return (1 - s) * (1 - t) * r[0] + s * (1 - t) * r[1] + s * t * r[2] + (1 - s) * t * r[3];
}

static void test_no_crossing(void **state) {
    valve_template_params p = defaults();
    const double openings[] = {0.0, 0.25, 0.5, 0.75, 1.0};
    for (int o = 0; o < 5; o++) {
        hg_mesh *m = OK_PTR(valve_template_build(&p, openings[o]));
        for (int k = 1; k <= 3; k++) {
            char name[32];
            snprintf(name, sizeof name, "leaflet%d", k);
            const hg_mesh_set *s = OK_PTR(hg_mesh_find_elset(m, name));
            snprintf(name, sizeof name, "leaflet%d_attached", k);
            const hg_mesh_set *att = OK_PTR(hg_mesh_find_nset(m, name));
            unsigned char *is_att = calloc((size_t)m->n_nodes, 1);
            for (int64_t q = 0; q < att->n; q++) is_att[att->ids[q]] = 1;
            /* leaflet k lies strictly inside the wedge between commissures k and k+1:
             * distance to both bounding half-planes >= a third of the gap (so the leaflets
             * stay apart: they live in disjoint convex wedges) */
            double c0 = (p.rotation_deg + 120.0 * (k - 1)) * PI / 180, c1 = c0 + 2 * PI / 3;
            double worst_side = INFINITY, worst_wall = -INFINITY, worst_att = 0;
            for (int64_t q = 0; q < s->n; q++)
                for (int a = 0; a < 8; a++) {
                    const double *x = m->nodes + 3 * m->elems[8 * s->ids[q] + a];
                    double dx = x[0] - p.center_x, dy = x[1] - p.center_y;
                    double d0 = -sin(c0) * dx + cos(c0) * dy;      /* left of commissure k's plane */
                    double d1 = sin(c1) * dx - cos(c1) * dy;       /* right of commissure k+1's */
                    worst_side = fmin(worst_side, fmin(d0, d1));
                    double rw = wall_inner_radius(m, &p, x), r = hypot(dx, dy);
                    assert_false(isnan(rw));
                    if (is_att[m->elems[8 * s->ids[q] + a]]) worst_att = fmax(worst_att, fabs(r - rw));
                    else worst_wall = fmax(worst_wall, r - rw);
                }
            if (worst_side < p.coaptation_gap / 3)
                fail_msg("opening %.1f leaflet %d: %.3f mm from its wedge's side", openings[o], k, worst_side);
            if (worst_wall > 0.01)
                fail_msg("opening %.1f leaflet %d: a node %.3f mm outside the wall", openings[o], k, worst_wall);
            /* attached nodes sit on the wall's inner faces (up to the chordal error of
             * interpolating radii instead of points) */
            if (worst_att > 0.02)
                fail_msg("opening %.1f leaflet %d: attached node %.3f mm off the wall", openings[o], k, worst_att);
            free(is_att);
        }
        hg_mesh_free(m);
    }
}

static int64_t one_node(const hg_mesh *m, const char *name) {
    const hg_mesh_set *s = hg_mesh_find_nset(m, name);
    if (!s) fail_msg("node set %s missing", name);
    assert_int_equal(s->n, 1);
    return s->ids[0];
}

static void test_landmarks_and_sets(void **state) {
    valve_template_params p = defaults();
    hg_mesh *m = OK_PTR(valve_template_build(&p, 0.0));
    int nu = p.leaflet_nu, nv = p.leaflet_nv, L = p.leaflet_layers;
    int64_t wall_nodes = (int64_t)p.wall_circ * p.wall_axial * (p.wall_layers + 1);
    int64_t leaf_nodes = (int64_t)nu * nv * (L + 1);
    double zmin = INFINITY, zmax = -INFINITY;
    for (int64_t v = 0; v < wall_nodes; v++) {
        zmin = fmin(zmin, m->nodes[3 * v + 2]);
        zmax = fmax(zmax, m->nodes[3 * v + 2]);
    }
    for (int k = 1; k <= 3; k++) {
        char name[32];
        /* commissure k: a wall inner node at its angle and at the top of the hinge curves
         * of the two leaflets meeting there (their attached-edge tips, cut tip_cut short) */
        snprintf(name, sizeof name, "commissure%d", k);
        int64_t c = one_node(m, name);
        assert_true(c < (int64_t)p.wall_circ * p.wall_axial);          /* wall, inner layer */
        const double *xc = m->nodes + 3 * c;
        double ac = (p.rotation_deg + 120.0 * (k - 1)) * PI / 180;
        assert_near(wrap(angle_of(&p, xc) - ac), 0, 1e-9);
        int right = k - 1, left = (k + 1) % 3;   /* leaflet k starts here, leaflet k-1 ends here */
        int64_t tip_r = wall_nodes + right * leaf_nodes + 0, tip_l = wall_nodes + left * leaf_nodes + (nu - 1);
        for (int t = 0; t < 2; t++) {
            const double *x = m->nodes + 3 * (t ? tip_l : tip_r);
            double d = hypot(hypot(x[0] - xc[0], x[1] - xc[1]), x[2] - xc[2]);
            assert_true(d < p.tip_cut + 1.0);
            assert_true(x[2] < xc[2] + 1e-9);    /* the hinge curve tops out at the commissure */
        }
        /* hinge k: leaflet k's attached base node on the sector bisector, the lowest one */
        snprintf(name, sizeof name, "hinge%d", k);
        int64_t h = one_node(m, name);
        int64_t first = wall_nodes + (k - 1) * leaf_nodes;
        assert_true(h >= first && h < first + nu);                      /* attached edge, base */
        assert_near(wrap(angle_of(&p, m->nodes + 3 * h) - (ac + PI / 3)), 0, 0.02);
        for (int i = 0; i < nu; i++) assert_true(m->nodes[3 * (first + i) + 2] >= m->nodes[3 * h + 2] - 1e-9);
        /* commissure above hinge by the commissure height */
        assert_near(xc[2] - m->nodes[3 * h + 2], p.commissure_height, 0.05);
        /* attached nodes and the wall faces under them */
        snprintf(name, sizeof name, "leaflet%d_attached", k);
        assert_int_equal(OK_PTR(hg_mesh_find_nset(m, name))->n, nu * (L + 1));
        snprintf(name, sizeof name, "wall_hinge%d", k);
        const hg_mesh_surface *wh = OK_PTR(hg_mesh_find_surface(m, name));
        const hg_mesh_set *whn = OK_PTR(hg_mesh_find_nset(m, name));
        assert_true(wh->n > 10 && whn->n >= wh->n);
        for (int64_t q = 0; q < whn->n; q++) assert_true(whn->ids[q] < (int64_t)p.wall_circ * p.wall_axial);
        /* surfaces of the leaflet: base = ventricular (face 1), aortic (face 2) */
        const char *sfx[3] = {"base", "ventricular", "aortic"};
        for (int s = 0; s < 3; s++) {
            snprintf(name, sizeof name, "leaflet%d_%s", k, sfx[s]);
            const hg_mesh_surface *sf = OK_PTR(hg_mesh_find_surface(m, name));
            assert_int_equal(sf->n, (int64_t)(nu - 1) * (nv - 1));
            for (int64_t q = 0; q < sf->n; q++) assert_int_equal(sf->face[q], s < 2 ? 1 : 2);
        }
    }
    /* rings: every wall node at the inflow / outflow end */
    const hg_mesh_set *in = OK_PTR(hg_mesh_find_nset(m, "inflow_ring")), *out = OK_PTR(hg_mesh_find_nset(m, "outflow_ring"));
    assert_int_equal(in->n, (int64_t)p.wall_circ * (p.wall_layers + 1));
    assert_int_equal(out->n, in->n);
    for (int64_t q = 0; q < in->n; q++) assert_near(m->nodes[3 * in->ids[q] + 2], zmin, 1e-9);
    for (int64_t q = 0; q < out->n; q++) assert_near(m->nodes[3 * out->ids[q] + 2], zmax, 1e-9);
    /* wall surfaces: base = inner (face 1, lumen side), outer (face 2) */
    const char *ws[3] = {"wall_base", "wall_inner", "wall_outer"};
    for (int s = 0; s < 3; s++) {
        const hg_mesh_surface *sf = OK_PTR(hg_mesh_find_surface(m, ws[s]));
        assert_int_equal(sf->n, (int64_t)p.wall_circ * (p.wall_axial - 1));
        /* the face's nodes are at the inner resp. outer radius: compare one face's centre */
        const int64_t *e = m->elems + 8 * sf->elem[sf->n / 2];
        int o = sf->face[sf->n / 2] == 1 ? 0 : 4;
        double r_face = 0, r_other = 0;
        for (int a = 0; a < 4; a++) {
            r_face += hypot(m->nodes[3 * e[o + a]] - p.center_x, m->nodes[3 * e[o + a] + 1] - p.center_y) / 4;
            r_other += hypot(m->nodes[3 * e[4 - o + a]] - p.center_x, m->nodes[3 * e[4 - o + a] + 1] - p.center_y) / 4;
        }
        if (s < 2) assert_true(r_face < r_other);
        else assert_true(r_face > r_other);
    }
    /* the inner wall split by the hinge curves: a partition of wall_inner, ventricular
     * below the nadirs, aortic above the commissures */
    const hg_mesh_surface *wi = OK_PTR(hg_mesh_find_surface(m, "wall_inner"));
    const hg_mesh_surface *wa = OK_PTR(hg_mesh_find_surface(m, "wall_inner_aortic"));
    const hg_mesh_surface *wv = OK_PTR(hg_mesh_find_surface(m, "wall_inner_ventricular"));
    assert_int_equal(wa->n + wv->n, wi->n);
    assert_true(wa->n > wi->n / 3 && wv->n > wi->n / 10);
    double z_nadir = m->nodes[3 * one_node(m, "hinge1") + 2];
    for (int t = 0; t < 2; t++) {
        const hg_mesh_surface *sf = t ? wv : wa;
        for (int64_t q = 0; q < sf->n; q++) {
            const int64_t *e = m->elems + 8 * sf->elem[q];
            double zc = 0;
            for (int a = 0; a < 4; a++) zc += m->nodes[3 * e[a] + 2] / 4;
            if (t) assert_true(zc < z_nadir + p.commissure_height);
            else assert_true(zc > z_nadir);
        }
    }
    hg_mesh_free(m);
}

static void test_parameters(void **state) {
    valve_template_params p = defaults();
    OK_INT(valve_template_set(&p, "wall_layers=3"));
    OK_INT(valve_template_set(&p, "annulus_radius=11.5"));
    assert_int_equal(p.wall_layers, 3);
    assert_near(p.annulus_radius, 11.5, 0);
    assert_int_equal(valve_template_set(&p, "nonsense=1"), -1);
    assert_non_null(strstr(hg_error(), "nonsense"));
    assert_int_equal(valve_template_set(&p, "wall_layers=2.5"), -1);
    assert_int_equal(valve_template_set(&p, "annulus_radius"), -1);
    assert_int_equal(valve_template_set(&p, "belly=nan"), -1);
    /* a coarser, thicker variant still builds, with the counts it announces */
    OK_INT(valve_template_set(&p, "leaflet_nu=33"));
    OK_INT(valve_template_set(&p, "leaflet_nv=17"));
    hg_mesh *m = OK_PTR(valve_template_build(&p, 0.5));
    int64_t nn, ne;
    valve_template_counts(&p, &nn, &ne);
    assert_int_equal(m->n_nodes, nn);
    assert_int_equal(m->n_elems, ne);
    hg_mesh_free(m);
    /* impossible combinations are refused with a message naming them */
    p = defaults();
    p.stj_height = p.commissure_height - 1;
    assert_null(valve_template_build(&p, 0));
    assert_non_null(strstr(hg_error(), "stj_height"));
    p = defaults();
    p.leaflet_nu = 64;
    assert_null(valve_template_build(&p, 0));
    assert_non_null(strstr(hg_error(), "leaflet_nu"));
    p = defaults();
    assert_null(valve_template_build(&p, 1.5));
    assert_null(valve_template_build(&p, NAN));
    assert_int_equal(valve_template_param_count() > 20, 1);
    assert_string_equal(valve_template_param_at(0)->name, "annulus_radius");
    assert_null(valve_template_param_at(-1));
}

/* ---- the command line ------------------------------------------------------------------ */

/* Run `valve ARGS...` (bin/valve when built, else the command functions in a child), stdout
 * and stderr to files in dir; returns the exit status. */
static int run_valve(const char *dir, char *const args[]) {
    char out[512], err[512];
    snprintf(out, sizeof out, "%s/stdout.txt", dir);
    snprintf(err, sizeof err, "%s/stderr.txt", dir);
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        if (!freopen(out, "w", stdout) || !freopen(err, "w", stderr)) _exit(99);
        if (access("bin/valve", X_OK) == 0) {
            char *argv[32] = {"bin/valve"};
            int n = 1;
            for (int k = 0; args[k] && n < 31; k++) argv[n++] = args[k];
            argv[n] = NULL;
            execv("bin/valve", argv);
            _exit(98);
        }
        int argc = 0;
        while (args[argc]) argc++;
        int rc = !strcmp(args[0], "template") ? cmd_template(argc, (char **)args)
               : !strcmp(args[0], "quality") ? cmd_quality(argc, (char **)args) : 97;
        fflush(stdout);
        fflush(stderr);
        _exit(rc);
    }
    int status = 0;
    waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

static void test_cli_template_and_quality(void **state) {
    char dir[] = "/tmp/hg_test_template_XXXXXX";
    assert_non_null(mkdtemp(dir));
    char outdir[600], path[700], csv[700], log[700];
    snprintf(outdir, sizeof outdir, "%s/meshes", dir);
    assert_int_equal(run_valve(dir, (char *[]){"template", "--out", outdir, "--format", "inp,vtu", NULL}), 0);
    const char *files[4] = {"template_closed.inp", "template_closed.vtu", "template_open.inp", "template_open.vtu"};
    for (int k = 0; k < 4; k++) {
        snprintf(path, sizeof path, "%s/%s", outdir, files[k]);
        hg_mesh *m = hg_mesh_read(path);
        if (!m) fail_msg("%s: %s", path, hg_error());
        assert_int_equal(m->n_elems, 9792);
        if (k % 2 == 0) {   /* .inp keeps the sets */
            assert_non_null(hg_mesh_find_elset(m, "leaflet2"));
            assert_non_null(hg_mesh_find_nset(m, "hinge3"));
            assert_non_null(hg_mesh_find_surface(m, "leaflet1_aortic"));
        }
        hg_mesh_free(m);
    }
    /* quality with a CSV: header, one row per element in file order, component names */
    snprintf(path, sizeof path, "%s/template_open.inp", outdir);
    snprintf(csv, sizeof csv, "%s/q.csv", dir);
    assert_int_equal(run_valve(dir, (char *[]){"quality", path, "--csv", csv, NULL}), 0);
    char *text = OK_PTR(test_slurp(csv, NULL));
    assert_true(!strncmp(text, "element,component,scaled_jacobian,skew\n", 39));
    int rows = 0;
    for (char *c = text; *c; c++) rows += *c == '\n';
    assert_int_equal(rows, 1 + 9792);
    assert_non_null(strstr(text, "\n1,wall,"));
    assert_non_null(strstr(text, "\n9792,leaflet3,"));
    free(text);
    snprintf(log, sizeof log, "%s/stdout.txt", dir);
    text = OK_PTR(test_slurp(log, NULL));
    assert_non_null(strstr(text, "leaflet1"));
    free(text);
    assert_int_equal(run_valve(dir, (char *[]){"quality", path, "--json", NULL}), 0);
    text = OK_PTR(test_slurp(log, NULL));
    assert_non_null(strstr(text, "\"inverted\": 0"));
    assert_non_null(strstr(text, "\"name\": \"wall\""));
    free(text);
    /* errors: bad option -> 2 naming it; missing file -> 1 naming it */
    snprintf(log, sizeof log, "%s/stderr.txt", dir);
    assert_int_equal(run_valve(dir, (char *[]){"template", "--out", outdir, "--state", "ajar", NULL}), 2);
    text = OK_PTR(test_slurp(log, NULL));
    assert_non_null(strstr(text, "--state"));
    free(text);
    assert_int_equal(run_valve(dir, (char *[]){"template", "--out", outdir, "--param", "no_such=1", NULL}), 2);
    assert_int_equal(run_valve(dir, (char *[]){"template", NULL}), 2);
    assert_int_equal(run_valve(dir, (char *[]){"quality", "/nonexistent/valve.inp", NULL}), 1);
    text = OK_PTR(test_slurp(log, NULL));
    assert_non_null(strstr(text, "/nonexistent/valve.inp"));
    free(text);
    assert_int_equal(run_valve(dir, (char *[]){"quality", "--frobnicate", NULL}), 2);
    assert_int_equal(run_valve(dir, (char *[]){"quality", "--help", NULL}), 0);
    /* an intermediate opening, one format */
    assert_int_equal(run_valve(dir, (char *[]){"template", "--out", outdir, "--opening", "0.5", "--format", "vtk", NULL}), 0);
    snprintf(path, sizeof path, "%s/template_opening_0.5.vtk", outdir);
    struct stat st;
    assert_int_equal(stat(path, &st), 0);
    test_sh_ok("rm -rf '%s'", dir);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_counts_and_components),
        cmocka_unit_test(test_same_topology_at_every_opening),
        cmocka_unit_test(test_quality_at_every_opening),
        cmocka_unit_test(test_open_leaflets_as_good_as_closed),
        cmocka_unit_test(test_no_crossing),
        cmocka_unit_test(test_landmarks_and_sets),
        cmocka_unit_test(test_parameters),
        cmocka_unit_test(test_cli_template_and_quality),
    };
    return cmocka_run_group_tests_name("app_template", tests, NULL, NULL);
}
