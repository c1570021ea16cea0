/* safetensors reader/writer and training checkpoints (see checkpoint.h for the format). */
#include "checkpoint.h"
#include "tensor/atomic_file.h"
#include "tensor/text.h"
#include <float.h>
#include <zlib.h>
#include <cjson/cJSON.h>
#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "safetensors data is little-endian; this reader copies raw bytes"
#endif

#define MAX_HEADER ((uint64_t)100 << 20) /* as the reference implementation */
#define MAX_EXACT 9007199254740992.0      /* 2^53: JSON numbers are doubles */

static const char *const st_names[] = {"F32", "F64", "I64"};

const char *hg_st_dtype_name(hg_st_dtype dt) { return (unsigned)dt < 3 ? st_names[dt] : "?"; }
size_t hg_st_dtype_size(hg_st_dtype dt) { return dt == HG_ST_F32 ? 4 : 8; }
hg_st_dtype hg_st_from_dtype(hg_dtype dt) { return dt == HG_F64 ? HG_ST_F64 : HG_ST_F32; }

static void shape_str(int ndim, const int64_t *shape, char *buf, size_t n) {
    size_t k = (size_t)snprintf(buf, n, "(");
    for (int i = 0; i < ndim && k < n; i++)
        k += (size_t)snprintf(buf + k, n - k, i ? ", %lld" : "%lld", (long long)shape[i]);
    if (k < n) snprintf(buf + k, n - k, ")");
}

/* ---- reading ---------------------------------------------------------------------------- */

void hg_st_free(hg_st_file *f) {
    if (!f) return;
    free(f->path);
    free(f->bytes);
    free(f->tensors);
    free(f->meta);
    free(f->strings);
    free(f);
}

/* A JSON number that is an exact non-negative integer (offsets, sizes). */
static bool json_uint(const cJSON *j, uint64_t *out) {
    if (!cJSON_IsNumber(j)) return false;
    double v = j->valuedouble;
    if (!(v >= 0 && v <= MAX_EXACT) || v != floor(v)) return false;
    *out = (uint64_t)v;
    return true;
}

static int by_offset(const void *a, const void *b) {
    const hg_st_tensor *x = a, *y = b;
    if (x->begin != y->begin) return x->begin < y->begin ? -1 : 1;
    return x->end < y->end ? -1 : x->end > y->end;
}

/* Copy a decoded JSON string into the file's string block. */
static const char *keep_string(hg_st_file *f, size_t *used, const char *s) {
    size_t n = strlen(s) + 1;
    char *d = f->strings + *used;
    memcpy(d, s, n);
    *used += n;
    return d;
}

/* One header entry {"dtype", "shape", "data_offsets"} -> t. Returns 0 or -1 with a message. */
static int parse_entry(const char *path, const cJSON *e, uint64_t data_size, hg_st_tensor *t) {
    const char *name = e->string;
    if (!cJSON_IsObject(e)) return hg_fail("%s: header entry %s is not an object", path, name);
    const cJSON *dt = cJSON_GetObjectItemCaseSensitive(e, "dtype");
    const cJSON *sh = cJSON_GetObjectItemCaseSensitive(e, "shape");
    const cJSON *off = cJSON_GetObjectItemCaseSensitive(e, "data_offsets");
    if (!cJSON_IsString(dt) || !cJSON_IsArray(sh) || !cJSON_IsArray(off))
        return hg_fail("%s: tensor %s lacks a string dtype, a shape array or a data_offsets array", path, name);
    int k = 0;
    while (k < 3 && strcmp(dt->valuestring, st_names[k])) k++;
    if (k == 3) return hg_fail("%s: tensor %s has dtype %s; supported: F32, F64, I64", path, name, dt->valuestring);
    t->dtype = (hg_st_dtype)k;
    int nd = cJSON_GetArraySize(sh);
    if (nd > HG_MAX_DIMS) return hg_fail("%s: tensor %s has %d dims, at most %d supported", path, name, nd, HG_MAX_DIMS);
    t->ndim = nd;
    uint64_t numel = 1;
    for (int i = 0; i < nd; i++) {
        uint64_t d;
        if (!json_uint(cJSON_GetArrayItem(sh, i), &d))
            return hg_fail("%s: tensor %s: shape entry %d is not a non-negative integer", path, name, i);
        t->shape[i] = (int64_t)d;
        if (__builtin_mul_overflow(numel, d, &numel) || numel > (uint64_t)MAX_EXACT)
            return hg_fail("%s: tensor %s: shape too large", path, name);
    }
    t->numel = (int64_t)numel;
    uint64_t b, en;
    if (cJSON_GetArraySize(off) != 2 || !json_uint(cJSON_GetArrayItem(off, 0), &b) ||
        !json_uint(cJSON_GetArrayItem(off, 1), &en))
        return hg_fail("%s: tensor %s: data_offsets must be two non-negative integers", path, name);
    if (en < b) return hg_fail("%s: tensor %s: data_offsets [%" PRIu64 ", %" PRIu64 "] end before they begin", path, name, b, en);
    if (en > data_size)
        return hg_fail("%s: tensor %s: data_offsets [%" PRIu64 ", %" PRIu64 "] run past the %" PRIu64
                       "-byte data section (truncated file?)", path, name, b, en, data_size);
    uint64_t want = numel * hg_st_dtype_size(t->dtype);
    if (en - b != want) {
        char s[128];
        shape_str(nd, t->shape, s, sizeof s);
        return hg_fail("%s: tensor %s: %" PRIu64 " bytes at data_offsets, but %s %s needs %" PRIu64,
                       path, name, en - b, s, st_names[k], want);
    }
    t->begin = b;
    t->end = en;
    return 0;
}

/* CRC-32 (zlib's) of n bytes, in pieces zlib's uInt can take. */
static uint32_t crc_of(const void *p, size_t n) {
    uLong c = crc32(0L, Z_NULL, 0);
    for (const unsigned char *q = p; n;) {
        uInt k = n > (1u << 30) ? 1u << 30 : (uInt)n;
        c = crc32(c, q, k);
        q += k, n -= k;
    }
    return (uint32_t)c;
}

/* "crc32.<name>" metadata: each tensor's checksum, all or none (files written before the
 * checksums, or by other programs, have none and load unverified: f->checksummed false). */
static int verify_checksums(hg_st_file *f) {
    int n_crc = 0;
    for (int i = 0; i < f->n_meta; i++) {
        const char *k = f->meta[i].key, *v = f->meta[i].value;
        if (strncmp(k, HG_ST_CRC_PREFIX, strlen(HG_ST_CRC_PREFIX))) continue;
        const hg_st_tensor *t = hg_st_find(f, k + strlen(HG_ST_CRC_PREFIX));
        if (!t) return hg_fail("%s: metadata %s names no tensor of the file", f->path, k);
        char *end;
        errno = 0;
        unsigned long long want = strtoull(v, &end, 16);
        if (strlen(v) != 8 || *end || errno || want > 0xffffffffull)
            return hg_fail("%s: metadata %s \"%.20s\" is not 8 hex digits", f->path, k, v);
        uint32_t got = crc_of(t->data, (size_t)(t->end - t->begin));
        if (got != (uint32_t)want)
            return hg_fail("%s: tensor %s fails its checksum (crc32 %08llx stored, %08x computed): the file is corrupt",
                           f->path, t->name, want, got);
        n_crc++;
    }
    if (n_crc && n_crc != f->n_tensors) {
        for (int i = 0; i < f->n_tensors; i++) {
            char key[600];
            snprintf(key, sizeof key, HG_ST_CRC_PREFIX "%s", f->tensors[i].name);
            if (!hg_st_meta_get(f, key))
                return hg_fail("%s: tensor %s has no checksum (metadata %s) while %d others have one", f->path,
                               f->tensors[i].name, key, n_crc);
        }
    }
    f->checksummed = n_crc > 0;
    return 0;
}

static int parse(hg_st_file *f) {
    const char *path = f->path;
    if (f->size < 8)
        return hg_fail("%s: %zu bytes, too short for a safetensors file (8-byte header length)", path, f->size);
    uint64_t n = 0;
    for (int i = 7; i >= 0; i--) n = n << 8 | f->bytes[i];
    if (n > MAX_HEADER) return hg_fail("%s: header length %" PRIu64 " is implausible (not a safetensors file?)", path, n);
    if (n > f->size - 8)
        return hg_fail("%s: header length %" PRIu64 " exceeds the file's %zu bytes (truncated file?)", path, n, f->size);
    const char *text = (const char *)f->bytes + 8;
    size_t json_n = (size_t)n; /* the padding: spaces (ours, the reference's) or NULs */
    while (json_n && (text[json_n - 1] == ' ' || text[json_n - 1] == 0)) json_n--;
    /* strict: no binary bytes, nothing after the object, no key twice in any object (the
     * header's names, __metadata__, a tensor's fields: Python's json would take the last) */
    char what[4200];
    snprintf(what, sizeof what, "%s: header", path);
    cJSON *h = hg_json_parse(what, text, json_n);
    if (!h) return -1;
    int rc = -1;
    if (!cJSON_IsObject(h)) { hg_fail("%s: header is not a JSON object", path); goto done; }
    int count = cJSON_GetArraySize(h);
    f->tensors = calloc((size_t)count + 1, sizeof *f->tensors);
    f->meta = NULL;
    f->strings = malloc((size_t)n + 1); /* decoded strings are never longer than their JSON */
    if (!f->tensors || !f->strings) { hg_fail("%s: out of memory", path); goto done; }
    size_t used = 0;
    uint64_t data_size = f->size - 8 - n;
    const unsigned char *data = f->bytes + 8 + n;
    for (const cJSON *e = h->child; e; e = e->next) {
        if (!strcmp(e->string, "__metadata__")) {
            if (!cJSON_IsObject(e)) { hg_fail("%s: __metadata__ is not an object", path); goto done; }
            int m = cJSON_GetArraySize(e);
            f->meta = calloc((size_t)m + 1, sizeof *f->meta);
            if (!f->meta) { hg_fail("%s: out of memory", path); goto done; }
            for (const cJSON *kv = e->child; kv; kv = kv->next) {
                if (!cJSON_IsString(kv)) { hg_fail("%s: metadata value of %s is not a string", path, kv->string); goto done; }
                f->meta[f->n_meta].key = keep_string(f, &used, kv->string);
                f->meta[f->n_meta].value = keep_string(f, &used, kv->valuestring);
                f->n_meta++;
            }
            continue;
        }
        hg_st_tensor *t = &f->tensors[f->n_tensors];
        if (parse_entry(path, e, data_size, t)) goto done;
        t->name = keep_string(f, &used, e->string);
        t->data = data + t->begin;
        f->n_tensors++;
    }
    /* The data section is the tensors back to back: sorted by offset, each starts where the
     * previous ends and the last ends at the end of the file. */
    qsort(f->tensors, (size_t)f->n_tensors, sizeof *f->tensors, by_offset);
    uint64_t at = 0;
    for (int i = 0; i < f->n_tensors; i++) {
        const hg_st_tensor *t = &f->tensors[i];
        if (t->begin < at) {
            hg_fail("%s: tensors %s and %s overlap in the data section", path, f->tensors[i - 1].name, t->name);
            goto done;
        }
        if (t->begin > at) {
            hg_fail("%s: %" PRIu64 " bytes before tensor %s belong to no tensor", path, t->begin - at, t->name);
            goto done;
        }
        at = t->end;
    }
    if (at != data_size) {
        hg_fail("%s: data section has %" PRIu64 " bytes but its tensors cover %" PRIu64, path, data_size, at);
        goto done;
    }
    if (verify_checksums(f)) goto done;
    rc = 0;
done:
    cJSON_Delete(h);
    return rc;
}

hg_st_file *hg_st_read(const char *path) {
    hg_st_file *f = calloc(1, sizeof *f);
    if (!f || !(f->path = strdup(path))) { free(f); hg_fail("%s: out of memory", path); return NULL; }
    if (!(f->bytes = (unsigned char *)hg_read_file(path, SIZE_MAX, &f->size))) {
        hg_st_free(f);
        return NULL;
    }
    if (parse(f)) { hg_st_free(f); return NULL; }
    return f;
}

const hg_st_tensor *hg_st_find(const hg_st_file *f, const char *name) {
    for (int i = 0; i < f->n_tensors; i++)
        if (!strcmp(f->tensors[i].name, name)) return &f->tensors[i];
    return NULL;
}

const char *hg_st_meta_get(const hg_st_file *f, const char *key) {
    for (int i = 0; i < f->n_meta; i++)
        if (!strcmp(f->meta[i].key, key)) return f->meta[i].value;
    return NULL;
}

int hg_st_copy_to(const hg_st_file *f, const hg_st_tensor *t, void *dst, hg_st_dtype as) {
    if (t->dtype == as) {
        memcpy(dst, t->data, (size_t)(t->end - t->begin));
        return 0;
    }
    const unsigned char *src = t->data;
    if (t->dtype == HG_ST_F32 && as == HG_ST_F64) {
        for (int64_t i = 0; i < t->numel; i++) {
            float v;
            memcpy(&v, src + 4 * i, 4);
            ((double *)dst)[i] = v;
        }
        return 0;
    }
    if (t->dtype == HG_ST_F64 && as == HG_ST_F32) {
        for (int64_t i = 0; i < t->numel; i++) {
            double v;
            memcpy(&v, src + 8 * i, 8);
            ((float *)dst)[i] = (float)v;
        }
        return 0;
    }
    return hg_fail("%s: tensor %s is %s, cannot convert it to %s", f->path, t->name,
                   hg_st_dtype_name(t->dtype), hg_st_dtype_name(as));
}

/* ---- writing ---------------------------------------------------------------------------- */

typedef struct st_entry {
    char *name;
    hg_st_dtype dtype;
    int ndim;
    int64_t shape[HG_MAX_DIMS];
    size_t bytes;
    const void *data;
} st_entry;

struct hg_st_writer {
    st_entry *t;
    int n, cap;
    char **keys, **values;
    int n_meta, cap_meta;
};

hg_st_writer *hg_st_writer_new(void) {
    hg_st_writer *w = calloc(1, sizeof *w);
    if (!w) hg_fail("safetensors writer: out of memory");
    return w;
}

void hg_st_writer_free(hg_st_writer *w) {
    if (!w) return;
    for (int i = 0; i < w->n; i++) free(w->t[i].name);
    for (int i = 0; i < w->n_meta; i++) { free(w->keys[i]); free(w->values[i]); }
    free(w->t);
    free(w->keys);
    free(w->values);
    free(w);
}

int hg_st_add(hg_st_writer *w, const char *name, hg_st_dtype dt, int ndim, const int64_t *shape,
              const void *data) {
    if ((unsigned)dt > HG_ST_I64) return hg_fail("safetensors writer: %s: unknown dtype %d", name, (int)dt);
    if (ndim < 0 || ndim > HG_MAX_DIMS) return hg_fail("safetensors writer: %s: %d dims", name, ndim);
    if (!strcmp(name, "__metadata__")) return hg_fail("safetensors writer: __metadata__ is not a tensor name");
    for (int i = 0; i < w->n; i++)
        if (!strcmp(w->t[i].name, name)) return hg_fail("safetensors writer: tensor %s added twice", name);
    if (w->n == w->cap) {
        int cap = w->cap ? 2 * w->cap : 64;
        st_entry *t = realloc(w->t, sizeof *t * (size_t)cap);
        if (!t) return hg_fail("safetensors writer: out of memory");
        w->t = t;
        w->cap = cap;
    }
    st_entry *e = &w->t[w->n];
    *e = (st_entry){.name = strdup(name), .dtype = dt, .ndim = ndim, .data = data};
    if (!e->name) return hg_fail("safetensors writer: out of memory");
    uint64_t numel = 1;
    for (int i = 0; i < ndim; i++) {
        if (shape[i] < 0) { free(e->name); return hg_fail("safetensors writer: %s: negative size", name); }
        e->shape[i] = shape[i];
        if (__builtin_mul_overflow(numel, (uint64_t)shape[i], &numel) || numel > (uint64_t)MAX_EXACT) {
            free(e->name);
            return hg_fail("safetensors writer: %s: shape too large", name);
        }
    }
    e->bytes = (size_t)(numel * hg_st_dtype_size(dt));
    w->n++;
    return 0;
}

int hg_st_add_meta(hg_st_writer *w, const char *key, const char *value) {
    if (!strncmp(key, HG_ST_CRC_PREFIX, strlen(HG_ST_CRC_PREFIX)))
        return hg_fail("safetensors writer: metadata key %s is reserved for the checksums", key);
    for (int i = 0; i < w->n_meta; i++)
        if (!strcmp(w->keys[i], key)) return hg_fail("safetensors writer: metadata key %s added twice", key);
    if (w->n_meta == w->cap_meta) {
        int cap = w->cap_meta ? 2 * w->cap_meta : 16;
        char **k = realloc(w->keys, sizeof *k * (size_t)cap);
        if (!k) return hg_fail("safetensors writer: out of memory");
        w->keys = k;
        char **v = realloc(w->values, sizeof *v * (size_t)cap);
        if (!v) return hg_fail("safetensors writer: out of memory");
        w->values = v;
        w->cap_meta = cap;
    }
    char *k = strdup(key), *v = strdup(value);
    if (!k || !v) { free(k); free(v); return hg_fail("safetensors writer: out of memory"); }
    w->keys[w->n_meta] = k;
    w->values[w->n_meta] = v;
    w->n_meta++;
    return 0;
}

/* The JSON header, padded with spaces to a multiple of 8 bytes. malloc'd; *len its length. */
static char *build_header(const hg_st_writer *w, size_t *len) {
    cJSON *h = cJSON_CreateObject();
    bool ok = h != NULL;
    if (ok && (w->n_meta || w->n)) {
        cJSON *m = cJSON_AddObjectToObject(h, "__metadata__");
        ok = m != NULL;
        for (int i = 0; ok && i < w->n_meta; i++) ok = cJSON_AddStringToObject(m, w->keys[i], w->values[i]) != NULL;
        /* each tensor's CRC-32, verified by hg_st_read (Python: zlib.crc32 of its bytes) */
        for (int i = 0; ok && i < w->n; i++) {
            char key[600], crc[12];
            snprintf(key, sizeof key, HG_ST_CRC_PREFIX "%s", w->t[i].name);
            snprintf(crc, sizeof crc, "%08x", w->t[i].bytes ? crc_of(w->t[i].data, w->t[i].bytes) : 0u);
            ok = cJSON_AddStringToObject(m, key, crc) != NULL;
        }
    }
    uint64_t at = 0;
    for (int i = 0; ok && i < w->n; i++) {
        const st_entry *e = &w->t[i];
        cJSON *o = cJSON_AddObjectToObject(h, e->name);
        cJSON *shape = o ? cJSON_AddArrayToObject(o, "shape") : NULL;
        cJSON *off = shape ? cJSON_AddArrayToObject(o, "data_offsets") : NULL;
        ok = off && cJSON_AddStringToObject(o, "dtype", st_names[e->dtype]);
        for (int d = 0; ok && d < e->ndim; d++) ok = cJSON_AddItemToArray(shape, cJSON_CreateNumber((double)e->shape[d]));
        ok = ok && cJSON_AddItemToArray(off, cJSON_CreateNumber((double)at)) &&
             cJSON_AddItemToArray(off, cJSON_CreateNumber((double)(at + e->bytes)));
        at += e->bytes;
    }
    char *text = ok ? cJSON_PrintUnformatted(h) : NULL;
    cJSON_Delete(h);
    if (!text) return NULL;
    size_t n = strlen(text), padded = (n + 7) / 8 * 8;
    char *out = malloc(padded + 1);
    if (out) {
        memcpy(out, text, n);
        memset(out + n, ' ', padded - n);
        out[padded] = 0;
        *len = padded;
    }
    cJSON_free(text);
    return out;
}

/* fsync the directory holding `path`, so the rename itself is durable. */
static void sync_parent_dir(const char *path) {
    char dir[4096];
    const char *slash = strrchr(path, '/');
    if (!slash) snprintf(dir, sizeof dir, ".");
    else snprintf(dir, sizeof dir, "%.*s", (int)(slash - path) > 0 ? (int)(slash - path) : 1, path);
    int fd = open(dir, O_RDONLY | O_DIRECTORY);
    if (fd >= 0) {
        fsync(fd);
        close(fd);
    }
}

/* Through the engine's atomic file (tensor/atomic_file.h): "<path>.tmp", fsync, rename. */
int hg_st_write(const hg_st_writer *w, const char *path) {
    size_t hlen = 0;
    char *header = build_header(w, &hlen);
    if (!header) return hg_fail("%s: cannot build the safetensors header (out of memory)", path);
    hg_afile af;
    if (!hg_afile_open(&af, path, "wb")) {
        free(header);
        return -1;
    }
    unsigned char len8[8];
    for (int i = 0; i < 8; i++) len8[i] = (unsigned char)((uint64_t)hlen >> (8 * i));
    bool ok = fwrite(len8, 1, 8, af.f) == 8 && fwrite(header, 1, hlen, af.f) == hlen;
    for (int i = 0; ok && i < w->n; i++) ok = !w->t[i].bytes || fwrite(w->t[i].data, 1, w->t[i].bytes, af.f) == w->t[i].bytes;
    free(header);
    if (!ok) {
        int err = errno;
        hg_afile_abort(&af);
        return hg_fail("%s: cannot write %s: %s (the previous file, if any, is left as it was)", path,
                       af.tmp, strerror(err ? err : EIO));
    }
    if (hg_afile_commit(&af)) return -1;
    sync_parent_dir(path); /* make the rename itself durable */
    return 0;
}

/* ---- training checkpoints ----------------------------------------------------------------- */

void hg_rng_format(const hg_rng *r, char buf[68]) {
    snprintf(buf, 68, "%016" PRIx64 " %016" PRIx64 " %016" PRIx64 " %016" PRIx64, r->s[0], r->s[1], r->s[2], r->s[3]);
}

int hg_rng_parse(const char *s, hg_rng *r) {
    hg_rng t;
    const char *p = s;
    for (int i = 0; i < 4; i++) {
        char *end;
        while (*p == ' ') p++;
        errno = 0;
        t.s[i] = strtoull(p, &end, 16);
        if (end == p || end - p > 16 || errno) return hg_fail("rng state \"%.80s\": expected four hex words", s);
        p = end;
    }
    while (*p == ' ') p++;
    if (*p) return hg_fail("rng state \"%.80s\": trailing characters", s);
    if (!(t.s[0] | t.s[1] | t.s[2] | t.s[3])) return hg_fail("rng state is all zero (invalid for xoshiro)");
    *r = t;
    return 0;
}

static bool reserved_key(const char *k) {
    return !strcmp(k, "format") || !strcmp(k, "config") || !strcmp(k, "rng") || !strncmp(k, "adam.", 5);
}

static int add_double_meta(hg_st_writer *w, const char *key, double v) {
    char buf[40];
    snprintf(buf, sizeof buf, "%.17g", v);
    return hg_st_add_meta(w, key, buf);
}

int hg_checkpoint_save(const char *path, const hg_checkpoint *ck) {
    if (!ck || !ck->params) return hg_fail("%s: checkpoint has no parameter store", path);
    const hg_params *p = ck->params;
    const hg_adam *o = ck->adam;
    if (o && o->params != p) return hg_fail("%s: the optimizer is over another parameter store", path);
    if (o && (!o->m || !o->v)) return hg_fail("%s: the optimizer has no moment buffers", path);
    if (o && o->numel != p->numel)
        return hg_fail("%s: the optimizer's state covers %lld elements, the parameters %lld", path,
                       (long long)o->numel, (long long)p->numel);
    hg_st_writer *w = hg_st_writer_new();
    if (!w) return -1;
    hg_st_dtype dt = hg_st_from_dtype(p->dtype);
    size_t es = hg_dtype_size(p->dtype);
    int rc = -1;
    char name[512];
    for (int i = 0; i < p->n; i++) {
        const hg_tensor *v = p->items[i].value;
        if (hg_st_add(w, p->items[i].name, dt, v->ndim, v->shape, v->data)) goto done;
    }
    for (int i = 0; o && i < p->n; i++) {
        const hg_param *it = &p->items[i];
        const hg_tensor *v = it->value;
        snprintf(name, sizeof name, "adam.m.%s", it->name);
        if (hg_st_add(w, name, dt, v->ndim, v->shape, (const char *)o->m + (size_t)it->offset * es)) goto done;
        snprintf(name, sizeof name, "adam.v.%s", it->name);
        if (hg_st_add(w, name, dt, v->ndim, v->shape, (const char *)o->v + (size_t)it->offset * es)) goto done;
    }
    if (hg_st_add_meta(w, "format", "hexgrad-checkpoint-1")) goto done;
    if (ck->config && hg_st_add_meta(w, "config", ck->config)) goto done;
    if (ck->rng) {
        char buf[68];
        hg_rng_format(ck->rng, buf);
        if (hg_st_add_meta(w, "rng", buf)) goto done;
    }
    if (o) {
        char buf[32];
        snprintf(buf, sizeof buf, "%lld", (long long)o->step);
        if (hg_st_add_meta(w, "adam.step", buf) || add_double_meta(w, "adam.lr", o->lr) ||
            add_double_meta(w, "adam.beta1", o->beta1) || add_double_meta(w, "adam.beta2", o->beta2) ||
            add_double_meta(w, "adam.eps", o->eps) || add_double_meta(w, "adam.weight_decay", o->weight_decay))
            goto done;
    }
    for (int i = 0; i < ck->n_meta; i++) {
        if (reserved_key(ck->meta[i].key)) {
            hg_fail("%s: metadata key %s is reserved for the checkpoint itself", path, ck->meta[i].key);
            goto done;
        }
        if (hg_st_add_meta(w, ck->meta[i].key, ck->meta[i].value)) goto done;
    }
    rc = hg_st_write(w, path);
done:
    if (rc && !strstr(hg_error(), path)) {
        char msg[900];
        snprintf(msg, sizeof msg, "%s", hg_error());
        hg_fail("%s: %s", path, msg);
    }
    hg_st_writer_free(w);
    return rc;
}

/* Every element of t finite, and within float32's range when it is loaded as F32 (a float64
 * 1e300 would become Inf); >= 0 when t holds Adam's second moments (their square root is taken). */
static int check_values(const hg_st_file *f, const hg_st_tensor *t, hg_st_dtype as, bool non_negative) {
    if (t->dtype == HG_ST_I64) return 0;
    const unsigned char *src = t->data;
    for (int64_t i = 0; i < t->numel; i++) {
        double v;
        if (t->dtype == HG_ST_F32) {
            float x;
            memcpy(&x, src + 4 * i, 4);
            v = x;
        } else {
            memcpy(&v, src + 8 * i, 8);
        }
        if (!isfinite(v)) return hg_fail("%s: tensor %s: element %lld is %g", f->path, t->name, (long long)i, v);
        if (as == HG_ST_F32 && fabs(v) > FLT_MAX)
            return hg_fail("%s: tensor %s: element %lld is %g, beyond the float32 range of the model", f->path,
                           t->name, (long long)i, v);
        if (non_negative && v < 0)
            return hg_fail("%s: tensor %s: element %lld is %g; second moments are >= 0", f->path, t->name,
                           (long long)i, v);
    }
    return 0;
}

int hg_st_meta_i64(const hg_st_file *f, const char *key, int64_t lo, int64_t hi, int64_t *out) {
    const char *s = hg_st_meta_get(f, key);
    if (!s) return hg_fail("%s: no metadata %s", f->path, key);
    char *end;
    errno = 0;
    long long v = strtoll(s, &end, 10);
    if (end == s || *end || (errno && errno != ERANGE) || s[0] == ' ' || s[0] == '+')
        return hg_fail("%s: metadata %s \"%.40s\" is not an integer", f->path, key, s);
    if (errno == ERANGE)
        return hg_fail("%s: metadata %s %.40s is out of range [%lld, %lld]", f->path, key, s, (long long)lo,
                       (long long)hi);
    if (v < lo || v > hi)
        return hg_fail("%s: metadata %s %lld is out of range [%lld, %lld]", f->path, key, v, (long long)lo,
                       (long long)hi);
    *out = v;
    return 0;
}

int hg_st_meta_f64(const hg_st_file *f, const char *key, double lo, double hi, double *out) {
    const char *s = hg_st_meta_get(f, key);
    if (!s) return hg_fail("%s: no metadata %s", f->path, key);
    char *end;
    double v = strtod(s, &end);
    if (end == s || *end || isspace((unsigned char)s[0]) || isnan(v))
        return hg_fail("%s: metadata %s \"%.40s\" is not a number", f->path, key, s);
    if (!(v >= lo && v <= hi))
        return hg_fail("%s: metadata %s %g is out of range [%g, %g]", f->path, key, v, lo, hi);
    *out = v;
    return 0;
}

/* The list of what differs between a file and a model, kept to the message buffer's size. */
typedef struct problems {
    char text[760];
    size_t len;
    int n, shown;
} problems;

static void HG_PRINTF(2, 3) problem(problems *pr, const char *fmt, ...) {
    char item[300];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(item, sizeof item, fmt, ap);
    va_end(ap);
    pr->n++;
    size_t need = strlen(item) + 2;
    if (pr->len + need + 32 >= sizeof pr->text) return; /* counted, not shown */
    pr->len += (size_t)snprintf(pr->text + pr->len, sizeof pr->text - pr->len, "%s%s", pr->shown ? "; " : "", item);
    pr->shown++;
}

/* Does file tensor t fit model tensor v? Records a problem if not. */
static bool fits(problems *pr, const hg_st_tensor *t, const hg_tensor *v, const char *name, unsigned flags) {
    bool ok = true;
    if (t->ndim != v->ndim || memcmp(t->shape, v->shape, sizeof(int64_t) * (size_t)v->ndim)) {
        char a[128], b[128];
        shape_str(t->ndim, t->shape, a, sizeof a);
        shape_str(v->ndim, v->shape, b, sizeof b);
        problem(pr, "%s: shape %s in file vs %s in model", name, a, b);
        ok = false;
    }
    hg_st_dtype want = hg_st_from_dtype(v->dtype);
    bool castable = (flags & HG_CKPT_CAST) && t->dtype != HG_ST_I64;
    if (t->dtype != want && !castable) {
        problem(pr, "%s: dtype %s in file vs %s in model%s", name, hg_st_dtype_name(t->dtype),
                hg_st_dtype_name(want), t->dtype != HG_ST_I64 ? " (HG_CKPT_CAST converts)" : "");
        ok = false;
    }
    return ok;
}

int hg_checkpoint_load(const char *path, hg_checkpoint *ck, unsigned flags, char **config_out) {
    if (config_out) *config_out = NULL;
    if (!ck || !ck->params) return hg_fail("%s: checkpoint has no parameter store to load into", path);
    hg_params *p = ck->params;
    hg_adam *o = ck->adam;
    if (o && o->params != p) return hg_fail("%s: the optimizer is over another parameter store", path);
    if (o && (!o->m || !o->v)) return hg_fail("%s: the optimizer has no moment buffers", path);
    if (o && o->numel != p->numel)
        return hg_fail("%s: the optimizer's state covers %lld elements, the parameters %lld", path,
                       (long long)o->numel, (long long)p->numel);
    hg_st_file *f = hg_st_read(path);
    if (!f) return -1;
    problems pr = {.len = 0};
    char name[512];
    /* Match every file tensor to a model slot (NULL = none). */
    const hg_st_tensor **vals = calloc((size_t)p->n * 4 + 1, sizeof *vals);
    const hg_st_tensor **ms = vals + p->n, **vs = vals + 2 * p->n, **found = vals + 3 * p->n;
    int rc = -1;
    if (!vals) { hg_fail("%s: out of memory", path); goto done; }
    char legacy[400];
    for (int i = 0; i < p->n; i++) {
        const hg_param *it = &p->items[i];
        const char *stored = it->name; /* its name in the file */
        const hg_st_tensor *t = hg_st_find(f, stored);
        if (!t && ck->legacy_name && ck->legacy_name(it->name, legacy, sizeof legacy) &&
            (t = hg_st_find(f, legacy)))
            stored = legacy;
        found[i] = t;
        if (!t) {
            if (!(flags & HG_CKPT_ALLOW_MISSING)) problem(&pr, "missing %s", it->name);
        } else if (fits(&pr, t, it->value, it->name, flags))
            vals[i] = t;
        for (int mv = 0; o && mv < 2; mv++) {
            snprintf(name, sizeof name, "adam.%c.%s", mv ? 'v' : 'm', stored);
            const hg_st_tensor *s = hg_st_find(f, name);
            if (!s) {
                if (!(flags & HG_CKPT_ALLOW_MISSING)) problem(&pr, "missing %s", name);
            } else if (fits(&pr, s, it->value, name, flags))
                (mv ? vs : ms)[i] = s;
        }
    }
    for (int k = 0; k < f->n_tensors && !(flags & HG_CKPT_ALLOW_UNEXPECTED); k++) {
        const char *nm = f->tensors[k].name;
        bool is_state = !strncmp(nm, "adam.m.", 7) || !strncmp(nm, "adam.v.", 7);
        if (is_state && !o) continue; /* optimizer state not asked for */
        bool loaded = false; /* under an older name */
        for (int i = 0; i < p->n && !loaded; i++)
            loaded = found[i] && !strcmp(found[i]->name, is_state ? nm + 7 : nm);
        if (!loaded && !hg_params_find(p, is_state ? nm + 7 : nm)) problem(&pr, "unexpected %s", nm);
    }
    int64_t step = 0;
    if (o) {
        const char *s = hg_st_meta_get(f, "adam.step");
        if (!s) problem(&pr, "no optimizer state (metadata adam.step)");
        else if (hg_st_meta_i64(f, "adam.step", 0, HG_ST_MAX_COUNT, &step)) goto done;
    }
    hg_rng rng_state = {{0}};
    if (ck->rng) {
        const char *s = hg_st_meta_get(f, "rng");
        if (!s) problem(&pr, "no generator state (metadata rng)");
        else if (hg_rng_parse(s, &rng_state)) problem(&pr, "%s", hg_error());
    }
    if (pr.n) {
        hg_fail("%s does not match the model (%d problem%s): %s%s", path, pr.n, pr.n > 1 ? "s" : "",
                pr.text, pr.shown < pr.n ? "; ..." : "");
        goto done;
    }
    /* Everything fits; the values must be usable (a NaN weight would otherwise surface
     * steps later, naming no file): finite in the model's dtype, second moments >= 0. */
    hg_st_dtype as = hg_st_from_dtype(p->dtype);
    for (int i = 0; i < p->n; i++)
        if ((vals[i] && check_values(f, vals[i], as, false)) || (ms[i] && check_values(f, ms[i], as, false)) ||
            (vs[i] && check_values(f, vs[i], as, true)))
            goto done;
    /* Copy. */
    size_t es = hg_dtype_size(p->dtype);
    for (int i = 0; i < p->n; i++) {
        const hg_param *it = &p->items[i];
        if (vals[i] && hg_st_copy_to(f, vals[i], it->value->data, as)) goto done;
        if (ms[i] && hg_st_copy_to(f, ms[i], (char *)o->m + (size_t)it->offset * es, as)) goto done;
        if (vs[i] && hg_st_copy_to(f, vs[i], (char *)o->v + (size_t)it->offset * es, as)) goto done;
    }
    if (o) o->step = step;
    if (ck->rng) *ck->rng = rng_state;
    if (config_out) {
        const char *cfg = hg_st_meta_get(f, "config");
        if (cfg && !(*config_out = strdup(cfg))) { hg_fail("%s: out of memory", path); goto done; }
    }
    rc = 0;
done:
    free(vals);
    hg_st_free(f);
    return rc;
}
