/* The paper's U-Net: parameter names/count/init, forward and backward parity with the torch
 * module (fixtures from tests/fixtures/nn_unet.py), the inference path, dropout, a float64
 * gradcheck of the whole network, bad input. */
#include "testutil.h"
#include "nn/checkpoint.h"
#include "nn/module.h"
#include "nn/unet.h"

#define FIXTURES "tests/fixtures/nn_unet/"

/* The authors' Net (dcvm/models/unet3d_mtm_only_displacements.py): its state_dict names. */
static const char *const torch_names[HG_UNET_N_WEIGHTS] = {
    "conv3d_c1_1.weight", "conv3d_c1_2.weight", "lrelu_conv_c1.1.weight", "conv3d_c2.weight",
    "norm_lrelu_conv_c2.2.weight", "conv3d_c3.weight", "norm_lrelu_conv_c3.2.weight", "conv3d_c4.weight",
    "norm_lrelu_conv_c4.2.weight", "conv3d_c5.weight", "norm_lrelu_conv_c5.2.weight",
    "norm_lrelu_upscale_conv_norm_lrelu_l0.3.weight", "conv3d_l0.weight", "conv_norm_lrelu_l1.0.weight",
    "conv3d_l1.weight", "norm_lrelu_upscale_conv_norm_lrelu_l1.3.weight", "conv_norm_lrelu_l2.0.weight",
    "conv3d_l2.weight", "norm_lrelu_upscale_conv_norm_lrelu_l2.3.weight", "conv_norm_lrelu_l3.0.weight",
    "conv3d_l3.weight", "norm_lrelu_upscale_conv_norm_lrelu_l3.3.weight", "conv_norm_lrelu_l4.0.weight",
    "conv3d_l4.weight", "ds2_1x1_conv3d.weight", "ds3_1x1_conv3d.weight"};
/* The names this project gave them before (checkpoints written then still load). */
static const char *const legacy_names[HG_UNET_N_WEIGHTS] = {
    "c1_1.weight", "c1_2.weight", "lc1.1.weight", "c2.weight", "n2.2.weight", "c3.weight",
    "n3.2.weight", "c4.weight", "n4.2.weight", "c5.weight", "n5.2.weight", "l0u.3.weight",
    "l0.weight", "l1c.0.weight", "l1.weight", "l1u.3.weight", "l2c.0.weight", "l2.weight",
    "l2u.3.weight", "l3c.0.weight", "l3.weight", "l3u.3.weight", "l4c.0.weight", "l4.weight",
    "ds2.weight", "ds3.weight"};

static void test_param_names_count_and_init(void **state) {
    hg_unet_config cfg = HG_UNET_PAPER;
    assert_int_equal(hg_unet_param_count(cfg), 7124560);
    assert_int_equal(hg_unet_tap_channels(cfg) + 3, 227);
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 8 << 20));
    hg_rng r;
    hg_rng_seed(&r, 1);
    hg_unet m;
    OK_INT(hg_unet_init(&m, p, NULL, cfg, &r));
    assert_int_equal(hg_params_count(p), 7124560);
    assert_int_equal(p->n, HG_UNET_N_WEIGHTS);
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        assert_string_equal(p->items[i].name, torch_names[i]); /* torch's state_dict order */
        assert_ptr_equal(m.w[i], p->items[i].value);
    }
    char s[96];
    assert_string_equal(hg_tensor_shape_str(m.w[HG_UNET_L0U], s, sizeof s), "(128, 256, 3, 3, 3)");
    assert_string_equal(hg_tensor_shape_str(m.w[HG_UNET_DS2], s, sizeof s), "(3, 128, 1, 1, 1)");
    /* Init: final 1x1 convs in +-1e-3; others U(+-1/sqrt(fan_in)) with the uniform's std. */
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        const hg_tensor *w = m.w[i];
        bool small = i == HG_UNET_L4 || i == HG_UNET_DS2 || i == HG_UNET_DS3;
        double bound = small ? 1e-3 : 1 / sqrt((double)(w->numel / w->shape[0])) * (1 + 1e-6), sq = 0, mx = 0;
        for (int64_t k = 0; k < w->numel; k++) {
            double v = hg_tensor_get(w, k);
            sq += v * v;
            mx = fmax(mx, fabs(v));
        }
        if (mx > bound) fail_msg("%s: |w| max %g beyond %g", torch_names[i], mx, bound);
        double sd = sqrt(sq / (double)w->numel), want = bound / sqrt(3.0);
        if (w->numel >= 1000 && fabs(sd - want) > 0.05 * want)
            fail_msg("%s: std %g, expected %g", torch_names[i], sd, want);
    }
    /* Helpers by prefix; a prefixed copy binds back. */
    assert_int_equal(hg_params_count_prefix(p, "conv3d_l4"), 3 * 32);
    assert_int_equal(hg_params_n_prefix(p, "norm_lrelu_"), 8);
    assert_int_equal(hg_params_n_prefix(p, "n"), 8);
    assert_int_equal(hg_params_freeze(p, "conv3d_c", true), 6);
    char *listing = NULL;
    size_t listing_len = 0;
    FILE *mem = open_memstream(&listing, &listing_len);
    hg_params_print(p, "norm_lrelu_conv_", mem);
    fclose(mem);
    assert_non_null(strstr(listing, "norm_lrelu_conv_c2.2.weight"));
    assert_non_null(strstr(listing, "(32, 32, 3, 3, 3)"));
    assert_null(strstr(listing, "c1_1"));
    assert_non_null(strstr(listing, "4 parameters, 2350080 elements (0 frozen), float32"));
    free(listing);
    mem = open_memstream(&listing, &listing_len);
    hg_params_print(p, NULL, mem);
    fclose(mem);
    char *line = strstr(listing, "conv3d_c1_1.weight");
    assert_non_null(line);
    *strchr(line, '\n') = 0;
    assert_non_null(strstr(line, "(16, 1, 3, 3, 3)"));
    assert_non_null(strstr(line, " 432 frozen"));
    line[strlen(line)] = '\n';
    assert_non_null(strstr(listing, "26 parameters, 7124560 elements"));
    free(listing);
    hg_params *q = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_unet_config small = cfg;
    small.base = 2;
    OK_INT(hg_unet_init(&m, q, "unet.", small, NULL));
    assert_string_equal(q->items[4].name, "unet.norm_lrelu_conv_c2.2.weight");
    assert_int_equal(hg_params_count(q), hg_unet_param_count(small));
    hg_unet b;
    OK_INT(hg_unet_bind(&b, q, "unet.", small));
    assert_ptr_equal(b.w[HG_UNET_L3U], m.w[HG_UNET_L3U]);
    small.base = 3;
    assert_int_equal(hg_unet_bind(&b, q, "unet.", small), -1);
    assert_non_null(strstr(hg_error(), "unet.conv3d_c1_1.weight has shape (2, 1, 3, 3, 3)"));
    hg_params_free(q);
    hg_params_free(p);
}

/* The loss seed of the fixtures: G[i] = sin(0.37 i + 0.1) over the flat index. */
static hg_tensor *seed_like(hg_arena *a, const hg_tensor *t) {
    hg_tensor *g = OK_PTR(hg_tensor_new(a, t->dtype, t->ndim, t->shape));
    for (int64_t i = 0; i < g->numel; i++) hg_tensor_set(g, i, (float)sin(0.37 * (double)i + 0.1));
    return g;
}

/* max |a - b| <= rtol * max |b|, and element-wise |a - b| <= rtol |b| + rtol/10 max |b|. */
static void expect_close(const char *what, const hg_tensor *a, const hg_tensor *b, double rtol) {
    if (a->numel != b->numel) fail_msg("%s: %lld elements vs %lld", what, (long long)a->numel, (long long)b->numel);
    double scale = 0, worst = 0;
    for (int64_t i = 0; i < b->numel; i++) scale = fmax(scale, fabs(hg_tensor_get(b, i)));
    for (int64_t i = 0; i < b->numel; i++) {
        double x = hg_tensor_get(a, i), y = hg_tensor_get(b, i), e = fabs(x - y);
        worst = fmax(worst, e);
        if (!(e <= rtol * fabs(y) + 0.1 * rtol * scale))
            fail_msg("%s: element %lld is %.9g, torch %.9g (max |torch| %.4g)", what, (long long)i, x, y, scale);
    }
    if (!(worst <= rtol * scale)) fail_msg("%s: max error %g > %g", what, worst, rtol * scale);
}

typedef struct fixture_model {
    hg_params *p;
    hg_unet m;
} fixture_model;

/* The torch module's weights (float32 values) in a store of dtype dt. */
static fixture_model load_fixture_model_as(hg_dtype dt) {
    fixture_model f;
    hg_unet_config cfg = HG_UNET_PAPER;
    cfg.base = 2;
    f.p = OK_PTR(hg_params_new(dt, 1 << 20));
    OK_INT(hg_unet_init(&f.m, f.p, NULL, cfg, NULL));
    /* the fixture was written with the older names: they load through the legacy map */
    hg_checkpoint ck = {.params = f.p, .legacy_name = hg_unet_legacy_name};
    OK_INT(hg_checkpoint_load(FIXTURES "unet_b2.safetensors", &ck, HG_CKPT_CAST, NULL));
    return f;
}
static fixture_model load_fixture_model(void) { return load_fixture_model_as(HG_F32); }

/* ||a - b|| / ||b|| */
static double rel_l2(const hg_tensor *a, const hg_tensor *b) {
    double d = 0, n = 0;
    for (int64_t i = 0; i < b->numel; i++) {
        double y = hg_tensor_get(b, i), e = hg_tensor_get(a, i) - y;
        d += e * e;
        n += y * y;
    }
    return sqrt(d / n);
}

/* Forward (eval: the torch module ran in eval(), dropout off) and backward of sum(field * G)
 * in dtype dt, compared with torch's float64 results. float64 must agree to rounding (1e-6
 * forward, 1e-5 gradients, element-wise). float32: the forward to 1e-4; the gradients are
 * noisy in any float32 implementation, because a pre-activation within rounding of 0 flips
 * its LeakyReLU slope (1 vs 0.01) and every InstanceNorm backward cancels most of its input, so
 * torch's own float32 gradients are ~0.4-0.9% (relative L2) off float64 and which elements
 * flip differs between implementations. Ours must stay within 3x torch's worst float32
 * error (both printed with HG_VERBOSE=1). */
static void torch_parity(hg_dtype dt) {
    const bool f64 = dt == HG_F64;
    fixture_model f = load_fixture_model_as(dt);
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    c->training = false;
    hg_tensor *x = load_npy(c->step, FIXTURES "unet_x.npy", dt);
    OK_INT(hg_tensor_requires_grad(c->step, x));
    hg_unet_out o;
    OK_INT(hg_unet_forward(c, &f.m, x, NULL, &o));
    char s[96];
    assert_string_equal(hg_tensor_shape_str(o.field, s, sizeof s), "(1, 3, 32, 32, 32)");
    assert_string_equal(hg_tensor_shape_str(o.feat[0], s, sizeof s), "(1, 4, 32, 32, 32)");
    assert_string_equal(hg_tensor_shape_str(o.feat[1], s, sizeof s), "(1, 8, 16, 16, 16)");
    assert_string_equal(hg_tensor_shape_str(o.feat[2], s, sizeof s), "(1, 16, 8, 8, 8)");
    expect_close("field", o.field, load_npy(c->step, FIXTURES "unet_out.npy", dt), f64 ? 1e-6 : 1e-4);

    hg_params_zero_grad(f.p);
    OK_INT(hg_backward_with(c, o.field, seed_like(c->step, o.field)));
    hg_st_file *g = OK_PTR(hg_st_read(FIXTURES "unet_b2_grads.safetensors"));
    double worst = 0, worst_torch = 0, errs[HG_UNET_N_WEIGHTS + 1], torch_errs[HG_UNET_N_WEIGHTS + 1];
    for (int i = 0; i <= HG_UNET_N_WEIGHTS; i++) {
        const char *name = i < HG_UNET_N_WEIGHTS ? torch_names[i] : "input";
        hg_tensor *want, *got;
        if (i < HG_UNET_N_WEIGHTS) {
            const hg_st_tensor *t = OK_PTR(hg_st_find(g, legacy_names[i])); /* the fixture's names */
            want = OK_PTR(hg_tensor_new(c->step, dt, t->ndim, t->shape));
            OK_INT(hg_st_copy_to(g, t, want->data, f64 ? HG_ST_F64 : HG_ST_F32));
            got = f.m.w[i]->grad;
        } else {
            want = load_npy(c->step, FIXTURES "unet_gx.npy", dt);
            got = x->grad;
        }
        if (f64) {
            expect_close(name, got, want, 1e-6);
            continue;
        }
        char key[128];
        snprintf(key, sizeof key, "torch_float32_l2_err.%s", i < HG_UNET_N_WEIGHTS ? legacy_names[i] : name);
        errs[i] = rel_l2(got, want);
        torch_errs[i] = strtod(OK_PTR(hg_st_meta_get(g, key)), NULL);
        worst = fmax(worst, errs[i]);
        worst_torch = fmax(worst_torch, torch_errs[i]);
    }
    for (int i = 0; !f64 && i <= HG_UNET_N_WEIGHTS; i++) {
        const char *name = i < HG_UNET_N_WEIGHTS ? torch_names[i] : "input";
        if (getenv("HG_VERBOSE")) print_message("%-14s float32 %.3g torch %.3g\n", name, errs[i], torch_errs[i]);
        if (!(errs[i] <= 3 * worst_torch))
            fail_msg("%s: float32 gradient off by %.3g (relative L2); torch's float32 is off by up to %.3g", name,
                     errs[i], worst_torch);
    }
    if (!f64) print_message("float32 gradients: worst relative L2 error %.3g (torch's own float32: %.3g)\n", worst, worst_torch);
    hg_st_free(g);
    hg_ctx_free(c);
    hg_params_free(f.p);
}

static void test_torch_parity_float64(void **state) { torch_parity(HG_F64); }
static void test_torch_parity_float32(void **state) { torch_parity(HG_F32); }

/* The inference path computes the same field and taps with no graph and far less memory. */
static void test_inference_path(void **state) {
    fixture_model f = load_fixture_model();
    hg_ctx *train = OK_PTR(hg_ctx_new(0, 0)), *inf = OK_PTR(hg_ctx_new(0, 0));
    train->training = false;
    hg_tensor *x = load_npy(train->step, FIXTURES "unet_x.npy", HG_F32);
    hg_tensor *x2 = OK_PTR(hg_tensor_copy(inf->step, x));
    hg_unet_out a, b;
    OK_INT(hg_unet_forward(train, &f.m, x, NULL, &a));
    assert_true(train->n_nodes > 50);
    inf->training = true; /* infer turns dropout off itself and restores the flags */
    OK_INT(hg_unet_infer(inf, &f.m, x2, true, &b));
    assert_true(inf->grad_enabled);
    assert_true(inf->training);
    assert_int_equal(inf->n_nodes, 0);
    assert_false(b.field->requires_grad);
    /* the same ops in the same order: the same bits */
    assert_memory_equal(b.field->data, a.field->data, (size_t)a.field->numel * 4);
    for (int k = 0; k < 3; k++) assert_memory_equal(b.feat[k]->data, a.feat[k]->data, (size_t)a.feat[k]->numel * 4);
    size_t peak_inf = b.peak_bytes, peak_train = train->step->high_water;
    assert_true(peak_inf > 0);
    if (getenv("HG_VERBOSE")) print_message("inference peak %zu bytes, recorded forward %zu\n", peak_inf, peak_train);
    if (!(peak_inf * 5 < peak_train * 2))
        fail_msg("inference held %zu bytes at its peak, the recorded forward %zu: intermediates not released", peak_inf, peak_train);
    /* Without taps only the field is left past the input. */
    hg_ctx_reset(inf);
    x2 = OK_PTR(hg_tensor_copy(inf->step, x));
    size_t mark = inf->step->used;
    OK_INT(hg_unet_infer(inf, &f.m, x2, false, &b));
    assert_null(b.feat[0]);
    assert_true(inf->step->used - mark < (size_t)b.field->numel * 4 + 4096);
    assert_memory_equal(b.field->data, a.field->data, (size_t)a.field->numel * 4);
    hg_ctx_free(train);
    hg_ctx_free(inf);
    hg_params_free(f.p);
}

/* cfg.ds3_bias adds "ds3_1x1_conv3d.bias" after the weights (the authors' unet3d_mtm.py): it
 * shifts the field by exactly b per channel (ds3 is upsampled by nearest neighbours), its
 * gradient is the sum of the seed per channel, the inference path agrees bit for bit;
 * cfg.zero_last starts l4 and ds2 at 0 and ds3 (weight and bias) at torch's default. */
static void test_ds3_bias_and_authors_init(void **state) {
    hg_unet_config cfg = HG_UNET_PAPER;
    cfg.base = 2;
    cfg.ds3_bias = true;
    cfg.zero_last = true;
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_rng r;
    hg_rng_seed(&r, 9);
    hg_unet m;
    OK_INT(hg_unet_init(&m, p, "unet.", cfg, &r));
    assert_int_equal(p->n, HG_UNET_N_WEIGHTS + 1);
    assert_string_equal(p->items[HG_UNET_N_WEIGHTS].name, "unet.ds3_1x1_conv3d.bias");
    assert_int_equal(hg_params_count(p), hg_unet_param_count(cfg));
    hg_unet_config nob = cfg;
    nob.ds3_bias = false;
    assert_int_equal(hg_unet_param_count(cfg), hg_unet_param_count(nob) + 3);
    for (int64_t k = 0; k < m.w[HG_UNET_L4]->numel; k++) assert_true(hg_tensor_get(m.w[HG_UNET_L4], k) == 0);
    for (int64_t k = 0; k < m.w[HG_UNET_DS2]->numel; k++) assert_true(hg_tensor_get(m.w[HG_UNET_DS2], k) == 0);
    double bound = 1 / sqrt(8.0), mx = 0; /* fan_in 4B = 8 */
    for (int64_t k = 0; k < m.w[HG_UNET_DS3]->numel; k++) mx = fmax(mx, fabs(hg_tensor_get(m.w[HG_UNET_DS3], k)));
    assert_true(mx > 0.05 && mx <= bound);
    for (int k = 0; k < 3; k++) assert_true(fabs(hg_tensor_get(m.ds3_bias, k)) <= bound && hg_tensor_get(m.ds3_bias, k) != 0);
    hg_unet b;
    OK_INT(hg_unet_bind(&b, p, "unet.", cfg));
    assert_ptr_equal(b.ds3_bias, m.ds3_bias);
    hg_params_free(p);

    /* the fixture's weights with and without a bias */
    fixture_model f = load_fixture_model();
    cfg.zero_last = false;
    p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    OK_INT(hg_unet_init(&m, p, NULL, cfg, NULL));
    hg_checkpoint ck = {.params = p, .legacy_name = hg_unet_legacy_name};
    OK_INT(hg_checkpoint_load(FIXTURES "unet_b2.safetensors", &ck, HG_CKPT_ALLOW_MISSING, NULL));
    const double bias[3] = {0.125, -0.25, 0.5};
    for (int k = 0; k < 3; k++) hg_tensor_set(m.ds3_bias, k, bias[k]);
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0)), *inf = OK_PTR(hg_ctx_new(0, 0));
    c->training = false;
    hg_tensor *x = load_npy(c->step, FIXTURES "unet_x.npy", HG_F32);
    hg_unet_out o0, o1, oi;
    OK_INT(hg_unet_forward(c, &f.m, x, NULL, &o0));
    OK_INT(hg_unet_forward(c, &m, x, NULL, &o1));
    int64_t per = o1.field->numel / 3;
    for (int64_t k = 0; k < o1.field->numel; k++) {
        double d = hg_tensor_get(o1.field, k) - hg_tensor_get(o0.field, k) - bias[k / per];
        if (fabs(d) > 1e-5) fail_msg("field element %lld: bias shift off by %g", (long long)k, d);
    }
    hg_tensor *G = seed_like(c->step, o1.field);
    OK_INT(hg_backward_with(c, o1.field, G));
    for (int ch = 0; ch < 3; ch++) {
        double want = 0;
        for (int64_t k = 0; k < per; k++) want += hg_tensor_get(G, ch * per + k);
        assert_near(hg_tensor_get(m.ds3_bias->grad, ch), want, 1e-3 * fabs(want) + 1e-3);
    }
    OK_INT(hg_unet_infer(inf, &m, OK_PTR(hg_tensor_copy(inf->step, x)), false, &oi));
    assert_memory_equal(oi.field->data, o1.field->data, (size_t)o1.field->numel * 4);
    hg_ctx_free(c);
    hg_ctx_free(inf);
    hg_params_free(p);
    hg_params_free(f.p);
}

static void test_dropout_training_mode(void **state) {
    fixture_model f = load_fixture_model();
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *x = load_npy(c->step, FIXTURES "unet_x.npy", HG_F32);
    hg_rng r;
    hg_unet_out e, a, b, d;
    c->training = false;
    OK_INT(hg_unet_forward(c, &f.m, x, NULL, &e));
    c->training = true;
    assert_int_equal(hg_unet_forward(c, &f.m, x, NULL, &a), -1);
    assert_non_null(strstr(hg_error(), "rng"));
    hg_rng_seed(&r, 5);
    OK_INT(hg_unet_forward(c, &f.m, x, &r, &a));
    hg_rng_seed(&r, 5);
    OK_INT(hg_unet_forward(c, &f.m, x, &r, &b));
    hg_rng_seed(&r, 6);
    OK_INT(hg_unet_forward(c, &f.m, x, &r, &d));
    assert_memory_equal(a.field->data, b.field->data, (size_t)a.field->numel * 4); /* same seed, same masks */
    double diff_seed = 0, diff_eval = 0;
    for (int64_t i = 0; i < a.field->numel; i++) {
        diff_seed = fmax(diff_seed, fabs(hg_tensor_get(a.field, i) - hg_tensor_get(d.field, i)));
        diff_eval = fmax(diff_eval, fabs(hg_tensor_get(a.field, i) - hg_tensor_get(e.field, i)));
    }
    assert_true(diff_seed > 1e-3);
    assert_true(diff_eval > 1e-3);
    hg_ctx_free(c);
    hg_params_free(f.p);
}

/* float64 gradcheck of the whole network (B = 1) with respect to the input and every weight,
 * in training mode: dropout masks fixed by reseeding the generator for every evaluation. */
typedef struct gc_user {
    hg_unet_config cfg;
    bool training;
} gc_user;

static hg_tensor *f_unet(hg_ctx *c, hg_tensor *const *in, void *user) {
    const gc_user *u = user;
    hg_unet m = {.cfg = u->cfg};
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) m.w[i] = in[i + 1];
    c->training = u->training;
    hg_rng r;
    hg_rng_seed(&r, 42);
    hg_unet_out o;
    return hg_unet_forward(c, &m, in[0], &r, &o) ? NULL : o.field;
}

/* S = 16 puts the bottom level on one voxel, where InstanceNorm outputs 0 whatever its input,
 * so c5/n5/l0u/l0 get no gradient there; S = 32 checks those (and the input) on their own,
 * since each float64 evaluation at 32^3 costs ~8x more. */
static void gradcheck_unet(int64_t S, bool training, int64_t max_coords, uint32_t constant_mask) {
    hg_unet_config cfg = HG_UNET_PAPER;
    cfg.base = 1;
    hg_params *p = OK_PTR(hg_params_new(HG_F64, 1 << 20));
    hg_rng r;
    hg_rng_seed(&r, 3);
    hg_unet m;
    OK_INT(hg_unet_init(&m, p, NULL, cfg, &r));
    for (int i = HG_UNET_L4; i <= HG_UNET_DS3; i++) hg_tensor_uniform(m.w[i], &r, -0.5, 0.5);
    hg_arena *a = OK_PTR(hg_arena_new("gc", (size_t)1 << 30));
    hg_tensor *in[HG_UNET_N_WEIGHTS + 1];
    in[0] = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 1, S, S, S), 0, 1);
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) in[i + 1] = m.w[i];
    gc_user u = {cfg, training};
    /* eps 1e-6: at 1e-4 too many LeakyReLU kinks lie within reach (the numeric slope drifts
     * linearly with eps); atol covers the ~1e-10 rounding noise of L over 10^5 outputs. */
    hg_gc_opts o = {.eps = 1e-6, .atol = 3e-4, .rtol = 1e-5, .kink = 1e-3, .max_coords = max_coords,
                    .seed = 9, .constant_mask = constant_mask};
    hg_gc_result res;
    if (hg_gradcheck(f_unet, HG_UNET_N_WEIGHTS + 1, in, &u, &o, &res) != 0) fail_msg("gradcheck: %s", hg_error());
    if (res.checked < 5) fail_msg("gradcheck checked only %lld coordinates (%lld skipped as kinks)", (long long)res.checked, (long long)res.skipped);
    if (getenv("HG_VERBOSE")) print_message("checked %lld, skipped %lld, max error %.3g\n", (long long)res.checked, (long long)res.skipped, res.max_abs_err);
    hg_arena_free(a);
    hg_params_free(p);
}

/* input bit 0, weight i at bit i + 1 */
#define GC_BIT(w) (1u << ((w) + 1))
static void test_gradcheck_float64_dropout(void **state) { gradcheck_unet(16, true, 2, 0); }
static void test_gradcheck_float64_bottom_levels(void **state) {
    uint32_t checked = 1u | GC_BIT(HG_UNET_C5) | GC_BIT(HG_UNET_N5) | GC_BIT(HG_UNET_L0U) | GC_BIT(HG_UNET_L0);
    gradcheck_unet(32, false, 2, ~checked);
}

static void test_bad_input(void **state) {
    fixture_model f = load_fixture_model();
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    c->training = false;
    hg_unet_out o;
    hg_tensor *x = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 1, 16, 20, 16)));
    assert_int_equal(hg_unet_forward(c, &f.m, x, NULL, &o), -1);
    assert_non_null(strstr(hg_error(), "multiples of 16"));
    x = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(1, 2, 16, 16, 16)));
    assert_int_equal(hg_unet_infer(c, &f.m, x, false, &o), -1);
    assert_non_null(strstr(hg_error(), "expected (N, 1, D, H, W)"));
    assert_true(c->grad_enabled); /* flags restored on failure too */
    x = OK_PTR(hg_tensor_zeros(c->step, HG_F64, HG_SHAPE(1, 1, 16, 16, 16)));
    assert_int_equal(hg_unet_forward(c, &f.m, x, NULL, &o), -1);
    assert_non_null(strstr(hg_error(), "input is float64, weights are float32"));
    assert_int_equal(hg_unet_forward(c, &f.m, NULL, NULL, &o), -1);
    hg_unet_config bad = HG_UNET_PAPER;
    bad.base = 0;
    hg_unet m;
    assert_int_equal(hg_unet_init(&m, f.p, "x.", bad, NULL), -1);
    assert_non_null(strstr(hg_error(), "base width 0"));
    /* A batch of two runs each sample on its own (instance norm per sample). */
    hg_tensor *one = load_npy(c->step, FIXTURES "unet_x.npy", HG_F32);
    hg_tensor *two = OK_PTR(hg_tensor_new(c->step, HG_F32, HG_SHAPE(2, 1, 32, 32, 32)));
    memcpy(two->data, one->data, (size_t)one->numel * 4);
    for (int64_t i = 0; i < one->numel; i++) ((float *)two->data)[one->numel + i] = 1 - ((float *)one->data)[i];
    OK_INT(hg_unet_infer(c, &f.m, two, false, &o));
    expect_close("batch sample 0", OK_PTR(hg_slice(c, o.field, 0, 0, 1)),
                 load_npy(c->step, FIXTURES "unet_out.npy", HG_F32), 1e-4);
    hg_ctx_free(c);
    hg_params_free(f.p);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_param_names_count_and_init),
        cmocka_unit_test(test_torch_parity_float64),
        cmocka_unit_test(test_torch_parity_float32),
        cmocka_unit_test(test_inference_path),
        cmocka_unit_test(test_ds3_bias_and_authors_init),
        cmocka_unit_test(test_dropout_training_mode),
        cmocka_unit_test(test_gradcheck_float64_dropout),
        cmocka_unit_test(test_gradcheck_float64_bottom_levels),
        cmocka_unit_test(test_bad_input),
    };
    if (getenv("HG_TEST_FILTER")) cmocka_set_test_filter(getenv("HG_TEST_FILTER"));
    return cmocka_run_group_tests_name("nn_unet", tests, NULL, NULL);
}
