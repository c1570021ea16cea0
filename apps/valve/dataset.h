/* A data set of cases: an image and its ground truth (base surfaces per component,
 * landmarks, optionally the full volumetric mesh), as `valve phantoms` writes it or as one
 * prepares real data:  DIR/manifest.json + DIR/<case>/{image.nii.gz, gt_<component>.vtk,
 * landmarks.json, gt_mesh.inp}. The ground-truth surfaces may be any surface or point file
 * hg_mesh_read() takes (.vtk, .vtu, .vtp, .inp). */
#ifndef VALVE_DATASET_H
#define VALVE_DATASET_H
#include <stdbool.h>
#include "mesh/mesh.h"
#include "mesh/image/volume.h"

#define VALVE_N_COMP 4
#define VALVE_N_LANDMARKS 6
extern const char *const valve_components[VALVE_N_COMP];     /* wall, leaflet1..3 */
extern const char *const valve_landmarks[VALVE_N_LANDMARKS]; /* commissure1..3, hinge1..3 */

typedef struct valve_case {
    char name[64];
    char dir[4096];
    hg_volume *image;                /* [0, 1], world mm through image->affine */
    double world_to_voxel[4][4];
    hg_mesh *gt[VALVE_N_COMP];       /* ground-truth base surfaces, world mm */
    bool has_landmarks;
    double landmarks[VALVE_N_LANDMARKS][3]; /* world mm */
} valve_case;

typedef struct valve_dataset {
    char root[4096];
    int n;
    valve_case *cases;
} valve_dataset;

/* Load the cases of one split ("train", "val", "test", or "all") of DIR. The images must all
 * be size^3 (size > 0; 0 = any). Messages name the file at fault. 0 or -1. */
int valve_dataset_load(valve_dataset *d, const char *dir, const char *split, int size);
/* One case from explicit files (predict/eval on real data): the ground truth is
 * gt_dir/gt_<component>.vtk (gt_dir NULL: none); landmarks may be NULL. A prepped scan (valve
 * prep's transform file beside the image, its voxel_to_scanner = the image's affine) has its
 * image, meshes and landmarks in scanner mm: the case is carried into the aligned frame (image
 * affine = voxel_to_aligned, meshes and landmarks by voxel_to_aligned * affine^-1), the
 * model's world, so that prepped scans train and evaluate like phantoms. */
int valve_case_load(valve_case *c, const char *name, const char *image, const char *gt_dir,
                    const char *landmarks);
void valve_case_free(valve_case *c);
void valve_dataset_free(valve_dataset *d);

/* Read landmarks.json ({"landmarks": {"commissure1": {"xyz": [x, y, z]}, ...}}). */
int valve_read_landmarks(const char *path, double lm[VALVE_N_LANDMARKS][3]);

#endif
