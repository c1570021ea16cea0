/* Structured hex blocks extruded from quad grids of surface points (extrude.h). */
#include "mesh/extrude.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"
#include "tensor/geom3.h"

int hg_mesh_block_check(const hg_mesh *m, const hg_mesh_block *b) {
    if (!m || !b) return hg_fail("mesh_block: NULL mesh or block");
    if (b->nu < 2 || b->nv < 2 || b->layers < 1 || (b->periodic_u && b->nu < 3))
        return hg_fail("mesh_block: bad grid %d x %d x %d layers%s (need nu, nv >= 2, layers >= 1, "
                       "nu >= 3 when periodic)", b->nu, b->nv, b->layers,
                       b->periodic_u ? " (periodic in u)" : "");
    if (m->type != HG_MESH_HEX8) return hg_fail("mesh_block: mesh is %s, not hex8", hg_mesh_elem_type_name(m->type));
    if (b->node0 < 0 || b->elem0 < 0 || b->node0 + hg_mesh_block_n_nodes(b) > m->n_nodes ||
        b->elem0 + hg_mesh_block_n_elems(b) > m->n_elems)
        return hg_fail("mesh_block: block (%lld nodes at %lld, %lld hexes at %lld) does not fit the "
                       "mesh (%lld nodes, %lld hexes)", (long long)hg_mesh_block_n_nodes(b),
                       (long long)b->node0, (long long)hg_mesh_block_n_elems(b), (long long)b->elem0,
                       (long long)m->n_nodes, (long long)m->n_elems);
    return 0;
}

static void sub3(const double *a, const double *b, double *o) {
    o[0] = a[0] - b[0]; o[1] = a[1] - b[1]; o[2] = a[2] - b[2];
}

/* dP/du and dP/dv at grid point (i, j) (unscaled differences). */
static void grid_tangents(int nu, int nv, bool periodic_u, const double *p, int i, int j,
                          double *tu, double *tv) {
    int i0 = i - 1, i1 = i + 1;
    if (periodic_u) { i0 = (i0 + nu) % nu; i1 %= nu; }
    else { if (i0 < 0) i0 = 0; if (i1 > nu - 1) i1 = nu - 1; }
    int j0 = j > 0 ? j - 1 : 0, j1 = j < nv - 1 ? j + 1 : nv - 1;
    sub3(p + 3 * ((int64_t)j * nu + i1), p + 3 * ((int64_t)j * nu + i0), tu);
    sub3(p + 3 * ((int64_t)j1 * nu + i), p + 3 * ((int64_t)j0 * nu + i), tv);
}

int hg_mesh_grid_normals(int nu, int nv, bool periodic_u, const double *p, double *n) {
    if (nu < 2 || nv < 2 || (periodic_u && nu < 3))
        return hg_fail("mesh_grid_normals: bad grid %d x %d", nu, nv);
    for (int j = 0; j < nv; j++)
        for (int i = 0; i < nu; i++) {
            double tu[3], tv[3], c[3];
            grid_tangents(nu, nv, periodic_u, p, i, j, tu, tv);
            hg_cross3(tu, tv, c);
            double len = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
            if (!(len > 0) || !isfinite(len))
                return hg_fail("mesh_grid_normals: no normal at grid point (%d, %d): degenerate "
                               "or non-finite neighbours", i, j);
            double *o = n + 3 * ((int64_t)j * nu + i);
            o[0] = c[0] / len; o[1] = c[1] / len; o[2] = c[2] / len;
        }
    return 0;
}

int hg_mesh_block_extrude(hg_mesh *m, hg_mesh_block *b, const double *base, const double *dir,
                          const double *frac) {
    if (hg_mesh_block_check(m, b)) return -1;
    if (!base || !dir) return hg_fail("mesh_block_extrude: NULL base or direction grid");
    int nu = b->nu, nv = b->nv, L = b->layers;
    int64_t ng = (int64_t)nu * nv;
    for (int64_t k = 0; k < 3 * ng; k++)
        if (!isfinite(base[k]) || !isfinite(dir[k]))
            return hg_fail("mesh_block_extrude: non-finite %s at grid point %lld",
                           isfinite(base[k]) ? "direction" : "base point", (long long)(k / 3));
    if (frac) {
        if (frac[0] != 0.0 || frac[L] != 1.0)
            return hg_fail("mesh_block_extrude: layer fractions must run from 0 to 1 (got %g .. %g)",
                           frac[0], frac[L]);
        for (int l = 0; l < L; l++)
            if (!(frac[l + 1] > frac[l]))
                return hg_fail("mesh_block_extrude: layer fractions not increasing at layer %d", l);
    }
    /* Orientation: which way round the base quads must be walked for positive hexes. */
    int64_t votes = 0;
    for (int j = 0; j < nv; j++)
        for (int i = 0; i < nu; i++) {
            double tu[3], tv[3], c[3];
            grid_tangents(nu, nv, b->periodic_u, base, i, j, tu, tv);
            hg_cross3(tu, tv, c);
            const double *d = dir + 3 * ((int64_t)j * nu + i);
            double s = c[0] * d[0] + c[1] * d[1] + c[2] * d[2];
            votes += s > 0 ? 1 : s < 0 ? -1 : 0;
        }
    b->flipped = votes < 0;

    for (int l = 0; l <= L; l++) {
        double f = frac ? frac[l] : (double)l / L;
        for (int64_t g = 0; g < ng; g++) {
            double *x = m->nodes + 3 * (b->node0 + l * ng + g);
            for (int k = 0; k < 3; k++) x[k] = base[3 * g + k] + f * dir[3 * g + k];
        }
    }
    int cu = hg_mesh_block_cells_u(b);
    for (int l = 0; l < L; l++)
        for (int j = 0; j < nv - 1; j++)
            for (int i = 0; i < cu; i++) {
                int i1 = (i + 1) % nu;
                /* base quad corners (i,j) (i+1,j) (i+1,j+1) (i,j+1), or reversed */
                int qi[4] = {i, i1, i1, i}, qj[4] = {j, j, j + 1, j + 1};
                if (b->flipped) { qi[1] = i; qj[1] = j + 1; qi[3] = i1; qj[3] = j; }
                int64_t *e = m->elems + 8 * hg_mesh_block_elem(b, i, j, l);
                for (int c = 0; c < 4; c++) {
                    e[c] = hg_mesh_block_node(b, qi[c], qj[c], l);
                    e[c + 4] = hg_mesh_block_node(b, qi[c], qj[c], l + 1);
                }
            }
    return 0;
}

/* Face ids 3..6 sit on the base-quad edges 0-1, 1-2, 2-3, 3-0 (C3D8: 3 = 1-5-6-2, 4 = 2-6-7-3,
 * 5 = 3-7-8-4, 6 = 4-8-5-1). Unflipped, those edges are the v0, u1, v1, u0 sides; flipped
 * (corners (i,j) (i,j+1) (i+1,j+1) (i+1,j)) they are u0, v1, u1, v0. */
int8_t hg_mesh_block_face(const hg_mesh_block *b, hg_mesh_block_side side) {
    switch (side) {
    case HG_MESH_SIDE_BASE: return 1;
    case HG_MESH_SIDE_TOP: return 2;
    case HG_MESH_SIDE_V0: return b->flipped ? 6 : 3;
    case HG_MESH_SIDE_U1: return b->flipped ? 5 : 4;
    case HG_MESH_SIDE_V1: return b->flipped ? 4 : 5;
    case HG_MESH_SIDE_U0: return b->flipped ? 3 : 6;
    }
    return 0;
}

int64_t hg_mesh_block_side_faces(const hg_mesh_block *b, hg_mesh_block_side side, int64_t *elem,
                                 int8_t *face) {
    int cu = hg_mesh_block_cells_u(b), cv = b->nv - 1, L = b->layers;
    int8_t f = hg_mesh_block_face(b, side);
    int64_t n = 0;
#define EMIT(i, j, l) do { if (elem) elem[n] = hg_mesh_block_elem(b, i, j, l); if (face) face[n] = f; n++; } while (0)
    switch (side) {
    case HG_MESH_SIDE_BASE:
    case HG_MESH_SIDE_TOP: {
        int l = side == HG_MESH_SIDE_BASE ? 0 : L - 1;
        for (int j = 0; j < cv; j++)
            for (int i = 0; i < cu; i++) EMIT(i, j, l);
        break;
    }
    case HG_MESH_SIDE_U0:
    case HG_MESH_SIDE_U1:
        if (b->periodic_u) break;
        for (int l = 0; l < L; l++)
            for (int j = 0; j < cv; j++) EMIT(side == HG_MESH_SIDE_U0 ? 0 : cu - 1, j, l);
        break;
    case HG_MESH_SIDE_V0:
    case HG_MESH_SIDE_V1:
        for (int l = 0; l < L; l++)
            for (int i = 0; i < cu; i++) EMIT(i, side == HG_MESH_SIDE_V0 ? 0 : cv - 1, l);
        break;
    }
#undef EMIT
    return n;
}

int hg_mesh_block_add_surface(hg_mesh *m, const hg_mesh_block *b, hg_mesh_block_side side, const char *name) {
    int64_t n = hg_mesh_block_side_faces(b, side, NULL, NULL);
    int64_t *elem = malloc((size_t)(n ? n : 1) * sizeof *elem);
    int8_t *face = malloc((size_t)(n ? n : 1));
    if (!elem || !face) {
        free(elem); free(face);
        return hg_fail("mesh_block_add_surface: out of memory");
    }
    hg_mesh_block_side_faces(b, side, elem, face);
    int rc = hg_mesh_add_surface(m, name, elem, face, n);
    free(elem);
    free(face);
    return rc;
}

int hg_mesh_block_add_side_nset(hg_mesh *m, const hg_mesh_block *b, hg_mesh_block_side side, const char *name) {
    int nu = b->nu, nv = b->nv, L = b->layers;
    int64_t cap = (int64_t)(nu > nv ? nu : nv) * (L + 1) + (int64_t)nu * nv;
    int64_t *ids = malloc((size_t)cap * sizeof *ids), n = 0;
    if (!ids) return hg_fail("mesh_block_add_side_nset: out of memory");
    switch (side) {
    case HG_MESH_SIDE_BASE:
    case HG_MESH_SIDE_TOP:
        for (int j = 0; j < nv; j++)
            for (int i = 0; i < nu; i++) ids[n++] = hg_mesh_block_node(b, i, j, side == HG_MESH_SIDE_BASE ? 0 : L);
        break;
    case HG_MESH_SIDE_U0:
    case HG_MESH_SIDE_U1:
        if (b->periodic_u) break;
        for (int l = 0; l <= L; l++)
            for (int j = 0; j < nv; j++) ids[n++] = hg_mesh_block_node(b, side == HG_MESH_SIDE_U0 ? 0 : nu - 1, j, l);
        break;
    case HG_MESH_SIDE_V0:
    case HG_MESH_SIDE_V1:
        for (int l = 0; l <= L; l++)
            for (int i = 0; i < nu; i++) ids[n++] = hg_mesh_block_node(b, i, side == HG_MESH_SIDE_V0 ? 0 : nv - 1, l);
        break;
    }
    int rc = hg_mesh_add_nset(m, name, ids, n);
    free(ids);
    return rc;
}

hg_mesh *hg_mesh_extrude_grid(int nu, int nv, bool periodic_u, int layers, const double *base,
                              const double *dir, const double *frac) {
    hg_mesh_block b = {.nu = nu, .nv = nv, .layers = layers, .periodic_u = periodic_u};
    if (nu < 2 || nv < 2 || layers < 1 || (periodic_u && nu < 3)) {
        hg_fail("mesh_extrude_grid: bad grid %d x %d x %d layers", nu, nv, layers);
        return NULL;
    }
    hg_mesh *m = hg_mesh_new(hg_mesh_block_n_nodes(&b), HG_MESH_HEX8, hg_mesh_block_n_elems(&b));
    if (!m) return NULL;
    if (hg_mesh_block_extrude(m, &b, base, dir, frac)) goto fail;
    int64_t ne = m->n_elems;
    int64_t *all = malloc((size_t)ne * sizeof *all);
    if (!all) { hg_fail("mesh_extrude_grid: out of memory"); goto fail; }
    for (int64_t e = 0; e < ne; e++) all[e] = e;
    int rc = hg_mesh_add_elset(m, "block", all, ne);
    free(all);
    if (rc || hg_mesh_block_add_surface(m, &b, HG_MESH_SIDE_BASE, "base")) goto fail;
    return m;
fail:
    hg_mesh_free(m);
    return NULL;
}
