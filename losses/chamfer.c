/* Chamfer distance (Eq. 4, with pytorch3d.loss.chamfer_distance's options) and the Hausdorff
 * distance (evaluation metric).
 *
 * Forward: per batch item, nearest neighbours both ways with the exact k-d tree (knn.c).
 * Backward: the nearest-neighbour assignment is piecewise constant, so d(x_i, y_j*) is
 * differentiated with j* fixed: squared: 2 (x_i - y_j*) to x_i and the negative to y_j*;
 * euclidean: (x_i - y_j*) / |x_i - y_j*| (0 at coincident points, the subgradient torch's
 * norm uses). */
#include "losses.h"
#include "tensor/op.h"
#include <math.h>
#include <string.h>

typedef struct chamfer_node {
    hg_chamfer_opts o;
    int64_t N, P1, P2;
    int64_t *nn_x, *nn_y;   /* (N, P1), (N, P2); nn_y NULL if single_directional */
} chamfer_node;

static int cloud_shape(const char *what, const hg_tensor *t, int64_t *N, int64_t *P) {
    char sh[96];
    if (t->ndim == 2 && t->shape[1] == 3) { *N = 1; *P = t->shape[0]; }
    else if (t->ndim == 3 && t->shape[2] == 3) { *N = t->shape[0]; *P = t->shape[1]; }
    else return hg_fail("hg_chamfer: %s must be (N, P, 3) or (P, 3), got %s", what, hg_tensor_shape_str(t, sh, sizeof sh));
    if (*P < 1 || *N < 1) return hg_fail("hg_chamfer: %s is an empty point cloud %s", what, hg_tensor_shape_str(t, sh, sizeof sh));
    HG_DISPATCH(t->dtype, {
        const real *d = t->data;
        for (int64_t i = 0; i < t->numel; i++)
            if (!isfinite(d[i]))
                return hg_fail("hg_chamfer: %s has a non-finite coordinate (point %lld)", what, (long long)(i / 3));
    });
    return 0;
}

/* copy cloud n of t (dtype) into double (P, 3) */
static void to_double(const hg_tensor *t, int64_t n, int64_t P, double *out) {
    HG_DISPATCH(t->dtype, {
        const real *d = (const real *)t->data + 3 * P * n;
        for (int64_t i = 0; i < 3 * P; i++) out[i] = d[i];
    });
}

hg_tensor *hg_chamfer(hg_ctx *c, hg_tensor *x, hg_tensor *y, const hg_chamfer_opts *opts) {
    if (!x || !y) return NULL;
    hg_chamfer_opts o = opts ? *opts : (hg_chamfer_opts){0};
    int64_t N, P1, N2, P2;
    if (cloud_shape("x", x, &N, &P1) || cloud_shape("y", y, &N2, &P2)) return NULL;
    if (x->dtype != y->dtype) { hg_fail("hg_chamfer: x is %s, y is %s", hg_dtype_name(x->dtype), hg_dtype_name(y->dtype)); return NULL; }
    if (x->ndim != y->ndim || N != N2) { hg_fail("hg_chamfer: x has %lld clouds, y %lld (same batch and rank needed)", (long long)N, (long long)N2); return NULL; }
    if (o.point_reduction != HG_REDUCE_MEAN && o.point_reduction != HG_REDUCE_SUM) { hg_fail("hg_chamfer: point_reduction must be MEAN or SUM"); return NULL; }
    if ((unsigned)o.batch_reduction > HG_REDUCE_NONE) { hg_fail("hg_chamfer: unknown batch_reduction %d", (int)o.batch_reduction); return NULL; }

    bool keep = c->grad_enabled && (x->requires_grad || y->requires_grad);
    hg_arena *where = keep ? c->step : c->scratch;
    size_t mark = hg_arena_mark(c->scratch);
    int64_t *nn_x = hg_arena_alloc(where, sizeof(int64_t) * (size_t)(N * P1));
    int64_t *nn_y = o.single_directional ? NULL : hg_arena_alloc(where, sizeof(int64_t) * (size_t)(N * P2));
    double *xd = hg_arena_alloc(c->scratch, sizeof(double) * 3 * (size_t)P1);
    double *yd = hg_arena_alloc(c->scratch, sizeof(double) * 3 * (size_t)P2);
    double *dx = hg_arena_alloc(c->scratch, sizeof(double) * (size_t)P1);
    double *dy = hg_arena_alloc(c->scratch, sizeof(double) * (size_t)P2);
    hg_tensor *out = o.batch_reduction == HG_REDUCE_NONE ? hg_out(c, x->dtype, HG_SHAPE(N)) : hg_out(c, x->dtype, 0, NULL);
    if (!nn_x || (!o.single_directional && !nn_y) || !xd || !yd || !dx || !dy || !out) goto fail;

    double total = 0;
    for (int64_t n = 0; n < N; n++) {
        to_double(x, n, P1, xd);
        to_double(y, n, P2, yd);
        if (o.single_directional ? hg_nearest(c->scratch, yd, P2, xd, P1, nn_x + n * P1, dx)
                                 : hg_nearest2(c->scratch, xd, P1, yd, P2, nn_x + n * P1, dx, nn_y + n * P2, dy))
            goto fail;
        double cx = 0, cy = 0;
        for (int64_t i = 0; i < P1; i++) cx += o.euclidean ? sqrt(dx[i]) : dx[i];
        if (!o.single_directional)
            for (int64_t j = 0; j < P2; j++) cy += o.euclidean ? sqrt(dy[j]) : dy[j];
        if (o.point_reduction == HG_REDUCE_MEAN) { cx /= (double)P1; cy /= (double)P2; }
        if (o.batch_reduction == HG_REDUCE_NONE) hg_tensor_set(out, n, cx + cy);
        total += cx + cy;
    }
    if (o.batch_reduction == HG_REDUCE_MEAN) total /= (double)N;
    if (o.batch_reduction != HG_REDUCE_NONE) hg_tensor_set(out, 0, total);
    if (o.nn_x) memcpy(o.nn_x, nn_x, sizeof(int64_t) * (size_t)(N * P1));
    if (o.nn_y && nn_y) memcpy(o.nn_y, nn_y, sizeof(int64_t) * (size_t)(N * P2));
    hg_arena_release(c->scratch, mark);
    if (!keep) return out;
    chamfer_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (chamfer_node){o, N, P1, P2, nn_x, nn_y};
    return hg_record(c, HG_OP_CHAMFER, out, 2, (hg_tensor *[]){x, y}, p);
fail:
    hg_arena_release(c->scratch, mark);
    return NULL;
}

/* One direction a -> b: term_i = d(a_i, b_{nn_i}) scaled by w: dterm/da_i = w g(a_i - b_nn),
 * dterm/db_nn = -w g(a_i - b_nn), g(e) = 2e (squared) or e/|e| (euclidean). The a-side is
 * written in parallel (one i each); the b-side scatters (several i may share a nearest) and
 * runs serially. (Each point costs a few flops: only very large clouds are worth a parallel
 * region.) */
#define CHAMFER_DIRECTION(real, A, B, ga, gb, P_a, P_b, nn, w, euclid)                      \
    do {                                                                                    \
        const real *a_ = (A), *b_ = (B);                                                    \
        real *ga_ = (ga), *gb_ = (gb);                                                      \
        const int64_t *nn_ = (nn);                                                          \
        const int64_t na_ = (P_a);                                                          \
        if (ga_) {                                                                          \
            _Pragma("omp parallel for schedule(static) if (na_ > (1 << 18))")             \
            for (int64_t i = 0; i < na_; i++) {                                           \
                const real *ai = a_ + 3 * i, *bj = b_ + 3 * nn_[i];                         \
                double e0 = (double)ai[0] - bj[0], e1 = (double)ai[1] - bj[1], e2 = (double)ai[2] - bj[2]; \
                double f = chamfer_factor(e0, e1, e2, (w), (euclid));                       \
                ga_[3 * i] += (real)(f * e0); ga_[3 * i + 1] += (real)(f * e1);             \
                ga_[3 * i + 2] += (real)(f * e2);                                           \
            }                                                                               \
        }                                                                                   \
        if (gb_)                                                                            \
            for (int64_t i = 0; i < na_; i++) {                                           \
                const real *ai = a_ + 3 * i;                                                \
                real *gbj = gb_ + 3 * nn_[i];                                               \
                const real *bj = b_ + 3 * nn_[i];                                           \
                double e0 = (double)ai[0] - bj[0], e1 = (double)ai[1] - bj[1], e2 = (double)ai[2] - bj[2]; \
                double f = chamfer_factor(e0, e1, e2, (w), (euclid));                       \
                gbj[0] -= (real)(f * e0); gbj[1] -= (real)(f * e1); gbj[2] -= (real)(f * e2); \
            }                                                                               \
        (void)(P_b);                                                                        \
    } while (0)

static inline double chamfer_factor(double e0, double e1, double e2, double w, bool euclid) {
    if (!euclid) return 2 * w;
    double len = sqrt(e0 * e0 + e1 * e1 + e2 * e2);
    return len > 0 ? w / len : 0;
}

void hg_chamfer_backward(hg_ctx *c, hg_node *n) {
    const chamfer_node *p = n->params;
    hg_tensor *x = n->in[0], *y = n->in[1];
    hg_tensor *gx = hg_grad(c, x), *gy = hg_grad(c, y);
    int64_t N = p->N, P1 = p->P1, P2 = p->P2;
    bool euclid = p->o.euclidean;
    HG_DISPATCH(x->dtype, {
        for (int64_t b = 0; b < N; b++) {
            double g = p->o.batch_reduction == HG_REDUCE_NONE ? hg_tensor_get(n->out->grad, b) : hg_tensor_get(n->out->grad, 0);
            if (p->o.batch_reduction == HG_REDUCE_MEAN) g /= (double)N;
            const real *xb = (const real *)x->data + 3 * P1 * b, *yb = (const real *)y->data + 3 * P2 * b;
            real *gxb = gx ? (real *)gx->data + 3 * P1 * b : NULL, *gyb = gy ? (real *)gy->data + 3 * P2 * b : NULL;
            double wx = p->o.point_reduction == HG_REDUCE_MEAN ? g / (double)P1 : g;
            CHAMFER_DIRECTION(real, xb, yb, gxb, gyb, P1, P2, p->nn_x + P1 * b, wx, euclid);
            if (p->nn_y) {
                double wy = p->o.point_reduction == HG_REDUCE_MEAN ? g / (double)P2 : g;
                CHAMFER_DIRECTION(real, yb, xb, gyb, gxb, P2, P1, p->nn_y + P2 * b, wy, euclid);
            }
        }
    });
}

/* ---- Hausdorff (metric) ----------------------------------------------------------------- */

int hg_hausdorff(hg_arena *scratch, const double *a, int64_t n, const double *b, int64_t m,
                 double *ab, double *ba) {
    if (n < 1 || m < 1) return hg_fail("hg_hausdorff: empty point set (%lld and %lld points)", (long long)n, (long long)m);
    size_t mark = hg_arena_mark(scratch);
    double *da = hg_arena_alloc(scratch, sizeof(double) * (size_t)n), *db = hg_arena_alloc(scratch, sizeof(double) * (size_t)m);
    if (!da || !db || hg_nearest2(scratch, a, n, b, m, NULL, da, NULL, db)) {
        hg_arena_release(scratch, mark);
        return -1;
    }
    double hab = 0, hba = 0;
    for (int64_t i = 0; i < n; i++) hab = fmax(hab, da[i]);
    for (int64_t j = 0; j < m; j++) hba = fmax(hba, db[j]);
    if (ab) *ab = sqrt(hab);
    if (ba) *ba = sqrt(hba);
    hg_arena_release(scratch, mark);
    return 0;
}
