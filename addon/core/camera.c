#include "camera.h"

#include "sampling.h"

int camera_init(camera_t *cam, const float *p, int n, int width, int height) {
    if (!camera_row_size_ok(n)) return -1;
    for (int i = 0; i < n; i++)
        if (!isfinite(p[i])) return -1;
    if (width <= 0 || height <= 0) return -1;
    memcpy(cam->m, p, 12 * sizeof(float));
    cam->motion = NULL;
    cam->motion_steps = 0;
    cam->motion_blur = 0;
    cam->shutter = NULL;
    cam->shutter_size = 0;
    cam->left = p[12]; cam->right = p[13]; cam->bottom = p[14]; cam->top = p[15];
    cam->clip_start = fmaxf(p[16], 0.0f);
    cam->clip_end = p[17] > cam->clip_start ? p[17] : INFINITY;
    cam->type = CAMERA_PERSPECTIVE;
    cam->aperture = 0.0f;
    cam->focal_distance = 1.0f;
    cam->blades = 0;
    cam->rotation = 0.0f;
    cam->ratio = 1.0f;
    cam->panorama = PANORAMA_EQUIRECTANGULAR;
    cam->fisheye_fov = K_PI;
    cam->fisheye_lens = 10.5f;
    cam->sensor_w = 36.0f;
    cam->sensor_h = 24.0f;
    memset(cam->equirect, 0, sizeof(cam->equirect));
    memset(cam->poly, 0, sizeof(cam->poly));
    if (n >= CAMERA_FLOATS_LENS) {
        cam->type = p[18] == 1.0f ? CAMERA_ORTHOGRAPHIC : CAMERA_PERSPECTIVE;
        cam->aperture = fmaxf(p[19], 0.0f);
        cam->focal_distance = p[20] > 0.0f ? p[20] : 1.0f;
        cam->blades = p[21] >= 3.0f && p[21] <= 1024.0f ? (int32_t)p[21] : 0;
        cam->rotation = p[22];
        cam->ratio = p[23] > 0.0f ? p[23] : 1.0f;
    }
    if (n == CAMERA_FLOATS && p[18] == 2.0f) {
        if (!(p[24] >= 0.0f && p[24] < (float)PANORAMA_TYPES)) return -1;
        cam->type = CAMERA_PANORAMA;
        cam->panorama = (int32_t)p[24];
        cam->fisheye_fov = p[25];
        cam->fisheye_lens = p[26];
        cam->sensor_w = p[27];
        cam->sensor_h = p[28];
        memcpy(cam->equirect, p + 29, 4 * sizeof(float));
        memcpy(cam->poly, p + 33, 5 * sizeof(float));
        if (!(cam->sensor_w > 0.0f && cam->sensor_h > 0.0f)) return -1;
        if (cam->panorama == PANORAMA_FISHEYE_EQUISOLID && !(cam->fisheye_lens > 0.0f)) return -1;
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

/* A direction in Cycles' fisheye frame (+x forward) at angle theta from the
 * axis and the azimuth of the image offset (x, y), r = |(x, y)|, as
 * kernel/camera/projection.h's fisheye_*_to_direction. */
static vec3 fisheye_direction(float x, float y, float r, float theta) {
    float phi = acosf(fminf(fmaxf(r != 0.0f ? x / r : 0.0f, -1.0f), 1.0f));
    if (y < 0.0f) phi = -phi;
    return v3(cosf(theta), -cosf(phi) * sinf(theta), sinf(phi) * sinf(theta));
}

/* The direction (Cycles' panorama camera space, unit or zero) of image
 * position (u, v) in [0,1]^2; zero outside the image circle
 * (kernel/camera/projection.h, panorama_to_direction). */
static vec3 panorama_direction(const camera_t *cam, float u, float v) {
    switch (cam->panorama) {
    case PANORAMA_EQUIRECTANGULAR: {
        float phi = cam->equirect[0] * u + cam->equirect[1];
        float theta = cam->equirect[2] * v + cam->equirect[3];
        return v3(sinf(theta) * cosf(phi), sinf(theta) * sinf(phi), cosf(theta));
    }
    case PANORAMA_FISHEYE_EQUIDISTANT: {
        float x = 2.0f * (u - 0.5f), y = 2.0f * (v - 0.5f);
        float r = sqrtf(x * x + y * y);
        if (r > 1.0f) return v3(0.0f, 0.0f, 0.0f);
        return fisheye_direction(x, y, r, 0.5f * r * cam->fisheye_fov);
    }
    case PANORAMA_FISHEYE_EQUISOLID: {
        /* r = 2 f sin(theta / 2) on the sensor, in mm. */
        float x = (u - 0.5f) * cam->sensor_w, y = (v - 0.5f) * cam->sensor_h;
        float r = sqrtf(x * x + y * y);
        if (r > 2.0f * cam->fisheye_lens * sinf(0.25f * cam->fisheye_fov)) return v3(0.0f, 0.0f, 0.0f);
        float s = r / (2.0f * cam->fisheye_lens);
        if (s > 1.0f) return v3(0.0f, 0.0f, 0.0f);
        return fisheye_direction(x, y, r, 2.0f * asinf(s));
    }
    case PANORAMA_FISHEYE_LENS_POLYNOMIAL: {
        float x = (u - 0.5f) * cam->sensor_w, y = (v - 0.5f) * cam->sensor_h;
        float r = sqrtf(x * x + y * y);
        const float *k = cam->poly;
        float theta = -(k[0] + r * (k[1] + r * (k[2] + r * (k[3] + r * k[4]))));
        if (!(fabsf(theta) <= 0.5f * cam->fisheye_fov)) return v3(0.0f, 0.0f, 0.0f);
        return fisheye_direction(x, y, r, theta);
    }
    case PANORAMA_MIRRORBALL: {
        /* The reflection of the view direction (0, -1, 0) off a unit ball
         * seen from far away along +y. */
        float nx = 2.0f * u - 1.0f, nz = 2.0f * v - 1.0f;
        if (nx * nx + nz * nz > 1.0f) return v3(0.0f, 0.0f, 0.0f);
        vec3 n = v3(nx, -sqrtf(fmaxf(1.0f - nx * nx - nz * nz, 0.0f)), nz);
        float c = -n.y;  /* n . (0, -1, 0) */
        return v3(2.0f * c * n.x, 2.0f * c * n.y + 1.0f, 2.0f * c * n.z);
    }
    case PANORAMA_EQUIANGULAR_CUBEMAP_FACE:
    default: {
        float a = tanf((1.0f - u) * (0.5f * K_PI) - 0.25f * K_PI);
        float b = tanf(v * (0.5f * K_PI) - 0.25f * K_PI);
        return vnorm(v3(1.0f, a, b));
    }
    }
}

/* A panoramic camera's ray: origin at the camera (or on the lens, focused at
 * focal_distance along the pinhole ray, as Cycles' camera_sample_panorama),
 * clipped along the ray. */
static ray_t panorama_ray(const camera_t *cam, float u, float v, float lu, float lv, float *tmax) {
    const float *m = cam->m;
    vec3 d = panorama_direction(cam, u, v);
    if (!(vdot(d, d) > 0.0f) || !visfinite(d)) {
        *tmax = 0.0f;
        return ray_make(v3(m[3], m[7], m[11]), v3(0.0f, 0.0f, 1.0f));
    }
    d = vnorm(d);
    vec3 o = v3(0.0f, 0.0f, 0.0f);
    if (cam->aperture > 0.0f) {
        /* The lens is the disk normal to d, its x axis toward the frame's +x. */
        vec3 ux = vsub(v3(1.0f, 0.0f, 0.0f), vscale(d, d.x));
        ux = vdot(ux, ux) > 1e-12f ? vnorm(ux) : v3(0.0f, 1.0f, 0.0f);
        vec3 uy = vcross(d, ux);
        float lx, ly;
        sample_aperture(cam, lu, lv, &lx, &ly);
        o = vadd(vscale(ux, lx), vscale(uy, ly));
        d = vnorm(vsub(vscale(d, cam->focal_distance), o));
    }
    /* Cycles' panorama frame to Blender's camera axes (blender_camera_matrix). */
    if (cam->panorama == PANORAMA_MIRRORBALL) {
        d = v3(d.x, d.z, d.y);
        o = v3(o.x, o.z, o.y);
    } else {
        d = v3(-d.y, d.z, -d.x);
        o = v3(-o.y, o.z, -o.x);
    }
    vec3 dw = vnorm(v3(m[0] * d.x + m[1] * d.y + m[2] * d.z, m[4] * d.x + m[5] * d.y + m[6] * d.z,
                       m[8] * d.x + m[9] * d.y + m[10] * d.z));
    vec3 ow = v3(m[0] * o.x + m[1] * o.y + m[2] * o.z + m[3], m[4] * o.x + m[5] * o.y + m[6] * o.z + m[7],
                 m[8] * o.x + m[9] * o.y + m[10] * o.z + m[11]);
    ow = vmadd(ow, dw, cam->clip_start);
    *tmax = cam->clip_end - cam->clip_start;
    return ray_make(ow, dw);
}

ray_t camera_ray(const camera_t *cam, float fx, float fy, float lu, float lv, float *tmax) {
    float x = cam->left + (cam->right - cam->left) * (fx / (float)cam->width);
    float y = cam->bottom + (cam->top - cam->bottom) * (fy / (float)cam->height);
    if (cam->type == CAMERA_PANORAMA) return panorama_ray(cam, x, y, lu, lv, tmax);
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

void camera_motion_apply(const camera_t *cam, float time, float *m) {
    motion_interpolate(cam->motion, cam->motion_steps, time, m);
    /* Interpolated stretch between unit axes is within rounding of 1, but
     * camera_ray wants them unit. */
    for (int c = 0; c < 3; c++) {
        float l = sqrtf(m[c] * m[c] + m[4 + c] * m[4 + c] + m[8 + c] * m[8 + c]);
        if (l > 0.0f)
            for (int r = 0; r < 3; r++) m[4 * r + c] /= l;
    }
}

int camera_world_to_raster(const camera_t *cam, const float *m, vec3 p, float *fx, float *fy) {
    vec3 d = v3(p.x - m[3], p.y - m[7], p.z - m[11]);
    /* Unit axes: the inverse rotation is the transpose. */
    float x = m[0] * d.x + m[4] * d.y + m[8] * d.z;
    float y = m[1] * d.x + m[5] * d.y + m[9] * d.z;
    float z = m[2] * d.x + m[6] * d.y + m[10] * d.z;
    if (cam->type == CAMERA_PANORAMA) return 0;
    if (cam->type == CAMERA_PERSPECTIVE) {
        if (!(z < 0.0f)) return 0;
        x /= -z;
        y /= -z;
    }
    *fx = (x - cam->left) / (cam->right - cam->left) * (float)cam->width;
    *fy = (y - cam->bottom) / (cam->top - cam->bottom) * (float)cam->height;
    return isfinite(*fx) && isfinite(*fy);
}
