/* Curve segments: build, ray intersection, hit geometry (curve.h).
 *
 * Intersection in ray space (the ray along +z from the origin), as pbrt-v3's
 * Curve::recursiveIntersect: the segment's Bezier is halved (de Casteljau)
 * while its control points' box, widened by the largest radius, holds the
 * ray, to a depth where the chord is within CURVE_FLAT of the radius from
 * the curve (pbrt's bound on the second differences). A piece there is
 * tested as
 *  - thick: a truncated cone from the curve's point and radius at the
 *    piece's ends to the other's, cut by the planes normal to the curve's
 *    tangent there (so neighbouring pieces share their cut; they overlap
 *    past it by a sliver, CURVE_CUT_OVERLAP, so the tube has no crack),
 *    solved as a quadratic in double about the piece's middle;
 *    u is then moved to the curve point nearest the hit (Newton), so the
 *    normal is radial as Cycles' (P minus the curve point at u);
 *  - ribbon: the curve point nearest the ray in the ray's view (Newton from
 *    the chord's), hit if nearer than its radius, at the curve's depth,
 *    past twice the radius from the origin (Cycles' self-intersection
 *    avoidance of ribbons, curve_intersect.h).
 * No allocation: a fixed stack per segment. */
#include "curve.h"

#include <float.h>
#include <stdlib.h>
#include <string.h>

/* Chord within this fraction of the radius from the curve at the depth chosen. */
#define CURVE_FLAT (1.0f / 64.0f)
#define CURVE_MAX_DEPTH 10
/* Neighbouring cone pieces overlap past their shared cut by this share of the radius. */
#define CURVE_CUT_OVERLAP 0.02

typedef struct { float x, y, z, r; } cp4;

static inline cp4 cp_lerp(cp4 a, cp4 b, float t) {
    cp4 c = {a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t, a.z + (b.z - a.z) * t, a.r + (b.r - a.r) * t};
    return c;
}

/* The segment's Bezier control points (object space) from its four
 * Catmull-Rom keys k0..k3 (ends doubled). */
static void seg_bezier(const curve_geom_t *g, int32_t s, cp4 b[4]) {
    int32_t k1 = g->seg_key[s], c = g->seg_curve[s];
    int32_t first = g->curve_keys[2 * c], last = g->curve_keys[2 * c + 1];
    int32_t k0 = k1 > first ? k1 - 1 : first, k2 = k1 + 1, k3 = k2 < last ? k2 + 1 : last;
    const float *p0 = g->keys + 4 * (size_t)k0, *p1 = g->keys + 4 * (size_t)k1;
    const float *p2 = g->keys + 4 * (size_t)k2, *p3 = g->keys + 4 * (size_t)k3;
    for (int a = 0; a < 4; a++) {
        float v0 = p1[a], v1 = p1[a] + (p2[a] - p0[a]) * (1.0f / 6.0f), v2 = p2[a] - (p3[a] - p1[a]) * (1.0f / 6.0f);
        float v3 = p2[a];
        ((float *)&b[0])[a] = v0; ((float *)&b[1])[a] = v1; ((float *)&b[2])[a] = v2; ((float *)&b[3])[a] = v3;
    }
}

static inline cp4 bez_eval(const cp4 b[4], float u) {
    float v = 1.0f - u, w0 = v * v * v, w1 = 3.0f * u * v * v, w2 = 3.0f * u * u * v, w3 = u * u * u;
    cp4 c = {w0 * b[0].x + w1 * b[1].x + w2 * b[2].x + w3 * b[3].x, w0 * b[0].y + w1 * b[1].y + w2 * b[2].y + w3 * b[3].y,
             w0 * b[0].z + w1 * b[1].z + w2 * b[2].z + w3 * b[3].z, w0 * b[0].r + w1 * b[1].r + w2 * b[2].r + w3 * b[3].r};
    return c;
}

static inline cp4 bez_deriv(const cp4 b[4], float u) {
    float v = 1.0f - u, w0 = 3.0f * v * v, w1 = 6.0f * u * v, w2 = 3.0f * u * u;
    cp4 c = {w0 * (b[1].x - b[0].x) + w1 * (b[2].x - b[1].x) + w2 * (b[3].x - b[2].x),
             w0 * (b[1].y - b[0].y) + w1 * (b[2].y - b[1].y) + w2 * (b[3].y - b[2].y),
             w0 * (b[1].z - b[0].z) + w1 * (b[2].z - b[1].z) + w2 * (b[3].z - b[2].z),
             w0 * (b[1].r - b[0].r) + w1 * (b[2].r - b[1].r) + w2 * (b[3].r - b[2].r)};
    return c;
}

static inline cp4 bez_deriv2(const cp4 b[4], float u) {
    float v = 1.0f - u;
    cp4 c = {6.0f * (v * (b[2].x - 2 * b[1].x + b[0].x) + u * (b[3].x - 2 * b[2].x + b[1].x)),
             6.0f * (v * (b[2].y - 2 * b[1].y + b[0].y) + u * (b[3].y - 2 * b[2].y + b[1].y)),
             6.0f * (v * (b[2].z - 2 * b[1].z + b[0].z) + u * (b[3].z - 2 * b[2].z + b[1].z)), 0.0f};
    return c;
}

/* ---- build ---------------------------------------------------------------- */

void curve_geom_free(curve_geom_t *g) {
    bvh_free(&g->bvh);
    free(g->keys);
    free(g->seg_key);
    free(g->seg_curve);
    free(g->curve_keys);
    free(g->curve_random);
    memset(g, 0, sizeof(*g));
}

int64_t curve_geom_bytes(const curve_geom_t *g) {
    return bvh_node_bytes(&g->bvh) +
           (int64_t)g->seg_count * (4 + 4 + 4 + 4) +  /* seg_key, seg_curve, tri_index, the caller's material */
           (int64_t)g->key_count * 16 + (int64_t)g->curve_count * 12;
}

static inline int finite4(const float *k) {
    return isfinite(k[0]) && isfinite(k[1]) && isfinite(k[2]) && isfinite(k[3]);
}

int curve_geom_build(curve_geom_t *g, const float *keys, int32_t nkeys, const int32_t *offsets, int32_t ncurves,
                     const int32_t *curve_material, int32_t nm, const float *random, int32_t shape,
                     int32_t **seg_material, int64_t *dropped, int32_t *bad) {
    memset(g, 0, sizeof(*g));
    *seg_material = NULL;
    g->shape = shape == CURVE_RIBBON ? CURVE_RIBBON : CURVE_THICK;
    if (ncurves < 0 || nkeys < 0) return CURVE_BAD_OFFSETS;
    for (int32_t c = 0; c < ncurves; c++) {
        if (offsets[c] < 0 || offsets[c + 1] < offsets[c] || offsets[c + 1] > nkeys) { *bad = c; return CURVE_BAD_OFFSETS; }
        if (curve_material[c] < 0 || curve_material[c] >= nm) { *bad = c; return BVH_BAD_MATERIAL; }
    }
    int64_t nseg = 0;
    for (int32_t c = 0; c < ncurves; c++)
        if (offsets[c + 1] - offsets[c] >= 2) nseg += offsets[c + 1] - offsets[c] - 1;
    if (nseg > INT32_MAX / 2) return -1;
    g->keys = malloc(16 * (size_t)(nkeys > 0 ? nkeys : 1));
    g->curve_keys = malloc(8 * (size_t)(ncurves > 0 ? ncurves : 1));
    g->curve_random = malloc(4 * (size_t)(ncurves > 0 ? ncurves : 1));
    int32_t *in_key = malloc(4 * (size_t)(nseg > 0 ? nseg : 1)), *in_curve = malloc(4 * (size_t)(nseg > 0 ? nseg : 1));
    float *boxes = malloc(36 * (size_t)(nseg > 0 ? nseg : 1));
    int rc = -1;
    if (!g->keys || !g->curve_keys || !g->curve_random || !in_key || !in_curve || !boxes) goto fail;
    memcpy(g->keys, keys, 16 * (size_t)nkeys);
    for (int32_t k = 0; k < nkeys; k++)
        if (!(g->keys[4 * (size_t)k + 3] > 0.0f)) g->keys[4 * (size_t)k + 3] = 0.0f;  /* negative or NaN: 0 */
    g->key_count = nkeys;
    g->curve_count = ncurves;
    int32_t n = 0;
    vec3 lo = v3(INFINITY, INFINITY, INFINITY), hi = v3(-INFINITY, -INFINITY, -INFINITY);
    for (int32_t c = 0; c < ncurves; c++) {
        g->curve_keys[2 * c] = offsets[c];
        g->curve_keys[2 * c + 1] = offsets[c + 1] - 1;
        g->curve_random[c] = random && isfinite(random[c]) ? random[c] : 0.0f;
        if (offsets[c + 1] - offsets[c] < 2) continue;
        int ok = 1;
        for (int32_t k = offsets[c]; k < offsets[c + 1]; k++) ok &= finite4(keys + 4 * (size_t)k);
        if (!ok) { (*dropped)++; continue; }
        for (int32_t k = offsets[c]; k + 1 < offsets[c + 1]; k++) {
            g->seg_key = in_key; g->seg_curve = in_curve;  /* seg_bezier reads these */
            in_key[n] = k;
            in_curve[n] = c;
            cp4 b[4];
            seg_bezier(g, n, b);
            /* The Bezier lies in its control points' hull, its radius below the largest. */
            float rmax = 0.0f;
            vec3 blo = v3(INFINITY, INFINITY, INFINITY), bhi = v3(-INFINITY, -INFINITY, -INFINITY);
            for (int i = 0; i < 4; i++) {
                rmax = fmaxf(rmax, b[i].r);
                blo = vmin(blo, v3(b[i].x, b[i].y, b[i].z));
                bhi = vmax(bhi, v3(b[i].x, b[i].y, b[i].z));
            }
            if (!(rmax > 0.0f)) continue;  /* no width: nothing to hit */
            /* Widened by a few ulps, so rounding never culls a hit at the surface. */
            float pad = rmax * (1.0f + 1e-5f) + 4.0f * FLT_EPSILON * fmaxf(vmaxc(vmax(vneg(blo), bhi)), 0.0f);
            blo = vsub(blo, v3(pad, pad, pad));
            bhi = vadd(bhi, v3(pad, pad, pad));
            float *bx = boxes + 9 * (size_t)n;
            bx[0] = blo.x; bx[1] = blo.y; bx[2] = blo.z; bx[3] = bhi.x; bx[4] = bhi.y; bx[5] = bhi.z;
            bx[6] = blo.x; bx[7] = blo.y; bx[8] = blo.z;
            lo = vmin(lo, blo);
            hi = vmax(hi, bhi);
            n++;
        }
    }
    g->seg_key = NULL; g->seg_curve = NULL;
    g->lo = lo;
    g->hi = hi;
    /* The triangle builder over boxes: a "triangle" (lo, hi, lo) has the box as its bounds. */
    if (bvh_build(&g->bvh, boxes, n) != 0) goto fail;
    free(g->bvh.tri_verts);
    g->bvh.tri_verts = NULL;
    g->seg_count = n;
    g->seg_key = malloc(4 * (size_t)(n > 0 ? n : 1));
    g->seg_curve = malloc(4 * (size_t)(n > 0 ? n : 1));
    *seg_material = malloc(4 * (size_t)(n > 0 ? n : 1));
    if (!g->seg_key || !g->seg_curve || !*seg_material) goto fail;
    for (int32_t i = 0; i < n; i++) {
        int32_t j = n > 0 ? g->bvh.tri_index[i] : 0;
        g->seg_key[i] = in_key[j];
        g->seg_curve[i] = in_curve[j];
        (*seg_material)[i] = curve_material[in_curve[j]];
    }
    rc = 0;
fail:
    free(in_key);
    free(in_curve);
    free(boxes);
    if (rc != 0) {
        if (g->seg_key == in_key) g->seg_key = NULL;
        if (g->seg_curve == in_curve) g->seg_curve = NULL;
        curve_geom_free(g);
        free(*seg_material);
        *seg_material = NULL;
    }
    return rc;
}

/* ---- intersection ----------------------------------------------------------- */

typedef struct {
    vec3 ex, ey, ez;       /* ray space: ez the unit direction */
    float len;             /* |d|: a distance s along ez is t = s / len */
} ray_space;

static inline cp4 to_ray_space(const ray_space *rs, vec3 o, cp4 p) {
    vec3 q = vsub(v3(p.x, p.y, p.z), o);
    cp4 c = {vdot(q, rs->ex), vdot(q, rs->ey), vdot(q, rs->ez), p.r};
    return c;
}

typedef struct {
    float s;               /* distance along the ray */
    float u, a;            /* as hit_t's b */
    vec3 dir;              /* ray space: axis to hit (thick), the width's direction Y (ribbon) */
} seg_hit;

/* Thick: the cone piece between u0 and u1 of the ray-space Bezier q. */
static int cone_piece(const cp4 q[4], float u0, float u1, float smax, seg_hit *out) {
    cp4 c0 = bez_eval(q, u0), c1 = bez_eval(q, u1), d0 = bez_deriv(q, u0), d1 = bez_deriv(q, u1);
    double zc = 0.5 * ((double)c0.z + c1.z);
    double A[3] = {c0.x, c0.y, c0.z - zc}, B[3] = {c1.x, c1.y, c1.z - zc};
    double w[3] = {B[0] - A[0], B[1] - A[1], B[2] - A[2]};
    double L = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    if (!(L > 0.0)) return 0;
    double a[3] = {w[0] / L, w[1] / L, w[2] / L};
    double r0 = c0.r > 0.0f ? c0.r : 0.0, r1 = c1.r > 0.0f ? c1.r : 0.0, k = (r1 - r0) / L, kk = 1.0 + k * k;
    double D[3] = {-A[0], -A[1], -A[2]};  /* the shifted origin minus the piece's start */
    double ea = a[2], da = D[0] * a[0] + D[1] * a[1] + D[2] * a[2], dd = D[0] * D[0] + D[1] * D[1] + D[2] * D[2];
    double qa = 1.0 - ea * ea * kk;
    double qb = 2.0 * (D[2] - ea * da * kk - r0 * k * ea);
    double qc = dd - da * da * kk - 2.0 * r0 * k * da - r0 * r0;
    double tol0 = CURVE_CUT_OVERLAP * r0 * sqrt((double)d0.x * d0.x + (double)d0.y * d0.y + (double)d0.z * d0.z);
    double tol1 = CURVE_CUT_OVERLAP * r1 * sqrt((double)d1.x * d1.x + (double)d1.y * d1.y + (double)d1.z * d1.z);
    double roots[2];
    int nr = 0;
    if (fabs(qa) < 1e-12) {
        if (qb != 0.0) roots[nr++] = -qc / qb;
    } else {
        double disc = qb * qb - 4.0 * qa * qc;
        if (disc < 0.0) return 0;
        double sq = sqrt(disc), qq = -0.5 * (qb + (qb < 0.0 ? -sq : sq));
        double x0 = qq / qa, x1 = qq != 0.0 ? qc / qq : x0;
        roots[0] = x0 < x1 ? x0 : x1;
        roots[1] = x0 < x1 ? x1 : x0;
        nr = 2;
    }
    for (int i = 0; i < nr; i++) {
        double sig = roots[i], s = zc + sig;
        if (!(s > 0.0 && s < smax)) continue;
        double X[3] = {0.0, 0.0, sig};
        double y = sig * ea + da;
        if (r0 + k * y < 0.0) continue;  /* the cone's other nappe */
        double p0 = (X[0] - A[0]) * d0.x + (X[1] - A[1]) * d0.y + (X[2] - A[2]) * d0.z;
        double p1 = (X[0] - B[0]) * d1.x + (X[1] - B[1]) * d1.y + (X[2] - B[2]) * d1.z;
        /* Beyond the cut at either end; by a share of the radius: where a
         * joint's two cones meet the plane in slightly different ellipses,
         * a ray through the sliver between them would pass into the tube. */
        if (p0 < -tol0 || p1 > tol1) continue;
        double f = y / L;
        f = f < 0.0 ? 0.0 : (f > 1.0 ? 1.0 : f);
        out->s = (float)s;
        out->u = (float)(u0 + (u1 - u0) * f);
        return 1;
    }
    return 0;
}

/* Ribbon: the piece between u0 and u1 of the ray-space Bezier q. */
static int ribbon_piece(const cp4 q[4], float u0, float u1, float smax, seg_hit *out) {
    cp4 c0 = bez_eval(q, u0), c1 = bez_eval(q, u1), d0 = bez_deriv(q, u0), d1 = bez_deriv(q, u1);
    /* The ray's point (0, 0) between the lines normal to the curve's view at the piece's ends. */
    if (-(c0.x * d0.x + c0.y * d0.y) < 0.0f || -(c1.x * d1.x + c1.y * d1.y) > 0.0f) return 0;
    float ex = c1.x - c0.x, ey = c1.y - c0.y, el = ex * ex + ey * ey;
    float f = el > 0.0f ? -(c0.x * ex + c0.y * ey) / el : 0.5f;
    f = f < 0.0f ? 0.0f : (f > 1.0f ? 1.0f : f);
    float u = u0 + (u1 - u0) * f;
    for (int it = 0; it < 2; it++) {  /* the nearest point of the curve's view: d/du |c(u)|^2 = 0 */
        cp4 c = bez_eval(q, u), d = bez_deriv(q, u), dd = bez_deriv2(q, u);
        float fu = c.x * d.x + c.y * d.y, fd = d.x * d.x + d.y * d.y + c.x * dd.x + c.y * dd.y;
        if (!(fd > 0.0f)) break;
        float un = u - fu / fd;
        u = un < u0 ? u0 : (un > u1 ? u1 : un);
    }
    cp4 c = bez_eval(q, u), d = bez_deriv(q, u);
    float r = c.r;
    float dist2 = c.x * c.x + c.y * c.y;
    if (!(r > 0.0f) || dist2 > r * r) return 0;
    float s = c.z;
    if (!(s > 2.0f * r && s < smax)) return 0;
    /* Y = normalize(cross(T, wi)), wi = -z: (-d.y, d.x, 0); Cycles' v = -dot(c - hit, Y) / r... the hit is
     * the origin's (0, 0), so the hit minus the curve point is -c, and v its component on Y over r. */
    float dl = sqrtf(d.x * d.x + d.y * d.y);
    vec3 y = dl > 0.0f ? v3(-d.y / dl, d.x / dl, 0.0f) : v3(1.0f, 0.0f, 0.0f);
    float v = -(c.x * y.x + c.y * y.y) / r;
    out->s = s;
    out->u = u;
    out->a = v < -1.0f ? -1.0f : (v > 1.0f ? 1.0f : v);
    out->dir = y;
    return 1;
}

/* The closest hit of segment s before smax (ray-space distance). */
static int seg_intersect(const curve_geom_t *g, int32_t s, const ray_t *ray, const ray_space *rs, float smax,
                         seg_hit *out) {
    cp4 b[4], q[4];
    seg_bezier(g, s, b);
    for (int i = 0; i < 4; i++) q[i] = to_ray_space(rs, ray->o, b[i]);
    float rmax = 0.0f;
    for (int i = 0; i < 4; i++) rmax = fmaxf(rmax, q[i].r);
    if (!(rmax > 0.0f)) return 0;
    /* Depth from the second differences (pbrt-v3, Curve::Intersect). */
    float l0 = 0.0f;
    for (int i = 0; i < 2; i++) {
        l0 = fmaxf(l0, fabsf(q[i].x - 2.0f * q[i + 1].x + q[i + 2].x));
        l0 = fmaxf(l0, fabsf(q[i].y - 2.0f * q[i + 1].y + q[i + 2].y));
        l0 = fmaxf(l0, fabsf(q[i].z - 2.0f * q[i + 1].z + q[i + 2].z));
    }
    int max_depth = 0;
    float ratio = 1.41421356f * 6.0f * l0 / (8.0f * CURVE_FLAT * rmax);
    if (ratio > 1.0f) {
        max_depth = (int)ceilf(0.5f * log2f(ratio));
        max_depth = max_depth > CURVE_MAX_DEPTH ? CURVE_MAX_DEPTH : max_depth;
    }
    struct { cp4 c[4]; float u0, u1; int depth; } stack[CURVE_MAX_DEPTH + 2];
    int sp = 0, found = 0;
    memcpy(stack[0].c, q, sizeof(q));
    stack[0].u0 = 0.0f; stack[0].u1 = 1.0f; stack[0].depth = 0;
    sp = 1;
    while (sp > 0) {
        sp--;
        cp4 c[4];
        memcpy(c, stack[sp].c, sizeof(c));
        float u0 = stack[sp].u0, u1 = stack[sp].u1;
        int depth = stack[sp].depth;
        float rm = fmaxf(fmaxf(c[0].r, c[1].r), fmaxf(c[2].r, c[3].r));
        float xlo = fminf(fminf(c[0].x, c[1].x), fminf(c[2].x, c[3].x)) - rm;
        float xhi = fmaxf(fmaxf(c[0].x, c[1].x), fmaxf(c[2].x, c[3].x)) + rm;
        float ylo = fminf(fminf(c[0].y, c[1].y), fminf(c[2].y, c[3].y)) - rm;
        float yhi = fmaxf(fmaxf(c[0].y, c[1].y), fmaxf(c[2].y, c[3].y)) + rm;
        float zlo = fminf(fminf(c[0].z, c[1].z), fminf(c[2].z, c[3].z)) - rm;
        float zhi = fmaxf(fmaxf(c[0].z, c[1].z), fmaxf(c[2].z, c[3].z)) + rm;
        /* Widened a little: the box is of rounded points, the pieces' tests are of the whole segment's. */
        float pad = 1e-5f * (rm + fmaxf(fmaxf(fabsf(xlo), fabsf(xhi)), fmaxf(fabsf(ylo), fabsf(yhi))));
        if (xlo > pad || xhi < -pad || ylo > pad || yhi < -pad || zhi < 0.0f || zlo > smax) continue;
        if (depth >= max_depth) {
            seg_hit h;
            int hit = g->shape == CURVE_RIBBON ? ribbon_piece(q, u0, u1, smax, &h) : cone_piece(q, u0, u1, smax, &h);
            if (hit) {
                *out = h;
                smax = h.s;
                found = 1;
            }
            continue;
        }
        /* Halve: de Casteljau at 1/2; the nearer half (by its start's depth) tested first. */
        cp4 m01 = cp_lerp(c[0], c[1], 0.5f), m12 = cp_lerp(c[1], c[2], 0.5f), m23 = cp_lerp(c[2], c[3], 0.5f);
        cp4 m012 = cp_lerp(m01, m12, 0.5f), m123 = cp_lerp(m12, m23, 0.5f), mid = cp_lerp(m012, m123, 0.5f);
        float um = 0.5f * (u0 + u1);
        cp4 left[4] = {c[0], m01, m012, mid}, right[4] = {mid, m123, m23, c[3]};
        int left_first = c[0].z <= c[3].z;
        /* The one tested second goes on the stack first. */
        memcpy(stack[sp].c, left_first ? right : left, sizeof(left));
        stack[sp].u0 = left_first ? um : u0; stack[sp].u1 = left_first ? u1 : um; stack[sp].depth = depth + 1;
        sp++;
        memcpy(stack[sp].c, left_first ? left : right, sizeof(left));
        stack[sp].u0 = left_first ? u0 : um; stack[sp].u1 = left_first ? um : u1; stack[sp].depth = depth + 1;
        sp++;
    }
    if (!found || g->shape == CURVE_RIBBON) return found;
    /* Thick: u to the curve point nearest the hit, (hit - c(u)) . c'(u) = 0,
     * on the polynomial past the segment's ends too (a hit in a joint's
     * overlap), so that the hit is c(u) plus a normal offset exactly. */
    vec3 x = v3(0.0f, 0.0f, out->s);
    float u = out->u;
    for (int it = 0; it < 3; it++) {
        cp4 c = bez_eval(q, u), d = bez_deriv(q, u), dd = bez_deriv2(q, u);
        vec3 e = vsub(x, v3(c.x, c.y, c.z)), dv = v3(d.x, d.y, d.z);
        float fu = vdot(e, dv), fd = vdot(e, v3(dd.x, dd.y, dd.z)) - vdot(dv, dv);
        if (!(fd < 0.0f)) break;
        float un = u - fu / fd;
        u = un < -0.25f ? -0.25f : (un > 1.25f ? 1.25f : un);
    }
    cp4 c = bez_eval(q, u);
    vec3 e = vsub(x, v3(c.x, c.y, c.z));
    float rho = vlen(e);
    out->u = u;
    out->a = c.r > 0.0f ? rho / c.r : 1.0f;
    out->dir = rho > 0.0f ? vscale(e, 1.0f / rho) : v3(0.0f, 0.0f, -1.0f);
    return 1;
}

static inline ray_space ray_space_make(const ray_t *ray) {
    ray_space rs;
    rs.len = vlen(ray->d);
    rs.ez = vscale(ray->d, 1.0f / rs.len);
    frame f = frame_from_normal(rs.ez);
    rs.ex = f.t;
    rs.ey = f.b;
    return rs;
}

typedef struct {
    const curve_geom_t *g;
    ray_space rs;
    hit_t *hit;
} leaf_ctx;

static int closest_leaf(const void *vctx, const ray_t *ray, int32_t first, int32_t count, float *tmax) {
    const leaf_ctx *ctx = vctx;
    int found = 0;
    for (int32_t s = first; s < first + count; s++) {
        seg_hit h;
        if (!seg_intersect(ctx->g, s, ray, &ctx->rs, *tmax * ctx->rs.len, &h)) continue;
        float t = h.s / ctx->rs.len;
        if (!(t < *tmax)) continue;
        *tmax = t;
        hit_t *out = ctx->hit;
        out->t = t;
        out->prim = s;
        out->b[CURVE_HIT_U] = h.u;
        out->b[CURVE_HIT_A] = h.a;
        /* The direction in object space, as its angle about the object-space tangent. */
        const ray_space *rs = &ctx->rs;
        vec3 dir = vadd(vadd(vscale(rs->ex, h.dir.x), vscale(rs->ey, h.dir.y)), vscale(rs->ez, h.dir.z));
        cp4 b[4];
        seg_bezier(ctx->g, s, b);
        cp4 d = bez_deriv(b, h.u);
        vec3 tn = v3(d.x, d.y, d.z);
        float tl = vlen(tn);
        frame f = frame_from_normal(tl > 0.0f ? vscale(tn, 1.0f / tl) : v3(0.0f, 0.0f, 1.0f));
        out->b[CURVE_HIT_PHI] = atan2f(vdot(dir, f.b), vdot(dir, f.t));
        found = 1;
    }
    return found;
}

static int any_leaf(const void *vctx, const ray_t *ray, int32_t first, int32_t count, float *tmax) {
    const leaf_ctx *ctx = vctx;
    for (int32_t s = first; s < first + count; s++) {
        seg_hit h;
        if (seg_intersect(ctx->g, s, ray, &ctx->rs, *tmax * ctx->rs.len, &h) && h.s / ctx->rs.len < *tmax) return 1;
    }
    return 0;
}

int curve_intersect(const curve_geom_t *g, const ray_t *ray, hit_t *hit) {
    if (g->seg_count == 0) return 0;
    leaf_ctx ctx = {g, ray_space_make(ray), hit};
    if (!(ctx.rs.len > 0.0f) || !isfinite(ctx.rs.len)) return 0;
    return bvh_traverse(&g->bvh, ray, hit->t, closest_leaf, &ctx, 0);
}

int curve_occluded(const curve_geom_t *g, const ray_t *ray, float tmax) {
    if (g->seg_count == 0) return 0;
    leaf_ctx ctx = {g, ray_space_make(ray), NULL};
    if (!(ctx.rs.len > 0.0f) || !isfinite(ctx.rs.len)) return 0;
    return bvh_traverse(&g->bvh, ray, tmax, any_leaf, &ctx, 1);
}

void curve_hit_geometry(const curve_geom_t *g, const hit_t *hit, vec3 *p, vec3 *p_error, vec3 *ng, vec3 *ns,
                        vec3 *tangent) {
    cp4 b[4];
    seg_bezier(g, hit->prim, b);
    float u = hit->b[CURVE_HIT_U], a = hit->b[CURVE_HIT_A], phi = hit->b[CURVE_HIT_PHI];
    cp4 c = bez_eval(b, u), d = bez_deriv(b, u);
    vec3 tn = v3(d.x, d.y, d.z);
    float tl = vlen(tn);
    tn = tl > 0.0f ? vscale(tn, 1.0f / tl) : v3(0.0f, 0.0f, 1.0f);
    frame f = frame_from_normal(tn);
    vec3 dir = vadd(vscale(f.t, cosf(phi)), vscale(f.b, sinf(phi)));
    float r = c.r > 0.0f ? c.r : 0.0f;
    vec3 centre = v3(c.x, c.y, c.z);
    *p = vadd(centre, vscale(dir, a * r));
    /* Rounding of the curve's evaluation, and a share of the radius for the
     * pieces' rounding in the ray's space: spawned rays start off the tube. */
    vec3 mag = vadd(v3(fabsf(c.x), fabsf(c.y), fabsf(c.z)), v3(r, r, r));
    float e_r = r * (1.0f / 1024.0f);
    *p_error = vadd(vscale(mag, gamma_n(32)), v3(e_r, e_r, e_r));
    *tangent = tn;
    if (g->shape == CURVE_RIBBON) {
        /* dir is the width's Y = cross(T, wi): the ribbon's normal cross(Y, T) faces wi, and
         * Cycles' shading normal v Y - sqrt(1 - v^2) cross(T, Y). */
        *ng = vnorm(vcross(dir, tn));
        float cs = sqrtf(fmaxf(0.0f, 1.0f - a * a));
        *ns = vnorm(vadd(vscale(dir, a), vscale(*ng, cs)));
    } else {
        *ng = dir;
        *ns = dir;
    }
}
