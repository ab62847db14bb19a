/* Hair BSDFs: Blender's Principled Hair BSDF in its Chiang model (Chiang et
 * al. 2016, "A Practical and Controllable Hair and Fur Model for Production
 * Path Tracing"; pbrt-v3 9.9 and pbrt-v4 9.9 HairBSDF; Cycles'
 * kernel/closure/bsdf_principled_hair_chiang.h) and the plain Hair BSDF
 * (Cycles' kernel/closure/bsdf_hair.h: Reflection or Transmission).
 *
 * A hair BSDF sees the strand as a whole fibre: it needs the curve's unit
 * tangent t (root to tip) and h in [-1, 1], the hit's signed offset across
 * the fibre's width as seen along the ray (pbrt's h, Cycles' bsdf->h). The
 * functions take any frame in which t, wo and wi are given alike; what
 * they return is S = f |cos| (the measure of Cycles' closure eval), so
 * light leaving through the fibre (TT, TRT) is part of S, and no surface
 * normal enters. A curve primitive gives (t, h) directly; tube triangles
 * get them from hair_tube_geometry. */
#ifndef KAJIYA_HAIR_H
#define KAJIYA_HAIR_H

#include "kmath.h"

enum { HAIR_CHIANG = 0, HAIR_REFLECTION = 1, HAIR_TRANSMISSION = 2 };

/* Principled Hair's parametrizations (Blender's node enum). */
enum { HAIR_PARAM_COLOR = 0, HAIR_PARAM_MELANIN = 1, HAIR_PARAM_ABSORPTION = 2 };
/* The largest flags of a hair row: parametrization + 4 x 65535 (bsdf.c). */
#define HAIR_FLAGS_MAX (3 + 4 * 65535)

/* The node's inputs as exported (before the strand's random). */
typedef struct {
    int32_t parametrization; /* HAIR_PARAM_* */
    vec3 rgb;                /* Color, Tint or Absorption Coefficient (the parametrization's) */
    float melanin, melanin_redness, random_color;
    float roughness, radial_roughness, coat, ior, offset; /* offset: radians */
    float random_roughness;
} hair_inputs_t;

/* One hair lobe ready to evaluate at one strand. */
typedef struct {
    int32_t model;           /* HAIR_* */
    /* Chiang: absorption per unit of fibre diameter, longitudinal
     * variances (R from Coat, then TT, TRT, the residual), the azimuthal
     * logistic's scale, the cuticle tilt (radians), the index. */
    vec3 sigma;
    float v[4];
    float s;
    float alpha;
    float eta;
    /* Hair BSDF: RoughnessU, RoughnessV (clamped as Cycles) and Cycles'
     * offset (minus the node's Offset). */
    float roughness1, roughness2, offset;
} hair_t;

/* The Chiang lobe of a Principled Hair BSDF with these inputs on a strand
 * whose random number (Cycles' Hair Info Random) is `random`. */
void hair_chiang_setup(hair_t *p, const hair_inputs_t *in, float random);
/* The plain Hair BSDF's lobe (transmission 0: Reflection, 1: Transmission). */
void hair_plain_setup(hair_t *p, int transmission, float roughness_u, float roughness_v, float offset);

/* Where a hair BSDF is evaluated: what a curve primitive fills in (tube
 * triangles through hair_tube_geometry). */
typedef struct {
    vec3 t;        /* unit tangent, root to tip (Cycles' normalize(dPdu)) */
    float h;       /* offset across the width in [-1, 1] (Cycles' bsdf->h) */
    vec3 n;        /* the shading normal: the plain Hair BSDF's side test */
} hair_geom_t;

/* S = f |cos| toward wi seen from wo (unit vectors), and its sampling pdf
 * over solid angle (the density hair_bsdf_sample draws from). */
vec3 hair_bsdf_eval(const hair_t *p, const hair_geom_t *g, vec3 wo, vec3 wi);
float hair_bsdf_pdf(const hair_t *p, const hair_geom_t *g, vec3 wo, vec3 wi);
/* Draws wi from three uniform numbers; *weight = S / pdf. Returns 0 if
 * nothing was drawn (or it has no value: the plain Hair BSDF's sides). */
int hair_bsdf_sample(const hair_t *p, const hair_geom_t *g, vec3 wo, float u0, float u1, float u2, vec3 *wi,
                     vec3 *weight, float *pdf);

/* (t, h) at a hit on a tube of triangles around the curve: the axis's
 * tangent `axis` made perpendicular to the tube's radial shading normal n,
 * and h = n . normalize(wo x t), Cycles' dot(cross(Ng, X), Z) for thick
 * curves (wo toward the viewer). Returns 0 where they do not exist (no
 * tangent, or a view along the strand: h is then 0). */
int hair_tube_geometry(vec3 n, vec3 wo, vec3 axis, vec3 *t, float *h);

#endif
