/* The foldover-free validity energy of Garanzha, Kaporin, Kudryavtseva, Protais, Ray and
 * Sokolov, "Foldover-free maps in 50 lines of code" (ACM TOG 40(4), 2021), on tets, and the
 * tets of a hex mesh it is applied to (the 6-tet split and the 8 corner tets that Verdict's
 * hex scaled Jacobian and CalculiX's corner check measure).
 *
 * Per tet, with F = Ds Dm^-1 relative to the rest shape and D = det F:
 *   chi(D, eps) = (D + sqrt(eps^2 + D^2)) / 2       (> 0 for every D; -> max(D, 0) as eps -> 0)
 *   f = (1 - theta) tr(F^T F) / chi^(2/3) + theta (D^2 + 1) / chi
 * The shape term is >= 3 with equality for similarities; the volume term is >= 2 with
 * equality at D = 1; both stay finite on inverted tets for eps > 0 and grow without bound as
 * eps -> 0 there, so lowering eps pushes a tangled mesh to a valid one. */
#include "losses.h"
#include "tet_grad.h"
#include "tensor/geom3.h"
#include "tensor/op.h"
#include <math.h>
#include <string.h>

/* ---- tets of a hex mesh ----------------------------------------------------------------- */

/* Verdict's corner edges: corner k, its three neighbours (a, b, c) with det(a-k, b-k, c-k) */
static const int hex_corner[8][4] = {{0, 1, 3, 4}, {1, 2, 0, 5}, {2, 3, 1, 6}, {3, 0, 2, 7},
                                     {4, 7, 5, 0}, {5, 4, 6, 1}, {6, 5, 7, 2}, {7, 6, 4, 3}};

void hg_hex_corner_tets(const int64_t *hexes, int64_t n_hex, int64_t *tets) {
    for (int64_t h = 0; h < n_hex; h++)
        for (int k = 0; k < 8; k++)
            for (int j = 0; j < 4; j++) tets[32 * h + 4 * k + j] = hexes[8 * h + hex_corner[k][j]];
}

void hg_hex_validity_tets(const int64_t *hexes, int64_t n_hex, int64_t *tets) {
    int64_t split[24], corner[32];
    for (int64_t h = 0; h < n_hex; h++) {
        hg_hex_to_tets(hexes + 8 * h, 1, split);
        hg_hex_corner_tets(hexes + 8 * h, 1, corner);
        memcpy(tets + 4 * HG_VALIDITY_TETS_PER_HEX * h, split, sizeof split);
        memcpy(tets + 4 * HG_VALIDITY_TETS_PER_HEX * h + 24, corner, sizeof corner);
    }
}

/* ---- one tet ---------------------------------------------------------------------------- */

/* (D + r) / 2 with r = sqrt(eps^2 + D^2), written as eps^2 / (2 (r - D)) for D < 0, where the
 * sum would cancel (an inverted tet at small eps). */
double hg_validity_chi(double D, double eps) {
    double r = sqrt(eps * eps + D * D);
    return D >= 0 ? (D + r) / 2 : eps * eps / (2 * (r - D));
}

/* f(F) and, if G != NULL, G = df/dF. With s = tr(F^T F), chi' = dchi/dD = (1 + D/r)/2 = chi/r:
 *   d/dF [s chi^(-2/3)]       = 2 F chi^(-2/3) - (2/3) s chi^(-5/3) chi' cof
 *   d/dF [(D^2 + 1) chi^(-1)] = (2 D / chi - (D^2 + 1) chi' / chi^2) cof */
double hg_validity_tet(const double F[9], double eps, double theta, double G[9]) {
    double D = hg_det3(F), s = 0;
    for (int k = 0; k < 9; k++) s += F[k] * F[k];
    double chi = hg_validity_chi(D, eps);
    double c23 = cbrt(chi * chi);                      /* chi^(2/3) */
    double f = (1 - theta) * s / c23 + theta * (D * D + 1) / chi;
    if (G) {
        double dchi = chi / sqrt(eps * eps + D * D);
        double a = 2 * (1 - theta) / c23;              /* coefficient of F */
        double b = -(1 - theta) * (2.0 / 3.0) * s / (c23 * chi) * dchi +
                   theta * (2 * D / chi - (D * D + 1) * dchi / (chi * chi));  /* of cof */
        double cof[9];
        hg_cofactor3(F, cof);
        for (int k = 0; k < 9; k++) G[k] = a * F[k] + b * cof[k];
    }
    return f;
}

/* ---- the op ----------------------------------------------------------------------------- */

typedef struct validity_node {
    const hg_tet_rest *rest;
    const void *G;          /* (T, 9) df/dF per tet, in X's dtype */
} validity_node;

static int check_opts(const hg_validity_opts *o) {
    if (!(o->eps > 0) || !isfinite(o->eps)) return hg_fail("hg_validity: eps must be > 0 and finite, got %g", o->eps);
    if (!(o->theta >= 0 && o->theta <= 1)) return hg_fail("hg_validity: theta must be in [0, 1], got %g", o->theta);
    return 0;
}

/* X (V,3) -> () mean over tets of f(F_t) */
hg_tensor *hg_validity(hg_ctx *c, hg_tensor *X, const hg_tet_rest *rest, const hg_validity_opts *o) {
    if (!X) return NULL;
    hg_validity_opts d = hg_validity_defaults();
    if (!o) o = &d;
    if (check_opts(o) || hg_tet_check_nodes("hg_validity", X, rest)) return NULL;
    int64_t T = rest->n_tets;
    bool keep = c->grad_enabled && X->requires_grad;
    hg_tensor *out = hg_out(c, X->dtype, 0, NULL);
    void *Gv = keep ? hg_alloc(c, hg_dtype_size(X->dtype) * 9 * (size_t)T) : NULL;
    if (!out || (keep && !Gv)) return NULL;
    double total = 0, eps = o->eps, theta = o->theta;
    HG_DISPATCH(X->dtype, {
        const real *x = X->data;
        real *G = Gv;
        /* the mean in fixed chunks: the same bits whatever the thread count (HG_DET_SUM) */
        HG_DET_SUM(T, T > 4096, t, total, {
            const int64_t *tv = rest->tets + 4 * t;
            const double *dmi = rest->dm_inv + 9 * t;
            double Ds[9], F[9], g[9];
            for (int k = 0; k < 3; k++)
                for (int i = 0; i < 3; i++) Ds[3 * i + k] = (double)x[3 * tv[k + 1] + i] - x[3 * tv[0] + i];
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++)
                    F[3 * i + j] = Ds[3 * i] * dmi[j] + Ds[3 * i + 1] * dmi[3 + j] + Ds[3 * i + 2] * dmi[6 + j];
            acc += hg_validity_tet(F, eps, theta, G ? g : NULL);
            if (G)
                for (int k = 0; k < 9; k++) G[9 * t + k] = (real)g[k];
        });
    });
    hg_tensor_set(out, 0, total / (double)T);
    validity_node *p = NULL;
    if (keep) {
        p = hg_alloc(c, sizeof *p);
        if (!p) return NULL;
        *p = (validity_node){rest, Gv};
    }
    return hg_record(c, HG_OP_VALIDITY, out, 1, &X, p);
}

/* L = (1/T) sum_t f(F_t), F_t = Ds_t Dm_t^-1: dL/dF_t = G_t / T (G saved by the forward),
 * then through Ds to the node gradients as ARAP's (tet_grad.h). */
void hg_validity_backward(hg_ctx *c, hg_node *n) {
    const validity_node *p = n->params;
    hg_tet_mean_backward(c, n, p->rest, p->G);
}
