/* The valve app's figures: the training curves (apps/valve/curves.h) from log.csv / val.csv,
 * and the prediction preview (apps/valve/preview.h): plane names, legend, 10 mm scale bar.
 * Pixels are read back from the PNG files. With HG_PLOT_KEEP=DIR the figures are left in DIR. */
#include "testutil.h"
#include "test_sys.h"
#include <png.h>
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/curves.h"
#include "apps/valve/dataset.h"
#include "apps/valve/preview.h"
#include "mesh/extrude.h"
#include "mesh/io.h"

static char root[256];

typedef struct image { int w, h; unsigned char *rgb; } image;

static image read_png(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) fail_msg("%s: not written", path);
    png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(png);
    png_init_io(png, f);
    png_read_png(png, info, PNG_TRANSFORM_IDENTITY, NULL);
    image im = {(int)png_get_image_width(png, info), (int)png_get_image_height(png, info), NULL};
    assert_int_equal(png_get_color_type(png, info), PNG_COLOR_TYPE_RGB);
    im.rgb = malloc((size_t)3 * im.w * im.h);
    png_bytepp rows = png_get_rows(png, info);
    for (int y = 0; y < im.h; y++) memcpy(im.rgb + (size_t)3 * im.w * y, rows[y], (size_t)3 * im.w);
    png_destroy_read_struct(&png, &info, NULL);
    fclose(f);
    return im;
}

/* Pixels of colour rgb in the box [x0, x1) x [y0, y1). */
static int count(const image *im, int x0, int y0, int x1, int y1, const unsigned char rgb[3]) {
    int n = 0;
    for (int y = y0; y < y1 && y < im->h; y++)
        for (int x = x0; x < x1 && x < im->w; x++) n += !memcmp(im->rgb + 3 * ((size_t)y * im->w + x), rgb, 3);
    return n;
}

static void keep(const char *path, const char *name) {
    const char *dir = getenv("HG_PLOT_KEEP");
    if (!dir) return;
    test_sh_ok("cp '%s' '%s/%s'", path, dir, name);
}

static void write_file(const char *path, const char *text) {
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fputs(text, f);
    fclose(f);
}

static void test_curves(void **state) {
    char run[300], log[400], val[400], png[400];
    snprintf(run, sizeof run, "%s/run", root);
    snprintf(log, sizeof log, "%s/log.csv", run);
    snprintf(val, sizeof val, "%s/val.csv", run);
    snprintf(png, sizeof png, "%s/curves.png", run);
    assert_int_equal(mkdir(run, 0755), 0);
    /* 3 epochs of 4 steps; the last row cut (no newline): skipped */
    FILE *f = fopen(log, "w");
    fprintf(f, "step,epoch,case,loss,chamfer,reg,chamfer_wall,chamfer_leaflet1,chamfer_leaflet2,chamfer_leaflet3,alpha_closed,seconds\n");
    for (int s = 1; s <= 12; s++)
        fprintf(f, "%d,%d,case_%04d,%g,%g,%g,1,1,1,1,1,0.5\n", s, (s - 1) / 4 + 1, s, 20.0 / s + 0.01 * s, 20.0 / s, 0.002 * s);
    fprintf(f, "13,4,case_0013,1e9,1e9,1e");
    fclose(f);
    OK_INT(valve_write_curves(run, "warap", NULL)); /* no val.csv yet: an empty right panel */
    image a = read_png(png);
    assert_int_equal(a.w, 1400);
    assert_int_equal(a.h, 560);
    static const unsigned char loss_rgb[3] = {20, 20, 20}, cham_rgb[3] = {210, 40, 40}, reg_rgb[3] = {40, 90, 220},
                               val_rgb[3] = {20, 150, 60};
    assert_true(count(&a, 100, 40, 700, 500, cham_rgb) > 100);
    assert_true(count(&a, 100, 40, 700, 500, reg_rgb) > 100);
    assert_true(count(&a, 100, 40, 700, 500, loss_rgb) > 50);
    assert_int_equal(count(&a, 700, 0, 1400, 560, val_rgb), 0);
    write_file(val, "step,epoch,val_chamfer,best\n4,1,9.5,1\n8,2,7.25,1\n12,3,8,0\n");
    OK_INT(valve_write_curves(run, "warap", NULL));
    image b = read_png(png);
    assert_true(count(&b, 780, 40, 1400, 500, val_rgb) > 100); /* the validation curve, right */
    assert_int_equal(count(&b, 0, 40, 700, 500, val_rgb), 0);
    /* a wide range (1e-3 .. 20) goes on a log axis: the reg curve, a line in log(step) ...
     * the pixel rows of the 1000x-spanning reg term use most of the panel's height */
    int lo = a.h, hi = -1;
    for (int y = 0; y < a.h; y++)
        if (count(&b, 100, y, 700, y + 1, reg_rgb)) { if (y < lo) lo = y; hi = y; }
    assert_true(hi - lo > 60);
    keep(png, "curves.png");
    free(a.rgb);
    free(b.rgb);
    /* a log.csv without the loss columns, or none: one message naming the file */
    write_file(log, "step,epoch\n1,1\n");
    hg_clear_error();
    assert_int_equal(valve_write_curves(run, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "log.csv"));
    assert_non_null(strstr(hg_error(), "loss"));
    remove(log);
    assert_int_equal(valve_write_curves(run, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "log.csv"));
    char tmp[500];
    snprintf(tmp, sizeof tmp, "%s.tmp", png);
    assert_int_equal(access(tmp, F_OK), -1);
}

/* A 24 x 20 x 16 volume of 2 mm voxels (an anisotropic 0.5 mm one in z), a box mesh with a
 * "wall" and a "leaflet1" set: names above the panels, the component swatches below, and a
 * scale bar of 10 mm = 5 voxels = 5 scale pixels in each panel. */
static void test_preview(void **state) {
    hg_volume *v = OK_PTR(hg_volume_new(24, 20, 16));
    for (int64_t i = 0; i < 24 * 20 * 16; i++) v->data[i] = 0.3f;
    v->affine[0][0] = v->affine[1][1] = 2.0, v->affine[2][2] = 0.5;
    hg_mesh *m = OK_PTR(hg_mesh_new(8, HG_MESH_HEX8, 1));
    const double box[8][3] = {{10, 10, 2}, {30, 10, 2}, {30, 30, 2}, {10, 30, 2},
                              {10, 10, 6}, {30, 10, 6}, {30, 30, 6}, {10, 30, 6}};
    memcpy(m->nodes, box, sizeof box);
    for (int k = 0; k < 8; k++) m->elems[k] = k;
    int64_t e0 = 0;
    OK_INT(hg_mesh_add_elset(m, "wall", &e0, 1));
    char path[400];
    snprintf(path, sizeof path, "%s/preview.png", root);
    const int scale = 4;
    OK_INT(valve_write_preview(path, v, m, scale));
    image im = read_png(path);
    keep(path, "preview.png");
    int pw[3] = {24 * scale, 24 * scale, 20 * scale}, ph = 20 * scale > 16 * scale ? 20 * scale : 16 * scale;
    assert_int_equal(im.w, pw[0] + pw[1] + pw[2] + 2 * 4);
    static const unsigned char white[3] = {255, 255, 255}, yellow[3] = {255, 220, 0}, red[3] = {230, 40, 40};
    int top = 16 + 8 + 6;
    assert_true(im.h > ph + top);
    /* plane names: white text above each panel */
    for (int p = 0, x0 = 0; p < 3; x0 += pw[p++] + 4) assert_true(count(&im, x0, 0, x0 + pw[p], 16, white) > 20);
    /* the legend: the swatches of the four components below the panels */
    assert_true(count(&im, 0, top + ph, im.w, im.h, yellow) > 100);
    assert_true(count(&im, 0, top + ph, im.w, im.h, red) > 100);
    /* scale bars: the longest white run in each panel's lower quarter is 10 mm */
    double mm_per_px[3] = {2.0 / scale, 2.0 / scale, 2.0 / scale}; /* i, i, j columns: 2 mm voxels */
    for (int p = 0, x0 = 0; p < 3; x0 += pw[p++] + 4) {
        int best = 0;
        int h = (p == 0 ? 20 : 16) * scale; /* panels are top-aligned, each its own height */
        for (int y = top + h / 2; y < top + h; y++) {
            int run = 0;
            for (int x = x0; x < x0 + pw[p]; x++) {
                run = !memcmp(im.rgb + 3 * ((size_t)y * im.w + x), white, 3) ? run + 1 : 0;
                if (run > best) best = run;
            }
        }
        if (abs(best - (int)lround(10 / mm_per_px[p])) > 0)
            fail_msg("panel %d: scale bar %d px, %ld expected", p, best, lround(10 / mm_per_px[p]));
    }
    free(im.rgb);
    hg_mesh_free(m);
    hg_volume_free(v);
}

static int setup(void **state) {
    snprintf(root, sizeof root, "/tmp/hg_test_figures_%d", (int)getpid());
    return mkdir(root, 0755);
}

static int teardown(void **state) { return test_rm_rf(root); }

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_curves), cmocka_unit_test(test_preview)};
    return cmocka_run_group_tests(tests, setup, teardown);
}
