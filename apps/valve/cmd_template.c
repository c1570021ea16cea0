/* valve template: write the closed and/or open valve template meshes. */
#include <stdio.h>
#include <string.h>
#include "apps/valve/cli.h"
#include "apps/valve/template.h"
#include "apps/valve/util.h"
#include "mesh/io.h"
#include "tensor/error.h"

static const char *NAME = "template";

static void help(FILE *f, const valve_template_params *p) {
    fprintf(f,
            "usage: valve template --out DIR [--state open|closed|both] [--opening X]\n"
            "                      [--param NAME=VALUE ...] [--format inp,vtu,vtk]\n\n"
            "Writes the procedural aortic-valve template (aortic wall with three sinuses, three\n"
            "leaflets; linear hexahedra, mm) as DIR/template_closed.* and DIR/template_open.*;\n"
            "both states share topology and node numbering (docs/template.md).\n\n"
            "  --out DIR          output directory (created if missing)\n"
            "  --state S          closed, open or both (default both)\n"
            "  --opening X        instead: one mesh at opening X in [0,1] (0 = closed, 1 = open),\n"
            "                     written as DIR/template_opening_X.*\n"
            "  --param NAME=VALUE change a template parameter (repeatable; list below)\n"
            "  --format LIST      comma-separated: inp (Abaqus/CalculiX), vtu, vtk (default inp,vtu)\n"
            "  --help             this text\n\n"
            "parameters (defaults):\n");
    valve_template_print_params(f, p);
}

typedef struct { bool inp, vtu, vtk; } formats;

static int parse_formats(const char *s, formats *f) {
    *f = (formats){0};
    char buf[256];
    if (strlen(s) >= sizeof buf) return -1;
    strcpy(buf, s);
    int n = 0;
    for (char *save = NULL, *tok = strtok_r(buf, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        if (!strcmp(tok, "inp")) f->inp = true;
        else if (!strcmp(tok, "vtu")) f->vtu = true;
        else if (!strcmp(tok, "vtk")) f->vtk = true;
        else return -1;
        n++;
    }
    return n > 0 ? 0 : -1;
}

/* Build at `opening` and write DIR/<stem>.<ext> for each format. */
static int write_state(const valve_template_params *p, double opening, const char *dir,
                       const char *stem, const formats *f) {
    hg_mesh *m = valve_template_build(p, opening);
    if (!m) return cli_fail(NAME, "%s", hg_error());
    int rc = CLI_OK;
    const char *exts[3] = {"inp", "vtu", "vtk"};
    bool want[3] = {f->inp, f->vtu, f->vtk};
    char heading[96];
    snprintf(heading, sizeof heading, "hexgrad aortic valve template, opening %g", opening);
    hg_mesh_inp_opts io = {.heading = heading};
    hg_mesh_vtk_opts vo = {.binary = true, .elset_labels = true};
    for (int k = 0; k < 3 && rc == CLI_OK; k++) {
        if (!want[k]) continue;
        char path[4096];
        if (snprintf(path, sizeof path, "%s/%s.%s", dir, stem, exts[k]) >= (int)sizeof path) {
            rc = cli_fail(NAME, "%s/%s.%s: path too long", dir, stem, exts[k]);
            break;
        }
        int w = k == 0 ? hg_mesh_write_inp(m, path, &io) : k == 1 ? hg_mesh_write_vtu(m, path, &vo)
                                                              : hg_mesh_write_vtk(m, path, &vo);
        if (w) rc = cli_fail(NAME, "%s: %s", path, hg_error());
        else printf("wrote %s (%lld nodes, %lld hexes)\n", path, (long long)m->n_nodes, (long long)m->n_elems);
    }
    hg_mesh_free(m);
    return rc;
}

int cmd_template(int argc, char **argv) {
    valve_template_params p;
    valve_template_defaults(&p);
    const char *out = NULL, *state = NULL;
    double opening = -1;
    formats fmt = {.inp = true, .vtu = true};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v;
        if (cli_is_help(a)) { help(stdout, &p); return CLI_OK; }
        else if (!strcmp(a, "--out")) {
            if (!(out = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
        } else if (!strcmp(a, "--state")) {
            if (!(state = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (strcmp(state, "open") && strcmp(state, "closed") && strcmp(state, "both"))
                return cli_usage(NAME, "--state must be open, closed or both (got '%s')", state);
        } else if (!strcmp(a, "--opening")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &opening) || opening < 0 || opening > 1)
                return cli_usage(NAME, "--opening must be a number in [0, 1] (got '%s')", v);
        } else if (!strcmp(a, "--param")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (valve_template_set(&p, v)) return cli_usage(NAME, "--param: %s", hg_error());
        } else if (!strcmp(a, "--format")) {
            if (!(v = cli_value(NAME, argc, argv, &i))) return CLI_USAGE;
            if (parse_formats(v, &fmt))
                return cli_usage(NAME, "--format: '%s' is not a comma-separated list of inp, vtu, vtk", v);
        } else {
            return cli_usage(NAME, "unknown option '%s'", a);
        }
    }
    if (!out) return cli_usage(NAME, "--out DIR is required");
    if (state && opening >= 0) return cli_usage(NAME, "--state and --opening exclude each other");
    if (valve_template_check(&p)) return cli_usage(NAME, "--param: %s", hg_error());
    valve_outputs outs; /* every file of the command, renamed into place together (util.h) */
    if (valve_outputs_begin(&outs, out)) return cli_fail(NAME, "%s", hg_error());
    int rc = CLI_OK;
    if (opening >= 0) {
        char stem[64];
        snprintf(stem, sizeof stem, "template_opening_%.3g", opening);
        rc = write_state(&p, opening, out, stem, &fmt);
    } else {
        if (!state) state = "both";
        if (strcmp(state, "open")) rc = write_state(&p, 0.0, out, "template_closed", &fmt);
        if (rc == CLI_OK && strcmp(state, "closed")) rc = write_state(&p, 1.0, out, "template_open", &fmt);
    }
    if (valve_outputs_end(&outs, rc == CLI_OK) && rc == CLI_OK) rc = cli_fail(NAME, "%s", hg_error());
    return rc;
}
