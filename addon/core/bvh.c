/* Binned SAH BVH (Wald, "On fast Construction of SAH-based Bounding Volume
 * Hierarchies", RT 2007) and its traversal.
 *
 * The build touches each triangle once per tree level in two linear passes
 * (binning on all three axes, then an in-place partition) over a packed
 * 32-byte reference per triangle, with no allocation per node: a node's box
 * and its centroids' box come from its parent's bins and partition, never
 * from a pass of their own. Nodes of at most BVH_SWEEP_MAX triangles get an
 * exact SAH sweep instead of bins and choose between a leaf and a split by
 * the SAH. The tree depends on the input order only (no threads, no hashing). */
#include "bvh.h"

#include <stdlib.h>
#include <string.h>

#define BVH_BINS 16
/* References asked for ahead in the linear passes: the top levels' ranges
 * are far larger than the caches. A hint only. */
#define BVH_PREFETCH 32
#if defined(__GNUC__) || defined(__clang__)
#define prefetch_read(p) __builtin_prefetch((p), 0)
#define prefetch_write(p) __builtin_prefetch((p), 1)
#else
#define prefetch_read(p) ((void)0)
#define prefetch_write(p) ((void)0)
#endif
#ifndef BVH_TWO_SETS
#define BVH_TWO_SETS 64
#endif
#define BVH_SWEEP_MAX 12         /* exact sweep at or below this many triangles */
#define BVH_MAX_LEAF 8
#define BVH_SMALL_KEYS ((BVH_SWEEP_MAX + 3) / 4 * 4)
#define BVH_MAX_SAH_DEPTH 48     /* past it, split at the object median: bounded depth */
#define BVH_STACK 128
#define BVH_LINE 64               /* bytes of a cache line: one pair of children */
#define BVH_TRAVERSAL_COST 1.0f  /* relative to one triangle test */

/* Four floats, SSE where there is SSE; lane 3 is unused (kept 0). min/max
 * return the second operand when either is NaN, in both versions.
 * -DBVH_NO_SIMD builds the portable version (to test it on x86). */
#if (defined(__SSE2__) || defined(_M_X64)) && !defined(BVH_NO_SIMD)
#define BVH_SSE 1
#include <emmintrin.h>
typedef __m128 f4;
static inline f4 f4_load(const void *p) { return _mm_loadu_ps((const float *)p); }
static inline void f4_store(float *p, f4 a) { _mm_storeu_ps(p, a); }
static inline f4 f4_set(float x, float y, float z) { return _mm_set_ps(0.0f, z, y, x); }
static inline f4 f4_splat(float x) { return _mm_set1_ps(x); }
static inline f4 f4_add(f4 a, f4 b) { return _mm_add_ps(a, b); }
static inline f4 f4_sub(f4 a, f4 b) { return _mm_sub_ps(a, b); }
static inline f4 f4_mul(f4 a, f4 b) { return _mm_mul_ps(a, b); }
static inline f4 f4_min(f4 a, f4 b) { return _mm_min_ps(a, b); }
static inline f4 f4_max(f4 a, f4 b) { return _mm_max_ps(a, b); }
static inline f4 f4_xyz(f4 a) { return _mm_and_ps(a, _mm_castsi128_ps(_mm_set_epi32(0, -1, -1, -1))); }
static inline void f4_trunc(f4 a, int32_t out[4]) { _mm_storeu_si128((__m128i *)out, _mm_cvttps_epi32(a)); }
#else
typedef struct { float v[4]; } f4;
static inline f4 f4_load(const void *p) { f4 r; memcpy(r.v, p, sizeof(r.v)); return r; }
static inline void f4_store(float *p, f4 a) { memcpy(p, a.v, sizeof(a.v)); }
static inline f4 f4_set(float x, float y, float z) { f4 r = {{x, y, z, 0.0f}}; return r; }
static inline f4 f4_splat(float x) { f4 r = {{x, x, x, x}}; return r; }
#define F4_OP(name, expr) \
    static inline f4 name(f4 a, f4 b) { f4 r; for (int k = 0; k < 4; k++) { float x = a.v[k], y = b.v[k]; r.v[k] = (expr); } return r; }
F4_OP(f4_add, x + y)
F4_OP(f4_sub, x - y)
F4_OP(f4_mul, x * y)
F4_OP(f4_min, x < y ? x : y)
F4_OP(f4_max, x > y ? x : y)
#undef F4_OP
static inline f4 f4_xyz(f4 a) { a.v[3] = 0.0f; return a; }
static inline void f4_trunc(f4 a, int32_t out[4]) { for (int k = 0; k < 4; k++) out[k] = (int32_t)a.v[k]; }
#endif

static inline float kmin(float a, float b) { return a < b ? a : b; }
static inline float kmax(float a, float b) { return a > b ? a : b; }

/* A triangle during the build: its box and its input index, 32 bytes. */
typedef struct {
    float lo[3];
    int32_t id;
    float hi[3];
    int32_t pad;           /* 0: lane 3 of hi */
} prim_ref;

typedef struct { f4 lo, hi; } box4;

static inline box4 box_empty(void) {
    box4 b = {f4_splat(INFINITY), f4_splat(-INFINITY)};
    return b;
}
static inline f4 ref_lo(const prim_ref *p) { return f4_xyz(f4_load(p->lo)); }  /* drops the id */
static inline f4 ref_hi(const prim_ref *p) { return f4_load(p->hi); }
/* The centroid, doubled (lo + hi) everywhere: the same bins for less work. */
static inline f4 ref_centroid(const prim_ref *p) { return f4_add(ref_lo(p), ref_hi(p)); }
static inline void box_grow(box4 *b, f4 lo, f4 hi) { b->lo = f4_min(b->lo, lo); b->hi = f4_max(b->hi, hi); }
static inline void box_grow_point(box4 *b, f4 c) { b->lo = f4_min(b->lo, c); b->hi = f4_max(b->hi, c); }
/* Half the surface area; 0 for an empty box. */
static inline float box_half_area(const box4 *b) {
#ifdef BVH_SSE
    __m128 e = _mm_sub_ps(b->hi, b->lo);
    __m128 yzx = _mm_shuffle_ps(e, e, _MM_SHUFFLE(3, 0, 2, 1));
    __m128 p = _mm_mul_ps(e, yzx);  /* xy, yz, zx */
    float x = _mm_cvtss_f32(e);
    float a = _mm_cvtss_f32(p) + _mm_cvtss_f32(_mm_shuffle_ps(p, p, 1)) + _mm_cvtss_f32(_mm_shuffle_ps(p, p, 2));
    return x >= 0.0f ? a : 0.0f;
#else
    float x = b->hi.v[0] - b->lo.v[0], y = b->hi.v[1] - b->lo.v[1], z = b->hi.v[2] - b->lo.v[2];
    return x >= 0.0f ? x * y + y * z + z * x : 0.0f;
#endif
}

typedef struct {
    prim_ref *refs;
    bvh_node *nodes;
    int32_t node_count;
} builder;

static void set_node_box(bvh_node *node, const box4 *b) {
    float lo[4], hi[4];
    f4_store(lo, b->lo);
    f4_store(hi, b->hi);
    for (int a = 0; a < 3; a++) { node->bmin[a] = lo[a]; node->bmax[a] = hi[a]; }
}

static void range_bounds(const prim_ref *r, int32_t start, int32_t end, box4 *b, box4 *cb) {
    *b = box_empty();
    *cb = box_empty();
    for (int32_t i = start; i < end; i++) {
        box_grow(b, ref_lo(&r[i]), ref_hi(&r[i]));
        box_grow_point(cb, ref_centroid(&r[i]));
    }
}

static void build_node(builder *bd, int32_t node_i, int32_t start, int32_t end, const box4 *bounds,
                       const box4 *cbounds, int depth);

static void split_and_recurse(builder *bd, int32_t node_i, int32_t start, int32_t mid, int32_t end, int axis,
                              const box4 *lb, const box4 *lcb, const box4 *rb, const box4 *rcb, int depth) {
    int32_t pair = bd->node_count;
    bd->node_count += 2;
    bvh_node *node = &bd->nodes[node_i];
    node->count = -(axis + 1);
    node->offset = pair;
    build_node(bd, pair, start, mid, lb, lcb, depth + 1);
    build_node(bd, pair + 1, mid, end, rb, rcb, depth + 1);
}

static void split_at(builder *bd, int32_t node_i, int32_t start, int32_t mid, int32_t end, int axis, int depth) {
    box4 lb, lcb, rb, rcb;
    range_bounds(bd->refs, start, mid, &lb, &lcb);
    range_bounds(bd->refs, mid, end, &rb, &rcb);
    split_and_recurse(bd, node_i, start, mid, end, axis, &lb, &lcb, &rb, &rcb, depth);
}

/* Exact SAH over every split of the range sorted along each axis, the
 * references moved once, for the axis chosen. The children's boxes come
 * from the sweep (their centroid boxes are not needed: they are small too).
 * No branch depends on the data but the leaf or split decision: the sort is
 * by rank (how many keys come before, ties by input position: stable, so
 * the order depends on the input order only), the best split a select. */
static void build_small(builder *bd, int32_t node_i, int32_t start, int32_t end, const box4 *bounds, int depth) {
    int32_t n = end - start;
    prim_ref *r = bd->refs + start;
    f4 lo[BVH_SWEEP_MAX], hi[BVH_SWEEP_MAX];
    /* Keys padded with +inf up to a multiple of 4: padding ranks after every
     * key (after a key of +inf too, by position). */
    float key[3][BVH_SMALL_KEYS];
    for (int a = 0; a < 3; a++)
        for (int32_t j = n; j < BVH_SMALL_KEYS; j++) key[a][j] = INFINITY;
    for (int32_t i = 0; i < n; i++) {
        float c[4];
        lo[i] = ref_lo(&r[i]);
        hi[i] = ref_hi(&r[i]);
        f4_store(c, f4_add(lo[i], hi[i]));
        key[0][i] = c[0]; key[1][i] = c[1]; key[2][i] = c[2];
    }
    uint8_t ord[3][BVH_SWEEP_MAX];
    for (int a = 0; a < 3; a++)
        for (int32_t i = 0; i < n; i++) {
            float k = key[a][i];
#ifdef BVH_SSE
            /* Four keys a step: the masks are -1 where a key comes first. */
            __m128 kk = _mm_set1_ps(k);
            int32_t groups = (n + 3) / 4;
            __m128i acc = _mm_setzero_si128(), pos = _mm_set_epi32(3, 2, 1, 0), four = _mm_set1_epi32(4),
                    ii = _mm_set1_epi32(i);
            for (int32_t g = 0; g < groups; g++) {
                __m128 kj = _mm_loadu_ps(&key[a][4 * g]);
                __m128 before = _mm_or_ps(_mm_cmplt_ps(kj, kk),
                                          _mm_and_ps(_mm_cmpeq_ps(kj, kk), _mm_castsi128_ps(_mm_cmplt_epi32(pos, ii))));
                acc = _mm_sub_epi32(acc, _mm_castps_si128(before));
                pos = _mm_add_epi32(pos, four);
            }
            acc = _mm_add_epi32(acc, _mm_shuffle_epi32(acc, _MM_SHUFFLE(1, 0, 3, 2)));
            acc = _mm_add_epi32(acc, _mm_shuffle_epi32(acc, _MM_SHUFFLE(2, 3, 0, 1)));
            int32_t rank = _mm_cvtsi128_si32(acc);
#else
            int32_t rank = 0;
            for (int32_t j = 0; j < i; j++) rank += key[a][j] <= k;
            for (int32_t j = i + 1; j < n; j++) rank += key[a][j] < k;
#endif
            ord[a][rank] = (uint8_t)i;
        }
    float best_cost = INFINITY;
    int best_axis = -1;
    int32_t best_i = -1;
    for (int a = 0; a < 3; a++) {
        float right_area[BVH_SWEEP_MAX];
        box4 acc = box_empty();
        for (int32_t i = n - 1; i > 0; i--) {
            box_grow(&acc, lo[ord[a][i]], hi[ord[a][i]]);
            right_area[i] = box_half_area(&acc);
        }
        acc = box_empty();
        for (int32_t i = 0; i < n - 1; i++) {
            box_grow(&acc, lo[ord[a][i]], hi[ord[a][i]]);
            float cost = box_half_area(&acc) * (float)(i + 1) + right_area[i + 1] * (float)(n - 1 - i);
            int better = cost < best_cost;
            best_cost = better ? cost : best_cost;
            best_axis = better ? a : best_axis;
            best_i = better ? i : best_i;
        }
    }
    float area = box_half_area(bounds);
    float split_cost = BVH_TRAVERSAL_COST + (area > 0.0f ? best_cost / area : INFINITY);
    if (n <= BVH_MAX_LEAF && !(split_cost < (float)n)) return;  /* stays the leaf it was made */
    if (best_axis < 0) { split_at(bd, node_i, start, start + n / 2, end, 0, depth); return; }
    box4 best_l = box_empty(), best_r = box_empty();
    prim_ref tmp[BVH_SWEEP_MAX];
    for (int32_t i = 0; i < n; i++) {
        int32_t k = ord[best_axis][i];
        box_grow(i <= best_i ? &best_l : &best_r, lo[k], hi[k]);
        tmp[i] = r[k];
    }
    memcpy(r, tmp, sizeof(prim_ref) * (size_t)n);
    split_and_recurse(bd, node_i, start, start + best_i + 1, end, best_axis, &best_l, &best_l, &best_r, &best_r,
                      depth);
}

/* The bin of a centroid: c >= clo exactly (clo is the centroids' minimum),
 * so f is in [0, inf] or NaN (inf - inf), and min maps NaN to the last bin.
 * The binning and the partition must use this one expression. */
static inline void bin_of(f4 centroid, f4 clo, f4 scale, f4 last, int32_t b[4]) {
    f4_trunc(f4_min(f4_mul(f4_sub(centroid, clo), scale), last), b);
}
/* The same, the three indices in registers. */
static inline void bin_xyz(f4 centroid, f4 clo, f4 scale, f4 last, int32_t *x, int32_t *y, int32_t *z) {
#ifdef BVH_SSE
    __m128i k = _mm_cvttps_epi32(f4_min(f4_mul(f4_sub(centroid, clo), scale), last));
    *x = _mm_cvtsi128_si32(k);
    *y = _mm_cvtsi128_si32(_mm_shuffle_epi32(k, _MM_SHUFFLE(1, 1, 1, 1)));
    *z = _mm_cvtsi128_si32(_mm_shuffle_epi32(k, _MM_SHUFFLE(2, 2, 2, 2)));
#else
    int32_t b[4];
    bin_of(centroid, clo, scale, last, b);
    *x = b[0]; *y = b[1]; *z = b[2];
#endif
}

/* 1 when the centroid's bin on axis is at most split_bin (bin_of's expression). */
static inline int32_t bin_side(f4 centroid, f4 clo, f4 scale, f4 last, int axis, int32_t split_bin) {
#ifdef BVH_SSE
    __m128i k = _mm_cvttps_epi32(f4_min(f4_mul(f4_sub(centroid, clo), scale), last));
    int right = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(k, _mm_set1_epi32(split_bin))));
    return ((right >> axis) & 1) ^ 1;
#else
    int32_t b[4];
    bin_of(centroid, clo, scale, last, b);
    return b[axis] <= split_bin;
#endif
}

/* Lomuto's partition without a branch on the side (a mesh's or a soup's
 * sides are unpredictable): every reference is swapped with the first one
 * not yet known to go left, and the boundary moves by the side, 0 or 1. The
 * left side keeps its order, the right one is rotated: the order depends on
 * the input order only. A centroid reaches its own side's box only: the
 * other side gets it offset by an infinity (min and max keep their second
 * operand on the NaN of inf - inf). *mid: the first reference on the right. */
static void partition_refs(prim_ref *w, int32_t start, int32_t end, f4 lo4, f4 scale4, f4 last, int axis,
                           int32_t split_bin, box4 *lcb, box4 *rcb, int32_t *mid) {
    const float inf = INFINITY;
    /* offset[side]: 0 for the side's own box, inf for the other. */
    const f4 off_l[2] = {f4_splat(inf), f4_splat(0.0f)}, off_r[2] = {f4_splat(0.0f), f4_splat(inf)};
    box4 l = *lcb, r = *rcb;
    int32_t j = start;
    for (int32_t i = start; i < end; i++) {
        if (i + BVH_PREFETCH < end) prefetch_write(&w[i + BVH_PREFETCH]);
        f4 lo = f4_load(w[i].lo), hi = f4_load(w[i].hi);
        f4 c = f4_add(f4_xyz(lo), hi);
        int32_t left = bin_side(c, lo4, scale4, last, axis, split_bin);
        l.lo = f4_min(f4_add(c, off_l[left]), l.lo);
        l.hi = f4_max(f4_sub(c, off_l[left]), l.hi);
        r.lo = f4_min(f4_add(c, off_r[left]), r.lo);
        r.hi = f4_max(f4_sub(c, off_r[left]), r.hi);
        f4 jlo = f4_load(w[j].lo), jhi = f4_load(w[j].hi);
        f4_store(w[i].lo, jlo); f4_store(w[i].hi, jhi);
        f4_store(w[j].lo, lo); f4_store(w[j].hi, hi);
        j += left;
    }
    *lcb = l;
    *rcb = r;
    *mid = j;
}

/* The two children of a node are allocated together, in depth-first order. */
static void build_node(builder *bd, int32_t node_i, int32_t start, int32_t end, const box4 *bounds,
                       const box4 *cbounds, int depth) {
    bvh_node *node = &bd->nodes[node_i];
    set_node_box(node, bounds);
    int32_t n = end - start;
    node->offset = start;
    node->count = n;
    if (n <= 2) return;
    if (depth >= BVH_MAX_SAH_DEPTH) {
        if (n > BVH_MAX_LEAF) split_at(bd, node_i, start, start + n / 2, end, 0, depth);
        return;
    }
    if (n <= BVH_SWEEP_MAX) { build_small(bd, node_i, start, end, bounds, depth); return; }

    /* Binned SAH over the three axes in one pass. */
    float clo[4], chi[4], sc[3];
    f4_store(clo, cbounds->lo);
    f4_store(chi, cbounds->hi);
    int any = 0;
    for (int a = 0; a < 3; a++) {
        float ext = chi[a] - clo[a];
        sc[a] = ext > 0.0f ? (float)BVH_BINS / ext : 0.0f;
        if (!(sc[a] < INFINITY)) sc[a] = 0.0f;  /* a denormal extent: no split on this axis */
        any |= sc[a] > 0.0f;
    }
    if (!any) {  /* coincident centroids: no plane separates them */
        if (n > BVH_MAX_LEAF) split_at(bd, node_i, start, start + n / 2, end, 0, depth);
        return;
    }
    const f4 lo4 = f4_set(clo[0], clo[1], clo[2]), scale4 = f4_set(sc[0], sc[1], sc[2]);
    const f4 last = f4_splat((float)(BVH_BINS - 1));
    /* Two sets of bins, for even and odd triangles: neighbours in a mesh
     * fall in the same bin, and one set would chain every update on the
     * previous one's store. The three bin indices stay in registers (no
     * store and reload before the bins' addresses are known). */
    box4 bins[3][BVH_BINS], bins1[3][BVH_BINS];
    int32_t counts[3][BVH_BINS], counts1[3][BVH_BINS];
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < BVH_BINS; b++) {
            bins[a][b] = box_empty();
            counts[a][b] = 0;
        }
    const prim_ref *r = bd->refs;
    int32_t i = start;
    int two = n >= BVH_TWO_SETS;
    if (two)
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < BVH_BINS; b++) {
                bins1[a][b] = box_empty();
                counts1[a][b] = 0;
            }
    for (; i + 1 < end && !two; i++) {
        int32_t x0, y0, z0;
        f4 lo0 = ref_lo(&r[i]), hi0 = ref_hi(&r[i]);
        bin_xyz(f4_add(lo0, hi0), lo4, scale4, last, &x0, &y0, &z0);
        box_grow(&bins[0][x0], lo0, hi0);
        box_grow(&bins[1][y0], lo0, hi0);
        box_grow(&bins[2][z0], lo0, hi0);
        counts[0][x0]++; counts[1][y0]++; counts[2][z0]++;
    }
    for (; i + 1 < end; i += 2) {
        if (i + BVH_PREFETCH + 1 < end) {
            prefetch_read(&r[i + BVH_PREFETCH]);
            prefetch_read(&r[i + BVH_PREFETCH + 1]);
        }
        int32_t x0, y0, z0, x1, y1, z1;
        f4 lo0 = ref_lo(&r[i]), hi0 = ref_hi(&r[i]);
        f4 lo1 = ref_lo(&r[i + 1]), hi1 = ref_hi(&r[i + 1]);
        bin_xyz(f4_add(lo0, hi0), lo4, scale4, last, &x0, &y0, &z0);
        bin_xyz(f4_add(lo1, hi1), lo4, scale4, last, &x1, &y1, &z1);
        box_grow(&bins[0][x0], lo0, hi0);
        box_grow(&bins1[0][x1], lo1, hi1);
        box_grow(&bins[1][y0], lo0, hi0);
        box_grow(&bins1[1][y1], lo1, hi1);
        box_grow(&bins[2][z0], lo0, hi0);
        box_grow(&bins1[2][z1], lo1, hi1);
        counts[0][x0]++; counts1[0][x1]++;
        counts[1][y0]++; counts1[1][y1]++;
        counts[2][z0]++; counts1[2][z1]++;
    }
    if (i < end) {
        int32_t x0, y0, z0;
        f4 lo0 = ref_lo(&r[i]), hi0 = ref_hi(&r[i]);
        bin_xyz(f4_add(lo0, hi0), lo4, scale4, last, &x0, &y0, &z0);
        box_grow(&bins[0][x0], lo0, hi0);
        box_grow(&bins[1][y0], lo0, hi0);
        box_grow(&bins[2][z0], lo0, hi0);
        counts[0][x0]++; counts[1][y0]++; counts[2][z0]++;
    }
    if (two)
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < BVH_BINS; b++) {
                box_grow(&bins[a][b], bins1[a][b].lo, bins1[a][b].hi);
                counts[a][b] += counts1[a][b];
            }
    float best_cost = INFINITY;
    int best_axis = -1, best_bin = -1;
    for (int a = 0; a < 3; a++) {
        if (!(sc[a] > 0.0f)) continue;
        float right_area[BVH_BINS];
        int32_t right_count[BVH_BINS];
        box4 acc = box_empty();
        int32_t c = 0;
        for (int b = BVH_BINS - 1; b > 0; b--) {
            box_grow(&acc, bins[a][b].lo, bins[a][b].hi);
            c += counts[a][b];
            right_area[b] = box_half_area(&acc);
            right_count[b] = c;
        }
        acc = box_empty();
        c = 0;
        for (int b = 0; b < BVH_BINS - 1; b++) {
            box_grow(&acc, bins[a][b].lo, bins[a][b].hi);
            c += counts[a][b];
            if (c == 0 || right_count[b + 1] == 0) continue;
            float cost = box_half_area(&acc) * (float)c + right_area[b + 1] * (float)right_count[b + 1];
            if (cost < best_cost) { best_cost = cost; best_axis = a; best_bin = b; }
        }
    }
    if (n <= BVH_MAX_LEAF) {
        float area = box_half_area(bounds);
        if (!(BVH_TRAVERSAL_COST + (area > 0.0f ? best_cost / area : INFINITY) < (float)n)) return;
    }
    if (best_axis < 0) { split_at(bd, node_i, start, start + n / 2, end, 0, depth); return; }

    /* In-place partition by the same bin expression: the children's boxes
     * are the bins', their centroid boxes are gathered on the way. */
    box4 lb = box_empty(), rb = box_empty(), lcb = box_empty(), rcb = box_empty();
    for (int b = 0; b <= best_bin; b++) box_grow(&lb, bins[best_axis][b].lo, bins[best_axis][b].hi);
    for (int b = best_bin + 1; b < BVH_BINS; b++) box_grow(&rb, bins[best_axis][b].lo, bins[best_axis][b].hi);
    prim_ref *w = bd->refs;
    partition_refs(w, start, end, lo4, scale4, last, best_axis, best_bin, &lcb, &rcb, &i);
    if (i == start || i == end) {  /* cannot happen with one bin expression; never loop on it */
        split_at(bd, node_i, start, start + n / 2, end, 0, depth);
        return;
    }
    split_and_recurse(bd, node_i, start, i, end, best_axis, &lb, &lcb, &rb, &rcb, depth);
}

/* The node block: children pairs on 64-byte lines, the root alone at index
 * 0, so the nodes start one node past a line. */
static bvh_node *block_nodes(void *block) {
    uintptr_t p = ((uintptr_t)block + BVH_LINE - 1) / BVH_LINE * BVH_LINE;
    return (bvh_node *)p + 1;
}
static size_t block_bytes(int32_t nodes) { return sizeof(bvh_node) * ((size_t)nodes + 1) + BVH_LINE - 1; }

int bvh_build(bvh_t *bvh, const float *verts, int32_t tri_count) {
    bvh->node_block = NULL; bvh->nodes = NULL; bvh->node_count = 0;
    bvh->tri_verts = NULL; bvh->tri_index = NULL; bvh->tri_count = tri_count;
    if (tri_count <= 0) return 0;
    /* The references live in the leaf-order vertices' allocation (36 bytes a
     * triangle, 32 for a reference), dead once their ids are read: one large
     * allocation instead of two, and half the fresh pages. The nodes are
     * built in their block, which is shrunk to the tree after. */
    _Static_assert(sizeof(prim_ref) <= 9 * sizeof(float), "the references fit in tri_verts");
    float *tv = malloc(sizeof(float) * 9 * (size_t)tri_count);
    int32_t *idx = malloc(sizeof(int32_t) * (size_t)tri_count);
    void *block = malloc(block_bytes(2 * tri_count - 1));
    if (!tv || !idx || !block) {
        free(tv); free(idx); free(block);
        return -1;
    }
    prim_ref *refs = (prim_ref *)(void *)tv;
    bvh_node *nodes = block_nodes(block);
    box4 bounds = box_empty(), cbounds = box_empty();
    for (int32_t i = 0; i < tri_count; i++) {
        const float *t = verts + 9 * (size_t)i;
        /* Corners as four floats: the third's lane 3 is the next triangle's
         * first float (the last triangle's third corner is read as three). */
        f4 c0 = f4_load(t), c1 = f4_load(t + 3);
        f4 c2 = i + 1 < tri_count ? f4_load(t + 6) : f4_set(t[6], t[7], t[8]);
        f4 lo = f4_xyz(f4_min(c0, f4_min(c1, c2))), hi = f4_xyz(f4_max(c0, f4_max(c1, c2)));
        prim_ref *p = &refs[i];
        f4_store(p->lo, lo);
        f4_store(p->hi, hi);
        p->id = i;
        box_grow(&bounds, lo, hi);
        box_grow_point(&cbounds, f4_add(lo, hi));
    }
    builder bd = {refs, nodes, 1};
    build_node(&bd, 0, 0, tri_count, &bounds, &cbounds, 0);
    for (int32_t i = 0; i < tri_count; i++) idx[i] = refs[i].id;
    /* The gather reads rows at random: ask for them ahead. */
    for (int32_t i = 0; i < tri_count; i++) {
        if (i + BVH_PREFETCH < tri_count) prefetch_read(verts + 9 * (size_t)idx[i + BVH_PREFETCH]);
        memcpy(tv + 9 * (size_t)i, verts + 9 * (size_t)idx[i], 9 * sizeof(float));
    }
    size_t offset = (size_t)((char *)nodes - (char *)block);
    void *shrunk = realloc(block, block_bytes(bd.node_count));
    if (shrunk) {
        block = shrunk;
        nodes = block_nodes(block);
        /* realloc keeps the bytes, not the alignment: move them to the line if it moved. */
        if ((size_t)((char *)nodes - (char *)block) != offset)
            memmove(nodes, (char *)block + offset, sizeof(bvh_node) * (size_t)bd.node_count);
    } else {
        nodes = block_nodes(block);
    }
    bvh->node_block = block;
    bvh->nodes = nodes;
    bvh->node_count = bd.node_count;
    bvh->tri_verts = tv;
    bvh->tri_index = idx;
    return 0;
}

/* The tree's SAH cost (MacDonald & Booth 1990): the expected cost of a ray
 * through the root's box, 1 per node visited and 1 per triangle tested, each
 * weighted by the node's area over the root's. */
double bvh_sah_cost(const bvh_t *bvh) {
    if (bvh->node_count == 0) return 0.0;
    double total = 0.0, root = 0.0;
    for (int32_t i = 0; i < bvh->node_count; i++) {
        const bvh_node *n = &bvh->nodes[i];
        double x = (double)n->bmax[0] - n->bmin[0], y = (double)n->bmax[1] - n->bmin[1],
               z = (double)n->bmax[2] - n->bmin[2];
        double a = x * y + y * z + z * x;
        if (i == 0) root = a;
        total += n->count > 0 ? a * n->count : a * BVH_TRAVERSAL_COST;
    }
    return root > 0.0 ? total / root : 0.0;
}

void bvh_free(bvh_t *bvh) {
    free(bvh->node_block);
    bvh->node_block = NULL;
    free(bvh->tri_verts);
    free(bvh->tri_index);
    bvh->nodes = NULL; bvh->tri_verts = NULL; bvh->tri_index = NULL;
    bvh->node_count = 0; bvh->tri_count = 0;
}

/* Slab test with every far distance widened by 1 + 2 gamma_3, so rounding
 * never culls a box the triangle test would hit, even at a box's corner
 * (pbrt-v4, Bounds3::IntersectP). The near plane of each axis is chosen by
 * the sign of the inverse direction once per ray (Williams et al., "An
 * Efficient and Robust Ray-Box Intersection Algorithm", JGT 2005). NaN from
 * 0 * inf (the origin on a slab plane of a direction's zero component)
 * leaves that axis out; max and min keep their second operand on NaN. */
typedef struct {
    f4 o, inv;             /* lane 3: 0 */
#ifdef BVH_SSE
    f4 near_lo, near_hi;   /* all-ones masks: which of bmin/bmax is the near plane */
#else
    int near_is_max[3];
#endif
} slab_ray;

static const float k_slab_widen = 1.0f + 2.0f * (3 * (FLT_EPSILON * 0.5f)) / (1.0f - 3 * (FLT_EPSILON * 0.5f));

static inline slab_ray slab_ray_make(const ray_t *r) {
    slab_ray s;
    s.o = f4_set(r->o.x, r->o.y, r->o.z);
    s.inv = f4_set(r->inv_d.x, r->inv_d.y, r->inv_d.z);
#ifdef BVH_SSE
    __m128 xyz = _mm_castsi128_ps(_mm_set_epi32(0, -1, -1, -1));
    __m128 neg = _mm_cmplt_ps(s.inv, _mm_setzero_ps());  /* -0 gives -inf: negative */
    s.near_hi = _mm_and_ps(neg, xyz);
    s.near_lo = _mm_andnot_ps(neg, xyz);
#else
    s.near_is_max[0] = r->inv_d.x < 0.0f;
    s.near_is_max[1] = r->inv_d.y < 0.0f;
    s.near_is_max[2] = r->inv_d.z < 0.0f;
#endif
    return s;
}

static inline int slab(const bvh_node *n, const slab_ray *r, float tmax, float *tnear) {
#ifdef BVH_SSE
    /* Lane 3 of a node holds offset and count: the masks zero it. */
    __m128 lo = _mm_loadu_ps(n->bmin), hi = _mm_loadu_ps(n->bmax);
    __m128 pn = _mm_or_ps(_mm_and_ps(lo, r->near_lo), _mm_and_ps(hi, r->near_hi));
    __m128 pf = _mm_or_ps(_mm_and_ps(hi, r->near_lo), _mm_and_ps(lo, r->near_hi));
    __m128 tn = _mm_mul_ps(_mm_sub_ps(pn, r->o), r->inv);
    __m128 tf = _mm_mul_ps(_mm_mul_ps(_mm_sub_ps(pf, r->o), r->inv), _mm_set1_ps(k_slab_widen));
    tn = _mm_max_ps(tn, _mm_setzero_ps());
    tf = _mm_min_ps(tf, _mm_set1_ps(tmax));
    tn = _mm_max_ss(_mm_max_ss(tn, _mm_shuffle_ps(tn, tn, 1)), _mm_shuffle_ps(tn, tn, 2));
    tf = _mm_min_ss(_mm_min_ss(tf, _mm_shuffle_ps(tf, tf, 1)), _mm_shuffle_ps(tf, tf, 2));
    float t0 = _mm_cvtss_f32(tn), t1 = _mm_cvtss_f32(tf);
#else
    float t0 = 0.0f, t1 = tmax;
    for (int a = 0; a < 3; a++) {
        float o = r->o.v[a], inv = r->inv.v[a];
        float tn = ((r->near_is_max[a] ? n->bmax[a] : n->bmin[a]) - o) * inv;
        float tf = ((r->near_is_max[a] ? n->bmin[a] : n->bmax[a]) - o) * inv * k_slab_widen;
        t0 = tn > t0 ? tn : t0;
        t1 = tf < t1 ? tf : t1;
    }
#endif
    *tnear = t0;
    return t0 <= t1;
}

int bvh_intersect(const bvh_t *bvh, const ray_t *ray, float tmax, hit_t *hit) {
    hit->prim = -1;
    hit->t = tmax;
    if (bvh->node_count == 0) return 0;
    slab_ray sr = slab_ray_make(ray);
    int32_t stack[BVH_STACK];
    int sp = 0;
    int32_t ni = 0;
    float tnear;
    if (!slab(&bvh->nodes[0], &sr, tmax, &tnear)) return 0;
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
            int32_t c0 = n->offset, c1 = c0 + 1;
            float t0, t1;
            int h0 = slab(&bvh->nodes[c0], &sr, hit->t, &t0);
            int h1 = slab(&bvh->nodes[c1], &sr, hit->t, &t1);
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
    slab_ray sr = slab_ray_make(ray);
    int32_t stack[BVH_STACK];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        int32_t ni = stack[--sp];
        const bvh_node *n = &bvh->nodes[ni];
        float tn;
        if (!slab(n, &sr, tmax, &tn)) continue;
        if (n->count > 0) {
            for (int32_t i = 0; i < n->count; i++) {
                float t, b[3];
                if (intersect_triangle(ray, bvh->tri_verts + 9 * (size_t)(n->offset + i), tmax, &t, b))
                    return 1;
            }
        } else if (sp + 2 <= BVH_STACK) {
            stack[sp++] = n->offset + 1;
            stack[sp++] = n->offset;
        }
    }
    return 0;
}
