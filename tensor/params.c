#include "params.h"
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

static void *reserve(size_t bytes) {
    void *p = mmap(NULL, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    return p == MAP_FAILED ? NULL : p;
}

hg_params *hg_params_new(hg_dtype dt, int64_t capacity) {
    if (capacity <= 0) capacity = (int64_t)1 << 28;
    hg_params *p = calloc(1, sizeof *p);
    if (!p) { hg_fail("params: out of memory"); return NULL; }
    size_t bytes = (size_t)capacity * hg_dtype_size(dt);
    p->dtype = dt;
    p->capacity = capacity;
    p->data = reserve(bytes);
    p->grad = reserve(bytes);
    p->meta = hg_arena_new("params", (size_t)1 << 30);
    if (!p->data || !p->grad || !p->meta) {
        hg_fail("params: cannot reserve %zu bytes", bytes);
        hg_params_free(p);
        return NULL;
    }
    return p;
}

void hg_params_free(hg_params *p) {
    if (!p) return;
    size_t bytes = (size_t)p->capacity * hg_dtype_size(p->dtype);
    if (p->data) munmap(p->data, bytes);
    if (p->grad) munmap(p->grad, bytes);
    hg_arena_free(p->meta);
    free(p->items);
    free(p);
}

hg_param *hg_params_find(const hg_params *p, const char *name) {
    for (int i = 0; i < p->n; i++)
        if (!strcmp(p->items[i].name, name)) return &p->items[i];
    return NULL;
}

hg_tensor *hg_param_new(hg_params *p, const char *name, int ndim, const int64_t *shape) {
    if (hg_params_find(p, name)) { hg_fail("params: a parameter named %s exists already", name); return NULL; }
    int64_t n = hg_numel(ndim, shape);
    if (n < 0 || p->numel + n > p->capacity) {
        hg_fail("params: %s needs %lld elements, %lld of %lld left", name, (long long)n,
                (long long)(p->capacity - p->numel), (long long)p->capacity);
        return NULL;
    }
    if (p->n == p->cap) {
        int cap = p->cap ? 2 * p->cap : 64;
        hg_param *items = realloc(p->items, sizeof *items * (size_t)cap);
        if (!items) { hg_fail("params: out of memory"); return NULL; }
        p->items = items;
        p->cap = cap;
    }
    size_t es = hg_dtype_size(p->dtype);
    char *data = (char *)p->data + (size_t)p->numel * es, *grad = (char *)p->grad + (size_t)p->numel * es;
    hg_tensor *v = hg_tensor_wrap(p->meta, p->dtype, ndim, shape, data);
    hg_tensor *g = hg_tensor_wrap(p->meta, p->dtype, ndim, shape, grad);
    char *nm = hg_arena_alloc(p->meta, strlen(name) + 1);
    if (!v || !g || !nm) return NULL;
    strcpy(nm, name);
    v->grad = g;
    v->requires_grad = true;
    p->items[p->n++] = (hg_param){.name = nm, .value = v, .offset = p->numel};
    p->numel += n;
    return v;
}

void hg_params_zero_grad(hg_params *p) { memset(p->grad, 0, (size_t)p->numel * hg_dtype_size(p->dtype)); }

int hg_params_freeze(hg_params *p, const char *prefix, bool frozen) {
    int k = 0;
    size_t len = strlen(prefix);
    for (int i = 0; i < p->n; i++)
        if (!strncmp(p->items[i].name, prefix, len)) { p->items[i].frozen = frozen; k++; }
    return k;
}

int64_t hg_params_count(const hg_params *p) { return p->numel; }
