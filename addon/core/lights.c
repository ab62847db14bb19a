#include "lights.h"

#include <stdlib.h>
#include "sampling.h"

/* Power for light selection. A sun's is its irradiance over the scene's
 * cross-section, as if it lit a disk of the scene's bounding radius. */
static float light_power(const light_t *l, float scene_radius) {
    float lum = vluminance(l->color);
    switch (l->type) {
    case LIGHT_SUN: {
        float e = l->sun_cos < 1.0f ? lum * 2.0f * K_PI * (1.0f - l->sun_cos) : lum;
        return e * K_PI * scene_radius * scene_radius;
    }
    case LIGHT_POINT: return 4.0f * K_PI * lum;
    case LIGHT_SPHERE:
    case LIGHT_POINT_SOFT: return lum * K_PI * 4.0f * K_PI * l->radius * l->radius;
    case LIGHT_TRIANGLE: return 2.0f * lum * K_PI * l->area;
    default: return lum * K_PI * l->area;
    }
}

int light_from_row(light_t *l, const float *r) {
    for (int i = 0; i < LIGHT_FLOATS; i++)
        if (!isfinite(r[i])) return -1;
    memset(l, 0, sizeof(*l));
    if (!(r[0] >= 0.0f && r[0] <= (float)LIGHT_SUN)) return -1;  /* before the int cast (UB) */
    l->type = (int32_t)r[0];
    l->prim = -1;
    l->color = v3(fmaxf(r[1], 0.0f), fmaxf(r[2], 0.0f), fmaxf(r[3], 0.0f));
    l->p = v3(r[4], r[5], r[6]);
    l->u = v3(r[7], r[8], r[9]);
    l->v = v3(r[10], r[11], r[12]);
    l->radius = r[13];
    vec3 u = l->u;
    if ((l->type == LIGHT_POINT || l->type == LIGHT_SPHERE || l->type == LIGHT_POINT_SOFT) && !visblack(u)) {
        l->spot = 1;
        l->u = vnorm(u);
        l->spot_cos = fminf(fmaxf(r[14], -1.0f), 1.0f);
        l->spot_blend = fmaxf(r[15], 0.0f);
    }
    switch (l->type) {
    case LIGHT_POINT:
        break;
    case LIGHT_SUN:
        if (visblack(u)) return -1;
        l->u = vnorm(u);
        l->sun_cos = fminf(fmaxf(r[14], -1.0f), 1.0f);
        break;
    case LIGHT_SPHERE:
        if (!(l->radius > 0.0f)) { l->type = LIGHT_POINT; break; }
        l->area = 4.0f * K_PI * l->radius * l->radius;
        break;
    case LIGHT_POINT_SOFT:
        if (!(l->radius > 0.0f)) { l->type = LIGHT_POINT; break; }
        l->area = K_PI * l->radius * l->radius;  /* of the facing disk */
        break;
    case LIGHT_RECT:
    case LIGHT_ELLIPSE: {
        vec3 c = vcross(l->u, l->v);
        float len = vlen(c);
        if (!(len > 0.0f) || !isfinite(len)) return -1;
        l->n = vscale(c, 1.0f / len);
        l->area = (l->type == LIGHT_RECT ? 4.0f : K_PI) * len;
        break;
    }
    default:
        return -1;
    }
    if (!(light_power(l, 1.0f) > 0.0f) || !isfinite(light_power(l, 1.0f))) return -1;
    return 0;
}

/* Cycles' spot mask (kernel/light/spot.h): smoothstep((cos - cos_half) /
 * ((1 - cos_half) blend)), a hard edge for blend 0. It does not concentrate
 * the light's power into the cone. */
static float spot_mask(const light_t *l, vec3 from_light) {
    float c = vdot(from_light, l->u);  /* from_light is a unit vector */
    if (c <= l->spot_cos) return 0.0f;
    float width = (1.0f - l->spot_cos) * l->spot_blend;
    if (!(width > 0.0f)) return 1.0f;
    float t = fminf((c - l->spot_cos) / width, 1.0f);
    return t * t * (3.0f - 2.0f * t);
}

int light_set_build(light_set_t *set, float scene_radius) {
    set->cdf = set->pmf = NULL;
    set->visible = NULL;
    set->visible_count = 0;
    if (set->count == 0) return 0;
    set->cdf = malloc(sizeof(float) * (size_t)set->count);
    set->pmf = malloc(sizeof(float) * (size_t)set->count);
    set->visible = malloc(sizeof(int32_t) * (size_t)set->count);
    if (!set->cdf || !set->pmf || !set->visible) return -1;
    for (int32_t i = 0; i < set->count; i++) {
        int type = set->lights[i].type;
        if (type == LIGHT_RECT || type == LIGHT_ELLIPSE || type == LIGHT_SPHERE || type == LIGHT_POINT_SOFT ||
            (type == LIGHT_SUN && set->lights[i].sun_cos < 1.0f))
            set->visible[set->visible_count++] = i;
    }
    double total = 0.0;
    for (int32_t i = 0; i < set->count; i++) total += light_power(&set->lights[i], scene_radius);
    double acc = 0.0;
    for (int32_t i = 0; i < set->count; i++) {
        double p = light_power(&set->lights[i], scene_radius) / total;
        set->pmf[i] = (float)p;
        acc += p;
        set->cdf[i] = (float)acc;
    }
    set->cdf[set->count - 1] = 1.0f;
    return 0;
}

void light_set_free(light_set_t *set) {
    free(set->lights);
    free(set->cdf);
    free(set->pmf);
    free(set->visible);
    set->lights = NULL; set->cdf = NULL; set->pmf = NULL; set->visible = NULL;
    set->count = set->visible_count = 0;
}

/* Area-measure sample turned into a solid-angle one: pdf_w = d^2 / (|cos_l| A). */
static int finish_area_sample(vec3 x, vec3 p, vec3 n, int two_sided, float area,
                              vec3 radiance, light_sample_t *s) {
    vec3 d = vsub(p, x);
    float d2 = vdot(d, d);
    if (!(d2 > 0.0f)) return 0;
    float dist = sqrtf(d2);
    vec3 wi = vscale(d, 1.0f / dist);
    float cos_l = -vdot(wi, n);
    if (two_sided) cos_l = fabsf(cos_l);
    if (!(cos_l > 0.0f)) return 0;
    s->wi = wi;
    s->dist = dist;
    s->p = p;
    s->n = n;
    s->li = radiance;
    s->pdf = d2 / (cos_l * area);
    s->delta = 0;
    return isfinite(s->pdf) && s->pdf > 0.0f;
}

static int sample_shape(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s);

int light_sample(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s) {
    if (!sample_shape(l, x, u1, u2, s)) return 0;
    if (l->spot) {
        /* Cycles masks by the direction from the sampled point, not the centre. */
        float mask = spot_mask(l, vneg(s->wi));
        if (!(mask > 0.0f)) return 0;
        s->li = vscale(s->li, mask);
    }
    return 1;
}

static int sample_shape(const light_t *l, vec3 x, float u1, float u2, light_sample_t *s) {
    switch (l->type) {
    case LIGHT_SUN: {
        s->delta = l->sun_cos >= 1.0f;
        if (s->delta) {
            s->wi = l->u;
            s->pdf = 1.0f;
        } else {
            frame f = frame_from_normal(l->u);
            s->wi = frame_to_world(&f, sample_uniform_cone(u1, u2, l->sun_cos));
            s->pdf = 1.0f / (2.0f * K_PI * (1.0f - l->sun_cos));
        }
        s->li = l->color;
        s->dist = INFINITY;
        s->p = vadd(x, s->wi);  /* a direction: callers test dist for infinity */
        s->n = vneg(s->wi);
        return 1;
    }
    case LIGHT_POINT: {
        vec3 d = vsub(l->p, x);
        float d2 = vdot(d, d);
        if (!(d2 > 0.0f)) return 0;
        s->dist = sqrtf(d2);
        s->wi = vscale(d, 1.0f / s->dist);
        s->p = l->p;
        s->n = vneg(s->wi);
        s->li = vscale(l->color, 1.0f / d2);
        s->pdf = 1.0f;
        s->delta = 1;
        return 1;
    }
    case LIGHT_SPHERE: {
        vec3 d = vsub(l->p, x);
        float d2 = vdot(d, d);
        float r2 = l->radius * l->radius;
        if (d2 <= r2) return 0;  /* inside the light: it lights nothing there */
        /* Uniform cone of directions subtending the sphere (pbrt-v4, Sphere::Sample). */
        float dc = sqrtf(d2);
        float sin2_max = r2 / d2;
        float cos_max = sqrtf(fmaxf(0.0f, 1.0f - sin2_max));
        frame f = frame_from_normal(vscale(d, 1.0f / dc));
        vec3 wl = sample_uniform_cone(u1, u2, cos_max);
        vec3 wi = frame_to_world(&f, wl);
        /* Distance to the first intersection with the sphere along wi. */
        float b = vdot(wi, d);
        float disc = b * b - (d2 - r2);
        float t = b - sqrtf(fmaxf(disc, 0.0f));
        s->wi = wi;
        s->dist = t;
        s->p = vmadd(x, wi, t);
        s->n = vnorm(vsub(s->p, l->p));
        s->li = l->color;
        s->pdf = 1.0f / (2.0f * K_PI * (1.0f - cos_max));
        s->delta = 0;
        /* For a sphere far away 1 - cos_max underflows: treat it as a point
         * of the same power (I = L pi r^2). */
        if (!(1.0f - cos_max > 1e-7f)) {
            s->dist = dc;
            s->wi = vscale(d, 1.0f / dc);
            s->li = vscale(l->color, K_PI * r2 / d2);
            s->pdf = 1.0f;
            s->delta = 1;
        }
        return 1;
    }
    case LIGHT_POINT_SOFT: {
        /* Cycles' point_light_sample without is_sphere: a uniform point on the
         * disk of radius r centred on the light and facing x (kernel/light/point.h). */
        vec3 d = vsub(x, l->p);
        float dl = vlen(d);
        if (!(dl > 0.0f)) return 0;
        vec3 n = vscale(d, 1.0f / dl);
        frame f = frame_from_normal(n);
        float dx, dy;
        sample_concentric_disk(u1, u2, &dx, &dy);
        vec3 p = vadd(l->p, vadd(vscale(f.t, dx * l->radius), vscale(f.b, dy * l->radius)));
        return finish_area_sample(x, p, n, 0, l->area, l->color, s);
    }
    case LIGHT_RECT: {
        vec3 p = vadd(l->p, vadd(vscale(l->u, 2.0f * u1 - 1.0f), vscale(l->v, 2.0f * u2 - 1.0f)));
        return finish_area_sample(x, p, l->n, 0, l->area, l->color, s);
    }
    case LIGHT_ELLIPSE: {
        float dx, dy;
        sample_concentric_disk(u1, u2, &dx, &dy);
        vec3 p = vadd(l->p, vadd(vscale(l->u, dx), vscale(l->v, dy)));
        return finish_area_sample(x, p, l->n, 0, l->area, l->color, s);
    }
    case LIGHT_TRIANGLE: {
        float b1, b2;
        sample_uniform_triangle(u1, u2, &b1, &b2);
        /* p = p0 + b1 e1 + b2 e2 with u, v the edges from p0. */
        vec3 p = vadd(l->p, vadd(vscale(l->u, b1), vscale(l->v, b2)));
        return finish_area_sample(x, p, l->n, 1, l->area, l->color, s);
    }
    default:
        return 0;
    }
}

/* Ray-plane hit at t in (0, tmax), or 0. */
static int plane_hit(vec3 o, vec3 d, vec3 p, vec3 n, float tmax, float *t) {
    float dn = vdot(d, n);
    if (dn == 0.0f) return 0;
    float th = vdot(vsub(p, o), n) / dn;
    if (!(th > 0.0f && th < tmax)) return 0;
    *t = th;
    return 1;
}

static int intersect_shape(const light_t *l, vec3 o, vec3 d, float tmax, float *t, float *pdf);

int light_intersect(const light_t *l, vec3 o, vec3 d, float tmax, float *t, vec3 *radiance, float *pdf) {
    if (!intersect_shape(l, o, d, tmax, t, pdf)) return 0;
    *radiance = l->color;
    if (l->spot) {
        float mask = spot_mask(l, vneg(d));
        if (!(mask > 0.0f)) return 0;
        *radiance = vscale(*radiance, mask);
    }
    return 1;
}

static int intersect_shape(const light_t *l, vec3 o, vec3 d, float tmax, float *t, float *pdf) {
    switch (l->type) {
    case LIGHT_SUN:
        /* Seen only by rays that escape, inside its cone. */
        if (isfinite(tmax) || l->sun_cos >= 1.0f || vdot(d, l->u) < l->sun_cos) return 0;
        *t = INFINITY;
        *pdf = 1.0f / (2.0f * K_PI * (1.0f - l->sun_cos));
        return 1;
    case LIGHT_RECT:
    case LIGHT_ELLIPSE: {
        if (vdot(d, l->n) >= 0.0f) return 0;  /* one-sided: seen from its front only */
        if (!plane_hit(o, d, l->p, l->n, tmax, t)) return 0;
        vec3 q = vsub(vmadd(o, d, *t), l->p);
        float a = vdot(q, l->u) / vdot(l->u, l->u), b = vdot(q, l->v) / vdot(l->v, l->v);
        int inside = l->type == LIGHT_RECT ? (fabsf(a) <= 1.0f && fabsf(b) <= 1.0f) : (a * a + b * b <= 1.0f);
        if (!inside) return 0;
        *pdf = (*t) * (*t) / (-vdot(d, l->n) * l->area);
        return 1;
    }
    case LIGHT_SPHERE: {
        vec3 oc = vsub(l->p, o);
        float r2 = l->radius * l->radius, d2 = vdot(oc, oc);
        float b = vdot(oc, d), disc = b * b - (d2 - r2);
        if (disc < 0.0f) return 0;
        float s = sqrtf(disc);
        float th = d2 > r2 ? b - s : b + s;
        if (!(th > 0.0f && th < tmax)) return 0;
        *t = th;
        /* From inside, light_sample gives nothing: BSDF rays carry it all. */
        *pdf = d2 > r2 ? 1.0f / (2.0f * K_PI * (r2 / d2 / (1.0f + sqrtf(fmaxf(0.0f, 1.0f - r2 / d2))))) : 0.0f;
        return 1;
    }
    case LIGHT_POINT_SOFT: {
        vec3 n = vsub(o, l->p);
        float dl = vlen(n);
        if (!(dl > 0.0f)) return 0;
        n = vscale(n, 1.0f / dl);  /* the disk faces the ray's origin */
        if (!plane_hit(o, d, l->p, n, tmax, t)) return 0;
        vec3 q = vsub(vmadd(o, d, *t), l->p);
        if (vdot(q, q) > l->radius * l->radius) return 0;
        float cos_l = -vdot(d, n);
        if (!(cos_l > 0.0f)) return 0;
        *pdf = (*t) * (*t) / (cos_l * l->area);
        return 1;
    }
    default:
        return 0;
    }
}
