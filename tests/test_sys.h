/* The system side of the tests that run programs and read the files they write (test_app_*,
 * test_mesh_fea, test_nn_checkpoint): a whole file, a child process with its stderr in a file,
 * a shell command, a folder removed, an app command called in-process. One copy of each, so
 * that every test reads a file or waits for a child the same way. (testutil.h holds the
 * numerical side: tensors, tolerances, gradient checks.)
 * Header-only (static functions); include after testutil.h. */
#ifndef HG_TEST_SYS_H
#define HG_TEST_SYS_H
#include <fcntl.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>
#include "tensor/text.h"

/* The whole regular file, NUL-terminated (free()), its length in *len (may be NULL); NULL
 * (and hg_error(), for OK_PTR's message) when it cannot be read. */
static inline char *test_slurp(const char *path, size_t *len) { return hg_read_file(path, SIZE_MAX, len); }

/* The same, but "" when the file cannot be read (a child's stderr it may not have written). */
static inline char *test_slurp_text(const char *path) {
    char *s = test_slurp(path, NULL);
    return s ? s : strdup("");
}

/* Start argv (NULL-terminated, argv[0] searched in PATH) in its own process group, stdout to
 * /dev/null, stderr to err_path, stopped by SIGALRM after 300 s (a bad input accepted by
 * mistake may start hours of work). */
static inline pid_t test_spawn(const char *const *argv, const char *err_path) {
    pid_t pid = fork();
    assert_true(pid >= 0);
    if (pid == 0) {
        setpgid(0, 0);
        int fd = open(err_path, O_WRONLY | O_CREAT | O_TRUNC, 0644), nul = open("/dev/null", O_WRONLY);
        if (fd >= 0) dup2(fd, 2);
        if (nul >= 0) dup2(nul, 1);
        alarm(300);
        execvp(argv[0], (char *const *)argv);
        _exit(127);
    }
    setpgid(pid, pid);
    return pid;
}

/* The child's exit status, 128 + the signal that ended it, or -1. */
static inline int test_wait(pid_t pid) {
    int st;
    if (waitpid(pid, &st, 0) != pid) return -1;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

/* test_spawn + test_wait. */
static inline int test_run(const char *const *argv, const char *err_path) {
    return test_wait(test_spawn(argv, err_path));
}

/* A shell command from the test's own fixed template (paths in single quotes): system()'s
 * status; test_sh_ok fails the test unless it is 0. */
static inline int test_vsh(bool must_succeed, const char *fmt, va_list ap) __attribute__((format(printf, 2, 0)));
static inline int test_vsh(bool must_succeed, const char *fmt, va_list ap) {
    char cmd[4096];
    int n = vsnprintf(cmd, sizeof cmd, fmt, ap);
    if (n < 0 || (size_t)n >= sizeof cmd) fail_msg("shell command too long: %s", cmd);
    int rc = system(cmd);
    if (must_succeed && rc != 0) fail_msg("%s failed (status %d)", cmd, rc);
    return rc;
}
static inline int test_sh(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static inline int test_sh(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    int rc = test_vsh(false, fmt, ap);
    va_end(ap);
    return rc;
}
static inline void test_sh_ok(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static inline void test_sh_ok(const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    test_vsh(true, fmt, ap);
    va_end(ap);
}

/* rm -rf path (a teardown's). */
static inline int test_rm_rf(const char *path) { return test_sh("rm -rf '%s'", path); }

/* An app command (cmd_phantoms, cmd_train, ...) called in-process with argv (no program name). */
static inline int test_call(int (*fn)(int, char **), int argc, const char **argv) { return fn(argc, (char **)argv); }

#endif
