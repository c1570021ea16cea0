/* Reductions: sum/mean over everything or one axis, max/min (gradient to the first extremum),
 * softmax and logsumexp (shifted by the maximum, so they never overflow).
 *
 * An axis reduction views its input as (outer, n, inner) and reduces the middle dim; the output
 * has the (outer, inner) layout whether or not the axis is kept, so backward rules index both
 * shapes alike. Sums accumulate in double for either dtype (float32 results are rounded once).
 * mean records a sum node with scale 1/n; max/min over everything is the axis rule over the
 * flattened tensor. */
#include "core_ops.h"
#include "op.h"
#include <string.h>
#include <tgmath.h>

/* Width of the inner-dim block one task reduces at once (accumulators on the stack). */
#define IB 256

/* Run BODY for every (o, inner block) task: o in [0, outer), block [i0, i0 + w). */
#define AXIS_TASKS(S, ...)                                                                 \
    do {                                                                                   \
        const hg_axis3 s_ = (S);                                                           \
        int64_t nib_ = (s_.inner + IB - 1) / IB, ntask_ = s_.outer * nib_;                 \
        int par_ = s_.outer * s_.n * s_.inner > HG_PAR_MIN;                                \
        _Pragma("omp parallel for if (par_) schedule(static)")                             \
        for (int64_t t_ = 0; t_ < ntask_; t_++) {                                          \
            const int64_t o = t_ / nib_, i0 = (t_ % nib_) * IB;                            \
            const int64_t w = s_.inner - i0 < IB ? s_.inner - i0 : IB;                     \
            { __VA_ARGS__ }                                                                \
        }                                                                                  \
    } while (0)

typedef struct reduce_params {
    hg_axis3 s;     /* the input seen as (outer, n, inner) */
    double scale;   /* sum: 1; mean: 1/n */
    int64_t *arg;   /* max/min: index along the axis of the chosen element, (outer, inner) */
} reduce_params;

static reduce_params *reduce_params_new(hg_ctx *c, hg_axis3 s, double scale) {
    reduce_params *p = hg_alloc(c, sizeof *p);
    if (p) *p = (reduce_params){.s = s, .scale = scale};
    return p;
}

/* Output of reducing `axis` of a (checks included); fills *s. NULL on error. */
static hg_tensor *axis_out(hg_ctx *c, const char *op, hg_tensor *a, int *axis, bool keepdim, hg_axis3 *s) {
    if (!a) return NULL;
    int ax = hg_norm_axis(op, a, *axis);
    if (ax < 0) return NULL;
    int nd;
    int64_t shape[HG_MAX_DIMS];
    hg_reduced_shape(a, ax, keepdim, &nd, shape);
    *axis = ax;
    *s = hg_axis_split(a, ax);
    return hg_out(c, a->dtype, nd, shape);
}

/* ---- sum / mean ------------------------------------------------------------------------ */

/* out = scale * sum_i a_i, shape () */
static hg_tensor *sum_all(hg_ctx *c, hg_tensor *a, bool mean) {
    if (!a) return NULL;
    double scale = mean ? 1.0 / (double)a->numel : 1.0; /* mean of nothing is NaN, as torch */
    reduce_params *p = reduce_params_new(c, (hg_axis3){1, a->numel, 1}, scale);
    hg_tensor *out = p ? hg_out(c, a->dtype, 0, NULL) : NULL;
    if (!out) return NULL;
    double total = 0;
    HG_DISPATCH(a->dtype, {
        const real *X = a->data;
        int64_t n = a->numel;
        HG_DET_SUM(n, n > HG_PAR_MIN, i, total, { acc += X[i]; });
        *(real *)out->data = (real)(total * scale);
    });
    return hg_record(c, HG_OP_SUM, out, 1, (hg_tensor *[]){a}, p);
}
hg_tensor *hg_sum(hg_ctx *c, hg_tensor *a) { return sum_all(c, a, false); }
hg_tensor *hg_mean(hg_ctx *c, hg_tensor *a) { return sum_all(c, a, true); }
/* d(scale sum a) / da_i = scale */
void hg_sum_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const reduce_params *p = n->params;
    HG_DISPATCH(ga->dtype, {
        real g = (real)(*(const real *)n->out->grad->data * p->scale);
        real *D = ga->data;
        HG_FLAT_LOOP(ga->numel, i, { D[i] += g; });
    });
}

/* out[o, i] = scale * sum_k a[o, k, i] */
static hg_tensor *sum_axis(hg_ctx *c, const char *op, hg_tensor *a, int axis, bool keepdim, bool mean) {
    hg_axis3 s;
    hg_tensor *out = axis_out(c, op, a, &axis, keepdim, &s);
    if (!out) return NULL;
    double scale = mean ? 1.0 / (double)s.n : 1.0;
    reduce_params *p = reduce_params_new(c, s, scale);
    if (!p) return NULL;
    HG_DISPATCH(a->dtype, {
        const real *X = a->data;
        real *Y = out->data;
        AXIS_TASKS(s, {
            double acc[IB] = {0};
            for (int64_t k = 0; k < s.n; k++) {
                const real *row = X + (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) acc[i] += row[i];
            }
            for (int64_t i = 0; i < w; i++) Y[o * s.inner + i0 + i] = (real)(acc[i] * scale);
        });
    });
    return hg_record(c, HG_OP_SUM_AXIS, out, 1, (hg_tensor *[]){a}, p);
}
hg_tensor *hg_sum_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim) {
    return sum_axis(c, "sum_axis", a, axis, keepdim, false);
}
hg_tensor *hg_mean_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim) {
    return sum_axis(c, "mean_axis", a, axis, keepdim, true);
}
/* d out[o, i] / d a[o, k, i] = scale: the gradient is spread back along the axis */
void hg_sum_axis_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const reduce_params *p = n->params;
    const hg_axis3 s = p->s;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        real scale = (real)p->scale;
        AXIS_TASKS(s, {
            for (int64_t k = 0; k < s.n; k++) {
                real *row = D + (o * s.n + k) * s.inner + i0;
                const real *g = G + o * s.inner + i0;
                for (int64_t i = 0; i < w; i++) row[i] += scale * g[i];
            }
        });
    });
}

/* ---- max / min -------------------------------------------------------------------------- */

/* out[o, i] = max_k (or min_k) a[o, k, i]; the first extremum wins a tie, a NaN wins always
 * (as torch); its index is kept for the backward. */
static hg_tensor *maxmin(hg_ctx *c, const char *op, hg_op id, hg_tensor *a, hg_axis3 s, hg_tensor *out) {
    if (s.n == 0) {
        char b[96];
        hg_fail("%s: cannot reduce an empty axis (shape %s)", op, hg_tensor_shape_str(a, b, sizeof b));
        return NULL;
    }
    reduce_params *p = reduce_params_new(c, s, 1);
    int64_t *arg = p ? hg_alloc(c, sizeof *arg * (size_t)(s.outer * s.inner)) : NULL;
    if (!arg) return NULL;
    p->arg = arg;
    bool is_max = id == HG_OP_MAX_AXIS;
    HG_DISPATCH(a->dtype, {
        const real *X = a->data;
        real *Y = out->data;
        AXIS_TASKS(s, {
            real best[IB];
            int64_t at[IB];
            const real *row0 = X + o * s.n * s.inner + i0;
            for (int64_t i = 0; i < w; i++) { best[i] = row0[i]; at[i] = 0; }
            for (int64_t k = 1; k < s.n; k++) {
                const real *row = X + (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) {
                    real v = row[i];
                    bool better = is_max ? v > best[i] : v < best[i];
                    if (better || (isnan(v) && !isnan(best[i]))) { best[i] = v; at[i] = k; }
                }
            }
            for (int64_t i = 0; i < w; i++) {
                Y[o * s.inner + i0 + i] = best[i];
                arg[o * s.inner + i0 + i] = at[i];
            }
        });
    });
    return hg_record(c, id, out, 1, (hg_tensor *[]){a}, p);
}

static hg_tensor *maxmin_axis(hg_ctx *c, const char *op, hg_op id, hg_tensor *a, int axis, bool keepdim) {
    hg_axis3 s;
    hg_tensor *out = axis_out(c, op, a, &axis, keepdim, &s);
    return out ? maxmin(c, op, id, a, s, out) : NULL;
}
static hg_tensor *maxmin_all(hg_ctx *c, const char *op, hg_op id, hg_tensor *a) {
    if (!a) return NULL;
    hg_tensor *out = hg_out(c, a->dtype, 0, NULL);
    return out ? maxmin(c, op, id, a, (hg_axis3){1, a->numel, 1}, out) : NULL;
}
hg_tensor *hg_max_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim) {
    return maxmin_axis(c, "max_axis", HG_OP_MAX_AXIS, a, axis, keepdim);
}
hg_tensor *hg_min_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim) {
    return maxmin_axis(c, "min_axis", HG_OP_MIN_AXIS, a, axis, keepdim);
}
hg_tensor *hg_max(hg_ctx *c, hg_tensor *a) { return maxmin_all(c, "max", HG_OP_MAX_AXIS, a); }
hg_tensor *hg_min(hg_ctx *c, hg_tensor *a) { return maxmin_all(c, "min", HG_OP_MIN_AXIS, a); }
/* d out[o, i] = d a[o, arg[o, i], i]: the whole gradient goes to the chosen element */
void hg_maxmin_axis_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const reduce_params *p = n->params;
    const hg_axis3 s = p->s;
    const int64_t *arg = p->arg;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        AXIS_TASKS(s, {
            for (int64_t i = i0; i < i0 + w; i++) {
                int64_t j = o * s.inner + i;
                D[(o * s.n + arg[j]) * s.inner + i] += G[j];
            }
        });
    });
}

/* ---- softmax / logsumexp ------------------------------------------------------------- */

/* m[i] = max_k x[k, i] over one task's block, replaced by 0 when infinite (all -inf, or a +inf
 * present): the shift only guards against overflow and must not turn inf - inf into NaN. */
#define BLOCK_MAX(X, o, i0, w, s, m)                                                       \
    do {                                                                                   \
        for (int64_t i = 0; i < (w); i++) m[i] = -INFINITY;                                \
        for (int64_t k = 0; k < (s).n; k++) {                                              \
            const real *row = (X) + ((o) * (s).n + k) * (s).inner + (i0);                  \
            for (int64_t i = 0; i < (w); i++) if (row[i] > m[i]) m[i] = row[i];            \
        }                                                                                  \
        for (int64_t i = 0; i < (w); i++) if (!isfinite(m[i])) m[i] = 0;                   \
    } while (0)

/* y[o, k, i] = exp(x[o, k, i] - m) / sum_j exp(x[o, j, i] - m) */
hg_tensor *hg_softmax(hg_ctx *c, hg_tensor *a, int axis) {
    if (!a) return NULL;
    int ax = hg_norm_axis("softmax", a, axis);
    if (ax < 0) return NULL;
    hg_axis3 s = hg_axis_split(a, ax);
    reduce_params *p = reduce_params_new(c, s, 1);
    hg_tensor *out = p ? hg_out(c, a->dtype, a->ndim, a->shape) : NULL;
    if (!out) return NULL;
    HG_DISPATCH(a->dtype, {
        const real *X = a->data;
        real *Y = out->data;
        AXIS_TASKS(s, {
            real m[IB];
            double sum[IB] = {0};
            BLOCK_MAX(X, o, i0, w, s, m);
            for (int64_t k = 0; k < s.n; k++) {
                int64_t at = (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) {
                    real e = exp(X[at + i] - m[i]);
                    Y[at + i] = e;
                    sum[i] += e;
                }
            }
            for (int64_t k = 0; k < s.n; k++) {
                real *row = Y + (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) row[i] = (real)(row[i] / sum[i]);
            }
        });
    });
    return hg_record(c, HG_OP_SOFTMAX, out, 1, (hg_tensor *[]){a}, p);
}
/* dy_k = y_k (dx_k - sum_j y_j dx_j), so dL/dx_k = y_k (g_k - sum_j g_j y_j) */
void hg_softmax_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const hg_axis3 s = ((const reduce_params *)n->params)->s;
    HG_DISPATCH(ga->dtype, {
        const real *Y = n->out->data, *G = n->out->grad->data;
        real *D = ga->data;
        AXIS_TASKS(s, {
            double dot[IB] = {0};
            for (int64_t k = 0; k < s.n; k++) {
                int64_t at = (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) dot[i] += (double)G[at + i] * Y[at + i];
            }
            for (int64_t k = 0; k < s.n; k++) {
                int64_t at = (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) D[at + i] += Y[at + i] * (real)(G[at + i] - dot[i]);
            }
        });
    });
}

/* out[o, i] = m + log sum_k exp(a[o, k, i] - m) */
hg_tensor *hg_logsumexp(hg_ctx *c, hg_tensor *a, int axis, bool keepdim) {
    hg_axis3 s;
    hg_tensor *out = axis_out(c, "logsumexp", a, &axis, keepdim, &s);
    if (!out) return NULL;
    reduce_params *p = reduce_params_new(c, s, 1);
    if (!p) return NULL;
    HG_DISPATCH(a->dtype, {
        const real *X = a->data;
        real *Y = out->data;
        AXIS_TASKS(s, {
            real m[IB];
            double sum[IB] = {0};
            BLOCK_MAX(X, o, i0, w, s, m);
            for (int64_t k = 0; k < s.n; k++) {
                const real *row = X + (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) sum[i] += exp((double)(row[i] - m[i]));
            }
            for (int64_t i = 0; i < w; i++) Y[o * s.inner + i0 + i] = (real)(m[i] + log(sum[i]));
        });
    });
    return hg_record(c, HG_OP_LOGSUMEXP, out, 1, (hg_tensor *[]){a}, p);
}
/* d logsumexp / d a_k = exp(a_k - out) = softmax_k */
void hg_logsumexp_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const hg_axis3 s = ((const reduce_params *)n->params)->s;
    HG_DISPATCH(ga->dtype, {
        const real *X = n->in[0]->data, *L = n->out->data, *G = n->out->grad->data;
        real *D = ga->data;
        AXIS_TASKS(s, {
            const real *l = L + o * s.inner + i0, *g = G + o * s.inner + i0;
            for (int64_t k = 0; k < s.n; k++) {
                int64_t at = (o * s.n + k) * s.inner + i0;
                for (int64_t i = 0; i < w; i++) D[at + i] += g[i] * exp(X[at + i] - l[i]);
            }
        });
    });
}
