/* libFuzzer harness: training checkpoint loader (hg_checkpoint_load) into a small model
 * (two float32 parameters, Adam, the generator), strictly with the optimizer state, then
 * leniently (missing/unexpected/cast) without it. A failed load must leave the model as it
 * was: the parameters are checked against their initial values. */
#include "tests/fuzz/fuzz_common.h"
#include "nn/checkpoint.h"

typedef struct fuzz_model { hg_params *p; hg_adam *adam; } fuzz_model;

/* Two models made once (a store reserves its buffers up front: costly per input) and put
 * back to their initial state before every load. */
static fuzz_model models[2];

static void fuzz_model_reset(fuzz_model *m) {
    for (int64_t i = 0; i < m->p->numel; i++) ((float *)m->p->data)[i] = (float)i + 0.5f;
    hg_params *p = m->p;
    void *mm = m->adam->m, *vv = m->adam->v;
    memset(mm, 0, (size_t)p->numel * sizeof(float));
    memset(vv, 0, (size_t)p->numel * sizeof(float));
    *m->adam = (hg_adam){.params = p, .lr = 1e-3, .beta1 = 0.9, .beta2 = 0.999, .eps = 1e-8, .m = mm, .v = vv,
                         .numel = p->numel};
}

static fuzz_model *fuzz_model_get(int k) {
    fuzz_model *m = &models[k];
    if (!m->p) {
        m->p = hg_params_new(HG_F32, 1 << 10);
        if (!m->p) abort();
        hg_tensor *a = hg_param_new(m->p, "enc.conv.weight", 2, (int64_t[]){2, 3});
        hg_tensor *b = hg_param_new(m->p, "head.bias", 1, (int64_t[]){4});
        if (!a || !b) abort();
        m->adam = hg_adam_new(m->p, 1e-3);
        if (!m->adam) abort();
    }
    fuzz_model_reset(m);
    return m;
}

static void check_untouched(const fuzz_model *m) {
    for (int64_t i = 0; i < m->p->numel; i++)
        if (((float *)m->p->data)[i] != (float)i + 0.5f) {
            fprintf(stderr, "a failed load modified parameter element %lld\n", (long long)i);
            abort();
        }
}

int fuzz_checkpoint_input(const uint8_t *data, size_t size) {
    const char *path = fuzz_scratch(".safetensors");
    if (fuzz_write(path, data, size)) return 0;
    fuzz_model *m = fuzz_model_get(0);
    hg_rng rng;
    hg_rng_seed(&rng, 1);
    char *config = NULL;
    hg_checkpoint ck = {.params = m->p, .adam = m->adam, .rng = &rng};
    hg_clear_error();
    int rc = hg_checkpoint_load(path, &ck, HG_CKPT_STRICT, &config);
    fuzz_check_message(rc != 0);
    if (rc) check_untouched(m);
    free(config);

    m = fuzz_model_get(1);
    hg_checkpoint ck2 = {.params = m->p};
    hg_clear_error();
    rc = hg_checkpoint_load(path, &ck2, HG_CKPT_ALLOW_MISSING | HG_CKPT_ALLOW_UNEXPECTED | HG_CKPT_CAST, NULL);
    fuzz_check_message(rc != 0);
    if (rc) check_untouched(m);
    unlink(path);
    return 0;
}

#ifndef FUZZ_NO_MAIN
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) { return fuzz_checkpoint_input(data, size); }
#endif
