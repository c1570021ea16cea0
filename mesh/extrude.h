/* Structured hex blocks: a (nu x nv) grid of surface points extruded along per-node vectors
 * in `layers` layers. The building block of layered shells (vessel walls, leaflets, ...).
 *
 * Grid layout everywhere: point (i, j) of a grid is at index j * nu + i (u fastest), each
 * point three doubles. Block node (i, j, l), l = 0 (the base grid) .. layers, is node
 * node0 + (l * nv + j) * nu + i; cell (i, j, l) is element elem0 + (l * (nv - 1) + j) * cu + i
 * with cu = nu - 1 cells along u (nu when u is periodic: the last cell joins i = nu-1 to 0).
 *
 * Every hex is positively oriented (VTK order: base quad 0-1-2-3, the next layer 4-5-6-7):
 * when the extrusion points against dP/du x dP/dv the quad is walked the other way round
 * (`flipped`), so the face id of each side depends on it: ask hg_mesh_block_face(). */
#ifndef HG_MESH_EXTRUDE_H
#define HG_MESH_EXTRUDE_H
#include <stdbool.h>
#include <stdint.h>
#include "mesh.h"

typedef enum {
    HG_MESH_SIDE_BASE = 0, /* layer 0: the grid extruded from */
    HG_MESH_SIDE_TOP,     /* layer `layers` */
    HG_MESH_SIDE_U0,      /* i = 0      (none when periodic in u) */
    HG_MESH_SIDE_U1,      /* i = nu - 1 (none when periodic in u) */
    HG_MESH_SIDE_V0,      /* j = 0 */
    HG_MESH_SIDE_V1       /* j = nv - 1 */
} hg_mesh_block_side;

typedef struct hg_mesh_block {
    int nu, nv, layers;
    bool periodic_u;
    bool flipped;         /* set by hg_mesh_block_extrude */
    int64_t node0, elem0; /* where the block starts in the mesh */
} hg_mesh_block;

static inline int hg_mesh_block_cells_u(const hg_mesh_block *b) { return b->periodic_u ? b->nu : b->nu - 1; }
static inline int64_t hg_mesh_block_n_nodes(const hg_mesh_block *b) {
    return (int64_t)b->nu * b->nv * (b->layers + 1);
}
static inline int64_t hg_mesh_block_n_elems(const hg_mesh_block *b) {
    return (int64_t)hg_mesh_block_cells_u(b) * (b->nv - 1) * b->layers;
}
static inline int64_t hg_mesh_block_node(const hg_mesh_block *b, int i, int j, int l) {
    return b->node0 + ((int64_t)l * b->nv + j) * b->nu + i;
}
static inline int64_t hg_mesh_block_elem(const hg_mesh_block *b, int i, int j, int l) {
    return b->elem0 + ((int64_t)l * (b->nv - 1) + j) * hg_mesh_block_cells_u(b) + i;
}

/* Check the block's sizes (nu, nv >= 2, periodic needs nu >= 3, layers >= 1) and that it
 * fits in m; 0 or -1 (hg_error). */
int hg_mesh_block_check(const hg_mesh *m, const hg_mesh_block *b);

/* Write the block's nodes and hexes into m (a HG_MESH_HEX8 mesh allocated large enough):
 * node (i, j, l) = base(i, j) + frac[l] * dir(i, j), frac increasing from 0 to 1 (NULL:
 * uniform l / layers). base and dir are (nv * nu) points. Sets b->flipped from the majority
 * sign of dir . (dP/du x dP/dv); 0 or -1 (hg_error: bad sizes, non-finite input, or frac
 * not increasing). Node positions may be edited afterwards: the topology does not depend on
 * them. */
int hg_mesh_block_extrude(hg_mesh *m, hg_mesh_block *b, const double *base, const double *dir,
                          const double *frac);

/* Abaqus/CalculiX face id (1..6, mesh.h) of the cells' face on `side`. */
int8_t hg_mesh_block_face(const hg_mesh_block *b, hg_mesh_block_side side);
/* The faces on `side` (cells along it, all layers for the four lateral sides): writes up to
 * their number into elem/face (either may be NULL) and returns the number. */
int64_t hg_mesh_block_side_faces(const hg_mesh_block *b, hg_mesh_block_side side, int64_t *elem,
                                 int8_t *face);
/* Add those faces as a named surface of m; 0 or -1. */
int hg_mesh_block_add_surface(hg_mesh *m, const hg_mesh_block *b, hg_mesh_block_side side, const char *name);
/* Add the nodes of `side` (every layer for lateral sides, the one grid for base/top) as a
 * node set; 0 or -1. */
int hg_mesh_block_add_side_nset(hg_mesh *m, const hg_mesh_block *b, hg_mesh_block_side side, const char *name);

/* Unit normals normalize(dP/du x dP/dv) of a structured grid of points p (nv * nu), central
 * differences inside and one-sided ones on the borders (wrapping around in u if periodic).
 * 0, or -1 (hg_error) where a normal is undefined (coincident points). */
int hg_mesh_grid_normals(int nu, int nv, bool periodic_u, const double *p, double *n);

/* A new mesh holding just one extruded block (node0 = elem0 = 0), with the element set
 * "block" and the surface "base"; NULL (hg_error) on failure. */
hg_mesh *hg_mesh_extrude_grid(int nu, int nv, bool periodic_u, int layers, const double *base,
                              const double *dir, const double *frac);

#endif
