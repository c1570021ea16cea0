/* nn/graph_conv.c: the CSR graph and PyTorch3D's GraphConv. Float64 gradchecks for all five
 * inputs (with and without biases), a direct edge-list evaluation, the PyTorch fixture
 * (written with index_add as PyTorch3D's gather_scatter), error cases. */
#include "testutil.h"
#include "nn/nn.h"

#define FIX "tests/fixtures/nn_layers/"

static hg_tensor *fixture(hg_arena *a, const char *name) {
    char path[256];
    snprintf(path, sizeof path, FIX "%s.npy", name);
    return load_npy(a, path, HG_F32);
}

static void test_graph_from_edges_csr(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    /* 0-1, 1-2, 1-2 again, 3-3 (self-loop), node 4 isolated */
    const int64_t edges[] = {0, 1, 1, 2, 2, 1, 3, 3};
    hg_graph *g = OK_PTR(hg_graph_from_edges(a, 5, edges, 4));
    assert_int_equal(g->n_nodes, 5);
    assert_int_equal(g->n_edges, 4);
    const int64_t row_ptr[6] = {0, 1, 4, 6, 8, 8};
    for (int i = 0; i < 6; i++) assert_int_equal(g->row_ptr[i], row_ptr[i]);
    const int64_t col[8] = {1, 0, 2, 2, 1, 1, 3, 3};
    for (int i = 0; i < 8; i++) assert_int_equal(g->col[i], col[i]);
    hg_graph *empty = OK_PTR(hg_graph_from_edges(a, 3, NULL, 0));
    assert_int_equal(empty->row_ptr[3], 0);
    hg_arena_free(a);
}

static void test_graph_from_edges_errors(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    const int64_t bad[] = {0, 1, 1, 5};
    assert_null(hg_graph_from_edges(a, 5, bad, 2));
    assert_non_null(strstr(hg_error(), "edge 1 has node 5"));
    const int64_t neg[] = {-1, 0};
    assert_null(hg_graph_from_edges(a, 5, neg, 1));
    assert_non_null(strstr(hg_error(), "outside [0, 5)"));
    assert_null(hg_graph_from_edges(a, -1, NULL, 0));
    assert_null(hg_graph_from_edges(a, 3, NULL, 2));
    hg_arena_free(a);
}

typedef struct gc_case { const hg_graph *g; bool b0, b1; } gc_case;

static hg_tensor *f_graph_conv(hg_ctx *c, hg_tensor *const *in, void *user) {
    const gc_case *k = user;
    int i = 1;
    hg_tensor *w0 = in[i++];
    hg_tensor *b0 = k->b0 ? in[i++] : NULL;
    hg_tensor *w1 = in[i++];
    hg_tensor *b1 = k->b1 ? in[i++] : NULL;
    return hg_graph_conv(c, k->g, in[0], w0, b0, w1, b1);
}

static hg_graph *random_graph(hg_arena *a, hg_rng *r, int64_t V, int64_t E) {
    int64_t *e = hg_arena_alloc(a, sizeof(int64_t) * (size_t)(2 * E));
    for (int64_t k = 0; k < 2 * E; k++) e[k] = (int64_t)hg_rng_below(r, (uint64_t)V);
    e[2] = e[0]; e[3] = e[1]; /* a repeated edge */
    e[4] = e[5];              /* a self-loop */
    return hg_graph_from_edges(a, V, e, E);
}

static void test_graph_conv_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 51);
    hg_graph *g = OK_PTR(random_graph(a, &r, 9, 14));
    hg_tensor *x = rand_tensor(a, &r, HG_F64, HG_SHAPE(9, 4), -1, 1);
    hg_tensor *w0 = rand_tensor(a, &r, HG_F64, HG_SHAPE(3, 4), -1, 1);
    hg_tensor *b0 = rand_tensor(a, &r, HG_F64, HG_SHAPE(3), -1, 1);
    hg_tensor *w1 = rand_tensor(a, &r, HG_F64, HG_SHAPE(3, 4), -1, 1);
    hg_tensor *b1 = rand_tensor(a, &r, HG_F64, HG_SHAPE(3), -1, 1);
    gc_case cases[3] = {{g, true, true}, {g, false, false}, {g, false, true}};
    for (int k = 0; k < 3; k++) {
        hg_tensor *in[5];
        int n = 0;
        in[n++] = x; in[n++] = w0;
        if (cases[k].b0) in[n++] = b0;
        in[n++] = w1;
        if (cases[k].b1) in[n++] = b1;
        GRADCHECK(f_graph_conv, n, in, &cases[k], NULL);
    }
    hg_arena_free(a);
}

/* Against the definition evaluated edge by edge: out_i = W0 x_i + b0 + sum over edges (u,v)
 * of [i == u] (W1 x_v + b1) + [i == v] (W1 x_u + b1). */
static void test_graph_conv_definition(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_rng r; hg_rng_seed(&r, 52);
    const int64_t V = 30, E = 60, Fin = 7, Fout = 5;
    int64_t e[2 * 60];
    for (int64_t k = 0; k < 2 * E; k++) e[k] = (int64_t)hg_rng_below(&r, V);
    hg_graph *g = OK_PTR(hg_graph_from_edges(c->step, V, e, E));
    hg_tensor *x = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(V, Fin), -1, 1);
    hg_tensor *w0 = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(Fout, Fin), -1, 1);
    hg_tensor *w1 = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(Fout, Fin), -1, 1);
    hg_tensor *b0 = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(Fout), -1, 1);
    hg_tensor *b1 = rand_tensor(c->step, &r, HG_F64, HG_SHAPE(Fout), -1, 1);
    hg_tensor *out = OK_PTR(hg_graph_conv(c, g, x, w0, b0, w1, b1));
    double ref[30 * 5];
    const double *X = x->data, *W0 = w0->data, *W1 = w1->data, *B0 = b0->data, *B1 = b1->data;
    for (int64_t i = 0; i < V; i++)
        for (int64_t f = 0; f < Fout; f++) {
            double s = B0[f];
            for (int64_t k = 0; k < Fin; k++) s += W0[f * Fin + k] * X[i * Fin + k];
            ref[i * Fout + f] = s;
        }
    for (int64_t k = 0; k < E; k++) {
        int64_t u = e[2 * k], v = e[2 * k + 1];
        for (int64_t f = 0; f < Fout; f++) {
            double yu = B1[f], yv = B1[f];
            for (int64_t q = 0; q < Fin; q++) { yu += W1[f * Fin + q] * X[u * Fin + q]; yv += W1[f * Fin + q] * X[v * Fin + q]; }
            ref[u * Fout + f] += yv;
            ref[v * Fout + f] += yu;
        }
    }
    hg_tensor *rt = hg_tensor_from(c->step, HG_F64, HG_SHAPE(V, Fout), ref);
    assert_close(out, rt, 1e-12, 1e-12);
    hg_ctx_free(c);
}

static void test_graph_conv_pytorch(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_arena *a = c->step;
    hg_tensor *et = load_npy(a, FIX "gc_edges.npy", HG_F64);
    const int64_t E = et->shape[0];
    int64_t *edges = hg_arena_alloc(a, sizeof(int64_t) * (size_t)(2 * E));
    for (int64_t k = 0; k < 2 * E; k++) edges[k] = (int64_t)hg_tensor_get(et, k);
    hg_tensor *x = fixture(a, "gc_x"), *w0 = fixture(a, "gc_w0"), *b0 = fixture(a, "gc_b0");
    hg_tensor *w1 = fixture(a, "gc_w1"), *b1 = fixture(a, "gc_b1");
    hg_graph *g = OK_PTR(hg_graph_from_edges(a, x->shape[0], edges, E));
    hg_tensor *ins[5] = {x, w0, b0, w1, b1};
    for (int k = 0; k < 5; k++) OK_INT(hg_tensor_requires_grad(a, ins[k]));
    hg_tensor *y = OK_PTR(hg_graph_conv(c, g, x, w0, b0, w1, b1));
    assert_close(y, fixture(a, "gc_y"), 1e-4, 1e-5);
    OK_INT(hg_backward_with(c, y, fixture(a, "gc_gy")));
    assert_close(x->grad, fixture(a, "gc_gx"), 1e-4, 1e-5);
    assert_close(w0->grad, fixture(a, "gc_gw0"), 1e-4, 1e-5);
    assert_close(b0->grad, fixture(a, "gc_gb0"), 1e-4, 1e-5);
    assert_close(w1->grad, fixture(a, "gc_gw1"), 1e-4, 1e-5);
    assert_close(b1->grad, fixture(a, "gc_gb1"), 1e-4, 1e-5);
    hg_ctx_free(c);
}

static void test_graph_conv_errors(void **state) {
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    const int64_t e[] = {0, 1, 1, 2};
    hg_graph *g = OK_PTR(hg_graph_from_edges(c->step, 3, e, 2));
    hg_tensor *x = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(3, 4)));
    hg_tensor *x4 = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(4, 4)));
    hg_tensor *w = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 4)));
    hg_tensor *wbad = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(2, 3)));
    hg_tensor *w64 = OK_PTR(hg_tensor_zeros(c->step, HG_F64, HG_SHAPE(2, 4)));
    hg_tensor *bbad = OK_PTR(hg_tensor_zeros(c->step, HG_F32, HG_SHAPE(3)));
    assert_null(hg_graph_conv(c, g, x4, w, NULL, w, NULL));
    assert_non_null(strstr(hg_error(), "V = 3 nodes"));
    assert_null(hg_graph_conv(c, g, x, w, NULL, wbad, NULL));
    assert_non_null(strstr(hg_error(), "w1 must be (2, 4)"));
    assert_null(hg_graph_conv(c, g, x, w, NULL, w64, NULL));
    assert_non_null(strstr(hg_error(), "w1 is float64"));
    assert_null(hg_graph_conv(c, g, x, w, bbad, w, NULL));
    assert_non_null(strstr(hg_error(), "b0 must be (2)"));
    assert_null(hg_graph_conv(c, NULL, x, w, NULL, w, NULL));
    assert_non_null(strstr(hg_error(), "graph is NULL"));
    assert_null(hg_graph_conv(c, g, NULL, w, NULL, w, NULL));
    hg_ctx_free(c);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_graph_from_edges_csr),
        cmocka_unit_test(test_graph_from_edges_errors),
        cmocka_unit_test(test_graph_conv_gradcheck),
        cmocka_unit_test(test_graph_conv_definition),
        cmocka_unit_test(test_graph_conv_pytorch),
        cmocka_unit_test(test_graph_conv_errors),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
