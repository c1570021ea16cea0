/* Training (cmd_train.c), callable from other commands (the demo, the experiment). */
#ifndef VALVE_TRAIN_H
#define VALVE_TRAIN_H
#include <stdbool.h>
#include <stdint.h>
#include "apps/valve/config.h"

/* Train (or, with resume, continue) the run in folder `out` on data set `data` (on the generic
 * trainer, nn/trainer.h). Returns the
 * exit status (0, or 1 after printing the problem). A step is one global batch of
 * cfg->global_batch samples (0: one per process); under MPI (dist.h) this is a collective
 * call of every rank, which return the same status (rank 0 writes the run folder). */
int valve_train(const valve_config *cfg, const char *data, const char *out, bool resume, bool quiet);
/* The same, handing back a malloc'd copy of this process's final parameters (the flat store:
 * *params_out of *numel_out float32 values, NULL on failure): tests/test_app_mpi.c compares
 * the ranks' weights. */
int valve_train_keep(const valve_config *cfg, const char *data, const char *out, bool resume, bool quiet,
                     float **params_out, int64_t *numel_out);
int cmd_train(int argc, char **argv);
int cmd_demo(int argc, char **argv);  /* cmd_demo.c: the whole pipeline on synthetic data */

#endif
