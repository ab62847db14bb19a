/* Instancing: meshes stored once in object space, each with its own
 * bottom-level BVH, placed by instances (a 3x4 object-to-world transform)
 * under a top-level BVH over the instances' world bounds, as Cycles and
 * pbrt-v4 (TransformedPrimitive, BVHAggregate of instances) do. A scene
 * without instances has none of it: instance_set_t stays zeroed and the
 * scene traverses its world-space BVH alone. */
#ifndef KAJIYA_INSTANCE_H
#define KAJIYA_INSTANCE_H

#include <stdint.h>

#include "bvh.h"
#include "curve.h"
#include "motion.h"

typedef struct {
    bvh_t bvh;             /* object space */
    int32_t *tri_material; /* per triangle in leaf order, as the scene's own */
    float *normals;        /* 9 floats a triangle, or NULL if the mesh is flat */
    float *uvs;            /* 6 floats a triangle, or NULL */
    float *tangents;       /* 12 floats a triangle (scene.h's layout), or NULL */
    float *motion_normals; /* a deforming mesh's (bvh.motion_steps) corner normals at
                              each step, its steps together as bvh.motion_verts, or NULL */
    vec3 lo, hi;           /* object-space bounds of the kept triangles (not read from
                              the BVH's nodes, whose layout is bvh.c's business) */
    /* A curves object's segments (curve.h) instead of triangles, or NULL;
     * then tri_material is per segment (leaf order), bvh is empty and
     * normals, uvs and tangents are NULL. */
    curve_geom_t *curves;
} inst_mesh_t;

typedef struct {
    float xfm[12];         /* object to world: rows of a 3x4 matrix */
    float inv[12];         /* world to object, inverted in double */
    int32_t mesh;
    int32_t source;        /* index in the caller's instance list */
} instance_t;

/* A top-level node of a binary tree (leaf: count > 0 instances from
 * offset; interior: left child follows, right at offset). */
typedef struct {
    float bmin[3];
    int32_t offset;
    float bmax[3];
    int32_t count;
} tlas_node;

typedef struct {
    inst_mesh_t *meshes;
    int32_t mesh_count;
    instance_t *instances; /* in top-level leaf order */
    int32_t count;
    tlas_node *nodes;
    int32_t node_count;
    int64_t dropped;       /* non-finite or singular transforms */
    /* Transform motion (motion.h), only for instances given steps: */
    struct instance_motion {
        int32_t inst;      /* its index in instances */
        int32_t steps;     /* >= 2 */
        int64_t first;     /* its first step in motion_steps */
    } *motion;
    int32_t motion_count;
    motion_xfm_t *motion_steps;
    int32_t *motion_of;    /* by instance: its index in motion, or -1 */
    /* Deformation motion (bvh.h's motion_verts): how many instances are of
     * deforming meshes, and the shutter time their rays meet them at (the
     * path's, set on the integrator's per-path copy). */
    int32_t deforming;
    float time;
} instance_set_t;

/* Validates one mesh as the scene does its world triangles
 * (bvh_build_mesh: its errors BVH_BAD_VERTEX and BVH_BAD_MATERIAL besides
 * 0, success, and -1, out of memory), then builds its BVH. */
int inst_mesh_build(inst_mesh_t *g, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                    const int32_t *tri_mat, int32_t nm, const float *normals, const float *uvs,
                    const float *tangents, int64_t *dropped_nonfinite, int64_t *dropped_degenerate,
                    int64_t *dropped_tangents, int32_t *bad_tri);
/* Copies triangle src's 12 tangent floats to dst, zeroed (no tangent) if
 * any is not finite; returns 1 then. */
static inline int copy_tangents(float *dst, const float *src) {
    int bad = 0;
    for (int c = 0; c < 12; c++) bad |= !isfinite(src[c]);
    for (int c = 0; c < 12; c++) dst[c] = bad ? 0.0f : src[c];
    return bad;
}
/* As inst_mesh_build, for a deforming mesh: steps >= 2 copies of its nv
 * vertices at the shutter's steps (steps x nv x 3 floats, bvh_build_mesh_
 * motion) and, if normals is given, of its corner normals (steps x nt x 9
 * floats; NULL: the frame's normals at every time). */
int inst_mesh_build_motion(inst_mesh_t *g, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                           const int32_t *tri_mat, int32_t nm, const float *normals, const float *uvs,
                           const float *tangents, const float *motion_vert, const float *motion_normals,
                           int32_t steps, int64_t *dropped_nonfinite, int64_t *dropped_degenerate,
                           int64_t *dropped_tangents, int32_t *bad_tri);
/* The shading normals' 9 floats of triangle prim at time: the frame's, or
 * a deforming mesh's interpolated into buf; NULL if the mesh has none. */
static inline const float *inst_mesh_normals_at(const inst_mesh_t *g, int32_t prim, float time, float buf[9]) {
    if (g->motion_normals) {
        motion_lerp(g->motion_normals + 9 * (size_t)g->bvh.motion_steps * (size_t)prim, g->bvh.motion_steps, 9, time,
                    buf);
        return buf;
    }
    return g->normals ? g->normals + 9 * (size_t)prim : NULL;
}
void inst_mesh_free(inst_mesh_t *g);
/* A curves mesh (curve_geom_build's arguments and errors). */
int inst_mesh_build_curves(inst_mesh_t *g, const float *keys, int32_t nkeys, const int32_t *offsets, int32_t ncurves,
                           const int32_t *curve_material, int32_t nm, const float *random, int32_t shape,
                           int64_t *dropped, int32_t *bad);

/* Places n instances (mesh index, 12 floats each) of the already built
 * meshes and builds the top level. Instances of empty meshes are skipped,
 * non-finite or singular transforms dropped and counted. -1 on OOM. */
int instance_set_build(instance_set_t *s, const int32_t *mesh, const float *xfm, int32_t n);
/* As instance_set_build, where instance i with steps[i] >= 2 moves: its
 * transforms at the shutter's steps follow in motion_xfm (12 floats a step,
 * the instances' steps in order), its top-level box bounds its whole sweep.
 * Moving instances whose steps are not finite or singular are dropped. */
int instance_set_build_motion(instance_set_t *s, const int32_t *mesh, const float *xfm, int32_t n,
                              const int32_t *steps, const float *motion_xfm);
/* Writes the moving instances' transforms at time (in [0, 1)) into out, a
 * copy of s->instances; the others are left as they are. */
void instance_motion_apply(const instance_set_t *s, instance_t *out, float time);
/* World point p on instance inst (at the frame's transform) at the
 * shutter's start and end; p itself where the instance does not move. */
void instance_motion_ends(const instance_set_t *s, int32_t inst, vec3 p, vec3 *pre, vec3 *post);
void instance_set_free(instance_set_t *s);
/* World bounds of every instance; returns 0 if there is none. */
int instance_set_bounds(const instance_set_t *s, vec3 *lo, vec3 *hi);
int64_t instance_set_bytes(const instance_set_t *s);

/* Closest instance hit in (0, hit->t): on a hit, replaces *hit (prim in the
 * mesh's leaf order, inst the instance) and returns 1. The object-space ray
 * keeps the world ray's parameter: its direction is not renormalised. */
int instance_intersect(const instance_set_t *s, const ray_t *ray, hit_t *hit);
int instance_occluded(const instance_set_t *s, const ray_t *ray, float tmax);

/* A hit point and its error bound, object space to world. The bound covers
 * the forward transform's rounding (pbrt-v4, Transform::operator()(Point3fi))
 * and, mapped back to world space, the rounding the next ray's origin takes
 * in the inverse transform (pbrt-v4's ApplyInverse), so a ray spawned past it
 * by offset_ray_origin starts outside the surface in object space too. */
vec3 instance_point_to_world(const instance_t *in, vec3 p, vec3 p_error, vec3 *p_error_world);
/* A normal by the inverse transpose, not normalised. */
static inline vec3 instance_normal_to_world(const instance_t *in, vec3 n) {
    const float *m = in->inv;
    return v3(m[0] * n.x + m[4] * n.y + m[8] * n.z, m[1] * n.x + m[5] * n.y + m[9] * n.z,
              m[2] * n.x + m[6] * n.y + m[10] * n.z);
}

/* A direction by the linear part of the transform (pbrt-v4's Transform
 * applied to a Vector3f), and whether the transform mirrors. */
static inline vec3 instance_vector_to_world(const instance_t *in, vec3 v) {
    const float *m = in->xfm;
    return v3(m[0] * v.x + m[1] * v.y + m[2] * v.z, m[4] * v.x + m[5] * v.y + m[6] * v.z,
              m[8] * v.x + m[9] * v.y + m[10] * v.z);
}
static inline int instance_mirrors(const instance_t *in) {
    const float *m = in->xfm;
    float det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                m[2] * (m[4] * m[9] - m[5] * m[8]);
    return det < 0.0f;
}

#endif
