/* Hostile names, planted files and faults against bin/valve (bin/valve-san in the sanitizer
 * build), issue 20:
 *   - names with printf conversions (a data folder "100%data%n%s", a case "c%n%n%n%n", output
 *     folders with %n/%s) through every command: they work, and nothing garbles or crashes;
 *   - an eval label with a comma and quotes stays one CSV field; a newline in a path gives a
 *     one-line message; an option without its value is a usage error;
 *   - outputs never replace a FIFO, a device, a folder or a symbolic link, and a link planted
 *     at an output's temporary name (RUN/last.safetensors.tmp) is not followed;
 *   - a full disk (a file-size limit, prlimit --fsize) leaves no output in place, for each
 *     command whose outputs are a set (prep, predict, template, eval, phantoms);
 *   - SIGTERM during predict or phantoms leaves no temporary and no partial output;
 *   - a run folder is locked (a second run names the holder's pid), a fresh run does not start
 *     over an existing one, and --resume refuses another data set, another --config, a
 *     config.json that is not the checkpoint's, and non-numeric step metadata. */
#include "testutil.h"
#include "test_sys.h"
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include "nn/checkpoint.h"

static char root[256], data[300], run_dir[300], valve[64];
static const char *tiny[] = {"--image-size", "32", "--base-filters", "2", "--sigma", "4", "--squarings", "3",
                             "--points-wall", "400", "--points-leaflet", "150", "--seed", "5",
                             "--checkpoint-every", "1", "--quiet", NULL};

/* ---- processes --------------------------------------------------------------------------- */

/* Start argv (NULL-terminated) in its own process group, stdout to /dev/null, stderr to err. */
static char last_err[4096];

/* Run valve with the arguments (NULL-terminated; `pre` programs such as prlimit first) and
 * return its status; its stderr is in last_err. Any sanitizer report fails the test. */
static int valve_run_v(const char *const *pre, const char *const *args) {
    const char *argv[80];
    int n = 0;
    for (int i = 0; pre && pre[i]; i++) argv[n++] = pre[i];
    argv[n++] = valve;
    for (int i = 0; args[i]; i++) argv[n++] = args[i];
    argv[n] = NULL;
    char err[400];
    snprintf(err, sizeof err, "%s/stderr", root);
    int rc = test_run(argv, err);
    char *s = test_slurp_text(err);
    snprintf(last_err, sizeof last_err, "%s", s);
    free(s);
    if (strstr(last_err, "Sanitizer") || strstr(last_err, "runtime error")) fail_msg("sanitizer report:\n%s", last_err);
    return rc;
}
#define VALVE(...) valve_run_v(NULL, (const char *const[]){__VA_ARGS__, NULL})
#define VALVE_OK(...)                                                                    \
    do {                                                                                 \
        int rc_ = VALVE(__VA_ARGS__);                                                    \
        if (rc_) fail_msg("exit %d: %s", rc_, last_err);                                 \
    } while (0)

static int n_lines(const char *s) {
    int n = 0;
    for (; *s; s++) n += *s == '\n';
    return n;
}

/* A failure with exactly one line on stderr that contains `what`. */
static void assert_one_line(int rc, int want_rc, const char *what) {
    if (rc != want_rc) fail_msg("exit %d, expected %d: %s", rc, want_rc, last_err);
    if (n_lines(last_err) != 1) fail_msg("%d lines on stderr:\n%s", n_lines(last_err), last_err);
    if (what && !strstr(last_err, what)) fail_msg("the message does not say '%s': %s", what, last_err);
}

/* ---- files ------------------------------------------------------------------------------- */

static bool exists(const char *p) {
    struct stat st;
    return lstat(p, &st) == 0;
}

static void path_of(char *buf, size_t n, const char *dir, const char *name) {
    if ((size_t)snprintf(buf, n, "%s/%s", dir, name) >= n) fail_msg("%s/%s: path too long for the test", dir, name);
}

/* Number of entries below p (recursively), and whether any name ends in .tmp or holds ".tmp.". */
static int count_tree(const char *p, bool *has_tmp) {
    struct stat st;
    if (lstat(p, &st)) return 0;
    size_t n = strlen(p);
    if ((n > 4 && !strcmp(p + n - 4, ".tmp")) || strstr(p, ".tmp.")) *has_tmp = true;
    if (!S_ISDIR(st.st_mode)) return 1;
    DIR *d = opendir(p);
    int c = 1;
    struct dirent *e;
    while (d && (e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        char q[2000];
        snprintf(q, sizeof q, "%s/%s", p, e->d_name);
        c += count_tree(q, has_tmp);
    }
    if (d) closedir(d);
    return c;
}

/* No temporary anywhere under the work folder. */
static void assert_no_tmp(void) {
    bool tmp = false;
    count_tree(root, &tmp);
    if (tmp) {
        test_sh("find '%s' -name '*.tmp*' >&2", root);
        fail_msg("a temporary is left under %s", root);
    }
}

static long file_size(const char *p) {
    struct stat st;
    return stat(p, &st) == 0 ? (long)st.st_size : -1;
}

/* ---- setup ------------------------------------------------------------------------------- */

static int setup(void **state) {
    const char *b = getenv("HG_BUILD_DIR");
    snprintf(valve, sizeof valve, "%s", b && strstr(b, "san") ? "bin/valve-san" : "bin/valve");
    if (!exists(valve)) { fprintf(stderr, "%s is not built\n", valve); return -1; }
    snprintf(root, sizeof root, "/tmp/hg_test_hostile_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    snprintf(run_dir, sizeof run_dir, "%s/run", root);
    if (mkdir(root, 0755)) return -1;
    const char *ph[] = {valve, "phantoms", "--out", data, "--n", "2", "--split", "1,1,0", "--size", "32",
                        "--supersample", "1", "--label-cell", "0.5", "--seed", "11", NULL};
    char err[400];
    snprintf(err, sizeof err, "%s/setup.log", root);
    if (test_run(ph, err)) { fprintf(stderr, "phantoms failed\n"); return -1; }
    const char *tr[40] = {valve, "train", "--data", data, "--out", run_dir, "--max-steps", "1"};
    int n = 8;
    for (int i = 0; tiny[i]; i++) tr[n++] = tiny[i];
    tr[n] = NULL;
    if (test_run(tr, err)) { fprintf(stderr, "train failed\n"); return -1; }
    return 0;
}

static int teardown(void **state) { return test_rm_rf(root); }

/* ---- 1. printf conversions in names ------------------------------------------------------ */

static void test_percent_names(void **state) {
    char hd[400], cs[500], img[600], lm[600], p[900], q[900], r[900];
    path_of(hd, sizeof hd, root, "100%data%n%s");
    test_sh_ok("cp -r '%s' '%s'", data, hd);
    path_of(cs, sizeof cs, hd, "c%n%n%n%n");
    path_of(p, sizeof p, hd, "case_0000");
    assert_int_equal(rename(p, cs), 0);
    path_of(p, sizeof p, hd, "manifest.json");
    test_sh_ok("sed -i 's/case_0000/c%%n%%n%%n%%n/g' '%s'", p);
    path_of(img, sizeof img, cs, "image.nii.gz");
    path_of(lm, sizeof lm, cs, "landmarks.json");

    /* eval: the case name and a label with conversions, in per_case.csv */
    path_of(p, sizeof p, root, "eval%n%s");
    VALVE_OK("eval", "--data", hd, "--model", "template=%s%n", "--out", p, "--split", "all", "--points", "200");
    path_of(q, sizeof q, p, "per_case.csv");
    char *csv = test_slurp_text(q);
    if (!strstr(csv, "%s%n,c%n%n%n%n,wall,")) fail_msg("per_case.csv does not name the case and label as they are:\n%.300s", csv);
    free(csv);
    /* train and predict */
    path_of(p, sizeof p, root, "run%n%s");
    const char *tr[40] = {"train", "--data", hd, "--out", p, "--max-steps", "1"};
    int n = 7;
    for (int i = 0; tiny[i]; i++) tr[n++] = tiny[i];
    tr[n] = NULL;
    int rc = valve_run_v(NULL, tr);
    if (rc) fail_msg("train: exit %d: %s", rc, last_err);
    path_of(q, sizeof q, p, "last.safetensors");
    path_of(r, sizeof r, root, "pred%s%n");
    VALVE_OK("predict", "--checkpoint", q, "--out", r, img);
    const char *ext[3] = {"inp", "vtu", "png"};
    for (int k = 0; k < 3; k++) {
        char f[1000];
        snprintf(f, sizeof f, "%s/c%%n%%n%%n%%n.%s", r, ext[k]);
        if (!exists(f)) fail_msg("predict did not write %s", f);
    }
    /* prep, template, quality, fea, phantoms */
    path_of(p, sizeof p, root, "prep%n%s");
    assert_int_equal(mkdir(p, 0755), 0);
    path_of(q, sizeof q, p, "o%s%n.nii.gz");
    VALVE_OK("prep", img, "--landmarks", lm, "--out", q, "--size", "32");
    path_of(q, sizeof q, p, "o%s%n.transform.json");
    assert_true(exists(q));
    path_of(p, sizeof p, root, "tpl%n%s");
    VALVE_OK("template", "--out", p, "--state", "closed", "--format", "inp");
    path_of(q, sizeof q, p, "template_closed.inp");
    path_of(r, sizeof r, root, "q%n%s.csv");
    VALVE_OK("quality", q, "--csv", r);
    assert_true(file_size(r) > 0);
    path_of(r, sizeof r, root, "fea%n%s");
    VALVE_OK("fea", q, "--out", r, "--no-run");
    path_of(p, sizeof p, root, "ph%n%s");
    VALVE_OK("phantoms", "--out", p, "--n", "1", "--split", "1,0,0", "--size", "32", "--supersample", "1",
             "--label-cell", "0.5");
    path_of(q, sizeof q, p, "case_0000/image.nii.gz");
    assert_true(exists(q));
    assert_no_tmp();
}

/* ---- 2. CSV fields, control characters, options without values ---------------------------- */

/* Split one CSV record (RFC 4180) into fields; returns their number. */
static int csv_fields(const char *line, char fields[][128], int max) {
    int n = 0;
    const char *s = line;
    for (;;) {
        char *o = fields[n];
        size_t k = 0;
        if (*s == '"') {
            for (s++; *s && !(*s == '"' && s[1] != '"'); s++) {
                if (*s == '"') s++;
                if (k < 127) o[k++] = *s;
            }
            if (*s == '"') s++;
        } else {
            for (; *s && *s != ',' && *s != '\n'; s++) if (k < 127) o[k++] = *s;
        }
        o[k] = 0;
        n++;
        if (*s != ',' || n == max) break;
        s++;
    }
    return n;
}

static void test_csv_and_messages(void **state) {
    char out[400], p[500];
    path_of(out, sizeof out, root, "eval_csv");
    VALVE_OK("eval", "--data", data, "--model", "template=a,b \"q\"", "--out", out, "--split", "all", "--points", "200");
    path_of(p, sizeof p, out, "per_case.csv");
    char *csv = test_slurp_text(p), *line = csv;
    int rows = 0;
    for (char *next; *line; line = next) {
        next = strchr(line, '\n');
        next = next ? next + 1 : line + strlen(line);
        char f[10][128];
        int n = csv_fields(line, f, 10);
        if (n != 8) fail_msg("a row of %s has %d fields: %.*s", p, n, (int)(next - line), line);
        if (rows > 0 && strcmp(f[0], "a,b \"q\"")) fail_msg("label read back as '%s'", f[0]);
        rows++;
    }
    free(csv);
    assert_int_equal(rows, 1 + 2 * 5);
    /* a newline and an escape character in a path: one line, shown escaped */
    char bad[400];
    snprintf(bad, sizeof bad, "%s/no\nsuch\033[2J.inp", root);
    assert_one_line(VALVE("quality", bad), 1, "no\\nsuch\\x1b[2J.inp");
    assert_one_line(VALVE("predict", "--checkpoint", bad, "--out", bad, bad), 1, "no\\nsuch");
    /* options without their value: usage errors (exit 2) naming the option */
    assert_one_line(VALVE("train", "--data", data, "--out", out, "--config"), 2, "--config");
    assert_one_line(VALVE("train", "--data", data, "--config", "--out", out), 2, NULL);
    assert_one_line(VALVE("predict", "--checkpoint"), 2, "--checkpoint");
    assert_one_line(VALVE("eval", "--data", data, "--model"), 2, "--model");
    assert_one_line(VALVE("quality", "x.inp", "--csv"), 2, "--csv");
    path_of(p, sizeof p, root, "no\nsuch\033[2J.inp");
    test_sh("rm -rf '%s'", p);
}

/* ---- 3. special files are not replaced, planted links not followed ------------------------ */

static void assert_untouched_target(const char *target, const char *content) {
    char *s = test_slurp_text(target);
    if (strcmp(s, content)) fail_msg("%s was written through a link: '%.60s'", target, s);
    free(s);
}

static void test_special_files(void **state) {
    char dir[400], node[500], target[500], inp[600];
    path_of(dir, sizeof dir, root, "special");
    assert_int_equal(mkdir(dir, 0755), 0);
    path_of(target, sizeof target, dir, "target.txt");
    FILE *f = fopen(target, "w");
    fputs("precious\n", f);
    fclose(f);
    path_of(inp, sizeof inp, data, "case_0000/gt_mesh.inp");
    struct { const char *name; int kind; } nodes[] = {{"fifo", 0}, {"link", 1}, {"device", 2}, {"folder", 3}};
    for (int k = 0; k < 4; k++) {
        path_of(node, sizeof node, dir, nodes[k].name);
        int made = nodes[k].kind == 0 ? mkfifo(node, 0644) : nodes[k].kind == 1 ? symlink(target, node)
                 : nodes[k].kind == 2 ? mknod(node, S_IFCHR | 0644, makedev(1, 3)) : mkdir(node, 0755);
        if (made) { print_message("  (no %s: %s)\n", nodes[k].name, strerror(errno)); continue; }
        struct stat before, after;
        assert_int_equal(lstat(node, &before), 0);
        assert_one_line(VALVE("quality", inp, "--csv", node), 1, "not a regular file");
        assert_int_equal(lstat(node, &after), 0);
        if ((before.st_mode & S_IFMT) != (after.st_mode & S_IFMT) || before.st_ino != after.st_ino)
            fail_msg("%s was replaced", node);
        /* the same through another writer: template's .inp */
        char tdir[600], tfile[700];
        snprintf(tdir, sizeof tdir, "%s/tpl_%s", dir, nodes[k].name);
        assert_int_equal(mkdir(tdir, 0755), 0);
        path_of(tfile, sizeof tfile, tdir, "template_closed.inp");
        assert_int_equal(rename(node, tfile), 0);
        assert_one_line(VALVE("template", "--out", tdir, "--state", "closed", "--format", "inp"), 1, "not a regular file");
        assert_int_equal(lstat(tfile, &after), 0);
        assert_int_equal(before.st_ino, after.st_ino);
    }
    assert_untouched_target(target, "precious\n");
    /* prep whose transform JSON cannot be written (a folder of that name) leaves no image */
    char pdir[500], pimg[600], pjson[600], img[600], lm[600];
    path_of(img, sizeof img, data, "case_0000/image.nii.gz");
    path_of(lm, sizeof lm, data, "case_0000/landmarks.json");
    path_of(pdir, sizeof pdir, dir, "prep");
    assert_int_equal(mkdir(pdir, 0755), 0);
    path_of(pimg, sizeof pimg, pdir, "o.nii.gz");
    path_of(pjson, sizeof pjson, pdir, "o.transform.json");
    assert_int_equal(mkdir(pjson, 0755), 0);
    assert_one_line(VALVE("prep", img, "--landmarks", lm, "--out", pimg), 1, "not a regular file");
    assert_false(exists(pimg));
    /* a link planted at an output's temporary name is not followed */
    char tdir[500], tmpname[600];
    path_of(tdir, sizeof tdir, dir, "tpl_planted");
    assert_int_equal(mkdir(tdir, 0755), 0);
    path_of(tmpname, sizeof tmpname, tdir, "template_closed.inp.tmp");
    assert_int_equal(symlink(target, tmpname), 0);
    VALVE_OK("template", "--out", tdir, "--state", "closed", "--format", "inp");
    assert_untouched_target(target, "precious\n");
    assert_false(exists(tmpname));
    /* ... nor at RUN/last.safetensors.tmp by train --resume */
    char run2[500], ck[600];
    path_of(run2, sizeof run2, root, "run_planted");
    test_sh_ok("cp -r '%s' '%s'", run_dir, run2);
    path_of(tmpname, sizeof tmpname, run2, "last.safetensors.tmp");
    assert_int_equal(symlink(target, tmpname), 0);
    VALVE_OK("train", "--out", run2, "--resume", "--max-steps", "2", "--quiet");
    assert_untouched_target(target, "precious\n");
    path_of(ck, sizeof ck, run2, "last.safetensors");
    struct stat st;
    assert_int_equal(lstat(ck, &st), 0);
    assert_true(S_ISREG(st.st_mode));
    assert_false(exists(tmpname));
    test_sh_ok("rm -rf '%s' '%s'", dir, run2);
    assert_no_tmp();
}

/* ---- 4. a full disk leaves no output ---------------------------------------------------- */

/* The command (args) run under a file-size limit of `limit` bytes must fail with one line and
 * leave none of the outputs (and no temporary). */
static void assert_all_or_nothing(long limit, const char *const *args, const char *const *outputs) {
    char fsize[64];
    snprintf(fsize, sizeof fsize, "--fsize=%ld", limit);
    const char *pre[] = {"prlimit", fsize, NULL};
    int rc = valve_run_v(pre, args);
    if (rc != 1) fail_msg("%s under %s: exit %d, expected 1: %s", args[0], fsize, rc, last_err);
    if (n_lines(last_err) != 1) fail_msg("%s under %s: %d lines on stderr:\n%s", args[0], fsize, n_lines(last_err), last_err);
    for (int k = 0; outputs[k]; k++)
        if (exists(outputs[k])) fail_msg("%s under %s left %s (%s)", args[0], fsize, outputs[k], last_err);
    assert_no_tmp();
}

static long largest(const char *const *files) {
    long m = 0;
    for (int k = 0; files[k]; k++) {
        long s = file_size(files[k]);
        if (s < 0) fail_msg("%s was not written", files[k]);
        if (s > m) m = s;
    }
    return m;
}

static void test_disk_full(void **state) {
    char a[400], b[400], img[500], lm[500], ck[500];
    path_of(img, sizeof img, data, "case_0000/image.nii.gz");
    path_of(lm, sizeof lm, data, "case_0000/landmarks.json");
    path_of(ck, sizeof ck, run_dir, "last.safetensors");
    /* prep: the image and its transform JSON. First unlimited (the sizes), then a limit that
     * the larger file exceeds. */
    char o1[500], t1[500];
    path_of(a, sizeof a, root, "full_prep");
    assert_int_equal(mkdir(a, 0755), 0);
    path_of(o1, sizeof o1, a, "o.nii.gz");
    path_of(t1, sizeof t1, a, "o.transform.json");
    VALVE_OK("prep", img, "--landmarks", lm, "--out", o1);
    const char *prep_out[] = {o1, t1, NULL};
    long big = largest(prep_out);
    unlink(o1), unlink(t1);
    assert_all_or_nothing(big - 1, (const char *const[]){"prep", img, "--landmarks", lm, "--out", o1, NULL}, prep_out);
    assert_all_or_nothing(1000, (const char *const[]){"prep", img, "--landmarks", lm, "--out", o1, NULL}, prep_out);
    /* predict: .inp, .vtu, .png */
    path_of(a, sizeof a, root, "full_predict");
    VALVE_OK("predict", "--checkpoint", ck, "--out", a, img);
    char f[3][500];
    const char *ext[3] = {"inp", "vtu", "png"};
    for (int k = 0; k < 3; k++) snprintf(f[k], sizeof f[k], "%s/case_0000.%s", a, ext[k]);
    const char *pred_out[] = {f[0], f[1], f[2], NULL};
    big = largest(pred_out);
    test_sh_ok("rm -rf '%s'", a);
    assert_all_or_nothing(big - 1, (const char *const[]){"predict", "--checkpoint", ck, "--out", a, img, NULL},
                          (const char *const[]){a, NULL});
    /* template: the .inp and .vtu of both states */
    path_of(b, sizeof b, root, "full_template");
    VALVE_OK("template", "--out", b);
    char g[4][500];
    const char *tn[4] = {"template_closed.inp", "template_closed.vtu", "template_open.inp", "template_open.vtu"};
    for (int k = 0; k < 4; k++) path_of(g[k], sizeof g[k], b, tn[k]);
    big = largest((const char *const[]){g[0], g[1], g[2], g[3], NULL});
    test_sh_ok("rm -rf '%s'", b);
    assert_all_or_nothing(big - 1, (const char *const[]){"template", "--out", b, NULL}, (const char *const[]){b, NULL});
    /* eval: per_case.csv and report.md */
    path_of(b, sizeof b, root, "full_eval");
    const char *ev[] = {"eval", "--data", data, "--model", "template", "--out", b, "--split", "all", "--points", "200", NULL};
    int rc = valve_run_v(NULL, ev);
    if (rc) fail_msg("eval: %s", last_err);
    path_of(g[0], sizeof g[0], b, "per_case.csv");
    path_of(g[1], sizeof g[1], b, "report.md");
    big = largest((const char *const[]){g[0], g[1], NULL});
    test_sh_ok("rm -rf '%s'", b);
    assert_all_or_nothing(big - 1, ev, (const char *const[]){b, NULL});
    /* phantoms: no data set, no staging folder */
    path_of(b, sizeof b, root, "full_phantoms");
    assert_all_or_nothing(20000, (const char *const[]){"phantoms", "--out", b, "--n", "2", "--split", "1,1,0", "--size",
                                                        "32", "--supersample", "1", "--label-cell", "0.5", NULL},
                          (const char *const[]){b, NULL});
}

/* ---- 5. SIGTERM removes the temporaries ---------------------------------------------------- */

static void sleep_ms(int ms) {
    struct timespec t = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

/* Run valve under strace with every fsync held for 3 s; once a temporary shows under `watch`,
 * SIGTERM the process group. Returns the exit status of the group's leader (strace). */
static void terminate_while_writing(const char *const *args, const char *watch) {
    const char *argv[60] = {"strace", "-f", "-o", "/dev/null", "-e", "trace=fsync", "-e",
                            "inject=fsync:delay_enter=3000000", valve};
    int n = 9;
    for (int i = 0; args[i]; i++) argv[n++] = args[i];
    argv[n] = NULL;
    char err[400];
    snprintf(err, sizeof err, "%s/strace.log", root);
    pid_t pid = test_spawn(argv, err);
    bool seen = false;
    for (int t = 0; t < 600 && !seen; t++) {
        sleep_ms(50);
        bool tmp = false;
        count_tree(watch, &tmp);
        seen = tmp;
    }
    kill(-pid, SIGTERM);
    test_wait(pid);
    sleep_ms(300); /* (the traced child ends after strace) */
    if (!seen) fail_msg("no temporary appeared under %s", watch);
}

static void test_sigterm(void **state) {
    char out[400], img[500], ck[500];
    path_of(img, sizeof img, data, "case_0000/image.nii.gz");
    path_of(ck, sizeof ck, run_dir, "last.safetensors");
    path_of(out, sizeof out, root, "term_predict");
    terminate_while_writing((const char *const[]){"predict", "--checkpoint", ck, "--out", out, img, NULL}, out);
    if (exists(out)) fail_msg("SIGTERM of predict left %s", out); /* (it made the folder: none of it stays) */
    path_of(out, sizeof out, root, "term_phantoms");
    terminate_while_writing((const char *const[]){"phantoms", "--out", out, "--n", "2", "--split", "1,1,0", "--size", "32",
                                                  "--supersample", "1", "--label-cell", "0.5", NULL},
                            root);
    assert_false(exists(out));
    assert_no_tmp();
}

/* ---- 6. run folders: lock, fresh over old, what a resume must agree with ----------------- */

static void test_run_folder(void **state) {
    char run[400], p[500], other[400], cfg[500];
    path_of(run, sizeof run, root, "run_checks");
    test_sh_ok("cp -r '%s' '%s'", run_dir, run);
    path_of(p, sizeof p, run, "last.safetensors");
    /* the lock: a run in progress (a long one, killed after the check) */
    const char *tr[40] = {"train", "--out", run, "--resume", "--max-steps", "1000", "--quiet", NULL};
    const char *argv[40] = {valve};
    for (int i = 0; tr[i]; i++) argv[i + 1] = tr[i];
    char err[400], lock[500];
    snprintf(err, sizeof err, "%s/holder.log", root);
    path_of(lock, sizeof lock, run, "lock");
    pid_t holder = test_spawn(argv, err);
    char want[64];
    snprintf(want, sizeof want, "pid %d", (int)holder);
    /* until it holds the lock, for as long as it runs (a loaded machine and a sanitizer build
     * can take many seconds to get there), at most 3 min */
    bool held = false, alive = true;
    for (int t = 0; t < 3600 && !held && alive; t++) {
        sleep_ms(50);
        char *s = test_slurp_text(lock);
        held = strstr(s, want) != NULL;
        free(s);
        alive = waitpid(holder, NULL, WNOHANG) == 0;
    }
    if (!held) fail_msg("the running train did not take %s (%s)", lock, alive ? "still running" : "it ended");
    int rc = VALVE("train", "--out", run, "--resume", "--max-steps", "2", "--quiet");
    kill(holder, SIGKILL);
    test_wait(holder);
    assert_one_line(rc, 1, want);
    if (!strstr(last_err, "in use")) fail_msg("%s", last_err);
    /* the killed holder's lock is gone with it; put the checkpoint back for the checks below */
    test_sh_ok("rm -rf '%s' && cp -r '%s' '%s'", run, run_dir, run);
    /* a fresh run over an existing one */
    const char *fresh[40] = {"train", "--data", data, "--out", run, "--max-steps", "1"};
    int n = 7;
    for (int i = 0; tiny[i]; i++) fresh[n++] = tiny[i];
    fresh[n] = NULL;
    assert_one_line(valve_run_v(NULL, fresh), 1, "--resume");
    /* another data set */
    path_of(other, sizeof other, root, "other_data");
    test_sh_ok("cp -r '%s' '%s'", data, other);
    path_of(p, sizeof p, other, "manifest.json");
    test_sh_ok("sed -i 's/\"seed\"/\"seed \"/' '%s'", p);
    assert_one_line(VALVE("train", "--out", run, "--resume", "--data", other, "--quiet"), 1, "manifest.json");
    if (!strstr(last_err, data)) fail_msg("the message does not name the run's data set: %s", last_err);
    /* another --config */
    path_of(cfg, sizeof cfg, root, "other.json");
    FILE *f = fopen(cfg, "w");
    fputs("{\"lambda\": 3}\n", f);
    fclose(f);
    assert_one_line(VALVE("train", "--out", run, "--resume", "--config", cfg, "--quiet"), 2, "lambda is 5");
    if (!strstr(last_err, "3")) fail_msg("%s", last_err);
    /* a config.json that is not the checkpoint's (a fresh run over an old folder, killed before
     * its first checkpoint, left one) */
    path_of(p, sizeof p, run, "config.json");
    test_sh_ok("sed -i 's/\"lambda\":[^,]*,/\"lambda\": 9,/' '%s'", p);
    assert_one_line(VALVE("train", "--out", run, "--resume", "--quiet"), 1, "lambda is 9");
    /* non-numeric step metadata */
    test_sh_ok("rm -rf '%s' && cp -r '%s' '%s'", run, run_dir, run);
    path_of(p, sizeof p, run, "last.safetensors");
    test_sh_ok("sed -i 's/\"step\":\"1\"/\"step\":\"x\"/' '%s'", p);
    assert_int_not_equal(VALVE("train", "--out", run, "--resume", "--quiet"), 0);
    assert_int_equal(n_lines(last_err), 1);
    /* the refused runs changed nothing: the original checkpoint resumes without --data */
    test_sh_ok("rm -rf '%s' && cp -r '%s' '%s'", run, run_dir, run);
    VALVE_OK("train", "--out", run, "--resume", "--max-steps", "2", "--quiet");
    hg_st_file *ckf = OK_PTR(hg_st_read(p));
    assert_string_equal(hg_st_meta_get(ckf, "step"), "2");
    hg_st_free(ckf);
    /* a failed fresh run leaves no run folder */
    path_of(p, sizeof p, root, "run_failed");
    const char *bad[40] = {"train", "--data", other, "--out", p, "--image-size", "64", "--quiet", NULL};
    assert_int_equal(valve_run_v(NULL, bad), 1);
    assert_false(exists(p));
    char out[400];
    path_of(out, sizeof out, root, "predict_failed");
    assert_int_equal(VALVE("predict", "--checkpoint", cfg, "--out", out, "x.nii.gz"), 1);
    assert_false(exists(out));
    assert_no_tmp();
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_percent_names), cmocka_unit_test(test_csv_and_messages),
        cmocka_unit_test(test_special_files), cmocka_unit_test(test_disk_full),
        cmocka_unit_test(test_sigterm),       cmocka_unit_test(test_run_folder),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
