/* The image side of valve predict: each image compared with the checkpoint's voxel frame and
 * brought into it, or refused.
 *
 * Frames. The model works on the voxels of its training images: cfg.image_size^3 voxels whose
 * voxel_to_world (stored in the checkpoint) places them in the template's frame ("model
 * world", mm). An image's voxels are in that frame through:
 *   - IMAGE's transform file (IMAGE's stem + .transform.json, as valve prep writes) when it
 *     has voxel_to_aligned and its voxel_to_scanner is IMAGE's affine (within 1e-4): the
 *     image is a prepped scan in scanner mm, voxel_to_aligned its voxels in the model world;
 *   - otherwise IMAGE's own affine (valve phantoms' images: their world is the model's).
 * The mesh is written in the image's world (scanner mm for a prepped scan): model world ->
 * image world = affine * voxel_to_aligned^-1 (the identity without a transform file).
 *
 * Checks, in order (the first failing one refuses the image, one line):
 *   intensities: finite; within [-0.01, 1.01] (the model was trained on HU windowed to [0, 1];
 *     e.g. raw HU are refused); not constant (max - min >= 0.01);
 *   frame: size and voxel_to_model equal to the checkpoint's (1e-4 of a voxel in the axes,
 *     1e-3 mm in the origin) -> used as is; otherwise (another spacing, orientation, flipped
 *     axes, origin or size) resampled into the checkpoint's frame (hg_prep_resample: trilinear,
 *     prefiltered when finer), unless fewer than 80 % of the model's voxels fall inside the
 *     image -> refused. */
#ifndef VALVE_IMAGE_FRAME_H
#define VALVE_IMAGE_FRAME_H
#include <stddef.h>
#include "apps/valve/run.h"
#include "mesh/image/volume.h"

/* IMAGE's voxels in the model world (as above): voxel_to_aligned of its transform file when
 * that belongs to it (returns 1: the image is in scanner mm), else its affine (0); note (n
 * bytes) says which. -1 (hg_error) on a transform file that cannot be read or has no
 * voxel_to_scanner / voxel_to_aligned. */
int valve_image_model_frame(const char *path, const hg_volume *img, double voxel_to_model[4][4], char *note, size_t n);

/* Reads IMAGE (NIfTI) and returns it on the model's voxel grid (cfg.image_size^3, the
 * checkpoint's voxels), its affine = voxel -> the image's world (where meshes are written).
 * decision (n bytes) gets one line saying what was found and done ("as is" / "resampled
 * from ..."). NULL + hg_error() (one line naming the file) if refused or unreadable. */
hg_volume *valve_image_for_model(const valve_run *r, const char *path, char *decision, size_t n);

#endif
