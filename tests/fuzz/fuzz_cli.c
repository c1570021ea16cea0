/* libFuzzer harness: the command line of bin/valve. The input is one argument a line, the
 * first line the command (template, quality, phantoms, prep, train, predict, eval, demo, fea);
 * the real cmd_<name>() (apps/valve/cmd_*.c) parses them, in-process, as main() would call it.
 *
 * Contract: it returns 0, 1 or 2; on 1 or 2 it printed exactly one line on stderr (an error
 * path that prints nothing, or several lines, breaks the one-line guarantee); nothing leaks
 * (LeakSanitizer) and nothing crashes.
 *
 * Sandbox (the fuzzer runs as whoever starts it, and the commands write files): every
 * argument that is not an option, a number or a known keyword is made a path under
 * /proc/hg_no/, where nothing exists and nothing can be created, and so is the value of every
 * output option (--out, --csv); the process works in a scratch folder emptied after each input.
 * So every command stops at its first input or output file, after the whole parse: what is
 * fuzzed is the parsing and the checks of the options, not the work (the readers have their
 * own harnesses). stdout goes to /dev/null during the call, stderr to a memory file that is
 * checked (sanitizer reports still reach the real stderr). */
#include "tests/fuzz/fuzz_common.h"
#include "apps/valve/cli.h"
#include "apps/valve/eval.h"
#include "apps/valve/train.h"
#include <fcntl.h>
#include <ftw.h>
#include <omp.h>
#include <sys/mman.h>

void __sanitizer_set_report_fd(void *fd) __attribute__((weak));

static const struct { const char *name; int (*run)(int, char **); } fuzz_cli_commands[] = {
    {"template", cmd_template}, {"quality", cmd_quality}, {"phantoms", cmd_phantoms}, {"prep", cmd_prep},
    {"train", cmd_train},       {"predict", cmd_predict}, {"eval", cmd_eval},         {"demo", cmd_demo},
    {"fea", cmd_fea},
};

/* Words kept as they are: settings' values and split names (as paths they would only name
 * entries of the scratch folder). */
static bool fuzz_cli_keyword(const char *w) {
    static const char *const kw[] = {"unet", "gcn", "bending", "geo", "arap", "warap", "true", "false",
                                     "train", "val", "test", "all", "template", "inf", "nan"};
    for (size_t k = 0; k < sizeof kw / sizeof kw[0]; k++)
        if (!strcmp(w, kw[k])) return true;
    return false;
}

static bool fuzz_cli_number(const char *w) {
    char *end;
    strtod(w, &end);
    return *w && !*end;
}

static int fuzz_cli_rm(const char *p, const struct stat *st, int flag, struct FTW *ftw) {
    (void)st, (void)flag;
    return ftw->level > 0 ? remove(p) : 0;
}

static char fuzz_cli_dir[256];

/* The scratch folder (made once) as working directory; sanitizer reports to the real stderr.
 * Returns the previous working directory (an fd to fchdir back to). */
static int fuzz_cli_enter(void) {
    if (!fuzz_cli_dir[0]) {
        struct stat st;
        snprintf(fuzz_cli_dir, sizeof fuzz_cli_dir, "%s/hgfuzz-cli-%ld",
                 stat("/dev/shm", &st) == 0 && S_ISDIR(st.st_mode) ? "/dev/shm" : "/tmp", (long)getpid());
        mkdir(fuzz_cli_dir, 0700);
        if (__sanitizer_set_report_fd) __sanitizer_set_report_fd((void *)(intptr_t)dup(2));
    }
    int back = open(".", O_RDONLY | O_DIRECTORY);
    if (back < 0 || chdir(fuzz_cli_dir)) abort();
    return back;
}

int fuzz_cli_input(const uint8_t *data, size_t size) {
    enum { MAX_ARGS = 48 };
    if (size > 4096) return 0;
    char *text = malloc(size + 1), *words[MAX_ARGS + 1], *argv[MAX_ARGS + 1];
    if (!text) return 0;
    memcpy(text, data, size);
    text[size] = 0;
    int argc = 0;
    for (char *p = text; argc < MAX_ARGS;) {
        char *nl = strchr(p, '\n');
        if (nl) *nl = 0;
        words[argc++] = p;
        if (!nl) break;
        p = nl + 1;
    }
    int cmd = -1;
    for (size_t k = 0; k < sizeof fuzz_cli_commands / sizeof fuzz_cli_commands[0]; k++)
        if (!strcmp(words[0], fuzz_cli_commands[k].name)) cmd = (int)k;
    if (cmd < 0) { free(text); return 0; }
    /* the sandboxed argv (each argument its own allocation: a command may keep pointers) */
    for (int i = 0; i < argc; i++) {
        const char *w = words[i];
        bool after_output = i > 0 && (!strcmp(words[i - 1], "--out") || !strcmp(words[i - 1], "--csv"));
        bool keep = i == 0 || (!after_output && (w[0] == '-' || fuzz_cli_number(w) || fuzz_cli_keyword(w)));
        size_t n = strlen(w);
        argv[i] = malloc(n + 16);
        if (keep) memcpy(argv[i], w, n + 1);
        else {
            char *q = argv[i] + sprintf(argv[i], "/proc/hg_no/");
            for (const char *c = w; *c; c++)
                if (*c != '/') *q++ = *c;
            *q = 0;
        }
    }
    argv[argc] = NULL;
    int back = fuzz_cli_enter();

    fflush(stdout);
    fflush(stderr);
    int out = dup(1), err = dup(2), nul = open("/dev/null", O_WRONLY), mem = memfd_create("hgfuzz-cli-stderr", 0);
    if (out < 0 || err < 0 || nul < 0 || mem < 0) abort();
    dup2(nul, 1);
    dup2(mem, 2);
    int rc = fuzz_cli_commands[cmd].run(argc, argv);
    fflush(stdout);
    fflush(stderr);
    dup2(out, 1);
    dup2(err, 2);
    close(out), close(err), close(nul);

    char msg[2048];
    ssize_t got = pread(mem, msg, sizeof msg - 1, 0);
    close(mem);
    msg[got > 0 ? got : 0] = 0;
    int lines = 0;
    for (char *p = msg; *p; p++) lines += *p == '\n';
    if (rc < 0 || rc > 2 || (rc != 0 && lines != 1)) {
        fprintf(stderr, "valve %s: exit status %d with %d lines on stderr:\n%s", words[0], rc, lines, msg);
        abort();
    }
    nftw(".", fuzz_cli_rm, 16, FTW_DEPTH | FTW_PHYS);
    if (fchdir(back)) abort();
    close(back);
    omp_set_num_threads(1); /* --threads 256 must not outlive its input */
    for (int i = 0; i < argc; i++) free(argv[i]);
    free(text);
    return 0;
}

#ifndef FUZZ_NO_MAIN
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return fuzz_cli_input(data, size); }
#endif
