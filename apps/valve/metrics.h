/* The evaluation metrics of the paper (section 3.3, Table 1), per case and component:
 *   CD    symmetric Chamfer distance with plain (not squared) distances, divided by 2, mm:
 *         (mean_a min_b |a - b| + mean_b min_a |a - b|) / 2 between points sampled on the
 *         predicted base surface and on the ground truth surface;
 *   HD    Hausdorff distance, the larger of both directed ones, mm;
 *   Corr  landmark correspondence: |node - landmark| for the 3 commissures and 3 hinges, mm;
 *   1-Jac one minus the hex scaled Jacobian (Verdict), mean over the component's elements;
 *   Skew  hex skew (Verdict), mean over the component's elements. */
#ifndef VALVE_METRICS_H
#define VALVE_METRICS_H
#include "apps/valve/dataset.h"

typedef struct valve_case_metrics {
    double cd[VALVE_N_COMP], hd[VALVE_N_COMP];
    double one_minus_jac[VALVE_N_COMP], skew[VALVE_N_COMP];
    double corr[VALVE_N_LANDMARKS];     /* NaN when the case has no landmarks */
    int64_t inverted[VALVE_N_COMP];     /* elements with scaled Jacobian < 0 */
} valve_case_metrics;

/* pred: the predicted mesh (world mm) with the template's sets ("<comp>_base" surfaces and
 * component element sets); landmark_nodes: the template's landmark nodes. n_points are
 * sampled on each surface (predicted and ground truth) with a generator seeded by `seed`.
 * 0 or -1. */
int valve_case_metrics_compute(const hg_mesh *pred, const valve_case *gt, const int64_t landmark_nodes[VALVE_N_LANDMARKS],
                               int64_t n_points, uint64_t seed, valve_case_metrics *out);

/* n area-weighted points (n, 3) on a quad/tri surface mesh (hg_sample_surface), or the nodes of a point cloud
 * drawn with replacement (malloc'd). */
double *valve_surface_points(const hg_mesh *surf, int64_t n, uint64_t seed);

#endif
