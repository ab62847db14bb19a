/* What the production binding (module.c) and the test-only one (testing.c)
 * share: the Scene object's layout and the buffer helpers. Built against the
 * limited C API of Python 3.11, so one abi3 binary loads in every Python
 * from 3.11 on. */
#ifndef KAJIYA_BINDING_H
#define KAJIYA_BINDING_H

#define Py_LIMITED_API 0x030B0000
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "integrator.h"

typedef struct {
    PyObject_HEAD
    scene_t *scene;
    int64_t bytes;
    /* A Scene made by with_camera shares the data of `base` (which it keeps
     * alive) and owns only its scene_t: camera, resolution, cancel flag. */
    PyObject *base;
} SceneObject;

/* A C-contiguous buffer of 4-byte items of kind 'f' (float32) or 'i'
 * (int32), as numpy hands them over without a copy. */
int get_buffer(PyObject *obj, const char *name, char kind, int writable, Py_buffer *view, Py_ssize_t *count);

typedef struct {
    PyObject *obj;
    const char *name;
    char kind;
    int writable;
} buffer_spec;

/* All of them or none: on failure the ones already held are released. */
int get_buffers(const buffer_spec *spec, int n, Py_buffer *views, Py_ssize_t *counts);
void release_buffers(Py_buffer *views, int n);

/* The built scene, or NULL with a RuntimeError set. */
scene_t *require_scene(SceneObject *self);

/* The submodule _core.testing; scene_type is the Scene type its functions accept. */
PyObject *testing_module_create(PyObject *scene_type);

#endif
