"""Shadow rays at the first hit of a camera path (Scene.with_first_shadow_rays):
any count there, with any count beyond, MIS or not, estimates the same
radiance (the MIS weights of the first hit's BSDF rays take its count),
and more of them lower the direct light's noise."""

import gc
import math

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, emitter, floor, light_row, polygon_irradiance, quad, render
from test_core import iid_estimate, sidak_z

RHO, RADIANCE = 0.5, 3.0
P = np.array([0.3, -0.1, 0.0])
# Six configurations per test below, a 1% chance of a false failure in all.
Z = sidak_z(0.01, 12)


def _rect():
    return light_row(_core.LIGHT_RECT, (RADIANCE,) * 3, p=(0, 0, 0.6), u=(0.5, 0, 0), v=(0, -0.25, 0))


def _direct_scene(first, **kw):
    scene = build([floor() + (0,)], [diffuse(RHO)], lights=[_rect()],
                  camera=camera_looking_down(0.3, 1e-4, x=P[0], y=P[1]), max_bounces=0, size=(16, 16), **kw)
    return scene.with_first_shadow_rays(first)


@pytest.mark.parametrize("first, kw", [(0, {}), (3, {}), (3, dict(use_mis=False)), (2, dict(shadow_rays=0)),
                                       (0, dict(shadow_rays=2)), (5, dict(shadow_rays=2))])
def test_any_first_hit_count_gives_lamberts_formula(first, kw):
    corners = [(-0.5, 0.25, 0.6), (0.5, 0.25, 0.6), (0.5, -0.25, 0.6), (-0.5, -0.25, 0.6)]
    expected = RHO / math.pi * polygon_irradiance(RADIANCE, corners, P, np.array([0, 0, 1.0]))
    mean, se = iid_estimate(_direct_scene(first, **kw), 32, size=16)
    assert abs(mean - expected) < Z * se + 1e-6 * expected, (first, kw, mean, expected, se)


def _bounce_scene(first, **kw):
    """A floor point beside an emissive square (found by BSDF rays too, so
    MIS weighs its hits by the first hit's count) and under a rectangle
    light, with a wall that bounces both back: the first hit's BSDF rays
    meet emitters at depth 1, the wall's at depth 2."""
    v, t = quad(-0.3, 0.3, -0.3, 0.3, 0.5, flip=True)
    wall_v = np.array([(0.8, -1, 0), (0.8, 1, 0), (0.8, 1, 1.2), (0.8, -1, 1.2)], np.float32)
    wall_t = np.array([(0, 2, 1), (0, 3, 2)], np.int32)
    scene = build([floor() + (0,), (v, t, 1), (wall_v, wall_t, 0)], [diffuse(RHO), emitter(2.0)], lights=[_rect()],
                  camera=camera_looking_down(0.3, 1e-4, x=P[0], y=P[1]), max_bounces=3, size=(16, 16), **kw)
    return scene.with_first_shadow_rays(first)


@pytest.mark.parametrize("first, kw", [(4, {}), (4, dict(use_mis=False)), (2, dict(shadow_rays=0)),
                                       (0, {}), (1, dict(shadow_rays=3)), (6, dict(shadow_rays=2))])
def test_any_first_hit_count_keeps_the_estimate_with_bounces(first, kw):
    base_kw = {k: v for k, v in kw.items() if k != "shadow_rays"}
    m0, s0 = iid_estimate(_bounce_scene(1, **base_kw), 64, size=16)
    m1, s1 = iid_estimate(_bounce_scene(first, **kw), 64, size=16)
    assert m0 > 0.05
    assert abs(m1 - m0) < Z * math.hypot(s0, s1), (first, kw, m0, m1, s0, s1)


def test_more_first_hit_rays_lower_the_direct_lights_noise():
    one, four = (render(_direct_scene(n), 16, 16, 1)[..., 0].std() for n in (1, 4))
    assert four < 0.7 * one, (one, four)


def test_with_first_shadow_rays_shares_the_scene_and_checks_its_count():
    base = _direct_scene(1)
    assert np.array_equal(render(base.with_first_shadow_rays(1), 16, 16, 4), render(base, 16, 16, 4))
    expected = render(base.with_first_shadow_rays(3), 16, 16, 4)
    derived = base.with_first_shadow_rays(3)
    del base
    gc.collect()
    assert np.array_equal(render(derived, 16, 16, 4), expected)  # the base's data kept alive
    with pytest.raises(ValueError, match="shadow rays"):
        derived.with_first_shadow_rays(-1)
