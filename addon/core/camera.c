#include "camera.h"

#include "sampling.h"

int camera_init(camera_t *cam, const float *p, int n, int width, int height) {
    if (n != CAMERA_FLOATS && n != CAMERA_FLOATS_PINHOLE) return -1;
    for (int i = 0; i < n; i++)
        if (!isfinite(p[i])) return -1;
    if (width <= 0 || height <= 0) return -1;
    memcpy(cam->m, p, 12 * sizeof(float));
    cam->left = p[12]; cam->right = p[13]; cam->bottom = p[14]; cam->top = p[15];
    cam->clip_start = fmaxf(p[16], 0.0f);
    cam->clip_end = p[17] > cam->clip_start ? p[17] : INFINITY;
    cam->type = CAMERA_PERSPECTIVE;
    cam->aperture = 0.0f;
    cam->focal_distance = 1.0f;
    cam->blades = 0;
    cam->rotation = 0.0f;
    cam->ratio = 1.0f;
    if (n == CAMERA_FLOATS) {
        cam->type = p[18] == 1.0f ? CAMERA_ORTHOGRAPHIC : CAMERA_PERSPECTIVE;
        cam->aperture = fmaxf(p[19], 0.0f);
        cam->focal_distance = p[20] > 0.0f ? p[20] : 1.0f;
        cam->blades = p[21] >= 3.0f && p[21] <= 1024.0f ? (int32_t)p[21] : 0;
        cam->rotation = p[22];
        cam->ratio = p[23] > 0.0f ? p[23] : 1.0f;
    }
    cam->width = width;
    cam->height = height;
    if (!(cam->right > cam->left) || !(cam->top > cam->bottom)) return -1;
    return 0;
}

/* A point on the aperture: a disk, or a regular polygon of `blades` sides
 * (uniform by area: a random triangle fan wedge, then a point in it), as
 * Cycles' camera_sample_aperture. */
static void sample_aperture(const camera_t *cam, float u, float v, float *x, float *y) {
    if (cam->blades < 3) {
        sample_concentric_disk(u, v, x, y);
    } else {
        float wedge = 2.0f * K_PI / (float)cam->blades;
        float k = floorf(u * (float)cam->blades);
        float uu = u * (float)cam->blades - k;
        float a0 = cam->rotation + k * wedge, a1 = a0 + wedge;
        float b1, b2;
        sample_uniform_triangle(uu, v, &b1, &b2);
        /* Triangle (centre, corner a0, corner a1). */
        *x = b1 * cosf(a0) + b2 * cosf(a1);
        *y = b1 * sinf(a0) + b2 * sinf(a1);
    }
    /* Anamorphic ratio stretches the bokeh along y, as Blender's aperture ratio. */
    *x *= cam->aperture;
    *y *= cam->aperture * cam->ratio;
}

ray_t camera_ray(const camera_t *cam, float fx, float fy, float lu, float lv, float *tmax) {
    float x = cam->left + (cam->right - cam->left) * (fx / (float)cam->width);
    float y = cam->bottom + (cam->top - cam->bottom) * (fy / (float)cam->height);
    const float *m = cam->m;
    /* Camera space: origin o, direction d (not unit). */
    vec3 o, d;
    if (cam->type == CAMERA_ORTHOGRAPHIC) {
        o = v3(x, y, 0.0f);
        d = v3(0.0f, 0.0f, -1.0f);
    } else {
        o = v3(0.0f, 0.0f, 0.0f);
        d = v3(x, y, -1.0f);
    }
    if (cam->aperture > 0.0f) {
        /* Thin lens: every ray through the lens meets the pinhole ray on the
         * plane of focus (pbrt-v4, 5.2.3). */
        vec3 focus = vadd(o, vscale(d, cam->focal_distance / -d.z));
        float lx, ly;
        sample_aperture(cam, lu, lv, &lx, &ly);
        o = vadd(o, v3(lx, ly, 0.0f));
        d = vsub(focus, o);
    }
    /* Clipping distances are along the view axis, as in Cycles. */
    float per_depth = vlen(d) / -d.z;
    vec3 dw = v3(m[0] * d.x + m[1] * d.y + m[2] * d.z, m[4] * d.x + m[5] * d.y + m[6] * d.z,
                 m[8] * d.x + m[9] * d.y + m[10] * d.z);
    dw = vnorm(dw);
    vec3 ow = v3(m[0] * o.x + m[1] * o.y + m[2] * o.z + m[3], m[4] * o.x + m[5] * o.y + m[6] * o.z + m[7],
                 m[8] * o.x + m[9] * o.y + m[10] * o.z + m[11]);
    ow = vmadd(ow, dw, cam->clip_start * per_depth);
    *tmax = (cam->clip_end - cam->clip_start) * per_depth;
    return ray_make(ow, dw);
}
