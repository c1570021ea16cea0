/* Exact nearest neighbours in 3D: a k-d tree built per call (median splits on the axis of
 * largest extent, leaves of <= 8 points), queried in parallel.
 *
 * Layout: the points are reordered in place so that every subtree is a contiguous range
 * [lo, hi); an internal node's split point sits at mid = (lo + hi) / 2, the left subtree is
 * [lo, mid) and the right one [mid + 1, hi), and its split axis is kept in axis[mid]. No node
 * structs, no pointers. Exactness: the far side of a split is visited whenever the lower bound
 * of the squared distance to its cell is <= the best so far (<=, so that equally near points
 * are all seen), and ties go to the smallest original index, as in the brute-force scan.
 * Queries run in Z-order (consecutive queries are close), each starting from the previous
 * query's answer as its first candidate. */
#include "losses.h"
#include <math.h>
#include <string.h>

#define KD_LEAF 8

typedef struct kd_tree {
    double *p;      /* (n, 3) points in tree order */
    int64_t *id;    /* (n,) original index of each */
    int8_t *axis;   /* (n,) split axis of the internal node whose split point is here */
    int64_t n;
} kd_tree;

static inline void kd_swap(kd_tree *t, int64_t a, int64_t b) {
    double tmp[3];
    memcpy(tmp, t->p + 3 * a, sizeof tmp);
    memcpy(t->p + 3 * a, t->p + 3 * b, sizeof tmp);
    memcpy(t->p + 3 * b, tmp, sizeof tmp);
    int64_t i = t->id[a]; t->id[a] = t->id[b]; t->id[b] = i;
}

/* Reorder [lo, hi) so that position k holds the k-th smallest along `ax` (Hoare quickselect
 * with a median-of-three pivot). */
static void kd_select(kd_tree *t, int64_t lo, int64_t hi, int64_t k, int ax) {
    double *p = t->p;
    hi--;
    while (hi > lo) {
        int64_t mid = lo + (hi - lo) / 2;
        if (p[3 * mid + ax] < p[3 * lo + ax]) kd_swap(t, mid, lo);
        if (p[3 * hi + ax] < p[3 * lo + ax]) kd_swap(t, hi, lo);
        if (p[3 * hi + ax] < p[3 * mid + ax]) kd_swap(t, hi, mid);
        double pivot = p[3 * mid + ax];
        int64_t i = lo, j = hi;
        while (i <= j) {
            while (p[3 * i + ax] < pivot) i++;
            while (p[3 * j + ax] > pivot) j--;
            if (i <= j) { kd_swap(t, i, j); i++; j--; }
        }
        if (k <= j) hi = j;
        else if (k >= i) lo = i;
        else return;
    }
}

static void kd_build(kd_tree *t, int64_t lo, int64_t hi) {
    while (hi - lo > KD_LEAF) {
        double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int64_t i = lo; i < hi; i++)
            for (int d = 0; d < 3; d++) {
                double v = t->p[3 * i + d];
                mn[d] = v < mn[d] ? v : mn[d];
                mx[d] = v > mx[d] ? v : mx[d];
            }
        int ax = 0;
        for (int d = 1; d < 3; d++)
            if (mx[d] - mn[d] > mx[ax] - mn[ax]) ax = d;
        int64_t mid = lo + (hi - lo) / 2;
        kd_select(t, lo, hi, mid, ax);
        t->axis[mid] = (int8_t)ax;
        kd_build(t, lo, mid);
        lo = mid + 1; /* the right subtree: loop instead of recursing */
    }
}

typedef struct kd_best { double d2; int64_t id; } kd_best;

static inline void kd_consider(const kd_tree *t, int64_t i, const double *q, kd_best *b) {
    const double *p = t->p + 3 * i;
    double dx = p[0] - q[0], dy = p[1] - q[1], dz = p[2] - q[2];
    double d2 = dx * dx + dy * dy + dz * dz;
    if (d2 < b->d2 || (d2 == b->d2 && t->id[i] < b->id)) { b->d2 = d2; b->id = t->id[i]; }
}

/* Search [lo, hi). rd is a lower bound of the squared distance from q to the subtree's cell,
 * off[d] the part of it along axis d (the cell is bounded by the split planes on the way
 * down). The far side of a split gets rd - off[ax]^2 + diff^2: it is skipped only when that
 * exceeds the best distance (strictly: equally near points are still visited). */
static void kd_query(const kd_tree *t, int64_t lo, int64_t hi, const double *q, double rd, double *off, kd_best *b) {
    while (hi - lo > KD_LEAF) {
        int64_t mid = lo + (hi - lo) / 2;
        int ax = t->axis[mid];
        double diff = q[ax] - t->p[3 * mid + ax];
        kd_consider(t, mid, q, b);
        int64_t nlo = diff < 0 ? lo : mid + 1, nhi = diff < 0 ? mid : hi;    /* near side */
        int64_t flo = diff < 0 ? mid + 1 : lo, fhi = diff < 0 ? hi : mid;    /* far side */
        kd_query(t, nlo, nhi, q, rd, off, b);
        double old = off[ax], rd_far = rd - old * old + diff * diff;
        if (rd_far > b->d2 * (1 + 1e-12)) return;   /* slack: rounding in rd never prunes a tie */
        off[ax] = diff;
        kd_query(t, flo, fhi, q, rd_far, off, b);
        off[ax] = old;
        return;
    }
    for (int64_t i = lo; i < hi; i++) kd_consider(t, i, q, b);
}

/* Morton (Z-order) key of a point in the box [mn, mn + 1/inv] per axis, 21 bits per axis. */
static uint64_t spread21(uint64_t v) {
    v &= 0x1fffff;
    v = (v | v << 32) & 0x1f00000000ffffull;
    v = (v | v << 16) & 0x1f0000ff0000ffull;
    v = (v | v << 8) & 0x100f00f00f00f00full;
    v = (v | v << 4) & 0x10c30c30c30c30c3ull;
    v = (v | v << 2) & 0x1249249249249249ull;
    return v;
}

/* order (m,): the queries sorted along a Z-order curve (LSD radix sort of the 63-bit keys),
 * so that consecutive queries are near each other: cache-friendly, and each query can start
 * from its predecessor's answer. key (2m) and tmp (m) are work space. */
static void morton_order(const double *q, int64_t m, int64_t *order, uint64_t *key, int64_t *tmp) {
    double mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int64_t j = 0; j < m; j++)
        for (int d = 0; d < 3; d++) {
            mn[d] = fmin(mn[d], q[3 * j + d]);
            mx[d] = fmax(mx[d], q[3 * j + d]);
        }
    uint64_t *key2 = key + m;
    for (int64_t j = 0; j < m; j++) {
        uint64_t k = 0;
        for (int d = 0; d < 3; d++) {
            double ext = mx[d] - mn[d], u = ext > 0 ? (q[3 * j + d] - mn[d]) / ext : 0;
            k |= spread21((uint64_t)(u * 2097151.0)) << d;
        }
        key[j] = k;
        order[j] = j;
    }
    for (int shift = 0; shift < 63; shift += 8) {   /* stable passes of 8 bits */
        int64_t count[257] = {0};
        for (int64_t j = 0; j < m; j++) count[((key[j] >> shift) & 255) + 1]++;
        for (int b = 0; b < 256; b++) count[b + 1] += count[b];
        for (int64_t j = 0; j < m; j++) {
            int64_t at = count[(key[j] >> shift) & 255]++;
            key2[at] = key[j];
            tmp[at] = order[j];
        }
        memcpy(key, key2, sizeof(uint64_t) * (size_t)m);
        memcpy(order, tmp, sizeof(int64_t) * (size_t)m);
    }
}

/* One nearest-neighbour problem: for each of the m queries q, its nearest point in p (n). */
typedef struct nn_job {
    const double *p, *q;
    int64_t n, m;
    int64_t *idx;
    double *d2;
    kd_tree t;          /* work space, set up by nn_run */
    int64_t *order, *tmp;
    uint64_t *key;
} nn_job;

static int nn_check(const char *op, const nn_job *j) {
    if (j->n < 1) return hg_fail("%s: the point set is empty", op);
    if (j->m < 0) return hg_fail("%s: negative query count", op);
    for (int64_t i = 0; i < 3 * j->n; i++)
        if (!isfinite(j->p[i])) return hg_fail("%s: point %lld is not finite", op, (long long)(i / 3));
    for (int64_t i = 0; i < 3 * j->m; i++)
        if (!isfinite(j->q[i])) return hg_fail("%s: query %lld is not finite", op, (long long)(i / 3));
    return 0;
}

#define NN_CHUNK 1024

/* Queries [k0, k1) of job j in curve order; each starts from the previous answer (a real
 * candidate, so the search stays exact). */
static void nn_query_run(const nn_job *j, int64_t k0, int64_t k1) {
    int64_t prev = -1;
    for (int64_t k = k0; k < k1; k++) {
        int64_t qi = j->order[k];
        const double *q = j->q + 3 * qi;
        kd_best b = {INFINITY, INT64_MAX};
        if (prev >= 0) {
            const double *pp = j->p + 3 * prev;
            double dx = pp[0] - q[0], dy = pp[1] - q[1], dz = pp[2] - q[2];
            b = (kd_best){dx * dx + dy * dy + dz * dz, prev};
        }
        double off[3] = {0, 0, 0};
        kd_query(&j->t, 0, j->n, q, 0, off, &b);
        prev = b.id;
        if (j->idx) j->idx[qi] = b.id;
        if (j->d2) j->d2[qi] = b.d2;
    }
}

/* Solve 1 or 2 jobs in one parallel region: the trees (and query orders) are built one per
 * thread, then all queries are shared out in runs of NN_CHUNK. One region instead of one per
 * job and phase: on a shared machine every region end waits for the slowest thread. */
static int nn_run(const char *op, hg_arena *scratch, nn_job *jobs, int nj) {
    int64_t work = 0;
    for (int k = 0; k < nj; k++) {
        if (nn_check(op, &jobs[k])) return -1;
        work += jobs[k].m;
    }
    size_t mark = hg_arena_mark(scratch);
    for (int k = 0; k < nj; k++) {
        nn_job *j = &jobs[k];
        size_t m1 = (size_t)(j->m ? j->m : 1);
        j->t = (kd_tree){.n = j->n};
        j->t.p = hg_arena_alloc(scratch, sizeof(double) * 3 * (size_t)j->n);
        j->t.id = hg_arena_alloc(scratch, sizeof(int64_t) * (size_t)j->n);
        j->t.axis = hg_arena_alloc(scratch, (size_t)j->n);
        j->order = hg_arena_alloc(scratch, sizeof(int64_t) * m1);
        j->tmp = hg_arena_alloc(scratch, sizeof(int64_t) * m1);
        j->key = hg_arena_alloc(scratch, sizeof(uint64_t) * 2 * m1);
        if (!j->t.p || !j->t.id || !j->t.axis || !j->order || !j->tmp || !j->key) {
            hg_arena_release(scratch, mark);
            return -1;
        }
    }
    int64_t nchunk[2] = {0, 0};
    for (int k = 0; k < nj; k++) nchunk[k] = (jobs[k].m + NN_CHUNK - 1) / NN_CHUNK;
    int64_t total = nchunk[0] + nchunk[1];
#pragma omp parallel if (work > 2048)
    {
#pragma omp for schedule(dynamic, 1)
        for (int k = 0; k < nj; k++) {
            nn_job *j = &jobs[k];
            memcpy(j->t.p, j->p, sizeof(double) * 3 * (size_t)j->n);
            for (int64_t i = 0; i < j->n; i++) j->t.id[i] = i;
            kd_build(&j->t, 0, j->n);
            morton_order(j->q, j->m, j->order, j->key, j->tmp);
        }
#pragma omp for schedule(dynamic, 1)
        for (int64_t ch = 0; ch < total; ch++) {
            int k = ch < nchunk[0] ? 0 : 1;
            int64_t c0 = (k ? ch - nchunk[0] : ch) * NN_CHUNK;
            int64_t c1 = c0 + NN_CHUNK < jobs[k].m ? c0 + NN_CHUNK : jobs[k].m;
            nn_query_run(&jobs[k], c0, c1);
        }
    }
    hg_arena_release(scratch, mark);
    return 0;
}

int hg_nearest(hg_arena *scratch, const double *p, int64_t n, const double *q, int64_t m,
               int64_t *idx, double *d2) {
    nn_job j = {.p = p, .q = q, .n = n, .m = m, .idx = idx, .d2 = d2};
    return nn_run("hg_nearest", scratch, &j, 1);
}

int hg_nearest2(hg_arena *scratch, const double *a, int64_t na, const double *b, int64_t nb,
                int64_t *idx_ab, double *d2_ab, int64_t *idx_ba, double *d2_ba) {
    nn_job j[2] = {{.p = b, .q = a, .n = nb, .m = na, .idx = idx_ab, .d2 = d2_ab},
                   {.p = a, .q = b, .n = na, .m = nb, .idx = idx_ba, .d2 = d2_ba}};
    return nn_run("hg_nearest2", scratch, j, 2);
}

void hg_nearest_brute(const double *p, int64_t n, const double *q, int64_t m, int64_t *idx,
                      double *d2) {
    for (int64_t j = 0; j < m; j++) {
        double best = INFINITY;
        int64_t bi = -1;
        for (int64_t i = 0; i < n; i++) {
            double dx = p[3 * i] - q[3 * j], dy = p[3 * i + 1] - q[3 * j + 1], dz = p[3 * i + 2] - q[3 * j + 2];
            double d = dx * dx + dy * dy + dz * dz;
            if (d < best) { best = d; bi = i; }
        }
        if (idx) idx[j] = bi;
        if (d2) d2[j] = best;
    }
}
