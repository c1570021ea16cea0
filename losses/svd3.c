/* Batched 3x3 SVD and polar decomposition with their backward rules.
 *
 * The kernel (svd3_kernel.h) is instantiated for float and double; the batch is spread over
 * OpenMP threads and each block of 8 or 16 matrices runs as one SIMD loop (the kernel is
 * branch-free), in clones for AVX-512, AVX2 and the baseline, chosen at load time. */
#include "losses.h"
#include "svd3_kernel.h"
#include "tensor/op.h"
#include <math.h>
#include <string.h>

void hg_svd3_f64(const double A[9], double U[9], double s[3], double V[9]) { svd3_kernel_f64(A, U, s, V, 1); }
void hg_svd3_f32(const float A[9], float U[9], float s[3], float V[9]) { svd3_kernel_f32(A, U, s, V, 1); }

/* A (B,3,3) -> U (B,3,3), s (B,3), V (B,3,3). Blocks of W matrices are transposed to
 * lane-contiguous form (element k of lane l at [k W + l]), run as one SIMD loop, and
 * transposed back; a short last block is padded with zero matrices. */
#define SVD3_BATCH(NAME, real, W, KERNEL)                                                   \
    HG_SIMD_CLONES static void NAME(int64_t B, const real *A, real *U, real *s, real *V) {  \
        int64_t nblk = (B + W - 1) / W;                                                     \
        _Pragma("omp parallel for schedule(static) if (B > 4096)")                          \
        for (int64_t blk = 0; blk < nblk; blk++) {                                          \
            real a[9 * W], u[9 * W], sv[3 * W], v[9 * W];                                   \
            int64_t b0 = blk * W;                                                           \
            int nl = B - b0 < W ? (int)(B - b0) : W;                                        \
            for (int l = 0; l < W; l++)                                                     \
                for (int k = 0; k < 9; k++) a[k * W + l] = l < nl ? A[9 * (b0 + l) + k] : 0; \
            _Pragma("omp simd")                                                             \
            for (int l = 0; l < W; l++) KERNEL(a + l, u + l, sv + l, v + l, W);             \
            for (int l = 0; l < nl; l++) {                                                  \
                for (int k = 0; k < 9; k++) {                                               \
                    U[9 * (b0 + l) + k] = u[k * W + l];                                     \
                    V[9 * (b0 + l) + k] = v[k * W + l];                                     \
                }                                                                           \
                for (int k = 0; k < 3; k++) s[3 * (b0 + l) + k] = sv[k * W + l];            \
            }                                                                               \
        }                                                                                   \
    }
SVD3_BATCH(svd3_batch_f32, float, SVD3_W32, svd3_kernel_f32)
SVD3_BATCH(svd3_batch_f64, double, SVD3_W64, svd3_kernel_f64)

/* ---- shared checks ------------------------------------------------------------------- */

static int64_t check_mat3(const char *op, const hg_tensor *F) {
    char sh[96];
    if (F->ndim < 2 || F->shape[F->ndim - 1] != 3 || F->shape[F->ndim - 2] != 3) {
        hg_fail("%s: F must have shape (..., 3, 3), got %s", op, hg_tensor_shape_str(F, sh, sizeof sh));
        return -1;
    }
    int64_t B = F->numel / 9;
    HG_DISPATCH(F->dtype, {
        const real *f = F->data;
        for (int64_t i = 0; i < F->numel; i++)
            if (!isfinite(f[i])) {
                hg_fail("%s: F has a non-finite entry (%g) in matrix %lld", op, (double)f[i],
                        (long long)(i / 9));
                return -1;
            }
    });
    return B;
}

/* The guarded reciprocal x / (x^2 + eps): 1/x away from 0, finite (0 at x = 0) near it
 * (eps = 0 happens for F = 0: then every term is 0). */
static inline double guarded_inv(double x, double eps) {
    double den = x * x + eps;
    return den > 0 ? x / den : 0;
}

/* ---- SVD as an op ---------------------------------------------------------------------- */

/* One node per output (U, S, V), all of the same op: the backward formula is linear in
 * (gU, gS, gV), so each node adds its own term and together they give the whole rule. */
typedef struct svd3_node {
    int which;              /* 0: this node's output is U, 1: S, 2: V */
    const hg_tensor *U, *S, *V;
} svd3_node;

int hg_svd3(hg_ctx *c, hg_tensor *F, hg_tensor **U, hg_tensor **S, hg_tensor **V) {
    if (U) *U = NULL;
    if (S) *S = NULL;
    if (V) *V = NULL;
    if (!F) return -1;
    if (!U || !S || !V) return hg_fail("hg_svd3: U, S and V output pointers are required");
    int64_t B = check_mat3("hg_svd3", F);
    if (B < 0) return -1;
    int64_t sshape[HG_MAX_DIMS];
    for (int i = 0; i < F->ndim - 1; i++) sshape[i] = F->shape[i];
    sshape[F->ndim - 2] = 3;
    hg_tensor *u = hg_out(c, F->dtype, F->ndim, F->shape), *v = hg_out(c, F->dtype, F->ndim, F->shape);
    hg_tensor *s = hg_out(c, F->dtype, F->ndim - 1, sshape);
    if (!u || !v || !s) return -1;
    if (F->dtype == HG_F32) svd3_batch_f32(B, F->data, u->data, s->data, v->data);
    else svd3_batch_f64(B, F->data, u->data, s->data, v->data);

    hg_tensor *outs[3] = {u, s, v};
    for (int w = 0; w < 3; w++) {
        svd3_node *p = NULL;
        if (c->grad_enabled && F->requires_grad) {
            p = hg_alloc(c, sizeof *p);
            if (!p) return -1;
            *p = (svd3_node){w, u, s, v};
        }
        if (!hg_record(c, HG_OP_SVD3, outs[w], 1, &F, p)) return -1;
    }
    *U = u; *S = s; *V = v;
    return 0;
}

/* Derivation (F = U diag(s) V^T, P = U^T dF V, Omega_U = U^T dU, Omega_V = V^T dV skew):
 *   P = Omega_U diag(s) + diag(ds) - diag(s) Omega_V, so ds_j = P_jj and for j != k
 *   Omega_U,jk = (P_jk s_k + P_kj s_j) / E_jk,  Omega_V,jk = (P_jk s_j + P_kj s_k) / E_jk,
 *   E_jk = s_k^2 - s_j^2. With M = U^T gU, N = V^T gV, collecting the coefficient of P_jk:
 *   gP_jk = (M_jk - M_kj) s_k / E_jk + s_j (N_jk - N_kj) / E_jk,  gP_jj = gS_j,
 *   and gF = U gP V^T. */
void hg_svd3_backward(hg_ctx *c, hg_node *n) {
    const svd3_node *p = n->params;
    hg_tensor *F = n->in[0], *gF = hg_grad(c, F);
    if (!gF) return;
    int64_t B = F->numel / 9;
    int which = p->which;
    HG_DISPATCH(F->dtype, {
        const real *Ud = p->U->data, *Sd = p->S->data, *Vd = p->V->data, *g = n->out->grad->data;
        real *gf = gF->data;
        const double guard = F->dtype == HG_F64 ? HG_SVD3_GUARD_F64 : HG_SVD3_GUARD_F32;
_Pragma("omp parallel for schedule(static) if (B > 4096)")
        for (int64_t b = 0; b < B; b++) {
            const real *u = Ud + 9 * b, *v = Vd + 9 * b, *s = Sd + 3 * b;
            double gP[9] = {0};
            if (which == 1) {
                const real *gs = g + 3 * b;
                gP[0] = gs[0]; gP[4] = gs[1]; gP[8] = gs[2];
            } else {
                const real *gm = g + 9 * b;   /* gU or gV */
                const real *Q = which == 0 ? u : v;
                double M[9];                  /* Q^T gQ */
                for (int j = 0; j < 3; j++)
                    for (int k = 0; k < 3; k++)
                        M[3 * j + k] = (double)Q[j] * gm[k] + (double)Q[3 + j] * gm[3 + k] +
                                       (double)Q[6 + j] * gm[6 + k];
                double smax = fmax(fabs((double)s[0]), fmax(fabs((double)s[1]), fabs((double)s[2])));
                double eps = guard * smax * smax;
                eps *= eps;
                for (int j = 0; j < 3; j++)
                    for (int k = 0; k < 3; k++) {
                        if (j == k) continue;
                        double E = (double)s[k] * s[k] - (double)s[j] * s[j];
                        double skew = (M[3 * j + k] - M[3 * k + j]) * guarded_inv(E, eps);
                        gP[3 * j + k] = which == 0 ? skew * s[k] : s[j] * skew;
                    }
            }
            /* gF += U gP V^T */
            double T[9];
            for (int i = 0; i < 3; i++)
                for (int k = 0; k < 3; k++)
                    T[3 * i + k] = u[3 * i] * gP[k] + u[3 * i + 1] * gP[3 + k] + u[3 * i + 2] * gP[6 + k];
            real *o = gf + 9 * b;
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    o[3 * i + j] += (real)(T[3 * i] * v[3 * j] + T[3 * i + 1] * v[3 * j + 1] +
                                           T[3 * i + 2] * v[3 * j + 2]);
        }
    });
}

/* ---- polar decomposition as an op ------------------------------------------------------ */

typedef struct polar3_node {
    int which;              /* 0: this node's output is R, 1: S_mat */
    const hg_tensor *R;
    const void *U, *s, *V;  /* the SVD, in F's dtype: (B,9), (B,3), (B,9) */
} polar3_node;

hg_tensor *hg_polar3(hg_ctx *c, hg_tensor *F, hg_tensor **S_mat) {
    if (S_mat) *S_mat = NULL;
    if (!F) return NULL;
    int64_t B = check_mat3("hg_polar3", F);
    if (B < 0) return NULL;
    bool keep = c->grad_enabled && F->requires_grad;
    size_t es = hg_dtype_size(F->dtype), mark = hg_arena_mark(c->scratch);
    hg_arena *where = keep ? c->step : c->scratch;
    void *U = hg_arena_alloc(where, (size_t)B * 9 * es), *V = hg_arena_alloc(where, (size_t)B * 9 * es);
    void *s = hg_arena_alloc(where, (size_t)B * 3 * es);
    hg_tensor *R = hg_out(c, F->dtype, F->ndim, F->shape);
    hg_tensor *Sm = S_mat ? hg_out(c, F->dtype, F->ndim, F->shape) : NULL;
    if (!U || !V || !s || !R || (S_mat && !Sm)) { hg_arena_release(c->scratch, mark); return NULL; }
    if (F->dtype == HG_F32) svd3_batch_f32(B, F->data, U, s, V);
    else svd3_batch_f64(B, F->data, U, s, V);
    /* R = U V^T, S_mat = V diag(s) V^T */
    HG_DISPATCH(F->dtype, {
        const real *Ud = U, *Vd = V, *sd = s;
        real *Rd = R->data, *Sd = Sm ? Sm->data : NULL;
_Pragma("omp parallel for schedule(static) if (B > 4096)")
        for (int64_t b = 0; b < B; b++) {
            const real *u = Ud + 9 * b, *v = Vd + 9 * b, *sv = sd + 3 * b;
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++) {
                    Rd[9 * b + 3 * i + j] = u[3 * i] * v[3 * j] + u[3 * i + 1] * v[3 * j + 1] + u[3 * i + 2] * v[3 * j + 2];
                    if (Sd)
                        Sd[9 * b + 3 * i + j] = v[3 * i] * sv[0] * v[3 * j] + v[3 * i + 1] * sv[1] * v[3 * j + 1] +
                                                v[3 * i + 2] * sv[2] * v[3 * j + 2];
                }
        }
    });
    if (!keep) {
        hg_arena_release(c->scratch, mark);
        if (S_mat) *S_mat = Sm;
        return R;
    }
    hg_tensor *outs[2] = {R, Sm};
    for (int w = 0; w < (Sm ? 2 : 1); w++) {
        polar3_node *p = hg_alloc(c, sizeof *p);
        if (!p) return NULL;
        *p = (polar3_node){w, R, U, s, V};
        if (!hg_record(c, HG_OP_POLAR3, outs[w], 1, &F, p)) return NULL;
    }
    if (S_mat) *S_mat = Sm;
    return R;
}

/* Derivation: dR = dU V^T + U dV^T = U (Omega_U - Omega_V) V^T, and from the SVD rule
 *   (Omega_U - Omega_V)_jk = [P_jk (s_k - s_j) - P_kj (s_k - s_j)] / (s_k^2 - s_j^2)
 *                          = (P_jk - P_kj) / (s_j + s_k):
 * the repeated-value singularity cancels. So for a gradient G of R, with M = U^T G V:
 *   gP_jk = (M_jk - M_kj) / (s_j + s_k) (j != k), gP_jj = 0, gF = U gP V^T.
 * S_mat = V diag(s) V^T = R^T F, so dS = dR^T F + R^T dF: gF += R gS, and gR += F gS^T. */
void hg_polar3_backward(hg_ctx *c, hg_node *n) {
    const polar3_node *p = n->params;
    hg_tensor *F = n->in[0], *gF = hg_grad(c, F);
    if (!gF) return;
    int64_t B = F->numel / 9;
    int which = p->which;
    HG_DISPATCH(F->dtype, {
        const real *Ud = p->U, *Vd = p->V, *sd = p->s, *Rd = p->R->data, *Fd = F->data;
        const real *g = n->out->grad->data;
        real *gf = gF->data;
        const double guard = F->dtype == HG_F64 ? HG_SVD3_GUARD_F64 : HG_SVD3_GUARD_F32;
_Pragma("omp parallel for schedule(static) if (B > 4096)")
        for (int64_t b = 0; b < B; b++) {
            const real *u = Ud + 9 * b, *v = Vd + 9 * b, *s = sd + 3 * b, *gb = g + 9 * b;
            const real *r = Rd + 9 * b, *f = Fd + 9 * b;
            double G[9], direct[9] = {0};
            if (which == 0) {
                for (int k = 0; k < 9; k++) G[k] = gb[k];
            } else {
                for (int i = 0; i < 3; i++)
                    for (int j = 0; j < 3; j++) {
                        /* G = F gS^T, direct = R gS */
                        G[3 * i + j] = (double)f[3 * i] * gb[3 * j] + (double)f[3 * i + 1] * gb[3 * j + 1] +
                                       (double)f[3 * i + 2] * gb[3 * j + 2];
                        direct[3 * i + j] = (double)r[3 * i] * gb[j] + (double)r[3 * i + 1] * gb[3 + j] +
                                            (double)r[3 * i + 2] * gb[6 + j];
                    }
            }
            double T[9], M[9], gP[9] = {0};
            for (int i = 0; i < 3; i++)     /* T = U^T G */
                for (int k = 0; k < 3; k++)
                    T[3 * i + k] = u[i] * G[k] + u[3 + i] * G[3 + k] + u[6 + i] * G[6 + k];
            for (int i = 0; i < 3; i++)     /* M = T V */
                for (int k = 0; k < 3; k++)
                    M[3 * i + k] = T[3 * i] * v[k] + T[3 * i + 1] * v[3 + k] + T[3 * i + 2] * v[6 + k];
            double smax = fmax(fabs((double)s[0]), fmax(fabs((double)s[1]), fabs((double)s[2])));
            double eps = guard * smax;
            eps *= eps;
            for (int j = 0; j < 3; j++)
                for (int k = 0; k < 3; k++)
                    if (j != k) gP[3 * j + k] = (M[3 * j + k] - M[3 * k + j]) * guarded_inv((double)s[j] + s[k], eps);
            for (int i = 0; i < 3; i++)     /* T = U gP */
                for (int k = 0; k < 3; k++)
                    T[3 * i + k] = u[3 * i] * gP[k] + u[3 * i + 1] * gP[3 + k] + u[3 * i + 2] * gP[6 + k];
            real *o = gf + 9 * b;
            for (int i = 0; i < 3; i++)     /* gF += T V^T + direct */
                for (int j = 0; j < 3; j++)
                    o[3 * i + j] += (real)(T[3 * i] * v[3 * j] + T[3 * i + 1] * v[3 * j + 1] +
                                           T[3 * i + 2] * v[3 * j + 2] + direct[3 * i + j]);
        }
    });
}
