/* valve demo: the whole pipeline on built-in synthetic data, in one folder:
 * phantoms -> train (U-Net + wARAP, briefly) -> predict the test cases -> evaluate against the
 * undeformed template -> SUMMARY.md saying what is where. */
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include <stdio.h>

static const char *usage =
    "usage: valve demo --out DIR [--cases N] [--steps N] [--base-filters B] [--model unet|gcn]\n"
    "                  [--reg warap|arap|bending|geo] [--seed S]\n"
    "\n"
    "Runs the pipeline end to end on synthetic data (about 5 minutes on 2 cores with the\n"
    "defaults) and leaves everything under DIR:\n"
    "  DIR/data/          phantoms: images, ground-truth meshes and surfaces, landmarks\n"
    "  DIR/run/           training: config.json, checkpoints, log.csv, val.csv\n"
    "  DIR/predictions/   test-set meshes (.inp for FEA, .vtu with quality) and PNG previews\n"
    "  DIR/eval/          report.md (Table 1 layout) and per_case.csv\n"
    "  DIR/SUMMARY.md     what was run and where everything is\n"
    "  --cases N          phantoms (default 16: 10 train, 3 val, 3 test)\n"
    "  --steps N          training steps (default 400)\n"
    "  --base-filters B   U-Net width (default 8; the paper's is 16)\n";

static int run(const char *what, int (*fn)(int, char **), int argc, char **argv) {
    fprintf(stderr, "\n== valve demo: %s\n", what);
    fflush(stderr);
    return fn(argc, argv);
}

int cmd_demo(int argc, char **argv) {
    const char *cmd = "demo", *out = NULL;
    int cases = 16, base = 8;
    long steps = 400;
    valve_config cfg;
    valve_config_defaults(&cfg);
    for (int i = 1; i < argc; i++) {
        if (cli_is_help(argv[i])) { fputs(usage, stdout); return CLI_OK; }
        const char *v;
        if (!strcmp(argv[i], "--out")) { if (!(out = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--cases")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &cases) || cases < 3 || cases > 1000) return cli_usage(cmd, "--cases takes 3 to 1000, not '%s'", v);
        } else if (!strcmp(argv[i], "--steps")) {
            int s;
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &s) || s < 1) return cli_usage(cmd, "--steps takes a positive number, not '%s'", v);
            steps = s;
        } else {
            int k = valve_config_flag(&cfg, argc, argv, &i);
            if (k < 0) return cli_usage(cmd, "%s", hg_error());
            if (k == 0) return cli_usage(cmd, "unknown option %s", argv[i]);
            if (!strcmp(argv[i - 1], "--base-filters")) base = cfg.base_filters;
        }
    }
    if (!out) return cli_usage(cmd, "--out DIR is required");
    cfg.base_filters = base;
    cfg.max_steps = steps;
    if (!strcmp(cfg.model, "gcn") && !strcmp(cfg.reg, "bending")) strcpy(cfg.reg, "geo");
    if (valve_config_check(&cfg)) return cli_usage(cmd, "%s", hg_error());
    if (hg_mkdirs(out)) return cli_fail(cmd, "%s: cannot create: %s", out, strerror(errno));
    double t0 = valve_now();
    char data[4200], runp[4200], preds[4200], evald[4200], ckpt[4300], split[64], ncases[16], seed[32];
    snprintf(data, sizeof data, "%s/data", out);
    snprintf(runp, sizeof runp, "%s/run", out);
    snprintf(preds, sizeof preds, "%s/predictions", out);
    snprintf(evald, sizeof evald, "%s/eval", out);
    snprintf(ckpt, sizeof ckpt, "%s/best.safetensors", runp);
    int n_test = cases >= 8 ? cases * 3 / 16 : 1, n_val = n_test, n_train = cases - n_val - n_test;
    snprintf(split, sizeof split, "%d,%d,%d", n_train, n_val, n_test);
    snprintf(ncases, sizeof ncases, "%d", cases);
    snprintf(seed, sizeof seed, "%llu", (unsigned long long)cfg.seed);

    struct stat st_run; /* a training never starts over another one (cmd_train.c): say so first */
    if (stat(runp, &st_run) == 0)
        return cli_fail(cmd, "%s holds an earlier demo (%s): choose another --out, or remove it", out, runp);
    char *ph[] = {"phantoms", "--out", data, "--n", ncases, "--split", split, "--seed", seed};
    if (run("synthetic CT phantoms", cmd_phantoms, 9, ph)) return CLI_FAIL;
    double t1 = valve_now();
    cfg.epochs = (int)((steps + n_train - 1) / n_train);
    fprintf(stderr, "\n== valve demo: training %s + %s, base %d, %ld steps\n", cfg.model, cfg.reg, base, steps);
    if (valve_train(&cfg, data, runp, false, false)) return CLI_FAIL;
    double t2 = valve_now();

    /* the test images */
    char *pr[64] = {"predict", "--checkpoint", ckpt, "--out", preds};
    int np = 5;
    char imgs[32][4300];
    for (int i = cases - n_test; i < cases && np < 64 && i - (cases - n_test) < 32; i++) {
        snprintf(imgs[i - (cases - n_test)], sizeof imgs[0], "%s/case_%04d/image.nii.gz", data, i);
        pr[np++] = imgs[i - (cases - n_test)];
    }
    if (run("predicting the test cases", cmd_predict, np, pr)) return CLI_FAIL;
    char model_arg[4400];
    snprintf(model_arg, sizeof model_arg, "%s=%s+%s", ckpt, cfg.model, cfg.reg);
    char *ev[] = {"eval", "--data", data, "--out", evald, "--model", "template", "--model", model_arg};
    if (run("evaluating against the undeformed template", cmd_eval, 9, ev)) return CLI_FAIL;
    double t3 = valve_now();

    char report_path[4300], summary_path[4300];
    snprintf(report_path, sizeof report_path, "%s/report.md", evald);
    snprintf(summary_path, sizeof summary_path, "%s/SUMMARY.md", out);
    char *report = valve_read_text(report_path);
    size_t cap = 8192 + (report ? strlen(report) : 0);
    char *s = malloc(cap);
    if (!s) { free(report); return cli_fail(cmd, "out of memory"); }
    snprintf(s, cap,
             "# valve demo\n\n"
             "Synthetic CT phantoms -> %s + %s training (base %d filters, %ld steps, %dx%dx%d images) ->\n"
             "test-set predictions -> evaluation. Times: phantoms %.0f s, training %.0f s, prediction and\n"
             "evaluation %.0f s.\n\n"
             "| what | where |\n|---|---|\n"
             "| phantoms (%s split): image.nii.gz, gt_mesh.inp, gt_<component>.vtk, landmarks.json | data/ |\n"
             "| training: config.json, best/last.safetensors, log.csv (every step), val.csv, curves.png | run/ |\n"
             "| test predictions: .inp (FEA deck mesh), .vtu (ParaView, per-element quality), .png | predictions/ |\n"
             "| evaluation: report.md, per_case.csv | eval/ |\n\n"
             "Look at them: ParaView or 3D Slicer open the .vtu meshes over the .nii.gz images; the\n"
             "PNG previews show three orthogonal slices with the mesh cross-sections (wall yellow,\n"
             "leaflets red, green, blue).\n\n"
             "## Training curves\n\n![loss terms and validation Chamfer against steps](run/curves.png)\n\n"
             "## A test prediction\n\n![three orthogonal slices with the mesh](predictions/case_%04d.png)\n\n"
             "## Evaluation (test split; `template` = the undeformed template)\n\n%s\n"
             "A demo this short trains far from convergence: see the README for the experiment.\n",
             cfg.model, cfg.reg, base, steps, cfg.image_size, cfg.image_size, cfg.image_size, t1 - t0, t2 - t1,
             t3 - t2, split, cases - n_test, report ? report : "(no report)\n");
    free(report);
    int rc = hg_write_text_atomic(summary_path, s);
    free(s);
    if (rc) return cli_fail(cmd, "%s", hg_error());
    fprintf(stderr, "\nvalve demo: done in %.0f s; see %s\n", valve_now() - t0, summary_path);
    return CLI_OK;
}
