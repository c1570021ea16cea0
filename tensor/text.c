/* Text and JSON files written by other programs (see text.h). */
#include "text.h"
#include "error.h"
#include <cjson/cJSON.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

char *hg_read_file(const char *path, size_t max_bytes, size_t *size) {
    FILE *f = fopen(path, "rb");
    if (!f) { hg_fail("%s: cannot open: %s", path, strerror(errno)); return NULL; }
    struct stat st; /* a directory opens, and "sizes" to LONG_MAX */
    if (fstat(fileno(f), &st) || !S_ISREG(st.st_mode)) {
        fclose(f);
        hg_fail("%s: not a regular file", path);
        return NULL;
    }
    if ((uint64_t)st.st_size > max_bytes) {
        fclose(f);
        hg_fail("%s: %lld bytes, more than the %zu this reader takes", path, (long long)st.st_size, max_bytes);
        return NULL;
    }
    size_t n = (size_t)st.st_size;
    char *b = malloc(n + 1);
    size_t got = b ? fread(b, 1, n, f) : 0;
    int bad = !b || got != n || ferror(f);
    fclose(f);
    if (bad) {
        free(b);
        hg_fail("%s: cannot read%s", path, b ? "" : " (out of memory)");
        return NULL;
    }
    b[n] = 0;
    if (size) *size = n;
    return b;
}

const char *hg_find_binary(const char *s, size_t n) {
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)s[i];
        if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7f) return s + i;
    }
    return NULL;
}

int64_t hg_line_of(const char *s, const char *at) {
    int64_t line = 1;
    for (const char *q = s; q < at; q++) line += *q == '\n';
    return line;
}

int hg_check_text(const char *what, const char *s, size_t n) {
    const char *b = hg_find_binary(s, n);
    return b ? hg_fail_binary(what, s, b) : 0;
}

int hg_fail_binary(const char *what, const char *s, const char *b) {
    const char *bol = b;
    while (bol > s && bol[-1] != '\n') bol--;
    return hg_fail("%s:%lld: binary byte 0x%02x (column %lld): not a text file", what,
                   (long long)hg_line_of(s, b), (unsigned char)*b, (long long)(b - bol + 1));
}

char *hg_read_text(const char *path, size_t max_bytes, size_t *size) {
    size_t n;
    char *s = hg_read_file(path, max_bytes, &n);
    if (s && hg_check_text(path, s, n)) {
        free(s);
        return NULL;
    }
    if (s && size) *size = n;
    return s;
}

static int by_string(const void *a, const void *b) {
    return strcmp(*(const char *const *)a, *(const char *const *)b);
}

/* Keys of each object sorted: n log n, so a header of a million keys is no CPU bomb. */
const char *hg_json_duplicate_key(const cJSON *j) {
    if (!j) return NULL;
    const char *dup = NULL;
    if (cJSON_IsObject(j)) {
        size_t n = 0;
        for (const cJSON *c = j->child; c; c = c->next) n++;
        const char **keys = malloc((n ? n : 1) * sizeof *keys);
        if (!keys) return "(out of memory)";
        n = 0;
        for (const cJSON *c = j->child; c; c = c->next) keys[n++] = c->string ? c->string : "";
        qsort(keys, n, sizeof *keys, by_string);
        for (size_t i = 1; i < n && !dup; i++)
            if (!strcmp(keys[i], keys[i - 1])) dup = keys[i];
        free(keys);
    }
    for (const cJSON *c = j->child; c && !dup; c = c->next) dup = hg_json_duplicate_key(c);
    return dup;
}

cJSON *hg_json_parse(const char *what, const char *text, size_t n) {
    if (hg_check_text(what, text, n)) return NULL;
    const char *end = NULL;
    cJSON *j = cJSON_ParseWithLengthOpts(text, n, &end, 0);
    if (!j) {
        const char *at = end && end >= text && end <= text + n ? end : text;
        int len = 0; /* the excerpt stops at the line's end: one line of message */
        while (len < 20 && at + len < text + n && at[len] != '\n' && at[len] != '\r') len++;
        hg_fail("%s:%lld: not valid JSON (near '%.*s')", what, (long long)hg_line_of(text, at), len, at);
        return NULL;
    }
    for (const char *p = end; p < text + n; p++)
        if (*p != ' ' && *p != '\t' && *p != '\n' && *p != '\r') {
            hg_fail("%s:%lld: text after the JSON value", what, (long long)hg_line_of(text, p));
            cJSON_Delete(j);
            return NULL;
        }
    const char *dup = hg_json_duplicate_key(j);
    if (dup) {
        hg_fail("%s: key \"%.80s\" appears twice in one object (readers disagree on which counts)", what, dup);
        cJSON_Delete(j);
        return NULL;
    }
    return j;
}

cJSON *hg_json_read(const char *path, size_t max_bytes) {
    size_t n;
    char *s = hg_read_file(path, max_bytes, &n);
    if (!s) return NULL;
    cJSON *j = hg_json_parse(path, s, n);
    free(s);
    return j;
}

uint64_t hg_fnv1a64_from(uint64_t h, const void *bytes, size_t n) {
    const unsigned char *b = bytes;
    for (size_t i = 0; i < n; i++) h = (h ^ b[i]) * 1099511628211ull;
    return h;
}

uint64_t hg_fnv1a64(const void *bytes, size_t n) { return hg_fnv1a64_from(14695981039346656037ull, bytes, n); }
