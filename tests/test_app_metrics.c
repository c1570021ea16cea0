/* Evaluation metrics on a case worked out by hand: four unit cubes, one per component, whose
 * base surface is the bottom face (z = 0); the ground truth of each is the same unit square
 * 2 mm higher. Every predicted point is then 2 mm from the ground truth plane right above it,
 * so CD = HD = 2 (up to the sampling of the ground truth: the nearest sample lies within a
 * few hundredths of a mm of the point right above); a cube has scaled Jacobian 1 and skew 0;
 * the landmark errors are exact distances. */
#include "testutil.h"
#include "apps/valve/eval.h"
#include "apps/valve/metrics.h"

/* Points per surface. Every prediction point is 2 mm from the whole ground-truth square, so
 * the nearest-point search cannot prune and costs N^2: 2,000 points keep it fast (valgrind
 * included) while the sampling error of CD stays ~1e-4 mm (r^2 / 4 for a gap r ~ 0.02). */
#define N_POINTS 2000

static hg_mesh *cubes(double lift) {
    hg_mesh *m = hg_mesh_new(32, HG_MESH_HEX8, 4);
    for (int c = 0; c < 4; c++) {
        for (int v = 0; v < 8; v++) {
            double x = (v == 1 || v == 2 || v == 5 || v == 6), y = (v == 2 || v == 3 || v == 6 || v == 7), z = v >= 4;
            double *p = m->nodes + 3 * (8 * c + v);
            p[0] = x + 3.0 * c; p[1] = y; p[2] = z + lift;
            m->elems[8 * c + v] = 8 * c + v;
        }
        int64_t e = c;
        int8_t face = 1; /* Abaqus face 1 = nodes 1-2-3-4: the bottom */
        hg_mesh_add_elset(m, valve_components[c], &e, 1);
        char name[64];
        snprintf(name, sizeof name, "%s_base", valve_components[c]);
        hg_mesh_add_surface(m, name, &e, &face, 1);
    }
    return m;
}

static void test_hand_computed_case(void **state) {
    hg_mesh *pred = OK_PTR(cubes(0));
    valve_case gt = {0};
    strcpy(gt.name, "hand");
    for (int c = 0; c < 4; c++) { /* ground truth: the bottom square of cube c, 2 mm up */
        hg_mesh *q = OK_PTR(hg_mesh_new(4, HG_MESH_QUAD4, 1));
        const double xy[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
        for (int v = 0; v < 4; v++) {
            q->nodes[3 * v] = xy[v][0] + 3.0 * c; q->nodes[3 * v + 1] = xy[v][1]; q->nodes[3 * v + 2] = 2;
            q->elems[v] = v;
        }
        gt.gt[c] = q;
    }
    /* landmarks: node 0 of cube c (c < 3) and node 6, shifted by known offsets */
    int64_t nodes[VALVE_N_LANDMARKS] = {0, 8, 16, 6, 14, 22};
    const double shift[VALVE_N_LANDMARKS][3] = {{3, 4, 0}, {0, 0, 0}, {1, 0, 0}, {0, 0, 2}, {1, 2, 2}, {0, 0, 0.5}};
    gt.has_landmarks = true;
    for (int l = 0; l < VALVE_N_LANDMARKS; l++)
        for (int d = 0; d < 3; d++) gt.landmarks[l][d] = pred->nodes[3 * nodes[l] + d] + shift[l][d];
    valve_case_metrics m;
    OK_INT(valve_case_metrics_compute(pred, &gt, nodes, N_POINTS, 3, &m));
    const double corr[VALVE_N_LANDMARKS] = {5, 0, 1, 2, 3, 0.5};
    for (int c = 0; c < 4; c++) {
        assert_near(m.cd[c], 2.0, 2e-3);
        assert_true(m.cd[c] >= 2.0);          /* no point is closer than the plane */
        assert_near(m.hd[c], 2.0, 2e-2);
        assert_near(m.one_minus_jac[c], 0.0, 1e-12);
        assert_near(m.skew[c], 0.0, 1e-12);
        assert_int_equal(m.inverted[c], 0);
    }
    for (int l = 0; l < VALVE_N_LANDMARKS; l++) assert_near(m.corr[l], corr[l], 1e-12);
    /* a second "model" 1 mm further off: its CD is 3, and the report's t-test sees it */
    hg_mesh *pred2 = OK_PTR(cubes(-1));
    valve_case_metrics m2;
    OK_INT(valve_case_metrics_compute(pred2, &gt, nodes, N_POINTS, 3, &m2));
    for (int c = 0; c < 4; c++) assert_near(m2.cd[c], 3.0, 2e-3);
    const valve_case_metrics *cm[2] = {&m, &m2};
    const char *labels[2] = {"near", "far"};
    char *md = OK_PTR(valve_eval_report(labels, 2, cm, 1));
    assert_non_null(strstr(md, "| near | 2.00"));
    assert_non_null(strstr(md, "| far | 3.00"));
    free(md);
    /* a prediction without the template's sets is refused */
    hg_mesh *bare = OK_PTR(hg_mesh_new(8, HG_MESH_HEX8, 1));
    assert_int_equal(valve_case_metrics_compute(bare, &gt, nodes, 100, 3, &m), -1);
    assert_non_null(strstr(hg_error(), "lacks element set wall"));
    hg_mesh_free(bare);
    hg_mesh_free(pred2);
    hg_mesh_free(pred);
    valve_case_free(&gt);
}

int main(void) {
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_hand_computed_case)};
    return cmocka_run_group_tests_name("app_metrics", tests, NULL, NULL);
}
