/* valve phantoms: a synthetic data set of CT phantoms with exact ground truth. */
#include "tensor/atomic_file.h"
#include <cjson/cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <sys/stat.h>
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include "cli.h"
#include "phantom.h"
#include "tensor/error.h"

static void phantoms_help(FILE *f) {
    fprintf(f,
            "usage: valve phantoms --out DIR [--n N] [--seed S] [--split TRAIN,VAL,TEST] [--size V]\n"
            "                      [--supersample K] [--label-cell MM] [--noise HU] [--deform MM]\n"
            "Writes N synthetic CT phantoms with exact ground truth (docs/phantoms.md):\n"
            "  DIR/case_NNNN/{image.nii.gz, gt_mesh.inp, gt_wall.vtk, gt_leaflet1..3.vtk,\n"
            "                 landmarks.json, case.json}  and  DIR/manifest.json\n"
            "  --n N          number of cases (default 88)\n"
            "  --seed S       master seed (default 1); case i uses a seed derived from (S, i), so a\n"
            "                 case is the same whatever N and however many threads\n"
            "  --split a,b,c  train, validation, test counts in case order (default 40,10,38,\n"
            "                 scaled to N when N is not 88); they must sum to N\n"
            "  --size V       voxels per axis at 1 mm (default 64)\n"
            "  --supersample K  sub-samples per voxel axis for partial volume (default 3)\n"
            "  --label-cell MM  resolution of the template-space tissue model (default 0.2)\n"
            "  --noise HU     noise std (default 20)   --deform MM  B-spline amplitude (default 3)\n"
            "Cases are generated in parallel (OpenMP) into a temporary folder beside DIR, which\n"
            "becomes DIR when all are written: the data set appears whole or not at all.\n");
}

static int parse_split(const char *s, int split[3]) {
    char *end;
    const char *p = s;
    for (int k = 0; k < 3; k++) {
        long v = strtol(p, &end, 10);
        if (end == p || v < 0 || v > 1000000) return -1;
        split[k] = (int)v;
        if (k < 2) {
            if (*end != ',') return -1;
            p = end + 1;
        } else if (*end != '\0') return -1;
    }
    return 0;
}

static const char *split_name(int i, const int split[3]) {
    return i < split[0] ? "train" : (i < split[0] + split[1] ? "val" : "test");
}

static bool is_empty_dir(const char *dir) {
    DIR *d = opendir(dir);
    if (!d) return false;
    struct dirent *e;
    bool empty = true;
    while (empty && (e = readdir(d))) empty = !strcmp(e->d_name, ".") || !strcmp(e->d_name, "..");
    closedir(d);
    return empty;
}

/* Move the data set written in stage to out. A new (or empty) out: one rename, the set appears
 * whole. An existing folder: its manifest.json goes first (so that no old manifest ever lists
 * a mix of old and new cases), then each case replaces its namesake (the old one is moved into
 * stage, removed with it), and the new manifest comes last. 0 or -1. */
static int install_data_set(const char *stage, const char *out, int n) {
    struct stat st;
    if (stat(out, &st) != 0 || is_empty_dir(out)) return hg_tmpdir_commit(stage, out);
    char a[4300], b[4300], old[4300];
    snprintf(b, sizeof b, "%s/manifest.json", out);
    if (unlink(b) != 0 && errno != ENOENT) return hg_fail("%s: cannot replace: %s", b, strerror(errno));
    for (int i = 0; i < n; i++) {
        snprintf(a, sizeof a, "%s/case_%04d", stage, i);
        snprintf(b, sizeof b, "%s/case_%04d", out, i);
        snprintf(old, sizeof old, "%s/case_%04d.old", stage, i);
        if (lstat(b, &st) == 0 && rename(b, old) != 0) return hg_fail("%s: cannot replace: %s", b, strerror(errno));
        if (rename(a, b) != 0) return hg_fail("%s: cannot move into place: %s", b, strerror(errno));
    }
    snprintf(a, sizeof a, "%s/manifest.json", stage);
    snprintf(b, sizeof b, "%s/manifest.json", out);
    if (rename(a, b) != 0) return hg_fail("%s: cannot move into place: %s", b, strerror(errno));
    return 0;
}

int cmd_phantoms(int argc, char **argv) {
    const char *cmd = "phantoms", *out = NULL;
    int n = 88, split[3] = {-1, -1, -1};
    uint64_t seed = 1;
    phantom_config cfg;
    phantom_default_config(&cfg);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v;
        if (cli_is_help(a)) { phantoms_help(stdout); return CLI_OK; }
        if (!strcmp(a, "--out")) {
            if (!(out = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
        } else if (!strcmp(a, "--n")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &n) || n < 1 || n > 100000) return cli_usage(cmd, "--n %s: expected 1..100000", v);
        } else if (!strcmp(a, "--seed")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            char *end;
            errno = 0;
            unsigned long long sv = strtoull(v, &end, 10);
            if (end == v || *end != '\0' || errno == ERANGE || v[0] == '-')
                return cli_usage(cmd, "--seed %s: expected a non-negative integer", v);
            seed = (uint64_t)sv;
        } else if (!strcmp(a, "--split")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (parse_split(v, split)) return cli_usage(cmd, "--split %s: expected three counts a,b,c", v);
        } else if (!strcmp(a, "--size")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &cfg.size) || cfg.size < 16 || cfg.size > 512)
                return cli_usage(cmd, "--size %s: expected 16..512", v);
        } else if (!strcmp(a, "--supersample")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_int(v, &cfg.supersample) || cfg.supersample < 1 || cfg.supersample > 8)
                return cli_usage(cmd, "--supersample %s: expected 1..8", v);
        } else if (!strcmp(a, "--label-cell")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &cfg.label_cell) || cfg.label_cell < 0.05 || cfg.label_cell > 1)
                return cli_usage(cmd, "--label-cell %s: expected 0.05..1 mm", v);
        } else if (!strcmp(a, "--noise")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &cfg.noise_hu) || cfg.noise_hu < 0) return cli_usage(cmd, "--noise %s: expected >= 0", v);
        } else if (!strcmp(a, "--deform")) {
            if (!(v = cli_value(cmd, argc, argv, &i))) return CLI_USAGE;
            if (!cli_parse_double(v, &cfg.deform_amplitude) || cfg.deform_amplitude < 0 || cfg.deform_amplitude > 20)
                return cli_usage(cmd, "--deform %s: expected 0..20 mm", v);
        } else {
            return cli_usage(cmd, "unknown option %s", a);
        }
    }
    if (!out) return cli_usage(cmd, "--out DIR is required");
    if (split[0] < 0) { /* the paper's 40/10/38, scaled to n */
        split[0] = (int)lround(n * 40.0 / 88);
        split[1] = (int)lround(n * 10.0 / 88);
        split[2] = n - split[0] - split[1];
        if (split[2] < 0) { split[1] += split[2]; split[2] = 0; }
    }
    if (split[0] + split[1] + split[2] != n)
        return cli_usage(cmd, "--split %d,%d,%d sums to %d, not --n %d", split[0], split[1], split[2],
                         split[0] + split[1] + split[2], n);
    /* The data set is written into a temporary folder beside DIR, then moved into place as a
     * whole (install_data_set): a failed or killed run leaves no partial data set. */
    char parent[4096], stage[4200];
    snprintf(parent, sizeof parent, "%s", out);
    char *slash = strrchr(parent, '/');
    if (slash && slash > parent) {
        *slash = 0;
        if (hg_mkdirs(parent) != 0) return cli_fail(cmd, "%s: cannot create directory: %s", parent, strerror(errno));
    }
    struct stat st_out;
    if (stat(out, &st_out) == 0 && !S_ISDIR(st_out.st_mode)) return cli_fail(cmd, "%s: exists and is not a folder", out);
    if (hg_tmpdir_create(out, stage, sizeof stage)) return cli_fail(cmd, "%s", hg_error());
    double *openings = calloc((size_t)n, sizeof(double));
    if (!openings) { hg_tmpdir_abort(stage); return cli_fail(cmd, "out of memory"); }
    char first_error[1024] = "";
    int failed = 0;
    double t0 = omp_get_wtime();
    /* cases in parallel; the renderers' own loops run single-threaded inside (no nesting) */
    #pragma omp parallel for schedule(dynamic, 1)
    for (int i = 0; i < n; i++) {
        int stop;
        #pragma omp atomic read
        stop = failed;
        if (stop) continue;
        phantom_case pc;
        char dir[4096];
        snprintf(dir, sizeof dir, "%s/case_%04d", stage, i);
        int bad = phantom_generate(&cfg, phantom_case_seed(seed, i), &pc);
        if (!bad) {
            openings[i] = pc.opening;
            bad = phantom_save(&pc, dir);
            phantom_case_free(&pc);
        }
        if (bad) {
            #pragma omp critical(phantoms_error)
            {
                if (!failed) snprintf(first_error, sizeof first_error, "case %d: %s", i, hg_error());
                #pragma omp atomic write
                failed = 1;
            }
        }
    }
    double secs = omp_get_wtime() - t0;
    if (failed) {
        free(openings);
        hg_tmpdir_abort(stage);
        return cli_fail(cmd, "%s", first_error);
    }
    /* manifest */
    cJSON *root = cJSON_CreateObject();
    char buf[64];
    snprintf(buf, sizeof buf, "%llu", (unsigned long long)seed);
    cJSON_AddStringToObject(root, "seed", buf);
    cJSON_AddNumberToObject(root, "n", n);
    cJSON_AddNumberToObject(root, "size", cfg.size);
    cJSON_AddNumberToObject(root, "spacing_mm", 1.0);
    cJSON_AddStringToObject(root, "generator", "valve phantoms (docs/phantoms.md)");
    cJSON *files = cJSON_CreateArray();
    for (int f = 0; f < phantom_n_files; f++) cJSON_AddItemToArray(files, cJSON_CreateString(phantom_files[f]));
    cJSON_AddItemToObject(root, "files", files);
    cJSON *splits = cJSON_CreateObject(), *names[3];
    const char *sn[3] = {"train", "val", "test"};
    for (int k = 0; k < 3; k++) {
        names[k] = cJSON_CreateArray();
        cJSON_AddItemToObject(splits, sn[k], names[k]);
    }
    cJSON_AddItemToObject(root, "splits", splits);
    cJSON *cases = cJSON_CreateArray();
    for (int i = 0; i < n; i++) {
        cJSON *c = cJSON_CreateObject();
        char name[32];
        snprintf(name, sizeof name, "case_%04d", i);
        cJSON_AddStringToObject(c, "name", name);
        snprintf(buf, sizeof buf, "%llu", (unsigned long long)phantom_case_seed(seed, i));
        cJSON_AddStringToObject(c, "seed", buf);
        const char *s = split_name(i, split);
        cJSON_AddStringToObject(c, "split", s);
        cJSON_AddNumberToObject(c, "opening", openings[i]);
        cJSON_AddItemToArray(cases, c);
        cJSON_AddItemToArray(names[s[0] == 't' ? (s[1] == 'r' ? 0 : 2) : 1], cJSON_CreateString(name));
    }
    cJSON_AddItemToObject(root, "cases", cases);
    char *txt = cJSON_Print(root);
    cJSON_Delete(root);
    free(openings);
    char path[4300];
    snprintf(path, sizeof path, "%s/manifest.json", stage);
    int bad = txt ? hg_write_text_atomic(path, txt) : hg_fail("%s: out of memory", path);
    free(txt);
    if (!bad) bad = install_data_set(stage, out, n);
    hg_tmpdir_abort(stage); /* (what is left of it) */
    if (bad) return cli_fail(cmd, "%s", hg_error());
    fprintf(stderr, "valve phantoms: %d cases in %s (%.2f s, %.3f s/case on %d threads)\n", n, out, secs, secs / n,
            omp_get_max_threads());
    return CLI_OK;
}
