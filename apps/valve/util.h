/* Small helpers of the valve commands: reading text files, time, seeds (atomic writes:
 * tensor/atomic_file.h). */
#ifndef VALVE_UTIL_H
#define VALVE_UTIL_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* Whole file as a NUL-terminated string (malloc'd), NULL + hg_error. */
char *valve_read_text(const char *path);
double valve_now(void);                     /* seconds, monotonic */
/* A seed for stream `stream` at position `index` of a run with master seed `seed`: the
 * trainer's (hg_train_seed, nn/trainer.h), so the app's streams are the training run's. */
uint64_t valve_seed(uint64_t seed, uint64_t stream, uint64_t index);
/* The transform file valve prep writes beside OUT: OUT without .nii[.gz] + .transform.json. */
void valve_transform_path(const char *image, char *buf, size_t n);

/* A command's outputs as one set (tensor/atomic_file.h): begin creates the output folder dir
 * when missing (NULL: none to create; the command writes beside its inputs' paths) and opens an
 * output set; end with ok commits it (every file renamed into place at once), without ok
 * removes every temporary and the folders begin created, so a failed command leaves nothing.
 * end returns 0 or -1 (hg_error). */
typedef struct valve_outputs { char dir[4096]; size_t created; bool open; } valve_outputs;
int valve_outputs_begin(valve_outputs *o, const char *dir);
int valve_outputs_end(valve_outputs *o, bool ok);

/* One CSV field (RFC 4180): as it is, or in double quotes (quotes doubled) when it holds a
 * comma, a quote, a line break or begins or ends with a space. */
void valve_csv_field(FILE *f, const char *s);

#endif
