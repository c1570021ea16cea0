/* Training curves (curves.h). */
#include "apps/valve/curves.h"
#include <math.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "apps/valve/util.h"
#include "mesh/image/plot.h"
#include "tensor/error.h"

/* Columns of a CSV file picked by header name: cols[k] = values of column names[k], one per
 * row that has all of them as numbers. */
typedef struct table {
    int64_t n;
    double *col[5];
} table;

static void table_free(table *t) {
    for (int k = 0; k < 5; k++) free(t->col[k]);
}

static int read_columns(const char *path, const char *const *names, int n_names, table *t) {
    memset(t, 0, sizeof *t);
    char *text = valve_read_text(path);
    if (!text) return -1;
    int idx[5];
    int n_fields = 0;
    char *line = text, *end = strchr(line, '\n');
    if (end) *end = 0;
    for (int k = 0; k < n_names; k++) idx[k] = -1;
    for (char *tok = line, *next; tok; tok = next, n_fields++) { /* the header */
        next = strchr(tok, ',');
        if (next) *next++ = 0;
        for (int k = 0; k < n_names; k++)
            if (!strcmp(tok, names[k])) idx[k] = n_fields;
    }
    for (int k = 0; k < n_names; k++)
        if (idx[k] < 0) {
            free(text);
            return hg_fail("%s: no column '%s' in the header", path, names[k]);
        }
    int64_t cap = 1;
    for (char *q = end ? end + 1 : NULL; q && *q; q++) cap += *q == '\n';
    for (int k = 0; k < n_names; k++)
        if (!(t->col[k] = malloc((size_t)cap * sizeof(double)))) {
            free(text);
            table_free(t);
            return hg_fail("%s: out of memory", path);
        }
    for (char *row = end ? end + 1 : NULL; row && *row; row = end ? end + 1 : NULL) {
        end = strchr(row, '\n');
        if (!end) break; /* a row without its newline: being written, or cut */
        *end = 0;
        double v[5] = {0};
        int got = 0, f = 0;
        for (char *tok = row, *next; tok; tok = next, f++) {
            next = strchr(tok, ',');
            if (next) *next++ = 0;
            for (int k = 0; k < n_names; k++)
                if (f == idx[k]) {
                    char *e;
                    v[k] = strtod(tok, &e);
                    got += e != tok && !*e;
                }
        }
        if (got < n_names) continue;
        for (int k = 0; k < n_names; k++) t->col[k][t->n] = v[k];
        t->n++;
    }
    free(text);
    return 0;
}

/* Means of y over each run of equal group values: (x of the run's last row, mean). */
static int64_t group_means(const double *group, const double *x, const double *y, int64_t n, double *mx, double *my) {
    int64_t m = 0;
    for (int64_t i = 0; i < n;) {
        int64_t j = i;
        double sum = 0;
        for (; j < n && group[j] == group[i]; j++) sum += y[j];
        mx[m] = x[j - 1];
        my[m++] = sum / (double)(j - i);
        i = j;
    }
    return m;
}

static void lighter(const unsigned char in[3], unsigned char out[3]) {
    for (int q = 0; q < 3; q++) out[q] = (unsigned char)(in[q] + (255 - in[q]) * 0.65);
}

int valve_write_curves(const char *run_dir, const char *reg, const char *best_by) {
    const bool by_loss = best_by && !strcmp(best_by, "loss");
    char log_path[4200], val_path[4200], png_path[4200], reg_label[64];
    snprintf(log_path, sizeof log_path, "%s/log.csv", run_dir);
    snprintf(val_path, sizeof val_path, "%s/val.csv", run_dir);
    snprintf(png_path, sizeof png_path, "%s/curves.png", run_dir);
    snprintf(reg_label, sizeof reg_label, "%s (unweighted)", reg ? reg : "reg");
    static const char *const log_cols[] = {"step", "epoch", "loss", "chamfer", "reg"};
    const char *const val_cols[] = {"step", by_loss ? "val_loss" : "val_chamfer"};
    table lt, vt = {0};
    if (read_columns(log_path, log_cols, 5, &lt)) return -1;
    if (access(val_path, F_OK) == 0 && read_columns(val_path, val_cols, 2, &vt)) {
        table_free(&lt);
        return -1;
    }
    int rc = -1;
    int64_t n = lt.n;
    double *mx = malloc((size_t)(3 * n + 1) * sizeof *mx), *my = malloc((size_t)(3 * n + 1) * sizeof *my);
    hg_canvas *c = NULL;
    if (!mx || !my) { hg_fail("%s: out of memory", png_path); goto done; }
    /* epoch means of loss, chamfer, reg: three blocks of mx / my */
    int64_t ne = 0;
    for (int k = 0; k < 3; k++) ne = group_means(lt.col[1], lt.col[0], lt.col[2 + k], n, mx + k * n, my + k * n);
    static const unsigned char colour[4][3] = {{20, 20, 20}, {210, 40, 40}, {40, 90, 220}, {20, 150, 60}};
    unsigned char light[3][3];
    for (int k = 0; k < 3; k++) lighter(colour[k], light[k]);
    const char *label[3] = {"loss", "chamfer (mm^2)", reg_label};
    hg_plot_series left[6];
    for (int k = 0; k < 3; k++) {
        left[k] = (hg_plot_series){NULL, lt.col[0], lt.col[2 + k], n, {light[k][0], light[k][1], light[k][2]}, 1, false};
        left[3 + k] = (hg_plot_series){label[k], mx + k * n, my + k * n, ne, {colour[k][0], colour[k][1], colour[k][2]}, 3, ne < 30};
    }
    hg_plot_series right[2] = {
        {by_loss ? "validation loss" : "validation chamfer", vt.col[0], vt.col[1], vt.n,
         {colour[3][0], colour[3][1], colour[3][2]}, 3, true},
        {by_loss ? "training loss (epoch mean)" : "training chamfer (epoch mean)", mx + (by_loss ? 0 : n),
         my + (by_loss ? 0 : n), ne, {colour[by_loss ? 0 : 1][0], colour[by_loss ? 0 : 1][1], colour[by_loss ? 0 : 1][2]}, 2, false},
    };
    const int W = 1400, H = 560, sc = 2;
    if (!(c = hg_canvas_new(W, H, NULL))) goto done;
    hg_plot_axes la = {.title = "loss per step (light) and epoch mean (bold)", .xlabel = "step",
                    .ylabel = "loss terms (log scale)", .log_y = true, .text_scale = sc};
    hg_plot_axes ra = {.title = by_loss ? "validation loss (after each epoch)" : "validation chamfer (after each epoch)",
                    .xlabel = "step", .ylabel = by_loss ? "loss (log scale)" : "chamfer, mm^2 (log scale)",
                    .log_y = true, .text_scale = sc};
    if (hg_plot_draw(c, 0, 0, W / 2, H, &la, left, 6) || hg_plot_draw(c, W / 2, 0, W / 2, H, &ra, right, 2)) goto done;
    rc = hg_canvas_write_png(c, png_path);
done:
    hg_canvas_free(c);
    free(mx);
    free(my);
    table_free(&lt);
    table_free(&vt);
    return rc;
}
