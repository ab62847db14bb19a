/* Entry points for the tests and benchmarks only, the submodule
 * _core.testing: a material's BSDF sampled and evaluated at given
 * directions (the chi-square tests of sample() against pdf()), the
 * dielectric Fresnel term, and closest hits of a batch of rays (the BVH
 * against brute force and Embree). Nothing in the add-on calls them. */

#include "binding.h"

static int parse_material(PyObject *o, material_t *mat) {
    Py_buffer b;
    Py_ssize_t n;
    if (get_buffer(o, "material", 'f', 0, &b, &n)) return -1;
    int rc = n == MATERIAL_FLOATS ? material_from_row(mat, b.buf) : -1;
    PyBuffer_Release(&b);
    if (rc) PyErr_Format(PyExc_ValueError, "material: expected a valid row of %d floats", MATERIAL_FLOATS);
    return rc;
}

/* hair=(tx, ty, tz, h, random) of the entry points below: the strand a
 * material's hair lobes see (its shading normal +z), as bsdf_set_hair. */
static int parse_hair(PyObject *o, bsdf_t *b) {
    if (o == NULL || o == Py_None) return 0;
    hair_geom_t g;
    float random;
    if (!PyArg_ParseTuple(o, "fffff", &g.t.x, &g.t.y, &g.t.z, &g.h, &random)) return -1;
    g.n = v3(0, 0, 1);
    bsdf_set_hair(b, &g, random);
    return 0;
}

/* bsdf_sample(material, wo, u, wi, weight, pdf, delta, entering=True, hair=None):
 * n samples from 2n uniforms u; a failed sample has pdf 0, weight 0. */
static PyObject *py_bsdf_sample(PyObject *mod, PyObject *args, PyObject *kw) {
    (void)mod;
    static char *kwlist[] = {"material", "wo", "u", "wi", "weight", "pdf", "delta", "entering", "hair", NULL};
    PyObject *o_m, *o_u, *o_wi, *o_w, *o_p, *o_d, *o_h = NULL;
    float wx, wy, wz;
    int entering = 1;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O(fff)OOOOO|pO", kwlist, &o_m, &wx, &wy, &wz, &o_u, &o_wi,
                                     &o_w, &o_p, &o_d, &entering, &o_h))
        return NULL;
    material_t mat;
    if (parse_material(o_m, &mat)) return NULL;
    const buffer_spec spec[5] = {{o_u, "u", 'f', 0}, {o_wi, "wi", 'f', 1}, {o_w, "weight", 'f', 1},
                                 {o_p, "pdf", 'f', 1}, {o_d, "delta", 'i', 1}};
    Py_buffer v[5];
    Py_ssize_t c[5];
    if (get_buffers(spec, 5, v, c)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = c[0] / 2;
    if (c[0] % 2 || c[1] != 3 * n || c[2] != 3 * n || c[3] != n || c[4] != n) {
        PyErr_SetString(PyExc_ValueError, "u: 2n floats; wi, weight: 3n; pdf, delta: n");
        goto done;
    }
    bsdf_t b;
    bsdf_init(&b, &mat, NULL, entering);
    if (parse_hair(o_h, &b)) goto done;
    vec3 wo = v3(wx, wy, wz);
    const float *u = v[0].buf;
    float *wi = v[1].buf, *w = v[2].buf, *p = v[3].buf;
    int32_t *d = v[4].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        bsdf_sample_t s;
        if (bsdf_sample(&b, wo, u[2 * i], u[2 * i + 1], &s)) {
            wi[3 * i] = s.wi.x; wi[3 * i + 1] = s.wi.y; wi[3 * i + 2] = s.wi.z;
            w[3 * i] = s.weight.x; w[3 * i + 1] = s.weight.y; w[3 * i + 2] = s.weight.z;
            p[i] = s.pdf; d[i] = s.delta;
        } else {
            wi[3 * i] = wi[3 * i + 1] = wi[3 * i + 2] = 0.0f;
            w[3 * i] = w[3 * i + 1] = w[3 * i + 2] = 0.0f;
            p[i] = 0.0f; d[i] = -1;
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_buffers(v, 5);
    return ret;
}

/* bsdf_eval(material, wo, wi, f, pdf, entering=True, hair=None): f (3n) and pdf (n) at n directions. */
static PyObject *py_bsdf_eval(PyObject *mod, PyObject *args, PyObject *kw) {
    (void)mod;
    static char *kwlist[] = {"material", "wo", "wi", "f", "pdf", "entering", "hair", NULL};
    PyObject *o_m, *o_wi, *o_f, *o_p, *o_h = NULL;
    float wx, wy, wz;
    int entering = 1;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O(fff)OOO|pO", kwlist, &o_m, &wx, &wy, &wz, &o_wi, &o_f, &o_p,
                                     &entering, &o_h))
        return NULL;
    material_t mat;
    if (parse_material(o_m, &mat)) return NULL;
    const buffer_spec spec[3] = {{o_wi, "wi", 'f', 0}, {o_f, "f", 'f', 1}, {o_p, "pdf", 'f', 1}};
    Py_buffer v[3];
    Py_ssize_t c[3];
    if (get_buffers(spec, 3, v, c)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = c[0] / 3;
    if (c[0] % 3 || c[1] != c[0] || c[2] != n) {
        PyErr_SetString(PyExc_ValueError, "wi, f: 3n floats; pdf: n");
        goto done;
    }
    bsdf_t b;
    bsdf_init(&b, &mat, NULL, entering);
    if (parse_hair(o_h, &b)) goto done;
    vec3 wo = v3(wx, wy, wz);
    const float *wi = v[0].buf;
    float *f = v[1].buf, *p = v[2].buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        vec3 w = v3(wi[3 * i], wi[3 * i + 1], wi[3 * i + 2]);
        vec3 fv = bsdf_eval(&b, wo, w);
        f[3 * i] = fv.x; f[3 * i + 1] = fv.y; f[3 * i + 2] = fv.z;
        p[i] = bsdf_pdf(&b, wo, w);
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_buffers(v, 3);
    return ret;
}

static PyObject *py_fresnel(PyObject *mod, PyObject *args) {
    (void)mod;
    float c, eta;
    if (!PyArg_ParseTuple(args, "ff", &c, &eta)) return NULL;
    return PyFloat_FromDouble(fresnel_dielectric(c, eta));
}

static PyObject *py_glossy_exponent(PyObject *mod, PyObject *args) {
    (void)mod;
    int type;
    double r;
    if (!PyArg_ParseTuple(args, "id", &type, &r)) return NULL;
    return PyFloat_FromDouble(bsdf_glossy_exponent(type, r));
}

/* trace_rays(scene, origins, directions, t, prim, inst=None): closest hits
 * of a batch of rays, for tests and benchmarks of the BVH: t = inf and
 * prim = -1 where a ray misses; prim is the input triangle. The origins are
 * in the scene's coordinates, relative to its origin as its vertices are. */
static PyObject *py_trace_rays(PyObject *mod, PyObject *args) {
    PyObject *o_s, *o_o, *o_d, *o_t, *o_p, *o_i = Py_None;
    if (!PyArg_ParseTuple(args, "OOOOO|O", &o_s, &o_o, &o_d, &o_t, &o_p, &o_i)) return NULL;
    PyObject *tp = PyObject_GetAttrString(mod, "Scene");
    int is_scene = tp ? PyObject_IsInstance(o_s, tp) : -1;
    Py_XDECREF(tp);
    if (is_scene <= 0) {
        if (is_scene == 0) PyErr_SetString(PyExc_TypeError, "trace_rays: expected a Scene");
        return NULL;
    }
    scene_t *sc = require_scene((SceneObject *)o_s);
    if (!sc) return NULL;
    int have_inst = o_i != Py_None;
    const buffer_spec spec[5] = {{o_o, "origins", 'f', 0}, {o_d, "directions", 'f', 0}, {o_t, "t", 'f', 1},
                                 {o_p, "prim", 'i', 1}, {o_i, "inst", 'i', 1}};
    Py_buffer v[5];
    Py_ssize_t c[5];
    int nbuf = have_inst ? 5 : 4;
    if (get_buffers(spec, nbuf, v, c)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = c[0] / 3;
    if (c[0] % 3 || c[1] != c[0] || c[2] != n || c[3] != n || (have_inst && c[4] != n)) {
        PyErr_SetString(PyExc_ValueError, "origins and directions: 3n floats; t, prim and inst: n items");
        goto done;
    }
    const float *o = v[0].buf, *d = v[1].buf;
    float *t = v[2].buf;
    int32_t *p = v[3].buf, *ins = have_inst ? v[4].buf : NULL;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        ray_t r = ray_make(v3(o[3 * i], o[3 * i + 1], o[3 * i + 2]), v3(d[3 * i], d[3 * i + 1], d[3 * i + 2]));
        hit_t h;
        int32_t hi = -1;
        if (scene_intersect(sc, &r, INFINITY, &h)) {
            t[i] = h.t;
            if (h.inst >= 0) {
                const instance_t *in = &sc->instances.instances[h.inst];
                const inst_mesh_t *g = &sc->instances.meshes[in->mesh];
                p[i] = (g->curves ? g->curves->bvh.tri_index : g->bvh.tri_index)[h.prim];  /* a curve: its segment */
                hi = in->source;
            } else {
                p[i] = sc->bvh.tri_index[h.prim];
            }
        } else {
            t[i] = INFINITY;
            p[i] = -1;
        }
        if (ins) ins[i] = hi;
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    release_buffers(v, nbuf);
    return ret;
}

/* svm_run(code, hits, out): one shader program (svm.h) run at n hits, each
 * 18 floats (uv, position, normal, true normal, incoming, backfacing as
 * vec3s), into out: n x MAX_LOBES x (colour factor, roughness), -1 where
 * the program gives none. No textures. */
static PyObject *py_svm_run(PyObject *mod, PyObject *args) {
    (void)mod;
    PyObject *o_c, *o_h, *o_o;
    if (!PyArg_ParseTuple(args, "OOO", &o_c, &o_h, &o_o)) return NULL;
    buffer_spec spec[3] = {{o_c, "code", 'i', 0}, {o_h, "hits", 'f', 0}, {o_o, "out", 'f', 1}};
    Py_buffer v[3];
    Py_ssize_t n[3];
    if (get_buffers(spec, 3, v, n)) return NULL;
    const char *why = NULL;
    int32_t zero = 0;
    /* The surface's inputs, SVM_IN_UV to SVM_IN_BACKFACING; the others (the world's ray) are zero. */
    enum { SURFACE_INPUTS = SVM_IN_BACKFACING + 1 };
    Py_ssize_t hits = n[1] / (3 * SURFACE_INPUTS);
    if (n[1] % (3 * SURFACE_INPUTS) || n[2] != hits * MAX_LOBES * 4) {
        PyErr_SetString(PyExc_ValueError, "hits: 18 floats each; out: 16 floats a hit");
    } else if (svm_validate(v[0].buf, n[0], &zero, 1, &why)) {
        PyErr_Format(PyExc_ValueError, "program: %s", why);
    } else {
        const float *h = v[1].buf;
        float *out = v[2].buf;
        for (Py_ssize_t i = 0; i < hits; i++) {
            svm_hit_t hit;
            memset(&hit, 0, sizeof hit);
            for (int k = 0; k < SURFACE_INPUTS; k++)
                hit.in[k] = v3(h[18 * i + 3 * k], h[18 * i + 3 * k + 1], h[18 * i + 3 * k + 2]);
            svm_result_t r;
            svm_run(v[0].buf, &hit, NULL, 0, &r);
            for (int l = 0; l < MAX_LOBES; l++) {
                float *o = out + (i * MAX_LOBES + l) * 4;
                o[0] = r.has_color[l] ? r.color[l].x : -1.0f;
                o[1] = r.has_color[l] ? r.color[l].y : -1.0f;
                o[2] = r.has_color[l] ? r.color[l].z : -1.0f;
                o[3] = r.has_roughness[l] ? r.roughness[l] : -1.0f;
            }
        }
        release_buffers(v, 3);
        Py_RETURN_NONE;
    }
    release_buffers(v, 3);
    return NULL;
}

/* phase_sample(kind, g, p1, p2, u, cos_theta, pdf) and phase_eval(kind, g,
 * p1, p2, cos_theta, pdf): a volume lobe's phase function (volume.h's
 * PHASE_*, its row's g and parameters) sampled from n uniforms, or
 * evaluated at n cosines (float32 buffers). */
static PyObject *py_phase(PyObject *args, int sample) {
    int kind;
    float g, p1, p2;
    PyObject *o_in, *o_cos, *o_pdf;
    if (sample ? !PyArg_ParseTuple(args, "ifffOOO", &kind, &g, &p1, &p2, &o_in, &o_cos, &o_pdf)
               : !PyArg_ParseTuple(args, "ifffOO", &kind, &g, &p1, &p2, &o_cos, &o_pdf))
        return NULL;
    phase_t ph;
    if (phase_setup(&ph, kind, g, p1, p2)) {
        PyErr_SetString(PyExc_ValueError, "phase: unknown kind");
        return NULL;
    }
    const buffer_spec spec[3] = {{o_cos, "cos_theta", 'f', 1}, {o_pdf, "pdf", 'f', 1}, {sample ? o_in : o_cos, "u", 'f', 0}};
    Py_buffer v[3];
    Py_ssize_t c[3];
    if (get_buffers(spec, sample ? 3 : 2, v, c)) return NULL;
    if (c[0] != c[1] || (sample && c[2] != c[0])) {
        release_buffers(v, sample ? 3 : 2);
        PyErr_SetString(PyExc_ValueError, "phase: buffers of n floats");
        return NULL;
    }
    float *cs = v[0].buf, *pdf = v[1].buf;
    const float *u = sample ? v[2].buf : NULL;
    for (Py_ssize_t i = 0; i < c[0]; i++) {
        if (sample) cs[i] = phase_sample_cos(&ph, u[i]);
        pdf[i] = phase_eval(&ph, cs[i]);
    }
    release_buffers(v, sample ? 3 : 2);
    Py_RETURN_NONE;
}
static PyObject *py_phase_sample(PyObject *mod, PyObject *args) { (void)mod; return py_phase(args, 1); }
static PyObject *py_phase_eval(PyObject *mod, PyObject *args) { (void)mod; return py_phase(args, 0); }

static PyMethodDef testing_methods[] = {
    {"phase_sample", py_phase_sample, METH_VARARGS,
     "phase_sample(kind, g, p1, p2, u, cos_theta, pdf): n cosines from a volume phase function and their pdf"},
    {"phase_eval", py_phase_eval, METH_VARARGS,
     "phase_eval(kind, g, p1, p2, cos_theta, pdf): a volume phase function's density at n cosines"},
    {"svm_run", py_svm_run, METH_VARARGS, "svm_run(code, hits, out): a shader program at n hits"},
    {"bsdf_sample", (PyCFunction)(void (*)(void))py_bsdf_sample, METH_VARARGS | METH_KEYWORDS,
     "bsdf_sample(material, wo, u, wi, weight, pdf, delta, entering=True): n samples of a material row."},
    {"bsdf_eval", (PyCFunction)(void (*)(void))py_bsdf_eval, METH_VARARGS | METH_KEYWORDS,
     "bsdf_eval(material, wo, wi, f, pdf, entering=True): f and the sampling pdf at n directions."},
    {"fresnel_dielectric", py_fresnel, METH_VARARGS, "fresnel_dielectric(cos_i, eta) -> F"},
    {"glossy_exponent", py_glossy_exponent, METH_VARARGS,
     "glossy_exponent(LOBE_PHONG or LOBE_BLINN, roughness) -> the exponent bsdf_glossy_exponent gives"},
    {"trace_rays", py_trace_rays, METH_VARARGS,
     "trace_rays(scene, origins, directions, t, prim, inst=None): closest hits of n rays (float32\n"
     "3n, 3n; out float32 n, int32 n, int32 n); a miss gives t = inf, prim = -1; prim is the input\n"
     "triangle of the world mesh or, where inst >= 0, of that instance's mesh (inst: the index\n"
     "in instance_mesh). Releases the GIL."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef testing_module = {PyModuleDef_HEAD_INIT, "_core.testing",
                                            "Test-only entry points of Kajiya's core.", -1, testing_methods,
                                            NULL, NULL, NULL, NULL};

PyObject *testing_module_create(PyObject *scene_type) {
    PyObject *m = PyModule_Create(&testing_module);
    if (m && PyModule_AddObjectRef(m, "Scene", scene_type) != 0) Py_CLEAR(m);
    return m;
}
