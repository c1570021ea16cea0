/* Surface sampling: points lie on their faces, faces are hit in proportion to area (triangles
 * and quads), the barycentric recipe, reproducibility with the rng, float64 gradcheck, errors. */
#include "testutil.h"
#include "losses/losses.h"

/* two triangles of area 0.5 and 2 (a right triangle and a scaled copy), one quad of area 1 */
static const double verts_v[] = {0, 0, 0, 1, 0, 0, 0, 1, 0,        /* tri 0: area 0.5 */
                                 0, 0, 1, 2, 0, 1, 0, 2, 1,        /* tri 1: area 2 */
                                 0, 0, 3, 1, 0, 3, 1, 1, 3, 0, 1, 3}; /* quad: area 1 */

static void test_sample_on_faces_and_area_weighted(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 24));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 26, 1 << 26));
    hg_tensor *V = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(10, 3), verts_v));
    const int64_t tris[6] = {0, 1, 2, 3, 4, 5};
    hg_rng r; hg_rng_seed(&r, 1);
    enum { S = 60000 };
    int64_t *face = malloc(sizeof(int64_t) * S);
    hg_tensor *P = OK_PTR(hg_sample_surface(c, V, tris, 2, 3, S, &r, face));
    int64_t count[2] = {0, 0};
    double mean_x0 = 0;
    for (int64_t s = 0; s < S; s++) {
        double x = hg_tensor_get(P, 3 * s), y = hg_tensor_get(P, 3 * s + 1), z = hg_tensor_get(P, 3 * s + 2);
        double k = face[s] == 0 ? 1 : 2;   /* the triangle is {x, y >= 0, x + y <= k} at z = face */
        assert_near(z, (double)face[s], 1e-15);
        assert_true(x >= -1e-15 && y >= -1e-15 && x + y <= k + 1e-12);
        count[face[s]]++;
        if (face[s] == 0) mean_x0 += x;
    }
    /* area 0.5 : 2 -> probability 0.2 : 0.8 (std of the fraction ~ 0.0016) */
    assert_near((double)count[0] / S, 0.2, 0.008);
    /* uniform on the triangle: the mean of x is the centroid's 1/3 */
    assert_near(mean_x0 / (double)count[0], 1.0 / 3.0, 0.01);
    /* the same seed gives the same points */
    hg_rng r2; hg_rng_seed(&r2, 1);
    hg_tensor *P2 = OK_PTR(hg_sample_surface(c, V, tris, 2, 3, S, &r2, NULL));
    assert_close(P2, P, 0, 0);
    /* barycentric recipe: reproduce the first point from the generator's draws */
    hg_rng r3; hg_rng_seed(&r3, 1);
    double pick = hg_rng_uniform(&r3) * 2.5, su = sqrt(hg_rng_uniform(&r3)), v = hg_rng_uniform(&r3);
    int f = pick < 0.5 ? 0 : 1;
    const double *v0 = verts_v + 9 * f, *v1 = v0 + 3, *v2 = v0 + 6;
    for (int d = 0; d < 3; d++)
        assert_near(hg_tensor_get(P, d), (1 - su) * v0[d] + su * (1 - v) * v1[d] + su * v * v2[d], 1e-15);
    /* quads: split into two triangles, uniform over the unit square */
    const int64_t quad[4] = {6, 7, 8, 9};
    hg_tensor *Q = OK_PTR(hg_sample_surface(c, V, quad, 1, 4, S, &r, face));
    double qx = 0, qy = 0, upper = 0;
    for (int64_t s = 0; s < S; s++) {
        double x = hg_tensor_get(Q, 3 * s), y = hg_tensor_get(Q, 3 * s + 1);
        assert_true(x >= -1e-15 && x <= 1 + 1e-15 && y >= -1e-15 && y <= 1 + 1e-15);
        assert_near(hg_tensor_get(Q, 3 * s + 2), 3, 1e-14);
        assert_int_equal(face[s], 0);
        qx += x; qy += y; upper += y > x;
    }
    assert_near(qx / S, 0.5, 0.01);
    assert_near(qy / S, 0.5, 0.01);
    assert_near(upper / S, 0.5, 0.01);
    free(face);
    hg_ctx_free(c);
    hg_arena_free(a);
}

typedef struct sample_user { const int64_t *faces; int64_t nf; int k; } sample_user;
static hg_tensor *f_sample(hg_ctx *c, hg_tensor *const *in, void *user) {
    sample_user *u = user;
    hg_rng r; hg_rng_seed(&r, 77);    /* the same draws at every evaluation */
    return hg_sample_surface(c, in[0], u->faces, u->nf, u->k, 40, &r, NULL);
}

static void test_sample_gradcheck(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 22));
    hg_tensor *V = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(10, 3), verts_v));
    const int64_t tris[6] = {0, 1, 2, 3, 4, 5}, quad[4] = {6, 7, 8, 9};
    sample_user t = {tris, 2, 3}, q = {quad, 1, 4};
    GRADCHECK(f_sample, 1, &V, &t, NULL);
    GRADCHECK(f_sample, 1, &V, &q, NULL);
    hg_arena_free(a);
}

static void test_sample_errors(void **state) {
    hg_arena *a = OK_PTR(hg_arena_new("t", 1 << 20));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 22, 1 << 22));
    hg_tensor *V = OK_PTR(hg_tensor_from(a, HG_F64, HG_SHAPE(10, 3), verts_v));
    hg_rng r; hg_rng_seed(&r, 1);
    const int64_t bad[3] = {0, 1, 10}, degenerate[3] = {0, 0, 1}, ok[3] = {0, 1, 2};
    assert_null(hg_sample_surface(c, V, bad, 1, 3, 5, &r, NULL));
    assert_non_null(strstr(hg_error(), "outside"));
    assert_null(hg_sample_surface(c, V, degenerate, 1, 3, 5, &r, NULL));
    assert_non_null(strstr(hg_error(), "zero area"));
    assert_null(hg_sample_surface(c, V, ok, 1, 5, 5, &r, NULL));
    assert_null(hg_sample_surface(c, V, ok, 1, 3, 5, NULL, NULL));
    hg_tensor *W = hg_tensor_copy(a, V);
    hg_tensor_set(W, 4, NAN);
    assert_null(hg_sample_surface(c, W, ok, 1, 3, 5, &r, NULL));
    assert_non_null(strstr(hg_error(), "not finite"));
    hg_tensor *P = OK_PTR(hg_sample_surface(c, V, ok, 1, 3, 0, &r, NULL)); /* zero samples: (0, 3) */
    assert_int_equal(P->numel, 0);
    assert_int_equal(c->scratch->used, 0);
    hg_ctx_free(c);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sample_on_faces_and_area_weighted),
        cmocka_unit_test(test_sample_gradcheck),
        cmocka_unit_test(test_sample_errors),
    };
    return cmocka_run_group_tests_name("losses_sample", tests, NULL, NULL);
}
