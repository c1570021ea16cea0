/* valve predict: image(s) + checkpoint -> volumetric meshes (.inp for FEA, .vtu with element
 * quality) and a PNG preview per image. */
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/image_frame.h"
#include "apps/valve/preview.h"
#include "apps/valve/run.h"
#include "apps/valve/util.h"
#include "mesh/io.h"
#include "mesh/quality.h"
#include "mesh/topology.h"
#include <libgen.h>

static const char *usage =
    "usage: valve predict --checkpoint CKPT --out DIR [--no-preview] [--raw] [--min-quality Q]\n"
    "                     IMAGE.nii[.gz]...\n"
    "\n"
    "For each image (cfg.image_size^3 voxels, e.g. from valve phantoms or valve prep) writes\n"
    "  DIR/NAME.inp   the hexahedral mesh: element sets wall, leaflet1..3, node sets, surfaces\n"
    "  DIR/NAME.vtu   the same with per-element scaled_jacobian, skew and component\n"
    "  DIR/NAME.png   three orthogonal slices with the mesh's cross-sections (one colour per\n"
    "                 component: wall yellow, leaflets red, green, blue)\n"
    "and prints the time the model took per image.\n"
    "\n"
    "The written mesh is FE-ready: the network's mesh with the nodes near any element whose\n"
    "scaled Jacobian is below Q moved (validity energy of Garanzha et al. 2021, base surfaces\n"
    "sliding on the network's surface) until every element reaches Q; per mesh it prints the\n"
    "raw and written worst scaled Jacobian, inverted elements before and after, the mean and\n"
    "max node shift (mm) and the time. If some element cannot be made valid the best mesh is\n"
    "still written, the elements left are named, and the exit status is 1.\n"
    "  --min-quality Q   the scaled Jacobian every element must reach, in (0, 1) (default 0.2)\n"
    "  --raw             write the network's mesh untouched\n"
    "\n"
    "Each image is first compared with the checkpoint's voxel frame (size, spacing,\n"
    "orientation; through IMAGE's .transform.json from valve prep if there is one) and used\n"
    "as is, resampled into it, or refused (e.g. intensities outside [0, 1]: raw HU); the\n"
    "decision is printed. Meshes are in the image's world (scanner mm for a prepped scan).\n";

/* Write mesh + quality files for one prediction; name: output path without extension. */
int valve_write_prediction(const hg_mesh *m, const hg_volume *image, const char *name, bool preview) {
    char path[4300];
    snprintf(path, sizeof path, "%s.inp", name);
    hg_mesh_inp_opts io = {.heading = "valve prediction (hexgrad)"}; /* the template's type (C3D8I) */
    if (hg_mesh_write_inp(m, path, &io)) return -1;
    double *sj = malloc(sizeof(double) * (size_t)m->n_elems), *sk = malloc(sizeof(double) * (size_t)m->n_elems);
    int rc = -1;
    if (!sj || !sk) { hg_fail("out of memory"); goto done; }
    if (hg_mesh_quality(m, HG_MESH_Q_SCALED_JACOBIAN, sj) || hg_mesh_quality(m, HG_MESH_Q_SKEW, sk)) goto done;
    hg_mesh_array cells[2] = {{"scaled_jacobian", 1, sj}, {"skew", 1, sk}};
    hg_mesh_vtk_opts vo = {.binary = true, .n_cell = 2, .cell = cells, .elset_labels = true};
    snprintf(path, sizeof path, "%s.vtu", name);
    if (hg_mesh_write_vtu(m, path, &vo)) goto done;
    snprintf(path, sizeof path, "%s.png", name);
    if (preview && valve_write_preview(path, image, m, 4)) goto done;
    rc = 0;
done:
    free(sj);
    free(sk);
    return rc;
}

/* The output name of an image: its file name without .nii[.gz], or, for the data sets'
 * DIR/<case>/image.nii.gz, the case folder's name. */
static void stem(const char *path, char *out, size_t n) {
    char buf[4096], dir[4096];
    snprintf(buf, sizeof buf, "%s", path);
    snprintf(dir, sizeof dir, "%s", path);
    char *b = basename(buf);
    char *dot = strstr(b, ".nii");
    if (dot) *dot = 0;
    if (!strcmp(b, "image")) {
        char *d = basename(dirname(dir));
        if (strcmp(d, ".") && strcmp(d, "/")) b = d;
    }
    snprintf(out, n, "%s", b);
}

int cmd_predict(int argc, char **argv) {
    const char *cmd = "predict", *ckpt = NULL, *out = NULL;
    bool preview = true, raw = false;
    double min_quality = VALVE_MIN_QUALITY_DEFAULT;
    int first_image = 0, untangle_failed = 0;
    for (int i = 1; i < argc; i++) {
        if (cli_is_help(argv[i])) { fputs(usage, stdout); return CLI_OK; }
        if (!strcmp(argv[i], "--checkpoint")) { if (!(ckpt = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--out")) { if (!(out = cli_value(cmd, argc, argv, &i))) return CLI_USAGE; }
        else if (!strcmp(argv[i], "--no-preview")) preview = false;
        else if (!strcmp(argv[i], "--raw")) raw = true;
        else if (!strcmp(argv[i], "--min-quality")) {
            const char *v = cli_value(cmd, argc, argv, &i);
            if (!v) return CLI_USAGE;
            if (!valve_parse_min_quality(v, &min_quality))
                return cli_usage(cmd, "--min-quality takes a number in (0, 1), not '%s'", v);
        }
        else if (argv[i][0] == '-') return cli_usage(cmd, "unknown option %s", argv[i]);
        else if (!first_image) first_image = i;
    }
    if (!ckpt) return cli_usage(cmd, "--checkpoint CKPT is required");
    if (!out) return cli_usage(cmd, "--out DIR is required");
    if (!first_image) return cli_usage(cmd, "no image given");
    valve_run run;
    if (valve_run_load(&run, ckpt)) return cli_fail(cmd, "%s", hg_error());
    /* all the images' files are one set: written, then renamed into place together (util.h) */
    valve_outputs outs;
    hg_ctx *c = hg_ctx_new(0, 0);
    int status = c ? CLI_OK : cli_fail(cmd, "%s", hg_error());
    if (status == CLI_OK && valve_outputs_begin(&outs, out)) {
        status = cli_fail(cmd, "%s", hg_error());
        hg_ctx_free(c);
        valve_run_free(&run);
        return status;
    }
    for (int i = first_image; i < argc && status == CLI_OK; i++) {
        if (argv[i][0] == '-') { if (strcmp(argv[i], "--no-preview") && strcmp(argv[i], "--raw")) i++; continue; }
        char decision[9000];
        hg_volume *img = valve_image_for_model(&run, argv[i], decision, sizeof decision);
        if (img) printf("%s\n", decision);
        double secs = 0;
        hg_mesh *m = img ? valve_run_predict(&run, c, img, argv[i], &secs) : NULL;
        char name[4096], base[4300];
        stem(argv[i], name, sizeof name);
        snprintf(base, sizeof base, "%s/%s", out, name);
        int fe = m ? valve_make_fe_ready(m, run.tpl.closed, cmd, argv[i], min_quality, raw) : -1;
        if (fe < 0 || valve_write_prediction(m, img, base, preview)) status = cli_fail(cmd, "%s", hg_error());
        else printf("%s: %.3f s -> %s.inp, %s.vtu%s\n", argv[i], secs, base, base, preview ? ", .png" : "");
        untangle_failed |= fe == 1;
        hg_mesh_free(m);
        hg_volume_free(img);
    }
    /* a mesh left with bad elements is still written (the best one found), then exit 1 */
    if (c && valve_outputs_end(&outs, status == CLI_OK)) status = cli_fail(cmd, "%s", hg_error());
    if (status == CLI_OK && untangle_failed) status = CLI_FAIL;
    hg_ctx_free(c);
    valve_run_free(&run);
    return status;
}
