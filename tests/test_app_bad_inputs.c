/* The bad-input corpus (tests/bad_inputs/cases.txt: broken files and bad command lines, one
 * a line) run through bin/valve (bin/valve-san in the sanitizer build). For each: exit status
 * nonzero, exactly one line on stderr naming the file or option at fault and the problem, no
 * file left under the output path (nor the output folder itself), no *.tmp anywhere in the
 * work folder, no sanitizer report.
 * Every case is run (all failures are listed), then the test fails if any did. */
#include "testutil.h"
#include "test_sys.h"
#include <ctype.h>
#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#define BAD "tests/bad_inputs"
static char root[256], data[300], valve[64];

/* First regular file under p (recursively) whose name matches (any file when tmp_only is
 * false, only *.tmp when true), into found; false when none. */
static bool find_file(const char *p, bool tmp_only, char *found, size_t cap) {
    struct stat st;
    if (lstat(p, &st)) return false;
    if (S_ISREG(st.st_mode)) {
        size_t n = strlen(p);
        if (!tmp_only || (n > 4 && !strcmp(p + n - 4, ".tmp"))) { snprintf(found, cap, "%s", p); return true; }
        return false;
    }
    if (!S_ISDIR(st.st_mode)) return false;
    DIR *d = opendir(p);
    if (!d) return false;
    struct dirent *e;
    bool hit = false;
    while (!hit && (e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        char q[1200];
        snprintf(q, sizeof q, "%s/%s", p, e->d_name);
        hit = find_file(q, tmp_only, found, cap);
    }
    closedir(d);
    return hit;
}

static char *trim(char *s) {
    while (isspace((unsigned char)*s)) s++;
    char *e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1])) *--e = 0;
    return s;
}

/* Replace the placeholders of one word. */
static void expand(const char *w, char *out, size_t cap, const char *outdir) {
    char file[300];
    snprintf(file, sizeof file, "%s/a_file", root);
    struct { const char *key, *val; } subs[] = {
        {"@B@", BAD}, {"@DATA@", data}, {"@OUT@", outdir}, {"@FILE@", file},
        {"@NII@", NULL}, {"@LM@", NULL}, {"@INP@", "tests/fixtures/fea/bar.inp"},
    };
    char nii[400], lm[400];
    snprintf(nii, sizeof nii, "%s/case_0000/image.nii.gz", data);
    snprintf(lm, sizeof lm, "%s/case_0000/landmarks.json", data);
    subs[4].val = nii, subs[5].val = lm;
    size_t n = 0;
    while (*w && n + 1 < cap) {
        bool done = false;
        for (size_t k = 0; k < sizeof subs / sizeof subs[0] && !done; k++) {
            size_t kl = strlen(subs[k].key);
            if (!strncmp(w, subs[k].key, kl)) {
                n += (size_t)snprintf(out + n, cap - n, "%s", subs[k].val);
                if (n >= cap) n = cap - 1;
                w += kl;
                done = true;
            }
        }
        if (!done) out[n++] = *w++;
    }
    out[n] = 0;
}

static bool contains_ci(const char *hay, const char *needle) {
    if (!*needle) return true;
    for (; *hay; hay++) {
        size_t i = 0;
        while (needle[i] && hay[i] && tolower((unsigned char)hay[i]) == tolower((unsigned char)needle[i])) i++;
        if (!needle[i]) return true;
    }
    return false;
}

/* One case; returns NULL when it behaved, else what went wrong (static buffer). */
static const char *check_case(int idx, char *what, char *problem, char *args) {
    static char why[1600];
    char outdir[320], err_path[340];
    snprintf(outdir, sizeof outdir, "%s/out_%d", root, idx);
    snprintf(err_path, sizeof err_path, "%s/stderr_%d", root, idx);
    char words[32][1000];
    const char *argv[34];
    int argc = 0;
    argv[argc++] = valve;
    for (char *tok = strtok(args, " \t"); tok && argc < 33; tok = strtok(NULL, " \t")) {
        expand(tok, words[argc - 1], sizeof words[0], outdir);
        argv[argc] = words[argc - 1];
        argc++;
    }
    argv[argc] = NULL;
    char what_x[1000];
    expand(what, what_x, sizeof what_x, outdir);
    int rc = test_run(argv, err_path);
    char *err = test_slurp_text(err_path);
    int lines = 0;
    for (char *p = err; *p; p++) lines += *p == '\n';
    if (*err && err[strlen(err) - 1] != '\n') lines++;
    char found[1200];
    why[0] = 0;
    if (rc == 0) snprintf(why, sizeof why, "exit status 0");
    else if (rc >= 128) snprintf(why, sizeof why, "killed by signal %d", rc - 128);
    else if (strstr(err, "Sanitizer") || strstr(err, "runtime error")) snprintf(why, sizeof why, "sanitizer report");
    else if (lines != 1) snprintf(why, sizeof why, "%d lines on stderr", lines);
    else if (!contains_ci(err, what_x)) snprintf(why, sizeof why, "message does not name '%s'", what_x);
    else if (!contains_ci(err, problem)) snprintf(why, sizeof why, "message does not say '%s'", problem);
    else if (find_file(outdir, false, found, sizeof found)) snprintf(why, sizeof why, "left %s behind", found);
    else if (access(outdir, F_OK) == 0) snprintf(why, sizeof why, "left the output folder %s behind", outdir);
    else if (find_file(root, true, found, sizeof found) || find_file(BAD, true, found, sizeof found))
        snprintf(why, sizeof why, "left %s behind", found);
    if (why[0]) {
        size_t n = strlen(why);
        snprintf(why + n, sizeof why - n, "\n      stderr: %.600s", err);
    }
    free(err);
    return why[0] ? why : NULL;
}

static void test_bad_inputs(void **state) {
    FILE *f = fopen(BAD "/cases.txt", "r");
    assert_non_null(f);
    char line[2000];
    int n = 0, bad = 0;
    while (fgets(line, sizeof line, f)) {
        char *s = trim(line);
        if (!*s || *s == '#') continue;
        char *bar1 = strchr(s, '|'), *bar2 = bar1 ? strchr(bar1 + 1, '|') : NULL;
        if (!bar2) fail_msg("cases.txt: malformed line: %s", s);
        *bar1 = *bar2 = 0;
        char *what = trim(s), *problem = trim(bar1 + 1), *args = trim(bar2 + 1);
        char shown[2000];
        snprintf(shown, sizeof shown, "%s", args);
        const char *why = check_case(n, what, problem, args);
        if (why) {
            print_message("  FAIL valve %s\n      %s\n", shown, why);
            bad++;
        }
        n++;
    }
    fclose(f);
    print_message("  %d bad inputs and command lines, %d misbehaved\n", n, bad);
    assert_true(n >= 30);
    assert_int_equal(bad, 0);
}

static int setup(void **state) {
    const char *b = getenv("HG_BUILD_DIR");
    snprintf(valve, sizeof valve, "%s", b && strstr(b, "san") ? "bin/valve-san" : "bin/valve");
    struct stat st;
    if (stat(valve, &st)) { fprintf(stderr, "%s is not built\n", valve); return -1; }
    snprintf(root, sizeof root, "/tmp/hg_test_bad_inputs_%d", (int)getpid());
    snprintf(data, sizeof data, "%s/data", root);
    if (mkdir(root, 0755)) return -1;
    char file[300], err[300];
    snprintf(file, sizeof file, "%s/a_file", root);
    snprintf(err, sizeof err, "%s/phantoms.log", root);
    FILE *f = fopen(file, "w");
    if (!f) return -1;
    fputs("a regular file where a folder is expected\n", f);
    fclose(f);
    const char *ph[] = {valve, "phantoms", "--out", data, "--n", "2", "--split", "1,1,0", "--size", "32",
                  "--supersample", "1", "--label-cell", "0.5", "--seed", "11", NULL};
    if (test_run(ph, err)) { fprintf(stderr, "phantoms failed\n"); return -1; }
    remove(err);
    return 0;
}

static int teardown(void **state) { return test_rm_rf(root); }

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_bad_inputs)};
    return cmocka_run_group_tests(tests, setup, teardown);
}
