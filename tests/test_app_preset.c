/* The authors' six configurations as presets (`valve train --preset NAME`): --print-config
 * prints their settings (checked against a table written here from their params.json files,
 * not from config.c's), flags after a preset override it and flags before it do not, a bad
 * name is one line and exit 2, a run with a preset resumes; the open template is the one
 * deformed and ARAP's rest shape; every preset trains; the fixed ground-truth points and the
 * choice of the best model by the validation loss. */
#include "testutil.h"
#include "test_sys.h"
#include "test_app_tiny.h"
#include <cjson/cJSON.h>
#include <fcntl.h>
#include <unistd.h>
#include "apps/valve/augment.h"
#include "apps/valve/cli.h"
#include "apps/valve/model.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "mesh/image/render.h"

static char root[256], data[300];

static int setup(void **state) {
    snprintf(root, sizeof root, "/tmp/hg_test_preset_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    return tiny_phantoms(data, "3", "2,1,0");
}

static int teardown(void **state) { return test_rm_rf(root); }

/* Run `valve train argv...` with stdout (fd 1) and stderr (fd 2) going to files; returns the
 * exit code, *out and *err the texts (malloc'd). */
static int train_captured(int argc, const char **argv, char **out, char **err) {
    char po[400], pe[400];
    snprintf(po, sizeof po, "%s/stdout.txt", root);
    snprintf(pe, sizeof pe, "%s/stderr.txt", root);
    fflush(stdout);
    fflush(stderr);
    int so = dup(1), se = dup(2);
    int fo = open(po, O_WRONLY | O_CREAT | O_TRUNC, 0644), fe = open(pe, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(so >= 0 && se >= 0 && fo >= 0 && fe >= 0);
    dup2(fo, 1);
    dup2(fe, 2);
    int rc = test_call(cmd_train, argc, argv);
    fflush(stdout);
    fflush(stderr);
    dup2(so, 1);
    dup2(se, 2);
    close(so), close(se), close(fo), close(fe);
    *out = OK_PTR(valve_read_text(po));
    *err = OK_PTR(valve_read_text(pe));
    return rc;
}

/* The authors' values: experiments/<theirs>/params.json at commit 6d9e66a, their loss and
 * augmentation code (docs/experiment.md, the departures table). */
typedef struct authors {
    const char *preset, *model, *reg;
    double lambda;       /* loss_lambdas (gcn_geo: [10, 1, 10] are the three weights) */
    int sigma;           /* bspline_sigma (U-Net) */
    double softmax_base; /* arap_softmax_base_exp (wARAP) */
} authors;
static const authors table[] = {
    {"unet-bending", "unet", "bending", 3e-3, 1, 0},
    {"unet-arap", "unet", "arap", 5, 1, 0},
    {"unet-warap", "unet", "warap", 1, 3, 2},
    {"gcn-geo", "gcn", "geo", 1, 0, 0},
    {"gcn-arap", "gcn", "arap", 5, 0, 0},
    {"gcn-warap", "gcn", "warap", 5, 0, 2.718281828459045},
};

static double num(cJSON *o, const char *k) {
    cJSON *v = cJSON_GetObjectItem(o, k);
    if (!cJSON_IsNumber(v)) fail_msg("--print-config: no number %s", k);
    return v->valuedouble;
}
static const char *str(cJSON *o, const char *k) {
    cJSON *v = cJSON_GetObjectItem(o, k);
    if (!cJSON_IsString(v)) fail_msg("--print-config: no string %s", k);
    return v->valuestring;
}
static bool boolean(cJSON *o, const char *k) {
    cJSON *v = cJSON_GetObjectItem(o, k);
    if (!cJSON_IsBool(v)) fail_msg("--print-config: no bool %s", k);
    return cJSON_IsTrue(v);
}

static cJSON *print_config(int argc, const char **argv) {
    char *out, *err;
    assert_int_equal(train_captured(argc, argv, &out, &err), CLI_OK);
    assert_string_equal(err, "");
    cJSON *o = cJSON_Parse(out);
    if (!cJSON_IsObject(o)) fail_msg("--print-config printed no JSON object: %s", out);
    /* the object config.json holds: it reads back as a configuration */
    valve_config back;
    valve_config_defaults(&back);
    OK_INT(valve_config_from_json(&back, out, "printed"));
    free(out);
    free(err);
    return o;
}

static void test_presets_print_the_authors_settings(void **state) {
    for (size_t k = 0; k < sizeof table / sizeof table[0]; k++) {
        const authors *a = &table[k];
        const char *argv[] = {"train", "--preset", a->preset, "--print-config"};
        cJSON *o = print_config(4, argv);
        assert_string_equal(str(o, "model"), a->model);
        assert_string_equal(str(o, "reg"), a->reg);
        assert_true(num(o, "lambda") == a->lambda);
        if (a->sigma) assert_int_equal((int)num(o, "sigma"), a->sigma);
        if (a->softmax_base) assert_true(fabs(num(o, "softmax_base") - a->softmax_base) < 1e-15);
        /* all six: the open template (template_load_fn cad_open_valve_*; ARAP's rest shape
         * CAD_open_valve_vol_mesh), lr 1e-4, 2000 epochs, batch 1, 64^3, 16 filters, dropout
         * 0.4, augmentation chance 0.9 at spacing 12 with uniform coefficients of half-width
         * 0.4 grid units, 10 squarings, geo weights 10/1/10, 10000/3000 points */
        assert_string_equal(str(o, "template"), "open");
        assert_true(num(o, "lr") == 1e-4);
        assert_int_equal((int)num(o, "epochs"), 2000);
        assert_int_equal((int)num(o, "global_batch"), 0); /* one sample per step */
        assert_int_equal((int)num(o, "image_size"), 64);
        assert_int_equal((int)num(o, "base_filters"), 16);
        assert_true(num(o, "dropout") == 0.4);
        assert_true(num(o, "aug_prob") == 0.9);
        assert_int_equal((int)num(o, "aug_sigma"), 12);
        assert_string_equal(str(o, "aug_dist"), "uniform");
        assert_string_equal(str(o, "aug_map"), "diffeomorphic"); /* BsplineTransformation(diffeomorphic=True) */
        assert_true(fabs(num(o, "aug_mm") - 0.4 * 31.5) < 1e-12);
        assert_int_equal((int)num(o, "squarings"), 10);
        assert_true(num(o, "w_edge") == 10 && num(o, "w_laplacian") == 1 && num(o, "w_normal") == 10);
        assert_int_equal((int)num(o, "points_wall"), 10000);
        assert_int_equal((int)num(o, "points_leaflet"), 3000);
        assert_string_equal(str(o, "bending_form"), "sobel");
        assert_string_equal(str(o, "geo_form"), "authors");
        assert_true(boolean(o, "alpha_grad"));
        assert_true(num(o, "lr_drop_step") == 0);
        bool unet = !strcmp(a->model, "unet");
        assert_true(boolean(o, "ds3_bias") == unet); /* model/unet3d_mtm.py: bias=True */
        assert_string_equal(str(o, "last_init"), unet ? "authors" : "small");
        assert_string_equal(str(o, "gcn_frame"), unet ? "grid" : "voxels"); /* gcn_displace_regression.py */
        assert_string_equal(str(o, "gt_points"), "fixed"); /* CT_just_load_gt_pcl_Dataset: loaded once */
        assert_string_equal(str(o, "best_by"), "loss");    /* main.py: is_best on val_metrics['loss'] */
        cJSON_Delete(o);
    }
    /* without a preset: today's defaults (the closed template, our forms) */
    const char *argv[] = {"train", "--print-config"};
    cJSON *o = print_config(2, argv);
    assert_string_equal(str(o, "template"), "closed");
    assert_string_equal(str(o, "bending_form"), "central");
    assert_string_equal(str(o, "geo_form"), "union");
    assert_string_equal(str(o, "aug_dist"), "normal");
    assert_string_equal(str(o, "aug_map"), "displacement");
    assert_false(boolean(o, "ds3_bias"));
    assert_string_equal(str(o, "gcn_frame"), "grid");
    assert_string_equal(str(o, "gt_points"), "resample");
    assert_string_equal(str(o, "best_by"), "chamfer");
    cJSON_Delete(o);
}

static void test_flags_after_a_preset_override_it(void **state) {
    const char *after[] = {"train", "--preset", "unet-arap", "--lambda", "7", "--template", "closed", "--print-config"};
    cJSON *o = print_config(8, after);
    assert_true(num(o, "lambda") == 7);
    assert_string_equal(str(o, "template"), "closed");
    assert_int_equal((int)num(o, "sigma"), 1); /* the rest is the preset's */
    cJSON_Delete(o);
    const char *before[] = {"train", "--lambda", "7", "--preset", "unet-arap", "--print-config"};
    o = print_config(6, before);
    assert_true(num(o, "lambda") == 5); /* the preset replaces what came before it */
    cJSON_Delete(o);
    /* an override is checked as any flag */
    char *out, *err;
    const char *bad[] = {"train", "--preset", "gcn-geo", "--template", "ajar", "--print-config"};
    assert_int_equal(train_captured(6, bad, &out, &err), CLI_USAGE);
    assert_non_null(strstr(err, "template 'ajar' (closed or open)"));
    assert_string_equal(out, "");
    free(out);
    free(err);
}

static void test_bad_preset_name(void **state) {
    char *out, *err;
    const char *argv[] = {"train", "--data", data, "--out", "/tmp/never", "--preset", "unet-smooth"};
    assert_int_equal(train_captured(7, argv, &out, &err), CLI_USAGE);
    assert_string_equal(out, "");
    int lines = 0;
    for (char *p = err; *p; p++) lines += *p == '\n';
    assert_int_equal(lines, 1);
    assert_non_null(strstr(err, "unknown preset 'unet-smooth'"));
    assert_non_null(strstr(err, "unet-bending, unet-arap, unet-warap, gcn-geo, gcn-arap, gcn-warap"));
    free(out);
    free(err);
    const char *missing[] = {"train", "--preset"};
    assert_int_equal(train_captured(2, missing, &out, &err), CLI_USAGE);
    assert_non_null(strstr(err, "--preset needs a value"));
    free(out);
    free(err);
    assert_int_not_equal(access("/tmp/never", F_OK), 0);
}

#define TINY "--image-size", "32", "--base-filters", "2", "--points-wall", "300", "--points-leaflet", "100", \
             "--threads", "1", "--quiet"

/* Rows of a log.csv after its header. */
static int log_rows(const char *run) {
    char p[500];
    snprintf(p, sizeof p, "%s/log.csv", run);
    char *t = OK_PTR(valve_read_text(p));
    int rows = -1;
    for (char *q = t; *q; q++) rows += *q == '\n';
    assert_non_null(strstr(t, ",alpha_closed,alpha_mixed,validity,seconds\n"));
    free(t);
    return rows;
}

static void test_resume_with_a_preset(void **state) {
    char run[400];
    snprintf(run, sizeof run, "%s/warap", root);
    const char *first[] = {"train", "--data", data, "--out", run, "--preset", "unet-warap", TINY, "--max-steps", "2"};
    assert_int_equal(test_call(cmd_train, 20, first), CLI_OK);
    assert_int_equal(log_rows(run), 2);
    const char *more[] = {"train", "--data", data, "--out", run, "--resume", "--preset", "unet-warap", TINY,
                          "--max-steps", "3"};
    assert_int_equal(test_call(cmd_train, 21, more), CLI_OK);
    assert_int_equal(log_rows(run), 3);
    /* the stored settings are the preset's */
    char p[500];
    snprintf(p, sizeof p, "%s/config.json", run);
    valve_config c;
    valve_config_defaults(&c);
    OK_INT(valve_config_load(&c, p));
    assert_string_equal(c.template, "open");
    assert_true(c.lambda == 1 && c.squarings == 10 && c.ds3_bias);
    /* resuming with only --resume (the stored settings) works too; another preset is refused */
    const char *plain[] = {"train", "--data", data, "--out", run, "--resume", "--max-steps", "4", "--quiet"};
    assert_int_equal(test_call(cmd_train, 9, plain), CLI_OK);
    assert_int_equal(log_rows(run), 4);
    const char *other[] = {"train", "--data", data, "--out", run, "--resume", "--preset", "unet-arap", TINY,
                           "--max-steps", "5"};
    assert_int_equal(test_call(cmd_train, 21, other), CLI_USAGE);
    assert_int_equal(log_rows(run), 4);
}

/* Every preset trains (at the tiny scale) with finite losses; wARAP logs alpha_mixed. */
static void test_every_preset_trains(void **state) {
    for (size_t k = 0; k < sizeof table / sizeof table[0]; k++) {
        char run[400], p[500];
        snprintf(run, sizeof run, "%s/run_%s", root, table[k].preset);
        const char *argv[] = {"train", "--data", data, "--out", run, "--preset", table[k].preset, TINY, "--max-steps", "1"};
        if (test_call(cmd_train, 20, argv) != CLI_OK) fail_msg("preset %s does not train", table[k].preset);
        assert_int_equal(log_rows(run), 1);
        snprintf(p, sizeof p, "%s/log.csv", run);
        char *t = OK_PTR(valve_read_text(p));
        double loss = strtod(strchr(strchr(strchr(strchr(t, '\n') + 1, ',') + 1, ',') + 1, ',') + 1, NULL);
        if (!(isfinite(loss) && loss > 0)) fail_msg("preset %s: loss %g", table[k].preset, loss);
        free(t);
    }
}

/* The chamfer column of log.csv per step, and the step's case (0 or 1 of the two). */
static int log_chamfer(const char *run, double *chamfer, int *case_of, int max_rows) {
    char p[500];
    snprintf(p, sizeof p, "%s/log.csv", run);
    char *t = OK_PTR(valve_read_text(p)), *line = strchr(t, '\n') + 1;
    int n = 0;
    for (; *line && n < max_rows; line = strchr(line, '\n') + 1, n++) { /* step,epoch,case,loss,chamfer */
        char *f = strchr(strchr(line, ',') + 1, ',') + 1;
        case_of[n] = !strncmp(f, "case_0001", 9);
        chamfer[n] = strtod(strchr(strchr(f, ',') + 1, ',') + 1, NULL);
    }
    free(t);
    return n;
}

/* gt_points fixed (the authors' point clouds, loaded once per case): a training case's points
 * are the same every time they are drawn, another case's or another seed's are not, and they
 * are valve_gt_points' draw from the case's stream, in world mm (back in the voxel frame to
 * float precision); the augmentation moves them exactly as it moves the surfaces. */
static void test_fixed_ground_truth_points(void **state) {
    valve_dataset d;
    OK_INT(valve_dataset_load(&d, data, "train", 0));
    assert_int_equal(d.n, 2);
    valve_templates tpl;
    OK_INT(valve_templates_builtin(&tpl, 32, d.cases[0].image->affine, 500));
    valve_config cfg;
    tiny_config(&cfg, "unet", "arap");
    const int64_t n = cfg.points_wall + 3 * (int64_t)cfg.points_leaflet;
    hg_ctx *c = OK_PTR(hg_ctx_new((size_t)1 << 26, (size_t)1 << 26));
    double *p[4];
    for (int k = 0; k < 4; k++) p[k] = OK_PTR(malloc(sizeof(double) * 3 * (size_t)n));
    OK_INT(valve_gt_points_fixed(c, &d.cases[0], &cfg, 0, &tpl, p[0]));
    OK_INT(valve_gt_points_fixed(c, &d.cases[0], &cfg, 0, &tpl, p[1]));
    assert_memory_equal(p[0], p[1], sizeof(double) * 3 * (size_t)n);
    OK_INT(valve_gt_points_fixed(c, &d.cases[1], &cfg, 1, &tpl, p[2]));
    cfg.seed = 6;
    OK_INT(valve_gt_points_fixed(c, &d.cases[0], &cfg, 0, &tpl, p[3]));
    cfg.seed = 5;
    double other_case = 0, other_seed = 0;
    for (int64_t i = 0; i < 3 * n; i++) {
        other_case = fmax(other_case, fabs(p[2][i] - p[0][i]));
        other_seed = fmax(other_seed, fabs(p[3][i] - p[0][i]));
    }
    assert_true(other_case > 0.5 && other_seed > 0.5); /* mm */
    hg_tensor *fixed[VALVE_N_COMP], *drawn[VALVE_N_COMP];
    OK_INT(valve_points_tensors(c, &cfg, p[0], tpl.world_to_voxel, fixed));
    hg_rng r;
    hg_rng_seed(&r, hg_train_seed(cfg.seed, VALVE_STREAM_GT_POINTS, 0));
    OK_INT(valve_gt_points(c, &d.cases[0], &cfg, &r, tpl.world_to_voxel, drawn));
    for (int k = 0; k < VALVE_N_COMP; k++) {
        assert_int_equal(fixed[k]->shape[0], k ? cfg.points_leaflet : cfg.points_wall);
        for (int64_t i = 0; i < fixed[k]->numel; i++)
            if (!(fabs(hg_tensor_get(fixed[k], i) - hg_tensor_get(drawn[k], i)) < 1e-4))
                fail_msg("component %d, value %lld: %g against %g drawn", k, (long long)i, hg_tensor_get(fixed[k], i),
                         hg_tensor_get(drawn[k], i));
    }
    for (int k = 0; k < 4; k++) free(p[k]);
    hg_ctx_free(c);
    valve_templates_free(&tpl);
    valve_dataset_free(&d);

    OK_INT(valve_dataset_load(&d, data, "train", 0));
    const valve_case *cs = &d.cases[0];
    for (int k = 0; k < VALVE_N_COMP; k++) {
        int64_t n = cs->gt[k]->n_nodes;
        double *pts = OK_PTR(malloc(sizeof(double) * 3 * (size_t)n));
        memcpy(pts, cs->gt[k]->nodes, sizeof(double) * 3 * (size_t)n);
        hg_rng r;
        hg_rng_seed(&r, 7 + (uint64_t)k);
        valve_case aug;
        OK_INT(valve_augment(cs, &r, 24, 12.6, true, &aug, n, pts));
        double off = 0, moved = 0;
        for (int64_t i = 0; i < 3 * n; i++) {
            off = fmax(off, fabs(pts[i] - aug.gt[k]->nodes[i]));
            moved = fmax(moved, fabs(pts[i] - cs->gt[k]->nodes[i]));
        }
        if (!(off == 0 && moved > 0.1)) fail_msg("component %d: points %g mm off the moved surface, moved %g mm", k, off, moved);
        valve_case_free(&aug);
        free(pts);
    }
    valve_dataset_free(&d);
}

/* The authors' augmentation (aug_map diffeomorphic): the image resampled through phi = exp(v)
 * and the points moved by exp(-v) agree. Images that hold their own world coordinates (ramps,
 * exact under trilinear interpolation) become phi itself; read at a moved point p' they give
 * back the point p it came from, to a fraction of a voxel, for displacements of several
 * voxels; amplitude 0 is the identity, bit for bit; the mesh's nodes move as the points. */
static void test_diffeomorphic_augmentation(void **state) {
    valve_dataset d;
    OK_INT(valve_dataset_load(&d, data, "train", 0));
    const valve_case *cs = &d.cases[0];
    const hg_volume *v = cs->image;
    hg_ctx *c = OK_PTR(hg_ctx_new((size_t)1 << 27, (size_t)1 << 26));
    valve_case ramp = *cs; /* the case with image = world coordinate a */
    hg_volume *coord[3];
    for (int a = 0; a < 3; a++) {
        coord[a] = OK_PTR(hg_volume_clone(v));
        for (int64_t k = 0; k < v->nz; k++)
            for (int64_t j = 0; j < v->ny; j++)
                for (int64_t i = 0; i < v->nx; i++) {
                    double ijk[3] = {(double)i, (double)j, (double)k}, x[3];
                    hg_volume_voxel_to_world(v, ijk, x);
                    *hg_volume_at(coord[a], i, j, k) = (float)x[a];
                }
    }
    /* the wall's nodes away from the border (phi takes them inside) */
    const hg_mesh *wall = cs->gt[0];
    int64_t n = wall->n_nodes;
    double *moved = OK_PTR(malloc(sizeof(double) * 3 * (size_t)n));
    for (int amplitude = 0; amplitude < 2; amplitude++) {
        double worst = 0, largest = 0;
        for (int a = 0; a < 3; a++) {
            memcpy(moved, wall->nodes, sizeof(double) * 3 * (size_t)n);
            ramp.image = coord[a];
            hg_rng r;
            hg_rng_seed(&r, 9); /* the same field for the three images */
            valve_case aug;
            OK_INT(valve_augment_diffeomorphic(c, &ramp, &r, 12, amplitude ? 12.6 : 0, true, 10, &aug, n, moved));
            for (int64_t i = 0; i < n; i++) {
                double ijk[3];
                hg_affine4_apply(cs->world_to_voxel, wall->nodes + 3 * i, ijk);
                bool inside = true; /* phi near p' stays in the image: p 2 voxels from its faces */
                for (int q = 0; q < 3; q++) inside &= ijk[q] >= 2 && ijk[q] <= (q ? q == 1 ? v->ny : v->nz : v->nx) - 3;
                double back = hg_volume_sample_world(aug.image, moved + 3 * i, NAN);
                if (!inside || isnan(back)) continue;
                worst = fmax(worst, fabs(back - wall->nodes[3 * i + a]));
                largest = fmax(largest, fabs(moved[3 * i + a] - wall->nodes[3 * i + a]));
                /* the mesh's nodes moved as the extra points */
                assert_true(aug.gt[0]->nodes[3 * i + a] == moved[3 * i + a]);
            }
            if (!amplitude) {
                assert_memory_equal(aug.image->data, coord[a]->data, sizeof(float) * (size_t)(v->nx * v->ny * v->nz));
                assert_memory_equal(moved, wall->nodes, sizeof(double) * 3 * (size_t)n);
            }
            valve_case_free(&aug);
            hg_ctx_reset(c);
        }
        double voxel = sqrt(v->affine[0][0] * v->affine[0][0] + v->affine[1][0] * v->affine[1][0] +
                            v->affine[2][0] * v->affine[2][0]);
        /* exp(v) and exp(-v) by 10 discrete squarings are inverses up to the trilinear steps:
         * 0.18 mm here at 6.6 mm of motion (the tiny image's field is twice the authors' in grid
         * units); a swapped axis or sign is off by the motion itself */
        if (amplitude && !(largest > 3 * voxel && worst < 0.35 * voxel))
            fail_msg("points moved up to %g mm; the warped coordinates give them back to %g mm (voxel %g mm)", largest,
                     worst, voxel);
    }
    free(moved);
    for (int a = 0; a < 3; a++) hg_volume_free(coord[a]);
    hg_ctx_free(c);
    valve_dataset_free(&d);
}

/* best_by loss (the authors' criterion) changes what best.safetensors is chosen by, not the
 * training: the same log.csv; val.csv holds the validation loss, the Chamfer term plus
 * lambda x ARAP (far from 0 with the authors' last-conv init). */
static void test_best_by_loss(void **state) {
    char run[2][400], p[900];
    char *val[2];
    for (int by_loss = 0; by_loss < 2; by_loss++) {
        snprintf(run[by_loss], sizeof run[by_loss], "%s/best_by_%d", root, by_loss);
        const char *argv[] = {"train", "--data", data, "--out", run[by_loss], "--preset", "unet-arap", TINY,
                              "--best-by", by_loss ? "loss" : "chamfer", "--max-steps", "4"};
        assert_int_equal(test_call(cmd_train, (int)(sizeof argv / sizeof *argv), argv), CLI_OK);
        snprintf(p, sizeof p, "%s/val.csv", run[by_loss]);
        val[by_loss] = OK_PTR(valve_read_text(p));
        snprintf(p, sizeof p, "%s/curves.png", run[by_loss]);
        assert_int_equal(access(p, F_OK), 0);
    }
    double la[4], lb[4];
    int ca[4], cb[4];
    assert_int_equal(log_chamfer(run[0], la, ca, 4), 4);
    assert_int_equal(log_chamfer(run[1], lb, cb, 4), 4);
    assert_memory_equal(la, lb, sizeof la);
    assert_true(!strncmp(val[0], "step,epoch,val_chamfer,best\n", 28));
    assert_true(!strncmp(val[1], "step,epoch,val_loss,best\n", 25));
    const char *ra = strchr(val[0], '\n') + 1, *rb = strchr(val[1], '\n') + 1;
    for (int row = 0; row < 2; row++, ra = strchr(ra, '\n') + 1, rb = strchr(rb, '\n') + 1) {
        double vc = strtod(strchr(strchr(ra, ',') + 1, ',') + 1, NULL);
        double vl = strtod(strchr(strchr(rb, ',') + 1, ',') + 1, NULL);
        if (!(isfinite(vc) && vl > vc * 1.01)) fail_msg("validation %d: loss %g, chamfer %g", row + 1, vl, vc);
    }
    free(val[0]);
    free(val[1]);
}

/* With template open the model deforms the open template: a fresh U-Net (field ~0) or GCN
 * (displacements ~0) puts the nodes on the open template, and plain ARAP (rest = open) is ~0
 * there; with template closed, on the closed one. */
static void test_the_open_template_is_deformed(void **state) {
    double v2w[4][4] = {{2, 0, 0, 0}, {0, 2, 0, 0}, {0, 0, 2, 0}, {0, 0, 0, 1}}; /* 32 voxels of 2 mm */
    valve_templates tpl;
    OK_INT(valve_templates_builtin(&tpl, 32, v2w, 500));
    assert_true(tpl.surf_node_start[0] == 0 && tpl.surf_node_start[VALVE_N_COMP] == tpl.n_surf_nodes);
    double apart = 0;
    for (int64_t i = 0; i < tpl.x0_vox->numel; i++)
        apart = fmax(apart, fabs(hg_tensor_get(tpl.x0_vox, i) - hg_tensor_get(tpl.x0_vox_open, i)));
    assert_true(apart > 2); /* voxels */
    hg_ctx *c = OK_PTR(hg_ctx_new((size_t)1 << 28, (size_t)1 << 28));
    hg_arena *a = OK_PTR(hg_arena_new("image", (size_t)1 << 20));
    hg_tensor *img = OK_PTR(hg_tensor_zeros(a, HG_F32, HG_SHAPE(1, 1, 32, 32, 32)));
    for (int model = 0; model < 3; model++) /* unet, gcn, gcn in the voxels frame */
        for (int open = 0; open < 2; open++) {
            valve_config cfg;
            valve_config_defaults(&cfg);
            strcpy(cfg.model, model ? "gcn" : "unet");
            if (model == 2) strcpy(cfg.gcn_frame, "voxels");
            strcpy(cfg.reg, "arap");
            strcpy(cfg.template, open ? "open" : "closed");
            cfg.image_size = 32;
            cfg.base_filters = 2;
            cfg.sigma = 4;
            cfg.points_wall = 300, cfg.points_leaflet = 100;
            hg_rng r;
            hg_rng_seed(&r, 1);
            valve_model m;
            OK_INT(valve_model_init(&m, &cfg, &tpl, &r));
            c->training = false;
            hg_set_grad_enabled(c, true);
            valve_forward f;
            OK_INT(valve_model_forward(c, &m, img, NULL, &f));
            const hg_tensor *want = open ? tpl.x0_vox_open : tpl.x0_vox, *other = open ? tpl.x0_vox : tpl.x0_vox_open;
            assert_ptr_equal(valve_model_x0_vox(&m), want);
            double d = 0, d_other = 0;
            for (int64_t i = 0; i < want->numel; i++) {
                d = fmax(d, fabs(hg_tensor_get(f.X, i) - hg_tensor_get(want, i)));
                d_other = fmax(d_other, fabs(hg_tensor_get(f.X, i) - hg_tensor_get(other, i)));
            }
            if (!(d < 0.2 && d_other > 2)) fail_msg("model %d open %d: %g voxels off its template, %g off the other", model, open, d, d_other);
            /* plain ARAP's rest shape is the deformed template: ~0 at the start, not ~0
             * against the other one */
            hg_tensor *gt[VALVE_N_COMP];
            for (int k = 0; k < VALVE_N_COMP; k++) gt[k] = rand_tensor(c->step, &r, HG_F32, HG_SHAPE(50, 3), 5, 25);
            valve_loss_terms terms;
            OK_PTR(valve_loss(c, &m, &f, gt, &r, &terms));
            double to_other = hg_tensor_item(OK_PTR(hg_arap(c, f.X, open ? tpl.rest_closed : tpl.rest_open)));
            if (!(terms.reg < 0.1 * to_other))
                fail_msg("model %d open %d: ARAP %g, against the other template %g", model, open, terms.reg, to_other);
            hg_ctx_reset(c);
            valve_model_free(&m);
        }
    hg_ctx_free(c);
    hg_arena_free(a);
    valve_templates_free(&tpl);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_presets_print_the_authors_settings),
        cmocka_unit_test(test_flags_after_a_preset_override_it),
        cmocka_unit_test(test_bad_preset_name),
        cmocka_unit_test(test_resume_with_a_preset),
        cmocka_unit_test(test_every_preset_trains),
        cmocka_unit_test(test_fixed_ground_truth_points),
        cmocka_unit_test(test_diffeomorphic_augmentation),
        cmocka_unit_test(test_best_by_loss),
        cmocka_unit_test(test_the_open_template_is_deformed),
    };
    return cmocka_run_group_tests_name("app_preset", tests, setup, teardown);
}
