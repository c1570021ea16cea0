/* The valve-closure analysis (apps/valve/fea_valve.h, `valve fea`): loads on the right
 * surfaces, a coarse template solved by ccx to the full load with stresses that obey the
 * closed-form checks available (Laplace's law for the pressurized wall, the three-fold
 * symmetry of the leaflets, leaflets in tension), the command's usage, its refusal of an
 * inverted mesh, and its failure report when ccx does not finish. */
#include "testutil.h"
#include "test_sys.h"
#include <stdbool.h>
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/fea_valve.h"
#include "apps/valve/template.h"
#include "mesh/fea/fea.h"
#include "mesh/io.h"
#include "mesh/topology.h"
#include "tensor/error.h"

/* The same coarse resolution as `valve fea --coarse`. */
static valve_template_params coarse_params(void) {
    valve_template_params p;
    valve_template_defaults(&p);
    const char *set[] = {"wall_circ=36", "wall_axial=10", "wall_layers=1", "leaflet_nu=13", "leaflet_nv=9"};
    for (int k = 0; k < 5; k++) OK_INT(valve_template_set(&p, set[k]));
    return p;
}

static char *make_dir(void) {
    char *d = strdup("/tmp/hg_app_fea_XXXXXX");
    assert_non_null(mkdtemp(d));
    return d;
}
static int run_cmd(int argc, const char **argv) { return cmd_fea(argc, (char **)argv); }

static void test_loads_on_the_right_faces(void **state) {
    valve_template_params tp = coarse_params();
    hg_mesh *m = OK_PTR(valve_template_build(&tp, 0.0));
    valve_fea_params fp;
    valve_fea_defaults(&fp);
    valve_fea_model vm;
    OK_INT(valve_fea_prepare(m, &fp, &vm));
    /* the wall's lumen faces are split, every face on exactly one side, three-fold symmetric */
    const hg_mesh_surface *inner = OK_PTR(hg_mesh_find_surface(m, "wall_inner"));
    const hg_mesh_surface *a = OK_PTR(hg_mesh_find_surface(m, "fea_wall_aortic"));
    const hg_mesh_surface *v = OK_PTR(hg_mesh_find_surface(m, "fea_wall_ventricular"));
    assert_int_equal(a->n + v->n, inner->n);
    assert_int_equal(a->n % 3, 0);
    assert_int_equal(v->n % 3, 0);
    assert_true(a->n > v->n);   /* sinuses and the tube above them are most of the lumen */
    /* every ventricular face lies below the highest hinge point, and the lowest row of faces
       (inflow tract) is ventricular, the highest (outflow) aortic */
    double zmax_hinge = -INFINITY, zlo = INFINITY, zhi = -INFINITY;
    for (int k = 1; k <= 3; k++) {
        char name[32];
        snprintf(name, sizeof name, "leaflet%d_attached", k);
        const hg_mesh_set *s = OK_PTR(hg_mesh_find_nset(m, name));
        for (int64_t i = 0; i < s->n; i++) zmax_hinge = fmax(zmax_hinge, m->nodes[3 * s->ids[i] + 2]);
    }
    for (int64_t v2 = 0; v2 < m->n_nodes; v2++) {
        zlo = fmin(zlo, m->nodes[3 * v2 + 2]);
        zhi = fmax(zhi, m->nodes[3 * v2 + 2]);
    }
    for (int side = 0; side < 2; side++) {
        const hg_mesh_surface *s = side ? v : a;
        for (int64_t i = 0; i < s->n; i++) {
            int64_t nodes[4];
            assert_int_equal(hg_mesh_face_nodes(m, s->elem[i], s->face[i], nodes), 4);
            double z = 0;
            for (int k = 0; k < 4; k++) z += m->nodes[3 * nodes[k] + 2] / 4;
            if (side) assert_true(z < zmax_hinge);
            if (z < zlo + 1.0) assert_int_equal(side, 1);
            if (z > zhi - 1.0) assert_int_equal(side, 0);
        }
    }
    /* pressures: 16 kPa aortic, 10 kPa ventricular, in MPa; contact between ventricular faces */
    assert_int_equal(vm.model.n_pressures, 8);
    for (int i = 0; i < vm.model.n_pressures; i++) {
        const hg_fea_pressure *p = &vm.model.pressures[i];
        bool aortic = strstr(p->surface, "aortic") != NULL;
        assert_near(p->value, aortic ? 0.016 : 0.010, 1e-15);
    }
    for (int k = 0; k < 3; k++) {
        assert_non_null(strstr(vm.model.contacts[k].slave, "ventricular"));
        assert_non_null(strstr(vm.model.contacts[k].master, "ventricular"));
        assert_string_not_equal(vm.model.contacts[k].slave, vm.model.contacts[k].master);
    }
    /* neo-Hooke from E, nu: mu = 2 C10 = E / (2 (1 + nu)), K = 2 / D1 = E / (3 (1 - 2 nu)) */
    double c10, d1;
    valve_fea_neo_hooke(2.0, 0.45, &c10, &d1);
    assert_near(2 * c10, 2.0 / 2.9, 1e-12);
    assert_near(2 / d1, 2.0 / 0.3, 1e-12);
    hg_mesh_free(m);
}

/* --contact-rim: ventricular faces plus the free edge and the two tips, not the hinge edge */
static void test_contact_rim_surfaces(void **state) {
    valve_template_params tp = coarse_params();
    hg_mesh *m = OK_PTR(valve_template_build(&tp, 0.0));
    valve_fea_params fp;
    valve_fea_defaults(&fp);
    fp.contact_rim = true;
    valve_fea_model vm;
    OK_INT(valve_fea_prepare(m, &fp, &vm));
    int64_t rim = (int64_t)(tp.leaflet_nu - 1) * tp.leaflet_layers + 2 * (int64_t)(tp.leaflet_nv - 1) * tp.leaflet_layers;
    for (int k = 1; k <= 3; k++) {
        char name[64];
        snprintf(name, sizeof name, "fea_leaflet%d_contact", k);
        const hg_mesh_surface *c = OK_PTR(hg_mesh_find_surface(m, name));
        snprintf(name, sizeof name, "leaflet%d_ventricular", k);
        const hg_mesh_surface *v = OK_PTR(hg_mesh_find_surface(m, name));
        assert_int_equal(c->n, v->n + rim);
        assert_string_equal(vm.model.contacts[k - 1].slave, c->name);
    }
    hg_mesh_free(m);
}

static void test_missing_sets_refused(void **state) {
    valve_template_params tp = coarse_params();
    hg_mesh *m = OK_PTR(valve_template_build(&tp, 0.0));
    hg_mesh_set *ring = (hg_mesh_set *)OK_PTR(hg_mesh_find_nset(m, "inflow_ring")); /* rename it */
    free(ring->name);
    ring->name = strdup("renamed");
    valve_fea_params fp;
    valve_fea_defaults(&fp);
    valve_fea_model vm;
    assert_int_equal(valve_fea_prepare(m, &fp, &vm), -1);
    assert_non_null(strstr(hg_error(), "'inflow_ring' missing"));
    hg_mesh_free(m);
}

/* Prepare m's closure deck in folder d (the pre-step on or off; min_inc > 0 replaces the
 * static step's minimum increment), run ccx on it and read its .sta; the run's return value. */
static int run_closure(const char *d, hg_mesh *m, bool prestep, double min_inc, hg_fea_run_result *r,
                       hg_fea_sta *sta) {
    valve_fea_params fp;
    valve_fea_defaults(&fp);
    fp.prestep.on = prestep;
    if (min_inc > 0) fp.step.min_inc = min_inc;
    valve_fea_model vm;
    OK_INT(valve_fea_prepare(m, &fp, &vm));
    char path[512];
    snprintf(path, sizeof path, "%s/valve.inp", d);
    OK_INT(hg_fea_write_deck(m, &vm.model, path));
    int rc = hg_fea_run_ccx(d, "valve", 300, r);
    snprintf(path, sizeof path, "%s/valve.sta", d);
    if (hg_fea_read_sta(path, sta)) fail_msg("%s (ccx's log ends: %s)", hg_error(), r->log_tail);
    return rc;
}

/* The CI-sized case: ccx must converge to the full load in seconds. */
static void test_coarse_valve_closure(void **state) {
    if (!hg_fea_find_ccx()) {
        print_message("ccx (calculix-ccx) not installed: coarse valve closure skipped\n");
        skip();
    }
    valve_template_params tp = coarse_params();
    hg_mesh *m = OK_PTR(valve_template_build(&tp, 0.0));
    char *d = make_dir();
    hg_fea_run_result r;
    hg_fea_sta sta;
    if (run_closure(d, m, false, 0, &r, &sta)) fail_msg("ccx failed: %s\n%s", hg_error(), r.log_tail);
    char path[512];
    assert_near(sta.step_time, 1.0, 1e-9);
    assert_true(sta.n_increments >= 4);
    int64_t ne = m->n_elems;
    double *s1 = malloc((size_t)ne * sizeof *s1);
    double *u = malloc((size_t)m->n_nodes * 3 * sizeof *u);
    snprintf(path, sizeof path, "%s/valve.dat", d);
    double t;
    int64_t np;
    OK_INT(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, &t, &np));
    assert_near(t, 1.0, 1e-9);
    assert_int_equal(np, 8 * ne);   /* every element, 8 points each, at the final time only */
    for (int64_t e = 0; e < ne; e++) assert_true(isfinite(s1[e]));
    OK_INT(hg_fea_read_dat_displacements(path, m, u, &t));
    /* fixed rings do not move */
    const hg_mesh_set *ring = OK_PTR(hg_mesh_find_nset(m, "inflow_ring"));
    for (int64_t i = 0; i < ring->n; i++)
        for (int k = 0; k < 3; k++) assert_near(u[3 * ring->ids[i] + k], 0.0, 1e-12);
    /* leaflets in tension, the three alike (the template is three-fold symmetric) */
    double lmax[3];
    for (int k = 0; k < 3; k++) {
        const hg_mesh_set *s = OK_PTR(hg_mesh_find_elset(m, valve_fea_components[1 + k]));
        double mx = -INFINITY, sum = 0;
        for (int64_t i = 0; i < s->n; i++) {
            mx = fmax(mx, s1[s->ids[i]]);
            sum += s1[s->ids[i]];
        }
        assert_true(sum / (double)s->n > 0);
        lmax[k] = mx;
        /* the paper's range is 100-500 kPa; allow the coarse mesh a factor 4 either way */
        assert_true(mx > 0.025 && mx < 2.0);
    }
    assert_near(lmax[1], lmax[0], 0.01 * lmax[0]);
    assert_near(lmax[2], lmax[0], 0.01 * lmax[0]);
    /* the wall: Laplace's law for a pressurized tube, hoop stress p r / t with the outflow
       radius, bounds its typical stress (the 99th percentile) within a factor 1.5 */
    const hg_mesh_set *wall = OK_PTR(hg_mesh_find_elset(m, "wall"));
    double laplace = 0.016 * (tp.stj_radius + tp.wall_thickness / 2) / tp.wall_thickness;
    double p99 = hg_fea_percentile(s1, wall->ids, wall->n, 99);
    assert_true(p99 > laplace / 1.5 && p99 < laplace * 1.5);
    free(s1);
    free(u);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
    hg_mesh_free(m);
}

/* The coarse open template: leaflets bulging towards the aorta, so the aortic pressure loads
 * their convex side. The static step alone stalls at the snap-through (about 19 % of the load:
 * increments cut back below the minimum, 2e-3 here so that the stall shows within seconds);
 * with the damped dynamic pre-step the same loads carry the leaflets through it, and the
 * static step then converges at the full load from there, with the leaflets in tension and
 * alike. */
static void test_open_valve_needs_damped_prestep(void **state) {
    if (!hg_fea_find_ccx()) {
        print_message("ccx (calculix-ccx) not installed: open valve closure skipped\n");
        skip();
    }
    valve_template_params tp = coarse_params();
    hg_mesh *m = OK_PTR(valve_template_build(&tp, 1.0));
    char *d = make_dir();
    hg_fea_run_result r;
    hg_fea_sta sta;
    (void)run_closure(d, m, false, 2e-3, &r, &sta);
    assert_int_not_equal(r.exit_status, 0);
    assert_int_equal(sta.last_step, 1);
    assert_true(sta.step_time > 0.05 && sta.step_time < 0.5);   /* stalled part-way */

    hg_mesh_free(m);
    m = OK_PTR(valve_template_build(&tp, 1.0));
    (void)run_closure(d, m, true, 2e-3, &r, &sta);
    if (r.exit_status) fail_msg("ccx failed with the damped pre-step: %s", r.log_tail);
    assert_int_equal(sta.last_step, 2);
    assert_true(sta.n_increments > sta.n_increments_last);   /* the pre-step's increments */
    assert_near(sta.step_time, 1.0, 1e-9);
    assert_near(sta.total_time, 1.1, 1e-9);                  /* pre-step 0.1 s + static 1 */
    int64_t ne = m->n_elems;
    double *s1 = malloc((size_t)ne * sizeof *s1);
    char path[512];
    snprintf(path, sizeof path, "%s/valve.dat", d);
    double t;
    int64_t np;
    OK_INT(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, &t, &np));
    assert_near(t, 1.1, 1e-9);   /* only the static step prints */
    assert_int_equal(np, 8 * ne);
    double lmean[3];
    for (int k = 0; k < 3; k++) {
        const hg_mesh_set *s = OK_PTR(hg_mesh_find_elset(m, valve_fea_components[1 + k]));
        double sum = 0;
        for (int64_t i = 0; i < s->n; i++) sum += s1[s->ids[i]];
        lmean[k] = sum / (double)s->n;
        assert_true(lmean[k] > 0.05 && lmean[k] < 2.0);   /* in tension, MPa */
    }
    assert_near(lmean[1], lmean[0], 0.02 * lmean[0]);
    assert_near(lmean[2], lmean[0], 0.02 * lmean[0]);
    free(s1);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
    hg_mesh_free(m);
}

static void test_cmd_usage_and_deck(void **state) {
    assert_int_equal(run_cmd(2, (const char *[]){"fea", "--help"}), CLI_OK);
    assert_int_equal(run_cmd(1, (const char *[]){"fea"}), CLI_USAGE);
    assert_int_equal(run_cmd(3, (const char *[]){"fea", "--coarse", "--bogus"}), CLI_USAGE);
    assert_int_equal(run_cmd(5, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--template"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--elem", "C3D20"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--time-limit", "-1"}), CLI_USAGE);
    char *d = make_dir();
    assert_int_equal(run_cmd(7, (const char *[]){"fea", "--coarse", "--out", d, "--no-run", "--elem", "C3D8"}), CLI_OK);
    char path[512];
    snprintf(path, sizeof path, "%s/valve_closure.inp", d);
    FILE *f = fopen(path, "r");
    assert_non_null(f);
    char line[512];
    int found = 0;
    while (fgets(line, sizeof line, f)) {
        if (strstr(line, "*ELEMENT, TYPE=C3D8,") || strstr(line, "*ELEMENT, TYPE=C3D8\n")) found |= 1;
        if (strstr(line, "*TIE, NAME=FEA_TIE3")) found |= 2;
        if (strstr(line, "leaflet3_ventricular, leaflet1_ventricular")) found |= 4;
        if (strstr(line, "fea_wall_aortic, P, 0.016")) found |= 8;
        if (strstr(line, "fea_wall_ventricular, P, 0.01")) found |= 16;
        if (strstr(line, "*STEP, NLGEOM")) found |= 32;
        if (strstr(line, "*FRICTION")) found |= 64;   /* the default leaflet-leaflet friction */
    }
    fclose(f);
    assert_int_equal(found, 127);
    /* --friction 0: frictionless contact */
    assert_int_equal(run_cmd(7, (const char *[]){"fea", "--coarse", "--out", d, "--no-run", "--friction", "0"}), CLI_OK);
    assert_non_null(f = fopen(path, "r"));
    found = 0;
    while (fgets(line, sizeof line, f)) found |= strstr(line, "*FRICTION") != NULL;
    fclose(f);
    assert_int_equal(found, 0);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--friction", "-1"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--stick-slope", "0"}), CLI_USAGE);
    /* --static-only: one step, the static one, and no damping */
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", d, "--no-run", "--static-only"}), CLI_OK);
    assert_non_null(f = fopen(path, "r"));
    int n_step = 0, n_dynamic = 0, order = 0;
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, "*STEP", 5)) n_step++;
        if (!strncmp(line, "*DYNAMIC", 8) || !strncmp(line, "*DAMPING", 8) || !strncmp(line, "*AMPLITUDE", 10))
            n_dynamic++;
        if (!strncmp(line, "*STATIC", 7) && n_step == 1) order |= 1;
    }
    fclose(f);
    assert_int_equal(n_step, 1);
    assert_int_equal(n_dynamic, 0);
    assert_int_equal(order, 1);
    /* the default: densities, damping before the first step, the dynamic step with the loads,
       then the static one; --damped-prestep and a --retry-hold (used only at a run's failed
       hand-over) write the same deck */
    assert_int_equal(run_cmd(5, (const char *[]){"fea", "--coarse", "--out", d, "--no-run"}), CLI_OK);
    assert_non_null(f = fopen(path, "r"));
    int n_density = 0;
    n_step = order = 0;
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, "*DENSITY", 8)) n_density++;
        if (!strncmp(line, "*DAMPING, ALPHA=", 16) && n_step == 0) order |= 1;
        if (!strncmp(line, "*AMPLITUDE, NAME=FEA_PRESTEP", 28) && n_step == 0) order |= 32;
        if (!strncmp(line, "*DSLOAD, AMPLITUDE=FEA_PRESTEP", 30) && n_step == 1) order |= 64;
        if (!strncmp(line, "*STEP", 5)) n_step++;
        if (!strncmp(line, "*DYNAMIC, ALPHA=-0.3", 20) && n_step == 1) order |= 2;
        if (!strncmp(line, "fea_wall_aortic, P, 0.016", 25)) order |= n_step == 1 ? 4 : 8;
        if (!strncmp(line, "*STATIC", 7) && n_step == 2) order |= 16;
    }
    fclose(f);
    assert_int_equal(n_step, 2);
    assert_int_equal(n_density, 4);
    assert_int_equal(order, 127);
    char *deck_default = OK_PTR(test_slurp_text(path));
    const char *same_deck[2][2] = {{"--damped-prestep", NULL}, {"--retry-hold", "0.3"}};
    for (int k = 0; k < 2; k++) {
        assert_int_equal(run_cmd(same_deck[k][1] ? 7 : 6, (const char *[]){"fea", "--coarse", "--out", d, "--no-run",
                                                                           same_deck[k][0], same_deck[k][1]}),
                         CLI_OK);
        char *deck = OK_PTR(test_slurp_text(path));
        assert_string_equal(deck, deck_default);
        free(deck);
    }
    free(deck_default);
    assert_int_equal(run_cmd(7, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--retry-hold", "0.1",
                                                 "--static-only"}), CLI_USAGE);
    const char *bad_hold[] = {"-0.1", "nan", "101", "0.1s"};
    for (int k = 0; k < 4; k++)
        assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--retry-hold", bad_hold[k]}),
                         CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--static-only", "--damped-prestep"}),
                     CLI_USAGE);
    assert_int_equal(run_cmd(7, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--prestep-hold", "0.2",
                                                 "--static-only"}), CLI_USAGE);
    assert_int_equal(run_cmd(5, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--state"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--prestep-damping", "0"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--prestep-hold", "-1"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--prestep-hold", "nan"}), CLI_USAGE);
    const char *bad_tol[] = {"0", "1", "-0.02", "nan", "0.02x"};
    for (int k = 0; k < 5; k++)
        assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--correction-tol", bad_tol[k]}),
                         CLI_USAGE);
    /* a hold: the amplitude's third point, and the dynamic step's period covers it */
    assert_int_equal(run_cmd(9, (const char *[]){"fea", "--coarse", "--out", d, "--no-run", "--prestep-hold", "0.3",
                                                 "--prestep-damping", "1e5"}), CLI_OK);
    assert_non_null(f = fopen(path, "r"));
    order = 0;
    while (fgets(line, sizeof line, f)) {
        if (!strcmp(line, "0., 0., 0.1, 1., 0.4, 1.\n")) order |= 1;
        if (!strcmp(line, "*DAMPING, ALPHA=100000, BETA=0\n")) order |= 2;
        if (!strncmp(line, "0.002, 0.4, ", 12)) order |= 4;
    }
    fclose(f);
    assert_int_equal(order, 7);
    /* the looser correction criterion: in the static step only (the pre-step keeps ccx's) */
    assert_int_equal(run_cmd(8, (const char *[]){"fea", "--coarse", "--out", d, "--no-run", "--correction-tol", "0.02",
                                                 "--damped-prestep"}), CLI_OK);
    assert_non_null(f = fopen(path, "r"));
    n_step = 0, order = 0;
    char prev[sizeof line] = "";
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, "*STEP", 5)) n_step++;
        if (!strcmp(line, "*CONTROLS, PARAMETERS=FIELD, FIELD=DISPLACEMENT\n")) order |= n_step == 2 ? 1 : 2;
        if (!strcmp(line, "0.005, 0.02\n") && !strncmp(prev, "*CONTROLS", 9)) order |= 4;
        snprintf(prev, sizeof prev, "%s", line);
    }
    fclose(f);
    assert_int_equal(order, 5);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", "/tmp/x", "--state", "ajar"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "m.inp", "--out", "/tmp/x", "--state", "open"}), CLI_USAGE);
    /* no run: no results */
    snprintf(path, sizeof path, "%s/valve_closure.dat", d);
    assert_int_equal(access(path, F_OK), -1);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
}

static void test_cmd_refuses_inverted_mesh(void **state) {
    valve_template_params tp = coarse_params();
    hg_mesh *m = OK_PTR(valve_template_build(&tp, 0.0));
    const hg_mesh_set *l2 = OK_PTR(hg_mesh_find_elset(m, "leaflet2"));
    int64_t e = l2->ids[5];
    int64_t *c = &m->elems[8 * e];
    for (int a = 0; a < 4; a++) { int64_t t = c[a]; c[a] = c[a + 4]; c[a + 4] = t; }
    char *d = make_dir();
    char path[512], want[64];
    snprintf(path, sizeof path, "%s/inverted.inp", d);
    OK_INT(hg_mesh_write_inp(m, path, NULL));
    assert_int_equal(run_cmd(5, (const char *[]){"fea", path, "--out", d, "--no-run"}), CLI_FAIL);
    snprintf(want, sizeof want, "element %lld (leaflet2)", (long long)e + 1);
    if (!strstr(hg_error(), want)) fail_msg("message '%s' does not name %s", hg_error(), want);
    snprintf(path, sizeof path, "%s/valve_closure.inp", d);
    assert_int_equal(access(path, F_OK), -1);   /* no deck for a refused mesh */
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
    hg_mesh_free(m);
}

/* ccx stopped by the time limit: a failure report and exit status 1, no stress table. */
static void test_cmd_reports_failed_run(void **state) {
    if (!hg_fea_find_ccx()) {
        print_message("ccx (calculix-ccx) not installed: failure report test skipped\n");
        skip();
    }
    char *d = make_dir();
    assert_int_equal(run_cmd(6, (const char *[]){"fea", "--coarse", "--out", d, "--time-limit", "0.2"}), CLI_FAIL);
    assert_non_null(strstr(hg_error(), "time limit"));
    char path[512];
    snprintf(path, sizeof path, "%s/valve_closure_report.txt", d);
    assert_int_equal(access(path, F_OK), -1);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_loads_on_the_right_faces),
        cmocka_unit_test(test_contact_rim_surfaces),
        cmocka_unit_test(test_missing_sets_refused),
        cmocka_unit_test(test_coarse_valve_closure),
        cmocka_unit_test(test_open_valve_needs_damped_prestep),
        cmocka_unit_test(test_cmd_usage_and_deck),
        cmocka_unit_test(test_cmd_refuses_inverted_mesh),
        cmocka_unit_test(test_cmd_reports_failed_run),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
