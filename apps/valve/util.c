#include "apps/valve/util.h"
#include "tensor/error.h"
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

char *valve_read_text(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) { hg_fail("%s: cannot open: %s", path, strerror(errno)); return NULL; }
    struct stat st;
    if (fstat(fileno(f), &st) || !S_ISREG(st.st_mode) || fseek(f, 0, SEEK_END) || ftell(f) < 0) {
        fclose(f);
        hg_fail("%s: not a regular file", path);
        return NULL;
    }
    long n = ftell(f);
    rewind(f);
    char *s = malloc((size_t)n + 1);
    if (!s || fread(s, 1, (size_t)n, f) != (size_t)n) {
        free(s);
        fclose(f);
        hg_fail("%s: cannot read", path);
        return NULL;
    }
    fclose(f);
    s[n] = 0;
    return s;
}

double valve_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static uint64_t mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

uint64_t valve_seed(uint64_t seed, uint64_t stream, uint64_t index) {
    return mix(mix(mix(seed + 0x9e3779b97f4a7c15ull) ^ (stream * 0xd1b54a32d192ed03ull)) + index);
}

void valve_transform_path(const char *image, char *buf, size_t n) {
    size_t len = strlen(image), stem = len;
    if (len > 7 && !strcmp(image + len - 7, ".nii.gz")) stem = len - 7;
    else if (len > 4 && !strcmp(image + len - 4, ".nii")) stem = len - 4;
    snprintf(buf, n, "%.*s.transform.json", (int)stem, image);
}
