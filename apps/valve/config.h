/* The configuration of a training run: one table of fields drives JSON (read/write, saved
 * next to every checkpoint), command-line flags (--name value) and the help text. */
#ifndef VALVE_CONFIG_H
#define VALVE_CONFIG_H
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include "nn/trainer.h"

typedef struct valve_config {
    char model[16];          /* "unet" (B-spline space deformation) | "gcn" (node displacements) */
    char reg[16];            /* "bending" | "geo" | "arap" | "warap" */
    char template[16];       /* the template deformed (and plain ARAP's rest shape): "closed" | "open" */
    char bending_form[16];   /* "central" (Rueckert, mean) | "sobel" (the authors' Sobel norm) */
    char gcn_frame[16];      /* GCN node positions in and displacements out: "grid" ([-1, 1]) |
                              * "voxels" (the authors') */
    char geo_form[16];       /* geo terms: "union" (PyTorch3D's on the union surface, edge length
                              * target 0) | "authors" (edge correspondence over the hex edges,
                              * per-component means: model.c geo_authors) */
    double lambda;           /* weight of bending / arap / warap */
    double w_edge, w_laplacian, w_normal; /* "geo" baseline weights */
    double validity_weight;  /* weight of the validity energy (Garanzha et al. 2021; 0: off) */
    int image_size;          /* voxels per axis (64 in the paper) */
    int base_filters;        /* U-Net base width (16) */
    double dropout;          /* Dropout3d p (0.4) */
    int sigma;               /* B-spline control-point spacing, voxels */
    int squarings;           /* scaling-and-squaring steps */
    bool ds3_bias;           /* the U-Net's ds3 1x1 conv has a bias (as the authors' unet3d_mtm.py) */
    char last_init[16];      /* l4, ds2, ds3 init: "small" (all U(+-1e-3)) | "authors" (l4, ds2 0; ds3 torch default) */
    int points_wall, points_leaflet; /* points sampled per component for Chamfer */
    char gt_points[16];      /* training's ground-truth points: "resample" (drawn anew every step) |
                              * "fixed" (drawn once per case, moved with the augmentation: the
                              * authors' precomputed point clouds) */
    char best_by[16];        /* best.safetensors: lowest validation "chamfer" (the Chamfer term) |
                              * "loss" (the training loss, Chamfer + lambda x regularizer: the authors') */
    double softmax_base;     /* wARAP weights: softmax with this base (e = 2.718...) */
    bool alpha_grad;         /* wARAP weights carry gradient (as the authors' code) */
    double lr;
    int64_t lr_drop_step;    /* steps after this many use lr * lr_drop_factor (0 = constant lr) */
    double lr_drop_factor;   /* as PyTorch's MultiStepLR(milestones=[lr_drop_step], gamma) */
    int epochs;
    int64_t max_steps;       /* stop after this many steps (0 = epochs decide) */
    double aug_prob;         /* chance of a random B-spline augmentation per sample */
    double aug_mm;           /* its displacement scale, mm: coefficient std ("normal") or half-width ("uniform") */
    char aug_dist[16];       /* control-point coefficients: "normal" | "uniform" (the authors') */
    char aug_map[16];        /* the augmentation's map: "displacement" (x + u(x), u capped at
                              * Lipschitz 0.4 so its fixed-point inverse converges) |
                              * "diffeomorphic" (exp(v) by `squarings` steps, as the model's flow:
                              * one AirLab class for both in the authors' code; the ground truth
                              * moved by exp(-v)) */
    int aug_sigma;           /* its control-point spacing, voxels */
    int checkpoint_every;    /* steps between checkpoints (0 = end of each epoch) */
    uint64_t seed;
    int threads;             /* OpenMP threads (0 = all cores) */
    int global_batch;        /* samples per step, gradients averaged (0 = one per process) */
} valve_config;

void valve_config_defaults(valve_config *c);
/* The authors' released configurations (REFERENCE.md section 8; docs/experiment.md, the
 * departures table): unet-bending, unet-arap, unet-warap, gcn-geo, gcn-arap, gcn-warap.
 * Sets *c to the defaults with the preset's settings. -1 (hg_error) on an unknown name. */
int valve_config_preset(valve_config *c, const char *name);
extern const char *const valve_config_preset_names; /* "unet-bending, unet-arap, ..." */
/* Parse `--name value` pairs from argv[*i]; returns 1 if argv[*i] was a config flag (and
 * advances *i past its value), 0 if not a config flag, -1 on a bad value (hg_error set). */
int valve_config_flag(valve_config *c, int argc, char **argv, int *i);
int valve_config_check(const valve_config *c);          /* impossible combinations */
/* The learning-rate settings as the trainer's schedule (nn/trainer.h). */
hg_lr_schedule valve_config_schedule(const valve_config *c);
/* The learning rate of step `step` (0-based): lr, times lr_drop_factor from lr_drop_step on. */
double valve_config_lr(const valve_config *c, int64_t step);
/* Whether a and b give the same learning rate to each of steps 0 .. steps-1: a resumed run
 * may change its schedule only for the steps it has not taken. */
bool valve_config_same_lr(const valve_config *a, const valve_config *b, int64_t steps);
char *valve_config_to_json(const valve_config *c);       /* malloc'd */
int valve_config_from_json(valve_config *c, const char *json, const char *what);
int valve_config_load(valve_config *c, const char *path);
void valve_config_help(FILE *f);

#endif
