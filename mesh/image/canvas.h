/* An RGB raster canvas for figures (previews, plots): filled rectangles, lines, text in a
 * built-in 5x7 bitmap font, and PNG output through libpng, written atomically.
 *
 * Pixel (x, y): x to the right, y down, (0, 0) the top-left corner; drawing clips to the
 * canvas. Colours are 8-bit RGB triples. Text covers printable ASCII (32-126); each glyph is
 * 5x7 pixels (descenders of g j p q y in the eighth row) in a 6x8 cell times `scale`, and
 * (x, y) is the cell's top-left corner. Other bytes draw as '?'. */
#ifndef HG_MESH_CANVAS_H
#define HG_MESH_CANVAS_H
#include <stdint.h>

typedef struct hg_canvas {
    int w, h;
    unsigned char *rgb;    /* w * h * 3, row-major from the top */
} hg_canvas;

/* A w x h canvas filled with bg (NULL: white); NULL with hg_error() on bad sizes or memory. */
hg_canvas *hg_canvas_new(int w, int h, const unsigned char bg[3]);
void hg_canvas_free(hg_canvas *c);

static inline unsigned char *hg_canvas_px(hg_canvas *c, int x, int y) { return c->rgb + 3 * ((int64_t)y * c->w + x); }
/* One pixel (clipped). */
void hg_canvas_set(hg_canvas *c, int x, int y, const unsigned char rgb[3]);
/* Filled rectangle of w x h pixels from (x, y). */
void hg_canvas_rect(hg_canvas *c, int x, int y, int w, int h, const unsigned char rgb[3]);
/* Outline of the same rectangle, one pixel wide. */
void hg_canvas_frame(hg_canvas *c, int x, int y, int w, int h, const unsigned char rgb[3]);
/* Straight line between real pixel positions, `width` pixels wide (1-8). */
void hg_canvas_line(hg_canvas *c, double x0, double y0, double x1, double y1, int width, const unsigned char rgb[3]);
/* Text at (x, y), scale 1-8 pixels per font pixel; '\n' starts a new line. Returns the
 * width in pixels of the longest line (what hg_canvas_text_width gives). */
int hg_canvas_text(hg_canvas *c, int x, int y, const char *s, int scale, const unsigned char rgb[3]);
/* Text turned 90 degrees counter-clockwise (reading upwards: a y-axis label); (x, y) is the
 * top-left corner of the turned text's box (width 8 scale, height its length). */
void hg_canvas_text_up(hg_canvas *c, int x, int y, const char *s, int scale, const unsigned char rgb[3]);
int hg_canvas_text_width(const char *s, int scale);
#define CANVAS_TEXT_HEIGHT(scale) (8 * (scale))

/* The canvas as an 8-bit RGB PNG at path (written to path.tmp, renamed). 0 or -1. */
int hg_canvas_write_png(const hg_canvas *c, const char *path);

#endif
