/* A thin layer over MPI for data-parallel training (docs/mpi.md), with a single-process
 * implementation when built without MPI (the plain build: no MPI header, no MPI library).
 *
 * Built with -DVALVE_MPI (make MPI=1, mpicc), the calls go to one communicator: a duplicate
 * of MPI_COMM_WORLD with MPI_ERRORS_RETURN, so that a failed collective (a rank that died, a
 * broken link) returns an error that we report, instead of aborting silently or hanging.
 * Before valve_dist_init (or without MPI) every call acts as a job of one process: rank 0 of
 * size 1, reductions are the identity, broadcasts copy nothing.
 *
 * All functions return 0, or -1 with hg_error() naming the failed call ("MPI_Allreduce:
 * ..."). A -1 from a collective means the job can no longer agree on anything: the caller
 * reports it and calls valve_dist_abort(). */
#ifndef VALVE_DIST_H
#define VALVE_DIST_H
#include <stdbool.h>
#include <stdint.h>
#include "tensor/tensor.h"
#include "nn/trainer.h"

/* MPI_Init (if MPI is built in and not yet initialised) and the job's communicator. Calls
 * nest (cmd_train inits and finalizes around its run, also when a test has already
 * initialised); a no-op without MPI. */
int valve_dist_init(int *argc, char ***argv);
/* The matching end of valve_dist_init: the last one frees the communicator, and calls
 * MPI_Finalize if valve_dist_init initialised MPI. */
void valve_dist_finalize(void);
/* This process's rank and the number of processes (0 and 1 without MPI). */
int valve_dist_rank(void);
int valve_dist_size(void);
bool valve_dist_mpi_built(void);   /* compiled with MPI */
/* Run the next collectives on this process alone (a job of one: the single-process reference
 * of tests/test_app_mpi.c) or again on the whole job. */
void valve_dist_set_local(bool local);

/* Sum of `n` elements over all ranks, into `out` on every rank (`in` == `out`: in place).
 * dtype HG_F32 or HG_F64. Large buffers go in chunks (MPI counts are int). */
int valve_dist_allreduce_sum(const void *in, void *out, int64_t n, hg_dtype dtype);
/* Maximum / minimum of n int64 values over all ranks, in place. */
int valve_dist_allreduce_max_i64(int64_t *x, int n);
int valve_dist_allreduce_min_i64(int64_t *x, int n);
/* Rank `root`'s `bytes` bytes to every rank. */
int valve_dist_bcast(void *buf, int64_t bytes, int root);
int valve_dist_barrier(void);
/* End the whole job with exit status `code` (MPI_Abort); exit(code) without MPI. */
_Noreturn void valve_dist_abort(int code);
/* The job as the generic trainer's communicator (nn/trainer.h): this process's rank and the
 * job's size as they are now (valve_dist_set_local included), the calls above as its hooks.
 * Points to one static struct, refreshed by each call. */
const hg_train_comm *valve_dist_comm(void);

#endif
