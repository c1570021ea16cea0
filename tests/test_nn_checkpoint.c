/* safetensors checkpoints: bit-exact round trip of parameters, Adam state, rng and metadata;
 * mismatch messages; strict rejection of truncated and corrupt files; atomic writes; a file
 * written by Python (tests/fixtures/nn_unet.py) loads into the U-Net's store. */
#include "testutil.h"
#include "test_sys.h"
#include <zlib.h>
#include "nn/checkpoint.h"
#include "test_st_rewrite.h"
#include "nn/unet.h"
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#define FIXTURES "tests/fixtures/nn_unet/"

static char dir[64];
static char path_buf[256];

static const char *tmp_path(const char *name) {
    snprintf(path_buf, sizeof path_buf, "%s/%s", dir, name);
    return path_buf;
}

static bool exists(const char *p) {
    struct stat st;
    return stat(p, &st) == 0;
}

static unsigned char *slurp(const char *p, size_t *n) { return (unsigned char *)OK_PTR(test_slurp(p, n)); }

static void spit(const char *p, const void *b, size_t n) {
    FILE *f = fopen(p, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(b, 1, n, f), n);
    fclose(f);
}

/* A safetensors file from a header string and n data bytes (0x11 each). */
static void write_raw(const char *p, const char *header, size_t n_data) {
    size_t h = strlen(header);
    unsigned char *b = calloc(1, 8 + h + n_data + 1);
    for (int i = 0; i < 8; i++) b[i] = (unsigned char)((uint64_t)h >> (8 * i));
    memcpy(b + 8, header, h);
    memset(b + 8 + h, 0x11, n_data);
    spit(p, b, 8 + h + n_data);
    free(b);
}

/* Reading p must fail with a message that names the file and contains `what`. */
static void expect_rejected(const char *p, const char *what) {
    hg_clear_error();
    hg_st_file *f = hg_st_read(p);
    if (f) { hg_st_free(f); fail_msg("%s was accepted, expected an error about \"%s\"", p, what); }
    if (!strstr(hg_error(), p)) fail_msg("message does not name the file: %s", hg_error());
    if (!strstr(hg_error(), what)) fail_msg("message \"%s\" lacks \"%s\"", hg_error(), what);
}

/* A small model: three named tensors of fixed shapes, random values; adam over it. */
typedef struct model {
    hg_params *p;
    hg_adam *adam;
} model;

static model make_model(hg_dtype dt, uint64_t seed, bool with_extra, bool transpose_b) {
    model m;
    m.p = OK_PTR(hg_params_new(dt, 1 << 16));
    hg_rng r;
    hg_rng_seed(&r, seed);
    hg_tensor *a = OK_PTR(hg_param_new(m.p, "enc.conv.weight", HG_SHAPE(4, 2, 3, 3, 3)));
    hg_tensor *b = transpose_b ? OK_PTR(hg_param_new(m.p, "head.weight", HG_SHAPE(3, 2)))
                            : OK_PTR(hg_param_new(m.p, "head.weight", HG_SHAPE(2, 3)));
    hg_tensor *c = OK_PTR(hg_param_new(m.p, "head.bias", HG_SHAPE(2)));
    hg_tensor_uniform(a, &r, -1, 1);
    hg_tensor_uniform(b, &r, -1, 1);
    hg_tensor_uniform(c, &r, -1, 1);
    if (with_extra) hg_tensor_uniform(OK_PTR(hg_param_new(m.p, "extra.scale", HG_SHAPE(1))), &r, 1, 2);
    m.adam = OK_PTR(hg_adam_new(m.p, 1e-3));
    return m;
}

static void free_model(model *m) {
    hg_adam_free(m->adam);
    hg_params_free(m->p);
}

/* Two Adam steps with random gradients so the moments are non-trivial. */
static void train_a_bit(model *m, uint64_t seed) {
    hg_rng r;
    hg_rng_seed(&r, seed);
    for (int s = 0; s < 2; s++) {
        for (int i = 0; i < m->p->n; i++) hg_tensor_uniform(m->p->items[i].value->grad, &r, -1, 1);
        OK_INT(hg_adam_step(m->adam));
    }
}

static void test_round_trip_bit_exact(void **state) {
    model a = make_model(HG_F32, 1, false, false);
    train_a_bit(&a, 2);
    hg_rng rng;
    hg_rng_seed(&rng, 77);
    for (int i = 0; i < 5; i++) hg_rng_u64(&rng);
    const char *config = "{\"base\": 16, \"note\": \"quotes \\\" and\\nnewlines\", \"lr\": 1e-4}";
    hg_st_meta extra[] = {{"epoch", "12"}, {"data", "valve/train.txt"}};
    hg_checkpoint ck = {.params = a.p, .adam = a.adam, .rng = &rng, .config = config, .meta = extra, .n_meta = 2};
    const char *p = tmp_path("rt.safetensors");
    OK_INT(hg_checkpoint_save(p, &ck));
    char tmp[300];
    snprintf(tmp, sizeof tmp, "%s.tmp", p);
    assert_false(exists(tmp));

    /* A fresh model with other values, loaded from the file, is bitwise the saved one. */
    model b = make_model(HG_F32, 99, false, false);
    hg_rng rng2;
    hg_rng_seed(&rng2, 5);
    char *cfg = NULL;
    hg_checkpoint ck2 = {.params = b.p, .adam = b.adam, .rng = &rng2};
    OK_INT(hg_checkpoint_load(p, &ck2, HG_CKPT_STRICT, &cfg));
    assert_int_equal(b.p->numel, a.p->numel);
    size_t bytes = (size_t)a.p->numel * 4;
    assert_memory_equal(b.p->data, a.p->data, bytes);
    assert_memory_equal(b.adam->m, a.adam->m, bytes);
    assert_memory_equal(b.adam->v, a.adam->v, bytes);
    assert_int_equal(b.adam->step, 2);
    assert_memory_equal(&rng2, &rng, sizeof rng);
    assert_string_equal(cfg, config);
    free(cfg);

    /* The file itself: names, dtypes, metadata as documented. */
    hg_st_file *f = OK_PTR(hg_st_read(p));
    assert_int_equal(f->n_tensors, 9);
    const hg_st_tensor *t = OK_PTR(hg_st_find(f, "adam.v.head.weight"));
    assert_int_equal(t->dtype, HG_ST_F32);
    assert_int_equal(t->ndim, 2);
    assert_int_equal(t->shape[1], 3);
    assert_string_equal(hg_st_meta_get(f, "format"), "hexgrad-checkpoint-1");
    assert_string_equal(hg_st_meta_get(f, "adam.step"), "2");
    assert_string_equal(hg_st_meta_get(f, "epoch"), "12");
    assert_non_null(hg_st_meta_get(f, "adam.lr"));
    assert_true(strtod(hg_st_meta_get(f, "adam.lr"), NULL) == 1e-3);
    assert_null(hg_st_meta_get(f, "nope"));
    size_t n;
    unsigned char *raw = slurp(p, &n);
    uint64_t hl = 0;
    for (int i = 7; i >= 0; i--) hl = hl << 8 | raw[i];
    assert_int_equal(hl % 8, 0); /* data section aligned */
    free(raw);
    hg_st_free(f);

    /* Weights only (no optimizer asked for): the adam.* tensors are not "unexpected". */
    model c = make_model(HG_F32, 3, false, false);
    hg_checkpoint ck3 = {.params = c.p};
    OK_INT(hg_checkpoint_load(p, &ck3, HG_CKPT_STRICT, NULL));
    assert_memory_equal(c.p->data, a.p->data, bytes);
    assert_int_equal(c.adam->step, 0);
    free_model(&a);
    free_model(&b);
    free_model(&c);
}

static void test_float64_store_round_trip(void **state) {
    model a = make_model(HG_F64, 4, true, false);
    train_a_bit(&a, 5);
    const char *p = tmp_path("f64.safetensors");
    hg_checkpoint ck = {.params = a.p, .adam = a.adam};
    OK_INT(hg_checkpoint_save(p, &ck));
    model b = make_model(HG_F64, 6, true, false);
    hg_checkpoint ck2 = {.params = b.p, .adam = b.adam};
    OK_INT(hg_checkpoint_load(p, &ck2, 0, NULL));
    assert_memory_equal(b.p->data, a.p->data, (size_t)a.p->numel * 8);
    assert_memory_equal(b.adam->v, a.adam->v, (size_t)a.p->numel * 8);
    /* Into float32 only with HG_CKPT_CAST. */
    model c = make_model(HG_F32, 7, true, false);
    hg_checkpoint ck3 = {.params = c.p};
    assert_int_equal(hg_checkpoint_load(p, &ck3, 0, NULL), -1);
    assert_non_null(strstr(hg_error(), "head.bias: dtype F64 in file vs F32 in model"));
    OK_INT(hg_checkpoint_load(p, &ck3, HG_CKPT_CAST, NULL));
    for (int64_t i = 0; i < a.p->numel; i++)
        assert_true(((float *)c.p->data)[i] == (float)((double *)a.p->data)[i]);
    free_model(&a);
    free_model(&b);
    free_model(&c);
}

static void test_mismatch_messages(void **state) {
    model a = make_model(HG_F32, 1, true, false);
    const char *p = tmp_path("mm.safetensors");
    hg_checkpoint ck = {.params = a.p};
    OK_INT(hg_checkpoint_save(p, &ck));

    /* Model lacks extra.scale, has head.weight transposed and a parameter the file lacks. */
    model b = make_model(HG_F32, 2, false, true);
    OK_PTR(hg_param_new(b.p, "new.gain", HG_SHAPE(5)));
    hg_adam_free(b.adam); /* an optimizer covers the parameters that exist when it is made */
    b.adam = OK_PTR(hg_adam_new(b.p, 1e-3));
    unsigned char *before = malloc((size_t)b.p->numel * 4);
    memcpy(before, b.p->data, (size_t)b.p->numel * 4);
    hg_checkpoint ck2 = {.params = b.p, .adam = b.adam};
    assert_int_equal(hg_checkpoint_load(p, &ck2, 0, NULL), -1);
    const char *e = hg_error();
    assert_non_null(strstr(e, p));
    assert_non_null(strstr(e, "missing new.gain"));
    assert_non_null(strstr(e, "unexpected extra.scale"));
    assert_non_null(strstr(e, "head.weight: shape (2, 3) in file vs (3, 2) in model"));
    assert_non_null(strstr(e, "no optimizer state"));
    assert_non_null(strstr(e, "missing adam.m.enc.conv.weight"));
    /* all-or-nothing: nothing was copied */
    assert_memory_equal(b.p->data, before, (size_t)b.p->numel * 4);

    /* Partial loads when asked: missing keeps its value, unexpected is ignored. */
    model c = make_model(HG_F32, 3, false, false);
    OK_PTR(hg_param_new(c.p, "new.gain", HG_SHAPE(5)));
    hg_tensor_fill(hg_params_find(c.p, "new.gain")->value, 0.5);
    hg_checkpoint ck3 = {.params = c.p};
    assert_int_equal(hg_checkpoint_load(p, &ck3, HG_CKPT_ALLOW_MISSING, NULL), -1);
    assert_non_null(strstr(hg_error(), "unexpected extra.scale"));
    assert_null(strstr(hg_error(), "missing"));
    OK_INT(hg_checkpoint_load(p, &ck3, HG_CKPT_ALLOW_MISSING | HG_CKPT_ALLOW_UNEXPECTED, NULL));
    assert_memory_equal(hg_params_find(c.p, "head.weight")->value->data, hg_params_find(a.p, "head.weight")->value->data, 24);
    assert_true(hg_tensor_get(hg_params_find(c.p, "new.gain")->value, 4) == 0.5);

    /* rng asked for but not stored; reserved metadata keys refused on save. */
    hg_rng r;
    hg_rng_seed(&r, 1);
    hg_checkpoint ck4 = {.params = a.p, .rng = &r};
    assert_int_equal(hg_checkpoint_load(p, &ck4, 0, NULL), -1);
    assert_non_null(strstr(hg_error(), "no generator state"));
    hg_st_meta bad[] = {{"config", "x"}};
    hg_checkpoint ck5 = {.params = a.p, .meta = bad, .n_meta = 1};
    assert_int_equal(hg_checkpoint_save(tmp_path("reserved.safetensors"), &ck5), -1);
    assert_non_null(strstr(hg_error(), "reserved"));
    assert_false(exists(tmp_path("reserved.safetensors")));
    free(before);
    free_model(&a);
    free_model(&b);
    free_model(&c);
}

static void test_corrupt_files_rejected(void **state) {
    model a = make_model(HG_F32, 1, false, false);
    const char *good = tmp_path("good.safetensors");
    hg_checkpoint ck = {.params = a.p};
    OK_INT(hg_checkpoint_save(good, &ck));
    size_t n;
    unsigned char *raw = slurp(good, &n);
    char p[300];
    snprintf(p, sizeof p, "%s/bad.safetensors", dir);

    spit(p, raw, n - 5); /* last tensor cut short */
    expect_rejected(p, "truncated");
    spit(p, raw, 40); /* inside the header */
    expect_rejected(p, "exceeds the file");
    spit(p, raw, 5);
    expect_rejected(p, "too short");
    unsigned char *longer = malloc(n + 4);
    memcpy(longer, raw, n);
    memset(longer + n, 0, 4);
    spit(p, longer, n + 4); /* trailing bytes */
    expect_rejected(p, "tensors cover");
    free(longer);

    write_raw(p, "{\"a\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]", 8);
    expect_rejected(p, "not valid JSON");
    write_raw(p, "[1, 2]", 0);
    expect_rejected(p, "not a JSON object");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
                 "\"b\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[4,12]}}", 12);
    expect_rejected(p, "overlap");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[4,12]}}", 12);
    expect_rejected(p, "belong to no tensor");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[3],\"data_offsets\":[0,8]}}", 8);
    expect_rejected(p, "needs 12");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,0]}}", 8);
    expect_rejected(p, "end before");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,800]}}", 8);
    expect_rejected(p, "run past");
    write_raw(p, "{\"a\":{\"dtype\":\"BF16\",\"shape\":[2],\"data_offsets\":[0,4]}}", 4);
    expect_rejected(p, "dtype BF16");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[-2],\"data_offsets\":[0,8]}}", 8);
    expect_rejected(p, "shape entry 0");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[2]}}", 8);
    expect_rejected(p, "data_offsets");
    write_raw(p, "{\"__metadata__\":{\"k\":3}}", 0);
    expect_rejected(p, "not a string");
    write_raw(p, "{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]},"
                 "\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[4,8]}}", 8);
    expect_rejected(p, "twice");
    write_raw(p, "{} x", 0);
    expect_rejected(p, "text after the JSON value");
    expect_rejected(tmp_path("does-not-exist.safetensors"), "cannot open");

    /* An empty but valid file is fine; a checkpoint load of a corrupt file says why. */
    write_raw(p, "{}      ", 0);
    hg_st_file *f = OK_PTR(hg_st_read(p));
    assert_int_equal(f->n_tensors, 0);
    hg_st_free(f);
    spit(p, raw, n - 1);
    assert_int_equal(hg_checkpoint_load(p, &ck, 0, NULL), -1);
    assert_non_null(strstr(hg_error(), p));
    free(raw);
    free_model(&a);
}

/* A write that fails half way (file size limit: EFBIG) leaves the old file as it was and no
 * temporary behind; so does a directory that does not exist. */
static void test_atomic_write(void **state) {
    model a = make_model(HG_F32, 1, false, false);
    const char *p = tmp_path("atomic.safetensors");
    char path[300], tmp[310];
    snprintf(path, sizeof path, "%s", p);
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    hg_checkpoint ck = {.params = a.p};
    OK_INT(hg_checkpoint_save(path, &ck));
    size_t n0;
    unsigned char *old = slurp(path, &n0);

    model big = make_model(HG_F32, 2, false, false);
    hg_tensor_uniform(OK_PTR(hg_param_new(big.p, "big", HG_SHAPE(20000))), &(hg_rng){{1, 2, 3, 4}}, 0, 1);
    hg_adam_free(big.adam); /* its moments must cover the new parameter too */
    big.adam = OK_PTR(hg_adam_new(big.p, 1e-3));
    hg_checkpoint ckb = {.params = big.p, .adam = big.adam};
    struct rlimit saved, lim;
    getrlimit(RLIMIT_FSIZE, &saved);
    lim = saved;
    lim.rlim_cur = 16384; /* well below the ~240 kB the new file needs */
    void (*prev)(int) = signal(SIGXFSZ, SIG_IGN);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &lim), 0);
    int rc = hg_checkpoint_save(path, &ckb);
    setrlimit(RLIMIT_FSIZE, &saved);
    signal(SIGXFSZ, prev);
    assert_int_equal(rc, -1);
    assert_non_null(strstr(hg_error(), path));
    if (!strstr(hg_error(), "cannot write") && !strstr(hg_error(), "write failed"))
        fail_msg("unexpected message: %s", hg_error());
    assert_false(exists(tmp));
    size_t n1;
    unsigned char *now = slurp(path, &n1);
    assert_int_equal(n1, n0);
    assert_memory_equal(now, old, n0);
    free(now);

    assert_int_equal(hg_checkpoint_save(tmp_path("no/such/dir/x.safetensors"), &ck), -1);
    assert_non_null(strstr(hg_error(), "cannot write"));

    /* And a successful overwrite replaces it completely. */
    OK_INT(hg_checkpoint_save(path, &ckb));
    assert_false(exists(tmp));
    hg_st_file *f = OK_PTR(hg_st_read(path));
    assert_non_null(hg_st_find(f, "adam.m.big"));
    hg_st_free(f);
    free(old);
    free_model(&a);
    free_model(&big);
}

/* The state_dict that Python wrote by hand (json + struct), with the U-Net's names of before
 * (c1_1.weight, ...), loads into the U-Net's store through hg_unet_legacy_name: every shape
 * matches; without the map it is missing every authors' name. */
static void test_python_written_file_loads_into_unet(void **state) {
    hg_unet_config cfg = HG_UNET_PAPER;
    cfg.base = 2;
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_unet m;
    OK_INT(hg_unet_init(&m, p, NULL, cfg, NULL));
    hg_checkpoint ck = {.params = p};
    assert_int_equal(hg_checkpoint_load(FIXTURES "unet_b2.safetensors", &ck, HG_CKPT_STRICT, NULL), -1);
    assert_non_null(strstr(hg_error(), "missing conv3d_c1_1.weight"));
    assert_non_null(strstr(hg_error(), "52 problems")); /* 26 missing, 26 unexpected */
    ck.legacy_name = hg_unet_legacy_name;
    OK_INT(hg_checkpoint_load(FIXTURES "unet_b2.safetensors", &ck, HG_CKPT_STRICT, NULL));
    hg_st_file *f = OK_PTR(hg_st_read(FIXTURES "unet_b2.safetensors"));
    assert_int_equal(f->n_tensors, HG_UNET_N_WEIGHTS);
    assert_string_equal(hg_st_meta_get(f, "B"), "2");
    char buf[128];
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        const char *old = OK_PTR(hg_unet_legacy_name(hg_unet_weight_name((hg_unet_weight)i), buf, sizeof buf));
        const hg_st_tensor *t = OK_PTR(hg_st_find(f, old));
        assert_memory_equal(t->data, m.w[i]->data, (size_t)(t->end - t->begin));
    }
    hg_st_free(f);
    hg_params_free(p);

    /* A model of another width says which shapes differ. */
    cfg.base = 3;
    p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    OK_INT(hg_unet_init(&m, p, NULL, cfg, NULL));
    ck.params = p;
    assert_int_equal(hg_checkpoint_load(FIXTURES "unet_b2.safetensors", &ck, 0, NULL), -1);
    assert_non_null(strstr(hg_error(), "conv3d_c1_1.weight: shape (2, 1, 3, 3, 3) in file vs (3, 1, 3, 3, 3) in model"));
    assert_non_null(strstr(hg_error(), "26 problems"));
    hg_params_free(p);
}

/* A training checkpoint written under the older U-Net names (prefixed, with Adam's moments,
 * as a last.safetensors of before) resumes into a model with the authors' names: weights and
 * moments land in the right slots. A checkpoint written now uses the authors' names. */
static void test_legacy_unet_names_with_moments(void **state) {
    hg_unet_config cfg = HG_UNET_PAPER;
    cfg.base = 2;
    char buf[128], full[160];
    hg_params *old = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_rng r;
    hg_rng_seed(&r, 3);
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        int64_t shape[5];
        hg_unet_weight_shape(cfg, (hg_unet_weight)i, shape);
        snprintf(full, sizeof full, "unet.%s", hg_unet_weight_name((hg_unet_weight)i));
        OK_PTR(hg_unet_legacy_name(full, buf, sizeof buf));
        assert_int_equal(strncmp(buf, "unet.", 5), 0);
        hg_tensor_uniform(OK_PTR(hg_param_new(old, buf, 5, shape)), &r, -1, 1);
    }
    hg_adam *oa = OK_PTR(hg_adam_new(old, 1e-3));
    for (int s = 0; s < 2; s++) {
        for (int i = 0; i < old->n; i++) hg_tensor_uniform(old->items[i].value->grad, &r, -1, 1);
        OK_INT(hg_adam_step(oa));
    }
    const char *path = tmp_path("legacy_unet.safetensors");
    OK_INT(hg_checkpoint_save(path, &(hg_checkpoint){.params = old, .adam = oa}));
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_unet m;
    OK_INT(hg_unet_init(&m, p, "unet.", cfg, NULL));
    hg_adam *a = OK_PTR(hg_adam_new(p, 1e-3));
    hg_checkpoint ck = {.params = p, .adam = a, .legacy_name = hg_unet_legacy_name};
    OK_INT(hg_checkpoint_load(path, &ck, HG_CKPT_STRICT, NULL));
    assert_int_equal(a->step, 2);
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        assert_memory_equal(p->items[i].value->data, old->items[i].value->data, (size_t)old->items[i].value->numel * 4);
        assert_int_equal(p->items[i].offset, old->items[i].offset);
    }
    assert_memory_equal(a->m, oa->m, (size_t)p->numel * 4);
    assert_memory_equal(a->v, oa->v, (size_t)p->numel * 4);
    /* not a U-Net name: no legacy name */
    assert_null(hg_unet_legacy_name("gcn.layers.0.weight", buf, sizeof buf));
    assert_null(hg_unet_legacy_name("unet.xconv3d_c1_1.weight", buf, sizeof buf));
    /* saved now: the authors' names */
    OK_INT(hg_checkpoint_save(path, &(hg_checkpoint){.params = p}));
    hg_st_file *f = OK_PTR(hg_st_read(path));
    assert_non_null(hg_st_find(f, "unet.conv3d_c1_1.weight"));
    assert_non_null(hg_st_find(f, "unet.ds3_1x1_conv3d.weight"));
    assert_null(hg_st_find(f, "unet.c1_1.weight"));
    hg_st_free(f);
    hg_adam_free(a);
    hg_adam_free(oa);
    hg_params_free(p);
    hg_params_free(old);
}

/* An optimizer created before the last parameter covers too little: refused, never read
 * out of bounds. */
static void test_stale_optimizer_refused(void **state) {
    model m = make_model(HG_F32, 7, false, false);
    OK_PTR(hg_param_new(m.p, "late.weight", HG_SHAPE(5)));
    const char *p = tmp_path("stale.safetensors");
    hg_checkpoint ck = {.params = m.p, .adam = m.adam};
    assert_int_equal(hg_checkpoint_save(p, &ck), -1);
    char expect[160];
    snprintf(expect, sizeof expect, "the optimizer's state covers %lld elements, the parameters %lld",
             (long long)m.adam->numel, (long long)m.p->numel);
    assert_true(m.adam->numel + 5 == m.p->numel);
    assert_non_null(strstr(hg_error(), expect));
    assert_int_equal(hg_checkpoint_load(p, &ck, HG_CKPT_STRICT, NULL), -1);
    assert_non_null(strstr(hg_error(), "the optimizer's state covers"));
    free_model(&m);
}

/* Loading p into m must fail naming the file and `what`, leaving m's values as they were. */
static void expect_load_refused(const char *p, model *m, unsigned flags, const char *what) {
    size_t bytes = (size_t)m->p->numel * hg_dtype_size(m->p->dtype);
    void *before = malloc(bytes);
    memcpy(before, m->p->data, bytes);
    int64_t step = m->adam->step;
    hg_checkpoint ck = {.params = m->p, .adam = m->adam};
    hg_clear_error();
    if (!hg_checkpoint_load(p, &ck, flags, NULL)) fail_msg("%s loaded, expected an error about \"%s\"", p, what);
    if (!strstr(hg_error(), p) || !strstr(hg_error(), what)) fail_msg("message \"%s\" lacks \"%s\"", hg_error(), what);
    assert_memory_equal(m->p->data, before, bytes);
    assert_int_equal(m->adam->step, step);
    free(before);
}

/* Every tensor's CRC-32 is stored and verified: a flipped bit anywhere in the data is an
 * error naming the tensor; files without checksums (older ones, other programs') still load;
 * checksums for some tensors only, for no tensor, or malformed ones are refused. */
static void test_checksums(void **state) {
    model a = make_model(HG_F32, 3, false, false);
    train_a_bit(&a, 4);
    const char *p = tmp_path("crc.safetensors");
    hg_checkpoint ck = {.params = a.p, .adam = a.adam};
    OK_INT(hg_checkpoint_save(p, &ck));
    hg_st_file *f = OK_PTR(hg_st_read(p));
    assert_true(f->checksummed);
    const hg_st_tensor *bias = OK_PTR(hg_st_find(f, "head.bias"));
    size_t bias_at = (size_t)((const unsigned char *)bias->data - f->bytes), n = f->size;
    assert_non_null(hg_st_meta_get(f, "crc32.adam.v.head.bias"));
    hg_st_free(f);
    size_t len;
    unsigned char *raw = slurp(p, &len);
    assert_int_equal(len, n);
    char bad[300];
    snprintf(bad, sizeof bad, "%s/flipped.safetensors", dir);
    for (size_t at = bias_at; at < bias_at + 8; at += 5) { /* one bit, in two places */
        raw[at] ^= 0x10;
        spit(bad, raw, len);
        raw[at] ^= 0x10;
        expect_rejected(bad, "tensor head.bias fails its checksum");
        model b = make_model(HG_F32, 9, false, false);
        expect_load_refused(bad, &b, HG_CKPT_STRICT, "checksum");
        free_model(&b);
    }
    free(raw);
    /* the writer keeps the prefix for itself */
    hg_st_writer *w = OK_PTR(hg_st_writer_new());
    assert_int_equal(hg_st_add_meta(w, "crc32.x", "00000000"), -1);
    hg_st_writer_free(w);
    /* no checksums: loads, unverified */
    write_raw(bad, "{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]}}", 4);
    f = OK_PTR(hg_st_read(bad));
    assert_false(f->checksummed);
    hg_st_free(f);
    /* 0x11111111 as bytes: crc32 = zlib.crc32(b"\x11" * 4) */
    char hdr[400];
    unsigned crc = (unsigned)crc32(0, (const unsigned char *)"\x11\x11\x11\x11", 4);
    snprintf(hdr, sizeof hdr, "{\"__metadata__\":{\"crc32.a\":\"%08x\"},\"a\":{\"dtype\":\"F32\",\"shape\":[1],"
             "\"data_offsets\":[0,4]}}", crc);
    write_raw(bad, hdr, 4);
    f = OK_PTR(hg_st_read(bad));
    assert_true(f->checksummed);
    hg_st_free(f);
    snprintf(hdr, sizeof hdr, "{\"__metadata__\":{\"crc32.a\":\"%08x\"},\"a\":{\"dtype\":\"F32\",\"shape\":[1],"
             "\"data_offsets\":[0,4]},\"b\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[4,8]}}", crc);
    write_raw(bad, hdr, 8);
    expect_rejected(bad, "tensor b has no checksum");
    write_raw(bad, "{\"__metadata__\":{\"crc32.zz\":\"00000000\"},\"a\":{\"dtype\":\"F32\",\"shape\":[1],"
                   "\"data_offsets\":[0,4]}}", 4);
    expect_rejected(bad, "crc32.zz names no tensor");
    write_raw(bad, "{\"__metadata__\":{\"crc32.a\":\"12345\"},\"a\":{\"dtype\":\"F32\",\"shape\":[1],"
                   "\"data_offsets\":[0,4]}}", 4);
    expect_rejected(bad, "not 8 hex digits");
    /* duplicate keys: in __metadata__, in a tensor's entry */
    write_raw(bad, "{\"__metadata__\":{\"step\":\"1\",\"step\":\"2\"}}", 0);
    expect_rejected(bad, "\"step\" appears twice");
    write_raw(bad, "{\"a\":{\"dtype\":\"F32\",\"dtype\":\"F64\",\"shape\":[1],\"data_offsets\":[0,4]}}", 4);
    expect_rejected(bad, "\"dtype\" appears twice");
    free_model(&a);
}

/* Values a model cannot use are refused at load, naming the file and the tensor: NaN/Inf
 * weights, a float64 value beyond float32 loaded into a float32 model, a negative second
 * moment; and step counts that are not integers in [0, 2^53]. */
static void test_bad_values_refused(void **state) {
    model a = make_model(HG_F32, 5, false, false);
    train_a_bit(&a, 6);
    const char *p = tmp_path("vals.safetensors");
    hg_checkpoint ck = {.params = a.p, .adam = a.adam};
    OK_INT(hg_checkpoint_save(p, &ck));
    char bad[300];
    snprintf(bad, sizeof bad, "%s/vals_bad.safetensors", dir);
    model b = make_model(HG_F32, 8, false, false);
    st_rewrite(p, bad, NULL, NULL, "head.bias", NAN);
    expect_load_refused(bad, &b, HG_CKPT_STRICT, "tensor head.bias: element 0 is nan");
    st_rewrite(p, bad, NULL, NULL, "enc.conv.weight", -INFINITY);
    expect_load_refused(bad, &b, HG_CKPT_STRICT, "enc.conv.weight: element 0 is -inf");
    st_rewrite(p, bad, NULL, NULL, "adam.m.head.weight", NAN);
    expect_load_refused(bad, &b, HG_CKPT_STRICT, "adam.m.head.weight");
    st_rewrite(p, bad, NULL, NULL, "adam.v.head.weight", -1e-3);
    expect_load_refused(bad, &b, HG_CKPT_STRICT, "second moments are >= 0");
    const char *steps[][2] = {{"99999999999999999999", "out of range"}, {"-5", "out of range"},
                              {"abc", "not an integer"}, {"12x", "not an integer"}, {"", "not an integer"},
                              {"9007199254740993", "out of range"}};
    for (int k = 0; k < 6; k++) {
        st_rewrite(p, bad, "adam.step", steps[k][0], NULL, 0);
        expect_load_refused(bad, &b, HG_CKPT_STRICT, steps[k][1]);
        assert_non_null(strstr(hg_error(), "adam.step"));
    }
    st_rewrite(p, bad, "adam.step", "9007199254740992", NULL, 0); /* 2^53: the largest accepted */
    hg_checkpoint ckb = {.params = b.p, .adam = b.adam};
    OK_INT(hg_checkpoint_load(bad, &ckb, HG_CKPT_STRICT, NULL));
    assert_true(b.adam->step == (int64_t)1 << 53);
    for (int i = 0; i < b.p->n; i++) hg_tensor_fill(b.p->items[i].value->grad, 0.5);
    assert_int_equal(hg_adam_step(b.adam), -1); /* no overflow, no NaN: a message */
    free_model(&b);
    /* float64 1e300 into a float32 model */
    model d = make_model(HG_F64, 5, false, false);
    const char *p64 = tmp_path("vals64.safetensors");
    hg_checkpoint ckd = {.params = d.p, .adam = d.adam};
    OK_INT(hg_checkpoint_save(p64, &ckd));
    st_rewrite(p64, bad, NULL, NULL, "head.weight", 1e300);
    model e = make_model(HG_F32, 8, false, false);
    expect_load_refused(bad, &e, HG_CKPT_CAST, "beyond the float32 range");
    free_model(&e);
    free_model(&d);
    /* the metadata readers */
    st_rewrite(p, bad, "step", " 5", NULL, 0);
    hg_st_file *f = OK_PTR(hg_st_read(bad));
    int64_t v;
    double x;
    assert_int_equal(hg_st_meta_i64(f, "step", 0, 10, &v), -1);
    assert_int_equal(hg_st_meta_i64(f, "nope", 0, 10, &v), -1);
    assert_non_null(strstr(hg_error(), "no metadata nope"));
    hg_st_free(f);
    st_rewrite(p, bad, "best_val", "nan", NULL, 0);
    f = OK_PTR(hg_st_read(bad));
    assert_int_equal(hg_st_meta_f64(f, "best_val", 0, INFINITY, &x), -1);
    hg_st_free(f);
    st_rewrite(p, bad, "best_val", "inf", NULL, 0);
    f = OK_PTR(hg_st_read(bad));
    OK_INT(hg_st_meta_f64(f, "best_val", 0, INFINITY, &x));
    assert_true(isinf(x));
    assert_int_equal(hg_st_meta_f64(f, "best_val", 0, 1, &x), -1);
    assert_non_null(strstr(hg_error(), "out of range"));
    hg_st_free(f);
    free_model(&a);
}

static void test_rng_text(void **state) {
    hg_rng r, s;
    hg_rng_seed(&r, 123);
    char buf[68];
    hg_rng_format(&r, buf);
    assert_int_equal(strlen(buf), 67);
    OK_INT(hg_rng_parse(buf, &s));
    assert_memory_equal(&r, &s, sizeof r);
    assert_int_equal(hg_rng_parse("1 2 3", &s), -1);
    assert_int_equal(hg_rng_parse("0 0 0 0", &s), -1);
    assert_int_equal(hg_rng_parse("1 2 3 4 5", &s), -1);
    assert_int_equal(hg_rng_parse("1 2 3 x", &s), -1);
}

static int setup(void **state) {
    snprintf(dir, sizeof dir, "/tmp/hg_ckpt_XXXXXX");
    return mkdtemp(dir) ? 0 : -1;
}

static int teardown(void **state) {
    return test_sh("rm -rf '%s'", dir) == 0 ? 0 : -1;
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_round_trip_bit_exact),
        cmocka_unit_test(test_float64_store_round_trip),
        cmocka_unit_test(test_mismatch_messages),
        cmocka_unit_test(test_corrupt_files_rejected),
        cmocka_unit_test(test_atomic_write),
        cmocka_unit_test(test_python_written_file_loads_into_unet),
        cmocka_unit_test(test_legacy_unet_names_with_moments),
        cmocka_unit_test(test_stale_optimizer_refused),
        cmocka_unit_test(test_rng_text),
        cmocka_unit_test(test_checksums),
        cmocka_unit_test(test_bad_values_refused),
    };
    if (getenv("HG_TEST_FILTER")) cmocka_set_test_filter(getenv("HG_TEST_FILTER"));
    return cmocka_run_group_tests_name("nn_checkpoint", tests, setup, teardown);
}
