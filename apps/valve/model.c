/* The valve models and losses (model.h), composed from the public ops of nn/ and losses/. */
#include "apps/valve/model.h"
#include "apps/valve/fe_ready.h"
#include "apps/valve/template.h"
#include "mesh/image/preprocess.h"
#include "mesh/topology.h"
#include <math.h>
#include <stdlib.h>
#include <string.h>

static hg_tensor *nodes_tensor(hg_arena *a, const double *xyz, int64_t n, const double M[4][4]) {
    hg_tensor *t = hg_tensor_new(a, HG_F32, HG_SHAPE(n, 3));
    if (!t) return NULL;
    float *d = t->data;
    for (int64_t i = 0; i < n; i++) {
        double q[3];
        hg_affine4_apply(M, xyz + 3 * i, q);
        for (int k = 0; k < 3; k++) d[3 * i + k] = (float)q[k];
    }
    return t;
}

static double *nodes_in_frame(const hg_mesh *m, const double M[4][4]) {
    double *x = malloc(sizeof(double) * 3 * (size_t)(m->n_nodes ? m->n_nodes : 1));
    if (!x) { hg_fail("template: out of memory"); return NULL; }
    for (int64_t i = 0; i < m->n_nodes; i++) hg_affine4_apply(M, m->nodes + 3 * i, x + 3 * i);
    return x;
}

static bool same_topology(const hg_mesh *a, const hg_mesh *b) {
    return a->type == b->type && a->n_nodes == b->n_nodes && a->n_elems == b->n_elems &&
           !memcmp(a->elems, b->elems, sizeof(int64_t) * 8 * (size_t)a->n_elems);
}

void valve_templates_free(valve_templates *t) {
    hg_mesh_free(t->closed);
    hg_mesh_free(t->open);
    free(t->surf_nodes);
    for (int k = 0; k < VALVE_N_COMP; k++) free(t->surf_faces[k]);
    free(t->surf_tris);
    free(t->hex_edges);
    hg_arena_free(t->mem);
    memset(t, 0, sizeof *t);
}

/* The base surfaces of the components as one compact quad mesh (outward faces). */
static int build_surface(valve_templates *t) {
    const hg_mesh *m = t->closed;
    int64_t *compact = malloc(sizeof(int64_t) * (size_t)m->n_nodes);
    t->surf_nodes = malloc(sizeof(int64_t) * (size_t)m->n_nodes);
    if (!compact || !t->surf_nodes) { free(compact); return hg_fail("template: out of memory"); }
    for (int64_t i = 0; i < m->n_nodes; i++) compact[i] = -1;
    int64_t total_faces = 0;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        char name[64];
        snprintf(name, sizeof name, "%s_base", valve_components[k]);
        const hg_mesh_surface *s = hg_mesh_find_surface(m, name);
        if (!s || s->n == 0) { free(compact); return hg_fail("template: no surface \"%s\" (the base surface of %s)", name, valve_components[k]); }
        t->surf_faces[k] = malloc(sizeof(int64_t) * 4 * (size_t)s->n);
        if (!t->surf_faces[k]) { free(compact); return hg_fail("template: out of memory"); }
        for (int64_t f = 0; f < s->n; f++) {
            int64_t nodes[4];
            if (hg_mesh_face_nodes(m, s->elem[f], s->face[f], nodes) != 4) {
                free(compact);
                return hg_fail("template: surface %s: face %d of element %lld is not a quad", name, s->face[f], (long long)s->elem[f]);
            }
            for (int q = 0; q < 4; q++) {
                if (compact[nodes[q]] < 0) {
                    compact[nodes[q]] = t->n_surf_nodes;
                    t->surf_nodes[t->n_surf_nodes++] = nodes[q];
                }
                t->surf_faces[k][4 * f + q] = compact[nodes[q]];
            }
        }
        t->n_surf_faces[k] = s->n;
        total_faces += s->n;
        t->surf_node_start[k + 1] = t->n_surf_nodes;
    }
    /* apart: every face of component k uses only nodes numbered within its own range */
    bool apart = true;
    for (int k = 0; k < VALVE_N_COMP && apart; k++)
        for (int64_t q = 0; q < 4 * t->n_surf_faces[k] && apart; q++)
            apart = t->surf_faces[k][q] >= t->surf_node_start[k] && t->surf_faces[k][q] < t->surf_node_start[k + 1];
    if (!apart)
        for (int k = 0; k <= VALVE_N_COMP; k++) t->surf_node_start[k] = -1;
    free(compact);
    t->surf_tris = malloc(sizeof(int64_t) * 6 * (size_t)total_faces);
    if (!t->surf_tris) return hg_fail("template: out of memory");
    for (int k = 0; k < VALVE_N_COMP; k++)
        for (int64_t f = 0; f < t->n_surf_faces[k]; f++) {
            const int64_t *q = t->surf_faces[k] + 4 * f;
            int64_t *tri = t->surf_tris + 3 * t->n_surf_tris;
            tri[0] = q[0]; tri[1] = q[1]; tri[2] = q[2];
            tri[3] = q[0]; tri[4] = q[2]; tri[5] = q[3];
            t->n_surf_tris += 2;
        }
    return 0;
}

/* Fixed points on a template's base surface (its own node positions), for the wARAP weights. */
static hg_tensor *template_points(valve_templates *t, const double *x_vox, int n_points) {
    hg_ctx *c = hg_ctx_in(t->mem);
    hg_tensor *verts = c ? hg_tensor_new(t->mem, HG_F32, HG_SHAPE(t->n_surf_nodes, 3)) : NULL;
    if (!verts) { hg_ctx_free(c); return NULL; }
    for (int64_t i = 0; i < t->n_surf_nodes; i++)
        for (int d = 0; d < 3; d++) hg_tensor_set(verts, 3 * i + d, x_vox[3 * t->surf_nodes[i] + d]);
    hg_rng r;
    hg_rng_seed(&r, 0x7e3a1a7e);
    hg_tensor *pts = hg_sample_surface(c, verts, t->surf_tris, t->n_surf_tris, 3, n_points, &r, NULL);
    hg_ctx_free(c);
    return pts;
}

int valve_templates_init(valve_templates *t, hg_mesh *closed, hg_mesh *open, int size,
                            const double voxel_to_world[4][4], int n_template_points) {
    memset(t, 0, sizeof *t);
    t->closed = closed;
    t->open = open;
    t->size = size;
    int rc = -1;
    double *xc = NULL, *xo = NULL;
    int64_t *tets = NULL;
    if (!closed || !open) { hg_fail("template: missing"); goto done; }
    if (closed->type != HG_MESH_HEX8) { hg_fail("template: the closed template is %s, not hexahedral", hg_mesh_elem_type_name(closed->type)); goto done; }
    if (!same_topology(closed, open)) { hg_fail("template: the open and closed templates differ in topology (nodes, elements or connectivity)"); goto done; }
    memcpy(t->voxel_to_world, voxel_to_world, sizeof t->voxel_to_world);
    if (hg_affine4_invert(voxel_to_world, t->world_to_voxel)) { hg_fail("template: singular image affine"); goto done; }
    t->mem = hg_arena_new("template", (size_t)2 << 30);
    if (!t->mem) goto done;
    t->n_nodes = closed->n_nodes;
    xc = nodes_in_frame(closed, t->world_to_voxel);
    xo = nodes_in_frame(open, t->world_to_voxel);
    if (!xc || !xo) goto done;
    t->x0_vox = nodes_tensor(t->mem, closed->nodes, closed->n_nodes, t->world_to_voxel);
    t->x0_vox_open = nodes_tensor(t->mem, open->nodes, open->n_nodes, t->world_to_voxel);
    t->x0_norm = hg_tensor_new(t->mem, HG_F32, HG_SHAPE(1, closed->n_nodes, 3));
    t->x0_norm_open = hg_tensor_new(t->mem, HG_F32, HG_SHAPE(1, open->n_nodes, 3));
    if (!t->x0_vox || !t->x0_norm || !t->x0_vox_open || !t->x0_norm_open) goto done;
    double half = (size - 1) / 2.0;
    for (int64_t i = 0; i < 3 * closed->n_nodes; i++) {
        ((float *)t->x0_norm->data)[i] = (float)(xc[i] / half - 1.0);
        ((float *)t->x0_norm_open->data)[i] = (float)(xo[i] / half - 1.0);
    }
    if (build_surface(t)) goto done;
    int64_t n_tets;
    tets = hg_mesh_hex_to_tets(closed, &n_tets);
    if (!tets) goto done;
    t->rest_closed = hg_tet_rest_new(t->mem, xc, closed->n_nodes, tets, n_tets);
    t->rest_open = hg_tet_rest_new(t->mem, xo, open->n_nodes, tets, n_tets);
    if (!t->rest_closed || !t->rest_open) goto done;
    t->hex_edges = hg_mesh_edges(closed, &t->n_hex_edges);
    if (!t->hex_edges) goto done;
    t->graph = hg_graph_from_edges(t->mem, closed->n_nodes, t->hex_edges, t->n_hex_edges);
    if (!t->graph) goto done;
    t->tpl_pts_closed = template_points(t, xc, n_template_points);
    t->tpl_pts_open = template_points(t, xo, n_template_points);
    if (!t->tpl_pts_closed || !t->tpl_pts_open) goto done;
    for (int k = 0; k < VALVE_N_LANDMARKS; k++) {
        const hg_mesh_set *s = hg_mesh_find_nset(closed, valve_landmarks[k]);
        if (!s || s->n != 1) { hg_fail("template: node set %s must hold one node", valve_landmarks[k]); goto done; }
        t->landmark_nodes[k] = s->ids[0];
    }
    rc = 0;
done:
    free(xc);
    free(xo);
    free(tets);
    if (rc) {
        t->closed = t->open = NULL; /* the caller still owns them on failure */
        valve_templates_free(t);
    }
    return rc;
}

int valve_templates_builtin(valve_templates *t, int size, const double voxel_to_world[4][4],
                               int n_template_points) {
    valve_template_params p;
    valve_template_defaults(&p);
    hg_mesh *closed = valve_template_build(&p, 0.0), *open = valve_template_build(&p, 1.0);
    if (!closed || !open || valve_templates_init(t, closed, open, size, voxel_to_world, n_template_points)) {
        hg_mesh_free(closed);
        hg_mesh_free(open);
        return -1;
    }
    return 0;
}

/* ---- the model ------------------------------------------------------------------------ */

int valve_model_init(valve_model *m, const valve_config *cfg, const valve_templates *tpl, hg_rng *init_rng) {
    memset(m, 0, sizeof *m);
    m->cfg = *cfg;
    m->tpl = tpl;
    m->gcn_head = !strcmp(cfg->model, "gcn");
    if (valve_config_check(cfg)) return -1;
    if (tpl->size != cfg->image_size)
        return hg_fail("model: the template was prepared for %d^3 images, the model takes %d^3", tpl->size, cfg->image_size);
    m->params = hg_params_new(HG_F32, (int64_t)64 << 20);
    m->consts = hg_arena_new("model constants", (size_t)1 << 30);
    if (!m->params || !m->consts) { valve_model_free(m); return -1; }
    hg_unet_config ucfg = HG_UNET_PAPER;
    ucfg.base = cfg->base_filters;
    ucfg.dropout = cfg->dropout;
    ucfg.ds3_bias = cfg->ds3_bias;
    ucfg.zero_last = !strcmp(cfg->last_init, "authors");
    if (hg_unet_init(&m->unet, m->params, "unet.", ucfg, init_rng)) { valve_model_free(m); return -1; }
    if (m->gcn_head) {
        if (hg_gcn_init(&m->gcn, m->params, "gcn.", HG_GCN_PAPER(cfg->base_filters), init_rng)) { valve_model_free(m); return -1; }
    } else {
        int64_t size[3] = {cfg->image_size, cfg->image_size, cfg->image_size};
        int sigma[3] = {cfg->sigma, cfg->sigma, cfg->sigma};
        if (hg_bspline_init(&m->bspline, m->consts, HG_F32, size, sigma, 3)) { valve_model_free(m); return -1; }
    }
    if (cfg->validity_weight > 0 && !(m->validity_rest = valve_validity_rest(m->consts, tpl))) { valve_model_free(m); return -1; }
    return 0;
}

static bool deforms_open(const valve_model *m) { return !strcmp(m->cfg.template, "open"); }
hg_tensor *valve_model_x0_vox(const valve_model *m) { return deforms_open(m) ? m->tpl->x0_vox_open : m->tpl->x0_vox; }
hg_tensor *valve_model_x0_norm(const valve_model *m) { return deforms_open(m) ? m->tpl->x0_norm_open : m->tpl->x0_norm; }

void valve_model_free(valve_model *m) {
    hg_params_free(m->params);
    hg_arena_free(m->consts);
    memset(m, 0, sizeof *m);
}

int valve_model_forward(hg_ctx *c, const valve_model *m, hg_tensor *image, hg_rng *rng, valve_forward *out) {
    memset(out, 0, sizeof *out);
    const valve_templates *t = m->tpl;
    hg_unet_out u;
    int rc = c->grad_enabled ? hg_unet_forward(c, &m->unet, image, rng, &u)
                             : hg_unet_infer(c, &m->unet, image, m->gcn_head, &u);
    if (rc) return -1;
    double half = (m->cfg.image_size - 1) / 2.0; /* grid units -> voxels */
    hg_tensor *disp;
    if (m->gcn_head) {
        hg_tensor *pos = hg_reshape(c, valve_model_x0_norm(m), HG_SHAPE(t->n_nodes, 3));
        if (!strcmp(m->cfg.gcn_frame, "voxels")) {
            /* the authors' (gcn_displace_regression.py): the node positions enter in voxels
             * ([0, S-1]; features still sampled at them) and the output is in voxels */
            hg_tensor *x = hg_gcn_node_inputs(c, &m->gcn.cfg, pos, 3, u.feat);
            x = x ? hg_concat(c, 2, (hg_tensor *[]){valve_model_x0_vox(m), hg_slice(c, x, 1, 3, x->shape[1])}, 1) : NULL;
            out->X = hg_add(c, valve_model_x0_vox(m), hg_gcn_forward(c, &m->gcn, t->graph, x));
            return out->X ? 0 : -1;
        }
        disp = hg_gcn_displacement(c, &m->gcn, t->graph, pos, &u);
    } else {
        hg_tensor *cp = hg_bspline_control_points(c, &m->bspline, u.field);
        hg_tensor *flow = hg_bspline_dense(c, &m->bspline, cp);
        hg_tensor *d = hg_scaling_squaring(c, flow, m->cfg.squarings, m->bspline.image_grid);
        disp = hg_reshape(c, hg_sample_points3d(c, d, valve_model_x0_norm(m), true, HG_PAD_ZEROS), HG_SHAPE(t->n_nodes, 3));
        out->field = hg_scale(c, d, half);
        if (!out->field) return -1;
    }
    out->X = hg_add(c, valve_model_x0_vox(m), hg_scale(c, disp, half));
    return out->X ? 0 : -1;
}

/* The authors' geo terms (eval_helper.py ChamferGeoGtPcl with edge_loss_which
 * "correspondence"): their four component meshes form one PyTorch3D batch (N = 4), so
 *   edge    get_mesh_correspondence_edge_loss over all hex edges (pyvista's edges of the
 *           volume mesh), against the deformed template's lengths, / N;
 *   lapl.   mesh_laplacian_smoothing_DP: per mesh, the mean over its connected vertices of
 *           the uniform Laplacian's norm; mean over the N meshes;
 *   normal  mesh_normal_consistency: per mesh the mean over face pairs; mean over meshes. */
static hg_tensor *geo_authors(hg_ctx *c, const valve_model *m, hg_tensor *X, hg_tensor *Xs) {
    const valve_templates *t = m->tpl;
    const valve_config *cfg = &m->cfg;
    if (t->surf_node_start[0] < 0) {
        hg_fail("geo_form authors: the template's components share surface nodes (they must be apart)");
        return NULL;
    }
    hg_tensor *e = hg_edge_correspondence(c, X, valve_model_x0_vox(m), t->hex_edges, t->n_hex_edges);
    hg_tensor *lap = NULL, *nc = NULL;
    int64_t tri0 = 0;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        int64_t n_tris = 2 * t->n_surf_faces[k], start = t->surf_node_start[k];
        int64_t *tris = malloc(sizeof(int64_t) * 3 * (size_t)n_tris);
        if (!tris) { hg_fail("geo: out of memory"); return NULL; }
        for (int64_t q = 0; q < 3 * n_tris; q++) tris[q] = t->surf_tris[3 * tri0 + q] - start;
        hg_tensor *Xk = hg_slice(c, Xs, 0, start, t->surf_node_start[k + 1]);
        hg_tensor *lk = hg_mesh_laplacian_smoothing(c, Xk, tris, n_tris);
        hg_tensor *nk = hg_mesh_normal_consistency(c, Xk, tris, n_tris);
        free(tris);
        lap = lap ? hg_add(c, lap, lk) : lk;
        nc = nc ? hg_add(c, nc, nk) : nk;
        tri0 += n_tris;
    }
    double n = VALVE_N_COMP;
    return hg_add(c, hg_add(c, hg_scale(c, e, cfg->w_edge / n), hg_scale(c, lap, cfg->w_laplacian / n)),
                  hg_scale(c, nc, cfg->w_normal / n));
}

hg_tensor *valve_loss(hg_ctx *c, const valve_model *m, const valve_forward *f, hg_tensor *const gt_pts[VALVE_N_COMP],
                      hg_rng *rng, valve_loss_terms *terms) {
    const valve_templates *t = m->tpl;
    const valve_config *cfg = &m->cfg;
    valve_loss_terms tl = {0};
    /* Eq. 4 per component on its base surface; mean over components (as the authors' batched
     * point clouds with PyTorch3D's batch mean). */
    hg_tensor *Xs = hg_index_select(c, f->X, 0, t->surf_nodes, t->n_surf_nodes);
    hg_tensor *pts[VALVE_N_COMP], *acc = NULL;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        int n = k == 0 ? cfg->points_wall : cfg->points_leaflet;
        pts[k] = hg_sample_surface(c, Xs, t->surf_faces[k], t->n_surf_faces[k], 4, n, rng, NULL);
        hg_tensor *ck = hg_chamfer(c, pts[k], gt_pts[k], NULL);
        if (!ck) return NULL;
        tl.acc_comp[k] = hg_tensor_item(ck);
        acc = acc ? hg_add(c, acc, ck) : ck;
    }
    acc = hg_scale(c, acc, 1.0 / VALVE_N_COMP);
    hg_tensor *reg = NULL;
    double half = (cfg->image_size - 1) / 2.0;
    if (!strcmp(cfg->reg, "bending") && !strcmp(cfg->bending_form, "sobel")) {
        reg = hg_bending_sobel(c, hg_scale(c, f->field, 1 / half)); /* on their grid-unit field */
    } else if (!strcmp(cfg->reg, "bending")) {
        reg = hg_bending_energy(c, f->field);
    } else if (!strcmp(cfg->reg, "geo") && !strcmp(cfg->geo_form, "authors")) {
        reg = geo_authors(c, m, f->X, Xs);
    } else if (!strcmp(cfg->reg, "geo")) {
        hg_tensor *e = hg_mesh_edge_loss(c, Xs, t->surf_tris, t->n_surf_tris, 0.0);
        hg_tensor *l = hg_mesh_laplacian_smoothing(c, Xs, t->surf_tris, t->n_surf_tris);
        hg_tensor *nc = hg_mesh_normal_consistency(c, Xs, t->surf_tris, t->n_surf_tris);
        reg = hg_add(c, hg_add(c, hg_scale(c, e, cfg->w_edge), hg_scale(c, l, cfg->w_laplacian)),
                     hg_scale(c, nc, cfg->w_normal));
    } else if (!strcmp(cfg->reg, "arap")) {
        reg = hg_arap(c, f->X, deforms_open(m) ? t->rest_open : t->rest_closed);
    } else { /* warap, Eq. 8: weights from the distances to both templates' surfaces */
        hg_tensor *all = hg_concat(c, VALVE_N_COMP, pts, 0);
        double ln_base = log(cfg->softmax_base); /* softmax in base b = softmax of x ln b */
        hg_tensor *acc_closed = hg_scale(c, hg_chamfer(c, all, t->tpl_pts_closed, NULL), ln_base);
        hg_tensor *acc_open = hg_scale(c, hg_chamfer(c, all, t->tpl_pts_open, NULL), ln_base);
        hg_tensor *a_closed = hg_arap(c, f->X, t->rest_closed), *a_open = hg_arap(c, f->X, t->rest_open);
        reg = hg_warap(c, a_closed, a_open, acc_closed, acc_open, cfg->alpha_grad);
        if (reg) {
            double dc = hg_tensor_item(acc_closed), dopen = hg_tensor_item(acc_open), mx = fmax(dc, dopen);
            tl.alpha_closed = 1 - exp(dc - mx) / (exp(dc - mx) + exp(dopen - mx));
        }
    }
    hg_tensor *total = hg_add(c, acc, hg_scale(c, reg, cfg->lambda));
    if (total && cfg->validity_weight > 0) {
        hg_tensor *v = hg_validity(c, f->X, m->validity_rest, NULL);
        total = hg_add(c, total, hg_scale(c, v, cfg->validity_weight));
        if (total) tl.validity = hg_tensor_item(v);
    }
    if (!total) return NULL;
    tl.acc = hg_tensor_item(acc);
    tl.reg = hg_tensor_item(reg);
    tl.total = hg_tensor_item(total);
    if (terms) *terms = tl;
    return total;
}

hg_tensor *valve_image_tensor(hg_ctx *c, const hg_volume *v) {
    return hg_tensor_wrap(c->step, HG_F32, HG_SHAPE(1, 1, v->nz, v->ny, v->nx), v->data);
}

int valve_gt_points(hg_ctx *c, const valve_case *cs, const valve_config *cfg, hg_rng *rng,
                    const double world_to_voxel[4][4], hg_tensor *out[VALVE_N_COMP]) {
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const hg_mesh *g = cs->gt[k];
        int64_t n = k == 0 ? cfg->points_wall : cfg->points_leaflet;
        hg_tensor *verts = nodes_tensor(c->step, g->nodes, g->n_nodes, world_to_voxel);
        if (!verts) return -1;
        if (g->type == HG_MESH_QUAD4 || g->type == HG_MESH_TRI3) {
            out[k] = hg_sample_surface(c, verts, g->elems, g->n_elems, hg_mesh_nodes_per_elem(g->type), n, rng, NULL);
        } else { /* a point cloud: n points drawn with replacement */
            out[k] = hg_tensor_new(c->step, HG_F32, HG_SHAPE(n, 3));
            if (out[k])
                for (int64_t i = 0; i < n; i++) {
                    int64_t j = (int64_t)hg_rng_below(rng, (uint64_t)g->n_nodes);
                    memcpy((float *)out[k]->data + 3 * i, (float *)verts->data + 3 * j, 3 * sizeof(float));
                }
        }
        if (!out[k]) return hg_fail("%s: ground truth %s: %s", cs->name, valve_components[k], hg_error());
    }
    return 0;
}

int valve_gt_points_fixed(hg_ctx *c, const valve_case *cs, const valve_config *cfg, int64_t index,
                          const valve_templates *tpl, double *pts) {
    hg_rng r;
    hg_rng_seed(&r, hg_train_seed(cfg->seed, VALVE_STREAM_GT_POINTS, (uint64_t)index));
    hg_tensor *g[VALVE_N_COMP];
    if (valve_gt_points(c, cs, cfg, &r, tpl->world_to_voxel, g)) return -1;
    for (int k = 0; k < VALVE_N_COMP; k++) {
        const float *q = g[k]->data;
        for (int64_t p = 0; p < g[k]->shape[0]; p++, pts += 3) {
            const double x[3] = {q[3 * p], q[3 * p + 1], q[3 * p + 2]};
            hg_affine4_apply(tpl->voxel_to_world, x, pts);
        }
    }
    return 0;
}

int valve_points_tensors(hg_ctx *c, const valve_config *cfg, const double *pts, const double world_to_voxel[4][4],
                         hg_tensor *out[VALVE_N_COMP]) {
    for (int k = 0; k < VALVE_N_COMP; k++) {
        int64_t n = k == 0 ? cfg->points_wall : cfg->points_leaflet;
        if (!(out[k] = nodes_tensor(c->step, pts, n, world_to_voxel))) return hg_fail("out of memory");
        pts += 3 * n;
    }
    return 0;
}
