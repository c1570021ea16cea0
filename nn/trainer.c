/* The generic trainer (trainer.h): run folder, resume, the step loop, validation, checkpoints. */
#include "trainer.h"
#include "../tensor/atomic_file.h"
#include "../tensor/error.h"
#include "../tensor/optim.h"
#include "../tensor/text.h"
#include <cjson/cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

/* ---- seeds and the schedule --------------------------------------------------------------- */
static uint64_t mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

uint64_t hg_train_seed(uint64_t seed, uint64_t stream, uint64_t index) {
    return mix(mix(mix(seed + 0x9e3779b97f4a7c15ull) ^ (stream * 0xd1b54a32d192ed03ull)) + index);
}

double hg_lr_at(const hg_lr_schedule *s, int64_t step) {
    return s->drop_step > 0 && step >= s->drop_step ? s->lr * s->drop_factor : s->lr;
}

/* The first step whose rate is not lr (INT64_MAX: none). */
static int64_t first_dropped_step(const hg_lr_schedule *s) {
    return s->drop_step > 0 && s->drop_factor != 1 ? s->drop_step : INT64_MAX;
}

bool hg_lr_same(const hg_lr_schedule *a, const hg_lr_schedule *b, int64_t steps) {
    if (steps <= 0) return true;
    if (a->lr != b->lr) return false;
    int64_t da = first_dropped_step(a), db = first_dropped_step(b);
    if (da >= steps && db >= steps) return true; /* both constant over the steps taken */
    return da == db && a->drop_factor == b->drop_factor;
}

int64_t hg_train_total_steps(const hg_train_opts *o) {
    int64_t G = o->global_batch > 0 ? o->global_batch : (o->comm ? o->comm->size : 1);
    int64_t total = (int64_t)o->epochs * ((o->n_samples + G - 1) / G);
    return o->max_steps > 0 && o->max_steps < total ? o->max_steps : total;
}

/* ---- settings as JSON ---------------------------------------------------------------------- */
static bool skipped(const char *key, const char *const *skip) {
    for (; skip && *skip; skip++)
        if (!strcmp(key, *skip)) return true;
    return false;
}

/* The first key of a (in order) that b lacks or holds another value for: 1, 0, -1. */
static int first_diff(const cJSON *a, const cJSON *b, const char *const *skip, bool a_first, char *key, size_t nk,
                      char *va, char *vb, size_t nv) {
    for (const cJSON *x = a->child; x; x = x->next) {
        if (skipped(x->string, skip)) continue;
        const cJSON *y = cJSON_GetObjectItemCaseSensitive(b, x->string);
        char *sx = cJSON_PrintUnformatted(x), *sy = y ? cJSON_PrintUnformatted(y) : NULL;
        int rc = !sx || (y && !sy) ? -1 : !y || strcmp(sx, sy) ? 1 : 0;
        if (rc == 1) {
            snprintf(key, nk, "%s", x->string);
            snprintf(a_first ? va : vb, nv, "%s", sx);
            snprintf(a_first ? vb : va, nv, "%s", y ? sy : "absent");
        }
        free(sx);
        free(sy);
        if (rc) return rc < 0 ? hg_fail("out of memory") : 1;
    }
    return 0;
}

int hg_train_config_diff(const char *a, const char *b, const char *const *skip, char *key, size_t nk, char *va,
                         char *vb, size_t nv) {
    cJSON *oa = cJSON_Parse(a), *ob = cJSON_Parse(b);
    int rc;
    if (!cJSON_IsObject(oa) || !cJSON_IsObject(ob)) rc = hg_fail("settings: not a JSON object");
    else if (!(rc = first_diff(oa, ob, skip, true, key, nk, va, vb, nv)))
        rc = first_diff(ob, oa, skip, false, key, nk, va, vb, nv);
    cJSON_Delete(oa);
    cJSON_Delete(ob);
    return rc;
}

/* ---- the run folder's lock ------------------------------------------------------------------ */
typedef struct runlock {
    int fd;           /* -1: not held */
    bool created;     /* the folder did not exist before */
    char dir[4096];
} runlock;

/* Create dir if needed and take its lock (flock, released by the kernel however the process
 * ends); -1 + hg_error naming the holder when another process has it. */
static int runlock_take(runlock *l, const char *dir) {
    l->fd = -1;
    snprintf(l->dir, sizeof l->dir, "%s", dir);
    struct stat st;
    l->created = stat(dir, &st) != 0;
    if (hg_mkdirs(dir)) return hg_fail("%s: cannot create the run folder: %s", dir, strerror(errno));
    char path[4200];
    snprintf(path, sizeof path, "%s/lock", dir);
    for (int attempt = 0; attempt < 10; attempt++) {
        int fd = open(path, O_RDWR | O_CREAT | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, 0644);
        if (fd < 0) return hg_fail("%s: cannot open the run's lock: %s", path, strerror(errno));
        struct stat fs, ps;
        if (fstat(fd, &fs) || !S_ISREG(fs.st_mode)) {
            close(fd);
            return hg_fail("%s: the run's lock is not a regular file", path);
        }
        if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
            int e = errno;
            char who[256] = "";
            ssize_t n = pread(fd, who, sizeof who - 1, 0);
            close(fd);
            who[n > 0 ? n : 0] = 0;
            who[strcspn(who, "\n")] = 0;
            if (e == EWOULDBLOCK)
                return hg_fail("%s is in use by another run (%s): wait for it to end, or choose another --out", dir,
                               who[0] ? who : "holder unknown");
            return hg_fail("%s: cannot lock: %s", path, strerror(e));
        }
        /* a releasing run may have removed the file after we opened it: lock the one in place */
        if (stat(path, &ps) || ps.st_ino != fs.st_ino || ps.st_dev != fs.st_dev) { close(fd); continue; }
        char me[256], host[64] = "?", when[40];
        gethostname(host, sizeof host);
        host[sizeof host - 1] = 0;
        time_t now = time(NULL);
        struct tm tm;
        strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S UTC", gmtime_r(&now, &tm));
        int n = snprintf(me, sizeof me, "pid %d, started %s on %s\n", (int)getpid(), when, host);
        if (ftruncate(fd, 0) || pwrite(fd, me, (size_t)n, 0) != n) { /* only informative: go on */ }
        fcntl(fd, F_SETFL, 0);
        l->fd = fd;
        return 0;
    }
    return hg_fail("%s: cannot lock (the lock file keeps changing)", path);
}

static bool only_lock(const char *dir) { /* dir holds nothing but its lock file */
    DIR *d = opendir(dir);
    if (!d) return false;
    bool only = true;
    struct dirent *e;
    while (only && (e = readdir(d)))
        only = !strcmp(e->d_name, ".") || !strcmp(e->d_name, "..") || !strcmp(e->d_name, "lock");
    closedir(d);
    return only;
}

/* Release; a folder this run created and left holding nothing but the lock goes too (a
 * failed run leaves no empty folder behind). */
static void runlock_release(runlock *l, bool failed) {
    if (l->fd < 0) return;
    if (failed && l->created && only_lock(l->dir)) { /* removed while held: nobody can hold it */
        char path[4200];
        snprintf(path, sizeof path, "%s/lock", l->dir);
        unlink(path);
        rmdir(l->dir);
    }
    close(l->fd);
    l->fd = -1;
}

/* ---- the trainer -------------------------------------------------------------------------- */
typedef struct trainer {
    const hg_train_opts *o;
    int rank, nproc;
    hg_train_comm single;       /* o->comm, or a job of one */
    const hg_train_comm *comm;
    hg_adam *adam;
    hg_ctx *c;
    int64_t step, best_step;    /* the state a checkpoint holds beside the weights */
    double best_val;
    char config_path[4200], last_path[4200], best_path[4200], log_path[4200], val_path[4200];
} trainer;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* "NAME: message" on stderr, one line (control characters escaped), naming the rank in a
 * job of several. Returns -1. */
static int train_fail(const trainer *t, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int train_fail(const trainer *t, const char *fmt, ...) {
    char msg[2048];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    const char *name = t->o->name ? t->o->name : "train";
    if (t->nproc > 1) fprintf(stderr, "%s (rank %d of %d): ", name, t->rank, t->nproc);
    else fprintf(stderr, "%s: ", name);
    hg_fput_escaped(stderr, msg);
    fputc('\n', stderr);
    return -1;
}

/* A collective that failed: the job cannot agree on anything any more. */
static void lost_the_job(const trainer *t) {
    train_fail(t, "%s: ending the job", hg_error());
    t->comm->abort(1, t->comm->ctx);
    abort(); /* abort() must not return */
}

static void allreduce_sum(const trainer *t, const void *in, void *out, int64_t n, hg_dtype dt) {
    if (t->comm->allreduce_sum(in, out, n, dt, t->comm->ctx)) lost_the_job(t);
}

/* Every rank's verdict on a phase that may fail on some ranks only: 0 when all succeeded, -1 on
 * every rank otherwise (a failing rank has printed its reason). */
static int agree(const trainer *t, int local_rc) {
    int64_t bad = local_rc != 0;
    if (t->comm->allreduce_max_i64(&bad, 1, t->comm->ctx)) lost_the_job(t);
    return bad ? -1 : 0;
}

/* The single-process communicator. */
static int one_sum(const void *in, void *out, int64_t n, hg_dtype dt, void *ctx) {
    if (dt != HG_F32 && dt != HG_F64) return hg_fail("allreduce: dtype must be float32 or float64");
    if (in != out) memcpy(out, in, (size_t)n * hg_dtype_size(dt));
    return 0;
}
static int one_max(int64_t *x, int n, void *ctx) { return 0; }
static int one_bcast(void *buf, int64_t bytes, int root, void *ctx) { return 0; }
static void one_abort(int code, void *ctx) { exit(code); }

/* FNV-1a over the parameters: equal on all ranks while they are in lockstep. */
static int64_t params_hash(const hg_params *p) {
    return (int64_t)(hg_fnv1a64(p->data, (size_t)p->numel * hg_dtype_size(p->dtype)) >> 1);
}

static int save_checkpoint(const trainer *t, const char *path, bool with_adam) {
    const hg_train_opts *o = t->o;
    char step[32], best[40], best_step[32];
    snprintf(step, sizeof step, "%lld", (long long)t->step);
    snprintf(best, sizeof best, "%.17g", t->best_val);
    snprintf(best_step, sizeof best_step, "%lld", (long long)t->best_step);
    hg_st_meta *meta = malloc(sizeof *meta * (size_t)(3 + o->n_meta));
    if (!meta) return hg_fail("%s: out of memory", path);
    meta[0] = (hg_st_meta){"step", step};
    meta[1] = (hg_st_meta){"best_val", best};
    meta[2] = (hg_st_meta){"best_step", best_step};
    for (int k = 0; k < o->n_meta; k++) meta[3 + k] = o->meta[k];
    hg_checkpoint ck = {.params = o->params, .adam = with_adam ? t->adam : NULL, .config = o->config_json,
                        .meta = meta, .n_meta = 3 + o->n_meta};
    int rc = hg_checkpoint_save(path, &ck);
    free(meta);
    return rc;
}

/* Keep the header and the rows of steps <= `step` of an existing log (after a resume). */
static int truncate_log(const char *path, int64_t step) {
    char *txt = hg_read_file(path, (size_t)1 << 32, NULL);
    if (!txt) return -1;
    char *out = malloc(strlen(txt) + 1), *w = out;
    if (!out) { free(txt); return hg_fail("%s: out of memory", path); }
    bool header = true;
    for (char *line = txt, *next; *line; line = next) {
        next = strchr(line, '\n');
        next = next ? next + 1 : line + strlen(line);
        if (header || strtoll(line, NULL, 10) <= step) {
            memcpy(w, line, (size_t)(next - line));
            w += next - line;
        }
        header = false;
    }
    *w = 0;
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

/* "label value, label value" of the columns that have a label; values[k] for column k. */
static void labelled(const hg_train_opts *o, const double *values, char *buf, size_t n) {
    size_t at = 0;
    buf[0] = 0;
    for (int k = 0; k < o->n_columns && at < n; k++)
        if (o->columns[k].label)
            at += (size_t)snprintf(buf + at, n - at, "%s%s %.4g", at ? ", " : "", o->columns[k].label, values[k]);
}

/* The resume checks (rank 0): the checkpoint, its state, its settings against config.json
 * and the caller's, then the logs cut back to the steps taken. */
static int resume_from_last(trainer *t) {
    const hg_train_opts *o = t->o;
    hg_checkpoint ck = {.params = o->params, .adam = t->adam, .legacy_name = o->legacy_name};
    hg_st_file *f = NULL;
    char *ck_config = NULL, *stored = NULL;
    int bad = 0;
    if (hg_checkpoint_load(t->last_path, &ck, HG_CKPT_STRICT, &ck_config) || !(f = hg_st_read(t->last_path))) {
        bad = train_fail(t, "%s", hg_error());
    } else if (!hg_st_meta_get(f, "step") || !hg_st_meta_get(f, "best_val") || !hg_st_meta_get(f, "best_step")) {
        bad = train_fail(t, "%s: not a training checkpoint (no step metadata)", t->last_path);
    } else if (hg_st_meta_i64(f, "step", 0, HG_ST_MAX_COUNT, &t->step) ||
               hg_st_meta_i64(f, "best_step", -1, t->step, &t->best_step) ||
               hg_st_meta_f64(f, "best_val", 0, INFINITY, &t->best_val)) {
        bad = train_fail(t, "%s", hg_error());
    } else if (t->step != t->adam->step) {
        bad = train_fail(t, "%s: metadata step %lld but adam.step %lld: not one checkpoint", t->last_path,
                         (long long)t->step, (long long)t->adam->step);
    } else if (o->check_resume && o->check_resume(o->user, f)) {
        bad = train_fail(t, "%s", hg_error());
    }
    hg_st_free(f);
    if (!bad && o->config_json) {
        if (!(stored = hg_read_text(t->config_path, 1 << 20, NULL))) bad = train_fail(t, "%s", hg_error());
        else if (!ck_config) bad = train_fail(t, "%s: no config in the checkpoint", t->last_path);
        if (!bad && o->complete_config) { /* an older run's: the settings added since, at their old values */
            char *full_stored = o->complete_config(o->user, stored, t->config_path);
            char *full_ck = full_stored ? o->complete_config(o->user, ck_config, t->last_path) : NULL;
            free(stored);
            free(ck_config);
            stored = full_stored;
            ck_config = full_ck;
            if (!full_ck) bad = train_fail(t, "%s", hg_error());
        }
        char key[64], va[256], vb[256];
        int d = bad ? 0 : hg_train_config_diff(stored, ck_config, o->may_change, key, sizeof key, va, vb, sizeof va);
        if (d < 0) bad = train_fail(t, "%s or %s: %s", t->config_path, t->last_path, hg_error());
        else if (d)
            bad = train_fail(t, "%s does not belong to %s: %s is %s there, %s in the checkpoint (config.json of "
                                "another run?)", t->config_path, t->last_path, key, va, vb);
    }
    if (!bad && o->config_json) { /* the settings given: those a resume may change, and no other */
        char key[64], va[256], vb[256];
        int d = hg_train_config_diff(ck_config, o->config_json, o->may_change, key, sizeof key, va, vb, sizeof va);
        if (d < 0) bad = train_fail(t, "the settings given: %s", hg_error());
        else if (d)
            bad = train_fail(t, "a resumed run keeps its settings: %s is %s in %s, %s given", key, va, t->last_path, vb);
    }
    hg_lr_schedule before = o->schedule;
    if (!bad && stored && o->schedule_of && o->schedule_of(o->user, stored, t->config_path, &before))
        bad = train_fail(t, "%s", hg_error());
    if (!bad && !hg_lr_same(&before, &o->schedule, t->step))
        bad = train_fail(t, "%s has taken %lld steps with its learning-rate schedule (lr %g, lr_drop_step %lld, "
                            "lr_drop_factor %g): a resumed run may change it only from step %lld on", o->run_dir,
                         (long long)t->step, before.lr, (long long)before.drop_step, before.drop_factor,
                         (long long)t->step);
    free(ck_config);
    free(stored);
    if (!bad && truncate_log(t->log_path, t->step)) bad = train_fail(t, "%s", hg_error());
    if (!bad && access(t->val_path, F_OK) == 0 && truncate_log(t->val_path, t->step)) bad = train_fail(t, "%s", hg_error());
    if (!bad) fprintf(stderr, "%s: resuming %s at step %lld\n", o->name ? o->name : "train", o->run_dir, (long long)t->step);
    return bad;
}

/* The mean validation value over the items, in eval mode; rank r takes items r, r + N, ...,
 * the sums are added over the ranks. Collective: 0 on every rank, or -1 on every rank. */
static int validate(const trainer *t, double *mean) {
    const hg_train_opts *o = t->o;
    hg_ctx *c = t->c;
    bool was_grad = hg_set_grad_enabled(c, false), was_train = c->training;
    c->training = false;
    double red[2] = {0, 0}; /* failures, sum of values */
    for (int64_t i = t->rank; i < o->n_val && !red[0]; i += t->nproc) {
        hg_rng r;
        hg_rng_seed(&r, hg_train_seed(o->seed, HG_STREAM_VAL, (uint64_t)i));
        double v = 0;
        if (o->validate(o->user, c, i, &r, &v)) {
            train_fail(t, "%s", hg_error());
            red[0] = 1;
        } else {
            red[1] += v;
        }
        hg_ctx_reset(c);
    }
    hg_set_grad_enabled(c, was_grad);
    c->training = was_train;
    allreduce_sum(t, red, red, 2, HG_F64);
    *mean = red[1] / (double)o->n_val;
    return red[0] ? -1 : 0;
}

static void add_into(hg_dtype dt, void *acc, const void *g, int64_t n) {
    HG_DISPATCH(dt, {
        real *a = acc;
        const real *x = g;
        for (int64_t i = 0; i < n; i++) a[i] += x[i];
    });
}

/* The sums reduced over the ranks after every step: failures, non-finite losses, the loss,
 * then the columns. */
enum { R_FAILED, R_NONFINITE, R_LOSS, R_COLS };

/* One sample's forward and backward, its gradient added to params->grad. 0, or -1 after
 * printing why; a non-finite loss sets *nonfinite (nothing is added). */
static int train_sample(const trainer *t, const hg_train_sample *s, double *loss_value, double *cols, bool *nonfinite) {
    const hg_train_opts *o = t->o;
    hg_ctx *c = t->c;
    char who[96];
    if (o->sample_name) snprintf(who, sizeof who, "%.90s", o->sample_name(o->user, s->index));
    else snprintf(who, sizeof who, "sample %lld", (long long)s->index);
    c->training = true;
    hg_set_grad_enabled(c, true);
    for (int k = 0; k < o->n_columns; k++) cols[k] = 0;
    *loss_value = 0;
    hg_tensor *loss = o->loss(o->user, c, s, cols);
    int rc = 0;
    if (!loss) {
        rc = -1;
    } else if (*loss_value = hg_tensor_item(loss), !isfinite(*loss_value)) {
        *nonfinite = true;
        char terms[512];
        labelled(o, cols, terms, sizeof terms);
        train_fail(t, "step %lld (%s): the loss is %g%s%s%s: stopping", (long long)s->step + 1, who, *loss_value,
                   terms[0] ? " (" : "", terms, terms[0] ? ")" : "");
    } else {
        rc = hg_backward(c, loss);
    }
    if (rc) train_fail(t, "step %lld (%s): %s", (long long)s->step + 1, who, hg_error());
    hg_ctx_reset(c);
    return rc;
}

/* Checks of the options that would make the loop meaningless (a programming error). */
static int check_opts(const hg_train_opts *o) {
    if (!o->run_dir || !o->params || !o->loss) return hg_fail("hg_train: run_dir, params and loss are required");
    if (o->n_samples <= 0) return hg_fail("hg_train: no training samples");
    if (o->epochs < 1 || o->max_steps < 0 || o->checkpoint_every < 0 || o->global_batch < 0 || o->n_columns < 0 ||
        (o->n_columns && !o->columns) || o->n_val < 0 || (o->n_val && !o->validate) || o->n_meta < 0 ||
        o->fallback_column < -1 || o->fallback_column >= o->n_columns)
        return hg_fail("hg_train: impossible options");
    if (!(o->schedule.lr > 0)) return hg_fail("hg_train: the learning rate must be positive");
    return 0;
}

int hg_train(const hg_train_opts *o, hg_train_result *res) {
    trainer T = {.o = o, .best_val = INFINITY, .best_step = -1}, *t = &T;
    t->single = (hg_train_comm){0, 1, one_sum, one_max, one_bcast, one_abort, NULL};
    t->comm = o->comm ? o->comm : &t->single;
    t->rank = t->comm->rank;
    t->nproc = t->comm->size;
    const bool root = t->rank == 0, quiet = o->quiet || !root;
    const char *name = o->name ? o->name : "train";
    if (res) *res = (hg_train_result){0, 0, INFINITY, -1};
    if (check_opts(o)) return train_fail(t, "%s", hg_error());
    const int64_t G = o->global_batch > 0 ? o->global_batch : t->nproc;
    if (G < t->nproc) {
        if (root) train_fail(t, "global_batch %lld is smaller than the %d processes: every process needs a sample of "
                                "each batch", (long long)G, t->nproc);
        return -1;
    }
    snprintf(t->config_path, sizeof t->config_path, "%s/config.json", o->run_dir);
    snprintf(t->last_path, sizeof t->last_path, "%s/last.safetensors", o->run_dir);
    snprintf(t->best_path, sizeof t->best_path, "%s/best.safetensors", o->run_dir);
    snprintf(t->log_path, sizeof t->log_path, "%s/log.csv", o->run_dir);
    snprintf(t->val_path, sizeof t->val_path, "%s/val.csv", o->run_dir);
    hg_params *P = o->params;
    const int64_t n = o->n_samples, steps_per_epoch = (n + G - 1) / G, total = hg_train_total_steps(o);
    const int nc = o->n_columns;
    const bool accumulate = G > t->nproc; /* some rank has several samples per batch */
    const size_t grad_bytes = (size_t)P->numel * hg_dtype_size(P->dtype);
    runlock lock = {.fd = -1};
    FILE *log = NULL, *vlog = NULL;
    int64_t *order = malloc(sizeof(int64_t) * (size_t)n);
    char *names = malloc((size_t)G * 64 + 1);
    double *red = malloc(sizeof(double) * (size_t)(R_COLS + nc)), *cols = malloc(sizeof(double) * (size_t)(nc + 1));
    void *acc = accumulate ? malloc(grad_bytes) : NULL;
    t->adam = hg_adam_new(P, o->schedule.lr);
    t->c = hg_ctx_new(0, 0);
    int status = -1, bad = 0;
    if (!order || !names || !red || !cols || (accumulate && !acc)) bad = train_fail(t, "out of memory");
    else if (!t->adam || !t->c) bad = train_fail(t, "%s", hg_error());
    if (agree(t, bad)) goto done;

    /* Rank 0: the run folder, locked for the run's life; a fresh run does not start over
     * another one (a folder whose run never reached a checkpoint holds no weights to mix up:
     * it is reused); a resumed one continues from its checkpoint. Then every rank starts from
     * rank 0's weights and optimizer state. */
    if (root) {
        if (runlock_take(&lock, o->run_dir)) bad = train_fail(t, "%s", hg_error());
        const char *own[] = {"last.safetensors", "best.safetensors"};
        struct stat sb;
        for (int k = 0; k < 2 && !bad && !o->resume; k++) {
            char p[4200];
            snprintf(p, sizeof p, "%s/%s", o->run_dir, own[k]);
            if (lstat(p, &sb) == 0)
                bad = train_fail(t, "%s holds a run already (%s): continue it with --resume, or choose another --out",
                                 o->run_dir, own[k]);
        }
        if (!bad && o->resume) bad = resume_from_last(t);
        if (!bad && o->config_json && hg_write_text_atomic(t->config_path, o->config_json))
            bad = train_fail(t, "%s", hg_error());
        if (!bad && !(log = hg_open_log(t->log_path, !o->resume))) bad = train_fail(t, "%s", hg_error());
        if (!bad && !o->resume) {
            fprintf(log, "step,epoch,%s%sloss", o->name_column ? o->name_column : "", o->name_column ? "," : "");
            for (int k = 0; k < nc; k++) fprintf(log, ",%s", o->columns[k].name);
            fprintf(log, ",seconds\n");
        }
        if (!bad && o->n_val) {
            bool fresh = access(t->val_path, F_OK) != 0 || !o->resume;
            if (!(vlog = hg_open_log(t->val_path, fresh))) bad = train_fail(t, "%s", hg_error());
            else if (fresh)
                fprintf(vlog, "step,epoch,%s,best\n", o->val_column ? o->val_column : "val");
        }
    }
    if (agree(t, bad)) goto done;
    const hg_train_comm *m = t->comm;
    int64_t state[2] = {t->step, t->best_step};
    if (m->bcast(P->data, (int64_t)grad_bytes, 0, m->ctx) || m->bcast(t->adam->m, (int64_t)grad_bytes, 0, m->ctx) ||
        m->bcast(t->adam->v, (int64_t)grad_bytes, 0, m->ctx) ||
        m->bcast(&t->adam->step, sizeof t->adam->step, 0, m->ctx) || m->bcast(state, sizeof state, 0, m->ctx) ||
        m->bcast(&t->best_val, sizeof t->best_val, 0, m->ctx))
        lost_the_job(t);
    t->step = state[0];
    t->best_step = state[1];

    const bool tty = !quiet && isatty(STDERR_FILENO);
    const double t_run = now();
    double avg = 0;
    const int64_t first = t->step;
    if (!quiet) {
        if (o->on_start) o->on_start(o->user, total);
        if (t->nproc > 1 || G > 1)
            fprintf(stderr, "%s: global batch %lld over %d process%s, %lld steps per epoch\n", name, (long long)G,
                    t->nproc, t->nproc > 1 ? "es" : "", (long long)steps_per_epoch);
    }
    for (int64_t step = t->step; step < total; step++) {
        int64_t epoch = step / steps_per_epoch, batch = step % steps_per_epoch;
        if (batch == 0 || step == first) {
            hg_rng ro;
            hg_rng_seed(&ro, hg_train_seed(o->seed, HG_STREAM_ORDER, (uint64_t)epoch));
            for (int64_t i = 0; i < n; i++) order[i] = i;
            hg_rng_shuffle(&ro, order, n);
        }
        double t0 = now();
        /* this batch: positions [lo, hi) of the epoch's order; this rank's: lo + rank + N i */
        int64_t lo = batch * G, hi = lo + G < n ? lo + G : n, count = hi - lo;
        for (int k = 0; k < R_COLS + nc; k++) red[k] = 0;
        int mine = 0;
        for (int64_t j = lo + t->rank; j < hi && !red[R_FAILED] && !red[R_NONFINITE]; j += t->nproc, mine++) {
            if (mine > 0) { /* the previous samples' sum waits in acc; this one starts from zero */
                if (mine == 1) memcpy(acc, P->grad, grad_bytes);
                else add_into(P->dtype, acc, P->grad, P->numel);
                hg_params_zero_grad(P);
            }
            hg_rng r;
            uint64_t k = (uint64_t)(epoch * n + j);
            hg_rng_seed(&r, hg_train_seed(o->seed, HG_STREAM_SAMPLE, k));
            hg_train_sample s = {.step = step, .epoch = epoch, .index = order[j], .k = k, .rng = &r};
            double loss_value;
            bool nonfinite = false;
            if (train_sample(t, &s, &loss_value, cols, &nonfinite)) red[R_FAILED] = 1;
            red[R_NONFINITE] += nonfinite;
            red[R_LOSS] += loss_value;
            for (int q = 0; q < nc; q++) red[R_COLS + q] += cols[q];
        }
        if (mine > 1) add_into(P->dtype, acc, P->grad, P->numel); /* acc + the last sample's gradient */
        allreduce_sum(t, red, red, R_COLS + nc, HG_F64);
        if (red[R_FAILED] || red[R_NONFINITE]) {
            if (root && red[R_NONFINITE])
                fprintf(stderr, "%s: stopped at step %lld on a non-finite loss; the last checkpoint is %s\n", name,
                        (long long)step + 1, t->step > 0 ? t->last_path : "(none yet)");
            goto done;
        }
        /* the batch's gradient: the sum over the ranks of their sums, / count */
        allreduce_sum(t, mine > 1 ? acc : P->grad, P->grad, P->numel, P->dtype);
        if (count > 1) HG_DISPATCH(P->dtype, {
            real *g = P->grad, d = (real)count;
            for (int64_t i = 0; i < P->numel; i++) g[i] /= d;
        });
        t->adam->lr = hg_lr_at(&o->schedule, step);
        if (hg_adam_step(t->adam)) { /* the same gradient on every rank: all of them fail here */
            if (root) train_fail(t, "step %lld: %s", (long long)step + 1, hg_error());
            goto done;
        }
        hg_params_zero_grad(P);
        double dt = now() - t0;
        avg = step == first ? dt : 0.9 * avg + 0.1 * dt;
        t->step = step + 1;
        double mean_loss = red[R_LOSS] / (double)count;
        for (int q = 0; q < nc; q++) cols[q] = o->columns[q].count ? red[R_COLS + q] : red[R_COLS + q] / (double)count;
        if (root) {
            fprintf(log, "%lld,%lld,", (long long)t->step, (long long)epoch + 1);
            if (o->name_column) {
                char *w = names;
                for (int64_t j = lo; j < hi; j++)
                    w += snprintf(w, 64, "%s%.62s", j > lo ? "+" : "", o->sample_name ? o->sample_name(o->user, order[j]) : "");
                fprintf(log, "%s,", names);
            }
            fprintf(log, "%.9g", mean_loss);
            for (int q = 0; q < nc; q++) {
                if (o->columns[q].count) fprintf(log, ",%d", (int)cols[q]);
                else fprintf(log, ",%.*g", o->columns[q].digits > 0 ? o->columns[q].digits : 9, cols[q]);
            }
            fprintf(log, ",%.4f\n", dt);
            fflush(log);
        }
        bool epoch_end = t->step % steps_per_epoch == 0 || t->step == total;
        if (!quiet && (tty || epoch_end || t->step % 10 == 0)) {
            char eta[32], terms[512];
            format_eta(avg * (double)(total - t->step), eta, sizeof eta);
            labelled(o, cols, terms, sizeof terms);
            fprintf(stderr, "%sepoch %lld/%d step %lld/%lld  loss %.4g%s%s%s  %.2f s/step  ETA %s%s", tty ? "\r" : "",
                    (long long)epoch + 1, o->epochs, (long long)t->step, (long long)total, mean_loss,
                    terms[0] ? " (" : "", terms, terms[0] ? ")" : "", avg, eta, tty ? "\033[K" : "\n");
        }
        if (epoch_end) {
            double v = o->fallback_column >= 0 ? cols[o->fallback_column] : mean_loss;
            if (o->n_val && validate(t, &v)) goto done;
            bool better = v < t->best_val || !o->n_val;
            bad = 0;
            if (better) {
                t->best_val = v;
                t->best_step = t->step;
                if (root && save_checkpoint(t, t->best_path, false)) bad = train_fail(t, "%s", hg_error());
            }
            if (agree(t, bad)) goto done;
            if (vlog) {
                fprintf(vlog, "%lld,%lld,%.9g,%d\n", (long long)t->step, (long long)epoch + 1, v, better);
                fflush(vlog);
            }
            if (root && o->on_epoch) o->on_epoch(o->user);
            if (!quiet && o->n_val)
                fprintf(stderr, "%sepoch %lld: %s %.4g%s\n", tty ? "\n" : "", (long long)epoch + 1,
                        o->val_label ? o->val_label : o->val_column ? o->val_column : "val", v, better ? " (best)" : "");
        }
        bool due = o->checkpoint_every > 0 ? t->step % o->checkpoint_every == 0 : epoch_end;
        if (due || t->step == total) {
            if (t->nproc > 1) { /* lockstep check: the same weights on every rank (min = -max(-h)) */
                int64_t h[2] = {params_hash(P), 0};
                h[1] = -h[0];
                if (m->allreduce_max_i64(h, 2, m->ctx)) lost_the_job(t);
                if (h[0] != -h[1]) {
                    if (root) train_fail(t, "step %lld: the processes' weights differ (lost lockstep): stopping",
                                         (long long)t->step);
                    goto done;
                }
            }
            bad = root && save_checkpoint(t, t->last_path, true) ? train_fail(t, "%s", hg_error()) : 0;
            if (agree(t, bad)) goto done;
        }
    }
    if (tty) fputc('\n', stderr);
    if (!quiet)
        fprintf(stderr, "%s: done, %lld steps in %.1f s; best %s %.4g at step %lld; %s\n", name,
                (long long)(t->step - first), now() - t_run,
                o->val_label ? o->val_label : o->val_column ? o->val_column : "val", t->best_val,
                (long long)t->best_step, o->run_dir);
    status = 0;
    if (res) *res = (hg_train_result){first, t->step, t->best_val, t->best_step};
done:
    runlock_release(&lock, status != 0);
    if (log) fclose(log);
    if (vlog) fclose(vlog);
    free(acc);
    free(order);
    free(names);
    free(red);
    free(cols);
    hg_ctx_free(t->c);
    hg_adam_free(t->adam);
    return status;
}
