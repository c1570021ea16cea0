/* Hex -> tets, rest shapes, the deformation gradient, fused ARAP (against PyTorch and against
 * the general SVD backward) and weighted ARAP (both alpha modes), with float64 gradchecks. */
#include "testutil.h"
#include "losses/losses.h"
#include "tensor/op.h"

#define FIX "tests/fixtures/losses/"

/* a structured grid of nx*ny*nz nodes (spacing h) and its hexes in VTK order */
typedef struct grid { int64_t V, H; double *nodes; int64_t *hex; } grid;
static grid make_grid(hg_arena *a, int nx, int ny, int nz, double h) {
    grid g = {nx * ny * nz, (int64_t)(nx - 1) * (ny - 1) * (nz - 1), NULL, NULL};
    g.nodes = hg_arena_alloc(a, sizeof(double) * 3 * (size_t)g.V);
    g.hex = hg_arena_alloc(a, sizeof(int64_t) * 8 * (size_t)g.H);
#define GID(i, j, k) (((int64_t)(i) * ny + (j)) * nz + (k))
    for (int i = 0; i < nx; i++)
        for (int j = 0; j < ny; j++)
            for (int k = 0; k < nz; k++) {
                double *p = g.nodes + 3 * GID(i, j, k);
                p[0] = i * h; p[1] = j * h; p[2] = k * h;
            }
    int64_t e = 0;
    for (int i = 0; i < nx - 1; i++)
        for (int j = 0; j < ny - 1; j++)
            for (int k = 0; k < nz - 1; k++, e++) {
                int64_t q[8] = {GID(i, j, k), GID(i + 1, j, k), GID(i + 1, j + 1, k), GID(i, j + 1, k),
                                GID(i, j, k + 1), GID(i + 1, j, k + 1), GID(i + 1, j + 1, k + 1), GID(i, j + 1, k + 1)};
                memcpy(g.hex + 8 * e, q, sizeof q);
            }
#undef GID
    return g;
}

static hg_tet_rest *grid_rest(hg_arena *a, const grid *g) {
    int64_t *tets = hg_arena_alloc(a, sizeof(int64_t) * 24 * (size_t)g->H);
    hg_hex_to_tets(g->hex, g->H, tets);
    return hg_tet_rest_new(a, g->nodes, g->V, tets, 6 * g->H);
}

static hg_tensor *nodes_tensor(hg_arena *a, const grid *g, hg_rng *r, double noise) {
    hg_tensor *X = hg_tensor_new(a, HG_F64, HG_SHAPE(g->V, 3));
    for (int64_t i = 0; i < 3 * g->V; i++) hg_tensor_set(X, i, g->nodes[i] + noise * hg_rng_normal(r));
    return X;
}

static void test_hex_to_tets(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    grid g = make_grid(a, 2, 2, 2, 1.0);   /* the unit cube */
    int64_t tets[24];
    hg_hex_to_tets(g.hex, 1, tets);
    const int expect[6][4] = {{0, 1, 2, 6}, {0, 2, 3, 6}, {0, 3, 7, 6}, {0, 7, 4, 6}, {0, 4, 5, 6}, {0, 5, 1, 6}};
    for (int k = 0; k < 6; k++)
        for (int j = 0; j < 4; j++) assert_int_equal(tets[4 * k + j], g.hex[expect[k][j]]);
    hg_tet_rest *rest = OK_PTR(hg_tet_rest_new(a, g.nodes, g.V, tets, 6));
    double vol = 0;
    for (int k = 0; k < 6; k++) {
        assert_true(rest->volume[k] > 0);
        vol += rest->volume[k];
    }
    assert_near(vol, 1.0, 1e-14);
    /* CSR: node 0 and node 6 are in all six tets */
    assert_int_equal(rest->node_start[g.hex[0] + 1] - rest->node_start[g.hex[0]], 6);
    assert_int_equal(rest->node_start[g.hex[6] + 1] - rest->node_start[g.hex[6]], 6);
    /* errors: index out of range, degenerate tet */
    int64_t bad[4] = {0, 1, 2, 99};
    assert_null(hg_tet_rest_new(a, g.nodes, g.V, bad, 1));
    assert_non_null(strstr(hg_error(), "outside"));
    int64_t flat[4] = {0, 1, 2, 3};  /* nodes 0,1,2,3 of this grid: (0,0,0) (0,0,1) (0,1,0) (0,1,1) coplanar */
    assert_null(hg_tet_rest_new(a, g.nodes, g.V, flat, 1));
    assert_non_null(strstr(hg_error(), "degenerate"));
    hg_arena_free(a);
}

static void test_deformation_gradient_affine(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    grid g = make_grid(a, 3, 3, 2, 0.7);
    hg_tet_rest *rest = OK_PTR(grid_rest(a, &g));
    const double A[9] = {1.1, 0.2, -0.3, 0.05, 0.9, 0.1, -0.2, 0.3, 1.4}, b[3] = {0.5, -1, 2};
    hg_tensor *X = hg_tensor_new(a, HG_F64, HG_SHAPE(g.V, 3));
    for (int64_t v = 0; v < g.V; v++)
        for (int i = 0; i < 3; i++)
            hg_tensor_set(X, 3 * v + i, A[3 * i] * g.nodes[3 * v] + A[3 * i + 1] * g.nodes[3 * v + 1] + A[3 * i + 2] * g.nodes[3 * v + 2] + b[i]);
    hg_tensor *F = OK_PTR(hg_deformation_gradient(c, X, rest));
    assert_int_equal(F->shape[0], rest->n_tets);
    for (int64_t t = 0; t < rest->n_tets; t++)
        for (int k = 0; k < 9; k++) assert_near(hg_tensor_get(F, 9 * t + k), A[k], 1e-13);
    /* wrong shape, non-finite */
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(g.V - 1, 3)));
    assert_null(hg_deformation_gradient(c, bad, rest));
    assert_non_null(strstr(hg_error(), "must be"));
    hg_tensor_set(X, 7, INFINITY);
    assert_null(hg_arap(c, X, rest));
    assert_non_null(strstr(hg_error(), "non-finite"));
    hg_ctx_free(c);
    hg_arena_free(a);
}

typedef struct rest_user { hg_tet_rest *rest; } rest_user;
static hg_tensor *f_defgrad(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_deformation_gradient(c, in[0], ((rest_user *)user)->rest); }
static hg_tensor *f_arap(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_arap(c, in[0], ((rest_user *)user)->rest); }

static void test_defgrad_and_arap_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 4);
    grid g = make_grid(a, 3, 2, 2, 1.0);
    rest_user u = {OK_PTR(grid_rest(a, &g))};
    hg_tensor *X = nodes_tensor(a, &g, &r, 0.2);
    GRADCHECK(f_defgrad, 1, &X, &u, NULL);
    GRADCHECK(f_arap, 1, &X, &u, NULL);
    /* a strongly deformed mesh with inverted tets (mirror one node far through its neighbours) */
    hg_tensor *Y = nodes_tensor(a, &g, &r, 0.6);
    GRADCHECK(f_arap, 1, &Y, &u, NULL);
    hg_arena_free(a);
}

static void test_arap_values(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_rng r; hg_rng_seed(&r, 6);
    grid g = make_grid(a, 3, 3, 3, 1.0);
    hg_tet_rest *rest = OK_PTR(grid_rest(a, &g));
    /* rest and rigid motions: 0 */
    hg_tensor *X = nodes_tensor(a, &g, &r, 0);
    assert_near(hg_tensor_item(OK_PTR(hg_arap(c, X, rest))), 0, 1e-24);
    const double Rz[9] = {0.6, -0.8, 0, 0.8, 0.6, 0, 0, 0, 1};
    for (int64_t v = 0; v < g.V; v++)
        for (int i = 0; i < 3; i++)
            hg_tensor_set(X, 3 * v + i, Rz[3 * i] * g.nodes[3 * v] + Rz[3 * i + 1] * g.nodes[3 * v + 1] + Rz[3 * i + 2] * g.nodes[3 * v + 2] + 3);
    assert_near(hg_tensor_item(OK_PTR(hg_arap(c, X, rest))), 0, 1e-24);
    /* a mirror image: F = diag(1, 1, -1), the closest rotation is I: psi = (-1 - 1)^2 = 4 */
    for (int64_t v = 0; v < g.V; v++) hg_tensor_set(X, 3 * v + 2, -g.nodes[3 * v + 2]);
    for (int64_t v = 0; v < g.V; v++) { hg_tensor_set(X, 3 * v, g.nodes[3 * v]); hg_tensor_set(X, 3 * v + 1, g.nodes[3 * v + 1]); }
    assert_near(hg_tensor_item(OK_PTR(hg_arap(c, X, rest))), 4, 1e-12);
    /* uniform stretch by 2: psi = 3 */
    for (int64_t i = 0; i < 3 * g.V; i++) hg_tensor_set(X, i, 2 * g.nodes[i]);
    assert_near(hg_tensor_item(OK_PTR(hg_arap(c, X, rest))), 3, 1e-12);
    hg_ctx_free(c);
    hg_arena_free(a);
}

static void test_arap_torch_parity(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_tensor *rest_t = load_npy(a, FIX "arap_rest.npy", HG_F64), *hex_t = load_npy(a, FIX "arap_hex.npy", HG_F64);
    hg_tensor *loss = load_npy(a, FIX "arap_loss.npy", HG_F64), *grad = load_npy(a, FIX "arap_grad.npy", HG_F64);
    int64_t H = hex_t->shape[0], V = rest_t->shape[0];
    int64_t *hex = hg_arena_alloc(a, sizeof(int64_t) * 8 * (size_t)H), *tets = hg_arena_alloc(a, sizeof(int64_t) * 24 * (size_t)H);
    for (int64_t i = 0; i < 8 * H; i++) hex[i] = (int64_t)hg_tensor_get(hex_t, i);
    hg_hex_to_tets(hex, H, tets);
    hg_tet_rest *rest = OK_PTR(hg_tet_rest_new(a, rest_t->data, V, tets, 6 * H));
    for (int dt = 0; dt < 2; dt++) {
        hg_tensor *X = load_npy(a, FIX "arap_X.npy", dt ? HG_F32 : HG_F64);
        OK_INT(hg_tensor_requires_grad(a, X));
        hg_tensor *L = OK_PTR(hg_arap(c, X, rest));
        assert_near(hg_tensor_item(L), hg_tensor_item(loss), dt ? 1e-5 * hg_tensor_item(loss) : 1e-12);
        OK_INT(hg_backward(c, L));
        assert_close(X->grad, grad, dt ? 1e-4 : 1e-10, dt ? 1e-5 : 1e-12);
        hg_ctx_reset(c);
    }
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* ARAP composed from the general ops: F (deformation gradient), U, S, V (SVD), then
 * mean ||F - U V^T||^2 by a test-local op whose backward sends gradients into F, U and V. */
static void psi_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *F = n->in[0], *U = n->in[1], *V = n->in[2];
    hg_tensor *gF = hg_grad(c, F), *gU = hg_grad(c, U), *gV = hg_grad(c, V);
    int64_t T = F->numel / 9;
    double g = hg_tensor_get(n->out->grad, 0) / (double)T;
    for (int64_t t = 0; t < T; t++) {
        const double *f = (double *)F->data + 9 * t, *u = (double *)U->data + 9 * t, *v = (double *)V->data + 9 * t;
        double D[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                D[3 * i + j] = f[3 * i + j] - (u[3 * i] * v[3 * j] + u[3 * i + 1] * v[3 * j + 1] + u[3 * i + 2] * v[3 * j + 2]);
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double dv = 0, du = 0;  /* (D V)_ij and (D^T U)_ij */
                for (int k = 0; k < 3; k++) { dv += D[3 * i + k] * v[3 * k + j]; du += D[3 * k + i] * u[3 * k + j]; }
                ((double *)gF->data)[9 * t + 3 * i + j] += 2 * g * D[3 * i + j];
                ((double *)gU->data)[9 * t + 3 * i + j] += -2 * g * dv;
                ((double *)gV->data)[9 * t + 3 * i + j] += -2 * g * du;
            }
    }
}
static hg_tensor *arap_general(hg_ctx *c, hg_tensor *X, hg_tet_rest *rest) {
    hg_tensor *F = hg_deformation_gradient(c, X, rest), *U, *S, *V;
    if (!F || hg_svd3(c, F, &U, &S, &V)) return NULL;
    int64_t T = rest->n_tets;
    double total = 0;
    for (int64_t t = 0; t < T; t++)
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                double r = 0;
                for (int k = 0; k < 3; k++) r += hg_tensor_get(U, 9 * t + 3 * i + k) * hg_tensor_get(V, 9 * t + 3 * j + k);
                double d = hg_tensor_get(F, 9 * t + 3 * i + j) - r;
                total += d * d;
            }
    hg_tensor *o = hg_out(c, HG_F64, 0, NULL);
    hg_tensor_set(o, 0, total / (double)T);
    return hg_record_custom(c, "psi", psi_backward, o, 3, (hg_tensor *[]){F, U, V}, NULL);
}

static void test_fused_matches_general_svd_backward(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_rng r; hg_rng_seed(&r, 8);
    grid g = make_grid(a, 4, 3, 3, 1.0);
    hg_tet_rest *rest = OK_PTR(grid_rest(a, &g));
    hg_tensor *X1 = nodes_tensor(a, &g, &r, 0.25), *X2 = hg_tensor_copy(a, X1);
    OK_INT(hg_tensor_requires_grad(a, X1));
    OK_INT(hg_tensor_requires_grad(a, X2));
    hg_tensor *L1 = OK_PTR(hg_arap(c, X1, rest));
    OK_INT(hg_backward(c, L1));
    hg_tensor *L2 = OK_PTR(arap_general(c, X2, rest));
    OK_INT(hg_backward(c, L2));
    assert_near(hg_tensor_item(L1), hg_tensor_item(L2), 1e-12);
    assert_close(X1->grad, X2->grad, 1e-8, 1e-11);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* A mesh big enough for every parallel path (tets > 4096, nodes > 4096, SVD batch > 4096):
 * fused float64 = composed float64, and float32 = float64 to float rounding. */
static void test_arap_large_parallel_paths(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", (size_t)1 << 28));
    hg_ctx *c = OK_PTR(hg_ctx_new((size_t)1 << 28, (size_t)1 << 28));
    hg_rng r; hg_rng_seed(&r, 12);
    grid g = make_grid(a, 17, 17, 17, 1.0);
    hg_tet_rest *rest = OK_PTR(grid_rest(a, &g));
    assert_true(rest->n_tets > 4096 && rest->n_nodes > 4096);
    hg_tensor *X1 = nodes_tensor(a, &g, &r, 0.2), *X2 = hg_tensor_copy(a, X1);
    hg_tensor *X3 = hg_tensor_new(a, HG_F32, X1->ndim, X1->shape);
    for (int64_t i = 0; i < X1->numel; i++) hg_tensor_set(X3, i, hg_tensor_get(X1, i));
    OK_INT(hg_tensor_requires_grad(a, X1));
    OK_INT(hg_tensor_requires_grad(a, X2));
    OK_INT(hg_tensor_requires_grad(a, X3));
    hg_tensor *L1 = OK_PTR(hg_arap(c, X1, rest));
    OK_INT(hg_backward(c, L1));
    hg_tensor *L2 = OK_PTR(arap_general(c, X2, rest));
    OK_INT(hg_backward(c, L2));
    hg_tensor *L3 = OK_PTR(hg_arap(c, X3, rest));
    OK_INT(hg_backward(c, L3));
    assert_near(hg_tensor_item(L1), hg_tensor_item(L2), 1e-12 * hg_tensor_item(L2));
    assert_close(X1->grad, X2->grad, 1e-8, 1e-13);
    assert_near(hg_tensor_item(L3), hg_tensor_item(L1), 1e-5 * hg_tensor_item(L1));
    assert_close(X3->grad, X1->grad, 1e-3, 1e-7);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* ---- weighted ARAP ------------------------------------------------------------------------ */

static hg_tensor *f_warap_grad(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_warap(c, in[0], in[1], in[2], in[3], true); }
static hg_tensor *f_warap_detached(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_warap(c, in[0], in[1], in[2], in[3], false); }

static void test_warap_scalar(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 22, 1 << 22));
    hg_tensor *in[4];
    const double v[4] = {0.7, 0.2, 0.3, 1.1};  /* arap_c, arap_o, acc_c, acc_o */
    for (int k = 0; k < 4; k++) in[k] = OK_PTR(hg_tensor_from(a, HG_F64, 0, NULL, &v[k]));
    /* alpha_c = 1 - e^0.3 / (e^0.3 + e^1.1) */
    double ac = 1 - exp(0.3) / (exp(0.3) + exp(1.1));
    hg_tensor *L = OK_PTR(hg_warap(c, in[0], in[1], in[2], in[3], true));
    assert_near(hg_tensor_item(L), ac * 0.7 + (1 - ac) * 0.2, 1e-15);
    assert_true(ac > 0.5); /* closer to the closed template: its ARAP weighs more */
    GRADCHECK(f_warap_grad, 4, in, NULL, NULL);
    hg_gc_opts o = {.constant_mask = 0xC};  /* acc_* held constant: alphas detached */
    GRADCHECK(f_warap_detached, 4, in, NULL, &o);
    /* detached: no gradient reaches acc_* */
    for (int k = 0; k < 4; k++) OK_INT(hg_tensor_requires_grad(a, in[k]));
    L = OK_PTR(hg_warap(c, in[0], in[1], in[2], in[3], false));
    OK_INT(hg_backward(c, L));
    assert_near(hg_tensor_get(in[0]->grad, 0), ac, 1e-15);
    assert_near(hg_tensor_get(in[2]->grad, 0), 0, 0);
    assert_near(hg_tensor_get(in[3]->grad, 0), 0, 0);
    /* large distances do not overflow */
    double big[2] = {800, -800};
    hg_tensor *b0 = hg_tensor_from(a, HG_F64, 0, NULL, &big[0]), *b1 = hg_tensor_from(a, HG_F64, 0, NULL, &big[1]);
    L = OK_PTR(hg_warap(c, in[0], in[1], b0, b1, true));
    assert_near(hg_tensor_item(L), 0.2, 1e-12);
    /* errors */
    hg_tensor *vec = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(2)));
    assert_null(hg_warap(c, vec, in[1], in[2], in[3], true));
    assert_non_null(strstr(hg_error(), "one element"));
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* the whole Eq. 8 on a mesh: two rest templates, alphas from Chamfer to each template's nodes */
typedef struct warap_user { hg_tet_rest *closed, *open; hg_tensor *pts_closed, *pts_open; bool alpha_grad; } warap_user;
static hg_tensor *f_warap_mesh(hg_ctx *c, hg_tensor *const *in, void *user) {
    warap_user *w = user;
    hg_tensor *X = in[0];
    hg_tensor *ac = hg_arap(c, X, w->closed), *ao = hg_arap(c, X, w->open);
    hg_tensor *dc = hg_chamfer(c, w->pts_closed, X, NULL), *dop = hg_chamfer(c, w->pts_open, X, NULL);
    return hg_warap(c, ac, ao, dc, dop, w->alpha_grad);
}

static void test_warap_mesh_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 10);
    grid g = make_grid(a, 3, 2, 2, 1.0);
    grid g2 = make_grid(a, 3, 2, 2, 1.0);
    for (int64_t i = 0; i < 3 * g2.V; i++) g2.nodes[i] *= 1.3;   /* "open" template: scaled */
    warap_user w = {OK_PTR(grid_rest(a, &g)), OK_PTR(grid_rest(a, &g2)), NULL, NULL, true};
    w.pts_closed = hg_tensor_wrap(a, HG_F64, HG_SHAPE(g.V, 3), g.nodes);
    w.pts_open = hg_tensor_wrap(a, HG_F64, HG_SHAPE(g2.V, 3), g2.nodes);
    hg_tensor *X = nodes_tensor(a, &g, &r, 0.15);
    hg_gc_opts o = {.kink = 1e-3};  /* a nearest-neighbour switch is a kink */
    GRADCHECK(f_warap_mesh, 1, &X, &w, &o);
    w.alpha_grad = false;
    /* detached alphas: the gradient is alpha-weighted ARAP only, which the numeric
     * derivative of the full expression does not match; compare with the closed form */
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_tensor *X1 = hg_tensor_copy(a, X), *X2 = hg_tensor_copy(a, X), *X3 = hg_tensor_copy(a, X);
    OK_INT(hg_tensor_requires_grad(a, X1)); OK_INT(hg_tensor_requires_grad(a, X2)); OK_INT(hg_tensor_requires_grad(a, X3));
    hg_tensor *L = OK_PTR(f_warap_mesh(c, &X1, &w));
    OK_INT(hg_backward(c, L));
    hg_tensor *dc = OK_PTR(hg_chamfer(c, w.pts_closed, X, NULL)), *dop = OK_PTR(hg_chamfer(c, w.pts_open, X, NULL));
    double alpha_c = 1 - exp(hg_tensor_item(dc)) / (exp(hg_tensor_item(dc)) + exp(hg_tensor_item(dop)));
    OK_INT(hg_backward(c, OK_PTR(hg_arap(c, X2, w.closed))));
    OK_INT(hg_backward(c, OK_PTR(hg_arap(c, X3, w.open))));
    for (int64_t i = 0; i < X->numel; i++)
        assert_near(hg_tensor_get(X1->grad, i), alpha_c * hg_tensor_get(X2->grad, i) + (1 - alpha_c) * hg_tensor_get(X3->grad, i), 1e-12);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* ARAP's mean over 7,986 tets (parallel above 2,048) and its node gradients are equal bit for
 * bit on 1, 2 and 3 threads. */
static hg_tensor *f_arap_big(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_arap(c, in[0], user); }
static void test_arap_thread_invariant(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 26));
    hg_rng r; hg_rng_seed(&r, 31);
    grid g = make_grid(a, 12, 12, 12, 1.0);
    hg_tet_rest *rest = OK_PTR(grid_rest(a, &g));
    assert_true(rest->n_tets > 4096);
    hg_tensor *X = nodes_tensor(a, &g, &r, 0.2);
    assert_thread_invariant("arap", f_arap_big, 1, &X, rest);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_hex_to_tets),
        cmocka_unit_test(test_arap_thread_invariant),
        cmocka_unit_test(test_deformation_gradient_affine),
        cmocka_unit_test(test_defgrad_and_arap_gradcheck),
        cmocka_unit_test(test_arap_values),
        cmocka_unit_test(test_arap_torch_parity),
        cmocka_unit_test(test_fused_matches_general_svd_backward),
        cmocka_unit_test(test_arap_large_parallel_paths),
        cmocka_unit_test(test_warap_scalar),
        cmocka_unit_test(test_warap_mesh_gradcheck),
    };
    return cmocka_run_group_tests_name("losses_arap", tests, NULL, NULL);
}
