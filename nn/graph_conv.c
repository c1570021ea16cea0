/* Graph convolution on an undirected graph, as PyTorch3D's GraphConv:
 *   out_i = W0 x_i + b0 + sum_{j in N(i)} (W1 x_j + b1)
 * with no degree normalization (b1 is added once per neighbour, deg(i) times). The
 * neighbourhood sum is a CSR gather (every undirected edge stored both ways), so each node's
 * sum is owned by one thread: no atomics. The dense parts are GEMMs. */
#include "nn.h"
#include "tensor/op.h"
#include <cblas.h>
#include <string.h>

/* edges (E,2) -> CSR with both directions of every edge, neighbours in edge order. */
hg_graph *hg_graph_from_edges(hg_arena *a, int64_t n_nodes, const int64_t *edges, int64_t n_edges) {
    if (!a) { hg_fail("graph_from_edges: no arena given"); return NULL; }
    if (n_nodes < 0 || n_edges < 0) {
        hg_fail("graph_from_edges: negative size (%lld nodes, %lld edges)", (long long)n_nodes,
                (long long)n_edges);
        return NULL;
    }
    if (n_edges > 0 && !edges) { hg_fail("graph_from_edges: edge list is NULL"); return NULL; }
    for (int64_t e = 0; e < n_edges; e++)
        for (int k = 0; k < 2; k++)
            if (edges[2 * e + k] < 0 || edges[2 * e + k] >= n_nodes) {
                hg_fail("graph_from_edges: edge %lld has node %lld, outside [0, %lld)", (long long)e,
                        (long long)edges[2 * e + k], (long long)n_nodes);
                return NULL;
            }
    hg_graph *g = hg_arena_alloc(a, sizeof *g);
    int64_t *row_ptr = hg_arena_calloc(a, sizeof(int64_t) * (size_t)(n_nodes + 1));
    int64_t *col = hg_arena_alloc(a, sizeof(int64_t) * (size_t)(2 * n_edges + 1));
    int64_t *fill = hg_arena_calloc(a, sizeof(int64_t) * (size_t)(n_nodes + 1));
    if (!g || !row_ptr || !col || !fill) return NULL;
    for (int64_t e = 0; e < n_edges; e++) {
        row_ptr[edges[2 * e] + 1]++;
        row_ptr[edges[2 * e + 1] + 1]++;
    }
    for (int64_t i = 0; i < n_nodes; i++) row_ptr[i + 1] += row_ptr[i];
    for (int64_t e = 0; e < n_edges; e++) {
        const int64_t u = edges[2 * e], v = edges[2 * e + 1];
        col[row_ptr[u] + fill[u]++] = v;  /* u receives from v */
        col[row_ptr[v] + fill[v]++] = u;  /* and v from u */
    }
    *g = (hg_graph){n_nodes, n_edges, row_ptr, col};
    return g;
}

/* Where the optional biases sit among the node's inputs (x, w0[, b0], w1[, b1]); -1 absent. */
typedef struct graph_conv_saved {
    const hg_graph *g;
    int w1_in, b0_in, b1_in;
} graph_conv_saved;

/* C (M,N) (+)= op(A) op(B) in the dtype of the data, row-major. */
static void gemm(hg_dtype dt, bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K,
                 const void *A, int64_t lda, const void *B, int64_t ldb, double beta, void *C, int64_t ldc) {
    if (M == 0 || N == 0) return;
    const enum CBLAS_TRANSPOSE ta = trans_a ? CblasTrans : CblasNoTrans, tb = trans_b ? CblasTrans : CblasNoTrans;
    if (dt == HG_F32)
        cblas_sgemm(CblasRowMajor, ta, tb, (int)M, (int)N, (int)K, 1.0f, A, (int)lda, B, (int)ldb,
                    (float)beta, C, (int)ldc);
    else
        cblas_dgemm(CblasRowMajor, ta, tb, (int)M, (int)N, (int)K, 1.0, A, (int)lda, B, (int)ldb,
                    beta, C, (int)ldc);
}

/* dst_i (+)= sum_{j in N(i)} src_j over rows of F features. src, dst (V,F). OpenMP over nodes. */
static void neighbour_sum(const hg_graph *g, hg_dtype dt, const void *src, void *dst, int64_t F) {
    const int64_t V = g->n_nodes;
    HG_DISPATCH(dt, {
        const real *s = src;
        real *d = dst;
        _Pragma("omp parallel for schedule(static)")
        for (int64_t i = 0; i < V; i++) {
            real *di = d + i * F;
            for (int64_t e = g->row_ptr[i]; e < g->row_ptr[i + 1]; e++) {
                const real *sj = s + g->col[e] * F;
                for (int64_t f = 0; f < F; f++) di[f] += sj[f];
            }
        }
    });
}

static int check_param(const char *what, const hg_tensor *t, int ndim, const int64_t *shape, hg_dtype dt) {
    char s[96];
    bool ok = t->ndim == ndim;
    for (int k = 0; ok && k < ndim; k++) ok = t->shape[k] == shape[k];
    if (!ok) {
        if (ndim == 2)
            return hg_fail("graph_conv: %s must be (%lld, %lld), got shape %s", what, (long long)shape[0],
                           (long long)shape[1], hg_tensor_shape_str(t, s, sizeof s));
        return hg_fail("graph_conv: %s must be (%lld), got shape %s", what, (long long)shape[0],
                       hg_tensor_shape_str(t, s, sizeof s));
    }
    if (t->dtype != dt)
        return hg_fail("graph_conv: %s is %s, x is %s", what, hg_dtype_name(t->dtype), hg_dtype_name(dt));
    return 0;
}

/* x (V,Fin), w0/w1 (Fout,Fin), b0/b1 (Fout) or NULL -> (V,Fout):
 *   Y1 = X W1^T + b1 (V,Fout), out = X W0^T + b0 + A Y1, with A the adjacency of g. */
hg_tensor *hg_graph_conv(hg_ctx *c, const hg_graph *g, hg_tensor *x, hg_tensor *w0, hg_tensor *b0,
                         hg_tensor *w1, hg_tensor *b1) {
    if (!x || !w0 || !w1) return NULL;
    if (!g) { hg_fail("graph_conv: graph is NULL"); return NULL; }
    char s[96];
    if (x->ndim != 2 || x->shape[0] != g->n_nodes) {
        hg_fail("graph_conv: x must be (V,Fin) with V = %lld nodes, got shape %s",
                (long long)g->n_nodes, hg_tensor_shape_str(x, s, sizeof s));
        return NULL;
    }
    const int64_t V = x->shape[0], Fin = x->shape[1];
    if (w0->ndim != 2) { hg_fail("graph_conv: w0 must be (Fout, Fin), got shape %s", hg_tensor_shape_str(w0, s, sizeof s)); return NULL; }
    const int64_t Fout = w0->shape[0];
    if (Fin < 1 || Fout < 1) { hg_fail("graph_conv: empty feature dimension (Fin %lld, Fout %lld)", (long long)Fin, (long long)Fout); return NULL; }
    if (check_param("w0", w0, HG_SHAPE(Fout, Fin), x->dtype) || check_param("w1", w1, HG_SHAPE(Fout, Fin), x->dtype) ||
        (b0 && check_param("b0", b0, HG_SHAPE(Fout), x->dtype)) || (b1 && check_param("b1", b1, HG_SHAPE(Fout), x->dtype)))
        return NULL;
    hg_tensor *out = hg_out(c, x->dtype, HG_SHAPE(V, Fout));
    graph_conv_saved *sv = hg_alloc(c, sizeof *sv);
    if (!out || !sv) return NULL;
    size_t mark = hg_arena_mark(c->scratch);
    void *y1 = hg_arena_alloc(c->scratch, hg_dtype_size(x->dtype) * (size_t)(V * Fout + 1));
    if (!y1) { hg_arena_release(c->scratch, mark); return NULL; }
    /* out = b0 (or 0), then += X W0^T; y1 = b1 (or 0), then += X W1^T */
    HG_DISPATCH(x->dtype, {
        real *o = out->data, *y = y1;
        const real *bb0 = b0 ? b0->data : NULL, *bb1 = b1 ? b1->data : NULL;
        _Pragma("omp parallel for schedule(static)")
        for (int64_t i = 0; i < V; i++)
            for (int64_t f = 0; f < Fout; f++) {
                o[i * Fout + f] = bb0 ? bb0[f] : 0;
                y[i * Fout + f] = bb1 ? bb1[f] : 0;
            }
    });
    gemm(x->dtype, false, true, V, Fout, Fin, x->data, Fin, w0->data, Fin, 1.0, out->data, Fout);
    gemm(x->dtype, false, true, V, Fout, Fin, x->data, Fin, w1->data, Fin, 1.0, y1, Fout);
    neighbour_sum(g, x->dtype, y1, out->data, Fout);
    hg_arena_release(c->scratch, mark);

    hg_tensor *in[5] = {x, w0};
    int n_in = 2;
    *sv = (graph_conv_saved){g, -1, -1, -1};
    if (b0) { sv->b0_in = n_in; in[n_in++] = b0; }
    sv->w1_in = n_in; in[n_in++] = w1;
    if (b1) { sv->b1_in = n_in; in[n_in++] = b1; }
    return hg_record(c, HG_OP_GRAPH_CONV, out, n_in, in, sv);
}

/* With G = g out (V,Fout) and the adjacency symmetric, the gradient reaching Y1 is
 * A^T G = A G =: H (the same neighbour sum applied to G). Then
 *   gX += G W0 + H W1,  gW0 += G^T X,  gW1 += H^T X,  gb0 += sum_i G_i,  gb1 += sum_i H_i. */
void hg_graph_conv_backward(hg_ctx *c, hg_node *n) {
    const graph_conv_saved *sv = n->params;
    hg_tensor *x = n->in[0], *w0 = n->in[1], *w1 = n->in[sv->w1_in];
    hg_tensor *b0 = sv->b0_in >= 0 ? n->in[sv->b0_in] : NULL, *b1 = sv->b1_in >= 0 ? n->in[sv->b1_in] : NULL;
    hg_tensor *gx = hg_grad(c, x), *gw0 = hg_grad(c, w0), *gw1 = hg_grad(c, w1);
    hg_tensor *gb0 = b0 ? hg_grad(c, b0) : NULL, *gb1 = b1 ? hg_grad(c, b1) : NULL;
    const hg_tensor *G = n->out->grad;
    const int64_t V = x->shape[0], Fin = x->shape[1], Fout = w0->shape[0];
    const hg_dtype dt = x->dtype;
    size_t mark = hg_arena_mark(c->scratch);
    void *H = NULL;
    if (gx || gw1 || gb1) {
        H = hg_arena_calloc(c->scratch, hg_dtype_size(dt) * (size_t)(V * Fout + 1));
        if (!H) { hg_arena_release(c->scratch, mark); return; }
        neighbour_sum(sv->g, dt, G->data, H, Fout);
    }
    if (gx) {
        gemm(dt, false, false, V, Fin, Fout, G->data, Fout, w0->data, Fin, 1.0, gx->data, Fin);
        gemm(dt, false, false, V, Fin, Fout, H, Fout, w1->data, Fin, 1.0, gx->data, Fin);
    }
    if (gw0) gemm(dt, true, false, Fout, Fin, V, G->data, Fout, x->data, Fin, 1.0, gw0->data, Fin);
    if (gw1) gemm(dt, true, false, Fout, Fin, V, H, Fout, x->data, Fin, 1.0, gw1->data, Fin);
    HG_DISPATCH(dt, {
        const real *gd = G->data, *hd = H;
        for (int k = 0; k < 2; k++) {
            hg_tensor *gb = k == 0 ? gb0 : gb1;
            const real *src = k == 0 ? gd : hd;
            if (!gb) continue;
            real *out = gb->data;
            _Pragma("omp parallel for schedule(static)")
            for (int64_t f = 0; f < Fout; f++) {
                double s = 0;
                for (int64_t i = 0; i < V; i++) s += src[i * Fout + f];
                out[f] += (real)s;
            }
        }
    });
    hg_arena_release(c->scratch, mark);
}
