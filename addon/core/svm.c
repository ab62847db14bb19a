#include "svm.h"
#include "microfacet.h"

/* Operand kinds of each opcode, one letter an operand word: 'i' an
 * immediate int, 's' a scalar register, 'v' a vec3 (three registers), 't'
 * a Color Ramp table (4 SVM_RAMP_SIZE float words), 'm' a 3x4 matrix
 * (12 float words). */
static const char *const op_operands[SVM_OP_COUNT] = {
    [SVM_END] = "",
    [SVM_INPUT] = "iv",
    [SVM_MATH] = "issss",
    [SVM_VECTOR_MATH] = "ivsvvvs",
    [SVM_MIX_FLOAT] = "issss",
    [SVM_MIX_VECTOR] = "ivsvv",
    [SVM_MIX_VECTOR_NU] = "ivvvv",
    [SVM_MIX_COLOR] = "iiivsvv",
    [SVM_MAP_RANGE] = "iisssssss",
    [SVM_CLAMP] = "issss",
    [SVM_RAMP] = "ivsst",
    [SVM_INVERT] = "vsv",
    [SVM_RGB_TO_BW] = "sv",
    [SVM_AVERAGE] = "sv",
    [SVM_COMBINE] = "vsss",
    [SVM_MAPPING] = "ivvvvv",
    [SVM_CHECKER] = "vsvvvs",
    [SVM_GRADIENT] = "isv",
    [SVM_IMAGE] = "ivv",
    [SVM_FRESNEL] = "ssv",
    [SVM_LAYER_WEIGHT] = "sssv",
    [SVM_TRANSFORM] = "ivvm",
    [SVM_COLOR] = "ivvssss",
    [SVM_WHITE_NOISE] = "isvvs",
    [SVM_NOISE] = "iiisvvssssssss",
    [SVM_WAVE] = "iiisvssssss",
    [SVM_MAGIC] = "ivsvss",
    [SVM_BRICK] = "iivsvvvvssssssss",
    [SVM_VORONOI] = "iiiisvvssvssssssss",
    [SVM_CURVES] = "ivsvsst",
    [SVM_FLOAT_CURVE] = "issssst",
    [SVM_VECTOR_ROTATE] = "iivvvvsv",
    [SVM_ENV_UV] = "ivv",
    [SVM_SKY] = "ivvm",
    [SVM_LIGHT_PATH] = "is",
    [SVM_SKY_PREETHAM] = "vvssssssssssssssssssss",
    [SVM_NORMAL_MAP] = "ivvs",
    [SVM_BUMP] = "ivvsssss",
    [SVM_OBJECT_VECTOR] = "ivv",
    [SVM_AOV_VALUE] = "is",
    [SVM_AOV_COLOR] = "iv",
    [SVM_IMAGE_PROJECT] = "iivv",
    [SVM_IMAGE_BOX] = "ivvvs",
    [SVM_CAMERA_POINT] = "vv",
    [SVM_CAMERA_WINDOW] = "vv",
    [SVM_SKY_HOSEK] = "vvssssssssssssssssssssssssssssssss",
    [SVM_LOBE_PARAM] = "iis",
    [SVM_LOBE_PARAM3] = "iiv",
    [SVM_LOBE_NORMAL] = "iv",
};

static int validate_one(const int32_t *p, int64_t avail, const char **why) {
    if (avail < SVM_HEADER) { *why = "program header past the end"; return -1; }
    int32_t nregs = p[0], nconst = p[1], len = p[2];
    if (nregs < 0 || nregs > SVM_MAX_REGS || nconst < 0 || nconst > nregs || len < 1 ||
        (int64_t)SVM_HEADER + nconst + len > avail) {
        *why = "program sizes out of range";
        return -1;
    }
    for (int i = 0; i < MAX_LOBES; i++) {
        int32_t c = p[3 + 2 * i], r = p[4 + 2 * i];
        if (c < -1 || c > nregs - 3 || r < -1 || r > nregs - 1) { *why = "lobe register out of range"; return -1; }
    }
    if (p[SVM_HEADER_NORMAL] < -1 || p[SVM_HEADER_NORMAL] > nregs - 3) { *why = "normal register out of range"; return -1; }
    int32_t tr = p[SVM_HEADER_TRANSPARENT];
    if (tr < -1 || tr > nregs - 3) { *why = "transparent register out of range"; return -1; }
    int32_t er = p[SVM_HEADER_EMISSION];
    if (er < -1 || er > nregs - 3) { *why = "emission register out of range"; return -1; }
    const int32_t *code = p + SVM_HEADER + nconst;
    int32_t pc = 0;
    for (;;) {
        if (pc >= len) { *why = "program without an end"; return -1; }
        int32_t op = code[pc++];
        if (op < 0 || op >= SVM_OP_COUNT || !op_operands[op]) { *why = "unknown opcode"; return -1; }
        if (op == SVM_END) return 0;
        for (const char *k = op_operands[op]; *k; k++) {
            if (*k == 't' || *k == 'm') {
                int32_t words = *k == 't' ? 4 * SVM_RAMP_SIZE : 12;
                if (len - pc < words) { *why = "inline table past the end"; return -1; }
                pc += words;
                continue;
            }
            if (pc >= len) { *why = "operands past the end"; return -1; }
            int32_t a = code[pc++];
            if ((*k == 's' && (a < 0 || a >= nregs)) || (*k == 'v' && (a < 0 || a > nregs - 3))) {
                *why = "register out of range";
                return -1;
            }
        }
    }
}

int svm_validate(const int32_t *code, int64_t len, const int32_t *offset, int32_t count, const char **why) {
    for (int32_t m = 0; m < count; m++) {
        if (offset[m] < 0) continue;
        if (offset[m] >= len) { *why = "program offset past the code"; return -1; }
        if (validate_one(code + offset[m], len - offset[m], why)) return -1;
    }
    return 0;
}

/* ---- the nodes' maths (Blender's node definitions; Cycles' svm_math,
 * svm_vector_math, svm_mix, svm_map_range, svm_mapping, svm_checker) ---- */

static inline float safe_div(float a, float b) { return b != 0.0f ? a / b : 0.0f; }
static inline float safe_mod(float a, float b) { return b != 0.0f ? fmodf(a, b) : 0.0f; }
static inline float fract(float a) { return a - floorf(a); }
static inline float clamp01(float a) { return fminf(fmaxf(a, 0.0f), 1.0f); }
static inline float lerpf(float a, float b, float t) { return a + (b - a) * t; }

/* Wraps value into [min, max), both ways round. */
static inline float wrapf(float value, float max, float min) {
    float range = max - min;
    return range != 0.0f ? value - range * floorf((value - min) / range) : min;
}
static inline float pingpongf(float a, float b) {
    return b != 0.0f ? fabsf(fract((a - b) / (2.0f * b)) * 2.0f * b - b) : 0.0f;
}
/* Polynomial smooth minimum of distance c (Inigo Quilez). */
static inline float smoothminf(float a, float b, float c) {
    if (c == 0.0f) return fminf(a, b);
    float h = fmaxf(c - fabsf(a - b), 0.0f) / c;
    return fminf(a, b) - h * h * h * c * (1.0f / 6.0f);
}

/* ShaderNodeMath's operations, in shader_graph.MATH_OPS's order. */
enum {
    M_ADD, M_SUBTRACT, M_MULTIPLY, M_DIVIDE, M_MULTIPLY_ADD, M_POWER, M_LOGARITHM, M_SQRT, M_INVERSE_SQRT,
    M_ABSOLUTE, M_EXPONENT, M_MINIMUM, M_MAXIMUM, M_LESS_THAN, M_GREATER_THAN, M_SIGN, M_COMPARE,
    M_SMOOTH_MIN, M_SMOOTH_MAX, M_ROUND, M_FLOOR, M_CEIL, M_TRUNC, M_FRACT, M_MODULO, M_FLOORED_MODULO,
    M_WRAP, M_SNAP, M_PINGPONG, M_SINE, M_COSINE, M_TANGENT, M_ARCSINE, M_ARCCOSINE, M_ARCTANGENT,
    M_ARCTAN2, M_SINH, M_COSH, M_TANH, M_RADIANS, M_DEGREES
};

static float math_op(int32_t op, float a, float b, float c) {
    switch (op) {
    case M_ADD: return a + b;
    case M_SUBTRACT: return a - b;
    case M_MULTIPLY: return a * b;
    case M_DIVIDE: return safe_div(a, b);
    case M_MULTIPLY_ADD: return a * b + c;
    case M_POWER:
        /* A negative base only to an integer power (Cycles' safe_powf). */
        if (a < 0.0f && b != floorf(b)) return 0.0f;
        return powf(a, b);
    case M_LOGARITHM: return (a > 0.0f && b > 0.0f) ? safe_div(logf(a), logf(b)) : 0.0f;
    case M_SQRT: return a > 0.0f ? sqrtf(a) : 0.0f;
    case M_INVERSE_SQRT: return a > 0.0f ? 1.0f / sqrtf(a) : 0.0f;
    case M_ABSOLUTE: return fabsf(a);
    case M_EXPONENT: return expf(a);
    case M_MINIMUM: return fminf(a, b);
    case M_MAXIMUM: return fmaxf(a, b);
    case M_LESS_THAN: return a < b ? 1.0f : 0.0f;
    case M_GREATER_THAN: return a > b ? 1.0f : 0.0f;
    case M_SIGN: return a > 0.0f ? 1.0f : (a < 0.0f ? -1.0f : 0.0f);
    case M_COMPARE: return (a == b || fabsf(a - b) <= fmaxf(c, 1.1920929e-7f)) ? 1.0f : 0.0f;
    case M_SMOOTH_MIN: return smoothminf(a, b, c);
    case M_SMOOTH_MAX: return -smoothminf(-a, -b, c);
    case M_ROUND: return floorf(a + 0.5f);
    case M_FLOOR: return floorf(a);
    case M_CEIL: return ceilf(a);
    case M_TRUNC: return a >= 0.0f ? floorf(a) : ceilf(a);
    case M_FRACT: return a - floorf(a);
    case M_MODULO: return safe_mod(a, b);
    case M_FLOORED_MODULO: return b != 0.0f ? a - floorf(a / b) * b : 0.0f;
    case M_WRAP: return wrapf(a, b, c);
    case M_SNAP: return floorf(safe_div(a, b)) * b;
    case M_PINGPONG: return pingpongf(a, b);
    case M_SINE: return sinf(a);
    case M_COSINE: return cosf(a);
    case M_TANGENT: return tanf(a);
    case M_ARCSINE: return asinf(fminf(fmaxf(a, -1.0f), 1.0f));
    case M_ARCCOSINE: return acosf(fminf(fmaxf(a, -1.0f), 1.0f));
    case M_ARCTANGENT: return atanf(a);
    case M_ARCTAN2: return atan2f(a, b);
    case M_SINH: return sinhf(a);
    case M_COSH: return coshf(a);
    case M_TANH: return tanhf(a);
    case M_RADIANS: return a * (K_PI / 180.0f);
    case M_DEGREES: return a * (180.0f / K_PI);
    default: return 0.0f;
    }
}

/* ShaderNodeVectorMath's operations, in shader_graph.VECTOR_MATH_OPS's order. */
enum {
    V_ADD, V_SUBTRACT, V_MULTIPLY, V_DIVIDE, V_MULTIPLY_ADD, V_CROSS_PRODUCT, V_PROJECT, V_REFLECT,
    V_REFRACT, V_FACEFORWARD, V_DOT_PRODUCT, V_DISTANCE, V_LENGTH, V_SCALE, V_NORMALIZE, V_ABSOLUTE,
    V_POWER, V_SIGN, V_MINIMUM, V_MAXIMUM, V_FLOOR, V_CEIL, V_FRACTION, V_MODULO, V_WRAP, V_SNAP,
    V_SINE, V_COSINE, V_TANGENT
};

static inline vec3 safe_normalize(vec3 a) {
    float l = vlen(a);
    return l > 0.0f ? vscale(a, 1.0f / l) : v3(0, 0, 0);
}
static inline vec3 per_axis(float (*f)(float, float), vec3 a, vec3 b) {
    return v3(f(a.x, b.x), f(a.y, b.y), f(a.z, b.z));
}
static float power_f(float a, float b) { return math_op(M_POWER, a, b, 0.0f); }
static float sign_f(float a, float b) { (void)b; return math_op(M_SIGN, a, 0.0f, 0.0f); }
static float floor_mod_f(float a, float b) { return math_op(M_MODULO, a, b, 0.0f); }
static float snap_f(float a, float b) { return math_op(M_SNAP, a, b, 0.0f); }

static void vector_math_op(int32_t op, vec3 a, vec3 b, vec3 c, float s, vec3 *out, float *value) {
    *out = v3(0, 0, 0);
    *value = 0.0f;
    switch (op) {
    case V_ADD: *out = vadd(a, b); break;
    case V_SUBTRACT: *out = vsub(a, b); break;
    case V_MULTIPLY: *out = vmul(a, b); break;
    case V_DIVIDE: *out = v3(safe_div(a.x, b.x), safe_div(a.y, b.y), safe_div(a.z, b.z)); break;
    case V_MULTIPLY_ADD: *out = vadd(vmul(a, b), c); break;
    case V_CROSS_PRODUCT: *out = vcross(a, b); break;
    case V_PROJECT: {
        float bb = vdot(b, b);
        *out = bb != 0.0f ? vscale(b, vdot(a, b) / bb) : v3(0, 0, 0);
        break;
    }
    case V_REFLECT: {
        vec3 n = safe_normalize(b);
        *out = vsub(a, vscale(n, 2.0f * vdot(n, a)));
        break;
    }
    case V_REFRACT: {
        /* GLSL's refract(I, N, eta), the normal normalised. */
        vec3 n = safe_normalize(b);
        float d = vdot(n, a), k = 1.0f - s * s * (1.0f - d * d);
        *out = k < 0.0f ? v3(0, 0, 0) : vsub(vscale(a, s), vscale(n, s * d + sqrtf(k)));
        break;
    }
    case V_FACEFORWARD: *out = vdot(c, b) < 0.0f ? a : vneg(a); break;
    case V_DOT_PRODUCT: *value = vdot(a, b); break;
    case V_DISTANCE: *value = vlen(vsub(a, b)); break;
    case V_LENGTH: *value = vlen(a); break;
    case V_SCALE: *out = vscale(a, s); break;
    case V_NORMALIZE: *out = safe_normalize(a); break;
    case V_ABSOLUTE: *out = v3(fabsf(a.x), fabsf(a.y), fabsf(a.z)); break;
    case V_POWER: *out = per_axis(power_f, a, b); break;
    case V_SIGN: *out = per_axis(sign_f, a, b); break;
    case V_MINIMUM: *out = vmin(a, b); break;
    case V_MAXIMUM: *out = vmax(a, b); break;
    case V_FLOOR: *out = v3(floorf(a.x), floorf(a.y), floorf(a.z)); break;
    case V_CEIL: *out = v3(ceilf(a.x), ceilf(a.y), ceilf(a.z)); break;
    case V_FRACTION: *out = v3(fract(a.x), fract(a.y), fract(a.z)); break;
    case V_MODULO: *out = per_axis(floor_mod_f, a, b); break;
    case V_WRAP: *out = v3(wrapf(a.x, b.x, c.x), wrapf(a.y, b.y, c.y), wrapf(a.z, b.z, c.z)); break;
    case V_SNAP: *out = per_axis(snap_f, a, b); break;
    case V_SINE: *out = v3(sinf(a.x), sinf(a.y), sinf(a.z)); break;
    case V_COSINE: *out = v3(cosf(a.x), cosf(a.y), cosf(a.z)); break;
    case V_TANGENT: *out = v3(tanf(a.x), tanf(a.y), tanf(a.z)); break;
    default: break;
    }
}

/* One channel of Blender's colour blend modes (ramp_blend), t the factor. */
static float blend_channel(int32_t mode, float a, float b, float t) {
    float tm = 1.0f - t;
    switch (mode) {
    case MIX_BLEND: return tm * a + t * b;
    case MIX_ADD: return a + t * b;
    case MIX_MULTIPLY: return a * (tm + t * b);
    case MIX_SUBTRACT: return a - t * b;
    case MIX_SCREEN: return 1.0f - (tm + t * (1.0f - b)) * (1.0f - a);
    case MIX_OVERLAY:
        return a < 0.5f ? a * (tm + 2.0f * t * b) : 1.0f - (tm + 2.0f * t * (1.0f - b)) * (1.0f - a);
    case MIX_DIFFERENCE: return tm * a + t * fabsf(a - b);
    case MIX_LIGHTEN: return tm * a + t * fmaxf(a, b);
    case MIX_DARKEN: return tm * a + t * fminf(a, b);
    case MIX_DIVIDE: return b != 0.0f ? tm * a + t * a / b : a;
    case MIX_EXCLUSION: return fmaxf(tm * a + t * (a + b - 2.0f * a * b), 0.0f);
    case MIX_SOFT_LIGHT: {
        float screen = 1.0f - (1.0f - b) * (1.0f - a);
        return tm * a + t * ((1.0f - a) * b * a + a * screen);
    }
    case MIX_LINEAR_LIGHT: return a + t * (2.0f * b - 1.0f);
    default: return a;
    }
}

static inline float smoothstepf(float e0, float e1, float x) {
    if (x < e0) return 0.0f;
    if (x >= e1) return 1.0f;
    float t = (x - e0) / (e1 - e0);
    return t * t * (3.0f - 2.0f * t);
}
static inline float smootherstepf(float e0, float e1, float x) {
    float t = clamp01(safe_div(x - e0, e1 - e0));
    return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f);
}

enum { MAP_LINEAR = 0, MAP_STEPPED, MAP_SMOOTHSTEP, MAP_SMOOTHERSTEP };

static float map_range(int32_t type, int clamp, float v, float fmin, float fmax, float tmin, float tmax, float steps) {
    float f;
    switch (type) {
    case MAP_STEPPED:
        f = safe_div(v - fmin, fmax - fmin);
        f = steps > 0.0f ? floorf(f * (steps + 1.0f)) / steps : 0.0f;
        break;
    case MAP_SMOOTHSTEP:
        f = fmin > fmax ? 1.0f - smoothstepf(fmax, fmin, v) : smoothstepf(fmin, fmax, v);
        break;
    case MAP_SMOOTHERSTEP:
        f = fmin > fmax ? 1.0f - smootherstepf(fmax, fmin, v) : smootherstepf(fmin, fmax, v);
        break;
    default:
        f = safe_div(v - fmin, fmax - fmin);
        break;
    }
    float r = tmin + f * (tmax - tmin);
    if (clamp && (type == MAP_LINEAR || type == MAP_STEPPED))
        r = tmin > tmax ? fminf(fmaxf(r, tmax), tmin) : fminf(fmaxf(r, tmin), tmax);
    return r;
}

/* Blender's XYZ Euler rotation, R = Rz Ry Rx, applied to v (or its
 * transpose, the inverse). */
static vec3 euler_rotate(vec3 e, vec3 v, int inverse) {
    float cx = cosf(e.x), sx = sinf(e.x), cy = cosf(e.y), sy = sinf(e.y), cz = cosf(e.z), sz = sinf(e.z);
    vec3 r0 = v3(cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz);
    vec3 r1 = v3(cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz);
    vec3 r2 = v3(-sy, cy * sx, cy * cx);
    if (!inverse) return v3(vdot(r0, v), vdot(r1, v), vdot(r2, v));
    return vadd(vadd(vscale(r0, v.x), vscale(r1, v.y)), vscale(r2, v.z));
}

enum { MAPPING_POINT = 0, MAPPING_TEXTURE, MAPPING_VECTOR, MAPPING_NORMAL };

static vec3 mapping(int32_t type, vec3 v, vec3 loc, vec3 rot, vec3 scale) {
    switch (type) {
    case MAPPING_TEXTURE: {
        vec3 p = euler_rotate(rot, vsub(v, loc), 1);
        return v3(safe_div(p.x, scale.x), safe_div(p.y, scale.y), safe_div(p.z, scale.z));
    }
    case MAPPING_VECTOR: return euler_rotate(rot, vmul(v, scale), 0);
    case MAPPING_NORMAL:
        return safe_normalize(euler_rotate(rot, v3(safe_div(v.x, scale.x), safe_div(v.y, scale.y), safe_div(v.z, scale.z)), 0));
    default: return vadd(euler_rotate(rot, vmul(v, scale), 0), loc);
    }
}

/* 1 on the cells whose integer coordinates' parities agree as Blender's
 * checker draws them; the small bias keeps unit coordinates off the edge. */
static float checker(vec3 p) {
    float c[3] = {p.x, p.y, p.z};
    int parity[3];
    for (int i = 0; i < 3; i++) {
        float f = floorf((c[i] + 1e-6f) * 0.999999f);
        /* |floor| mod 2 without an int conversion of a huge float. */
        parity[i] = isfinite(f) ? (int)fmodf(fabsf(f), 2.0f) : 0;
    }
    return ((parity[0] == parity[1]) == parity[2]) ? 1.0f : 0.0f;
}

enum { GRADIENT_LINEAR = 0, GRADIENT_QUADRATIC, GRADIENT_EASING, GRADIENT_DIAGONAL, GRADIENT_SPHERICAL,
       GRADIENT_QUADRATIC_SPHERE, GRADIENT_RADIAL };

static float gradient(int32_t type, vec3 p) {
    float r;
    switch (type) {
    case GRADIENT_LINEAR: r = p.x; break;
    case GRADIENT_QUADRATIC: r = fmaxf(p.x, 0.0f); r *= r; break;
    case GRADIENT_EASING: { float t = clamp01(p.x); r = t * t * (3.0f - 2.0f * t); break; }
    case GRADIENT_DIAGONAL: r = 0.5f * (p.x + p.y); break;
    case GRADIENT_RADIAL: r = atan2f(p.y, p.x) / (2.0f * K_PI) + 0.5f; break;
    default: {
        /* The bias gives exactly 0 on a unit sphere whatever the rounding. */
        float s = fmaxf(0.999999f - vlen(p), 0.0f);
        r = type == GRADIENT_QUADRATIC_SPHERE ? s * s : s;
        break;
    }
    }
    return clamp01(r);
}

/* Hexcone HSV and bi-cone HSL, hue in [0, 1) (Smith 1978; Blender's
 * rgb_to_hsv / hsv_to_rgb, rgb_to_hsl / hsl_to_rgb). */
static vec3 rgb_to_hsv(vec3 c) {
    float mx = fmaxf(c.x, fmaxf(c.y, c.z)), mn = fminf(c.x, fminf(c.y, c.z)), d = mx - mn;
    float s = mx != 0.0f ? d / mx : 0.0f, h = 0.0f;
    if (s != 0.0f) {
        vec3 k = vscale(vsub(v3(mx, mx, mx), c), 1.0f / d);
        if (c.x == mx) h = k.z - k.y;
        else if (c.y == mx) h = 2.0f + k.x - k.z;
        else h = 4.0f + k.y - k.x;
        h /= 6.0f;
        if (h < 0.0f) h += 1.0f;
    }
    return v3(h, s, mx);
}

static vec3 hsv_to_rgb(vec3 hsv) {
    float h = hsv.x, s = hsv.y, v = hsv.z;
    if (s == 0.0f) return v3(v, v, v);
    if (h == 1.0f) h = 0.0f;
    h *= 6.0f;
    float i = floorf(h), f = h - i;
    float p = v * (1.0f - s), q = v * (1.0f - s * f), t = v * (1.0f - s * (1.0f - f));
    switch ((int)fminf(fmaxf(i, 0.0f), 5.0f)) {
    case 0: return v3(v, t, p);
    case 1: return v3(q, v, p);
    case 2: return v3(p, v, t);
    case 3: return v3(p, q, v);
    case 4: return v3(t, p, v);
    default: return v3(v, p, q);
    }
}

static vec3 rgb_to_hsl(vec3 c) {
    float mx = fmaxf(c.x, fmaxf(c.y, c.z)), mn = fminf(c.x, fminf(c.y, c.z)), l = 0.5f * (mx + mn);
    if (mx == mn) return v3(0.0f, 0.0f, l);
    float d = mx - mn, s = l > 0.5f ? d / (2.0f - mx - mn) : d / (mx + mn), h;
    if (mx == c.x) h = (c.y - c.z) / d + (c.y < c.z ? 6.0f : 0.0f);
    else if (mx == c.y) h = (c.z - c.x) / d + 2.0f;
    else h = (c.x - c.y) / d + 4.0f;
    return v3(h / 6.0f, s, l);
}

static vec3 hsl_to_rgb(vec3 hsl) {
    float h = hsl.x, s = hsl.y, l = hsl.z;
    float r = clamp01(fabsf(h * 6.0f - 3.0f) - 1.0f), g = clamp01(2.0f - fabsf(h * 6.0f - 2.0f)),
          b = clamp01(2.0f - fabsf(h * 6.0f - 4.0f));
    float chroma = (1.0f - fabsf(2.0f * l - 1.0f)) * s;
    return v3((r - 0.5f) * chroma + l, (g - 0.5f) * chroma + l, (b - 0.5f) * chroma + l);
}

static vec3 color_op(int32_t kind, vec3 c, float a, float b, float h, float fac) {
    switch (kind) {
    case SVM_COLOR_GAMMA:
        if (a == 0.0f) return v3(1.0f, 1.0f, 1.0f);
        return v3(c.x > 0.0f ? powf(c.x, a) : c.x, c.y > 0.0f ? powf(c.y, a) : c.y, c.z > 0.0f ? powf(c.z, a) : c.z);
    case SVM_COLOR_BRIGHT_CONTRAST: {
        /* Slope 1 + contrast about mid-grey, then the brightness offset. */
        float k = 1.0f + b, o = a - 0.5f * b;
        return vmax(v3(k * c.x + o, k * c.y + o, k * c.z + o), v3(0, 0, 0));
    }
    case SVM_COLOR_HSV_ADJUST: {
        /* a = hue (0.5: unchanged), b = saturation, h = value. */
        vec3 hsv = rgb_to_hsv(c);
        hsv.x = fract(hsv.x + a + 0.5f);
        hsv.y = clamp01(hsv.y * b);
        hsv.z *= h;
        vec3 o = hsv_to_rgb(hsv);
        return vmax(v3(lerpf(c.x, o.x, fac), lerpf(c.y, o.y, fac), lerpf(c.z, o.z, fac)), v3(0, 0, 0));
    }
    case SVM_COLOR_RGB_TO_HSV: return rgb_to_hsv(c);
    case SVM_COLOR_HSV_TO_RGB: return hsv_to_rgb(c);
    case SVM_COLOR_RGB_TO_HSL: return rgb_to_hsl(c);
    case SVM_COLOR_HSL_TO_RGB: return hsl_to_rgb(c);
    default: return c;
    }
}

/* Bob Jenkins' lookup3 hash (burtleburtle.net/bob/c/lookup3.c) of up to
 * four 32-bit words, the hash behind every Blender procedural pattern:
 * words enter a, b, c (mixed once when a fourth follows), then the final
 * avalanche; c is the hash. Floats are hashed by their bits. */
static inline uint32_t rotl32(uint32_t x, int k) { return (x << k) | (x >> (32 - k)); }

static uint32_t jenkins_hash(const uint32_t *k, int n) {
    uint32_t a, b, c;
    a = b = c = 0xdeadbeefu + ((uint32_t)n << 2) + 13u;
    if (n == 4) {
        a += k[0]; b += k[1]; c += k[2];
        a -= c; a ^= rotl32(c, 4); c += b;
        b -= a; b ^= rotl32(a, 6); a += c;
        c -= b; c ^= rotl32(b, 8); b += a;
        a -= c; a ^= rotl32(c, 16); c += b;
        b -= a; b ^= rotl32(a, 19); a += c;
        c -= b; c ^= rotl32(b, 4); b += a;
        a += k[3];
    } else {
        if (n > 2) c += k[2];
        if (n > 1) b += k[1];
        a += k[0];
    }
    c ^= b; c -= rotl32(b, 14);
    a ^= c; a -= rotl32(c, 11);
    b ^= a; b -= rotl32(a, 25);
    c ^= b; c -= rotl32(b, 16);
    a ^= c; a -= rotl32(c, 4);
    b ^= a; b -= rotl32(a, 14);
    c ^= b; c -= rotl32(b, 24);
    return c;
}

/* A float in [0, 1] from n floats' bits. */
static float hash_floats(const float *f, int n) {
    uint32_t k[4];
    memcpy(k, f, sizeof(float) * (size_t)n);
    return (float)jenkins_hash(k, n) * (1.0f / (float)0xFFFFFFFFu);
}

/* White Noise: the hash of the input's coordinates, and for the colour two
 * more hashes with a constant 1 and 2 in a further (or permuted) slot, as
 * Blender's hash_float*_to_float3 arrange them. */
static void white_noise(int32_t dims, vec3 p, float w, float *value, vec3 *color) {
    float k[4];
    switch (dims) {
    case 1: {
        k[0] = w;
        *value = hash_floats(k, 1);
        k[1] = 1.0f; float g = hash_floats(k, 2);
        k[1] = 2.0f; float b = hash_floats(k, 2);
        *color = v3(*value, g, b);
        break;
    }
    case 2: {
        k[0] = p.x; k[1] = p.y;
        *value = hash_floats(k, 2);
        k[2] = 1.0f; float g = hash_floats(k, 3);
        k[2] = 2.0f; float b = hash_floats(k, 3);
        *color = v3(*value, g, b);
        break;
    }
    case 4: {
        float q[4] = {p.x, p.y, p.z, w};
        *value = hash_floats(q, 4);
        float g4[4] = {q[2], q[0], q[3], q[1]}, b4[4] = {q[3], q[2], q[1], q[0]};
        *color = v3(*value, hash_floats(g4, 4), hash_floats(b4, 4));
        break;
    }
    default: {
        k[0] = p.x; k[1] = p.y; k[2] = p.z;
        *value = hash_floats(k, 3);
        k[3] = 1.0f; float g = hash_floats(k, 4);
        k[3] = 2.0f; float b = hash_floats(k, 4);
        *color = v3(*value, g, b);
        break;
    }
    }
}

/* ---- Perlin noise and its fractals, as Blender draws them (Perlin 2002's
 * quintic fade and gradient sets; the lattice hashed by jenkins_hash of the
 * integer cell; Blender's per-dimension output scales; the fractal sums
 * of Musgrave's "Texturing and Modeling", 4.x's Noise node types) ---- */

/* jenkins_hash of four keys at once, lane by lane (the same words,
 * rotations and order), k[w][lane] word w of lane's key: a corner's hash is
 * the bulk of a Perlin lookup, and the 2^n corners' are independent. */
#if (defined(__SSE2__) || defined(_M_X64)) && !defined(BVH_NO_SIMD)
#include <emmintrin.h>
typedef __m128i u4;
static inline u4 u4_load(const uint32_t *p) { return _mm_loadu_si128((const __m128i *)p); }
static inline u4 u4_splat(uint32_t x) { return _mm_set1_epi32((int)x); }
static inline u4 u4_add(u4 a, u4 b) { return _mm_add_epi32(a, b); }
static inline u4 u4_sub(u4 a, u4 b) { return _mm_sub_epi32(a, b); }
static inline u4 u4_xor(u4 a, u4 b) { return _mm_xor_si128(a, b); }
#define U4_ROTL(x, k) _mm_or_si128(_mm_slli_epi32((x), (k)), _mm_srli_epi32((x), 32 - (k)))
static inline void u4_store(uint32_t *p, u4 a) { _mm_storeu_si128((__m128i *)p, a); }
#else
typedef struct { uint32_t v[4]; } u4;
static inline u4 u4_load(const uint32_t *p) { u4 r; memcpy(r.v, p, sizeof(r.v)); return r; }
static inline u4 u4_splat(uint32_t x) { u4 r = {{x, x, x, x}}; return r; }
#define U4_OP(name, expr) \
    static inline u4 name(u4 a, u4 b) { u4 r; for (int i = 0; i < 4; i++) { uint32_t x = a.v[i], y = b.v[i]; r.v[i] = (expr); } return r; }
U4_OP(u4_add, x + y)
U4_OP(u4_sub, x - y)
U4_OP(u4_xor, x ^ y)
#undef U4_OP
static inline u4 u4_rotl(u4 a, int k) { for (int i = 0; i < 4; i++) a.v[i] = rotl32(a.v[i], k); return a; }
#define U4_ROTL(x, k) u4_rotl((x), (k))
static inline void u4_store(uint32_t *p, u4 a) { memcpy(p, a.v, sizeof(a.v)); }
#endif

static inline void jenkins_hash4(uint32_t k[4][4], int n, uint32_t out[4]) {
    u4 a, b, c;
    a = b = c = u4_splat(0xdeadbeefu + ((uint32_t)n << 2) + 13u);
    if (n == 4) {
        a = u4_add(a, u4_load(k[0])); b = u4_add(b, u4_load(k[1])); c = u4_add(c, u4_load(k[2]));
        a = u4_sub(a, c); a = u4_xor(a, U4_ROTL(c, 4)); c = u4_add(c, b);
        b = u4_sub(b, a); b = u4_xor(b, U4_ROTL(a, 6)); a = u4_add(a, c);
        c = u4_sub(c, b); c = u4_xor(c, U4_ROTL(b, 8)); b = u4_add(b, a);
        a = u4_sub(a, c); a = u4_xor(a, U4_ROTL(c, 16)); c = u4_add(c, b);
        b = u4_sub(b, a); b = u4_xor(b, U4_ROTL(a, 19)); a = u4_add(a, c);
        c = u4_sub(c, b); c = u4_xor(c, U4_ROTL(b, 4)); b = u4_add(b, a);
        a = u4_add(a, u4_load(k[3]));
    } else {
        if (n > 2) c = u4_add(c, u4_load(k[2]));
        if (n > 1) b = u4_add(b, u4_load(k[1]));
        a = u4_add(a, u4_load(k[0]));
    }
    c = u4_xor(c, b); c = u4_sub(c, U4_ROTL(b, 14));
    a = u4_xor(a, c); a = u4_sub(a, U4_ROTL(c, 11));
    b = u4_xor(b, a); b = u4_sub(b, U4_ROTL(a, 25));
    c = u4_xor(c, b); c = u4_sub(c, U4_ROTL(b, 16));
    a = u4_xor(a, c); a = u4_sub(a, U4_ROTL(c, 4));
    b = u4_xor(b, a); b = u4_sub(b, U4_ROTL(a, 14));
    c = u4_xor(c, b); c = u4_sub(c, U4_ROTL(b, 24));
    u4_store(out, c);
}

static inline float fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }

/* The gradient of the corner with hash h, dotted with the offset f. */
static inline float gradient_dot(uint32_t hash, const float *f, int n) {
    switch (n) {
    case 1: {
        int h = (int)(hash & 15u);
        float g = (float)(1 + (h & 7));
        return ((h & 8) ? -g : g) * f[0];
    }
    case 2: {
        int h = (int)(hash & 7u);
        float u = h < 4 ? f[0] : f[1], v = 2.0f * (h < 4 ? f[1] : f[0]);
        return ((h & 1) ? -u : u) + ((h & 2) ? -v : v);
    }
    case 3: {
        /* u = f[h < 8 ? 0 : 1], v = f[h < 4 ? 1 : h == 12 || h == 14 ? 0 : 2],
         * negated by bits 0 and 1 (a sign flip, as the minus is). */
        static const uint8_t iu[16] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1};
        static const uint8_t iv[16] = {1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2, 2, 0, 2, 0, 2};
        uint32_t h = hash & 15u, u, v;
        memcpy(&u, &f[iu[h]], 4);
        memcpy(&v, &f[iv[h]], 4);
        u ^= (h & 1u) << 31;
        v ^= (h & 2u) << 30;
        float fu, fv;
        memcpy(&fu, &u, 4);
        memcpy(&fv, &v, 4);
        return fu + fv;
    }
    default: {
        int h = (int)(hash & 31u);
        float u = h < 24 ? f[0] : f[1], v = h < 16 ? f[1] : f[2], s = h < 8 ? f[2] : f[3];
        return ((h & 1) ? -u : u) + ((h & 2) ? -v : v) + ((h & 4) ? -s : s);
    }
    }
}

/* Signed Perlin noise of n dimensions, about [-1, 1]; each coordinate
 * wrapped every 1e5 first, where float still resolves the cell. Inlined
 * per n (snoise below), so that its loops unroll. */
static inline __attribute__((always_inline)) float snoise_n(const float *p, const int n) {
    static const float scale[5] = {0.0f, 0.25f, 0.6616f, 0.9820f, 0.8344f};
    int32_t cell[4];
    float f[4], w[4];
    for (int i = 0; i < n; i++) {
        /* fmodf is exact: below 1e5 it is x itself. */
        float x = p[i];
        if (!(fabsf(x) < 100000.0f)) x = fmodf(x, 100000.0f);
        if (!isfinite(x)) x = 0.0f;
        /* floorf of |x| < 1e5 without the libm call, -0 kept as floorf keeps it. */
        int32_t t = (int32_t)x;
        t -= x < (float)t;
        float fl = x == 0.0f ? x : (float)t;
        cell[i] = t;
        f[i] = x - fl;
        w[i] = fade(f[i]);
    }
    /* The 2^n corners' gradients (corner bit i set = +1 along axis i),
     * hashed four at a time, then interpolated one axis at a time. */
    enum { MAXC = 16 };
    const int corners = 1 << n;
    uint32_t key[4][4] = {{0}}, hash[MAXC];
    float v[MAXC];
    for (int base = 0; base < corners; base += 4) {
        for (int l = 0; l < 4; l++)
            for (int i = 0; i < n; i++) key[i][l] = (uint32_t)(cell[i] + (((base + l) >> i) & 1));
        jenkins_hash4(key, n, &hash[base]);
    }
    for (int corner = 0; corner < corners; corner++) {
        float d[4];
        for (int i = 0; i < n; i++) d[i] = f[i] - (float)((corner >> i) & 1);
        v[corner] = gradient_dot(hash[corner], d, n);
    }
    for (int i = 0, m = 1 << n; i < n; i++, m >>= 1)
        for (int j = 0; j < m / 2; j++) v[j] = (1.0f - w[i]) * v[2 * j] + w[i] * v[2 * j + 1];
    return scale[n] * v[0];
}

static float snoise(const float *p, int n) {
    switch (n) {
    case 1: return snoise_n(p, 1);
    case 2: return snoise_n(p, 2);
    case 4: return snoise_n(p, 4);
    default: return snoise_n(p, 3);
    }
}

typedef struct {
    int32_t type, normalize;
    float detail, roughness, lacunarity, offset, gain;
} fractal_t;

static inline void scaled(float *q, const float *p, float s, int n) {
    for (int i = 0; i < n; i++) q[i] = p[i] * s;
}

static float fractal(const fractal_t *fr, const float *p0, int n) {
    float p[4], q[4];
    memcpy(p, p0, sizeof(float) * (size_t)n);
    int octaves = (int)fr->detail;
    float rmd = fr->detail - floorf(fr->detail);
    switch (fr->type) {
    case SVM_NOISE_MULTIFRACTAL: {
        float value = 1.0f, pwr = 1.0f;
        for (int i = 0; i <= octaves; i++) {
            value *= pwr * snoise(p, n) + 1.0f;
            pwr *= fr->roughness;
            scaled(p, p, fr->lacunarity, n);
        }
        if (rmd != 0.0f) value *= rmd * pwr * snoise(p, n) + 1.0f;
        return value;
    }
    case SVM_NOISE_HETERO_TERRAIN: {
        float pwr = fr->roughness, value = fr->offset + snoise(p, n);
        scaled(p, p, fr->lacunarity, n);
        for (int i = 1; i <= octaves; i++) {
            value += (snoise(p, n) + fr->offset) * pwr * value;
            pwr *= fr->roughness;
            scaled(p, p, fr->lacunarity, n);
        }
        if (rmd != 0.0f) value += rmd * ((snoise(p, n) + fr->offset) * pwr * value);
        return value;
    }
    case SVM_NOISE_HYBRID_MULTIFRACTAL: {
        float pwr = 1.0f, value = 0.0f, weight = 1.0f;
        for (int i = 0; weight > 0.001f && i <= octaves; i++) {
            if (weight > 1.0f) weight = 1.0f;
            float signal = (snoise(p, n) + fr->offset) * pwr;
            pwr *= fr->roughness;
            value += weight * signal;
            weight *= fr->gain * signal;
            scaled(p, p, fr->lacunarity, n);
        }
        if (rmd != 0.0f && weight > 0.001f) {
            if (weight > 1.0f) weight = 1.0f;
            value += rmd * weight * ((snoise(p, n) + fr->offset) * pwr);
        }
        return value;
    }
    case SVM_NOISE_RIDGED_MULTIFRACTAL: {
        float pwr = fr->roughness, signal = fr->offset - fabsf(snoise(p, n));
        signal *= signal;
        float value = signal;
        for (int i = 1; i <= octaves; i++) {
            scaled(p, p, fr->lacunarity, n);
            float weight = clamp01(signal * fr->gain);
            signal = fr->offset - fabsf(snoise(p, n));
            signal *= signal * weight;
            value += signal * pwr;
            pwr *= fr->roughness;
        }
        return value;
    }
    default: { /* fBM */
        float fscale = 1.0f, amp = 1.0f, maxamp = 0.0f, sum = 0.0f;
        for (int i = 0; i <= octaves; i++) {
            scaled(q, p, fscale, n);
            sum += snoise(q, n) * amp;
            maxamp += amp;
            amp *= fr->roughness;
            fscale *= fr->lacunarity;
        }
        if (rmd != 0.0f) {
            scaled(q, p, fscale, n);
            float sum2 = sum + snoise(q, n) * amp;
            return fr->normalize ? lerpf(0.5f * sum / maxamp + 0.5f, 0.5f * sum2 / (maxamp + amp) + 0.5f, rmd)
                                 : lerpf(sum, sum2, rmd);
        }
        return fr->normalize ? 0.5f * sum / maxamp + 0.5f : sum;
    }
    }
}

/* Blender's seeds for distortion and the colour's channels: per axis i a
 * point offset 100 + 100 hash(seed, i) (hash(seed) in 1D). */
static void seed_offset(float *o, float seed, int n) {
    for (int i = 0; i < n; i++) {
        float k[2] = {seed, (float)i};
        o[i] = 100.0f + 100.0f * hash_floats(k, n == 1 ? 1 : 2);
    }
}

/* Without color (the Color output unlinked) only the Fac's fractal runs,
 * as Cycles' svm_node_tex_noise skips an unused output. */
static void noise_texture(int n, const fractal_t *fr, const float *co, float distortion, float *fac, vec3 *color) {
    float p[4], o[4], q[4];
    memcpy(p, co, sizeof(float) * (size_t)n);
    if (distortion != 0.0f) {
        float d[4];
        for (int i = 0; i < n; i++) {
            seed_offset(o, (float)i, n);
            for (int j = 0; j < n; j++) q[j] = p[j] + o[j];
            d[i] = snoise(q, n) * distortion;
        }
        for (int i = 0; i < n; i++) p[i] += d[i];
    }
    *fac = fractal(fr, p, n);
    if (!color) return;
    float ch[2];
    for (int c = 0; c < 2; c++) {
        seed_offset(o, (float)(n == 1 ? 1 + c : n + c), n);
        for (int j = 0; j < n; j++) q[j] = p[j] + o[j];
        ch[c] = fractal(fr, q, n);
    }
    *color = v3(*fac, ch[0], ch[1]);
}

/* Wave Texture: bands along an axis (or the diagonal) or rings about one
 * (or a point), 20 units to the wave, phase and fBM distortion added, then
 * the profile (sine, saw, triangle). The bias keeps unit coordinates off a
 * band's edge, as Blender's does. */
static float wave(int32_t rings, int32_t dir, int32_t profile, vec3 p, float distortion, float detail,
                  float dscale, float droughness, float phase) {
    p = vscale(vadd(p, v3(1e-6f, 1e-6f, 1e-6f)), 0.999999f);
    float n;
    if (!rings) {
        n = dir == 3 ? (p.x + p.y + p.z) * 10.0f : vget(p, dir) * 20.0f;
    } else {
        vec3 q = p;
        if (dir == 0) q.x = 0.0f;
        else if (dir == 1) q.y = 0.0f;
        else if (dir == 2) q.z = 0.0f;
        n = vlen(q) * 20.0f;
    }
    n += phase;
    if (distortion != 0.0f) {
        fractal_t fr = {SVM_NOISE_FBM, 1, fminf(fmaxf(detail, 0.0f), 15.0f), fmaxf(droughness, 0.0f), 2.0f, 0, 0};
        if (!(fr.detail == fr.detail)) fr.detail = 0.0f;
        float q[3] = {p.x * dscale, p.y * dscale, p.z * dscale};
        n += distortion * (fractal(&fr, q, 3) * 2.0f - 1.0f);
    }
    if (profile == 0) return 0.5f + 0.5f * sinf(n - 0.5f * K_PI);
    n *= 0.5f * K_INV_PI;
    return profile == 1 ? n - floorf(n) : 2.0f * fabsf(n - floorf(n + 0.5f));
}

/* Magic Texture: three phase-shifted sinusoids of the point (each
 * coordinate wrapped to one period first, so large inputs keep their
 * precision), then up to ten rounds of feeding the components back through
 * sines and cosines, each round scaled by the distortion. A round: which
 * component it sets, sine or cosine, the result's sign, and the signs of
 * x, y, z in the argument. */
static vec3 magic(vec3 p, float scale, int depth, float distortion) {
    static const signed char rounds[10][6] = {
        {1, 0, -1, 1, -1, 1}, {0, 0, 1, 1, -1, -1}, {2, 1, 1, -1, -1, -1}, {0, 0, -1, -1, 1, -1},
        {1, 1, -1, -1, 1, 1}, {1, 0, -1, -1, 1, 1}, {0, 0, 1, 1, 1, 1}, {2, 1, 1, 1, 1, -1},
        {0, 0, -1, -1, -1, 1}, {1, 1, -1, 1, -1, 1}};
    float px = fmodf(p.x, 2.0f * K_PI), py = fmodf(p.y, 2.0f * K_PI), pz = fmodf(p.z, 2.0f * K_PI);
    float v[3] = {sinf((px + py + pz) * 5.0f * scale), cosf((-px + py - pz) * 5.0f * scale),
                  -cosf((-px - py + pz) * 5.0f * scale)};
    if (depth > 0)
        for (int i = 0; i < 3; i++) v[i] *= distortion;
    for (int k = 0; k < depth && k < 10; k++) {
        const signed char *rd = rounds[k];
        float arg = rd[3] * v[0] + rd[4] * v[1] + rd[5] * v[2];
        v[rd[0]] = (float)rd[2] * (rd[1] ? sinf(arg) : cosf(arg)) * distortion;
    }
    if (distortion != 0.0f)
        for (int i = 0; i < 3; i++) v[i] /= 2.0f * distortion;
    return v3(0.5f - v[0], 0.5f - v[1], 0.5f - v[2]);
}

/* Brick Texture's tint: Blender's integer noise of the brick's row and
 * column (a cubic polynomial hash, 31 bits kept), in [0, 1). */
static float brick_noise(uint32_t n) {
    n = (n + 1013u) & 0x7fffffffu;
    n = (n >> 13) ^ n;
    uint32_t nn = (n * (n * n * 60493u + 19990303u) + 1376312589u) & 0x7fffffffu;
    return 0.5f * ((float)nn / 1073741824.0f);
}

/* Rows of height row_height, every offset_frequency-th shifted by
 * offset x width and every squash_frequency-th's bricks scaled by squash;
 * mortar where the point is within mortar_size of its brick's edge,
 * smoothed over the inner mortar_smooth of it. */
static void brick(vec3 p, float mortar_size, float mortar_smooth, float bias, float width, float row_height,
                  float offset_amount, int32_t offset_freq, float squash, int32_t squash_freq, float *tint,
                  float *mortar) {
    float rowf = floorf(p.y / row_height);
    int32_t row = isfinite(rowf) && fabsf(rowf) < 2e9f ? (int32_t)rowf : 0;
    float offset = 0.0f;
    if (offset_freq && squash_freq) {
        width *= (row % squash_freq) ? 1.0f : squash;
        offset = (row % offset_freq) ? 0.0f : width * offset_amount;
    }
    float bf = floorf((p.x + offset) / width);
    int32_t bricknum = isfinite(bf) && fabsf(bf) < 2e9f ? (int32_t)bf : 0;
    float x = (p.x + offset) - width * (float)bricknum, y = p.y - row_height * (float)row;
    *tint = clamp01(brick_noise(((uint32_t)row << 16) + ((uint32_t)bricknum & 0xFFFFu)) + bias);
    float d = fminf(fminf(x, y), fminf(width - x, row_height - y));
    if (d >= mortar_size) *mortar = 0.0f;
    else if (mortar_smooth == 0.0f) *mortar = 1.0f;
    else {
        float t = clamp01((1.0f - d / mortar_size) / mortar_smooth);
        *mortar = t * t * (3.0f - 2.0f * t);
    }
}

/* ---- Voronoi (Worley 1996; Blender's cells: one jittered point a unit
 * cell, hashed from the cell's float coordinates; smooth F1 after Quilez) ---- */

typedef struct {
    int n;                 /* dimensions */
    int32_t feature, metric, normalize;
    float detail, roughness, lacunarity, smoothness, exponent, randomness, max_distance;
} voronoi_t;

/* PCG hashes of 2-4 integers (Jarzynski and Olano, "Hash Functions for GPU
 * Rendering", JCGT 2020), in the signed-integer form Blender uses for its
 * Voronoi cells: wrapping products, an arithmetic shift, 31 bits kept. */
static inline uint32_t asr16(uint32_t v) { return (v >> 16) | ((v & 0x80000000u) ? 0xFFFF0000u : 0u); }

static void pcg_hash(const int32_t *k, int n, uint32_t *h) {
    uint32_t v[4] = {0, 0, 0, 0};
    for (int i = 0; i < n; i++) v[i] = (uint32_t)k[i] * 1664525u + 1013904223u;
    for (int round = 0; round < 2; round++) {
        if (round) for (int i = 0; i < n; i++) v[i] ^= asr16(v[i]);
        if (n == 2) {
            v[0] += v[1] * 1664525u;
            v[1] += v[0] * 1664525u;
        } else if (n == 3) {
            v[0] += v[1] * v[2];
            v[1] += v[2] * v[0];
            v[2] += v[0] * v[1];
        } else {
            v[0] += v[1] * v[3];
            v[1] += v[2] * v[0];
            v[2] += v[0] * v[1];
            v[3] += v[1] * v[2];
        }
    }
    for (int i = 0; i < n; i++) h[i] = v[i] & 0x7FFFFFFFu;
}

static inline int32_t cell_int(float f) { return isfinite(f) && fabsf(f) < 2e9f ? (int32_t)f : 0; }

/* The cell's point offset in [0, 1)^n: the float hash in 1D, PCG of the
 * integer cell beyond. */
static void cell_point(const float *k, int n, float *o) {
    if (n == 1) { o[0] = hash_floats(k, 1); return; }
    int32_t c[4];
    uint32_t h[4];
    for (int i = 0; i < n; i++) c[i] = cell_int(k[i]);
    pcg_hash(c, n, h);
    for (int i = 0; i < n; i++) o[i] = (float)(int32_t)h[i] * (1.0f / 2147483648.0f);
}

/* The cell's colour: in 1D White Noise's colour of the cell; beyond, PCG of
 * the cell (2D as 3D with z = 0; 4D's first three components). */
static vec3 cell_color(const float *k, int n) {
    if (n == 1) {
        float v;
        vec3 c;
        white_noise(1, v3(0, 0, 0), k[0], &v, &c);
        return c;
    }
    float kk[4] = {k[0], k[1], n > 2 ? k[2] : 0.0f, n > 3 ? k[3] : 0.0f}, o[4];
    cell_point(kk, n == 2 ? 3 : n, o);
    return v3(o[0], o[1], o[2]);
}

static float voronoi_metric(const voronoi_t *vp, const float *a, const float *b) {
    float d[4], acc = 0.0f;
    for (int i = 0; i < vp->n; i++) d[i] = fabsf(a[i] - b[i]);
    if (vp->n == 1) return d[0];
    switch (vp->metric) {
    case SVM_VORONOI_MANHATTAN:
        for (int i = 0; i < vp->n; i++) acc += d[i];
        return acc;
    case SVM_VORONOI_CHEBYCHEV:
        for (int i = 0; i < vp->n; i++) acc = fmaxf(acc, d[i]);
        return acc;
    case SVM_VORONOI_MINKOWSKI:
        for (int i = 0; i < vp->n; i++) acc += powf(d[i], vp->exponent);
        return powf(acc, 1.0f / vp->exponent);
    default:
        for (int i = 0; i < vp->n; i++) acc += d[i] * d[i];
        return sqrtf(acc);
    }
}

static float euclid(const float *a, const float *b, int n) {
    float acc = 0.0f;
    for (int i = 0; i < n; i++) acc += (a[i] - b[i]) * (a[i] - b[i]);
    return sqrtf(acc);
}

/* The t-th cell of the (2r+1)^n around, x varying fastest (the order
 * matters for ties and for smooth F1's running blend). */
static void neighbour(int t, int r, int n, float *off) {
    for (int i = 0; i < n; i++) {
        off[i] = (float)(t % (2 * r + 1) - r);
        t /= 2 * r + 1;
    }
}

typedef struct { float distance; vec3 color; float position[4]; } voronoi_octave_t;

static inline int ipow(int b, int e) { int r = 1; while (e-- > 0) r *= b; return r; }

static voronoi_octave_t voronoi_fx(const voronoi_t *vp, const float *co) {
    int n = vp->n;
    float cell[4], local[4];
    for (int i = 0; i < n; i++) { cell[i] = floorf(co[i]); local[i] = co[i] - cell[i]; }
    voronoi_octave_t out = {0};
    if (vp->feature == SVM_VORONOI_SMOOTH_F1) {
        float sd = 8.0f, sp[4] = {0}, k[4], off[4], pt[4], h3[4];
        vec3 sc = v3(0, 0, 0);
        for (int t = 0, m = ipow(5, n); t < m; t++) {
            neighbour(t, 2, n, off);
            for (int i = 0; i < n; i++) k[i] = cell[i] + off[i];
            cell_point(k, n, h3);
            for (int i = 0; i < n; i++) pt[i] = off[i] + h3[i] * vp->randomness;
            float d = voronoi_metric(vp, pt, local);
            float x = 0.5f + 0.5f * (sd - d) / vp->smoothness;
            float h = x <= 0.0f ? 0.0f : (x >= 1.0f ? 1.0f : x * x * (3.0f - 2.0f * x));
            float corr = vp->smoothness * h * (1.0f - h);
            sd = lerpf(sd, d, h) - corr;
            corr /= 1.0f + 3.0f * vp->smoothness;
            vec3 cc = cell_color(k, n);
            sc = v3(lerpf(sc.x, cc.x, h) - corr, lerpf(sc.y, cc.y, h) - corr, lerpf(sc.z, cc.z, h) - corr);
            for (int i = 0; i < n; i++) sp[i] = lerpf(sp[i], pt[i], h) - corr;
        }
        out.distance = sd;
        out.color = sc;
        for (int i = 0; i < n; i++) out.position[i] = cell[i] + sp[i];
    } else {
        float d1 = 8.0f, d2 = 8.0f, o1[4] = {0}, o2[4] = {0}, p1[4] = {0}, p2[4] = {0}, k[4], off[4], pt[4], h3[4];
        for (int t = 0, m = ipow(3, n); t < m; t++) {
            neighbour(t, 1, n, off);
            for (int i = 0; i < n; i++) k[i] = cell[i] + off[i];
            cell_point(k, n, h3);
            for (int i = 0; i < n; i++) pt[i] = off[i] + h3[i] * vp->randomness;
            float d = voronoi_metric(vp, pt, local);
            if (d < d1) {
                d2 = d1; memcpy(o2, o1, sizeof o1); memcpy(p2, p1, sizeof p1);
                d1 = d; memcpy(o1, off, sizeof off); memcpy(p1, pt, sizeof pt);
            } else if (d < d2) {
                d2 = d; memcpy(o2, off, sizeof off); memcpy(p2, pt, sizeof pt);
            }
        }
        int f2 = vp->feature == SVM_VORONOI_F2;
        const float *o = f2 ? o2 : o1, *p = f2 ? p2 : p1;
        out.distance = f2 ? d2 : d1;
        for (int i = 0; i < n; i++) { k[i] = cell[i] + o[i]; out.position[i] = p[i] + cell[i]; }
        out.color = cell_color(k, n);
    }
    /* Positions live in xyz, or in w for 1D (Blender's voronoi_position). */
    if (n == 1) { out.position[3] = out.position[0]; out.position[0] = 0.0f; }
    return out;
}

static float voronoi_edge(const voronoi_t *vp, const float *co) {
    int n = vp->n;
    float cell[4], local[4], k[4], off[4], h3[4];
    for (int i = 0; i < n; i++) { cell[i] = floorf(co[i]); local[i] = co[i] - cell[i]; }
    if (n == 1) {
        float m = hash_floats(cell, 1) * vp->randomness;
        k[0] = cell[0] - 1.0f;
        float l = -1.0f + hash_floats(k, 1) * vp->randomness;
        k[0] = cell[0] + 1.0f;
        float r = 1.0f + hash_floats(k, 1) * vp->randomness;
        return fminf(fabsf((m + l) / 2.0f - local[0]), fabsf((m + r) / 2.0f - local[0]));
    }
    float closest[4] = {0}, best = 8.0f, v[4];
    int m = ipow(3, n);
    for (int t = 0; t < m; t++) {
        neighbour(t, 1, n, off);
        for (int i = 0; i < n; i++) k[i] = cell[i] + off[i];
        cell_point(k, n, h3);
        float dd = 0.0f;
        for (int i = 0; i < n; i++) { v[i] = off[i] + h3[i] * vp->randomness - local[i]; dd += v[i] * v[i]; }
        if (dd < best) { best = dd; memcpy(closest, v, sizeof v); }
    }
    best = 8.0f;
    for (int t = 0; t < m; t++) {
        neighbour(t, 1, n, off);
        for (int i = 0; i < n; i++) k[i] = cell[i] + off[i];
        cell_point(k, n, h3);
        float perp[4], pp = 0.0f;
        for (int i = 0; i < n; i++) {
            v[i] = off[i] + h3[i] * vp->randomness - local[i];
            perp[i] = v[i] - closest[i];
            pp += perp[i] * perp[i];
        }
        if (pp > 0.0001f) {
            float inv = 1.0f / sqrtf(pp), e = 0.0f;
            for (int i = 0; i < n; i++) e += (closest[i] + v[i]) / 2.0f * perp[i] * inv;
            best = fminf(best, e);
        }
    }
    return best;
}

static float voronoi_radius(const voronoi_t *vp, const float *co) {
    int n = vp->n, m = ipow(3, n);
    float cell[4], local[4], k[4], off[4], h3[4], pt[4], cp[4] = {0}, co_off[4] = {0}, best = 8.0f;
    for (int i = 0; i < n; i++) { cell[i] = floorf(co[i]); local[i] = co[i] - cell[i]; }
    for (int t = 0; t < m; t++) {
        neighbour(t, 1, n, off);
        for (int i = 0; i < n; i++) k[i] = cell[i] + off[i];
        cell_point(k, n, h3);
        for (int i = 0; i < n; i++) pt[i] = off[i] + h3[i] * vp->randomness;
        float d = euclid(pt, local, n);
        if (d < best) { best = d; memcpy(cp, pt, sizeof pt); memcpy(co_off, off, sizeof off); }
    }
    best = 8.0f;
    float cc[4] = {0};
    for (int t = 0; t < m; t++) {
        neighbour(t, 1, n, off);
        int zero = 1;
        for (int i = 0; i < n; i++) zero &= off[i] == 0.0f;
        if (zero) continue;
        for (int i = 0; i < n; i++) { off[i] += co_off[i]; k[i] = cell[i] + off[i]; }
        cell_point(k, n, h3);
        for (int i = 0; i < n; i++) pt[i] = off[i] + h3[i] * vp->randomness;
        float d = euclid(cp, pt, n);
        if (d < best) { best = d; memcpy(cc, pt, sizeof pt); }
    }
    return euclid(cc, cp, n) / 2.0f;
}

/* Octaves of F1, F2 or smooth F1 at lacunarity-scaled coordinates,
 * weighted by roughness^i, a fractional detail blending the last in. */
static voronoi_octave_t voronoi_fractal(const voronoi_t *vp, const float *co, float scale_in) {
    float amp = 1.0f, maxamp = 0.0f, scale = 1.0f, q[4];
    voronoi_octave_t out = {0};
    int zero = vp->detail == 0.0f || vp->roughness == 0.0f || vp->lacunarity == 0.0f;
    for (int i = 0; (float)i <= ceilf(vp->detail); i++) {
        for (int j = 0; j < vp->n; j++) q[j] = co[j] * scale;
        voronoi_octave_t o = voronoi_fx(vp, q);
        if (zero) { maxamp = 1.0f; out = o; break; }
        if ((float)i <= vp->detail) {
            maxamp += amp;
            out.distance += o.distance * amp;
            out.color = vadd(out.color, vscale(o.color, amp));
            for (int j = 0; j < 4; j++) out.position[j] = lerpf(out.position[j], o.position[j] / scale, amp);
            scale *= vp->lacunarity;
            amp *= vp->roughness;
        } else {
            float rmd = vp->detail - floorf(vp->detail);
            if (rmd != 0.0f) {
                maxamp = lerpf(maxamp, maxamp + amp, rmd);
                out.distance = lerpf(out.distance, out.distance + o.distance * amp, rmd);
                out.color = vadd(vscale(out.color, 1.0f - rmd), vscale(vadd(out.color, vscale(o.color, amp)), rmd));
                for (int j = 0; j < 4; j++)
                    out.position[j] = lerpf(out.position[j], lerpf(out.position[j], o.position[j] / scale, amp), rmd);
            }
        }
    }
    if (vp->normalize) {
        out.distance /= maxamp * vp->max_distance;
        out.color = vscale(out.color, 1.0f / maxamp);
    }
    for (int j = 0; j < 4; j++) out.position[j] = safe_div(out.position[j], scale_in);
    return out;
}

static float voronoi_edge_fractal(const voronoi_t *vp, const float *co) {
    float amp = 1.0f, maxamp = 0.5f + 0.5f * vp->randomness, scale = 1.0f, dist = 8.0f, q[4];
    int zero = vp->detail == 0.0f || vp->roughness == 0.0f || vp->lacunarity == 0.0f;
    for (int i = 0; (float)i <= ceilf(vp->detail); i++) {
        for (int j = 0; j < vp->n; j++) q[j] = co[j] * scale;
        float od = voronoi_edge(vp, q);
        if (zero) { dist = od; break; }
        if ((float)i <= vp->detail) {
            maxamp = lerpf(maxamp, (0.5f + 0.5f * vp->randomness) / scale, amp);
            dist = lerpf(dist, fminf(dist, od / scale), amp);
            scale *= vp->lacunarity;
            amp *= vp->roughness;
        } else {
            float rmd = vp->detail - floorf(vp->detail);
            if (rmd != 0.0f) {
                float la = lerpf(maxamp, (0.5f + 0.5f * vp->randomness) / scale, amp);
                maxamp = lerpf(maxamp, la, rmd);
                float ld = lerpf(dist, fminf(dist, od / scale), amp);
                dist = lerpf(dist, fminf(dist, ld), rmd);
            }
        }
    }
    return vp->normalize ? dist / maxamp : dist;
}

static inline float bits_float(int32_t w) { float f; memcpy(&f, &w, sizeof f); return f; }

/* One column of a curve table over [0, 1], linearly interpolated; outside
 * it clamped, or continued along the end segments' slopes (Cycles'
 * float_ramp_lookup with extrapolation). */
static float table_lookup(const int32_t *table, int col, float f, int extrapolate) {
    const int n = SVM_RAMP_SIZE;
    if (extrapolate && (f < 0.0f || f > 1.0f)) {
        float t0 = bits_float(table[4 * (f < 0.0f ? 0 : n - 1) + col]);
        float t1 = bits_float(table[4 * (f < 0.0f ? 1 : n - 2) + col]);
        return t0 + (t0 - t1) * (f < 0.0f ? -f : f - 1.0f) * (float)(n - 1);
    }
    f = clamp01(f);
    if (!(f == f)) f = 0.0f;
    f *= (float)(n - 1);
    int i = (int)f;
    if (i > n - 1) i = n - 1;
    float t = f - (float)i, a = bits_float(table[4 * i + col]);
    if (t > 0.0f) a = (1.0f - t) * a + t * bits_float(table[4 * (i + 1) + col]);
    return a;
}

/* Vector Rotate: about the centre, by an Euler rotation (transposed to
 * invert) or by an angle about an axis (Rodrigues' formula; a zero axis
 * leaves the vector as it is). */
static vec3 vector_rotate(int32_t type, int invert, vec3 v, vec3 center, vec3 axis, float angle, vec3 euler) {
    vec3 p = vsub(v, center);
    if (type == 4) return vadd(euler_rotate(euler, p, invert), center);
    if (type >= 1 && type <= 3) axis = v3(type == 1, type == 2, type == 3);
    float len = vlen(axis);
    if (!(len > 0.0f)) return v;
    axis = vscale(axis, 1.0f / len);
    if (invert) angle = -angle;
    float c = cosf(angle), s = sinf(angle);
    vec3 r = vadd(vadd(vscale(p, c), vscale(vcross(axis, p), s)), vscale(axis, vdot(axis, p) * (1.0f - c)));
    return vadd(r, center);
}

/* An Environment Texture's image coordinates of a direction (Cycles'
 * direction_to_equirectangular, direction_to_mirrorball). */
static vec3 environment_uv(int32_t projection, vec3 d) {
    float len = vlen(d), u, v;
    if (!(len > 0.0f)) return v3(0.5f, 0.5f, 0.0f);
    d = vscale(d, 1.0f / len);
    if (projection == SVM_ENV_MIRROR_BALL) {
        d.y -= 1.0f;
        float div = 2.0f * sqrtf(fmaxf(-0.5f * d.y, 0.0f));
        if (div > 0.0f) d = vscale(d, 1.0f / div);
        return v3(0.5f * (d.x + 1.0f), 0.5f * (d.z + 1.0f), 0.0f);
    }
    direction_to_equirect(d, &u, &v);
    return v3(u, v, 0.0f);
}

/* The Sky Texture's Single and Multiple Scattering radiance (Cycles'
 * svm/sky.h sky_radiance): the sun disc, limb-darkened, where the
 * direction is within it and above the Earth's edge, plus the sky from the
 * table, whose rows are spaced by the square root of the elevation. The
 * importance map (SVM_RAY_BAKE) leaves a guided disc out: it is sampled on
 * its own (environment.c). */
static vec3 sky_radiance(const image_t *lut, vec3 d, const float *prm, int bake) {
    float len = vlen(d);
    if (!(len > 0.0f)) return v3(0, 0, 0);
    d = vscale(d, 1.0f / len);
    int flags = (int)prm[SVM_SKY_FLAGS];
    float elevation = prm[SVM_SKY_ELEVATION], rotation = prm[SVM_SKY_ROTATION];
    float diameter = prm[SVM_SKY_DIAMETER], half = 0.5f * diameter;
    float dir_elevation = K_PI / 2.0f - acosf(fminf(fmaxf(d.z, -1.0f), 1.0f));
    float phi = atan2f(d.y, d.x);
    vec3 sun = v3(0, 0, 0);
    if (diameter >= 0.0f && !(bake && (flags & SVM_SKY_GUIDED)) && dir_elevation > prm[SVM_SKY_EARTH_ANGLE]) {
        float ce = cosf(elevation);
        vec3 sun_dir = v3(-ce * sinf(rotation), ce * cosf(rotation), sinf(elevation));
        /* The angle by atan2 of the cross and dot products: acos loses it near 0 (Cycles' precise_angle). */
        float angle = 2.0f * atan2f(vlen(vsub(d, sun_dir)), vlen(vadd(d, sun_dir)));
        if (angle < half) {
            float y = (dir_elevation - elevation) / diameter + 0.5f;
            vec3 bottom = v3(prm[SVM_SKY_BOTTOM], prm[SVM_SKY_BOTTOM + 1], prm[SVM_SKY_BOTTOM + 2]);
            vec3 top = v3(prm[SVM_SKY_TOP], prm[SVM_SKY_TOP + 1], prm[SVM_SKY_TOP + 2]);
            float q = angle / half;
            float limb = 1.0f - 0.6f * (1.0f - sqrtf(fmaxf(1.0f - q * q, 0.0f)));
            sun = vscale(vadd(bottom, vscale(vsub(top, bottom), y)), limb * prm[SVM_SKY_INTENSITY]);
        }
    }
    float x = (-phi - K_PI / 2.0f + rotation) / (2.0f * K_PI);
    x -= floorf(x);
    vec3 sky;
    if (!(flags & SVM_SKY_MULTIPLE) && d.z < 0.0f) {
        /* Single Scattering fades the ground to black, and has no sun under the horizon. */
        sun = v3(0, 0, 0);
        sky = d.z < -0.4f ? v3(0, 0, 0) : vscale(image_bilinear(lut, x, 0.508f), powf(1.0f + 2.5f * d.z, 3.0f));
    } else {
        float y = copysignf(sqrtf(fabsf(dir_elevation) / (K_PI / 2.0f)), dir_elevation) * 0.5f + 0.5f;
        sky = image_bilinear(lut, x, y);
    }
    return vadd(sun, sky);
}

/* Preetham, Shirley and Smits, "A Practical Analytic Model for Daylight"
 * (1999), as Cycles' sky_radiance_preetham: Perez's distribution of Y, x
 * and y over the view's zenith angle theta and its angle gamma to the sun,
 * scaled by the zenith values (already divided by Perez at the zenith). */
static float perez(const float *lam, float theta, float gamma) {
    float cg = cosf(gamma);
    return (1.0f + lam[0] * expf(lam[1] / cosf(theta))) * (1.0f + lam[2] * expf(lam[3] * gamma) + lam[4] * cg * cg);
}

/* XYZ to linear Rec.709 as export/sky.py's XYZ_TO_RGB, negatives clamped (Cycles' xyz_to_rgb_clamped). */
static vec3 sky_xyz_to_rgb(vec3 c) {
    vec3 r = v3(3.2409699f * c.x - 1.5373832f * c.y - 0.4986108f * c.z,
                -0.9692436f * c.x + 1.8759675f * c.y + 0.0415551f * c.z,
                0.0556301f * c.x - 0.2039770f * c.y + 1.0569715f * c.z);
    return v3(fmaxf(r.x, 0.0f), fmaxf(r.y, 0.0f), fmaxf(r.z, 0.0f));
}

/* A direction's zenith angle theta and its angle gamma to the sun (p[0]
 * its azimuth, p[1] its zenith angle), as the analytic skies take them;
 * theta kept above the horizon, whose radiance is the horizon's. 0 for a
 * zero direction. */
static int sky_angles(vec3 d, const float *p, float *theta_out, float *gamma_out) {
    float len = vlen(d);
    if (!(len > 0.0f)) return 0;
    d = vscale(d, 1.0f / len);
    float theta = acosf(fminf(fmaxf(d.z, -1.0f), 1.0f));
    float phi = K_PI / 2.0f - atan2f(d.y, d.x);
    float sun_phi = p[0], sun_theta = p[1];
    float cos_psi = sinf(theta) * sinf(sun_theta) * cosf(sun_phi - phi) + cosf(theta) * cosf(sun_theta);
    *gamma_out = acosf(fminf(fmaxf(cos_psi, -1.0f), 1.0f));
    *theta_out = fminf(theta, K_PI / 2.0f - 0.001f);
    return 1;
}

static vec3 sky_preetham(vec3 d, const float *p) {
    float theta, gamma;
    if (!sky_angles(d, p, &theta, &gamma)) return v3(0, 0, 0);
    float Y = p[2] * perez(p + 5, theta, gamma);
    float x = p[3] * perez(p + 10, theta, gamma);
    float y = p[4] * perez(p + 15, theta, gamma);
    vec3 xyz = y != 0.0f ? v3(x / y * Y, Y, (1.0f - x - y) / y * Y) : v3(0, Y, 0);
    return sky_xyz_to_rgb(xyz);
}

/* Hosek and Wilkie, "An Analytic Model for Full Spectral Sky-Dome
 * Radiance" (2012), equation 9, as Cycles' sky_radiance_hosek: per XYZ
 * channel (1 + A e^(B / (cos theta + 0.01))) (C + D e^(E gamma) + F cos^2
 * gamma + G chi(H, gamma) + I sqrt(cos theta)), chi the anisotropic
 * (Henyey-Greenstein-like) term, times the channel's radiance scale
 * (export/sky.py's hosek() folds in Cycles' 2 pi / 683). No sun disc, as in
 * Cycles. The coefficient order is the dataset's: A B C D E F G I H. */
static float hosek_channel(const float *k, float theta, float gamma) {
    float ct = cosf(theta), cg = cosf(gamma);
    float chi = (1.0f + cg * cg) / powf(1.0f + k[8] * k[8] - 2.0f * k[8] * cg, 1.5f);
    return (1.0f + k[0] * expf(k[1] / (ct + 0.01f))) *
           (k[2] + k[3] * expf(k[4] * gamma) + k[5] * cg * cg + k[6] * chi + k[7] * sqrtf(ct));
}

static vec3 sky_hosek(vec3 d, const float *p) {
    float theta, gamma;
    if (!sky_angles(d, p, &theta, &gamma)) return v3(0, 0, 0);
    vec3 xyz = v3(p[2] * hosek_channel(p + 5, theta, gamma), p[3] * hosek_channel(p + 14, theta, gamma),
                  p[4] * hosek_channel(p + 23, theta, gamma));
    return sky_xyz_to_rgb(xyz);
}

/* The Light Path node from the ray's (kind, depth, singular), its per-kind
 * depths and length (Cycles' svm_node_light_path); the world's light samples
 * and its importance map see a kind that is none of these, as Cycles'
 * PATH_RAY_EMISSION. */
static float light_path(int32_t output, const svm_hit_t *hit) {
    vec3 ray = hit->in[SVM_IN_RAY], depths = hit->in[SVM_IN_DEPTHS];
    enum { VIS_CAMERA = 1, VIS_DIFFUSE = 2, VIS_GLOSSY = 4, VIS_TRANSMISSION = 8, VIS_SHADOW = 16 };  /* scene.h's */
    int kind = (int)ray.x, diffuse_transmit = (kind & SVM_RAY_DIFFUSE_TRANSMIT) != 0;
    kind &= ~SVM_RAY_DIFFUSE_TRANSMIT;
    switch (output) {
    case SVM_LP_CAMERA: return kind == VIS_CAMERA;
    case SVM_LP_DIFFUSE: return kind == VIS_DIFFUSE || diffuse_transmit;
    /* A transmission is glass (glossy or singular: Cycles' PATH_RAY_GLOSSY too) but the Translucent BSDF's. */
    case SVM_LP_GLOSSY: return kind == VIS_GLOSSY || (kind == VIS_TRANSMISSION && !diffuse_transmit);
    case SVM_LP_SINGULAR: return ray.z;
    case SVM_LP_REFLECTION: return kind == VIS_DIFFUSE || kind == VIS_GLOSSY;
    case SVM_LP_TRANSMISSION: return kind == VIS_TRANSMISSION;
    case SVM_LP_DEPTH: return ray.y;
    case SVM_LP_SHADOW: return kind == VIS_SHADOW;  /* a surface's transparency on a shadow ray */
    case SVM_LP_RAY_LENGTH: return hit->in[SVM_IN_RAY_LENGTH].x;
    case SVM_LP_DIFFUSE_DEPTH: return depths.x;
    case SVM_LP_GLOSSY_DEPTH: return depths.y;
    case SVM_LP_TRANSMISSION_DEPTH: return depths.z;
    case SVM_LP_TRANSPARENT_DEPTH: return hit->in[SVM_IN_RAY_LENGTH].y;
    default: return 0.0f;
    }
}

/* ---- shading normals (Cycles' svm_node_normal_map, svm_node_set_bump) ---- */

/* v through the object's transform m (rows of 3x3): a normal by the inverse
 * transpose (its cofactors over the determinant), or a displacement's
 * normal M (M^T v / |M^T v|) |v|: the normal into object space, of its own
 * length there, then the offset back, which scales with the object as
 * Cycles' Object-space Displacement does (measured: a height slope times
 * the object's scale s, not s^2). Zero where the transform is singular. */
static vec3 object_vector(int32_t kind, const float *m, vec3 v) {
    vec3 r0 = v3(m[0], m[1], m[2]), r1 = v3(m[3], m[4], m[5]), r2 = v3(m[6], m[7], m[8]);
    if (kind == SVM_OBJECT_DISPLACEMENT) {
        vec3 t = v3(r0.x * v.x + r1.x * v.y + r2.x * v.z, r0.y * v.x + r1.y * v.y + r2.y * v.z,
                    r0.z * v.x + r1.z * v.y + r2.z * v.z);  /* M^T v */
        t = vscale(safe_normalize(t), vlen(v));
        return v3(vdot(r0, t), vdot(r1, t), vdot(r2, t));
    }
    /* M^-T = cof(M) / det, whose rows are r1 x r2, r2 x r0 and r0 x r1. */
    vec3 c0 = vcross(r1, r2), c1 = vcross(r2, r0), c2 = vcross(r0, r1);
    float det = vdot(r0, c0);
    if (!(fabsf(det) > 0.0f) || !isfinite(det)) return v3(0, 0, 0);
    return vscale(v3(vdot(c0, v), vdot(c1, v), vdot(c2, v)), 1.0f / det);
}

/* A point through the hit's object_coords row (svm.h's SVM_OBJECT_POINT,
 * _GENERATED), or the row's Object Info values. */
static vec3 object_point(int32_t kind, const float *m, vec3 p) {
    if (kind == SVM_OBJECT_GENERATED) return v3(p.x * m[12] + m[15], p.y * m[13] + m[16], p.z * m[14] + m[17]);
    if (kind == SVM_OBJECT_LOCATION) return v3(m[18], m[19], m[20]);
    if (kind == SVM_OBJECT_COLOR) return v3(m[21], m[22], m[23]);
    if (kind == SVM_OBJECT_INFO) return v3(m[24], m[25], m[26]);
    if (kind == SVM_OBJECT_DUPLI_GENERATED) return v3(m[27], m[28], m[29]);
    if (kind == SVM_OBJECT_DUPLI_UV) return v3(m[30], m[31], 0.0f);
    return v3(m[0] * p.x + m[1] * p.y + m[2] * p.z + m[3], m[4] * p.x + m[5] * p.y + m[6] * p.z + m[7],
              m[8] * p.x + m[9] * p.y + m[10] * p.z + m[11]);
}

/* The Normal Map node. n is the hit's shading normal (facing the ray),
 * unflipped on a back face for the tangent frame as Cycles builds it from
 * the undisplaced normal: B = sign cross(N, T), N' = x T + y B + z N, then
 * flipped back. Strength scales x and y and blends z toward 1 in tangent
 * space, elsewhere it blends the normals. Without a tangent (no UV map)
 * the normal is left as it is, as in Cycles. */
static vec3 normal_map(int32_t space, vec3 color, float strength, const svm_hit_t *hit) {
    vec3 n = hit->in[SVM_IN_NORMAL];
    int back = hit->in[SVM_IN_BACKFACING].x != 0.0f;
    vec3 c = v3(2.0f * (color.x - 0.5f), 2.0f * (color.y - 0.5f), 2.0f * (color.z - 0.5f));
    vec3 out;
    if (space == SVM_NORMAL_MAP_TANGENT) {
        vec3 t = hit->in[SVM_IN_TANGENT];
        if (!(vdot(t, t) > 0.0f)) return n;
        vec3 nu = back ? vneg(n) : n;
        vec3 b = vscale(vcross(nu, t), hit->in[SVM_IN_TANGENT_SIGN].x);
        c = v3(c.x * strength, c.y * strength, 1.0f + (c.z - 1.0f) * clamp01(strength));
        out = safe_normalize(vadd(vadd(vscale(t, c.x), vscale(b, c.y)), vscale(nu, c.z)));
        if (back) out = vneg(out);
    } else {
        if (space == SVM_NORMAL_MAP_BLENDER_OBJECT || space == SVM_NORMAL_MAP_BLENDER_WORLD) c = v3(c.x, -c.y, -c.z);
        if (space == SVM_NORMAL_MAP_OBJECT || space == SVM_NORMAL_MAP_BLENDER_OBJECT)
            c = object_vector(SVM_OBJECT_NORMAL, hit->object, c);
        out = safe_normalize(c);
        if (back) out = vneg(out);
        if (strength != 1.0f) out = safe_normalize(vadd(n, vscale(vsub(out, n), fmaxf(strength, 0.0f))));
    }
    if (!(vdot(out, out) > 0.0f) || !isfinite(out.x + out.y + out.z)) return n;
    return out;
}

/* The Bump node: Mikkelsen's surface gradient from the heights at the
 * point and at its two offsets (SVM_IN_DPDX/DPDY), as svm_node_set_bump
 * forms it; the result does not depend on the offsets' length, only the
 * difference's accuracy does. The normal is then kept a valid reflection
 * normal for the incoming direction (Cycles' ensure_valid_reflection). */
static vec3 bump(int invert, vec3 n, float hc, float hx, float hy, float strength, float distance,
                 const svm_hit_t *hit) {
    vec3 dx = hit->in[SVM_IN_DPDX], dy = hit->in[SVM_IN_DPDY];
    vec3 rx = vcross(dy, n), ry = vcross(n, dx);
    float det = vdot(dx, rx);
    vec3 surfgrad = vadd(vscale(rx, hx - hc), vscale(ry, hy - hc));
    if (invert) distance = -distance;
    float sgn = det > 0.0f ? 1.0f : (det < 0.0f ? -1.0f : 0.0f);
    vec3 out = safe_normalize(vsub(vscale(n, fabsf(det)), vscale(surfgrad, distance * sgn)));
    if (!(vdot(out, out) > 0.0f) || !isfinite(out.x + out.y + out.z)) return n;
    strength = fmaxf(strength, 0.0f);
    out = safe_normalize(vadd(vscale(out, strength), vscale(n, 1.0f - strength)));
    if (!(vdot(out, out) > 0.0f)) return n;
    return bsdf_valid_reflection_normal(hit->in[SVM_IN_TRUE_NORMAL], hit->in[SVM_IN_INCOMING], out);
}

/* ---- the interpreter ---- */

static inline vec3 load3(const float *r, int32_t i) { return v3(r[i], r[i + 1], r[i + 2]); }
static inline void store3(float *r, int32_t i, vec3 v) { r[i] = v.x; r[i + 1] = v.y; r[i + 2] = v.z; }

static inline float finite_or_zero(float x) { return isfinite(x) ? x : 0.0f; }

/* ---- the camera's spaces (Cycles' svm/tex_coord.h, camera/projection.h) ---- */

/* A scene point in Cycles' camera space: x right, y up, z ahead. */
static vec3 camera_space(const camera_t *cam, vec3 p) {
    const float *m = cam->m;
    vec3 d = vsub(p, v3(m[3], m[7], m[11]));
    return v3(d.x * m[0] + d.y * m[4] + d.z * m[8], d.x * m[1] + d.y * m[5] + d.z * m[9],
              -(d.x * m[2] + d.y * m[6] + d.z * m[10]));  /* Blender's camera looks down -z */
}

/* Its place on the film, (0, 0) to (1, 1) over the frame's screen window:
 * through the pinhole (perspective) or straight (orthographic). A
 * panoramic camera has no such window here: 0. */
static vec3 camera_window(const camera_t *cam, vec3 p) {
    if (!cam || cam->type == CAMERA_PANORAMA) return v3(0, 0, 0);
    vec3 c = camera_space(cam, p);
    float x = c.x, y = c.y;
    if (cam->type != CAMERA_ORTHOGRAPHIC) {
        if (c.z == 0.0f) return v3(0, 0, 0);
        x /= c.z;
        y /= c.z;
    }
    return v3((x - cam->left) / (cam->right - cam->left), (y - cam->bottom) / (cam->top - cam->bottom), 0.0f);
}

/* ---- Image Texture projections (Cycles' svm/image.h) ---- */

typedef struct { float u, v; } vec2_uv;

static inline vec3 texture_at(const image_t *textures, int32_t count, int32_t i, float u, float v) {
    return texture_lookup(textures, count, i, u, v);  /* UDIM tiles; Cycles' missing pink */
}

/* Sphere and Tube: the vector remapped from the unit box to [-1, 1]
 * (texco_remap_square), then Cycles' map_to_sphere / map_to_tube. */
static vec2_uv image_projection(int32_t kind, vec3 co) {
    co = v3(2.0f * co.x - 1.0f, 2.0f * co.y - 1.0f, 2.0f * co.z - 1.0f);
    vec2_uv uv = {0.0f, 0.0f};
    if (kind == SVM_IMAGE_SPHERE) {
        float l = co.x * co.x + co.y * co.y + co.z * co.z;
        if (l > 0.0f) {
            uv.u = co.x == 0.0f && co.y == 0.0f ? 0.0f : 0.5f - atan2f(co.x, co.y) * (float)(0.5 / M_PI);
            uv.v = 1.0f - acosf(fminf(fmaxf(co.z / sqrtf(l), -1.0f), 1.0f)) * (float)(1.0 / M_PI);
        }
    } else {
        float len = sqrtf(co.x * co.x + co.y * co.y);
        if (len > 0.0f) {
            uv.u = (1.0f - atan2f(co.x / len, co.y / len) * (float)(1.0 / M_PI)) * 0.5f;
            uv.v = (co.z + 1.0f) * 0.5f;
        }
    }
    return uv;
}

/* Box: up to three lookups blended by the object-space normal's share of
 * each axis, Cycles' svm_node_tex_image_box with its seven zones. */
static vec3 image_box(const image_t *textures, int32_t count, int32_t i, vec3 co, vec3 n_world, float blend,
                      const svm_hit_t *hit) {
    const float *m = hit->object;  /* object to world, rows: its transpose takes a normal back */
    vec3 sn = v3(m[0] * n_world.x + m[3] * n_world.y + m[6] * n_world.z,
                 m[1] * n_world.x + m[4] * n_world.y + m[7] * n_world.z,
                 m[2] * n_world.x + m[5] * n_world.y + m[8] * n_world.z);
    vec3 n = v3(fabsf(sn.x), fabsf(sn.y), fabsf(sn.z));
    float sum = n.x + n.y + n.z;
    if (!(sum > 0.0f) || !isfinite(sum)) return texture_at(textures, count, i, co.y, co.z);
    n = vscale(n, 1.0f / sum);
    float wx = 0.0f, wy = 0.0f, wz = 0.0f;
    float limit = 0.5f * (1.0f + blend);
    if (n.x > limit * (n.x + n.y) && n.x > limit * (n.x + n.z)) {
        wx = 1.0f;
    } else if (n.y > limit * (n.x + n.y) && n.y > limit * (n.y + n.z)) {
        wy = 1.0f;
    } else if (n.z > limit * (n.x + n.z) && n.z > limit * (n.y + n.z)) {
        wz = 1.0f;
    } else if (blend > 0.0f) {
        if (n.z < (1.0f - limit) * (n.y + n.x)) {
            wx = clamp01((n.x / (n.x + n.y) - 0.5f * (1.0f - blend)) / blend);
            wy = 1.0f - wx;
        } else if (n.x < (1.0f - limit) * (n.y + n.z)) {
            wy = clamp01((n.y / (n.y + n.z) - 0.5f * (1.0f - blend)) / blend);
            wz = 1.0f - wy;
        } else if (n.y < (1.0f - limit) * (n.x + n.z)) {
            wx = clamp01((n.x / (n.x + n.z) - 0.5f * (1.0f - blend)) / blend);
            wz = 1.0f - wx;
        } else {
            float d = 2.0f * limit - 1.0f;
            wx = ((2.0f - limit) * n.x + (limit - 1.0f)) / d;
            wy = ((2.0f - limit) * n.y + (limit - 1.0f)) / d;
            wz = ((2.0f - limit) * n.z + (limit - 1.0f)) / d;
        }
    } else {
        wx = 1.0f;  /* on a zone's edge without blending: one side, as Cycles */
    }
    /* Each face's orientation as Cycles' (no face mirrored). */
    vec3 f = v3(0, 0, 0);
    if (wx > 0.0f) f = vadd(f, vscale(texture_at(textures, count, i, sn.x < 0.0f ? 1.0f - co.y : co.y, co.z), wx));
    if (wy > 0.0f) f = vadd(f, vscale(texture_at(textures, count, i, sn.y > 0.0f ? 1.0f - co.x : co.x, co.z), wy));
    if (wz > 0.0f) f = vadd(f, vscale(texture_at(textures, count, i, sn.z > 0.0f ? 1.0f - co.y : co.y, co.x), wz));
    return f;
}

static void run(const int32_t *p, const svm_hit_t *hit, const image_t *textures, int32_t texture_count,
                svm_result_t *out, float *aov, int32_t aov_floats) {
    float r[SVM_MAX_REGS];
    int32_t nconst = p[1];
    memcpy(r, p + SVM_HEADER, sizeof(float) * (size_t)nconst);
    /* Registers the compiler writes before reading; zeroed so that no
     * uninitialised float can leak into a result. */
    memset(r + nconst, 0, sizeof(float) * (size_t)(p[0] - nconst));
    memset(out->params, 0, sizeof(out->params));
    out->lobe_normals = 0;
    const int32_t *c = p + SVM_HEADER + nconst;
    for (;;) {
        switch (*c++) {
        case SVM_INPUT: {
            int32_t which = c[0];
            store3(r, c[1], which >= 0 && which < SVM_IN_COUNT ? hit->in[which] : v3(0, 0, 0));
            c += 2;
            break;
        }
        case SVM_MATH:
            r[c[1]] = math_op(c[0], r[c[2]], r[c[3]], r[c[4]]);
            c += 5;
            break;
        case SVM_VECTOR_MATH: {
            vec3 v;
            float f;
            vector_math_op(c[0], load3(r, c[3]), load3(r, c[4]), load3(r, c[5]), r[c[6]], &v, &f);
            store3(r, c[1], v);
            r[c[2]] = f;
            c += 7;
            break;
        }
        case SVM_MIX_FLOAT: {
            float t = c[0] ? clamp01(r[c[2]]) : r[c[2]];
            r[c[1]] = lerpf(r[c[3]], r[c[4]], t);
            c += 5;
            break;
        }
        case SVM_MIX_VECTOR: {
            float t = c[0] ? clamp01(r[c[2]]) : r[c[2]];
            vec3 a = load3(r, c[3]), b = load3(r, c[4]);
            store3(r, c[1], v3(lerpf(a.x, b.x, t), lerpf(a.y, b.y, t), lerpf(a.z, b.z, t)));
            c += 5;
            break;
        }
        case SVM_MIX_VECTOR_NU: {
            vec3 t = load3(r, c[2]), a = load3(r, c[3]), b = load3(r, c[4]);
            if (c[0]) t = v3(clamp01(t.x), clamp01(t.y), clamp01(t.z));
            store3(r, c[1], v3(lerpf(a.x, b.x, t.x), lerpf(a.y, b.y, t.y), lerpf(a.z, b.z, t.z)));
            c += 5;
            break;
        }
        case SVM_MIX_COLOR: {
            float t = c[1] ? clamp01(r[c[4]]) : r[c[4]];
            vec3 a = load3(r, c[5]), b = load3(r, c[6]);
            vec3 m = v3(blend_channel(c[0], a.x, b.x, t), blend_channel(c[0], a.y, b.y, t),
                        blend_channel(c[0], a.z, b.z, t));
            if (c[2]) m = v3(clamp01(m.x), clamp01(m.y), clamp01(m.z));
            store3(r, c[3], m);
            c += 7;
            break;
        }
        case SVM_MAP_RANGE:
            r[c[2]] = map_range(c[0], c[1], r[c[3]], r[c[4]], r[c[5]], r[c[6]], r[c[7]], r[c[8]]);
            c += 9;
            break;
        case SVM_CLAMP: {
            float lo = r[c[3]], hi = r[c[4]];
            if (c[0] == 1 && lo > hi) { float t = lo; lo = hi; hi = t; }  /* Range: either order */
            r[c[1]] = fminf(fmaxf(r[c[2]], lo), hi);
            c += 5;
            break;
        }
        case SVM_RAMP: {
            /* Cycles' rgb_ramp_lookup over the table Blender's ramp evaluates. */
            const int32_t *table = c + 4;
            float f = clamp01(r[c[3]]);
            if (!(f == f)) f = 0.0f;
            f *= (float)(SVM_RAMP_SIZE - 1);
            int i = (int)f;
            if (i > SVM_RAMP_SIZE - 1) i = SVM_RAMP_SIZE - 1;
            float t = f - (float)i, col[4];
            for (int k = 0; k < 4; k++) {
                col[k] = bits_float(table[4 * i + k]);
                if (!c[0] && t > 0.0f) col[k] = (1.0f - t) * col[k] + t * bits_float(table[4 * (i + 1) + k]);
            }
            store3(r, c[1], v3(col[0], col[1], col[2]));
            r[c[2]] = col[3];
            c += 4 + 4 * SVM_RAMP_SIZE;
            break;
        }
        case SVM_INVERT: {
            float t = r[c[1]];
            vec3 a = load3(r, c[2]);
            store3(r, c[0], v3(lerpf(a.x, 1.0f - a.x, t), lerpf(a.y, 1.0f - a.y, t), lerpf(a.z, 1.0f - a.z, t)));
            c += 3;
            break;
        }
        case SVM_RGB_TO_BW:
            r[c[0]] = vluminance(load3(r, c[1]));
            c += 2;
            break;
        case SVM_AVERAGE: {
            vec3 a = load3(r, c[1]);
            r[c[0]] = (a.x + a.y + a.z) * (1.0f / 3.0f);
            c += 2;
            break;
        }
        case SVM_COMBINE:
            store3(r, c[0], v3(r[c[1]], r[c[2]], r[c[3]]));
            c += 4;
            break;
        case SVM_MAPPING:
            store3(r, c[1], mapping(c[0], load3(r, c[2]), load3(r, c[3]), load3(r, c[4]), load3(r, c[5])));
            c += 6;
            break;
        case SVM_CHECKER: {
            float f = checker(vscale(load3(r, c[2]), r[c[5]]));
            store3(r, c[0], f == 1.0f ? load3(r, c[3]) : load3(r, c[4]));
            r[c[1]] = f;
            c += 6;
            break;
        }
        case SVM_GRADIENT:
            r[c[1]] = gradient(c[0], load3(r, c[2]));
            c += 3;
            break;
        case SVM_IMAGE: {
            vec3 uv = load3(r, c[2]);
            store3(r, c[1], texture_at(textures, texture_count, c[0], uv.x, uv.y));
            c += 3;
            break;
        }
        case SVM_FRESNEL: {
            /* Blender's Fresnel node: exact dielectric Fresnel of the
             * incoming direction against the normal, eta inverted on a back
             * face (Cycles' svm_node_fresnel). */
            float eta = fmaxf(r[c[1]], 1e-5f);
            if (hit->in[SVM_IN_BACKFACING].x != 0.0f) eta = 1.0f / eta;
            float cos_i = vdot(hit->in[SVM_IN_INCOMING], load3(r, c[2]));
            r[c[0]] = fresnel_dielectric(fminf(fabsf(cos_i), 1.0f), eta);
            c += 3;
            break;
        }
        case SVM_LAYER_WEIGHT: {
            float blend = r[c[2]];
            vec3 n = load3(r, c[3]);
            float cos_i = vdot(hit->in[SVM_IN_INCOMING], n);
            float eta = fmaxf(1.0f - blend, 1e-5f);
            if (hit->in[SVM_IN_BACKFACING].x == 0.0f) eta = 1.0f / eta;
            r[c[0]] = fresnel_dielectric(fminf(fabsf(cos_i), 1.0f), eta);
            float facing = fabsf(cos_i);
            if (blend != 0.5f) {
                float b = fminf(fmaxf(blend, 0.0f), 1.0f - 1e-5f);
                b = b < 0.5f ? 2.0f * b : 0.5f / (1.0f - b);
                facing = powf(facing, b);
            }
            r[c[1]] = 1.0f - facing;
            c += 4;
            break;
        }
        case SVM_TRANSFORM: {
            float m[12];
            for (int k = 0; k < 12; k++) m[k] = bits_float(c[3 + k]);
            vec3 v = load3(r, c[2]);
            vec3 o = v3(m[0] * v.x + m[1] * v.y + m[2] * v.z + m[3], m[4] * v.x + m[5] * v.y + m[6] * v.z + m[7],
                        m[8] * v.x + m[9] * v.y + m[10] * v.z + m[11]);
            store3(r, c[1], c[0] ? safe_normalize(o) : o);
            c += 15;
            break;
        }
        case SVM_COLOR:
            store3(r, c[1], color_op(c[0], load3(r, c[2]), r[c[3]], r[c[4]], r[c[5]], r[c[6]]));
            c += 7;
            break;
        case SVM_WHITE_NOISE: {
            float v;
            vec3 col;
            white_noise(c[0], load3(r, c[3]), r[c[4]], &v, &col);
            r[c[1]] = v;
            store3(r, c[2], col);
            c += 5;
            break;
        }
        case SVM_NOISE: {
            int n = c[0] >= 1 && c[0] <= 4 ? c[0] : 3;
            float scale = r[c[7]];
            /* c[2]: normalize in bit 0; bit 1: the Color output is unused. */
            fractal_t fr = {c[1], c[2] & 1, fminf(fmaxf(r[c[8]], 0.0f), 15.0f), fmaxf(r[c[9]], 0.0f), r[c[10]],
                            r[c[11]], r[c[12]]};
            if (!(fr.detail == fr.detail)) fr.detail = 0.0f;
            vec3 v = vscale(load3(r, c[5]), scale);
            float w = r[c[6]] * scale;
            float co[4] = {v.x, v.y, v.z, w};
            if (n == 1) co[0] = w;
            float fac;
            vec3 col = v3(0, 0, 0);
            noise_texture(n, &fr, co, r[c[13]], &fac, (c[2] & 2) ? NULL : &col);
            r[c[3]] = fac;
            store3(r, c[4], col);
            c += 14;
            break;
        }
        case SVM_WAVE: {
            vec3 p = vscale(load3(r, c[4]), r[c[5]]);
            r[c[3]] = wave(c[0], c[1], c[2], p, r[c[6]], r[c[7]], r[c[8]], r[c[9]], r[c[10]]);
            c += 11;
            break;
        }
        case SVM_MAGIC: {
            vec3 col = magic(load3(r, c[3]), r[c[4]], c[0], r[c[5]]);
            store3(r, c[1], col);
            r[c[2]] = (col.x + col.y + col.z) * (1.0f / 3.0f);
            c += 6;
            break;
        }
        case SVM_BRICK: {
            float tint, f;
            brick(vscale(load3(r, c[4]), r[c[8]]), r[c[9]], r[c[10]], r[c[11]], r[c[12]], r[c[13]], r[c[14]], c[0],
                  r[c[15]], c[1], &tint, &f);
            vec3 c1 = load3(r, c[5]), c2 = load3(r, c[6]), m = load3(r, c[7]);
            if (f != 1.0f) c1 = vadd(vscale(c1, 1.0f - tint), vscale(c2, tint));
            store3(r, c[2], vadd(vscale(c1, 1.0f - f), vscale(m, f)));
            r[c[3]] = f;
            c += 16;
            break;
        }
        case SVM_VORONOI: {
            float scale = r[c[11]];
            voronoi_t vp = {c[0] >= 1 && c[0] <= 4 ? c[0] : 3, c[1], c[2], c[3],
                            fminf(fmaxf(r[c[12]], 0.0f), 15.0f), clamp01(r[c[13]]), r[c[14]],
                            fminf(fmaxf(r[c[15]] / 2.0f, 0.0f), 0.5f), r[c[16]], clamp01(r[c[17]]), 0.0f};
            if (!(vp.detail == vp.detail)) vp.detail = 0.0f;
            vec3 v = vscale(load3(r, c[9]), scale);
            float w = r[c[10]] * scale;
            float co[4] = {v.x, v.y, v.z, w};
            if (vp.n == 1) co[0] = w;
            float dist = 0.0f, radius = 0.0f, pos[4] = {0};
            vec3 col = v3(0, 0, 0);
            if (vp.feature == SVM_VORONOI_DISTANCE_TO_EDGE) {
                dist = voronoi_edge_fractal(&vp, co);
            } else if (vp.feature == SVM_VORONOI_N_SPHERE_RADIUS) {
                radius = voronoi_radius(&vp, co);
            } else {
                float e = 0.5f + 0.5f * vp.randomness, zero[4] = {0}, half[4] = {e, e, e, e};
                vp.max_distance = voronoi_metric(&vp, zero, half) * (vp.feature == SVM_VORONOI_F2 ? 2.0f : 1.0f);
                voronoi_octave_t o = voronoi_fractal(&vp, co, scale);
                dist = o.distance;
                col = o.color;
                memcpy(pos, o.position, sizeof pos);
            }
            r[c[4]] = dist;
            store3(r, c[5], col);
            store3(r, c[6], v3(pos[0], pos[1], pos[2]));
            r[c[7]] = pos[3];
            r[c[8]] = radius;
            c += 18;
            break;
        }
        case SVM_CURVES: {
            const int32_t *table = c + 6;
            float fac = r[c[2]], lo = r[c[4]], range = r[c[5]];
            vec3 col = load3(r, c[3]);
            float ch[3] = {col.x, col.y, col.z};
            for (int k = 0; k < 3; k++) {
                float v = table_lookup(table, k, (ch[k] - lo) / range, c[0]);
                ch[k] = (1.0f - fac) * ch[k] + fac * v;
            }
            store3(r, c[1], v3(ch[0], ch[1], ch[2]));
            c += 6 + 4 * SVM_RAMP_SIZE;
            break;
        }
        case SVM_FLOAT_CURVE: {
            const int32_t *table = c + 6;
            float fac = r[c[2]], x = r[c[3]];
            float v = table_lookup(table, 0, (x - r[c[4]]) / r[c[5]], c[0]);
            r[c[1]] = (1.0f - fac) * x + fac * v;
            c += 6 + 4 * SVM_RAMP_SIZE;
            break;
        }
        case SVM_VECTOR_ROTATE:
            store3(r, c[2], vector_rotate(c[0], c[1], load3(r, c[3]), load3(r, c[4]), load3(r, c[5]), r[c[6]],
                                          load3(r, c[7])));
            c += 8;
            break;
        case SVM_ENV_UV:
            store3(r, c[1], environment_uv(c[0], load3(r, c[2])));
            c += 3;
            break;
        case SVM_SKY: {
            float prm[12];
            for (int k = 0; k < 12; k++) prm[k] = bits_float(c[3 + k]);
            vec3 col = c[0] >= 0 && c[0] < texture_count
                           ? sky_radiance(&textures[c[0]], load3(r, c[2]), prm, (int)hit->in[SVM_IN_RAY].x == SVM_RAY_BAKE)
                           : v3(1.0f, 0.0f, 1.0f);
            store3(r, c[1], col);
            c += 15;
            break;
        }
        case SVM_LIGHT_PATH:
            r[c[1]] = light_path(c[0], hit);
            c += 2;
            break;
        case SVM_SKY_PREETHAM: {
            float prm[20];
            for (int k = 0; k < 20; k++) prm[k] = r[c[2 + k]];
            store3(r, c[0], sky_preetham(load3(r, c[1]), prm));
            c += 22;
            break;
        }
        case SVM_SKY_HOSEK: {
            float prm[32];
            for (int k = 0; k < 32; k++) prm[k] = r[c[2 + k]];
            store3(r, c[0], sky_hosek(load3(r, c[1]), prm));
            c += 34;
            break;
        }
        case SVM_NORMAL_MAP:
            store3(r, c[1], normal_map(c[0], load3(r, c[2]), r[c[3]], hit));
            c += 4;
            break;
        case SVM_OBJECT_VECTOR:
            if (c[0] == SVM_OBJECT_GENERATED && hit->has_generated) {
                /* A deformed mesh's undeformed coordinates (Cycles' ATTR_STD_GENERATED from CD_ORCO),
                 * affine over its triangle: the hit's and a Bump's offset points alike. */
                const float *g = hit->generated;
                vec3 p = load3(r, c[2]);
                store3(r, c[1], v3(g[0] * p.x + g[1] * p.y + g[2] * p.z + g[3], g[4] * p.x + g[5] * p.y + g[6] * p.z + g[7],
                                   g[8] * p.x + g[9] * p.y + g[10] * p.z + g[11]));
            } else {
                store3(r, c[1], c[0] >= SVM_OBJECT_POINT ? object_point(c[0], hit->coords, load3(r, c[2]))
                                                         : object_vector(c[0], hit->object, load3(r, c[2])));
            }
            c += 3;
            break;
        case SVM_BUMP:
            store3(r, c[1], bump(c[0], load3(r, c[2]), r[c[3]], r[c[4]], r[c[5]], r[c[6]], r[c[7]], hit));
            c += 8;
            break;
        case SVM_IMAGE_PROJECT: {
            vec2_uv uv = image_projection(c[0], load3(r, c[3]));
            store3(r, c[2], texture_at(textures, texture_count, c[1], uv.u, uv.v));
            c += 4;
            break;
        }
        case SVM_IMAGE_BOX:
            store3(r, c[1], image_box(textures, texture_count, c[0], load3(r, c[2]), load3(r, c[3]), r[c[4]], hit));
            c += 5;
            break;
        case SVM_CAMERA_POINT:
            store3(r, c[0], hit->camera ? camera_space(hit->camera, load3(r, c[1])) : v3(0, 0, 0));
            c += 2;
            break;
        case SVM_CAMERA_WINDOW:
            store3(r, c[0], camera_window(hit->camera, load3(r, c[1])));
            c += 2;
            break;
        case SVM_AOV_VALUE:
            if (aov && c[0] >= 0 && c[0] < aov_floats) aov[c[0]] = finite_or_zero(r[c[1]]);
            c += 2;
            break;
        case SVM_AOV_COLOR:
            if (aov && c[0] >= 0 && c[0] + 4 <= aov_floats) {
                for (int k = 0; k < 3; k++) aov[c[0] + k] = finite_or_zero(r[c[1] + k]);
                aov[c[0] + 3] = 1.0f;
            }
            c += 2;
            break;
        case SVM_LOBE_PARAM:
        case SVM_LOBE_PARAM3: {
            /* A field of the kind its opcode gives, a finite value, or nothing. */
            int vec = c[-1] == SVM_LOBE_PARAM3, f = c[1];
            int ok = c[0] >= 0 && c[0] < MAX_LOBES &&
                     (vec ? f == SVM_PARAM_F0 || f == SVM_PARAM_TINT
                          : f == SVM_PARAM_IOR || (f >= SVM_PARAM_LAYER_WEIGHT && f < SVM_PARAM_FLOATS));
            for (int k = 0; ok && k < (vec ? 3 : 1); k++) ok = isfinite(r[c[2] + k]);
            if (ok) {
                for (int k = 0; k < (vec ? 3 : 1); k++) out->param[c[0]][f + k] = r[c[2] + k];
                out->params[c[0]] |= 1u << f;
            }
            c += 3;
            break;
        }
        case SVM_LOBE_NORMAL: {
            /* As the header's normal: unit, finite, a valid reflection normal, else none. */
            vec3 n = load3(r, c[1]);
            float len = vlen(n);
            if (c[0] >= 0 && c[0] < MAX_LOBES && len > 0.0f && isfinite(len)) {
                n = bsdf_valid_reflection_normal(hit->in[SVM_IN_TRUE_NORMAL], hit->in[SVM_IN_INCOMING],
                                                 vscale(n, 1.0f / len));
                if (isfinite(n.x + n.y + n.z)) {
                    out->lobe_normal[c[0]] = n;
                    out->lobe_normals |= 1u << c[0];
                }
            }
            c += 2;
            break;
        }
        default: /* SVM_END; validation admits no other word here */
            goto done;
        }
    }
done:
    out->has_transparent = p[SVM_HEADER_TRANSPARENT] >= 0;
    if (out->has_transparent) {
        vec3 t = load3(r, p[SVM_HEADER_TRANSPARENT]);
        out->transparent = v3(isfinite(t.x) ? fmaxf(t.x, 0.0f) : 0.0f, isfinite(t.y) ? fmaxf(t.y, 0.0f) : 0.0f,
                              isfinite(t.z) ? fmaxf(t.z, 0.0f) : 0.0f);
    }
    out->has_emission = p[SVM_HEADER_EMISSION] >= 0;
    if (out->has_emission) {
        vec3 e = load3(r, p[SVM_HEADER_EMISSION]);
        out->emission = v3(isfinite(e.x) ? fmaxf(e.x, 0.0f) : 0.0f, isfinite(e.y) ? fmaxf(e.y, 0.0f) : 0.0f,
                           isfinite(e.z) ? fmaxf(e.z, 0.0f) : 0.0f);
    }
    for (int i = 0; i < MAX_LOBES; i++) {
        int32_t cr = p[3 + 2 * i], rr = p[4 + 2 * i];
        out->has_color[i] = cr >= 0;
        out->has_roughness[i] = rr >= 0;
        if (cr >= 0) {
            vec3 col = load3(r, cr);
            /* Colours are reflectances: finite and not negative. */
            out->color[i] = v3(isfinite(col.x) ? fmaxf(col.x, 0.0f) : 0.0f, isfinite(col.y) ? fmaxf(col.y, 0.0f) : 0.0f,
                               isfinite(col.z) ? fmaxf(col.z, 0.0f) : 0.0f);
        }
        if (rr >= 0) out->roughness[i] = r[rr] == r[rr] ? clamp01(r[rr]) : 0.5f;
    }
    /* The normal: unit and finite, on the incoming side as a valid
     * reflection normal (Cycles' normal nodes end with the same safeguard),
     * else none. */
    int32_t nr = p[SVM_HEADER_NORMAL];
    out->has_normal = 0;
    out->flags = p[SVM_HEADER_FLAGS];
    if (nr >= 0) {
        vec3 n = load3(r, nr);
        float len = vlen(n);
        if (len > 0.0f && isfinite(len)) {
            out->normal = bsdf_valid_reflection_normal(hit->in[SVM_IN_TRUE_NORMAL], hit->in[SVM_IN_INCOMING],
                                                       vscale(n, 1.0f / len));
            out->has_normal = isfinite(out->normal.x + out->normal.y + out->normal.z);
        }
    }
}

void svm_run(const int32_t *p, const svm_hit_t *hit, const image_t *textures, int32_t texture_count,
             svm_result_t *out) {
    run(p, hit, textures, texture_count, out, NULL, 0);
}

void svm_run_aov(const int32_t *p, const svm_hit_t *hit, const image_t *textures, int32_t texture_count,
                 float *aov, int32_t aov_floats) {
    svm_result_t res;
    run(p, hit, textures, texture_count, &res, aov, aov_floats);
}

/* Largest Phong exponent kept: past it the lobe is narrower than float
 * resolves a direction (materials.py's MAX_EXPONENT). */
#define SVM_MAX_EXPONENT 1e7f

/* A lobe's parameters from a Blender roughness in [0, 1], by lobe type:
 * the one place that knows how each lobe reads roughness. */
static void svm_lobe_roughness(lobe_t *l, float roughness) {
    switch (l->type) {
    case LOBE_PHONG:
    case LOBE_BLINN: {
        /* materials.py's roughness_to_exponent, capped where the row's would be a mirror. */
        l->exponent = (float)fmin(bsdf_glossy_exponent(l->type, roughness), SVM_MAX_EXPONENT);
        break;
    }
    case LOBE_MICROFACET:
    case LOBE_MICROFACET_GLASS:
    case LOBE_MICROFACET_REFRACTION:
        /* As material_from_row: Cycles' alpha = roughness^2, kept above its delta limit. */
        if (l->aspect != 1.0f && l->aspect > 0.0f) {
            /* Anisotropic: Cycles' alpha_x alpha_y = roughness^4 with the exported aspect kept. */
            float a = roughness * roughness, k = sqrtf(l->aspect);
            l->alpha = fminf(fmaxf(a / k, MF_ALPHA_MIN), 1.0f);
            l->alpha_y = fminf(fmaxf(a * k, MF_ALPHA_MIN), 1.0f);
            break;
        }
        l->alpha = fminf(fmaxf(roughness * roughness, MF_ALPHA_MIN), 1.0f);
        l->alpha_y = l->alpha;
        break;
    default: break;  /* Lambert and the smooth lobes read no roughness */
    }
}

/* A lobe's SVM_PARAM_* fields as material_from_row reads the row's (set:
 * which); before its roughness, which keeps the aspect set here. */
static void svm_lobe_params(lobe_t *l, uint32_t set, const float *p, int32_t *flags) {
    if (set & (1u << SVM_PARAM_IOR)) {
        l->ior = p[SVM_PARAM_IOR] > 0.0f ? p[SVM_PARAM_IOR] : 1.0f;
        /* An index-matched interface has no refraction half vector: smooth, as the row's. */
        if ((l->type == LOBE_MICROFACET_GLASS || l->type == LOBE_MICROFACET_REFRACTION) && fabsf(l->ior - 1.0f) < 1e-4f) {
            l->type = l->type == LOBE_MICROFACET_GLASS ? LOBE_DIELECTRIC : LOBE_REFRACTION;
            l->mf_flags &= l->type == LOBE_DIELECTRIC ? MF_FRESNEL_GENERALIZED : 0;
            *flags |= MAT_HAS_DELTA;
        }
        if (lobe_is_layer(l)) l->fss = fresnel_dielectric_avg(l->ior);
    }
    if (set & (1u << SVM_PARAM_F0))
        l->f0 = v3(fmaxf(p[SVM_PARAM_F0], 0.0f), fmaxf(p[SVM_PARAM_F0 + 1], 0.0f), fmaxf(p[SVM_PARAM_F0 + 2], 0.0f));
    if (set & (1u << SVM_PARAM_TINT)) {
        vec3 t = v3(p[SVM_PARAM_TINT], p[SVM_PARAM_TINT + 1], p[SVM_PARAM_TINT + 2]);
        /* The F82 B may be negative; a coat's tint not. */
        l->tint = (l->mf_flags & MF_FRESNEL_F82) ? t : v3(fmaxf(t.x, 0.0f), fmaxf(t.y, 0.0f), fmaxf(t.z, 0.0f));
    }
    if (set & (1u << SVM_PARAM_LAYER_WEIGHT)) l->layer_weight = clamp01(p[SVM_PARAM_LAYER_WEIGHT]);
    if (l->type == LOBE_SHEEN && (set & (1u << SVM_PARAM_SHEEN_ROUGHNESS)))
        l->exponent = fminf(fmaxf(p[SVM_PARAM_SHEEN_ROUGHNESS], 1e-3f), 1.0f);
    if (l->type == LOBE_VELVET && (set & (1u << SVM_PARAM_SHEEN_ROUGHNESS)))  /* the Sheen node's Ashikhmin sigma */
        l->exponent = clamp01(p[SVM_PARAM_SHEEN_ROUGHNESS]);
    if (!lobe_is_microfacet(l->type) || l->aspect == 1.0f) return;  /* only an anisotropic row has a tangent */
    if (set & (1u << SVM_PARAM_ASPECT)) {
        /* The pair about their geometric mean, Cycles' roughness^2 (the
         * compiler gives the roughness too, which then sets them anew). */
        float a = sqrtf(l->alpha * l->alpha_y);
        l->aspect = fminf(fmaxf(p[SVM_PARAM_ASPECT], 1e-6f), 1e6f);
        float k = sqrtf(l->aspect);
        l->alpha = fminf(fmaxf(a / k, MF_ALPHA_MIN), 1.0f);
        l->alpha_y = fminf(fmaxf(a * k, MF_ALPHA_MIN), 1.0f);
    }
    if (set & (1u << SVM_PARAM_ROTATION)) {
        float a = 2.0f * K_PI * (p[SVM_PARAM_ROTATION] - floorf(p[SVM_PARAM_ROTATION]));
        l->rot_c = cosf(a);
        l->rot_s = sinf(a);
    }
}

int svm_shade(const svm_set_t *s, int32_t material, const svm_hit_t *hit, const image_t *textures,
              int32_t texture_count, material_t *m, vec3 *colors, vec3 *normal) {
    int32_t at = svm_program_of(s, material);
    if (at < 0) return 0;
    svm_result_t res;
    svm_run(s->code + at, hit, textures, texture_count, &res);
    for (int i = 0; i < m->lobe_count; i++) {
        lobe_t *l = &m->lobes[i];
        if (res.has_color[i]) colors[i] = vmul(colors[i], res.color[i]);
        if (res.params[i]) svm_lobe_params(l, res.params[i], res.param[i], &m->flags);
        if ((res.lobe_normals >> i) & 1u) {
            m->own_normal |= 1u << i;
            m->lobe_n[i] = res.lobe_normal[i];
        }
        if (res.has_roughness[i]) svm_lobe_roughness(l, res.roughness[i]);
        /* Multiscatter glass with a tint: its albedo average follows the IOR and roughness. */
        if ((res.has_roughness[i] || (res.params[i] & (1u << SVM_PARAM_IOR))) && l->type == LOBE_MICROFACET_GLASS &&
            (l->mf_flags & MF_MULTISCATTER) && (l->mf_flags & MF_FRESNEL_GENERALIZED))
            for (int entering = 0; entering < 2; entering++)
                l->e_avg[(entering ? l->ior : 1.0f / l->ior) > 1.0f] = microfacet_glass_e_avg(l, entering);
    }
    if (res.has_normal) *normal = res.normal;
    if (res.has_transparent) m->transparent = res.transparent;
    if (res.has_emission) m->emission = res.emission;
    return 1;
}
