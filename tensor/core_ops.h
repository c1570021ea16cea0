/* Internal helpers shared by the core op families (elementwise.c, reduce.c, linalg.c, shape.c):
 * argument checks with uniform messages, axis normalisation, and the strided loop that every
 * broadcasting, permuting or gathering kernel runs on. Not part of the public API.
 *
 * The strided loop ("plan"): an output of some shape, written contiguously, and up to three
 * operands read (or accumulated into) through per-dim element strides, a stride of 0 meaning
 * "broadcast along this dim". Building the plan drops size-1 dims and merges neighbouring dims
 * that are contiguous for every operand, so a same-shape add is one flat run and a bias add is
 * (rows, C). HG_PLAN_LOOP then walks the output in blocks of HG_BLOCK elements, each block
 * split into runs along the innermost dim; blocks are spread over OpenMP threads when asked. */
#ifndef HG_CORE_OPS_H
#define HG_CORE_OPS_H
#include "tensor.h"

/* Parallelise only above this many elements: below it, thread start-up costs more than the
 * work. Kernels never nest parallel regions and never call BLAS from inside one. */
#define HG_PAR_MIN 32768
#define HG_BLOCK 4096
#define HG_PLAN_MAX 3

typedef struct hg_plan {
    int ndim;                                /* after dropping and merging dims, >= 1 */
    int n_ops;
    int64_t shape[HG_MAX_DIMS];
    int64_t stride[HG_PLAN_MAX][HG_MAX_DIMS]; /* elements; 0 = broadcast */
    int64_t numel, inner;                    /* inner = shape[ndim - 1] */
    int64_t istride[HG_PLAN_MAX];            /* stride[k][ndim - 1] */
} hg_plan;

/* Plan for an output of (ndim, shape) and n_ops operands with the given strides. */
void hg_plan_init(hg_plan *p, int ndim, const int64_t *shape, int n_ops,
                  const int64_t (*strides)[HG_MAX_DIMS]);
/* Strides that read tensor t broadcast to (ndim, shape) (numpy rules, right-aligned). */
void hg_bcast_strides(const hg_tensor *t, int ndim, const int64_t *shape, int64_t *stride);
/* Plan reading each of ts[0..n) broadcast to (ndim, shape). */
void hg_plan_bcast(hg_plan *p, int n, hg_tensor *const *ts, int ndim, const int64_t *shape);
/* True if operand k is read more than once (some broadcast dim): accumulating into it from
 * several threads would race, so such loops run serially. */
bool hg_plan_broadcasts(const hg_plan *p, int k);
/* Offsets of each operand at output flat index `row * inner + j`. */
static inline void hg_plan_offsets(const hg_plan *p, int64_t row, int64_t j, int64_t *off) {
    for (int k = 0; k < p->n_ops; k++) off[k] = j * p->istride[k];
    for (int d = p->ndim - 2; d >= 0 && row; d--) {
        int64_t i = row % p->shape[d];
        row /= p->shape[d];
        for (int k = 0; k < p->n_ops; k++) off[k] += i * p->stride[k][d];
    }
}

/* Run BODY for every run of the output: inside it, `o0` is the output flat index where the run
 * starts, `len` its length, `off[k]` operand k's element offset at o0 and `st[k]` (=
 * p->istride[k]) its step along the run. PAR: run blocks on OpenMP threads (only when the
 * output is large; pass false when BODY accumulates into a broadcast operand). */
#define HG_PLAN_LOOP(P, PAR, ...)                                                          \
    do {                                                                                   \
        const hg_plan *pl_ = (P);                                                          \
        const int64_t *st = pl_->istride;                                                  \
        int64_t nblk_ = (pl_->numel + HG_BLOCK - 1) / HG_BLOCK;                            \
        int par_ = (PAR) && pl_->numel > HG_PAR_MIN;                                       \
        _Pragma("omp parallel for if (par_) schedule(static)")                             \
        for (int64_t blk_ = 0; blk_ < nblk_; blk_++) {                                     \
            int64_t s_ = blk_ * HG_BLOCK;                                                  \
            int64_t e_ = s_ + HG_BLOCK < pl_->numel ? s_ + HG_BLOCK : pl_->numel;          \
            while (s_ < e_) {                                                              \
                int64_t j_ = s_ % pl_->inner, len = pl_->inner - j_, off[HG_PLAN_MAX];     \
                if (len > e_ - s_) len = e_ - s_;                                          \
                hg_plan_offsets(pl_, s_ / pl_->inner, j_, off);                            \
                const int64_t o0 = s_;                                                     \
                { __VA_ARGS__ }                                                            \
                s_ += len;                                                                 \
            }                                                                              \
        }                                                                                  \
        (void)st;                                                                          \
    } while (0)

/* A flat loop over n elements, parallel when large. */
#define HG_FLAT_LOOP(N, I, ...)                                                            \
    do {                                                                                   \
        int64_t n_ = (N);                                                                  \
        int par_ = n_ > HG_PAR_MIN;                                                        \
        _Pragma("omp parallel for simd if (par_) schedule(static)")                        \
        for (int64_t I = 0; I < n_; I++) { __VA_ARGS__ }                                   \
    } while (0)

/* The shape viewed around one axis: (outer, n, inner). */
typedef struct hg_axis3 { int64_t outer, n, inner; } hg_axis3;
static inline hg_axis3 hg_axis_split(const hg_tensor *t, int axis) {
    hg_axis3 s = {1, t->shape[axis], 1};
    for (int d = 0; d < axis; d++) s.outer *= t->shape[d];
    for (int d = axis + 1; d < t->ndim; d++) s.inner *= t->shape[d];
    return s;
}

/* axis in [-ndim, ndim) -> [0, ndim); -1 with "op: axis A out of range for shape S". */
int hg_norm_axis(const char *op, const hg_tensor *t, int axis);
/* -1 with "op: dtype mismatch (float32 vs float64)" unless equal. */
int hg_check_dtypes(const char *op, const hg_tensor *a, const hg_tensor *b);
/* Shape of ts[0..n) broadcast together; -1 with "op: shapes (..) and (..) do not broadcast". */
int hg_broadcast_shape(const char *op, int n, hg_tensor *const *ts, int *ndim, int64_t *shape);
/* Shape of t with `axis` removed (keepdim false) or set to 1. */
void hg_reduced_shape(const hg_tensor *t, int axis, bool keepdim, int *ndim, int64_t *shape);
/* grad (contiguous, shape of the plan's output) summed into operand k's gradient buffer: the
 * broadcast backward (sum over the dims that were broadcast). */
void hg_plan_accumulate(const hg_plan *p, int k, const hg_tensor *grad, hg_tensor *dst);

#endif
