/* The GCN head of the paper's node-specific-displacement variant (REFERENCE.md section 1,
 * paper section 2.1.2 / 3.2).
 *
 * Per mesh node i: x_i = [position (3), features trilinearly sampled at the node from the
 * U-Net's last three decoder levels (2B + 4B + 8B = 224 channels at B = 16)] = 227 inputs;
 * then PyTorch3D GraphConv layers 227 -> 128 -> 128 -> 128 with ReLU and a last one -> 3
 * without: out_i = W0 x_i + b0 + sum_{j in N(i)} (W1 x_j + b1). The output is the node's
 * displacement (3), in the units of the positions.
 *
 * Positions are in grid_sample coordinates ((x, y, z) indexing (W, H, D), [-1, 1] across the
 * volume), sampled with align_corners and padding as configured (default True / zeros, as the
 * field is sampled at template nodes in the U-Net variant).
 *
 * Parameter names, as a torch.nn.ModuleList of pytorch3d.ops.GraphConv called "gcn" (prefix
 * given to hg_gcn_init, e.g. "gcn."): <prefix><layer>.w0.weight (Fout, Fin), .w0.bias (Fout),
 * .w1.weight, .w1.bias. Init as GraphConv(init="normal"): weights normal(0, 0.01), biases 0.
 * 125,190 elements for 227 -> 128 -> 128 -> 128 -> 3. */
#ifndef HG_GCN_H
#define HG_GCN_H
#include "nn.h"
#include "unet.h"
#include "../tensor/params.h"

#define HG_GCN_MAX_LAYERS 8

typedef struct hg_gcn_config {
    int in_features;     /* 3 + decoder tap channels: 227 at B = 16 */
    int hidden;          /* 128 */
    int n_hidden;        /* graph convs with ReLU: 3 */
    int out_features;    /* 3 */
    bool align_corners;  /* how features are sampled at the nodes (true) */
    hg_padding padding;  /* HG_PAD_ZEROS */
} hg_gcn_config;
/* The paper's head on a U-Net of base width B. */
#define HG_GCN_PAPER(B) ((hg_gcn_config){.in_features = 3 + 14 * (B), .hidden = 128, .n_hidden = 3, \
                                         .out_features = 3, .align_corners = true, .padding = HG_PAD_ZEROS})

typedef struct hg_gcn {
    hg_gcn_config cfg;
    int n_layers;                                /* n_hidden + 1 */
    hg_tensor *w0[HG_GCN_MAX_LAYERS], *b0[HG_GCN_MAX_LAYERS];
    hg_tensor *w1[HG_GCN_MAX_LAYERS], *b1[HG_GCN_MAX_LAYERS];
} hg_gcn;

int hg_gcn_init(hg_gcn *g, hg_params *p, const char *prefix, hg_gcn_config cfg, hg_rng *rng);
int64_t hg_gcn_param_count(hg_gcn_config cfg);

/* x (V, in_features) -> (V, out_features) through the graph convs. */
hg_tensor *hg_gcn_forward(hg_ctx *c, const hg_gcn *g, const hg_graph *graph, hg_tensor *x);
/* Node inputs: pos (V,3) and volumes vols[k] (1,C_k,D_k,H_k,W_k) sampled at pos
 * -> (V, 3 + sum C_k) = [pos, vol_0(pos), vol_1(pos), ...]. */
hg_tensor *hg_gcn_node_inputs(hg_ctx *c, const hg_gcn_config *cfg, hg_tensor *pos, int n_vols, hg_tensor *const *vols);
/* The whole head on a U-Net pass (batch 1): displacement (V,3) at the nodes pos (V,3). */
hg_tensor *hg_gcn_displacement(hg_ctx *c, const hg_gcn *g, const hg_graph *graph, hg_tensor *pos,
                               const hg_unet_out *unet);

#endif
