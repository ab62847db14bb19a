/* The wide BVH's traversal: closest hit and any hit, SSE slab tests of a
 * node's slots four at a time, a leaf's triangles screened four at a time.
 * The traversals of each width are bvh_wide.h's, included once for 4-wide
 * and once for 8-wide trees. The tree is built in bvh_build.c. */
#include "bvh.h"
#include "simd4.h"

#include <float.h>

/* Slab test of a node's boxes, with every far distance widened by
 * 1 + 2 gamma_3, so rounding never culls a box the triangle test would hit,
 * even at a box's corner (pbrt-v4, Bounds3::IntersectP). The near plane of
 * each axis is chosen by the sign of the inverse direction once per ray
 * (Williams et al., "An Efficient and Robust Ray-Box Intersection
 * Algorithm", JGT 2005): here as the row of the node's bounds to load. NaN
 * from 0 * inf (the origin on a slab plane of a direction's zero component)
 * leaves that axis out; max and min keep their second operand on NaN, as
 * the running t0 and t1 are. The four lanes give exactly what one box's
 * test gave: t0 = max(0, tn x, y, z), t1 = min(tmax, tf x, y, z). */
typedef struct {
    f4 ox, oy, oz, ix, iy, iz;  /* splat */
    int nx, ny, nz, fx, fy, fz; /* the near and far planes' rows, as float offsets in a node */
} slab_ray;

static const float k_slab_widen = 1.0f + 2.0f * (3 * (FLT_EPSILON * 0.5f)) / (1.0f - 3 * (FLT_EPSILON * 0.5f));

/* The watertight test (intersect_triangle) of min(count, 4) triangles at tv,
 * one a lane, with the same float operations in the same order (subtract,
 * shear, edge products, det, t_scaled, 1 / det, t, the error bound, the
 * barycentrics; each rounded as there), so a lane's t and barycentrics are
 * the scalar test's bit for bit. Bit j of hit: triangle j is hit before
 * tmax with t beyond its error bound, at res's t[j], b*[j]; its ts[j] and
 * det[j] let a smaller tmax be checked as the scalar test would (ts beyond
 * tmax det). Bit j of slow: a lane only the scalar test decides (an edge
 * function 0, which it recomputes in double, or t within its error bound,
 * which it refines in double). A lane in neither is a miss at tmax and at
 * every smaller tmax. count >= 1. Off where the compiler may fuse the
 * scalar test's multiply-adds (FMA enabled): the two would then round
 * differently. */
#if defined(BVH_SSE) && !defined(__FMA__)
#define BVH_TRI4 1
typedef struct {
    _Alignas(16) float t[4];
    float b0[4], b1[4], b2[4], ts[4], det[4];
} tri4_result;

/* Returns hit | slow << 4; res is written where hit is not 0. */
static inline unsigned tri4_test(const ray_t *r, const float *tv, int32_t count, float tmax, tri4_result *res) {
    const __m128 o = _mm_set_ps(0.0f, r->o.z, r->o.y, r->o.x);
    __m128 v[3][4];  /* [vertex][lane]: x, y, z, - of the vertex minus the origin */
    for (int j = 0; j < 4; j++) {
        const float *t = tv + 9 * (size_t)(j < count ? j : count - 1);
        __m128 c = _mm_loadu_ps(t + 5);  /* t5..t8: never past the triangle's end */
        v[0][j] = _mm_sub_ps(_mm_loadu_ps(t), o);
        v[1][j] = _mm_sub_ps(_mm_loadu_ps(t + 3), o);
        v[2][j] = _mm_sub_ps(_mm_shuffle_ps(c, c, _MM_SHUFFLE(0, 3, 2, 1)), o);
    }
    for (int i = 0; i < 3; i++) _MM_TRANSPOSE4_PS(v[i][0], v[i][1], v[i][2], v[i][3]);  /* now [vertex][axis] */
    const __m128 sx = _mm_set1_ps(r->sx), sy = _mm_set1_ps(r->sy), sz = _mm_set1_ps(r->sz);
    const __m128 abs_mask = _mm_castsi128_ps(_mm_set1_epi32(0x7fffffff));
    __m128 px[3], py[3], pz[3];
    for (int i = 0; i < 3; i++) {
        __m128 z = v[i][r->kz];
        px[i] = _mm_add_ps(v[i][r->kx], _mm_mul_ps(sx, z));
        py[i] = _mm_add_ps(v[i][r->ky], _mm_mul_ps(sy, z));
        pz[i] = z;
    }
    __m128 e0 = _mm_sub_ps(_mm_mul_ps(px[1], py[2]), _mm_mul_ps(py[1], px[2]));
    __m128 e1 = _mm_sub_ps(_mm_mul_ps(px[2], py[0]), _mm_mul_ps(py[2], px[0]));
    __m128 e2 = _mm_sub_ps(_mm_mul_ps(px[0], py[1]), _mm_mul_ps(py[0], px[1]));
    const __m128 zero = _mm_setzero_ps();
    __m128 any_zero = _mm_or_ps(_mm_or_ps(_mm_cmpeq_ps(e0, zero), _mm_cmpeq_ps(e1, zero)), _mm_cmpeq_ps(e2, zero));
    __m128 any_neg = _mm_or_ps(_mm_or_ps(_mm_cmplt_ps(e0, zero), _mm_cmplt_ps(e1, zero)), _mm_cmplt_ps(e2, zero));
    __m128 any_pos = _mm_or_ps(_mm_or_ps(_mm_cmpgt_ps(e0, zero), _mm_cmpgt_ps(e1, zero)), _mm_cmpgt_ps(e2, zero));
    __m128 det = _mm_add_ps(_mm_add_ps(e0, e1), e2);
    __m128 max_z0 = _mm_max_ps(_mm_and_ps(pz[0], abs_mask), _mm_max_ps(_mm_and_ps(pz[1], abs_mask), _mm_and_ps(pz[2], abs_mask)));
    for (int i = 0; i < 3; i++) pz[i] = _mm_mul_ps(pz[i], sz);
    __m128 ts = _mm_add_ps(_mm_add_ps(_mm_mul_ps(e0, pz[0]), _mm_mul_ps(e1, pz[1])), _mm_mul_ps(e2, pz[2]));
    __m128 tmax_det = _mm_mul_ps(_mm_set1_ps(tmax), det);
    __m128 beyond = _mm_or_ps(_mm_and_ps(_mm_cmplt_ps(det, zero), _mm_cmplt_ps(ts, tmax_det)),
                              _mm_and_ps(_mm_cmpgt_ps(det, zero), _mm_cmpgt_ps(ts, tmax_det)));
    __m128 miss = _mm_or_ps(_mm_and_ps(any_neg, any_pos), _mm_or_ps(_mm_cmpeq_ps(det, zero), beyond));
    unsigned lanes = (1u << (count < 4 ? count : 4)) - 1u;
    unsigned zero_edge = (unsigned)_mm_movemask_ps(any_zero) & lanes;
    unsigned inside = ~(unsigned)_mm_movemask_ps(_mm_or_ps(any_zero, miss)) & lanes;
    if (!inside) return zero_edge << 4;
    __m128 inv_det = _mm_div_ps(_mm_set1_ps(1.0f), det);
    __m128 t = _mm_mul_ps(ts, inv_det);
    /* K_T_ERROR_BOUND, term by term in its order of operations. */
#define MAX3(a, b, c) _mm_max_ps(_mm_and_ps(a, abs_mask), _mm_max_ps(_mm_and_ps(b, abs_mask), _mm_and_ps(c, abs_mask)))
    __m128 mx = MAX3(px[0], px[1], px[2]), my = MAX3(py[0], py[1], py[2]);
    __m128 mz = MAX3(pz[0], pz[1], pz[2]), me = MAX3(e0, e1, e2);
#undef MAX3
    const __m128 g2 = _mm_set1_ps(gamma_n(2)), g3 = _mm_set1_ps(gamma_n(3)), g5 = _mm_set1_ps(gamma_n(5));
    const __m128 asx = _mm_set1_ps(fabsf(r->sx)), asy = _mm_set1_ps(fabsf(r->sy));
    __m128 shear = _mm_add_ps(_mm_add_ps(_mm_mul_ps(_mm_mul_ps(g2, mx), my),
                                         _mm_mul_ps(_mm_mul_ps(g5, _mm_add_ps(my, _mm_mul_ps(asy, max_z0))), mx)),
                              _mm_mul_ps(_mm_mul_ps(g5, _mm_add_ps(mx, _mm_mul_ps(asx, max_z0))), my));
    __m128 sum = _mm_add_ps(_mm_add_ps(_mm_mul_ps(_mm_mul_ps(g3, me), mz), _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(2.0f), shear), mz)),
                            _mm_mul_ps(_mm_mul_ps(g3, mz), me));
    __m128 delta_t = _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(3.0f), sum), _mm_and_ps(inv_det, abs_mask));
    /* t < -delta_t: behind (a miss); t <= delta_t: the scalar test's double refinement. */
    unsigned behind = (unsigned)_mm_movemask_ps(_mm_cmplt_ps(t, _mm_sub_ps(zero, delta_t)));
    unsigned near0 = (unsigned)_mm_movemask_ps(_mm_cmple_ps(t, delta_t));
    unsigned slow = zero_edge | (inside & ~behind & near0), hit = inside & ~behind & ~near0;
    if (!hit) return slow << 4;
    _mm_store_ps(res->t, t);
    _mm_storeu_ps(res->b0, _mm_mul_ps(e0, inv_det));
    _mm_storeu_ps(res->b1, _mm_mul_ps(e1, inv_det));
    _mm_storeu_ps(res->b2, _mm_mul_ps(e2, inv_det));
    _mm_storeu_ps(res->ts, ts);
    _mm_storeu_ps(res->det, det);
    return hit | slow << 4;
}
#endif

/* The closest hit among leaf triangles [first, first + count) and hit's,
 * in leaf order as the scalar test would find it: a lane the four-wide
 * test hit is re-checked against the hit found by the lanes before it. */
static inline void leaf_closest(const bvh_t *bvh, const ray_t *ray, int32_t first, int32_t count, hit_t *hit) {
    for (int32_t i = 0; i < count; i += 4) {
        int32_t base = first + i;
#ifdef BVH_TRI4
        tri4_result q;
        unsigned hs = tri4_test(ray, bvh->tri_verts + 9 * (size_t)base, count - i, hit->t, &q);
        unsigned todo = (hs | hs >> 4) & 15u;
#else
        unsigned todo = count - i < 4 ? (1u << (count - i)) - 1u : 15u;
#endif
        while (todo) {
            int j = lowest_bit(todo);
            todo &= todo - 1;
            int32_t k = base + j;
            if (k == ray->skip_prim) continue;  /* integrator.c's coincident-surface probe */
#ifdef BVH_TRI4
            if (hs >> j & 1u) {
                float det = q.det[j], ts = q.ts[j], tm = hit->t;
                if ((det < 0 && ts < tm * det) || (det > 0 && ts > tm * det)) continue;
                hit->t = q.t[j];
                hit->b[0] = q.b0[j]; hit->b[1] = q.b1[j]; hit->b[2] = q.b2[j];
                hit->prim = k;
                continue;
            }
#endif
            float t, b[3];
            if (intersect_triangle(ray, bvh->tri_verts + 9 * (size_t)k, hit->t, &t, b)) {
                hit->t = t;
                hit->b[0] = b[0]; hit->b[1] = b[1]; hit->b[2] = b[2];
                hit->prim = k;
            }
        }
    }
}

/* Whether any leaf triangle in [first, first + count) is hit before tmax. */
static inline int leaf_any(const bvh_t *bvh, const ray_t *ray, int32_t first, int32_t count, float tmax) {
    for (int32_t i = 0; i < count; i += 4) {
        int32_t base = first + i;
#ifdef BVH_TRI4
        tri4_result q;
        unsigned hs = tri4_test(ray, bvh->tri_verts + 9 * (size_t)base, count - i, tmax, &q);
        if (hs & 15u) return 1;
        unsigned todo = hs >> 4;
#else
        unsigned todo = count - i < 4 ? (1u << (count - i)) - 1u : 15u;
#endif
        while (todo) {
            int32_t k = base + lowest_bit(todo);
            todo &= todo - 1;
            float t, b[3];
            if (intersect_triangle(ray, bvh->tri_verts + 9 * (size_t)k, tmax, &t, b)) return 1;
        }
    }
    return 0;
}

/* A slot to visit: a node (count < 0) or a leaf, and where the ray enters it. */
typedef struct {
    int32_t child, count;
    float t;
} bvh4_ref;

#define BVH_W 4
#define BVH_NODE bvh4_node
#define BVH_NODES nodes
#define BVH_FN(name) name##_w4
#include "bvh_wide.h"
#undef BVH_W
#undef BVH_NODE
#undef BVH_NODES
#undef BVH_FN

#define BVH_W 8
#define BVH_NODE bvh8_node
#define BVH_NODES nodes8
#define BVH_FN(name) name##_w8
#include "bvh_wide.h"
#undef BVH_W
#undef BVH_NODE
#undef BVH_NODES
#undef BVH_FN

int bvh_intersect(const bvh_t *bvh, const ray_t *ray, float tmax, hit_t *hit) {
    return bvh->width == 8 ? bvh_intersect_w8(bvh, ray, tmax, hit) : bvh_intersect_w4(bvh, ray, tmax, hit);
}

int bvh_occluded(const bvh_t *bvh, const ray_t *ray, float tmax) {
    return bvh->width == 8 ? bvh_occluded_w8(bvh, ray, tmax) : bvh_occluded_w4(bvh, ray, tmax);
}

int bvh_traverse(const bvh_t *bvh, const ray_t *ray, float tmax, bvh_leaf_fn leaf, const void *ctx, int any) {
    return bvh->width == 8 ? bvh_traverse_w8(bvh, ray, tmax, leaf, ctx, any)
                           : bvh_traverse_w4(bvh, ray, tmax, leaf, ctx, any);
}
