/* The world: a constant colour, an equirectangular image, the thesis's
 * six-face cubemap, or the World's node tree as a shader program (svm.h)
 * of the direction and the ray's kind, importance-sampled by its
 * brightness (pbrt-v4, ImageInfiniteLight; for a program, Cycles' background
 * map of the evaluated world) so a small bright sun does not firefly. A Sky
 * Texture's sun disc, smaller than a map cell, is sampled as a cone of its
 * own beside the map (Cycles' background sun guiding). */
#ifndef KAJIYA_ENVIRONMENT_H
#define KAJIYA_ENVIRONMENT_H

#include "svm.h"
#include "texture.h"

enum { ENV_CONSTANT = 0, ENV_EQUIRECT = 1, ENV_CUBEMAP = 2, ENV_PROGRAM = 3 };

typedef struct {
    int32_t kind;
    vec3 color;            /* ENV_CONSTANT radiance */
    image_t image;         /* ENV_EQUIRECT */
    image_t faces[6];      /* ENV_CUBEMAP, in direction_to_cube_face's order */
    distribution2d_t dist; /* over equirect (u, v): brightness x sin(theta) */
    float radiance;        /* integral of its luminance over the sphere (W/m^2): what a shadow
                              ray's choice between it and the lights weighs */
    int32_t *program;      /* ENV_PROGRAM: one program (svm.h's layout), its radiance in lobe 0's colour */
    image_t *textures;     /* the images it reads */
    int32_t texture_count;
    vec3 sun_dir;          /* a guided sun disc: its centre, */
    float sun_one_minus_cos; /* 1 - the cosine of its half angle, */
    float sun_select;      /* and the share of samples its cone takes (0: none) */
} environment_t;

/* The world program's input: a ray of VIS_* kind `kind` (0 for a light
 * sample, SVM_RAY_BAKE for the map) after `depth` bounces. */
typedef struct {
    int32_t kind, depth, singular;
} env_ray_t;

/* Takes ownership of pixels (3 floats a texel; cubemaps: six square faces
 * of width x width in a row). Returns -1 on OOM. */
int environment_build(environment_t *env, int kind, vec3 color, float *pixels, int width, int height);
/* A program world: takes ownership of program (validated by the caller) and
 * of textures (count images, each owning its pixels); its map is nu x nu/2
 * evaluations at the cells' centres. sun_half_angle > 0 samples a cone
 * about sun_dir too. -1 on OOM. */
int environment_build_program(environment_t *env, int32_t *program, image_t *textures, int32_t count, int nu,
                              vec3 sun_dir, float sun_half_angle);
void environment_free(environment_t *env);
/* Radiance toward dir as a light sample sees it (no ray kind). */
vec3 environment_eval(const environment_t *env, vec3 dir);
/* Radiance toward dir as a ray that missed everything sees it. */
vec3 environment_eval_ray(const environment_t *env, vec3 dir, env_ray_t ray);
/* Solid-angle pdf of environment_sample; 0 for a constant world, which is
 * left to BSDF sampling. */
float environment_pdf(const environment_t *env, vec3 dir);
int environment_sample(const environment_t *env, float u1, float u2, vec3 *dir, float *pdf);

#endif
