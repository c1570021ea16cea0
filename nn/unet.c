/* The paper's 3D U-Net (architecture, names and taps documented in unet.h). */
#include "unet.h"
#include "module.h"
#include <math.h>
#include <stdio.h>
#include <string.h>

/* One convolution: torch name, Cin and Cout as (multiple of B) + (absolute), kernel size,
 * stride, and whether it is one of the final 1x1 convs that start near zero. */
typedef struct conv_spec {
    const char *name;        /* the authors' Net (dcvm/models/unet3d_mtm_only_displacements.py) */
    const char *legacy;      /* this project's names before (checkpoints written with them load) */
    int cin_b, cin_abs, cout_b, cout_abs;
    int k, stride;
    bool small_init;
} conv_spec;

static const conv_spec specs[HG_UNET_N_WEIGHTS] = {
    [HG_UNET_C1_1] = {"conv3d_c1_1.weight", "c1_1.weight", 0, 1, 1, 0, 3, 1, false},
    [HG_UNET_C1_2] = {"conv3d_c1_2.weight", "c1_2.weight", 1, 0, 1, 0, 3, 1, false},
    [HG_UNET_LC1] = {"lrelu_conv_c1.1.weight", "lc1.1.weight", 1, 0, 1, 0, 3, 1, false},
    [HG_UNET_C2] = {"conv3d_c2.weight", "c2.weight", 1, 0, 2, 0, 3, 2, false},
    [HG_UNET_N2] = {"norm_lrelu_conv_c2.2.weight", "n2.2.weight", 2, 0, 2, 0, 3, 1, false},
    [HG_UNET_C3] = {"conv3d_c3.weight", "c3.weight", 2, 0, 4, 0, 3, 2, false},
    [HG_UNET_N3] = {"norm_lrelu_conv_c3.2.weight", "n3.2.weight", 4, 0, 4, 0, 3, 1, false},
    [HG_UNET_C4] = {"conv3d_c4.weight", "c4.weight", 4, 0, 8, 0, 3, 2, false},
    [HG_UNET_N4] = {"norm_lrelu_conv_c4.2.weight", "n4.2.weight", 8, 0, 8, 0, 3, 1, false},
    [HG_UNET_C5] = {"conv3d_c5.weight", "c5.weight", 8, 0, 16, 0, 3, 2, false},
    [HG_UNET_N5] = {"norm_lrelu_conv_c5.2.weight", "n5.2.weight", 16, 0, 16, 0, 3, 1, false},
    [HG_UNET_L0U] = {"norm_lrelu_upscale_conv_norm_lrelu_l0.3.weight", "l0u.3.weight", 16, 0, 8, 0, 3, 1, false},
    [HG_UNET_L0] = {"conv3d_l0.weight", "l0.weight", 8, 0, 8, 0, 1, 1, false},
    [HG_UNET_L1C] = {"conv_norm_lrelu_l1.0.weight", "l1c.0.weight", 16, 0, 16, 0, 3, 1, false},
    [HG_UNET_L1] = {"conv3d_l1.weight", "l1.weight", 16, 0, 8, 0, 1, 1, false},
    [HG_UNET_L1U] = {"norm_lrelu_upscale_conv_norm_lrelu_l1.3.weight", "l1u.3.weight", 8, 0, 4, 0, 3, 1, false},
    [HG_UNET_L2C] = {"conv_norm_lrelu_l2.0.weight", "l2c.0.weight", 8, 0, 8, 0, 3, 1, false},
    [HG_UNET_L2] = {"conv3d_l2.weight", "l2.weight", 8, 0, 4, 0, 1, 1, false},
    [HG_UNET_L2U] = {"norm_lrelu_upscale_conv_norm_lrelu_l2.3.weight", "l2u.3.weight", 4, 0, 2, 0, 3, 1, false},
    [HG_UNET_L3C] = {"conv_norm_lrelu_l3.0.weight", "l3c.0.weight", 4, 0, 4, 0, 3, 1, false},
    [HG_UNET_L3] = {"conv3d_l3.weight", "l3.weight", 4, 0, 2, 0, 1, 1, false},
    [HG_UNET_L3U] = {"norm_lrelu_upscale_conv_norm_lrelu_l3.3.weight", "l3u.3.weight", 2, 0, 1, 0, 3, 1, false},
    [HG_UNET_L4C] = {"conv_norm_lrelu_l4.0.weight", "l4c.0.weight", 2, 0, 2, 0, 3, 1, false},
    [HG_UNET_L4] = {"conv3d_l4.weight", "l4.weight", 2, 0, 0, 3, 1, 1, true},
    [HG_UNET_DS2] = {"ds2_1x1_conv3d.weight", "ds2.weight", 8, 0, 0, 3, 1, 1, true},
    [HG_UNET_DS3] = {"ds3_1x1_conv3d.weight", "ds3.weight", 4, 0, 0, 3, 1, 1, true},
};

/* The optional bias of ds3 (cfg.ds3_bias), after all the weights as in the authors' state_dict. */
static const char *const ds3_bias_name = "ds3_1x1_conv3d.bias", *const ds3_bias_legacy = "ds3.bias";

const char *hg_unet_weight_name(hg_unet_weight i) {
    return (unsigned)i < HG_UNET_N_WEIGHTS ? specs[i].name : "?";
}

const char *hg_unet_legacy_name(const char *name, char *buf, size_t n) {
    size_t len = strlen(name);
    for (int i = 0; i <= HG_UNET_N_WEIGHTS; i++) {
        const char *now = i < HG_UNET_N_WEIGHTS ? specs[i].name : ds3_bias_name;
        const char *old = i < HG_UNET_N_WEIGHTS ? specs[i].legacy : ds3_bias_legacy;
        size_t k = strlen(now);
        /* "<prefix><name>", the prefix empty or ending in a dot */
        if (len < k || strcmp(name + len - k, now) || (len > k && name[len - k - 1] != '.')) continue;
        if ((size_t)snprintf(buf, n, "%.*s%s", (int)(len - k), name, old) >= n) return NULL;
        return buf;
    }
    return NULL;
}

void hg_unet_weight_shape(hg_unet_config cfg, hg_unet_weight i, int64_t shape[5]) {
    const conv_spec *s = &specs[i];
    shape[0] = (int64_t)s->cout_b * cfg.base + s->cout_abs;
    shape[1] = (int64_t)s->cin_b * cfg.base + s->cin_abs;
    shape[2] = shape[3] = shape[4] = s->k;
}

int64_t hg_unet_param_count(hg_unet_config cfg) {
    int64_t n = 0, shape[5];
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        hg_unet_weight_shape(cfg, (hg_unet_weight)i, shape);
        n += hg_numel(5, shape);
    }
    return n + (cfg.ds3_bias ? shape[0] : 0); /* shape: ds3's, the last */
}

int hg_unet_tap_channels(hg_unet_config cfg) { return 14 * cfg.base; }

static int check_config(hg_unet_config cfg) {
    if (cfg.base < 1) return hg_fail("unet: base width %d, must be >= 1", cfg.base);
    if (!(cfg.dropout >= 0 && cfg.dropout < 1)) return hg_fail("unet: dropout %g not in [0, 1)", cfg.dropout);
    if (!(cfg.eps > 0)) return hg_fail("unet: instance-norm eps %g must be > 0", cfg.eps);
    if (!(cfg.slope >= 0 && cfg.slope < 1)) return hg_fail("unet: leaky-relu slope %g not in [0, 1)", cfg.slope);
    return 0;
}

int hg_unet_init(hg_unet *m, hg_params *p, const char *prefix, hg_unet_config cfg, hg_rng *rng) {
    if (check_config(cfg)) return -1;
    memset(m, 0, sizeof *m);
    m->cfg = cfg;
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        int64_t shape[5];
        hg_unet_weight_shape(cfg, (hg_unet_weight)i, shape);
        hg_tensor *w = hg_param_prefixed(p, prefix, specs[i].name, 5, shape);
        if (!w) return -1;
        m->w[i] = w;
        if (!rng) continue;
        int64_t fan_in = shape[1] * shape[2] * shape[3] * shape[4];
        if (!specs[i].small_init || (cfg.zero_last && i == HG_UNET_DS3)) hg_init_kaiming_uniform(w, rng, fan_in);
        else if (!cfg.zero_last) hg_init_uniform(w, rng, -1e-3, 1e-3); /* else left 0 */
    }
    if (cfg.ds3_bias) {
        int64_t shape[5];
        hg_unet_weight_shape(cfg, HG_UNET_DS3, shape);
        if (!(m->ds3_bias = hg_param_prefixed(p, prefix, ds3_bias_name, 1, shape))) return -1;
        /* torch's Conv3d default: U(+-1/sqrt(fan_in)); else as the weight, U(+-1e-3) */
        double bound = cfg.zero_last ? 1 / sqrt((double)shape[1]) : 1e-3;
        if (rng) hg_init_uniform(m->ds3_bias, rng, -bound, bound);
    }
    return 0;
}

int hg_unet_bind(hg_unet *m, hg_params *p, const char *prefix, hg_unet_config cfg) {
    if (check_config(cfg)) return -1;
    memset(m, 0, sizeof *m);
    m->cfg = cfg;
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        char full[512];
        snprintf(full, sizeof full, "%s%s", prefix ? prefix : "", specs[i].name);
        hg_param *it = hg_params_find(p, full);
        if (!it) return hg_fail("unet: the store has no parameter %s", full);
        int64_t shape[5];
        hg_unet_weight_shape(cfg, (hg_unet_weight)i, shape);
        if (it->value->ndim != 5 || memcmp(it->value->shape, shape, sizeof shape)) {
            char a[96];
            return hg_fail("unet: %s has shape %s, B = %d needs (%lld, %lld, %d, %d, %d)", full,
                           hg_tensor_shape_str(it->value, a, sizeof a), cfg.base, (long long)shape[0],
                           (long long)shape[1], (int)shape[2], (int)shape[3], (int)shape[4]);
        }
        m->w[i] = it->value;
    }
    if (cfg.ds3_bias) {
        char full[512];
        snprintf(full, sizeof full, "%s%s", prefix ? prefix : "", ds3_bias_name);
        hg_param *it = hg_params_find(p, full);
        if (!it || it->value->ndim != 1 || it->value->shape[0] != 3)
            return hg_fail("unet: the store has no parameter %s of shape (3)", full);
        m->ds3_bias = it->value;
    }
    return 0;
}

/* ---- the forward pass ------------------------------------------------------------------ */

/* One pass: the model, where dropout draws from, and for inference (compact) the arenas:
 *   home   the caller's step arena: the results (allocated first) and above them the stack of
 *          encoder skips, marks[k] being the top of the stack below skip k;
 *   pp     two ping-pong arenas for everything else. Ops allocate in c->step = pp[cur]; at a
 *          KEEP point the listed survivors still in the other arena are copied over, the other
 *          arena is reset and becomes current. So a block's temporaries die one block later,
 *          and only survivors that cross a block boundary are ever copied. */
typedef struct pass {
    hg_ctx *c;
    const hg_unet *m;
    hg_rng *rng;
    bool compact;
    hg_arena *home, *pp[2];
    int cur;
    size_t marks[8];
    int n_marks;
    size_t home_start, peak; /* peak bytes held: allocations only grow inside a block, so the
                              * peak is at some block's end, where keep_vars measures it */
} pass;

/* x (N,Cin,D,H,W) -> (N,Cout,D/stride,...): 3x3x3 pad 1 or 1x1x1, no bias. */
static hg_tensor *conv(pass *r, hg_unet_weight i, hg_tensor *x) {
    int pad = specs[i].k == 3 ? 1 : 0;
    hg_tensor *bias = i == HG_UNET_DS3 ? r->m->ds3_bias : NULL; /* NULL unless cfg.ds3_bias */
    return hg_conv3d(r->c, x, r->m->w[i], bias, HG_CONV_ARGS(specs[i].stride, pad));
}
static hg_tensor *lrelu(pass *r, hg_tensor *x) { return hg_leaky_relu(r->c, x, r->m->cfg.slope); }
/* lrelu(inorm(x)) as one op (the same bits, one pass, no normalized volume kept) */
static hg_tensor *inorm_lrelu(pass *r, hg_tensor *x) {
    return hg_instance_norm_lrelu3d(r->c, x, r->m->cfg.eps, r->m->cfg.slope);
}
static hg_tensor *drop(pass *r, hg_tensor *x) { return hg_dropout3d(r->c, x, r->m->cfg.dropout, r->rng); }
static hg_tensor *up(pass *r, hg_tensor *x) { return hg_upsample_nearest3d(r->c, x, 2); }

/* torch's three Sequential blocks: nlc = [inorm, lrelu, conv], cnl = [conv, inorm, lrelu],
 * nluc = [inorm, lrelu, up x2, conv, inorm, lrelu]. */
static hg_tensor *nlc(pass *r, hg_unet_weight i, hg_tensor *x) { return conv(r, i, inorm_lrelu(r, x)); }
static hg_tensor *cnl(pass *r, hg_unet_weight i, hg_tensor *x) { return inorm_lrelu(r, conv(r, i, x)); }
static hg_tensor *nluc(pass *r, hg_unet_weight i, hg_tensor *x) {
    return inorm_lrelu(r, conv(r, i, up(r, inorm_lrelu(r, x))));
}
static hg_tensor *cat2(pass *r, hg_tensor *a, hg_tensor *b) { return hg_concat(r->c, 2, (hg_tensor *[]){a, b}, 1); }

static bool in_arena(const hg_arena *a, const hg_tensor *t) {
    const char *d = t->data;
    return d >= a->base && d < a->base + a->used;
}

/* Inference only (a no-op when recording), at the end of a block whose survivors are held by
 * vars[0..n) (NULL ones skipped: taps not asked for): drop the skips above marks[level] (their
 * decoder level consumed them); with push, move *vars[0], a new skip, onto the stack; carry
 * the other survivors into the current arena; reset the other one and switch to it. */
static int keep_vars(pass *r, int level, bool push, int n, hg_tensor **const *vars) {
    if (!r->compact) return 0;
    if (push && !*vars[0]) return -1; /* the op that made it failed; hg_error says why */
    hg_arena_release(r->home, r->marks[level]);
    r->n_marks = level + 1;
    if (push) {
        if (!(*vars[0] = hg_tensor_copy(r->home, *vars[0]))) return -1;
        r->marks[r->n_marks++] = hg_arena_mark(r->home);
    }
    hg_arena *now = r->pp[r->cur], *other = r->pp[r->cur ^ 1];
    size_t held = r->home->used - r->home_start + now->used + other->used;
    if (held > r->peak) r->peak = held;
    for (int i = push ? 1 : 0; i < n; i++)
        if (*vars[i] && in_arena(other, *vars[i]) && !(*vars[i] = hg_tensor_copy(now, *vars[i]))) return -1;
    hg_arena_reset(other);
    r->cur ^= 1;
    r->c->step = other;
    return 0;
}
/* KEEP(level, push, &a, &b, ...): keep_vars on the variables a, b, ... */
#define KEEP(level, push, ...)                                                                 \
    do {                                                                                       \
        hg_tensor **const vars_[] = {__VA_ARGS__};                                             \
        if (keep_vars(r, level, push, (int)(sizeof vars_ / sizeof *vars_), vars_)) return -1;  \
    } while (0)

static int check_input(const hg_unet *m, const hg_tensor *x) {
    char s[96];
    if (!x) return -1;
    if (x->ndim != 5 || x->shape[1] != 1)
        return hg_fail("unet: input has shape %s, expected (N, 1, D, H, W)", hg_tensor_shape_str(x, s, sizeof s));
    for (int d = 2; d < 5; d++)
        if (x->shape[d] < 16 || x->shape[d] % 16)
            return hg_fail("unet: input has shape %s; D, H, W must be multiples of 16 (four stride-2 levels)",
                           hg_tensor_shape_str(x, s, sizeof s));
    if (!m->w[0]) return hg_fail("unet: model has no weights (hg_unet_init not called?)");
    if (x->dtype != m->w[0]->dtype)
        return hg_fail("unet: input is %s, weights are %s", hg_dtype_name(x->dtype), hg_dtype_name(m->w[0]->dtype));
    return 0;
}

/* The forward of torch's UNet.forward, op for op. In inference (r->compact) the KEEP points
 * release what is dead; an op that fails returns NULL, every later op passes the NULL on
 * (keeping hg_error), and the missing field reports it at the end. */
static int run(pass *r, hg_tensor *x, bool want_feat, hg_unet_out *o) {
    memset(o, 0, sizeof *o);
    if (check_input(r->m, x)) return -1;
    if (r->c->training && r->m->cfg.dropout > 0 && !r->rng)
        return hg_fail("unet: training with dropout needs a generator (rng is NULL)");
    r->marks[0] = r->compact ? hg_arena_mark(r->home) : 0;
    r->n_marks = 1;

    /* L1 (S): two convs with dropout between, residual around both. At full resolution every
     * tensor is big, so inference keeps only the live ones after each conv. */
    hg_tensor *out = conv(r, HG_UNET_C1_1, x), *res = out;
    out = drop(r, conv(r, HG_UNET_C1_2, lrelu(r, out)));
    KEEP(0, false, &res, &out);
    out = conv(r, HG_UNET_LC1, lrelu(r, out));
    KEEP(0, false, &res, &out);
    out = hg_add(r->c, out, res);
    KEEP(0, false, &out);
    hg_tensor *ctx[4];
    ctx[0] = lrelu(r, out);
    out = inorm_lrelu(r, out);
    KEEP(0, true, &ctx[0], &out); /* marks[1]: above ctx[0] */

    /* L2..L4: stride-2 conv, the same [inorm, lrelu, conv] twice with dropout between. */
    static const hg_unet_weight down[3][2] = {{HG_UNET_C2, HG_UNET_N2}, {HG_UNET_C3, HG_UNET_N3}, {HG_UNET_C4, HG_UNET_N4}};
    for (int k = 0; k < 3; k++) {
        out = conv(r, down[k][0], out);
        res = out;
        out = nlc(r, down[k][1], drop(r, nlc(r, down[k][1], out)));
        out = hg_add(r->c, out, res);
        ctx[k + 1] = inorm_lrelu(r, out);
        KEEP(k + 1, true, &ctx[k + 1]); /* marks[k + 2]: above ctx[k + 1] */
        out = ctx[k + 1];
    }

    /* L5 (S/16) and the first up-block back to S/8. */
    out = conv(r, HG_UNET_C5, out);
    res = out;
    out = nlc(r, HG_UNET_N5, drop(r, nlc(r, HG_UNET_N5, out)));
    out = hg_add(r->c, out, res);
    out = nluc(r, HG_UNET_L0U, out);
    out = inorm_lrelu(r, conv(r, HG_UNET_L0, out));
    KEEP(4, false, &out);

    /* Decoder level 1 (S/8 -> S/4); ctx[3] is consumed, so release down to below it. */
    out = nluc(r, HG_UNET_L1U, conv(r, HG_UNET_L1, cnl(r, HG_UNET_L1C, cat2(r, out, ctx[3]))));
    KEEP(3, false, &out);

    /* Level 2 (S/4 -> S/2): the ds2 tap; its 3-channel head is all the field needs of it. */
    hg_tensor *ds2 = cnl(r, HG_UNET_L2C, cat2(r, out, ctx[2]));
    hg_tensor *side = conv(r, HG_UNET_DS2, ds2);
    out = nluc(r, HG_UNET_L2U, conv(r, HG_UNET_L2, ds2));
    if (!want_feat) ds2 = NULL;
    KEEP(2, false, &side, &out, &ds2);

    /* Level 3 (S/2 -> S): the ds3 tap; side = up(ds2 head) + ds3 head, at S/2. l3u is
     * nluc written out, with KEEP points where it reaches full resolution. */
    hg_tensor *ds3 = cnl(r, HG_UNET_L3C, cat2(r, out, ctx[1]));
    side = hg_add(r->c, up(r, side), conv(r, HG_UNET_DS3, ds3));
    out = up(r, inorm_lrelu(r, conv(r, HG_UNET_L3, ds3)));
    if (!want_feat) ds3 = NULL;
    KEEP(1, false, &side, &out, &ds2, &ds3);
    out = conv(r, HG_UNET_L3U, out);
    KEEP(1, false, &side, &out, &ds2, &ds3);
    out = inorm_lrelu(r, out);
    KEEP(1, false, &side, &out, &ds2, &ds3);

    /* Level 4 (S): the l4c tap and pred, plus the side outputs brought up to S. */
    hg_tensor *f4 = cat2(r, out, ctx[0]);
    KEEP(0, false, &side, &f4, &ds2, &ds3);
    f4 = conv(r, HG_UNET_L4C, f4);
    KEEP(0, false, &side, &f4, &ds2, &ds3);
    f4 = inorm_lrelu(r, f4);
    KEEP(0, false, &side, &f4, &ds2, &ds3);
    hg_tensor *field = conv(r, HG_UNET_L4, f4);
    if (!want_feat) f4 = NULL;
    KEEP(0, false, &side, &field, &f4, &ds2, &ds3);
    field = hg_add(r->c, field, up(r, side));
    KEEP(0, false, &field, &f4, &ds3, &ds2);
    if (!field) return -1;
    o->field = field;
    if (want_feat) {
        o->feat[0] = f4;
        o->feat[1] = ds3;
        o->feat[2] = ds2;
    }
    return 0;
}

int hg_unet_forward(hg_ctx *c, const hg_unet *m, hg_tensor *x, hg_rng *rng, hg_unet_out *out) {
    pass r = {.c = c, .m = m, .rng = rng, .compact = false};
    return run(&r, x, true, out);
}

int hg_unet_infer(hg_ctx *c, const hg_unet *m, hg_tensor *x, bool want_feat, hg_unet_out *out) {
    memset(out, 0, sizeof *out);
    if (check_input(m, x)) return -1;
    /* The results first, in the caller's step arena, below everything the pass stacks there. */
    const size_t home_start = hg_arena_mark(c->step);
    const int64_t N = x->shape[0], D = x->shape[2], H = x->shape[3], W = x->shape[4], B = m->cfg.base;
    hg_unet_out res = {.field = hg_tensor_new(c->step, x->dtype, HG_SHAPE(N, 3, D, H, W))};
    if (want_feat) {
        res.feat[0] = hg_tensor_new(c->step, x->dtype, HG_SHAPE(N, 2 * B, D, H, W));
        res.feat[1] = hg_tensor_new(c->step, x->dtype, HG_SHAPE(N, 4 * B, D / 2, H / 2, W / 2));
        res.feat[2] = hg_tensor_new(c->step, x->dtype, HG_SHAPE(N, 8 * B, D / 4, H / 4, W / 4));
        if (!res.feat[0] || !res.feat[1] || !res.feat[2]) return -1;
    }
    if (!res.field) return -1;
    /* The ping-pong arenas are carved from the context's scratch arena, whose pages stay
     * resident from call to call (fresh mappings would page-fault on every inference). A block
     * holds at most a few full-resolution tensors of 2B channels (about 3 at any B, S); the
     * capacity allows 8 plus 16 single-channel volumes, and running out is an error, not a
     * crash. */
    const size_t es = hg_dtype_size(x->dtype), vox = (size_t)(N * D * H * W);
    const size_t cap = ((es * vox * (size_t)(16 * B + 16) + ((size_t)1 << 20)) + 63) & ~(size_t)63;
    const size_t scratch_mark = hg_arena_mark(c->scratch);
    char *blk = hg_arena_alloc(c->scratch, 2 * cap);
    if (!blk) return -1;
    hg_arena ping = {.base = blk, .reserved = cap, .name = "unet inference (ping)"};
    hg_arena pong = {.base = blk + cap, .reserved = cap, .name = "unet inference (pong)"};
    pass r = {.c = c, .m = m, .rng = NULL, .compact = true, .home = c->step, .home_start = home_start,
              .pp = {&ping, &pong}, .marks = {hg_arena_mark(c->step)}, .n_marks = 1};
    int rc = -1;
    bool grad = hg_set_grad_enabled(c, false), training = c->training;
    c->training = false;
    {
        c->step = r.pp[0];
        hg_unet_out o;
        rc = run(&r, x, want_feat, &o);
        c->step = r.home;
        hg_arena_release(r.home, r.marks[0]);
        for (int k = -1; rc == 0 && k < (want_feat ? 3 : 0); k++) {
            hg_tensor *src = k < 0 ? o.field : o.feat[k], *dst = k < 0 ? res.field : res.feat[k];
            memcpy(dst->data, src->data, (size_t)src->numel * hg_dtype_size(src->dtype));
        }
    }
    c->training = training;
    hg_set_grad_enabled(c, grad);
    if (rc == 0) {
        *out = res;
        out->peak_bytes = r.peak;
    }
    hg_arena_release(c->scratch, scratch_mark);
    return rc;
}
