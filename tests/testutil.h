/* Shared helpers for the cmocka tests: .npy fixtures, closeness checks, gradcheck asserts.
 * Header-only (static functions) so each test binary stays self-contained. */
#ifndef HG_TESTUTIL_H
#define HG_TESTUTIL_H
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>
#include "tensor/tensor.h"
#include "tensor/gradcheck.h"
#include "tensor/rng.h"

/* Assert that an expression returning a pointer is non-NULL; on failure print hg_error(). */
#define OK_PTR(expr)                                                                        \
    ({                                                                                      \
        __typeof__(expr) ok_ptr_v_ = (expr);                                                \
        if (!ok_ptr_v_) fail_msg("%s returned NULL: %s", #expr, hg_error());                 \
        ok_ptr_v_;                                                                          \
    })
#define OK_INT(expr)                                                                        \
    do {                                                                                    \
        int ok_int_v_ = (expr);                                                             \
        if (ok_int_v_ != 0) fail_msg("%s returned %d: %s", #expr, ok_int_v_, hg_error());    \
    } while (0)

/* Gradcheck must pass; on failure the message names the worst coordinate. */
#define GRADCHECK(f, n, inputs, user, opts)                                                 \
    do {                                                                                    \
        hg_gc_result gc_r_;                                                                 \
        int gc_s_ = hg_gradcheck((f), (n), (inputs), (user), (opts), &gc_r_);               \
        if (gc_s_ != 0) fail_msg("gradcheck %s: %s", #f, hg_error());                       \
        assert_true(gc_r_.checked > 0);                                                     \
    } while (0)

/* |a - b| <= tol (cmocka 1.1 has no assert_double_equal). */
#define assert_near(a, b, tol)                                                              \
    do {                                                                                    \
        double near_a_ = (a), near_b_ = (b);                                                \
        if (!(fabs(near_a_ - near_b_) <= (tol)))                                            \
            fail_msg("%s = %.12g, expected %.12g (tol %g)", #a, near_a_, near_b_, (double)(tol)); \
    } while (0)

/* Element-wise |a - b| <= atol + rtol |b|, reporting the first offender. */
static inline void assert_close_arrays(const char *what, int64_t n, const hg_tensor *a,
                                       const hg_tensor *b, double rtol, double atol) {
    if (a->numel != n || b->numel != n)
        fail_msg("%s: sizes %lld and %lld, expected %lld", what, (long long)a->numel,
                 (long long)b->numel, (long long)n);
    for (int64_t i = 0; i < n; i++) {
        double x = hg_tensor_get(a, i), y = hg_tensor_get(b, i);
        if (!(fabs(x - y) <= atol + rtol * fabs(y)))
            fail_msg("%s: element %lld is %.9g, expected %.9g", what, (long long)i, x, y);
    }
}
#define assert_close(a, b, rtol, atol) assert_close_arrays(#a, (b)->numel, (a), (b), (rtol), (atol))

/* Random tensor in [lo, hi) in arena `a`. */
static inline hg_tensor *rand_tensor(hg_arena *a, hg_rng *r, hg_dtype dt, int ndim, const int64_t *shape,
                                     double lo, double hi) {
    hg_tensor *t = hg_tensor_new(a, dt, ndim, shape);
    if (t) hg_tensor_uniform(t, r, lo, hi);
    return t;
}

/* Read a NumPy .npy file (little-endian float32, float64 or int64, C order, version 1/2)
 * into a tensor of dtype `as` (int64 data is converted). Returns NULL and fails the test on
 * any problem. Fixtures are written by the scripts in tests/fixtures/ with /usr/bin/python3. */
static inline hg_tensor *load_npy(hg_arena *a, const char *path, hg_dtype as) {
    FILE *f = fopen(path, "rb");
    if (!f) { fail_msg("fixture %s: cannot open", path); return NULL; }
    unsigned char magic[8];
    if (fread(magic, 1, 8, f) != 8 || memcmp(magic, "\x93NUMPY", 6)) {
        fclose(f); fail_msg("fixture %s: not an .npy file", path); return NULL;
    }
    uint32_t hlen = 0;
    unsigned char lb[4] = {0};
    size_t lsize = magic[6] == 1 ? 2 : 4;
    if (fread(lb, 1, lsize, f) != lsize) { fclose(f); fail_msg("fixture %s: truncated", path); return NULL; }
    hlen = lb[0] | lb[1] << 8 | (lsize == 4 ? (uint32_t)lb[2] << 16 | (uint32_t)lb[3] << 24 : 0);
    char *h = calloc(1, hlen + 1);
    if (fread(h, 1, hlen, f) != hlen) { free(h); fclose(f); fail_msg("fixture %s: truncated", path); return NULL; }
    int src = strstr(h, "'<f4'") ? 4 : strstr(h, "'<f8'") ? 8 : strstr(h, "'<i8'") ? -8 : 0;
    if (!src || strstr(h, "'fortran_order': True")) {
        fclose(f); fail_msg("fixture %s: unsupported header %s", path, h); free(h); return NULL;
    }
    int64_t shape[HG_MAX_DIMS];
    int nd = 0;
    char *p = strchr(strstr(h, "'shape'"), '(') + 1;
    while (*p && *p != ')') {
        char *end;
        long long v = strtoll(p, &end, 10);
        if (end == p) { p++; continue; }
        shape[nd++] = v;
        p = end;
    }
    free(h);
    hg_tensor *t = hg_tensor_new(a, as, nd, shape);
    size_t es = (size_t)(src < 0 ? -src : src);
    unsigned char *buf = malloc(es * (size_t)(t->numel ? t->numel : 1));
    if (fread(buf, es, (size_t)t->numel, f) != (size_t)t->numel) {
        free(buf); fclose(f); fail_msg("fixture %s: data truncated", path); return NULL;
    }
    fclose(f);
    for (int64_t i = 0; i < t->numel; i++) {
        double v;
        if (src == 4) { float x; memcpy(&x, buf + 4 * i, 4); v = x; }
        else if (src == 8) memcpy(&v, buf + 8 * i, 8);
        else { int64_t x; memcpy(&x, buf + 8 * i, 8); v = (double)x; }
        hg_tensor_set(t, i, v);
    }
    free(buf);
    return t;
}

/* f's output and its inputs' gradients (of sum(w out) with fixed weights w) computed with
 * OpenMP on 1, 2 and 3 threads must be equal bit for bit: results may not depend on the
 * thread count (fixed partitions, tensor.h's HG_DET_SUM). The inputs must be leaves; their
 * gradients are set up and reset here. */
#include <omp.h>
typedef struct thread_run { int64_t n; unsigned char *bytes; } thread_run;
static inline thread_run thread_run_once(hg_gc_fn f, int n_in, hg_tensor *const *in, void *user) {
    hg_ctx *c = hg_ctx_new(1 << 28, 1 << 28);
    if (!c) fail_msg("context: %s", hg_error());
    for (int i = 0; i < n_in; i++) {
        in[i]->requires_grad = true;
        if (!in[i]->grad && !(in[i]->grad = hg_tensor_like(c->step, in[i]))) fail_msg("%s", hg_error());
        hg_tensor_zero_grad(in[i]);
    }
    hg_tensor *out = f(c, in, user);
    if (!out) fail_msg("f: %s", hg_error());
    hg_tensor *w = hg_tensor_new(c->step, out->dtype, out->ndim, out->shape);
    hg_rng r;
    hg_rng_seed(&r, 99);
    hg_tensor_uniform(w, &r, -1, 1);
    if (hg_backward_with(c, out, w)) fail_msg("backward: %s", hg_error());
    thread_run run = {0, NULL};
    for (int i = -1; i < n_in; i++) run.n += (i < 0 ? out : in[i]->grad)->numel * (int64_t)hg_dtype_size(out->dtype);
    run.bytes = malloc((size_t)run.n);
    int64_t at = 0;
    for (int i = -1; i < n_in; i++) {
        const hg_tensor *t = i < 0 ? out : in[i]->grad;
        size_t b = (size_t)t->numel * hg_dtype_size(t->dtype);
        memcpy(run.bytes + at, t->data, b);
        at += (int64_t)b;
    }
    for (int i = 0; i < n_in; i++) in[i]->grad = NULL, in[i]->requires_grad = false;
    hg_ctx_free(c);
    return run;
}
static inline void assert_thread_invariant(const char *what, hg_gc_fn f, int n_in, hg_tensor *const *in,
                                           void *user) {
    const int saved = omp_get_max_threads();
    omp_set_num_threads(1);
    thread_run one = thread_run_once(f, n_in, in, user);
    for (int t = 2; t <= 3; t++) {
        omp_set_num_threads(t);
        thread_run many = thread_run_once(f, n_in, in, user);
        if (many.n != one.n || memcmp(many.bytes, one.bytes, (size_t)one.n))
            fail_msg("%s: output or gradients on %d threads differ from 1 thread's", what, t);
        free(many.bytes);
    }
    free(one.bytes);
    omp_set_num_threads(saved);
}

#endif
