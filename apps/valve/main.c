/* bin/valve: dispatch `valve <command> [options]` to the command's cmd_<name>() (cli.h). */
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>
#include <string.h>
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/train.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"

/* Commands whose files are not written yet answer "not built" instead of breaking the link. */
#if defined(__has_include)
#if __has_include("cmd_phantoms.c")
#define VALVE_HAVE_PHANTOMS 1
#endif
#if __has_include("cmd_prep.c")
#define VALVE_HAVE_PREP 1
#endif
#endif

#if !defined(VALVE_HAVE_PHANTOMS) || !defined(VALVE_HAVE_PREP)
static int not_built(const char *name) {
    fprintf(stderr, "valve %s: not built into this binary (apps/valve/cmd_%s.c is missing)\n",
            name, name);
    return CLI_FAIL;
}
#endif
#ifndef VALVE_HAVE_PHANTOMS
static int phantoms_missing(int argc, char **argv) { (void)argc; (void)argv; return not_built("phantoms"); }
#define cmd_phantoms phantoms_missing
#endif
#ifndef VALVE_HAVE_PREP
static int prep_missing(int argc, char **argv) { (void)argc; (void)argv; return not_built("prep"); }
#define cmd_prep prep_missing
#endif

static const valve_cmd commands[] = {
    {"template", "write the open and closed valve template meshes (.inp, .vtu, .vtk)", cmd_template},
    {"quality", "element quality of a mesh per component (scaled Jacobian, skew)", cmd_quality},
    {"phantoms", "synthetic CT-like images with ground-truth meshes from the template", cmd_phantoms},
    {"prep", "preprocess CT images and meshes into training samples", cmd_prep},
    {"train", "train a model (U-Net space deformation or GCN displacements) on a data set", cmd_train},
    {"predict", "volumetric meshes (.inp, .vtu) and PNG previews from images and a checkpoint", cmd_predict},
    {"untangle", "make meshes FE-ready: every element's scaled Jacobian >= Q (as predict does)", cmd_untangle},
    {"eval", "Table 1 of the paper: CD, HD, landmarks, 1 - Jac, skew, t-tests", cmd_eval},
    {"demo", "the whole pipeline on synthetic data: phantoms, train, predict, evaluate", cmd_demo},
    {"fea", "valve-closure FE analysis with CalculiX: deck, run, max principal stress", cmd_fea},
};
static const int n_commands = (int)(sizeof commands / sizeof commands[0]);

static void usage(FILE *f) {
    fprintf(f, "usage: valve <command> [options]   (valve <command> --help for its options)\n\n"
               "Image-to-mesh for the aortic valve: hex FE meshes from 64^3 CT images.\n\n"
               "commands:\n");
    for (int i = 0; i < n_commands; i++)
        fprintf(f, "  %-10s %s\n", commands[i].name, commands[i].summary);
}

/* OpenMP threads that spin between parallel regions steal the core from the kernels that run
 * on one thread (the convolutions: on SMT siblings or a loaded machine that halves their
 * speed), and libgomp reads its settings before main. So unless the user chose a wait policy,
 * run again with OMP_WAIT_POLICY=PASSIVE (idle threads sleep). */
static void prefer_passive_openmp(char **argv) {
    if (getenv("OMP_WAIT_POLICY")) return;
    setenv("OMP_WAIT_POLICY", "PASSIVE", 1);
    execv("/proc/self/exe", argv); /* returns only on failure: then carry on as we are */
}

int main(int argc, char **argv) {
    prefer_passive_openmp(argv);
    /* stdout to a file or a pipe is block-buffered by default: its lines would land after the
     * unbuffered stderr lines that follow them (progress lines after the error that ended the
     * run). Line buffering keeps the two in the order they were written. */
    setvbuf(stdout, NULL, _IOLBF, 0);
    /* SIGTERM / SIGINT / SIGHUP remove the temporaries of unfinished outputs (atomic_file.h) */
    if (hg_cleanup_on_signals()) fprintf(stderr, "valve: warning: %s\n", hg_error());
    if (argc < 2) {
        usage(stderr);
        return CLI_USAGE;
    }
    if (cli_is_help(argv[1]) || !strcmp(argv[1], "help")) {
        usage(stdout);
        return CLI_OK;
    }
    for (int i = 0; i < n_commands; i++)
        if (!strcmp(argv[1], commands[i].name)) return commands[i].run(argc - 1, argv + 1);
    fputs("valve: unknown command '", stderr);
    hg_fput_escaped(stderr, argv[1]);
    fputs("' (see valve --help)\n", stderr);
    return CLI_USAGE;
}
