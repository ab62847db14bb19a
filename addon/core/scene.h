/* The core's scene: everything a render reads, immutable once built, so any
 * number of threads share it without locks. */
#ifndef KAJIYA_SCENE_H
#define KAJIYA_SCENE_H

#include <stdatomic.h>
#include <stdint.h>

#include "bsdf.h"
#include "bvh.h"
#include "camera.h"
#include "lights.h"

typedef struct {
    int32_t shadow_rays;   /* the thesis's n, shadow rays per hit */
    int32_t max_bounces;   /* as Cycles counts them: 0 = direct light only */
    uint32_t seed;
    int32_t use_mis;       /* 0: the thesis's plain estimator, emitters by shadow rays only */
    int32_t branch_rays;   /* the thesis's m: reflection rays at the first hit (Algorithm 3) */
} settings_t;

typedef struct {
    bvh_t bvh;
    /* Per triangle, in BVH leaf order. */
    int32_t *tri_material;
    float *normals;        /* 9 floats a triangle (corner normals) or NULL if all flat */
    int32_t *tri_light;    /* light index of an emissive triangle, else -1; NULL if none emits */
    material_t *materials;
    int32_t material_count;
    light_set_t lights;
    camera_t camera;
    vec3 world;            /* background radiance: colour x strength */
    settings_t settings;
    /* What validation dropped, reported back to the exporter. */
    int64_t dropped_nonfinite, dropped_degenerate, dropped_lights;
    atomic_int cancel;     /* set from any thread; tiles poll it */
} scene_t;

#endif
