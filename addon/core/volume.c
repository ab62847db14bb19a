#include "volume.h"

#include <math.h>
#include <string.h>

/* Cycles clamps g so the lobe stays a function (volume_henyey_greenstein_setup). */
#define HG_G_MAX (1.0f - 1e-3f)

static inline float clampg(float g) { return isfinite(g) ? fmaxf(-HG_G_MAX, fminf(HG_G_MAX, g)) : 0.0f; }
static inline vec3 nonneg(const float *p) { return v3(fmaxf(p[0], 0.0f), fmaxf(p[1], 0.0f), fmaxf(p[2], 0.0f)); }

int volume_from_row(volume_t *v, const float *row) {
    for (int k = 0; k < VOLUME_FLOATS; k++)
        if (!isfinite(row[k])) return -1;
    v->sigma_a = nonneg(row + VOLUME_SIGMA_A);
    v->emission = nonneg(row + VOLUME_EMISSION);
    int n = (int)row[VOLUME_LOBE_COUNT];
    if (n < 0 || n > VOLUME_LOBES) return -1;
    v->lobe_count = 0;
    v->program = -1;
    v->majorant = 0.0f;
    for (int i = 0; i < n; i++) {
        const float *l = row + VOLUME_LOBE0 + VOLUME_LOBE_FLOATS * i;
        vec3 s = nonneg(l);
        if (visblack(s)) continue;
        v->lobe_sigma_s[v->lobe_count] = s;
        v->lobe_g[v->lobe_count++] = clampg(l[3]);
    }
    return 0;
}

void vstack_init(const volume_set_t *vs, vstack_t *st) {
    st->n = 0;
    if (vs->world >= 0) st->v[st->n++] = (int16_t)vs->world;
}

void vstack_cross(vstack_t *st, int32_t vol, int entering) {
    if (vol < 0) return;
    for (int i = 0; i < st->n; i++) {
        if (st->v[i] != vol) continue;
        if (entering) return;  /* inside it already (overlapping copies count once, as Cycles) */
        for (int j = i + 1; j < st->n; j++) st->v[j - 1] = st->v[j];
        st->n--;
        return;
    }
    if (entering && st->n < VOLUME_STACK) st->v[st->n++] = (int16_t)vol;
}

void volume_eval(const volume_set_t *vs, const volume_t *v, vec3 p, volume_t *u) {
    *u = *v;
    if (v->program < 0) return;
    svm_hit_t hit;
    memset(&hit, 0, sizeof hit);
    /* As Cycles shades a volume point: P the point, the coordinates its object's. */
    hit.in[SVM_IN_POSITION] = p;
    hit.in[SVM_IN_ORIGIN] = vs->origin;
    memcpy(hit.coords, v->coords, sizeof hit.coords);
    for (int k = 0; k < 9; k++) hit.object[k] = k % 4 == 0 ? 1.0f : 0.0f;
    svm_result_t res;
    svm_run(vs->code + v->program, &hit, NULL, 0, &res);
    float c[3];
    for (int slot = 0; slot < VOLUME_SLOT_LOBE0 + v->lobe_count; slot++) {
        if (!res.has_color[slot]) continue;
        c[0] = res.color[slot].x, c[1] = res.color[slot].y, c[2] = res.color[slot].z;
        for (int k = 0; k < 3; k++) c[k] = isfinite(c[k]) && c[k] > 0.0f ? c[k] : 0.0f;
        vec3 x = v3(c[0], c[1], c[2]);
        if (slot == VOLUME_SLOT_SIGMA_A) u->sigma_a = x;
        else if (slot == VOLUME_SLOT_EMISSION) u->emission = x;
        else u->lobe_sigma_s[slot - VOLUME_SLOT_LOBE0] = x;
    }
}

static vec3 volume_sigma_t(const volume_t *v) {
    vec3 t = v->sigma_a;
    for (int k = 0; k < v->lobe_count; k++) t = vadd(t, v->lobe_sigma_s[k]);
    return t;
}

float volume_majorant_bound(const volume_set_t *vs, const volume_t *v, vec3 lo, vec3 hi) {
    float m = 0.0f;
    const int n = VOLUME_MAJORANT_GRID;
    for (int i = 0; i <= n; i++)
        for (int j = 0; j <= n; j++)
            for (int k = 0; k <= n; k++) {
                vec3 f = v3((float)i / n, (float)j / n, (float)k / n);
                vec3 p = v3(lo.x + f.x * (hi.x - lo.x), lo.y + f.y * (hi.y - lo.y), lo.z + f.z * (hi.z - lo.z));
                volume_t u;
                volume_eval(vs, v, p, &u);
                vec3 t = volume_sigma_t(&u);
                m = fmaxf(m, fmaxf(t.x, fmaxf(t.y, t.z)));
            }
    return m * VOLUME_MAJORANT_MARGIN;
}

/* Adds volume v's coefficients to the medium being summed. */
static void medium_add(medium_t *m, vec3 *sigma_a, const volume_t *v) {
    *sigma_a = vadd(*sigma_a, v->sigma_a);
    m->emission = vadd(m->emission, v->emission);
    for (int k = 0; k < v->lobe_count; k++) {
        vec3 ss = v->lobe_sigma_s[k];
        m->sigma_s = vadd(m->sigma_s, ss);
        if (m->lobe_count < MEDIUM_LOBES) {
            m->lobe_sigma_s[m->lobe_count] = ss;
            m->lobe_g[m->lobe_count++] = v->lobe_g[k];
        } else {
            m->lobe_sigma_s[MEDIUM_LOBES - 1] = vadd(m->lobe_sigma_s[MEDIUM_LOBES - 1], ss);
        }
    }
}

int medium_at(const volume_set_t *vs, const vstack_t *st, vec3 p, medium_t *m) {
    vec3 sigma_a = v3(0, 0, 0);
    m->sigma_s = m->emission = v3(0, 0, 0);
    m->lobe_count = 0;
    for (int i = 0; i < st->n; i++) {
        volume_t u;
        volume_eval(vs, &vs->volumes[st->v[i]], p, &u);
        medium_add(m, &sigma_a, &u);
    }
    m->sigma_t = vadd(sigma_a, m->sigma_s);
    return !visblack(m->sigma_t) || !visblack(m->emission);
}

float medium_majorant(const volume_set_t *vs, const vstack_t *st) {
    float sum = 0.0f;
    for (int i = 0; i < st->n; i++) {
        const volume_t *v = &vs->volumes[st->v[i]];
        vec3 t = volume_sigma_t(v);
        sum += v->program >= 0 ? v->majorant : fmaxf(t.x, fmaxf(t.y, t.z));
    }
    return sum;
}

vec3 medium_ratio_tracking(const volume_set_t *vs, const vstack_t *st, vec3 o, vec3 d, float t0, float t1,
                           rng_t *rng) {
    float mu = medium_majorant(vs, st);
    vec3 tr = v3(1, 1, 1);
    if (!(mu > 0.0f)) mu = 1.0f;  /* a density bound of 0: still tracked, the bound only sets the step */
    float t = t0;
    for (int n = 0; n < VOLUME_TRACKING_MAX; n++) {
        t -= log1pf(-rng_next(rng)) / mu;
        if (!(t < t1)) return tr;
        medium_t m;
        medium_at(vs, st, vadd(o, vscale(d, t)), &m);
        /* E[prod (1 - sigma_t / mu)] = exp(-int sigma_t) for any mu > 0. */
        tr = vmul(tr, v3(1.0f - m.sigma_t.x / mu, 1.0f - m.sigma_t.y / mu, 1.0f - m.sigma_t.z / mu));
        if (visblack(tr) || !visfinite(tr)) return v3(0, 0, 0);
    }
    return v3(0, 0, 0);
}

int medium_of(const volume_set_t *vs, const vstack_t *st, medium_t *m) {
    vec3 sigma_a = v3(0, 0, 0);
    m->sigma_s = m->emission = v3(0, 0, 0);
    m->lobe_count = 0;
    for (int i = 0; i < st->n; i++) {
        const volume_t *v = &vs->volumes[st->v[i]];
        sigma_a = vadd(sigma_a, v->sigma_a);
        m->emission = vadd(m->emission, v->emission);
        for (int k = 0; k < v->lobe_count; k++) {
            m->sigma_s = vadd(m->sigma_s, v->lobe_sigma_s[k]);
            if (m->lobe_count < MEDIUM_LOBES) {
                m->lobe_sigma_s[m->lobe_count] = v->lobe_sigma_s[k];
                m->lobe_g[m->lobe_count++] = v->lobe_g[k];
            } else {
                m->lobe_sigma_s[MEDIUM_LOBES - 1] = vadd(m->lobe_sigma_s[MEDIUM_LOBES - 1], v->lobe_sigma_s[k]);
            }
        }
    }
    m->sigma_t = vadd(sigma_a, m->sigma_s);
    return !visblack(m->sigma_t) || !visblack(m->emission);
}

static inline float tr1(float sigma, float d) {
    if (!(sigma > 0.0f)) return 1.0f;
    return isfinite(d) ? expf(-sigma * d) : 0.0f;
}

vec3 medium_transmittance(const medium_t *m, float d) {
    return v3(tr1(m->sigma_t.x, d), tr1(m->sigma_t.y, d), tr1(m->sigma_t.z, d));
}

/* E (1 - exp(-sigma d)) / sigma, E d without extinction; an endless
 * segment without extinction gathers nothing (Cycles' world emission
 * needs an extinction to be bounded). */
static inline float em1(float e, float sigma, float d) {
    if (!(e > 0.0f)) return 0.0f;
    if (sigma > 0.0f) return isfinite(d) ? -e * expm1f(-sigma * d) / sigma : e / sigma;
    return isfinite(d) ? e * d : 0.0f;
}

vec3 medium_emission(const medium_t *m, float d) {
    return v3(em1(m->emission.x, m->sigma_t.x, d), em1(m->emission.y, m->sigma_t.y, d),
              em1(m->emission.z, m->sigma_t.z, d));
}

void medium_channel_weights(const medium_t *m, vec3 beta, float w[3]) {
    float a[3] = {m->sigma_s.x, m->sigma_s.y, m->sigma_s.z}, t[3] = {m->sigma_t.x, m->sigma_t.y, m->sigma_t.z};
    float b[3] = {fabsf(beta.x), fabsf(beta.y), fabsf(beta.z)}, sum = 0.0f;
    for (int c = 0; c < 3; c++) {
        w[c] = t[c] > 0.0f ? b[c] * a[c] / t[c] : 0.0f;
        if (!isfinite(w[c])) w[c] = 0.0f;
        sum += w[c];
    }
    if (!(sum > 0.0f)) {  /* no channel's throughput scatters: by the scattering channels alone */
        sum = 0.0f;
        for (int c = 0; c < 3; c++) sum += (w[c] = a[c] > 0.0f ? 1.0f : 0.0f);
    }
    for (int c = 0; c < 3; c++) w[c] = sum > 0.0f ? w[c] / sum : 0.0f;
}

int medium_sample_distance(const medium_t *m, const float w[3], float u_channel, float u_dist, float tmax, float *t,
                           vec3 *weight) {
    float s[3] = {m->sigma_t.x, m->sigma_t.y, m->sigma_t.z};
    int c = u_channel < w[0] ? 0 : u_channel < w[0] + w[1] ? 1 : 2;
    for (int k = 0; k < 3 && !(w[c] > 0.0f); k++) c = (c + 2) % 3;  /* rounding past the last share */
    float ts = s[c] > 0.0f && w[c] > 0.0f ? -log1pf(-u_dist) / s[c] : INFINITY;
    if (ts < tmax) {
        float pdf = 0.0f;
        for (int k = 0; k < 3; k++) pdf += w[k] * s[k] * tr1(s[k], ts);
        *t = ts;
        vec3 tr = medium_transmittance(m, ts);
        *weight = pdf > 0.0f ? vscale(tr, 1.0f / pdf) : v3(0, 0, 0);
        if (!visfinite(*weight)) *weight = v3(0, 0, 0);
        return 1;
    }
    float pass = 0.0f;
    for (int k = 0; k < 3; k++) pass += w[k] * tr1(s[k], tmax);
    vec3 tr = medium_transmittance(m, tmax);
    *weight = pass > 0.0f ? vscale(tr, 1.0f / pass) : v3(0, 0, 0);
    if (!visfinite(*weight)) *weight = v3(0, 0, 0);
    return 0;
}

float hg_phase(float cos_theta, float g) {
    float d = 1.0f + g * g - 2.0f * g * cos_theta;
    return (1.0f - g * g) / (4.0f * K_PI * d * sqrtf(d));
}

/* Each lobe's share of the medium's scattering, by the channels' mean. */
static float lobe_share(const medium_t *m, int i, float total) {
    return total > 0.0f ? vavg(m->lobe_sigma_s[i]) / total : 0.0f;
}

vec3 medium_phase_eval(const medium_t *m, vec3 d, vec3 wi, float *pdf) {
    float total = 0.0f, cos_theta = vdot(d, wi);
    for (int i = 0; i < m->lobe_count; i++) total += vavg(m->lobe_sigma_s[i]);
    vec3 f = v3(0, 0, 0);
    *pdf = 0.0f;
    for (int i = 0; i < m->lobe_count; i++) {
        float p = hg_phase(cos_theta, m->lobe_g[i]);
        f = vadd(f, vscale(m->lobe_sigma_s[i], p));
        *pdf += lobe_share(m, i, total) * p;
    }
    return f;
}

int medium_phase_sample(const medium_t *m, vec3 d, float u1, float u2, vec3 *wi, float *pdf, vec3 *weight) {
    float total = 0.0f;
    for (int i = 0; i < m->lobe_count; i++) total += vavg(m->lobe_sigma_s[i]);
    if (!(total > 0.0f)) return 0;
    int k = m->lobe_count - 1;
    float acc = 0.0f;
    for (int i = 0; i < m->lobe_count; i++) {
        float p = lobe_share(m, i, total);
        if (u1 < acc + p || i == m->lobe_count - 1) {
            k = i;
            u1 = p > 0.0f ? fminf((u1 - acc) / p, 0x1.fffffep-1f) : 0.5f;
            break;
        }
        acc += p;
    }
    /* Inverting HG's cdf in cos_theta (pbrt-v4, 11.3.1, with d the travel direction). */
    float g = m->lobe_g[k], cos_theta;
    if (fabsf(g) < 1e-3f) {
        cos_theta = 1.0f - 2.0f * u1;
    } else {
        float q = (1.0f - g * g) / (1.0f - g + 2.0f * g * u1);
        cos_theta = (1.0f + g * g - q * q) / (2.0f * g);
    }
    cos_theta = fmaxf(-1.0f, fminf(1.0f, cos_theta));
    float sin_theta = sqrtf(fmaxf(0.0f, 1.0f - cos_theta * cos_theta)), phi = 2.0f * K_PI * u2;
    frame f = frame_from_normal(d);
    *wi = frame_to_world(&f, v3(sin_theta * cosf(phi), sin_theta * sinf(phi), cos_theta));
    vec3 val = medium_phase_eval(m, d, *wi, pdf);
    if (!(*pdf > 0.0f) || !isfinite(*pdf)) return 0;
    *weight = vscale(val, 1.0f / *pdf);
    return visfinite(*weight);
}

float medium_distance_pdf(const medium_t *m, const float w[3], float t) {
    float s[3] = {m->sigma_t.x, m->sigma_t.y, m->sigma_t.z}, pdf = 0.0f;
    for (int k = 0; k < 3; k++) pdf += w[k] * s[k] * tr1(s[k], t);
    return pdf;
}

int equiangular_setup(vec3 o, vec3 d, float tmax, vec3 c, equiangular_t *e) {
    vec3 oc = vsub(c, o);
    e->delta = vdot(oc, d);
    e->dist = vlen(vsub(oc, vscale(d, e->delta)));
    if (!(e->dist > 1e-6f * fmaxf(1.0f, vlen(oc))) || !isfinite(e->dist)) return 0;
    e->theta_a = atan2f(-e->delta, e->dist);
    e->theta_b = isfinite(tmax) ? atan2f(tmax - e->delta, e->dist) : 0.5f * K_PI;
    return e->theta_b > e->theta_a;
}

float equiangular_pdf(const equiangular_t *e, float t) {
    float x = t - e->delta;
    return e->dist / ((e->theta_b - e->theta_a) * (e->dist * e->dist + x * x));
}

float equiangular_sample(const equiangular_t *e, float u, float *pdf) {
    float theta = e->theta_a + u * (e->theta_b - e->theta_a);
    float t = e->delta + e->dist * tanf(theta);
    if (!(t >= 0.0f)) t = 0.0f;
    *pdf = equiangular_pdf(e, t);
    return t;
}
