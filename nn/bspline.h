/* Diffeomorphic B-spline space deformation (as AirLab's, REFERENCE.md section 1).
 *
 * A network predicts a 3-channel field (N,3,D,H,W) in normalized [-1,1] coordinates, channel
 * order (x,y,z) = (W,H,D) as grid_sample's grid. From it:
 *   1. control points: the field sampled on a coarse grid of cp = size/sigma + 2 points per
 *      axis (an identity grid, align_corners) -> (N,3,cpD,cpH,cpW);
 *   2. dense flow: conv_transpose3d of the control points with the separable B-spline kernel
 *      (stride sigma, groups 3), cropped to the image centred between control points;
 *   3. scaling and squaring: d = flow / 2^s, then s times d = d + grid_sample(d, grid + d),
 *      which integrates the stationary velocity field into a diffeomorphism.
 * The displacement at any point is then hg_sample_points3d(d, points). */
#ifndef HG_BSPLINE_H
#define HG_BSPLINE_H
#include "nn.h"

typedef struct hg_bspline {
    int64_t size[3];     /* D, H, W of the dense field */
    int sigma[3];        /* control-point spacing in voxels, per axis */
    int order;           /* 3 = cubic */
    int64_t cp[3];       /* control points per axis */
    int64_t crop[3];     /* first voxel of the image inside the transposed-conv output */
    hg_tensor *kernel;   /* (3, 1, kD, kH, kW), one copy per channel (groups = 3) */
    hg_tensor *cp_grid;  /* (1, cpD, cpH, cpW, 3) identity grid of the control points */
    hg_tensor *image_grid; /* (1, D, H, W, 3) identity grid of the image */
} hg_bspline;

/* 1-D kernel: a box of `sigma` ones convolved with itself `order` times, each time divided by
 * sigma; length sigma + order (sigma - 1); it sums to sigma (partition of unity at stride
 * sigma). out must hold that many values; returns the length. */
int hg_bspline_kernel1d(int sigma, int order, double *out);

/* Precompute kernel and grids (in arena a, constants) for a D x H x W field. */
int hg_bspline_init(hg_bspline *b, hg_arena *a, hg_dtype dt, const int64_t size[3],
                    const int sigma[3], int order);
/* field (N,3,D,H,W) -> control points (N,3,cpD,cpH,cpW). */
hg_tensor *hg_bspline_control_points(hg_ctx *c, const hg_bspline *b, hg_tensor *field);
/* control points (N,3,cpD,cpH,cpW) -> dense flow (N,3,D,H,W). */
hg_tensor *hg_bspline_dense(hg_ctx *c, const hg_bspline *b, hg_tensor *cp);
/* flow (N,3,D,H,W) -> displacement of the diffeomorphism after `steps` squarings
 * (0 = the flow itself). grid: (1,D,H,W,3) identity grid, align_corners = true. */
hg_tensor *hg_scaling_squaring(hg_ctx *c, hg_tensor *flow, int steps, const hg_tensor *grid);

#endif
