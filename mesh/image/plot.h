/* Line plots drawn into a region of a canvas (canvas.h): a frame, ticks with labels at
 * "nice" values (1, 2, 5 x 10^k; decades on a logarithmic y axis; whole numbers only on an x
 * axis of whole numbers), axis labels, a title, a legend at the side (top, middle or bottom,
 * right or left) where it covers the least of the lines, and each series as a line (optionally with markers).
 *
 *   canvas *c = hg_canvas_new(900, 450, NULL);
 *   hg_plot_series s[] = {{"loss", steps, loss, n, {200, 40, 40}, 2, false}};
 *   hg_plot_axes ax = {.title = "training", .xlabel = "step", .ylabel = "loss", .log_y = true};
 *   hg_plot_draw(c, 0, 0, 900, 450, &ax, s, 1);
 *   hg_canvas_write_png(c, "curves.png");
 */
#ifndef HG_MESH_PLOT_H
#define HG_MESH_PLOT_H
#include <stdbool.h>
#include <stdint.h>
#include "canvas.h"

typedef struct hg_plot_series {
    const char *label;        /* legend entry (NULL: not in the legend; nor is a series with
                                 no point shown; the first 64 series have entries) */
    const double *x, *y;      /* n points, in order of x */
    int64_t n;
    unsigned char rgb[3];
    int width;                /* line width in pixels (0: 1) */
    bool markers;             /* a small square at every point */
} hg_plot_series;

typedef struct hg_plot_axes {
    const char *title, *xlabel, *ylabel;  /* NULL: none */
    bool log_y;               /* logarithmic y axis (points with y <= 0 are left out) */
    int text_scale;           /* font scale (0: 1, i.e. 5x7-pixel glyphs) */
} hg_plot_axes;

/* Draw the series into the w x h pixel region of c at (x0, y0). The axes span all the
 * points shown; a point with a non-finite coordinate (or y <= 0 on a log axis) is left out
 * and breaks its line there. With no point at all the frame says "no data". 0, or -1
 * (hg_error) when the region is too small for the axes. */
int hg_plot_draw(hg_canvas *c, int x0, int y0, int w, int h, const hg_plot_axes *ax, const hg_plot_series *s, int n_series);

#endif
