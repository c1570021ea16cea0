/* The two deformation models of the paper on the valve template, and their losses.
 *
 * Coordinates: everything the network sees and the losses measure is in the voxel frame of
 * the image (i, j, k), 1 voxel = 1 mm for the paper's 1 mm images; the network's fields are
 * in grid_sample's normalized coordinates (x, y, z) = (i, j, k) scaled to [-1, 1]
 * (align_corners), converted by (S - 1) / 2.
 *   unet: U-Net -> control points -> cubic B-spline flow -> scaling and squaring -> the
 *         displacement sampled at the template's nodes (paper 2.1.1);
 *   gcn:  U-Net decoder features sampled at the nodes + positions -> graph convs -> a
 *         displacement per node (paper 2.1.2).
 * Both deform the template cfg.template names (closed by default; the authors deform the open
 * one), which is also plain ARAP's rest shape; weighted ARAP has both as rest shapes. */
#ifndef VALVE_MODEL_H
#define VALVE_MODEL_H
#include "apps/valve/config.h"
#include "apps/valve/dataset.h"
#include "losses/losses.h"
#include "nn/bspline.h"
#include "nn/gcn.h"
#include "nn/unet.h"
#include "tensor/params.h"

/* The template, prepared for training in the voxel frame of S^3 images. */
typedef struct valve_templates {
    hg_mesh *closed, *open;        /* as built / read (world mm); owned */
    int size;                      /* S */
    double world_to_voxel[4][4], voxel_to_world[4][4];
    int64_t n_nodes;
    hg_tensor *x0_vox, *x0_vox_open; /* (V, 3) closed / open template, voxel frame, float32 */
    hg_tensor *x0_norm, *x0_norm_open; /* (1, V, 3) the same in grid coordinates */
    /* the base surfaces of the four components as one compact quad mesh */
    int64_t n_surf_nodes;
    int64_t *surf_nodes;           /* (Ns) compact -> volume node */
    int64_t *surf_faces[VALVE_N_COMP]; /* (F_k, 4) compact node numbers, outward */
    int64_t n_surf_faces[VALVE_N_COMP];
    int64_t *surf_tris;            /* (2 sum F_k, 3) the union triangulated (geo baseline) */
    int64_t n_surf_tris;
    int64_t surf_node_start[VALVE_N_COMP + 1]; /* component k's compact nodes are
                                   * [start[k], start[k+1]) when the components share no node;
                                   * else all -1 (the geo_form "authors" needs them apart) */
    int64_t *hex_edges;            /* (E, 2) the hex mesh's unique edges */
    int64_t n_hex_edges;
    hg_tet_rest *rest_closed, *rest_open;  /* ARAP rest shapes (voxel frame) */
    hg_graph *graph;               /* the hex mesh's unique edges (GCN) */
    hg_tensor *tpl_pts_closed, *tpl_pts_open; /* fixed points on each template's base surface */
    int64_t landmark_nodes[VALVE_N_LANDMARKS];
    hg_arena *mem;                 /* all of the above that is not malloc'd */
} valve_templates;

/* Take ownership of the two templates (same topology; HEX8; surfaces "<comp>_base"; node
 * sets of the landmarks) and prepare them for images with this voxel-to-world affine. */
int valve_templates_init(valve_templates *t, hg_mesh *closed, hg_mesh *open, int size,
                            const double voxel_to_world[4][4], int n_template_points);
/* The built-in procedural template with its default parameters. */
int valve_templates_builtin(valve_templates *t, int size, const double voxel_to_world[4][4],
                               int n_template_points);
void valve_templates_free(valve_templates *t);

typedef struct valve_model {
    valve_config cfg;
    const valve_templates *tpl;
    hg_params *params;
    hg_unet unet;
    hg_gcn gcn;
    bool gcn_head;
    hg_bspline bspline;
    hg_tet_rest *validity_rest;    /* 14 tets per hex of the closed template (validity_weight > 0) */
    hg_arena *consts;
} valve_model;

/* The template the model deforms (cfg.template): x0 (V, 3) voxel frame and (1, V, 3) grid
 * coordinates, and plain ARAP's rest shape. */
hg_tensor *valve_model_x0_vox(const valve_model *m);
hg_tensor *valve_model_x0_norm(const valve_model *m);

/* Create the parameters (initialised from init_rng as PyTorch does; NULL: zeros, to be
 * loaded from a checkpoint). */
int valve_model_init(valve_model *m, const valve_config *cfg, const valve_templates *tpl, hg_rng *init_rng);
void valve_model_free(valve_model *m);

typedef struct valve_forward {
    hg_tensor *X;     /* (V, 3) predicted node positions, voxel frame */
    hg_tensor *field; /* unet: (1, 3, S, S, S) final displacement field, voxels; gcn: NULL */
} valve_forward;

/* image (1, 1, S, S, S) float32. Records a graph when c->grad_enabled (dropout when
 * c->training, drawing from rng); otherwise a lean inference pass. 0 or -1. */
int valve_model_forward(hg_ctx *c, const valve_model *m, hg_tensor *image, hg_rng *rng, valve_forward *out);

typedef struct valve_loss_terms {
    double total, acc, reg;
    double acc_comp[VALVE_N_COMP];
    double alpha_closed;        /* warap only */
    double validity;            /* the validity energy (cfg.validity_weight > 0), else 0 */
} valve_loss_terms;

/* The training loss of the configuration: mean over the four components of the Chamfer
 * distance (Eq. 4, squared, mm^2) between points sampled on the predicted base surface and
 * gt_pts[k] (P_k, 3) (voxel frame), plus lambda times the regularizer (bending, geo, arap,
 * warap), plus validity_weight times the validity energy (hg_validity, eps 0.1, theta 0.5,
 * relative to the closed template). Fills terms (may be NULL). */
hg_tensor *valve_loss(hg_ctx *c, const valve_model *m, const valve_forward *f, hg_tensor *const gt_pts[VALVE_N_COMP],
                      hg_rng *rng, valve_loss_terms *terms);

/* (1, 1, S, S, S) float32 view of a volume (no copy). */
hg_tensor *valve_image_tensor(hg_ctx *c, const hg_volume *v);
/* Points on the ground truth surfaces of a case, in the voxel frame (constants in c->step):
 * surfaces are sampled area-weighted (n_k points), point clouds subsampled with replacement. */
int valve_gt_points(hg_ctx *c, const valve_case *cs, const valve_config *cfg, hg_rng *rng,
                    const double world_to_voxel[4][4], hg_tensor *out[VALVE_N_COMP]);

/* gt_points "fixed" (the authors load each case's point cloud once): training case `index`'s
 * points, drawn as valve_gt_points does from the stream (cfg->seed, VALVE_STREAM_GT_POINTS,
 * index) on cs's surfaces, so the same points every time; world mm into pts ((points_wall +
 * 3 points_leaflet) x 3: wall, then leaflets 1-3), for the augmentation to move with the
 * surfaces (valve_augment). 0 or -1. */
enum { VALVE_STREAM_GT_POINTS = 16 }; /* the trainer's streams are 1-4 (nn/trainer.h) */
int valve_gt_points_fixed(hg_ctx *c, const valve_case *cs, const valve_config *cfg, int64_t index,
                          const valve_templates *tpl, double *pts);
/* Such points (world mm) as the loss's ground truth, in the voxel frame (constants in c->step). */
int valve_points_tensors(hg_ctx *c, const valve_config *cfg, const double *pts, const double world_to_voxel[4][4],
                         hg_tensor *out[VALVE_N_COMP]);

#endif
