/* valve eval: the paper's evaluation (section 3.3, Table 1) of one or more trained models on
 * a split of a data set: CD, HD, landmark correspondence, 1 - scaled Jacobian and skew, per
 * component and combined, mean(std), with paired Student's t-tests against the first model. */
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/metrics.h"
#include "apps/valve/run.h"
#include "apps/valve/stats.h"
#include "apps/valve/util.h"
#include "tensor/atomic_file.h"
#include <math.h>

static const char *usage =
    "usage: valve eval --data DIR --model CKPT[=LABEL] [--model ...] --out DIR [--split test]\n"
    "                  [--points N] [--min-quality Q]\n"
    "\n"
    "Evaluates each model on the split's cases (default: test), both its raw meshes (the\n"
    "network's, \"LABEL (raw)\") and the ones valve predict writes (FE-ready: every element's\n"
    "scaled Jacobian >= Q, default 0.2; \"LABEL\"), and writes\n"
    "  DIR/report.md     Table 1 of the paper: mean(std) over cases and components, with\n"
    "                    paired t-test p-values of each model against the first one; then\n"
    "                    per model raw and written: the worst scaled Jacobian per case, cases\n"
    "                    with an inverted element, and the Chamfer change the untangling\n"
    "                    costs (paired t-test raw vs written), node shifts and time\n"
    "  DIR/per_case.csv  model,case,component,cd_mm,hd_mm,one_minus_jac,skew,inverted\n"
    "                    (component \"landmarks\": the mean correspondence error in cd_mm)\n"
    "  DIR/fe_ready.csv  model,case,worst_sj_raw,worst_sj_written,inverted_raw,\n"
    "                    inverted_written,remaining,cd_raw_mm,cd_written_mm,mean_shift_mm,\n"
    "                    max_shift_mm,seconds\n"
    "  --model template  the undeformed closed template, a reference without learning\n"
    "  --points N        points sampled on each surface for CD and HD (default 10000)\n";

enum { M_CD, M_HD, M_CORR, M_JAC, M_SKEW, N_METRICS };
static const char *metric_names[N_METRICS] = {"CD (mm)", "HD (mm)", "Corr (mm)", "1 - Jac (1)", "Skew (1)"};

/* All values of one metric of one model (over cases x components, or cases x landmarks). */
static int gather(const valve_case_metrics *cm, int n_cases, int metric, int comp, double *out) {
    int n = 0;
    for (int i = 0; i < n_cases; i++) {
        const valve_case_metrics *m = &cm[i];
        if (metric == M_CORR) {
            for (int l = 0; l < VALVE_N_LANDMARKS; l++)
                if (!isnan(m->corr[l])) out[n++] = m->corr[l];
            continue;
        }
        for (int k = 0; k < VALVE_N_COMP; k++) {
            if (comp >= 0 && k != comp) continue;
            const double *v = metric == M_CD ? m->cd : metric == M_HD ? m->hd : metric == M_JAC ? m->one_minus_jac : m->skew;
            out[n++] = v[k];
        }
    }
    return n;
}

/* Per-case value (mean over components or landmarks) for the paired test. */
static double per_case(const valve_case_metrics *m, int metric) {
    double s = 0;
    int n = 0;
    if (metric == M_CORR) {
        for (int l = 0; l < VALVE_N_LANDMARKS; l++) if (!isnan(m->corr[l])) { s += m->corr[l]; n++; }
        return n ? s / n : NAN;
    }
    const double *v = metric == M_CD ? m->cd : metric == M_HD ? m->hd : metric == M_JAC ? m->one_minus_jac : m->skew;
    for (int k = 0; k < VALVE_N_COMP; k++) s += v[k];
    return s / VALVE_N_COMP;
}

char *valve_eval_report(const char *const *labels, int n_models, const valve_case_metrics *const *cm, int n_cases) {
    size_t cap = 1 << 16, len = 0;
    char *md = malloc(cap);
    if (!md) return NULL;
#define OUT(...) do { if (len < cap) len += (size_t)snprintf(md + len, cap - len, __VA_ARGS__); } while (0)
    double *vals = malloc(sizeof(double) * (size_t)(n_cases * (VALVE_N_COMP + VALVE_N_LANDMARKS) + 1));
    double *a = malloc(sizeof(double) * (size_t)(n_cases + 1)), *b = malloc(sizeof(double) * (size_t)(n_cases + 1));
    OUT("| model | %s | %s | %s | %s | %s |\n|---|---|---|---|---|---|\n", metric_names[0], metric_names[1],
        metric_names[2], metric_names[3], metric_names[4]);
    for (int m = 0; m < n_models; m++) {
        OUT("| %s |", labels[m]);
        for (int q = 0; q < N_METRICS; q++) {
            int n = gather(cm[m], n_cases, q, -1, vals);
            valve_meanstd s = valve_mean_std(vals, n);
            OUT(" %.3f(%.3f)", s.mean, s.std);
            if (m > 0) {
                for (int i = 0; i < n_cases; i++) { a[i] = per_case(&cm[m][i], q); b[i] = per_case(&cm[0][i], q); }
                valve_ttest t = valve_ttest_paired(a, b, n_cases);
                if (!isnan(t.p)) OUT(" p=%.2g%s", t.p, t.p < 0.01 ? "*" : "");
            }
            OUT(" |");
        }
        OUT("\n");
    }
    OUT("\nmean(std) over %d cases x %d components (Corr: x %d landmarks); p: paired two-sided t-test of the "
        "per-case means against %s, * p < 0.01.\n\nPer component:\n\n| model | component | %s | %s | %s | %s |\n"
        "|---|---|---|---|---|---|\n", n_cases, VALVE_N_COMP, VALVE_N_LANDMARKS, labels[0], metric_names[0],
        metric_names[1], metric_names[3], metric_names[4]);
    for (int m = 0; m < n_models; m++)
        for (int k = 0; k < VALVE_N_COMP; k++) {
            OUT("| %s | %s |", labels[m], valve_components[k]);
            const int qs[4] = {M_CD, M_HD, M_JAC, M_SKEW};
            for (int j = 0; j < 4; j++) {
                int n = gather(cm[m], n_cases, qs[j], k, vals);
                valve_meanstd s = valve_mean_std(vals, n);
                OUT(" %.3f(%.3f) |", s.mean, s.std);
            }
            OUT("\n");
        }
#undef OUT
    free(vals);
    free(a);
    free(b);
    return md;
}

/* The undeformed template in the image's world frame (the "template" model). */
static hg_mesh *template_prediction(const valve_templates *t, const hg_volume *img) {
    hg_mesh *m = hg_mesh_clone(t->closed);
    if (!m) return NULL;
    for (int64_t i = 0; i < m->n_nodes; i++) {
        double ijk[3] = {hg_tensor_get(t->x0_vox, 3 * i), hg_tensor_get(t->x0_vox, 3 * i + 1), hg_tensor_get(t->x0_vox, 3 * i + 2)};
        hg_volume_voxel_to_world(img, ijk, m->nodes + 3 * i);
    }
    return m;
}

int cmd_eval(int argc, char **argv) {
    const char *cmd = "eval", *data = NULL, *out = NULL, *split = "test";
    enum { MAX_MODELS = 16 };
    char *models[MAX_MODELS];
    int n_models = 0, n_points = 10000;
    double min_quality = VALVE_MIN_QUALITY_DEFAULT;
    for (int i = 1; i < argc; i++) {
        if (cli_is_help(argv[i])) { fputs(usage, stdout); return CLI_OK; }
        const char *v;
        if (!strcmp(argv[i], "--data")) { if (!(data = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--out")) { if (!(out = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--split")) { if (!(split = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--points")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &n_points) || n_points < 10 || n_points > 10000000)
                return cli_usage(cmd, "--points takes a whole number from 10 to 10000000, not '%s'", v);
        } else if (!strcmp(argv[i], "--min-quality")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!valve_parse_min_quality(v, &min_quality))
                return cli_usage(cmd, "--min-quality takes a number in (0, 1), not '%s'", v);
        } else if (!strcmp(argv[i], "--model")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (n_models == MAX_MODELS) return cli_usage(cmd, "at most %d models", MAX_MODELS);
            models[n_models++] = (char *)v;
        } else {
            return cli_usage(cmd, "unknown option %s", argv[i]);
        }
    }
    if (!data) return cli_usage(cmd, "--data DIR is required");
    if (!out) return cli_usage(cmd, "--out DIR is required");
    if (!n_models) return cli_usage(cmd, "no --model given");

    int status = CLI_FAIL;
    valve_dataset ds = {0};
    valve_case_metrics *cm[MAX_MODELS] = {0}, *cm_raw[MAX_MODELS] = {0};   /* written, raw */
    valve_fe_case *fe[MAX_MODELS] = {0};
    double *cd_raw[MAX_MODELS] = {0}, *cd_written[MAX_MODELS] = {0};
    /* the rows of the report: per checkpoint its raw and its written meshes */
    const char *row_labels[2 * MAX_MODELS];
    const valve_case_metrics *row_cm[2 * MAX_MODELS];
    char *raw_labels[MAX_MODELS] = {0};
    int n_rows = 0;
    char *labels[MAX_MODELS] = {0}, *paths[MAX_MODELS] = {0};
    hg_ctx *c = hg_ctx_new(0, 0);
    FILE *csv = NULL;
    hg_afile csv_file;
    valve_outputs outs = {0};
    double model_secs[MAX_MODELS] = {0};
    char csv_path[4200], md_path[4200];
    snprintf(csv_path, sizeof csv_path, "%s/per_case.csv", out);
    snprintf(md_path, sizeof md_path, "%s/report.md", out);
    char fe_path[4200];
    snprintf(fe_path, sizeof fe_path, "%s/fe_ready.csv", out);
    for (int m = 0; m < n_models; m++) { /* PATH[=LABEL] */
        paths[m] = strdup(models[m]);
        char *eq = strrchr(paths[m], '=');
        if (eq) *eq = 0;
        labels[m] = strdup(eq ? eq + 1 : paths[m]);
    }
    if (!c) goto done;
    for (int m = 0; m < n_models; m++) {
        valve_run run = {0};
        valve_templates ref = {0};
        bool is_template = !strcmp(paths[m], "template");
        int size = 0;
        if (!is_template) {
            if (valve_run_load(&run, paths[m])) { cli_fail(cmd, "%s", hg_error()); goto done; }
            size = run.cfg.image_size;
        }
        if (!ds.n && valve_dataset_load(&ds, data, split, size)) {
            valve_run_free(&run);
            cli_fail(cmd, "%s", hg_error());
            goto done;
        }
        if (is_template && valve_templates_builtin(&ref, (int)ds.cases[0].image->nx, ds.cases[0].image->affine, 100)) {
            cli_fail(cmd, "template: %s", hg_error());
            goto done;
        }
        const valve_templates *t = is_template ? &ref : &run.tpl;
        cm[m] = calloc((size_t)ds.n, sizeof *cm[m]);
        if (!is_template) {
            cm_raw[m] = calloc((size_t)ds.n, sizeof *cm_raw[m]);
            fe[m] = calloc((size_t)ds.n, sizeof *fe[m]);
            cd_raw[m] = calloc((size_t)ds.n, sizeof *cd_raw[m]);
            cd_written[m] = calloc((size_t)ds.n, sizeof *cd_written[m]);
            if (!cm_raw[m] || !fe[m] || !cd_raw[m] || !cd_written[m]) { free(cm[m]); cm[m] = NULL; }
        }
        double secs = 0;
        for (int i = 0; i < ds.n && cm[m]; i++) {
            double s = 0;
            hg_mesh *pred = is_template ? template_prediction(t, ds.cases[i].image)
                                     : valve_run_predict(&run, c, ds.cases[i].image, ds.cases[i].name, &s);
            secs += s;
            uint64_t seed = valve_seed(7, 5, (uint64_t)i);   /* the same points for raw and written */
            int bad = !pred;
            if (!bad && !is_template) {   /* the raw mesh, then the one valve predict writes */
                bad = valve_case_metrics_compute(pred, &ds.cases[i], t->landmark_nodes, n_points, seed, &cm_raw[m][i]) ||
                      valve_fe_case_compute(pred, t->closed, min_quality, &fe[m][i]);
            }
            bad = bad || valve_case_metrics_compute(pred, &ds.cases[i], t->landmark_nodes, n_points, seed, &cm[m][i]);
            if (!bad && !is_template) {
                cd_raw[m][i] = per_case(&cm_raw[m][i], M_CD);
                cd_written[m][i] = per_case(&cm[m][i], M_CD);
            }
            hg_mesh_free(pred);
            if (bad) {
                valve_run_free(&run);
                valve_templates_free(&ref);
                cli_fail(cmd, "%s on %s: %s", labels[m], ds.cases[i].name, hg_error());
                goto done;
            }
        }
        model_secs[m] = secs; /* reported once all went well: a failure is one line */
        valve_run_free(&run);
        valve_templates_free(&ref);
    }
    for (int m = 0; m < n_models; m++) {
        if (cm_raw[m]) {
            size_t n = strlen(labels[m]) + 8;
            if (!(raw_labels[m] = malloc(n))) { cli_fail(cmd, "out of memory"); goto done; }
            snprintf(raw_labels[m], n, "%s (raw)", labels[m]);
            row_labels[n_rows] = raw_labels[m];
            row_cm[n_rows++] = cm_raw[m];
        }
        row_labels[n_rows] = labels[m];
        row_cm[n_rows++] = cm[m];
    }
    /* per_case.csv, fe_ready.csv and report.md: one set, renamed into place together (util.h) */
    if (valve_outputs_begin(&outs, out)) { cli_fail(cmd, "%s", hg_error()); goto done; }
    csv = hg_afile_open(&csv_file, csv_path, "w");
    if (!csv) { cli_fail(cmd, "%s", hg_error()); goto done; }
    fprintf(csv, "model,case,component,cd_mm,hd_mm,one_minus_jac,skew,inverted\n");
    for (int r = 0; r < n_rows; r++)
        for (int i = 0; i < ds.n; i++) /* labels and case names are quoted when they need it */
            for (int k = 0; k <= VALVE_N_COMP; k++) {
                const valve_case_metrics *q = &row_cm[r][i];
                valve_csv_field(csv, row_labels[r]);
                fputc(',', csv);
                valve_csv_field(csv, ds.cases[i].name);
                if (k == VALVE_N_COMP)
                    fprintf(csv, ",landmarks,%.6f,,,,\n", per_case(q, M_CORR));
                else
                    fprintf(csv, ",%s,%.6f,%.6f,%.6f,%.6f,%lld\n", valve_components[k], q->cd[k], q->hd[k],
                            q->one_minus_jac[k], q->skew[k], (long long)q->inverted[k]);
            }
    csv = NULL;
    if (hg_afile_commit(&csv_file)) { cli_fail(cmd, "%s", hg_error()); goto done; }
    if (valve_eval_write_fe_csv(fe_path, (const char *const *)labels, n_models, (const valve_fe_case *const *)fe,
                                (const double *const *)cd_raw, (const double *const *)cd_written, ds.cases, ds.n)) {
        cli_fail(cmd, "%s", hg_error());
        goto done;
    }
    char *md = valve_eval_report(row_labels, n_rows, row_cm, ds.n);
    char *fe_md = valve_fe_report((const char *const *)labels, n_models, (const valve_fe_case *const *)fe,
                                  (const double *const *)cd_raw, (const double *const *)cd_written, ds.n, min_quality);
    char *all = md && fe_md ? malloc(strlen(md) + strlen(fe_md) + 1) : NULL;
    if (all) strcat(strcpy(all, md), fe_md);
    free(md);
    free(fe_md);
    if (!all || hg_write_text_atomic(md_path, all)) { free(all); cli_fail(cmd, "%s", hg_error()); goto done; }
    if (valve_outputs_end(&outs, true)) { free(all); cli_fail(cmd, "%s", hg_error()); goto done; }
    for (int m = 0; m < n_models; m++)
        fprintf(stderr, "valve eval: %s: %d cases (%.3f s per image)\n", labels[m], ds.n, ds.n ? model_secs[m] / ds.n : 0);
    fputs(all, stdout);
    free(all);
    status = CLI_OK;
done:
    if (csv) hg_afile_abort(&csv_file);
    valve_outputs_end(&outs, false);
    for (int m = 0; m < n_models; m++) {
        free(cm[m]); free(labels[m]); free(paths[m]);
        free(cm_raw[m]); free(fe[m]); free(cd_raw[m]); free(cd_written[m]); free(raw_labels[m]);
    }
    hg_ctx_free(c);
    valve_dataset_free(&ds);
    return status;
}
