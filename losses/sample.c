/* Area-weighted random points on a triangle or quad surface (PyTorch3D's
 * sample_points_from_meshes recipe): face chosen with probability area / total area, then
 * barycentric weights w0 = 1 - sqrt(u), w1 = sqrt(u)(1 - v), w2 = sqrt(u) v.
 * The point is linear in the three vertices with the drawn weights, so the backward gives
 * each vertex w_k times the point's gradient; the discrete face choice is not differentiated. */
#include "losses.h"
#include "tensor/op.h"
#include <math.h>
#include <string.h>

typedef struct sample_node {
    int64_t n;
    int64_t *tri;   /* (n, 3) vertex indices of the triangle each sample lies on */
    double *w;      /* (n, 3) its barycentric weights */
} sample_node;

static double tri_area(const double *a, const double *b, const double *c) {
    double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
    double x = e1[1] * e2[2] - e1[2] * e2[1], y = e1[2] * e2[0] - e1[0] * e2[2], z = e1[0] * e2[1] - e1[1] * e2[0];
    return 0.5 * sqrt(x * x + y * y + z * z);
}

hg_tensor *hg_sample_surface(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces,
                             int verts_per_face, int64_t n_samples, hg_rng *rng, int64_t *face_of) {
    if (!verts) return NULL;
    char sh[96];
    if (verts->ndim != 2 || verts->shape[1] != 3) {
        hg_fail("hg_sample_surface: verts must be (V, 3), got %s", hg_tensor_shape_str(verts, sh, sizeof sh));
        return NULL;
    }
    if (verts_per_face != 3 && verts_per_face != 4) { hg_fail("hg_sample_surface: faces must be triangles (3) or quads (4), got %d", verts_per_face); return NULL; }
    if (!faces || n_faces < 1) { hg_fail("hg_sample_surface: no faces"); return NULL; }
    if (n_samples < 0) { hg_fail("hg_sample_surface: negative sample count"); return NULL; }
    if (!rng) { hg_fail("hg_sample_surface: rng is NULL"); return NULL; }
    int64_t V = verts->shape[0];
    for (int64_t i = 0; i < n_faces * verts_per_face; i++)
        if (faces[i] < 0 || faces[i] >= V) {
            hg_fail("hg_sample_surface: face %lld has vertex %lld outside [0, %lld)", (long long)(i / verts_per_face), (long long)faces[i], (long long)V);
            return NULL;
        }
    for (int64_t i = 0; i < verts->numel; i++)
        if (!isfinite(hg_tensor_get(verts, i))) { hg_fail("hg_sample_surface: vertex %lld is not finite", (long long)(i / 3)); return NULL; }

    /* triangles: a quad (0,1,2,3) is (0,1,2) + (0,2,3) */
    int per = verts_per_face == 3 ? 1 : 2;
    int64_t n_tri = n_faces * per;
    size_t mark = hg_arena_mark(c->scratch);
    bool keep = c->grad_enabled && verts->requires_grad;
    hg_arena *where = keep ? c->step : c->scratch;
    double *cdf = hg_arena_alloc(c->scratch, sizeof(double) * (size_t)n_tri);
    double *vd = hg_arena_alloc(c->scratch, sizeof(double) * 3 * (size_t)V);
    int64_t *tri = hg_arena_alloc(where, sizeof(int64_t) * 3 * (size_t)(n_samples ? n_samples : 1));
    double *w = hg_arena_alloc(where, sizeof(double) * 3 * (size_t)(n_samples ? n_samples : 1));
    hg_tensor *out = hg_out(c, verts->dtype, HG_SHAPE(n_samples, 3));
    if (!cdf || !vd || !tri || !w || !out) { hg_arena_release(c->scratch, mark); return NULL; }
    for (int64_t i = 0; i < 3 * V; i++) vd[i] = hg_tensor_get(verts, i);
    double total = 0;
    for (int64_t t = 0; t < n_tri; t++) {
        const int64_t *f = faces + (t / per) * verts_per_face;
        int64_t a = f[0], b = f[t % per == 0 ? 1 : 2], cc = f[t % per == 0 ? 2 : 3];
        total += tri_area(vd + 3 * a, vd + 3 * b, vd + 3 * cc);
        cdf[t] = total;
    }
    if (!(total > 0)) { hg_fail("hg_sample_surface: the surface has zero area"); hg_arena_release(c->scratch, mark); return NULL; }
    for (int64_t s = 0; s < n_samples; s++) {
        /* face: first t with cdf[t] > r (binary search; zero-area triangles are never hit) */
        double r = hg_rng_uniform(rng) * total;
        int64_t lo = 0, hi = n_tri - 1;
        while (lo < hi) {
            int64_t mid = lo + (hi - lo) / 2;
            if (cdf[mid] > r) hi = mid; else lo = mid + 1;
        }
        const int64_t *f = faces + (lo / per) * verts_per_face;
        tri[3 * s] = f[0];
        tri[3 * s + 1] = f[lo % per == 0 ? 1 : 2];
        tri[3 * s + 2] = f[lo % per == 0 ? 2 : 3];
        if (face_of) face_of[s] = lo / per;
        double su = sqrt(hg_rng_uniform(rng)), v = hg_rng_uniform(rng);
        w[3 * s] = 1 - su; w[3 * s + 1] = su * (1 - v); w[3 * s + 2] = su * v;
        for (int d = 0; d < 3; d++)
            hg_tensor_set(out, 3 * s + d, w[3 * s] * vd[3 * tri[3 * s] + d] + w[3 * s + 1] * vd[3 * tri[3 * s + 1] + d] +
                                           w[3 * s + 2] * vd[3 * tri[3 * s + 2] + d]);
    }
    hg_arena_release(c->scratch, mark);
    if (!keep) return out;
    sample_node *p = hg_alloc(c, sizeof *p);
    if (!p) return NULL;
    *p = (sample_node){n_samples, tri, w};
    return hg_record(c, HG_OP_SAMPLE_SURFACE, out, 1, &verts, p);
}

/* p_s = sum_k w_sk v_{tri_sk}  =>  g v_{tri_sk} += w_sk g p_s */
void hg_sample_surface_backward(hg_ctx *c, hg_node *n) {
    const sample_node *p = n->params;
    hg_tensor *gv = hg_grad(c, n->in[0]);
    if (!gv) return;
    HG_DISPATCH(gv->dtype, {
        const real *g = n->out->grad->data;
        real *o = gv->data;
        for (int64_t s = 0; s < p->n; s++)
            for (int k = 0; k < 3; k++) {
                real *ov = o + 3 * p->tri[3 * s + k];
                double wk = p->w[3 * s + k];
                for (int d = 0; d < 3; d++) ov[d] += (real)(wk * g[3 * s + d]);
            }
    });
}
