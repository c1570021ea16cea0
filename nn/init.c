/* Weight initialisers (PyTorch's conventions), drawing from the project's seeded generator. */
#include "nn/nn.h"
#include <math.h>

/* PyTorch's default for Conv*d / Linear weights is kaiming_uniform_(a = sqrt(5)):
 * gain = sqrt(2 / (1 + a^2)) = sqrt(1/3), std = gain / sqrt(fan_in), bound = sqrt(3) std,
 * which simplifies to U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (the default bias init has the same
 * bound). For a transposed conv PyTorch's fan_in is Cout/groups * prod(kernel), computed from
 * weight.size(1); the caller passes whichever it means. fan_in <= 0 leaves w untouched. */
void hg_init_kaiming_uniform(hg_tensor *w, hg_rng *r, int64_t fan_in) {
    if (!w || fan_in <= 0) return;
    double bound = 1.0 / sqrt((double)fan_in);
    hg_tensor_uniform(w, r, -bound, bound);
}

void hg_init_uniform(hg_tensor *w, hg_rng *r, double lo, double hi) {
    if (w) hg_tensor_uniform(w, r, lo, hi);
}

void hg_init_normal(hg_tensor *w, hg_rng *r, double mean, double std) {
    if (w) hg_tensor_normal(w, r, mean, std);
}
