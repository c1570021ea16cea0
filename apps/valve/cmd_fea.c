/* valve fea: the valve-closure FE analysis of paper section 3.4 with CalculiX: deck, run,
 * maximum principal stress per component. Loads and materials: fea_valve.h, docs/fea.md. */
#include <dirent.h>
#include <math.h>
#include <sys/stat.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/fea_batch.h"
#include "apps/valve/fea_valve.h"
#include "apps/valve/template.h"
#include "mesh/fea/fea.h"
#include "mesh/io.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"

static const char *NAME = "fea";

/* The coarse closed template of --coarse: ~600 hexes, ccx converges in seconds. */
static const char *const COARSE_PARAMS[] = {"wall_circ=36", "wall_axial=10", "wall_layers=1",
                                            "leaflet_nu=13", "leaflet_nv=9"};

static void help(FILE *f) {
    fprintf(f,
            "usage: valve fea MESH --out DIR [--elem C3D8I] [--time-limit S] [--no-run]\n"
            "       valve fea MESH MESH... | FOLDER --out DIR [--jobs N] [--resume] [...]\n"
            "       valve fea --template|--coarse --out DIR [--param NAME=VALUE ...] [...]\n\n"
            "Valve closure in diastole (paper section 3.4) with CalculiX: writes DIR/JOB.inp\n"
            "(static, NLGEOM; neo-Hooke wall and leaflets; inflow and outflow rings fixed; leaflets\n"
            "tied to the wall along their hinges; surface-to-surface contact between neighbouring\n"
            "leaflets; 16 kPa on the aortic side of the leaflets and on the sinus wall, 10 kPa on\n"
            "the ventricular side of the leaflets and on the wall below the hinges), runs ccx and\n"
            "reports the maximum principal stress per component (max, 99th percentile and mean\n"
            "over elements of each element's largest value at its integration points, kPa), the\n"
            "convergence (increments, load fraction reached) and the run time; writes\n"
            "DIR/JOB_stress.vtu (cell arrays max_principal_kPa, von_mises_kPa; point array\n"
            "displacement, mm) and DIR/JOB_report.txt. MESH: an .inp with the template's sets and\n"
            "surfaces (valve template, valve predict). Meshes with inverted or degenerate elements\n"
            "are refused; elements with scaled Jacobian < 0.2 are reported.\n\n"
            "Several meshes (or a FOLDER: its *.inp files, e.g. valve predict's output): each is\n"
            "analysed into DIR/NAME/ (NAME: the file name without extension; its log in\n"
            "DIR/NAME/fea.log), N at a time with ccx on one thread each, and DIR/summary.csv,\n"
            "DIR/summary.md (per case: converged, increments, load fraction, time, wall and\n"
            "leaflet max / p99 / mean maximum principal stress) and DIR/stress.png (per case the\n"
            "leaflets from the aorta and the wall from the side, coloured by stress, as the\n"
            "paper's Fig. 4) are written; exit status 1 unless every case converged.\n\n"
            "  --out DIR          output directory (created if missing)\n"
            "  --template         analyse the closed template (default resolution) instead of MESH\n"
            "  --coarse           analyse a coarse closed template (~600 elements; runs in seconds)\n"
            "  --state S          closed (default) or open: which template --template / --coarse build\n"
            "  --param NAME=VALUE template parameter for --template / --coarse (valve template --help)\n"
            "  --elem TYPE        C3D8I (default: accurate in bending), C3D8, C3D8R\n"
            "  --time-limit S     kill ccx after S seconds (default 3600; a retry, below, as long again)\n"
            "  --no-run           write the deck(s) only, run nothing\n"
            "  --jobs N           several meshes: analyses at a time (default 2)\n"
            "  --resume           several meshes: keep each case whose earlier run in DIR converged\n"
            "                     on the same deck (byte for byte); run the others\n"
            "  --job NAME         job name (default valve_closure)\n"
            "  --contact-stiffness K  penalty slope, MPa/mm (default 50)\n"
            "  --friction MU      leaflet-leaflet Coulomb friction (default 0.1; 0: frictionless)\n"
            "  --stick-slope K    tangential penalty slope while sticking, MPa/mm (default 5)\n"
            "  --contact-rim      contact surfaces include the leaflets' free edges and tips\n"
            "  --static-only      no damped pre-step: the static step alone ramps the loads. By\n"
            "                     default a damped dynamic step (0.1 s, mass-proportional damping\n"
            "                     20000/s) ramps them first and the static step then finds the\n"
            "                     equilibrium at the full load from its end (the stresses are that\n"
            "                     step's): it carries leaflets loaded on a convex side (open ones,\n"
            "                     or a predicted leaflet's bumps) past the snap-through at which the\n"
            "                     static step alone stalls (docs/fea.md, \"Wavy leaflets\")\n"
            "  --damped-prestep   the pre-step (the default; for older command lines)\n"
            "  --prestep-damping D  the pre-step's damping, 1/s (default 20000)\n"
            "  --prestep-hold S   then hold the full load S seconds so that the damped motion settles\n"
            "                     before the static step (default 0)\n"
            "  --retry-hold S     without a hold: when the static step's first increment is cut back\n"
            "                     (the ramp ended with the leaflets still moving), stop, and run again\n"
            "                     with a hold of S seconds (default 0.1; 0: no retry). The first run's\n"
            "                     files stay as JOB_first.*; each run has the --time-limit\n"
            "  --correction-tol C the static step's convergence: largest Newton correction at most C\n"
            "                     times the increment's largest displacement (ccx's C_n; default\n"
            "                     0.01, ccx's); a looser one ends increments whose correction shrinks\n"
            "                     slowly while the residual is met (docs/fea.md, \"Wavy leaflets\")\n"
            "  --help             this text\n\n"
            "ccx is $CCX or `ccx` on PATH (Debian/Ubuntu package calculix-ccx).\n");
}

valve_fea_stress valve_fea_stress_of(const char *name, const double *s1, const int64_t *ids, int64_t n) {
    valve_fea_stress r = {.name = name, .max = NAN, .mean = NAN};
    double sum = 0;
    for (int64_t i = 0; i < n; i++) {
        double v = s1[ids ? ids[i] : i];
        if (isnan(v)) continue;
        if (r.count == 0 || v > r.max) r.max = v;
        sum += v;
        r.count++;
    }
    if (r.count) r.mean = sum / (double)r.count;
    r.p99 = hg_fea_percentile(s1, ids, n, 99.0);
    return r;
}

static void print_report(FILE *f, const char *src, const hg_mesh *m, const valve_fea_params *fp,
                         const hg_fea_mesh_check *chk, const hg_fea_sta *sta, double period,
                         const hg_fea_run_result *run, bool retried, const valve_fea_stress *rows, int n_rows) {
    fprintf(f, "mesh: %s: %lld nodes, %lld elements (%s)\n", src, (long long)m->n_nodes,
            (long long)m->n_elems, fp->elem_name);
    if (fp->friction > 0)
        fprintf(f, "contact: penalty %g MPa/mm, Coulomb friction %g (stick slope %g MPa/mm)\n",
                fp->contact_stiffness, fp->friction, fp->stick_slope);
    else
        fprintf(f, "contact: penalty %g MPa/mm, frictionless\n", fp->contact_stiffness);
    fprintf(f, "quality: min scaled Jacobian %.4f, %lld elements below 0.2\n", chk->min_scaled_jacobian,
            (long long)chk->n_poor);
    if (fp->step.correction_tol > 0)
        fprintf(f, "convergence: Newton corrections at most %g of the increment's largest displacement (ccx's C_n)\n",
                fp->step.correction_tol);
    if (fp->prestep.on)
        fprintf(f, "pre-step: damped %g/s, loads ramped over %g s, held %g s%s\n", fp->prestep.damping,
                fp->prestep.period, fp->prestep.hold,
                retried ? " (a rerun: the first run's static step was cut back in its first increment)" : "");
    char split[96] = ""; /* with the pre-step: how its increments and the static step's add up */
    if (fp->prestep.on)
        snprintf(split, sizeof split, "%d in the damped pre-step, %d static; ", sta->n_increments - sta->n_increments_last,
                 sta->n_increments_last);
    fprintf(f, "ccx: converged: %d increments (%s%d cut-backs, %d iterations), load fraction %.4f, %.1f s\n",
            sta->n_increments, split, sta->n_cutbacks, sta->n_iterations, sta->step_time / period, run->seconds);
    fprintf(f, "max principal stress (kPa), per element the largest over its integration points:\n");
    fprintf(f, "%-10s %9s %10s %10s %10s\n", "component", "elements", "max", "p99", "mean");
    for (int i = 0; i < n_rows; i++)
        fprintf(f, "%-10s %9lld %10.1f %10.1f %10.1f\n", rows[i].name, (long long)rows[i].count,
                rows[i].max, rows[i].p99, rows[i].mean);
}

/* The mesh pre-check and the deck of m's closure analysis at `deck` (m gains the FE
 * surfaces); *chk and *model get what the report needs. 0, or -1 with hg_error set. */
static int write_deck(hg_mesh *m, const valve_fea_params *fp, const char *deck, hg_fea_mesh_check *chk,
                      valve_fea_model *model) {
    if (hg_fea_check_mesh(m, 0.2, chk)) return hg_fail("refused: %s", hg_error());
    if (valve_fea_prepare(m, fp, model)) return -1;
    return hg_fea_write_deck(m, &model->model, deck);
}

int valve_fea_deck(hg_mesh *m, const valve_fea_params *fp, const char *deck) {
    hg_fea_mesh_check chk;
    valve_fea_model model;
    return write_deck(m, fp, deck, &chk, &model);
}

/* The analysis of one mesh into `out` (created): deck, ccx, report. *o (may be NULL) gets
 * what happened. Returns the exit status (CLI_OK or CLI_FAIL after printing why). */
int valve_fea_analyse(hg_mesh *m, const char *src, const char *out, const char *job, const valve_fea_params *fp_in,
                      double time_limit, bool no_run, valve_fea_outcome *o) {
    valve_fea_params fp = *fp_in;
    valve_fea_outcome dummy;
    if (!o) o = &dummy;
    memset(o, 0, sizeof *o);
    int rc = CLI_FAIL;
    double *s1 = NULL, *vm = NULL, *u = NULL;
    char deck[4200], file[4300];

    if (snprintf(deck, sizeof deck, "%s/%s.inp", out, job) >= (int)sizeof deck) {
        rc = cli_fail(NAME, "%s: path too long", out);
        goto done;
    }
    hg_fea_mesh_check chk;
    if (hg_fea_check_mesh(m, 0.2, &chk)) { /* refused before anything is created */
        snprintf(o->message, sizeof o->message, "refused: %s", hg_error());
        rc = cli_fail(NAME, "%s: %s", src, hg_error());
        goto done;
    }
    if (chk.n_poor) {
        fprintf(stderr, "valve %s: warning: %lld elements with scaled Jacobian < 0.2; lowest: ", NAME,
                (long long)chk.n_poor);
        hg_fea_print_worst(stderr, &chk);
    }
    if (hg_mkdirs(out)) {
        rc = cli_fail(NAME, "%s: cannot create: %s", out, strerror(errno));
        goto done;
    }
    valve_fea_model vm_model;
    if (write_deck(m, &fp, deck, &chk, &vm_model)) {
        rc = cli_fail(NAME, "%s: %s", src, hg_error());
        goto done;
    }
    const char *first_ext[4] = {"inp", "sta", "cvg", "log"};   /* an earlier retry's first run: not this one's */
    for (int k = 0; k < 4; k++) {
        snprintf(file, sizeof file, "%s/%s_first.%s", out, job, first_ext[k]);
        unlink(file);
    }
    printf("wrote %s (%lld nodes, %lld %s elements; wall lumen faces: %lld aortic, %lld ventricular)\n",
           deck, (long long)m->n_nodes, (long long)m->n_elems, fp.elem_name, (long long)vm_model.n_wall_aortic,
           (long long)vm_model.n_wall_ventricular);
    if (no_run) { rc = CLI_OK; goto done; }

    if (!hg_fea_find_ccx()) {
        rc = cli_fail(NAME, "ccx (CalculiX) not found on PATH (install calculix-ccx, or set CCX); the deck %s is written", deck);
        goto done;
    }
    printf("running ccx on %s (time limit %g s) ...\n", deck, time_limit);
    fflush(stdout);
    /* The hand-over: the static step starts from where the pre-step's ramp ended. If its first
       increment, already at the full load, is cut back, that start lay outside Newton's basin
       (the leaflets were still moving) and ccx's smaller increments cannot fix it: stop there
       and run again with the load held so that the motion settles. The first run's deck, .sta,
       .cvg and .log stay as JOB_first.* for the record. */
    hg_fea_run_result run;
    int run_rc = hg_fea_run_ccx_watch(out, job, time_limit, valve_fea_may_retry(&fp) ? 2 : 0, 1, &run);
    if (run.stopped_at_cutback) {
        double first_seconds = run.seconds;
        for (int k = 0; k < 4; k++) {
            char from[4300], to[4400];
            snprintf(from, sizeof from, "%s/%s.%s", out, job, first_ext[k]);
            snprintf(to, sizeof to, "%s/%s_first.%s", out, job, first_ext[k]);
            if (rename(from, to) && errno != ENOENT) {
                rc = cli_fail(NAME, "%s: cannot rename to %s: %s", from, to, strerror(errno));
                goto done;
            }
        }
        fp.prestep.hold = fp.retry_hold;
        if (write_deck(m, &fp, deck, &chk, &vm_model)) {
            rc = cli_fail(NAME, "%s: %s", src, hg_error());
            goto done;
        }
        o->retried = true;
        printf("the static step's first increment after the pre-step was cut back (%s/%s_first.sta, %.0f s): "
               "again with the full load held %g s before it\nrunning ccx on %s ...\n",
               out, job, first_seconds, fp.prestep.hold, deck);
        fflush(stdout);
        run_rc = hg_fea_run_ccx(out, job, time_limit, &run);   /* a run as long as the first may take */
        run.seconds += first_seconds;
    }
    o->prestep_hold = fp.prestep.on ? fp.prestep.hold : 0;
    char run_msg[1024];
    snprintf(run_msg, sizeof run_msg, "%s", run_rc ? hg_error() : "ccx stopped before the full load");
    hg_fea_sta sta = {0};
    snprintf(file, sizeof file, "%s/%s.sta", out, job);
    bool have_sta = hg_fea_read_sta(file, &sta) == 0;
    double period = fp.step.period;
    /* with the pre-step the static step is step 2, at the full load throughout */
    int static_step = fp.prestep.on ? 2 : 1;
    bool in_static = have_sta && sta.last_step == static_step;
    bool reached = in_static && sta.step_time >= period * (1 - 1e-9);
    o->ran = true;
    o->n_increments = sta.n_increments;
    o->n_cutbacks = sta.n_cutbacks;
    o->load_fraction = !have_sta || sta.last_step < 1 ? 0
                       : in_static ? (fp.prestep.on ? 1.0 : sta.step_time / period)
                                   : fmin(1.0, sta.step_time / fp.prestep.period);
    o->seconds = run.seconds;
    if (run_rc || !reached) {
        snprintf(o->message, sizeof o->message, "%s", run_msg);
        hg_fail("%s", run_msg);   /* for callers: the run's failure, not a later read's */
        fprintf(stderr, "valve %s: the analysis failed: %s\n", NAME, run_msg);
        if (have_sta)
            fprintf(stderr, "valve %s: %d increments done (%d cut-backs), load fraction reached %.4f%s (%s)\n", NAME,
                    sta.n_increments, sta.n_cutbacks, o->load_fraction,
                    !fp.prestep.on ? ""
                    : in_static ? ", stalled in the static step after the damped pre-step"
                                : ", in the damped pre-step",
                    file);
        fprintf(stderr, "valve %s: exit status %d%s after %.1f s; last lines of %s/%s.log:\n%s\n", NAME,
                run.exit_status, run.timed_out ? " (killed at the time limit)" : "", run.seconds, out, job,
                run.log_tail);
        if (have_sta && sta.n_cutbacks && !strcasecmp(fp.elem_name, "C3D8I") && fp.friction == 0)
            fprintf(stderr, "valve %s: hint: frictionless, C3D8I stalled at the leaflets' free edges near the "
                            "commissures on meshes finer than --coarse; the default friction (0.1) or "
                            "--elem C3D8 converged there (docs/fea.md)\n",
                    NAME);
        rc = CLI_FAIL;
        goto done;
    }
    o->converged = true;
    int64_t ne = m->n_elems;
    s1 = malloc((size_t)ne * sizeof *s1);
    vm = malloc((size_t)ne * sizeof *vm);
    u = malloc((size_t)m->n_nodes * 3 * sizeof *u);
    if (!s1 || !vm || !u) { rc = cli_fail(NAME, "out of memory"); goto done; }
    snprintf(file, sizeof file, "%s/%s.dat", out, job);
    double t_dat, t_u;
    int64_t n_ip;
    if (hg_fea_read_dat_stress(file, m, s1, vm, NULL, &t_dat, &n_ip) ||
        hg_fea_read_dat_displacements(file, m, u, &t_u)) {
        rc = cli_fail(NAME, "%s", hg_error());
        goto done;
    }
    if (fabs(t_dat - sta.total_time) > 1e-6 * period)
        fprintf(stderr, "valve %s: warning: stresses in %s are at time %g, the last increment at %g\n", NAME,
                file, t_dat, sta.total_time);
    for (int64_t e = 0; e < ne; e++) { s1[e] *= 1000.0; vm[e] *= 1000.0; }   /* MPa -> kPa */
    valve_fea_stress rows[5];
    for (int c = 0; c < 4; c++) {
        const hg_mesh_set *s = hg_mesh_find_elset(m, valve_fea_components[c]);
        rows[c] = valve_fea_stress_of(s->name, s1, s->ids, s->n);
    }
    rows[4] = valve_fea_stress_of("all", s1, NULL, ne);
    o->wall = rows[0];
    int64_t n_leaf = 0, *leaf = malloc(sizeof(int64_t) * (size_t)ne);
    if (!leaf) { rc = cli_fail(NAME, "out of memory"); goto done; }
    for (int c = 1; c < 4; c++) {
        const hg_mesh_set *s = hg_mesh_find_elset(m, valve_fea_components[c]);
        memcpy(leaf + n_leaf, s->ids, sizeof(int64_t) * (size_t)s->n);
        n_leaf += s->n;
    }
    o->leaflets = valve_fea_stress_of("leaflets", s1, leaf, n_leaf);
    free(leaf);
    print_report(stdout, src, m, &fp, &chk, &sta, period, &run, o->retried, rows, 5);
    snprintf(file, sizeof file, "%s/%s_report.txt", out, job);
    hg_afile rep;   /* atomically, like every output */
    if (!hg_afile_open(&rep, file, "w")) { rc = cli_fail(NAME, "%s", hg_error()); goto done; }
    print_report(rep.f, src, m, &fp, &chk, &sta, period, &run, o->retried, rows, 5);
    if (hg_afile_commit(&rep)) { rc = cli_fail(NAME, "%s", hg_error()); goto done; }
    snprintf(file, sizeof file, "%s/%s_stress.vtu", out, job);
    const char *names[2] = {"max_principal_kPa", "von_mises_kPa"};
    const double *vals[2] = {s1, vm};
    if (hg_fea_write_result_vtu(m, file, 2, names, vals, u)) { rc = cli_fail(NAME, "%s", hg_error()); goto done; }
    printf("wrote %s and %s/%s_report.txt\n", file, out, job);
    rc = CLI_OK;
done:
    free(s1);
    free(vm);
    free(u);
    return rc;
}

static int by_name(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

/* valve fea FOLDER: its *.inp files in name order. */
static int batch_folder(const char *dir, const char *out, const char *job, const valve_fea_params *fp,
                        double time_limit, int jobs, bool no_run, bool resume) {
    if (!out) return cli_usage(NAME, "--out DIR missing");
    DIR *d = opendir(dir);
    if (!d) return cli_fail(NAME, "%s: cannot read: %s", dir, strerror(errno));
    char **names = NULL;
    int n = 0, cap = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        size_t len = strlen(e->d_name);
        if (len < 5 || strcmp(e->d_name + len - 4, ".inp")) continue;
        if (n == cap) {
            cap = cap ? 2 * cap : 64;
            char **grown = realloc(names, sizeof *names * (size_t)cap);
            if (!grown) break;
            names = grown;
        }
        size_t plen = strlen(dir) + len + 2;
        if (!(names[n] = malloc(plen))) break;
        snprintf(names[n++], plen, "%s/%s", dir, e->d_name);
    }
    closedir(d);
    int rc;
    if (!n) {
        rc = cli_fail(NAME, "%s: no .inp mesh in this folder", dir);
    } else {
        qsort(names, (size_t)n, sizeof *names, by_name);
        rc = valve_fea_batch((const char *const *)names, n, out, job, fp, time_limit, jobs, no_run, resume);
    }
    for (int k = 0; k < n; k++) free(names[k]);
    free(names);
    return rc;
}

int cmd_fea(int argc, char **argv) {
    const char *path = NULL, *out = NULL, *job = "valve_closure";
    bool use_template = false, coarse = false, no_run = false, resume = false, open_state = false, state_given = false;
    bool static_only = false, prestep_asked = false;
    double time_limit = 3600;
    valve_fea_params fp;
    valve_fea_defaults(&fp);
    valve_template_params tp;
    valve_template_defaults(&tp);
    const char *user_params[64];
    int n_user = 0, jobs = 2, n_paths = 0;
    const char *paths[argc > 0 ? argc : 1];
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v;
        if (cli_is_help(a)) { help(stdout); return CLI_OK; }
        else if (!strcmp(a, "--out")) { if (!(out = cli_value(NAME, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(a, "--template")) use_template = true;
        else if (!strcmp(a, "--coarse")) coarse = true;
        else if (!strcmp(a, "--no-run")) no_run = true;
        else if (!strcmp(a, "--resume")) resume = true;
        else if (!strcmp(a, "--contact-rim")) fp.contact_rim = true;
        else if (!strcmp(a, "--damped-prestep")) prestep_asked = true;
        else if (!strcmp(a, "--static-only")) static_only = true;
        else if (!strcmp(a, "--prestep-damping")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.prestep.damping) || !(fp.prestep.damping > 0))
                return cli_usage(NAME, "--prestep-damping: '%s' is not a positive number (1/s)", v);
            prestep_asked = true;
        } else if (!strcmp(a, "--correction-tol")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.step.correction_tol) || !(fp.step.correction_tol > 0) ||
                !(fp.step.correction_tol < 1))
                return cli_usage(NAME, "--correction-tol: '%s' is not a number in (0, 1)", v);
        } else if (!strcmp(a, "--retry-hold")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.retry_hold) || !(fp.retry_hold >= 0) || fp.retry_hold > 100)
                return cli_usage(NAME, "--retry-hold: '%s' is not a number of seconds from 0 to 100", v);
            prestep_asked = true;
        } else if (!strcmp(a, "--prestep-hold")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.prestep.hold) || !(fp.prestep.hold >= 0) || fp.prestep.hold > 100)
                return cli_usage(NAME, "--prestep-hold: '%s' is not a number of seconds from 0 to 100", v);
            prestep_asked = true;
        }
        else if (!strcmp(a, "--state")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (strcmp(v, "open") && strcmp(v, "closed")) return cli_usage(NAME, "--state: '%s' is not open or closed", v);
            open_state = !strcmp(v, "open");
            state_given = true;
        }
        else if (!strcmp(a, "--param")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (n_user >= 64) return cli_usage(NAME, "too many --param options");
            user_params[n_user++] = v;
        } else if (!strcmp(a, "--elem")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (strcasecmp(v, "C3D8I") && strcasecmp(v, "C3D8") && strcasecmp(v, "C3D8R"))
                return cli_usage(NAME, "--elem: '%s' is not C3D8I, C3D8 or C3D8R", v);
            fp.elem_name = v;
        } else if (!strcmp(a, "--time-limit")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &time_limit) || !(time_limit > 0))
                return cli_usage(NAME, "--time-limit: '%s' is not a positive number of seconds", v);
        } else if (!strcmp(a, "--job")) {
            if (!(job = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (strchr(job, '/') || strchr(job, ' ')) return cli_usage(NAME, "--job: '%s' must be a plain name", job);
        } else if (!strcmp(a, "--friction")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.friction) || !(fp.friction >= 0))
                return cli_usage(NAME, "--friction: '%s' is not a number >= 0", v);
        } else if (!strcmp(a, "--stick-slope")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.stick_slope) || !(fp.stick_slope > 0))
                return cli_usage(NAME, "--stick-slope: '%s' is not a positive number", v);
        } else if (!strcmp(a, "--contact-stiffness")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &fp.contact_stiffness) || !(fp.contact_stiffness > 0))
                return cli_usage(NAME, "--contact-stiffness: '%s' is not a positive number", v);
        } else if (!strcmp(a, "--jobs")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &jobs) || jobs < 1 || jobs > 64)
                return cli_usage(NAME, "--jobs: '%s' is not a whole number from 1 to 64", v);
        } else if (a[0] == '-' && a[1] != '\0') {
            return cli_usage(NAME, "unknown option '%s'", a);
        } else {
            paths[n_paths++] = a;
            path = a;
        }
    }
    if (static_only && prestep_asked)
        return cli_usage(NAME, "--static-only: no pre-step, so no --damped-prestep, --prestep-damping, --prestep-hold or --retry-hold");
    fp.prestep.on = !static_only;
    struct stat st;
    bool folder = n_paths == 1 && !stat(paths[0], &st) && S_ISDIR(st.st_mode);
    if (folder || n_paths > 1) { /* a test set: the same options as one mesh, but no template */
        if (!out) return cli_usage(NAME, "--out DIR missing");
        if (use_template || coarse || n_user) return cli_usage(NAME, "several meshes: no --template, --coarse or --param");
        if (folder) return batch_folder(paths[0], out, job, &fp, time_limit, jobs, no_run, resume);
        return valve_fea_batch(paths, n_paths, out, job, &fp, time_limit, jobs, no_run, resume);
    }
    if (!out) return cli_usage(NAME, "--out DIR missing");
    if (resume) return cli_usage(NAME, "--resume is for several meshes or a folder (one mesh: run it again)");
    if (use_template && coarse) return cli_usage(NAME, "--template and --coarse exclude each other");
    if ((use_template || coarse) && path) return cli_usage(NAME, "MESH given together with --%s", coarse ? "coarse" : "template");
    if (!use_template && !coarse && !path) return cli_usage(NAME, "MESH missing (or --template / --coarse)");
    if (n_user && !use_template && !coarse) return cli_usage(NAME, "--param needs --template or --coarse");
    if (state_given && !use_template && !coarse) return cli_usage(NAME, "--state needs --template or --coarse");
    if (coarse)
        for (size_t k = 0; k < sizeof COARSE_PARAMS / sizeof *COARSE_PARAMS; k++) valve_template_set(&tp, COARSE_PARAMS[k]);
    for (int k = 0; k < n_user; k++)
        if (valve_template_set(&tp, user_params[k])) return cli_usage(NAME, "--param: %s", hg_error());

    char src[4200];
    hg_mesh *m = NULL;
    if (use_template || coarse) {
        if (valve_template_check(&tp)) return cli_usage(NAME, "--param: %s", hg_error());
        m = valve_template_build(&tp, open_state ? 1.0 : 0.0);
        if (!m) return cli_fail(NAME, "template: %s", hg_error());
        snprintf(src, sizeof src, "%s %s template%s", coarse ? "coarse" : "default", open_state ? "open" : "closed",
                 n_user ? " with --param changes" : "");
    } else {
        m = hg_mesh_read(path);
        if (!m) {
            if (strstr(hg_error(), path)) return cli_fail(NAME, "%s", hg_error());
            return cli_fail(NAME, "%s: %s", path, hg_error());
        }
        snprintf(src, sizeof src, "%s", path);
    }
    int rc = valve_fea_analyse(m, src, out, job, &fp, time_limit, no_run, NULL);
    hg_mesh_free(m);
    return rc;
}
