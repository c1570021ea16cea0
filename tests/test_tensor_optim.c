/* Optimizers against torch.optim: 20 steps of Adam / SGD (momentum, dampening, nesterov,
 * weight decay, a frozen parameter) on a fixed MLP regression written by
 * tests/fixtures/tensor_parity.py; parameters after the steps and the loss at every step match
 * to 1e-9 relative in float64. Also: frozen parameters untouched, NaN gradients refused with
 * nothing updated, settings checked. */
#include "test_tensor_ops.h"
#include "tensor/optim.h"

#define FIX "tests/fixtures/tensor/"

typedef struct mlp { hg_params *p; hg_tensor *w1, *b1, *w2, *b2; } mlp;

static mlp mlp_new(hg_dtype dt, const hg_tensor *init) {
    mlp m = {OK_PTR(hg_params_new(dt, 1 << 12)), NULL, NULL, NULL, NULL};
    m.w1 = OK_PTR(hg_param_new(m.p, "fc1.weight", HG_SHAPE(4, 8)));
    m.b1 = OK_PTR(hg_param_new(m.p, "fc1.bias", HG_SHAPE(8)));
    m.w2 = OK_PTR(hg_param_new(m.p, "fc2.weight", HG_SHAPE(8, 2)));
    m.b2 = OK_PTR(hg_param_new(m.p, "fc2.bias", HG_SHAPE(2)));
    assert_int_equal(hg_params_count(m.p), init->numel);
    for (int64_t i = 0; i < init->numel; i++) {
        if (dt == HG_F64) ((double *)m.p->data)[i] = hg_tensor_get(init, i);
        else ((float *)m.p->data)[i] = (float)hg_tensor_get(init, i);
    }
    return m;
}

/* mean((tanh(X W1 + b1) W2 + b2 - Y)^2) */
static hg_tensor *mlp_loss(hg_ctx *c, const mlp *m, hg_tensor *x, hg_tensor *y) {
    hg_tensor *h = hg_tanh(c, hg_add(c, hg_matmul(c, x, m->w1), m->b1));
    hg_tensor *d = hg_sub(c, hg_add(c, hg_matmul(c, h, m->w2), m->b2), y);
    return hg_mean(c, hg_mul(c, d, d));
}

typedef enum { ADAM, SGD } kind;
typedef struct opt_case {
    const char *name;
    kind k;
    double lr, momentum, dampening, weight_decay, beta1, beta2, eps;
    bool nesterov;
    const char *frozen; /* parameter left out of the torch optimizer */
} opt_case;

static void run_case(const opt_case *oc) {
    hg_arena *a = OK_PTR(hg_arena_new("fixtures", 1 << 22));
    hg_tensor *x = load_npy(a, FIX "opt_x.npy", HG_F64), *y = load_npy(a, FIX "opt_y.npy", HG_F64);
    hg_tensor *init = load_npy(a, FIX "opt_init.npy", HG_F64);
    char path[256];
    snprintf(path, sizeof path, FIX "opt_%s_params.npy", oc->name);
    hg_tensor *want = load_npy(a, path, HG_F64);
    snprintf(path, sizeof path, FIX "opt_%s_losses.npy", oc->name);
    hg_tensor *losses = load_npy(a, path, HG_F64);
    mlp m = mlp_new(HG_F64, init);
    if (oc->frozen) assert_int_equal(hg_params_freeze(m.p, oc->frozen, true), 1);
    hg_adam *adam = NULL;
    hg_sgd *sgd = NULL;
    if (oc->k == ADAM) {
        adam = OK_PTR(hg_adam_new(m.p, oc->lr));
        if (oc->beta1) { adam->beta1 = oc->beta1; adam->beta2 = oc->beta2; adam->eps = oc->eps; }
        adam->weight_decay = oc->weight_decay;
    } else {
        sgd = OK_PTR(hg_sgd_new(m.p, oc->lr, oc->momentum));
        sgd->dampening = oc->dampening;
        sgd->weight_decay = oc->weight_decay;
        sgd->nesterov = oc->nesterov;
    }
    hg_ctx *c = OK_PTR(hg_ctx_new(1 << 24, 1 << 24));
    for (int step = 0; step < 20; step++) {
        hg_params_zero_grad(m.p);
        hg_tensor *loss = OK_PTR(mlp_loss(c, &m, x, y));
        assert_near(hg_tensor_item(loss), hg_tensor_get(losses, step), 1e-9 * hg_tensor_get(losses, step));
        OK_INT(hg_backward(c, loss));
        OK_INT(adam ? hg_adam_step(adam) : hg_sgd_step(sgd));
        hg_ctx_reset(c);
    }
    hg_tensor *got = OK_PTR(hg_tensor_wrap(a, HG_F64, HG_SHAPE(m.p->numel), m.p->data));
    for (int64_t i = 0; i < want->numel; i++) {
        double g = hg_tensor_get(got, i), w = hg_tensor_get(want, i);
        if (!(fabs(g - w) <= 1e-9 * fabs(w) + 1e-12))
            fail_msg("%s: parameter element %lld is %.17g, torch %.17g", oc->name, (long long)i, g, w);
    }
    /* a frozen parameter kept its initial values exactly */
    if (oc->frozen) {
        const hg_param *fp = hg_params_find(m.p, oc->frozen);
        for (int64_t i = 0; i < fp->value->numel; i++)
            assert_near(hg_tensor_get(fp->value, i), hg_tensor_get(init, fp->offset + i), 0);
    }
    hg_ctx_free(c);
    hg_adam_free(adam);
    hg_sgd_free(sgd);
    hg_params_free(m.p);
    hg_arena_free(a);
}

static void test_adam_matches_torch(void **state) {
    run_case(&(opt_case){.name = "adam", .k = ADAM, .lr = 0.01});
    run_case(&(opt_case){.name = "adam_wd_frozen", .k = ADAM, .lr = 0.02, .beta1 = 0.8, .beta2 = 0.99,
                         .eps = 1e-6, .weight_decay = 0.1, .frozen = "fc1.bias"});
}

static void test_sgd_matches_torch(void **state) {
    run_case(&(opt_case){.name = "sgd_plain", .k = SGD, .lr = 0.1});
    run_case(&(opt_case){.name = "sgd_momentum", .k = SGD, .lr = 0.05, .momentum = 0.9});
    run_case(&(opt_case){.name = "sgd_nesterov", .k = SGD, .lr = 0.05, .momentum = 0.9, .nesterov = true,
                         .weight_decay = 0.01});
    run_case(&(opt_case){.name = "sgd_dampening", .k = SGD, .lr = 0.1, .momentum = 0.5, .dampening = 0.3,
                         .weight_decay = 0.001, .frozen = "fc1.bias"});
}

/* One Adam step by hand in float32: with m = v = 0 the first step moves every weight by
 * lr * g / (|g| + eps) (bias correction cancels), i.e. by about lr against the gradient sign. */
static void test_adam_first_step_float32(void **state) {
    hg_params *p = OK_PTR(hg_params_new(HG_F32, 64));
    hg_tensor *w = OK_PTR(hg_param_new(p, "w", HG_SHAPE(3)));
    float *g = w->grad->data;
    g[0] = 2; g[1] = -0.5f; g[2] = 0;
    hg_adam *o = OK_PTR(hg_adam_new(p, 0.1));
    OK_INT(hg_adam_step(o));
    assert_near(hg_tensor_get(w, 0), -0.1 * 2 / (2 + 1e-8), 1e-7);
    assert_near(hg_tensor_get(w, 1), 0.1 * 0.5 / (0.5 + 1e-8), 1e-7);
    assert_near(hg_tensor_get(w, 2), 0, 0);
    assert_int_equal(o->step, 1);
    hg_adam_free(o);
    hg_params_free(p);
}

/* A NaN or Inf gradient: the step fails naming the parameter, and nothing moves (state and
 * step count included). A frozen parameter's NaN gradient is not read. */
static void test_nonfinite_gradients(void **state) {
    hg_params *p = OK_PTR(hg_params_new(HG_F64, 64));
    hg_tensor *a = OK_PTR(hg_param_new(p, "enc.a", HG_SHAPE(2)));
    hg_tensor *b = OK_PTR(hg_param_new(p, "dec.b", HG_SHAPE(2)));
    double *g = p->grad;
    g[0] = 1; g[1] = 1; g[2] = 1; g[3] = NAN;
    hg_adam *adam = OK_PTR(hg_adam_new(p, 0.1));
    hg_sgd *sgd = OK_PTR(hg_sgd_new(p, 0.1, 0.9));
    assert_int_equal(hg_adam_step(adam), -1);
    assert_non_null(strstr(hg_error(), "adam: gradient of dec.b is not finite at element 1"));
    g[3] = INFINITY;
    assert_int_equal(hg_sgd_step(sgd), -1);
    assert_non_null(strstr(hg_error(), "sgd: gradient of dec.b is not finite"));
    for (int i = 0; i < 4; i++) assert_near(((double *)p->data)[i], 0, 0);
    assert_int_equal(adam->step, 0);
    assert_int_equal(sgd->step, 0);
    /* freeze the bad one: the others train */
    assert_int_equal(hg_params_freeze(p, "dec.", true), 1);
    OK_INT(hg_sgd_step(sgd));
    assert_near(hg_tensor_get(a, 0), -0.1, 1e-15);
    assert_near(hg_tensor_get(b, 0), 0, 0);
    OK_INT(hg_adam_step(adam));
    assert_near(hg_tensor_get(a, 1), -0.2, 1e-8);
    assert_near(hg_tensor_get(b, 1), 0, 0);
    hg_adam_free(adam);
    hg_sgd_free(sgd);
    hg_params_free(p);
}

static void test_settings_checked(void **state) {
    hg_params *p = OK_PTR(hg_params_new(HG_F64, 64));
    OK_PTR(hg_param_new(p, "w", HG_SHAPE(2)));
    hg_sgd *sgd = OK_PTR(hg_sgd_new(p, 0.1, 0));
    sgd->nesterov = true;
    assert_int_equal(hg_sgd_step(sgd), -1);
    assert_non_null(strstr(hg_error(), "sgd: nesterov needs momentum > 0 and dampening 0"));
    sgd->nesterov = false;
    sgd->lr = -1;
    assert_int_equal(hg_sgd_step(sgd), -1);
    assert_non_null(strstr(hg_error(), "sgd: invalid settings lr -1"));
    hg_adam *adam = OK_PTR(hg_adam_new(p, 0.1));
    adam->beta1 = 1;
    assert_int_equal(hg_adam_step(adam), -1);
    assert_non_null(strstr(hg_error(), "adam: invalid settings"));
    adam->beta1 = 0.9;
    /* a parameter added after the optimizer was made: its state would not cover it */
    OK_PTR(hg_param_new(p, "late", HG_SHAPE(3)));
    assert_int_equal(hg_adam_step(adam), -1);
    assert_non_null(strstr(hg_error(), "adam: the parameter store has 5 elements, the optimizer was made for 2"));
    hg_adam_free(adam);
    hg_sgd_free(sgd);
    hg_params_free(p);
}

int main(void) {
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_adam_matches_torch),
        cmocka_unit_test(test_sgd_matches_torch),
        cmocka_unit_test(test_adam_first_step_float32),
        cmocka_unit_test(test_nonfinite_gradients),
        cmocka_unit_test(test_settings_checked),
    };
    return cmocka_run_group_tests_name("tensor_optim", tests, NULL, NULL);
}
