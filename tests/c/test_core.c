/* Native tests of the core's pure functions: sampling warps, the frame, the
 * RNG, ray-triangle intersection and spawn offsets, the BVH against brute
 * force, the BSDFs, textures, the 2D distribution and the environment.
 *
 * Plain C11, no framework. Built by tests/c/run.sh against every core .c
 * file except module.c (which needs Python), with ASan and UBSan. Every test
 * is deterministic (a fixed-seed generator of its own, not the core's RNG)
 * and the whole program runs in well under 5 s.
 *
 * The last line of output is "N passed, M failed" (read by CI); the exit
 * status is non-zero if anything failed. */
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bsdf.h"
#include "bvh.h"
#include "environment.h"
#include "intersect.h"
#include "kmath.h"
#include "lights.h"
#include "rng.h"
#include "sampling.h"
#include "texture.h"

/* ---- The harness ---------------------------------------------------------- */

static int g_passed, g_failed;
static const char *g_test = "";

#define CHECK(cond) CHECKF(cond, "%s", "")
#define CHECKF(cond, ...)                                                          \
    do {                                                                           \
        if (cond) {                                                                \
            g_passed++;                                                            \
        } else {                                                                   \
            g_failed++;                                                            \
            fprintf(stderr, "FAIL %s:%d [%s] %s: ", __FILE__, __LINE__, g_test, #cond); \
            fprintf(stderr, __VA_ARGS__);                                          \
            fputc('\n', stderr);                                                   \
        }                                                                          \
    } while (0)

#define CLOSE(a, b, tol) (fabs((double)(a) - (double)(b)) <= (tol))
#define RCLOSE(a, b, rtol) (fabs((double)(a) - (double)(b)) <= (rtol) * fmax(fabs((double)(a)), fabs((double)(b))) + 1e-30)

/* The tests' own generator (splitmix64), independent of the code under test. */
typedef struct { uint64_t s; } trng;
static uint64_t trng_u64(trng *r) {
    uint64_t z = (r->s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}
/* Uniform float in [0, 1). */
static float trng_f(trng *r) { return (float)(trng_u64(r) >> 40) * (1.0f / 16777216.0f); }
static float trng_range(trng *r, float lo, float hi) { return lo + (hi - lo) * trng_f(r); }
static vec3 trng_sphere(trng *r) {
    float z = 1.0f - 2.0f * trng_f(r), phi = 2.0f * K_PI * trng_f(r);
    float s = sqrtf(fmaxf(0.0f, 1.0f - z * z));
    return v3(s * cosf(phi), s * sinf(phi), z);
}
static vec3 trng_hemisphere(trng *r) {
    vec3 d = trng_sphere(r);
    return v3(d.x, d.y, fabsf(d.z));
}

static double corr(const double *a, const double *b, int n) {
    double ma = 0, mb = 0;
    for (int i = 0; i < n; i++) { ma += a[i]; mb += b[i]; }
    ma /= n; mb /= n;
    double sab = 0, saa = 0, sbb = 0;
    for (int i = 0; i < n; i++) {
        sab += (a[i] - ma) * (b[i] - mb);
        saa += (a[i] - ma) * (a[i] - ma);
        sbb += (b[i] - mb) * (b[i] - mb);
    }
    return sab / sqrt(saa * sbb);
}

/* ---- Sampling warps --------------------------------------------------------- */

static void test_cosine_hemisphere(void) {
    g_test = "cosine_hemisphere";
    trng r = {1};
    const int n = 200000;
    int bad = 0;
    double est = 0.0, norm = 0.0;
    for (int i = 0; i < n; i++) {
        vec3 w = sample_cosine_hemisphere(trng_f(&r), trng_f(&r));
        if (!(w.z >= 0.0f) || !CLOSE(vlen(w), 1.0, 1e-5)) bad++;
        /* E[g / pdf] = int g: g = cos^2, int over the hemisphere = 2 pi / 3. */
        float p = pdf_cosine_hemisphere(w.z);
        if (p > 0.0f) est += (double)w.z * w.z / p;
        /* int pdf dw = 1, by uniform sphere sampling: E[pdf * 4 pi]. */
        norm += pdf_cosine_hemisphere(trng_sphere(&r).z) * 4.0 * K_PI;
    }
    CHECKF(bad == 0, "%d samples off the hemisphere", bad);
    CHECKF(CLOSE(est / n, 2.0 * K_PI / 3.0, 0.01), "E[cos^2/pdf] = %g", est / n);
    CHECKF(CLOSE(norm / n, 1.0, 0.01), "int pdf = %g", norm / n);
    CHECK(pdf_cosine_hemisphere(-0.5f) == 0.0f);
    CHECK(pdf_cosine_hemisphere(0.0f) == 0.0f);
}

static void test_uniform_cone(void) {
    g_test = "uniform_cone";
    trng r = {2};
    const float cos_maxes[] = {0.0f, 0.5f, 0.9f, 0.999f};
    for (int c = 0; c < 4; c++) {
        float cm = cos_maxes[c];
        const int n = 100000;
        int bad = 0;
        double mean_z = 0.0, norm = 0.0;
        double pdf = 1.0 / (2.0 * K_PI * (1.0 - cm));
        for (int i = 0; i < n; i++) {
            vec3 w = sample_uniform_cone(trng_f(&r), trng_f(&r), cm);
            if (!(w.z >= cm - 1e-6f) || !CLOSE(vlen(w), 1.0, 1e-5)) bad++;
            mean_z += w.z;
            /* int pdf dw over the cone = 1, by uniform sphere sampling. */
            if (trng_sphere(&r).z >= cm) norm += pdf * 4.0 * K_PI;
        }
        CHECKF(bad == 0, "cos_max %g: %d samples outside the cone", cm, bad);
        /* Uniform in solid angle: cos theta uniform on [cos_max, 1]. */
        CHECKF(CLOSE(mean_z / n, 0.5 * (1.0 + cm), 0.003), "cos_max %g: E[z] = %g", cm, mean_z / n);
        if (cm <= 0.9f) CHECKF(CLOSE(norm / n, 1.0, 0.03), "cos_max %g: int pdf = %g", cm, norm / n);
    }
}

static void test_concentric_disk(void) {
    g_test = "concentric_disk";
    /* Area preserving: a stratified grid over the square lands with equal
     * counts in equal-area polar cells (rings by r^2, 8 sectors). */
    enum { G = 512, RINGS = 4, SECT = 8 };
    int hist[RINGS][SECT] = {{0}};
    int bad = 0;
    for (int j = 0; j < G; j++)
        for (int i = 0; i < G; i++) {
            float x, y;
            sample_concentric_disk((i + 0.5f) / G, (j + 0.5f) / G, &x, &y);
            float r2 = x * x + y * y;
            if (!(r2 <= 1.0f + 1e-6f)) { bad++; continue; }
            int ring = (int)(fminf(r2, 0.999999f) * RINGS);
            float phi = atan2f(y, x);
            if (phi < 0) phi += 2.0f * K_PI;
            int s = (int)(phi / (2.0f * K_PI) * SECT);
            if (s >= SECT) s = SECT - 1;
            hist[ring][s]++;
        }
    CHECKF(bad == 0, "%d points outside the unit disk", bad);
    double expect = (double)G * G / (RINGS * SECT);
    double worst = 0.0;
    for (int a = 0; a < RINGS; a++)
        for (int s = 0; s < SECT; s++) worst = fmax(worst, fabs(hist[a][s] - expect) / expect);
    CHECKF(worst < 0.02, "worst polar-cell deviation %g", worst);
    float x, y;
    sample_concentric_disk(0.5f, 0.5f, &x, &y);
    CHECK(x == 0.0f && y == 0.0f);
    sample_concentric_disk(0.0f, 0.0f, &x, &y);
    CHECK(CLOSE(x * x + y * y, 1.0, 1e-5));
}

static void test_uniform_triangle(void) {
    g_test = "uniform_triangle";
    trng r = {3};
    const int n = 200000;
    int bad = 0;
    double m1 = 0, m2 = 0, m11 = 0, m12 = 0;
    for (int i = 0; i < n; i++) {
        float b1, b2;
        sample_uniform_triangle(trng_f(&r), trng_f(&r), &b1, &b2);
        if (!(b1 >= 0.0f && b2 >= 0.0f && b1 + b2 <= 1.0f + 1e-6f)) bad++;
        m1 += b1; m2 += b2; m11 += (double)b1 * b1; m12 += (double)b1 * b2;
    }
    CHECKF(bad == 0, "%d barycentrics outside the triangle", bad);
    /* Moments of the uniform distribution on the standard simplex. */
    CHECKF(CLOSE(m1 / n, 1.0 / 3.0, 0.003), "E[b1] = %g", m1 / n);
    CHECKF(CLOSE(m2 / n, 1.0 / 3.0, 0.003), "E[b2] = %g", m2 / n);
    CHECKF(CLOSE(m11 / n, 1.0 / 6.0, 0.003), "E[b1^2] = %g", m11 / n);
    CHECKF(CLOSE(m12 / n, 1.0 / 12.0, 0.002), "E[b1 b2] = %g", m12 / n);
}

static void test_sample_discrete(void) {
    g_test = "sample_discrete";
    const float pmf[4] = {0.1f, 0.0f, 0.6f, 0.3f};
    const float cdf[4] = {0.1f, 0.1f, 0.7f, 1.0f};
    int counts[4] = {0}, bad = 0;
    const int n = 100000;
    for (int i = 0; i < n; i++) {
        float u = (i + 0.5f) / n, p, ur;
        int k = sample_discrete(cdf, pmf, 4, u, &p, &ur);
        if (k < 0 || k > 3 || p != pmf[k] || !(ur >= 0.0f && ur < 1.0f)) bad++;
        else counts[k]++;
    }
    CHECK(bad == 0);
    CHECK(counts[1] == 0);
    for (int k = 0; k < 4; k++) CHECKF(CLOSE((double)counts[k] / n, pmf[k], 1e-3), "item %d: %d", k, counts[k]);
}

/* ---- Frame ------------------------------------------------------------------ */

static int frame_ok(vec3 n, double tol) {
    frame f = frame_from_normal(n);
    vec3 c = vcross(f.t, f.b);
    return CLOSE(vdot(f.t, f.t), 1.0, tol) && CLOSE(vdot(f.b, f.b), 1.0, tol) &&
           CLOSE(vdot(f.t, f.b), 0.0, tol) && CLOSE(vdot(f.t, n), 0.0, tol) &&
           CLOSE(vdot(f.b, n), 0.0, tol) && CLOSE(c.x, n.x, tol) && CLOSE(c.y, n.y, tol) &&
           CLOSE(c.z, n.z, tol) && visfinite(f.t) && visfinite(f.b);
}

static void test_frame(void) {
    g_test = "frame_from_normal";
    trng r = {4};
    int bad = 0;
    for (int i = 0; i < 100000; i++)
        if (!frame_ok(trng_sphere(&r), 1e-5)) bad++;
    CHECKF(bad == 0, "%d random normals give a bad frame", bad);
    CHECK(frame_ok(v3(0, 0, 1), 1e-6));
    CHECK(frame_ok(v3(0, 0, -1), 1e-6));
    CHECK(frame_ok(v3(1, 0, 0), 1e-6));
    CHECK(frame_ok(v3(0, -1, 0), 1e-6));
    CHECK(frame_ok(v3(1, 0, -0.0f), 1e-6));
    CHECK(frame_ok(vnorm(v3(1e-4f, -1e-4f, -1.0f)), 1e-5));
    CHECK(frame_ok(vnorm(v3(-3e-7f, 2e-7f, 1.0f)), 1e-5));
    /* Round trip through the frame. */
    frame f = frame_from_normal(vnorm(v3(0.3f, -0.5f, 0.8f)));
    vec3 v = v3(0.1f, 0.7f, -0.2f), back = frame_to_local(&f, frame_to_world(&f, v));
    CHECK(CLOSE(back.x, v.x, 1e-6) && CLOSE(back.y, v.y, 1e-6) && CLOSE(back.z, v.z, 1e-6));
}

/* ---- RNG -------------------------------------------------------------------- */

static void test_rng(void) {
    g_test = "rng";
    int bad = 0;
    double sum = 0.0;
    const int n = 1000000;
    rng_t g = rng_for_sample(7, 3, 5, 0);
    static double lag_a[100000], lag_b[100000];
    float prev = rng_next(&g);
    for (int i = 0; i < n; i++) {
        float x = rng_next(&g);
        if (!(x >= 0.0f && x < 1.0f)) bad++;
        sum += x;
        if (i < 100000) { lag_a[i] = prev; lag_b[i] = x; }
        prev = x;
    }
    CHECKF(bad == 0, "%d values outside [0, 1)", bad);
    CHECKF(CLOSE(sum / n, 0.5, 0.002), "stream mean %g", sum / n);
    CHECKF(fabs(corr(lag_a, lag_b, 100000)) < 0.01, "lag-1 correlation %g", corr(lag_a, lag_b, 100000));
    /* The extreme state never yields 1.0. */
    rng_t top = {0};
    for (uint32_t s = 0; s < 200000; s++) {
        top.state = s * 2654435761u;
        float x = rng_next(&top);
        if (!(x >= 0.0f && x < 1.0f)) bad++;
    }
    CHECK(bad == 0);

    /* Across pixels, seeds and sample indices: the first number of each
     * stream has mean ~0.5 and no correlation with its neighbours'. */
    enum { W = 64, H = 64, N = W * H };
    static double s0[N], s1[N], right[N], up[N], next_sample[N];
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            int i = y * W + x;
            rng_t a = rng_for_sample(0, x, y, 0), b = rng_for_sample(1, x, y, 0);
            rng_t c = rng_for_sample(0, x + 1, y, 0), d = rng_for_sample(0, x, y + 1, 0);
            rng_t e = rng_for_sample(0, x, y, 1);
            s0[i] = rng_next(&a); s1[i] = rng_next(&b);
            right[i] = rng_next(&c); up[i] = rng_next(&d); next_sample[i] = rng_next(&e);
        }
    double m0 = 0, m1 = 0;
    for (int i = 0; i < N; i++) { m0 += s0[i]; m1 += s1[i]; }
    CHECKF(CLOSE(m0 / N, 0.5, 0.02), "mean over pixels, seed 0: %g", m0 / N);
    CHECKF(CLOSE(m1 / N, 0.5, 0.02), "mean over pixels, seed 1: %g", m1 / N);
    /* 4096 pairs: the standard error of r is 1/64; 0.06 is ~4 of them. */
    CHECKF(fabs(corr(s0, s1, N)) < 0.06, "seed 0 vs seed 1: r = %g", corr(s0, s1, N));
    CHECKF(fabs(corr(s0, right, N)) < 0.06, "pixel vs right neighbour: r = %g", corr(s0, right, N));
    CHECKF(fabs(corr(s0, up, N)) < 0.06, "pixel vs upper neighbour: r = %g", corr(s0, up, N));
    CHECKF(fabs(corr(s0, next_sample, N)) < 0.06, "sample 0 vs 1: r = %g", corr(s0, next_sample, N));
    /* Reproducible: the stream depends on (seed, pixel, sample) only. */
    rng_t a = rng_for_sample(42, 10, 20, 30), b = rng_for_sample(42, 10, 20, 30);
    int same = 1;
    for (int i = 0; i < 100; i++) same &= rng_next(&a) == rng_next(&b);
    CHECK(same);
}

/* The shuffled, scrambled Sobol' points: stratified (the first 2^k points of
 * a pixel's pair put one point in every elementary interval of area 2^-k,
 * of every shape), uniform and decorrelated across pixels and dimensions (so
 * the estimate stays unbiased), and a function of (pixel, index, dim) only. */
static void test_sobol_burley(void) {
    g_test = "sobol_burley";
    int bad_net = 0, bad_1d = 0, bad_range = 0;
    for (uint32_t px = 0; px < 8; px++)
        for (uint32_t dim = 0; dim < 12; dim++) {
            uint32_t pixel = sobol_pixel_seed(3, px, 7 * px + 1);
            for (int k = 0; k <= 10; k++) {
                uint32_t n = 1u << k;
                static unsigned char cell[1024];
                static unsigned char cell1[1024];
                for (int a = 0; a <= k; a++) {
                    memset(cell, 0, n);
                    memset(cell1, 0, n);
                    for (uint32_t i = 0; i < n; i++) {
                        float u, v;
                        sobol_burley_2d(pixel, i, dim, &u, &v);
                        if (!(u >= 0.0f && u < 1.0f && v >= 0.0f && v < 1.0f)) bad_range++;
                        uint32_t cx = (uint32_t)(u * (float)(1u << a)), cy = (uint32_t)(v * (float)(1u << (k - a)));
                        cell[(cx << (k - a)) | cy]++;
                        if (a == 0) cell1[(uint32_t)(sobol_burley_1d(pixel, i, dim) * (float)n)]++;
                    }
                    for (uint32_t c = 0; c < n; c++) {
                        bad_net += cell[c] != 1;
                        if (a == 0) bad_1d += cell1[c] != 1;
                    }
                }
            }
        }
    CHECKF(bad_range == 0, "%d points outside [0, 1)^2", bad_range);
    CHECKF(bad_net == 0, "%d elementary intervals without exactly one point", bad_net);
    CHECKF(bad_1d == 0, "%d 1D strata without exactly one point", bad_1d);
    /* A later block of samples is a net too: samples 2^k .. 2^(k+1)-1. */
    int bad_block = 0;
    for (uint32_t dim = 0; dim < 4; dim++) {
        unsigned char cell[256] = {0};
        for (uint32_t i = 256; i < 512; i++) {
            float u, v;
            sobol_burley_2d(sobol_pixel_seed(0, 5, 9), i, dim, &u, &v);
            cell[((uint32_t)(u * 16.0f) << 4) | (uint32_t)(v * 16.0f)]++;
        }
        for (int c = 0; c < 256; c++) bad_block += cell[c] != 1;
    }
    CHECKF(bad_block == 0, "%d empty or doubled 1/16 x 1/16 cells in samples 256-511", bad_block);

    /* One sample index across 4096 pixels: uniform in each coordinate (the
     * scramble randomises the point) and uncorrelated between coordinates,
     * dimensions and neighbouring pixels. */
    enum { W = 64, H = 64, N = W * H };
    static double u0[N], v0[N], u1[N], right[N];
    int hist[16] = {0};
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            int i = y * W + x;
            float a, b, c, d, e, f;
            sobol_burley_2d(sobol_pixel_seed(1, x, y), 5, 2, &a, &b);
            sobol_burley_2d(sobol_pixel_seed(1, x, y), 5, 3, &c, &d);
            sobol_burley_2d(sobol_pixel_seed(1, x + 1, y), 5, 2, &e, &f);
            u0[i] = a; v0[i] = b; u1[i] = c; right[i] = e;
            hist[(int)(a * 4.0f) * 4 + (int)(b * 4.0f)]++;
        }
    double m = 0.0, chi2 = 0.0;
    for (int i = 0; i < N; i++) m += u0[i];
    for (int c = 0; c < 16; c++) chi2 += (hist[c] - N / 16.0) * (hist[c] - N / 16.0) / (N / 16.0);
    /* sigma of the mean: 1/sqrt(12 N) = 0.0045; 15 degrees of freedom: p = 1e-4 at 42.6. */
    CHECKF(fabs(m / N - 0.5) < 0.02, "mean over pixels %g", m / N);
    CHECKF(chi2 < 42.6, "4x4 chi2 over pixels %g", chi2);
    CHECKF(fabs(corr(u0, v0, N)) < 0.06, "u vs v: r = %g", corr(u0, v0, N));
    CHECKF(fabs(corr(u0, u1, N)) < 0.06, "dim 2 vs dim 3: r = %g", corr(u0, u1, N));
    CHECKF(fabs(corr(u0, right, N)) < 0.06, "pixel vs right neighbour: r = %g", corr(u0, right, N));

    /* A function of (pixel, index, dimension) only. */
    float a, b, c, d;
    sobol_burley_2d(sobol_pixel_seed(42, 10, 20), 30, 7, &a, &b);
    sobol_burley_2d(sobol_pixel_seed(42, 10, 20), 30, 7, &c, &d);
    CHECK(a == c && b == d);
    sampler_t s = {sobol_pixel_seed(42, 10, 20), 30, 8, rng_for_sample(42, 10, 20, 30)};
    float e = sampler_1d(&s, 30, 7);
    CHECK(e == sobol_burley_1d(s.pixel, 30, 7));
    /* Past its Sobol' dimensions the sampler is the PCG stream. */
    rng_t g = rng_for_sample(42, 10, 20, 30);
    CHECK(sampler_1d(&s, 30, 8) == rng_next(&g));
}

/* ---- Ray-triangle intersection ---------------------------------------------- */

static void test_intersect_triangle(void) {
    g_test = "intersect_triangle";
    const float tri[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    float t, b[3];
    ray_t r = ray_make(v3(0.25f, 0.25f, 1.0f), v3(0, 0, -1));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 1);
    CHECKF(CLOSE(t, 1.0, 1e-6), "t = %g", t);
    CHECKF(CLOSE(b[0], 0.5, 1e-6) && CLOSE(b[1], 0.25, 1e-6) && CLOSE(b[2], 0.25, 1e-6),
           "b = %g %g %g", b[0], b[1], b[2]);
    /* From below (back face) hits too: no culling. */
    r = ray_make(v3(0.25f, 0.25f, -2.0f), v3(0, 0, 1));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 1 && CLOSE(t, 2.0, 1e-6));
    /* Outside the triangle. */
    r = ray_make(v3(0.75f, 0.75f, 1.0f), v3(0, 0, -1));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 0);
    r = ray_make(v3(-0.1f, 0.5f, 1.0f), v3(0, 0, -1));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 0);
    /* Behind the origin. */
    r = ray_make(v3(0.25f, 0.25f, -1.0f), v3(0, 0, -1));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 0);
    /* Beyond tmax, and just inside it. */
    r = ray_make(v3(0.25f, 0.25f, 1.0f), v3(0, 0, -1));
    CHECK(intersect_triangle(&r, tri, 0.5f, &t, b) == 0);
    CHECK(intersect_triangle(&r, tri, 1.001f, &t, b) == 1);
    /* Parallel to the plane, in it and above it. */
    r = ray_make(v3(-1.0f, 0.25f, 0.0f), v3(1, 0, 0));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 0);
    r = ray_make(v3(-1.0f, 0.25f, 0.5f), v3(1, 0, 0));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 0);
    /* Origin on the triangle: t = 0 is not a hit. */
    r = ray_make(v3(0.25f, 0.25f, 0.0f), v3(0, 0, 1));
    CHECK(intersect_triangle(&r, tri, INFINITY, &t, b) == 0);
    /* A degenerate (zero-area) triangle is never hit. */
    const float line[9] = {0, 0, 0, 1, 1, 0, 2, 2, 0};
    r = ray_make(v3(1.0f, 1.0f, 1.0f), v3(0, 0, -1));
    CHECK(intersect_triangle(&r, line, INFINITY, &t, b) == 0);

    /* Random hits: t in (0, tmax), barycentrics sum to 1 and reproduce the point. */
    trng g = {5};
    int bad = 0, hits = 0;
    for (int i = 0; i < 20000; i++) {
        float v[9];
        for (int k = 0; k < 9; k++) v[k] = trng_range(&g, -1, 1);
        vec3 p0 = v3(v[0], v[1], v[2]), p1 = v3(v[3], v[4], v[5]), p2 = v3(v[6], v[7], v[8]);
        float b1, b2;
        sample_uniform_triangle(trng_f(&g), trng_f(&g), &b1, &b2);
        vec3 target = vadd(vadd(vscale(p0, 1 - b1 - b2), vscale(p1, b1)), vscale(p2, b2));
        vec3 o = vadd(target, vscale(trng_sphere(&g), trng_range(&g, 0.1f, 3.0f)));
        vec3 d = vnorm(vsub(target, o));
        float tmax = trng_range(&g, 0.05f, 4.0f);
        r = ray_make(o, d);
        if (intersect_triangle(&r, v, tmax, &t, b)) {
            hits++;
            vec3 p = vadd(vadd(vscale(p0, b[0]), vscale(p1, b[1])), vscale(p2, b[2]));
            vec3 q = vmadd(o, d, t);
            if (!(t > 0.0f && t < tmax) || !CLOSE(b[0] + b[1] + b[2], 1.0, 1e-4) ||
                b[0] < -1e-6f || b[1] < -1e-6f || b[2] < -1e-6f || vlen(vsub(p, q)) > 1e-3f)
                bad++;
        }
    }
    CHECKF(bad == 0, "%d of %d hits out of range", bad, hits);
    CHECK(hits > 5000);
}

static int crosses_edge(vec3 d, vec3 a0, vec3 a1, vec3 c0, vec3 c1) {
    double e[3] = {(double)a1.x - a0.x, (double)a1.y - a0.y, (double)a1.z - a0.z};
    double n[3] = {d.y * e[2] - d.z * e[1], d.z * e[0] - d.x * e[2], d.x * e[1] - d.y * e[0]};
    double nl = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    double s0 = n[0] * ((double)c0.x - a0.x) + n[1] * ((double)c0.y - a0.y) + n[2] * ((double)c0.z - a0.z);
    double s1 = n[0] * ((double)c1.x - a0.x) + n[1] * ((double)c1.y - a0.y) + n[2] * ((double)c1.z - a0.z);
    return s0 * s1 < 0.0 && fmin(fabs(s0), fabs(s1)) > 1e-3 * nl;
}

/* Rays through the shared edge of two triangles, and through the shared
 * vertex of a closed fan, hit at least one of them. */
static void test_watertight(void) {
    g_test = "watertight";
    trng g = {6};
    int misses = 0, total = 0;
    for (int i = 0; i < 20000; i++) {
        /* A random non-planar quad split along a0-a1. */
        vec3 a0 = v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), trng_range(&g, -0.2f, 0.2f));
        vec3 a1 = v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), trng_range(&g, -0.2f, 0.2f));
        vec3 mid = vscale(vadd(a0, a1), 0.5f);
        vec3 e = vsub(a1, a0);
        vec3 side = vnorm(vcross(e, v3(0, 0, 1)));
        vec3 c0 = vadd(vadd(mid, vscale(side, 0.7f)), v3(0, 0, trng_range(&g, -0.3f, 0.3f)));
        vec3 c1 = vadd(vsub(mid, vscale(side, 0.7f)), v3(0, 0, trng_range(&g, -0.3f, 0.3f)));
        float t0[9] = {a0.x, a0.y, a0.z, a1.x, a1.y, a1.z, c0.x, c0.y, c0.z};
        float t1[9] = {a1.x, a1.y, a1.z, a0.x, a0.y, a0.z, c1.x, c1.y, c1.z};
        /* A point on the edge (rounded to float, as it would be), seen from above. */
        float s = trng_range(&g, 0.01f, 0.99f);
        vec3 p = vmadd(a0, e, s);
        vec3 o = vadd(p, vscale(v3(trng_range(&g, -0.5f, 0.5f), trng_range(&g, -0.5f, 0.5f), 1.0f),
                                trng_range(&g, 0.5f, 5.0f)));
        ray_t r = ray_make(o, vnorm(vsub(p, o)));
        float t, b[3];
        int h = intersect_triangle(&r, t0, INFINITY, &t, b) | intersect_triangle(&r, t1, INFINITY, &t, b);
        /* Axis-aligned rays through the edge too (zero direction components). */
        ray_t ra = ray_make(v3(p.x, p.y, p.z + 2.0f), v3(0, 0, -1));
        int ha = intersect_triangle(&ra, t0, INFINITY, &t, b) | intersect_triangle(&ra, t1, INFINITY, &t, b);
        /* Count only rays that cross the surface there, i.e. see c0 and c1
         * on opposite sides of the edge: past a fold a ray may just graze it. */
        if (crosses_edge(r.d, a0, a1, c0, c1)) { misses += !h; total++; }
        if (crosses_edge(ra.d, a0, a1, c0, c1)) { misses += !ha; total++; }
    }
    /* Exactly representable shared edges: the diagonal of the unit square. */
    const float q0[9] = {0, 0, 0, 1, 0, 0, 1, 1, 0}, q1[9] = {0, 0, 0, 1, 1, 0, 0, 1, 0};
    for (int i = 1; i < 4096; i++) {
        float s = i / 4096.0f;
        ray_t r = ray_make(v3(s, s, 1.0f), v3(0, 0, -1));
        float t, b[3];
        misses += !(intersect_triangle(&r, q0, INFINITY, &t, b) | intersect_triangle(&r, q1, INFINITY, &t, b));
        r = ray_make(v3(s + 0.5f, s - 0.5f, 3.0f), vnorm(v3(-0.5f, 0.5f, -3.0f)));
        misses += !(intersect_triangle(&r, q0, INFINITY, &t, b) | intersect_triangle(&r, q1, INFINITY, &t, b));
        total += 2;
    }
    CHECKF(misses == 0, "%d of %d rays through shared edges missed both triangles", misses, total);
    CHECK(total > 40000);

    /* A closed fan of 7 triangles around a raised apex: rays from above
     * through the apex hit at least one. */
    int vmiss = 0, vtotal = 0;
    for (int i = 0; i < 5000; i++) {
        enum { K = 7 };
        vec3 apex = v3(trng_range(&g, -2, 2), trng_range(&g, -2, 2), trng_range(&g, -2, 2));
        float ring[K][3];
        float phase = trng_range(&g, 0, 1);
        for (int k = 0; k < K; k++) {
            float phi = 2.0f * K_PI * (k + phase + trng_range(&g, -0.3f, 0.3f)) / K;
            float rad = trng_range(&g, 0.5f, 1.5f);
            ring[k][0] = apex.x + rad * cosf(phi);
            ring[k][1] = apex.y + rad * sinf(phi);
            ring[k][2] = apex.z - trng_range(&g, 0.0f, 0.3f);
        }
        vec3 dir = trng_hemisphere(&g);
        if (dir.z < 0.7f) dir = vnorm(v3(dir.x * 0.3f, dir.y * 0.3f, 1.0f));
        vec3 o = vmadd(apex, dir, trng_range(&g, 0.5f, 10.0f));
        ray_t r = ray_make(o, vnorm(vsub(apex, o)));
        int h = 0;
        for (int k = 0; k < K; k++) {
            const float *a = ring[k], *c = ring[(k + 1) % K];
            float tri[9] = {apex.x, apex.y, apex.z, a[0], a[1], a[2], c[0], c[1], c[2]};
            float t, b[3];
            h |= intersect_triangle(&r, tri, INFINITY, &t, b);
        }
        vmiss += !h;
        vtotal++;
    }
    CHECKF(vmiss == 0, "%d of %d rays through a shared vertex missed every triangle", vmiss, vtotal);
}

/* ---- Spawn offsets ---------------------------------------------------------- */

static void test_offset_ray_origin(void) {
    g_test = "offset_ray_origin";
    trng g = {7};
    for (int e = -6; e <= 6; e++) {
        double scale = pow(10.0, e);
        int wrong_side = 0, self_hits = 0, tried = 0;
        for (int i = 0; i < 2000; i++) {
            /* A triangle of size ~scale somewhere within a few scales of the origin. */
            vec3 c = vscale(v3(trng_range(&g, -3, 3), trng_range(&g, -3, 3), trng_range(&g, -3, 3)), (float)scale);
            float v[9];
            for (int k = 0; k < 9; k++) v[k] = vget(c, k % 3) + (float)scale * trng_range(&g, -1, 1);
            vec3 p0 = v3(v[0], v[1], v[2]), p1 = v3(v[3], v[4], v[5]), p2 = v3(v[6], v[7], v[8]);
            vec3 cr = vcross(vsub(p1, p0), vsub(p2, p0));
            if (!(vlen(cr) > 1e-3f * (float)(scale * scale))) continue;  /* too thin */
            /* Hit it as the integrator does and offset as it does. */
            float b1, b2;
            sample_uniform_triangle(trng_f(&g), trng_f(&g), &b1, &b2);
            vec3 target = vadd(vadd(vscale(p0, 1 - b1 - b2), vscale(p1, b1)), vscale(p2, b2));
            vec3 o = vadd(target, vscale(trng_sphere(&g), (float)scale * trng_range(&g, 0.5f, 4.0f)));
            ray_t r = ray_make(o, vnorm(vsub(target, o)));
            float t, b[3];
            if (!intersect_triangle(&r, v, INFINITY, &t, b)) continue;
            vec3 p = vadd(vadd(vscale(p0, b[0]), vscale(p1, b[1])), vscale(p2, b[2]));
            vec3 abs_sum = vadd(vadd(vscale(v3(fabsf(p0.x), fabsf(p0.y), fabsf(p0.z)), fabsf(b[0])),
                                     vscale(v3(fabsf(p1.x), fabsf(p1.y), fabsf(p1.z)), fabsf(b[1]))),
                                vscale(v3(fabsf(p2.x), fabsf(p2.y), fabsf(p2.z)), fabsf(b[2])));
            vec3 p_err = vscale(abs_sum, gamma_n(7));
            vec3 ng = vnorm(cr);
            vec3 w = trng_sphere(&g);
            float wn = vdot(w, ng);
            if (fabsf(wn) < 1e-3f) continue;
            vec3 po = offset_ray_origin(p, p_err, ng, w);
            tried++;
            /* Side of the plane, in double from the exact float vertices. */
            double e1[3] = {(double)p1.x - p0.x, (double)p1.y - p0.y, (double)p1.z - p0.z};
            double e2[3] = {(double)p2.x - p0.x, (double)p2.y - p0.y, (double)p2.z - p0.z};
            double nd[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]};
            double dist = ((double)po.x - p0.x) * nd[0] + ((double)po.y - p0.y) * nd[1] + ((double)po.z - p0.z) * nd[2];
            if (!(wn > 0 ? dist > 0.0 : dist < 0.0)) wrong_side++;
            /* And the spawned ray does not hit its own triangle. */
            ray_t s = ray_make(po, w);
            if (intersect_triangle(&s, v, INFINITY, &t, b)) self_hits++;
        }
        CHECKF(tried > 1000, "scale 1e%d: only %d trials", e, tried);
        CHECKF(wrong_side == 0, "scale 1e%d: %d of %d offsets on the wrong side", e, wrong_side, tried);
        CHECKF(self_hits == 0, "scale 1e%d: %d of %d spawned rays hit their own triangle", e, self_hits, tried);
    }
    /* No error bound, zero offset: the point only moves by nothing. */
    vec3 p = v3(1, 2, 3);
    vec3 po = offset_ray_origin(p, v3(0, 0, 0), v3(0, 0, 1), v3(0, 0, 1));
    CHECK(po.x == p.x && po.y == p.y && po.z == p.z);
}

/* A hit close to the origin on a large triangle. The float test's bound on
 * t grows with the triangle's size (the edge functions' rounding), not with
 * the distance: ~1e-5 for a 4 x 4 Cornell wall at coordinates ~2. Rejecting
 * every hit within it let rays from 4.5e-5 off the wall through it (0.2% of
 * them, 20% from 1e-5; Embree hits them all): such hits are decided in
 * double. Spawned rays must still never find their own surface. */
static void test_hits_near_the_origin(void) {
    g_test = "hits_near_the_origin";
    const float w0[9] = {2, -2, -1, 2, 2, -1, 2, 2, 3};
    const float w1[9] = {2, -2, -1, 2, 2, 3, 2, -2, 3};
    trng g = {77};
    const float dists[] = {1e-3f, 1e-4f, 4.5e-5f, 1e-5f, 1e-6f, 1e-7f};
    for (int di = 0; di < 6; di++) {
        int miss = 0, n = 0;
        for (int i = 0; i < 20000; i++) {
            vec3 o = v3(2.0f - dists[di] * (1.0f + trng_f(&g)), trng_range(&g, -1.9f, 1.9f), trng_range(&g, -0.9f, 2.9f));
            vec3 d = vnorm(v3(trng_range(&g, 0.02f, 1.0f), trng_range(&g, -1, 1), trng_range(&g, -1, 1)));
            vec3 p = vadd(o, vscale(d, (2.0f - o.x) / d.x));
            if (!(p.y > -1.99f && p.y < 1.99f && p.z > -0.99f && p.z < 2.99f)) continue;
            ray_t r = ray_make(o, d);
            float t, b[3];
            n++;
            miss += !(intersect_triangle(&r, w0, INFINITY, &t, b) || intersect_triangle(&r, w1, INFINITY, &t, b));
        }
        CHECKF(miss == 0 && n > 10000, "%d of %d rays from %g off a 4 x 4 wall miss it", miss, n, dists[di]);
    }
    /* Rays spawned off the wall (either side, any direction away from it). */
    int self = 0;
    for (int i = 0; i < 20000; i++) {
        vec3 p = v3(2.0f, trng_range(&g, -1.9f, 1.9f), trng_range(&g, -0.9f, 2.9f));
        vec3 p_error = vscale(v3(2.0f, fabsf(p.y), fabsf(p.z)), gamma_n(7));
        vec3 ng = v3(-1, 0, 0);
        vec3 w = trng_sphere(&g);
        if (fabsf(w.x) < 1e-3f) continue;
        ray_t r = ray_make(offset_ray_origin(p, p_error, ng, w), w);
        float t, b[3];
        self += intersect_triangle(&r, w0, INFINITY, &t, b) || intersect_triangle(&r, w1, INFINITY, &t, b);
    }
    CHECKF(self == 0, "%d spawned rays hit their own wall", self);
}

/* ---- BVH -------------------------------------------------------------------- */

/* Closest hit by testing every triangle (in the BVH's leaf order). */
static int brute_closest(const bvh_t *bvh, const ray_t *r, float tmax, float *t_out, int *prim) {
    *t_out = tmax;
    *prim = -1;
    for (int k = 0; k < bvh->tri_count; k++) {
        float t, b[3];
        if (intersect_triangle(r, bvh->tri_verts + 9 * (size_t)k, tmax, &t, b) && t < *t_out) {
            *t_out = t;
            *prim = k;
        }
    }
    return *prim >= 0;
}

static float brute_t(const bvh_t *bvh, const ray_t *r, int k) {
    float t, b[3];
    return intersect_triangle(r, bvh->tri_verts + 9 * (size_t)k, INFINITY, &t, b) ? t : INFINITY;
}

/* Whether box (lo, hi) of slot k in rows b holds the point. */
/* A 4- or 8-wide tree's node i: its rows of bounds (6 of w floats), children, counts. */
static int tree_width(const bvh_t *bvh) { return bvh->width == 8 ? 8 : 4; }
static const void *tree_nodes(const bvh_t *bvh) { return bvh->width == 8 ? (const void *)bvh->nodes8 : (const void *)bvh->nodes; }
static const float *node_rows(const bvh_t *bvh, int i) {
    return bvh->width == 8 ? &bvh->nodes8[i].bounds[0][0] : &bvh->nodes[i].bounds[0][0];
}
static const int32_t *node_child(const bvh_t *bvh, int i) { return bvh->width == 8 ? bvh->nodes8[i].child : bvh->nodes[i].child; }
static const int32_t *node_count(const bvh_t *bvh, int i) { return bvh->width == 8 ? bvh->nodes8[i].count : bvh->nodes[i].count; }

static int slot_holds(const float *b, int w, int k, const float *p) {
    return p[0] >= b[k] && p[1] >= b[w + k] && p[2] >= b[2 * w + k] && p[0] <= b[3 * w + k] && p[1] <= b[4 * w + k] &&
           p[2] <= b[5 * w + k];
}

/* The wide tree's structure (8-wide from BVH8_MIN_TRIS triangles, leaves
 * of up to 7, else 4-wide, leaves of up to 4): 64-byte aligned nodes; each used slot's box
 * holds its leaf's triangles or its node's used slots' boxes; every node
 * but the root is the child of exactly one slot, after its parent, and has
 * at least two used slots; empty slots are empty boxes of 0 triangles;
 * every triangle is in exactly one leaf; the root box holds every triangle;
 * depth is the deepest node's level. Returns the number of problems. */
static int bvh_structure_bad(const bvh_t *bvh) {
    int nt = bvh->tri_count, nn = bvh->node_count, bad = 0;
    if (nt == 0) return nn != 0 || bvh->nodes != NULL || bvh->nodes8 != NULL;
    const int w = tree_width(bvh);
    bad += bvh->width != (nt >= BVH8_MIN_TRIS ? 8 : 4) || (w == 8 ? bvh->nodes != NULL : bvh->nodes8 != NULL);
    bad += !(nn >= 1 && nn <= nt) || ((uintptr_t)tree_nodes(bvh)) % 64 != 0 || sizeof(bvh4_node) != 128 ||
           sizeof(bvh8_node) != 256;
    int *in_leaf = calloc((size_t)nt, sizeof(int)), *refs = calloc((size_t)nn, sizeof(int)),
        *level = calloc((size_t)nn, sizeof(int));
    level[0] = 1;
    int deepest = 1;
    for (int i = 0; i < nn; i++) {
        const float *nb = node_rows(bvh, i);
        const int32_t *child = node_child(bvh, i), *count = node_count(bvh, i);
        int used = 0;
        for (int k = 0; k < w; k++) {
            int c = child[k], m = count[k];
            if (m < 0) {
                used++;
                if (c <= i || c >= nn) { bad++; continue; }
                refs[c]++;
                level[c] = level[i] + 1;
                deepest = level[c] > deepest ? level[c] : deepest;
                const float *cb = node_rows(bvh, c);
                const int32_t *cc = node_count(bvh, c);
                for (int j = 0; j < w; j++) {
                    if (cc[j] == 0) continue;
                    const float lo[3] = {cb[j], cb[w + j], cb[2 * w + j]};
                    const float hi[3] = {cb[3 * w + j], cb[4 * w + j], cb[5 * w + j]};
                    bad += !slot_holds(nb, w, k, lo) || !slot_holds(nb, w, k, hi);
                }
            } else if (m == 0) {
                for (int a = 0; a < 3; a++) bad += nb[a * w + k] != INFINITY || nb[(3 + a) * w + k] != -INFINITY;
            } else {
                used++;
                bad += m > 8;  /* BVH_MAX_LEAF, the median splits' leaves past the SAH's depth */
                for (int t = c; t < c + m; t++) {
                    if (t < 0 || t >= nt) { bad++; continue; }
                    in_leaf[t]++;
                    for (int v = 0; v < 3; v++) bad += !slot_holds(nb, w, k, bvh->tri_verts + 9 * t + 3 * v);
                }
            }
        }
        bad += used < (i == 0 ? 1 : 2);
    }
    bad += refs[0] != 0;
    for (int i = 1; i < nn; i++) bad += refs[i] != 1;
    for (int t = 0; t < nt; t++) {
        bad += in_leaf[t] != 1;
        for (int v = 0; v < 3; v++) {
            const float *p = bvh->tri_verts + 9 * t + 3 * v;
            for (int a = 0; a < 3; a++) bad += p[a] < bvh->bmin[a] || p[a] > bvh->bmax[a];
        }
    }
    bad += bvh->depth != deepest || deepest > BVH4_MAX_DEPTH;
    free(in_leaf); free(refs); free(level);
    return bad;
}

static ray_t random_ray(trng *g) {
    vec3 o = v3(trng_range(g, -2, 2), trng_range(g, -2, 2), trng_range(g, -2, 2));
    vec3 d = trng_sphere(g);
    switch (trng_u64(g) % 8) {  /* some axis-aligned and in-plane directions */
    case 0: d = v3(0, 0, (trng_u64(g) & 1) ? 1.0f : -1.0f); break;
    case 1: d = v3((trng_u64(g) & 1) ? 1.0f : -1.0f, 0, 0); break;
    case 2: d = vnorm(v3(d.x, d.y, 0)); break;
    default: break;
    }
    return ray_make(o, d);
}

static void test_bvh_vs_brute(void) {
    g_test = "bvh_vs_brute_force";
    trng g = {8};
    const int nt = 1000, nr = 10000;
    float *verts = malloc(sizeof(float) * 9 * nt);
    for (int i = 0; i < nt; i++) {
        /* Mostly small triangles in a cube, a few large ones across it. */
        float size = (i % 50 == 0) ? 1.5f : 0.15f;
        vec3 c = v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), trng_range(&g, -1, 1));
        for (int k = 0; k < 9; k++) verts[9 * i + k] = vget(c, k % 3) + size * trng_range(&g, -1, 1);
    }
    bvh_t bvh;
    CHECK(bvh_build(&bvh, verts, nt) == 0);
    CHECK(bvh.tri_count == nt && bvh.node_count > 0);
    /* tri_index is a permutation and tri_verts the permuted input. */
    char *seen = calloc(nt, 1);
    int perm_bad = 0;
    for (int k = 0; k < nt; k++) {
        int j = bvh.tri_index[k];
        if (j < 0 || j >= nt || seen[j]) { perm_bad++; continue; }
        seen[j] = 1;
        if (memcmp(bvh.tri_verts + 9 * k, verts + 9 * j, 9 * sizeof(float)) != 0) perm_bad++;
    }
    CHECK(perm_bad == 0);
    free(seen);
    CHECK(bvh_structure_bad(&bvh) == 0);

    int closest_bad = 0, occl_bad = 0, hits = 0;
    for (int i = 0; i < nr; i++) {
        ray_t r = random_ray(&g);
        float tmax = (i % 3 == 0) ? INFINITY : trng_range(&g, 0.05f, 3.0f);
        float bt;
        int bp;
        int bh = brute_closest(&bvh, &r, tmax, &bt, &bp);
        hit_t h;
        int hh = bvh_intersect(&bvh, &r, tmax, &h);
        if (hh != bh) closest_bad++;
        else if (hh) {
            hits++;
            /* Ties (equal t) may pick either triangle. */
            if (!(h.prim >= 0 && h.prim < nt) || !RCLOSE(h.t, bt, 1e-6) || !RCLOSE(brute_t(&bvh, &r, h.prim), bt, 1e-6))
                closest_bad++;
            else if (!(h.t > 0.0f && h.t < tmax))
                closest_bad++;
        } else if (h.prim != -1) {
            closest_bad++;
        }
        if (bvh_occluded(&bvh, &r, tmax) != bh) occl_bad++;
    }
    CHECKF(closest_bad == 0, "%d of %d rays: bvh_intersect differs from brute force", closest_bad, nr);
    CHECKF(occl_bad == 0, "%d of %d rays: bvh_occluded differs from brute force", occl_bad, nr);
    CHECKF(hits > nr / 4, "only %d hits", hits);
    bvh_free(&bvh);
    CHECK(bvh.nodes == NULL && bvh.node_count == 0);
    free(verts);
}

/* bvh_intersect's hit is the scalar watertight test's bit for bit (t and
 * barycentrics of the triangle it names; brute force's closest t within
 * an ulp or so, as at a shared vertex the triangles' t differ by rounding
 * and which is found first decides): its leaves test four triangles a lane at a time and must round
 * as intersect_triangle does. On a welded, bumpy grid: rays aimed at its
 * vertices and edges (edge functions 0, decided in double), axis-aligned
 * rays down onto the vertices, rays leaving points on it (t within its
 * error bound, refined in double), and random rays. */
static void test_bvh_hits_bitwise(void) {
    g_test = "bvh_hits_bitwise";
    trng g = {24};
    const int n = 24, nt = 2 * n * n, nr = 20000;
    float *verts = malloc(sizeof(float) * 9 * nt);
    float grid[25][25][3];
    for (int i = 0; i <= n; i++)
        for (int j = 0; j <= n; j++) {
            grid[i][j][0] = (float)i - 12.0f;
            grid[i][j][1] = (float)j - 12.0f;
            grid[i][j][2] = (i + j) % 3 == 0 ? 0.0f : 0.25f * sinf(0.7f * (float)i) * cosf(0.9f * (float)j);
        }
    for (int i = 0, t = 0; i < n; i++)
        for (int j = 0; j < n; j++, t += 2) {
            const float *a = grid[i][j], *b = grid[i + 1][j], *c = grid[i + 1][j + 1], *d = grid[i][j + 1];
            memcpy(verts + 9 * t, a, 12); memcpy(verts + 9 * t + 3, b, 12); memcpy(verts + 9 * t + 6, c, 12);
            memcpy(verts + 9 * t + 9, a, 12); memcpy(verts + 9 * t + 12, c, 12); memcpy(verts + 9 * t + 15, d, 12);
        }
    bvh_t bvh;
    CHECK(bvh_build(&bvh, verts, nt) == 0);
    int bad = 0, hits = 0, occl_bad = 0;
    for (int i = 0; i < nr; i++) {
        int gi = (int)(trng_u64(&g) % (n + 1)), gj = (int)(trng_u64(&g) % (n + 1));
        const float *p = grid[gi][gj], *q = grid[gi < n ? gi + 1 : gi - 1][gj];
        vec3 target = v3(p[0], p[1], p[2]), o, d;
        switch (i % 4) {
        case 0:  /* at a vertex */
            o = v3(trng_range(&g, -14, 14), trng_range(&g, -14, 14), trng_range(&g, 0.5f, 6));
            d = vnorm(vsub(target, o));
            break;
        case 1:  /* at an edge's midpoint */
            target = vscale(vadd(target, v3(q[0], q[1], q[2])), 0.5f);
            o = v3(trng_range(&g, -14, 14), trng_range(&g, -14, 14), trng_range(&g, -6, 6));
            d = vnorm(vsub(target, o));
            break;
        case 2: {  /* from a point on a triangle, or straight down onto a vertex */
            if (trng_u64(&g) & 1) {
                o = v3(p[0], p[1], 3.0f);
                d = v3(0, 0, -1);
                break;
            }
            int t = (int)(trng_u64(&g) % (uint64_t)nt);
            float u = trng_range(&g, 0, 1), v = trng_range(&g, 0, 1 - u);
            const float *tv = verts + 9 * t;
            o = v3(0, 0, 0);
            for (int a = 0; a < 3; a++) {
                float x = (1 - u - v) * tv[a] + u * tv[3 + a] + v * tv[6 + a];
                o = a == 0 ? v3(x, o.y, o.z) : a == 1 ? v3(o.x, x, o.z) : v3(o.x, o.y, x);
            }
            d = trng_sphere(&g);
            break;
        }
        default:
            o = v3(trng_range(&g, -14, 14), trng_range(&g, -14, 14), trng_range(&g, -3, 3));
            d = trng_sphere(&g);
        }
        ray_t r = ray_make(o, d);
        float tmax = (i % 5 == 0) ? trng_range(&g, 0.5f, 8.0f) : INFINITY;
        float bt;
        int bp;
        int bh = brute_closest(&bvh, &r, tmax, &bt, &bp);
        hit_t h;
        int hh = bvh_intersect(&bvh, &r, tmax, &h);
        if (bvh_occluded(&bvh, &r, tmax) != bh) occl_bad++;
        if (hh != bh) { bad++; continue; }
        if (!hh) continue;
        hits++;
        float t, b[3];
        if (!intersect_triangle(&r, bvh.tri_verts + 9 * (size_t)h.prim, tmax, &t, b) || memcmp(&t, &h.t, 4) != 0 ||
            memcmp(b, h.b, sizeof b) != 0 || !RCLOSE(h.t, bt, 1e-6))
            bad++;
    }
    CHECKF(bad == 0, "%d of %d rays: bvh_intersect's hit differs from the scalar test's", bad, nr);
    CHECKF(occl_bad == 0, "%d of %d rays: bvh_occluded differs from brute force", occl_bad, nr);
    CHECKF(hits > nr / 3, "only %d hits", hits);
    bvh_free(&bvh);
    free(verts);
}

/* A deforming mesh (bvh_build_mesh_motion): at random times, closest and
 * any hit against every triangle interpolated at that time; the boxes bound
 * all steps (triangles that move far from their frame shape are still
 * found), and a triangle non-finite at one step is dropped. */
static void test_bvh_motion_vs_brute(void) {
    g_test = "bvh_motion_vs_brute_force";
    trng g = {21};
    const int nt = 400, steps = 3, nr = 6000;
    const int nv = 3 * nt;
    float *vert = malloc(sizeof(float) * 3 * nv), *mv = malloc(sizeof(float) * 3 * nv * steps);
    int32_t *tris = malloc(sizeof(int32_t) * 3 * nt), *mat = calloc(nt, sizeof(int32_t));
    for (int i = 0; i < nt; i++) {
        vec3 c = v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), trng_range(&g, -1, 1));
        vec3 move = v3(trng_range(&g, -0.6f, 0.6f), trng_range(&g, -0.6f, 0.6f), trng_range(&g, -0.6f, 0.6f));
        for (int k = 0; k < 3; k++) {
            tris[3 * i + k] = 3 * i + k;
            vec3 p = vadd(c, v3(0.15f * trng_range(&g, -1, 1), 0.15f * trng_range(&g, -1, 1), 0.15f * trng_range(&g, -1, 1)));
            for (int s = 0; s < steps; s++) {
                /* out along move and back, each corner its own way too */
                float w = s == 1 ? 1.0f : 0.0f;
                vec3 q = vadd(p, vscale(move, w + 0.2f * trng_range(&g, -1, 1)));
                float *o = mv + 3 * ((size_t)s * nv + 3 * i + k);
                o[0] = q.x; o[1] = q.y; o[2] = q.z;
            }
            float *f = vert + 3 * (3 * i + k);  /* the frame: step 0 */
            memcpy(f, mv + 3 * (3 * i + k), 3 * sizeof(float));
        }
    }
    mv[3 * ((size_t)2 * nv + 7)] = NAN;  /* triangle 2 at the last step */
    bvh_t bvh;
    int32_t kept = 0, bad = -1;
    int64_t nonfinite = 0, degenerate = 0;
    CHECK(bvh_build_mesh_motion(&bvh, vert, nv, tris, nt, mat, 1, mv, steps, NULL, &kept, &nonfinite, &degenerate,
                                &bad) == 0);
    CHECK(kept == nt - 1 && nonfinite == 1 && bvh.motion_steps == steps && bvh.motion_verts != NULL);
    CHECK(bvh_structure_bad(&bvh) == 0);
    int closest_bad = 0, occl_bad = 0, hits = 0;
    for (int i = 0; i < nr; i++) {
        ray_t r = random_ray(&g);
        r.time = i % 7 == 0 ? (float)(i % 3) * 0.5f : trng_f(&g);
        float tmax = (i % 3 == 0) ? INFINITY : trng_range(&g, 0.05f, 3.0f);
        float bt = tmax;
        int bp = -1;
        for (int k = 0; k < bvh.tri_count; k++) {
            float tri[9], t, b[3];
            if (intersect_triangle(&r, bvh_triangle_at(&bvh, k, r.time, tri), bt, &t, b)) { bt = t; bp = k; }
        }
        hit_t h;
        int hh = bvh_intersect(&bvh, &r, tmax, &h);
        if (hh != (bp >= 0)) closest_bad++;
        else if (hh) {
            hits++;
            if (!RCLOSE(h.t, bt, 1e-6)) closest_bad++;
        }
        if (bvh_occluded(&bvh, &r, tmax) != (bp >= 0)) occl_bad++;
    }
    CHECKF(closest_bad == 0, "%d of %d rays: motion bvh_intersect differs from brute force", closest_bad, nr);
    CHECKF(occl_bad == 0, "%d of %d rays: motion bvh_occluded differs from brute force", occl_bad, nr);
    CHECKF(hits > nr / 30, "only %d hits", hits);
    /* A step's time gives that step exactly. */
    float at[9];
    const float *t1 = bvh_triangle_at(&bvh, 0, 0.5f, at);
    CHECK(memcmp(t1, bvh.motion_verts + 9 * 1, 9 * sizeof(float)) == 0);
    bvh_free(&bvh);
    CHECK(bvh.motion_verts == NULL && bvh.motion_steps == 0);
    free(vert); free(mv); free(tris); free(mat);
}

static void test_bvh_degenerate(void) {
    g_test = "bvh_degenerate";
    trng g = {9};
    hit_t h;
    /* No triangles. */
    bvh_t bvh;
    CHECK(bvh_build(&bvh, NULL, 0) == 0);
    ray_t r = ray_make(v3(0, 0, 1), v3(0, 0, -1));
    CHECK(bvh_intersect(&bvh, &r, INFINITY, &h) == 0 && h.prim == -1);
    CHECK(bvh_occluded(&bvh, &r, INFINITY) == 0);
    bvh_free(&bvh);

    /* One triangle. */
    const float one[9] = {-1, -1, 0, 1, -1, 0, 0, 1, 0};
    CHECK(bvh_build(&bvh, one, 1) == 0);
    CHECK(bvh_intersect(&bvh, &r, INFINITY, &h) == 1 && h.prim == 0 && CLOSE(h.t, 1.0, 1e-6));
    CHECK(bvh_occluded(&bvh, &r, INFINITY) == 1);
    CHECK(bvh_occluded(&bvh, &r, 0.5f) == 0);
    ray_t away = ray_make(v3(0, 0, 1), v3(0, 0, 1));
    CHECK(bvh_intersect(&bvh, &away, INFINITY, &h) == 0 && bvh_occluded(&bvh, &away, INFINITY) == 0);
    bvh_free(&bvh);

    /* All triangles at one point (zero-area, zero-size boxes). */
    enum { NP = 1000 };
    float *pts = malloc(sizeof(float) * 9 * NP);
    for (int i = 0; i < 9 * NP; i++) pts[i] = (i % 3 == 0) ? 0.5f : ((i % 3 == 1) ? -0.25f : 2.0f);
    CHECK(bvh_build(&bvh, pts, NP) == 0);
    int any = 0;
    for (int i = 0; i < 2000; i++) {
        ray_t q = random_ray(&g);
        if (i % 2) q = ray_make(q.o, vnorm(vsub(v3(0.5f, -0.25f, 2.0f), q.o)));  /* through the point */
        any |= bvh_intersect(&bvh, &q, INFINITY, &h) | bvh_occluded(&bvh, &q, INFINITY);
    }
    r = ray_make(v3(0.5f, -0.25f, 3.0f), v3(0, 0, -1));  /* exactly through it, axis-aligned */
    any |= bvh_intersect(&bvh, &r, INFINITY, &h) | bvh_occluded(&bvh, &r, INFINITY);
    CHECKF(any == 0, "a point-sized triangle was hit");
    bvh_free(&bvh);

    /* Many copies of one real triangle: coincident centroids, median splits. */
    for (int i = 0; i < NP; i++) memcpy(pts + 9 * i, one, sizeof(one));
    CHECK(bvh_build(&bvh, pts, NP) == 0);
    r = ray_make(v3(0, 0, 1), v3(0, 0, -1));
    CHECK(bvh_intersect(&bvh, &r, INFINITY, &h) == 1 && CLOSE(h.t, 1.0, 1e-6));
    CHECK(bvh_occluded(&bvh, &r, INFINITY) == 1);
    bvh_free(&bvh);

    /* Triangles on one plane (flat boxes), rays lying in it and crossing it. */
    for (int i = 0; i < NP; i++)
        for (int k = 0; k < 3; k++) {
            pts[9 * i + 3 * k + 0] = trng_range(&g, -1, 1);
            pts[9 * i + 3 * k + 1] = trng_range(&g, -1, 1);
            pts[9 * i + 3 * k + 2] = 0.0f;
        }
    CHECK(bvh_build(&bvh, pts, NP) == 0);
    int bad = 0;
    for (int i = 0; i < 2000; i++) {
        vec3 o = v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), (i % 2) ? 0.0f : 1.0f);
        vec3 d = (i % 2) ? vnorm(v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), 0.0f)) : v3(0, 0, -1);
        ray_t q = ray_make(o, d);
        float bt;
        int bp;
        int bh = brute_closest(&bvh, &q, INFINITY, &bt, &bp);
        if (bvh_intersect(&bvh, &q, INFINITY, &h) != bh || bvh_occluded(&bvh, &q, INFINITY) != bh) bad++;
        else if (bh && !RCLOSE(h.t, bt, 1e-6)) bad++;
    }
    CHECKF(bad == 0, "%d rays differ from brute force on a flat BVH", bad);
    bvh_free(&bvh);
    free(pts);
}

/* The structure every build path must give: a permutation, the 4-wide
 * tree's structure (bvh_structure_bad), and closest and any hits equal to
 * brute force for rays aimed at the triangles. Returns the number of problems. */
static int bvh_check(const float *verts, int nt, trng *g, int nr, int *hits_out) {
    bvh_t bvh;
    if (bvh_build(&bvh, verts, nt) != 0) return 1;
    int bad = 0;
    bad += !(bvh.tri_count == nt && bvh.node_count >= 1);
    char *seen = calloc((size_t)nt, 1);
    for (int k = 0; k < nt; k++) {
        int j = bvh.tri_index[k];
        if (j < 0 || j >= nt || seen[j]) { bad++; continue; }
        seen[j] = 1;
        bad += memcmp(bvh.tri_verts + 9 * k, verts + 9 * j, 9 * sizeof(float)) != 0;
    }
    free(seen);
    bad += bvh_structure_bad(&bvh);
    /* Rays from around the triangles' box through a random triangle's interior. */
    vec3 lo = v3(INFINITY, INFINITY, INFINITY), hi = v3(-INFINITY, -INFINITY, -INFINITY);
    for (int i = 0; i < 3 * nt; i++) {
        vec3 p = v3(verts[3 * i], verts[3 * i + 1], verts[3 * i + 2]);
        lo = vmin(lo, p); hi = vmax(hi, p);
    }
    vec3 c = vscale(vadd(lo, hi), 0.5f);
    float r = fmaxf(vlen(vsub(hi, lo)), 1e-3f);
    int hits = 0;
    for (int i = 0; i < nr; i++) {
        int k = (int)(trng_u64(g) % (uint64_t)nt);
        float u = trng_f(g), v = trng_f(g) * (1.0f - u);
        const float *t = verts + 9 * k;
        vec3 target = v3(t[0] + u * (t[3] - t[0]) + v * (t[6] - t[0]), t[1] + u * (t[4] - t[1]) + v * (t[7] - t[1]),
                         t[2] + u * (t[5] - t[2]) + v * (t[8] - t[2]));
        vec3 o = (i % 4 == 0) ? vadd(c, vscale(trng_sphere(g), 2.0f * r)) : vadd(target, vscale(trng_sphere(g), r));
        vec3 d = vsub(target, o);
        if (!(vlen(d) > 0.0f)) continue;
        ray_t ray = ray_make(o, vnorm(d));
        float tmax = (i % 3 == 0) ? INFINITY : trng_range(g, 0.5f, 2.0f) * vlen(d);
        float bt;
        int bp;
        int bh = brute_closest(&bvh, &ray, tmax, &bt, &bp);
        hit_t h;
        int hh = bvh_intersect(&bvh, &ray, tmax, &h);
        if (hh != bh) bad++;
        else if (hh && (!RCLOSE(h.t, bt, 1e-6) || !RCLOSE(brute_t(&bvh, &ray, h.prim), bt, 1e-6))) bad++;
        bad += bvh_occluded(&bvh, &ray, tmax) != bh;
        hits += bh;
    }
    /* The same input builds the same tree. */
    bvh_t again;
    if (bvh_build(&again, verts, nt) != 0) bad++;
    else {
        bad += again.node_count != bvh.node_count || again.width != bvh.width ||
               memcmp(tree_nodes(&again), tree_nodes(&bvh), (size_t)bvh_node_bytes(&bvh)) != 0 ||
               again.sah != bvh.sah ||
               memcmp(again.tri_index, bvh.tri_index, sizeof(int32_t) * (size_t)nt) != 0;
        bvh_free(&again);
    }
    bvh_free(&bvh);
    if (hits_out) *hits_out = hits;
    return bad;
}

/* A triangle of size s around c, random in shape. */
static void random_triangle(trng *g, float *t, vec3 c, float s) {
    for (int k = 0; k < 9; k++) t[k] = vget(c, k % 3) + s * trng_range(g, -1, 1);
}

static void test_bvh_build_paths(void) {
    g_test = "bvh_build_paths";
    trng g = {31};
    enum { N = 3000 };
    float *v = malloc(sizeof(float) * 9 * N);
    int hits, bad;

    /* 1 and 2 triangles, and every count the exact small-node sweep sees. */
    for (int n = 1; n <= 40; n++) {
        for (int i = 0; i < n; i++) random_triangle(&g, v + 9 * i, v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), 0), 0.3f);
        bad = bvh_check(v, n, &g, 300, &hits);
        CHECKF(bad == 0 && hits > 0, "%d triangles: %d problems, %d hits", n, bad, hits);
    }

    /* Many triangles of one centroid (nested, different sizes): no plane separates them. */
    for (int i = 0; i < N; i++) {
        float s = 0.01f + 0.001f * (float)i;
        const float t[9] = {-s, -s, 0.0f, 2 * s, -s, 0.0f, -s, 2 * s, 0.0f};
        memcpy(v + 9 * i, t, sizeof(t));
    }
    bad = bvh_check(v, N, &g, 2000, &hits);
    CHECKF(bad == 0 && hits > 0, "one centroid: %d problems, %d hits", bad, hits);

    /* All but two triangles in one point-like cluster, the two far apart:
     * every cluster triangle falls in one bin of the root. (Not smaller than
     * the rays' origins' ulp: there the float test's t has errors beyond any
     * box's, and no BVH agrees with brute force.) */
    for (int i = 0; i < N - 2; i++) random_triangle(&g, v + 9 * i, v3(0.25f, -0.5f, 0.125f), 1e-3f);
    random_triangle(&g, v + 9 * (N - 2), v3(-10, 0, 0), 0.1f);
    random_triangle(&g, v + 9 * (N - 1), v3(10, 5, 0), 0.1f);
    bad = bvh_check(v, N, &g, 2000, &hits);
    CHECKF(bad == 0 && hits > 0, "cluster: %d problems, %d hits", bad, hits);

    /* Centroids spaced exponentially: the SAH peels one off a level, so the
     * depth bound (median splits) must take over without losing a triangle. */
    for (int i = 0; i < 200; i++) random_triangle(&g, v + 9 * i, v3(ldexpf(1.0f, i / 2 - 60), 0, 0), ldexpf(1.0f, i / 2 - 64));
    bad = bvh_check(v, 200, &g, 2000, &hits);
    CHECKF(bad == 0 && hits > 0, "exponential spacing: %d problems, %d hits", bad, hits);

    /* A mesh: the triangles of a bumpy grid, many per bin, neighbours in order. */
    int side = 38, n = 0;
    for (int y = 0; y < side && n + 2 <= N; y++)
        for (int x = 0; x < side && n + 2 <= N; x++) {
            float x0 = (float)x / side, x1 = (float)(x + 1) / side, y0 = (float)y / side, y1 = (float)(y + 1) / side;
#define Z(a, b) (0.1f * sinf(7.0f * (a)) * cosf(5.0f * (b)))
            const float q[18] = {x0, y0, Z(x0, y0), x1, y0, Z(x1, y0), x1, y1, Z(x1, y1),
                                 x0, y0, Z(x0, y0), x1, y1, Z(x1, y1), x0, y1, Z(x0, y1)};
#undef Z
            memcpy(v + 9 * n, q, sizeof(q));
            n += 2;
        }
    bad = bvh_check(v, n, &g, 3000, &hits);
    CHECKF(bad == 0 && hits > 0, "grid: %d problems, %d hits", bad, hits);

    /* The SAH cost of one triangle is one test. */
    bvh_t bvh;
    random_triangle(&g, v, v3(0, 0, 0), 1.0f);
    CHECK(bvh_build(&bvh, v, 1) == 0);
    CHECK(CLOSE(bvh_sah_cost(&bvh), 1.0, 1e-12));
    /* The 4-wide tree: the root's visit and the test. */
    CHECK(CLOSE(bvh_sah_cost_wide(&bvh), 2.0, 1e-12));
    bvh_free(&bvh);
    free(v);
}

/* The threaded build of n triangles at v is the one-thread build, byte for
 * byte, and an 8-wide tree; 0 or the problems. */
static int threaded_differs(const float *v, int n) {
    bvh_t a, b;
    if (bvh_build(&a, v, n) != 0) return 1;
    if (bvh_build_serial(&b, v, n) != 0) { bvh_free(&a); return 1; }
    int bad = !(a.node_count == b.node_count && a.depth == b.depth && a.width == 8 && b.width == 8) ||
              memcmp(a.nodes8, b.nodes8, (size_t)bvh_node_bytes(&a)) != 0 ||
              memcmp(a.tri_index, b.tri_index, sizeof(int32_t) * (size_t)n) != 0 ||
              memcmp(a.tri_verts, b.tri_verts, sizeof(float) * 9 * (size_t)n) != 0 ||
              !CLOSE(bvh_sah_cost(&a), bvh_sah_cost(&b), 1e-9) || a.node_count < 1000;
    bvh_free(&a);
    bvh_free(&b);
    return bad;
}

/* From 65,536 triangles the root's subtrees are built on threads
 * (build_subtrees), each into nodes of its own renumbered into place: the
 * same tree as one thread's, byte for byte, and right (under the
 * sanitizers, the threads' writes stay in their own nodes). Random small
 * triangles; a dense cluster with three far out, which become leaf slots
 * of the root beside its subtrees; one triangle repeated, split at the
 * object median. And the width follows the triangles kept: a mesh of
 * BVH8_MIN_TRIS with one degenerate triangle is 4-wide. */
static void test_bvh_threaded_build(void) {
    g_test = "bvh_threaded_build";
    trng g = {47};
    enum { N = 70000 };
    float *v = malloc(sizeof(float) * 9 * N);
    for (int i = 0; i < N; i++)
        random_triangle(&g, v + 9 * i, v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), trng_range(&g, -1, 1)), 0.02f);
    CHECKF(threaded_differs(v, N) == 0, "random: the threaded tree differs");
    int hits, bad = bvh_check(v, N, &g, 100, &hits);
    CHECKF(bad == 0 && hits > 0, "threaded: %d problems, %d hits", bad, hits);

    for (int i = 0; i < N - 3; i++) random_triangle(&g, v + 9 * i, v3(0.01f * trng_range(&g, -1, 1), 0, 0), 2e-4f);
    for (int i = N - 3; i < N; i++) random_triangle(&g, v + 9 * i, v3(trng_range(&g, -50, 50), 30.0f * (float)(i - N + 2), 0), 0.1f);
    CHECKF(threaded_differs(v, N) == 0, "clustered: the threaded tree differs");

    const float one[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    for (int i = 0; i < 65536; i++) memcpy(v + 9 * i, one, sizeof(one));
    CHECKF(threaded_differs(v, 65536) == 0, "coincident: the threaded tree differs");

    enum { M = BVH8_MIN_TRIS };
    float *vert = malloc(sizeof(float) * 9 * M);
    int32_t *tris = malloc(sizeof(int32_t) * 3 * M), *mat = calloc(M, sizeof(int32_t));
    for (int i = 0; i < M; i++) {
        random_triangle(&g, vert + 9 * i, v3(trng_range(&g, -1, 1), trng_range(&g, -1, 1), 0), 0.05f);
        for (int c = 0; c < 3; c++) tris[3 * i + c] = 3 * i + c;
    }
    memcpy(vert + 3, vert, 3 * sizeof(float));  /* triangle 0: two corners alike, zero area */
    bvh_t m;
    int32_t kept, bad_tri;
    int64_t nonfinite = 0, degenerate = 0;
    CHECK(bvh_build_mesh(&m, vert, 3 * M, tris, M, mat, 1, NULL, &kept, &nonfinite, &degenerate, &bad_tri) == 0);
    CHECK(kept == M - 1 && degenerate == 1 && m.width == 4 && bvh_structure_bad(&m) == 0);
    bvh_free(&m);
    free(vert); free(tris); free(mat);
    free(v);
}

/* ---- BSDFs ------------------------------------------------------------------ */

static void set_lobe(float *row, int i, int type, float r, float g, float b, float n, float ior) {
    float *l = row + 4 + LOBE_FLOATS * i;
    l[0] = (float)type; l[1] = r; l[2] = g; l[3] = b; l[4] = n; l[5] = ior; l[6] = -1.0f; l[7] = 0.0f;
}

static void test_material_from_row(void) {
    g_test = "material_from_row";
    float row[MATERIAL_FLOATS];
    material_t m;
    memset(row, 0, sizeof(row));
    row[3] = 2;
    set_lobe(row, 0, LOBE_LAMBERT, 0.5f, 0.5f, 0.5f, 0, 0);
    set_lobe(row, 1, LOBE_DIELECTRIC, 1, 1, 1, 0, 1.5f);
    CHECK(material_from_row(&m, row) == 0);
    CHECK(m.lobe_count == 2 && m.lobes[1].ior == 1.5f);
    CHECK((m.flags & MAT_HAS_DELTA) && (m.flags & MAT_HAS_TRANSMISSION) && !(m.flags & MAT_HAS_TEXTURE));

    /* Colours and emission clamp to >= 0 only (above 1 as Cycles takes them), black lobes drop out. */
    float ok[MATERIAL_FLOATS];
    memcpy(ok, row, sizeof(row));
    ok[0] = -1.0f; ok[1] = 5.0f;
    set_lobe(ok, 0, LOBE_PHONG, 2.0f, -1.0f, 0.5f, 10, 0);
    set_lobe(ok, 1, LOBE_LAMBERT, 0, 0, 0, 0, 0);
    CHECK(material_from_row(&m, ok) == 0);
    CHECK(m.emission.x == 0.0f && m.emission.y == 5.0f);
    CHECK(m.lobe_count == 1 && m.lobes[0].color.x == 2.0f && m.lobes[0].color.y == 0.0f);
    ok[3] = 0;
    CHECK(material_from_row(&m, ok) == 0 && m.lobe_count == 0);

    /* Rejected: non-finite anywhere, lobe count or type out of range. */
    float bad[MATERIAL_FLOATS];
    const float nonfinite[3] = {NAN, INFINITY, -INFINITY};
    for (int where = 0; where < MATERIAL_FLOATS; where += 5)
        for (int k = 0; k < 3; k++) {
            memcpy(bad, row, sizeof(row));
            bad[where] = nonfinite[k];
            CHECKF(material_from_row(&m, bad) == -1, "non-finite at %d accepted", where);
        }
    /* 1e10 and -3e9 do not fit an int: converting them is undefined
     * behaviour, which -fsanitize=float-cast-overflow (not part of
     * -fsanitize=undefined in GCC) reports; see EXTRA_CFLAGS in run.sh. */
    const float counts[] = {-1.0f, (float)MAX_LOBES + 1, 100.0f, 1e10f, -3e9f};
    for (int k = 0; k < 5; k++) {
        memcpy(bad, row, sizeof(row));
        bad[3] = counts[k];
        CHECKF(material_from_row(&m, bad) == -1, "lobe count %g accepted", counts[k]);
    }
    const float types[] = {0.0f, -3.0f, (float)LOBE_VELVET + 1, 1000.0f, 1e12f};
    for (int k = 0; k < 5; k++) {
        memcpy(bad, row, sizeof(row));
        bad[4 + LOBE_FLOATS] = types[k];
        CHECKF(material_from_row(&m, bad) == -1, "lobe type %g accepted", types[k]);
    }
}

static void test_fresnel(void) {
    g_test = "fresnel_dielectric";
    CHECKF(CLOSE(fresnel_dielectric(1.0f, 1.5f), 0.04, 1e-6), "F(1, 1.5) = %g", fresnel_dielectric(1.0f, 1.5f));
    CHECKF(CLOSE(fresnel_dielectric(1.0f, 1.0f / 1.5f), 0.04, 1e-6), "F(1, 1/1.5) = %g", fresnel_dielectric(1.0f, 1.0f / 1.5f));
    CHECK(CLOSE(fresnel_dielectric(0.7f, 1.0f), 0.0, 1e-7));
    CHECK(CLOSE(fresnel_dielectric(0.0f, 1.5f), 1.0, 1e-6));
    /* Total internal reflection beyond the critical angle, glass to air. */
    float eta = 1.0f / 1.5f, cos_crit = sqrtf(1.0f - eta * eta);
    CHECK(fresnel_dielectric(cos_crit * 0.99f, eta) == 1.0f);
    CHECK(fresnel_dielectric(0.1f, eta) == 1.0f);
    CHECK(fresnel_dielectric(cos_crit * 1.01f, eta) < 1.0f);
    int bad = 0;
    float prev_f = 0;
    for (int e = 0; e <= 60; e++) {
        float et = 0.2f + 0.08f * e;
        for (int c = 0; c <= 200; c++) {
            float f = fresnel_dielectric(c / 200.0f, et);
            if (!(f >= 0.0f && f <= 1.0f)) bad++;
        }
        /* The unpolarised average decreases with cos for 1 < eta <= 2 (glass,
         * water); higher indices dip near Brewster's angle. */
        if (et > 1.0f && et <= 2.0f) {
            prev_f = 2.0f;
            for (int c = 0; c <= 200; c++) {
                float f = fresnel_dielectric(c / 200.0f, et);
                if (f > prev_f + 1e-6f) bad++;
                prev_f = f;
            }
        }
    }
    CHECKF(bad == 0, "%d values out of [0, 1] or non-monotone", bad);
    /* Out-of-range cosines clamp. */
    float f = fresnel_dielectric(1.5f, 1.5f), g = fresnel_dielectric(-0.5f, 1.5f);
    CHECK(f >= 0.0f && f <= 1.0f && g >= 0.0f && g <= 1.0f);
}

static bsdf_t make_bsdf(const float *row, int entering) {
    material_t m;
    bsdf_t b;
    if (material_from_row(&m, row) != 0) memset(&m, 0, sizeof(m));
    bsdf_init(&b, &m, NULL, entering);
    return b;
}

static void test_bsdf_sample_weight(void) {
    g_test = "bsdf_sample_weight";
    trng g = {10};
    float row[MATERIAL_FLOATS] = {0};
    row[3] = 3;
    set_lobe(row, 0, LOBE_LAMBERT, 0.3f, 0.4f, 0.5f, 0, 0);
    set_lobe(row, 1, LOBE_PHONG, 0.3f, 0.2f, 0.1f, 20.0f, 0);
    set_lobe(row, 2, LOBE_BLINN, 0.2f, 0.2f, 0.2f, 50.0f, 0);
    bsdf_t b = make_bsdf(row, 1);
    CHECK(b.count == 3 && b.has_smooth);
    CHECK(CLOSE(b.select[0] + b.select[1] + b.select[2], 1.0, 1e-6));
    int bad = 0, ok = 0;
    for (int i = 0; i < 50000; i++) {
        vec3 wo = trng_hemisphere(&g);
        if (wo.z < 1e-3f) continue;
        bsdf_sample_t s;
        if (!bsdf_sample(&b, wo, trng_f(&g), trng_f(&g), &s)) continue;
        ok++;
        vec3 f = bsdf_eval(&b, wo, s.wi);
        float pdf = bsdf_pdf(&b, wo, s.wi);
        vec3 w = vscale(f, s.wi.z / pdf);
        if (s.delta || !(s.wi.z > 0.0f) || !CLOSE(vlen(s.wi), 1.0, 1e-4) || !RCLOSE(s.pdf, pdf, 1e-5) ||
            !RCLOSE(s.weight.x, w.x, 1e-4) || !RCLOSE(s.weight.y, w.y, 1e-4) || !RCLOSE(s.weight.z, w.z, 1e-4) ||
            !visfinite(s.weight))
            bad++;
    }
    CHECKF(bad == 0, "%d of %d samples: weight != f cos / pdf", bad, ok);
    CHECK(ok > 40000);
    /* wo below the surface: no sample. */
    bsdf_sample_t s;
    CHECK(bsdf_sample(&b, v3(0, 0.6f, -0.8f), 0.5f, 0.5f, &s) == 0);
}

/* Each smooth lobe's sampling matches its pdf: E[f cos / pdf] over its
 * samples equals the albedo integrated by uniform hemisphere sampling, and
 * its pdf integrates to at most 1 (exactly 1 for Lambert). */
static void test_bsdf_lobes_mc(void) {
    g_test = "bsdf_lobes_mc";
    const struct { int type; float n; } lobes[] = {{LOBE_LAMBERT, 0}, {LOBE_PHONG, 8}, {LOBE_BLINN, 12}, {LOBE_PHONG, 0}};
    const vec3 wos[] = {v3(0, 0, 1), vnorm(v3(0.6f, 0.2f, 0.5f))};
    for (int li = 0; li < 4; li++)
        for (int wi_ = 0; wi_ < 2; wi_++) {
            trng g = {100 + li * 10 + wi_};
            float row[MATERIAL_FLOATS] = {0};
            row[3] = 1;
            set_lobe(row, 0, lobes[li].type, 0.8f, 0.8f, 0.8f, lobes[li].n, 0);
            bsdf_t b = make_bsdf(row, 1);
            vec3 wo = wos[wi_];
            const int n = 200000;
            double by_sampling = 0, by_uniform = 0, pdf_int = 0;
            for (int i = 0; i < n; i++) {
                bsdf_sample_t s;
                if (bsdf_sample(&b, wo, trng_f(&g), trng_f(&g), &s)) by_sampling += s.weight.x;
                vec3 w = trng_hemisphere(&g);
                by_uniform += bsdf_eval(&b, wo, w).x * w.z * 2.0 * K_PI;
                pdf_int += bsdf_pdf(&b, wo, w) * 2.0 * K_PI;
            }
            by_sampling /= n; by_uniform /= n; pdf_int /= n;
            CHECKF(RCLOSE(by_sampling, by_uniform, 0.02), "lobe %d wo %d: albedo %g by sampling, %g uniform",
                   lobes[li].type, wi_, by_sampling, by_uniform);
            CHECKF(by_sampling <= 0.8 * 1.01, "lobe %d wo %d: albedo %g exceeds its colour", lobes[li].type, wi_, by_sampling);
            if (lobes[li].type == LOBE_LAMBERT)
                CHECKF(CLOSE(pdf_int, 1.0, 0.01), "lambert: int pdf = %g", pdf_int);
            else
                CHECKF(pdf_int <= 1.02, "lobe %d wo %d: int pdf = %g", lobes[li].type, wi_, pdf_int);
        }
}

static void test_bsdf_delta(void) {
    g_test = "bsdf_delta";
    float row[MATERIAL_FLOATS] = {0};
    row[3] = 1;
    set_lobe(row, 0, LOBE_MIRROR, 0.9f, 0.8f, 0.7f, 0, 0);
    bsdf_t b = make_bsdf(row, 1);
    CHECK(!b.has_smooth);
    vec3 wo = vnorm(v3(0.3f, -0.4f, 0.7f));
    bsdf_sample_t s;
    CHECK(bsdf_sample(&b, wo, 0.3f, 0.3f, &s) == 1 && s.delta && s.pdf == 0.0f);
    CHECK(s.wi.x == -wo.x && s.wi.y == -wo.y && s.wi.z == wo.z);
    CHECK(CLOSE(s.weight.x, 0.9, 1e-6) && CLOSE(s.weight.z, 0.7, 1e-6));
    CHECK(bsdf_pdf(&b, wo, s.wi) == 0.0f && visblack(bsdf_eval(&b, wo, s.wi)));

    /* Glass: refraction obeys Snell; reflection probability is F. */
    set_lobe(row, 0, LOBE_DIELECTRIC, 1, 1, 1, 0, 1.5f);
    for (int entering = 0; entering <= 1; entering++) {
        b = make_bsdf(row, entering);
        float eta = entering ? 1.5f : 1.0f / 1.5f;
        float F = fresnel_dielectric(wo.z, eta);
        int refl = 0, n = 10000, bad = 0;
        for (int i = 0; i < n; i++) {
            if (!bsdf_sample(&b, wo, (i + 0.5f) / n, 0.5f, &s)) { bad++; continue; }
            if (s.wi.z > 0) { refl++; continue; }
            float sin_i = sqrtf(1 - wo.z * wo.z), sin_t = sqrtf(1 - s.wi.z * s.wi.z);
            if (!CLOSE(sin_t * eta, sin_i, 1e-5) || !CLOSE(vlen(s.wi), 1.0, 1e-5)) bad++;
            if (!RCLOSE(s.weight.x, 1.0f, 1e-5)) bad++;  /* the tint alone: no 1/eta^2 (bsdf.c) */
        }
        if (F >= 1.0f) CHECK(refl + bad == n);
        else CHECKF(bad == 0 && CLOSE((double)refl / n, F, 2e-3), "entering %d: %d bad, reflect %g vs F %g",
                    entering, bad, (double)refl / n, F);
    }
}

/* ---- Textures ----------------------------------------------------------------- */

static vec3 tex(const image_t *img, int x, int y) {
    const float *p = img->rgb + 3 * (y * img->width + x);
    return v3(p[0], p[1], p[2]);
}
static int veq(vec3 a, vec3 b, double tol) {
    return CLOSE(a.x, b.x, tol) && CLOSE(a.y, b.y, tol) && CLOSE(a.z, b.z, tol);
}

/* Texels that say where they are: (x, y, 10 x + y). */
static void ramp_texels(float *rgb, int w, int h) {
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            rgb[3 * (y * w + x) + 0] = (float)x;
            rgb[3 * (y * w + x) + 1] = (float)y;
            rgb[3 * (y * w + x) + 2] = (float)(x * 10 + y);
        }
}

/* The Image Texture lookups (texture.h): each interpolation and extension
 * against its definition, and 8-bit sRGB decoded after filtering. */
static void test_image_lookup(void) {
    g_test = "image_lookup";
    enum { W = 4, H = 3 };
    float rgb[3 * W * H];
    ramp_texels(rgb, W, H);
    image_t img = {W, H, rgb, WRAP_REPEAT, INTERP_CLOSEST, 0};
    /* Closest: the texel the point is in, anywhere in it. */
    int bad = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            for (int k = 0; k < 4; k++) {
                float u = (x + 0.05f + 0.3f * k) / W, v = (y + 0.95f - 0.3f * k) / H;
                if (!veq(image_lookup(&img, u, v), tex(&img, x, y), 0)) bad++;
            }
    CHECKF(bad == 0, "closest: %d lookups not their texel", bad);
    /* Mirror: the image, then its reflection; Clip: black outside. */
    img.wrap = WRAP_MIRROR;
    CHECK(veq(image_lookup(&img, 1.0f + 0.5f / W, 0.5f / H), tex(&img, W - 1, 0), 0));
    CHECK(veq(image_lookup(&img, -0.5f / W, 2.0f + 1.5f / H), tex(&img, 0, 1), 0));
    CHECK(veq(image_lookup(&img, 2.0f + 2.5f / W, -1.0f - 0.5f / H), tex(&img, 2, H - 1), 0));
    img.wrap = WRAP_CLIP;
    CHECK(visblack(image_lookup(&img, 1.01f, 0.5f)) && visblack(image_lookup(&img, 0.5f, -0.01f)));
    CHECK(veq(image_lookup(&img, 0.999f, 0.5f / H), tex(&img, W - 1, 0), 0));
    /* Linear under Clip fades to black over the border: half-way at the edge. */
    img.interp = INTERP_LINEAR;
    CHECK(veq(image_lookup(&img, 1.0f, 0.5f / H), vscale(tex(&img, W - 1, 0), 0.5f), 1e-5));
    /* Cubic: the B-spline reproduces a linear ramp exactly away from the
     * edges (x of a texel is its column) and smooths a spike: 2/3 at its
     * centre, 1/6 a texel away. */
    img.interp = INTERP_CUBIC;
    img.wrap = WRAP_EXTEND;
    CHECK(CLOSE(image_lookup(&img, 1.8f / W, 0.5f).x, 1.3f, 1e-5));
    float spike[3 * 5] = {0};
    spike[3 * 2] = 1.0f;
    image_t sp = {5, 1, spike, WRAP_REPEAT, INTERP_CUBIC, 0};
    CHECK(CLOSE(image_lookup(&sp, 2.5f / 5, 0.5f).x, 2.0f / 3.0f, 1e-6));
    CHECK(CLOSE(image_lookup(&sp, 3.5f / 5, 0.5f).x, 1.0f / 6.0f, 1e-6));
    CHECK(CLOSE(image_lookup(&sp, 4.5f / 5, 0.5f).x, 0.0f, 1e-6));
    /* sRGB: filtered encoded, then decoded. Half-way between 0 and 1 is
     * the decoded 0.5 (0.214), not 0.5. */
    float two[6] = {0, 0, 0, 1, 1, 1};
    image_t s2 = {2, 1, two, WRAP_EXTEND, INTERP_LINEAR, 1};
    CHECK(CLOSE(image_lookup(&s2, 0.5f, 0.5f).x, 0.21404114f, 1e-5));
    CHECK(CLOSE(image_lookup(&s2, 0.75f, 0.5f).y, 1.0f, 1e-6));
    /* Far-tiled and non-finite coordinates stay finite, in every mode. */
    for (int wrap = WRAP_REPEAT; wrap <= WRAP_MIRROR; wrap++)
        for (int interp = INTERP_LINEAR; interp <= INTERP_CUBIC; interp++) {
            if (wrap == WRAP_EQUIRECT) continue;
            image_t m = {W, H, rgb, wrap, interp, 1};
            vec3 far = image_lookup(&m, 1e7f + 0.3f, -3e6f);
            CHECKF(visfinite(far) && visblack(image_lookup(&m, NAN, 0.5f)), "wrap %d interp %d", wrap, interp);
        }
}

/* UDIM (texture_lookup): the tile from the UV's integer part (1001 + u +
 * 10 v, truncated as Cycles, so (-1, 0) is still the first column), looked
 * up at the UV less the tile's corner in that tile's own size and
 * extension; a UV in no tile, an index past the table and a non-finite UV
 * are Cycles' missing magenta. */
static void test_texture_lookup_udim(void) {
    g_test = "texture_lookup_udim";
    float a[3 * 2 * 2], b[3 * 3 * 1], c[3] = {7.0f, 8.0f, 9.0f};
    ramp_texels(a, 2, 2);
    ramp_texels(b, 3, 1);
    /* Tiles 1001 (2x2, Repeat), 1002 (3x1, Extend), 1012 (1x1); then a plain image. */
    image_t t[4] = {{2, 2, a, WRAP_REPEAT, INTERP_CLOSEST, 0, 1001, 3}, {3, 1, b, WRAP_EXTEND, INTERP_CLOSEST, 0, 1002, 0},
                    {1, 1, c, WRAP_REPEAT, INTERP_CLOSEST, 0, 1012, 0}, {2, 2, a, WRAP_REPEAT, INTERP_CLOSEST, 0, 0, 0}};
    vec3 magenta = v3(1.0f, 0.0f, 1.0f);
    CHECK(veq(texture_lookup(t, 4, 0, 0.75f, 0.25f), tex(&t[0], 1, 0), 0));
    CHECK(veq(texture_lookup(t, 4, 0, 1.9f, 0.5f), tex(&t[1], 2, 0), 0));
    CHECK(veq(texture_lookup(t, 4, 0, 1.1f, 0.5f), tex(&t[1], 0, 0), 0));
    CHECK(veq(texture_lookup(t, 4, 0, 1.5f, 1.5f), v3(7.0f, 8.0f, 9.0f), 0));
    /* Truncation: u = -0.25 is tile 1001's, wrapped by its Repeat to its second column. */
    CHECK(veq(texture_lookup(t, 4, 0, -0.25f, 0.25f), tex(&t[0], 1, 0), 0));
    /* Tiles 1011 and 1003 are not in the image; nor is anything left of u = -1 or past u = 10. */
    CHECK(veq(texture_lookup(t, 4, 0, 0.5f, 1.5f), magenta, 0));
    CHECK(veq(texture_lookup(t, 4, 0, 2.5f, 0.5f), magenta, 0));
    CHECK(veq(texture_lookup(t, 4, 0, -1.5f, 0.5f), magenta, 0));
    CHECK(veq(texture_lookup(t, 4, 0, 10.5f, 0.5f), magenta, 0));
    CHECK(veq(texture_lookup(t, 4, 0, NAN, 0.5f), magenta, 0) && veq(texture_lookup(t, 4, 0, 0.5f, 1e30f), magenta, 0));
    /* A table cut short keeps the lookup inside it: tile 1012 is past its end. */
    CHECK(veq(texture_lookup(t, 2, 0, 1.5f, 1.5f), magenta, 0));
    /* A plain image repeats over every UV, as before; an index out of range is magenta. */
    CHECK(veq(texture_lookup(t, 4, 3, 1.75f, 1.25f), tex(&t[3], 1, 0), 0));
    CHECK(veq(texture_lookup(t, 4, 4, 0.5f, 0.5f), magenta, 0) && veq(texture_lookup(t, 4, -1, 0.5f, 0.5f), magenta, 0));
}

static void test_image_bilinear(void) {
    g_test = "image_bilinear";
    enum { W = 4, H = 3 };
    float rgb[3 * W * H];
    ramp_texels(rgb, W, H);
    image_t img = {W, H, rgb, WRAP_REPEAT};
    /* Texel centres give the texel exactly, in every mode. */
    for (int mode = 0; mode < 3; mode++) {
        img.wrap = mode;
        int bad = 0;
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++)
                if (!veq(image_bilinear(&img, (x + 0.5f) / W, (y + 0.5f) / H), tex(&img, x, y), 1e-5)) bad++;
        CHECKF(bad == 0, "wrap %d: %d texel centres wrong", mode, bad);
    }
    trng g = {11};
    /* REPEAT: periodic in u and v; the seam blends the last and first texel. */
    img.wrap = WRAP_REPEAT;
    int bad = 0;
    for (int i = 0; i < 2000; i++) {
        float u = trng_f(&g), v = trng_f(&g);
        vec3 a = image_bilinear(&img, u, v);
        int du = (int)(trng_u64(&g) % 7) - 3, dv = (int)(trng_u64(&g) % 7) - 3;
        if (!veq(a, image_bilinear(&img, u + du, v + dv), 1e-3)) bad++;
    }
    CHECKF(bad == 0, "repeat: %d lookups not periodic", bad);
    vec3 seam = image_bilinear(&img, 0.0f, 0.5f / H);
    CHECKF(veq(seam, vscale(vadd(tex(&img, W - 1, 0), tex(&img, 0, 0)), 0.5f), 1e-5), "u seam %g", seam.x);
    seam = image_bilinear(&img, 0.5f / W, 0.0f);
    CHECKF(veq(seam, vscale(vadd(tex(&img, 0, H - 1), tex(&img, 0, 0)), 0.5f), 1e-5), "v seam %g", seam.y);
    /* Far-tiled UVs stay in range. */
    vec3 far = image_bilinear(&img, 1e7f + 0.3f, -3e6f);
    CHECK(visfinite(far) && far.x >= 0 && far.x <= W - 1 && far.y >= 0 && far.y <= H - 1);

    /* EXTEND: clamps to the edge texels in u and v. */
    img.wrap = WRAP_EXTEND;
    CHECK(veq(image_bilinear(&img, -5.0f, 0.5f / H), tex(&img, 0, 0), 1e-6));
    CHECK(veq(image_bilinear(&img, 0.0f, 0.0f), tex(&img, 0, 0), 1e-6));
    CHECK(veq(image_bilinear(&img, 7.0f, 1.0f), tex(&img, W - 1, H - 1), 1e-6));
    CHECK(veq(image_bilinear(&img, 1.0f, -2.0f), tex(&img, W - 1, 0), 1e-6));
    CHECK(veq(image_bilinear(&img, 0.5f / W, 9.0f), tex(&img, 0, H - 1), 1e-6));

    /* EQUIRECT: repeats in u (around the horizon), clamps in v (poles). */
    img.wrap = WRAP_EQUIRECT;
    seam = image_bilinear(&img, 0.0f, 0.5f / H);
    CHECK(veq(seam, vscale(vadd(tex(&img, W - 1, 0), tex(&img, 0, 0)), 0.5f), 1e-5));
    CHECK(veq(image_bilinear(&img, 1.0f + 0.5f / W, 0.5f / H), tex(&img, 0, 0), 1e-5));
    CHECK(veq(image_bilinear(&img, -1.0f + 1.5f / W, 1.5f / H), tex(&img, 1, 1), 1e-5));
    CHECK(veq(image_bilinear(&img, 0.5f / W, -0.3f), tex(&img, 0, 0), 1e-6));
    CHECK(veq(image_bilinear(&img, 0.5f / W, 1.0f), tex(&img, 0, H - 1), 1e-6));
    CHECK(veq(image_bilinear(&img, 2.5f / W, 1.7f), tex(&img, 2, H - 1), 1e-6));

    /* Non-finite coordinates and empty images give black. */
    CHECK(visblack(image_bilinear(&img, NAN, 0.5f)) && visblack(image_bilinear(&img, 0.5f, INFINITY)));
    image_t empty = {0, 0, NULL, WRAP_REPEAT};
    CHECK(visblack(image_bilinear(&empty, 0.5f, 0.5f)));
    /* A 1x1 image is constant. */
    float one[3] = {0.25f, 0.5f, 0.75f};
    for (int mode = 0; mode < 3; mode++) {
        image_t im1 = {1, 1, one, mode};
        CHECK(veq(image_bilinear(&im1, -3.7f, 12.2f), v3(0.25f, 0.5f, 0.75f), 1e-6));
    }
}

static void test_equirect(void) {
    g_test = "equirect";
    trng g = {12};
    int bad = 0;
    for (int i = 0; i < 100000; i++) {
        vec3 d = trng_sphere(&g);
        float u, v;
        direction_to_equirect(d, &u, &v);
        vec3 back = equirect_to_direction(u, v);
        if (!(u >= 0.0f && u <= 1.0f && v >= 0.0f && v <= 1.0f) || vlen(vsub(back, d)) > 2e-4f) bad++;
        /* And (u, v) -> d -> (u, v), away from the seam and the poles. */
        float uu = trng_range(&g, 0.001f, 0.999f), vv = trng_range(&g, 0.01f, 0.99f), u2, v2;
        vec3 dd = equirect_to_direction(uu, vv);
        direction_to_equirect(dd, &u2, &v2);
        if (!CLOSE(vlen(dd), 1.0, 1e-5) || !CLOSE(u2, uu, 1e-4) || !CLOSE(v2, vv, 1e-4)) bad++;
    }
    CHECKF(bad == 0, "%d round trips failed", bad);
    /* Blender's convention: +Z up at v = 1, -X at u = 0 and 1, +X at u = 0.5, +Y at u = 0.25. */
    float u, v;
    direction_to_equirect(v3(0, 0, 1), &u, &v);
    CHECK(CLOSE(v, 1.0, 1e-6));
    direction_to_equirect(v3(0, 0, -1), &u, &v);
    CHECK(CLOSE(v, 0.0, 1e-6));
    direction_to_equirect(v3(1, 0, 0), &u, &v);
    CHECK(CLOSE(u, 0.5, 1e-6) && CLOSE(v, 0.5, 1e-6));
    direction_to_equirect(v3(0, 1, 0), &u, &v);
    CHECK(CLOSE(u, 0.25, 1e-6));
    direction_to_equirect(v3(-1, 0, 0), &u, &v);
    CHECK(CLOSE(u, 0.0, 1e-6) || CLOSE(u, 1.0, 1e-6));
}

static void test_cube_faces(void) {
    g_test = "direction_to_cube_face";
    const vec3 axes[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
    float u, v;
    for (int f = 0; f < 6; f++) {
        int face = direction_to_cube_face(axes[f], &u, &v);
        CHECKF(face == f && CLOSE(u, 0.5, 1e-6) && CLOSE(v, 0.5, 1e-6), "axis %d: face %d (%g, %g)", f, face, u, v);
    }
    trng g = {13};
    int counts[6] = {0}, bad = 0;
    for (int i = 0; i < 100000; i++) {
        vec3 d = vscale(trng_sphere(&g), trng_range(&g, 0.1f, 10.0f));  /* need not be unit */
        int face = direction_to_cube_face(d, &u, &v);
        if (face < 0 || face > 5 || !(u >= 0.0f && u <= 1.0f && v >= 0.0f && v <= 1.0f)) { bad++; continue; }
        counts[face]++;
        /* The face is the dominant axis. */
        int axis = face / 2;
        float a = fabsf(vget(d, axis));
        if (a < fabsf(d.x) || a < fabsf(d.y) || a < fabsf(d.z) || ((vget(d, axis) > 0) != (face % 2 == 0))) bad++;
    }
    CHECKF(bad == 0, "%d directions with a bad face or (u, v)", bad);
    for (int f = 0; f < 6; f++) CHECKF(counts[f] > 15000, "face %d: %d of 100000", f, counts[f]);
    /* The documented conventions of texture.c, one direction a face. */
    direction_to_cube_face(v3(1, 0.5f, 0.25f), &u, &v);
    CHECK(CLOSE(u, 0.25, 1e-6) && CLOSE(v, 0.625, 1e-6));
    direction_to_cube_face(v3(-1, 0.5f, 0.25f), &u, &v);
    CHECK(CLOSE(u, 0.75, 1e-6) && CLOSE(v, 0.625, 1e-6));
    direction_to_cube_face(v3(0.5f, 1, 0.25f), &u, &v);
    CHECK(CLOSE(u, 0.75, 1e-6) && CLOSE(v, 0.625, 1e-6));
    direction_to_cube_face(v3(0.5f, -1, 0.25f), &u, &v);
    CHECK(CLOSE(u, 0.25, 1e-6) && CLOSE(v, 0.625, 1e-6));
    direction_to_cube_face(v3(0.5f, 0.25f, 1), &u, &v);
    CHECK(CLOSE(u, 0.25, 1e-6) && CLOSE(v, 0.625, 1e-6));
    direction_to_cube_face(v3(0.5f, 0.25f, -1), &u, &v);
    CHECK(CLOSE(u, 0.25, 1e-6) && CLOSE(v, 0.375, 1e-6));
    /* Zero vector: a defined face and the centre, no NaN. */
    int face = direction_to_cube_face(v3(0, 0, 0), &u, &v);
    CHECK(face >= 0 && face < 6 && u == 0.5f && v == 0.5f);
}

/* ---- 2D distribution -------------------------------------------------------------- */

static void test_distribution2d(void) {
    g_test = "distribution2d";
    enum { NU = 8, NV = 5 };
    trng g = {14};
    float func[NU * NV];
    for (int i = 0; i < NU * NV; i++) func[i] = trng_range(&g, 0.0f, 4.0f);
    func[3] = func[17] = func[NU * NV - 1] = 0.0f;        /* zero cells */
    for (int i = 0; i < NU; i++) func[2 * NU + i] = 0.0f; /* a zero row */
    func[0] = 0.0f;                                       /* first cell too */
    distribution2d_t d;
    CHECK(distribution2d_build(&d, func, NU, NV) == 0);
    double integral = 0;
    for (int i = 0; i < NU * NV; i++) integral += func[i];
    integral /= NU * NV;
    CHECKF(RCLOSE(d.integral, integral, 1e-5), "integral %g vs %g", d.integral, integral);

    const int n = 400000;
    static int hist[NU * NV];
    memset(hist, 0, sizeof(hist));
    int bad = 0, pdf_mismatch = 0;
    for (int s = 0; s < n; s++) {
        float u, v;
        float p = distribution2d_sample(&d, trng_f(&g), trng_f(&g), &u, &v);
        if (!(u >= 0.0f && u < 1.0f && v >= 0.0f && v < 1.0f) || !(p > 0.0f)) { bad++; continue; }
        int i = (int)(u * NU), j = (int)(v * NV);
        hist[j * NU + i]++;
        if (!RCLOSE(distribution2d_pdf(&d, u, v), p, 1e-5)) pdf_mismatch++;
    }
    CHECKF(bad == 0, "%d samples out of range or with pdf 0", bad);
    CHECKF(pdf_mismatch == 0, "%d samples: returned pdf != distribution2d_pdf", pdf_mismatch);
    /* Coarse histogram: every cell within 5 sigma of its expected count. */
    int hist_bad = 0;
    for (int c = 0; c < NU * NV; c++) {
        double expect = n * func[c] / (integral * NU * NV);
        if (func[c] == 0.0f) { hist_bad += hist[c] != 0; continue; }
        if (fabs(hist[c] - expect) > 5.0 * sqrt(expect) + 1) {
            hist_bad++;
            fprintf(stderr, "  cell %d: %d samples, expected %.1f\n", c, hist[c], expect);
        }
    }
    CHECKF(hist_bad == 0, "%d cells off their expected count", hist_bad);
    /* Within a cell the sample is uniform: the pdf is piecewise constant. */
    double pint = 0;
    for (int i = 0; i < 100000; i++) pint += distribution2d_pdf(&d, trng_f(&g), trng_f(&g));
    CHECKF(CLOSE(pint / 100000, 1.0, 0.02), "int pdf = %g", pint / 100000);
    /* Extreme uniforms stay in range. */
    float u, v;
    float p = distribution2d_sample(&d, 0.0f, 0.0f, &u, &v);
    CHECK(p > 0.0f && u >= 0.0f && u < 1.0f && v >= 0.0f && v < 1.0f);
    p = distribution2d_sample(&d, 0x1.fffffep-1f, 0x1.fffffep-1f, &u, &v);
    CHECK(p > 0.0f && u >= 0.0f && u < 1.0f && v >= 0.0f && v < 1.0f);
    CHECK(distribution2d_pdf(&d, -0.5f, 2.0f) >= 0.0f);
    distribution2d_free(&d);
    CHECK(d.func == NULL);

    /* An all-zero function: builds, samples with pdf 0, never NaN. */
    float zero[NU * NV] = {0};
    CHECK(distribution2d_build(&d, zero, NU, NV) == 0);
    CHECK(d.integral == 0.0f);
    bad = 0;
    for (int s = 0; s < 1000; s++) {
        float uu, vv;
        float pp = distribution2d_sample(&d, trng_f(&g), trng_f(&g), &uu, &vv);
        if (pp != 0.0f || !isfinite(uu) || !isfinite(vv) || distribution2d_pdf(&d, uu, vv) != 0.0f) bad++;
    }
    CHECK(bad == 0);
    for (int i = 0; i <= NV; i++) bad += !isfinite(d.cdf_marg[i]);
    for (int i = 0; i < (NU + 1) * NV; i++) bad += !isfinite(d.cdf_cond[i]);
    CHECK(bad == 0);
    distribution2d_free(&d);

    /* 1x1. */
    float single = 2.0f;
    CHECK(distribution2d_build(&d, &single, 1, 1) == 0);
    p = distribution2d_sample(&d, 0.3f, 0.7f, &u, &v);
    CHECK(CLOSE(p, 1.0, 1e-6) && CLOSE(u, 0.3, 1e-6) && CLOSE(v, 0.7, 1e-6));
    distribution2d_free(&d);
}

/* ---- Environment ---------------------------------------------------------------- */

static int env_agreement(const environment_t *env, trng *g, int n, int *mismatch) {
    int bad = 0;
    *mismatch = 0;
    for (int i = 0; i < n; i++) {
        vec3 dir;
        float pdf;
        if (!environment_sample(env, trng_f(g), trng_f(g), &dir, &pdf)) { bad++; continue; }
        if (!(pdf > 0.0f) || !isfinite(pdf) || !CLOSE(vlen(dir), 1.0, 1e-4)) { bad++; continue; }
        float p2 = environment_pdf(env, dir);
        if (!RCLOSE(p2, pdf, 2e-3)) (*mismatch)++;
    }
    return bad;
}

static double env_pdf_integral(const environment_t *env, trng *g, int n) {
    double acc = 0;
    for (int i = 0; i < n; i++) acc += environment_pdf(env, trng_sphere(g)) * 4.0 * K_PI;
    return acc / n;
}

static void test_environment(void) {
    g_test = "environment";
    trng g = {15};
    environment_t env;
    /* Constant: nothing to importance-sample. */
    CHECK(environment_build(&env, ENV_CONSTANT, v3(0.1f, 0.2f, 0.3f), NULL, 0, 0) == 0);
    vec3 dir;
    float pdf;
    CHECK(environment_pdf(&env, v3(0, 0, 1)) == 0.0f);
    CHECK(environment_sample(&env, 0.5f, 0.5f, &dir, &pdf) == 0);
    CHECK(veq(environment_eval(&env, v3(1, 0, 0)), v3(0.1f, 0.2f, 0.3f), 0));
    environment_free(&env);

    /* Equirect with a one-texel sun: sampled pdfs agree with environment_pdf. */
    enum { W = 64, H = 32 };
    float *px = malloc(sizeof(float) * 3 * W * H);
    for (int i = 0; i < 3 * W * H; i++) px[i] = 0.05f + 0.02f * (float)((i / 3) % 7);
    for (int c = 0; c < 3; c++) px[3 * (22 * W + 40) + c] = 500.0f;
    CHECK(environment_build(&env, ENV_EQUIRECT, v3(0, 0, 0), px, W, H) == 0);
    int mismatch, n = 100000;
    int bad = env_agreement(&env, &g, n, &mismatch);
    CHECKF(bad == 0, "equirect: %d failed samples", bad);
    CHECKF(mismatch <= n / 1000, "equirect: %d of %d sampled pdfs differ from environment_pdf", mismatch, n);
    /* The sun's direction gets a much larger pdf than the sky's. */
    vec3 sun = equirect_to_direction((40 + 0.5f) / W, (22 + 0.5f) / H);
    CHECK(environment_pdf(&env, sun) > 50.0f * environment_pdf(&env, v3(0, 0, -1)));
    CHECK(environment_eval(&env, sun).x > 100.0f);
    environment_free(&env);

    /* A smooth map: the solid-angle pdf integrates to 1 over the sphere. */
    px = malloc(sizeof(float) * 3 * W * H);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            for (int c = 0; c < 3; c++)
                px[3 * (y * W + x) + c] = 1.0f + 4.0f * (float)y / H + 2.0f * sinf(2.0f * K_PI * x / W) + 2.0f;
    CHECK(environment_build(&env, ENV_EQUIRECT, v3(0, 0, 0), px, W, H) == 0);
    bad = env_agreement(&env, &g, 20000, &mismatch);
    CHECK(bad == 0 && mismatch <= 20);
    double integral = env_pdf_integral(&env, &g, 200000);
    CHECKF(CLOSE(integral, 1.0, 0.02), "equirect: int pdf = %g", integral);
    /* E[L / pdf] over its samples = int L, by uniform sampling. */
    double by_sampling = 0, by_uniform = 0;
    for (int i = 0; i < 100000; i++) {
        if (environment_sample(&env, trng_f(&g), trng_f(&g), &dir, &pdf))
            by_sampling += environment_eval(&env, dir).x / pdf;
        by_uniform += environment_eval(&env, trng_sphere(&g)).x * 4.0 * K_PI;
    }
    CHECKF(RCLOSE(by_sampling, by_uniform, 0.02), "equirect: int L %g by sampling, %g uniform",
           by_sampling / 100000, by_uniform / 100000);
    environment_free(&env);

    /* Cubemap, six 8x8 faces of different brightness. */
    enum { F = 8 };
    px = malloc(sizeof(float) * 3 * 6 * F * F);
    for (int f = 0; f < 6; f++)
        for (int i = 0; i < F * F; i++)
            for (int c = 0; c < 3; c++) px[3 * (f * F * F + i) + c] = 0.5f + (float)f + 0.1f * (float)(i % 5);
    CHECK(environment_build(&env, ENV_CUBEMAP, v3(0, 0, 0), px, F, F) == 0);
    bad = env_agreement(&env, &g, 50000, &mismatch);
    CHECKF(bad == 0, "cubemap: %d failed samples", bad);
    CHECKF(mismatch <= 50, "cubemap: %d of 50000 sampled pdfs differ from environment_pdf", mismatch);
    integral = env_pdf_integral(&env, &g, 200000);
    CHECKF(CLOSE(integral, 1.0, 0.02), "cubemap: int pdf = %g", integral);
    /* The faces are where direction_to_cube_face says. */
    CHECK(CLOSE(environment_eval(&env, v3(0, 0, 1)).x, 0.5f + 4.0f + 0.1f * 2.0f, 0.3));
    CHECK(environment_eval(&env, v3(0, 0, -1)).x > environment_eval(&env, v3(1, 0, 0)).x + 4.0f);
    environment_free(&env);
}

/* ---- Issue 22: the sampler's index past 2^32 ------------------------------- */

/* Sample x reflection rays x shadow rays reaches 2^32 within the UI's range
 * (16384 x 256 x 1024): the sub-path index must not wrap onto sample 0's
 * points, a later block of 2^32 indices is still a net, and indices below
 * 2^32 give the points they always did. */
static void test_sampler_index_past_2_32(void) {
    g_test = "sampler_index_past_2_32";
    uint32_t pixel = sobol_pixel_seed(7, 3, 4);
    sampler_t a = {pixel, 0, 16, rng_for_sample(7, 3, 4, 0)};
    sampler_t b = a;
    uint64_t wrapped = sampler_sub_index(sampler_sub_index(16384, 256, 0), 1024, 0);
    uint64_t first = sampler_sub_index(sampler_sub_index(0, 256, 0), 1024, 0);
    CHECKF(wrapped != first, "sample 16384's first shadow ray has sample 0's index %llu", (unsigned long long)first);
    int same = 0;
    for (uint32_t dim = 0; dim < 16; dim++) {
        float u0, v0, u1, v1;
        sampler_2d(&a, first, dim, &u0, &v0);
        sampler_2d(&b, wrapped, dim, &u1, &v1);
        same += u0 == u1 && v0 == v1;
    }
    CHECKF(same == 0, "%d of 16 dimensions repeat sample 0's point", same);
    /* Indices 2^32 .. 2^32 + 255 form a (0, 8, 2)-net of their own. */
    int bad = 0;
    for (uint32_t dim = 0; dim < 4; dim++) {
        unsigned char cell[256] = {0};
        for (uint32_t i = 0; i < 256; i++) {
            float u, v;
            sampler_2d(&a, (1ull << 32) + i, dim, &u, &v);
            cell[((uint32_t)(u * 16.0f) << 4) | (uint32_t)(v * 16.0f)]++;
        }
        for (int c = 0; c < 256; c++) bad += cell[c] != 1;
    }
    CHECKF(bad == 0, "%d empty or doubled 1/16 x 1/16 cells in indices 2^32 + [0, 256)", bad);
    /* Below 2^32 the sampler is the plain Sobol'-Burley sequence. */
    int moved = 0;
    for (uint32_t dim = 0; dim < 8; dim++) {
        uint32_t idx = 0xfffffff0u + dim;
        float u0, v0, u1, v1;
        sampler_2d(&a, idx, dim, &u0, &v0);
        sobol_burley_2d(pixel, idx, dim, &u1, &v1);
        moved += u0 != u1 || v0 != v1;
        moved += sampler_1d(&a, idx, dim) != sobol_burley_1d(pixel, idx, dim);
    }
    CHECKF(moved == 0, "%d points below 2^32 differ from the plain sequence", moved);
    /* The uncached dimensions (the light tree's choice) take the same
     * 64-bit index: the plain sequence below 2^32, no repeat past it. */
    int uncached_moved = 0, uncached_same = 0;
    for (uint32_t dim = 40; dim < 56; dim++) {
        uncached_moved += sampler_1d_uncached(&a, 0xfffffff0u + dim, dim) != sobol_burley_1d(pixel, 0xfffffff0u + dim, dim);
        uncached_same += sampler_1d_uncached(&a, first, dim) == sampler_1d_uncached(&a, wrapped, dim);
    }
    CHECKF(uncached_moved == 0, "%d uncached points below 2^32 differ from the plain sequence", uncached_moved);
    CHECKF(uncached_same == 0, "%d of 16 uncached dimensions repeat sample 0's point", uncached_same);
}

/* ---- Lights (issue 22): small sphere lights ----------------------------------- */

/* A sphere light seen from far away: every direction light_sample draws
 * meets the sphere, and a BSDF ray along it gets the same pdf back from
 * light_intersect, so the two MIS weights sum to one. With cos_max in float
 * both failed at r/d = 1e-3: directions outside the sphere kept its
 * radiance, and the two pdfs differed by the quantised 1 - cos_max. */
static void test_sphere_light_sample_matches_intersect(void) {
    g_test = "sphere_light_sample_matches_intersect";
    trng r = {7};
    const float ratios[] = {1e-2f, 1e-3f, 4e-4f, 1e-4f, 1e-5f};
    for (int k = 0; k < 5; k++) {
        float row[LIGHT_FLOATS] = {0};
        row[0] = LIGHT_SPHERE;
        row[1] = row[2] = row[3] = 1.0f;
        row[4] = 0.3f; row[5] = -0.2f; row[6] = 2.0f;
        row[13] = ratios[k] * 3.0f;
        light_t l;
        CHECK(light_from_row(&l, row) == 0);
        int miss = 0, pdf_off = 0, t_off = 0, n = 0;
        for (int i = 0; i < 2000; i++) {
            vec3 x = vadd(l.p, vscale(trng_sphere(&r), 3.0f));
            light_sample_t s;
            if (!light_sample(&l, x, trng_f(&r), trng_f(&r), &s)) continue;
            n++;
            CHECK(!s.delta);
            float t, pdf;
            vec3 le;
            if (!light_intersect(&l, x, s.wi, INFINITY, &t, &le, &pdf)) { miss++; continue; }
            if (!RCLOSE(pdf, s.pdf, 1e-6)) pdf_off++;
            if (!RCLOSE(t, s.dist, 1e-4)) t_off++;
        }
        /* Only the direction's float rounding (6e-8 rad) can put a sample
         * outside; light_sample drops it (0.1% of them at r/d = 1e-5). */
        CHECKF(n >= (ratios[k] >= 1e-4f ? 2000 : 1990) && miss == 0 && pdf_off == 0 && t_off == 0, "r/d %g: %d samples, %d miss, %d pdf, %d t",
               ratios[k], n, miss, pdf_off, t_off);
    }
}

/* ---- Lights (issue 24): rectangles by solid angle ------------------------------ */

/* The solid angle of triangle (a, b, c) seen from the origin, Van Oosterom
 * & Strackee 1983, in long double: a reference independent of lights.c's
 * product of the corners' half angles. */
static long double ref_tri_solid_angle(const long double a[3], const long double b[3], const long double c[3]) {
    long double la = sqrtl(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), lb = sqrtl(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
    long double lc = sqrtl(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
    long double det = a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
    long double ab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2], ac = a[0] * c[0] + a[1] * c[1] + a[2] * c[2];
    long double bc = b[0] * c[0] + b[1] * c[1] + b[2] * c[2];
    return 2.0L * atan2l(fabsl(det), la * lb * lc + ab * lc + ac * lb + bc * la);
}

/* The axis-aligned rectangle [x0, x1] x [y0, y1] in the plane z = 0, seen from o. */
static double ref_rect_solid_angle(vec3 o, double x0, double x1, double y0, double y1) {
    long double p[4][3] = {{x0 - o.x, y0 - o.y, -o.z}, {x1 - o.x, y0 - o.y, -o.z},
                           {x1 - o.x, y1 - o.y, -o.z}, {x0 - o.x, y1 - o.y, -o.z}};
    return (double)(ref_tri_solid_angle(p[0], p[1], p[2]) + ref_tri_solid_angle(p[0], p[2], p[3]));
}

/* A rectangle light sampled by solid angle from points far (S near the
 * 1e-7 floor), oblique, grazing its plane beside it (corner angles near
 * pi) and just above it (S near 2 pi): the pdf is 1 / S of the reference,
 * light_intersect along the sampled direction gives the same pdf, and the
 * points fall on a 4 x 4 grid of the light as the cells' solid angles say
 * (chi-square, Wilson-Hilferty 1e-4 quantile, Sidak over the points). */
static void test_rect_light_solid_angle(void) {
    g_test = "rect_light_solid_angle";
    float row[LIGHT_FLOATS] = {0};
    row[0] = LIGHT_RECT;
    row[1] = row[2] = row[3] = 1.0f;
    row[7] = 0.5f;   /* u: half of 1 along x */
    row[11] = 0.3f;  /* v: half of 0.6 along y; normal +z */
    light_t l;
    CHECK(light_from_row(&l, row) == 0 && l.rect_solid_angle);
    const vec3 xs[] = {{0.1f, -0.05f, 700.0f}, {3.0f, 2.0f, 1.0f}, {-0.4f, 0.2f, 0.3f},
                       {2.0f, 0.1f, 2e-3f}, {0.1f, 0.05f, 2e-3f}, {0.5f, 0.3f, 0.05f}};
    trng r = {24};
    int n = 400000;
    for (int k = 0; k < 6; k++) {
        vec3 x = xs[k];
        double S = ref_rect_solid_angle(x, -0.5, 0.5, -0.3, 0.3), e[16];
        for (int c = 0; c < 16; c++)
            e[c] = ref_rect_solid_angle(x, -0.5 + 0.25 * (c % 4), -0.25 + 0.25 * (c % 4), -0.3 + 0.15 * (c / 4),
                                        -0.15 + 0.15 * (c / 4)) / S * n;
        int hist[16] = {0}, fail = 0, pdf_off = 0, hit_off = 0;
        for (int i = 0; i < n; i++) {
            light_sample_t s;
            if (!light_sample(&l, x, trng_f(&r), trng_f(&r), &s)) { fail++; continue; }
            if (!RCLOSE(s.pdf, 1.0 / S, 2e-6)) pdf_off++;
            float t, pdf;
            vec3 le;
            if (!light_intersect(&l, x, s.wi, INFINITY, &t, &le, &pdf) || pdf != s.pdf) hit_off++;
            int a = (int)floor((s.p.x + 0.5) * 4.0), b = (int)floor((s.p.y + 0.3) / 0.15);
            hist[(a < 0 ? 0 : a > 3 ? 3 : a) + 4 * (b < 0 ? 0 : b > 3 ? 3 : b)]++;
        }
        double chi2 = 0.0;
        for (int c = 0; c < 16; c++) chi2 += (hist[c] - e[c]) * (hist[c] - e[c]) / e[c];
        double df = 15.0, z = 4.1, wa = 2.0 / (9.0 * df), q = df * pow(1.0 - wa + z * sqrt(wa), 3.0);
        /* A sample on the grid's lines may round into either cell; lights
         * along a direction rounding put just beside the light miss it. */
        CHECKF(fail == 0 && pdf_off == 0 && hit_off <= n / 10000 && chi2 < q,
               "point %d (S %.3g): %d failed, %d pdfs off 1/S, %d hits differ, chi2 %.1f (limit %.1f)", k, S, fail,
               pdf_off, hit_off, chi2, q);
    }
}

/* ---- Lights (issue 22): the light tree ------------------------------------------- */

/* A light set of n mixed lights (points, spheres, spots, rectangles,
 * ellipses, triangles, and suns when with_suns), built as the core builds it. */
static void make_many_lights(light_set_t *set, int n, int with_suns, trng *r) {
    memset(set, 0, sizeof(*set));
    set->lights = calloc((size_t)n, sizeof(light_t));
    int k = 0;
    while (k < n) {
        float row[LIGHT_FLOATS] = {0};
        int kind = (int)(trng_f(r) * 7.0f);
        row[1] = row[2] = row[3] = trng_range(r, 0.1f, 2.0f);
        row[4] = trng_range(r, -4.0f, 4.0f); row[5] = trng_range(r, -4.0f, 4.0f); row[6] = trng_range(r, 0.5f, 3.0f);
        vec3 a = vscale(trng_sphere(r), trng_range(r, 0.01f, 0.2f)), b = vscale(trng_sphere(r), trng_range(r, 0.01f, 0.2f));
        switch (kind) {
        case 0: row[0] = LIGHT_POINT; break;
        case 1: row[0] = LIGHT_SPHERE; row[13] = trng_range(r, 0.01f, 0.1f); break;
        case 2: row[0] = LIGHT_POINT; { vec3 d = trng_sphere(r); row[7] = d.x; row[8] = d.y; row[9] = d.z; }
                row[14] = trng_range(r, 0.3f, 0.95f); row[15] = 0.2f; break;  /* a spot */
        case 3: case 4: row[0] = kind == 3 ? LIGHT_RECT : LIGHT_ELLIPSE;
                row[7] = a.x; row[8] = a.y; row[9] = a.z; row[10] = b.x; row[11] = b.y; row[12] = b.z; break;
        case 5: row[0] = LIGHT_TRIANGLE;
                row[7] = a.x; row[8] = a.y; row[9] = a.z; row[10] = b.x; row[11] = b.y; row[12] = b.z; break;
        default:
            if (!with_suns || k % 50) continue;
            row[0] = LIGHT_SUN; row[7] = 0.2f; row[8] = 0.1f; row[9] = 1.0f; row[14] = 0.01f;
        }
        light_t *l = &set->lights[k];
        if (light_from_row(l, row) != 0) continue;
        if (kind == 5) {  /* a triangle's normal, as the scene's export fills it */
            l->type = LIGHT_TRIANGLE;
            l->n = vnorm(vcross(l->u, l->v));
            l->area = 0.5f * vlen(vcross(l->u, l->v));
        }
        k++;
    }
    set->count = n;
    CHECK(light_set_build(set, 10.0f) == 0);
}

/* The tree's selection pdf sums to one over all lights at any point some
 * light can reach, and light_select returns exactly light_select_prob's
 * probability for the light it chose. */
static void test_light_tree_pdf_sums_to_one(void) {
    g_test = "light_tree_pdf_sums_to_one";
    trng r = {11};
    const int sizes[] = {65, 200, 5000};
    for (int s = 0; s < 3; s++) {
        light_set_t set;
        make_many_lights(&set, sizes[s], 1, &r);
        CHECK(set.tree.node_count == 2 * (set.count - set.sun_count) - 1);
        int bad_sum = 0, bad_prob = 0, none = 0;
        rng_t rng = {5};
        for (int i = 0; i < 40; i++) {
            vec3 x = v3(trng_range(&r, -6, 6), trng_range(&r, -6, 6), trng_range(&r, -1, 3));
            double sum = 0.0;
            for (int32_t li = 0; li < set.count; li++) sum += light_select_prob(&set, x, li);
            if (sum == 0.0) none++;
            else if (!(fabs(sum - 1.0) < 1e-5)) { bad_sum++; fprintf(stderr, "sum %.9f\n", sum); }
            light_weights_t lw;
            light_weights(&set, x, &lw);
            for (int j = 0; j < 200; j++) {
                float p, ur;
                int32_t li = light_select(&set, &lw, trng_f(&r), &rng, &p, &ur);
                if (li < 0) continue;
                if (p != light_select_prob(&set, x, li)) bad_prob++;
            }
        }
        CHECKF(bad_sum == 0 && bad_prob == 0 && none < 40, "%d lights: %d sums off, %d probs differ, %d points unlit",
               sizes[s], bad_sum, bad_prob, none);
        light_set_free(&set);
    }
}

/* Chi-square of the lights the tree chooses against its pdf, at a few
 * points, 200 and 5000 lights, a million choices each. */
static void test_light_tree_chi_square(void) {
    g_test = "light_tree_chi_square";
    trng r = {12};
    const int sizes[] = {200, 5000};
    for (int s = 0; s < 2; s++) {
        light_set_t set;
        make_many_lights(&set, sizes[s], 1, &r);
        int n = set.count, draws = 1000000;
        int *count = calloc((size_t)n, sizeof(int));
        double *pdf = calloc((size_t)n, sizeof(double));
        rng_t rng = {77};
        for (int i = 0; i < 3; i++) {
            vec3 x = v3(trng_range(&r, -4, 4), trng_range(&r, -4, 4), 0.0f);
            memset(count, 0, sizeof(int) * (size_t)n);
            for (int32_t li = 0; li < n; li++) pdf[li] = light_select_prob(&set, x, li);
            light_weights_t lw;
            light_weights(&set, x, &lw);
            int misses = 0;
            for (int j = 0; j < draws; j++) {
                float p, ur;
                int32_t li = light_select(&set, &lw, trng_f(&r), &rng, &p, &ur);
                if (li < 0) misses++; else count[li]++;
            }
            /* Lights pooled into cells of expected count >= 20. */
            double chi2 = 0.0, e = 0.0, o = 0.0, total = 0.0;
            int cells = 0;
            for (int32_t li = 0; li < n; li++) {
                total += pdf[li];
                e += pdf[li] * draws;
                o += count[li];
                if (e >= 20.0 || li == n - 1) {
                    if (e > 0.0) { chi2 += (o - e) * (o - e) / e; cells++; }
                    e = o = 0.0;
                }
            }
            int df = cells - 1;
            /* Wilson-Hilferty 1e-4 upper quantile: z = 3.72. */
            double a = 2.0 / (9.0 * df), q = df * pow(1.0 - a + 3.72 * sqrt(a), 3.0);
            CHECKF(chi2 < q && misses == 0 && fabs(total - 1.0) < 1e-5,
                   "%d lights, point %d: chi2 %.1f over %d dof (limit %.1f), %d misses, pdf sum %.7f",
                   n, i, chi2, df, q, misses, total);
        }
        free(count);
        free(pdf);
        light_set_free(&set);
    }
}

/* The lights a ray crosses, walked through the tree's bounds, are every
 * light light_intersect finds on the ray among all of them. */
static void test_light_tree_ray_walk(void) {
    g_test = "light_tree_ray_walk";
    trng r = {13};
    light_set_t set;
    make_many_lights(&set, 3000, 1, &r);
    char *seen = calloc((size_t)set.count, 1);
    int missed = 0, found = 0, candidates = 0;
    for (int i = 0; i < 2000; i++) {
        vec3 o = v3(trng_range(&r, -5, 5), trng_range(&r, -5, 5), trng_range(&r, 0, 3.5f));
        vec3 d = trng_sphere(&r);
        float tmax = i % 2 ? INFINITY : trng_range(&r, 0.5f, 6.0f);
        memset(seen, 0, (size_t)set.count);
        light_cross_t it;
        light_cross_begin(&set, o, d, tmax, &it);
        for (int32_t li; (li = light_cross_next(&set, &it)) >= 0;) { seen[li] = 1; candidates++; }
        for (int32_t li = 0; li < set.count; li++) {
            float t, pdf;
            vec3 le;
            if (!light_intersect(&set.lights[li], o, d, tmax, &t, &le, &pdf)) continue;
            found++;
            if (!seen[li]) missed++;
        }
    }
    CHECKF(missed == 0 && found > 100 && candidates < 2000 * 300, "%d of %d hits missed, %d candidates",
           missed, found, candidates);
    free(seen);
    light_set_free(&set);
}

/* ---- main ---------------------------------------------------------------------- */

int main(void) {
    test_cosine_hemisphere();
    test_uniform_cone();
    test_concentric_disk();
    test_uniform_triangle();
    test_sample_discrete();
    test_frame();
    test_rng();
    test_sobol_burley();
    test_intersect_triangle();
    test_watertight();
    test_offset_ray_origin();
    test_hits_near_the_origin();
    test_bvh_vs_brute();
    test_bvh_hits_bitwise();
    test_bvh_motion_vs_brute();
    test_bvh_degenerate();
    test_bvh_build_paths();
    test_bvh_threaded_build();
    test_material_from_row();
    test_fresnel();
    test_bsdf_sample_weight();
    test_bsdf_lobes_mc();
    test_bsdf_delta();
    test_image_bilinear();
    test_image_lookup();
    test_texture_lookup_udim();
    test_equirect();
    test_cube_faces();
    test_distribution2d();
    test_environment();
    test_sampler_index_past_2_32();
    test_sphere_light_sample_matches_intersect();
    test_light_tree_pdf_sums_to_one();
    test_light_tree_chi_square();
    test_light_tree_ray_walk();
    test_rect_light_solid_angle();
    printf("%d passed, %d failed\n", g_passed, g_failed);
    return g_failed ? 1 : 0;
}
