/* Tensor creation, element access and the context. */
#include "tensor.h"
#include <cblas.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <stdio.h>
#include <string.h>

const char *hg_dtype_name(hg_dtype dt) { return dt == HG_F64 ? "float64" : "float32"; }

void hg_set_num_threads(int n) {
    if (n > 0) omp_set_num_threads(n);
    openblas_set_num_threads(1);
}

int64_t hg_numel(int ndim, const int64_t *shape) {
    int64_t n = 1;
    for (int i = 0; i < ndim; i++) n *= shape[i];
    return n;
}

static int check_shape(int ndim, const int64_t *shape) {
    if (ndim < 0 || ndim > HG_MAX_DIMS)
        return hg_fail("tensor: %d dims requested, at most %d supported", ndim, HG_MAX_DIMS);
    for (int i = 0; i < ndim; i++)
        if (shape[i] < 0) return hg_fail("tensor: negative size %lld in dim %d", (long long)shape[i], i);
    return 0;
}

static hg_tensor *header_new(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape) {
    if (check_shape(ndim, shape)) return NULL;
    if (dt != HG_F32 && dt != HG_F64) { hg_fail("tensor: unknown dtype %d", (int)dt); return NULL; }
    hg_tensor *t = hg_arena_calloc(a, sizeof *t);
    if (!t) return NULL;
    t->ndim = ndim;
    for (int i = 0; i < ndim; i++) t->shape[i] = shape[i];
    t->numel = hg_numel(ndim, shape);
    t->dtype = dt;
    return t;
}

hg_tensor *hg_tensor_new(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape) {
    hg_tensor *t = header_new(a, dt, ndim, shape);
    if (!t) return NULL;
    t->data = hg_arena_alloc(a, (size_t)t->numel * hg_dtype_size(dt));
    return t->data ? t : NULL;
}

hg_tensor *hg_tensor_zeros(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape) {
    hg_tensor *t = hg_tensor_new(a, dt, ndim, shape);
    if (t) memset(t->data, 0, (size_t)t->numel * hg_dtype_size(dt));
    return t;
}

hg_tensor *hg_tensor_from(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape, const double *values) {
    hg_tensor *t = hg_tensor_new(a, dt, ndim, shape);
    if (t) for (int64_t i = 0; i < t->numel; i++) hg_tensor_set(t, i, values[i]);
    return t;
}

hg_tensor *hg_tensor_like(hg_arena *a, const hg_tensor *t) { return hg_tensor_zeros(a, t->dtype, t->ndim, t->shape); }

hg_tensor *hg_tensor_copy(hg_arena *a, const hg_tensor *t) {
    hg_tensor *r = hg_tensor_new(a, t->dtype, t->ndim, t->shape);
    if (r) memcpy(r->data, t->data, (size_t)t->numel * hg_dtype_size(t->dtype));
    return r;
}

hg_tensor *hg_tensor_wrap(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape, void *data) {
    hg_tensor *t = header_new(a, dt, ndim, shape);
    if (t) t->data = data;
    return t;
}

int hg_tensor_requires_grad(hg_arena *a, hg_tensor *t) {
    if (!t) return -1;
    if (!t->grad) {
        t->grad = hg_tensor_like(a, t);
        if (!t->grad) return -1;
    }
    t->requires_grad = true;
    return 0;
}

void hg_tensor_zero_grad(hg_tensor *t) {
    if (t && t->grad) memset(t->grad->data, 0, (size_t)t->numel * hg_dtype_size(t->dtype));
}

double hg_tensor_get(const hg_tensor *t, int64_t i) {
    return t->dtype == HG_F32 ? ((const float *)t->data)[i] : ((const double *)t->data)[i];
}

void hg_tensor_set(hg_tensor *t, int64_t i, double v) {
    if (t->dtype == HG_F32) ((float *)t->data)[i] = (float)v;
    else ((double *)t->data)[i] = v;
}

double hg_tensor_item(const hg_tensor *t) { return t->numel ? hg_tensor_get(t, 0) : NAN; }

void hg_tensor_fill(hg_tensor *t, double v) {
    HG_DISPATCH(t->dtype, {
        real *p = t->data;
        for (int64_t i = 0; i < t->numel; i++) p[i] = (real)v;
    });
}

bool hg_tensor_same_shape(const hg_tensor *a, const hg_tensor *b) {
    if (a->ndim != b->ndim) return false;
    for (int i = 0; i < a->ndim; i++)
        if (a->shape[i] != b->shape[i]) return false;
    return true;
}

const char *hg_tensor_shape_str(const hg_tensor *t, char *buf, size_t n) {
    size_t k = (size_t)snprintf(buf, n, "(");
    for (int i = 0; i < t->ndim && k < n; i++)
        k += (size_t)snprintf(buf + k, n - k, i ? ", %lld" : "%lld", (long long)t->shape[i]);
    if (k < n) snprintf(buf + k, n - k, ")");
    return buf;
}

/* ---- context ------------------------------------------------------------------------- */

hg_ctx *hg_ctx_new(size_t step_reserve, size_t scratch_reserve) {
    hg_ctx *c = calloc(1, sizeof *c);
    if (!c) { hg_fail("context: out of memory"); return NULL; }
    c->step = hg_arena_new("step", step_reserve ? step_reserve : (size_t)16 << 30);
    c->scratch = hg_arena_new("scratch", scratch_reserve ? scratch_reserve : (size_t)8 << 30);
    if (!c->step || !c->scratch) { hg_ctx_free(c); return NULL; }
    c->grad_enabled = true;
    c->training = true;
    c->owns_step = true;
    return c;
}

hg_ctx *hg_ctx_in(hg_arena *a) {
    hg_ctx *c = calloc(1, sizeof *c);
    if (!c) { hg_fail("context: out of memory"); return NULL; }
    c->step = a;
    c->scratch = hg_arena_new("scratch", (size_t)4 << 30);
    if (!c->scratch) { free(c); return NULL; }
    return c;
}

void hg_ctx_free(hg_ctx *c) {
    if (!c) return;
    if (c->owns_step) hg_arena_free(c->step);
    hg_arena_free(c->scratch);
    free(c);
}

void hg_ctx_reset(hg_ctx *c) {
    hg_arena_reset(c->step);
    hg_arena_reset(c->scratch);
    c->tape = NULL;
    c->n_nodes = 0;
    c->free_grads = NULL;
}

bool hg_set_grad_enabled(hg_ctx *c, bool on) {
    bool was = c->grad_enabled;
    c->grad_enabled = on;
    return was;
}
