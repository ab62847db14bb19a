/* The camera as Cycles builds it from a Blender camera: a view plane
 * spanning [left, right] x [bottom, top] in camera space (at distance 1 for
 * perspective, at the origin for orthographic), looking down -Z
 * (intern/cycles/blender/camera.cpp), with a thin lens for depth of field. */
#ifndef KAJIYA_CAMERA_H
#define KAJIYA_CAMERA_H

#include "intersect.h"

/* 3x4 camera-to-world, l r b t, clip start, clip end; then (optional) type,
 * aperture radius, focal distance, blades, blade rotation, aperture ratio. */
#define CAMERA_FLOATS_PINHOLE 18
#define CAMERA_FLOATS 24

enum { CAMERA_PERSPECTIVE = 0, CAMERA_ORTHOGRAPHIC = 1 };

typedef struct {
    float m[12];           /* row-major 3x4 camera-to-world, unit axes */
    float left, right, bottom, top;
    float clip_start, clip_end;
    int32_t type;
    float aperture;        /* lens radius; 0 = pinhole */
    float focal_distance;
    int32_t blades;        /* polygonal aperture if >= 3 */
    float rotation, ratio;
    int width, height;
} camera_t;

/* Returns 0 and fills cam if the parameters are finite and usable; n is
 * CAMERA_FLOATS or CAMERA_FLOATS_PINHOLE. */
int camera_init(camera_t *cam, const float *params, int n, int width, int height);
/* Ray through film position (fx, fy) in pixels, y up from the bottom row,
 * through lens position (lu, lv) in [0,1)^2; *tmax receives the distance to
 * the far clip along the ray. */
ray_t camera_ray(const camera_t *cam, float fx, float fy, float lu, float lv, float *tmax);

#endif
