/* Images and the environment: bilinear lookups, the equirectangular and
 * cubemap projections, and a 2D piecewise-constant distribution for
 * importance-sampling an environment by its brightness. */
#ifndef KAJIYA_TEXTURE_H
#define KAJIYA_TEXTURE_H

#include <stdint.h>
#include "kmath.h"

/* How lookups outside [0, 1] wrap: Blender's Image Texture extensions, and
 * the equirect map's (u around the horizon, v clamped at the poles). */
enum { WRAP_REPEAT = 0, WRAP_EXTEND = 1, WRAP_EQUIRECT = 2, WRAP_CLIP = 3, WRAP_MIRROR = 4 };
/* Image Texture interpolations (Cycles' CPU kernel: Smart is Cubic). */
enum { INTERP_LINEAR = 0, INTERP_CLOSEST = 1, INTERP_CUBIC = 2 };

/* RGB, 3 floats a texel, rows bottom first as Blender stores them: scene
 * linear, or, with srgb set, an 8-bit sRGB image's encoded values, filtered
 * first and decoded after, as Cycles' NODE_IMAGE_COMPRESS_AS_SRGB (the
 * same texels filtered after decoding come out brighter at every edge). */
typedef struct {
    int32_t width, height;
    float *rgb;
    int32_t wrap;          /* WRAP_* */
    int32_t interp;        /* INTERP_* */
    int32_t srgb;
    int32_t tile;          /* a UDIM tile's number (1001 + u + 10 v), else 0 */
    int32_t tiles;         /* on a UDIM image's first tile: the tiles from it on that make the image
                              (this one included, each with its own size, extension and decoding), else 0 */
} image_t;

/* Bilinear between texel centres (i + 0.5) / width, as Cycles' Linear,
 * never decoding: the environment's lookups. */
vec3 image_bilinear(const image_t *img, float u, float v);
/* An Image Texture's lookup: the image's interpolation and extension as
 * Cycles' kernel_tex_image_interp, then its decoding. */
vec3 image_lookup(const image_t *img, float u, float v);
/* Texture i of a table of count, looked up as image_lookup; if it is a UDIM
 * image's first tile, in the tile the UV falls in, at the UV less the
 * tile's corner (Cycles' kernel_image_udim_map). Cycles' missing-image
 * magenta for an index out of range and a UV in no tile of the image. */
vec3 texture_lookup(const image_t *textures, int32_t count, int32_t i, float u, float v);

/* Blender's equirectangular projection, Z up (Cycles'
 * direction_to_equirectangular): u = 0.5 - atan2(y, x) / (2 pi),
 * v = 1 - acos(z) / pi. */
void direction_to_equirect(vec3 d, float *u, float *v);
vec3 equirect_to_direction(float u, float v);

/* Cubemap faces in the order +X, -X, +Y, -Y, +Z (up), -Z (down); the
 * (u, v) convention of each face is documented in texture.c. */
int direction_to_cube_face(vec3 d, float *u, float *v);

/* Piecewise-constant 2D distribution over [0,1]^2 (pbrt-v4, A.5.6). */
typedef struct {
    int32_t nu, nv;
    float *func;           /* nv rows of nu values */
    float *cdf_cond;       /* nv rows of nu + 1 */
    float *func_marg;      /* nv: each row's integral */
    float *cdf_marg;       /* nv + 1 */
    float integral;
} distribution2d_t;

int distribution2d_build(distribution2d_t *d, const float *func, int nu, int nv);  /* -1 on OOM */
void distribution2d_free(distribution2d_t *d);
/* Returns the pdf over [0,1]^2 of the sampled (u, v). */
float distribution2d_sample(const distribution2d_t *d, float u1, float u2, float *u, float *v);
float distribution2d_pdf(const distribution2d_t *d, float u, float v);

#endif
