/* tensor/atomic_file.h: exclusive temporaries, refusal of non-regular targets, output sets
 * (all renamed at commit, none on abort), temporary folders, logs, and the signal cleanup
 * (a child process killed with SIGTERM leaves no temporary, and ends the child processes it
 * registered, but not those its parent registered). */
#include "testutil.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include <dirent.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

static char dir[128];

static int setup(void **state) {
    snprintf(dir, sizeof dir, "/tmp/hg_test_atomic_XXXXXX");
    return mkdtemp(dir) ? 0 : -1;
}
static int teardown(void **state) {
    hg_remove_tree(dir);
    return 0;
}

static const char *at(const char *name) {
    static char buf[8][256];
    static int k;
    k = (k + 1) % 8;
    snprintf(buf[k], sizeof buf[k], "%s/%s", dir, name);
    return buf[k];
}

static bool exists(const char *p) {
    struct stat st;
    return lstat(p, &st) == 0;
}

static char *text_of(const char *p) {
    FILE *f = fopen(p, "r");
    if (!f) return strdup("");
    char buf[256];
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    return strdup(buf);
}

static void assert_text(const char *p, const char *want) {
    char *s = text_of(p);
    if (strcmp(s, want)) fail_msg("%s holds '%s', expected '%s'", p, s, want);
    free(s);
}

static void write_plain(const char *p, const char *s) {
    FILE *f = fopen(p, "w");
    assert_non_null(f);
    fputs(s, f);
    fclose(f);
}

static void test_exclusive_and_regular_only(void **state) {
    /* a plain write, over an old file */
    write_plain(at("a.txt"), "old");
    OK_INT(hg_write_text_atomic(at("a.txt"), "new"));
    assert_text(at("a.txt"), "new");
    assert_false(exists(at("a.txt.tmp")));
    /* a link planted at the temporary name: removed, its target untouched */
    write_plain(at("target"), "precious");
    assert_int_equal(symlink(at("target"), at("b.txt.tmp")), 0);
    OK_INT(hg_write_text_atomic(at("b.txt"), "b"));
    assert_text(at("target"), "precious");
    assert_text(at("b.txt"), "b");
    assert_false(exists(at("b.txt.tmp")));
    /* a stale temporary (a killed writer's) is replaced */
    write_plain(at("c.txt.tmp"), "half");
    OK_INT(hg_write_text_atomic(at("c.txt"), "c"));
    assert_text(at("c.txt"), "c");
    /* targets that are not regular files are refused and stay */
    assert_int_equal(symlink(at("target"), at("link")), 0);
    assert_int_equal(mkfifo(at("fifo"), 0644), 0);
    assert_int_equal(mkdir(at("folder"), 0755), 0);
    const char *kinds[3][2] = {{"link", "symbolic link"}, {"fifo", "FIFO"}, {"folder", "folder"}};
    for (int k = 0; k < 3; k++) {
        hg_clear_error();
        assert_int_equal(hg_write_text_atomic(at(kinds[k][0]), "x"), -1);
        if (!strstr(hg_error(), kinds[k][1]) || !strstr(hg_error(), "not replaced")) fail_msg("%s", hg_error());
        assert_int_equal(hg_check_replaceable(at(kinds[k][0])), -1);
    }
    struct stat st;
    assert_int_equal(lstat(at("link"), &st), 0);
    assert_true(S_ISLNK(st.st_mode));
    assert_text(at("target"), "precious");
    assert_int_equal(hg_check_replaceable(at("a.txt")), 0);
    assert_int_equal(hg_check_replaceable(at("none")), 0);
    /* logs: regular files only, appended or emptied */
    FILE *f = OK_PTR(hg_open_log(at("log.csv"), true));
    fputs("1\n", f);
    fclose(f);
    f = OK_PTR(hg_open_log(at("log.csv"), false));
    fputs("2\n", f);
    fclose(f);
    assert_text(at("log.csv"), "1\n2\n");
    assert_null(hg_open_log(at("link"), false));
    assert_null(hg_open_log(at("fifo"), false));
    assert_text(at("target"), "precious");
}

static void test_output_sets(void **state) {
    /* commit: nothing in place before, everything after */
    OK_INT(hg_outset_begin());
    assert_int_equal(hg_outset_begin(), -1); /* one at a time */
    OK_INT(hg_write_text_atomic(at("s1"), "one"));
    OK_INT(hg_write_text_atomic(at("s2"), "two"));
    assert_false(exists(at("s1")));
    assert_true(exists(at("s1.tmp")));
    hg_clear_error();
    assert_int_equal(hg_write_text_atomic(at("s1"), "again"), -1); /* the same output twice */
    assert_non_null(strstr(hg_error(), "twice"));
    OK_INT(hg_outset_commit());
    assert_text(at("s1"), "one");
    assert_text(at("s2"), "two");
    assert_false(exists(at("s1.tmp")) || exists(at("s2.tmp")));
    /* abort: none of them, and the old files stay */
    OK_INT(hg_outset_begin());
    OK_INT(hg_write_text_atomic(at("s1"), "ONE"));
    OK_INT(hg_write_text_atomic(at("s3"), "three"));
    hg_outset_abort();
    assert_text(at("s1"), "one");
    assert_false(exists(at("s3")) || exists(at("s1.tmp")) || exists(at("s3.tmp")));
    /* a target that became a FIFO before the commit: nothing of the set is renamed */
    OK_INT(hg_outset_begin());
    OK_INT(hg_write_text_atomic(at("s1"), "ONE"));
    OK_INT(hg_write_text_atomic(at("s4"), "four"));
    assert_int_equal(mkfifo(at("s4"), 0644), 0);
    assert_int_equal(hg_outset_commit(), -1);
    assert_text(at("s1"), "one");
    assert_false(exists(at("s1.tmp")) || exists(at("s4.tmp")));
    unlink(at("s4"));
    /* outside a set, the writer renames at once again */
    OK_INT(hg_write_text_atomic(at("s5"), "five"));
    assert_text(at("s5"), "five");
}

static void test_tmpdir(void **state) {
    char t[256], sub[300];
    OK_INT(hg_tmpdir_create(at("set"), t, sizeof t));
    assert_non_null(strstr(t, "set.tmp."));
    snprintf(sub, sizeof sub, "%s/case", t);
    assert_int_equal(mkdir(sub, 0755), 0);
    snprintf(sub, sizeof sub, "%s/case/f", t);
    write_plain(sub, "x");
    OK_INT(hg_tmpdir_commit(t, at("set")));
    assert_false(exists(t));
    assert_text(at("set/case/f"), "x");
    /* not over a non-empty folder; abort removes everything */
    OK_INT(hg_tmpdir_create(at("set"), t, sizeof t));
    assert_int_equal(hg_tmpdir_commit(t, at("set")), -1);
    assert_non_null(strstr(hg_error(), "not empty"));
    snprintf(sub, sizeof sub, "%s/deep", t);
    assert_int_equal(mkdir(sub, 0755), 0);
    assert_int_equal(symlink(at("target"), at("set/case/l")), 0);
    snprintf(sub, sizeof sub, "%s/deep/l", t);
    assert_int_equal(symlink(at("set"), sub), 0); /* a link to a folder: removed, not followed */
    hg_tmpdir_abort(t);
    assert_false(exists(t));
    assert_text(at("set/case/f"), "x");
}

/* A child opens a set with two files, writes a temporary folder, then is killed by SIGTERM
 * while a third file is open: none of it stays, and it died of the signal. */
static void test_sigterm_removes_temporaries(void **state) {
    int go[2];
    assert_int_equal(pipe(go), 0);
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        close(go[0]);
        char t[256];
        hg_afile a;
        if (hg_cleanup_on_signals() || hg_outset_begin() || hg_write_text_atomic(at("k1"), "1") ||
            hg_write_text_atomic(at("k2"), "2") || hg_tmpdir_create(at("kset"), t, sizeof t) ||
            hg_new_dir_register(at("knew")) || mkdir(at("knew"), 0755) || !hg_afile_open(&a, at("knew/k3"), "w"))
            _exit(3);
        fputs("partial", a.f);
        fflush(a.f);
        if (write(go[1], "x", 1) != 1) _exit(4);
        for (;;) pause();
    }
    close(go[1]);
    char c;
    assert_int_equal(read(go[0], &c, 1), 1);
    close(go[0]);
    assert_true(exists(at("k1.tmp")) && exists(at("knew/k3.tmp")));
    kill(pid, SIGTERM);
    int st;
    assert_int_equal(waitpid(pid, &st, 0), pid);
    assert_true(WIFSIGNALED(st) && WTERMSIG(st) == SIGTERM);
    const char *gone[] = {"k1", "k1.tmp", "k2", "k2.tmp", "knew"};
    for (int k = 0; k < 5; k++)
        if (exists(at(gone[k]))) fail_msg("%s is left after SIGTERM", at(gone[k]));
    DIR *d = opendir(dir);
    struct dirent *e;
    while ((e = readdir(d)))
        if (strstr(e->d_name, "kset")) fail_msg("the temporary folder %s is left after SIGTERM", e->d_name);
    closedir(d);
}

/* Whether pid (a child of ours, or an orphan we reap as subreaper) ends within 3 s; its
 * status into *st. */
static bool ends(pid_t pid, int *st) {
    for (int k = 0; k < 300; k++) {
        if (waitpid(pid, st, WNOHANG) == pid) return true;
        usleep(10000);
    }
    return false;
}

/* pid exists and is not a zombie (a killed child not yet reaped still answers kill(pid, 0)) */
static bool running(pid_t pid) {
    char path[64], buf[512];
    snprintf(path, sizeof path, "/proc/%d/stat", (int)pid);
    FILE *f = fopen(path, "r");
    if (!f) return false;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    const char *close_paren = strrchr(buf, ')');   /* "pid (comm) S ..." */
    return close_paren && close_paren[1] == ' ' && close_paren[2] != 'Z' && close_paren[2] != 'X';
}

/* P (with the cleanup) starts G in G's own process group, as fea_run_ccx starts ccx, and
 * registers it; then forks Q, which inherits P's table. SIGTERM to Q must leave G alone (not
 * Q's child); SIGTERM to P must end G. The test process is the subreaper of the orphaned G. */
static void test_sigterm_ends_registered_children(void **state) {
    assert_int_equal(prctl(PR_SET_CHILD_SUBREAPER, 1), 0);
    int go[2];
    assert_int_equal(pipe(go), 0);
    pid_t p = fork();
    assert_true(p >= 0);
    if (p == 0) {
        close(go[0]);
        if (hg_cleanup_on_signals()) _exit(3);
        pid_t g = fork();
        if (g == 0) { setpgid(0, 0); for (;;) pause(); }
        setpgid(g, g);
        if (g < 0 || hg_signal_child_add(-g, SIGKILL)) _exit(4);
        pid_t q = fork();
        if (q == 0) { for (;;) pause(); }
        pid_t ids[2] = {g, q};
        if (write(go[1], ids, sizeof ids) != sizeof ids) _exit(5);
        for (;;) pause();
    }
    close(go[1]);
    pid_t ids[2];
    assert_int_equal(read(go[0], ids, sizeof ids), (ssize_t)sizeof ids);
    close(go[0]);
    pid_t g = ids[0], q = ids[1];
    int st_p = 0, st_g = 0, st_q = 0;
    kill(q, SIGTERM);   /* Q: its inherited copy of P's table is not its own */
    usleep(300000);
    bool g_kept = running(g);
    kill(p, SIGTERM);
    bool p_ended = ends(p, &st_p), g_ended = ends(g, &st_g);
    /* whatever happened, nothing of this test outlives it (a paused P would hold the test
     * runner's output pipe open) */
    kill(p, SIGKILL);
    kill(-g, SIGKILL);
    kill(q, SIGKILL);
    ends(p, &st_p);
    ends(q, &st_q);
    ends(g, &st_g);
    assert_int_equal(prctl(PR_SET_CHILD_SUBREAPER, 0), 0);
    if (!g_kept) fail_msg("SIGTERM to a forked child ended its parent's registered child");
    assert_true(p_ended && WIFSIGNALED(st_p) && WTERMSIG(st_p) == SIGTERM);
    if (!g_ended) fail_msg("the registered child in its own process group outlived SIGTERM to its parent");
    assert_true(WIFSIGNALED(st_g) && WTERMSIG(st_g) == SIGKILL);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_exclusive_and_regular_only),
        cmocka_unit_test(test_output_sets),
        cmocka_unit_test(test_tmpdir),
        cmocka_unit_test(test_sigterm_removes_temporaries),
        cmocka_unit_test(test_sigterm_ends_registered_children),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
