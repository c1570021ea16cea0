/* valve untangle: the FE-ready step of valve predict on meshes already written (e.g. by
 * valve predict --raw): every element's scaled Jacobian brought to --min-quality. */
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/template.h"
#include "mesh/io.h"
#include "tensor/atomic_file.h"
#include <libgen.h>

static const char *usage =
    "usage: valve untangle --out DIR [--min-quality Q] MESH.inp|.vtu...\n"
    "\n"
    "For each mesh with the built-in template's topology (a valve predict --raw output)\n"
    "writes DIR/NAME.inp and DIR/NAME.vtu (per-element scaled_jacobian, skew, component)\n"
    "with the nodes near every element whose scaled Jacobian is below Q moved until each\n"
    "reaches Q, as valve predict does by default (validity energy of Garanzha et al. 2021\n"
    "relative to the template, base surfaces sliding on the input's surface), and prints the\n"
    "input's and the written worst scaled Jacobian, inverted elements before and after, the\n"
    "mean and max node shift (mm) and the time. If some element cannot be made valid, the\n"
    "best mesh is still written, the elements left are named, and the exit status is 1.\n"
    "  --min-quality Q   in (0, 1) (default 0.2)\n";

int cmd_untangle(int argc, char **argv) {
    const char *cmd = "untangle", *out = NULL;
    double min_quality = VALVE_MIN_QUALITY_DEFAULT;
    int n_meshes = 0;
    for (int i = 1; i < argc; i++) {
        if (cli_is_help(argv[i])) { fputs(usage, stdout); return CLI_OK; }
        if (!strcmp(argv[i], "--out")) { if (!(out = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--min-quality")) {
            const char *v = cli_value(cmd, argc, argv, &i);
            if (!v) return CLI_USAGE;
            if (!valve_parse_min_quality(v, &min_quality))
                return cli_usage(cmd, "--min-quality takes a number in (0, 1), not '%s'", v);
        } else if (argv[i][0] == '-') return cli_usage(cmd, "unknown option %s", argv[i]);
        else n_meshes++;
    }
    if (!out) return cli_usage(cmd, "--out DIR is required");
    if (!n_meshes) return cli_usage(cmd, "no mesh given");
    valve_template_params p;
    valve_template_defaults(&p);
    hg_mesh *tpl = valve_template_build(&p, 0.0);
    if (!tpl) return cli_fail(cmd, "template: %s", hg_error());
    int status = CLI_OK, left = 0;
    bool made_dir = false;
    for (int i = 1; i < argc && status == CLI_OK; i++) {
        if (!strcmp(argv[i], "--out") || !strcmp(argv[i], "--min-quality")) { i++; continue; }
        hg_mesh *m = hg_mesh_read(argv[i]);
        if (!m) { status = cli_fail(cmd, "%s", hg_error()); break; }
        if (valve_check_topology(m, tpl, argv[i])) { status = cli_fail(cmd, "%s", hg_error()); hg_mesh_free(m); break; }
        int rc = valve_make_fe_ready(m, tpl, cmd, argv[i], min_quality, false);
        char buf[4096], base[4300];
        snprintf(buf, sizeof buf, "%s", argv[i]);
        char *name = basename(buf), *dot = strrchr(name, '.');
        if (dot && dot != name) *dot = 0;
        snprintf(base, sizeof base, "%s/%s", out, name);
        if (rc >= 0 && !made_dir && hg_mkdirs(out)) {
            status = cli_fail(cmd, "%s: cannot create: %s", out, strerror(errno));
        } else if (rc < 0 || (made_dir = true, valve_write_prediction(m, NULL, base, false))) {
            status = cli_fail(cmd, "%s", hg_error());
        } else {
            printf("%s -> %s.inp, %s.vtu\n", argv[i], base, base);
            left |= rc == 1;
        }
        hg_mesh_free(m);
    }
    hg_mesh_free(tpl);
    return status == CLI_OK && left ? CLI_FAIL : status;
}
