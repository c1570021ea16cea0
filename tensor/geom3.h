/* Small 3D geometry in double: the cross product and the determinant, adjugate, cofactor
 * matrix and inverse of a 3x3 matrix, row-major (m[3 r + c]). The one copy of each, for
 * every layer (losses/, mesh/, apps/); header-only so the kernels that call them keep them
 * inlined. Each is written out term by term in one fixed order, so a caller's results do not
 * depend on which copy it used to have.
 *
 * Internal (not installed): the library's own helpers, not part of its API. */
#ifndef HG_GEOM3_H
#define HG_GEOM3_H

/* c = a x b; c may be a or b. */
static inline void hg_cross3(const double a[3], const double b[3], double c[3]) {
    double x = a[1] * b[2] - a[2] * b[1];
    double y = a[2] * b[0] - a[0] * b[2];
    double z = a[0] * b[1] - a[1] * b[0];
    c[0] = x;
    c[1] = y;
    c[2] = z;
}

/* det m, expanded along the first row. */
static inline double hg_det3(const double m[9]) {
    return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) +
           m[2] * (m[3] * m[7] - m[4] * m[6]);
}

/* adj = adj(m) = det(m) m^-1 (the transposed cofactor matrix); adj must not be m. */
static inline void hg_adj3(const double m[9], double adj[9]) {
    adj[0] = m[4] * m[8] - m[5] * m[7]; adj[1] = m[2] * m[7] - m[1] * m[8]; adj[2] = m[1] * m[5] - m[2] * m[4];
    adj[3] = m[5] * m[6] - m[3] * m[8]; adj[4] = m[0] * m[8] - m[2] * m[6]; adj[5] = m[2] * m[3] - m[0] * m[5];
    adj[6] = m[3] * m[7] - m[4] * m[6]; adj[7] = m[1] * m[6] - m[0] * m[7]; adj[8] = m[0] * m[4] - m[1] * m[3];
}

/* cof = d det(m) / dm, the cofactor matrix (= adj(m)^T = det(m) m^-T); cof must not be m. */
static inline void hg_cofactor3(const double m[9], double cof[9]) {
    double adj[9];
    hg_adj3(m, adj);
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) cof[3 * r + c] = adj[3 * c + r];
}

/* inv = m^-1 = adj(m) / det, given det = hg_det3(m) != 0 (the caller decides what is
 * singular); inv must not be m. */
static inline void hg_inv3(const double m[9], double det, double inv[9]) {
    hg_adj3(m, inv);
    for (int k = 0; k < 9; k++) inv[k] /= det;
}

#endif
