/* Named parameters in one flat buffer, with a mirror buffer of gradients.
 *
 * Every parameter is a view into `data` (and its gradient a view into `grad`) packed without
 * gaps, in creation order. zero_grad is one memset and an optimizer step is one loop over
 * `numel` elements; optimizer state mirrors the same layout. The buffers are reserved up
 * front (virtual), so views never move while parameters are added. */
#ifndef HG_PARAMS_H
#define HG_PARAMS_H
#include "tensor.h"

typedef struct hg_param {
    const char *name;   /* stable, dotted: "enc1.conv1.weight" */
    hg_tensor *value;   /* view into data; value->grad is a view into grad */
    int64_t offset;     /* element offset in the flat buffers */
    bool frozen;        /* optimizers skip it; its gradient is still computed */
} hg_param;

typedef struct hg_params {
    hg_dtype dtype;
    void *data, *grad;  /* flat buffers of `numel` elements (capacity reserved) */
    int64_t numel, capacity;
    hg_param *items;
    int n, cap;
    hg_arena *meta;     /* names and tensor headers */
} hg_params;

/* capacity: elements to reserve (0 = 1<<28). */
hg_params *hg_params_new(hg_dtype dt, int64_t capacity);
void hg_params_free(hg_params *p);
/* A new zero-initialised parameter that requires grad. NULL if the name is taken. */
hg_tensor *hg_param_new(hg_params *p, const char *name, int ndim, const int64_t *shape);
hg_param *hg_params_find(const hg_params *p, const char *name);
void hg_params_zero_grad(hg_params *p);
int hg_params_freeze(hg_params *p, const char *prefix, bool frozen); /* by name prefix; count */
int64_t hg_params_count(const hg_params *p); /* total elements (= numel) */

#endif
