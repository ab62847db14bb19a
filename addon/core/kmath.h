/* Small vector maths shared by every part of the core. */
#ifndef KAJIYA_KMATH_H
#define KAJIYA_KMATH_H

#include <math.h>
#include <stdint.h>
#include <string.h>

#define K_PI 3.14159265358979323846f
#define K_INV_PI 0.31830988618379067154f

typedef struct { float x, y, z; } vec3;

static inline vec3 v3(float x, float y, float z) { vec3 r = {x, y, z}; return r; }
static inline vec3 vadd(vec3 a, vec3 b) { return v3(a.x + b.x, a.y + b.y, a.z + b.z); }
static inline vec3 vsub(vec3 a, vec3 b) { return v3(a.x - b.x, a.y - b.y, a.z - b.z); }
static inline vec3 vmul(vec3 a, vec3 b) { return v3(a.x * b.x, a.y * b.y, a.z * b.z); }
static inline vec3 vscale(vec3 a, float s) { return v3(a.x * s, a.y * s, a.z * s); }
static inline vec3 vmadd(vec3 a, vec3 b, float s) { return v3(a.x + b.x * s, a.y + b.y * s, a.z + b.z * s); }
static inline float vdot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static inline vec3 vcross(vec3 a, vec3 b) {
    return v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline float vlen(vec3 a) { return sqrtf(vdot(a, a)); }
static inline vec3 vnorm(vec3 a) { return vscale(a, 1.0f / vlen(a)); }
static inline vec3 vneg(vec3 a) { return v3(-a.x, -a.y, -a.z); }
static inline vec3 vmin(vec3 a, vec3 b) { return v3(fminf(a.x, b.x), fminf(a.y, b.y), fminf(a.z, b.z)); }
static inline vec3 vmax(vec3 a, vec3 b) { return v3(fmaxf(a.x, b.x), fmaxf(a.y, b.y), fmaxf(a.z, b.z)); }
static inline float vget(vec3 a, int axis) { return axis == 0 ? a.x : (axis == 1 ? a.y : a.z); }
/* fmaxf and fminf without libm's call, which GCC keeps for NaN semantics:
 * glibc's result (maxss, minss) whenever b is not NaN, and b for a NaN a,
 * so the operand that may be NaN goes first. For the per-vertex callers. */
static inline float kfmax(float a, float b) { return a > b ? a : b; }
static inline float kfmin(float a, float b) { return a < b ? a : b; }
static inline float vmaxc(vec3 a) { return fmaxf(a.x, fmaxf(a.y, a.z)); }
/* x == 0.0f exactly when x is +0 or -0: the bits but the sign all clear
 * (NaN compares unequal, and has exponent bits set). One test for the
 * three, where the comparisons compile to three ordered compares. */
static inline int visblack(vec3 a) {
    uint32_t x, y, z;
    memcpy(&x, &a.x, 4);
    memcpy(&y, &a.y, 4);
    memcpy(&z, &a.z, 4);
    return ((x | y | z) & 0x7fffffffu) == 0;
}
static inline int visfinite(vec3 a) { return isfinite(a.x) && isfinite(a.y) && isfinite(a.z); }
/* Rec.709 luminance: the working space of a default Blender file. */
static inline float vluminance(vec3 a) { return 0.2126f * a.x + 0.7152f * a.y + 0.0722f * a.z; }
static inline float vavg(vec3 a) { return (a.x + a.y + a.z) * (1.0f / 3.0f); }

/* Orthonormal frame around a unit normal: Duff et al., "Building an
 * Orthonormal Basis, Revisited", JCGT 2017 (no singularity at n.z = -1). */
typedef struct { vec3 t, b, n; } frame;

static inline frame frame_from_normal(vec3 n) {
    float sign = copysignf(1.0f, n.z);
    float a = -1.0f / (sign + n.z);
    float b = n.x * n.y * a;
    frame f;
    f.t = v3(1.0f + sign * n.x * n.x * a, sign * b, -sign * n.x);
    f.b = v3(b, sign + n.y * n.y * a, -n.y);
    f.n = n;
    return f;
}
static inline vec3 frame_to_world(const frame *f, vec3 v) {
    return vadd(vadd(vscale(f->t, v.x), vscale(f->b, v.y)), vscale(f->n, v.z));
}
static inline vec3 frame_to_local(const frame *f, vec3 v) {
    return v3(vdot(v, f->t), vdot(v, f->b), vdot(v, f->n));
}

#endif
