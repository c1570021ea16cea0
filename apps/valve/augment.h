/* Training augmentation: a random smooth B-spline deformation applied consistently to an image
 * and its ground truth. The image is resampled through phi (dst(x) = src(x + u(x))), so
 * whatever sat at y in the source now sits at phi^-1(y): the ground-truth points are moved by
 * the inverse map, computed by fixed-point iteration (mesh/image/deform.h). */
#ifndef VALVE_AUGMENT_H
#define VALVE_AUGMENT_H
#include "apps/valve/dataset.h"
#include <stdbool.h>
#include "tensor/rng.h"
#include "tensor/tensor.h"

/* dst: a deformed copy of src (image and ground truth; landmarks too), owned by the caller
 * (valve_case_free); points (n_points x 3, world mm; NULL with 0) are moved in place with the
 * ground truth (training's fixed ground-truth points). spacing_mm: control-point spacing;
 * amplitude_mm: the coefficients' std (normal) or, with uniform, their half-width (as the
 * authors' U(-max_cp_shift, max_cp_shift) per coefficient); the field is then scaled to a
 * Lipschitz constant of at most 0.4 (it must stay invertible: the authors' is a
 * diffeomorphism by squaring instead). 0 or -1 (dst cleared). */
int valve_augment(const valve_case *src, hg_rng *r, double spacing_mm, double amplitude_mm, bool uniform,
                  valve_case *dst, int64_t n_points, double *points);

/* The authors' augmentation (data_transforms.py BsplineDeformGridSample_64x64x64): the
 * B-spline field, read as a stationary velocity, integrated by `squarings` scaling-and-
 * squaring steps into a diffeomorphism phi = exp(v) (nn/bspline.h: the model's own flow,
 * control spacing sigma voxels, ceil(S / sigma) + 2 control points per axis); the image
 * resampled through phi (dst(x) = src(phi(x)), trilinear, 0 outside), the ground truth,
 * landmarks and points moved by phi^-1 = exp(-v), so no fixed-point inversion and no cap on
 * the amplitude. Control points U(+-amplitude_mm) (uniform) or N(0, amplitude_mm^2), per axis
 * in that axis' voxels. The field's tensors live in c->step (no gradient). dst as
 * valve_augment. 0 or -1 (dst cleared). */
int valve_augment_diffeomorphic(hg_ctx *c, const valve_case *src, hg_rng *r, int sigma, double amplitude_mm,
                                bool uniform, int squarings, valve_case *dst, int64_t n_points, double *points);

#endif
