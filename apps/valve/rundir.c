#include "apps/valve/rundir.h"
#include "apps/valve/cli.h"
#include "apps/valve/util.h"
#include "tensor/error.h"
#include <cjson/cJSON.h>
#include <dirent.h>
#include <fcntl.h>
#include <sys/file.h>
#include <time.h>
#include <unistd.h>

int valve_runlock_take(valve_runlock *l, const char *dir) {
    l->fd = -1;
    snprintf(l->dir, sizeof l->dir, "%s", dir);
    struct stat st;
    l->created = stat(dir, &st) != 0;
    if (cli_mkdirs(dir)) return hg_fail("%s: cannot create the run folder: %s", dir, strerror(errno));
    char path[4200];
    snprintf(path, sizeof path, "%s/lock", dir);
    for (int attempt = 0; attempt < 10; attempt++) {
        int fd = open(path, O_RDWR | O_CREAT | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC, 0644);
        if (fd < 0) return hg_fail("%s: cannot open the run's lock: %s", path, strerror(errno));
        struct stat fs, ps;
        if (fstat(fd, &fs) || !S_ISREG(fs.st_mode)) {
            close(fd);
            return hg_fail("%s: the run's lock is not a regular file", path);
        }
        if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
            int e = errno;
            char who[256] = "";
            ssize_t n = pread(fd, who, sizeof who - 1, 0);
            close(fd);
            who[n > 0 ? n : 0] = 0;
            who[strcspn(who, "\n")] = 0;
            if (e == EWOULDBLOCK)
                return hg_fail("%s is in use by another run (%s): wait for it to end, or choose another --out", dir,
                               who[0] ? who : "holder unknown");
            return hg_fail("%s: cannot lock: %s", path, strerror(e));
        }
        /* a releasing run may have removed the file after we opened it: lock the one in place */
        if (stat(path, &ps) || ps.st_ino != fs.st_ino || ps.st_dev != fs.st_dev) { close(fd); continue; }
        char me[256], host[64] = "?", when[40];
        gethostname(host, sizeof host);
        host[sizeof host - 1] = 0;
        time_t now = time(NULL);
        struct tm tm;
        strftime(when, sizeof when, "%Y-%m-%d %H:%M:%S UTC", gmtime_r(&now, &tm));
        int n = snprintf(me, sizeof me, "pid %d, started %s on %s\n", (int)getpid(), when, host);
        if (ftruncate(fd, 0) || pwrite(fd, me, (size_t)n, 0) != n) { /* only informative: go on */ }
        fcntl(fd, F_SETFL, 0);
        l->fd = fd;
        return 0;
    }
    return hg_fail("%s: cannot lock (the lock file keeps changing)", path);
}

/* Whether dir holds nothing but its lock file. */
static bool only_lock(const char *dir) {
    DIR *d = opendir(dir);
    if (!d) return false;
    bool only = true;
    struct dirent *e;
    while (only && (e = readdir(d)))
        only = !strcmp(e->d_name, ".") || !strcmp(e->d_name, "..") || !strcmp(e->d_name, "lock");
    closedir(d);
    return only;
}

void valve_runlock_release(valve_runlock *l, bool failed) {
    if (l->fd < 0) return;
    if (failed && l->created && only_lock(l->dir)) { /* removed while held: nobody can hold it */
        char path[4200];
        snprintf(path, sizeof path, "%s/lock", l->dir);
        unlink(path);
        rmdir(l->dir);
    }
    close(l->fd);
    l->fd = -1;
}

int valve_config_diff(const valve_config *a, const valve_config *b, char *key, size_t nk, char *va, char *vb,
                      size_t nv) {
    char *ja = valve_config_to_json(a), *jb = valve_config_to_json(b);
    cJSON *oa = ja ? cJSON_Parse(ja) : NULL, *ob = jb ? cJSON_Parse(jb) : NULL;
    int rc = oa && ob ? 0 : -1;
    for (cJSON *x = oa ? oa->child : NULL; x && rc == 0; x = x->next) {
        cJSON *y = cJSON_GetObjectItemCaseSensitive(ob, x->string);
        char *sx = cJSON_PrintUnformatted(x), *sy = y ? cJSON_PrintUnformatted(y) : NULL;
        if (!sx || !sy) rc = -1;
        else if (strcmp(sx, sy)) {
            snprintf(key, nk, "%s", x->string);
            snprintf(va, nv, "%s", sx);
            snprintf(vb, nv, "%s", sy);
            rc = 1;
        }
        free(sx);
        free(sy);
    }
    cJSON_Delete(oa);
    cJSON_Delete(ob);
    free(ja);
    free(jb);
    return rc;
}

int valve_manifest_hash(const char *dir, char out[32]) {
    char path[4200];
    snprintf(path, sizeof path, "%s/manifest.json", dir);
    char *txt = valve_read_text(path);
    if (!txt) return -1;
    snprintf(out, 32, "fnv1a64:%016llx", (unsigned long long)valve_fnv1a64(txt, strlen(txt)));
    free(txt);
    return 0;
}
