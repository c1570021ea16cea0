/* CalculiX results (mesh/fea/fea.h): the .sta status file, stresses and displacements from
 * the .dat file, and a .vtu of the results for viewing. */
#include "mesh/fea/fea.h"
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "mesh/io.h"
#include "tensor/error.h"

int hg_fea_read_sta(const char *path, hg_fea_sta *out) {
    if (!path || !out) return hg_fail("sta: NULL argument");
    memset(out, 0, sizeof *out);
    FILE *f = fopen(path, "r");
    if (!f) return hg_fail("%s: cannot read: %s", path, strerror(errno));
    char line[512];
    /* rows: STEP INC ATT ITRS TOT-TIME STEP-TIME INC-TIME, one per converged increment; an
       attempt that failed and was cut back is listed with "U" after its ATT number */
    while (fgets(line, sizeof line, f)) {
        long step, inc, att, itrs;
        double tot, st, dt;
        char u[2];
        if (sscanf(line, " %ld %ld %ld%1[U] %ld %lf %lf %lf", &step, &inc, &att, u, &itrs, &tot, &st, &dt) == 8) {
            out->n_cutbacks++;
        } else if (sscanf(line, " %ld %ld %ld %ld %lf %lf %lf", &step, &inc, &att, &itrs, &tot, &st, &dt) == 7 &&
                   step >= 1 && step <= 1000000 && att >= 1 && att <= 1000000 && itrs >= 0 && itrs <= 1000000) {
            out->n_increments++;
            if (att > out->n_attempts_max) out->n_attempts_max = (int)att;
            out->n_iterations += (int)itrs;
            if (step != out->last_step) out->n_increments_last = 0;
            out->last_step = (int)step;
            out->n_increments_last++;
            out->step_time = st;
            out->total_time = tot;
        }
    }
    fclose(f);
    return 0;
}

bool hg_fea_sta_cut_back(const char *path, int step, int increment) {
    FILE *f = path ? fopen(path, "r") : NULL;
    if (!f) return false;
    char line[512], u[2];
    long st, inc, att, itrs;
    bool found = false;
    while (!found && fgets(line, sizeof line, f))
        found = sscanf(line, " %ld %ld %ld%1[U] %ld", &st, &inc, &att, u, &itrs) == 5 && st == step && inc == increment;
    fclose(f);
    return found;
}

/* " ... and time  0.1000000E+01" -> the time, or NAN. */
static double block_time(const char *line) {
    const char *t = strstr(line, "and time");
    if (!t) return NAN;
    char *end;
    double v = strtod(t + 8, &end);
    return end == t + 8 ? NAN : v;
}

/* A .dat file is a sequence of blocks, each a header line ("stresses (elem, integ.pnt.,
 * sxx,...) for set E and time  0.1E+01") and rows of numbers; blank lines are ignored. */
typedef enum { DAT_OTHER, DAT_HEADER, DAT_ROW, DAT_HEADER_WITHOUT_TIME } dat_line;

/* One line for a reader of the blocks headed by `word`: their header (its time in *t), a row
 * of one (its text, blanks skipped, in *row), or any other line (another block's header ends
 * ours). *in_block carries the state from line to line. */
static dat_line dat_scan(const char *line, const char *word, bool *in_block, double *t, const char **row) {
    const char *p = line;
    while (*p == ' ' || *p == '\t') p++;
    if (!strncmp(p, word, strlen(word))) {
        *t = block_time(p);
        *in_block = isfinite(*t);
        return *in_block ? DAT_HEADER : DAT_HEADER_WITHOUT_TIME;
    }
    if (*p == '\n' || *p == '\r' || *p == '\0') return DAT_OTHER;
    if (isalpha((unsigned char)*p)) *in_block = false;
    if (!*in_block) return DAT_OTHER;
    *row = p;
    return DAT_ROW;
}

/* file id -> 0-based element / node index (ids NULL: id - 1), via a dense table. */
typedef struct id_map {
    int64_t lo, hi;
    int64_t *index;   /* (hi - lo + 1), -1 absent */
} id_map;

static int id_map_build(id_map *mp, const int64_t *ids, int64_t n) {
    mp->index = NULL;
    mp->lo = 1;
    mp->hi = n;
    if (ids && n) {
        mp->lo = mp->hi = ids[0];
        for (int64_t i = 1; i < n; i++) {
            if (ids[i] < mp->lo) mp->lo = ids[i];
            if (ids[i] > mp->hi) mp->hi = ids[i];
        }
    }
    int64_t span = mp->hi - mp->lo + 1;
    if (span < 1) span = 1;
    if (span > 64 * (n + 1024)) return hg_fail("FEA results: file ids too sparse (%lld..%lld)",
                                               (long long)mp->lo, (long long)mp->hi);
    mp->index = malloc((size_t)span * sizeof *mp->index);
    if (!mp->index) return hg_fail("FEA results: out of memory");
    for (int64_t i = 0; i < span; i++) mp->index[i] = -1;
    for (int64_t i = 0; i < n; i++) mp->index[(ids ? ids[i] : i + 1) - mp->lo] = i;
    return 0;
}
static int64_t id_map_get(const id_map *mp, long long id) {
    if (id < mp->lo || id > mp->hi) return -1;
    return mp->index[id - mp->lo];
}

int hg_fea_read_dat_stress(const char *path, const hg_mesh *m, double *max_principal, double *von_mises,
                           double *mean_stress, double *time, int64_t *n_points) {
    if (!path || !m || !max_principal) return hg_fail("dat: NULL argument");
    FILE *f = fopen(path, "r");
    if (!f) return hg_fail("%s: cannot read: %s", path, strerror(errno));
    id_map map;
    if (id_map_build(&map, m->elem_ids, m->n_elems)) {
        fclose(f);
        return -1;
    }
    int64_t ne = m->n_elems;
    /* per element: the time of the block its values come from, and integration points seen */
    double *when = malloc((size_t)(ne ? ne : 1) * sizeof *when);
    int *count = malloc((size_t)(ne ? ne : 1) * sizeof *count);
    if (!when || !count) {
        free(when);
        free(count);
        free(map.index);
        fclose(f);
        return hg_fail("%s: out of memory", path);
    }
    for (int64_t e = 0; e < ne; e++) {
        when[e] = -INFINITY;
        count[e] = 0;
        max_principal[e] = NAN;
        if (von_mises) von_mises[e] = NAN;
        if (mean_stress) for (int k = 0; k < 6; k++) mean_stress[6 * e + k] = NAN;
    }
    char line[1024];
    long lineno = 0;
    bool in_block = false;
    int n_blocks = 0;
    double t = NAN, t_last = -INFINITY;
    int64_t points_last = 0;
    int rc = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        const char *p;
        dat_line kind = dat_scan(line, "stresses", &in_block, &t, &p);
        if (kind == DAT_HEADER_WITHOUT_TIME) { rc = hg_fail("%s:%ld: stress block without a time", path, lineno); break; }
        if (kind == DAT_HEADER) {
            if (t > t_last) { t_last = t; points_last = 0; }
            n_blocks++;
        }
        if (kind != DAT_ROW) continue;
        long long id;
        int ip;
        double s[6];
        if (sscanf(p, "%lld %d %lf %lf %lf %lf %lf %lf", &id, &ip, &s[0], &s[1], &s[2], &s[3], &s[4], &s[5]) != 8) {
            rc = hg_fail("%s:%ld: expected 'element ip sxx syy szz sxy sxz syz'", path, lineno);
            break;
        }
        int64_t e = id_map_get(&map, id);
        if (e < 0) { rc = hg_fail("%s:%ld: element %lld is not in the mesh", path, lineno, id); break; }
        if (t > when[e]) {   /* a later time: forget the earlier values */
            when[e] = t;
            count[e] = 0;
        } else if (t < when[e]) {
            continue;
        }
        double s1 = hg_fea_max_principal(s);
        double vm = hg_fea_von_mises(s);
        if (count[e] == 0) {
            max_principal[e] = s1;
            if (von_mises) von_mises[e] = vm;
            if (mean_stress) for (int k = 0; k < 6; k++) mean_stress[6 * e + k] = 0;
        } else {
            if (s1 > max_principal[e]) max_principal[e] = s1;
            if (von_mises && vm > von_mises[e]) von_mises[e] = vm;
        }
        if (mean_stress) {   /* running mean over the integration points */
            for (int k = 0; k < 6; k++)
                mean_stress[6 * e + k] += (s[k] - mean_stress[6 * e + k]) / (count[e] + 1);
        }
        count[e]++;
        if (t == t_last) points_last++;
    }
    fclose(f);
    free(when);
    free(count);
    free(map.index);
    if (rc) return -1;
    if (n_blocks == 0) return hg_fail("%s: no stress block (*EL PRINT S) in the file", path);
    if (time) *time = t_last;
    if (n_points) *n_points = points_last;
    return 0;
}

int hg_fea_read_dat_displacements(const char *path, const hg_mesh *m, double *u, double *time) {
    if (!path || !m || !u) return hg_fail("dat: NULL argument");
    FILE *f = fopen(path, "r");
    if (!f) return hg_fail("%s: cannot read: %s", path, strerror(errno));
    id_map map;
    if (id_map_build(&map, m->node_ids, m->n_nodes)) {
        fclose(f);
        return -1;
    }
    memset(u, 0, (size_t)m->n_nodes * 3 * sizeof *u);
    char line[1024];
    long lineno = 0;
    bool in_block = false;
    int n_blocks = 0, rc = 0;
    double t = NAN, t_last = -INFINITY;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        const char *p;
        dat_line kind = dat_scan(line, "displacements", &in_block, &t, &p);
        if (kind == DAT_HEADER_WITHOUT_TIME) { rc = hg_fail("%s:%ld: displacement block without a time", path, lineno); break; }
        if (kind == DAT_HEADER) {
            t_last = t;   /* blocks come in time order: the last one wins */
            n_blocks++;
        }
        if (kind != DAT_ROW) continue;
        long long id;
        double d[3];
        if (sscanf(p, "%lld %lf %lf %lf", &id, &d[0], &d[1], &d[2]) != 4) {
            rc = hg_fail("%s:%ld: expected 'node ux uy uz'", path, lineno);
            break;
        }
        int64_t v = id_map_get(&map, id);
        if (v < 0) { rc = hg_fail("%s:%ld: node %lld is not in the mesh", path, lineno, id); break; }
        for (int k = 0; k < 3; k++) u[3 * v + k] = d[k];
    }
    fclose(f);
    free(map.index);
    if (rc) return -1;
    if (n_blocks == 0) return hg_fail("%s: no displacement block (*NODE PRINT U) in the file", path);
    if (time) *time = t_last;
    return 0;
}

int hg_fea_write_result_vtu(const hg_mesh *m, const char *path, int n_cell, const char *const *names,
                            const double *const *cell_values, const double *displacement) {
    if (!m || !path || n_cell < 0 || n_cell > 16 || (n_cell && (!names || !cell_values)))
        return hg_fail("FEA vtu: bad arguments");
    hg_mesh_array cell[16], point[1];
    for (int a = 0; a < n_cell; a++) cell[a] = (hg_mesh_array){names[a], 1, cell_values[a]};
    point[0] = (hg_mesh_array){"displacement", 3, displacement};
    hg_mesh_vtk_opts o = {.binary = true, .n_cell = n_cell, .cell = cell,
                       .n_point = displacement ? 1 : 0, .point = point, .elset_labels = true};
    return hg_mesh_write_vtu(m, path, &o);
}
