/* The BVH's build: binned SAH (Wald, "On fast Construction of SAH-based
 * Bounding Volume Hierarchies", RT 2007) into a 4-wide tree, or an
 * 8-wide one of BVH8_MIN_TRIS triangles or more (bvh.h).
 *
 * Each tree level touches each triangle in two linear passes (binning on
 * all three axes, then an in-place partition) over a packed 32-byte
 * reference per triangle, with no allocation per node. A node's box comes
 * from its parent's bins, never from a pass of its own, and its bins are
 * laid over that box (doubled, as the centroids are), not over its
 * centroids' box: gathering that box would cost a third of the partition
 * for SAH within 0.1% at 1M triangles. Nodes of more than BVH_BIN_WHOLE
 * triangles bin a subset of them (split_binned), and their boxes come from
 * their children. Nodes of at most BVH_SWEEP_MAX triangles get an exact
 * SAH sweep instead (sorted by networks, split_small) and choose between a
 * leaf and a split by the SAH. The binary splits become the wide tree's
 * nodes as they are decided (build_wide), never stored as a binary tree
 * and collapsed afterwards. The root's subtrees of a large tree are built
 * on threads of their own (build_subtrees), each into nodes of its own
 * that are then put where the one-thread build puts them: the tree depends
 * on the input order only (no hashing), not on the threads. */
#include "bvh.h"
#include "simd4.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

#define BVH_BINS 16
/* A tree of at least this many triangles builds the root's subtrees on
 * threads; smaller builds take less than a thread's start-up would save. */
#ifndef BVH_PARALLEL_MIN
#define BVH_PARALLEL_MIN 65536
#endif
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
/* A node of more than BVH_BIN_WHOLE references bins about an eighth of
 * them, at least BVH_BIN_WHOLE and at most BVH_BIN_SAMPLES (sample_stride):
 * the same tree quality as binning every reference (4-wide SAH within
 * +-0.3% at 10K-2M triangles) in 0.94x the build time. */
#ifndef BVH_BIN_WHOLE
#define BVH_BIN_WHOLE 512
#endif
#ifndef BVH_BIN_SAMPLES
#define BVH_BIN_SAMPLES 4096
#endif
_Static_assert(BVH_BIN_WHOLE >= 1 && BVH_BIN_WHOLE <= BVH_BIN_SAMPLES, "sample_stride's bounds on the samples");
/* A partition of more references than this (128 KB of them) asks for them
 * ahead: they are not in the caches. */
#define BVH_CACHED_REFS 4096
#define BVH_SWEEP_MAX 12         /* exact sweep at or below this many triangles */
/* A node of at most this many triangles stays a leaf, unsplit: one leaf
 * slot of the 4-wide tree, its triangles tested together (one SSE test,
 * tri4_test), instead of a node of two small leaves: 18% less memory
 * on the 1M-triangle sphere at the same ray throughput. An 8-wide tree's
 * leaves hold up to 7 (two tests at most), which would otherwise leave
 * most of its slots empty: 0.6x the nodes of leaves of 4. The binary
 * tree's SAH (bvh_sah_cost) counts these leaves as they are. */
#define BVH4_LEAF_TRIS 4
#define BVH8_LEAF_TRIS 7
#define BVH_MAX_LEAF 8
#define BVH_SMALL_KEYS ((BVH_SWEEP_MAX + 3) / 4 * 4)
#define BVH_MAX_SAH_DEPTH 48     /* past it, split at the object median: bounded depth */
#define BVH_TRAVERSAL_COST 1.0f  /* relative to one triangle test */
/* The binary splits are at most BVH_MAX_SAH_DEPTH levels of SAH splits
 * deep, then median splits halve a node until it is a leaf of at most
 * BVH_MAX_LEAF (fewer than 2^31 triangles: 28 levels). A wide node is a
 * binary interior node, and a path down the wide tree visits each binary
 * level at most once, so the wide tree is no deeper: the traversal's stack
 * (bvh.c) holds the deepest tree. */
_Static_assert(BVH_MAX_SAH_DEPTH + 29 <= BVH4_MAX_DEPTH, "the traversal stack must hold the deepest tree");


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
static inline void box_grow(box4 *b, f4 lo, f4 hi) { b->lo = f4_min(b->lo, lo); b->hi = f4_max(b->hi, hi); }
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

/* The build's state: the references, and the wide tree being filled
 * (room for cap nodes), its depth, and the binary tree's SAH sum. */
typedef struct {
    prim_ref *refs;
    void *out;             /* bvh4_node or bvh8_node, as width says */
    int32_t next, cap, max_depth;
    double sah;
    int parallel;          /* the root's subtrees may be built on threads */
    int width, leaf_tris;  /* 4 and BVH4_LEAF_TRIS, or 8 and BVH8_LEAF_TRIS */
} builder;

static inline size_t node_size(int width) { return width == 8 ? sizeof(bvh8_node) : sizeof(bvh4_node); }

/* Node i's rows of bounds (6 of width floats), children and counts. */
static inline void node_parts(void *out, int width, int32_t i, float **rows, int32_t **child, int32_t **count) {
    if (width == 8) {
        bvh8_node *w = (bvh8_node *)out + i;
        *rows = &w->bounds[0][0]; *child = w->child; *count = w->count;
    } else {
        bvh4_node *w = (bvh4_node *)out + i;
        *rows = &w->bounds[0][0]; *child = w->child; *count = w->count;
    }
}

/* The arrays a traversal reads at random (nodes, triangles) on huge pages
 * where Linux gives them on request (transparent_hugepage "madvise", the
 * common default): at a few tens of MB one 4 KiB page per node visited
 * misses the TLB. Only the 2 MiB-aligned part of the range gets them, so
 * nothing is allocated beyond it; arrays too small to hold one are left
 * alone (advice on the heap splits its mapping). Call before the memory
 * is first written. */
static void advise_huge_pages(void *p, size_t bytes) {
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes < ((size_t)4 << 20)) return;
    long ps = sysconf(_SC_PAGESIZE);
    uintptr_t page = ps > 0 ? (uintptr_t)ps : 4096;
    uintptr_t a = ((uintptr_t)p + page - 1) & ~(page - 1), b = ((uintptr_t)p + bytes) & ~(page - 1);
    if (b > a) (void)madvise((void *)a, b - a, MADV_HUGEPAGE);  /* advice: failure is harmless */
#else
    (void)p; (void)bytes;
#endif
}

static box4 range_box(const prim_ref *r, int32_t start, int32_t end) {
    box4 b = box_empty();
    for (int32_t i = start; i < end; i++) box_grow(&b, ref_lo(&r[i]), ref_hi(&r[i]));
    return b;
}

/* A node's split, as its binning or sweep decides it (having partitioned
 * its references): a leaf (mid < 0), or children [start, mid) and [mid,
 * end), with their boxes where the split knows them (boxed: not a sampled
 * node's, whose children find theirs). */
typedef struct {
    int32_t mid;
    int boxed;
    box4 lb, rb;
} split_t;

static void split_set(split_t *sp, int32_t mid, const box4 *lb, const box4 *rb) {
    sp->mid = mid;
    sp->boxed = lb != NULL;
    if (lb) { sp->lb = *lb; sp->rb = *rb; }
}

static void split_at(builder *bd, int32_t start, int32_t mid, int32_t end, split_t *sp) {
    box4 lb = range_box(bd->refs, start, mid), rb = range_box(bd->refs, mid, end);
    split_set(sp, mid, &lb, &rb);
}

/* Half the surface areas of count boxes given by their extents (>= 0), as
 * box_half_area computes them (the same operations, in the same order),
 * four at a time: e[] is read up to count rounded up to 4. */
_Static_assert(BVH_BINS % 4 == 0, "half_areas reads whole fours of bins");
#if defined(__GNUC__) || defined(__clang__)
__attribute__((always_inline))
#endif
static inline void half_areas(const f4 *e, int32_t count, float *out) {
    for (int32_t i = 0; i < count; i += 4) {
#ifdef BVH_SSE
        __m128 x = e[i], y = e[i + 1], z = e[i + 2], w = e[i + 3];
        _MM_TRANSPOSE4_PS(x, y, z, w);  /* now x, y, z of the four boxes */
        _mm_storeu_ps(out + i, _mm_add_ps(_mm_add_ps(_mm_mul_ps(x, y), _mm_mul_ps(y, z)), _mm_mul_ps(z, x)));
#else
        for (int32_t k = i; k < i + 4; k++) {
            float x = e[k].v[0], y = e[k].v[1], z = e[k].v[2];
            out[k] = x * y + y * z + z * x;
        }
#endif
    }
}


_Static_assert(3 * BVH_BINS <= 64 && 3 * BVH_SMALL_KEYS <= 64, "first_least's mask holds every cost");
/* The index of the first least of count costs (a multiple of 4; +inf for a
 * split not to take), and that cost; -1 if none is below +inf. The first in
 * order, as a scan with a strict < would find it. */
static int32_t first_least(const float *cost, int32_t count, float *least) {
#ifdef BVH_SSE
    __m128 m = _mm_loadu_ps(cost);
    for (int32_t g = 4; g < count; g += 4) m = _mm_min_ps(m, _mm_loadu_ps(cost + g));
    m = _mm_min_ps(m, _mm_shuffle_ps(m, m, _MM_SHUFFLE(1, 0, 3, 2)));
    m = _mm_min_ps(m, _mm_shuffle_ps(m, m, _MM_SHUFFLE(2, 3, 0, 1)));
    *least = _mm_cvtss_f32(m);
    if (!(*least < INFINITY)) return -1;
    /* Which costs equal it, as one mask (no branch on where the least is,
     * which no predictor knows). */
    uint64_t eq = 0;
    for (int32_t g = 0; g < count; g += 4)
        eq |= (uint64_t)_mm_movemask_ps(_mm_cmpeq_ps(_mm_loadu_ps(cost + g), m)) << g;
    return lowest_bit64(eq);
#else
    int32_t best = -1;
    *least = INFINITY;
    for (int32_t i = 0; i < count; i++)
        if (cost[i] < *least) { *least = cost[i]; best = i; }
    return best;
#endif
}

/* Sorting networks for the small sweeps' three orders at once: the 8-input
 * one of 19 comparators and the 12-input one of 39 (Knuth, TAOCP vol. 3,
 * 5.3.4, fig. 49 and 51), both checked on all 0-1 inputs. */
static const uint8_t sort8[19][2] = {
    {0, 2}, {1, 3}, {4, 6}, {5, 7}, {0, 4}, {1, 5}, {2, 6}, {3, 7}, {0, 1}, {2, 3},
    {4, 5}, {6, 7}, {2, 4}, {3, 5}, {1, 4}, {3, 6}, {1, 2}, {3, 4}, {5, 6}};
static const uint8_t sort12[39][2] = {
    {0, 8}, {1, 7}, {2, 6}, {3, 11}, {4, 10}, {5, 9}, {0, 1}, {2, 5}, {3, 4}, {6, 9},
    {7, 8}, {10, 11}, {0, 2}, {1, 6}, {5, 10}, {9, 11}, {0, 3}, {1, 2}, {4, 6}, {5, 7},
    {8, 11}, {9, 10}, {1, 4}, {3, 5}, {6, 8}, {7, 10}, {1, 3}, {2, 5}, {6, 9}, {8, 10},
    {2, 3}, {4, 5}, {6, 7}, {8, 9}, {4, 6}, {5, 7}, {3, 4}, {5, 6}, {7, 8}};
_Static_assert(BVH_SWEEP_MAX <= 12 && BVH4_LEAF_TRIS < 8 && BVH8_LEAF_TRIS < 8, "the networks sort the small sweeps' ranges");
#define SMALL_KEY_INDEX 15   /* the key's low bits: the reference's position */

/* The split costs of a small sweep (after each of its references, along
 * each axis in ord's orders), +inf for no split (past n - 1) and NaN. The
 * sweeps run over all keys (8 or 12, a constant where inlined: unrolled),
 * the padding's empty boxes included, which grow nothing: a loop over n
 * would end at a branch no predictor knows. */
#if defined(__GNUC__) || defined(__clang__)
__attribute__((always_inline))
#endif
static inline void small_costs(const f4 *lo, const f4 *hi, const uint8_t ord[3][BVH_SMALL_KEYS], int32_t n,
                               int32_t keys, float cost[3][BVH_SMALL_KEYS]) {
    /* The extents of the boxes right of each split and left of it, then
     * their areas four at a time, both indexed by the split (after
     * reference i): the costs then load four areas where half_areas stored
     * them (indexed by the right side's first reference, they straddled two
     * stores, which a CPU cannot forward to a load: it waits for both to
     * retire). */
    f4 ext_r[BVH_SMALL_KEYS], ext_l[BVH_SMALL_KEYS];
    float right_area[BVH_SMALL_KEYS], left_area[BVH_SMALL_KEYS];
    ext_r[keys - 1] = ext_l[keys - 1] = f4_splat(0.0f);
    for (int a = 0; a < 3; a++) {
        box4 acc = box_empty();
        for (int32_t i = keys - 1; i > 0; i--) {
            box_grow(&acc, lo[ord[a][i]], hi[ord[a][i]]);
            ext_r[i - 1] = f4_sub(acc.hi, acc.lo);
        }
        acc = box_empty();
        for (int32_t i = 0; i < keys - 1; i++) {
            box_grow(&acc, lo[ord[a][i]], hi[ord[a][i]]);
            ext_l[i] = f4_sub(acc.hi, acc.lo);
        }
        half_areas(ext_r, keys, right_area);
        half_areas(ext_l, keys, left_area);
#ifdef BVH_SSE
        const __m128 fn = _mm_set1_ps((float)n), inf4 = _mm_set1_ps(INFINITY);
        for (int32_t g = 0; g < keys; g += 4) {
            __m128 left_n = _mm_add_ps(_mm_set_ps(4.0f, 3.0f, 2.0f, 1.0f), _mm_set1_ps((float)g));  /* i + 1 */
            __m128 c = _mm_add_ps(_mm_mul_ps(_mm_loadu_ps(left_area + g), left_n),
                                  _mm_mul_ps(_mm_loadu_ps(right_area + g), _mm_sub_ps(fn, left_n)));
            __m128 ok = _mm_and_ps(_mm_cmplt_ps(left_n, fn), _mm_cmpord_ps(c, c));
            _mm_storeu_ps(&cost[a][g], _mm_or_ps(_mm_and_ps(ok, c), _mm_andnot_ps(ok, inf4)));
        }
#else
        for (int32_t i = 0; i < keys; i++) {
            float c = left_area[i] * (float)(i + 1) + right_area[i] * (float)(n - 1 - i);
            cost[a][i] = i < n - 1 && c == c ? c : INFINITY;
        }
#endif
    }
}

/* Exact SAH over every split of the range sorted along each axis, the
 * references moved once, for the axis chosen. The children's boxes come
 * from the sweep (their centroid boxes are not needed: they are small too).
 * No branch depends on the data but the leaf or split decision. The three
 * axes are sorted together by one network, a key per axis: the centroid's
 * float bits made to order as integers, the low four bits replaced by the
 * position (unique keys; centroids within 16 ulps order by position, as
 * equal ones do: the order depends on the input order only). */
static void split_small(builder *bd, int32_t start, int32_t end, const box4 *bounds, split_t *sp) {
    int32_t n = end - start;
    prim_ref *r = bd->refs + start;
    f4 head[BVH_SWEEP_MAX], lo[BVH_SMALL_KEYS], hi[BVH_SMALL_KEYS];  /* head: lo and the id, to move */
    const int wide = n > 8;
    const int32_t keys = wide ? 12 : 8;
    uint8_t ord[3][BVH_SMALL_KEYS];
    for (int32_t i = 0; i < n; i++) {
        head[i] = f4_load(r[i].lo);
        lo[i] = f4_xyz(head[i]);
        hi[i] = ref_hi(&r[i]);
    }
#ifdef BVH_SSE
    __m128i key[12];
    const __m128i low = _mm_set1_epi32(SMALL_KEY_INDEX), magnitude = _mm_set1_epi32(0x7fffffff);
    for (int32_t i = 0; i < n; i++) {
        __m128i b = _mm_castps_si128(f4_add(lo[i], hi[i]));
        b = _mm_xor_si128(b, _mm_and_si128(_mm_srai_epi32(b, 31), magnitude));  /* signed order of the floats */
        key[i] = _mm_or_si128(_mm_andnot_si128(low, b), _mm_set1_epi32(i));
    }
    for (int32_t i = n; i < keys; i++) key[i] = _mm_set1_epi32(INT32_MAX - SMALL_KEY_INDEX + i);  /* after all */
    /* Unrolled, so that the keys stay in registers (a loop over the table
     * passed every comparator's keys through memory). */
#define CMPX(c)                                                                                     \
    do {                                                                                            \
        __m128i *x = &key[net[c][0]], *y = &key[net[c][1]];                                         \
        __m128i swap = _mm_and_si128(_mm_xor_si128(*x, *y), _mm_cmpgt_epi32(*x, *y));               \
        *x = _mm_xor_si128(*x, swap);                                                               \
        *y = _mm_xor_si128(*y, swap);                                                               \
    } while (0)
    if (wide) {
        const uint8_t (*net)[2] = sort12;
        CMPX(0); CMPX(1); CMPX(2); CMPX(3); CMPX(4); CMPX(5); CMPX(6); CMPX(7); CMPX(8); CMPX(9);
        CMPX(10); CMPX(11); CMPX(12); CMPX(13); CMPX(14); CMPX(15); CMPX(16); CMPX(17); CMPX(18); CMPX(19);
        CMPX(20); CMPX(21); CMPX(22); CMPX(23); CMPX(24); CMPX(25); CMPX(26); CMPX(27); CMPX(28); CMPX(29);
        CMPX(30); CMPX(31); CMPX(32); CMPX(33); CMPX(34); CMPX(35); CMPX(36); CMPX(37); CMPX(38);
    } else {
        const uint8_t (*net)[2] = sort8;
        CMPX(0); CMPX(1); CMPX(2); CMPX(3); CMPX(4); CMPX(5); CMPX(6); CMPX(7); CMPX(8); CMPX(9);
        CMPX(10); CMPX(11); CMPX(12); CMPX(13); CMPX(14); CMPX(15); CMPX(16); CMPX(17); CMPX(18);
    }
#undef CMPX
    for (int32_t i = 0; i < keys; i++) {
        int32_t k[4];
        _mm_storeu_si128((__m128i *)k, key[i]);
        for (int a = 0; a < 3; a++) ord[a][i] = (uint8_t)(k[a] & SMALL_KEY_INDEX);
    }
#else
    const uint8_t (*net)[2] = wide ? sort12 : sort8;
    const int comparators = wide ? 39 : 19;
    int32_t key[12][3];
    for (int32_t i = 0; i < n; i++) {
        float c[4];
        f4_store(c, f4_add(lo[i], hi[i]));
        for (int a = 0; a < 3; a++) {
            int32_t b;
            memcpy(&b, &c[a], sizeof(b));
            b ^= -(int32_t)(b < 0) & 0x7fffffff;  /* as the SIMD version */
            key[i][a] = (b & ~SMALL_KEY_INDEX) | i;
        }
    }
    for (int32_t i = n; i < keys; i++)
        for (int a = 0; a < 3; a++) key[i][a] = INT32_MAX - SMALL_KEY_INDEX + i;
    for (int c = 0; c < comparators; c++)
        for (int a = 0; a < 3; a++) {
            int32_t *x = &key[net[c][0]][a], *y = &key[net[c][1]][a];
            if (*x > *y) { int32_t t = *x; *x = *y; *y = t; }
        }
    for (int32_t i = 0; i < keys; i++)
        for (int a = 0; a < 3; a++) ord[a][i] = (uint8_t)(key[i][a] & SMALL_KEY_INDEX);
#endif
    float best_cost = INFINITY;
    int best_axis = -1;
    int32_t best_i = -1;
    float cost[3][BVH_SMALL_KEYS];
    for (int32_t i = n; i < keys; i++) {  /* the padding keys' boxes: empty, they grow no sweep */
        lo[i] = f4_splat(INFINITY);
        hi[i] = f4_splat(-INFINITY);
    }
    if (wide) {
        small_costs(lo, hi, ord, n, 12, cost);
    } else {
        small_costs(lo, hi, ord, n, 8, cost);
        for (int a = 0; a < 3; a++)
            for (int32_t i = 8; i < BVH_SMALL_KEYS; i++) cost[a][i] = INFINITY;
    }
    int32_t k = first_least(&cost[0][0], 3 * BVH_SMALL_KEYS, &best_cost);
    if (k >= 0) { best_axis = k / BVH_SMALL_KEYS; best_i = k % BVH_SMALL_KEYS; }
    float area = box_half_area(bounds);
    float split_cost = BVH_TRAVERSAL_COST + (area > 0.0f ? best_cost / area : INFINITY);
    if (n <= BVH_MAX_LEAF && !(split_cost < (float)n)) return;  /* stays a leaf */
    if (best_axis < 0) { split_at(bd, start, start + n / 2, end, sp); return; }
    /* The references rewritten in the chosen order from the copies already
     * in registers (no second copy and memcpy back). */
    box4 best_l = box_empty(), best_r = box_empty();
    for (int32_t i = 0; i < n; i++) {
        int32_t k = ord[best_axis][i];
        box_grow(i <= best_i ? &best_l : &best_r, lo[k], hi[k]);
        f4_store(r[i].lo, head[k]);
        f4_store(r[i].hi, hi[k]);
    }
    split_set(sp, start + best_i + 1, &best_l, &best_r);
}

/* The bin of a centroid, doubled (lo + hi: the same bins for less work):
 * c >= clo exactly (clo is the node's box's lo doubled, and rounding is
 * monotone),
 * so f is in [0, inf] or NaN (inf - inf), and min maps NaN to the last bin.
 * The binning and the partition must agree on it: the partition's ref_left
 * is the same expression, on one axis, without the bin index. */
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

/* 1 when the centroid's bin on axis is at most split_bin, by bin_of's
 * expression on that axis alone: for x = (c - clo) * scale >= 0, trunc(min(x,
 * last)) <= split_bin < last exactly when x < split_bin + 1, and a NaN x
 * (bin_of's last bin) is not below it. */
static inline int32_t ref_left(const prim_ref *p, int axis, float clo, float scale, float below) {
    return (p->lo[axis] + p->hi[axis] - clo) * scale < below;
}

/* Lomuto's partition without a branch on the side (a mesh's or a soup's
 * sides are unpredictable): every reference is swapped with the first one
 * not yet known to go left, and the boundary moves by the side, 0 or 1. The
 * left side keeps its order, the right one is rotated: the order depends on
 * the input order only, and the next levels' strided samples stay spread
 * over the node (a Hoare partition scatters them: SAH +2.8% on the sphere).
 * Returns the first reference on the right. */
#if defined(__GNUC__) || defined(__clang__)
__attribute__((always_inline))
#endif
static inline int32_t partition_loop(prim_ref *w, int32_t start, int32_t end, int axis, float c0, float s0,
                                     float below, int ahead) {
    int32_t j = start;
    for (int32_t i = start; i < end; i++) {
        if (ahead && i + BVH_PREFETCH < end) prefetch_write(&w[i + BVH_PREFETCH]);
        f4 lo = f4_load(w[i].lo), hi = f4_load(w[i].hi);
        int32_t left = ref_left(&w[i], axis, c0, s0, below);
        f4 jlo = f4_load(w[j].lo), jhi = f4_load(w[j].hi);
        f4_store(w[i].lo, jlo); f4_store(w[i].hi, jhi);
        f4_store(w[j].lo, lo); f4_store(w[j].hi, hi);
        j += left;
    }
    return j;
}

/* The references of a node larger than the caches are asked for ahead
 * (1.5-1.9% of the build); a smaller one's are cached, and asking would
 * cost 3 instructions a reference. */
static int32_t partition_refs(prim_ref *w, int32_t start, int32_t end, const float *clo, const float *scale,
                              int axis, int32_t split_bin) {
    const float c0 = clo[axis], s0 = scale[axis], below = (float)(split_bin + 1);
    if (end - start > BVH_CACHED_REFS) return partition_loop(w, start, end, axis, c0, s0, below, 1);
    return partition_loop(w, start, end, axis, c0, s0, below, 0);
}

/* One reference into one set of bins, on all three axes. */
static inline void bin_ref(box4 bins[3][BVH_BINS], int32_t counts[3][BVH_BINS], const prim_ref *p, f4 lo4,
                           f4 scale4, f4 last) {
    int32_t x, y, z;
    f4 lo = ref_lo(p), hi = ref_hi(p);
    bin_xyz(f4_add(lo, hi), lo4, scale4, last, &x, &y, &z);
    box_grow(&bins[0][x], lo, hi);
    box_grow(&bins[1][y], lo, hi);
    box_grow(&bins[2][z], lo, hi);
    counts[0][x]++; counts[1][y]++; counts[2][z]++;
}

/* Bins the references from i on in pairs, every stride-th, the pair's
 * second into the second set; returns where it stopped (at most one
 * reference short of end). Inlined into two calls: a sampled node's, which
 * asks for its scattered references ahead, and a whole node's, whose
 * references the caches hold and which asks for nothing. The two
 * references' updates are interleaved by hand: as two bin_ref calls the
 * build took 1.02-1.03x the time. */
#if defined(__GNUC__) || defined(__clang__)
__attribute__((always_inline))
#endif
static inline int32_t bin_two_sets(box4 bins[3][BVH_BINS], int32_t counts[3][BVH_BINS], box4 bins1[3][BVH_BINS],
                                   int32_t counts1[3][BVH_BINS], const prim_ref *r, int32_t i, int32_t end,
                                   int32_t stride, f4 lo4, f4 scale4, f4 last, int ahead) {
    for (; i + stride < end; i += 2 * stride) {
        if (ahead && i + (BVH_PREFETCH + 1) * stride < end) {
            prefetch_read(&r[i + BVH_PREFETCH * stride]);
            prefetch_read(&r[i + (BVH_PREFETCH + 1) * stride]);
        }
        int32_t x0, y0, z0, x1, y1, z1;
        f4 lo0 = ref_lo(&r[i]), hi0 = ref_hi(&r[i]);
        f4 lo1 = ref_lo(&r[i + stride]), hi1 = ref_hi(&r[i + stride]);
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
    return i;
}

/* Every how many references a node of n > BVH_BIN_WHOLE references bins
 * (1 for a node up to twice that). */
static inline int32_t sample_stride(int32_t n) {
    int32_t samples = n / 8;
    samples = samples < BVH_BIN_WHOLE ? BVH_BIN_WHOLE : samples > BVH_BIN_SAMPLES ? BVH_BIN_SAMPLES : samples;
    return n / samples;
}

/* A node's split by binned SAH (a leaf: sp->mid < 0); bounds is its box,
 * NULL for a sampled node (more than BVH_BIN_WHOLE references), whose box
 * comes from its children's once they are built: its samples' box goes to
 * *sample_box meanwhile. */
static void split_binned(builder *bd, int32_t start, int32_t end, const box4 *bounds, int depth, split_t *sp,
                         box4 *sample_box) {
    int32_t n = end - start;
    sp->mid = -1;
    if (n <= bd->leaf_tris) return;
    if (depth >= BVH_MAX_SAH_DEPTH) {
        if (n > BVH_MAX_LEAF) split_at(bd, start, start + n / 2, end, sp);
        return;
    }
    if (n <= BVH_SWEEP_MAX) { split_small(bd, start, end, bounds, sp); return; }

    /* Binned SAH over the three axes in one pass. A node larger than
     * BVH_BIN_WHOLE references bins an evenly spaced subset of them
     * (sample_stride): the SAH compares the sides' costs, which a subset of
     * hundreds or thousands estimates as well as the whole range (the
     * counts' relative error is ~1/sqrt(samples per bin)), and the upper
     * levels then cost a partition each instead of a binning and a
     * partition. Its bins are laid over the samples' box (doubled), not
     * over its own, which it does not know: gathering its children's boxes
     * (which the sampled bins would underestimate) in the partition would
     * be a third of its instructions; its box is its children's
     * instead, and a child small enough to be binned whole gets its box
     * from a pass that leaves its references in the cache for its binning.
     * A side with a sampled reference has a reference, so the split still
     * leaves both sides non-empty. */
    const int32_t stride = bounds ? 1 : sample_stride(n);
    const prim_ref *r = bd->refs;
    float clo[4], chi[4], sc[3];
    if (bounds) {
        f4_store(clo, f4_add(bounds->lo, bounds->lo));
        f4_store(chi, f4_add(bounds->hi, bounds->hi));
    } else {
        box4 sb = box_empty();
        for (int32_t k = start; k < end; k += stride) box_grow(&sb, ref_lo(&r[k]), ref_hi(&r[k]));
        *sample_box = sb;
        f4_store(clo, f4_add(sb.lo, sb.lo));
        f4_store(chi, f4_add(sb.hi, sb.hi));
    }
    int any = 0;
    for (int a = 0; a < 3; a++) {
        float ext = chi[a] - clo[a];
        sc[a] = ext > 0.0f ? (float)BVH_BINS / ext : 0.0f;
        if (!(sc[a] < INFINITY)) sc[a] = 0.0f;  /* a denormal extent: no split on this axis */
        any |= sc[a] > 0.0f;
    }
    if (!any) {  /* a point-sized box: no plane separates the triangles */
        if (n > BVH_MAX_LEAF) split_at(bd, start, start + n / 2, end, sp);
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
    int32_t i = start;
    int two = n >= BVH_TWO_SETS;
    if (two)
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < BVH_BINS; b++) {
                bins1[a][b] = box_empty();
                counts1[a][b] = 0;
            }
    for (; i + stride < end && !two; i += stride) bin_ref(bins, counts, &r[i], lo4, scale4, last);
    if (stride > 1)
        i = bin_two_sets(bins, counts, bins1, counts1, r, i, end, stride, lo4, scale4, last, 1);
    else
        i = bin_two_sets(bins, counts, bins1, counts1, r, i, end, 1, lo4, scale4, last, 0);
    if (i < end) bin_ref(bins, counts, &r[i], lo4, scale4, last);
    if (two)
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < BVH_BINS; b++) box_grow(&bins[a][b], bins1[a][b].lo, bins1[a][b].hi);
    /* Each axis's costs, +inf for no split (an axis without extent, or a
     * side without triangles), then the first least of them all. */
    float cost[3][BVH_BINS];
    for (int a = 0; a < 3; a++) {
        if (!(sc[a] > 0.0f)) {
            for (int b = 0; b < BVH_BINS; b++) cost[a][b] = INFINITY;
            continue;
        }
        /* As in split_small, indexed by the split (after bin b: left of it
         * bins 0..b, right b+1..); a side's box is empty only with no
         * triangle on it, and then its area is not used. */
        f4 ext_r[BVH_BINS], ext_l[BVH_BINS];
        float right_area[BVH_BINS], left_area[BVH_BINS];
        box4 acc = box_empty();
        ext_r[BVH_BINS - 1] = ext_l[BVH_BINS - 1] = f4_splat(0.0f);  /* no split past the last bin */
        for (int b = BVH_BINS - 1; b > 0; b--) {
            box_grow(&acc, bins[a][b].lo, bins[a][b].hi);
            ext_r[b - 1] = f4_sub(acc.hi, acc.lo);
        }
        acc = box_empty();
        for (int b = 0; b < BVH_BINS - 1; b++) {
            box_grow(&acc, bins[a][b].lo, bins[a][b].hi);
            ext_l[b] = f4_sub(acc.hi, acc.lo);
        }
        half_areas(ext_r, BVH_BINS, right_area);
        half_areas(ext_l, BVH_BINS, left_area);
        /* The left counts are the bins' running sum (both sets'), the right
         * ones the rest, both kept in registers: arrays of them, stored one
         * at a time just before loads of four, made every load wait for
         * its stores. */
#ifdef BVH_SSE
        const __m128i zero = _mm_setzero_si128();
        __m128i left[BVH_BINS / 4], carry = zero;
        for (int g = 0; g < BVH_BINS / 4; g++) {
            __m128i x = _mm_loadu_si128((const __m128i *)&counts[a][4 * g]);
            if (two) x = _mm_add_epi32(x, _mm_loadu_si128((const __m128i *)&counts1[a][4 * g]));
            x = _mm_add_epi32(x, _mm_slli_si128(x, 4));
            x = _mm_add_epi32(x, _mm_slli_si128(x, 8));
            left[g] = x = _mm_add_epi32(x, carry);
            carry = _mm_shuffle_epi32(x, _MM_SHUFFLE(3, 3, 3, 3));
        }
        for (int g = 0; g < BVH_BINS / 4; g++) {
            __m128i lc = left[g], rc = _mm_sub_epi32(carry, lc);
            __m128 k = _mm_add_ps(_mm_mul_ps(_mm_loadu_ps(left_area + 4 * g), _mm_cvtepi32_ps(lc)),
                                  _mm_mul_ps(_mm_loadu_ps(right_area + 4 * g), _mm_cvtepi32_ps(rc)));
            __m128 ok = _mm_and_ps(_mm_castsi128_ps(_mm_and_si128(_mm_cmpgt_epi32(lc, zero), _mm_cmpgt_epi32(rc, zero))),
                                   _mm_cmpord_ps(k, k));
            _mm_storeu_ps(&cost[a][4 * g], _mm_or_ps(_mm_and_ps(ok, k), _mm_andnot_ps(ok, _mm_set1_ps(INFINITY))));
        }
#else
        int32_t left[BVH_BINS], total = 0;
        for (int b = 0; b < BVH_BINS; b++) left[b] = total += counts[a][b] + (two ? counts1[a][b] : 0);
        for (int b = 0; b < BVH_BINS; b++) {
            float k = left_area[b] * (float)left[b] + right_area[b] * (float)(total - left[b]);
            cost[a][b] = left[b] > 0 && total - left[b] > 0 && k == k ? k : INFINITY;
        }
#endif
    }
    float best_cost;
    int best_axis = -1, best_bin = -1;
    int32_t k = first_least(&cost[0][0], 3 * BVH_BINS, &best_cost);
    if (k >= 0) { best_axis = k / BVH_BINS; best_bin = k % BVH_BINS; }
    if (n <= BVH_MAX_LEAF) {
        float area = box_half_area(bounds);
        if (!(BVH_TRAVERSAL_COST + (area > 0.0f ? best_cost / area : INFINITY) < (float)n)) return;
    }
    if (best_axis < 0) { split_at(bd, start, start + n / 2, end, sp); return; }

    /* In-place partition by the same bin expression: the children's boxes
     * are the bins' (a sampled node's: found by the children). */
    i = partition_refs(bd->refs, start, end, clo, sc, best_axis, best_bin);
    if (i == start || i == end) {  /* cannot happen with one bin expression; never loop on it */
        split_at(bd, start, start + n / 2, end, sp);
        return;
    }
    if (stride > 1) {
        split_set(sp, i, NULL, NULL);
        return;
    }
    box4 lb = box_empty(), rb = box_empty();
    for (int b = 0; b <= best_bin; b++) box_grow(&lb, bins[best_axis][b].lo, bins[best_axis][b].hi);
    for (int b = best_bin + 1; b < BVH_BINS; b++) box_grow(&rb, bins[best_axis][b].lo, bins[best_axis][b].hi);
    split_set(sp, i, &lb, &rb);
}

/* A node of the binary tree, decided (split or leaf) but not stored: the
 * 4-wide tree's nodes are made of these directly. Its box is exact, but a
 * sampled node's, which is its samples' box until its subtree is built. */
typedef struct {
    int32_t start, end;
    int depth;
    float area;            /* of box: which slot to open first */
    box4 box;
    split_t split;
} bin_node;

/* bounds: the node's box, or NULL (then found here, or for a sampled node
 * from its children once they are built). */
static void decide(builder *bd, bin_node *b, int32_t start, int32_t end, const box4 *bounds, int depth) {
    b->start = start;
    b->end = end;
    b->depth = depth;
    if (end - start > BVH_BIN_WHOLE && depth < BVH_MAX_SAH_DEPTH) {
        split_binned(bd, start, end, NULL, depth, &b->split, &b->box);  /* always split: n > BVH_MAX_LEAF */
    } else {
        b->box = bounds ? *bounds : range_box(bd->refs, start, end);
        split_binned(bd, start, end, &b->box, depth, &b->split, NULL);
    }
    b->area = box_half_area(&b->box);
}

/* A node's boxes into its rows (lo x, y, z, hi x, y, z; width floats
 * each), four slots at a time. */
static void store_bounds(float *rows, int width, const box4 *box) {
    for (int g = 0; g < width; g += 4) {
#ifdef BVH_SSE
        __m128 a = box[g].lo, b = box[g + 1].lo, c = box[g + 2].lo, d = box[g + 3].lo;
        _MM_TRANSPOSE4_PS(a, b, c, d);
        _mm_store_ps(rows + g, a); _mm_store_ps(rows + width + g, b); _mm_store_ps(rows + 2 * width + g, c);
        a = box[g].hi; b = box[g + 1].hi; c = box[g + 2].hi; d = box[g + 3].hi;
        _MM_TRANSPOSE4_PS(a, b, c, d);
        _mm_store_ps(rows + 3 * width + g, a); _mm_store_ps(rows + 4 * width + g, b); _mm_store_ps(rows + 5 * width + g, c);
#else
        for (int k = g; k < g + 4; k++)
            for (int a = 0; a < 3; a++) { rows[a * width + k] = box[k].lo.v[a]; rows[(3 + a) * width + k] = box[k].hi.v[a]; }
#endif
    }
}

/* Half the surface area of the box lo..hi, in double: the SAH sums. */
static double half_area_d(const float lo[3], const float hi[3]) {
    double x = (double)hi[0] - lo[0], y = (double)hi[1] - lo[1], z = (double)hi[2] - lo[2];
    return x * y + y * z + z * x;
}

static double box_half_area_d(const box4 *b) {
    float lo[4], hi[4];
    f4_store(lo, b->lo);
    f4_store(hi, b->hi);
    return half_area_d(lo, hi);
}

/* Fills wide node wi (at level `level`) from the decided node self, and
 * returns self's exact box. Starting from self, the interior slot of
 * largest area is replaced by its two children until there are width or
 * only leaves (the collapse of Dammertz et al., "Shallow Bounding Volume
 * Hierarchies for Fast SIMD Ray Tracing of Incoherent Rays", EGSR 2008,
 * with Embree's choice in its wide SAH builders, bvh_builder_sah.h: the
 * largest box is the one a ray most likely enters, so opening it saves the
 * most visits); a sampled node is judged by its samples' box. The interior
 * slots' nodes are allocated together, then filled depth first. Every
 * interior node holds more than its leaves (4 or 7) triangles (split_binned),
 * so a tree of n triangles has at most (n + 2) / 3 wide nodes (a node with
 * an interior slot has four slots or more; one of leaves only, five triangles or
 * more): bd->cap; -1 past it, which would be a bug. The binary tree's SAH
 * sum (MacDonald & Booth 1990: the expected cost of a ray through the
 * root's box, 1 per node visited and 1 per triangle tested, each weighted
 * by the node's area over the root's) takes each binary node once, as a
 * leaf slot or as an opened node, from its exact box. */
static int build_wide(builder *bd, const bin_node *self, int32_t wi, int32_t level, box4 *box_out);

/* One of the root's subtrees, built by build_wide into nodes of its own:
 * its root at 0, the rest from 1 on, in the order the one-thread build
 * gives them. */
typedef struct {
    builder bd;
    bin_node self;
    int32_t level;
    box4 box;
    int rc;
} subtree_job;

typedef struct {
    subtree_job *jobs;
    const int *order;      /* the jobs, largest first */
    int count;
    atomic_int next;
} subtree_queue;

static void *subtree_worker(void *arg) {
    subtree_queue *q = arg;
    for (;;) {
        int k = atomic_fetch_add(&q->next, 1);
        if (k >= q->count) return NULL;
        subtree_job *j = &q->jobs[q->order[k]];
        j->rc = build_wide(&j->bd, &j->self, 0, j->level, &j->box);
    }
}

/* build_wide's recursion into the interior slots of the root's node, on
 * threads: each subtree in nodes of its own, then copied into bd's where
 * the one-thread build would have put them (its root at child_of[k], its
 * other nodes in order from bd->next on, slot after slot), their interior
 * children renumbered. bd's SAH sum adds theirs in slot order (the same
 * terms, another association). */
static int build_subtrees(builder *bd, const bin_node *slot, const int32_t *count, const int32_t *child_of, int n,
                          int32_t level, box4 *box) {
    subtree_job jobs[8];
    int index[8], order[8], njobs = 0;
    for (int k = 0; k < n; k++) {
        if (count[k] >= 0) continue;
        subtree_job *j = &jobs[njobs];
        int32_t tris = slot[k].end - slot[k].start;
        j->bd = (builder){bd->refs, NULL, 1, (int32_t)(((int64_t)tris + 2) / 3), 0, 0.0, 0, bd->width, bd->leaf_tris};
        j->bd.out = aligned_alloc(64, node_size(bd->width) * (size_t)j->bd.cap);
        j->self = slot[k];
        j->level = level;
        j->rc = -1;
        index[njobs] = k;
        order[njobs] = njobs;
        if (!j->bd.out) {
            for (int i = 0; i < njobs; i++) free(jobs[i].bd.out);
            return -1;
        }
        njobs++;
    }
    for (int a = 1; a < njobs; a++)  /* largest first: the threads end together */
        for (int b = a; b > 0 && jobs[order[b]].self.end - jobs[order[b]].self.start >
                                  jobs[order[b - 1]].self.end - jobs[order[b - 1]].self.start; b--) {
            int t = order[b]; order[b] = order[b - 1]; order[b - 1] = t;
        }
    subtree_queue q = {jobs, order, njobs, 0};
#if defined(_SC_NPROCESSORS_ONLN)
    long cpus = sysconf(_SC_NPROCESSORS_ONLN);
#else
    long cpus = 2;
#endif
    int extra = (int)(cpus < njobs ? cpus : njobs) - 1;
    pthread_t th[7];
    int started = 0;
    for (; started < extra; started++)
        if (pthread_create(&th[started], NULL, subtree_worker, &q) != 0) break;  /* fewer threads: still built */
    subtree_worker(&q);
    for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
    int rc = 0;
    for (int i = 0; i < njobs; i++) {
        subtree_job *j = &jobs[i];
        if (j->rc != 0 || bd->next + (j->bd.next - 1) > bd->cap) { rc = -1; continue; }
        if (rc) continue;
        int32_t base = bd->next, root = child_of[index[i]];
        size_t size = node_size(bd->width);
        for (int32_t local = 0; local < j->bd.next; local++) {
            int32_t at = local == 0 ? root : base + local - 1;
            memcpy((char *)bd->out + size * (size_t)at, (const char *)j->bd.out + size * (size_t)local, size);
            float *rows;
            int32_t *child, *cnt;
            node_parts(bd->out, bd->width, at, &rows, &child, &cnt);
            for (int c = 0; c < bd->width; c++)
                if (cnt[c] < 0) child[c] = base + child[c] - 1;
        }
        bd->next += j->bd.next - 1;
        bd->sah += j->bd.sah;
        if (j->bd.max_depth > bd->max_depth) bd->max_depth = j->bd.max_depth;
        box[index[i]] = j->box;
    }
    for (int i = 0; i < njobs; i++) free(jobs[i].bd.out);
    return rc;
}

static int build_wide(builder *bd, const bin_node *self, int32_t wi, int32_t level, box4 *box_out) {
    bin_node slot[8];
    int8_t from[8], up[7];  /* the opened node each slot, and each opened node, came from (-1: none) */
    box4 opened_box[7], box[8];
    const int width = bd->width;
    int n = 1, opened = 0;
    slot[0] = *self;
    from[0] = -1;
    while (n < width) {
        int best = -1;
        float best_area = 0.0f;
        for (int k = 0; k < n; k++) {
            if (slot[k].split.mid < 0) continue;
            if (best < 0 || slot[k].area > best_area) { best = k; best_area = slot[k].area; }
        }
        if (best < 0) break;
        /* The right child first: the left one is decided in the opened
         * node's place, from its split's lb (decide reads its bounds before
         * it writes its split). */
        bin_node *b = &slot[best];
        const int32_t start = b->start, mid = b->split.mid, end = b->end;
        const int boxed = b->split.boxed, depth = b->depth + 1;
        up[opened] = from[best];
        opened_box[opened] = box_empty();
        decide(bd, &slot[n], mid, end, boxed ? &b->split.rb : NULL, depth);
        decide(bd, b, start, mid, boxed ? &b->split.lb : NULL, depth);
        from[best] = from[n] = (int8_t)opened++;
        n++;
    }
    if (level > bd->max_depth) bd->max_depth = level;
    int32_t child = bd->next;
    for (int k = 0; k < n; k++) bd->next += slot[k].split.mid >= 0;
    if (bd->next > bd->cap) return -1;
    int32_t child_of[8] = {0}, count[8] = {0};  /* empty slots: leaves of 0 */
    for (int k = 0; k < n; k++) {
        if (slot[k].split.mid >= 0) {
            child_of[k] = child++;
            count[k] = -1;
        } else {
            child_of[k] = slot[k].start;
            count[k] = slot[k].end - slot[k].start;
            box[k] = slot[k].box;
            bd->sah += box_half_area_d(&box[k]) * count[k];
        }
    }
    for (int k = n; k < width; k++) box[k] = box_empty();
    if (level == 1 && bd->parallel && self->end - self->start >= BVH_PARALLEL_MIN) {
        if (build_subtrees(bd, slot, count, child_of, n, level + 1, box) != 0) return -1;
    } else {
        for (int k = 0; k < n; k++)
            if (count[k] < 0 && build_wide(bd, &slot[k], child_of[k], level + 1, &box[k]) != 0) return -1;
    }
    box4 all = box_empty();
    for (int k = 0; k < n; k++) {
        box_grow(&all, box[k].lo, box[k].hi);
        if (from[k] >= 0) box_grow(&opened_box[from[k]], box[k].lo, box[k].hi);
    }
    float *rows;
    int32_t *w_child, *w_count;
    node_parts(bd->out, width, wi, &rows, &w_child, &w_count);
    store_bounds(rows, width, box);
    memcpy(w_child, child_of, sizeof(int32_t) * (size_t)width);
    memcpy(w_count, count, sizeof(int32_t) * (size_t)width);
    /* An opened node's children were opened after it: its box is complete
     * when the later ones have been added to it. */
    for (int j = opened - 1; j >= 0; j--) {
        if (up[j] >= 0) box_grow(&opened_box[up[j]], opened_box[j].lo, opened_box[j].hi);
        bd->sah += box_half_area_d(&opened_box[j]) * BVH_TRAVERSAL_COST;
    }
    *box_out = all;
    return 0;
}

/* The arrays of a build of n triangles. The references live in the
 * leaf-order vertices' allocation (36 bytes a triangle, 32 for a
 * reference), dead once their ids are read: one large allocation instead of
 * two, and half the fresh pages. The wide nodes get room for build_wide's
 * bound, shrunk once it has filled them (pages never written are never
 * given memory). */
_Static_assert(sizeof(prim_ref) <= 9 * sizeof(float), "the references fit in tri_verts");
typedef struct {
    float *tv;
    int32_t *idx;
    void *nodes;           /* room for cap nodes of the widest type the build may need */
    int32_t cap;
} build_arrays;

static void build_free(build_arrays *a) {
    free(a->tv); free(a->idx); free(a->nodes);
}

static int build_alloc(int32_t n, build_arrays *a) {
    a->tv = malloc(sizeof(float) * 9 * (size_t)n);
    a->idx = malloc(sizeof(int32_t) * (size_t)n);
    a->cap = (int32_t)(((int64_t)n + 2) / 3);
    a->nodes = aligned_alloc(64, node_size(n >= BVH8_MIN_TRIS ? 8 : 4) * (size_t)a->cap);
    if (!a->tv || !a->idx || !a->nodes) {
        build_free(a);
        return -1;
    }
    advise_huge_pages(a->tv, sizeof(float) * 9 * (size_t)n);
    advise_huge_pages(a->nodes, node_size(n >= BVH8_MIN_TRIS ? 8 : 4) * (size_t)a->cap);  /* fewer page faults */
    return 0;
}

static void ref_set(prim_ref *p, f4 lo, f4 hi, int32_t id, box4 *bounds) {
    f4_store(p->lo, lo);
    f4_store(p->hi, hi);
    p->id = id;
    box_grow(bounds, lo, hi);
}

/* Where the corners of triangle id are: 9 floats a triangle (rows), or a
 * mesh's vertices and corner indices. */
typedef struct {
    const float *rows;
    const float *vert;
    const int32_t *tris;
} tri_source;

/* The wide nodes shrunk to their count (realloc; copied only if that
 * moved them off their alignment). Filling a scratch array and copying it
 * touched twice the pages. */
static void *shrink_nodes(void *nodes, int width, int32_t count) {
    size_t bytes = node_size(width) * (size_t)count;
    void *shrunk = realloc(nodes, bytes);
    if (shrunk) nodes = shrunk;  /* else the larger array stays */
    if ((uintptr_t)nodes % 64 != 0) {  /* realloc promises less alignment */
        void *aligned = aligned_alloc(64, bytes);
        if (aligned) memcpy(aligned, nodes, bytes);
        free(nodes);
        nodes = aligned;
    }
    return nodes;
}

/* Builds over the n references in a->tv (bounds: their box), then fills
 * it with the corners in leaf order. The arrays go to bvh; 0, or -1
 * (everything freed). */
static int build_over_refs(bvh_t *bvh, build_arrays *a, int32_t n, const box4 *bounds, const tri_source *src,
                           int parallel) {
    float *tv = a->tv;
    int32_t *idx = a->idx;
    prim_ref *refs = (prim_ref *)(void *)tv;
    /* The width by the triangles kept (n), which the arrays, sized by the
     * mesh's own count, have room for. */
    const int width = n >= BVH8_MIN_TRIS ? 8 : 4;
    builder bd = {refs, a->nodes, 1, a->cap, 1, 0.0, parallel, width, width == 8 ? BVH8_LEAF_TRIS : BVH4_LEAF_TRIS};
    bin_node root;
    box4 box;
    decide(&bd, &root, 0, n, bounds, 0);
    if (build_wide(&bd, &root, 0, 1, &box) != 0) {
        build_free(a);
        return -1;
    }
    for (int32_t i = 0; i < n; i++) idx[i] = refs[i].id;
    /* The gather reads rows at random: ask for them ahead. */
    if (src->rows) {
        for (int32_t i = 0; i < n; i++) {
            if (i + BVH_PREFETCH < n) prefetch_read(src->rows + 9 * (size_t)idx[i + BVH_PREFETCH]);
            memcpy(tv + 9 * (size_t)i, src->rows + 9 * (size_t)idx[i], 9 * sizeof(float));
        }
    } else {
        /* Two levels ahead: a triangle's indices, then (once they are
         * cached) its corners. */
        for (int32_t i = 0; i < n; i++) {
            if (i + 2 * BVH_PREFETCH < n) prefetch_read(src->tris + 3 * (size_t)idx[i + 2 * BVH_PREFETCH]);
            if (i + BVH_PREFETCH < n) {
                const int32_t *u = src->tris + 3 * (size_t)idx[i + BVH_PREFETCH];
                for (int c = 0; c < 3; c++) prefetch_read(src->vert + 3 * (size_t)u[c]);
            }
            const int32_t *t = src->tris + 3 * (size_t)idx[i];
            for (int c = 0; c < 3; c++) memcpy(tv + 9 * (size_t)i + 3 * c, src->vert + 3 * (size_t)t[c], 3 * sizeof(float));
        }
    }
    bvh->tri_verts = tv;
    bvh->tri_index = idx;
    float lo[4], hi[4];
    f4_store(lo, box.lo);
    f4_store(hi, box.hi);
    for (int k = 0; k < 3; k++) { bvh->bmin[k] = lo[k]; bvh->bmax[k] = hi[k]; }
    double root_area = box_half_area_d(&box);
    bvh->sah = root_area > 0.0 ? bd.sah / root_area : 0.0;
    bvh->depth = bd.max_depth;
    bvh->node_count = bd.next;
    bvh->width = width;
    void *nodes = shrink_nodes(a->nodes, width, bd.next);
    if (width == 8) bvh->nodes8 = nodes;
    else bvh->nodes = nodes;
    if (!nodes) {
        bvh_free(bvh);
        return -1;
    }
    return 0;
}

/* A deforming triangle's box over its steps (their union bounds the
 * triangle at every time between them: it lies in the hull of its corners,
 * each between its two steps), widened by 4 ulps of its largest coordinate
 * for motion_lerp's rounding; 0, or -1 if a corner is not finite at some
 * step. */
static int motion_ref_box(const float *motion_vert, int32_t nv, int32_t steps, const int32_t *t, f4 *lo, f4 *hi) {
    f4 l = f4_splat(INFINITY), h = f4_splat(-INFINITY);
    for (int32_t s = 0; s < steps; s++)
        for (int c = 0; c < 3; c++) {
            const float *p = motion_vert + 3 * ((size_t)s * (size_t)nv + (size_t)t[c]);
            if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2])) return -1;
            f4 q = f4_set(p[0], p[1], p[2]);
            l = f4_min(l, q);
            h = f4_max(h, q);
        }
    float a[4], b[4];
    f4_store(a, l);
    f4_store(b, h);
    for (int k = 0; k < 3; k++) {
        float m = fabsf(a[k]) > fabsf(b[k]) ? fabsf(a[k]) : fabsf(b[k]);
        float pad = 4.0f * FLT_EPSILON * m;
        a[k] -= pad;
        b[k] += pad;
    }
    *lo = f4_set(a[0], a[1], a[2]);
    *hi = f4_set(b[0], b[1], b[2]);
    return 0;
}

static int build_mesh(bvh_t *bvh, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                      const int32_t *tri_mat, int32_t nm, const float *motion_vert, int32_t steps, int32_t *keep,
                      int32_t *kept, int64_t *dropped_nonfinite, int64_t *dropped_degenerate, int32_t *bad_tri);

int bvh_build_mesh(bvh_t *bvh, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                   const int32_t *tri_mat, int32_t nm, int32_t *keep, int32_t *kept, int64_t *dropped_nonfinite,
                   int64_t *dropped_degenerate, int32_t *bad_tri) {
    return build_mesh(bvh, vert, nv, tris, nt, tri_mat, nm, NULL, 0, keep, kept, dropped_nonfinite,
                      dropped_degenerate, bad_tri);
}

int bvh_build_mesh_motion(bvh_t *bvh, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                          const int32_t *tri_mat, int32_t nm, const float *motion_vert, int32_t steps,
                          int32_t *keep, int32_t *kept, int64_t *dropped_nonfinite, int64_t *dropped_degenerate,
                          int32_t *bad_tri) {
    return build_mesh(bvh, vert, nv, tris, nt, tri_mat, nm, steps >= 2 ? motion_vert : NULL, steps, keep, kept,
                      dropped_nonfinite, dropped_degenerate, bad_tri);
}

static int build_mesh(bvh_t *bvh, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                      const int32_t *tri_mat, int32_t nm, const float *motion_vert, int32_t steps, int32_t *keep,
                      int32_t *kept, int64_t *dropped_nonfinite, int64_t *dropped_degenerate, int32_t *bad_tri) {
    memset(bvh, 0, sizeof(*bvh));
    *kept = 0;
    if (nt <= 0) return 0;
    build_arrays ba;
    if (build_alloc(nt, &ba) != 0) return -1;
    /* Validated and made references in one pass: no copy of the corners. */
    prim_ref *refs = (prim_ref *)(void *)ba.tv;
    box4 bounds = box_empty();
    int32_t k = 0;
    for (int32_t i = 0; i < nt; i++) {
        const int32_t *t = tris + 3 * (size_t)i;
        int rc = (uint32_t)tri_mat[i] >= (uint32_t)nm ? BVH_BAD_MATERIAL
               : (uint32_t)t[0] >= (uint32_t)nv || (uint32_t)t[1] >= (uint32_t)nv || (uint32_t)t[2] >= (uint32_t)nv
                   ? BVH_BAD_VERTEX : 0;
        if (rc != 0) {
            *bad_tri = i;
            build_free(&ba);
            return rc;
        }
        const float *a = vert + 3 * (size_t)t[0], *b = vert + 3 * (size_t)t[1], *c = vert + 3 * (size_t)t[2];
        f4 c0 = f4_set(a[0], a[1], a[2]), c1 = f4_set(b[0], b[1], b[2]), c2 = f4_set(c[0], c[1], c[2]);
        /* x - x is NaN exactly when x is not finite. */
        if (!f4_ordered(f4_add(f4_add(f4_sub(c0, c0), f4_sub(c1, c1)), f4_sub(c2, c2)))) {
            (*dropped_nonfinite)++;
            continue;
        }
        vec3 p0 = v3(a[0], a[1], a[2]);
        vec3 nrm = vcross(vsub(v3(b[0], b[1], b[2]), p0), vsub(v3(c[0], c[1], c[2]), p0));
        float a2 = vdot(nrm, nrm);
        if (!(a2 > 0.0f) || !isfinite(a2)) { (*dropped_degenerate)++; continue; }
        if (motion_vert) {
            f4 lo, hi;
            if (motion_ref_box(motion_vert, nv, steps, t, &lo, &hi) != 0) { (*dropped_nonfinite)++; continue; }
            ref_set(&refs[k], lo, hi, i, &bounds);
        } else {
            ref_set(&refs[k], f4_min(c0, f4_min(c1, c2)), f4_max(c0, f4_max(c1, c2)), i, &bounds);
        }
        if (keep) keep[k] = i;
        k++;
    }
    *kept = k;
    bvh->tri_count = k;
    if (k == 0) {
        build_free(&ba);
        return 0;
    }
    tri_source src = {NULL, vert, tris};
    if (build_over_refs(bvh, &ba, k, &bounds, &src, 1) != 0) return -1;
    if (!motion_vert) return 0;
    /* The steps of each triangle together, in leaf order. */
    bvh->motion_verts = malloc(sizeof(float) * 9 * (size_t)steps * (size_t)k);
    if (!bvh->motion_verts) {
        bvh_free(bvh);
        return -1;
    }
    for (int32_t i = 0; i < k; i++) {
        const int32_t *t = tris + 3 * (size_t)bvh->tri_index[i];
        for (int32_t s = 0; s < steps; s++)
            for (int c = 0; c < 3; c++)
                memcpy(bvh->motion_verts + 9 * ((size_t)i * (size_t)steps + (size_t)s) + 3 * c,
                       motion_vert + 3 * ((size_t)s * (size_t)nv + (size_t)t[c]), 3 * sizeof(float));
    }
    bvh->motion_steps = steps;
    return 0;
}

static int build_rows(bvh_t *bvh, const float *verts, int32_t tri_count, int parallel) {
    memset(bvh, 0, sizeof(*bvh));
    bvh->tri_count = tri_count;
    if (tri_count <= 0) return 0;
    build_arrays ba;
    if (build_alloc(tri_count, &ba) != 0) return -1;
    prim_ref *refs = (prim_ref *)(void *)ba.tv;
    box4 bounds = box_empty();
    for (int32_t i = 0; i < tri_count; i++) {
        const float *t = verts + 9 * (size_t)i;
        /* Corners as four floats: the third's lane 3 is the next triangle's
         * first float (the last triangle's third corner is read as three). */
        f4 c0 = f4_load(t), c1 = f4_load(t + 3);
        f4 c2 = i + 1 < tri_count ? f4_load(t + 6) : f4_set(t[6], t[7], t[8]);
        ref_set(&refs[i], f4_xyz(f4_min(c0, f4_min(c1, c2))), f4_xyz(f4_max(c0, f4_max(c1, c2))), i, &bounds);
    }
    tri_source src = {verts, NULL, NULL};
    return build_over_refs(bvh, &ba, tri_count, &bounds, &src, parallel);
}

int bvh_build(bvh_t *bvh, const float *verts, int32_t tri_count) { return build_rows(bvh, verts, tri_count, 1); }
int bvh_build_serial(bvh_t *bvh, const float *verts, int32_t tri_count) { return build_rows(bvh, verts, tri_count, 0); }

/* ---- the wide tree -------------------------------------------------------- */

double bvh_sah_cost(const bvh_t *bvh) { return bvh->sah; }

/* The SAH cost as the binary tree's (build_wide), of the wide tree: a
 * node's area is its slot's in the parent (the root's: all triangles' box). */
double bvh_sah_cost_wide(const bvh_t *bvh) {
    if (bvh->node_count == 0) return 0.0;
    double root = half_area_d(bvh->bmin, bvh->bmax);
    if (!(root > 0.0)) return 0.0;
    double total = root * BVH_TRAVERSAL_COST;
    int width = bvh->width == 8 ? 8 : 4;
    void *out = width == 8 ? (void *)bvh->nodes8 : (void *)bvh->nodes;
    for (int32_t i = 0; i < bvh->node_count; i++) {
        float *b;
        int32_t *child, *count;
        node_parts(out, width, i, &b, &child, &count);
        for (int k = 0; k < width; k++) {
            if (count[k] == 0) continue;
            const float lo[3] = {b[k], b[width + k], b[2 * width + k]};
            const float hi[3] = {b[3 * width + k], b[4 * width + k], b[5 * width + k]};
            double a = half_area_d(lo, hi);
            total += count[k] > 0 ? a * count[k] : a * BVH_TRAVERSAL_COST;
        }
    }
    return total / root;
}

void bvh_free(bvh_t *bvh) {
    free(bvh->nodes);
    free(bvh->nodes8);
    bvh->nodes8 = NULL;
    bvh->width = 0;
    free(bvh->tri_verts);
    free(bvh->tri_index);
    free(bvh->motion_verts);
    bvh->nodes = NULL; bvh->tri_verts = NULL; bvh->tri_index = NULL; bvh->motion_verts = NULL;
    bvh->motion_steps = 0;
    bvh->node_count = 0; bvh->tri_count = 0; bvh->depth = 0;
}

