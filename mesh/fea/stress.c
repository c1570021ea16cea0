/* Stress invariants (mesh/fea/fea.h): principal stresses by a 3x3 symmetric eigen-solver,
 * von Mises stress, percentiles of per-element values. */
#include "mesh/fea/fea.h"
#include <math.h>
#include <stdlib.h>

/* Cyclic Jacobi on the symmetric 3x3 a (overwritten): a becomes diagonal. Each rotation zeroes
 * one off-diagonal entry; sweeps converge quadratically, a handful reach machine precision. */
static void jacobi3(double a[3][3]) {
    for (int sweep = 0; sweep < 50; sweep++) {
        double off = fabs(a[0][1]) + fabs(a[0][2]) + fabs(a[1][2]);
        double diag = fabs(a[0][0]) + fabs(a[1][1]) + fabs(a[2][2]);
        if (off == 0 || off <= 1e-300 || off < 1e-17 * diag) break;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                if (a[p][q] == 0) continue;
                /* rotation angle with tan(2 theta) = 2 a_pq / (a_qq - a_pp), the smaller root */
                double theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
                double t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1));
                double c = 1 / sqrt(t * t + 1), s = t * c;
                double apq = a[p][q];
                a[p][p] -= t * apq;
                a[q][q] += t * apq;
                a[p][q] = a[q][p] = 0;
                int r = 3 - p - q;   /* the third index */
                double arp = a[r][p], arq = a[r][q];
                a[r][p] = a[p][r] = c * arp - s * arq;
                a[r][q] = a[q][r] = s * arp + c * arq;
            }
    }
}

void hg_fea_principal(const double s[6], double eig[3]) {
    /* s = (xx, yy, zz, xy, xz, yz) */
    double a[3][3] = {{s[0], s[3], s[4]}, {s[3], s[1], s[5]}, {s[4], s[5], s[2]}};
    jacobi3(a);
    double e0 = a[0][0], e1 = a[1][1], e2 = a[2][2], t;
    if (e0 < e1) { t = e0; e0 = e1; e1 = t; }
    if (e1 < e2) { t = e1; e1 = e2; e2 = t; }
    if (e0 < e1) { t = e0; e0 = e1; e1 = t; }
    eig[0] = e0;
    eig[1] = e1;
    eig[2] = e2;
}

double hg_fea_max_principal(const double s[6]) {
    double e[3];
    hg_fea_principal(s, e);
    return e[0];
}

double hg_fea_von_mises(const double s[6]) {
    double dxy = s[0] - s[1], dyz = s[1] - s[2], dzx = s[2] - s[0];
    return sqrt(0.5 * (dxy * dxy + dyz * dyz + dzx * dzx) + 3 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]));
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

double hg_fea_percentile(const double *values, const int64_t *ids, int64_t n, double pct) {
    if (!values || n <= 0) return NAN;
    double *v = malloc((size_t)n * sizeof *v);
    if (!v) return NAN;
    int64_t k = 0;
    for (int64_t i = 0; i < n; i++) {
        double x = values[ids ? ids[i] : i];
        if (!isnan(x)) v[k++] = x;
    }
    double r = NAN;
    if (k > 0) {
        qsort(v, (size_t)k, sizeof *v, cmp_double);
        double pos = pct / 100.0 * (double)(k - 1);
        if (pos <= 0) r = v[0];
        else if (pos >= (double)(k - 1)) r = v[k - 1];
        else {
            int64_t lo = (int64_t)floor(pos);
            r = v[lo] + (pos - (double)lo) * (v[lo + 1] - v[lo]);
        }
    }
    free(v);
    return r;
}
