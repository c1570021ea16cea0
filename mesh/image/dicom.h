/* DICOM images (CT series) through DCMTK, into a volume with its voxel-to-world affine.
 *
 * World = RAS mm, as NIfTI (and dcm2niix) write it: DICOM's patient coordinates (LPS) with x
 * and y negated. Voxel (i, j, k) = (column, row, slice): i along ImageOrientationPatient's
 * row direction r (the first triple) by the column spacing, j along its column direction c by
 * the row spacing, k along the slice normal n = r x c by the slice spacing, so
 *   world = diag(-1, -1, 1) (IPP_0 + i dx r + j dy c + k dz n).
 * Values are the stored pixel values times RescaleSlope plus RescaleIntercept (per slice:
 * each file may have its own), as float.
 *
 * A folder holds one series, one single-frame file per slice (files whose names start with
 * '.' and DICOMDIR are skipped; subfolders are not read). Slices are ordered by their position
 * along n (ImagePositionPatient . n), not by file name or InstanceNumber; dz is the distance
 * between neighbours. Refused with one line naming a file: a file DCMTK cannot parse (e.g.
 * truncated) or an image without its geometry (ImagePositionPatient, ImageOrientationPatient,
 * PixelSpacing) or pixel data, pixel data it cannot decode, colour or multi-frame images, a second SeriesInstanceUID, another orientation (any
 * cosine off by > 1e-4), size or pixel spacing, two slices at one position, non-uniform
 * spacing (a gap: a neighbour distance off the smallest by more than 1 % + 0.01 mm), and a
 * sheared stack (the step between slices leaving n by more than 1 % + 0.01 mm, as from a
 * gantry tilt). A single file is a one-slice volume (dz = its SliceThickness, or 1 mm). */
#ifndef HG_MESH_DICOM_H
#define HG_MESH_DICOM_H
#ifdef __cplusplus
extern "C" {  /* volume.h is C: its functions keep C linkage when included from C++ */
#endif
#include "volume.h"

/* A series folder or a single DICOM file. NULL + hg_error() naming the file on failure. */
hg_volume *hg_volume_read_dicom(const char *path);
/* 1 if path is a folder or a file with the DICOM preamble ("DICM" at byte 128), else 0. */
int hg_volume_is_dicom(const char *path);

#ifdef __cplusplus
}
#endif
#endif
