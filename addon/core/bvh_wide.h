/* The traversals of a BVH_W-wide tree (bvh.h): included by bvh.c once for
 * each width, with BVH_W, BVH_NODE (the node type), BVH_NODES (bvh_t's
 * array of them) and BVH_FN (a name's suffix) defined. No include guard. */

/* No tree is deeper than BVH4_MAX_DEPTH (bvh_build.c asserts it); a level
 * defers at most BVH_W - 1 slots, and a node briefly holds all of its own
 * on the stack. */
#define BVH_STACK ((BVH_W - 1) * BVH4_MAX_DEPTH + 1)

static inline slab_ray BVH_FN(slab_ray_make)(const ray_t *r) {
    slab_ray s;
    s.ox = f4_splat(r->o.x); s.oy = f4_splat(r->o.y); s.oz = f4_splat(r->o.z);
    s.ix = f4_splat(r->inv_d.x); s.iy = f4_splat(r->inv_d.y); s.iz = f4_splat(r->inv_d.z);
    /* -0 gives -inf: negative */
    s.nx = r->inv_d.x < 0.0f ? 3 * BVH_W : 0; s.fx = 3 * BVH_W - s.nx;
    s.ny = r->inv_d.y < 0.0f ? 4 * BVH_W : BVH_W; s.fy = 5 * BVH_W - s.ny;
    s.nz = r->inv_d.z < 0.0f ? 5 * BVH_W : 2 * BVH_W; s.fz = 7 * BVH_W - s.nz;
    return s;
}

/* Bit k set: the ray enters slot k's box before tmax, at tnear[k]: the
 * slots four at a time (independent, so an 8-wide node's two overlap). */
static inline unsigned BVH_FN(slab)(const BVH_NODE *n, const slab_ray *r, float tmax, float tnear[BVH_W]) {
    const float *b = &n->bounds[0][0];
#ifdef BVH_SSE
    const __m128 widen = _mm_set1_ps(k_slab_widen);
    unsigned mask = 0;
    for (int g = 0; g < BVH_W; g += 4) {
        __m128 tnx = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(b + g + r->nx), r->ox), r->ix);
        __m128 tny = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(b + g + r->ny), r->oy), r->iy);
        __m128 tnz = _mm_mul_ps(_mm_sub_ps(_mm_load_ps(b + g + r->nz), r->oz), r->iz);
        __m128 tfx = _mm_mul_ps(_mm_mul_ps(_mm_sub_ps(_mm_load_ps(b + g + r->fx), r->ox), r->ix), widen);
        __m128 tfy = _mm_mul_ps(_mm_mul_ps(_mm_sub_ps(_mm_load_ps(b + g + r->fy), r->oy), r->iy), widen);
        __m128 tfz = _mm_mul_ps(_mm_mul_ps(_mm_sub_ps(_mm_load_ps(b + g + r->fz), r->oz), r->iz), widen);
        __m128 t0 = _mm_max_ps(tnz, _mm_max_ps(tny, _mm_max_ps(tnx, _mm_setzero_ps())));
        __m128 t1 = _mm_min_ps(tfz, _mm_min_ps(tfy, _mm_min_ps(tfx, _mm_set1_ps(tmax))));
        _mm_storeu_ps(tnear + g, t0);
        mask |= (unsigned)_mm_movemask_ps(_mm_cmple_ps(t0, t1)) << g;
    }
    return mask;
#else
    const float o[3] = {r->ox.v[0], r->oy.v[0], r->oz.v[0]}, inv[3] = {r->ix.v[0], r->iy.v[0], r->iz.v[0]};
    const int near[3] = {r->nx, r->ny, r->nz}, far[3] = {r->fx, r->fy, r->fz};
    unsigned mask = 0;
    for (int k = 0; k < BVH_W; k++) {
        float t0 = 0.0f, t1 = tmax;
        for (int a = 0; a < 3; a++) {
            float tn = (b[near[a] + k] - o[a]) * inv[a];
            float tf = (b[far[a] + k] - o[a]) * inv[a] * k_slab_widen;
            t0 = tn > t0 ? tn : t0;
            t1 = tf < t1 ? tf : t1;
        }
        tnear[k] = t0;
        mask |= (unsigned)(t0 <= t1) << k;
    }
    return mask;
#endif
}

/* A slot the traversal will visit next: its node or its triangles, fetched
 * while the nearer slots are traversed. */
static inline void BVH_FN(prefetch_slot)(const bvh_t *bvh, int32_t child, int32_t count) {
#if defined(__GNUC__)
    if (count < 0) {  /* the node's every line */
        const char *p = (const char *)&bvh->BVH_NODES[child];
        for (size_t i = 0; i < sizeof(BVH_NODE); i += 64) __builtin_prefetch(p + i);
        return;
    }
    const char *p = (const char *)(bvh->tri_verts + 9 * (size_t)child);
    __builtin_prefetch(p);
    __builtin_prefetch(p + 64);
    if (count > 4) __builtin_prefetch(p + 128);  /* an 8-wide tree's leaves of up to 7 */
#else
    (void)bvh; (void)child; (void)count;
#endif
}

static int BVH_FN(bvh_intersect)(const bvh_t *bvh, const ray_t *ray, float tmax, hit_t *hit) {
    hit->prim = -1;
    hit->t = tmax;
    if (bvh->node_count == 0) return 0;
    slab_ray sr = BVH_FN(slab_ray_make)(ray);
    bvh4_ref stack[BVH_STACK];
    int sp = 0;
    bvh4_ref cur = {0, -1, 0.0f};
    for (;;) {
        if (cur.count < 0) {
            const BVH_NODE *n = &bvh->BVH_NODES[cur.child];
            float tn[BVH_W];
            unsigned mask = BVH_FN(slab)(n, &sr, hit->t, tn);
            if (mask) {
                int k = lowest_bit(mask);
                mask &= mask - 1;
                bvh4_ref a = {n->child[k], n->count[k], tn[k]};
                if (!mask) { cur = a; continue; }
                k = lowest_bit(mask);
                mask &= mask - 1;
                bvh4_ref b = {n->child[k], n->count[k], tn[k]};
                if (b.t < a.t) { bvh4_ref tmp = a; a = b; b = tmp; }
                if (!mask) {  /* two: the far one waits */
                    BVH_FN(prefetch_slot)(bvh, b.child, b.count);
                    if (sp < BVH_STACK) stack[sp++] = b;
                    cur = a;
                    continue;
                }
                /* Three or more: onto the stack farthest first by insertion
                 * (ties keep slot order), the nearest taken back off. */
                int base = sp;
                if (sp + BVH_W > BVH_STACK) break;  /* cannot happen: see BVH_STACK */
                BVH_FN(prefetch_slot)(bvh, a.child, a.count);
                BVH_FN(prefetch_slot)(bvh, b.child, b.count);
                stack[sp++] = b;
                stack[sp++] = a;
                while (mask) {
                    k = lowest_bit(mask);
                    mask &= mask - 1;
                    bvh4_ref c = {n->child[k], n->count[k], tn[k]};
                    BVH_FN(prefetch_slot)(bvh, c.child, c.count);
                    int j = sp++;
                    while (j > base && stack[j - 1].t < c.t) { stack[j] = stack[j - 1]; j--; }
                    stack[j] = c;
                }
                cur = stack[--sp];
                continue;
            }
        } else if (bvh->motion_steps) {
            /* A deforming mesh's leaf: each triangle at the ray's time. */
            for (int32_t k = cur.child; k < cur.child + cur.count; k++) {
                float tri[9], t, b[3];
                if (intersect_triangle(ray, bvh_triangle_at(bvh, k, ray->time, tri), hit->t, &t, b)) {
                    hit->t = t;
                    hit->b[0] = b[0]; hit->b[1] = b[1]; hit->b[2] = b[2];
                    hit->prim = k;
                }
            }
        } else {
            leaf_closest(bvh, ray, cur.child, cur.count, hit);
        }
        /* The next deferred slot the ray still enters before the closest hit
         * so far (a box is culled by t0 > hit->t, as its slab test would). */
        while (sp > 0 && stack[sp - 1].t > hit->t) sp--;
        if (sp == 0) break;
        cur = stack[--sp];
    }
    return hit->prim >= 0;
}

static int BVH_FN(bvh_occluded)(const bvh_t *bvh, const ray_t *ray, float tmax) {
    if (bvh->node_count == 0) return 0;
    slab_ray sr = BVH_FN(slab_ray_make)(ray);
    int32_t stack[BVH_STACK];
    int sp = 0;
    int32_t ni = 0;
    for (;;) {
        const BVH_NODE *n = &bvh->BVH_NODES[ni];
        float tn[BVH_W];
        unsigned mask = BVH_FN(slab)(n, &sr, tmax, tn);
        while (mask) {
            int k = lowest_bit(mask);
            mask &= mask - 1;
            if (n->count[k] < 0) {
                BVH_FN(prefetch_slot)(bvh, n->child[k], -1);
                if (sp < BVH_STACK) stack[sp++] = n->child[k];
                continue;
            }
            /* Any hit ends the search: leaves are tested as they are found. */
            if (bvh->motion_steps) {
                for (int32_t j = n->child[k]; j < n->child[k] + n->count[k]; j++) {
                    float tri[9], t, b[3];
                    if (intersect_triangle(ray, bvh_triangle_at(bvh, j, ray->time, tri), tmax, &t, b)) return 1;
                }
                continue;
            }
            if (leaf_any(bvh, ray, n->child[k], n->count[k], tmax)) return 1;
        }
        if (sp == 0) break;
        ni = stack[--sp];
    }
    return 0;
}

/* The same tree over primitives other than triangles (curve.c's segments):
 * each leaf's range goes to leaf(), which lowers *tmax on a closer hit and
 * returns 1 then. Nearest slots first; any: stop at the first hit. The
 * triangle traversals above stay as they are, with their leaf tests inline. */
static int BVH_FN(bvh_traverse)(const bvh_t *bvh, const ray_t *ray, float tmax, bvh_leaf_fn leaf, const void *ctx, int any) {
    if (bvh->node_count == 0) return 0;
    slab_ray sr = BVH_FN(slab_ray_make)(ray);
    bvh4_ref stack[BVH_STACK];
    int sp = 0, found = 0;
    stack[sp++] = (bvh4_ref){0, -1, 0.0f};
    while (sp > 0) {
        bvh4_ref cur = stack[--sp];
        if (cur.t > tmax) continue;
        if (cur.count >= 0) {
            if (cur.count > 0 && leaf(ctx, ray, cur.child, cur.count, &tmax)) {
                found = 1;
                if (any) return 1;
            }
            continue;
        }
        const BVH_NODE *n = &bvh->BVH_NODES[cur.child];
        float tn[BVH_W];
        unsigned mask = BVH_FN(slab)(n, &sr, tmax, tn);
        if (sp + BVH_W > BVH_STACK) break;  /* cannot happen: see BVH_STACK */
        int base = sp;
        while (mask) {
            int k = lowest_bit(mask);
            mask &= mask - 1;
            bvh4_ref c = {n->child[k], n->count[k], tn[k]};
            int j = sp++;
            while (j > base && stack[j - 1].t < c.t) { stack[j] = stack[j - 1]; j--; }
            stack[j] = c;
        }
    }
    return found;
}

#undef BVH_STACK
