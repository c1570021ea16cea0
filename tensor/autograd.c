/* Graph recording and the backward pass.
 *
 * Every recorded node is linked to the one recorded before it, so the tape is a topological
 * order of the graph by construction, and the backward pass is one walk from the newest node
 * to the oldest: a node whose output received a gradient passes it to its inputs (+=). */
#include "tensor.h"
#include "op.h"
#include <string.h>
#include <time.h>

double hg_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

void *hg_alloc(hg_ctx *c, size_t bytes) { return hg_arena_alloc(c->step, bytes); }

hg_tensor *hg_out(hg_ctx *c, hg_dtype dt, int ndim, const int64_t *shape) {
    return hg_tensor_new(c->step, dt, ndim, shape);
}

/* A custom node's params: its name (for messages) and the author's own params. */
typedef struct custom_tag { const char *name; void *params; } custom_tag;

static hg_tensor *record(hg_ctx *c, hg_op op, hg_backward_fn custom, hg_tensor *out, int n_in,
                         hg_tensor *const *in, void *params) {
    if (!out) return NULL;
    bool needs_grad = false;
    for (int i = 0; i < n_in; i++) {
        if (!in[i]) return NULL;
        needs_grad |= in[i]->requires_grad;
    }
    const hg_op_info *info = &hg_op_table[op];
    if (info->arity >= 0 && info->arity != n_in) {
        hg_fail("%s: takes %d inputs, recorded with %d", info->name, info->arity, n_in);
        return NULL;
    }
    if (!c->grad_enabled || !needs_grad) return out;
    if (info->backward == hg_not_differentiable) {
        hg_fail("%s: has no gradient, but an input requires grad (detach it first)", info->name);
        return NULL;
    }
    hg_node *n = hg_alloc(c, sizeof *n);
    hg_tensor **ins = hg_alloc(c, sizeof *ins * (size_t)(n_in ? n_in : 1));
    if (!n || !ins) return NULL;
    memcpy(ins, in, sizeof *ins * (size_t)n_in);
    *n = (hg_node){.op = op, .out = out, .n_in = n_in, .in = ins, .params = params,
                   .custom_backward = custom, .prev = c->tape};
    if (c->profile) {
        double t = hg_now();
        n->fwd_seconds = (float)(t - c->last_record);
        c->last_record = t;
    }
    c->tape = n;
    c->n_nodes++;
    out->requires_grad = true;
    out->node = n;
    return out;
}

hg_tensor *hg_record(hg_ctx *c, hg_op op, hg_tensor *out, int n_in, hg_tensor *const *in, void *params) {
    return record(c, op, NULL, out, n_in, in, params);
}

hg_tensor *hg_record_custom(hg_ctx *c, const char *name, hg_backward_fn backward, hg_tensor *out,
                            int n_in, hg_tensor *const *in, void *params) {
    if (!backward) { hg_fail("custom op %s: no backward given", name); return NULL; }
    custom_tag *tag = hg_alloc(c, sizeof *tag);
    if (!tag) return NULL;
    *tag = (custom_tag){name, params};
    return record(c, HG_OP_CUSTOM, backward, out, n_in, in, tag);
}

/* The table's rule for HG_OP_CUSTOM: call the rule stored on the node with its own params. */
void hg_custom_backward(hg_ctx *c, hg_node *n) {
    const custom_tag *tag = n->params;
    hg_node inner = *n;
    inner.params = tag->params;
    n->custom_backward(c, &inner);
}

void hg_not_differentiable(hg_ctx *c, hg_node *n) {
    (void)c;
    hg_fail("%s: has no gradient", hg_op_table[n->op].name);
}

/* A released gradient buffer, waiting in the step arena to be reused for one of equal size
 * (the U-Net's levels produce many tensors of the same few sizes). */
typedef struct hg_free_block {
    size_t bytes;
    void *data;
    struct hg_free_block *next;
} hg_free_block;

static void *take_free(hg_ctx *c, size_t bytes) {
    for (hg_free_block **b = &c->free_grads; *b; b = &(*b)->next)
        if ((*b)->bytes == bytes) {
            void *data = (*b)->data;
            *b = (*b)->next;
            return data;
        }
    return NULL;
}

static void release_grad(hg_ctx *c, hg_tensor *t) {
    hg_free_block *b = hg_alloc(c, sizeof *b);
    if (!b) return; /* nothing is lost but the reuse */
    *b = (hg_free_block){(size_t)t->numel * hg_dtype_size(t->dtype), t->grad->data, c->free_grads};
    c->free_grads = b;
    t->grad = NULL;
}

hg_tensor *hg_grad(hg_ctx *c, hg_tensor *t) {
    if (!t || !t->requires_grad) return NULL;
    if (!t->grad) {
        size_t bytes = (size_t)t->numel * hg_dtype_size(t->dtype);
        void *reuse = bytes ? take_free(c, bytes) : NULL;
        if (reuse) {
            memset(reuse, 0, bytes);
            t->grad = hg_tensor_wrap(c->step, t->dtype, t->ndim, t->shape, reuse);
        } else {
            t->grad = hg_tensor_like(c->step, t);
        }
    }
    return t->grad;
}

static const char *node_name(const hg_node *n) {
    return n->op == HG_OP_CUSTOM ? ((const custom_tag *)n->params)->name : hg_op_table[n->op].name;
}

/* Walk the tape newest to oldest, then drop it (as PyTorch frees the graph): a second
 * backward needs a new forward, and a node is never run twice. */
static int run_tape(hg_ctx *c) {
    hg_node *tape = c->tape;
    c->tape = NULL;
    c->n_nodes = 0;
    for (hg_node *n = tape; n; n = n->prev) {
        if (!n->out->grad) continue; /* no gradient reached this node */
        hg_clear_error();
        hg_backward_fn rule = hg_op_table[n->op].backward;
        if (!rule) return hg_fail("backward of %s: its rule is not linked in", node_name(n));
        double t0 = c->profile ? hg_now() : 0;
        rule(c, n);
        if (c->profile) n->bwd_seconds = (float)(hg_now() - t0);
        if (hg_error()[0]) return hg_fail("backward of %s: %s", node_name(n), hg_error());
        for (int i = 0; i < n->n_in; i++) {
            const hg_tensor *x = n->in[i];
            if (x->grad && (!hg_tensor_same_shape(x, x->grad) || x->grad->dtype != x->dtype)) {
                char a[96], b[96];
                return hg_fail("backward of %s: gradient of input %d has shape %s %s, input is %s %s",
                               node_name(n), i, hg_tensor_shape_str(x->grad, a, sizeof a),
                               hg_dtype_name(x->grad->dtype), hg_tensor_shape_str(x, b, sizeof b),
                               hg_dtype_name(x->dtype));
            }
        }
        /* Every consumer of n->out was recorded after n and has run: its gradient is dead. */
        if (n->out->node == n) release_grad(c, n->out);
    }
    return 0;
}

int hg_backward_with(hg_ctx *c, hg_tensor *out, const hg_tensor *seed) {
    if (!out) return -1;
    if (!out->requires_grad)
        return hg_fail("backward: the output does not depend on anything that requires grad");
    if (!hg_tensor_same_shape(out, seed) || out->dtype != seed->dtype)
        return hg_fail("backward: seed gradient shape or dtype differs from the output's");
    hg_tensor *g = hg_grad(c, out);
    if (!g) return -1;
    HG_DISPATCH(out->dtype, {
        real *gd = g->data;
        const real *sd = seed->data;
        for (int64_t i = 0; i < g->numel; i++) gd[i] += sd[i];
    });
    return run_tape(c);
}

int hg_backward(hg_ctx *c, hg_tensor *loss) {
    if (!loss) return -1;
    if (loss->numel != 1) {
        char s[96];
        return hg_fail("backward: loss must have one element, has shape %s",
                       hg_tensor_shape_str(loss, s, sizeof s));
    }
    hg_tensor *seed = hg_tensor_new(c->step, loss->dtype, loss->ndim, loss->shape);
    if (!seed) return -1;
    hg_tensor_fill(seed, 1.0);
    return hg_backward_with(c, loss, seed);
}

hg_tensor *hg_detach(hg_ctx *c, hg_tensor *x) {
    if (!x) return NULL;
    return hg_tensor_wrap(c->step, x->dtype, x->ndim, x->shape, x->data);
}
