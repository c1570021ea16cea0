/* Helpers shared by the models (nn/unet.c, nn/gcn.c): naming and inspecting parameters in the
 * flat store (tensor/params.h).
 *
 * Parameter names are the PyTorch state_dict names of the equivalent torch module, optionally
 * under a dotted prefix ("unet." + "conv3d_c1_1.weight"), so checkpoints map 1:1 to torch; freezing
 * by prefix is hg_params_freeze() of tensor/params.h. */
#ifndef HG_MODULE_H
#define HG_MODULE_H
#include <stdio.h>
#include "../tensor/tensor.h"
#include "../tensor/params.h"

/* A new parameter named prefix + name (prefix NULL or "" for none). */
hg_tensor *hg_param_prefixed(hg_params *p, const char *prefix, const char *name, int ndim,
                             const int64_t *shape);
/* Elements in the parameters whose names start with prefix ("" = all). */
int64_t hg_params_count_prefix(const hg_params *p, const char *prefix);
/* Number of parameters (tensors) whose names start with prefix. */
int hg_params_n_prefix(const hg_params *p, const char *prefix);
/* One line per parameter under prefix: "name (shape) numel [frozen]", then a total line. */
void hg_params_print(const hg_params *p, const char *prefix, FILE *out);

#endif
