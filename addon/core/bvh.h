/* Bounding volume hierarchy over triangles: binned SAH build, stack traversal. */
#ifndef KAJIYA_BVH_H
#define KAJIYA_BVH_H

#include <stdint.h>
#include "intersect.h"

/* 32 bytes. Leaf: count > 0 prims from `offset`. Interior: count = -(axis+1),
 * the children at `offset` and `offset + 1`, the pair on one 64-byte line
 * (one cache miss for both boxes a traversal step tests). */
typedef struct {
    float bmin[3];
    int32_t offset;
    float bmax[3];
    int32_t count;
} bvh_node;

typedef struct {
    void *node_block;      /* the allocation nodes lives in (its alignment) */
    bvh_node *nodes;
    int32_t node_count;
    float *tri_verts;      /* 9 floats a triangle, in BVH leaf order */
    int32_t *tri_index;    /* leaf order -> input triangle index; the scene
                              permutes its per-triangle data by it once */
    int32_t tri_count;
} bvh_t;

typedef struct {
    float t;
    float b[3];
    int32_t prim;          /* triangle in leaf order, -1 on miss */
    int32_t inst;          /* instance hit, -1 for the world mesh (set by scene_intersect,
                              not by bvh_intersect) */
} hit_t;

/* verts: 9 floats per triangle (already validated finite and non-degenerate).
 * Returns 0 on success, -1 on allocation failure. */
int bvh_build(bvh_t *bvh, const float *verts, int32_t tri_count);
void bvh_free(bvh_t *bvh);
/* The tree's SAH cost relative to the root's box (a quality measure for
 * benchmarks): 1 per node visited, 1 per triangle tested. */
double bvh_sah_cost(const bvh_t *bvh);
/* Closest hit in (0, tmax). */
int bvh_intersect(const bvh_t *bvh, const ray_t *ray, float tmax, hit_t *hit);
/* Any hit in (0, tmax): shadow rays. */
int bvh_occluded(const bvh_t *bvh, const ray_t *ray, float tmax);

#endif
