/* CalculiX decks, runs and results (mesh/fea.h). */
#include "mesh/fea.h"
#include "tensor/atomic_file.h"
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include "mesh/io.h"
#include "mesh/quality.h"
#include "tensor/error.h"

/* CalculiX stops with "*ERROR in splitline" beyond 16 entries on a data line. */
enum { FEA_PER_LINE = 16 };

fea_step fea_step_default(void) {
    return (fea_step){.nlgeom = true, .max_increments = 100, .initial = 0.1, .period = 1.0,
                      .min_inc = 1e-5, .max_inc = 0.25};
}

/* ---- deck ----------------------------------------------------------------------------- */

static bool has_elset(const mesh *m, const char *name) {
    if (!name) return false;
    for (int s = 0; s < m->n_elsets; s++)
        if (!strcasecmp(m->elsets[s].name, name)) return true;
    return false;
}
static bool has_nset(const mesh *m, const char *name) {
    if (!name) return false;
    for (int s = 0; s < m->n_nsets; s++)
        if (!strcasecmp(m->nsets[s].name, name)) return true;
    return false;
}
static const mesh_surface *find_surface_ci(const mesh *m, const char *name) {
    if (!name) return NULL;
    for (int s = 0; s < m->n_surfaces; s++)
        if (!strcasecmp(m->surfaces[s].name, name)) return &m->surfaces[s];
    return NULL;
}

static int check_model(const mesh *m, const fea_model *md) {
    if (!m || !md) return hg_fail("FEA deck: NULL mesh or model");
    if (m->type != MESH_HEX8)
        return hg_fail("FEA deck: hexahedral meshes only (got %s)", mesh_elem_type_name(m->type));
    if (m->n_elems == 0) return hg_fail("FEA deck: the mesh has no elements");
    const char *en = md->elem_name ? md->elem_name : "C3D8I";
    if (strcasecmp(en, "C3D8") && strcasecmp(en, "C3D8I") && strcasecmp(en, "C3D8R"))
        return hg_fail("FEA deck: element type '%s' is not a linear hexahedron (C3D8, C3D8I, C3D8R)", en);
    if (md->n_materials < 1 || !md->materials) return hg_fail("FEA deck: no material");
    for (int i = 0; i < md->n_materials; i++) {
        const fea_material *a = &md->materials[i];
        if (!a->name || !a->name[0]) return hg_fail("FEA deck: material %d has no name", i);
        if (!has_elset(m, a->elset))
            return hg_fail("FEA deck: material %s: element set '%s' not in the mesh", a->name,
                           a->elset ? a->elset : "(null)");
        if (a->kind == FEA_NEO_HOOKE) {
            if (!(a->c10 > 0) || !isfinite(a->c10))
                return hg_fail("FEA deck: material %s: neo-Hooke C10 = %g must be > 0", a->name, a->c10);
            /* ccx silently replaces D1 = 0 (incompressible) by its own value: demand one */
            if (!(a->d1 > 0) || !isfinite(a->d1))
                return hg_fail("FEA deck: material %s: neo-Hooke D1 = %g must be > 0", a->name, a->d1);
        } else if (a->kind == FEA_LINEAR_ELASTIC) {
            if (!(a->young > 0) || !isfinite(a->young) || !(a->poisson > -1 && a->poisson < 0.5))
                return hg_fail("FEA deck: material %s: E = %g, nu = %g out of range", a->name,
                               a->young, a->poisson);
        } else {
            return hg_fail("FEA deck: material %s: unknown kind %d", a->name, (int)a->kind);
        }
    }
    for (int i = 0; i < md->n_fixes; i++) {
        const fea_fix *b = &md->fixes[i];
        if (!has_nset(m, b->nset))
            return hg_fail("FEA deck: boundary condition on node set '%s' not in the mesh",
                           b->nset ? b->nset : "(null)");
        if (b->dof_first < 1 || b->dof_last > 3 || b->dof_first > b->dof_last)
            return hg_fail("FEA deck: boundary condition on %s: dofs %d..%d (1..3 expected)", b->nset,
                           b->dof_first, b->dof_last);
    }
    for (int i = 0; i < md->n_pressures; i++) {
        const fea_pressure *p = &md->pressures[i];
        if (!find_surface_ci(m, p->surface))
            return hg_fail("FEA deck: pressure on surface '%s' not in the mesh", p->surface ? p->surface : "(null)");
        if (!isfinite(p->value)) return hg_fail("FEA deck: pressure on %s is not finite", p->surface);
    }
    for (int i = 0; i < md->n_contacts; i++) {
        const fea_contact *c = &md->contacts[i];
        if (!find_surface_ci(m, c->slave) || !find_surface_ci(m, c->master))
            return hg_fail("FEA deck: contact pair %s / %s: surface not in the mesh",
                           c->slave ? c->slave : "(null)", c->master ? c->master : "(null)");
    }
    if (md->n_contacts && !(md->contact_stiffness > 0))
        return hg_fail("FEA deck: contact stiffness %g must be > 0", md->contact_stiffness);
    if (!(md->friction >= 0) || !isfinite(md->friction))
        return hg_fail("FEA deck: friction coefficient %g must be >= 0", md->friction);
    if (md->n_contacts && md->friction > 0 && !(md->stick_slope > 0 && isfinite(md->stick_slope)))
        return hg_fail("FEA deck: stick slope %g must be > 0 with friction", md->stick_slope);
    for (int i = 0; i < md->n_ties; i++) {
        const fea_tie *t = &md->ties[i];
        if (!has_nset(m, t->slave_nset) || !find_surface_ci(m, t->master_surface))
            return hg_fail("FEA deck: tie %s -> %s: node set or surface not in the mesh",
                           t->slave_nset ? t->slave_nset : "(null)",
                           t->master_surface ? t->master_surface : "(null)");
    }
    for (int i = 0; i < md->n_print_elsets; i++)
        if (!has_elset(m, md->print_elsets[i]))
            return hg_fail("FEA deck: output element set '%s' not in the mesh", md->print_elsets[i]);
    const fea_step *s = &md->step;
    if (s->max_increments < 1 || !(s->initial > 0) || !(s->period > 0) || !(s->min_inc > 0) ||
        !(s->max_inc >= s->min_inc) || s->initial > s->period || s->min_inc > s->initial)
        return hg_fail("FEA deck: bad step (increments %d, initial %g, period %g, min %g, max %g)",
                       s->max_increments, s->initial, s->period, s->min_inc, s->max_inc);
    return 0;
}

/* Everything after the mesh: node surfaces, materials, sections, constraints, the step. */
static void write_model(FILE *f, const mesh *m, const fea_model *md) {
    if (md->print_displacements) {
        fprintf(f, "** all nodes, for *NODE PRINT\n*NSET, NSET=FEA_NALL\n");
        for (int64_t v = 0; v < m->n_nodes; v++)
            fprintf(f, "%lld%s", (long long)(m->node_ids ? m->node_ids[v] : v + 1),
                    (v + 1) % FEA_PER_LINE == 0 || v + 1 == m->n_nodes ? "\n" : ", ");
    }
    fprintf(f, "** ---- materials ----\n");
    for (int i = 0; i < md->n_materials; i++) {
        const fea_material *a = &md->materials[i];
        fprintf(f, "*MATERIAL, NAME=%s\n", a->name);
        if (a->kind == FEA_NEO_HOOKE)
            fprintf(f, "** neo-Hooke: shear modulus %.6g, bulk modulus %.6g\n"
                       "*HYPERELASTIC, NEO HOOKE\n%.9g, %.9g\n", 2 * a->c10, 2 / a->d1, a->c10, a->d1);
        else
            fprintf(f, "*ELASTIC\n%.9g, %.9g\n", a->young, a->poisson);
        fprintf(f, "*SOLID SECTION, ELSET=%s, MATERIAL=%s\n", a->elset, a->name);
    }
    if (md->n_fixes) {
        fprintf(f, "** ---- boundary conditions ----\n*BOUNDARY\n");
        for (int i = 0; i < md->n_fixes; i++)
            fprintf(f, "%s, %d, %d, 0.\n", md->fixes[i].nset, md->fixes[i].dof_first, md->fixes[i].dof_last);
    }
    for (int i = 0; i < md->n_ties; i++) {
        const fea_tie *t = &md->ties[i];
        /* ccx ties a node surface (slave) to a face surface (master) */
        fprintf(f, "** tie %d: nodes of %s glued to faces of %s\n", i + 1, t->slave_nset, t->master_surface);
        fprintf(f, "*SURFACE, NAME=FEA_TIE%d_SLAVE, TYPE=NODE\n%s\n", i + 1, t->slave_nset);
        if (t->tolerance > 0) fprintf(f, "*TIE, NAME=FEA_TIE%d, POSITION TOLERANCE=%.6g\n", i + 1, t->tolerance);
        else fprintf(f, "*TIE, NAME=FEA_TIE%d\n", i + 1);
        fprintf(f, "FEA_TIE%d_SLAVE, %s\n", i + 1, t->master_surface);
    }
    if (md->n_contacts) {
        fprintf(f, "** ---- contact: penalty, linear pressure-overclosure%s ----\n"
                   "*SURFACE INTERACTION, NAME=FEA_CONTACT\n"
                   "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n%.9g\n",
                md->friction > 0 ? ", Coulomb friction" : "", md->contact_stiffness);
        if (md->friction > 0) fprintf(f, "*FRICTION\n%.9g, %.9g\n", md->friction, md->stick_slope);
        for (int i = 0; i < md->n_contacts; i++)
            fprintf(f, "*CONTACT PAIR, INTERACTION=FEA_CONTACT, TYPE=SURFACE TO SURFACE\n%s, %s\n",
                    md->contacts[i].slave, md->contacts[i].master);
    }
    const fea_step *s = &md->step;
    fprintf(f, "** ---- step ----\n*STEP%s, INC=%d\n*STATIC\n%.9g, %.9g, %.9g, %.9g\n",
            s->nlgeom ? ", NLGEOM" : "", s->max_increments, s->initial, s->period, s->min_inc, s->max_inc);
    if (md->n_pressures) {
        fprintf(f, "*DSLOAD\n");
        for (int i = 0; i < md->n_pressures; i++)
            fprintf(f, "%s, P, %.9g\n", md->pressures[i].surface, md->pressures[i].value);
    }
    char freq[32] = "";
    if (md->print_frequency > 1) snprintf(freq, sizeof freq, ", FREQUENCY=%d", md->print_frequency);
    int n_print = md->n_print_elsets ? md->n_print_elsets : md->n_materials;
    for (int i = 0; i < n_print; i++)
        fprintf(f, "*EL PRINT, ELSET=%s%s\nS\n",
                md->n_print_elsets ? md->print_elsets[i] : md->materials[i].elset, freq);
    if (md->print_displacements) fprintf(f, "*NODE PRINT, NSET=FEA_NALL%s\nU\n", freq);
    if (md->frd) fprintf(f, "*NODE FILE\nU\n*EL FILE\nS\n");
    fprintf(f, "*END STEP\n");
}

int fea_write_deck(const mesh *m, const fea_model *md, const char *path) {
    if (!path) return hg_fail("FEA deck: NULL path");
    if (check_model(m, md)) return -1;
    for (int64_t i = 0; i < 3 * m->n_nodes; i++)
        if (!isfinite(m->nodes[i]))
            return hg_fail("%s: node %lld has a non-finite coordinate, deck not written", path,
                           (long long)(i / 3));
    mesh_inp_opts io = {.heading = md->heading ? md->heading : "hexgrad FEA",
                        .elem_name = md->elem_name ? md->elem_name : "C3D8I"};
    hg_afile out;
    if (!hg_afile_open(&out, path, "w")) return -1;
    if (mesh_write_inp_stream(out.f, m, path, &io)) {
        hg_afile_abort(&out);
        return -1;
    }
    write_model(out.f, m, md);
    return hg_afile_commit(&out);
}

/* ---- pre-check ------------------------------------------------------------------------ */

static const char *component_of(const mesh *m, int64_t e) {
    for (int s = 0; s < m->n_elsets; s++) {
        if (m->elsets[s].n >= m->n_elems && m->n_elsets > 1) continue;   /* EALL-like sets */
        for (int64_t k = 0; k < m->elsets[s].n; k++)
            if (m->elsets[s].ids[k] == e) return m->elsets[s].name;
    }
    return "";
}

/* Sort key: degenerate (Verdict's 1e30) elements are the worst of all. */
static double badness_key(double sj) { return sj > 1.5 || !isfinite(sj) ? -INFINITY : sj; }

int fea_check_mesh(const mesh *m, double warn_below, fea_mesh_check *out) {
    if (!m || !out) return hg_fail("FEA mesh check: NULL argument");
    memset(out, 0, sizeof *out);
    if (m->type != MESH_HEX8)
        return hg_fail("FEA mesh check: hexahedral meshes only (got %s)", mesh_elem_type_name(m->type));
    double *sj = malloc((size_t)(m->n_elems ? m->n_elems : 1) * sizeof *sj);
    if (!sj) return hg_fail("FEA mesh check: out of memory");
    if (mesh_quality(m, MESH_Q_SCALED_JACOBIAN, sj)) {
        free(sj);
        return -1;
    }
    out->min_scaled_jacobian = INFINITY;
    for (int64_t e = 0; e < m->n_elems; e++) {
        double q = sj[e];
        if (q > 1.5 || !isfinite(q)) out->n_degenerate++;
        else if (q <= 0) out->n_inverted++;
        else if (q < warn_below) out->n_poor++;
        if (q <= 1.5 && isfinite(q) && q < out->min_scaled_jacobian) out->min_scaled_jacobian = q;
        /* keep the five worst, sorted ascending by badness_key */
        double key = badness_key(q);
        int pos = out->n_worst;
        while (pos > 0 && key < badness_key(out->worst[pos - 1].scaled_jacobian)) pos--;
        if (pos >= 5) continue;
        int last = out->n_worst < 5 ? out->n_worst : 4;
        for (int k = last; k > pos; k--) out->worst[k] = out->worst[k - 1];
        out->worst[pos] = (fea_elem_quality){.elem = e, .scaled_jacobian = q,
                                             .id = m->elem_ids ? (long long)m->elem_ids[e] : (long long)e + 1};
        if (out->n_worst < 5) out->n_worst++;
    }
    free(sj);
    for (int k = 0; k < out->n_worst; k++) out->worst[k].component = component_of(m, out->worst[k].elem);
    if (out->n_inverted || out->n_degenerate) {
        char list[1024] = "";
        size_t used = 0;
        for (int k = 0; k < out->n_worst && used < sizeof list; k++) {
            const fea_elem_quality *w = &out->worst[k];
            if (w->scaled_jacobian > 0 && w->scaled_jacobian <= 1.5) break;   /* only the bad ones */
            int len = w->scaled_jacobian > 1.5
                          ? snprintf(list + used, sizeof list - used, "%selement %lld (%s): degenerate",
                                     k ? ", " : "", w->id, w->component[0] ? w->component : "no set")
                          : snprintf(list + used, sizeof list - used, "%selement %lld (%s): %.4g",
                                     k ? ", " : "", w->id, w->component[0] ? w->component : "no set",
                                     w->scaled_jacobian);
            if (len > 0) used += (size_t)len;
        }
        return hg_fail("mesh not fit for FEA: %lld inverted and %lld degenerate elements "
                       "(scaled Jacobian <= 0); worst: %s",
                       (long long)out->n_inverted, (long long)out->n_degenerate, list);
    }
    return 0;
}

void fea_print_worst(FILE *f, const fea_mesh_check *c) {
    for (int k = 0; k < c->n_worst; k++) {
        const fea_elem_quality *w = &c->worst[k];
        if (w->scaled_jacobian > 1.5) fprintf(f, "%selement %lld (%s): degenerate", k ? ", " : "", w->id, w->component);
        else fprintf(f, "%selement %lld (%s): %.4f", k ? ", " : "", w->id, w->component, w->scaled_jacobian);
    }
    fputc('\n', f);
}

/* ---- running ccx ---------------------------------------------------------------------- */

const char *fea_find_ccx(void) {
    static char found[4096];
    const char *env = getenv("CCX");
    if (env && env[0]) {
        if (access(env, X_OK) != 0) return NULL;
        snprintf(found, sizeof found, "%s", env);
        return found;
    }
    const char *path = getenv("PATH");
    if (!path) path = "/usr/bin:/bin";
    while (*path) {
        const char *colon = strchr(path, ':');
        size_t len = colon ? (size_t)(colon - path) : strlen(path);
        if (len > 0 && len < sizeof found - 8) {
            memcpy(found, path, len);
            snprintf(found + len, sizeof found - len, "/ccx");
            struct stat st;
            if (stat(found, &st) == 0 && S_ISREG(st.st_mode) && access(found, X_OK) == 0) return found;
        }
        if (!colon) break;
        path = colon + 1;
    }
    return NULL;
}

static double now_seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The last `max_lines` lines of a file (at most out_size - 1 bytes) into out. */
static void file_tail(const char *path, int max_lines, char *out, size_t out_size) {
    out[0] = '\0';
    FILE *f = fopen(path, "rb");
    if (!f) return;
    long want = (long)out_size - 1;
    if (fseek(f, 0, SEEK_END) == 0) {
        long size = ftell(f);
        long start = size > want ? size - want : 0;
        fseek(f, start, SEEK_SET);
    }
    size_t n = fread(out, 1, out_size - 1, f);
    fclose(f);
    out[n] = '\0';
    while (n > 0 && (out[n - 1] == '\n' || out[n - 1] == ' ')) out[--n] = '\0';
    int lines = 0;
    size_t k = n;
    while (k > 0) {
        if (out[k - 1] == '\n' && ++lines >= max_lines) break;
        k--;
    }
    if (k > 0) memmove(out, out + k, n - k + 1);
}

int fea_run_ccx(const char *dir, const char *job, double time_limit, fea_run_result *res) {
    if (!dir || !job || !res) return hg_fail("ccx: NULL argument");
    memset(res, 0, sizeof *res);
    res->exit_status = -1;
    const char *ccx = fea_find_ccx();
    if (!ccx)
        return hg_fail("ccx (CalculiX) not found: install it (Debian/Ubuntu: apt-get install "
                       "calculix-ccx) or set CCX to its path");
    char log[4096];
    if (snprintf(log, sizeof log, "%s/%s.log", dir, job) >= (int)sizeof log)
        return hg_fail("ccx: path too long: %s", dir);
    char deck[4096];
    snprintf(deck, sizeof deck, "%s/%s.inp", dir, job);
    if (access(deck, R_OK) != 0) return hg_fail("ccx: %s: %s", deck, strerror(errno));
    fflush(NULL);
    double t0 = now_seconds();
    pid_t pid = fork();
    if (pid < 0) return hg_fail("ccx: fork failed: %s", strerror(errno));
    if (pid == 0) {
        /* own process group, so that the time limit kills ccx and anything it starts */
        setpgid(0, 0);
        if (chdir(dir) != 0) _exit(126);
        int fd = open(strrchr(log, '/') + 1, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd < 0) _exit(126);
        dup2(fd, 1);
        dup2(fd, 2);
        close(fd);
        int null_in = open("/dev/null", O_RDONLY);
        if (null_in >= 0) dup2(null_in, 0);
        execl(ccx, "ccx", "-i", job, (char *)NULL);
        _exit(127);
    }
    setpgid(pid, pid);   /* also from the parent: no race with the kill below */
    int status = 0;
    for (;;) {
        pid_t w = waitpid(pid, &status, WNOHANG);
        if (w == pid) break;
        if (w < 0 && errno != EINTR) {
            res->seconds = now_seconds() - t0;
            return hg_fail("ccx: waitpid failed: %s", strerror(errno));
        }
        if (time_limit > 0 && now_seconds() - t0 > time_limit) {
            kill(-pid, SIGKILL);
            kill(pid, SIGKILL);
            while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
            res->timed_out = true;
            break;
        }
        struct timespec nap = {0, 20 * 1000 * 1000};
        nanosleep(&nap, NULL);
    }
    res->seconds = now_seconds() - t0;
    file_tail(log, 12, res->log_tail, sizeof res->log_tail);
    if (WIFEXITED(status)) res->exit_status = WEXITSTATUS(status);
    if (WIFSIGNALED(status)) res->signal = WTERMSIG(status);
    if (res->timed_out)
        return hg_fail("ccx: killed at the time limit of %g s (%s/%s.log)", time_limit, dir, job);
    if (res->signal) return hg_fail("ccx: killed by signal %d (%s/%s.log)", res->signal, dir, job);
    if (res->exit_status == 127) return hg_fail("ccx: could not execute %s", ccx);
    if (res->exit_status == 126) return hg_fail("ccx: cannot enter %s or write %s", dir, log);
    if (res->exit_status != 0)
        return hg_fail("ccx: exit status %d (%s/%s.log)", res->exit_status, dir, job);
    return 0;
}

/* ---- results -------------------------------------------------------------------------- */

int fea_read_sta(const char *path, fea_sta *out) {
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
        } else if (sscanf(line, " %ld %ld %ld %ld %lf %lf %lf", &step, &inc, &att, &itrs, &tot, &st, &dt) == 7) {
            out->n_increments++;
            if (att > out->n_attempts_max) out->n_attempts_max = (int)att;
            out->n_iterations += (int)itrs;
            out->step_time = st;
        }
    }
    fclose(f);
    return 0;
}

/* Lowercased copy check: does the line start (after blanks) with `word`? */
static bool starts_with_word(const char *line, const char *word) {
    while (*line == ' ' || *line == '\t') line++;
    return !strncmp(line, word, strlen(word));
}

/* " ... and time  0.1000000E+01" -> the time, or NAN. */
static double block_time(const char *line) {
    const char *t = strstr(line, "and time");
    if (!t) return NAN;
    char *end;
    double v = strtod(t + 8, &end);
    return end == t + 8 ? NAN : v;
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

int fea_read_dat_stress(const char *path, const mesh *m, double *max_principal, double *von_mises,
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
        if (starts_with_word(line, "stresses")) {
            t = block_time(line);
            if (!isfinite(t)) { rc = hg_fail("%s:%ld: stress block without a time", path, lineno); break; }
            if (t > t_last) { t_last = t; points_last = 0; }
            in_block = true;
            n_blocks++;
            continue;
        }
        /* any other header ends a stress block */
        const char *p = line;
        while (*p == ' ' || *p == '\t') p++;
        if (*p == '\n' || *p == '\r' || *p == '\0') continue;
        if (isalpha((unsigned char)*p)) { in_block = false; continue; }
        if (!in_block) continue;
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
        double s1 = fea_max_principal(s);
        double vm = fea_von_mises(s);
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

int fea_read_dat_displacements(const char *path, const mesh *m, double *u, double *time) {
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
    double t_last = -INFINITY;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        if (starts_with_word(line, "displacements")) {
            double t = block_time(line);
            if (!isfinite(t)) { rc = hg_fail("%s:%ld: displacement block without a time", path, lineno); break; }
            t_last = t;   /* blocks come in time order: the last one wins */
            in_block = true;
            n_blocks++;
            continue;
        }
        const char *p = line;
        while (*p == ' ' || *p == '\t') p++;
        if (*p == '\n' || *p == '\r' || *p == '\0') continue;
        if (isalpha((unsigned char)*p)) { in_block = false; continue; }
        if (!in_block) continue;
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

/* ---- stress invariants ---------------------------------------------------------------- */

/* Cyclic Jacobi on the symmetric 3x3 a (overwritten): a becomes diagonal. Each rotation zeroes
 * one off-diagonal entry; sweeps converge quadratically, a handful reach machine precision. */
static void jacobi3(double a[3][3]) {
    for (int sweep = 0; sweep < 50; sweep++) {
        double off = fabs(a[0][1]) + fabs(a[0][2]) + fabs(a[1][2]);
        double diag = fabs(a[0][0]) + fabs(a[1][1]) + fabs(a[2][2]);
        if (off == 0 || off <= 1e-300 || off < 1e-17 * diag) break;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                if (a[p][q] == 0) continue;
                /* rotation angle with tan(2 theta) = 2 a_pq / (a_qq - a_pp), the smaller root */
                double theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1));
                double c = 1 / sqrt(t * t + 1), s = t * c;
                double apq = a[p][q];
                a[p][p] -= t * apq;
                a[q][q] += t * apq;
                a[p][q] = a[q][p] = 0;
                int r = 3 - p - q;   /* the third index */
                double arp = a[r][p], arq = a[r][q];
                a[r][p] = a[p][r] = c * arp - s * arq;
                a[r][q] = a[q][r] = s * arp + c * arq;
            }
    }
}

void fea_principal(const double s[6], double eig[3]) {
    /* s = (xx, yy, zz, xy, xz, yz) */
    double a[3][3] = {{s[0], s[3], s[4]}, {s[3], s[1], s[5]}, {s[4], s[5], s[2]}};
    jacobi3(a);
    double e0 = a[0][0], e1 = a[1][1], e2 = a[2][2], t;
    if (e0 < e1) { t = e0; e0 = e1; e1 = t; }
    if (e1 < e2) { t = e1; e1 = e2; e2 = t; }
    if (e0 < e1) { t = e0; e0 = e1; e1 = t; }
    eig[0] = e0;
    eig[1] = e1;
    eig[2] = e2;
}

double fea_max_principal(const double s[6]) {
    double e[3];
    fea_principal(s, e);
    return e[0];
}

double fea_von_mises(const double s[6]) {
    double dxy = s[0] - s[1], dyz = s[1] - s[2], dzx = s[2] - s[0];
    return sqrt(0.5 * (dxy * dxy + dyz * dyz + dzx * dzx) + 3 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]));
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

double fea_percentile(const double *values, const int64_t *ids, int64_t n, double pct) {
    if (!values || n <= 0) return NAN;
    double *v = malloc((size_t)n * sizeof *v);
    if (!v) return NAN;
    int64_t k = 0;
    for (int64_t i = 0; i < n; i++) {
        double x = values[ids ? ids[i] : i];
        if (!isnan(x)) v[k++] = x;
    }
    double r = NAN;
    if (k > 0) {
        qsort(v, (size_t)k, sizeof *v, cmp_double);
        double pos = pct / 100.0 * (double)(k - 1);
        if (pos <= 0) r = v[0];
        else if (pos >= (double)(k - 1)) r = v[k - 1];
        else {
            int64_t lo = (int64_t)floor(pos);
            r = v[lo] + (pos - (double)lo) * (v[lo + 1] - v[lo]);
        }
    }
    free(v);
    return r;
}

int fea_write_result_vtu(const mesh *m, const char *path, int n_cell, const char *const *names,
                         const double *const *cell_values, const double *displacement) {
    if (!m || !path || n_cell < 0 || n_cell > 16 || (n_cell && (!names || !cell_values)))
        return hg_fail("FEA vtu: bad arguments");
    mesh_array cell[16], point[1];
    for (int a = 0; a < n_cell; a++) cell[a] = (mesh_array){names[a], 1, cell_values[a]};
    point[0] = (mesh_array){"displacement", 3, displacement};
    mesh_vtk_opts o = {.binary = true, .n_cell = n_cell, .cell = cell,
                       .n_point = displacement ? 1 : 0, .point = point, .elset_labels = true};
    return mesh_write_vtu(m, path, &o);
}
