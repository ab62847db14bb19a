"""A world given as a shader program (environment.c's ENV_PROGRAM): its
importance map, built by running the program, and a sun cone beside it
light a floor as the closed form says; a malformed program is refused."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, render
from test_svm import program

INPUT, MATH, VECTOR_MATH, COMBINE = 1, 2, 3, 14
IN_POSITION = 1
M_MULTIPLY_ADD, M_GREATER_THAN = 4, 14
V_DOT = 10
ENV_PROGRAM = 3
SPOT, SKY, RHO = 5.0, 0.1, 0.5
CASES = ["map", "sun cone over the spot", "sun cone off the spot"]
Z = sidak_z(0.01, len(CASES))


def spot_world():
    """Radiance 100 within 5 degrees of the zenith, 0.1 elsewhere: the
    direction (P, as Cycles' background) dotted with +Z against cos 5 degrees."""
    consts = [0.0, 0.0, 1.0, math.cos(math.radians(SPOT)), 100.0 - SKY, SKY, 0.0]
    code = [INPUT, IN_POSITION, 7,
            VECTOR_MATH, V_DOT, 10, 13, 7, 0, 0, 6,
            MATH, M_GREATER_THAN, 14, 13, 3, 6,
            MATH, M_MULTIPLY_ADD, 15, 14, 4, 5,
            COMBINE, 16, 15, 15, 15]
    return program(consts, code, [(16, -1)], nregs=19)


@pytest.mark.parametrize("case", CASES)
def test_spot_world_lights_a_floor_as_the_closed_form(case):
    """A floor of albedo 0.5, direct light only: radiance rho (0.1 + 99.9
    sin^2 5 deg), the cone's cosine-weighted solid angle being pi sin^2.
    Shadow rays by the map alone, and with a sun cone taking 0.8 of them,
    exactly over the spot or half off it (the one pdf of both must hold)."""
    sun = {"map": None, "sun cone over the spot": (0.0, 0.0, 1.0, math.radians(SPOT)),
           "sun cone off the spot": (math.sin(math.radians(4)), 0.0, math.cos(math.radians(4)), math.radians(3))}[case]
    v, t = floor(rho=RHO)
    scene = build([(v, t, 0)], [_diffuse()], camera=camera_looking_down(1.0, 0.5), size=(16, 16), max_bounces=0,
                  environment=(ENV_PROGRAM, 256, spot_world(), [], sun))
    img = render(scene, 16, 16, 16)[..., :3].astype(np.float64)
    assert np.all(np.isfinite(img))
    expected = RHO * (SKY + (100.0 - SKY) * math.sin(math.radians(SPOT)) ** 2)
    px = img.mean(-1).ravel()
    mean, se = px.mean(), px.std(ddof=1) / math.sqrt(px.size)
    assert abs(mean - expected) < Z * se + 1e-6 * expected, (mean, expected, se)
    # Importance-sampled where the techniques fit the spot: a pixel's noise
    # below 10% (the cone half off the spot wastes samples: about 40%).
    if case != "sun cone off the spot":
        assert px.std(ddof=1) < 0.1 * expected, px.std(ddof=1)


def _diffuse():
    return diffuse(RHO)


def test_malformed_world_program_is_refused():
    words = spot_world()[:-1]  # no END
    v, t = floor()
    with pytest.raises(ValueError, match="environment program"):
        build([(v, t, 0)], [_diffuse()], camera=camera_looking_down(1.0, 0.5),
              environment=(ENV_PROGRAM, 64, words, [], None))
    with pytest.raises(ValueError, match="map resolution"):
        build([(v, t, 0)], [_diffuse()], camera=camera_looking_down(1.0, 0.5),
              environment=(ENV_PROGRAM, 2, spot_world(), [], None))
