/* What a resumed valve run must agree with, beyond what the trainer checks (nn/trainer.h: the
 * run folder's lock, the checkpoint's step and settings): the flags given against the stored
 * configuration, and the data set (the hash of its manifest.json, stored in every checkpoint). */
#ifndef VALVE_RUNDIR_H
#define VALVE_RUNDIR_H
#include <stdbool.h>
#include <stddef.h>
#include "apps/valve/config.h"

/* The first setting in which a and b differ: 1 with its name and both values (JSON text),
 * 0 when they are the same, -1 when out of memory. */
int valve_config_diff(const valve_config *a, const valve_config *b, char *key, size_t nk, char *va, char *vb,
                      size_t nv);
/* "fnv1a64:<16 hex digits>" of DIR/manifest.json's bytes, and in legacy the value that runs
 * made before the fix of its offset basis (a digit short: 1469598103934665603) recorded, so
 * that they still resume. 0 or -1 (hg_error names the file). */
int valve_manifest_hash(const char *dir, char out[32], char legacy[32]);

#endif
