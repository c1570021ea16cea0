/* A training run's folder: its lock, and what a resumed run must agree with.
 *
 * Lock: RUN/lock, held with flock() for the whole run (released by the kernel when the process
 * ends, however it ends); it holds the holder's pid, start time and host, so a second run on
 * the same folder says who has it. A resumed run must agree with the run it continues: the
 * configuration stored in RUN/last.safetensors, RUN/config.json and the flags given, and the
 * data set (the hash of its manifest.json, stored in every checkpoint). */
#ifndef VALVE_RUNDIR_H
#define VALVE_RUNDIR_H
#include <stdbool.h>
#include <stddef.h>
#include "apps/valve/config.h"

typedef struct valve_runlock {
    int fd;                /* -1: not held */
    bool created;          /* the folder did not exist before */
    char dir[4096];
} valve_runlock;

/* Create dir (mkdir -p) if needed and take its lock; -1 + hg_error naming the holder when
 * another process has it. */
int valve_runlock_take(valve_runlock *l, const char *dir);
/* Release. `failed`: a folder this run created and left holding nothing but the lock is
 * removed again (a failed run leaves no empty folder behind). */
void valve_runlock_release(valve_runlock *l, bool failed);

/* The first setting in which a and b differ: 1 with its name and both values (JSON text),
 * 0 when they are the same, -1 when out of memory. */
int valve_config_diff(const valve_config *a, const valve_config *b, char *key, size_t nk, char *va, char *vb,
                      size_t nv);
/* "fnv1a64:<16 hex digits>" of DIR/manifest.json's bytes. 0 or -1 (hg_error names the file). */
int valve_manifest_hash(const char *dir, char out[32]);

#endif
