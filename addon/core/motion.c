/* Decomposition, interpolation and swept bounds of motion transforms. */
#include "motion.h"

#include <float.h>
#include <math.h>

/* Sub-times per step interval for the swept bounds: the padding below is
 * the motion over half of one, 1/64 of the interval's. */
#define MOTION_BOUND_SUBSTEPS 32

static void quat_to_matrix(const float *q, double r[9]) {
    double x = q[0], y = q[1], z = q[2], w = q[3];
    r[0] = 1 - 2 * (y * y + z * z); r[1] = 2 * (x * y - z * w);     r[2] = 2 * (x * z + y * w);
    r[3] = 2 * (x * y + z * w);     r[4] = 1 - 2 * (x * x + z * z); r[5] = 2 * (y * z - x * w);
    r[6] = 2 * (x * z - y * w);     r[7] = 2 * (y * z + x * w);     r[8] = 1 - 2 * (x * x + y * y);
}

/* Shepperd's method: the largest of the four candidates keeps it stable. */
static void matrix_to_quat(const double r[9], float *q) {
    double tr = r[0] + r[4] + r[8], x, y, z, w;
    if (tr > 0.0) {
        double s = 2.0 * sqrt(tr + 1.0);
        w = 0.25 * s; x = (r[7] - r[5]) / s; y = (r[2] - r[6]) / s; z = (r[3] - r[1]) / s;
    } else if (r[0] > r[4] && r[0] > r[8]) {
        double s = 2.0 * sqrt(1.0 + r[0] - r[4] - r[8]);
        w = (r[7] - r[5]) / s; x = 0.25 * s; y = (r[1] + r[3]) / s; z = (r[2] + r[6]) / s;
    } else if (r[4] > r[8]) {
        double s = 2.0 * sqrt(1.0 + r[4] - r[0] - r[8]);
        w = (r[2] - r[6]) / s; x = (r[1] + r[3]) / s; y = 0.25 * s; z = (r[5] + r[7]) / s;
    } else {
        double s = 2.0 * sqrt(1.0 + r[8] - r[0] - r[4]);
        w = (r[3] - r[1]) / s; x = (r[2] + r[6]) / s; y = (r[5] + r[7]) / s; z = 0.25 * s;
    }
    double len = sqrt(x * x + y * y + z * z + w * w);
    q[0] = (float)(x / len); q[1] = (float)(y / len); q[2] = (float)(z / len); q[3] = (float)(w / len);
}

static double det3(const double a[9]) {
    return a[0] * (a[4] * a[8] - a[5] * a[7]) - a[1] * (a[3] * a[8] - a[5] * a[6]) + a[2] * (a[3] * a[7] - a[4] * a[6]);
}

/* Rotation of the polar decomposition by Newton's iteration R <- (R + R^-T) / 2
 * (Higham 1986; Cycles' transform_decompose iterates the same), started from
 * M, or from -M when M mirrors, so R is proper and the mirror stays in S. */
static int polar_rotation(const double m[9], double r[9]) {
    double sign = det3(m) < 0.0 ? -1.0 : 1.0;
    for (int i = 0; i < 9; i++) r[i] = sign * m[i];
    for (int it = 0; it < 64; it++) {
        double d = det3(r);
        if (!(fabs(d) > 0.0) || !isfinite(d)) return -1;
        /* R^-T = cofactor(R) / det */
        double c[9] = {r[4] * r[8] - r[5] * r[7], r[5] * r[6] - r[3] * r[8], r[3] * r[7] - r[4] * r[6],
                       r[2] * r[7] - r[1] * r[8], r[0] * r[8] - r[2] * r[6], r[1] * r[6] - r[0] * r[7],
                       r[1] * r[5] - r[2] * r[4], r[2] * r[3] - r[0] * r[5], r[0] * r[4] - r[1] * r[3]};
        double change = 0.0;
        for (int i = 0; i < 9; i++) {
            double nr = 0.5 * (r[i] + c[i] / d);
            change += fabs(nr - r[i]);
            r[i] = nr;
        }
        if (change < 1e-12) break;
    }
    return 0;
}

int motion_decompose(const float *xfm, int32_t n, motion_xfm_t *d) {
    for (int32_t k = 0; k < n; k++) {
        const float *x = xfm + 12 * (size_t)k;
        for (int i = 0; i < 12; i++)
            if (!isfinite(x[i])) return -1;
        double m[9] = {x[0], x[1], x[2], x[4], x[5], x[6], x[8], x[9], x[10]}, r[9];
        if (polar_rotation(m, r) != 0) return -1;
        motion_xfm_t *o = &d[k];
        o->t[0] = x[3]; o->t[1] = x[7]; o->t[2] = x[11];
        matrix_to_quat(r, o->q);
        double rq[9];
        quat_to_matrix(o->q, rq);
        for (int i = 0; i < 3; i++)  /* S = R^T M, with R as the quaternion gives it back */
            for (int j = 0; j < 3; j++)
                o->s[3 * i + j] = (float)(rq[i] * m[j] + rq[3 + i] * m[3 + j] + rq[6 + i] * m[6 + j]);
        if (k > 0) {
            const float *p = d[k - 1].q;
            if (p[0] * o->q[0] + p[1] * o->q[1] + p[2] * o->q[2] + p[3] * o->q[3] < 0.0f)
                for (int i = 0; i < 4; i++) o->q[i] = -o->q[i];
        }
    }
    return 0;
}

static void quat_slerp(const float *a, const float *b, float t, float *q) {
    double c = (double)a[0] * b[0] + (double)a[1] * b[1] + (double)a[2] * b[2] + (double)a[3] * b[3];
    double wa, wb;
    if (c > 0.9995) {  /* nearly equal: the normalised lerp is exact to float */
        wa = 1.0 - t; wb = t;
    } else {
        double th = acos(c > 1.0 ? 1.0 : c), s = sin(th);
        wa = sin((1.0 - t) * th) / s; wb = sin(t * th) / s;
    }
    double x[4], len = 0.0;
    for (int i = 0; i < 4; i++) { x[i] = wa * a[i] + wb * b[i]; len += x[i] * x[i]; }
    len = sqrt(len);
    for (int i = 0; i < 4; i++) q[i] = (float)(x[i] / len);
}

static void compose(const motion_xfm_t *a, const motion_xfm_t *b, float f, float *xfm) {
    float q[4], s[9];
    quat_slerp(a->q, b->q, f, q);
    for (int i = 0; i < 9; i++) s[i] = a->s[i] + f * (b->s[i] - a->s[i]);
    double r[9];
    quat_to_matrix(q, r);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            xfm[4 * i + j] = (float)(r[3 * i] * s[j] + r[3 * i + 1] * s[3 + j] + r[3 * i + 2] * s[6 + j]);
        xfm[4 * i + 3] = a->t[i] + f * (b->t[i] - a->t[i]);
    }
}

void motion_interpolate(const motion_xfm_t *d, int32_t n, float time, float *xfm) {
    float x = (time > 0.0f ? (time < 1.0f ? time : 1.0f) : 0.0f) * (float)(n - 1);
    int32_t k = (int32_t)x;
    if (k > n - 2) k = n - 2;
    compose(&d[k], &d[k + 1], x - (float)k, xfm);
}

static double frob(const float *s) {
    double f = 0.0;
    for (int i = 0; i < 9; i++) f += (double)s[i] * s[i];
    return sqrt(f);
}

int motion_bounds(const motion_xfm_t *d, int32_t n, vec3 lo, vec3 hi, double out_lo[3], double out_hi[3]) {
    for (int k = 0; k < 3; k++) { out_lo[k] = INFINITY; out_hi[k] = -INFINITY; }
    /* |p| over the box's corners bounds |p| of every point in it. */
    double pmax = 0.0;
    for (int c = 0; c < 8; c++) {
        double px = c & 1 ? hi.x : lo.x, py = c & 2 ? hi.y : lo.y, pz = c & 4 ? hi.z : lo.z;
        double l = sqrt(px * px + py * py + pz * pz);
        pmax = l > pmax ? l : pmax;
    }
    for (int32_t k = 0; k + 1 < n; k++) {
        const motion_xfm_t *a = &d[k], *b = &d[k + 1];
        /* Within the interval a point p moves at most |dT| + theta |S p| +
         * |dS p| per unit of interval time (T and S linear, the rotation at
         * constant angular speed theta, |S| largest at an end). */
        double dt = 0.0, ds[9], c = 0.0;
        for (int i = 0; i < 3; i++) dt += (double)(b->t[i] - a->t[i]) * (b->t[i] - a->t[i]);
        for (int i = 0; i < 9; i++) ds[i] = (double)b->s[i] - a->s[i];
        for (int i = 0; i < 4; i++) c += (double)a->q[i] * b->q[i];
        double theta = 2.0 * acos(fabs(c) > 1.0 ? 1.0 : fabs(c));
        double fds = 0.0;
        for (int i = 0; i < 9; i++) fds += ds[i] * ds[i];
        double fs = frob(a->s) > frob(b->s) ? frob(a->s) : frob(b->s);
        double speed = sqrt(dt) + (theta * fs + sqrt(fds)) * pmax;
        double pad = speed * 0.5 / MOTION_BOUND_SUBSTEPS;
        for (int j = 0; j <= MOTION_BOUND_SUBSTEPS; j++) {
            float m[12];
            compose(a, b, (float)j / MOTION_BOUND_SUBSTEPS, m);
            for (int cc = 0; cc < 8; cc++) {
                double p[3] = {cc & 1 ? hi.x : lo.x, cc & 2 ? hi.y : lo.y, cc & 4 ? hi.z : lo.z};
                for (int r = 0; r < 3; r++) {
                    const float *row = m + 4 * r;
                    double w = row[0] * p[0] + row[1] * p[1] + row[2] * p[2] + row[3];
                    /* A few ulps for compose's float rounding besides the pad. */
                    double e = pad + 16.0 * FLT_EPSILON * (fabs(w) + pmax * fs);
                    out_lo[r] = w - e < out_lo[r] ? w - e : out_lo[r];
                    out_hi[r] = w + e > out_hi[r] ? w + e : out_hi[r];
                }
            }
        }
    }
    for (int k = 0; k < 3; k++)
        if (!isfinite(out_lo[k]) || !isfinite(out_hi[k])) return -1;
    return 0;
}
