#include "apps/valve/util.h"
#include "apps/valve/cli.h"
#include "tensor/atomic_file.h"
#include "tensor/error.h"
#include "tensor/text.h"
#include "nn/trainer.h"
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

char *valve_read_text(const char *path) { return hg_read_file(path, (size_t)1 << 32, NULL); }

double valve_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

uint64_t valve_seed(uint64_t seed, uint64_t stream, uint64_t index) { return hg_train_seed(seed, stream, index); }

void valve_transform_path(const char *image, char *buf, size_t n) {
    size_t len = strlen(image), stem = len;
    if (len > 7 && !strcmp(image + len - 7, ".nii.gz")) stem = len - 7;
    else if (len > 4 && !strcmp(image + len - 4, ".nii")) stem = len - 4;
    snprintf(buf, n, "%.*s.transform.json", (int)stem, image);
}

void valve_csv_field(FILE *f, const char *s) {
    size_t n = strlen(s);
    if (!strpbrk(s, ",\"\r\n") && !(n && (s[0] == ' ' || s[n - 1] == ' '))) {
        fputs(s, f);
        return;
    }
    fputc('"', f);
    for (; *s; s++) {
        if (*s == '"') fputc('"', f);
        fputc(*s, f);
    }
    fputc('"', f);
}

int valve_outputs_begin(valve_outputs *o, const char *dir) {
    memset(o, 0, sizeof *o);
    if (dir) {
        size_t n = strlen(dir);
        if (n == 0 || n >= sizeof o->dir) return hg_fail("%s: path too long", dir);
        memcpy(o->dir, dir, n + 1);
        /* the first level that does not exist yet: end(false) removes it and those below */
        struct stat st;
        for (size_t k = 1; k <= n && !o->created; k++)
            if (o->dir[k] == '/' || o->dir[k] == 0) {
                char c = o->dir[k];
                o->dir[k] = 0;
                if (stat(o->dir, &st) != 0) o->created = k;
                o->dir[k] = c;
            }
        if (hg_mkdirs(dir)) {
            int e = errno;
            valve_outputs_end(o, false);
            return hg_fail("%s: cannot create: %s", dir, strerror(e));
        }
        for (size_t k = o->created; o->created && k <= n; k++) /* a signal removes them too */
            if (o->dir[k] == '/' || o->dir[k] == 0) {
                char c = o->dir[k];
                o->dir[k] = 0;
                hg_new_dir_register(o->dir);
                o->dir[k] = c;
            }
    }
    if (hg_outset_begin()) return -1;
    o->open = true;
    return 0;
}

int valve_outputs_end(valve_outputs *o, bool ok) {
    int rc = 0;
    if (o->open) {
        if (ok) rc = hg_outset_commit();
        else hg_outset_abort();
        o->open = false;
    }
    bool remove = !ok || rc; /* the folders begin made, deepest first, if left empty */
    for (size_t k = strlen(o->dir); o->created && k >= o->created; k--)
        if (o->dir[k] == '/' || o->dir[k] == 0) {
            char c = o->dir[k];
            o->dir[k] = 0;
            hg_new_dir_forget(o->dir);
            if (remove && rmdir(o->dir) != 0) remove = false;
            o->dir[k] = c;
        }
    o->created = 0;
    return rc;
}
