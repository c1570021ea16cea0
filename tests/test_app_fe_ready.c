/* valve predict's default output is FE-ready: a briefly trained tiny model (GCN displacements
 * for 6 steps at a high learning rate, so that its raw meshes hold inverted elements) predicts the test
 * images; `valve predict --raw` writes meshes the FEA pre-check refuses, the default writes
 * meshes it accepts with every scaled Jacobian >= 0.2 (and >= --min-quality); valve untangle
 * turns the raw files into the same meshes; bad meshes and options fail cleanly. */
#include "testutil.h"
#include "test_sys.h"
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "mesh/fea/fea.h"
#include "mesh/io.h"
#include "mesh/quality.h"
#include "test_app_tiny.h"

static char root[256], data[300], ckpt[500];
static const char *cases[] = {"case_0000", "case_0001", "case_0002", "case_0003"};
enum { N_CASES = 4 };

static int setup(void **state) {
    snprintf(root, sizeof root, "/tmp/hg_test_fe_ready_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    if (tiny_phantoms(data, "4", "2,1,1")) return -1;
    valve_config cfg;
    tiny_config(&cfg, "gcn", "geo");
    cfg.lr = 3e-3;            /* far too high on purpose: rough meshes with ~20 folded elements */
    cfg.max_steps = 6;
    cfg.checkpoint_every = 6;
    char run[400];
    snprintf(run, sizeof run, "%s/run", root);
    snprintf(ckpt, sizeof ckpt, "%s/last.safetensors", run);
    return valve_train(&cfg, data, run, false, true);
}

static int teardown(void **state) { return test_rm_rf(root); }

static double worst_sj(const hg_mesh *m, int64_t *inverted) {
    double *sj = malloc(sizeof(double) * (size_t)m->n_elems), w = INFINITY;
    OK_INT(hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj));
    *inverted = 0;
    for (int64_t e = 0; e < m->n_elems; e++) {
        double q = sj[e] > 1 ? -1 : sj[e];
        w = fmin(w, q);
        *inverted += q <= 0;
    }
    free(sj);
    return w;
}

static void predict_all(const char *out, const char *extra, const char *value, int want) {
    const char *argv[16] = {"predict", "--checkpoint", ckpt, "--out", out, "--no-preview"};
    int argc = 6;
    if (extra) argv[argc++] = extra;
    if (value) argv[argc++] = value;
    char img[N_CASES][500];
    for (int i = 0; i < N_CASES; i++) {
        snprintf(img[i], sizeof img[i], "%s/%s/image.nii.gz", data, cases[i]);
        argv[argc++] = img[i];
    }
    assert_int_equal(test_call(cmd_predict, argc, argv), want);
}

static hg_mesh *read_case(const char *dir, int i) {
    char path[600];
    snprintf(path, sizeof path, "%s/%s.inp", dir, cases[i]);
    return OK_PTR(hg_mesh_read_inp(path));
}

static void test_default_output_passes_the_fea_check(void **state) {
    char raw[400], fe[400], fe3[400];
    snprintf(raw, sizeof raw, "%s/raw", root);
    snprintf(fe, sizeof fe, "%s/fe", root);
    snprintf(fe3, sizeof fe3, "%s/fe3", root);
    predict_all(raw, "--raw", NULL, 0);
    predict_all(fe, NULL, NULL, 0);
    predict_all(fe3, "--min-quality", "0.3", 0);
    int refused = 0;
    for (int i = 0; i < N_CASES; i++) {
        hg_mesh *r = read_case(raw, i), *w = read_case(fe, i), *w3 = read_case(fe3, i);
        hg_fea_mesh_check chk;
        int64_t inv_r, inv_w, inv_w3;
        double sr = worst_sj(r, &inv_r), sw = worst_sj(w, &inv_w), sw3 = worst_sj(w3, &inv_w3);
        print_message("%s: raw worst %.3f (%lld inverted), written %.3f, with --min-quality 0.3 %.3f\n", cases[i], sr,
                      (long long)inv_r, sw, sw3);
        refused += hg_fea_check_mesh(r, 0.2, &chk) != 0;
        OK_INT(hg_fea_check_mesh(w, 0.2, &chk));
        assert_int_equal(chk.n_poor, 0);
        assert_true(sw >= 0.2 && inv_w == 0);
        assert_true(sw3 >= 0.3);
        /* the raw mesh where it was already good enough: a valid raw mesh is written as is */
        if (sr >= 0.2)
            for (int64_t k = 0; k < 3 * r->n_nodes; k++) assert_near(w->nodes[k], r->nodes[k], 1e-9);
        hg_mesh_free(r);
        hg_mesh_free(w);
        hg_mesh_free(w3);
    }
    assert_true(refused >= 1);   /* the test means something only if raw meshes were refused */
    /* valve untangle on the raw files gives what predict wrote */
    char un[400], in[N_CASES][600];
    snprintf(un, sizeof un, "%s/untangled", root);
    const char *argv[8] = {"untangle", "--out", un};
    for (int i = 0; i < N_CASES; i++) {
        snprintf(in[i], sizeof in[i], "%s/%s.inp", raw, cases[i]);
        argv[3 + i] = in[i];
    }
    assert_int_equal(test_call(cmd_untangle, 3 + N_CASES, argv), 0);
    for (int i = 0; i < N_CASES; i++) {
        hg_mesh *a = read_case(un, i), *b = read_case(fe, i);
        for (int64_t k = 0; k < 3 * a->n_nodes; k++) assert_near(a->nodes[k], b->nodes[k], 1e-6);
        hg_mesh_free(a);
        hg_mesh_free(b);
    }
}

/* a mesh of another topology, --min-quality outside (0, 1): one line, nonzero exit, nothing
 * written */
static void test_bad_input(void **state) {
    char out[400], path[600], cut_path[600];
    snprintf(out, sizeof out, "%s/bad_out", root);
    snprintf(cut_path, sizeof cut_path, "%s/one_element_less.inp", root);
    snprintf(path, sizeof path, "%s/raw/%s.inp", root, cases[0]);   /* a valid raw prediction */
    hg_mesh *m = OK_PTR(hg_mesh_read_inp(path));
    hg_mesh *cut = OK_PTR(hg_mesh_new(m->n_nodes, HG_MESH_HEX8, m->n_elems - 1));
    memcpy(cut->nodes, m->nodes, sizeof(double) * 3 * (size_t)m->n_nodes);
    memcpy(cut->elems, m->elems, sizeof(int64_t) * 8 * (size_t)(m->n_elems - 1));
    OK_INT(hg_mesh_write_inp(cut, cut_path, NULL));
    const char *a1[] = {"untangle", "--out", out, cut_path};
    assert_int_equal(test_call(cmd_untangle, 4, a1), CLI_FAIL);
    const char *a2[] = {"untangle", "--out", out, "--min-quality", "1", path};
    assert_int_equal(test_call(cmd_untangle, 6, a2), CLI_USAGE);
    const char *a3[] = {"predict", "--checkpoint", ckpt, "--out", out, "--min-quality", "0", path};
    assert_int_equal(test_call(cmd_predict, 8, a3), CLI_USAGE);
    assert_int_not_equal(access(out, F_OK), 0);   /* nothing written, not even the folder */
    hg_mesh_free(cut);
    hg_mesh_free(m);
}

/* log.csv row `row` (0 = first after the header): fields 3.. as numbers (loss, chamfer, reg,
 * 4 components, alpha_closed, alpha_mixed, validity, seconds) */
static int log_row(const char *run, int row, double *v, int nv) {
    char path[600];
    snprintf(path, sizeof path, "%s/log.csv", run);
    char *txt = OK_PTR(valve_read_text(path)), *line = txt;
    assert_non_null(strstr(txt, ",alpha_closed,alpha_mixed,validity,seconds\n"));
    for (int r = 0; r <= row; r++) line = strchr(line, '\n') + 1;
    char *f = line;
    for (int c = 0; c < 3; c++) f = strchr(f, ',') + 1;
    int n = 0;
    while (n < nv) {
        v[n++] = strtod(f, &f);
        if (*f != ',') break;
        f++;
    }
    free(txt);
    return n;
}

/* --validity-weight: its own column, in the loss with its weight, in config.json, and a resume
 * may not change it; weight 0 (the default, every paper configuration) leaves the loss alone */
static void test_validity_weight_in_training(void **state) {
    char run[400], path[600];
    snprintf(run, sizeof run, "%s/train_validity", root);
    const char *tr[] = {"train", "--data", data, "--out", run, "--model", "unet", "--reg", "arap", "--image-size", "32",
                        "--base-filters", "2", "--sigma", "4", "--squarings", "3", "--points-wall", "400",
                        "--points-leaflet", "150", "--max-steps", "3", "--validity-weight", "0.5", "--quiet"};
    assert_int_equal(test_call(cmd_train, 25, tr), 0);
    for (int r = 0; r < 3; r++) {
        double v[12];
        assert_int_equal(log_row(run, r, v, 12), 11);
        double loss = v[0], chamfer = v[1], reg = v[2], validity = v[9];
        assert_true(validity > 2 && validity < 100);     /* near the template: about 3 - theta = 2.5 */
        assert_near(loss, chamfer + 5 * reg + 0.5 * validity, 1e-6 * loss);
    }
    snprintf(path, sizeof path, "%s/config.json", run);
    char *cfg = OK_PTR(valve_read_text(path));
    assert_non_null(strstr(cfg, "\"validity_weight\":\t0.5"));
    free(cfg);
    const char *re[] = {"train", "--data", data, "--out", run, "--resume", "--validity-weight", "1"};
    assert_int_equal(test_call(cmd_train, 8, re), CLI_USAGE);
    const char *bad[] = {"train", "--data", data, "--out", run, "--validity-weight", "-1"};
    assert_int_equal(test_call(cmd_train, 7, bad), CLI_USAGE);
    /* the default: the column is 0 and the loss is chamfer + lambda reg */
    snprintf(run, sizeof run, "%s/run", root);
    double v[12];
    assert_int_equal(log_row(run, 0, v, 12), 11);
    assert_true(v[9] == 0);
    assert_near(v[0], v[1] + 5 * v[2], 1e-6 * v[0]);   /* lambda 5 times the geo terms */
}

/* valve eval: the raw and the written meshes side by side, the FE-ready table and fe_ready.csv */
static void test_eval_raw_and_written(void **state) {
    char out[400], path[600], model[600];
    snprintf(out, sizeof out, "%s/eval", root);
    snprintf(model, sizeof model, "%s=gcn", ckpt);
    const char *ev[] = {"eval", "--data", data, "--out", out, "--split", "all", "--model", "template", "--model", model,
                        "--points", "1000"};
    assert_int_equal(test_call(cmd_eval, 13, ev), 0);
    snprintf(path, sizeof path, "%s/report.md", out);
    char *md = OK_PTR(valve_read_text(path));
    assert_non_null(strstr(md, "| gcn (raw) |"));
    assert_non_null(strstr(md, "| gcn |"));
    assert_non_null(strstr(md, "| gcn | raw |"));
    assert_non_null(strstr(md, "| gcn | written |"));
    assert_non_null(strstr(md, "CD change"));
    free(md);
    snprintf(path, sizeof path, "%s/fe_ready.csv", out);
    char *csv = OK_PTR(valve_read_text(path)), *line = strchr(csv, '\n') + 1;
    int rows = 0, tangled = 0;
    for (; *line; line = strchr(line, '\n') + 1, rows++) {
        char name[64];
        double wr, ww, cdr, cdw, ms, mx, sec;
        long long ir, iw, rem;
        assert_int_equal(sscanf(line, "gcn,%63[^,],%lf,%lf,%lld,%lld,%lld,%lf,%lf,%lf,%lf,%lf", name, &wr, &ww, &ir, &iw, &rem,
                                &cdr, &cdw, &ms, &mx, &sec), 11);
        tangled += ir > 0 && wr < 0;
        assert_true(iw == 0 && rem == 0 && ww >= 0.2);
        assert_true(fabs(cdw - cdr) < 0.05);    /* what the untangling costs in CD, mm */
    }
    assert_int_equal(rows, N_CASES);            /* every case of the data set */
    assert_true(tangled >= 1);                  /* the test means something only if some were */
    free(csv);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_default_output_passes_the_fea_check),
        cmocka_unit_test(test_bad_input),
        cmocka_unit_test(test_validity_weight_in_training),
        cmocka_unit_test(test_eval_raw_and_written),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
