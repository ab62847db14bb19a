#include "bsdf.h"
#include "sampling.h"
#include "microfacet.h"

int material_from_row(material_t *m, const float *r) {
    for (int i = 0; i < MATERIAL_FLOATS; i++)
        if (!isfinite(r[i])) return -1;
    memset(m, 0, sizeof(*m));
    m->emission = v3(fmaxf(r[0], 0.0f), fmaxf(r[1], 0.0f), fmaxf(r[2], 0.0f));
    /* Range-check floats before converting: a huge value cast to int is
     * undefined behaviour, not a rejected row. */
    if (!(r[3] >= 0.0f && r[3] <= (float)MAX_LOBES)) return -1;
    int n = (int)r[3];
    for (int i = 0; i < n; i++) {
        const float *l = r + 4 + LOBE_FLOATS * i;
        lobe_t *lobe = &m->lobes[m->lobe_count];
        if (!(l[0] >= (float)LOBE_LAMBERT && l[0] <= (float)LOBE_MICROFACET_REFRACTION)) return -1;
        if (!(l[7] >= 0.0f && l[7] <= (float)MF_FLAGS_ALL)) return -1;
        if (!(l[6] >= -1.0f && l[6] < 2147483520.0f)) return -1;
        lobe->type = (int32_t)l[0];
        /* Above 1 as given (Cycles takes a closure's weight as it is);
         * negative weights, which no estimator can carry, cut to 0. */
        lobe->color = v3(fmaxf(l[1], 0.0f), fmaxf(l[2], 0.0f), fmaxf(l[3], 0.0f));
        lobe->exponent = fmaxf(l[4], 0.0f);
        lobe->ior = l[5] > 0.0f ? l[5] : 1.0f;
        lobe->texture = (int32_t)l[6];
        if (lobe_is_microfacet(lobe->type)) {
            lobe->alpha = fminf(fmaxf(l[4], MF_ALPHA_MIN), 1.0f);
            lobe->mf_flags = (int32_t)l[7];
            /* An index-matched interface has no refraction half vector: smooth, as Cycles. */
            if (lobe->type != LOBE_MICROFACET && fabsf(lobe->ior - 1.0f) < 1e-4f)
                lobe->type = lobe->type == LOBE_MICROFACET_GLASS ? LOBE_DIELECTRIC : LOBE_REFRACTION;
        }
        if (lobe_is_delta(lobe->type)) m->flags |= MAT_HAS_DELTA;
        if (lobe_transmits(lobe->type)) m->flags |= MAT_HAS_TRANSMISSION;
        if (lobe->texture >= 0) m->flags |= MAT_HAS_TEXTURE;
        if (visblack(lobe->color) && lobe->texture < 0) continue;
        m->lobe_count++;
    }
    const float *t = r + MATERIAL_TRANSPARENT;
    m->transparent = v3(fmaxf(t[0], 0.0f), fmaxf(t[1], 0.0f), fmaxf(t[2], 0.0f));
    if (!visblack(m->transparent)) m->flags |= MAT_HAS_TRANSPARENT;
    m->holdout = fmaxf(r[MATERIAL_HOLDOUT], 0.0f);
    return 0;
}

void bsdf_init(bsdf_t *b, const material_t *m, const vec3 *colors, int entering) {
    float total = 0.0f;
    b->count = m->lobe_count;
    b->entering = entering;
    b->has_smooth = 0;
    b->has_specular = 0;
    b->bump = BSDF_BUMP_NONE;
    b->transparent = m->transparent;
    for (int i = 0; i < m->lobe_count; i++) {
        b->lobes[i] = m->lobes[i];
        if (colors) b->lobes[i].color = colors[i];
        b->select[i] = kfmax(vluminance(b->lobes[i].color), 0.0f);
        total += b->select[i];
        if (!lobe_is_delta(b->lobes[i].type) && b->select[i] > 0.0f) b->has_smooth = 1;
        if (b->lobes[i].type != LOBE_LAMBERT) b->has_specular = 1;
    }
    for (int i = 0; i < b->count; i++) b->select[i] = total > 0.0f ? b->select[i] / total : 0.0f;
}

/* cos^n a with cos a = 1 - d2 / 2, d2 = |a - b|^2 for unit vectors a, b: the
 * log1p form keeps n up to 1e6 and more accurate where cos a rounds to 1
 * in float, and never evaluates pow(0, 0). */
static inline float cos_pow(vec3 a, vec3 b, float n) {
    vec3 d = vsub(a, b);
    float x = 1.0f - 0.5f * vdot(d, d);
    if (x <= 0.0f) return 0.0f;
    if (n == 0.0f) return 1.0f;
    return expf(n * log1pf(-0.5f * vdot(d, d)));
}

static inline vec3 reflect_z(vec3 w) { return v3(-w.x, -w.y, w.z); }

/* Modified Blinn-Phong normalised so that the albedo at normal incidence is
 * exactly k_s: (n+2)(n+4) / (8 pi (2^(-n/2) + n)). Quadrature shows the
 * albedo is largest there, so it never exceeds k_s; the common (n+8)/(8 pi)
 * gains up to 7.5% (verification.md, 2). */
static inline float blinn_norm(float n) {
    return (n + 2.0f) * (n + 4.0f) / (8.0f * K_PI * (exp2f(-0.5f * n) + n));
}

/* Lambert does not depend on wo, so it is evaluated (and sampled) whichever
 * side of the shading normal the view is on, as Cycles' bsdf_diffuse_eval:
 * a smooth-shaded silhouette sees the view below the interpolated normal.
 * The other lobes need wo above their normal, which the integrator's
 * valid-reflection normal (bsdf_valid_reflection_normal) provides. */
static vec3 lobe_eval(const lobe_t *l, vec3 wo, vec3 wi) {
    if (wi.z <= 0.0f || (wo.z <= 0.0f && l->type != LOBE_LAMBERT)) return v3(0, 0, 0);
    switch (l->type) {
    case LOBE_LAMBERT:
        return vscale(l->color, K_INV_PI);
    case LOBE_PHONG:
        /* k_s (n+2)/(2 pi) cos^n(alpha), alpha from the mirror direction. */
        return vscale(l->color, (l->exponent + 2.0f) / (2.0f * K_PI) * cos_pow(wi, reflect_z(wo), l->exponent));
    case LOBE_BLINN: {
        vec3 h = vnorm(vadd(wo, wi));
        return vscale(l->color, blinn_norm(l->exponent) * cos_pow(h, v3(0, 0, 1), l->exponent));
    }
    default:
        return v3(0, 0, 0);  /* delta lobes have no density */
    }
}

static float lobe_pdf(const lobe_t *l, vec3 wo, vec3 wi) {
    if (wo.z <= 0.0f && l->type != LOBE_LAMBERT) return 0.0f;
    switch (l->type) {
    case LOBE_LAMBERT:
        return pdf_cosine_hemisphere(wi.z);
    case LOBE_PHONG:
        /* (n+1)/(2 pi) cos^n(alpha) over the whole sphere around R; samples
         * under the surface are rejected with weight 0, pdf unchanged. */
        return (l->exponent + 1.0f) / (2.0f * K_PI) * cos_pow(wi, reflect_z(wo), l->exponent);
    case LOBE_BLINN: {
        if (wi.z <= 0.0f) return 0.0f;
        vec3 h = vnorm(vadd(wo, wi));
        float wo_h = vdot(wo, h);
        if (wo_h <= 0.0f) return 0.0f;
        return (l->exponent + 1.0f) / (2.0f * K_PI) * cos_pow(h, v3(0, 0, 1), l->exponent) / (4.0f * wo_h);
    }
    default:
        return 0.0f;
    }
}

/* A direction of density (n+1)/(2 pi) cos^n around +z: cos = u^(1/(n+1)),
 * with sin^2 from expm1 so large n keeps its precision near the axis. */
static vec3 sample_cos_power(float u1, float u2, float n) {
    float lu = logf(fmaxf(1.0f - u1, 1e-38f));  /* 1 - u1 in (0, 1] */
    float cos_t = expf(lu / (n + 1.0f));
    float sin2 = -expm1f(2.0f * lu / (n + 1.0f));
    float sin_t = sqrtf(fmaxf(sin2, 0.0f));
    float phi = 2.0f * K_PI * u2;
    return v3(cosf(phi) * sin_t, sinf(phi) * sin_t, cos_t);
}

/* cos^2(theta_t) eta^2 = eta^2 - 1 + cos^2(theta_i) (Snell), written so
 * that it keeps its digits at grazing incidence: 1 - cos^2 would round away
 * and make index-matched glass reflect or even totally reflect near 90 deg. */
static inline float cos2_t_eta2(float cos_i, float eta) {
    return (eta * eta - 1.0f) + cos_i * cos_i;
}

float fresnel_dielectric(float cos_i, float eta) {
    cos_i = fminf(fmaxf(cos_i, 0.0f), 1.0f);
    float c2 = cos2_t_eta2(cos_i, eta);
    if (c2 <= 0.0f) return 1.0f;
    float cos_t = sqrtf(c2) / eta;
    float r_par = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5f * (r_par * r_par + r_perp * r_perp);
}

/* Cycles' bump_shadowing_term (kernel/closure/bsdf.h) for a bumped normal
 * (+z) over the mesh's normal ns: 0 where wi lies on one side of ns and on
 * the other of the bumped normal (light leaking through opaque geometry);
 * for a diffuse lobe with Bump Map Correction, Smith's GGX G1 at wi's angle
 * to ns, of alpha^2 = tan^2(ns, n) / 8 (Conty Estevez et al. 2019, "A
 * Microfacet-Based Shadowing Function to Solve the Bump Terminator
 * Problem"), which softens the terminator. */
static float bump_term(const bsdf_t *b, vec3 wi, int diffuse) {
    float cos_ns_i = vdot(b->bump_ns, wi), cos_ns_n = b->bump_ns.z;
    if (cos_ns_i * cos_ns_n * wi.z < 0.0f) return 0.0f;
    if (!diffuse || b->bump != BSDF_BUMP_CORRECT) return 1.0f;
    float ci = fabsf(cos_ns_i), cd = fabsf(cos_ns_n);
    if (cd >= 1.0f || ci >= 1.0f) return 1.0f;
    if (ci < 1e-6f) return 0.0f;
    float alpha2 = fminf(fmaxf(0.125f * (1.0f / (cd * cd) - 1.0f), 0.0f), 1.0f);
    float tan2 = (1.0f - ci * ci) / (ci * ci);
    return 2.0f / (1.0f + sqrtf(1.0f + alpha2 * tan2));
}

vec3 bsdf_eval_kinds(const bsdf_t *b, vec3 wo, vec3 wi, int diffuse, int glossy) {
    vec3 f = v3(0, 0, 0);
    for (int i = 0; i < b->count; i++) {
        int type = b->lobes[i].type;
        if (!(type == LOBE_LAMBERT ? diffuse : (!lobe_is_delta(type) && glossy))) continue;
        vec3 fl = lobe_is_microfacet(type) ? microfacet_eval(&b->lobes[i], wo, wi, b->entering)
                                           : lobe_eval(&b->lobes[i], wo, wi);
        if (b->bump) fl = vscale(fl, bump_term(b, wi, type == LOBE_LAMBERT));
        f = vadd(f, fl);
    }
    return f;
}

vec3 bsdf_eval(const bsdf_t *b, vec3 wo, vec3 wi) {
    return bsdf_eval_kinds(b, wo, wi, 1, 1);
}

float bsdf_pdf(const bsdf_t *b, vec3 wo, vec3 wi) {
    float p = 0.0f;
    for (int i = 0; i < b->count; i++)
        if (!lobe_is_delta(b->lobes[i].type) && b->select[i] > 0.0f)
            p += b->select[i] * (lobe_is_microfacet(b->lobes[i].type)
                                     ? microfacet_pdf(&b->lobes[i], wo, wi, b->entering)
                                     : lobe_pdf(&b->lobes[i], wo, wi));
    return p;
}

int bsdf_sample(const bsdf_t *b, vec3 wo, float u1, float u2, bsdf_sample_t *s) {
    if (b->count == 0) return 0;
    /* u1 chooses the lobe, then, rescaled into the lobe's share, samples it
     * (remap_into, as light_select's u does the light). */
    int k = 0;
    float acc = 0.0f;
    for (k = 0; k < b->count - 1; k++) {
        if (u1 < acc + b->select[k]) break;
        acc += b->select[k];
    }
    const lobe_t *l = &b->lobes[k];
    float p_sel = b->select[k];
    if (!(p_sel > 0.0f)) return 0;
    if (wo.z <= 0.0f && l->type != LOBE_LAMBERT) return 0;
    u1 = remap_into(u1, acc, p_sel);
    s->delta = 0;
    s->lobe = k;
    switch (l->type) {
    case LOBE_LAMBERT:
        s->wi = sample_cosine_hemisphere(u1, u2);
        break;
    case LOBE_PHONG: {
        frame f = frame_from_normal(reflect_z(wo));
        s->wi = frame_to_world(&f, sample_cos_power(u1, u2, l->exponent));
        if (s->wi.z <= 0.0f) return 0;  /* under the surface: weight 0 */
        break;
    }
    case LOBE_BLINN: {
        vec3 h = sample_cos_power(u1, u2, l->exponent);
        float wo_h = vdot(wo, h);
        if (wo_h <= 0.0f) return 0;
        s->wi = vsub(vscale(h, 2.0f * wo_h), wo);
        if (s->wi.z <= 0.0f) return 0;
        break;
    }
    case LOBE_MIRROR:
        s->wi = reflect_z(wo);
        s->weight = vscale(l->color, 1.0f / p_sel);
        s->pdf = 0.0f;
        s->delta = 1;
        return 1;
    case LOBE_DIELECTRIC:
    case LOBE_REFRACTION: {
        float eta = b->entering ? l->ior : 1.0f / l->ior;
        float F = fresnel_dielectric(wo.z, eta);
        s->delta = 1;
        s->pdf = 0.0f;
        /* Reflect with probability F (reflection and refraction both carry the
         * tint, as in Cycles' Glass BSDF); the Refraction BSDF only refracts. */
        if (l->type == LOBE_DIELECTRIC && u1 < F) {
            s->wi = reflect_z(wo);
            s->weight = vscale(l->color, 1.0f / p_sel);
            return 1;
        }
        if (F >= 1.0f) return 0;  /* total internal reflection, refraction only */
        float cos_t = sqrtf(fmaxf(0.0f, cos2_t_eta2(wo.z, eta))) / eta;
        /* Snell (thesis 2.5.3): T = -wo / eta + n (cos_i / eta - cos_t). */
        s->wi = v3(-wo.x / eta, -wo.y / eta, -cos_t);
        s->wi = vnorm(s->wi);
        /* Radiance as Cycles carries it, without the 1/eta^2 of basic
         * radiance (Veach 1997, 5.2): the same for closed glass objects, and
         * Cycles' image for a one-plane pane or a camera inside glass. The
         * Refraction BSDF transmits without Fresnel, as Cycles' does. */
        float w = 1.0f / p_sel;
        s->weight = vscale(l->color, w);
        return isfinite(w);
    }
    case LOBE_MICROFACET:
    case LOBE_MICROFACET_GLASS:
    case LOBE_MICROFACET_REFRACTION:
        if (!microfacet_sample(l, wo, u1, u2, b->entering, &s->wi)) return 0;
        break;
    default:
        return 0;
    }
    /* A smooth lobe: the mixture's f and pdf, so the weight is unbiased for
     * the mixture whichever lobe drew the direction. */
    s->pdf = bsdf_pdf(b, wo, s->wi);
    if (!(s->pdf > 0.0f)) return 0;
    s->weight = vscale(bsdf_eval(b, wo, s->wi), fabsf(s->wi.z) / s->pdf);
    return 1;
}

/* Cycles' ensure_valid_specular_reflection (kernel/closure/bsdf_util.h),
 * written from its derivation: the shading normal n, tilted toward ng in the
 * plane of n and ng just enough that the mirror direction of wo leaves the
 * geometric surface at cos >= t = min(0.9 wo.ng, 0.01). With n' = x sin + ng
 * cos, the condition 2 (wo.n') (n'.ng) - wo.ng = t is a quadratic in cos^2,
 * 4 a c^4 - 2 b c^2 + c0 = 0 (a = ix^2 + iz^2, b = 2 (a + iz t), c0 = (iz +
 * t)^2), of which the root with the sign of ix solves the unsquared one. */
vec3 bsdf_valid_reflection_normal(vec3 ng, vec3 wo, vec3 n) {
    float iz = vdot(wo, ng);
    float t = fminf(0.9f * iz, 0.01f);
    float wo_n = vdot(wo, n);
    if (2.0f * wo_n * vdot(n, ng) - iz >= t) return n;
    vec3 x = vsub(n, vscale(ng, vdot(n, ng)));
    float xl = vlen(x);
    x = xl > 1e-7f ? vscale(x, 1.0f / xl) : n;
    float ix = vdot(wo, x);
    float a = ix * ix + iz * iz;
    if (!(a > 0.0f)) return ng;
    float b = 2.0f * (a + iz * t), c = (t + iz) * (t + iz);
    float root = sqrtf(fmaxf(b * b - 4.0f * a * c, 0.0f));
    float nz2 = 0.25f * (ix < 0.0f ? b + root : b - root) / a;
    float nz = sqrtf(fminf(fmaxf(nz2, 0.0f), 1.0f)), nx = sqrtf(fmaxf(1.0f - nz2, 0.0f));
    return vnorm(vadd(vscale(x, nx), vscale(ng, nz)));
}
