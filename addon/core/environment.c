#include "environment.h"

#include <stdlib.h>

/* The distribution's resolution: the map's own up to this size. */
#define ENV_DIST_MAX_U 1024
#define ENV_DIST_MAX_V 512

vec3 environment_eval(const environment_t *env, vec3 dir) {
    float u, v;
    switch (env->kind) {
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
    float *func = malloc(sizeof(float) * (size_t)nu * nv);
    if (!func) return -1;
    /* Each cell's value is the mean of 3x3 lookups across it, so the cell
     * holding the bilinear halo of a one-texel sun is not sampled as if it
     * were dark sky (pbrt-v4 averages over the pixel footprint likewise). */
    double mean = 0.0, radiance = 0.0;
    for (int j = 0; j < nv; j++) {
        double row = 0.0;
        for (int i = 0; i < nu; i++) {
            float value = 0.0f, lum = 0.0f;
            for (int sj = 0; sj < 3; sj++)
                for (int si = 0; si < 3; si++) {
                    vec3 d = equirect_to_direction((i + (si + 0.5f) / 3.0f) / nu, (j + (sj + 0.5f) / 3.0f) / nv);
                    vec3 L = environment_eval(env, d);
                    value += vmaxc(L) / 9.0f;
                    lum += vluminance(L) / 9.0f;
                }
            func[(size_t)j * nu + i] = isfinite(value) && value > 0.0f ? value : 0.0f;
            mean += func[(size_t)j * nu + i];
            row += isfinite(lum) && lum > 0.0f ? lum : 0.0f;
        }
        /* A cell covers 2 pi^2 sin(theta) / (nu nv) steradians (the equirect Jacobian). */
        radiance += row * sin(K_PI * (1.0 - (j + 0.5) / nv));
    }
    env->radiance = (float)(radiance * 2.0 * K_PI * K_PI / ((double)nu * nv));
    mean /= (double)nu * nv;
    /* A floor of 1e-3 of the mean keeps the pdf positive wherever the
     * bilinear lookup may be, so shadow rays alone stay unbiased. */
    for (int j = 0; j < nv; j++) {
        float sin_t = sinf(K_PI * (1.0f - (j + 0.5f) / nv));
        for (int i = 0; i < nu; i++)
            func[(size_t)j * nu + i] = (func[(size_t)j * nu + i] + 1e-3f * (float)mean + 1e-30f) * sin_t;
    }
    int rc = distribution2d_build(&env->dist, func, nu, nv);
    free(func);
    return rc;
}

void environment_free(environment_t *env) {
    free(env->kind == ENV_EQUIRECT ? env->image.rgb : env->faces[0].rgb);
    distribution2d_free(&env->dist);
    memset(env, 0, sizeof(*env));
}

/* pdf_w = pdf_uv / (2 pi^2 sin(theta)): the Jacobian of the equirect map. */
float environment_pdf(const environment_t *env, vec3 dir) {
    if (env->kind == ENV_CONSTANT) return 0.0f;
    float u, v;
    direction_to_equirect(dir, &u, &v);
    float sin_t = sqrtf(fmaxf(0.0f, 1.0f - dir.z * dir.z));
    if (!(sin_t > 0.0f)) return 0.0f;
    return distribution2d_pdf(&env->dist, u, v) / (2.0f * K_PI * K_PI * sin_t);
}

int environment_sample(const environment_t *env, float u1, float u2, vec3 *dir, float *pdf) {
    if (env->kind == ENV_CONSTANT) return 0;
    float u, v;
    float pdf_uv = distribution2d_sample(&env->dist, u1, u2, &u, &v);
    if (!(pdf_uv > 0.0f)) return 0;
    *dir = equirect_to_direction(u, v);
    float sin_t = sinf(K_PI * (1.0f - v));
    if (!(sin_t > 0.0f)) return 0;
    *pdf = pdf_uv / (2.0f * K_PI * K_PI * sin_t);
    return isfinite(*pdf);
}
