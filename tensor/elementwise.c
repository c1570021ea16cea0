/* Elementwise ops: binary with numpy broadcasting, scalar ops, unary maps, where, cast.
 * Each forward is followed by its backward; a broadcast operand's gradient is summed over the
 * dims it was broadcast along (hg_plan_accumulate), so it always has the operand's shape.
 * Also home of the shared plan / argument helpers declared in core_ops.h. */
#include "core_ops.h"
#include "op.h"
#include <string.h>
#include <tgmath.h>

/* ---- shared helpers (core_ops.h) ----------------------------------------------------- */

void hg_plan_init(hg_plan *p, int ndim, const int64_t *shape, int n_ops,
                  const int64_t (*strides)[HG_MAX_DIMS]) {
    memset(p, 0, sizeof *p);
    p->n_ops = n_ops;
    p->numel = hg_numel(ndim, shape);
    /* Keep dims of size != 1 (a size-1 dim contributes no offset). */
    int nd = 0;
    for (int d = 0; d < ndim; d++) {
        if (shape[d] == 1) continue;
        p->shape[nd] = shape[d];
        for (int k = 0; k < n_ops; k++) p->stride[k][nd] = strides[k][d];
        nd++;
    }
    if (nd == 0) { p->shape[0] = 1; nd = 1; }
    /* Merge dim d into d+1 when every operand steps over d as one block of d+1. */
    int m = 0;
    for (int d = 1; d < nd; d++) {
        bool merge = true;
        for (int k = 0; k < n_ops; k++)
            merge &= p->stride[k][m] == p->stride[k][d] * p->shape[d];
        if (merge) {
            p->shape[m] *= p->shape[d];
            for (int k = 0; k < n_ops; k++) p->stride[k][m] = p->stride[k][d];
        } else {
            m++;
            p->shape[m] = p->shape[d];
            for (int k = 0; k < n_ops; k++) p->stride[k][m] = p->stride[k][d];
        }
    }
    p->ndim = m + 1;
    p->inner = p->shape[m];
    for (int k = 0; k < n_ops; k++) p->istride[k] = p->stride[k][m];
}

void hg_bcast_strides(const hg_tensor *t, int ndim, const int64_t *shape, int64_t *stride) {
    int64_t s = 1;
    for (int d = ndim - 1, td = t->ndim - 1; d >= 0; d--, td--) {
        if (td < 0 || t->shape[td] == 1) { stride[d] = 0; continue; }
        stride[d] = s;
        s *= t->shape[td];
    }
    (void)shape;
}

void hg_plan_bcast(hg_plan *p, int n, hg_tensor *const *ts, int ndim, const int64_t *shape) {
    int64_t st[HG_PLAN_MAX][HG_MAX_DIMS];
    for (int k = 0; k < n; k++) hg_bcast_strides(ts[k], ndim, shape, st[k]);
    hg_plan_init(p, ndim, shape, n, (const int64_t(*)[HG_MAX_DIMS])st);
}

bool hg_plan_broadcasts(const hg_plan *p, int k) {
    for (int d = 0; d < p->ndim; d++)
        if (p->stride[k][d] == 0 && p->shape[d] > 1) return true;
    return false;
}

int hg_norm_axis(const char *op, const hg_tensor *t, int axis) {
    int nd = t->ndim;
    if (axis < -nd || axis >= nd) {
        char s[96];
        return hg_fail("%s: axis %d out of range for shape %s", op, axis, hg_tensor_shape_str(t, s, sizeof s));
    }
    return axis < 0 ? axis + nd : axis;
}

int hg_check_dtypes(const char *op, const hg_tensor *a, const hg_tensor *b) {
    if (a->dtype == b->dtype) return 0;
    return hg_fail("%s: dtype mismatch (%s vs %s)", op, hg_dtype_name(a->dtype), hg_dtype_name(b->dtype));
}

int hg_broadcast_shape(const char *op, int n, hg_tensor *const *ts, int *ndim, int64_t *shape) {
    int nd = 0;
    for (int k = 0; k < n; k++) if (ts[k]->ndim > nd) nd = ts[k]->ndim;
    for (int d = 0; d < nd; d++) shape[d] = 1;
    for (int k = 0; k < n; k++) {
        for (int td = ts[k]->ndim - 1, d = nd - 1; td >= 0; td--, d--) {
            int64_t s = ts[k]->shape[td];
            if (s == shape[d] || s == 1) continue;
            if (shape[d] == 1) { shape[d] = s; continue; }
            char buf[HG_PLAN_MAX][96];
            for (int j = 0; j < n; j++) hg_tensor_shape_str(ts[j], buf[j], sizeof buf[j]);
            if (n == 2) return hg_fail("%s: shapes %s and %s do not broadcast", op, buf[0], buf[1]);
            return hg_fail("%s: shapes %s, %s and %s do not broadcast", op, buf[0], buf[1], buf[2]);
        }
    }
    *ndim = nd;
    return 0;
}

void hg_reduced_shape(const hg_tensor *t, int axis, bool keepdim, int *ndim, int64_t *shape) {
    int nd = 0;
    for (int d = 0; d < t->ndim; d++) {
        if (d == axis) { if (keepdim) shape[nd++] = 1; }
        else shape[nd++] = t->shape[d];
    }
    *ndim = nd;
}

void hg_plan_accumulate(const hg_plan *p, int k, const hg_tensor *grad, hg_tensor *dst) {
    bool par = !hg_plan_broadcasts(p, k);
    HG_DISPATCH(dst->dtype, {
        const real *G = grad->data;
        real *D = dst->data;
        HG_PLAN_LOOP(p, par, {
            real *d = D + off[k];
            const real *g = G + o0;
            if (st[k] == 1) for (int64_t j = 0; j < len; j++) d[j] += g[j];
            else if (st[k] == 0) { real sum = 0; for (int64_t j = 0; j < len; j++) sum += g[j]; d[0] += sum; }
            else for (int64_t j = 0; j < len; j++) d[j * st[k]] += g[j];
        });
    });
}

/* ---- binary ops with broadcasting ----------------------------------------------------- */

/* The broadcast plan of a binary node, kept for its backward. */
typedef struct binary_params { hg_plan plan; } binary_params;

/* Checks, output allocation and the plan for out = a (op) b. */
static hg_tensor *binary_out(hg_ctx *c, const char *op, hg_tensor *a, hg_tensor *b, binary_params **pp) {
    if (!a || !b) return NULL;
    if (hg_check_dtypes(op, a, b)) return NULL;
    int nd = 0;
    int64_t shape[HG_MAX_DIMS];
    if (hg_broadcast_shape(op, 2, (hg_tensor *[]){a, b}, &nd, shape)) return NULL;
    binary_params *p = hg_alloc(c, sizeof *p);
    hg_tensor *out = p ? hg_out(c, a->dtype, nd, shape) : NULL;
    if (!out) return NULL;
    hg_plan_bcast(&p->plan, 2, (hg_tensor *[]){a, b}, nd, shape);
    *pp = p;
    return out;
}

/* O = EXPR(x, y) over the plan: x from a, y from b. Runs where both operands are contiguous,
 * or one is a repeated scalar, get loops with unit strides (vectorised). */
#define BINARY_FORWARD(p, a, b, out, EXPR)                                                 \
    HG_DISPATCH((out)->dtype, {                                                            \
        const real *A_ = (a)->data, *B_ = (b)->data;                                       \
        real *O_ = (out)->data;                                                            \
        HG_PLAN_LOOP(&(p)->plan, true, {                                                   \
            const real *xa = A_ + off[0], *yb = B_ + off[1];                               \
            real *o = O_ + o0;                                                             \
            if (st[0] == 1 && st[1] == 1) {                                                \
                for (int64_t j = 0; j < len; j++) { real x = xa[j], y = yb[j]; o[j] = (EXPR); } \
            } else if (st[0] == 1 && st[1] == 0) {                                         \
                const real y = yb[0];                                                      \
                for (int64_t j = 0; j < len; j++) { real x = xa[j]; o[j] = (EXPR); }       \
            } else if (st[0] == 0 && st[1] == 1) {                                         \
                const real x = xa[0];                                                      \
                for (int64_t j = 0; j < len; j++) { real y = yb[j]; o[j] = (EXPR); }       \
            } else {                                                                       \
                for (int64_t j = 0; j < len; j++) {                                        \
                    real x = xa[j * st[0]], y = yb[j * st[1]];                             \
                    o[j] = (EXPR);                                                         \
                }                                                                          \
            }                                                                              \
        });                                                                                \
    })

/* Operand K's gradient += EXPR(g, x, y) over the plan (serial if K was broadcast). */
#define BINARY_GRAD(p, n, K, gK, EXPR)                                                     \
    HG_DISPATCH((gK)->dtype, {                                                             \
        const real *A_ = (n)->in[0]->data, *B_ = (n)->in[1]->data;                         \
        const real *G_ = (n)->out->grad->data;                                             \
        real *D_ = (gK)->data;                                                             \
        bool par = !hg_plan_broadcasts(&(p)->plan, K);                                     \
        HG_PLAN_LOOP(&(p)->plan, par, {                                                    \
            const real *xa = A_ + off[0], *yb = B_ + off[1], *gg = G_ + o0;                \
            real *d = D_ + off[K];                                                         \
            if (st[0] == 1 && st[1] == 1) { /* same-shape run: unit strides, vectorised */ \
                for (int64_t j = 0; j < len; j++) {                                        \
                    real x = xa[j], y = yb[j], g = gg[j];                                  \
                    (void)x; (void)y;                                                      \
                    d[j] += (EXPR);                                                        \
                }                                                                          \
            } else {                                                                       \
                for (int64_t j = 0; j < len; j++) {                                        \
                    real x = xa[j * st[0]], y = yb[j * st[1]], g = gg[j];                  \
                    (void)x; (void)y;                                                      \
                    d[j * st[K]] += (EXPR);                                                \
                }                                                                          \
            }                                                                              \
        });                                                                                \
    })

/* out = a + b */
hg_tensor *hg_add(hg_ctx *c, hg_tensor *a, hg_tensor *b) {
    binary_params *p;
    hg_tensor *out = binary_out(c, "add", a, b, &p);
    if (!out) return NULL;
    BINARY_FORWARD(p, a, b, out, x + y);
    return hg_record(c, HG_OP_ADD, out, 2, (hg_tensor *[]){a, b}, p);
}
/* d(a + b) = da + db: each operand gets the output gradient, summed over its broadcast dims. */
void hg_add_backward(hg_ctx *c, hg_node *n) {
    const binary_params *p = n->params;
    hg_tensor *ga = hg_grad(c, n->in[0]), *gb = hg_grad(c, n->in[1]);
    if (ga) hg_plan_accumulate(&p->plan, 0, n->out->grad, ga);
    if (gb) hg_plan_accumulate(&p->plan, 1, n->out->grad, gb);
}

/* out = a - b */
hg_tensor *hg_sub(hg_ctx *c, hg_tensor *a, hg_tensor *b) {
    binary_params *p;
    hg_tensor *out = binary_out(c, "sub", a, b, &p);
    if (!out) return NULL;
    BINARY_FORWARD(p, a, b, out, x - y);
    return hg_record(c, HG_OP_SUB, out, 2, (hg_tensor *[]){a, b}, p);
}
/* d(a - b) = da - db */
void hg_sub_backward(hg_ctx *c, hg_node *n) {
    const binary_params *p = n->params;
    hg_tensor *ga = hg_grad(c, n->in[0]), *gb = hg_grad(c, n->in[1]);
    if (ga) hg_plan_accumulate(&p->plan, 0, n->out->grad, ga);
    if (gb) BINARY_GRAD(p, n, 1, gb, -g);
}

/* out = a * b */
hg_tensor *hg_mul(hg_ctx *c, hg_tensor *a, hg_tensor *b) {
    binary_params *p;
    hg_tensor *out = binary_out(c, "mul", a, b, &p);
    if (!out) return NULL;
    BINARY_FORWARD(p, a, b, out, x * y);
    return hg_record(c, HG_OP_MUL, out, 2, (hg_tensor *[]){a, b}, p);
}
/* d(a b) = b da + a db */
void hg_mul_backward(hg_ctx *c, hg_node *n) {
    const binary_params *p = n->params;
    hg_tensor *ga = hg_grad(c, n->in[0]), *gb = hg_grad(c, n->in[1]);
    if (ga) BINARY_GRAD(p, n, 0, ga, g * y);
    if (gb) BINARY_GRAD(p, n, 1, gb, g * x);
}

/* out = a / b */
hg_tensor *hg_div(hg_ctx *c, hg_tensor *a, hg_tensor *b) {
    binary_params *p;
    hg_tensor *out = binary_out(c, "div", a, b, &p);
    if (!out) return NULL;
    BINARY_FORWARD(p, a, b, out, x / y);
    return hg_record(c, HG_OP_DIV, out, 2, (hg_tensor *[]){a, b}, p);
}
/* d(a / b) = da / b - a db / b^2 */
void hg_div_backward(hg_ctx *c, hg_node *n) {
    const binary_params *p = n->params;
    hg_tensor *ga = hg_grad(c, n->in[0]), *gb = hg_grad(c, n->in[1]);
    if (ga) BINARY_GRAD(p, n, 0, ga, g / y);
    if (gb) BINARY_GRAD(p, n, 1, gb, -g * x / (y * y));
}

/* ---- unary ops ----------------------------------------------------------------------- */

/* A double parameter of a unary node (scale factor, exponent, slope). */
typedef struct scalar_params { double s; } scalar_params;
typedef struct clamp_params { double lo, hi; } clamp_params;

static hg_tensor *unary_out(hg_ctx *c, hg_tensor *a) {
    if (!a) return NULL;
    return hg_out(c, a->dtype, a->ndim, a->shape);
}

static void *scalar_param(hg_ctx *c, double s) {
    scalar_params *p = hg_alloc(c, sizeof *p);
    if (p) p->s = s;
    return p;
}

/* out_i = EXPR(x = a_i) */
#define UNARY_FORWARD(a, out, EXPR)                                                        \
    HG_DISPATCH((a)->dtype, {                                                              \
        const real *X_ = (a)->data;                                                        \
        real *Y_ = (out)->data;                                                            \
        HG_FLAT_LOOP((a)->numel, i_, { real x = X_[i_]; Y_[i_] = (EXPR); });               \
    })

/* grad_a_i += EXPR(g = grad_out_i, x = a_i, y = out_i) */
#define UNARY_GRAD(n, ga, EXPR)                                                            \
    HG_DISPATCH((ga)->dtype, {                                                             \
        const real *X_ = (n)->in[0]->data, *Y_ = (n)->out->data;                           \
        const real *G_ = (n)->out->grad->data;                                             \
        real *D_ = (ga)->data;                                                             \
        HG_FLAT_LOOP((ga)->numel, i_, {                                                    \
            real x = X_[i_], y = Y_[i_], g = G_[i_];                                       \
            (void)x; (void)y;                                                              \
            D_[i_] += (EXPR);                                                              \
        });                                                                                \
    })

/* The standard unary op: forward map, record with params. */
#define UNARY_OP(c, ID, a, params, EXPR)                                                   \
    do {                                                                                   \
        hg_tensor *out_ = unary_out(c, a);                                                 \
        if (!out_) return NULL;                                                            \
        UNARY_FORWARD(a, out_, EXPR);                                                      \
        return hg_record(c, ID, out_, 1, (hg_tensor *[]){a}, params);                      \
    } while (0)

#define GRAD_OR_RETURN(ga, c, n) hg_tensor *ga = hg_grad(c, (n)->in[0]); if (!ga) return

hg_tensor *hg_scale(hg_ctx *c, hg_tensor *a, double s) {
    if (!a) return NULL;
    scalar_params *p = scalar_param(c, s);
    if (!p) return NULL;
    UNARY_OP(c, HG_OP_SCALE, a, p, (real)s * x);
}
/* d(s a) = s da */
void hg_scale_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    double s = ((const scalar_params *)n->params)->s;
    UNARY_GRAD(n, ga, (real)s * g);
}

hg_tensor *hg_add_scalar(hg_ctx *c, hg_tensor *a, double s) {
    UNARY_OP(c, HG_OP_ADD_SCALAR, a, NULL, x + (real)s);
}
/* d(a + s) = da */
void hg_add_scalar_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, g);
}

hg_tensor *hg_neg(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_NEG, a, NULL, -x); }
/* d(-a) = -da */
void hg_neg_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, -g);
}

hg_tensor *hg_exp(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_EXP, a, NULL, exp(x)); }
/* d exp(a) = exp(a) da = y da */
void hg_exp_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, g * y);
}

hg_tensor *hg_log(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_LOG, a, NULL, log(x)); }
/* d log(a) = da / a */
void hg_log_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, g / x);
}

hg_tensor *hg_sqrt(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_SQRT, a, NULL, sqrt(x)); }
/* d sqrt(a) = da / (2 sqrt(a)) = da / (2 y) */
void hg_sqrt_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, g / (2 * y));
}

hg_tensor *hg_pow(hg_ctx *c, hg_tensor *a, double p) {
    if (!a) return NULL;
    scalar_params *sp = scalar_param(c, p);
    if (!sp) return NULL;
    UNARY_OP(c, HG_OP_POW, a, sp, pow(x, (real)p));
}
/* d a^p = p a^(p-1) da (p = 0: zero, as torch) */
void hg_pow_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    double p = ((const scalar_params *)n->params)->s;
    if (p == 0) return;
    UNARY_GRAD(n, ga, g * (real)p * pow(x, (real)(p - 1)));
}

hg_tensor *hg_abs(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_ABS, a, NULL, fabs(x)); }
/* d|a| = sign(a) da, sign(0) = 0 (as torch) */
void hg_abs_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, x > 0 ? g : x < 0 ? -g : 0);
}

hg_tensor *hg_clamp(hg_ctx *c, hg_tensor *a, double lo, double hi) {
    if (!a) return NULL;
    if (isnan(lo) || isnan(hi) || lo > hi) {
        hg_fail("clamp: bounds [%g, %g] are not an interval", lo, hi);
        return NULL;
    }
    clamp_params *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (clamp_params){lo, hi};
    UNARY_OP(c, HG_OP_CLAMP, a, p, x < (real)lo ? (real)lo : x > (real)hi ? (real)hi : x);
}
/* d clamp(a) = da inside [lo, hi] (bounds included, as torch), 0 outside */
void hg_clamp_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    const clamp_params *p = n->params;
    double lo = p->lo, hi = p->hi;
    UNARY_GRAD(n, ga, x >= (real)lo && x <= (real)hi ? g : 0);
}

hg_tensor *hg_relu(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_RELU, a, NULL, x > 0 ? x : 0); }
/* d relu(a) = [a > 0] da (0 at the kink, as torch) */
void hg_relu_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, x > 0 ? g : 0);
}

hg_tensor *hg_leaky_relu(hg_ctx *c, hg_tensor *a, double slope) {
    if (!a) return NULL;
    scalar_params *p = scalar_param(c, slope);
    if (!p) return NULL;
    UNARY_OP(c, HG_OP_LEAKY_RELU, a, p, x > 0 ? x : (real)slope * x);
}
/* d leaky_relu(a) = da for a > 0, slope da otherwise */
void hg_leaky_relu_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    double slope = ((const scalar_params *)n->params)->s;
    UNARY_GRAD(n, ga, x > 0 ? g : (real)slope * g);
}

/* Split by sign so exp never overflows: 1/(1+e^-x) for x >= 0, e^x/(1+e^x) below. */
hg_tensor *hg_sigmoid(hg_ctx *c, hg_tensor *a) {
    UNARY_OP(c, HG_OP_SIGMOID, a, NULL, x >= 0 ? 1 / (1 + exp(-x)) : exp(x) / (1 + exp(x)));
}
/* d sigmoid(a) = y (1 - y) da */
void hg_sigmoid_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, g * y * (1 - y));
}

hg_tensor *hg_tanh(hg_ctx *c, hg_tensor *a) { UNARY_OP(c, HG_OP_TANH, a, NULL, tanh(x)); }
/* d tanh(a) = (1 - y^2) da */
void hg_tanh_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    UNARY_GRAD(n, ga, g * (1 - y * y));
}

/* ---- where ------------------------------------------------------------------------------ */

/* Plan over (cond, a, b) broadcast to the output. */
typedef struct where_params { hg_plan plan; } where_params;

/* out = cond != 0 ? a : b; cond may be either dtype and is never differentiated. */
hg_tensor *hg_where(hg_ctx *c, hg_tensor *cond, hg_tensor *a, hg_tensor *b) {
    if (!cond || !a || !b) return NULL;
    if (hg_check_dtypes("where", a, b)) return NULL;
    hg_tensor *ops[3] = {cond, a, b};
    int nd = 0;
    int64_t shape[HG_MAX_DIMS];
    if (hg_broadcast_shape("where", 3, ops, &nd, shape)) return NULL;
    where_params *p = hg_alloc(c, sizeof *p);
    hg_tensor *out = p ? hg_out(c, a->dtype, nd, shape) : NULL;
    if (!out) return NULL;
    hg_plan_bcast(&p->plan, 3, ops, nd, shape);
    bool cond_f64 = cond->dtype == HG_F64;
    const float *Cf = cond->data;
    const double *Cd = cond->data;
    HG_DISPATCH(a->dtype, {
        const real *A = a->data, *B = b->data;
        real *O = out->data;
        HG_PLAN_LOOP(&p->plan, true, {
            for (int64_t j = 0; j < len; j++) {
                int64_t ic = off[0] + j * st[0];
                bool pick_a = cond_f64 ? Cd[ic] != 0 : Cf[ic] != 0;
                O[o0 + j] = pick_a ? A[off[1] + j * st[1]] : B[off[2] + j * st[2]];
            }
        });
    });
    /* cond takes part only through the plan: it is never given a gradient. */
    return hg_record(c, HG_OP_WHERE, out, 3, ops, p);
}
/* d where(c, a, b) = [c] da + [!c] db, each summed over its broadcast dims */
void hg_where_backward(hg_ctx *c, hg_node *n) {
    const where_params *p = n->params;
    const hg_tensor *cond = n->in[0];
    bool cond_f64 = cond->dtype == HG_F64;
    const float *Cf = cond->data;
    const double *Cd = cond->data;
    for (int k = 1; k <= 2; k++) {
        hg_tensor *gk = hg_grad(c, n->in[k]);
        if (!gk) continue;
        bool want = k == 1; /* a gets the gradient where cond holds, b where it does not */
        bool par = !hg_plan_broadcasts(&p->plan, k);
        HG_DISPATCH(gk->dtype, {
            const real *G = n->out->grad->data;
            real *D = gk->data;
            HG_PLAN_LOOP(&p->plan, par, {
                for (int64_t j = 0; j < len; j++) {
                    int64_t ic = off[0] + j * st[0];
                    bool holds = cond_f64 ? Cd[ic] != 0 : Cf[ic] != 0;
                    if (holds == want) D[off[k] + j * st[k]] += G[o0 + j];
                }
            });
        });
    }
}

/* ---- cast ------------------------------------------------------------------------------- */

hg_tensor *hg_cast(hg_ctx *c, hg_tensor *a, hg_dtype dt) {
    if (!a) return NULL;
    if (dt != HG_F32 && dt != HG_F64) { hg_fail("cast: unknown dtype %d", (int)dt); return NULL; }
    hg_tensor *out = hg_out(c, dt, a->ndim, a->shape);
    if (!out) return NULL;
    if (dt == a->dtype) {
        memcpy(out->data, a->data, (size_t)a->numel * hg_dtype_size(dt));
    } else if (dt == HG_F32) {
        const double *x = a->data;
        float *y = out->data;
        HG_FLAT_LOOP(a->numel, i, { y[i] = (float)x[i]; });
    } else {
        const float *x = a->data;
        double *y = out->data;
        HG_FLAT_LOOP(a->numel, i, { y[i] = x[i]; });
    }
    return hg_record(c, HG_OP_CAST, out, 1, (hg_tensor *[]){a}, NULL);
}
/* d cast(a) = da, converted back to a's dtype */
void hg_cast_backward(hg_ctx *c, hg_node *n) {
    GRAD_OR_RETURN(ga, c, n);
    const hg_tensor *g = n->out->grad;
    if (g->dtype == ga->dtype) {
        HG_DISPATCH(ga->dtype, {
            const real *G = g->data;
            real *D = ga->data;
            HG_FLAT_LOOP(ga->numel, i, { D[i] += G[i]; });
        });
    } else if (ga->dtype == HG_F32) {
        const double *G = g->data;
        float *D = ga->data;
        HG_FLAT_LOOP(ga->numel, i, { D[i] += (float)G[i]; });
    } else {
        const float *G = g->data;
        double *D = ga->data;
        HG_FLAT_LOOP(ga->numel, i, { D[i] += G[i]; });
    }
}
