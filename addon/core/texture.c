#include "texture.h"

#include <stdlib.h>

static inline vec3 texel(const image_t *img, int x, int y) {
    if (x < 0 || y < 0) return v3(0, 0, 0);  /* Clip: outside the image */
    const float *p = img->rgb + 3 * ((size_t)y * img->width + x);
    return v3(p[0], p[1], p[2]);
}

/* Texel indices, converted only once in range: casting a huge float (a UV
 * tiled a billion times) to int is undefined behaviour. */
static inline int clamp_texel(float f, int n) {
    return (int)fminf(fmaxf(f, 0.0f), (float)(n - 1));
}
static inline int wrap_texel(float f, int n) {
    float r = f - (float)n * floorf(f / (float)n);
    if (!(r >= 0.0f && r < (float)n)) r = 0.0f;  /* f beyond float's resolution of n */
    int i = (int)r;
    return i >= n ? n - 1 : i;
}

/* The texel at whole-number position f along an axis of n texels, or -1
 * (Clip, outside). Mirror repeats the image and its reflection. */
static inline int axis_texel(float f, int n, int wrap) {
    switch (wrap) {
    case WRAP_EXTEND: return clamp_texel(f, n);
    case WRAP_CLIP: return f >= 0.0f && f < (float)n ? (int)f : -1;
    case WRAP_MIRROR: { int i = wrap_texel(f, 2 * n); return i < n ? i : 2 * n - 1 - i; }
    default: return wrap_texel(f, n);
    }
}

/* Uniform cubic B-spline weights at t in [0, 1) (Cycles' Cubic: smoothing,
 * so it does not pass through the texels). */
static inline void bspline_weights(float t, float w[4]) {
    float t2 = t * t, t3 = t2 * t;
    w[0] = (1.0f - 3.0f * t + 3.0f * t2 - t3) * (1.0f / 6.0f);
    w[1] = (4.0f - 6.0f * t2 + 3.0f * t3) * (1.0f / 6.0f);
    w[2] = (1.0f + 3.0f * t + 3.0f * t2 - 3.0f * t3) * (1.0f / 6.0f);
    w[3] = t3 * (1.0f / 6.0f);
}

static vec3 filtered(const image_t *img, float u, float v, int wrap_x, int wrap_y) {
    int w = img->width, h = img->height;
    if (img->interp == INTERP_CLOSEST) {
        float x = floorf(u * w), y = floorf(v * h);
        if (!isfinite(x) || !isfinite(y)) return v3(0, 0, 0);
        int ix = axis_texel(x, w, wrap_x), iy = axis_texel(y, h, wrap_y);
        return ix < 0 || iy < 0 ? v3(0, 0, 0) : texel(img, ix, iy);
    }
    float x = u * w - 0.5f, y = v * h - 0.5f;
    if (!isfinite(x) || !isfinite(y)) return v3(0, 0, 0);
    float fx = floorf(x), fy = floorf(y);
    float tx = x - fx, ty = y - fy;
    if (img->interp == INTERP_CUBIC) {
        float wx[4], wy[4];
        bspline_weights(tx, wx);
        bspline_weights(ty, wy);
        int xs[4];
        for (int i = 0; i < 4; i++) xs[i] = axis_texel(fx + (float)(i - 1), w, wrap_x);
        vec3 sum = v3(0, 0, 0);
        for (int j = 0; j < 4; j++) {
            int yj = axis_texel(fy + (float)(j - 1), h, wrap_y);
            vec3 row = v3(0, 0, 0);
            for (int i = 0; i < 4; i++) row = vadd(row, vscale(texel(img, xs[i], yj), wx[i]));
            sum = vadd(sum, vscale(row, wy[j]));
        }
        return sum;
    }
    int x0 = axis_texel(fx, w, wrap_x), x1 = axis_texel(fx + 1.0f, w, wrap_x);
    int y0 = axis_texel(fy, h, wrap_y), y1 = axis_texel(fy + 1.0f, h, wrap_y);
    vec3 a = vadd(vscale(texel(img, x0, y0), 1.0f - tx), vscale(texel(img, x1, y0), tx));
    vec3 b = vadd(vscale(texel(img, x0, y1), 1.0f - tx), vscale(texel(img, x1, y1), tx));
    return vadd(vscale(a, 1.0f - ty), vscale(b, ty));
}

vec3 image_bilinear(const image_t *img, float u, float v) {
    if (!(img->width > 0 && img->height > 0)) return v3(0, 0, 0);
    image_t linear = *img;
    linear.interp = INTERP_LINEAR;
    int equirect = img->wrap == WRAP_EQUIRECT;
    return filtered(&linear, u, v, equirect ? WRAP_REPEAT : img->wrap, equirect ? WRAP_EXTEND : img->wrap);
}

static inline float srgb_to_linear(float c) {
    return c <= 0.04045f ? c * (1.0f / 12.92f) : powf((c + 0.055f) * (1.0f / 1.055f), 2.4f);
}

vec3 image_lookup(const image_t *img, float u, float v) {
    if (!(img->width > 0 && img->height > 0)) return v3(0, 0, 0);
    /* Clip is transparent black outside [0, 1] (Cycles: Closest tests the
     * coordinate; Linear and Cubic fade over the border texels). */
    if (img->wrap == WRAP_CLIP && img->interp == INTERP_CLOSEST && !(u >= 0.0f && u <= 1.0f && v >= 0.0f && v <= 1.0f))
        return v3(0, 0, 0);
    int equirect = img->wrap == WRAP_EQUIRECT;  /* a world program's Environment Texture */
    vec3 c = filtered(img, u, v, equirect ? WRAP_REPEAT : img->wrap, equirect ? WRAP_EXTEND : img->wrap);
    if (img->srgb) c = v3(srgb_to_linear(c.x), srgb_to_linear(c.y), srgb_to_linear(c.z));
    return c;
}

vec3 texture_lookup(const image_t *textures, int32_t count, int32_t i, float u, float v) {
    const vec3 missing = v3(1.0f, 0.0f, 1.0f);
    if (i < 0 || i >= count) return missing;
    const image_t *img = &textures[i];
    if (img->tiles <= 0) return image_lookup(img, u, v);
    /* The tile by truncation, as Cycles: a UV in (-1, 0) is still in the first
     * row or column, where the tile's extension wraps it. UDIM numbers end at
     * 2000 (ten columns, 100 rows); the bounds also keep the casts defined. */
    if (!(u > -1.0f && u < 10.0f && v > -1.0f && v < 100.0f)) return missing;
    int tx = (int)u, ty = (int)v;
    int32_t tile = 1001 + tx + 10 * ty;
    int32_t n = img->tiles < count - i ? img->tiles : count - i;
    for (int32_t k = 0; k < n; k++)
        if (textures[i + k].tile == tile) return image_lookup(&textures[i + k], u - (float)tx, v - (float)ty);
    return missing;
}

void direction_to_equirect(vec3 d, float *u, float *v) {
    *u = 0.5f - atan2f(d.y, d.x) * (0.5f * K_INV_PI);
    *v = 1.0f - acosf(fminf(fmaxf(d.z, -1.0f), 1.0f)) * K_INV_PI;
}

vec3 equirect_to_direction(float u, float v) {
    float phi = K_PI - 2.0f * K_PI * u;
    float theta = K_PI * (1.0f - v);
    float st = sinf(theta);
    return v3(st * cosf(phi), st * sinf(phi), cosf(theta));
}

/* Face (u, v), each in [0, 1] with v up the image. Looking out from the
 * centre with +Z up, u runs to the right on the four side faces; the sky
 * (+Z) has u along -X and v along +Y, the ground (-Z) u along -X, v along -Y
 * (the convention scenes/three_spheres.py writes its faces in):
 *   +X: u = (1 - y/|x|)/2  v = (1 + z/|x|)/2    -X: u = (1 + y/|x|)/2  v = (1 + z/|x|)/2
 *   +Y: u = (1 + x/|y|)/2  v = (1 + z/|y|)/2    -Y: u = (1 - x/|y|)/2  v = (1 + z/|y|)/2
 *   +Z: u = (1 - x/|z|)/2  v = (1 + y/|z|)/2    -Z: u = (1 - x/|z|)/2  v = (1 - y/|z|)/2
 * Ties go to X, then Y; bilinear filtering stays within a face. */
int direction_to_cube_face(vec3 d, float *u, float *v) {
    float ax = fabsf(d.x), ay = fabsf(d.y), az = fabsf(d.z);
    int face;
    float sc, tc, ma;
    if (ax >= ay && ax >= az) {
        ma = ax;
        face = d.x > 0 ? 0 : 1;
        sc = d.x > 0 ? -d.y : d.y;
        tc = d.z;
    } else if (ay >= az) {
        ma = ay;
        face = d.y > 0 ? 2 : 3;
        sc = d.y > 0 ? d.x : -d.x;
        tc = d.z;
    } else {
        ma = az;
        face = d.z > 0 ? 4 : 5;
        sc = -d.x;
        tc = d.z > 0 ? d.y : -d.y;
    }
    if (!(ma > 0.0f)) { *u = *v = 0.5f; return 4; }
    *u = 0.5f * (sc / ma + 1.0f);
    *v = 0.5f * (tc / ma + 1.0f);
    return face;
}

int distribution2d_build(distribution2d_t *d, const float *func, int nu, int nv) {
    memset(d, 0, sizeof(*d));
    d->nu = nu;
    d->nv = nv;
    d->func = malloc(sizeof(float) * (size_t)nu * nv);
    d->cdf_cond = malloc(sizeof(float) * (size_t)(nu + 1) * nv);
    d->func_marg = malloc(sizeof(float) * (size_t)nv);
    d->cdf_marg = malloc(sizeof(float) * (size_t)(nv + 1));
    if (!d->func || !d->cdf_cond || !d->func_marg || !d->cdf_marg) { distribution2d_free(d); return -1; }
    memcpy(d->func, func, sizeof(float) * (size_t)nu * nv);
    double marg = 0.0;
    d->cdf_marg[0] = 0.0f;
    for (int j = 0; j < nv; j++) {
        const float *f = d->func + (size_t)j * nu;
        float *cdf = d->cdf_cond + (size_t)j * (nu + 1);
        double acc = 0.0;
        cdf[0] = 0.0f;
        for (int i = 0; i < nu; i++) { acc += f[i] / (double)nu; cdf[i + 1] = (float)acc; }
        d->func_marg[j] = (float)acc;
        for (int i = 1; i <= nu; i++) cdf[i] = acc > 0.0 ? (float)(cdf[i] / acc) : (float)i / nu;
        marg += acc / nv;
        d->cdf_marg[j + 1] = (float)marg;
    }
    d->integral = (float)marg;
    for (int j = 1; j <= nv; j++) d->cdf_marg[j] = marg > 0.0 ? (float)(d->cdf_marg[j] / marg) : (float)j / nv;
    return 0;
}

void distribution2d_free(distribution2d_t *d) {
    free(d->func); free(d->cdf_cond); free(d->func_marg); free(d->cdf_marg);
    memset(d, 0, sizeof(*d));
}

/* Continuous sample of a 1D piecewise-constant function given its CDF. */
static float sample_1d(const float *cdf, const float *func, int n, float u, int *cell) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {  /* last cell with cdf[cell] <= u */
        int mid = (lo + hi + 1) >> 1;
        if (cdf[mid] <= u) lo = mid; else hi = mid - 1;
    }
    /* Skip zero-width cells that a u on their boundary could land in. */
    while (lo < n - 1 && func[lo] <= 0.0f && cdf[lo + 1] <= u) lo++;
    float width = cdf[lo + 1] - cdf[lo];
    float du = width > 0.0f ? (u - cdf[lo]) / width : 0.5f;
    *cell = lo;
    return fminf((lo + fminf(fmaxf(du, 0.0f), 1.0f)) / (float)n, 0x1.fffffep-1f);
}

float distribution2d_sample(const distribution2d_t *d, float u1, float u2, float *u, float *v) {
    if (!(d->integral > 0.0f)) { *u = u1; *v = u2; return 0.0f; }
    int row, col;
    *v = sample_1d(d->cdf_marg, d->func_marg, d->nv, u2, &row);
    *u = sample_1d(d->cdf_cond + (size_t)row * (d->nu + 1), d->func + (size_t)row * d->nu, d->nu, u1, &col);
    return d->func[(size_t)row * d->nu + col] / d->integral;
}

float distribution2d_pdf(const distribution2d_t *d, float u, float v) {
    if (!(d->integral > 0.0f)) return 0.0f;
    int i = (int)(u * d->nu), j = (int)(v * d->nv);
    i = i < 0 ? 0 : (i >= d->nu ? d->nu - 1 : i);
    j = j < 0 ? 0 : (j >= d->nv ? d->nv - 1 : j);
    return d->func[(size_t)j * d->nu + i] / d->integral;
}
