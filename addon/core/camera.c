#include "camera.h"

int camera_init(camera_t *cam, const float *p, int width, int height) {
    for (int i = 0; i < CAMERA_FLOATS; i++)
        if (!isfinite(p[i])) return -1;
    if (width <= 0 || height <= 0) return -1;
    memcpy(cam->m, p, 12 * sizeof(float));
    cam->left = p[12]; cam->right = p[13]; cam->bottom = p[14]; cam->top = p[15];
    cam->clip_start = fmaxf(p[16], 0.0f);
    cam->clip_end = p[17] > cam->clip_start ? p[17] : INFINITY;
    cam->width = width;
    cam->height = height;
    if (!(cam->right > cam->left) || !(cam->top > cam->bottom)) return -1;
    return 0;
}

ray_t camera_ray(const camera_t *cam, float fx, float fy, float *tmax) {
    float x = cam->left + (cam->right - cam->left) * (fx / (float)cam->width);
    float y = cam->bottom + (cam->top - cam->bottom) * (fy / (float)cam->height);
    const float *m = cam->m;
    /* Camera-space direction (x, y, -1), rotated to world. */
    vec3 d = v3(m[0] * x + m[1] * y - m[2], m[4] * x + m[5] * y - m[6], m[8] * x + m[9] * y - m[10]);
    float len = vlen(d);
    d = vscale(d, 1.0f / len);
    /* Clipping distances are along the view axis, as in Cycles: the ray
     * through (x, y, -1) covers len units per unit of depth. */
    vec3 o = v3(m[3], m[7], m[11]);
    o = vmadd(o, d, cam->clip_start * len);
    *tmax = (cam->clip_end - cam->clip_start) * len;
    return ray_make(o, d);
}
