/* The validity energy (losses/validity.c): the 14 tets per hex against an independent
 * construction, values and gradients against PyTorch (tests/fixtures/losses_validity.py) on
 * mild, inverted, nearly flat and strongly tangled meshes, float64 gradchecks on the same,
 * the closed-form values (rest shape, rotations, chi's limits), and bad arguments. */
#include "testutil.h"
#include "tensor/geom3.h"
#include "losses/losses.h"

#define FIX "tests/fixtures/losses/"
#define N_CASES 5

typedef struct vfix {
    hg_tet_rest *rest;
    int64_t H, V, *hex, *tets;
    double params[N_CASES][2];
} vfix;

static vfix load_fixture(hg_arena *a) {
    vfix f;
    hg_tensor *rest_t = load_npy(a, FIX "validity_rest.npy", HG_F64), *hex_t = load_npy(a, FIX "validity_hex.npy", HG_F64);
    hg_tensor *tets_t = load_npy(a, FIX "validity_tets.npy", HG_F64), *par = load_npy(a, FIX "validity_params.npy", HG_F64);
    f.H = hex_t->shape[0];
    f.V = rest_t->shape[0];
    f.hex = hg_arena_alloc(a, sizeof(int64_t) * 8 * (size_t)f.H);
    f.tets = hg_arena_alloc(a, sizeof(int64_t) * 4 * HG_VALIDITY_TETS_PER_HEX * (size_t)f.H);
    for (int64_t i = 0; i < 8 * f.H; i++) f.hex[i] = (int64_t)hg_tensor_get(hex_t, i);
    hg_hex_validity_tets(f.hex, f.H, f.tets);
    assert_int_equal(tets_t->numel, 4 * HG_VALIDITY_TETS_PER_HEX * f.H);
    for (int64_t i = 0; i < tets_t->numel; i++) assert_int_equal(f.tets[i], (int64_t)hg_tensor_get(tets_t, i));
    f.rest = OK_PTR(hg_tet_rest_new(a, rest_t->data, f.V, f.tets, HG_VALIDITY_TETS_PER_HEX * f.H));
    assert_int_equal(par->numel, 2 * N_CASES);
    for (int k = 0; k < N_CASES; k++) { f.params[k][0] = hg_tensor_get(par, 2 * k); f.params[k][1] = hg_tensor_get(par, 2 * k + 1); }
    return f;
}

static hg_tensor *case_X(hg_arena *a, int k, hg_dtype dt) {
    char path[256];
    snprintf(path, sizeof path, FIX "validity_X_%d.npy", k);
    return load_npy(a, path, dt);
}

/* corner tets: det of (a-k, b-k, c-k) is Verdict's corner determinant; on the unit cube all
 * 14 tets are positive, the corner ones with volume 1/6, the split ones summing to 1 */
static void test_hex_validity_tets(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    const double cube[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
    int64_t hex[8] = {0, 1, 2, 3, 4, 5, 6, 7}, tets[4 * HG_VALIDITY_TETS_PER_HEX];
    hg_hex_validity_tets(hex, 1, tets);
    hg_tet_rest *r = OK_PTR(hg_tet_rest_new(a, &cube[0][0], 8, tets, HG_VALIDITY_TETS_PER_HEX));
    double split = 0;
    for (int t = 0; t < 6; t++) split += r->volume[t];
    assert_near(split, 1.0, 1e-14);
    for (int t = 6; t < 14; t++) assert_near(r->volume[t], 1.0 / 6, 1e-14);
    /* the corner list of REFERENCE.md section 4 */
    const int nb[8][3] = {{1, 3, 4}, {2, 0, 5}, {3, 1, 6}, {0, 2, 7}, {7, 5, 0}, {4, 6, 1}, {5, 7, 2}, {6, 4, 3}};
    int64_t corner[32];
    hg_hex_corner_tets(hex, 1, corner);
    for (int k = 0; k < 8; k++) {
        assert_int_equal(corner[4 * k], k);
        for (int j = 0; j < 3; j++) assert_int_equal(corner[4 * k + 1 + j], nb[k][j]);
        for (int j = 0; j < 4; j++) assert_int_equal(tets[24 + 4 * k + j], corner[4 * k + j]);
    }
    hg_arena_free(a);
}

static void test_validity_torch_parity(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    vfix f = load_fixture(a);
    for (int k = 0; k < N_CASES; k++) {
        char path[256];
        snprintf(path, sizeof path, FIX "validity_loss_%d.npy", k);
        double want = hg_tensor_item(load_npy(a, path, HG_F64));
        snprintf(path, sizeof path, FIX "validity_grad_%d.npy", k);
        hg_tensor *grad = load_npy(a, path, HG_F64);
        snprintf(path, sizeof path, FIX "validity_mindet_%d.npy", k);
        double mindet = hg_tensor_item(load_npy(a, path, HG_F64));
        if (k == 1 || k == 3) assert_true(mindet < 0);          /* the fixture has inverted tets */
        if (k == 2) assert_true(fabs(mindet) < 1e-4);          /* and nearly flat ones */
        hg_validity_opts o = {f.params[k][0], f.params[k][1]};
        for (int dt = 0; dt < 2; dt++) {
            if (dt && k == 2) continue;   /* D ~ 1e-6 is below float32's resolution of these coordinates */
            hg_tensor *X = case_X(a, k, dt ? HG_F32 : HG_F64);
            OK_INT(hg_tensor_requires_grad(a, X));
            hg_tensor *L = OK_PTR(hg_validity(c, X, f.rest, &o));
            assert_near(hg_tensor_item(L), want, (dt ? 1e-4 : 1e-12) * want);
            OK_INT(hg_backward(c, L));
            double gmax = 0;
            for (int64_t i = 0; i < grad->numel; i++) gmax = fmax(gmax, fabs(hg_tensor_get(grad, i)));
            assert_close(X->grad, grad, dt ? 2e-3 : 1e-9, (dt ? 1e-4 : 1e-12) * gmax);
            hg_ctx_reset(c);
        }
    }
    hg_ctx_free(c);
    hg_arena_free(a);
}

typedef struct vuser { hg_tet_rest *rest; hg_validity_opts o; } vuser;
static hg_tensor *f_validity(hg_ctx *c, hg_tensor *const *in, void *user) {
    vuser *u = user;
    return hg_validity(c, in[0], u->rest, &u->o);
}

static void test_validity_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    vfix f = load_fixture(a);
    for (int k = 0; k < N_CASES; k++) {
        vuser u = {f.rest, {f.params[k][0], f.params[k][1]}};
        hg_tensor *X = case_X(a, k, HG_F64);
        hg_gc_opts o = {.eps = 1e-6, .atol = 1e-7, .rtol = 1e-5};
        GRADCHECK(f_validity, 1, &X, &u, &o);
    }
    hg_arena_free(a);
}

/* the one-tet kernel: minimum 3 - theta at rotations (eps -> 0), the gradient vanishes there
 * for theta = 0 (every similarity is a minimiser of the shape term) and pulls inverted tets
 * towards positive determinant; chi's limits and its stable form */
static void test_validity_closed_form(void **state) {
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, Rz[9] = {0.6, -0.8, 0, 0.8, 0.6, 0, 0, 0, 1};
    double G[9];
    for (int t = 0; t <= 4; t++) {
        double theta = t / 4.0;
        assert_near(hg_validity_tet(I, 1e-9, theta, G), 3 - theta, 1e-8);
        for (int k = 0; k < 9; k++) assert_near(G[k], 0, 1e-8);
        assert_near(hg_validity_tet(Rz, 1e-9, theta, NULL), 3 - theta, 1e-8);
    }
    /* shape term of a uniform scaling is 3 whatever the scale; the volume term is not */
    const double S2[9] = {2, 0, 0, 0, 2, 0, 0, 0, 2};
    assert_near(hg_validity_tet(S2, 1e-9, 0, NULL), 3, 1e-8);
    assert_near(hg_validity_tet(S2, 1e-9, 1, NULL), (64.0 + 1) / 8, 1e-8);
    /* a mirror image: finite, large as eps -> 0, and the gradient raises det F */
    const double M[9] = {1, 0, 0, 0, 1, 0, 0, 0, -1};
    double f1 = hg_validity_tet(M, 0.1, 0.5, G), f2 = hg_validity_tet(M, 0.01, 0.5, NULL);
    assert_true(isfinite(f1) && isfinite(f2) && f2 > 10 * f1);
    double Fp[9];
    for (int k = 0; k < 9; k++) Fp[k] = M[k] - 1e-3 * G[k];
    assert_true(hg_det3(Fp) > hg_det3(M));
    assert_true(hg_validity_tet(Fp, 0.1, 0.5, NULL) < f1);
    /* chi: positive, -> max(D, 0), the stable form equals the plain one where both are exact */
    assert_near(hg_validity_chi(0.7, 1e-12), 0.7, 1e-15);
    assert_true(hg_validity_chi(-0.7, 1e-3) > 0 && hg_validity_chi(-0.7, 1e-3) < 1e-6);
    assert_near(hg_validity_chi(-0.7, 1e-3), 1e-6 / (2 * (sqrt(1e-6 + 0.49) + 0.7)), 1e-20);
    assert_near(hg_validity_chi(0, 0.2), 0.1, 1e-15);
    assert_near(hg_validity_chi(-0.3, 0.5), (-0.3 + sqrt(0.25 + 0.09)) / 2, 1e-15);
}

static void test_validity_bad_arguments(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    vfix f = load_fixture(a);
    hg_tensor *X = case_X(a, 0, HG_F64);
    assert_null(hg_validity(c, X, f.rest, &(hg_validity_opts){0, 0.5}));
    assert_non_null(strstr(hg_error(), "eps"));
    assert_null(hg_validity(c, X, f.rest, &(hg_validity_opts){0.1, 1.5}));
    assert_non_null(strstr(hg_error(), "theta"));
    assert_null(hg_validity(c, X, NULL, NULL));
    assert_non_null(strstr(hg_error(), "rest"));
    hg_tensor_set(X, 5, NAN);
    assert_null(hg_validity(c, X, f.rest, NULL));
    assert_non_null(strstr(hg_error(), "non-finite coordinate at node 1"));
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(f.V + 1, 3)));
    assert_null(hg_validity(c, bad, f.rest, NULL));
    assert_non_null(strstr(hg_error(), "must be"));
    assert_null(hg_validity(c, NULL, f.rest, NULL));
    /* defaults work: near the rest shape the mean is near the minimum 3 - theta (eps 0.1 lowers it a little) */
    hg_tensor *Y = case_X(a, 0, HG_F64);
    hg_tensor *L = OK_PTR(hg_validity(c, Y, f.rest, NULL));
    assert_true(hg_tensor_item(L) > 2.4 && hg_tensor_item(L) < 2.7);
    hg_ctx_free(c);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_hex_validity_tets),
        cmocka_unit_test(test_validity_torch_parity),
        cmocka_unit_test(test_validity_gradcheck),
        cmocka_unit_test(test_validity_closed_form),
        cmocka_unit_test(test_validity_bad_arguments),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
