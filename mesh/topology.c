/* Mesh topology: edges, hex -> tet split, element faces, boundaries, extracted surfaces,
 * node sets and sub-meshes. Sorting-based (qsort on packed keys): O(n log n), no hashing. */
#include "mesh/topology.h"
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"

const int hg_mesh_hex_tet_split[6][4] = {
    {0, 1, 2, 6}, {0, 2, 3, 6}, {0, 3, 7, 6}, {0, 7, 4, 6}, {0, 4, 5, 6}, {0, 5, 1, 6},
};

/* Abaqus face node lists, 0-based, in Abaqus order (normal by the right-hand rule points into
 * a positive solid element). */
static const int hex_faces[6][4] = {
    {0, 1, 2, 3}, {4, 7, 6, 5}, {0, 4, 5, 1}, {1, 5, 6, 2}, {2, 6, 7, 3}, {3, 7, 4, 0},
};
static const int tet_faces[4][3] = {{0, 1, 2}, {0, 3, 1}, {1, 3, 2}, {2, 3, 0}};

static void *xmalloc(size_t bytes, const char *what) {
    void *p = malloc(bytes ? bytes : 1);
    if (!p) hg_fail("%s: out of memory (%zu bytes)", what, bytes);
    return p;
}

static int cmp_u64(const void *a, const void *b) {
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return (x > y) - (x < y);
}

static int cmp_i64(const void *a, const void *b) {
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

/* ---- edges ---- */

static const int hex_edges[12][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6},
                                     {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
static const int tet_edges[6][2] = {{0, 1}, {1, 2}, {2, 0}, {0, 3}, {1, 3}, {2, 3}};
static const int quad_edges[4][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}};
static const int tri_edges[3][2] = {{0, 1}, {1, 2}, {2, 0}};

static int elem_edges(hg_mesh_elem_type t, const int (**e)[2]) {
    switch (t) {
    case HG_MESH_HEX8: *e = hex_edges; return 12;
    case HG_MESH_TET4: *e = tet_edges; return 6;
    case HG_MESH_QUAD4: *e = quad_edges; return 4;
    case HG_MESH_TRI3: *e = tri_edges; return 3;
    default: *e = NULL; return 0;
    }
}

int64_t *hg_mesh_edges(const hg_mesh *m, int64_t *n_edges) {
    *n_edges = 0;
    if (!m) { hg_fail("mesh_edges: NULL mesh"); return NULL; }
    if (m->n_nodes >= ((int64_t)1 << 32)) { hg_fail("mesh_edges: too many nodes"); return NULL; }
    const int (*le)[2];
    int ne = elem_edges(m->type, &le), npe = hg_mesh_nodes_per_elem(m->type);
    int64_t total = m->n_elems * ne;
    uint64_t *keys = xmalloc((size_t)total * sizeof *keys, "mesh_edges");
    if (!keys) return NULL;
    /* Pack (min, max) into one 64-bit key: sorting keys sorts rows lexicographically. */
    for (int64_t e = 0; e < m->n_elems; e++) {
        const int64_t *c = m->elems + e * npe;
        for (int k = 0; k < ne; k++) {
            uint64_t a = (uint64_t)c[le[k][0]], b = (uint64_t)c[le[k][1]];
            keys[e * ne + k] = a < b ? a << 32 | b : b << 32 | a;
        }
    }
    qsort(keys, (size_t)total, sizeof *keys, cmp_u64);
    int64_t n = 0;
    for (int64_t i = 0; i < total; i++)
        if (i == 0 || keys[i] != keys[i - 1]) keys[n++] = keys[i];
    int64_t *out = xmalloc((size_t)n * 2 * sizeof *out, "mesh_edges");
    if (out) {
        for (int64_t i = 0; i < n; i++) {
            out[2 * i] = (int64_t)(keys[i] >> 32);
            out[2 * i + 1] = (int64_t)(keys[i] & 0xffffffffu);
        }
        *n_edges = n;
    }
    free(keys);
    return out;
}

/* ---- hex -> tets ---- */

int64_t *hg_mesh_hex_to_tets(const hg_mesh *m, int64_t *n_tets) {
    *n_tets = 0;
    if (!m || m->type != HG_MESH_HEX8) {
        hg_fail("mesh_hex_to_tets: a hex8 mesh is needed (got %s)", m ? hg_mesh_elem_type_name(m->type) : "NULL");
        return NULL;
    }
    int64_t *t = xmalloc((size_t)m->n_elems * 24 * sizeof *t, "mesh_hex_to_tets");
    if (!t) return NULL;
    for (int64_t e = 0; e < m->n_elems; e++)
        for (int k = 0; k < 6; k++)
            for (int j = 0; j < 4; j++) t[(e * 6 + k) * 4 + j] = m->elems[e * 8 + hg_mesh_hex_tet_split[k][j]];
    *n_tets = 6 * m->n_elems;
    return t;
}

hg_mesh *hg_mesh_tetrahedralize(const hg_mesh *m) {
    int64_t nt;
    int64_t *t = hg_mesh_hex_to_tets(m, &nt);
    if (!t) return NULL;
    hg_mesh *o = hg_mesh_new(m->n_nodes, HG_MESH_TET4, nt);
    if (!o) { free(t); return NULL; }
    memcpy(o->nodes, m->nodes, (size_t)m->n_nodes * 3 * sizeof(double));
    memcpy(o->elems, t, (size_t)nt * 4 * sizeof(int64_t));
    free(t);
    if (m->node_ids) {
        if (!(o->node_ids = xmalloc((size_t)m->n_nodes * sizeof(int64_t), "mesh_tetrahedralize"))) goto fail;
        memcpy(o->node_ids, m->node_ids, (size_t)m->n_nodes * sizeof(int64_t));
    }
    for (int s = 0; s < m->n_elsets; s++) {
        const hg_mesh_set *es = &m->elsets[s];
        int64_t *ids = xmalloc((size_t)es->n * 6 * sizeof *ids, "mesh_tetrahedralize");
        if (!ids) goto fail;
        for (int64_t i = 0; i < es->n; i++)
            for (int k = 0; k < 6; k++) ids[6 * i + k] = 6 * es->ids[i] + k;
        int rc = hg_mesh_add_elset(o, es->name, ids, es->n * 6);
        free(ids);
        if (rc) goto fail;
    }
    for (int s = 0; s < m->n_nsets; s++)
        if (hg_mesh_add_nset(o, m->nsets[s].name, m->nsets[s].ids, m->nsets[s].n)) goto fail;
    return o;
fail:
    hg_mesh_free(o);
    return NULL;
}

/* ---- faces ---- */

int hg_mesh_n_faces(hg_mesh_elem_type t) {
    switch (t) {
    case HG_MESH_HEX8: return 6;
    case HG_MESH_TET4: return 4;
    case HG_MESH_QUAD4: case HG_MESH_TRI3: return 2;
    default: return 0;
    }
}

int hg_mesh_face_local(hg_mesh_elem_type t, int face, int local[4]) {
    if (face < 1 || face > hg_mesh_n_faces(t)) return -1;
    switch (t) {
    case HG_MESH_HEX8: memcpy(local, hex_faces[face - 1], 4 * sizeof(int)); return 4;
    case HG_MESH_TET4: memcpy(local, tet_faces[face - 1], 3 * sizeof(int)); return 3;
    default: {
        int n = hg_mesh_nodes_per_elem(t);
        for (int k = 0; k < n; k++) local[k] = k;
        if (face == 2) /* SNEG: the same face walked the other way */
            for (int k = 1; k < n; k++) local[k] = n - k;
        return n;
    }
    }
}

int hg_mesh_face_nodes(const hg_mesh *m, int64_t e, int face, int64_t nodes[4]) {
    int local[4];
    int n = hg_mesh_face_local(m->type, face, local);
    if (n < 0 || e < 0 || e >= m->n_elems) {
        return hg_fail("mesh_face_nodes: no face %d of element %lld in a %s mesh of %lld elements",
                       face, (long long)e, hg_mesh_elem_type_name(m->type), (long long)m->n_elems);
    }
    const int64_t *c = m->elems + e * hg_mesh_nodes_per_elem(m->type);
    bool solid = m->type == HG_MESH_HEX8 || m->type == HG_MESH_TET4;
    /* Solids: Abaqus order points inward, so walk it backwards (keeping the first node). */
    for (int k = 0; k < n; k++) nodes[k] = c[local[solid ? (n - k) % n : k]];
    return n;
}

/* A face to match against its neighbour: sorted node indices (the 4th -1 for triangles). */
typedef struct face_rec {
    int64_t key[4];
    int64_t elem;
    int8_t face;
} face_rec;

static int cmp_face(const void *a, const void *b) {
    const face_rec *x = a, *y = b;
    for (int k = 0; k < 4; k++)
        if (x->key[k] != y->key[k]) return (x->key[k] > y->key[k]) - (x->key[k] < y->key[k]);
    if (x->elem != y->elem) return (x->elem > y->elem) - (x->elem < y->elem);
    return x->face - y->face;
}

static int cmp_face_pos(const void *a, const void *b) {
    const face_rec *x = a, *y = b;
    if (x->elem != y->elem) return (x->elem > y->elem) - (x->elem < y->elem);
    return x->face - y->face;
}

static void sort4(int64_t *k, int n) {
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && k[j - 1] > k[j]; j--) {
            int64_t t = k[j]; k[j] = k[j - 1]; k[j - 1] = t;
        }
}

void hg_mesh_surface_clear(hg_mesh_surface *s) {
    if (!s) return;
    free(s->name);
    free(s->elem);
    free(s->face);
    memset(s, 0, sizeof *s);
}

int hg_mesh_boundary_surface(const hg_mesh *m, const hg_mesh_set *elset, hg_mesh_surface *out) {
    memset(out, 0, sizeof *out);
    if (!m || (m->type != HG_MESH_HEX8 && m->type != HG_MESH_TET4))
        return hg_fail("mesh_boundary_faces: a hex8 or tet4 mesh is needed (got %s)",
                       m ? hg_mesh_elem_type_name(m->type) : "NULL");
    int nf = hg_mesh_n_faces(m->type);
    int64_t ne = elset ? elset->n : m->n_elems;
    face_rec *f = xmalloc((size_t)(ne * nf) * sizeof *f, "mesh_boundary_faces");
    if (!f) return -1;
    for (int64_t i = 0; i < ne; i++) {
        int64_t e = elset ? elset->ids[i] : i;
        if (e < 0 || e >= m->n_elems) {
            free(f);
            return hg_fail("mesh_boundary_faces: element %lld out of range", (long long)e);
        }
        for (int k = 0; k < nf; k++) {
            face_rec *r = &f[i * nf + k];
            int64_t nodes[4] = {-1, -1, -1, -1};
            int n = hg_mesh_face_nodes(m, e, k + 1, nodes);
            sort4(nodes, n);
            memcpy(r->key, nodes, sizeof r->key);
            r->elem = e;
            r->face = (int8_t)(k + 1);
        }
    }
    int64_t total = ne * nf, kept = 0;
    qsort(f, (size_t)total, sizeof *f, cmp_face);
    /* Faces with equal keys are shared between elements: keep the ones seen once. */
    for (int64_t i = 0; i < total;) {
        int64_t j = i + 1;
        while (j < total && !memcmp(f[j].key, f[i].key, sizeof f[i].key)) j++;
        if (j - i == 1) f[kept++] = f[i];
        i = j;
    }
    qsort(f, (size_t)kept, sizeof *f, cmp_face_pos);
    out->elem = xmalloc((size_t)kept * sizeof *out->elem, "mesh_boundary_faces");
    out->face = xmalloc((size_t)kept, "mesh_boundary_faces");
    if (!out->elem || !out->face) {
        free(f);
        hg_mesh_surface_clear(out);
        return -1;
    }
    for (int64_t i = 0; i < kept; i++) out->elem[i] = f[i].elem, out->face[i] = f[i].face;
    out->n = kept;
    free(f);
    return 0;
}

int hg_mesh_add_boundary_surface(hg_mesh *m, const char *name, const hg_mesh_set *elset) {
    hg_mesh_surface s;
    if (hg_mesh_boundary_surface(m, elset, &s)) return -1;
    int rc = hg_mesh_add_surface(m, name, s.elem, s.face, s.n);
    hg_mesh_surface_clear(&s);
    return rc;
}

/* ---- surface meshes ---- */

hg_mesh *hg_mesh_extract_surface(const hg_mesh *m, const hg_mesh_surface *s, int64_t **vol_nodes) {
    if (vol_nodes) *vol_nodes = NULL;
    if (!m || !s) { hg_fail("mesh_extract_surface: NULL mesh or surface"); return NULL; }
    if (m->type != HG_MESH_HEX8 && m->type != HG_MESH_TET4) {
        hg_fail("mesh_extract_surface '%s': a hex8 or tet4 mesh is needed (got %s)",
                s->name ? s->name : "", hg_mesh_elem_type_name(m->type));
        return NULL;
    }
    int nv = m->type == HG_MESH_HEX8 ? 4 : 3;
    int64_t *map = xmalloc((size_t)m->n_nodes * sizeof *map, "mesh_extract_surface");
    int64_t *back = xmalloc((size_t)(s->n * nv) * sizeof *back, "mesh_extract_surface");
    hg_mesh *o = NULL;
    if (!map || !back) goto done;
    for (int64_t i = 0; i < m->n_nodes; i++) map[i] = -1;
    int64_t nn = 0;
    int64_t (*fn)[4] = xmalloc((size_t)s->n * sizeof *fn, "mesh_extract_surface");
    if (!fn) goto done;
    for (int64_t f = 0; f < s->n; f++) {
        if (hg_mesh_face_nodes(m, s->elem[f], s->face[f], fn[f]) < 0) {
            char why[256];
            snprintf(why, sizeof why, "%s", hg_error());
            hg_fail("mesh_extract_surface '%s': face %lld: %s", s->name ? s->name : "", (long long)f, why);
            free(fn);
            goto done;
        }
        for (int k = 0; k < nv; k++)
            if (map[fn[f][k]] < 0) { map[fn[f][k]] = nn; back[nn++] = fn[f][k]; }
    }
    o = hg_mesh_new(nn, nv == 4 ? HG_MESH_QUAD4 : HG_MESH_TRI3, s->n);
    if (o) {
        for (int64_t i = 0; i < nn; i++) memcpy(o->nodes + 3 * i, m->nodes + 3 * back[i], 3 * sizeof(double));
        for (int64_t f = 0; f < s->n; f++)
            for (int k = 0; k < nv; k++) o->elems[f * nv + k] = map[fn[f][k]];
        if (vol_nodes) {
            *vol_nodes = back;
            back = NULL;
        }
    }
    free(fn);
done:
    free(map);
    free(back);
    return o;
}

void hg_mesh_gather_nodes(const double *xyz, const int64_t *map, int64_t n, double *out) {
    for (int64_t i = 0; i < n; i++) memcpy(out + 3 * i, xyz + 3 * map[i], 3 * sizeof(double));
}

/* ---- node sets ---- */

/* Sorted indices i with mark[i] set. */
static int64_t *marked(const unsigned char *mark, int64_t n_all, int64_t *n, const char *what) {
    int64_t c = 0;
    for (int64_t i = 0; i < n_all; i++) c += mark[i];
    int64_t *ids = xmalloc((size_t)c * sizeof *ids, what);
    if (!ids) return NULL;
    c = 0;
    for (int64_t i = 0; i < n_all; i++)
        if (mark[i]) ids[c++] = i;
    *n = c;
    return ids;
}

int64_t *hg_mesh_elset_nodes(const hg_mesh *m, const hg_mesh_set *elset, int64_t *n) {
    *n = 0;
    unsigned char *mark = calloc((size_t)(m->n_nodes ? m->n_nodes : 1), 1);
    if (!mark) { hg_fail("mesh_elset_nodes: out of memory"); return NULL; }
    int npe = hg_mesh_nodes_per_elem(m->type);
    int64_t ne = elset ? elset->n : m->n_elems;
    for (int64_t i = 0; i < ne; i++) {
        int64_t e = elset ? elset->ids[i] : i;
        if (e < 0 || e >= m->n_elems) {
            free(mark);
            hg_fail("mesh_elset_nodes: element %lld out of range", (long long)e);
            return NULL;
        }
        for (int k = 0; k < npe; k++) mark[m->elems[e * npe + k]] = 1;
    }
    int64_t *ids = marked(mark, m->n_nodes, n, "mesh_elset_nodes");
    free(mark);
    return ids;
}

int64_t *hg_mesh_surface_nodes(const hg_mesh *m, const hg_mesh_surface *s, int64_t *n) {
    *n = 0;
    unsigned char *mark = calloc((size_t)(m->n_nodes ? m->n_nodes : 1), 1);
    if (!mark) { hg_fail("mesh_surface_nodes: out of memory"); return NULL; }
    for (int64_t f = 0; f < s->n; f++) {
        int64_t nodes[4];
        int nv = hg_mesh_face_nodes(m, s->elem[f], s->face[f], nodes);
        if (nv < 0) { free(mark); return NULL; }
        for (int k = 0; k < nv; k++) mark[nodes[k]] = 1;
    }
    int64_t *ids = marked(mark, m->n_nodes, n, "mesh_surface_nodes");
    free(mark);
    return ids;
}

int hg_mesh_elset_labels(const hg_mesh *m, const char *const *names, int n_names, int32_t *out) {
    for (int64_t e = 0; e < m->n_elems; e++) out[e] = -1;
    for (int s = 0; s < n_names; s++) {
        const hg_mesh_set *es = hg_mesh_find_elset(m, names[s]);
        if (!es) return hg_fail("mesh_elset_labels: no element set '%s'", names[s]);
        for (int64_t i = 0; i < es->n; i++)
            if (out[es->ids[i]] < 0) out[es->ids[i]] = s;
    }
    return 0;
}

/* ---- sub-mesh ---- */

/* Restrict an id list through map (old -> new, -1 dropped); *n_out the kept count. */
static int64_t *remap_ids(const int64_t *ids, int64_t n, const int64_t *map, int64_t *n_out) {
    int64_t *o = xmalloc((size_t)n * sizeof *o, "mesh_submesh");
    if (!o) return NULL;
    int64_t c = 0;
    for (int64_t i = 0; i < n; i++)
        if (map[ids[i]] >= 0) o[c++] = map[ids[i]];
    *n_out = c;
    return o;
}

hg_mesh *hg_mesh_submesh(const hg_mesh *m, const hg_mesh_set *elset, int64_t **vol_nodes) {
    if (vol_nodes) *vol_nodes = NULL;
    if (!m || !elset) { hg_fail("mesh_submesh: NULL mesh or element set"); return NULL; }
    int npe = hg_mesh_nodes_per_elem(m->type);
    int64_t *el = xmalloc((size_t)elset->n * sizeof *el, "mesh_submesh");
    int64_t *emap = xmalloc((size_t)m->n_elems * sizeof *emap, "mesh_submesh");
    int64_t *nmap = xmalloc((size_t)m->n_nodes * sizeof *nmap, "mesh_submesh");
    int64_t *back = xmalloc((size_t)(elset->n * npe) * sizeof *back, "mesh_submesh");
    hg_mesh *o = NULL;
    if (!el || !emap || !nmap || !back) goto done;
    memcpy(el, elset->ids, (size_t)elset->n * sizeof *el);
    qsort(el, (size_t)elset->n, sizeof *el, cmp_i64);
    int64_t ne = 0;
    for (int64_t i = 0; i < elset->n; i++) {
        if (el[i] < 0 || el[i] >= m->n_elems) {
            hg_fail("mesh_submesh '%s': element %lld out of range", elset->name ? elset->name : "",
                    (long long)el[i]);
            goto done;
        }
        if (ne == 0 || el[i] != el[ne - 1]) el[ne++] = el[i];
    }
    for (int64_t i = 0; i < m->n_elems; i++) emap[i] = -1;
    for (int64_t i = 0; i < m->n_nodes; i++) nmap[i] = -1;
    int64_t nn = 0;
    for (int64_t i = 0; i < ne; i++) {
        emap[el[i]] = i;
        for (int k = 0; k < npe; k++) {
            int64_t v = m->elems[el[i] * npe + k];
            if (nmap[v] < 0) { nmap[v] = nn; back[nn++] = v; }
        }
    }
    o = hg_mesh_new(nn, m->type, ne);
    if (!o) goto done;
    memcpy(o->elem_name, m->elem_name, sizeof o->elem_name);
    o->node_ids = xmalloc((size_t)nn * sizeof(int64_t), "mesh_submesh");
    o->elem_ids = xmalloc((size_t)ne * sizeof(int64_t), "mesh_submesh");
    if (!o->node_ids || !o->elem_ids) goto fail;
    for (int64_t i = 0; i < nn; i++) {
        memcpy(o->nodes + 3 * i, m->nodes + 3 * back[i], 3 * sizeof(double));
        o->node_ids[i] = m->node_ids ? m->node_ids[back[i]] : back[i] + 1;
    }
    for (int64_t i = 0; i < ne; i++) {
        o->elem_ids[i] = m->elem_ids ? m->elem_ids[el[i]] : el[i] + 1;
        for (int k = 0; k < npe; k++) o->elems[i * npe + k] = nmap[m->elems[el[i] * npe + k]];
    }
    for (int s = 0; s < m->n_elsets; s++) {
        int64_t c;
        int64_t *ids = remap_ids(m->elsets[s].ids, m->elsets[s].n, emap, &c);
        if (!ids) goto fail;
        int rc = c ? hg_mesh_add_elset(o, m->elsets[s].name, ids, c) : 0;
        free(ids);
        if (rc) goto fail;
    }
    for (int s = 0; s < m->n_nsets; s++) {
        int64_t c;
        int64_t *ids = remap_ids(m->nsets[s].ids, m->nsets[s].n, nmap, &c);
        if (!ids) goto fail;
        int rc = c ? hg_mesh_add_nset(o, m->nsets[s].name, ids, c) : 0;
        free(ids);
        if (rc) goto fail;
    }
    for (int s = 0; s < m->n_surfaces; s++) {
        const hg_mesh_surface *sf = &m->surfaces[s];
        int64_t *e2 = xmalloc((size_t)sf->n * sizeof *e2, "mesh_submesh");
        int8_t *f2 = xmalloc((size_t)sf->n, "mesh_submesh");
        int64_t c = 0;
        int rc = -1;
        if (e2 && f2) {
            for (int64_t i = 0; i < sf->n; i++)
                if (emap[sf->elem[i]] >= 0) e2[c] = emap[sf->elem[i]], f2[c++] = sf->face[i];
            rc = c ? hg_mesh_add_surface(o, sf->name, e2, f2, c) : 0;
        }
        free(e2);
        free(f2);
        if (rc) goto fail;
    }
    if (vol_nodes) {
        *vol_nodes = back;
        back = NULL;
    }
    goto done;
fail:
    hg_mesh_free(o);
    o = NULL;
done:
    free(el);
    free(emap);
    free(nmap);
    free(back);
    return o;
}
