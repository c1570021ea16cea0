/* A generic trainer: Adam over a flat parameter store (tensor/params.h), driven by a per-sample
 * loss callback, with a run folder, bit-exact resume and data parallelism through a hook.
 *
 * A step is one global batch of G = global_batch samples and one Adam update with the mean of
 * their gradients. An epoch is the n_samples samples in the order shuffled from
 * (seed, HG_STREAM_ORDER, epoch), cut into ceil(n / G) consecutive batches (the last one may
 * be smaller; its mean is over the samples it has). Sample j of epoch e has the global number
 * k = e n + j, and its random stream is seeded from (seed, HG_STREAM_SAMPLE, k); validation
 * item i's from (seed, HG_STREAM_VAL, i). So a run is a pure function of its options and a
 * checkpoint needs only the weights, Adam's state and the step count to continue bit for bit.
 *
 * Gradients: each sample's loss is built in the context's per-step arena, its gradient added
 * to params->grad (each sample computed alone, then added in order), the context reset. With
 * a communicator of N processes, rank r takes the batch's samples r, r + N, ..., one
 * allreduce sums the ranks' sums of the flat gradient, and every rank divides by the batch
 * size and takes the same Adam step: the ranks stay in lockstep, and the result depends on N
 * only through the order of the floating-point sums. Rank 0 alone writes the run folder; the
 * ranks agree after every phase that can fail, so an error on one stops all of them with its
 * message; a failed collective ends the job (comm->abort).
 *
 * The run folder (all written atomically, except the append-only logs):
 *   lock               held with flock() while the run lasts (pid, start time, host inside);
 *                      a second run on the folder is refused naming the holder
 *   config.json        the caller's settings (config_json), also stored in every checkpoint
 *   last.safetensors   parameters + Adam state, every checkpoint_every steps (0: each epoch)
 *   best.safetensors   parameters of the best validation value so far
 *   log.csv            one row per step: step,epoch[,<name_column>],loss,<columns>,seconds
 *   val.csv            one row per validation: step,epoch,<val_column>,best
 * Checkpoint metadata: "step", "best_val", "best_step", then the caller's pairs (meta).
 * A new run refuses a folder holding a checkpoint; a resumed one continues from
 * last.safetensors if its step agrees with Adam's, config.json and the settings given agree
 * with the checkpoint's config (except the keys in may_change), the learning rate of every
 * step taken is the same (schedule_of), and the caller's check_resume accepts the file; logs
 * are cut back to the steps taken. Every refusal is one line naming the file and what differs. */
#ifndef HG_TRAINER_H
#define HG_TRAINER_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include "../tensor/tensor.h"
#include "../tensor/params.h"
#include "../tensor/rng.h"
#include "checkpoint.h"

/* The streams of a run's seeds. */
enum { HG_STREAM_INIT = 1, HG_STREAM_ORDER = 2, HG_STREAM_SAMPLE = 3, HG_STREAM_VAL = 4 };
/* A seed for stream `stream` at position `index` of a run with master seed `seed`
 * (splitmix-style mixing: independent streams, reproducible at any index). */
uint64_t hg_train_seed(uint64_t seed, uint64_t stream, uint64_t index);

/* The learning rate: lr, times drop_factor from step drop_step on (0: never), as PyTorch's
 * MultiStepLR(milestones=[drop_step], gamma=drop_factor). */
typedef struct hg_lr_schedule {
    double lr;
    int64_t drop_step;
    double drop_factor;
} hg_lr_schedule;
double hg_lr_at(const hg_lr_schedule *s, int64_t step);          /* step 0-based */
/* Whether a and b give the same rate to each of steps 0 .. steps-1. */
bool hg_lr_same(const hg_lr_schedule *a, const hg_lr_schedule *b, int64_t steps);

/* The processes of a data-parallel job (e.g. over MPI). Every function returns 0, or -1 with
 * hg_error set; a -1 ends the job (abort). NULL in hg_train_opts: one process. */
typedef struct hg_train_comm {
    int rank, size;
    /* sum of n elements (HG_F32 or HG_F64) over the ranks into out on every rank (in == out:
     * in place); the trainer sums its loss columns (float64) and the flat gradient with it */
    int (*allreduce_sum)(const void *in, void *out, int64_t n, hg_dtype dtype, void *ctx);
    int (*allreduce_max_i64)(int64_t *x, int n, void *ctx);     /* in place */
    int (*bcast)(void *buf, int64_t bytes, int root, void *ctx); /* root's bytes to every rank */
    void (*abort)(int code, void *ctx);                          /* end the job; must not return */
    void *ctx;
} hg_train_comm;

/* A column of log.csv beside the loss: the batch's mean of the callback's value (or its sum,
 * printed as a whole number, for a count). */
typedef struct hg_train_column {
    const char *name;     /* header */
    int digits;           /* significant digits ("%.*g"; 0: 9) */
    bool count;           /* log the sum over the batch as "%d" */
    const char *label;    /* shown in the progress line as "label value" (NULL: not shown) */
} hg_train_column;

/* What the loss callback is asked for: sample `index` of the data set, in step `step`. */
typedef struct hg_train_sample {
    int64_t step, epoch;  /* 0-based */
    int64_t index;        /* [0, n_samples) */
    uint64_t k;           /* the global sample number: seeds rng */
    hg_rng *rng;          /* seeded from (seed, HG_STREAM_SAMPLE, k) */
} hg_train_sample;

typedef struct hg_train_opts {
    const char *name;          /* message prefix: "NAME: ..." ("NAME (rank r of N): ..."); NULL "train" */
    const char *run_dir;       /* the run folder (created when missing) */
    bool resume;               /* continue run_dir from last.safetensors */
    bool quiet;                /* no progress line (ranks other than 0 are always quiet) */
    hg_params *params;         /* the model, initialised (rank 0's values are broadcast) */
    /* the run's length and batches */
    int64_t n_samples;         /* training samples, > 0 */
    int global_batch;          /* samples per step, >= comm's size (0: one per process) */
    int epochs;                /* >= 1 */
    int64_t max_steps;         /* stop after this many steps (0: epochs decide) */
    int checkpoint_every;      /* steps between checkpoints (0: at the end of each epoch) */
    uint64_t seed;
    hg_lr_schedule schedule;
    /* the loss of one sample: its graph built in c (training mode, gradients on), cols[] (the
     * n_columns values of log.csv, zeroed) filled; NULL + hg_error on failure */
    hg_tensor *(*loss)(void *user, hg_ctx *c, const hg_train_sample *s, double *cols);
    const hg_train_column *columns;
    int n_columns;
    /* optional: sample names for log.csv's column name_column (a batch's joined with '+') and
     * for messages */
    const char *(*sample_name)(void *user, int64_t index);
    const char *name_column;
    /* optional validation after every epoch: n_val items, item i's value in eval mode without
     * gradients (0, or -1 + hg_error: the message is printed as it is); the mean over the items
     * is the run's validation value, the lower the better (best.safetensors) */
    int64_t n_val;
    int (*validate)(void *user, hg_ctx *c, int64_t i, hg_rng *rng, double *value);
    const char *val_column;    /* val.csv's column (NULL "val") */
    const char *val_label;     /* in messages (NULL: val_column) */
    int fallback_column;       /* without validation: this column's batch mean at the epoch's end
                                * is the value (-1: the loss); every epoch's model is then best */
    /* optional hooks */
    void (*on_start)(void *user, int64_t total_steps); /* rank 0, not quiet: the run's first line */
    void (*on_epoch)(void *user);                      /* rank 0, after val.csv's row (a figure) */
    /* the run's settings (JSON object text; NULL: none, nothing compared on resume): they
     * should hold everything the run depends on (the schedule, the batch, the seed, the
     * model's shape), since a resume compares them with the checkpoint's, except the keys in
     * may_change (NULL-terminated; NULL: none); schedule_of reads the schedule a stored
     * config.json had (NULL: the schedule is not checked beyond the compared keys) */
    const char *config_json;
    const char *const *may_change;
    int (*schedule_of)(void *user, const char *config_json, const char *what, hg_lr_schedule *out);
    /* optional: a stored config (the checkpoint's, config.json) completed with the settings
     * added since it was written, at the values that reproduce the older behaviour (malloc'd
     * JSON, or NULL + hg_error), so that older runs still resume; NULL: compared as stored */
    char *(*complete_config)(void *user, const char *config_json, const char *what);
    /* checkpoints: extra metadata, names of older writers, and the caller's checks of the
     * checkpoint a resume continues (0, or -1 + hg_error) */
    const hg_st_meta *meta;
    int n_meta;
    const char *(*legacy_name)(const char *name, char *buf, size_t n);
    int (*check_resume)(void *user, const hg_st_file *last);
    const hg_train_comm *comm;
    void *user;
} hg_train_opts;

typedef struct hg_train_result {
    int64_t first_step, steps; /* the step resumed at, the steps done in all */
    double best_val;
    int64_t best_step;         /* -1: none */
} hg_train_result;

/* The number of steps the run takes in all (epochs and max_steps). */
int64_t hg_train_total_steps(const hg_train_opts *o);
/* Train (or continue) the run. 0, or -1 after printing the problem on stderr (one line);
 * collective under a communicator: every rank returns the same. res may be NULL. */
int hg_train(const hg_train_opts *o, hg_train_result *res);

/* The first key in which two JSON objects differ, skipping the keys in `skip` (NULL-terminated,
 * may be NULL): 1 with the key and both values as JSON text ("absent" for a missing key), 0 when
 * they agree, -1 when one does not parse (hg_error). */
int hg_train_config_diff(const char *a, const char *b, const char *const *skip, char *key, size_t nk, char *va,
                         char *vb, size_t nv);

#endif
