/* Internal to losses/: what the ops on a tet mesh's nodes share (arap.c, validity.c): the
 * check of the node tensor against the rest shape, and the backward from per-tet gradients
 * dL/dF to node gradients (corner slots, then a deterministic per-node gather). */
#ifndef HG_LOSSES_TET_GRAD_H
#define HG_LOSSES_TET_GRAD_H
#include "losses.h"
#include "../tensor/op.h"
#include <math.h>

static inline int hg_tet_check_nodes(const char *op, const hg_tensor *X, const hg_tet_rest *rest) {
    char sh[96];
    if (!rest) return hg_fail("%s: rest shape is NULL", op);
    if (X->ndim != 2 || X->shape[1] != 3 || X->shape[0] != rest->n_nodes)
        return hg_fail("%s: X must be (%lld, 3) like the rest shape, got %s", op,
                       (long long)rest->n_nodes, hg_tensor_shape_str(X, sh, sizeof sh));
    HG_DISPATCH(X->dtype, {
        const real *x = X->data;
        for (int64_t i = 0; i < X->numel; i++)
            if (!isfinite(x[i]))
                return hg_fail("%s: X has a non-finite coordinate at node %lld", op, (long long)(i / 3));
    });
    return 0;
}

/* gX[v] += sum over v's (tet, corner) slots of corner (T, 4, 3) */
#define GATHER_NODES(real, rest, corner, gx)                                               \
    do {                                                                                   \
        const int64_t nv_ = (rest)->n_nodes;                                               \
        _Pragma("omp parallel for schedule(static) if (nv_ > 4096)")                       \
        for (int64_t v = 0; v < nv_; v++) {                                                \
            double acc[3] = {0, 0, 0};                                                     \
            for (int64_t e = (rest)->node_start[v]; e < (rest)->node_start[v + 1]; e++) { \
                const real *cv = (corner) + 3 * (rest)->node_inc[e];                       \
                acc[0] += cv[0]; acc[1] += cv[1]; acc[2] += cv[2];                         \
            }                                                                              \
            (gx)[3 * v] += (real)acc[0]; (gx)[3 * v + 1] += (real)acc[1];                  \
            (gx)[3 * v + 2] += (real)acc[2];                                               \
        }                                                                                  \
    } while (0)

/* From gF (one tet) to its corner gradients: F = Ds Dm^-1, so gDs = gF Dm^-T; Ds column k is
 * x_{k+1} - x_0: g x_{k+1} = gDs[:, k], g x_0 = -sum_k gDs[:, k]. */
#define CORNERS_FROM_GF(gf, dmi, out)                                                      \
    do {                                                                                   \
        for (int i_ = 0; i_ < 3; i_++) {                                                   \
            double s_ = 0;                                                                 \
            for (int k_ = 0; k_ < 3; k_++) {                                               \
                double gds_ = (gf)[3 * i_] * (dmi)[3 * k_] + (gf)[3 * i_ + 1] * (dmi)[3 * k_ + 1] + \
                              (gf)[3 * i_ + 2] * (dmi)[3 * k_ + 2];                        \
                (out)[3 * (k_ + 1) + i_] = gds_;                                           \
                s_ += gds_;                                                                \
            }                                                                              \
            (out)[i_] = -s_;                                                               \
        }                                                                                  \
    } while (0)

/* The backward of an op L = mean over rest's tets of f(F_t) on the nodes n->in[0], from the
 * forward's saved G = df/dF (T, 9), in X's dtype (arap.c). */
void hg_tet_mean_backward(hg_ctx *c, hg_node *n, const hg_tet_rest *rest, const void *G);

#endif
