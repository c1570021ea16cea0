/* Diffeomorphic B-spline transform: composition of grid_sample, conv_transpose3d, slice and
 * add, so its gradient is theirs (no op of its own). */
#include "nn/bspline.h"
#include <string.h>

int hg_bspline_kernel1d(int sigma, int order, double *out) {
    /* b_0 = box(sigma); b_{k+1} = (b_k * box(sigma)) / sigma  (full convolution) */
    int len = sigma;
    for (int i = 0; i < sigma; i++) out[i] = 1.0;
    double tmp[1024];
    for (int k = 0; k < order; k++) {
        int nlen = len + sigma - 1;
        for (int i = 0; i < nlen; i++) {
            double s = 0;
            for (int j = 0; j < sigma; j++)
                if (i - j >= 0 && i - j < len) s += out[i - j];
            tmp[i] = s / sigma;
        }
        memcpy(out, tmp, sizeof(double) * (size_t)nlen);
        len = nlen;
    }
    return len;
}

int hg_bspline_init(hg_bspline *b, hg_arena *a, hg_dtype dt, const int64_t size[3],
                    const int sigma[3], int order) {
    memset(b, 0, sizeof *b);
    if (order < 0 || order > 5) return hg_fail("bspline: order %d (0 to 5 supported)", order);
    double k1[3][256];
    int klen[3];
    for (int ax = 0; ax < 3; ax++) {
        if (sigma[ax] < 1 || (int64_t)sigma[ax] > size[ax] || sigma[ax] > 40)
            return hg_fail("bspline: spacing %d on an axis of %lld voxels", sigma[ax], (long long)size[ax]);
        b->size[ax] = size[ax];
        b->sigma[ax] = sigma[ax];
        klen[ax] = hg_bspline_kernel1d(sigma[ax], order, k1[ax]);
        /* cp points spaced sigma apart cover the image with one spare on each side */
        b->cp[ax] = (size[ax] + sigma[ax] - 1) / sigma[ax] + 2;
        /* transposed-conv output (cp - 1) sigma - 2 pad + klen, pad = (klen - 1) / 2 */
        int64_t full = (b->cp[ax] - 1) * sigma[ax] - 2 * ((klen[ax] - 1) / 2) + klen[ax];
        b->crop[ax] = (full - size[ax]) / 2;
    }
    b->order = order;
    b->kernel = hg_tensor_new(a, dt, HG_SHAPE(3, 1, klen[0], klen[1], klen[2]));
    if (!b->kernel) return -1;
    int64_t per = (int64_t)klen[0] * klen[1] * klen[2];
    for (int i = 0; i < klen[0]; i++)
        for (int j = 0; j < klen[1]; j++)
            for (int k = 0; k < klen[2]; k++) {
                double v = k1[0][i] * k1[1][j] * k1[2][k];
                for (int ch = 0; ch < 3; ch++)
                    hg_tensor_set(b->kernel, ch * per + ((int64_t)i * klen[1] + j) * klen[2] + k, v);
            }
    /* The grids are constants: build them with a context lent arena a. */
    hg_ctx *tmp = hg_ctx_in(a);
    if (!tmp) return -1;
    b->cp_grid = hg_identity_grid3d(tmp, dt, b->cp[0], b->cp[1], b->cp[2], true);
    b->image_grid = hg_identity_grid3d(tmp, dt, size[0], size[1], size[2], true);
    hg_ctx_free(tmp);
    return b->cp_grid && b->image_grid ? 0 : -1;
}

hg_tensor *hg_bspline_control_points(hg_ctx *c, const hg_bspline *b, hg_tensor *field) {
    if (!field) return NULL;
    if (field->ndim != 5 || field->shape[1] != 3)
        return hg_fail("bspline: field must be (N,3,D,H,W)"), NULL;
    hg_tensor *grid = b->cp_grid;
    if (field->shape[0] != 1) {
        grid = hg_expand(c, grid, HG_SHAPE(field->shape[0], b->cp[0], b->cp[1], b->cp[2], 3));
    }
    return hg_grid_sample3d(c, field, grid, true, HG_PAD_ZEROS);
}

hg_tensor *hg_bspline_dense(hg_ctx *c, const hg_bspline *b, hg_tensor *cp) {
    if (!cp) return NULL;
    hg_conv_args args = {.groups = 3};
    for (int ax = 0; ax < 3; ax++) {
        args.stride[ax] = b->sigma[ax];
        args.pad[ax] = (int)(b->kernel->shape[2 + ax] - 1) / 2;
    }
    hg_tensor *flow = hg_conv_transpose3d(c, cp, b->kernel, NULL, args);
    for (int ax = 0; ax < 3 && flow; ax++)
        flow = hg_slice(c, flow, 2 + ax, b->crop[ax], b->crop[ax] + b->size[ax]);
    return flow;
}

hg_tensor *hg_scaling_squaring(hg_ctx *c, hg_tensor *flow, int steps, const hg_tensor *grid) {
    if (!flow || !grid) return NULL;
    if (steps < 0 || steps > 30) return hg_fail("scaling and squaring: %d steps", steps), NULL;
    hg_tensor *d = hg_scale(c, flow, 1.0 / (double)(1 << steps));
    static const int to_grid[5] = {0, 2, 3, 4, 1}; /* (N,3,D,H,W) -> (N,D,H,W,3) */
    for (int s = 0; s < steps && d; s++) {
        hg_tensor *where = hg_add(c, hg_permute(c, d, to_grid), (hg_tensor *)grid);
        d = hg_add(c, d, hg_grid_sample3d(c, d, where, true, HG_PAD_ZEROS));
    }
    return d;
}
