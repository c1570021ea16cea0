#include "apps/valve/run.h"
#include "apps/valve/util.h"
#include "nn/checkpoint.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void valve_format_affine(const double A[4][4], char *buf, size_t n) {
    size_t k = 0;
    for (int i = 0; i < 16 && k < n; i++)
        k += (size_t)snprintf(buf + k, n - k, i ? " %.17g" : "%.17g", A[i / 4][i % 4]);
}

int valve_parse_affine(const char *s, double A[4][4]) {
    for (int i = 0; i < 16; i++) {
        char *end;
        A[i / 4][i % 4] = strtod(s, &end);
        if (end == s || !isfinite(A[i / 4][i % 4])) return -1;
        s = end;
    }
    return 0;
}

void valve_run_free(valve_run *r) {
    valve_model_free(&r->model);
    valve_templates_free(&r->tpl);
    memset(r, 0, sizeof *r);
}

int valve_run_load(valve_run *r, const char *path) {
    memset(r, 0, sizeof *r);
    snprintf(r->path, sizeof r->path, "%s", path);
    hg_st_file *f = hg_st_read(path);
    if (!f) return -1;
    const char *config = hg_st_meta_get(f, "config"), *frame = hg_st_meta_get(f, "voxel_to_world");
    double A[4][4];
    valve_config_defaults(&r->cfg);
    if (!config || !frame || valve_parse_affine(frame, A)) {
        hg_st_free(f);
        return hg_fail("%s: not a valve checkpoint (no config or voxel frame in its metadata)", path);
    }
    int rc = valve_config_from_json(&r->cfg, config, path);
    hg_st_free(f);
    if (rc) return -1;
    if (valve_templates_builtin(&r->tpl, r->cfg.image_size, A, r->cfg.points_wall + 3 * r->cfg.points_leaflet) ||
        valve_model_init(&r->model, &r->cfg, &r->tpl, NULL)) {
        valve_run_free(r);
        return hg_fail("%s: %s", path, hg_error());
    }
    hg_checkpoint ck = {.params = r->model.params, .legacy_name = hg_unet_legacy_name}; /* older names load */
    if (hg_checkpoint_load(path, &ck, HG_CKPT_STRICT, NULL)) { valve_run_free(r); return -1; }
    return 0;
}

hg_mesh *valve_run_predict(valve_run *r, hg_ctx *c, const hg_volume *image, const char *image_name, double *seconds) {
    int S = r->cfg.image_size;
    if (image->nx != S || image->ny != S || image->nz != S) {
        hg_fail("%s: image is %lldx%lldx%lld, the model takes %d^3 (resample it with valve prep)", image_name,
                (long long)image->nx, (long long)image->ny, (long long)image->nz, S);
        return NULL;
    }
    bool was_grad = hg_set_grad_enabled(c, false), was_train = c->training;
    c->training = false;
    double t0 = valve_now();
    valve_forward f;
    int rc = valve_model_forward(c, &r->model, valve_image_tensor(c, image), NULL, &f);
    double dt = valve_now() - t0;
    hg_mesh *m = rc ? NULL : hg_mesh_clone(r->tpl.closed);
    if (m) {
        for (int64_t i = 0; i < m->n_nodes; i++) {
            double ijk[3] = {hg_tensor_get(f.X, 3 * i), hg_tensor_get(f.X, 3 * i + 1), hg_tensor_get(f.X, 3 * i + 2)};
            hg_volume_voxel_to_world(image, ijk, m->nodes + 3 * i);
        }
    }
    hg_ctx_reset(c);
    hg_set_grad_enabled(c, was_grad);
    c->training = was_train;
    if (seconds) *seconds = dt;
    return m;
}
