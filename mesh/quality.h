/* Element quality exactly as VTK's vtkMeshQuality (Verdict): hex scaled Jacobian and skew,
 * tet scaled Jacobian; per-element arrays and per-component (element set) summaries.
 * The paper reports 1 - scaled Jacobian and skew as mean(std) over elements. */
#ifndef HG_MESH_QUALITY_H
#define HG_MESH_QUALITY_H
#include <stdio.h>
#include "mesh.h"

/* Hex nodes in VTK order (0-1-2-3 bottom, 4-5-6-7 top). Unit cube: 1 and 0.
 * Degenerate elements get Verdict's 1e30 (collapsed edge or flat hex: scaled Jacobian; a
 * vanishing principal axis: skew), exactly as vtkMeshQuality reports them. */
double hg_mesh_hex_scaled_jacobian(const double p[8][3]);
double hg_mesh_hex_skew(const double p[8][3]);
/* Verdict's tet scaled Jacobian: 6V sqrt(2) / max over corners of the product of the three
 * edge lengths there, so a regular tet gives 1. */
double hg_mesh_tet_scaled_jacobian(const double p[4][3]);

typedef enum { HG_MESH_Q_SCALED_JACOBIAN = 0, HG_MESH_Q_SKEW = 1 } hg_mesh_quality_metric;
/* out[e] for every element (hex: both; tet: scaled Jacobian only). 0 or -1. */
int hg_mesh_quality(const hg_mesh *m, hg_mesh_quality_metric metric, double *out);

typedef struct hg_mesh_stats {
    int64_t count;
    double mean, std;       /* std: population (divide by count), as numpy.std */
    double min, max;
    int64_t n_negative;     /* values < 0: inverted elements for the scaled Jacobian */
} hg_mesh_stats;
/* Statistics of values[ids[i]] (ids NULL: values[0..n)). count 0 gives zeros. */
hg_mesh_stats hg_mesh_stats_of(const double *values, const int64_t *ids, int64_t n);

/* Per-component summary of one metric: one row per element set (or the whole mesh). */
typedef struct hg_mesh_quality_summary {
    const char *name;       /* the elset's name (points into the mesh) or "all" */
    hg_mesh_stats stats;
} hg_mesh_quality_summary;
/* rows[0] = all elements, rows[1 + s] = m->elsets[s]; rows needs 1 + m->n_elsets entries.
 * Returns the number of rows or -1. */
int hg_mesh_quality_summaries(const hg_mesh *m, hg_mesh_quality_metric metric,
                              hg_mesh_quality_summary *rows);

/* A table as the paper reports it, one line per row of hg_mesh_quality_summaries:
 *   set  elements  1-SJ mean (std)  skew mean (std)  SJ min  inverted
 * (skew columns only for hex meshes). Returns 0 or -1. */
int hg_mesh_quality_print(FILE *f, const hg_mesh *m);

#endif
