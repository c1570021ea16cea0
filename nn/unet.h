/* The paper's 3D U-Net (REFERENCE.md section 1; the torch module is class UNet of
 * /work/shared/peers/torch_step.py, which this mirrors op for op).
 *
 * Input (N,1,D,H,W), each of D, H, W a multiple of 16; output the 3-channel field
 * (N,3,D,H,W). With base width B (16 in the paper):
 *   L1 (S)    c1_1 1->B; r; c1_2(lrelu); dropout; lc1 = [lrelu, conv]; + r;
 *             ctx1 = lrelu(out); out = lrelu(inorm(out))
 *   L2..L4    c_k stride 2 (C->2C); r; n_k = [inorm, lrelu, conv]; dropout; n_k again (same
 *             weights); + r; ctx_k = out = lrelu(inorm(out))        (S/2, S/4, S/8)
 *   L5 (S/16) c5 stride 2 8B->16B; r; n5; dropout; n5; + r
 *             l0u = [inorm, lrelu, up x2, conv 16B->8B, inorm, lrelu]; l0 1x1; inorm; lrelu
 *   decoder   cat(out, ctx4) -> l1c = [conv, inorm, lrelu] 16B -> l1 1x1 -> l1u (-> 4B, S/4)
 *             cat(out, ctx3) -> l2c 8B = ds2 -> l2 1x1 -> l2u (-> 2B, S/2)
 *             cat(out, ctx2) -> l3c 4B = ds3 -> l3 1x1 -> l3u (-> B, S)
 *             cat(out, ctx1) -> l4c 2B -> l4 1x1 -> pred (3)
 *   field = pred + up2(up2(ds2 1x1 -> 3) + (ds3 1x1 -> 3))
 * Convs 3x3x3 pad 1 (1x1x1 where noted) without bias; InstanceNorm without affine, eps 1e-5;
 * LeakyReLU slope 0.01; Dropout3d p = 0.4 (whole channels, only when c->training).
 *
 * Parameters are the state_dict of the authors' `Net` (class Net of
 * dcvm/models/unet3d_mtm_only_displacements.py, danpak94/Deep-Cardiac-Volumetric-Mesh), same
 * names, shapes and order, so their Net.load_state_dict(strict=True) takes our weights
 * (tests/fixtures/nn_unet_authors.py checks it):
 *   conv3d_c1_1 conv3d_c1_2 lrelu_conv_c1.1 conv3d_c2 norm_lrelu_conv_c2.2 conv3d_c3
 *   norm_lrelu_conv_c3.2 conv3d_c4 norm_lrelu_conv_c4.2 conv3d_c5 norm_lrelu_conv_c5.2
 *   norm_lrelu_upscale_conv_norm_lrelu_l0.3 conv3d_l0 conv_norm_lrelu_l1.0 conv3d_l1
 *   norm_lrelu_upscale_conv_norm_lrelu_l1.3 conv_norm_lrelu_l2.0 conv3d_l2
 *   norm_lrelu_upscale_conv_norm_lrelu_l2.3 conv_norm_lrelu_l3.0 conv3d_l3
 *   norm_lrelu_upscale_conv_norm_lrelu_l3.3 conv_norm_lrelu_l4.0 conv3d_l4 ds2_1x1_conv3d
 *   ds3_1x1_conv3d (each ".weight"), then with cfg.ds3_bias "ds3_1x1_conv3d.bias" (their
 *   model/unet3d_mtm.py, which the released experiments name, has that bias)
 * (the digit is the conv's index inside its nn.Sequential), 7,124,560 elements at B = 16.
 * Until this naming, the names were short (c1_1, lc1.1, n2.2, l0u.3, l1c.0, ds3, ...):
 * hg_unet_legacy_name maps the new names to them so older checkpoints still load.
 * Init: l4, ds2, ds3 uniform(-1e-3, 1e-3) so the initial field is ~0 (cfg.zero_last: l4 and
 * ds2 zero and ds3 torch's default, as unet3d_mtm.py); the others PyTorch's default
 * kaiming_uniform(a = sqrt 5), i.e. U(+-1/sqrt(fan_in)).
 *
 * Decoder taps for the GCN head (features sampled at mesh nodes from the last three decoder
 * levels, REFERENCE.md): the conv-inorm-lrelu outputs of decoder levels 4, 3, 2:
 *   feat[0] = l4c output (N, 2B, S)      32 channels at 64^3 for B = 16
 *   feat[1] = ds3        (N, 4B, S/2)    64 channels at 32^3
 *   feat[2] = ds2        (N, 8B, S/4)   128 channels at 16^3
 * 2B + 4B + 8B = 224 channels, + 3 position coordinates = 227 GCN inputs. */
#ifndef HG_UNET_H
#define HG_UNET_H
#include "nn.h"
#include "../tensor/params.h"

typedef struct hg_unet_config {
    int base;        /* B: base number of filters (16) */
    double dropout;  /* Dropout3d probability (0.4) */
    double slope;    /* LeakyReLU negative slope (0.01) */
    double eps;      /* InstanceNorm eps (1e-5) */
    bool ds3_bias;   /* ds3 has a bias, "ds3_1x1_conv3d.bias" (3) (the authors' model/unet3d_mtm.py) */
    bool zero_last;  /* init l4 and ds2 to 0, ds3 (and its bias) as torch's default, as that file;
                      * false: all three U(+-1e-3) (and the bias), as dcvm/models/... */
} hg_unet_config;
#define HG_UNET_PAPER ((hg_unet_config){.base = 16, .dropout = 0.4, .slope = 0.01, .eps = 1e-5})

/* The convolutions, in state_dict order. */
typedef enum {
    HG_UNET_C1_1, HG_UNET_C1_2, HG_UNET_LC1, HG_UNET_C2, HG_UNET_N2, HG_UNET_C3, HG_UNET_N3,
    HG_UNET_C4, HG_UNET_N4, HG_UNET_C5, HG_UNET_N5, HG_UNET_L0U, HG_UNET_L0, HG_UNET_L1C,
    HG_UNET_L1, HG_UNET_L1U, HG_UNET_L2C, HG_UNET_L2, HG_UNET_L2U, HG_UNET_L3C, HG_UNET_L3,
    HG_UNET_L3U, HG_UNET_L4C, HG_UNET_L4, HG_UNET_DS2, HG_UNET_DS3, HG_UNET_N_WEIGHTS
} hg_unet_weight;

typedef struct hg_unet {
    hg_unet_config cfg;
    hg_tensor *w[HG_UNET_N_WEIGHTS]; /* views into the parameter store */
    hg_tensor *ds3_bias;          /* (3), or NULL without cfg.ds3_bias */
} hg_unet;

typedef struct hg_unet_out {
    hg_tensor *field; /* (N, 3, D, H, W) */
    hg_tensor *feat[3]; /* decoder taps, see above (NULL from hg_unet_infer unless asked for) */
    size_t peak_bytes; /* hg_unet_infer: most memory its tensors held at once (results,
                        * skips, block temporaries; conv scratch not included); 0 otherwise */
} hg_unet_out;

/* Its state_dict name without prefix ("norm_lrelu_conv_c2.2.weight"), and its shape for a config. */
const char *hg_unet_weight_name(hg_unet_weight i);
/* For "<prefix><name>" of one of the U-Net's tensors, "<prefix><older name>" in buf (the
 * names before they became the authors': "unet.conv3d_c1_1.weight" -> "unet.c1_1.weight");
 * NULL for any other name. For hg_checkpoint.legacy_name, so older checkpoints load. */
const char *hg_unet_legacy_name(const char *name, char *buf, size_t n);
void hg_unet_weight_shape(hg_unet_config cfg, hg_unet_weight i, int64_t shape[5]);
int64_t hg_unet_param_count(hg_unet_config cfg);
/* Channels of the three decoder taps (2B, 4B, 8B) summed: 224 at B = 16. */
int hg_unet_tap_channels(hg_unet_config cfg);

/* Add the weights to p under prefix (NULL or "" = the bare torch names) and initialise them
 * from rng as torch does (rng NULL: left zero, e.g. to be loaded from a checkpoint). */
int hg_unet_init(hg_unet *m, hg_params *p, const char *prefix, hg_unet_config cfg, hg_rng *rng);
/* Bind the weights of an existing store (e.g. after another process created them). */
int hg_unet_bind(hg_unet *m, hg_params *p, const char *prefix, hg_unet_config cfg);

/* Forward pass recorded on the tape. x (N,1,D,H,W) with the weights' dtype. Dropout draws
 * from rng when c->training (rng may be NULL otherwise). Fills out->field and out->feat.
 * Returns 0 or -1 with hg_error. */
int hg_unet_forward(hg_ctx *c, const hg_unet *m, hg_tensor *x, hg_rng *rng, hg_unet_out *out);
/* Inference: no graph, no dropout, and intermediates released as soon as a block of ops is
 * done (they live in two ping-pong regions of c->scratch; only the encoder's skips and the
 * results go to c->step), so it holds about a quarter of the recorded forward's memory
 * (127 MB vs 501 MB at 64^3, B = 16). Same ops in the same order as hg_unet_forward, so the
 * same numbers. The results live in c->step; with want_feat the three decoder taps are kept
 * too. Restores c's grad/training flags. */
int hg_unet_infer(hg_ctx *c, const hg_unet *m, hg_tensor *x, bool want_feat, hg_unet_out *out);

#endif
