/* Materials and their BSDFs, evaluated in the local shading frame (+z is the
 * shading normal, on the side the ray arrived from). */
#ifndef KAJIYA_BSDF_H
#define KAJIYA_BSDF_H

#include "kmath.h"

#define MATERIAL_FLOATS 6  /* base colour rgb, emission rgb (radiance) */

typedef struct {
    vec3 albedo;           /* Lambert reflectance rho, in [0, 1] */
    vec3 emission;         /* emitted radiance, Cycles' colour x strength */
} material_t;

typedef struct {
    vec3 wi;               /* sampled direction, local frame */
    vec3 weight;           /* f cos / pdf */
    float pdf;
} bsdf_sample_t;

/* Lambert, thesis 2.6.1: f = rho / pi. */
vec3 bsdf_eval(const material_t *m, vec3 wo, vec3 wi);
float bsdf_pdf(const material_t *m, vec3 wo, vec3 wi);
/* Cosine-weighted sampling (thesis 4.4.1); returns 0 if no direction. */
int bsdf_sample(const material_t *m, vec3 wo, float u1, float u2, bsdf_sample_t *s);

#endif
