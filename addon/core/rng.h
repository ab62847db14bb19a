/* Counter-based random numbers. A sample's stream depends only on
 * (seed, pixel, sample index), never on the thread or tile that computes it,
 * so a render is reproducible for any thread count, tile size or sample split. */
#ifndef KAJIYA_RNG_H
#define KAJIYA_RNG_H

#include <math.h>
#include <stdint.h>

typedef struct { uint32_t state; } rng_t;

/* PCG-RXS-M-XS 32-bit output permutation, used as an integer hash
 * (Jarzynski & Olano, "Hash Functions for GPU Rendering", JCGT 2020). */
static inline uint32_t pcg_hash(uint32_t v) {
    uint32_t state = v * 747796405u + 2891336453u;
    uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

static inline rng_t rng_for_sample(uint32_t seed, uint32_t px, uint32_t py, uint32_t sample) {
    rng_t r;
    r.state = pcg_hash(seed ^ pcg_hash(px ^ pcg_hash(py ^ pcg_hash(sample))));
    return r;
}

/* Uniform float in [0, 1): 24 random mantissa bits, never 1.0. */
static inline float rng_next(rng_t *r) {
    r->state = r->state * 747796405u + 2891336453u;
    uint32_t s = r->state;
    uint32_t word = ((s >> ((s >> 28u) + 4u)) ^ s) * 277803737u;
    word = (word >> 22u) ^ word;
    return (float)(word >> 8) * (1.0f / 16777216.0f);
}

/* The R4 low-discrepancy sequence (Roberts 2018: the generalised golden
 * ratio phi_4, x^5 = x + 1; alpha_i = phi_4^-i), sample k of a pixel shifted
 * by that pixel's own Cranley-Patterson rotation: film x, y and lens u, v
 * as one 4D point, so the film and lens are stratified and not correlated. It depends on the sample index alone, like the streams above,
 * so any split of the samples still adds up to the same image, and it
 * stratifies the pixel (and lens) positions that a random jitter clumps. */
static inline float rd_dim(uint32_t k, double alpha, float rotation) {
    /* k * alpha mod 1 in double keeps its digits for k up to 2^32. */
    double x = (double)k * alpha + (double)rotation;
    return (float)(x - floor(x)) * 0x1.fffffep-1f;
}
#define R4_A1 0.85667488385450016
#define R4_A2 0.73389185662712810
#define R4_A3 0.62870672103777820
#define R4_A4 0.53859725722361516

#endif
