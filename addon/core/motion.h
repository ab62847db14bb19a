/* Transform motion blur as Cycles models it (intern/cycles/util/transform.h,
 * transform_motion_decompose / transform_motion_array_interpolate): a
 * transform sampled at steps spread evenly over the shutter, each split into
 * translation, rotation quaternion and the remaining stretch (the polar
 * decomposition M = R S), interpolated per ray time in [0, 1]: translation
 * and stretch linearly, rotation by slerp. A scene without motion has none
 * of it (no steps anywhere) and never calls into it. */
#ifndef KAJIYA_MOTION_H
#define KAJIYA_MOTION_H

#include <stdint.h>

#include "kmath.h"

typedef struct {
    float t[3];            /* translation */
    float q[4];            /* rotation x, y, z, w; successive steps in one hemisphere */
    float s[9];            /* stretch, row-major: the linear part is R(q) S */
} motion_xfm_t;

/* Decomposes n 3x4 row-major transforms into d; -1 if one is not finite or
 * singular. Consecutive quaternions are made to agree in sign, so the slerp
 * takes the shorter way between steps, as Cycles does. */
int motion_decompose(const float *xfm, int32_t n, motion_xfm_t *d);
/* The 3x4 transform at time in [0, 1] of n >= 2 evenly spaced steps. */
void motion_interpolate(const motion_xfm_t *d, int32_t n, float time, float *xfm);
/* A conservative world box of the object box [lo, hi] over the whole
 * shutter: boxes at sub-times of each step interval, widened by the
 * farthest any point can move within half a sub-interval. 0, or -1 if not
 * finite. */
int motion_bounds(const motion_xfm_t *d, int32_t n, vec3 lo, vec3 hi, double out_lo[3], double out_hi[3]);

#endif
