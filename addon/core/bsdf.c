#include "bsdf.h"
#include "sampling.h"
#include "microfacet.h"
#include "sheen_tables.h"

int material_from_row(material_t *m, const float *r) {
    for (int i = 0; i < MATERIAL_FLOATS; i++)
        if (!isfinite(r[i])) return -1;
    memset(m, 0, sizeof(*m));
    m->emission = v3(fmaxf(r[0], 0.0f), fmaxf(r[1], 0.0f), fmaxf(r[2], 0.0f));
    /* Range-check floats before converting: a huge value cast to int is
     * undefined behaviour, not a rejected row. */
    if (!(r[3] >= 0.0f && r[3] <= (float)MAX_LOBES)) return -1;
    int n = (int)r[3];
    int index_of[MAX_LOBES];  /* row lobe -> stored lobe, -1 if dropped (black) */
    for (int i = 0; i < n; i++) {
        index_of[i] = -1;
        const float *l = r + 4 + LOBE_FLOATS * i;
        lobe_t *lobe = &m->lobes[m->lobe_count];
        if (!(l[0] >= (float)LOBE_LAMBERT && l[0] <= (float)LOBE_VELVET)) return -1;
        int hair = lobe_is_hair((int)l[0]);
        if (!(l[7] >= 0.0f && l[7] <= (hair ? (float)HAIR_FLAGS_MAX : (float)MF_FLAGS_ALL))) return -1;
        if (!(l[6] >= -1.0f && l[6] < 2147483520.0f)) return -1;
        if (!(l[14] >= 0.0f && l[14] < (float)(1u << MAX_LOBES))) return -1;
        lobe->type = (int32_t)l[0];
        /* Above 1 as given (Cycles takes a closure's weight as it is);
         * negative weights, which no estimator can carry, cut to 0. */
        lobe->color = v3(fmaxf(l[1], 0.0f), fmaxf(l[2], 0.0f), fmaxf(l[3], 0.0f));
        lobe->exponent = fmaxf(l[4], 0.0f);
        lobe->ior = l[5] > 0.0f ? l[5] : 1.0f;
        lobe->texture = (int32_t)l[6];
        /* Negative reflectances and tints cut to 0 (B of the F82 tint may be negative). */
        lobe->f0 = v3(fmaxf(l[8], 0.0f), fmaxf(l[9], 0.0f), fmaxf(l[10], 0.0f));
        lobe->tint = v3(l[11], l[12], l[13]);
        lobe->above = (uint32_t)l[14];
        lobe->layer_weight = fminf(fmaxf(l[15], 0.0f), 1.0f);
        if (lobe->type == LOBE_SHEEN) lobe->exponent = fminf(fmaxf(l[4], 1e-3f), 1.0f);
        if (lobe->type == LOBE_VELVET) lobe->exponent = fminf(fmaxf(l[4], 0.0f), 1.0f);
        if (lobe->type == LOBE_MIRROR) lobe->mf_flags = (int32_t)l[7] & (MF_FRESNEL_GENERALIZED | MF_FRESNEL_F82 | MF_FRESNEL_CONDUCTOR);
        if (lobe->type == LOBE_DIELECTRIC) lobe->mf_flags = (int32_t)l[7] & MF_FRESNEL_GENERALIZED;
        if (!(lobe->mf_flags & MF_FRESNEL_F82)) lobe->tint = v3(fmaxf(l[11], 0.0f), fmaxf(l[12], 0.0f), fmaxf(l[13], 0.0f));
        if (lobe_is_microfacet(lobe->type)) {
            lobe->alpha = fminf(fmaxf(l[4], MF_ALPHA_MIN), 1.0f);
            lobe->alpha_y = l[16] > 0.0f ? fminf(fmaxf(l[16], MF_ALPHA_MIN), 1.0f) : lobe->alpha;
            lobe->rot_c = 1.0f;
            lobe->aspect = 1.0f;
            /* Anisotropic as exported, even where both alphas clamp alike
             * (a program's roughness may bring them apart). */
            if (l[16] > 0.0f && l[16] != l[4] && l[4] > 0.0f) {
                lobe->aspect = fminf(fmaxf(l[16] / l[4], 1e-6f), 1e6f);
                /* Cycles rotates T about N by Rotation x 2 pi (svm/closure.h). */
                float a = 2.0f * K_PI * (l[17] - floorf(l[17]));
                lobe->rot_c = cosf(a);
                lobe->rot_s = sinf(a);
                m->flags |= MAT_HAS_ANISOTROPIC;
            }
            lobe->mf_flags = (int32_t)l[7];
            if (lobe->type != LOBE_MICROFACET) lobe->mf_flags &= ~(MF_FRESNEL_F82 | MF_COAT | MF_FRESNEL_CONDUCTOR);
            if (lobe->type == LOBE_MICROFACET_REFRACTION) lobe->mf_flags &= ~MF_FRESNEL_GENERALIZED;
            /* An index-matched interface has no refraction half vector: smooth, as Cycles. */
            if (lobe->type != LOBE_MICROFACET && fabsf(lobe->ior - 1.0f) < 1e-4f)
                lobe->type = lobe->type == LOBE_MICROFACET_GLASS ? LOBE_DIELECTRIC : LOBE_REFRACTION;
            if (lobe->type == LOBE_MICROFACET_GLASS && (lobe->mf_flags & MF_MULTISCATTER) &&
                (lobe->mf_flags & MF_FRESNEL_GENERALIZED))
                for (int entering = 0; entering < 2; entering++)
                    lobe->e_avg[(entering ? lobe->ior : 1.0f / lobe->ior) > 1.0f] = microfacet_glass_e_avg(lobe, entering);
        }
        if (hair) {
            /* A hair row (materials.py, hair_row): [4] Roughness (the Hair BSDF's
             * RoughnessU), [5] IOR, [7] the parametrization + 4 x Random
             * Roughness in 1/65535ths, [8-10] the parametrization's colour,
             * [11-13] Melanin, Melanin Redness, Random Color, [15] Coat,
             * [16] Radial Roughness (RoughnessV), [17] Offset (radians);
             * kept in the lobe as lobe_hair reads them. */
            int32_t fl = (int32_t)l[7];
            lobe->exponent = l[4];
            lobe->ior = l[5];
            lobe->mf_flags = fl & 3;
            lobe->alpha = (float)(fl >> 2) / 65535.0f;
            lobe->f0 = v3(l[8], l[9], l[10]);
            lobe->tint = v3(l[11], l[12], l[13]);
            lobe->alpha_y = l[16];
            lobe->rot_c = l[17];
            lobe->above = 0;
            lobe->texture = -1;
            m->flags |= MAT_HAS_HAIR;
        }
        if (lobe_is_delta(lobe->type)) m->flags |= MAT_HAS_DELTA;
        if (lobe_transmits(lobe->type)) m->flags |= MAT_HAS_TRANSMISSION;
        if (lobe->texture >= 0) m->flags |= MAT_HAS_TEXTURE;
        if (lobe_is_layer(lobe)) lobe->fss = fresnel_dielectric_avg(lobe->ior);
        if (visblack(lobe->color) && lobe->texture < 0) continue;
        index_of[i] = m->lobe_count++;
    }
    /* The masks name row lobes; a layer dropped as black passes everything. */
    for (int i = 0; i < m->lobe_count; i++) {
        uint32_t above = 0;
        for (int j = 0; j < n; j++)
            if ((m->lobes[i].above >> j) & 1u && index_of[j] >= 0 && index_of[j] != i &&
                lobe_is_layer(&m->lobes[index_of[j]]))
                above |= 1u << index_of[j];
        m->lobes[i].above = above;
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
    b->has_layers = 0;
    b->view_set = 0;
    b->hair_set = 0;
    b->own_normal = m->own_normal;
    b->own_frame = b->own_bump = 0;
    for (int i = 0; m->own_normal && i < m->lobe_count; i++) b->lobe_n[i] = m->lobe_n[i];
    for (int i = 0; i < m->lobe_count; i++) {
        b->lobes[i] = m->lobes[i];
        if (colors) b->lobes[i].color = colors[i];
        if (b->lobes[i].above) b->has_layers = 1;
        b->select[i] = kfmax(vluminance(b->lobes[i].color), 0.0f);
        total += b->select[i];
        if (!lobe_is_delta(b->lobes[i].type) && b->select[i] > 0.0f) b->has_smooth = 1;
        /* Cycles' Translucent takes maybe_ensure_valid_specular_reflection(N) as well. */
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

/* The half width criterion: f cos theta_i at wo = n falls to half its peak at
 * the same theta for the Phong or Blinn-Phong lobe as for GGX (height-
 * correlated Smith, F = 1). For GGX, with s = sin^2(theta / 2) and k =
 * 1/alpha^2 - 1, D(theta/2) / D(0) = (1 + s k)^-2 and Smith's G is G1(wi) =
 * 2 / (1 + w), w = sqrt(1 + alpha^2 tan^2 theta), tan^2 = 4 s (1 - s) /
 * (1 - 2s)^2; the half width solves g(s) = 2 ln 2 - 2 log1p(s k) - log1p(w)
 * = 0, decreasing from ln 2 at s = 0 to -inf at s = 1/2. Newton's method
 * from the root without G, (sqrt 2 - 1) / k, reaches it to double
 * precision in eight steps over alpha in [MF_ALPHA_MIN, 1]. Then cos theta =
 * 1 - 2s, and Phong's cos^(n+1) theta = 1/2 or Blinn-Phong's cos^n(theta/2)
 * cos theta = 1/2 gives n (log1p keeps narrow lobes exact). */
double bsdf_glossy_exponent(int type, double roughness) {
    double r = roughness < 0.0 ? 0.0 : roughness > 1.0 ? 1.0 : roughness;
    double alpha = r * r, a2 = alpha * alpha;
    if (!(a2 > 0.0)) return INFINITY;
    double k = 1.0 / a2 - 1.0, ln2 = 0.69314718055994531;
    double s = k > 0.0 ? fmin(0.41421356237309505 / k, 0.45) : 0.45;
    for (int i = 0; i < 8; i++) {
        double c = 1.0 - 2.0 * s;
        double w = sqrt(1.0 + a2 * 4.0 * s * (1.0 - s) / (c * c));
        double g = 2.0 * ln2 - 2.0 * log1p(s * k) - log1p(w);
        double dg = -2.0 * k / (1.0 + s * k) - a2 * 2.0 / (c * c * c * w * (1.0 + w));
        double next = s - g / dg;
        /* Kept inside (0, 1/2): halfway to the bound it would cross. */
        s = next > 0.0 && next < 0.5 ? next : 0.5 * (s + (next >= 0.5 ? 0.5 : 0.0));
    }
    double n = type == LOBE_BLINN ? (-ln2 - log1p(-2.0 * s)) / (0.5 * log1p(-s))
                                  : -ln2 / log1p(-2.0 * s) - 1.0;
    return n > 0.0 ? n : 0.0;
}

/* ---- the microfibre sheen (Cycles' bsdf_sheen.h) ---- */

typedef struct { float a, b, R; } sheen_ltc_t;

/* The fitted transform at cos theta_o = mu (sheen_tables.h, bilinear, nodes at k / 31). */
static sheen_ltc_t sheen_lookup(float mu, float r) {
    float x = fminf(fmaxf(mu, 0.0f), 1.0f) * (SHEEN_TABLE_N - 1);
    float y = fminf(fmaxf(r, 0.0f), 1.0f) * (SHEEN_TABLE_N - 1);
    int i = (int)x, j = (int)y;
    if (i > SHEEN_TABLE_N - 2) i = SHEEN_TABLE_N - 2;
    if (j > SHEEN_TABLE_N - 2) j = SHEEN_TABLE_N - 2;
    float fx = x - (float)i, fy = y - (float)j, v[3];
    for (int c = 0; c < 3; c++) {
        const float (*t)[SHEEN_TABLE_N] = sheen_ltc[c];
        float a = t[i][j] + (t[i][j + 1] - t[i][j]) * fy;
        float b = t[i + 1][j] + (t[i + 1][j + 1] - t[i + 1][j]) * fy;
        v[c] = a + (b - a) * fx;
    }
    sheen_ltc_t s = {v[0], v[1], v[2]};
    /* Cycles drops the closure where the fit is degenerate. */
    if (!(fabsf(s.a) >= 1e-5f && s.R >= 1e-5f)) s.a = s.b = s.R = 0.0f;
    return s;
}

float bsdf_sheen_albedo(const lobe_t *l, float mu) { return sheen_lookup(mu, l->exponent).R; }

/* The tangent toward wo's azimuth (make_orthonormals_tangent(N, wi)). */
static inline void sheen_frame(vec3 wo, vec3 *t, vec3 *b) {
    float len = sqrtf(wo.x * wo.x + wo.y * wo.y);
    *t = len > 1e-7f ? v3(wo.x / len, wo.y / len, 0.0f) : v3(1, 0, 0);
    *b = v3(-t->y, t->x, 0.0f);
}

/* The transformed cosine's density at wi (cosine included): A^2 wi.z /
 * (pi |M^-1 wi|^4), M^-1 w = (A w_t + B w_z, A w_b, w_z). */
static float sheen_density(sheen_ltc_t s, vec3 wo, vec3 wi) {
    if (wi.z <= 0.0f || s.R == 0.0f) return 0.0f;
    vec3 t, b;
    sheen_frame(wo, &t, &b);
    float x = s.a * vdot(wi, t) + s.b * wi.z, y = s.a * vdot(wi, b);
    float len2 = x * x + y * y + wi.z * wi.z;
    return K_INV_PI * wi.z * (s.a / len2) * (s.a / len2);
}

/* Ashikhmin's velvet as Cycles' bsdf_ashikhmin_velvet_eval: an inverted
 * Gaussian of cot^2 theta_h, D = exp(-cot^2 / s^2) / (pi s^2 sin^4), s =
 * max(sigma, 0.01), with G = min(1, 2 cos_h |cos| / |wo.h|) on both sides;
 * f = D G / (4 cos_o cos_i). Both above the normal. */
static float velvet_f(float sigma, vec3 wo, vec3 wi) {
    if (!(wo.z > 0.0f && wi.z > 0.0f)) return 0.0f;
    vec3 h = vnorm(vadd(wo, wi));
    float cos_h = h.z, cos_hi = fabsf(vdot(wo, h));
    if (!(fabsf(cos_h) < 1.0f - 1e-5f && cos_hi > 1e-5f)) return 0.0f;
    float s = fmaxf(sigma, 0.01f), inv_s2 = 1.0f / (s * s);
    float r = fmaxf(cos_h / cos_hi, 1e-5f);
    float G = fminf(1.0f, fminf(2.0f * r * wo.z, 2.0f * r * wi.z));
    float sin2 = 1.0f - cos_h * cos_h;
    float D = expf(-(cos_h * cos_h) / sin2 * inv_s2) * inv_s2 * K_INV_PI / (sin2 * sin2);
    return 0.25f * D * G / (wo.z * wi.z);
}

/* Lambert does not depend on wo, so it is evaluated (and sampled) whichever
 * side of the shading normal the view is on, as Cycles' bsdf_diffuse_eval:
 * a smooth-shaded silhouette sees the view below the interpolated normal.
 * The other lobes need wo above their normal, which the integrator's
 * valid-reflection normal (bsdf_valid_reflection_normal) provides. */
static vec3 lobe_eval(const lobe_t *l, vec3 wo, vec3 wi) {
    if (l->type == LOBE_TRANSLUCENT) return wi.z < 0.0f ? vscale(l->color, K_INV_PI) : v3(0, 0, 0);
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
    case LOBE_VELVET:
        return vscale(l->color, velvet_f(l->exponent, wo, wi));
    case LOBE_SHEEN: {
        /* f cos = colour R D_LTC: the lobe's reflectance R(mu) times its density. */
        sheen_ltc_t s = sheen_lookup(wo.z, l->exponent);
        return vscale(l->color, s.R * sheen_density(s, wo, wi) / wi.z);
    }
    default:
        return v3(0, 0, 0);  /* delta lobes have no density */
    }
}

static float lobe_pdf(const lobe_t *l, vec3 wo, vec3 wi) {
    if (wo.z <= 0.0f && !lobe_is_diffuse(l->type)) return 0.0f;
    switch (l->type) {
    case LOBE_TRANSLUCENT:
        return pdf_cosine_hemisphere(-wi.z);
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
    case LOBE_SHEEN:
        return sheen_density(sheen_lookup(wo.z, l->exponent), wo, wi);
    case LOBE_VELVET:
        return wi.z > 0.0f ? 0.5f * K_INV_PI : 0.0f;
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

/* Cycles' bump_shadowing_term (kernel/closure/bsdf.h) for a bumped normal
 * (+z) over the mesh's normal ns: 0 where wi lies on one side of ns and on
 * the other of the bumped normal (light leaking through opaque geometry);
 * for a diffuse lobe with Bump Map Correction, Smith's GGX G1 at wi's angle
 * to ns, of alpha^2 = tan^2(ns, n) / 8 (Conty Estevez et al. 2019, "A
 * Microfacet-Based Shadowing Function to Solve the Bump Terminator
 * Problem"), which softens the terminator. */
static float bump_term(int mode, vec3 bump_ns, vec3 wi, int diffuse) {
    float cos_ns_i = vdot(bump_ns, wi), cos_ns_n = bump_ns.z;
    if (cos_ns_i * cos_ns_n * wi.z < 0.0f) return 0.0f;
    if (!diffuse || mode != BSDF_BUMP_CORRECT) return 1.0f;
    float ci = fabsf(cos_ns_i), cd = fabsf(cos_ns_n);
    if (cd >= 1.0f || ci >= 1.0f) return 1.0f;
    if (ci < 1e-6f) return 0.0f;
    float alpha2 = fminf(fmaxf(0.125f * (1.0f / (cd * cd) - 1.0f), 0.0f), 1.0f);
    float tan2 = (1.0f - ci * ci) / (ci * ci);
    return 2.0f / (1.0f + sqrtf(1.0f + alpha2 * tan2));
}

/* What of a lobe's colour its albedo keeps at wo's cosine mu, where the
 * colour is not its albedo: a layer's Fresnel (generalized Schlick, F82)
 * and the sheen's reflectance; 1 for the others. */
static float lobe_albedo_factor(const lobe_t *l, float mu) {
    if ((l->type == LOBE_MICROFACET || l->type == LOBE_MIRROR) &&
        (l->mf_flags & (MF_FRESNEL_GENERALIZED | MF_FRESNEL_F82 | MF_FRESNEL_CONDUCTOR)))
        return microfacet_albedo_estimate(l, mu);
    if (l->type == LOBE_SHEEN) return bsdf_sheen_albedo(l, mu);
    return 1.0f;
}

/* w in lobe i's frame: the shading frame unless the lobe has a normal of its own. */
static inline vec3 lobe_w(const bsdf_t *b, int i, vec3 w) {
    return ((b->own_frame >> i) & 1u) ? frame_to_local(&b->lf[i], w) : w;
}

/* The layered view of b at wo: each lobe's scale (the layers above it) and
 * the selection probabilities by luminance of colour x scale x the lobe's
 * estimated albedo, as Cycles' sample_weight. A function of wo alone, so
 * bsdf_sample and bsdf_pdf agree. Without layers, 1 and b->select. */
static void layered_view(const bsdf_t *b, vec3 wo, layered_t *v) {
    for (int i = 0; i < b->count; i++) {
        v->scale[i] = v3(1, 1, 1);
        v->select[i] = b->select[i];
        if (lobe_is_microfacet(b->lobes[i].type))
            microfacet_view(&b->lobes[i], lobe_w(b, i, wo), b->entering, &v->mf[i]);
    }
    if (!b->has_layers) return;
    /* A layer's albedo, looked up once for what it transmits and for its
     * own selection weight (lobe_albedo_factor). */
    vec3 transmit[MAX_LOBES];
    float albedo[MAX_LOBES];
    for (int j = 0; j < b->count; j++) {
        const lobe_t *l = &b->lobes[j];
        albedo[j] = -1.0f;
        if (l->type == LOBE_SHEEN) {
            /* closure_layering_weight of the sheen's albedo: weight x tint x R. */
            float cz = lobe_w(b, j, wo).z;
            albedo[j] = bsdf_sheen_albedo(l, cz);
            vec3 a = vscale(l->f0, albedo[j]);
            float t = fminf(fmaxf(1.0f - fmaxf(a.x, fmaxf(a.y, a.z)), 0.0f), 1.0f);
            transmit[j] = v3(t, t, t);
        } else if (lobe_is_layer(l)) {
            float cz = lobe_w(b, j, wo).z;
            vec3 a = microfacet_layer_albedo(l, cz, lobe_is_microfacet(l->type) ? &v->mf[j] : NULL);
            transmit[j] = microfacet_layer_transmit_albedo(l, cz, a);
            albedo[j] = (a.x + a.y + a.z) / 3.0f;
        }
    }
    float total = 0.0f;
    for (int i = 0; i < b->count; i++) {
        const lobe_t *l = &b->lobes[i];
        for (int j = 0; j < b->count; j++)
            if ((l->above >> j) & 1u) v->scale[i] = vmul(v->scale[i], transmit[j]);
        float af = albedo[i] >= 0.0f ? albedo[i] : lobe_albedo_factor(l, lobe_w(b, i, wo).z);
        v->select[i] = kfmax(vluminance(vmul(l->color, v->scale[i])) * af, 0.0f);
        total += v->select[i];
    }
    for (int i = 0; i < b->count; i++) v->select[i] = total > 0.0f ? v->select[i] / total : 0.0f;
}

void bsdf_prepare(bsdf_t *b, vec3 wo) {
    layered_view(b, wo, &b->view);
    b->view_wo = wo;
    b->view_set = 1;
}

/* The view at wo: bsdf_prepare's if it was at this wo, else computed in *tmp. */
static const layered_t *view_at(const bsdf_t *b, vec3 wo, layered_t *tmp) {
    if (b->view_set && wo.x == b->view_wo.x && wo.y == b->view_wo.y && wo.z == b->view_wo.z) return &b->view;
    layered_view(b, wo, tmp);
    return tmp;
}

void lobe_hair(const lobe_t *l, float random, hair_t *p) {
    if (l->type != LOBE_HAIR) {
        hair_plain_setup(p, l->type == LOBE_HAIR_TRANSMISSION, l->exponent, l->alpha_y, l->rot_c);
        return;
    }
    hair_inputs_t in = {l->mf_flags, l->f0, l->tint.x, l->tint.y, l->tint.z, l->exponent, l->alpha_y,
                        l->layer_weight, l->ior, l->rot_c, l->alpha};
    hair_chiang_setup(p, &in, random);
}

void bsdf_set_hair(bsdf_t *b, const hair_geom_t *g, float random) {
    b->hair = *g;
    b->hair_random = random;
    b->hair_set = 1;
}

/* A hair lobe's f (its S over |cos|, the integrator multiplies it back)
 * and pdf; none without the strand. */
static vec3 hair_lobe_eval(const bsdf_t *b, const lobe_t *l, vec3 wo, vec3 wi) {
    if (!b->hair_set || !(fabsf(wi.z) > 1e-7f)) return v3(0, 0, 0);
    hair_t p;
    lobe_hair(l, b->hair_random, &p);
    return vscale(vmul(l->color, hair_bsdf_eval(&p, &b->hair, wo, wi)), 1.0f / fabsf(wi.z));
}
static float hair_lobe_pdf(const bsdf_t *b, const lobe_t *l, vec3 wo, vec3 wi) {
    if (!b->hair_set) return 0.0f;
    hair_t p;
    lobe_hair(l, b->hair_random, &p);
    return hair_bsdf_pdf(&p, &b->hair, wo, wi);
}

/* Lobe i's own pdf at wi (a smooth lobe's). */
static inline float lobe_pdf_at(const bsdf_t *b, const layered_t *v, int i, vec3 wo, vec3 wi) {
    const lobe_t *l = &b->lobes[i];
    if (l->type == LOBE_LAMBERT && !((b->own_frame >> i) & 1u)) return pdf_cosine_hemisphere(wi.z);
    if (lobe_is_microfacet(l->type))
        return microfacet_pdf_view(l, &v->mf[i], lobe_w(b, i, wo), lobe_w(b, i, wi), b->entering);
    if (lobe_is_hair(l->type)) return hair_lobe_pdf(b, l, wo, wi);
    return lobe_pdf(l, lobe_w(b, i, wo), lobe_w(b, i, wi));
}

/* f of the lobes of the kinds asked for and, if pdf is not NULL, the
 * mixture's pdf at wi (all kinds, pdf_layered's), in one pass over the
 * lobes; fd, if not NULL, gets the diffuse lobes' part of f (eval_layered's
 * with glossy 0). */
static inline vec3 eval_pdf_layered(const bsdf_t *b, const layered_t *v, vec3 wo, vec3 wi, int diffuse, int glossy,
                                    float *pdf, vec3 *fd) {
    vec3 f = v3(0, 0, 0), f_diffuse = v3(0, 0, 0);
    float p = 0.0f;
    for (int i = 0; i < b->count; i++) {
        const lobe_t *l = &b->lobes[i];
        int type = l->type;
        /* The sheen and the translucent lobe are diffuse, as Cycles labels them. */
        int seen = lobe_is_diffuse(type) || type == LOBE_SHEEN ? diffuse : (!lobe_is_delta(type) && glossy);
        float pv = 0.0f, *pi = pdf && !lobe_is_delta(type) && v->select[i] > 0.0f ? &pv : NULL;
        if (!seen) {
            if (pi) p += v->select[i] * lobe_pdf_at(b, v, i, wo, wi);
            continue;
        }
        if ((b->own_frame >> i) & 1u) {
            /* In the lobe's frame, its cosine for the caller's (bsdf.h). */
            vec3 o = frame_to_local(&b->lf[i], wo), d = frame_to_local(&b->lf[i], wi);
            vec3 fi;
            if (lobe_is_microfacet(type)) {
                fi = microfacet_eval_pdf(l, &v->mf[i], o, d, b->entering, pi);
            } else {
                fi = lobe_eval(l, o, d);
                if (pi) *pi = lobe_is_hair(type) ? hair_lobe_pdf(b, l, wo, wi) : lobe_pdf(l, o, d);
            }
            if ((b->own_bump >> i) & 1u)
                fi = vscale(fi, bump_term(b->own_bump_mode, b->lobe_bump_ns[i], d, lobe_is_diffuse(type)));
            float c = fabsf(wi.z);
            vec3 t = c > 1e-7f ? vmul(fi, vscale(v->scale[i], fabsf(d.z) / c)) : v3(0, 0, 0);
            f = vadd(f, t);
            if (fd && (lobe_is_diffuse(type) || type == LOBE_SHEEN)) f_diffuse = vadd(f_diffuse, t);
            if (pi) p += v->select[i] * *pi;
            continue;
        }
        vec3 fi;
        if (type == LOBE_LAMBERT) {
            /* lobe_eval's and lobe_pdf's, inline: the commonest lobe. */
            fi = wi.z <= 0.0f ? v3(0, 0, 0) : vscale(l->color, K_INV_PI);
            if (pi) *pi = pdf_cosine_hemisphere(wi.z);
        } else if (lobe_is_microfacet(type)) {
            fi = microfacet_eval_pdf(l, &v->mf[i], wo, wi, b->entering, pi);
        } else if (lobe_is_hair(type)) {
            fi = hair_lobe_eval(b, l, wo, wi);
            if (pi) *pi = hair_lobe_pdf(b, l, wo, wi);
        } else {
            fi = lobe_eval(l, wo, wi);
            if (pi) *pi = lobe_pdf(l, wo, wi);
        }
        if (b->bump) fi = vscale(fi, bump_term(b->bump, b->bump_ns, wi, lobe_is_diffuse(type)));
        vec3 t = vmul(fi, v->scale[i]);
        f = vadd(f, t);
        if (fd && (lobe_is_diffuse(type) || type == LOBE_SHEEN)) f_diffuse = vadd(f_diffuse, t);
        if (pi) p += v->select[i] * *pi;
    }
    if (pdf) *pdf = p;
    if (fd) *fd = f_diffuse;
    return f;
}

static vec3 eval_layered(const bsdf_t *b, const layered_t *v, vec3 wo, vec3 wi, int diffuse, int glossy) {
    return eval_pdf_layered(b, v, wo, wi, diffuse, glossy, NULL, NULL);
}

static float pdf_layered(const bsdf_t *b, const layered_t *v, vec3 wo, vec3 wi) {
    float p = 0.0f;
    for (int i = 0; i < b->count; i++)
        if (!lobe_is_delta(b->lobes[i].type) && v->select[i] > 0.0f) p += v->select[i] * lobe_pdf_at(b, v, i, wo, wi);
    return p;
}

vec3 bsdf_eval_kinds(const bsdf_t *b, vec3 wo, vec3 wi, int diffuse, int glossy) {
    layered_t tmp;
    return eval_layered(b, view_at(b, wo, &tmp), wo, wi, diffuse, glossy);
}

float bsdf_sample_weight(const bsdf_t *b, vec3 wo) {
    layered_t tmp;
    const layered_t *v = view_at(b, wo, &tmp);
    float sum = 0.0f;
    for (int i = 0; i < b->count; i++)
        sum += kfmax(vavg(vmul(b->lobes[i].color, v->scale[i])) * lobe_albedo_factor(&b->lobes[i], lobe_w(b, i, wo).z),
                     0.0f);
    return sum;
}

vec3 bsdf_eval(const bsdf_t *b, vec3 wo, vec3 wi) {
    return bsdf_eval_kinds(b, wo, wi, 1, 1);
}

vec3 bsdf_eval_kinds_pdf(const bsdf_t *b, vec3 wo, vec3 wi, int diffuse, int glossy, float *pdf) {
    layered_t tmp;
    return eval_pdf_layered(b, view_at(b, wo, &tmp), wo, wi, diffuse, glossy, pdf, NULL);
}

vec3 bsdf_eval_split(const bsdf_t *b, vec3 wo, vec3 wi, vec3 *f_diffuse) {
    layered_t tmp;
    return eval_pdf_layered(b, view_at(b, wo, &tmp), wo, wi, 1, 1, NULL, f_diffuse);
}

float bsdf_pdf(const bsdf_t *b, vec3 wo, vec3 wi) {
    layered_t tmp;
    return pdf_layered(b, view_at(b, wo, &tmp), wo, wi);
}

static int sample_lobe(const bsdf_t *b, const layered_t *v, int k, float acc, vec3 wo, float u1, float u2,
                       bsdf_sample_t *s);

int bsdf_sample(const bsdf_t *b, vec3 wo, float u1, float u2, bsdf_sample_t *s) {
    if (b->count == 0) return 0;
    layered_t tmp;
    const layered_t *v = view_at(b, wo, &tmp);
    /* u1 chooses the lobe, then, rescaled into the lobe's share, samples it
     * (remap_into, as light_select's u does the light). */
    int k = 0;
    float acc = 0.0f;
    for (k = 0; k < b->count - 1; k++) {
        if (u1 < acc + v->select[k]) break;
        acc += v->select[k];
    }
    if (!((b->own_frame >> k) & 1u)) {
        if (!sample_lobe(b, v, k, acc, wo, u1, u2, s)) return 0;
        s->transmitted = s->wi.z < 0.0f;
        if (s->delta) return 1;
    } else {
        /* Drawn in the lobe's frame, then the mixture's f and pdf at it in the shading frame. */
        if (!sample_lobe(b, v, k, acc, frame_to_local(&b->lf[k], wo), u1, u2, s)) return 0;
        s->transmitted = s->wi.z < 0.0f;
        s->wi = frame_to_world(&b->lf[k], s->wi);
        if (s->delta) return 1;
    }
    /* A smooth lobe: the mixture's f and pdf, so the weight is unbiased for
     * the mixture whichever lobe drew the direction. */
    s->f = eval_pdf_layered(b, v, wo, s->wi, 1, 1, &s->pdf, &s->f_diffuse);
    if (!(s->pdf > 0.0f)) return 0;
    s->weight = vscale(s->f, fabsf(s->wi.z) / s->pdf);
    return 1;
}

/* Draws wi from lobe k alone at wo, in its frame: a delta lobe's sample
 * whole (weight, pdf 0), a smooth one's direction only. */
static int sample_lobe(const bsdf_t *b, const layered_t *v, int k, float acc, vec3 wo, float u1, float u2,
                       bsdf_sample_t *s) {
    const lobe_t *l = &b->lobes[k];
    float p_sel = v->select[k];
    vec3 color = vmul(l->color, v->scale[k]);  /* a delta lobe's throughput */
    if (!(p_sel > 0.0f)) return 0;
    if (wo.z <= 0.0f && !lobe_is_diffuse(l->type) && !lobe_is_hair(l->type)) return 0;
    u1 = remap_into(u1, acc, p_sel);
    s->delta = 0;
    s->lobe = k;
    switch (l->type) {
    case LOBE_LAMBERT:
        s->wi = sample_cosine_hemisphere(u1, u2);
        break;
    case LOBE_TRANSLUCENT:
        s->wi = sample_cosine_hemisphere(u1, u2);
        s->wi.z = -s->wi.z;
        break;
    case LOBE_VELVET: {
        /* Uniform over the hemisphere, as Cycles. */
        float z = u1, r = sqrtf(fmaxf(1.0f - z * z, 0.0f)), phi = 2.0f * K_PI * u2;
        s->wi = v3(r * cosf(phi), r * sinf(phi), z);
        if (s->wi.z <= 0.0f) return 0;
        break;
    }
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
    case LOBE_SHEEN: {
        /* A cosine direction through M = (M^-1)^-1: ((x - B z) / A, y / A, z). */
        sheen_ltc_t sh = sheen_lookup(wo.z, l->exponent);
        if (sh.R == 0.0f) return 0;
        vec3 c = sample_cosine_hemisphere(u1, u2), t, bt;
        sheen_frame(wo, &t, &bt);
        vec3 d = vnorm(v3((c.x - c.z * sh.b) / sh.a, c.y / sh.a, c.z));
        s->wi = vadd(vadd(vscale(t, d.x), vscale(bt, d.y)), v3(0, 0, d.z));
        if (s->wi.z <= 0.0f) return 0;
        break;
    }
    case LOBE_MIRROR:
        s->wi = reflect_z(wo);
        /* The Principled mirror's Fresnel at wo (its colour included). */
        if (l->mf_flags) color = vmul(microfacet_reflection_fresnel(l, wo.z), v->scale[k]);
        s->weight = vscale(color, 1.0f / p_sel);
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
        /* The Principled glass: R = mix(f0, 1, s) and T = tint (1 - R)
         * (microfacet.h), chosen by F as well, each weighed by its share. */
        vec3 R = color, T = color;
        if (l->mf_flags & MF_FRESNEL_GENERALIZED) {
            lobe_t lc = *l;
            lc.color = color;
            dielectric_fresnel(&lc, wo.z, eta, &R, &T);
            R = vscale(R, F > 0.0f ? 1.0f / F : 0.0f);
            T = vscale(T, F < 1.0f ? 1.0f / (1.0f - F) : 0.0f);
        }
        if (l->type == LOBE_DIELECTRIC && u1 < F) {
            s->wi = reflect_z(wo);
            s->weight = vscale(R, 1.0f / p_sel);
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
        s->weight = vscale(T, w);
        return isfinite(w);
    }
    case LOBE_MICROFACET:
    case LOBE_MICROFACET_GLASS:
    case LOBE_MICROFACET_REFRACTION:
        if (!microfacet_sample(l, wo, u1, u2, b->entering, &s->wi)) return 0;
        break;
    case LOBE_HAIR:
    case LOBE_HAIR_REFLECTION:
    case LOBE_HAIR_TRANSMISSION: {
        if (!b->hair_set) return 0;
        /* A third number for the hair's Mp cone azimuth (the least
         * important of its three): a hash of u1 and u2's bits (Jenkins'
         * final mix, as rng.h), so u1 (the lobe, then theta) and u2 (the
         * azimuth) keep their full precision and stratification. */
        uint32_t x, y;
        memcpy(&x, &u1, 4);
        memcpy(&y, &u2, 4);
        x ^= y * 0x9E3779B9u;
        x ^= x >> 16; x *= 0x7feb352dU; x ^= x >> 15; x *= 0x846ca68bU; x ^= x >> 16;
        float uc = (float)(x >> 8) * 0x1p-24f;
        hair_t p;
        vec3 w;
        float pdf;
        lobe_hair(l, b->hair_random, &p);
        if (!hair_bsdf_sample(&p, &b->hair, wo, u1, uc, u2, &s->wi, &w, &pdf)) return 0;
        break;
    }
    default:
        return 0;
    }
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
