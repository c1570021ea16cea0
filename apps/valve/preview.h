/* A PNG preview of a prediction, like the paper's Fig. 3: three orthogonal CT slices through
 * the image centre (axial k, coronal j, sagittal i), each with the cross-section of the mesh
 * drawn over it in one colour per component (wall yellow, leaflets red, green, blue). Each
 * panel is named, with its axes and slice above it and a 10 mm scale bar (from the image's
 * voxel size) in its corner; a legend of the component colours runs below. */
#ifndef VALVE_PREVIEW_H
#define VALVE_PREVIEW_H
#include "mesh/mesh.h"
#include "mesh/image/volume.h"

/* scale: output pixels per voxel (e.g. 4). The mesh is in world mm (the image's affine).
 * Written atomically. 0 or -1 (hg_error). */
int valve_write_preview(const char *path, const hg_volume *image, const hg_mesh *m, int scale);

#endif
