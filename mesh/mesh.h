/* Meshes: nodes, one element type, named element and node sets.
 * Plain heap memory (malloc), owned by the mesh: hg_mesh_free() releases all of it.
 * Indices are 0-based in memory; file ids (1-based in Abaqus) are kept for round trips.
 * Node order of hex8 and quad4 follows VTK (= Abaqus): hex 0-1-2-3 bottom, 4-5-6-7 top. */
#ifndef HG_MESH_H
#define HG_MESH_H
#include <stdbool.h>
#include <stdint.h>

typedef enum { HG_MESH_HEX8 = 0, HG_MESH_TET4 = 1, HG_MESH_QUAD4 = 2, HG_MESH_TRI3 = 3, HG_MESH_POINTS = 4 } hg_mesh_elem_type;

static inline int hg_mesh_nodes_per_elem(hg_mesh_elem_type t) {
    static const int n[] = {8, 4, 4, 3, 0};
    return n[t];
}
const char *hg_mesh_elem_type_name(hg_mesh_elem_type t);

typedef struct hg_mesh_set {
    char *name;          /* e.g. "wall", "leaflet1", "commissure1" */
    int64_t *ids;        /* 0-based element (elset) or node (nset) indices */
    int64_t n;
} hg_mesh_set;

/* A surface made of element faces, as Abaqus *SURFACE, TYPE=ELEMENT: face numbers are the
 * 1-based Abaqus/CalculiX face ids of the element type (C3D8: 1 = 1-2-3-4, 2 = 5-8-7-6,
 * 3 = 1-5-6-2, 4 = 2-6-7-3, 5 = 3-7-8-4, 6 = 4-8-5-1 in 1-based node numbers). Used for the
 * base surface of each component ("wall_base", "leaflet1_base", ...) and for FEA loads. */
typedef struct hg_mesh_surface {
    char *name;
    int64_t *elem;       /* 0-based element indices */
    int8_t *face;        /* 1-based face ids */
    int64_t n;
} hg_mesh_surface;

typedef struct hg_mesh {
    int64_t n_nodes;
    double *nodes;       /* (n_nodes, 3), mm in world coordinates */
    hg_mesh_elem_type type;
    int64_t n_elems;
    int64_t *elems;      /* (n_elems, nodes_per_elem), 0-based node indices */
    int n_elsets, n_nsets;
    hg_mesh_set *elsets; /* components: "wall", "leaflet1".."leaflet3", ... */
    hg_mesh_set *nsets;  /* landmarks, boundary rings, ... */
    int n_surfaces;
    hg_mesh_surface *surfaces;
    int64_t *node_ids;   /* file ids of nodes (NULL: 1..n) */
    int64_t *elem_ids;   /* file ids of elements (NULL: 1..n) */
    char elem_name[16];  /* element type as read from / to write to a file, e.g. "C3D8I"
                            ("": the default for the type) */
} hg_mesh;

/* Allocate a mesh with zeroed arrays for n_nodes and n_elems; NULL (hg_error) on failure. */
hg_mesh *hg_mesh_new(int64_t n_nodes, hg_mesh_elem_type type, int64_t n_elems);
void hg_mesh_free(hg_mesh *m);
hg_mesh *hg_mesh_clone(const hg_mesh *m);
/* Add a copy of ids as a named set; returns 0 or -1. */
int hg_mesh_add_elset(hg_mesh *m, const char *name, const int64_t *ids, int64_t n);
int hg_mesh_add_nset(hg_mesh *m, const char *name, const int64_t *ids, int64_t n);
const hg_mesh_set *hg_mesh_find_elset(const hg_mesh *m, const char *name);
const hg_mesh_set *hg_mesh_find_nset(const hg_mesh *m, const char *name);
int hg_mesh_add_surface(hg_mesh *m, const char *name, const int64_t *elem, const int8_t *face, int64_t n);
const hg_mesh_surface *hg_mesh_find_surface(const hg_mesh *m, const char *name);
/* Axis-aligned bounding box of the nodes: lo[3], hi[3]. 0, or -1 when there are no nodes. */
int hg_mesh_bbox(const hg_mesh *m, double lo[3], double hi[3]);

#endif
