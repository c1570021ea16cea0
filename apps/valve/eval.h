/* The evaluation report (cmd_eval.c). */
#ifndef VALVE_EVAL_H
#define VALVE_EVAL_H
#include "apps/valve/metrics.h"

/* Markdown: Table 1 (mean(std) over cases x components, p-values of paired t-tests of the
 * per-case means against model 0) and a per-component table. cm[m][i]: model m, case i.
 * malloc'd. */
char *valve_eval_report(const char *const *labels, int n_models, const valve_case_metrics *const *cm, int n_cases);
int cmd_eval(int argc, char **argv);
int cmd_predict(int argc, char **argv);
/* Write NAME.inp, NAME.vtu (with quality) and, if preview, NAME.png for a prediction. */
int valve_write_prediction(const hg_mesh *m, const hg_volume *image, const char *name, bool preview);

#endif
