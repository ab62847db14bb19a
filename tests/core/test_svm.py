"""Shader programs in the core (svm.h): a program's colour and roughness
reach the lobes exactly as the same values in the material row do, and a
malformed program is refused when the scene is built."""

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, floor, light_row, material, render

MAX_LOBES = _core.MAX_LOBES
END, MATH = 0, 2
HEADER = _core.SVM_HEADER


def program(consts, code, lobes, nregs=None, normal=-1, transparent=-1):
    """Words of one program: lobes are (colour register, roughness register)
    pairs, normal the shading normal's register, transparent the transparent
    weight's register; other slots -1."""
    code = list(code) + [END]
    lobes = list(lobes) + [(-1, -1)] * (MAX_LOBES - len(lobes))
    head = [nregs if nregs is not None else len(consts), len(consts), len(code)] + [r for pair in lobes for r in pair]
    head += [-1] * (HEADER - len(head))
    head[_core.SVM_HEADER_NORMAL] = normal
    head[_core.SVM_HEADER_TRANSPARENT] = transparent
    return np.concatenate([np.array(head, np.int32), np.asarray(consts, np.float32).view(np.int32),
                           np.array(code, np.int32)])


def exponent(r):
    """svm_lobe_roughness's exponent of a float32 roughness (bsdf_glossy_exponent, as float32)."""
    return np.float32(_core.testing.glossy_exponent(_core.LOBE_PHONG, float(np.float32(r))))


def floor_scene(mat, **kw):
    v, t = floor()
    light = light_row(_core.LIGHT_POINT, (5.0, 5.0, 5.0), p=(0.3, -0.2, 1.0))
    return build([(v, t, 0)], [mat], [light], camera=camera_looking_down(1.0, 0.6), world=(0.1, 0.1, 0.1),
                 size=(16, 16), **kw)


@pytest.mark.parametrize("roughness", [0.15, 0.4, 0.8])
def test_program_colour_and_roughness_render_as_the_row_does(roughness):
    """The same Phong + Lambert floor: once with colour and exponent in the
    row, once with the row at the compiler's fallbacks (colour 1, roughness
    0.5) and a program giving them. Same sampler, same lobes: the images
    agree to float rounding of the colour product (x 1 is exact)."""
    c = (0.7, 0.4, 0.2)
    direct = material([(_core.LOBE_PHONG, (0.04,) * 3, exponent(roughness), 1.0), (_core.LOBE_LAMBERT, c, 0, 1.0)])
    fallback = material([(_core.LOBE_PHONG, (0.04,) * 3, exponent(0.5), 1.0), (_core.LOBE_LAMBERT, (1, 1, 1), 0, 1.0)])
    words = program([*c, roughness, 1.0, 1.0, 1.0], [], [(4, 3), (0, -1)])
    a = render(floor_scene(direct), 16, 16, 16)
    b = render(floor_scene(fallback, programs=(np.array([0], np.int32), words)), 16, 16, 16)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-7)
    # And the program did something: the fallback row alone renders otherwise.
    assert np.abs(render(floor_scene(fallback), 16, 16, 16) - a).max() > 1e-2


@pytest.mark.parametrize("roughness", [0.15, 0.4, 0.8])
def test_program_roughness_reaches_a_microfacet_lobe_as_its_alpha(roughness):
    """The same for the GGX lobe of the Glossy Model 'As Cycles': the
    program's roughness r becomes the lobe's alpha r^2, as the row's does."""
    c = (0.7, 0.4, 0.2)
    alpha = np.float32(roughness) * np.float32(roughness)
    direct = material([(_core.LOBE_MICROFACET, (0.9,) * 3, alpha, 1.0), (_core.LOBE_LAMBERT, c, 0, 1.0)])
    fallback = material([(_core.LOBE_MICROFACET, (0.9,) * 3, 0.25, 1.0), (_core.LOBE_LAMBERT, (1, 1, 1), 0, 1.0)])
    words = program([*c, roughness, 1.0, 1.0, 1.0], [], [(4, 3), (0, -1)])
    a = render(floor_scene(direct), 16, 16, 16)
    b = render(floor_scene(fallback, programs=(np.array([0], np.int32), words)), 16, 16, 16)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-7)
    assert np.abs(render(floor_scene(fallback), 16, 16, 16) - a).max() > 1e-2


def test_program_code_runs_before_the_lobes_read_it():
    """A MATH op (0.25 x 2.0 into the colour's green) is executed."""
    words = program([0.3, 0.0, 0.3, 0.25, 2.0], [MATH, 2, 1, 3, 4, 4], [(0, -1)])
    lam = material([(_core.LOBE_LAMBERT, (1, 1, 1), 0, 1.0)])
    ref = material([(_core.LOBE_LAMBERT, (0.3, 0.5, 0.3), 0, 1.0)])
    got = render(floor_scene(lam, programs=(np.array([0], np.int32), words)), 16, 16, 8)
    np.testing.assert_allclose(got, render(floor_scene(ref), 16, 16, 8), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("case", ["opcode", "register", "lobe_register", "transparent_register", "no_end", "offset",
                                  "too_many", "sizes"])
def test_malformed_programs_are_refused(case):
    words = program([0.5, 0.5, 0.5], [], [(0, -1)])
    offsets = np.array([0], np.int32)
    if case == "opcode":
        words = program([0.5, 0.5, 0.5], [99], [(0, -1)])
    elif case == "register":
        words = program([0.5, 0.5, 0.5, 1.0], [MATH, 0, 7, 0, 0, 0], [(0, -1)])
    elif case == "lobe_register":
        words = program([0.5, 0.5, 0.5], [], [(1, -1)])
    elif case == "transparent_register":
        words = program([0.5, 0.5, 0.5], [], [(0, -1)], transparent=1)
    elif case == "no_end":
        words = program([0.5, 0.5, 0.5], [MATH, 0, 0, 0, 0, 0], [(0, -1)])[:-1]
        words[2] -= 1
    elif case == "offset":
        offsets = np.array([len(words)], np.int32)
    elif case == "too_many":
        offsets = np.array([0, 0], np.int32)
    elif case == "sizes":
        words[0] = 1 << 20
    with pytest.raises(ValueError, match="programs"):
        floor_scene(diffuse_row(), programs=(offsets, words))


def diffuse_row():
    return material([(_core.LOBE_LAMBERT, (0.5, 0.5, 0.5), 0, 1.0)])


LOBE_PARAM, LOBE_PARAM3 = 46, 47  # svm.h's SVM_LOBE_PARAM, _PARAM3 (shader_graph.py's)
PARAM_IOR, PARAM_F0 = 0, 1        # svm.h's SVM_PARAM_*


def test_program_lobe_parameters_render_as_the_row_does():
    """A generalized-Fresnel GGX layer over a Lambert: its eta and f0 in the
    row, or the row at other values and a program giving them
    (SVM_LOBE_PARAM, _PARAM3): the same image to float rounding; a field or
    lobe out of range is ignored (the row's)."""
    def row(ior, f0):
        r = material([(_core.LOBE_MICROFACET, (1, 1, 1), 0.09, ior), (_core.LOBE_LAMBERT, (0.5, 0.3, 0.2), 0, 1.0)])
        b = 4
        r[b + 7] = _core.MF_FRESNEL_GENERALIZED
        r[b + 8:b + 11] = f0
        r[b + 15] = 1.0
        r[4 + _core.LOBE_FLOATS + 14] = 1  # the Lambert lies under the layer
        return r
    direct = row(1.8, (0.3, 0.2, 0.1))
    fallback = row(1.5, (0.04, 0.04, 0.04))
    words = program([1.8, 0.3, 0.2, 0.1], [LOBE_PARAM, 0, PARAM_IOR, 0, LOBE_PARAM3, 0, PARAM_F0, 1], [])
    a = render(floor_scene(direct), 16, 16, 16)
    b = render(floor_scene(fallback, programs=(np.array([0], np.int32), words)), 16, 16, 16)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-7)
    assert np.abs(render(floor_scene(fallback), 16, 16, 16) - a).max() > 1e-2
    ignored = program([1.8], [LOBE_PARAM, 0, 99, 0, LOBE_PARAM, MAX_LOBES, PARAM_IOR, 0,
                              LOBE_PARAM3, 0, PARAM_IOR, 0], [], nregs=3)
    c = render(floor_scene(fallback, programs=(np.array([0], np.int32), ignored)), 16, 16, 16)
    np.testing.assert_array_equal(c, render(floor_scene(fallback), 16, 16, 16))
