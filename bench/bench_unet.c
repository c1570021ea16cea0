/* U-Net speed and memory at the paper's size: 64^3 input, B = 16, batch 1, float32.
 *   unet_fwd_s             forward with the graph recorded (training mode, dropout on)
 *   unet_fwd_bwd_s         forward + backward (no optimizer)
 *   conv_gflops            171 GFLOP (3x the forward's conv work, REFERENCE.md) / fwd_bwd time
 *   sgemm_gflops           raw cblas_sgemm 2048^3 in the same run, for scale
 *   unet_infer_s           hg_unet_infer: no graph, intermediates released as it goes
 *   unet_step_peak_rss_mb  VmHWM of a forked child that runs one training step (forward,
 *                          backward, Adam) and nothing else
 *   unet_infer_tensors_mb  most tensor memory the inference pass held at once (no conv scratch)
 *   unet_fwd_conv_gflop    the forward's conv FLOPs counted from the layer shapes (57 expected)
 *   unet_threads           OpenMP's thread count, which the conv kernels use too
 * Times are the best of `reps` runs after a warm-up (the machine is shared and noisy). */
#include <cblas.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include "nn/unet.h"
#include "tensor/optim.h"

enum { S = 64, REPS = 2 };

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void die(const char *what) {
    fprintf(stderr, "bench_unet: %s: %s\n", what, hg_error());
    exit(1);
}

/* Output resolution divisor and number of uses of each conv (n2..n5 run twice). */
static double forward_conv_flops(hg_unet_config cfg) {
    static const int div[HG_UNET_N_WEIGHTS] = {
        [HG_UNET_C1_1] = 1, [HG_UNET_C1_2] = 1, [HG_UNET_LC1] = 1, [HG_UNET_C2] = 2, [HG_UNET_N2] = 2,
        [HG_UNET_C3] = 4, [HG_UNET_N3] = 4, [HG_UNET_C4] = 8, [HG_UNET_N4] = 8, [HG_UNET_C5] = 16,
        [HG_UNET_N5] = 16, [HG_UNET_L0U] = 8, [HG_UNET_L0] = 8, [HG_UNET_L1C] = 8, [HG_UNET_L1] = 8,
        [HG_UNET_L1U] = 4, [HG_UNET_L2C] = 4, [HG_UNET_L2] = 4, [HG_UNET_L2U] = 2, [HG_UNET_L3C] = 2,
        [HG_UNET_L3] = 2, [HG_UNET_L3U] = 1, [HG_UNET_L4C] = 1, [HG_UNET_L4] = 1, [HG_UNET_DS2] = 4,
        [HG_UNET_DS3] = 2};
    double flops = 0;
    for (int i = 0; i < HG_UNET_N_WEIGHTS; i++) {
        int64_t sh[5];
        hg_unet_weight_shape(cfg, (hg_unet_weight)i, sh);
        double vox = (double)(S / div[i]) * (S / div[i]) * (S / div[i]);
        int uses = (i == HG_UNET_N2 || i == HG_UNET_N3 || i == HG_UNET_N4 || i == HG_UNET_N5) ? 2 : 1;
        flops += uses * 2.0 * vox * (double)(sh[0] * sh[1] * sh[2] * sh[3] * sh[4]);
    }
    return flops;
}

typedef struct setup {
    hg_params *p;
    hg_unet m;
    hg_ctx *c;
    hg_tensor *x;
    hg_rng rng;
} setup;

static setup make_setup(void) {
    setup s;
    hg_rng_seed(&s.rng, 1);
    s.p = hg_params_new(HG_F32, 8 << 20);
    if (!s.p || hg_unet_init(&s.m, s.p, NULL, HG_UNET_PAPER, &s.rng)) die("init");
    s.c = hg_ctx_new(0, 0);
    if (!s.c) die("context");
    s.c->training = true;
    return s;
}

static hg_tensor *make_input(setup *s) {
    hg_tensor *x = hg_tensor_new(s->c->step, HG_F32, HG_SHAPE(1, 1, S, S, S));
    if (!x) die("input");
    hg_tensor_uniform(x, &s->rng, 0, 1);
    return x;
}

/* One training step; returns forward and backward seconds. */
static void step(setup *s, hg_adam *opt, double *t_fwd, double *t_bwd) {
    hg_ctx_reset(s->c);
    hg_tensor *x = make_input(s);
    double t0 = now();
    hg_unet_out o;
    if (hg_unet_forward(s->c, &s->m, x, &s->rng, &o)) die("forward");
    double t1 = now();
    /* loss = mean(field^2), as torch_unet_only.py */
    hg_tensor *loss = hg_mean(s->c, hg_mul(s->c, o.field, o.field));
    hg_params_zero_grad(s->p);
    if (hg_backward(s->c, loss)) die("backward");
    double t2 = now();
    if (opt && hg_adam_step(opt)) die("adam");
    *t_fwd = t1 - t0;
    *t_bwd = t2 - t1;
}

static double vm_hwm_mb(void) {
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    double kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmHWM:", 6)) kb = atof(line + 6);
    if (f) fclose(f);
    return kb / 1024;
}

/* Peak RSS of one training step, in a child forked before this process allocated anything. */
static double step_peak_rss_mb(void) {
    int fd[2];
    if (pipe(fd)) return -1;
    pid_t pid = fork();
    if (pid == 0) {
        close(fd[0]);
        setup s = make_setup();
        hg_adam *opt = hg_adam_new(s.p, 1e-4);
        double a, b;
        step(&s, opt, &a, &b);
        double mb = vm_hwm_mb();
        if (write(fd[1], &mb, sizeof mb) != sizeof mb) _exit(1);
        _exit(0);
    }
    close(fd[1]);
    double mb = -1;
    if (read(fd[0], &mb, sizeof mb) != sizeof mb) mb = -1;
    close(fd[0]);
    int status;
    waitpid(pid, &status, 0);
    return mb;
}

static double sgemm_gflops(void) {
    const int n = 2048;
    float *a = malloc(sizeof(float) * n * n), *b = malloc(sizeof(float) * n * n), *c = malloc(sizeof(float) * n * n);
    for (long i = 0; i < (long)n * n; i++) a[i] = (float)(i % 7) * 0.1f, b[i] = (float)(i % 5) * 0.2f;
    double best = 1e30;
    for (int r = 0; r < 3; r++) {
        double t0 = now();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, n, n, n, 1.0f, a, n, b, n, 0.0f, c, n);
        double t = now() - t0;
        if (t < best) best = t;
    }
    free(a), free(b), free(c);
    return 2.0 * n * n * (double)n / best / 1e9;
}

int main(void) {
    double rss = step_peak_rss_mb();

    setup s = make_setup();
    double fwd = 1e30, fwd_bwd = 1e30, a, b;
    step(&s, NULL, &a, &b); /* warm-up: page in the arenas */
    for (int r = 0; r < REPS; r++) {
        step(&s, NULL, &a, &b);
        if (a < fwd) fwd = a;
        if (a + b < fwd_bwd) fwd_bwd = a + b;
    }
    double infer = 1e30;
    size_t infer_peak = 0;
    for (int r = 0; r < REPS + 1; r++) {
        hg_ctx_reset(s.c);
        hg_tensor *x = make_input(&s);
        double t0 = now();
        hg_unet_out o;
        if (hg_unet_infer(s.c, &s.m, x, false, &o)) die("infer");
        double t = now() - t0;
        if (r > 0 && t < infer) infer = t;
        infer_peak = o.peak_bytes;
    }
    double sg = sgemm_gflops();
    printf("unet_threads: %d threads\n", omp_get_max_threads());
    printf("unet_fwd_s: %.3f s\n", fwd);
    printf("unet_fwd_bwd_s: %.3f s\n", fwd_bwd);
    printf("conv_gflops: %.1f GFLOP/s\n", 171.0 / fwd_bwd);
    printf("sgemm_gflops: %.1f GFLOP/s\n", sg);
    printf("unet_infer_s: %.3f s\n", infer);
    printf("unet_step_peak_rss_mb: %.0f MB\n", rss);
    printf("unet_infer_tensors_mb: %.0f MB\n", (double)infer_peak / (1 << 20));
    printf("unet_fwd_conv_gflop: %.1f GFLOP\n", forward_conv_flops(HG_UNET_PAPER) / 1e9);
    hg_ctx_free(s.c);
    hg_params_free(s.p);
    return 0;
}
