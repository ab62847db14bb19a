/* Rays, the watertight ray-triangle test and robust spawn offsets. */
#ifndef KAJIYA_INTERSECT_H
#define KAJIYA_INTERSECT_H

#include <float.h>
#include "kmath.h"

/* Error bound gamma_n of n floating-point operations (pbrt-v4, 6.8.1). */
static inline float gamma_n(int n) {
    const float eps = FLT_EPSILON * 0.5f;
    return (n * eps) / (1.0f - n * eps);
}

typedef struct {
    vec3 o, d;
    vec3 inv_d;           /* for the slab test */
    int kx, ky, kz;       /* permutation making d.z the largest component */
    float sx, sy, sz;     /* shear of the watertight test */
    int32_t skip_prim;    /* a world-mesh triangle (BVH leaf order) the closest-hit
                             search passes over, or -1 (ray_make) */
    float time;           /* shutter time in [0, 1] a deforming mesh is met at (bvh.h's
                             motion_verts); 0 from ray_make, set by instance_intersect */
} ray_t;

static inline ray_t ray_make(vec3 o, vec3 d) {
    ray_t r;
    r.o = o;
    r.d = d;
    r.inv_d = v3(1.0f / d.x, 1.0f / d.y, 1.0f / d.z);
    vec3 ad = v3(fabsf(d.x), fabsf(d.y), fabsf(d.z));
    r.kz = ad.x > ad.y ? (ad.x > ad.z ? 0 : 2) : (ad.y > ad.z ? 1 : 2);
    r.kx = (r.kz + 1) % 3;
    r.ky = (r.kx + 1) % 3;
    float dz = vget(d, r.kz);
    r.sx = -vget(d, r.kx) / dz;
    r.sy = -vget(d, r.ky) / dz;
    r.sz = 1.0f / dz;
    r.skip_prim = -1;
    r.time = 0.0f;
    return r;
}

static inline float kmax3(float a, float b, float c) { return kfmax(a, kfmax(b, c)); }  /* finite values */

/* The bound on t's rounding error of the watertight test (pbrt-v4,
 * Triangle::Intersect, with the shear term bounded by |s| max|z| instead of
 * the scaled max|z|: that bound grows with a triangle's size over the ray's
 * distance to it and rejects real hits on a 1 km floor seen from 1 mm; this
 * one is still rigorous, the term's error is <= gamma_3 |s z|). One
 * expression for float and double: g(n) is gamma_n of the precision. */
#define K_T_ERROR_BOUND(g, fab, mx3, p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z, max_z0, sx, sy, e0, e1, e2, inv_det) \
    (3 * ((g(3)) * mx3(fab(e0), fab(e1), fab(e2)) * mx3(fab(p0z), fab(p1z), fab(p2z)) +                      \
          2 * ((g(2)) * mx3(fab(p0x), fab(p1x), fab(p2x)) * mx3(fab(p0y), fab(p1y), fab(p2y)) +               \
               (g(5)) * (mx3(fab(p0y), fab(p1y), fab(p2y)) + fab(sy) * (max_z0)) * mx3(fab(p0x), fab(p1x), fab(p2x)) + \
               (g(5)) * (mx3(fab(p0x), fab(p1x), fab(p2x)) + fab(sx) * (max_z0)) * mx3(fab(p0y), fab(p1y), fab(p2y))) * \
              mx3(fab(p0z), fab(p1z), fab(p2z)) +                                                              \
          (g(3)) * mx3(fab(p0z), fab(p1z), fab(p2z)) * mx3(fab(e0), fab(e1), fab(e2))) * fab(inv_det))

static inline double gamma_d(int n) {
    const double eps = DBL_EPSILON * 0.5;
    return (n * eps) / (1.0 - n * eps);
}
static inline double kmax3d(double a, double b, double c) { return a > b ? (a > c ? a : c) : (b > c ? b : c); }

/* t of a hit the float test found inside the triangle but could not tell
 * from 0 (|t| within its error bound): the same computation in double,
 * whose bound is ~2^-29 of the float one, so a ray from within ~1e-5 of a
 * 4 x 4 wall still hits it (as Embree does); a spawned ray's own surface
 * lies behind its origin by ~p_error, which double tells apart just as
 * well. The inside decision stays the float one (watertight). */
#if defined(__GNUC__)
__attribute__((noinline, cold))
#endif
static int intersect_t_in_double(const ray_t *r, const float *tri, float tmax, float *t_out) {
    double o[3] = {r->o.x, r->o.y, r->o.z};
    double q[3][3];
    for (int i = 0; i < 3; i++)
        for (int a = 0; a < 3; a++) q[i][a] = (double)tri[3 * i + a] - o[a];
    double sx = r->sx, sy = r->sy, sz = r->sz;
    double p0z = q[0][r->kz], p1z = q[1][r->kz], p2z = q[2][r->kz];
    double p0x = q[0][r->kx] + sx * p0z, p0y = q[0][r->ky] + sy * p0z;
    double p1x = q[1][r->kx] + sx * p1z, p1y = q[1][r->ky] + sy * p1z;
    double p2x = q[2][r->kx] + sx * p2z, p2y = q[2][r->ky] + sy * p2z;
    double e0 = p1x * p2y - p1y * p2x, e1 = p2x * p0y - p2y * p0x, e2 = p0x * p1y - p0y * p1x;
    double det = e0 + e1 + e2;
    if (det == 0.0) return 0;
    double max_z0 = kmax3d(fabs(p0z), fabs(p1z), fabs(p2z));
    p0z *= sz; p1z *= sz; p2z *= sz;
    double inv_det = 1.0 / det;
    double t = (e0 * p0z + e1 * p1z + e2 * p2z) * inv_det;
    double delta_t = K_T_ERROR_BOUND(gamma_d, fabs, kmax3d, p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z,
                                     max_z0, sx, sy, e0, e1, e2, inv_det);
    if (!(t > delta_t)) return 0;
    float tf = (float)t;
    if (!(tf > 0.0f && tf < tmax)) return 0;
    *t_out = tf;
    return 1;
}

/* Watertight ray-triangle intersection: Woop, Benthin & Wald, JCGT 2013, with
 * pbrt-v4's conservative bound on t (Triangle::Intersect), refined in double
 * where it cannot decide. A ray through a shared edge or vertex hits at least
 * one of the triangles sharing it.
 * Returns 1 and fills t, b0..b2 (barycentrics of p0..p2) on a hit in (0, tmax). */
static inline int intersect_triangle(const ray_t *r, const float *tri, float tmax,
                                     float *t_out, float *b_out) {
    vec3 p0 = vsub(v3(tri[0], tri[1], tri[2]), r->o);
    vec3 p1 = vsub(v3(tri[3], tri[4], tri[5]), r->o);
    vec3 p2 = vsub(v3(tri[6], tri[7], tri[8]), r->o);
    float p0x = vget(p0, r->kx), p0y = vget(p0, r->ky), p0z = vget(p0, r->kz);
    float p1x = vget(p1, r->kx), p1y = vget(p1, r->ky), p1z = vget(p1, r->kz);
    float p2x = vget(p2, r->kx), p2y = vget(p2, r->ky), p2z = vget(p2, r->kz);
    p0x += r->sx * p0z; p0y += r->sy * p0z;
    p1x += r->sx * p1z; p1y += r->sy * p1z;
    p2x += r->sx * p2z; p2y += r->sy * p2z;
    float e0 = p1x * p2y - p1y * p2x;
    float e1 = p2x * p0y - p2y * p0x;
    float e2 = p0x * p1y - p0y * p1x;
    if (e0 == 0.0f || e1 == 0.0f || e2 == 0.0f) {
        /* Exactly on an edge in float: decide in double, as the paper does. */
        e0 = (float)((double)p1x * p2y - (double)p1y * p2x);
        e1 = (float)((double)p2x * p0y - (double)p2y * p0x);
        e2 = (float)((double)p0x * p1y - (double)p0y * p1x);
    }
    if ((e0 < 0 || e1 < 0 || e2 < 0) && (e0 > 0 || e1 > 0 || e2 > 0)) return 0;
    float det = e0 + e1 + e2;
    if (det == 0.0f) return 0;
    float max_z0 = kmax3(fabsf(p0z), fabsf(p1z), fabsf(p2z));
    p0z *= r->sz; p1z *= r->sz; p2z *= r->sz;
    float t_scaled = e0 * p0z + e1 * p1z + e2 * p2z;
    if (det < 0 && t_scaled < tmax * det) return 0;
    if (det > 0 && t_scaled > tmax * det) return 0;
    float inv_det = 1.0f / det;
    float t = t_scaled * inv_det;
    /* t within the rounding error of its own computation is not certainly positive. */
    float delta_t = K_T_ERROR_BOUND(gamma_n, fabsf, kmax3, p0x, p0y, p0z, p1x, p1y, p1z, p2x, p2y, p2z,
                                    max_z0, r->sx, r->sy, e0, e1, e2, inv_det);
    if (t < -delta_t) return 0;
    if (t <= delta_t && !intersect_t_in_double(r, tri, tmax, &t)) return 0;
    *t_out = t;
    b_out[0] = e0 * inv_det;
    b_out[1] = e1 * inv_det;
    b_out[2] = e2 * inv_det;
    return 1;
}

/* nextafterf(v, +-INFINITY) without libm's call (pbrt-v4, NextFloatUp and
 * NextFloatDown): one step of the bit pattern. Every spawned ray takes
 * three, so the libm call is worth avoiding. Infinities
 * and NaN come back unchanged, as from nextafterf. */
static inline float next_float_up(float v) {
    if (!(v < INFINITY)) return v;
    if (v == 0.0f) v = 0.0f;  /* -0 steps up to the smallest positive number, as +0 */
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    bits = v >= 0.0f ? bits + 1u : bits - 1u;
    memcpy(&v, &bits, sizeof v);
    return v;
}
static inline float next_float_down(float v) {
    if (!(v > -INFINITY)) return v;
    if (v == 0.0f) v = -0.0f;  /* +0 steps down to the smallest negative number, as -0 */
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    bits = v > 0.0f ? bits - 1u : bits + 1u;
    memcpy(&v, &bits, sizeof v);
    return v;
}

/* Spawn point off a surface: move the hit point along the geometric normal by
 * the bound of its own rounding error, then one more ulp away (pbrt-v4,
 * OffsetRayOrigin). The offset scales with the coordinates, so scenes at
 * 1e-4 and at 1e5 get neither acne nor leaks. */
static inline vec3 offset_ray_origin(vec3 p, vec3 p_error, vec3 ng, vec3 w) {
    float d = vdot(v3(fabsf(ng.x), fabsf(ng.y), fabsf(ng.z)), p_error);
    vec3 offset = vscale(ng, d);
    if (vdot(w, ng) < 0.0f) offset = vneg(offset);
    vec3 po = vadd(p, offset);
    po.x = offset.x > 0 ? next_float_up(po.x) : (offset.x < 0 ? next_float_down(po.x) : po.x);
    po.y = offset.y > 0 ? next_float_up(po.y) : (offset.y < 0 ? next_float_down(po.y) : po.y);
    po.z = offset.z > 0 ? next_float_up(po.z) : (offset.z < 0 ? next_float_down(po.z) : po.z);
    return po;
}

/* Shadow rays stop this fraction short of the light sample (pbrt-v4's
 * ShadowEpsilon), so the emitter itself never occludes its own sample. */
#define K_SHADOW_EPSILON 0.0001f

#endif
