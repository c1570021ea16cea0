/* The canvas (mesh/canvas.h: 5x7 font, lines, PNG output) and line plots (mesh/plot.h).
 * With HG_PLOT_KEEP=DIR the figures are also left in DIR, to look at. */
#include "testutil.h"
#include "test_mesh_util.h"
#include <png.h>
#include "mesh/image/canvas.h"
#include "mesh/image/plot.h"

static const unsigned char black[3] = {0, 0, 0}, red[3] = {220, 30, 30}, blue[3] = {30, 60, 220};

static bool is(const hg_canvas *c, int x, int y, const unsigned char rgb[3]) {
    return !memcmp(hg_canvas_px((hg_canvas *)c, x, y), rgb, 3);
}

static void keep(const hg_canvas *c, const char *name) {
    const char *dir = getenv("HG_PLOT_KEEP");
    char p[512];
    if (!dir) return;
    snprintf(p, sizeof p, "%s/%s", dir, name);
    OK_INT(hg_canvas_write_png(c, p));
}

/* 'I' is {0x00, 0x41, 0x7F, 0x41, 0x00}: a bar in column 2, serifs in columns 1 and 3. */
static void test_font_glyphs(void **state) {
    hg_canvas *c = OK_PTR(hg_canvas_new(40, 20, NULL));
    assert_int_equal(hg_canvas_text(c, 1, 2, "I", 1, black), 6);
    for (int col = 0; col < 6; col++)
        for (int row = 0; row < 8; row++) {
            bool on = col == 2 ? row < 7 : (col == 1 || col == 3) && (row == 0 || row == 6);
            if (is(c, 1 + col, 2 + row, black) != on) fail_msg("'I' pixel (%d, %d) is %s", col, row, on ? "off" : "on");
        }
    /* every printable character has a glyph, distinct from its neighbours' (a shifted table) */
    for (int ch = 33; ch < 126; ch++) {
        hg_canvas *a = OK_PTR(hg_canvas_new(6, 8, NULL)), *b = OK_PTR(hg_canvas_new(6, 8, NULL));
        char s1[2] = {(char)ch, 0}, s2[2] = {(char)(ch + 1), 0};
        hg_canvas_text(a, 0, 0, s1, 1, black);
        hg_canvas_text(b, 0, 0, s2, 1, black);
        int on = 0;
        for (int i = 0; i < 6 * 8; i++) on += a->rgb[3 * i] == 0;
        if (on == 0) fail_msg("'%c' draws nothing", ch);
        if (!memcmp(a->rgb, b->rgb, 3 * 6 * 8)) fail_msg("'%c' and '%c' look the same", ch, ch + 1);
        hg_canvas_free(a);
        hg_canvas_free(b);
    }
    /* scale 2, new lines, widths; text turned upwards: 'I' bar becomes a row */
    assert_int_equal(hg_canvas_text_width("ab\nlonger", 2), 6 * 6 * 2);
    hg_canvas *u = OK_PTR(hg_canvas_new(20, 20, NULL));
    hg_canvas_text_up(u, 0, 0, "I", 1, black);
    for (int x = 0; x < 7; x++) assert_true(is(u, x, 6 - 2 - 1, black)); /* column 2 -> row 3 */
    assert_false(is(u, 3, 6 - 0 - 1, black));
    keep(c, "font_I.png");
    hg_canvas_free(u);
    hg_canvas_free(c);
}

static void test_canvas_png(void **state) {
    hg_canvas *c = OK_PTR(hg_canvas_new(31, 17, NULL));
    hg_canvas_line(c, 0, 0, 30, 16, 1, red);
    hg_canvas_rect(c, 29, 0, 10, 10, blue); /* clipped */
    hg_canvas_set(c, -1, 3, blue);       /* ignored */
    assert_true(is(c, 0, 0, red) && is(c, 30, 16, red) && is(c, 15, 8, red));
    const char *p = tmp_path("canvas.png");
    OK_INT(hg_canvas_write_png(c, p));
    FILE *f = fopen(p, "rb");
    assert_non_null(f);
    png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(png);
    png_init_io(png, f);
    png_read_png(png, info, PNG_TRANSFORM_IDENTITY, NULL);
    assert_int_equal(png_get_image_width(png, info), 31);
    assert_int_equal(png_get_image_height(png, info), 17);
    png_bytepp rows = png_get_rows(png, info);
    for (int y = 0; y < 17; y++) assert_memory_equal(rows[y], c->rgb + 3 * 31 * y, 3 * 31);
    png_destroy_read_struct(&png, &info, NULL);
    fclose(f);
    remove(p);
    assert_int_equal(hg_canvas_write_png(c, "/nonexistent/dir/x.png"), -1);
    assert_error_has("/nonexistent/dir/x.png", NULL);
    assert_null(hg_canvas_new(0, 5, NULL));
    hg_canvas_free(c);
}

/* Row of the series colour in column x of the plot (mean of its pixels), -1 when absent. */
static double series_row(const hg_canvas *c, int x, const unsigned char rgb[3]) {
    double sum = 0;
    int n = 0;
    for (int y = 0; y < c->h; y++)
        if (is(c, x, y, rgb)) sum += y, n++;
    return n ? sum / n : -1;
}

/* Largest distance of the series' pixel rows from the straight line through its ends. */
static double straightness(const hg_canvas *c, const unsigned char rgb[3]) {
    int xa = -1, xb = -1;
    for (int x = 0; x < c->w; x++)
        if (series_row(c, x, rgb) >= 0) { if (xa < 0) xa = x; xb = x; }
    assert_true(xb - xa > 100);
    xa += 3, xb -= 3; /* away from the line's caps */
    double ya = series_row(c, xa, rgb), yb = series_row(c, xb, rgb), worst = 0;
    for (int x = xa; x <= xb; x++) {
        double y = series_row(c, x, rgb);
        if (y < 0) continue;
        worst = fmax(worst, fabs(y - (ya + (yb - ya) * (x - xa) / (double)(xb - xa))));
    }
    return worst;
}

/* An exponential is straight on a log axis and bent on a linear one; a line the reverse. */
static void test_plot_axes(void **state) {
    double x[200], ex[200], lin[200];
    for (int i = 0; i < 200; i++) x[i] = 10 * i, ex[i] = 0.01 * pow(10, 3.0 * i / 199), lin[i] = 3 + 0.5 * i;
    x[77] = NAN; /* breaks both lines, not the axes */
    for (int log = 0; log < 2; log++) {
        hg_canvas *c = OK_PTR(hg_canvas_new(700, 400, NULL));
        hg_plot_series s[] = {{NULL, x, ex, 200, {220, 30, 30}, 1, false}}; /* no legend swatch */
        hg_plot_series t[] = {{NULL, x, lin, 200, {30, 60, 220}, 1, false}};
        hg_plot_axes ax = {.title = "test", .xlabel = "step", .ylabel = "value", .log_y = log, .text_scale = 1};
        OK_INT(hg_plot_draw(c, 0, 0, 700, 400, &ax, s, 1));
        double bend_exp = straightness(c, red);
        hg_canvas *d = OK_PTR(hg_canvas_new(700, 400, NULL));
        OK_INT(hg_plot_draw(d, 0, 0, 700, 400, &ax, t, 1));
        double bend_line = straightness(d, blue);
        keep(c, log ? "plot_exp_log.png" : "plot_exp_lin.png");
        print_message("  %s axis: exponential %.2f px, line %.2f px off straight\n", log ? "log" : "linear", bend_exp, bend_line);
        if (log) assert_true(bend_exp < 1.5 && bend_line > 20);
        else assert_true(bend_line < 1.5 && bend_exp > 20);
        hg_canvas_free(c);
        hg_canvas_free(d);
    }
    /* a legend: the series' swatch in the top-right corner, beside its label */
    hg_canvas *g = OK_PTR(hg_canvas_new(400, 300, NULL));
    hg_plot_series sl[] = {{"exp", x, ex, 200, {220, 30, 30}, 2, false}, {"line", x, lin, 200, {30, 60, 220}, 2, true}};
    OK_INT(hg_plot_draw(g, 0, 0, 400, 300, &(hg_plot_axes){.title = "legend", .log_y = true}, sl, 2));
    keep(g, "plot_legend.png");
    /* the top right holds the blue curve's end: the legend goes to the empty top left */
    int swatch[2] = {0, 0};
    for (int y = 0; y < 60; y++)
        for (int xx = 30; xx < 130; xx++) swatch[0] += is(g, xx, y, red), swatch[1] += is(g, xx, y, blue);
    assert_true(swatch[0] > 10 && swatch[1] > 10);
    hg_canvas_free(g);
    /* no points: axes and "no data"; a region too small: refused */
    hg_canvas *c = OK_PTR(hg_canvas_new(300, 200, NULL));
    hg_plot_axes ax = {.log_y = true};
    double neg[1] = {-1};
    hg_plot_series s[] = {{"none", x, neg, 1, {220, 30, 30}, 1, false}};
    OK_INT(hg_plot_draw(c, 0, 0, 300, 200, &ax, s, 1));
    for (int i = 0; i < 300 * 200; i++) assert_false(!memcmp(c->rgb + 3 * i, red, 3) && i > 300 * 40);
    hg_clear_error();
    assert_int_equal(hg_plot_draw(c, 0, 0, 50, 30, &ax, s, 1), -1);
    assert_error_has("too small", NULL);
    hg_canvas_free(c);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_font_glyphs),
        cmocka_unit_test(test_canvas_png),
        cmocka_unit_test(test_plot_axes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
