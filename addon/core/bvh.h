/* Bounding volume hierarchy over triangles: a 4- or 8-wide tree built from
 * binned SAH binary splits (bvh_build.c), stack traversal (bvh.c). */
#ifndef KAJIYA_BVH_H
#define KAJIYA_BVH_H

#include <stdint.h>
#include "intersect.h"

/* A 4-wide node, 128 bytes on two 64-byte lines: its children's boxes as
 * structure of arrays (one SSE slab test for all four) and their refs.
 * Slot k: count[k] < 0: an interior node, child[k] its index; count[k] >= 0:
 * a leaf of count[k] triangles from child[k]. An empty slot is a leaf of 0
 * triangles whose box is empty (lo +inf, hi -inf): no ray enters it, and a
 * ray that did would test nothing. */
typedef struct {
    _Alignas(64) float bounds[6][4];  /* lo x, y, z, then hi x, y, z; [axis][slot] */
    int32_t child[4];
    int32_t count[4];
} bvh4_node;

/* The same with eight slots, 256 bytes on four lines, for large trees:
 * eight children halve the levels a ray descends, so half as many loads of
 * a node wait for the one before (Embree's BVH8; Wald et al., "Embree: A
 * Kernel Framework for Efficient CPU Ray Tracing", 2014), which is what a
 * ray's time goes to once the tree is far larger than the caches; in a
 * small tree, which the caches hold, its extra box and triangle tests cost
 * more than they save. */
typedef struct {
    _Alignas(64) float bounds[6][8];
    int32_t child[8];
    int32_t count[8];
} bvh8_node;

/* Trees of at least this many triangles are 8-wide, with leaves of up to
 * 7 triangles; smaller ones 4-wide, with leaves of up to 4 (bench.py
 * --scaling, ns a ray 8-wide against 4-wide: 1k triangles 1.00, 10k 0.92,
 * 100k 0.85-0.95, 1M 0.90). */
#ifndef BVH8_MIN_TRIS
#define BVH8_MIN_TRIS 8192
#endif

/* Levels no tree of bvh_build exceeds (the root is level 1): the traversal's
 * fixed stack holds this many (bvh_build.c checks the bound). */
#define BVH4_MAX_DEPTH 80

typedef struct {
    int32_t width;         /* 4 or 8 (0: an empty tree, traversed as 4-wide) */
    bvh4_node *nodes;      /* a 4-wide tree's, the root at 0 (64-byte aligned), else NULL */
    bvh8_node *nodes8;     /* an 8-wide tree's, else NULL */
    int32_t node_count;
    int32_t depth;         /* levels of the wide tree (1: the root alone) */
    float bmin[3], bmax[3];/* all triangles' box */
    double sah;            /* the binary tree's SAH cost (bvh_sah_cost) */
    float *tri_verts;      /* 9 floats a triangle, in BVH leaf order */
    int32_t *tri_index;    /* leaf order -> input triangle index; the scene
                              permutes its per-triangle data by it once */
    int32_t tri_count;
    /* Deformation motion (Cycles' motion triangles, kernel/geom/
     * motion_triangle.h): with motion_steps >= 2, each triangle's corners at
     * that many times spread evenly over the shutter, its steps together
     * (motion_steps x 9 floats a triangle, leaf order), and the tree's boxes
     * bound every step; a ray meets the triangle interpolated linearly
     * between the two steps around its time. 0 and NULL for a still mesh,
     * whose traversal is the same as before. */
    int32_t motion_steps;
    float *motion_verts;
} bvh_t;

typedef struct {
    float t;
    float b[3];
    int32_t prim;          /* triangle in leaf order, -1 on miss */
    int32_t inst;          /* instance hit, -1 for the world mesh (set by scene_intersect,
                              not by bvh_intersect) */
} hit_t;

/* Errors of bvh_build_mesh besides 0 (success) and -1 (no memory). */
enum { BVH_BAD_VERTEX = -2, BVH_BAD_MATERIAL = -3 };

/* A mesh's BVH: vert (nv x 3 floats), tris (nt x 3 vertex indices), each
 * triangle's material index in [0, nm). An out-of-range vertex or material
 * index is an error (the caller's bug; *bad_tri names the triangle, and
 * nothing is built); NaN/Inf and zero-area triangles are bad input, dropped
 * and counted. The kept ones' input indices, in input order, go to keep[0,
 * *kept) (room for nt; NULL: not wanted); tri_index holds input indices. */
int bvh_build_mesh(bvh_t *bvh, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                   const int32_t *tri_mat, int32_t nm, int32_t *keep, int32_t *kept, int64_t *dropped_nonfinite,
                   int64_t *dropped_degenerate, int32_t *bad_tri);
/* As bvh_build_mesh, for a mesh whose vertices move: motion_vert holds
 * steps >= 2 copies of the nv vertices (steps x nv x 3 floats), at the
 * shutter's steps; vert is the frame's shape (kept in tri_verts). A
 * triangle not finite at some step is dropped as non-finite; one of zero
 * area in the frame's shape as degenerate. */
int bvh_build_mesh_motion(bvh_t *bvh, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                          const int32_t *tri_mat, int32_t nm, const float *motion_vert, int32_t steps,
                          int32_t *keep, int32_t *kept, int64_t *dropped_nonfinite, int64_t *dropped_degenerate,
                          int32_t *bad_tri);
/* The same over triangles known to be good, 9 floats each (their corners).
 * Returns 0 on success, -1 on allocation failure. */
int bvh_build(bvh_t *bvh, const float *verts, int32_t tri_count);
/* bvh_build on one thread: the same tree, for the tests to compare. */
int bvh_build_serial(bvh_t *bvh, const float *verts, int32_t tri_count);
void bvh_free(bvh_t *bvh);
/* The tree's SAH cost relative to the root's box (a quality measure for
 * benchmarks): 1 per node visited, 1 per triangle tested, of the binary
 * splits the build made (which its wide nodes group). */
double bvh_sah_cost(const bvh_t *bvh);
/* The same of the wide tree: 1 per node visited (its box tests). */
double bvh_sah_cost_wide(const bvh_t *bvh);
/* n values at each of steps >= 2 evenly spaced times (steps x n floats)
 * interpolated linearly at time in [0, 1] between the two around it, as
 * Cycles' motion_triangle_verts_for_step and its lerp: (1 - f) a + f b, so
 * a step's time gives the step exactly and a vertex shared by two
 * triangles lands on the same point in both (the watertight test stays
 * watertight). */
static inline void motion_lerp(const float *v, int32_t steps, int32_t n, float time, float *out) {
    float x = (time > 0.0f ? (time < 1.0f ? time : 1.0f) : 0.0f) * (float)(steps - 1);
    int32_t k = (int32_t)x;
    if (k > steps - 2) k = steps - 2;
    float f = x - (float)k, g = 1.0f - f;
    const float *a = v + (size_t)n * k, *b = a + n;
    for (int32_t i = 0; i < n; i++) out[i] = g * a[i] + f * b[i];
}

/* Triangle prim's corners (9 floats) at time: tri_verts' for a still mesh,
 * else interpolated into buf. */
static inline const float *bvh_triangle_at(const bvh_t *bvh, int32_t prim, float time, float buf[9]) {
    if (bvh->motion_steps < 2) return bvh->tri_verts + 9 * (size_t)prim;
    motion_lerp(bvh->motion_verts + 9 * (size_t)bvh->motion_steps * (size_t)prim, bvh->motion_steps, 9, time, buf);
    return buf;
}

/* The bytes of the tree's nodes. */
static inline int64_t bvh_node_bytes(const bvh_t *bvh) {
    return (int64_t)bvh->node_count * (int64_t)(bvh->width == 8 ? sizeof(bvh8_node) : sizeof(bvh4_node));
}

/* Closest hit in (0, tmax). */
int bvh_intersect(const bvh_t *bvh, const ray_t *ray, float tmax, hit_t *hit);
/* Any hit in (0, tmax): shadow rays. */
int bvh_occluded(const bvh_t *bvh, const ray_t *ray, float tmax);
/* A leaf's test for bvh_traverse: primitives [first, first + count) in leaf
 * order; lowers *tmax to a closer hit's and returns 1 then. */
typedef int (*bvh_leaf_fn)(const void *ctx, const ray_t *ray, int32_t first, int32_t count, float *tmax);
/* Closest (any = 0) or any hit in (0, tmax) of a tree over other primitives. */
int bvh_traverse(const bvh_t *bvh, const ray_t *ray, float tmax, bvh_leaf_fn leaf, const void *ctx, int any);

#endif
