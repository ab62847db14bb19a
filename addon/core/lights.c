#include "lights.h"

#include <stdlib.h>
#include "sampling.h"

#define K_PI_D 3.14159265358979323846

/* Power for light selection. A sun's is its irradiance over the scene's
 * cross-section, as if it lit a disk of the scene's bounding radius. */
static float light_power(const light_t *l, float scene_radius) {
    float lum = vluminance(l->color);
    switch (l->type) {
    case LIGHT_SUN: {
        float e = l->sun_one_minus_cos > 0.0f ? lum * 2.0f * K_PI * l->sun_one_minus_cos : lum;
        return e * K_PI * scene_radius * scene_radius;
    }
    case LIGHT_POINT: return 4.0f * K_PI * lum;
    case LIGHT_SPHERE:
    case LIGHT_POINT_SOFT: return lum * K_PI * 4.0f * K_PI * l->radius * l->radius;
    case LIGHT_TRIANGLE: return 2.0f * lum * K_PI * l->area;
    default: return lum * K_PI * l->area;
    }
}

int light_from_row(light_t *l, const float *r) {
    for (int i = 0; i < LIGHT_FLOATS; i++)
        if (!isfinite(r[i])) return -1;
    memset(l, 0, sizeof(*l));
    if (!(r[0] >= 0.0f && r[0] <= (float)LIGHT_SUN)) return -1;  /* before the int cast (UB) */
    l->type = (int32_t)r[0];
    l->prim = -1;
    l->color = v3(fmaxf(r[1], 0.0f), fmaxf(r[2], 0.0f), fmaxf(r[3], 0.0f));
    l->p = v3(r[4], r[5], r[6]);
    l->u = v3(r[7], r[8], r[9]);
    l->v = v3(r[10], r[11], r[12]);
    l->radius = r[13];
    if (!(r[16] >= 0.0f && r[16] < 65536.0f)) return -1;
    l->hidden = (uint32_t)r[16] & LIGHT_RAY_BITS;
    l->no_shadow = ((uint32_t)r[16] & LIGHT_NO_SHADOW) != 0;
    l->link_entry = (int32_t)((uint32_t)r[16] >> 8);
    l->light_mask = l->shadow_mask = LIGHT_LINK_ALL;
    vec3 u = l->u;
    if ((l->type == LIGHT_POINT || l->type == LIGHT_SPHERE || l->type == LIGHT_POINT_SOFT) && !visblack(u)) {
        l->spot = 1;
        l->u = vnorm(u);
        l->spot_cos = fminf(fmaxf(r[14], -1.0f), 1.0f);
        l->spot_blend = fmaxf(r[15], 0.0f);
    }
    switch (l->type) {
    case LIGHT_POINT:
        break;
    case LIGHT_SUN:
        if (visblack(u)) return -1;
        l->u = vnorm(u);
        if (!(r[14] >= 0.0f)) return -1;
        {
            /* In double from the angle: 1 - cos = 2 sin^2(a/2) keeps every
             * digit of a small sun's cone (Blender's angle is at most 180
             * degrees, half of it 90). */
            double a = fmin((double)r[14], K_PI_D / 2.0), s2 = sin(0.5 * a);
            l->sun_cos = a > 0.0 ? (float)cos(a) : 1.0f;
            l->sun_sin2 = (float)(sin(a) * sin(a));
            l->sun_one_minus_cos = (float)(2.0 * s2 * s2);
            /* A cone too narrow for a float pdf (a < 1e-19 rad). */
            if (a > 0.0 && !(l->sun_one_minus_cos > 1e-37f)) return -1;
        }
        break;
    case LIGHT_SPHERE:
        if (!(l->radius > 0.0f)) { l->type = LIGHT_POINT; break; }
        l->area = 4.0f * K_PI * l->radius * l->radius;
        break;
    case LIGHT_POINT_SOFT:
        if (!(l->radius > 0.0f)) { l->type = LIGHT_POINT; break; }
        l->area = K_PI * l->radius * l->radius;  /* of the facing disk */
        break;
    case LIGHT_RECT:
    case LIGHT_ELLIPSE: {
        vec3 c = vcross(l->u, l->v);
        float len = vlen(c);
        if (!(len > 0.0f) || !isfinite(len)) return -1;
        l->n = vscale(c, 1.0f / len);
        l->area = (l->type == LIGHT_RECT ? 4.0f : K_PI) * len;
        /* u . (v x c) = v . (c x u) = |c|^2, and each is orthogonal to the other axis. */
        l->du = vscale(vcross(l->v, c), 1.0f / (len * len));
        l->dv = vscale(vcross(c, l->u), 1.0f / (len * len));
        if (!visfinite(l->du) || !visfinite(l->dv)) return -1;
        if (r[15] == 1.0f && r[14] > 0.0f && r[14] < 0.5f * K_PI) {
            /* Cycles' normalisation keeps the power: the integral of
             * cos (1 - tan/tan a) over the cone, divided by tan a; its
             * third-order Taylor form below a = 0.05. */
            double a = (double)r[14], t = tan(a);
            l->spread = 1;
            l->spread_half = r[14];
            l->spread_tan = (float)t;
            l->spread_norm = (float)(a > 0.05 ? 1.0 / (t - a) : 3.0 / (a * a * a));
        }
        if (l->type == LIGHT_RECT) {
            /* Solid-angle sampling needs a true rectangle: a sheared object
             * transform makes it a parallelogram, sampled by area. */
            float lu = vlen(l->u), lv = vlen(l->v);
            l->rect_x = vscale(l->u, 1.0f / lu);
            l->rect_y = vscale(l->v, 1.0f / lv);
            l->rect_lu = 2.0f * lu;
            l->rect_lv = 2.0f * lv;
            l->rect_size = fmaxf(l->rect_lu, l->rect_lv);
            l->rect_corner = vadd(vadd(l->p, vscale(l->u, -1.0f)), vscale(l->v, -1.0f));
            l->rect_solid_angle = fabsf(vdot(l->rect_x, l->rect_y)) < 1e-5f &&
                                  vdot(vcross(l->rect_x, l->rect_y), l->n) > 0.0f;
        }
        break;
    }
    default:
        return -1;
    }
    if (!(light_power(l, 1.0f) > 0.0f) || !isfinite(light_power(l, 1.0f))) return -1;
    return 0;
}

/* Cycles' spot mask (kernel/light/spot.h): smoothstep((cos - cos_half) /
 * ((1 - cos_half) blend)), a hard edge for blend 0. It does not concentrate
 * the light's power into the cone. */
static float spot_mask(const light_t *l, vec3 from_light) {
    float c = vdot(from_light, l->u);  /* from_light is a unit vector */
    if (c <= l->spot_cos) return 0.0f;
    float width = (1.0f - l->spot_cos) * l->spot_blend;
    if (!(width > 0.0f)) return 1.0f;
    float t = kfmin((c - l->spot_cos) / width, 1.0f);
    return t * t * (3.0f - 2.0f * t);
}

/* Lights a ray can hit: area, sphere, soft point and suns with a cone. */
static inline int ray_visible(const light_t *l) {
    return l->type == LIGHT_RECT || l->type == LIGHT_ELLIPSE || l->type == LIGHT_SPHERE ||
           l->type == LIGHT_POINT_SOFT || (l->type == LIGHT_SUN && l->sun_one_minus_cos > 0.0f);
}

/* A light's bounds and emission cone for the tree (Estevez & Kulla 2018,
 * section 4.1; Cycles' LightTreeEmitter): one-sided area lights emit into
 * the hemisphere of n, spots within their cone, the rest everywhere. */
static void light_tree_prim(const light_t *l, int32_t index, light_tree_prim_t *p) {
    vec3 e;
    switch (l->type) {
    case LIGHT_TRIANGLE: {
        vec3 a = l->p, b = vadd(l->p, l->u), c = vadd(l->p, l->v);
        p->lo = vmin(a, vmin(b, c));
        p->hi = vmax(a, vmax(b, c));
        break;
    }
    case LIGHT_RECT:
        e = v3(fabsf(l->u.x) + fabsf(l->v.x), fabsf(l->u.y) + fabsf(l->v.y), fabsf(l->u.z) + fabsf(l->v.z));
        p->lo = vsub(l->p, e);
        p->hi = vadd(l->p, e);
        break;
    case LIGHT_ELLIPSE:
        e = v3(sqrtf(l->u.x * l->u.x + l->v.x * l->v.x), sqrtf(l->u.y * l->u.y + l->v.y * l->v.y),
               sqrtf(l->u.z * l->u.z + l->v.z * l->v.z));
        p->lo = vsub(l->p, e);
        p->hi = vadd(l->p, e);
        break;
    default: {
        float r = l->radius > 0.0f ? l->radius : 0.0f;
        p->lo = vsub(l->p, v3(r, r, r));
        p->hi = vadd(l->p, v3(r, r, r));
    }
    }
    p->centre = l->centre;
    p->r2 = l->bound_r2;
    p->energy = l->power;
    p->light = index;
    p->axis = v3(0, 0, 1);
    p->theta_o = K_PI;
    p->theta_e = 0.5f * K_PI;
    if (l->type == LIGHT_RECT || l->type == LIGHT_ELLIPSE) {
        p->axis = l->n;
        p->theta_o = 0.0f;
        if (l->spread) p->theta_e = l->spread_half;  /* as Cycles' LightTreeEmitter */
    } else if (l->spot) {
        p->axis = l->u;
        p->theta_o = 0.0f;
        p->theta_e = fminf(acosf(l->spot_cos), 0.5f * K_PI);
    }
}

static int build_tree(light_set_t *set) {
    int32_t n = 0;
    for (int32_t i = 0; i < set->count; i++) n += set->lights[i].type != LIGHT_SUN;
    set->sun_count = set->count - n;
    if (set->sun_count) {
        set->suns = malloc(sizeof(int32_t) * (size_t)set->sun_count);
        if (!set->suns) return -1;
    }
    light_tree_prim_t *prims = malloc(sizeof(light_tree_prim_t) * (size_t)(n ? n : 1));
    if (!prims) return -1;
    int32_t k = 0, s = 0;
    for (int32_t i = 0; i < set->count; i++) {
        if (set->lights[i].type == LIGHT_SUN) set->suns[s++] = i;
        else light_tree_prim(&set->lights[i], i, &prims[k++]);
    }
    int rc = light_tree_build(&set->tree, prims, n, set->count);
    free(prims);
    return rc;
}

int light_set_build(light_set_t *set, float scene_radius) {
    set->cdf = set->pmf = NULL;
    set->visible = NULL;
    set->visible_count = 0;
    set->hidden_kinds = 0;
    set->suns_only_visible = 1;
    set->power = 0.0f;
    memset(&set->tree, 0, sizeof(set->tree));
    set->suns = NULL;
    set->sun_count = 0;
    if (set->count == 0) return 0;
    int use_tree = set->count > LIGHT_IMPORTANCE_MAX;
    set->cdf = use_tree ? NULL : malloc(sizeof(float) * (size_t)set->count);
    set->pmf = malloc(sizeof(float) * (size_t)set->count);
    set->visible = malloc(sizeof(int32_t) * (size_t)set->count);
    if ((!use_tree && !set->cdf) || !set->pmf || !set->visible) return -1;
    for (int32_t i = 0; i < set->count; i++) {
        set->hidden_kinds |= set->lights[i].hidden;
        if (!ray_visible(&set->lights[i])) continue;
        set->visible[set->visible_count++] = i;
        set->suns_only_visible &= set->lights[i].type == LIGHT_SUN;
    }
    double total = 0.0;
    for (int32_t i = 0; i < set->count; i++) total += set->lights[i].power = light_power(&set->lights[i], scene_radius);
    double distant = 0.0;
    for (int32_t i = 0; i < set->count; i++) {
        light_t *l = &set->lights[i];
        if (l->type == LIGHT_SUN) distant += l->power / total;
        switch (l->type) {
        case LIGHT_TRIANGLE: {
            vec3 a = l->p, b = vadd(l->p, l->u), c = vadd(l->p, l->v);
            l->centre = vscale(vadd(vadd(a, b), c), 1.0f / 3.0f);
            vec3 da = vsub(a, l->centre), db = vsub(b, l->centre), dc = vsub(c, l->centre);
            l->bound_r2 = fmaxf(vdot(da, da), fmaxf(vdot(db, db), vdot(dc, dc)));
            vec3 e2 = vsub(l->v, l->u);
            l->tri_longest2 = fmaxf(vdot(l->u, l->u), fmaxf(vdot(l->v, l->v), vdot(e2, e2)));
            l->tri_longest = sqrtf(l->tri_longest2);
            break;
        }
        case LIGHT_RECT:
        case LIGHT_ELLIPSE: {
            vec3 a = vadd(l->u, l->v), b = vsub(l->u, l->v);
            l->centre = l->p;
            /* An ellipse's farthest point: the larger singular value of
             * (u, v), max(|u|, |v|) only where they are orthogonal. */
            float uu = vdot(l->u, l->u), vv = vdot(l->v, l->v), uv = vdot(l->u, l->v), h = 0.5f * (uu - vv);
            l->bound_r2 = l->type == LIGHT_RECT ? fmaxf(vdot(a, a), vdot(b, b))
                                                : 0.5f * (uu + vv) + sqrtf(h * h + uv * uv);
            break;
        }
        default:
            l->centre = l->p;
            l->bound_r2 = l->radius * l->radius;
        }
        l->bound_r2 = fmaxf(l->bound_r2, 1e-30f);
    }
    set->distant_prob = (float)distant;
    set->power = (float)total;
    set->by_importance = set->count >= 2 && set->count <= LIGHT_IMPORTANCE_MAX;
    double acc = 0.0;
    for (int32_t i = 0; i < set->count; i++) {
        double p = set->lights[i].power / total;
        set->pmf[i] = (float)p;
        acc += p;
        if (set->cdf) set->cdf[i] = (float)acc;
    }
    if (set->cdf) set->cdf[set->count - 1] = 1.0f;
    if (use_tree && build_tree(set)) return -1;
    return 0;
}

/* ---- Selection by importance at the shading point, for a few lights: the
 * power over the squared distance to the light's centre, floored at its
 * bounding radius squared so points next to a light do not starve the
 * others, and 0 behind a one-sided light (a coarse single-emitter version
 * of the importance in Cycles' light tree, Conty & Kulla 2018). Suns keep
 * their share by power. A light of importance 0 cannot contribute at x, so
 * leaving it to BSDF rays (bsdf_hit_weight 1 there) stays unbiased. */

static float light_importance(const light_t *l, vec3 x) {
    if (l->type == LIGHT_SUN) return 0.0f;
    vec3 d = vsub(x, l->centre);
    if ((l->type == LIGHT_RECT || l->type == LIGHT_ELLIPSE) && !(vdot(d, l->n) > 0.0f)) return 0.0f;
    /* bound_r2 is a positive number, so this is fmaxf without its call
     * (GCC calls libm's fmaxf for NaN semantics; a NaN d2 gives bound_r2 in
     * both): light_importance runs for every light at every vertex. */
    float d2 = vdot(d, d);
    return l->power / (d2 > l->bound_r2 ? d2 : l->bound_r2);
}

/* The probability of light i given the local lights' total importance w. */
static inline float select_prob(const light_set_t *set, const light_t *l, int32_t i, float wi, float w) {
    if (l->type == LIGHT_SUN) return set->pmf[i];
    return w > 0.0f ? (1.0f - set->distant_prob) * (wi / w) : set->pmf[i];
}

void light_weights(const light_set_t *set, vec3 x, light_weights_t *lw) {
    lw->w = 0.0f;
    lw->x = x;
    if (!set->by_importance) return;
    for (int32_t i = 0; i < set->count; i++) {
        lw->wi[i] = light_importance(&set->lights[i], x);
        lw->w += lw->wi[i];
    }
}

/* With the tree: a sun by its power share, else the tree's choice in the
 * rest; light_select_prob multiplies the same floats in the same order. */
static int32_t tree_select(const light_set_t *set, vec3 x, float u, rng_t *rng, float *prob) {
    float acc = 0.0f;
    for (int32_t k = 0; k < set->sun_count; k++) {
        float p = set->pmf[set->suns[k]];
        if (u < acc + p) {
            *prob = p;
            return set->suns[k];
        }
        acc += p;
    }
    float rest = 1.0f - set->distant_prob, pt;
    if (!(rest > 0.0f)) return -1;
    int32_t li = light_tree_select(&set->tree, x, remap_into(u, set->distant_prob, rest), rng, &pt);
    if (li < 0) return -1;
    *prob = rest * pt;
    return li;
}

int32_t light_select(const light_set_t *set, const light_weights_t *lw, float u, rng_t *rng, float *prob,
                     float *u_remapped) {
    *prob = 0.0f;
    *u_remapped = u;
    if (set->count == 0) return -1;
    if (set->count > LIGHT_IMPORTANCE_MAX) return tree_select(set, lw->x, u, rng, prob);
    if (!set->by_importance) return sample_discrete(set->cdf, set->pmf, set->count, u, prob, u_remapped);
    float acc = 0.0f;
    int32_t last = -1;
    for (int32_t i = 0; i < set->count; i++) {
        float p = select_prob(set, &set->lights[i], i, lw->wi[i], lw->w);
        if (!(p > 0.0f)) continue;
        last = i;
        *prob = p;
        if (u < acc + p) {
            *u_remapped = remap_into(u, acc, p);
            return i;
        }
        acc += p;
    }
    *u_remapped = 0x1.fffffep-1f;
    return last;  /* u beyond the rounded sum: the last light that can be chosen */
}

float light_select_prob(const light_set_t *set, vec3 x, int32_t li) {
    if (li < 0 || li >= set->count) return 0.0f;
    if (set->count > LIGHT_IMPORTANCE_MAX) {
        if (set->lights[li].type == LIGHT_SUN) return set->pmf[li];
        return (1.0f - set->distant_prob) * light_tree_prob(&set->tree, x, li);
    }
    if (!set->by_importance) return set->pmf[li];
    float w = 0.0f, wl = 0.0f;
    for (int32_t i = 0; i < set->count; i++) {
        float wi = light_importance(&set->lights[i], x);
        w += wi;
        if (i == li) wl = wi;
    }
    return select_prob(set, &set->lights[li], li, wl, w);
}

void light_cross_begin(const light_set_t *set, vec3 o, vec3 d, float tmax, light_cross_t *c) {
    c->k = 0;
    if (set->tree.node_count) light_tree_ray_begin(&set->tree, o, d, tmax, &c->tr);
}

int32_t light_cross_next(const light_set_t *set, light_cross_t *c) {
    if (set->count <= LIGHT_IMPORTANCE_MAX) return c->k < set->visible_count ? set->visible[c->k++] : -1;
    while (c->k < set->sun_count) {
        int32_t li = set->suns[c->k++];
        if (ray_visible(&set->lights[li])) return li;
    }
    if (!set->tree.node_count) return -1;
    for (;;) {
        int32_t li = light_tree_ray_next(&set->tree, &c->tr);
        if (li < 0 || ray_visible(&set->lights[li])) return li;
    }
}

void light_set_free(light_set_t *set) {
    free(set->lights);
    free(set->cdf);
    free(set->pmf);
    free(set->visible);
    free(set->suns);
    light_tree_free(&set->tree);
    set->lights = NULL; set->cdf = NULL; set->pmf = NULL; set->visible = NULL; set->suns = NULL;
    set->sun_count = 0;
    set->count = set->visible_count = 0;
    set->hidden_kinds = 0;
    set->suns_only_visible = 1;
}

/* Point p sampled on a light from x, by solid angle: pdf 1 / solid; by
 * area (solid 0): pdf_w = d^2 / (|cos_l| A). */
static int finish_area_point(vec3 x, vec3 p, vec3 n, int two_sided, float area, double solid,
                         vec3 radiance, light_sample_t *s) {
    vec3 d = vsub(p, x);
    float d2 = vdot(d, d);
    if (!(d2 > 0.0f)) return 0;
    float dist = sqrtf(d2);
    vec3 wi = vscale(d, 1.0f / dist);
    float cos_l = -vdot(wi, n);
    if (two_sided) cos_l = fabsf(cos_l);
    if (!(cos_l > 0.0f)) return 0;
    s->wi = wi;
    s->dist = dist;
    s->p = p;
    s->n = n;
    s->li = radiance;
    s->pdf = solid > 0.0 ? (float)(1.0 / solid) : d2 / (cos_l * area);
    s->delta = 0;
    return isfinite(s->pdf) && s->pdf > 0.0f;
}

static int finish_area_sample(vec3 x, vec3 p, vec3 n, int two_sided, float area, vec3 radiance,
                              light_sample_t *s) {
    return finish_area_point(x, p, n, two_sided, area, 0.0, radiance, s);
}

/* ---- Rectangles by solid angle: Urena, Fajardo & King 2013, "An
 * Area-Preserving Parametrization for Spherical Rectangles" (as Cycles'
 * area_light_rect_sample). Sampling by area puts as many points on the far
 * half of a light as on the near one, whose directions differ little;
 * uniform in solid angle, the pdf is 1/S over the whole rectangle, and
 * shading points close to a light (the ceiling around it) lose the noise of
 * its d^2 / cos. The setup runs in double: S is the sum of four angles
 * minus 2 pi and would lose its digits in float for small lights, and the
 * pdf must equal 1/S to keep the estimate unbiased. */

typedef struct {
    double x0, x1, y0, y1, z0;    /* the rectangle in the frame (x, y, z) at o */
    double b0, b1, cos_k, sin_k, S;   /* the paper's k as its cosine and sine */
    double omb0;                  /* 1 - b0^2, from z0 and y0 */
    vec3 x, y, z;
} sph_rect_t;

/* fmin(fmax(x, lo), hi) and fmax(x, lo), NaN x giving lo as they do,
 * without libm's calls (GCC keeps fmin and fmax calls for their NaN rules). */
static inline double dclamp(double x, double lo, double hi) { return x > lo ? (x < hi ? x : hi) : lo; }
static inline double dmax_nan_lo(double x, double lo) { return x > lo ? x : lo; }

/* sin and cos of x in [0, 2 pi], atan2(y, x): fdlibm's kernels (k_sin.c,
 * k_cos.c, s_atan.c; the minimax polynomials on [-pi/4, pi/4] and
 * [0, 7/16]) without libm's range reduction for huge arguments, errno and
 * call: within 1 ulp of libm's. Their coefficients are fdlibm's:
 * "Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
 * Developed at SunPro, a Sun Microsystems, Inc. business. Permission to use,
 * copy, modify, and distribute this software is freely granted, provided
 * that this notice is preserved." */
static inline void dsincos_2pi(double x, double *s, double *c) {
    static const double PIO2_1 = 1.57079632673412561417e+00, PIO2_1T = 6.07710050650619224932e-11;
    static const double S1 = -1.66666666666666324348e-01, S2 = 8.33333333332248946124e-03,
                        S3 = -1.98412698298579493134e-04, S4 = 2.75573137070700676789e-06,
                        S5 = -2.50507602534068634195e-08, S6 = 1.58969099521155010221e-10;
    static const double C1 = 4.16666666666666019037e-02, C2 = -1.38888888888741095749e-03,
                        C3 = 2.48015872894767294178e-05, C4 = -2.75573143513906633035e-07,
                        C5 = 2.08757232129817482790e-09, C6 = -1.13596475577881948265e-11;
    int q = (int)(x * 0.63661977236758134308 + 0.5);  /* x >= 0: the nearest multiple of pi / 2 */
    double r = (x - q * PIO2_1) - q * PIO2_1T, z = r * r;
    double sr = r + r * z * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))));
    double cr = 1.0 - 0.5 * z + z * z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
    switch (q & 3) {
    case 0: *s = sr; *c = cr; break;
    case 1: *s = cr; *c = -sr; break;
    case 2: *s = -sr; *c = -cr; break;
    default: *s = -cr; *c = sr; break;
    }
}

static inline double datan2(double y, double x) {
    static const double AT[11] = {3.33333333333329318027e-01, -1.99999999998764832476e-01,
                                  1.42857142725034663711e-01, -1.11111104054623557880e-01,
                                  9.09088713343650656196e-02, -7.69187620504482999495e-02,
                                  6.66107313738753120669e-02, -5.83357013379057348645e-02,
                                  4.97687799461593236017e-02, -3.65315727442169155270e-02,
                                  1.62858201153657823623e-02};
    static const double ATAN_HALF_HI = 4.63647609000806093515e-01, ATAN_HALF_LO = 2.26987774529616870924e-17;
    static const double ATAN_ONE_HI = 7.85398163397448278999e-01, ATAN_ONE_LO = 3.06161699786838301793e-17;
    static const double PIO2_HI = 1.57079632679489655800e+00, PIO2_LO = 6.12323399573676603587e-17;
    double ax = fabs(x), ay = fabs(y);
    int swap = ay > ax;
    /* atan(n / d), n / d in [0, 1], by fdlibm's reduction about 1 and 1/2
     * (t - 1) / (t + 1) and (2 t - 1) / (2 + t), each one division from n, d. */
    double n = swap ? ax : ay, d = swap ? ay : ax, t, hi = 0.0, lo = 0.0;
    if (n >= 0.6875 * d) { t = (n - d) / (n + d); hi = ATAN_ONE_HI; lo = ATAN_ONE_LO; }
    else if (n >= 0.4375 * d) { t = (2.0 * n - d) / (2.0 * d + n); hi = ATAN_HALF_HI; lo = ATAN_HALF_LO; }
    else t = n / d;
    double z = t * t, w = z * z;
    double s1 = z * (AT[0] + w * (AT[2] + w * (AT[4] + w * (AT[6] + w * (AT[8] + w * AT[10])))));
    double s2 = w * (AT[1] + w * (AT[3] + w * (AT[5] + w * (AT[7] + w * AT[9]))));
    double a = hi - ((t * (s1 + s2) - lo) - t);  /* atan(t) */
    if (swap) a = (PIO2_HI - a) + PIO2_LO;
    if (x < 0.0) a = (2.0 * PIO2_HI - a) + 2.0 * PIO2_LO;
    return y < 0.0 ? -a : a;
}

/* Below this solid angle the rectangle is sampled by area: both are then
 * alike, and the angles' sum would lose S's digits even in double. */
#define SPH_RECT_MIN_SOLID_ANGLE 1e-7

/* A point this close to a light's plane, relative to its coordinates and
 * the light's size, may be on it or behind it by rounding alone (a surface
 * in the plane of a light, or an emissive triangle's own point): it is
 * sampled by area, which gives such a light grazing incidence and next to
 * nothing, where a solid angle of nearly 2 pi would light the surface. */
static inline int near_plane(float dist, vec3 x, float size) {
    float scale = kfmax(kfmax(fabsf(x.x), fabsf(x.y)), kfmax(fabsf(x.z), size));
    return fabsf(dist) <= 1e-5f * scale;
}

/* The rectangle with corner o + d and sides lx along x, ly along y, seen
 * from o; 0 if o cannot see its front (or it is too small to bother). */
static int sph_rect_setup(const light_t *l, vec3 o, vec3 d, double lx, double ly, sph_rect_t *r) {
    r->x = l->rect_x;
    r->y = l->rect_y;
    r->z = l->n;
    r->z0 = (double)vdot(d, r->z);
    /* One-sided: o must be in front of the emitting side (z0 < 0 with z = n). */
    if (!(r->z0 < 0.0) || near_plane((float)r->z0, o, l->rect_size)) return 0;
    double x0 = r->x0 = (double)vdot(d, r->x), y0 = r->y0 = (double)vdot(d, r->y);
    double x1 = r->x1 = x0 + lx, y1 = r->y1 = y0 + ly;
    double z2 = r->z0 * r->z0, az = -r->z0;
    /* The spherical rectangle's internal angle g_i at each corner, between
     * the planes through o and the corner's two edges: cos g_i = C_i / M_i
     * and sin g_i = az r_i / M_i, with M_i the product of the two edges'
     * distances from o (the L's), C_i the corner's signed x y and r_i its
     * distance. The half angle's direction is then that of (M + C + az r)
     * + i (M - C + az r), the sum of the two half-angle forms (M + C, az r)
     * and (az r, M - C), which keeps every digit at g near 0 or pi; that is
     * (1 + i)(P - i C) with P = M + az r, so each P_i - i C_i has the
     * argument g_i / 2 - pi / 4. With G = g0 + g1 + g2 + g3 in (2 pi, 4 pi),
     * S = G - 2 pi: S / 2, in (0, pi), is the argument of the product of the
     * four, one atan2 and no acos; k = 2 pi - g2 - g3 is needed only as
     * exp(i k), from the product of the last two. */
    double lx0 = sqrt(z2 + x0 * x0), lx1 = sqrt(z2 + x1 * x1);
    double ly0 = sqrt(z2 + y0 * y0), ly1 = sqrt(z2 + y1 * y1);
    double r0 = sqrt(z2 + x1 * x1 + y0 * y0), r1 = sqrt(z2 + x1 * x1 + y1 * y1);
    double r2 = sqrt(z2 + x0 * x0 + y1 * y1), r3 = sqrt(z2 + x0 * x0 + y0 * y0);
    double p0 = ly0 * lx1 + az * r0, c0 = y0 * x1;   /* corner (x1, y0) */
    double p1 = lx1 * ly1 + az * r1, c1 = -x1 * y1;  /* (x1, y1) */
    double p2 = ly1 * lx0 + az * r2, c2 = x0 * y1;   /* (x0, y1) */
    double p3 = lx0 * ly0 + az * r3, c3 = -x0 * y0;  /* (x0, y0) */
    double ar = p0 * p1 - c0 * c1, ai = -(p0 * c1 + c0 * p1);
    double qr = p2 * p3 - c2 * c3, qi = -(p2 * c3 + c2 * p3);
    double iq2 = 1.0 / (qr * qr + qi * qi);
    r->cos_k = (qi * qi - qr * qr) * iq2;
    r->sin_k = 2.0 * qr * qi * iq2;
    r->S = 2.0 * datan2(ar * qi + ai * qr, ar * qr - ai * qi);
    r->b0 = -y0 / ly0;
    r->b1 = y1 / ly1;
    r->omb0 = z2 / (ly0 * ly0);  /* 1 - b0^2 */
    return r->S > SPH_RECT_MIN_SOLID_ANGLE && isfinite(r->S) && isfinite(r->cos_k);
}

/* The part a in [a0, a1], b in [b0, b1] of rectangle l, p + a u + b v. */
static int sph_rect_init_part(const light_t *l, vec3 o, float a0, float a1, float b0, float b1, sph_rect_t *r) {
    vec3 d = vsub(vadd(vadd(l->p, vscale(l->u, a0)), vscale(l->v, b0)), o);  /* the corner, from o */
    return sph_rect_setup(l, o, d, 0.5 * (double)l->rect_lu * ((double)a1 - (double)a0),
                          0.5 * (double)l->rect_lv * ((double)b1 - (double)b0), r);
}

/* All of rectangle l. */
static int sph_rect_init(const light_t *l, vec3 o, sph_rect_t *r) {
    return sph_rect_setup(l, o, vsub(l->rect_corner, o), (double)l->rect_lu, (double)l->rect_lv, r);
}

/* The point of the rectangle at (u, v) of the area-preserving map. */
static vec3 sph_rect_sample(const sph_rect_t *r, vec3 o, float u, float v) {
    /* au = u S + k, by the angle sum from k's cosine and sine. */
    double cs, sn;
    dsincos_2pi((double)u * r->S, &sn, &cs);
    double cos_au = cs * r->cos_k - sn * r->sin_k, sin_au = sn * r->cos_k + cs * r->sin_k;
    /* The paper's fu = nu / de, cu = sign(fu) / sqrt(fu^2 + b0^2) and xu =
     * -cu z0 / sqrt(1 - cu^2) in one: xu = -z0 sign(nu) de / sqrt(nu^2 -
     * (1 - b0^2) de^2); a radicand <= 0 is cu = +-1, the edge x0 or x1. */
    double nu = cos_au * r->b0 - r->b1, de = sin_au;
    double rad = dmax_nan_lo(nu * nu - r->omb0 * de * de, 1e-300);
    double xu = -r->z0 * (nu > 0.0 ? de : -de) / sqrt(rad);
    xu = dclamp(xu, r->x0, r->x1);
    /* The paper's hv = h0 + v (h1 - h0), h_i = y_i / R_i with R_i^2 = dd^2 +
     * y_i^2, and yv = hv dd / sqrt(1 - hv^2), over the common R0 R1: hv =
     * nv / (R0 R1), yv = dd nv / sqrt(R0^2 R1^2 - nv^2). */
    double dd2 = xu * xu + r->z0 * r->z0, dd = sqrt(dd2);
    double s0 = dd2 + r->y0 * r->y0, s1 = dd2 + r->y1 * r->y1, R0 = sqrt(s0), R1 = sqrt(s1);
    double nv = r->y0 * R1 + (double)v * (r->y1 * R0 - r->y0 * R1), p01 = s0 * s1, rv = p01 - nv * nv;
    double yv = rv > 1e-12 * p01 ? dd * nv / sqrt(rv) : r->y1;
    yv = dclamp(yv, r->y0, r->y1);
    return vadd(o, vadd(vadd(vscale(r->x, (float)xu), vscale(r->y, (float)yv)), vscale(r->z, (float)r->z0)));
}

/* ---- Triangles by solid angle where they are close: Arvo 1995,
 * "Stratified Sampling of Spherical Triangles", in the rearranged form of
 * Cycles' triangle_light_sample, with its rule for when: the longest edge
 * longer than the distance to the triangle's plane. Farther away, area
 * sampling is as good and cheaper. In double, for the same reason as the
 * rectangles: the pdf 1/Omega must match the warp. */

typedef struct { double x, y, z; } dvec3;
static inline dvec3 dv(vec3 a) { return (dvec3){a.x, a.y, a.z}; }
static inline dvec3 dsub(dvec3 a, dvec3 b) { return (dvec3){a.x - b.x, a.y - b.y, a.z - b.z}; }
static inline dvec3 dmadd(dvec3 a, dvec3 b, double s) { return (dvec3){a.x + b.x * s, a.y + b.y * s, a.z + b.z * s}; }
static inline dvec3 dscale(dvec3 a, double s) { return (dvec3){a.x * s, a.y * s, a.z * s}; }
static inline double ddot(dvec3 a, dvec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline dvec3 dcross(dvec3 a, dvec3 b) {
    return (dvec3){a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
static inline dvec3 dnorm(dvec3 a) {
    double l = sqrt(ddot(a, a));
    return l > 0.0 ? dscale(a, 1.0 / l) : a;
}

/* Whether light_sample samples triangle l by solid angle from x. */
static int tri_uses_solid_angle(const light_t *l, vec3 x) {
    float dist = vdot(vsub(l->p, x), l->n);
    return l->tri_longest2 > dist * dist && !near_plane(dist, x, l->tri_longest);
}

/* The solid angle of triangle (a, b, c) from x (Van Oosterom & Strackee 1983),
 * with the unit directions to its vertices. */
typedef struct {
    dvec3 A, B, C;                       /* unit directions to the vertices */
    double cos_a, cos_b, cos_c, mixed;   /* B . C, A . C, A . B, |A . (B x C)| */
} sph_tri_t;

static double tri_solid_angle(const light_t *l, vec3 x, sph_tri_t *t) {
    dvec3 p0 = dsub(dv(l->p), dv(x));
    t->A = dnorm(p0);
    t->B = dnorm(dsub(dv(vadd(l->p, l->u)), dv(x)));
    t->C = dnorm(dsub(dv(vadd(l->p, l->v)), dv(x)));
    t->mixed = fabs(ddot(t->A, dcross(t->B, t->C)));
    t->cos_a = ddot(t->B, t->C);
    t->cos_b = ddot(t->A, t->C);
    t->cos_c = ddot(t->A, t->B);
    return 2.0 * datan2(t->mixed, 1.0 + t->cos_a + t->cos_b + t->cos_c);
}

/* Solid-angle pdf of the point at t along unit d from o on triangle light
 * l, as light_sample would have drawn it (0 if it cannot). */
static float tri_pdf(const light_t *l, vec3 o, vec3 d, float t) {
    if (tri_uses_solid_angle(l, o)) {
        sph_tri_t tr;
        double omega = tri_solid_angle(l, o, &tr);
        return omega > 0.0 ? (float)(1.0 / omega) : 0.0f;
    }
    float cos_l = fabsf(vdot(d, l->n));
    if (!(cos_l > 0.0f)) return 0.0f;
    return t * t / (cos_l * l->area);
}

float light_triangle_pdf(const light_t *l, vec3 o, vec3 d, float t) {
    return l->type == LIGHT_TRIANGLE ? tri_pdf(l, o, d, t) : 0.0f;
}

static int sph_tri_sample(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s) {
    sph_tri_t tr;
    double omega = tri_solid_angle(l, x, &tr);
    if (!(omega > 1e-12)) return 0;
    dvec3 A = tr.A, B = tr.B, C = tr.C;
    double cos_a = tr.cos_a, cos_b = tr.cos_b, cos_c = tr.cos_c;
    double sin_b_sin_c_2 = (1.0 - cos_b * cos_b) * (1.0 - cos_c * cos_c);
    if (!(sin_b_sin_c_2 > 0.0)) return 0;
    double mixed = tr.mixed;
    /* A sub-triangle (A, B, C_) of area u1 Omega, then a point on the arc
     * from B to C_ (Arvo's steps 1-7; cos alpha and sin alpha here lack
     * the factor sin b sin c, divided out in temp). */
    double sa, ca;
    dsincos_2pi((double)u1 * omega, &sa, &ca);
    double cos_alpha = cos_a - cos_b * cos_c, sin_alpha = mixed;
    double t = ca * cos_alpha + sa * sin_alpha;
    double temp = (cos_c - 1.0) * t * cos_alpha / sin_b_sin_c_2;
    double q = (ca - cos_c + temp) / (1.0 - ca * cos_c + temp);
    q = dclamp(q, -1.0, 1.0);
    dvec3 U = dnorm(dmadd(C, A, -cos_b));
    dvec3 C_ = dnorm(dmadd(dscale(A, q), U, sqrt(dmax_nan_lo(1.0 - q * q, 0.0))));
    double cb = ddot(C_, B);
    double z = 1.0 - (double)u2 * (1.0 - cb);
    dvec3 V = dnorm(dmadd(C_, B, -cb));
    dvec3 D = dnorm(dmadd(dscale(B, z), V, sqrt(dmax_nan_lo(1.0 - z * z, 0.0))));
    /* The point where D meets the triangle's plane. */
    dvec3 n = dv(l->n);
    double dn = ddot(D, n);
    if (dn == 0.0) return 0;
    double th = ddot(dsub(dv(l->p), dv(x)), n) / dn;
    if (!(th > 0.0)) return 0;
    vec3 p = v3((float)(x.x + D.x * th), (float)(x.y + D.y * th), (float)(x.z + D.z * th));
    return finish_area_point(x, p, l->n, 1, l->area, omega, l->color, s);
}

/* ---- Area lights with a Spread (Cycles' kernel/light/area.h): a soft-box
 * grid whose radiance falls as max((tan a - tan theta) norm, 0) with the
 * angle theta from the normal, zero past the half angle a. From x only the
 * disk of radius t tan a around x's foot on the light's plane (t the
 * distance to it) can light x; as Cycles' area_light_spread_clamp_light,
 * the sampled region is the smallest of that disk's bounding box within
 * the light, the light and the disk (a true rectangle always its box, by
 * solid angle). Points of the region off the light or the disk are
 * rejected; the hit side finds the same region from the ray's origin, so
 * the pdfs agree. */

enum { SPREAD_BOX, SPREAD_LIGHT, SPREAD_DISK };

typedef struct {
    int kind, solid;
    float a0, a1, b0, b1;  /* the box, in the light's (a, b) coordinates */
    vec3 c;                /* x's foot on the plane, the disk's centre */
    float r, area;         /* the disk's radius; the region's area (not solid) */
    sph_rect_t sr;         /* the box by solid angle */
} spread_region_t;

static int spread_region(const light_t *l, vec3 x, spread_region_t *g) {
    float t = vdot(vsub(x, l->p), l->n);
    if (!(t > 0.0f)) return 0;
    g->c = vmadd(x, l->n, -t);
    g->r = t * l->spread_tan;
    vec3 q = vsub(g->c, l->p);
    float ca = vdot(q, l->du), cb = vdot(q, l->dv);
    float ra = g->r * vlen(l->du), rb = g->r * vlen(l->dv);
    g->a0 = kfmax(ca - ra, -1.0f);
    g->a1 = kfmin(ca + ra, 1.0f);
    g->b0 = kfmax(cb - rb, -1.0f);
    g->b1 = kfmin(cb + rb, 1.0f);
    if (!(g->a0 < g->a1 && g->b0 < g->b1)) return 0;
    g->kind = SPREAD_BOX;
    g->solid = l->type == LIGHT_RECT && l->rect_solid_angle &&
               sph_rect_init_part(l, x, g->a0, g->a1, g->b0, g->b1, &g->sr);
    if (g->solid) return 1;
    /* |u x v| is a quarter of a rectangle's area, 1/pi of an ellipse's. */
    float uv = l->area / (l->type == LIGHT_RECT ? 4.0f : K_PI);
    float box = uv * (g->a1 - g->a0) * (g->b1 - g->b0), disk = K_PI * g->r * g->r;
    g->area = box;
    if (l->area < g->area) { g->kind = SPREAD_LIGHT; g->area = l->area; }
    if (disk < g->area) { g->kind = SPREAD_DISK; g->area = disk; }
    return g->area > 0.0f && isfinite(g->area);
}

/* The grid's attenuation toward unit direction wi (from the shading point). */
static float spread_attenuation(const light_t *l, vec3 wi) {
    float c = -vdot(wi, l->n);
    if (!(c > 0.0f)) return 0.0f;
    float tan_t = sqrtf(kfmax(1.0f - c * c, 0.0f)) / c;
    return kfmax((l->spread_tan - tan_t) * l->spread_norm, 0.0f);
}

static int spread_sample(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s) {
    spread_region_t g;
    if (!spread_region(l, x, &g)) return 0;
    vec3 p;
    if (g.kind == SPREAD_BOX && g.solid) {
        p = sph_rect_sample(&g.sr, x, u1, u2);
    } else if (g.kind == SPREAD_DISK || (g.kind == SPREAD_LIGHT && l->type == LIGHT_ELLIPSE)) {
        float dx, dy;
        sample_concentric_disk(u1, u2, &dx, &dy);
        if (g.kind == SPREAD_DISK) {
            frame f = frame_from_normal(l->n);
            p = vadd(g.c, vadd(vscale(f.t, dx * g.r), vscale(f.b, dy * g.r)));
        } else {
            p = vadd(l->p, vadd(vscale(l->u, dx), vscale(l->v, dy)));
        }
    } else {
        float a0 = g.kind == SPREAD_BOX ? g.a0 : -1.0f, a1 = g.kind == SPREAD_BOX ? g.a1 : 1.0f;
        float b0 = g.kind == SPREAD_BOX ? g.b0 : -1.0f, b1 = g.kind == SPREAD_BOX ? g.b1 : 1.0f;
        p = vadd(l->p, vadd(vscale(l->u, a0 + (a1 - a0) * u1), vscale(l->v, b0 + (b1 - b0) * u2)));
    }
    /* On the light: a point of the disk or box may be off it. */
    vec3 q = vsub(p, l->p);
    float a = vdot(q, l->du), b = vdot(q, l->dv);
    if (l->type == LIGHT_RECT ? (fabsf(a) > 1.0f || fabsf(b) > 1.0f) : (a * a + b * b > 1.0f)) return 0;
    if (!finish_area_point(x, p, l->n, 0, g.solid ? l->area : g.area, g.solid ? g.sr.S : 0.0, l->color, s)) return 0;
    float att = spread_attenuation(l, s->wi);
    if (!(att > 0.0f)) return 0;
    s->li = vscale(s->li, att);
    return isfinite(s->pdf) && s->pdf > 0.0f;
}

/* light_intersect's pdf for a spread light hit at distance t along unit d
 * from o, where the attenuation is positive. */
static float spread_pdf(const light_t *l, vec3 o, vec3 d, float t) {
    spread_region_t g;
    if (!spread_region(l, o, &g)) return 0.0f;
    if (g.solid) return (float)(1.0 / g.sr.S);
    return t * t / (-vdot(d, l->n) * g.area);
}

static int sample_shape(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s);

int light_sample(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s) {
    if (!sample_shape(l, x, u1, u2, s)) return 0;
    if (l->spot) {
        /* Cycles masks by the direction from the sampled point, not the centre. */
        float mask = spot_mask(l, vneg(s->wi));
        if (!(mask > 0.0f)) return 0;
        s->li = vscale(s->li, mask);
    }
    return 1;
}

static int sample_shape(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s) {
    switch (l->type) {
    case LIGHT_SUN: {
        s->delta = !(l->sun_one_minus_cos > 0.0f);
        if (s->delta) {
            s->wi = l->u;
            s->pdf = 1.0f;
        } else {
            frame f = frame_from_normal(l->u);
            s->wi = frame_to_world(&f, light_sample_cone(u1, u2, l->sun_one_minus_cos));
            s->pdf = 1.0f / (2.0f * K_PI * l->sun_one_minus_cos);
        }
        s->li = l->color;
        s->dist = INFINITY;
        s->p = vadd(x, s->wi);  /* a direction: callers test dist for infinity */
        s->n = vneg(s->wi);
        return 1;
    }
    case LIGHT_POINT: {
        vec3 d = vsub(l->p, x);
        float d2 = vdot(d, d);
        if (!(d2 > 0.0f)) return 0;
        s->dist = sqrtf(d2);
        s->wi = vscale(d, 1.0f / s->dist);
        s->p = l->p;
        s->n = vneg(s->wi);
        s->li = vscale(l->color, 1.0f / d2);
        s->pdf = 1.0f;
        s->delta = 1;
        return 1;
    }
    case LIGHT_SPHERE: {
        vec3 d = vsub(l->p, x);
        float d2 = vdot(d, d);
        float r2 = l->radius * l->radius;
        if (d2 <= r2) return 0;  /* inside the light: it lights nothing there */
        /* The uniform cone of directions that meet the sphere (pbrt-v4,
         * Sphere::Sample), drawn by 1 - cos from the stable form; its pdf
         * is the one light_intersect gives a BSDF ray that hits. */
        float omc = sphere_cone_one_minus_cos(d2, r2);
        float dc = sqrtf(d2);
        if (!(omc > 1e-30f)) {
            /* r/d below 1e-15: the cone's pdf has no float; a point of the
             * same intensity (I = L pi r^2), which no BSDF ray can hit. */
            s->dist = dc;
            s->wi = vscale(d, 1.0f / dc);
            s->p = l->p;
            s->n = vneg(s->wi);
            s->li = vscale(l->color, K_PI * r2 / d2);
            s->pdf = 1.0f;
            s->delta = 1;
            return 1;
        }
        frame f = frame_from_normal(vscale(d, 1.0f / dc));
        vec3 wi = frame_to_world(&f, light_sample_cone(u1, u2, omc));
        /* The first hit along wi: the chord's half length from the line's
         * distance to the centre; a direction rounding put just outside
         * misses, as it does for light_intersect. */
        double b, disc = sphere_line_disc(d, (double)r2, wi, &b);
        if (!(disc >= 0.0)) return 0;
        float t = (float)(b - sqrt(disc));
        if (!(t > 0.0f)) return 0;
        s->wi = wi;
        s->dist = t;
        s->p = vmadd(x, wi, t);
        s->n = vnorm(vsub(s->p, l->p));
        s->li = l->color;
        s->pdf = 1.0f / (2.0f * K_PI * omc);
        s->delta = 0;
        return 1;
    }
    case LIGHT_POINT_SOFT: {
        /* Cycles' point_light_sample without is_sphere: a uniform point on the
         * disk of radius r centred on the light and facing x (kernel/light/point.h). */
        vec3 d = vsub(x, l->p);
        float dl = vlen(d);
        if (!(dl > 0.0f)) return 0;
        vec3 n = vscale(d, 1.0f / dl);
        frame f = frame_from_normal(n);
        float dx, dy;
        sample_concentric_disk(u1, u2, &dx, &dy);
        vec3 p = vadd(l->p, vadd(vscale(f.t, dx * l->radius), vscale(f.b, dy * l->radius)));
        return finish_area_sample(x, p, n, 0, l->area, l->color, s);
    }
    case LIGHT_RECT: {
        if (l->spread) return spread_sample(l, x, u1, u2, s);
        sph_rect_t r;
        if (l->rect_solid_angle && sph_rect_init(l, x, &r)) {
            vec3 p = sph_rect_sample(&r, x, u1, u2);
            return finish_area_point(x, p, l->n, 0, l->area, r.S, l->color, s);
        }
        vec3 p = vadd(l->p, vadd(vscale(l->u, 2.0f * u1 - 1.0f), vscale(l->v, 2.0f * u2 - 1.0f)));
        return finish_area_sample(x, p, l->n, 0, l->area, l->color, s);
    }
    case LIGHT_ELLIPSE: {
        if (l->spread) return spread_sample(l, x, u1, u2, s);
        float dx, dy;
        sample_concentric_disk(u1, u2, &dx, &dy);
        vec3 p = vadd(l->p, vadd(vscale(l->u, dx), vscale(l->v, dy)));
        return finish_area_sample(x, p, l->n, 0, l->area, l->color, s);
    }
    case LIGHT_TRIANGLE: {
        if (tri_uses_solid_angle(l, x)) return sph_tri_sample(l, x, u1, u2, s);
        float b1, b2;
        sample_uniform_triangle(u1, u2, &b1, &b2);
        /* p = p0 + b1 e1 + b2 e2 with u, v the edges from p0. */
        vec3 p = vadd(l->p, vadd(vscale(l->u, b1), vscale(l->v, b2)));
        return finish_area_sample(x, p, l->n, 1, l->area, l->color, s);
    }
    default:
        return 0;
    }
}

/* Ray-plane hit at t in (0, tmax), or 0. */
static int plane_hit(vec3 o, vec3 d, vec3 p, vec3 n, float tmax, float *t) {
    float dn = vdot(d, n);
    if (dn == 0.0f) return 0;
    float th = vdot(vsub(p, o), n) / dn;
    if (!(th > 0.0f && th < tmax)) return 0;
    *t = th;
    return 1;
}

static int intersect_shape(const light_t *l, vec3 o, vec3 d, float tmax, float *t, float *pdf);

int light_intersect(const light_t *l, vec3 o, vec3 d, float tmax, float *t, vec3 *radiance, float *pdf) {
    float att = 1.0f;
    if (l->spread && !((att = spread_attenuation(l, d)) > 0.0f)) return 0;
    if (!intersect_shape(l, o, d, tmax, t, pdf)) return 0;
    *radiance = vscale(l->color, att);
    if (l->spot) {
        float mask = spot_mask(l, vneg(d));
        if (!(mask > 0.0f)) return 0;
        *radiance = vscale(*radiance, mask);
    }
    return 1;
}

static int intersect_shape(const light_t *l, vec3 o, vec3 d, float tmax, float *t, float *pdf) {
    switch (l->type) {
    case LIGHT_SUN:
        /* Seen only by rays that escape, inside its cone. */
        if (isfinite(tmax) || !(l->sun_one_minus_cos > 0.0f)) return 0;
        {
            /* Inside the cone: by the sine where the cosine cannot tell
             * (a half angle under 60 degrees), by the cosine beyond. */
            float c = vdot(d, l->u);
            vec3 x = vcross(d, l->u);
            if (l->sun_cos > 0.5f ? !(c > 0.0f && vdot(x, x) <= l->sun_sin2) : c < l->sun_cos) return 0;
        }
        *t = INFINITY;
        *pdf = 1.0f / (2.0f * K_PI * l->sun_one_minus_cos);
        return 1;
    case LIGHT_RECT:
    case LIGHT_ELLIPSE: {
        if (vdot(d, l->n) >= 0.0f) return 0;  /* one-sided: seen from its front only */
        if (!plane_hit(o, d, l->p, l->n, tmax, t)) return 0;
        vec3 q = vsub(vmadd(o, d, *t), l->p);
        float a = vdot(q, l->du), b = vdot(q, l->dv);  /* q = a u + b v */
        int inside = l->type == LIGHT_RECT ? (fabsf(a) <= 1.0f && fabsf(b) <= 1.0f) : (a * a + b * b <= 1.0f);
        if (!inside) return 0;
        if (l->spread) {
            *pdf = spread_pdf(l, o, d, *t);
            return 1;
        }
        sph_rect_t r;
        if (l->type == LIGHT_RECT && l->rect_solid_angle && sph_rect_init(l, o, &r))
            *pdf = (float)(1.0 / r.S);
        else
            *pdf = (*t) * (*t) / (-vdot(d, l->n) * l->area);
        return 1;
    }
    case LIGHT_SPHERE: {
        vec3 oc = vsub(l->p, o);
        float r2 = l->radius * l->radius, d2 = vdot(oc, oc);
        /* The discriminant as r^2 - h^2, h the line's distance from the
         * centre: b^2 - (d^2 - r^2) loses every digit for a small sphere. */
        double b, disc = sphere_line_disc(oc, (double)r2, d, &b);
        if (!(disc >= 0.0)) return 0;
        float th = (float)(d2 > r2 ? b - sqrt(disc) : b + sqrt(disc));
        if (!(th > 0.0f && th < tmax)) return 0;
        *t = th;
        /* From inside, light_sample gives nothing: BSDF rays carry it all.
         * Outside, light_sample's pdf, from the same function. */
        if (d2 > r2) {
            float omc = sphere_cone_one_minus_cos(d2, r2);
            *pdf = omc > 1e-30f ? 1.0f / (2.0f * K_PI * omc) : 0.0f;
        } else {
            *pdf = 0.0f;
        }
        return 1;
    }
    case LIGHT_POINT_SOFT: {
        vec3 n = vsub(o, l->p);
        float dl = vlen(n);
        if (!(dl > 0.0f)) return 0;
        n = vscale(n, 1.0f / dl);  /* the disk faces the ray's origin */
        if (!plane_hit(o, d, l->p, n, tmax, t)) return 0;
        vec3 q = vsub(vmadd(o, d, *t), l->p);
        if (vdot(q, q) > l->radius * l->radius) return 0;
        float cos_l = -vdot(d, n);
        if (!(cos_l > 0.0f)) return 0;
        *pdf = (*t) * (*t) / (cos_l * l->area);
        return 1;
    }
    default:
        return 0;
    }
}
