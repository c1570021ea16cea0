/* valve fea over many meshes (a test set's predictions): the closure analysis of each, two at
 * a time (ccx on one thread each), one summary table (CSV + markdown) and a figure of the
 * stresses per case, wall and leaflets, like the paper's Fig. 4. */
#ifndef VALVE_FEA_BATCH_H
#define VALVE_FEA_BATCH_H
#include <stdbool.h>
#include "apps/valve/fea_valve.h"

/* Maximum principal stress over a set of elements (per element the largest over its
 * integration points), kPa; NAN values (not printed) skipped. */
typedef struct valve_fea_stress {
    const char *name;
    int64_t count;
    double max, p99, mean;
} valve_fea_stress;
/* values s1[ids[i]] (ids NULL: s1[0..n)) */
valve_fea_stress valve_fea_stress_of(const char *name, const double *s1, const int64_t *ids, int64_t n);

/* What one analysis did. */
typedef struct valve_fea_outcome {
    bool ran;                 /* ccx was started */
    bool converged;           /* to the full load */
    int n_increments, n_cutbacks;
    double load_fraction, seconds;
    valve_fea_stress wall, leaflets;   /* converged: the wall's and all three leaflets' */
    bool reused;              /* --resume: an earlier run of the same deck, kept */
    bool retried;             /* the first run's hand-over from the pre-step failed: these
                                 results are the run again with the pre-step held */
    double prestep_hold;      /* s: the hold of the run these results are from */
    char message[1100];       /* why not, when it did not converge or was refused */
} valve_fea_outcome;

/* The analysis of one mesh into `out` (cmd_fea.c: deck, ccx, stress report, .vtu). Returns
 * the exit status; *o (may be NULL) gets the outcome. */
int valve_fea_analyse(hg_mesh *m, const char *src, const char *out, const char *job, const valve_fea_params *fp,
                      double time_limit, bool no_run, valve_fea_outcome *o);

/* The deck valve_fea_analyse writes and runs for m (which gains the FE surfaces), at `deck`;
 * refused (-1, hg_error) like there when m has an inverted element. */
int valve_fea_deck(hg_mesh *m, const valve_fea_params *fp, const char *deck);

/* The meshes paths[0..n) (.inp / .vtu) each into out/<name>/ (name: the file name without its
 * extension; names must differ), `jobs` analyses at a time in child processes with
 * OMP_NUM_THREADS=1 for ccx (each child's output in out/<name>/fea.log); then
 *   out/summary.csv, out/summary.md  per case: converged, increments, cut-backs, load
 *                                    fraction, time, wall and leaflet max / p99 / mean of the
 *                                    maximum principal stress (kPa), or why it failed
 *   out/stress.png                   per case the leaflets seen from the aorta and the wall
 *                                    from the side, coloured by maximum principal stress
 * Returns 0 when every case converged, 1 otherwise (the summary names the failures).
 * no_run: each case's deck only (DIR/NAME/JOB.inp), no ccx, no summary; 0 when all were written.
 * resume: a case whose earlier run in out/<name>/ converged on exactly the deck it would run
 * now (compared byte for byte: nodes, elements, loads, contact, materials) is kept as it is,
 * so a test set's analyses can span sessions; every other case runs again. */
int valve_fea_batch(const char *const *paths, int n, const char *out, const char *job, const valve_fea_params *fp,
                    double time_limit, int jobs, bool no_run, bool resume);

#endif
