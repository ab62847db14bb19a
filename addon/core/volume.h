/* Participating media as Cycles defines them (kernel/closure/volume.h,
 * kernel/integrator/shade_volume.h, volume_stack.h): homogeneous volumes
 * bounded by closed meshes (a material's Volume output) or filling the
 * scene (the World's), each a sum of absorption, Henyey-Greenstein
 * scattering lobes and emission, constant over the volume. A path carries
 * the stack of volumes it is inside; the medium of a segment is the sum of
 * their coefficients (Cycles sums the stack's closures the same way). */
#ifndef KAJIYA_VOLUME_H
#define KAJIYA_VOLUME_H

#include <stdint.h>

#include "kmath.h"
#include "rng.h"
#include "svm.h"

#define VOLUME_LOBES 4        /* scattering lobes of one volume shader (its Mix/Add branches) */
#define VOLUME_STACK 8        /* volumes a path may be inside at once */
#define MEDIUM_LOBES 8        /* lobes of a stack's medium; further ones join the last */
/* Volume boundaries a ray may cross (Cycles' VOLUME_BOUNDS_MAX). */
#define VOLUME_BOUNDS_MAX 1024

/* A volume's row (per unit length): sigma_a, emission, the lobe count, then
 * per lobe sigma_s and the anisotropy g, then per lobe its phase function
 * (PHASE_*) and two parameters: Fournier-Forand's Backscatter and IOR,
 * Draine's Alpha (all zero: Henyey-Greenstein). */
enum {
    VOLUME_SIGMA_A = 0, VOLUME_EMISSION = 3, VOLUME_LOBE_COUNT = 6, VOLUME_LOBE0 = 7, VOLUME_LOBE_FLOATS = 4,
    VOLUME_PHASE0 = VOLUME_LOBE0 + VOLUME_LOBES * VOLUME_LOBE_FLOATS, VOLUME_PHASE_FLOATS = 3,
    VOLUME_FLOATS = VOLUME_PHASE0 + VOLUME_LOBES * VOLUME_PHASE_FLOATS
};

/* The Volume Scatter node's phase functions (Cycles' kernel/closure/
 * volume_util.h; Blender's Mie is a Henyey-Greenstein and a Draine lobe,
 * split at export). Each is rotationally symmetric about the direction the
 * light travelled, a density over the sphere of cos_theta = dot(d, wi). */
enum { PHASE_HENYEY_GREENSTEIN = 0, PHASE_FOURNIER_FORAND, PHASE_DRAINE, PHASE_RAYLEIGH, PHASE_COUNT };
typedef struct {
    int32_t kind;
    float g;       /* Henyey-Greenstein's and Draine's anisotropy */
    float a, b, c; /* Draine: a = alpha; Fournier-Forand: a = n (IOR), b = v, c = the cos^2 term's factor */
} phase_t;
/* From a row's g and parameters (clamped as Cycles' *_setup); 0, or -1 for an unknown kind. */
int phase_setup(phase_t *ph, int kind, float g, float p1, float p2);
float phase_eval(const phase_t *ph, float cos_theta);
/* cos_theta distributed as phase_eval (inverting its cdf) from u in [0, 1). */
float phase_sample_cos(const phase_t *ph, float u);

/* A heterogeneous volume's extra floats (Scene volumes' 4th item): the
 * world-space box its density program is bounded over (min, max), then the
 * bounding object's SVM_OBJECT_COORDS row (Object and Generated coordinates). */
enum { VOLUME_HETERO_BOUNDS = 0, VOLUME_HETERO_COORDS = 6, VOLUME_HETERO_FLOATS = 6 + SVM_OBJECT_COORDS };
/* A heterogeneous volume's majorant grid over its bounds: MAJORANT_CELLS^3
 * cells, each bounded by the program's largest sigma_t channel on a
 * (MAJORANT_SUB + 1)^3 lattice of the cell (its corners included), times
 * the margin, and not below MAJORANT_FLOOR of the volume's largest cell so
 * that a density the samples missed is still tracked (Cycles bounds its
 * volumes by a majorant octree, scene/volume.cpp, the same way). */
#define VOLUME_MAJORANT_CELLS 32  /* 32 over 16: -10% render time on the showcase cloud */
/* The grid's cell edges along x, y and z (CELLS + 1 each) come first. */
#define VOLUME_GRID_EDGES (3 * (VOLUME_MAJORANT_CELLS + 1))
/* The World's heterogeneous volume: INNER uniform cells an axis over the
 * scene's box, the rest growing out to +-EXTENT (world units, Cycles'
 * practical bound of a World volume's octree, scene/volume.cpp); past it a
 * vacuum, so that an endless ray's tracking ends. */
#define VOLUME_WORLD_INNER 24
#define VOLUME_WORLD_EXTENT 10000.0f
#define VOLUME_MAJORANT_SUB 2
#define VOLUME_MAJORANT_MARGIN 1.5f
#define VOLUME_MAJORANT_FLOOR (1.0f / 32.0f)
/* Tentative collisions one segment may take before the path ends (a
 * guard against an endless segment of a vanishing density). */
#define VOLUME_TRACKING_MAX 65536
/* Tracking plays Russian roulette on a throughput or transmittance below
 * this share of its segment's start (unbiased; it ends long segments of
 * little light). */
#define VOLUME_RR_BELOW (1.0f / 16.0f)

typedef struct {
    vec3 sigma_a, emission;
    int32_t lobe_count;
    vec3 lobe_sigma_s[VOLUME_LOBES];
    phase_t lobe_phase[VOLUME_LOBES];
    /* Heterogeneous (program >= 0): the program's lobe colours replace
     * sigma_a (its lobe 0), the emission (1) and lobe k's sigma_s (2 + k)
     * at a point, its roughness slot 2 + k lobe k's anisotropy as (g + 1) / 2;
     * a slot the program leaves out keeps the row's value. */
    int32_t program;          /* offset in volume_set_t.code, or -1 */
    float majorant;           /* a bound on sigma_t's channels: sampled, may be exceeded */
    float *grid;              /* heterogeneous, owned: the cells' edges along each axis
                                 (VOLUME_GRID_EDGES), then their majorants (x fastest); or NULL */
    int32_t box_only;         /* the World's: a vacuum outside its grid's box */
    float coords[SVM_OBJECT_COORDS];
} volume_t;

/* A scene's volumes, all zero (count 0) in a scene without any. */
typedef struct {
    volume_t *volumes;
    int32_t count;
    int32_t *material_volume; /* per material its volume, or -1 */
    int32_t *boundary;        /* per material 1 if its surface is only its volume's boundary */
    int32_t world;            /* the World's volume, or -1 */
    int32_t *code;            /* heterogeneous volumes' density programs (svm.h), NULL without any */
    int64_t code_len;
    vec3 origin;              /* the scene's origin (scene.h), for the programs' world Position */
    const image_t *textures;  /* the scene's, for the programs' Image Textures */
    int32_t texture_count;
} volume_set_t;

/* The volumes a path is inside, innermost last. */
typedef struct {
    int16_t v[VOLUME_STACK];
    int32_t n;
} vstack_t;

/* The medium of a stack: the sum of its volumes. */
typedef struct {
    vec3 sigma_t, sigma_s, emission;
    int32_t lobe_count;
    vec3 lobe_sigma_s[MEDIUM_LOBES];
    phase_t lobe_phase[MEDIUM_LOBES];
} medium_t;

int volume_from_row(volume_t *v, const float *row);

static inline int volume_is_boundary(const volume_set_t *vs, int32_t material) {
    return vs->boundary && vs->boundary[material];
}

static inline int32_t volume_of_material(const volume_set_t *vs, int32_t material) {
    return vs->material_volume ? vs->material_volume[material] : -1;
}

/* The stack from the start of a path: the world's volume, if any. */
void vstack_init(const volume_set_t *vs, vstack_t *st);
/* A ray crossing the boundary of volume `vol` into it (entering, Cycles:
 * the front face) or out of it (volume_stack_enter_exit). */
void vstack_cross(vstack_t *st, int32_t vol, int entering);
/* The stack's medium; 0 if it is empty (a vacuum). */
int medium_of(const volume_set_t *vs, const vstack_t *st, medium_t *m);

/* Heterogeneous media (Novak et al. 2014, 2018: null-collision tracking
 * against a majorant; weighted so that a density above the majorant stays
 * unbiased, as Kutz et al. 2017's spectral tracking). */
static inline int vstack_hetero(const volume_set_t *vs, const vstack_t *st) {
    if (!vs->code) return 0;
    for (int i = 0; i < st->n; i++)
        if (vs->volumes[st->v[i]].program >= 0) return 1;
    return 0;
}
enum { VOLUME_SLOT_SIGMA_A = 0, VOLUME_SLOT_EMISSION = 1, VOLUME_SLOT_LOBE0 = 2 };
/* Volume v's coefficients at world point p (its program run there; not
 * negative, finite): *u takes sigma_a, emission and the lobes' sigma_s. */
void volume_eval(const volume_set_t *vs, const volume_t *v, vec3 p, volume_t *u);
/* Builds v's majorant grid over the world box lo, hi and sets v->majorant
 * to its largest cell; 0, or -1 out of memory. */
int volume_majorant_grid(const volume_set_t *vs, volume_t *v, vec3 lo, vec3 hi);
void volume_set_free_grids(volume_set_t *vs);
/* The stack's medium at point p: heterogeneous volumes as there. */
int medium_at(const volume_set_t *vs, const vstack_t *st, vec3 p, medium_t *m);
/* A scalar majorant of the stack's extinction: the sum of its volumes'
 * largest sigma_t channels, heterogeneous ones' sampled bound. */
float medium_majorant(const volume_set_t *vs, const vstack_t *st);
/* The stack's majorant along o + t d over [t0, t1) as intervals of a
 * constant bound: with one heterogeneous volume on the stack its grid's
 * cells by a 3D DDA (Amanatides and Woo 1987) plus the other volumes'
 * constant bounds; with several, one interval at medium_majorant. */
typedef struct {
    float t, t1, base, mu_out;      /* next interval's start, the end; constant part; mu outside the grid */
    const float *grid;
    float ta, tb;                   /* the ray's span inside the grid box */
    int c[3], step[3], box_only;
    float tnext[3], inv_d[3], o[3];
} majorant_walk_t;
void majorant_walk_init(const volume_set_t *vs, const vstack_t *st, vec3 o, vec3 d, float t0, float t1,
                        majorant_walk_t *w);
/* The next interval [*a, *b) and its bound *mu (> 0); 0 past t1. */
int majorant_walk_next(majorant_walk_t *w, float *a, float *b, float *mu);
/* Ratio tracking (Novak et al. 2014) of the transmittance over [t0, t1)
 * along o + t d against the walk's bounds, its numbers from *rng. */
vec3 medium_ratio_tracking(const volume_set_t *vs, const vstack_t *st, vec3 o, vec3 d, float t0, float t1,
                           rng_t *rng);

/* exp(-sigma_t d) per channel; d may be infinite. */
vec3 medium_transmittance(const medium_t *m, float d);
/* The emission a ray gathers over length d: integral of T(t) emission dt. */
vec3 medium_emission(const medium_t *m, float d);

/* Free-flight sampling with spectral MIS (Miller et al. 2019; Cycles'
 * volume_sample_channel): a channel chosen by w (throughput x albedo), a
 * distance by its sigma_t, weighed by the mixture's pdf over the channels.
 * Returns 1 with a scatter point at *t < tmax and *weight = T(t) / pdf(t)
 * (sigma_s is in the phase value), 0 if the ray passes tmax with *weight =
 * T(tmax) / P(pass). */
void medium_channel_weights(const medium_t *m, vec3 beta, float w[3]);
int medium_sample_distance(const medium_t *m, const float w[3], float u_channel, float u_dist, float tmax, float *t,
                           vec3 *weight);

/* The mixture pdf of medium_sample_distance at t < tmax. */
float medium_distance_pdf(const medium_t *m, const float w[3], float t);

/* Equiangular sampling (Kulla and Fajardo 2012; Cycles' volume_equiangular_sample)
 * of a distance t in [0, tmax) along a ray from o in direction d, with pdf
 * proportional to 1 / |x(t) - c|^2 toward a light at c. */
typedef struct {
    float delta, dist;     /* t of the point nearest c, and c's distance from the ray */
    float theta_a, theta_b;
} equiangular_t;
/* 0 where c is (nearly) on the ray's line: no equiangular sample there. */
int equiangular_setup(vec3 o, vec3 d, float tmax, vec3 c, equiangular_t *e);
float equiangular_sample(const equiangular_t *e, float u, float *pdf);
float equiangular_pdf(const equiangular_t *e, float t);

/* Henyey-Greenstein's phase function of cos_theta = dot(d, wi), d the
 * direction the light travelled (forward scattering for g > 0). */
float hg_phase(float cos_theta, float g);
/* The medium's phase value sum_i sigma_s_i p_i(d, wi) and the pdf of
 * medium_phase_sample for wi. */
vec3 medium_phase_eval(const medium_t *m, vec3 d, vec3 wi, float *pdf);
/* A direction from the lobes (one by its share of sigma_s, then its phase function),
 * its pdf and value / pdf. */
int medium_phase_sample(const medium_t *m, vec3 d, float u1, float u2, vec3 *wi, float *pdf, vec3 *weight);

#endif
