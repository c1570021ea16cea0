/* Running CalculiX (mesh/fea/fea.h): finding ccx, a run in its own process under a time limit. */
#include "mesh/fea/fea.h"
#include "tensor/atomic_file.h"
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include "tensor/error.h"

const char *hg_fea_find_ccx(void) {
    static char found[4096];
    const char *env = getenv("CCX");
    if (env && env[0]) {
        if (access(env, X_OK) != 0) return NULL;
        snprintf(found, sizeof found, "%s", env);
        return found;
    }
    const char *path = getenv("PATH");
    if (!path) path = "/usr/bin:/bin";
    while (*path) {
        const char *colon = strchr(path, ':');
        size_t len = colon ? (size_t)(colon - path) : strlen(path);
        if (len > 0 && len < sizeof found - 8) {
            memcpy(found, path, len);
            snprintf(found + len, sizeof found - len, "/ccx");
            struct stat st;
            if (stat(found, &st) == 0 && S_ISREG(st.st_mode) && access(found, X_OK) == 0) return found;
        }
        if (!colon) break;
        path = colon + 1;
    }
    return NULL;
}

static double now_seconds(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* The last `max_lines` lines of a file (at most out_size - 1 bytes) into out. */
static void file_tail(const char *path, int max_lines, char *out, size_t out_size) {
    out[0] = '\0';
    FILE *f = fopen(path, "rb");
    if (!f) return;
    long want = (long)out_size - 1;
    if (fseek(f, 0, SEEK_END) == 0) {
        long size = ftell(f);
        long start = size > want ? size - want : 0;
        fseek(f, start, SEEK_SET);
    }
    size_t n = fread(out, 1, out_size - 1, f);
    fclose(f);
    out[n] = '\0';
    while (n > 0 && (out[n - 1] == '\n' || out[n - 1] == ' ')) out[--n] = '\0';
    int lines = 0;
    size_t k = n;
    while (k > 0) {
        if (out[k - 1] == '\n' && ++lines >= max_lines) break;
        k--;
    }
    if (k > 0) memmove(out, out + k, n - k + 1);
}

int hg_fea_run_ccx(const char *dir, const char *job, double time_limit, hg_fea_run_result *res) {
    return hg_fea_run_ccx_watch(dir, job, time_limit, 0, 0, res);
}

int hg_fea_run_ccx_watch(const char *dir, const char *job, double time_limit, int step, int increment,
                         hg_fea_run_result *res) {
    if (!dir || !job || !res) return hg_fail("ccx: NULL argument");
    memset(res, 0, sizeof *res);
    res->exit_status = -1;
    const char *ccx = hg_fea_find_ccx();
    if (!ccx)
        return hg_fail("ccx (CalculiX) not found: install it (Debian/Ubuntu: apt-get install "
                       "calculix-ccx) or set CCX to its path");
    char log[4096];
    if (snprintf(log, sizeof log, "%s/%s.log", dir, job) >= (int)sizeof log)
        return hg_fail("ccx: path too long: %s", dir);
    char deck[4096], sta[4096];
    snprintf(deck, sizeof deck, "%s/%s.inp", dir, job);
    snprintf(sta, sizeof sta, "%s/%s.sta", dir, job);
    if (access(deck, R_OK) != 0) return hg_fail("ccx: %s: %s", deck, strerror(errno));
    /* an earlier run's .sta is not this run's: neither the watch nor the caller may read it */
    if (unlink(sta) && errno != ENOENT) return hg_fail("ccx: cannot remove the old %s: %s", sta, strerror(errno));
    fflush(NULL);
    double t0 = now_seconds();
    pid_t pid = fork();
    if (pid < 0) return hg_fail("ccx: fork failed: %s", strerror(errno));
    if (pid == 0) {
        /* own process group, so that the time limit kills ccx and anything it starts */
        setpgid(0, 0);
        if (chdir(dir) != 0) _exit(126);
        int fd = open(strrchr(log, '/') + 1, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd < 0) _exit(126);
        dup2(fd, 1);
        dup2(fd, 2);
        close(fd);
        int null_in = open("/dev/null", O_RDONLY);
        if (null_in >= 0) dup2(null_in, 0);
        execl(ccx, "ccx", "-i", job, (char *)NULL);
        _exit(127);
    }
    setpgid(pid, pid);   /* also from the parent: no race with the kill below */
    /* ... and so neither Ctrl-C nor a kill of this process reaches it: a fatal signal's cleanup
     * (hg_cleanup_on_signals) ends the group instead of leaving ccx running */
    if (hg_signal_child_add(-pid, SIGKILL))
        fprintf(stderr, "warning: %s: ccx (pid %d) would outlive a kill of this process\n", hg_error(), (int)pid);
    int status = 0;
    double next_look = t0 + 1.0;
    for (;;) {
        pid_t w = waitpid(pid, &status, WNOHANG);
        if (w == pid) break;
        if (w < 0 && errno != EINTR) {
            hg_signal_child_remove(-pid);
            res->seconds = now_seconds() - t0;
            return hg_fail("ccx: waitpid failed: %s", strerror(errno));
        }
        if (time_limit > 0 && now_seconds() - t0 > time_limit) {
            kill(-pid, SIGKILL);
            kill(pid, SIGKILL);
            while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
            res->timed_out = true;
            break;
        }
        if (step > 0 && now_seconds() >= next_look) {   /* ccx writes a .sta line per attempt */
            next_look = now_seconds() + 1.0;
            if (hg_fea_sta_cut_back(sta, step, increment)) {
                kill(-pid, SIGKILL);
                kill(pid, SIGKILL);
                while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {}
                res->stopped_at_cutback = true;
                break;
            }
        }
        struct timespec nap = {0, 20 * 1000 * 1000};
        nanosleep(&nap, NULL);
    }
    hg_signal_child_remove(-pid);
    res->seconds = now_seconds() - t0;
    file_tail(log, 12, res->log_tail, sizeof res->log_tail);
    if (WIFEXITED(status)) res->exit_status = WEXITSTATUS(status);
    if (WIFSIGNALED(status)) res->signal = WTERMSIG(status);
    if (res->timed_out)
        return hg_fail("ccx: killed at the time limit of %g s (%s/%s.log)", time_limit, dir, job);
    if (res->stopped_at_cutback)
        return hg_fail("ccx: stopped: increment %d of step %d was cut back (%s)", increment, step, sta);
    if (res->signal) return hg_fail("ccx: killed by signal %d (%s/%s.log)", res->signal, dir, job);
    if (res->exit_status == 127) return hg_fail("ccx: could not execute %s", ccx);
    if (res->exit_status == 126) return hg_fail("ccx: cannot enter %s or write %s", dir, log);
    if (res->exit_status != 0)
        return hg_fail("ccx: exit status %d (%s/%s.log)", res->exit_status, dir, job);
    return 0;
}
