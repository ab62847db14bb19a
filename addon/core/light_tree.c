#include "light_tree.h"

#include <stdlib.h>
#include <string.h>

/* ---- orientation cones (Estevez & Kulla 2018, section 4) ---- */

typedef struct {
    vec3 axis;
    float theta_o, theta_e;
    int empty;
} cone_t;

static const cone_t CONE_EMPTY = {{0, 0, 1}, 0.0f, 0.0f, 1};

/* The smallest cone (of the paper's construction) holding both: the wider
 * one if it holds the other, else one whose axis turns from the wider's
 * toward the other's. */
static cone_t cone_union(cone_t a, cone_t b) {
    if (a.empty) return b;
    if (b.empty) return a;
    if (a.theta_o < b.theta_o) { cone_t t = a; a = b; b = t; }
    float theta_e = fmaxf(a.theta_e, b.theta_e);
    if (a.theta_o >= K_PI) return (cone_t){a.axis, K_PI, theta_e, 0};  /* isotropic lights: the common case */
    float cos_d = fminf(fmaxf(vdot(a.axis, b.axis), -1.0f), 1.0f);
    float theta_d = acosf(cos_d);
    if (fminf(theta_d + b.theta_o, K_PI) <= a.theta_o) return (cone_t){a.axis, a.theta_o, theta_e, 0};
    float theta_o = 0.5f * (a.theta_o + theta_d + b.theta_o);
    vec3 ortho = vsub(b.axis, vscale(a.axis, cos_d));
    float len = vlen(ortho);
    if (theta_o >= K_PI || !(len > 1e-6f)) return (cone_t){a.axis, K_PI, theta_e, 0};
    float rot = theta_o - a.theta_o;
    vec3 axis = vnorm(vadd(vscale(a.axis, cosf(rot)), vscale(ortho, sinf(rot) / len)));
    return (cone_t){axis, theta_o, theta_e, 0};
}

/* The orientation measure M_Omega of a cone (the paper's equation 1): the
 * cosine-weighted solid angle its emission can reach. */
static float cone_measure(cone_t c) {
    if (c.theta_o >= K_PI) return 4.0f * K_PI;  /* isotropic: the sphere */
    float to = c.theta_o, tw = fminf(to + c.theta_e, K_PI), so = sinf(to);
    return 2.0f * K_PI * (1.0f - cosf(to)) +
           0.5f * K_PI * (2.0f * tw * so - cosf(to - 2.0f * tw) - 2.0f * to * so + cosf(to));
}

/* ---- the build: binned SAOH (surface area orientation heuristic) ---- */

#define LT_BINS 12
/* Past this depth a node is split in half by index: the SAOH can peel one
 * light at a time off a skewed set, and light_tree_prob keeps a factor per
 * level. */
#define LT_SAOH_DEPTH 48
#define LT_MAX_DEPTH 96  /* < LT_STACK */

typedef struct {
    vec3 lo, hi;
    float energy;
    cone_t cone;
    int32_t count;
} lt_bounds_t;

static void bounds_empty(lt_bounds_t *b) {
    b->lo = v3(INFINITY, INFINITY, INFINITY);
    b->hi = vneg(b->lo);
    b->energy = 0.0f;
    b->cone = CONE_EMPTY;
    b->count = 0;
}

/* Bounds are finite (light_from_row): min and max without libm's NaN calls. */
static inline vec3 lt_min(vec3 a, vec3 b) { return v3(kfmin(a.x, b.x), kfmin(a.y, b.y), kfmin(a.z, b.z)); }
static inline vec3 lt_max(vec3 a, vec3 b) { return v3(kfmax(a.x, b.x), kfmax(a.y, b.y), kfmax(a.z, b.z)); }

static void bounds_add_prim(lt_bounds_t *b, const light_tree_prim_t *p) {
    b->lo = lt_min(b->lo, p->lo);
    b->hi = lt_max(b->hi, p->hi);
    b->energy += p->energy;
    if (!b->cone.empty && b->cone.theta_o >= K_PI) b->cone.theta_e = kfmax(b->cone.theta_e, p->theta_e);
    else b->cone = cone_union(b->cone, (cone_t){p->axis, p->theta_o, p->theta_e, 0});
    b->count++;
}

static void bounds_merge(lt_bounds_t *b, const lt_bounds_t *o) {
    if (!o->count) return;
    b->lo = lt_min(b->lo, o->lo);
    b->hi = lt_max(b->hi, o->hi);
    b->energy += o->energy;
    b->cone = cone_union(b->cone, o->cone);
    b->count += o->count;
}

/* Surface area; a flat or linear box (lights in a plane or on a line) keeps
 * a trace of its size so that splits still compare. */
static float bounds_area(const lt_bounds_t *b) {
    vec3 e = vsub(b->hi, b->lo);
    float s = e.x + e.y + e.z;
    return 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x) + 1e-6f * s * s;
}

static float saoh_cost(const lt_bounds_t *b) {
    return b->count ? b->energy * cone_measure(b->cone) * bounds_area(b) : 0.0f;
}


static inline vec3 prim_centroid(const light_tree_prim_t *p) { return vscale(vadd(p->lo, p->hi), 0.5f); }

typedef struct {
    light_tree_t *t;
    light_tree_prim_t *prims;
} lt_build_t;

static void set_node(light_tree_node_t *n, const lt_bounds_t *b) {
    n->centre = vscale(vadd(b->lo, b->hi), 0.5f);
    vec3 h = vscale(vsub(b->hi, b->lo), 0.5f);
    n->r2 = fmaxf(vdot(h, h), 1e-30f);
    n->axis = b->cone.axis;
    n->cos_o = cosf(b->cone.theta_o);
    n->sin_o = sinf(b->cone.theta_o);
    n->cos_e = cosf(fminf(b->cone.theta_e, 0.5f * K_PI));
    n->energy = b->energy;
}

/* Builds the subtree of prims[begin, end) at node index t->node_count;
 * returns that index. */
static int32_t build_node(lt_build_t *bd, int32_t begin, int32_t end, int32_t parent, int depth) {
    light_tree_t *t = bd->t;
    int32_t id = t->node_count++;
    light_tree_node_t *node = &t->nodes[id];
    lt_bounds_t all;
    bounds_empty(&all);
    vec3 clo = v3(INFINITY, INFINITY, INFINITY), chi = vneg(clo);
    for (int32_t i = begin; i < end; i++) {
        bounds_add_prim(&all, &bd->prims[i]);
        vec3 c = prim_centroid(&bd->prims[i]);
        clo = lt_min(clo, c);
        chi = lt_max(chi, c);
    }
    set_node(node, &all);
    node->parent = parent;
    if (end - begin == 1) {
        const light_tree_prim_t *p = &bd->prims[begin];
        node->centre = p->centre;  /* the light's own sphere: what the few-lights path weighs by */
        node->r2 = fmaxf(p->r2, 1e-30f);
        node->right = -1;
        node->light = p->light;
        t->leaf_of[p->light] = id;
        return id;
    }
    node->light = -1;
    int32_t mid = begin + (end - begin) / 2;
    vec3 ext = vsub(chi, clo);
    float max_ext = fmaxf(ext.x, fmaxf(ext.y, ext.z));
    if (depth < LT_SAOH_DEPTH && max_ext > 0.0f) {
        /* The cheapest of the bin boundaries on the three axes, each cost
         * scaled by max extent / the axis's (the paper's K_r: no thin slabs). */
        float best = INFINITY;
        int best_axis = -1, best_bin = -1;
        lt_bounds_t bins3[3][LT_BINS];
        for (int a = 0; a < 3; a++)
            for (int k = 0; k < LT_BINS; k++) bounds_empty(&bins3[a][k]);
        for (int32_t i = begin; i < end; i++) {
            vec3 c = prim_centroid(&bd->prims[i]);
            for (int a = 0; a < 3; a++) {
                float e = vget(ext, a);
                if (!(e > 0.0f)) continue;
                int k = (int)((float)LT_BINS * (vget(c, a) - vget(clo, a)) / e);
                k = k < 0 ? 0 : k >= LT_BINS ? LT_BINS - 1 : k;
                bounds_add_prim(&bins3[a][k], &bd->prims[i]);
            }
        }
        for (int a = 0; a < 3; a++) {
            float e = vget(ext, a);
            if (!(e > 0.0f)) continue;
            lt_bounds_t *bins = bins3[a], right[LT_BINS];
            bounds_empty(&right[LT_BINS - 1]);
            bounds_merge(&right[LT_BINS - 1], &bins[LT_BINS - 1]);
            for (int k = LT_BINS - 2; k >= 0; k--) {
                right[k] = right[k + 1];
                bounds_merge(&right[k], &bins[k]);
            }
            lt_bounds_t left;
            bounds_empty(&left);
            float kr = max_ext / e;
            for (int k = 0; k < LT_BINS - 1; k++) {
                bounds_merge(&left, &bins[k]);
                if (!left.count || !right[k + 1].count) continue;
                float c = kr * (saoh_cost(&left) + saoh_cost(&right[k + 1]));
                if (c < best) { best = c; best_axis = a; best_bin = k; }
            }
        }
        if (best_axis >= 0) {
            float lo = vget(clo, best_axis), e = vget(ext, best_axis);
            int32_t i = begin, j = end - 1;
            while (i <= j) {
                int k = (int)((float)LT_BINS * (vget(prim_centroid(&bd->prims[i]), best_axis) - lo) / e);
                k = k < 0 ? 0 : k >= LT_BINS ? LT_BINS - 1 : k;
                if (k <= best_bin) { i++; continue; }
                light_tree_prim_t tmp = bd->prims[i];
                bd->prims[i] = bd->prims[j];
                bd->prims[j--] = tmp;
            }
            if (i > begin && i < end) mid = i;
        }
    }
    build_node(bd, begin, mid, id, depth + 1);
    int32_t r = build_node(bd, mid, end, id, depth + 1);
    t->nodes[id].right = r;
    return id;
}

int light_tree_build(light_tree_t *t, light_tree_prim_t *prims, int32_t n, int32_t light_count) {
    memset(t, 0, sizeof(*t));
    if (n <= 0) return 0;
    t->nodes = malloc(sizeof(light_tree_node_t) * (size_t)(2 * n - 1));
    t->leaf_of = malloc(sizeof(int32_t) * (size_t)light_count);
    if (!t->nodes || !t->leaf_of) { light_tree_free(t); return -1; }
    t->light_count = light_count;
    for (int32_t i = 0; i < light_count; i++) t->leaf_of[i] = -1;
    lt_build_t bd = {t, prims};
    build_node(&bd, 0, n, -1, 0);
    return 0;
}

void light_tree_free(light_tree_t *t) {
    free(t->nodes);
    free(t->leaf_of);
    memset(t, 0, sizeof(*t));
}

/* ---- importance and traversal ---- */

/* A node's importance at x (the paper's equation 3 without the receiver's
 * normal, which the BSDF-hit side of MIS does not know): power times the
 * cosine of the smallest angle between the cone's normals and the
 * direction to x, widened by the bounds' angular radius theta_u, over the
 * squared distance. Where even that angle is beyond theta_e the paper's 0
 * becomes LT_DEAD: an inner node's bounds are looser than its children's,
 * so both children could be 0 where it is not, and the traversal would end
 * there with nothing; with a floor every light keeps a probability and the
 * pdf sums to one. Inside the bounds every direction counts and the
 * distance is the bounds' radius. Angles added by their sines and cosines. */
#define LT_DEAD 1e-5f
static inline float node_importance(const light_tree_node_t *n, vec3 x) {
    vec3 w = vsub(x, n->centre);
    float d2 = vdot(w, w);
    if (!(d2 > n->r2)) return n->energy / n->r2;
    float cos_t = kfmin(kfmax(vdot(w, n->axis) / sqrtf(d2), -1.0f), 1.0f);
    float sin_t = sqrtf(kfmax(1.0f - cos_t * cos_t, 0.0f));
    float s2u = n->r2 / d2, sin_u = sqrtf(s2u), cos_u = sqrtf(kfmax(1.0f - s2u, 0.0f));
    /* theta_b = theta_o + theta_u, at least pi if its sine is <= 0 with a negative cosine. */
    float cos_b = n->cos_o * cos_u - n->sin_o * sin_u, sin_b = n->sin_o * cos_u + n->cos_o * sin_u;
    float f = 1.0f;
    if (!(sin_b <= 0.0f && cos_b < 0.0f) && cos_t < cos_b) {
        f = cos_t * cos_b + sin_t * sin_b;  /* cos(theta - theta_b) */
        if (f <= n->cos_e) f = LT_DEAD;
    }
    return n->energy * f / d2;
}

/* The probability of the first child of inner node i at x; 0 and -1 if
 * neither child can reach x. Traversal and light_tree_prob share it, so
 * their factors are the same floats. */
static inline int first_child_prob(const light_tree_t *t, int32_t i, vec3 x, float *p) {
    float a = node_importance(&t->nodes[i + 1], x), b = node_importance(&t->nodes[t->nodes[i].right], x);
    float sum = a + b;
    if (!(sum > 0.0f) || !isfinite(sum)) return -1;
    *p = a / sum;
    return 0;
}

int32_t light_tree_select(const light_tree_t *t, vec3 x, float u, rng_t *rng, float *prob) {
    *prob = 0.0f;
    if (!t->node_count) return -1;
    /* In double, the Sobol' number's 24 bits completed by 24 random ones
     * below them (a jitter within its stratum): each level rescales the
     * number into the chosen child's share and uses up log2(1 / p) bits;
     * when 20 are gone a fresh number takes over, so deep choices stay
     * exact in distribution while the top levels keep the stratification. */
    double ud = (double)u + (rng ? (double)rng_next(rng) * 0x1p-24 : 0.0), budget = 1.0;
    float p = 1.0f;
    int32_t i = 0;
    while (t->nodes[i].light < 0) {
        float pl;
        if (first_child_prob(t, i, x, &pl)) return -1;
        if (ud < (double)pl) {
            ud /= (double)pl;
            p *= pl;
            budget *= pl;
            i = i + 1;
        } else {
            float pr = 1.0f - pl;
            ud = (ud - (double)pl) / (1.0 - (double)pl);
            p *= pr;
            budget *= pr;
            i = t->nodes[i].right;
        }
        ud = ud > 0.0 ? (ud < 0x1.fffffffffffffp-1 ? ud : 0x1.fffffffffffffp-1) : 0.0;  /* fmin(fmax()) without libm's calls */
        if (budget < 0x1p-20 && rng) {
            ud = (double)rng_next(rng) + (double)rng_next(rng) * 0x1p-24;
            budget = 1.0;
        }
    }
    if (!(p > 0.0f)) return -1;
    *prob = p;
    return t->nodes[i].light;
}

float light_tree_prob(const light_tree_t *t, vec3 x, int32_t li) {
    if (li < 0 || li >= t->light_count || !t->node_count) return 0.0f;
    int32_t n = t->leaf_of[li];
    if (n < 0) return 0.0f;
    float f[LT_MAX_DEPTH];
    int k = 0;
    while (t->nodes[n].parent >= 0 && k < LT_MAX_DEPTH) {
        int32_t parent = t->nodes[n].parent;
        float pl;
        if (first_child_prob(t, parent, x, &pl)) return 0.0f;
        f[k++] = n == parent + 1 ? pl : 1.0f - pl;
        n = parent;
    }
    /* Multiplied from the root down, in the traversal's order. */
    float p = 1.0f;
    while (k > 0) p *= f[--k];
    return p;
}

/* ---- the lights a ray crosses ---- */

/* Whether the segment comes within sqrt(r2) of c: the closest point's
 * squared distance, with slack for its rounding (light_intersect decides). */
static inline int segment_meets(const light_tree_ray_t *r, vec3 c, float r2) {
    vec3 oc = vsub(c, r->o);
    float t = vdot(oc, r->d);
    t = t < 0.0f ? 0.0f : t > r->tmax ? r->tmax : t;
    vec3 q = vsub(oc, vscale(r->d, t));
    return vdot(q, q) <= r2 * 1.001f + 1e-12f * vdot(oc, oc);
}

void light_tree_ray_begin(const light_tree_t *t, vec3 o, vec3 d, float tmax, light_tree_ray_t *r) {
    r->o = o;
    r->d = d;
    r->tmax = tmax;
    r->sp = 0;
    if (t->node_count) r->stack[r->sp++] = 0;
}

int32_t light_tree_ray_next(const light_tree_t *t, light_tree_ray_t *r) {
    while (r->sp > 0) {
        int32_t i = r->stack[--r->sp];
        const light_tree_node_t *n = &t->nodes[i];
        if (!segment_meets(r, n->centre, n->r2)) continue;
        if (n->light >= 0) return n->light;
        /* Depth-first: a node's children replace it, so the stack holds
         * at most one pending node per level. */
        r->stack[r->sp++] = n->right;
        r->stack[r->sp++] = i + 1;
    }
    return -1;
}
