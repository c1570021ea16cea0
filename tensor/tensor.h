/* hexgrad tensors and reverse-mode autograd.
 *
 * A tensor is a contiguous row-major block of float32 or float64 with up to 6 dims. Reshape and
 * leading-axis slices are views (they share storage); every other op writes a new tensor.
 *
 * Ops take a context `hg_ctx` first. The context owns the per-step arena in which outputs and
 * graph nodes live, a scratch arena for kernel temporaries, and the tape: every op that sees an
 * input with requires_grad appends one node, so the tape is in topological order and
 * hg_backward() simply walks it backwards. hg_ctx_reset() drops the graph and everything
 * allocated for the step in one call.
 *
 * Errors never abort: an op with bad arguments returns NULL and sets hg_error(); an op given a
 * NULL input returns NULL, so a whole expression can be checked once at its end. */
#ifndef HG_TENSOR_H
#define HG_TENSOR_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include "arena.h"
#include "error.h"

#define HG_MAX_DIMS 6

typedef enum { HG_F32 = 0, HG_F64 = 1 } hg_dtype;

typedef struct hg_node hg_node;

typedef struct hg_tensor {
    int ndim;
    int64_t shape[HG_MAX_DIMS];
    int64_t numel;
    hg_dtype dtype;
    void *data;          /* numel elements of dtype */
    struct hg_tensor *grad; /* same shape and dtype; NULL until a gradient reaches it */
    bool requires_grad;
    hg_node *node;       /* op that produced it (NULL for leaves and constants) */
} hg_tensor;

typedef struct hg_ctx {
    hg_arena *step;      /* outputs, gradients of intermediates, graph nodes */
    hg_arena *scratch;   /* temporaries inside one kernel: mark ... release */
    hg_node *tape;       /* last recorded node; nodes link backwards */
    size_t n_nodes;
    bool grad_enabled;   /* false: record nothing (inference, finite differences) */
    bool training;       /* dropout on/off */
    bool owns_step;      /* false: `step` was lent by the caller (hg_ctx_in) */
    struct hg_free_block *free_grads; /* gradient buffers released during backward, for reuse */
    /* Profiling (benchmarks): when `profile` is set, every recorded node gets its forward
     * seconds (wall time since the previous record or hg_profile_mark: the op's own kernel,
     * plus any unrecorded work just before it) and backward seconds. */
    bool profile;
    double last_record;
} hg_ctx;
/* Monotonic seconds; and the start of the forward time of the next recorded node. */
double hg_now(void);
static inline void hg_profile_mark(hg_ctx *c) { c->last_record = hg_now(); }

/* ---- dtype helpers ------------------------------------------------------------------ */
static inline size_t hg_dtype_size(hg_dtype dt) { return dt == HG_F64 ? 8 : 4; }
const char *hg_dtype_name(hg_dtype dt);

/* Run `body` once with `real` typedef'd to the element type of `dt`. */
#define HG_DISPATCH(dt, ...)                                                             \
    do {                                                                                 \
        if ((dt) == HG_F32) { typedef float real; __VA_ARGS__ }                          \
        else { typedef double real; __VA_ARGS__ }                                        \
    } while (0)

/* ---- sums that do not depend on the thread count ---------------------------------------- *
 * OpenMP's reduction(+) adds one partial sum per thread, so its rounding changes with the
 * number of threads. Every parallel sum here instead splits its n terms into HG_SUM_CHUNKS
 * chunks fixed by n alone, sums each chunk in order (threads take whole chunks), then adds the
 * chunk sums in chunk order: the same value on 1 thread or 64.
 * HG_DET_SUM(N, PAR, I, TOTAL, body): body adds term I to the double `acc`; TOTAL (a double
 * lvalue) receives the sum; PAR: run the chunks on OpenMP threads. The body may not contain
 * a _Pragma. */
#define HG_SUM_CHUNKS 64
static inline int64_t hg_chunk_begin(int64_t n, int k) { return n / HG_SUM_CHUNKS * k + (n % HG_SUM_CHUNKS) * k / HG_SUM_CHUNKS; }
#define HG_DET_SUM(N, PAR, I, TOTAL, ...)                                                \
    do {                                                                                 \
        const int64_t n_ = (N);                                                          \
        const int par_ = (PAR);                                                          \
        double part_[HG_SUM_CHUNKS];                                                     \
        _Pragma("omp parallel for if (par_) schedule(static)")                           \
        for (int k_ = 0; k_ < HG_SUM_CHUNKS; k_++) {                                     \
            double acc = 0;                                                              \
            const int64_t hi_ = hg_chunk_begin(n_, k_ + 1);                              \
            for (int64_t I = hg_chunk_begin(n_, k_); I < hi_; I++) { __VA_ARGS__ }        \
            part_[k_] = acc;                                                             \
        }                                                                                \
        double sum_ = 0;                                                                 \
        for (int k_ = 0; k_ < HG_SUM_CHUNKS; k_++) sum_ += part_[k_];                    \
        (TOTAL) = sum_;                                                                  \
    } while (0)

/* Threads for the library's parallel loops: n > 0 sets OpenMP's default (omp_set_num_threads),
 * n <= 0 leaves it (all cores unless OMP_NUM_THREADS says otherwise). OpenBLAS is kept on one
 * thread either way: its own threads read OMP_NUM_THREADS, and the engine's kernels already
 * use the OpenMP threads. Results do not depend on n (fixed partitions, see HG_DET_SUM). */
void hg_set_num_threads(int n);

/* ---- context --------------------------------------------------------------------------- */
/* Reservations are virtual: pass 0 for defaults (16 GiB step, 8 GiB scratch). */
hg_ctx *hg_ctx_new(size_t step_reserve, size_t scratch_reserve);
void hg_ctx_free(hg_ctx *c);
/* A context whose outputs go to the caller's arena `a` (e.g. a persistent one, to compute
 * constants once), with its own scratch arena and recording off. hg_ctx_free leaves `a`. */
hg_ctx *hg_ctx_in(hg_arena *a);
void hg_ctx_reset(hg_ctx *c);            /* drop graph + step allocations */
bool hg_set_grad_enabled(hg_ctx *c, bool on); /* returns previous setting */

/* ---- creating tensors ---------------------------------------------------------------- */
/* In any arena (NULL arena = the context's step arena for the hg_ versions below). */
hg_tensor *hg_tensor_new(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape); /* uninitialised */
hg_tensor *hg_tensor_zeros(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape);
hg_tensor *hg_tensor_from(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape, const double *values);
hg_tensor *hg_tensor_like(hg_arena *a, const hg_tensor *t); /* zeros, same shape and dtype */
hg_tensor *hg_tensor_copy(hg_arena *a, const hg_tensor *t);
/* Give a leaf a gradient buffer (zeroed) in arena `a` and mark it requires_grad. */
int hg_tensor_requires_grad(hg_arena *a, hg_tensor *t);
void hg_tensor_zero_grad(hg_tensor *t);
/* Wrap existing memory (not owned) as a tensor header allocated in `a`. */
hg_tensor *hg_tensor_wrap(hg_arena *a, hg_dtype dt, int ndim, const int64_t *shape, void *data);

/* Element access in double, whatever the dtype (for tests and I/O, not for kernels). */
double hg_tensor_get(const hg_tensor *t, int64_t flat_index);
void hg_tensor_set(hg_tensor *t, int64_t flat_index, double v);
double hg_tensor_item(const hg_tensor *t); /* first element */
void hg_tensor_fill(hg_tensor *t, double v);
bool hg_tensor_same_shape(const hg_tensor *a, const hg_tensor *b);
/* "(2, 3, 4)" into buf; returns buf. */
const char *hg_tensor_shape_str(const hg_tensor *t, char *buf, size_t n);
/* HG_SHAPE(2, 3) expands to the `ndim, shape` argument pair: 2, (const int64_t[]){2, 3}. */
#define HG_SHAPE(...) \
    (int)(sizeof((const int64_t[]){__VA_ARGS__}) / sizeof(int64_t)), ((const int64_t[]){__VA_ARGS__})
int64_t hg_numel(int ndim, const int64_t *shape);

/* ---- autograd ------------------------------------------------------------------------- */
/* Seed d(loss)/d(loss) = 1 (loss must have one element) and run the tape backwards; the tape
 * is consumed (the graph's memory stays until hg_ctx_reset). Gradients reach every tensor that
 * requires grad; those of intermediates (outputs of recorded ops) are released as soon as
 * their producer's rule has run -- every consumer has run by then -- and their buffers reused,
 * so after backward only leaves (parameters, inputs) hold gradients. 0, or -1 with hg_error. */
int hg_backward(hg_ctx *c, hg_tensor *loss);
/* Same with an explicit seed gradient of out's shape. */
int hg_backward_with(hg_ctx *c, hg_tensor *out, const hg_tensor *seed);
/* A view of x that does not require grad and records nothing. */
hg_tensor *hg_detach(hg_ctx *c, hg_tensor *x);

/* ---- core ops (tensor/elementwise.c, reduce.c, linalg.c, shape.c) -------------------- */
/* Elementwise with numpy broadcasting. */
hg_tensor *hg_add(hg_ctx *c, hg_tensor *a, hg_tensor *b);
hg_tensor *hg_sub(hg_ctx *c, hg_tensor *a, hg_tensor *b);
hg_tensor *hg_mul(hg_ctx *c, hg_tensor *a, hg_tensor *b);
hg_tensor *hg_div(hg_ctx *c, hg_tensor *a, hg_tensor *b);
hg_tensor *hg_scale(hg_ctx *c, hg_tensor *a, double s); /* s * a */
hg_tensor *hg_add_scalar(hg_ctx *c, hg_tensor *a, double s); /* a + s */
hg_tensor *hg_neg(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_exp(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_log(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_sqrt(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_pow(hg_ctx *c, hg_tensor *a, double p);  /* a^p */
hg_tensor *hg_abs(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_clamp(hg_ctx *c, hg_tensor *a, double lo, double hi); /* -INFINITY/INFINITY for none */
hg_tensor *hg_relu(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_leaky_relu(hg_ctx *c, hg_tensor *a, double slope);
hg_tensor *hg_sigmoid(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_tanh(hg_ctx *c, hg_tensor *a);
/* where(cond != 0, a, b); cond is not differentiated; all three broadcast. */
hg_tensor *hg_where(hg_ctx *c, hg_tensor *cond, hg_tensor *a, hg_tensor *b);

/* Reductions. axis < 0 counts from the end; keepdim keeps a size-1 axis. */
hg_tensor *hg_sum(hg_ctx *c, hg_tensor *a);              /* all -> shape () */
hg_tensor *hg_mean(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_sum_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim);
hg_tensor *hg_mean_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim);
hg_tensor *hg_max_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim); /* grad to first argmax */
hg_tensor *hg_min_axis(hg_ctx *c, hg_tensor *a, int axis, bool keepdim);
hg_tensor *hg_max(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_min(hg_ctx *c, hg_tensor *a);
hg_tensor *hg_softmax(hg_ctx *c, hg_tensor *a, int axis);
hg_tensor *hg_logsumexp(hg_ctx *c, hg_tensor *a, int axis, bool keepdim);

/* (M,K) @ (K,N) -> (M,N); batched (B,M,K) @ (B,K,N) -> (B,M,N) through OpenBLAS. */
hg_tensor *hg_matmul(hg_ctx *c, hg_tensor *a, hg_tensor *b);
hg_tensor *hg_bmm(hg_ctx *c, hg_tensor *a, hg_tensor *b);

/* Shape ops. reshape: one dim may be -1. */
hg_tensor *hg_reshape(hg_ctx *c, hg_tensor *a, int ndim, const int64_t *shape);
hg_tensor *hg_permute(hg_ctx *c, hg_tensor *a, const int *perm);
hg_tensor *hg_slice(hg_ctx *c, hg_tensor *a, int axis, int64_t start, int64_t stop); /* [start,stop) */
hg_tensor *hg_concat(hg_ctx *c, int n, hg_tensor *const *ts, int axis);
/* Split into n pieces of sizes[i] along axis, written to out[0..n). Returns 0 or -1. */
int hg_split(hg_ctx *c, hg_tensor *a, int axis, int n, const int64_t *sizes, hg_tensor **out);
hg_tensor *hg_expand(hg_ctx *c, hg_tensor *a, int ndim, const int64_t *shape); /* broadcast to shape */
/* index_select: rows of a along axis picked by idx (int64, n) -> shape with axis size n. */
hg_tensor *hg_index_select(hg_ctx *c, hg_tensor *a, int axis, const int64_t *idx, int64_t n);
/* gather (torch.gather): out[i][j] = a[i][idx[i][j]] along axis; idx has out's shape. */
hg_tensor *hg_gather(hg_ctx *c, hg_tensor *a, int axis, const int64_t *idx, int ndim, const int64_t *shape);
/* scatter_add: out = zeros(shape with axis size n_out); out[idx[i]] += a[i] along axis. */
hg_tensor *hg_scatter_add(hg_ctx *c, hg_tensor *a, int axis, const int64_t *idx, int64_t n_out);
/* Copy with another dtype (gradient flows back with the input's dtype). */
hg_tensor *hg_cast(hg_ctx *c, hg_tensor *a, hg_dtype dt);

#endif
