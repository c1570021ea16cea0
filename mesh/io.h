/* Mesh file formats: Abaqus/CalculiX .inp (read, write), VTK legacy .vtk and XML .vtu
 * (read: surfaces, volume meshes and point clouds; write: with per-cell and per-point data).
 * Readers return a new mesh (hg_mesh_free) or NULL with hg_error() = "file:line: what";
 * writers write `path.tmp` and rename it, so a failed write leaves nothing partial, and
 * return 0 or -1. */
#ifndef HG_MESH_IO_H
#define HG_MESH_IO_H
#include <stdbool.h>
#include <stdio.h>
#include "mesh.h"

/* ---- Abaqus .inp ----
 * Reads *NODE, *ELEMENT (TYPE=C3D8|C3D8R|C3D8I|C3D4|S4|S4R|S3, ELSET=), *ELSET, *NSET (with or
 * without GENERATE), *SURFACE TYPE=ELEMENT (lines "elset, S3" or "element id, S3"; S1..S6,
 * SPOS, SNEG), comments, continuation lines (after a trailing comma), any case,
 * HyperMesh headers; set lines may name other sets; *NSET, ELSET=e takes the nodes of e.
 * Other keywords (*MATERIAL, *STEP, ...) and their data are skipped; *INCLUDE is refused. One element type per mesh (C3D8* -> HEX8, C3D4 -> TET4, S4* ->
 * QUAD4, S3 -> TRI3). File ids are kept in node_ids / elem_ids; the element type name read
 * (e.g. "C3D8I") is kept in m->elem_name, and the writer reuses it. */
hg_mesh *hg_mesh_read_inp(const char *path);

typedef struct hg_mesh_inp_opts {
    const char *heading;    /* *HEADING text (NULL: "hexgrad mesh") */
    const char *elem_name;  /* Abaqus element type (NULL: m->elem_name if set, else C3D8I
                               for hex, C3D4, S4, S3) */
    bool no_sets;           /* skip *ELSET / *NSET / *SURFACE */
} hg_mesh_inp_opts;
/* Writes *HEADING, *NODE, *ELEMENT (ELSET=EALL unless the mesh has a set of that name), every
 * elset, nset and surface (S1..S6, shells SPOS/SNEG); at most 16 entries per data line
 * (CalculiX's limit; a deck written so ran in ccx 2.20 with *DSLOAD on a surface). Append
 * materials and steps after it. Refuses non-finite coordinates. opts may be NULL. */
int hg_mesh_write_inp(const hg_mesh *m, const char *path, const hg_mesh_inp_opts *opts);
/* The same into an open stream (path only names the file in messages), for writers that
 * append more keywords before committing the file (the FEA deck). 0 or -1. */
int hg_mesh_write_inp_stream(FILE *f, const hg_mesh *m, const char *path, const hg_mesh_inp_opts *opts);

/* ---- VTK ----
 * Written files state their coordinate system as 3D Slicer reads it (vtkMRMLModelStorageNode):
 * RAS (the world of NIfTI images, hence of every mesh here), as "SPACE=RAS" in a .vtk's header
 * line and as a field-data string array SPACE = "RAS" in a .vtu. Untagged files Slicer takes
 * as LPS. */
typedef struct hg_mesh_array {
    const char *name;
    int ncomp;              /* components per tuple (1 scalar, 3 vector) */
    const double *values;   /* (n, ncomp): n = n_elems (cell data) or n_nodes (point data) */
} hg_mesh_array;

typedef struct hg_mesh_vtk_opts {
    bool binary;            /* .vtu only: base64 "binary" inline data (else ASCII) */
    int n_cell;
    const hg_mesh_array *cell; /* per-element arrays, e.g. quality */
    int n_point;
    const hg_mesh_array *point;
    bool elset_labels;      /* add an Int32 cell array "component": index in m->elsets of
                               the first set containing each element (a set of all elements,
                               as EALL, only where no other set does), -1 none; and its
                               legend as dataset field data, one Int32 array per set used,
                               named "component:NAME", holding that index (set names:
                               printable ASCII without blanks, <>&"'%\) */
} hg_mesh_vtk_opts;

/* XML UnstructuredGrid (.vtu). opts may be NULL (ASCII, no data). */
int hg_mesh_write_vtu(const hg_mesh *m, const char *path, const hg_mesh_vtk_opts *opts);
/* Legacy ASCII .vtk: UNSTRUCTURED_GRID for solids, POLYDATA for quad/tri surfaces and point
 * clouds (VERTICES). Binary flag ignored. */
int hg_mesh_write_vtk(const hg_mesh *m, const char *path, const hg_mesh_vtk_opts *opts);

/* Legacy .vtk (ASCII or BINARY; POLYDATA with POLYGONS/VERTICES, or UNSTRUCTURED_GRID) and
 * XML .vtu / .vtp (ASCII or base64 binary, no compression: compressed files are rejected
 * with a message saying so). Surfaces mixing triangles and quads are triangulated; a file
 * with only points (or vertex cells) gives a HG_MESH_POINTS mesh with no elements. A volume
 * mesh with a "component" cell array and its "component:NAME" legend (as written above)
 * gets its element sets back, in the legend's order. */
hg_mesh *hg_mesh_read_vtk(const char *path);
hg_mesh *hg_mesh_read_vtu(const char *path);

/* By extension: .inp, .vtk, .vtu, .vtp. */
hg_mesh *hg_mesh_read(const char *path);
int hg_mesh_write(const hg_mesh *m, const char *path, const hg_mesh_vtk_opts *opts);

#endif
