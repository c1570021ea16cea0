/* Baseline regularizers of the paper: bending energy of the dense field (U-Net baseline) and
 * PyTorch3D's mesh edge loss, normal consistency and uniform Laplacian smoothing (GCN
 * baseline). Each is one fused op with its own backward. Mesh topology (unique edges, faces
 * per edge) is rebuilt per call: O(F log F), small next to the rest of a training step. */
#include "losses.h"
#include "nn/nn.h"
#include "tensor/geom3.h"
#include "tensor/op.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- bending energy ---------------------------------------------------------------------- */

typedef struct bending_node { double scale; } bending_node;

static int bending_check(const hg_tensor *u) {
    char sh[96];
    if (u->ndim != 5 || u->shape[2] < 3 || u->shape[3] < 3 || u->shape[4] < 3)
        return hg_fail("hg_bending_energy: u must be (N, C, D, H, W) with D, H, W >= 3, got %s",
                       hg_tensor_shape_str(u, sh, sizeof sh));
    if (u->numel == 0) return hg_fail("hg_bending_energy: empty field");
    return 0;
}

/* u (N,C,D,H,W). For one channel volume and interior voxel (i,j,k), the six second
 * differences, in the order xx, yy, zz, xy, xz, yz (x = D axis, y = H, z = W). */
#define BEND_TERMS(real, v, i, j, k, sD, sH, t)                                             \
    do {                                                                                    \
        const real *p_ = (v) + (i) * (sD) + (j) * (sH) + (k);                               \
        double c_ = p_[0];                                                                  \
        t[0] = (double)p_[sD] - 2 * c_ + p_[-(sD)];                                         \
        t[1] = (double)p_[sH] - 2 * c_ + p_[-(sH)];                                         \
        t[2] = (double)p_[1] - 2 * c_ + p_[-1];                                             \
        t[3] = ((double)p_[sD + sH] - p_[sD - sH] - p_[-(sD) + sH] + p_[-(sD) - sH]) / 4;   \
        t[4] = ((double)p_[sD + 1] - p_[sD - 1] - p_[-(sD) + 1] + p_[-(sD) - 1]) / 4;       \
        t[5] = ((double)p_[sH + 1] - p_[sH - 1] - p_[-(sH) + 1] + p_[-(sH) - 1]) / 4;       \
    } while (0)

hg_tensor *hg_bending_energy(hg_ctx *c, hg_tensor *u) {
    if (!u) return NULL;
    if (bending_check(u)) return NULL;
    int64_t NC = u->shape[0] * u->shape[1], D = u->shape[2], H = u->shape[3], W = u->shape[4];
    int64_t sD = H * W, sH = W, interior = (D - 2) * (H - 2) * (W - 2);
    double scale = 1.0 / ((double)NC * (double)interior), total = 0;
    HG_DISPATCH(u->dtype, {
        const real *ud = u->data;
        /* one term per interior plane (ch, i): a sum that does not depend on the threads */
        HG_DET_SUM(NC * (D - 2), NC * interior > 65536, plane, total, {
            const int64_t ch = plane / (D - 2), i = 1 + plane % (D - 2);
            const real *v = ud + ch * D * sD;
            double t[6];
            for (int64_t j = 1; j < H - 1; j++)
                for (int64_t k = 1; k < W - 1; k++) {
                    BEND_TERMS(real, v, i, j, k, sD, sH, t);
                    acc += t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + 2 * (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]);
                }
        });
    });
    hg_tensor *out = hg_out(c, u->dtype, 0, NULL);
    if (!out) return NULL;
    hg_tensor_set(out, 0, total * scale);
    bending_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    p->scale = scale;
    return hg_record(c, HG_OP_BENDING_ENERGY, out, 1, &u, p);
}

/* E = scale sum (t_xx^2 + ... + 2 t_xy^2 ...): dE/dt_aa = 2 scale t_aa, dE/dt_ab = 4 scale t_ab;
 * each t is a fixed stencil of u, so its derivative is scattered back along that stencil
 * (serially within a channel, channels in parallel). */
void hg_bending_energy_backward(hg_ctx *c, hg_node *n) {
    hg_tensor *u = n->in[0], *gu = hg_grad(c, u);
    if (!gu) return;
    double s = ((const bending_node *)n->params)->scale * hg_tensor_get(n->out->grad, 0);
    int64_t NC = u->shape[0] * u->shape[1], D = u->shape[2], H = u->shape[3], W = u->shape[4];
    int64_t sD = H * W, sH = W;
    HG_DISPATCH(u->dtype, {
        const real *ud = u->data;
        real *gd = gu->data;
        _Pragma("omp parallel for schedule(static) if (NC > 1 && NC * D * sD > 65536)")
        for (int64_t ch = 0; ch < NC; ch++) {
            const real *v = ud + ch * D * sD;
            real *g = gd + ch * D * sD;
            double t[6];
            for (int64_t i = 1; i < D - 1; i++)
                for (int64_t j = 1; j < H - 1; j++)
                    for (int64_t k = 1; k < W - 1; k++) {
                        BEND_TERMS(real, v, i, j, k, sD, sH, t);
                        real *q = g + i * sD + j * sH + k;
                        double a = 2 * s * t[0], b = 2 * s * t[1], cz = 2 * s * t[2];
                        q[sD] += (real)a; q[0] += (real)(-2 * a); q[-sD] += (real)a;
                        q[sH] += (real)b; q[0] += (real)(-2 * b); q[-sH] += (real)b;
                        q[1] += (real)cz; q[0] += (real)(-2 * cz); q[-1] += (real)cz;
                        double xy = s * t[3], xz = s * t[4], yz = s * t[5]; /* 4 s t / 4 */
                        q[sD + sH] += (real)xy; q[sD - sH] -= (real)xy; q[-sD + sH] -= (real)xy; q[-sD - sH] += (real)xy;
                        q[sD + 1] += (real)xz; q[sD - 1] -= (real)xz; q[-sD + 1] -= (real)xz; q[-sD - 1] += (real)xz;
                        q[sH + 1] += (real)yz; q[sH - 1] -= (real)yz; q[-sH + 1] -= (real)yz; q[-sH - 1] += (real)yz;
                    }
        }
    });
}

/* ---- mesh topology -------------------------------------------------------------------- */

/* One (edge, face) incidence: the edge's sorted vertices and the face's third vertex. */
typedef struct edge_ref { int64_t a, b, opp, face; } edge_ref;

static int edge_ref_cmp(const void *x, const void *y) {
    const edge_ref *p = x, *q = y;
    if (p->a != q->a) return p->a < q->a ? -1 : 1;
    if (p->b != q->b) return p->b < q->b ? -1 : 1;
    return p->face < q->face ? -1 : p->face > q->face;
}

static int mesh_check(const char *op, const hg_tensor *verts, const int64_t *faces, int64_t n_faces) {
    char sh[96];
    if (verts->ndim != 2 || verts->shape[1] != 3)
        return hg_fail("%s: verts must be (V, 3), got %s", op, hg_tensor_shape_str(verts, sh, sizeof sh));
    if (!faces || n_faces < 1) return hg_fail("%s: no faces", op);
    int64_t V = verts->shape[0];
    for (int64_t i = 0; i < 3 * n_faces; i++)
        if (faces[i] < 0 || faces[i] >= V)
            return hg_fail("%s: face %lld has vertex %lld outside [0, %lld)", op, (long long)(i / 3), (long long)faces[i], (long long)V);
    for (int64_t i = 0; i < verts->numel; i++)
        if (!isfinite(hg_tensor_get(verts, i))) return hg_fail("%s: vertex %lld is not finite", op, (long long)(i / 3));
    return 0;
}

/* (3F) sorted edge incidences in `a` */
static edge_ref *edge_refs(hg_arena *a, const int64_t *faces, int64_t n_faces) {
    edge_ref *r = hg_arena_alloc(a, sizeof *r * 3 * (size_t)n_faces);
    if (!r) return NULL;
    for (int64_t f = 0; f < n_faces; f++)
        for (int k = 0; k < 3; k++) {
            int64_t u = faces[3 * f + k], v = faces[3 * f + (k + 1) % 3], o = faces[3 * f + (k + 2) % 3];
            r[3 * f + k] = (edge_ref){u < v ? u : v, u < v ? v : u, o, f};
        }
    qsort(r, 3 * (size_t)n_faces, sizeof *r, edge_ref_cmp);
    return r;
}

/* unique edges (E, 2) from sorted refs; returns E */
static int64_t unique_edges(const edge_ref *r, int64_t n_ref, int64_t *edges) {
    int64_t E = 0;
    for (int64_t i = 0; i < n_ref; i++)
        if (i == 0 || r[i].a != r[i - 1].a || r[i].b != r[i - 1].b) {
            edges[2 * E] = r[i].a;
            edges[2 * E + 1] = r[i].b;
            E++;
        }
    return E;
}

/* ---- edge loss ---------------------------------------------------------------------------- */

typedef struct edge_node { int64_t E; int64_t *edges; double target; } edge_node;

hg_tensor *hg_mesh_edge_loss(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces,
                             double target_length) {
    if (!verts) return NULL;
    if (mesh_check("hg_mesh_edge_loss", verts, faces, n_faces)) return NULL;
    size_t mark = hg_arena_mark(c->scratch);
    edge_ref *r = edge_refs(c->scratch, faces, n_faces);
    int64_t *edges = hg_arena_alloc(c->step, sizeof(int64_t) * 6 * (size_t)n_faces);
    hg_tensor *out = hg_out(c, verts->dtype, 0, NULL);
    if (!r || !edges || !out) { hg_arena_release(c->scratch, mark); return NULL; }
    int64_t E = unique_edges(r, 3 * n_faces, edges);
    hg_arena_release(c->scratch, mark);
    double total = 0;
    for (int64_t e = 0; e < E; e++) {
        double d2 = 0;
        for (int k = 0; k < 3; k++) {
            double d = hg_tensor_get(verts, 3 * edges[2 * e] + k) - hg_tensor_get(verts, 3 * edges[2 * e + 1] + k);
            d2 += d * d;
        }
        double l = sqrt(d2) - target_length;
        total += l * l;
    }
    hg_tensor_set(out, 0, total / (double)E);
    edge_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (edge_node){E, edges, target_length};
    return hg_record(c, HG_OP_MESH_EDGE_LOSS, out, 1, &verts, p);
}

/* L = (1/E) sum (|d_e| - t)^2, d_e = v_a - v_b: dL/dv_a = (2/E)(|d| - t) d/|d| = -dL/dv_b
 * (taken as 0 at |d| = 0 when t = 0, where (|d| - t)^2 = |d|^2 has gradient 2 d / E = 0). */
void hg_mesh_edge_loss_backward(hg_ctx *c, hg_node *n) {
    const edge_node *p = n->params;
    hg_tensor *verts = n->in[0], *gv = hg_grad(c, verts);
    if (!gv) return;
    double g = hg_tensor_get(n->out->grad, 0) / (double)p->E;
    for (int64_t e = 0; e < p->E; e++) {
        int64_t a = p->edges[2 * e], b = p->edges[2 * e + 1];
        double d[3], d2 = 0;
        for (int k = 0; k < 3; k++) {
            d[k] = hg_tensor_get(verts, 3 * a + k) - hg_tensor_get(verts, 3 * b + k);
            d2 += d[k] * d[k];
        }
        double len = sqrt(d2);
        double f = p->target == 0 ? 2 * g : (len > 0 ? 2 * g * (len - p->target) / len : 0);
        for (int k = 0; k < 3; k++) {
            hg_tensor_set(gv, 3 * a + k, hg_tensor_get(gv, 3 * a + k) + f * d[k]);
            hg_tensor_set(gv, 3 * b + k, hg_tensor_get(gv, 3 * b + k) - f * d[k]);
        }
    }
}

/* ---- normal consistency ------------------------------------------------------------------- */

/* One pair of faces sharing the edge (v0, v1), with opposite vertices a (first face) and b. */
typedef struct nc_pair { int64_t v0, v1, a, b; } nc_pair;
typedef struct nc_node { int64_t n; nc_pair *pairs; } nc_node;

#define NC_EPS 1e-8 /* torch.cosine_similarity's default eps */

/* For one pair: e = v1 - v0, p = a - v0, q = b - v0, n0 = e x p, n1 = -(e x q) = q x e,
 * cos = n0.n1 / (max(|n0|, eps) max(|n1|, eps)); returns 1 - cos and, if grad != NULL, adds
 * g * d(1 - cos)/d(v0, v1, a, b) into grad[4][3]. */
static double nc_term(const double *v0, const double *v1, const double *a, const double *b, double g, double grad[4][3]) {
    double e[3], p[3], q[3], n0[3], n1[3];
    for (int k = 0; k < 3; k++) { e[k] = v1[k] - v0[k]; p[k] = a[k] - v0[k]; q[k] = b[k] - v0[k]; }
    hg_cross3(e, p, n0);
    hg_cross3(q, e, n1);
    double l0 = sqrt(n0[0] * n0[0] + n0[1] * n0[1] + n0[2] * n0[2]), l1 = sqrt(n1[0] * n1[0] + n1[1] * n1[1] + n1[2] * n1[2]);
    double m0 = fmax(l0, NC_EPS), m1 = fmax(l1, NC_EPS);
    double dot = n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2];
    double cosv = dot / (m0 * m1);
    if (grad) {
        /* d(-cos)/dn0 = -(n1 / (m0 m1) - cos n0 / l0^2 [if l0 > eps]), likewise for n1 */
        double gn0[3], gn1[3];
        for (int k = 0; k < 3; k++) {
            gn0[k] = -g * (n1[k] / (m0 * m1) - (l0 > NC_EPS ? cosv * n0[k] / (l0 * l0) : 0));
            gn1[k] = -g * (n0[k] / (m0 * m1) - (l1 > NC_EPS ? cosv * n1[k] / (l1 * l1) : 0));
        }
        /* n0 = e x p: de = p x gn0, dp = gn0 x e;  n1 = q x e: dq = e x gn1, de += gn1 x q */
        double ge[3], gp[3], gq[3], t[3];
        hg_cross3(p, gn0, ge);
        hg_cross3(gn0, e, gp);
        hg_cross3(e, gn1, gq);
        hg_cross3(gn1, q, t);
        for (int k = 0; k < 3; k++) {
            ge[k] += t[k];
            grad[1][k] += ge[k];                       /* e = v1 - v0 */
            grad[2][k] += gp[k];                       /* p = a - v0 */
            grad[3][k] += gq[k];                       /* q = b - v0 */
            grad[0][k] -= ge[k] + gp[k] + gq[k];
        }
    }
    return 1 - cosv;
}

hg_tensor *hg_mesh_normal_consistency(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces) {
    if (!verts) return NULL;
    if (mesh_check("hg_mesh_normal_consistency", verts, faces, n_faces)) return NULL;
    size_t mark = hg_arena_mark(c->scratch);
    int64_t n_ref = 3 * n_faces;
    edge_ref *r = edge_refs(c->scratch, faces, n_faces);
    hg_tensor *out = hg_out(c, verts->dtype, 0, NULL);
    if (!r || !out) { hg_arena_release(c->scratch, mark); return NULL; }
    /* count pairs: an edge with k faces gives k (k - 1) / 2 */
    int64_t n_pairs = 0;
    for (int64_t i = 0, j; i < n_ref; i = j) {
        for (j = i + 1; j < n_ref && r[j].a == r[i].a && r[j].b == r[i].b; j++) {}
        n_pairs += (j - i) * (j - i - 1) / 2;
    }
    nc_pair *pairs = hg_arena_alloc(c->step, sizeof *pairs * (size_t)(n_pairs ? n_pairs : 1));
    if (!pairs) { hg_arena_release(c->scratch, mark); return NULL; }
    int64_t m = 0;
    for (int64_t i = 0, j; i < n_ref; i = j) {
        for (j = i + 1; j < n_ref && r[j].a == r[i].a && r[j].b == r[i].b; j++) {}
        for (int64_t s = i; s < j; s++)
            for (int64_t t = s + 1; t < j; t++) pairs[m++] = (nc_pair){r[i].a, r[i].b, r[s].opp, r[t].opp};
    }
    hg_arena_release(c->scratch, mark);
    double total = 0;
    const int64_t V = verts->shape[0];
    double *vd = hg_arena_alloc(c->scratch, sizeof(double) * 3 * (size_t)V);
    if (!vd) return NULL;
    for (int64_t i = 0; i < 3 * V; i++) vd[i] = hg_tensor_get(verts, i);
    for (int64_t k = 0; k < n_pairs; k++)
        total += nc_term(vd + 3 * pairs[k].v0, vd + 3 * pairs[k].v1, vd + 3 * pairs[k].a, vd + 3 * pairs[k].b, 0, NULL);
    hg_arena_release(c->scratch, mark);
    hg_tensor_set(out, 0, n_pairs ? total / (double)n_pairs : 0);
    nc_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (nc_node){n_pairs, pairs};
    return hg_record(c, HG_OP_MESH_NORMAL_CONSISTENCY, out, 1, &verts, p);
}

void hg_mesh_normal_consistency_backward(hg_ctx *c, hg_node *n) {
    const nc_node *p = n->params;
    hg_tensor *verts = n->in[0], *gv = hg_grad(c, verts);
    if (!gv || p->n == 0) return;
    double g = hg_tensor_get(n->out->grad, 0) / (double)p->n;
    const int64_t V = verts->shape[0];
    size_t mark = hg_arena_mark(c->scratch);
    double *vd = hg_arena_alloc(c->scratch, sizeof(double) * 3 * (size_t)V);
    if (!vd) return;
    for (int64_t i = 0; i < 3 * V; i++) vd[i] = hg_tensor_get(verts, i);
    for (int64_t k = 0; k < p->n; k++) {
        const nc_pair *q = p->pairs + k;
        double grad[4][3] = {{0}};
        nc_term(vd + 3 * q->v0, vd + 3 * q->v1, vd + 3 * q->a, vd + 3 * q->b, g, grad);
        const int64_t id[4] = {q->v0, q->v1, q->a, q->b};
        for (int j = 0; j < 4; j++)
            for (int d = 0; d < 3; d++) hg_tensor_set(gv, 3 * id[j] + d, hg_tensor_get(gv, 3 * id[j] + d) + grad[j][d]);
    }
    hg_arena_release(c->scratch, mark);
}

/* ---- uniform Laplacian smoothing --------------------------------------------------------- */

typedef struct lap_node {
    int64_t V;
    int64_t *start, *nbr;   /* CSR adjacency (unique neighbours) */
    double *lv;             /* (V, 3) L v */
} lap_node;

hg_tensor *hg_mesh_laplacian_smoothing(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces) {
    if (!verts) return NULL;
    if (mesh_check("hg_mesh_laplacian_smoothing", verts, faces, n_faces)) return NULL;
    const int64_t V = verts->shape[0];
    size_t mark = hg_arena_mark(c->scratch);
    edge_ref *r = edge_refs(c->scratch, faces, n_faces);
    int64_t *edges = hg_arena_alloc(c->scratch, sizeof(int64_t) * 6 * (size_t)n_faces);
    int64_t *start = hg_arena_calloc(c->step, sizeof(int64_t) * ((size_t)V + 1));
    int64_t *nbr = hg_arena_alloc(c->step, sizeof(int64_t) * 6 * (size_t)n_faces);
    int64_t *fill = hg_arena_alloc(c->scratch, sizeof(int64_t) * (size_t)V);
    double *lv = hg_arena_alloc(c->step, sizeof(double) * 3 * (size_t)V);
    hg_tensor *out = hg_out(c, verts->dtype, 0, NULL);
    if (!r || !edges || !start || !nbr || !fill || !lv || !out) { hg_arena_release(c->scratch, mark); return NULL; }
    int64_t E = unique_edges(r, 3 * n_faces, edges);
    for (int64_t e = 0; e < E; e++) { start[edges[2 * e] + 1]++; start[edges[2 * e + 1] + 1]++; }
    for (int64_t v = 0; v < V; v++) start[v + 1] += start[v];
    memcpy(fill, start, sizeof(int64_t) * (size_t)V);
    for (int64_t e = 0; e < E; e++) {
        nbr[fill[edges[2 * e]]++] = edges[2 * e + 1];
        nbr[fill[edges[2 * e + 1]]++] = edges[2 * e];
    }
    hg_arena_release(c->scratch, mark);
    double total = 0;
    for (int64_t v = 0; v < V; v++) {
        int64_t deg = start[v + 1] - start[v];
        double m[3] = {0, 0, 0};
        for (int64_t e = start[v]; e < start[v + 1]; e++)
            for (int k = 0; k < 3; k++) m[k] += hg_tensor_get(verts, 3 * nbr[e] + k);
        double n2 = 0;
        for (int k = 0; k < 3; k++) {
            lv[3 * v + k] = (deg ? m[k] / (double)deg : 0) - hg_tensor_get(verts, 3 * v + k);
            n2 += lv[3 * v + k] * lv[3 * v + k];
        }
        total += sqrt(n2);
    }
    hg_tensor_set(out, 0, total / (double)V);
    lap_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (lap_node){V, start, nbr, lv};
    return hg_record(c, HG_OP_MESH_LAPLACIAN, out, 1, &verts, p);
}

/* L = (1/V) sum_i |l_i|, l_i = (1/deg_i) sum_{j in N(i)} v_j - v_i. With h_i = (g/V) l_i/|l_i|
 * (0 at l_i = 0): g v_i -= h_i, and g v_j += h_i / deg_i for each neighbour j of i. */
void hg_mesh_laplacian_smoothing_backward(hg_ctx *c, hg_node *n) {
    const lap_node *p = n->params;
    hg_tensor *gv = hg_grad(c, n->in[0]);
    if (!gv) return;
    double g = hg_tensor_get(n->out->grad, 0) / (double)p->V;
    for (int64_t v = 0; v < p->V; v++) {
        const double *l = p->lv + 3 * v;
        double len = sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
        if (!(len > 0)) continue;
        double h[3] = {g * l[0] / len, g * l[1] / len, g * l[2] / len};
        int64_t deg = p->start[v + 1] - p->start[v];
        for (int k = 0; k < 3; k++) hg_tensor_set(gv, 3 * v + k, hg_tensor_get(gv, 3 * v + k) - h[k]);
        for (int64_t e = p->start[v]; e < p->start[v + 1]; e++)
            for (int k = 0; k < 3; k++)
                hg_tensor_set(gv, 3 * p->nbr[e] + k, hg_tensor_get(gv, 3 * p->nbr[e] + k) + h[k] / (double)deg);
    }
}

/* ---- the authors' forms (danpak94/Deep-Cardiac-Volumetric-Mesh, eval_helper.py) ----------
 * Composed from engine ops (conv3d, index_select, sqrt, max_axis, ...), so their backward is
 * those ops' backward; float64 gradchecks and torch fixtures in tests/test_losses_regularizers.c. */

/* The 3x3x3 Sobel kernels of get_squared_2nd_deriv_displacement_field as (3, 1, 3, 3, 3)
 * (out = x, y, z; cross-correlation as F.conv3d): with s = (-1, 0, 1), t = (1, 2, 1) over
 * kernel axes (d0, d1, d2) = (D, H, W): x = 1 (d0) t (d1) s (d2), y = 1 (d0) s (d1) t (d2),
 * z = s (d0) t (d1) 1 (d2). */
static hg_tensor *sobel_kernels(hg_ctx *c, hg_dtype dt) {
    static const double s[3] = {-1, 0, 1}, t[3] = {1, 2, 1};
    double k[81];
    for (int a = 0; a < 3; a++)
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                k[0 * 27 + 9 * a + 3 * i + j] = t[i] * s[j];
                k[1 * 27 + 9 * a + 3 * i + j] = s[i] * t[j];
                k[2 * 27 + 9 * a + 3 * i + j] = s[a] * t[i];
            }
    return hg_tensor_from(c->step, dt, 5, (int64_t[]){3, 1, 3, 3, 3}, k);
}

hg_tensor *hg_bending_sobel(hg_ctx *c, hg_tensor *u) {
    if (!u) return NULL;
    if (bending_check(u)) return NULL;
    int64_t nc = u->shape[0] * u->shape[1], D = u->shape[2], H = u->shape[3], W = u->shape[4];
    hg_tensor *K = sobel_kernels(c, u->dtype);
    /* first derivatives g[nc, a] = sobel_a * u[nc], then h[nc, a, b] = sobel_b * g[nc, a] */
    hg_tensor *g = hg_conv3d(c, hg_reshape(c, u, 5, (int64_t[]){nc, 1, D, H, W}), K, NULL, HG_CONV_ARGS(1, 1));
    hg_tensor *h = hg_conv3d(c, hg_reshape(c, g, 5, (int64_t[]){nc * 3, 1, D, H, W}), K, NULL, HG_CONV_ARGS(1, 1));
    h = hg_reshape(c, h, 4, (int64_t[]){nc, 3, 3, D * H * W});
    /* xx + yy + zz + 2 (xy + xz + yz): the (a, b) pairs with a <= b, off-diagonal twice */
    static const double pair_w[9] = {1, 2, 2, 0, 1, 2, 0, 0, 1};
    hg_tensor *w = hg_tensor_from(c->step, u->dtype, 3, (int64_t[]){3, 3, 1}, pair_w);
    hg_tensor *s = hg_sum(c, hg_mul(c, hg_mul(c, h, h), w));
    if (!s) return NULL;
    if (hg_tensor_item(s) == 0) s = hg_add_scalar(c, s, 1e-6); /* as theirs: sqrt(0 + eps) */
    return hg_sqrt(c, s);
}

/* |X[a] - X[b]| for the edges (E, 2): (E). */
static hg_tensor *edge_lengths(hg_ctx *c, hg_tensor *X, const int64_t *ia, const int64_t *ib, int64_t n) {
    hg_tensor *d = hg_sub(c, hg_index_select(c, X, 0, ia, n), hg_index_select(c, X, 0, ib, n));
    return hg_sqrt(c, hg_sum_axis(c, hg_mul(c, d, d), 1, false));
}

hg_tensor *hg_edge_correspondence(hg_ctx *c, hg_tensor *verts, hg_tensor *rest, const int64_t *edges, int64_t n_edges) {
    if (!verts || !rest) return NULL;
    char a[96], b[96];
    if (verts->ndim != 2 || verts->shape[1] != 3 || rest->ndim != 2 || rest->shape[0] != verts->shape[0] ||
        rest->shape[1] != 3) {
        hg_fail("hg_edge_correspondence: verts %s and rest %s must both be (V, 3)", hg_tensor_shape_str(verts, a, sizeof a),
                hg_tensor_shape_str(rest, b, sizeof b));
        return NULL;
    }
    if (n_edges < 1 || !edges) { hg_fail("hg_edge_correspondence: no edges"); return NULL; }
    int64_t *ia = malloc(sizeof(int64_t) * 2 * (size_t)n_edges), *ib = ia ? ia + n_edges : NULL;
    if (!ia) { hg_fail("hg_edge_correspondence: out of memory"); return NULL; }
    for (int64_t e = 0; e < n_edges; e++) {
        ia[e] = edges[2 * e], ib[e] = edges[2 * e + 1];
        if (ia[e] < 0 || ia[e] >= verts->shape[0] || ib[e] < 0 || ib[e] >= verts->shape[0]) {
            free(ia);
            hg_fail("hg_edge_correspondence: edge %lld (%lld, %lld) is out of range for %lld vertices", (long long)e,
                    (long long)edges[2 * e], (long long)edges[2 * e + 1], (long long)verts->shape[0]);
            return NULL;
        }
    }
    bool was = hg_set_grad_enabled(c, false); /* the rest shape is a constant */
    hg_tensor *l0 = edge_lengths(c, rest, ia, ib, n_edges);
    hg_tensor *r = l0 ? hg_div(c, l0, hg_max_axis(c, l0, 0, false)) : NULL;
    hg_set_grad_enabled(c, was);
    hg_tensor *l = edge_lengths(c, verts, ia, ib, n_edges);
    free(ia);
    if (!r || !l) return NULL;
    hg_tensor *d = hg_sub(c, r, hg_div(c, l, hg_max_axis(c, l, 0, false)));
    return hg_scale(c, hg_sum(c, hg_mul(c, d, d)), 1.0 / (double)n_edges);
}
