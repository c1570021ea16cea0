/* Volume rendering helpers: partial volume sums to the true volume (sphere, parallelepiped
 * hex mesh), hex point location, label rasterisation, blur moments, noise, trilinear sampling. */
#include "testutil.h"
#include "mesh/mesh.h"
#include "mesh/image/render.h"
#include "mesh/image/volume.h"

/* Structured hex mesh of the parallelepiped origin + s*a + t*b + u*c, s,t,u in [0,1],
 * with (na, nb, nc) elements. */
static hg_mesh *box_mesh(const double origin[3], const double a[3], const double b[3], const double c[3],
                         int na, int nb, int nc) {
    int64_t nn = (int64_t)(na + 1) * (nb + 1) * (nc + 1), ne = (int64_t)na * nb * nc;
    hg_mesh *m = hg_mesh_new(nn, HG_MESH_HEX8, ne);
    if (!m) return NULL;
    for (int w = 0; w <= nc; w++)
        for (int v = 0; v <= nb; v++)
            for (int u = 0; u <= na; u++) {
                int64_t id = ((int64_t)w * (nb + 1) + v) * (na + 1) + u;
                for (int d = 0; d < 3; d++)
                    m->nodes[3 * id + d] = origin[d] + a[d] * u / na + b[d] * v / nb + c[d] * w / nc;
            }
#define NID(u, v, w) (((int64_t)(w) * (nb + 1) + (v)) * (na + 1) + (u))
    int64_t e = 0;
    for (int w = 0; w < nc; w++)
        for (int v = 0; v < nb; v++)
            for (int u = 0; u < na; u++, e++) {
                int64_t n8[8] = {NID(u, v, w), NID(u + 1, v, w), NID(u + 1, v + 1, w), NID(u, v + 1, w),
                                 NID(u, v, w + 1), NID(u + 1, v, w + 1), NID(u + 1, v + 1, w + 1), NID(u, v + 1, w + 1)};
                memcpy(m->elems + 8 * e, n8, sizeof n8);
            }
#undef NID
    return m;
}

static double triple(const double a[3], const double b[3], const double c[3]) {
    return a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
}

typedef struct { double c[3], r; } sphere;
static double sphere_fn(const double x[3], void *user) {
    const sphere *s = user;
    double d2 = 0;
    for (int q = 0; q < 3; q++) d2 += (x[q] - s->c[q]) * (x[q] - s->c[q]);
    return d2 <= s->r * s->r ? 1.0 : 0.0;
}

static void test_sphere_partial_volume(void **state) {
    hg_volume *v = OK_PTR(hg_volume_new(32, 30, 28));
    /* 0.9 mm voxels, origin off the grid, so the sphere is not aligned to voxels */
    for (int d = 0; d < 3; d++) v->affine[d][d] = 0.9;
    v->affine[0][3] = -12.3; v->affine[1][3] = -11.1; v->affine[2][3] = -10.7;
    sphere s = {{0.37, -0.21, 0.13}, 8.0};
    OK_INT(hg_render_supersample(v, 5, sphere_fn, &s));
    double exact = 4.0 / 3.0 * M_PI * s.r * s.r * s.r;
    double got = hg_volume_integral(v);
    /* supersampling error: surface area x (sub-voxel)^2-ish, well under 0.5 % here */
    assert_near(got / exact, 1.0, 5e-3);
    int partial = 0;
    for (int64_t t = 0; t < v->nx * v->ny * v->nz; t++) {
        assert_true(v->data[t] >= 0 && v->data[t] <= 1);
        if (v->data[t] > 0 && v->data[t] < 1) partial++;
    }
    assert_true(partial > 300); /* a boundary layer of fractional voxels, not a binary mask */
    /* ss = 1 is plain point sampling: still about right, but binary */
    OK_INT(hg_render_supersample(v, 1, sphere_fn, &s));
    for (int64_t t = 0; t < v->nx * v->ny * v->nz; t++) assert_true(v->data[t] == 0 || v->data[t] == 1);
    assert_near(hg_volume_integral(v) / exact, 1.0, 0.05);
    assert_int_equal(hg_render_supersample(v, 0, sphere_fn, &s), -1);
    assert_non_null(strstr(hg_error(), "ss"));
    hg_volume_free(v);
}

static void test_hex_local_coords(void **state) {
    hg_rng r; hg_rng_seed(&r, 7);
    for (int trial = 0; trial < 200; trial++) {
        /* a unit cube with every node jittered by up to 0.2: trilinear, non-planar faces */
        static const int corner[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                         {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
        double X[8][3], xi[3], N[8], p[3] = {0, 0, 0}, got[3];
        for (int a = 0; a < 8; a++)
            for (int d = 0; d < 3; d++) X[a][d] = 2.0 * corner[a][d] + 0.4 * (hg_rng_uniform(&r) - 0.5);
        for (int d = 0; d < 3; d++) xi[d] = 0.02 + 0.96 * hg_rng_uniform(&r);
        hg_hex_shape(xi, N);
        double sumN = 0;
        for (int a = 0; a < 8; a++) {
            sumN += N[a];
            for (int d = 0; d < 3; d++) p[d] += N[a] * X[a][d];
        }
        assert_near(sumN, 1.0, 1e-14);
        assert_int_equal(hg_hex_local_coords(X, p, got), 1);
        for (int d = 0; d < 3; d++) assert_near(got[d], xi[d], 1e-10);
        /* the same point pushed outside along x */
        double q[3] = {p[0] + 3.0, p[1], p[2]};
        assert_true(hg_hex_local_coords(X, q, got) != 1);
    }
}

static void test_locator_matches_brute_force(void **state) {
    const double o[3] = {1, -2, 0.5}, a[3] = {6, 1, 0}, b[3] = {-1, 5, 0.5}, c[3] = {0.5, 0, 4};
    hg_mesh *m = OK_PTR(box_mesh(o, a, b, c, 4, 3, 3));
    /* jitter interior nodes a little so elements are not all alike */
    hg_rng r; hg_rng_seed(&r, 3);
    for (int64_t n = 0; n < m->n_nodes; n++) {
        int u = n % 5, v = (n / 5) % 4, w = (int)(n / 20);
        if (u > 0 && u < 4 && v > 0 && v < 3 && w > 0 && w < 3)
            for (int d = 0; d < 3; d++) m->nodes[3 * n + d] += 0.3 * (hg_rng_uniform(&r) - 0.5);
    }
    hg_hex_locator *L = OK_PTR(hg_hex_locator_new(m, NULL));
    int found = 0;
    for (int t = 0; t < 2000; t++) {
        double p[3], xi[3], xi2[3];
        for (int d = 0; d < 3; d++) p[d] = -3 + 12 * hg_rng_uniform(&r);
        int64_t brute = -1;
        for (int64_t e = 0; e < m->n_elems && brute < 0; e++) {
            double X[8][3];
            for (int k = 0; k < 8; k++)
                for (int d = 0; d < 3; d++) X[k][d] = m->nodes[3 * m->elems[8 * e + k] + d];
            if (hg_hex_local_coords(X, p, xi2) == 1) brute = e;
        }
        int64_t e = hg_hex_locator_find(L, p, xi);
        assert_int_equal(e, brute);
        if (e >= 0) {
            found++;
            for (int d = 0; d < 3; d++) assert_near(xi[d], xi2[d], 1e-12);
        }
    }
    assert_true(found > 100 && found < 1900);
    hg_hex_locator_free(L);
    /* an element set restricts the search */
    int64_t ids[2] = {5, 0};
    hg_mesh_set set = {.name = "two", .ids = ids, .n = 2};
    L = OK_PTR(hg_hex_locator_new(m, &set));
    double X[8][3], p[3] = {0, 0, 0}, xi[3];
    for (int k = 0; k < 8; k++)
        for (int d = 0; d < 3; d++) X[k][d] = m->nodes[3 * m->elems[8 * 7 + k] + d];
    for (int k = 0; k < 8; k++)
        for (int d = 0; d < 3; d++) p[d] += X[k][d] / 8;
    assert_int_equal(hg_hex_locator_find(L, p, xi), -1); /* centre of element 7: not in the set */
    for (int d = 0; d < 3; d++) p[d] = 0;
    for (int k = 0; k < 8; k++)
        for (int d = 0; d < 3; d++) p[d] += m->nodes[3 * m->elems[8 * 5 + k] + d] / 8;
    assert_int_equal(hg_hex_locator_find(L, p, xi), 5);
    hg_hex_locator_free(L);
    /* a bad set is an error, not a crash */
    int64_t bad = 99;
    hg_mesh_set badset = {.name = "bad", .ids = &bad, .n = 1};
    assert_null(hg_hex_locator_new(m, &badset));
    assert_non_null(strstr(hg_error(), "bad"));
    hg_mesh_free(m);
}

static void test_hex_fraction_volume(void **state) {
    /* a rotated, sheared parallelepiped: its volume is the triple product */
    const double o[3] = {-7.2, -5.9, -4.4}, a[3] = {13, 3, 1}, b[3] = {-2, 10, 2}, c[3] = {1, -1.5, 8};
    hg_mesh *m = OK_PTR(box_mesh(o, a, b, c, 5, 4, 3));
    hg_volume *v = OK_PTR(hg_volume_new(30, 30, 30));
    for (int d = 0; d < 3; d++) { v->affine[d][d] = 1; v->affine[d][3] = -14.5; }
    OK_INT(hg_render_hex_fraction(v, m, NULL, 4));
    double exact = triple(a, b, c);
    assert_true(exact > 0);
    assert_near(hg_volume_integral(v) / exact, 1.0, 0.01);
    for (int64_t t = 0; t < 27000; t++) assert_true(v->data[t] >= 0 && v->data[t] <= 1);
    /* labels: voxel centres inside get the value, others keep theirs */
    hg_volume *lab = OK_PTR(hg_volume_new(30, 30, 30));
    memcpy(lab->affine, v->affine, sizeof v->affine);
    for (int64_t t = 0; t < 27000; t++) lab->data[t] = -1;
    OK_INT(hg_render_hex_labels(lab, m, NULL, 3.0f));
    double M[3][3] = {{a[0], b[0], c[0]}, {a[1], b[1], c[1]}, {a[2], b[2], c[2]}};
    int64_t inside = 0;
    for (int64_t k = 0; k < 30; k++)
        for (int64_t j = 0; j < 30; j++)
            for (int64_t i = 0; i < 30; i++) {
                double x[3] = {i - 14.5 - o[0], j - 14.5 - o[1], k - 14.5 - o[2]}, s[3];
                /* parametric coordinates by Cramer's rule */
                for (int q = 0; q < 3; q++) {
                    double A[3][3];
                    memcpy(A, M, sizeof A);
                    for (int r = 0; r < 3; r++) A[r][q] = x[r];
                    double ca[3] = {A[0][0], A[1][0], A[2][0]}, cb[3] = {A[0][1], A[1][1], A[2][1]},
                           cc[3] = {A[0][2], A[1][2], A[2][2]};
                    s[q] = triple(ca, cb, cc) / exact;
                }
                int in = s[0] > 1e-6 && s[0] < 1 - 1e-6 && s[1] > 1e-6 && s[1] < 1 - 1e-6 && s[2] > 1e-6 && s[2] < 1 - 1e-6;
                int out = s[0] < -1e-6 || s[0] > 1 + 1e-6 || s[1] < -1e-6 || s[1] > 1 + 1e-6 || s[2] < -1e-6 || s[2] > 1 + 1e-6;
                float got = *hg_volume_at(lab, i, j, k);
                if (in) { assert_true(got == 3.0f); inside++; }
                if (out) assert_true(got == -1.0f);
            }
    assert_true(fabs(inside - exact) < 0.05 * exact);
    hg_volume_free(lab);
    hg_volume_free(v);
    hg_mesh_free(m);
}

static void test_blur_moments(void **state) {
    hg_volume *v = OK_PTR(hg_volume_new(41, 41, 41));
    /* anisotropic voxels: 0.5 mm in x, 1 mm in y, 2 mm in z */
    v->affine[0][0] = 0.5; v->affine[2][2] = 2.0;
    *hg_volume_at(v, 20, 20, 20) = 1;
    OK_INT(hg_volume_gaussian_blur(v, 1.5));
    double sum = 0, m2[3] = {0, 0, 0};
    for (int64_t k = 0; k < 41; k++)
        for (int64_t j = 0; j < 41; j++)
            for (int64_t i = 0; i < 41; i++) {
                double w = *hg_volume_at(v, i, j, k);
                sum += w;
                m2[0] += w * (i - 20) * (i - 20) * 0.25;
                m2[1] += w * (j - 20) * (j - 20);
                m2[2] += w * (k - 20) * (k - 20) * 4.0;
            }
    assert_near(sum, 1.0, 1e-5);
    /* variance in mm^2 is sigma^2 on every axis (the 2 mm axis is coarsely sampled: looser) */
    assert_near(m2[0], 2.25, 0.03);
    assert_near(m2[1], 2.25, 0.03);
    assert_near(m2[2], 2.25, 0.15);
    /* a constant image stays constant (edges replicated) */
    for (int64_t t = 0; t < 41 * 41 * 41; t++) v->data[t] = 0.7f;
    OK_INT(hg_volume_gaussian_blur(v, 2.0));
    for (int64_t t = 0; t < 41 * 41 * 41; t++) assert_near(v->data[t], 0.7, 1e-5);
    assert_int_equal(hg_volume_gaussian_blur(v, -1), -1);
    hg_volume_free(v);
}

static void test_noise_and_sampling(void **state) {
    hg_volume *a = OK_PTR(hg_volume_new(20, 20, 20)), *b = OK_PTR(hg_volume_new(20, 20, 20));
    hg_rng r1, r2; hg_rng_seed(&r1, 11); hg_rng_seed(&r2, 11);
    hg_volume_add_noise(a, &r1, 2.0);
    hg_volume_add_noise(b, &r2, 2.0);
    assert_memory_equal(a->data, b->data, sizeof(float) * 8000);
    double s = 0, s2 = 0;
    for (int t = 0; t < 8000; t++) { s += a->data[t]; s2 += a->data[t] * a->data[t]; }
    assert_near(s / 8000, 0.0, 0.1);
    assert_near(sqrt(s2 / 8000), 2.0, 0.1);
    hg_rng_seed(&r2, 12);
    hg_volume_add_noise(b, &r2, 2.0);
    assert_true(memcmp(a->data, b->data, sizeof(float) * 8000) != 0);
    /* trilinear reproduces a linear function exactly, outside gives `outside` */
    for (int64_t k = 0; k < 20; k++)
        for (int64_t j = 0; j < 20; j++)
            for (int64_t i = 0; i < 20; i++) *hg_volume_at(a, i, j, k) = (float)(0.5 * i - 0.25 * j + 0.125 * k + 1);
    a->affine[0][0] = 2; a->affine[0][3] = -3; /* world x = 2 i - 3 */
    double ijk[3] = {3.3, 7.9, 18.6}, xyz[3] = {2 * 3.3 - 3, 7.9, 18.6};
    double want = 0.5 * 3.3 - 0.25 * 7.9 + 0.125 * 18.6 + 1;
    assert_near(hg_volume_sample_voxel(a, ijk, -5), want, 1e-5);
    assert_near(hg_volume_sample_world(a, xyz, -5), want, 1e-5);
    double edge[3] = {19, 19, 19}, out[3] = {19.01, 3, 3};
    assert_near(hg_volume_sample_voxel(a, edge, -5), 0.5 * 19 - 0.25 * 19 + 0.125 * 19 + 1, 1e-5);
    assert_near(hg_volume_sample_voxel(a, out, -5), -5, 0);
    hg_volume_free(a);
    hg_volume_free(b);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sphere_partial_volume),
        cmocka_unit_test(test_hex_local_coords),
        cmocka_unit_test(test_locator_matches_brute_force),
        cmocka_unit_test(test_hex_fraction_volume),
        cmocka_unit_test(test_blur_moments),
        cmocka_unit_test(test_noise_and_sampling),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
