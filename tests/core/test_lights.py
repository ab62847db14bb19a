"""Lights against closed forms: small suns, small sphere lights, sheared
area lights and the selection among many lights (issue 22)."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, light_row, render

# Šidák over this file's z-tests.
Z = sidak_z(0.01, 24)


def iid_estimate(scene, samples, size=8):
    """Pixels of a camera with a tiny footprint are i.i.d. estimates of one
    radiance: their mean and its standard error."""
    img = render(scene, size, size, samples)[..., 0].ravel().astype(np.float64)
    return img.mean(), img.std(ddof=1) / math.sqrt(img.size)


def sun_row(irradiance, angle, direction=(0, 0, 1)):
    """A sun as export/lights.py writes it: radiance E / (pi sin^2(a/2)) and
    the half angle a/2 (0: a delta of irradiance E)."""
    half = 0.5 * angle
    color = irradiance / (math.pi * math.sin(half) ** 2) if half > 0 else irradiance
    row = light_row(_core.LIGHT_SUN, (color,) * 3, u=direction)
    row[14] = half
    return row


# ---- (1) suns of small angular size -----------------------------------------

@pytest.mark.parametrize("degrees", [0.0, 1e-6, 0.02, 0.03, 0.05, 0.1, 0.2, 1.0, 30.0])
def test_small_sun_lights_a_floor_with_its_irradiance(degrees):
    """A sun overhead of irradiance E on a white floor: E / pi whatever its
    angle, as long as the cone stays above the horizon (the cone's
    cos-weighted solid angle is pi sin^2(a/2) exactly). Before the angle was
    exported, float32 cos(a/2) made a 0.02 degree sun a delta of its radiance
    (3.3e6 instead of 0.318) and quantised 1 - cos above that (1.74 at 0.03
    degrees, 0.94 at 0.1)."""
    E = 1.0
    scene = build([floor() + (0,)], [diffuse(1.0)], lights=[sun_row(E, math.radians(degrees))],
                  camera=camera_looking_down(1.0, 1e-4), max_bounces=0)
    mean, se = iid_estimate(scene, 16)
    expected = E / math.pi
    # The estimate varies only with cos over the cone: 1 - cos(a/2) relative.
    assert abs(mean - expected) <= Z * se + 2e-5 * expected, (mean, expected, se)


def test_small_sun_seen_by_bsdf_rays_only():
    """BSDF rays alone (no shadow rays) find a 5-degree sun with its radiance:
    the hit test agrees with the cone the shadow rays sample."""
    E, angle = 1.0, math.radians(5.0)
    scene = build([floor() + (0,)], [diffuse(1.0)], lights=[sun_row(E, angle)],
                  camera=camera_looking_down(1.0, 1e-4), max_bounces=0, shadow_rays=0)
    mean, se = iid_estimate(scene, 4096)
    expected = E / math.pi
    assert abs(mean - expected) <= Z * se, (mean, expected, se)
