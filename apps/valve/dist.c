/* dist.h over MPI (-DVALVE_MPI), or a job of one process. */
#include "apps/valve/dist.h"
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#ifdef VALVE_MPI
#include <mpi.h>
#endif

static bool local_only;      /* valve_dist_set_local(true): act as a job of one */

void valve_dist_set_local(bool local) { local_only = local; }
bool valve_dist_mpi_built(void) {
#ifdef VALVE_MPI
    return true;
#else
    return false;
#endif
}

#ifdef VALVE_MPI

static MPI_Comm comm = MPI_COMM_NULL;   /* MPI_COMM_WORLD's duplicate, errors returned */
static bool we_initialised;
static int users;                        /* init calls not yet finalized (nested: a test calling cmd_train) */

/* hg_fail with MPI's own words for the error code. */
static int mpi_fail(const char *call, int code) {
    char msg[MPI_MAX_ERROR_STRING];
    int len = 0;
    if (MPI_Error_string(code, msg, &len) != MPI_SUCCESS) snprintf(msg, sizeof msg, "error %d", code);
    return hg_fail("%s on rank %d of %d: %s (a process of the job died or the network failed)", call,
                   valve_dist_rank(), valve_dist_size(), msg);
}

static bool active(void) { return !local_only && comm != MPI_COMM_NULL; }

int valve_dist_init(int *argc, char ***argv) {
    if (comm != MPI_COMM_NULL) {
        users++;
        return 0;
    }
    int init = 0;
    MPI_Initialized(&init);
    if (!init) {
        int provided;
        /* OpenMP threads compute; only the main thread calls MPI. */
        if (MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided) != MPI_SUCCESS)
            return hg_fail("MPI_Init_thread failed");
        we_initialised = true;
    }
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    int rc = MPI_Comm_dup(MPI_COMM_WORLD, &comm);
    if (rc != MPI_SUCCESS) { comm = MPI_COMM_NULL; return mpi_fail("MPI_Comm_dup", rc); }
    MPI_Comm_set_errhandler(comm, MPI_ERRORS_RETURN);
    users = 1;
    return 0;
}

void valve_dist_finalize(void) {
    if (users > 1) {
        users--;
        return;
    }
    users = 0;
    if (comm != MPI_COMM_NULL) MPI_Comm_free(&comm);
    comm = MPI_COMM_NULL;
    int fin = 0;
    MPI_Finalized(&fin);
    if (we_initialised && !fin) MPI_Finalize();
    we_initialised = false;
}

int valve_dist_rank(void) {
    int r = 0;
    if (active()) MPI_Comm_rank(comm, &r);
    return r;
}

int valve_dist_size(void) {
    int n = 1;
    if (active()) MPI_Comm_size(comm, &n);
    return n;
}

enum { CHUNK = 1 << 28 };   /* elements per MPI call (counts are int) */

int valve_dist_allreduce_sum(const void *in, void *out, int64_t n, hg_dtype dtype) {
    if (dtype != HG_F32 && dtype != HG_F64) return hg_fail("allreduce: dtype must be float32 or float64");
    size_t es = dtype == HG_F32 ? sizeof(float) : sizeof(double);
    if (!active()) {
        if (in != out) memcpy(out, in, (size_t)n * es);
        return 0;
    }
    MPI_Datatype t = dtype == HG_F32 ? MPI_FLOAT : MPI_DOUBLE;
    for (int64_t at = 0; at < n; at += CHUNK) {
        int cnt = (int)(n - at < CHUNK ? n - at : CHUNK);
        char *o = (char *)out + (size_t)at * es;
        int rc = in == out ? MPI_Allreduce(MPI_IN_PLACE, o, cnt, t, MPI_SUM, comm)
                           : MPI_Allreduce((const char *)in + (size_t)at * es, o, cnt, t, MPI_SUM, comm);
        if (rc != MPI_SUCCESS) return mpi_fail("MPI_Allreduce", rc);
    }
    return 0;
}

static int allreduce_i64(int64_t *x, int n, MPI_Op op) {
    if (!active()) return 0;
    int rc = MPI_Allreduce(MPI_IN_PLACE, x, n, MPI_INT64_T, op, comm);
    return rc == MPI_SUCCESS ? 0 : mpi_fail("MPI_Allreduce", rc);
}
int valve_dist_allreduce_max_i64(int64_t *x, int n) { return allreduce_i64(x, n, MPI_MAX); }
int valve_dist_allreduce_min_i64(int64_t *x, int n) { return allreduce_i64(x, n, MPI_MIN); }

int valve_dist_bcast(void *buf, int64_t bytes, int root) {
    if (!active()) return 0;
    for (int64_t at = 0; at < bytes; at += CHUNK) {
        int cnt = (int)(bytes - at < CHUNK ? bytes - at : CHUNK);
        int rc = MPI_Bcast((char *)buf + at, cnt, MPI_BYTE, root, comm);
        if (rc != MPI_SUCCESS) return mpi_fail("MPI_Bcast", rc);
    }
    return 0;
}

int valve_dist_barrier(void) {
    if (!active()) return 0;
    int rc = MPI_Barrier(comm);
    return rc == MPI_SUCCESS ? 0 : mpi_fail("MPI_Barrier", rc);
}

_Noreturn void valve_dist_abort(int code) {
    fflush(stdout);
    fflush(stderr);
    int init = 0, fin = 0;
    MPI_Initialized(&init);
    MPI_Finalized(&fin);
    if (init && !fin) MPI_Abort(MPI_COMM_WORLD, code);
    exit(code);
}

#else /* a job of one process */

int valve_dist_init(int *argc, char ***argv) { (void)argc; (void)argv; return 0; }
void valve_dist_finalize(void) {}
int valve_dist_rank(void) { return 0; }
int valve_dist_size(void) { return 1; }

int valve_dist_allreduce_sum(const void *in, void *out, int64_t n, hg_dtype dtype) {
    if (dtype != HG_F32 && dtype != HG_F64) return hg_fail("allreduce: dtype must be float32 or float64");
    if (in != out) memcpy(out, in, (size_t)n * (dtype == HG_F32 ? sizeof(float) : sizeof(double)));
    return 0;
}
int valve_dist_allreduce_max_i64(int64_t *x, int n) { (void)x; (void)n; return 0; }
int valve_dist_allreduce_min_i64(int64_t *x, int n) { (void)x; (void)n; return 0; }
int valve_dist_bcast(void *buf, int64_t bytes, int root) { (void)buf; (void)bytes; (void)root; return 0; }
int valve_dist_barrier(void) { return 0; }
_Noreturn void valve_dist_abort(int code) {
    fflush(stdout);
    fflush(stderr);
    exit(code);
}

#endif

/* ---- the trainer's hooks (both builds) ---- */
static int comm_sum(const void *in, void *out, int64_t n, hg_dtype dtype, void *ctx) {
    return valve_dist_allreduce_sum(in, out, n, dtype);
}
static int comm_max(int64_t *x, int n, void *ctx) { return valve_dist_allreduce_max_i64(x, n); }
static int comm_bcast(void *buf, int64_t bytes, int root, void *ctx) { return valve_dist_bcast(buf, bytes, root); }
static void comm_abort(int code, void *ctx) { valve_dist_abort(code); }

const hg_train_comm *valve_dist_comm(void) {
    static hg_train_comm comm;
    comm = (hg_train_comm){valve_dist_rank(), valve_dist_size(), comm_sum, comm_max, comm_bcast, comm_abort, NULL};
    return &comm;
}
