/* valve train: fit a model of the paper (model.h) to a data set (dataset.h).
 *
 * A step is one global batch of G = global_batch samples and one Adam update with the mean of
 * their gradients. An epoch is the train split in the order shuffled from (seed, ORDER, e),
 * cut into ceil(n / G) consecutive batches (the last one may be smaller; its mean is over the
 * samples it has). Sample j of epoch e has the global index k = e n + j.
 *
 * Reproducibility: every random stream is seeded from (seed, stream, index) -- the data order
 * of epoch e from (seed, ORDER, e), the augmentation, dropout and point sampling of sample k
 * from (seed, SAMPLE, k) -- so a run is a pure function of its configuration, and a
 * checkpoint needs only the weights, Adam's state and the step count to continue bit for bit.
 * With G = 1 (one process, the default) sample k is step k: the single-sample loop as before.
 *
 * Data parallel (dist.h, docs/mpi.md): under `mpirun -np N` (a binary built with make MPI=1)
 * rank r takes samples r, r + N, r + 2N, ... of every global batch; each rank sums its
 * samples' gradients (each computed alone, then added), one allreduce sums the ranks' sums,
 * and every rank divides by the batch size and takes the same Adam step: the ranks stay in
 * lockstep, and since a sample's randomness depends on k alone, the result depends on N only
 * through the order of the floating-point sums. G defaults to N (one sample per rank). Rank 0
 * alone writes the run folder; validation cases are split over the ranks and their Chamfer
 * summed. The ranks agree after every phase that can fail, so an error on one rank stops all
 * of them with its message; a failed collective (a dead rank) aborts the job.
 *
 * Files in the run folder (all written atomically, except the append-only logs):
 *   config.json         the configuration (also stored in every checkpoint)
 *   last.safetensors    parameters + Adam state + step, every checkpoint_every steps
 *   best.safetensors    parameters of the best validation Chamfer so far
 *   log.csv             one row per step: loss terms (batch means), case(s), seconds
 *   val.csv             one row per validation: epoch, step, mean Chamfer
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
#include "tensor/atomic_file.h"
#include "nn/checkpoint.h"
#include "tensor/optim.h"
#include <math.h>
#include <omp.h>
#include <unistd.h>

enum { STREAM_INIT = 1, STREAM_ORDER = 2, STREAM_SAMPLE = 3, STREAM_VAL = 4 };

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

/* A collective that failed: the job cannot agree on anything any more. */
static _Noreturn void lost_the_job(void) {
    train_fail("%s: ending the job", hg_error());
    valve_dist_abort(CLI_FAIL);
}

/* Every rank's verdict on a phase that may fail on some ranks only: 0 when all succeeded,
 * -1 on every rank otherwise (a failing rank has printed its reason). */
static int agree(int local_rc) {
    int64_t bad = local_rc != 0;
    if (valve_dist_allreduce_max_i64(&bad, 1)) lost_the_job();
    return bad ? -1 : 0;
}

/* FNV-1a over the parameters: equal on all ranks while they are in lockstep. */
static int64_t params_hash(const hg_params *p) {
    return (int64_t)(valve_fnv1a64(p->data, (size_t)p->numel * hg_dtype_size(p->dtype)) >> 1);
}

/* The data set a run trains on, as its checkpoints record it: the folder (absolute) and the
 * hash of its manifest.json (rundir.h). */
typedef struct run_data { char dir[4096], manifest[32]; } run_data;

/* The settings a resumed run may change (see usage), copied from `from` into a, so that what is
 * left to compare is what must not change. */
static void keep_changeable(valve_config *a, const valve_config *from) {
    a->epochs = from->epochs;
    a->max_steps = from->max_steps;
    a->checkpoint_every = from->checkpoint_every;
    a->threads = from->threads;
    a->lr_drop_step = from->lr_drop_step;     /* checked against the steps taken: valve_train */
    a->lr_drop_factor = from->lr_drop_factor;
}

static int save_checkpoint(const char *path, const valve_model *m, hg_adam *adam, const char *config_json,
                           const train_state *st, const run_data *rd) {
    char step[32], best[40], best_step[32], frame[16 * 26];
    snprintf(step, sizeof step, "%lld", (long long)st->step);
    snprintf(best, sizeof best, "%.17g", st->best_val);
    snprintf(best_step, sizeof best_step, "%lld", (long long)st->best_step);
    valve_format_affine(m->tpl->voxel_to_world, frame, sizeof frame);
    hg_st_meta meta[] = {{"step", step}, {"best_val", best}, {"best_step", best_step}, {"model", m->cfg.model},
                         {"voxel_to_world", frame}, {"data", rd->dir}, {"data_manifest", rd->manifest}};
    hg_checkpoint ck = {.params = m->params, .adam = adam, .config = config_json, .meta = meta, .n_meta = 7};
    return hg_checkpoint_save(path, &ck);
}

/* Mean validation Chamfer (the loss's accuracy term) over the cases, in eval mode with fixed
 * point samples per case; rank r takes cases r, r + N, ..., the sums are added over the ranks.
 * Collective: 0 on every rank, or -1 on every rank (the failing one printed why). */
static int validate(hg_ctx *c, const valve_model *m, const valve_dataset *val, double *mean_acc) {
    bool was_grad = hg_set_grad_enabled(c, false), was_train = c->training;
    c->training = false;
    double red[2] = {0, 0}; /* failures, sum of Chamfer */
    int rank = valve_dist_rank(), nproc = valve_dist_size();
    for (int i = rank; i < val->n && !red[0]; i += nproc) {
        hg_rng r;
        hg_rng_seed(&r, valve_seed(m->cfg.seed, STREAM_VAL, (uint64_t)i));
        valve_forward f;
        tensor *gt[VALVE_N_COMP];
        valve_loss_terms terms;
        if (valve_model_forward(c, m, valve_image_tensor(c, val->cases[i].image), NULL, &f) ||
            valve_gt_points(c, &val->cases[i], &m->cfg, &r, m->tpl->world_to_voxel, gt) ||
            !valve_loss(c, m, &f, gt, &r, &terms)) {
            train_fail("validation (%s): %s", val->cases[i].name, hg_error());
            red[0] = 1;
        } else {
            red[1] += terms.acc;
        }
        hg_ctx_reset(c);
    }
    hg_set_grad_enabled(c, was_grad);
    c->training = was_train;
    if (valve_dist_allreduce_sum(red, red, 2, HG_F64)) lost_the_job();
    *mean_acc = red[1] / val->n;
    return red[0] ? -1 : 0;
}

/* Keep the header and the rows of steps <= `step` of an existing log (after a resume). */
static int truncate_log(const char *path, int64_t step) {
    char *txt = valve_read_text(path);
    if (!txt) return -1;
    char *out = malloc(strlen(txt) + 1), *o = out;
    if (!out) { free(txt); return hg_fail("%s: out of memory", path); }
    bool header = true;
    for (char *line = txt, *next; *line; line = next) {
        next = strchr(line, '\n');
        next = next ? next + 1 : line + strlen(line);
        if (header || strtoll(line, NULL, 10) <= step) {
            memcpy(o, line, (size_t)(next - line));
            o += next - line;
        }
        header = false;
    }
    *o = 0;
    int rc = hg_write_text_atomic(path, out);
    free(out);
    free(txt);
    return rc;
}

static void format_eta(double s, char *buf, size_t n) {
    if (!(s >= 0) || s > 1e8) { snprintf(buf, n, "?"); return; }
    long t = (long)s;
    if (t >= 3600) snprintf(buf, n, "%ldh%02ldm", t / 3600, t / 60 % 60);
    else snprintf(buf, n, "%ldm%02lds", t / 60, t % 60);
}

/* The sums reduced over the ranks after every step: failures, then the loss terms. */
enum { R_FAILED, R_NONFINITE, R_TOTAL, R_ACC, R_REG, R_COMP, R_ALPHA = R_COMP + VALVE_N_COMP, R_MIXED, R_VALIDITY, R_N };

/* One sample's forward and backward, its gradient added to params->grad. 0, or -1 after
 * printing why; a non-finite loss sets *nonfinite (nothing is added). */
static int train_sample(hg_ctx *c, const valve_model *m, const valve_config *cfg, const valve_case *cs0,
                        uint64_t k, double voxel_mm, valve_loss_terms *terms, bool *nonfinite, int64_t step) {
    hg_rng r;
    hg_rng_seed(&r, valve_seed(cfg->seed, STREAM_SAMPLE, k));
    *terms = (valve_loss_terms){0};
    const valve_case *cs = cs0;
    valve_case aug = {0};
    bool augmented = cfg->aug_prob > 0 && cfg->aug_mm > 0 && hg_rng_uniform(&r) < cfg->aug_prob;
    if (augmented) {
        if (valve_augment(cs, &r, cfg->aug_sigma * voxel_mm, cfg->aug_mm, !strcmp(cfg->aug_dist, "uniform"), &aug))
            return train_fail("step %lld (%s): augmentation: %s", (long long)step + 1, cs0->name, hg_error()), -1;
        cs = &aug;
    }
    c->training = true;
    hg_set_grad_enabled(c, true);
    valve_forward f;
    tensor *gt[VALVE_N_COMP], *loss = NULL;
    int rc = 0;
    if (valve_model_forward(c, m, valve_image_tensor(c, cs->image), &r, &f) ||
        valve_gt_points(c, cs, cfg, &r, m->tpl->world_to_voxel, gt) || !(loss = valve_loss(c, m, &f, gt, &r, terms))) {
        rc = -1;
    } else if (!isfinite(terms->total)) {
        *nonfinite = true;
        train_fail("step %lld (%s): the loss is %g (chamfer %g, %s %g): stopping", (long long)step + 1, cs0->name,
                   terms->total, terms->acc, cfg->reg, terms->reg);
    } else {
        rc = hg_backward(c, loss);
    }
    if (rc) train_fail("step %lld (%s): %s", (long long)step + 1, cs0->name, hg_error());
    valve_case_free(&aug);
    hg_ctx_reset(c);
    return rc;
}

int valve_train(const valve_config *cfg, const char *data, const char *out, bool resume, bool quiet) {
    return valve_train_keep(cfg, data, out, resume, quiet, NULL, NULL);
}

int valve_train_keep(const valve_config *cfg_in, const char *data, const char *out, bool resume, bool quiet,
                     float **params_out, int64_t *numel_out) {
    if (params_out) *params_out = NULL;
    if (numel_out) *numel_out = 0;
    valve_config cfg = *cfg_in;
    const int rank = valve_dist_rank(), nproc = valve_dist_size();
    const bool root = rank == 0;
    quiet = quiet || !root;
    if (cfg.global_batch == 0) cfg.global_batch = nproc; /* one sample per process */
    if (cfg.global_batch < nproc) {
        if (root) train_fail("global_batch %d is smaller than the %d processes: every process needs a sample of "
                             "each batch", cfg.global_batch, nproc);
        return CLI_FAIL;
    }
    char config_path[4200], last_path[4200], best_path[4200], log_path[4200], val_path[4200];
    snprintf(config_path, sizeof config_path, "%s/config.json", out);
    snprintf(last_path, sizeof last_path, "%s/last.safetensors", out);
    snprintf(best_path, sizeof best_path, "%s/best.safetensors", out);
    snprintf(log_path, sizeof log_path, "%s/log.csv", out);
    snprintf(val_path, sizeof val_path, "%s/val.csv", out);
    hg_set_num_threads(cfg.threads); /* OpenBLAS on one thread too: the same sums whatever the threads */

    valve_dataset train = {0}, val = {0};
    valve_templates tpl = {0};
    valve_model model = {0};
    hg_adam *adam = NULL;
    hg_ctx *c = NULL;
    FILE *log = NULL, *vlog = NULL;
    char *config_json = NULL, *names = NULL;
    int64_t *order = NULL;
    void *acc = NULL;
    int status = CLI_FAIL;
    train_state st = {.step = 0, .best_val = INFINITY, .best_step = -1};

    valve_runlock lock = {.fd = -1};
    run_data rd = {0};
    /* Phase 1, every rank: data, templates, model, optimizer (the run folder is not touched
     * before they are all fine). */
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
        hg_rng_seed(&init_rng, valve_seed(cfg.seed, STREAM_INIT, 0));
        if (valve_model_init(&model, &cfg, &tpl, &init_rng)) bad = train_fail("model: %s", hg_error());
    }
    if (!bad) {
        adam = hg_adam_new(model.params, cfg.lr);
        c = hg_ctx_new(0, 0);
        if (!adam || !c) bad = train_fail("%s", hg_error());
    }
    if (agree(bad)) goto done;
    hg_params *P = model.params;
    const int64_t n_train = train.n, G = cfg.global_batch;
    const int64_t steps_per_epoch = (n_train + G - 1) / G;
    const bool accumulate = G > nproc; /* some rank has several samples per batch */
    order = malloc(sizeof(int64_t) * (size_t)n_train);
    names = malloc((size_t)G * 64 + 1);
    if (accumulate) acc = malloc((size_t)P->numel * hg_dtype_size(P->dtype));
    if (agree(!order || !names || (accumulate && !acc) ? train_fail("out of memory") : 0)) goto done;

    /* Phase 2, rank 0: the run folder, locked for the run's life (rundir.h); a fresh run does
     * not start over another one; a resumed one continues from its checkpoint if that agrees
     * with config.json and with the data set. Then every rank starts from rank 0's weights and
     * optimizer state. */
    bad = 0;
    if (root) {
        if (valve_runlock_take(&lock, out) || valve_manifest_hash(data, rd.manifest)) bad = train_fail("%s", hg_error());
        else if (!realpath(data, rd.dir)) bad = train_fail("%s: %s", data, strerror(errno));
        /* (a folder whose run never reached a checkpoint holds no weights to mix up: it is reused) */
        const char *own[] = {"last.safetensors", "best.safetensors"};
        struct stat sb;
        for (int k = 0; k < 2 && !bad && !resume; k++) {
            char p[4200];
            snprintf(p, sizeof p, "%s/%s", out, own[k]);
            if (lstat(p, &sb) == 0)
                bad = train_fail("%s holds a run already (%s): continue it with --resume, or choose another --out",
                                 out, own[k]);
        }
    }
    if (root && resume && !bad) {
        hg_checkpoint ck = {.params = P, .adam = adam, .legacy_name = hg_unet_legacy_name};
        hg_st_file *f = NULL;
        char *ck_config = NULL;
        if (hg_checkpoint_load(last_path, &ck, HG_CKPT_STRICT, &ck_config) || !(f = hg_st_read(last_path))) {
            bad = train_fail("%s", hg_error());
        } else {
            const char *m = hg_st_meta_get(f, "data_manifest");
            if (!hg_st_meta_get(f, "step") || !hg_st_meta_get(f, "best_val") || !hg_st_meta_get(f, "best_step"))
                bad = train_fail("%s: not a valve training checkpoint (no step metadata)", last_path);
            else if (hg_st_meta_i64(f, "step", 0, HG_ST_MAX_COUNT, &st.step) ||
                     hg_st_meta_i64(f, "best_step", -1, st.step, &st.best_step) ||
                     hg_st_meta_f64(f, "best_val", 0, INFINITY, &st.best_val))
                bad = train_fail("%s", hg_error());
            else if (st.step != adam->step)
                bad = train_fail("%s: metadata step %lld but adam.step %lld: not one checkpoint", last_path,
                                 (long long)st.step, (long long)adam->step);
            else if (m && strcmp(m, rd.manifest))
                bad = train_fail("%s/manifest.json is %s, %s was trained on %s (%s): --resume continues a run on its "
                                 "own data set", data, rd.manifest, last_path,
                                 hg_st_meta_get(f, "data") ? hg_st_meta_get(f, "data") : "another data set", m);
        }
        hg_st_free(f);
        valve_config stored, trained;
        valve_config_defaults(&stored);
        valve_config_defaults(&trained);
        if (!bad && valve_config_load(&stored, config_path)) bad = train_fail("%s", hg_error());
        if (!bad && (!ck_config || valve_config_from_json(&trained, ck_config, last_path)))
            bad = train_fail("%s", ck_config ? hg_error() : "no config in the checkpoint");
        if (!bad) {
            char key[64], va[256], vb[256];
            keep_changeable(&trained, &stored);
            int d = valve_config_diff(&stored, &trained, key, sizeof key, va, vb, sizeof va);
            if (d < 0) bad = train_fail("out of memory");
            else if (d)
                bad = train_fail("%s does not belong to %s: %s is %s there, %s in the checkpoint (config.json of "
                                 "another run?)", config_path, last_path, key, va, vb);
        }
        free(ck_config);
        if (!bad && !valve_config_same_lr(&stored, &cfg, st.step))
            bad = train_fail("%s has taken %lld steps with its learning-rate schedule (lr %g, lr_drop_step %lld, "
                             "lr_drop_factor %g): a resumed run may change it only from step %lld on", out,
                             (long long)st.step, stored.lr, (long long)stored.lr_drop_step, stored.lr_drop_factor,
                             (long long)st.step);
        if (!bad && truncate_log(log_path, st.step)) bad = train_fail("%s", hg_error());
        if (!bad && access(val_path, F_OK) == 0 && truncate_log(val_path, st.step)) bad = train_fail("%s", hg_error());
        if (!bad) fprintf(stderr, "valve train: resuming %s at step %lld\n", out, (long long)st.step);
    }
    config_json = valve_config_to_json(&cfg);
    if (!bad && !config_json) bad = train_fail("%s", hg_error());
    if (root && !bad) {
        if (hg_write_text_atomic(config_path, config_json)) bad = train_fail("%s", hg_error());
        if (!bad && !(log = hg_open_log(log_path, !resume))) bad = train_fail("%s", hg_error());
        if (!bad && !resume)
            fprintf(log, "step,epoch,case,loss,chamfer,reg,chamfer_wall,chamfer_leaflet1,chamfer_leaflet2,"
                         "chamfer_leaflet3,alpha_closed,alpha_mixed,validity,seconds\n");
        if (!bad && val.n) {
            bool fresh = access(val_path, F_OK) != 0 || !resume;
            if (!(vlog = hg_open_log(val_path, fresh))) bad = train_fail("%s", hg_error());
            else if (fresh)
                fprintf(vlog, "step,epoch,val_chamfer,best\n");
        }
    }
    if (agree(bad)) goto done;
    if (valve_dist_bcast(P->data, P->numel * (int64_t)hg_dtype_size(P->dtype), 0) ||
        valve_dist_bcast(adam->m, adam->numel * (int64_t)hg_dtype_size(P->dtype), 0) ||
        valve_dist_bcast(adam->v, adam->numel * (int64_t)hg_dtype_size(P->dtype), 0) ||
        valve_dist_bcast(&adam->step, sizeof adam->step, 0) || valve_dist_bcast(&st, sizeof st, 0))
        lost_the_job();

    int64_t total = (int64_t)cfg.epochs * steps_per_epoch;
    if (cfg.max_steps > 0 && cfg.max_steps < total) total = cfg.max_steps;
    double voxel_mm = sqrt(tpl.voxel_to_world[0][0] * tpl.voxel_to_world[0][0] +
                           tpl.voxel_to_world[1][0] * tpl.voxel_to_world[1][0] +
                           tpl.voxel_to_world[2][0] * tpl.voxel_to_world[2][0]);
    bool tty = !quiet && isatty(STDERR_FILENO);
    double t_run = valve_now(), avg = 0;
    int64_t first = st.step;
    if (!quiet) {
        fprintf(stderr, "valve train: %s + %s, %d train / %d val cases, %lld steps, %lld parameters\n", cfg.model,
                cfg.reg, train.n, val.n, (long long)total, (long long)hg_params_count(P));
        if (nproc > 1 || G > 1)
            fprintf(stderr, "valve train: global batch %lld over %d process%s, %lld steps per epoch\n", (long long)G,
                    nproc, nproc > 1 ? "es" : "", (long long)steps_per_epoch);
    }
    size_t grad_bytes = (size_t)P->numel * hg_dtype_size(P->dtype);
    for (int64_t step = st.step; step < total; step++) {
        int64_t epoch = step / steps_per_epoch, batch = step % steps_per_epoch;
        if (batch == 0 || step == first) {
            hg_rng ro;
            hg_rng_seed(&ro, valve_seed(cfg.seed, STREAM_ORDER, (uint64_t)epoch));
            for (int64_t i = 0; i < n_train; i++) order[i] = i;
            hg_rng_shuffle(&ro, order, n_train);
        }
        double t0 = valve_now();
        /* this batch: positions [lo, hi) of the epoch's order; this rank's: lo + rank + N i */
        int64_t lo = batch * G, hi = lo + G < n_train ? lo + G : n_train, count = hi - lo;
        double red[R_N] = {0};
        int mine = 0;
        for (int64_t j = lo + rank; j < hi && !red[R_FAILED] && !red[R_NONFINITE]; j += nproc, mine++) {
            if (mine > 0) { /* the previous samples' sum waits in acc; this one starts from zero */
                if (mine == 1) memcpy(acc, P->grad, grad_bytes);
                else HG_DISPATCH(P->dtype, {
                    real *a = acc;
                    const real *g = P->grad;
                    for (int64_t i = 0; i < P->numel; i++) a[i] += g[i];
                });
                hg_params_zero_grad(P);
            }
            valve_loss_terms terms;
            bool nonfinite = false;
            if (train_sample(c, &model, &cfg, &train.cases[order[j]], (uint64_t)(epoch * n_train + j), voxel_mm,
                             &terms, &nonfinite, step))
                red[R_FAILED] = 1;
            red[R_NONFINITE] += nonfinite;
            red[R_TOTAL] += terms.total;
            red[R_ACC] += terms.acc;
            red[R_REG] += terms.reg;
            for (int k = 0; k < VALVE_N_COMP; k++) red[R_COMP + k] += terms.acc_comp[k];
            red[R_ALPHA] += terms.alpha_closed;
            red[R_VALIDITY] += terms.validity;
            /* wARAP: how often the weights mix the two rest shapes rather than pick one */
            red[R_MIXED] += !strcmp(cfg.reg, "warap") && terms.alpha_closed > 0.1 && terms.alpha_closed < 0.9;
        }
        if (mine > 1) HG_DISPATCH(P->dtype, { /* acc + the last sample's gradient */
            real *a = acc;
            const real *g = P->grad;
            for (int64_t i = 0; i < P->numel; i++) a[i] += g[i];
        });
        if (valve_dist_allreduce_sum(red, red, R_N, HG_F64)) lost_the_job();
        if (red[R_FAILED] || red[R_NONFINITE]) {
            if (root && red[R_NONFINITE])
                fprintf(stderr, "valve train: stopped at step %lld on a non-finite loss; the last checkpoint is %s\n",
                        (long long)step + 1, st.step > 0 ? last_path : "(none yet)");
            goto done;
        }
        /* the batch's gradient: the sum over the ranks of their sums, / count */
        if (valve_dist_allreduce_sum(mine > 1 ? acc : P->grad, P->grad, P->numel, P->dtype)) lost_the_job();
        if (count > 1) HG_DISPATCH(P->dtype, {
            real *g = P->grad, n = (real)count;
            for (int64_t i = 0; i < P->numel; i++) g[i] /= n;
        });
        adam->lr = valve_config_lr(&cfg, step);
        if (hg_adam_step(adam)) { /* the same gradient on every rank: all of them fail here */
            if (root) train_fail("step %lld: %s", (long long)step + 1, hg_error());
            goto done;
        }
        hg_params_zero_grad(P);
        double dt = valve_now() - t0;
        avg = step == first ? dt : 0.9 * avg + 0.1 * dt;
        st.step = step + 1;
        valve_loss_terms mean = {.total = red[R_TOTAL] / count, .acc = red[R_ACC] / count, .reg = red[R_REG] / count,
                                 .alpha_closed = red[R_ALPHA] / count, .validity = red[R_VALIDITY] / count};
        for (int k = 0; k < VALVE_N_COMP; k++) mean.acc_comp[k] = red[R_COMP + k] / count;
        if (root) {
            char *o = names;
            for (int64_t j = lo; j < hi; j++)
                o += snprintf(o, 64, "%s%.62s", j > lo ? "+" : "", train.cases[order[j]].name);
            fprintf(log, "%lld,%lld,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.6g,%d,%.9g,%.4f\n", (long long)st.step,
                    (long long)epoch + 1, names, mean.total, mean.acc, mean.reg, mean.acc_comp[0], mean.acc_comp[1],
                    mean.acc_comp[2], mean.acc_comp[3], mean.alpha_closed, (int)red[R_MIXED], mean.validity, dt);
            fflush(log);
        }
        bool epoch_end = st.step % steps_per_epoch == 0 || st.step == total;
        if (!quiet && (tty || epoch_end || st.step % 10 == 0)) {
            char eta[32];
            format_eta(avg * (double)(total - st.step), eta, sizeof eta);
            char validity[48] = "";
            if (cfg.validity_weight > 0) snprintf(validity, sizeof validity, ", validity %.4g", mean.validity);
            fprintf(stderr, "%sepoch %lld/%d step %lld/%lld  loss %.4g (chamfer %.4g, %s %.4g%s)  %.2f s/step  ETA %s%s",
                    tty ? "\r" : "", (long long)epoch + 1, cfg.epochs, (long long)st.step, (long long)total,
                    mean.total, mean.acc, cfg.reg, mean.reg, validity, avg, eta, tty ? "\033[K" : "\n");
        }
        if (epoch_end) {
            double v = mean.acc;
            if (val.n && validate(c, &model, &val, &v)) goto done;
            bool better = v < st.best_val || !val.n;
            bad = 0;
            if (better) {
                st.best_val = v;
                st.best_step = st.step;
                if (root && save_checkpoint(best_path, &model, NULL, config_json, &st, &rd)) bad = train_fail("%s", hg_error());
            }
            if (agree(bad)) goto done;
            if (vlog) {
                fprintf(vlog, "%lld,%lld,%.9g,%d\n", (long long)st.step, (long long)epoch + 1, v, better);
                fflush(vlog);
            }
            /* the figure of log.csv and val.csv so far; a failure to draw it stops nothing */
            if (root && valve_write_curves(out, cfg.reg))
                fprintf(stderr, "valve train: warning: curves.png not updated: %s\n", hg_error());
            if (!quiet && val.n)
                fprintf(stderr, "%sepoch %lld: val chamfer %.4g%s\n", tty ? "\n" : "", (long long)epoch + 1, v,
                        better ? " (best)" : "");
        }
        bool due = cfg.checkpoint_every > 0 ? st.step % cfg.checkpoint_every == 0 : epoch_end;
        if (due || st.step == total) {
            if (nproc > 1) { /* lockstep check: the same weights on every rank */
                int64_t hmax = params_hash(P), hmin = hmax;
                if (valve_dist_allreduce_max_i64(&hmax, 1) || valve_dist_allreduce_min_i64(&hmin, 1)) lost_the_job();
                if (hmax != hmin) {
                    if (root) train_fail("step %lld: the processes' weights differ (lost lockstep): stopping",
                                         (long long)st.step);
                    goto done;
                }
            }
            bad = root && save_checkpoint(last_path, &model, adam, config_json, &st, &rd) ? train_fail("%s", hg_error()) : 0;
            if (agree(bad)) goto done;
        }
    }
    if (tty) fputc('\n', stderr);
    if (!quiet)
        fprintf(stderr, "valve train: done, %lld steps in %.1f s; best val chamfer %.4g at step %lld; %s\n",
                (long long)(st.step - first), valve_now() - t_run, st.best_val, (long long)st.best_step, out);
    status = CLI_OK;
    if (params_out) { /* float32: the model's store (model.c) */
        size_t bytes = (size_t)P->numel * sizeof(float);
        if (P->dtype != HG_F32 || !(*params_out = malloc(bytes))) {
            status = train_fail("cannot hand back the parameters (%s)", P->dtype != HG_F32 ? "not float32" : "memory");
        } else {
            memcpy(*params_out, P->data, bytes);
            if (numel_out) *numel_out = P->numel;
        }
    }
done:
    valve_runlock_release(&lock, status != CLI_OK);
    if (log) fclose(log);
    if (vlog) fclose(vlog);
    free(acc);
    free(order);
    free(names);
    free(config_json);
    hg_ctx_free(c);
    hg_adam_free(adam);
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
