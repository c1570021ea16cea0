#include "apps/valve/config.h"
#include "tensor/error.h"
#include "tensor/text.h"
#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

typedef enum { F_STR, F_DOUBLE, F_INT, F_I64, F_U64, F_BOOL } field_type;
typedef struct {
    const char *name;
    field_type type;
    size_t offset;
    double lo, hi;       /* numeric range */
    const char *help;
} field;

#define F(name, type, lo, hi, help) {#name, type, offsetof(valve_config, name), lo, hi, help}
static const field fields[] = {
    F(model, F_STR, 0, 0, "unet (B-spline space deformation) or gcn (node displacements)"),
    F(reg, F_STR, 0, 0, "regularizer: bending (unet baseline), geo (gcn baseline), arap, warap"),
    F(template, F_STR, 0, 0, "template deformed and plain ARAP's rest shape: closed or open (the authors')"),
    F(bending_form, F_STR, 0, 0, "bending energy: central (mean of squared 2nd differences) or sobel (the authors')"),
    F(gcn_frame, F_STR, 0, 0, "GCN positions in / displacements out: grid ([-1, 1]) or voxels (the authors')"),
    F(geo_form, F_STR, 0, 0, "geo terms: union (PyTorch3D's on the union surface) or authors (edge correspondence, per-component means)"),
    F(lambda, F_DOUBLE, 0, 1e6, "weight of the bending / arap / warap term"),
    F(w_edge, F_DOUBLE, 0, 1e6, "geo baseline: edge-length weight"),
    F(w_laplacian, F_DOUBLE, 0, 1e6, "geo baseline: uniform Laplacian weight"),
    F(w_normal, F_DOUBLE, 0, 1e6, "geo baseline: normal-consistency weight"),
    F(validity_weight, F_DOUBLE, 0, 1e6, "weight of the validity energy on the 14 tets per hex, any model (0: off)"),
    F(image_size, F_INT, 16, 256, "image voxels per axis (multiple of 16)"),
    F(base_filters, F_INT, 1, 64, "U-Net base number of filters"),
    F(dropout, F_DOUBLE, 0, 0.95, "Dropout3d probability"),
    F(sigma, F_INT, 1, 32, "B-spline control-point spacing (voxels)"),
    F(squarings, F_INT, 0, 16, "scaling-and-squaring steps"),
    F(ds3_bias, F_BOOL, 0, 1, "the U-Net's ds3 1x1 conv has a bias (true/false)"),
    F(last_init, F_STR, 0, 0, "init of the last convs l4, ds2, ds3: small (U(+-1e-3)) or authors (0, 0, torch default)"),
    F(points_wall, F_INT, 10, 1000000, "points sampled on the wall per step"),
    F(points_leaflet, F_INT, 10, 1000000, "points sampled on each leaflet per step"),
    F(gt_points, F_STR, 0, 0, "training's ground-truth points: resample (every step) or fixed (once per case, moved with the augmentation: the authors')"),
    F(best_by, F_STR, 0, 0, "best.safetensors by the lowest validation chamfer or loss (chamfer + lambda x reg: the authors')"),
    F(softmax_base, F_DOUBLE, 1.0001, 1e6, "base of the wARAP softmax"),
    F(alpha_grad, F_BOOL, 0, 1, "wARAP weights carry gradient (true/false)"),
    F(lr, F_DOUBLE, 1e-12, 10, "Adam learning rate"),
    F(lr_drop_step, F_I64, 0, 1e15, "after this many steps the learning rate is lr * lr_drop_factor (0: never)"),
    F(lr_drop_factor, F_DOUBLE, 1e-6, 1, "the learning rate's factor after lr_drop_step"),
    F(epochs, F_INT, 1, 1000000, "training epochs"),
    F(max_steps, F_I64, 0, 1e15, "stop after this many steps (0: epochs decide)"),
    F(aug_prob, F_DOUBLE, 0, 1, "probability of a random B-spline augmentation"),
    F(aug_mm, F_DOUBLE, 0, 20, "augmentation displacement scale (mm)"),
    F(aug_dist, F_STR, 0, 0, "augmentation coefficients: normal (std aug_mm) or uniform (+-aug_mm, the authors')"),
    F(aug_map, F_STR, 0, 0, "augmentation map: displacement (x + u, u capped at Lipschitz 0.4) or diffeomorphic (exp(u) by squarings: the authors')"),
    F(aug_sigma, F_INT, 2, 64, "augmentation control-point spacing (voxels)"),
    F(checkpoint_every, F_INT, 0, 100000000, "steps between checkpoints (0: every epoch)"),
    F(seed, F_U64, 0, 0, "random seed (data order, augmentation, dropout, init)"),
    F(threads, F_INT, 0, 256, "OpenMP threads (0: all cores)"),
    F(global_batch, F_INT, 0, 1000000, "samples per step, gradients averaged (0: one per MPI process)"),
};
#undef F
enum { N_FIELDS = sizeof fields / sizeof fields[0] };

void valve_config_defaults(valve_config *c) {
    memset(c, 0, sizeof *c);
    strcpy(c->model, "unet");
    strcpy(c->reg, "warap");
    strcpy(c->template, "closed");
    strcpy(c->bending_form, "central");
    strcpy(c->geo_form, "union");
    strcpy(c->gcn_frame, "grid");
    strcpy(c->last_init, "small");
    strcpy(c->aug_dist, "normal");
    strcpy(c->aug_map, "displacement");
    strcpy(c->gt_points, "resample");
    strcpy(c->best_by, "chamfer");
    c->lambda = 5;              /* paper, section 3.2 */
    c->w_edge = 10;             /* the authors' geo baseline weights (edge, Laplacian, normal) */
    c->w_laplacian = 1;
    c->w_normal = 1;
    c->image_size = 64;
    c->base_filters = 16;
    c->dropout = 0.4;
    c->sigma = 3;               /* the authors' control-point spacing */
    c->squarings = 7;
    c->points_wall = 10000;     /* the authors' samples: 10k wall, 3k per leaflet */
    c->points_leaflet = 3000;
    c->softmax_base = 2;        /* the authors' wARAP experiment: base 2 */
    c->alpha_grad = true;
    c->lr = 1e-4;
    c->lr_drop_factor = 0.1;    /* MultiStepLR's usual gamma; used only with lr_drop_step */
    c->epochs = 2000;
    c->aug_prob = 0.9;
    c->aug_mm = 2.0;
    c->aug_sigma = 12;
    c->seed = 1;
}

static void *at(valve_config *c, const field *f) { return (char *)c + f->offset; }
static const void *cat_(const valve_config *c, const field *f) { return (const char *)c + f->offset; }

/* A word setting (shorter than 16), zero-padded: configs compare with memcmp. */
static void set_word(char *dst, const char *word) {
    memset(dst, 0, 16);
    memcpy(dst, word, strnlen(word, 15));
}

static int set_field(valve_config *c, const field *f, const char *v, const char *what) {
    char *end = NULL;
    errno = 0;
    switch (f->type) {
    case F_STR:
        if (strlen(v) >= 16) return hg_fail("%s: %s: '%s' is too long", what, f->name, v);
        set_word(at(c, f), v);
        return 0;
    case F_BOOL:
        if (!strcmp(v, "true") || !strcmp(v, "1")) *(bool *)at(c, f) = true;
        else if (!strcmp(v, "false") || !strcmp(v, "0")) *(bool *)at(c, f) = false;
        else return hg_fail("%s: %s takes true or false, not '%s'", what, f->name, v);
        return 0;
    case F_U64: { /* all 64 bits: not through a double */
        unsigned long long u = strtoull(v, &end, 10);
        if (end == v || *end || errno || *v == '-')
            return hg_fail("%s: %s takes a whole number from 0 to 2^64-1, not '%s'", what, f->name, v);
        *(uint64_t *)at(c, f) = u;
        return 0;
    }
    default: {
        double x = strtod(v, &end);
        if (end == v || *end || errno || !isfinite(x))
            return hg_fail("%s: %s takes a number, not '%s'", what, f->name, v);
        if (x < f->lo || x > f->hi)
            return hg_fail("%s: %s = %s is out of range [%g, %g]", what, f->name, v, f->lo, f->hi);
        if (f->type != F_DOUBLE && x != floor(x))
            return hg_fail("%s: %s takes a whole number, not '%s'", what, f->name, v);
        if (f->type == F_DOUBLE) *(double *)at(c, f) = x;
        else if (f->type == F_INT) *(int *)at(c, f) = (int)x;
        else *(int64_t *)at(c, f) = (int64_t)x;
        return 0;
    }
    }
    return -1;
}

int valve_config_flag(valve_config *c, int argc, char **argv, int *i) {
    const char *a = argv[*i];
    if (strncmp(a, "--", 2)) return 0;
    for (int k = 0; k < N_FIELDS; k++) {
        /* accept --points-wall as well as --points_wall */
        const char *n = fields[k].name, *p = a + 2;
        size_t j = 0;
        for (; n[j] && p[j]; j++)
            if (!(n[j] == p[j] || (n[j] == '_' && p[j] == '-'))) break;
        if (n[j] || p[j]) continue;
        if (*i + 1 >= argc) return hg_fail("option %s needs a value", a);
        if (set_field(c, &fields[k], argv[*i + 1], a)) return -1;
        *i += 1;
        return 1;
    }
    return 0;
}

/* A setting that takes one of two words. */
static int check_word(const char *key, const char *v, const char *a, const char *b) {
    return strcmp(v, a) && strcmp(v, b) ? hg_fail("config: %s '%s' (%s or %s)", key, v, a, b) : 0;
}

int valve_config_check(const valve_config *c) {
    if (check_word("template", c->template, "closed", "open") ||
        check_word("bending_form", c->bending_form, "central", "sobel") ||
        check_word("geo_form", c->geo_form, "union", "authors") ||
        check_word("gcn_frame", c->gcn_frame, "grid", "voxels") ||
        check_word("last_init", c->last_init, "small", "authors") ||
        check_word("aug_dist", c->aug_dist, "normal", "uniform") ||
        check_word("aug_map", c->aug_map, "displacement", "diffeomorphic") ||
        check_word("gt_points", c->gt_points, "resample", "fixed") ||
        check_word("best_by", c->best_by, "chamfer", "loss"))
        return -1;
    bool unet = !strcmp(c->model, "unet"), gcn = !strcmp(c->model, "gcn");
    if (!unet && !gcn) return hg_fail("config: model '%s' (unet or gcn)", c->model);
    if (strcmp(c->reg, "bending") && strcmp(c->reg, "geo") && strcmp(c->reg, "arap") && strcmp(c->reg, "warap"))
        return hg_fail("config: reg '%s' (bending, geo, arap or warap)", c->reg);
    if (gcn && !strcmp(c->reg, "bending"))
        return hg_fail("config: the bending energy regularizes a dense field: it needs model unet");
    if (unet && !strcmp(c->reg, "geo"))
        return hg_fail("config: the geo baseline (edge, Laplacian, normal) is for model gcn");
    if (c->image_size % 16)
        return hg_fail("config: image_size %d is not a multiple of 16 (the U-Net halves it 4 times)", c->image_size);
    if (c->sigma > c->image_size / 2)
        return hg_fail("config: sigma %d is too coarse for image_size %d", c->sigma, c->image_size);
    return 0;
}

/* ---- the authors' six configurations ------------------------------------------------
 * experiments/<their name>/params.json at commit 6d9e66a of danpak94/Deep-Cardiac-Volumetric-Mesh;
 * each line of docs/experiment.md's departures table names the file and key. */
typedef struct preset {
    const char *name, *theirs;
    const char *model, *reg;
    double lambda;
    int sigma;            /* bspline_sigma (U-Net); unused by the GCN */
    double softmax_base;  /* arap_softmax_base_exp (wARAP) */
} preset;

static const preset presets[] = {
    {"unet-bending", "mtm_smooth", "unet", "bending", 3e-3, 1, 2},
    {"unet-arap", "mtm_arap", "unet", "arap", 5, 1, 2},
    {"unet-warap", "mtm_weighted_arap", "unet", "warap", 1, 3, 2},
    {"gcn-geo", "gcn_geo", "gcn", "geo", 1, 3, 2}, /* loss_lambdas [10, 1, 10] are w_edge, w_laplacian, w_normal */
    {"gcn-arap", "gcn_arap", "gcn", "arap", 5, 3, 2},
    {"gcn-warap", "gcn_weighted_arap", "gcn", "warap", 5, 3, 2.718281828459045},
};
const char *const valve_config_preset_names = "unet-bending, unet-arap, unet-warap, gcn-geo, gcn-arap, gcn-warap";


int valve_config_preset(valve_config *c, const char *name) {
    const preset *p = NULL;
    for (size_t k = 0; k < sizeof presets / sizeof presets[0]; k++)
        if (!strcmp(presets[k].name, name)) p = &presets[k];
    if (!p) return hg_fail("unknown preset '%s' (%s)", name, valve_config_preset_names);
    valve_config_defaults(c);
    set_word(c->model, p->model);
    set_word(c->reg, p->reg);
    c->lambda = p->lambda;
    c->sigma = p->sigma;
    c->softmax_base = p->softmax_base;
    /* common to all six */
    set_word(c->template, "open");       /* template_load_fn cad_open_valve_*; ARAP: the open vol mesh */
    set_word(c->bending_form, "sobel");  /* eval_helper.py get_squared_2nd_deriv_displacement_field */
    set_word(c->geo_form, "authors");    /* gcn_geo edge_loss_which "correspondence", ChamferGeoGtPcl */
    c->w_edge = 10, c->w_laplacian = 1, c->w_normal = 10;
    c->squarings = 10;                     /* airlab Diffeomorphic(scaling=10) */
    c->aug_prob = 0.9;                     /* bspline_deform_chance */
    c->aug_sigma = 12;                     /* bspline_deform_sigma */
    set_word(c->aug_dist, "uniform");    /* data_transforms.py: cp uniform(+-max_cp_shift) */
    c->aug_mm = 12.6;                      /* max_cp_shift 0.4 grid units = 0.4 * 31.5 voxels at 64^3 */
    set_word(c->aug_map, "diffeomorphic"); /* al.BsplineTransformation(diffeomorphic=True), inverse for the points */
    set_word(c->gt_points, "fixed");     /* CT_just_load_gt_pcl_Dataset: each case's points loaded once */
    set_word(c->best_by, "loss");        /* main.py train_and_val: is_best = val_metrics['loss'] <= best */
    if (!strcmp(p->model, "gcn")) set_word(c->gcn_frame, "voxels"); /* model/gcn_displace_regression.py */
    if (!strcmp(p->model, "unet")) {       /* model/unet3d_mtm.py (the GCN head does not use the field) */
        c->ds3_bias = true;
        set_word(c->last_init, "authors");
    }
    return 0;
}

hg_lr_schedule valve_config_schedule(const valve_config *c) {
    return (hg_lr_schedule){c->lr, c->lr_drop_step, c->lr_drop_factor};
}

double valve_config_lr(const valve_config *c, int64_t step) {
    hg_lr_schedule s = valve_config_schedule(c);
    return hg_lr_at(&s, step);
}

bool valve_config_same_lr(const valve_config *a, const valve_config *b, int64_t steps) {
    hg_lr_schedule sa = valve_config_schedule(a), sb = valve_config_schedule(b);
    return hg_lr_same(&sa, &sb, steps);
}

char *valve_config_to_json(const valve_config *c) {
    cJSON *o = cJSON_CreateObject();
    for (int k = 0; k < N_FIELDS; k++) {
        const field *f = &fields[k];
        const void *p = cat_(c, f);
        switch (f->type) {
        case F_STR: cJSON_AddStringToObject(o, f->name, p); break;
        case F_BOOL: cJSON_AddBoolToObject(o, f->name, *(const bool *)p); break;
        case F_DOUBLE: cJSON_AddNumberToObject(o, f->name, *(const double *)p); break;
        case F_INT: cJSON_AddNumberToObject(o, f->name, *(const int *)p); break;
        case F_I64: cJSON_AddNumberToObject(o, f->name, (double)*(const int64_t *)p); break;
        case F_U64: { /* a string keeps all 64 bits */
            char b[32];
            snprintf(b, sizeof b, "%llu", (unsigned long long)*(const uint64_t *)p);
            cJSON_AddStringToObject(o, f->name, b);
            break;
        }
        }
    }
    char *s = cJSON_Print(o);
    cJSON_Delete(o);
    return s;
}

/* n bytes of JSON text (a file may hold a NUL: strlen would cut it short). */
static int config_from_json_n(valve_config *c, const char *json, size_t n, const char *what) {
    cJSON *o = hg_json_parse(what, json, n); /* binary bytes, duplicate keys refused */
    if (!o) return -1;
    if (!cJSON_IsObject(o)) { cJSON_Delete(o); return hg_fail("%s: not a JSON object", what); }
    int rc = 0;
    for (cJSON *it = o->child; it && !rc; it = it->next) {
        const field *f = NULL;
        for (int k = 0; k < N_FIELDS; k++)
            if (!strcmp(fields[k].name, it->string)) f = &fields[k];
        if (!f) { rc = hg_fail("%s: unknown setting '%s'", what, it->string); break; }
        char buf[64];
        const char *v = buf;
        if (cJSON_IsString(it)) v = it->valuestring;
        else if (cJSON_IsBool(it)) v = cJSON_IsTrue(it) ? "true" : "false";
        else if (cJSON_IsNumber(it)) snprintf(buf, sizeof buf, "%.17g", it->valuedouble);
        else { rc = hg_fail("%s: setting '%s' has the wrong type", what, it->string); break; }
        rc = set_field(c, f, v, what);
    }
    cJSON_Delete(o);
    if (!rc && valve_config_check(c)) { /* name the file: "config: ..." -> "what: ..." */
        char why[512];
        snprintf(why, sizeof why, "%s", hg_error());
        rc = hg_fail("%s: %s", what, strncmp(why, "config: ", 8) ? why : why + 8);
    }
    return rc;
}

int valve_config_from_json(valve_config *c, const char *json, const char *what) {
    return config_from_json_n(c, json, strlen(json), what);
}

int valve_config_load(valve_config *c, const char *path) {
    size_t n;
    char *s = hg_read_file(path, 1 << 20, &n);
    if (!s) return -1;
    int rc = config_from_json_n(c, s, n, path);
    free(s);
    return rc;
}

void valve_config_help(FILE *out) {
    valve_config d;
    valve_config_defaults(&d);
    char *json = valve_config_to_json(&d);
    cJSON *o = cJSON_Parse(json);
    for (int k = 0; k < N_FIELDS; k++) {
        cJSON *v = cJSON_GetObjectItem(o, fields[k].name);
        char *s = cJSON_PrintUnformatted(v);
        char flag[40];
        snprintf(flag, sizeof flag, "--%s", fields[k].name);
        for (char *p = flag + 2; *p; p++) if (*p == '_') *p = '-';
        fprintf(out, "  %-20s %s (default %s)\n", flag, fields[k].help, s);
        free(s);
    }
    cJSON_Delete(o);
    free(json);
}
