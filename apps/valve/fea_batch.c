#include "apps/valve/fea_batch.h"
#include "apps/valve/cli.h"
#include "mesh/image/canvas.h"
#include "mesh/fea/fea.h"
#include "mesh/io.h"
#include "mesh/topology.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include <fcntl.h>
#include <libgen.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

/* ---- one case in a child process ---------------------------------------------------------- */

typedef struct fea_case {
    const char *path;
    char name[256], dir[4400];
    valve_fea_outcome o;
    bool have_stress; /* stresses read back for the figure */
    hg_mesh *m;       /* read back for the figure (converged cases) */
    double *s1;       /* kPa per element */
    pid_t pid;
    bool exited_ok;   /* the child's exit status was 0 */
} fea_case;

static void outcome_path(const fea_case *c, const char *job, char *buf, size_t n) {
    snprintf(buf, n, "%s/%s_outcome.txt", c->dir, job);
}

static int write_outcome(const fea_case *c, const char *job) {
    char path[4600];
    outcome_path(c, job, path, sizeof path);
    hg_afile f;
    if (!hg_afile_open(&f, path, "w")) return -1;
    char msg[sizeof c->o.message];
    snprintf(msg, sizeof msg, "%s", c->o.message);
    for (char *p = msg; *p; p++) if (*p == '\n') *p = ' ';   /* one line */
    const valve_fea_stress *w = &c->o.wall, *l = &c->o.leaflets;
    fprintf(f.f, "ran %d\nconverged %d\nincrements %d\ncutbacks %d\nload_fraction %.6f\nseconds %.3f\n"
                 "wall %lld %.17g %.17g %.17g\nleaflets %lld %.17g %.17g %.17g\nreused %d\nretried %d\n"
                 "prestep_hold %.17g\nmessage %s\n",
            c->o.ran, c->o.converged, c->o.n_increments, c->o.n_cutbacks, c->o.load_fraction, c->o.seconds,
            (long long)w->count, w->max, w->p99, w->mean, (long long)l->count, l->max, l->p99, l->mean, c->o.reused,
            c->o.retried, c->o.prestep_hold, msg);
    return hg_afile_commit(&f);
}

static int read_outcome(fea_case *c, const char *job) {
    char path[4600], line[1400];
    outcome_path(c, job, path, sizeof path);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    int ran = 0, conv = 0, reused = 0, retried = 0;
    while (fgets(line, sizeof line, f)) {
        if (sscanf(line, "ran %d", &ran) == 1) c->o.ran = ran;
        else if (sscanf(line, "converged %d", &conv) == 1) c->o.converged = conv;
        else if (sscanf(line, "reused %d", &reused) == 1) c->o.reused = reused;
        else if (sscanf(line, "retried %d", &retried) == 1) c->o.retried = retried;
        else if (sscanf(line, "prestep_hold %lf", &c->o.prestep_hold) == 1) {}
        else if (sscanf(line, "increments %d", &c->o.n_increments) == 1) {}
        else if (sscanf(line, "cutbacks %d", &c->o.n_cutbacks) == 1) {}
        else if (sscanf(line, "load_fraction %lf", &c->o.load_fraction) == 1) {}
        else if (sscanf(line, "seconds %lf", &c->o.seconds) == 1) {}
        else if (!strncmp(line, "wall ", 5) || !strncmp(line, "leaflets ", 9)) {
            valve_fea_stress *s = line[0] == 'w' ? &c->o.wall : &c->o.leaflets;
            long long cnt;
            if (sscanf(strchr(line, ' ') + 1, "%lld %lf %lf %lf", &cnt, &s->max, &s->p99, &s->mean) == 4) s->count = cnt;
        }
        else if (!strncmp(line, "message ", 8)) {
            snprintf(c->o.message, sizeof c->o.message, "%.1000s", line + 8);
            c->o.message[strcspn(c->o.message, "\n")] = 0;
        }
    }
    fclose(f);
    return 0;
}

static bool same_file(const char *a, const char *b) {
    FILE *fa = fopen(a, "rb"), *fb = fopen(b, "rb");
    bool same = fa && fb;
    char ba[1 << 16], bb[1 << 16];
    while (same) {
        size_t na = fread(ba, 1, sizeof ba, fa), nb = fread(bb, 1, sizeof bb, fb);
        same = na == nb && !memcmp(ba, bb, na);
        if (na < sizeof ba) break;
    }
    if (fa) fclose(fa);
    if (fb) fclose(fb);
    return same;
}

/* --resume: did an earlier run in c->dir converge on the very deck m gives now? Then c->o is
 * its outcome. The deck is the analysis's whole input, so it is what is compared; the check
 * deck is written beside the old one and removed. An earlier run that was retried with the
 * pre-step held (valve_fea_analyse) holds when both its decks are the ones m gives now. */
static bool earlier_run_holds(fea_case *c, const char *job, hg_mesh *m, const valve_fea_params *fp) {
    char deck[4600], first[4600], check[4700], dat[4600];
    snprintf(deck, sizeof deck, "%s/%s.inp", c->dir, job);
    snprintf(first, sizeof first, "%s/%s_first.inp", c->dir, job);
    snprintf(check, sizeof check, "%s/%s.resume-check.inp", c->dir, job);
    snprintf(dat, sizeof dat, "%s/%s.dat", c->dir, job);
    if (read_outcome(c, job) || !c->o.ran || !c->o.converged || access(dat, R_OK) || access(deck, R_OK)) return false;
    if (c->o.retried && !valve_fea_may_retry(fp)) return false;
    valve_fea_params held = *fp;
    if (c->o.retried) held.prestep.hold = fp->retry_hold;
    bool same = valve_fea_deck(m, &held, check) == 0 && same_file(deck, check);
    if (same && c->o.retried) same = valve_fea_deck(m, fp, check) == 0 && same_file(first, check);
    unlink(check);
    return same;
}

/* The child: output to DIR/fea.log, ccx on one thread, the analysis, the outcome file. */
static void run_child(fea_case *c, const char *job, const valve_fea_params *fp, double time_limit, bool no_run,
                      bool resume) {
    setenv("OMP_NUM_THREADS", "1", 1);
    hg_mesh *m = hg_mesh_read(c->path);
    if (m && resume && earlier_run_holds(c, job, m, fp)) {
        c->o.reused = true;
        hg_mesh_free(m);
        char log[4500];
        snprintf(log, sizeof log, "%s/fea.log", c->dir);
        FILE *f = fopen(log, "a");
        if (f) { fprintf(f, "--resume: %s: the same deck converged in this earlier run; kept\n", c->path); fclose(f); }
        _exit(write_outcome(c, job) ? CLI_FAIL : CLI_OK);
    }
    if (resume) {   /* a fresh start: the check may have added surfaces to m, and filled c->o */
        hg_mesh_free(m);
        m = hg_mesh_read(c->path);
        memset(&c->o, 0, sizeof c->o);
    }
    /* an earlier run's outcome goes first: if this one is killed before it writes its own, the
     * parent must not report the old one as this run's */
    char old_outcome[4600];
    outcome_path(c, job, old_outcome, sizeof old_outcome);
    unlink(old_outcome);
    char log[4500];
    snprintf(log, sizeof log, "%s/fea.log", c->dir);
    int fd = open(log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) { dup2(fd, 1); dup2(fd, 2); close(fd); }
    int rc = CLI_FAIL;
    if (!m) {
        snprintf(c->o.message, sizeof c->o.message, "%s", hg_error());
        fprintf(stderr, "valve fea: %s\n", hg_error());
    } else {
        rc = valve_fea_analyse(m, c->path, c->dir, job, fp, time_limit, no_run, &c->o);
    }
    hg_mesh_free(m);
    fflush(stdout);
    if (write_outcome(c, job)) rc = CLI_FAIL;
    _exit(rc);
}

/* The stresses of a converged case read back from its JOB.dat, for the figure (after every
 * child has ended: the parent runs no OpenMP region while it still forks). */
static int collect_stress(fea_case *c, const char *job) {
    char dat[4600];
    snprintf(dat, sizeof dat, "%s/%s.dat", c->dir, job);
    c->m = hg_mesh_read(c->path);
    if (!c->m) return -1;
    c->s1 = malloc(sizeof(double) * (size_t)c->m->n_elems);
    if (!c->s1) return hg_fail("out of memory");
    double t;
    int64_t n_ip;
    if (hg_fea_read_dat_stress(dat, c->m, c->s1, NULL, NULL, &t, &n_ip)) return -1;
    for (int64_t e = 0; e < c->m->n_elems; e++) c->s1[e] *= 1000.0;   /* MPa -> kPa */
    c->have_stress = true;
    return 0;
}

/* ---- the figure ------------------------------------------------------------------------- */

/* Drawing: mesh/image/canvas.h (its 5x7 font and atomic PNG writer, shared with the previews and
 * the training curves). */
static void text(hg_canvas *cv, int x, int y, const char *s, const unsigned char colour[3]) {
    hg_canvas_text(cv, x, y, s, 1, colour);
}

/* blue (0) -> cyan -> green -> yellow -> red (1), clipped */
static void colour_map(double t, unsigned char out[3]) {
    static const double stops[5][3] = {{0.15, 0.25, 0.85}, {0.1, 0.75, 0.9}, {0.2, 0.8, 0.3}, {0.95, 0.85, 0.15}, {0.85, 0.1, 0.1}};
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    double x = t * 4;
    int k = x >= 4 ? 3 : (int)x;
    double f = x - k;
    for (int i = 0; i < 3; i++) out[i] = (unsigned char)(255 * ((1 - f) * stops[k][i] + f * stops[k + 1][i]) + 0.5);
}

typedef struct view {
    int u, v;          /* world axes along the panel's x (right) and y (up) */
    int depth_axis;    /* world axis towards the viewer ... */
    double depth_sign; /* ... with this sign */
} view;
static const view VIEW_TOP = {0, 1, 2, 1.0};    /* from the aorta (+z), x right, y up */
static const view VIEW_SIDE = {0, 2, 1, -1.0};  /* from -y, x right, z up */

/* The boundary faces of the element sets `sets` drawn into the panel at (x0, y0) of size pw x
 * ph: orthographic, z-buffered, coloured by s1 / vmax, shaded by the face's tilt. */
static int draw_panel(hg_canvas *cv, int x0, int y0, int pw, int ph, const hg_mesh *m, const double *s1, const char *const *sets,
                      int n_sets, const view *vw, const double centre[2], double px_per_mm, double vmax) {
    float *z = malloc(sizeof(float) * (size_t)pw * ph);
    if (!z) return hg_fail("out of memory");
    for (int i = 0; i < pw * ph; i++) z[i] = -INFINITY;
    for (int k = 0; k < n_sets; k++) {
        const hg_mesh_set *es = hg_mesh_find_elset(m, sets[k]);
        hg_mesh_surface surf = {0};
        if (!es || hg_mesh_boundary_surface(m, es, &surf)) { free(z); return hg_fail("figure: element set %s", sets[k]); }
        for (int64_t f = 0; f < surf.n; f++) {
            int64_t q[4];
            if (hg_mesh_face_nodes(m, surf.elem[f], surf.face[f], q) != 4) continue;
            double P[4][3], S[4][3];   /* world, screen (x px, y px, depth) */
            for (int a = 0; a < 4; a++) {
                memcpy(P[a], m->nodes + 3 * q[a], sizeof P[a]);
                S[a][0] = pw / 2.0 + (P[a][vw->u] - centre[0]) * px_per_mm;
                S[a][1] = ph / 2.0 - (P[a][vw->v] - centre[1]) * px_per_mm;
                S[a][2] = vw->depth_sign * P[a][vw->depth_axis];
            }
            double d1[3], d2[3], n[3];
            for (int i = 0; i < 3; i++) { d1[i] = P[2][i] - P[0][i]; d2[i] = P[3][i] - P[1][i]; }
            n[0] = d1[1] * d2[2] - d1[2] * d2[1], n[1] = d1[2] * d2[0] - d1[0] * d2[2], n[2] = d1[0] * d2[1] - d1[1] * d2[0];
            double len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            double shade = len > 0 ? 0.35 + 0.65 * fabs(n[vw->depth_axis]) / len : 0.35;
            unsigned char c[3];
            double v = s1 ? s1[surf.elem[f]] : 0;
            colour_map(isnan(v) ? 0 : v / vmax, c);
            for (int i = 0; i < 3; i++) c[i] = (unsigned char)(c[i] * shade);
            for (int t = 0; t < 2; t++) {   /* triangles (0,1,2), (0,2,3) */
                const double *A = S[0], *B = S[1 + t], *C = S[2 + t];
                double area = (B[0] - A[0]) * (C[1] - A[1]) - (B[1] - A[1]) * (C[0] - A[0]);
                if (fabs(area) < 1e-12) continue;
                int xa = (int)floor(fmin(A[0], fmin(B[0], C[0]))), xb = (int)ceil(fmax(A[0], fmax(B[0], C[0])));
                int ya = (int)floor(fmin(A[1], fmin(B[1], C[1]))), yb = (int)ceil(fmax(A[1], fmax(B[1], C[1])));
                if (xa < 0) xa = 0;
                if (ya < 0) ya = 0;
                if (xb > pw - 1) xb = pw - 1;
                if (yb > ph - 1) yb = ph - 1;
                for (int y = ya; y <= yb; y++)
                    for (int x = xa; x <= xb; x++) {
                        double px = x + 0.5, py = y + 0.5;
                        double wa = ((B[0] - px) * (C[1] - py) - (B[1] - py) * (C[0] - px)) / area;
                        double wb = ((C[0] - px) * (A[1] - py) - (C[1] - py) * (A[0] - px)) / area;
                        double wc = 1 - wa - wb;
                        if (wa < 0 || wb < 0 || wc < 0) continue;
                        float d = (float)(wa * A[2] + wb * B[2] + wc * C[2]);
                        if (d <= z[y * pw + x]) continue;
                        z[y * pw + x] = d;
                        hg_canvas_set(cv, x0 + x, y0 + y, c);
                    }
            }
        }
        hg_mesh_surface_clear(&surf);
    }
    free(z);
    return 0;
}

/* The extent (mm) a view needs: the largest bounding box of all meshes along its axes. */
static double view_extent(fea_case *cs, int n, const view *vw) {
    double ext = 1;
    for (int i = 0; i < n; i++) {
        if (!cs[i].m) continue;
        double lo[3], hi[3];
        if (hg_mesh_bbox(cs[i].m, lo, hi)) continue;
        ext = fmax(ext, fmax(hi[vw->u] - lo[vw->u], hi[vw->v] - lo[vw->v]));
    }
    return ext;
}

static int write_figure(const char *path, fea_case *cs, int n) {
    enum { PANEL = 200, GAP = 10, TITLE = 26, HEADER = 40, BAR_W = 90, PER_ROW = 5 };
    int n_draw = 0;
    double vmax = 100;
    for (int i = 0; i < n; i++)
        if (cs[i].have_stress) { n_draw++; vmax = fmax(vmax, fmax(cs[i].o.leaflets.p99, cs[i].o.wall.p99)); }
    vmax = 100 * ceil(vmax / 100);
    int cols = n_draw < PER_ROW ? (n_draw ? n_draw : 1) : PER_ROW, rows = n_draw ? (n_draw + PER_ROW - 1) / PER_ROW : 1;
    hg_canvas *cv = hg_canvas_new(GAP + cols * (PANEL + GAP) + BAR_W, HEADER + rows * (TITLE + 2 * PANEL + 2 * GAP), NULL);
    if (!cv) return -1;
    const unsigned char black[3] = {0, 0, 0}, grey[3] = {235, 235, 235};
    text(cv, GAP, 8, "maximum principal stress (kPa) at the full closure load", black);
    text(cv, GAP, 22, "per case: leaflets seen from the aorta (top), wall from the side (bottom)", black);
    double ext_top = view_extent(cs, n, &VIEW_TOP), ext_side = view_extent(cs, n, &VIEW_SIDE);
    double ppm = (PANEL - 10) / fmax(ext_top, ext_side);   /* one scale for every panel */
    const char *leaflet_sets[3] = {"leaflet1", "leaflet2", "leaflet3"}, *wall_set[1] = {"wall"};
    int k = 0;
    for (int i = 0; i < n; i++) {
        if (!cs[i].have_stress) continue;
        int x0 = GAP + (k % PER_ROW) * (PANEL + GAP), y0 = HEADER + (k / PER_ROW) * (TITLE + 2 * PANEL + 2 * GAP);
        k++;
        char label[128];
        snprintf(label, sizeof label, "%.33s", cs[i].name);
        text(cv, x0, y0 + 2, label, black);
        snprintf(label, sizeof label, "p99 l %.0f w %.0f", cs[i].o.leaflets.p99, cs[i].o.wall.p99);
        text(cv, x0, y0 + 12, label, black);
        for (int p = 0; p < 2; p++) {
            int py = y0 + TITLE + p * (PANEL + GAP);
            hg_canvas_rect(cv, x0, py, PANEL, PANEL, grey);
            const view *vw = p ? &VIEW_SIDE : &VIEW_TOP;
            double lo[3], hi[3], centre[2];
            hg_mesh_bbox(cs[i].m, lo, hi);
            centre[0] = (lo[vw->u] + hi[vw->u]) / 2;
            centre[1] = (lo[vw->v] + hi[vw->v]) / 2;
            if (draw_panel(cv, x0, py, PANEL, PANEL, cs[i].m, cs[i].s1, p ? wall_set : leaflet_sets, p ? 1 : 3, vw,
                           centre, ppm, vmax)) {
                hg_canvas_free(cv);
                return -1;
            }
        }
    }
    /* colour bar with ticks at 0, vmax / 2, vmax */
    int bx = cv->w - BAR_W + 10, by = HEADER + TITLE, bh = 2 * PANEL;
    for (int y = 0; y < bh; y++) {
        unsigned char c[3];
        colour_map(1 - (double)y / (bh - 1), c);
        hg_canvas_rect(cv, bx, by + y, 18, 1, c);
    }
    for (int t = 0; t <= 2; t++) {
        char tick[32];
        snprintf(tick, sizeof tick, "%.0f%s", vmax * t / 2, t == 2 ? "+" : "");
        text(cv, bx + 22, by + bh - 1 - t * (bh - 1) / 2 - 3, tick, black);
    }
    text(cv, bx + 22, by + bh + 8, "kPa", black);
    int rc = hg_canvas_write_png(cv, path);
    hg_canvas_free(cv);
    return rc;
}

/* ---- the summary ------------------------------------------------------------------------ */

static int write_summary(const char *out, fea_case *cs, int n) {
    char path[4200];
    snprintf(path, sizeof path, "%s/summary.csv", out);
    hg_afile f;
    if (!hg_afile_open(&f, path, "w")) return -1;
    fprintf(f.f, "case,converged,increments,cutbacks,load_fraction,seconds,wall_max_kPa,wall_p99_kPa,wall_mean_kPa,"
                 "leaflet_max_kPa,leaflet_p99_kPa,leaflet_mean_kPa,prestep_hold_s,message\n");
    for (int i = 0; i < n; i++) {
        const fea_case *c = &cs[i];
        char msg[sizeof c->o.message];
        snprintf(msg, sizeof msg, "%s", c->o.message);
        for (char *p = msg; *p; p++) if (*p == '"') *p = '\'';
        if (c->o.converged)
            fprintf(f.f, "%s,%d,%d,%d,%.4f,%.1f,%.1f,%.1f,%.1f,%.1f,%.1f,%.1f,%g,\"%s\"\n", c->name, c->o.converged,
                    c->o.n_increments, c->o.n_cutbacks, c->o.load_fraction, c->o.seconds, c->o.wall.max, c->o.wall.p99,
                    c->o.wall.mean, c->o.leaflets.max, c->o.leaflets.p99, c->o.leaflets.mean, c->o.prestep_hold, msg);
        else
            fprintf(f.f, "%s,%d,%d,%d,%.4f,%.1f,,,,,,,%g,\"%s\"\n", c->name, c->o.converged, c->o.n_increments,
                    c->o.n_cutbacks, c->o.load_fraction, c->o.seconds, c->o.prestep_hold, msg);
    }
    if (hg_afile_commit(&f)) return -1;
    snprintf(path, sizeof path, "%s/summary.md", out);
    if (!hg_afile_open(&f, path, "w")) return -1;
    int conv = 0;
    for (int i = 0; i < n; i++) conv += cs[i].o.converged;
    fprintf(f.f, "Valve closure (valve fea): %d of %d cases converged to the full load. Maximum principal stress "
                 "(kPa; per element the largest over its integration points; leaflets: all three together).\n\n"
                 "| case | converged | increments (cut-backs) | load | time (s) | wall max | wall p99 | wall mean | "
                 "leaflet max | leaflet p99 | leaflet mean |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
            conv, n);
    for (int i = 0; i < n; i++) {
        const fea_case *c = &cs[i];
        fprintf(f.f, "| %s | %s%s | %d (%d) | %.3f | %.0f |", c->name, c->o.converged ? "yes" : "**no**",
                c->o.retried ? " (rerun held)" : "",
                c->o.n_increments, c->o.n_cutbacks, c->o.load_fraction, c->o.seconds);
        if (c->o.converged)
            fprintf(f.f, " %.0f | %.0f | %.0f | %.0f | %.0f | %.0f |\n", c->o.wall.max, c->o.wall.p99, c->o.wall.mean,
                    c->o.leaflets.max, c->o.leaflets.p99, c->o.leaflets.mean);
        else
            fprintf(f.f, " - | - | - | - | - | - |\n");
    }
    for (int i = 0; i < n; i++)
        if (cs[i].o.retried) {
            fprintf(f.f, "\n(rerun held): the static step's first increment after the damped pre-step was cut back, so "
                         "the analysis ran again with the full load held %g s before it; the first run's files are "
                         "NAME/*_first.*.\n", cs[i].o.prestep_hold);
            break;
        }
    for (int i = 0; i < n; i++)
        if (!cs[i].o.converged) fprintf(f.f, "\n%s: %s\n", cs[i].name, cs[i].o.message[0] ? cs[i].o.message : "failed");
    return hg_afile_commit(&f);
}

int valve_fea_batch(const char *const *paths, int n, const char *out, const char *job, const valve_fea_params *fp,
                    double time_limit, int jobs, bool no_run, bool resume) {
    const char *NAME = "fea";
    if (n < 1) return cli_usage(NAME, "no mesh given");
    if (jobs < 1) jobs = 1;
    fea_case *cs = calloc((size_t)n, sizeof *cs);
    if (!cs) return cli_fail(NAME, "out of memory");
    int rc = CLI_FAIL;
    for (int i = 0; i < n; i++) {   /* names: file name without extension, all different */
        cs[i].path = paths[i];
        char buf[4096];
        snprintf(buf, sizeof buf, "%s", paths[i]);
        char *b = basename(buf), *dot = strrchr(b, '.');
        if (dot && dot != b) *dot = 0;
        snprintf(cs[i].name, sizeof cs[i].name, "%s", b);
        for (int j = 0; j < i; j++)
            if (!strcmp(cs[j].name, cs[i].name)) {
                rc = cli_usage(NAME, "%s and %s would both write %s/%s", paths[j], paths[i], out, cs[i].name);
                goto done;
            }
        snprintf(cs[i].dir, sizeof cs[i].dir, "%s/%s", out, cs[i].name);
        if (access(paths[i], R_OK)) { rc = cli_fail(NAME, "%s: cannot read: %s", paths[i], strerror(errno)); goto done; }
    }
    if (!no_run && !hg_fea_find_ccx()) { rc = cli_fail(NAME, "ccx (CalculiX) not found on PATH (install calculix-ccx, or set CCX)"); goto done; }
    if (no_run) printf("valve fea: %d meshes: the decks only (--no-run) -> %s\n", n, out);
    else printf("valve fea: %d meshes, %d at a time (ccx on one thread each) -> %s\n", n, jobs, out);
    fflush(stdout);
    int next = 0, running = 0, finished = 0;
    while (finished < n) {
        while (running < jobs && next < n) {
            fea_case *c = &cs[next++];
            if (hg_mkdirs(c->dir)) {
                snprintf(c->o.message, sizeof c->o.message, "%.900s: cannot create: %s", c->dir, strerror(errno));
                c->pid = -1;
                finished++;
                continue;
            }
            fflush(stdout);
            fflush(stderr);
            c->pid = fork();
            if (c->pid == 0) run_child(c, job, fp, time_limit, no_run, resume);
            if (c->pid < 0) {
                snprintf(c->o.message, sizeof c->o.message, "fork failed: %s", strerror(errno));
                finished++;
                continue;
            }
            /* a kill of this process ends the analyses too (each child then ends its ccx) */
            hg_signal_child_add(c->pid, SIGTERM);
            running++;
        }
        if (!running) continue;
        int st;
        pid_t pid = wait(&st);
        if (pid < 0) break;
        for (int i = 0; i < n; i++) {
            fea_case *c = &cs[i];
            if (c->pid != pid) continue;
            hg_signal_child_remove(pid);
            running--;
            finished++;
            c->pid = 0;
            c->exited_ok = WIFEXITED(st) && WEXITSTATUS(st) == 0;
            if (no_run) {
                if (c->exited_ok) printf("%s: deck written: %s/%s.inp\n", c->name, c->dir, job);
                else printf("%s: no deck: see %s/fea.log\n", c->name, c->dir);
                fflush(stdout);
                continue;
            }
            if (read_outcome(c, job))
                snprintf(c->o.message, sizeof c->o.message, "the analysis ended without an outcome (%s %d; see %.900s/fea.log)",
                         WIFSIGNALED(st) ? "signal" : "exit status", WIFSIGNALED(st) ? WTERMSIG(st) : WEXITSTATUS(st),
                         c->dir);
            if (c->o.converged)
                printf("%s: converged%s%s, %d increments (%d cut-backs), %.0f s; max principal stress (kPa) wall max %.0f "
                       "p99 %.0f mean %.0f, leaflets max %.0f p99 %.0f mean %.0f\n",
                       c->name, c->o.retried ? " (rerun with the pre-step held: its hand-over had failed)" : "",
                       c->o.reused ? " (an earlier run of the same deck, kept: --resume)" : "",
                       c->o.n_increments, c->o.n_cutbacks, c->o.seconds, c->o.wall.max, c->o.wall.p99,
                       c->o.wall.mean, c->o.leaflets.max, c->o.leaflets.p99, c->o.leaflets.mean);
            else
                printf("%s: not converged: %s\n", c->name, c->o.message[0] ? c->o.message : "see fea.log");
            fflush(stdout);
        }
    }
    if (no_run) { /* decks only: no summary, no figure; 0 when every deck was written */
        int ok = 0;
        for (int i = 0; i < n; i++) ok += cs[i].exited_ok;
        rc = ok == n ? CLI_OK : CLI_FAIL;
        if (rc) fprintf(stderr, "valve fea: %d of %d decks not written (DIR/NAME/fea.log says why)\n", n - ok, n);
        goto done;
    }
    for (int i = 0; i < n; i++)
        if (cs[i].o.converged && collect_stress(&cs[i], job)) {
            rc = cli_fail(NAME, "%s: reading the stresses for the figure: %s", cs[i].name, hg_error());
            goto done;
        }
    char png[4200];
    snprintf(png, sizeof png, "%s/stress.png", out);
    if (write_summary(out, cs, n) || write_figure(png, cs, n)) { rc = cli_fail(NAME, "%s", hg_error()); goto done; }
    int conv = 0;
    for (int i = 0; i < n; i++) conv += cs[i].o.converged;
    printf("valve fea: %d of %d converged to the full load; wrote %s/summary.csv, %s/summary.md, %s\n", conv, n, out, out,
           png);
    rc = conv == n ? CLI_OK : CLI_FAIL;
    if (rc) fprintf(stderr, "valve fea: %d of %d cases did not converge (%s/summary.md says why)\n", n - conv, n, out);
done:
    for (int i = 0; i < n; i++) { hg_mesh_free(cs[i].m); free(cs[i].s1); }
    free(cs);
    return rc;
}
