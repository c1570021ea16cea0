/* The op-author API: graph nodes, recording an op on the tape, the table of ops, gradient
 * buffers and step-arena allocation. A model built from the existing ops needs only tensor.h
 * (hexgrad.h); a new differentiable op (forward and backward) includes this header too.
 * Installed as <hexgrad/tensor/op.h>; the umbrella <hexgrad/hexgrad.h> does not include it. */
#ifndef HG_OP_H
#define HG_OP_H
#include "tensor.h"
#include "ops_enum.h"   /* hg_op: the one table of ops, from ops.def */

/* ---- graph recording (for op implementers) ----------------------------------------- */

typedef void (*hg_backward_fn)(hg_ctx *c, hg_node *n);

struct hg_node {
    hg_op op;
    hg_tensor *out;
    int n_in;
    hg_tensor **in;
    void *params;        /* op-specific struct (in the step arena), saved values, ... */
    hg_backward_fn custom_backward; /* only for HG_OP_CUSTOM */
    hg_node *prev;       /* tape link */
    float fwd_seconds, bwd_seconds; /* only with hg_ctx.profile */
};

typedef struct hg_op_info {
    const char *name;
    int arity;           /* -1 = variadic */
    hg_backward_fn backward; /* hg_not_differentiable: recording it fails */
} hg_op_info;

extern const hg_op_info hg_op_table[];
/* The backward of ops that have none; never called (recording such an op fails). */
void hg_not_differentiable(hg_ctx *c, hg_node *n);

/* Allocate an output tensor in the step arena. */
hg_tensor *hg_out(hg_ctx *c, hg_dtype dt, int ndim, const int64_t *shape);
/* Record `op` producing `out` from `in[0..n_in)` if grad is enabled and any input requires
 * grad. `params` (may be NULL) is kept on the node. Returns out, or NULL on error. */
hg_tensor *hg_record(hg_ctx *c, hg_op op, hg_tensor *out, int n_in, hg_tensor *const *in, void *params);
/* Same for an op defined outside the table (tests, model authors' experiments). */
hg_tensor *hg_record_custom(hg_ctx *c, const char *name, hg_backward_fn backward, hg_tensor *out,
                            int n_in, hg_tensor *const *in, void *params);
/* Gradient buffer of `t` for accumulation (+=): allocated zeroed in the step arena if absent.
 * Returns NULL if t does not require grad (nothing to accumulate). */
hg_tensor *hg_grad(hg_ctx *c, hg_tensor *t);
/* Allocate a block in the step arena (for op params). */
void *hg_alloc(hg_ctx *c, size_t bytes);

#endif
