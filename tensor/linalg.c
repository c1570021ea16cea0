/* Matrix products through OpenBLAS, reading the operands in place and accumulating the
 * gradients straight into their buffers (beta = 1): no copies, no transposes materialised.
 *
 *   C = A B          A (M,K), B (K,N), C (M,N)
 *   dA += G B^T      (M,N)(N,K)
 *   dB += A^T G      (K,M)(M,N)
 *
 * matmul also takes A with leading batch dims (..., M, K): row-major storage makes it one
 * (prod(...) M, K) matrix. bmm multiplies B independent pairs. */
#include "core_ops.h"
#include "op.h"
#include <cblas.h>
#include <string.h>

/* C = alpha op(A) op(B) + beta C, row-major, in the tensor's dtype; sizes may be 0. */
static void gemm(hg_dtype dt, bool ta, bool tb, int64_t m, int64_t n, int64_t k, const void *a,
                 const void *b, double beta, void *cm) {
    if (m == 0 || n == 0) return;
    if (k == 0) { /* an empty sum: C = beta C */
        if (beta == 0) memset(cm, 0, (size_t)(m * n) * hg_dtype_size(dt));
        return;
    }
    int lda = (int)(ta ? m : k), ldb = (int)(tb ? k : n), ldc = (int)n;
    enum CBLAS_TRANSPOSE TA = ta ? CblasTrans : CblasNoTrans, TB = tb ? CblasTrans : CblasNoTrans;
    if (dt == HG_F32)
        cblas_sgemm(CblasRowMajor, TA, TB, (int)m, (int)n, (int)k, 1.0f, a, lda, b, ldb, (float)beta, cm, ldc);
    else
        cblas_dgemm(CblasRowMajor, TA, TB, (int)m, (int)n, (int)k, 1.0, a, lda, b, ldb, beta, cm, ldc);
}

/* The sizes of one product, kept for the backward. */
typedef struct mm_params { int64_t batch, m, k, n; } mm_params;

/* Inner dims must agree, and every size must fit BLAS's int. */
static int mm_sizes_ok(const char *op, const hg_tensor *a, const hg_tensor *b, int64_t m, int64_t ka,
                       int64_t kb, int64_t n) {
    if (ka == kb && m <= INT32_MAX && ka <= INT32_MAX && n <= INT32_MAX) return 0;
    char sa[96], sb[96];
    hg_tensor_shape_str(a, sa, sizeof sa);
    hg_tensor_shape_str(b, sb, sizeof sb);
    if (ka != kb) return hg_fail("%s: inner dims differ: %s @ %s", op, sa, sb);
    return hg_fail("%s: %s @ %s is too large for BLAS", op, sa, sb);
}

/* a (..., M, K) @ b (K, N) -> (..., M, N) */
hg_tensor *hg_matmul(hg_ctx *c, hg_tensor *a, hg_tensor *b) {
    if (!a || !b) return NULL;
    if (hg_check_dtypes("matmul", a, b)) return NULL;
    if (a->ndim < 2 || b->ndim != 2) {
        char sa[96], sb[96];
        hg_fail("matmul: needs (..., M, K) @ (K, N), got %s @ %s", hg_tensor_shape_str(a, sa, sizeof sa),
                hg_tensor_shape_str(b, sb, sizeof sb));
        return NULL;
    }
    int64_t k = a->shape[a->ndim - 1], n = b->shape[1], m = hg_numel(a->ndim - 1, a->shape);
    if (mm_sizes_ok("matmul", a, b, m, k, b->shape[0], n)) return NULL;
    int64_t shape[HG_MAX_DIMS];
    memcpy(shape, a->shape, sizeof shape);
    shape[a->ndim - 1] = n;
    mm_params *p = hg_alloc(c, sizeof *p);
    hg_tensor *out = p ? hg_out(c, a->dtype, a->ndim, shape) : NULL;
    if (!out) return NULL;
    *p = (mm_params){1, m, k, n};
    gemm(a->dtype, false, false, m, n, k, a->data, b->data, 0, out->data);
    return hg_record(c, HG_OP_MATMUL, out, 2, (hg_tensor *[]){a, b}, p);
}

/* One pair's backward: dA += G B^T, dB += A^T G. */
static void mm_backward_pair(hg_dtype dt, const mm_params *p, const void *a, const void *b,
                             const void *g, void *ga, void *gb) {
    if (ga) gemm(dt, false, true, p->m, p->k, p->n, g, b, 1, ga);
    if (gb) gemm(dt, true, false, p->k, p->n, p->m, a, g, 1, gb);
}

void hg_matmul_backward(hg_ctx *c, hg_node *n) {
    const mm_params *p = n->params;
    hg_tensor *ga = hg_grad(c, n->in[0]), *gb = hg_grad(c, n->in[1]);
    mm_backward_pair(n->out->dtype, p, n->in[0]->data, n->in[1]->data, n->out->grad->data,
                     ga ? ga->data : NULL, gb ? gb->data : NULL);
}

/* a (B, M, K) @ b (B, K, N) -> (B, M, N) */
hg_tensor *hg_bmm(hg_ctx *c, hg_tensor *a, hg_tensor *b) {
    if (!a || !b) return NULL;
    if (hg_check_dtypes("bmm", a, b)) return NULL;
    char sa[96], sb[96];
    if (a->ndim != 3 || b->ndim != 3 || a->shape[0] != b->shape[0]) {
        hg_fail("bmm: needs (B, M, K) @ (B, K, N), got %s @ %s", hg_tensor_shape_str(a, sa, sizeof sa),
                hg_tensor_shape_str(b, sb, sizeof sb));
        return NULL;
    }
    if (mm_sizes_ok("bmm", a, b, a->shape[1], a->shape[2], b->shape[1], b->shape[2])) return NULL;
    mm_params *p = hg_alloc(c, sizeof *p);
    hg_tensor *out = p ? hg_out(c, a->dtype, HG_SHAPE(a->shape[0], a->shape[1], b->shape[2])) : NULL;
    if (!out) return NULL;
    *p = (mm_params){a->shape[0], a->shape[1], a->shape[2], b->shape[2]};
    size_t es = hg_dtype_size(a->dtype);
    for (int64_t i = 0; i < p->batch; i++)
        gemm(a->dtype, false, false, p->m, p->n, p->k, (const char *)a->data + (size_t)(i * p->m * p->k) * es,
             (const char *)b->data + (size_t)(i * p->k * p->n) * es, 0,
             (char *)out->data + (size_t)(i * p->m * p->n) * es);
    return hg_record(c, HG_OP_BMM, out, 2, (hg_tensor *[]){a, b}, p);
}

void hg_bmm_backward(hg_ctx *c, hg_node *n) {
    const mm_params *p = n->params;
    hg_tensor *ga = hg_grad(c, n->in[0]), *gb = hg_grad(c, n->in[1]);
    size_t es = hg_dtype_size(n->out->dtype);
    size_t sa = (size_t)(p->m * p->k) * es, sb = (size_t)(p->k * p->n) * es, sg = (size_t)(p->m * p->n) * es;
    for (int64_t i = 0; i < p->batch; i++)
        mm_backward_pair(n->out->dtype, p, (const char *)n->in[0]->data + i * sa,
                         (const char *)n->in[1]->data + i * sb, (const char *)n->out->grad->data + i * sg,
                         ga ? (char *)ga->data + i * sa : NULL, gb ? (char *)gb->data + i * sb : NULL);
}
