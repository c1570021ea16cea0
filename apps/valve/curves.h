/* The training curves of a run folder as a figure: RUN/curves.png from RUN/log.csv (every
 * step's loss terms) and RUN/val.csv (every validation), rewritten by valve train after each
 * epoch. Left: the loss, its Chamfer term and the regularizer per step (light) and as epoch
 * means (bold), log scale; right: the validation Chamfer or loss (and the training Chamfer's
 * or loss's epoch means beside it), log scale. */
#ifndef VALVE_CURVES_H
#define VALVE_CURVES_H

/* reg: the regularizer's name for the legend (bending, geo, arap, warap; NULL: "reg");
 * best_by: what val.csv holds, "chamfer" (column val_chamfer; NULL too) or "loss" (val_loss,
 * drawn beside the training loss).
 * A missing val.csv gives an empty right panel; rows that do not parse (a line cut by a
 * crash) are skipped. Written atomically. 0 or -1 (hg_error: a missing/unreadable log.csv,
 * a header without the step, loss, chamfer and reg columns, a failed write). */
int valve_write_curves(const char *run_dir, const char *reg, const char *best_by);

#endif
