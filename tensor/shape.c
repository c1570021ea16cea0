/* Shape ops: reshape and leading-axis slices are views (they share the input's storage); the
 * others copy. Every backward moves the gradient back to where the forward took the values
 * from, accumulating (+=), so repeated indices (index_select, gather) add up.
 *
 * Axis-wise ops view a tensor as (outer, n, inner) around the axis (hg_axis_split): element
 * [o, k, i] sits at (o n + k) inner + i. */
#include "core_ops.h"
#include "op.h"
#include <string.h>

static size_t bytes_of(const hg_tensor *t, int64_t elems) { return (size_t)elems * hg_dtype_size(t->dtype); }

/* ---- reshape -------------------------------------------------------------------------- */

/* A view of a with another shape of the same size; one dim may be -1 (inferred). */
hg_tensor *hg_reshape(hg_ctx *c, hg_tensor *a, int ndim, const int64_t *shape) {
    if (!a) return NULL;
    char sa[96];
    if (ndim < 0 || ndim > HG_MAX_DIMS) {
        hg_fail("reshape: %d dims requested, at most %d supported", ndim, HG_MAX_DIMS);
        return NULL;
    }
    int64_t s[HG_MAX_DIMS], known = 1;
    int infer = -1;
    for (int d = 0; d < ndim; d++) {
        s[d] = shape[d];
        if (s[d] == -1 && infer < 0) { infer = d; continue; }
        if (s[d] < 0) {
            hg_fail("reshape: size %lld in dim %d (only one -1 allowed)", (long long)s[d], d);
            return NULL;
        }
        known *= s[d];
    }
    if (infer >= 0) {
        if (known == 0 || a->numel % known) {
            hg_fail("reshape: cannot infer dim %d: %s has %lld elements", infer,
                    hg_tensor_shape_str(a, sa, sizeof sa), (long long)a->numel);
            return NULL;
        }
        s[infer] = a->numel / known;
        known *= s[infer];
    }
    if (known != a->numel) {
        hg_fail("reshape: %s has %lld elements, the new shape %lld", hg_tensor_shape_str(a, sa, sizeof sa),
                (long long)a->numel, (long long)known);
        return NULL;
    }
    hg_tensor *out = hg_tensor_wrap(c->step, a->dtype, ndim, s, a->data);
    return hg_record(c, HG_OP_RESHAPE, out, 1, (hg_tensor *[]){a}, NULL);
}
/* The same elements in the same order: the gradient is the output's, reshaped. */
void hg_reshape_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        HG_FLAT_LOOP(ga->numel, i, { D[i] += G[i]; });
    });
}

/* ---- permute --------------------------------------------------------------------------- */

/* Output dim d reads input dim perm[d]; the plan walks the input with permuted strides. */
typedef struct permute_params { hg_plan plan; } permute_params;

hg_tensor *hg_permute(hg_ctx *c, hg_tensor *a, const int *perm) {
    if (!a) return NULL;
    int nd = a->ndim;
    int64_t astride[HG_MAX_DIMS], shape[HG_MAX_DIMS], st[1][HG_MAX_DIMS];
    bool seen[HG_MAX_DIMS] = {false};
    for (int d = nd - 1; d >= 0; d--) astride[d] = d == nd - 1 ? 1 : astride[d + 1] * a->shape[d + 1];
    for (int d = 0; d < nd; d++) {
        int p = perm[d] < 0 ? perm[d] + nd : perm[d];
        if (p < 0 || p >= nd || seen[p]) {
            char sa[96];
            hg_fail("permute: entry %d (%d) of the permutation is %s for shape %s", d, perm[d],
                    p < 0 || p >= nd ? "out of range" : "repeated", hg_tensor_shape_str(a, sa, sizeof sa));
            return NULL;
        }
        seen[p] = true;
        shape[d] = a->shape[p];
        st[0][d] = astride[p];
    }
    permute_params *pp = hg_alloc(c, sizeof *pp);
    hg_tensor *out = pp ? hg_out(c, a->dtype, nd, shape) : NULL;
    if (!out) return NULL;
    hg_plan_init(&pp->plan, nd, shape, 1, (const int64_t(*)[HG_MAX_DIMS])st);
    HG_DISPATCH(a->dtype, {
        const real *A = a->data;
        real *O = out->data;
        HG_PLAN_LOOP(&pp->plan, true, {
            const real *x = A + off[0];
            for (int64_t j = 0; j < len; j++) O[o0 + j] = x[j * st[0]];
        });
    });
    return hg_record(c, HG_OP_PERMUTE, out, 1, (hg_tensor *[]){a}, pp);
}
/* Each output element came from one input element: send its gradient back there. */
void hg_permute_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (ga) hg_plan_accumulate(&((const permute_params *)n->params)->plan, 0, n->out->grad, ga);
}

/* ---- slice / split -------------------------------------------------------------------- */

typedef struct slice_params { hg_axis3 s; int64_t start, len; } slice_params;

/* a[..., start:stop, ...] along axis; negative bounds count from the end. */
hg_tensor *hg_slice(hg_ctx *c, hg_tensor *a, int axis, int64_t start, int64_t stop) {
    if (!a) return NULL;
    int ax = hg_norm_axis("slice", a, axis);
    if (ax < 0) return NULL;
    int64_t size = a->shape[ax];
    int64_t lo = start < 0 ? start + size : start, hi = stop < 0 ? stop + size : stop;
    if (lo < 0 || hi > size || lo > hi) {
        char sa[96];
        hg_fail("slice: [%lld, %lld) out of range for axis %d of %s", (long long)start, (long long)stop,
                axis, hg_tensor_shape_str(a, sa, sizeof sa));
        return NULL;
    }
    slice_params *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (slice_params){hg_axis_split(a, ax), lo, hi - lo};
    int64_t shape[HG_MAX_DIMS];
    memcpy(shape, a->shape, sizeof shape);
    shape[ax] = hi - lo;
    const hg_axis3 s = p->s;
    hg_tensor *out;
    if (s.outer == 1) { /* one contiguous block: a view */
        out = hg_tensor_wrap(c->step, a->dtype, a->ndim, shape, (char *)a->data + bytes_of(a, lo * s.inner));
    } else {
        out = hg_out(c, a->dtype, a->ndim, shape);
        if (!out) return NULL;
        size_t row = bytes_of(a, (hi - lo) * s.inner);
        for (int64_t o = 0; o < s.outer; o++)
            memcpy((char *)out->data + (size_t)o * row, (char *)a->data + bytes_of(a, (o * s.n + lo) * s.inner), row);
    }
    return hg_record(c, HG_OP_SLICE, out, 1, (hg_tensor *[]){a}, p);
}
/* out[o, k, i] = a[o, start + k, i]: add the gradient into that window of a's gradient */
void hg_slice_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const slice_params *p = n->params;
    const hg_axis3 s = p->s;
    int64_t row = p->len * s.inner;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        HG_FLAT_LOOP(s.outer * row, e, {
            int64_t o = e / row, r = e % row;
            D[(o * s.n + p->start) * s.inner + r] += G[e];
        });
    });
}

int hg_split(hg_ctx *c, hg_tensor *a, int axis, int n, const int64_t *sizes, hg_tensor **out) {
    for (int i = 0; i < n; i++) out[i] = NULL;
    if (!a) return -1;
    int ax = hg_norm_axis("split", a, axis);
    if (ax < 0) return -1;
    int64_t total = 0;
    for (int i = 0; i < n; i++) {
        if (sizes[i] < 0) return hg_fail("split: piece %d has negative size %lld", i, (long long)sizes[i]);
        total += sizes[i];
    }
    if (n < 1 || total != a->shape[ax]) {
        char sa[96];
        return hg_fail("split: %d pieces of total size %lld do not cover axis %d of %s", n,
                       (long long)total, axis, hg_tensor_shape_str(a, sa, sizeof sa));
    }
    /* Each piece is a slice (its own node), so pieces are used or dropped independently. */
    for (int i = 0, start = 0; i < n; start += (int)sizes[i], i++) {
        out[i] = hg_slice(c, a, ax, start, start + sizes[i]);
        if (!out[i]) return -1;
    }
    return 0;
}

/* ---- concat ----------------------------------------------------------------------------- */

/* The output seen around the axis; input i occupies [offset_i, offset_i + n_i) of it. */
typedef struct concat_params { int axis; hg_axis3 s; } concat_params;

hg_tensor *hg_concat(hg_ctx *c, int n, hg_tensor *const *ts, int axis) {
    if (n < 1) { hg_fail("concat: needs at least one tensor, got %d", n); return NULL; }
    for (int i = 0; i < n; i++) if (!ts[i]) return NULL;
    const hg_tensor *t0 = ts[0];
    int ax = hg_norm_axis("concat", t0, axis);
    if (ax < 0) return NULL;
    int64_t shape[HG_MAX_DIMS];
    memcpy(shape, t0->shape, sizeof shape);
    shape[ax] = 0;
    for (int i = 0; i < n; i++) {
        if (hg_check_dtypes("concat", t0, ts[i])) return NULL;
        bool ok = ts[i]->ndim == t0->ndim;
        for (int d = 0; ok && d < t0->ndim; d++) ok = d == ax || ts[i]->shape[d] == t0->shape[d];
        if (!ok) {
            char s0[96], si[96];
            hg_fail("concat: tensor %d has shape %s, tensor 0 %s: only axis %d may differ", i,
                    hg_tensor_shape_str(ts[i], si, sizeof si), hg_tensor_shape_str(t0, s0, sizeof s0), axis);
            return NULL;
        }
        shape[ax] += ts[i]->shape[ax];
    }
    concat_params *p = hg_alloc(c, sizeof *p);
    hg_tensor *out = p ? hg_out(c, t0->dtype, t0->ndim, shape) : NULL;
    if (!out) return NULL;
    *p = (concat_params){ax, hg_axis_split(out, ax)};
    const hg_axis3 s = p->s;
    for (int64_t o = 0; o < s.outer; o++) {
        int64_t at = 0;
        for (int i = 0; i < n; i++) {
            int64_t ni = ts[i]->shape[ax];
            memcpy((char *)out->data + bytes_of(out, (o * s.n + at) * s.inner),
                   (char *)ts[i]->data + bytes_of(out, o * ni * s.inner), bytes_of(out, ni * s.inner));
            at += ni;
        }
    }
    return hg_record(c, HG_OP_CONCAT, out, n, ts, p);
}
/* Input i's gradient is its window [offset_i, offset_i + n_i) of the output's gradient. */
void hg_concat_backward(hg_ctx *c, hg_node *n) {
    const concat_params *p = n->params;
    const hg_axis3 s = p->s;
    int64_t at = 0;
    for (int i = 0; i < n->n_in; i++) {
        int64_t ni = n->in[i]->shape[p->axis], row = ni * s.inner, start = at;
        at += ni;
        hg_tensor *gi = hg_grad(c, n->in[i]);
        if (!gi) continue;
        HG_DISPATCH(gi->dtype, {
            const real *G = n->out->grad->data;
            real *D = gi->data;
            HG_FLAT_LOOP(s.outer * row, e, {
                int64_t o = e / row, r = e % row;
                D[e] += G[(o * s.n + start) * s.inner + r];
            });
        });
    }
}

/* ---- expand ------------------------------------------------------------------------------ */

typedef struct expand_params { hg_plan plan; } expand_params;

/* a broadcast to shape (numpy rules; -1 keeps a's size), materialised. */
hg_tensor *hg_expand(hg_ctx *c, hg_tensor *a, int ndim, const int64_t *shape) {
    if (!a) return NULL;
    char sa[96];
    if (ndim < a->ndim || ndim > HG_MAX_DIMS) {
        hg_fail("expand: cannot expand %s to %d dims", hg_tensor_shape_str(a, sa, sizeof sa), ndim);
        return NULL;
    }
    int64_t s[HG_MAX_DIMS];
    for (int d = 0; d < ndim; d++) {
        int td = d - (ndim - a->ndim);
        s[d] = shape[d];
        if (s[d] == -1 && td >= 0) s[d] = a->shape[td];
        bool ok = s[d] >= 0 && (td < 0 || a->shape[td] == s[d] || a->shape[td] == 1);
        if (!ok) {
            hg_fail("expand: cannot expand %s to size %lld in dim %d", hg_tensor_shape_str(a, sa, sizeof sa),
                    (long long)shape[d], d);
            return NULL;
        }
    }
    expand_params *p = hg_alloc(c, sizeof *p);
    hg_tensor *out = p ? hg_out(c, a->dtype, ndim, s) : NULL;
    if (!out) return NULL;
    hg_plan_bcast(&p->plan, 1, &a, ndim, s);
    HG_DISPATCH(a->dtype, {
        const real *A = a->data;
        real *O = out->data;
        HG_PLAN_LOOP(&p->plan, true, {
            const real *x = A + off[0];
            for (int64_t j = 0; j < len; j++) O[o0 + j] = x[j * st[0]];
        });
    });
    return hg_record(c, HG_OP_EXPAND, out, 1, (hg_tensor *[]){a}, p);
}
/* Every copy of an element passes its gradient back: sum over the broadcast dims. */
void hg_expand_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (ga) hg_plan_accumulate(&((const expand_params *)n->params)->plan, 0, n->out->grad, ga);
}

/* ---- index_select / scatter_add ------------------------------------------------------- */

/* Indices along an axis: a copy owned by the step (the caller's array may go away). */
typedef struct index_params {
    hg_axis3 s;      /* the input seen around the axis */
    int64_t *idx, n; /* n indices */
    int64_t n_out;   /* scatter_add: size of the output axis */
} index_params;

static index_params *index_params_new(hg_ctx *c, const char *op, const hg_tensor *a, int ax,
                                      const int64_t *idx, int64_t n, int64_t bound) {
    if (n < 0 || (n > 0 && !idx)) { hg_fail("%s: %lld indices given", op, (long long)n); return NULL; }
    for (int64_t k = 0; k < n; k++)
        if (idx[k] < 0 || idx[k] >= bound) {
            char sa[96];
            hg_fail("%s: index %lld (entry %lld) out of range [0, %lld) for axis %d of %s", op,
                    (long long)idx[k], (long long)k, (long long)bound, ax, hg_tensor_shape_str(a, sa, sizeof sa));
            return NULL;
        }
    index_params *p = hg_alloc(c, sizeof *p);
    int64_t *copy = p ? hg_alloc(c, sizeof *copy * (size_t)(n ? n : 1)) : NULL;
    if (!copy) return NULL;
    if (n) memcpy(copy, idx, sizeof *copy * (size_t)n);
    *p = (index_params){hg_axis_split(a, ax), copy, n, bound};
    return p;
}

/* out[o, k, i] = a[o, idx[k], i] */
hg_tensor *hg_index_select(hg_ctx *c, hg_tensor *a, int axis, const int64_t *idx, int64_t n) {
    if (!a) return NULL;
    int ax = hg_norm_axis("index_select", a, axis);
    if (ax < 0) return NULL;
    index_params *p = index_params_new(c, "index_select", a, ax, idx, n, a->shape[ax]);
    if (!p) return NULL;
    int64_t shape[HG_MAX_DIMS];
    memcpy(shape, a->shape, sizeof shape);
    shape[ax] = n;
    hg_tensor *out = hg_out(c, a->dtype, a->ndim, shape);
    if (!out) return NULL;
    const hg_axis3 s = p->s;
    size_t row = bytes_of(a, s.inner);
    const int64_t *ix = p->idx;
    HG_FLAT_LOOP(s.outer * n, e, {
        int64_t o = e / n, k = e % n;
        memcpy((char *)out->data + (size_t)e * row, (char *)a->data + (size_t)(o * s.n + ix[k]) * row, row);
    });
    return hg_record(c, HG_OP_INDEX_SELECT, out, 1, (hg_tensor *[]){a}, p);
}
/* ga[o, idx[k], i] += g[o, k, i]; repeated indices add up, so only whole o run in parallel */
void hg_index_select_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const index_params *p = n->params;
    const hg_axis3 s = p->s;
    const int64_t *ix = p->idx, cnt = p->n;
    int par = s.outer > 1 && ga->numel > HG_PAR_MIN;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        _Pragma("omp parallel for if (par) schedule(static)")
        for (int64_t o = 0; o < s.outer; o++)
            for (int64_t k = 0; k < cnt; k++) {
                real *d = D + (o * s.n + ix[k]) * s.inner;
                const real *g = G + (o * cnt + k) * s.inner;
                for (int64_t i = 0; i < s.inner; i++) d[i] += g[i];
            }
    });
}

/* out = zeros (axis size n_out); out[o, idx[k], i] += a[o, k, i] for k < a.shape[axis] */
hg_tensor *hg_scatter_add(hg_ctx *c, hg_tensor *a, int axis, const int64_t *idx, int64_t n_out) {
    if (!a) return NULL;
    int ax = hg_norm_axis("scatter_add", a, axis);
    if (ax < 0) return NULL;
    if (n_out < 0) { hg_fail("scatter_add: output size %lld", (long long)n_out); return NULL; }
    index_params *p = index_params_new(c, "scatter_add", a, ax, idx, a->shape[ax], n_out);
    if (!p) return NULL;
    int64_t shape[HG_MAX_DIMS];
    memcpy(shape, a->shape, sizeof shape);
    shape[ax] = n_out;
    hg_tensor *out = hg_tensor_zeros(c->step, a->dtype, a->ndim, shape);
    if (!out) return NULL;
    const hg_axis3 s = p->s;
    const int64_t *ix = p->idx;
    int par = s.outer > 1 && a->numel > HG_PAR_MIN;
    HG_DISPATCH(a->dtype, {
        const real *A = a->data;
        real *O = out->data;
        _Pragma("omp parallel for if (par) schedule(static)")
        for (int64_t o = 0; o < s.outer; o++)
            for (int64_t k = 0; k < s.n; k++) {
                real *d = O + (o * n_out + ix[k]) * s.inner;
                const real *x = A + (o * s.n + k) * s.inner;
                for (int64_t i = 0; i < s.inner; i++) d[i] += x[i];
            }
    });
    return hg_record(c, HG_OP_SCATTER_ADD, out, 1, (hg_tensor *[]){a}, p);
}
/* a[o, k, i] went into out[o, idx[k], i]: ga[o, k, i] += g[o, idx[k], i] */
void hg_scatter_add_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const index_params *p = n->params;
    const hg_axis3 s = p->s;
    const int64_t *ix = p->idx, n_out = p->n_out;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        HG_FLAT_LOOP(ga->numel, e, {
            int64_t i = e % s.inner, k = e / s.inner % s.n, o = e / (s.inner * s.n);
            D[e] += G[(o * n_out + ix[k]) * s.inner + i];
        });
    });
}

/* ---- gather ------------------------------------------------------------------------------ */

/* The plan walks a at the output's positions with the axis stride zeroed; the index supplies
 * the position along the axis. */
typedef struct gather_params { hg_plan plan; int64_t *idx, axis_stride; } gather_params;

/* out[..., j, ...] = a[..., idx[..., j, ...], ...] along axis (torch.gather); idx has out's
 * shape, which may be smaller than a's in the other dims too. */
hg_tensor *hg_gather(hg_ctx *c, hg_tensor *a, int axis, const int64_t *idx, int ndim, const int64_t *shape) {
    if (!a) return NULL;
    int ax = hg_norm_axis("gather", a, axis);
    if (ax < 0) return NULL;
    char sa[96];
    bool ok = ndim == a->ndim;
    for (int d = 0; ok && d < ndim; d++) ok = shape[d] >= 0 && (d == ax || shape[d] <= a->shape[d]);
    if (!ok) {
        hg_fail("gather: index shape must have %d dims, none larger than %s outside axis %d", a->ndim,
                hg_tensor_shape_str(a, sa, sizeof sa), axis);
        return NULL;
    }
    int64_t n = hg_numel(ndim, shape);
    for (int64_t e = 0; e < n; e++)
        if (idx[e] < 0 || idx[e] >= a->shape[ax]) {
            hg_fail("gather: index %lld (entry %lld) out of range [0, %lld) for axis %d of %s",
                    (long long)idx[e], (long long)e, (long long)a->shape[ax], axis,
                    hg_tensor_shape_str(a, sa, sizeof sa));
            return NULL;
        }
    gather_params *p = hg_alloc(c, sizeof *p);
    int64_t *copy = p ? hg_alloc(c, sizeof *copy * (size_t)(n ? n : 1)) : NULL;
    hg_tensor *out = copy ? hg_out(c, a->dtype, ndim, shape) : NULL;
    if (!out) return NULL;
    if (n) memcpy(copy, idx, sizeof *copy * (size_t)n);
    int64_t st[1][HG_MAX_DIMS];
    for (int d = ndim - 1; d >= 0; d--) st[0][d] = d == ndim - 1 ? 1 : st[0][d + 1] * a->shape[d + 1];
    p->idx = copy;
    p->axis_stride = st[0][ax];
    st[0][ax] = 0;
    hg_plan_init(&p->plan, ndim, shape, 1, (const int64_t(*)[HG_MAX_DIMS])st);
    const int64_t as = p->axis_stride;
    HG_DISPATCH(a->dtype, {
        const real *A = a->data;
        real *O = out->data;
        HG_PLAN_LOOP(&p->plan, true, {
            for (int64_t j = 0; j < len; j++) O[o0 + j] = A[off[0] + j * st[0] + copy[o0 + j] * as];
        });
    });
    return hg_record(c, HG_OP_GATHER, out, 1, (hg_tensor *[]){a}, p);
}
/* Each output element's gradient goes back to the element it was read from (serial: two
 * outputs may have read the same element). */
void hg_gather_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *ga = hg_grad(c, n->in[0]);
    if (!ga) return;
    const gather_params *p = n->params;
    const int64_t *ix = p->idx, as = p->axis_stride;
    HG_DISPATCH(ga->dtype, {
        const real *G = n->out->grad->data;
        real *D = ga->data;
        HG_PLAN_LOOP(&p->plan, false, {
            for (int64_t j = 0; j < len; j++) D[off[0] + j * st[0] + ix[o0 + j] * as] += G[o0 + j];
        });
    });
}
