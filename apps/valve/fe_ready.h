/* FE-ready meshes: a predicted valve mesh repaired so that every hex's Verdict scaled
 * Jacobian reaches a threshold (hg_untangle_hex, losses/losses.h): the validity energy
 * relative to the template the mesh came from, the four base surfaces ("<comp>_base", the
 * ones the Chamfer metrics measure) sliding on the raw prediction's surface. */
#ifndef VALVE_FE_READY_H
#define VALVE_FE_READY_H
#include <stdio.h>
#include "apps/valve/dataset.h"
#include "losses/losses.h"
#include "mesh/mesh.h"

#define VALVE_MIN_QUALITY_DEFAULT 0.2

/* Does m have tpl's topology (node and element counts, element type, every hex's nodes)?
 * 0, or -1 with hg_error "NAME: ..." saying what differs. */
int valve_check_topology(const hg_mesh *m, const hg_mesh *tpl, const char *name);

/* Repair m in place against the template tpl (same topology; its node positions are the rest
 * shape). remaining (m->n_elems bytes, may be NULL) flags the elements still below
 * min_quality. Returns 0 (all reach it), 1 (some do not; m holds the best mesh found) or -1
 * (bad input: non-finite coordinates, topology, min_quality outside (0, 1); hg_error). */
int valve_untangle(hg_mesh *m, const hg_mesh *tpl, double min_quality, hg_untangle_stats *st,
                   unsigned char *remaining);
/* The same with the untangler's options o (o->quality NULL: the scaled Jacobian). */
int valve_untangle_with(hg_mesh *m, const hg_mesh *tpl, const hg_untangle_opts *o, hg_untangle_stats *st,
                        unsigned char *remaining);

/* One line: "NAME: worst scaled Jacobian raw R -> written W, inverted elements A -> B, node
 * shift mean M / max X mm (N nodes moved), T s". */
void valve_untangle_print(FILE *f, const char *name, const hg_untangle_stats *st);
/* When some elements stay below the threshold: one line naming them (file id, component,
 * scaled Jacobian; the first 20). Nothing otherwise. */
void valve_untangle_print_remaining(FILE *f, const char *name, const hg_mesh *m, double min_quality,
                                    const hg_untangle_stats *st, const unsigned char *remaining);

/* valve predict's (and valve untangle's) last step on a mesh (cmd: the subcommand, name: the
 * image or mesh, for messages): raw = true
 * prints its worst scaled Jacobian and inverted elements and leaves it; otherwise
 * valve_untangle with the report line on stdout and, if elements remain, their line on
 * stderr. Returns 0, 1 (elements remain; m is the best mesh) or -1 (hg_error names `name`). */
int valve_make_fe_ready(hg_mesh *m, const hg_mesh *tpl, const char *cmd, const char *name, double min_quality, bool raw);

int cmd_untangle(int argc, char **argv);   /* cmd_untangle.c */

/* The rest shape of the validity energy in training (valve_loss): the closed template in the
 * voxel frame, 14 tets per hex (hg_hex_validity_tets), in arena a. NULL + hg_error. */
struct valve_templates;
hg_tet_rest *valve_validity_rest(hg_arena *a, const struct valve_templates *t);

/* ---- valve eval: what the FE-ready step does to a model's predictions ------------------- */
typedef struct valve_fe_case {
    double worst_raw, worst_written;        /* lowest scaled Jacobian (degenerate: -1) */
    int64_t inverted_raw, inverted_written; /* elements with scaled Jacobian <= 0 */
    int64_t remaining;                      /* elements left below min_quality */
    double mean_shift, max_shift, seconds;  /* node shift (mm), untangling time */
} valve_fe_case;

/* The worst scaled Jacobian of m and its inverted elements (<= 0, degenerate included). */
double valve_worst_scaled_jacobian(const hg_mesh *m, int64_t *inverted);
/* pred: in the raw prediction, out the written (FE-ready) mesh; fills *out. 0, or -1 on
 * bad input (hg_error); elements that cannot be made valid are counted, not an error. */
int valve_fe_case_compute(hg_mesh *pred, const hg_mesh *tpl, double min_quality, valve_fe_case *out);
/* Markdown: per model, raw and written: worst scaled Jacobian per case mean(std) and min,
 * cases with an inverted element (the FEA pre-check refuses them), cases with an element
 * below min_quality; the Chamfer change the
 * step costs (CD written - raw, mean(std), max, paired t-test of the per-case CD), the node
 * shifts and the time. cd_raw[m][i], cd_written[m][i]: case i's CD (mean over components).
 * malloc'd. */
char *valve_fe_report(const char *const *labels, int n_models, const valve_fe_case *const *fe,
                      const double *const *cd_raw, const double *const *cd_written, int n_cases,
                      double min_quality);

/* DIR/fe_ready.csv of valve eval: one row per model with fe[m] and case (atomic). 0 or -1. */
int valve_eval_write_fe_csv(const char *path, const char *const *labels, int n_models, const valve_fe_case *const *fe,
                            const double *const *cd_raw, const double *const *cd_written, const valve_case *cases,
                            int n_cases);

/* "--min-quality" values: a number in (0, 1). false if not. */
bool valve_parse_min_quality(const char *s, double *q);

#endif
