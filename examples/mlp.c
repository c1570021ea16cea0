/* A model composed from the engine's ops, trained with Adam, and its gradient checked:
 * the README's example. make builds it as build/examples/mlp. */
#include <stdio.h>
#include <hexgrad/hexgrad.h>

/* y = tanh(x W1) W2, a two-layer network */
static hg_tensor *mlp(hg_ctx *c, hg_tensor *x, hg_tensor *w1, hg_tensor *w2) {
    return hg_matmul(c, hg_tanh(c, hg_matmul(c, x, w1)), w2);
}
static hg_tensor *mlp_of(hg_ctx *c, hg_tensor *const *in, void *user) {
    (void)user;
    return mlp(c, in[0], in[1], in[2]);
}

int main(void) {
    hg_ctx *c = hg_ctx_new(0, 0);
    hg_arena *data = hg_arena_new("data", 1 << 20);
    hg_params *p = hg_params_new(HG_F32, 0);
    hg_tensor *w1 = hg_param_new(p, "w1", HG_SHAPE(4, 16)), *w2 = hg_param_new(p, "w2", HG_SHAPE(16, 1));
    hg_rng r;
    hg_rng_seed(&r, 1);
    hg_tensor_normal(w1, &r, 0, 0.5);
    hg_tensor_normal(w2, &r, 0, 0.5);
    hg_tensor *x = hg_tensor_new(data, HG_F32, HG_SHAPE(32, 4)), *target = hg_tensor_new(data, HG_F32, HG_SHAPE(32, 1));
    hg_tensor_uniform(x, &r, -1, 1);
    for (int i = 0; i < 32; i++) hg_tensor_set(target, i, hg_tensor_get(x, 4 * i) * hg_tensor_get(x, 4 * i + 1));
    hg_adam *opt = hg_adam_new(p, 1e-2);
    for (int step = 0; step < 1000; step++) {
        hg_tensor *loss = hg_mean(c, hg_pow(c, hg_sub(c, mlp(c, x, w1, w2), target), 2));
        if (!loss || hg_backward(c, loss) || hg_adam_step(opt)) { fprintf(stderr, "%s\n", hg_error()); return 1; }
        if (step % 250 == 0) printf("step %d loss %.5f\n", step, hg_tensor_item(loss));
        hg_params_zero_grad(p);
        hg_ctx_reset(c);            /* the graph and every intermediate: gone in one call */
    }
    /* the gradient of the composition against central differences, in float64 */
    hg_tensor *in[3] = {hg_tensor_new(data, HG_F64, HG_SHAPE(5, 4)), hg_tensor_new(data, HG_F64, HG_SHAPE(4, 16)),
                     hg_tensor_new(data, HG_F64, HG_SHAPE(16, 1))};
    for (int i = 0; i < 3; i++) hg_tensor_uniform(in[i], &r, -1, 1);
    hg_gc_opts o = {.atol = 1e-8, .rtol = 1e-6};
    printf("gradcheck: %s\n", hg_gradcheck(mlp_of, 3, in, NULL, &o, NULL) ? hg_error() : "ok");
    hg_adam_free(opt);
    hg_params_free(p);
    hg_arena_free(data);
    hg_ctx_free(c);
    return 0;
}
