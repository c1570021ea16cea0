#include "apps/valve/preview.h"
#include "apps/valve/dataset.h"
#include "mesh/image/canvas.h"
#include "mesh/image/render.h"
#include "tensor/error.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const unsigned char colours[VALVE_N_COMP][3] = {{255, 220, 0}, {230, 40, 40}, {40, 200, 60}, {60, 110, 255}};
static const unsigned char white[3] = {255, 255, 255}, black[3] = {0, 0, 0}, grey[3] = {70, 70, 70};

/* A scale bar of `mm` in the bottom-left corner of the panel at (x0, y0), px_per_mm along
 * its width; left out when it does not fit. */
static void scale_bar(hg_canvas *c, int x0, int y0, int pw, int ph, double px_per_mm, double mm, int ts) {
    int len = (int)lround(mm * px_per_mm), th = 2 * ts + 1, m = 4 * ts;
    char label[32];
    snprintf(label, sizeof label, "%g mm", mm);
    int tw = hg_canvas_text_width(label, ts);
    if (len < 8 || len + 2 * m > pw || ph < 4 * m + CANVAS_TEXT_HEIGHT(ts)) return;
    int bx = x0 + m, by = y0 + ph - m - th;
    hg_canvas_rect(c, bx - 1, by - 1, len + 2, th + 2, black); /* outlined: readable on any grey */
    hg_canvas_rect(c, bx, by, len, th, white);
    int lx = bx + (len - tw) / 2, ly = by - ts - CANVAS_TEXT_HEIGHT(ts);
    if (lx < x0 + 1) lx = x0 + 1;
    for (int dy = -1; dy <= 1; dy++)
        for (int dx = -1; dx <= 1; dx++) hg_canvas_text(c, lx + dx, ly + dy, label, ts, black);
    hg_canvas_text(c, lx, ly, label, ts, white);
}

int valve_write_preview(const char *path, const hg_volume *v, const hg_mesh *m, int scale) {
    if (scale < 1 || scale > 16) return hg_fail("preview: scale %d (1 to 16)", scale);
    int64_t dims[3] = {v->nx, v->ny, v->nz};
    /* panel p fixes axis `fixed[p]` at the middle; columns run along u[p], rows along w[p] */
    const int fixed[3] = {2, 1, 0}, u_ax[3] = {0, 0, 1}, w_ax[3] = {1, 2, 2};
    static const char *plane[3] = {"axial", "coronal", "sagittal"}, axis[3] = {'i', 'j', 'k'};
    const int ts = scale >= 3 ? 2 : 1, gap = 2 * ts, ch = CANVAS_TEXT_HEIGHT(ts);
    int pw[3], ph[3], W = 2 * gap, H = 0;
    for (int p = 0; p < 3; p++) {
        pw[p] = (int)dims[u_ax[p]] * scale;
        ph[p] = (int)dims[w_ax[p]] * scale;
        W += pw[p];
        if (ph[p] > H) H = ph[p];
    }
    /* the legend's rows: swatch + name per component, wrapped to the width */
    int item_w[VALVE_N_COMP], rows = 1;
    for (int k = 0, x = ts * 4; k < VALVE_N_COMP; k++) {
        item_w[k] = ch + ts + hg_canvas_text_width(valve_components[k], ts) + 2 * ch;
        if (x + item_w[k] > W && x > ts * 4) rows++, x = ts * 4;
        x += item_w[k];
    }
    const int top = ch + CANVAS_TEXT_HEIGHT(1) + 3 * ts, bottom = rows * (ch + 2 * ts) + 4 * ts; /* names; legend */
    if ((int64_t)W * (H + top + bottom) > 64 << 20) return hg_fail("preview: %dx%d pixels is too large", W, H);
    hg_canvas *cv = hg_canvas_new(W, H + top + bottom, black);
    hg_hex_locator *loc[VALVE_N_COMP] = {0};
    int rc = -1;
    if (!cv) goto done;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const hg_mesh_set *s = hg_mesh_find_elset(m, valve_components[k]);
        if (s && !(loc[k] = hg_hex_locator_new(m, s))) goto done;
    }
    int x0 = 0;
    for (int p = 0; p < 3; p++) {
        #pragma omp parallel for schedule(dynamic, 4)
        for (int y = 0; y < ph[p]; y++)
            for (int x = 0; x < pw[p]; x++) {
                double ijk[3], xyz[3];
                ijk[fixed[p]] = (double)(dims[fixed[p]] - 1) / 2.0;
                ijk[u_ax[p]] = (x + 0.5) / scale - 0.5;
                ijk[w_ax[p]] = (double)dims[w_ax[p]] - 1 - ((y + 0.5) / scale - 0.5); /* up is +axis */
                double g = hg_volume_sample_voxel(v, ijk, 0.0);
                double c[3] = {g, g, g};
                hg_volume_voxel_to_world(v, ijk, xyz);
                for (int k = 0; k < VALVE_N_COMP; k++)
                    if (loc[k] && hg_hex_locator_find(loc[k], xyz, NULL) >= 0) {
                        for (int q = 0; q < 3; q++) c[q] = 0.35 * g + 0.65 * colours[k][q] / 255.0;
                        break;
                    }
                unsigned char *px = hg_canvas_px(cv, x0 + x, top + y);
                for (int q = 0; q < 3; q++) px[q] = (unsigned char)(255.0 * (c[q] < 0 ? 0 : c[q] > 1 ? 1 : c[q]) + 0.5);
            }
        /* the plane's name and how it lies; a 10 mm bar along its columns */
        char where[64];
        snprintf(where, sizeof where, "%c-%c plane, %c=%g", axis[u_ax[p]], axis[w_ax[p]], axis[fixed[p]],
                 (double)(dims[fixed[p]] - 1) / 2.0);
        int ns = hg_canvas_text_width(plane[p], ts) <= pw[p] - 4 ? ts : 1; /* small panels: small names */
        hg_canvas_text(cv, x0 + (pw[p] - hg_canvas_text_width(plane[p], ns)) / 2, ts, plane[p], ns, white);
        if (hg_canvas_text_width(where, 1) <= pw[p]) /* (left out of very small panels) */
            hg_canvas_text(cv, x0 + (pw[p] - hg_canvas_text_width(where, 1)) / 2, ch + 2 * ts, where, 1, white);
        const double *a = &v->affine[0][u_ax[p]];
        double mm_per_voxel = sqrt(a[0] * a[0] + a[4] * a[4] + a[8] * a[8]); /* column u of the affine */
        if (mm_per_voxel > 0) scale_bar(cv, x0, top, pw[p], ph[p], scale / mm_per_voxel, 10, ts);
        x0 += pw[p];
        if (p < 2) hg_canvas_rect(cv, x0, 0, gap, H + top + bottom, grey);
        x0 += gap;
    }
    /* legend: one swatch per component */
    int lx = ts * 4, ly = top + H + 3 * ts;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        if (lx + item_w[k] > W && lx > ts * 4) lx = ts * 4, ly += ch + 2 * ts;
        hg_canvas_rect(cv, lx, ly, ch - ts, ch - ts, colours[k]);
        hg_canvas_text(cv, lx + ch + ts, ly, valve_components[k], ts, white);
        lx += item_w[k];
    }
    rc = hg_canvas_write_png(cv, path);
done:
    for (int k = 0; k < VALVE_N_COMP; k++) hg_hex_locator_free(loc[k]);
    hg_canvas_free(cv);
    return rc;
}
