/* Adam and SGD with torch.optim's update rules, written in the same order of operations (so a
 * float64 run follows PyTorch's trajectory to rounding). A step is one loop over the flat
 * parameter buffer, taken run by run over the parameters that are not frozen. */
#include "optim.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "core_ops.h"

/* The next maximal run [lo, hi) of consecutive unfrozen parameters at or after item *i. */
static bool next_run(const hg_params *p, int *i, int64_t *lo, int64_t *hi) {
    while (*i < p->n && p->items[*i].frozen) (*i)++;
    if (*i >= p->n) return false;
    *lo = p->items[*i].offset;
    while (*i < p->n && !p->items[*i].frozen) (*i)++;
    *hi = *i < p->n ? p->items[*i].offset : p->numel;
    return true;
}

/* 0 if every gradient an update would read is finite, else -1 naming the parameter. */
static int grads_finite(const char *opt, const hg_params *p) {
    for (int i = 0; i < p->n; i++) {
        const hg_param *it = &p->items[i];
        if (it->frozen) continue;
        int64_t n = it->value->numel, bad = -1;
        HG_DISPATCH(p->dtype, {
            const real *g = (const real *)p->grad + it->offset;
            for (int64_t k = 0; k < n && bad < 0; k++) if (!isfinite(g[k])) bad = k;
        });
        if (bad >= 0)
            return hg_fail("%s: gradient of %s is not finite at element %lld; nothing updated", opt,
                           it->name, (long long)bad);
    }
    return 0;
}

static int state_matches(const char *opt, const hg_params *p, int64_t numel) {
    if (p->numel == numel) return 0;
    return hg_fail("%s: the parameter store has %lld elements, the optimizer was made for %lld "
                   "(create it after the last parameter)", opt, (long long)p->numel, (long long)numel);
}

static void *state_new(const hg_params *p) {
    void *s = calloc((size_t)(p->numel ? p->numel : 1), hg_dtype_size(p->dtype));
    if (!s) hg_fail("optimizer: cannot allocate state for %lld elements", (long long)p->numel);
    return s;
}

/* ---- Adam ------------------------------------------------------------------------------ */

hg_adam *hg_adam_new(hg_params *p, double lr) {
    if (!p) { hg_fail("adam: no parameter store"); return NULL; }
    hg_adam *o = calloc(1, sizeof *o);
    if (!o) { hg_fail("adam: out of memory"); return NULL; }
    *o = (hg_adam){.params = p, .lr = lr, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .numel = p->numel};
    o->m = state_new(p);
    o->v = state_new(p);
    if (!o->m || !o->v) { hg_adam_free(o); return NULL; }
    return o;
}

void hg_adam_free(hg_adam *o) {
    if (!o) return;
    free(o->m);
    free(o->v);
    free(o);
}

/* With t = step after increment, for every unfrozen element:
 *   g = grad + wd p
 *   m = beta1 m + (1 - beta1) g
 *   v = beta2 v + (1 - beta2) g^2
 *   p -= lr / (1 - beta1^t) * m / (sqrt(v) / sqrt(1 - beta2^t) + eps) */
int hg_adam_step(hg_adam *o) {
    hg_params *p = o->params;
    if (!(o->lr >= 0) || !(o->eps >= 0) || !(o->beta1 >= 0 && o->beta1 < 1) ||
        !(o->beta2 >= 0 && o->beta2 < 1) || !(o->weight_decay >= 0))
        return hg_fail("adam: invalid settings lr %g betas (%g, %g) eps %g weight_decay %g", o->lr,
                       o->beta1, o->beta2, o->eps, o->weight_decay);
    if (state_matches("adam", p, o->numel) || grads_finite("adam", p)) return -1;
    if (o->step < 0 || o->step >= ((int64_t)1 << 53)) /* a corrupt count: no overflow, no NaN */
        return hg_fail("adam: step count %lld out of range [0, 2^53)", (long long)o->step);
    o->step++;
    double t = (double)o->step;
    double step_size = o->lr / (1 - pow(o->beta1, t));
    double bc2_sqrt = sqrt(1 - pow(o->beta2, t));
    int i = 0;
    int64_t lo, hi;
    while (next_run(p, &i, &lo, &hi)) {
        HG_DISPATCH(p->dtype, {
            real *w = (real *)p->data + lo, *m = (real *)o->m + lo, *v = (real *)o->v + lo;
            const real *gr = (const real *)p->grad + lo;
            /* coefficients formed in double and rounded once, as torch does for float32 */
            const real b1 = (real)o->beta1, b2 = (real)o->beta2, wd = (real)o->weight_decay;
            const real one_b1 = (real)(1 - o->beta1), one_b2 = (real)(1 - o->beta2);
            const real eps = (real)o->eps, ss = (real)step_size, bc2 = (real)bc2_sqrt;
            HG_FLAT_LOOP(hi - lo, k, {
                real g = wd != 0 ? gr[k] + wd * w[k] : gr[k];
                m[k] = m[k] * b1 + g * one_b1;
                v[k] = v[k] * b2 + one_b2 * g * g;
                real denom = (real)sqrt(v[k]) / bc2 + eps;
                w[k] += -ss * (m[k] / denom);
            });
        });
    }
    return 0;
}

/* ---- SGD ------------------------------------------------------------------------------- */

hg_sgd *hg_sgd_new(hg_params *p, double lr, double momentum) {
    if (!p) { hg_fail("sgd: no parameter store"); return NULL; }
    hg_sgd *o = calloc(1, sizeof *o);
    if (!o) { hg_fail("sgd: out of memory"); return NULL; }
    *o = (hg_sgd){.params = p, .lr = lr, .momentum = momentum, .numel = p->numel};
    if (momentum != 0 && !(o->buf = state_new(p))) { free(o); return NULL; }
    return o;
}

void hg_sgd_free(hg_sgd *o) {
    if (!o) return;
    free(o->buf);
    free(o);
}

/* For every unfrozen element:
 *   d = grad + wd p
 *   momentum: buf = d on the first step, else buf = momentum buf + (1 - dampening) d;
 *             d = d + momentum buf (nesterov) or d = buf
 *   p -= lr d */
int hg_sgd_step(hg_sgd *o) {
    hg_params *p = o->params;
    if (!(o->lr >= 0) || !(o->momentum >= 0) || !(o->weight_decay >= 0) || isnan(o->dampening))
        return hg_fail("sgd: invalid settings lr %g momentum %g dampening %g weight_decay %g", o->lr,
                       o->momentum, o->dampening, o->weight_decay);
    if (o->nesterov && (o->momentum <= 0 || o->dampening != 0))
        return hg_fail("sgd: nesterov needs momentum > 0 and dampening 0 (have %g and %g)",
                       o->momentum, o->dampening);
    if (state_matches("sgd", p, o->numel) || grads_finite("sgd", p)) return -1;
    bool use_buf = o->momentum != 0, first = o->step == 0;
    if (use_buf && !o->buf) { /* momentum switched on after creation: starts now, as torch */
        if (!(o->buf = state_new(p))) return -1;
        first = true;
    }
    o->step++;
    int i = 0;
    int64_t lo, hi;
    while (next_run(p, &i, &lo, &hi)) {
        HG_DISPATCH(p->dtype, {
            real *w = (real *)p->data + lo, *buf = use_buf ? (real *)o->buf + lo : NULL;
            const real *gr = (const real *)p->grad + lo;
            const real lr = (real)o->lr, mu = (real)o->momentum, damp = (real)(1 - o->dampening);
            const real wd = (real)o->weight_decay;
            const bool nesterov = o->nesterov;
            HG_FLAT_LOOP(hi - lo, k, {
                real d = wd != 0 ? gr[k] + wd * w[k] : gr[k];
                if (buf) {
                    buf[k] = first ? d : buf[k] * mu + damp * d;
                    d = nesterov ? d + mu * buf[k] : buf[k];
                }
                w[k] += -lr * d;
            });
        });
    }
    return 0;
}
