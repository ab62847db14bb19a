/* Native tests of the curve primitive (addon/core/curve.c) against brute
 * force in double, on an independent Catmull-Rom evaluation (the basis
 * matrix, not the Bezier conversion the core uses):
 *  - thick: a ray hits where it first enters the tube, the points X with a
 *    curve point c(u) nearest them (u inside the segment, (X - c) . c' = 0)
 *    no farther than r(u); found by marching the ray finely and bisecting;
 *  - ribbon: a ray hits at the curve points whose view (along the ray) is
 *    crossed perpendicularly by the ray within r(u), at their depth, past
 *    twice the radius (Cycles' rule); found by the roots of (o - c) . c' in
 *    the view over a fine u grid.
 * Ray grids over straight and curved strands with radius varying along
 * them; hit or miss must agree wherever the reference is not within a
 * thin band of the silhouette, t within the pieces' tolerance, and rays
 * spawned off a convex tube must not meet it again. Built and run by
 * tests/c/run.sh with ASan and UBSan; last line "N passed, M failed". */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "curve.h"
#include "intersect.h"
#include "kmath.h"

#define T_PI 3.14159265358979323846

static int g_passed, g_failed;
static const char *g_test = "";

#define CHECKF(cond, ...)                                                          \
    do {                                                                           \
        if (cond) {                                                                \
            g_passed++;                                                            \
        } else {                                                                   \
            g_failed++;                                                            \
            fprintf(stderr, "FAIL %s:%d [%s] %s: ", __FILE__, __LINE__, g_test, #cond); \
            fprintf(stderr, __VA_ARGS__);                                          \
            fputc('\n', stderr);                                                   \
        }                                                                          \
    } while (0)
#define CHECK(cond) CHECKF(cond, "%s", "")

typedef struct { uint64_t s; } trng;
static uint64_t trng_u64(trng *r) {
    uint64_t z = (r->s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}
static double trng_d(trng *r) { return (double)(trng_u64(r) >> 11) * (1.0 / 9007199254740992.0); }

/* ---- the reference ---------------------------------------------------------- */

typedef struct { double p[4][4]; } ref_seg;  /* the four Catmull-Rom keys: x, y, z, r */

static ref_seg ref_of(const float *keys, int nkeys, int k1) {
    ref_seg s;
    int idx[4] = {k1 > 0 ? k1 - 1 : 0, k1, k1 + 1, k1 + 2 < nkeys ? k1 + 2 : nkeys - 1};
    for (int i = 0; i < 4; i++)
        for (int a = 0; a < 4; a++) s.p[i][a] = keys[4 * idx[i] + a];
    return s;
}

/* Uniform Catmull-Rom through p1, p2 by its basis matrix, and its derivative. */
static void ref_eval(const ref_seg *s, double u, double c[4], double d[4]) {
    for (int a = 0; a < 4; a++) {
        double p0 = s->p[0][a], p1 = s->p[1][a], p2 = s->p[2][a], p3 = s->p[3][a];
        double b = -p0 + p2, q = 2 * p0 - 5 * p1 + 4 * p2 - p3, e = -p0 + 3 * p1 - 3 * p2 + p3;
        c[a] = 0.5 * (2 * p1 + b * u + q * u * u + e * u * u * u);
        d[a] = 0.5 * (b + 2 * q * u + 3 * e * u * u);
    }
}

static void ref_eval2(const ref_seg *s, double u, double dd[4]) {
    for (int a = 0; a < 4; a++) {
        double p0 = s->p[0][a], p1 = s->p[1][a], p2 = s->p[2][a], p3 = s->p[3][a];
        double q = 2 * p0 - 5 * p1 + 4 * p2 - p3, e = -p0 + 3 * p1 - 3 * p2 + p3;
        dd[a] = 0.5 * (2 * q + 6 * e * u);
    }
}

#define REF_U 64
/* Thick: r(u) minus the distance of X from its nearest curve point c(u),
 * and whether that point is inside the segment ((X - c) . c' = 0 there,
 * not an end beyond the open cut). */
static double ref_inside(const ref_seg *s, const double x[3], int *interior) {
    double best = INFINITY, bu = 0.0;
    for (int i = 0; i <= REF_U; i++) {
        double c[4], d[4], u = (double)i / REF_U;
        ref_eval(s, u, c, d);
        double e = (x[0] - c[0]) * (x[0] - c[0]) + (x[1] - c[1]) * (x[1] - c[1]) + (x[2] - c[2]) * (x[2] - c[2]);
        if (e < best) { best = e; bu = u; }
    }
    double u = bu;
    for (int it = 0; it < 30; it++) {
        double c[4], d[4], dd[4];
        ref_eval(s, u, c, d);
        ref_eval2(s, u, dd);
        double f = 0, fp = 0;
        for (int a = 0; a < 3; a++) {
            f += (x[a] - c[a]) * d[a];
            fp += -d[a] * d[a] + (x[a] - c[a]) * dd[a];
        }
        if (!(fp < 0)) break;
        double un = u - f / fp;
        if (un < 0) un = 0;
        if (un > 1) un = 1;
        if (fabs(un - u) < 1e-14) { u = un; break; }
        u = un;
    }
    double c[4], d[4];
    ref_eval(s, u, c, d);
    double f = 0, dl = 0;
    for (int a = 0; a < 3; a++) { f += (x[a] - c[a]) * d[a]; dl += d[a] * d[a]; }
    double dist = sqrt((x[0] - c[0]) * (x[0] - c[0]) + (x[1] - c[1]) * (x[1] - c[1]) + (x[2] - c[2]) * (x[2] - c[2]));
    *interior = !((u <= 0.0 && f < -1e-12 * sqrt(dl)) || (u >= 1.0 && f > 1e-12 * sqrt(dl)));
    return c[3] - dist;
}

/* The strand's inside-ness at X: the largest r(u) - distance over its
 * segments whose nearest point to X is inside them (-inf if none is). */
static double ref_union(const ref_seg *segs, int n, const double x[3]) {
    double g = -INFINITY;
    for (int k = 0; k < n; k++) {
        int in;
        double gk = ref_inside(&segs[k], x, &in);
        if (in && gk > g) g = gk;
    }
    return g;
}

/* The first t at which the ray o + t d (|d| = 1) crosses the strand's tube
 * (in or out: a ray may come in through an open end), or INFINITY; *slope
 * the cosine of the crossing's incidence (the rate r - distance changes at). */
static double ref_thick(const ref_seg *segs, int nseg, const double o[3], const double d[3], double t0, double t1,
                        double *slope) {
    const int n = 800;
    double prev_t = t0, prev_g = 0.0;
    *slope = INFINITY;
    for (int i = 0; i <= n; i++) {
        double t = t0 + (t1 - t0) * i / n, x[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
        double g = ref_union(segs, nseg, x);
        if (i > 0 && isfinite(g) && isfinite(prev_g) && ((g >= 0.0) != (prev_g >= 0.0))) {
            double lo = prev_t, hi = t, glo = prev_g;
            for (int b = 0; b < 60; b++) {
                double m = 0.5 * (lo + hi), xm[3] = {o[0] + m * d[0], o[1] + m * d[1], o[2] + m * d[2]};
                double gm = ref_union(segs, nseg, xm);
                if ((gm >= 0.0) == (glo >= 0.0)) { lo = m; glo = gm; } else hi = m;
            }
            *slope = fabs(g - prev_g) / (t - prev_t);
            return 0.5 * (lo + hi);
        }
        prev_t = t; prev_g = g;
    }
    return INFINITY;
}

/* Ribbon: the nearest t (past 2 r) at which the ray crosses the curve's
 * view perpendicularly within the radius; *slack the least |r - distance|
 * over the crossings (how near a silhouette the ray is). */
static double ref_ribbon(const ref_seg *s, const double o[3], const double d[3], double *slack) {
    const int n = 2000;
    double best = INFINITY;
    *slack = INFINITY;
    double fprev = 0;
    for (int i = 0; i <= n; i++) {
        double u = (double)i / n, c[4], dv[4];
        ref_eval(s, u, c, dv);
        double e[3] = {c[0] - o[0], c[1] - o[1], c[2] - o[2]};
        double ed = e[0] * d[0] + e[1] * d[1] + e[2] * d[2], td = dv[0] * d[0] + dv[1] * d[1] + dv[2] * d[2];
        double ep[3] = {e[0] - ed * d[0], e[1] - ed * d[1], e[2] - ed * d[2]};
        double tp[3] = {dv[0] - td * d[0], dv[1] - td * d[1], dv[2] - td * d[2]};
        double f = ep[0] * tp[0] + ep[1] * tp[1] + ep[2] * tp[2];
        if (i > 0 && ((fprev <= 0) != (f <= 0))) {
            /* A crossing between the samples: bisect. */
            double lo = (double)(i - 1) / n, hi = u, flo = fprev;
            for (int b = 0; b < 60; b++) {
                double m = 0.5 * (lo + hi), cm[4], dm[4];
                ref_eval(s, m, cm, dm);
                double em[3] = {cm[0] - o[0], cm[1] - o[1], cm[2] - o[2]};
                double emd = em[0] * d[0] + em[1] * d[1] + em[2] * d[2], tmd = dm[0] * d[0] + dm[1] * d[1] + dm[2] * d[2];
                double fm = 0;
                for (int a = 0; a < 3; a++) fm += (em[a] - emd * d[a]) * (dm[a] - tmd * d[a]);
                if ((fm <= 0) == (flo <= 0)) { lo = m; flo = fm; } else hi = m;
            }
            double um = 0.5 * (lo + hi), cm[4], dm[4];
            ref_eval(s, um, cm, dm);
            double em[3] = {cm[0] - o[0], cm[1] - o[1], cm[2] - o[2]};
            double emd = em[0] * d[0] + em[1] * d[1] + em[2] * d[2];
            double dist = 0;
            for (int a = 0; a < 3; a++) dist += (em[a] - emd * d[a]) * (em[a] - emd * d[a]);
            dist = sqrt(dist);
            double sl = fabs(cm[3] - dist);
            if (dist <= cm[3] && emd > 2.0 * cm[3] && emd < best) { best = emd; }
            if (sl < *slack) *slack = sl;
        }
        fprev = f;
    }
    return best;
}

/* ---- the tests -------------------------------------------------------------- */

static void build(curve_geom_t *g, const float *keys, int nkeys, int shape) {
    int32_t offsets[2] = {0, nkeys}, mat[1] = {0}, *segmat = NULL, bad = 0;
    int64_t dropped = 0;
    int rc = curve_geom_build(g, keys, nkeys, offsets, 1, mat, 1, NULL, shape, &segmat, &dropped, &bad);
    CHECKF(rc == 0 && g->seg_count == nkeys - 1, "rc %d segments %d", rc, g->seg_count);
    free(segmat);
}

/* A grid of rays from a sphere of directions toward points near the strand,
 * both shapes, against the reference. */
static void grid_vs_reference(const char *name, const float *keys, int nkeys, int n_rays, uint64_t seed) {
    for (int shape = 0; shape < 2; shape++) {
        char label[64];
        snprintf(label, sizeof label, "%s %s", name, shape ? "ribbon" : "thick");
        g_test = label;
        curve_geom_t g;
        build(&g, keys, nkeys, shape);
        trng rng = {seed};
        int agree = 0, tested = 0, t_bad = 0, miss_bad = 0, extra_bad = 0, occl_bad = 0, geo_bad = 0;
        double worst_t = 0;
        float rmax = 0;
        for (int k = 0; k < nkeys; k++) rmax = fmaxf(rmax, keys[4 * k + 3]);
        for (int i = 0; i < n_rays; i++) {
            /* A target near a random curve point, a direction from the sphere. */
            int seg = (int)(trng_d(&rng) * (nkeys - 1));
            ref_seg rs = ref_of(keys, nkeys, seg);
            double c[4], dv[4];
            ref_eval(&rs, trng_d(&rng), c, dv);
            double z = 2 * trng_d(&rng) - 1, ph = 2 * T_PI * trng_d(&rng), sz = sqrt(1 - z * z);
            double d[3] = {sz * cos(ph), sz * sin(ph), z};
            double tgt[3];
            for (int a = 0; a < 3; a++) tgt[a] = c[a] + (2 * trng_d(&rng) - 1) * 1.6 * rmax;
            double o[3] = {tgt[0] - 4 * d[0], tgt[1] - 4 * d[1], tgt[2] - 4 * d[2]};
            ray_t ray = ray_make(v3((float)o[0], (float)o[1], (float)o[2]), v3((float)d[0], (float)d[1], (float)d[2]));
            double od[3] = {ray.o.x, ray.o.y, ray.o.z}, dd[3] = {ray.d.x, ray.d.y, ray.d.z};
            double dn = sqrt(dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]);
            for (int a = 0; a < 3; a++) dd[a] /= dn;
            hit_t h = {0};
            h.t = INFINITY;
            int got = curve_intersect(&g, &ray, &h);
            /* The reference: the strand's tube, or each segment's ribbon crossings. */
            double tref = INFINITY;
            int clear = 1;
            ref_seg segs[8];
            for (int k = 0; k + 1 < nkeys && k < 8; k++) segs[k] = ref_of(keys, nkeys, k);
            if (shape == CURVE_THICK) {
                double q;
                tref = ref_thick(segs, nkeys - 1, od, dd, 0.0, 8.0, &q);
                /* Grazing (incidence cosine below 0.3): the pieces' tolerance grows as one over it. */
                if (isfinite(tref) && q < 0.3) clear = 0;
            } else {
                for (int k = 0; k + 1 < nkeys; k++) {
                    double q, t = ref_ribbon(&segs[k], od, dd, &q);
                    if (q < 1e-4 * rmax) clear = 0;
                    if (t < tref) tref = t;
                }
            }
            if (!clear) continue;
            tested++;
            int want = isfinite(tref);
            agree += want == got;
            if (want && !got) {
                miss_bad++;
                fprintf(stderr, "  missed ref %.6f o (%g %g %g) d (%g %g %g)\n", tref, od[0], od[1], od[2], dd[0], dd[1], dd[2]);
            }
            if (!want && got) extra_bad++;
            if (want && got) {
                double err = fabs(h.t * dn - tref);
                double tol = shape == CURVE_THICK ? 0.05 * rmax : 1e-4 * rmax + 1e-5;
                if (err > tol) {
                    t_bad++;
                    if (t_bad < 4)
                        fprintf(stderr, "  t %.6f ref %.6f o (%g %g %g) d (%g %g %g) u %g a %g\n", h.t * dn, tref,
                                od[0], od[1], od[2], dd[0], dd[1], dd[2], h.b[0], h.b[1]);
                }
                if (err > worst_t) worst_t = err;
                /* The rebuilt point is the hit point. */
                vec3 p, pe, ng, ns, tn;
                curve_hit_geometry(&g, &h, &p, &pe, &ng, &ns, &tn);
                vec3 x = vadd(ray.o, vscale(ray.d, h.t));
                vec3 e = vsub(p, x);
                float tol_p = 1e-4f * rmax + 1e-5f;
                if (!(fabsf(e.x) < tol_p && fabsf(e.y) < tol_p && fabsf(e.z) < tol_p)) geo_bad++;
                if (!(fabsf(vlen(ng) - 1) < 1e-4f && fabsf(vlen(ns) - 1) < 1e-4f && fabsf(vlen(tn) - 1) < 1e-4f &&
                      fabsf(vdot(tn, ng)) < 1e-3f))
                    geo_bad++;
            }
            if (curve_occluded(&g, &ray, INFINITY) != got) occl_bad++;
        }
        printf("%s: %d of %d rays clear of silhouettes, worst t error %.3g (radius %g)\n", label, tested, n_rays,
               worst_t, rmax);
        CHECKF(tested > n_rays / 2, "%d of %d rays clear of silhouettes", tested, n_rays);
        CHECKF(miss_bad == 0 && extra_bad == 0, "%d missed, %d extra of %d", miss_bad, extra_bad, tested);
        CHECKF(t_bad == 0, "%d hits off in t (worst %g, radius %g)", t_bad, worst_t, rmax);
        CHECKF(geo_bad == 0, "%d hits with a wrong point or frame", geo_bad);
        CHECKF(occl_bad == 0, "%d rays where any-hit and closest-hit disagree", occl_bad);
        curve_geom_free(&g);
    }
}

static void test_straight_tapered(void) {
    const float keys[] = {-1.0f, 0.0f, 0.0f, 0.15f, 1.0f, 0.0f, 0.0f, 0.05f};
    grid_vs_reference("straight tapered", keys, 2, 120, 1);
}

static void test_curved(void) {
    /* A half circle of five keys 45 degrees apart (the Cycles test's curly strand), radius varying. */
    float keys[20];
    for (int i = 0; i < 5; i++) {
        double a = T_PI * i / 4.0;
        keys[4 * i] = (float)(0.9 * cos(a)); keys[4 * i + 1] = 0.0f; keys[4 * i + 2] = (float)(0.9 * sin(a));
        keys[4 * i + 3] = 0.08f - 0.012f * i;
    }
    grid_vs_reference("half circle", keys, 5, 80, 2);
}

static void test_tight_bend(void) {
    /* A hook: the curve turns 90 degrees within a few radii. */
    const float keys[] = {0.0f, 0.0f, 0.0f, 0.05f, 0.0f, 0.0f, 0.5f, 0.06f, 0.2f, 0.0f, 0.7f, 0.05f,
                          0.6f, 0.1f, 0.7f, 0.04f};
    grid_vs_reference("hook", keys, 4, 80, 3);
}

/* Closed forms: a cylinder's hit t and h across its width, both shapes. */
static void test_cylinder_closed_form(void) {
    const float r = 0.1f;
    const float keys[] = {-1.0f, 0.0f, 0.0f, r, 1.0f, 0.0f, 0.0f, r};
    for (int shape = 0; shape < 2; shape++) {
        g_test = shape ? "cylinder ribbon" : "cylinder thick";
        curve_geom_t g;
        build(&g, keys, 2, shape);
        int bad = 0;
        double worst = 0;
        for (int i = 0; i < 201; i++) {
            float s = (float)(-1.0 + 2.0 * i / 200.0) * 0.999f * r;
            ray_t ray = ray_make(v3(0.3f, 5.0f, s), v3(0.0f, -1.0f, 0.0f));
            hit_t h = {0};
            h.t = INFINITY;
            if (!curve_intersect(&g, &ray, &h)) { bad++; continue; }
            double want = shape ? 5.0 : 5.0 - sqrt((double)r * r - (double)s * s);
            worst = fmax(worst, fabs(h.t - want));
            vec3 p, pe, ng, ns, tn;
            curve_hit_geometry(&g, &h, &p, &pe, &ng, &ns, &tn);
            /* Cycles' h: -dot(N, normalize(cross(T, wi))) = -s / r here (wi = +y, T = +x). */
            float hh = shape ? -h.b[CURVE_HIT_A] : curve_h_of(ns, tn, v3(0.0f, 1.0f, 0.0f));
            if (!(fabsf(hh - (-s / r)) < 2e-4f)) bad++;
            /* The shading normal is the tube's at that offset, both shapes. */
            vec3 want_n = v3(0.0f, sqrtf(fmaxf(0.0f, 1.0f - (s / r) * (s / r))), s / r);
            if (!(vlen(vsub(ns, want_n)) < 2e-3f)) bad++;
        }
        CHECKF(bad == 0 && worst < 2e-5, "%d bad, worst t error %g", bad, worst);
        curve_geom_free(&g);
    }
}

/* Rays leaving a tapered tube's surface outward do not meet it again; rays
 * into it meet its far wall. */
static void test_spawned_rays(void) {
    g_test = "spawned rays";
    const float keys[] = {-1.0f, 0.0f, 0.0f, 0.02f, 1.0f, 0.0f, 0.0f, 0.01f};
    curve_geom_t g;
    build(&g, keys, 2, CURVE_THICK);
    trng rng = {7};
    int hits = 0, rehit = 0, through = 0;
    for (int i = 0; i < 4000; i++) {
        double ph = 2 * T_PI * trng_d(&rng);
        vec3 d = v3((float)(trng_d(&rng) - 0.5), (float)cos(ph), (float)sin(ph));
        vec3 o = vsub(v3((float)(trng_d(&rng) * 1.6 - 0.8), 0.0f, 0.0f), vscale(vnorm(d), 3.0f));
        ray_t ray = ray_make(o, vnorm(d));
        hit_t h = {0};
        h.t = INFINITY;
        if (!curve_intersect(&g, &ray, &h)) continue;
        hits++;
        vec3 p, pe, ng, ns, tn;
        curve_hit_geometry(&g, &h, &p, &pe, &ng, &ns, &tn);
        /* Outward: a direction in ng's hemisphere. */
        double z = trng_d(&rng), a = 2 * T_PI * trng_d(&rng), sz = sqrt(1 - z * z);
        frame f = frame_from_normal(ng);
        vec3 w = frame_to_world(&f, v3((float)(sz * cos(a)), (float)(sz * sin(a)), (float)z));
        ray_t out = ray_make(offset_ray_origin(p, pe, ng, w), w);
        if (curve_occluded(&g, &out, INFINITY)) rehit++;
        vec3 win = vneg(w);
        ray_t in = ray_make(offset_ray_origin(p, pe, ng, win), win);
        hit_t h2 = {0};
        h2.t = INFINITY;
        if (curve_intersect(&g, &in, &h2)) through++;
    }
    CHECKF(hits > 1000 && rehit == 0, "%d of %d outward rays met the tube again", rehit, hits);
    /* Inward rays meet the far wall, but those leaving through the open ends. */
    CHECKF(through > hits * 95 / 100, "%d of %d inward rays met the far wall", through, hits);
    curve_geom_free(&g);
}

static void test_bad_input(void) {
    g_test = "bad input";
    const float keys[] = {0, 0, 0, 0.1f, 1, 0, 0, 0.1f, NAN, 0, 0, 0.1f, 2, 0, 0, 0.1f, 3, 0, 0, 0.1f};
    int32_t offsets[4] = {0, 2, 4, 5}, mat[3] = {0, 0, 0}, *segmat = NULL, bad = -1;
    int64_t dropped = 0;
    curve_geom_t g;
    int rc = curve_geom_build(&g, keys, 5, offsets, 3, mat, 1, NULL, CURVE_THICK, &segmat, &dropped, &bad);
    /* The NaN curve dropped and counted, the one-key curve has no segment. */
    CHECKF(rc == 0 && g.seg_count == 1 && dropped == 1, "rc %d segments %d dropped %lld", rc, g.seg_count,
           (long long)dropped);
    free(segmat);
    curve_geom_free(&g);
    int32_t bad_off[4] = {0, 3, 2, 5};
    rc = curve_geom_build(&g, keys, 5, bad_off, 3, mat, 1, NULL, CURVE_THICK, &segmat, &dropped, &bad);
    CHECKF(rc == CURVE_BAD_OFFSETS && bad == 1 && segmat == NULL, "rc %d bad %d", rc, bad);
    int32_t bad_mat[3] = {0, 1, 0};
    rc = curve_geom_build(&g, keys, 5, offsets, 3, bad_mat, 1, NULL, CURVE_THICK, &segmat, &dropped, &bad);
    CHECKF(rc == BVH_BAD_MATERIAL && bad == 1, "rc %d bad %d", rc, bad);
    /* No curve at all: nothing to hit, no crash. */
    rc = curve_geom_build(&g, keys, 0, offsets, 0, mat, 1, NULL, CURVE_RIBBON, &segmat, &dropped, &bad);
    ray_t ray = ray_make(v3(0, 0, 0), v3(1, 0, 0));
    hit_t h = {0};
    h.t = INFINITY;
    CHECK(rc == 0 && !curve_intersect(&g, &ray, &h) && !curve_occluded(&g, &ray, INFINITY));
    free(segmat);
    curve_geom_free(&g);
}

int main(void) {
    test_cylinder_closed_form();
    test_straight_tapered();
    test_curved();
    test_tight_bend();
    test_spawned_rays();
    test_bad_input();
    printf("%d passed, %d failed\n", g_passed, g_failed);
    return g_failed != 0;
}
