#include "microfacet.h"
#include "microfacet_tables.h"
#include "principled_tables.h"


/* tan^2 theta of a direction, finite for z != 0. */
static inline float tan2(vec3 w) { return (w.x * w.x + w.y * w.y) / (w.z * w.z); }

/* The lobe's roughness along the local frame's x and y, after the lobe's
 * rotation (mf_to_lobe). An isotropic lobe has ax == ay. */
typedef struct { float ax, ay; int beck; } mf_rough;

static inline mf_rough lobe_rough(const lobe_t *l) {
    mf_rough r = {l->alpha, l->alpha_y > 0.0f ? l->alpha_y : l->alpha, l->mf_flags & MF_BECKMANN};
    return r;
}
static inline int lobe_aniso(const lobe_t *l) { return l->alpha_y > 0.0f && l->alpha_y != l->alpha; }

/* A local direction into the frame of the lobe's rotated tangent (x along
 * it), and back. */
static inline vec3 mf_to_lobe(const lobe_t *l, vec3 w) {
    return v3(l->rot_c * w.x + l->rot_s * w.y, -l->rot_s * w.x + l->rot_c * w.y, w.z);
}
static inline vec3 mf_from_lobe(const lobe_t *l, vec3 w) {
    return v3(l->rot_c * w.x - l->rot_s * w.y, l->rot_s * w.x + l->rot_c * w.y, w.z);
}

/* tan^2 theta of a direction scaled by the roughness along it,
 * (ax^2 x^2 + ay^2 y^2) / z^2 (Heitz 2014, eq. 80), finite for z != 0. */
static inline float alpha_tan2(mf_rough r, vec3 w) {
    float x = r.ax * w.x, y = r.ay * w.y;
    return (x * x + y * y) / (w.z * w.z);
}

/* D(h), h.z > 0. Isotropic GGX as x^2 + y^2 + alpha^2 z^2 = 1 + (alpha^2 -
 * 1) z^2 for a unit h, which keeps its digits at the peak where z rounds
 * to 1; anisotropic, 1 / (pi ax ay (x^2/ax^2 + y^2/ay^2 + z^2)^2) (Heitz
 * 2014, eqs. 85 and 86 for Beckmann). */
static inline float mf_D(mf_rough r, vec3 h) {
    if (h.z <= 0.0f) return 0.0f;
    float z2 = h.z * h.z;
    if (r.ax == r.ay) {
        float a2 = r.ax * r.ax;
        if (r.beck) return expf(-((h.x * h.x + h.y * h.y) / z2) / a2) / (K_PI * a2 * z2 * z2);
        float d = h.x * h.x + h.y * h.y + a2 * z2;
        return a2 / (K_PI * d * d);
    }
    float x = h.x / r.ax, y = h.y / r.ay;
    if (r.beck) return expf(-(x * x + y * y) / z2) / (K_PI * r.ax * r.ay * z2 * z2);
    float d = x * x + y * y + z2;
    return 1.0f / (K_PI * r.ax * r.ay * d * d);
}

/* Smith Lambda (Heitz 2014, eqs. 72 and 69, with the anisotropic alpha of
 * eq. 80): exact for both distributions. */
static inline float mf_lambda(mf_rough r, vec3 w) {
    if (w.x == 0.0f && w.y == 0.0f) return 0.0f;
    float a;
    if (r.ax == r.ay) {  /* isotropic: alpha^2 tan^2 theta */
        float t2 = (w.x * w.x + w.y * w.y) / (w.z * w.z);
        if (!r.beck) return 0.5f * (sqrtf(1.0f + r.ax * r.ax * t2) - 1.0f);
        a = 1.0f / (r.ax * sqrtf(t2));
    } else {
        float t2 = alpha_tan2(r, w);
        if (!r.beck) return 0.5f * (sqrtf(1.0f + t2) - 1.0f);
        a = 1.0f / sqrtf(t2);
    }
    if (a > 9.0f) return 0.0f;  /* erfc(a) and exp(-a^2) below float resolution */
    return 0.5f * (-erfcf(a) + expf(-a * a) / (a * 1.7724538509f));
}

/* Height-correlated masking-shadowing G2 = 1 / (1 + Lambda_o + Lambda_i)
 * (Heitz 2014, eq. 99), as Cycles' bsdf_G; Lambda_o is the view's
 * (microfacet_view: a function of wo alone, once per shading point). */
static inline float mf_G2(mf_rough r, float lambda_o, vec3 wi) {
    return 1.0f / (1.0f + lambda_o + mf_lambda(r, wi));
}

/* Density of the sampled microfacet normal h, of D = D(h): GGX's visible
 * normals D_wo(h) = G1(wo) max(0, wo.h) D(h) / wo.z (Heitz 2018), G1 = 1 /
 * (1 + Lambda_o), Beckmann's D(h) h.z (Walter 2007, eq. 24-26). */
static inline float mf_h_pdf(mf_rough r, vec3 wo, vec3 h, float d, float lambda_o, float wo_h) {
    if (r.beck) return d * h.z;
    return wo_h > 0.0f ? 1.0f / (1.0f + lambda_o) * wo_h * d / wo.z : 0.0f;
}

/* GGX visible normals by Dupuy & Benyoub 2023, "Sampling Visible GGX Normals
 * with Spherical Caps": in the stretched (alpha = 1) configuration the
 * visible normals are wo + a uniform point of the spherical cap z >= -wo.z;
 * the stretch by (ax, ay) makes it anisotropic (Heitz 2018). */
static vec3 sample_ggx_vndf(mf_rough r, vec3 wo, float u1, float u2) {
    vec3 v = vnorm(v3(r.ax * wo.x, r.ay * wo.y, wo.z));
    float phi = 2.0f * K_PI * u1;
    float z = (1.0f - u2) * (1.0f + v.z) - v.z;
    float s = sqrtf(fmaxf(0.0f, 1.0f - z * z));
    vec3 h = v3(s * cosf(phi) + v.x, s * sinf(phi) + v.y, z + v.z);
    return vnorm(v3(r.ax * h.x, r.ay * h.y, fmaxf(h.z, 0.0f)));
}

/* Beckmann normals by D(h) cos theta_h: the slopes are Gaussian, of
 * squared length -log(1 - u) in the stretched configuration, scaled by
 * (ax, ay); isotropic, tan^2 theta = -alpha^2 log(1 - u). */
static vec3 sample_beckmann(mf_rough r, float u1, float u2) {
    float t2 = -logf(fmaxf(1.0f - u1, 1e-38f));
    float phi = 2.0f * K_PI * u2;
    if (r.ax == r.ay) {
        t2 *= r.ax * r.ax;
        float c = 1.0f / sqrtf(1.0f + t2), s = sqrtf(t2) * c;  /* not sqrt(1 - c^2): small t2 */
        return v3(s * cosf(phi), s * sinf(phi), c);
    }
    float t = sqrtf(t2);
    float sx = r.ax * t * cosf(phi), sy = r.ay * t * sinf(phi);
    float c = 1.0f / sqrtf(1.0f + sx * sx + sy * sy);  /* not sqrt(1 - s^2): small slopes */
    return v3(sx * c, sy * c, c);
}

static inline vec3 sample_h(mf_rough r, vec3 wo, float u1, float u2) {
    return r.beck ? sample_beckmann(r, u1, u2) : sample_ggx_vndf(r, wo, u1, u2);
}

/* ---- Multiscatter GGX ------------------------------------------------- */

/* Bilinear lookup on the 32 x 32 grid of microfacet_tables.h (nodes at
 * i / 31 in both roughness and mu). */
/* fminf(fmaxf(x, 0), 1) without the libm calls the compiler makes of those
 * (it keeps their NaN rules): the same value for every x, NaN giving 0. */
static inline float saturate(float x) { return kfmin(kfmax(x, 0.0f), 1.0f); }

static float table_2d(const float t[MF_TABLE_N][MF_TABLE_N], float r, float mu) {
    float x = saturate(r) * (MF_TABLE_N - 1);
    float y = saturate(mu) * (MF_TABLE_N - 1);
    int i = (int)x, j = (int)y;
    if (i > MF_TABLE_N - 2) i = MF_TABLE_N - 2;
    if (j > MF_TABLE_N - 2) j = MF_TABLE_N - 2;
    float fx = x - (float)i, fy = y - (float)j;
    float a = t[i][j] + (t[i][j + 1] - t[i][j]) * fy;
    float b = t[i + 1][j] + (t[i + 1][j + 1] - t[i + 1][j]) * fy;
    return a + (b - a) * fx;
}

/* Single-scatter albedo of GGX with F = 1 (the Multiscatter tables), for
 * roughness r = sqrt(alpha) and cos theta_o mu, and its cosine-weighted
 * average over mu. */
static float microfacet_ggx_E(float r, float mu) { return table_2d(mf_ggx_E, r, mu); }

static float microfacet_ggx_Eavg(float r) {
    float x = saturate(r) * (MF_TABLE_N - 1);
    int i = (int)x;
    if (i > MF_TABLE_N - 2) i = MF_TABLE_N - 2;
    return mf_ggx_Eavg[i] + (mf_ggx_Eavg[i + 1] - mf_ggx_Eavg[i]) * (x - (float)i);
}

static inline float f0_from_ior(float ior) { float r = (ior - 1.0f) / (ior + 1.0f); return r * r; }

float fresnel_conductor(float cos_i, float n, float k) {
    /* pbrt-v4's FrComplex in double: cos_t = sqrt(1 - sin^2_i / eta^2),
     * r_par = (eta c - cos_t) / (eta c + cos_t), r_perp = (c - eta cos_t) /
     * (c + eta cos_t), R = (|r_par|^2 + |r_perp|^2) / 2; eta -> 0 reflects all. */
    double c = fmin(fmax((double)cos_i, 0.0), 1.0), a = n, b = k;
    double e2r = a * a - b * b, e2i = 2.0 * a * b, e2 = e2r * e2r + e2i * e2i;
    if (!(e2 > 1e-24)) return 1.0f;
    double s2 = 1.0 - c * c;
    /* 1 - s2 / eta^2 = 1 - s2 conj(eta^2) / |eta^2|^2 */
    double zr = 1.0 - s2 * e2r / e2, zi = s2 * e2i / e2;
    double m = sqrt(zr * zr + zi * zi);
    double tr = sqrt(fmax(0.5 * (m + zr), 0.0)), ti = copysign(sqrt(fmax(0.5 * (m - zr), 0.0)), zi);
    double ecr = a * c, eci = b * c;                          /* eta c */
    double etr = a * tr - b * ti, eti = a * ti + b * tr;      /* eta cos_t */
    double p_num = (ecr - tr) * (ecr - tr) + (eci - ti) * (eci - ti);
    double p_den = (ecr + tr) * (ecr + tr) + (eci + ti) * (eci + ti);
    double s_num = (c - etr) * (c - etr) + eti * eti;
    double s_den = (c + etr) * (c + etr) + eti * eti;
    double R = 0.5 * ((p_den > 0.0 ? p_num / p_den : 1.0) + (s_den > 0.0 ? s_num / s_den : 1.0));
    return (float)fmin(fmax(R, 0.0), 1.0);
}

static inline vec3 conductor_rgb(const lobe_t *l, float c) {
    return v3(fresnel_conductor(c, l->f0.x, l->tint.x), fresnel_conductor(c, l->f0.y, l->tint.y),
              fresnel_conductor(c, l->f0.z, l->tint.z));
}

/* The lobe's Fresnel averaged over the hemisphere (cosine-weighted), the Fss
 * of Cycles' energy preservation: Schlick's F0 + (1 - F0) / 21, the F82
 * tint's less B / 126, the generalized Schlick's mix(f0, 1, s) at the
 * exact dielectric average; a constant F is itself. */
static vec3 fresnel_average(const lobe_t *l) {
    vec3 c = l->color, one = v3(1, 1, 1);
    if (l->mf_flags & MF_FRESNEL_GENERALIZED) {
        float F0 = f0_from_ior(l->ior);
        float s = F0 < 1.0f ? saturate((l->fss - F0) / (1.0f - F0)) : 1.0f;
        return vadd(l->f0, vscale(vsub(one, l->f0), s));
    }
    if (l->mf_flags & MF_FRESNEL_F82) {
        vec3 f = vsub(vadd(l->f0, vscale(vsub(one, l->f0), 1.0f / 21.0f)), vscale(l->tint, 1.0f / 126.0f));
        return v3(saturate(f.x), saturate(f.y), saturate(f.z));
    }
    if (l->mf_flags & MF_FRESNEL_CONDUCTOR) {
        /* Cycles' bsdf_microfacet_setup_fresnel_conductor: the F82-tint fit
         * through F(1) and F(1/7), then its average. (6/7)^5 = 0.46266436,
         * 1 / ((1/7) (6/7)^6) = 17.651384. */
        vec3 F0 = conductor_rgb(l, 1.0f), F82 = conductor_rgb(l, 1.0f / 7.0f);
        vec3 B = vscale(vsub(vadd(F0, vscale(vsub(one, F0), 0.46266436f)), F82), 17.651384f);
        vec3 f = vsub(vadd(F0, vscale(vsub(one, F0), 1.0f / 21.0f)), vscale(B, 1.0f / 126.0f));
        return v3(saturate(f.x), saturate(f.y), saturate(f.z));
    }
    if (l->mf_flags & MF_FRESNEL_SCHLICK) return vadd(c, vscale(vsub(one, c), 1.0f / 21.0f));
    return c;
}

/* Cycles' microfacet_ggx_preserve_energy: the single-scatter lobe times
 * 1 + Fms (1 - E) / E, E the single-scatter albedo at wo, Fms the
 * multiple-bounce Fresnel of Kulla & Conty 2017 (appendix) from the
 * lobe's average Fresnel Fss. A white lobe's albedo is then 1 at every wo. */
/* The tables' roughness of a lobe, Cycles' sqrt(sqrt(alpha_x alpha_y)). */
static inline float table_roughness(const lobe_t *l) {
    return lobe_aniso(l) ? sqrtf(sqrtf(l->alpha * l->alpha_y)) : sqrtf(l->alpha);
}

/* E_out, if not NULL: E at mu, which the layer's albedo needs too. */
static vec3 multiscatter_factor(const lobe_t *l, float mu, float *E_out) {
    float r = table_roughness(l);
    float E = microfacet_ggx_E(r, mu), E_avg = microfacet_ggx_Eavg(r);
    if (E_out) *E_out = E;
    float missing = (1.0f - E) / E;
    vec3 fss = fresnel_average(l);
    vec3 out;
    float *o = &out.x;
    const float *f = &fss.x;
    for (int k = 0; k < 3; k++) {
        float fk = saturate(f[k]);
        float fms = fk * E_avg / (1.0f - fk * (1.0f - E_avg));
        o[k] = 1.0f + fms * missing;
    }
    return out;
}

/* Multiscatter GGX glass, as Cycles: both of its lobes times 1 / E, E the
 * albedo of the single-scatter glass at wo (reflection and refraction, no
 * 1 / eta^2), by trilinear lookup in (roughness, mu, z) with z =
 * sqrt((ior - 1) / (ior + 1)), from the table of eta's side. */
static float glass_energy_scale(const lobe_t *l, float mu, float eta) {
    int side = eta < 1.0f;
    float ior = side ? 1.0f / eta : eta;
    float c[3] = {table_roughness(l), mu, sqrtf(fabsf((ior - 1.0f) / (ior + 1.0f)))};
    int i[3];
    float f[3];
    for (int k = 0; k < 3; k++) {
        float x = saturate(c[k]) * (MF_GLASS_N - 1);
        i[k] = (int)x;
        if (i[k] > MF_GLASS_N - 2) i[k] = MF_GLASS_N - 2;
        f[k] = x - (float)i[k];
    }
    float E = 0.0f;
    for (int d = 0; d < 8; d++) {
        int a = d & 1, b = (d >> 1) & 1, e = (d >> 2) & 1;
        float w = (a ? f[0] : 1.0f - f[0]) * (b ? f[1] : 1.0f - f[1]) * (e ? f[2] : 1.0f - f[2]);
        E += w * mf_glass_E[side][i[0] + a][i[1] + b][i[2] + e];
    }
    return 1.0f / E;  /* the tables' smallest entry is 0.02 */
}

/* Glass's energy compensation at wo, as Cycles' microfacet_ggx_preserve_energy
 * with Fss the transmission tint: 1 + Fms (1 - E) / E per channel, which
 * for a white tint is 1 / E. E_avg (2 int E mu dmu) is the lobe's fss. */
static vec3 glass_energy_factor(const lobe_t *l, float mu, float eta) {
    float inv_e = glass_energy_scale(l, mu, eta);
    if (!(l->mf_flags & MF_FRESNEL_GENERALIZED)) return v3(inv_e, inv_e, inv_e);
    float missing = inv_e - 1.0f, e_avg = l->e_avg[eta > 1.0f];
    vec3 out;
    const float *t = &l->tint.x;
    float *o = &out.x;
    for (int k = 0; k < 3; k++) {
        float f = saturate(t[k]);
        o[k] = 1.0f + f * e_avg / (1.0f - f * (1.0f - e_avg)) * missing;
    }
    return out;
}

float microfacet_glass_e_avg(const lobe_t *l, int entering) {
    enum { N = 32 };
    float eta = entering ? l->ior : 1.0f / l->ior, sum = 0.0f;
    for (int i = 0; i < N; i++) {
        float mu = ((float)i + 0.5f) / N;
        sum += 2.0f * mu / glass_energy_scale(l, mu, eta);
    }
    return sum / N;
}

/* ---- reflection ------------------------------------------------------- */

/* A dielectric's reflectance R and transmittance T at wo.h = c, its colour
 * included: F and 1 - F of the exact Fresnel, or the Principled glass's
 * generalized Schlick (Cycles' FresnelGeneralizedSchlick, exponent < 0):
 * R = mix(f0, 1, s), T = tint (1 - R), s the real F remapped from F0..1. */
void dielectric_fresnel(const lobe_t *l, float c, float eta, vec3 *R, vec3 *T) {
    float F = fresnel_dielectric(c, eta);
    if (!(l->mf_flags & MF_FRESNEL_GENERALIZED)) {
        *R = vscale(l->color, F);
        *T = vscale(l->color, 1.0f - F);
        return;
    }
    float F0 = f0_from_ior(eta);
    float s = F0 < 1.0f ? saturate((F - F0) / (1.0f - F0)) : 1.0f;
    vec3 fg = vadd(l->f0, vscale(vsub(v3(1, 1, 1), l->f0), s));
    *R = vmul(l->color, fg);
    *T = vmul(vmul(l->color, l->tint), vsub(v3(1, 1, 1), fg));
}

static inline vec3 reflection_fresnel(const lobe_t *l, float wo_h) {
    int flags = l->mf_flags;
    if (!(flags & (MF_FRESNEL_SCHLICK | MF_FRESNEL_GENERALIZED | MF_FRESNEL_F82 | MF_FRESNEL_CONDUCTOR))) return l->color;
    if (flags & MF_FRESNEL_CONDUCTOR) return vmul(l->color, conductor_rgb(l, wo_h));
    vec3 one = v3(1, 1, 1);
    if (flags & MF_FRESNEL_GENERALIZED) {
        /* Cycles' exponent < 0 case: the real Fresnel remapped from F0..1 to f0..1. */
        float F0 = f0_from_ior(l->ior);
        float s = F0 < 1.0f ? saturate((fresnel_dielectric(wo_h, l->ior) - F0) / (1.0f - F0)) : 1.0f;
        return vmul(l->color, vadd(l->f0, vscale(vsub(one, l->f0), s)));
    }
    float c = saturate(wo_h), s = 1.0f - c, s2 = s * s, s5 = s2 * s2 * s;
    if (flags & MF_FRESNEL_F82) {
        vec3 f = vsub(vadd(l->f0, vscale(vsub(one, l->f0), s5)), vscale(l->tint, c * s5 * s));
        return vmul(l->color, v3(saturate(f.x), saturate(f.y), saturate(f.z)));
    }
    return vadd(l->color, vscale(vsub(one, l->color), s5));
}

vec3 microfacet_reflection_fresnel(const lobe_t *l, float c) { return reflection_fresnel(l, c); }

float fresnel_dielectric_avg(float eta) {
    /* Midpoint rule in mu^2 (2 mu dmu = d(mu^2)), fine enough near grazing. */
    enum { N = 256 };
    double sum = 0.0;
    for (int i = 0; i < N; i++) sum += fresnel_dielectric(sqrtf(((float)i + 0.5f) / N), eta);
    return (float)(sum / N);
}

/* s of the table (trilinear, nodes at k / 15; z past the last node 0.99 clamped as Cycles). */
static float gen_schlick_s(float r, float mu, float ior) {
    float c[3] = {r, mu, sqrtf(fabsf((ior - 1.0f) / (ior + 1.0f)))};
    int i[3];
    float f[3];
    for (int k = 0; k < 3; k++) {
        float x = saturate(c[k]) * (MF_SCHLICK_N - 1);
        i[k] = (int)x;
        if (i[k] > MF_SCHLICK_N - 2) i[k] = MF_SCHLICK_N - 2;
        f[k] = x - (float)i[k];
    }
    float s = 0.0f;
    for (int d = 0; d < 8; d++) {
        int a = d & 1, b = (d >> 1) & 1, e = (d >> 2) & 1;
        float w = (a ? f[0] : 1.0f - f[0]) * (b ? f[1] : 1.0f - f[1]) * (e ? f[2] : 1.0f - f[2]);
        s += w * mf_gen_schlick_s[i[0] + a][i[1] + b][i[2] + e];
    }
    return s;
}

/* bsdf_microfacet_estimate_albedo of a generalized-Schlick lobe, per
 * channel, without its colour, times Cycles' Multiscatter darkening
 * (1 + Fms (1 - E) / E) / (1 / E), which it folds into the closure weight. */
static vec3 layer_albedo(const lobe_t *l, float mu, const mf_view_t *mv) {
    float r = table_roughness(l);
    float s = gen_schlick_s(r, mu, l->ior);
    vec3 a = vadd(l->f0, vscale(vsub(v3(1, 1, 1), l->f0), s));
    if ((l->mf_flags & MF_MULTISCATTER) && l->type == LOBE_MICROFACET) {
        /* The view's E and compensation are at the same mu (the tables clamp it to [0, 1]). */
        float E = mv ? mv->E : microfacet_ggx_E(r, mu);
        vec3 m = mv ? mv->energy : multiscatter_factor(l, mu, NULL);
        a = vmul(a, vscale(m, E));  /* darkening = m / energy_scale, energy_scale = 1 / E */
    }
    return a;
}

vec3 microfacet_layer_albedo(const lobe_t *l, float mu, const mf_view_t *v) {
    return layer_albedo(l, saturate(mu), v);
}

vec3 microfacet_layer_transmit(const lobe_t *l, float mu) {
    return microfacet_layer_transmit_albedo(l, mu, layer_albedo(l, saturate(mu), NULL));
}

vec3 microfacet_layer_transmit_albedo(const lobe_t *l, float mu, vec3 a) {
    mu = saturate(mu);
    float t = saturate(1.0f - l->layer_weight * fmaxf(a.x, fmaxf(a.y, a.z)));
    vec3 out = v3(t, t, t);
    if ((l->mf_flags & MF_COAT) && !(l->tint.x == 1.0f && l->tint.y == 1.0f && l->tint.z == 1.0f)) {
        /* Beer's law through a coat of unit thickness along the refracted view. */
        float ior = fmaxf(l->ior, 1.0f);
        float cos_t = sqrtf(fmaxf(1.0f - (1.0f - mu * mu) / (ior * ior), 1e-12f));
        const float *tc = &l->tint.x;
        float *o = &out.x;
        for (int k = 0; k < 3; k++) {
            float tr = tc[k] > 0.0f ? powf(tc[k], 1.0f / cos_t) : 0.0f;
            o[k] *= 1.0f + l->layer_weight * (tr - 1.0f);
        }
    }
    return out;
}

float microfacet_albedo_estimate(const lobe_t *l, float mu) {
    mu = saturate(mu);
    if (l->mf_flags & MF_FRESNEL_GENERALIZED) {
        vec3 a = layer_albedo(l, mu, NULL);
        return (a.x + a.y + a.z) / 3.0f;
    }
    if (l->mf_flags & (MF_FRESNEL_F82 | MF_FRESNEL_CONDUCTOR)) {
        vec3 a = fresnel_average(l);
        return (a.x + a.y + a.z) / 3.0f;
    }
    return 1.0f;
}

/* Glass picks reflection or refraction by the macro-surface Fresnel at wo,
 * as the smooth glass does, kept within [0.125, 0.875] (the clamp of
 * Cycles' glass sampling): rough glass refracts also where the smooth one
 * reflects totally, and the choice must not depend on h, which is drawn
 * after it from the same two numbers. */
static inline float glass_reflect_prob(const lobe_t *l, vec3 wo, float eta) {
    if (l->type == LOBE_MICROFACET_REFRACTION) return 0.0f;
    return kfmin(kfmax(fresnel_dielectric(wo.z, eta), 0.125f), 0.875f);
}

static inline float lobe_eta(const lobe_t *l, int entering) {
    return entering ? l->ior : 1.0f / l->ior;
}

/* The microfacet normal of a refraction wo -> wi (Walter eq. 16), on wo's
 * side, or 0 if there is none (wo.h and wi.h must have opposite signs). */
static int refraction_half(vec3 wo, vec3 wi, float eta, vec3 *h) {
    vec3 v = vadd(wo, vscale(wi, eta));
    float len2 = vdot(v, v);
    if (!(len2 > 0.0f)) return 0;
    v = vscale(v, 1.0f / sqrtf(len2));
    if (v.z < 0.0f) v = vneg(v);
    if (!(vdot(wo, v) > 0.0f && vdot(wi, v) < 0.0f)) return 0;
    *h = v;
    return 1;
}

vec3 microfacet_energy(const lobe_t *l, float mu, int entering) {
    if (!(l->mf_flags & MF_MULTISCATTER)) return v3(1, 1, 1);
    if (l->type == LOBE_MICROFACET) return multiscatter_factor(l, mu, NULL);
    if (l->type == LOBE_MICROFACET_GLASS) return glass_energy_factor(l, mu, lobe_eta(l, entering));
    return v3(1, 1, 1);
}

void microfacet_view(const lobe_t *l, vec3 wo, int entering, mf_view_t *v) {
    v->E = 0.0f;
    if ((l->mf_flags & MF_MULTISCATTER) && l->type == LOBE_MICROFACET)
        v->energy = multiscatter_factor(l, wo.z, &v->E);
    else
        v->energy = microfacet_energy(l, wo.z, entering);
    mf_rough r = lobe_rough(l);
    if (r.ax != r.ay) wo = mf_to_lobe(l, wo);
    v->lambda_o = wo.z > 0.0f ? mf_lambda(r, wo) : 0.0f;
    v->p_r = l->type == LOBE_MICROFACET ? 1.0f : glass_reflect_prob(l, wo, lobe_eta(l, entering));
}

vec3 microfacet_eval(const lobe_t *l, vec3 wo, vec3 wi, int entering) {
    mf_view_t v;
    microfacet_view(l, wo, entering, &v);
    return microfacet_eval_pdf(l, &v, wo, wi, entering, NULL);
}

vec3 microfacet_eval_energy(const lobe_t *l, vec3 wo, vec3 wi, int entering, vec3 energy) {
    mf_view_t v;
    microfacet_view(l, wo, entering, &v);
    v.energy = energy;
    return microfacet_eval_pdf(l, &v, wo, wi, entering, NULL);
}

float microfacet_pdf(const lobe_t *l, vec3 wo, vec3 wi, int entering) {
    mf_view_t v;
    microfacet_view(l, wo, entering, &v);
    return microfacet_pdf_view(l, &v, wo, wi, entering);
}

/* f (want_f) and, if pdf is not NULL, the pdf at wi: one direction's share
 * h, D and Lambda. */
static inline vec3 mf_eval_pdf(const lobe_t *l, const mf_view_t *mv, vec3 wo, vec3 wi, int entering, int want_f,
                               float *pdf) {
    vec3 zero = v3(0, 0, 0);
    if (pdf) *pdf = 0.0f;
    if (wo.z <= 0.0f || wi.z == 0.0f) return zero;
    mf_rough r = lobe_rough(l);
    if (r.ax != r.ay) {
        wo = mf_to_lobe(l, wo);
        wi = mf_to_lobe(l, wi);
    }
    float lo = mv->lambda_o;
    if (l->type == LOBE_MICROFACET) {
        if (wi.z < 0.0f) return zero;
        vec3 h = vnorm(vadd(wo, wi));
        float D = mf_D(r, h), wo_h = vdot(wo, h);
        /* dh / dwi = 1 / (4 wo.h) (Walter eq. 14). */
        if (pdf && wo_h > 0.0f) *pdf = mf_h_pdf(r, wo, h, D, lo, wo_h) / (4.0f * wo_h);
        if (!want_f) return zero;
        float v = D * mf_G2(r, lo, wi) / (4.0f * wo.z * wi.z);
        vec3 f = vscale(reflection_fresnel(l, wo_h), v);
        if (l->mf_flags & MF_MULTISCATTER) f = vmul(f, mv->energy);
        return f;
    }
    float eta = lobe_eta(l, entering);
    float p_r = mv->p_r;
    vec3 scale = mv->energy;
    if (wi.z > 0.0f) {
        if (l->type == LOBE_MICROFACET_REFRACTION) return zero;
        vec3 h = vnorm(vadd(wo, wi));
        float D = mf_D(r, h), wo_h = vdot(wo, h);
        if (pdf && p_r != 0.0f && wo_h > 0.0f) *pdf = p_r * mf_h_pdf(r, wo, h, D, lo, wo_h) / (4.0f * wo_h);
        if (!want_f) return zero;
        vec3 R, T;
        dielectric_fresnel(l, wo_h, eta, &R, &T);
        return vmul(R, vscale(scale, D * mf_G2(r, lo, wi) / (4.0f * wo.z * wi.z)));
    }
    vec3 h;
    if (!refraction_half(wo, wi, eta, &h)) return zero;
    float wo_h = vdot(wo, h), wi_h = vdot(wi, h);
    float D = mf_D(r, h);
    float denom = wo_h + eta * wi_h;
    if (pdf) {
        /* dh / dwi = eta^2 |wi.h| / (wo.h + eta wi.h)^2 (Walter eq. 17). */
        float p = (1.0f - p_r) * mf_h_pdf(r, wo, h, D, lo, wo_h) * eta * eta * -wi_h / (denom * denom);
        *pdf = isfinite(p) ? p : 0.0f;
    }
    if (!want_f) return zero;
    /* The Refraction BSDF transmits without Fresnel, as the smooth one. */
    vec3 R, T = l->color;
    if (l->type != LOBE_MICROFACET_REFRACTION) dielectric_fresnel(l, wo_h, eta, &R, &T);
    /* Walter eq. 21 (wo on index 1's side, wi on eta's) times eta^2: no
     * 1/eta^2, as the smooth glass (bsdf.c) and Cycles' bsdf_microfacet_eval. */
    float v = D * mf_G2(r, lo, wi) * eta * eta * wo_h * -wi_h / (wo.z * -wi.z * denom * denom);
    return isfinite(v) ? vmul(T, vscale(scale, v)) : zero;
}

vec3 microfacet_eval_pdf(const lobe_t *l, const mf_view_t *v, vec3 wo, vec3 wi, int entering, float *pdf) {
    return mf_eval_pdf(l, v, wo, wi, entering, 1, pdf);
}

float microfacet_pdf_view(const lobe_t *l, const mf_view_t *v, vec3 wo, vec3 wi, int entering) {
    float p;
    mf_eval_pdf(l, v, wo, wi, entering, 0, &p);
    return p;
}

int microfacet_sample(const lobe_t *l, vec3 wo, float u1, float u2, int entering, vec3 *wi) {
    if (wo.z <= 0.0f) return 0;
    float eta = lobe_eta(l, entering);
    int refract = 0;
    if (l->type != LOBE_MICROFACET) {
        float p_r = glass_reflect_prob(l, wo, eta);
        if (u1 < p_r) {
            u1 = u1 / p_r;
        } else {
            refract = 1;
            u1 = (u1 - p_r) / (1.0f - p_r);
        }
        u1 = fminf(u1, 0x1.fffffep-1f);
    }
    mf_rough r = lobe_rough(l);
    vec3 h = r.ax != r.ay ? mf_from_lobe(l, sample_h(r, mf_to_lobe(l, wo), u1, u2)) : sample_h(r, wo, u1, u2);
    float wo_h = vdot(wo, h);
    if (!(wo_h > 0.0f)) return 0;
    if (!refract) {
        *wi = vsub(vscale(h, 2.0f * wo_h), wo);
        return wi->z > 0.0f;
    }
    /* Snell about h: cos^2 theta_t eta^2 = eta^2 - 1 + (wo.h)^2. */
    float c2 = (eta * eta - 1.0f) + wo_h * wo_h;
    if (c2 <= 0.0f) return 0;  /* total internal reflection at this microfacet */
    float cos_t = sqrtf(c2) / eta;
    *wi = vnorm(vadd(vscale(wo, -1.0f / eta), vscale(h, wo_h / eta - cos_t)));
    return wi->z < 0.0f;
}
