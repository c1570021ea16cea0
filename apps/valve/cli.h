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
#include "tensor/error.h"

static inline bool cli_is_help(const char *arg) {
    return !strcmp(arg, "--help") || !strcmp(arg, "-h");
}

/* "PREFIX" + the formatted message (escaped) + "TAIL" + newline on stderr. */
static inline void cli_vline(const char *prefix, const char *tail, const char *fmt, va_list ap)
    __attribute__((format(printf, 3, 0)));
static inline void cli_vline(const char *prefix, const char *tail, const char *fmt, va_list ap) {
    char small[1024], *msg = small;
    va_list ap2;
    va_copy(ap2, ap);
    int n = vsnprintf(small, sizeof small, fmt, ap);
    if (n >= (int)sizeof small && (msg = malloc((size_t)n + 1))) vsnprintf(msg, (size_t)n + 1, fmt, ap2);
    else if (n >= (int)sizeof small) msg = small; /* out of memory: the message cut short */
    va_end(ap2);
    fputs(prefix, stderr);
    hg_fput_escaped(stderr, n < 0 ? fmt : msg);
    fputs(tail, stderr);
    fputc('\n', stderr);
    if (msg != small) free(msg);
}

/* "valve CMD: message" on stderr; returns CLI_USAGE (for `return cli_usage(...)`). */
static inline int cli_usage(const char *cmd, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
static inline int cli_usage(const char *cmd, const char *fmt, ...) {
    char prefix[80], tail[80];
    snprintf(prefix, sizeof prefix, "valve %s: ", cmd);
    snprintf(tail, sizeof tail, " (see valve %s --help)", cmd);
    va_list ap;
    va_start(ap, fmt);
    cli_vline(prefix, tail, fmt, ap);
    va_end(ap);
    return CLI_USAGE;
}

/* "valve CMD: message" on stderr; returns CLI_FAIL. */
static inline int cli_fail(const char *cmd, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));
static inline int cli_fail(const char *cmd, const char *fmt, ...) {
    char prefix[80];
    snprintf(prefix, sizeof prefix, "valve %s: ", cmd);
    va_list ap;
    va_start(ap, fmt);
    cli_vline(prefix, "", fmt, ap);
    va_end(ap);
    return CLI_FAIL;
}

/* The value of option argv[*i] (advancing *i), or NULL after a usage message. A value is not
 * empty and does not begin with "--" (that is the next option: the value is missing; a file
 * of such a name is given as ./--name). */
static inline const char *cli_value(const char *cmd, int argc, char **argv, int *i) {
    if (*i + 1 >= argc || argv[*i + 1][0] == '\0' || !strncmp(argv[*i + 1], "--", 2)) {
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

#endif
