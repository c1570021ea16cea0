/* The valve app end to end at a tiny scale (32^3 phantoms, U-Net base 2), in-process:
 * phantoms -> train -> resume gives the uninterrupted run's weights bit for bit -> predict
 * writes meshes that read back -> bad inputs fail cleanly without partial outputs. */
#include "testutil.h"
#include "test_sys.h"
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/run.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "mesh/io.h"
#include "nn/checkpoint.h"
#include "tensor/text.h"
#include "nn/conv_internal.h" /* hg_conv_set_threads */
#include "test_app_tiny.h"

static char root[256], data[300];

static int setup(void **state) {
    snprintf(root, sizeof root, "/tmp/hg_test_pipeline_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    return tiny_phantoms(data, "4", "2,1,1");
}

static int teardown(void **state) { return test_rm_rf(root); }

/* Every tensor of two safetensors files equal byte for byte. */
static void assert_same_weights(const char *a, const char *b) {
    hg_st_file *fa = OK_PTR(hg_st_read(a)), *fb = OK_PTR(hg_st_read(b));
    assert_int_equal(fa->n_tensors, fb->n_tensors);
    for (int i = 0; i < fa->n_tensors; i++) {
        const hg_st_tensor *ta = &fa->tensors[i], *tb = hg_st_find(fb, ta->name);
        if (!tb) fail_msg("%s lacks %s", b, ta->name);
        assert_int_equal(ta->end - ta->begin, tb->end - tb->begin);
        if (memcmp(ta->data, tb->data, ta->end - ta->begin)) fail_msg("%s differs between %s and %s", ta->name, a, b);
    }
    hg_st_free(fa);
    hg_st_free(fb);
}

/* The log.csv of two runs: `steps` rows each after the header, the same losses step by step
 * (the seconds column differs). */
static void assert_same_losses(const char *run_a, const char *run_b, int steps) {
    char fa[500], fb[500];
    snprintf(fa, sizeof fa, "%s/log.csv", run_a);
    snprintf(fb, sizeof fb, "%s/log.csv", run_b);
    char *la = OK_PTR(valve_read_text(fa)), *lb = OK_PTR(valve_read_text(fb));
    int rows = 0;
    for (char *p = la; *p; p++) rows += *p == '\n';
    assert_int_equal(rows, steps + 1);
    for (char *p = la, *q = lb; *p && *q;) {
        char *np = strchr(p, '\n'), *nq = strchr(q, '\n');
        char *ep = memrchr(p, ',', (size_t)(np - p)), *eq = memrchr(q, ',', (size_t)(nq - q));
        assert_int_equal(ep - p, eq - q);
        assert_memory_equal(p, q, (size_t)(ep - p));
        p = np + 1;
        q = nq + 1;
    }
    free(la);
    free(lb);
}

/* The same seed gives the same training on 1 and on 2 threads, bit for bit (conv kernels
 * included): every parallel sum has a partition fixed by its size (issue 19, point 7). Both
 * models, so that the GCN's sampling and graph convs are covered too. */
static void test_threads_do_not_change_training(void **state) {
    static const char *models[2][2] = {{"unet", "warap"}, {"gcn", "arap"}};
    for (int m = 0; m < 2; m++) {
        char one[400], two[400], fa[500], fb[500];
        snprintf(one, sizeof one, "%s/threads1_%s", root, models[m][0]);
        snprintf(two, sizeof two, "%s/threads2_%s", root, models[m][0]);
        valve_config cfg;
        tiny_config(&cfg, models[m][0], models[m][1]);
        cfg.max_steps = 3;
        cfg.threads = 1;
        hg_conv_set_threads(1);
        assert_int_equal(valve_train(&cfg, data, one, false, true), 0);
        cfg.threads = 2;
        hg_conv_set_threads(2);
        assert_int_equal(valve_train(&cfg, data, two, false, true), 0);
        hg_conv_set_threads(0);
        snprintf(fa, sizeof fa, "%s/last.safetensors", one);
        snprintf(fb, sizeof fb, "%s/last.safetensors", two);
        assert_same_weights(fa, fb);
        assert_same_losses(one, two, 3);
    }
}

static void test_resume_is_bit_exact(void **state) {
    valve_config cfg;
    tiny_config(&cfg, "unet", "warap");
    cfg.max_steps = 4;
    cfg.checkpoint_every = 2;
    char full[400], part[400], fa[500], fb[500];
    snprintf(full, sizeof full, "%s/full", root);
    snprintf(part, sizeof part, "%s/part", root);
    assert_int_equal(valve_train(&cfg, data, full, false, true), 0);
    cfg.max_steps = 2;
    assert_int_equal(valve_train(&cfg, data, part, false, true), 0);
    cfg.max_steps = 4;
    assert_int_equal(valve_train(&cfg, data, part, true, true), 0);
    snprintf(fa, sizeof fa, "%s/last.safetensors", full);
    snprintf(fb, sizeof fb, "%s/last.safetensors", part);
    assert_same_weights(fa, fb); /* parameters and Adam's moments */
    /* the logs agree too: 4 rows each after the header */
    assert_same_losses(full, part, 4);
    /* resuming with other settings is refused */
    const char *bad[] = {"train", "--data", data, "--out", part, "--resume", "--base-filters", "4", "--quiet"};
    assert_int_equal(test_call(cmd_train, 9, bad), CLI_USAGE);

    /* a run resumes on its own data set only: one byte more in manifest.json is another one */
    char other[400], fp[500];
    snprintf(other, sizeof other, "%s/data_changed", root);
    test_sh_ok("cp -r '%s' '%s' && echo >> '%s/manifest.json'", data, other, other);
    const char *elsewhere[] = {"train", "--data", other, "--out", part, "--resume", "--max-steps", "5", "--quiet"};
    assert_int_equal(test_call(cmd_train, 9, elsewhere), CLI_FAIL);
    /* a checkpoint from before the fix of the hash's offset basis (1469598103934665603, a digit
     * short) recorded the manifest's hash with it: that run still resumes on its data */
    snprintf(fp, sizeof fp, "%s/manifest.json", data);
    size_t n;
    char *manifest = OK_PTR(test_slurp(fp, &n)), now[40], then[40];
    snprintf(now, sizeof now, "fnv1a64:%016llx", (unsigned long long)hg_fnv1a64(manifest, n));
    snprintf(then, sizeof then, "fnv1a64:%016llx",
             (unsigned long long)hg_fnv1a64_from(1469598103934665603ull, manifest, n));
    free(manifest);
    size_t len;
    char *ckpt = OK_PTR(test_slurp(fb, &len)), *at = memmem(ckpt, len, now, strlen(now));
    if (!at) fail_msg("%s does not record the manifest's hash %s", fb, now);
    memcpy(at, then, strlen(then)); /* same length: the header's size is unchanged */
    FILE *f = fopen(fb, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(ckpt, 1, len, f), len);
    assert_int_equal(fclose(f), 0);
    free(ckpt);
    assert_int_equal(test_call(cmd_train, 9, elsewhere), CLI_FAIL); /* still not the other data */
    const char *own[] = {"train", "--data", data, "--out", part, "--resume", "--max-steps", "5", "--quiet"};
    assert_int_equal(test_call(cmd_train, 9, own), CLI_OK);
}

/* lr_drop_step: the steps from it on are Adam steps of lr * lr_drop_factor. A run resumed at
 * the drop with the schedule added equals a fresh run with it, bit for bit; its first dropped
 * step moves each weight by lr_drop_factor times what the constant-lr step moves it (the
 * gradient and the moments are the same before it); and a resumed run cannot change the
 * schedule of the steps it has taken. */
static void test_lr_drop(void **state) {
    valve_config cfg;
    tiny_config(&cfg, "gcn", "arap");
    char cst[400], resumed[400], fresh[400], p[500], q[500];
    snprintf(cst, sizeof cst, "%s/lr_const", root);
    snprintf(resumed, sizeof resumed, "%s/lr_resumed", root);
    snprintf(fresh, sizeof fresh, "%s/lr_fresh", root);
    float *w2, *wc, *wd; /* the weights after 2 steps, after 3 at constant lr, after 3 with the drop */
    int64_t n, nc, nd;
    cfg.max_steps = 2;
    assert_int_equal(valve_train_keep(&cfg, data, resumed, false, true, &w2, &n), 0);
    cfg.max_steps = 3;
    assert_int_equal(valve_train_keep(&cfg, data, cst, false, true, &wc, &nc), 0);
    cfg.lr_drop_step = 2;
    cfg.lr_drop_factor = 0.1;
    assert_int_equal(valve_train_keep(&cfg, data, resumed, true, true, &wd, &nd), 0);
    assert_int_equal(valve_train(&cfg, data, fresh, false, true), 0);
    snprintf(p, sizeof p, "%s/last.safetensors", resumed);
    snprintf(q, sizeof q, "%s/last.safetensors", fresh);
    assert_same_weights(p, q);
    assert_int_equal(nc, n);
    assert_int_equal(nd, n);
    double off = 0, moved = 0;
    for (int64_t i = 0; i < n; i++) {
        double dc = (double)wc[i] - w2[i], dd = (double)wd[i] - w2[i];
        off += fabs(dd - 0.1 * dc);
        moved += fabs(0.1 * dc);
    }
    if (!(moved > 0 && off < 3e-2 * moved)) /* float32 weights: rounding of w2 + step */
        fail_msg("the dropped step moved the weights by %.3g away from 0.1 x the constant step (%.3g)", off, moved);
    free(w2);
    free(wc);
    free(wd);
    /* 3 steps taken, the last at lr 1e-5: moving the drop to step 1 or 4 rewrites history */
    const char *earlier[] = {"train", "--data", data, "--out", resumed, "--resume", "--lr-drop-step", "1",
                             "--max-steps", "4", "--quiet"};
    assert_int_equal(test_call(cmd_train, 11, earlier), CLI_FAIL);
    const char *later[] = {"train", "--data", data, "--out", resumed, "--resume", "--lr-drop-step", "4",
                           "--max-steps", "4", "--quiet"};
    assert_int_equal(test_call(cmd_train, 11, later), CLI_FAIL);
    assert_same_weights(p, q); /* the refused resumes left the run as it was */
}

/* The loss falls when a model fits one case over and over (no augmentation). */
static void test_loss_decreases(void **state) {
    const char *models[2][2] = {{"unet", "arap"}, {"gcn", "warap"}};
    for (int k = 0; k < 2; k++) {
        valve_config cfg;
        tiny_config(&cfg, models[k][0], models[k][1]);
        cfg.aug_prob = 0;
        cfg.dropout = 0;
        cfg.lr = 3e-3;
        cfg.max_steps = 24;
        cfg.checkpoint_every = 24;
        char run[400], log[500];
        snprintf(run, sizeof run, "%s/fit_%s", root, cfg.model);
        assert_int_equal(valve_train(&cfg, data, run, false, true), 0);
        snprintf(log, sizeof log, "%s/log.csv", run);
        char *txt = OK_PTR(valve_read_text(log));
        double first = 0, last = 0;
        int row = 0;
        for (char *line = strchr(txt, '\n') + 1; *line; line = strchr(line, '\n') + 1, row++) {
            char *f = line;
            for (int c = 0; c < 4; c++) f = strchr(f, ',') + 1; /* the chamfer column */
            double v = strtod(f, NULL);
            if (row < 6) first += v / 6;
            if (row >= 18) last += v / 6;
        }
        free(txt);
        assert_int_equal(row, 24);
        if (!(last < 0.8 * first))
            fail_msg("%s + %s: chamfer %.4g over the first 6 steps, %.4g over the last 6", cfg.model, cfg.reg, first, last);
    }
}

static void test_predict_writes_meshes_that_read_back(void **state) {
    char ckpt[500], out[400], img[500], name[500];
    snprintf(ckpt, sizeof ckpt, "%s/full/best.safetensors", root);
    snprintf(out, sizeof out, "%s/pred", root);
    snprintf(img, sizeof img, "%s/case_0003/image.nii.gz", data);
    const char *pr[] = {"predict", "--checkpoint", ckpt, "--out", out, "--raw", img};   /* the network's mesh */
    assert_int_equal(test_call(cmd_predict, 7, pr), 0);
    valve_run run;
    OK_INT(valve_run_load(&run, ckpt));
    hg_ctx *c = OK_PTR(hg_ctx_new(0, 0));
    hg_volume *v = OK_PTR(hg_volume_read_nifti(img));
    hg_mesh *m = OK_PTR(valve_run_predict(&run, c, v, img, NULL));
    snprintf(name, sizeof name, "%s/case_0003.inp", out);
    hg_mesh *back = OK_PTR(hg_mesh_read_inp(name));
    assert_int_equal(back->n_nodes, m->n_nodes);
    assert_int_equal(back->n_elems, m->n_elems);
    for (int64_t i = 0; i < 3 * m->n_nodes; i++) assert_near(back->nodes[i], m->nodes[i], 1e-9);
    assert_non_null(hg_mesh_find_elset(back, "leaflet2"));
    assert_non_null(hg_mesh_find_surface(back, "leaflet2_base"));
    snprintf(name, sizeof name, "%s/case_0003.vtu", out);
    hg_mesh *vtu = OK_PTR(hg_mesh_read_vtu(name));
    assert_int_equal(vtu->n_elems, m->n_elems);
    snprintf(name, sizeof name, "%s/case_0003.png", out);
    struct stat st;
    assert_int_equal(stat(name, &st), 0);
    assert_true(st.st_size > 1000);
    hg_mesh_free(vtu);
    hg_mesh_free(back);
    hg_mesh_free(m);
    /* an image of the wrong size: a clear error, nothing written */
    hg_volume *small = OK_PTR(hg_volume_new(16, 16, 16));
    assert_null(valve_run_predict(&run, c, small, "small.nii.gz", NULL));
    assert_non_null(strstr(hg_error(), "small.nii.gz: image is 16x16x16, the model takes 32^3"));
    snprintf(name, sizeof name, "%s/small.nii.gz", root);
    OK_INT(hg_volume_write_nifti(small, name));
    const char *pr2[] = {"predict", "--checkpoint", ckpt, "--out", out, name};
    assert_int_equal(test_call(cmd_predict, 6, pr2), CLI_FAIL);
    snprintf(name, sizeof name, "%s/small.inp", out);
    assert_int_not_equal(access(name, F_OK), 0);
    hg_volume_free(small);
    hg_volume_free(v);
    hg_ctx_free(c);
    valve_run_free(&run);
    /* a file that is not a checkpoint */
    const char *pr3[] = {"predict", "--checkpoint", img, "--out", out, img};
    assert_int_equal(test_call(cmd_predict, 6, pr3), CLI_FAIL);
}

static void test_eval_runs_on_the_test_split(void **state) {
    char ckpt[500], out[400], csv[500];
    snprintf(ckpt, sizeof ckpt, "%s/full/best.safetensors=trained", root);
    snprintf(out, sizeof out, "%s/eval", root);
    const char *ev[] = {"eval", "--data", data, "--out", out, "--model", "template", "--model", ckpt, "--points", "2000"};
    assert_int_equal(test_call(cmd_eval, 11, ev), 0);
    snprintf(csv, sizeof csv, "%s/per_case.csv", out);
    char *txt = OK_PTR(valve_read_text(csv));
    assert_non_null(strstr(txt, "template,case_0003,leaflet1,"));
    assert_non_null(strstr(txt, "trained,case_0003,landmarks,"));
    free(txt);
    snprintf(csv, sizeof csv, "%s/report.md", out);
    txt = OK_PTR(valve_read_text(csv));
    assert_non_null(strstr(txt, "| template |"));
    assert_non_null(strstr(txt, "| trained |"));
    free(txt);
}

static void test_bad_inputs(void **state) {
    valve_config cfg;
    tiny_config(&cfg, "unet", "arap");
    cfg.max_steps = 1;
    char run[400], bad[400], path[500];
    snprintf(run, sizeof run, "%s/bad_run", root);
    /* a missing data set */
    assert_int_equal(valve_train(&cfg, "/nonexistent/data", run, false, true), CLI_FAIL);
    /* images of another size than the model's */
    cfg.image_size = 48;
    assert_int_equal(valve_train(&cfg, data, run, false, true), CLI_FAIL);
    /* empty ground truth: a case whose wall surface has no points */
    snprintf(bad, sizeof bad, "%s/bad_data", root);
    test_sh_ok("cp -r %s %s && printf '# vtk DataFile Version 4.2\\nempty\\nASCII\\nDATASET POLYDATA\\n" "POINTS 0 double\\n' > %s/case_0000/gt_wall.vtk", data, bad, bad);
    valve_dataset ds;
    assert_int_equal(valve_dataset_load(&ds, bad, "train", 32), -1);
    assert_non_null(strstr(hg_error(), "gt_wall.vtk"));
    /* unknown options and impossible settings are usage errors */
    const char *a1[] = {"train", "--data", data, "--out", run, "--speed", "3"};
    assert_int_equal(test_call(cmd_train, 7, a1), CLI_USAGE);
    const char *a2[] = {"train", "--data", data, "--out", run, "--model", "gcn", "--reg", "bending"};
    assert_int_equal(test_call(cmd_train, 9, a2), CLI_USAGE);
    snprintf(path, sizeof path, "%s/last.safetensors", run);
    assert_int_not_equal(access(path, F_OK), 0); /* nothing half-written */
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_threads_do_not_change_training),
        cmocka_unit_test(test_resume_is_bit_exact),
        cmocka_unit_test(test_lr_drop),
        cmocka_unit_test(test_loss_decreases),
        cmocka_unit_test(test_predict_writes_meshes_that_read_back),
        cmocka_unit_test(test_eval_runs_on_the_test_split),
        cmocka_unit_test(test_bad_inputs),
    };
    return cmocka_run_group_tests_name("app_pipeline", tests, setup, teardown);
}
