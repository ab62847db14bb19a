/* Microfacet lobes as Cycles has them (intern/cycles/kernel/closure/
 * bsdf_microfacet.h): GGX (Trowbridge-Reitz) and Beckmann normal
 * distributions with height-correlated Smith masking-shadowing, GGX sampled
 * by its visible normals, reflection with a constant or Schlick Fresnel, and
 * rough dielectrics after Walter et al. 2007, "Microfacet Models for
 * Refraction through Rough Surfaces". Same local frame as bsdf.h: wo.z > 0.
 *
 * A lobe row carries alpha (Cycles' roughness^2) in its exponent field and
 * the MF_* flags below in its last field. */
#ifndef KAJIYA_MICROFACET_H
#define KAJIYA_MICROFACET_H

#include "bsdf.h"

#define MF_BECKMANN 1          /* Beckmann distribution, else GGX */
#define MF_MULTISCATTER 2      /* Multiscatter GGX: single-scatter albedo compensated (reflection, glass) */
#define MF_FRESNEL_SCHLICK 4   /* reflection F = Schlick with F0 = colour, else F = colour */
#define MF_FLAGS_ALL 7

/* Below this alpha Cycles treats the lobe as a delta (alpha_x alpha_y <=
 * 5e-7); the exporter turns such lobes into the mirror and smooth glass. */
#define MF_ALPHA_MIN 7.1e-4f

vec3 microfacet_eval(const lobe_t *l, vec3 wo, vec3 wi, int entering);
float microfacet_pdf(const lobe_t *l, vec3 wo, vec3 wi, int entering);
/* A direction by the lobe's own sampling, or 0 where the sample fails
 * (under the surface, total internal reflection). */
int microfacet_sample(const lobe_t *l, vec3 wo, float u1, float u2, int entering, vec3 *wi);

#endif
