/* Volume rendering helpers: turn geometry into images.
 *
 * - Supersampled rasterisation of any point function (a density, a tissue model): each voxel is
 *   the mean of the function over ss^3 regularly spaced points inside it, which gives the
 *   partial-volume effect of a real scanner.
 * - Hex meshes: point location (which element contains a point, and where in it), label
 *   rasterisation of element sets, and supersampled fractional occupancy.
 * - Post-processing: separable Gaussian blur (sigma in mm, honouring the voxel spacing),
 *   additive Gaussian noise, trilinear sampling at world points.
 *
 * Voxel (i, j, k) covers index space [i-1/2, i+1/2] x [j-1/2, j+1/2] x [k-1/2, k+1/2], mapped
 * to world mm by v->affine (volume.h). Errors: -1 / NULL with hg_error(). */
#ifndef HG_MESH_RENDER_H
#define HG_MESH_RENDER_H
#include <stdint.h>
#include "../mesh.h"
#include "../../tensor/rng.h"
#include "volume.h"

/* A scalar function of a world point (mm). Must be thread-safe: renderers call it from
 * several OpenMP threads at once. */
typedef double (*hg_render_point_fn)(const double xyz[3], void *user);

/* v(i,j,k) = mean of f over the ss^3 sub-voxel centres of voxel (i,j,k); ss in [1, 16]. */
int hg_render_supersample(hg_volume *v, int ss, hg_render_point_fn f, void *user);

/* ---- hex point location ----------------------------------------------------------------- */
/* Local coordinates of p in the trilinear hex X (VTK order, X[a] = node a): solves
 * x(xi) = p by Newton from the centre. Returns 1 if converged with xi in [0,1]^3 (within
 * 1e-9), 0 if converged outside, -1 if it did not converge (degenerate or far outside). */
int hg_hex_local_coords(const double X[8][3], const double p[3], double xi[3]);
/* Trilinear shape functions of the hex at xi (VTK node order). */
void hg_hex_shape(const double xi[3], double N[8]);

typedef struct hg_hex_locator hg_hex_locator;
/* Index of the hexes of m (all, or those of elset) in a uniform bucket grid. */
hg_hex_locator *hg_hex_locator_new(const hg_mesh *m, const hg_mesh_set *elset);
void hg_hex_locator_free(hg_hex_locator *L);
/* The (lowest-numbered) element containing p, with its local coordinates in xi (may be
 * NULL); -1 when p lies in none. Thread-safe. */
int64_t hg_hex_locator_find(const hg_hex_locator *L, const double p[3], double xi[3]);

/* Set v to `value` at every voxel whose centre lies inside an element of elset (NULL: all
 * elements); other voxels are left as they are. Work is proportional to the elements' size. */
int hg_render_hex_labels(hg_volume *v, const hg_mesh *m, const hg_mesh_set *elset, float value);
/* v = fraction of each voxel inside the elements of elset (NULL: all), supersampled ss^3. */
int hg_render_hex_fraction(hg_volume *v, const hg_mesh *m, const hg_mesh_set *elset, int ss);

/* ---- image post-processing ----------------------------------------------------------- */
/* Separable Gaussian blur with standard deviation sigma_mm (converted to voxels per axis
 * from the affine's column lengths), kernel truncated at 4 sigma, edges replicated. */
int hg_volume_gaussian_blur(hg_volume *v, double sigma_mm);
/* The same with a standard deviation per axis in voxels (0: that axis untouched). */
int hg_volume_gaussian_blur_voxels(hg_volume *v, const double sigma_vox[3]);
/* v += sigma * N(0,1) per voxel, drawn in storage order (deterministic per generator). */
void hg_volume_add_noise(hg_volume *v, hg_rng *r, double sigma);
/* Trilinear value at voxel coordinates ijk (continuous); `outside` beyond the outer voxel
 * centres (no extrapolation). */
double hg_volume_sample_voxel(const hg_volume *v, const double ijk[3], double outside);
/* Trilinear value at a world point (through the inverse affine). */
double hg_volume_sample_world(const hg_volume *v, const double xyz[3], double outside);
/* Sum of all voxels times the voxel volume (|det| of the affine's 3x3 part): mm^3 for a
 * fraction image. */
double hg_volume_integral(const hg_volume *v);

#endif
