#include "rng.h"
#include <math.h>

static uint64_t splitmix64(uint64_t *x) {
    uint64_t z = (*x += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

void hg_rng_seed(hg_rng *r, uint64_t seed) {
    for (int i = 0; i < 4; i++) r->s[i] = splitmix64(&seed);
}

static inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

uint64_t hg_rng_u64(hg_rng *r) {
    uint64_t *s = r->s;
    uint64_t result = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
    s[2] ^= s[0]; s[3] ^= s[1]; s[1] ^= s[2]; s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return result;
}

double hg_rng_uniform(hg_rng *r) { return (double)(hg_rng_u64(r) >> 11) * 0x1.0p-53; }

double hg_rng_normal(hg_rng *r) {
    double u1 = 1.0 - hg_rng_uniform(r); /* (0, 1]: log is finite */
    double u2 = hg_rng_uniform(r);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

bool hg_rng_bernoulli(hg_rng *r, double p) { return hg_rng_uniform(r) < p; }

uint64_t hg_rng_below(hg_rng *r, uint64_t n) {
    if (n == 0) return 0;
    uint64_t limit = UINT64_MAX - UINT64_MAX % n; /* reject the incomplete last block */
    uint64_t x;
    do x = hg_rng_u64(r); while (x >= limit);
    return x % n;
}

void hg_rng_shuffle(hg_rng *r, int64_t *v, int64_t n) {
    for (int64_t i = n - 1; i > 0; i--) {
        int64_t j = (int64_t)hg_rng_below(r, (uint64_t)i + 1);
        int64_t t = v[i]; v[i] = v[j]; v[j] = t;
    }
}

void hg_tensor_uniform(hg_tensor *t, hg_rng *r, double lo, double hi) {
    for (int64_t i = 0; i < t->numel; i++) hg_tensor_set(t, i, lo + (hi - lo) * hg_rng_uniform(r));
}

void hg_tensor_normal(hg_tensor *t, hg_rng *r, double mean, double std) {
    for (int64_t i = 0; i < t->numel; i++) hg_tensor_set(t, i, mean + std * hg_rng_normal(r));
}
