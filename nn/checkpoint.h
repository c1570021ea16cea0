/* Checkpoints in the safetensors format, so PyTorch and NumPy read them without us.
 *
 * File layout (https://github.com/huggingface/safetensors):
 *   8 bytes      N, the header length, unsigned little-endian
 *   N bytes      a JSON object: {"<name>": {"dtype": "F32"|"F64"|"I64", "shape": [..],
 *                "data_offsets": [begin, end]}, ..., "__metadata__": {"<key>": "<string>"}}
 *                (we pad it with spaces to a multiple of 8 so the data is aligned)
 *   the rest     the data section: each tensor's raw little-endian bytes in C order at
 *                [begin, end) relative to the start of this section, packed without gaps.
 *
 * Two layers:
 *   hg_st_*          read/write any safetensors file (validated strictly: every offset in
 *                    range, sizes consistent with shape and dtype, no overlap, no gap, no
 *                    trailing bytes, header a JSON object, metadata values strings);
 *   hg_checkpoint_*  a training checkpoint: every parameter of a flat store under its own
 *                    name (the PyTorch state_dict name, so the file maps 1:1 to torch),
 *                    optionally Adam's moments as "adam.m.<name>" / "adam.v.<name>",
 *                    and metadata:
 *                      "format"     "hexgrad-checkpoint-1"
 *                      "config"     the caller's configuration (JSON text), if given
 *                      "rng"        the generator state, four 16-digit hex words
 *                      "adam.step"  and "adam.lr", "adam.beta1", "adam.beta2", "adam.eps",
 *                                   "adam.weight_decay" (decimal, round-trip exact)
 *                      plus any free-form string pairs the caller adds.
 * Writes are atomic: the file is written to "<path>.tmp", fsync'ed, then renamed over <path>
 * (and the directory fsync'ed), so a crash or a full disk leaves the old checkpoint intact.
 * Loads are all-or-nothing: the file is checked against the model completely (names, shapes,
 * dtypes) before any parameter is touched. Every message names the file. */
#ifndef HG_CHECKPOINT_H
#define HG_CHECKPOINT_H
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include "../tensor/tensor.h"
#include "../tensor/params.h"
#include "../tensor/optim.h"
#include "../tensor/rng.h"

/* ---- safetensors files ------------------------------------------------------------------ */
typedef enum { HG_ST_F32 = 0, HG_ST_F64 = 1, HG_ST_I64 = 2 } hg_st_dtype;

const char *hg_st_dtype_name(hg_st_dtype dt);    /* "F32", "F64", "I64" */
size_t hg_st_dtype_size(hg_st_dtype dt);
hg_st_dtype hg_st_from_dtype(hg_dtype dt);

typedef struct hg_st_tensor {
    const char *name;
    hg_st_dtype dtype;
    int ndim;
    int64_t shape[HG_MAX_DIMS];
    int64_t numel;
    uint64_t begin, end;   /* byte range in the data section */
    const void *data;      /* reader: points into the file's bytes (may be unaligned) */
} hg_st_tensor;

typedef struct hg_st_meta { const char *key, *value; } hg_st_meta;

/* A whole file read into memory and validated. Tensors are listed in file-offset order. */
typedef struct hg_st_file {
    char *path;
    unsigned char *bytes;
    size_t size;
    hg_st_tensor *tensors;
    int n_tensors;
    hg_st_meta *meta;
    int n_meta;
    char *strings;         /* names, keys and values (owned) */
    bool checksummed;      /* every tensor had its "crc32.<name>" and matched it */
} hg_st_file;

/* Integrity: hg_st_write stores each tensor's CRC-32 (zlib's, of its bytes as stored) as
 * metadata "crc32.<name>" = 8 lowercase hex digits; hg_st_read verifies every one (a flipped
 * bit in the data is an error naming the tensor) and wants one for every tensor once any is
 * there. A file without them (written before, or by another program) loads unverified. */
#define HG_ST_CRC_PREFIX "crc32."

hg_st_file *hg_st_read(const char *path);       /* NULL + hg_error naming the file */
void hg_st_free(hg_st_file *f);
const hg_st_tensor *hg_st_find(const hg_st_file *f, const char *name);
const char *hg_st_meta_get(const hg_st_file *f, const char *key); /* NULL if absent */
/* A metadata value as a decimal integer in [lo, hi] / a number in [lo, hi] (no NaN, no
 * blanks, the whole string): 0, or -1 with a message naming the file, key and value. */
int hg_st_meta_i64(const hg_st_file *f, const char *key, int64_t lo, int64_t hi, int64_t *out);
int hg_st_meta_f64(const hg_st_file *f, const char *key, double lo, double hi, double *out);
/* The largest step count a checkpoint may hold (2^53: exact as a double, far from overflow). */
#define HG_ST_MAX_COUNT ((int64_t)1 << 53)
/* Copy a tensor's data into dst (numel elements of `as`), converting F32<->F64 when
 * `as` differs from the stored dtype; I64 data is only copied to I64. Returns 0 or -1. */
int hg_st_copy_to(const hg_st_file *f, const hg_st_tensor *t, void *dst, hg_st_dtype as);

/* Writer: collects tensors (pointers to the caller's memory, read at write time) and
 * metadata, then writes the file atomically. */
typedef struct hg_st_writer hg_st_writer;
hg_st_writer *hg_st_writer_new(void);
void hg_st_writer_free(hg_st_writer *w);
int hg_st_add(hg_st_writer *w, const char *name, hg_st_dtype dt, int ndim, const int64_t *shape,
              const void *data);
int hg_st_add_meta(hg_st_writer *w, const char *key, const char *value);
int hg_st_write(const hg_st_writer *w, const char *path);

/* ---- training checkpoints ---------------------------------------------------------------- */
typedef struct hg_checkpoint {
    hg_params *params;        /* required */
    hg_adam *adam;            /* optional: moments + step; must be over `params` and cover
                               * all of it (adam->numel == params->numel: created after the
                               * last parameter was added), else save and load refuse */
    hg_rng *rng;              /* optional */
    const char *config;       /* save: optional JSON text stored as "config" */
    const hg_st_meta *meta;   /* save: optional extra string pairs (not the reserved keys) */
    int n_meta;
    /* load: optional; for a parameter the file lacks, the name an older writer gave it (in
     * buf, returned) or NULL: e.g. hg_unet_legacy_name, the U-Net's names before they became
     * the authors'. The file's tensor (and its "adam.m."/"adam.v." moments) under that name
     * is loaded instead, and is not unexpected. */
    const char *(*legacy_name)(const char *name, char *buf, size_t n);
} hg_checkpoint;

enum {
    HG_CKPT_STRICT = 0,
    HG_CKPT_ALLOW_MISSING = 1,     /* parameters absent from the file keep their values */
    HG_CKPT_ALLOW_UNEXPECTED = 2,  /* tensors of the file that the model lacks are ignored */
    HG_CKPT_CAST = 4,              /* F32 <-> F64 conversion instead of a dtype mismatch */
};

int hg_checkpoint_save(const char *path, const hg_checkpoint *ck);
/* Load into ck->params (and ck->adam, ck->rng when given: the file must then hold them).
 * Tensors named "adam.*" are optimizer state, never unexpected parameters. When config_out is
 * given it receives a malloc'd copy of the stored config (or NULL when there is none).
 * On a mismatch nothing is modified and the message lists what differs: missing names,
 * unexpected names, "shape (a) in file vs (b) in model", dtypes. Returns 0 or -1. */
int hg_checkpoint_load(const char *path, hg_checkpoint *ck, unsigned flags, char **config_out);

/* Generator state as text, "%016llx %016llx %016llx %016llx" (67 characters + NUL). */
void hg_rng_format(const hg_rng *r, char buf[68]);
int hg_rng_parse(const char *s, hg_rng *r);

#endif
