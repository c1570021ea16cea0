/* Tet meshes from hexes, the deformation gradient (Eq. 6), ARAP (Eq. 7), weighted ARAP (Eq. 8).
 *
 * Node gradients are gathered, not scattered: each tet writes its four corner gradients to its
 * own slot (in parallel), then each node sums the slots of its incident (tet, corner) pairs
 * (CSR built once with the rest shape), also in parallel and in a fixed order, so the result is
 * deterministic whatever the thread count. */
#include "losses.h"
#include "svd3_kernel.h"
#include "tet_grad.h"
#include "tensor/geom3.h"
#include "tensor/op.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- hex -> tets ------------------------------------------------------------------------ */

void hg_hex_to_tets(const int64_t *hexes, int64_t n_hex, int64_t *tets) {
    static const int split[6][4] = {{0, 1, 2, 6}, {0, 2, 3, 6}, {0, 3, 7, 6},
                                    {0, 7, 4, 6}, {0, 4, 5, 6}, {0, 5, 1, 6}};
    for (int64_t h = 0; h < n_hex; h++)
        for (int k = 0; k < 6; k++)
            for (int j = 0; j < 4; j++) tets[24 * h + 4 * k + j] = hexes[8 * h + split[k][j]];
}

/* ---- rest shape ------------------------------------------------------------------------- */

hg_tet_rest *hg_tet_rest_new(hg_arena *a, const double *rest_nodes, int64_t n_nodes,
                             const int64_t *tets, int64_t n_tets) {
    if (!a || !rest_nodes || !tets) { hg_fail("hg_tet_rest_new: NULL argument"); return NULL; }
    if (n_nodes < 4 || n_tets < 1) {
        hg_fail("hg_tet_rest_new: need >= 4 nodes and >= 1 tet (got %lld, %lld)", (long long)n_nodes,
                (long long)n_tets);
        return NULL;
    }
    hg_tet_rest *r = hg_arena_calloc(a, sizeof *r);
    if (!r) return NULL;
    r->n_nodes = n_nodes;
    r->n_tets = n_tets;
    r->tets = hg_arena_alloc(a, sizeof(int64_t) * 4 * (size_t)n_tets);
    r->dm_inv = hg_arena_alloc(a, sizeof(double) * 9 * (size_t)n_tets);
    r->dm_inv_f32 = hg_arena_alloc(a, sizeof(float) * 9 * (size_t)n_tets);
    r->volume = hg_arena_alloc(a, sizeof(double) * (size_t)n_tets);
    r->node_start = hg_arena_calloc(a, sizeof(int64_t) * ((size_t)n_nodes + 1));
    r->node_inc = hg_arena_alloc(a, sizeof(int64_t) * 4 * (size_t)n_tets);
    if (!r->tets || !r->dm_inv || !r->dm_inv_f32 || !r->volume || !r->node_start || !r->node_inc) return NULL;
    for (int64_t t = 0; t < n_tets; t++) {
        const int64_t *tv = tets + 4 * t;
        for (int k = 0; k < 4; k++)
            if (tv[k] < 0 || tv[k] >= n_nodes) {
                hg_fail("hg_tet_rest_new: tet %lld has node index %lld outside [0, %lld)", (long long)t,
                        (long long)tv[k], (long long)n_nodes);
                return NULL;
            }
        const double *x0 = rest_nodes + 3 * tv[0];
        double Dm[9], longest = 0;
        for (int k = 0; k < 3; k++) {         /* column k = x_{k+1} - x_0 */
            const double *xk = rest_nodes + 3 * tv[k + 1];
            double len2 = 0;
            for (int i = 0; i < 3; i++) {
                Dm[3 * i + k] = xk[i] - x0[i];
                len2 += Dm[3 * i + k] * Dm[3 * i + k];
            }
            longest = fmax(longest, sqrt(len2));
        }
        double d = hg_det3(Dm);
        if (!(fabs(d) > 1e-12 * longest * longest * longest)) {
            hg_fail("hg_tet_rest_new: rest tet %lld is degenerate (det Dm = %g)", (long long)t, d);
            return NULL;
        }
        hg_inv3(Dm, d, r->dm_inv + 9 * t);
        for (int k = 0; k < 9; k++) r->dm_inv_f32[9 * t + k] = (float)r->dm_inv[9 * t + k];
        r->volume[t] = d / 6;
        memcpy(r->tets + 4 * t, tv, sizeof(int64_t) * 4);
    }
    /* CSR: node -> (tet, corner), in increasing tet order */
    for (int64_t i = 0; i < 4 * n_tets; i++) r->node_start[tets[i] + 1]++;
    for (int64_t v = 0; v < n_nodes; v++) r->node_start[v + 1] += r->node_start[v];
    int64_t *fill = malloc(sizeof(int64_t) * (size_t)n_nodes);   /* temporary cursor per node */
    if (!fill) { hg_fail("hg_tet_rest_new: out of memory"); return NULL; }
    memcpy(fill, r->node_start, sizeof(int64_t) * (size_t)n_nodes);
    for (int64_t i = 0; i < 4 * n_tets; i++) r->node_inc[fill[tets[i]]++] = i;
    free(fill);
    return r;
}

int64_t hg_tet_rest_update(hg_tet_rest *r, const double *nodes, const unsigned char *which) {
    int64_t changed = 0;
    for (int64_t t = 0; t < r->n_tets; t++) {
        if (which && !which[t]) continue;
        const int64_t *tv = r->tets + 4 * t;
        double Dm[9], longest = 0;
        for (int k = 0; k < 3; k++) {
            double len2 = 0;
            for (int i = 0; i < 3; i++) {
                Dm[3 * i + k] = nodes[3 * tv[k + 1] + i] - nodes[3 * tv[0] + i];
                len2 += Dm[3 * i + k] * Dm[3 * i + k];
            }
            longest = fmax(longest, sqrt(len2));
        }
        double d = hg_det3(Dm);
        if (!(d > 1e-6 * longest * longest * longest)) continue;   /* inverted or nearly flat there */
        hg_inv3(Dm, d, r->dm_inv + 9 * t);
        for (int k = 0; k < 9; k++) r->dm_inv_f32[9 * t + k] = (float)r->dm_inv[9 * t + k];
        r->volume[t] = d / 6;
        changed++;
    }
    return changed;
}

/* ---- deformation gradient (Eq. 6) ------------------------------------------------------- */

typedef struct defgrad_node { const hg_tet_rest *rest; } defgrad_node;

/* X (V,3) -> F (T,3,3) */
hg_tensor *hg_deformation_gradient(hg_ctx *c, hg_tensor *X, const hg_tet_rest *rest) {
    if (!X) return NULL;
    if (hg_tet_check_nodes("hg_deformation_gradient", X, rest)) return NULL;
    int64_t T = rest->n_tets;
    hg_tensor *F = hg_out(c, X->dtype, HG_SHAPE(T, 3, 3));
    if (!F) return NULL;
    HG_DISPATCH(X->dtype, {
        const real *x = X->data;
        real *f = F->data;
        _Pragma("omp parallel for schedule(static) if (T > 4096)")
        for (int64_t t = 0; t < T; t++) {
            const int64_t *tv = rest->tets + 4 * t;
            const double *dmi = rest->dm_inv + 9 * t;
            double Ds[9];
            for (int k = 0; k < 3; k++)
                for (int i = 0; i < 3; i++) Ds[3 * i + k] = (double)x[3 * tv[k + 1] + i] - x[3 * tv[0] + i];
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    f[9 * t + 3 * i + j] = (real)(Ds[3 * i] * dmi[j] + Ds[3 * i + 1] * dmi[3 + j] + Ds[3 * i + 2] * dmi[6 + j]);
        }
    });
    defgrad_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    p->rest = rest;
    return hg_record(c, HG_OP_DEFORM_GRAD, F, 1, &X, p);
}

void hg_deformation_gradient_backward(hg_ctx *c, hg_node *n) {
    const hg_tet_rest *rest = ((const defgrad_node *)n->params)->rest;
    hg_tensor *X = n->in[0], *gX = hg_grad(c, X);
    if (!gX) return;
    int64_t T = rest->n_tets;
    size_t mark = hg_arena_mark(c->scratch);
    HG_DISPATCH(X->dtype, {
        real *corner = hg_arena_alloc(c->scratch, sizeof(real) * 12 * (size_t)T);
        if (!corner) return;
        const real *g = n->out->grad->data;
        _Pragma("omp parallel for schedule(static) if (T > 4096)")
        for (int64_t t = 0; t < T; t++) {
            double gf[9], out[12];
            for (int k = 0; k < 9; k++) gf[k] = g[9 * t + k];
            CORNERS_FROM_GF(gf, rest->dm_inv + 9 * t, out);
            for (int k = 0; k < 12; k++) corner[12 * t + k] = (real)out[k];
        }
        real *gx = gX->data;
        GATHER_NODES(real, rest, corner, gx);
    });
    hg_arena_release(c->scratch, mark);
}

/* ---- ARAP, fused (Eq. 7) ---------------------------------------------------------------- */

typedef struct arap_node {
    const hg_tet_rest *rest;
    const void *G;          /* (T, 9) 2 (F - R), in X's dtype */
} arap_node;

/* One block of W tets, lane-contiguous: gather X, F = Ds Dm^-1, SVD, R = U V^T,
 * psi = ||F - R||^2 (summed into the return value), G = 2 (F - R) if G != NULL. */
#define ARAP_BLOCK(NAME, real, W, KERNEL)                                                   \
    HG_SIMD_CLONES static double NAME(int64_t T, const real *x, const int64_t *tets,        \
                                      const real *dminv, real *G) {                         \
        int64_t nblk = (T + W - 1) / W;                                                     \
        double part[HG_SUM_CHUNKS] = {0}; /* fixed chunks of blocks: see HG_DET_SUM */      \
        _Pragma("omp parallel for schedule(static) if (T > 2048)")                          \
        for (int chunk = 0; chunk < HG_SUM_CHUNKS; chunk++)                                 \
        for (int64_t blk = hg_chunk_begin(nblk, chunk); blk < hg_chunk_begin(nblk, chunk + 1); blk++) { \
            real f[9 * W], u[9 * W], sv[3 * W], v[9 * W], psi[W];                           \
            int64_t t0 = blk * W;                                                           \
            int nl = T - t0 < W ? (int)(T - t0) : W;                                        \
            for (int l = 0; l < W; l++) {                                                   \
                if (l >= nl) { for (int k = 0; k < 9; k++) f[k * W + l] = 0; continue; }    \
                const int64_t *tv = tets + 4 * (t0 + l);                                    \
                const real *x0 = x + 3 * tv[0], *m = dminv + 9 * (t0 + l);                  \
                real ds[9];                                                                 \
                for (int k = 0; k < 3; k++) {                                               \
                    const real *xk = x + 3 * tv[k + 1];                                     \
                    for (int i = 0; i < 3; i++) ds[3 * i + k] = xk[i] - x0[i];              \
                }                                                                           \
                for (int i = 0; i < 3; i++)                                                 \
                    for (int j = 0; j < 3; j++)                                             \
                        f[(3 * i + j) * W + l] = ds[3 * i] * m[j] + ds[3 * i + 1] * m[3 + j] + \
                                                 ds[3 * i + 2] * m[6 + j];                  \
            }                                                                               \
            _Pragma("omp simd")                                                             \
            for (int l = 0; l < W; l++) {                                                   \
                KERNEL(f + l, u + l, sv + l, v + l, W);                                     \
                real acc = 0;                                                               \
                for (int i = 0; i < 3; i++)                                                 \
                    for (int j = 0; j < 3; j++) {                                           \
                        real r = u[(3 * i) * W + l] * v[(3 * j) * W + l] +                  \
                                 u[(3 * i + 1) * W + l] * v[(3 * j + 1) * W + l] +          \
                                 u[(3 * i + 2) * W + l] * v[(3 * j + 2) * W + l];           \
                        real d = f[(3 * i + j) * W + l] - r;                                \
                        f[(3 * i + j) * W + l] = d; /* F_ij is not read again: keep F - R there */ \
                        acc += d * d;                                                       \
                    }                                                                       \
                psi[l] = acc;                                                               \
            }                                                                               \
            for (int l = 0; l < nl; l++) part[chunk] += psi[l];                             \
            if (G)                                                                          \
                for (int l = 0; l < nl; l++)                                                \
                    for (int k = 0; k < 9; k++) G[9 * (t0 + l) + k] = 2 * f[k * W + l];     \
        }                                                                                   \
        double total = 0;                                                                   \
        for (int chunk = 0; chunk < HG_SUM_CHUNKS; chunk++) total += part[chunk];           \
        return total;                                                                       \
    }
ARAP_BLOCK(arap_block_f32, float, SVD3_W32, svd3_kernel_f32)
ARAP_BLOCK(arap_block_f64, double, SVD3_W64, svd3_kernel_f64)

hg_tensor *hg_arap(hg_ctx *c, hg_tensor *X, const hg_tet_rest *rest) {
    if (!X) return NULL;
    if (hg_tet_check_nodes("hg_arap", X, rest)) return NULL;
    int64_t T = rest->n_tets;
    bool keep = c->grad_enabled && X->requires_grad;
    hg_tensor *out = hg_out(c, X->dtype, 0, NULL);
    void *G = keep ? hg_alloc(c, hg_dtype_size(X->dtype) * 9 * (size_t)T) : NULL;
    if (!out || (keep && !G)) return NULL;
    double total = X->dtype == HG_F32 ? arap_block_f32(T, X->data, rest->tets, rest->dm_inv_f32, G)
                                      : arap_block_f64(T, X->data, rest->tets, rest->dm_inv, G);
    hg_tensor_set(out, 0, total / (double)T);
    arap_node *p = NULL;
    if (keep) {
        p = hg_alloc(c, sizeof *p);
        if (!p) return NULL;
        *p = (arap_node){rest, G};
    }
    return hg_record(c, HG_OP_ARAP, out, 1, &X, p);
}

/* The backward of every "mean over tets of f(F_t)" op (ARAP, the validity energy): with G_t
 * = df/dF_t saved by the forward, dL/dF_t = gL G_t / T, then through Ds to the corners (gDs =
 * gF Dm^-T) and gathered per node. */
void hg_tet_mean_backward(hg_ctx *c, hg_node *n, const hg_tet_rest *rest, const void *G_saved) {
    hg_tensor *X = n->in[0], *gX = hg_grad(c, X);
    if (!gX) return;
    int64_t T = rest->n_tets;
    double scale = hg_tensor_get(n->out->grad, 0) / (double)T;
    size_t mark = hg_arena_mark(c->scratch);
    HG_DISPATCH(X->dtype, {
        real *corner = hg_arena_alloc(c->scratch, sizeof(real) * 12 * (size_t)T);
        if (!corner) return;
        const real *G = G_saved;
        _Pragma("omp parallel for schedule(static) if (T > 4096)")
        for (int64_t t = 0; t < T; t++) {
            double gf[9], out[12];
            for (int k = 0; k < 9; k++) gf[k] = scale * G[9 * t + k];
            CORNERS_FROM_GF(gf, rest->dm_inv + 9 * t, out);
            for (int k = 0; k < 12; k++) corner[12 * t + k] = (real)out[k];
        }
        real *gx = gX->data;
        GATHER_NODES(real, rest, corner, gx);
    });
    hg_arena_release(c->scratch, mark);
}

/* L = (1/T) sum_t min_R ||F_t - R||^2: at the minimiser dL/dF_t = 2 (F_t - R_t) / T (the
 * envelope theorem: R's own variation does not contribute at a stationary point), saved as G
 * by the forward. */
void hg_arap_backward(hg_ctx *c, hg_node *n) {
    const arap_node *p = n->params;
    hg_tet_mean_backward(c, n, p->rest, p->G);
}

/* ---- weighted ARAP (Eq. 8) -------------------------------------------------------------- */

typedef struct warap_node { bool alpha_grad; double alpha_c, alpha_o; } warap_node;

static int check_scalar(const char *op, const char *what, const hg_tensor *t, hg_dtype dt) {
    if (t->numel != 1) return hg_fail("%s: %s must have one element, has %lld", op, what, (long long)t->numel);
    if (t->dtype != dt) return hg_fail("%s: %s is %s, the others %s", op, what, hg_dtype_name(t->dtype), hg_dtype_name(dt));
    if (!isfinite(hg_tensor_item(t))) return hg_fail("%s: %s is not finite", op, what);
    return 0;
}

/* alpha_closed = 1 - e^{a_c} / (e^{a_c} + e^{a_o}) = e^{a_o} / (e^{a_c} + e^{a_o}) = sigmoid(a_o - a_c),
 * alpha_open = sigmoid(a_c - a_o) = 1 - alpha_closed. */
hg_tensor *hg_warap(hg_ctx *c, hg_tensor *arap_closed, hg_tensor *arap_open, hg_tensor *acc_closed,
                    hg_tensor *acc_open, bool alpha_grad) {
    if (!arap_closed || !arap_open || !acc_closed || !acc_open) return NULL;
    hg_dtype dt = arap_closed->dtype;
    if (check_scalar("hg_warap", "arap_closed", arap_closed, dt) || check_scalar("hg_warap", "arap_open", arap_open, dt) ||
        check_scalar("hg_warap", "acc_closed", acc_closed, dt) || check_scalar("hg_warap", "acc_open", acc_open, dt))
        return NULL;
    double ac = hg_tensor_item(acc_closed), ao = hg_tensor_item(acc_open);
    double z = ao - ac;
    double alpha_c = z >= 0 ? 1 / (1 + exp(-z)) : exp(z) / (1 + exp(z)); /* stable sigmoid */
    double alpha_o = 1 - alpha_c;
    hg_tensor *out = hg_out(c, dt, 0, NULL);
    if (!out) return NULL;
    hg_tensor_set(out, 0, alpha_c * hg_tensor_item(arap_closed) + alpha_o * hg_tensor_item(arap_open));
    warap_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (warap_node){alpha_grad, alpha_c, alpha_o};
    /* detached alphas: the acc inputs are not part of the graph at all */
    return hg_record(c, HG_OP_WARAP, out, alpha_grad ? 4 : 2,
                     (hg_tensor *[]){arap_closed, arap_open, acc_closed, acc_open}, p);
}

/* dL/d arap_i = alpha_i; with z = a_o - a_c, d alpha_c/dz = alpha_c alpha_o, so
 * dL/d a_o = alpha_c alpha_o (arap_c - arap_o) = -dL/d a_c. */
void hg_warap_backward(hg_ctx *c, hg_node *n) {
    const warap_node *p = n->params;
    double g = hg_tensor_get(n->out->grad, 0);
    hg_tensor *g_ac = hg_grad(c, n->in[0]), *g_ao = hg_grad(c, n->in[1]);
    if (g_ac) hg_tensor_set(g_ac, 0, hg_tensor_get(g_ac, 0) + g * p->alpha_c);
    if (g_ao) hg_tensor_set(g_ao, 0, hg_tensor_get(g_ao, 0) + g * p->alpha_o);
    if (n->n_in < 4) return;
    double dz = g * p->alpha_c * p->alpha_o * (hg_tensor_item(n->in[0]) - hg_tensor_item(n->in[1]));
    hg_tensor *g_cc = hg_grad(c, n->in[2]), *g_co = hg_grad(c, n->in[3]);
    if (g_cc) hg_tensor_set(g_cc, 0, hg_tensor_get(g_cc, 0) - dz);
    if (g_co) hg_tensor_set(g_co, 0, hg_tensor_get(g_co, 0) + dz);
}
