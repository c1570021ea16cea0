/* The GCN head (see gcn.h): node inputs sampled from the U-Net's decoder, graph convs. */
#include "gcn.h"
#include "module.h"
#include <string.h>

static int check_config(hg_gcn_config cfg) {
    if (cfg.in_features < 1 || cfg.hidden < 1 || cfg.out_features < 1)
        return hg_fail("gcn: feature sizes %d -> %d -> %d must be >= 1", cfg.in_features, cfg.hidden, cfg.out_features);
    if (cfg.n_hidden < 0 || cfg.n_hidden + 1 > HG_GCN_MAX_LAYERS)
        return hg_fail("gcn: %d hidden layers, at most %d supported", cfg.n_hidden, HG_GCN_MAX_LAYERS - 1);
    return 0;
}

/* Width of the input and output of layer l. */
static void layer_dims(hg_gcn_config cfg, int l, int64_t *fin, int64_t *fout) {
    *fin = l == 0 ? cfg.in_features : cfg.hidden;
    *fout = l == cfg.n_hidden ? cfg.out_features : cfg.hidden;
}

int64_t hg_gcn_param_count(hg_gcn_config cfg) {
    int64_t n = 0;
    for (int l = 0; l <= cfg.n_hidden; l++) {
        int64_t fin, fout;
        layer_dims(cfg, l, &fin, &fout);
        n += 2 * (fout * fin + fout);
    }
    return n;
}

int hg_gcn_init(hg_gcn *g, hg_params *p, const char *prefix, hg_gcn_config cfg, hg_rng *rng) {
    if (check_config(cfg)) return -1;
    memset(g, 0, sizeof *g);
    g->cfg = cfg;
    g->n_layers = cfg.n_hidden + 1;
    for (int l = 0; l < g->n_layers; l++) {
        int64_t fin, fout;
        layer_dims(cfg, l, &fin, &fout);
        char name[64];
        hg_tensor **slots[4] = {&g->w0[l], &g->b0[l], &g->w1[l], &g->b1[l]};
        static const char *const parts[4] = {"w0.weight", "w0.bias", "w1.weight", "w1.bias"};
        for (int k = 0; k < 4; k++) {
            snprintf(name, sizeof name, "%d.%s", l, parts[k]);
            hg_tensor *t = k % 2 ? hg_param_prefixed(p, prefix, name, HG_SHAPE(fout))
                              : hg_param_prefixed(p, prefix, name, HG_SHAPE(fout, fin));
            if (!t) return -1;
            *slots[k] = t;
            /* pytorch3d GraphConv(init="normal"): normal_(weight, 0, 0.01), constant_(bias, 0);
             * the store starts zeroed, so the biases need nothing. */
            if (rng && k % 2 == 0) hg_init_normal(t, rng, 0.0, 0.01);
        }
    }
    return 0;
}

hg_tensor *hg_gcn_forward(hg_ctx *c, const hg_gcn *g, const hg_graph *graph, hg_tensor *x) {
    if (!x || !graph) return NULL;
    char s[96];
    if (x->ndim != 2 || x->shape[0] != graph->n_nodes || x->shape[1] != g->cfg.in_features) {
        hg_fail("gcn: node inputs have shape %s, expected (%lld, %d) for this graph and head",
                hg_tensor_shape_str(x, s, sizeof s), (long long)graph->n_nodes, g->cfg.in_features);
        return NULL;
    }
    hg_tensor *h = x;
    for (int l = 0; l < g->n_layers; l++) {
        h = hg_graph_conv(c, graph, h, g->w0[l], g->b0[l], g->w1[l], g->b1[l]);
        if (l < g->n_layers - 1) h = hg_relu(c, h);
    }
    return h;
}

hg_tensor *hg_gcn_node_inputs(hg_ctx *c, const hg_gcn_config *cfg, hg_tensor *pos, int n_vols, hg_tensor *const *vols) {
    if (!pos) return NULL;
    char s[96];
    if (pos->ndim != 2 || pos->shape[1] != 3) {
        hg_fail("gcn: node positions have shape %s, expected (V, 3)", hg_tensor_shape_str(pos, s, sizeof s));
        return NULL;
    }
    if (n_vols < 0 || n_vols > HG_GCN_MAX_LAYERS) { hg_fail("gcn: %d feature volumes", n_vols); return NULL; }
    const int64_t V = pos->shape[0];
    hg_tensor *parts[HG_GCN_MAX_LAYERS + 1];
    parts[0] = pos;
    hg_tensor *pts = hg_reshape(c, pos, HG_SHAPE(1, V, 3)); /* (1,V,3): one batch of V points */
    for (int k = 0; k < n_vols; k++) {
        if (!vols[k]) return NULL;
        if (vols[k]->ndim != 5 || vols[k]->shape[0] != 1) {
            hg_fail("gcn: feature volume %d has shape %s, expected (1, C, D, H, W) (batch 1)", k,
                    hg_tensor_shape_str(vols[k], s, sizeof s));
            return NULL;
        }
        /* (1,C,D,H,W) at (1,V,3) -> (1,V,C) -> (V,C) */
        hg_tensor *f = hg_sample_points3d(c, vols[k], pts, cfg->align_corners, cfg->padding);
        parts[k + 1] = hg_reshape(c, f, HG_SHAPE(V, vols[k]->shape[1]));
    }
    return hg_concat(c, n_vols + 1, parts, 1);
}

hg_tensor *hg_gcn_displacement(hg_ctx *c, const hg_gcn *g, const hg_graph *graph, hg_tensor *pos,
                               const hg_unet_out *unet) {
    if (!unet) { hg_fail("gcn: no U-Net output given"); return NULL; }
    for (int k = 0; k < 3; k++)
        if (!unet->feat[k]) {
            hg_fail("gcn: U-Net decoder tap %d is missing (run hg_unet_infer with want_feat)", k);
            return NULL;
        }
    hg_tensor *x = hg_gcn_node_inputs(c, &g->cfg, pos, 3, unet->feat);
    return hg_gcn_forward(c, g, graph, x);
}
