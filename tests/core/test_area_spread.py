"""Area lights with a Spread (Cycles' kernel/light/area.h): radiance
L max((tan a - tan theta) norm, 0) about the normal, a half the spread,
norm = 1 / (tan a - a). Shadow rays alone, BSDF rays alone and MIS agree
with the irradiance integrated over the light by quadrature, for floor
points whose cone of the spread lies inside the light and across its edge,
on a rectangle, an ellipse and a sheared rectangle (sampled by area)."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, light_row, render

# Šidák over this file's z-tests.
Z = sidak_z(0.01, 36)
H = 1.0
SHAPES = {
    "rect": (_core.LIGHT_RECT, (0.6, 0.0, 0.0), (0.0, -0.4, 0.0)),
    "ellipse": (_core.LIGHT_ELLIPSE, (0.6, 0.0, 0.0), (0.0, -0.4, 0.0)),
    "sheared": (_core.LIGHT_RECT, (0.4, 0.0, 0.0), (0.3, -0.25, 0.0)),
}


def spread_irradiance(kind, u, v, half, L, x, n=1500):
    """E at floor point x (normal +z) by the midpoint rule over (a, b), the
    light p + a u + b v facing down."""
    t = (np.arange(n) + 0.5) / n * 2 - 1
    a, b = np.meshgrid(t, t, indexing="ij")
    inside = np.ones_like(a, bool) if kind == _core.LIGHT_RECT else a * a + b * b <= 1
    u, v = np.array(u), np.array(v)
    p = np.array([0, 0, H]) + a[..., None] * u + b[..., None] * v
    d = p - np.asarray(x, float)
    d2 = (d * d).sum(-1)
    cos_x = d[..., 2] / np.sqrt(d2)  # at the floor
    cos_l = cos_x                    # the light faces straight down
    tan_l = np.sqrt(np.maximum(0, 1 - cos_l ** 2)) / cos_l
    tan_a = math.tan(half)
    att = np.maximum((tan_a - tan_l) / (tan_a - half), 0)
    da = np.linalg.norm(np.cross(u, v)) * (2 / n) ** 2
    return float((L * att * cos_x * cos_l / d2 * inside).sum() * da)


@pytest.mark.parametrize("shape", sorted(SHAPES))
@pytest.mark.parametrize("degrees,x", [(30, (0.0, 0.05)), (30, (0.5, 0.1)), (90, (0.3, -0.2)), (90, (0.9, 0.3))])
@pytest.mark.parametrize("technique", ["shadow", "bsdf", "mis"])
def test_spread_area_light_against_quadrature(shape, degrees, x, technique):
    kind, u, v = SHAPES[shape]
    half = math.radians(degrees) / 2
    L = 1.0
    light = light_row(kind, (L,) * 3, p=(0, 0, H), u=u, v=v)
    light[14], light[15] = half, 1.0
    kw = {"shadow": dict(use_mis=False), "bsdf": dict(shadow_rays=0), "mis": dict()}[technique]
    spp = {"shadow": 64, "bsdf": 1024, "mis": 64}[technique]
    scene = build([floor(1.0) + (0,)], [diffuse(1.0)], lights=[light],
                  camera=camera_looking_down(0.5, 1e-6, x=x[0], y=x[1]), max_bounces=0, size=(16, 16), **kw)
    img = render(scene, 16, 16, spp)[..., 0].ravel().astype(np.float64)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    expected = spread_irradiance(kind, u, v, half, L, (*x, 0.0)) / math.pi
    assert expected > 0.01
    assert abs(mean - expected) <= Z * se + 2e-3 * expected, (mean, expected, se)
