/* End to end: a 2-layer MLP learns a smooth 2-d function with Adam and with SGD + momentum
 * (the loss falls by more than 20x), and a 10,000-step loop that resets the step context
 * every step runs in constant memory (the arenas' high-water marks after step 10 equal those
 * after step 10,000, parameters and optimizer state untouched in size and place). */
#include "test_tensor_ops.h"
#include "tensor/optim.h"

typedef struct net { hg_params *p; hg_tensor *w1, *b1, *w2, *b2; } net;

/* 2 -> hidden -> 1, weights normal / sqrt(fan_in), biases 0. */
static net net_new(hg_dtype dt, int hidden, hg_rng *r) {
    net n = {OK_PTR(hg_params_new(dt, 1 << 16)), NULL, NULL, NULL, NULL};
    n.w1 = OK_PTR(hg_param_new(n.p, "fc1.weight", HG_SHAPE(2, hidden)));
    n.b1 = OK_PTR(hg_param_new(n.p, "fc1.bias", HG_SHAPE(hidden)));
    n.w2 = OK_PTR(hg_param_new(n.p, "fc2.weight", HG_SHAPE(hidden, 1)));
    n.b2 = OK_PTR(hg_param_new(n.p, "fc2.bias", HG_SHAPE(1)));
    hg_tensor_normal(n.w1, r, 0, 1 / sqrt(2.0));
    hg_tensor_normal(n.w2, r, 0, 1 / sqrt((double)hidden));
    return n;
}

/* mean((fc2(tanh(fc1(x))) - y)^2) */
static hg_tensor *net_loss(hg_ctx *c, const net *n, hg_tensor *x, hg_tensor *y) {
    hg_tensor *h = hg_tanh(c, hg_add(c, hg_matmul(c, x, n->w1), n->b1));
    hg_tensor *d = hg_sub(c, hg_add(c, hg_matmul(c, h, n->w2), n->b2), y);
    return hg_mean(c, hg_mul(c, d, d));
}

/* x uniform in [-1, 1]^2, y = sin(2 x0) cos(x1) + x0 x1 */
static void make_data(hg_arena *a, hg_rng *r, hg_dtype dt, int64_t batch, hg_tensor **x, hg_tensor **y) {
    *x = rand_tensor(a, r, dt, HG_SHAPE(batch, 2), -1, 1);
    *y = OK_PTR(hg_tensor_new(a, dt, HG_SHAPE(batch, 1)));
    for (int64_t i = 0; i < batch; i++) {
        double x0 = hg_tensor_get(*x, 2 * i), x1 = hg_tensor_get(*x, 2 * i + 1);
        hg_tensor_set(*y, i, sin(2 * x0) * cos(x1) + x0 * x1);
    }
}

/* Train for `steps` steps; returns loss_first / loss_last. */
static double train(bool use_adam, int steps) {
    hg_rng r;
    hg_rng_seed(&r, 7);
    hg_arena *a = OK_PTR(hg_arena_new("data", 1 << 20));
    hg_tensor *x, *y;
    make_data(a, &r, HG_F32, 128, &x, &y);
    net n = net_new(HG_F32, 32, &r);
    hg_adam *adam = use_adam ? OK_PTR(hg_adam_new(n.p, 0.01)) : NULL;
    hg_sgd *sgd = use_adam ? NULL : OK_PTR(hg_sgd_new(n.p, 0.05, 0.9));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    double first = 0, last = 0;
    for (int s = 0; s < steps; s++) {
        hg_params_zero_grad(n.p);
        hg_tensor *loss = OK_PTR(net_loss(c, &n, x, y));
        last = hg_tensor_item(loss);
        if (s == 0) first = last;
        OK_INT(hg_backward(c, loss));
        OK_INT(adam ? hg_adam_step(adam) : hg_sgd_step(sgd));
        hg_ctx_reset(c);
    }
    hg_ctx_free(c);
    hg_adam_free(adam);
    hg_sgd_free(sgd);
    hg_params_free(n.p);
    hg_arena_free(a);
    print_message("%s: loss %.4g -> %.4g (%.0fx)\n", use_adam ? "adam" : "sgd+momentum", first, last, first / last);
    return first / last;
}

static void test_mlp_learns_with_adam(void **state) { assert_true(train(true, 1500) > 20); }
static void test_mlp_learns_with_sgd_momentum(void **state) { assert_true(train(false, 1500) > 20); }

static void test_constant_memory(void **state) {
    hg_rng r;
    hg_rng_seed(&r, 11);
    hg_arena *a = OK_PTR(hg_arena_new("data", 1 << 20));
    hg_tensor *x, *y;
    make_data(a, &r, HG_F32, 32, &x, &y);
    net n = net_new(HG_F32, 16, &r);
    hg_adam *adam = OK_PTR(hg_adam_new(n.p, 0.01));
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    size_t step_hw10 = 0, scratch_hw10 = 0, meta10 = 0;
    int64_t numel10 = 0;
    void *m10 = NULL, *data10 = NULL;
    for (int s = 1; s <= 10000; s++) {
        hg_params_zero_grad(n.p);
        hg_tensor *loss = OK_PTR(net_loss(c, &n, x, y));
        OK_INT(hg_backward(c, loss));
        OK_INT(hg_adam_step(adam));
        assert_true(c->step->used > 0); /* the step really allocated in the arena */
        hg_ctx_reset(c);
        assert_int_equal(c->step->used, 0);
        if (s == 10) {
            step_hw10 = c->step->high_water;
            scratch_hw10 = c->scratch->high_water;
            meta10 = n.p->meta->used;
            numel10 = n.p->numel;
            m10 = adam->m;
            data10 = n.p->data;
        }
    }
    assert_true(step_hw10 > 0);
    assert_int_equal(c->step->high_water, step_hw10);
    assert_int_equal(c->scratch->high_water, scratch_hw10);
    assert_int_equal(n.p->meta->used, meta10);
    assert_int_equal(n.p->numel, numel10);
    assert_ptr_equal(adam->m, m10);
    assert_ptr_equal(n.p->data, data10);
    assert_int_equal(adam->step, 10000);
    hg_ctx_free(c);
    hg_adam_free(adam);
    hg_params_free(n.p);
    hg_arena_free(a);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_mlp_learns_with_adam),
        cmocka_unit_test(test_mlp_learns_with_sgd_momentum),
        cmocka_unit_test(test_constant_memory),
    };
    return cmocka_run_group_tests_name("tensor_train", tests, NULL, NULL);
}
