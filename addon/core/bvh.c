/* Binned SAH BVH (Wald, "On fast Construction of SAH-based Bounding Volume
 * Hierarchies", RT 2007) and its traversal. */
#include "bvh.h"

#include <stdlib.h>

#define BVH_BINS 16
#define BVH_MAX_LEAF 8
#define BVH_MAX_SAH_DEPTH 48     /* past it, split at the object median: bounded depth */
#define BVH_STACK 128
#define BVH_TRAVERSAL_COST 1.0f  /* relative to one triangle test */

typedef struct { vec3 lo, hi; } aabb;

static inline aabb aabb_empty(void) {
    aabb b = {v3(INFINITY, INFINITY, INFINITY), v3(-INFINITY, -INFINITY, -INFINITY)};
    return b;
}
static inline void aabb_grow(aabb *b, vec3 p) { b->lo = vmin(b->lo, p); b->hi = vmax(b->hi, p); }
static inline void aabb_merge(aabb *b, const aabb *o) { b->lo = vmin(b->lo, o->lo); b->hi = vmax(b->hi, o->hi); }
static inline float aabb_area(const aabb *b) {
    vec3 e = vsub(b->hi, b->lo);
    if (e.x < 0) return 0.0f;
    return 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x);
}

typedef struct {
    const aabb *boxes;
    const vec3 *centroids;
    int32_t *idx;
    bvh_node *nodes;
    int32_t node_count;
} builder;

static void make_leaf(bvh_node *node, int32_t start, int32_t count) {
    node->offset = start;
    node->count = count;
}

/* Nodes are numbered in depth-first order as they are visited, so an
 * interior node's left child is always the next node in memory. */
static int32_t build_node(builder *bd, int32_t start, int32_t end, int depth) {
    int32_t node_i = bd->node_count++;
    bvh_node *node = &bd->nodes[node_i];
    aabb bounds = aabb_empty(), cbounds = aabb_empty();
    for (int32_t i = start; i < end; i++) {
        aabb_merge(&bounds, &bd->boxes[bd->idx[i]]);
        aabb_grow(&cbounds, bd->centroids[bd->idx[i]]);
    }
    node->bmin[0] = bounds.lo.x; node->bmin[1] = bounds.lo.y; node->bmin[2] = bounds.lo.z;
    node->bmax[0] = bounds.hi.x; node->bmax[1] = bounds.hi.y; node->bmax[2] = bounds.hi.z;
    int32_t n = end - start;
    if (n <= 2) { make_leaf(node, start, n); return node_i; }

    vec3 ext = vsub(cbounds.hi, cbounds.lo);
    int axis = ext.x > ext.y ? (ext.x > ext.z ? 0 : 2) : (ext.y > ext.z ? 1 : 2);
    float extent = vget(ext, axis);
    int32_t mid;
    if (!(extent > 0.0f)) {
        /* All centroids coincide: no plane separates them. */
        if (n <= BVH_MAX_LEAF) { make_leaf(node, start, n); return node_i; }
        mid = start + n / 2;
    } else if (depth >= BVH_MAX_SAH_DEPTH) {
        /* Object median along the widest axis: partial sort by nth-element is
         * overkill here; a centroid-midpoint split keeps depth bounded enough. */
        float split = vget(cbounds.lo, axis) + 0.5f * extent;
        int32_t i = start, j = end - 1;
        while (i <= j) {
            if (vget(bd->centroids[bd->idx[i]], axis) < split) i++;
            else { int32_t tmp = bd->idx[i]; bd->idx[i] = bd->idx[j]; bd->idx[j] = tmp; j--; }
        }
        mid = i;
        if (mid == start || mid == end) mid = start + n / 2;
    } else {
        /* Binned SAH over the three axes. */
        float best_cost = INFINITY;
        int best_axis = -1, best_bin = -1;
        for (int a = 0; a < 3; a++) {
            float lo = vget(cbounds.lo, a), ea = vget(ext, a);
            if (!(ea > 0.0f)) continue;
            float scale = BVH_BINS / ea;
            aabb bins[BVH_BINS];
            int32_t counts[BVH_BINS] = {0};
            for (int b = 0; b < BVH_BINS; b++) bins[b] = aabb_empty();
            for (int32_t i = start; i < end; i++) {
                int b = (int)((vget(bd->centroids[bd->idx[i]], a) - lo) * scale);
                if (b >= BVH_BINS) b = BVH_BINS - 1;
                if (b < 0) b = 0;
                counts[b]++;
                aabb_merge(&bins[b], &bd->boxes[bd->idx[i]]);
            }
            float right_area[BVH_BINS];
            int32_t right_count[BVH_BINS];
            aabb acc = aabb_empty();
            int32_t c = 0;
            for (int b = BVH_BINS - 1; b > 0; b--) {
                aabb_merge(&acc, &bins[b]);
                c += counts[b];
                right_area[b] = aabb_area(&acc);
                right_count[b] = c;
            }
            acc = aabb_empty();
            c = 0;
            for (int b = 0; b < BVH_BINS - 1; b++) {
                aabb_merge(&acc, &bins[b]);
                c += counts[b];
                if (c == 0 || right_count[b + 1] == 0) continue;
                float cost = aabb_area(&acc) * c + right_area[b + 1] * right_count[b + 1];
                if (cost < best_cost) { best_cost = cost; best_axis = a; best_bin = b; }
            }
        }
        float leaf_cost = (float)n;
        float area = aabb_area(&bounds);
        float split_cost = BVH_TRAVERSAL_COST + (area > 0.0f ? best_cost / area : INFINITY);
        if (best_axis < 0 || (split_cost >= leaf_cost && n <= BVH_MAX_LEAF)) {
            if (n <= BVH_MAX_LEAF) { make_leaf(node, start, n); return node_i; }
            mid = start + n / 2;
        } else {
            axis = best_axis;
            float lo = vget(cbounds.lo, axis), scale = BVH_BINS / vget(ext, axis);
            int32_t i = start, j = end - 1;
            while (i <= j) {
                int b = (int)((vget(bd->centroids[bd->idx[i]], axis) - lo) * scale);
                if (b >= BVH_BINS) b = BVH_BINS - 1;
                if (b <= best_bin) i++;
                else { int32_t tmp = bd->idx[i]; bd->idx[i] = bd->idx[j]; bd->idx[j] = tmp; j--; }
            }
            mid = i;
            if (mid == start || mid == end) mid = start + n / 2;
        }
    }
    build_node(bd, start, mid, depth + 1);
    int32_t right = build_node(bd, mid, end, depth + 1);
    node = &bd->nodes[node_i];
    node->count = -(axis + 1);
    node->offset = right;
    return node_i;
}

int bvh_build(bvh_t *bvh, const float *verts, int32_t tri_count) {
    bvh->nodes = NULL; bvh->node_count = 0;
    bvh->tri_verts = NULL; bvh->tri_index = NULL; bvh->tri_count = tri_count;
    if (tri_count <= 0) return 0;
    aabb *boxes = malloc(sizeof(aabb) * (size_t)tri_count);
    vec3 *cent = malloc(sizeof(vec3) * (size_t)tri_count);
    int32_t *idx = malloc(sizeof(int32_t) * (size_t)tri_count);
    bvh_node *nodes = malloc(sizeof(bvh_node) * (size_t)(2 * tri_count));
    float *tv = malloc(sizeof(float) * 9 * (size_t)tri_count);
    if (!boxes || !cent || !idx || !nodes || !tv) {
        free(boxes); free(cent); free(idx); free(nodes); free(tv);
        return -1;
    }
    for (int32_t i = 0; i < tri_count; i++) {
        const float *t = verts + 9 * (size_t)i;
        aabb b = aabb_empty();
        aabb_grow(&b, v3(t[0], t[1], t[2]));
        aabb_grow(&b, v3(t[3], t[4], t[5]));
        aabb_grow(&b, v3(t[6], t[7], t[8]));
        boxes[i] = b;
        cent[i] = vscale(vadd(b.lo, b.hi), 0.5f);
        idx[i] = i;
    }
    builder bd = {boxes, cent, idx, nodes, 0};
    build_node(&bd, 0, tri_count, 0);
    for (int32_t i = 0; i < tri_count; i++)
        memcpy(tv + 9 * (size_t)i, verts + 9 * (size_t)idx[i], 9 * sizeof(float));
    free(boxes);
    free(cent);
    bvh_node *shrunk = realloc(nodes, sizeof(bvh_node) * (size_t)bd.node_count);
    bvh->nodes = shrunk ? shrunk : nodes;
    bvh->node_count = bd.node_count;
    bvh->tri_verts = tv;
    bvh->tri_index = idx;
    return 0;
}

void bvh_free(bvh_t *bvh) {
    free(bvh->nodes);
    free(bvh->tri_verts);
    free(bvh->tri_index);
    bvh->nodes = NULL; bvh->tri_verts = NULL; bvh->tri_index = NULL;
    bvh->node_count = 0; bvh->tri_count = 0;
}

/* Slab test with every far distance widened by 1 + 2 gamma_3, so rounding
 * never culls a box the triangle test would hit, even at a box's corner
 * (pbrt-v4, Bounds3::IntersectP). */
static inline int slab(const bvh_node *n, const ray_t *r, float tmax, float *tnear) {
    float t0 = 0.0f, t1 = tmax;
    for (int a = 0; a < 3; a++) {
        float o = vget(r->o, a), inv = vget(r->inv_d, a);
        float tn = (n->bmin[a] - o) * inv;
        float tf = (n->bmax[a] - o) * inv;
        if (tn > tf) { float tmp = tn; tn = tf; tf = tmp; }
        tf *= 1.0f + 2.0f * gamma_n(3);
        /* NaN from 0 * inf (origin on a slab of a flat box) keeps the old value. */
        t0 = tn > t0 ? tn : t0;
        t1 = tf < t1 ? tf : t1;
        if (t0 > t1) return 0;
    }
    *tnear = t0;
    return 1;
}

int bvh_intersect(const bvh_t *bvh, const ray_t *ray, float tmax, hit_t *hit) {
    hit->prim = -1;
    hit->t = tmax;
    if (bvh->node_count == 0) return 0;
    int32_t stack[BVH_STACK];
    int sp = 0;
    int32_t ni = 0;
    float tnear;
    if (!slab(&bvh->nodes[0], ray, tmax, &tnear)) return 0;
    for (;;) {
        const bvh_node *n = &bvh->nodes[ni];
        if (n->count > 0) {
            for (int32_t i = 0; i < n->count; i++) {
                int32_t k = n->offset + i;
                float t, b[3];
                if (intersect_triangle(ray, bvh->tri_verts + 9 * (size_t)k, hit->t, &t, b)) {
                    hit->t = t;
                    hit->b[0] = b[0]; hit->b[1] = b[1]; hit->b[2] = b[2];
                    hit->prim = k;
                }
            }
        } else {
            int32_t c0 = ni + 1, c1 = n->offset;
            float t0, t1;
            int h0 = slab(&bvh->nodes[c0], ray, hit->t, &t0);
            int h1 = slab(&bvh->nodes[c1], ray, hit->t, &t1);
            if (h0 && h1) {
                if (t1 < t0) { int32_t tmp = c0; c0 = c1; c1 = tmp; }
                if (sp < BVH_STACK) stack[sp++] = c1;
                ni = c0;
                continue;
            }
            if (h0) { ni = c0; continue; }
            if (h1) { ni = c1; continue; }
        }
        if (sp == 0) break;
        ni = stack[--sp];
    }
    return hit->prim >= 0;
}

int bvh_occluded(const bvh_t *bvh, const ray_t *ray, float tmax) {
    if (bvh->node_count == 0) return 0;
    int32_t stack[BVH_STACK];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        int32_t ni = stack[--sp];
        const bvh_node *n = &bvh->nodes[ni];
        float tn;
        if (!slab(n, ray, tmax, &tn)) continue;
        if (n->count > 0) {
            for (int32_t i = 0; i < n->count; i++) {
                float t, b[3];
                if (intersect_triangle(ray, bvh->tri_verts + 9 * (size_t)(n->offset + i), tmax, &t, b))
                    return 1;
            }
        } else if (sp + 2 <= BVH_STACK) {
            stack[sp++] = n->offset;
            stack[sp++] = ni + 1;
        }
    }
    return 0;
}
