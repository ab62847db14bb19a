/* The world: a constant colour, an equirectangular image or the thesis's
 * six-face cubemap, importance-sampled by its brightness (pbrt-v4,
 * ImageInfiniteLight) so a small bright sun does not firefly. */
#ifndef KAJIYA_ENVIRONMENT_H
#define KAJIYA_ENVIRONMENT_H

#include "texture.h"

enum { ENV_CONSTANT = 0, ENV_EQUIRECT = 1, ENV_CUBEMAP = 2 };

typedef struct {
    int32_t kind;
    vec3 color;            /* ENV_CONSTANT radiance */
    image_t image;         /* ENV_EQUIRECT */
    image_t faces[6];      /* ENV_CUBEMAP, in direction_to_cube_face's order */
    distribution2d_t dist; /* over equirect (u, v): brightness x sin(theta) */
    float radiance;        /* integral of its luminance over the sphere (W/m^2): what a shadow
                              ray's choice between it and the lights weighs */
} environment_t;

/* Takes ownership of pixels (3 floats a texel; cubemaps: six square faces
 * of width x width in a row). Returns -1 on OOM. */
int environment_build(environment_t *env, int kind, vec3 color, float *pixels, int width, int height);
void environment_free(environment_t *env);
vec3 environment_eval(const environment_t *env, vec3 dir);
/* Solid-angle pdf of environment_sample; 0 for a constant world, which is
 * left to BSDF sampling. */
float environment_pdf(const environment_t *env, vec3 dir);
int environment_sample(const environment_t *env, float u1, float u2, vec3 *dir, float *pdf);

#endif
