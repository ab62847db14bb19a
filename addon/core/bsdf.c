#include "bsdf.h"
#include "sampling.h"

vec3 bsdf_eval(const material_t *m, vec3 wo, vec3 wi) {
    if (wo.z <= 0.0f || wi.z <= 0.0f) return v3(0, 0, 0);
    return vscale(m->albedo, K_INV_PI);
}

float bsdf_pdf(const material_t *m, vec3 wo, vec3 wi) {
    (void)m;
    if (wo.z <= 0.0f) return 0.0f;
    return pdf_cosine_hemisphere(wi.z);
}

int bsdf_sample(const material_t *m, vec3 wo, float u1, float u2, bsdf_sample_t *s) {
    if (wo.z <= 0.0f) return 0;
    s->wi = sample_cosine_hemisphere(u1, u2);
    s->pdf = pdf_cosine_hemisphere(s->wi.z);
    if (s->pdf <= 0.0f) return 0;
    /* f cos / pdf = (rho / pi) cos / (cos / pi) = rho exactly. */
    s->weight = m->albedo;
    return 1;
}
