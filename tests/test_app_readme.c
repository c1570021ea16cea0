/* The README's commands, run as written by bin/valve (bin/valve-san in the sanitizer build)
 * in a fresh folder, on small data: every `bin/valve ...` line of the README's ```sh blocks,
 * with options appended that make it small (4 phantoms of 32^3, a U-Net of base 2 for 2
 * steps, ...: the table `smaller` below), and the two file names that a 4-case data set does
 * not have replaced (case_0040 -> case_0003, its first test case; case_0061 likewise). Each
 * must exit 0; all are run, then the failures are listed. The long FE runs (`fea --template`,
 * `fea pred/...`, `fea pred`: minutes a mesh) write their decks only (--no-run); `fea --coarse` runs ccx when it
 * is installed. Under the sanitizers or valgrind (minutes per 64^3 step) the demo is left out
 * (its parts are the other commands) and `fea --coarse` writes its deck only (ccx is not
 * instrumented anyway). Also: stdout and stderr sent to one file keep their order (line-buffered
 * stdout), and the outputs are what the README says (C3D8I decks, the component sets in the
 * .vtu, curves.png, the demo's SUMMARY.md showing it). */
#include "testutil.h"
#include "test_sys.h"
#include <errno.h>
#include <fcntl.h>
#include <time.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include "mesh/fea/fea.h"
#include "mesh/io.h"

static char root[256], valve[300], dicom[300];

/* `sh -c cmd` in dir with stdout and stderr both to log; the exit status. */
static int run_sh(const char *dir, const char *cmd, const char *log) {
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        int fd = open(log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd < 0 || chdir(dir)) _exit(126);
        dup2(fd, 1);
        dup2(fd, 2);
        alarm(900);
        execl("/bin/sh", "sh", "-c", cmd, (char *)NULL);
        _exit(127);
    }
    int st;
    if (waitpid(pid, &st, 0) != pid) return -1;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

static bool exists(const char *dir, const char *name) {
    char p[600];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    return access(p, F_OK) == 0;
}

/* Options appended to the README's commands (first matching prefix). */
#define TINY " --image-size 32 --base-filters 2 --sigma 4 --squarings 3 --points-wall 400 --points-leaflet 150 --seed 5"
static const struct { const char *prefix, *extra; } smaller[] = {
    {"bin/valve phantoms ", " --n 4 --split 2,1,1 --size 32 --supersample 1 --label-cell 0.5 --seed 11"},
    {"bin/valve train --out run --resume", " --max-steps 3"},
    {"bin/valve train ", TINY " --max-steps 2"},
    {"bin/valve eval ", " --points 500"},
    {"bin/valve demo ", " --cases 4 --steps 2 --base-filters 2"},
    {"bin/valve fea --template ", " --no-run"},
    {"bin/valve fea --coarse --state open ", " --no-run"},   /* run by test_app_fea */
    {"bin/valve fea pred/", " --no-run"},
    {"bin/valve fea pred ", " --no-run"},   /* a folder of full-size predictions: minutes each */
};
static const struct { const char *from, *to; } renamed[] = {
    {"data/case_0040/", "data/case_0003/"},
    {"pred/case_0061.inp", "pred/case_0003.inp"},
    {"raw/case_0040.inp", "raw/case_0003.inp"},
};

static void replace(char *s, size_t cap, const char *from, const char *to) {
    char *at = strstr(s, from);
    if (!at) return;
    char tail[2048];
    snprintf(tail, sizeof tail, "%s", at + strlen(from));
    snprintf(at, cap - (size_t)(at - s), "%s%s", to, tail);
}

/* The `bin/valve ...` commands of the README's sh blocks (segments of `a && b` lines too),
 * comments cut, duplicates dropped. */
static int readme_commands(char cmds[][1024], int cap) {
    char *text = test_slurp("README.md", NULL);
    assert_non_null(text);
    int n = 0;
    bool in_sh = false;
    for (char *line = strtok(text, "\n"); line; line = strtok(NULL, "\n")) {
        if (!strncmp(line, "```", 3)) { in_sh = !in_sh && !strncmp(line, "```sh", 5); continue; }
        if (!in_sh) continue;
        char *hash = strstr(line, " #");
        if (hash) *hash = 0;
        for (char *seg = line; seg && *seg;) {
            char *amp = strstr(seg, "&&");
            if (amp) *amp = 0;
            while (*seg == ' ') seg++;
            size_t len = strlen(seg);
            while (len && seg[len - 1] == ' ') seg[--len] = 0;
            if (!strncmp(seg, "bin/valve ", 10)) {
                bool dup = false;
                for (int i = 0; i < n; i++) dup |= !strcmp(cmds[i], seg);
                if (!dup && n < cap) snprintf(cmds[n++], 1024, "%s", seg);
            }
            seg = amp ? amp + 2 : NULL;
        }
    }
    free(text);
    return n;
}

static void test_readme_commands(void **state) {
    char cmds[64][1024], work[300], log[400], failures[8192] = "";
    snprintf(work, sizeof work, "%s/work", root);
    snprintf(log, sizeof log, "%s/cmd.log", root);
    int n = readme_commands(cmds, 64), bad = 0;
    const char *b = getenv("HG_BUILD_DIR"), *vg = getenv("VALGRIND");
    bool slow = (b && strstr(b, "san")) || (vg && !strcmp(vg, "1")), ran_demo = true;
    print_message("  %d bin/valve commands in README.md\n", n);
    assert_true(n >= 12);
    for (int i = 0; i < n; i++) {
        char cmd[2048];
        snprintf(cmd, sizeof cmd, "%.1000s", cmds[i]);
        for (size_t k = 0; k < sizeof renamed / sizeof *renamed; k++) replace(cmd, sizeof cmd, renamed[k].from, renamed[k].to);
        for (size_t k = 0; k < sizeof smaller / sizeof *smaller; k++)
            if (!strncmp(cmds[i], smaller[k].prefix, strlen(smaller[k].prefix))) {
                strncat(cmd, smaller[k].extra, sizeof cmd - strlen(cmd) - 1);
                break;
            }
        if (!strncmp(cmd, "bin/valve fea --coarse", 22) && (slow || !hg_fea_find_ccx()))
            strncat(cmd, " --no-run", sizeof cmd - strlen(cmd) - 1);
        if (slow && !strncmp(cmd, "bin/valve demo ", 15)) {
            print_message("  [skip] %s  (instrumented build: too slow)\n", cmd);
            ran_demo = false;
            continue;
        }
        if (!strncmp(cmd, "bin/valve prep ", 15)) { /* its inputs: a phantom's scan and landmarks, */
            char cp[1200];                              /* or the oblique DICOM series with its own */
            if (strstr(cmd, "dicom_series/"))
                snprintf(cp, sizeof cp, "rm -rf dicom_series && cp -r '%s/oblique' dicom_series && cp '%s/oblique_landmarks.json' lm.json",
                         dicom, dicom);
            else
                snprintf(cp, sizeof cp, "cp data/case_0000/image.nii.gz scan.nii.gz && cp data/case_0000/landmarks.json lm.json");
            assert_int_equal(run_sh(work, cp, log), 0);
        }
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        int rc = run_sh(work, cmd, log);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        char *out = test_slurp(log, NULL);
        print_message("  [%s] %s  (%.1f s)\n", rc ? "FAIL" : " ok ", cmd,
                      (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec));
        if (rc) {
            const char *last = out ? out : "";
            for (const char *q = last; *q; q++)
                if (*q == '\n' && q[1]) last = q + 1;
            print_message("         exit %d: %s", rc, last);
            size_t used = strlen(failures);
            snprintf(failures + used, sizeof failures - used, "\n  %.300s (exit %d): %.200s", cmds[i], rc, last);
            bad++;
        }
        free(out);
    }
    /* the outputs say what the README says */
    char p[600];
    snprintf(p, sizeof p, "%s/pred/case_0003.inp", work);
    char *deck = test_slurp(p, NULL);
    if (deck) {
        assert_non_null(strstr(deck, "TYPE=C3D8I"));
        free(deck);
        hg_mesh *inp = OK_PTR(hg_mesh_read(p));
        snprintf(p, sizeof p, "%s/pred/case_0003.vtu", work);
        hg_mesh *vtu = OK_PTR(hg_mesh_read(p));
        assert_int_equal(vtu->n_elsets, 4);
        const char *names[] = {"wall", "leaflet1", "leaflet2", "leaflet3"};
        for (int k = 0; k < 4; k++) {
            const hg_mesh_set *a = hg_mesh_find_elset(inp, names[k]), *b = hg_mesh_find_elset(vtu, names[k]);
            assert_non_null(a);
            assert_non_null(b);
            assert_int_equal(a->n, b->n);
            assert_memory_equal(a->ids, b->ids, (size_t)a->n * sizeof *a->ids);
        }
        hg_mesh_free(inp);
        hg_mesh_free(vtu);
        assert_true(exists(work, "pred/case_0003.png"));
    } else {
        fail_msg("valve predict wrote no pred/case_0003.inp");
    }
    assert_true(exists(work, "run/curves.png"));
    snprintf(p, sizeof p, "%s/out/demo/SUMMARY.md", work);
    char *summary = test_slurp(p, NULL);
    if (ran_demo && !summary) fail_msg("valve demo wrote no out/demo/SUMMARY.md");
    if (summary) {
        assert_non_null(strstr(summary, "](run/curves.png)"));
        assert_true(exists(work, "out/demo/run/curves.png"));
        const char *img = strstr(summary, "](predictions/");
        assert_non_null(img);
        char png[128];
        snprintf(png, sizeof png, "out/demo/%.*s", (int)(strchr(img, ')') - img - 2), img + 2);
        if (!exists(work, png)) fail_msg("SUMMARY.md shows %s, which does not exist", png);
        free(summary);
    }
    if (bad) fail_msg("%d README command(s) failed:%s", bad, failures);
}

/* stdout and stderr to one file: the lines written before the error come before it. The
 * second template write fails (its name is taken by a folder), after two "wrote" lines. */
static void test_output_order(void **state) {
    char dir[400], cmd[1200], log[400];
    snprintf(dir, sizeof dir, "%s/order", root);
    snprintf(log, sizeof log, "%s/order.log", root);
    assert_int_equal(mkdir(dir, 0755), 0);
    snprintf(cmd, sizeof cmd, "%s/template_open.inp", dir);
    assert_int_equal(mkdir(cmd, 0755), 0);
    snprintf(cmd, sizeof cmd, "'%s' template --out '%s'", valve, dir);
    assert_int_equal(run_sh(root, cmd, log), 1);
    char *out = test_slurp(log, NULL);
    assert_non_null(out);
    const char *wrote = strstr(out, "wrote "), *err = strstr(out, "valve template: ");
    if (!wrote || !err || wrote > err) fail_msg("stdout and stderr out of order:\n%s", out);
    /* the same through a pipe */
    snprintf(cmd, sizeof cmd, "'%s' template --out '%s' 2>&1 | cat", valve, dir);
    assert_int_equal(run_sh(root, cmd, log), 0);
    free(out);
    out = test_slurp(log, NULL);
    wrote = strstr(out, "wrote "), err = strstr(out, "valve template: ");
    if (!wrote || !err || wrote > err) fail_msg("stdout and stderr out of order through a pipe:\n%s", out);
    free(out);
}

static int setup(void **state) {
    const char *b = getenv("HG_BUILD_DIR");
    char cwd[256];
    if (!getcwd(cwd, sizeof cwd)) return -1;
    snprintf(valve, sizeof valve, "%s/%s", cwd, b && strstr(b, "san") ? "bin/valve-san" : "bin/valve");
    snprintf(dicom, sizeof dicom, "%s/tests/fixtures/dicom", cwd); /* test_mesh_dicom's series */
    if (access(valve, X_OK)) { fprintf(stderr, "%s is not built\n", valve); return -1; }
    snprintf(root, sizeof root, "/tmp/hg_test_readme_%d", (int)getpid());
    char w[300], p[400];
    snprintf(w, sizeof w, "%s/work", root);
    snprintf(p, sizeof p, "%s/bin", w);
    if (mkdir(root, 0755) || mkdir(w, 0755) || mkdir(p, 0755)) return -1;
    snprintf(p, sizeof p, "%s/bin/valve", w);
    return symlink(valve, p); /* the README's bin/valve, in the work folder */
}

static int teardown(void **state) { return test_rm_rf(root); }

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_output_order), cmocka_unit_test(test_readme_commands)};
    return cmocka_run_group_tests(tests, setup, teardown);
}
