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
/* The Principled BSDF's Fresnels (Cycles' FresnelGeneralizedSchlick with a
 * negative exponent, and FresnelF82Tint), F = colour x: */
#define MF_FRESNEL_GENERALIZED 8  /* mix(f0, 1, s), s the exact dielectric F of ior remapped from F0(ior)..1 to 0..1;
                                   * on glass, transmission tint (1 - that) */
#define MF_FRESNEL_F82 16      /* Schlick from f0 less B cos (1 - cos)^6 (Kutz et al. 2021, F82-tint) */
#define MF_COAT 32             /* a coat: what lies under it is tinted by tint^(path length) */
/* The Metallic BSDF's Physical Conductor (Cycles' FresnelConductor): the
 * exact Fresnel of a complex index f0 + i tint per channel (pbrt-v4 9.3.6). */
#define MF_FRESNEL_CONDUCTOR 64
#define MF_FLAGS_ALL 127

/* Below this alpha Cycles treats the lobe as a delta (alpha_x alpha_y <=
 * 5e-7); the exporter turns such lobes into the mirror and smooth glass. */
#define MF_ALPHA_MIN 7.1e-4f

vec3 microfacet_eval(const lobe_t *l, vec3 wo, vec3 wi, int entering);
/* Unpolarised reflectance of a conductor of index n + i k (n, k >= 0) at cos_i. */
float fresnel_conductor(float cos_i, float n, float k);
/* The lobe's Multiscatter energy compensation at cos theta_o = mu (1 for
 * the others), a function of wo alone; microfacet_eval_energy is
 * microfacet_eval with it computed once per shading point (bsdf_prepare). */
vec3 microfacet_energy(const lobe_t *l, float mu, int entering);
vec3 microfacet_eval_energy(const lobe_t *l, vec3 wo, vec3 wi, int entering, vec3 energy);
float microfacet_pdf(const lobe_t *l, vec3 wo, vec3 wi, int entering);
/* The lobe's view at wo (mf_view_t), then f at wi from it and, if pdf is
 * not NULL, the pdf too: microfacet_eval and microfacet_pdf in one pass,
 * sharing the half vector, D and Lambda, to the same bits. */
void microfacet_view(const lobe_t *l, vec3 wo, int entering, mf_view_t *v);
vec3 microfacet_eval_pdf(const lobe_t *l, const mf_view_t *v, vec3 wo, vec3 wi, int entering, float *pdf);
float microfacet_pdf_view(const lobe_t *l, const mf_view_t *v, vec3 wo, vec3 wi, int entering);
/* A direction by the lobe's own sampling, or 0 where the sample fails
 * (under the surface, total internal reflection). */
int microfacet_sample(const lobe_t *l, vec3 wo, float u1, float u2, int entering, vec3 *wi);

/* F at wo.h = c of a reflection lobe, its colour included (the mirror's at c = wo.z). */
vec3 microfacet_reflection_fresnel(const lobe_t *l, float c);
/* A dielectric's reflectance and transmittance at wo.h = c (colour included):
 * the exact Fresnel's, or with MF_FRESNEL_GENERALIZED the Principled glass's
 * (reflection mix(f0, 1, s), transmission tint times the rest). */
void dielectric_fresnel(const lobe_t *l, float c, float eta, vec3 *R, vec3 *T);
/* Rough glass's cosine-weighted albedo average (its Multiscatter E_avg). */
float microfacet_glass_e_avg(const lobe_t *l, int entering);
/* Cosine-weighted average 2 int F(mu, eta) mu dmu of the exact dielectric Fresnel. */
float fresnel_dielectric_avg(float eta);
/* What a layer (a lobe with MF_FRESNEL_GENERALIZED: the specular layer or
 * the coat) passes on to the lobes under it at cos theta_o = mu, as
 * Cycles' closure_layering_weight of bsdf_albedo: 1 - its weight times the
 * largest channel of its estimated albedo (bsdf_microfacet_estimate_albedo,
 * with the Multiscatter GGX darkening), then a coat's tint over the
 * refracted path, mix(1, tint^(1 / cos theta_t), weight). */
vec3 microfacet_layer_transmit(const lobe_t *l, float mu);
/* The same from the layer's albedo a = microfacet_layer_albedo(l, mu, v),
 * v its microfacet_view at mu or NULL; the albedo's
 * channel average is microfacet_albedo_estimate. One lookup per view. */
vec3 microfacet_layer_albedo(const lobe_t *l, float mu, const mf_view_t *v);
vec3 microfacet_layer_transmit_albedo(const lobe_t *l, float mu, vec3 a);
/* Its estimated albedo (without colour) at mu: the lobe selection's weight. */
float microfacet_albedo_estimate(const lobe_t *l, float mu);

#endif
