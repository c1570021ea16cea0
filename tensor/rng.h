/* One seeded generator (xoshiro256**) so that runs reproduce. Its state is four words that
 * checkpoints save and restore, so a resumed run draws the same numbers. */
#ifndef HG_RNG_H
#define HG_RNG_H
#include <stdbool.h>
#include <stdint.h>
#include "tensor.h"

typedef struct hg_rng { uint64_t s[4]; } hg_rng;

void hg_rng_seed(hg_rng *r, uint64_t seed);
uint64_t hg_rng_u64(hg_rng *r);
double hg_rng_uniform(hg_rng *r);             /* [0, 1) with 53 random bits */
double hg_rng_normal(hg_rng *r);              /* standard normal (Box-Muller) */
bool hg_rng_bernoulli(hg_rng *r, double p);   /* true with probability p */
uint64_t hg_rng_below(hg_rng *r, uint64_t n); /* uniform integer in [0, n), unbiased */
void hg_rng_shuffle(hg_rng *r, int64_t *v, int64_t n);

void hg_tensor_uniform(hg_tensor *t, hg_rng *r, double lo, double hi);
void hg_tensor_normal(hg_tensor *t, hg_rng *r, double mean, double std);

#endif
