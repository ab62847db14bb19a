/* Materials and their BSDFs (thesis, chapter 2.5-2.6 and 4.4), evaluated in
 * the local shading frame: +z is the shading normal on the geometric side the
 * ray came from; transmitted directions have wi.z < 0. For a material with
 * a glossy, mirror or glass lobe it is the valid-reflection normal, so
 * wo.z > 0; a Lambert-only one keeps the interpolated normal, under which
 * wo may lie at a smooth silhouette (the Lambert lobe does not depend on it).
 *
 * A material is a weighted sum of up to MAX_LOBES lobes (Blender's Mix and
 * Add shaders), each lobe's weight folded into its colour. A lobe may lie
 * under others (the Principled BSDF's layers, Cycles' closure_layering_weight
 * in kernel/svm/closure.h): its colour is then scaled, per view, by 1 - the
 * directional albedo of each layer above it (and a coat's tint). */
#ifndef KAJIYA_BSDF_H
#define KAJIYA_BSDF_H

#include <stdint.h>
#include "kmath.h"
#include "hair.h"

#define MAX_LOBES 6
/* type, r, g, b, exponent (alpha), ior, texture, MF_* flags, then the
 * Fresnel's f0 rgb, the F82 B or coat tint rgb, the mask of the lobes
 * above (bit j: row lobe j), the layer's weight (a coat's Coat Weight),
 * a microfacet lobe's alpha_y (0: alpha, isotropic) and its tangent's
 * rotation about the normal (Cycles' Rotation, in turns). */
#define LOBE_FLOATS 18
/* emission rgb, lobe count, lobes, then the transparent weight rgb and the
 * holdout weight */
#define MATERIAL_TRANSPARENT (4 + MAX_LOBES * LOBE_FLOATS)
#define MATERIAL_HOLDOUT (MATERIAL_TRANSPARENT + 3)
#define MATERIAL_FLOATS (MATERIAL_HOLDOUT + 1)

enum {
    LOBE_LAMBERT = 1,      /* rho / pi, cosine sampled (thesis 2.6.1, 4.4.1) */
    LOBE_PHONG = 2,        /* modified Phong specular lobe (Lafortune & Willems 1994) */
    LOBE_BLINN = 3,        /* modified Blinn-Phong specular lobe, half-vector sampled */
    LOBE_MIRROR = 4,       /* perfect mirror: a Dirac lobe (thesis 2.5.1) */
    LOBE_DIELECTRIC = 5,   /* smooth glass: exact Fresnel picks reflection or refraction */
    LOBE_REFRACTION = 6,   /* Blender's Refraction BSDF: refraction only */
    LOBE_MICROFACET = 7,   /* GGX / Beckmann reflection (microfacet.h) */
    LOBE_MICROFACET_GLASS = 8,       /* rough dielectric: reflection and refraction */
    LOBE_MICROFACET_REFRACTION = 9,  /* rough Refraction BSDF */
    LOBE_SHEEN = 10,       /* Cycles' microfibre sheen (Zeltner et al. 2022), a linearly transformed cosine */
    /* Hair (hair.h), evaluated at the strand's bsdf_t.hair: the Principled
     * Hair BSDF (Chiang), the Hair BSDF's Reflection and Transmission. */
    LOBE_HAIR = 11,
    LOBE_HAIR_REFLECTION = 12,
    LOBE_HAIR_TRANSMISSION = 13,
    /* Blender's Translucent BSDF: rho / pi on the far side, cosine sampled
     * there (Cycles' bsdf_translucent, labelled diffuse transmission). */
    LOBE_TRANSLUCENT = 14,
    /* The Sheen BSDF's Ashikhmin distribution (Cycles' bsdf_ashikhmin_velvet,
     * Ashikhmin et al. 2000): exponent is sigma; uniformly sampled. */
    LOBE_VELVET = 15
};
static inline int lobe_is_hair(int type) { return type >= LOBE_HAIR && type <= LOBE_HAIR_TRANSMISSION; }

static inline int lobe_is_delta(int type) {
    return type == LOBE_MIRROR || type == LOBE_DIELECTRIC || type == LOBE_REFRACTION;
}
static inline int lobe_is_microfacet(int type) { return type >= LOBE_MICROFACET && type <= LOBE_MICROFACET_REFRACTION; }
static inline int lobe_transmits(int type) {
    return type == LOBE_DIELECTRIC || type == LOBE_REFRACTION || type == LOBE_MICROFACET_GLASS ||
           type == LOBE_MICROFACET_REFRACTION || type == LOBE_HAIR || type == LOBE_HAIR_TRANSMISSION ||
           type == LOBE_TRANSLUCENT;
}
/* Cycles' CLOSURE_IS_BSDF_DIFFUSE: Lambert and Translucent, ignoring wo's side. */
static inline int lobe_is_diffuse(int type) { return type == LOBE_LAMBERT || type == LOBE_TRANSLUCENT;
}

typedef struct {
    int32_t type;
    int32_t texture;       /* image multiplying the colour, or -1 */
    vec3 color;            /* reflectance / tint, the lobe's mix weight folded in */
    float exponent;        /* Phong and Blinn-Phong n; the sheen's roughness; the velvet's sigma */
    float ior;             /* dielectric index of refraction (inside / outside) */
    float alpha;           /* microfacet roughness, Cycles' roughness^2 (alpha_x) */
    float alpha_y;         /* along the bitangent; alpha for an isotropic lobe */
    float aspect;          /* alpha_y / alpha_x as exported, before clamping (1: isotropic): a program's roughness keeps it */
    float rot_c, rot_s;    /* anisotropic: the tangent rotated by Rotation, in the local frame (cos, sin about z) */
    int32_t mf_flags;      /* MF_* of microfacet.h */
    vec3 f0;               /* MF_FRESNEL_GENERALIZED / _F82: reflectance at normal incidence; the sheen's weight x tint */
    vec3 tint;             /* MF_FRESNEL_F82: its B; MF_COAT: the coat's tint */
    uint32_t above;        /* lobes this one lies under (bit j: lobe j) */
    float layer_weight;    /* a layer's weight over what lies under it (Coat Weight; 1 for the specular) */
    float fss;             /* MF_FRESNEL_GENERALIZED: the Fresnel's cosine-weighted average */
    float e_avg[2];        /* Multiscatter glass with a tint: its albedo average, from inside, from outside */
} lobe_t;

/* A Principled layer (the specular layer, the coat): others may lie under it. */
static inline int lobe_is_layer(const lobe_t *l) {
    return l->type == LOBE_SHEEN ||
           ((l->type == LOBE_MICROFACET || l->type == LOBE_MIRROR) && (l->mf_flags & 8 /* MF_FRESNEL_GENERALIZED */));
}

#define MAT_HAS_DELTA 1        /* a mirror or dielectric lobe */
#define MAT_HAS_TRANSMISSION 2 /* light passes through: caustic target, no shadow-ray shortcut */
#define MAT_HAS_TEXTURE 4
/* Some light passes straight through (Transparent BSDF, Principled Alpha < 1):
 * Cycles' SD_HAS_TRANSPARENT_SHADOW. */
#define MAT_HAS_TRANSPARENT 8
/* A microfacet lobe with alpha_x != alpha_y: shaded in a frame whose x axis
 * is the surface's tangent (the UV map's, else the object's radial one). */
#define MAT_HAS_ANISOTROPIC 16
/* A hair lobe: the integrator gives the BSDF the strand's tangent and h
 * (bsdf_set_hair), and rays into the fibre leave through its far side. */
#define MAT_HAS_HAIR 32

typedef struct {
    lobe_t lobes[MAX_LOBES];
    int32_t lobe_count;
    int32_t flags;
    vec3 emission;         /* emitted radiance, Cycles' colour x strength */
    /* The Transparent BSDF's weight (Cycles' closure_transparent_extinction):
     * a straight pass-through, its mix weight folded in, beside the lobes. */
    vec3 transparent;
    /* A Holdout shader's mix weight beside other shaders: the share of the
     * camera's view that is a hole in the film (Cycles' holdout closure). */
    float holdout;
    /* Lobes with a shading normal of their own (bit i; a program's, at a
     * shading point only): lobe_n[i], world space (Cycles' closure N). */
    uint32_t own_normal;
    vec3 lobe_n[MAX_LOBES];
} material_t;

/* What of a microfacet lobe depends on wo alone (microfacet_view): its
 * Multiscatter compensation (microfacet_energy), Smith's Lambda(wo), a
 * glass's probability of sampling reflection. */
typedef struct {
    vec3 energy;
    float lambda_o, p_r;
    float E;                   /* Multiscatter GGX: the single-scatter albedo at wo */
} mf_view_t;

/* The layered view of a BSDF at one wo: each lobe's scale (the layers
 * above it) and its selection probability (bsdf.c, layered_view). */
typedef struct {
    vec3 scale[MAX_LOBES];
    float select[MAX_LOBES];
    mf_view_t mf[MAX_LOBES];   /* a microfacet lobe's view at wo */
} layered_t;

/* The BSDF at one shading point: a material's lobes with textures resolved,
 * and the probability of sampling each. */
typedef struct {
    lobe_t lobes[MAX_LOBES];
    float select[MAX_LOBES];
    int32_t count;
    int32_t entering;      /* the ray arrives from outside (front face) */
    int32_t has_smooth;    /* any non-delta lobe: worth a shadow ray */
    int32_t has_specular;  /* any lobe but Lambert: shaded about the valid-reflection normal */
    int32_t bump;          /* BSDF_BUMP_*: the shading normal is a normal map's or bump's */
    vec3 bump_ns;          /* then the mesh's own interpolated normal, local frame */
    vec3 transparent;      /* the material's pass-through weight at this point */
    int32_t has_layers;    /* some lobe lies under another: colours and selection depend on wo */
    /* The layered view at view_wo, kept by bsdf_prepare for the eval, pdf
     * and sample calls at that wo; view_set 0: none. */
    int32_t view_set;
    vec3 view_wo;
    layered_t view;
    /* The strand at this point (local frame) and its random number, for
     * the hair lobes; hair_set 0: none given, the hair lobes are black. */
    int32_t hair_set;
    hair_geom_t hair;
    float hair_random;
    /* Lobes shaded about a normal of their own (bit i, Cycles' closure N):
     * own_normal and lobe_n as the material's, world space; own_frame the
     * lobes whose lf[i] (the lobe's frame in the shading frame's
     * coordinates) the integrator has set: their directions are taken into
     * it, and their f given as f cos(theta_lobe) / cos(theta), so the
     * callers' |wi.z| gives each lobe its own cosine. own_bump: those of them
     * whose normal is not the mesh's, with the bump term of lobe_bump_ns[i]
     * (the mesh's normal in lf[i]) in mode own_bump_mode. */
    uint32_t own_normal, own_frame, own_bump;
    int32_t own_bump_mode;
    vec3 lobe_n[MAX_LOBES];
    frame lf[MAX_LOBES];
    vec3 lobe_bump_ns[MAX_LOBES];
} bsdf_t;

/* bsdf_t.bump: directions on opposite sides of the mesh's normal and the
 * bumped one are rejected; with the material's Bump Map Correction the
 * Lambert lobes are also smoothed near the terminator (bsdf_eval_kinds). */
enum { BSDF_BUMP_NONE = 0, BSDF_BUMP_REJECT = 1, BSDF_BUMP_CORRECT = 2 };

typedef struct {
    vec3 wi;               /* sampled direction, local frame */
    vec3 weight;           /* f cos / pdf, or the delta lobe's throughput */
    float pdf;             /* mixture pdf over the non-delta lobes; 0 for a delta sample */
    int32_t delta;
    int32_t lobe;          /* index of the lobe that drew it: the ray's kind for ray visibility */
    int32_t transmitted;   /* below the drawing lobe's normal (wi.z < 0 but for a lobe of its own normal) */
    /* A smooth sample's f at wi (bsdf_eval's) and the part of it that is
     * the diffuse lobes' (bsdf_eval_kinds with glossy 0), from the same pass. */
    vec3 f, f_diffuse;
} bsdf_sample_t;

/* Parses one exported row; returns -1 if it is unusable. */
int material_from_row(material_t *m, const float *row);
/* Lobe selection by the luminance of each lobe's colour. */
void bsdf_init(bsdf_t *b, const material_t *m, const vec3 *colors, int entering);
/* Computes the layered view at wo once, for the eval, pdf and sample calls
 * at that wo that follow; call it after the lobes' last change (calls at
 * another wo, or before it, compute their own). */
void bsdf_prepare(bsdf_t *b, vec3 wo);
/* The strand's geometry (local frame) and random number for the hair lobes. */
void bsdf_set_hair(bsdf_t *b, const hair_geom_t *g, float random);
/* A hair lobe's BSDF on a strand of this random number. */
void lobe_hair(const lobe_t *l, float random, hair_t *p);
vec3 bsdf_eval(const bsdf_t *b, vec3 wo, vec3 wi);
/* f of the diffuse (Lambert) or the glossy (Phong, Blinn-Phong) lobes
 * alone, or of both: what a light that some kinds of ray do not see
 * receives (Cycles' SHADER_EXCLUDE_DIFFUSE / _GLOSSY in its BSDF eval). */
vec3 bsdf_eval_kinds(const bsdf_t *b, vec3 wo, vec3 wi, int diffuse, int glossy);
/* bsdf_eval_kinds and, if pdf is not NULL, bsdf_pdf at the same wi, in one pass. */
vec3 bsdf_eval_kinds_pdf(const bsdf_t *b, vec3 wo, vec3 wi, int diffuse, int glossy, float *pdf);
/* bsdf_eval, and its diffuse lobes' part (bsdf_eval_kinds(.., 1, 0)) in *f_diffuse. */
vec3 bsdf_eval_split(const bsdf_t *b, vec3 wo, vec3 wi, vec3 *f_diffuse);
float bsdf_pdf(const bsdf_t *b, vec3 wo, vec3 wi);
/* The sum of the lobes' sample weights at wo as Cycles weighs closures
 * against each other (sample_weight: the average colour, under its layers,
 * times the albedo where the colour is not it): what a transparent weight
 * is chosen against. */
float bsdf_sample_weight(const bsdf_t *b, vec3 wo);
int bsdf_sample(const bsdf_t *b, vec3 wo, float u1, float u2, bsdf_sample_t *s);

/* The shading normal as the specular lobes use it (Cycles'
 * ensure_valid_specular_reflection): n itself unless wo's mirror direction
 * about n would leave below the geometric surface (ng, on wo's side), else
 * n tilted toward ng until it does not. Unit vectors; the result is unit. */
vec3 bsdf_valid_reflection_normal(vec3 ng, vec3 wo, vec3 n);

/* The sheen lobe's reflectance R at cos theta_o = mu (its albedo without colour). */
float bsdf_sheen_albedo(const lobe_t *l, float mu);

/* The modified Phong (LOBE_PHONG) or Blinn-Phong (LOBE_BLINN) exponent of a
 * Blender roughness r in [0, 1]: the one whose lobe at normal incidence has
 * the half width of Cycles' GGX lobe of alpha = r^2 (docs/architecture.md);
 * infinite at r = 0, 0 where GGX is wider than any. In double: the export's
 * materials.roughness_to_exponent computes the same. */
double bsdf_glossy_exponent(int type, double roughness);

/* Unpolarised Fresnel reflectance of a smooth dielectric, exact (not
 * Schlick): cos_i >= 0 on the incident side, eta = n_t / n_i. 1 under TIR.
 * Inline: the microfacet lobes call it per direction. */
/* cos^2(theta_t) eta^2 = eta^2 - 1 + cos^2(theta_i) (Snell), written so
 * that it keeps its digits at grazing incidence: 1 - cos^2 would round away
 * and make index-matched glass reflect or even totally reflect near 90 deg. */
static inline float cos2_t_eta2(float cos_i, float eta) {
    return (eta * eta - 1.0f) + cos_i * cos_i;
}

static inline float fresnel_dielectric(float cos_i, float eta) {
    cos_i = kfmin(kfmax(cos_i, 0.0f), 1.0f);  /* fminf(fmaxf()) without libm calls: the same value */
    float c2 = cos2_t_eta2(cos_i, eta);
    if (c2 <= 0.0f) return 1.0f;
    float cos_t = sqrtf(c2) / eta;
    float r_par = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5f * (r_par * r_par + r_perp * r_perp);
}


#endif
