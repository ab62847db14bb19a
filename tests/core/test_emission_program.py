"""Emission given by a shader program (svm.h's SVM_HEADER_EMISSION): an
emissive triangle whose program paints half of it renders as the constant
emitter of that half alone, by shadow rays (the program run at the light
sample's point), by BSDF rays that hit it (run at the hit), and by both
under MIS. The row's emission is only the estimate that makes the
triangles lights and chooses among them."""

import numpy as np
import pytest

import _core
from kajiya_test_util import block_z, sidak_z
from scenes import build, camera_looking_down, diffuse, emitter, floor, look_at, material, quad, render

INPUT, MATH, COMBINE = 1, 2, 14            # svm.h opcodes
IN_POSITION = 1                            # SVM_IN_POSITION
GREATER_THAN, MULTIPLY = 14, 2             # shader_graph.MATH_OPS indices
L = 4.0
RES, SPP, BLOCK = 24, 64, 4


def half_program():
    """Emission (L, L, L) where world x > 0, else 0."""
    consts = [0.0, L]
    pos, g, m, e = 2, 5, 6, 7
    code = [INPUT, IN_POSITION, pos, MATH, GREATER_THAN, g, pos, 0, 0, MATH, MULTIPLY, m, g, 1, 1,
            COMBINE, e, m, m, m, 0]
    head = [10, len(consts), len(code)] + [-1] * (_core.SVM_HEADER - 3)
    head[_core.SVM_HEADER_EMISSION] = e
    return np.concatenate([np.array(head, np.int32), np.asarray(consts, np.float32).view(np.int32),
                           np.array(code, np.int32)])


def scene(painted, seed, **kw):
    fv, ft = floor()
    if painted:
        v, t = quad(-0.5, 0.5, -0.5, 0.5, 1.0, flip=True)
        kw["programs"] = (np.array([-1, 0], np.int32), half_program())
    else:
        v, t = quad(0.0, 0.5, -0.5, 0.5, 1.0, flip=True)
    return build([(fv, ft, 0), (v, t, 1)], [diffuse(0.5), emitter(L)], camera=camera_looking_down(0.9, 0.9),
                 size=(RES, RES), seed=seed, max_bounces=0, **kw)


@pytest.mark.parametrize("kw", [{}, {"use_mis": 0}, {"shadow_rays": 0}], ids=["mis", "shadow_rays", "bsdf_rays"])
def test_a_painted_emitter_lights_as_the_part_it_paints(kw):
    a = [render(scene(True, s, **kw), RES, RES, SPP) for s in (1, 2)]
    b = [render(scene(False, s, **kw), RES, RES, SPP) for s in (1, 2)]
    assert all(np.all(np.isfinite(x)) for x in a)
    z, ma, mb = block_z(a[0], a[1], b[0], b[1], BLOCK)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < sidak_z(0.01, z.size), (worst, ma[worst], mb[worst], z[worst])
    # Not trivially: the floor under the dark half is darker than under the lit one.
    assert ma[:, : ma.shape[1] // 3].mean() < 0.7 * ma[:, -ma.shape[1] // 3:].mean()


def test_the_camera_sees_the_painted_half():
    """Seen directly (from below, looking up at it): L where x > 0, 0 elsewhere."""
    v, t = quad(-0.5, 0.5, -0.5, 0.5, 1.0, flip=True)
    cam = look_at((0.0, 0.0, 0.2), (0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), half=0.4)
    sc = build([(v, t, 0)], [emitter(L)], camera=cam, size=(8, 8), programs=(np.array([0], np.int32), half_program()))
    img = render(sc, 8, 8, 4)[..., :3]
    left, right = img[:, :4], img[:, 4:]
    assert np.allclose(np.sort([left.mean(), right.mean()]), [0.0, L], atol=1e-5), (left.mean(), right.mean())


def test_an_emission_register_out_of_range_is_refused():
    words = half_program()
    words[_core.SVM_HEADER_EMISSION] = 9
    with pytest.raises(ValueError, match="programs"):
        build([floor() + (0,)], [material(emission=(1, 1, 1))], programs=(np.array([0], np.int32), words))
