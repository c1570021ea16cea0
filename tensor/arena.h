/* Bump-pointer arenas with explicit ownership.
 *
 * An arena reserves one region of virtual memory up front (untouched pages cost nothing) and
 * hands out 64-byte aligned blocks from it. Memory never moves, so pointers stay valid until
 * hg_arena_reset() or hg_arena_release(); freeing everything is one call. Three uses in the engine:
 *   - persistent: parameters, their gradients, optimizer state (never reset);
 *   - per-step:   the autograd graph and intermediates (reset after every step);
 *   - scratch:    big kernel temporaries such as im2col buffers (mark ... release).
 * A loop that resets its step arena every iteration runs in constant memory; the high-water
 * mark proves it. Under AddressSanitizer each block is followed by a poisoned red zone and
 * released memory is poisoned, so overruns and use-after-reset are caught. */
#ifndef HG_ARENA_H
#define HG_ARENA_H
#include <stddef.h>

typedef struct hg_arena {
    char *base;        /* start of the reserved region */
    size_t reserved;   /* bytes reserved (virtual) */
    size_t used;       /* bytes handed out, including alignment and red zones */
    size_t high_water; /* largest `used` seen since creation */
    const char *name;  /* for error messages */
} hg_arena;

/* Reserve `reserve_bytes` of address space; returns NULL (with hg_error set) on failure. */
hg_arena *hg_arena_new(const char *name, size_t reserve_bytes);
void hg_arena_free(hg_arena *a);
/* 64-byte aligned, uninitialised block; NULL with hg_error set when the reservation is full. */
void *hg_arena_alloc(hg_arena *a, size_t bytes);
void *hg_arena_calloc(hg_arena *a, size_t bytes);
void hg_arena_reset(hg_arena *a);
size_t hg_arena_mark(const hg_arena *a);
void hg_arena_release(hg_arena *a, size_t mark);

#endif
