/* Baseline regularizers against torch fixtures (PyTorch3D definitions written in torch) and
 * float64 gradchecks: bending energy, mesh edge loss, normal consistency, uniform Laplacian, and
 * the authors' forms (tests/fixtures/losses_authors.py): Sobel bending norm, edge correspondence. */
#include "testutil.h"
#include "losses/losses.h"

#define FIX "tests/fixtures/losses/"

static hg_tensor *f_bending(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_bending_energy(c, in[0]); }

static void test_bending_energy(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_tensor *want = load_npy(a, FIX "bending_loss.npy", HG_F64), *grad = load_npy(a, FIX "bending_grad.npy", HG_F64);
    for (int dt = 0; dt < 2; dt++) {
        hg_tensor *u = load_npy(a, FIX "bending_u.npy", dt ? HG_F32 : HG_F64);
        OK_INT(hg_tensor_requires_grad(a, u));
        hg_tensor *L = OK_PTR(hg_bending_energy(c, u));
        assert_near(hg_tensor_item(L), hg_tensor_item(want), (dt ? 1e-5 : 1e-12) * hg_tensor_item(want));
        OK_INT(hg_backward(c, L));
        assert_close(u->grad, grad, dt ? 1e-4 : 1e-10, dt ? 1e-6 : 1e-14);
        hg_ctx_reset(c);
    }
    /* an affine field has no bending energy; a quadratic one has a known value */
    hg_tensor *lin = OK_PTR(hg_tensor_new(a, HG_F64, HG_SHAPE(1, 3, 4, 5, 6)));
    hg_tensor *quad = OK_PTR(hg_tensor_new(a, HG_F64, HG_SHAPE(1, 1, 4, 5, 6)));
    for (int64_t i = 0; i < 4; i++)
        for (int64_t j = 0; j < 5; j++)
            for (int64_t k = 0; k < 6; k++) {
                for (int ch = 0; ch < 3; ch++) hg_tensor_set(lin, ((ch * 4 + i) * 5 + j) * 6 + k, 0.3 * i - 2 * j + (ch + 1) * k + 7);
                hg_tensor_set(quad, (i * 5 + j) * 6 + k, (double)(i * i) + 0.5 * (double)(i * j));
            }
    assert_near(hg_tensor_item(OK_PTR(hg_bending_energy(c, lin))), 0, 1e-20);
    /* u = i^2 + i j / 2: u_xx = 2, u_xy = 1/2, others 0 -> 4 + 2 * 1/4 = 4.5 */
    assert_near(hg_tensor_item(OK_PTR(hg_bending_energy(c, quad))), 4.5, 1e-12);
    hg_rng r; hg_rng_seed(&r, 3);
    hg_tensor *small = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 2, 3, 4, 5), -1, 1);
    GRADCHECK(f_bending, 1, &small, NULL, NULL);
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(1, 3, 2, 4, 4)));
    assert_null(hg_bending_energy(c, bad));
    assert_non_null(strstr(hg_error(), ">= 3"));
    hg_ctx_free(c);
    hg_arena_free(a);
}

typedef struct mesh_user { const int64_t *faces; int64_t nf; double target; } mesh_user;
static hg_tensor *f_edge(hg_ctx *c, hg_tensor *const *in, void *user) {
    mesh_user *m = user;
    return hg_mesh_edge_loss(c, in[0], m->faces, m->nf, m->target);
}
static hg_tensor *f_normal(hg_ctx *c, hg_tensor *const *in, void *user) {
    mesh_user *m = user;
    return hg_mesh_normal_consistency(c, in[0], m->faces, m->nf);
}
static hg_tensor *f_lap(hg_ctx *c, hg_tensor *const *in, void *user) {
    mesh_user *m = user;
    return hg_mesh_laplacian_smoothing(c, in[0], m->faces, m->nf);
}

static void test_mesh_regularizers(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_tensor *ft = load_npy(a, FIX "mesh_faces.npy", HG_F64);
    int64_t nf = ft->shape[0];
    int64_t *faces = hg_arena_alloc(a, sizeof(int64_t) * 3 * (size_t)nf);
    for (int64_t i = 0; i < 3 * nf; i++) faces[i] = (int64_t)hg_tensor_get(ft, i);
    struct { const char *name; hg_gc_fn f; double target; } cases[] = {
        {"edge0", f_edge, 0}, {"edge03", f_edge, 0.3}, {"normal", f_normal, 0}, {"laplacian", f_lap, 0},
    };
    char path[256];
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        mesh_user m = {faces, nf, cases[k].target};
        snprintf(path, sizeof path, FIX "mesh_%s_loss.npy", cases[k].name);
        hg_tensor *want = load_npy(a, path, HG_F64);
        snprintf(path, sizeof path, FIX "mesh_%s_grad.npy", cases[k].name);
        hg_tensor *grad = load_npy(a, path, HG_F64);
        for (int dt = 0; dt < 2; dt++) {
            hg_tensor *V = load_npy(a, FIX "mesh_verts.npy", dt ? HG_F32 : HG_F64);
            OK_INT(hg_tensor_requires_grad(a, V));
            hg_tensor *L = OK_PTR(cases[k].f(c, &V, &m));
            assert_near(hg_tensor_item(L), hg_tensor_item(want), (dt ? 1e-5 : 1e-12) * hg_tensor_item(want));
            OK_INT(hg_backward(c, L));
            assert_close(V->grad, grad, dt ? 1e-4 : 1e-10, dt ? 1e-6 : 1e-13);
            hg_ctx_reset(c);
        }
        hg_tensor *V = load_npy(a, FIX "mesh_verts.npy", HG_F64);
        GRADCHECK(cases[k].f, 1, &V, &m, NULL);
    }
    /* a flat square of two triangles: normal consistency 0, whatever the winding */
    const double sq[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    const int64_t same[6] = {0, 1, 2, 0, 2, 3}, flipped[6] = {0, 1, 2, 0, 3, 2};
    hg_tensor *S = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(4, 3), sq));
    assert_near(hg_tensor_item(OK_PTR(hg_mesh_normal_consistency(c, S, same, 2))), 0, 1e-15);
    assert_near(hg_tensor_item(OK_PTR(hg_mesh_normal_consistency(c, S, flipped, 2))), 0, 1e-15);
    /* folded by 90 degrees: 1 - cos(90) = 1 */
    const double fold[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 0, 1};
    const int64_t ff[6] = {0, 1, 2, 0, 3, 1};
    hg_tensor *Fo = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(4, 3), fold));
    assert_near(hg_tensor_item(OK_PTR(hg_mesh_normal_consistency(c, Fo, ff, 2))), 1, 1e-15);
    /* one triangle: no pairs, 0; edge loss = mean squared edge length */
    assert_near(hg_tensor_item(OK_PTR(hg_mesh_normal_consistency(c, S, same, 1))), 0, 0);
    assert_near(hg_tensor_item(OK_PTR(hg_mesh_edge_loss(c, S, same, 1, 0))), (1 + 1 + 2) / 3.0, 1e-15);
    /* errors */
    const int64_t bad[3] = {0, 1, 4};
    assert_null(hg_mesh_edge_loss(c, S, bad, 1, 0));
    assert_non_null(strstr(hg_error(), "outside"));
    assert_null(hg_mesh_laplacian_smoothing(c, S, same, 0));
    assert_non_null(strstr(hg_error(), "no faces"));
    hg_tensor *W = hg_tensor_copy(a, S);
    hg_tensor_set(W, 2, NAN);
    assert_null(hg_mesh_normal_consistency(c, W, same, 2));
    assert_non_null(strstr(hg_error(), "not finite"));
    assert_int_equal(c->scratch->used, 0);
    hg_ctx_free(c);
    hg_arena_free(a);
}

static hg_tensor *f_sobel(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_bending_sobel(c, in[0]); }

/* The authors' bending form against torch; its zero-field value; a float64 gradcheck. */
static void test_bending_sobel(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_tensor *want = load_npy(a, FIX "authors_sobel_loss.npy", HG_F64), *grad = load_npy(a, FIX "authors_sobel_grad.npy", HG_F64);
    for (int dt = 0; dt < 2; dt++) {
        hg_tensor *u = load_npy(a, FIX "authors_sobel_u.npy", dt ? HG_F32 : HG_F64);
        OK_INT(hg_tensor_requires_grad(a, u));
        hg_tensor *L = OK_PTR(hg_bending_sobel(c, u));
        assert_near(hg_tensor_item(L), hg_tensor_item(want), (dt ? 1e-5 : 1e-12) * hg_tensor_item(want));
        OK_INT(hg_backward(c, L));
        assert_close(u->grad, grad, dt ? 1e-4 : 1e-10, dt ? 1e-6 : 1e-14);
        hg_ctx_reset(c);
    }
    /* zero field: sqrt(0 + 1e-6), as theirs; a constant field is not zero under zero padding */
    hg_tensor *z = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(1, 3, 4, 4, 4)));
    assert_near(hg_tensor_item(OK_PTR(hg_bending_sobel(c, z))), 1e-3, 1e-15);
    hg_rng r; hg_rng_seed(&r, 5);
    hg_tensor *small = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 2, 3, 4, 5), -1, 1);
    GRADCHECK(f_sobel, 1, &small, NULL, NULL);
    assert_null(hg_bending_sobel(c, OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(1, 3, 2, 4, 4)))));
    assert_non_null(strstr(hg_error(), ">= 3"));
    hg_ctx_free(c);
    hg_arena_free(a);
}

typedef struct corr_user { hg_tensor *rest; const int64_t *edges; int64_t n; } corr_user;
static hg_tensor *f_corr(hg_ctx *c, hg_tensor *const *in, void *user) {
    corr_user *u = user;
    return hg_edge_correspondence(c, in[0], u->rest, u->edges, u->n);
}

/* The authors' edge correspondence loss against torch; 0 at any scaled copy of the rest
 * shape; a float64 gradcheck (the max's edge included); bad edges. */
static void test_edge_correspondence(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_tensor *rest = load_npy(a, FIX "authors_corr_rest.npy", HG_F64), *ef = load_npy(a, FIX "authors_corr_edges.npy", HG_F64);
    hg_tensor *want = load_npy(a, FIX "authors_corr_loss.npy", HG_F64), *grad = load_npy(a, FIX "authors_corr_grad.npy", HG_F64);
    int64_t n = ef->shape[0], *edges = malloc(sizeof(int64_t) * 2 * (size_t)n);
    for (int64_t i = 0; i < 2 * n; i++) edges[i] = (int64_t)hg_tensor_get(ef, i);
    for (int dt = 0; dt < 2; dt++) {
        hg_tensor *X = load_npy(a, FIX "authors_corr_X.npy", dt ? HG_F32 : HG_F64);
        hg_tensor *R = load_npy(a, FIX "authors_corr_rest.npy", dt ? HG_F32 : HG_F64);
        OK_INT(hg_tensor_requires_grad(a, X));
        hg_tensor *L = OK_PTR(hg_edge_correspondence(c, X, R, edges, n));
        assert_near(hg_tensor_item(L), hg_tensor_item(want), (dt ? 1e-5 : 1e-12) * hg_tensor_item(want));
        OK_INT(hg_backward(c, L));
        assert_close(X->grad, grad, dt ? 1e-4 : 1e-10, dt ? 1e-6 : 1e-14);
        hg_ctx_reset(c);
    }
    hg_tensor *scaled = OK_PTR(hg_tensor_new(a, HG_F64, 2, rest->shape));
    for (int64_t i = 0; i < rest->numel; i++) hg_tensor_set(scaled, i, 2.5 * hg_tensor_get(rest, i) + (i % 3));
    assert_near(hg_tensor_item(OK_PTR(hg_edge_correspondence(c, scaled, rest, edges, n))), 0, 1e-28);
    hg_rng r; hg_rng_seed(&r, 7);
    hg_tensor *X = rand_tensor(a, &r, HG_F64, 2, rest->shape, -2, 2);
    corr_user u = {rest, edges, n};
    GRADCHECK(f_corr, 1, &X, &u, NULL);
    int64_t bad[2] = {0, 99};
    assert_null(hg_edge_correspondence(c, X, rest, bad, 1));
    assert_non_null(strstr(hg_error(), "out of range"));
    free(edges);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* The bending energy's sum over 3 x 46^3 interior voxels (parallel) is equal bit for bit on
 * 1, 2 and 3 threads. */
static void test_bending_thread_invariant(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 26));
    hg_rng r; hg_rng_seed(&r, 41);
    hg_tensor *u = rand_tensor(a, &r, HG_F64, HG_SHAPE(1, 3, 48, 48, 48), -1, 1);
    assert_thread_invariant("bending_energy", f_bending, 1, &u, NULL);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bending_energy),
        cmocka_unit_test(test_bending_thread_invariant),
        cmocka_unit_test(test_mesh_regularizers),
        cmocka_unit_test(test_bending_sobel),
        cmocka_unit_test(test_edge_correspondence),
    };
    return cmocka_run_group_tests_name("losses_regularizers", tests, NULL, NULL);
}
