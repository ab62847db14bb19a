/* The camera as Cycles builds it from a Blender camera: a view plane
 * spanning [left, right] x [bottom, top] in camera space (at distance 1 for
 * perspective, at the origin for orthographic), looking down -Z
 * (intern/cycles/blender/camera.cpp), with a thin lens for depth of field. */
#ifndef KAJIYA_CAMERA_H
#define KAJIYA_CAMERA_H

#include "intersect.h"
#include "motion.h"

/* 3x4 camera-to-world, l r b t, clip start, clip end; then (optional) type,
 * aperture radius, focal distance, blades, blade rotation, aperture ratio;
 * then (optional) the panorama: its type, fisheye fov, fisheye lens, sensor
 * width and height (mm, fitted to the render as Cycles' blender_camera_sync),
 * the equirectangular range (Cycles' KernelCamera::equirectangular_range),
 * the lens polynomial k0..k4. A panorama's view plane is its [0,1]^2 image
 * (shifted); camera_ray turns Cycles' panorama frame (+x forward, or -y
 * for the mirror ball) into Blender's camera axes (blender_camera_matrix). */
#define CAMERA_FLOATS_PINHOLE 18
#define CAMERA_FLOATS_LENS 24
#define CAMERA_FLOATS 38

enum { CAMERA_PERSPECTIVE = 0, CAMERA_ORTHOGRAPHIC = 1, CAMERA_PANORAMA = 2 };
/* Named as Cycles' PanoramaType (kernel/types.h). */
enum {
    PANORAMA_EQUIRECTANGULAR = 0,
    PANORAMA_FISHEYE_EQUIDISTANT = 1,
    PANORAMA_FISHEYE_EQUISOLID = 2,
    PANORAMA_MIRRORBALL = 3,
    PANORAMA_FISHEYE_LENS_POLYNOMIAL = 4,
    PANORAMA_EQUIANGULAR_CUBEMAP_FACE = 5,
    PANORAMA_TYPES = 6
};

static inline int camera_row_size_ok(long n) {
    return n == CAMERA_FLOATS || n == CAMERA_FLOATS_LENS || n == CAMERA_FLOATS_PINHOLE;
}

typedef struct {
    float m[12];           /* row-major 3x4 camera-to-world, unit axes */
    float left, right, bottom, top;
    float clip_start, clip_end;
    int32_t type;
    float aperture;        /* lens radius; 0 = pinhole */
    float focal_distance;
    int32_t blades;        /* polygonal aperture if >= 3 */
    float rotation, ratio;
    int32_t panorama;      /* PANORAMA_* for CAMERA_PANORAMA */
    float fisheye_fov, fisheye_lens, sensor_w, sensor_h;
    float equirect[4];     /* phi = [0] u + [1], theta = [2] v + [3] */
    float poly[5];         /* theta = -(k0 + k1 r + k2 r^2 + k3 r^3 + k4 r^4) */
    int width, height;
    /* Camera motion: m at motion_steps >= 2 times over the shutter (the
     * scene owns them), or NULL: the camera stands still. */
    motion_xfm_t *motion;
    int32_t motion_steps;
    /* 1: paths sample the shutter (motion blur); 0: they see the frame, the
     * motion only gives the Vector pass (Cycles' MOTION_PASS). */
    int32_t motion_blur;
    /* The shutter curve's inverse CDF at shutter_size >= 2 even steps (Cycles'
     * shutter_table), the scene's; NULL: a box shutter, time uniform. */
    float *shutter;
    int32_t shutter_size;
} camera_t;

/* Returns 0 and fills cam if the parameters are finite and usable; n is
 * one camera_row_size_ok accepts. */
int camera_init(camera_t *cam, const float *params, int n, int width, int height);
/* Ray through film position (fx, fy) in pixels, y up from the bottom row,
 * through lens position (lu, lv) in [0,1)^2; *tmax receives the distance to
 * the far clip along the ray, 0 where the film position sees nothing (outside
 * a fisheye's circle, as Cycles' camera_sample_panorama). */
ray_t camera_ray(const camera_t *cam, float fx, float fy, float lu, float lv, float *tmax);
/* A path's time from a uniform u: the shutter table's, by linear
 * interpolation (Cycles' lookup_table_read), or u itself. */
static inline float camera_shutter_time(const camera_t *cam, float u) {
    if (!cam->shutter) return u;
    float x = u * (float)(cam->shutter_size - 1);
    int32_t i = (int32_t)x;
    if (i > cam->shutter_size - 2) i = cam->shutter_size - 2;
    float f = x - (float)i;
    return cam->shutter[i] + f * (cam->shutter[i + 1] - cam->shutter[i]);
}
/* A moving camera's m at time in [0, 1); its axes renormalised. */
void camera_motion_apply(const camera_t *cam, float time, float *m);
/* World point p in film coordinates (pixels, y up from the bottom row, as
 * camera_ray's fx, fy) through the camera with camera-to-world m; 0 if p
 * is behind a perspective camera or the camera is a panorama. */
int camera_world_to_raster(const camera_t *cam, const float *m, vec3 p, float *fx, float *fy);

#endif
