/* Line plots (plot.h). */
#include "mesh/image/plot.h"
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "tensor/error.h"

static const unsigned char ink[3] = {0, 0, 0}, grid[3] = {225, 225, 225}, white[3] = {255, 255, 255};

static bool shown(const hg_plot_axes *ax, double x, double y) {
    return isfinite(x) && isfinite(y) && (!ax->log_y || y > 0);
}

/* Ticks of [lo, hi]: about `want` values at k * step with step 1, 2 or 5 x 10^e. */
static int linear_ticks(double lo, double hi, int want, double *t, int cap) {
    double raw = (hi - lo) / want, e = pow(10, floor(log10(raw))), f = raw / e;
    double step = (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * e;
    int n = 0;
    for (double v = ceil(lo / step - 1e-9) * step; v <= hi + 1e-9 * step && n < cap; v += step)
        t[n++] = fabs(v) < 1e-12 * step ? 0 : v;
    return n;
}

/* Ticks of a log axis [lo, hi] (values): decades, or 1-2-5 within them when few decades. */
static int log_ticks(double lo, double hi, double *t, int cap) {
    int e0 = (int)floor(log10(lo)), e1 = (int)ceil(log10(hi)), n = 0;
    static const double m125[] = {1, 2, 5};
    int per = e1 - e0 <= 2 ? 3 : 1, every = (e1 - e0) / 8 + 1;
    for (int e = e0; e <= e1; e++) {
        if ((e - e0) % every) continue;
        for (int k = 0; k < per && n < cap; k++) {
            double v = m125[k] * pow(10, e);
            if (v >= lo * (1 - 1e-9) && v <= hi * (1 + 1e-9)) t[n++] = v;
        }
    }
    return n;
}

/* Short labels: 1200, 0.05, 1e-5 (not 1.2e+03 or 1e-05). */
static void tick_label(double v, char *buf, size_t cap) {
    if (fabs(v) < 1e-300) v = 0;
    snprintf(buf, cap, fabs(v) >= 1e-3 && fabs(v) < 1e7 ? "%.6g" : "%.3g", v);
    char *e = strchr(buf, 'e');
    if (e) { /* drop the exponent's '+' and leading zeros */
        char *d = e + 1, *q = d + (*d == '+' || *d == '-');
        while (*q == '0' && q[1]) q++;
        memmove(d + (*d == '-'), q, strlen(q) + 1);
    }
}

int hg_plot_draw(hg_canvas *c, int x0, int y0, int w, int h, const hg_plot_axes *ax, const hg_plot_series *s, int n_series) {
    int sc = ax->text_scale > 0 ? ax->text_scale : 1, ch = CANVAS_TEXT_HEIGHT(sc), cw = 6 * sc;
    /* data ranges */
    double xlo = DBL_MAX, xhi = -DBL_MAX, ylo = DBL_MAX, yhi = -DBL_MAX;
    for (int k = 0; k < n_series; k++)
        for (int64_t i = 0; i < s[k].n; i++) {
            double x = s[k].x[i], y = s[k].y[i];
            if (!shown(ax, x, y)) continue;
            xlo = fmin(xlo, x), xhi = fmax(xhi, x), ylo = fmin(ylo, y), yhi = fmax(yhi, y);
        }
    bool empty = xlo > xhi;
    if (empty) xlo = 0, xhi = 1, ylo = ax->log_y ? 1 : 0, yhi = ax->log_y ? 10 : 1;
    if (xhi - xlo < 1e-12 * fmax(1, fabs(xhi))) xlo -= 0.5, xhi += 0.5;
    if (ax->log_y) {
        if (yhi / ylo < 1.5) ylo /= 1.25, yhi *= 1.25;
        ylo = pow(10, log10(ylo) - 0.03 * log10(yhi / ylo)), yhi = pow(10, log10(yhi) + 0.03 * log10(yhi / ylo));
    } else {
        if (yhi - ylo < 1e-12 * fmax(1, fabs(yhi))) ylo -= 0.5, yhi += 0.5;
        double pad = 0.04 * (yhi - ylo);
        ylo -= pad, yhi += pad;
    }
    double yt[64], xt[64];
    int nyt = ax->log_y ? log_ticks(ylo, yhi, yt, 64) : linear_ticks(ylo, yhi, 5, yt, 64);
    if (ax->log_y && nyt < 3) /* within a decade or so: linear ticks on the log axis */
        nyt = linear_ticks(ylo, yhi, 4, yt, 64);
    bool x_integral = true; /* integral data (steps, epochs): no ticks between integers */
    for (int k = 0; k < n_series && x_integral; k++)
        for (int64_t i = 0; i < s[k].n && x_integral; i++)
            if (isfinite(s[k].x[i])) x_integral = s[k].x[i] == floor(s[k].x[i]);
    int nxt = linear_ticks(xlo, xhi, 6, xt, 64);
    if (x_integral && nxt > 1 && xt[1] - xt[0] < 1) {
        nxt = 0;
        for (double v = ceil(xlo); v <= xhi && nxt < 64; v++) xt[nxt++] = v;
    }
    /* layout: title on top, y label and tick labels left, tick labels and x label below */
    int label_w = 0;
    char buf[32];
    for (int i = 0; i < nyt; i++) {
        tick_label(yt[i], buf, sizeof buf);
        int lw = hg_canvas_text_width(buf, sc);
        if (lw > label_w) label_w = lw;
    }
    int left = x0 + (ax->ylabel ? ch + cw : 0) + label_w + cw;
    int top = y0 + (ax->title ? ch + ch / 2 : ch / 2);
    int right = x0 + w - 2 * cw;
    int bottom = y0 + h - ch - ch / 2 - (ax->xlabel ? ch + ch / 2 : 0);
    if (right - left < 40 || bottom - top < 40)
        return hg_fail("plot: a %d x %d region is too small for the axes and labels", w, h);
    double pw = right - left, ph = bottom - top;
#define PX(x) (left + ((x) - xlo) / (xhi - xlo) * pw)
#define PY(y) (ax->log_y ? bottom - (log10(y) - log10(ylo)) / (log10(yhi) - log10(ylo)) * ph \
                         : bottom - ((y) - ylo) / (yhi - ylo) * ph)
    hg_canvas_rect(c, left, top, right - left + 1, bottom - top + 1, white);
    for (int i = 0; i < nyt; i++) { /* grid, ticks, labels */
        int py = (int)lround(PY(yt[i]));
        hg_canvas_rect(c, left + 1, py, right - left - 1, 1, grid);
        hg_canvas_rect(c, left - sc * 3, py, sc * 3, sc, ink);
        tick_label(yt[i], buf, sizeof buf);
        hg_canvas_text(c, left - sc * 4 - hg_canvas_text_width(buf, sc), py - ch / 2 + sc, buf, sc, ink);
    }
    for (int i = 0; i < nxt; i++) {
        int px = (int)lround(PX(xt[i]));
        hg_canvas_rect(c, px, top + 1, 1, bottom - top - 1, grid);
        hg_canvas_rect(c, px, bottom, sc, sc * 3, ink);
        tick_label(xt[i], buf, sizeof buf);
        hg_canvas_text(c, px - hg_canvas_text_width(buf, sc) / 2, bottom + sc * 5, buf, sc, ink);
    }
    hg_canvas_frame(c, left, top, right - left + 1, bottom - top + 1, ink);
    if (ax->title) hg_canvas_text(c, (left + right - hg_canvas_text_width(ax->title, sc)) / 2, y0 + ch / 4, ax->title, sc, ink);
    if (ax->xlabel)
        hg_canvas_text(c, (left + right - hg_canvas_text_width(ax->xlabel, sc)) / 2, bottom + sc * 5 + ch + ch / 4, ax->xlabel, sc, ink);
    if (ax->ylabel)
        hg_canvas_text_up(c, x0 + cw / 2, (top + bottom) / 2 - (int)strlen(ax->ylabel) * cw / 2, ax->ylabel, sc, ink);
    if (empty) hg_canvas_text(c, (left + right - hg_canvas_text_width("no data", sc)) / 2, (top + bottom - ch) / 2, "no data", sc, ink);
    /* the series (inside the frame: the ranges hold every point shown) */
    for (int k = 0; k < n_series; k++) {
        int lw = s[k].width > 0 ? s[k].width : 1;
        double px_prev = NAN, py_prev = NAN;
        for (int64_t i = 0; i < s[k].n; i++) {
            double x = s[k].x[i], y = s[k].y[i];
            if (!shown(ax, x, y)) { px_prev = NAN; continue; }
            double px = PX(x), py = PY(y);
            if (isfinite(px_prev)) hg_canvas_line(c, px_prev, py_prev, px, py, lw, s[k].rgb);
            else if (!s[k].markers) hg_canvas_rect(c, (int)lround(px) - lw / 2, (int)lround(py) - lw / 2, lw, lw, s[k].rgb);
            if (s[k].markers) hg_canvas_rect(c, (int)lround(px) - 2 * sc, (int)lround(py) - 2 * sc, 4 * sc + 1, 4 * sc + 1, s[k].rgb);
            px_prev = px, py_prev = py;
        }
    }
    /* legend: top right inside the frame, the labelled series with a point shown */
    bool listed[64] = {0};
    int n_leg = 0, leg_w = 0;
    for (int k = 0; k < n_series && k < 64; k++)
        for (int64_t i = 0; i < s[k].n && s[k].label && !listed[k]; i++) listed[k] = shown(ax, s[k].x[i], s[k].y[i]);
    for (int k = 0; k < n_series && k < 64; k++)
        if (listed[k]) {
            n_leg++;
            int lw = hg_canvas_text_width(s[k].label, sc);
            if (lw > leg_w) leg_w = lw;
        }
    if (n_leg) {
        /* at the top, middle or bottom of the right or left side, where it covers the least
         * of the lines (points, and 8 samples along each segment) */
        int bw = leg_w + 5 * cw, bh = n_leg * (ch + sc * 2) + sc * 4, bx = right - bw - cw, by = top + ch / 2;
        int64_t fewest = -1;
        for (int place = 0; place < 6; place++) {
            int cx = place & 1 ? left + cw : right - bw - cw;
            int cy = place < 2 ? top + ch / 2 : place < 4 ? bottom - bh - ch / 2 : (top + bottom - bh) / 2;
            int64_t covered = 0;
            for (int k = 0; k < n_series; k++)
                for (int64_t i = 0; i < s[k].n; i++) {
                    if (!shown(ax, s[k].x[i], s[k].y[i])) continue;
                    double px = PX(s[k].x[i]), py = PY(s[k].y[i]), qx = px, qy = py;
                    if (i + 1 < s[k].n && shown(ax, s[k].x[i + 1], s[k].y[i + 1]))
                        qx = PX(s[k].x[i + 1]), qy = PY(s[k].y[i + 1]);
                    for (int t = 0; t < 8; t++) {
                        double x = px + (qx - px) * t / 8.0, y = py + (qy - py) * t / 8.0;
                        covered += x >= cx - 2 && x <= cx + bw + 2 && y >= cy - 2 && y <= cy + bh + 2;
                    }
                }
            if (fewest < 0 || covered < fewest) fewest = covered, bx = cx, by = cy;
        }
        hg_canvas_rect(c, bx, by, bw, bh, white);
        hg_canvas_frame(c, bx, by, bw, bh, ink);
        int row = 0;
        for (int k = 0; k < n_series && k < 64; k++) {
            if (!listed[k]) continue;
            int ly = by + sc * 3 + row++ * (ch + sc * 2);
            int lw = s[k].width > 0 ? s[k].width : 1;
            hg_canvas_rect(c, bx + cw, ly + ch / 2 - lw / 2 - sc, 3 * cw - sc, lw > sc ? lw : sc * 2, s[k].rgb);
            if (s[k].markers) hg_canvas_rect(c, bx + cw + 3 * cw / 2 - 2 * sc, ly + ch / 2 - 3 * sc, 4 * sc + 1, 4 * sc + 1, s[k].rgb);
            hg_canvas_text(c, bx + 4 * cw + sc, ly + sc, s[k].label, sc, ink);
        }
    }
#undef PX
#undef PY
    return 0;
}
