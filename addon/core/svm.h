/* Shader programs: a material's node graph, compiled by the exporter
 * (addon/export/shader_graph.py) into a flat stream of node opcodes over a
 * small register file of floats, as Cycles' shader virtual machine
 * (intern/cycles/kernel/svm/svm.h) runs its nodes over a float stack. A
 * vec3 takes three consecutive registers. What depends on no hit input was
 * folded at export (but procedural textures of constant inputs, which have
 * no Python copy): a material with nothing varying has no program.
 *
 * One program, int32 words (floats stored by their bits):
 *   [0] register count   [1] constant count   [2] code length (words)
 *   [3 .. 3 + 2 MAX_LOBES) per lobe of the material row: colour register
 *       (a vec3 multiplying the row's colour) and roughness register, -1 each if none
 *   [SVM_HEADER_NORMAL] the shading normal's register (a world-space vec3 that
 *       replaces the interpolated normal for every lobe), -1 if none
 *   [SVM_HEADER_FLAGS] SVM_FLAG_*: what the program reads of the hit beyond
 *       svm_hit_t's first inputs, and the normal's Bump Map Correction
 *   [SVM_HEADER_TRANSPARENT] transparent register: a vec3 replacing the row's
 *       transparent weight (Transparent BSDFs, Principled Alpha), -1 if none
 *   [SVM_HEADER_EMISSION] emission register: a vec3 replacing the row's emitted
 *       radiance, -1 if none (the row's emission is then the exact one; with
 *       one, the row holds its estimate for light selection: materials.py)
 *   then the constants (copied into registers 0 ..), then the code. */
#ifndef KAJIYA_SVM_H
#define KAJIYA_SVM_H

#include <stdint.h>

#include "bsdf.h"
#include "camera.h"
#include "texture.h"

#define SVM_MAX_REGS 1024
#define SVM_HEADER_NORMAL (3 + 2 * MAX_LOBES)
#define SVM_HEADER_FLAGS (SVM_HEADER_NORMAL + 1)
#define SVM_HEADER_TRANSPARENT (SVM_HEADER_NORMAL + 2)
#define SVM_HEADER_EMISSION (SVM_HEADER_NORMAL + 3)
#define SVM_HEADER (SVM_HEADER_NORMAL + 4)
enum {
    SVM_FLAG_BUMP_CORRECTION = 1, /* the material's Bump Map Correction (Cycles' SD_USE_BUMP_MAP_CORRECTION) */
    SVM_FLAG_TANGENT = 2,         /* reads SVM_IN_TANGENT and _SIGN: the caller interpolates them */
    SVM_FLAG_BUMP_OFFSETS = 4,    /* reads SVM_IN_DPDX .. DUVDY: the caller computes them */
    SVM_FLAG_SMOOTH_NORMAL = 8,   /* the normal is the Displacement's bump, which Cycles makes the
                                     surface's own (sd->N): no bump shadowing term */
    SVM_FLAG_OBJECT = 16,         /* reads the object's transform (svm_hit_t.object) */
    SVM_FLAG_RAY = 32,            /* reads SVM_IN_RAY (the Light Path node): the caller sets it */
    SVM_FLAG_COLOR = 64,          /* reads SVM_IN_COLOR and _ALPHA: the caller interpolates them */
    SVM_FLAG_CAMERA = 128         /* reads the camera's transform (svm_hit_t.camera) */
};

/* SVM_OBJECT_VECTOR's kinds: a normal object to world (M^-T n, Cycles'
 * object_normal_transform), and an Object-space Displacement's offset
 * along the normal n (svm.c's object_vector). */
enum { SVM_OBJECT_NORMAL = 0, SVM_OBJECT_DISPLACEMENT, SVM_OBJECT_POINT, SVM_OBJECT_GENERATED, SVM_OBJECT_LOCATION,
       SVM_OBJECT_COLOR, SVM_OBJECT_INFO, SVM_OBJECT_DUPLI_GENERATED, SVM_OBJECT_DUPLI_UV };
/* SVM_OBJECT_POINT: a scene point into object space (Texture Coordinate's
 * Object: Cycles' object_inverse_position_transform); SVM_OBJECT_GENERATED:
 * an object-space point mapped by the mesh's texture space (Cycles'
 * ATTR_STD_GENERATED, (co - texspace_location) / (2 texspace_size) + 0.5);
 * the Object Info node's LOCATION, COLOR and INFO (alpha, pass index,
 * random), their vector operand unread. All read svm_hit_t.coords: a row of
 * scene.h's object_coords, 12 floats of world-to-object 3x4 rows, the
 * texture space's scale and offset, then location, colour (4), pass index
 * and random, then an instance's instancer coordinates: DUPLI_GENERATED and
 * DUPLI_UV (Texture Coordinate's From Instancer: Cycles' dupli_generated
 * 0.5 orco - 0.5 and dupli_uv at the instance's emission point, 0 for an
 * object that is no instance). */
#define SVM_OBJECT_COORDS 32
#define SVM_RAMP_SIZE 256  /* a Color Ramp's table, as Cycles bakes it (RAMP_TABLE_SIZE) */

/* Opcodes; operand kinds in svm.c's table. */
enum {
    SVM_END = 0,
    SVM_INPUT,          /* which, dst3 */
    SVM_MATH,           /* op, dst, a, b, c */
    SVM_VECTOR_MATH,    /* op, dst3, dst_value, a3, b3, c3, scale */
    SVM_MIX_FLOAT,      /* clamp_factor, dst, fac, a, b */
    SVM_MIX_VECTOR,     /* clamp_factor, dst3, fac, a3, b3 */
    SVM_MIX_VECTOR_NU,  /* clamp_factor, dst3, fac3, a3, b3 (non-uniform factor) */
    SVM_MIX_COLOR,      /* blend, clamp_factor, clamp_result, dst3, fac, a3, b3 */
    SVM_MAP_RANGE,      /* type, clamp, dst, value, from_min, from_max, to_min, to_max, steps */
    SVM_CLAMP,          /* type, dst, value, min, max */
    SVM_RAMP,           /* constant, dst3, dst_alpha, fac, table (4 SVM_RAMP_SIZE floats) */
    SVM_INVERT,         /* dst3, fac, color3 */
    SVM_RGB_TO_BW,      /* dst, color3 */
    SVM_AVERAGE,        /* dst, vector3: a vector read as a float */
    SVM_COMBINE,        /* dst3, x, y, z */
    SVM_MAPPING,        /* type, dst3, vector3, location3, rotation3, scale3 */
    SVM_CHECKER,        /* dst3, dst_fac, vector3, color1_3, color2_3, scale */
    SVM_GRADIENT,       /* type, dst_fac, vector3 */
    SVM_IMAGE,          /* texture, dst3, vector3 */
    SVM_FRESNEL,        /* dst, ior, normal3 */
    SVM_LAYER_WEIGHT,   /* dst_fresnel, dst_facing, blend, normal3 */
    SVM_TRANSFORM,      /* normalize, dst3, vector3, matrix (12 floats, rows of 3x4): a Mapping
                           whose location, rotation and scale folded */
    SVM_COLOR,          /* kind (SVM_COLOR_*), dst3, color3, a, b, c, fac */
    SVM_WHITE_NOISE,    /* dimensions, dst_value, dst3 colour, vector3, w */
    SVM_NOISE,          /* dimensions, type (SVM_NOISE_*), normalize | 2 if Color is unused, dst_fac, dst3 colour, vector3, w,
                           scale, detail, roughness, lacunarity, offset, gain, distortion */
    SVM_WAVE,           /* rings, direction, profile, dst_fac, vector3, scale, distortion, detail,
                           detail_scale, detail_roughness, phase */
    SVM_MAGIC,          /* depth, dst3, dst_fac, vector3, scale, distortion */
    SVM_BRICK,          /* offset_frequency, squash_frequency, dst3, dst_fac, vector3, color1_3, color2_3,
                           mortar3, scale, mortar_size, mortar_smooth, bias, brick_width, row_height,
                           offset, squash */
    SVM_VORONOI,        /* dimensions, feature, metric, normalize, dst_distance, dst3 colour,
                           dst3 position, dst_w, dst_radius, vector3, w, scale, detail, roughness,
                           lacunarity, smoothness, exponent, randomness */
    SVM_CURVES,         /* extrapolate, dst3, fac, color3, min_x, range_x, table: RGB and Vector
                           Curves, each channel through its column of Blender's curve table */
    SVM_FLOAT_CURVE,    /* extrapolate, dst, fac, value, min_x, range_x, table (first column) */
    SVM_VECTOR_ROTATE,  /* type (0 axis-angle, 1-3 X/Y/Z, 4 Euler), invert, dst3, vector3, center3,
                           axis3, angle, rotation3 */
    SVM_ENV_UV,         /* projection (SVM_ENV_*), dst3, vector3: an Environment Texture's image (u, v, 0) */
    SVM_SKY,            /* texture, dst3, vector3, params (12 floats, SVM_SKY_*): the Sky Texture's
                           Single / Multiple Scattering radiance from its precomputed table (sky.py) */
    SVM_LIGHT_PATH,     /* output (SVM_LP_*), dst: the Light Path node from SVM_IN_RAY */
    SVM_SKY_PREETHAM,   /* dst3, vector3, sun_phi, sun_theta, zenith Y, x, y, then the Perez
                           coefficients A-E of Y, x and y (15): the Preetham sky */
    SVM_NORMAL_MAP,     /* space (SVM_NORMAL_MAP_*), dst3, color3, strength */
    SVM_BUMP,           /* invert, dst3, normal3, height_center, height_dx, height_dy, strength, distance */
    SVM_OBJECT_VECTOR,  /* kind (SVM_OBJECT_*), dst3, vector3: through the hit object's transform */
    SVM_AOV_VALUE,      /* float index, value: a shader AOV's value (svm_run_aov) */
    SVM_AOV_COLOR,      /* float index, color3: a colour AOV's RGB, its alpha 1 */
    SVM_IMAGE_PROJECT,  /* projection (SVM_IMAGE_SPHERE, _TUBE), texture, dst3, vector3 */
    SVM_IMAGE_BOX,      /* texture, dst3, vector3, normal3 (world), blend: the Box projection, the
                           normal taken into the object's space (svm_hit_t.object) */
    SVM_CAMERA_POINT,   /* dst3, vector3: a scene point in Cycles' camera space (x right, y up, z
                           forward; Texture Coordinate's Camera, the Camera Data node) */
    SVM_CAMERA_WINDOW,  /* dst3, vector3: a scene point's place on the film, (0, 0) to (1, 1) over the
                           frame, z 0 (Texture Coordinate's Window, Cycles' camera_world_to_ndc) */
    SVM_SKY_HOSEK,      /* dst3, vector3, sun_phi, sun_theta, the X, Y, Z radiance scales, then the
                           coefficients A-I of X, Y and Z (27): the Hosek / Wilkie sky */
    SVM_LOBE_PARAM,     /* lobe, field (SVM_PARAM_*), value: a row lobe's parameter from the graph */
    SVM_LOBE_PARAM3,    /* lobe, field (SVM_PARAM_F0, _TINT), value3 */
    SVM_LOBE_NORMAL,    /* lobe, normal3: a row lobe's own shading normal (world space), where the
                           material's lobes have different ones (a Coat Normal, a mix of bumped BSDFs) */
    SVM_OP_COUNT
};

/* SVM_LOBE_PARAM's fields, each the offset of its floats in
 * svm_result_t.param (and its bit in .params): the BSDF inputs other than
 * colour and roughness that a graph drives (Cycles' svm_node_closure_bsdf
 * reads every input from the stack), already turned by the compiler into
 * the lobe's parameters as materials.py turns constant ones into the row:
 * the index of refraction (a glass's, a layer's eta), a layer's f0, the
 * F82 B or coat tint, a layer's weight (Coat Weight), alpha_y / alpha_x
 * (Anisotropic, Anisotropy), the tangent's Rotation in turns, the sheen's
 * roughness. */
enum { SVM_PARAM_IOR = 0, SVM_PARAM_F0 = 1, SVM_PARAM_TINT = 4, SVM_PARAM_LAYER_WEIGHT = 7, SVM_PARAM_ASPECT = 8,
       SVM_PARAM_ROTATION = 9, SVM_PARAM_SHEEN_ROUGHNESS = 10, SVM_PARAM_FLOATS = 11 };

/* Voronoi Texture's features and metrics, in shader_graph's orders. */
enum { SVM_VORONOI_F1 = 0, SVM_VORONOI_F2, SVM_VORONOI_SMOOTH_F1, SVM_VORONOI_DISTANCE_TO_EDGE,
       SVM_VORONOI_N_SPHERE_RADIUS };
enum { SVM_VORONOI_EUCLIDEAN = 0, SVM_VORONOI_MANHATTAN, SVM_VORONOI_CHEBYCHEV, SVM_VORONOI_MINKOWSKI };

/* Noise Texture's types, in shader_graph.NOISE_TYPES's order. */
enum { SVM_NOISE_FBM = 0, SVM_NOISE_MULTIFRACTAL, SVM_NOISE_HYBRID_MULTIFRACTAL, SVM_NOISE_RIDGED_MULTIFRACTAL,
       SVM_NOISE_HETERO_TERRAIN };

/* SVM_COLOR's kinds: Gamma (a), Bright/Contrast (a, b), Hue/Saturation/Value
 * (a, b, c, fac), and Separate/Combine Color's HSV and HSL conversions. */
enum { SVM_COLOR_GAMMA = 0, SVM_COLOR_BRIGHT_CONTRAST, SVM_COLOR_HSV_ADJUST, SVM_COLOR_RGB_TO_HSV,
       SVM_COLOR_HSV_TO_RGB, SVM_COLOR_RGB_TO_HSL, SVM_COLOR_HSL_TO_RGB };

/* SVM_INPUT's sources at the hit. */
enum {
    SVM_IN_UV = 0,         /* the mesh's UV map, (u, v, 0) */
    SVM_IN_POSITION,       /* world position */
    SVM_IN_NORMAL,         /* shading normal, facing the incoming ray */
    SVM_IN_TRUE_NORMAL,    /* geometric normal, likewise */
    SVM_IN_INCOMING,       /* unit vector toward where the ray came from (Cycles' sd->wi) */
    SVM_IN_BACKFACING,     /* (1, 0, 0) on a back face */
    SVM_IN_RAY,            /* (kind, depth, singular): the ray's VIS_* kind (VIS_SHADOW for a shadow ray;
                              0 for light sampling, as Cycles' PATH_RAY_EMISSION; SVM_RAY_BAKE for the
                              importance map), its bounce depth, 1 after a delta bounce */
    SVM_IN_TANGENT,        /* the UV map's interpolated tangent, world space, not normalised;
                              0 where the mesh has none (tangent-space normal maps read it) */
    SVM_IN_TANGENT_SIGN,   /* (bitangent sign, 0, 0), interpolated as Cycles does */
    SVM_IN_DPDX,           /* the bump offsets: two world vectors in the triangle's plane */
    SVM_IN_DPDY,
    SVM_IN_DUVDX,          /* the UV change along each, (du, dv, 0) */
    SVM_IN_DUVDY,
    SVM_IN_COLOR,          /* the colour attribute's interpolated RGB (scene.h's colors), 0 without */
    SVM_IN_COLOR_ALPHA,    /* (its alpha, 0, 0) */
    SVM_IN_ORIGIN,         /* the scene's origin (scene.h): SVM_IN_POSITION plus it is the world position */
    SVM_IN_DEPTHS,         /* with SVM_IN_RAY: the path's diffuse, glossy and transmission bounces so far
                              (Cycles' path state diffuse_bounce, glossy_bounce, transmission_bounce) */
    SVM_IN_RAY_LENGTH,     /* with SVM_IN_RAY: (the distance along the ray to the hit, the transparent
                              surfaces the path or shadow ray crossed before it, 0) */
    SVM_IN_COUNT
};

/* The kind an environment's importance map is evaluated with (Cycles'
 * PATH_RAY_IMPORTANCE_BAKE): no Light Path output is 1, and a guided sun
 * disc is left out (svm.c's SVM_SKY). */
#define SVM_RAY_BAKE 64
/* Or'ed into a VIS_TRANSMISSION kind: the ray the Translucent BSDF sampled,
 * Cycles' PATH_RAY_DIFFUSE | PATH_RAY_TRANSMIT (diffuse, not glossy). */
#define SVM_RAY_DIFFUSE_TRANSMIT 128

/* SVM_IMAGE_PROJECT's projections (shader_graph.py's IMAGE_PROJECTIONS). */
enum { SVM_IMAGE_SPHERE = 0, SVM_IMAGE_TUBE };

/* Environment Texture projections (shader_graph.py's ENV_PROJECTIONS). */
enum { SVM_ENV_EQUIRECT = 0, SVM_ENV_MIRROR_BALL };

/* SVM_SKY's parameter words: the sun disc's RGB at its lowest and highest
 * points, then Cycles' nishita_data (svm/sky.h) with the sun's rotation
 * as Cycles simplifies it; angular_diameter < 0 without a disc. */
enum { SVM_SKY_BOTTOM = 0, SVM_SKY_TOP = 3, SVM_SKY_ELEVATION = 6, SVM_SKY_ROTATION, SVM_SKY_DIAMETER,
       SVM_SKY_INTENSITY, SVM_SKY_EARTH_ANGLE, SVM_SKY_FLAGS };
/* SVM_SKY_FLAGS bits: the Multiple Scattering model; the disc is sampled on
 * its own (environment.h's sun), so the importance map leaves it out. */
enum { SVM_SKY_MULTIPLE = 1, SVM_SKY_GUIDED = 2 };

/* The Light Path node's outputs the core models, in shader_graph.py's LIGHT_PATH order. */
enum { SVM_LP_CAMERA = 0, SVM_LP_SHADOW, SVM_LP_DIFFUSE, SVM_LP_GLOSSY, SVM_LP_SINGULAR, SVM_LP_REFLECTION,
       SVM_LP_TRANSMISSION, SVM_LP_DEPTH, SVM_LP_RAY_LENGTH, SVM_LP_DIFFUSE_DEPTH, SVM_LP_GLOSSY_DEPTH,
       SVM_LP_TRANSMISSION_DEPTH, SVM_LP_TRANSPARENT_DEPTH, SVM_LP_COUNT };

/* The Normal Map node's spaces (Blender's order). */
enum { SVM_NORMAL_MAP_TANGENT = 0, SVM_NORMAL_MAP_OBJECT, SVM_NORMAL_MAP_WORLD, SVM_NORMAL_MAP_BLENDER_OBJECT,
       SVM_NORMAL_MAP_BLENDER_WORLD };

/* Blender's enums, in the order the compiler numbers them (shader_graph.py). */
enum { MIX_BLEND = 0, MIX_ADD, MIX_MULTIPLY, MIX_SUBTRACT, MIX_SCREEN, MIX_OVERLAY, MIX_DIFFERENCE,
       MIX_LIGHTEN, MIX_DARKEN, MIX_DIVIDE, MIX_EXCLUSION, MIX_SOFT_LIGHT, MIX_LINEAR_LIGHT, MIX_COUNT };

typedef struct {
    int32_t *code;         /* every program, back to back */
    int64_t code_len;
    int32_t *offset;       /* per material: its program's first word, or -1 */
    int32_t count;         /* materials the table covers (the rest run none) */
} svm_set_t;

typedef struct {
    vec3 in[SVM_IN_COUNT];
    float object[9];       /* the hit object's linear transform, object to world (rows), if the
                              program's SVM_FLAG_OBJECT asks for it */
    float coords[SVM_OBJECT_COORDS]; /* likewise, SVM_OBJECT_COORDS' row */
    float generated[12];   /* with has_generated: the hit triangle's object-space point to Generated
                              affine map (3x4 rows), replacing the row's texture space (scene.h's generated) */
    int has_generated;
    const camera_t *camera; /* the scene's camera if the program's SVM_FLAG_CAMERA asks for it, else NULL */
} svm_hit_t;

/* What a program gives a shading point: per lobe a colour factor and a
 * roughness, a shading normal, the transparent weight and the emission
 * (has_* say which). */
typedef struct {
    vec3 color[MAX_LOBES];
    float roughness[MAX_LOBES];
    vec3 normal;           /* unit, world space, facing as the hit's normal */
    int32_t flags;         /* the program's SVM_FLAG_* */
    vec3 transparent;
    vec3 emission;         /* emitted radiance, finite and not negative */
    uint8_t has_color[MAX_LOBES], has_roughness[MAX_LOBES], has_normal, has_transparent, has_emission;
    uint32_t params[MAX_LOBES]; /* per lobe, bit f: param[lobe][f ..] holds SVM_PARAM_ field f (finite) */
    float param[MAX_LOBES][SVM_PARAM_FLOATS];
    uint32_t lobe_normals;      /* bit i: lobe_normal[i] is lobe i's own normal (unit, finite, valid) */
    vec3 lobe_normal[MAX_LOBES];
} svm_result_t;

static inline int32_t svm_program_of(const svm_set_t *s, int32_t material) {
    return s->offset && material >= 0 && material < s->count ? s->offset[material] : -1;
}

/* Checks every program (opcodes, registers, lengths) so that running one
 * can never read or write out of bounds. 0 if valid, else -1 with *why. */
int svm_validate(const int32_t *code, int64_t len, const int32_t *offset, int32_t count, const char **why);
void svm_run(const int32_t *program, const svm_hit_t *hit, const image_t *textures, int32_t texture_count,
             svm_result_t *out);
/* Runs a material's AOV program (shader_graph's AOV Output nodes, Cycles'
 * svm_node_aov_value / _color): its SVM_AOV_* write aov[index ..] (finite;
 * an index past aov_floats is skipped), the rest of aov is left as it is. */
void svm_run_aov(const int32_t *program, const svm_hit_t *hit, const image_t *textures, int32_t texture_count,
                 float *aov, int32_t aov_floats);

/* The SVM_FLAG_* of the material's program (0 if it has none). */
static inline int32_t svm_flags(const svm_set_t *s, int32_t material) {
    int32_t at = svm_program_of(s, material);
    return at >= 0 ? s->code[at + SVM_HEADER_FLAGS] : 0;
}

/* Runs the material's program, if it has one, into its lobes' colours and
 * parameters, its transparent weight and emission (m is the shading point's copy)
 * and, if the program gives one, the shading normal *normal (else left as
 * it is). Returns 0 if it has none. */
int svm_shade(const svm_set_t *s, int32_t material, const svm_hit_t *hit, const image_t *textures,
              int32_t texture_count, material_t *m, vec3 *colors, vec3 *normal);

/* The program's transparent register, or -1: a material whose program has
 * one may pass light anywhere (MAT_HAS_TRANSPARENT). */
static inline int32_t svm_transparent_reg(const svm_set_t *s, int32_t material) {
    int32_t at = svm_program_of(s, material);
    return at < 0 ? -1 : s->code[at + SVM_HEADER_TRANSPARENT];
}

/* The program's emission register, or -1: the row's emission is then exact
 * and no program need run to collect it. */
static inline int32_t svm_emission_reg(const svm_set_t *s, int32_t material) {
    int32_t at = svm_program_of(s, material);
    return at < 0 ? -1 : s->code[at + SVM_HEADER_EMISSION];
}

#endif
