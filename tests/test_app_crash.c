/* Crash safety of `valve train`: the process is killed with SIGKILL (no handler, no cleanup)
 *   (1) inside a checkpoint write: under strace, every rename is held for 3 s, so once
 *       RUN/last.safetensors.tmp is there beside an earlier last.safetensors the process is
 *       between writing the new checkpoint and renaming it into place; the leftover .tmp is
 *       then also cut in half, as a kill in the middle of the write would leave it;
 *   (2) in the middle of a training step (after the first checkpoint, before the second);
 * and each time
 *   (a) the last complete checkpoint is intact (strictly valid safetensors, hexgrad format,
 *       the step it was written at) and loadable (`--resume` loads it);
 *   (b) the resumed run ends with every tensor (weights, Adam moments) and the generator state
 *       bit-identical to an uninterrupted run with the same seed, and leaves no *.tmp behind.
 * Runs bin/valve (bin/valve-san when HG_BUILD_DIR is the sanitizer build) as a child. */
#include "testutil.h"
#include "test_sys.h"
#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include "nn/checkpoint.h"

#define STEPS "3"
static char root[256], data[300], valve[64];
static const char *tiny[] = {"--image-size", "32", "--base-filters", "2", "--sigma", "4", "--squarings", "3",
                             "--points-wall", "400", "--points-leaflet", "150", "--seed", "5",
                             "--checkpoint-every", "1", "--max-steps", STEPS, "--quiet"};
enum { N_TINY = sizeof tiny / sizeof tiny[0] };

static bool exists(const char *p) {
    struct stat st;
    return stat(p, &st) == 0;
}

static void sleep_ms(int ms) {
    struct timespec t = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

/* Start argv in its own process group (so one kill reaches strace and valve), output to log. */
static pid_t spawn(const char *const *argv, const char *log) {
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        setpgid(0, 0);
        int fd = open(log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd >= 0) { dup2(fd, 1); dup2(fd, 2); close(fd); }
        execvp(argv[0], (char *const *)argv);
        _exit(127);
    }
    setpgid(pid, pid);
    return pid;
}

static int wait_status(pid_t pid) {
    int st;
    assert_int_equal(waitpid(pid, &st, 0), pid);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

static void kill_group(pid_t pid) {
    kill(-pid, SIGKILL);
    kill(pid, SIGKILL);
    wait_status(pid);
    sleep_ms(50); /* the grandchild (valve under strace) dies with its group */
}

static void show_log(const char *log) {
    test_sh("tail -5 '%s' >&2", log);
}

/* `valve train --data DATA --out RUN [--resume] tiny...`, optionally under strace holding
 * every rename for 3 s. Returns the child. */
static pid_t start_train(const char *run, bool resume, bool slow_rename, const char *log) {
    const char *argv[64];
    int n = 0;
    if (slow_rename) {
        static const char *st[] = {"strace", "-f", "-o", "/dev/null", "-e", "trace=rename,renameat,renameat2",
                                   "-e", "inject=rename,renameat,renameat2:delay_enter=3000000"};
        for (size_t i = 0; i < sizeof st / sizeof st[0]; i++) argv[n++] = st[i];
    }
    argv[n++] = valve, argv[n++] = "train", argv[n++] = "--data", argv[n++] = data, argv[n++] = "--out", argv[n++] = run;
    if (resume) argv[n++] = "--resume";
    for (int i = 0; i < N_TINY; i++) argv[n++] = tiny[i];
    argv[n] = NULL;
    return spawn(argv, log);
}

static void run_to_end(const char *run, bool resume) {
    char log[1000];
    snprintf(log, sizeof log, "%s.log", run);
    int rc = wait_status(start_train(run, resume, false, log));
    if (rc) { show_log(log); fail_msg("valve train --out %s%s exited with %d", run, resume ? " --resume" : "", rc); }
}

/* (a): p is a complete checkpoint written after step `step`. */
static void assert_intact(const char *p, const char *step) {
    hg_clear_error();
    hg_st_file *f = hg_st_read(p);
    if (!f) fail_msg("the last checkpoint is not intact: %s", hg_error());
    const char *fmt = hg_st_meta_get(f, "format"), *s = hg_st_meta_get(f, "step");
    if (!fmt || strcmp(fmt, "hexgrad-checkpoint-1")) fail_msg("%s: format %s", p, fmt ? fmt : "(none)");
    if (!s || strcmp(s, step)) fail_msg("%s: written at step %s, expected %s", p, s ? s : "(none)", step);
    assert_true(f->n_tensors > 10);
    hg_st_free(f);
}

/* (b): every tensor and the generator state of a equal b's, byte for byte. */
static void assert_same_state(const char *a, const char *b) {
    hg_st_file *fa = OK_PTR(hg_st_read(a)), *fb = OK_PTR(hg_st_read(b));
    assert_int_equal(fa->n_tensors, fb->n_tensors);
    for (int i = 0; i < fa->n_tensors; i++) {
        const hg_st_tensor *ta = &fa->tensors[i], *tb = hg_st_find(fb, ta->name);
        if (!tb) fail_msg("%s lacks %s", b, ta->name);
        assert_int_equal(ta->end - ta->begin, tb->end - tb->begin);
        if (memcmp(ta->data, tb->data, ta->end - ta->begin)) fail_msg("%s differs between %s and %s", ta->name, a, b);
    }
    const char *keys[] = {"adam.step", "step"}; /* (the run derives its streams from seed + step) */
    for (int k = 0; k < 2; k++) {
        const char *va = hg_st_meta_get(fa, keys[k]), *vb = hg_st_meta_get(fb, keys[k]);
        if (!va || !vb || strcmp(va, vb)) fail_msg("metadata %s: %s vs %s", keys[k], va ? va : "-", vb ? vb : "-");
    }
    hg_st_free(fa);
    hg_st_free(fb);
}

/* The resumed log.csv has the uninterrupted run's rows (the rows of steps after the last
 * checkpoint are dropped on resume and redone): equal but for the last column, seconds. */
static void assert_same_log(const char *run_a, const char *run_b) {
    char pa[450], pb[450], la[1024], lb[1024];
    snprintf(pa, sizeof pa, "%s/log.csv", run_a);
    snprintf(pb, sizeof pb, "%s/log.csv", run_b);
    FILE *fa = fopen(pa, "r"), *fb = fopen(pb, "r");
    assert_non_null(fa);
    assert_non_null(fb);
    int rows = 0;
    for (;;) {
        char *ra = fgets(la, sizeof la, fa), *rb = fgets(lb, sizeof lb, fb);
        if (!ra || !rb) {
            if (ra || rb) fail_msg("%s and %s have different numbers of rows", pa, pb);
            break;
        }
        char *ca = strrchr(la, ','), *cb = strrchr(lb, ',');
        if (ca) *ca = 0;
        if (cb) *cb = 0;
        if (strcmp(la, lb)) fail_msg("log rows differ:\n  %s\n  %s", la, lb);
        rows++;
    }
    fclose(fa);
    fclose(fb);
    assert_int_equal(rows, 1 + atoi(STEPS));
}

static void assert_no_tmp(const char *dir) {
    DIR *d = opendir(dir);
    assert_non_null(d);
    struct dirent *e;
    while ((e = readdir(d))) {
        size_t n = strlen(e->d_name);
        if (n >= 4 && !strcmp(e->d_name + n - 4, ".tmp")) fail_msg("%s/%s left behind", dir, e->d_name);
    }
    closedir(d);
}

static int setup(void **state) {
    const char *b = getenv("HG_BUILD_DIR");
    snprintf(valve, sizeof valve, "%s", b && strstr(b, "san") ? "bin/valve-san" : "bin/valve");
    if (!exists(valve)) { fprintf(stderr, "%s is not built\n", valve); return -1; }
    snprintf(root, sizeof root, "/tmp/hg_test_crash_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    char log[400];
    snprintf(log, sizeof log, "%s.phantoms.log", root);
    const char *ph[] = {valve, "phantoms", "--out", data, "--n", "2", "--split", "1,1,0", "--size", "32",
                        "--supersample", "1", "--label-cell", "0.5", "--seed", "11", NULL};
    if (mkdir(root, 0755) || wait_status(spawn(ph, log))) { show_log(log); return -1; }
    /* the reference: an uninterrupted run */
    char ref[300], ref_log[320];
    snprintf(ref, sizeof ref, "%s/ref", root);
    snprintf(ref_log, sizeof ref_log, "%s.log", ref);
    if (wait_status(start_train(ref, false, false, ref_log))) { show_log(ref_log); return -1; }
    return 0;
}

static int teardown(void **state) {
    return test_sh("rm -rf '%s' '%s'.*log", root, root);
}

/* (1) SIGKILL between writing last.safetensors.tmp (step 2) and renaming it. */
static void test_kill_in_checkpoint_write(void **state) {
    char run[400], last[450], tmp[460], ref[450], log[450], ref_run[300];
    snprintf(ref_run, sizeof ref_run, "%s/ref", root);
    snprintf(run, sizeof run, "%s/in_write", root);
    snprintf(last, sizeof last, "%s/last.safetensors", run);
    snprintf(tmp, sizeof tmp, "%s.tmp", last);
    snprintf(ref, sizeof ref, "%s/ref/last.safetensors", root);
    snprintf(log, sizeof log, "%s.log", run);
    pid_t pid = start_train(run, false, true, log);
    bool caught = false;
    for (int t = 0; t < 6000 && !caught; t++) { /* up to 5 min under the sanitizers */
        if (waitpid(pid, NULL, WNOHANG) == pid) { show_log(log); fail_msg("the run ended before it was killed"); }
        caught = exists(last) && exists(tmp);
        if (!caught) sleep_ms(50);
    }
    if (!caught) { kill_group(pid); fail_msg("no second checkpoint write seen"); }
    sleep_ms(300); /* well inside the 3 s the rename is held */
    kill_group(pid);
    assert_true(exists(tmp));
    assert_intact(last, "1");
    /* what a kill in the middle of the write leaves: a cut .tmp */
    struct stat st;
    assert_int_equal(stat(tmp, &st), 0);
    assert_int_equal(truncate(tmp, st.st_size / 2), 0);
    assert_intact(last, "1");
    run_to_end(run, true);
    assert_intact(last, STEPS);
    assert_same_state(last, ref);
    assert_same_log(run, ref_run);
    assert_no_tmp(run);
}

/* (2) SIGKILL in the middle of step 2 (the checkpoint of step 1 complete). */
static void test_kill_in_step(void **state) {
    char run[400], last[450], tmp[460], ref[450], log[450], ref_run[300];
    snprintf(ref_run, sizeof ref_run, "%s/ref", root);
    snprintf(run, sizeof run, "%s/in_step", root);
    snprintf(last, sizeof last, "%s/last.safetensors", run);
    snprintf(tmp, sizeof tmp, "%s.tmp", last);
    snprintf(ref, sizeof ref, "%s/ref/last.safetensors", root);
    snprintf(log, sizeof log, "%s.log", run);
    pid_t pid = start_train(run, false, false, log);
    bool caught = false;
    for (int t = 0; t < 30000 && !caught; t++) {
        if (waitpid(pid, NULL, WNOHANG) == pid) { show_log(log); fail_msg("the run ended before it was killed"); }
        caught = exists(last) && !exists(tmp);
        if (!caught) sleep_ms(10);
    }
    if (!caught) { kill_group(pid); fail_msg("no first checkpoint seen"); }
    /* The first checkpoint is in place, so the run is in step 2 (a tiny step takes about a
     * tenth of a second): kill it there. Whatever checkpoint is the last complete one when the
     * kill lands (step 1, or step 2 on a fast machine) must be intact and not the last step. */
    hg_st_file *f = hg_st_read(last);
    const char *s = f ? hg_st_meta_get(f, "step") : NULL;
    bool first = s && !strcmp(s, "1");
    hg_st_free(f);
    if (!first) { kill_group(pid); fail_msg("expected the checkpoint of step 1"); }
    sleep_ms(30);
    kill_group(pid);
    f = hg_st_read(last);
    char at[32] = "?";
    if (f && hg_st_meta_get(f, "step")) snprintf(at, sizeof at, "%s", hg_st_meta_get(f, "step"));
    hg_st_free(f);
    if (strtol(at, NULL, 10) >= strtol(STEPS, NULL, 10)) fail_msg("the run finished before the kill (checkpoint %s)", at);
    assert_intact(last, at);
    run_to_end(run, true);
    assert_intact(last, STEPS);
    assert_same_state(last, ref);
    assert_same_log(run, ref_run);
    assert_no_tmp(run);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_kill_in_checkpoint_write),
        cmocka_unit_test(test_kill_in_step),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
