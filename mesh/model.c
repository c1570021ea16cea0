/* Mesh conveniences for model authors (model.h): thin layers over mesh.h and topology.h that
 * hand results over in the forms the ops take (tensors, int64 index arrays in an arena). */
#include "mesh/model.h"
#include <math.h>
#include <string.h>
#include <stdlib.h>
#include "mesh/topology.h"
#include "tensor/error.h"

hg_mesh *hg_mesh_box(int64_t nx, int64_t ny, int64_t nz, const double size[3], const double origin[3]) {
    if (nx < 1 || ny < 1 || nz < 1) {
        hg_fail("hg_mesh_box: %lld x %lld x %lld cells (at least 1 per axis)", (long long)nx,
                (long long)ny, (long long)nz);
        return NULL;
    }
    if (nx > 4096 || ny > 4096 || nz > 4096 || nx * ny * nz > ((int64_t)1 << 28)) {
        hg_fail("hg_mesh_box: %lld x %lld x %lld cells is too many", (long long)nx, (long long)ny,
                (long long)nz);
        return NULL;
    }
    if (!size || !(size[0] > 0 && size[1] > 0 && size[2] > 0) || !isfinite(size[0] + size[1] + size[2])) {
        hg_fail("hg_mesh_box: the size must be positive and finite on every axis");
        return NULL;
    }
    const double o[3] = {origin ? origin[0] : 0, origin ? origin[1] : 0, origin ? origin[2] : 0};
    if (!isfinite(o[0] + o[1] + o[2])) { hg_fail("hg_mesh_box: the origin is not finite"); return NULL; }
    int64_t px = nx + 1, py = ny + 1, pz = nz + 1;
    hg_mesh *m = hg_mesh_new(px * py * pz, HG_MESH_HEX8, nx * ny * nz);
    if (!m) return NULL;
    for (int64_t k = 0; k < pz; k++)
        for (int64_t j = 0; j < py; j++)
            for (int64_t i = 0; i < px; i++) {
                double *p = m->nodes + 3 * (i + px * (j + py * k));
                p[0] = o[0] + size[0] * (double)i / (double)nx;
                p[1] = o[1] + size[1] * (double)j / (double)ny;
                p[2] = o[2] + size[2] * (double)k / (double)nz;
            }
    /* VTK hex: 0-1-2-3 counter-clockwise at the bottom (k), 4-7 above them (k + 1). */
    static const int corner[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                     {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
    for (int64_t k = 0; k < nz; k++)
        for (int64_t j = 0; j < ny; j++)
            for (int64_t i = 0; i < nx; i++) {
                int64_t *e = m->elems + 8 * (i + nx * (j + ny * k));
                for (int c = 0; c < 8; c++)
                    e[c] = (i + corner[c][0]) + px * ((j + corner[c][1]) + py * (k + corner[c][2]));
            }
    if (hg_mesh_add_boundary_surface(m, "boundary", NULL)) { hg_mesh_free(m); return NULL; }
    return m;
}

int64_t *hg_mesh_boundary_faces(hg_arena *a, const hg_mesh *m, int64_t *n_faces, int *verts_per_face) {
    *n_faces = 0;
    if (!a) { hg_fail("hg_mesh_boundary_faces: NULL arena"); return NULL; }
    hg_mesh_surface s;
    if (hg_mesh_boundary_surface(m, NULL, &s)) return NULL;
    int k = m->type == HG_MESH_HEX8 ? 4 : 3;
    int64_t *faces = hg_arena_alloc(a, (size_t)(s.n * k + 1) * sizeof *faces);
    if (!faces) { hg_mesh_surface_clear(&s); hg_fail("hg_mesh_boundary_faces: out of memory"); return NULL; }
    for (int64_t f = 0; f < s.n; f++) {
        int64_t nodes[4];
        hg_mesh_face_nodes(m, s.elem[f], s.face[f], nodes);
        memcpy(faces + f * k, nodes, (size_t)k * sizeof *faces);
    }
    *n_faces = s.n;
    if (verts_per_face) *verts_per_face = k;
    hg_mesh_surface_clear(&s);
    return faces;
}

hg_tensor *hg_mesh_nodes_to_tensor(hg_arena *a, const hg_mesh *m, hg_dtype dt) {
    if (!m) { hg_fail("hg_mesh_nodes_to_tensor: NULL mesh"); return NULL; }
    hg_tensor *x = hg_tensor_new(a, dt, HG_SHAPE(m->n_nodes, 3));
    if (!x) return NULL;
    for (int64_t i = 0; i < x->numel; i++) hg_tensor_set(x, i, m->nodes[i]);
    return x;
}

int hg_mesh_nodes_from_tensor(hg_mesh *m, const hg_tensor *x) {
    char sh[96];
    if (!m || !x) return hg_fail("hg_mesh_nodes_from_tensor: NULL %s", m ? "tensor" : "mesh");
    if (x->ndim != 2 || x->shape[0] != m->n_nodes || x->shape[1] != 3)
        return hg_fail("hg_mesh_nodes_from_tensor: the tensor is %s, the mesh has (%lld, 3) nodes",
                       hg_tensor_shape_str(x, sh, sizeof sh), (long long)m->n_nodes);
    for (int64_t i = 0; i < x->numel; i++)
        if (!isfinite(hg_tensor_get(x, i)))
            return hg_fail("hg_mesh_nodes_from_tensor: node %lld is not finite", (long long)(i / 3));
    for (int64_t i = 0; i < x->numel; i++) m->nodes[i] = hg_tensor_get(x, i);
    return 0;
}

int64_t *hg_mesh_tets(hg_arena *a, const hg_mesh *m, int64_t *n_tets) {
    *n_tets = 0;
    if (!a || !m) { hg_fail("hg_mesh_tets: NULL %s", a ? "mesh" : "arena"); return NULL; }
    if (m->type != HG_MESH_HEX8 && m->type != HG_MESH_TET4) {
        hg_fail("hg_mesh_tets: a hex8 or tet4 mesh is needed (got %s)", hg_mesh_elem_type_name(m->type));
        return NULL;
    }
    int64_t n = m->type == HG_MESH_HEX8 ? 6 * m->n_elems : m->n_elems;
    int64_t *tets = hg_arena_alloc(a, (size_t)(n * 4 + 1) * sizeof *tets);
    if (!tets) { hg_fail("hg_mesh_tets: out of memory"); return NULL; }
    if (m->type == HG_MESH_TET4) {
        memcpy(tets, m->elems, (size_t)n * 4 * sizeof *tets);
    } else {
        int64_t nt;
        int64_t *t = hg_mesh_hex_to_tets(m, &nt);
        if (!t) return NULL;
        memcpy(tets, t, (size_t)nt * 4 * sizeof *tets);
        free(t);
    }
    *n_tets = n;
    return tets;
}
