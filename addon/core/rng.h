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

/* ---- Shuffled, Owen-scrambled Sobol' points (Burley 2020, "Practical
 * Hash-based Owen Scrambling", JCGT 9(4)), padded: every 2D dimension pair
 * of a path is the first two Sobol' dimensions, with its own nested-uniform
 * shuffle of the sample index and its own Owen scramble of each coordinate,
 * all seeded by a hash of (seed, pixel, dimension). The first 2^k samples
 * of a pixel then form a (0, k, 2)-net in every pair (one point per
 * elementary interval), each coordinate is uniform (so the estimate stays
 * unbiased) and different pairs and pixels are decorrelated. Like the PCG
 * streams, a point depends only on (seed, pixel, sample index, dimension).
 * This is the "Sobol-Burley" pattern Cycles offers (kernel/sample/sobol_burley.h). */

static inline uint32_t reverse_bits(uint32_t x) {
    x = ((x & 0xaaaaaaaau) >> 1) | ((x & 0x55555555u) << 1);
    x = ((x & 0xccccccccu) >> 2) | ((x & 0x33333333u) << 2);
    x = ((x & 0xf0f0f0f0u) >> 4) | ((x & 0x0f0f0f0fu) << 4);
    x = ((x & 0xff00ff00u) >> 8) | ((x & 0x00ff00ffu) << 8);
    return (x >> 16) | (x << 16);
}

/* An Owen scramble of a bit-reversed 32-digit binary fraction: output bit i
 * depends only on input bits <= i (multiplications by even constants, an add
 * and a multiply by an odd one carry upward only), and is flipped by a hash
 * of them, which is a nested uniform scramble of the digits. Vegdahl's
 * improved Laine-Karras hash ("Building a better LK hash", 2021), the one
 * Cycles uses (reversed_bit_owen). */
static inline uint32_t owen_reversed(uint32_t n, uint32_t seed) {
    n ^= n * 0x3d20adeau;
    n += seed;
    n *= (seed >> 16) | 1u;
    n ^= n * 0x05526c56u;
    n ^= n * 0x53a22864u;
    return n;
}

/* The second Sobol' dimension of index i, bit-reversed (the form the Owen
 * hash takes): its direction numbers are the rows of Pascal's triangle mod
 * 2 (Kollig & Keller 2002, "Efficient Multidimensional Sampling"), so bit c
 * of the result is the XOR of the index bits b with C(b, c) odd, which by
 * Lucas's theorem are the b whose binary digits contain c's. That superset
 * XOR takes five shift-and-mask steps, one per digit of the bit position,
 * instead of a loop over the index's (shuffled: ~32) bits. */
static inline uint32_t sobol_dim1_reversed(uint32_t i) {
    i ^= (i >> 1) & 0x55555555u;
    i ^= (i >> 2) & 0x33333333u;
    i ^= (i >> 4) & 0x0f0f0f0fu;
    i ^= (i >> 8) & 0x00ff00ffu;
    i ^= (i >> 16) & 0x0000ffffu;
    return i;
}

/* reverse_bits of both 32-bit halves of x at once: the swaps of bits,
 * pairs and nibbles stay within each half, and a 64-bit byte swap then
 * reverses each half's bytes but also exchanges the halves, which the
 * rotation by 32 undoes. */
static inline uint64_t reverse_bits_pair(uint64_t x) {
    x = ((x & 0xaaaaaaaaaaaaaaaaull) >> 1) | ((x & 0x5555555555555555ull) << 1);
    x = ((x & 0xccccccccccccccccull) >> 2) | ((x & 0x3333333333333333ull) << 2);
    x = ((x & 0xf0f0f0f0f0f0f0f0ull) >> 4) | ((x & 0x0f0f0f0f0f0f0f0full) << 4);
#if defined(__GNUC__) || defined(__clang__)
    x = __builtin_bswap64(x);
#else
    x = ((x & 0xff00ff00ff00ff00ull) >> 8) | ((x & 0x00ff00ff00ff00ffull) << 8);
    x = ((x & 0xffff0000ffff0000ull) >> 16) | ((x & 0x0000ffff0000ffffull) << 16);
    x = (x >> 32) | (x << 32);
#endif
    return (x >> 32) | (x << 32);
}

static inline float bits_to_unit(uint32_t x) {
    return (float)(x >> 8) * (1.0f / 16777216.0f);  /* 24 bits: never 1.0 */
}

/* The per-(pixel, dimension) seeds; pixel is sobol_pixel_seed's hash. */
static inline uint32_t sobol_pixel_seed(uint32_t seed, uint32_t px, uint32_t py) {
    return pcg_hash(seed ^ 0x5bd1e995u ^ pcg_hash(px ^ pcg_hash(py ^ 0x68e31da4u)));
}

/* The shuffled index of point `index` of a dimension with hash h: a nested
 * uniform scramble with the high bits as the leading digits, so the first
 * 2^k indices go to one aligned block of 2^k, whose Sobol' points are a
 * (0, k, 2)-net (Burley 2020, section 4). The seeds of a dimension's three
 * scrambles differ by constants, as in Cycles: the hash mixes its seed. */
static inline uint32_t sobol_shuffle_reversed(uint32_t index_reversed, uint32_t h) {
    return reverse_bits(owen_reversed(index_reversed, h ^ 0xa511e9b3u));
}

static inline uint32_t sobol_dim_hash(uint32_t pixel, uint32_t dim) {
    return pcg_hash(pixel ^ pcg_hash(dim));
}

/* Point `index` of dimension pair `dim` of a pixel, in [0, 1)^2, given the
 * pair's hash h = sobol_dim_hash(pixel, dim). Dimension 0 is the van der
 * Corput radical inverse, whose bit-reversed form is the index itself. */
static inline void sobol_burley_2d_shuffled(uint32_t h, uint32_t j, float *u, float *v) {
    uint64_t uv = reverse_bits_pair((uint64_t)owen_reversed(j, h ^ 0x63d83595u) |
                                    (uint64_t)owen_reversed(sobol_dim1_reversed(j), h ^ 0x8ca1f1b5u) << 32);
    *u = bits_to_unit((uint32_t)uv);
    *v = bits_to_unit((uint32_t)(uv >> 32));
}

/* A 1D dimension: the first coordinate of its own pair (a shuffled,
 * scrambled van der Corput sequence, stratified in 1D). */
static inline float sobol_burley_1d_shuffled(uint32_t h, uint32_t j) {
    return bits_to_unit(reverse_bits(owen_reversed(j, h ^ 0x63d83595u)));
}

/* Point `index` of dimension `dim` of a pixel, without a sampler's caches. */
static inline void sobol_burley_2d(uint32_t pixel, uint32_t index, uint32_t dim, float *u, float *v) {
    uint32_t h = sobol_dim_hash(pixel, dim);
    sobol_burley_2d_shuffled(h, sobol_shuffle_reversed(reverse_bits(index), h), u, v);
}

static inline float sobol_burley_1d(uint32_t pixel, uint32_t index, uint32_t dim) {
    uint32_t h = sobol_dim_hash(pixel, dim);
    return sobol_burley_1d_shuffled(h, sobol_shuffle_reversed(reverse_bits(index), h));
}

/* One path's sampler: the pixel's Sobol' seed, the path's index among the
 * pixel's paths (the sample index, times m plus the branch after m-way
 * branching) and a PCG stream for the dimensions past the Sobol' ones.
 * dim_hash, if set, caches the pixel's dimension hashes for all its samples
 * (0: not computed yet; a true hash of 0 is just recomputed each time): they
 * depend on the pixel and dimension only, not on the sample. */
typedef struct {
    uint32_t pixel;
    uint64_t index;
    uint32_t dims;         /* dimensions below this are Sobol', the rest PCG */
    rng_t rng;
    uint32_t *dim_hash;    /* NULL, or dims entries: sobol_dim_hash(pixel, dim) once known */
    /* reverse_bits(rev_index), which every dimension's shuffle of that
     * index starts with: a path asks for one index in all its dimensions.
     * All zero is a valid entry (index 0), so initializers may leave it out. */
    uint32_t rev_index, rev_bits;
} sampler_t;

/* Index i of the n sub-paths of path `index` (its shadow rays, its
 * branches): index * n + i, n consecutive indices, so for n a power of two
 * an aligned block of the shuffled sequence, stratified among themselves.
 * In 64 bits: samples x reflection rays x shadow rays reach 2^32 within the
 * UI's range (16384 x 256 x 1024), where a 32-bit index wrapped onto the
 * first samples' points. */
static inline uint64_t sampler_sub_index(uint64_t index, uint32_t n, uint32_t i) {
    return index * n + i;
}

/* A dimension's hash for an index: the low 32 bits index the Sobol'
 * sequence, each further block of 2^32 indices gets a scramble of its own
 * (an independent randomisation of the same net), and block 0 keeps the
 * dimension's hash, so indices below 2^32 give the points they always did. */
static inline uint32_t sobol_block_hash(uint32_t h, uint64_t index) {
    uint32_t block = (uint32_t)(index >> 32);
    return block ? pcg_hash(h ^ pcg_hash(block ^ 0x2c1b3c6du)) : h;
}

static inline uint32_t sampler_dim_hash(sampler_t *s, uint32_t dim, uint64_t index) {
    uint32_t h;
    if (!s->dim_hash) {
        h = sobol_dim_hash(s->pixel, dim);
    } else {
        h = s->dim_hash[dim];
        if (!h) h = s->dim_hash[dim] = sobol_dim_hash(s->pixel, dim);
    }
    return sobol_block_hash(h, index);
}

/* A 1D Sobol' dimension past the sampler's cached ones (no cached hash),
 * with the same 64-bit index. */
static inline float sampler_1d_uncached(const sampler_t *s, uint64_t index, uint32_t dim) {
    uint32_t h = sobol_block_hash(sobol_dim_hash(s->pixel, dim), index);
    return sobol_burley_1d_shuffled(h, sobol_shuffle_reversed(reverse_bits((uint32_t)index), h));
}

static inline uint32_t sampler_index_reversed(sampler_t *s, uint32_t index) {
    if (index != s->rev_index) {
        s->rev_index = index;
        s->rev_bits = reverse_bits(index);
    }
    return s->rev_bits;
}

static inline float sampler_1d(sampler_t *s, uint64_t index, uint32_t dim) {
    if (dim >= s->dims) return rng_next(&s->rng);
    uint32_t h = sampler_dim_hash(s, dim, index);
    return sobol_burley_1d_shuffled(h, sobol_shuffle_reversed(sampler_index_reversed(s, (uint32_t)index), h));
}

static inline void sampler_2d(sampler_t *s, uint64_t index, uint32_t dim, float *u, float *v) {
    if (dim < s->dims) {
        uint32_t h = sampler_dim_hash(s, dim, index);
        sobol_burley_2d_shuffled(h, sobol_shuffle_reversed(sampler_index_reversed(s, (uint32_t)index), h), u, v);
        return;
    }
    *u = rng_next(&s->rng);
    *v = rng_next(&s->rng);
}

#endif
