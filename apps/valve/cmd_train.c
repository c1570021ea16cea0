/* valve train: fit a model of the paper (model.h) to a data set (dataset.h), on the generic
 * trainer (nn/trainer.h: global batches, seeded streams, the run folder and its lock, resume
 * bit for bit, checkpoints, logs, data parallelism through dist.h's hooks, docs/mpi.md).
 *
 * What is the valve's here: the data set (its train split are the trainer's samples, its val
 * split the validation items), the model and its initialisation from (seed, INIT, 0), a
 * sample's loss (augmentation, then the model, points sampled on the ground truth, the loss
 * terms as log.csv's columns), the validation Chamfer, the settings (config.h: which may change
 * on resume, the learning-rate schedule) and what a checkpoint records beside the weights: the
 * model, the voxel frame, the data set's folder and the hash of its manifest.json.
 *
 * Files in the run folder (the trainer's, with these columns):
 *   config.json         the configuration (also stored in every checkpoint)
 *   last.safetensors    parameters + Adam state + step, every checkpoint_every steps
 *   best.safetensors    parameters of the best validation Chamfer (or loss: best_by) so far
 *   log.csv             one row per step: loss terms (batch means), case(s), seconds
 *   val.csv             one row per validation: epoch, step, mean Chamfer (or loss: best_by)
 *   curves.png          the two as a figure, redrawn after every epoch (curves.h) */
#include "apps/valve/augment.h"
#include "apps/valve/cli.h"
#include "apps/valve/curves.h"
#include "apps/valve/dist.h"
#include "apps/valve/model.h"
#include "apps/valve/run.h"
#include "apps/valve/rundir.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "nn/checkpoint.h"
#include "nn/trainer.h"
#include <math.h>

static const char *usage =
    "usage: valve train --data DIR --out RUN [--config FILE] [--preset NAME] [--resume] [--quiet] [settings]\n"
    "       valve train [--config FILE] [--preset NAME] [settings] --print-config\n"
    "       mpirun -np N valve-mpi train ...   (data parallel: see docs/mpi.md)\n"
    "\n"
    "Train a model on the cases of DIR (a `valve phantoms` folder or any folder with the same\n"
    "manifest.json layout), validating on its val split after every epoch.\n"
    "  --data DIR      data set (manifest.json with train/val splits); with --resume the\n"
    "                  default is the run's own, and another one is refused\n"
    "  --out RUN       run folder: config.json, last/best.safetensors, log.csv, val.csv,\n"
    "                  curves.png (loss terms and validation Chamfer, redrawn every epoch);\n"
    "                  locked while the run lasts (RUN/lock); a new run does not start over\n"
    "                  a folder holding a checkpoint (continue it with --resume)\n"
    "  --config FILE   settings from a JSON file (flags given after it override them)\n"
    "  --preset NAME   the authors' settings of one of their six experiments: unet-bending,\n"
    "                  unet-arap, unet-warap, gcn-geo, gcn-arap, gcn-warap (docs/experiment.md,\n"
    "                  the departures table); it replaces the settings before it, flags after\n"
    "                  it override it\n"
    "  --print-config  print the resolved settings as config.json holds them, and exit\n"
    "  --resume        continue RUN from last.safetensors, bit-exactly, if it agrees with\n"
    "                  RUN/config.json and the data set; only epochs, max_steps,\n"
    "                  checkpoint_every and threads may change (and the number of MPI\n"
    "                  processes, up to global_batch), and lr_drop_step and lr_drop_factor\n"
    "                  for the steps not yet taken\n"
    "  --quiet         no progress line\n"
    "settings:\n";

/* "valve train: message", naming the rank in a job of several. Returns CLI_FAIL. */
static int train_fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int train_fail(const char *fmt, ...) {
    char prefix[64];
    if (valve_dist_size() > 1) snprintf(prefix, sizeof prefix, "valve train (rank %d of %d): ", valve_dist_rank(), valve_dist_size());
    else snprintf(prefix, sizeof prefix, "valve train: ");
    va_list ap;
    va_start(ap, fmt);
    cli_vline(prefix, "", fmt, ap);
    va_end(ap);
    return CLI_FAIL;
}

/* Every rank's verdict on the set-up, which may fail on some ranks only: 0 when all succeeded,
 * -1 on every rank otherwise (a failing rank has printed its reason). */
static int agree(int local_rc) {
    int64_t bad = local_rc != 0;
    if (valve_dist_allreduce_max_i64(&bad, 1)) {
        train_fail("%s: ending the job", hg_error());
        valve_dist_abort(CLI_FAIL);
    }
    return bad ? -1 : 0;
}

/* The settings a resumed run may change (see usage): the trainer compares the rest. */
static const char *const may_change[] = {"epochs", "max_steps", "checkpoint_every", "threads", "lr_drop_step",
                                         "lr_drop_factor", NULL};

/* The settings a resumed run may change, copied from `from` into a, so that what is left to
 * compare is what must not change. */
static void keep_changeable(valve_config *a, const valve_config *from) {
    a->epochs = from->epochs;
    a->max_steps = from->max_steps;
    a->checkpoint_every = from->checkpoint_every;
    a->threads = from->threads;
    a->lr_drop_step = from->lr_drop_step;     /* checked against the steps taken: the trainer */
    a->lr_drop_factor = from->lr_drop_factor;
}

/* A run of the trainer on a valve data set: what the callbacks see. */
typedef struct valve_run_ctx {
    const valve_config *cfg;
    const valve_model *model;
    const valve_dataset *train, *val;
    double voxel_mm;
    const char *data, *out;           /* as given */
    char dir[4096], manifest[32], manifest_legacy[32]; /* the data set as checkpoints record it (rank 0) */
} valve_run_ctx;

/* log.csv's columns after the loss (their order is the file's) */
enum { C_CHAMFER, C_REG, C_COMP, C_ALPHA = C_COMP + VALVE_N_COMP, C_MIXED, C_VALIDITY, C_N };

/* One training sample: augmentation (its chance and field from the sample's stream), the
 * model with dropout, points on the ground truth (new ones from the sample's stream, or the
 * case's fixed ones moved with the augmentation), the loss. */
static hg_tensor *sample_loss(void *user, hg_ctx *c, const hg_train_sample *s, double *cols) {
    const valve_run_ctx *v = user;
    const valve_config *cfg = v->cfg;
    const valve_case *cs = &v->train->cases[s->index];
    const bool fixed = !strcmp(cfg->gt_points, "fixed");
    const int64_t n_fixed = fixed ? cfg->points_wall + 3 * (int64_t)cfg->points_leaflet : 0;
    double *pts = fixed ? hg_arena_alloc(c->step, (size_t)n_fixed * 3 * sizeof(double)) : NULL;
    if (fixed && (!pts || valve_gt_points_fixed(c, cs, cfg, s->index, v->model->tpl, pts))) {
        if (!pts) hg_fail("out of memory");
        return NULL;
    }
    valve_case aug = {0};
    bool augmented = cfg->aug_prob > 0 && cfg->aug_mm > 0 && hg_rng_uniform(s->rng) < cfg->aug_prob;
    if (augmented) {
        const bool uniform = !strcmp(cfg->aug_dist, "uniform");
        if (strcmp(cfg->aug_map, "diffeomorphic")
                ? valve_augment(cs, s->rng, cfg->aug_sigma * v->voxel_mm, cfg->aug_mm, uniform, &aug, n_fixed, pts)
                : valve_augment_diffeomorphic(c, cs, s->rng, cfg->aug_sigma, cfg->aug_mm, uniform, cfg->squarings,
                                              &aug, n_fixed, pts)) {
            hg_fail("augmentation: %s", hg_error());
            return NULL;
        }
        cs = &aug;
    }
    /* the augmented image is freed below: the graph gets a copy in the step arena */
    hg_tensor *image = valve_image_tensor(c, cs->image), *gt[VALVE_N_COMP], *loss = NULL;
    if (augmented && image) image = hg_tensor_copy(c->step, image);
    valve_forward f;
    valve_loss_terms terms = {0};
    if (image && !valve_model_forward(c, v->model, image, s->rng, &f) &&
        !(fixed ? valve_points_tensors(c, cfg, pts, v->model->tpl->world_to_voxel, gt)
                : valve_gt_points(c, cs, cfg, s->rng, v->model->tpl->world_to_voxel, gt)))
        loss = valve_loss(c, v->model, &f, gt, s->rng, &terms);
    else if (!image)
        hg_fail("out of memory");
    valve_case_free(&aug);
    cols[C_CHAMFER] = terms.acc;
    cols[C_REG] = terms.reg;
    for (int k = 0; k < VALVE_N_COMP; k++) cols[C_COMP + k] = terms.acc_comp[k];
    cols[C_ALPHA] = terms.alpha_closed;
    /* wARAP: how often the weights mix the two rest shapes rather than pick one */
    cols[C_MIXED] = !strcmp(cfg->reg, "warap") && terms.alpha_closed > 0.1 && terms.alpha_closed < 0.9;
    cols[C_VALIDITY] = terms.validity;
    return loss;
}

static const char *case_name(void *user, int64_t i) { return ((const valve_run_ctx *)user)->train->cases[i].name; }

/* Validation: the Chamfer term (best_by "chamfer") or the whole loss ("loss": Chamfer + lambda
 * x regularizer, as the authors' evaluate.py) of val case i, with fixed point samples (the
 * item's stream), without augmentation or dropout. */
static int val_value(void *user, hg_ctx *c, int64_t i, hg_rng *r, double *value) {
    const valve_run_ctx *v = user;
    const valve_case *cs = &v->val->cases[i];
    valve_forward f;
    hg_tensor *gt[VALVE_N_COMP];
    valve_loss_terms terms;
    if (valve_model_forward(c, v->model, valve_image_tensor(c, cs->image), NULL, &f) ||
        valve_gt_points(c, cs, v->cfg, r, v->model->tpl->world_to_voxel, gt) ||
        !valve_loss(c, v->model, &f, gt, r, &terms))
        return hg_fail("validation (%s): %s", cs->name, hg_error());
    *value = strcmp(v->cfg->best_by, "loss") ? terms.acc : terms.total;
    return 0;
}

static void print_start(void *user, int64_t total) {
    const valve_run_ctx *v = user;
    fprintf(stderr, "valve train: %s + %s, %d train / %d val cases, %lld steps, %lld parameters\n", v->cfg->model,
            v->cfg->reg, v->train->n, v->val->n, (long long)total, (long long)hg_params_count(v->model->params));
}

/* the figure of log.csv and val.csv so far; a failure to draw it stops nothing */
static void draw_curves(void *user) {
    const valve_run_ctx *v = user;
    if (valve_write_curves(v->out, v->cfg->reg, v->cfg->best_by))
        fprintf(stderr, "valve train: warning: curves.png not updated: %s\n", hg_error());
}

static int stored_schedule(void *user, const char *json, const char *what, hg_lr_schedule *out) {
    valve_config c;
    valve_config_defaults(&c);
    if (valve_config_from_json(&c, json, what)) return -1;
    *out = valve_config_schedule(&c);
    return 0;
}

/* A stored config completed with the settings added since (their defaults: the behaviour
 * before them), so that an older run resumes. */
static char *complete_config(void *user, const char *json, const char *what) {
    (void)user;
    valve_config c;
    valve_config_defaults(&c);
    if (valve_config_from_json(&c, json, what)) return NULL;
    char *full = valve_config_to_json(&c);
    if (!full) hg_fail("out of memory");
    return full;
}

/* A resumed run continues on the data set it was trained on (its manifest's hash). */
static int same_data(void *user, const hg_st_file *last) {
    const valve_run_ctx *v = user;
    const char *m = hg_st_meta_get(last, "data_manifest");
    if (m && strcmp(m, v->manifest) && strcmp(m, v->manifest_legacy))
        return hg_fail("%s/manifest.json is %s, %s was trained on %s (%s): --resume continues a run on its own data "
                       "set", v->data, v->manifest, last->path,
                       hg_st_meta_get(last, "data") ? hg_st_meta_get(last, "data") : "another data set", m);
    return 0;
}

int valve_train(const valve_config *cfg, const char *data, const char *out, bool resume, bool quiet) {
    return valve_train_keep(cfg, data, out, resume, quiet, NULL, NULL);
}

int valve_train_keep(const valve_config *cfg_in, const char *data, const char *out, bool resume, bool quiet,
                     float **params_out, int64_t *numel_out) {
    if (params_out) *params_out = NULL;
    if (numel_out) *numel_out = 0;
    valve_config cfg = *cfg_in;
    const bool root = valve_dist_rank() == 0;
    if (cfg.global_batch == 0) cfg.global_batch = valve_dist_size(); /* one sample per process */
    hg_set_num_threads(cfg.threads); /* OpenBLAS on one thread too: the same sums whatever the threads */

    valve_dataset train = {0}, val = {0};
    valve_templates tpl = {0};
    valve_model model = {0};
    char *config_json = NULL;
    valve_run_ctx v = {.cfg = &cfg, .model = &model, .train = &train, .val = &val, .data = data, .out = out};
    int status = CLI_FAIL;
    /* Every rank: data, templates, model (the run folder is not touched before they are all
     * fine); rank 0: the data set as checkpoints record it. */
    int bad = 0;
    if (valve_dataset_load(&train, data, "train", cfg.image_size)) bad = train_fail("%s", hg_error());
    if (!bad && valve_dataset_load(&val, data, "val", cfg.image_size)) {
        if (!strstr(hg_error(), "no case in split")) bad = train_fail("%s", hg_error());
        else if (root)
            fprintf(stderr, "valve train: %s has no val split: no validation, best.safetensors is the last model\n", data);
    }
    for (int d = 0; d < 2 && !bad; d++) {
        const valve_dataset *ds = d ? &val : &train;
        for (int i = 0; i < ds->n && !bad; i++)
            for (int a = 0; a < 16 && !bad; a++)
                if (fabs((&ds->cases[i].image->affine[0][0])[a] - (&train.cases[0].image->affine[0][0])[a]) > 1e-6)
                    bad = train_fail("%s: its voxel-to-world affine differs from %s's: the model needs one voxel frame "
                                     "for all images (align them with valve prep)", ds->cases[i].name, train.cases[0].name);
    }
    if (!bad && valve_templates_builtin(&tpl, cfg.image_size, train.cases[0].image->affine,
                                        cfg.points_wall + 3 * cfg.points_leaflet))
        bad = train_fail("template: %s", hg_error());
    if (!bad) {
        hg_rng init_rng;
        hg_rng_seed(&init_rng, hg_train_seed(cfg.seed, HG_STREAM_INIT, 0));
        if (valve_model_init(&model, &cfg, &tpl, &init_rng)) bad = train_fail("model: %s", hg_error());
    }
    if (!bad && root && valve_manifest_hash(data, v.manifest, v.manifest_legacy)) bad = train_fail("%s", hg_error());
    else if (!bad && root && !realpath(data, v.dir)) bad = train_fail("%s: %s", data, strerror(errno));
    if (!bad && !(config_json = valve_config_to_json(&cfg))) bad = train_fail("out of memory");
    if (agree(bad)) goto done;

    v.voxel_mm = sqrt(tpl.voxel_to_world[0][0] * tpl.voxel_to_world[0][0] +
                      tpl.voxel_to_world[1][0] * tpl.voxel_to_world[1][0] +
                      tpl.voxel_to_world[2][0] * tpl.voxel_to_world[2][0]);
    char frame[16 * 26];
    valve_format_affine(tpl.voxel_to_world, frame, sizeof frame);
    const hg_st_meta meta[] = {{"model", cfg.model}, {"voxel_to_world", frame}, {"data", v.dir},
                               {"data_manifest", v.manifest}};
    hg_train_column columns[C_N] = {
        [C_CHAMFER] = {"chamfer", 0, false, "chamfer"}, [C_REG] = {"reg", 0, false, cfg.reg},
        [C_COMP + 0] = {"chamfer_wall"}, [C_COMP + 1] = {"chamfer_leaflet1"}, [C_COMP + 2] = {"chamfer_leaflet2"},
        [C_COMP + 3] = {"chamfer_leaflet3"}, [C_ALPHA] = {"alpha_closed", 6}, [C_MIXED] = {"alpha_mixed", 0, true},
        [C_VALIDITY] = {"validity", 0, false, cfg.validity_weight > 0 ? "validity" : NULL},
    };
    const bool by_loss = !strcmp(cfg.best_by, "loss");
    hg_train_opts o = {
        .name = "valve train", .run_dir = out, .resume = resume, .quiet = quiet, .params = model.params,
        .n_samples = train.n, .global_batch = cfg.global_batch, .epochs = cfg.epochs, .max_steps = cfg.max_steps,
        .checkpoint_every = cfg.checkpoint_every, .seed = cfg.seed, .schedule = valve_config_schedule(&cfg),
        .loss = sample_loss, .columns = columns, .n_columns = C_N, .sample_name = case_name, .name_column = "case",
        .n_val = val.n, .validate = val_value, .val_column = by_loss ? "val_loss" : "val_chamfer",
        .val_label = by_loss ? "val loss" : "val chamfer",
        .fallback_column = C_CHAMFER, .on_start = print_start, .on_epoch = draw_curves,
        .config_json = config_json, .may_change = may_change, .schedule_of = stored_schedule,
        .complete_config = complete_config,
        .meta = meta, .n_meta = 4, .legacy_name = hg_unet_legacy_name, .check_resume = same_data,
        .comm = valve_dist_comm(), .user = &v,
    };
    if (hg_train(&o, NULL)) goto done;
    status = CLI_OK;
    if (params_out) { /* float32: the model's store (model.c) */
        hg_params *P = model.params;
        size_t bytes = (size_t)P->numel * sizeof(float);
        if (P->dtype != HG_F32 || !(*params_out = malloc(bytes))) {
            status = train_fail("cannot hand back the parameters (%s)", P->dtype != HG_F32 ? "not float32" : "memory");
        } else {
            memcpy(*params_out, P->data, bytes);
            if (numel_out) *numel_out = P->numel;
        }
    }
done:
    free(config_json);
    valve_model_free(&model);
    valve_templates_free(&tpl);
    valve_dataset_free(&train);
    valve_dataset_free(&val);
    return status;
}
static int train_command(int argc, char **argv) {
    const char *cmd = "train";
    valve_config cfg;
    valve_config_defaults(&cfg);
    const char *data = NULL, *out = NULL, *config = NULL;
    bool resume = false, quiet = false, print_config = false;
    for (int i = 1; i < argc; i++) { /* the files first: flags override them */
        if (cli_is_help(argv[i])) break;
        if (!strcmp(argv[i], "--out") || !strcmp(argv[i], "--data") || !strcmp(argv[i], "--config")) {
            const char *v = cli_value(cmd, argc, argv, &i);
            if (!v) return CLI_USAGE;
            const char *o = argv[i - 1];
            if (!strcmp(o, "--out")) out = v; else if (!strcmp(o, "--data")) data = v; else config = v;
        } else if (!strcmp(argv[i], "--resume")) {
            resume = true;
        }
    }
    char run_config[4200] = "";
    if (resume) { /* the run's settings; --config and flags may only repeat them (checked below) */
        if (!out) return cli_usage(cmd, "--resume needs --out RUN");
        snprintf(run_config, sizeof run_config, "%s/config.json", out);
        if (valve_config_load(&cfg, run_config)) return cli_fail(cmd, "%s", hg_error());
    }
    valve_config stored = cfg;
    if (config && valve_config_load(&cfg, config)) return cli_fail(cmd, "%s", hg_error());
    char data_of_run[4096];
    if (resume && !data) { /* the data set the run was trained on, as its checkpoint names it */
        char p[4200];
        snprintf(p, sizeof p, "%s/last.safetensors", out);
        hg_st_file *f = hg_st_read(p);
        if (!f) return cli_fail(cmd, "%s", hg_error());
        const char *d = hg_st_meta_get(f, "data");
        if (d) snprintf(data_of_run, sizeof data_of_run, "%s", d);
        hg_st_free(f);
        if (!d) return cli_usage(cmd, "--data DIR is required: %s does not name its data set", p);
        data = data_of_run;
    }
    for (int i = 1; i < argc; i++) {
        if (cli_is_help(argv[i])) {
            fputs(usage, stdout);
            valve_config_help(stdout);
            printf("\nthis binary: %s\n", valve_dist_mpi_built() ? "built with MPI: run it under mpirun -np N for "
                                                                  "data-parallel training (docs/mpi.md)"
                                                                : "built without MPI (make MPI=1 makes bin/valve-mpi)");
            return CLI_OK;
        }
        if (!strcmp(argv[i], "--out") || !strcmp(argv[i], "--data") || !strcmp(argv[i], "--config")) { i++; continue; }
        if (!strcmp(argv[i], "--print-config")) { print_config = true; continue; }
        if (!strcmp(argv[i], "--preset")) { /* in its place: it replaces what came before */
            const char *v = cli_value(cmd, argc, argv, &i);
            if (!v) return CLI_USAGE;
            if (valve_config_preset(&cfg, v)) return cli_usage(cmd, "--preset: %s", hg_error());
            continue;
        }
        if (!strcmp(argv[i], "--resume") || !strcmp(argv[i], "--quiet")) { quiet |= argv[i][2] == 'q'; continue; }
        int k = valve_config_flag(&cfg, argc, argv, &i);
        if (k < 0) return cli_usage(cmd, "%s", hg_error());
        if (k == 0) return cli_usage(cmd, "unknown option %s", argv[i]);
    }
    if (print_config) {
        if (valve_config_check(&cfg)) return cli_usage(cmd, "%s", hg_error());
        char *json = valve_config_to_json(&cfg);
        if (!json) return cli_fail(cmd, "out of memory");
        printf("%s\n", json);
        free(json);
        return CLI_OK;
    }
    if (!data) return cli_usage(cmd, "--data DIR is required");
    if (!out) return cli_usage(cmd, "--out RUN is required");
    if (valve_config_check(&cfg)) return cli_usage(cmd, "%s", hg_error());
    if (resume) { /* only the length of the run and the machine's settings may change */
        if (cfg.global_batch == 0) cfg.global_batch = stored.global_batch; /* a preset's 0: as resolved when stored */
        valve_config a = cfg;
        keep_changeable(&a, &stored);
        char key[64], va[256], vb[256];
        int d = valve_config_diff(&stored, &a, key, sizeof key, va, vb, sizeof va);
        if (d < 0) return cli_fail(cmd, "out of memory");
        if (d || memcmp(&a, &stored, sizeof a))
            return cli_usage(cmd, "--resume continues %s with its own settings: %s is %s in %s, %s %s; only epochs, "
                                  "max_steps, checkpoint_every, threads and (for the steps to come) lr_drop_step and "
                                  "lr_drop_factor may change", out, d ? key : "a setting", d ? va : "?", run_config,
                             d ? vb : "?", config ? "in --config and the flags" : "given");
    }
    return valve_train(&cfg, data, out, resume, quiet);
}

/* `valve train` is the one command that runs under mpirun: MPI lives for its duration. */
int cmd_train(int argc, char **argv) {
    if (valve_dist_init(&argc, &argv)) {
        fprintf(stderr, "valve train: %s\n", hg_error());
        return CLI_FAIL;
    }
    int rc = train_command(argc, argv);
    valve_dist_finalize();
    return rc;
}
