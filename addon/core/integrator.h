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
typedef struct {
    float *depth;
    float *normal;            /* world-space shading normal of the camera ray's hit */
    float *albedo;            /* albedo of the first diffuse-like hit, through specular ones */
    float *denoising_normal;  /* its normal, in camera space (x right, y up, z forward) */
} aov_t;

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
