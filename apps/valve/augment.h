/* Training augmentation: a random smooth B-spline deformation applied consistently to an image
 * and its ground truth. The image is resampled through phi (dst(x) = src(x + u(x))), so
 * whatever sat at y in the source now sits at phi^-1(y): the ground-truth points are moved by
 * the inverse map, computed by fixed-point iteration (mesh/image/deform.h). */
#ifndef VALVE_AUGMENT_H
#define VALVE_AUGMENT_H
#include "apps/valve/dataset.h"
#include <stdbool.h>
#include "tensor/rng.h"

/* dst: a deformed copy of src (image and ground truth; landmarks too), owned by the caller
 * (valve_case_free); points (n_points x 3, world mm; NULL with 0) are moved in place with the
 * ground truth (training's fixed ground-truth points). spacing_mm: control-point spacing;
 * amplitude_mm: the coefficients' std (normal) or, with uniform, their half-width (as the
 * authors' U(-max_cp_shift, max_cp_shift) per coefficient); the field is then scaled to a
 * Lipschitz constant of at most 0.4 (it must stay invertible: the authors' is a
 * diffeomorphism by squaring instead). 0 or -1 (dst cleared). */
int valve_augment(const valve_case *src, hg_rng *r, double spacing_mm, double amplitude_mm, bool uniform,
                  valve_case *dst, int64_t n_points, double *points);

#endif
