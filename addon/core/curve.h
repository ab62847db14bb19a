/* Hair as a primitive: strands of keys (position and radius) swept by the
 * uniform Catmull-Rom spline through them, as Cycles' curves (end keys
 * doubled, the radius on the same basis), in Cycles' two shapes (Render >
 * Curves > Shape): round tubes ("3D Curves", open at the ends) and flat
 * ribbons facing the ray. Each segment (two keys) is a cubic Bezier; a
 * wide BVH over the segments' boxes (bvh_build's, with bvh_traverse)
 * finds them. A curves object is an instance mesh (instance.h) whose
 * inst_mesh_t.curves is set; triangle meshes never run this code. */
#ifndef KAJIYA_CURVE_H
#define KAJIYA_CURVE_H

#include <stdint.h>

#include "bvh.h"

enum { CURVE_THICK = 0, CURVE_RIBBON = 1 };
/* Errors of curve_geom_build besides 0, -1 (no memory) and BVH_BAD_MATERIAL. */
enum { CURVE_BAD_OFFSETS = -4 };

typedef struct {
    bvh_t bvh;             /* over the segments' boxes; tri_verts freed after the
                              build, tri_index: leaf order -> input segment */
    float *keys;           /* 4 floats a key, object space: x, y, z, radius */
    int32_t *seg_key;      /* per segment (leaf order) its first key */
    int32_t *seg_curve;    /* and its curve */
    int32_t *curve_keys;   /* per curve its first and last key */
    float *curve_random;   /* per curve: Hair Info > Random */
    int32_t seg_count, key_count, curve_count;
    int32_t shape;         /* CURVE_THICK or CURVE_RIBBON */
    vec3 lo, hi;           /* object-space bounds of every segment's surface */
} curve_geom_t;

/* A hit on a curve in hit_t (bvh.h): prim the segment in leaf order, and
 *   b[CURVE_HIT_U]   u along the segment (Cycles' sd->u): in [0, 1] but
 *                    for a hit on a joint's overlap (then a little past),
 *   b[CURVE_HIT_A]   thick: the hit's distance from the axis over the radius
 *                    (1 but for the tessellation below); ribbon: Cycles'
 *                    sd->v in [-1, 1] across the width,
 *   b[CURVE_HIT_PHI] the angle about the tangent (frame_from_normal's) of
 *                    the direction from the axis to the hit (thick) or of
 *                    the ribbon's width (ribbon).
 * curve_hit_geometry rebuilds the point and normals from these. */
enum { CURVE_HIT_U = 0, CURVE_HIT_A = 1, CURVE_HIT_PHI = 2 };

/* keys: 4 floats a key (x, y, z, radius; a negative radius is 0); curve c
 * has keys [offsets[c], offsets[c + 1]); its material curve_material[c] in
 * [0, nm); random: per curve or NULL (0). Curves of fewer than 2 keys have
 * no segment; a curve with a non-finite key is dropped and counted in
 * *dropped. *seg_material gets each segment's material in leaf order
 * (malloc'd, the caller's). 0, -1 (no memory), BVH_BAD_MATERIAL (*bad the
 * curve), CURVE_BAD_OFFSETS. */
int curve_geom_build(curve_geom_t *g, const float *keys, int32_t nkeys, const int32_t *offsets, int32_t ncurves,
                     const int32_t *curve_material, int32_t nm, const float *random, int32_t shape,
                     int32_t **seg_material, int64_t *dropped, int32_t *bad);
void curve_geom_free(curve_geom_t *g);
int64_t curve_geom_bytes(const curve_geom_t *g);

/* Closest hit in (0, hit->t) of an object-space ray (its direction need not
 * be unit): replaces *hit's t, prim and b on a hit and returns 1. */
int curve_intersect(const curve_geom_t *g, const ray_t *ray, hit_t *hit);
int curve_occluded(const curve_geom_t *g, const ray_t *ray, float tmax);

/* Object space at a hit: the point and a bound on its error, the unit
 * geometric normal (thick: radial; ribbon: the ribbon's, facing the ray
 * that hit it), the shading normal as Cycles' curve_shader_setup gives it
 * (thick: radial; ribbon: bent across the width to a round tube's) and the
 * unit tangent along the curve (Cycles' dPdu, normalised). */
void curve_hit_geometry(const curve_geom_t *g, const hit_t *hit, vec3 *p, vec3 *p_error, vec3 *ng, vec3 *ns,
                        vec3 *tangent);

/* Cycles' h of the Principled Hair BSDF (bsdf_hair_chiang_setup): the
 * signed offset across the width seen from wi, in [-1, 1], -dot(N, Y) with
 * Y = normalize(cross(tangent, wi)) (a ribbon's: -v). */
static inline float curve_h_of(vec3 ns, vec3 tangent, vec3 wi) {
    vec3 y = vcross(tangent, wi);
    float l = vlen(y);
    if (!(l > 0.0f)) return 0.0f;
    float h = -vdot(ns, y) / l;
    return h < -1.0f ? -1.0f : (h > 1.0f ? 1.0f : h);
}

#endif
