/* Instancing: bottom-level meshes built by bvh_build, a top-level BVH over
 * instances, and the transforms between them with their error bounds. */
#include "instance.h"

#include <stdlib.h>

#define TLAS_STACK 128
#define TLAS_MAX_DEPTH 48  /* past it the split is by count: bounded depth */

/* ---- bottom level: one mesh in object space ----------------------------- */

int inst_mesh_build(inst_mesh_t *g, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                    const int32_t *tri_mat, int32_t nm, const float *normals, const float *uvs,
                    const float *tangents, int64_t *dropped_nonfinite, int64_t *dropped_degenerate,
                    int64_t *dropped_tangents, int32_t *bad_tri) {
    return inst_mesh_build_motion(g, vert, nv, tris, nt, tri_mat, nm, normals, uvs, tangents, NULL, NULL, 0,
                                  dropped_nonfinite, dropped_degenerate, dropped_tangents, bad_tri);
}

int inst_mesh_build_motion(inst_mesh_t *g, const float *vert, int32_t nv, const int32_t *tris, int32_t nt,
                           const int32_t *tri_mat, int32_t nm, const float *normals, const float *uvs,
                           const float *tangents, const float *motion_vert, const float *motion_normals,
                           int32_t steps, int64_t *dropped_nonfinite, int64_t *dropped_degenerate,
                           int64_t *dropped_tangents, int32_t *bad_tri) {
    memset(g, 0, sizeof(*g));
    if (!motion_vert || steps < 2) { motion_vert = NULL; motion_normals = NULL; steps = 0; }
    int32_t kept = 0;
    /* The build validates the indices and reads them again; the caller may
     * write its arrays meanwhile (the GIL is released): both read one copy. */
    int32_t *own_tris = malloc(sizeof(int32_t) * 3 * (size_t)(nt > 0 ? nt : 1));
    int32_t *own_mat = malloc(sizeof(int32_t) * (size_t)(nt > 0 ? nt : 1));
    int rc = -1;
    if (!own_tris || !own_mat) goto done;
    if (nt > 0) {
        memcpy(own_tris, tris, sizeof(int32_t) * 3 * (size_t)nt);
        memcpy(own_mat, tri_mat, sizeof(int32_t) * (size_t)nt);
    }
    tris = own_tris;
    tri_mat = own_mat;
    rc = bvh_build_mesh_motion(&g->bvh, vert, nv, tris, nt, tri_mat, nm, motion_vert, steps, NULL, &kept,
                               dropped_nonfinite, dropped_degenerate, bad_tri);
    if (rc != 0) goto done;
    rc = -1;
    g->lo = v3(g->bvh.bmin[0], g->bvh.bmin[1], g->bvh.bmin[2]);  /* the kept triangles' box (0 when none) */
    g->hi = v3(g->bvh.bmax[0], g->bvh.bmax[1], g->bvh.bmax[2]);
    size_t nk = (size_t)(kept > 0 ? kept : 1);
    g->tri_material = malloc(sizeof(int32_t) * nk);
    if (normals) g->normals = malloc(sizeof(float) * 9 * nk);
    if (uvs) g->uvs = malloc(sizeof(float) * 6 * nk);
    if (tangents) g->tangents = malloc(sizeof(float) * 12 * nk);
    if (motion_normals && g->bvh.motion_steps) g->motion_normals = malloc(sizeof(float) * 9 * (size_t)steps * nk);
    if (!g->tri_material || (normals && !g->normals) || (uvs && !g->uvs) || (tangents && !g->tangents) ||
        (motion_normals && g->bvh.motion_steps && !g->motion_normals)) goto done;
    for (int32_t k = 0; k < kept; k++) {
        int32_t src = g->bvh.tri_index[k];  /* leaf order -> input triangle, as the scene's */
        g->tri_material[k] = tri_mat[src];
        if (normals) memcpy(g->normals + 9 * (size_t)k, normals + 9 * (size_t)src, 9 * sizeof(float));
        if (uvs)
            for (int c = 0; c < 6; c++) {
                float u = uvs[6 * (size_t)src + c];
                g->uvs[6 * (size_t)k + c] = isfinite(u) ? u : 0.0f;
            }
        if (tangents) *dropped_tangents += copy_tangents(g->tangents + 12 * (size_t)k, tangents + 12 * (size_t)src);
        if (g->motion_normals)
            for (int32_t st = 0; st < steps; st++)
                memcpy(g->motion_normals + 9 * ((size_t)k * (size_t)steps + (size_t)st),
                       motion_normals + 9 * ((size_t)st * (size_t)nt + (size_t)src), 9 * sizeof(float));
    }
    rc = 0;
done:
    free(own_tris);
    free(own_mat);
    if (rc != 0) inst_mesh_free(g);
    return rc;
}

int inst_mesh_build_curves(inst_mesh_t *g, const float *keys, int32_t nkeys, const int32_t *offsets, int32_t ncurves,
                           const int32_t *curve_material, int32_t nm, const float *random, int32_t shape,
                           int64_t *dropped, int32_t *bad) {
    memset(g, 0, sizeof(*g));
    g->curves = calloc(1, sizeof(curve_geom_t));
    if (!g->curves) return -1;
    int rc = curve_geom_build(g->curves, keys, nkeys, offsets, ncurves, curve_material, nm, random, shape,
                              &g->tri_material, dropped, bad);
    if (rc != 0) { inst_mesh_free(g); return rc; }
    g->lo = g->curves->lo;
    g->hi = g->curves->hi;
    return 0;
}

void inst_mesh_free(inst_mesh_t *g) {
    if (g->curves) curve_geom_free(g->curves);
    free(g->curves);
    g->curves = NULL;
    bvh_free(&g->bvh);
    free(g->tri_material);
    free(g->normals);
    free(g->uvs);
    free(g->tangents);
    free(g->motion_normals);
    g->tri_material = NULL; g->normals = NULL; g->uvs = NULL; g->tangents = NULL; g->motion_normals = NULL;
}

/* ---- transforms --------------------------------------------------------- */

static inline vec3 xfm_point(const float *m, vec3 p) {
    return v3(m[0] * p.x + m[1] * p.y + m[2] * p.z + m[3], m[4] * p.x + m[5] * p.y + m[6] * p.z + m[7],
              m[8] * p.x + m[9] * p.y + m[10] * p.z + m[11]);
}
static inline vec3 xfm_vector(const float *m, vec3 v) {
    return v3(m[0] * v.x + m[1] * v.y + m[2] * v.z, m[4] * v.x + m[5] * v.y + m[6] * v.z,
              m[8] * v.x + m[9] * v.y + m[10] * v.z);
}
/* |M| |v| (+ |translation| if with_t): the magnitude a transform's rounding scales with. */
static inline vec3 xfm_abs(const float *m, vec3 v, int with_t) {
    float t = with_t ? 1.0f : 0.0f;
    return v3(fabsf(m[0]) * v.x + fabsf(m[1]) * v.y + fabsf(m[2]) * v.z + t * fabsf(m[3]),
              fabsf(m[4]) * v.x + fabsf(m[5]) * v.y + fabsf(m[6]) * v.z + t * fabsf(m[7]),
              fabsf(m[8]) * v.x + fabsf(m[9]) * v.y + fabsf(m[10]) * v.z + t * fabsf(m[11]));
}
static inline vec3 vabs(vec3 a) { return v3(fabsf(a.x), fabsf(a.y), fabsf(a.z)); }

vec3 instance_point_to_world(const instance_t *in, vec3 p, vec3 p_error, vec3 *p_error_world) {
    vec3 pw = xfm_point(in->xfm, p);
    /* Forward: gamma_3 of each row's magnitude, and the error already in p
     * carried through the linear part (pbrt-v4, Transform::operator()(Point3fi)). */
    vec3 err = vadd(vscale(xfm_abs(in->xfm, vabs(p), 1), gamma_n(3)),
                    vscale(xfm_abs(in->xfm, p_error, 0), 1.0f + gamma_n(3)));
    /* The next ray's origin, within err of pw, returns to object space with
     * gamma_3 of the inverse's magnitude plus the inverse's own rounding to
     * float (half an ulp an entry): gamma_5 covers both. That object-space
     * error, carried back to world space by |M|, is what the spawn offset
     * must also clear (the plane's object-space distance is |M^-T n_o| times
     * its world distance, and n_o . e <= |M^-T n_o| (|n_w| . |M| e)). */
    vec3 e_obj = vscale(xfm_abs(in->inv, vadd(vabs(pw), err), 1), gamma_n(5));
    *p_error_world = vadd(err, xfm_abs(in->xfm, e_obj, 0));
    return pw;
}

/* Inverse of a 3x4 affine matrix in double; -1 if singular or non-finite. */
static int invert_affine(const float *m, float *inv) {
    double a[9] = {m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]};
    double t[3] = {m[3], m[7], m[11]};
    double c[9] = {a[4] * a[8] - a[5] * a[7], a[2] * a[7] - a[1] * a[8], a[1] * a[5] - a[2] * a[4],
                   a[5] * a[6] - a[3] * a[8], a[0] * a[8] - a[2] * a[6], a[2] * a[3] - a[0] * a[5],
                   a[3] * a[7] - a[4] * a[6], a[1] * a[6] - a[0] * a[7], a[0] * a[4] - a[1] * a[3]};
    double det = a[0] * c[0] + a[1] * c[3] + a[2] * c[6];
    if (!(fabs(det) > 0.0) || !isfinite(det)) return -1;
    for (int i = 0; i < 12; i++)
        if (!isfinite(m[i])) return -1;
    for (int r = 0; r < 3; r++) {
        double tr = 0.0;
        for (int k = 0; k < 3; k++) {
            double v = c[3 * r + k] / det;
            if (!isfinite(v) || fabs(v) > FLT_MAX) return -1;
            inv[4 * r + k] = (float)v;
            tr -= v * t[k];
        }
        if (!isfinite(tr) || fabs(tr) > FLT_MAX) return -1;
        inv[4 * r + 3] = (float)tr;
    }
    return 0;
}

/* ---- top level ---------------------------------------------------------- */

typedef struct { vec3 lo, hi; } box_t;

typedef struct {
    const box_t *boxes;    /* world bounds, by input instance */
    int32_t *idx;
    tlas_node *nodes;
    int32_t node_count;
} tlas_builder;

/* Splits at the midpoint of the centroids' widest extent (bvh.c's fallback
 * split): instances are few next to triangles, and SAH would gain little
 * over spatially spread copies. Depth-first numbering as in bvh.c. */
static int32_t tlas_node_build(tlas_builder *bd, int32_t start, int32_t end, int depth) {
    int32_t ni = bd->node_count++;
    box_t b = {v3(INFINITY, INFINITY, INFINITY), v3(-INFINITY, -INFINITY, -INFINITY)}, cb = b;
    for (int32_t i = start; i < end; i++) {
        const box_t *x = &bd->boxes[bd->idx[i]];
        b.lo = vmin(b.lo, x->lo); b.hi = vmax(b.hi, x->hi);
        vec3 c = vscale(vadd(x->lo, x->hi), 0.5f);
        cb.lo = vmin(cb.lo, c); cb.hi = vmax(cb.hi, c);
    }
    tlas_node *n = &bd->nodes[ni];
    n->bmin[0] = b.lo.x; n->bmin[1] = b.lo.y; n->bmin[2] = b.lo.z;
    n->bmax[0] = b.hi.x; n->bmax[1] = b.hi.y; n->bmax[2] = b.hi.z;
    int32_t count = end - start;
    if (count <= 2) { n->offset = start; n->count = count; return ni; }
    vec3 e = vsub(cb.hi, cb.lo);
    int axis = e.x > e.y ? (e.x > e.z ? 0 : 2) : (e.y > e.z ? 1 : 2);
    int32_t mid = start + count / 2;
    if (vget(e, axis) > 0.0f && depth < TLAS_MAX_DEPTH) {
        float split = vget(cb.lo, axis) + 0.5f * vget(e, axis);
        int32_t i = start, j = end - 1;
        while (i <= j) {
            const box_t *x = &bd->boxes[bd->idx[i]];
            if (0.5f * (vget(x->lo, axis) + vget(x->hi, axis)) < split) i++;
            else { int32_t tmp = bd->idx[i]; bd->idx[i] = bd->idx[j]; bd->idx[j] = tmp; j--; }
        }
        if (i > start && i < end) mid = i;
    }
    tlas_node_build(bd, start, mid, depth + 1);
    int32_t right = tlas_node_build(bd, mid, end, depth + 1);
    n = &bd->nodes[ni];
    n->offset = right;
    n->count = -(axis + 1);
    return ni;
}

int instance_set_build(instance_set_t *s, const int32_t *mesh, const float *xfm, int32_t n) {
    return instance_set_build_motion(s, mesh, xfm, n, NULL, NULL);
}

int instance_set_build_motion(instance_set_t *s, const int32_t *mesh, const float *xfm, int32_t n,
                              const int32_t *steps, const float *motion_xfm) {
    s->instances = NULL; s->nodes = NULL;
    s->count = s->node_count = 0;
    s->motion = NULL; s->motion_steps = NULL; s->motion_of = NULL; s->motion_count = 0;
    s->deforming = 0;
    s->time = 0.5f;  /* a still render's (the integrator sets each path's with motion blur) */
    if (n <= 0) return 0;
    instance_t *all = malloc(sizeof(instance_t) * (size_t)n);
    box_t *boxes = malloc(sizeof(box_t) * (size_t)n);
    int32_t *idx = malloc(sizeof(int32_t) * (size_t)n);
    int64_t *first = NULL;  /* by input instance: its first step, or -1 if still */
    int rc = -1;
    if (!all || !boxes || !idx) goto done;
    if (steps) {
        int64_t total = 0;
        first = malloc(sizeof(int64_t) * (size_t)n);
        if (!first) goto done;
        for (int32_t i = 0; i < n; i++) {
            first[i] = steps[i] >= 2 ? total : -1;
            if (steps[i] >= 2) total += steps[i];
        }
        if (total > 0) {
            s->motion_steps = malloc(sizeof(motion_xfm_t) * (size_t)total);
            if (!s->motion_steps) goto done;
        }
    }
    int32_t m = 0;
    for (int32_t i = 0; i < n; i++) {
        int32_t mi = mesh[i];  /* read once: the caller may write it meanwhile */
        if (mi < 0 || mi >= s->mesh_count) { s->dropped++; continue; }
        const inst_mesh_t *g = &s->meshes[mi];
        if (g->bvh.tri_count == 0 && !(g->curves && g->curves->seg_count > 0)) continue;
        instance_t *in = &all[m];
        memcpy(in->xfm, xfm + 12 * (size_t)i, sizeof(in->xfm));  /* all later reads are of the copy */
        in->mesh = mi;
        in->source = i;
        if (invert_affine(in->xfm, in->inv) != 0) { s->dropped++; continue; }
        /* World box of the object box's corners, in double and widened by a
         * few ulps, so float rounding of the transforms never culls a hit. */
        double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int c = 0; c < 8; c++) {
            double p[3] = {c & 1 ? g->hi.x : g->lo.x, c & 2 ? g->hi.y : g->lo.y, c & 4 ? g->hi.z : g->lo.z};
            for (int k = 0; k < 3; k++) {
                const float *row = in->xfm + 4 * k;
                double w = row[0] * p[0] + row[1] * p[1] + row[2] * p[2] + row[3];
                lo[k] = w < lo[k] ? w : lo[k];
                hi[k] = w > hi[k] ? w : hi[k];
            }
        }
        float blo[3], bhi[3];
        int finite = 1;
        for (int k = 0; k < 3; k++) {
            double pad = 8.0 * FLT_EPSILON * (fabs(lo[k]) + fabs(hi[k])) + 1e-30;
            double l = lo[k] - pad, u = hi[k] + pad;
            if (!(fabs(l) <= FLT_MAX && fabs(u) <= FLT_MAX)) { finite = 0; break; }  /* no float for it */
            blo[k] = (float)l;
            bhi[k] = (float)u;
        }
        if (!finite) { s->dropped++; continue; }
        if (first && first[i] >= 0) {
            /* A moving instance: its box is its sweep's (motion_bounds). */
            motion_xfm_t *d = s->motion_steps + first[i];
            if (motion_decompose(motion_xfm + 12 * first[i], steps[i], d) != 0 ||
                motion_bounds(d, steps[i], g->lo, g->hi, lo, hi) != 0) {
                s->dropped++;
                continue;
            }
            for (int k = 0; k < 3 && finite; k++) {
                finite = fabs(lo[k]) <= FLT_MAX && fabs(hi[k]) <= FLT_MAX;
                blo[k] = (float)lo[k];
                bhi[k] = (float)hi[k];
                blo[k] = (double)blo[k] > lo[k] ? nextafterf(blo[k], -INFINITY) : blo[k];
                bhi[k] = (double)bhi[k] < hi[k] ? nextafterf(bhi[k], INFINITY) : bhi[k];
            }
            if (!finite) { s->dropped++; continue; }
            s->motion_count++;
        }
        boxes[m] = (box_t){v3(blo[0], blo[1], blo[2]), v3(bhi[0], bhi[1], bhi[2])};
        idx[m] = m;
        m++;
        s->deforming += g->bvh.motion_steps >= 2;
    }
    if (m == 0) { rc = 0; goto done; }
    s->nodes = malloc(sizeof(tlas_node) * (size_t)(2 * m));
    s->instances = malloc(sizeof(instance_t) * (size_t)m);
    if (!s->nodes || !s->instances) goto done;
    tlas_builder bd = {boxes, idx, s->nodes, 0};
    tlas_node_build(&bd, 0, m, 0);
    for (int32_t i = 0; i < m; i++) s->instances[i] = all[idx[i]];
    s->count = m;
    s->node_count = bd.node_count;
    if (s->motion_count > 0) {
        s->motion = malloc(sizeof(*s->motion) * (size_t)s->motion_count);
        s->motion_of = malloc(sizeof(int32_t) * (size_t)m);
        if (!s->motion || !s->motion_of) goto done;
        int32_t k = 0;
        for (int32_t i = 0; i < m; i++) {
            int32_t src = s->instances[i].source;
            s->motion_of[i] = first[src] >= 0 ? k : -1;
            if (first[src] >= 0) s->motion[k++] = (struct instance_motion){i, steps[src], first[src]};
        }
    }
    rc = 0;
done:
    free(all);
    free(boxes);
    free(idx);
    free(first);
    if (rc != 0 || s->count == 0 || s->motion_count == 0) {
        free(s->motion_steps); free(s->motion); free(s->motion_of);
        s->motion_steps = NULL; s->motion = NULL; s->motion_of = NULL;
        s->motion_count = 0;
    }
    if (rc != 0 || s->count == 0) {
        s->deforming = 0;
        free(s->nodes); free(s->instances);
        s->nodes = NULL; s->instances = NULL;
        s->count = s->node_count = 0;
    }
    return rc;
}

void instance_motion_apply(const instance_set_t *s, instance_t *out, float time) {
    for (int32_t k = 0; k < s->motion_count; k++) {
        const struct instance_motion *mo = &s->motion[k];
        instance_t *in = &out[mo->inst];
        float xfm[12], inv[12];
        motion_interpolate(s->motion_steps + mo->first, mo->steps, time, xfm);
        /* Singular only where the scale passes through 0: the frame's
         * transform stands in for that instant. */
        if (invert_affine(xfm, inv) != 0) continue;
        memcpy(in->xfm, xfm, sizeof(xfm));
        memcpy(in->inv, inv, sizeof(inv));
    }
}

void instance_motion_ends(const instance_set_t *s, int32_t inst, vec3 p, vec3 *pre, vec3 *post) {
    *pre = *post = p;
    if (inst < 0 || !s->motion_of || s->motion_of[inst] < 0) return;
    const struct instance_motion *mo = &s->motion[s->motion_of[inst]];
    vec3 po = xfm_point(s->instances[inst].inv, p);
    float m[12];
    motion_interpolate(s->motion_steps + mo->first, mo->steps, 0.0f, m);
    *pre = xfm_point(m, po);
    motion_interpolate(s->motion_steps + mo->first, mo->steps, 1.0f, m);
    *post = xfm_point(m, po);
}

void instance_set_free(instance_set_t *s) {
    free(s->motion);
    free(s->motion_steps);
    free(s->motion_of);
    s->motion = NULL; s->motion_steps = NULL; s->motion_of = NULL; s->motion_count = 0;
    for (int32_t i = 0; i < s->mesh_count; i++) inst_mesh_free(&s->meshes[i]);
    free(s->meshes);
    free(s->instances);
    free(s->nodes);
    s->meshes = NULL; s->instances = NULL; s->nodes = NULL;
    s->mesh_count = s->count = s->node_count = 0;
    s->deforming = 0;
}

int instance_set_bounds(const instance_set_t *s, vec3 *lo, vec3 *hi) {
    if (s->node_count == 0) return 0;
    *lo = v3(s->nodes[0].bmin[0], s->nodes[0].bmin[1], s->nodes[0].bmin[2]);
    *hi = v3(s->nodes[0].bmax[0], s->nodes[0].bmax[1], s->nodes[0].bmax[2]);
    return 1;
}

int64_t instance_set_bytes(const instance_set_t *s) {
    int64_t b = (int64_t)s->motion_count * (int64_t)sizeof(*s->motion) +
                (s->motion_of ? (int64_t)s->count * (int64_t)sizeof(int32_t) : 0);
    for (int32_t k = 0; k < s->motion_count; k++) b += (int64_t)s->motion[k].steps * (int64_t)sizeof(motion_xfm_t);
    b +=
                (int64_t)s->count * (int64_t)sizeof(instance_t) + (int64_t)s->node_count * (int64_t)sizeof(tlas_node) +
                (int64_t)s->mesh_count * (int64_t)sizeof(inst_mesh_t);
    for (int32_t i = 0; i < s->mesh_count; i++) {
        const inst_mesh_t *g = &s->meshes[i];
        if (g->curves) { b += curve_geom_bytes(g->curves); continue; }
        b += (int64_t)g->bvh.tri_count * g->bvh.motion_steps * (9 * 4 + (g->motion_normals ? 36 : 0));
        b += bvh_node_bytes(&g->bvh) +
             (int64_t)g->bvh.tri_count * (9 * 4 + 4 + 4 + (g->normals ? 36 : 0) + (g->uvs ? 24 : 0) +
                                           (g->tangents ? 48 : 0));
    }
    return b;
}

/* ---- traversal ---------------------------------------------------------- */

/* bvh.c's slab test (pbrt-v4, Bounds3::IntersectP), on a top-level node. */
static inline int tlas_slab(const tlas_node *n, const ray_t *r, float tmax, float *tnear) {
    float t0 = 0.0f, t1 = tmax;
    for (int a = 0; a < 3; a++) {
        float o = vget(r->o, a), inv = vget(r->inv_d, a);
        float tn = (n->bmin[a] - o) * inv;
        float tf = (n->bmax[a] - o) * inv;
        if (tn > tf) { float tmp = tn; tn = tf; tf = tmp; }
        tf *= 1.0f + 2.0f * gamma_n(3);
        t0 = tn > t0 ? tn : t0;
        t1 = tf < t1 ? tf : t1;
        if (t0 > t1) return 0;
    }
    *tnear = t0;
    return 1;
}

/* The ray in the instance's object space, at the set's shutter time. */
static inline ray_t object_ray(const instance_set_t *s, const instance_t *in, const ray_t *ray) {
    ray_t r = ray_make(xfm_point(in->inv, ray->o), xfm_vector(in->inv, ray->d));
    r.time = s->time;
    return r;
}

int instance_intersect(const instance_set_t *s, const ray_t *ray, hit_t *hit) {
    if (s->node_count == 0) return 0;
    /* Deferred nodes keep their entry distance: one popped after a closer
     * hit was found is skipped without transforming the ray for its instances. */
    struct { int32_t node; float tnear; } stack[TLAS_STACK];
    int sp = 0, found = 0;
    int32_t ni = 0;
    float tnear;
    if (!tlas_slab(&s->nodes[0], ray, hit->t, &tnear)) return 0;
    for (;;) {
        const tlas_node *n = &s->nodes[ni];
        if (n->count > 0) {
            for (int32_t i = 0; i < n->count; i++) {
                int32_t k = n->offset + i;
                const instance_t *in = &s->instances[k];
                ray_t r = object_ray(s, in, ray);
                hit_t h;
                const inst_mesh_t *g = &s->meshes[in->mesh];
                int got;
                if (g->curves) {
                    h.t = hit->t;
                    got = curve_intersect(g->curves, &r, &h);
                } else {
                    got = bvh_intersect(&g->bvh, &r, hit->t, &h);  /* only hits before hit->t */
                }
                if (got) {
                    *hit = h;
                    hit->inst = k;
                    found = 1;
                }
            }
        } else {
            int32_t c0 = ni + 1, c1 = n->offset;
            float t0, t1;
            int h0 = tlas_slab(&s->nodes[c0], ray, hit->t, &t0);
            int h1 = tlas_slab(&s->nodes[c1], ray, hit->t, &t1);
            if (h0 && h1) {
                if (t1 < t0) { int32_t tmp = c0; c0 = c1; c1 = tmp; }
                if (sp < TLAS_STACK) { stack[sp].node = c1; stack[sp].tnear = t1 < t0 ? t0 : t1; sp++; }
                ni = c0;
                continue;
            }
            if (h0) { ni = c0; continue; }
            if (h1) { ni = c1; continue; }
        }
        do {
            if (sp == 0) return found;
            sp--;
        } while (stack[sp].tnear > hit->t);
        ni = stack[sp].node;
    }
}

int instance_occluded(const instance_set_t *s, const ray_t *ray, float tmax) {
    if (s->node_count == 0) return 0;
    int32_t stack[TLAS_STACK];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        int32_t ni = stack[--sp];
        const tlas_node *n = &s->nodes[ni];
        float tn;
        if (!tlas_slab(n, ray, tmax, &tn)) continue;
        if (n->count > 0) {
            for (int32_t i = 0; i < n->count; i++) {
                const instance_t *in = &s->instances[n->offset + i];
                ray_t r = object_ray(s, in, ray);
                const inst_mesh_t *g = &s->meshes[in->mesh];
                if (g->curves ? curve_occluded(g->curves, &r, tmax) : bvh_occluded(&g->bvh, &r, tmax)) return 1;
            }
        } else if (sp + 2 <= TLAS_STACK) {
            stack[sp++] = n->offset;
            stack[sp++] = ni + 1;
        }
    }
    return 0;
}
