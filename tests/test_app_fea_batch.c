/* valve fea over several meshes (apps/valve/fea_batch.c): the coarse closed template twice and
 * a copy with inverted elements, from a folder, two at a time with ccx on one thread each; the
 * summary (CSV, markdown) has both converged cases' stresses (equal: the same mesh) and the
 * refused case's reason, the figure is written, the exit status says not every case
 * converged; a case whose static step fails at its hand-over from the pre-step is run again
 * with the load held; --resume keeps what converged on the same deck (both decks of a rerun)
 * and runs the rest; bad command lines. */
#include "testutil.h"
#include "test_sys.h"
#include <sys/stat.h>
#include <unistd.h>
#include "apps/valve/cli.h"
#include "apps/valve/fea_batch.h"
#include "apps/valve/template.h"
#include "apps/valve/util.h"
#include "mesh/fea/fea.h"
#include "mesh/io.h"

static int run_cmd(int argc, const char **argv) { return cmd_fea(argc, (char **)argv); }

static hg_mesh *coarse(void) {
    valve_template_params p;
    valve_template_defaults(&p);
    const char *set[] = {"wall_circ=36", "wall_axial=10", "wall_layers=1", "leaflet_nu=13", "leaflet_nv=9"};
    for (int k = 0; k < 5; k++) OK_INT(valve_template_set(&p, set[k]));
    return OK_PTR(valve_template_build(&p, 0.0));
}

static void test_batch_on_the_coarse_template(void **state) {
    if (!hg_fea_find_ccx()) {
        print_message("ccx (calculix-ccx) not installed: batch FEA skipped\n");
        skip();
    }
    char root[] = "/tmp/hg_fea_batch_XXXXXX", in[128], out[128], path[512];
    assert_non_null(mkdtemp(root));
    snprintf(in, sizeof in, "%s/pred", root);
    snprintf(out, sizeof out, "%s/fea", root);
    assert_int_equal(mkdir(in, 0755), 0);
    hg_mesh *m = coarse();
    snprintf(path, sizeof path, "%s/case_a.inp", in);
    OK_INT(hg_mesh_write_inp(m, path, NULL));
    snprintf(path, sizeof path, "%s/case_b.inp", in);
    OK_INT(hg_mesh_write_inp(m, path, NULL));
    /* case_c: a leaflet's element folded (a node pushed through its opposite face) */
    const hg_mesh_set *l1 = OK_PTR(hg_mesh_find_elset(m, "leaflet1"));
    int64_t e = l1->ids[l1->n / 2], a = m->elems[8 * e], b = m->elems[8 * e + 6];
    for (int i = 0; i < 3; i++) m->nodes[3 * a + i] += 1.6 * (m->nodes[3 * b + i] - m->nodes[3 * a + i]);
    snprintf(path, sizeof path, "%s/case_c.inp", in);
    OK_INT(hg_mesh_write_inp(m, path, NULL));
    snprintf(path, sizeof path, "%s/notes.txt", in);   /* not a mesh: ignored */
    FILE *f = fopen(path, "w");
    fputs("x\n", f);
    fclose(f);

    /* --no-run: the decks of the valid meshes written (the folded one refused, so exit 1),
     * nothing run, no summary */
    char decks[160];
    snprintf(decks, sizeof decks, "%s/decks", root);
    assert_int_equal(run_cmd(5, (const char *[]){"fea", in, "--out", decks, "--no-run"}), CLI_FAIL);
    for (int k = 0; k < 3; k++) {
        snprintf(path, sizeof path, "%s/case_%c/valve_closure.inp", decks, 'a' + k);
        assert_int_equal(access(path, R_OK), k < 2 ? 0 : -1);
        snprintf(path, sizeof path, "%s/case_%c/valve_closure.dat", decks, 'a' + k);
        assert_int_equal(access(path, F_OK), -1);
    }
    snprintf(path, sizeof path, "%s/summary.csv", decks);
    assert_int_equal(access(path, F_OK), -1);
    assert_int_equal(run_cmd(5, (const char *[]){"fea", in, "--out", decks, "--template"}), CLI_USAGE);

    /* case_a's hand-over from the pre-step fails: a stand-in for ccx writes, for its deck
     * without a hold, the .sta of a static step whose first increment was cut back, and then
     * sleeps as if ccx went on cutting; every other run is the real ccx's. valve fea must stop
     * it there and run case_a again with the load held, to the same equilibrium as case_b. */
    char real_ccx[4096], wrapper[200], script[8600];
    snprintf(real_ccx, sizeof real_ccx, "%s", hg_fea_find_ccx());
    snprintf(wrapper, sizeof wrapper, "%s/ccx_failing_hand_over.sh", root);
    snprintf(script, sizeof script,
             "#!/bin/sh\n"
             "case \"$PWD\" in */case_a) if grep -q '^0\\., 0\\., 0\\.1, 1\\.$' \"$2.inp\"; then\n"
             "  printf '     1   1   1   3  0.1E+00  0.1E+00  0.1E+00\\n     2   1   1U  60  0.1E+00  0.0E+00  0.1E+00\\n' > \"$2.sta\"\n"
             "  echo stand-in: hand-over cut back; sleep 120; exit 0; fi;; esac\n"
             "exec '%s' \"$@\"\n", real_ccx);
    f = fopen(wrapper, "w");
    fputs(script, f);
    fclose(f);
    assert_int_equal(chmod(wrapper, 0755), 0);
    const char *old_ccx = getenv("CCX");
    char *saved_ccx = old_ccx ? strdup(old_ccx) : NULL;
    setenv("CCX", wrapper, 1);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", in, "--out", out, "--jobs", "2"}), CLI_FAIL);
    snprintf(path, sizeof path, "%s/summary.csv", out);
    char *csv = OK_PTR(valve_read_text(path));
    double s[2][6];
    for (int k = 0; k < 2; k++) {
        char key[32];
        snprintf(key, sizeof key, "\ncase_%c,1,", 'a' + k);
        char *row = strstr(csv, key);
        if (!row) fail_msg("summary.csv lacks a converged %s:\n%s", key + 1, csv);
        int inc, cut;
        double load, sec;
        assert_int_equal(sscanf(strchr(row + 1, ',') + 3, "%d,%d,%lf,%lf,%lf,%lf,%lf,%lf,%lf,%lf", &inc, &cut, &load, &sec,
                                &s[k][0], &s[k][1], &s[k][2], &s[k][3], &s[k][4], &s[k][5]), 10);
        assert_true(inc >= 1);
        assert_near(load, 1.0, 1e-9);
        /* wall below leaflets, all in the range the closure analysis gives here (docs/fea.md) */
        assert_true(s[k][2] > 20 && s[k][2] < s[k][0] && s[k][1] <= s[k][0]);
        assert_true(s[k][5] > 50 && s[k][5] < 1000 && s[k][4] <= s[k][3]);
        assert_true(s[k][5] > s[k][2]);
    }
    /* the same mesh, the same equilibrium, whether or not the pre-step was held */
    for (int j = 0; j < 6; j++) assert_near(s[0][j], s[1][j], 0.01 * fabs(s[0][j]) + 0.051);
    for (int k = 0; k < 2; k++) {   /* the hold of the run the results are from, before the message */
        char key[32], *row, *end;
        snprintf(key, sizeof key, "\ncase_%c,1,", 'a' + k);
        assert_non_null(row = strstr(csv, key));
        assert_non_null(end = strchr(row + 1, '\n'));
        *end = 0;
        assert_non_null(strstr(row, k == 0 ? ",0.1,\"" : ",0,\""));
        *end = '\n';
    }
    snprintf(path, sizeof path, "%s/case_a/valve_closure_first.sta", out);
    assert_true(hg_fea_sta_cut_back(path, 2, 1));
    snprintf(path, sizeof path, "%s/case_a/valve_closure_report.txt", out);
    char *rep = OK_PTR(valve_read_text(path));
    assert_non_null(strstr(rep, "held 0.1 s (a rerun"));
    free(rep);
    snprintf(path, sizeof path, "%s/case_b/valve_closure_first.sta", out);
    assert_int_equal(access(path, F_OK), -1);
    char *c = strstr(csv, "\ncase_c,0,");
    if (!c) fail_msg("summary.csv lacks the refused case_c:\n%s", csv);
    assert_non_null(strstr(c, "inverted"));
    assert_null(strstr(csv, "notes"));
    free(csv);
    snprintf(path, sizeof path, "%s/summary.md", out);
    char *md = OK_PTR(valve_read_text(path));
    assert_non_null(strstr(md, "2 of 3 cases converged"));
    assert_non_null(strstr(md, "| case_a | yes (rerun held) |"));
    assert_non_null(strstr(md, "| case_b | yes |"));
    assert_non_null(strstr(md, "(rerun held): the static step's first increment"));
    assert_non_null(strstr(md, "| case_c | **no** |"));
    free(md);
    /* ccx ran on one thread */
    snprintf(path, sizeof path, "%s/case_a/valve_closure.log", out);
    char *log = OK_PTR(valve_read_text(path));
    assert_non_null(strstr(log, "Using up to 1 cpu(s)"));
    free(log);
    /* the figure: a PNG */
    snprintf(path, sizeof path, "%s/stress.png", out);
    f = fopen(path, "rb");
    assert_non_null(f);
    unsigned char sig[8];
    assert_int_equal(fread(sig, 1, 8, f), 8);
    fclose(f);
    assert_memory_equal(sig, "\x89PNG\r\n\x1a\n", 8);

    /* --resume: the converged cases are kept (their outcome says so, their results untouched),
     * the refused one is tried again; a case whose mesh changed runs again (here with a time
     * limit too short to converge, which is how the test sees that it ran) */
    struct stat dat_before, dat_after;
    snprintf(path, sizeof path, "%s/case_a/valve_closure.dat", out);
    assert_int_equal(stat(path, &dat_before), 0);
    char *csv_before = OK_PTR(valve_read_text((snprintf(path, sizeof path, "%s/summary.csv", out), path)));
    assert_int_equal(run_cmd(7, (const char *[]){"fea", in, "--out", out, "--jobs", "2", "--resume"}), CLI_FAIL);
    char *csv_after = OK_PTR(valve_read_text(path));
    assert_string_equal(csv_after, csv_before);
    free(csv_after);
    for (int k = 0; k < 3; k++) {
        snprintf(path, sizeof path, "%s/case_%c/valve_closure_outcome.txt", out, 'a' + k);
        char *o = OK_PTR(valve_read_text(path));
        assert_non_null(strstr(o, k < 2 ? "\nreused 1\n" : "\nreused 0\n"));
        free(o);
    }
    snprintf(path, sizeof path, "%s/case_a/valve_closure.dat", out);
    assert_int_equal(stat(path, &dat_after), 0);
    assert_int_equal(dat_after.st_mtim.tv_sec, dat_before.st_mtim.tv_sec);
    assert_int_equal(dat_after.st_mtim.tv_nsec, dat_before.st_mtim.tv_nsec);
    hg_mesh *mb = coarse();
    mb->nodes[0] += 0.01;
    snprintf(path, sizeof path, "%s/case_b.inp", in);
    OK_INT(hg_mesh_write_inp(mb, path, NULL));
    hg_mesh_free(mb);
    assert_int_equal(run_cmd(9, (const char *[]){"fea", in, "--out", out, "--resume", "--time-limit", "0.05", "--jobs", "2"}),
                     CLI_FAIL);
    snprintf(path, sizeof path, "%s/summary.csv", out);
    csv_after = OK_PTR(valve_read_text(path));
    assert_non_null(strstr(csv_after, "\ncase_a,1,"));
    assert_non_null(strstr(csv_after, "\ncase_b,0,"));
    assert_non_null(strstr(csv_after, "time limit"));
    free(csv_after);
    free(csv_before);
    if (saved_ccx) { setenv("CCX", saved_ccx, 1); free(saved_ccx); }
    else unsetenv("CCX");
    hg_mesh_free(m);
    test_sh_ok("rm -rf '%s'", root);
}

static void test_batch_usage(void **state) {
    char root[] = "/tmp/hg_fea_batch_XXXXXX", a[128], b[160], out[128];
    assert_non_null(mkdtemp(root));
    snprintf(a, sizeof a, "%s/x.inp", root);
    hg_mesh *m = coarse();
    OK_INT(hg_mesh_write_inp(m, a, NULL));
    snprintf(b, sizeof b, "%s/sub", root);
    assert_int_equal(mkdir(b, 0755), 0);
    snprintf(b, sizeof b, "%s/sub/x.inp", root);
    OK_INT(hg_mesh_write_inp(m, b, NULL));
    snprintf(out, sizeof out, "%s/out", root);
    /* two meshes that would write the same folder, a bad --jobs, --no-run with several */
    assert_int_equal(run_cmd(5, (const char *[]){"fea", a, b, "--out", out}), CLI_USAGE);
    assert_int_equal(run_cmd(7, (const char *[]){"fea", a, a, "--out", out, "--jobs", "0"}), CLI_USAGE);
    assert_int_equal(run_cmd(6, (const char *[]){"fea", a, b, "--out", out, "--no-run"}), CLI_USAGE);
    assert_int_equal(run_cmd(5, (const char *[]){"fea", a, "--out", out, "--resume"}), CLI_USAGE);   /* one mesh */
    /* a folder without meshes */
    snprintf(b, sizeof b, "%s/empty", root);
    assert_int_equal(mkdir(b, 0755), 0);
    assert_int_equal(run_cmd(4, (const char *[]){"fea", b, "--out", out}), CLI_FAIL);
    assert_int_not_equal(access(out, F_OK), 0);   /* nothing written */
    hg_mesh_free(m);
    test_sh_ok("rm -rf '%s'", root);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_batch_usage),
        cmocka_unit_test(test_batch_on_the_coarse_template),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
