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
    F(lambda, F_DOUBLE, 0, 1e6, "weight of the bending / arap / warap term"),
    F(w_edge, F_DOUBLE, 0, 1e6, "geo baseline: edge-length weight"),
    F(w_laplacian, F_DOUBLE, 0, 1e6, "geo baseline: uniform Laplacian weight"),
    F(w_normal, F_DOUBLE, 0, 1e6, "geo baseline: normal-consistency weight"),
    F(image_size, F_INT, 16, 256, "image voxels per axis (multiple of 16)"),
    F(base_filters, F_INT, 1, 64, "U-Net base number of filters"),
    F(dropout, F_DOUBLE, 0, 0.95, "Dropout3d probability"),
    F(sigma, F_INT, 1, 32, "B-spline control-point spacing (voxels)"),
    F(squarings, F_INT, 0, 16, "scaling-and-squaring steps"),
    F(points_wall, F_INT, 10, 1000000, "points sampled on the wall per step"),
    F(points_leaflet, F_INT, 10, 1000000, "points sampled on each leaflet per step"),
    F(softmax_base, F_DOUBLE, 1.0001, 1e6, "base of the wARAP softmax"),
    F(alpha_grad, F_BOOL, 0, 1, "wARAP weights carry gradient (true/false)"),
    F(lr, F_DOUBLE, 1e-12, 10, "Adam learning rate"),
    F(lr_drop_step, F_I64, 0, 1e15, "after this many steps the learning rate is lr * lr_drop_factor (0: never)"),
    F(lr_drop_factor, F_DOUBLE, 1e-6, 1, "the learning rate's factor after lr_drop_step"),
    F(epochs, F_INT, 1, 1000000, "training epochs"),
    F(max_steps, F_I64, 0, 1e15, "stop after this many steps (0: epochs decide)"),
    F(aug_prob, F_DOUBLE, 0, 1, "probability of a random B-spline augmentation"),
    F(aug_mm, F_DOUBLE, 0, 20, "augmentation displacement scale (mm)"),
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

static int set_field(valve_config *c, const field *f, const char *v, const char *what) {
    char *end = NULL;
    errno = 0;
    switch (f->type) {
    case F_STR:
        if (strlen(v) >= 16) return hg_fail("%s: %s: '%s' is too long", what, f->name, v);
        strcpy(at(c, f), v);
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

int valve_config_check(const valve_config *c) {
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

double valve_config_lr(const valve_config *c, int64_t step) {
    return c->lr_drop_step > 0 && step >= c->lr_drop_step ? c->lr * c->lr_drop_factor : c->lr;
}

/* The first step whose learning rate is not lr (INT64_MAX: none). */
static int64_t first_dropped_step(const valve_config *c) {
    return c->lr_drop_step > 0 && c->lr_drop_factor != 1 ? c->lr_drop_step : INT64_MAX;
}

bool valve_config_same_lr(const valve_config *a, const valve_config *b, int64_t steps) {
    if (steps <= 0) return true;
    if (a->lr != b->lr) return false;
    int64_t da = first_dropped_step(a), db = first_dropped_step(b);
    if (da >= steps && db >= steps) return true; /* both constant over the steps taken */
    return da == db && a->lr_drop_factor == b->lr_drop_factor;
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
