/* bin/valve: one binary, one subcommand per file (apps/valve/cmd_<name>.c).
 *
 * A subcommand is `int cmd_<name>(int argc, char **argv)`: argv[0] is the subcommand's name,
 * options follow. It returns the process exit status:
 *   0 success; 1 a missing / unreadable / invalid file or a failed computation (the message
 *   names the file); 2 bad usage (one line naming the bad option or value).
 * Every subcommand answers --help / -h with its usage on stdout and exit 0.
 *
 * Adding a subcommand: write apps/valve/cmd_<name>.c defining cmd_<name>, declare it below,
 * and add its row to the table in main.c. The rows of `phantoms` and `prep` (owned by the
 * phantom/preprocess engineer) are compiled in when their files exist (main.c tests
 * __has_include("cmd_phantoms.c")); after adding such a file, `touch apps/valve/main.c` once
 * so that make rebuilds main.o. */
#ifndef VALVE_CLI_H
#define VALVE_CLI_H
#include <stdbool.h>
#include <stdio.h>

typedef struct valve_cmd {
    const char *name, *summary;
    int (*run)(int argc, char **argv);
} valve_cmd;

int cmd_template(int argc, char **argv);   /* cmd_template.c */
int cmd_quality(int argc, char **argv);    /* cmd_quality.c */
int cmd_phantoms(int argc, char **argv);   /* cmd_phantoms.c (phantom engineer) */
int cmd_prep(int argc, char **argv);       /* cmd_prep.c (phantom engineer) */
int cmd_fea(int argc, char **argv);        /* cmd_fea.c (FEA engineer) */

/* Exit statuses. */
enum { CLI_OK = 0, CLI_FAIL = 1, CLI_USAGE = 2 };

/* ---- helpers shared by the subcommands (static inline: no extra object file) ---------- */
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

static inline bool cli_is_help(const char *arg) {
    return !strcmp(arg, "--help") || !strcmp(arg, "-h");
}

/* "valve CMD: message" on stderr; returns CLI_USAGE (for `return cli_usage(...)`). */
static inline int cli_usage(const char *cmd, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
static inline int cli_usage(const char *cmd, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "valve %s: ", cmd);
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, " (see valve %s --help)\n", cmd);
    va_end(ap);
    return CLI_USAGE;
}

/* "valve CMD: message" on stderr; returns CLI_FAIL. */
static inline int cli_fail(const char *cmd, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
static inline int cli_fail(const char *cmd, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "valve %s: ", cmd);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    return CLI_FAIL;
}

/* The value of option argv[*i] (advancing *i), or NULL after a usage message. */
static inline const char *cli_value(const char *cmd, int argc, char **argv, int *i) {
    if (*i + 1 >= argc || argv[*i + 1][0] == '\0') {
        cli_usage(cmd, "option %s needs a value", argv[*i]);
        return NULL;
    }
    return argv[++*i];
}

/* Whole-string number parses; false (no message) when s is not one. A command-line number
 * is finite: "nan" and "inf" (which strtod accepts) are refused here, once for every option. */
static inline bool cli_parse_double(const char *s, double *out) {
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (end == s || *end != '\0' || errno == ERANGE || !isfinite(v)) return false;
    *out = v;
    return true;
}
static inline bool cli_parse_int(const char *s, int *out) {
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (end == s || *end != '\0' || errno == ERANGE || v < INT_MIN || v > INT_MAX) return false;
    *out = (int)v;
    return true;
}

/* mkdir -p; 0 or -1 (errno set). */
static inline int cli_mkdirs(const char *dir) {
    char buf[4096];
    size_t n = strlen(dir);
    if (n == 0 || n >= sizeof buf) { errno = ENAMETOOLONG; return -1; }
    memcpy(buf, dir, n + 1);
    for (size_t k = 1; k <= n; k++) {
        if (buf[k] == '/' || buf[k] == '\0') {
            char c = buf[k];
            buf[k] = '\0';
            if (mkdir(buf, 0777) != 0 && errno != EEXIST) return -1;
            buf[k] = c;
        }
    }
    struct stat st;
    if (stat(dir, &st) != 0) return -1;
    if (!S_ISDIR(st.st_mode)) { errno = ENOTDIR; return -1; }
    return 0;
}

#endif
