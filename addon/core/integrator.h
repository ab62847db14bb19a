/* The thesis's path tracer (chapter 4, algorithms 2 and 3). */
#ifndef KAJIYA_INTEGRATOR_H
#define KAJIYA_INTEGRATOR_H

#include "scene.h"

typedef struct {
    int64_t rays;          /* camera, bounce and shadow rays traced */
    int64_t nonfinite;     /* samples discarded as NaN or Inf */
    int completed;         /* 0 if cancelled before the last sample */
} tile_stats_t;

/* The first hit's data passes (Blender's Depth and Normal, Cycles' Denoising
 * Albedo and Normal), w * h (depth) or w * h * 3 floats, bottom row first;
 * each NULL unless its pass is enabled, so a render without passes stores
 * and computes none. As Cycles writes them (kernel/film/data_passes.h,
 * denoising_passes.h): depth is the camera z-depth of the pixel's first
 * sample only (sample_start of this call), 0 where it met no surface; the
 * others are means over the samples. */
/* Cycles' light passes (kernel/film/light_passes.h), in its order. Each
 * holds the mean of the contributions written to it: the path's light split
 * by the closure kind of its first bounce (diffuse, glossy, transmission:
 * reflected by a glossy or glass lobe is glossy, refracted is transmission),
 * direct where the light was reached from the first hit (its shadow rays,
 * or its BSDF ray meeting an emitter or the world), indirect beyond; lamps,
 * emitters and world seen by the camera are Emission and Environment. The
 * colour passes are the first hit's lobe weights by kind; the film divides
 * Direct and Indirect by them (Cycles' kernel/film/read.h), so Combined is
 * the sum of (Direct + Indirect) Color over the kinds, plus Emission and
 * Environment. */
enum {
    PASS_EMISSION, PASS_ENVIRONMENT,
    PASS_DIFFUSE_DIRECT, PASS_DIFFUSE_INDIRECT, PASS_DIFFUSE_COLOR,
    PASS_GLOSSY_DIRECT, PASS_GLOSSY_INDIRECT, PASS_GLOSSY_COLOR,
    PASS_TRANSMISSION_DIRECT, PASS_TRANSMISSION_INDIRECT, PASS_TRANSMISSION_COLOR,
    LIGHT_PASSES
};

/* The most floats the shader AOVs of a render may have together. */
#define AOV_MAX_FLOATS 64

typedef struct {
    float *depth;
    float *normal;            /* world-space shading normal of the camera ray's hit */
    float *albedo;            /* albedo of the first diffuse-like hit, through specular ones */
    float *denoising_normal;  /* its normal, in camera space (x right, y up, z forward) */
    float *light[LIGHT_PASSES];  /* w * h * 3 each, means of the contributions */
    /* Cycles' data passes (kernel/film/data_passes.h): mist, w * h, the mean
     * of (1 - mist) over the samples that met a surface (the film takes 1 -
     * it); ao, w * h, the mean unoccluded fraction of a cosine-distributed
     * ray of length ao_distance from the first hit (kernel/integrator/
     * shade_surface.h, integrate_surface_ao); position, w * h * 3, the first
     * sample's world-space hit (0 on a miss), as depth. */
    float *mist, *ao, *position;
    /* Vector, w * h * 5: the mean over the samples of the first hit's
     * motion in pixels (Cycles' primitive_motion_vector: shutter start -
     * centre, centre - shutter end, x and y), then the fraction of samples
     * that hit; the film divides (Cycles' pass_motion_weight). */
    float *vector;
    float mist_start, mist_inv_depth, mist_falloff;  /* Cycles' film mist_* (falloff 1, 2 or 0.5) */
    float ao_distance;
    /* Object and Material Index, w * h: the first sample's hit object's or
     * material's pass_index, 0 on a miss (as depth). */
    float *object_index, *material_index;
    /* UV, w * h * 3: the mean of (u, v, 1) of the first hit's render-active
     * UV map, 0 where its mesh has none or on a miss (Cycles' primitive_uv). */
    float *uv;
    /* Shader AOVs, w * h * scene->aov_floats: the mean over the samples of
     * the first hit's material's row of material_aovs (0 on a miss). */
    float *aovs;
    /* Cryptomatte Object, Material, Asset (Cycles' kernel/film/
     * cryptomatte_passes.h): w * h * crypto_slots (id, weight) pairs each,
     * accumulated in place over calls: every sample adds weight 1 to its
     * first hit's id, in the id's slot or the first empty one (id 0), the
     * last slot taking what finds no room. The film sorts and divides. */
    float *crypto[3];
    int crypto_slots;
    /* The shadow catcher's sums (Cycles' kernel/film/light_passes.h,
     * film_write_shadow_catcher*), w * h * CATCHER_FLOATS, means over the
     * samples; NULL: catchers render as ordinary objects. */
    float *catcher;
    /* Light Groups (Cycles' pass_lightgroup), w * h * 3 * the scene's
     * lightgroup_count: the mean of the light that came from each group's
     * lights, emitters and world (the sample's clamp applied). */
    float *lightgroups;
} aov_t;

/* A pixel's catcher floats: the light of the paths split at a catcher and
 * traced on in the scene of the catchers alone (RGB); the matte, what the
 * camera path gathered before meeting a catcher, or all of it if it met
 * none (RGB); the matte's transparency; the share of samples that split; the
 * world behind the catcher along the camera ray (RGB, for an opaque film). */
enum { CATCHER_LIGHT = 0, CATCHER_MATTE = 3, CATCHER_TRANSPARENT = 6, CATCHER_SPLIT = 7, CATCHER_WORLD = 8,
       CATCHER_FLOATS = 11 };

/* Renders pixels [x0, x0+w) x [y0, y0+h) (y up from the bottom row) with
 * samples [sample_start, sample_start + sample_count), writing their mean as
 * RGBA rows, bottom first, into out (w * h * 4 floats); m2, if given,
 * receives each pixel's mean squared sample luminance (for the running
 * variance that adaptive sampling and error estimates use). Alpha is the
 * mean coverage: 0 where the camera saw the world through a transparent
 * film, or a holdout. aov, if given, receives the enabled data passes. Pixels whose
 * active byte is 0 are skipped and left untouched (adaptive sampling). */
tile_stats_t render_tile(const scene_t *scene, int x0, int y0, int w, int h,
                         int sample_start, int sample_count, float *out, float *m2,
                         const uint8_t *active, const aov_t *aov);

#endif
