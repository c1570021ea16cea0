#include "arena.h"
#include "error.h"
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

#if defined(__SANITIZE_ADDRESS__)
#include <sanitizer/asan_interface.h>
#define REDZONE 64
#define POISON(p, n) ASAN_POISON_MEMORY_REGION((p), (n))
#define UNPOISON(p, n) ASAN_UNPOISON_MEMORY_REGION((p), (n))
#else
#define REDZONE 0
#define POISON(p, n) ((void)(p), (void)(n))
#define UNPOISON(p, n) ((void)(p), (void)(n))
#endif

enum { ALIGN = 64 };

hg_arena *hg_arena_new(const char *name, size_t reserve_bytes) {
    hg_arena *a = calloc(1, sizeof *a);
    if (!a) { hg_fail("arena %s: out of memory", name); return NULL; }
    reserve_bytes = (reserve_bytes + 4095) & ~(size_t)4095;
    void *p = mmap(NULL, reserve_bytes, PROT_READ | PROT_WRITE,
                   MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
    if (p == MAP_FAILED) {
        free(a);
        hg_fail("arena %s: cannot reserve %zu bytes of address space", name, reserve_bytes);
        return NULL;
    }
    a->base = p;
    a->reserved = reserve_bytes;
    a->name = name;
    /* Nothing is poisoned up front (that would cost shadow memory for the whole reservation):
     * each block is followed by a poisoned red zone, and released memory is poisoned. */
    return a;
}

void hg_arena_free(hg_arena *a) {
    if (!a) return;
    UNPOISON(a->base, a->reserved);
    munmap(a->base, a->reserved);
    free(a);
}

void *hg_arena_alloc(hg_arena *a, size_t bytes) {
    size_t start = (a->used + ALIGN - 1) & ~(size_t)(ALIGN - 1);
    size_t need = bytes ? bytes : 1;
    if (start > a->reserved || need + REDZONE > a->reserved - start) {
        hg_fail("arena %s: %zu more bytes do not fit in its %zu-byte reservation (%zu used)",
                a->name, bytes, a->reserved, a->used);
        return NULL;
    }
    a->used = start + need + REDZONE;
    if (a->used > a->high_water) a->high_water = a->used;
    UNPOISON(a->base + start, need);
    POISON(a->base + start + need, REDZONE);
    return a->base + start;
}

void *hg_arena_calloc(hg_arena *a, size_t bytes) {
    void *p = hg_arena_alloc(a, bytes);
    if (p) memset(p, 0, bytes);
    return p;
}

size_t hg_arena_mark(const hg_arena *a) { return a->used; }

void hg_arena_release(hg_arena *a, size_t mark) {
    if (mark >= a->used) return;
    POISON(a->base + mark, a->used - mark);
    a->used = mark;
}

void hg_arena_reset(hg_arena *a) { hg_arena_release(a, 0); }
