/* Differentiable geometry and the paper's losses.
 *
 *   svd3.c         batched 3x3 SVD (U, signed Sigma, V; rotations only) and polar decomposition
 *   arap.c         hex -> tets, rest shapes, deformation gradient (Eq. 6), ARAP (Eq. 7),
 *                  weighted ARAP (Eq. 8)
 *   knn.c          exact nearest neighbours (k-d tree built per call, OpenMP queries)
 *   chamfer.c      Chamfer distance (Eq. 4, PyTorch3D options), Hausdorff distance (metric)
 *   sample.c       area-weighted random points on triangle / quad surfaces
 *   regularizers.c bending energy of a dense field; PyTorch3D-style mesh edge, normal
 *                  consistency and uniform Laplacian losses
 *
 * All ops follow the engine's conventions (tensor/tensor.h): float32 or float64, errors
 * return NULL with hg_error() set, a NULL input returns NULL, each op has its own fused
 * backward (its line is in the losses block of tensor/ops.def). Index arrays (tets, faces)
 * are plain int64 arrays, 0-based, checked against the number of nodes. */
#ifndef HG_LOSSES_H
#define HG_LOSSES_H
#include <stdbool.h>
#include <stdint.h>
#include "../tensor/tensor.h"
#include "../tensor/rng.h"

/* ---- svd3.c: batched 3x3 SVD and polar decomposition --------------------------------- */
/* Relative guard of the SVD backward: 1/E is replaced by E/(E^2 + eps) with
 * eps = (HG_SVD3_GUARD * s_max^2)^2, so that exactly or nearly repeated singular values give
 * finite gradients; the same guard (eps = (HG_SVD3_GUARD * s_max)^2) is used on the
 * 1/(s_j + s_k) of the polar backward. Below the guard scale the gradient of U and V is
 * damped (it is not defined there); above it the result is the exact formula. */
#define HG_SVD3_GUARD_F64 1e-9
#define HG_SVD3_GUARD_F32 1e-5

/* F (..., 3, 3) -> U (..., 3, 3), S (..., 3), V (..., 3, 3) with F = U diag(S) V^T, U and V
 * rotations (det +1), |S0| >= |S1| >= |S2|, S0, S1 >= 0 and S2 carrying the sign of det F
 * (never a reflection in U V^T). Each output is differentiable; the backward is the general
 *   gF = U [ (skew(U^T gU) / E) diag(S) + diag(S) (skew(V^T gV) / E) + diag(gS) ] V^T,
 *   skew(X) = X - X^T, E_jk = S_k^2 - S_j^2 (guarded, see above).
 * Returns 0, or -1 (hg_error) on bad input: wrong shape, NaN or Inf entries. */
int hg_svd3(hg_ctx *c, hg_tensor *F, hg_tensor **U, hg_tensor **S, hg_tensor **V);

/* Polar decomposition F = R S_mat with R = U V^T (a rotation) and S_mat = V diag(S) V^T
 * (symmetric; indefinite when det F < 0). Returns R (..., 3, 3); if S_mat is not NULL the
 * stretch is returned there too. The backward is the SVD one specialised to R, where the
 * 1/(s_k^2 - s_j^2) terms cancel to 1/(s_j + s_k): exact at repeated singular values
 * (F = I), guarded only where s_j + s_k -> 0 (a reflection with |s2| = s1). */
hg_tensor *hg_polar3(hg_ctx *c, hg_tensor *F, hg_tensor **S_mat);

/* The raw kernels (one matrix, row-major): A = U diag(s) V^T as described above. */
void hg_svd3_f64(const double A[9], double U[9], double s[3], double V[9]);
void hg_svd3_f32(const float A[9], float U[9], float s[3], float V[9]);

/* ---- arap.c: deformation gradient and distortion energies ---------------------------- */
/* Split hexes (H, 8) in VTK order into 6 tets each around the diagonal 0-6:
 * (0,1,2,6) (0,2,3,6) (0,3,7,6) (0,7,4,6) (0,4,5,6) (0,5,1,6). tets: (6H, 4), tet 6h+k
 * from hex h. Positive volume for a positively oriented hex. */
void hg_hex_to_tets(const int64_t *hexes, int64_t n_hex, int64_t *tets);

/* The rest shape of a tet mesh: connectivity and Dm^-1 per tet, computed once.
 * Dm = [x1 - x0, x2 - x0, x3 - x0] (columns) from the rest node positions. */
typedef struct hg_tet_rest {
    int64_t n_nodes, n_tets;
    int64_t *tets;      /* (T, 4), a copy */
    double *dm_inv;     /* (T, 9) row-major Dm^-1 */
    float *dm_inv_f32;  /* the same in float32 (for float32 inputs) */
    double *volume;     /* (T,) signed rest volume det(Dm)/6 */
    int64_t *node_start; /* (V + 1,) CSR of node -> incident (tet, corner) pairs, so that */
    int64_t *node_inc;   /* (4T,) backward gathers per node in parallel: entry = 4 tet + k */
} hg_tet_rest;

/* Allocate in arena `a` (a persistent one: the rest shape outlives steps). rest_nodes
 * (n_nodes, 3). Fails on an index out of range or a degenerate rest tet
 * (|det Dm| <= 1e-12 * (longest edge)^3). */
hg_tet_rest *hg_tet_rest_new(hg_arena *a, const double *rest_nodes, int64_t n_nodes,
                             const int64_t *tets, int64_t n_tets);

/* Take the rest shape of the tets flagged in which (n_tets bytes; NULL: all) from other node
 * positions (V, 3), where they are positive and not nearly flat there (det Dm > 1e-6
 * (longest edge)^3); the others keep theirs. Returns how many changed. */
int64_t hg_tet_rest_update(hg_tet_rest *r, const double *nodes, const unsigned char *which);

/* Eq. 6: X (V, 3) deformed node positions -> F (T, 3, 3), F = Ds Dm^-1. */
hg_tensor *hg_deformation_gradient(hg_ctx *c, hg_tensor *X, const hg_tet_rest *rest);

/* Eq. 7 fused: mean over tets of ||F - R||_F^2 with R the rotation of the polar decomposition
 * of F (signed SVD: inverted tets are measured against a rotation). X (V, 3) -> shape ().
 * Backward 2 (F - R) through F (envelope theorem: R minimises ||F - R|| over rotations).
 * Fails on non-finite X. */
hg_tensor *hg_arap(hg_ctx *c, hg_tensor *X, const hg_tet_rest *rest);

/* Eq. 8: alpha_i = 1 - softmax_i(L_acc,i) over {closed, open};
 *   L = alpha_closed * arap_closed + alpha_open * arap_open.
 * All four inputs are scalars (one element). acc_* are the Chamfer distances L_acc(M0_i, X)
 * between each template's surface points and the prediction's. alpha_grad = true lets the
 * gradient flow through the alphas into acc_* (the paper's code does this: its weights are
 * not detached); false treats the alphas as constants. */
hg_tensor *hg_warap(hg_ctx *c, hg_tensor *arap_closed, hg_tensor *arap_open, hg_tensor *acc_closed,
                    hg_tensor *acc_open, bool alpha_grad);

/* ---- validity.c: the foldover-free validity energy (Garanzha et al. 2021) ----------- */
/* Per tet, F = Ds Dm^-1 relative to the rest shape (hg_tet_rest), D = det F:
 *   chi(D, eps) = (D + sqrt(eps^2 + D^2)) / 2   (positive for every D, -> max(D, 0) as eps -> 0)
 *   f = (1 - theta) tr(F^T F) / chi^(2/3) + theta (D^2 + 1) / chi
 * finite with a useful gradient on inverted tets (eps > 0). As eps -> 0 its minimum, 3 - theta
 * (shape term 3, volume term 2), is taken at rotations of the rest shape. Decreasing eps (the paper's schedule:
 * hg_untangle) drives every D > 0. */
typedef struct hg_validity_opts {
    double eps;     /* > 0; default 0.1 */
    double theta;   /* weight of the volume term in [0, 1]; default 0.5 */
} hg_validity_opts;
static inline hg_validity_opts hg_validity_defaults(void) { return (hg_validity_opts){0.1, 0.5}; }

/* Mean over the rest shape's tets of f: X (V, 3) -> shape (). Backward through F to the
 * nodes (f's gradient is written under the forward in validity.c). o NULL: defaults. Fails on
 * non-finite X, eps <= 0, theta outside [0, 1]. */
hg_tensor *hg_validity(hg_ctx *c, hg_tensor *X, const hg_tet_rest *rest, const hg_validity_opts *o);
/* One tet: f(F) (F row-major), and G = df/dF if G != NULL. chi(D, eps) as above, computed
 * without cancellation for D < 0. */
double hg_validity_tet(const double F[9], double eps, double theta, double G[9]);
double hg_validity_chi(double D, double eps);

/* The tets the validity of a hex mesh (H, 8) (VTK order) is measured on, 14 per hex: tets
 * 14h .. 14h+5 the 6-tet split of hg_hex_to_tets, 14h+6+k the corner tet of corner k,
 * (P_k, P_a, P_b, P_c) with Verdict's corner edges (a-k, b-k, c-k):
 *   0:(1,3,4) 1:(2,0,5) 2:(3,1,6) 3:(0,2,7) 4:(7,5,0) 5:(4,6,1) 6:(5,7,2) 7:(6,4,3),
 * whose determinant is what the hex scaled Jacobian normalises (and CalculiX checks at the
 * corners). hg_hex_corner_tets writes the 8 corner tets alone, (8H, 4). */
#define HG_VALIDITY_TETS_PER_HEX 14
void hg_hex_validity_tets(const int64_t *hexes, int64_t n_hex, int64_t *tets);
void hg_hex_corner_tets(const int64_t *hexes, int64_t n_hex, int64_t *tets);

/* ---- untangle.c: making every element of a hex mesh valid ------------------------------ */
/* A hex's quality at positions p (VTK order), larger is better, 1 at most (e.g. Verdict's
 * scaled Jacobian, mesh/quality.h); values > 1 (Verdict's 1e30 for a degenerate hex) and NaN
 * count as -1. */
typedef double (*hg_hex_quality_fn)(const double p[8][3], void *user);

typedef struct hg_untangle_opts {
    double min_quality;     /* target in (0, 1): every hex's quality >= this (default 0.2) */
    double theta;           /* the validity energy's volume weight (default 0.5) */
    double fit_weight;      /* weight of the surface term, per node and (mean rest edge)^2 (1000) */
    double tangent_weight;  /* fraction of it on motion along the raw surface (0.01: sliding) */
    double rest_margin;     /* hexes below min_quality + this aim at `rest` (0.1), see below */
    int rings;              /* first free region: nodes within this many rings of a bad hex (1) */
    int max_rounds;         /* region growths (each + 1 ring, bad hexes weighted x 4) (8) */
    int max_eps_steps;      /* eps updates per round (40) */
    int max_iters;          /* L-BFGS iterations per eps (100) */
    double time_limit;      /* seconds, <= 0: none (60) */
    hg_hex_quality_fn quality;  /* required */
    void *user;             /* passed to quality */
} hg_untangle_opts;
hg_untangle_opts hg_untangle_defaults(void);

typedef struct hg_untangle_stats {
    int64_t bad_before, bad_after;            /* hexes with quality < min_quality */
    int64_t inverted_before, inverted_after;  /* quality <= 0 (or degenerate) */
    double worst_before, worst_after;         /* the lowest quality */
    double mean_shift, max_shift;             /* |x - raw| over all nodes (units of x) */
    double mean_shift_moved;                  /* the mean over the nodes that moved */
    int64_t moved, free_nodes;                /* nodes that moved / were free to at the end */
    int attempts, rounds, iterations, evaluations;  /* summed over the attempts */
    double seconds;
} hg_untangle_stats;

/* Moves the nodes x (V, 3) of the hex mesh hexes (H, 8) (in: the mesh to repair, out: the
 * best found) so that every hex reaches o->min_quality, minimising
 *   sum_t w_t f_eps(F_t) + fit / h^2 sum_i ((n_i . d_i)^2 + tangent |d_i - (n_i . d_i) n_i|^2)
 * over the nodes near hexes below it: f the validity energy on the 14 tets per hex
 * (hg_hex_validity_tets), relative to `rest` (V, 3) (a valid mesh of the same topology, e.g.
 * the template the mesh came from) for the hexes below min_quality + rest_margin in the input
 * and to their own input shape for the others (so those start at their minimum and only
 * resist being distorted; a hex just above the threshold that kept its own poor shape as its
 * target would be pushed below it by the repair of its neighbour, and the repair would chase
 * the threshold round a leaflet); d_i = x_i - raw_i for the nodes of the surface quads
 * (n_quads, 4) (may be 0), n_i their raw surface normal, h the mean rest edge length.
 * L-BFGS over the free nodes, with eps lowered between runs by the schedule of Garanzha et
 * al. 2021 (eps = 2 sqrt(mu (mu - min det)), mu = (1 - sigma) chi(min det, eps)). Nodes of
 * hexes that never needed it stay exactly where they were. One thread.
 * Returns 0 when every hex reaches the threshold, 1 when some do not (x is then the best
 * mesh found, remaining[h] (H bytes, may be NULL) flags those hexes), -1 on bad arguments
 * (non-finite coordinates, indices out of range, degenerate rest shape, min_quality outside
 * (0, 1)): hg_error says which. st may be NULL. */
int hg_untangle_hex(const double *rest, double *x, int64_t V, const int64_t *hexes, int64_t H,
                    const int64_t *quads, int64_t n_quads, const hg_untangle_opts *o,
                    hg_untangle_stats *st, unsigned char *remaining);

/* ---- knn.c: exact nearest neighbours --------------------------------------------------- */
/* For each of the m query points q (m, 3) the index of its nearest point in p (n, 3) and the
 * squared distance (double). Ties go to the smallest index, so the answer equals brute force
 * exactly. Builds a k-d tree in the scratch arena `scratch` (released before return),
 * queries in parallel. n >= 1; both arrays finite. idx or d2 may be NULL. Returns 0 or -1. */
int hg_nearest(hg_arena *scratch, const double *p, int64_t n, const double *q, int64_t m,
               int64_t *idx, double *d2);
/* Both directions at once (a's nearest in b, b's nearest in a), in one parallel region:
 * the two trees are built concurrently. Any output may be NULL. Returns 0 or -1. */
int hg_nearest2(hg_arena *scratch, const double *a, int64_t na, const double *b, int64_t nb,
                int64_t *idx_ab, double *d2_ab, int64_t *idx_ba, double *d2_ba);
/* The same by brute force (for tests and tiny sets). */
void hg_nearest_brute(const double *p, int64_t n, const double *q, int64_t m, int64_t *idx,
                      double *d2);

/* ---- chamfer.c: Chamfer and Hausdorff distances ----------------------------------------- */
typedef enum { HG_REDUCE_MEAN = 0, HG_REDUCE_SUM = 1, HG_REDUCE_NONE = 2 } hg_reduction;

/* Options as pytorch3d.loss.chamfer_distance; all zero = its defaults (squared distances,
 * point mean, batch mean, both directions). */
typedef struct hg_chamfer_opts {
    bool euclidean;             /* false: squared distance ("norm=2"); true: sqrt of it */
    hg_reduction point_reduction; /* MEAN or SUM over each cloud's points */
    hg_reduction batch_reduction; /* MEAN, SUM, or NONE (output (N,)) */
    bool single_directional;    /* only x -> y */
    int64_t *nn_x;              /* optional out (N, P1): index in y of each x's nearest */
    int64_t *nn_y;              /* optional out (N, P2): index in x of each y's nearest */
} hg_chamfer_opts;

/* x (N, P1, 3) or (P1, 3), y (N, P2, 3) or (P2, 3), same dtype and batch.
 *   cham_x[n] = red_i d(x_ni, NN_y(x_ni)), cham_y[n] = red_j d(y_nj, NN_x(y_nj)),
 *   out = batch_red(cham_x + cham_y)   (cham_x alone if single_directional).
 * Gradients flow to both x and y (at d = 0 the euclidean gradient is taken as 0). Empty
 * clouds, NaN/Inf points, mismatched shapes or dtypes -> NULL with a message. o may be NULL. */
hg_tensor *hg_chamfer(hg_ctx *c, hg_tensor *x, hg_tensor *y, const hg_chamfer_opts *o);

/* Directed Hausdorff distances (metric, no gradient, double): ab = max_a min_b |a - b|,
 * ba = max_b min_a |b - a|; the symmetric one is the max of both. a (n, 3), b (m, 3) in
 * double. Returns 0 or -1 (empty or non-finite sets). */
int hg_hausdorff(hg_arena *scratch, const double *a, int64_t n, const double *b, int64_t m,
                 double *ab, double *ba);

/* ---- sample.c: points on surfaces ------------------------------------------------------- */
/* n_samples points on the surface of faces (F, k) with k = 3 (triangles) or 4 (quads, split
 * into (0,1,2) and (0,2,3)) over verts (V, 3): a triangle is chosen with probability
 * proportional to its area (at the current positions; the choice is not differentiated),
 * then p = w0 v0 + w1 v1 + w2 v2 with w0 = 1 - sqrt(u), w1 = sqrt(u)(1 - v), w2 = sqrt(u) v,
 * u, v uniform from rng. Differentiable w.r.t. verts. face_of (n_samples, optional) receives
 * the index of the face each point came from. Fails when the total area is 0. */
hg_tensor *hg_sample_surface(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces,
                             int verts_per_face, int64_t n_samples, hg_rng *rng, int64_t *face_of);

/* ---- regularizers.c: baseline regularizers -------------------------------------------- */
/* Bending energy (Rueckert 1999) of a dense field u (N, C, D, H, W), unit grid spacing:
 *   mean over n, c and the interior voxels (1..D-2, 1..H-2, 1..W-2) of
 *   u_xx^2 + u_yy^2 + u_zz^2 + 2 (u_xy^2 + u_xz^2 + u_yz^2),
 * with u_xx = u[i+1] - 2 u[i] + u[i-1] and u_xy = (u[i+1,j+1] - u[i+1,j-1] - u[i-1,j+1]
 * + u[i-1,j-1]) / 4 (central differences). D, H, W >= 3. Output shape (). */
hg_tensor *hg_bending_energy(hg_ctx *c, hg_tensor *u);

/* The authors' bending form (eval_helper.py, get_squared_2nd_deriv_displacement_field):
 * sqrt of the sum over n, c and every voxel of
 *   dxdx^2 + dydy^2 + dzdz^2 + 2 (dxdy^2 + dxdz^2 + dydz^2),
 * d_a d_b = sobel_b * (sobel_a * u) (3x3x3 Sobel kernels, zero padding 1 at each stage, as
 * F.conv3d; d_z is along D, d_y along H, d_x along W), plus 1e-6 under the root when the sum
 * is exactly 0. Unnormalized (a norm, not a mean): scale u as the authors' grid-unit fields.
 * u (N, C, D, H, W), D, H, W >= 3. Output shape (). */
hg_tensor *hg_bending_sobel(hg_ctx *c, hg_tensor *u);
/* The authors' edge "correspondence" loss (eval_helper.py, get_mesh_correspondence_edge_loss):
 * mean over the edges (E, 2) of (l0_e / max l0 - l_e / max l)^2, l the edge lengths of verts
 * (V, 3), l0 those of rest (V, 3, a constant). Gradient through the max to its first argmax.
 * Output shape (). */
hg_tensor *hg_edge_correspondence(hg_ctx *c, hg_tensor *verts, hg_tensor *rest, const int64_t *edges, int64_t n_edges);

/* PyTorch3D mesh losses for one triangle mesh verts (V, 3), faces (F, 3). Output shape ().
 * edge loss: mean over unique edges of (|v_a - v_b| - target_length)^2. */
hg_tensor *hg_mesh_edge_loss(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces,
                             double target_length);
/* normal consistency: for every pair of faces sharing an edge (v0, v1) (v0 < v1) with
 * opposite vertices a, b: 1 - cos(n0, n1), n0 = (v1 - v0) x (a - v0), n1 = -(v1 - v0) x (b - v0),
 * cos = n0.n1 / (max(|n0|, 1e-8) max(|n1|, 1e-8)) (torch.cosine_similarity's eps); an edge
 * shared by k faces gives all k (k - 1) / 2 pairs; mean over pairs; 0 without pairs. The
 * sign convention makes the value independent of the faces' winding. */
hg_tensor *hg_mesh_normal_consistency(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces);
/* uniform Laplacian smoothing: mean over vertices of |(1/deg_i) sum_{j in N(i)} v_j - v_i|
 * (an isolated vertex contributes |v_i|, as PyTorch3D's L with L_ii = -1). */
hg_tensor *hg_mesh_laplacian_smoothing(hg_ctx *c, hg_tensor *verts, const int64_t *faces, int64_t n_faces);

#endif
