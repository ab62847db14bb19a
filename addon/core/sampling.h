/* Warps from the unit square to the domains the integrator samples, each
 * with the pdf it realises (pbrt-v4, "Sampling Algorithms", ch. A.5). */
#ifndef KAJIYA_SAMPLING_H
#define KAJIYA_SAMPLING_H

#include "kmath.h"

/* Cosine-weighted hemisphere around +z, as in the thesis (4.4.1):
 * phi = 2 pi u, x = cos(phi) sqrt(v), y = sin(phi) sqrt(v), z = sqrt(1 - v);
 * pdf = cos(theta) / pi. */
static inline vec3 sample_cosine_hemisphere(float u, float v) {
    float phi = 2.0f * K_PI * u;
    float r = sqrtf(v);
    return v3(cosf(phi) * r, sinf(phi) * r, sqrtf(kfmax(1.0f - v, 0.0f)));
}
static inline float pdf_cosine_hemisphere(float cos_theta) {
    return cos_theta > 0.0f ? cos_theta * K_INV_PI : 0.0f;
}

/* Shirley & Chiu's concentric map of the square onto the unit disk: area
 * preserving and continuous, so stratification survives the warp. */
static inline void sample_concentric_disk(float u, float v, float *x, float *y) {
    float a = 2.0f * u - 1.0f, b = 2.0f * v - 1.0f;
    if (a == 0.0f && b == 0.0f) { *x = 0.0f; *y = 0.0f; return; }
    float r, phi;
    if (fabsf(a) > fabsf(b)) { r = a; phi = (K_PI / 4.0f) * (b / a); }
    else { r = b; phi = (K_PI / 2.0f) - (K_PI / 4.0f) * (a / b); }
    *x = r * cosf(phi);
    *y = r * sinf(phi);
}

/* Uniform direction inside the cone of half-angle acos(cos_max) around +z;
 * pdf = 1 / (2 pi (1 - cos_max)). */
static inline vec3 sample_uniform_cone(float u, float v, float cos_max) {
    float cos_t = 1.0f - u * (1.0f - cos_max);
    float sin_t = sqrtf(kfmax(1.0f - cos_t * cos_t, 0.0f));
    float phi = 2.0f * K_PI * v;
    return v3(cosf(phi) * sin_t, sinf(phi) * sin_t, cos_t);
}

/* Uniform barycentrics on a triangle (Osada et al. 2002). */
static inline void sample_uniform_triangle(float u, float v, float *b1, float *b2) {
    float su = sqrtf(u);
    *b1 = 1.0f - su;
    *b2 = v * su;
}

/* Where u fell in [start, start + p), rescaled to [0, 1): after a choice
 * made by u, a fresh uniform number for the chosen item that keeps u's
 * stratification (the points that chose it are a stratified subset). Loses
 * log2(1 / p) of u's 24 bits. */
static inline float remap_into(float u, float start, float p) {
    float r = p > 0.0f ? (u - start) / p : 0.0f;
    return kfmin(kfmax(r, 0.0f), 0x1.fffffep-1f);
}

/* A discrete distribution over n items by an inclusive CDF; cdf[n-1] == 1.
 * Returns the index and its probability; reuses the remainder of u as a
 * fresh uniform number so one dimension serves both choices. */
static inline int sample_discrete(const float *cdf, const float *pmf, int n, float u,
                                  float *prob, float *u_remapped) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (cdf[mid] <= u) lo = mid + 1; else hi = mid;
    }
    float start = lo > 0 ? cdf[lo - 1] : 0.0f;
    *prob = pmf[lo];
    if (u_remapped) *u_remapped = remap_into(u, start, pmf[lo]);
    return lo;
}

#endif
