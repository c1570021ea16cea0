/* Data-parallel training (cmd_train.c over dist.h) at a tiny scale: 32^3 phantoms made
 * in-process, U-Net base 2, global batches of G samples.
 *
 * The same tests run in both builds. In the plain build (make test) the job is one process:
 * they check the global batch itself (gradient accumulation, the partial last batch, resume
 * bit for bit). Built with make MPI=1 and run by tests/run_mpi_tests.sh under
 * `mpirun --oversubscribe -np 2`, every test is collective: (a) all ranks end with the same
 * weights bit for bit, (b) equal within float tolerance to rank 0 training alone (the
 * single-process path, valve_dist_set_local) with the same global batch and seed, (c) resume
 * under MPI continues bit for bit. Verdicts are reduced over the ranks before any assertion,
 * so a failure on one rank fails every rank instead of leaving the others in a collective. */
#include "testutil.h"
#include <math.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/dist.h"
#include "apps/valve/train.h"
#include "apps/valve/util.h"
#include "nn/checkpoint.h"
#include "test_app_tiny.h"

static char root[256], data[300];
static int rank, nproc;

/* The largest of the ranks' values: the job's verdict. */
static int64_t all_max(int64_t v) {
    if (valve_dist_allreduce_max_i64(&v, 1)) fail_msg("%s", hg_error());
    return v;
}

/* First failure on this rank, reported once every rank has been asked (collective). */
static char why[512];
static int64_t failed;
#define CHECK(cond, ...)                                                                     \
    do {                                                                                     \
        if (!(cond) && !failed++) snprintf(why, sizeof why, __VA_ARGS__);                    \
    } while (0)
static void verdict(void) {
    int64_t any = all_max(failed);
    if (!any) return;
    for (int r = 0; r < nproc; r++) { /* every rank's reason, printed by rank 0 */
        char msg[sizeof why];
        snprintf(msg, sizeof msg, "%s", failed ? why : "");
        if (valve_dist_bcast(msg, sizeof msg, r)) fail_msg("%s", hg_error());
        if (rank == 0 && *msg) print_error("rank %d: %s\n", r, msg);
    }
    fail_msg("rank %d: failed (the reasons of every rank are above)", rank);
}

static int fresh(void **state) {
    failed = 0;
    return 0;
}

static int setup(void **state) {
    if (rank == 0) snprintf(root, sizeof root, "/tmp/hg_test_mpi_%d", (int)getpid());
    if (valve_dist_bcast(root, sizeof root, 0)) return -1;
    snprintf(data, sizeof data, "%s/data", root);
    int rc = 0;
    if (rank == 0) { /* 4 train cases: batches of 3 leave a partial batch of 1 */
        const char *ph[] = {"phantoms", "--out", data, "--n", "6", "--split", "4,1,1", "--size", "32",
                            "--supersample", "1", "--label-cell", "0.5", "--seed", "11"};
        rc = cmd_phantoms(15, (char **)ph);
    }
    return (int)all_max(rc);
}

static int teardown(void **state) {
    valve_dist_barrier();
    if (rank != 0) return 0;
    char cmd[400];
    snprintf(cmd, sizeof cmd, "rm -rf %s", root);
    return system(cmd);
}

/* The shared tiny configuration (tests/test_app_tiny.h); augmentation and dropout stay on,
 * so that every sample draws from its own random stream. */
static void tiny(valve_config *c) {
    tiny_config(c, "unet", "warap");
    c->lr = 1e-3;
    c->threads = 1; /* tiny tensors: OpenMP threads cost more than they give (and ranks share the cores) */
}

static void test_dist_collectives(void **state) {
    int n = valve_dist_size();
    float f[3] = {(float)(rank + 1), 1, (float)(-2 * rank)}, g[3];
    double d[2] = {0.5 * rank, 1e300};
    OK_INT(valve_dist_allreduce_sum(f, g, 3, HG_F32)); /* out of place */
    OK_INT(valve_dist_allreduce_sum(f, f, 3, HG_F32)); /* in place */
    OK_INT(valve_dist_allreduce_sum(d, d, 2, HG_F64));
    CHECK(g[0] == n * (n + 1) / 2 && g[1] == n && g[2] == -n * (n - 1), "f32 sums %g %g %g", g[0], g[1], g[2]);
    CHECK(!memcmp(f, g, sizeof f), "in place and out of place sums differ");
    CHECK(d[0] == 0.25 * n * (n - 1) && d[1] == n * 1e300, "f64 sums %g %g", d[0], d[1]);
    int64_t mx[2] = {rank, -rank}, mn[2] = {rank, -rank};
    OK_INT(valve_dist_allreduce_max_i64(mx, 2));
    OK_INT(valve_dist_allreduce_min_i64(mn, 2));
    CHECK(mx[0] == n - 1 && mx[1] == 0 && mn[0] == 0 && mn[1] == 1 - n, "max %lld %lld min %lld %lld",
          (long long)mx[0], (long long)mx[1], (long long)mn[0], (long long)mn[1]);
    char word[8] = "";
    if (rank == 0) strcpy(word, "valve");
    OK_INT(valve_dist_bcast(word, sizeof word, 0));
    CHECK(!strcmp(word, "valve"), "broadcast gave '%s'", word);
    CHECK(valve_dist_allreduce_sum(mx, mx, 2, (hg_dtype)7) == -1 && strstr(hg_error(), "dtype"),
          "a bad dtype was not refused: %s", hg_error());
    /* a job of one, on every rank at once (no collective can be pending) */
    valve_dist_set_local(true);
    float one = (float)(rank + 1);
    int r1 = valve_dist_rank(), n1 = valve_dist_size(), rc = valve_dist_allreduce_sum(&one, &one, 1, HG_F32);
    valve_dist_set_local(false);
    CHECK(r1 == 0 && n1 == 1 && rc == 0 && one == rank + 1, "local mode: rank %d size %d sum %g", r1, n1, one);
    CHECK(valve_dist_size() == n && valve_dist_rank() == rank, "local mode was not left");
    /* a nested init/finalize (cmd_train's, inside this test's) keeps the job's communicator */
    OK_INT(valve_dist_init(NULL, NULL));
    valve_dist_finalize();
    double ones = 1;
    OK_INT(valve_dist_allreduce_sum(&ones, &ones, 1, HG_F64));
    CHECK(valve_dist_size() == n && ones == n, "a nested finalize ended the job's communicator");
    verdict();
}

/* Rows of a log.csv, and the number of '+' (batch members after the first) in row `row`'s case. */
static int log_rows(const char *run, int row, int *plus) {
    char p[600];
    snprintf(p, sizeof p, "%s/log.csv", run);
    char *txt = valve_read_text(p);
    if (!txt) return -1;
    int rows = 0;
    *plus = -1;
    for (char *line = txt; *line; rows++) {
        char *end = strchr(line, '\n');
        if (!end) break;
        if (rows == row) {
            char *cs = strchr(strchr(line, ',') + 1, ',') + 1; /* step,epoch,case */
            *plus = 0;
            for (char *q = cs; *q != ','; q++) *plus += *q == '+';
        }
        line = end + 1;
    }
    free(txt);
    return rows - 1;
}

/* The loss of step `step` in a run's log. */
static double logged_loss(const char *run, int step) {
    char p[600];
    snprintf(p, sizeof p, "%s/log.csv", run);
    char *txt = valve_read_text(p), *line = txt;
    double v = NAN;
    for (int r = 0; line && r < step; r++) line = strchr(line, '\n') ? strchr(line, '\n') + 1 : NULL;
    if (line && *line) {
        char *f = line;
        for (int k = 0; k < 3 && f; k++) f = strchr(f, ',') ? strchr(f, ',') + 1 : NULL;
        if (f) v = strtod(f, NULL);
    }
    free(txt);
    return v;
}

/* A stop and a resume give the uninterrupted run's weights bit for bit, with batches of 3 over
 * 4 cases (a full batch, then a partial one, every epoch). Under MPI the ranks split them. */
static void test_global_batch_resume_is_bit_exact(void **state) {
    valve_config cfg;
    tiny(&cfg);
    cfg.global_batch = 3;
    cfg.max_steps = 4;
    cfg.checkpoint_every = 1;
    char full[400], part[400];
    snprintf(full, sizeof full, "%s/full", root);
    snprintf(part, sizeof part, "%s/part", root);
    float *wf = NULL, *wp = NULL;
    int64_t nf = 0, np = 0;
    CHECK(valve_train_keep(&cfg, data, full, false, true, &wf, &nf) == 0, "full run failed");
    cfg.max_steps = 3;
    CHECK(valve_train(&cfg, data, part, false, true) == 0, "first part failed");
    cfg.max_steps = 4;
    CHECK(valve_train_keep(&cfg, data, part, true, true, &wp, &np) == 0, "resumed part failed");
    CHECK(wf && wp && nf == np && nf > 0 && !memcmp(wf, wp, (size_t)nf * sizeof(float)),
          "resumed weights differ from the uninterrupted run's");
    if (rank == 0) {
        int plus1, plus2, plus3;
        CHECK(log_rows(full, 1, &plus1) == 4 && log_rows(full, 2, &plus2) == 4 && log_rows(full, 3, &plus3) == 4,
              "full log: not 4 rows");
        CHECK(plus1 == 2 && plus2 == 0 && plus3 == 2, "batch sizes in the log: %d %d %d (3 1 3 expected)", plus1 + 1,
              plus2 + 1, plus3 + 1);
        int plus;
        CHECK(log_rows(part, 1, &plus) == 4, "resumed log: not 4 rows");
        for (int s = 1; s <= 4; s++)
            CHECK(logged_loss(full, s) == logged_loss(part, s), "step %d: loss %.9g vs %.9g after resume", s,
                  logged_loss(full, s), logged_loss(part, s));
    }
    /* a global batch larger than one sample changes the run (the setting is used) */
    cfg.global_batch = nproc;
    cfg.max_steps = 1;
    char single[400];
    snprintf(single, sizeof single, "%s/g%d", root, nproc);
    float *w1 = NULL;
    int64_t n1 = 0;
    CHECK(valve_train_keep(&cfg, data, single, false, true, &w1, &n1) == 0, "run with G = N failed");
    cfg.global_batch = 3;
    snprintf(part, sizeof part, "%s/g3", root);
    float *w3 = NULL;
    CHECK(valve_train_keep(&cfg, data, part, false, true, &w3, &np) == 0, "run with G = 3 failed");
    CHECK(w1 && w3 && n1 == np && memcmp(w1, w3, (size_t)n1 * sizeof(float)), "G = %d and G = 3 gave the same step",
          nproc);
    free(w1);
    free(w3);
    free(wf);
    free(wp);
    verdict();
}

/* The job's run against rank 0 alone with the same global batch: (a) identical weights on
 * every rank, (b) the single-process weights within float tolerance, and the first step's
 * loss (same weights, same samples, same random streams) equal up to the order of the sum. */
static void test_ranks_agree_and_match_one_process(void **state) {
    for (int k = 1; k <= 2; k++) { /* G = N: a sample per rank; G = 2N: two, accumulated */
        valve_config cfg;
        tiny(&cfg);
        cfg.global_batch = k * nproc;
        cfg.max_steps = k == 1 ? 3 : 1; /* see below */
        cfg.checkpoint_every = 3;
        char job[400], one[400];
        snprintf(job, sizeof job, "%s/job_g%d", root, cfg.global_batch);
        snprintf(one, sizeof one, "%s/one_g%d", root, cfg.global_batch);
        float *w = NULL, *w0 = NULL;
        int64_t n = 0, n0 = 0;
        CHECK(valve_train_keep(&cfg, data, job, false, true, &w, &n) == 0, "G = %d: the job's run failed",
              cfg.global_batch);
        /* (a) rank 0's weights against every rank's, bit for bit */
        int64_t numel = all_max(n);
        float *ref = calloc((size_t)numel + 1, sizeof(float));
        if (rank == 0 && w) memcpy(ref, w, (size_t)n * sizeof(float));
        OK_INT(valve_dist_bcast(ref, numel * (int64_t)sizeof(float), 0));
        CHECK(w && n == numel && !memcmp(ref, w, (size_t)n * sizeof(float)),
              "G = %d: rank %d's weights differ from rank 0's", cfg.global_batch, rank);
        /* (b) rank 0 alone: the single-process path with the same global batch */
        if (rank == 0) {
            valve_dist_set_local(true);
            CHECK(valve_train_keep(&cfg, data, one, false, true, &w0, &n0) == 0, "G = %d: the single-process run failed",
                  cfg.global_batch);
            valve_dist_set_local(false);
            double max_diff = 0, max_w = 0;
            int64_t far = 0; /* weights farther apart than 1e-3 lr */
            for (int64_t i = 0; w0 && i < n0 && n0 == n; i++) {
                double d = fabs((double)w0[i] - w[i]);
                max_diff = fmax(max_diff, d);
                max_w = fmax(max_w, fabs((double)w0[i]));
                far += d > 1e-3 * cfg.lr;
            }
            print_message("G = %d over %d process(es) vs one, %lld steps: max |w - w1| = %.3g (max |w| %.3g, lr %g), "
                          "%lld of %lld weights differ by more than 1e-3 lr\n", cfg.global_batch, nproc,
                          (long long)cfg.max_steps, max_diff, max_w, cfg.lr, (long long)far, (long long)n);
            CHECK(w0 && n0 == n, "G = %d: the single-process run gave no weights", cfg.global_batch);
            if (k == 1) /* one sample per rank: both sum g_0 + g_1 + ... (as MPI's) */
                CHECK(max_diff <= 1e-3 * cfg.lr, "G = %d: single-process weights differ by %.3g", cfg.global_batch,
                      max_diff);
            else /* per-rank sums first: another order of the sum, so rounding differs. Adam divides by
                  * |g|, so a weight whose gradient vanishes (|g| ~ eps) may step differently; the rest
                  * agree to rounding. (One step only: from the second on, the Chamfer's nearest
                  * neighbours of points moved by rounding switch, and the runs part as chaotically
                  * as two runs on different machines would: 21% of the weights farther apart than
                  * 1e-3 lr after step 2, docs/mpi.md.) */
                CHECK(far <= n / 1000 && max_diff <= 0.1 * cfg.lr,
                      "G = %d: %lld weights differ from the single-process run's by more than %g (max %.3g)",
                      cfg.global_batch, (long long)far, 1e-3 * cfg.lr, max_diff);
            for (int st = 1; st <= cfg.max_steps; st++) { /* the same samples, streams and (nearly) weights */
                double l_job = logged_loss(job, st), l_one = logged_loss(one, st);
                CHECK(fabs(l_job - l_one) <= 1e-7 * fabs(l_one), "G = %d, step %d: loss %.9g (job) vs %.9g (one process)",
                      cfg.global_batch, st, l_job, l_one);
            }
        }
        free(ref);
        free(w);
        free(w0);
    }
    verdict();
}

/* global_batch 0 means one sample per process; fewer samples than processes is refused. */
static void test_global_batch_setting(void **state) {
    valve_config cfg;
    tiny(&cfg);
    cfg.max_steps = 1;
    char run[400], p[500];
    snprintf(run, sizeof run, "%s/g0", root);
    CHECK(valve_train(&cfg, data, run, false, true) == 0, "global_batch 0 run failed");
    if (rank == 0) {
        snprintf(p, sizeof p, "%s/config.json", run);
        valve_config back;
        valve_config_defaults(&back);
        CHECK(valve_config_load(&back, p) == 0 && back.global_batch == nproc, "config.json: global_batch %d, not %d",
              back.global_batch, nproc);
    }
    if (nproc > 1) {
        cfg.global_batch = nproc - 1;
        snprintf(run, sizeof run, "%s/too_small", root);
        CHECK(valve_train(&cfg, data, run, false, true) == CLI_FAIL, "global_batch < processes was accepted");
    }
    verdict();
}

int main(int argc, char **argv) {
    char xml[128] = "";
    if (valve_dist_init(&argc, &argv)) {
        fprintf(stderr, "test_app_mpi: %s\n", hg_error());
        return 1;
    }
    rank = valve_dist_rank();
    nproc = valve_dist_size();
    if (rank != 0) { /* one report (rank 0's): the others' cmocka output goes nowhere, their errors reach
                      * rank 0 through verdict() and valve train's messages stay on stderr */
        snprintf(xml, sizeof xml, "/tmp/hg_test_mpi_rank%d_%d.xml", rank, (int)getpid());
        unlink(xml);
        setenv("CMOCKA_XML_FILE", xml, 1); /* (cmocka writes stderr when the file exists) */
        cmocka_set_message_output(CM_OUTPUT_XML);
    }
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_dist_collectives, fresh),
        cmocka_unit_test_setup(test_global_batch_resume_is_bit_exact, fresh),
        cmocka_unit_test_setup(test_ranks_agree_and_match_one_process, fresh),
        cmocka_unit_test_setup(test_global_batch_setting, fresh),
    };
    int rc = cmocka_run_group_tests_name("app_mpi", tests, setup, teardown);
    if (*xml) unlink(xml);
    valve_dist_finalize();
    return rc;
}
