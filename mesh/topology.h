/* Mesh topology: edges (for graph convolution), hex -> tet split (for ARAP), element faces,
 * boundary faces, surface meshes extracted from named mesh_surfaces (with the map back to
 * volume nodes), node sets and sub-meshes of element sets.
 * All returned arrays are malloc'd and owned by the caller (free()); NULL / -1 + hg_error()
 * on failure. */
#ifndef HG_MESH_TOPOLOGY_H
#define HG_MESH_TOPOLOGY_H
#include "mesh.h"

/* Unique undirected edges of the elements (hex: its 12 edges, no face diagonals; tet: 6;
 * quad: 4; tri: 3), each stored (a, b) with a < b, rows sorted lexicographically.
 * Returns the (n_edges, 2) array, *n_edges set; an empty mesh gives a non-NULL empty array. */
int64_t *hg_mesh_edges(const hg_mesh *m, int64_t *n_edges);

/* The 6 positive tets of hex e around its diagonal 0-6, in VTK hex numbering:
 * (0,1,2,6) (0,2,3,6) (0,3,7,6) (0,7,4,6) (0,4,5,6) (0,5,1,6). */
extern const int hg_mesh_hex_tet_split[6][4];
/* (6 n_elems, 4) node indices of the tets of all hexes: tets 6e..6e+5 come from hex e. */
int64_t *hg_mesh_hex_to_tets(const hg_mesh *m, int64_t *n_tets);
/* The same as a TET4 mesh sharing the node array (copied) and ids; elsets map each hex to its
 * 6 tets; nsets are copied; surfaces are dropped (face ids differ). */
hg_mesh *hg_mesh_tetrahedralize(const hg_mesh *m);

/* Faces of an element type, 1-based Abaqus face ids 1..hg_mesh_n_faces(t):
 * hex8 (C3D8): 6 quads; tet4 (C3D4): 4 tris (1 = 1-2-3, 2 = 1-4-2, 3 = 2-4-3, 4 = 3-4-1);
 * quad4/tri3 shells: face 1 = SPOS (the element as is), 2 = SNEG (reversed).
 * hg_mesh_face_local fills the 0-based local node numbers of the face in Abaqus order (the
 * normal of that order points INTO a positive solid element) and returns the node count
 * (3 or 4), or -1 for a bad face id. */
int hg_mesh_n_faces(hg_mesh_elem_type t);
int hg_mesh_face_local(hg_mesh_elem_type t, int face, int local[4]);
/* Node indices of face `face` of element e, ordered with the OUTWARD normal (the reverse of
 * the Abaqus order for solids; as is for SPOS shells). Returns the node count or -1. */
int hg_mesh_face_nodes(const hg_mesh *m, int64_t e, int face, int64_t nodes[4]);

/* Boundary of a solid (hex/tet) mesh: faces used by exactly one element, optionally only
 * among the elements of `elset` (NULL: all). Fills *out (name NULL, caller frees with
 * hg_mesh_surface_clear); faces are ordered by element, then face id. */
int hg_mesh_boundary_surface(const hg_mesh *m, const hg_mesh_set *elset, hg_mesh_surface *out);
void hg_mesh_surface_clear(hg_mesh_surface *s);
/* hg_mesh_boundary_surface added to the mesh as a named surface. */
int hg_mesh_add_boundary_surface(hg_mesh *m, const char *name, const hg_mesh_set *elset);

/* A surface as its own QUAD4 (hex faces) or TRI3 (tet faces) mesh with compact node numbers
 * 0..n-1 in order of first use, faces oriented outward, plus vol_nodes (n): the volume node
 * of each surface node, so that surface positions are gathered from (deformed) volume
 * positions as xyz_surf[i] = xyz_vol[vol_nodes[i]] (hg_mesh_gather_nodes, or an index op on a
 * tensor). *vol_nodes is malloc'd (caller frees). */
hg_mesh *hg_mesh_extract_surface(const hg_mesh *m, const hg_mesh_surface *s, int64_t **vol_nodes);
/* Gather rows: out[i, :] = xyz[map[i], :] for i < n (3 columns, double). */
void hg_mesh_gather_nodes(const double *xyz, const int64_t *map, int64_t n, double *out);

/* Sorted unique node indices used by the elements of an element set (NULL: all elements). */
int64_t *hg_mesh_elset_nodes(const hg_mesh *m, const hg_mesh_set *elset, int64_t *n);
/* Sorted unique node indices of the faces of a surface. */
int64_t *hg_mesh_surface_nodes(const hg_mesh *m, const hg_mesh_surface *s, int64_t *n);
/* Per element: index in names[0..n_names) of the first of those element sets containing it,
 * -1 when none (a component id for colouring and per-component statistics). Missing names
 * are an error. */
int hg_mesh_elset_labels(const hg_mesh *m, const char *const *names, int n_names, int32_t *out);

/* The elements of `elset` as their own mesh with compact node numbers (order of first use),
 * element and node file ids kept; elsets and nsets restricted to what survives (empty ones
 * dropped), surfaces restricted to faces of kept elements. *vol_nodes (may be NULL: not
 * wanted) maps new node -> old node; malloc'd. */
hg_mesh *hg_mesh_submesh(const hg_mesh *m, const hg_mesh_set *elset, int64_t **vol_nodes);

#endif
