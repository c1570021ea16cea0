/* Volume rendering helpers: supersampled rasterisation, hex point location, blur, noise. */
#include "mesh/image/render.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "tensor/error.h"
#include "tensor/geom3.h"

static int check_volume(const hg_volume *v, const char *who) {
    if (!v || !v->data || v->nx <= 0 || v->ny <= 0 || v->nz <= 0)
        return hg_fail("%s: empty volume", who);
    return 0;
}

/* ---- supersampling ------------------------------------------------------------------- */
int hg_render_supersample(hg_volume *v, int ss, hg_render_point_fn f, void *user) {
    if (check_volume(v, "render_supersample")) return -1;
    if (ss < 1 || ss > 16) return hg_fail("render_supersample: ss = %d, expected 1..16", ss);
    if (!f) return hg_fail("render_supersample: no point function");
    const int64_t nx = v->nx, ny = v->ny, nz = v->nz;
    const double inv_n = 1.0 / (ss * ss * ss);
    /* (nz, ny, nx) voxels; sub-sample offsets (s + 1/2)/ss - 1/2 in index units */
    #pragma omp parallel for collapse(2) schedule(dynamic, 1)
    for (int64_t k = 0; k < nz; k++)
        for (int64_t j = 0; j < ny; j++)
            for (int64_t i = 0; i < nx; i++) {
                double acc = 0;
                for (int c = 0; c < ss; c++)
                    for (int b = 0; b < ss; b++)
                        for (int a = 0; a < ss; a++) {
                            double ijk[3] = {i + (a + 0.5) / ss - 0.5, j + (b + 0.5) / ss - 0.5,
                                             k + (c + 0.5) / ss - 0.5}, xyz[3];
                            hg_affine4_apply(v->affine, ijk, xyz);
                            acc += f(xyz, user);
                        }
                v->data[(k * ny + j) * nx + i] = (float)(acc * inv_n);
            }
    return 0;
}

/* ---- hex local coordinates ---------------------------------------------------------- */
/* Corner a of the unit cube in VTK order: 0 (0,0,0) 1 (1,0,0) 2 (1,1,0) 3 (0,1,0), +z for 4..7. */
static const int hex_corner[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                     {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};

void hg_hex_shape(const double xi[3], double N[8]) {
    for (int a = 0; a < 8; a++) {
        double w = 1;
        for (int d = 0; d < 3; d++) w *= hex_corner[a][d] ? xi[d] : 1 - xi[d];
        N[a] = w;
    }
}

/* Newton from the initial guess in xi (see hg_hex_local_coords). */
static int hex_local_coords_from(const double X[8][3], const double p[3], double xi[3]) {
    for (int it = 0; it < 30; it++) {
        /* residual r = x(xi) - p and Jacobian J[3 r + d] = dx_r / dxi_d */
        double r[3] = {-p[0], -p[1], -p[2]}, J[9] = {0};
        for (int a = 0; a < 8; a++) {
            double w[3], dw[3];
            for (int d = 0; d < 3; d++) {
                w[d] = hex_corner[a][d] ? xi[d] : 1 - xi[d];
                dw[d] = hex_corner[a][d] ? 1 : -1;
            }
            double N = w[0] * w[1] * w[2];
            double dN[3] = {dw[0] * w[1] * w[2], w[0] * dw[1] * w[2], w[0] * w[1] * dw[2]};
            for (int q = 0; q < 3; q++) {
                r[q] += N * X[a][q];
                for (int d = 0; d < 3; d++) J[3 * q + d] += dN[d] * X[a][q];
            }
        }
        double det = hg_det3(J);
        if (!(fabs(det) > 1e-300)) return -1;
        /* dxi = -J^-1 r by Cramer's rule */
        double dxi[3];
        for (int d = 0; d < 3; d++) {
            double M[9];
            memcpy(M, J, sizeof M);
            for (int q = 0; q < 3; q++) M[3 * q + d] = -r[q];
            dxi[d] = hg_det3(M) / det;
        }
        double step = 0;
        for (int d = 0; d < 3; d++) {
            xi[d] += dxi[d];
            step = fmax(step, fabs(dxi[d]));
        }
        if (!(step < 1e6)) return -1;
        if (step < 1e-12) break;
        if (it == 29 && step > 1e-8) return -1;
    }
    const double tol = 1e-9;
    for (int d = 0; d < 3; d++)
        if (xi[d] < -tol || xi[d] > 1 + tol) return 0;
    return 1;
}

int hg_hex_local_coords(const double X[8][3], const double p[3], double xi[3]) {
    xi[0] = xi[1] = xi[2] = 0.5;
    return hex_local_coords_from(X, p, xi);
}

static void hex_gather(const hg_mesh *m, int64_t e, double X[8][3]) {
    const int64_t *en = m->elems + e * 8;
    for (int a = 0; a < 8; a++)
        for (int d = 0; d < 3; d++) X[a][d] = m->nodes[en[a] * 3 + d];
}

static void hex_bbox(const double X[8][3], double lo[3], double hi[3]) {
    for (int d = 0; d < 3; d++) {
        lo[d] = hi[d] = X[0][d];
        for (int a = 1; a < 8; a++) {
            lo[d] = fmin(lo[d], X[a][d]);
            hi[d] = fmax(hi[d], X[a][d]);
        }
    }
}

/* The elements to use: the ids of elset, or all. Validates indices. */
static int select_elems(const hg_mesh *m, const hg_mesh_set *elset, const char *who, int64_t *n,
                        const int64_t **ids) {
    if (!m || !m->nodes || !m->elems) return hg_fail("%s: no mesh", who);
    if (m->type != HG_MESH_HEX8) return hg_fail("%s: mesh of %s, expected hex8", who, hg_mesh_elem_type_name(m->type));
    if (elset) {
        for (int64_t t = 0; t < elset->n; t++)
            if (elset->ids[t] < 0 || elset->ids[t] >= m->n_elems)
                return hg_fail("%s: element set '%s' has element %lld of %lld", who,
                               elset->name ? elset->name : "?", (long long)elset->ids[t],
                               (long long)m->n_elems);
        *n = elset->n;
        *ids = elset->ids;
    } else {
        *n = m->n_elems;
        *ids = NULL;
    }
    for (int64_t e = 0; e < m->n_elems * 8; e++)
        if (m->elems[e] < 0 || m->elems[e] >= m->n_nodes)
            return hg_fail("%s: element %lld refers to node %lld of %lld", who, (long long)(e / 8),
                           (long long)m->elems[e], (long long)m->n_nodes);
    return 0;
}

/* ---- locator: elements bucketed by bounding box in a uniform grid (CSR) --------------- */
struct hg_hex_locator {
    const hg_mesh *m;
    double lo[3], cell;       /* grid origin and cell size (mm) */
    int64_t g[3];             /* cells per axis */
    int64_t *start;           /* (g0*g1*g2 + 1) offsets into elems */
    int64_t *elems;           /* element indices, ascending within a cell */
    double (*bb)[6];          /* per listed element: lo, hi (indexed like m's elements) */
};

void hg_hex_locator_free(hg_hex_locator *L) {
    if (!L) return;
    free(L->start);
    free(L->elems);
    free(L->bb);
    free(L);
}

static void cell_range(const hg_hex_locator *L, const double lo[3], const double hi[3], int64_t c0[3],
                       int64_t c1[3]) {
    for (int d = 0; d < 3; d++) {
        double a = floor((lo[d] - L->lo[d]) / L->cell), b = floor((hi[d] - L->lo[d]) / L->cell);
        c0[d] = (int64_t)fmax(0, fmin((double)L->g[d] - 1, a));
        c1[d] = (int64_t)fmax(0, fmin((double)L->g[d] - 1, b));
    }
}

hg_hex_locator *hg_hex_locator_new(const hg_mesh *m, const hg_mesh_set *elset) {
    int64_t n;
    const int64_t *ids;
    if (select_elems(m, elset, "hex_locator_new", &n, &ids)) return NULL;
    hg_hex_locator *L = calloc(1, sizeof *L);
    if (!L) { hg_fail("hex_locator_new: out of memory"); return NULL; }
    L->m = m;
    L->bb = malloc(sizeof(double[6]) * (size_t)(m->n_elems > 0 ? m->n_elems : 1));
    if (!L->bb) { hg_hex_locator_free(L); hg_fail("hex_locator_new: out of memory"); return NULL; }
    double glo[3] = {INFINITY, INFINITY, INFINITY}, ghi[3] = {-INFINITY, -INFINITY, -INFINITY};
    double mean_size = 0;
    for (int64_t t = 0; t < n; t++) {
        int64_t e = ids ? ids[t] : t;
        double X[8][3], lo[3], hi[3];
        hex_gather(m, e, X);
        hex_bbox(X, lo, hi);
        for (int d = 0; d < 3; d++) {
            L->bb[e][d] = lo[d];
            L->bb[e][3 + d] = hi[d];
            glo[d] = fmin(glo[d], lo[d]);
            ghi[d] = fmax(ghi[d], hi[d]);
            mean_size += (hi[d] - lo[d]) / 3;
        }
    }
    if (n == 0) { glo[0] = glo[1] = glo[2] = 0; ghi[0] = ghi[1] = ghi[2] = 1; }
    mean_size = n ? mean_size / n : 1;
    if (!(mean_size > 0) || !isfinite(mean_size)) mean_size = 1;
    /* cells about one element across, but at most ~2M cells */
    double cell = mean_size;
    for (;;) {
        double cells = 1;
        for (int d = 0; d < 3; d++) cells *= floor((ghi[d] - glo[d]) / cell) + 1;
        if (cells <= 2e6) break;
        cell *= 1.25;
    }
    L->cell = cell;
    int64_t ncell = 1;
    for (int d = 0; d < 3; d++) {
        L->lo[d] = glo[d];
        L->g[d] = (int64_t)floor((ghi[d] - glo[d]) / cell) + 1;
        ncell *= L->g[d];
    }
    L->start = calloc((size_t)ncell + 1, sizeof(int64_t));
    if (!L->start) { hg_hex_locator_free(L); hg_fail("hex_locator_new: out of memory"); return NULL; }
    /* two passes: count per cell, then fill (elements in ascending order within a cell) */
    for (int pass = 0; pass < 2; pass++) {
        int64_t *fill = NULL;
        if (pass == 1) {
            for (int64_t c = 0; c < ncell; c++) L->start[c + 1] += L->start[c];
            L->elems = malloc(sizeof(int64_t) * (size_t)(L->start[ncell] > 0 ? L->start[ncell] : 1));
            fill = malloc(sizeof(int64_t) * (size_t)ncell);
            if (!L->elems || !fill) {
                free(fill); hg_hex_locator_free(L); hg_fail("hex_locator_new: out of memory"); return NULL;
            }
            memcpy(fill, L->start, sizeof(int64_t) * (size_t)ncell);
        }
        for (int64_t t = 0; t < n; t++) {
            int64_t e = ids ? ids[t] : t, c0[3], c1[3];
            cell_range(L, L->bb[e], L->bb[e] + 3, c0, c1);
            for (int64_t z = c0[2]; z <= c1[2]; z++)
                for (int64_t y = c0[1]; y <= c1[1]; y++)
                    for (int64_t x = c0[0]; x <= c1[0]; x++) {
                        int64_t c = (z * L->g[1] + y) * L->g[0] + x;
                        if (pass == 0) L->start[c + 1]++;
                        else L->elems[fill[c]++] = e;
                    }
        }
        free(fill);
    }
    if (ids) { /* an element set need not be sorted: sort each cell's list */
        for (int64_t c = 0; c < ncell; c++) {
            int64_t *a = L->elems + L->start[c], len = L->start[c + 1] - L->start[c];
            for (int64_t p = 1; p < len; p++) { /* insertion sort: cells hold few elements */
                int64_t v = a[p], q = p - 1;
                while (q >= 0 && a[q] > v) { a[q + 1] = a[q]; q--; }
                a[q + 1] = v;
            }
        }
    }
    return L;
}

int64_t hg_hex_locator_find(const hg_hex_locator *L, const double p[3], double xi[3]) {
    int64_t c[3];
    for (int d = 0; d < 3; d++) {
        double f = floor((p[d] - L->lo[d]) / L->cell);
        if (!(f >= 0 && f < (double)L->g[d])) return -1;
        c[d] = (int64_t)f;
    }
    int64_t cell = (c[2] * L->g[1] + c[1]) * L->g[0] + c[0];
    for (int64_t t = L->start[cell]; t < L->start[cell + 1]; t++) {
        int64_t e = L->elems[t];
        const double *bb = L->bb[e];
        const double eps = 1e-9;
        if (p[0] < bb[0] - eps || p[1] < bb[1] - eps || p[2] < bb[2] - eps || p[0] > bb[3] + eps ||
            p[1] > bb[4] + eps || p[2] > bb[5] + eps)
            continue;
        double X[8][3], loc[3];
        hex_gather(L->m, e, X);
        if (hg_hex_local_coords(X, p, loc) == 1) {
            if (xi) memcpy(xi, loc, sizeof loc);
            return e;
        }
    }
    return -1;
}

/* ---- rasterising hex meshes ---------------------------------------------------------- */
int hg_render_hex_labels(hg_volume *v, const hg_mesh *m, const hg_mesh_set *elset, float value) {
    if (check_volume(v, "render_hex_labels")) return -1;
    int64_t n;
    const int64_t *ids;
    if (select_elems(m, elset, "render_hex_labels", &n, &ids)) return -1;
    double inv[4][4];
    if (hg_affine4_invert(v->affine, inv)) return hg_fail("render_hex_labels: singular affine");
    /* Elements in parallel: two elements may claim a voxel on their common face; both write
     * the same value, with an atomic store so that it is no data race. */
    #pragma omp parallel for schedule(dynamic, 16)
    for (int64_t t = 0; t < n; t++) {
        int64_t e = ids ? ids[t] : t;
        double X[8][3], lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        hex_gather(m, e, X);
        for (int a = 0; a < 8; a++) { /* voxel-space bounding box of the element */
            double q[3];
            hg_affine4_apply(inv, X[a], q);
            for (int d = 0; d < 3; d++) { lo[d] = fmin(lo[d], q[d]); hi[d] = fmax(hi[d], q[d]); }
        }
        int64_t nmax[3] = {v->nx - 1, v->ny - 1, v->nz - 1}, i0[3], i1[3];
        int empty = 0;
        for (int d = 0; d < 3; d++) {
            i0[d] = (int64_t)fmax(0, ceil(lo[d]));
            i1[d] = (int64_t)fmin((double)nmax[d], floor(hi[d]));
            if (i0[d] > i1[d]) empty = 1;
        }
        if (empty) continue;
        /* slabs containing the element (it lies in the convex hull of its nodes): a voxel
         * outside any slab is outside, without Newton. One slab per face normal. */
        static const int face_q[6][4] = {{0, 3, 2, 1}, {4, 5, 6, 7}, {0, 1, 5, 4},
                                         {1, 2, 6, 5}, {2, 3, 7, 6}, {3, 0, 4, 7}};
        double sn[6][3], smin[6], smax[6];
        for (int f = 0; f < 6; f++) {
            const double *q0 = X[face_q[f][0]], *q1 = X[face_q[f][1]], *q2 = X[face_q[f][2]], *q3 = X[face_q[f][3]];
            double d1[3] = {q2[0] - q0[0], q2[1] - q0[1], q2[2] - q0[2]}, d2[3] = {q3[0] - q1[0], q3[1] - q1[1], q3[2] - q1[2]};
            sn[f][0] = d1[1] * d2[2] - d1[2] * d2[1];
            sn[f][1] = d1[2] * d2[0] - d1[0] * d2[2];
            sn[f][2] = d1[0] * d2[1] - d1[1] * d2[0];
            smin[f] = INFINITY;
            smax[f] = -INFINITY;
            for (int a = 0; a < 8; a++) {
                double t = sn[f][0] * X[a][0] + sn[f][1] * X[a][1] + sn[f][2] * X[a][2];
                smin[f] = fmin(smin[f], t);
                smax[f] = fmax(smax[f], t);
            }
            double pad = 1e-9 * (fabs(smin[f]) + fabs(smax[f]) + 1); /* rounding margin */
            smin[f] -= pad;
            smax[f] += pad;
        }
        /* neighbouring voxels have nearby local coordinates: warm-start Newton from the last
         * solution while it stays near the element (the answer does not depend on the start:
         * the trilinear map of a valid hex is one-to-one) */
        double xi[3] = {0.5, 0.5, 0.5};
        for (int64_t k = i0[2]; k <= i1[2]; k++)
            for (int64_t j = i0[1]; j <= i1[1]; j++)
                for (int64_t i = i0[0]; i <= i1[0]; i++) {
                    double ijk[3] = {(double)i, (double)j, (double)k}, xyz[3];
                    hg_affine4_apply(v->affine, ijk, xyz);
                    int outside = 0;
                    for (int f = 0; f < 6 && !outside; f++) {
                        double t = sn[f][0] * xyz[0] + sn[f][1] * xyz[1] + sn[f][2] * xyz[2];
                        outside = t < smin[f] || t > smax[f];
                    }
                    if (outside) continue;
                    int ok = 1;
                    for (int d = 0; d < 3; d++) ok &= xi[d] > -1 && xi[d] < 2;
                    if (!ok) xi[0] = xi[1] = xi[2] = 0.5;
                    int in = hex_local_coords_from(X, xyz, xi);
                    if (in < 0) xi[0] = xi[1] = xi[2] = 0.5;
                    if (in == 1) {
                        float *dst = v->data + (k * v->ny + j) * v->nx + i;
                        __atomic_store(dst, &value, __ATOMIC_RELAXED);
                    }
                }
    }
    return 0;
}

static double inside_fn(const double xyz[3], void *user) {
    return hg_hex_locator_find(user, xyz, NULL) >= 0 ? 1.0 : 0.0;
}

int hg_render_hex_fraction(hg_volume *v, const hg_mesh *m, const hg_mesh_set *elset, int ss) {
    if (check_volume(v, "render_hex_fraction")) return -1;
    hg_hex_locator *L = hg_hex_locator_new(m, elset);
    if (!L) return -1;
    int rc = hg_render_supersample(v, ss, inside_fn, L);
    hg_hex_locator_free(L);
    return rc;
}

/* ---- blur, noise, sampling ---------------------------------------------------------- */
/* One 1D pass along axis `axis` with kernel w[-r..r] (w points at the centre), replicate edges. */
static void blur_axis(hg_volume *v, int axis, const double *w, int r, float *tmp_all) {
    const int64_t n[3] = {v->nx, v->ny, v->nz};
    const int64_t stride[3] = {1, v->nx, v->nx * v->ny};
    const int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    const int64_t len = n[axis];
    #pragma omp parallel for collapse(2)
    for (int64_t q = 0; q < n[a2]; q++)
        for (int64_t p = 0; p < n[a1]; p++) {
            float *tmp = tmp_all + (q * n[a1] + p) * len;
            float *line = v->data + q * stride[a2] + p * stride[a1];
            for (int64_t t = 0; t < len; t++) tmp[t] = line[t * stride[axis]];
            for (int64_t t = 0; t < len; t++) {
                double acc = 0;
                for (int s = -r; s <= r; s++) {
                    int64_t u = t + s;
                    u = u < 0 ? 0 : (u >= len ? len - 1 : u);
                    acc += w[s] * tmp[u];
                }
                line[t * stride[axis]] = (float)acc;
            }
        }
}

int hg_volume_gaussian_blur_voxels(hg_volume *v, const double sigma_vox[3]) {
    if (check_volume(v, "volume_gaussian_blur")) return -1;
    for (int axis = 0; axis < 3; axis++)
        if (!(sigma_vox[axis] >= 0) || !isfinite(sigma_vox[axis]))
            return hg_fail("volume_gaussian_blur: sigma %g voxels on axis %d, expected >= 0", sigma_vox[axis], axis);
    int64_t nvox = v->nx * v->ny * v->nz;
    float *tmp = NULL;
    for (int axis = 0; axis < 3; axis++) {
        double s = sigma_vox[axis];
        int r = 4 * s > 256 ? 256 : (int)ceil(4 * s); /* capped before the cast */
        if (s == 0 || r < 1) continue;
        if (!tmp && !(tmp = malloc(sizeof(float) * (size_t)nvox))) return hg_fail("volume_gaussian_blur: out of memory");
        double *wbuf = malloc(sizeof(double) * (size_t)(2 * r + 1)), *w = wbuf + r, sum = 0;
        if (!wbuf) { free(tmp); return hg_fail("volume_gaussian_blur: out of memory"); }
        for (int t = -r; t <= r; t++) sum += (w[t] = exp(-0.5 * t * t / (s * s)));
        for (int t = -r; t <= r; t++) w[t] /= sum;
        blur_axis(v, axis, w, r, tmp);
        free(wbuf);
    }
    free(tmp);
    return 0;
}

int hg_volume_gaussian_blur(hg_volume *v, double sigma_mm) {
    if (check_volume(v, "volume_gaussian_blur")) return -1;
    if (!(sigma_mm >= 0) || !isfinite(sigma_mm))
        return hg_fail("volume_gaussian_blur: sigma %g mm, expected >= 0", sigma_mm);
    double s[3];
    for (int axis = 0; axis < 3; axis++) {
        double spacing = sqrt(v->affine[0][axis] * v->affine[0][axis] + v->affine[1][axis] * v->affine[1][axis] +
                              v->affine[2][axis] * v->affine[2][axis]);
        if (!(spacing > 0)) return hg_fail("volume_gaussian_blur: zero voxel spacing on axis %d", axis);
        s[axis] = sigma_mm / spacing;
    }
    return hg_volume_gaussian_blur_voxels(v, s);
}

void hg_volume_add_noise(hg_volume *v, hg_rng *r, double sigma) {
    int64_t nvox = v->nx * v->ny * v->nz;
    for (int64_t t = 0; t < nvox; t++) v->data[t] += (float)(sigma * hg_rng_normal(r));
}

double hg_volume_sample_voxel(const hg_volume *v, const double ijk[3], double outside) {
    const int64_t n[3] = {v->nx, v->ny, v->nz};
    int64_t i0[3];
    double f[3];
    for (int d = 0; d < 3; d++) {
        double x = ijk[d];
        if (!(x >= 0 && x <= (double)(n[d] - 1))) return outside;
        double fl = floor(x);
        i0[d] = (int64_t)fl;
        f[d] = x - fl;
        if (i0[d] == n[d] - 1) { /* on the last centre: use the cell below with weight 1 */
            if (n[d] == 1) { f[d] = 0; continue; }
            i0[d] -= 1;
            f[d] = 1;
        }
    }
    double acc = 0;
    for (int c = 0; c < 8; c++) {
        int64_t ii = i0[0] + (c & 1), jj = i0[1] + ((c >> 1) & 1), kk = i0[2] + ((c >> 2) & 1);
        double w = ((c & 1) ? f[0] : 1 - f[0]) * (((c >> 1) & 1) ? f[1] : 1 - f[1]) *
                   (((c >> 2) & 1) ? f[2] : 1 - f[2]);
        if (w == 0) continue;
        acc += w * v->data[(kk * v->ny + jj) * v->nx + ii];
    }
    return acc;
}

double hg_volume_sample_world(const hg_volume *v, const double xyz[3], double outside) {
    double inv[4][4], ijk[3];
    if (hg_affine4_invert(v->affine, inv)) return outside;
    hg_affine4_apply(inv, xyz, ijk);
    return hg_volume_sample_voxel(v, ijk, outside);
}

double hg_volume_integral(const hg_volume *v) {
    const double (*A)[4] = v->affine;
    const double m[9] = {A[0][0], A[0][1], A[0][2], A[1][0], A[1][1], A[1][2], A[2][0], A[2][1], A[2][2]};
    double det = hg_det3(m);
    double s = 0;
    int64_t nvox = v->nx * v->ny * v->nz;
    for (int64_t t = 0; t < nvox; t++) s += v->data[t];
    return s * fabs(det);
}
