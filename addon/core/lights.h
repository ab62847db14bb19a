/* Lights: the scene's point, sphere and area lights and its emissive
 * triangles, one list, chosen for next-event estimation by their importance
 * at the shading point: each light's for a few, through a light tree
 * (light_tree.h) for many. */
#ifndef KAJIYA_LIGHTS_H
#define KAJIYA_LIGHTS_H

#include <stdint.h>
#include "kmath.h"
#include "light_tree.h"
#include "rng.h"

/* Layout of one light row as the exporter writes it (17 floats):
 * type, r, g, b, px, py, pz, ux, uy, uz, vx, vy, vz, radius, a, b, flags.
 * Colour is intensity (W/sr) for point lights, irradiance (W/m^2) for a sun
 * of angle 0, radiance for the others, already in Cycles' units. Area lights:
 * u, v are the half-extent axes, emitting on the side of u x v. Point-like
 * lights with a non-zero u are spots: u is the unit axis, a = cos(half the
 * spot size), b = blend. Suns: u is the unit direction toward the sun,
 * a = half its angle in radians (0: a delta light); the angle, not its
 * cosine, which float32 rounds to 1 below 0.028 degrees. flags: the kinds of ray the
 * light is invisible to (Object > Visibility > Ray Visibility), scene.h's
 * VIS_CAMERA, VIS_DIFFUSE, VIS_GLOSSY and VIS_TRANSMISSION bits, plus
 * LIGHT_NO_SHADOW; 0 for a light every ray sees that casts shadows; plus
 * 256 times its light-linking entry (scene.h's link masks; 0: unlinked). Area
 * lights with a Spread under 180 degrees: a = half the spread in radians,
 * b = 1 (b = 0: a Lambertian emitter). */
#define LIGHT_FLOATS 17
/* The flags' ray-kind bits (scene.h's VIS_CAMERA | VIS_DIFFUSE | VIS_GLOSSY
 * | VIS_TRANSMISSION: a light casts no shadow to hide), and Light > Cast
 * Shadow off: its shadow rays are never occluded (Cycles'
 * SHADER_CAST_SHADOW cleared). */
#define LIGHT_RAY_BITS 15u
#define LIGHT_NO_SHADOW 16u
#define LIGHT_LINK_ALL (~(uint64_t)0)
/* Whether a light of membership mask lights (is blocked by) set s; s < 0,
 * no receiver (a camera ray), always. */
static inline int light_link_match(uint64_t mask, int32_t s) { return s < 0 || ((mask >> s) & 1u); }

enum {
    LIGHT_POINT = 0,       /* radius 0: a delta light */
    LIGHT_SPHERE = 1,      /* a point light with radius > 0 (Cycles 4.0+) */
    LIGHT_RECT = 2,        /* square and rectangle area lights */
    LIGHT_ELLIPSE = 3,     /* disk and ellipse area lights */
    LIGHT_TRIANGLE = 4,    /* an emissive triangle, two-sided like Cycles' */
    LIGHT_POINT_SOFT = 5,  /* a point light with radius and Cycles' soft falloff (its
                              default): a disk of that radius facing the shading point */
    LIGHT_SUN = 6          /* a distant light: a cone of directions, or one (angle 0) */
};

typedef struct {
    int32_t type;
    int32_t prim;          /* triangle, leaf order, for LIGHT_TRIANGLE */
    uint32_t hidden;       /* VIS_* kinds of ray that do not see it (a triangle's: its object's) */
    int32_t no_shadow;     /* casts no shadow: its shadow rays are not traced */
    /* Light linking (Cycles' light_set_membership, shadow_set_membership):
     * bit s set if the light lights receivers of light set s, is blocked by
     * blockers of shadow set s; all ones for an unlinked light. link_entry:
     * the row's entry in the scene's table, which fills them. */
    uint64_t light_mask, shadow_mask;
    int32_t link_entry;
    vec3 color;            /* intensity or radiance */
    vec3 p, u, v;          /* position / centre / first vertex; axes or edges */
    vec3 n;                /* unit emitting normal of planar lights */
    float radius;
    float area;
    int32_t spot;          /* point-like light masked by a cone around u */
    float spot_cos, spot_blend;
    /* Suns: cos, sin^2 and 1 - cos of the half angle, the last two computed
     * from the angle (1 - cos = 2 sin^2(a/2)), so a small sun's cone is
     * exact where its cosine is 1 in float; a delta has 1 - cos = 0. */
    float sun_cos, sun_sin2, sun_one_minus_cos;
    /* Rectangles: unit axes along u and v, full side lengths, and whether
     * they are orthogonal (then sampled by solid angle). */
    vec3 rect_x, rect_y;
    float rect_lu, rect_lv;
    float rect_size;       /* max(rect_lu, rect_lv) */
    vec3 rect_corner;      /* p - u - v */
    int32_t rect_solid_angle;
    /* Rectangles and ellipses: the dual basis of (u, v) in their plane,
     * q . du and q . dv the coordinates of q = a u + b v, which a shear
     * (a rotated, non-uniformly scaled parent) makes non-orthogonal. */
    vec3 du, dv;
    /* For selection by importance: a bounding sphere (its squared radius
     * floored at 1e-30) and the power. */
    vec3 centre;
    float bound_r2, power;
    /* Area lights with a Spread: tan of the half angle and Cycles'
     * normalisation (scene/light.cpp), radiance scaled by
     * max((spread_tan - tan theta) spread_norm, 0) (area.h). */
    int32_t spread;
    float spread_half, spread_tan, spread_norm;
    /* Triangles: the longest edge, squared and not (tri_uses_solid_angle). */
    float tri_longest2, tri_longest;
} light_t;

typedef struct {
    vec3 wi;               /* unit direction from the shading point */
    vec3 li;               /* radiance (or intensity / d^2 for delta lights) */
    vec3 p, n;             /* the point on the light and its normal */
    float dist;
    float pdf;             /* solid-angle pdf; 1 for a delta light */
    int delta;
} light_sample_t;

typedef struct {
    light_t *lights;
    float *cdf, *pmf;      /* selection by power (cdf: only without the tree) */
    int32_t count;
    int32_t *visible;      /* lights a ray can hit: area, sphere, soft point (not triangles,
                              which are in the BVH, nor delta lights) */
    int32_t visible_count;
    int32_t by_importance; /* few lights: chosen per shading point (light_select) */
    uint32_t hidden_kinds; /* the VIS_* ray kinds some light is invisible to */
    /* Every light a ray can cross (visible) is a sun, which only a ray that
     * meets no surface reaches (intersect_shape): a ray that hits one skips
     * lights_crossed. */
    int32_t suns_only_visible;
    float distant_prob;    /* total probability of the suns, by power either way */
    float power;           /* of all lights, as light_power weighs them (selection by power) */
    /* More than LIGHT_IMPORTANCE_MAX lights: the light tree over all but
     * the suns, which keep their share by power (distant_prob; their
     * indices in suns[0..sun_count)). */
    light_tree_t tree;
    int32_t *suns;
    int32_t sun_count;
} light_set_t;

/* Up to this many lights are chosen by their importance at the shading
 * point, an O(count) loop per vertex; more through the light tree. (The
 * tree at 4-64 sphere lights: 1-3% more relMSE x spp, about the same time.) */
#define LIGHT_IMPORTANCE_MAX 64

/* Whether light_select reuses its u (the few-lights path: u's remainder
 * places the point on the light), or takes u as a number for the choice
 * alone (the tree: the point needs numbers of its own). */
static inline int light_set_reuses_u(const light_set_t *set) { return set->count <= LIGHT_IMPORTANCE_MAX; }

/* A uniform direction in the cone around +z whose half angle has 1 - cos =
 * one_minus_cos (given in a stable form, not as 1 - cos in float), u in
 * [0, 1) to 1 - cos(theta) = u one_minus_cos; pdf 1 / (2 pi one_minus_cos). */
static inline vec3 light_sample_cone(float u, float v, float one_minus_cos) {
    float m = u * one_minus_cos;  /* 1 - cos(theta) */
    float sin_t = sqrtf(kfmax(m * (2.0f - m), 0.0f));
    float phi = 2.0f * K_PI * v;
    return v3(cosf(phi) * sin_t, sinf(phi) * sin_t, 1.0f - m);
}

/* The cone from a point at squared distance d2 > r2 from the centre of a
 * sphere of squared radius r2 that just holds the sphere: 1 - cos of its
 * half angle as sin^2 / (1 + cos), exact where 1 - cos in float is not
 * (r/d below 1e-3). Sphere lights and caustic cones share it, on the
 * sampling side and the hit side alike, so their pdfs agree. */
static inline float sphere_cone_one_minus_cos(float d2, float r2) {
    float s2 = r2 / d2;
    return s2 / (1.0f + sqrtf(kfmax(1.0f - s2, 0.0f)));
}

/* For the line along unit wi from a point at d from a sphere's centre
 * (d = centre - point): r^2 - h^2, h the line's distance from the centre,
 * and b = wi . d. Not a cosine test, which float cannot resolve for a small
 * sphere; in double, so that the sampling side (which drops the rare
 * direction that rounding put outside) and the hit side agree exactly. */
static inline double sphere_line_disc(vec3 d, double r2, vec3 wi, double *b) {
    double dx = d.x, dy = d.y, dz = d.z, wx = wi.x, wy = wi.y, wz = wi.z;
    *b = wx * dx + wy * dy + wz * dz;
    double px = dx - wx * *b, py = dy - wy * *b, pz = dz - wz * *b;
    return r2 - (px * px + py * py + pz * pz);
}

/* Whether that line meets the sphere of squared radius r2 ahead of a point
 * outside it. */
static inline int sphere_cone_contains(vec3 d, float r2, vec3 wi) {
    double b;
    return sphere_line_disc(d, (double)r2, wi, &b) >= 0.0 && b > 0.0;
}

/* Parses one exported row; returns 0, or -1 if it is unusable (non-finite,
 * zero size or zero power): such lights are dropped and counted. */
int light_from_row(light_t *l, const float *row);
/* Builds the selection distribution; lights must be filled. -1 on OOM. */
int light_set_build(light_set_t *set, float scene_radius);
void light_set_free(light_set_t *set);
/* The lights' importance at a shading point (light_select's distribution),
 * computed once for all the point's shadow rays; empty by power alone. */
typedef struct {
    float wi[LIGHT_IMPORTANCE_MAX];
    float w;               /* their sum */
    vec3 x;                /* the shading point, for the tree */
} light_weights_t;
void light_weights(const light_set_t *set, vec3 x, light_weights_t *lw);
/* Chooses a light for the shading point of lw with u in [0, 1); *prob is its
 * probability (0 and -1 if none can be chosen), *u_remapped where u fell in
 * the light's share, rescaled to [0, 1) (sample_discrete's reuse), if
 * light_set_reuses_u; else u itself. rng: fresh numbers for a deep tree
 * (may be NULL). */
int32_t light_select(const light_set_t *set, const light_weights_t *lw, float u, rng_t *rng, float *prob,
                     float *u_remapped);
/* The probability that light_select at x chooses light li. */
float light_select_prob(const light_set_t *set, vec3 x, int32_t li);
/* The lights a ray may cross (light_intersect decides): the visible list
 * for a few lights, the suns and a walk of the tree's bounds for many. */
typedef struct {
    int32_t k;
    light_tree_ray_t tr;
} light_cross_t;
void light_cross_begin(const light_set_t *set, vec3 o, vec3 d, float tmax, light_cross_t *c);
/* The next candidate's index, -1 at the end. */
int32_t light_cross_next(const light_set_t *set, light_cross_t *c);

/* Samples a point on light l as seen from x. Returns 0 if it cannot reach x. */
int light_sample(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s);
/* A ray crossing light l within (0, tmax): its distance, the radiance it
 * sees and the solid-angle pdf light_sample would have had for that point
 * (0 where light_sample cannot sample it). Lights are transparent to rays,
 * as in Cycles: a ray gathers every light it crosses. */
int light_intersect(const light_t *l, vec3 o, vec3 d, float tmax, float *t, vec3 *radiance, float *pdf);
/* For a ray from o along unit d that hit emissive triangle l at distance t:
 * the solid-angle pdf light_sample would have had for that point. */
float light_triangle_pdf(const light_t *l, vec3 o, vec3 d, float t);

#endif
