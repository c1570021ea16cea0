/* Parameter naming and inspection helpers (see module.h). */
#include "module.h"
#include <string.h>

hg_tensor *hg_param_prefixed(hg_params *p, const char *prefix, const char *name, int ndim,
                             const int64_t *shape) {
    char full[512];
    int n = snprintf(full, sizeof full, "%s%s", prefix ? prefix : "", name);
    if (n < 0 || (size_t)n >= sizeof full) { hg_fail("params: name %s%s too long", prefix, name); return NULL; }
    return hg_param_new(p, full, ndim, shape);
}

int64_t hg_params_count_prefix(const hg_params *p, const char *prefix) {
    size_t len = prefix ? strlen(prefix) : 0;
    int64_t k = 0;
    for (int i = 0; i < p->n; i++)
        if (!len || !strncmp(p->items[i].name, prefix, len)) k += p->items[i].value->numel;
    return k;
}

int hg_params_n_prefix(const hg_params *p, const char *prefix) {
    size_t len = prefix ? strlen(prefix) : 0;
    int k = 0;
    for (int i = 0; i < p->n; i++) k += !len || !strncmp(p->items[i].name, prefix, len);
    return k;
}

void hg_params_print(const hg_params *p, const char *prefix, FILE *out) {
    size_t len = prefix ? strlen(prefix) : 0;
    int64_t total = 0, frozen = 0;
    int n = 0;
    for (int i = 0; i < p->n; i++) {
        const hg_param *it = &p->items[i];
        if (len && strncmp(it->name, prefix, len)) continue;
        char s[96];
        fprintf(out, "%-24s %-22s %10lld%s\n", it->name, hg_tensor_shape_str(it->value, s, sizeof s),
                (long long)it->value->numel, it->frozen ? " frozen" : "");
        total += it->value->numel;
        frozen += it->frozen ? it->value->numel : 0;
        n++;
    }
    fprintf(out, "%d parameters, %lld elements (%lld frozen), %s\n", n, (long long)total,
            (long long)frozen, hg_dtype_name(p->dtype));
}
