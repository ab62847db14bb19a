#include "environment.h"
#include "lights.h"

#include <stdlib.h>

/* The distribution's resolution: the map's own up to this size. */
#define ENV_DIST_MAX_U 1024
#define ENV_DIST_MAX_V 512

/* The world program's radiance: lobe 0's colour, finite and not negative (svm_run). */
static vec3 program_eval(const environment_t *env, vec3 dir, env_ray_t ray) {
    svm_hit_t hit;
    memset(&hit, 0, sizeof hit);
    /* As Cycles sets up the background's shading point: P is the
     * direction (Generated and Object coordinates), the normal faces back along it. */
    hit.in[SVM_IN_POSITION] = dir;
    hit.in[SVM_IN_NORMAL] = hit.in[SVM_IN_TRUE_NORMAL] = hit.in[SVM_IN_INCOMING] = vneg(dir);
    hit.in[SVM_IN_RAY] = v3((float)ray.kind, (float)ray.depth, (float)ray.singular);
    svm_result_t res;
    svm_run(env->program, &hit, env->textures, env->texture_count, &res);
    return res.has_color[0] ? res.color[0] : v3(0, 0, 0);
}

vec3 environment_eval_ray(const environment_t *env, vec3 dir, env_ray_t ray) {
    if (env->kind == ENV_PROGRAM) return program_eval(env, dir, ray);
    return environment_eval(env, dir);
}

vec3 environment_eval(const environment_t *env, vec3 dir) {
    float u, v;
    switch (env->kind) {
    case ENV_PROGRAM:
        return program_eval(env, dir, (env_ray_t){0, 0, 0});
    case ENV_EQUIRECT:
        direction_to_equirect(dir, &u, &v);
        return image_bilinear(&env->image, u, v);
    case ENV_CUBEMAP: {
        int face = direction_to_cube_face(dir, &u, &v);
        return image_bilinear(&env->faces[face], u, v);
    }
    default:
        return env->color;
    }
}

/* The map over equirect (u, v) and the world's radiance integral. Each
 * cell's value is the mean of ss x ss lookups across it: 3 x 3 for images,
 * so the cell holding the bilinear halo of a one-texel sun is not sampled
 * as if it were dark sky (pbrt-v4 averages over the pixel footprint
 * likewise). A program is run at the cells' centres, as Cycles' background
 * map is, and at their corners, a cell taking the larger of its centre and
 * its corners' mean: the same guard against a halo at about two runs a cell
 * (the corners' largest: twice the noise of the 3 x 3 mean on a 3-texel
 * spot; the centre alone: 20 times). A guided sun disc is left out (SVM_RAY_BAKE). */
static int build_map(environment_t *env, int nu, int nv, int ss) {
    int program = env->kind == ENV_PROGRAM;
    float *func = malloc(sizeof(float) * (size_t)nu * nv);
    float *corner = program ? malloc(sizeof(float) * (size_t)(nu + 1) * (nv + 1)) : NULL;
    if (!func || (program && !corner)) { free(func); free(corner); return -1; }
    env_ray_t bake = {SVM_RAY_BAKE, 0, 0};
    if (program)
        for (int j = 0; j <= nv; j++)
            for (int i = 0; i <= nu; i++) {
                float c = vmaxc(program_eval(env, equirect_to_direction((float)i / nu, (float)j / nv), bake));
                corner[(size_t)j * (nu + 1) + i] = isfinite(c) && c > 0.0f ? c : 0.0f;
            }
    double mean = 0.0, radiance = 0.0;
    for (int j = 0; j < nv; j++) {
        double row = 0.0;
        for (int i = 0; i < nu; i++) {
            float value = 0.0f, lum = 0.0f;
            for (int sj = 0; sj < ss; sj++)
                for (int si = 0; si < ss; si++) {
                    vec3 d = equirect_to_direction((i + (si + 0.5f) / ss) / nu, (j + (sj + 0.5f) / ss) / nv);
                    vec3 L = program ? program_eval(env, d, bake) : environment_eval(env, d);
                    value += vmaxc(L) / (float)(ss * ss);
                    lum += vluminance(L) / (float)(ss * ss);
                }
            if (program) {
                const float *c0 = corner + (size_t)j * (nu + 1) + i, *c1 = c0 + nu + 1;
                value = fmaxf(value, 0.25f * (c0[0] + c0[1] + c1[0] + c1[1]));
            }
            func[(size_t)j * nu + i] = isfinite(value) && value > 0.0f ? value : 0.0f;
            mean += func[(size_t)j * nu + i];
            row += isfinite(lum) && lum > 0.0f ? lum : 0.0f;
        }
        /* A cell covers 2 pi^2 sin(theta) / (nu nv) steradians (the equirect Jacobian). */
        radiance += row * sin(K_PI * (1.0 - (j + 0.5) / nv));
    }
    free(corner);
    env->radiance = (float)(radiance * 2.0 * K_PI * K_PI / ((double)nu * nv));
    mean /= (double)nu * nv;
    /* A floor of 1e-3 of the mean keeps the pdf positive wherever the
     * bilinear lookup may be, so shadow rays alone stay unbiased; a black
     * map is sampled uniformly. */
    float floor_value = mean > 0.0 ? 1e-3f * (float)mean : 1.0f;
    for (int j = 0; j < nv; j++) {
        float sin_t = sinf(K_PI * (1.0f - (j + 0.5f) / nv));
        for (int i = 0; i < nu; i++)
            func[(size_t)j * nu + i] = (func[(size_t)j * nu + i] + floor_value + 1e-30f) * sin_t;
    }
    int rc = distribution2d_build(&env->dist, func, nu, nv);
    free(func);
    return rc;
}

int environment_build(environment_t *env, int kind, vec3 color, float *pixels, int width, int height) {
    memset(env, 0, sizeof(*env));
    env->kind = kind;
    env->color = color;
    if (kind == ENV_CONSTANT) { free(pixels); return 0; }
    int nu, nv;
    if (kind == ENV_EQUIRECT) {
        env->image = (image_t){width, height, pixels, WRAP_EQUIRECT};
        nu = width < ENV_DIST_MAX_U ? width : ENV_DIST_MAX_U;
        nv = height < ENV_DIST_MAX_V ? height : ENV_DIST_MAX_V;
    } else {
        for (int f = 0; f < 6; f++)
            env->faces[f] = (image_t){width, width, pixels + 3 * (size_t)f * width * width, WRAP_EXTEND};
        nu = 4 * width < ENV_DIST_MAX_U ? 4 * width : ENV_DIST_MAX_U;
        nv = nu / 2;
    }
    if (nu < 64) nu = 64;
    if (nv < 32) nv = 32;
    return build_map(env, nu, nv, 3);
}

/* The sun cone's samples for its power: 16 x 16 stratified. */
#define ENV_SUN_POWER_GRID 16

int environment_build_program(environment_t *env, int32_t *program, image_t *textures, int32_t count, int nu,
                              vec3 sun_dir, float sun_half_angle) {
    memset(env, 0, sizeof(*env));
    env->kind = ENV_PROGRAM;
    env->program = program;
    env->textures = textures;
    env->texture_count = count;
    if (nu < 8) nu = 8;
    if (build_map(env, nu, nu / 2, 1) != 0) return -1;
    float len = vlen(sun_dir);
    if (sun_half_angle > 0.0f && len > 0.0f) {
        /* Cycles' sun_weight 4 against map_weight 1 (scene/light.cpp). */
        env->sun_select = 0.8f;
        env->sun_dir = vscale(sun_dir, 1.0f / len);
        float s = sinf(0.5f * fminf(sun_half_angle, K_PI / 2.0f));
        env->sun_one_minus_cos = 2.0f * s * s;
        /* The disc's power, which the map leaves out: over the cone, its
         * luminance less that of the sky behind it (the map's). */
        frame f = frame_from_normal(env->sun_dir);
        double sum = 0.0;
        for (int j = 0; j < ENV_SUN_POWER_GRID; j++)
            for (int i = 0; i < ENV_SUN_POWER_GRID; i++) {
                vec3 d = frame_to_world(&f, light_sample_cone((i + 0.5f) / ENV_SUN_POWER_GRID,
                                                              (j + 0.5f) / ENV_SUN_POWER_GRID, env->sun_one_minus_cos));
                float lum = vluminance(program_eval(env, d, (env_ray_t){0, 0, 0})) -
                            vluminance(program_eval(env, d, (env_ray_t){SVM_RAY_BAKE, 0, 0}));
                sum += isfinite(lum) && lum > 0.0f ? lum : 0.0f;
            }
        env->radiance += (float)(sum / (ENV_SUN_POWER_GRID * ENV_SUN_POWER_GRID) * 2.0 * K_PI * env->sun_one_minus_cos);
        /* A disc under the horizon is black: its cone would only waste samples. */
        if (!(sum > 0.0)) env->sun_select = 0.0f;
    }
    return 0;
}

void environment_free(environment_t *env) {
    if (env->kind == ENV_PROGRAM) {
        for (int32_t i = 0; i < env->texture_count; i++) free(env->textures[i].rgb);
        free(env->textures);
        free(env->program);
    } else {
        free(env->kind == ENV_EQUIRECT ? env->image.rgb : env->faces[0].rgb);
    }
    distribution2d_free(&env->dist);
    memset(env, 0, sizeof(*env));
}

/* The map's solid-angle pdf: pdf_uv / (2 pi^2 sin(theta)), the Jacobian of the equirect map. */
static float map_pdf(const environment_t *env, vec3 dir) {
    float u, v;
    direction_to_equirect(dir, &u, &v);
    float sin_t = sqrtf(kfmax(1.0f - dir.z * dir.z, 0.0f));
    if (!(sin_t > 0.0f)) return 0.0f;
    return distribution2d_pdf(&env->dist, u, v) / (2.0f * K_PI * K_PI * sin_t);
}

/* The sun cone's pdf: uniform over it (1 - cos by the chord, stable near 0). */
static float sun_pdf(const environment_t *env, vec3 dir) {
    vec3 c = vsub(dir, env->sun_dir);
    return 0.5f * vdot(c, c) < env->sun_one_minus_cos ? 1.0f / (2.0f * K_PI * env->sun_one_minus_cos) : 0.0f;
}

/* With a sun, one pdf of both techniques, as Cycles' background_light_pdf. */
float environment_pdf(const environment_t *env, vec3 dir) {
    if (env->kind == ENV_CONSTANT) return 0.0f;
    float p = map_pdf(env, dir);
    if (env->sun_select > 0.0f) p = (1.0f - env->sun_select) * p + env->sun_select * sun_pdf(env, dir);
    return p;
}

int environment_sample(const environment_t *env, float u1, float u2, vec3 *dir, float *pdf) {
    if (env->kind == ENV_CONSTANT) return 0;
    if (env->sun_select > 0.0f && u1 < env->sun_select) {
        frame f = frame_from_normal(env->sun_dir);
        *dir = vnorm(frame_to_world(&f, light_sample_cone(u1 / env->sun_select, u2, env->sun_one_minus_cos)));
        *pdf = environment_pdf(env, *dir);
        return *pdf > 0.0f && isfinite(*pdf);
    }
    if (env->sun_select > 0.0f) u1 = kfmin((u1 - env->sun_select) / (1.0f - env->sun_select), 0x1.fffffep-1f);
    float u, v;
    float pdf_uv = distribution2d_sample(&env->dist, u1, u2, &u, &v);
    if (!(pdf_uv > 0.0f)) return 0;
    *dir = equirect_to_direction(u, v);
    float sin_t = sinf(K_PI * (1.0f - v));
    if (!(sin_t > 0.0f)) return 0;
    *pdf = pdf_uv / (2.0f * K_PI * K_PI * sin_t);
    if (env->sun_select > 0.0f) *pdf = (1.0f - env->sun_select) * *pdf + env->sun_select * sun_pdf(env, *dir);
    return isfinite(*pdf);
}
