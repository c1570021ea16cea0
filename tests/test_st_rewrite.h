/* A safetensors file rewritten with one change, for the tests of what readers refuse
 * (test_nn_checkpoint.c, test_app_checkpoint.c). Header-only; include after testutil.h and
 * nn/checkpoint.h. */
#ifndef HG_TEST_ST_REWRITE_H
#define HG_TEST_ST_REWRITE_H

/* Rewrite checkpoint src as dst through the writer (so the checksums are right): metadata
 * `key` set to `value` (when key is given), element 0 of tensor `poison` set to `val` (when
 * poison is given). */
static inline void st_rewrite(const char *src, const char *dst, const char *key, const char *value, const char *poison,
                    double val) {
    hg_st_file *f = OK_PTR(hg_st_read(src));
    hg_st_writer *w = OK_PTR(hg_st_writer_new());
    void *copy = NULL;
    for (int i = 0; i < f->n_tensors; i++) {
        const hg_st_tensor *t = &f->tensors[i];
        const void *data = t->data;
        if (poison && !strcmp(t->name, poison)) {
            copy = malloc((size_t)(t->end - t->begin));
            memcpy(copy, t->data, (size_t)(t->end - t->begin));
            if (t->dtype == HG_ST_F32) ((float *)copy)[0] = (float)val;
            else ((double *)copy)[0] = val;
            data = copy;
        }
        OK_INT(hg_st_add(w, t->name, t->dtype, t->ndim, t->shape, data));
    }
    for (int i = 0; i < f->n_meta; i++)
        if (strncmp(f->meta[i].key, HG_ST_CRC_PREFIX, 6) && (!key || strcmp(f->meta[i].key, key)))
            OK_INT(hg_st_add_meta(w, f->meta[i].key, f->meta[i].value));
    if (key) OK_INT(hg_st_add_meta(w, key, value));
    OK_INT(hg_st_write(w, dst));
    hg_st_writer_free(w);
    free(copy);
    hg_st_free(f);
}

#endif
