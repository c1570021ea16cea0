/* VTK files: XML UnstructuredGrid (.vtu) and legacy (.vtk) writers; readers for legacy .vtk
 * (ASCII and BINARY, versions up to 5.1; POLYDATA and UNSTRUCTURED_GRID) and XML .vtu/.vtp
 * (ascii, inline base64 binary and appended data; compressed data is refused with a message). */
#include "tensor/atomic_file.h"
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <strings.h>
#include "mesh/io.h"
#include "tensor/error.h"
#include "tensor/text.h"

/* VTK cell type codes. */
enum { VTK_VERTEX = 1, VTK_POLY_VERTEX = 2, VTK_LINE = 3, VTK_POLY_LINE = 4, VTK_TRIANGLE = 5,
       VTK_TRIANGLE_STRIP = 6, VTK_POLYGON = 7, VTK_PIXEL = 8, VTK_QUAD = 9, VTK_TETRA = 10,
       VTK_VOXEL = 11, VTK_HEXAHEDRON = 12 };

static int vtk_cell_type(hg_mesh_elem_type t) {
    switch (t) {
    case HG_MESH_HEX8: return VTK_HEXAHEDRON;
    case HG_MESH_TET4: return VTK_TETRA;
    case HG_MESH_QUAD4: return VTK_QUAD;
    case HG_MESH_TRI3: return VTK_TRIANGLE;
    default: return VTK_VERTEX;
    }
}

/* ==== writers ==== */

/* Output through the engine's atomic files: written as <path>.tmp, renamed into place. */
typedef hg_afile out_file;

static int out_open(out_file *o, const char *path) { return hg_afile_open(o, path, "wb") ? 0 : -1; }

/* Close and move into place; on any earlier failure (ok false) remove the temporary. */
static int out_close(out_file *o, bool ok) {
    if (!ok) {
        hg_afile_abort(o);
        return hg_fail("%s: write error (disk full?)", o->path);
    }
    return hg_afile_commit(o);
}

static int check_mesh(const hg_mesh *m, const hg_mesh_vtk_opts *opts, const char *path) {
    if (!m || !path) return hg_fail("VTK writer: NULL mesh or path");
    int npe = hg_mesh_nodes_per_elem(m->type);
    for (int64_t i = 0; i < m->n_elems * npe; i++)
        if (m->elems[i] < 0 || m->elems[i] >= m->n_nodes)
            return hg_fail("%s: element %lld uses node %lld of %lld, not written", path,
                           (long long)(i / npe), (long long)m->elems[i], (long long)m->n_nodes);
    if (opts) {
        for (int a = 0; a < opts->n_cell; a++)
            if (!opts->cell[a].name || opts->cell[a].ncomp < 1 || opts->cell[a].ncomp > 9 || !opts->cell[a].values)
                return hg_fail("%s: bad cell array %d", path, a);
        for (int a = 0; a < opts->n_point; a++)
            if (!opts->point[a].name || opts->point[a].ncomp < 1 || opts->point[a].ncomp > 9 || !opts->point[a].values)
                return hg_fail("%s: bad point array %d", path, a);
    }
    return 0;
}

/* The "component" cell array and its legend. component[e] is the index in m->elsets of the
 * first set holding element e (-1: none), a set of every element (Abaqus decks' EALL) only
 * where no other set does; the dataset's field data carries one Int32 array per set so used,
 * named "component:NAME" and holding that index, so the file itself says which number is
 * which component (ParaView lists them in its Information panel, meshio reads them as
 * field_data, our readers rebuild the element sets from the two). Numeric arrays rather than
 * one VTK String array of names: meshio 5 cannot read a file holding a String array. */
typedef struct components {
    int32_t *lab;    /* n_elems */
    bool *used;      /* n_elsets: some element is labelled with the set */
    int n_used;
} components;

static void components_free(components *c) {
    free(c->lab);
    free(c->used);
    c->lab = NULL, c->used = NULL;
}

static int components_make(const hg_mesh *m, components *c) {
    c->lab = malloc((size_t)(m->n_elems ? m->n_elems : 1) * sizeof *c->lab);
    c->used = calloc((size_t)(m->n_elsets ? m->n_elsets : 1), sizeof *c->used);
    c->n_used = 0;
    if (!c->lab || !c->used) { components_free(c); return hg_fail("VTK writer: out of memory"); }
    for (int64_t e = 0; e < m->n_elems; e++) c->lab[e] = -1;
    for (int pass = 0; pass < 2; pass++) /* the partial sets, then the full ones */
        for (int s = 0; s < m->n_elsets; s++) {
            if ((m->elsets[s].n >= m->n_elems) != (pass == 1)) continue;
            for (int64_t i = 0; i < m->elsets[s].n; i++)
                if (c->lab[m->elsets[s].ids[i]] < 0) c->lab[m->elsets[s].ids[i]] = s, c->used[s] = true;
        }
    for (int s = 0; s < m->n_elsets; s++) c->n_used += c->used[s];
    return 0;
}

#define COMPONENT_PREFIX "component:"

/* A set name as an array name: printable ASCII without blanks or XML/VTK-legacy specials
 * (the legacy format separates words by blanks; VTK itself escapes them as %XX). */
static int check_component_names(const hg_mesh *m, const char *path) {
    for (int s = 0; s < m->n_elsets; s++) {
        const char *n = m->elsets[s].name;
        if (!n || !*n || strlen(n) > 200) return hg_fail("%s: element set %d has no usable name", path, s);
        for (const char *q = n; *q; q++)
            if (*q <= ' ' || *q > '~' || strchr("<>&\"'%", *q))
                return hg_fail("%s: element set name '%s' has a character VTK array names cannot "
                               "carry ('%c')", path, n, *q);
    }
    return 0;
}

/* -- base64 -- */

static const char b64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

static void b64_write(FILE *f, const unsigned char *p, size_t n) {
    for (size_t i = 0; i < n; i += 3) {
        unsigned v = (unsigned)p[i] << 16 | (i + 1 < n ? (unsigned)p[i + 1] << 8 : 0) | (i + 2 < n ? p[i + 2] : 0);
        char q[4] = {b64[v >> 18 & 63], b64[v >> 12 & 63], i + 1 < n ? b64[v >> 6 & 63] : '=', i + 2 < n ? b64[v & 63] : '='};
        fwrite(q, 1, 4, f);
    }
}

/* One DataArray of n tuples. Values come as doubles (get) or raw bytes for binary output. */
typedef enum { ARR_F64, ARR_I64, ARR_I32, ARR_U8 } arr_type;
static const char *arr_type_name[] = {"Float64", "Int64", "Int32", "UInt8"};
static const size_t arr_size[] = {8, 8, 4, 1};

static void vtu_array(FILE *f, const char *name, arr_type t, int ncomp, const void *data, int64_t count,
                      bool binary) {
    fprintf(f, "        <DataArray type=\"%s\"", arr_type_name[t]);
    if (name) fprintf(f, " Name=\"%s\"", name);
    if (ncomp > 1) fprintf(f, " NumberOfComponents=\"%d\"", ncomp);
    fprintf(f, " format=\"%s\">\n", binary ? "binary" : "ascii");
    if (binary) {
        /* Inline binary: base64 of (UInt64 byte count, little-endian data) as one stream. */
        uint64_t bytes = (uint64_t)count * arr_size[t];
        unsigned char *buf = malloc(8 + bytes);
        if (!buf) { fprintf(f, "\n"); return; } /* ferror-free but the size check in read fails */
        memcpy(buf, &bytes, 8);
        memcpy(buf + 8, data, bytes);
        fprintf(f, "          ");
        b64_write(f, buf, 8 + bytes);
        fprintf(f, "\n");
        free(buf);
    } else {
        for (int64_t i = 0; i < count; i++) {
            if (i % 9 == 0) fprintf(f, "          ");
            switch (t) {
            case ARR_F64: fprintf(f, "%.17g", ((const double *)data)[i]); break;
            case ARR_I64: fprintf(f, "%lld", (long long)((const int64_t *)data)[i]); break;
            case ARR_I32: fprintf(f, "%d", ((const int32_t *)data)[i]); break;
            case ARR_U8: fprintf(f, "%d", ((const uint8_t *)data)[i]); break;
            }
            fprintf(f, (i % 9 == 8 || i == count - 1) ? "\n" : " ");
        }
    }
    fprintf(f, "        </DataArray>\n");
}

int hg_mesh_write_vtu(const hg_mesh *m, const char *path, const hg_mesh_vtk_opts *opts) {
    if (check_mesh(m, opts, path)) return -1;
    bool binary = opts && opts->binary;
    bool points = m->type == HG_MESH_POINTS;
    bool want_lab = opts && opts->elset_labels && !points;
    if (want_lab && check_component_names(m, path)) return -1;
    int npe = points ? 1 : hg_mesh_nodes_per_elem(m->type);
    int64_t nc = points ? m->n_nodes : m->n_elems;
    int64_t n_conn = nc * npe;
    int64_t *conn = malloc((size_t)(n_conn > 0 ? n_conn : 1) * sizeof *conn);
    int64_t *offs = malloc((size_t)(nc ? nc : 1) * sizeof *offs);
    uint8_t *types = malloc((size_t)(nc ? nc : 1));
    components comp = {0};
    bool lab_failed = want_lab && components_make(m, &comp);
    int32_t *lab = comp.lab;
    out_file o = {0};
    int rc = -1;
    if (!conn || !offs || !types || lab_failed) {
        hg_fail("%s: out of memory", path);
        goto done;
    }
    for (int64_t c = 0; c < nc; c++) {
        for (int k = 0; k < npe; k++) conn[c * npe + k] = points ? c : m->elems[c * npe + k];
        offs[c] = (c + 1) * npe;
        types[c] = (uint8_t)vtk_cell_type(m->type);
    }
    if (out_open(&o, path)) goto done;
    FILE *f = o.f;
    fprintf(f, "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" "
               "byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n"
               /* the coordinate system, as 3D Slicer reads it: a string "RAS" ('R' 'A' 'S' NUL) */
               "    <FieldData>\n      <Array type=\"String\" Name=\"SPACE\" NumberOfTuples=\"1\" format=\"ascii\">\n"
               "        82 65 83 0\n      </Array>\n");
    if (lab && comp.n_used) /* the legend of the component array */
        for (int s = 0; s < m->n_elsets; s++)
            if (comp.used[s]) fprintf(f, "      <DataArray type=\"Int32\" Name=\"" COMPONENT_PREFIX "%s\" NumberOfTuples=\"1\" "
                       "format=\"ascii\">%d</DataArray>\n", m->elsets[s].name, s);
    fprintf(f, "    </FieldData>\n");
    fprintf(f, "    <Piece NumberOfPoints=\"%lld\" NumberOfCells=\"%lld\">\n", (long long)m->n_nodes, (long long)nc);
    if (opts && opts->n_point) {
        fprintf(f, "      <PointData>\n");
        for (int a = 0; a < opts->n_point; a++)
            vtu_array(f, opts->point[a].name, ARR_F64, opts->point[a].ncomp, opts->point[a].values,
                      m->n_nodes * opts->point[a].ncomp, binary);
        fprintf(f, "      </PointData>\n");
    }
    if (!points && ((opts && opts->n_cell) || lab)) {
        fprintf(f, "      <CellData>\n");
        for (int a = 0; opts && a < opts->n_cell; a++)
            vtu_array(f, opts->cell[a].name, ARR_F64, opts->cell[a].ncomp, opts->cell[a].values,
                      m->n_elems * opts->cell[a].ncomp, binary);
        if (lab) vtu_array(f, "component", ARR_I32, 1, lab, m->n_elems, binary);
        fprintf(f, "      </CellData>\n");
    }
    fprintf(f, "      <Points>\n");
    vtu_array(f, "Points", ARR_F64, 3, m->nodes, 3 * m->n_nodes, binary);
    fprintf(f, "      </Points>\n      <Cells>\n");
    vtu_array(f, "connectivity", ARR_I64, 1, conn, nc * npe, binary);
    vtu_array(f, "offsets", ARR_I64, 1, offs, nc, binary);
    vtu_array(f, "types", ARR_U8, 1, types, nc, binary);
    fprintf(f, "      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    rc = out_close(&o, true);
done:
    free(conn);
    free(offs);
    free(types);
    components_free(&comp);
    return rc;
}

static void legacy_data(FILE *f, const char *name, int ncomp, const double *v, int64_t n) {
    fprintf(f, "SCALARS %s double %d\nLOOKUP_TABLE default\n", name, ncomp);
    for (int64_t i = 0; i < n; i++)
        for (int c = 0; c < ncomp; c++) fprintf(f, "%.17g%s", v[i * ncomp + c], c == ncomp - 1 ? "\n" : " ");
}

int hg_mesh_write_vtk(const hg_mesh *m, const char *path, const hg_mesh_vtk_opts *opts) {
    if (check_mesh(m, opts, path)) return -1;
    bool want_lab = opts && opts->elset_labels && m->type != HG_MESH_POINTS;
    if (want_lab && check_component_names(m, path)) return -1;
    components comp = {0};
    if (want_lab && components_make(m, &comp)) return -1;
    int32_t *lab = comp.lab;
    out_file o;
    if (out_open(&o, path)) { components_free(&comp); return -1; }
    FILE *f = o.f;
    bool poly = m->type != HG_MESH_HEX8 && m->type != HG_MESH_TET4;
    bool points = m->type == HG_MESH_POINTS;
    fprintf(f, "# vtk DataFile Version 4.2\nhexgrad %s mesh SPACE=RAS\nASCII\nDATASET %s\n",
            hg_mesh_elem_type_name(m->type), poly ? "POLYDATA" : "UNSTRUCTURED_GRID");
    if (lab && comp.n_used) { /* the legend of the component array (dataset field data) */
        fprintf(f, "FIELD FieldData %d\n", comp.n_used);
        for (int s = 0; s < m->n_elsets; s++)
            if (comp.used[s]) fprintf(f, COMPONENT_PREFIX "%s 1 1 int\n%d\n", m->elsets[s].name, s);
    }
    fprintf(f, "POINTS %lld double\n", (long long)m->n_nodes);
    for (int64_t i = 0; i < m->n_nodes; i++)
        fprintf(f, "%.17g %.17g %.17g\n", m->nodes[3 * i], m->nodes[3 * i + 1], m->nodes[3 * i + 2]);
    int npe = points ? 1 : hg_mesh_nodes_per_elem(m->type);
    int64_t nc = points ? m->n_nodes : m->n_elems;
    fprintf(f, "%s %lld %lld\n", points ? "VERTICES" : poly ? "POLYGONS" : "CELLS", (long long)nc,
            (long long)(nc * (npe + 1)));
    for (int64_t c = 0; c < nc; c++) {
        fprintf(f, "%d", npe);
        for (int k = 0; k < npe; k++) fprintf(f, " %lld", (long long)(points ? c : m->elems[c * npe + k]));
        fprintf(f, "\n");
    }
    if (!poly) {
        fprintf(f, "CELL_TYPES %lld\n", (long long)nc);
        for (int64_t c = 0; c < nc; c++) fprintf(f, "%d\n", vtk_cell_type(m->type));
    }
    if (!points && ((opts && opts->n_cell) || lab)) {
        fprintf(f, "CELL_DATA %lld\n", (long long)m->n_elems);
        for (int a = 0; opts && a < opts->n_cell; a++)
            legacy_data(f, opts->cell[a].name, opts->cell[a].ncomp, opts->cell[a].values, m->n_elems);
        if (lab) {
            fprintf(f, "SCALARS component int 1\nLOOKUP_TABLE default\n");
            for (int64_t e = 0; e < m->n_elems; e++) fprintf(f, "%d\n", lab[e]);
        }
    }
    if (opts && opts->n_point) {
        fprintf(f, "POINT_DATA %lld\n", (long long)m->n_nodes);
        for (int a = 0; a < opts->n_point; a++)
            legacy_data(f, opts->point[a].name, opts->point[a].ncomp, opts->point[a].values, m->n_nodes);
    }
    components_free(&comp);
    return out_close(&o, true);
}

/* ==== reading: cells of any kind -> one mesh ==== */

/* Values are parsed as doubles: an index must be integral and in a sane range before the
 * cast (a cast of 1e300 or NaN to an integer is undefined behaviour). */
static int64_t as_index(double v) {
    if (!(v >= -1.0 && v <= 9007199254740992.0) || v != floor(v)) return -1;
    return (int64_t)v;
}

/* Cells as read: VTK type, and offsets into a connectivity array. */
typedef struct cells {
    int64_t n;
    int64_t *offs;     /* n + 1 */
    int64_t *conn;
    uint8_t *type;
} cells;

static void cells_free(cells *c) {
    free(c->offs);
    free(c->conn);
    free(c->type);
}

/* Choose the highest-dimensional cells: one solid type; triangles/quads/polygons (quads and
 * polygons triangulated when mixed); else a point cloud. Lines and vertices are dropped
 * when there are faces or solids. */
static hg_mesh *cells_to_mesh(const char *path, double *xyz, int64_t n_points, const cells *c) {
    int64_t n_hex = 0, n_tet = 0, n_tri = 0, n_quad = 0, n_poly = 0, n_strip_tris = 0, n_other3d = 0;
    for (int64_t i = 0; i < c->n; i++) {
        int64_t nv = c->offs[i + 1] - c->offs[i];
        for (int64_t k = c->offs[i]; k < c->offs[i + 1]; k++)
            if (c->conn[k] < 0 || c->conn[k] >= n_points) {
                hg_fail("%s: cell %lld uses point %lld of %lld", path, (long long)i, (long long)c->conn[k],
                        (long long)n_points);
                return NULL;
            }
        switch (c->type[i]) {
        case VTK_HEXAHEDRON: if (nv != 8) goto bad_count; n_hex++; break;
        case VTK_TETRA: if (nv != 4) goto bad_count; n_tet++; break;
        case VTK_TRIANGLE: if (nv != 3) goto bad_count; n_tri++; break;
        case VTK_QUAD: if (nv != 4) goto bad_count; n_quad++; break;
        case VTK_POLYGON: if (nv < 3) goto bad_count; n_poly++; break;
        case VTK_TRIANGLE_STRIP: if (nv < 3) goto bad_count; n_strip_tris += nv - 2; break;
        case VTK_VERTEX: case VTK_POLY_VERTEX: case VTK_LINE: case VTK_POLY_LINE: break;
        default: n_other3d++; break;
        }
        continue;
    bad_count:
        hg_fail("%s: cell %lld of VTK type %d has %lld points", path, (long long)i, c->type[i], (long long)nv);
        return NULL;
    }
    hg_mesh *m = NULL;
    if (n_hex || n_tet || n_other3d) {
        if (n_other3d || (n_hex && n_tet)) {
            hg_fail("%s: mixed or unsupported volume cells (%lld hexahedra, %lld tetrahedra, %lld "
                    "others); one of hexahedra or tetrahedra is read", path, (long long)n_hex,
                    (long long)n_tet, (long long)n_other3d);
            return NULL;
        }
        int want = n_hex ? VTK_HEXAHEDRON : VTK_TETRA, npe = n_hex ? 8 : 4;
        m = hg_mesh_new(n_points, n_hex ? HG_MESH_HEX8 : HG_MESH_TET4, n_hex + n_tet);
        if (!m) return NULL;
        int64_t e = 0;
        for (int64_t i = 0; i < c->n; i++)
            if (c->type[i] == want) memcpy(m->elems + npe * e++, c->conn + c->offs[i], (size_t)npe * sizeof(int64_t));
    } else if (n_tri || n_quad || n_poly || n_strip_tris) {
        /* All quads: a quad mesh; otherwise triangles (quads split 0-1-2, 0-2-3, polygons fanned). */
        bool quads = n_quad && !n_tri && !n_poly && !n_strip_tris;
        int64_t nt = 0;
        for (int64_t i = 0; i < c->n; i++) {
            int64_t nv = c->offs[i + 1] - c->offs[i];
            if (c->type[i] == VTK_TRIANGLE || c->type[i] == VTK_QUAD || c->type[i] == VTK_POLYGON ||
                c->type[i] == VTK_TRIANGLE_STRIP)
                nt += quads ? 1 : nv - 2;
        }
        m = hg_mesh_new(n_points, quads ? HG_MESH_QUAD4 : HG_MESH_TRI3, nt);
        if (!m) return NULL;
        int64_t e = 0;
        for (int64_t i = 0; i < c->n; i++) {
            const int64_t *v = c->conn + c->offs[i];
            int64_t nv = c->offs[i + 1] - c->offs[i];
            if (quads) {
                if (c->type[i] == VTK_QUAD) memcpy(m->elems + 4 * e++, v, 4 * sizeof(int64_t));
            } else if (c->type[i] == VTK_TRIANGLE_STRIP) {
                for (int64_t k = 0; k + 2 < nv; k++, e++) { /* alternate to keep the orientation */
                    int64_t *t = m->elems + 3 * e;
                    t[0] = v[k], t[1] = v[k % 2 ? k + 2 : k + 1], t[2] = v[k % 2 ? k + 1 : k + 2];
                }
            } else if (c->type[i] == VTK_TRIANGLE || c->type[i] == VTK_QUAD || c->type[i] == VTK_POLYGON) {
                for (int64_t k = 1; k + 1 < nv; k++, e++) {
                    int64_t *t = m->elems + 3 * e;
                    t[0] = v[0], t[1] = v[k], t[2] = v[k + 1];
                }
            }
        }
    } else {
        m = hg_mesh_new(n_points, HG_MESH_POINTS, 0);
        if (!m) return NULL;
    }
    memcpy(m->nodes, xyz, (size_t)n_points * 3 * sizeof(double));
    for (int64_t i = 0; i < 3 * n_points; i++)
        if (!isfinite(m->nodes[i])) {
            hg_fail("%s: point %lld has a non-finite coordinate", path, (long long)(i / 3));
            hg_mesh_free(m);
            return NULL;
        }
    return m;
}

/* ==== components: the "component" cell array + its "component:NAME" legend -> element sets ==== */

typedef struct legend {
    int n;
    char **name;       /* set names (the array names without the prefix) */
    int64_t *id;       /* the component index each stands for */
} legend;

static void legend_free(legend *g) {
    for (int i = 0; i < g->n; i++) free(g->name[i]);
    free(g->name);
    free(g->id);
}

/* One legend entry from the field array `array` (named COMPONENT_PREFIX NAME) of value v. */
static int legend_add(legend *g, const char *path, const char *array, double v) {
    int64_t id = as_index(v);
    if (id < 0 || id > INT32_MAX)
        return hg_fail("%s: field data %s: %.17g is not a component index", path, array, v);
    char **n2 = realloc(g->name, (size_t)(g->n + 1) * sizeof *n2);
    if (n2) g->name = n2;
    int64_t *i2 = n2 ? realloc(g->id, (size_t)(g->n + 1) * sizeof *i2) : NULL;
    if (i2) g->id = i2;
    char *name = i2 ? strdup(array + strlen(COMPONENT_PREFIX)) : NULL;
    if (!name) return hg_fail("%s: out of memory", path);
    g->name[g->n] = name;
    g->id[g->n++] = id;
    return 0;
}

/* Element sets from the component index of each cell (n_cells of them, comp[c] = -1: none).
 * Only when the cells are the mesh's elements one to one (nothing dropped or split). */
static int components_to_sets(hg_mesh *m, const char *path, const legend *g, const double *comp, int64_t n_cells) {
    if (!g->n || m->n_elems != n_cells) return 0;
    for (int64_t c = 0; c < n_cells; c++) {
        int64_t v = as_index(comp[c]);
        int k = 0;
        while (k < g->n && g->id[k] != v) k++;
        if (comp[c] != -1 && k == g->n)
            return hg_fail("%s: cell %lld has component %.17g, which no %sNAME field array names",
                           path, (long long)c, comp[c], COMPONENT_PREFIX);
    }
    int64_t *ids = malloc((size_t)(n_cells ? n_cells : 1) * sizeof *ids);
    if (!ids) return hg_fail("%s: out of memory", path);
    for (int k = 0; k < g->n; k++) {
        int64_t n = 0;
        for (int64_t c = 0; c < n_cells; c++)
            if (comp[c] == (double)g->id[k]) ids[n++] = c;
        if (hg_mesh_add_elset(m, g->name[k], ids, n)) {
            free(ids);
            return hg_fail("%s: component %s: %s", path, g->name[k], hg_error());
        }
    }
    free(ids);
    return 0;
}

/* ==== legacy .vtk reader ==== */

typedef struct legacy {
    const char *path;
    const char *buf, *p, *end;
    bool binary;
    const char *garbage;   /* a binary byte met where a word was expected (BINARY files) */
} legacy;

static int64_t legacy_line(const legacy *L) {
    int64_t n = 1;
    for (const char *q = L->buf; q < L->p && q < L->end; q++) n += *q == '\n';
    return n;
}

/* Next whitespace-separated word into w (NUL-terminated); 0, or -1 at EOF and at a binary
 * byte (then L->garbage says where: the reader's message names it). */
static int word(legacy *L, char *w, size_t cap) {
    while (L->p < L->end && isspace((unsigned char)*L->p)) L->p++;
    if (L->p >= L->end) return -1;
    size_t n = 0;
    while (L->p < L->end && !isspace((unsigned char)*L->p)) {
        if (hg_find_binary(L->p, 1)) {
            if (!L->garbage) L->garbage = L->p;
            L->p = L->end;
            return -1;
        }
        if (n + 1 < cap) w[n++] = *L->p;
        L->p++;
    }
    w[n] = 0;
    return 0;
}

static void skip_line(legacy *L) {
    while (L->p < L->end && *L->p != '\n') L->p++;
    if (L->p < L->end) L->p++;
}

static int type_size(const char *t) {
    if (!strcasecmp(t, "double") || !strcasecmp(t, "long") || !strcasecmp(t, "unsigned_long") ||
        !strcasecmp(t, "vtktypeint64") || !strcasecmp(t, "vtktypeuint64") || !strcasecmp(t, "vtkidtype"))
        return 8;
    if (!strcasecmp(t, "float") || !strcasecmp(t, "int") || !strcasecmp(t, "unsigned_int")) return 4;
    if (!strcasecmp(t, "short") || !strcasecmp(t, "unsigned_short")) return 2;
    if (!strcasecmp(t, "char") || !strcasecmp(t, "unsigned_char") || !strcasecmp(t, "bit")) return 1;
    return 0;
}

/* Big-endian binary value of VTK legacy type t. */
static double be_value(const unsigned char *q, const char *t, int size) {
    uint64_t u = 0;
    for (int k = 0; k < size; k++) u = u << 8 | q[k];
    bool uns = !strncasecmp(t, "unsigned", 8) || !strcasecmp(t, "vtktypeuint64");
    if (!strcasecmp(t, "double")) { double d; memcpy(&d, &u, 8); return d; }
    if (!strcasecmp(t, "float")) { uint32_t w = (uint32_t)u; float x; memcpy(&x, &w, 4); return x; }
    if (uns) return (double)u;
    switch (size) {
    case 1: return (int8_t)u;
    case 2: return (int16_t)u;
    case 4: return (int32_t)u;
    default: return (double)(int64_t)u;
    }
}

/* n values of type t into out (doubles). */
static int legacy_values(legacy *L, const char *t, int64_t n, double *out) {
    int size = type_size(t);
    if (!size) return hg_fail("%s:%lld: unknown data type '%s'", L->path, (long long)legacy_line(L), t);
    if (L->binary) {
        skip_line(L); /* the binary block starts after the keyword line */
        if ((int64_t)(L->end - L->p) < n * size)
            return hg_fail("%s:%lld: binary data truncated (%lld values of %s expected)", L->path,
                           (long long)legacy_line(L), (long long)n, t);
        for (int64_t i = 0; i < n; i++) out[i] = be_value((const unsigned char *)L->p + i * size, t, size);
        L->p += n * size;
        return 0;
    }
    char w[64];
    for (int64_t i = 0; i < n; i++) {
        if (word(L, w, sizeof w))
            return hg_fail("%s:%lld: file ends inside a data block (%lld of %lld values read)", L->path,
                           (long long)legacy_line(L), (long long)i, (long long)n);
        char *e;
        out[i] = strtod(w, &e);
        if (*e) return hg_fail("%s:%lld: bad number '%s'", L->path, (long long)legacy_line(L), w);
    }
    return 0;
}

static int legacy_count(legacy *L, int64_t *n, const char *what) {
    char w[64];
    char *e;
    if (word(L, w, sizeof w)) return hg_fail("%s:%lld: missing count after %s", L->path, (long long)legacy_line(L), what);
    long long v = strtoll(w, &e, 10);
    if (*e || v < 0)
        return hg_fail("%s:%lld: bad count '%s' after %s", L->path, (long long)legacy_line(L), w, what);
    /* Every counted item takes at least a byte of the file: anything more is a corrupt count. */
    if (v > (long long)(L->end - L->buf))
        return hg_fail("%s:%lld: count %lld after %s exceeds the file size", L->path,
                       (long long)legacy_line(L), v, what);
    *n = v;
    return 0;
}

/* Read a legacy cell block into c (appending). Version < 5: "n size" then n records
 * "k i1..ik"; version 5: "n_offsets n_conn" then OFFSETS and CONNECTIVITY arrays. */
static int legacy_cells(legacy *L, cells *c, int fixed_type, bool v5, const char *kw) {
    int64_t n, size;
    if (legacy_count(L, &n, kw) || legacy_count(L, &size, kw)) return -1;
    double *tmp = NULL;
    int64_t first = c->n;
    int64_t n_cells, n_conn;
    if (v5) {
        if (n < 1 && size > 0) return hg_fail("%s:%lld: bad %s counts", L->path, (long long)legacy_line(L), kw);
        n_cells = n ? n - 1 : 0, n_conn = size;
    } else {
        n_cells = n;
        n_conn = size - n;
        if (n_conn < 0) return hg_fail("%s:%lld: %s size %lld smaller than the cell count %lld", L->path,
                                       (long long)legacy_line(L), kw, (long long)size, (long long)n);
    }
    int64_t *offs = realloc(c->offs, (size_t)(first + n_cells + 1) * sizeof *offs);
    if (!offs) return hg_fail("%s: out of memory", L->path);
    c->offs = offs;
    if (first == 0) c->offs[0] = 0;
    int64_t base = c->offs[first];
    int64_t *conn = realloc(c->conn, (size_t)(base + n_conn + 1) * sizeof *conn);
    uint8_t *type = conn ? realloc(c->type, (size_t)(first + n_cells + 1)) : NULL;
    if (conn) c->conn = conn;
    if (!conn || !type) return hg_fail("%s: out of memory", L->path);
    c->type = type;
    if (v5) {
        char w[64], t[64];
        tmp = malloc((size_t)(n + n_conn + 1) * sizeof *tmp);
        if (!tmp) return hg_fail("%s: out of memory", L->path);
        int rc = 0;
        if (word(L, w, sizeof w) || strcasecmp(w, "OFFSETS") || word(L, t, sizeof t))
            rc = hg_fail("%s:%lld: %s block needs OFFSETS", L->path, (long long)legacy_line(L), kw);
        else if (legacy_values(L, t, n, tmp)) rc = -1;
        else if (word(L, w, sizeof w) || strcasecmp(w, "CONNECTIVITY") || word(L, t, sizeof t))
            rc = hg_fail("%s:%lld: %s block needs CONNECTIVITY", L->path, (long long)legacy_line(L), kw);
        else if (legacy_values(L, t, n_conn, tmp + n)) rc = -1;
        if (rc) {
            free(tmp);
            return -1;
        }
        for (int64_t i = 0; i < n_cells; i++) {
            int64_t a = as_index(tmp[i]), b = as_index(tmp[i + 1]);
            if (a < 0 || b < a || b > n_conn) {
                free(tmp);
                return hg_fail("%s: %s offsets are not increasing within the connectivity", L->path, kw);
            }
            c->offs[first + i + 1] = base + b;
        }
        for (int64_t k = 0; k < n_conn; k++) c->conn[base + k] = as_index(tmp[n + k]);
    } else {
        tmp = malloc((size_t)(size + 1) * sizeof *tmp);
        if (!tmp) return hg_fail("%s: out of memory", L->path);
        /* Records are "k i1 .. ik": read them as one block of `size` ints. */
        char t[8] = "int";
        if (legacy_values(L, t, size, tmp)) { free(tmp); return -1; }
        int64_t q = 0, k = 0;
        for (int64_t i = 0; i < n_cells; i++) {
            int64_t nv = as_index(tmp[q++]);
            if (nv < 0 || q + nv > size || k + nv > n_conn) { /* (n_conn: what the count leaves) */
                free(tmp);
                return hg_fail("%s: %s record %lld overruns the block (size %lld)", L->path, kw,
                               (long long)i, (long long)size);
            }
            for (int64_t j = 0; j < nv; j++) c->conn[base + k++] = as_index(tmp[q++]);
            c->offs[first + i + 1] = base + k;
        }
    }
    for (int64_t i = 0; i < n_cells; i++) {
        int64_t nv = c->offs[first + i + 1] - c->offs[first + i];
        c->type[first + i] = (uint8_t)(fixed_type > 0 ? fixed_type
                                       : fixed_type == -1 ? (nv == 3 ? VTK_TRIANGLE : nv == 4 ? VTK_QUAD : VTK_POLYGON)
                                       : 0);
        if (fixed_type == VTK_VERTEX && nv > 1) c->type[first + i] = VTK_POLY_VERTEX;
        if (fixed_type == VTK_LINE && nv > 2) c->type[first + i] = VTK_POLY_LINE;
    }
    c->n = first + n_cells;
    free(tmp);
    return 0;
}

/* A "FIELD name n" block: n arrays "name ncomp ntuples type" + data. Arrays named
 * COMPONENT_PREFIX NAME of one value go into the legend g (when given); the array named
 * `want` of want_n single values into out (*found set); the others are skipped. */
static int legacy_field(legacy *L, legend *g, const char *want, int64_t want_n, double *out, bool *found) {
    char w[256], t[64];
    int64_t na;
    if (word(L, w, sizeof w)) return hg_fail("%s:%lld: FIELD without a name", L->path, (long long)legacy_line(L));
    if (legacy_count(L, &na, "FIELD")) return -1;
    for (int64_t a = 0; a < na; a++) {
        int64_t nc, nt;
        if (word(L, w, sizeof w)) return hg_fail("%s:%lld: FIELD array missing", L->path, (long long)legacy_line(L));
        if (legacy_count(L, &nc, "field array") || legacy_count(L, &nt, "field array")) return -1;
        if (word(L, t, sizeof t)) return hg_fail("%s:%lld: FIELD array without a type", L->path, (long long)legacy_line(L));
        if (nc && nt > (int64_t)(L->end - L->buf) / nc) /* each value takes a byte at least */
            return hg_fail("%s:%lld: FIELD array %s of %lld x %lld values exceeds the file size", L->path,
                           (long long)legacy_line(L), w, (long long)nc, (long long)nt);
        bool mine = want && !strcmp(w, want) && nc == 1 && nt == want_n;
        double *tmp = mine ? out : malloc((size_t)(nc * nt + 1) * sizeof *tmp);
        if (!tmp) return hg_fail("%s: out of memory", L->path);
        int rc = legacy_values(L, t, nc * nt, tmp);
        if (!rc && g && nc * nt == 1 && !strncmp(w, COMPONENT_PREFIX, strlen(COMPONENT_PREFIX)))
            rc = legend_add(g, L->path, w, tmp[0]);
        if (mine) *found = !rc;
        else free(tmp);
        if (rc) return -1;
        /* VTK 9 may follow with a METADATA block (handled by the caller's loop). */
    }
    return 0;
}

/* METADATA blocks end at an empty line. */
static void legacy_skip_metadata(legacy *L) {
    skip_line(L);
    while (L->p < L->end) {
        const char *q = L->p;
        while (q < L->end && (*q == ' ' || *q == '\t' || *q == '\r')) q++;
        bool empty = q >= L->end || *q == '\n';
        skip_line(L);
        if (empty) break;
    }
}

/* The cell array "component" (n_cells values into comp, *found set) among the attributes
 * after the geometry, from the CELL_DATA or POINT_DATA keyword in kw on: SCALARS (with their
 * LOOKUP_TABLE line), VECTORS, NORMALS, FIELD arrays and METADATA are read or skipped; the
 * scan ends quietly at the end of the file or at any other keyword. */
static int legacy_component(legacy *L, const char *kw, int64_t n_cells, double *comp, bool *found) {
    char w[256], name[256], t[64], x[64];
    snprintf(w, sizeof w, "%s", kw);
    int64_t n = 0;
    bool cell = false;
    do {
        if (!strcasecmp(w, "CELL_DATA") || !strcasecmp(w, "POINT_DATA")) {
            cell = !strcasecmp(w, "CELL_DATA");
            if (legacy_count(L, &n, w)) return -1;
        } else if (!strcasecmp(w, "SCALARS") || !strcasecmp(w, "VECTORS") || !strcasecmp(w, "NORMALS")) {
            bool scalars = !strcasecmp(w, "SCALARS");
            int64_t nc = scalars ? 1 : 3;
            if (word(L, name, sizeof name) || word(L, t, sizeof t))
                return hg_fail("%s:%lld: %s without a name and a type", L->path, (long long)legacy_line(L), w);
            if (scalars) {
                if (word(L, x, sizeof x)) return hg_fail("%s:%lld: SCALARS %s without LOOKUP_TABLE", L->path, (long long)legacy_line(L), name);
                if (strcasecmp(x, "LOOKUP_TABLE")) {
                    nc = atoi(x);
                    if (nc < 1 || nc > 4 || word(L, x, sizeof x) || strcasecmp(x, "LOOKUP_TABLE"))
                        return hg_fail("%s:%lld: SCALARS %s: expected 1-4 components and LOOKUP_TABLE", L->path, (long long)legacy_line(L), name);
                }
                if (word(L, x, sizeof x)) return hg_fail("%s:%lld: LOOKUP_TABLE without a name", L->path, (long long)legacy_line(L));
            }
            bool mine = cell && scalars && nc == 1 && n == n_cells && !strcmp(name, "component");
            double *v = mine ? comp : malloc((size_t)(n * nc + 1) * sizeof *v);
            if (!v) return hg_fail("%s: out of memory", L->path);
            int rc = legacy_values(L, t, n * nc, v);
            if (!mine) free(v);
            if (rc) return -1;
            if (mine) *found = true;
        } else if (!strcasecmp(w, "FIELD")) {
            if (legacy_field(L, NULL, cell ? "component" : NULL, n_cells, comp, found)) return -1;
        } else if (!strcasecmp(w, "METADATA")) {
            legacy_skip_metadata(L);
        } else {
            break;
        }
    } while (!word(L, w, sizeof w));
    return 0;
}

hg_mesh *hg_mesh_read_vtk(const char *path) {
    size_t size;
    char *buf = hg_read_file(path, (size_t)1 << 40, &size);
    if (!buf) return NULL;
    legacy L = {path, buf, buf, buf + size, false, NULL};
    hg_mesh *m = NULL;
    double *xyz = NULL;
    int64_t n_points = -1;
    cells c = {0};
    uint8_t *ctypes = NULL;
    int64_t n_ctypes = -1;
    int version_major = 0;
    legend g = {0};
    double *comp = NULL;
    if (strncmp(buf, "# vtk DataFile Version", 22)) {
        hg_fail("%s:1: not a legacy VTK file (no '# vtk DataFile Version' header)", path);
        goto done;
    }
    version_major = atoi(buf + 22);
    skip_line(&L);
    skip_line(&L); /* title */
    char w[256];
    if (word(&L, w, sizeof w)) { hg_fail("%s:3: missing ASCII/BINARY line", path); goto done; }
    if (!strcasecmp(w, "BINARY")) L.binary = true;
    else if (strcasecmp(w, "ASCII")) { hg_fail("%s:3: expected ASCII or BINARY, got '%s'", path, w); goto done; }
    /* ASCII: every byte is text (a NUL would end a number early); BINARY: the words are
     * checked as they are read. The title line is text in both. */
    if (hg_check_text(path, buf, L.binary ? (size_t)(L.p - buf) : size)) goto done;
    if (word(&L, w, sizeof w) || strcasecmp(w, "DATASET")) { hg_fail("%s:%lld: expected DATASET", path, (long long)legacy_line(&L)); goto done; }
    char ds[64];
    if (word(&L, ds, sizeof ds)) { hg_fail("%s:%lld: DATASET without a type", path, (long long)legacy_line(&L)); goto done; }
    bool ugrid = !strcasecmp(ds, "UNSTRUCTURED_GRID"), poly = !strcasecmp(ds, "POLYDATA");
    if (!ugrid && !poly) {
        hg_fail("%s:%lld: DATASET %s is not read (POLYDATA and UNSTRUCTURED_GRID are)", path,
                (long long)legacy_line(&L), ds);
        goto done;
    }
    bool v5 = version_major >= 5;
    while (!word(&L, w, sizeof w)) {
        if (!strcasecmp(w, "POINTS")) {
            char t[64];
            if (xyz) { hg_fail("%s:%lld: a second POINTS section", path, (long long)legacy_line(&L)); goto done; }
            if (legacy_count(&L, &n_points, "POINTS")) goto done;
            if (word(&L, t, sizeof t)) { hg_fail("%s:%lld: POINTS without a data type", path, (long long)legacy_line(&L)); goto done; }
            xyz = malloc((size_t)(3 * n_points + 1) * sizeof *xyz);
            if (!xyz) { hg_fail("%s: out of memory", path); goto done; }
            if (legacy_values(&L, t, 3 * n_points, xyz)) goto done;
        } else if (!strcasecmp(w, "CELLS") && ugrid) {
            if (legacy_cells(&L, &c, 0, v5, "CELLS")) goto done;
        } else if (!strcasecmp(w, "CELL_TYPES") && ugrid) {
            if (ctypes) { hg_fail("%s:%lld: a second CELL_TYPES section", path, (long long)legacy_line(&L)); goto done; }
            if (legacy_count(&L, &n_ctypes, "CELL_TYPES")) goto done;
            double *tmp = malloc((size_t)(n_ctypes + 1) * sizeof *tmp);
            ctypes = malloc((size_t)(n_ctypes + 1));
            if (!tmp || !ctypes) { free(tmp); hg_fail("%s: out of memory", path); goto done; }
            char t[8] = "int";
            if (legacy_values(&L, t, n_ctypes, tmp)) { free(tmp); goto done; }
            for (int64_t i = 0; i < n_ctypes; i++) {
                int64_t t = as_index(tmp[i]);
                if (t < 0 || t > 255) {
                    hg_fail("%s:%lld: bad cell type %.17g", path, (long long)legacy_line(&L), tmp[i]);
                    free(tmp);
                    goto done;
                }
                ctypes[i] = (uint8_t)t;
            }
            free(tmp);
        } else if (poly && (!strcasecmp(w, "POLYGONS") || !strcasecmp(w, "VERTICES") ||
                            !strcasecmp(w, "LINES") || !strcasecmp(w, "TRIANGLE_STRIPS"))) {
            int t = !strcasecmp(w, "POLYGONS") ? -1 : !strcasecmp(w, "VERTICES") ? VTK_VERTEX
                    : !strcasecmp(w, "LINES") ? VTK_LINE : VTK_TRIANGLE_STRIP;
            if (legacy_cells(&L, &c, t, v5, w)) goto done;
        } else if (!strcasecmp(w, "FIELD")) {
            if (legacy_field(&L, &g, NULL, 0, NULL, NULL)) goto done;
        } else if (!strcasecmp(w, "METADATA")) {
            legacy_skip_metadata(&L);
        } else if (!strcasecmp(w, "POINT_DATA") || !strcasecmp(w, "CELL_DATA")) {
            break; /* attributes follow: the geometry is complete */
        } else {
            hg_fail("%s:%lld: unexpected keyword '%s' in %s", path, (long long)legacy_line(&L), w, ds);
            goto done;
        }
    }
    if (L.garbage) goto done; /* the loop stopped at binary bytes, not at the end */
    if (n_points < 0) { hg_fail("%s: no POINTS section", path); goto done; }
    if (ugrid) {
        if (c.n && n_ctypes != c.n) {
            hg_fail("%s: CELL_TYPES has %lld entries for %lld cells", path, (long long)n_ctypes, (long long)c.n);
            goto done;
        }
        for (int64_t i = 0; i < c.n; i++) c.type[i] = ctypes[i];
    }
    m = cells_to_mesh(path, xyz, n_points, &c);
    /* with a component legend, the component array among the attributes -> element sets */
    if (m && g.n && L.p < L.end) {
        bool found = false;
        comp = malloc((size_t)(c.n + 1) * sizeof *comp);
        if (!comp) hg_fail("%s: out of memory", path);
        if (!comp || legacy_component(&L, w, c.n, comp, &found) ||
            (found && components_to_sets(m, path, &g, comp, c.n))) {
            hg_mesh_free(m);
            m = NULL;
        }
    }
done:
    if (!m && L.garbage) hg_fail_binary(path, buf, L.garbage); /* the real cause */
    free(buf);
    free(xyz);
    free(ctypes);
    free(comp);
    legend_free(&g);
    cells_free(&c);
    return m;
}

/* ==== XML reader (.vtu, .vtp) ==== */

typedef struct xml {
    const char *path, *buf, *end;
    int header_size;        /* 4 (UInt32) or 8 (UInt64) */
    const char *appended;   /* first byte after '_' in <AppendedData>, or NULL */
    bool appended_b64;
    char compressor[64];    /* "" when none */
} xml;

static int64_t xml_line(const xml *X, const char *at) {
    int64_t n = 1;
    for (const char *q = X->buf; q < at && q < X->end; q++) n += *q == '\n';
    return n;
}

/* Attribute value of `name` inside the tag starting at tag (up to '>'), into out. */
static bool attr(const char *tag, const char *name, char *out, size_t cap) {
    const char *close = strchr(tag, '>');
    size_t nl = strlen(name);
    for (const char *q = tag; q && q < close; q++) {
        if (!strncmp(q, name, nl) && q[nl] == '=' && (q[nl + 1] == '"' || q[nl + 1] == '\'') &&
            isspace((unsigned char)q[-1])) {
            char quote = q[nl + 1];
            const char *v = q + nl + 2, *e = strchr(v, quote);
            if (!e || e > close) return false;
            size_t n = (size_t)(e - v) < cap - 1 ? (size_t)(e - v) : cap - 1;
            memcpy(out, v, n);
            out[n] = 0;
            return true;
        }
    }
    return false;
}

static int b64_value(char ch) {
    const char *q = ch ? strchr(b64, ch) : NULL;
    return q ? (int)(q - b64) : -1;
}

/* Decode base64 text [s, e) skipping whitespace; stops at a padded quadruple or once cap bytes
 * are out (the rest of the last quadruple dropped). Returns the bytes written into out, sets
 * *next after the consumed text, -1 on bad input. */
static int64_t b64_decode(const char *s, const char *e, unsigned char *out, int64_t cap, const char **next) {
    int64_t n = 0;
    int q[4], k = 0;
    while (s < e) {
        char ch = *s++;
        if (isspace((unsigned char)ch)) continue;
        if (ch == '=') q[k++] = -2;
        else if ((q[k++] = b64_value(ch)) < 0) return -1;
        if (k == 4) {
            int bytes = q[2] == -2 ? 1 : q[3] == -2 ? 2 : 3;
            if (q[0] < 0 || q[1] < 0) return -1;
            unsigned v = (unsigned)q[0] << 18 | (unsigned)q[1] << 12 | (unsigned)(q[2] < 0 ? 0 : q[2]) << 6 | (unsigned)(q[3] < 0 ? 0 : q[3]);
            unsigned char b[3] = {(unsigned char)(v >> 16), (unsigned char)(v >> 8), (unsigned char)v};
            for (int j = 0; j < bytes && n < cap; j++) out[n++] = b[j];
            k = 0;
            if (bytes < 3 || n == cap) break; /* padding ends a stream */
        }
    }
    if (next) *next = s;
    return n;
}

static int xml_type_size(const char *t) {
    if (!strcmp(t, "Float64") || !strcmp(t, "Int64") || !strcmp(t, "UInt64")) return 8;
    if (!strcmp(t, "Float32") || !strcmp(t, "Int32") || !strcmp(t, "UInt32")) return 4;
    if (!strcmp(t, "Int16") || !strcmp(t, "UInt16")) return 2;
    if (!strcmp(t, "Int8") || !strcmp(t, "UInt8")) return 1;
    return 0;
}

static double le_value(const unsigned char *q, const char *t) {
    int size = xml_type_size(t);
    uint64_t u = 0;
    for (int k = size - 1; k >= 0; k--) u = u << 8 | q[k];
    if (!strcmp(t, "Float64")) { double d; memcpy(&d, &u, 8); return d; }
    if (!strcmp(t, "Float32")) { uint32_t w = (uint32_t)u; float x; memcpy(&x, &w, 4); return x; }
    if (t[0] == 'U') return (double)u;
    switch (size) {
    case 1: return (int8_t)u;
    case 2: return (int16_t)u;
    case 4: return (int32_t)u;
    default: return (double)(int64_t)u;
    }
}

/* The DataArray whose tag starts at tag: exactly n values into out. */
static int xml_array(xml *X, const char *tag, int64_t n, double *out, const char *what) {
    char type[32] = "", format[32] = "ascii", offset[32] = "";
    int64_t line = xml_line(X, tag);
    attr(tag, "type", type, sizeof type);
    attr(tag, "format", format, sizeof format);
    int size = xml_type_size(type);
    if (!size) return hg_fail("%s:%lld: %s: DataArray type '%s' not supported", X->path, (long long)line, what, type);
    const char *body = strchr(tag, '>');
    if (!body) return hg_fail("%s:%lld: %s: unterminated tag", X->path, (long long)line, what);
    body++;
    const char *stop = strstr(body, "</DataArray>");
    if (!strcmp(format, "ascii")) {
        if (!stop) return hg_fail("%s:%lld: %s: no </DataArray>", X->path, (long long)line, what);
        const char *q = body;
        for (int64_t i = 0; i < n; i++) {
            char *e;
            while (q < stop && isspace((unsigned char)*q)) q++;
            if (q >= stop)
                return hg_fail("%s:%lld: %s: %lld values, %lld expected", X->path, (long long)line, what,
                               (long long)i, (long long)n);
            out[i] = strtod(q, &e);
            if (e == q || e > stop) return hg_fail("%s:%lld: %s: bad number", X->path, (long long)xml_line(X, q), what);
            q = e;
        }
        return 0;
    }
    if (X->compressor[0])
        return hg_fail("%s:%lld: %s: compressed VTK XML data (%s) is not supported: write it "
                       "uncompressed (meshio: compression=None; VTK: SetCompressorTypeToNone) or "
                       "as ASCII", X->path, (long long)line, what, X->compressor);
    const char *src, *src_end;
    bool b64 = true;
    if (!strcmp(format, "binary")) {
        if (!stop) return hg_fail("%s:%lld: %s: no </DataArray>", X->path, (long long)line, what);
        src = body, src_end = stop;
    } else if (!strcmp(format, "appended")) {
        if (!X->appended || !attr(tag, "offset", offset, sizeof offset))
            return hg_fail("%s:%lld: %s: appended data without <AppendedData> or offset", X->path, (long long)line, what);
        char *e;
        errno = 0;
        long long off = strtoll(offset, &e, 10); /* checked before any pointer is formed */
        if (e == offset || *e || errno || off < 0 || off > (long long)(X->end - X->appended))
            return hg_fail("%s:%lld: %s: appended-data offset '%s' is not within the file", X->path, (long long)line,
                           what, offset);
        src = X->appended + off, src_end = X->end;
        b64 = X->appended_b64;
    } else {
        return hg_fail("%s:%lld: %s: unknown DataArray format '%s'", X->path, (long long)line, what, format);
    }
    int hs = X->header_size;
    int64_t bytes = n * size;
    unsigned char *raw = malloc((size_t)(bytes + hs + 8));
    if (!raw) return hg_fail("%s: out of memory", X->path);
    int64_t got;
    if (b64) {
        /* The header and the data are one base64 stream or two (the header padded on its own):
         * the header's last quadruple ends in '=' exactly when it was encoded alone. */
        int quad_chars = 4 * ((hs + 2) / 3), seen = 0;
        const char *q = src;
        for (; q < src_end && seen < quad_chars; q++)
            if (!isspace((unsigned char)*q)) seen++;
        bool separate = seen == quad_chars && q[-1] == '=';
        if (separate) {
            const char *after;
            int64_t h = b64_decode(src, src_end, raw, hs, &after);
            got = h == hs ? b64_decode(after, src_end, raw + hs, bytes, NULL) : -1;
            got = got < 0 ? -1 : got + hs;
        } else {
            got = b64_decode(src, src_end, raw, bytes + hs, NULL);
        }
    } else {
        got = src_end - src < bytes + hs ? src_end - src : bytes + hs;
        memcpy(raw, src, (size_t)got);
    }
    if (got < hs) {
        free(raw);
        return hg_fail("%s:%lld: %s: bad or truncated binary data", X->path, (long long)line, what);
    }
    uint64_t declared = 0;
    for (int k = hs - 1; k >= 0; k--) declared = declared << 8 | raw[k];
    if ((int64_t)declared != bytes || got - hs < bytes) {
        free(raw);
        return hg_fail("%s:%lld: %s: %lld bytes of data, %lld expected (%lld values of %s)", X->path,
                       (long long)line, what, (long long)(got - hs < (int64_t)declared ? got - hs : (int64_t)declared),
                       (long long)bytes, (long long)n, type);
    }
    for (int64_t i = 0; i < n; i++) out[i] = le_value(raw + hs + i * size, type);
    free(raw);
    return 0;
}

/* Find the DataArray named `name` between [from, to), or the first one when name is NULL. */
static const char *find_array(const char *from, const char *to, const char *name) {
    const char *q = from;
    while ((q = strstr(q, "<DataArray")) && q < to) {
        char n[64];
        if (!name || (attr(q, "Name", n, sizeof n) && !strcmp(n, name))) return q;
        q += 10;
    }
    return NULL;
}

static int64_t piece_count(const char *piece, const char *name) {
    char v[32];
    return attr(piece, name, v, sizeof v) ? atoll(v) : 0;
}

/* Cells of a section (<Cells>, <Polys>, <Verts>, <Lines>, <Strips>) appended to c. */
static int xml_cells(xml *X, const char *piece, const char *section, int64_t n, int fixed_type, cells *c) {
    if (n == 0) return 0;
    if (n < 0 || n > (int64_t)(X->end - X->buf))
        return hg_fail("%s: implausible cell count %lld for <%s>", X->path, (long long)n, section);
    char open[32], close[32];
    snprintf(open, sizeof open, "<%s", section);
    snprintf(close, sizeof close, "</%s>", section);
    const char *s = strstr(piece, open), *e = s ? strstr(s, close) : NULL;
    if (!s || !e) return hg_fail("%s: %lld cells declared but no <%s> section", X->path, (long long)n, section);
    const char *ta = find_array(s, e, "offsets"), *tc = find_array(s, e, "connectivity");
    const char *tt = fixed_type ? NULL : find_array(s, e, "types");
    if (!ta || !tc || (!fixed_type && !tt))
        return hg_fail("%s:%lld: <%s> needs connectivity, offsets%s arrays", X->path, (long long)xml_line(X, s),
                       section, fixed_type ? "" : " and types");
    double *offs = malloc((size_t)n * sizeof *offs);
    if (!offs) return hg_fail("%s: out of memory", X->path);
    if (xml_array(X, ta, n, offs, "offsets")) { free(offs); return -1; }
    int64_t n_conn = as_index(offs[n - 1]);
    if (n_conn < 0 || n_conn > (int64_t)(X->end - X->buf)) { /* each value takes a byte at least */
        hg_fail("%s: implausible connectivity size %.17g in <%s>", X->path, offs[n - 1], section);
        free(offs);
        return -1;
    }
    double *conn = malloc((size_t)(n_conn + 1) * sizeof *conn);
    double *types = malloc((size_t)n * sizeof *types);
    int64_t first = c->n, base = first ? c->offs[first] : 0;
    int64_t *o2 = realloc(c->offs, (size_t)(first + n + 1) * sizeof *o2);
    if (o2) c->offs = o2;
    int64_t *c2 = realloc(c->conn, (size_t)(base + n_conn + 1) * sizeof *c2);
    if (c2) c->conn = c2;
    uint8_t *t2 = realloc(c->type, (size_t)(first + n + 1));
    if (t2) c->type = t2;
    int rc = -1;
    if (!conn || !types || !o2 || !c2 || !t2) { hg_fail("%s: out of memory", X->path); goto done; }
    if (xml_array(X, tc, n_conn, conn, "connectivity")) goto done;
    if (tt && xml_array(X, tt, n, types, "types")) goto done;
    c->offs[0] = first ? c->offs[0] : 0;
    int64_t prev = 0;
    for (int64_t i = 0; i < n; i++) {
        int64_t b = as_index(offs[i]);
        if (b < prev || b > n_conn) { hg_fail("%s: <%s> offsets are not increasing", X->path, section); goto done; }
        if (tt && (as_index(types[i]) < 0 || as_index(types[i]) > 255)) {
            hg_fail("%s: <%s> cell %lld has a bad type %.17g", X->path, section, (long long)i, types[i]);
            goto done;
        }
        c->offs[first + i + 1] = base + b;
        int64_t nv = b - prev;
        c->type[first + i] = (uint8_t)(tt ? as_index(types[i]) : fixed_type > 0 ? fixed_type
                                       : nv == 3 ? VTK_TRIANGLE : nv == 4 ? VTK_QUAD : VTK_POLYGON);
        if (fixed_type == VTK_VERTEX && nv > 1) c->type[first + i] = VTK_POLY_VERTEX;
        prev = b;
    }
    for (int64_t k = 0; k < n_conn; k++) c->conn[base + k] = as_index(conn[k]); /* -1: caught later */
    c->n = first + n;
    rc = 0;
done:
    free(offs);
    free(conn);
    free(types);
    return rc;
}

/* The component legend (dataset <FieldData> before the piece: DataArrays named
 * COMPONENT_PREFIX NAME) and the piece's "component" cell array -> element sets of m. */
static int xml_components(xml *X, const char *piece, hg_mesh *m, int64_t n_cells) {
    const char *fd = strstr(X->buf, "<FieldData");
    if (!fd || fd > piece) return 0;
    const char *fd_end = strstr(fd, "</FieldData>");
    if (!fd_end || fd_end > piece) return hg_fail("%s:%lld: <FieldData> without its end", X->path, (long long)xml_line(X, fd));
    legend g = {0};
    double *comp = NULL;
    int rc = -1;
    for (const char *q = fd; (q = strstr(q, "<DataArray")) && q < fd_end; q += 10) {
        char name[256];
        double v;
        if (!attr(q, "Name", name, sizeof name) || strncmp(name, COMPONENT_PREFIX, strlen(COMPONENT_PREFIX))) continue;
        if (xml_array(X, q, 1, &v, name) || legend_add(&g, X->path, name, v)) goto done;
    }
    const char *cd = g.n ? strstr(piece, "<CellData") : NULL, *cd_end = cd ? strstr(cd, "</CellData>") : NULL;
    const char *a = cd_end ? find_array(cd, cd_end, "component") : NULL;
    char nc[16] = "1";
    if (a) attr(a, "NumberOfComponents", nc, sizeof nc);
    if (a && !strcmp(nc, "1")) {
        if (!(comp = malloc((size_t)(n_cells + 1) * sizeof *comp))) { hg_fail("%s: out of memory", X->path); goto done; }
        if (xml_array(X, a, n_cells, comp, "component") || components_to_sets(m, X->path, &g, comp, n_cells)) goto done;
    }
    rc = 0;
done:
    free(comp);
    legend_free(&g);
    return rc;
}

hg_mesh *hg_mesh_read_vtu(const char *path) {
    size_t size;
    char *buf = hg_read_file(path, (size_t)1 << 40, &size);
    if (!buf) return NULL;
    xml X = {path, buf, buf + size, 4, NULL, false, ""};
    hg_mesh *m = NULL;
    double *xyz = NULL;
    cells c = {0};
    /* Text throughout (XML allows no control characters but tab, LF, CR), but for raw
     * appended data: binary bytes are refused before the '_' of <AppendedData encoding="raw">. */
    const char *bin = hg_find_binary(buf, size);
    if (bin) {
        const char *ad = memmem(buf, (size_t)(bin - buf), "<AppendedData", 13), *gt = NULL;
        char enc[32] = "";
        if (ad && (gt = memchr(ad, '>', (size_t)(bin - ad)))) attr(ad, "encoding", enc, sizeof enc);
        const char *u = gt && !strcmp(enc, "raw") ? memchr(gt, '_', (size_t)(bin - gt)) : NULL;
        if (!u) {
            hg_fail_binary(path, buf, bin);
            goto done;
        }
    }
    const char *vf = strstr(buf, "<VTKFile");
    char v[64];
    if (!vf) { hg_fail("%s: not a VTK XML file (no <VTKFile>)", path); goto done; }
    /* VTK names a compressor even for ASCII files: it matters for binary data only. */
    if (attr(vf, "compressor", v, sizeof v)) snprintf(X.compressor, sizeof X.compressor, "%s", v);
    if (attr(vf, "byte_order", v, sizeof v) && strcmp(v, "LittleEndian")) {
        hg_fail("%s: byte_order %s is not supported (LittleEndian only)", path, v);
        goto done;
    }
    if (attr(vf, "header_type", v, sizeof v)) {
        if (!strcmp(v, "UInt64")) X.header_size = 8;
        else if (strcmp(v, "UInt32")) { hg_fail("%s: header_type %s not supported", path, v); goto done; }
    }
    char type[64] = "";
    attr(vf, "type", type, sizeof type);
    bool ugrid = !strcmp(type, "UnstructuredGrid"), poly = !strcmp(type, "PolyData");
    if (!ugrid && !poly) {
        hg_fail("%s: VTK XML type '%s' is not read (UnstructuredGrid and PolyData are)", path, type);
        goto done;
    }
    const char *ad = strstr(buf, "<AppendedData");
    if (ad) {
        char enc[32] = "raw";
        attr(ad, "encoding", enc, sizeof enc);
        const char *u = strchr(ad, '>');
        u = u ? strchr(u, '_') : NULL;
        if (!u) { hg_fail("%s: <AppendedData> without its '_' marker", path); goto done; }
        X.appended = u + 1;
        X.appended_b64 = !strcmp(enc, "base64");
    }
    const char *piece = strstr(buf, "<Piece");
    if (!piece) { hg_fail("%s: no <Piece>", path); goto done; }
    if (strstr(piece + 6, "<Piece")) { hg_fail("%s: several <Piece>s; one is read", path); goto done; }
    int64_t np = piece_count(piece, "NumberOfPoints");
    if (np < 0 || np > (int64_t)size) { hg_fail("%s: implausible NumberOfPoints %lld", path, (long long)np); goto done; }
    const char *pts = strstr(piece, "<Points"), *pts_end = pts ? strstr(pts, "</Points>") : NULL;
    if (np < 0 || (np > 0 && (!pts || !pts_end))) { hg_fail("%s: no <Points> section", path); goto done; }
    xyz = malloc((size_t)(3 * np + 1) * sizeof *xyz);
    if (!xyz) { hg_fail("%s: out of memory", path); goto done; }
    if (np > 0) {
        const char *a = find_array(pts, pts_end, NULL);
        char nc[16] = "1";
        if (!a) { hg_fail("%s: <Points> has no DataArray", path); goto done; }
        attr(a, "NumberOfComponents", nc, sizeof nc);
        if (atoi(nc) != 3) { hg_fail("%s:%lld: Points need 3 components (got %s)", path, (long long)xml_line(&X, a), nc); goto done; }
        if (xml_array(&X, a, 3 * np, xyz, "Points")) goto done;
    }
    if (ugrid) {
        if (xml_cells(&X, piece, "Cells", piece_count(piece, "NumberOfCells"), 0, &c)) goto done;
    } else if (xml_cells(&X, piece, "Verts", piece_count(piece, "NumberOfVerts"), VTK_VERTEX, &c) ||
               xml_cells(&X, piece, "Lines", piece_count(piece, "NumberOfLines"), VTK_LINE, &c) ||
               xml_cells(&X, piece, "Strips", piece_count(piece, "NumberOfStrips"), VTK_TRIANGLE_STRIP, &c) ||
               xml_cells(&X, piece, "Polys", piece_count(piece, "NumberOfPolys"), -1, &c)) {
        goto done;
    }
    m = cells_to_mesh(path, xyz, np, &c);
    if (m && ugrid && xml_components(&X, piece, m, c.n)) {
        hg_mesh_free(m);
        m = NULL;
    }
done:
    free(buf);
    free(xyz);
    cells_free(&c);
    return m;
}

/* ==== by extension ==== */

static bool ends_with(const char *s, const char *suffix) {
    size_t n = strlen(s), k = strlen(suffix);
    return n >= k && !strcasecmp(s + n - k, suffix);
}

hg_mesh *hg_mesh_read(const char *path) {
    if (!path) { hg_fail("mesh_read: NULL path"); return NULL; }
    if (ends_with(path, ".inp")) return hg_mesh_read_inp(path);
    if (ends_with(path, ".vtk")) return hg_mesh_read_vtk(path);
    if (ends_with(path, ".vtu") || ends_with(path, ".vtp")) return hg_mesh_read_vtu(path);
    hg_fail("%s: unknown mesh format (.inp, .vtk, .vtu, .vtp are read)", path);
    return NULL;
}

int hg_mesh_write(const hg_mesh *m, const char *path, const hg_mesh_vtk_opts *opts) {
    if (!path) return hg_fail("mesh_write: NULL path");
    if (ends_with(path, ".inp")) return hg_mesh_write_inp(m, path, NULL);
    if (ends_with(path, ".vtk")) return hg_mesh_write_vtk(m, path, opts);
    if (ends_with(path, ".vtu")) return hg_mesh_write_vtu(m, path, opts);
    return hg_fail("%s: unknown mesh format (.inp, .vtk, .vtu are written)", path);
}
