/* Synthetic phantoms: determinism per seed, image and ground truth agree (the maps invert each
 * other at every node; intensities at the ground truth's wall / leaflets / lumen / tissue are
 * those tissues'), landmarks are node positions, calcium is bright, the data set command
 * writes the manifest and splits and the same bytes every run, and `prep` maps a phantom
 * into the template frame with transforms that lead back to the scanner. */
#include "testutil.h"
#include "test_sys.h"
#include <cjson/cJSON.h>
#include <omp.h>
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/phantom.h"
#include "mesh/io.h"
#include "mesh/image/preprocess.h"
#include "mesh/image/render.h"
#include "mesh/topology.h"

/* Smaller and coarser than the defaults, to keep the tests fast (seconds, also under ASan). */
static phantom_config small_config(void) {
    phantom_config c;
    phantom_default_config(&c);
    c.size = 48;         /* the template (about 40 mm across with sinuses) still fits */
    c.supersample = 2;
    c.label_cell = 0.25;
    return c;
}
/* For what does not look at the image's content (determinism, files): tinier still. */
static phantom_config tiny_config(void) {
    phantom_config c = small_config();
    c.size = 24;
    c.supersample = 1;
    c.label_cell = 0.4;
    return c;
}

static void test_deterministic_per_seed(void **state) {
    phantom_config c = tiny_config();
    phantom_case a, b, d;
    OK_INT(phantom_generate(&c, 77, &a));
    OK_INT(phantom_generate(&c, 77, &b));
    OK_INT(phantom_generate(&c, 78, &d));
    size_t nv = (size_t)(24 * 24 * 24);
    assert_memory_equal(a.image->data, b.image->data, nv * sizeof(float));
    assert_int_equal(a.gt->n_nodes, b.gt->n_nodes);
    assert_memory_equal(a.gt->nodes, b.gt->nodes, sizeof(double) * 3 * (size_t)a.gt->n_nodes);
    assert_memory_equal(a.landmarks, b.landmarks, sizeof a.landmarks);
    assert_true(a.opening == b.opening);
    char *ja = phantom_case_json(&a), *jb = phantom_case_json(&b), *jd = phantom_case_json(&d);
    assert_string_equal(ja, jb);
    assert_string_not_equal(ja, jd);
    free(ja); free(jb); free(jd);
    assert_true(memcmp(a.image->data, d.image->data, nv * sizeof(float)) != 0);
    assert_true(memcmp(a.gt->nodes, d.gt->nodes, sizeof(double) * 3 * (size_t)a.gt->n_nodes) != 0);
    assert_true(a.opening != d.opening);
    /* the thread count does not change a case */
    int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    phantom_case e;
    OK_INT(phantom_generate(&c, 77, &e));
    omp_set_num_threads(threads);
    assert_memory_equal(a.image->data, e.image->data, nv * sizeof(float));
    assert_memory_equal(a.gt->nodes, e.gt->nodes, sizeof(double) * 3 * (size_t)a.gt->n_nodes);
    phantom_case_free(&a); phantom_case_free(&b); phantom_case_free(&d); phantom_case_free(&e);
    /* per-case seeds: distinct, and a pure function of (seed, index) */
    assert_true(phantom_case_seed(1, 0) != phantom_case_seed(1, 1));
    assert_true(phantom_case_seed(1, 0) != phantom_case_seed(2, 0));
    assert_true(phantom_case_seed(9, 5) == phantom_case_seed(9, 5));
}

/* Mean image value over points (n, 3) in world mm. */
static double mean_at(const hg_volume *v, const double *pts, int64_t n) {
    double s = 0;
    int64_t used = 0;
    for (int64_t t = 0; t < n; t++) {
        double x = hg_volume_sample_world(v, pts + 3 * t, NAN);
        if (x == x) { s += x; used++; }
    }
    return used ? s / used : NAN;
}

/* Element centroids of an element set of m, (n, 3), malloc'd. */
static double *centroids(const hg_mesh *m, const char *set, int64_t *n) {
    const hg_mesh_set *s = hg_mesh_find_elset(m, set);
    if (!s) { fail_msg("no elset %s", set); return NULL; }
    double *c = calloc((size_t)s->n * 3, sizeof(double));
    for (int64_t t = 0; t < s->n; t++)
        for (int a = 0; a < 8; a++)
            for (int d = 0; d < 3; d++) c[3 * t + d] += m->nodes[3 * m->elems[8 * s->ids[t] + a] + d] / 8;
    *n = s->n;
    return c;
}

static void test_ground_truth_matches_image(void **state) {
    phantom_config c = small_config();
    c.calc_max = 0; /* calcium would bias the leaflet means */
    double lumen_sum = 0, wall_sum = 0, leaf_sum = 0, tissue_sum = 0;
    const int n_cases = 2;
    for (int cs = 0; cs < n_cases; cs++) {
        phantom_case pc;
        OK_INT(phantom_generate(&c, 100 + cs, &pc));
        /* the maps invert each other at every node: image and mesh agree exactly */
        double worst = 0, moved = 0;
        for (int64_t n = 0; n < pc.gt->n_nodes; n++) {
            double p[3];
            phantom_world_to_template(&pc, pc.gt->nodes + 3 * n, p);
            for (int d = 0; d < 3; d++) {
                worst = fmax(worst, fabs(p[d] - pc.template_mesh->nodes[3 * n + d]));
                moved = fmax(moved, fabs(pc.gt->nodes[3 * n + d] - pc.template_mesh->nodes[3 * n + d]));
            }
        }
        assert_true(worst < 1e-9);
        assert_true(moved > 1.0); /* the deformation and jitter really move things */
        /* landmarks are the nodes of the template's landmark sets, moved */
        for (int l = 0; l < PHANTOM_N_LANDMARKS; l++) {
            const hg_mesh_set *ns = hg_mesh_find_nset(pc.gt, phantom_landmark_names[l]);
            assert_non_null(ns);
            assert_int_equal(pc.landmark_nodes[l], ns->ids[0]);
            for (int d = 0; d < 3; d++) assert_true(pc.landmarks[l][d] == pc.gt->nodes[3 * ns->ids[0] + d]);
        }
        /* same topology and sets as the template */
        assert_int_equal(pc.gt->n_elems, pc.template_mesh->n_elems);
        assert_memory_equal(pc.gt->elems, pc.template_mesh->elems, sizeof(int64_t) * 8 * (size_t)pc.gt->n_elems);
        /* intensities at the ground truth */
        int64_t nw, nl;
        double *wc = centroids(pc.gt, "wall", &nw);
        double wall = mean_at(pc.image, wc, nw);
        free(wc);
        double leaf = 0;
        for (int k = 1; k <= 3; k++) {
            char name[32];
            snprintf(name, sizeof name, "leaflet%d", k);
            double *lc = centroids(pc.gt, name, &nl);
            leaf += mean_at(pc.image, lc, nl) / 3;
            free(lc);
        }
        /* lumen: on the axis above the leaflets (between the commissures and the outflow end);
         * tissue: well outside the sinuses. Both placed in template space, moved forward. */
        double nadir = (pc.template_mesh->nodes[3 * pc.landmark_nodes[3] + 2] + pc.template_mesh->nodes[3 * pc.landmark_nodes[4] + 2] +
                        pc.template_mesh->nodes[3 * pc.landmark_nodes[5] + 2]) / 3;
        double lum_pts[3 * 5], tis_pts[3 * 8];
        for (int t = 0; t < 5; t++) {
            double p[3] = {pc.center[0] + (t - 2) * 1.5, pc.center[1], nadir + pc.tp.stj_height + 1.0};
            OK_INT(phantom_template_to_world(&pc, p, lum_pts + 3 * t));
        }
        for (int t = 0; t < 8; t++) {
            double r = pc.tp.annulus_radius + pc.tp.sinus_bulge + pc.tp.wall_thickness + 5, a = t * M_PI / 4;
            double p[3] = {pc.center[0] + r * cos(a), pc.center[1] + r * sin(a), nadir + 8};
            OK_INT(phantom_template_to_world(&pc, p, tis_pts + 3 * t));
        }
        double lumen = mean_at(pc.image, lum_pts, 5), tissue = mean_at(pc.image, tis_pts, 8);
        /* the wall's base surface (lumen side) and outer surface are the edges of the wall
         * band: halfway between the plateaus on either side */
        double edge[2];
        const char *surf_names[2] = {"wall_base", "wall_outer"};
        for (int e = 0; e < 2; e++) {
            const hg_mesh_surface *ws = hg_mesh_find_surface(pc.gt, surf_names[e]);
            assert_non_null(ws);
            int64_t ns_n;
            int64_t *ids = OK_PTR(hg_mesh_surface_nodes(pc.gt, ws, &ns_n));
            double *pts = malloc(sizeof(double) * 3 * (size_t)ns_n);
            for (int64_t t = 0; t < ns_n; t++) memcpy(pts + 3 * t, pc.gt->nodes + 3 * ids[t], sizeof(double[3]));
            edge[e] = mean_at(pc.image, pts, ns_n);
            free(pts);
            free(ids);
        }
        print_message("case %d: lumen %.3f wall %.3f leaflets %.3f tissue %.3f, wall inner edge %.3f outer edge %.3f "
                      "(opening %.2f)\n", cs, lumen, wall, leaf, tissue, edge[0], edge[1], pc.opening);
        double lumen_level = (pc.hu_lumen + 100) / 800, wall_level = (150 + 100) / 800.0;
        assert_near(edge[0], (lumen_level + wall_level) / 2, 0.05);
        assert_true(edge[1] < wall - 0.05 && edge[1] > tissue + 0.05);
        lumen_sum += lumen; wall_sum += wall; leaf_sum += leaf; tissue_sum += tissue;
        /* per case: the ordering that lets a network see the structures */
        assert_true(lumen > wall + 0.12);
        assert_true(wall > tissue + 0.1);
        assert_true(leaf < lumen - 0.05);     /* thin, low contrast, but darker than blood */
        assert_true(leaf > tissue + 0.1);
        phantom_case_free(&pc);
    }
    /* and the levels are those of the HU model, windowed (-100..700 HU) */
    double w = 800;
    assert_near(lumen_sum / n_cases, (350 + 100) / w, 0.08);
    assert_near(wall_sum / n_cases, (150 + 100) / w, 0.1);
    assert_near(tissue_sum / n_cases, (-70 + 100) / w, 0.05);
}

static void test_calcium_is_bright(void **state) {
    phantom_config c = tiny_config();
    c.size = 36;        /* the spots sit within about 16 mm of the centre */
    c.calc_max = 8;
    c.calc_radius_lo = 1.2;
    int seen = 0;
    for (uint64_t seed = 1; seed < 6 && seen < 2; seed++) {
        phantom_case pc;
        OK_INT(phantom_generate(&c, seed, &pc));
        for (int s = 0; s < pc.n_calc; s++) {
            double x[3];
            OK_INT(phantom_template_to_world(&pc, pc.calc[s], x));
            double v = hg_volume_sample_world(pc.image, x, NAN);
            if (v != v) continue;
            assert_true(v > 0.75); /* above any soft tissue or blood */
            seen++;
        }
        phantom_case_free(&pc);
    }
    assert_true(seen >= 1);
}

static void test_bad_config(void **state) {
    phantom_config c = small_config();
    phantom_case pc;
    c.size = 2;
    assert_int_equal(phantom_generate(&c, 1, &pc), -1);
    assert_non_null(strstr(hg_error(), "size"));
    c = small_config();
    c.window_hi = c.window_lo;
    assert_int_equal(phantom_generate(&c, 1, &pc), -1);
    assert_non_null(strstr(hg_error(), "window"));
}

/* With every tissue at 0 HU but the leaflets at 1000 HU and no blur, noise or calcium, the
 * image is the leaflets' partial-volume fraction: its integral must be the ground truth
 * leaflets' volume (sum of their hexes, each split into 6 tets). */
static double tet_volume(const double *a, const double *b, const double *c, const double *d) {
    double u[3], v[3], w[3];
    for (int q = 0; q < 3; q++) { u[q] = b[q] - a[q]; v[q] = c[q] - a[q]; w[q] = d[q] - a[q]; }
    return (u[0] * (v[1] * w[2] - v[2] * w[1]) - u[1] * (v[0] * w[2] - v[2] * w[0]) + u[2] * (v[0] * w[1] - v[1] * w[0])) / 6;
}

static void test_partial_volume_matches_gt_volume(void **state) {
    phantom_config c = small_config();
    c.label_cell = 0.15;
    c.noise_hu = 0; c.blur_mm = 0; c.calc_max = 0;
    c.hu_lumen = 0; c.hu_lumen_spread = 0; c.hu_tissue = 0; c.hu_tissue_spread = 0; c.hu_wall = 0;
    c.hu_leaflet = 1000; c.window_lo = 0; c.window_hi = 1000;
    static const int tets[6][4] = {{0, 1, 2, 6}, {0, 2, 3, 6}, {0, 3, 7, 6}, {0, 7, 4, 6}, {0, 4, 5, 6}, {0, 5, 1, 6}};
    for (uint64_t seed = 40; seed < 41; seed++) {
        phantom_case pc;
        OK_INT(phantom_generate(&c, seed, &pc));
        double gt = 0;
        for (int k = 1; k <= 3; k++) {
            char name[32];
            snprintf(name, sizeof name, "leaflet%d", k);
            const hg_mesh_set *s = hg_mesh_find_elset(pc.gt, name);
            for (int64_t t = 0; t < s->n; t++) {
                const int64_t *en = pc.gt->elems + 8 * s->ids[t];
                for (int q = 0; q < 6; q++)
                    gt += tet_volume(pc.gt->nodes + 3 * en[tets[q][0]], pc.gt->nodes + 3 * en[tets[q][1]],
                                     pc.gt->nodes + 3 * en[tets[q][2]], pc.gt->nodes + 3 * en[tets[q][3]]);
            }
        }
        double img = hg_volume_integral(pc.image);
        print_message("seed %llu: leaflet volume %.1f mm^3 in the image, %.1f in the ground truth\n",
                      (unsigned long long)seed, img, gt);
        assert_true(gt > 100);
        assert_near(img / gt, 1.0, 0.03);
        phantom_case_free(&pc);
    }
}

/* ---- the commands ---------------------------------------------------------------- */
static char tmpdir[256];

static int setup_dir(void **state) {
    snprintf(tmpdir, sizeof tmpdir, "/tmp/hg_test_phantom_XXXXXX");
    return mkdtemp(tmpdir) ? 0 : -1;
}
static int teardown_dir(void **state) { return test_rm_rf(tmpdir); }

static void test_phantoms_command(void **state) {
    char out1[512], out2[512];
    snprintf(out1, sizeof out1, "%s/a", tmpdir);
    snprintf(out2, sizeof out2, "%s/b", tmpdir);
    const char *args1[] = {"phantoms", "--out", out1, "--n", "3", "--seed", "5", "--split", "1,1,1", "--size", "24",
                           "--supersample", "1", "--label-cell", "0.4"};
    assert_int_equal(test_call(cmd_phantoms, 15, args1), 0);
    /* the same data set again, on one thread, elsewhere: the same bytes */
    int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    const char *args2[] = {"phantoms", "--out", out2, "--n", "3", "--seed", "5", "--split", "1,1,1", "--size", "24",
                           "--supersample", "1", "--label-cell", "0.4"};
    assert_int_equal(test_call(cmd_phantoms, 15, args2), 0);
    omp_set_num_threads(threads);
    for (int i = 0; i < 3; i++)
        for (int f = 0; f < phantom_n_files; f++) {
            char p1[1024], p2[1024];
            snprintf(p1, sizeof p1, "%s/case_%04d/%s", out1, i, phantom_files[f]);
            snprintf(p2, sizeof p2, "%s/case_%04d/%s", out2, i, phantom_files[f]);
            size_t n1 = 0, n2 = 0;
            char *b1 = test_slurp(p1, &n1), *b2 = test_slurp(p2, &n2);
            if (!b1 || !b2) fail_msg("missing %s or %s", p1, p2);
            assert_true(n1 == n2 && n1 > 0);
            if (memcmp(b1, b2, n1)) fail_msg("%s differs between runs", phantom_files[f]);
            free(b1); free(b2);
        }
    /* manifest: cases, seeds, splits, files */
    char mp[1024];
    snprintf(mp, sizeof mp, "%s/manifest.json", out1);
    char *txt = OK_PTR(test_slurp(mp, NULL));
    cJSON *m = OK_PTR(cJSON_Parse(txt));
    free(txt);
    assert_int_equal(cJSON_GetObjectItem(m, "n")->valueint, 3);
    cJSON *cases = cJSON_GetObjectItem(m, "cases"), *splits = cJSON_GetObjectItem(m, "splits");
    assert_int_equal(cJSON_GetArraySize(cases), 3);
    assert_string_equal(cJSON_GetArrayItem(cJSON_GetObjectItem(splits, "train"), 0)->valuestring, "case_0000");
    assert_string_equal(cJSON_GetArrayItem(cJSON_GetObjectItem(splits, "val"), 0)->valuestring, "case_0001");
    assert_string_equal(cJSON_GetArrayItem(cJSON_GetObjectItem(splits, "test"), 0)->valuestring, "case_0002");
    assert_int_equal(cJSON_GetArraySize(cJSON_GetObjectItem(m, "files")), phantom_n_files);
    cJSON *c1 = cJSON_GetArrayItem(cases, 1);
    char want_seed[32];
    snprintf(want_seed, sizeof want_seed, "%llu", (unsigned long long)phantom_case_seed(5, 1));
    assert_string_equal(cJSON_GetObjectItem(c1, "seed")->valuestring, want_seed);
    assert_string_equal(cJSON_GetObjectItem(c1, "split")->valuestring, "val");
    /* the files hold the case: image read back = generated image; GT mesh and landmarks */
    phantom_config c = tiny_config(); /* what the flags above ask for */
    phantom_case pc;
    OK_INT(phantom_generate(&c, phantom_case_seed(5, 1), &pc));
    assert_near(cJSON_GetObjectItem(c1, "opening")->valuedouble, pc.opening, 1e-12);
    cJSON_Delete(m);
    char p[1024];
    snprintf(p, sizeof p, "%s/case_0001/image.nii.gz", out1);
    hg_volume *img = OK_PTR(hg_volume_read_nifti(p));
    assert_int_equal(img->nx, 24);
    assert_memory_equal(img->data, pc.image->data, sizeof(float) * 24 * 24 * 24);
    for (int r = 0; r < 4; r++)
        for (int k = 0; k < 4; k++) assert_near(img->affine[r][k], pc.image->affine[r][k], 1e-6);
    hg_volume_free(img);
    snprintf(p, sizeof p, "%s/case_0001/gt_mesh.inp", out1);
    hg_mesh *gt = OK_PTR(hg_mesh_read_inp(p));
    assert_int_equal(gt->n_nodes, pc.gt->n_nodes);
    assert_int_equal(gt->n_elems, pc.gt->n_elems);
    for (int64_t t = 0; t < 3 * gt->n_nodes; t++) assert_near(gt->nodes[t], pc.gt->nodes[t], 1e-6);
    assert_non_null(hg_mesh_find_nset(gt, "commissure1"));
    hg_mesh_free(gt);
    snprintf(p, sizeof p, "%s/case_0001/gt_leaflet2.vtk", out1);
    hg_mesh *surf = OK_PTR(hg_mesh_read_vtk(p));
    assert_true(surf->n_elems > 100);
    /* every surface vertex is a GT node of leaflet 2 */
    for (int64_t s = 0; s < surf->n_nodes; s += 37) {
        double best = INFINITY;
        for (int64_t n = 0; n < pc.gt->n_nodes; n++) {
            double d2 = 0;
            for (int d = 0; d < 3; d++) d2 += pow(surf->nodes[3 * s + d] - pc.gt->nodes[3 * n + d], 2);
            best = fmin(best, d2);
        }
        assert_true(sqrt(best) < 1e-5);
    }
    hg_mesh_free(surf);
    snprintf(p, sizeof p, "%s/case_0001/landmarks.json", out1);
    txt = OK_PTR(test_slurp(p, NULL));
    cJSON *lj = OK_PTR(cJSON_Parse(txt));
    free(txt);
    cJSON *h2 = cJSON_GetObjectItem(cJSON_GetObjectItem(cJSON_GetObjectItem(lj, "landmarks"), "hinge2"), "xyz");
    for (int d = 0; d < 3; d++) assert_near(cJSON_GetArrayItem(h2, d)->valuedouble, pc.landmarks[4][d], 1e-9);
    cJSON_Delete(lj);
    /* no temporaries left behind */
    snprintf(p, sizeof p, "%s/case_0001.tmp", out1);
    assert_int_not_equal(access(p, F_OK), 0);
    phantom_case_free(&pc);
    /* usage errors */
    const char *bad_split[] = {"phantoms", "--out", out1, "--n", "3", "--split", "1,1,2"};
    assert_int_equal(test_call(cmd_phantoms, 7, bad_split), CLI_USAGE);
    const char *no_out[] = {"phantoms", "--n", "3"};
    assert_int_equal(test_call(cmd_phantoms, 3, no_out), CLI_USAGE);
    const char *help[] = {"phantoms", "--help"};
    assert_int_equal(test_call(cmd_phantoms, 2, help), CLI_OK);
}

static void test_prep_command(void **state) {
    /* a phantom is a "scan"; prep aligns its commissures onto the template's */
    phantom_config c = small_config();
    phantom_case pc;
    OK_INT(phantom_generate(&c, 321, &pc));
    char dir[512], img[600], out[600], tj[600], lmp[600];
    snprintf(dir, sizeof dir, "%s/prep_case", tmpdir);
    OK_INT(phantom_save(&pc, dir));
    snprintf(img, sizeof img, "%s/image.nii.gz", dir);
    snprintf(lmp, sizeof lmp, "%s/landmarks.json", dir);
    snprintf(out, sizeof out, "%s/prepped.nii.gz", tmpdir);
    snprintf(tj, sizeof tj, "%s/prepped.transform.json", tmpdir);
    const char *args[] = {"prep", img, "--landmarks", lmp, "--out", out, "--window", "0,1", "--size", "40"};
    assert_int_equal(test_call(cmd_prep, 10, args), 0);
    hg_volume *o = OK_PTR(hg_volume_read_nifti(out));
    assert_int_equal(o->nx, 40);
    char *txt = OK_PTR(test_slurp(tj, NULL));
    cJSON *t = OK_PTR(cJSON_Parse(txt));
    free(txt);
    double v2s[4][4], s2a[4][4];
    cJSON *a = cJSON_GetObjectItem(t, "voxel_to_scanner"), *b = cJSON_GetObjectItem(t, "scanner_to_aligned");
    for (int r = 0; r < 4; r++)
        for (int k = 0; k < 4; k++) {
            v2s[r][k] = cJSON_GetArrayItem(cJSON_GetArrayItem(a, r), k)->valuedouble;
            s2a[r][k] = cJSON_GetArrayItem(cJSON_GetArrayItem(b, r), k)->valuedouble;
        }
    cJSON_Delete(t);
    /* the scan's commissures land on the template's frame: centroid onto the template's */
    double cs[3] = {0, 0, 0}, ct[3] = {0, 0, 0};
    valve_template_params def;
    valve_template_defaults(&def);
    hg_mesh *tm = OK_PTR(valve_template_build(&def, 0));
    for (int l = 0; l < 3; l++) {
        double q[3];
        hg_affine4_apply(s2a, pc.landmarks[l], q);
        const hg_mesh_set *ns = hg_mesh_find_nset(tm, phantom_landmark_names[l]);
        assert_non_null(ns);
        for (int d = 0; d < 3; d++) { cs[d] += q[d] / 3; ct[d] += tm->nodes[3 * ns->ids[0] + d] / 3; }
    }
    hg_mesh_free(tm);
    for (int d = 0; d < 3; d++) assert_near(cs[d], ct[d], 1e-6);
    /* output voxels hold the input at voxel_to_scanner(voxel) */
    for (int64_t k = 3; k < 40; k += 7)
        for (int64_t j = 5; j < 40; j += 9)
            for (int64_t i = 2; i < 40; i += 5) {
                double ijk[3] = {(double)i, (double)j, (double)k}, x[3];
                hg_affine4_apply(v2s, ijk, x);
                double want = hg_volume_sample_world(pc.image, x, 0);
                assert_near(*hg_volume_at(o, i, j, k), want, 1e-5);
            }
    hg_volume_free(o);
    phantom_case_free(&pc);
    /* errors: missing landmarks file -> 1, unknown landmark name -> 2 */
    const char *nolm[] = {"prep", img, "--landmarks", "/nonexistent.json", "--out", out};
    assert_int_equal(test_call(cmd_prep, 6, nolm), CLI_FAIL);
    const char *badname[] = {"prep", img, "--landmarks", lmp, "--out", out, "--names", "a,b,c"};
    assert_int_equal(test_call(cmd_prep, 8, badname), CLI_USAGE);
    const char *help[] = {"prep", "-h"};
    assert_int_equal(test_call(cmd_prep, 2, help), CLI_OK);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_deterministic_per_seed),
        cmocka_unit_test(test_ground_truth_matches_image),
        cmocka_unit_test(test_calcium_is_bright),
        cmocka_unit_test(test_partial_volume_matches_gt_volume),
        cmocka_unit_test(test_bad_config),
        cmocka_unit_test_setup_teardown(test_phantoms_command, setup_dir, teardown_dir),
        cmocka_unit_test_setup_teardown(test_prep_command, setup_dir, teardown_dir),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
