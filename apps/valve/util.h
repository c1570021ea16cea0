/* Small helpers of the valve commands: reading text files, time, seeds (atomic writes:
 * tensor/atomic_file.h). */
#ifndef VALVE_UTIL_H
#define VALVE_UTIL_H
#include <stddef.h>
#include <stdint.h>

/* Whole file as a NUL-terminated string (malloc'd), NULL + hg_error. */
char *valve_read_text(const char *path);
double valve_now(void);                     /* seconds, monotonic */
/* A seed for stream `stream` at position `index` of a run with master seed `seed`
 * (splitmix-style mixing: independent streams, reproducible at any index). */
uint64_t valve_seed(uint64_t seed, uint64_t stream, uint64_t index);
/* The transform file valve prep writes beside OUT: OUT without .nii[.gz] + .transform.json. */
void valve_transform_path(const char *image, char *buf, size_t n);

#endif
