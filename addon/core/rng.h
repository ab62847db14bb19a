/* Counter-based random numbers. A sample's stream depends only on
 * (seed, pixel, sample index), never on the thread or tile that computes it,
 * so a render is reproducible for any thread count, tile size or sample split. */
#ifndef KAJIYA_RNG_H
#define KAJIYA_RNG_H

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

#endif
