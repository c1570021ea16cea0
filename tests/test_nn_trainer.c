/* The generic trainer (nn/trainer.h) on a model that is not a valve: a 1 -> 8 -> 1 tanh MLP
 * fitted to y = sin(3 x) at 12 points, one point per sample, its input jittered from the
 * sample's own random stream (so that resume has streams to get right).
 *
 * Checked: the loss falls; log.csv and val.csv have the columns as named (a count column as a
 * whole number); a run stopped after k steps and resumed equals the uninterrupted run bit for
 * bit (checkpoint file, parameters, logs without the seconds); a global batch accumulated
 * sample by sample equals one big batch (the gradient handed to the allreduce hook and the
 * first Adam step); the hook receives the flat gradient; a locked run folder is refused
 * naming the holder; a fresh run over a checkpoint, a resume with other settings, with another
 * learning rate for the steps taken and a config.json of another run are refused, each with
 * one line naming what differs, and leave the run as it was. */
#include "testutil.h"
#include <cjson/cJSON.h>
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>
#include "nn/trainer.h"
#include "tensor/atomic_file.h"
#include "tensor/text.h"

enum { N = 12, H = 8 };
static char root[256];

typedef struct mlp {
    hg_params *p;
    hg_tensor *w1, *b1, *w2, *b2;
    double xs[N], ys[N];
    double jitter;   /* input noise std from the sample's stream */
    int calls_val;
} mlp;

static void mlp_init(mlp *m, uint64_t seed) {
    memset(m, 0, sizeof *m);
    m->p = OK_PTR(hg_params_new(HG_F32, 1 << 12));
    m->w1 = OK_PTR(hg_param_new(m->p, "fc1.weight", HG_SHAPE(1, H)));
    m->b1 = OK_PTR(hg_param_new(m->p, "fc1.bias", HG_SHAPE(H)));
    m->w2 = OK_PTR(hg_param_new(m->p, "fc2.weight", HG_SHAPE(H, 1)));
    m->b2 = OK_PTR(hg_param_new(m->p, "fc2.bias", HG_SHAPE(1)));
    hg_rng r;
    hg_rng_seed(&r, hg_train_seed(seed, HG_STREAM_INIT, 0));
    hg_tensor_normal(m->w1, &r, 0, 1);
    hg_tensor_normal(m->w2, &r, 0, 1 / sqrt((double)H));
    hg_tensor_normal(m->b1, &r, 0, 0.5); /* not 0: the data are odd, zero biases get no gradient but rounding */
    hg_tensor_normal(m->b2, &r, 0, 0.5);
    for (int i = 0; i < N; i++) {
        m->xs[i] = -1 + 2.0 * i / (N - 1);
        m->ys[i] = sin(3 * m->xs[i]);
    }
    m->jitter = 0.02;
}

/* (B, 1) inputs -> (B, 1) predictions */
static hg_tensor *mlp_forward(hg_ctx *c, const mlp *m, hg_tensor *x) {
    hg_tensor *h = hg_tanh(c, hg_add(c, hg_matmul(c, x, m->w1), m->b1));
    return hg_add(c, hg_matmul(c, h, m->w2), m->b2);
}

/* mean squared error of rows idx[0..n) (x jittered by jit[k]) */
static hg_tensor *mse(hg_ctx *c, const mlp *m, const int64_t *idx, const double *jit, int n) {
    hg_tensor *x = hg_tensor_new(c->step, HG_F32, HG_SHAPE(n, 1)), *y = hg_tensor_new(c->step, HG_F32, HG_SHAPE(n, 1));
    if (!x || !y) return NULL;
    for (int k = 0; k < n; k++) {
        hg_tensor_set(x, k, m->xs[idx[k]] + jit[k]);
        hg_tensor_set(y, k, m->ys[idx[k]]);
    }
    hg_tensor *d = hg_sub(c, mlp_forward(c, m, x), y);
    return hg_mean(c, hg_mul(c, d, d));
}

/* columns: the squared error, whether it is below 0.01 (a count) */
static const hg_train_column columns[] = {{"sq_err", 6, false, "err"}, {"hits", 0, true, NULL}};

static hg_tensor *sample_loss(void *user, hg_ctx *c, const hg_train_sample *s, double *cols) {
    const mlp *m = user;
    double jit = m->jitter * hg_rng_normal(s->rng);
    hg_tensor *loss = mse(c, m, &s->index, &jit, 1);
    if (!loss) return NULL;
    cols[0] = hg_tensor_item(loss);
    cols[1] = cols[0] < 0.01;
    return loss;
}

static const char *sample_name(void *user, int64_t i) {
    static char names[N][16];
    snprintf(names[i], sizeof names[i], "x%lld", (long long)i);
    return names[i];
}

/* validation: the error at 5 fixed points between the training ones */
static int validate(void *user, hg_ctx *c, int64_t i, hg_rng *r, double *value) {
    mlp *m = user;
    m->calls_val++;
    hg_tensor *x = hg_tensor_new(c->step, HG_F32, HG_SHAPE(1, 1));
    if (!x) return -1;
    double xv = -0.9 + 0.45 * (double)i;
    hg_tensor_set(x, 0, xv);
    hg_tensor *y = mlp_forward(c, m, x);
    if (!y) return -1;
    double d = hg_tensor_item(y) - sin(3 * xv);
    *value = d * d;
    return 0;
}

static int schedule_of(void *user, const char *json, const char *what, hg_lr_schedule *out) {
    cJSON *o = hg_json_parse(what, json, strlen(json));
    if (!o) return -1;
    cJSON *lr = cJSON_GetObjectItem(o, "lr"), *ds = cJSON_GetObjectItem(o, "drop_step");
    *out = (hg_lr_schedule){lr ? lr->valuedouble : 0, ds ? (int64_t)ds->valuedouble : 0, 0.1};
    cJSON_Delete(o);
    return 0;
}

static const char *const may_change[] = {"max_steps", "drop_step", NULL};

/* A run's options: G samples a step, `steps` steps, checkpoints every 2. */
static hg_train_opts opts_for(mlp *m, const char *dir, int G, int64_t steps, int64_t drop_step, char *json,
                              size_t nj) {
    snprintf(json, nj, "{\"lr\": 0.02, \"hidden\": %d, \"global_batch\": %d, \"max_steps\": %lld, \"drop_step\": %lld}",
             H, G, (long long)steps, (long long)drop_step);
    return (hg_train_opts){
        .name = "test train", .run_dir = dir, .quiet = true, .params = m->p, .n_samples = N, .global_batch = G,
        .epochs = 1000, .max_steps = steps, .checkpoint_every = 2, .seed = 3,
        .schedule = {0.02, drop_step, 0.1}, .loss = sample_loss, .columns = columns, .n_columns = 2,
        .sample_name = sample_name, .name_column = "sample", .n_val = 5, .validate = validate,
        .val_column = "val_err", .fallback_column = 0, .config_json = json, .may_change = may_change,
        .schedule_of = schedule_of, .user = m,
    };
}

static char *slurp(const char *dir, const char *name) {
    char p[512];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    return OK_PTR(hg_read_file(p, 1 << 26, NULL));
}

/* A log without its last column (seconds: the only field that may differ between runs). */
static char *without_seconds(char *txt) {
    char *w = txt;
    for (char *line = txt; *line;) {
        char *end = strchr(line, '\n'), *cut = memrchr(line, ',', (size_t)(end - line));
        memmove(w, line, (size_t)(cut - line));
        w += cut - line;
        *w++ = '\n';
        line = end + 1;
    }
    *w = 0;
    return txt;
}

/* stderr of a call, into `err` (the lines the trainer printed) */
static int stderr_fd = -1;
static char err_path[300], err[8192];
static void capture(void) {
    fflush(stderr);
    stderr_fd = dup(2);
    int fd = open(err_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(fd, 2);
    close(fd);
}
static void release(void) {
    fflush(stderr);
    dup2(stderr_fd, 2);
    close(stderr_fd);
    char *s = OK_PTR(hg_read_file(err_path, 1 << 20, NULL));
    snprintf(err, sizeof err, "%s", s);
    free(s);
}
static int n_lines(const char *s) {
    int n = 0;
    for (; *s; s++) n += *s == '\n';
    return n;
}
/* hg_train refused with one line holding `want` */
static void assert_refused(const hg_train_opts *o, const char *want) {
    capture();
    int rc = hg_train(o, NULL);
    release();
    if (rc != -1 || n_lines(err) != 1 || !strstr(err, want))
        fail_msg("expected one line with \"%s\" and -1, got %d:\n%s", want, rc, err);
}

static void run_path(char *buf, size_t n, const char *name) { snprintf(buf, n, "%s/%s", root, name); }

static void test_loss_falls_and_columns_are_named(void **state) {
    mlp m;
    mlp_init(&m, 3);
    char dir[300], json[256];
    run_path(dir, sizeof dir, "fall");
    hg_train_opts o = opts_for(&m, dir, 4, 300, 0, json, sizeof json);
    hg_train_result res;
    OK_INT(hg_train(&o, &res));
    assert_int_equal(res.steps, 300);
    assert_int_equal(res.first_step, 0);
    char *log = slurp(dir, "log.csv"), *val = slurp(dir, "val.csv");
    assert_true(!strncmp(log, "step,epoch,sample,loss,sq_err,hits,seconds\n", 43));
    assert_true(!strncmp(val, "step,epoch,val_err,best\n", 24));
    assert_int_equal(n_lines(log), 301);
    assert_int_equal(n_lines(val), 100 + 1); /* 3 steps an epoch */
    /* row 1: step 1, epoch 1, four names joined, then numbers; hits a whole number */
    char *row = strchr(log, '\n') + 1;
    long long step, epoch;
    char names[64];
    double loss, sq;
    int hits;
    assert_int_equal(sscanf(row, "%lld,%lld,%63[^,],%lf,%lf,%d,", &step, &epoch, names, &loss, &sq, &hits), 6);
    assert_int_equal(step, 1);
    assert_int_equal(epoch, 1);
    int plus = 0;
    for (char *q = names; *q; q++) plus += *q == '+';
    assert_int_equal(plus, 3);
    assert_true(names[0] == 'x');
    assert_near(sq, loss, 1e-5 * loss + 1e-9); /* the column is the loss itself here */
    assert_true(hits >= 0 && hits <= 4);
    /* the loss: mean of the first epoch against the last */
    double first = 0, last = 0;
    int r = 0;
    for (char *line = row; *line; line = strchr(line, '\n') + 1, r++) {
        double l;
        assert_int_equal(sscanf(line, "%*[^,],%*[^,],%*[^,],%lf", &l), 1);
        if (r < 3) first += l / 3;
        if (r >= 297) last += l / 3;
    }
    if (!(last < first / 5)) fail_msg("the loss fell from %g to %g only", first, last);
    /* the best model: its metadata and val.csv agree */
    char p[400];
    snprintf(p, sizeof p, "%s/best.safetensors", dir);
    hg_st_file *f = OK_PTR(hg_st_read(p));
    double best;
    OK_INT(hg_st_meta_f64(f, "best_val", 0, 1e9, &best));
    assert_true(best == res.best_val && best < 0.05);
    assert_string_equal(hg_st_meta_get(f, "config"), json);
    hg_st_free(f);
    assert_true(m.calls_val == 100 * 5);
    free(log);
    free(val);
    hg_params_free(m.p);
}

static void test_resume_is_bit_exact(void **state) {
    char full[300], part[300], jf[256], jp[256];
    run_path(full, sizeof full, "full");
    run_path(part, sizeof part, "part");
    mlp a, b;
    mlp_init(&a, 3);
    mlp_init(&b, 3);
    hg_train_opts oa = opts_for(&a, full, 5, 10, 0, jf, sizeof jf); /* batches of 5, 5, 2: a partial one */
    OK_INT(hg_train(&oa, NULL));
    hg_train_opts ob = opts_for(&b, part, 5, 6, 0, jp, sizeof jp); /* stopped at the end of epoch 2 */
    OK_INT(hg_train(&ob, NULL));
    hg_params_free(b.p);
    /* rows of steps after the checkpoint, as a run killed at step 7 leaves them: cut on resume */
    char p[400];
    const char *extra[2][2] = {{"log.csv", "7,3,x0,1,1,0,0.1\n"}, {"val.csv", "7,3,1,0\n"}};
    for (int k = 0; k < 2; k++) {
        snprintf(p, sizeof p, "%s/%s", part, extra[k][0]);
        FILE *f = OK_PTR(fopen(p, "a"));
        fputs(extra[k][1], f);
        fclose(f);
    }
    mlp_init(&b, 99); /* other weights: the checkpoint's must replace them */
    ob = opts_for(&b, part, 5, 10, 0, jp, sizeof jp);
    ob.resume = true;
    hg_train_result res;
    OK_INT(hg_train(&ob, &res));
    assert_int_equal(res.first_step, 6);
    assert_int_equal(res.steps, 10);
    assert_memory_equal(a.p->data, b.p->data, (size_t)a.p->numel * sizeof(float));
    const char *ckpts[] = {"last.safetensors", "best.safetensors"};
    for (int k = 0; k < 2; k++) { /* weights, Adam's moments and step, metadata */
        char pa[400], pb[400];
        snprintf(pa, sizeof pa, "%s/%s", full, ckpts[k]);
        snprintf(pb, sizeof pb, "%s/%s", part, ckpts[k]);
        size_t na, nb;
        char *fa = OK_PTR(hg_read_file(pa, 1 << 26, &na)), *fb = OK_PTR(hg_read_file(pb, 1 << 26, &nb));
        assert_int_equal(na, nb);
        assert_memory_equal(fa, fb, na);
        free(fa);
        free(fb);
    }
    const char *logs[] = {"log.csv", "val.csv", "config.json"};
    for (int k = 0; k < 3; k++) {
        char *la = slurp(full, logs[k]), *lb = slurp(part, logs[k]);
        if (k < 2) { without_seconds(la); without_seconds(lb); }
        assert_string_equal(la, lb);
        free(la);
        free(lb);
    }
    hg_params_free(a.p);
    hg_params_free(b.p);
}

/* The test's complete_config: a setting added after older runs were made, "ring", whose old
 * behaviour is ring 1. */
static char *add_ring(void *user, const char *json, const char *what) {
    cJSON *o = hg_json_parse(what, json, strlen(json));
    if (!o) return NULL;
    if (!cJSON_GetObjectItem(o, "ring")) cJSON_AddNumberToObject(o, "ring", 1);
    char *s = cJSON_PrintUnformatted(o);
    cJSON_Delete(o);
    return s;
}

/* A run made before a setting existed resumes when the caller completes the stored settings
 * with its old value; without the hook, or with another value given, it is refused. */
static void test_older_run_resumes_with_completed_settings(void **state) {
    char dir[300], json[256], newer[300];
    run_path(dir, sizeof dir, "older");
    mlp m;
    mlp_init(&m, 3);
    hg_train_opts o = opts_for(&m, dir, 5, 4, 0, json, sizeof json);
    OK_INT(hg_train(&o, NULL));
    hg_params_free(m.p);
    for (int ring = 2; ring >= 1; ring--) {
        mlp_init(&m, 3);
        o = opts_for(&m, dir, 5, 6, 0, json, sizeof json);
        snprintf(newer, sizeof newer, "%.*s, \"ring\": %d}", (int)strlen(json) - 1, json, ring);
        o.config_json = newer;
        o.resume = true;
        assert_refused(&o, "ring is absent in");
        o.complete_config = add_ring;
        if (ring == 2) {
            assert_refused(&o, "ring is 1 in");
        } else {
            hg_train_result res;
            OK_INT(hg_train(&o, &res));
            assert_int_equal(res.first_step, 4);
            assert_int_equal(res.steps, 6);
        }
        hg_params_free(m.p);
    }
}

/* The test's allreduce hook: a job of one that keeps what it was handed. */
typedef struct hook_log {
    int grad_calls, other_calls;
    int64_t n;
    float grad[64];
    const void *grad_ptr;
} hook_log;
static int hook_sum(const void *in, void *out, int64_t n, hg_dtype dt, void *ctx) {
    hook_log *h = ctx;
    if (dt == HG_F32) {
        h->grad_calls++;
        h->n = n;
        h->grad_ptr = out;
        memcpy(h->grad, in, sizeof(float) * (size_t)(n < 64 ? n : 64));
    } else {
        h->other_calls++;
    }
    if (in != out) memcpy(out, in, (size_t)n * hg_dtype_size(dt));
    return 0;
}
static int hook_max(int64_t *x, int n, void *ctx) { return 0; }
static int hook_bcast(void *buf, int64_t bytes, int root, void *ctx) { return 0; }
static void hook_abort(int code, void *ctx) { abort(); }

/* One step of the whole data set as one global batch of 12 samples, accumulated one by one,
 * against one graph of all 12 (no jitter): the same gradient sum and the same Adam step. */
static void test_global_batch_is_one_big_batch(void **state) {
    mlp m, ref;
    mlp_init(&m, 3);
    mlp_init(&ref, 3);
    m.jitter = 0;
    char dir[300], json[256];
    run_path(dir, sizeof dir, "batch");
    hook_log h = {0};
    hg_train_comm comm = {0, 1, hook_sum, hook_max, hook_bcast, hook_abort, &h};
    hg_train_opts o = opts_for(&m, dir, N, 1, 0, json, sizeof json);
    o.comm = &comm;
    o.n_val = 0;
    OK_INT(hg_train(&o, NULL));
    assert_int_equal(h.grad_calls, 1); /* the flat gradient, once a step, into params->grad */
    assert_int_equal(h.n, m.p->numel);
    assert_ptr_equal(h.grad_ptr, m.p->grad);
    assert_true(h.other_calls >= 1);   /* the loss columns (float64) */
    assert_true(m.p->numel <= 64);
    /* the reference: mean over all 12 in one graph, its gradient x 12 = the hook's sum */
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    int64_t idx[N];
    double jit[N] = {0};
    for (int i = 0; i < N; i++) idx[i] = i;
    hg_tensor *loss = OK_PTR(mse(c, &ref, idx, jit, N));
    OK_INT(hg_backward(c, loss));
    const float *g = ref.p->grad;
    double scale = 0;
    for (int64_t i = 0; i < ref.p->numel; i++) scale = fmax(scale, fabs(g[i] * N));
    for (int64_t i = 0; i < ref.p->numel; i++)
        if (fabs(h.grad[i] - g[i] * N) > 1e-5 * scale)
            fail_msg("gradient %lld: accumulated %.9g, one big batch %.9g", (long long)i, h.grad[i], g[i] * N);
    hg_adam *adam = OK_PTR(hg_adam_new(ref.p, 0.02));
    OK_INT(hg_adam_step(adam));
    /* Adam's first moment after one step is 0.1 x the batch's mean gradient (Adam's step
     * itself hardly depends on the gradient's scale) */
    char p[400];
    snprintf(p, sizeof p, "%s/last.safetensors", dir);
    hg_st_file *f = OK_PTR(hg_st_read(p));
    for (int k = 0; k < ref.p->n; k++) {
        char name[128];
        snprintf(name, sizeof name, "adam.m.%s", ref.p->items[k].name);
        const hg_st_tensor *t = OK_PTR(hg_st_find(f, name));
        float mk[H];
        assert_true(t->numel <= H);
        OK_INT(hg_st_copy_to(f, t, mk, HG_ST_F32));
        const float *want = (const float *)adam->m + ref.p->items[k].offset;
        for (int64_t i = 0; i < t->numel; i++)
            if (fabs(mk[i] - want[i]) > 1e-6 * scale)
                fail_msg("%s[%lld]: %.9g, one big batch %.9g", name, (long long)i, mk[i], want[i]);
    }
    hg_st_free(f);
    const float *wa = m.p->data, *wb = ref.p->data;
    for (int64_t i = 0; i < ref.p->numel; i++)
        if (fabs(wa[i] - wb[i]) > 1e-6) fail_msg("weight %lld: %.9g vs %.9g", (long long)i, wa[i], wb[i]);
    hg_adam_free(adam);
    hg_ctx_free(c);
    hg_params_free(m.p);
    hg_params_free(ref.p);
}

static void test_refusals(void **state) {
    mlp m;
    mlp_init(&m, 3);
    char dir[300], json[256], lock[400], last[400];
    run_path(dir, sizeof dir, "refused");
    snprintf(lock, sizeof lock, "%s/lock", dir);
    snprintf(last, sizeof last, "%s/last.safetensors", dir);
    hg_train_opts o = opts_for(&m, dir, 4, 4, 0, json, sizeof json);
    OK_INT(hg_train(&o, NULL));
    size_t n0;
    char *before = OK_PTR(hg_read_file(last, 1 << 26, &n0)), *log0 = slurp(dir, "log.csv");
    /* a locked folder (another holder: flock on its own open file) */
    int fd = open(lock, O_RDWR);
    assert_true(fd >= 0 && flock(fd, LOCK_EX | LOCK_NB) == 0);
    assert_true(ftruncate(fd, 0) == 0 && pwrite(fd, "pid 4242, test\n", 15, 0) == 15);
    o = opts_for(&m, dir, 4, 6, 0, json, sizeof json);
    o.resume = true;
    assert_refused(&o, "in use by another run (pid 4242, test)");
    close(fd);
    /* a fresh run over a checkpoint */
    o.resume = false;
    assert_refused(&o, "holds a run already (last.safetensors)");
    /* other settings given */
    o = opts_for(&m, dir, 4, 6, 0, json, sizeof json);
    o.resume = true;
    snprintf(json, sizeof json, "{\"lr\": 0.02, \"hidden\": 9, \"global_batch\": 4, \"max_steps\": 6, \"drop_step\": 0}");
    assert_refused(&o, "hidden is 8 in");
    /* another learning rate for the steps taken: a drop at step 2 rewrites history, at 5 not */
    o = opts_for(&m, dir, 4, 6, 2, json, sizeof json);
    o.resume = true;
    assert_refused(&o, "has taken 4 steps with its learning-rate schedule");
    /* a config.json of another run */
    char cfg[400];
    snprintf(cfg, sizeof cfg, "%s/config.json", dir);
    OK_INT(hg_write_text_atomic(cfg, "{\"lr\": 0.02, \"hidden\": 7, \"global_batch\": 4, \"max_steps\": 4, \"drop_step\": 0}"));
    o = opts_for(&m, dir, 4, 6, 0, json, sizeof json);
    o.resume = true;
    assert_refused(&o, "hidden is 7 there, 8 in the checkpoint");
    /* the refusals changed nothing; the right settings (a later drop) continue the run */
    size_t n1;
    char *after = OK_PTR(hg_read_file(last, 1 << 26, &n1)), *log1 = slurp(dir, "log.csv");
    assert_int_equal(n0, n1);
    assert_memory_equal(before, after, n0);
    assert_string_equal(log0, log1);
    OK_INT(hg_write_text_atomic(cfg, json));
    o = opts_for(&m, dir, 4, 6, 5, json, sizeof json);
    o.resume = true;
    hg_train_result res;
    OK_INT(hg_train(&o, &res));
    assert_int_equal(res.first_step, 4);
    assert_int_equal(res.steps, 6);
    free(before);
    free(after);
    free(log0);
    free(log1);
    hg_params_free(m.p);
}

/* A non-finite loss stops the run with one line naming the sample and the step. */
static void test_nonfinite_loss_stops(void **state) {
    mlp m;
    mlp_init(&m, 3);
    m.jitter = NAN;
    char dir[300], json[256];
    run_path(dir, sizeof dir, "nan");
    hg_train_opts o = opts_for(&m, dir, 1, 4, 0, json, sizeof json);
    capture();
    int rc = hg_train(&o, NULL);
    release();
    assert_int_equal(rc, -1);
    if (!strstr(err, "test train: step 1 (x") || !strstr(err, "the loss is nan (err nan): stopping"))
        fail_msg("%s", err);
    hg_params_free(m.p);
}

static int setup(void **state) {
    snprintf(root, sizeof root, "/tmp/hg_test_trainer_%d", (int)getpid());
    snprintf(err_path, sizeof err_path, "/tmp/hg_test_trainer_%d.err", (int)getpid());
    return 0;
}

static int teardown(void **state) {
    char cmd[700];
    snprintf(cmd, sizeof cmd, "rm -rf '%s' '%s'", root, err_path);
    return system(cmd);
}

int main(void) {
    hg_set_num_threads(1);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_loss_falls_and_columns_are_named),
        cmocka_unit_test(test_resume_is_bit_exact),
        cmocka_unit_test(test_older_run_resumes_with_completed_settings),
        cmocka_unit_test(test_global_batch_is_one_big_batch),
        cmocka_unit_test(test_refusals),
        cmocka_unit_test(test_nonfinite_loss_stops),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
