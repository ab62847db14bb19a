/* The core's scene: everything a render reads, immutable once built, so any
 * number of threads share it without locks. */
#ifndef KAJIYA_SCENE_H
#define KAJIYA_SCENE_H

#include <stdatomic.h>
#include <stdint.h>

#include "bsdf.h"
#include "bvh.h"
#include "camera.h"
#include "environment.h"
#include "instance.h"
#include "lights.h"
#include "svm.h"
#include "volume.h"

typedef struct {
    int32_t shadow_rays;   /* the thesis's n, shadow rays per hit; 0 = BSDF sampling only */
    /* Shadow rays at the first hit of a camera path: its direct light is
     * averaged over no reflection rays, and under a large area light holds
     * much of the noise (docs/benchmarks.md, noise-budget). */
    int32_t first_shadow_rays;
    int32_t max_bounces;   /* as Cycles counts them: 0 = direct light only */
    uint32_t seed;
    int32_t use_mis;       /* 0: the thesis's plain estimator, emitters by shadow rays only */
    int32_t branch_rays;   /* the thesis's m: reflection rays at the first hit (Algorithm 3) */
    float caustic_fraction;/* share of BSDF samples aimed at refractive objects, 0 = off */
    float clamp;           /* a sample's largest component is scaled down to this; 0 = off
                              (biased: it trades fireflies for lost energy) */
    int32_t film_transparent; /* camera rays that meet the world give alpha 0 and no colour */
    uint32_t world_hidden; /* VIS_* kinds of ray that do not see the world (World > Ray Visibility) */
    /* Transparent surfaces a path may pass (Cycles' transparent_max_bounce,
     * Light Paths > Max Bounces > Transparent); shadow rays count them too. */
    int32_t transparent_max_bounces;
    /* Volume scatterings a path may take (Cycles' max_volume_bounce, Light
     * Paths > Max Bounces > Volume): 0 = single scattering. */
    int32_t volume_max_bounces;
} settings_t;

/* The most light groups a view layer may have written; a light in none. */
#define MAX_LIGHTGROUPS 32
#define LIGHTGROUP_NONE 255

/* A triangle's ray visibility (Cycles' Object > Visibility > Ray Visibility:
 * camera, diffuse, glossy, transmission, shadow) and holdout, one byte each. */
enum {
    VIS_CAMERA = 1, VIS_DIFFUSE = 2, VIS_GLOSSY = 4, VIS_TRANSMISSION = 8, VIS_SHADOW = 16, VIS_ALL = 31,
    TRI_HOLDOUT = 32,      /* seen by the camera: a hole in the film (alpha 0), as Cycles' holdout */
    TRI_CATCHER = 64       /* Object > Visibility > Shadow Catcher (Cycles' SD_OBJECT_SHADOW_CATCHER) */
};

/* An object's row: Object Index (its pass_index), Cryptomatte Object and
 * Asset ids (Cycles' object_pass_id, object_cryptomatte_id, _asset_id), and
 * 1 if its mesh has a UV map (the UV pass reads (u, v, 1) there, else 0). */
enum { OBJECT_ID_PASS, OBJECT_ID_CRYPTO, OBJECT_ID_ASSET, OBJECT_ID_HAS_UV, OBJECT_ID_FLOATS };
/* A material's: Material Index (its pass_index), Cryptomatte Material id. */
enum { MATERIAL_ID_PASS, MATERIAL_ID_CRYPTO, MATERIAL_ID_FLOATS };

/* A sphere bounding a refractive object: diffuse surfaces may aim rays at
 * it so caustics under glass converge (the thesis, 5; Shirley's books). */
typedef struct { vec3 centre; float radius; } caustic_target_t;

typedef struct {
    bvh_t bvh;
    /* Per triangle, in BVH leaf order. */
    int32_t *tri_material;
    float *normals;        /* 9 floats a triangle (corner normals) or NULL if all flat */
    float *uvs;            /* 6 floats a triangle, or NULL if no material samples a texture */
    float *tangents;       /* 12 floats a triangle, per corner the UV map's tangent and bitangent
                              sign (x, y, z, sign), or NULL if no material's program reads them */
    int32_t *tri_light;    /* light index of an emissive triangle, else -1; NULL if none emits */
    uint8_t *tri_flags;    /* VIS_* and TRI_HOLDOUT bits; NULL if every triangle is seen by every
                              ray and none is a holdout */
    int32_t vis_filtered;  /* some triangle is hidden from some rays: traversal must filter */
    /* Light linking: each triangle's receiver and blocker set (2 bytes; its
     * object's, Cycles' receiver_light_set and blocker_shadow_set), NULL in
     * a scene without links; instanced meshes are in set 0 (the export
     * flattens linked objects). */
    uint8_t *tri_link;
    instance_set_t instances; /* meshes shared by several instances; all zero if none */
    /* Object identities for the Object Index and Cryptomatte passes, given
     * only when a pass reads them (ids.h): each world triangle's object (leaf
     * order) and each instance's (by its source index), rows of object_ids;
     * material_ids has a row per material. NULL otherwise: such passes read 0. */
    int32_t *tri_object;
    int32_t *instance_object;
    int32_t instance_object_count;
    float *object_ids;     /* OBJECT_ID_FLOATS an object */
    int32_t object_count;
    float *material_ids;   /* MATERIAL_ID_FLOATS a material */
    float *material_aovs;  /* aov_floats a material: its shader AOV values; NULL without AOVs */
    int32_t aov_floats;
    svm_set_t aov_svm;     /* AOV programs of the materials whose AOV Outputs vary (svm_run_aov) */
    material_t *materials;
    int32_t material_count;
    image_t *textures;
    int32_t texture_count;
    svm_set_t svm;         /* shader programs of the materials whose graphs vary (svm.h) */
    int32_t any_transparent; /* some material has MAT_HAS_TRANSPARENT: shadow rays look past hits */
    int32_t any_holdout;   /* some material mixes in a Holdout: the film's alpha is tracked */
    int32_t any_catcher;   /* some triangle is a shadow catcher (TRI_CATCHER) */
    /* View layer Light Groups (Cycles' lightgroup): each light's group
     * (LIGHTGROUP_NONE for none), NULL without groups; the world's. */
    uint8_t *light_group;
    int32_t lightgroup_count, world_group;
    /* Set only in render_tile's copy of the scene that holds the shadow
     * catchers alone: every other surface is invisible to all its rays. */
    int32_t catcher_view;
    light_set_t lights;
    /* Participating media (volume.h); count 0 in a scene without any, whose
     * paths then run none of their code. camera_media: the volumes the
     * camera is inside (Cycles' volume_stack_init, along the view axis). */
    volume_set_t volumes;
    vstack_t camera_media;
    environment_t env;
    float env_select;      /* probability a shadow ray samples the environment */
    /* Cycles light portals (area lights with is_portal): windows the world
     * is sampled through, rectangles or ellipses facing into the room;
     * they emit nothing and are never hit. */
    light_t *portals;
    int32_t portal_count;
    caustic_target_t *caustic_targets;
    int32_t caustic_count;
    camera_t camera;       /* relative to origin */
    /* The world position every array of the scene is relative to (the
     * export puts it at the camera): float's precision is then finest near
     * the camera, wherever the scene is in the world. */
    double origin[3];
    settings_t settings;
    /* What validation dropped, reported back to the exporter. */
    int64_t dropped_nonfinite, dropped_degenerate, dropped_lights;
    int64_t dropped_tangents; /* triangles whose non-finite tangents were zeroed (no normal map there) */
    /* Per world triangle its object's transform, and per object its linear
     * transform (9 floats, rows, object to world), or NULL: only where some
     * program reads object space (SVM_FLAG_OBJECT). Instances carry their own. */
    int32_t *tri_transform;
    float *object_transforms;
    int32_t object_transform_count;
    /* Per flattened object (object_transforms' index), then per instance (its
     * source index), SVM_OBJECT_COORDS floats (svm.h), or NULL: only where
     * some program reads Generated or Object coordinates. */
    float *object_coords;
    int32_t object_coord_count;
    /* Per world triangle, per corner, the RGBA of the colour attribute its
     * material's program reads (Color Attribute, Attribute nodes), 12 floats
     * in leaf order, or NULL: only where some program reads one (SVM_FLAG_COLOR). */
    float *colors;
    /* Per world triangle, 12 floats in leaf order: the affine map from object space to the Generated
     * coordinates of a mesh deformed by modifiers or shape keys (its undeformed ones), the first NaN
     * where the object's texture space applies; NULL if no triangle has one. */
    float *generated;
    atomic_int cancel;     /* set from any thread; tiles poll it */
} scene_t;

/* Closest hit over the world mesh and the instances. */
static inline int scene_intersect(const scene_t *sc, const ray_t *ray, float tmax, hit_t *hit) {
    int found = bvh_intersect(&sc->bvh, ray, tmax, hit);
    hit->inst = -1;
    if (sc->instances.count > 0) found |= instance_intersect(&sc->instances, ray, hit);
    return found;
}

static inline int scene_occluded(const scene_t *sc, const ray_t *ray, float tmax) {
    return bvh_occluded(&sc->bvh, ray, tmax) ||
           (sc->instances.count > 0 && instance_occluded(&sc->instances, ray, tmax));
}

/* The material index of a hit triangle. */
static inline int32_t scene_hit_material(const scene_t *sc, const hit_t *hit) {
    if (hit->inst < 0) return sc->tri_material[hit->prim];
    return sc->instances.meshes[sc->instances.instances[hit->inst].mesh].tri_material[hit->prim];
}

/* The object row of a hit, -1 where the scene has no identities. */
static inline int32_t scene_hit_object(const scene_t *sc, const hit_t *hit) {
    if (hit->inst < 0) return sc->tri_object ? sc->tri_object[hit->prim] : -1;
    if (!sc->instance_object) return -1;
    int32_t src = sc->instances.instances[hit->inst].source;
    return src < sc->instance_object_count ? sc->instance_object[src] : -1;
}

#endif
