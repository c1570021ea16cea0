/* The tiny valve configuration shared by the app's training tests (test_app_pipeline.c,
 * test_app_preset.c, test_app_fe_ready.c, test_app_mpi.c): 32^3 images, U-Net base 2, few
 * points and squarings, so that a step takes milliseconds yet runs every part of the real
 * pipeline (augmentation and dropout stay on); and the tiny phantom data set they train on.
 * Header-only; include after testutil.h. */
#ifndef HG_TEST_APP_TINY_H
#define HG_TEST_APP_TINY_H
#include <stdio.h>
#include "apps/valve/cli.h"
#include "apps/valve/config.h"

static inline void tiny_config(valve_config *c, const char *model, const char *reg) {
    valve_config_defaults(c);
    snprintf(c->model, sizeof c->model, "%s", model);
    snprintf(c->reg, sizeof c->reg, "%s", reg);
    c->image_size = 32;
    c->base_filters = 2;
    c->sigma = 4;
    c->squarings = 3;
    c->points_wall = 400;
    c->points_leaflet = 150;
    c->epochs = 100;
    c->seed = 5;
}

/* The tiny data set: n phantoms of 32^3 voxels (one sample per voxel, 0.5 mm tissue cells,
 * seed 11) split "train,val,test", written into dir by `valve phantoms` in-process; its
 * exit status. */
static inline int tiny_phantoms(const char *dir, const char *n, const char *split) {
    const char *ph[] = {"phantoms", "--out", dir, "--n", n, "--split", split, "--size", "32",
                        "--supersample", "1", "--label-cell", "0.5", "--seed", "11"};
    return cmd_phantoms(15, (char **)ph);
}

#endif
