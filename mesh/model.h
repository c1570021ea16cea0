/* Mesh conveniences for model authors: a structured hex box to start from, its boundary faces
 * as an index array, the nodes as a tensor and back, and the tets of a solid mesh.
 *
 * Index arrays are int64, row-major, allocated in the caller's arena (the form every op taking
 * indices expects: hg_sample_surface's faces, hg_tet_rest_new's tets, hg_index_select's idx).
 * Errors: NULL / -1 with hg_error() saying what is wrong. */
#ifndef HG_MESH_MODEL_H
#define HG_MESH_MODEL_H
#include "mesh.h"
#include "../tensor/tensor.h"

/* A structured HEX8 box of nx * ny * nz cells spanning [origin, origin + size] (size > 0 per
 * axis; origin NULL = 0). Node (i, j, k), 0 <= i <= nx, ..., is node i + (nx + 1) (j + (ny + 1) k);
 * cell (i, j, k) is element i + nx (j + ny k), positively oriented (VTK order). The boundary
 * (the 2 (nx ny + ny nz + nz nx) outer faces) is the mesh surface "boundary". hg_mesh_free(). */
hg_mesh *hg_mesh_box(int64_t nx, int64_t ny, int64_t nz, const double size[3], const double origin[3]);

/* The boundary faces of a HEX8 (quads) or TET4 (triangles) mesh: (*n_faces, k) node indices,
 * k = 4 or 3 (*verts_per_face, may be NULL), each face ordered with its normal pointing out
 * of the solid; faces ordered by element, then face id. In arena a. */
int64_t *hg_mesh_boundary_faces(hg_arena *a, const hg_mesh *m, int64_t *n_faces, int *verts_per_face);

/* The nodes as a new (n_nodes, 3) tensor of dtype dt in arena a (a copy; no gradient). */
hg_tensor *hg_mesh_nodes_to_tensor(hg_arena *a, const hg_mesh *m, hg_dtype dt);
/* Copy an (n_nodes, 3) tensor of either dtype into the mesh's nodes (e.g. a fitted
 * prediction, before writing or measuring it). Refuses another shape or a non-finite value
 * (the mesh is then unchanged). 0 or -1. */
int hg_mesh_nodes_from_tensor(hg_mesh *m, const hg_tensor *x);

/* The tets of a solid mesh: (*n_tets, 4) node indices in arena a. HEX8: 6 positive tets per
 * hex around its diagonal 0-6, tets 6e..6e+5 from hex e (the split of hg_mesh_hex_to_tets and
 * hg_hex_to_tets, hg_mesh_hex_tet_split); TET4: the elements themselves. The input of
 * hg_tet_rest_new (ARAP, validity energy). */
int64_t *hg_mesh_tets(hg_arena *a, const hg_mesh *m, int64_t *n_tets);

#endif
