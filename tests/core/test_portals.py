"""Light portals in the core: a floor point under a portal, lit by an image
world (Cycles' background.h: half the world's shadow rays through the
portals facing the point, half by the map, the pdf the mixture's). With
MIS, with shadow rays alone and with BSDF rays alone it agrees with the
same scene without the portal; a point behind the portal ignores it."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, light_row, render

Z = sidak_z(0.01, 4)


def estimate(portal, x=(0.1, 0.2), spp=256, **kw):
    rng = np.random.default_rng(5)
    env = (1, 64, 32, (0.2 + rng.uniform(0, 1, 64 * 32 * 3)).astype(np.float32))
    portals = None
    if portal:
        # A 1 x 1 window at height 1 facing down (u x v = -z).
        portals = np.array([light_row(_core.LIGHT_RECT, (1, 1, 1), p=(0, 0, 1), u=(0.5, 0, 0), v=(0, -0.5, 0))])
    scene = build([floor(1.0) + (0,)], [diffuse(1.0)], camera=camera_looking_down(0.5, 1e-6, x=x[0], y=x[1]),
                  max_bounces=0, size=(16, 16), environment=env, portals=portals, **kw)
    img = render(scene, 16, 16, spp)[..., 0].ravel().astype(np.float64)
    return img.mean(), img.std(ddof=1) / math.sqrt(img.size)


@pytest.mark.parametrize("technique", ["mis", "shadow", "bsdf"])
def test_portal_sampling_is_unbiased(technique):
    kw = {"shadow": dict(use_mis=False), "bsdf": dict(shadow_rays=0), "mis": dict()}[technique]
    ref, se_ref = estimate(False, spp=1024)
    got, se = estimate(True, **kw)
    assert abs(got - ref) < Z * math.hypot(se, se_ref) + 1e-5 * ref, (got, ref, se, se_ref)


def test_a_portal_facing_away_changes_nothing():
    """Above the portal's plane no portal faces the point: the map alone, the
    same image bit for bit."""
    a = estimate(False, spp=16)
    rng = np.random.default_rng(5)
    env = (1, 64, 32, (0.2 + rng.uniform(0, 1, 64 * 32 * 3)).astype(np.float32))
    scenes = []
    for portals in (None, np.array([light_row(_core.LIGHT_RECT, (1, 1, 1), p=(0, 0, -1), u=(0.5, 0, 0),
                                              v=(0, -0.5, 0))])):
        scenes.append(build([floor(1.0) + (0,)], [diffuse(1.0)], camera=camera_looking_down(0.5, 1e-6),
                            max_bounces=0, size=(8, 8), environment=env, portals=portals))
    assert a[0] > 0
    assert np.array_equal(render(scenes[0], 8, 8, 16), render(scenes[1], 8, 8, 16))
