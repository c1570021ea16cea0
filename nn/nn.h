/* Volumetric and graph layers (PyTorch semantics). Every op records itself on the tape and has
 * its backward beside its forward in the family file named in each section.
 * Layouts: volumes (N, C, D, H, W); conv weights (Cout, Cin/groups, kD, kH, kW);
 * transposed-conv weights (Cin, Cout/groups, kD, kH, kW); linear weights (Fout, Fin). */
#ifndef HG_NN_H
#define HG_NN_H
#include "../tensor/tensor.h"
#include "../tensor/rng.h"

/* ---- nn/conv.c --------------------------------------------------------------------- */
typedef struct hg_conv_args {
    int stride[3];          /* D, H, W */
    int pad[3];
    int output_pad[3];      /* transposed conv only */
    int groups;             /* 0 is taken as 1 */
} hg_conv_args;
#define HG_CONV_ARGS(s, p) ((hg_conv_args){{s, s, s}, {p, p, p}, {0, 0, 0}, 1})

/* x (N,Cin,D,H,W), w (Cout,Cin/g,kD,kH,kW), bias (Cout) or NULL -> (N,Cout,Do,Ho,Wo),
 * Do = (D + 2 pad - kD) / stride + 1. */
hg_tensor *hg_conv3d(hg_ctx *c, hg_tensor *x, hg_tensor *w, hg_tensor *bias, hg_conv_args a);
/* x (N,Cin,D,H,W), w (Cin,Cout/g,kD,kH,kW), bias (Cout) or NULL -> (N,Cout,Do,Ho,Wo),
 * Do = (D - 1) stride - 2 pad + kD + output_pad. */
hg_tensor *hg_conv_transpose3d(hg_ctx *c, hg_tensor *x, hg_tensor *w, hg_tensor *bias, hg_conv_args a);

/* ---- nn/norm.c ----------------------------------------------------------------------- */
/* Per (n, c) over D*H*W, biased variance; gamma/beta (C) or NULL for no affine. */
hg_tensor *hg_instance_norm3d(hg_ctx *c, hg_tensor *x, hg_tensor *gamma, hg_tensor *beta, double eps);
/* leaky_relu(instance_norm3d(x, NULL, NULL, eps), slope) in one op, equal bit for bit to the
 * two (the U-Net's pairs): one pass each way, and no normalized volume kept for the backward. */
hg_tensor *hg_instance_norm_lrelu3d(hg_ctx *c, hg_tensor *x, double eps, double slope);
/* Zeroes whole channels with probability p and scales the rest by 1/(1-p) when c->training;
 * identity (no copy, no node) otherwise. */
hg_tensor *hg_dropout3d(hg_ctx *c, hg_tensor *x, double p, hg_rng *rng);
/* Nearest-neighbour upsampling by an integer factor on D, H, W. */
hg_tensor *hg_upsample_nearest3d(hg_ctx *c, hg_tensor *x, int scale);

/* ---- nn/grid_sample.c ------------------------------------------------------------------ */
typedef enum { HG_PAD_ZEROS = 0, HG_PAD_BORDER = 1 } hg_padding;
/* Trilinear. input (N,C,D,H,W), grid (N,Do,Ho,Wo,3) with last dim (x,y,z) indexing (W,H,D),
 * coordinates in [-1,1] -> (N,C,Do,Ho,Wo). Gradients to input and grid. */
hg_tensor *hg_grid_sample3d(hg_ctx *c, hg_tensor *input, hg_tensor *grid, bool align_corners, hg_padding pad);
/* Sample a volume at a list of points: vol (N,C,D,H,W), pts (N,P,3) in grid coordinates ->
 * (N,P,C). Same maths as grid_sample with a (N,1,1,P,3) grid, laid out for per-point use. */
hg_tensor *hg_sample_points3d(hg_ctx *c, hg_tensor *vol, hg_tensor *pts, bool align_corners, hg_padding pad);
/* Tests: false forces the scalar forward where the AVX-512 one would run (the same bits). */
void hg_grid_sample_use_simd(bool on);
/* theta (N,3,4) -> grid (N,D,H,W,3) as torch.nn.functional.affine_grid; gradient to theta. */
hg_tensor *hg_affine_grid3d(hg_ctx *c, hg_tensor *theta, int64_t D, int64_t H, int64_t W, bool align_corners);
/* The identity grid (1,D,H,W,3), a constant. */
hg_tensor *hg_identity_grid3d(hg_ctx *c, hg_dtype dt, int64_t D, int64_t H, int64_t W, bool align_corners);

/* ---- nn/graph_conv.c ------------------------------------------------------------------- */
/* Undirected graph as CSR adjacency (both directions of every edge). */
typedef struct hg_graph {
    int64_t n_nodes, n_edges;  /* n_edges undirected edges */
    int64_t *row_ptr;          /* n_nodes + 1 */
    int64_t *col;              /* 2 n_edges neighbour indices */
} hg_graph;
/* From an (E,2) edge list; an edge given twice counts twice (as PyTorch3D). */
hg_graph *hg_graph_from_edges(hg_arena *a, int64_t n_nodes, const int64_t *edges, int64_t n_edges);
/* PyTorch3D GraphConv: out_i = W0 x_i + b0 + sum_{j in N(i)} (W1 x_j + b1).
 * x (V,Fin), w0/w1 (Fout,Fin), b0/b1 (Fout) or NULL -> (V,Fout). */
hg_tensor *hg_graph_conv(hg_ctx *c, const hg_graph *g, hg_tensor *x, hg_tensor *w0, hg_tensor *b0,
                         hg_tensor *w1, hg_tensor *b1);

/* ---- nn/init.c --------------------------------------------------------------------------- */
/* PyTorch's defaults: kaiming_uniform_(a=sqrt(5)) for conv/linear weights, i.e.
 * U(-1/sqrt(fan_in), 1/sqrt(fan_in)); fan_in = Cin/groups * prod(kernel) (or Fin). */
void hg_init_kaiming_uniform(hg_tensor *w, hg_rng *r, int64_t fan_in);
void hg_init_uniform(hg_tensor *w, hg_rng *r, double lo, double hi);
void hg_init_normal(hg_tensor *w, hg_rng *r, double mean, double std);

#endif
