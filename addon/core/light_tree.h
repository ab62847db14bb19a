/* A light tree for choosing among many lights at a shading point
 * (Estevez & Kulla 2018, "Importance Sampling of Many Lights with Adaptive
 * Tree Splitting", the scheme Cycles' light tree follows since 3.5:
 * scene/light_tree.cpp, kernel/light/tree.h). A binary BVH over the lights'
 * bounds, each node with the lights' total power and a cone bounding their
 * emission (axis, theta_o around it for the normals, theta_e beyond for the
 * emission). At x a node's importance is its power times an orientation
 * bound over its squared distance; the traversal picks a child with
 * probability proportional to it, one child at each level. */
#ifndef KAJIYA_LIGHT_TREE_H
#define KAJIYA_LIGHT_TREE_H

#include <stdint.h>
#include "kmath.h"
#include "rng.h"

/* A walk's pending nodes: one per level at most (the build's depth bound). */
#define LT_STACK 100

typedef struct {
    vec3 centre;           /* of the node's bounding box */
    float r2;              /* its squared half diagonal, floored at 1e-30 */
    vec3 axis;             /* of the orientation cone */
    float cos_o, sin_o;    /* theta_o: the normals' spread around axis (pi: all directions) */
    float cos_e;           /* theta_e: the emission's spread beyond a normal (<= pi/2) */
    float energy;          /* the lights' power */
    int32_t right;         /* inner node: its second child (the first is the next node); leaf: -1 */
    int32_t light;         /* leaf: the light's index in the light set; inner: -1 */
    int32_t parent;        /* -1 for the root */
} light_tree_node_t;

typedef struct {
    light_tree_node_t *nodes;
    int32_t node_count;
    int32_t *leaf_of;      /* per light of the set: its leaf node, -1 if not in the tree (suns) */
    int32_t light_count;   /* of the set */
} light_tree_t;

/* One light's bounds for the build. */
typedef struct {
    vec3 lo, hi;           /* bounding box */
    vec3 centre;           /* and bounding sphere, the leaf's (tighter than the box's) */
    float r2;
    vec3 axis;
    float theta_o, theta_e;
    float energy;
    int32_t light;         /* index in the light set */
} light_tree_prim_t;

/* Builds the tree over prims[0..n) (reordered); light_count sizes leaf_of.
 * 0, or -1 on OOM (the tree is then empty). */
int light_tree_build(light_tree_t *t, light_tree_prim_t *prims, int32_t n, int32_t light_count);
void light_tree_free(light_tree_t *t);

/* Picks a light for x with u in [0, 1) (rng refreshes the number when its
 * bits run low; NULL: never). *prob is the probability of the light among
 * the tree's, exactly what light_tree_prob returns for it; -1 (prob 0) if
 * no light can reach x. */
int32_t light_tree_select(const light_tree_t *t, vec3 x, float u, rng_t *rng, float *prob);
/* The probability that light_tree_select at x picks light li. */
float light_tree_prob(const light_tree_t *t, vec3 x, int32_t li);

/* The leaves whose bounds a ray segment from o along unit d to tmax meets,
 * one at a time (a depth-first walk of the bounds, for the lights a BSDF
 * ray crosses: O(log n) of them instead of every light). */
typedef struct {
    vec3 o, d;
    float tmax;
    int32_t sp;
    int32_t stack[LT_STACK];
} light_tree_ray_t;
void light_tree_ray_begin(const light_tree_t *t, vec3 o, vec3 d, float tmax, light_tree_ray_t *r);
/* The next such leaf's light, or -1 when there are no more. */
int32_t light_tree_ray_next(const light_tree_t *t, light_tree_ray_t *r);

#endif
