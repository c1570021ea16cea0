/* The GCN head: parameter names/count/init, parity with a torch GraphConv stack (fixture
 * tests/fixtures/nn_unet.py, gcn.safetensors), a float64 gradcheck through sampling and graph
 * convs, the head on a real U-Net pass, bad input. */
#include "testutil.h"
#include "nn/checkpoint.h"
#include "nn/gcn.h"
#include "nn/module.h"
#include "tensor/optim.h"
#include "tensor/op.h"

#define FIXTURE "tests/fixtures/nn_unet/gcn.safetensors"

static void test_param_names_count_and_init(void **state) {
    hg_gcn_config cfg = HG_GCN_PAPER(16);
    assert_int_equal(cfg.in_features, 227);
    assert_int_equal(hg_gcn_param_count(cfg), 125190);
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_rng r;
    hg_rng_seed(&r, 1);
    hg_gcn g;
    OK_INT(hg_gcn_init(&g, p, "gcn.", cfg, &r));
    assert_int_equal(g.n_layers, 4);
    assert_int_equal(hg_params_count(p), 125190);
    assert_int_equal(p->n, 16);
    assert_string_equal(p->items[0].name, "gcn.0.w0.weight");
    assert_string_equal(p->items[1].name, "gcn.0.w0.bias");
    assert_string_equal(p->items[3].name, "gcn.0.w1.bias");
    assert_string_equal(p->items[14].name, "gcn.3.w1.weight");
    char s[96];
    assert_string_equal(hg_tensor_shape_str(g.w0[0], s, sizeof s), "(128, 227)");
    assert_string_equal(hg_tensor_shape_str(g.w1[3], s, sizeof s), "(3, 128)");
    /* weights normal(0, 0.01), biases 0 */
    double sq = 0;
    int64_t n = 0;
    for (int l = 0; l < 4; l++) {
        for (int64_t i = 0; i < g.w0[l]->numel; i++, n++) sq += pow(hg_tensor_get(g.w0[l], i), 2) + pow(hg_tensor_get(g.w1[l], i), 2);
        for (int64_t i = 0; i < g.b0[l]->numel; i++) assert_true(hg_tensor_get(g.b0[l], i) == 0 && hg_tensor_get(g.b1[l], i) == 0);
    }
    assert_near(sqrt(sq / (2.0 * (double)n)), 0.01, 2e-4);
    assert_int_equal(hg_params_count_prefix(p, "gcn.3."), 2 * (3 * 128 + 3));
    hg_params_free(p);
}

typedef struct gcn_fixture {
    hg_st_file *f;
    hg_params *p;
    hg_gcn g;
    hg_graph *graph;
    hg_tensor *pos, *vols[3];
} gcn_fixture;

static hg_tensor *fixture_tensor(hg_ctx *c, const hg_st_file *f, const char *name, hg_dtype dt) {
    const hg_st_tensor *t = hg_st_find(f, name);
    if (!t) fail_msg("fixture %s lacks %s", FIXTURE, name);
    hg_tensor *x = OK_PTR(hg_tensor_new(c->step, dt, t->ndim, t->shape));
    OK_INT(hg_st_copy_to(f, t, x->data, dt == HG_F64 ? HG_ST_F64 : HG_ST_F32));
    return x;
}

static gcn_fixture load_fixture(hg_ctx *c, hg_dtype dt) {
    gcn_fixture x;
    x.f = OK_PTR(hg_st_read(FIXTURE));
    hg_gcn_config cfg = HG_GCN_PAPER(1);
    cfg.hidden = 8;
    assert_string_equal(hg_st_meta_get(x.f, "in_features"), "17");
    x.p = OK_PTR(hg_params_new(dt, 1 << 16));
    OK_INT(hg_gcn_init(&x.g, x.p, "gcn.", cfg, NULL));
    hg_checkpoint ck = {.params = x.p};
    /* The file holds the inputs and expected results too: those are "unexpected" here. */
    OK_INT(hg_checkpoint_load(FIXTURE, &ck, HG_CKPT_ALLOW_UNEXPECTED | HG_CKPT_CAST, NULL));
    const hg_st_tensor *e = OK_PTR(hg_st_find(x.f, "edges"));
    assert_int_equal(e->dtype, HG_ST_I64);
    int64_t *edges = OK_PTR(hg_alloc(c, (size_t)(e->end - e->begin)));
    OK_INT(hg_st_copy_to(x.f, e, edges, HG_ST_I64));
    x.pos = fixture_tensor(c, x.f, "pos", dt);
    x.graph = OK_PTR(hg_graph_from_edges(c->step, x.pos->shape[0], edges, e->shape[0]));
    char nm[16];
    for (int k = 0; k < 3; k++) {
        snprintf(nm, sizeof nm, "vol%d", k);
        x.vols[k] = fixture_tensor(c, x.f, nm, dt);
    }
    return x;
}

static void parity(hg_dtype dt, double rtol) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    gcn_fixture x = load_fixture(c, dt);
    OK_INT(hg_tensor_requires_grad(c->step, x.pos));
    for (int k = 0; k < 3; k++) OK_INT(hg_tensor_requires_grad(c->step, x.vols[k]));
    hg_unet_out u = {.feat = {x.vols[0], x.vols[1], x.vols[2]}};
    hg_tensor *out = OK_PTR(hg_gcn_displacement(c, &x.g, x.graph, x.pos, &u));
    hg_tensor *want = fixture_tensor(c, x.f, "out", dt);
    assert_close(out, want, rtol, rtol * 10);
    hg_tensor *seed = OK_PTR(hg_tensor_new(c->step, dt, out->ndim, out->shape));
    for (int64_t i = 0; i < seed->numel; i++) hg_tensor_set(seed, i, (float)sin(0.37 * (double)i + 0.1));
    hg_params_zero_grad(x.p);
    OK_INT(hg_backward_with(c, out, seed));
    char nm[64];
    for (int i = 0; i < x.p->n; i++) {
        snprintf(nm, sizeof nm, "grad.%s", x.p->items[i].name);
        assert_close_arrays(nm, x.p->items[i].value->numel, x.p->items[i].value->grad, fixture_tensor(c, x.f, nm, dt), rtol, rtol);
    }
    for (int k = 0; k < 3; k++) {
        snprintf(nm, sizeof nm, "grad.vol%d", k);
        assert_close_arrays(nm, x.vols[k]->numel, x.vols[k]->grad, fixture_tensor(c, x.f, nm, dt), rtol, rtol);
    }
    assert_close_arrays("grad.pos", x.pos->numel, x.pos->grad, fixture_tensor(c, x.f, "grad.pos", dt), rtol, rtol);
    hg_st_free(x.f);
    hg_params_free(x.p);
    hg_ctx_free(c);
}

static void test_torch_parity_float32(void **state) { parity(HG_F32, 1e-4); }
static void test_torch_parity_float64(void **state) { parity(HG_F64, 1e-5); }

/* Gradcheck of the whole head with respect to positions, the three feature volumes and all
 * 16 weights (biases non-zero so their rules are exercised). */
typedef struct gc_user {
    const hg_gcn *g;
    const hg_graph *graph;
} gc_user;

static hg_tensor *f_head(hg_ctx *c, hg_tensor *const *in, void *user) {
    const gc_user *u = user;
    hg_gcn g = *u->g;
    for (int l = 0; l < g.n_layers; l++) {
        g.w0[l] = in[4 + 4 * l];
        g.b0[l] = in[5 + 4 * l];
        g.w1[l] = in[6 + 4 * l];
        g.b1[l] = in[7 + 4 * l];
    }
    hg_unet_out o = {.feat = {in[1], in[2], in[3]}};
    return hg_gcn_displacement(c, &g, u->graph, in[0], &o);
}

static void test_gradcheck_float64(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    gcn_fixture x = load_fixture(c, HG_F64);
    hg_rng r;
    hg_rng_seed(&r, 4);
    for (int i = 0; i < x.p->n; i++) hg_tensor_uniform(x.p->items[i].value, &r, -0.5, 0.5);
    hg_tensor *in[20] = {x.pos, x.vols[0], x.vols[1], x.vols[2]};
    for (int i = 0; i < 16; i++) in[4 + i] = x.p->items[i].value;
    gc_user u = {&x.g, x.graph};
    hg_gc_opts o = {.eps = 1e-6, .atol = 1e-7, .rtol = 1e-6, .kink = 1e-4, .max_coords = 40};
    GRADCHECK(f_head, 20, in, &u, &o);
    hg_st_free(x.f);
    hg_params_free(x.p);
    hg_ctx_free(c);
}

/* The head on a real U-Net pass (B = 1, 16^3): gradients reach the image encoder. */
static void test_on_unet(void **state) {
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 1 << 20));
    hg_rng r;
    hg_rng_seed(&r, 7);
    hg_unet_config ucfg = HG_UNET_PAPER;
    ucfg.base = 1;
    hg_unet net;
    hg_gcn head;
    OK_INT(hg_unet_init(&net, p, "unet.", ucfg, &r));
    OK_INT(hg_gcn_init(&head, p, "gcn.", HG_GCN_PAPER(1), &r));
    assert_int_equal(hg_params_count_prefix(p, "unet."), hg_unet_param_count(ucfg));
    assert_int_equal(hg_params_count_prefix(p, "gcn."), hg_gcn_param_count(HG_GCN_PAPER(1)));
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_tensor *img = rand_tensor(c->step, &r, HG_F32, HG_SHAPE(1, 1, 16, 16, 16), 0, 1);
    hg_tensor *pos = rand_tensor(c->step, &r, HG_F32, HG_SHAPE(6, 3), -0.8, 0.8);
    const int64_t edges[] = {0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 0};
    hg_graph *graph = OK_PTR(hg_graph_from_edges(c->step, 6, edges, 6));
    hg_unet_out u;
    OK_INT(hg_unet_forward(c, &net, img, &r, &u));
    hg_tensor *d = OK_PTR(hg_gcn_displacement(c, &head, graph, pos, &u));
    char s[64];
    assert_string_equal(hg_tensor_shape_str(d, s, sizeof s), "(6, 3)");
    hg_params_zero_grad(p);
    OK_INT(hg_backward(c, OK_PTR(hg_sum(c, OK_PTR(hg_mul(c, d, d))))));
    double g_enc = 0;
    for (int64_t i = 0; i < net.w[HG_UNET_C1_1]->numel; i++) g_enc += fabs(hg_tensor_get(net.w[HG_UNET_C1_1]->grad, i));
    assert_true(g_enc > 0);
    /* Train the head alone: freeze the U-Net by prefix; Adam leaves it untouched. */
    assert_int_equal(hg_params_freeze(p, "unet.", true), HG_UNET_N_WEIGHTS);
    hg_adam *opt = OK_PTR(hg_adam_new(p, 1e-2));
    float enc0 = ((float *)net.w[HG_UNET_C1_1]->data)[0], head0 = ((float *)head.w0[0]->data)[0];
    OK_INT(hg_adam_step(opt));
    assert_true(((float *)net.w[HG_UNET_C1_1]->data)[0] == enc0);
    assert_true(((float *)head.w0[0]->data)[0] != head0);
    hg_adam_free(opt);
    /* Inference with the taps gives the same displacement. */
    hg_ctx *ci = OK_PTR(hg_ctx_new(0, 0));
    c->training = ci->training = false;
    OK_INT(hg_unet_forward(c, &net, img, NULL, &u));
    d = OK_PTR(hg_gcn_displacement(c, &head, graph, pos, &u));
    hg_tensor *img2 = OK_PTR(hg_tensor_copy(ci->step, img)), *pos2 = OK_PTR(hg_tensor_copy(ci->step, pos));
    hg_unet_out v;
    OK_INT(hg_unet_infer(ci, &net, img2, true, &v));
    bool was = hg_set_grad_enabled(ci, false);
    hg_tensor *d2 = OK_PTR(hg_gcn_displacement(ci, &head, graph, pos2, &v));
    hg_set_grad_enabled(ci, was);
    assert_close(d2, d, 1e-6, 1e-9);
    /* Without taps the head says what is missing. */
    OK_INT(hg_unet_infer(ci, &net, img2, false, &v));
    assert_null(hg_gcn_displacement(ci, &head, graph, pos2, &v));
    assert_non_null(strstr(hg_error(), "want_feat"));
    hg_ctx_free(ci);
    hg_ctx_free(c);
    hg_params_free(p);
}

static void test_bad_input(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    gcn_fixture x = load_fixture(c, HG_F32);
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(12, 16)));
    assert_null(hg_gcn_forward(c, &x.g, x.graph, bad));
    assert_non_null(strstr(hg_error(), "expected (12, 17)"));
    hg_tensor *pos2 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(12, 2)));
    assert_null(hg_gcn_node_inputs(c, &x.g.cfg, pos2, 3, x.vols));
    assert_non_null(strstr(hg_error(), "expected (V, 3)"));
    hg_tensor *two = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 2, 4, 4, 4)));
    hg_tensor *vols[3] = {two, x.vols[1], x.vols[2]};
    assert_null(hg_gcn_node_inputs(c, &x.g.cfg, x.pos, 3, vols));
    assert_non_null(strstr(hg_error(), "batch 1"));
    hg_gcn_config cfg = HG_GCN_PAPER(16);
    cfg.n_hidden = HG_GCN_MAX_LAYERS;
    hg_gcn g;
    assert_int_equal(hg_gcn_init(&g, x.p, "other.", cfg, NULL), -1);
    assert_non_null(strstr(hg_error(), "hidden layers"));
    hg_st_free(x.f);
    hg_params_free(x.p);
    hg_ctx_free(c);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_param_names_count_and_init),
        cmocka_unit_test(test_torch_parity_float32),
        cmocka_unit_test(test_torch_parity_float64),
        cmocka_unit_test(test_gradcheck_float64),
        cmocka_unit_test(test_on_unet),
        cmocka_unit_test(test_bad_input),
    };
    if (getenv("HG_TEST_FILTER")) cmocka_set_test_filter(getenv("HG_TEST_FILTER"));
    return cmocka_run_group_tests_name("nn_gcn", tests, NULL, NULL);
}
