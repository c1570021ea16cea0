#include "gradcheck.h"
#include "rng.h"
#include <math.h>
#include <stdio.h>
#include <string.h>

/* L = sum w_i out_i, evaluated in double. */
static double project(const hg_tensor *out, const double *w) {
    double s = 0;
    for (int64_t i = 0; i < out->numel; i++) s += w[i] * hg_tensor_get(out, i);
    return s;
}

/* Evaluate L at the inputs' current values without recording a graph. */
static int eval(hg_ctx *c, hg_gc_fn f, hg_tensor *const *in, void *user, const double *w,
                int64_t n_out, double *L) {
    size_t mark = hg_arena_mark(c->step);
    bool was = hg_set_grad_enabled(c, false);
    hg_tensor *out = f(c, in, user);
    hg_set_grad_enabled(c, was);
    if (!out) return -1;
    if (out->numel != n_out) return hg_fail("gradcheck: output size changed between evaluations");
    *L = project(out, w);
    hg_arena_release(c->step, mark);
    return 0;
}

int hg_gradcheck(hg_gc_fn f, int n_in, hg_tensor *const *inputs, void *user,
                 const hg_gc_opts *opts, hg_gc_result *res) {
    hg_gc_opts o = opts ? *opts : (hg_gc_opts){0};
    if (o.eps <= 0) o.eps = 1e-6;
    if (o.atol <= 0) o.atol = 1e-8;
    if (o.rtol <= 0) o.rtol = 1e-6;
    hg_gc_result r = {.worst_input = -1, .worst_index = -1};
    if (n_in < 1 || n_in > 32) return hg_fail("gradcheck: %d inputs (1 to 32 supported)", n_in);
    for (int i = 0; i < n_in; i++) {
        if (!inputs[i]) return hg_fail("gradcheck: input %d is NULL", i);
        if (inputs[i]->dtype != HG_F64) return hg_fail("gradcheck: input %d is %s; use float64",
                                                       i, hg_dtype_name(inputs[i]->dtype));
    }
    hg_ctx *c = hg_ctx_new((size_t)4 << 30, (size_t)4 << 30);
    hg_arena *own = hg_arena_new("gradcheck", (size_t)4 << 30);
    int status = -1;
    if (!c || !own) goto done;

    hg_tensor *in[32];
    for (int i = 0; i < n_in; i++) {
        in[i] = hg_tensor_copy(own, inputs[i]);
        if (!in[i]) goto done;
        if (!(o.constant_mask >> i & 1) && hg_tensor_requires_grad(own, in[i])) goto done;
    }
    hg_tensor *out = f(c, in, user);
    if (!out) goto done;
    if (out->dtype != HG_F64) { hg_fail("gradcheck: the function returned %s; use float64 throughout",
                                        hg_dtype_name(out->dtype)); goto done; }
    int64_t n_out = out->numel;
    hg_tensor *seed = hg_tensor_new(own, HG_F64, out->ndim, out->shape);
    if (!seed) goto done;
    hg_rng rng;
    hg_rng_seed(&rng, o.seed ? o.seed : 0x9e3779b97f4a7c15ull);
    double *w = seed->data;
    for (int64_t i = 0; i < n_out; i++) w[i] = 0.5 + hg_rng_uniform(&rng); /* in [0.5, 1.5) */
    if (!out->requires_grad) {
        /* Nothing depends on the inputs: the analytic gradient is zero everywhere. */
        for (int i = 0; i < n_in; i++) hg_tensor_zero_grad(in[i]);
    } else if (hg_backward_with(c, out, seed)) {
        goto done;
    }
    double L_rec = project(out, w);
    hg_ctx_reset(c);

    /* A function that draws random numbers inside (samples points, dropout) has no derivative
     * to check: its finite differences are noise and the kink test would skip nearly every
     * coordinate. Evaluate it twice more at the same point; the three values must agree to
     * rounding (1e-12 relative; any reordering of a float64 sum stays far below that). */
    double L_a, L_b;
    if (eval(c, f, in, user, w, n_out, &L_a) || eval(c, f, in, user, w, n_out, &L_b)) goto done;
    double L_tol = 1e-12 * fmax(1.0, fabs(L_rec));
    if (!(fabs(L_a - L_rec) <= L_tol && fabs(L_b - L_rec) <= L_tol)) {
        hg_fail("gradcheck: the function is not deterministic: three evaluations at the same "
                "point gave %.17g, %.17g and %.17g (does it draw random numbers? seed its "
                "generator identically on every call)", L_rec, L_a, L_b);
        goto done;
    }

    double worst_excess = -INFINITY;
    for (int i = 0; i < n_in; i++) {
        if (o.constant_mask >> i & 1) continue;
        double *x = in[i]->data;
        const double *g = in[i]->grad->data;
        int64_t n = in[i]->numel;
        int64_t stride = (o.max_coords > 0 && n > o.max_coords) ? n / o.max_coords : 1;
        for (int64_t k = 0; k < n; k += stride) {
            if (o.skip && o.skip(i, k, user)) { r.skipped++; continue; }
            double x0 = x[k], Lp, Lm, L0 = 0;
            x[k] = x0 + o.eps;
            if (eval(c, f, in, user, w, n_out, &Lp)) goto done;
            x[k] = x0 - o.eps;
            if (eval(c, f, in, user, w, n_out, &Lm)) goto done;
            x[k] = x0;
            double numeric = (Lp - Lm) / (2 * o.eps);
            if (o.kink > 0) {
                if (eval(c, f, in, user, w, n_out, &L0)) goto done;
                double right = (Lp - L0) / o.eps, left = (L0 - Lm) / o.eps;
                if (fabs(right - left) > o.kink * (1 + fabs(numeric))) { r.skipped++; continue; }
            }
            double err = fabs(g[k] - numeric), tol = o.atol + o.rtol * fabs(numeric);
            r.checked++;
            if (err > r.max_abs_err) r.max_abs_err = err;
            if (!(err <= tol)) r.failed++; /* NaN fails too */
            double excess = isnan(err) ? INFINITY : err - tol;
            if (excess > worst_excess) {
                worst_excess = excess;
                r.worst_input = i; r.worst_index = k;
                r.worst_analytic = g[k]; r.worst_numeric = numeric;
            }
        }
    }
    if (r.skipped > r.checked)
        fprintf(stderr, "hexgrad: warning: gradcheck skipped %lld of %lld coordinates (%s); only "
                "%lld checked\n", (long long)r.skipped, (long long)(r.skipped + r.checked),
                o.skip && o.kink > 0 ? "kinks and skip()" : o.skip ? "skip()" : "kinks: the one-sided "
                "slopes disagree", (long long)r.checked);
    if (r.failed) {
        hg_fail("gradcheck: %lld of %lld coordinates differ; worst: input %d index %lld, "
                "analytic %.10g vs numeric %.10g", (long long)r.failed, (long long)r.checked,
                r.worst_input, (long long)r.worst_index, r.worst_analytic, r.worst_numeric);
        status = 1;
    } else {
        status = 0;
    }
done:
    if (res) *res = r;
    hg_ctx_free(c);
    hg_arena_free(own);
    return status;
}
