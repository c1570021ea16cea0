/* Abaqus / CalculiX .inp decks: the mesh part (nodes, one element family, sets, element
 * surfaces). Other keywords (materials, steps, ...) are skipped with their data lines.
 * Every error names file:line. Sets are resolved after the whole file is read, so a set may
 * list elements defined further down (as HyperMesh exports sometimes do). */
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
#include "mesh/topology.h"
#include "tensor/error.h"
#include "tensor/text.h"

/* ---- growable arrays ---- */

typedef struct i64vec { int64_t *v; int64_t n, cap; } i64vec;

static int push(i64vec *a, int64_t x) {
    if (a->n == a->cap) {
        int64_t cap = a->cap ? 2 * a->cap : 64;
        int64_t *v = realloc(a->v, (size_t)cap * sizeof *v);
        if (!v) return hg_fail("inp reader: out of memory");
        a->v = v, a->cap = cap;
    }
    a->v[a->n++] = x;
    return 0;
}

/* ---- lines and tokens ---- */

typedef struct reader {
    const char *path;
    char *buf;        /* whole file, lines NUL-terminated in place */
    char **lines;
    int64_t n_lines, at;
    int64_t size;     /* bytes: the bound of every count (see members_fit) */
} reader;

/* The whole file, refused when it holds binary bytes (a NUL would silently end a line). */
static int read_lines(reader *r, const char *path) {
    memset(r, 0, sizeof *r);
    r->path = path;
    size_t size;
    if (!(r->buf = hg_read_text(path, (size_t)1 << 40, &size))) return -1;
    r->size = (int64_t)size;
    int64_t cap = 1;
    for (size_t i = 0; i < size; i++) cap += r->buf[i] == '\n';
    r->lines = malloc((size_t)cap * sizeof *r->lines);
    if (!r->lines) return hg_fail("%s: out of memory", path);
    char *p = r->buf;
    while (*p || p == r->buf) {
        char *nl = strchr(p, '\n');
        r->lines[r->n_lines++] = p;
        if (!nl) break;
        *nl = 0;
        if (nl > p && nl[-1] == '\r') nl[-1] = 0;
        p = nl + 1;
        if (!*p) break;
    }
    return 0;
}

static void free_lines(reader *r) {
    free(r->buf);
    free(r->lines);
}

static bool blank(const char *s) {
    while (*s && isspace((unsigned char)*s)) s++;
    return !*s;
}
static bool is_comment(const char *s) { return s[0] == '*' && s[1] == '*'; }
static bool is_keyword(const char *s) { return s[0] == '*' && s[1] != '*'; }

/* Next line that is neither blank nor a comment; NULL at EOF. r->at is then its index + 1. */
static char *next_line(reader *r) {
    while (r->at < r->n_lines) {
        char *s = r->lines[r->at++];
        while (*s == ' ' || *s == '\t') s++;
        if (!blank(s) && !is_comment(s)) return s;
    }
    return NULL;
}
/* The next meaningful line without consuming it. */
static char *peek_line(reader *r) {
    int64_t save = r->at;
    char *s = next_line(r);
    r->at = save;
    return s;
}
static int64_t lineno(const reader *r) { return r->at; } /* 1-based number of the last line read */

/* Split a data line on commas (in place), trimming blanks; a trailing empty field (line ends
 * with a comma) is dropped and reported in *trailing. Returns the field count (<= max). */
static int split(char *s, char **tok, int max, bool *trailing) {
    int n = 0;
    *trailing = false;
    while (1) {
        while (*s == ' ' || *s == '\t') s++;
        char *start = s, *comma = strchr(s, ',');
        char *end = comma ? comma : s + strlen(s);
        char *e = end;
        while (e > start && isspace((unsigned char)e[-1])) e--;
        bool last = !comma;
        *e = 0;
        if (last && e == start && n > 0) { *trailing = true; break; }
        if (n < max) tok[n] = start;
        n++;
        if (last) break;
        s = comma + 1;
    }
    return n;
}

static int parse_i64(const char *t, int64_t *v) {
    char *end;
    errno = 0;
    long long x = strtoll(t, &end, 10);
    if (end == t || *end || errno) return -1;
    *v = x;
    return 0;
}

static int parse_f64(const char *t, double *v) {
    char *end;
    /* Fortran-style exponents (1.0D+02) appear in old decks. */
    char tmp[64];
    size_t n = strlen(t);
    if (n < sizeof tmp) {
        memcpy(tmp, t, n + 1);
        for (char *p = tmp; *p; p++)
            if (*p == 'd' || *p == 'D') *p = 'e';
        t = tmp;
    }
    *v = strtod(t, &end);
    if (end == t || *end) return -1;
    return 0;
}

/* ---- keyword lines ---- */

typedef struct keyword {
    char name[40];          /* upper case, e.g. "ELEMENT", "SOLID SECTION" */
    int n_params;
    char key[16][32];       /* upper case */
    char *value[16];        /* as written (points into the line), "" when absent */
} keyword;

static void upcase(char *s) { for (; *s; s++) *s = (char)toupper((unsigned char)*s); }

static void parse_keyword(char *line, keyword *k) {
    memset(k, 0, sizeof *k);
    bool trailing;
    char *tok[17];
    int n = split(line + 1, tok, 17, &trailing);
    if (n > 17) n = 17;
    snprintf(k->name, sizeof k->name, "%s", tok[0]);
    upcase(k->name);
    for (int i = 1; i < n && k->n_params < 16; i++) {
        char *eq = strchr(tok[i], '=');
        char *val = "";
        if (eq) {
            *eq = 0;
            val = eq + 1;
            while (*val == ' ' || *val == '\t') val++;
            char *e = eq;
            while (e > tok[i] && isspace((unsigned char)e[-1])) *--e = 0;
        }
        snprintf(k->key[k->n_params], 32, "%s", tok[i]);
        upcase(k->key[k->n_params]);
        k->value[k->n_params++] = val;
    }
}

static const char *param(const keyword *k, const char *key) {
    for (int i = 0; i < k->n_params; i++)
        if (!strcmp(k->key[i], key)) return k->value[i];
    return NULL;
}

/* ---- raw sets, resolved at the end ---- */

typedef struct raw_set {
    char *name;
    bool is_elset;
    i64vec ids;             /* file ids, or -(1 + index into refs) for a set name */
    i64vec lines;           /* the line of each entry, for error messages */
    char **refs;
    int n_refs;
} raw_set;

typedef struct raw_surface {
    char *name;
    int64_t line;
    i64vec elem;            /* file element id, or -(1 + ref index) for an elset name */
    i64vec face;
    i64vec lines;
    char **refs;
    int n_refs;
} raw_surface;

typedef struct deck {
    i64vec node_ids, node_lines;
    double *xyz; int64_t xyz_cap;
    i64vec elem_ids, elem_lines, conn;
    int family;             /* -1 none yet, else hg_mesh_elem_type */
    char elem_name[16];
    raw_set *sets; int n_sets;
    raw_surface *surfs; int n_surfs;
    int64_t members;        /* set and surface members so far (GENERATE ranges expanded) */
} deck;

/* Every member of a set or surface is a node or element the file defines, each taking bytes
 * of it: so the members of all sets, however written (GENERATE ranges, sets of sets), are at
 * most the file's size in bytes. Checked before anything is allocated for them. */
static bool members_fit(deck *d, int64_t more, int64_t size) {
    if (more > size - d->members) return false;
    d->members += more;
    return true;
}

static raw_set *get_set(deck *d, const char *name, bool is_elset) {
    for (int i = 0; i < d->n_sets; i++)
        if (d->sets[i].is_elset == is_elset && !strcasecmp(d->sets[i].name, name)) return &d->sets[i];
    raw_set *g = realloc(d->sets, (size_t)(d->n_sets + 1) * sizeof *g);
    if (!g) { hg_fail("inp reader: out of memory"); return NULL; }
    d->sets = g;
    raw_set *s = &g[d->n_sets];
    memset(s, 0, sizeof *s);
    s->name = strdup(name);
    s->is_elset = is_elset;
    if (!s->name) { hg_fail("inp reader: out of memory"); return NULL; }
    d->n_sets++;
    return s;
}

static int add_ref(char ***refs, int *n, const char *name) {
    char **g = realloc(*refs, (size_t)(*n + 1) * sizeof *g);
    if (!g) return hg_fail("inp reader: out of memory");
    *refs = g;
    if (!(g[*n] = strdup(name))) return hg_fail("inp reader: out of memory");
    return (*n)++;
}

static void free_deck(deck *d) {
    free(d->node_ids.v);
    free(d->node_lines.v);
    free(d->xyz);
    free(d->elem_ids.v);
    free(d->elem_lines.v);
    free(d->conn.v);
    for (int i = 0; i < d->n_sets; i++) {
        raw_set *s = &d->sets[i];
        free(s->name);
        free(s->ids.v);
        free(s->lines.v);
        for (int j = 0; j < s->n_refs; j++) free(s->refs[j]);
        free(s->refs);
    }
    free(d->sets);
    for (int i = 0; i < d->n_surfs; i++) {
        raw_surface *s = &d->surfs[i];
        free(s->name);
        free(s->elem.v);
        free(s->face.v);
        free(s->lines.v);
        for (int j = 0; j < s->n_refs; j++) free(s->refs[j]);
        free(s->refs);
    }
    free(d->surfs);
}

/* Element type name -> family, -1 if unknown. */
static int elem_family(const char *type) {
    static const struct { const char *name; hg_mesh_elem_type t; } table[] = {
        {"C3D8", HG_MESH_HEX8}, {"C3D8R", HG_MESH_HEX8}, {"C3D8I", HG_MESH_HEX8}, {"C3D8H", HG_MESH_HEX8},
        {"C3D8RH", HG_MESH_HEX8}, {"C3D8IH", HG_MESH_HEX8}, {"C3D4", HG_MESH_TET4}, {"C3D4H", HG_MESH_TET4},
        {"S4", HG_MESH_QUAD4}, {"S4R", HG_MESH_QUAD4}, {"M3D4", HG_MESH_QUAD4}, {"M3D4R", HG_MESH_QUAD4},
        {"S3", HG_MESH_TRI3}, {"S3R", HG_MESH_TRI3}, {"M3D3", HG_MESH_TRI3},
    };
    for (size_t i = 0; i < sizeof table / sizeof *table; i++)
        if (!strcasecmp(type, table[i].name)) return (int)table[i].t;
    return -1;
}

/* ---- block readers: each consumes the data lines after its keyword ---- */

static int read_nodes(reader *r, deck *d, const keyword *k) {
    raw_set *ns = NULL;
    const char *nset = param(k, "NSET");
    if (nset && *nset && !(ns = get_set(d, nset, false))) return -1;
    char *line;
    while ((line = peek_line(r)) && !is_keyword(line)) {
        next_line(r);
        char *tok[8];
        bool trailing;
        int n = split(line, tok, 8, &trailing);
        int64_t id;
        double x[3] = {0, 0, 0};
        if (n < 3 || n > 4)
            return hg_fail("%s:%lld: node record needs 'id, x, y[, z]' (%d fields)", r->path,
                           (long long)lineno(r), n);
        if (parse_i64(tok[0], &id) || id <= 0)
            return hg_fail("%s:%lld: bad node id '%s'", r->path, (long long)lineno(r), tok[0]);
        for (int c = 1; c < n; c++) {
            if (parse_f64(tok[c], &x[c - 1]))
                return hg_fail("%s:%lld: bad coordinate '%s'", r->path, (long long)lineno(r), tok[c]);
            if (!isfinite(x[c - 1]))
                return hg_fail("%s:%lld: non-finite coordinate '%s' of node %lld", r->path,
                               (long long)lineno(r), tok[c], (long long)id);
        }
        if (d->node_ids.n == d->xyz_cap) {
            int64_t cap = d->xyz_cap ? 2 * d->xyz_cap : 256;
            double *g = realloc(d->xyz, (size_t)cap * 3 * sizeof *g);
            if (!g) return hg_fail("inp reader: out of memory");
            d->xyz = g, d->xyz_cap = cap;
        }
        memcpy(d->xyz + 3 * d->node_ids.n, x, sizeof x);
        if (push(&d->node_ids, id) || push(&d->node_lines, lineno(r))) return -1;
        if (ns && (push(&ns->ids, id) || push(&ns->lines, lineno(r)))) return -1;
    }
    return 0;
}

static int read_elements(reader *r, deck *d, const keyword *k, int64_t kw_line) {
    const char *type = param(k, "TYPE");
    if (!type || !*type) return hg_fail("%s:%lld: *ELEMENT without TYPE=", r->path, (long long)kw_line);
    int fam = elem_family(type);
    if (fam < 0)
        return hg_fail("%s:%lld: unknown element type '%s' (C3D8, C3D8R, C3D8I, C3D4, S4, S4R, S3 "
                       "are read)", r->path, (long long)kw_line, type);
    if (d->family >= 0 && d->family != fam)
        return hg_fail("%s:%lld: element type %s mixes %s with %s elements read before; one "
                       "element family per mesh", r->path, (long long)kw_line, type,
                       hg_mesh_elem_type_name((hg_mesh_elem_type)fam),
                       hg_mesh_elem_type_name((hg_mesh_elem_type)d->family));
    if (d->family < 0) {
        d->family = fam;
        snprintf(d->elem_name, sizeof d->elem_name, "%s", type);
        upcase(d->elem_name);
    }
    raw_set *es = NULL;
    const char *elset = param(k, "ELSET");
    if (elset && *elset && !(es = get_set(d, elset, true))) return -1;
    int npe = hg_mesh_nodes_per_elem((hg_mesh_elem_type)fam);
    char *line;
    while ((line = peek_line(r)) && !is_keyword(line)) {
        next_line(r);
        int64_t first = lineno(r), vals[32];
        int have = 0;
        /* A record continues on the next line (after a trailing comma) until it holds the id
         * and npe node ids. */
        while (1) {
            char *tok[32];
            bool trailing;
            int n = split(line, tok, 32, &trailing);
            if (have + n > 1 + npe)
                return hg_fail("%s:%lld: element record has %d node ids, %s needs %d", r->path,
                               (long long)lineno(r), have + n - 1, type, npe);
            for (int i = 0; i < n; i++)
                if (parse_i64(tok[i], &vals[have + i]) || vals[have + i] <= 0)
                    return hg_fail("%s:%lld: bad %s '%s' in element record", r->path,
                                   (long long)lineno(r), have + i ? "node id" : "element id", tok[i]);
            have += n;
            if (have == 1 + npe) break;
            /* Abaqus continues a record only after a line ending in a comma. */
            line = trailing ? peek_line(r) : NULL;
            if (!line || is_keyword(line))
                return hg_fail("%s:%lld: truncated element record: %d node ids, %s needs %d",
                               r->path, (long long)first, have - 1, type, npe);
            next_line(r);
        }
        if (push(&d->elem_ids, vals[0]) || push(&d->elem_lines, first)) return -1;
        for (int i = 1; i <= npe; i++)
            if (push(&d->conn, vals[i])) return -1;
        if (es && (push(&es->ids, vals[0]) || push(&es->lines, first))) return -1;
    }
    return 0;
}

static int read_set(reader *r, deck *d, const keyword *k, bool is_elset, int64_t kw_line) {
    const char *what = is_elset ? "ELSET" : "NSET";
    const char *name = param(k, what);
    if (!name || !*name) return hg_fail("%s:%lld: *%s without %s=", r->path, (long long)kw_line, what, what);
    bool generate = param(k, "GENERATE") != NULL;
    raw_set *s = get_set(d, name, is_elset);
    if (!s) return -1;
    /* *NSET, NSET=n, ELSET=e: the nodes of an element set. */
    const char *of_elset = is_elset ? NULL : param(k, "ELSET");
    if (of_elset && *of_elset) {
        int ref = add_ref(&s->refs, &s->n_refs, of_elset);
        if (ref < 0 || push(&s->ids, -(int64_t)(1 + ref)) || push(&s->lines, kw_line)) return -1;
    }
    char *line;
    while ((line = peek_line(r)) && !is_keyword(line)) {
        next_line(r);
        char *tok[64];
        bool trailing;
        int n = split(line, tok, 64, &trailing);
        if (n > 64) return hg_fail("%s:%lld: more than 64 entries on a set line", r->path, (long long)lineno(r));
        if (generate) {
            int64_t a, b, step = 1;
            if (n < 2 || n > 3 || parse_i64(tok[0], &a) || parse_i64(tok[1], &b) ||
                (n == 3 && parse_i64(tok[2], &step)) || step <= 0 || b < a || a <= 0)
                return hg_fail("%s:%lld: GENERATE needs 'first, last[, step]' with 0 < first <= "
                               "last and step > 0", r->path, (long long)lineno(r));
            int64_t count = (b - a) / step + 1;
            if (!members_fit(d, count, r->size))
                return hg_fail("%s:%lld: GENERATE %lld, %lld, %lld makes %lld set members: more than the "
                               "file's %lld bytes can define (sets hold at most that many in all)", r->path,
                               (long long)lineno(r), (long long)a, (long long)b, (long long)step,
                               (long long)count, (long long)r->size);
            for (int64_t id = a; id <= b; id += step)
                if (push(&s->ids, id) || push(&s->lines, lineno(r))) return -1;
            continue;
        }
        for (int i = 0; i < n; i++) {
            int64_t id;
            if (!tok[i][0])
                return hg_fail("%s:%lld: empty entry in *%s %s", r->path, (long long)lineno(r), what, name);
            if (parse_i64(tok[i], &id) == 0) {
                if (id <= 0) return hg_fail("%s:%lld: bad id %lld in *%s %s", r->path, (long long)lineno(r), (long long)id, what, name);
            } else {
                int ref = add_ref(&s->refs, &s->n_refs, tok[i]); /* a set name */
                if (ref < 0) return -1;
                id = -(int64_t)(1 + ref);
            }
            if (!members_fit(d, 1, r->size))
                return hg_fail("%s:%lld: more set members than the file's %lld bytes can define", r->path,
                               (long long)lineno(r), (long long)r->size);
            if (push(&s->ids, id) || push(&s->lines, lineno(r))) return -1;
        }
    }
    return 0;
}

/* Face label S1..S6 / SPOS / SNEG -> face id, 0 if not one. */
static int face_label(const char *t) {
    if (!strcasecmp(t, "SPOS")) return 1;
    if (!strcasecmp(t, "SNEG")) return 2;
    if ((t[0] == 'S' || t[0] == 's') && t[1] >= '1' && t[1] <= '6' && !t[2]) return t[1] - '0';
    return 0;
}

static int read_surface(reader *r, deck *d, const keyword *k, int64_t kw_line) {
    const char *type = param(k, "TYPE");
    const char *name = param(k, "NAME");
    if (type && *type && strcasecmp(type, "ELEMENT")) {
        /* Node-based and analytical surfaces are not part of the mesh: skip. */
        char *line;
        while ((line = peek_line(r)) && !is_keyword(line)) next_line(r);
        return 0;
    }
    if (!name || !*name) return hg_fail("%s:%lld: *SURFACE without NAME=", r->path, (long long)kw_line);
    raw_surface *g = realloc(d->surfs, (size_t)(d->n_surfs + 1) * sizeof *g);
    if (!g) return hg_fail("inp reader: out of memory");
    d->surfs = g;
    raw_surface *s = &g[d->n_surfs++];
    memset(s, 0, sizeof *s);
    s->line = kw_line;
    if (!(s->name = strdup(name))) return hg_fail("inp reader: out of memory");
    char *line;
    while ((line = peek_line(r)) && !is_keyword(line)) {
        next_line(r);
        char *tok[4];
        bool trailing;
        int n = split(line, tok, 4, &trailing);
        int face = n == 2 ? face_label(tok[1]) : 0;
        if (n != 2 || !face)
            return hg_fail("%s:%lld: surface line must be 'element or elset, S1..S6|SPOS|SNEG'",
                           r->path, (long long)lineno(r));
        int64_t id;
        if (parse_i64(tok[0], &id) != 0) {
            int ref = add_ref(&s->refs, &s->n_refs, tok[0]);
            if (ref < 0) return -1;
            id = -(int64_t)(1 + ref);
        } else if (id <= 0) {
            return hg_fail("%s:%lld: bad element id %lld", r->path, (long long)lineno(r), (long long)id);
        }
        if (push(&s->elem, id) || push(&s->face, face) || push(&s->lines, lineno(r))) return -1;
    }
    return 0;
}

/* ---- id lookup (sorted (id, index) pairs) ---- */

typedef struct id_index { int64_t id, index; } id_index;

static int cmp_id(const void *a, const void *b) {
    int64_t x = ((const id_index *)a)->id, y = ((const id_index *)b)->id;
    return (x > y) - (x < y);
}

static id_index *build_lookup(const int64_t *ids, int64_t n) {
    id_index *t = malloc((size_t)(n ? n : 1) * sizeof *t);
    if (!t) { hg_fail("inp reader: out of memory"); return NULL; }
    for (int64_t i = 0; i < n; i++) t[i] = (id_index){ids[i], i};
    qsort(t, (size_t)n, sizeof *t, cmp_id);
    return t;
}

static int64_t lookup(const id_index *t, int64_t n, int64_t id) {
    id_index key = {id, 0};
    const id_index *h = bsearch(&key, t, (size_t)n, sizeof *t, cmp_id);
    return h ? h->index : -1;
}

/* ---- assembling the mesh ---- */

static hg_mesh *assemble(const reader *r, deck *d) {
    const char *path = r->path;
    int64_t nn = d->node_ids.n, ne = d->elem_ids.n;
    if (nn == 0) { hg_fail("%s: no *NODE data", path); return NULL; }
    hg_mesh_elem_type type = d->family < 0 ? HG_MESH_POINTS : (hg_mesh_elem_type)d->family;
    int npe = hg_mesh_nodes_per_elem(type);
    id_index *nl = build_lookup(d->node_ids.v, nn);
    id_index *el = build_lookup(d->elem_ids.v, ne);
    hg_mesh *m = NULL;
    int8_t *faces = NULL;
    if (!nl || !el) goto fail;
    for (int64_t i = 1; i < nn; i++)
        if (nl[i].id == nl[i - 1].id) {
            int64_t a = nl[i].index, b = nl[i - 1].index;
            hg_fail("%s:%lld: duplicate node id %lld (first defined on line %lld)", path,
                    (long long)d->node_lines.v[a > b ? a : b], (long long)nl[i].id,
                    (long long)d->node_lines.v[a < b ? a : b]);
            goto fail;
        }
    for (int64_t i = 1; i < ne; i++)
        if (el[i].id == el[i - 1].id) {
            hg_fail("%s:%lld: duplicate element id %lld (first defined on line %lld)", path,
                    (long long)d->elem_lines.v[el[i].index > el[i - 1].index ? el[i].index : el[i - 1].index],
                    (long long)el[i].id,
                    (long long)d->elem_lines.v[el[i].index < el[i - 1].index ? el[i].index : el[i - 1].index]);
            goto fail;
        }
    m = hg_mesh_new(nn, type, ne);
    if (!m) goto fail;
    memcpy(m->nodes, d->xyz, (size_t)nn * 3 * sizeof(double));
    memcpy(m->elem_name, d->elem_name, sizeof m->elem_name);
    m->node_ids = malloc((size_t)nn * sizeof(int64_t));
    m->elem_ids = malloc((size_t)(ne ? ne : 1) * sizeof(int64_t));
    if (!m->node_ids || !m->elem_ids) { hg_fail("%s: out of memory", path); goto fail; }
    memcpy(m->node_ids, d->node_ids.v, (size_t)nn * sizeof(int64_t));
    if (ne) memcpy(m->elem_ids, d->elem_ids.v, (size_t)ne * sizeof(int64_t));
    for (int64_t e = 0; e < ne; e++)
        for (int k = 0; k < npe; k++) {
            int64_t id = d->conn.v[e * npe + k], v = lookup(nl, nn, id);
            if (v < 0) {
                hg_fail("%s:%lld: element %lld uses undefined node %lld", path,
                        (long long)d->elem_lines.v[e], (long long)d->elem_ids.v[e], (long long)id);
                goto fail;
            }
            m->elems[e * npe + k] = v;
        }
    /* Sets in file order; a name inside a set refers to a set already resolved. Sets of sets
     * multiply: the members resolved are bounded by the file's size as the raw ones were. */
    d->members = 0;
    for (int s = 0; s < d->n_sets; s++) {
        raw_set *rs = &d->sets[s];
        i64vec out = {0};
        for (int64_t i = 0; i < rs->ids.n; i++) {
            int64_t id = rs->ids.v[i];
            if (id < 0) {
                const char *ref = rs->refs[-id - 1];
                /* A set of the same kind; for an nset also an element set (its nodes), as
                 * *NSET, NSET=n, ELSET=e says. */
                const hg_mesh_set *src = rs->is_elset ? hg_mesh_find_elset(m, ref) : hg_mesh_find_nset(m, ref);
                const hg_mesh_set *src_el = rs->is_elset || src ? NULL : hg_mesh_find_elset(m, ref);
                if (src && !members_fit(d, src->n, r->size)) {
                    hg_fail("%s:%lld: *%s %s: with set '%s' the sets hold more members than the file's %lld "
                            "bytes can define", path, (long long)rs->lines.v[i], rs->is_elset ? "ELSET" : "NSET",
                            rs->name, ref, (long long)r->size);
                    free(out.v);
                    goto fail;
                }
                if (src) {
                    for (int64_t j = 0; j < src->n; j++)
                        if (push(&out, src->ids[j])) { free(out.v); goto fail; }
                } else if (src_el) {
                    int64_t cnt;
                    int64_t *nodes = hg_mesh_elset_nodes(m, src_el, &cnt);
                    if (!nodes) { free(out.v); goto fail; }
                    if (!members_fit(d, cnt, r->size)) {
                        hg_fail("%s:%lld: *NSET %s: with the nodes of '%s' the sets hold more members than the "
                                "file's %lld bytes can define", path, (long long)rs->lines.v[i], rs->name, ref,
                                (long long)r->size);
                        free(nodes);
                        free(out.v);
                        goto fail;
                    }
                    for (int64_t j = 0; j < cnt; j++)
                        if (push(&out, nodes[j])) { free(nodes); free(out.v); goto fail; }
                    free(nodes);
                } else {
                    hg_fail("%s:%lld: *%s %s refers to undefined set '%s'", path,
                            (long long)rs->lines.v[i], rs->is_elset ? "ELSET" : "NSET", rs->name, ref);
                    free(out.v);
                    goto fail;
                }
                continue;
            }
            int64_t v = rs->is_elset ? lookup(el, ne, id) : lookup(nl, nn, id);
            d->members++; /* counted when read */
            if (v < 0) {
                hg_fail("%s:%lld: *%s %s lists undefined %s %lld", path, (long long)rs->lines.v[i],
                        rs->is_elset ? "ELSET" : "NSET", rs->name, rs->is_elset ? "element" : "node",
                        (long long)id);
                free(out.v);
                goto fail;
            }
            if (push(&out, v)) { free(out.v); goto fail; }
        }
        int rc = rs->is_elset ? hg_mesh_add_elset(m, rs->name, out.v, out.n)
                              : hg_mesh_add_nset(m, rs->name, out.v, out.n);
        free(out.v);
        if (rc) goto fail;
    }
    for (int s = 0; s < d->n_surfs; s++) {
        raw_surface *rs = &d->surfs[s];
        i64vec e_out = {0}, f_out = {0};
        int nf = type == HG_MESH_HEX8 ? 6 : type == HG_MESH_TET4 ? 4 : 2;
        for (int64_t i = 0; i < rs->elem.n; i++) {
            int face = (int)rs->face.v[i];
            if (face > nf) {
                hg_fail("%s:%lld: face S%d does not exist on %s elements", path,
                        (long long)rs->lines.v[i], face, hg_mesh_elem_type_name(type));
                goto surf_fail;
            }
            int64_t id = rs->elem.v[i];
            if (id < 0) {
                const hg_mesh_set *src = hg_mesh_find_elset(m, rs->refs[-id - 1]);
                if (!src) {
                    hg_fail("%s:%lld: *SURFACE %s refers to undefined element set '%s'", path,
                            (long long)rs->lines.v[i], rs->name, rs->refs[-id - 1]);
                    goto surf_fail;
                }
                if (!members_fit(d, src->n, r->size)) {
                    hg_fail("%s:%lld: *SURFACE %s: with set '%s' the sets and surfaces hold more members than "
                            "the file's %lld bytes can define", path, (long long)rs->lines.v[i], rs->name,
                            rs->refs[-id - 1], (long long)r->size);
                    goto surf_fail;
                }
                for (int64_t j = 0; j < src->n; j++)
                    if (push(&e_out, src->ids[j]) || push(&f_out, face)) goto surf_fail;
            } else {
                int64_t v = lookup(el, ne, id);
                if (v < 0) {
                    hg_fail("%s:%lld: *SURFACE %s lists undefined element %lld", path,
                            (long long)rs->lines.v[i], rs->name, (long long)id);
                    goto surf_fail;
                }
                if (push(&e_out, v) || push(&f_out, face)) goto surf_fail;
            }
        }
        faces = malloc((size_t)(e_out.n ? e_out.n : 1));
        if (!faces) { hg_fail("%s: out of memory", path); goto surf_fail; }
        for (int64_t i = 0; i < e_out.n; i++) faces[i] = (int8_t)f_out.v[i];
        if (hg_mesh_add_surface(m, rs->name, e_out.v, faces, e_out.n)) goto surf_fail;
        free(faces);
        faces = NULL;
        free(e_out.v);
        free(f_out.v);
        continue;
    surf_fail:
        free(e_out.v);
        free(f_out.v);
        goto fail;
    }
    free(nl);
    free(el);
    return m;
fail:
    free(nl);
    free(el);
    free(faces);
    hg_mesh_free(m);
    return NULL;
}

hg_mesh *hg_mesh_read_inp(const char *path) {
    reader r;
    deck d;
    memset(&d, 0, sizeof d);
    d.family = -1;
    hg_mesh *m = NULL;
    if (read_lines(&r, path)) goto done;
    char *line;
    while ((line = next_line(&r))) {
        int64_t kw_line = lineno(&r);
        if (!is_keyword(line)) {
            hg_fail("%s:%lld: data line outside any keyword block: '%.40s'", path, (long long)kw_line, line);
            goto done;
        }
        keyword k;
        parse_keyword(line, &k);
        int rc = 0;
        if (!strcmp(k.name, "NODE")) rc = read_nodes(&r, &d, &k);
        else if (!strcmp(k.name, "ELEMENT")) rc = read_elements(&r, &d, &k, kw_line);
        else if (!strcmp(k.name, "ELSET")) rc = read_set(&r, &d, &k, true, kw_line);
        else if (!strcmp(k.name, "NSET")) rc = read_set(&r, &d, &k, false, kw_line);
        else if (!strcmp(k.name, "SURFACE")) rc = read_surface(&r, &d, &k, kw_line);
        else if (!strcmp(k.name, "INCLUDE")) /* skipping it would silently lose its nodes */
            rc = hg_fail("%s:%lld: *INCLUDE is not supported: merge the included file into the deck",
                         path, (long long)kw_line);
        else /* *HEADING, *MATERIAL, *STEP, ...: skip the data lines */
            while ((line = peek_line(&r)) && !is_keyword(line)) next_line(&r);
        if (rc) goto done;
    }
    m = assemble(&r, &d);
done:
    free_lines(&r);
    free_deck(&d);
    return m;
}

/* ---- writer ---- */

static const char *default_elem_name(hg_mesh_elem_type t) {
    switch (t) {
    case HG_MESH_HEX8: return "C3D8I";
    case HG_MESH_TET4: return "C3D4";
    case HG_MESH_QUAD4: return "S4";
    case HG_MESH_TRI3: return "S3";
    default: return NULL;
    }
}

/* Up to 16 entries per data line (CalculiX's limit). */
static void write_ids(FILE *f, const int64_t *idx, int64_t n, const int64_t *file_ids) {
    for (int64_t i = 0; i < n; i++) {
        int64_t id = file_ids ? file_ids[idx[i]] : idx[i] + 1;
        fprintf(f, "%lld%s", (long long)id, (i % 16 == 15 || i == n - 1) ? "\n" : ", ");
    }
}

int hg_mesh_write_inp_stream(FILE *f, const hg_mesh *m, const char *path, const hg_mesh_inp_opts *opts) {
    if (!f || !m || !path) return hg_fail("mesh_write_inp_stream: NULL file, mesh or path");
    const char *ename = opts && opts->elem_name ? opts->elem_name
                        : m->elem_name[0] ? m->elem_name : default_elem_name(m->type);
    if (m->type == HG_MESH_POINTS || !ename) return hg_fail("%s: cannot write a point cloud as .inp", path);
    if (elem_family(ename) != (int)m->type)
        return hg_fail("%s: element type %s does not fit a %s mesh", path, ename, hg_mesh_elem_type_name(m->type));
    int npe = hg_mesh_nodes_per_elem(m->type);
    for (int64_t i = 0; i < 3 * m->n_nodes; i++)
        if (!isfinite(m->nodes[i]))
            return hg_fail("%s: node %lld has a non-finite coordinate, not written", path, (long long)(i / 3));
    for (int64_t i = 0; i < m->n_elems * npe; i++)
        if (m->elems[i] < 0 || m->elems[i] >= m->n_nodes)
            return hg_fail("%s: element %lld uses node %lld of %lld, not written", path,
                           (long long)(i / npe), (long long)m->elems[i], (long long)m->n_nodes);
    fprintf(f, "*HEADING\n%s\n", opts && opts->heading ? opts->heading : "hexgrad mesh");
    fprintf(f, "*NODE\n");
    for (int64_t i = 0; i < m->n_nodes; i++)
        fprintf(f, "%lld, %.17g, %.17g, %.17g\n", (long long)(m->node_ids ? m->node_ids[i] : i + 1),
                m->nodes[3 * i], m->nodes[3 * i + 1], m->nodes[3 * i + 2]);
    bool has_eall = hg_mesh_find_elset(m, "EALL") != NULL;
    fprintf(f, "*ELEMENT, TYPE=%s%s\n", ename, has_eall ? "" : ", ELSET=EALL");
    for (int64_t e = 0; e < m->n_elems; e++) {
        fprintf(f, "%lld", (long long)(m->elem_ids ? m->elem_ids[e] : e + 1));
        for (int k = 0; k < npe; k++) {
            int64_t v = m->elems[e * npe + k];
            fprintf(f, ", %lld", (long long)(m->node_ids ? m->node_ids[v] : v + 1));
        }
        fprintf(f, "\n");
    }
    if (!(opts && opts->no_sets)) {
        for (int s = 0; s < m->n_elsets; s++) {
            fprintf(f, "*ELSET, ELSET=%s\n", m->elsets[s].name);
            write_ids(f, m->elsets[s].ids, m->elsets[s].n, m->elem_ids);
        }
        for (int s = 0; s < m->n_nsets; s++) {
            fprintf(f, "*NSET, NSET=%s\n", m->nsets[s].name);
            write_ids(f, m->nsets[s].ids, m->nsets[s].n, m->node_ids);
        }
        bool shell = m->type == HG_MESH_QUAD4 || m->type == HG_MESH_TRI3;
        for (int s = 0; s < m->n_surfaces; s++) {
            const hg_mesh_surface *sf = &m->surfaces[s];
            fprintf(f, "*SURFACE, TYPE=ELEMENT, NAME=%s\n", sf->name);
            for (int64_t i = 0; i < sf->n; i++) {
                long long id = (long long)(m->elem_ids ? m->elem_ids[sf->elem[i]] : sf->elem[i] + 1);
                if (shell) fprintf(f, "%lld, %s\n", id, sf->face[i] == 2 ? "SNEG" : "SPOS");
                else fprintf(f, "%lld, S%d\n", id, sf->face[i]);
            }
        }
    }
    return 0;
}

int hg_mesh_write_inp(const hg_mesh *m, const char *path, const hg_mesh_inp_opts *opts) {
    if (!m || !path) return hg_fail("mesh_write_inp: NULL mesh or path");
    hg_afile out;
    if (!hg_afile_open(&out, path, "w")) return -1;
    if (hg_mesh_write_inp_stream(out.f, m, path, opts)) {
        hg_afile_abort(&out);
        return -1;
    }
    return hg_afile_commit(&out);
}
