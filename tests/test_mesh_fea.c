/* mesh/fea.h: principal stresses of known tensors, the .dat/.sta parsers on a committed ccx
 * result (a uniaxial bar whose stress is known in closed form), the deck writer's keywords and
 * 16-entries-per-line rule, the refusal of inverted / degenerate meshes, and running ccx:
 * a deck that works, a deck for which ccx fails, the time limit and a missing executable. */
#include "testutil.h"
#include "test_sys.h"
#include <stdbool.h>
#include <sys/stat.h>
#include <unistd.h>
#include "mesh/fea/fea.h"
#include "mesh/io.h"
#include "tensor/error.h"

#define FIX "tests/fixtures/fea/"

/* ---- principal stresses ---------------------------------------------------------------- */

static void test_principal_known_tensors(void **state) {
    double eig[3];
    /* uniaxial: sigma along x, y or z */
    for (int k = 0; k < 3; k++) {
        double s[6] = {0};
        s[k] = 0.25;
        hg_fea_principal(s, eig);
        assert_near(eig[0], 0.25, 1e-15);
        assert_near(eig[1], 0.0, 1e-15);
        assert_near(eig[2], 0.0, 1e-15);
        assert_near(hg_fea_von_mises(s), 0.25, 1e-15);
    }
    /* uniaxial compression: the largest principal stress is 0, not the magnitude */
    assert_near(hg_fea_max_principal((double[6]){-3, 0, 0, 0, 0, 0}), 0.0, 1e-15);
    /* hydrostatic: all three equal, no deviatoric part */
    hg_fea_principal((double[6]){-0.7, -0.7, -0.7, 0, 0, 0}, eig);
    for (int k = 0; k < 3; k++) assert_near(eig[k], -0.7, 1e-15);
    assert_near(hg_fea_von_mises((double[6]){-0.7, -0.7, -0.7, 0, 0, 0}), 0.0, 1e-15);
    /* pure shear tau in each plane: eigenvalues tau, 0, -tau; von Mises sqrt(3) tau */
    for (int k = 3; k < 6; k++) {
        double s[6] = {0};
        s[k] = 0.4;
        hg_fea_principal(s, eig);
        assert_near(eig[0], 0.4, 1e-15);
        assert_near(eig[1], 0.0, 1e-15);
        assert_near(eig[2], -0.4, 1e-15);
        assert_near(hg_fea_von_mises(s), sqrt(3.0) * 0.4, 1e-15);
    }
    /* plane stress with shear: (sx + sy)/2 + sqrt(((sx - sy)/2)^2 + txy^2) */
    assert_near(hg_fea_max_principal((double[6]){3, 1, 0, 2, 0, 0}), 2 + sqrt(5.0), 1e-14);
}

/* R diag(d) R^T for a rotation about axis (unit) by angle t (Rodrigues). */
static void rotated(const double d[3], const double axis[3], double t, double s[6]) {
    double c = cos(t), sn = sin(t), x = axis[0], y = axis[1], z = axis[2];
    double R[3][3] = {{c + x * x * (1 - c), x * y * (1 - c) - z * sn, x * z * (1 - c) + y * sn},
                      {y * x * (1 - c) + z * sn, c + y * y * (1 - c), y * z * (1 - c) - x * sn},
                      {z * x * (1 - c) - y * sn, z * y * (1 - c) + x * sn, c + z * z * (1 - c)}};
    double A[3][3];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            A[i][j] = 0;
            for (int k = 0; k < 3; k++) A[i][j] += R[i][k] * d[k] * R[j][k];
        }
    s[0] = A[0][0]; s[1] = A[1][1]; s[2] = A[2][2];
    s[3] = A[0][1]; s[4] = A[0][2]; s[5] = A[1][2];
}

static void test_principal_rotated(void **state) {
    hg_rng rng;
    hg_rng_seed(&rng, 7);
    const double cases[][3] = {{3, 1, -2}, {0.5, 0.5, -1}, {1e-3, -4e-3, 2e-3}, {5, 5, 5}, {2, 2 + 1e-9, -1}};
    for (int c = 0; c < 5; c++)
        for (int trial = 0; trial < 20; trial++) {
            double ax[3], n = 0;
            for (int k = 0; k < 3; k++) { ax[k] = hg_rng_uniform(&rng) - 0.5; n += ax[k] * ax[k]; }
            for (int k = 0; k < 3; k++) ax[k] /= sqrt(n);
            double s[6], eig[3];
            rotated(cases[c], ax, 6.28 * hg_rng_uniform(&rng), s);
            hg_fea_principal(s, eig);
            double want[3] = {cases[c][0], cases[c][1], cases[c][2]}, t;
            if (want[0] < want[1]) { t = want[0]; want[0] = want[1]; want[1] = t; }
            if (want[1] < want[2]) { t = want[1]; want[1] = want[2]; want[2] = t; }
            if (want[0] < want[1]) { t = want[0]; want[0] = want[1]; want[1] = t; }
            double scale = fabs(cases[c][0]) + fabs(cases[c][1]) + fabs(cases[c][2]);
            for (int k = 0; k < 3; k++) assert_near(eig[k], want[k], 1e-13 * scale);
            /* invariant: the trace */
            assert_near(eig[0] + eig[1] + eig[2], s[0] + s[1] + s[2], 1e-13 * scale);
        }
}

static void test_percentile(void **state) {
    const double v[6] = {5, 1, NAN, 3, 2, 4};
    /* numpy.percentile([1,2,3,4,5], 99) = 4.96, 50 -> 3, 0 -> 1, 100 -> 5 */
    assert_near(hg_fea_percentile(v, NULL, 6, 99), 4.96, 1e-12);
    assert_near(hg_fea_percentile(v, NULL, 6, 50), 3.0, 1e-12);
    assert_near(hg_fea_percentile(v, NULL, 6, 0), 1.0, 1e-12);
    assert_near(hg_fea_percentile(v, NULL, 6, 100), 5.0, 1e-12);
    const int64_t ids[2] = {1, 4};   /* {1, 2}: 25th percentile 1.25 */
    assert_near(hg_fea_percentile(v, ids, 2, 25), 1.25, 1e-12);
    assert_true(isnan(hg_fea_percentile(v, (const int64_t[]){2}, 1, 50)));
}

/* ---- parsing the committed ccx result ------------------------------------------------- */

/* The fixture's mesh: 12 nodes, elements 101 (left) and 205 (right). */
static hg_mesh *bar_mesh(void) {
    hg_mesh *m = OK_PTR(hg_mesh_read_inp(FIX "bar.inp"));
    assert_int_equal(m->n_elems, 2);
    assert_int_equal(m->n_nodes, 12);
    return m;
}

static void test_read_sta(void **state) {
    hg_fea_sta s;
    OK_INT(hg_fea_read_sta(FIX "bar.sta", &s));
    assert_int_equal(s.n_increments, 2);
    assert_int_equal(s.n_attempts_max, 1);
    assert_int_equal(s.n_iterations, 4);
    assert_near(s.step_time, 1.0, 1e-12);
    assert_int_equal(s.n_cutbacks, 0);
    /* a cut-back attempt ("1U") is not an increment, and its time is not the one reached */
    char path[] = "/tmp/hg_fea_sta_XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    FILE *f = fdopen(fd, "w");
    fputs("SUMMARY OF JOB INFORMATION\n  STEP      INC     ATT  ITRS     TOT TIME     STEP TIME      INC TIME\n"
          "     1          1     1    17  0.100000E+00  0.100000E+00  0.100000E+00\n"
          "     1          2     1U   12  0.325000E+00  0.325000E+00  0.225000E+00\n"
          "     1          2     2     6  0.156250E+00  0.156250E+00  0.562500E-01\n", f);
    fclose(f);
    OK_INT(hg_fea_read_sta(path, &s));
    remove(path);
    assert_int_equal(s.n_increments, 2);
    assert_int_equal(s.n_cutbacks, 1);
    assert_int_equal(s.n_attempts_max, 2);
    assert_int_equal(s.n_iterations, 23);
    assert_near(s.step_time, 0.15625, 1e-12);
    assert_int_equal(s.last_step, 1);
    /* two steps (a damped pre-step, then the static one): the last step's count and times */
    assert_non_null(f = fopen(path, "w"));
    fputs("SUMMARY OF JOB INFORMATION\n  STEP      INC     ATT  ITRS     TOT TIME     STEP TIME      INC TIME\n"
          "     1          1     1     3  0.200000E-01  0.200000E-01  0.200000E-01\n"
          "     1          2     1     2  0.100000E+00  0.100000E+00  0.800000E-01\n"
          "     2          1     1     2  0.600000E+00  0.500000E+00  0.500000E+00\n"
          "     2          2     1U    2  0.110000E+01  0.100000E+01  0.500000E+00\n"
          "     2          2     2     2  0.850000E+00  0.750000E+00  0.250000E+00\n"
          "     0          1     1     2  0.900000E+00  0.800000E+00  0.500000E-01\n", f);  /* no step 0 */
    fclose(f);
    OK_INT(hg_fea_read_sta(path, &s));
    /* which increment was cut back: step 2's second, not its first nor step 1's */
    assert_true(hg_fea_sta_cut_back(path, 2, 2));
    assert_false(hg_fea_sta_cut_back(path, 2, 1));
    assert_false(hg_fea_sta_cut_back(path, 1, 2));
    remove(path);
    assert_false(hg_fea_sta_cut_back(path, 2, 2));   /* gone: nothing to see */
    assert_int_equal(s.n_increments, 4);
    assert_int_equal(s.n_cutbacks, 1);
    assert_int_equal(s.last_step, 2);
    assert_int_equal(s.n_increments_last, 2);
    assert_int_equal(s.n_iterations, 9);
    assert_near(s.step_time, 0.75, 1e-12);
    assert_near(s.total_time, 0.85, 1e-12);
    assert_int_equal(hg_fea_read_sta(FIX "missing.sta", &s), -1);
    assert_non_null(strstr(hg_error(), "missing.sta"));
}

static void test_read_dat_stress(void **state) {
    hg_mesh *m = bar_mesh();
    double s1[2], vm[2], mean[12], t;
    int64_t np;
    OK_INT(hg_fea_read_dat_stress(FIX "bar.dat", m, s1, vm, mean, &t, &np));
    /* the last time (1.0) wins over 0.5: sxx = 0.016 exactly (follower pressure, uniaxial) */
    assert_near(t, 1.0, 1e-12);
    assert_int_equal(np, 16);
    for (int e = 0; e < 2; e++) {
        assert_near(s1[e], 0.016, 1e-9);
        assert_near(vm[e], 0.016, 1e-9);
        assert_near(mean[6 * e + 0], 0.016, 1e-9);
        for (int k = 1; k < 6; k++) assert_near(mean[6 * e + k], 0.0, 1e-12);
    }
    double u[36], tu;
    OK_INT(hg_fea_read_dat_displacements(FIX "bar.dat", m, u, &tu));
    assert_near(tu, 1.0, 1e-12);
    /* node 3 at x = 2: ux = 2 sxx / E = 3.2e-5 (small strain), uy of node 6 = -nu sxx / E */
    assert_near(u[3 * 2 + 0], 3.2e-5, 1e-8);
    assert_near(u[3 * 5 + 1], -0.3 * 0.016 / 1000, 1e-9);
    /* nodes not printed (z = 1) stay 0 */
    for (int v = 6; v < 12; v++) assert_near(u[3 * v + 0], 0.0, 0);
    hg_mesh_free(m);
}

static void write_text(const char *path, const char *text) {
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fputs(text, f);
    fclose(f);
}

static void test_read_dat_errors(void **state) {
    hg_mesh *m = bar_mesh();
    double s1[2];
    char path[] = "/tmp/hg_fea_dat_XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    close(fd);
    /* an element the mesh does not have */
    write_text(path, "\n stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set X and time  0.1E+01\n\n"
                     "       999   1  1.0E-03 0 0 0 0 0\n");
    assert_int_equal(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "element 999"));
    assert_non_null(strstr(hg_error(), ":4:"));
    /* a truncated line */
    write_text(path, " stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set X and time  0.1E+01\n"
                     "       101   1  1.0E-03 2.0E-03\n");
    assert_int_equal(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), ":2:"));
    /* no stress block: an empty .dat, as ccx leaves after a failure */
    write_text(path, "");
    assert_int_equal(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), "no stress block"));
    /* elements not printed stay NAN */
    write_text(path, " stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set X and time  0.1E+01\n\n"
                     "       205   1  0 0 0 0 0 -2.0E-03\n       205   2  0 0 0 0 0 1.0E-03\n");
    OK_INT(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, NULL, NULL));
    assert_true(isnan(s1[0]));
    assert_near(s1[1], 2.0e-3, 1e-15);   /* pure shear of 2e-3 at point 1, the larger */
    /* a block header without its time, for both readers */
    double u[3 * 16];
    assert_true(m->n_nodes <= 16);
    write_text(path, " stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set X\n");
    assert_int_equal(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, NULL, NULL), -1);
    assert_non_null(strstr(hg_error(), ":1: stress block without a time"));
    write_text(path, "\n displacements (vx,vy,vz) for set NALL\n");
    assert_int_equal(hg_fea_read_dat_displacements(path, m, u, NULL), -1);
    assert_non_null(strstr(hg_error(), ":2: displacement block without a time"));
    /* another block's header ends ours: its rows are not read as ours (and vice versa) */
    write_text(path, " stresses (elem, integ.pnt.,sxx,syy,szz,sxy,sxz,syz) for set X and time  0.1E+01\n"
                     "       205   1  0 0 0 0 0 -2.0E-03\n"
                     " displacements (vx,vy,vz) for set NALL and time  0.1E+01\n"
                     "         1  5.0E-01 0 0\n"
                     " forces (fx,fy,fz) for set NALL and time  0.1E+01\n"
                     "         2  7.0E+00 0 0\n");
    OK_INT(hg_fea_read_dat_stress(path, m, s1, NULL, NULL, NULL, NULL));
    assert_near(s1[1], 2.0e-3, 1e-15);
    OK_INT(hg_fea_read_dat_displacements(path, m, u, NULL));
    assert_near(u[0], 0.5, 1e-15);
    assert_near(u[3], 0, 0);  /* the force row of node 2 is not a displacement */
    /* a displacement row cut short, and a node the mesh does not have */
    write_text(path, " displacements (vx,vy,vz) for set NALL and time  0.1E+01\n         1  5.0E-01 0\n");
    assert_int_equal(hg_fea_read_dat_displacements(path, m, u, NULL), -1);
    assert_non_null(strstr(hg_error(), ":2: expected 'node ux uy uz'"));
    write_text(path, " displacements (vx,vy,vz) for set NALL and time  0.1E+01\n       999  5.0E-01 0 0\n");
    assert_int_equal(hg_fea_read_dat_displacements(path, m, u, NULL), -1);
    assert_non_null(strstr(hg_error(), "node 999 is not in the mesh"));
    remove(path);
    hg_mesh_free(m);
}

/* ---- a block mesh for the writer and the checks --------------------------------------- */

/* nx x ny x nz unit hexes; elsets "left" (x < nx/2) and "right", nsets "x0", "x1" (the end
 * faces' nodes), surfaces "xmax" (face 4 of the last column), "mid_l" / "mid_r" (the two sides
 * of the middle plane). */
static hg_mesh *block(int nx, int ny, int nz) {
    int64_t nn = (int64_t)(nx + 1) * (ny + 1) * (nz + 1), ne = (int64_t)nx * ny * nz;
    hg_mesh *m = OK_PTR(hg_mesh_new(nn, HG_MESH_HEX8, ne));
#define NID(i, j, k) ((int64_t)(i) + (int64_t)(nx + 1) * ((j) + (int64_t)(ny + 1) * (k)))
    for (int k = 0; k <= nz; k++)
        for (int j = 0; j <= ny; j++)
            for (int i = 0; i <= nx; i++) {
                double *p = &m->nodes[3 * NID(i, j, k)];
                p[0] = i; p[1] = j; p[2] = k;
            }
    int64_t *left = malloc((size_t)ne * sizeof(int64_t)), *right = malloc((size_t)ne * sizeof(int64_t));
    int64_t *se = malloc((size_t)ne * sizeof(int64_t)), *sl = malloc((size_t)ne * sizeof(int64_t)), *sr = malloc((size_t)ne * sizeof(int64_t));
    int8_t *f4 = malloc((size_t)ne), *fl = malloc((size_t)ne), *f6 = malloc((size_t)ne);
    int64_t nl = 0, nr = 0, ns = 0, nml = 0, nmr = 0;
    int64_t e = 0;
    for (int k = 0; k < nz; k++)
        for (int j = 0; j < ny; j++)
            for (int i = 0; i < nx; i++, e++) {
                int64_t *c = &m->elems[8 * e];
                c[0] = NID(i, j, k); c[1] = NID(i + 1, j, k); c[2] = NID(i + 1, j + 1, k); c[3] = NID(i, j + 1, k);
                c[4] = NID(i, j, k + 1); c[5] = NID(i + 1, j, k + 1); c[6] = NID(i + 1, j + 1, k + 1); c[7] = NID(i, j + 1, k + 1);
                if (2 * i < nx) left[nl++] = e; else right[nr++] = e;
                if (i == nx - 1) { se[ns] = e; f4[ns++] = 4; }
                if (2 * i + 2 == nx) { sl[nml] = e; fl[nml++] = 4; }   /* +x face of the left half */
                if (2 * i == nx) { sr[nmr] = e; f6[nmr++] = 6; }            /* -x face of the right half */
            }
    OK_INT(hg_mesh_add_elset(m, "left", left, nl));
    OK_INT(hg_mesh_add_elset(m, "right", right, nr));
    int64_t *x0 = malloc((size_t)nn * sizeof(int64_t)), *x1 = malloc((size_t)nn * sizeof(int64_t));
    int64_t n0 = 0, n1 = 0;
    for (int64_t v = 0; v < nn; v++) {
        if (m->nodes[3 * v] == 0) x0[n0++] = v;
        if (m->nodes[3 * v] == nx) x1[n1++] = v;
    }
    OK_INT(hg_mesh_add_nset(m, "x0", x0, n0));
    OK_INT(hg_mesh_add_nset(m, "x1", x1, n1));
    OK_INT(hg_mesh_add_surface(m, "xmax", se, f4, ns));
    OK_INT(hg_mesh_add_surface(m, "mid_l", sl, fl, nml));
    OK_INT(hg_mesh_add_surface(m, "mid_r", sr, f6, nmr));
#undef NID
    free(left); free(right); free(se); free(sl); free(sr); free(f4); free(fl); free(f6); free(x0); free(x1);
    return m;
}

static hg_fea_material two_materials[2] = {
    {.name = "SOFT", .elset = "left", .kind = HG_FEA_NEO_HOOKE, .c10 = 0.3, .d1 = 0.2},
    {.name = "STIFF", .elset = "right", .kind = HG_FEA_LINEAR_ELASTIC, .young = 5.0, .poisson = 0.3},
};

static hg_fea_model full_model(void) {
    static const hg_fea_fix fixes[1] = {{"x0", 1, 3}};
    static const hg_fea_pressure pr[1] = {{"xmax", -0.01}};
    static const hg_fea_contact ct[1] = {{"mid_r", "mid_l"}};
    static const hg_fea_tie ties[1] = {{"x1", "mid_l", 0.05}};
    return (hg_fea_model){.elem_name = "C3D8I", .n_materials = 2, .materials = two_materials,
                       .n_fixes = 1, .fixes = fixes, .n_pressures = 1, .pressures = pr,
                       .n_contacts = 1, .contacts = ct, .contact_stiffness = 100,
                       .n_ties = 1, .ties = ties, .step = hg_fea_step_default(),
                       .print_displacements = true, .print_frequency = 1000};
}

static void test_deck_keywords_and_line_rule(void **state) {
    hg_mesh *m = block(8, 3, 2); /* 48 elements, 108 nodes: sets longer than 16 entries */
    hg_fea_model md = full_model();
    const char *path = "/tmp/hg_fea_deck_test.inp";
    OK_INT(hg_fea_write_deck(m, &md, path));
    char *s = OK_PTR(test_slurp(path, NULL));
    const char *must[] = {"*NODE\n", "*ELEMENT, TYPE=C3D8I", "*ELSET, ELSET=left", "*NSET, NSET=x0",
                          "*SURFACE, TYPE=ELEMENT, NAME=xmax", "*MATERIAL, NAME=SOFT",
                          "*HYPERELASTIC, NEO HOOKE\n0.3, 0.2\n", "*ELASTIC\n5, 0.3\n",
                          "*SOLID SECTION, ELSET=left, MATERIAL=SOFT", "*SOLID SECTION, ELSET=right, MATERIAL=STIFF",
                          "*BOUNDARY\nx0, 1, 3, 0.\n", "*SURFACE, NAME=FEA_TIE1_SLAVE, TYPE=NODE\nx1\n",
                          "*TIE, NAME=FEA_TIE1, POSITION TOLERANCE=0.05\nFEA_TIE1_SLAVE, mid_l\n",
                          "*SURFACE INTERACTION, NAME=FEA_CONTACT\n*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n100\n",
                          "*CONTACT PAIR, INTERACTION=FEA_CONTACT, TYPE=SURFACE TO SURFACE\nmid_r, mid_l\n",
                          "*STEP, NLGEOM, INC=100\n*STATIC\n0.1, 1, 1e-05, 0.25\n", "*DSLOAD\nxmax, P, -0.01\n",
                          "*EL PRINT, ELSET=left, FREQUENCY=1000\nS\n", "*EL PRINT, ELSET=right, FREQUENCY=1000\nS\n",
                          "*NODE PRINT, NSET=FEA_NALL, FREQUENCY=1000\nU\n", "*END STEP\n"};
    for (size_t k = 0; k < sizeof must / sizeof *must; k++)
        if (!strstr(s, must[k])) fail_msg("deck lacks \"%s\"", must[k]);
    /* the step comes after the model data, and ends the file */
    assert_true(strstr(s, "*STEP") > strstr(s, "*CONTACT PAIR"));
    assert_true(strstr(s, "*STEP") > strstr(s, "*BOUNDARY"));
    /* CalculiX's limit: at most 16 entries on a data line */
    int line_no = 0, longest = 0;
    for (char *p = s; *p;) {
        char *eol = strchr(p, '\n');
        size_t len = eol ? (size_t)(eol - p) : strlen(p);
        line_no++;
        if (p[0] != '*') {
            int entries = 1;
            for (size_t k = 0; k < len; k++) entries += p[k] == ',';
            if (len && p[len - 1] == ',') entries--;
            if (entries > longest) longest = entries;
            if (entries > 16) fail_msg("deck line %d has %d entries: %.60s", line_no, entries, p);
        }
        p += len + (eol ? 1 : 0);
    }
    assert_int_equal(longest, 16);   /* the long sets did fill lines */
    assert_null(strstr(s, "*FRICTION"));   /* frictionless unless asked */
    assert_null(strstr(s, "*CONTROLS"));   /* ccx's convergence criteria unless asked */
    free(s);
    /* a looser displacement-correction criterion: the static step's *CONTROLS, R_n kept */
    md.step.correction_tol = 0.02;
    OK_INT(hg_fea_write_deck(m, &md, path));
    s = OK_PTR(test_slurp(path, NULL));
    if (!strstr(s, "*STATIC\n0.1, 1, 1e-05, 0.25\n*CONTROLS, PARAMETERS=FIELD, FIELD=DISPLACEMENT\n0.005, 0.02\n*DSLOAD"))
        fail_msg("deck lacks the step's *CONTROLS after *STATIC");
    free(s);
    md.step.correction_tol = 0;
    /* the deck reads back as the same mesh (other keywords are skipped) */
    hg_mesh *back = OK_PTR(hg_mesh_read_inp(path));
    assert_int_equal(back->n_nodes, m->n_nodes);
    assert_int_equal(back->n_elems, m->n_elems);
    assert_string_equal(back->elem_name, "C3D8I");
    assert_non_null(hg_mesh_find_surface(back, "mid_r"));
    hg_mesh_free(back);
    /* Coulomb friction goes into the interaction, right after the normal behaviour */
    md.friction = 0.1;
    md.stick_slope = 5;
    OK_INT(hg_fea_write_deck(m, &md, path));
    s = OK_PTR(test_slurp(path, NULL));
    if (!strstr(s, "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR\n100\n*FRICTION\n0.1, 5\n*CONTACT PAIR"))
        fail_msg("deck lacks the friction of the contact interaction");
    free(s);
    remove(path);
    hg_mesh_free(m);
}

static void test_deck_refuses_bad_models(void **state) {
    hg_mesh *m = block(2, 1, 1);
    const char *path = "/tmp/hg_fea_deck_bad.inp";
    hg_fea_model md = full_model();
    md.n_contacts = 0;
    md.n_ties = 0;
    hg_fea_material mats[2] = {two_materials[0], two_materials[1]};
    md.materials = mats;
    mats[0].d1 = 0;   /* ccx would silently replace it */
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "D1"));
    mats[0].d1 = 0.2;
    mats[1].elset = "nowhere";
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "nowhere"));
    mats[1].elset = "right";
    hg_fea_pressure bad_p = {"no_such_surface", 0.01};
    md.pressures = &bad_p;
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "no_such_surface"));
    md = full_model();
    md.materials = mats;
    md.elem_name = "C3D20";
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "C3D20"));
    md.elem_name = NULL;
    md.friction = -0.1;
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "friction"));
    md.friction = 0.1;   /* friction without a stick slope */
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "stick slope"));
    md.friction = 0;
    md.step.min_inc = 0;
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "step"));
    md.step = hg_fea_step_default();
    const double bad_tol[] = {-0.01, 1, NAN};
    for (int k = 0; k < 3; k++) {
        md.step.correction_tol = bad_tol[k];
        assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
        assert_non_null(strstr(hg_error(), "correction tolerance"));
    }
    md.step = hg_fea_step_default();
    /* a damped pre-step needs a density on every material, and a sane ramp */
    md.prestep = (hg_fea_prestep){.on = true, .period = 0.1, .damping = 5000, .initial = 0.002, .max_inc = 0.01,
                                  .max_increments = 100};
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "density"));
    mats[0].density = mats[1].density = 1e-9;
    md.prestep.initial = 0.2;   /* beyond the period */
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "pre-step"));
    md.prestep.initial = 0.002;
    md.prestep.hold = -0.1;
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "pre-step"));
    md.prestep.hold = 0;
    md.prestep.damping = NAN;
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "pre-step"));
    md.prestep.on = false;
    mats[0].density = -1;
    assert_int_equal(hg_fea_write_deck(m, &md, path), -1);
    assert_non_null(strstr(hg_error(), "density"));
    /* nothing was left behind */
    assert_int_equal(access(path, F_OK), -1);
    hg_mesh_free(m);
}

/* ---- pre-check ------------------------------------------------------------------------ */

static void test_check_mesh(void **state) {
    hg_mesh *m = block(4, 2, 1);
    hg_fea_mesh_check c;
    OK_INT(hg_fea_check_mesh(m, 0.2, &c));
    assert_int_equal(c.n_inverted + c.n_degenerate + c.n_poor, 0);
    assert_near(c.min_scaled_jacobian, 1.0, 1e-12);
    /* strongly sheared elements (x += 5 z): scaled Jacobian 1 / sqrt(26) = 0.196 < 0.2:
       poor, reported, not refused */
    hg_mesh *p = OK_PTR(hg_mesh_clone(m));
    for (int64_t v = 0; v < p->n_nodes; v++) p->nodes[3 * v] += 5 * p->nodes[3 * v + 2];
    OK_INT(hg_fea_check_mesh(p, 0.2, &c));
    assert_int_equal(c.n_poor, p->n_elems);
    assert_int_equal(c.n_inverted, 0);
    assert_near(c.min_scaled_jacobian, 1 / sqrt(26.0), 1e-9);
    assert_int_equal(c.n_worst, 5);
    OK_INT(hg_fea_check_mesh(p, 0.1, &c)); /* the threshold is the caller's */
    assert_int_equal(c.n_poor, 0);
    hg_mesh_free(p);
    /* an inverted element (top and bottom swapped; element 1, file id 41): refused, named */
    hg_mesh *inv = OK_PTR(hg_mesh_clone(m));
    inv->elem_ids = malloc((size_t)inv->n_elems * sizeof(int64_t));
    for (int64_t e = 0; e < inv->n_elems; e++) inv->elem_ids[e] = 40 + e;
    int64_t *c2 = &inv->elems[8 * 1];
    for (int a = 0; a < 4; a++) { int64_t t = c2[a]; c2[a] = c2[a + 4]; c2[a + 4] = t; }
    assert_int_equal(hg_fea_check_mesh(inv, 0.2, &c), -1);
    assert_int_equal(c.n_inverted, 1);
    assert_int_equal(c.worst[0].id, 41);
    assert_string_equal(c.worst[0].component, "left");
    assert_non_null(strstr(hg_error(), "element 41 (left)"));
    assert_non_null(strstr(hg_error(), "1 inverted"));
    /* a collapsed (degenerate) element in the right half: refused too */
    int64_t *c7 = &inv->elems[8 * 7];
    for (int a = 4; a < 8; a++) c7[a] = c7[a - 4];
    assert_int_equal(hg_fea_check_mesh(inv, 0.2, &c), -1);
    assert_int_equal(c.n_degenerate, 1);
    assert_non_null(strstr(hg_error(), "element 47 (right): degenerate"));
    hg_mesh_free(inv);
    hg_mesh_free(m);
}

/* ---- running ccx ---------------------------------------------------------------------- */

static bool have_ccx(void) { return hg_fea_find_ccx() != NULL; }

static char *make_dir(void) {
    char *d = strdup("/tmp/hg_fea_run_XXXXXX");
    assert_non_null(mkdtemp(d));
    return d;
}
/* The fixture's bar, written by our deck writer and solved: the uniaxial stress comes back. */
static void test_run_bar(void **state) {
    if (!have_ccx()) { print_message("ccx (calculix-ccx) not installed: run test skipped\n"); skip(); }
    hg_mesh *m = block(2, 1, 1);
    char *d = make_dir();
    static const hg_fea_fix fx[3] = {{"x0", 1, 1}, {"y0", 2, 2}, {"z0", 3, 3}};
    /* symmetry planes as in the fixture */
    int64_t y0[12], z0[12], ny = 0, nz = 0;
    for (int64_t v = 0; v < m->n_nodes; v++) {
        if (m->nodes[3 * v + 1] == 0) y0[ny++] = v;
        if (m->nodes[3 * v + 2] == 0) z0[nz++] = v;
    }
    OK_INT(hg_mesh_add_nset(m, "y0", y0, ny));
    OK_INT(hg_mesh_add_nset(m, "z0", z0, nz));
    hg_fea_material mat = {.name = "M", .elset = "left", .kind = HG_FEA_NEO_HOOKE, .c10 = 0.2, .d1 = 0.5};
    hg_fea_material mats[2] = {mat, mat};
    mats[1].name = "M2";
    mats[1].elset = "right";
    hg_fea_pressure pr = {"xmax", -0.016};
    hg_fea_model md = {.elem_name = "C3D8", .n_materials = 2, .materials = mats, .n_fixes = 3, .fixes = fx,
                    .n_pressures = 1, .pressures = &pr, .step = hg_fea_step_default(),
                    .print_displacements = true};
    char deck[256];
    snprintf(deck, sizeof deck, "%s/bar.inp", d);
    OK_INT(hg_fea_write_deck(m, &md, deck));
    hg_fea_run_result r;
    if (hg_fea_run_ccx(d, "bar", 60, &r)) fail_msg("ccx failed: %s\n%s", hg_error(), r.log_tail);
    assert_int_equal(r.exit_status, 0);
    assert_false(r.timed_out);
    assert_true(r.seconds > 0);
    char p[300];
    snprintf(p, sizeof p, "%s/bar.sta", d);
    hg_fea_sta sta;
    OK_INT(hg_fea_read_sta(p, &sta));
    assert_true(sta.n_increments >= 4);   /* 0.1, then at most 0.25 per increment */
    assert_near(sta.step_time, 1.0, 1e-9);
    snprintf(p, sizeof p, "%s/bar.dat", d);
    double s1[2], t;
    int64_t np;
    OK_INT(hg_fea_read_dat_stress(p, m, s1, NULL, NULL, &t, &np));
    assert_near(t, 1.0, 1e-9);
    assert_int_equal(np, 16);
    assert_near(s1[0], 0.016, 1e-7);
    assert_near(s1[1], 0.016, 1e-7);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
    hg_mesh_free(m);
}

/* An unconstrained body: ccx cannot solve it; the failure comes back with its log. */
static void test_run_failure_reported(void **state) {
    if (!have_ccx()) { print_message("ccx (calculix-ccx) not installed: run test skipped\n"); skip(); }
    hg_mesh *m = block(2, 1, 1);
    char *d = make_dir();
    hg_fea_material mats[2] = {{.name = "A", .elset = "left", .kind = HG_FEA_LINEAR_ELASTIC, .young = 1, .poisson = 0.3},
                            {.name = "B", .elset = "right", .kind = HG_FEA_LINEAR_ELASTIC, .young = 1, .poisson = 0.3}};
    hg_fea_pressure pr = {"xmax", 0.01};
    hg_fea_model md = {.elem_name = "C3D8", .n_materials = 2, .materials = mats, .n_pressures = 1,
                    .pressures = &pr, .step = hg_fea_step_default()};
    char deck[256];
    snprintf(deck, sizeof deck, "%s/free.inp", d);
    OK_INT(hg_fea_write_deck(m, &md, deck));
    hg_fea_run_result r;
    assert_int_equal(hg_fea_run_ccx(d, "free", 60, &r), -1);
    assert_false(r.timed_out);
    assert_true(r.exit_status != 0);
    assert_non_null(strstr(hg_error(), "exit status"));
    assert_true(strlen(r.log_tail) > 0);
    /* whatever ccx printed last, its results are not usable: no full load in the .sta */
    char p[300];
    snprintf(p, sizeof p, "%s/free.sta", d);
    hg_fea_sta sta = {0};
    if (hg_fea_read_sta(p, &sta) == 0) assert_true(sta.step_time < 1.0);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
    hg_mesh_free(m);
}

/* A stand-in for ccx in d: the shell script `script` as $CCX, and a deck d/job.inp. Returns
 * the CCX it replaces (for restore_ccx). */
static char *use_fake_ccx(const char *d, const char *script) {
    char fake[300], deck[300];
    snprintf(fake, sizeof fake, "%s/fake_ccx.sh", d);
    write_text(fake, script);
    assert_int_equal(chmod(fake, 0755), 0);
    snprintf(deck, sizeof deck, "%s/job.inp", d);
    write_text(deck, "*HEADING\n");
    const char *old = getenv("CCX");
    char *saved = old ? strdup(old) : NULL;
    setenv("CCX", fake, 1);
    return saved;
}

static void restore_ccx(char *saved) {
    if (saved) { setenv("CCX", saved, 1); free(saved); }
    else unsetenv("CCX");
}

/* The time limit kills a run (a stand-in ccx that sleeps), and a missing ccx is named. */
static void test_run_time_limit_and_missing(void **state) {
    char *d = make_dir();
    char *saved = use_fake_ccx(d, "#!/bin/sh\necho fake ccx starting\nsleep 30\n");
    hg_fea_run_result r;
    assert_int_equal(hg_fea_run_ccx(d, "job", 0.5, &r), -1);
    assert_true(r.timed_out);
    assert_true(r.seconds >= 0.5 && r.seconds < 10);
    assert_non_null(strstr(hg_error(), "time limit"));
    assert_non_null(strstr(r.log_tail, "fake ccx starting"));
    setenv("CCX", "/nonexistent/ccx", 1);
    assert_null(hg_fea_find_ccx());
    assert_int_equal(hg_fea_run_ccx(d, "job", 5, &r), -1);
    assert_non_null(strstr(hg_error(), "not found"));
    restore_ccx(saved);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
}

/* The watch stops a run at the first cut-back of the watched increment (a stand-in ccx that
 * writes its .sta like ccx, one line per attempt, then sleeps), and lets a run whose cut-back is
 * in another increment go on to its end. */
static void test_run_stops_at_watched_cutback(void **state) {
    char *d = make_dir();
    char *saved = use_fake_ccx(d, "#!/bin/sh\n"
                                  "if [ \"$WATCH_TEST_INC\" = none ]; then sleep 2; echo fake ccx done; exit 0; fi\n"
                                  "printf ' STEP INC ATT ITRS TOT TIME STEP TIME INC TIME\\n' > \"$2.sta\"\n"
                                  "printf '     1   1   1    3  0.1E+00  0.1E+00  0.1E+00\\n' >> \"$2.sta\"\n"
                                  "sleep 1\n"
                                  "printf '     2   %s   1U  60  0.1E+00  0.0E+00  0.1E+00\\n' \"$WATCH_TEST_INC\" >> \"$2.sta\"\n"
                                  "sleep 6\necho fake ccx done\n");
    hg_fea_run_result r;
    setenv("WATCH_TEST_INC", "1", 1);
    assert_int_equal(hg_fea_run_ccx_watch(d, "job", 60, 2, 1, &r), -1);
    assert_true(r.stopped_at_cutback);
    assert_false(r.timed_out);
    assert_true(r.seconds >= 1 && r.seconds < 5);   /* within a second or so of the line, not at the end (7 s) */
    assert_non_null(strstr(hg_error(), "increment 1 of step 2 was cut back"));
    assert_null(strstr(r.log_tail, "fake ccx done"));
    setenv("WATCH_TEST_INC", "2", 1);   /* another increment's cut-back: the run goes on */
    OK_INT(hg_fea_run_ccx_watch(d, "job", 60, 2, 1, &r));
    assert_false(r.stopped_at_cutback);
    assert_non_null(strstr(r.log_tail, "fake ccx done"));
    setenv("WATCH_TEST_INC", "1", 1);   /* no watch: the same cut-back does not stop it */
    OK_INT(hg_fea_run_ccx(d, "job", 60, &r));
    assert_false(r.stopped_at_cutback);
    /* that run's .sta, with the cut-back, is still there; a run that writes none (yet) must
     * not be stopped by it, nor leave it to be read as its own */
    char sta[320];
    snprintf(sta, sizeof sta, "%s/job.sta", d);
    assert_true(hg_fea_sta_cut_back(sta, 2, 1));
    setenv("WATCH_TEST_INC", "none", 1);
    OK_INT(hg_fea_run_ccx_watch(d, "job", 60, 2, 1, &r));
    assert_false(r.stopped_at_cutback);
    assert_int_equal(access(sta, F_OK), -1);
    unsetenv("WATCH_TEST_INC");
    restore_ccx(saved);
    assert_int_equal(test_rm_rf(d), 0);
    free(d);
}

static void test_result_vtu(void **state) {
    hg_mesh *m = block(2, 1, 1);
    double a[2] = {1.5, NAN}, u[36] = {0};
    const char *names[1] = {"max_principal_kPa"};
    const double *vals[1] = {a};
    const char *path = "/tmp/hg_fea_result_test.vtu";
    OK_INT(hg_fea_write_result_vtu(m, path, 1, names, vals, u));
    char *s = OK_PTR(test_slurp(path, NULL));
    assert_non_null(strstr(s, "Name=\"max_principal_kPa\""));
    assert_non_null(strstr(s, "Name=\"displacement\""));
    assert_non_null(strstr(s, "Name=\"component\""));
    free(s);
    hg_mesh *back = OK_PTR(hg_mesh_read_vtu(path));
    assert_int_equal(back->n_elems, 2);
    hg_mesh_free(back);
    remove(path);
    hg_mesh_free(m);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_principal_known_tensors),
        cmocka_unit_test(test_principal_rotated),
        cmocka_unit_test(test_percentile),
        cmocka_unit_test(test_read_sta),
        cmocka_unit_test(test_read_dat_stress),
        cmocka_unit_test(test_read_dat_errors),
        cmocka_unit_test(test_deck_keywords_and_line_rule),
        cmocka_unit_test(test_deck_refuses_bad_models),
        cmocka_unit_test(test_check_mesh),
        cmocka_unit_test(test_run_bar),
        cmocka_unit_test(test_run_failure_reported),
        cmocka_unit_test(test_run_time_limit_and_missing),
        cmocka_unit_test(test_run_stops_at_watched_cutback),
        cmocka_unit_test(test_result_vtu),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
