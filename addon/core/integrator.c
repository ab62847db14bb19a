#include "integrator.h"

#include "rng.h"
#include "sampling.h"
#include "simd4.h"

#include <stdlib.h>

/* Russian roulette from this bounce on, never right after a delta bounce,
 * with survival probability min(RR_SCALE sqrt(max throughput), 1): Cycles'
 * square-root rule (path_state.h, path_state_continuation_probability)
 * scaled up, so a path is played only once its throughput has fallen below
 * 1 / RR_SCALE^2. Scale 2 from bounce 2: relMSE x instructions -15% on the
 * interior, -7% on the closed box, -5% on the Cornell box against scale 3,
 * the glossy scene within noise (+1%); 1.5: +15% on the glossy scene.
 * Never after a delta bounce: no shadow ray left that vertex, so its
 * continuation carries the vertex's direct light too, the light seen through
 * glass; a roulette there would multiply the rare paths that find it by 1/q
 * (fireflies behind glass) and undo caustic sampling's gain. */
#define RR_START_BOUNCE 2
#define RR_SCALE 2.0f

/* The dimensions of a path's sampler (rng.h): the film and lens pairs, then
 * the same five per bounce, so a dimension means the same decision in every
 * sample of a pixel and the Sobol' points stratify it. The n shadow rays of
 * a vertex draw points index * n + i of their dimensions, so they are
 * stratified within one camera sample too. From bounce SOBOL_BOUNCES on the
 * path's PCG stream takes over: those vertices carry little of the image
 * (paths reaching them are few after Russian roulette), and a Sobol' pair
 * costs a shuffle and two Owen scrambles, a PCG pair two steps. */
enum { DIM_FILM = 0, DIM_LENS = 1, DIM_BOUNCE0 = 2 };
enum {
    DIM_LIGHT = 0,          /* 2D: environment or which light, then the point on it */
    DIM_BSDF = 1,           /* 2D: the BSDF lobe, then the direction within it */
    DIM_CAUSTIC = 2,        /* 1D: BSDF or caustic cone */
    DIM_CAUSTIC_TARGET = 3, /* 1D: which glass object's cone */
    DIM_RR = 4,             /* 1D: Russian roulette */
    DIMS_PER_BOUNCE = 5
};
/* 2: -3.0% instructions on the interior, -1.3% on the closed box, -0.8% on
 * the Cornell box; relMSE x spp at 64 spp +0.4% (1 s.e.), +0.2%, +0.0%. */
#define SOBOL_BOUNCES 2
enum { SOBOL_DIMS = DIM_BOUNCE0 + SOBOL_BOUNCES * DIMS_PER_BOUNCE };
/* The padded dimensions (drawn uncached, each its own shuffle and scramble)
 * are numbered from PADDED_DIMS on, as if 16 bounces were Sobol', so they
 * do not move with SOBOL_BOUNCES. The shutter time of a path, for scenes
 * with motion only, is the first (PADDED_DIMS + 0: the padded light
 * dimensions, PADDED_DIMS + a bounce's dimension, start at + DIM_BOUNCE0). */
#define PADDED_BOUNCES 16
enum { PADDED_DIMS = DIM_BOUNCE0 + PADDED_BOUNCES * DIMS_PER_BOUNCE };
enum { DIM_TIME = PADDED_DIMS };


/* The shadow rays of a vertex of depth `depth` (0: a camera path's first hit). */
static inline int shadow_rays_at(const scene_t *sc, int depth) {
    return depth == 0 ? sc->settings.first_shadow_rays : sc->settings.shadow_rays;
}

static inline uint32_t bounce_dim(int depth, int which) {
    return (uint32_t)(DIM_BOUNCE0 + depth * DIMS_PER_BOUNCE + which);
}

typedef struct {
    vec3 p, p_error;       /* hit point and its rounding-error bound */
    vec3 ng, ns;           /* geometric and shading normals, facing wo */
    float u, v;            /* texture coordinates, if the scene has any */
    int entering;          /* the ray hit the front face */
    const material_t *mat;
    int32_t prim, inst;    /* the hit triangle (leaf order) and instance, and where on it */
    float b[3];
    int32_t bump;          /* BSDF_BUMP_*: ns is the program's, ns_mesh the mesh's own */
    vec3 ns_mesh;
    /* On a curve (curve.h), else is_curve 0 and the rest unset: the unit
     * tangent along it (world space, Cycles' normalised dPdu), Cycles' h of
     * the Principled Hair BSDF (bsdf->h: -1..1 across the width seen from wo)
     * and the strand's Hair Info > Random. */
    int32_t is_curve;
    float curve_h, curve_random;
    vec3 curve_tangent;
    /* Where rays toward the side ng faces leave (offset_ray_origin, which
     * depends on the direction only through that side): set by trace_from
     * for the vertex's shadow and scatter rays (leave_origin). */
    vec3 o_front;
} surface_t;

/* A curve hit's point, error bound and geometric normal in world space
 * (curve_hit_geometry's, carried by the instance's transform). */
static void curve_hit_point(const instance_t *in, const inst_mesh_t *g, const hit_t *hit, vec3 *p, vec3 *p_error,
                            vec3 *ng, vec3 *ns, vec3 *tangent) {
    vec3 po, eo, n, sn, t;
    curve_hit_geometry(g->curves, hit, &po, &eo, &n, &sn, &t);
    *p = instance_point_to_world(in, po, eo, p_error);
    *ng = vnorm(instance_normal_to_world(in, n));
    if (ns) *ns = vnorm(instance_normal_to_world(in, sn));
    if (tangent) *tangent = vnorm(instance_vector_to_world(in, t));
}

#ifdef BVH_SSE
/* The three corners of a triangle of 9 floats (t[0..8]) as x, y, z lanes,
 * lane 3 whatever: the third is loaded from t + 5 and shifted down, so
 * nothing past t[8] is read. */
static inline void corners_sse(const float *t, __m128 *c0, __m128 *c1, __m128 *c2) {
    *c0 = _mm_loadu_ps(t);
    *c1 = _mm_loadu_ps(t + 3);
    __m128 c = _mm_loadu_ps(t + 5);
    *c2 = _mm_shuffle_ps(c, c, _MM_SHUFFLE(3, 3, 2, 1));
}
/* b0 c0 + b1 c1 + b2 c2 per lane, in the scalar form's order. */
static inline __m128 corners_blend_sse(__m128 c0, __m128 c1, __m128 c2, float b0, float b1, float b2) {
    return _mm_add_ps(_mm_add_ps(_mm_mul_ps(c0, _mm_set1_ps(b0)), _mm_mul_ps(c1, _mm_set1_ps(b1))),
                      _mm_mul_ps(c2, _mm_set1_ps(b2)));
}
static inline vec3 lanes_vec3(__m128 a) {
    float f[4];
    _mm_storeu_ps(f, a);
    return v3(f[0], f[1], f[2]);
}
#endif

/* Triangle t's point at barycentrics b, its error bound and its
 * unnormalised normal e1 x e2, in object space. The SSE form computes each
 * lane as the scalar one computes that coordinate, in the same order, so
 * the two agree bit for bit. */
static inline void triangle_point(const float *t, const float b[3], vec3 *p, vec3 *p_error, vec3 *n) {
    float b0 = b[0], b1 = b[1], b2 = b[2];
    float ab0 = fabsf(b0), ab1 = fabsf(b1), ab2 = fabsf(b2), g = gamma_n(7);
#ifdef BVH_SSE
    __m128 c0, c1, c2;
    corners_sse(t, &c0, &c1, &c2);
    __m128 abs_mask = _mm_castsi128_ps(_mm_set1_epi32(0x7fffffff));
    *p = lanes_vec3(corners_blend_sse(c0, c1, c2, b0, b1, b2));
    *p_error = lanes_vec3(_mm_mul_ps(corners_blend_sse(_mm_and_ps(c0, abs_mask), _mm_and_ps(c1, abs_mask),
                                                       _mm_and_ps(c2, abs_mask), ab0, ab1, ab2), _mm_set1_ps(g)));
    __m128 e1 = _mm_sub_ps(c1, c0), e2 = _mm_sub_ps(c2, c0);
    __m128 e1_yzx = _mm_shuffle_ps(e1, e1, _MM_SHUFFLE(3, 0, 2, 1)), e1_zxy = _mm_shuffle_ps(e1, e1, _MM_SHUFFLE(3, 1, 0, 2));
    __m128 e2_yzx = _mm_shuffle_ps(e2, e2, _MM_SHUFFLE(3, 0, 2, 1)), e2_zxy = _mm_shuffle_ps(e2, e2, _MM_SHUFFLE(3, 1, 0, 2));
    *n = lanes_vec3(_mm_sub_ps(_mm_mul_ps(e1_yzx, e2_zxy), _mm_mul_ps(e1_zxy, e2_yzx)));
#else
    float pc[3], ec[3];
    for (int c = 0; c < 3; c++) {
        pc[c] = t[c] * b0 + t[3 + c] * b1 + t[6 + c] * b2;
        ec[c] = (fabsf(t[c]) * ab0 + fabsf(t[3 + c]) * ab1 + fabsf(t[6 + c]) * ab2) * g;
    }
    *p = v3(pc[0], pc[1], pc[2]);
    *p_error = v3(ec[0], ec[1], ec[2]);
    float e1x = t[3] - t[0], e1y = t[4] - t[1], e1z = t[5] - t[2];
    float e2x = t[6] - t[0], e2y = t[7] - t[1], e2z = t[8] - t[2];
    *n = v3(e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x);
#endif
}

/* A hit's world position, the bound on its rounding error (pbrt-v4, 6.8.5)
 * and unit geometric normal. An instance's triangle is read in object space
 * and carried to world space: points by the transform, normals by its
 * inverse transpose. Inline in surface_at, once per vertex. */
__attribute__((always_inline)) static inline void hit_point_inline(const scene_t *sc, const hit_t *hit, vec3 *p, vec3 *p_error, vec3 *ng) {
    const instance_t *in = hit->inst >= 0 ? &sc->instances.instances[hit->inst] : NULL;
    if (in && sc->instances.meshes[in->mesh].curves) {
        curve_hit_point(in, &sc->instances.meshes[in->mesh], hit, p, p_error, ng, NULL, NULL);
        return;
    }
    float at[9];  /* a deforming mesh's triangle at the path's time */
    const float *t = in ? bvh_triangle_at(&sc->instances.meshes[in->mesh].bvh, hit->prim, sc->instances.time, at)
                        : sc->bvh.tri_verts + 9 * (size_t)hit->prim;
    vec3 n;
    triangle_point(t, hit->b, p, p_error, &n);
    if (in) {
        *p = instance_point_to_world(in, *p, *p_error, p_error);
        n = instance_normal_to_world(in, n);
    }
    *ng = vnorm(n);
}
static void hit_point(const scene_t *sc, const hit_t *hit, vec3 *p, vec3 *p_error, vec3 *ng) {
    hit_point_inline(sc, hit, p, p_error, ng);
}

static void surface_at(const scene_t *sc, const ray_t *ray, const hit_t *hit, surface_t *s) {
    const instance_t *in = hit->inst >= 0 ? &sc->instances.instances[hit->inst] : NULL;
    const inst_mesh_t *g = in ? &sc->instances.meshes[in->mesh] : NULL;
    const float *normals = g ? g->normals : sc->normals, *uvs = g ? g->uvs : sc->uvs;
    float b0 = hit->b[0], b1 = hit->b[1], b2 = hit->b[2];
    vec3 ng;
    hit_point_inline(sc, hit, &s->p, &s->p_error, &ng);
    s->entering = vdot(ng, ray->d) < 0.0f;
    if (!s->entering) ng = vneg(ng);
    s->ng = ng;
    s->ns = ng;
    float nat[9];
    if (normals) {
        const float *n = g ? inst_mesh_normals_at(g, hit->prim, sc->instances.time, nat) : normals + 9 * (size_t)hit->prim;
#ifdef BVH_SSE
        __m128 c0, c1, c2;
        corners_sse(n, &c0, &c1, &c2);
        vec3 ns = lanes_vec3(corners_blend_sse(c0, c1, c2, b0, b1, b2));
#else
        vec3 ns = vadd(vadd(vscale(v3(n[0], n[1], n[2]), b0), vscale(v3(n[3], n[4], n[5]), b1)),
                       vscale(v3(n[6], n[7], n[8]), b2));
#endif
        if (in) ns = instance_normal_to_world(in, ns);
        float len = vlen(ns);
        if (len > 0.0f && isfinite(len)) {
            ns = vscale(ns, 1.0f / len);
            /* The shading normal lives on the geometric side the ray came from. */
            s->ns = vdot(ns, ng) < 0.0f ? vneg(ns) : ns;
        }
    }
    s->mat = &sc->materials[scene_hit_material(sc, hit)];
    s->prim = hit->prim;
    s->inst = hit->inst;
    memcpy(s->b, hit->b, sizeof(s->b));
    s->bump = BSDF_BUMP_NONE;
    s->ns_mesh = s->ns;
    s->u = s->v = 0.0f;
    if (uvs) {
        const float *uv = uvs + 6 * (size_t)hit->prim;
        s->u = b0 * uv[0] + b1 * uv[2] + b2 * uv[4];
        s->v = b0 * uv[1] + b1 * uv[3] + b2 * uv[5];
    }
    s->is_curve = 0;
    if (g && g->curves) {
        /* Cycles' curve_shader_setup: thick, N = Ng radial; ribbon, N bent across the width. */
        vec3 p, pe, n, ns, t;
        curve_hit_point(in, g, hit, &p, &pe, &n, &ns, &t);
        s->ns = s->ns_mesh = vdot(ns, s->ng) < 0.0f ? vneg(ns) : ns;
        /* A ribbon has no back to hide light behind: Cycles' lights reach it
         * wherever its bent normal faces them (its bsdf_eval reads N alone). */
        if (g->curves->shape == CURVE_RIBBON) s->ng = s->ns;
        s->is_curve = 1;
        s->curve_tangent = t;
        s->curve_h = g->curves->shape == CURVE_RIBBON ? -hit->b[CURVE_HIT_A]
                                                      : curve_h_of(n, t, vneg(vnorm(ray->d)));
        s->curve_random = g->curves->curve_random[g->curves->seg_curve[hit->prim]];
    }
}

/* The interpolated tangent and bitangent sign at s, world space, (0, 0)
 * where the scene has none. Tangents transform as the normals do (the
 * inverse transpose), so that the tangent frame built from them is the
 * object-space one carried to world space as Cycles carries the mapped
 * normal; a mirroring instance flips the sign, as the export does for the
 * meshes it flattens. */
static void surface_tangent(const scene_t *sc, const surface_t *s, vec3 *t, float *sign) {
    const instance_t *in = s->inst >= 0 ? &sc->instances.instances[s->inst] : NULL;
    const float *tan = in ? sc->instances.meshes[in->mesh].tangents : sc->tangents;
    *t = v3(0, 0, 0);
    *sign = 0.0f;
    if (!tan) return;
    const float *c = tan + 12 * (size_t)s->prim;
    for (int k = 0; k < 3; k++) {
        *t = vadd(*t, vscale(v3(c[4 * k], c[4 * k + 1], c[4 * k + 2]), s->b[k]));
        *sign += c[4 * k + 3] * s->b[k];
    }
    if (in) {
        *t = instance_normal_to_world(in, *t);
        if (instance_mirrors(in)) *sign = -*sign;
    }
}

/* The shading frame of a material with an anisotropic lobe: its x axis the
 * UV map's tangent projected onto the shading normal n, as Cycles' closures
 * take T (svm/closure.h; the lobes' Rotation turns it about n). Where the
 * mesh has no tangent there, the lobes are shaded isotropic at Cycles'
 * roughness of the pair, sqrt(alpha_x alpha_y). */
static frame anisotropic_frame(const scene_t *sc, const surface_t *s, vec3 n, bsdf_t *b) {
    vec3 t;
    float sign;
    surface_tangent(sc, s, &t, &sign);
    t = vsub(t, vscale(n, vdot(n, t)));
    float len2 = vdot(t, t);
    if (len2 > 1e-12f && isfinite(len2)) {
        frame f;
        f.t = vscale(t, 1.0f / sqrtf(len2));
        f.b = vcross(n, f.t);
        f.n = n;
        return f;
    }
    for (int i = 0; i < b->count; i++) {
        lobe_t *l = &b->lobes[i];
        if (lobe_is_microfacet(l->type) && l->alpha_y > 0.0f && l->alpha_y != l->alpha)
            l->alpha = l->alpha_y = sqrtf(l->alpha * l->alpha_y);
    }
    return frame_from_normal(n);
}

/* The strand a hair material's lobes see at s (hair.h). On a curve, its
 * tangent, h and random (surface_at). On triangles, a tube's (curves.tubes):
 * the axis tangent from the tangent slot with the strand's random number as
 * its 4th float (|.|: a mirroring instance flips that), and h from the
 * tube's radial normal (hair_tube_geometry); on a mesh face, the frame's
 * tangent. */
static void hair_at(const scene_t *sc, const surface_t *s, const frame *f, vec3 wo, bsdf_t *b) {
    if (s->is_curve) {
        hair_geom_t g = {frame_to_local(f, s->curve_tangent), s->curve_h, v3(0, 0, 1)};
        bsdf_set_hair(b, &g, s->curve_random);
        return;
    }
    vec3 axis, t;
    float sign, h;
    surface_tangent(sc, s, &axis, &sign);
    if (!hair_tube_geometry(s->ns_mesh, wo, axis, &t, &h) && !hair_tube_geometry(s->ns_mesh, wo, f->t, &t, &h))
        t = f->t;
    hair_geom_t g = {frame_to_local(f, t), h, v3(0, 0, 1)};
    bsdf_set_hair(b, &g, fminf(fabsf(sign), 1.0f));
}

/* Where a ray toward wi leaves surface s. Into a hair tube (TT, TRT: the
 * hair BSDF holds the path through the fibre), from the tube's far side:
 * past the first surface along wi if that is the back of a hair
 * material's face, as Cycles' rays skip the curve they leave. */
__attribute__((noinline)) static vec3 leave_origin_back(const scene_t *sc, const surface_t *s, vec3 wi) {
    vec3 o = offset_ray_origin(s->p, s->p_error, s->ng, wi);
    if (!(s->mat->flags & MAT_HAS_HAIR)) return o;
    ray_t probe = ray_make(o, wi);
    hit_t h;
    if (!scene_intersect(sc, &probe, INFINITY, &h)) return o;
    if (!(sc->materials[scene_hit_material(sc, &h)].flags & MAT_HAS_HAIR)) return o;
    vec3 p, p_error, ng;
    hit_point(sc, &h, &p, &p_error, &ng);
    if (!(vdot(wi, ng) > 0.0f)) return o;
    return offset_ray_origin(p, p_error, ng, wi);
}
static inline vec3 leave_origin(const scene_t *sc, const surface_t *s, vec3 wi) {
    if (!(vdot(wi, s->ng) < 0.0f)) return s->o_front;
    return leave_origin_back(sc, s, wi);
}

/* Relative length of the bump offsets. Cycles evaluates a Bump's height at
 * P + dPdx and P + dPdy scaled by the node's filter width (0.1): a tenth of
 * the ray's footprint. Kajiya carries no ray differentials, so the offset
 * is a tenth of a typical camera pixel's footprint (1e-3 rad) at the
 * point's distance from the camera (the scene is relative to it), but at
 * least 256 times the point's rounding error, so that the heights'
 * difference stays well above float rounding near the camera. The normal
 * does not depend on the length, only the difference's accuracy does. */
#define BUMP_OFFSET 1e-4f
#define BUMP_OFFSET_ERRORS 256.0f

/* Two offsets in the hit triangle's plane (world space), orthogonal and of
 * that length, and the UV changes along them from the triangle's UVs. */
static void bump_offsets(const scene_t *sc, const surface_t *s, vec3 *dx, vec3 *dy, vec3 *duvx, vec3 *duvy) {
    const instance_t *in = s->inst >= 0 ? &sc->instances.instances[s->inst] : NULL;
    const inst_mesh_t *g = in ? &sc->instances.meshes[in->mesh] : NULL;
    if (s->is_curve) {
        /* Along the strand and across it; curves carry no UVs. */
        float h = fmaxf(BUMP_OFFSET * kmax3(fabsf(s->p.x), fabsf(s->p.y), fabsf(s->p.z)),
                        BUMP_OFFSET_ERRORS * kmax3(s->p_error.x, s->p_error.y, s->p_error.z));
        *dx = vscale(s->curve_tangent, h);
        *dy = vscale(vnorm(vcross(s->ns, s->curve_tangent)), h);
        *duvx = *duvy = v3(0, 0, 0);
        if (!visfinite(*dy)) *dy = v3(0, 0, 0);
        return;
    }
    float at[9];
    const float *t = g ? bvh_triangle_at(&g->bvh, s->prim, sc->instances.time, at) : sc->bvh.tri_verts + 9 * (size_t)s->prim;
    const float *uvs = g ? g->uvs : sc->uvs;
    vec3 p0 = v3(t[0], t[1], t[2]);
    vec3 e1 = vsub(v3(t[3], t[4], t[5]), p0), e2 = vsub(v3(t[6], t[7], t[8]), p0);
    /* Unit directions in the (object-space) plane, then as lengths in world space. */
    vec3 ax = vnorm(e1), ay = vnorm(vcross(vcross(e1, e2), ax));
    vec3 wx = in ? instance_vector_to_world(in, ax) : ax, wy = in ? instance_vector_to_world(in, ay) : ay;
    float h = fmaxf(BUMP_OFFSET * kmax3(fabsf(s->p.x), fabsf(s->p.y), fabsf(s->p.z)),
                    BUMP_OFFSET_ERRORS * kmax3(s->p_error.x, s->p_error.y, s->p_error.z));
    float lx = vlen(wx), ly = vlen(wy);
    float kx = lx > 0.0f ? h / lx : 0.0f, ky = ly > 0.0f ? h / ly : 0.0f;
    *dx = *dy = *duvx = *duvy = v3(0, 0, 0);
    if (!isfinite(kx) || !isfinite(ky) || !isfinite(lx) || !isfinite(ly)) return;  /* no offsets: a flat bump */
    *dx = vscale(wx, kx);
    *dy = vscale(wy, ky);
    if (!uvs) return;
    /* d = a e1 + b e2 in the plane, solved through the Gram matrix. */
    const float *uv = uvs + 6 * (size_t)s->prim;
    float g11 = vdot(e1, e1), g12 = vdot(e1, e2), g22 = vdot(e2, e2), det = g11 * g22 - g12 * g12;
    if (!(det > 0.0f)) return;
    vec3 d[2] = {vscale(ax, kx), vscale(ay, ky)};
    vec3 *out[2] = {duvx, duvy};
    for (int i = 0; i < 2; i++) {
        float r1 = vdot(e1, d[i]), r2 = vdot(e2, d[i]);
        float a = (g22 * r1 - g12 * r2) / det, bb = (g11 * r2 - g12 * r1) / det;
        *out[i] = v3(a * (uv[2] - uv[0]) + bb * (uv[4] - uv[0]), a * (uv[3] - uv[1]) + bb * (uv[5] - uv[1]), 0.0f);
    }
}

/* What the Light Path node reads of the ray that reached a shading point:
 * SVM_IN_RAY's (kind, depth, singular), SVM_IN_DEPTHS' per-kind bounces and
 * SVM_IN_RAY_LENGTH's (length, transparent bounces). */
typedef struct {
    vec3 ray, depths, length;
} lp_ray_t;

static inline lp_ray_t lp_ray(vec3 ray, vec3 depths, float length, int transparent_bounce) {
    return (lp_ray_t){ray, depths, v3(length, (float)transparent_bounce, 0.0f)};
}

/* What a shader program of SVM_FLAG_* flags reads at s, seen from wo by a
 * ray `ray`. */
static void svm_hit_at(const scene_t *sc, const surface_t *s, vec3 wo, lp_ray_t ray, int32_t flags, svm_hit_t *hit) {
    *hit = (svm_hit_t){{v3(s->u, s->v, 0.0f), s->p, s->ns, s->ng, wo, v3(s->entering ? 0.0f : 1.0f, 0, 0)}};
    if (flags & SVM_FLAG_RAY) {
        hit->in[SVM_IN_RAY] = ray.ray;
        hit->in[SVM_IN_DEPTHS] = ray.depths;
        hit->in[SVM_IN_RAY_LENGTH] = ray.length;
    }
    if (flags & SVM_FLAG_CAMERA) hit->camera = &sc->camera;
    hit->in[SVM_IN_ORIGIN] = v3((float)sc->origin[0], (float)sc->origin[1], (float)sc->origin[2]);
    if ((flags & SVM_FLAG_COLOR) && sc->colors && s->inst < 0) {
        /* The colour attribute, interpolated as Cycles' primitive_surface_attribute. */
        const float *c = sc->colors + 12 * (size_t)s->prim;
        float r[4];
        for (int k = 0; k < 4; k++) r[k] = s->b[0] * c[k] + s->b[1] * c[4 + k] + s->b[2] * c[8 + k];
        hit->in[SVM_IN_COLOR] = v3(r[0], r[1], r[2]);
        hit->in[SVM_IN_COLOR_ALPHA] = v3(r[3], 0.0f, 0.0f);
    }
    if (flags & SVM_FLAG_TANGENT) {
        float sign;
        surface_tangent(sc, s, &hit->in[SVM_IN_TANGENT], &sign);
        hit->in[SVM_IN_TANGENT_SIGN] = v3(sign, 0, 0);
    }
    if (flags & SVM_FLAG_BUMP_OFFSETS)
        bump_offsets(sc, s, &hit->in[SVM_IN_DPDX], &hit->in[SVM_IN_DPDY], &hit->in[SVM_IN_DUVDX],
                     &hit->in[SVM_IN_DUVDY]);
    if (flags & SVM_FLAG_OBJECT) {
        const instance_t *in = s->inst >= 0 ? &sc->instances.instances[s->inst] : NULL;
        static const float identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        const float *o = in ? NULL : sc->tri_transform ? sc->object_transforms + 9 * (size_t)sc->tri_transform[s->prim]
                                                    : identity;
        for (int k = 0; k < 9; k++) hit->object[k] = in ? in->xfm[4 * (k / 3) + k % 3] : o[k];
        /* The object_coords row; without one, identity (world = object = Generated). */
        int32_t row = in ? sc->object_transform_count + in->source
                         : sc->tri_transform ? sc->tri_transform[s->prim] : -1;
        static const float unit[SVM_OBJECT_COORDS] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 1, 1, 0, 0, 0,
                                                      0, 0, 0, 1, 1, 1, 1, 0, 0};
        const float *c = sc->object_coords && row >= 0 && row < sc->object_coord_count
                             ? sc->object_coords + SVM_OBJECT_COORDS * (size_t)row : unit;
        for (int k = 0; k < SVM_OBJECT_COORDS; k++) hit->coords[k] = c[k];
        if (in) for (int k = 0; k < 12; k++) hit->coords[k] = in->inv[k];  /* as the intersection inverted it */
        const float *g = sc->generated && !in ? sc->generated + 12 * (size_t)s->prim : NULL;
        if (g && !isnan(g[0])) {
            for (int k = 0; k < 12; k++) hit->generated[k] = g[k];
            hit->has_generated = 1;
        }
    }
}

/* The BSDF at s: image textures resolved into the lobes' colours (negative
 * texels cut, colours above 1 kept, as material_from_row), then, for a
 * material whose node graph varies over the surface, its shader program
 * (svm.h) over the colours and roughness, and its shading normal, which
 * replaces s->ns (a Normal Map, Bump or the Material Output's
 * Displacement, as bump); `ray` is what the Light Path node reads. */
/* A material without a program or image textures: its BSDF is the
 * material's own (bsdf_init), the path's Light Path view unread. */
static inline int surface_plain(const scene_t *sc, const surface_t *s) {
    return svm_program_of(&sc->svm, (int32_t)(s->mat - sc->materials)) < 0 && !(s->mat->flags & MAT_HAS_TEXTURE);
}

static void surface_bsdf(const scene_t *sc, surface_t *s, vec3 wo, lp_ray_t ray, bsdf_t *b) {
    int32_t material = (int32_t)(s->mat - sc->materials);
    int program = svm_program_of(&sc->svm, material) >= 0;
    if (!program && !(s->mat->flags & MAT_HAS_TEXTURE)) {
        bsdf_init(b, s->mat, NULL, s->entering);
        return;
    }
    vec3 colors[MAX_LOBES];
    for (int i = 0; i < s->mat->lobe_count; i++) {
        const lobe_t *l = &s->mat->lobes[i];
        colors[i] = l->color;
        if (l->texture >= 0 && l->texture < sc->texture_count) {
            vec3 c = vmul(colors[i], image_lookup(&sc->textures[l->texture], s->u, s->v));
            colors[i] = v3(fmaxf(c.x, 0.0f), fmaxf(c.y, 0.0f), fmaxf(c.z, 0.0f));
        }
    }
    if (!program) {
        bsdf_init(b, s->mat, colors, s->entering);
        return;
    }
    material_t m = *s->mat;  /* the program may set its lobes' roughness */
    svm_hit_t hit;
    int32_t flags = svm_flags(&sc->svm, material);
    svm_hit_at(sc, s, wo, ray, flags, &hit);
    vec3 ns = s->ns;
    svm_shade(&sc->svm, material, &hit, sc->textures, sc->texture_count, &m, colors, &ns);
    bsdf_init(b, &m, colors, s->entering);
    if (vdot(ns, s->ns) < 1.0f && !(flags & SVM_FLAG_SMOOTH_NORMAL)) {  /* as Cycles, isequal(sc->N, sd->N) */
        s->bump = (flags & SVM_FLAG_BUMP_CORRECTION) ? BSDF_BUMP_CORRECT : BSDF_BUMP_REJECT;
    }
    s->ns = ns;
}

/* The frames of the lobes whose program gives them normals of their own
 * (bsdf.h's own_normal; Cycles gives each closure its N), in the shading
 * frame f's coordinates: the lobe's normal (the program's valid reflection
 * normal), f's tangent projected onto it (a lobe's Rotation turns it), and
 * where the normal is not the mesh's, the mesh's normal in it for its own
 * bump term (Cycles' bump_shadowing_term of each closure's N). */
static void lobe_frames(const scene_t *sc, const surface_t *s, bsdf_t *b, const frame *f) {
    int32_t flags = svm_flags(&sc->svm, (int32_t)(s->mat - sc->materials));
    b->own_bump_mode = (flags & SVM_FLAG_BUMP_CORRECTION) ? BSDF_BUMP_CORRECT : BSDF_BUMP_REJECT;
    vec3 mesh = frame_to_local(f, s->ns_mesh);
    for (int i = 0; i < b->count; i++) {
        if (!((b->own_normal >> i) & 1u)) continue;
        vec3 n = frame_to_local(f, b->lobe_n[i]);
        vec3 t = vsub(v3(1, 0, 0), vscale(n, n.x));
        float len2 = vdot(t, t);
        frame lf;
        if (len2 > 1e-12f && isfinite(len2)) {
            lf.t = vscale(t, 1.0f / sqrtf(len2));
            lf.n = n;
            lf.b = vcross(n, lf.t);
        } else {
            lf = frame_from_normal(n);
        }
        b->lf[i] = lf;
        b->own_frame |= 1u << i;
        if (vdot(b->lobe_n[i], s->ns_mesh) < 1.0f && !(flags & SVM_FLAG_SMOOTH_NORMAL)) {
            b->own_bump |= 1u << i;
            b->lobe_bump_ns[i] = frame_to_local(&lf, mesh);
        }
    }
}

/* ---- ray visibility: hidden triangles are passed through ---- */

/* Hidden surfaces one ray may pass before it gives up (and sees nothing). */
#define MAX_HIDDEN_CROSSED 64

/* Closest hit in (0, tmax) among the triangles visible to rays of kind
 * `kind` (a VIS_* bit). Scenes whose objects all see every ray take the
 * plain traversal; others re-spawn the ray past each hidden surface, which
 * costs only where hidden objects are hit. hit->t stays a distance along the
 * original ray. */
/* Instanced meshes are seen by every ray: the export flattens objects that
 * hide from some rays or hold out, so the flags are the world mesh's only. */
static inline int hit_visible(const scene_t *sc, const hit_t *hit, int kind) {
    if (sc->catcher_view)  /* the catchers alone: every other surface is passed through */
        return hit->inst < 0 && (sc->tri_flags[hit->prim] & TRI_CATCHER) && (sc->tri_flags[hit->prim] & kind);
    return hit->inst >= 0 || (sc->tri_flags[hit->prim] & kind);
}

__attribute__((noinline)) static int intersect_past_hidden(const scene_t *sc, const ray_t *ray, float tmax, int kind,
                                                          hit_t *hit) {
    for (int i = 0; i < MAX_HIDDEN_CROSSED; i++) {
        vec3 p, p_error, ng;
        hit_point(sc, hit, &p, &p_error, &ng);
        vec3 o = offset_ray_origin(p, p_error, ng, ray->d);
        float t0 = vdot(vsub(o, ray->o), ray->d);
        ray_t past = ray_make(o, ray->d);
        if (!scene_intersect(sc, &past, tmax - t0, hit)) return 0;
        hit->t += t0;
        if (hit_visible(sc, hit, kind)) return 1;
    }
    hit->prim = -1;
    return 0;
}
static inline int intersect_visible(const scene_t *sc, const ray_t *ray, float tmax, int kind, hit_t *hit) {
    int found = scene_intersect(sc, ray, tmax, hit);
    if (!found || !sc->vis_filtered || hit_visible(sc, hit, kind)) return found;
    return intersect_past_hidden(sc, ray, tmax, kind, hit);
}

/* Glass resting on a floor: a face of a transmissive object A coincides
 * with an opaque surface B (the bottom of a glass on a table). A ray meets
 * both at the same t within rounding, which is closer is a coin toss, and
 * when A won, the refracted ray spawned on B's plane (the plane z = 0 has no
 * rounding error to offset by) met B at t = 0, which is no hit: it passed
 * under the floor (speckled grey where Cycles shows dark glass). Touching
 * surfaces touch: the ray meets the opaque one, deterministically. A probe
 * from A's hit point pulled back along the ray by A's error bound (at least
 * a few ulps of its largest coordinate) looks past A (skip_prim) for the
 * next surface a short way on (far enough for a large B's own t error), and
 * B is the hit if its point lies within the two points' error bounds of A's
 * plane. Only world-mesh glass is probed, where a ray leaves it (one short
 * ray each). */
static void prefer_coincident_opaque(const scene_t *sc, const ray_t *ray, int kind, hit_t *hit) {
    vec3 p, p_error, ng;
    hit_point(sc, hit, &p, &p_error, &ng);
    /* Only a ray leaving the glass (meeting a face from its back) can find
     * something resting against it: from outside, the ray reaches the
     * touching surface before the glass. */
    float cos_d = vdot(ray->d, ng);
    if (!(cos_d > 0.0f)) return;
    vec3 ang = v3(fabsf(ng.x), fabsf(ng.y), fabsf(ng.z));
    float scale = kmax3(fabsf(p.x), fabsf(p.y), fabsf(p.z));
    float err = fmaxf(vdot(ang, p_error), gamma_n(7) * scale);
    float back = err / cos_d;
    vec3 o = vsub(p, vscale(ray->d, back));
    ray_t probe = ray_make(o, ray->d);
    probe.skip_prim = hit->prim;
    hit_t h;
    if (!scene_intersect(sc, &probe, 2.0f * back + 1e-3f * fmaxf(scale, 1.0f), &h)) return;
    if (sc->materials[scene_hit_material(sc, &h)].flags & MAT_HAS_TRANSMISSION) return;
    if (sc->vis_filtered && !hit_visible(sc, &h, kind)) return;
    vec3 pb, pb_error, ngb;
    hit_point(sc, &h, &pb, &pb_error, &ngb);
    if (fabsf(vdot(vsub(pb, p), ng)) > err + vdot(ang, pb_error)) return;  /* not touching A */
    h.t += vdot(vsub(o, ray->o), ray->d);
    *hit = h;
}

/* Shadow rays: objects with Ray Visibility > Shadow off cast none. */
static inline int occluded(const scene_t *sc, const ray_t *ray, float tmax) {
    if (!sc->vis_filtered) return scene_occluded(sc, ray, tmax);
    hit_t hit;
    return intersect_visible(sc, ray, tmax, VIS_SHADOW, &hit);
}

/* ---- light linking (Cycles' kernel/light/light.h light_link_*, and
 * shadow linking's intersection filter in kernel/bvh/util.h) ---- */

/* The receiver set of a hit's object; 0 for instances (flattened if linked). */
static inline int32_t link_receiver(const scene_t *sc, const hit_t *hit) {
    return sc->tri_link && hit->inst < 0 ? sc->tri_link[2 * hit->prim] : 0;
}

/* A shadow ray toward a light of shadow membership mask: only objects
 * whose blocker set the mask holds block it; it passes through the others. */
static int occluded_linked(const scene_t *sc, const ray_t *ray, float tmax, uint64_t mask) {
    if (mask == LIGHT_LINK_ALL || !sc->tri_link) return occluded(sc, ray, tmax);
    ray_t r = *ray;
    float t0 = 0.0f;
    for (int i = 0; i < MAX_HIDDEN_CROSSED; i++) {
        hit_t hit;
        if (!intersect_visible(sc, &r, tmax - t0, VIS_SHADOW, &hit)) return 0;
        int32_t b = hit.inst < 0 ? sc->tri_link[2 * hit.prim + 1] : 0;
        if (light_link_match(mask, b)) return 1;
        vec3 p, p_error, ng;
        hit_point(sc, &hit, &p, &p_error, &ng);
        vec3 o = offset_ray_origin(p, p_error, ng, ray->d);
        t0 = vdot(vsub(o, ray->o), ray->d);
        if (!(t0 < tmax)) return 0;
        r = ray_make(o, ray->d);
    }
    return 0;
}

/* ---- the world through light portals (Cycles' kernel/light/background.h:
 * background_light_sample and _pdf). Where some portal faces x, shadow rays
 * toward the world choose between the portals (one of those facing x,
 * uniformly, then a point on it by solid angle) and the importance map of an
 * image world, half each; the pdf of a direction is that mixture's, the sum
 * over the portals it passes through, so BSDF rays that escape weigh
 * against the same number. Without a facing portal: the map alone (a
 * constant world: no shadow ray, BSDF rays carry it all). ---- */

static inline int portal_faces(const light_t *p, vec3 x) { return vdot(p->n, vsub(x, p->p)) > 0.0f; }

static int portals_facing(const scene_t *sc, vec3 x) {
    int k = 0;
    for (int32_t i = 0; i < sc->portal_count; i++) k += portal_faces(&sc->portals[i], x);
    return k;
}

/* The solid-angle pdf of direction d from x under world sampling, given the
 * number of portals facing x. */
static float world_pdf_given(const scene_t *sc, vec3 x, vec3 d, int facing) {
    int map = sc->env.kind != ENV_CONSTANT;
    if (!facing) return map ? environment_pdf(&sc->env, d) : 0.0f;
    float sum = 0.0f;
    for (int32_t i = 0; i < sc->portal_count; i++) {
        const light_t *p = &sc->portals[i];
        float t, pdf;
        vec3 le;
        if (portal_faces(p, x) && light_intersect(p, x, d, INFINITY, &t, &le, &pdf)) sum += pdf;
    }
    sum /= (float)facing;
    return map ? 0.5f * (sum + environment_pdf(&sc->env, d)) : sum;
}

static float world_pdf(const scene_t *sc, vec3 x, vec3 d) {
    if (sc->portal_count == 0) return environment_pdf(&sc->env, d);
    return world_pdf_given(sc, x, d, portals_facing(sc, x));
}

/* A direction toward the world from x and its pdf (world_pdf); 0 if none. */
static int world_sample(const scene_t *sc, vec3 x, float u1, float u2, vec3 *wi, float *pdf) {
    if (sc->portal_count == 0) return environment_sample(&sc->env, u1, u2, wi, pdf);
    int facing = portals_facing(sc, x), map = sc->env.kind != ENV_CONSTANT;
    if (!facing) return map && environment_sample(&sc->env, u1, u2, wi, pdf);
    if (map && u1 >= 0.5f) {
        if (!environment_sample(&sc->env, remap_into(u1, 0.5f, 0.5f), u2, wi, pdf)) return 0;
    } else {
        if (map) u1 = remap_into(u1, 0.0f, 0.5f);
        int k = (int)(u1 * (float)facing);
        if (k > facing - 1) k = facing - 1;
        u1 = fminf(u1 * (float)facing - (float)k, 0x1.fffffep-1f);
        const light_t *p = NULL;
        for (int32_t i = 0; i < sc->portal_count; i++)
            if (portal_faces(&sc->portals[i], x) && k-- == 0) { p = &sc->portals[i]; break; }
        light_sample_t ls;
        if (!p || !light_sample(p, x, u1, u2, &ls)) return 0;
        *wi = ls.wi;
    }
    *pdf = world_pdf_given(sc, x, *wi, facing);
    return *pdf > 0.0f && isfinite(*pdf);
}

/* ---- transparency: Transparent BSDF and Principled Alpha ---- */

/* The transparent weight at s (Cycles' surface_shader_transparency): the
 * row's, or its program's where it has a transparent register, for a ray
 * `ray`. */
static vec3 surface_transparency(const scene_t *sc, const surface_t *s, vec3 wo, lp_ray_t ray) {
    int32_t material = (int32_t)(s->mat - sc->materials);
    if (svm_transparent_reg(&sc->svm, material) < 0) return s->mat->transparent;
    material_t m = *s->mat;
    vec3 colors[MAX_LOBES];
    for (int i = 0; i < m.lobe_count; i++) colors[i] = m.lobes[i].color;
    svm_hit_t hit;
    svm_hit_at(sc, s, wo, ray, svm_flags(&sc->svm, material), &hit);
    vec3 ns = s->ns;
    svm_shade(&sc->svm, material, &hit, sc->textures, sc->texture_count, &m, colors, &ns);
    return m.transparent;
}

/* The emitted radiance at s seen from wo (Cycles' surface_shader_emission):
 * the row's, or its program's where it has an emission register (a
 * textured or graph-driven emission), for a ray `ray`. */
static vec3 surface_emission(const scene_t *sc, const surface_t *s, vec3 wo, lp_ray_t ray) {
    int32_t material = (int32_t)(s->mat - sc->materials);
    if (svm_emission_reg(&sc->svm, material) < 0) return s->mat->emission;
    material_t m = *s->mat;
    vec3 colors[MAX_LOBES];
    for (int i = 0; i < m.lobe_count; i++) colors[i] = m.lobes[i].color;
    svm_hit_t hit;
    svm_hit_at(sc, s, wo, ray, svm_flags(&sc->svm, material), &hit);
    vec3 ns = s->ns;
    svm_shade(&sc->svm, material, &hit, sc->textures, sc->texture_count, &m, colors, &ns);
    return m.emission;
}

/* The emission of a graph-driven emissive triangle at the point light_sample
 * chose on it, seen from x (Cycles evaluates a mesh light's shader at the
 * sampled point: light_sample_shader_eval, with PATH_RAY_EMISSION). The
 * light's own colour is only the estimate that chose it (its selection
 * power), so the sample stays unbiased whatever the texture holds. The
 * Light Path node sees the bounces of the vertex at x, the sample's distance
 * as the ray's length (shader_setup_from_sample). */
static vec3 triangle_sample_emission(const scene_t *sc, const light_t *l, vec3 x, const light_sample_t *ls,
                                     int depth, int transparent_bounce, vec3 depths) {
    /* The barycentrics of ls->p = p0 + b1 u + b2 v, by the normal equations. */
    vec3 q = vsub(ls->p, l->p);
    float g11 = vdot(l->u, l->u), g12 = vdot(l->u, l->v), g22 = vdot(l->v, l->v), det = g11 * g22 - g12 * g12;
    float r1 = vdot(q, l->u), r2 = vdot(q, l->v);
    float b1 = det > 0.0f ? (g22 * r1 - g12 * r2) / det : 0.0f, b2 = det > 0.0f ? (g11 * r2 - g12 * r1) / det : 0.0f;
    b1 = fminf(fmaxf(b1, 0.0f), 1.0f);
    b2 = fminf(fmaxf(b2, 0.0f), 1.0f - b1);
    hit_t h = {ls->dist, {1.0f - b1 - b2, b1, b2}, l->prim, -1};
    ray_t r = ray_make(x, ls->wi);
    surface_t s;
    surface_at(sc, &r, &h, &s);
    return surface_emission(sc, &s, vneg(ls->wi), lp_ray(v3(0.0f, (float)depth, 0.0f), depths, ls->dist, transparent_bounce));
}

/* Transparent shadows (Cycles' integrate_intersect_shadow and
 * integrate_transparent_shadow): the shadow ray's transmittance, the product
 * of the transparent weights of the surfaces it crosses, or 0 where it meets
 * an opaque one. As in Cycles each crossed surface counts against the
 * Transparent bounces left to the path (it has crossed `transparent_bounce`
 * already): one past the limit blocks (bvh_shadow_all_anyhit_filter's
 * num_transparent_hits > max_transparent_hits). Closest hits are found
 * one after the other from the shading point, so each surface's program is
 * run at its own point. A scene with nothing transparent keeps the any-hit
 * test; one with some still tries it first, since most shadow rays that
 * reach their light meet nothing at all. Returns 0 if nothing passes.
 * The programs see a shadow ray from a vertex after `depth` bounces: Cycles
 * evaluates them with PATH_RAY_SHADOW alone, one bounce further
 * (svm/light_path.h: Is Shadow Ray 1, the other kinds 0, Ray Depth + 1), the
 * vertex's per-kind `depths`, the distance from the vertex as the ray's
 * length and the transparent bounces before each surface (shade_shadow.h). */
static int shadow_transmittance(const scene_t *sc, const ray_t *ray, float tmax, int depth, int transparent_bounce,
                                vec3 depths, vec3 *tr) {
    *tr = v3(1, 1, 1);
    if (!occluded(sc, ray, tmax)) return 1;
    if (!sc->any_transparent) return 0;
    ray_t seg = *ray;
    float t0 = 0.0f;
    for (int bounce = transparent_bounce;;) {
        hit_t hit;
        if (!intersect_visible(sc, &seg, tmax - t0, VIS_SHADOW, &hit)) return 1;
        const material_t *m = &sc->materials[scene_hit_material(sc, &hit)];
        if (!(m->flags & MAT_HAS_TRANSPARENT) || ++bounce > sc->settings.transparent_max_bounces) return 0;
        surface_t s;
        surface_at(sc, &seg, &hit, &s);
        *tr = vmul(*tr, surface_transparency(sc, &s, vneg(ray->d), lp_ray(v3((float)VIS_SHADOW, (float)(depth + 1), 0.0f),
                                                                          depths, t0 + hit.t, bounce - 1)));
        if (visblack(*tr)) return 0;
        vec3 o = offset_ray_origin(s.p, s.p_error, s.ng, ray->d);
        t0 = vdot(vsub(o, ray->o), ray->d);
        if (!(t0 < tmax)) return 1;
        seg = ray_make(o, ray->d);
    }
}

/* ---- participating media (volume.h): shadow rays through them ---- */

/* A shadow ray's transmittance in a scene with volumes (Cycles'
 * integrate_shadow with its shadow volume stack): the media of the stack it
 * starts in attenuate it segment by segment, exp(-sigma_t length); volume
 * boundaries (a Surface output unlinked) pass it and enter or leave their
 * volume, transparent surfaces pass it as shadow_transmittance, and so
 * update the stack if they bound a volume; anything else blocks it. */
/* The transmittance of the media of stack st over [t0, t1) along ray:
 * exp(-sigma_t length), or where a volume is heterogeneous ratio tracking,
 * its numbers hashed from the ray (a shadow ray has no stream of its own). */
static vec3 stack_transmittance(const scene_t *sc, const vstack_t *st, const ray_t *ray, float t0, float t1) {
    if (st->n == 0) return v3(1, 1, 1);
    if (vstack_hetero(&sc->volumes, st)) {
        float key[7] = {ray->o.x, ray->o.y, ray->o.z, ray->d.x, ray->d.y, ray->d.z, t0};
        uint32_t h = 0x9e3779b9u, w;
        for (int k = 0; k < 7; k++) {
            memcpy(&w, &key[k], 4);
            h = pcg_hash(h ^ w);
        }
        rng_t rng = {h};
        return medium_ratio_tracking(&sc->volumes, st, ray->o, ray->d, t0, t1, &rng);
    }
    medium_t m;
    return medium_of(&sc->volumes, st, &m) ? medium_transmittance(&m, t1 - t0) : v3(1, 1, 1);
}

static int shadow_transmittance_media(const scene_t *sc, const ray_t *ray, float tmax, int depth,
                                      int transparent_bounce, vec3 depths, const vstack_t *media, vec3 *tr) {
    *tr = v3(1, 1, 1);
    vstack_t st = *media;
    ray_t seg = *ray;
    float t0 = 0.0f;
    int bounce = transparent_bounce;
    for (int bounds = 0; bounds < VOLUME_BOUNDS_MAX; bounds++) {
        hit_t hit;
        int found = intersect_visible(sc, &seg, tmax - t0, VIS_SHADOW, &hit);
        float t_end = found ? t0 + hit.t : tmax;
        *tr = vmul(*tr, stack_transmittance(sc, &st, ray, t0, t_end));
        if (!found) return !visblack(*tr);
        int32_t mi = scene_hit_material(sc, &hit);
        const material_t *mat = &sc->materials[mi];
        vec3 p, p_error, ng;
        hit_point(sc, &hit, &p, &p_error, &ng);
        int entering = vdot(ng, ray->d) < 0.0f;
        if (!volume_is_boundary(&sc->volumes, mi)) {
            if (!(mat->flags & MAT_HAS_TRANSPARENT) || ++bounce > sc->settings.transparent_max_bounces) return 0;
            surface_t s;
            surface_at(sc, &seg, &hit, &s);
            *tr = vmul(*tr, surface_transparency(sc, &s, vneg(ray->d), lp_ray(v3((float)VIS_SHADOW, (float)(depth + 1), 0.0f),
                                                                              depths, t_end, bounce - 1)));
        }
        if (visblack(*tr)) return 0;
        vstack_cross(&st, volume_of_material(&sc->volumes, mi), entering);
        vec3 o = offset_ray_origin(p, p_error, ng, ray->d);
        t0 = vdot(vsub(o, ray->o), ray->d);
        if (!(t0 < tmax)) return 1;
        seg = ray_make(o, ray->d);
    }
    return 0;
}

/* A shadow ray's transmittance: through media where the path has a stack
 * (the scene has volumes), else as shadow_transmittance. */
static inline int shadow_tr(const scene_t *sc, const ray_t *ray, float tmax, int depth, int transparent_bounce,
                            vec3 depths, const vstack_t *media, vec3 *tr) {
    if (media) return shadow_transmittance_media(sc, ray, tmax, depth, transparent_bounce, depths, media, tr);
    return shadow_transmittance(sc, ray, tmax, depth, transparent_bounce, depths, tr);
}

/* The stack a ray from surface s toward wi starts in: the path's, or, for
 * a direction through the surface of a material with a volume, that
 * volume entered (front face) or left (back face). */
static const vstack_t *media_toward(const scene_t *sc, const surface_t *s, vec3 wi, const vstack_t *media,
                                    vstack_t *through) {
    if (!media || !(vdot(wi, s->ng) < 0.0f)) return media;
    int32_t vol = volume_of_material(&sc->volumes, (int32_t)(s->mat - sc->materials));
    if (vol < 0) return media;
    *through = *media;
    vstack_cross(through, vol, s->entering);
    return through;
}

/* ---- caustic sampling: a mixture of the BSDF and cones toward glass ---- */

static inline int caustics_at(const scene_t *sc, const bsdf_t *b, const surface_t *s) {
    return sc->settings.caustic_fraction > 0.0f && sc->caustic_count > 0 && b->has_smooth &&
           !(s->mat->flags & MAT_HAS_TRANSMISSION);
}

/* Solid-angle pdf of aiming at a uniformly chosen target's bounding sphere
 * (a uniform cone; a uniform sphere of directions from inside it). */
static float caustic_pdf(const scene_t *sc, vec3 p, vec3 wi) {
    float sum = 0.0f;
    for (int32_t k = 0; k < sc->caustic_count; k++) {
        const caustic_target_t *t = &sc->caustic_targets[k];
        vec3 d = vsub(t->centre, p);
        float d2 = vdot(d, d), r2 = t->radius * t->radius;
        if (d2 <= r2) { sum += 1.0f / (4.0f * K_PI); continue; }
        /* The cone caustic_sample draws from, by the same stable 1 - cos. */
        if (sphere_cone_contains(d, r2, wi)) sum += 1.0f / (2.0f * K_PI * sphere_cone_one_minus_cos(d2, r2));
    }
    return sum / (float)sc->caustic_count;
}

static int caustic_sample(const scene_t *sc, vec3 p, float u0, float u1, float u2, vec3 *wi) {
    int32_t k = (int32_t)(u0 * (float)sc->caustic_count);
    if (k >= sc->caustic_count) k = sc->caustic_count - 1;
    const caustic_target_t *t = &sc->caustic_targets[k];
    vec3 d = vsub(t->centre, p);
    float d2 = vdot(d, d), r2 = t->radius * t->radius;
    if (d2 <= r2) {
        float z = 1.0f - 2.0f * u1, r = sqrtf(fmaxf(0.0f, 1.0f - z * z)), phi = 2.0f * K_PI * u2;
        *wi = v3(r * cosf(phi), r * sinf(phi), z);
        return 1;
    }
    float dl = sqrtf(d2);
    frame f = frame_from_normal(vscale(d, 1.0f / dl));
    *wi = frame_to_world(&f, light_sample_cone(u1, u2, sphere_cone_one_minus_cos(d2, r2)));
    return sphere_cone_contains(d, r2, *wi);  /* caustic_pdf's support: rounding can leave it */
}

/* The pdf of the vertex's direction-sampling technique, for MIS, of the
 * BSDF's pdf p at wi. */
static float technique_pdf_of(const scene_t *sc, const surface_t *s, const bsdf_t *b, float p, vec3 wi) {
    if (!caustics_at(sc, b, s)) return p;
    float q = sc->settings.caustic_fraction;
    return (1.0f - q) * p + q * caustic_pdf(sc, s->p, wi);
}

static float technique_pdf(const scene_t *sc, const surface_t *s, const bsdf_t *b, vec3 wo_local,
                           vec3 wi_local, vec3 wi) {
    return technique_pdf_of(sc, s, b, bsdf_pdf(b, wo_local, wi_local), wi);
}

/* Power heuristic (Veach 1997, 9.2.4) for n_a samples of pdf a against n_b
 * of pdf b, counts folded in: w = (n_a a)^2 / ((n_a a)^2 + (n_b b)^2), in
 * the ratio form 1 / (1 + (n_b b / n_a a)^2), whose square overflows only
 * to w = 0 (the squares themselves overflow float past pdfs of 1.8e19, and
 * inf / inf would drop the sample as NaN). */
static inline float power_heuristic(float na_a, float nb_b) {
    if (!(na_a > 0.0f)) return 0.0f;
    if (!(nb_b > 0.0f)) return 1.0f;
    float r = nb_b / na_a;
    return r == r ? 1.0f / (1.0f + r * r) : 0.5f;  /* NaN only for inf against inf */
}

/* f of the lobes that see a light hidden from the VIS_* kinds `hidden`
 * (Cycles' SHADER_EXCLUDE_DIFFUSE / _GLOSSY): all of them for 0. */
static inline vec3 bsdf_eval_seen(const bsdf_t *b, vec3 wo, vec3 wi, uint32_t hidden) {
    return bsdf_eval_kinds(b, wo, wi, !(hidden & VIS_DIFFUSE), !(hidden & VIS_GLOSSY));
}
/* The same and, if pdf is not NULL, the BSDF's pdf at wi for MIS, from the same pass. */
static inline vec3 bsdf_eval_seen_pdf(const bsdf_t *b, vec3 wo, vec3 wi, uint32_t hidden, float *pdf) {
    return bsdf_eval_kinds_pdf(b, wo, wi, !(hidden & VIS_DIFFUSE), !(hidden & VIS_GLOSSY), pdf);
}

/* The light tree's number for shadow ray `index` of a vertex: a padded
 * dimension (its own shuffle and scramble) beside the DIM_LIGHT pair,
 * outside the sampler's cached range. */
static inline float light_choice_1d(sampler_t *smp, uint64_t index, int depth) {
    uint32_t dim = bounce_dim(depth, DIM_LIGHT);
    if (dim >= smp->dims) return rng_next(&smp->rng);
    return sampler_1d_uncached(smp, index, PADDED_DIMS + dim);
}

/* Light from below the geometric surface reaches a material only through
 * a lobe that transmits, as transmission: ng and the shading normal must
 * agree on the side, as for the BSDF rays in scatter(). */
static inline int light_side_ok(const surface_t *s, vec3 wi, vec3 wi_local) {
    /* A hair tube's facets stand for the round fibre (Cycles' curves have
     * Ng = N): its BSDF alone decides the side, and leave_origin the way out. */
    if (s->mat->flags & MAT_HAS_HAIR) return 1;
    float side = vdot(wi, s->ng);
    if (!(s->mat->flags & MAT_HAS_TRANSMISSION)) return side > 0.0f;
    return side > 0.0f ? wi_local.z > 0.0f : side < 0.0f && wi_local.z < 0.0f;
}

/* The passes' helpers below are cold and out of line: a render without
 * passes never calls them, and keeps the path loop as compact as before. */

/* Splits a contribution c of f = fr toward wi_local into the light passes'
 * closure kinds (diffuse, glossy, transmission), as Cycles' BsdfEval does:
 * the Lambert lobes' share of f is diffuse, the rest glossy on the
 * reflection side and transmission below it. diffuse_seen: whether fr holds
 * the Lambert lobes (bsdf_eval_seen). */
__attribute__((noinline, cold)) static void split_by_kind(const bsdf_t *b, vec3 wo_local, vec3 wi_local, int diffuse_seen, vec3 fr, vec3 c,
                          vec3 kinds[3]) {
    vec3 fd = diffuse_seen ? bsdf_eval_kinds(b, wo_local, wi_local, 1, 0) : v3(0, 0, 0);
    vec3 share = v3(fr.x > 0.0f ? fd.x / fr.x : 0.0f, fr.y > 0.0f ? fd.y / fr.y : 0.0f, fr.z > 0.0f ? fd.z / fr.z : 0.0f);
    vec3 cd = vmul(c, share);
    kinds[0] = vadd(kinds[0], cd);
    kinds[wi_local.z < 0.0f ? 2 : 1] = vadd(kinds[wi_local.z < 0.0f ? 2 : 1], vsub(c, cd));
}

/* Algorithm 2 of the thesis: n shadow rays toward lights chosen by power,
 * each weighted f cos / (p_select pdf), averaged. With MIS, samples of an
 * emissive triangle, which BSDF rays can also hit, carry the power-heuristic
 * weight against the one BSDF sample of the vertex. */
static vec3 direct_light(const scene_t *sc, const surface_t *s, const bsdf_t *b, const frame *f,
                         vec3 wo_local, sampler_t *smp, int depth, int32_t recv, int transparent_bounce,
                         vec3 depths, const vstack_t *media, int64_t *rays, vec3 *kinds, vec3 *groups) {
    const light_set_t *ls = &sc->lights;
    vec3 sum = v3(0, 0, 0);
    int n = shadow_rays_at(sc, depth);
    float q_env = sc->env_select;
    if ((ls->count == 0 && q_env == 0.0f) || n <= 0) return sum;
    light_weights_t lw;
    light_weights(ls, s->p, &lw);
    for (int i = 0; i < n; i++) {
        uint64_t index = sampler_sub_index(smp->index, (uint32_t)n, (uint32_t)i);
        /* One 2D point chooses the world or a light by its first coordinate,
         * which, rescaled into the chosen share, then picks the point on
         * it: the points that choose one light are a stratified subset of
         * the pixel's net, so each light's samples are stratified over it
         * too (a dimension of its own for the choice would make them a
         * random subset: +10% relMSE x spp on the Cornell box). */
        float u1, u2;
        sampler_2d(smp, index, bounce_dim(depth, DIM_LIGHT), &u1, &u2);
        float u_choice = u1;
        if (u_choice < q_env) {
            u1 = remap_into(u_choice, 0.0f, q_env);
            /* The world: by its importance map, or through portals. */
            vec3 wi;
            float pdf;
            if (!world_sample(sc, s->p, u1, u2, &wi, &pdf)) continue;
            vec3 wi_local = frame_to_local(f, wi);
            if (!light_side_ok(s, wi, wi_local)) continue;
            vec3 fr = bsdf_eval_seen(b, wo_local, wi_local, sc->settings.world_hidden);
            if (visblack(fr)) continue;
            ray_t shadow = ray_make(leave_origin(sc, s, wi), wi);
            (*rays)++;
            vec3 tr;
            vstack_t through;
            if (!shadow_tr(sc, &shadow, INFINITY, depth, transparent_bounce, depths, media_toward(sc, s, wi, media, &through), &tr))
                continue;
            fr = vmul(fr, tr);
            float p_env = q_env * pdf;
            float w = fabsf(wi_local.z) / p_env;
            if (sc->settings.use_mis)
                w *= power_heuristic((float)n * p_env, technique_pdf(sc, s, b, wo_local, wi_local, wi));
            vec3 c = vscale(vmul(fr, environment_eval(&sc->env, wi)), w);
            sum = vadd(sum, c);
            if (kinds) split_by_kind(b, wo_local, wi_local, !(sc->settings.world_hidden & VIS_DIFFUSE), fr, c, kinds);
            if (groups && sc->world_group != LIGHTGROUP_NONE) groups[sc->world_group] = vadd(groups[sc->world_group], c);
            continue;
        }
        float p_select, u_light = remap_into(u_choice, q_env, 1.0f - q_env);
        int li;
        if (light_set_reuses_u(ls)) {
            li = light_select(ls, &lw, u_light, NULL, &p_select, &u1);
        } else {
            /* The light tree's choice from a 1D dimension of its own, so the
             * point on the light keeps all of the pair's digits. */
            float unused;
            u1 = u_light;
            li = light_select(ls, &lw, light_choice_1d(smp, index, depth), &smp->rng, &p_select, &unused);
        }
        if (li < 0 || !(p_select > 0.0f)) continue;
        p_select *= 1.0f - q_env;
        const light_t *lt = &ls->lights[li];
        /* A light not linked to this receiver lights nothing here: the
         * sample is zero, with the selection unchanged (as BSDF rays see
         * it), so both techniques stay unbiased. */
        if (!light_link_match(lt->light_mask, recv)) continue;
        /* The catchers alone hold no other object's emission (Cycles' light_sample). */
        if (sc->catcher_view && lt->type == LIGHT_TRIANGLE && !(sc->tri_flags[lt->prim] & TRI_CATCHER)) continue;
        light_sample_t ls_s;
        if (!light_sample(lt, s->p, u1, u2, &ls_s)) continue;
        if (lt->type == LIGHT_TRIANGLE && svm_emission_reg(&sc->svm, sc->tri_material[lt->prim]) >= 0) {
            ls_s.li = triangle_sample_emission(sc, lt, s->p, &ls_s, depth, transparent_bounce, depths);
            if (visblack(ls_s.li)) continue;
        }
        vec3 wi_local = frame_to_local(f, ls_s.wi);
        if (!light_side_ok(s, ls_s.wi, wi_local)) continue;
        /* Every light but a delta one can also be hit by BSDF rays; not a
         * shadow-linked one, whose light BSDF rays (stopped by any object)
         * leave to the shadow rays (link_bsdf_weight). */
        int mis = sc->settings.use_mis && !ls_s.delta && lt->shadow_mask == LIGHT_LINK_ALL;
        float p_bsdf = 0.0f;
        vec3 fr = bsdf_eval_seen_pdf(b, wo_local, wi_local, ls->lights[li].hidden, mis ? &p_bsdf : NULL);
        if (visblack(fr)) continue;
        vec3 o = leave_origin(sc, s, ls_s.wi);
        ray_t shadow;
        float dist = INFINITY;
        if (isfinite(ls_s.dist)) {
            vec3 to = vsub(ls_s.p, o);
            dist = vlen(to);
            shadow = ray_make(o, vscale(to, 1.0f / dist));
            dist *= 1.0f - K_SHADOW_EPSILON;
        } else {
            shadow = ray_make(o, ls_s.wi);  /* a sun: occluded by anything */
        }
        if (!ls->lights[li].no_shadow) {  /* a light that casts no shadow needs no shadow ray */
            (*rays)++;
            if (lt->shadow_mask != LIGHT_LINK_ALL && sc->tri_link) {
                /* Shadow linking: only its blockers block it (transparency aside). */
                if (occluded_linked(sc, &shadow, dist, lt->shadow_mask)) continue;
            } else {
                vec3 tr;
                vstack_t through;
                if (!shadow_tr(sc, &shadow, dist, depth, transparent_bounce, depths, media_toward(sc, s, ls_s.wi, media, &through),
                               &tr))
                    continue;
                fr = vmul(fr, tr);
            }
        }
        float p_light = p_select * ls_s.pdf;
        float w = fabsf(wi_local.z) / p_light;
        if (mis) w *= power_heuristic((float)n * p_light, technique_pdf_of(sc, s, b, p_bsdf, ls_s.wi));
        vec3 c = vscale(vmul(fr, ls_s.li), w);
        sum = vadd(sum, c);
        if (kinds) split_by_kind(b, wo_local, wi_local, !(ls->lights[li].hidden & VIS_DIFFUSE), fr, c, kinds);
        if (groups && sc->light_group[li] != LIGHTGROUP_NONE)
            groups[sc->light_group[li]] = vadd(groups[sc->light_group[li]], c);
    }
    if (kinds)
        for (int k = 0; k < 3; k++) kinds[k] = vscale(kinds[k], 1.0f / (float)n);
    if (groups)
        for (int32_t g = 0; g < sc->lightgroup_count; g++) groups[g] = vscale(groups[g], 1.0f / (float)n);
    return vscale(sum, 1.0f / (float)n);
}

/* The weight of emission a BSDF ray found after a smooth bounce, given the
 * solid-angle pdf with which one shadow ray would have sampled the same
 * point (0 if none can): 1 where none could have, else with MIS the power
 * heuristic against the prev_shadow shadow rays of the vertex the ray left,
 * and 0 without it (the shadow rays counted it). Where no shadow ray could
 * have found the emission at all (after a delta bounce, from the camera, or
 * from a vertex without shadow rays) the callers count it in full without
 * asking, and without looking up p_shadow. */
static inline float bsdf_hit_weight(const scene_t *sc, float prev_pdf, float prev_shadow, float p_shadow) {
    if (p_shadow == 0.0f) return 1.0f;
    if (!sc->settings.use_mis) return 0.0f;
    return power_heuristic(prev_pdf, prev_shadow * p_shadow);
}

/* The shadow-ray pdf of the point a ray hit on an emissive triangle. */
static float triangle_light_pdf(const scene_t *sc, const ray_t *ray, const hit_t *hit) {
    /* Instanced meshes hold no light sources (the exporter flattens emissive
     * ones): their emission, if any, is found by BSDF rays alone. */
    int32_t li = sc->tri_light && hit->inst < 0 ? sc->tri_light[hit->prim] : -1;
    if (li < 0) return 0.0f;
    return (1.0f - sc->env_select) * light_select_prob(&sc->lights, ray->o, li) *
           light_triangle_pdf(&sc->lights.lights[li], ray->o, ray->d, hit->t);
}

typedef struct {
    vec3 beta;             /* throughput */
    int32_t recv;          /* receiver set of the surface the ray left, -1 for the camera's */
    float prev_pdf;        /* pdf of the BSDF sample that led here */
    int prev_delta;        /* it came from a delta lobe (or the camera) */
    int kind;              /* VIS_* bit of the ray: camera, diffuse, glossy or transmission */
    vec3 diffuse_share;    /* f_diffuse / f of the smooth scatter that led here, only in scenes
                              with lights some rays do not see (lamp_visible_share) */
    int transparent_bounce;/* transparent surfaces passed (Cycles' path transparent_bounce) */
    /* Scenes with volumes only: the volumes the ray is in, the volume
     * scatterings and volume boundaries passed (Cycles' volume_bounce,
     * volume_bounds_bounce). */
    vstack_t media;
    int volume_bounce, volume_bounds;
    int from_volume;       /* the ray left a scatter point in a volume */
    int diffuse_bounce, glossy_bounce, transmission_bounce; /* Cycles' path state counts of each kind
                              of scatter (path_state_next): the Light Path node's depths */
    int diffuse_transmit;  /* kind VIS_TRANSMISSION from the Translucent BSDF: a diffuse ray to the Light Path node */
    float prev_shadow;     /* the shadow rays of the vertex the ray left, for its MIS weights */
} path_state_t;

/* Point, sphere and spot lights: a scatter point on a ray through a medium
 * is also sampled toward them by equiangular sampling (volume_equiangular),
 * and the light samples of both techniques carry their direct light alone
 * (the phase function's rays that hit them count 0; light sampling covers
 * the whole light). */
static inline int light_equiangular(const light_t *l) {
    return l->type == LIGHT_POINT || l->type == LIGHT_SPHERE || l->type == LIGHT_POINT_SOFT;
}

static inline vec3 path_depths(const path_state_t *ps) {
    return v3((float)ps->diffuse_bounce, (float)ps->glossy_bounce, (float)ps->transmission_bounce);
}

/* The Light Path node's view of the path at a vertex after `depth` bounces,
 * reached at distance t along the ray (Cycles' path flags and state there):
 * its ray's kind, the depth, singular after a delta bounce (the camera's
 * ray is not singular), the per-kind and transparent bounces, the length. */
static inline lp_ray_t path_ray(const path_state_t *ps, int depth, float t) {
    int kind = ps->kind | (ps->diffuse_transmit ? SVM_RAY_DIFFUSE_TRANSMIT : 0);
    return lp_ray(v3((float)kind, (float)depth, ps->kind != VIS_CAMERA && ps->prev_delta ? 1.0f : 0.0f),
                  path_depths(ps), t, ps->transparent_bounce);
}

/* What of a lamp's light reaches the path when some kinds of ray do not
 * see the lamp: nothing for a camera ray it hides from, else the share of
 * the last scatter's f that went into the kinds that see it (Cycles'
 * light_visibility_correction: the throughput holds f of every lobe, the
 * lamp takes only its visible lobes'). Its shadow rays evaluate those lobes
 * alone (direct_light), so the two techniques estimate the same integral. */
static vec3 lamp_visible_share(uint32_t hidden, const path_state_t *ps) {
    if (ps->kind == VIS_CAMERA) return (hidden & VIS_CAMERA) ? v3(0, 0, 0) : v3(1, 1, 1);
    if (ps->prev_delta) return (hidden & (uint32_t)ps->kind) ? v3(0, 0, 0) : v3(1, 1, 1);
    vec3 share = v3(0, 0, 0);
    if (!(hidden & VIS_DIFFUSE)) share = ps->diffuse_share;
    if (!(hidden & VIS_GLOSSY)) share = vadd(share, vsub(v3(1, 1, 1), ps->diffuse_share));
    return share;
}

/* The weight of a BSDF ray's hit on emitter l past a smooth bounce (full:
 * where shadow rays could not sample it), or 0 where light linking keeps it
 * from the ray's receiver; a shadow-linked emitter's light past a smooth
 * bounce is the shadow rays' alone (they see through non-blockers, a BSDF
 * ray cannot), as direct_light weighs it. */
static inline int link_bsdf_usable(const light_t *l, const path_state_t *ps, int full) {
    return light_link_match(l->light_mask, ps->recv) && (full || l->shadow_mask == LIGHT_LINK_ALL);
}

/* Emission of the lights a ray crosses in [t_from, t_surface) (they are
 * transparent, as in Cycles), MIS-weighted like emitter hits. */
static vec3 lights_crossed(const scene_t *sc, const ray_t *ray, float t_from, float t_surface, const path_state_t *ps,
                           int full, const medium_t *med, int tracked, vec3 *groups) {
    const light_set_t *ls = &sc->lights;
    vec3 sum = v3(0, 0, 0);
    light_cross_t it;
    light_cross_begin(ls, ray->o, ray->d, t_surface, &it);
    for (int32_t li; (li = light_cross_next(ls, &it)) >= 0;) {
        float t, pdf;
        vec3 le;
        if (!link_bsdf_usable(&ls->lights[li], ps, full)) continue;
        if (ps->from_volume && !full && light_equiangular(&ls->lights[li])) continue;
        if (!light_intersect(&ls->lights[li], ray->o, ray->d, t_surface, &t, &le, &pdf) || t < t_from) continue;
        if (ls->lights[li].hidden) le = vmul(le, lamp_visible_share(ls->lights[li].hidden, ps));
        if (tracked) le = vmul(le, stack_transmittance(sc, &ps->media, ray, t_from, t));
        else if (med) le = vmul(le, medium_transmittance(med, t - t_from));  /* through the segment's medium */
        float w = full ? 1.0f : bsdf_hit_weight(sc, ps->prev_pdf, ps->prev_shadow, (1.0f - sc->env_select) * light_select_prob(ls, ray->o, li) * pdf);
        sum = vadd(sum, vscale(le, w));
        if (groups && sc->light_group[li] != LIGHTGROUP_NONE)
            groups[sc->light_group[li]] = vadd(groups[sc->light_group[li]], vscale(le, w));
    }
    return sum;
}

/* Cycles' denoising features stop at the first hit where more than a quarter
 * of the closures' sample weight is diffuse-like: specular roughness alpha
 * above 0.075 (kernel/film/denoising_passes.h), for a Phong or Blinn-Phong
 * lobe an exponent below that of roughness sqrt(0.075) (bsdf_glossy_exponent). */
#define FEATURE_SPECULAR_ROUGHNESS 0.27386127875258306

/* What the camera ray's path leaves in the film besides radiance. */
typedef struct {
    float transparent;     /* the camera path's throughput that met the world through a transparent film,
                              or a holdout: 1 - alpha */
    int hit;               /* the camera ray met a surface: depth and normal are set */
    float depth;           /* camera z-depth of that hit */
    vec3 normal;           /* its world-space shading normal */
    int features;          /* denoising features still to write (PATH_RAY_DENOISING_FEATURES) */
    vec3 feature_throughput, albedo, denoising_normal;
    /* The passes of aov_t beyond these, each only if its buffer is given. */
    const aov_t *aov;
    int light;             /* light passes wanted: light[] and pass_w are kept */
    vec3 light_c[LIGHT_PASSES];  /* this sample's contributions to them */
    vec3 pass_w[3];        /* diffuse, glossy, transmission share of the first bounce's throughput */
    float mist, ao;        /* this sample's 1 - mist, and its AO ray's visibility */
    vec3 position;
    int32_t object, material;  /* the hit's object row (-1: none) and material */
    float u, v;            /* its UV */
    /* The shadow catcher split (Cycles' integrator_split_shadow_catcher):
     * the scene of the catchers alone, NULL without catchers; whether this
     * sample split, the light the camera path had gathered before it (the
     * matte), the split path's light (the Shadow Catcher pass's), the world
     * behind the catcher, and the matte's transparency. */
    const scene_t *catcher_view;
    int split;
    vec3 matte, catcher, catcher_world;
    float matte_transparent;
    vec3 light_at_split[LIGHT_PASSES];  /* light_c then: Cycles writes no light pass past a catcher */
    vec3 *groups;          /* this sample's light by light group, NULL without groups */
    int32_t inst;          /* its instance, or -1 */
    float *aov_values;     /* the hit's varying shader AOVs (sc->aov_svm), NULL if none are wanted */
} first_hit_t;

/* Adds c, light of group g, to the sample's light groups. */
static inline void group_add(first_hit_t *fh, int32_t g, vec3 c) {
    if (g != LIGHTGROUP_NONE) fh->groups[g] = vadd(fh->groups[g], c);
}

/* Adds the throughput times each of a vertex's per-group light gathered in
 * tmp (zeroed after), to the sample's light groups. */
__attribute__((noinline, cold)) static void groups_take(const scene_t *sc, first_hit_t *fh, vec3 beta, vec3 *tmp) {
    for (int32_t g = 0; g < sc->lightgroup_count; g++) {
        fh->groups[g] = vadd(fh->groups[g], vmul(beta, tmp[g]));
        tmp[g] = v3(0, 0, 0);
    }
}

/* A contribution c that a ray found after `depth` bounces: seen from the
 * camera, it is Emission or Environment (`seen`); else split by the first
 * bounce's kind, direct for the first bounce's own ray, indirect beyond
 * (Cycles' film_write_emission_or_background_pass). */
__attribute__((noinline, cold)) static void pass_light(first_hit_t *fh, int depth, int seen, vec3 c) {
    if (depth == 0) {
        fh->light_c[seen] = vadd(fh->light_c[seen], c);
        return;
    }
    int off = depth == 1 ? 0 : 1;
    for (int k = 0; k < 3; k++)
        fh->light_c[PASS_DIFFUSE_DIRECT + 3 * k + off] = vadd(fh->light_c[PASS_DIFFUSE_DIRECT + 3 * k + off],
                                                               vmul(fh->pass_w[k], c));
}

/* The first bounce's kind shares of its throughput (Cycles'
 * bsdf_eval_pass_diffuse_weight / _glossy_weight at bounce 0): a delta
 * lobe's sample is its ray's kind; a smooth one is split as its f. */
__attribute__((noinline, cold)) static void first_bounce_kind(const bsdf_t *b, vec3 wo_local, vec3 wi_local, const path_state_t *ps, first_hit_t *fh) {
    for (int k = 0; k < 3; k++) fh->pass_w[k] = v3(0, 0, 0);
    if (ps->prev_delta) {
        fh->pass_w[ps->kind == VIS_TRANSMISSION ? 2 : ps->kind == VIS_DIFFUSE ? 0 : 1] = v3(1, 1, 1);
        return;
    }
    split_by_kind(b, wo_local, wi_local, 1, bsdf_eval(b, wo_local, wi_local), v3(1, 1, 1), fh->pass_w);
}

/* The first hit's colour passes (Cycles' surface_shader_diffuse, _glossy,
 * _transmission): the lobes' weights by kind, a glass lobe's split by its
 * Fresnel reflectance toward wo (Cycles' closure_albedo splits its glass
 * closures so). */
__attribute__((noinline, cold)) static void first_hit_colors(const bsdf_t *b, vec3 wo_local, vec3 beta,
                                                              first_hit_t *fh) {
    for (int i = 0; i < b->count; i++) {
        const lobe_t *l = &b->lobes[i];
        int slot = PASS_GLOSSY_COLOR;
        float F = 1.0f;
        if (lobe_is_diffuse(l->type)) slot = PASS_DIFFUSE_COLOR;  /* Cycles: Translucent is DiffCol */
        else if (l->type == LOBE_REFRACTION || l->type == LOBE_MICROFACET_REFRACTION) slot = PASS_TRANSMISSION_COLOR;
        else if (l->type == LOBE_DIELECTRIC || l->type == LOBE_MICROFACET_GLASS)
            F = fresnel_dielectric(fabsf(wo_local.z), b->entering ? l->ior : 1.0f / l->ior);
        vec3 c = vmul(beta, l->color);  /* beta: past transparent surfaces, what they let through */
        fh->light_c[slot] = vadd(fh->light_c[slot], vscale(c, F));
        if (F < 1.0f)
            fh->light_c[PASS_TRANSMISSION_COLOR] = vadd(fh->light_c[PASS_TRANSMISSION_COLOR], vscale(c, 1.0f - F));
    }
}

/* Camera z-depth: distance along the view axis, a panorama's distance
 * (Cycles' camera_z_depth). */
static float camera_z_depth(const camera_t *cam, vec3 p) {
    const float *m = cam->m;
    vec3 d = vsub(p, v3(m[3], m[7], m[11]));
    if (cam->type == CAMERA_PANORAMA) return vlen(d);
    return -(d.x * m[2] + d.y * m[6] + d.z * m[10]);
}

/* Cycles' film_write_denoising_features_surface with Kajiya's lobes: every
 * lobe shares the shading normal; diffuse-like lobes (Lambert, Phong and
 * Blinn-Phong rougher than the threshold, microfacet lobes of alpha above
 * 0.075) give the albedo, the others' colour
 * carries the features on to the next hit. */
static void denoising_features(const camera_t *cam, const bsdf_t *b, vec3 ns, first_hit_t *fh) {
    /* A transparent weight is specular-like: the features go on through it. */
    float sum_weight = vavg(b->transparent), sum_nonspecular = 0.0f;
    vec3 diffuse = v3(0, 0, 0), specular = b->transparent;
    for (int i = 0; i < b->count; i++) {
        const lobe_t *l = &b->lobes[i];
        float w = (l->color.x + l->color.y + l->color.z) / 3.0f;
        sum_weight += w;
        int diffuse_like = lobe_is_diffuse(l->type) || l->type == LOBE_SHEEN || l->type == LOBE_VELVET ||
                           ((l->type == LOBE_PHONG || l->type == LOBE_BLINN) &&
                            l->exponent < bsdf_glossy_exponent(l->type, FEATURE_SPECULAR_ROUGHNESS)) ||
                           (lobe_is_microfacet(l->type) && l->alpha > 0.075f);
        if (diffuse_like) { diffuse = vadd(diffuse, l->color); sum_nonspecular += w; }
        else specular = vadd(specular, l->color);
    }
    if (sum_weight == 0.0f || sum_nonspecular * 4.0f > sum_weight) {
        vec3 n = sum_weight > 0.0f ? ns : v3(0, 0, 0);
        const float *m = cam->m;
        fh->denoising_normal = v3(n.x * m[0] + n.y * m[4] + n.z * m[8], n.x * m[1] + n.y * m[5] + n.z * m[9],
                                  -(n.x * m[2] + n.y * m[6] + n.z * m[10]));
        fh->albedo = vadd(fh->albedo, vmul(fh->feature_throughput, diffuse));
        fh->features = 0;
    } else {
        fh->feature_throughput = vmul(fh->feature_throughput, specular);
    }
}

/* Cycles' mist (film_write_data_passes): the camera distance (along the
 * view axis for an orthographic camera) mapped into [0, 1] by start and
 * depth, then through the falloff; the pass accumulates 1 - mist. */
__attribute__((noinline, cold)) static float mist_complement(const camera_t *cam, const aov_t *aov, vec3 p) {
    const float *m = cam->m;
    vec3 d = vsub(p, v3(m[3], m[7], m[11]));
    float dist = cam->type == CAMERA_ORTHOGRAPHIC ? fabsf(d.x * m[2] + d.y * m[6] + d.z * m[10]) : vlen(d);
    float x = kfmin(kfmax((dist - aov->mist_start) * aov->mist_inv_depth, 0.0f), 1.0f);
    if (aov->mist_falloff == 2.0f) x *= x;
    else if (aov->mist_falloff == 0.5f) x = sqrtf(x);
    else if (aov->mist_falloff != 1.0f) x = powf(x, aov->mist_falloff);
    return 1.0f - x;
}

/* Cycles' AO pass (integrate_surface_ao): one cosine-distributed ray about
 * the shading normal, of the world's AO distance; 1 if it leaves unoccluded,
 * 0 if blocked or below the geometric surface. Its two numbers are padded
 * Sobol' dimensions past the shadow rays' (light_choice_1d), so the path's
 * own are untouched. */
__attribute__((noinline, cold)) static float ambient_occlusion(const scene_t *sc, const surface_t *s, const sampler_t *smp, float distance,
                               int64_t *rays) {
    float u1 = sampler_1d_uncached(smp, smp->index, 2 * PADDED_DIMS);
    float u2 = sampler_1d_uncached(smp, smp->index, 2 * PADDED_DIMS + 1);
    frame f = frame_from_normal(s->ns);
    vec3 wi = frame_to_world(&f, sample_cosine_hemisphere(u1, u2));
    if (!(vdot(wi, s->ng) > 0.0f)) return 0.0f;
    ray_t ray = ray_make(offset_ray_origin(s->p, s->p_error, s->ng, wi), wi);
    (*rays)++;
    return occluded(sc, &ray, distance) ? 0.0f : 1.0f;
}

/* Samples the continuation at surface s. Returns 0 if the path ends. With
 * caustic sampling the direction comes from the mixture (1 - q) BSDF + q
 * cones toward glass, and the weight divides by the mixture's pdf, the one
 * evaluated (so it stays unbiased); a delta lobe is reached only through the
 * BSDF share, hence its 1 / (1 - q). Inline in trace_from: once per vertex. */
__attribute__((always_inline)) static inline int scatter(const scene_t *sc, const surface_t *s, const bsdf_t *b,
                                                         const frame *f, vec3 wo_local, sampler_t *smp, int depth,
                                                         path_state_t *ps, ray_t *next) {
    bsdf_sample_t bs;
    float u1, u2;
    sampler_2d(smp, smp->index, bounce_dim(depth, DIM_BSDF), &u1, &u2);
    vec3 wi;
    int uc_cone = 0;
    if (caustics_at(sc, b, s)) {
        float q = sc->settings.caustic_fraction;
        float uc = sampler_1d(smp, smp->index, bounce_dim(depth, DIM_CAUSTIC));
        if (uc < q) {
            uc_cone = 1;
            float ut = sampler_1d(smp, smp->index, bounce_dim(depth, DIM_CAUSTIC_TARGET));
            if (!caustic_sample(sc, s->p, ut, u1, u2, &wi)) return 0;
            bs.wi = frame_to_local(f, wi);
            bs.delta = 0;
            bs.transmitted = 0;
            bs.pdf = technique_pdf(sc, s, b, wo_local, bs.wi, wi);
            if (!(bs.pdf > 0.0f) || bs.wi.z <= 0.0f) return 0;
            bs.f = bsdf_eval_split(b, wo_local, bs.wi, &bs.f_diffuse);
            bs.weight = vscale(bs.f, bs.wi.z / bs.pdf);
        } else {
            if (!bsdf_sample(b, wo_local, u1, u2, &bs)) return 0;
            wi = frame_to_world(f, bs.wi);
            if (bs.delta) {
                bs.weight = vscale(bs.weight, 1.0f / (1.0f - q));
            } else {
                float p_mix = technique_pdf(sc, s, b, wo_local, bs.wi, wi);
                bs.weight = vscale(bs.weight, bs.pdf / p_mix);
                bs.pdf = p_mix;
            }
        }
    } else {
        if (!bsdf_sample(b, wo_local, u1, u2, &bs)) return 0;
        wi = frame_to_world(f, bs.wi);
    }
    /* The sampled side must agree with the geometric surface: a shading
     * normal must not let light through an opaque face, nor block glass. */
    float side = vdot(wi, s->ng);
    if (!(s->mat->flags & MAT_HAS_HAIR) && (!bs.transmitted ? side <= 0.0f : side >= 0.0f)) return 0;
    /* The ray's kind for ray visibility, as Cycles labels it: transmitted,
     * else diffuse (Lambert, the sheen, or aimed at glass), else glossy; the
     * Translucent BSDF (LABEL_TRANSMIT | LABEL_DIFFUSE) is transmission, the
     * velvet (LABEL_DIFFUSE, though a glossy closure for passes) diffuse. */
    ps->diffuse_transmit = bs.transmitted && !uc_cone && b->lobes[bs.lobe].type == LOBE_TRANSLUCENT;
    if (bs.transmitted) ps->kind = VIS_TRANSMISSION;
    else if (uc_cone || b->lobes[bs.lobe].type == LOBE_LAMBERT || b->lobes[bs.lobe].type == LOBE_SHEEN ||
             b->lobes[bs.lobe].type == LOBE_VELVET)
        ps->kind = VIS_DIFFUSE;
    else ps->kind = VIS_GLOSSY;
    /* Counted as Cycles' path_state_next counts them: a mirror is glossy, any transmission transmission. */
    if (ps->kind == VIS_TRANSMISSION) ps->transmission_bounce++;
    else if (ps->kind == VIS_DIFFUSE) ps->diffuse_bounce++;
    else ps->glossy_bounce++;
    ps->beta = vmul(ps->beta, bs.weight);
    ps->prev_pdf = bs.pdf;
    ps->prev_shadow = (float)shadow_rays_at(sc, depth);
    ps->prev_delta = bs.delta;
    ps->from_volume = 0;
    /* Only where some light is hidden from diffuse or glossy rays: else
     * lamp_visible_share's sum of the two shares is 1 whatever the share
     * (d + (1 - d) rounds to 1 for d in [0, 2]). */
    if ((sc->lights.hidden_kinds & (VIS_DIFFUSE | VIS_GLOSSY)) && !bs.delta) {
        vec3 fd = bs.f_diffuse, ft = bs.f;  /* bsdf_eval_kinds(.., 1, 0) and bsdf_eval at bs.wi */
        ps->diffuse_share = v3(ft.x > 0.0f ? fd.x / ft.x : 0.0f, ft.y > 0.0f ? fd.y / ft.y : 0.0f,
                               ft.z > 0.0f ? fd.z / ft.z : 0.0f);
    }
    if (visblack(ps->beta) || !visfinite(ps->beta)) return 0;
    if (bs.transmitted && sc->volumes.count)  /* through the surface: into or out of its volume */
        vstack_cross(&ps->media, volume_of_material(&sc->volumes, (int32_t)(s->mat - sc->materials)), s->entering);
    *next = ray_make(leave_origin(sc, s, wi), wi);
    return 1;
}

/* The first hit's data passes: depth, the shading normal as Cycles' Normal
 * pass (bumped), and those of aov_t that are wanted. */
static void first_hit_data(const scene_t *sc, const surface_t *s, const hit_t *hit, vec3 wo, sampler_t *smp,
                           int64_t *rays, first_hit_t *fh) {
    fh->hit = 1;
    fh->depth = camera_z_depth(&sc->camera, s->p);
    fh->normal = s->ns;
    const aov_t *aov = fh->aov;
    if (aov) {
        if (aov->mist) fh->mist = mist_complement(&sc->camera, aov, s->p);
        if (aov->ao) fh->ao = ambient_occlusion(sc, s, smp, aov->ao_distance, rays);
        fh->position = s->p;
        fh->object = scene_hit_object(sc, hit);
        fh->material = scene_hit_material(sc, hit);
        fh->u = s->u;
        fh->v = s->v;
        fh->inst = hit->inst;
        int32_t at = fh->aov_values ? svm_program_of(&sc->aov_svm, fh->material) : -1;
        if (at >= 0) {
            /* Varying AOV Outputs, at the surface the camera sees first, as Cycles' svm_node_aov_check. */
            surface_t under = *s;  /* a BSDF's bumped normal is not the surface's (Cycles' sd->N) */
            if (s->bump) under.ns = s->ns_mesh;
            svm_hit_t h;
            svm_hit_at(sc, &under, wo, lp_ray(v3((float)VIS_CAMERA, 0.0f, 0.0f), v3(0, 0, 0), hit->t, 0),
                       sc->aov_svm.code[at + SVM_HEADER_FLAGS], &h);
            svm_run_aov(sc->aov_svm.code + at, &h, sc->textures, sc->texture_count, fh->aov_values, sc->aov_floats);
        }
    }
}

/* Cycles' transparent bounce (bsdf_transparent, path_state_next with
 * LABEL_TRANSPARENT): the path goes straight on through a surface of
 * transparent weight T with probability avg(T) / max(1, avg(T) + the lobes'
 * sample weights, bsdf_sample_weight), which is 1 - alpha for Principled
 * Alpha, weighted T / p; else
 * it scatters off the lobes, weighted 1 / (1 - p). The lobes' direct light
 * was taken already, in full. Returns 1 to pass, 0 to scatter, -1 if the
 * surface has no lobe to scatter off. The first choice at a depth draws a
 * padded Sobol' dimension of its own (the pixel's alpha is stratified),
 * further ones at the same depth the PCG stream. */
static int transparent_choose(const bsdf_t *b, vec3 wo_local, sampler_t *smp, int depth, int passes,
                              path_state_t *ps) {
    float t = vavg(b->transparent), lobes = bsdf_sample_weight(b, wo_local);
    float p = t / kfmax(1.0f, t + lobes);
    float u = passes == 0 && depth < PADDED_BOUNCES ? sampler_1d_uncached(smp, smp->index, 2 * PADDED_DIMS + (uint32_t)depth)
                                                   : rng_next(&smp->rng);
    if (u < p) {
        ps->beta = vmul(ps->beta, vscale(b->transparent, 1.0f / p));
        return 1;
    }
    if (!(lobes > 0.0f)) return -1;
    ps->beta = vscale(ps->beta, 1.0f / (1.0f - p));
    return 0;
}

/* The ray goes on past surface s along its direction: kind, MIS state and
 * depth as they were, one more transparent bounce. */
static void transparent_continue(const scene_t *sc, const surface_t *s, const ray_t *ray, ray_t *seg, float *t0,
                                 path_state_t *ps, int *passes) {
    if (sc->volumes.count)
        vstack_cross(&ps->media, volume_of_material(&sc->volumes, (int32_t)(s->mat - sc->materials)), s->entering);
    vec3 o = offset_ray_origin(s->p, s->p_error, s->ng, ray->d);
    *seg = ray_make(o, ray->d);
    *t0 = vdot(vsub(o, ray->o), ray->d);
    ps->transparent_bounce++;
    (*passes)++;
}

/* ---- participating media: scattering in them ---- */

/* The ray passes a volume boundary at hit: into its volume through the
 * front face, out of it through the back. */
static void volume_boundary_continue(const scene_t *sc, const hit_t *hit, const ray_t *ray, ray_t *seg, float *t0,
                                     path_state_t *ps) {
    vec3 p, p_error, ng;
    hit_point(sc, hit, &p, &p_error, &ng);
    vstack_cross(&ps->media, volume_of_material(&sc->volumes, scene_hit_material(sc, hit)), vdot(ng, ray->d) < 0.0f);
    vec3 o = offset_ray_origin(p, p_error, ng, ray->d);
    *seg = ray_make(o, ray->d);
    *t0 = vdot(vsub(o, ray->o), ray->d);
}

/* Direct light at a scatter point p of medium m, light travelling along d
 * before it (Cycles' integrate_volume_direct_light): n shadow rays as
 * direct_light, the phase function in place of the BSDF (no cosine), the
 * media's transmittance along them, MIS against the phase function's
 * sample. Volume scatter rays see what diffuse rays see (Cycles'
 * path_state_ray_visibility). */
/* A segment's distance sampling as volume_equiangular weighs against it:
 * where the segment starts, its length, and the sampler's channel shares. */
typedef struct {
    vec3 x0;
    float length;
    float w[3];
    int tracked;           /* a heterogeneous medium's tracking: no equiangular sample was drawn */
} segment_mis_t;

/* The density volume_equiangular gives a point t along the segment lit by
 * light li: the light's selection at the segment's start times the
 * equiangular pdf toward it (0 where it cannot sample it). */
static float equiangular_density(const scene_t *sc, const segment_mis_t *seg, vec3 d, int32_t li, float t) {
    equiangular_t e;
    if (!equiangular_setup(seg->x0, d, seg->length, sc->lights.lights[li].p, &e)) return 0.0f;
    return (1.0f - sc->env_select) * light_select_prob(&sc->lights, seg->x0, li) * equiangular_pdf(&e, t);
}

static vec3 volume_direct_light(const scene_t *sc, vec3 p, vec3 d, const medium_t *m, const vstack_t *media,
                                const segment_mis_t *seg, float t, sampler_t *smp, int depth, int transparent_bounce,
                                vec3 depths, int64_t *rays) {
    const light_set_t *ls = &sc->lights;
    vec3 sum = v3(0, 0, 0);
    int n = sc->settings.shadow_rays;
    float q_env = sc->env_select;
    if ((ls->count == 0 && q_env == 0.0f) || n <= 0) return sum;
    light_weights_t lw;
    light_weights(ls, p, &lw);
    for (int i = 0; i < n; i++) {
        uint64_t index = sampler_sub_index(smp->index, (uint32_t)n, (uint32_t)i);
        float u1, u2;
        sampler_2d(smp, index, bounce_dim(depth, DIM_LIGHT), &u1, &u2);
        float u_choice = u1;
        if (u_choice < q_env) {
            if (sc->settings.world_hidden & VIS_DIFFUSE) continue;
            vec3 wi;
            float pdf, phase_pdf;
            if (!world_sample(sc, p, remap_into(u_choice, 0.0f, q_env), u2, &wi, &pdf)) continue;
            vec3 f = medium_phase_eval(m, d, wi, &phase_pdf);
            if (visblack(f)) continue;
            ray_t shadow = ray_make(p, wi);
            (*rays)++;
            vec3 tr;
            if (!shadow_transmittance_media(sc, &shadow, INFINITY, depth, transparent_bounce, depths, media, &tr)) continue;
            float p_env = q_env * pdf, w = 1.0f / p_env;
            if (sc->settings.use_mis) w *= power_heuristic((float)n * p_env, phase_pdf);
            sum = vadd(sum, vscale(vmul(vmul(f, tr), environment_eval(&sc->env, wi)), w));
            continue;
        }
        float p_select, u_light = remap_into(u_choice, q_env, 1.0f - q_env);
        int li;
        if (light_set_reuses_u(ls)) {
            li = light_select(ls, &lw, u_light, NULL, &p_select, &u1);
        } else {
            float unused;
            u1 = u_light;
            li = light_select(ls, &lw, light_choice_1d(smp, index, depth), &smp->rng, &p_select, &unused);
        }
        if (li < 0 || !(p_select > 0.0f)) continue;
        p_select *= 1.0f - q_env;
        const light_t *lt = &ls->lights[li];
        if (!light_link_match(lt->light_mask, 0) || (lt->hidden & VIS_DIFFUSE)) continue;
        light_sample_t ls_s;
        if (!light_sample(lt, p, u1, u2, &ls_s)) continue;
        float phase_pdf;
        vec3 f = medium_phase_eval(m, d, ls_s.wi, &phase_pdf);
        if (visblack(f)) continue;
        ray_t shadow;
        float dist = INFINITY;
        if (isfinite(ls_s.dist)) {
            vec3 to = vsub(ls_s.p, p);
            dist = vlen(to);
            shadow = ray_make(p, vscale(to, 1.0f / dist));
            dist *= 1.0f - K_SHADOW_EPSILON;
        } else {
            shadow = ray_make(p, ls_s.wi);
        }
        (*rays)++;
        vec3 tr;
        if (lt->no_shadow) {  /* no occluders, but the media still attenuate */
            tr = stack_transmittance(sc, media, &shadow, 0.0f, dist);
        } else if (!shadow_transmittance_media(sc, &shadow, dist, depth, transparent_bounce, depths, media, &tr)) {
            continue;
        }
        float p_light = p_select * ls_s.pdf, w = 1.0f / p_light;
        if (light_equiangular(lt)) {
            /* Against the segment's equiangular sample (its pdf on the
             * light cancels): the distance's density is the free flight's. */
            if (!seg->tracked)
                w *= power_heuristic((float)n * medium_distance_pdf(m, seg->w, t) * p_select,
                                     equiangular_density(sc, seg, d, li, t));
        } else if (sc->settings.use_mis && !ls_s.delta && lt->shadow_mask == LIGHT_LINK_ALL) {
            w *= power_heuristic((float)n * p_light, phase_pdf);
        }
        sum = vadd(sum, vscale(vmul(vmul(f, tr), ls_s.li), w));
    }
    return vscale(sum, 1.0f / (float)n);
}

/* Equiangular sampling toward a point, sphere or spot light (Kulla and
 * Fajardo 2012; Cycles' shade_volume.h samples its direct light so): once
 * per segment where the path may scatter, a light chosen as a shadow ray
 * at the segment's start would choose it, a distance by equiangular
 * sampling toward its centre, a point on the light from there, weighed by
 * the power heuristic against the n light samples at the free-flight
 * point (volume_direct_light). Its numbers come from the PCG stream. */
static vec3 volume_equiangular(const scene_t *sc, const medium_t *m, const ray_t *ray, const segment_mis_t *seg,
                               const vstack_t *media, sampler_t *smp, int depth, int transparent_bounce,
                               vec3 depths, int64_t *rays) {
    const light_set_t *ls = &sc->lights;
    float q_env = sc->env_select, u = rng_next(&smp->rng);
    if (ls->count == 0 || u < q_env) return v3(0, 0, 0);
    light_weights_t lw;
    light_weights(ls, seg->x0, &lw);
    float p_select, u1 = rng_next(&smp->rng), u2 = rng_next(&smp->rng), unused;
    int32_t li = light_select(ls, &lw, remap_into(u, q_env, 1.0f - q_env), &smp->rng, &p_select, &unused);
    if (li < 0 || !(p_select > 0.0f)) return v3(0, 0, 0);
    const light_t *lt = &ls->lights[li];
    if (!light_equiangular(lt) || !light_link_match(lt->light_mask, 0) || (lt->hidden & VIS_DIFFUSE))
        return v3(0, 0, 0);
    equiangular_t e;
    if (!equiangular_setup(seg->x0, ray->d, seg->length, lt->p, &e)) return v3(0, 0, 0);
    float pdf_t, t = equiangular_sample(&e, rng_next(&smp->rng), &pdf_t);
    if (!(t < seg->length) || !(pdf_t > 0.0f) || !isfinite(pdf_t)) return v3(0, 0, 0);
    vec3 p = vadd(seg->x0, vscale(ray->d, t));
    light_sample_t ls_s;
    if (!light_sample(lt, p, u1, u2, &ls_s)) return v3(0, 0, 0);
    float phase_pdf;
    vec3 f = medium_phase_eval(m, ray->d, ls_s.wi, &phase_pdf);
    if (visblack(f)) return v3(0, 0, 0);
    vec3 to = vsub(ls_s.p, p);
    float dist = vlen(to);
    if (!(dist > 0.0f)) return v3(0, 0, 0);
    ray_t shadow = ray_make(p, vscale(to, 1.0f / dist));
    dist *= 1.0f - K_SHADOW_EPSILON;
    (*rays)++;
    vec3 tr;
    if (lt->no_shadow) {
        tr = stack_transmittance(sc, media, &shadow, 0.0f, dist);
    } else if (!shadow_transmittance_media(sc, &shadow, dist, depth, transparent_bounce, depths, media, &tr)) {
        return v3(0, 0, 0);
    }
    p_select *= 1.0f - q_env;
    float p_b = p_select * pdf_t;
    float p_a = (float)sc->settings.shadow_rays * medium_distance_pdf(m, seg->w, t) * (1.0f - q_env) *
                light_select_prob(ls, p, li);
    float w = power_heuristic(p_b, p_a) / (p_b * ls_s.pdf);
    vec3 c = vscale(vmul(vmul(vmul(f, tr), ls_s.li), medium_transmittance(m, t)), w);
    return visfinite(c) ? c : v3(0, 0, 0);
}

/* A path scattering at p in medium med, t along the ray's segment seg: its
 * direct light added, the phase function's direction the new ray (1), or
 * -1 if the path ends. The scatter point takes the depth's light and BSDF
 * dimensions, as the surface vertex it stands for. */
static int volume_scatter(const scene_t *sc, const medium_t *med, vec3 p, ray_t *ray, const segment_mis_t *seg,
                          float t, int depth, path_state_t *ps, sampler_t *smp, int64_t *rays, vec3 *L) {
    if (sc->settings.shadow_rays > 0)
        *L = vadd(*L, vmul(ps->beta, volume_direct_light(sc, p, ray->d, med, &ps->media, seg, t, smp, depth,
                                                         ps->transparent_bounce, path_depths(ps), rays)));
    float u1, u2, pdf;
    sampler_2d(smp, smp->index, bounce_dim(depth, DIM_BSDF), &u1, &u2);
    vec3 wi, f_over_pdf;
    if (!medium_phase_sample(med, ray->d, u1, u2, &wi, &pdf, &f_over_pdf)) return -1;
    ps->beta = vmul(ps->beta, f_over_pdf);
    if (visblack(ps->beta) || !visfinite(ps->beta)) return -1;
    ps->prev_pdf = pdf;
    ps->prev_shadow = (float)sc->settings.shadow_rays;  /* a volume's vertex: volume_direct_light's n */
    ps->prev_delta = 0;
    ps->kind = VIS_DIFFUSE;
    ps->diffuse_transmit = 0;
    ps->diffuse_share = v3(1, 1, 1);
    ps->recv = 0;
    ps->from_volume = 1;
    ps->volume_bounce++;
    *ray = ray_make(p, wi);
    return 1;
}

/* The segment of `length` from t0 along ray through medium med (Cycles'
 * volume_integrate for a homogeneous medium). Where the path may still
 * scatter (the medium scatters, and neither Max Bounces nor Volume Bounces
 * is used up), a free-flight distance is sampled: past the segment the
 * throughput takes T / P(pass) and 0 is returned (the surface or world at
 * its end is shaded); short of it the point scatters: its direct light is
 * added, the phase function's direction becomes the ray and 1 is returned.
 * Otherwise the throughput takes the transmittance. -1: the path ends. The
 * distance draws the path's PCG stream (a segment may be one of several at
 * a depth, past transparent surfaces); the scatter point takes the depth's
 * light and BSDF dimensions, as the surface vertex it stands for. */
static int volume_segment(const scene_t *sc, const medium_t *med, ray_t *ray, float t0, float length, int depth,
                          path_state_t *ps, sampler_t *smp, int64_t *rays, vec3 *L) {
    int may_scatter = !visblack(med->sigma_s) && ps->volume_bounce <= sc->settings.volume_max_bounces &&
                      depth <= sc->settings.max_bounces;
    if (!may_scatter) {
        ps->beta = vmul(ps->beta, medium_transmittance(med, length));
        return visblack(ps->beta) ? -1 : 0;
    }
    float t;
    vec3 weight;
    segment_mis_t seg = {vadd(ray->o, vscale(ray->d, t0)), length, {0, 0, 0}};
    medium_channel_weights(med, ps->beta, seg.w);
    if (sc->settings.shadow_rays > 0 && sc->lights.count > 0)
        *L = vadd(*L, vmul(ps->beta, volume_equiangular(sc, med, ray, &seg, &ps->media, smp, depth,
                                                        ps->transparent_bounce, path_depths(ps), rays)));
    float uc = rng_next(&smp->rng), ud = rng_next(&smp->rng);
    int scattered = medium_sample_distance(med, seg.w, uc, ud, length, &t, &weight);
    ps->beta = vmul(ps->beta, weight);
    if (visblack(ps->beta) || !visfinite(ps->beta)) return -1;
    if (!scattered) return 0;
    vec3 p = vadd(ray->o, vscale(ray->d, t0 + t));
    return volume_scatter(sc, med, p, ray, &seg, t, depth, ps, smp, rays, L);
}

/* volume_segment through a stack with a heterogeneous volume: tentative
 * collisions at the majorant mu (a scalar over the channels); at each the
 * medium's emission adds beta E / mu, then the point scatters with
 * probability P_s = |beta sigma_s| / (|beta sigma_s| + |beta sigma_n|)
 * (channel means, sigma_n = mu - sigma_t) weighed 1 / (mu P_s), or goes on
 * weighed sigma_n / (mu (1 - P_s)): spectral tracking (Kutz et al. 2017),
 * unbiased where the density exceeds the majorant (sigma_n < 0). Where the
 * path may not scatter, ratio tracking. Cycles' shade_volume.h tracks its
 * heterogeneous volumes against majorants the same way (null scattering).
 * Direct light at a scatter point is light sampling alone (no equiangular
 * sample: seg.tracked). Scattered light goes to *L, emission to *Le. */
static inline vec3 vabs3(vec3 a) { return v3(fabsf(a.x), fabsf(a.y), fabsf(a.z)); }
static inline float vmax3(vec3 a) { return fmaxf(a.x, fmaxf(a.y, a.z)); }

static int volume_segment_tracked(const scene_t *sc, ray_t *ray, float t0, float length, int depth, path_state_t *ps,
                                  sampler_t *smp, int64_t *rays, vec3 *L, vec3 *Le) {
    const volume_set_t *vs = &sc->volumes;
    int may_scatter = ps->volume_bounce <= sc->settings.volume_max_bounces && depth <= sc->settings.max_bounces;
    majorant_walk_t w;
    majorant_walk_init(vs, &ps->media, ray->o, ray->d, t0, t0 + length, &w);
    float a, b, mu, tau = -log1pf(-rng_next(&smp->rng)), beta0 = vmax3(vabs3(ps->beta));
    int n = 0;
    while (majorant_walk_next(&w, &a, &b, &mu)) {
        float ta = a;
        while (tau < mu * (b - ta)) {  /* a tentative collision in this interval */
            ta += tau / mu;
            if (++n > VOLUME_TRACKING_MAX) return -1;
            float t = ta - t0;
            vec3 p = vadd(ray->o, vscale(ray->d, ta));
            medium_t m;
            medium_at(vs, &ps->media, p, &m);
            if (!visblack(m.emission)) *Le = vadd(*Le, vmul(ps->beta, vscale(m.emission, 1.0f / mu)));
            vec3 sigma_n = vsub(v3(mu, mu, mu), m.sigma_t);
            float p_s = 0.0f;
            if (may_scatter && !visblack(m.sigma_s)) {
                float ws = vavg(vabs3(vmul(ps->beta, m.sigma_s))), wn = vavg(vabs3(vmul(ps->beta, sigma_n)));
                p_s = ws + wn > 0.0f ? ws / (ws + wn) : 0.0f;
            }
            if (p_s > 0.0f && rng_next(&smp->rng) < p_s) {
                ps->beta = vscale(ps->beta, 1.0f / (mu * p_s));
                if (!visfinite(ps->beta)) return -1;
                segment_mis_t seg = {vadd(ray->o, vscale(ray->d, t0)), length, {0, 0, 0}, 1};
                return volume_scatter(sc, &m, p, ray, &seg, t, depth, ps, smp, rays, L);
            }
            ps->beta = vmul(ps->beta, vscale(sigma_n, 1.0f / (mu * (1.0f - p_s))));
            if (visblack(ps->beta) || !visfinite(ps->beta)) return -1;
            /* Russian roulette once the throughput fell well below the segment's start. */
            float q = vmax3(vabs3(ps->beta)) / (VOLUME_RR_BELOW * beta0);
            if (q < 1.0f) {
                if (rng_next(&smp->rng) >= q) return -1;
                ps->beta = vscale(ps->beta, 1.0f / q);
            }
            tau = -log1pf(-rng_next(&smp->rng));
        }
        tau -= mu * (b - ta);
    }
    return 0;
}

/* Algorithm 3 of the thesis, iterative from a given depth: emission seen
 * directly or after a delta bounce, direct light at every vertex with a
 * smooth lobe, one BSDF-sampled continuation. Without MIS, emitters past a
 * smooth vertex are reached only by its shadow rays; with MIS, BSDF rays that
 * hit an emissive triangle add its emission with the complementary weight.
 * Either way nothing is counted twice. An image environment is shadow-ray
 * sampled and MIS-weighted the same way; a constant world is left to the
 * BSDF rays. The last vertex's continuation ray still gathers the world and
 * emitters, so max_bounces = 0 is all direct light. fh, given for the camera
 * ray's path only, receives its alpha and data passes. */
static vec3 trace_from(const scene_t *sc, ray_t ray, float tmax, int depth, path_state_t ps,
                       sampler_t *smp, int64_t *rays, first_hit_t *fh) {
    vec3 L = v3(0, 0, 0);
    int max_bounces = sc->settings.max_bounces;
    /* Past transparent surfaces the ray goes on from seg, t0 along ray: hits,
     * crossed lamps and their MIS pdfs stay measured from ray's origin, the
     * vertex whose shadow rays could have found them. passes counts the
     * surfaces passed at this depth. */
    ray_t seg = ray;
    float t0 = 0.0f;
    int passes = 0;
    /* A vertex's light by group, before the throughput: only with groups. */
    vec3 group_tmp[MAX_LIGHTGROUPS];
    vec3 *groups = NULL;
    if (fh && fh->groups) {
        groups = group_tmp;
        for (int32_t g = 0; g < sc->lightgroup_count; g++) groups[g] = v3(0, 0, 0);
    }
    for (;;) {
        hit_t hit;
        (*rays)++;
        /* A BSDF ray counts emission in full where no shadow ray could have
         * found it: after a delta bounce (or from the camera), or from a
         * vertex without shadow rays (BSDF sampling only). */
        int full = ps.prev_delta || ps.prev_shadow == 0.0f;
        int camera = ps.kind == VIS_CAMERA;
        int found = intersect_visible(sc, &seg, tmax - t0, ps.kind, &hit);
        if (found) hit.t += t0;
        if (found && hit.inst < 0 && (sc->materials[scene_hit_material(sc, &hit)].flags & MAT_HAS_TRANSMISSION))
            prefer_coincident_opaque(sc, &ray, ps.kind, &hit);
        /* The medium the segment runs through, its emission gathered whole. */
        medium_t med;
        int in_medium = sc->volumes.count && ps.media.n > 0 && medium_of(&sc->volumes, &ps.media, &med);
        int tracked = sc->volumes.count && ps.media.n > 0 && vstack_hetero(&sc->volumes, &ps.media);
        in_medium |= tracked;
        if (in_medium && !tracked) {
            vec3 c = vmul(ps.beta, medium_emission(&med, (found ? hit.t : tmax) - t0));
            L = vadd(L, c);
            if (fh && fh->light) pass_light(fh, depth, PASS_EMISSION, c);
        }
        /* A camera ray ends at the far clip (tmax), lamps behind it unseen, as in Cycles. */
        if (sc->lights.visible_count && !(found && sc->lights.suns_only_visible)) {
            vec3 c = vmul(ps.beta, lights_crossed(sc, &ray, t0, found ? hit.t : tmax, &ps, full, in_medium ? &med : NULL,
                                                  tracked, groups));
            if (groups) groups_take(sc, fh, ps.beta, groups);
            L = vadd(L, c);
            if (fh && fh->light) pass_light(fh, depth, PASS_EMISSION, c);
        }
        if (in_medium) {
            /* Light scattered at a volume vertex is found a bounce later, as a
             * surface's direct light; the light passes take it as Cycles'
             * do with its volume passes off (after a first surface bounce,
             * that bounce's kind; from a first vertex in a volume, none). */
            float len = (found ? hit.t : tmax) - t0;
            vec3 Ls = v3(0, 0, 0), Le = v3(0, 0, 0);
            int r = tracked ? volume_segment_tracked(sc, &ray, t0, len, depth, &ps, smp, rays, &Ls, &Le)
                            : volume_segment(sc, &med, &ray, t0, len, depth, &ps, smp, rays, &Ls);
            L = vadd(L, vadd(Ls, Le));
            if (fh && fh->light) {
                if (!visblack(Le)) pass_light(fh, depth, PASS_EMISSION, Le);
                if (!visblack(Ls)) pass_light(fh, depth + 1, 0, Ls);
            }
            if (r < 0) break;
            if (r > 0) {  /* scattered: the phase function's ray goes on from the scatter point */
                if (depth + 1 >= RR_START_BOUNCE) {
                    float q = RR_SCALE * sqrtf(kfmax(ps.beta.x, kfmax(ps.beta.y, ps.beta.z)));
                    if (q < 1.0f) {
                        if (sampler_1d(smp, smp->index, bounce_dim(depth, DIM_RR)) >= q) break;
                        ps.beta = vscale(ps.beta, 1.0f / q);
                    }
                }
                tmax = INFINITY;
                seg = ray;
                t0 = 0.0f;
                passes = 0;
                depth++;
                continue;
            }
        }
        if (!found) {
            /* A transparent film: the world still lights the scene, but the
             * camera sees through it (Cycles' PATH_RAY_TRANSPARENT_BACKGROUND),
             * by the throughput left after the transparent surfaces passed. */
            if (camera && sc->settings.film_transparent) {
                if (fh) fh->transparent += vavg(ps.beta);
                /* The Environment pass still holds the world (Cycles' film_write_background). */
                if (fh && fh->light && !(sc->settings.world_hidden & VIS_CAMERA))
                    fh->light_c[PASS_ENVIRONMENT] = vadd(fh->light_c[PASS_ENVIRONMENT],
                                                         vmul(ps.beta, environment_eval(&sc->env, ray.d)));
                break;
            }
            /* A world some kinds of ray do not see is black to them (Cycles'
             * background visibility), to the camera too, alpha still 1. */
            env_ray_t er = {ps.kind | (ps.diffuse_transmit ? SVM_RAY_DIFFUSE_TRANSMIT : 0), depth,
                            ps.kind != VIS_CAMERA && ps.prev_delta};
            vec3 le = (sc->settings.world_hidden & (uint32_t)ps.kind) ? v3(0, 0, 0) : environment_eval_ray(&sc->env, ray.d, er);
            /* Camera rays and those after a delta bounce count it in full:
             * no pdf to look up (atan2 and acos, for the sky's every pixel). */
            float w = full ? 1.0f : bsdf_hit_weight(sc, ps.prev_pdf, ps.prev_shadow, sc->env_select > 0.0f ? sc->env_select * world_pdf(sc, ray.o, ray.d) : 0.0f);
            vec3 c = vmul(ps.beta, vscale(le, w));
            L = vadd(L, c);
            if (fh && fh->light) pass_light(fh, depth, PASS_ENVIRONMENT, c);
            if (groups) group_add(fh, sc->world_group, c);
            if (fh && fh->features) fh->albedo = vadd(fh->albedo, vmul(fh->feature_throughput, le));
            /* The world the camera sees, for a catcher over it (Cycles' background pass). */
            if (camera && fh && fh->catcher_view) fh->catcher_world = vadd(fh->catcher_world, c);
            break;
        }
        if (camera && sc->tri_flags && hit.inst < 0 && (sc->tri_flags[hit.prim] & TRI_HOLDOUT)) {
            /* Cycles evaluates a holdout before emission and passes: a hole. */
            if (fh) fh->transparent += vavg(ps.beta);
            break;
        }
        if (sc->volumes.count && volume_is_boundary(&sc->volumes, scene_hit_material(sc, &hit))) {
            /* A volume's boundary without a surface shader: passed, not counted
             * as a transparent bounce (Cycles' path_state_volume_next). */
            if (++ps.volume_bounds > VOLUME_BOUNDS_MAX) break;
            volume_boundary_continue(sc, &hit, &ray, &seg, &t0, &ps);
            continue;
        }
        if (camera && fh && fh->catcher_view && !fh->split && (sc->tri_flags[hit.prim] & TRI_CATCHER) && hit.inst < 0) {
            /* The camera path meets a shadow catcher: it goes on as usual
             * (Combined), and a copy of it, random numbers included, goes on
             * in the scene of the catchers alone (the Shadow Catcher pass);
             * what the path gathered so far is the matte, and its throughput
             * here the matte's transparency (Cycles' film_write_shadow_catcher_bounce_data). */
            fh->split = 1;
            fh->matte = L;
            if (fh->light) memcpy(fh->light_at_split, fh->light_c, sizeof(fh->light_c));
            fh->matte_transparent = fh->transparent + vavg(ps.beta);
            if (!(sc->settings.world_hidden & VIS_CAMERA))
                fh->catcher_world = vadd(fh->catcher_world, vmul(ps.beta, environment_eval(&sc->env, ray.d)));
            sampler_t copy = *smp;
            fh->catcher = trace_from(fh->catcher_view, seg, tmax - t0, depth, ps, &copy, rays, NULL);
        }
        const material_t *mat = &sc->materials[scene_hit_material(sc, &hit)];
        /* A Holdout mixed with other shaders: its weight of the camera's view
         * is a hole, the rest shades by the other shaders' weights
         * (integrate_surface_holdout). */
        if (camera && fh && mat->holdout > 0.0f) fh->transparent += mat->holdout * vavg(ps.beta);
        int32_t tl = sc->tri_link && sc->tri_light && hit.inst < 0 ? sc->tri_light[hit.prim] : -1;
        if (!visblack(mat->emission) && (tl < 0 || link_bsdf_usable(&sc->lights.lights[tl], &ps, full))) {
            vec3 e = mat->emission;
            if (svm_emission_reg(&sc->svm, (int32_t)(mat - sc->materials)) >= 0) {
                surface_t se;
                surface_at(sc, &ray, &hit, &se);
                e = surface_emission(sc, &se, vneg(ray.d), path_ray(&ps, depth, hit.t));
            }
            float w = full ? 1.0f : bsdf_hit_weight(sc, ps.prev_pdf, ps.prev_shadow, triangle_light_pdf(sc, &ray, &hit));
            vec3 c = vmul(ps.beta, vscale(e, w));
            L = vadd(L, c);
            if (fh && fh->light) pass_light(fh, depth, PASS_EMISSION, c);
            if (groups && sc->tri_light && hit.inst < 0 && sc->tri_light[hit.prim] >= 0)
                group_add(fh, sc->light_group[sc->tri_light[hit.prim]], c);
            if (fh && fh->features) fh->albedo = vadd(fh->albedo, vmul(fh->feature_throughput, e));
        }
        /* The transparent bounce that reached the limit ends the path at the
         * next surface, after its emission (PATH_RAY_TERMINATE_ON_NEXT_SURFACE). */
        if (ps.transparent_bounce > 0 && ps.transparent_bounce >= sc->settings.transparent_max_bounces) break;
        if (depth > max_bounces || ps.volume_bounce > sc->settings.volume_max_bounces) {
            /* The last vertex's ray only gathers emission, through transparent
             * surfaces too (Cycles' PATH_RAY_TERMINATE_AFTER_TRANSPARENT),
             * weighted by their transparency. */
            if (!(mat->flags & MAT_HAS_TRANSPARENT)) break;
            surface_t s;
            surface_at(sc, &ray, &hit, &s);
            ps.beta = vmul(ps.beta, surface_transparency(sc, &s, vneg(ray.d), path_ray(&ps, depth, hit.t)));
            if (visblack(ps.beta)) break;
            transparent_continue(sc, &s, &ray, &seg, &t0, &ps, &passes);
            continue;
        }
        surface_t s;
        surface_at(sc, &ray, &hit, &s);
        s.o_front = offset_ray_origin(s.p, s.p_error, s.ng, s.ng);
        int32_t recv = link_receiver(sc, &hit);
        bsdf_t b;
        if (surface_plain(sc, &s)) bsdf_init(&b, s.mat, NULL, s.entering);
        else surface_bsdf(sc, &s, vneg(ray.d), path_ray(&ps, depth, hit.t), &b);
        /* The data passes take the first surface of the camera path that is
         * at least half opaque (Cycles' film_write_data_passes, its default
         * Alpha Threshold 0.5), or that the path does not pass through. */
        int data_here = fh && camera && !fh->hit;
        if (data_here && 1.0f - vavg(b.transparent) >= 0.5f) {
            first_hit_data(sc, &s, &hit, vneg(ray.d), smp, rays, fh);
            data_here = 0;
        }
        if (fh && fh->features) denoising_features(&sc->camera, &b, s.ns, fh);
        /* Shading normals as Cycles handles them: a material with a glossy,
         * mirror or glass lobe is shaded about the valid-reflection normal
         * (bsdf_valid_reflection_normal; Cycles gives its glossy and glass
         * closures maybe_ensure_valid_specular_reflection(N)), a Lambert-only
         * one about the interpolated normal itself, whose lobe ignores wo's
         * side (bsdf_diffuse_eval). Directions are then kept or rejected by
         * the geometric side: light from under ng in direct_light, sampled
         * directions in scatter (Cycles' bsdf_sample checks Ng the same way).
         * One frame serves all lobes, so a Lambert lobe mixed with a glossy
         * one uses the tilted normal, which differs only at grazing views. */
        vec3 shading_n = b.has_specular && !(s.mat->flags & MAT_HAS_HAIR)  /* a fibre's N is Ng */
                             ? bsdf_valid_reflection_normal(s.ng, vneg(ray.d), s.ns) : s.ns;
        frame f = (s.mat->flags & MAT_HAS_ANISOTROPIC) ? anisotropic_frame(sc, &s, shading_n, &b)
                                                      : frame_from_normal(shading_n);
        if (s.mat->flags & MAT_HAS_HAIR) hair_at(sc, &s, &f, vneg(ray.d), &b);
        if (s.bump) {  /* a bumped normal: the BSDF's terminator term needs the mesh's (bsdf.h) */
            b.bump = s.bump;
            b.bump_ns = frame_to_local(&f, s.ns_mesh);
        }
        if (b.own_normal) lobe_frames(sc, &s, &b, &f);
        vec3 wo_local = frame_to_local(&f, vneg(ray.d));
        bsdf_prepare(&b, wo_local);
        int first_passes = fh && fh->light && camera;  /* this is the first bounce: its kinds split */
        if (first_passes) first_hit_colors(&b, wo_local, ps.beta, fh);
        if (b.has_smooth) {
            vec3 kinds[3];
            if (first_passes) kinds[0] = kinds[1] = kinds[2] = v3(0, 0, 0);
            vec3 c = vmul(ps.beta, direct_light(sc, &s, &b, &f, wo_local, smp, depth, recv, ps.transparent_bounce, path_depths(&ps),
                                                   sc->volumes.count ? &ps.media : NULL, rays, first_passes ? kinds : NULL, groups));
            L = vadd(L, c);
            if (groups) groups_take(sc, fh, ps.beta, groups);
            if (first_passes) {
                for (int k = 0; k < 3; k++)
                    fh->light_c[PASS_DIFFUSE_DIRECT + 3 * k] = vadd(fh->light_c[PASS_DIFFUSE_DIRECT + 3 * k], vmul(ps.beta, kinds[k]));
            } else if (fh && fh->light) {
                pass_light(fh, depth + 1, 0, c);
            }
        }
        if (!visblack(b.transparent)) {
            int through = transparent_choose(&b, wo_local, smp, depth, passes, &ps);
            if (through > 0) {
                transparent_continue(sc, &s, &ray, &seg, &t0, &ps, &passes);
                continue;
            }
            if (data_here) first_hit_data(sc, &s, &hit, vneg(ray.d), smp, rays, fh);
            if (through < 0) break;
        } else if (data_here) {
            first_hit_data(sc, &s, &hit, vneg(ray.d), smp, rays, fh);
        }

        ps.recv = recv;  /* the receiver of what the next ray finds */
        int m = depth == 0 ? sc->settings.branch_rays : 1;
        if (m > 1) {
            /* Branching at the first hit: m continuations, each of weight 1/m;
             * the first carries the denoising features on. */
            for (int i = 0; i < m; i++) {
                path_state_t branch = ps;
                branch.beta = vscale(ps.beta, 1.0f / (float)m);
                /* Branch i is path index * m + i (its own PCG stream too),
                 * so the m branches are stratified like shadow rays. */
                sampler_t bsmp = *smp;
                bsmp.index = sampler_sub_index(smp->index, (uint32_t)m, (uint32_t)i);
                bsmp.rng.state = pcg_hash(smp->rng.state ^ pcg_hash((uint32_t)i + 1u));
                ray_t next;
                if (!scatter(sc, &s, &b, &f, wo_local, &bsmp, depth, &branch, &next)) continue;
                /* The light passes and groups follow every branch, the features the first. */
                first_hit_t *bfh = i == 0 ? fh : NULL;
                if (fh && (fh->light || fh->groups)) {
                    if (i > 0) fh->features = 0;
                    bfh = fh;
                    if (fh->light) first_bounce_kind(&b, wo_local, frame_to_local(&f, next.d), &branch, fh);
                }
                L = vadd(L, trace_from(sc, next, INFINITY, depth + 1, branch, &bsmp, rays, bfh));
            }
            break;
        }
        if (!scatter(sc, &s, &b, &f, wo_local, smp, depth, &ps, &ray)) break;
        if (first_passes) first_bounce_kind(&b, wo_local, frame_to_local(&f, ray.d), &ps, fh);
        if (depth + 1 >= RR_START_BOUNCE && !ps.prev_delta) {
            float q = RR_SCALE * sqrtf(kfmax(ps.beta.x, kfmax(ps.beta.y, ps.beta.z)));  /* finite */
            if (q < 1.0f) {
                if (sampler_1d(smp, smp->index, bounce_dim(depth, DIM_RR)) >= q) break;
                ps.beta = vscale(ps.beta, 1.0f / q);
            }
        }
        tmax = INFINITY;
        seg = ray;
        t0 = 0.0f;
        passes = 0;
        depth++;
    }
    return L;
}

/* A pixel's sums of the passes beyond depth, normal and the features. */
typedef struct {
    double light[LIGHT_PASSES][3];
    double mist, ao, uv[3];
    vec3 position;         /* the first sample's hit, relative to the scene's origin */
    int position_hit;
} pass_acc_t;

static inline float vcomp(vec3 v, int c) { return c == 0 ? v.x : c == 1 ? v.y : v.z; }
static inline int pass_is_color(int p) {
    return p == PASS_DIFFUSE_COLOR || p == PASS_GLOSSY_COLOR || p == PASS_TRANSMISSION_COLOR;
}

/* Adds weight to id's slot of one pixel's (id, weight) pairs (Cycles'
 * film_write_cryptomatte_slots): its own slot, else the first empty one
 * (id 0, which no hash is: its exponent is never 0), else the last. */
__attribute__((noinline, cold)) static void cryptomatte_add(float *slots, int n, float id, float weight) {
    for (int k = 0; k < n; k++) {
        if (slots[2 * k] == 0.0f) { slots[2 * k] = id; slots[2 * k + 1] = weight; return; }
        if (slots[2 * k] == id || k == n - 1) { slots[2 * k + 1] += weight; return; }
    }
}

/* The first hit's identities into the index passes (first sample), the
 * Cryptomatte slots and the UV sums (every sample). */
__attribute__((noinline, cold)) static void write_ids(const scene_t *sc, const aov_t *aov, const first_hit_t *fh,
                                                      int first, size_t pixel, double uv[3], double *aovs) {
    const float *obj = fh->hit && fh->object >= 0 ? sc->object_ids + OBJECT_ID_FLOATS * (size_t)fh->object : NULL;
    if (obj && obj[OBJECT_ID_HAS_UV] != 0.0f) {
        uv[0] += fh->u;
        uv[1] += fh->v;
        uv[2] += 1.0;
    }
    if (fh->hit && aov->aovs && sc->material_aovs) {
        const float *row = sc->material_aovs + (size_t)sc->aov_floats * (size_t)fh->material;
        for (int32_t c = 0; c < sc->aov_floats; c++) aovs[c] += row[c];
    }
    const float *mat = fh->hit && sc->material_ids ? sc->material_ids + MATERIAL_ID_FLOATS * (size_t)fh->material : NULL;
    if (first && aov->object_index) aov->object_index[pixel] = obj ? obj[OBJECT_ID_PASS] : 0.0f;
    if (first && aov->material_index) aov->material_index[pixel] = mat ? mat[MATERIAL_ID_PASS] : 0.0f;
    size_t at = (size_t)2 * aov->crypto_slots * pixel;
    if (obj && aov->crypto[0]) cryptomatte_add(aov->crypto[0] + at, aov->crypto_slots, obj[OBJECT_ID_CRYPTO], 1.0f);
    if (mat && aov->crypto[1]) cryptomatte_add(aov->crypto[1] + at, aov->crypto_slots, mat[MATERIAL_ID_CRYPTO], 1.0f);
    if (obj && aov->crypto[2]) cryptomatte_add(aov->crypto[2] + at, aov->crypto_slots, obj[OBJECT_ID_ASSET], 1.0f);
}

/* A sample's shadow catcher sums: the matte (the whole sample where it
 * did not split) and the split path's light and world, each clamped as a
 * sample is, finite or not counted. */
__attribute__((noinline, cold)) static void catcher_add(const scene_t *sc, const first_hit_t *fh, vec3 L, double *cat) {
    vec3 m = fh->split ? fh->matte : L, c = fh->catcher, w = fh->catcher_world;
    float limit = sc->settings.clamp;
    if (limit > 0.0f) {
        if (vmaxc(m) > limit) m = vscale(m, limit / vmaxc(m));
        if (vmaxc(c) > limit) c = vscale(c, limit / vmaxc(c));
    }
    if (!visfinite(m) || !visfinite(c) || !visfinite(w)) return;
    for (int k = 0; k < 3; k++) {
        cat[CATCHER_LIGHT + k] += vcomp(c, k);
        cat[CATCHER_MATTE + k] += vcomp(m, k);
        cat[CATCHER_WORLD + k] += vcomp(w, k);
    }
}

/* The first hit's screen-space motion for the Vector pass, as Cycles'
 * primitive_motion_vector: the point carried by its instance's motion to
 * the shutter's ends, each projected by the camera of that time. */
__attribute__((noinline, cold)) static void motion_vector_add(const scene_t *sc, const first_hit_t *fh, double acc[5]) {
    const camera_t *cam = &sc->camera;
    acc[4] += 1.0;
    /* With motion blur on Cycles writes no motion (a zero pass), as here. */
    if (cam->motion_blur) return;
    vec3 pre, post;
    instance_motion_ends(&sc->instances, fh->inst, fh->position, &pre, &post);
    float m0[12], m1[12];
    if (cam->motion_steps >= 2) {
        camera_motion_apply(cam, 0.0f, m0);
        camera_motion_apply(cam, 1.0f, m1);
    } else {
        memcpy(m0, cam->m, sizeof(m0));
        memcpy(m1, cam->m, sizeof(m1));
    }
    float cx, cy, ax, ay, bx, by;
    if (!camera_world_to_raster(cam, cam->m, fh->position, &cx, &cy) ||
        !camera_world_to_raster(cam, m0, pre, &ax, &ay) || !camera_world_to_raster(cam, m1, post, &bx, &by))
        return;
    acc[0] += ax - cx;
    acc[1] += ay - cy;
    acc[2] += cx - bx;
    acc[3] += cy - by;
}

tile_stats_t render_tile(const scene_t *sc, int x0, int y0, int w, int h,
                         int sample_start, int sample_count, float *out, float *m2,
                         const uint8_t *active, const aov_t *aov) {
    tile_stats_t st = {0, 0, 1};
    const camera_t *cam = &sc->camera;
    int want_features = aov && (aov->albedo || aov->denoising_normal);
    int want_light = 0;
    for (int k = 0; aov && k < LIGHT_PASSES; k++) want_light |= aov->light[k] != NULL;
    /* Coverage differs from 1 only with a transparent film or holdouts:
     * without them, and without passes, paths carry no first-hit record. */
    int want_first_hit = aov || sc->settings.film_transparent || sc->tri_flags || sc->any_holdout;
    int want_ids = aov && (aov->object_index || aov->material_index || aov->crypto[0] || aov->crypto[1] ||
                           aov->crypto[2] || aov->uv || aov->aovs);
    int aov_floats = aov && aov->aovs ? sc->aov_floats : 0;
    int want_varying_aovs = aov_floats > 0 && sc->aov_svm.count > 0;
    int ngroups = aov && aov->lightgroups && sc->light_group ? sc->lightgroup_count : 0;
    vec3 sample_groups[MAX_LIGHTGROUPS];
    /* The scene of the catchers alone: this one with every other surface
     * passed through by its rays (hit_visible). A catcher buffer is filled
     * in a scene without catchers too (the matte is then the whole sample). */
    int want_catcher = aov && aov->catcher;
    scene_t view;
    const scene_t *catcher_view = NULL;
    if (want_catcher && sc->any_catcher) {
        memcpy(&view, sc, sizeof(view));  /* not assigned: its cancel flag is atomic, and unused */
        view.catcher_view = 1;
        view.vis_filtered = 1;
        catcher_view = &view;
    }
    /* Motion blur (motion.h): every path sees the scene at its own shutter
     * time, so the tile renders a copy whose moving instances and camera
     * are set to that time before each path; the rest is shared. */
    scene_t *msc = NULL;
    int moving = cam->motion_blur &&
                 (sc->instances.motion_count > 0 || sc->instances.deforming > 0 || cam->motion_steps >= 2);
    if (moving) {
        msc = malloc(sizeof(scene_t));
        instance_t *ins = sc->instances.count ? malloc(sizeof(instance_t) * (size_t)sc->instances.count) : NULL;
        if (!msc || (sc->instances.count && !ins)) {
            free(msc); free(ins);
            st.completed = 0;  /* out of memory: the caller sees an unfinished tile */
            return st;
        }
        *msc = *sc;
        if (ins) memcpy(ins, sc->instances.instances, sizeof(instance_t) * (size_t)sc->instances.count);
        msc->instances.instances = ins;
    }
    for (int j = 0; j < h && st.completed; j++) {
        for (int i = 0; i < w; i++) {
            int px = x0 + i, py = y0 + j;
            size_t pixel = (size_t)j * w + i;
            if (active && !active[pixel]) continue;
            double acc[3] = {0, 0, 0}, acc2 = 0.0, acc_alpha = 0.0;
            double acc_n[3] = {0, 0, 0}, acc_a[3] = {0, 0, 0}, acc_dn[3] = {0, 0, 0};
            float depth = 0.0f;
            pass_acc_t pa;
            if (aov) pa = (pass_acc_t){{{0}}};
            double cat[CATCHER_FLOATS] = {0};
            double gacc[3 * MAX_LIGHTGROUPS];
            for (int c = 0; c < 3 * ngroups; c++) gacc[c] = 0.0;
            double aov_acc[AOV_MAX_FLOATS];
            for (int c = 0; c < aov_floats; c++) aov_acc[c] = 0.0;
            double vec_acc[5] = {0, 0, 0, 0, 0};
            float aov_sample[AOV_MAX_FLOATS];  /* a sample's varying AOVs (first_hit_t.aov_values) */
            uint32_t pixel_seed = sobol_pixel_seed(sc->settings.seed, (uint32_t)px, (uint32_t)py);
            uint32_t dim_hash[SOBOL_DIMS] = {0};  /* the pixel's dimension hashes, for all its samples */
            for (int k = 0; k < sample_count; k++) {
                /* Polled per sample so Esc stops a render within one path. */
                if (atomic_load_explicit(&sc->cancel, memory_order_relaxed)) { st.completed = 0; break; }
                uint32_t sample = (uint32_t)(sample_start + k);
                sampler_t smp = {pixel_seed, sample, SOBOL_DIMS,
                                 rng_for_sample(sc->settings.seed, (uint32_t)px, (uint32_t)py, sample), dim_hash};
                /* Box pixel filter of width 1: a uniform point in the pixel. */
                float fx, fy, lu = 0.0f, lv = 0.0f;
                sampler_2d(&smp, sample, DIM_FILM, &fx, &fy);
                /* A pinhole reads no lens point (camera_ray), so it skips
                 * the pair; the dimension stays reserved, so the other
                 * dimensions do not move. */
                if (cam->aperture > 0.0f) sampler_2d(&smp, sample, DIM_LENS, &lu, &lv);
                fx += (float)px;
                fy += (float)py;
                const scene_t *psc = sc;
                if (moving) {
                    float time = camera_shutter_time(cam, sampler_1d_uncached(&smp, sample, DIM_TIME));
                    instance_motion_apply(&sc->instances, msc->instances.instances, time);
                    msc->instances.time = time;
                    if (cam->motion_steps >= 2) camera_motion_apply(cam, time, msc->camera.m);
                    psc = msc;
                }
                float tmax;
                ray_t ray = camera_ray(&psc->camera, fx, fy, lu, lv, &tmax);
                if (!(tmax > 0.0f)) {
                    /* Outside a fisheye's circle: black and opaque, as Cycles
                     * (its sample writes nothing, not even transparency). */
                    acc_alpha += 1.0;
                    continue;
                }
                path_state_t ps = {v3(1, 1, 1), -1, 0.0f, 1, VIS_CAMERA, v3(0, 0, 0)};
                if (sc->volumes.count) ps.media = sc->camera_media;
                first_hit_t fh;
                if (want_first_hit) {
                    fh = (first_hit_t){0};
                    fh.features = want_features;
                    fh.feature_throughput = v3(1, 1, 1);
                    fh.aov = aov;
                    fh.light = want_light;
                    fh.catcher_view = catcher_view;
                    if (want_varying_aovs) {
                        fh.aov_values = aov_sample;
                        for (int c = 0; c < aov_floats; c++) aov_sample[c] = 0.0f;
                    }
                    if (ngroups) {
                        fh.groups = sample_groups;
                        for (int g = 0; g < ngroups; g++) sample_groups[g] = v3(0, 0, 0);
                    }
                }
                vec3 L = trace_from(psc, ray, tmax, 0, ps, &smp, &st.rays, want_first_hit ? &fh : NULL);
                /* Coverage and data passes do not depend on the radiance: a
                 * discarded non-finite sample still counts in them. */
                acc_alpha += want_first_hit ? 1.0f - fh.transparent : 1.0f;
                if (aov) {
                    if (k == 0 && fh.hit) depth = fh.depth;
                    if (fh.hit) { acc_n[0] += fh.normal.x; acc_n[1] += fh.normal.y; acc_n[2] += fh.normal.z; }
                    if (visfinite(fh.albedo)) { acc_a[0] += fh.albedo.x; acc_a[1] += fh.albedo.y; acc_a[2] += fh.albedo.z; }
                    acc_dn[0] += fh.denoising_normal.x; acc_dn[1] += fh.denoising_normal.y;
                    acc_dn[2] += fh.denoising_normal.z;
                    if (k == 0 && fh.hit) { pa.position = fh.position; pa.position_hit = 1; }
                    if (fh.hit) {
                        pa.mist += fh.mist;
                        pa.ao += fh.ao;
                    }
                    if (want_ids) write_ids(sc, aov, &fh, k == 0, pixel, pa.uv, aov_acc);
                    if (aov->vector && fh.hit) motion_vector_add(sc, &fh, vec_acc);
                    if (want_varying_aovs)
                        for (int c = 0; c < aov_floats; c++) aov_acc[c] += aov_sample[c];
                    /* The colour passes are data: kept for a dropped sample too. */
                    for (int p = PASS_DIFFUSE_COLOR; want_light && p < LIGHT_PASSES; p += 3)
                        for (int c = 0; c < 3; c++) pa.light[p][c] += vcomp(fh.light_c[p], c);
                }
                if (want_catcher) {
                    cat[CATCHER_TRANSPARENT] += fh.split ? fh.matte_transparent : fh.transparent;
                    cat[CATCHER_SPLIT] += fh.split;
                }
                if (!visfinite(L)) { st.nonfinite++; continue; }
                if (want_catcher) catcher_add(sc, &fh, L, cat);
                float scale = 1.0f;
                if (sc->settings.clamp > 0.0f && vmaxc(L) > sc->settings.clamp) {
                    scale = sc->settings.clamp / vmaxc(L);
                    L = vscale(L, scale);
                }
                /* The light passes take the sample's clamp, so they still sum to it. */
                for (int p = 0; want_light && p < LIGHT_PASSES; p++)
                    if (!pass_is_color(p)) {
                        vec3 lc = fh.split ? fh.light_at_split[p] : fh.light_c[p];
                        for (int c = 0; c < 3; c++) pa.light[p][c] += (double)(vcomp(lc, c) * scale);
                    }
                for (int g = 0; g < ngroups; g++)
                    for (int c = 0; c < 3; c++) gacc[3 * g + c] += (double)(vcomp(sample_groups[g], c) * scale);
                acc[0] += L.x; acc[1] += L.y; acc[2] += L.z;
                double lum = vluminance(L);
                acc2 += lum * lum;
            }
            if (!st.completed) break;
            float inv = sample_count > 0 ? 1.0f / (float)sample_count : 0.0f;
            float *o = out + 4 * pixel;
            o[0] = (float)(acc[0] * inv);
            o[1] = (float)(acc[1] * inv);
            o[2] = (float)(acc[2] * inv);
            o[3] = (float)(acc_alpha * inv);
            if (m2) m2[pixel] = (float)(acc2 * inv);
            if (aov) {
                if (aov->depth) aov->depth[pixel] = depth;
                for (int c = 0; c < 3; c++) {
                    if (aov->normal) aov->normal[3 * pixel + c] = (float)(acc_n[c] * inv);
                    if (aov->albedo) aov->albedo[3 * pixel + c] = (float)(acc_a[c] * inv);
                    if (aov->denoising_normal) aov->denoising_normal[3 * pixel + c] = (float)(acc_dn[c] * inv);
                    if (aov->uv) aov->uv[3 * pixel + c] = (float)(pa.uv[c] * inv);
                    if (aov->position)
                        aov->position[3 * pixel + c] = pa.position_hit ? (float)(vcomp(pa.position, c) + sc->origin[c]) : 0.0f;
                    for (int p = 0; p < LIGHT_PASSES; p++)
                        if (aov->light[p]) aov->light[p][3 * pixel + c] = (float)(pa.light[p][c] * inv);
                }
                for (int c = 0; c < aov_floats; c++) aov->aovs[(size_t)aov_floats * pixel + c] = (float)(aov_acc[c] * inv);
                if (aov->mist) aov->mist[pixel] = (float)(pa.mist * inv);
                if (aov->ao) aov->ao[pixel] = (float)(pa.ao * inv);
                for (int c = 0; c < 3 * ngroups; c++)
                    aov->lightgroups[(size_t)3 * ngroups * pixel + c] = (float)(gacc[c] * inv);
                if (want_catcher)
                    for (int c = 0; c < CATCHER_FLOATS; c++) aov->catcher[CATCHER_FLOATS * pixel + c] = (float)(cat[c] * inv);
                for (int c = 0; aov->vector && c < 5; c++) aov->vector[5 * pixel + c] = (float)(vec_acc[c] * inv);
            }
        }
    }
    if (msc) {
        free(msc->instances.instances);
        free(msc);
    }
    return st;
}
