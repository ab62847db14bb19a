/* Pinhole camera as Cycles builds it from a Blender camera: a view plane at
 * distance 1 spanning [left, right] x [bottom, top] in camera space, looking
 * down -Z (intern/cycles/blender/camera.cpp). */
#ifndef KAJIYA_CAMERA_H
#define KAJIYA_CAMERA_H

#include "intersect.h"

#define CAMERA_FLOATS 18   /* 3x4 camera-to-world, l r b t, clip start, clip end */

typedef struct {
    float m[12];           /* row-major 3x4 camera-to-world, unit axes */
    float left, right, bottom, top;
    float clip_start, clip_end;
    int width, height;
} camera_t;

/* Returns 0 and fills cam if the parameters are finite and usable. */
int camera_init(camera_t *cam, const float *params, int width, int height);
/* Ray through film position (fx, fy) in pixels, y up from the bottom row;
 * *tmax receives the distance to the far clip along the ray. */
ray_t camera_ray(const camera_t *cam, float fx, float fy, float *tmax);

#endif
