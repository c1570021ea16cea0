/* valve quality: element quality of a mesh per component (VTK's scaled Jacobian and skew). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "apps/valve/cli.h"
#include "apps/valve/util.h"
#include "tensor/atomic_file.h"
#include "mesh/io.h"
#include "mesh/quality.h"
#include "tensor/error.h"

static const char *NAME = "quality";

static void help(FILE *f) {
    fprintf(f,
            "usage: valve quality MESH [--json] [--csv FILE]\n\n"
            "Element quality of MESH (.inp, .vtu or .vtk; hexahedra, or tetrahedra for the scaled\n"
            "Jacobian only), as VTK's vtkMeshQuality: per component (every element set, plus\n"
            "'all'): count, mean / std / min / max of the scaled Jacobian (1 = cube, < 0 inverted)\n"
            "and of the skew (0 = cube), and the number of inverted elements.\n\n"
            "  --json       print the summary as JSON instead of a table\n"
            "  --csv FILE   also write one row per element, in file order:\n"
            "               element,component,scaled_jacobian,skew (element = file id,\n"
            "               component = first element set holding it)\n"
            "  --help       this text\n");
}

/* Element sets that are components: not the ones holding every element (e.g. EALL). */
static bool is_component(const hg_mesh *m, int s) { return m->elsets[s].n < m->n_elems || m->n_elsets == 1; }

static void json_str(FILE *f, const char *s) {
    fputc('"', f);
    for (; *s; s++) {
        if (*s == '"' || *s == '\\') fprintf(f, "\\%c", *s);
        else if ((unsigned char)*s < 0x20) fprintf(f, "\\u%04x", *s);
        else fputc(*s, f);
    }
    fputc('"', f);
}

static void json_num(FILE *f, double v) {
    if (isfinite(v)) fprintf(f, "%.6g", v);
    else fprintf(f, "null");
}

static int write_csv(const char *path, const hg_mesh *m, const double *sj, const double *skew) {
    /* component of each element: the first component set holding it */
    int *comp = malloc((size_t)(m->n_elems ? m->n_elems : 1) * sizeof *comp);
    if (!comp) return cli_fail(NAME, "%s: out of memory", path);
    for (int64_t e = 0; e < m->n_elems; e++) comp[e] = -1;
    for (int s = m->n_elsets - 1; s >= 0; s--) {
        if (!is_component(m, s)) continue;
        for (int64_t k = 0; k < m->elsets[s].n; k++) {
            int64_t e = m->elsets[s].ids[k];
            if (e >= 0 && e < m->n_elems) comp[e] = s;
        }
    }
    hg_afile out;
    FILE *f = hg_afile_open(&out, path, "w");
    if (!f) {
        free(comp);
        return cli_fail(NAME, "%s", hg_error());
    }
    fprintf(f, "element,component,scaled_jacobian,skew\n");
    for (int64_t e = 0; e < m->n_elems; e++) {
        long long id = m->elem_ids ? (long long)m->elem_ids[e] : (long long)e + 1;
        fprintf(f, "%lld,", id);
        valve_csv_field(f, comp[e] >= 0 ? m->elsets[comp[e]].name : "");
        fprintf(f, ",%.9g,", sj[e]);
        if (skew) fprintf(f, "%.9g\n", skew[e]);
        else fprintf(f, "\n");
    }
    free(comp);
    return hg_afile_commit(&out) ? cli_fail(NAME, "%s", hg_error()) : CLI_OK;
}

int cmd_quality(int argc, char **argv) {
    const char *path = NULL, *csv = NULL;
    bool json = false;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (cli_is_help(a)) { help(stdout); return CLI_OK; }
        else if (!strcmp(a, "--json")) json = true;
        else if (!strcmp(a, "--csv")) {
            if (!(csv = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
        } else if (a[0] == '-' && a[1] != '\0') {
            return cli_usage(NAME, "unknown option '%s'", a);
        } else if (path) {
            return cli_usage(NAME, "one MESH expected, got '%s' and '%s'", path, a);
        } else {
            path = a;
        }
    }
    if (!path) return cli_usage(NAME, "MESH file missing");
    hg_mesh *m = hg_mesh_read(path);
    if (!m) {   /* the readers' messages start with the file name already */
        if (strstr(hg_error(), path)) return cli_fail(NAME, "%s", hg_error());
        return cli_fail(NAME, "%s: %s", path, hg_error());
    }
    if (m->type != HG_MESH_HEX8 && m->type != HG_MESH_TET4) {
        int rc = cli_fail(NAME, "%s: quality needs hexahedra or tetrahedra, the mesh has %s elements",
                          path, hg_mesh_elem_type_name(m->type));
        hg_mesh_free(m);
        return rc;
    }
    bool hex = m->type == HG_MESH_HEX8;
    int64_t ne = m->n_elems;
    double *sj = malloc((size_t)(ne ? ne : 1) * sizeof *sj);
    double *skew = hex ? malloc((size_t)(ne ? ne : 1) * sizeof *skew) : NULL;
    int rc = CLI_OK;
    if (!sj || (hex && !skew)) { rc = cli_fail(NAME, "%s: out of memory", path); goto done; }
    if (hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj) || (hex && hg_mesh_quality(m, HG_MESH_Q_SKEW, skew))) {
        rc = cli_fail(NAME, "%s: %s", path, hg_error());
        goto done;
    }
    /* rows: all, then every component set */
    if (json) {
        printf("{\"mesh\": ");
        json_str(stdout, path);
        printf(", \"type\": \"%s\", \"nodes\": %lld, \"elements\": %lld, \"components\": [",
               hg_mesh_elem_type_name(m->type), (long long)m->n_nodes, (long long)ne);
    } else {
        printf("%s: %lld nodes, %lld %s elements\n", path, (long long)m->n_nodes, (long long)ne,
               hg_mesh_elem_type_name(m->type));
        printf("%-16s %8s %9s %9s %9s %9s %9s %9s %8s\n", "component", "count", "sj_mean", "sj_std",
               "sj_min", "skew_mean", "skew_std", "skew_max", "inverted");
    }
    int first = 1;
    for (int s = -1; s < m->n_elsets; s++) {
        if (s >= 0 && !is_component(m, s)) continue;
        const int64_t *ids = s < 0 ? NULL : m->elsets[s].ids;
        int64_t n = s < 0 ? ne : m->elsets[s].n;
        const char *name = s < 0 ? "all" : m->elsets[s].name;
        for (int64_t k = 0; ids && k < n; k++)
            if (ids[k] < 0 || ids[k] >= ne) {
                rc = cli_fail(NAME, "%s: element set %s refers to element %lld of %lld", path, name,
                              (long long)ids[k], (long long)ne);
                goto done;
            }
        hg_mesh_stats a = hg_mesh_stats_of(sj, ids, n);
        hg_mesh_stats b = hex ? hg_mesh_stats_of(skew, ids, n) : (hg_mesh_stats){.mean = NAN, .std = NAN, .min = NAN, .max = NAN};
        if (json) {
            printf("%s{\"name\": ", first ? "" : ", ");
            json_str(stdout, name);
            printf(", \"count\": %lld, \"scaled_jacobian\": {\"mean\": ", (long long)a.count);
            json_num(stdout, a.mean); printf(", \"std\": "); json_num(stdout, a.std);
            printf(", \"min\": "); json_num(stdout, a.min); printf(", \"max\": "); json_num(stdout, a.max);
            printf("}, \"skew\": {\"mean\": ");
            json_num(stdout, b.mean); printf(", \"std\": "); json_num(stdout, b.std);
            printf(", \"min\": "); json_num(stdout, b.min); printf(", \"max\": "); json_num(stdout, b.max);
            printf("}, \"inverted\": %lld}", (long long)a.n_negative);
        } else {
            printf("%-16s %8lld %9.4f %9.4f %9.4f %9.4f %9.4f %9.4f %8lld\n", name, (long long)a.count,
                   a.mean, a.std, a.min, b.mean, b.std, b.max, (long long)a.n_negative);
        }
        first = 0;
    }
    if (json) printf("]}\n");
    if (csv) rc = write_csv(csv, m, sj, skew);
done:
    free(sj);
    free(skew);
    hg_mesh_free(m);
    return rc;
}
