/* Synthetic CT phantoms with exact ground truth: draw, render, save (see phantom.h). */
#include "phantom.h"
#include <cjson/cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include "mesh/io.h"
#include "mesh/image/preprocess.h"
#include "mesh/image/render.h"
#include "mesh/topology.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include "tensor/rng.h"

const char *const phantom_landmark_names[PHANTOM_N_LANDMARKS] = {
    "commissure1", "commissure2", "commissure3", "hinge1", "hinge2", "hinge3"};
const char *const phantom_components[4] = {"wall", "leaflet1", "leaflet2", "leaflet3"};
const char *const phantom_files[] = {"image.nii.gz", "gt_mesh.inp", "gt_wall.vtk", "gt_leaflet1.vtk",
                                     "gt_leaflet2.vtk", "gt_leaflet3.vtk", "landmarks.json", "case.json"};
const int phantom_n_files = (int)(sizeof phantom_files / sizeof phantom_files[0]);

void phantom_default_config(phantom_config *c) {
    *c = (phantom_config){
        .size = 64, .supersample = 3, .label_cell = 0.2, .anatomy_spread = 0.06,
        .deform_spacing = 16, .deform_amplitude = 3, .deform_max_lipschitz = 0.4,
        .rigid_deg = 3, .rigid_mm = 1.5,
        .hu_lumen = 350, .hu_lumen_spread = 40, .hu_wall = 150, .hu_leaflet = 110,
        .hu_tissue = -70, .hu_tissue_spread = 25, .hu_calcium = 1200,
        .calc_max = 4, .calc_radius_lo = 0.8, .calc_radius_hi = 1.8,
        .blur_mm = 0.6, .noise_hu = 20, .window_lo = -100, .window_hi = 700};
}

uint64_t phantom_case_seed(uint64_t seed, int64_t index) {
    /* splitmix64 of (seed, index): independent streams per case, any order of generation */
    uint64_t z = seed * 0x9e3779b97f4a7c15ull + (uint64_t)index * 0xd1b54a32d192ed03ull + 0x632be59bd9b4e019ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

void phantom_case_free(phantom_case *pc) {
    if (!pc) return;
    hg_bspline_field_free(pc->field);
    hg_bspline_field_free(pc->tissue_var);
    hg_mesh_free(pc->template_mesh);
    hg_mesh_free(pc->gt);
    hg_volume_free(pc->image);
    memset(pc, 0, sizeof *pc);
}

/* ---- drawing ------------------------------------------------------------------------ */
static double clamped_normal(hg_rng *r, double lim) {
    double z = hg_rng_normal(r);
    return z > lim ? lim : (z < -lim ? -lim : z);
}

/* Anatomy: every length scales with one global factor (patient size), and each listed
 * parameter also varies on its own by `rel` x spread. Parameters are found by name in the
 * template's parameter table (names it does not have are skipped), so the template may grow
 * or rename fields without breaking this. Placement and resolution stay at the defaults;
 * angles and shape factors get only their own variation. */
static const struct anatomy_var { const char *name; double rel; int is_length; } anatomy_vars[] = {
    {"annulus_radius", 0.6, 1},    {"stj_radius", 0.6, 1},        {"sinus_bulge", 1.5, 1},
    {"commissure_height", 0.8, 1}, {"stj_height", 0.8, 1},        {"inflow_length", 0.5, 1},
    {"outflow_length", 0.5, 1},    {"wall_thickness", 1.0, 1},    {"leaflet_thickness", 1.0, 1},
    {"coaptation_height", 1.0, 1}, {"open_radius", 1.0, 1},       {"open_drop", 1.0, 1},
    {"belly", 1.5, 0},             {"belly_sag", 1.5, 1},         {"open_belly", 1.5, 1},
};
#define N_ANATOMY_VARS ((int)(sizeof anatomy_vars / sizeof anatomy_vars[0]))

static double *param_field(valve_template_params *tp, const char *name) {
    for (int i = 0; i < valve_template_param_count(); i++) {
        const valve_template_param_info *info = valve_template_param_at(i);
        if (!info->is_int && !strcmp(info->name, name)) return (double *)((char *)tp + info->offset);
    }
    return NULL;
}

static void draw_anatomy(hg_rng *r, double spread, valve_template_params *tp) {
    valve_template_params def;
    valve_template_defaults(&def);
    for (int attempt = 0; attempt < 50; attempt++) {
        *tp = def;
        double global = 1 + spread * clamped_normal(r, 2);
        for (int v = 0; v < N_ANATOMY_VARS; v++) {
            double own = 1 + spread * anatomy_vars[v].rel * clamped_normal(r, 2); /* drawn always: */
            double *field = param_field(tp, anatomy_vars[v].name);               /* same stream */
            if (field) *field *= (anatomy_vars[v].is_length ? global : 1) * own;
        }
        if (valve_template_check(tp) == 0) return;
    }
    *tp = def; /* no consistent draw in 50 tries (only with a huge spread): the defaults */
}

static void rotation_xyz(const double deg[3], double R[3][3]) {
    double a = deg[0] * M_PI / 180, b = deg[1] * M_PI / 180, g = deg[2] * M_PI / 180;
    double Rx[3][3] = {{1, 0, 0}, {0, cos(a), -sin(a)}, {0, sin(a), cos(a)}};
    double Ry[3][3] = {{cos(b), 0, sin(b)}, {0, 1, 0}, {-sin(b), 0, cos(b)}};
    double Rz[3][3] = {{cos(g), -sin(g), 0}, {sin(g), cos(g), 0}, {0, 0, 1}}, T[3][3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) T[i][j] = Ry[i][0] * Rx[0][j] + Ry[i][1] * Rx[1][j] + Ry[i][2] * Rx[2][j];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) R[i][j] = Rz[i][0] * T[0][j] + Rz[i][1] * T[1][j] + Rz[i][2] * T[2][j];
}

/* ---- the maps --------------------------------------------------------------------- */
void phantom_world_to_template(const phantom_case *pc, const double x[3], double p[3]) {
    double d[3], y[3], u[3];
    for (int q = 0; q < 3; q++) d[q] = x[q] - pc->center[q] - pc->shift[q];
    for (int q = 0; q < 3; q++) /* R^T d */
        y[q] = pc->rot[0][q] * d[0] + pc->rot[1][q] * d[1] + pc->rot[2][q] * d[2] + pc->center[q];
    hg_bspline_field_eval(pc->field, y, u, NULL);
    for (int q = 0; q < 3; q++) p[q] = y[q] + u[q];
}

int phantom_template_to_world(const phantom_case *pc, const double p[3], double x[3]) {
    double y[3];
    if (hg_bspline_field_invert(pc->field, p, y, 1e-12, 500) < 0) return -1;
    for (int q = 0; q < 3; q++) y[q] -= pc->center[q];
    for (int q = 0; q < 3; q++)
        x[q] = pc->center[q] + pc->rot[q][0] * y[0] + pc->rot[q][1] * y[1] + pc->rot[q][2] * y[2] + pc->shift[q];
    return 0;
}

/* ---- the tissue model in template space ------------------------------------------- */
enum { T_TISSUE = 0, T_LUMEN = 1, T_WALL = 2, T_LEAFLET = 3 };

/* Labels on a fine grid over the template's bounding box: wall and leaflet elements
 * rasterised, then per axial slice everything reachable from the slice's border without
 * crossing the wall is surrounding tissue and the rest is lumen. Beyond the two ends of the
 * wall the last full slices are repeated, so blood and the vessel wall continue (the aorta
 * above, the outflow tract below) as in a real scan, while the ground truth stops. */
static hg_volume *tissue_grid(const hg_mesh *m, double cell, double margin) {
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int64_t n = 0; n < m->n_nodes; n++)
        for (int d = 0; d < 3; d++) {
            lo[d] = fmin(lo[d], m->nodes[3 * n + d]);
            hi[d] = fmax(hi[d], m->nodes[3 * n + d]);
        }
    int64_t g[3];
    for (int d = 0; d < 3; d++) {
        lo[d] -= margin;
        g[d] = (int64_t)ceil((hi[d] + margin - lo[d]) / cell) + 1;
    }
    hg_volume *L = hg_volume_new(g[0], g[1], g[2]);
    if (!L) return NULL;
    for (int d = 0; d < 3; d++) {
        L->affine[d][d] = cell;
        L->affine[d][3] = lo[d];
    }
    const int64_t nxy = g[0] * g[1], nvox = nxy * g[2];
    for (int64_t t = 0; t < nvox; t++) L->data[t] = T_LUMEN;
    const hg_mesh_set *wall = hg_mesh_find_elset(m, "wall");
    if (!wall) { hg_volume_free(L); hg_fail("phantom: template has no elset 'wall'"); return NULL; }
    if (hg_render_hex_labels(L, m, wall, T_WALL)) { hg_volume_free(L); return NULL; }
    for (int k = 1; k <= 3; k++) {
        char name[32];
        snprintf(name, sizeof name, "leaflet%d", k);
        const hg_mesh_set *s = hg_mesh_find_elset(m, name);
        if (!s) { hg_volume_free(L); hg_fail("phantom: template has no elset '%s'", name); return NULL; }
        if (hg_render_hex_labels(L, m, s, T_LEAFLET)) { hg_volume_free(L); return NULL; }
    }
    /* flood fill per slice (4-connected) from the border over non-wall cells */
    int64_t kmin = -1, kmax = -1;
    int fail = 0;
    #pragma omp parallel
    {
        int64_t *stack = malloc(sizeof(int64_t) * (size_t)nxy);
        if (!stack) {
            #pragma omp atomic write
            fail = 1;
        }
        #pragma omp for schedule(dynamic, 4)
        for (int64_t k = 0; k < g[2]; k++) {
            if (!stack) continue;
            float *s = L->data + k * nxy;
            int64_t top = 0;
            for (int64_t j = 0; j < g[1]; j++)
                for (int64_t i = 0; i < g[0]; i++) {
                    if (i != 0 && j != 0 && i != g[0] - 1 && j != g[1] - 1) continue;
                    int64_t c = j * g[0] + i;
                    if (s[c] != T_WALL && s[c] != T_TISSUE) { s[c] = T_TISSUE; stack[top++] = c; }
                }
            while (top > 0) {
                int64_t c = stack[--top], i = c % g[0], j = c / g[0];
                int64_t nb[4] = {i > 0 ? c - 1 : -1, i + 1 < g[0] ? c + 1 : -1, j > 0 ? c - g[0] : -1,
                                 j + 1 < g[1] ? c + g[0] : -1};
                for (int q = 0; q < 4; q++)
                    if (nb[q] >= 0 && s[nb[q]] != T_WALL && s[nb[q]] != T_TISSUE) {
                        s[nb[q]] = T_TISSUE;
                        stack[top++] = nb[q];
                    }
            }
        }
        free(stack);
    }
    if (fail) { hg_volume_free(L); hg_fail("phantom: out of memory"); return NULL; }
    for (int64_t k = 0; k < g[2]; k++) {
        int has_lumen = 0;
        for (int64_t c = 0; c < nxy && !has_lumen; c++) has_lumen = L->data[k * nxy + c] == T_LUMEN;
        if (has_lumen) { if (kmin < 0) kmin = k; kmax = k; }
    }
    if (kmin < 0) { hg_volume_free(L); hg_fail("phantom: the template's wall encloses no lumen"); return NULL; }
    /* a couple of cells inside the ends, where the ring is whole */
    int64_t ka = kmin + 2 <= kmax ? kmin + 2 : kmin, kb = kmax - 2 >= ka ? kmax - 2 : kmax;
    for (int64_t k = 0; k < g[2]; k++) {
        int64_t src = k < ka ? ka : (k > kb ? kb : k);
        if (src == k) continue;
        memcpy(L->data + k * nxy, L->data + src * nxy, sizeof(float) * (size_t)nxy);
        for (int64_t c = 0; c < nxy; c++) /* no leaflets in the continuation */
            if (L->data[k * nxy + c] == T_LEAFLET) L->data[k * nxy + c] = T_LUMEN;
    }
    return L;
}

typedef struct render_ctx {
    const phantom_case *pc;
    const hg_volume *labels;
    double inv_cell, lo[3];
    const hg_volume *tissue_hu; /* the smooth variation sampled at 1 mm (template space) */
    double tissue_lo[3];
} render_ctx;

/* The tissue variation (x component of pc->tissue_var) on a 1 mm grid over the field's box:
 * it is smooth at 10 mm, so trilinear lookups of it are as good as evaluating the spline at
 * every sub-sample, and much cheaper. */
static hg_volume *tissue_hu_grid(const hg_bspline_field *tv) {
    int64_t n[3];
    for (int d = 0; d < 3; d++) n[d] = (int64_t)ceil((tv->n[d] - 1) * tv->spacing) + 1;
    hg_volume *g = hg_volume_new(n[0], n[1], n[2]);
    if (!g) return NULL;
    for (int d = 0; d < 3; d++) g->affine[d][3] = tv->origin[d];
    #pragma omp parallel for collapse(2) schedule(static)
    for (int64_t k = 0; k < n[2]; k++)
        for (int64_t j = 0; j < n[1]; j++)
            for (int64_t i = 0; i < n[0]; i++) {
                double x[3] = {tv->origin[0] + i, tv->origin[1] + j, tv->origin[2] + k}, u[3];
                hg_bspline_field_eval(tv, x, u, NULL);
                g->data[(k * n[1] + j) * n[0] + i] = (float)u[0];
            }
    return g;
}

static double hu_at(const double x[3], void *user) {
    const render_ctx *rc = user;
    const phantom_case *pc = rc->pc;
    const phantom_config *c = &pc->cfg;
    double p[3];
    phantom_world_to_template(pc, x, p);
    for (int s = 0; s < pc->n_calc; s++) {
        double d2 = 0;
        for (int q = 0; q < 3; q++) d2 += (p[q] - pc->calc[s][q]) * (p[q] - pc->calc[s][q]);
        if (d2 <= pc->calc[s][3] * pc->calc[s][3]) return c->hu_calcium;
    }
    const hg_volume *L = rc->labels;
    int64_t idx[3], n[3] = {L->nx, L->ny, L->nz};
    int label = T_TISSUE;
    int inside_xy = 1;
    for (int d = 0; d < 3; d++) {
        double f = floor((p[d] - rc->lo[d]) * rc->inv_cell + 0.5);
        if (d < 2 && (f < 0 || f > (double)(n[d] - 1))) inside_xy = 0;
        idx[d] = (int64_t)(f < 0 ? 0 : (f > (double)(n[d] - 1) ? (double)(n[d] - 1) : f));
    }
    if (inside_xy) label = (int)L->data[(idx[2] * n[1] + idx[1]) * n[0] + idx[0]];
    switch (label) {
    case T_LUMEN: return pc->hu_lumen;
    case T_WALL: return c->hu_wall;
    case T_LEAFLET: return c->hu_leaflet;
    default: {
        double ijk[3] = {p[0] - rc->tissue_lo[0], p[1] - rc->tissue_lo[1], p[2] - rc->tissue_lo[2]};
        return pc->hu_tissue + hg_volume_sample_voxel(rc->tissue_hu, ijk, 0.0);
    }
    }
}

/* ---- generate --------------------------------------------------------------------- */
int phantom_generate(const phantom_config *cfg, uint64_t seed, phantom_case *out) {
    memset(out, 0, sizeof *out);
    if (!cfg) return hg_fail("phantom_generate: no config");
    if (cfg->size < 8 || cfg->size > 512) return hg_fail("phantom_generate: size %d, expected 8..512", cfg->size);
    if (cfg->calc_max < 0 || cfg->calc_max > PHANTOM_MAX_CALC)
        return hg_fail("phantom_generate: calc_max %d, expected 0..%d", cfg->calc_max, PHANTOM_MAX_CALC);
    if (!(cfg->window_hi > cfg->window_lo)) return hg_fail("phantom_generate: empty HU window");
    if (!(cfg->label_cell > 0.01)) return hg_fail("phantom_generate: label_cell %g mm too small", cfg->label_cell);
    phantom_case *pc = out;
    pc->seed = seed;
    pc->cfg = *cfg;
    hg_rng r;
    hg_rng_seed(&r, seed);
    /* 1. anatomy and opening */
    draw_anatomy(&r, cfg->anatomy_spread, &pc->tp);
    pc->opening = hg_rng_uniform(&r);
    pc->template_mesh = valve_template_build(&pc->tp, pc->opening);
    if (!pc->template_mesh) goto fail;
    pc->center[0] = pc->tp.center_x;
    pc->center[1] = pc->tp.center_y;
    pc->center[2] = pc->tp.center_z;
    /* 2. deformation over the image's cube (plus a margin) in template space */
    double half = cfg->size / 2.0 + 4, lo[3], hi[3];
    for (int d = 0; d < 3; d++) { lo[d] = pc->center[d] - half; hi[d] = pc->center[d] + half; }
    pc->field = hg_bspline_field_new(lo, hi, cfg->deform_spacing);
    if (!pc->field) goto fail;
    if (hg_bspline_field_randomize(pc->field, &r, cfg->deform_amplitude, cfg->deform_max_lipschitz) < 0) goto fail;
    /* 3. rigid jitter */
    for (int d = 0; d < 3; d++) pc->rot_deg[d] = cfg->rigid_deg * clamped_normal(&r, 2);
    for (int d = 0; d < 3; d++) pc->shift[d] = cfg->rigid_mm * clamped_normal(&r, 2);
    rotation_xyz(pc->rot_deg, pc->rot);
    /* 4. intensities of this scan and the smooth variation of the surroundings */
    pc->hu_lumen = cfg->hu_lumen + cfg->hu_lumen_spread * clamped_normal(&r, 2);
    pc->hu_tissue = cfg->hu_tissue;
    pc->tissue_var = hg_bspline_field_new(lo, hi, 10.0);
    if (!pc->tissue_var) goto fail;
    {
        const hg_bspline_field *tv = pc->tissue_var;
        int64_t ncp = tv->n[0] * tv->n[1] * tv->n[2];
        for (int64_t t = 0; t < ncp; t++) pc->tissue_var->coef[3 * t] = cfg->hu_tissue_spread * hg_rng_normal(&r);
    }
    /* 5. calcium: on the leaflets' attached edges (the annulus) or in a leaflet's body */
    pc->n_calc = (int)hg_rng_below(&r, (uint64_t)cfg->calc_max + 1);
    for (int s = 0; s < pc->n_calc; s++) {
        int k = 1 + (int)hg_rng_below(&r, 3);
        char name[32];
        int on_edge = hg_rng_bernoulli(&r, 0.6);
        snprintf(name, sizeof name, on_edge ? "leaflet%d_attached" : "leaflet%d", k);
        int64_t node = -1;
        if (on_edge) {
            const hg_mesh_set *ns = hg_mesh_find_nset(pc->template_mesh, name);
            if (ns && ns->n > 0) node = ns->ids[hg_rng_below(&r, (uint64_t)ns->n)];
        } else {
            const hg_mesh_set *es = hg_mesh_find_elset(pc->template_mesh, name);
            if (es && es->n > 0) node = pc->template_mesh->elems[8 * es->ids[hg_rng_below(&r, (uint64_t)es->n)]];
        }
        double rad = cfg->calc_radius_lo + (cfg->calc_radius_hi - cfg->calc_radius_lo) * hg_rng_uniform(&r);
        if (node < 0) { s--; pc->n_calc--; continue; } /* template without such sets: skip */
        for (int d = 0; d < 3; d++) pc->calc[s][d] = pc->template_mesh->nodes[3 * node + d];
        pc->calc[s][3] = rad;
    }
    /* 6. ground truth: the template moved by the forward map */
    pc->gt = hg_mesh_clone(pc->template_mesh);
    if (!pc->gt) goto fail;
    if (hg_bspline_field_invert_points(pc->field, pc->gt->n_nodes, pc->template_mesh->nodes, pc->gt->nodes, 1e-12, 500))
        goto fail;
    for (int64_t n = 0; n < pc->gt->n_nodes; n++) {
        double *x = pc->gt->nodes + 3 * n, y[3];
        for (int q = 0; q < 3; q++) y[q] = x[q] - pc->center[q];
        for (int q = 0; q < 3; q++)
            x[q] = pc->center[q] + pc->rot[q][0] * y[0] + pc->rot[q][1] * y[1] + pc->rot[q][2] * y[2] + pc->shift[q];
    }
    for (int l = 0; l < PHANTOM_N_LANDMARKS; l++) {
        const hg_mesh_set *ns = hg_mesh_find_nset(pc->gt, phantom_landmark_names[l]);
        if (!ns || ns->n < 1) {
            hg_fail("phantom: template has no node set '%s'", phantom_landmark_names[l]);
            goto fail;
        }
        pc->landmark_nodes[l] = ns->ids[0];
        memcpy(pc->landmarks[l], pc->gt->nodes + 3 * ns->ids[0], sizeof(double[3]));
    }
    /* 7. render HU through the backward map, blur, noise, window */
    pc->image = hg_volume_new(cfg->size, cfg->size, cfg->size);
    if (!pc->image) goto fail;
    for (int d = 0; d < 3; d++) pc->image->affine[d][3] = pc->center[d] - (cfg->size - 1) / 2.0;
    hg_volume *labels = tissue_grid(pc->template_mesh, cfg->label_cell, 2.0);
    if (!labels) goto fail;
    hg_volume *tissue_hu = tissue_hu_grid(pc->tissue_var);
    if (!tissue_hu) { hg_volume_free(labels); goto fail; }
    render_ctx rc = {.pc = pc, .labels = labels, .inv_cell = 1.0 / cfg->label_cell, .tissue_hu = tissue_hu};
    for (int d = 0; d < 3; d++) {
        rc.lo[d] = labels->affine[d][3];
        rc.tissue_lo[d] = tissue_hu->affine[d][3];
    }
    int bad = hg_render_supersample(pc->image, cfg->supersample, hu_at, &rc);
    hg_volume_free(labels);
    hg_volume_free(tissue_hu);
    if (bad) goto fail;
    if (hg_volume_gaussian_blur(pc->image, cfg->blur_mm)) goto fail;
    hg_volume_add_noise(pc->image, &r, cfg->noise_hu);
    if (hg_prep_window(pc->image, cfg->window_lo, cfg->window_hi)) goto fail;
    return 0;
fail:;
    char msg[512];
    snprintf(msg, sizeof msg, "%s", hg_error());
    phantom_case_free(pc);
    return hg_fail("phantom case (seed %llu): %s", (unsigned long long)seed, msg);
}

/* ---- saving ---------------------------------------------------------------------- */
static cJSON *json_vec(const double *v, int n) {
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; i < n; i++) cJSON_AddItemToArray(a, cJSON_CreateNumber(v[i]));
    return a;
}

char *phantom_case_json(const phantom_case *pc) {
    cJSON *root = cJSON_CreateObject();
    char seedbuf[32];
    snprintf(seedbuf, sizeof seedbuf, "%llu", (unsigned long long)pc->seed);
    cJSON_AddStringToObject(root, "seed", seedbuf); /* a string: u64 does not fit a double */
    cJSON_AddNumberToObject(root, "opening", pc->opening);
    cJSON_AddNumberToObject(root, "size", pc->cfg.size);
    cJSON_AddItemToObject(root, "image_affine", json_vec(&pc->image->affine[0][0], 16));
    cJSON *anat = cJSON_CreateObject();
    for (int i = 0; i < valve_template_param_count(); i++) {
        const valve_template_param_info *info = valve_template_param_at(i);
        cJSON_AddNumberToObject(anat, info->name, valve_template_param_get(&pc->tp, i));
    }
    cJSON_AddItemToObject(root, "template", anat);
    cJSON *def = cJSON_CreateObject();
    cJSON_AddStringToObject(def, "map", "template p = y + u(y), y = R^T (x - center - shift) + center");
    cJSON_AddItemToObject(def, "origin", json_vec(pc->field->origin, 3));
    cJSON_AddNumberToObject(def, "spacing", pc->field->spacing);
    double nd[3] = {(double)pc->field->n[0], (double)pc->field->n[1], (double)pc->field->n[2]};
    cJSON_AddItemToObject(def, "n", json_vec(nd, 3));
    int64_t ncoef = pc->field->n[0] * pc->field->n[1] * pc->field->n[2] * 3;
    cJSON_AddItemToObject(def, "coef", json_vec(pc->field->coef, (int)ncoef));
    cJSON_AddItemToObject(root, "deformation", def);
    cJSON *rig = cJSON_CreateObject();
    cJSON_AddItemToObject(rig, "center", json_vec(pc->center, 3));
    cJSON_AddItemToObject(rig, "angles_deg_xyz", json_vec(pc->rot_deg, 3));
    cJSON_AddItemToObject(rig, "rotation", json_vec(&pc->rot[0][0], 9));
    cJSON_AddItemToObject(rig, "shift", json_vec(pc->shift, 3));
    cJSON_AddItemToObject(root, "rigid", rig);
    cJSON *calc = cJSON_CreateArray();
    for (int s = 0; s < pc->n_calc; s++) cJSON_AddItemToArray(calc, json_vec(pc->calc[s], 4));
    cJSON_AddItemToObject(root, "calcium_template_xyzr", calc);
    cJSON *hu = cJSON_CreateObject();
    cJSON_AddNumberToObject(hu, "lumen", pc->hu_lumen);
    cJSON_AddNumberToObject(hu, "wall", pc->cfg.hu_wall);
    cJSON_AddNumberToObject(hu, "leaflet", pc->cfg.hu_leaflet);
    cJSON_AddNumberToObject(hu, "tissue", pc->hu_tissue);
    cJSON_AddNumberToObject(hu, "tissue_spread", pc->cfg.hu_tissue_spread);
    cJSON_AddNumberToObject(hu, "calcium", pc->cfg.hu_calcium);
    cJSON_AddNumberToObject(hu, "noise", pc->cfg.noise_hu);
    cJSON_AddNumberToObject(hu, "blur_mm", pc->cfg.blur_mm);
    double win[2] = {pc->cfg.window_lo, pc->cfg.window_hi};
    cJSON_AddItemToObject(hu, "window", json_vec(win, 2));
    cJSON_AddItemToObject(root, "intensity", hu);
    char *s = cJSON_Print(root);
    cJSON_Delete(root);
    return s;
}

static char *landmarks_json(const phantom_case *pc) {
    cJSON *root = cJSON_CreateObject();
    cJSON_AddStringToObject(root, "units", "mm");
    cJSON_AddStringToObject(root, "frame", "world of image.nii.gz (its affine)");
    cJSON *lm = cJSON_CreateObject();
    for (int l = 0; l < PHANTOM_N_LANDMARKS; l++) {
        cJSON *e = cJSON_CreateObject();
        cJSON_AddItemToObject(e, "xyz", json_vec(pc->landmarks[l], 3));
        cJSON_AddNumberToObject(e, "node", (double)pc->landmark_nodes[l]);
        cJSON_AddItemToObject(lm, phantom_landmark_names[l], e);
    }
    cJSON_AddItemToObject(root, "landmarks", lm);
    char *s = cJSON_Print(root);
    cJSON_Delete(root);
    return s;
}

/* text + a newline, atomically */
static int write_text(const char *path, const char *text) {
    if (!text) return hg_fail("%s: nothing to write (out of memory)", path);
    size_t n = strlen(text);
    char *line = malloc(n + 2);
    if (!line) return hg_fail("%s: out of memory", path);
    memcpy(line, text, n);
    memcpy(line + n, "\n", 2);
    int rc = hg_write_text_atomic(path, line);
    free(line);
    return rc;
}

int phantom_save(const phantom_case *pc, const char *dir) {
    if (!pc || !pc->gt || !pc->image) return hg_fail("phantom_save: empty case");
    char tmp[4096], path[4200], old[4200];
    if (snprintf(tmp, sizeof tmp, "%s.tmp", dir) >= (int)sizeof tmp) return hg_fail("%s: path too long", dir);
    hg_remove_tree(tmp);
    if (mkdir(tmp, 0777) != 0) return hg_fail("%s: cannot create: %s", tmp, strerror(errno));
    snprintf(path, sizeof path, "%s/image.nii.gz", tmp);
    if (hg_volume_write_nifti(pc->image, path)) goto fail;
    snprintf(path, sizeof path, "%s/gt_mesh.inp", tmp);
    hg_mesh_inp_opts io = {.heading = "hexgrad phantom ground truth"};
    if (hg_mesh_write_inp(pc->gt, path, &io)) goto fail;
    for (int c = 0; c < 4; c++) {
        char sname[64];
        snprintf(sname, sizeof sname, "%s_base", phantom_components[c]);
        const hg_mesh_surface *s = hg_mesh_find_surface(pc->gt, sname);
        if (!s) { hg_fail("phantom_save: ground truth has no surface '%s'", sname); goto fail; }
        int64_t *map = NULL;
        hg_mesh *surf = hg_mesh_extract_surface(pc->gt, s, &map);
        free(map);
        if (!surf) goto fail;
        snprintf(path, sizeof path, "%s/gt_%s.vtk", tmp, phantom_components[c]);
        int bad = hg_mesh_write_vtk(surf, path, NULL);
        hg_mesh_free(surf);
        if (bad) goto fail;
    }
    char *txt = landmarks_json(pc);
    snprintf(path, sizeof path, "%s/landmarks.json", tmp);
    int bad = write_text(path, txt);
    free(txt);
    if (bad) goto fail;
    txt = phantom_case_json(pc);
    snprintf(path, sizeof path, "%s/case.json", tmp);
    bad = write_text(path, txt);
    free(txt);
    if (bad) goto fail;
    /* replace an older case of the same name: move it aside, move the new one in */
    snprintf(old, sizeof old, "%s.old", dir);
    hg_remove_tree(old);
    struct stat st;
    int had_old = stat(dir, &st) == 0;
    if (had_old && rename(dir, old) != 0) { hg_fail("%s: cannot replace: %s", dir, strerror(errno)); goto fail; }
    if (rename(tmp, dir) != 0) { hg_fail("%s: cannot rename into place: %s", dir, strerror(errno)); goto fail; }
    if (had_old) hg_remove_tree(old);
    return 0;
fail:;
    char msg[512];
    snprintf(msg, sizeof msg, "%s", hg_error());
    hg_remove_tree(tmp);
    return hg_fail("%s", msg);
}
