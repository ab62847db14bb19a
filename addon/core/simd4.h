/* Four floats as one SSE register where there is SSE, else as plain C
 * (-DBVH_NO_SIMD builds the portable version on x86 too, to test it): the
 * BVH's build and traversal share them. Lane 3 is unused (kept 0); min and
 * max return the second operand when either is NaN, in both versions. */
#ifndef KAJIYA_SIMD4_H
#define KAJIYA_SIMD4_H

#include <stdint.h>
#include <string.h>

#if (defined(__SSE2__) || defined(_M_X64)) && !defined(BVH_NO_SIMD)
#define BVH_SSE 1
#include <emmintrin.h>
typedef __m128 f4;
static inline f4 f4_load(const void *p) { return _mm_loadu_ps((const float *)p); }
static inline void f4_store(float *p, f4 a) { _mm_storeu_ps(p, a); }
static inline f4 f4_set(float x, float y, float z) { return _mm_set_ps(0.0f, z, y, x); }
static inline f4 f4_splat(float x) { return _mm_set1_ps(x); }
static inline f4 f4_add(f4 a, f4 b) { return _mm_add_ps(a, b); }
static inline f4 f4_sub(f4 a, f4 b) { return _mm_sub_ps(a, b); }
static inline f4 f4_mul(f4 a, f4 b) { return _mm_mul_ps(a, b); }
static inline f4 f4_min(f4 a, f4 b) { return _mm_min_ps(a, b); }
static inline f4 f4_max(f4 a, f4 b) { return _mm_max_ps(a, b); }
static inline f4 f4_xyz(f4 a) { return _mm_and_ps(a, _mm_castsi128_ps(_mm_set_epi32(0, -1, -1, -1))); }
static inline void f4_trunc(f4 a, int32_t out[4]) { _mm_storeu_si128((__m128i *)out, _mm_cvttps_epi32(a)); }
static inline int f4_ordered(f4 a) { return _mm_movemask_ps(_mm_cmpord_ps(a, a)) == 0xF; }  /* no lane NaN */
#else
typedef struct { float v[4]; } f4;
static inline f4 f4_load(const void *p) { f4 r; memcpy(r.v, p, sizeof(r.v)); return r; }
static inline void f4_store(float *p, f4 a) { memcpy(p, a.v, sizeof(a.v)); }
static inline f4 f4_set(float x, float y, float z) { f4 r = {{x, y, z, 0.0f}}; return r; }
static inline f4 f4_splat(float x) { f4 r = {{x, x, x, x}}; return r; }
#define F4_OP(name, expr) \
    static inline f4 name(f4 a, f4 b) { f4 r; for (int k = 0; k < 4; k++) { float x = a.v[k], y = b.v[k]; r.v[k] = (expr); } return r; }
F4_OP(f4_add, x + y)
F4_OP(f4_sub, x - y)
F4_OP(f4_mul, x * y)
F4_OP(f4_min, x < y ? x : y)
F4_OP(f4_max, x > y ? x : y)
#undef F4_OP
static inline f4 f4_xyz(f4 a) { a.v[3] = 0.0f; return a; }
static inline void f4_trunc(f4 a, int32_t out[4]) { for (int k = 0; k < 4; k++) out[k] = (int32_t)a.v[k]; }
static inline int f4_ordered(f4 a) { return a.v[0] == a.v[0] && a.v[1] == a.v[1] && a.v[2] == a.v[2] && a.v[3] == a.v[3]; }
#endif

/* The index of m's lowest set bit (m != 0). */
static inline int lowest_bit64(uint64_t m) {
#if defined(__GNUC__)
    return __builtin_ctzll(m);
#else
    int k = 0;
    while (!(m & 1u)) { m >>= 1; k++; }
    return k;
#endif
}
static inline int lowest_bit(unsigned m) { return lowest_bit64(m); }

#endif
