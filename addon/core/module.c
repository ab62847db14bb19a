/* The Python binding, nothing else: buffers in, validation, a Scene object
 * whose render_tile releases the GIL. The entry points only the tests and
 * benchmarks call live in testing.c, as the submodule _core.testing. */

#include <stdlib.h>

#include "binding.h"
#include "microfacet.h"

/* ---- buffers ----------------------------------------------------------- */

int get_buffer(PyObject *obj, const char *name, char kind, int writable, Py_buffer *view, Py_ssize_t *count) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous%s buffer", name,
                     writable ? " writable" : "");
        return -1;
    }
    const char *fmt = view->format ? view->format : "B";
    char c = fmt[0];
    if (c == '<' || c == '=' || c == '@') c = fmt[1];
    int ok = view->itemsize == 4 &&
             ((kind == 'f' && c == 'f') || (kind == 'i' && (c == 'i' || (c == 'l' && sizeof(long) == 4))));
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: expected %s items, got format '%s'", name,
                     kind == 'f' ? "float32" : "int32", fmt);
        PyBuffer_Release(view);
        return -1;
    }
    *count = view->len / 4;
    return 0;
}

void release_buffers(Py_buffer *views, int n) {
    for (int i = 0; i < n; i++) PyBuffer_Release(&views[i]);
}

int get_buffers(const buffer_spec *spec, int n, Py_buffer *views, Py_ssize_t *counts) {
    for (int i = 0; i < n; i++)
        if (get_buffer(spec[i].obj, spec[i].name, spec[i].kind, spec[i].writable, &views[i], &counts[i])) {
            release_buffers(views, i);
            return -1;
        }
    return 0;
}

/* A C-contiguous buffer of one-byte items: uint8 ('B'), or bool ('?') too
 * if allow_bool. Any other item (an int32 mask, say) would be misread byte
 * by byte, so it is refused by name. */
static int get_byte_buffer(PyObject *obj, const char *name, int allow_bool, Py_buffer *view) {
    const char *want = allow_bool ? "uint8 or bool" : "uint8";
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous buffer of %s items", name, want);
        return -1;
    }
    const char *fmt = view->format ? view->format : "B";
    if (fmt[0] == '<' || fmt[0] == '>' || fmt[0] == '=' || fmt[0] == '@' || fmt[0] == '!') fmt++;
    if (view->itemsize != 1 || fmt[1] != '\0' || !(fmt[0] == 'B' || (allow_bool && fmt[0] == '?'))) {
        PyErr_Format(PyExc_TypeError, "%s: expected %s items, got format '%s'", name, want,
                     view->format ? view->format : "B");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* ---- scene ------------------------------------------------------------- */

static void scene_free(scene_t *sc) {
    if (!sc) return;
    bvh_free(&sc->bvh);
    instance_set_free(&sc->instances);
    free(sc->camera.motion);
    free(sc->camera.shutter);
    free(sc->tri_material);
    free(sc->tri_light);
    free(sc->tri_flags);
    free(sc->tri_link);
    free(sc->light_group);
    free(sc->portals);
    free(sc->tri_object);
    free(sc->instance_object);
    free(sc->object_ids);
    free(sc->material_ids);
    free(sc->material_aovs);
    free(sc->normals);
    free(sc->materials);
    free(sc->uvs);
    free(sc->tangents);
    free(sc->tri_transform);
    free(sc->object_transforms);
    free(sc->object_coords);
    free(sc->colors);
    free(sc->generated);
    for (int32_t i = 0; i < sc->texture_count; i++) free(sc->textures[i].rgb);
    free(sc->textures);
    free(sc->svm.code);
    free(sc->svm.offset);
    free(sc->aov_svm.code);
    free(sc->aov_svm.offset);
    free(sc->caustic_targets);
    environment_free(&sc->env);
    light_set_free(&sc->lights);
    volume_set_free_grids(&sc->volumes);
    free(sc->volumes.volumes);
    free(sc->volumes.material_volume);
    free(sc->volumes.code);
    free(sc);
}

/* A camera from a row in world space (camera.h), relative to origin: the
 * translation is subtracted in double before it is rounded to float. */
static int camera_from_world_row(camera_t *cam, const float *row, int n, const double origin[3], int width,
                                 int height) {
    float p[CAMERA_FLOATS];
    if (!camera_row_size_ok(n)) return -1;
    memcpy(p, row, sizeof(float) * (size_t)n);
    for (int k = 0; k < 3; k++) p[4 * k + 3] = (float)((double)row[4 * k + 3] - origin[k]);
    return camera_init(cam, p, n, width, height);
}

/* Copies, validates and builds. Returns NULL with a Python error set. */
static scene_t *scene_build(const float *vert, Py_ssize_t nv, const int32_t *tris, Py_ssize_t nt,
                            const int32_t *tri_mat, const float *mats, Py_ssize_t nm,
                            const float *normals, const int32_t *normal_index, Py_ssize_t normal_rows,
                            const float *uvs, const float *tangents, const uint8_t *tri_flags,
                            const float *light_rows, Py_ssize_t nl,
                            const float *cam, int ncam, const double origin[3], int width, int height,
                            const float *world, settings_t settings, int64_t *bytes) {
    scene_t *sc = calloc(1, sizeof(scene_t));
    int32_t *keep = NULL, *by_input = NULL;
    if (!sc) return (scene_t *)PyErr_NoMemory();
    /* The indices are validated, then read again by the build with the GIL
     * released, when the caller may write them: both read one private copy. */
    int32_t *own_tris = malloc(sizeof(int32_t) * 3 * (size_t)(nt > 0 ? nt : 1));
    int32_t *own_mat = malloc(sizeof(int32_t) * (size_t)(nt > 0 ? nt : 1));
    if (!own_tris || !own_mat) { PyErr_NoMemory(); goto fail; }
    if (nt > 0) {
        memcpy(own_tris, tris, sizeof(int32_t) * 3 * (size_t)nt);
        memcpy(own_mat, tri_mat, sizeof(int32_t) * (size_t)nt);
    }
    tris = own_tris;
    tri_mat = own_mat;
    atomic_init(&sc->cancel, 0);
    sc->settings = settings;
    memcpy(sc->origin, origin, sizeof(sc->origin));
    if (camera_from_world_row(&sc->camera, cam, ncam, origin, width, height) != 0) {
        PyErr_SetString(PyExc_ValueError, "camera: non-finite or empty view plane, or bad resolution");
        goto fail;
    }
    for (int c = 0; c < 3; c++)
        if (!isfinite(world[c]) || world[c] < 0.0f) {
            PyErr_SetString(PyExc_ValueError, "world: colour must be finite and non-negative");
            goto fail;
        }
    if (environment_build(&sc->env, ENV_CONSTANT, v3(world[0], world[1], world[2]), NULL, 0, 0) != 0) {
        PyErr_NoMemory();
        goto fail;
    }

    sc->material_count = (int32_t)nm;
    sc->materials = malloc(sizeof(material_t) * (size_t)(nm > 0 ? nm : 1));
    if (!sc->materials) { PyErr_NoMemory(); goto fail; }
    for (Py_ssize_t i = 0; i < nm; i++)
        if (material_from_row(&sc->materials[i], mats + MATERIAL_FLOATS * i) != 0) {
            PyErr_Format(PyExc_ValueError, "material %zd: non-finite value, bad lobe count or lobe type", i);
            goto fail;
        }

    /* The input order of the kept triangles and its inverse are needed
     * only to list emissive triangles (below): not made for a scene whose
     * materials emit nothing. */
    int emitters = 0;
    for (Py_ssize_t i = 0; i < nm; i++) emitters |= !visblack(sc->materials[i].emission);
    if (emitters) {
        keep = malloc(sizeof(int32_t) * (size_t)(nt > 0 ? nt : 1));
        by_input = malloc(sizeof(int32_t) * (size_t)(nt > 0 ? nt : 1));
        if (!keep || !by_input) { PyErr_NoMemory(); goto fail; }
    }
    int32_t kept = 0, bad = 0;
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = bvh_build_mesh(&sc->bvh, vert, (int32_t)nv, tris, (int32_t)nt, tri_mat, (int32_t)nm, keep, &kept,
                        &sc->dropped_nonfinite, &sc->dropped_degenerate, &bad);
    Py_END_ALLOW_THREADS
    if (rc == BVH_BAD_MATERIAL) {
        PyErr_Format(PyExc_ValueError, "triangle %d: material index %d out of range [0, %zd)", bad, tri_mat[bad], nm);
        goto fail;
    }
    if (rc == BVH_BAD_VERTEX) {
        int32_t vi = 0;
        for (int c = 0; c < 3; c++)
            if (tris[3 * (size_t)bad + c] < 0 || tris[3 * (size_t)bad + c] >= nv) { vi = tris[3 * (size_t)bad + c]; break; }
        PyErr_Format(PyExc_ValueError, "triangle %d: vertex index %d out of range [0, %zd)", bad, vi, nv);
        goto fail;
    }
    if (rc != 0) { PyErr_NoMemory(); goto fail; }

    /* Read with the GIL held from here on, as the copies below. */
    for (Py_ssize_t i = 0; normal_index && i < 3 * nt; i++)
        if (normal_index[i] < 0 || normal_index[i] >= normal_rows) {
            PyErr_Format(PyExc_ValueError, "normal_index: triangle %zd: row %d out of range [0, %zd)", i / 3,
                         normal_index[i], normal_rows);
            goto fail;
        }

    /* Per-triangle data in BVH leaf order, so a hit indexes it directly. */
    size_t nk = (size_t)(kept > 0 ? kept : 1);
    sc->tri_material = malloc(sizeof(int32_t) * nk);
    if (!sc->tri_material) { PyErr_NoMemory(); goto fail; }
    if (normals) {
        sc->normals = malloc(sizeof(float) * 9 * nk);
        if (!sc->normals) { PyErr_NoMemory(); goto fail; }
    }
    if (uvs) {
        sc->uvs = malloc(sizeof(float) * 6 * nk);
        if (!sc->uvs) { PyErr_NoMemory(); goto fail; }
    }
    if (tangents) {
        sc->tangents = malloc(sizeof(float) * 12 * nk);
        if (!sc->tangents) { PyErr_NoMemory(); goto fail; }
    }
    if (tri_flags) {
        sc->tri_flags = malloc(nk);
        if (!sc->tri_flags) { PyErr_NoMemory(); goto fail; }
    }
    int holdouts = 0;
    int32_t emissive = 0;
    for (int32_t k = 0; k < kept; k++) {
        int32_t src = sc->bvh.tri_index[k];  /* leaf order -> input triangle */
        if (by_input) by_input[src] = k;  /* input triangle -> leaf, for the lights below (in input order) */
        sc->tri_material[k] = tri_mat[src];
        if (normal_index)  /* rows shared by corners (a vertex's normal): gathered here, in leaf order */
            for (int c = 0; c < 3; c++)
                memcpy(sc->normals + 9 * (size_t)k + 3 * c, normals + 3 * (size_t)normal_index[3 * (size_t)src + c],
                       3 * sizeof(float));
        else if (normals)
            memcpy(sc->normals + 9 * (size_t)k, normals + 9 * (size_t)src, 9 * sizeof(float));
        if (uvs) {
            memcpy(sc->uvs + 6 * (size_t)k, uvs + 6 * (size_t)src, 6 * sizeof(float));
            for (int c = 0; c < 6; c++)
                if (!isfinite(sc->uvs[6 * (size_t)k + c])) sc->uvs[6 * (size_t)k + c] = 0.0f;
        }
        if (tangents)
            sc->dropped_tangents += copy_tangents(sc->tangents + 12 * (size_t)k, tangents + 12 * (size_t)src);
        if (!visblack(sc->materials[tri_mat[src]].emission)) emissive++;
        if (tri_flags) {
            uint8_t f = tri_flags[src] & (VIS_ALL | TRI_HOLDOUT | TRI_CATCHER);
            sc->tri_flags[k] = f;
            sc->vis_filtered |= (f & VIS_ALL) != VIS_ALL;
            holdouts |= (f & TRI_HOLDOUT) != 0;
            sc->any_catcher |= (f & TRI_CATCHER) != 0;
        }
    }
    if (sc->tri_flags && !sc->vis_filtered && !holdouts && !sc->any_catcher) {
        /* Only what the scene uses is stored. */
        free(sc->tri_flags);
        sc->tri_flags = NULL;
    }

    /* Lights: the exported ones, then every emissive triangle in input
     * order, so the light list (and the image of a seed) does not depend on
     * the BVH's leaf order. */
    sc->lights.lights = malloc(sizeof(light_t) * (size_t)(nl + emissive > 0 ? nl + emissive : 1));
    if (!sc->lights.lights) { PyErr_NoMemory(); goto fail; }
    int32_t nlights = 0;
    for (Py_ssize_t i = 0; i < nl; i++) {
        if (light_from_row(&sc->lights.lights[nlights], light_rows + LIGHT_FLOATS * i) == 0) nlights++;
        else sc->dropped_lights++;
    }
    for (int32_t q = 0; q < kept && emissive > 0; q++) {
        int32_t k = by_input[keep[q]];
        vec3 e = sc->materials[sc->tri_material[k]].emission;
        if (visblack(e)) continue;
        const float *t = sc->bvh.tri_verts + 9 * (size_t)k;
        light_t *l = &sc->lights.lights[nlights];
        memset(l, 0, sizeof(*l));
        l->type = LIGHT_TRIANGLE;
        l->prim = k;
        l->light_mask = l->shadow_mask = LIGHT_LINK_ALL;
        l->color = e;
        l->p = v3(t[0], t[1], t[2]);
        l->u = vsub(v3(t[3], t[4], t[5]), l->p);
        l->v = vsub(v3(t[6], t[7], t[8]), l->p);
        vec3 c = vcross(l->u, l->v);
        float len = vlen(c);
        l->n = vscale(c, 1.0f / len);
        l->area = 0.5f * len;
        if (!(l->area > 0.0f) || !isfinite(l->area)) continue;
        /* Its object's ray visibility, as Cycles' light_object_shader_flags. */
        if (sc->tri_flags) l->hidden = (uint32_t)(~sc->tri_flags[k]) & LIGHT_RAY_BITS;
        if (!sc->tri_light) {
            sc->tri_light = malloc(sizeof(int32_t) * nk);
            if (!sc->tri_light) { PyErr_NoMemory(); goto fail; }
            for (int32_t q = 0; q < kept; q++) sc->tri_light[q] = -1;
        }
        sc->tri_light[k] = nlights++;
    }
    free(by_input);
    by_input = NULL;
    sc->lights.count = nlights;  /* their selection is built with the whole scene: scene_build_lights */
    free(keep);
    free(own_tris);
    free(own_mat);

    *bytes = (int64_t)sizeof(scene_t) + bvh_node_bytes(&sc->bvh) +
             (int64_t)kept * (9 * 4 + 4 + 4 + (normals ? 36 : 0) + (uvs ? 24 : 0) + (tangents ? 48 : 0) + (sc->tri_light ? 4 : 0) +
                                 (sc->tri_flags ? 1 : 0)) +
             (int64_t)nm * (int64_t)sizeof(material_t) +
             (int64_t)nlights * (int64_t)(sizeof(light_t) + 8);
    return sc;
fail:
    free(keep);
    free(by_input);
    free(own_tris);
    free(own_mat);
    scene_free(sc);
    return NULL;
}

/* ---- images, environment and caustic targets ---------------------------- */

/* Copies a float32 RGB buffer of width * height * count texels. */
static float *copy_pixels(PyObject *o, const char *name, Py_ssize_t texels) {
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o, name, 'f', 0, &b, &n)) return NULL;
    float *px = NULL;
    if (n != 3 * texels) {
        PyErr_Format(PyExc_ValueError, "%s: %zd floats, expected %zd (RGB)", name, n, 3 * texels);
    } else if (!(px = malloc(sizeof(float) * 3 * (size_t)texels))) {
        PyErr_NoMemory();
    } else {
        const float *src = b.buf;
        /* Non-finite or negative texels would poison every estimate using them. */
        for (Py_ssize_t i = 0; i < 3 * texels; i++) px[i] = isfinite(src[i]) && src[i] > 0.0f ? src[i] : 0.0f;
    }
    PyBuffer_Release(&b);
    return px;
}

/* A sequence of (width, height, pixels[, wrap[, interp[, srgb[, tile,
 * tiles]]]]) into *out (count images, each owning its pixels): wrap one of
 * the bits of `wraps` (1 << WRAP_*), INTERP_*, srgb 0 or 1, a UDIM tile's
 * number (1001 to 2000, else 0) and on a UDIM image's first tile how many
 * tiles from it make the image (texture.h). */
static int parse_images(PyObject *o, const char *what, unsigned wraps, image_t **out, int32_t *count,
                        int64_t *bytes) {
    PyObject *seq = PySequence_Fast(o, "textures: expected a sequence of (width, height, pixels)");
    if (!seq) return -1;
    Py_ssize_t n = PySequence_Size(seq);
    *out = calloc((size_t)(n > 0 ? n : 1), sizeof(image_t));
    if (!*out) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PySequence_GetItem(seq, i);
        int w, h, wrap = WRAP_REPEAT, interp = INTERP_LINEAR, srgb = 0, tile = 0, tiles = 0;
        PyObject *px;
        int ok = item && PyArg_ParseTuple(item, "iiO|iiiii", &w, &h, &px, &wrap, &interp, &srgb, &tile, &tiles) &&
                 w > 0 && h > 0 && wrap >= 0 && wrap < 16 && (wraps >> wrap & 1u) &&
                 interp >= INTERP_LINEAR && interp <= INTERP_CUBIC && (srgb == 0 || srgb == 1) &&
                 (tile == 0 || (tile >= 1001 && tile <= 2000)) && tiles >= 0 && tiles <= n - i &&
                 (tiles == 0 || tile != 0);
        if (ok) {
            (*out)[i] = (image_t){w, h, copy_pixels(px, what, (Py_ssize_t)w * h), wrap, interp, srgb, tile, tiles};
            ok = (*out)[i].rgb != NULL;
            *count = (int32_t)i + 1;
            *bytes += 12 * (int64_t)w * h;
        } else if (!PyErr_Occurred()) {
            PyErr_Format(PyExc_ValueError, "%s %zd: width and height must be positive, a wrap it may have, "
                         "interp 0 to 2, srgb 0 or 1, a tile 0 or 1001 to 2000 with at most the tiles left",
                         what, i);
        }
        Py_XDECREF(item);
        if (!ok) { Py_DECREF(seq); return -1; }
    }
    Py_DECREF(seq);
    return 0;
}

/* textures: the Image Textures' images, each with its extension (WRAP_*
 * but the equirect map's). */
static int scene_add_textures(scene_t *sc, PyObject *o, int64_t *bytes) {
    if (o == Py_None) return 0;
    unsigned wraps = 1u << WRAP_REPEAT | 1u << WRAP_EXTEND | 1u << WRAP_CLIP | 1u << WRAP_MIRROR;
    return parse_images(o, "texture", wraps, &sc->textures, &sc->texture_count, bytes);
}

/* A world program: (3, map_resolution, program, textures, sun): program one
 * int32 shader program (svm.h) whose lobe 0 colour is the radiance,
 * textures as Scene's (wrap 2: equirect), sun None or (x, y, z, half_angle). */
static int scene_add_world_program(scene_t *sc, PyObject *o, int64_t *bytes) {
    int kind, res;
    PyObject *o_prog, *o_tex, *o_sun;
    if (!PyArg_ParseTuple(o, "iiOOO", &kind, &res, &o_prog, &o_tex, &o_sun)) return -1;
    if (res < 8 || res > 16384) {
        PyErr_SetString(PyExc_ValueError, "environment: map resolution must be in [8, 16384]");
        return -1;
    }
    float sun[4] = {0, 0, 0, 0};
    if (o_sun != Py_None && !PyArg_ParseTuple(o_sun, "ffff", &sun[0], &sun[1], &sun[2], &sun[3])) return -1;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o_prog, "environment program", 'i', 0, &b, &n)) return -1;
    const char *why = NULL;
    int32_t zero = 0;
    int32_t *program = NULL;
    if (svm_validate(b.buf, n, &zero, 1, &why) != 0) {
        PyErr_Format(PyExc_ValueError, "environment program: %s", why);
    } else if (!(program = malloc(sizeof(int32_t) * (size_t)(n > 0 ? n : 1)))) {
        PyErr_NoMemory();
    } else {
        memcpy(program, b.buf, sizeof(int32_t) * (size_t)n);
    }
    PyBuffer_Release(&b);
    if (!program) return -1;
    image_t *textures = NULL;
    int32_t count = 0;
    if (parse_images(o_tex, "environment texture", 1u << WRAP_REPEAT | 1u << WRAP_EXTEND | 1u << WRAP_EQUIRECT,
                     &textures, &count, bytes) != 0) {
        for (int32_t i = 0; i < count; i++) free(textures[i].rgb);
        free(textures);
        free(program);
        return -1;
    }
    vec3 c = sc->env.color;
    environment_free(&sc->env);
    if (environment_build_program(&sc->env, program, textures, count, res, v3(sun[0], sun[1], sun[2]),
                                  isfinite(sun[3]) ? sun[3] : 0.0f) != 0) {
        PyErr_NoMemory();
        return -1;
    }
    sc->env.color = c;
    *bytes += 4 * (int64_t)n + 12 * (int64_t)sc->env.dist.nu * sc->env.dist.nv;
    return 0;
}

/* environment: None, or (kind, width, height, pixels), kind 1 equirect
 * (width x height), 2 cubemap (six width x width faces in a row), or a
 * world program (scene_add_world_program). */
static int scene_add_environment(scene_t *sc, PyObject *o, int64_t *bytes) {
    if (o != Py_None) {
        if (PyTuple_Check(o) && PyTuple_Size(o) == 5) return scene_add_world_program(sc, o, bytes);
        int kind, w, h;
        PyObject *px;
        if (!PyArg_ParseTuple(o, "iiiO", &kind, &w, &h, &px)) return -1;
        if ((kind != ENV_EQUIRECT && kind != ENV_CUBEMAP) || w <= 0 || h <= 0 || (kind == ENV_CUBEMAP && h != 6 * w)) {
            PyErr_SetString(PyExc_ValueError, "environment: (1, width, height, pixels) or (2, size, 6 * size, pixels)");
            return -1;
        }
        float *pixels = copy_pixels(px, "environment", (Py_ssize_t)w * h);
        if (!pixels) return -1;
        vec3 c = sc->env.color;
        environment_free(&sc->env);
        if (environment_build(&sc->env, kind, c, pixels, w, kind == ENV_CUBEMAP ? w : h) != 0) {
            PyErr_NoMemory();
            return -1;
        }
        *bytes += 12 * (int64_t)w * h + 12 * (int64_t)sc->env.dist.nu * sc->env.dist.nv;
    }
    return 0;
}

/* caustic_targets: float32 (k, 4) centre and radius of refractive objects. */
static int scene_add_caustic_targets(scene_t *sc, PyObject *o) {
    if (o == Py_None) return 0;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o, "caustic_targets", 'f', 0, &b, &n)) return -1;
    int rc = 0;
    if (n % 4) {
        PyErr_SetString(PyExc_ValueError, "caustic_targets: 4 floats (centre, radius) a target");
        rc = -1;
    } else if (n > 0) {
        const float *t = b.buf;
        sc->caustic_targets = malloc(sizeof(caustic_target_t) * (size_t)(n / 4));
        if (!sc->caustic_targets) { PyErr_NoMemory(); rc = -1; }
        for (Py_ssize_t i = 0; rc == 0 && i < n / 4; i++) {
            const float *r = t + 4 * i;
            if (isfinite(r[0]) && isfinite(r[1]) && isfinite(r[2]) && isfinite(r[3]) && r[3] > 0.0f)
                sc->caustic_targets[sc->caustic_count++] = (caustic_target_t){v3(r[0], r[1], r[2]), r[3]};
        }
    }
    PyBuffer_Release(&b);
    return rc;
}

/* ---- objects: the transforms object-space nodes read ------------------- */

/* object_transforms (float32 9k: rows of each object's 3x3 object-to-world
 * part) and tri_transform (int32, one an input triangle), both or neither;
 * kept in BVH leaf order as the other per-triangle arrays. */
static int scene_add_objects(scene_t *sc, PyObject *o_obj, PyObject *o_tobj, Py_ssize_t nt, int64_t *bytes) {
    if (o_obj == Py_None && o_tobj == Py_None) return 0;
    if (o_obj == Py_None || o_tobj == Py_None) {
        PyErr_SetString(PyExc_TypeError, "object_transforms and tri_transform go together");
        return -1;
    }
    buffer_spec spec[2] = {{o_obj, "object_transforms", 'f', 0}, {o_tobj, "tri_transform", 'i', 0}};
    Py_buffer v[2];
    Py_ssize_t n[2];
    if (get_buffers(spec, 2, v, n)) return -1;
    int rc = -1;
    const float *m = v[0].buf;
    const int32_t *t = v[1].buf;
    int32_t kept = sc->bvh.tri_count;
    Py_ssize_t count = n[0] / 9;
    if (n[0] % 9 || count > INT32_MAX) {
        PyErr_Format(PyExc_ValueError, "object_transforms: %zd floats, expected 9 an object", n[0]);
        goto done;
    }
    for (Py_ssize_t i = 0; i < n[0]; i++)
        if (!isfinite(m[i])) { PyErr_SetString(PyExc_ValueError, "object_transforms: non-finite transform"); goto done; }
    if (n[1] != nt) {
        PyErr_Format(PyExc_ValueError, "tri_transform: %zd entries, expected one a triangle (%zd)", n[1], nt);
        goto done;
    }
    sc->object_transforms = malloc(sizeof(float) * (size_t)(n[0] > 0 ? n[0] : 1));
    sc->tri_transform = malloc(sizeof(int32_t) * (size_t)(kept > 0 ? kept : 1));
    if (!sc->object_transforms || !sc->tri_transform) { PyErr_NoMemory(); goto done; }
    if (n[0] > 0) memcpy(sc->object_transforms, m, sizeof(float) * (size_t)n[0]);
    sc->object_transform_count = (int32_t)count;
    for (int32_t k = 0; k < kept; k++) {
        int32_t o = t[sc->bvh.tri_index[k]];
        if (o < 0 || o >= count) {
            PyErr_Format(PyExc_ValueError, "tri_transform: object index %d out of range [0, %zd)", o, count);
            goto done;
        }
        sc->tri_transform[k] = o;
    }
    *bytes += (int64_t)n[0] * 4 + (int64_t)kept * 4;
    rc = 0;
done:
    release_buffers(v, 2);
    return rc;
}

/* A per-triangle row of 12 floats in input order (colors: RGBA per corner;
 * generated: mesh.py's generated_maps) into *dst in leaf order; a non-finite
 * value becomes 0, but with keep_nan a NaN first float (generated: no map)
 * stays NaN. */
static int scene_add_rows12(scene_t *sc, PyObject *o, Py_ssize_t nt, const char *name, int keep_nan, float **dst,
                            int64_t *bytes) {
    if (o == Py_None) return 0;
    buffer_spec spec[1] = {{o, name, 'f', 0}};
    Py_buffer v[1];
    Py_ssize_t n[1];
    if (get_buffers(spec, 1, v, n)) return -1;
    int rc = -1;
    int32_t kept = sc->bvh.tri_count;
    if (n[0] != 12 * nt) {
        PyErr_Format(PyExc_ValueError, "%s: %zd floats, expected 12 a triangle (%zd)", name, n[0], 12 * nt);
        goto done;
    }
    float *out = *dst = malloc(sizeof(float) * 12 * (size_t)(kept > 0 ? kept : 1));
    if (!out) { PyErr_NoMemory(); goto done; }
    const float *c = v[0].buf;
    for (int32_t k = 0; k < kept; k++) {
        const float *src = c + 12 * (size_t)sc->bvh.tri_index[k];
        float *row = out + 12 * (size_t)k;
        for (int i = 0; i < 12; i++) row[i] = isfinite(src[i]) ? src[i] : 0.0f;
        if (keep_nan && isnan(src[0])) row[0] = NAN;
    }
    *bytes += (int64_t)kept * 48;
    rc = 0;
done:
    release_buffers(v, 1);
    return rc;
}

/* object_coords (float32, SVM_OBJECT_COORDS floats a row): per flattened
 * object (object_transforms' rows, none without them) then per instance (in
 * the caller's order) its world-to-object 3x4 transform and its mesh's
 * texture space as Generated = object * scale + offset (scene.h). */
static int scene_add_object_coords(scene_t *sc, PyObject *o, Py_ssize_t ninst, int64_t *bytes) {
    if (o == Py_None) return 0;
    Py_buffer v;
    Py_ssize_t n;
    if (get_buffer(o, "object_coords", 'f', 0, &v, &n)) return -1;
    int rc = -1;
    const float *m = v.buf;
    Py_ssize_t rows = (Py_ssize_t)sc->object_transform_count + ninst;
    if (n != rows * SVM_OBJECT_COORDS) {
        PyErr_Format(PyExc_ValueError, "object_coords: %zd floats, expected %d for each of %zd objects and instances",
                     n, SVM_OBJECT_COORDS, rows);
        goto done;
    }
    for (Py_ssize_t i = 0; i < n; i++)
        if (!isfinite(m[i])) { PyErr_SetString(PyExc_ValueError, "object_coords: non-finite value"); goto done; }
    sc->object_coords = malloc(sizeof(float) * (size_t)(n > 0 ? n : 1));
    if (!sc->object_coords) { PyErr_NoMemory(); goto done; }
    if (n > 0) memcpy(sc->object_coords, m, sizeof(float) * (size_t)n);
    sc->object_coord_count = (int32_t)rows;
    *bytes += (int64_t)n * 4;
    rc = 0;
done:
    PyBuffer_Release(&v);
    return rc;
}

/* ---- object identities ------------------------------------------------- */

/* A float32 table of rows of `width` floats, copied; NULL and 0 rows for None. */
static int copy_rows(PyObject *o, const char *name, int width, float **out, Py_ssize_t *rows) {
    *out = NULL;
    *rows = 0;
    if (o == Py_None) return 0;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o, name, 'f', 0, &b, &n)) return -1;
    int rc = 0;
    if (n % width) {
        PyErr_Format(PyExc_ValueError, "%s: %d floats a row, got %zd floats", name, width, n);
        rc = -1;
    } else if (n > 0) {
        *out = malloc(sizeof(float) * (size_t)n);
        if (!*out) { PyErr_NoMemory(); rc = -1; }
        else memcpy(*out, b.buf, sizeof(float) * (size_t)n);
        for (Py_ssize_t i = 0; rc == 0 && i < n; i++)
            if (!isfinite((*out)[i])) {
                PyErr_Format(PyExc_ValueError, "%s: non-finite value at %zd", name, i);
                rc = -1;
            }
        *rows = n / width;
    }
    PyBuffer_Release(&b);
    return rc;
}

/* An int32 array of n rows of a table of `rows` rows, copied through map
 * (leaf order -> input index) if given. */
static int copy_row_indices(PyObject *o, const char *name, Py_ssize_t n, const int32_t *map, int32_t count,
                            Py_ssize_t rows, int32_t **out) {
    Py_buffer b;
    Py_ssize_t len;
    if (get_buffer(o, name, 'i', 0, &b, &len)) return -1;
    int rc = 0;
    const int32_t *v = b.buf;
    if (len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd items, expected %zd", name, len, n);
        rc = -1;
    }
    for (Py_ssize_t i = 0; rc == 0 && i < len; i++)
        if (v[i] < 0 || v[i] >= rows) {
            PyErr_Format(PyExc_ValueError, "%s: row %d at %zd out of range [0, %zd)", name, v[i], i, rows);
            rc = -1;
        }
    if (rc == 0) {
        size_t m = (size_t)(map ? count : len);
        *out = malloc(sizeof(int32_t) * (m > 0 ? m : 1));
        if (!*out) { PyErr_NoMemory(); rc = -1; }
        for (size_t k = 0; rc == 0 && k < m; k++) (*out)[k] = v[map ? map[k] : (int32_t)k];
    }
    PyBuffer_Release(&b);
    return rc;
}

/* tri_object (int32 a world triangle, input order), instance_object (int32
 * an instance, caller's order), object_ids (OBJECT_ID_FLOATS a row) and
 * material_ids (MATERIAL_ID_FLOATS a material): all or none. */
static int scene_add_ids(scene_t *sc, Py_ssize_t nt, Py_ssize_t ninst, PyObject *o_to, PyObject *o_io,
                         PyObject *o_oid, PyObject *o_mid, PyObject *o_aov, int64_t *bytes) {
    if (o_to == Py_None && o_io == Py_None && o_oid == Py_None && o_mid == Py_None && o_aov == Py_None) return 0;
    if (o_to == Py_None || o_oid == Py_None || o_mid == Py_None || (o_io == Py_None) != (ninst == 0)) {
        PyErr_SetString(PyExc_TypeError, "tri_object, object_ids, material_ids (and instance_object with "
                                         "instances) go together");
        return -1;
    }
    Py_ssize_t nobj, nmat;
    if (copy_rows(o_oid, "object_ids", OBJECT_ID_FLOATS, &sc->object_ids, &nobj)) return -1;
    if (copy_rows(o_mid, "material_ids", MATERIAL_ID_FLOATS, &sc->material_ids, &nmat)) return -1;
    if (nmat != sc->material_count) {
        PyErr_Format(PyExc_ValueError, "material_ids: %zd rows, expected one a material (%d)", nmat,
                     sc->material_count);
        return -1;
    }
    if (o_aov != Py_None) {
        /* material_aovs: (materials, floats) float32, its width from its shape. */
        Py_ssize_t width = 0;
        PyObject *shape = PyObject_GetAttrString(o_aov, "shape");
        if (shape && PyTuple_Check(shape) && PyTuple_Size(shape) == 2)
            width = PyLong_AsSsize_t(PyTuple_GetItem(shape, 1));
        Py_XDECREF(shape);
        PyErr_Clear();
        if (width < 1 || width > AOV_MAX_FLOATS) {
            PyErr_Format(PyExc_ValueError, "material_aovs: a (materials, 1 to %d) array", AOV_MAX_FLOATS);
            return -1;
        }
        Py_ssize_t rows;
        if (copy_rows(o_aov, "material_aovs", (int)width, &sc->material_aovs, &rows)) return -1;
        if (rows != sc->material_count) {
            PyErr_Format(PyExc_ValueError, "material_aovs: %zd rows, expected one a material (%d)", rows,
                         sc->material_count);
            return -1;
        }
        sc->aov_floats = (int32_t)width;
        *bytes += (int64_t)sizeof(float) * width * rows;
    }
    sc->object_count = (int32_t)nobj;
    if (copy_row_indices(o_to, "tri_object", nt, sc->bvh.tri_index, sc->bvh.tri_count, nobj, &sc->tri_object))
        return -1;
    if (o_io != Py_None) {
        if (copy_row_indices(o_io, "instance_object", ninst, NULL, 0, nobj, &sc->instance_object)) return -1;
        sc->instance_object_count = (int32_t)ninst;
    }
    *bytes += (int64_t)sizeof(int32_t) * (sc->bvh.tri_count + ninst) +
              (int64_t)sizeof(float) * (OBJECT_ID_FLOATS * nobj + MATERIAL_ID_FLOATS * nmat);
    return 0;
}

/* ---- instances ---------------------------------------------------------- */

/* meshes: a sequence of (vertices, triangles, tri_material[, normals[, uvs[, tangents]]]),
 * each validated and built as the world triangles are; instance_mesh (int32
 * k) and instance_transforms (float32 k x 12, object-to-world rows of a 3x4)
 * place them. Any of the three None: no instances. */

/* A curves object's item of `meshes`: ("curves", keys (4 float32 a key: x, y,
 * z, radius), offsets (int32, curves + 1), curve_material (int32 a curve),
 * shape (CURVE_THICK 0, CURVE_RIBBON 1), random (float32 a curve, or None)),
 * built as instance mesh i (curve.h). */
static int curves_mesh(scene_t *sc, PyObject *item, Py_ssize_t i) {
    instance_set_t *is = &sc->instances;
    PyObject *tag, *o_k, *o_off, *o_mat, *o_rnd = Py_None;
    int shape = 0;
    if (!PyArg_ParseTuple(item, "UOOOi|O", &tag, &o_k, &o_off, &o_mat, &shape, &o_rnd) ||
        PyUnicode_CompareWithASCIIString(tag, "curves") != 0) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "mesh %zd: expected ('curves', keys, offsets, curve_material, shape[, random])", i);
        return -1;
    }
    Py_buffer v[4];
    Py_ssize_t c[4] = {0};
    buffer_spec spec[3] = {{o_k, "curve keys", 'f', 0}, {o_off, "curve offsets", 'i', 0},
                           {o_mat, "curve_material", 'i', 0}};
    if (get_buffers(spec, 3, v, c)) return -1;
    int have_rnd = o_rnd != Py_None;
    if (have_rnd && get_buffer(o_rnd, "curve random", 'f', 0, &v[3], &c[3])) { release_buffers(v, 3); return -1; }
    int rc = -1;
    Py_ssize_t nc = c[1] - 1;
    if (c[0] % 4 || nc < 0 || c[2] != nc || (have_rnd && c[3] != nc) || c[0] / 4 > INT32_MAX || nc > INT32_MAX - 1 ||
        (shape != 0 && shape != 1)) {
        PyErr_Format(PyExc_ValueError, "mesh %zd: curves' keys %zd (4k), offsets %zd (curves + 1), curve_material %zd, "
                     "random %zd (a curve each), shape %d (0 or 1)", i, c[0], c[1], c[2], c[3], shape);
    } else {
        int32_t bad = 0;
        int r;
        Py_BEGIN_ALLOW_THREADS
        r = inst_mesh_build_curves(&is->meshes[i], v[0].buf, (int32_t)(c[0] / 4), v[1].buf, (int32_t)nc, v[2].buf,
                                   sc->material_count, have_rnd ? v[3].buf : NULL, shape, &sc->dropped_nonfinite, &bad);
        Py_END_ALLOW_THREADS
        if (r == -1) PyErr_NoMemory();
        else if (r == BVH_BAD_MATERIAL)
            PyErr_Format(PyExc_ValueError, "mesh %zd curve %d: material index out of range [0, %d)", i, bad,
                         sc->material_count);
        else if (r == CURVE_BAD_OFFSETS)
            PyErr_Format(PyExc_ValueError, "mesh %zd curve %d: offsets not ascending within [0, %zd]", i, bad, c[0] / 4);
        rc = r == 0 ? 0 : -1;
        if (rc == 0) is->mesh_count = (int32_t)i + 1;
    }
    release_buffers(v, 3);
    if (have_rnd) PyBuffer_Release(&v[3]);
    return rc;
}

static int scene_add_instances(scene_t *sc, PyObject *o_meshes, PyObject *o_im, PyObject *o_ix, PyObject *o_ms,
                               PyObject *o_mx, int64_t *bytes) {
    if ((o_ms == Py_None) != (o_mx == Py_None) || (o_ms != Py_None && o_im == Py_None)) {
        PyErr_SetString(PyExc_TypeError, "instance_motion_steps and instance_motion go together, with instances");
        return -1;
    }
    if (o_meshes == Py_None && o_im == Py_None && o_ix == Py_None) return 0;
    if (o_meshes == Py_None || o_im == Py_None || o_ix == Py_None) {
        PyErr_SetString(PyExc_TypeError, "meshes, instance_mesh and instance_transforms go together");
        return -1;
    }
    PyObject *seq = PySequence_Fast(o_meshes, "meshes: expected a sequence of (vertices, triangles, tri_material, "
                                              "normals, uvs)");
    if (!seq) return -1;
    Py_ssize_t nmesh = PySequence_Size(seq);
    instance_set_t *is = &sc->instances;
    is->meshes = calloc((size_t)(nmesh > 0 ? nmesh : 1), sizeof(inst_mesh_t));
    if (!is->meshes) { Py_DECREF(seq); PyErr_NoMemory(); return -1; }
    int rc = -1;
    for (Py_ssize_t i = 0; i < nmesh; i++) {
        PyObject *item = PySequence_GetItem(seq, i);
        if (item && PyTuple_Check(item) && PyTuple_Size(item) > 0 && PyUnicode_Check(PyTuple_GetItem(item, 0))) {
            int r = curves_mesh(sc, item, i);
            Py_DECREF(item);
            if (r != 0) goto done;
            continue;
        }
        PyObject *o[8] = {Py_None, Py_None, Py_None, Py_None, Py_None, Py_None, Py_None, Py_None};
        int parsed = item && PyArg_ParseTuple(item, "OOO|OOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                                              &o[7]);
        Py_XDECREF(item);  /* the tuple's items stay alive in the caller's sequence */
        if (!parsed) {
            PyErr_Clear();
            PyErr_Format(PyExc_TypeError, "mesh %zd: expected (vertices, triangles, tri_material[, normals[, uvs"
                                          "[, tangents[, motion_vertices[, motion_normals]]]]])", i);
            goto done;
        }
        /* Deformation motion: motion_vertices, the vertices at each of the
         * shutter's steps (steps x 3n floats, steps in [2, 1024]), and
         * motion_normals, the corner normals at each (steps x 9t), only
         * with them and normals. */
        static const char *names[8] = {"mesh vertices", "mesh triangles", "mesh tri_material", "mesh normals",
                                       "mesh uvs", "mesh tangents", "mesh motion_vertices", "mesh motion_normals"};
        static const char kinds[8] = {'f', 'i', 'i', 'f', 'f', 'f', 'f', 'f'};
        Py_buffer v[8];
        Py_ssize_t c[8] = {0};
        int held[8] = {0}, ok = 1;
        for (int k = 0; k < 8 && ok; k++) {
            if (o[k] == Py_None) { ok = k >= 3; continue; }
            ok = get_buffer(o[k], names[k], kinds[k], 0, &v[k], &c[k]) == 0;
            held[k] = ok;
        }
        if (!ok && !PyErr_Occurred()) PyErr_Format(PyExc_TypeError, "mesh %zd: vertices, triangles, tri_material: buffers", i);
        Py_ssize_t nt = c[1] / 3;
        if (ok && (c[0] % 3 || c[1] % 3 || c[2] != nt || (held[3] && c[3] != 9 * nt) || (held[4] && c[4] != 6 * nt) ||
                   (held[5] && c[5] != 12 * nt) || c[0] / 3 > INT32_MAX || nt > INT32_MAX / 2)) {
            PyErr_Format(PyExc_ValueError, "mesh %zd: array sizes vertices %zd (3n), triangles %zd (3t), tri_material %zd (t), "
                         "normals %zd (9t), uvs %zd (6t), tangents %zd (12t)", i, c[0], c[1], c[2], c[3], c[4], c[5]);
            ok = 0;
        }
        Py_ssize_t msteps = ok && held[6] && c[0] > 0 ? c[6] / c[0] : 0;
        if (ok && (held[6] || held[7]) &&
            (!held[6] || c[0] == 0 || c[6] % c[0] || msteps < 2 || msteps > 1024 ||
             (held[7] && (!held[3] || c[7] != 9 * nt * msteps)))) {
            PyErr_Format(PyExc_ValueError, "mesh %zd: motion_vertices %zd floats, expected 2 to 1024 steps of the %zd "
                         "vertices' 3n; motion_normals %zd (9t a step, with normals)", i, c[6], c[0], c[7]);
            ok = 0;
        }
        if (ok) {
            int32_t bad = 0;
            int r;
            Py_BEGIN_ALLOW_THREADS
            r = inst_mesh_build_motion(&is->meshes[i], v[0].buf, (int32_t)(c[0] / 3), v[1].buf, (int32_t)nt, v[2].buf,
                                       sc->material_count, held[3] ? v[3].buf : NULL, held[4] ? v[4].buf : NULL,
                                       held[5] ? v[5].buf : NULL, held[6] ? v[6].buf : NULL,
                                       held[7] ? v[7].buf : NULL, (int32_t)msteps, &sc->dropped_nonfinite,
                                       &sc->dropped_degenerate, &sc->dropped_tangents, &bad);
            Py_END_ALLOW_THREADS
            if (r == -1) PyErr_NoMemory();
            else if (r == BVH_BAD_VERTEX)
                PyErr_Format(PyExc_ValueError, "mesh %zd triangle %d: vertex index out of range [0, %zd)", i, bad, c[0] / 3);
            else if (r == BVH_BAD_MATERIAL)
                PyErr_Format(PyExc_ValueError, "mesh %zd triangle %d: material index out of range [0, %d)", i, bad,
                             sc->material_count);
            ok = r == 0;
            if (ok) is->mesh_count = (int32_t)i + 1;
        }
        for (int k = 0; k < 8; k++)
            if (held[k]) PyBuffer_Release(&v[k]);
        if (!ok) goto done;
    }
    Py_buffer bm, bx;
    Py_ssize_t nim, nix;
    if (get_buffer(o_im, "instance_mesh", 'i', 0, &bm, &nim)) goto done;
    if (get_buffer(o_ix, "instance_transforms", 'f', 0, &bx, &nix)) { PyBuffer_Release(&bm); goto done; }
    /* Transform motion: steps (int32 an instance, 0 or 1 still) and their
     * transforms (12 floats a step, relative to the origin as the others). */
    Py_buffer bs, bmx;
    Py_ssize_t nms = 0, nmx = 0;
    int have_motion = o_ms != Py_None;
    int32_t *steps = NULL;
    if (have_motion) {
        if (get_buffer(o_ms, "instance_motion_steps", 'i', 0, &bs, &nms)) {
            PyBuffer_Release(&bm); PyBuffer_Release(&bx); goto done;
        }
        if (get_buffer(o_mx, "instance_motion", 'f', 0, &bmx, &nmx)) {
            PyBuffer_Release(&bs); PyBuffer_Release(&bm); PyBuffer_Release(&bx); goto done;
        }
    }
    int64_t total = 0;
    if (have_motion && nms == nim) {
        steps = malloc(sizeof(int32_t) * (size_t)(nim > 0 ? nim : 1));  /* one read of the caller's array */
        if (steps) memcpy(steps, bs.buf, sizeof(int32_t) * (size_t)nim);
        for (Py_ssize_t i = 0; steps && i < nim; i++) {
            if (steps[i] < 0 || steps[i] > 1024) { total = -1; break; }
            if (steps[i] >= 2) total += steps[i];
        }
    }
    if (nix != 12 * nim || nim > INT32_MAX / 2) {
        PyErr_Format(PyExc_ValueError, "instance_transforms: %zd floats, expected 12 an instance (%zd)", nix, nim);
    } else if (have_motion && !steps && nms == nim) {
        PyErr_NoMemory();
    } else if (have_motion && (nms != nim || total < 0 || nmx != 12 * total)) {
        PyErr_Format(PyExc_ValueError, "instance_motion_steps: %zd, expected one in [0, 1024] an instance (%zd); "
                     "instance_motion: %zd floats, expected 12 a step", nms, nim, nmx);
    } else {
        int r;
        Py_BEGIN_ALLOW_THREADS
        r = instance_set_build_motion(is, bm.buf, bx.buf, (int32_t)nim, total > 0 ? steps : NULL,
                                      total > 0 ? bmx.buf : NULL);
        Py_END_ALLOW_THREADS
        if (r != 0) PyErr_NoMemory();
        else rc = 0;
    }
    free(steps);
    if (have_motion) { PyBuffer_Release(&bs); PyBuffer_Release(&bmx); }
    PyBuffer_Release(&bm);
    PyBuffer_Release(&bx);
    if (rc != 0) goto done;
    *bytes += instance_set_bytes(is);
done:
    Py_DECREF(seq);
    return rc;
}

/* Camera motion: float32 steps x 12, camera-to-world rows in world space as
 * the camera row's first 12 floats; None or one step: a still camera. */
static int scene_add_camera_motion(scene_t *sc, PyObject *o_cm, const double origin[3], int64_t *bytes) {
    if (o_cm == Py_None) return 0;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o_cm, "camera_motion", 'f', 0, &b, &n)) return -1;
    int rc = -1;
    int32_t steps = (int32_t)(n / 12);
    if (n % 12 || n / 12 > 1024) {
        PyErr_Format(PyExc_ValueError, "camera_motion: %zd floats, expected 12 a step, at most 1024 steps", n);
    } else if (steps < 2) {
        rc = 0;
    } else {
        float *x = malloc(sizeof(float) * (size_t)n);
        sc->camera.motion = malloc(sizeof(motion_xfm_t) * (size_t)steps);
        if (!x || !sc->camera.motion) {
            PyErr_NoMemory();
        } else {
            memcpy(x, b.buf, sizeof(float) * (size_t)n);
            for (int32_t k = 0; k < steps; k++)
                for (int r = 0; r < 3; r++) x[12 * k + 4 * r + 3] = (float)((double)x[12 * k + 4 * r + 3] - origin[r]);
            if (motion_decompose(x, steps, sc->camera.motion) != 0) {
                PyErr_SetString(PyExc_ValueError, "camera_motion: a non-finite or singular transform");
            } else {
                sc->camera.motion_steps = steps;
                *bytes += (int64_t)sizeof(motion_xfm_t) * steps;
                rc = 0;
            }
        }
        free(x);
        if (rc != 0) { free(sc->camera.motion); sc->camera.motion = NULL; }
    }
    PyBuffer_Release(&b);
    return rc;
}

/* The shutter curve's table: float32, at least 2 values in [0, 1], not
 * decreasing (an inverse CDF); None: a box shutter. */
static int scene_add_shutter(scene_t *sc, PyObject *o, int64_t *bytes) {
    if (o == Py_None) return 0;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o, "shutter_table", 'f', 0, &b, &n)) return -1;
    int rc = -1;
    float *t = n >= 2 && n <= 65536 ? malloc(sizeof(float) * (size_t)n) : NULL;
    if (t) {
        memcpy(t, b.buf, sizeof(float) * (size_t)n);
        int ok = 1;
        for (Py_ssize_t i = 0; i < n && ok; i++)
            ok = t[i] >= 0.0f && t[i] <= 1.0f && (i == 0 || t[i] >= t[i - 1]);
        if (ok) {
            sc->camera.shutter = t;
            sc->camera.shutter_size = (int32_t)n;
            *bytes += (int64_t)sizeof(float) * n;
            rc = 0;
        } else {
            free(t);
        }
    }
    if (rc != 0) {
        if (n >= 2 && n <= 65536 && !t) PyErr_NoMemory();
        else PyErr_Format(PyExc_ValueError, "shutter_table: %zd floats, expected 2 to 65536 non-decreasing in [0, 1]", n);
    }
    PyBuffer_Release(&b);
    return rc;
}

/* ---- Python type -------------------------------------------------------- */

/* The lights' selection distribution, once the whole scene is known: a
 * sun's power is scaled by the bounding radius of everything it may light,
 * the world mesh and the instances. */
static int scene_build_lights(scene_t *sc) {
    vec3 lo = v3(INFINITY, INFINITY, INFINITY), hi = vneg(lo), ilo, ihi;
    if (sc->bvh.node_count > 0) {
        lo = v3(sc->bvh.bmin[0], sc->bvh.bmin[1], sc->bvh.bmin[2]);
        hi = v3(sc->bvh.bmax[0], sc->bvh.bmax[1], sc->bvh.bmax[2]);
    }
    if (instance_set_bounds(&sc->instances, &ilo, &ihi)) {
        lo = vmin(lo, ilo);
        hi = vmax(hi, ihi);
    }
    float radius = lo.x <= hi.x ? fmaxf(0.5f * vlen(vsub(hi, lo)), 1e-6f) : 1.0f;
    if (light_set_build(&sc->lights, radius) != 0) {
        PyErr_NoMemory();
        return -1;
    }
    /* Shadow rays choose between an image world and the lights by power
     * (pbrt-v4's PowerLightSampler, the world as its ImageInfiniteLight::Phi:
     * its radiance through the scene's cross-section, like a sun's); a
     * constant world is left to BSDF rays. A fixed share for the world
     * would spend shadow rays on a dim sky that a sun outshines. */
    if (sc->env.kind == ENV_CONSTANT && sc->portal_count == 0) {
        sc->env_select = 0.0f;
    } else {
        /* A constant world's integral of luminance over the sphere: 4 pi L. */
        double integral = sc->env.kind == ENV_CONSTANT ? 4.0 * K_PI * vluminance(sc->env.color) : sc->env.radiance;
        double world = integral * K_PI * radius * radius, lights = sc->lights.power;
        sc->env_select = lights > 0.0 ? (float)(world / (world + lights)) : 1.0f;
    }
    return 0;
}

/* portals: None, or area light rows (lights.h; colour unused) of the
 * scene's light portals. Rows that are no usable rectangle or ellipse are
 * dropped and counted with the lights. */
static int scene_add_portals(scene_t *sc, PyObject *o, int64_t *bytes) {
    if (o == Py_None) return 0;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o, "portals", 'f', 0, &b, &n)) return -1;
    int rc = -1;
    if (n % LIGHT_FLOATS) {
        PyErr_Format(PyExc_ValueError, "portals: %zd floats, expected %d a portal", n, LIGHT_FLOATS);
        goto done;
    }
    sc->portals = malloc(sizeof(light_t) * (size_t)(n > 0 ? n / LIGHT_FLOATS : 1));
    if (!sc->portals) { PyErr_NoMemory(); goto done; }
    for (Py_ssize_t i = 0; i < n / LIGHT_FLOATS; i++) {
        light_t *l = &sc->portals[sc->portal_count];
        if (light_from_row(l, (const float *)b.buf + LIGHT_FLOATS * i) == 0 &&
            (l->type == LIGHT_RECT || l->type == LIGHT_ELLIPSE) && !l->spread)
            sc->portal_count++;
        else
            sc->dropped_lights++;
    }
    *bytes += (int64_t)sc->portal_count * (int64_t)sizeof(light_t);
    rc = 0;
done:
    PyBuffer_Release(&b);
    return rc;
}

/* The volumes the camera is inside: along the view axis from the camera,
 * each boundary met from its back whose front was not met first (Cycles'
 * volume_stack_init, for one ray per scene rather than per pixel). */
static void scene_camera_media(scene_t *sc) {
    vstack_init(&sc->volumes, &sc->camera_media);
    const float *m = sc->camera.m;
    ray_t ray = ray_make(v3(m[3], m[7], m[11]), vnorm(v3(-m[2], -m[6], -m[10])));
    int32_t entered[VOLUME_STACK];
    int n_entered = 0;
    for (int step = 0; step < VOLUME_BOUNDS_MAX; step++) {
        hit_t hit;
        if (!scene_intersect(sc, &ray, INFINITY, &hit)) break;
        int32_t vol = volume_of_material(&sc->volumes, scene_hit_material(sc, &hit));
        const instance_t *in = hit.inst >= 0 ? &sc->instances.instances[hit.inst] : NULL;
        const inst_mesh_t *g = in ? &sc->instances.meshes[in->mesh] : NULL;
        vec3 ng;
        if (g && g->curves) {
            /* A strand has no inside a volume could fill: its front is toward the camera. */
            ng = vneg(ray.d);
        } else {
            const float *t = (g ? g->bvh.tri_verts : sc->bvh.tri_verts) + 9 * (size_t)hit.prim;
            vec3 p0 = v3(t[0], t[1], t[2]);
            ng = vcross(vsub(v3(t[3], t[4], t[5]), p0), vsub(v3(t[6], t[7], t[8]), p0));
            if (in) ng = instance_normal_to_world(in, ng);
        }
        if (vol >= 0) {
            int seen = 0;
            for (int k = 0; k < n_entered; k++) seen |= entered[k] == vol;
            if (vdot(ng, ray.d) < 0.0f) {
                if (!seen && n_entered < VOLUME_STACK) entered[n_entered++] = vol;
            } else if (!seen) {
                vstack_cross(&sc->camera_media, vol, 1);
            }
        }
        /* On past the hit: a relative step, as the hit's error bound is not at hand here. */
        vec3 p = vadd(ray.o, vscale(ray.d, hit.t));
        float eps = 1e-5f * fmaxf(1.0f, kmax3(fabsf(p.x), fabsf(p.y), fabsf(p.z)));
        ray = ray_make(vadd(p, vscale(ray.d, eps)), ray.d);
    }
}

/* volumes: None, or (material_volume, volume_rows, world): two int32 a
 * material, its volume (-1 for none) and whether its surface is only that
 * volume's boundary (its Surface output unlinked: Cycles passes through
 * it); the volumes' rows, VOLUME_FLOATS each (volume.h); the World's
 * volume or -1; optionally (code, offsets, extras): heterogeneous volumes'
 * density programs (svm.h words, an int32 offset a volume or -1) and per
 * volume VOLUME_HETERO_FLOATS (bounds, coordinates). */
static int scene_add_hetero(volume_set_t *vs, PyObject *o, int64_t *bytes) {
    PyObject *o_code, *o_off, *o_ext;
    if (!PyTuple_Check(o) || !PyArg_ParseTuple(o, "OOO", &o_code, &o_off, &o_ext)) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "volumes: heterogeneous part: expected (code, offsets, extras)");
        return -1;
    }
    buffer_spec spec[3] = {{o_code, "volumes code", 'i', 0}, {o_off, "volumes offsets", 'i', 0},
                           {o_ext, "volumes extras", 'f', 0}};
    Py_buffer views[3];
    Py_ssize_t n[3];
    if (get_buffers(spec, 3, views, n)) return -1;
    int rc = -1;
    const char *why = "";
    const int32_t *off = views[1].buf;
    const float *ext = views[2].buf;
    if (n[1] != vs->count || n[2] != (Py_ssize_t)VOLUME_HETERO_FLOATS * vs->count) {
        PyErr_Format(PyExc_ValueError, "volumes: %zd offsets and %zd extras for %d volumes", n[1], n[2], vs->count);
        goto done;
    }
    if (svm_validate(views[0].buf, n[0], off, vs->count, &why)) {
        PyErr_Format(PyExc_ValueError, "volumes: density program: %s", why);
        goto done;
    }
    for (Py_ssize_t k = 0; k < n[2]; k++)
        if (!isfinite(ext[k])) {
            PyErr_SetString(PyExc_ValueError, "volumes: extras not finite");
            goto done;
        }
    int any = 0;
    for (int32_t i = 0; i < vs->count; i++) any |= off[i] >= 0;
    if (!any) { rc = 0; goto done; }
    vs->code = malloc(sizeof(int32_t) * (size_t)(n[0] > 0 ? n[0] : 1));
    if (!vs->code) { PyErr_NoMemory(); goto done; }
    memcpy(vs->code, views[0].buf, sizeof(int32_t) * (size_t)n[0]);
    vs->code_len = n[0];
    *bytes += 4 * (int64_t)n[0];
    for (int32_t i = 0; i < vs->count; i++) {
        volume_t *v = &vs->volumes[i];
        if (off[i] < 0) continue;
        const float *e = ext + (size_t)VOLUME_HETERO_FLOATS * (size_t)i;
        v->program = off[i];
        memcpy(v->coords, e + VOLUME_HETERO_COORDS, sizeof v->coords);
        if (volume_majorant_grid(vs, v, v3(e[0], e[1], e[2]), v3(e[3], e[4], e[5]))) {
            PyErr_NoMemory();
            goto done;
        }
        *bytes += (int64_t)sizeof(float) * (6 + VOLUME_MAJORANT_CELLS * VOLUME_MAJORANT_CELLS * VOLUME_MAJORANT_CELLS);
    }
    rc = 0;
done:
    release_buffers(views, 3);
    return rc;
}

static int scene_add_volumes(scene_t *sc, PyObject *o, Py_ssize_t materials, int64_t *bytes) {
    if (o == Py_None) return 0;
    sc->volumes.origin = v3((float)sc->origin[0], (float)sc->origin[1], (float)sc->origin[2]);
    sc->volumes.textures = sc->textures;  /* the programs' Image Textures, added before */
    sc->volumes.texture_count = sc->texture_count;
    PyObject *o_mat, *o_rows, *o_het = Py_None;
    int world = -1;
    if (!PyTuple_Check(o) || !PyArg_ParseTuple(o, "OOi|O", &o_mat, &o_rows, &world, &o_het)) {
        PyErr_Clear();
        PyErr_SetString(PyExc_TypeError, "volumes: expected (material_volume, volume_rows, world[, heterogeneous])");
        return -1;
    }
    Py_buffer mb, rb;
    Py_ssize_t nm, nr;
    if (get_buffer(o_mat, "volumes material_volume", 'i', 0, &mb, &nm)) return -1;
    if (get_buffer(o_rows, "volumes volume_rows", 'f', 0, &rb, &nr)) {
        PyBuffer_Release(&mb);
        return -1;
    }
    int rc = -1;
    Py_ssize_t count = nr / VOLUME_FLOATS;
    if (nm != 2 * materials || nr % VOLUME_FLOATS || count > INT16_MAX || world < -1 || world >= count) {
        PyErr_Format(PyExc_ValueError, "volumes: %zd ints of material_volume (2 a material: %zd), %zd floats of rows "
                     "(%d a volume), world %d", nm, 2 * materials, nr, VOLUME_FLOATS, world);
        goto done;
    }
    const int32_t *mv = mb.buf;
    for (Py_ssize_t i = 0; i < materials; i++)
        if (mv[2 * i] < -1 || mv[2 * i] >= count) {
            PyErr_Format(PyExc_ValueError, "volumes: material %zd names volume %d of %zd", i, mv[2 * i], count);
            goto done;
        }
    if (count == 0) {  /* nothing to model: the scene stores and runs none of it */
        rc = 0;
        goto done;
    }
    volume_set_t *vs = &sc->volumes;
    vs->volumes = malloc(sizeof(volume_t) * (size_t)(count > 0 ? count : 1));
    vs->material_volume = malloc(sizeof(int32_t) * 2 * (size_t)(materials > 0 ? materials : 1));
    if (!vs->volumes || !vs->material_volume) { PyErr_NoMemory(); goto done; }
    for (Py_ssize_t i = 0; i < count; i++)
        if (volume_from_row(&vs->volumes[i], (const float *)rb.buf + VOLUME_FLOATS * i)) {
            PyErr_Format(PyExc_ValueError, "volumes: row %zd is not finite or has a bad lobe count", i);
            goto done;
        }
    for (Py_ssize_t i = 0; i < materials; i++) {
        int32_t v = mv[2 * i];
        vs->material_volume[i] = v;
        vs->material_volume[materials + i] = v >= 0 && mv[2 * i + 1] != 0;
    }
    vs->world = world;
    vs->boundary = vs->material_volume + materials;
    vs->count = (int32_t)count;
    *bytes += (int64_t)count * (int64_t)sizeof(volume_t) + 8 * (int64_t)materials;
    if (o_het != Py_None && scene_add_hetero(vs, o_het, bytes)) goto done;
    int any_mesh_volume = 0;
    for (Py_ssize_t i = 0; i < materials; i++) any_mesh_volume |= vs->material_volume[i] >= 0;
    if (any_mesh_volume) scene_camera_media(sc);
    else vstack_init(vs, &sc->camera_media);
    rc = 0;
done:
    PyBuffer_Release(&mb);
    PyBuffer_Release(&rb);
    return rc;
}

/* light_links: None, or (tri_links, masks), uint8 buffers: three bytes an
 * input triangle (its object's receiver set, blocker set and emitter entry),
 * and the entries' (light, shadow) membership masks, two native uint64 each
 * (export/light_linking.py; entry 0: all ones). Lamps name their entry in
 * their row's flags. Stored per leaf-order triangle; the lights' masks are
 * filled in. */
/* Light groups: (lamp groups, a byte a light row; triangle groups, a byte
 * an input triangle; the world's group; the number of groups), 255 for no
 * group. Each built light gets its row's group, or its triangle's; lamps
 * the build dropped are skipped as scene_build skipped them. */
static int scene_add_light_groups(scene_t *sc, PyObject *o, const float *rows, Py_ssize_t nrows, Py_ssize_t input_tris,
                                  int64_t *bytes) {
    sc->world_group = LIGHTGROUP_NONE;
    if (o == Py_None) return 0;
    int world = LIGHTGROUP_NONE, count = 0;
    PyObject *o_lamps, *o_tris;
    if (!PyTuple_Check(o) || !PyArg_ParseTuple(o, "OOii", &o_lamps, &o_tris, &world, &count)) {
        PyErr_SetString(PyExc_TypeError, "light_groups: expected (lamp_groups, tri_groups, world_group, count)");
        return -1;
    }
    if (count < 1 || count > MAX_LIGHTGROUPS || !((world >= 0 && world < count) || world == LIGHTGROUP_NONE)) {
        PyErr_Format(PyExc_ValueError, "light_groups: 1 to %d groups, the world's among them or 255", MAX_LIGHTGROUPS);
        return -1;
    }
    Py_buffer lv, tv;
    if (get_byte_buffer(o_lamps, "light_groups lamp_groups", 0, &lv)) return -1;
    if (get_byte_buffer(o_tris, "light_groups tri_groups", 0, &tv)) {
        PyBuffer_Release(&lv);
        return -1;
    }
    int rc = -1;
    const uint8_t *lg = lv.buf, *tg = tv.buf;
    if (lv.len != nrows || tv.len != input_tris) {
        PyErr_Format(PyExc_ValueError, "light_groups: %zd lamp and %zd triangle groups, expected %zd and %zd",
                     lv.len, tv.len, nrows, input_tris);
        goto done;
    }
    sc->light_group = malloc(sc->lights.count > 0 ? (size_t)sc->lights.count : 1);
    if (!sc->light_group) { PyErr_NoMemory(); goto done; }
    int32_t k = 0;
    for (Py_ssize_t i = 0; i < nrows && k < sc->lights.count; i++) {
        light_t probe;
        if (light_from_row(&probe, rows + LIGHT_FLOATS * i) == 0) sc->light_group[k++] = lg[i];
    }
    for (; k < sc->lights.count; k++) {
        const light_t *l = &sc->lights.lights[k];
        sc->light_group[k] = l->type == LIGHT_TRIANGLE ? tg[sc->bvh.tri_index[l->prim]] : LIGHTGROUP_NONE;
    }
    for (k = 0; k < sc->lights.count; k++)
        if (sc->light_group[k] >= count) sc->light_group[k] = LIGHTGROUP_NONE;
    sc->lightgroup_count = count;
    sc->world_group = world;
    *bytes += sc->lights.count;
    rc = 0;
done:
    PyBuffer_Release(&lv);
    PyBuffer_Release(&tv);
    return rc;
}

static int scene_add_light_links(scene_t *sc, PyObject *o, Py_ssize_t input_tris, int64_t *bytes) {
    if (o == Py_None) return 0;
    if (!PyTuple_Check(o) || PyTuple_Size(o) != 2) {
        PyErr_SetString(PyExc_TypeError, "light_links: expected (tri_links, masks)");
        return -1;
    }
    Py_buffer tv, mv;
    if (get_byte_buffer(PyTuple_GetItem(o, 0), "light_links tri_links", 0, &tv)) return -1;
    if (get_byte_buffer(PyTuple_GetItem(o, 1), "light_links masks", 0, &mv)) {
        PyBuffer_Release(&tv);
        return -1;
    }
    int rc = -1;
    Py_ssize_t entries = mv.len / 16;
    const uint8_t *tl = tv.buf;
    if (tv.len != 3 * input_tris || mv.len % 16 || entries < 1 || entries > 256) {
        PyErr_Format(PyExc_ValueError, "light_links: %zd bytes of tri_links (3 a triangle: %zd), %zd of masks "
                     "(16 an entry, 1 to 256 entries)", tv.len, 3 * input_tris, mv.len);
        goto done;
    }
    for (Py_ssize_t i = 0; i < input_tris; i++)
        if (tl[3 * i] >= 64 || tl[3 * i + 1] >= 64 || tl[3 * i + 2] >= entries) {
            PyErr_Format(PyExc_ValueError, "light_links: triangle %zd: sets below 64, entry below %zd", i, entries);
            goto done;
        }
    for (int32_t i = 0; i < sc->lights.count; i++)
        if (sc->lights.lights[i].type != LIGHT_TRIANGLE && sc->lights.lights[i].link_entry >= entries) {
            PyErr_Format(PyExc_ValueError, "light_links: a light names entry %d of %zd",
                         sc->lights.lights[i].link_entry, entries);
            goto done;
        }
    int32_t kept = sc->bvh.tri_count;
    sc->tri_link = malloc(2 * (size_t)(kept > 0 ? kept : 1));
    if (!sc->tri_link) { PyErr_NoMemory(); goto done; }
    for (int32_t k = 0; k < kept; k++) {
        int32_t src = sc->bvh.tri_index[k];
        sc->tri_link[2 * k] = tl[3 * (size_t)src];
        sc->tri_link[2 * k + 1] = tl[3 * (size_t)src + 1];
    }
    for (int32_t i = 0; i < sc->lights.count; i++) {
        light_t *l = &sc->lights.lights[i];
        int32_t e = l->type == LIGHT_TRIANGLE ? tl[3 * (size_t)sc->bvh.tri_index[l->prim] + 2] : l->link_entry;
        memcpy(&l->light_mask, (const uint8_t *)mv.buf + 16 * (size_t)e, 8);
        memcpy(&l->shadow_mask, (const uint8_t *)mv.buf + 16 * (size_t)e + 8, 8);
    }
    *bytes += 2 * (int64_t)kept;
    rc = 0;
done:
    PyBuffer_Release(&tv);
    PyBuffer_Release(&mv);
    return rc;
}

/* programs: (offsets, code), int32 buffers: per material the first word of
 * its shader program in code, or -1 (svm.h). Validated here once, so the
 * interpreter needs no bounds checks. */
static int programs_into(scene_t *sc, PyObject *o, const char *what, svm_set_t *set, int64_t *bytes) {
    if (o == Py_None) return 0;
    PyObject *off = NULL, *code = NULL;
    if (!PyArg_ParseTuple(o, "OO", &off, &code)) return -1;
    buffer_spec spec[2] = {{off, "programs offsets", 'i', 0}, {code, "programs code", 'i', 0}};
    Py_buffer views[2];
    Py_ssize_t n[2];
    if (get_buffers(spec, 2, views, n)) return -1;
    const char *why = NULL;
    int rc = -1;
    if (n[0] > sc->material_count) {
        PyErr_Format(PyExc_ValueError, "%s: more offsets than materials", what);
    } else if (svm_validate(views[1].buf, n[1], views[0].buf, (int32_t)n[0], &why)) {
        PyErr_Format(PyExc_ValueError, "%s: %s", what, why);
    } else {
        set->offset = malloc(sizeof(int32_t) * (size_t)(n[0] > 0 ? n[0] : 1));
        set->code = malloc(sizeof(int32_t) * (size_t)(n[1] > 0 ? n[1] : 1));
        if (!set->offset || !set->code) {
            PyErr_NoMemory();
        } else {
            memcpy(set->offset, views[0].buf, sizeof(int32_t) * (size_t)n[0]);
            memcpy(set->code, views[1].buf, sizeof(int32_t) * (size_t)n[1]);
            set->count = (int32_t)n[0];
            set->code_len = n[1];
            *bytes += (int64_t)sizeof(int32_t) * (n[0] + n[1]);
            rc = 0;
        }
    }
    release_buffers(views, 2);
    return rc;
}

static int scene_add_programs(scene_t *sc, PyObject *o, int64_t *bytes) {
    return programs_into(sc, o, "programs", &sc->svm, bytes);
}

/* Materials whose program may make them transparent are marked so, and the
 * scene is marked if any material is: without one, shadow rays stay any-hit.
 * Likewise for a Holdout mixed into a material: the film's alpha is tracked. */
static void scene_mark_transparent(scene_t *sc) {
    sc->any_transparent = sc->any_holdout = 0;
    for (int32_t i = 0; i < sc->material_count; i++) {
        if (svm_transparent_reg(&sc->svm, i) >= 0) sc->materials[i].flags |= MAT_HAS_TRANSPARENT;
        if (sc->materials[i].flags & MAT_HAS_TRANSPARENT) sc->any_transparent = 1;
        if (sc->materials[i].holdout > 0.0f) sc->any_holdout = 1;
    }
}

static int Scene_init(PyObject *self_, PyObject *args, PyObject *kwds) {
    SceneObject *self = (SceneObject *)self_;
    static char *kwlist[] = {"vertices", "triangles", "tri_material", "materials", "lights",
                             "camera", "world", "width", "height", "normals", "shadow_rays",
                             "max_bounces", "seed", "use_mis", "branch_rays", "uvs", "textures",
                             "environment", "caustic_targets", "caustic_fraction", "clamp", "tri_flags",
                             "film_transparent", "meshes", "instance_mesh", "instance_transforms",
                             "world_hidden", "origin", "programs", "light_links", "portals", "tangents",
                             "object_transforms", "tri_transform", "transparent_max_bounces", "tri_object",
                             "instance_object", "object_ids", "material_ids", "material_aovs", "object_coords",
                             "volumes", "volume_max_bounces", "colors", "light_groups", "instance_motion_steps",
                             "instance_motion", "camera_motion", "motion_blur", "shutter_table", "aov_programs",
                             "generated", "normal_index", NULL};
    PyObject *o_v, *o_t, *o_tm, *o_m, *o_l, *o_c, *o_w, *o_n = Py_None;
    int width, height, shadow_rays = 1, max_bounces = 8;
    unsigned int seed = 0;
    int use_mis = 1, branch_rays = 1;
    PyObject *o_uv = Py_None, *o_tex = Py_None, *o_env = Py_None, *o_ct = Py_None;
    PyObject *o_meshes = Py_None, *o_im = Py_None, *o_ix = Py_None;
    float caustic_fraction = 0.0f, clamp = 0.0f;
    PyObject *o_flags = Py_None;
    int film_transparent = 0;
    unsigned int world_hidden = 0;
    PyObject *o_origin = Py_None, *o_prog = Py_None, *o_links = Py_None, *o_portals = Py_None;
    PyObject *o_tan = Py_None, *o_obj = Py_None, *o_tobj = Py_None;
    PyObject *o_to = Py_None, *o_io = Py_None, *o_oid = Py_None, *o_mid = Py_None, *o_aov = Py_None;
    PyObject *o_coords = Py_None, *o_vol = Py_None, *o_colors = Py_None, *o_groups = Py_None;
    PyObject *o_aovp = Py_None, *o_generated = Py_None, *o_nidx = Py_None;
    int transparent_max_bounces = 8, volume_max_bounces = 0;
    PyObject *o_ms = Py_None, *o_mx = Py_None, *o_cm = Py_None;
    int motion_blur = 1;
    PyObject *o_shutter = Py_None;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOOOOOOii|$OiiIpiOOOOffOpOOOIOOOOOOOiOOOOOOOiOOOOOpOOOO", kwlist, &o_v, &o_t,
                                     &o_tm, &o_m, &o_l, &o_c, &o_w, &width, &height, &o_n, &shadow_rays,
                                     &max_bounces, &seed, &use_mis, &branch_rays, &o_uv, &o_tex, &o_env,
                                     &o_ct, &caustic_fraction, &clamp, &o_flags, &film_transparent,
                                     &o_meshes, &o_im, &o_ix, &world_hidden, &o_origin, &o_prog, &o_links, &o_portals,
                                     &o_tan, &o_obj, &o_tobj, &transparent_max_bounces, &o_to, &o_io, &o_oid, &o_mid,
                                     &o_aov, &o_coords, &o_vol, &volume_max_bounces, &o_colors, &o_groups, &o_ms, &o_mx,
                                     &o_cm, &motion_blur, &o_shutter, &o_aovp, &o_generated, &o_nidx))
        return -1;
    if (self->scene) {
        PyErr_SetString(PyExc_RuntimeError, "Scene is immutable once built");
        return -1;
    }
    if (shadow_rays < 0 || max_bounces < 0 || branch_rays < 1 || !(caustic_fraction >= 0.0f && caustic_fraction < 1.0f) ||
        !(clamp >= 0.0f) || transparent_max_bounces < 0 || volume_max_bounces < 0) {
        PyErr_SetString(PyExc_ValueError, "shadow_rays >= 0, max_bounces >= 0, branch_rays >= 1, "
                                          "0 <= caustic_fraction < 1, clamp >= 0, transparent_max_bounces >= 0, "
                                          "volume_max_bounces >= 0");
        return -1;
    }
    double origin[3] = {0.0, 0.0, 0.0};
    if (o_origin != Py_None) {
        PyObject *seq = PySequence_Fast(o_origin, "origin: expected three numbers");
        if (!seq) return -1;
        int ok = PySequence_Size(seq) == 3;
        for (int k = 0; ok && k < 3; k++) {
            PyObject *item = PySequence_GetItem(seq, k);
            origin[k] = item ? PyFloat_AsDouble(item) : -1.0;
            Py_XDECREF(item);
            ok = !PyErr_Occurred() && isfinite(origin[k]);
        }
        Py_DECREF(seq);
        if (!ok) {
            PyErr_Clear();
            PyErr_SetString(PyExc_ValueError, "origin: expected three finite numbers");
            return -1;
        }
    }
    enum { V, T, TM, M, L, C, W, N, UV, TAN, NI, NBUF };
    PyObject *objs[NBUF] = {o_v, o_t, o_tm, o_m, o_l, o_c, o_w, o_n, o_uv, o_tan, o_nidx};
    static const char *names[NBUF] = {"vertices", "triangles", "tri_material", "materials",
                                      "lights", "camera", "world", "normals", "uvs", "tangents", "normal_index"};
    static const char kinds[NBUF] = {'f', 'i', 'i', 'f', 'f', 'f', 'f', 'f', 'f', 'f', 'i'};
    Py_buffer views[NBUF];
    Py_ssize_t len[NBUF] = {0};
    int held[NBUF] = {0};
    Py_buffer flags_view = {0};
    int have_flags = 0;
    int rc = -1;
    for (int i = 0; i < NBUF; i++) {
        if (objs[i] == Py_None) continue;
        if (get_buffer(objs[i], names[i], kinds[i], 0, &views[i], &len[i])) goto done;
        held[i] = 1;
    }
    Py_ssize_t nv = len[V], nt = len[T], ntm = len[TM], nm = len[M], nl = len[L], nc = len[C], nw = len[W], nn = len[N];
    if (!held[V] || !held[T] || !held[TM] || !held[M] || !held[L] || !held[C] || !held[W]) {
        PyErr_SetString(PyExc_TypeError, "vertices, triangles, tri_material, materials, lights, camera, world: buffers");
        goto done;
    }
    if (held[UV] && len[UV] != 2 * nt) {
        PyErr_Format(PyExc_ValueError, "uvs: %zd floats, expected 6 a triangle (%zd)", len[UV], 2 * nt);
        goto done;
    }
    if (held[TAN] && len[TAN] != 4 * nt) {
        PyErr_Format(PyExc_ValueError, "tangents: %zd floats, expected 12 a triangle (%zd)", len[TAN], 4 * nt);
        goto done;
    }
    if (o_flags != Py_None) {
        if (get_byte_buffer(o_flags, "tri_flags", 0, &flags_view)) goto done;
        have_flags = 1;
        if (flags_view.len != nt / 3) {
            PyErr_Format(PyExc_ValueError, "tri_flags: %zd bytes, expected one a triangle (%zd)", flags_view.len, nt / 3);
            goto done;
        }
    }
    if (held[NI]) {
        /* normal_index: each triangle corner's row of normals (3 floats a row). */
        if (!held[N] || len[NI] != nt || nn % 3) {
            PyErr_Format(PyExc_ValueError, "normal_index: %zd ints, expected 3 a triangle (%zd), with normals "
                         "of 3 floats a row (%zd floats)", len[NI], nt, nn);
            goto done;
        }
    }
    if (nv % 3 || nt % 3 || ntm != nt / 3 || nm % MATERIAL_FLOATS || nl % LIGHT_FLOATS ||
        !camera_row_size_ok(nc) || nw != 3 || (o_n != Py_None && !held[NI] && nn != 3 * nt)) {
        PyErr_Format(PyExc_ValueError,
                     "array sizes: vertices %zd (3n), triangles %zd (3t), tri_material %zd (t), "
                     "materials %zd (%dm), lights %zd (%dl), camera %zd (%d, %d or %d), world %zd (3), normals %zd (9t)",
                     nv, nt, ntm, nm, MATERIAL_FLOATS, nl, LIGHT_FLOATS, nc, CAMERA_FLOATS, CAMERA_FLOATS_LENS,
                     CAMERA_FLOATS_PINHOLE, nw, nn);
        goto done;
    }
    if (nt > 0 && nm == 0) {
        PyErr_SetString(PyExc_ValueError, "triangles need at least one material");
        goto done;
    }
    if (nt / 3 > INT32_MAX / 2 || nv / 3 > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "too many triangles for 32-bit indices");
        goto done;
    }
    settings_t st = {shadow_rays, shadow_rays, max_bounces, seed, use_mis, branch_rays, caustic_fraction, clamp, film_transparent,
                     world_hidden & VIS_ALL, transparent_max_bounces, volume_max_bounces};
    /* Built into a local: the builds release the GIL, so another thread may
     * run __init__ on this object meanwhile. Publishing is one check and one
     * store under the GIL; the later of two builds is freed. */
    int64_t bytes = 0;
    scene_t *sc = scene_build(views[V].buf, nv / 3, views[T].buf, nt / 3, views[TM].buf, views[M].buf,
                              nm / MATERIAL_FLOATS, held[N] ? views[N].buf : NULL, held[NI] ? views[NI].buf : NULL,
                              nn / 3, held[UV] ? views[UV].buf : NULL,
                              held[TAN] ? views[TAN].buf : NULL, have_flags ? flags_view.buf : NULL, views[L].buf, nl / LIGHT_FLOATS, views[C].buf,
                              (int)nc, origin, width, height, views[W].buf, st, &bytes);
    if (sc && (scene_add_textures(sc, o_tex, &bytes) || scene_add_environment(sc, o_env, &bytes) ||
               scene_add_caustic_targets(sc, o_ct) || scene_add_instances(sc, o_meshes, o_im, o_ix, o_ms, o_mx, &bytes) ||
               scene_add_camera_motion(sc, o_cm, origin, &bytes) || scene_add_shutter(sc, o_shutter, &bytes) ||
               scene_add_programs(sc, o_prog, &bytes) || scene_add_light_links(sc, o_links, nt / 3, &bytes) ||
               scene_add_portals(sc, o_portals, &bytes) ||
               scene_add_light_groups(sc, o_groups, views[L].buf, nl / LIGHT_FLOATS, nt / 3, &bytes) || scene_add_objects(sc, o_obj, o_tobj, nt / 3, &bytes) ||
               scene_add_object_coords(sc, o_coords, o_im == Py_None ? 0 : PyObject_Size(o_im), &bytes) ||
               scene_add_rows12(sc, o_colors, nt / 3, "colors", 0, &sc->colors, &bytes) ||
               scene_add_rows12(sc, o_generated, nt / 3, "generated", 1, &sc->generated, &bytes) ||
               scene_add_ids(sc, nt / 3, o_im == Py_None ? 0 : PyObject_Size(o_im), o_to, o_io, o_oid, o_mid,
                             o_aov, &bytes) ||
               programs_into(sc, o_aovp, "aov_programs", &sc->aov_svm, &bytes) ||
               scene_add_volumes(sc, o_vol, nm / MATERIAL_FLOATS, &bytes) || scene_build_lights(sc))) {
        scene_free(sc);
        sc = NULL;
    }
    if (sc) scene_mark_transparent(sc);
    if (sc) sc->camera.motion_blur = motion_blur;
    if (sc && self->scene) {
        scene_free(sc);
        sc = NULL;
        PyErr_SetString(PyExc_RuntimeError, "Scene is immutable once built");
    }
    if (sc) {
        self->scene = sc;
        self->bytes = bytes;
        rc = 0;
    }
done:
    for (int i = 0; i < NBUF; i++)
        if (held[i]) PyBuffer_Release(&views[i]);
    if (have_flags) PyBuffer_Release(&flags_view);
    return rc;
}

static void Scene_dealloc(PyObject *self_) {
    SceneObject *self = (SceneObject *)self_;
    if (self->base) {
        free(self->scene);
        Py_CLEAR(self->base);
    } else {
        scene_free(self->scene);
    }
    self->scene = NULL;
    PyTypeObject *tp = Py_TYPE(self_);
    freefunc tp_free = (freefunc)PyType_GetSlot(tp, Py_tp_free);
    tp_free(self_);
    Py_DECREF(tp);
}

scene_t *require_scene(SceneObject *self) {
    if (!self->scene) PyErr_SetString(PyExc_RuntimeError, "Scene was not built");
    return self->scene;
}

static PyObject *Scene_render_tile(PyObject *self_, PyObject *args, PyObject *kw) {
    SceneObject *self = (SceneObject *)self_;
    scene_t *sc = require_scene(self);
    if (!sc) return NULL;
    /* out, m2, then the passes: float32 buffers of w * h * comps[b]. */
    enum { OUT, M2, DEPTH, NORMAL, ALBEDO, DNORMAL, LIGHT0, MIST = LIGHT0 + LIGHT_PASSES, AO, POSITION,
           OBJECT_INDEX, MATERIAL_INDEX, UVS, AOVS, CRYPTO0, CATCHER = CRYPTO0 + 3, LIGHTGROUPS, VECTOR, NB };
    static const char *names[NB] = {"out", "m2", "depth", "normal", "albedo", "denoising_normal",
                                    "emission", "environment", "diffuse_direct", "diffuse_indirect", "diffuse_color",
                                    "glossy_direct", "glossy_indirect", "glossy_color", "transmission_direct",
                                    "transmission_indirect", "transmission_color", "mist", "ao", "position",
                                    "object_index", "material_index", "uv", "aovs", "crypto_object", "crypto_material",
                                    "crypto_asset", "catcher", "lightgroups", "vector"};
    /* The Cryptomatte buffers hold 2 * crypto_slots floats a pixel. */
    int comps[NB] = {4, 1, 1, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 1, 1, 3, 1, 1, 3, sc->aov_floats, 0, 0, 0, CATCHER_FLOATS,
                    3 * sc->lightgroup_count, 5};
    static char *kwlist[] = {"x0", "y0", "w", "h", "sample_start", "sample_count", "out", "m2", "active",
                             "depth", "normal", "albedo", "denoising_normal",
                             "emission", "environment", "diffuse_direct", "diffuse_indirect", "diffuse_color",
                             "glossy_direct", "glossy_indirect", "glossy_color", "transmission_direct",
                             "transmission_indirect", "transmission_color", "mist", "ao", "position",
                             "mist_settings", "ao_distance", "object_index", "material_index", "crypto_object",
                             "crypto_material", "crypto_asset", "crypto_slots", "uv", "aovs", "catcher", "lightgroups", "vector", NULL};
    int x0, y0, w, h, s0, sn;
    PyObject *objs[NB];
    for (int b = 0; b < NB; b++) objs[b] = Py_None;
    PyObject *o_active = Py_None;
    float mist_start = 5.0f, mist_depth = 25.0f, mist_falloff = 2.0f, ao_distance = 10.0f;
    int crypto_slots = 0;
    PyObject **o = objs;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "iiiiiiO|OO$OOOOOOOOOOOOOOOOOO(fff)fOOOOOiOOOOO", kwlist, &x0, &y0, &w, &h,
                                     &s0, &sn, &o[OUT], &o[M2], &o_active, &o[2], &o[3], &o[4], &o[5], &o[6],
                                     &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13], &o[14], &o[15], &o[16],
                                     &o[17], &o[18], &o[19], &mist_start, &mist_depth, &mist_falloff,
                                     &ao_distance, &o[OBJECT_INDEX], &o[MATERIAL_INDEX], &o[CRYPTO0],
                                     &o[CRYPTO0 + 1], &o[CRYPTO0 + 2], &crypto_slots, &o[UVS], &o[AOVS], &o[CATCHER], &o[LIGHTGROUPS], &o[VECTOR]))
        return NULL;
    int any_crypto = o[CRYPTO0] != Py_None || o[CRYPTO0 + 1] != Py_None || o[CRYPTO0 + 2] != Py_None;
    if (crypto_slots < 0 || crypto_slots > 16 || (any_crypto && crypto_slots == 0)) {
        PyErr_SetString(PyExc_ValueError, "crypto_slots: 1 to 16 with a Cryptomatte buffer");
        return NULL;
    }
    for (int c = 0; c < 3; c++) comps[CRYPTO0 + c] = 2 * crypto_slots;
    if (x0 < 0 || y0 < 0 || w <= 0 || h <= 0 || x0 > sc->camera.width - w || y0 > sc->camera.height - h ||
        s0 < 0 || sn < 0 || s0 > INT32_MAX - sn) {
        PyErr_Format(PyExc_ValueError, "tile (%d, %d, %d, %d) samples [%d, +%d) outside the %dx%d image",
                     x0, y0, w, h, s0, sn, sc->camera.width, sc->camera.height);
        return NULL;
    }
    Py_buffer views[NB];
    int held[NB] = {0};
    Py_buffer act = {0};
    int have_act = 0;
    PyObject *ret = NULL;
    for (int b = 0; b < NB; b++) {
        if (objs[b] == Py_None) continue;
        Py_ssize_t n;
        if (get_buffer(objs[b], names[b], 'f', 1, &views[b], &n)) goto done;
        held[b] = 1;
        if (n < (Py_ssize_t)w * h * comps[b]) {
            PyErr_Format(PyExc_ValueError, "%s: %zd floats, the tile needs %zd", names[b], n,
                         (Py_ssize_t)w * h * comps[b]);
            goto done;
        }
    }
    if (o_active != Py_None) {
        if (get_byte_buffer(o_active, "active", 1, &act)) goto done;
        have_act = 1;
        if (act.len < (Py_ssize_t)w * h) {
            PyErr_Format(PyExc_ValueError, "active: %zd items, the tile needs %zd", act.len, (Py_ssize_t)w * h);
            goto done;
        }
    }
    if (!(ao_distance >= 0.0f) || !isfinite(mist_start) || !isfinite(mist_depth) || !(mist_falloff > 0.0f) ||
        !isfinite(mist_falloff)) {
        PyErr_SetString(PyExc_ValueError, "mist_settings and ao_distance must be finite, falloff and distance >= 0");
        goto done;
    }
    aov_t aov = {0};
    float **slot[NB] = {NULL, NULL, &aov.depth, &aov.normal, &aov.albedo, &aov.denoising_normal};
    for (int p = 0; p < LIGHT_PASSES; p++) slot[LIGHT0 + p] = &aov.light[p];
    slot[MIST] = &aov.mist;
    slot[AO] = &aov.ao;
    slot[POSITION] = &aov.position;
    slot[OBJECT_INDEX] = &aov.object_index;
    slot[MATERIAL_INDEX] = &aov.material_index;
    slot[UVS] = &aov.uv;
    slot[AOVS] = &aov.aovs;
    slot[CATCHER] = &aov.catcher;
    slot[LIGHTGROUPS] = &aov.lightgroups;
    slot[VECTOR] = &aov.vector;
    for (int c = 0; c < 3; c++) slot[CRYPTO0 + c] = &aov.crypto[c];
    aov.crypto_slots = crypto_slots;
    int any_pass = 0;
    for (int b = DEPTH; b < NB; b++)
        if (held[b]) { *slot[b] = views[b].buf; any_pass = 1; }
    aov.mist_start = mist_start;
    aov.mist_inv_depth = mist_depth > 0.0f ? 1.0f / mist_depth : 0.0f;
    aov.mist_falloff = mist_falloff;
    aov.ao_distance = ao_distance;
    tile_stats_t st;
    Py_BEGIN_ALLOW_THREADS
    st = render_tile(sc, x0, y0, w, h, s0, sn, views[OUT].buf, held[M2] ? views[M2].buf : NULL,
                     have_act ? act.buf : NULL, any_pass ? &aov : NULL);
    Py_END_ALLOW_THREADS
    ret = Py_BuildValue("{s:L,s:L,s:O}", "rays", (long long)st.rays, "nonfinite", (long long)st.nonfinite,
                        "completed", st.completed ? Py_True : Py_False);
done:
    for (int b = 0; b < NB; b++)
        if (held[b]) PyBuffer_Release(&views[b]);
    if (have_act) PyBuffer_Release(&act);
    return ret;
}

static PyObject *Scene_cancel(PyObject *self_, PyObject *unused) {
    (void)unused;
    scene_t *sc = require_scene((SceneObject *)self_);
    if (!sc) return NULL;
    atomic_store(&sc->cancel, 1);
    Py_RETURN_NONE;
}

static PyObject *scene_sharing(SceneObject *self, scene_t *copy);

/* The same scene seen through another camera: the interactive viewport
 * navigates without rebuilding the BVH or copying anything but the camera.
 * The camera is in world space, as Scene's: the scene's origin applies.
 * Both stay immutable; each has its own cancel flag. */
static PyObject *Scene_with_camera(PyObject *self_, PyObject *args) {
    SceneObject *self = (SceneObject *)self_;
    scene_t *sc = require_scene(self);
    if (!sc) return NULL;
    PyObject *o_c;
    int width, height;
    if (!PyArg_ParseTuple(args, "Oii", &o_c, &width, &height)) return NULL;
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o_c, "camera", 'f', 0, &b, &n)) return NULL;
    camera_t cam;
    int bad = !camera_row_size_ok(n) ||
              camera_from_world_row(&cam, b.buf, (int)n, sc->origin, width, height) != 0;
    PyBuffer_Release(&b);
    if (bad) {
        PyErr_Format(PyExc_ValueError, "camera: %d, %d or %d finite floats with a non-empty view plane, "
                     "and a positive resolution", CAMERA_FLOATS, CAMERA_FLOATS_LENS, CAMERA_FLOATS_PINHOLE);
        return NULL;
    }
    scene_t *copy = malloc(sizeof(scene_t));
    if (!copy) return PyErr_NoMemory();
    *copy = *sc;  /* the cancel flag is set again in scene_sharing */
    copy->camera = cam;
    return scene_sharing(self, copy);
}

/* The same scene with another count of first-hit shadow rays: the render
 * chooses it once the scene is built (engine.py), sharing all the rest. */
static PyObject *Scene_with_first_shadow_rays(PyObject *self_, PyObject *args) {
    SceneObject *self = (SceneObject *)self_;
    scene_t *sc = require_scene(self);
    if (!sc) return NULL;
    int n;
    if (!PyArg_ParseTuple(args, "i", &n)) return NULL;
    if (n < 0 || n > 1024) {
        PyErr_SetString(PyExc_ValueError, "first-hit shadow rays: 0 to 1024");
        return NULL;
    }
    scene_t *copy = malloc(sizeof(scene_t));
    if (!copy) return PyErr_NoMemory();
    *copy = *sc;
    copy->settings.first_shadow_rays = n;
    return scene_sharing(self, copy);
}

/* A Scene object of copy, a scene_t that shares self's data: it owns only
 * the copy and keeps self's owner alive. */
static PyObject *scene_sharing(SceneObject *self, scene_t *copy) {
    atomic_init(&copy->cancel, 0);
    PyTypeObject *tp = Py_TYPE((PyObject *)self);
    allocfunc alloc = (allocfunc)PyType_GetSlot(tp, Py_tp_alloc);
    SceneObject *out = (SceneObject *)alloc(tp, 0);
    if (!out) {
        free(copy);
        return NULL;
    }
    out->scene = copy;
    out->bytes = self->bytes;
    out->base = self->base ? self->base : (PyObject *)self;  /* the owner, never a chain */
    Py_INCREF(out->base);
    return (PyObject *)out;
}

static PyObject *Scene_stats(PyObject *self_, PyObject *unused) {
    (void)unused;
    SceneObject *self = (SceneObject *)self_;
    scene_t *sc = require_scene(self);
    if (!sc) return NULL;
    int32_t emissive = 0;
    for (int32_t i = 0; i < sc->lights.count; i++) emissive += sc->lights.lights[i].type == LIGHT_TRIANGLE;
    const instance_set_t *is = &sc->instances;
    int64_t inst_tris = 0, blas_nodes = 0;
    for (int32_t i = 0; i < is->mesh_count; i++) {
        inst_tris += is->meshes[i].bvh.tri_count;
        blas_nodes += is->meshes[i].bvh.node_count;
    }
    /* triangles: those stored, one copy of each instanced mesh. */
    return Py_BuildValue("{s:L,s:i,s:d,s:d,s:i,s:i,s:L,s:L,s:L,s:L,s:O,s:i,s:i,s:L,s:L,s:i,s:L,s:d,s:(ddd),s:L,s:O}", "triangles",
                         (long long)sc->bvh.tri_count + inst_tris,
                         "bvh_nodes", sc->bvh.node_count, "bvh_sah", bvh_sah_cost(&sc->bvh),
                         "bvh_sah_wide", bvh_sah_cost_wide(&sc->bvh), "lights", sc->lights.count - emissive,
                         "emissive_triangles", emissive, "dropped_nonfinite", (long long)sc->dropped_nonfinite,
                         "dropped_degenerate", (long long)sc->dropped_degenerate,
                         "dropped_lights", (long long)sc->dropped_lights, "bytes", (long long)self->bytes,
                         "smooth_normals", sc->normals ? Py_True : Py_False, "instances", is->count,
                         "instance_meshes", is->mesh_count, "instanced_triangles", (long long)inst_tris,
                         "blas_nodes", (long long)blas_nodes, "tlas_nodes", is->node_count,
                         "dropped_instances", (long long)is->dropped, "world_select", (double)sc->env_select,
                         "origin", sc->origin[0], sc->origin[1], sc->origin[2],
                         "dropped_tangents", (long long)sc->dropped_tangents,
                         "tangents", sc->tangents ? Py_True : Py_False);
}

static PyMethodDef Scene_methods[] = {
    {"render_tile", (PyCFunction)(void (*)(void))Scene_render_tile, METH_VARARGS | METH_KEYWORDS,
     "render_tile(x0, y0, w, h, sample_start, sample_count, out, m2=None, active=None, *, depth=None,\n"
     "            normal=None, albedo=None, denoising_normal=None, emission=None, environment=None,\n"
     "            diffuse_direct=None, ..., transmission_color=None, mist=None, ao=None, position=None,\n"
     "            mist_settings=(start, depth, falloff), ao_distance=10.0, object_index=None,\n"
     "            material_index=None, crypto_object=None, crypto_material=None, crypto_asset=None,\n"
     "            crypto_slots=0, uv=None, aovs=None, catcher=None,\n"
     "            lightgroups=None, vector=None) -> dict\n"
     "Renders a tile (y up from the bottom row) into out, a float32 buffer of w*h*4 RGBA (the\n"
     "samples' mean colour and coverage), m2 (w*h float32: mean squared luminance) and only where\n"
     "active (w*h bytes) is non-zero, releasing the GIL. The data passes, each computed only if\n"
     "given: depth (w*h, the first sample's camera z-depth, 0 on a miss), normal, albedo and\n"
     "denoising_normal (w*h*3, means); the crypto_* buffers (w*h*crypto_slots*2) are added to in\n"
     "place; catcher (w*h*11) takes the shadow catcher's sums (integrator.h), lightgroups (w*h*3*groups) the light groups;\n"
     "vector (w*h*5) the first hit's motion. Returns rays traced, non-finite samples dropped, completed."},
    {"cancel", Scene_cancel, METH_NOARGS, "Stops every running and later render_tile soon."},
    {"with_camera", Scene_with_camera, METH_VARARGS,
     "with_camera(camera, width, height) -> Scene\n"
     "The same scene through another camera (world space, as Scene's) at another resolution,\n"
     "sharing every other array and the origin (no copy, no BVH build); it keeps this scene\n"
     "alive and has its own cancel flag."},
    {"with_first_shadow_rays", Scene_with_first_shadow_rays, METH_VARARGS,
     "with_first_shadow_rays(n) -> Scene\n"
     "The same scene with n shadow rays at the first hit of each camera path (a new Scene's\n"
     "are its shadow_rays), sharing everything else as with_camera does."},
    {"stats", Scene_stats, METH_NOARGS, "Counts and memory of the built scene."},
    {NULL, NULL, 0, NULL}};

static PyType_Slot Scene_slots[] = {
    {Py_tp_doc, "Scene(vertices, triangles, tri_material, materials, lights, camera, world, width, height, *,\n"
                "      normals=None, shadow_rays=1, max_bounces=8, seed=0, use_mis=True, branch_rays=1,\n"
                "      uvs=None, textures=None, environment=None, caustic_targets=None, caustic_fraction=0,\n"
                "      clamp=0, tri_flags=None, film_transparent=False, meshes=None, instance_mesh=None,\n"
                "      instance_transforms=None, world_hidden=0, origin=None, programs=None, tangents=None,\n"
                "      object_transforms=None, tri_transform=None, transparent_max_bounces=8, tri_object=None,\n"
                "      instance_object=None, object_ids=None, material_ids=None, material_aovs=None,\n"
                "      normal_index=None)\n"
                "normals: 9 floats a triangle (its corners' normals); with normal_index (3 ints a triangle),\n"
                "rows of 3 floats, each corner's normal the row it names (a vertex's, shared by its corners).\n"
                "tangents: 12 floats a triangle, per corner (x, y, z, bitangent sign) of the UV map's tangent.\n"
                "An immutable scene: validated, BVH built, ready to render tiles from many threads.\n"
                "origin: the world position (three numbers, default 0) that vertices, lights, caustic\n"
                "targets and instance translations are given relative to; the camera is in world space."},
    {Py_tp_init, Scene_init},
    {Py_tp_new, PyType_GenericNew},
    {Py_tp_dealloc, Scene_dealloc},
    {Py_tp_methods, Scene_methods},
    {0, NULL}};

static PyType_Spec Scene_spec = {"kajiya._core.Scene", sizeof(SceneObject), 0, Py_TPFLAGS_DEFAULT, Scene_slots};

static struct PyModuleDef core_module = {PyModuleDef_HEAD_INIT, "_core",
                                         "Kajiya's native path-tracing core.", -1, NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__core(void) {
    PyObject *m = PyModule_Create(&core_module);
    if (!m) return NULL;
    PyObject *tp = PyType_FromSpec(&Scene_spec);
    if (!tp || PyModule_AddObjectRef(m, "Scene", tp) != 0) {
        Py_XDECREF(tp);
        Py_DECREF(m);
        return NULL;
    }
    PyObject *testing = testing_module_create(tp);
    Py_DECREF(tp);
    if (!testing || PyModule_AddObjectRef(m, "testing", testing) != 0) {
        Py_XDECREF(testing);
        Py_DECREF(m);
        return NULL;
    }
    Py_DECREF(testing);
    if (PyModule_AddIntConstant(m, "VOLUME_FLOATS", VOLUME_FLOATS) || PyModule_AddIntConstant(m, "VOLUME_LOBES", VOLUME_LOBES) ||
        PyModule_AddIntConstant(m, "VOLUME_HETERO_FLOATS", VOLUME_HETERO_FLOATS) ||
        PyModule_AddIntConstant(m, "VOLUME_PHASE0", VOLUME_PHASE0) ||
        PyModule_AddIntConstant(m, "MATERIAL_FLOATS", MATERIAL_FLOATS) || PyModule_AddIntConstant(m, "LIGHT_FLOATS", LIGHT_FLOATS) ||
        PyModule_AddIntConstant(m, "MATERIAL_TRANSPARENT", MATERIAL_TRANSPARENT) ||
        PyModule_AddIntConstant(m, "MATERIAL_HOLDOUT", MATERIAL_HOLDOUT) ||
        PyModule_AddIntConstant(m, "SVM_HEADER", SVM_HEADER) ||
        PyModule_AddIntConstant(m, "SVM_HEADER_TRANSPARENT", SVM_HEADER_TRANSPARENT) ||
        PyModule_AddIntConstant(m, "SVM_HEADER_EMISSION", SVM_HEADER_EMISSION) ||
        PyModule_AddIntConstant(m, "CAMERA_FLOATS", CAMERA_FLOATS) || PyModule_AddIntConstant(m, "LIGHT_POINT", LIGHT_POINT) ||
        PyModule_AddIntConstant(m, "LIGHT_SPHERE", LIGHT_SPHERE) || PyModule_AddIntConstant(m, "LIGHT_RECT", LIGHT_RECT) ||
        PyModule_AddIntConstant(m, "LIGHT_ELLIPSE", LIGHT_ELLIPSE) ||
        PyModule_AddIntConstant(m, "SVM_HEADER", SVM_HEADER) ||
        PyModule_AddIntConstant(m, "SVM_HEADER_NORMAL", SVM_HEADER_NORMAL) ||
        PyModule_AddIntConstant(m, "SVM_HEADER_FLAGS", SVM_HEADER_FLAGS) ||
        PyModule_AddIntConstant(m, "LIGHT_POINT_SOFT", LIGHT_POINT_SOFT) ||
        PyModule_AddIntConstant(m, "LIGHT_SUN", LIGHT_SUN) ||
        PyModule_AddIntConstant(m, "LIGHT_NO_SHADOW", LIGHT_NO_SHADOW) ||
        PyModule_AddIntConstant(m, "MAX_LIGHTGROUPS", MAX_LIGHTGROUPS) ||
        PyModule_AddIntConstant(m, "MAX_LOBES", MAX_LOBES) || PyModule_AddIntConstant(m, "LOBE_FLOATS", LOBE_FLOATS) ||
        PyModule_AddIntConstant(m, "LOBE_LAMBERT", LOBE_LAMBERT) || PyModule_AddIntConstant(m, "LOBE_PHONG", LOBE_PHONG) ||
        PyModule_AddIntConstant(m, "LOBE_BLINN", LOBE_BLINN) || PyModule_AddIntConstant(m, "LOBE_MIRROR", LOBE_MIRROR) ||
        PyModule_AddIntConstant(m, "LOBE_DIELECTRIC", LOBE_DIELECTRIC) ||
        PyModule_AddIntConstant(m, "LOBE_REFRACTION", LOBE_REFRACTION)) {
        Py_DECREF(m);
        return NULL;
    }
    /* The microfacet lobes and their flags (microfacet.h). */
    if (PyModule_AddIntConstant(m, "LOBE_MICROFACET", LOBE_MICROFACET) ||
        PyModule_AddIntConstant(m, "LOBE_MICROFACET_GLASS", LOBE_MICROFACET_GLASS) ||
        PyModule_AddIntConstant(m, "LOBE_MICROFACET_REFRACTION", LOBE_MICROFACET_REFRACTION) ||
        PyModule_AddIntConstant(m, "LOBE_SHEEN", LOBE_SHEEN) ||
        PyModule_AddIntConstant(m, "LOBE_TRANSLUCENT", LOBE_TRANSLUCENT) ||
        PyModule_AddIntConstant(m, "LOBE_VELVET", LOBE_VELVET) ||
        PyModule_AddIntConstant(m, "LOBE_HAIR", LOBE_HAIR) || PyModule_AddIntConstant(m, "LOBE_HAIR_REFLECTION", LOBE_HAIR_REFLECTION) ||
        PyModule_AddIntConstant(m, "LOBE_HAIR_TRANSMISSION", LOBE_HAIR_TRANSMISSION) ||
        PyModule_AddIntConstant(m, "MF_BECKMANN", MF_BECKMANN) ||
        PyModule_AddIntConstant(m, "MF_MULTISCATTER", MF_MULTISCATTER) ||
        PyModule_AddIntConstant(m, "MF_FRESNEL_SCHLICK", MF_FRESNEL_SCHLICK) ||
        PyModule_AddIntConstant(m, "MF_FRESNEL_GENERALIZED", MF_FRESNEL_GENERALIZED) ||
        PyModule_AddIntConstant(m, "MF_FRESNEL_F82", MF_FRESNEL_F82) ||
        PyModule_AddIntConstant(m, "MF_FRESNEL_CONDUCTOR", MF_FRESNEL_CONDUCTOR) || PyModule_AddIntConstant(m, "MF_COAT", MF_COAT)) {
        Py_DECREF(m);
        return NULL;
    }
    /* Image Texture extensions and interpolations (texture.h). */
    if (PyModule_AddIntConstant(m, "WRAP_REPEAT", WRAP_REPEAT) || PyModule_AddIntConstant(m, "WRAP_EXTEND", WRAP_EXTEND) ||
        PyModule_AddIntConstant(m, "WRAP_CLIP", WRAP_CLIP) || PyModule_AddIntConstant(m, "WRAP_MIRROR", WRAP_MIRROR) ||
        PyModule_AddIntConstant(m, "INTERP_LINEAR", INTERP_LINEAR) ||
        PyModule_AddIntConstant(m, "INTERP_CLOSEST", INTERP_CLOSEST) ||
        PyModule_AddIntConstant(m, "INTERP_CUBIC", INTERP_CUBIC)) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
