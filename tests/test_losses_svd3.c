/* Batched 3x3 SVD and polar decomposition: accuracy (float64 ~1e-13, float32 ~1e-6), the
 * rotation-only convention, PyTorch parity (torch.linalg.svd with the sign fix), and float64
 * gradchecks of the general SVD backward and of the polar backward, including identity,
 * rotations, reflections, near-singular, nearly and exactly repeated singular values. */
#include "testutil.h"
#include "tensor/geom3.h"
#include "losses/losses.h"
#include "tensor/op.h"

#define FIX "tests/fixtures/losses/"

/* ---- small 3x3 helpers ----------------------------------------------------------------- */
static void matmul3(const double *a, const double *b, double *o) {
    double t[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) t[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    memcpy(o, t, sizeof t);
}
static void transpose3(const double *a, double *o) {
    double t[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) t[3 * j + i] = a[3 * i + j];
    memcpy(o, t, sizeof t);
}
static void random_rotation(hg_rng *r, double *R) {
    double q[4], n = 0;
    for (int k = 0; k < 4; k++) { q[k] = hg_rng_normal(r); n += q[k] * q[k]; }
    n = sqrt(n);
    double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
    double m[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                   2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                   2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)};
    memcpy(R, m, sizeof m);
}
/* F = Q1 diag(s) Q2^T with random rotations */
static void make_F(hg_rng *r, double s0, double s1, double s2, double *F) {
    double Q1[9], Q2[9], D[9] = {s0, 0, 0, 0, s1, 0, 0, 0, s2};
    random_rotation(r, Q1);
    random_rotation(r, Q2);
    transpose3(Q2, Q2);
    matmul3(Q1, D, F);
    matmul3(F, Q2, F);
}

/* the SVD of one matrix must be a valid signed SVD to `tol` (relative to max |F|) */
static void check_svd(const double *F, const double *U, const double *s, const double *V, double tol) {
    double m = 0;
    for (int k = 0; k < 9; k++) m = fmax(m, fabs(F[k]));
    if (m == 0) m = 1;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double rec = 0, uu = 0, vv = 0;
            for (int k = 0; k < 3; k++) {
                rec += U[3 * i + k] * s[k] * V[3 * j + k];
                uu += U[3 * k + i] * U[3 * k + j];
                vv += V[3 * k + i] * V[3 * k + j];
            }
            assert_near(rec / m, F[3 * i + j] / m, tol);
            assert_near(uu, i == j, tol);
            assert_near(vv, i == j, tol);
        }
    assert_near(hg_det3(U), 1, tol);
    assert_near(hg_det3(V), 1, tol);
    assert_true(s[0] >= s[1] - tol * m && s[1] >= fabs(s[2]) - tol * m && s[1] >= -tol * m);
    /* the sign of the smallest value is the sign of det F */
    double d = hg_det3(F);
    if (fabs(d) > 1e-6 * m * m * m) assert_true((s[2] < 0) == (d < 0));
}

static void test_kernel_special_matrices(void **state) {
    hg_rng r; hg_rng_seed(&r, 11);
    double cases[12][9], Rt[9];
    double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    memcpy(cases[0], I, sizeof I);                                  /* identity */
    random_rotation(&r, cases[1]);                                  /* rotation */
    double refl[9] = {1, 0, 0, 0, 1, 0, 0, 0, -1};
    random_rotation(&r, Rt);
    matmul3(Rt, refl, cases[2]);                                    /* a reflection, det -1 */
    make_F(&r, 3, 2, -1, cases[3]);                                 /* inverted, distinct */
    make_F(&r, 1, 0.5, 1e-7, cases[4]);                             /* near singular */
    make_F(&r, 1, 0, 0, cases[5]);                                  /* rank 1 */
    memset(cases[6], 0, sizeof cases[6]);                           /* zero */
    make_F(&r, 2, 1, 1, cases[7]);                                  /* exactly repeated (in exact arithmetic) */
    make_F(&r, 2, 1 + 1e-9, 1, cases[8]);                           /* nearly repeated */
    make_F(&r, 1e-150, 5e-151, 1e-151, cases[9]);                   /* tiny scale */
    make_F(&r, 1e150, 5e149, 1e149, cases[10]);                     /* huge scale */
    double diag[9] = {0, 0, 3, 0, -2, 0, 1, 0, 0};                  /* permuted diagonal */
    memcpy(cases[11], diag, sizeof diag);
    for (int k = 0; k < 12; k++) {
        double U[9], s[3], V[9];
        hg_svd3_f64(cases[k], U, s, V);
        check_svd(cases[k], U, s, V, 1e-13);
    }
    /* many random matrices, float64 and float32 */
    double worst64 = 0, worst32 = 0;
    for (int t = 0; t < 20000; t++) {
        double F[9], U[9], s[3], V[9];
        for (int k = 0; k < 9; k++) F[k] = hg_rng_uniform(&r) * 2 - 1;
        hg_svd3_f64(F, U, s, V);
        check_svd(F, U, s, V, 1e-13);
        float Ff[9], Uf[9], sf[3], Vf[9];
        for (int k = 0; k < 9; k++) Ff[k] = (float)F[k];
        hg_svd3_f32(Ff, Uf, sf, Vf);
        for (int i = 0; i < 3; i++) worst32 = fmax(worst32, fabs(sf[i] - s[i]));
        for (int i = 0; i < 9; i++) {
            double rec = 0;
            for (int k = 0; k < 3; k++) rec += U[3 * (i / 3) + k] * s[k] * V[3 * (i % 3) + k];
            worst64 = fmax(worst64, fabs(rec - F[i]));
        }
    }
    assert_true(worst64 < 1e-13);
    assert_true(worst32 < 5e-6);
}

static void test_fixture_parity(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_tensor *F = load_npy(a, FIX "svd_F.npy", HG_F64), *S = load_npy(a, FIX "svd_S.npy", HG_F64);
    hg_tensor *R = load_npy(a, FIX "svd_R.npy", HG_F64), *Sm = load_npy(a, FIX "svd_Smat.npy", HG_F64);
    hg_tensor *U, *s, *V, *Smat;
    OK_INT(hg_svd3(c, F, &U, &s, &V));
    assert_close(s, S, 1e-12, 1e-12);
    hg_tensor *Rc = OK_PTR(hg_polar3(c, F, &Smat));
    assert_close(Rc, R, 1e-10, 1e-11);
    assert_close(Smat, Sm, 1e-10, 1e-11);
    /* float32 within 1e-5 relative */
    hg_tensor *F32 = OK_PTR(load_npy(a, FIX "svd_F.npy", HG_F32));
    OK_INT(hg_svd3(c, F32, &U, &s, &V));
    assert_close(s, S, 1e-5, 1e-6);
    hg_tensor *R32 = OK_PTR(hg_polar3(c, F32, &Smat));
    assert_close(R32, R, 1e-5, 2e-6);
    assert_close(Smat, Sm, 1e-5, 2e-6);
    hg_ctx_free(c);
    hg_arena_free(a);
}

/* ---- test-local ops to reduce several outputs to one for gradcheck ------------------------ */

/* pack (B,3,3), (B,3), (B,3,3) -> (B,21) */
static void pack_backward(hg_ctx *c, hg_node *n) {
    const double *g = n->out->grad->data;
    int64_t B = n->out->shape[0];
    const int sizes[3] = {9, 3, 9}, off[3] = {0, 9, 12};
    for (int w = 0; w < 3; w++) {
        hg_tensor *gi = hg_grad(c, n->in[w]);
        if (!gi) continue;
        for (int64_t b = 0; b < B; b++)
            for (int k = 0; k < sizes[w]; k++) ((double *)gi->data)[sizes[w] * b + k] += g[21 * b + off[w] + k];
    }
}
static hg_tensor *pack_usv(hg_ctx *c, hg_tensor *U, hg_tensor *S, hg_tensor *V) {
    int64_t B = S->shape[0];
    hg_tensor *o = hg_out(c, HG_F64, HG_SHAPE(B, 21));
    for (int64_t b = 0; b < B; b++) {
        for (int k = 0; k < 9; k++) hg_tensor_set(o, 21 * b + k, hg_tensor_get(U, 9 * b + k));
        for (int k = 0; k < 3; k++) hg_tensor_set(o, 21 * b + 9 + k, hg_tensor_get(S, 3 * b + k));
        for (int k = 0; k < 9; k++) hg_tensor_set(o, 21 * b + 12 + k, hg_tensor_get(V, 9 * b + k));
    }
    return hg_record_custom(c, "pack_usv", pack_backward, o, 3, (hg_tensor *[]){U, S, V}, NULL);
}

/* column 0 of S (B,3) -> (B,) */
static void col0_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *g = hg_grad(c, n->in[0]);
    for (int64_t b = 0; b < n->out->numel; b++) ((double *)g->data)[3 * b] += hg_tensor_get(n->out->grad, b);
}
static hg_tensor *col0(hg_ctx *c, hg_tensor *S) {
    hg_tensor *o = hg_out(c, HG_F64, HG_SHAPE(S->shape[0]));
    for (int64_t b = 0; b < S->shape[0]; b++) hg_tensor_set(o, b, hg_tensor_get(S, 3 * b));
    return hg_record_custom(c, "col0", col0_backward, o, 1, &S, NULL);
}

/* R = U V^T computed from the SVD outputs (so its gradient runs through the general rule) */
static void uvt_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *U = n->in[0], *V = n->in[1], *gU = hg_grad(c, U), *gV = hg_grad(c, V);
    int64_t B = U->numel / 9;
    for (int64_t b = 0; b < B; b++) {
        const double *u = (double *)U->data + 9 * b, *v = (double *)V->data + 9 * b, *g = (double *)n->out->grad->data + 9 * b;
        double gt[9], a[9];
        matmul3(g, v, a);            /* gU = gR V */
        if (gU) for (int k = 0; k < 9; k++) ((double *)gU->data)[9 * b + k] += a[k];
        transpose3(g, gt);
        matmul3(gt, u, a);           /* gV = gR^T U */
        if (gV) for (int k = 0; k < 9; k++) ((double *)gV->data)[9 * b + k] += a[k];
    }
}
static hg_tensor *uvt(hg_ctx *c, hg_tensor *U, hg_tensor *V) {
    hg_tensor *o = hg_out(c, HG_F64, U->ndim, U->shape);
    int64_t B = U->numel / 9;
    for (int64_t b = 0; b < B; b++) {
        double vt[9];
        transpose3((double *)V->data + 9 * b, vt);
        matmul3((double *)U->data + 9 * b, vt, (double *)o->data + 9 * b);
    }
    return hg_record_custom(c, "uvt", uvt_backward, o, 2, (hg_tensor *[]){U, V}, NULL);
}

static hg_tensor *f_svd_all(hg_ctx *c, hg_tensor *const *in, void *user) {
    hg_tensor *U, *S, *V;
    if (hg_svd3(c, in[0], &U, &S, &V)) return NULL;
    return pack_usv(c, U, S, V);
}
static hg_tensor *f_svd_s0(hg_ctx *c, hg_tensor *const *in, void *user) {
    hg_tensor *U, *S, *V;
    if (hg_svd3(c, in[0], &U, &S, &V)) return NULL;
    return col0(c, S);
}
static hg_tensor *f_svd_uvt(hg_ctx *c, hg_tensor *const *in, void *user) {
    hg_tensor *U, *S, *V;
    if (hg_svd3(c, in[0], &U, &S, &V)) return NULL;
    return uvt(c, U, V);
}
static hg_tensor *f_polar_R(hg_ctx *c, hg_tensor *const *in, void *user) { return hg_polar3(c, in[0], NULL); }
static hg_tensor *f_polar_RS(hg_ctx *c, hg_tensor *const *in, void *user) {
    hg_tensor *Sm, *R = hg_polar3(c, in[0], &Sm);
    if (!R) return NULL;
    hg_tensor *S3 = hg_out(c, HG_F64, HG_SHAPE(R->shape[0], 3)); /* dummy middle block: zeros, constant */
    hg_tensor_fill(S3, 0);
    return pack_usv(c, R, S3, Sm);
}

static hg_tensor *batch_of(hg_arena *a, int n, double (*mats)[9]) {
    hg_tensor *F = hg_tensor_new(a, HG_F64, HG_SHAPE(n, 3, 3));
    memcpy(F->data, mats, sizeof(double) * 9 * (size_t)n);
    return F;
}

static void test_svd_gradcheck_distinct(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 3);
    double m[6][9];
    for (int k = 0; k < 9; k++) m[0][k] = hg_rng_uniform(&r) * 2 - 1;   /* random */
    make_F(&r, 3, 2, 1, m[1]);                                          /* rotated diagonal */
    make_F(&r, 2.5, 1.2, -0.4, m[2]);                                   /* reflection (det < 0) */
    make_F(&r, 1, 0.5, 1e-3, m[3]);                                     /* near singular */
    make_F(&r, 1.3, 1.0, -1e-3, m[4]);                                  /* near singular, inverted */
    double Rt[9], D[9] = {1.2, 0, 0, 0, 1.0, 0, 0, 0, 0.8};
    random_rotation(&r, Rt);
    matmul3(Rt, D, m[5]);                                               /* rotation times stretch */
    hg_tensor *F = batch_of(a, 6, m);
    hg_gc_opts o = {.rtol = 1e-5, .atol = 1e-7};
    GRADCHECK(f_svd_all, 1, &F, NULL, &o);
    GRADCHECK(f_polar_R, 1, &F, NULL, &o);
    GRADCHECK(f_polar_RS, 1, &F, NULL, &o);
    hg_arena_free(a);
}

/* the polar rule must equal the general SVD rule composed with R = U V^T (distinct values) */
static void test_polar_backward_matches_general(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_rng r; hg_rng_seed(&r, 5);
    double m[4][9];
    make_F(&r, 3, 2, 1, m[0]);
    make_F(&r, 2, 1, -0.5, m[1]);
    make_F(&r, 1, 0.3, 0.01, m[2]);
    for (int k = 0; k < 9; k++) m[3][k] = hg_rng_normal(&r);
    hg_tensor *F1 = batch_of(a, 4, m), *F2 = batch_of(a, 4, m);
    OK_INT(hg_tensor_requires_grad(a, F1));
    OK_INT(hg_tensor_requires_grad(a, F2));
    hg_tensor *seed = rand_tensor(a, &r, HG_F64, HG_SHAPE(4, 3, 3), -1, 1);
    hg_tensor *R1 = OK_PTR(f_svd_uvt(c, &F1, NULL));
    OK_INT(hg_backward_with(c, R1, seed));
    hg_tensor *R2 = OK_PTR(hg_polar3(c, F2, NULL));
    OK_INT(hg_backward_with(c, R2, seed));
    assert_close(R1, R2, 1e-12, 1e-12);
    assert_close(F1->grad, F2->grad, 1e-9, 1e-10);
    hg_ctx_free(c);
    hg_arena_free(a);
}

static void test_svd_gradcheck_nearly_repeated(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_rng r; hg_rng_seed(&r, 7);
    double m[2][9];
    make_F(&r, 2, 1 + 1e-3, 1, m[0]);
    make_F(&r, 1 + 2e-3, 1, 0.5, m[1]);
    hg_tensor *F = batch_of(a, 2, m);
    /* derivatives of U, V scale like 1/gap: smaller steps, looser relative tolerance */
    hg_gc_opts o = {.eps = 1e-8, .rtol = 1e-4, .atol = 1e-6};
    GRADCHECK(f_svd_all, 1, &F, NULL, &o);
    hg_gc_opts op = {.rtol = 1e-6, .atol = 1e-8};
    GRADCHECK(f_polar_RS, 1, &F, NULL, &op);
    hg_arena_free(a);
}

/* exactly repeated values: U, V are not unique, their gradient is guarded (finite); what is
 * well defined must still be right: the distinct singular value and the polar factors. */
static void test_svd_repeated_values(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    hg_rng r; hg_rng_seed(&r, 9);
    double m[6][9] = {{1, 0, 0, 0, 1, 0, 0, 0, 1}, {2, 0, 0, 0, 1, 0, 0, 0, 1}};
    double Q[9], D[9] = {2, 0, 0, 0, 1, 0, 0, 0, 1}, Qt[9];
    random_rotation(&r, Q);
    transpose3(Q, Qt);
    matmul3(Q, D, m[2]);
    matmul3(m[2], Qt, m[2]);                 /* Q diag(2,1,1) Q^T: repeated up to rounding */
    random_rotation(&r, m[3]);               /* a rotation: all three equal */
    make_F(&r, 1.5, 0, 0, m[4]);             /* rank 1: two zero singular values */
    memset(m[5], 0, sizeof m[5]);            /* zero: everything repeated */
    hg_tensor *F = batch_of(a, 6, m);
    OK_INT(hg_tensor_requires_grad(a, F));
    hg_tensor *U, *S, *V;
    OK_INT(hg_svd3(c, F, &U, &S, &V));
    hg_tensor *P = OK_PTR(pack_usv(c, U, S, V));
    hg_tensor *seed = rand_tensor(a, &r, HG_F64, HG_SHAPE(6, 21), -1, 1);
    OK_INT(hg_backward_with(c, P, seed));
    for (int64_t i = 0; i < F->grad->numel; i++) assert_true(isfinite(hg_tensor_get(F->grad, i)));
    hg_tensor_zero_grad(F);
    hg_tensor *Sm, *R = OK_PTR(hg_polar3(c, F, &Sm)); /* R's gradient (the tape is consumed) */
    OK_INT(hg_backward_with(c, R, rand_tensor(a, &r, HG_F64, HG_SHAPE(6, 3, 3), -1, 1)));
    OK_PTR(hg_polar3(c, F, &Sm));                     /* then S_mat's */
    OK_INT(hg_backward_with(c, Sm, rand_tensor(a, &r, HG_F64, HG_SHAPE(6, 3, 3), -1, 1)));
    for (int64_t i = 0; i < F->grad->numel; i++) assert_true(isfinite(hg_tensor_get(F->grad, i)));
    hg_ctx_reset(c);
    F = batch_of(a, 4, m);                   /* the smooth cases for the checks below */
    double m2[2][9];
    memcpy(m2, m[1], sizeof m2);
    hg_tensor *F2 = batch_of(a, 2, m2);
    GRADCHECK(f_svd_s0, 1, &F2, NULL, NULL);  /* s0 = 2 is distinct */
    GRADCHECK(f_polar_RS, 1, &F, NULL, NULL); /* smooth at I and at rotations */
    hg_ctx_free(c);
    hg_arena_free(a);
}

static void test_svd_errors(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 22, 1 << 22));
    hg_tensor *U, *S, *V;
    hg_tensor *bad = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(4, 3, 2)));
    assert_int_equal(hg_svd3(c, bad, &U, &S, &V), -1);
    assert_non_null(strstr(hg_error(), "(..., 3, 3)"));
    assert_null(U);
    hg_tensor *F = OK_PTR(hg_tensor_zeros(a, HG_F32, HG_SHAPE(2, 3, 3)));
    hg_tensor_set(F, 13, NAN);
    assert_null(hg_polar3(c, F, NULL));
    assert_non_null(strstr(hg_error(), "matrix 1"));
    assert_int_equal(hg_svd3(c, NULL, &U, &S, &V), -1);
    assert_null(hg_polar3(c, NULL, NULL));
    /* a single (3, 3) matrix is a batch of one */
    hg_tensor *one = OK_PTR(hg_tensor_zeros(a, HG_F64, HG_SHAPE(3, 3)));
    OK_INT(hg_svd3(c, one, &U, &S, &V));
    assert_int_equal(S->ndim, 1);
    assert_int_equal(S->shape[0], 3);
    hg_ctx_free(c);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_kernel_special_matrices),
        cmocka_unit_test(test_fixture_parity),
        cmocka_unit_test(test_svd_gradcheck_distinct),
        cmocka_unit_test(test_polar_backward_matches_general),
        cmocka_unit_test(test_svd_gradcheck_nearly_repeated),
        cmocka_unit_test(test_svd_repeated_values),
        cmocka_unit_test(test_svd_errors),
    };
    return cmocka_run_group_tests_name("losses_svd3", tests, NULL, NULL);
}
