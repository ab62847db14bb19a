#include "hair.h"

/* ---- the fibre's frame ---------------------------------------------------
 * X the tangent, Y = X x wo normalized, Z = X x Y (-wo across the fibre),
 * as Cycles' bsdf_hair_chiang_setup: a direction's longitudinal angle theta
 * has sin theta = w.X, its azimuth phi = atan2(w.Z, w.Y). */
typedef struct { vec3 x, y, z; } hair_frame_t;

static int hair_frame(vec3 t, vec3 wo, hair_frame_t *f) {
    vec3 y = vcross(t, wo);
    float l = vlen(y);
    if (!(l > 1e-7f)) {
        /* A view along the strand: any azimuth serves (h is 0 there). */
        frame g = frame_from_normal(t);
        y = g.t;
    } else {
        y = vscale(y, 1.0f / l);
    }
    f->x = t;
    f->y = y;
    f->z = vcross(t, y);
    return 1;
}

static inline float sin_to_cos(float s) { return sqrtf(fmaxf(1.0f - s * s, 0.0f)); }
static inline float safe_asin(float s) { return asinf(fminf(fmaxf(s, -1.0f), 1.0f)); }

int hair_tube_geometry(vec3 n, vec3 wo, vec3 axis, vec3 *t, float *h) {
    vec3 a = vsub(axis, vscale(n, vdot(n, axis)));
    float l = vlen(a);
    *h = 0.0f;
    if (!(l > 1e-7f) || !isfinite(l)) return 0;
    *t = vscale(a, 1.0f / l);
    vec3 y = vcross(wo, *t);
    float ly = vlen(y);
    if (!(ly > 1e-7f)) return 0;
    *h = fminf(fmaxf(vdot(n, y) / ly, -1.0f), 1.0f);
    return 1;
}

/* ---- Chiang et al. 2016 ------------------------------------------------ */

/* Cycles' roughness mapping to the longitudinal variance (Chiang et al.,
 * eq. 7) and to the azimuthal logistic scale (eq. 8, times sqrt(pi / 8)). */
static float variance_of(float r) {
    float r2 = r * r, r4 = r2 * r2, r8 = r4 * r4, r16 = r8 * r8, r20 = r16 * r4;
    float x = 0.726f * r + 0.812f * r2 + 3.7f * r20;
    return x * x;
}
static float scale_of(float r) {
    float r2 = r * r, r4 = r2 * r2, r8 = r4 * r4, r16 = r8 * r8, r22 = r16 * r4 * r2;
    return (0.265f * r + 1.194f * r2 + 5.372f * r22) * 0.62665706865775f;
}

/* Cycles' bsdf_principled_hair_sigma_from_reflectance (Chiang et al., eq. 9). */
static vec3 sigma_from_reflectance(vec3 c, float radial) {
    float x = radial;
    float d = 5.969f - 0.215f * x + 2.532f * x * x - 10.73f * x * x * x + 5.574f * x * x * x * x +
              0.245f * x * x * x * x * x;
    float e[3] = {c.x, c.y, c.z};
    for (int k = 0; k < 3; k++) {
        float q = logf(fmaxf(e[k], 1e-5f)) / d;  /* Cycles' safe log */
        e[k] = q * q;
    }
    return v3(e[0], e[1], e[2]);
}

void hair_chiang_setup(hair_t *p, const hair_inputs_t *in, float random) {
    memset(p, 0, sizeof(*p));
    p->model = HAIR_CHIANG;
    /* Random factors in [1 - x, 1 + x], as Cycles' svm_node_closure_bsdf. */
    float f_rough = 1.0f + 2.0f * (random - 0.5f) * in->random_roughness;
    float roughness = in->roughness * f_rough, radial = in->radial_roughness * f_rough;
    switch (in->parametrization) {
    case HAIR_PARAM_ABSORPTION:
        p->sigma = vmax(in->rgb, v3(0, 0, 0));
        break;
    case HAIR_PARAM_MELANIN: {
        float rc = fminf(fmaxf(in->random_color, 0.0f), 1.0f);
        float melanin = in->melanin * (1.0f + 2.0f * (random - 0.5f) * rc);
        melanin = -logf(fmaxf(1.0f - melanin, 1e-4f));
        float red = in->melanin_redness;
        float eu = melanin * (1.0f - red), pheo = melanin * red;
        /* Cycles' bsdf_principled_hair_sigma_from_concentration. */
        vec3 s = vadd(vscale(v3(0.506f, 0.841f, 1.653f), eu), vscale(v3(0.343f, 0.733f, 1.924f), pheo));
        p->sigma = vadd(s, sigma_from_reflectance(in->rgb, radial));
        break;
    }
    default:
        p->sigma = sigma_from_reflectance(in->rgb, radial);
        break;
    }
    /* Cycles' bsdf_hair_chiang_setup: clamps, Coat's share of the R roughness, the mappings. */
    float v = fminf(fmaxf(roughness, 1e-3f), 1.0f);
    float s = fminf(fmaxf(radial, 1e-3f), 1.0f);
    float m0 = fminf(fmaxf((1.0f - fminf(fmaxf(in->coat, 0.0f), 1.0f)) * v, 1e-3f), 1.0f);
    float var = variance_of(v);
    p->v[0] = variance_of(m0);
    p->v[1] = 0.25f * var;
    p->v[2] = 4.0f * var;
    p->v[3] = 4.0f * var;
    p->s = scale_of(s);
    p->alpha = in->offset;
    p->eta = in->ior;
}

/* Bessel I0 by its series, and its logarithm (asymptotic above 12). */
static double bessel_i0(double x) {
    double x2 = x * x, term = 1.0, sum = 1.0;
    for (int i = 1; i < 40; i++) {
        term *= x2 / (4.0 * i * i);
        sum += term;
        if (term < sum * 1e-12) break;
    }
    return sum;
}
/* Above 12 by the asymptotic series to its fourth term (Abramowitz &
 * Stegun 9.7.1), to 1e-7: Cycles' and pbrt's keep 1/(16 x) of its first
 * correction, which leaves M_p short of 1 by up to 0.5% (the furnace
 * test); with it the pdf would not be the sampler's density. */
static double log_bessel_i0(double x) {
    if (x > 12.0) {
        double r = 1.0 / x;
        return x - 0.5 * log(2.0 * 3.14159265358979323846 * x) +
               log1p(r * (0.125 + r * (9.0 / 128.0 + r * (225.0 / 3072.0 + r * 11025.0 / 98304.0))));
    }
    return log(bessel_i0(x));
}

/* Longitudinal scattering M_p (d'Eon et al. 2011), normalized over
 * cos(theta_i) d theta_i; double, as 1/v reaches 2e6. */
static float longitudinal(float sin_i, float cos_i, float sin_o, float cos_o, float v) {
    double iv = 1.0 / (double)v;
    double a = (double)cos_i * cos_o * iv, b = (double)sin_i * sin_o * iv;
    if (v <= 0.1f) return (float)exp(log_bessel_i0(a) - b - iv + log(0.5 * iv) + 0.6931471805599453);
    return (float)(exp(-b) * bessel_i0(a) / (sinh(iv) * 2.0 * v));
}

static inline float wrap_angle(float a) {
    return a - 2.0f * K_PI * floorf((a + K_PI) / (2.0f * K_PI));
}
static inline float logistic(float x, float s) {
    float e = expf(-fabsf(x) / s);
    return e / (s * (1.0f + e) * (1.0f + e));
}
static inline float logistic_cdf(float x, float s) {
    float arg = -x / s;
    return arg > 88.0f ? 0.0f : 1.0f / (1.0f + expf(arg));
}
/* The logistic trimmed to [-pi, pi], its density and its inverse CDF. */
static inline float trimmed_logistic(float x, float s) {
    float k = 1.0f - 2.0f * logistic_cdf(-K_PI, s);
    return k > 0.0f ? logistic(x, s) / k : 0.0f;
}
static inline float sample_trimmed_logistic(float u, float s) {
    float c = logistic_cdf(-K_PI, s);
    float x = -s * logf(1.0f / (u * (1.0f - 2.0f * c) + c) - 1.0f);
    return fminf(fmaxf(x, -K_PI), K_PI);
}

/* The angles at wo that every lobe shares. */
typedef struct {
    hair_frame_t fr;
    float sin_o, cos_o, phi_o, gamma_o, gamma_t;
    vec3 a[4];     /* attenuations A_p (R, TT, TRT, the residual) */
    float w[4];    /* their luminance shares: the lobe selection */
    float sin_d[3], cos_d[3];  /* the cuticle tilts of R, TT, TRT: 2 alpha, -alpha, -4 alpha */
} chiang_view_t;

static int chiang_view(const hair_t *p, vec3 t, float h, vec3 wo, chiang_view_t *c) {
    hair_frame(t, wo, &c->fr);
    c->sin_o = fminf(fmaxf(vdot(wo, c->fr.x), -1.0f), 1.0f);
    c->cos_o = sin_to_cos(c->sin_o);
    c->phi_o = atan2f(vdot(wo, c->fr.z), vdot(wo, c->fr.y));
    float eta = p->eta;
    float sin_t = c->sin_o / eta, cos_t = sin_to_cos(sin_t);
    h = fminf(fmaxf(h, -1.0f), 1.0f);
    float cos_go = sin_to_cos(h);
    c->gamma_o = safe_asin(h);
    /* The modified index in the normal plane (Bravais): sin gamma_t = h / eta'. */
    float den = sqrtf(fmaxf(eta * eta - c->sin_o * c->sin_o, 1e-12f));
    float sin_gt = h * c->cos_o / den, cos_gt = sin_to_cos(sin_gt);
    c->gamma_t = safe_asin(sin_gt);
    float path = cos_t > 0.0f ? 2.0f * cos_gt / cos_t : 0.0f;
    vec3 T = v3(expf(-p->sigma.x * path), expf(-p->sigma.y * path), expf(-p->sigma.z * path));
    /* Cycles' fresnel_dielectric_cos: exact, at the angle to the fibre's normal. */
    float cos_h = c->cos_o * cos_go;
    float f;
    {
        float g2 = eta * eta - 1.0f + cos_h * cos_h;
        if (g2 <= 0.0f) f = 1.0f;
        else {
            float g = sqrtf(g2), A = (g - cos_h) / (g + cos_h), B = (cos_h * (g + cos_h) - 1.0f) / (cos_h * (g - cos_h) + 1.0f);
            f = 0.5f * A * A * (1.0f + B * B);
            if (!(f <= 1.0f)) f = 1.0f;
        }
    }
    c->a[0] = v3(f, f, f);
    c->a[1] = vscale(T, (1.0f - f) * (1.0f - f));
    c->a[2] = vscale(vmul(c->a[1], T), f);
    vec3 tf = vscale(T, f);
    c->a[3] = vmul(c->a[2], v3(tf.x < 1.0f ? tf.x / (1.0f - tf.x) : 0.0f, tf.y < 1.0f ? tf.y / (1.0f - tf.y) : 0.0f,
                                tf.z < 1.0f ? tf.z / (1.0f - tf.z) : 0.0f));
    float total = 0.0f;
    for (int k = 0; k < 4; k++) {
        c->w[k] = fmaxf(vluminance(c->a[k]), 0.0f);
        total += c->w[k];
    }
    if (!(total > 0.0f) || !isfinite(total)) return 0;
    for (int k = 0; k < 4; k++) c->w[k] /= total;
    const float mult[3] = {2.0f, -1.0f, -4.0f};
    for (int k = 0; k < 3; k++) {
        c->sin_d[k] = sinf(mult[k] * p->alpha);
        c->cos_d[k] = cosf(mult[k] * p->alpha);
    }
    return 1;
}

/* sin, cos of theta_i + d (cos signed) from those of theta_i and d. */
static inline void rotate(float s, float c, float sd, float cd, float *rs, float *rc) {
    *rs = s * cd + c * sd;
    *rc = c * cd - s * sd;
}

static float azimuthal(const hair_t *p, const chiang_view_t *c, int k, float phi) {
    float d = 2.0f * (float)k * c->gamma_t - 2.0f * c->gamma_o + (float)k * K_PI;
    return trimmed_logistic(wrap_angle(phi - d), p->s);
}

/* S and the pdf at wi, for the view c. The lobes' M_p are Cycles' (theta_i
 * tilted by the cuticle); the pdf is the density of chiang_sample, which
 * draws theta from the untilted M_p and tilts it back, folding past the
 * poles: its density over cos(theta_i) d theta_i is M_p at each preimage
 * times cos(preimage) / cos(theta_i). */
static vec3 chiang_eval_view(const hair_t *p, const chiang_view_t *c, vec3 wi, float *pdf) {
    float sin_i = fminf(fmaxf(vdot(wi, c->fr.x), -1.0f), 1.0f), cos_i = sin_to_cos(sin_i);
    float phi = atan2f(vdot(wi, c->fr.z), vdot(wi, c->fr.y)) - c->phi_o;
    vec3 S = v3(0, 0, 0);
    float density = 0.0f;
    for (int k = 0; k < 3; k++) {
        float rs, rc;
        rotate(sin_i, cos_i, c->sin_d[k], c->cos_d[k], &rs, &rc);
        float m = longitudinal(rs, fabsf(rc), c->sin_o, c->cos_o, p->v[k]);
        float n = azimuthal(p, c, k, phi);
        S = vadd(S, vscale(c->a[k], m * n));
        if (pdf && c->w[k] > 0.0f && cos_i > 0.0f) {
            float g = rc > 0.0f ? m * rc : 0.0f;
            /* The fold: the preimage with sin(theta_i - d), -cos(theta_i - d). */
            float fs, fc;
            rotate(sin_i, cos_i, -c->sin_d[k], c->cos_d[k], &fs, &fc);
            if (fc < 0.0f) g += longitudinal(fs, -fc, c->sin_o, c->cos_o, p->v[k]) * -fc;
            density += c->w[k] * n * g / cos_i;
        }
    }
    float m3 = longitudinal(sin_i, cos_i, c->sin_o, c->cos_o, p->v[3]) * (0.5f / K_PI);
    S = vadd(S, vscale(c->a[3], m3));
    if (pdf) *pdf = density + c->w[3] * m3;
    return S;
}

static int chiang_sample(const hair_t *p, const chiang_view_t *c, float u0, float u1, float u2, vec3 *wi) {
    int k = 0;
    for (; k < 3; k++) {
        if (u0 < c->w[k]) break;
        u0 -= c->w[k];
    }
    u0 = c->w[k] > 0.0f ? fminf(u0 / c->w[k], 0x1.fffffep-1f) : 0.5f;
    /* theta from M_p about the mirror of theta_o (d'Eon et al. 2011; pbrt-v3 9.9.5). */
    float v = p->v[k];
    float uu = fmaxf(u0, 1e-5f);
    float fac = 1.0f + v * logf(uu + (1.0f - uu) * expf(-2.0f / v));
    fac = fminf(fmaxf(fac, -1.0f), 1.0f);
    float sin_i = -fac * c->sin_o + sin_to_cos(fac) * cosf(2.0f * K_PI * u1) * c->cos_o;
    sin_i = fminf(fmaxf(sin_i, -1.0f), 1.0f);
    float cos_i = sin_to_cos(sin_i);
    float phi;
    if (k < 3) {
        /* Undo the tilt eval applies: theta_i = theta - d, folded past the poles. */
        float rs, rc;
        rotate(sin_i, cos_i, -c->sin_d[k], c->cos_d[k], &rs, &rc);
        sin_i = fminf(fmaxf(rs, -1.0f), 1.0f);
        cos_i = fabsf(rc);
        phi = 2.0f * (float)k * c->gamma_t - 2.0f * c->gamma_o + (float)k * K_PI + sample_trimmed_logistic(u2, p->s);
    } else {
        phi = 2.0f * K_PI * u2;
    }
    float phi_i = c->phi_o + phi;
    *wi = vadd(vadd(vscale(c->fr.x, sin_i), vscale(c->fr.y, cos_i * cosf(phi_i))), vscale(c->fr.z, cos_i * sinf(phi_i)));
    return 1;
}

/* ---- Cycles' Hair BSDF (bsdf_hair.h) ------------------------------------
 * The longitudinal angle by a Cauchy-like lobe about the offset half angle,
 * the azimuth by a cosine lobe (reflection) or a Cauchy one about the back
 * (transmission); its value is its own density (f |cos| = pdf), as Cycles'. */

void hair_plain_setup(hair_t *p, int transmission, float roughness_u, float roughness_v, float offset) {
    memset(p, 0, sizeof(*p));
    p->model = transmission ? HAIR_TRANSMISSION : HAIR_REFLECTION;
    p->roughness1 = fminf(fmaxf(roughness_u, 1e-3f), 1.0f);
    p->roughness2 = fminf(fmaxf(roughness_v, 1e-3f), 1.0f);
    p->offset = -offset;
}

typedef struct { float theta_r, a, b; vec3 locy, locx; } plain_view_t;

static int plain_view(const hair_t *p, vec3 t, vec3 wo, plain_view_t *c) {
    float iz = fminf(fmaxf(vdot(t, wo), -1.0f), 1.0f);
    vec3 y = vsub(wo, vscale(t, iz));
    float l = vlen(y);
    if (!(l > 1e-7f)) return 0;
    c->locy = vscale(y, 1.0f / l);
    c->locx = vcross(c->locy, t);
    c->theta_r = asinf(iz);
    float r1 = p->roughness1;
    c->a = atanf(((0.5f * K_PI + c->theta_r) * 0.5f - p->offset) / r1);
    c->b = atanf(((-0.5f * K_PI + c->theta_r) * 0.5f - p->offset) / r1);
    return 1;
}

/* The theta density over solid angle's cos(theta_i) d theta_i, and the phi
 * density (reflection: phi in [-pi r2, pi r2]; transmission: about pi). */
static float plain_theta_pdf(const hair_t *p, const plain_view_t *c, float theta_i) {
    float r1 = p->roughness1, tt = 0.5f * (theta_i + c->theta_r) - p->offset;
    float cos_i = cosf(theta_i);
    if (0.5f * K_PI - fabsf(theta_i) < 1e-3f || !(c->a > c->b)) return 0.0f;
    return r1 / (2.0f * (tt * tt + r1 * r1) * (c->a - c->b) * cos_i);
}
static float plain_phi_pdf(const hair_t *p, float abs_phi) {
    float r2 = p->roughness2;
    if (p->model == HAIR_REFLECTION) {
        float x = abs_phi / r2;
        return x < K_PI ? cosf(0.5f * x) * 0.25f / r2 : 0.0f;
    }
    float q = K_PI - abs_phi, c_tt = 2.0f * atanf(0.5f * K_PI / r2);
    return r2 / (c_tt * (q * q + r2 * r2));
}

/* S of Cycles' eval: reflection only toward the normal's side and within
 * 90 degrees of the view's azimuth; transmission only to the other side. */
static float plain_eval(const hair_t *p, const plain_view_t *c, vec3 t, vec3 n, vec3 wi, float *pdf) {
    float iz = fminf(fmaxf(vdot(t, wi), -1.0f), 1.0f);
    vec3 y = vsub(wi, vscale(t, iz));
    float l = vlen(y);
    float theta_i = asinf(iz);
    float cos_phi = l > 1e-7f ? fminf(fmaxf(vdot(y, c->locy) / l, -1.0f), 1.0f) : 1.0f;
    float abs_phi = acosf(cos_phi);
    float density = plain_theta_pdf(p, c, theta_i) * plain_phi_pdf(p, abs_phi);
    /* The sampler reaches transmission azimuths within 90 degrees of the back only. */
    if (pdf) *pdf = (p->model == HAIR_TRANSMISSION && abs_phi < 0.5f * K_PI) ? 0.0f : density;
    float side = vdot(n, wi);
    if (p->model == HAIR_REFLECTION ? (side < 0.0f || cos_phi < 0.0f) : side >= 0.0f) return 0.0f;
    return density;
}

/* ---- the interface ------------------------------------------------------ */

vec3 hair_bsdf_eval(const hair_t *p, const hair_geom_t *g, vec3 wo, vec3 wi) {
    if (p->model == HAIR_CHIANG) {
        chiang_view_t c;
        if (!chiang_view(p, g->t, g->h, wo, &c)) return v3(0, 0, 0);
        return chiang_eval_view(p, &c, wi, NULL);
    }
    plain_view_t c;
    if (!plain_view(p, g->t, wo, &c)) return v3(0, 0, 0);
    float s = plain_eval(p, &c, g->t, g->n, wi, NULL);
    return v3(s, s, s);
}

float hair_bsdf_pdf(const hair_t *p, const hair_geom_t *g, vec3 wo, vec3 wi) {
    float pdf = 0.0f;
    if (p->model == HAIR_CHIANG) {
        chiang_view_t c;
        if (!chiang_view(p, g->t, g->h, wo, &c)) return 0.0f;
        chiang_eval_view(p, &c, wi, &pdf);
        return pdf;
    }
    plain_view_t c;
    if (!plain_view(p, g->t, wo, &c)) return 0.0f;
    plain_eval(p, &c, g->t, g->n, wi, &pdf);
    return pdf;
}

int hair_bsdf_sample(const hair_t *p, const hair_geom_t *g, vec3 wo, float u0, float u1, float u2, vec3 *wi,
                     vec3 *weight, float *pdf) {
    vec3 S;
    if (p->model == HAIR_CHIANG) {
        chiang_view_t c;
        if (!chiang_view(p, g->t, g->h, wo, &c)) return 0;
        chiang_sample(p, &c, u0, u1, u2, wi);
        S = chiang_eval_view(p, &c, *wi, pdf);
    } else {
        (void)u2;
        plain_view_t c;
        if (!plain_view(p, g->t, wo, &c)) return 0;
        float tt = p->roughness1 * tanf(u0 * (c.a - c.b) + c.b);
        float theta_i = 2.0f * (tt + p->offset) - c.theta_r;
        float phi = p->model == HAIR_REFLECTION
                        ? 2.0f * asinf(fminf(fmaxf(1.0f - 2.0f * u1, -1.0f), 1.0f)) * p->roughness2
                        : K_PI + p->roughness2 * tanf(2.0f * atanf(0.5f * K_PI / p->roughness2) * (u1 - 0.5f));
        float ct = cosf(theta_i);
        *wi = vadd(vadd(vscale(c.locy, cosf(phi) * ct), vscale(c.locx, -sinf(phi) * ct)), vscale(g->t, sinf(theta_i)));
        float s = plain_eval(p, &c, g->t, g->n, *wi, pdf);
        S = v3(s, s, s);
    }
    if (!(*pdf > 0.0f) || !isfinite(*pdf)) return 0;
    *weight = vscale(S, 1.0f / *pdf);
    return visfinite(*weight) && !visblack(*weight);
}
