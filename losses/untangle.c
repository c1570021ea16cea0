/* Untangling a hex mesh: the validity energy (validity.c) minimised over the node positions
 * by L-BFGS with the eps schedule of Garanzha et al. 2021, plus a term that keeps the
 * surface where it was, until every hex's quality (the caller's measure, e.g. Verdict's
 * scaled Jacobian) reaches a threshold.
 *
 * Only nodes near the bad hexes move: the free region starts as the nodes within `rings`
 * node-neighbour rings of the hexes below the threshold, and grows by a ring (with the
 * energy of the hexes still below it weighted up) each round that does not reach it. So a
 * mesh with a few folded elements is repaired locally and the rest stays bit for bit where
 * it was; the optimisation runs on one thread.
 *
 *   E(x) = sum_{t active} w_t f_eps(F_t) + (fit / h^2) sum_{i free, on the surface}
 *          ((n_i . d_i)^2 + tangent |d_i - (n_i . d_i) n_i|^2),    d_i = x_i - raw_i,
 * F_t relative to the rest shape (the given one for hexes below the threshold in the input,
 * the input's own shape for the others), active tets = those with a free node, n_i the unit
 * normal of the raw surface at node i (area-weighted over its quads), h the mean rest edge
 * length. */
#include "losses.h"
#include "tet_grad.h"
#include "tensor/geom3.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

hg_untangle_opts hg_untangle_defaults(void) {
    return (hg_untangle_opts){.min_quality = 0.2, .theta = 0.5, .fit_weight = 1000, .tangent_weight = 0.01,
                              .rest_margin = 0.1, .rings = 1, .max_rounds = 8, .max_eps_steps = 40, .max_iters = 100,
                              .time_limit = 60, .quality = NULL, .user = NULL};
}

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef struct untangler {
    const hg_untangle_opts *o;
    int64_t V, H, T;
    const int64_t *hexes;
    hg_tet_rest *rest;           /* 14 tets per hex */
    const double *raw;           /* (V, 3) */
    double *x;                   /* (V, 3) current */
    double *q;                   /* (H) quality at x */
    int64_t *hex_start, *hex_of; /* CSR node -> hexes */
    double *normal;              /* (V, 3) unit raw-surface normal; NAN: not on the surface */
    double fit_scale;            /* fit / h^2 */
    double h;                    /* mean rest edge length */
    double *w;                   /* (H) weight of each hex's 14 tets */
    /* the current free region */
    int64_t *var_of;             /* (V) -1 fixed, else index of the node's 3 variables / 3 */
    int64_t *free_nodes, n_free;
    int64_t *active_hex, n_active; /* hexes with a free node */
    double *gfull;               /* (V, 3) gradient scratch */
    int evaluations, iterations;
} untangler;

/* Degenerate hexes (Verdict gives 1e30) and NaN count as -1: never acceptable. */
static double effective_quality(const untangler *u, int64_t h, const double *x) {
    double p[8][3];
    for (int k = 0; k < 8; k++)
        for (int i = 0; i < 3; i++) p[k][i] = x[3 * u->hexes[8 * h + k] + i];
    double v = u->o->quality(p, u->o->user);
    return (isnan(v) || v > 1 + 1e-9) ? -1 : v;
}

static bool hex_ok(const untangler *u, int64_t h) { return u->q[h] >= u->o->min_quality; }

/* E at the current u->x restricted to the free region; gradient (3 n_free) if g != NULL;
 * *min_det: the smallest det F over active tets. */
static double energy(untangler *u, double eps, double *g, double *min_det) {
    u->evaluations++;
    const double *x = u->x;
    double E = 0, md = INFINITY;
    if (g)
        for (int64_t k = 0; k < u->n_free; k++) {
            int64_t v = u->free_nodes[k];
            u->gfull[3 * v] = u->gfull[3 * v + 1] = u->gfull[3 * v + 2] = 0;
        }
    for (int64_t a = 0; a < u->n_active; a++) {
        int64_t h = u->active_hex[a];
        double w = u->w[h];
        for (int64_t t = HG_VALIDITY_TETS_PER_HEX * h; t < HG_VALIDITY_TETS_PER_HEX * (h + 1); t++) {
            const int64_t *tv = u->rest->tets + 4 * t;
            const double *dmi = u->rest->dm_inv + 9 * t;
            double Ds[9], F[9], G[9];
            for (int k = 0; k < 3; k++)
                for (int i = 0; i < 3; i++) Ds[3 * i + k] = x[3 * tv[k + 1] + i] - x[3 * tv[0] + i];
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    F[3 * i + j] = Ds[3 * i] * dmi[j] + Ds[3 * i + 1] * dmi[3 + j] + Ds[3 * i + 2] * dmi[6 + j];
            double D = hg_det3(F);
            if (D < md) md = D;
            E += w * hg_validity_tet(F, eps, u->o->theta, g ? G : NULL);
            if (g) {
                double corner[12];
                for (int k = 0; k < 9; k++) G[k] *= w;
                CORNERS_FROM_GF(G, dmi, corner);
                for (int c = 0; c < 4; c++)
                    if (u->var_of[tv[c]] >= 0)
                        for (int i = 0; i < 3; i++) u->gfull[3 * tv[c] + i] += corner[3 * c + i];
            }
        }
    }
    for (int64_t k = 0; k < u->n_free; k++) {
        int64_t v = u->free_nodes[k];
        if (g) for (int i = 0; i < 3; i++) g[3 * k + i] = u->gfull[3 * v + i];
        const double *n = u->normal + 3 * v;
        if (isnan(n[0])) continue;
        double d[3] = {x[3 * v] - u->raw[3 * v], x[3 * v + 1] - u->raw[3 * v + 1], x[3 * v + 2] - u->raw[3 * v + 2]};
        double dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2], dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        double tw = u->o->tangent_weight;
        /* (n.d)^2 + tw (|d|^2 - (n.d)^2) */
        E += u->fit_scale * ((1 - tw) * dn * dn + tw * dd);
        if (g)
            for (int i = 0; i < 3; i++) g[3 * k + i] += u->fit_scale * (2 * (1 - tw) * dn * n[i] + 2 * tw * d[i]);
    }
    if (min_det) *min_det = md;
    return E;
}

static void set_free(untangler *u, const double *vars) {
    for (int64_t k = 0; k < u->n_free; k++) memcpy(u->x + 3 * u->free_nodes[k], vars + 3 * k, 3 * sizeof(double));
}

static double dot(const double *a, const double *b, int64_t n) {
    double s = 0;
    for (int64_t i = 0; i < n; i++) s += a[i] * b[i];
    return s;
}

/* L-BFGS (memory M) on the free variables at fixed eps, with a backtracking Armijo line search
 * and steps capped at h/2 per node (so a step cannot jump a node across an element). */
enum { M = 8 };
static int64_t update_quality(untangler *u);

/* Stops early (returns 1) as soon as every active hex reaches the threshold (checked every
 * 10 iterations): the least motion that does it. */
static int lbfgs(untangler *u, double eps, int max_iters, double deadline) {
    int64_t n = 3 * u->n_free;
    double *buf = malloc(sizeof(double) * (size_t)n * (5 + 2 * M));
    if (!buf) return hg_fail("hg_untangle_hex: out of memory");
    double *xv = buf, *g = xv + n, *d = g + n, *xn = d + n, *gn = xn + n, *S = gn + n, *Y = S + (size_t)n * M;
    double rho[M], alpha[M];
    int head = 0, count = 0;
    for (int64_t k = 0; k < u->n_free; k++) memcpy(xv + 3 * k, u->x + 3 * u->free_nodes[k], 3 * sizeof(double));
    double E = energy(u, eps, g, NULL);
    int small = 0, reached = 0;
    for (int it = 0; it < max_iters && now_s() < deadline; it++) {
        u->iterations++;
        if (it && it % 10 == 0 && update_quality(u) == 0) { reached = 1; break; }
        /* d = -H g (two-loop recursion); H0 = gamma I with gamma = s.y / y.y */
        for (int64_t i = 0; i < n; i++) d[i] = -g[i];
        for (int j = 0; j < count; j++) {
            int m = (head - 1 - j + M) % M;
            alpha[m] = rho[m] * dot(S + (size_t)n * m, d, n);
            for (int64_t i = 0; i < n; i++) d[i] -= alpha[m] * Y[(size_t)n * m + i];
        }
        if (count) {
            int m = (head - 1 + M) % M;
            double gamma = dot(S + (size_t)n * m, Y + (size_t)n * m, n) / dot(Y + (size_t)n * m, Y + (size_t)n * m, n);
            for (int64_t i = 0; i < n; i++) d[i] *= gamma;
        }
        for (int j = count - 1; j >= 0; j--) {
            int m = (head - 1 - j + M) % M;
            double beta = rho[m] * dot(Y + (size_t)n * m, d, n);
            for (int64_t i = 0; i < n; i++) d[i] += (alpha[m] - beta) * S[(size_t)n * m + i];
        }
        double gd = dot(g, d, n);
        if (!(gd < 0)) {                       /* not a descent direction: restart */
            count = 0;
            for (int64_t i = 0; i < n; i++) d[i] = -g[i];
            gd = dot(g, d, n);
        }
        double dmax = 0;
        for (int64_t k = 0; k < u->n_free; k++)
            dmax = fmax(dmax, sqrt(d[3 * k] * d[3 * k] + d[3 * k + 1] * d[3 * k + 1] + d[3 * k + 2] * d[3 * k + 2]));
        if (!(dmax > 0)) break;
        double cap = 0.5 * u->h / dmax, step = count ? fmin(1.0, cap) : fmin(cap, 0.1 * u->h / dmax);
        double En = INFINITY;
        int tries = 0;
        for (; tries < 40; tries++, step *= 0.5) {
            for (int64_t i = 0; i < n; i++) xn[i] = xv[i] + step * d[i];
            set_free(u, xn);
            En = energy(u, eps, gn, NULL);
            if (En <= E + 1e-4 * step * gd) break;
        }
        if (tries == 40) {                     /* no decrease along d */
            set_free(u, xv);
            if (!count) break;
            count = 0;
            continue;
        }
        for (int64_t i = 0; i < n; i++) {
            S[(size_t)n * head + i] = xn[i] - xv[i];
            Y[(size_t)n * head + i] = gn[i] - g[i];
        }
        double sy = dot(S + (size_t)n * head, Y + (size_t)n * head, n);
        if (sy > 1e-16 * dot(Y + (size_t)n * head, Y + (size_t)n * head, n)) {
            rho[head] = 1 / sy;
            head = (head + 1) % M;
            if (count < M) count++;
        }
        double dE = E - En;
        memcpy(xv, xn, sizeof(double) * (size_t)n);
        memcpy(g, gn, sizeof(double) * (size_t)n);
        E = En;
        small = dE <= 1e-9 * fmax(1.0, fabs(E)) ? small + 1 : 0;
        if (small >= 3) break;
    }
    set_free(u, xv);
    free(buf);
    return reached;
}

/* Grow the free region by `rings` rings around the hexes flagged in `seed` (H bools): ring 0
 * is their nodes, each further ring adds the nodes of every hex touching the region. Then
 * rebuild the free list and the active hexes. */
static int grow_region(untangler *u, const unsigned char *seed, int rings) {
    unsigned char *in = calloc((size_t)u->V, 1), *hex_in = calloc((size_t)u->H, 1);
    if (!in || !hex_in) { free(in); free(hex_in); return hg_fail("hg_untangle_hex: out of memory"); }
    for (int64_t v = 0; v < u->V; v++) in[v] = u->var_of[v] >= 0;
    for (int64_t h = 0; h < u->H; h++)
        if (seed[h])
            for (int k = 0; k < 8; k++) in[u->hexes[8 * h + k]] = 1;
    for (int r = 0; r < rings; r++) {
        memset(hex_in, 0, (size_t)u->H);
        for (int64_t v = 0; v < u->V; v++)
            if (in[v])
                for (int64_t e = u->hex_start[v]; e < u->hex_start[v + 1]; e++) hex_in[u->hex_of[e]] = 1;
        for (int64_t h = 0; h < u->H; h++)
            if (hex_in[h])
                for (int k = 0; k < 8; k++) in[u->hexes[8 * h + k]] = 1;
    }
    u->n_free = 0;
    for (int64_t v = 0; v < u->V; v++) {
        u->var_of[v] = in[v] ? u->n_free : -1;
        if (in[v]) u->free_nodes[u->n_free++] = v;
    }
    memset(hex_in, 0, (size_t)u->H);
    for (int64_t k = 0; k < u->n_free; k++) {
        int64_t v = u->free_nodes[k];
        for (int64_t e = u->hex_start[v]; e < u->hex_start[v + 1]; e++) hex_in[u->hex_of[e]] = 1;
    }
    u->n_active = 0;
    for (int64_t h = 0; h < u->H; h++)
        if (hex_in[h]) u->active_hex[u->n_active++] = h;
    free(in);
    free(hex_in);
    return 0;
}

/* quality of the active hexes at u->x; returns how many are below the threshold */
static int64_t update_quality(untangler *u) {
    int64_t bad = 0;
    for (int64_t a = 0; a < u->n_active; a++) {
        int64_t h = u->active_hex[a];
        u->q[h] = effective_quality(u, h, u->x);
        bad += !hex_ok(u, h);
    }
    return bad;
}

static void summarise(const untangler *u, int64_t *bad, int64_t *inverted, double *worst) {
    *bad = *inverted = 0;
    *worst = INFINITY;
    for (int64_t h = 0; h < u->H; h++) {
        *bad += !hex_ok(u, h);
        *inverted += u->q[h] <= 0;
        *worst = fmin(*worst, u->q[h]);
    }
}

static int check_args(const double *rest, const double *x, int64_t V, const int64_t *hexes, int64_t H,
                      const int64_t *quads, int64_t n_quads, const hg_untangle_opts *o) {
    if (!rest || !x || !hexes || !o || (n_quads && !quads)) return hg_fail("hg_untangle_hex: NULL argument");
    if (!o->quality) return hg_fail("hg_untangle_hex: no quality function given");
    if (!(o->min_quality > 0 && o->min_quality < 1))
        return hg_fail("hg_untangle_hex: min_quality must be in (0, 1), got %g", o->min_quality);
    if (!(o->theta >= 0 && o->theta <= 1)) return hg_fail("hg_untangle_hex: theta must be in [0, 1], got %g", o->theta);
    if (!(o->fit_weight >= 0) || !isfinite(o->fit_weight) || !(o->tangent_weight >= 0 && o->tangent_weight <= 1))
        return hg_fail("hg_untangle_hex: fit_weight must be >= 0 and tangent_weight in [0, 1]");
    if (!(o->rest_margin >= 0) || !isfinite(o->rest_margin))
        return hg_fail("hg_untangle_hex: rest_margin must be finite and >= 0, got %g", o->rest_margin);
    if (o->rings < 0 || o->max_rounds < 1 || o->max_eps_steps < 1 || o->max_iters < 1)
        return hg_fail("hg_untangle_hex: rings >= 0, max_rounds, max_eps_steps, max_iters >= 1");
    if (V < 8 || H < 1) return hg_fail("hg_untangle_hex: need >= 8 nodes and >= 1 hex");
    for (int64_t i = 0; i < 3 * V; i++) {
        if (!isfinite(x[i])) return hg_fail("hg_untangle_hex: node %lld has a non-finite coordinate", (long long)(i / 3));
        if (!isfinite(rest[i])) return hg_fail("hg_untangle_hex: rest node %lld has a non-finite coordinate", (long long)(i / 3));
    }
    for (int64_t i = 0; i < 8 * H; i++)
        if (hexes[i] < 0 || hexes[i] >= V)
            return hg_fail("hg_untangle_hex: hex %lld has node index %lld outside [0, %lld)", (long long)(i / 8),
                           (long long)hexes[i], (long long)V);
    for (int64_t i = 0; i < 4 * n_quads; i++)
        if (quads[i] < 0 || quads[i] >= V)
            return hg_fail("hg_untangle_hex: surface quad %lld has node index %lld outside [0, %lld)", (long long)(i / 4),
                           (long long)quads[i], (long long)V);
    return 0;
}

/* One attempt from x as given, the hexes below min_quality + margin aiming at `rest`; the
 * deadline is t0 + o->time_limit. Returns as hg_untangle_hex. */
static int untangle_attempt(const double *rest, double *x, int64_t V, const int64_t *hexes, int64_t H,
                            const int64_t *quads, int64_t n_quads, const hg_untangle_opts *o, double margin,
                            double t0, hg_untangle_stats *st, unsigned char *remaining) {
    const double margin_quality = o->min_quality + margin;
    hg_untangle_stats stats = {0};
    untangler u = {.o = o, .V = V, .H = H, .T = HG_VALIDITY_TETS_PER_HEX * H, .hexes = hexes};
    hg_arena *mem = hg_arena_new("untangle", 256 * (size_t)u.T + 16 * (size_t)V + (1 << 16)); /* the rest shape */
    int64_t *tets = malloc(sizeof(int64_t) * 4 * (size_t)u.T);
    double *raw = malloc(sizeof(double) * 3 * (size_t)V), *best = malloc(sizeof(double) * 3 * (size_t)V);
    u.q = malloc(sizeof(double) * (size_t)H);
    u.w = malloc(sizeof(double) * (size_t)H);
    u.hex_start = calloc((size_t)V + 1, sizeof(int64_t));
    u.hex_of = malloc(sizeof(int64_t) * 8 * (size_t)H);
    u.normal = malloc(sizeof(double) * 3 * (size_t)V);
    u.var_of = malloc(sizeof(int64_t) * (size_t)V);
    u.free_nodes = malloc(sizeof(int64_t) * (size_t)V);
    u.active_hex = malloc(sizeof(int64_t) * (size_t)H);
    u.gfull = malloc(sizeof(double) * 3 * (size_t)V);
    unsigned char *flag = calloc((size_t)H, 1);
    int rc = -1;
    if (!mem || !tets || !raw || !best || !u.q || !u.w || !u.hex_start || !u.hex_of || !u.normal || !u.var_of ||
        !u.free_nodes || !u.active_hex || !u.gfull || !flag) {
        hg_fail("hg_untangle_hex: out of memory");
        goto done;
    }
    memcpy(raw, x, sizeof(double) * 3 * (size_t)V);
    u.raw = raw;
    u.x = x;
    for (int64_t h = 0; h < H; h++) { u.w[h] = 1; u.q[h] = effective_quality(&u, h, x); }
    summarise(&u, &stats.bad_before, &stats.inverted_before, &stats.worst_before);
    if (!stats.bad_before) {   /* nothing to do: x stays as it is */
        stats.bad_after = 0, stats.inverted_after = stats.inverted_before, stats.worst_after = stats.worst_before;
        if (remaining) memset(remaining, 0, (size_t)H);
        rc = 0;
        goto done;
    }
    hg_hex_validity_tets(hexes, H, tets);
    if (!(u.rest = hg_tet_rest_new(mem, rest, V, tets, u.T))) {
        hg_fail("hg_untangle_hex: the rest shape: %s", hg_error());
        goto done;
    }
    /* The rest shape of a hex well above the threshold is its raw shape (so it starts at its
       minimum and only resists being distorted); the hexes below it or near it aim at `rest`. */
    unsigned char *good_tet = malloc((size_t)u.T);
    if (!good_tet) { hg_fail("hg_untangle_hex: out of memory"); goto done; }
    for (int64_t t = 0; t < u.T; t++)
        good_tet[t] = u.q[t / HG_VALIDITY_TETS_PER_HEX] >= margin_quality;
    hg_tet_rest_update(u.rest, raw, good_tet);
    free(good_tet);
    /* node -> hexes */
    for (int64_t i = 0; i < 8 * H; i++) u.hex_start[hexes[i] + 1]++;
    for (int64_t v = 0; v < V; v++) u.hex_start[v + 1] += u.hex_start[v];
    memcpy(u.free_nodes, u.hex_start, sizeof(int64_t) * (size_t)V);   /* free_nodes: the fill cursor for now */
    for (int64_t h = 0; h < H; h++)
        for (int k = 0; k < 8; k++) u.hex_of[u.free_nodes[hexes[8 * h + k]]++] = h;
    /* h: mean rest edge length over the hexes' 12 edges */
    static const int edge[12][2] = {{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6}, {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}};
    double hs = 0;
    for (int64_t h = 0; h < H; h++)
        for (int e = 0; e < 12; e++) {
            const double *a = rest + 3 * hexes[8 * h + edge[e][0]], *b = rest + 3 * hexes[8 * h + edge[e][1]];
            hs += sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
        }
    u.h = hs / (12.0 * (double)H);
    u.fit_scale = o->fit_weight / (u.h * u.h);
    /* raw surface normals, area-weighted: a quad's (p2 - p0) x (p3 - p1) is twice its area
       times its normal; sign-free use, so the quads' winding does not matter, only that each
       node's quads agree (they do on an oriented surface; on a fold the sum still gives one) */
    for (int64_t i = 0; i < 3 * V; i++) u.normal[i] = 0;
    for (int64_t f = 0; f < n_quads; f++) {
        const int64_t *qv = quads + 4 * f;
        const double *p0 = raw + 3 * qv[0], *p1 = raw + 3 * qv[1], *p2 = raw + 3 * qv[2], *p3 = raw + 3 * qv[3];
        double a[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]}, b[3] = {p3[0] - p1[0], p3[1] - p1[1], p3[2] - p1[2]};
        double nrm[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
        for (int k = 0; k < 4; k++)
            for (int i = 0; i < 3; i++) u.normal[3 * qv[k] + i] += nrm[i];
    }
    for (int64_t v = 0; v < V; v++) {
        double *n = u.normal + 3 * v, len = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (len > 0) for (int i = 0; i < 3; i++) n[i] /= len;
        else n[0] = n[1] = n[2] = NAN;    /* not on the surface (or its quads cancel: below) */
    }
    /* a surface node whose quads cancel (a sharp fold) takes the normal of its first quad */
    for (int64_t f = 0; f < n_quads; f++) {
        const int64_t *qv = quads + 4 * f;
        const double *p0 = raw + 3 * qv[0], *p1 = raw + 3 * qv[1], *p2 = raw + 3 * qv[2], *p3 = raw + 3 * qv[3];
        double a[3] = {p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]}, b[3] = {p3[0] - p1[0], p3[1] - p1[1], p3[2] - p1[2]};
        double nrm[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
        double len = sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
        for (int k = 0; k < 4; k++) {
            double *n = u.normal + 3 * qv[k];
            if (isnan(n[0])) for (int i = 0; i < 3; i++) n[i] = len > 0 ? nrm[i] / len : (i == 0);
        }
    }

    memcpy(best, x, sizeof(double) * 3 * (size_t)V);
    int64_t best_bad = stats.bad_before;
    double best_worst = stats.worst_before;
    for (int64_t v = 0; v < V; v++) u.var_of[v] = -1;
    double deadline = o->time_limit > 0 ? t0 + o->time_limit : INFINITY;
    for (int round = 0; round < o->max_rounds && best_bad > 0 && now_s() < deadline; round++) {
        stats.rounds++;
        /* the seed: every hex below the threshold now; after round 0 also weight them up */
        for (int64_t h = 0; h < H; h++) {
            flag[h] = !hex_ok(&u, h);
            if (round && flag[h]) u.w[h] *= 4;
        }
        if (grow_region(&u, flag, round ? 1 : o->rings)) goto done;
        double md;
        energy(&u, 1.0, NULL, &md);
        double eps = md > 0 ? 1e-8 : sqrt(1e-12 + 0.04 * md * md);
        int64_t bad = update_quality(&u), prev_bad = INT64_MAX;
        double prev_worst = -INFINITY;
        for (int k = 0; k < o->max_eps_steps && bad > 0 && now_s() < deadline; k++) {
            double E0 = energy(&u, eps, NULL, NULL);
            int lr = lbfgs(&u, eps, o->max_iters, deadline);
            if (lr < 0) goto done;
            double E1 = energy(&u, eps, NULL, &md);
            bad = update_quality(&u);
            /* Garanzha et al.: sigma = max(1 - E1/E0, 1/10), mu = (1 - sigma) chi(min det, eps),
               eps = 2 sqrt(mu (mu - min det)) while min det < mu, else (valid) a tiny eps */
            double sigma = fmax(1 - E1 / E0, 0.1), mu = (1 - sigma) * hg_validity_chi(md, eps);
            double next = md < mu ? 2 * sqrt(mu * (mu - md)) : 1e-8;
            /* valid and no longer improving towards the threshold: the next round weights the
               hexes still below it up instead */
            double worst = INFINITY;
            for (int64_t a = 0; a < u.n_active; a++) worst = fmin(worst, u.q[u.active_hex[a]]);
            bool settled = md > 0 && ((fabs(E0 - E1) <= 1e-6 * fabs(E1) && next >= eps) ||
                                      (bad >= prev_bad && worst <= prev_worst + 1e-3));
            prev_bad = bad;
            prev_worst = worst;
            eps = fmax(next, 1e-8);
            if (settled) break;
        }
        int64_t nb, ni;
        double worst;
        summarise(&u, &nb, &ni, &worst);
        if (nb < best_bad || (nb == best_bad && worst > best_worst)) {
            best_bad = nb;
            best_worst = worst;
            memcpy(best, x, sizeof(double) * 3 * (size_t)V);
        }
    }
    memcpy(x, best, sizeof(double) * 3 * (size_t)V);
    for (int64_t h = 0; h < H; h++) u.q[h] = effective_quality(&u, h, x);
    summarise(&u, &stats.bad_after, &stats.inverted_after, &stats.worst_after);
    if (remaining)
        for (int64_t h = 0; h < H; h++) remaining[h] = !hex_ok(&u, h);
    double sum = 0;
    for (int64_t v = 0; v < V; v++) {
        double d = sqrt((x[3 * v] - raw[3 * v]) * (x[3 * v] - raw[3 * v]) + (x[3 * v + 1] - raw[3 * v + 1]) * (x[3 * v + 1] - raw[3 * v + 1]) +
                        (x[3 * v + 2] - raw[3 * v + 2]) * (x[3 * v + 2] - raw[3 * v + 2]));
        sum += d;
        stats.max_shift = fmax(stats.max_shift, d);
        stats.moved += d > 0;
    }
    stats.mean_shift = sum / (double)V;
    stats.mean_shift_moved = stats.moved ? sum / (double)stats.moved : 0;
    stats.free_nodes = u.n_free;
    stats.iterations = u.iterations;
    stats.evaluations = u.evaluations;
    rc = stats.bad_after > 0;
done:
    if (st) *st = stats;
    hg_arena_free(mem);
    free(tets); free(raw); free(best); free(u.q); free(u.w); free(u.hex_start); free(u.hex_of); free(u.normal);
    free(u.var_of); free(u.free_nodes); free(u.active_hex); free(u.gfull); free(flag);
    return rc;
}

/* Which hexes aim at `rest` decides what the repair can reach: with only those below the
 * threshold, a neighbour just above it that keeps its own poor shape as its target is pushed
 * below by the repair and the threshold is chased round a leaflet; with the margin, a hex
 * whose target changed may end up elsewhere. So the attempts, each from the input mesh:
 * margin rest_margin, then 0, then 2 rest_margin; the first that reaches the threshold is
 * kept, else the best (fewest hexes below it, then the best worst). */
int hg_untangle_hex(const double *rest, double *x, int64_t V, const int64_t *hexes, int64_t H,
                    const int64_t *quads, int64_t n_quads, const hg_untangle_opts *o,
                    hg_untangle_stats *st, unsigned char *remaining) {
    double t0 = now_s();
    if (check_args(rest, x, V, hexes, H, quads, n_quads, o)) return -1;
    const double margins[3] = {o->rest_margin, 0, 2 * o->rest_margin};
    const int n_attempts = o->rest_margin > 0 ? 3 : 1;
    const size_t bytes = sizeof(double) * 3 * (size_t)V;
    double *input = malloc(bytes), *best = malloc(bytes);
    unsigned char *rem = remaining ? malloc((size_t)H) : NULL;
    if (!input || !best || (remaining && !rem)) {
        free(input), free(best), free(rem);
        return hg_fail("hg_untangle_hex: out of memory");
    }
    memcpy(input, x, bytes);
    hg_untangle_stats total = {0}, s;
    int rc = -1;
    for (int a = 0; a < n_attempts; a++) {
        if (a) {
            if (o->time_limit > 0 && now_s() >= t0 + o->time_limit) break;
            memcpy(x, input, bytes);
        }
        int r = untangle_attempt(rest, x, V, hexes, H, quads, n_quads, o, margins[a], t0, &s, rem);
        if (r < 0) {            /* out of memory: a later attempt's failure keeps the best so far */
            if (a == 0) rc = -1;
            break;
        }
        int rounds = total.rounds + s.rounds, iterations = total.iterations + s.iterations;
        int evaluations = total.evaluations + s.evaluations;
        if (a == 0 || s.bad_after < total.bad_after ||
            (s.bad_after == total.bad_after && s.worst_after > total.worst_after)) {
            total = s;
            rc = r;
            memcpy(best, x, bytes);
            if (remaining) memcpy(remaining, rem, (size_t)H);
        }
        total.rounds = rounds, total.iterations = iterations, total.evaluations = evaluations;
        total.attempts = a + 1;
        if (r == 0) break;
    }
    if (rc >= 0) memcpy(x, best, bytes);
    total.seconds = now_s() - t0;
    if (st) *st = total;
    free(input), free(best), free(rem);
    return rc;
}
