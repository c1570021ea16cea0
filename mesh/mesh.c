/* Mesh container: creation, copies, named sets and surfaces. Plain heap memory. */
#include "mesh/mesh.h"
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include "tensor/error.h"

const char *hg_mesh_elem_type_name(hg_mesh_elem_type t) {
    static const char *names[] = {"hex8", "tet4", "quad4", "tri3", "points"};
    return (unsigned)t < 5 ? names[t] : "unknown";
}

hg_mesh *hg_mesh_new(int64_t n_nodes, hg_mesh_elem_type type, int64_t n_elems) {
    if (n_nodes < 0 || n_elems < 0 || (unsigned)type > HG_MESH_POINTS) {
        hg_fail("mesh_new: bad sizes (%lld nodes, %lld elements) or type %d", (long long)n_nodes,
                (long long)n_elems, (int)type);
        return NULL;
    }
    if (type == HG_MESH_POINTS && n_elems) {
        hg_fail("mesh_new: a point cloud has no elements (%lld given)", (long long)n_elems);
        return NULL;
    }
    hg_mesh *m = calloc(1, sizeof *m);
    if (!m) { hg_fail("mesh_new: out of memory"); return NULL; }
    m->n_nodes = n_nodes;
    m->type = type;
    m->n_elems = n_elems;
    int npe = hg_mesh_nodes_per_elem(type);
    m->nodes = calloc((size_t)(n_nodes ? n_nodes : 1) * 3, sizeof(double));
    int64_t n_idx = n_elems * npe;
    m->elems = calloc((size_t)(n_idx > 0 ? n_idx : 1), sizeof(int64_t));
    if (!m->nodes || !m->elems) {
        hg_mesh_free(m);
        hg_fail("mesh_new: out of memory for %lld nodes, %lld elements", (long long)n_nodes,
                (long long)n_elems);
        return NULL;
    }
    return m;
}

static void set_clear(hg_mesh_set *s) {
    free(s->name);
    free(s->ids);
}

void hg_mesh_free(hg_mesh *m) {
    if (!m) return;
    free(m->nodes);
    free(m->elems);
    for (int i = 0; i < m->n_elsets; i++) set_clear(&m->elsets[i]);
    for (int i = 0; i < m->n_nsets; i++) set_clear(&m->nsets[i]);
    for (int i = 0; i < m->n_surfaces; i++) {
        free(m->surfaces[i].name);
        free(m->surfaces[i].elem);
        free(m->surfaces[i].face);
    }
    free(m->elsets);
    free(m->nsets);
    free(m->surfaces);
    free(m->node_ids);
    free(m->elem_ids);
    free(m);
}

static void *dup_mem(const void *p, size_t bytes) {
    void *q = malloc(bytes ? bytes : 1);
    if (q && bytes) memcpy(q, p, bytes);
    return q;
}

hg_mesh *hg_mesh_clone(const hg_mesh *m) {
    if (!m) return NULL;
    hg_mesh *c = hg_mesh_new(m->n_nodes, m->type, m->n_elems);
    if (!c) return NULL;
    memcpy(c->nodes, m->nodes, (size_t)m->n_nodes * 3 * sizeof(double));
    memcpy(c->elems, m->elems, (size_t)(m->n_elems * hg_mesh_nodes_per_elem(m->type)) * sizeof(int64_t));
    memcpy(c->elem_name, m->elem_name, sizeof c->elem_name);
    if (m->node_ids && !(c->node_ids = dup_mem(m->node_ids, (size_t)m->n_nodes * sizeof(int64_t))))
        goto oom;
    if (m->elem_ids && !(c->elem_ids = dup_mem(m->elem_ids, (size_t)m->n_elems * sizeof(int64_t))))
        goto oom;
    for (int i = 0; i < m->n_elsets; i++)
        if (hg_mesh_add_elset(c, m->elsets[i].name, m->elsets[i].ids, m->elsets[i].n)) goto fail;
    for (int i = 0; i < m->n_nsets; i++)
        if (hg_mesh_add_nset(c, m->nsets[i].name, m->nsets[i].ids, m->nsets[i].n)) goto fail;
    for (int i = 0; i < m->n_surfaces; i++) {
        const hg_mesh_surface *s = &m->surfaces[i];
        if (hg_mesh_add_surface(c, s->name, s->elem, s->face, s->n)) goto fail;
    }
    return c;
oom:
    hg_fail("mesh_clone: out of memory");
fail:
    hg_mesh_free(c);
    return NULL;
}

/* Append a named id set after checking every id is below `limit`. */
static int add_set(hg_mesh_set **sets, int *n_sets, const char *what, const char *name,
                   const int64_t *ids, int64_t n, int64_t limit) {
    if (!name || !*name) return hg_fail("mesh_add_%s: empty name", what);
    if (n < 0 || (n && !ids)) return hg_fail("mesh_add_%s '%s': bad id array", what, name);
    for (int64_t i = 0; i < n; i++)
        if (ids[i] < 0 || ids[i] >= limit)
            return hg_fail("mesh_add_%s '%s': index %lld out of range [0, %lld)", what, name,
                           (long long)ids[i], (long long)limit);
    hg_mesh_set *grown = realloc(*sets, (size_t)(*n_sets + 1) * sizeof **sets);
    if (!grown) return hg_fail("mesh_add_%s: out of memory", what);
    *sets = grown;
    hg_mesh_set *s = &grown[*n_sets];
    s->name = dup_mem(name, strlen(name) + 1);
    s->ids = dup_mem(ids, (size_t)n * sizeof(int64_t));
    s->n = n;
    if (!s->name || !s->ids) {
        free(s->name);
        free(s->ids);
        return hg_fail("mesh_add_%s: out of memory", what);
    }
    (*n_sets)++;
    return 0;
}

int hg_mesh_add_elset(hg_mesh *m, const char *name, const int64_t *ids, int64_t n) {
    return add_set(&m->elsets, &m->n_elsets, "elset", name, ids, n, m->n_elems);
}

int hg_mesh_add_nset(hg_mesh *m, const char *name, const int64_t *ids, int64_t n) {
    return add_set(&m->nsets, &m->n_nsets, "nset", name, ids, n, m->n_nodes);
}

/* Set names compare without case, as Abaqus does. */
static const hg_mesh_set *find_set(const hg_mesh_set *sets, int n, const char *name) {
    for (int i = 0; i < n; i++)
        if (!strcasecmp(sets[i].name, name)) return &sets[i];
    return NULL;
}

const hg_mesh_set *hg_mesh_find_elset(const hg_mesh *m, const char *name) {
    return find_set(m->elsets, m->n_elsets, name);
}

const hg_mesh_set *hg_mesh_find_nset(const hg_mesh *m, const char *name) {
    return find_set(m->nsets, m->n_nsets, name);
}

static int faces_of(hg_mesh_elem_type t) {
    static const int n[] = {6, 4, 2, 2, 0};
    return (unsigned)t < 5 ? n[t] : 0;
}

int hg_mesh_add_surface(hg_mesh *m, const char *name, const int64_t *elem, const int8_t *face, int64_t n) {
    if (!name || !*name) return hg_fail("mesh_add_surface: empty name");
    if (n < 0 || (n && (!elem || !face))) return hg_fail("mesh_add_surface '%s': bad arrays", name);
    for (int64_t i = 0; i < n; i++) {
        if (elem[i] < 0 || elem[i] >= m->n_elems)
            return hg_fail("mesh_add_surface '%s': element %lld out of range [0, %lld)", name,
                           (long long)elem[i], (long long)m->n_elems);
        if (face[i] < 1 || face[i] > faces_of(m->type))
            return hg_fail("mesh_add_surface '%s': face %d not in 1..%d for %s", name, face[i],
                           faces_of(m->type), hg_mesh_elem_type_name(m->type));
    }
    hg_mesh_surface *grown = realloc(m->surfaces, (size_t)(m->n_surfaces + 1) * sizeof *grown);
    if (!grown) return hg_fail("mesh_add_surface: out of memory");
    m->surfaces = grown;
    hg_mesh_surface *s = &grown[m->n_surfaces];
    s->name = dup_mem(name, strlen(name) + 1);
    s->elem = dup_mem(elem, (size_t)n * sizeof(int64_t));
    s->face = dup_mem(face, (size_t)n);
    s->n = n;
    if (!s->name || !s->elem || !s->face) {
        free(s->name);
        free(s->elem);
        free(s->face);
        return hg_fail("mesh_add_surface: out of memory");
    }
    m->n_surfaces++;
    return 0;
}

const hg_mesh_surface *hg_mesh_find_surface(const hg_mesh *m, const char *name) {
    for (int i = 0; i < m->n_surfaces; i++)
        if (!strcasecmp(m->surfaces[i].name, name)) return &m->surfaces[i];
    return NULL;
}

int hg_mesh_bbox(const hg_mesh *m, double lo[3], double hi[3]) {
    if (!m || m->n_nodes <= 0) return hg_fail("mesh_bbox: no nodes");
    for (int d = 0; d < 3; d++) lo[d] = hi[d] = m->nodes[d];
    for (int64_t i = 1; i < m->n_nodes; i++)
        for (int d = 0; d < 3; d++) {
            double x = m->nodes[3 * i + d];
            if (x < lo[d]) lo[d] = x;
            if (x > hi[d]) hi[d] = x;
        }
    return 0;
}
