/* Synthetic CT phantoms of the aortic valve with exact ground truth (docs/phantoms.md).
 *
 * A case is drawn from one seed: template anatomy around its defaults, an opening in [0,1],
 * a smooth random B-spline deformation phi(y) = y + u(y) and a small rigid jitter
 * x = c + R (y - c) + t about the template centre c. With p a point of template space:
 *   world -> template (backward, used to render):   p = phi(R^T (x - c - t) + c)
 *   template -> world (forward, used for the mesh): x = c + R (phi^-1(p) - c) + t
 * so the image is the template's tissue model seen through the backward map, and the ground
 * truth mesh is the template (same nodes, elements, sets) moved by the forward map: image and
 * mesh agree exactly, node correspondence is the template's, and the landmarks (commissures,
 * hinges) are node positions.
 *
 * The image: size^3 voxels of 1 mm centred on c, HU of lumen (contrast), wall, leaflets,
 * surrounding tissue (smoothly varying) and calcium spots, supersampled (partial volume),
 * blurred, noisy, then windowed to [0, 1] (mesh/image/preprocess.h, as the paper's preprocessing). */
#ifndef VALVE_PHANTOM_H
#define VALVE_PHANTOM_H
#include <stdint.h>
#include "mesh/image/deform.h"
#include "mesh/mesh.h"
#include "mesh/image/volume.h"
#include "template.h"

#define PHANTOM_MAX_CALC 8
#define PHANTOM_N_LANDMARKS 6

typedef struct phantom_config {
    int size;                 /* voxels per axis, 1 mm */
    int supersample;          /* sub-samples per voxel axis (partial volume) */
    double label_cell;        /* mm: template-space tissue grid resolution */
    double anatomy_spread;    /* relative std of the anatomy parameters (clamped at 2 std) */
    double deform_spacing;    /* mm between B-spline control points */
    double deform_amplitude;  /* mm, std of the control-point displacements */
    double deform_max_lipschitz; /* cap on |grad u| (keeps phi invertible) */
    double rigid_deg;         /* std of each rotation angle, degrees (clamped at 2 std) */
    double rigid_mm;          /* std of each translation component, mm (clamped at 2 std) */
    double hu_lumen, hu_lumen_spread;  /* contrast-filled blood */
    double hu_wall, hu_leaflet;
    double hu_tissue, hu_tissue_spread; /* surroundings: mean and smooth variation */
    double hu_calcium;
    int calc_max;             /* 0..calc_max calcium spots per case */
    double calc_radius_lo, calc_radius_hi; /* mm */
    double blur_mm;           /* Gaussian blur (scanner PSF) */
    double noise_hu;          /* additive Gaussian noise std after the blur */
    double window_lo, window_hi; /* HU window -> [0, 1] */
} phantom_config;

void phantom_default_config(phantom_config *c);

typedef struct phantom_case {
    uint64_t seed;
    phantom_config cfg;
    valve_template_params tp;     /* drawn anatomy */
    double opening;
    hg_bspline_field *field;      /* u in template space */
    double center[3];             /* c: template centre (rigid pivot, image centre) */
    double rot[3][3], shift[3];   /* R, t */
    double rot_deg[3];            /* the rotation's angles about x, y, z (R = Rz Ry Rx) */
    int n_calc;
    double calc[PHANTOM_MAX_CALC][4]; /* calcium spheres in template space: x, y, z, radius */
    double hu_lumen, hu_tissue;   /* this case's draws */
    hg_bspline_field *tissue_var; /* smooth HU variation of the surroundings (x component) */
    hg_mesh *template_mesh;       /* the template at `opening`, template space */
    hg_mesh *gt;                  /* ground truth: the template moved to the world */
    hg_volume *image;             /* [0, 1] */
    double landmarks[PHANTOM_N_LANDMARKS][3]; /* world mm: commissure1..3, hinge1..3 */
    int64_t landmark_nodes[PHANTOM_N_LANDMARKS];
} phantom_case;

extern const char *const phantom_landmark_names[PHANTOM_N_LANDMARKS];
extern const char *const phantom_components[4]; /* "wall", "leaflet1".."leaflet3" */

/* Draw and render case `seed`. 0, or -1 (hg_error) with *out cleared. */
int phantom_generate(const phantom_config *cfg, uint64_t seed, phantom_case *out);
void phantom_case_free(phantom_case *pc);

/* The maps of the case (see the top of this file). */
void phantom_world_to_template(const phantom_case *pc, const double x[3], double p[3]);
int phantom_template_to_world(const phantom_case *pc, const double p[3], double x[3]);

/* Write the case into directory `dir` (created; written as dir.tmp, then renamed, so a
 * failed write leaves no partial case): image.nii.gz, gt_mesh.inp (full volumetric ground
 * truth), gt_<component>.vtk (base surfaces as POLYDATA quads), landmarks.json, case.json.
 * 0 or -1 (hg_error). */
int phantom_save(const phantom_case *pc, const char *dir);
/* The files phantom_save writes, relative to the case directory. */
extern const char *const phantom_files[];
extern const int phantom_n_files;

/* case.json text (malloc'd): seed, opening, anatomy, deformation, rigid map, calcium, HU. */
char *phantom_case_json(const phantom_case *pc);

/* The per-case seed of case `index` of a data set with master seed `seed`. */
uint64_t phantom_case_seed(uint64_t seed, int64_t index);

#endif
