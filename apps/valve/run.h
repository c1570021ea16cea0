/* A trained run loaded for prediction: configuration and voxel frame from the checkpoint's
 * metadata, the built-in template in that frame, the model's parameters. */
#ifndef VALVE_RUN_H
#define VALVE_RUN_H
#include "apps/valve/model.h"

typedef struct valve_run {
    valve_config cfg;
    valve_templates tpl;
    valve_model model;
    char path[4096];
} valve_run;

/* Load checkpoint `path` (written by valve train). Messages name the file. 0 or -1. */
int valve_run_load(valve_run *r, const char *path);
void valve_run_free(valve_run *r);
/* Predict the volumetric mesh for an image (its voxel grid must be cfg.image_size^3): the
 * template's topology and sets with the predicted node positions, in the image's world
 * frame (its affine). *seconds (may be NULL) gets the model's time. c: a context to use. */
hg_mesh *valve_run_predict(valve_run *r, hg_ctx *c, const hg_volume *image, const char *image_name, double *seconds);

/* 16 numbers, row-major, "%.17g" separated by spaces; parse: 0 or -1. */
void valve_format_affine(const double A[4][4], char *buf, size_t n);
int valve_parse_affine(const char *s, double A[4][4]);

#endif
