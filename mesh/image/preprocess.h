/* CT preprocessing, as in the paper (section 3.1): HU window and rescale to [0, 1], resampling
 * to isotropic voxels (trilinear, through the input's voxel-to-world affine), rigid alignment
 * by three landmarks, crop to a cube.
 *
 * The aligned frame ("output world", mm): the landmarks' centroid goes to `center`, the normal
 * of their plane, n = (l1 - l0) x (l2 - l0) normalised, goes to +z, and the first landmark's
 * direction from the centroid (projected into the plane) goes to the azimuth `azimuth_rad`
 * (angle from +x towards +y). Or, with `use_reference`, the landmarks' frame goes onto the
 * frame of three reference landmarks (e.g. a template's): centroid onto their centroid, normal
 * onto their normal, first direction onto their first direction. The output volume is size^3
 * voxels of `spacing` mm centred on cube_center: voxel (i, j, k) is at
 * cube_center + spacing * ((i, j, k) - (size - 1) / 2) in the aligned frame.
 * Everything maps back to the scanner through the returned 4x4 matrices. */
#ifndef HG_MESH_PREPROCESS_H
#define HG_MESH_PREPROCESS_H
#include "volume.h"

typedef struct hg_prep_opts {
    double window_lo, window_hi;  /* HU window: lo -> 0, hi -> 1, clamped */
    int size;                     /* output voxels per axis */
    double spacing;               /* output voxel size, mm */
    double center[3];             /* where the landmarks' centroid goes in the aligned frame */
    double azimuth_rad;           /* where the first landmark's direction goes */
    int use_reference;            /* 1: align onto `reference` instead of center/azimuth */
    double reference[3][3];       /* reference landmarks in the aligned frame */
    double cube_center[3];        /* aligned-frame position of the output cube's centre */
    int antialias;                /* 1: Gaussian prefilter on input axes finer than spacing */
} hg_prep_opts;

/* Window [-100, 700] HU, 64^3, 1 mm, centre (0, 0, 0), azimuth 0, cube centred at 0,
 * anti-aliasing on. */
hg_prep_opts hg_prep_default_opts(void);

/* In place: v = clamp((v - lo) / (hi - lo), 0, 1); -1 unless hi > lo. */
int hg_prep_window(hg_volume *v, double lo, double hi);

/* The rigid map (4x4, rotation + translation) from scanner world to the aligned frame defined
 * by landmarks lm[0..2] (scanner mm). -1 (hg_error) if the landmarks are (nearly) collinear
 * or the first one sits at their centroid. */
int hg_prep_landmark_frame(const double lm[3][3], const double center[3], double azimuth_rad,
                           double scanner_to_aligned[4][4]);

/* The scanner -> aligned map that hg_prep_ct uses for these options. */
int hg_prep_alignment(const double lm[3][3], const hg_prep_opts *o, double scanner_to_aligned[4][4]);

/* The whole pipeline. Returns the output volume (its affine = voxel -> aligned frame) and
 * fills voxel_to_scanner (output voxel -> scanner mm) and aligned_to_scanner (aligned frame
 * mm -> scanner mm) when not NULL. Voxels whose source falls outside the input get 0 (the
 * bottom of the window). Only the input region the cube samples is read (windowed into a
 * small copy). With antialias, input axes finer than the output spacing are first smoothed
 * by a Gaussian of sigma = sqrt(spacing^2 - input_spacing^2) / 2.355 mm (the output voxel's
 * FWHM), so that fine scans do not alias. NULL (hg_error) on bad input. */
hg_volume *hg_prep_ct(const hg_volume *in, const double lm[3][3], const hg_prep_opts *o,
                      double voxel_to_scanner[4][4], double aligned_to_scanner[4][4]);

/* The resampling under hg_prep_ct, for any output grid: `in` windowed (lo -> 0, hi -> 1,
 * clamped; a window of [0, 1] leaves a windowed image as it is), prefiltered as hg_prep_ct does
 * (antialias; the output's voxel size = its affine's smallest column norm) and sampled
 * trilinearly at the voxels of a size[0] x size[1] x size[2] grid whose voxel_to_world maps
 * into in's world. Voxels outside in's outer voxel centres get 0; *inside_fraction (may be
 * NULL) gets the fraction of output voxels inside. The output's affine = voxel_to_world. */
hg_volume *hg_prep_resample(const hg_volume *in, const int64_t size[3], const double voxel_to_world[4][4],
                            double window_lo, double window_hi, int antialias, double *inside_fraction);

#endif
