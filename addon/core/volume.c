#include "volume.h"

#include <math.h>
#include <stdlib.h>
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
    v->grid = NULL;
    v->box_only = 0;
    for (int i = 0; i < n; i++) {
        const float *l = row + VOLUME_LOBE0 + VOLUME_LOBE_FLOATS * i;
        const float *ph = row + VOLUME_PHASE0 + VOLUME_PHASE_FLOATS * i;
        vec3 s = nonneg(l);
        if (visblack(s)) continue;
        if (ph[0] != floorf(ph[0]) || phase_setup(&v->lobe_phase[v->lobe_count], (int)ph[0], l[3], ph[1], ph[2]))
            return -1;
        v->lobe_sigma_s[v->lobe_count++] = s;
    }
    return 0;
}

/* ---- phase functions (Cycles' kernel/closure/volume_util.h) ---- */

/* Below this |g| Henyey-Greenstein and Draine are taken as g = 0, below
 * this alpha Draine as Henyey-Greenstein, as Cycles' special cases. */
#define PHASE_G_SMALL 1e-3f
#define PHASE_ALPHA_SMALL 1e-3f

/* Fournier-Forand's delta at sin^2(theta / 2) = t for particles of index n. */
static double ff_delta(double n, double t) { return 4.0 * t / (3.0 * (n - 1.0) * (n - 1.0)); }

int phase_setup(phase_t *ph, int kind, float g, float p1, float p2) {
    ph->kind = kind;
    ph->g = clampg(g);
    ph->a = ph->b = ph->c = 0.0f;
    switch (kind) {
    case PHASE_HENYEY_GREENSTEIN:
    case PHASE_RAYLEIGH:
        return 0;
    case PHASE_DRAINE:
        ph->a = isfinite(p1) ? fmaxf(p1, 0.0f) : 0.0f;
        return 0;
    case PHASE_FOURNIER_FORAND: {
        /* Backscatter B below 1/2 and n above 1 (Cycles' volume_fournier_forand_setup);
         * the slope v from B (Fournier and Jonasz 1999: B as a function of delta_90). */
        double B = isfinite(p1) ? fmin(fabs((double)p1), 0.5 - 1e-3) : 0.0;
        double n = isfinite(p2) ? fmax((double)p2, 1.0 + 1e-3) : 1.0 + 1e-3;
        double d90 = ff_delta(n, 0.5), d180 = ff_delta(n, 1.0);
        double v = -log(2.0 * B * (d90 - 1.0) + 1.0) / log(d90);
        ph->a = (float)n, ph->b = (float)v, ph->c = (float)((pow(d180, -v) - 1.0) / (d180 - 1.0));
        return 0;
    }
    default:
        return -1;
    }
}

float hg_phase(float cos_theta, float g) {
    float d = 1.0f + g * g - 2.0f * g * cos_theta;
    return (1.0f - g * g) / (4.0f * K_PI * d * sqrtf(d));
}

static float draine_norm(float g, float alpha) { return 1.0f + alpha * (1.0f + 2.0f * g * g) / 3.0f; }

/* Fournier-Forand's density at mu = cos_theta (t = sin^2(theta / 2)), and
 * its cdf over the cone within theta of the forward direction. Near
 * delta = 1 both are 0/0: their first-order expansions in 1 - delta there. */
static double ff_pdf(const phase_t *ph, double mu) {
    double n = ph->a, v = ph->b, t = 0.5 * (1.0 - mu);
    if (!(t > 0.0) || !(t < 1.0)) t = fmin(fmax(t, 1e-12), 1.0);
    double d = ff_delta(n, t), e = 1.0 - d, p;
    if (fabs(e) < 1e-4) {
        p = v * ((v - 1.0) - (v + 1.0) / t) / (8.0 * K_PI) +
            v * (v + 1.0) * e * (2.0 * (v - 1.0) - (2.0 * v + 1.0) / t) / (24.0 * K_PI);
    } else {
        double dv = pow(d, v);
        p = (v * e - (1.0 - dv) + (d * (1.0 - dv) - v * e) / t) / (4.0 * K_PI * e * e * dv);
    }
    return p + ph->c * (3.0 * mu * mu - 1.0) / (16.0 * K_PI);
}

static double ff_cdf(const phase_t *ph, double t) {
    double n = ph->a, v = ph->b, mu = 1.0 - 2.0 * t;
    double d = ff_delta(n, t), e = 1.0 - d, f;
    if (!(t > 0.0)) return 0.0;
    if (fabs(e) < 1e-4) {
        f = 1.0 + v * (1.0 - t) + 0.5 * e * v * (v + 1.0) * (1.0 - t);
    } else {
        double dv = pow(d, v);
        f = (1.0 - dv * d - (1.0 - dv) * t) / (e * dv);
    }
    return f + ph->c * mu * (1.0 - mu * mu) / 8.0;
}

/* Draine's cdf in mu over [-1, mu] (its integral in closed form, s = 1 + g^2 - 2 g mu). */
static double draine_prim(double g, double alpha, double mu) {
    double a = 1.0 + g * g, s = a - 2.0 * g * mu, rs = sqrt(s);
    return 1.0 / (g * rs) - alpha / (8.0 * g * g * g) * (-2.0 * a * a / rs - 4.0 * a * rs + (2.0 / 3.0) * s * rs);
}

static double draine_cdf(const phase_t *ph, double mu) {
    double g = ph->g, alpha = ph->a, norm = draine_norm(ph->g, ph->a);
    if (fabs(g) < PHASE_G_SMALL)
        return ((mu + 1.0) + alpha * (mu * mu * mu + 1.0) / 3.0) / (2.0 * norm);
    return (1.0 - g * g) / (2.0 * norm) * (draine_prim(g, alpha, mu) - draine_prim(g, alpha, -1.0));
}

float phase_eval(const phase_t *ph, float cos_theta) {
    float mu = fmaxf(-1.0f, fminf(1.0f, cos_theta)), g = ph->g;
    switch (ph->kind) {
    case PHASE_RAYLEIGH:
        return 3.0f / (16.0f * K_PI) * (1.0f + mu * mu);
    case PHASE_DRAINE:
        if (ph->a >= PHASE_ALPHA_SMALL) {
            float num = 1.0f + ph->a * mu * mu, norm = draine_norm(fabsf(g) < PHASE_G_SMALL ? 0.0f : g, ph->a);
            if (fabsf(g) < PHASE_G_SMALL) return num / (4.0f * K_PI * norm);
            return hg_phase(mu, g) * num / norm;
        }
        return fabsf(g) < PHASE_G_SMALL ? 1.0f / (4.0f * K_PI) : hg_phase(mu, g);
    case PHASE_FOURNIER_FORAND: {
        if (fabsf(mu) >= 1.0f) return 0.0f;
        float p = (float)ff_pdf(ph, mu);
        return isfinite(p) && p > 0.0f ? p : 0.0f;
    }
    default:
        return hg_phase(mu, g);
    }
}

/* Solves cdf(x) = u for x in [lo, hi] (cdf increasing, its derivative
 * dens): Newton steps kept inside a shrinking bracket. */
static double invert_cdf(const phase_t *ph, double (*cdf)(const phase_t *, double),
                         double (*dens)(const phase_t *, double), double u, double lo, double hi, double x) {
    for (int it = 0; it < 64; it++) {
        double f = cdf(ph, x) - u;
        if (f > 0.0) hi = x;
        else lo = x;
        double df = dens(ph, x), nx = df > 0.0 ? x - f / df : 0.5 * (lo + hi);
        if (!(nx > lo && nx < hi)) nx = 0.5 * (lo + hi);
        if (fabs(nx - x) < 1e-9 || hi - lo < 1e-12) return nx;
        x = nx;
    }
    return x;
}

static double draine_dens(const phase_t *ph, double mu) { return 2.0 * K_PI * phase_eval(ph, (float)mu); }
static double ff_dens_t(const phase_t *ph, double t) { return 4.0 * K_PI * ff_pdf(ph, 1.0 - 2.0 * t); }

/* Inverting HG's cdf in cos_theta (pbrt-v4, 11.3.1, with d the travel direction). */
static float hg_sample_cos(float g, float u) {
    if (fabsf(g) < PHASE_G_SMALL) return 1.0f - 2.0f * u;
    float q = (1.0f - g * g) / (1.0f - g + 2.0f * g * u);
    return (1.0f + g * g - q * q) / (2.0f * g);
}

float phase_sample_cos(const phase_t *ph, float u) {
    float g = ph->g, cos_theta;
    switch (ph->kind) {
    case PHASE_RAYLEIGH: {
        /* cdf (mu^3 + 3 mu + 4) / 8: Cardano's root of mu^3 + 3 mu - q, q = 8 u - 4. */
        float h = 4.0f * u - 2.0f, w = cbrtf(h + sqrtf(h * h + 1.0f));
        cos_theta = w - 1.0f / w;
        break;
    }
    case PHASE_DRAINE:
        cos_theta = ph->a >= PHASE_ALPHA_SMALL
                        ? (float)invert_cdf(ph, draine_cdf, draine_dens, u, -1.0, 1.0, 2.0 * u - 1.0)
                        : hg_sample_cos(g, u);
        break;
    case PHASE_HENYEY_GREENSTEIN:
        cos_theta = hg_sample_cos(g, u);
        break;
    case PHASE_FOURNIER_FORAND: {
        /* In t = sin^2(theta / 2), which resolves the forward peak. */
        double t = invert_cdf(ph, ff_cdf, ff_dens_t, u, 0.0, 1.0, 0.5 * u * u);
        /* The peak's mass closer to forward than a float resolves stays just off it,
         * where the density is finite (at cos_theta = 1 it is not). */
        cos_theta = fminf((float)(1.0 - 2.0 * t), 0x1.fffffep-1f);
        break;
    }
    default:
        cos_theta = 1.0f - 2.0f * u;
    }
    return fmaxf(-1.0f, fminf(1.0f, cos_theta));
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

static int in_grid_box(const float *grid, vec3 p) {
    const int n = VOLUME_MAJORANT_CELLS;
    return p.x >= grid[0] && p.x <= grid[n] && p.y >= grid[n + 1] && p.y <= grid[2 * n + 1] &&
           p.z >= grid[2 * n + 2] && p.z <= grid[3 * n + 2];
}

void volume_eval(const volume_set_t *vs, const volume_t *v, vec3 p, volume_t *u) {
    *u = *v;
    if (v->program < 0) return;
    if (v->box_only && v->grid && !in_grid_box(v->grid, p)) {  /* past the World volume's bound: a vacuum */
        u->sigma_a = u->emission = v3(0, 0, 0);
        for (int k = 0; k < u->lobe_count; k++) u->lobe_sigma_s[k] = v3(0, 0, 0);
        return;
    }
    svm_hit_t hit;
    memset(&hit, 0, sizeof hit);
    /* As Cycles shades a volume point: P the point, the coordinates its object's. */
    hit.in[SVM_IN_POSITION] = p;
    hit.in[SVM_IN_ORIGIN] = vs->origin;
    memcpy(hit.coords, v->coords, sizeof hit.coords);
    for (int k = 0; k < 9; k++) hit.object[k] = k % 4 == 0 ? 1.0f : 0.0f;
    svm_result_t res;
    svm_run(vs->code + v->program, &hit, vs->textures, vs->texture_count, &res);
    float c[3];
    for (int slot = 0; slot < VOLUME_SLOT_LOBE0 + v->lobe_count; slot++) {
        if (slot >= VOLUME_SLOT_LOBE0 && res.has_roughness[slot])  /* the anisotropy, (g + 1) / 2 in [0, 1] */
            u->lobe_phase[slot - VOLUME_SLOT_LOBE0].g = clampg(2.0f * res.roughness[slot] - 1.0f);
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

static float sigma_t_max(const volume_set_t *vs, const volume_t *v, vec3 p) {
    volume_t u;
    volume_eval(vs, v, p, &u);
    vec3 t = volume_sigma_t(&u);
    return fmaxf(t.x, fmaxf(t.y, t.z));
}

static float axis(vec3 v, int k) { return k == 0 ? v.x : k == 1 ? v.y : v.z; }

/* Axis k's cell edges over [lo, hi] (uniform) or, for the World's volume,
 * VOLUME_WORLD_INNER uniform cells over [lo, hi] and the rest growing
 * geometrically out to [-VOLUME_WORLD_EXTENT, VOLUME_WORLD_EXTENT] (world
 * units, `origin` the scene's), its edge cells' width first. */
static void grid_axis_edges(float *e, float lo, float hi, int world, float origin) {
    const int n = VOLUME_MAJORANT_CELLS;
    if (!world) {
        for (int i = 0; i <= n; i++) e[i] = lo + (hi - lo) * (float)i / n;
        e[n] = hi;
        return;
    }
    const int in = VOLUME_WORLD_INNER, out = (n - in) / 2;
    float cell = (hi - lo) / in;
    float far_hi = fmaxf(VOLUME_WORLD_EXTENT - origin, hi + cell * out), far_lo = fminf(-VOLUME_WORLD_EXTENT - origin, lo - cell * out);
    for (int i = 0; i <= in; i++) e[out + i] = lo + cell * (float)i;
    e[out + in] = hi;
    for (int i = 1; i <= out; i++) {
        float f = (float)i / out;
        e[out + in + i] = hi + cell * powf((far_hi - hi) / cell, f);
        e[out - i] = lo - cell * powf((lo - far_lo) / cell, f);
    }
    e[0] = far_lo, e[n] = far_hi;
}

int volume_majorant_grid(const volume_set_t *vs, volume_t *v, vec3 lo, vec3 hi) {
    const int n = VOLUME_MAJORANT_CELLS, s = VOLUME_MAJORANT_SUB, m = n * s + 1;
    const int world = vs->world >= 0 && v == vs->volumes + vs->world;
    /* A box flat on an axis (a plane's bounds) still gets cells of some size. */
    float pad = 1e-4f * fmaxf(hi.x - lo.x, fmaxf(hi.y - lo.y, hi.z - lo.z)) + 1e-6f;
    lo = vsub(lo, v3(pad, pad, pad)), hi = vadd(hi, v3(pad, pad, pad));
    float *pts = malloc(sizeof(float) * (size_t)m * m * m);
    float *grid = malloc(sizeof(float) * (VOLUME_GRID_EDGES + (size_t)n * n * n));
    float *g = grid ? grid + VOLUME_GRID_EDGES : NULL;
    if (!pts || !grid) {
        free(pts), free(grid);
        return -1;
    }
    for (int k = 0; k < 3; k++)
        grid_axis_edges(grid + k * (n + 1), axis(lo, k), axis(hi, k), world, axis(vs->origin, k));
    /* Lattice point j of axis k: s + 1 points a cell, its edges shared. */
    float lat[3][VOLUME_MAJORANT_CELLS * VOLUME_MAJORANT_SUB + 1];
    for (int k = 0; k < 3; k++)
        for (int j = 0; j < m; j++) {
            const float *e = grid + k * (n + 1);
            int c = j / s < n ? j / s : n - 1;
            lat[k][j] = e[c] + (e[c + 1] - e[c]) * (float)(j - c * s) / s;
        }
    for (int k = 0; k < m; k++)
        for (int j = 0; j < m; j++)
            for (int i = 0; i < m; i++)
                pts[((size_t)k * m + j) * m + i] = sigma_t_max(vs, v, v3(lat[0][i], lat[1][j], lat[2][k]));
    float top = 0.0f;
    for (int z = 0; z < n; z++)
        for (int y = 0; y < n; y++)
            for (int x = 0; x < n; x++) {
                float c = 0.0f;
                for (int k = z * s; k <= z * s + s; k++)
                    for (int j = y * s; j <= y * s + s; j++)
                        for (int i = x * s; i <= x * s + s; i++) c = fmaxf(c, pts[((size_t)k * m + j) * m + i]);
                g[((size_t)z * n + y) * n + x] = c * VOLUME_MAJORANT_MARGIN;
                top = fmaxf(top, c * VOLUME_MAJORANT_MARGIN);
            }
    free(pts);
    /* A density nowhere sampled above 0 is still tracked, at a bound of 1.
     * The World's cells past the scene's box get no floor: there it would
     * cost a null collision every few units out to its bound. */
    float floor_mu = top > 0.0f ? top * VOLUME_MAJORANT_FLOOR : 1.0f;
    const int o = (n - VOLUME_WORLD_INNER) / 2;
    for (int z = 0; z < n; z++)
        for (int y = 0; y < n; y++)
            for (int x = 0; x < n; x++) {
                int outer = world && (x < o || y < o || z < o || x >= o + VOLUME_WORLD_INNER ||
                                      y >= o + VOLUME_WORLD_INNER || z >= o + VOLUME_WORLD_INNER);
                float *c = &g[((size_t)z * n + y) * n + x];
                if (!outer) *c = fmaxf(*c, floor_mu);
            }
    free(v->grid);
    v->grid = grid;
    v->box_only = world;
    v->majorant = fmaxf(top, floor_mu);
    return 0;
}

void volume_set_free_grids(volume_set_t *vs) {
    for (int32_t i = 0; vs->volumes && i < vs->count; i++) {
        free(vs->volumes[i].grid);
        vs->volumes[i].grid = NULL;
    }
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
            m->lobe_phase[m->lobe_count++] = v->lobe_phase[k];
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

void majorant_walk_init(const volume_set_t *vs, const vstack_t *st, vec3 o, vec3 d, float t0, float t1,
                        majorant_walk_t *w) {
    w->t = t0, w->t1 = t1, w->grid = NULL, w->base = 0.0f, w->ta = w->tb = t1, w->box_only = 0;
    const volume_t *h = NULL, *bounded = NULL;
    int hetero = 0;
    for (int i = 0; i < st->n; i++) {
        const volume_t *v = &vs->volumes[st->v[i]];
        if (v->program >= 0) {
            hetero++, h = v;
            if (v->box_only && v->grid) bounded = v;
        } else {
            vec3 t = volume_sigma_t(v);
            w->base += fmaxf(t.x, fmaxf(t.y, t.z));
        }
    }
    w->mu_out = medium_majorant(vs, st);
    if (!(w->mu_out > 0.0f)) w->mu_out = 1.0f;  /* a density bound of 0: still tracked, the bound only sets the step */
    const int n = VOLUME_MAJORANT_CELLS;
    if (bounded && !isfinite(t1)) {
        /* An endless ray in the World's heterogeneous volume: tracked to its bound's box. */
        float tb = t1;
        for (int k = 0; k < 3; k++) {
            float dk = axis(d, k), lo = bounded->grid[k * (n + 1)], hi = bounded->grid[k * (n + 1) + n];
            if (dk != 0.0f) tb = fminf(tb, fmaxf((lo - axis(o, k)) / dk, (hi - axis(o, k)) / dk));
        }
        if (hetero != 1 || w->base <= 0.0f) w->t1 = fmaxf(t0, tb);
    }
    /* Several heterogeneous volumes: the sum of their grids is not walked; their global bounds. */
    if (hetero != 1 || !h->grid) return;
    w->box_only = h->box_only;
    float ta = t0, tb = w->t1;
    for (int k = 0; k < 3; k++) {
        const float *e = h->grid + k * (n + 1);
        float ok = axis(o, k), dk = axis(d, k), lo = e[0], hi = e[n];
        if (dk != 0.0f) {
            float a = (lo - ok) / dk, b = (hi - ok) / dk;
            ta = fmaxf(ta, fminf(a, b)), tb = fminf(tb, fmaxf(a, b));
        } else if (!(ok >= lo && ok <= hi)) {
            return;
        }
    }
    if (!(ta < tb)) return;
    w->grid = h->grid, w->ta = ta, w->tb = tb;
    vec3 p = vadd(o, vscale(d, ta));
    for (int k = 0; k < 3; k++) {
        const float *e = h->grid + k * (n + 1);
        float dk = axis(d, k), pk = axis(p, k);
        int lo = 0, hi = n;  /* the cell whose edges hold pk: e[c] <= pk < e[c + 1] */
        while (hi - lo > 1) {
            int mid = (lo + hi) / 2;
            if (e[mid] <= pk) lo = mid;
            else hi = mid;
        }
        w->c[k] = lo;
        w->step[k] = dk > 0.0f ? 1 : -1;
        w->inv_d[k] = dk != 0.0f ? 1.0f / dk : 0.0f;
        w->o[k] = axis(o, k);
        w->tnext[k] = dk != 0.0f ? (e[lo + (dk > 0.0f)] - w->o[k]) / dk : INFINITY;
    }
}

int majorant_walk_next(majorant_walk_t *w, float *a, float *b, float *mu) {
    if (!(w->t < w->t1)) return 0;
    *a = w->t;
    if (!w->grid || w->t >= w->tb) {  /* past the grid, or without one */
        /* Past the World's bound only the other volumes are left; with none, the segment ends. */
        if (w->grid && w->box_only && !(w->base > 0.0f)) return 0;
        *b = w->t1, *mu = w->grid && w->box_only ? w->base : w->mu_out, w->t = w->t1;
        return 1;
    }
    if (w->t < w->ta) {  /* before the grid */
        *b = w->ta, *mu = w->box_only ? w->base : w->mu_out, w->t = w->ta;
        return 1;
    }
    const int n = VOLUME_MAJORANT_CELLS;
    int k = w->tnext[0] < w->tnext[1] ? (w->tnext[0] < w->tnext[2] ? 0 : 2) : (w->tnext[1] < w->tnext[2] ? 1 : 2);
    float end = fminf(w->tnext[k], w->tb);
    *mu = w->base + w->grid[VOLUME_GRID_EDGES + ((size_t)w->c[2] * n + w->c[1]) * n + w->c[0]];
    *b = fmaxf(end, w->t);
    w->t = *b;
    w->c[k] += w->step[k];
    if (w->c[k] < 0 || w->c[k] >= n) {
        w->t = fmaxf(w->t, w->tb);  /* left the grid */
    } else {
        const float *e = w->grid + k * (n + 1);
        w->tnext[k] = (e[w->c[k] + (w->step[k] > 0)] - w->o[k]) * w->inv_d[k];
    }
    return 1;
}

vec3 medium_ratio_tracking(const volume_set_t *vs, const vstack_t *st, vec3 o, vec3 d, float t0, float t1,
                           rng_t *rng) {
    majorant_walk_t w;
    majorant_walk_init(vs, st, o, d, t0, t1, &w);
    vec3 tr = v3(1, 1, 1);
    float a, b, mu, tau = -log1pf(-rng_next(rng));
    int n = 0;
    while (majorant_walk_next(&w, &a, &b, &mu)) {
        float t = a;
        while (tau < mu * (b - t)) {  /* a tentative collision in this interval */
            t += tau / mu;
            if (++n > VOLUME_TRACKING_MAX) return v3(0, 0, 0);
            medium_t m;
            medium_at(vs, st, vadd(o, vscale(d, t)), &m);
            /* E[prod (1 - sigma_t / mu)] = exp(-int sigma_t) for any mu > 0. */
            tr = vmul(tr, v3(1.0f - m.sigma_t.x / mu, 1.0f - m.sigma_t.y / mu, 1.0f - m.sigma_t.z / mu));
            if (visblack(tr) || !visfinite(tr)) return v3(0, 0, 0);
            /* Russian roulette of a small transmittance (an endless World volume's segment ends so). */
            float q = fmaxf(fabsf(tr.x), fmaxf(fabsf(tr.y), fabsf(tr.z))) / VOLUME_RR_BELOW;
            if (q < 1.0f) {
                if (rng_next(rng) >= q) return v3(0, 0, 0);
                tr = vscale(tr, 1.0f / q);
            }
            tau = -log1pf(-rng_next(rng));
        }
        tau -= mu * (b - t);
    }
    return tr;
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
                m->lobe_phase[m->lobe_count++] = v->lobe_phase[k];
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
        float p = phase_eval(&m->lobe_phase[i], cos_theta);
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
    float cos_theta = phase_sample_cos(&m->lobe_phase[k], u1);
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
