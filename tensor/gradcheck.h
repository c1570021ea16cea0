/* Gradient checking as a feature: compare the engine's gradients of any function of tensors
 * with central finite differences in double precision.
 *
 * The function may return a tensor of any shape; it is reduced to the scalar
 * L = sum_i w_i out_i with fixed random weights w (so every output element is checked, and a
 * wrong rule cannot hide behind a symmetric sum). For each input coordinate x_k:
 *   numeric_k = (L(x + eps e_k) - L(x - eps e_k)) / (2 eps)
 * and it passes when |analytic_k - numeric_k| <= atol + rtol * |numeric_k|.
 * Coordinates at kinks (ReLU at 0, an argmin switching) are skipped when the two one-sided
 * slopes disagree by more than `kink` (relative), or when the user's skip() says so; when more
 * coordinates are skipped than checked, a warning line goes to stderr
 * ("hexgrad: warning: gradcheck skipped S of N coordinates ...") and the result stands.
 *
 * The function must be deterministic: before differencing, it is evaluated twice more at the
 * given point, and if the three values of L differ (beyond 1e-12 relative) gradcheck fails
 * with -1 and an hg_error() saying the function is not deterministic (e.g. it samples random
 * points with a generator that is not reseeded on every call). */
#ifndef HG_GRADCHECK_H
#define HG_GRADCHECK_H
#include "tensor.h"

typedef hg_tensor *(*hg_gc_fn)(hg_ctx *c, hg_tensor *const *inputs, void *user);

typedef struct hg_gc_opts {
    double eps;          /* step; default 1e-6 */
    double atol, rtol;   /* defaults 1e-8 and 1e-6 */
    double kink;         /* 0: off; e.g. 1e-2 skips coordinates whose one-sided slopes differ */
    bool (*skip)(int input, int64_t index, void *user);
    int64_t max_coords;  /* per input, 0 = all; otherwise an even spread of coordinates */
    uint64_t seed;       /* for the projection weights */
    uint32_t constant_mask; /* bit i set: input i is held constant (not checked) */
} hg_gc_opts;

typedef struct hg_gc_result {
    int64_t checked, skipped, failed;
    double max_abs_err;              /* over checked coordinates */
    int worst_input;                 /* where |analytic - numeric| - tol is largest */
    int64_t worst_index;
    double worst_analytic, worst_numeric;
} hg_gc_result;

/* Inputs must be float64; they are copied, never modified. Returns 0 if every checked coordinate passes, 1 if some
 * fail (hg_error() describes the worst), -1 on error (hg_error() says why). res may be NULL. */
int hg_gradcheck(hg_gc_fn f, int n_in, hg_tensor *const *inputs, void *user,
                 const hg_gc_opts *opts, hg_gc_result *res);

#endif
