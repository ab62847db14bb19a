"""A world given as a shader program (environment.c's ENV_PROGRAM): its
importance map, built by running the program, and a sky sun's cone beside
it light a floor as the closed form says; a malformed program is refused."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, render
from test_svm import program

INPUT, MATH, VECTOR_MATH, COMBINE, OP_SKY = 1, 2, 3, 14, 33
SKY_MULTIPLE, SKY_GUIDED = 1, 2
IN_POSITION = 1
M_MULTIPLY_ADD, M_GREATER_THAN = 4, 14
V_DOT = 10
ENV_PROGRAM = 3
SPOT, SKY, RHO = 5.0, 0.1, 0.5
DISC, SUN = 10.0, 50.0  # the sky sun's diameter (degrees) and radiance at its centre
CASES = ["spot by the map", "sun in the map", "sun by its cone", "sun by a cone half off it"]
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


def sun_world(guided):
    """A Sky Texture (SVM_SKY) of a constant 0.1 table and a limb-darkened
    sun disc at the zenith; guided, the importance map leaves the disc out."""
    params = [SUN] * 6 + [math.pi / 2, 0.0, math.radians(DISC), 1.0, -2.0,
                          SKY_MULTIPLE | (SKY_GUIDED if guided else 0)]
    code = [INPUT, IN_POSITION, 0, OP_SKY, 0, 3, 0] + list(np.asarray(params, np.float32).view(np.int32))
    return program([], code, [(3, -1)], nregs=6)


def sun_irradiance():
    """The disc's irradiance at the zenith: 2 pi int L(t) cos t sin t dt,
    L = SUN (1 - 0.6 (1 - sqrt(1 - (t / h)^2))) (Cycles' limb darkening)."""
    h = math.radians(DISC) / 2
    t = (np.arange(200000) + 0.5) / 200000 * h
    L = SUN * (1.0 - 0.6 * (1.0 - np.sqrt(1.0 - (t / h) ** 2)))
    return float(2.0 * math.pi * np.sum(L * np.cos(t) * np.sin(t)) * h / len(t))


@pytest.mark.parametrize("case", CASES)
def test_world_program_lights_a_floor_as_the_closed_form(case):
    """A floor of albedo 0.5, direct light only, radiance rho E / pi: a 5
    degree spot sampled by the map; a 10 degree sky sun in the map, or left
    out of it and sampled by its cone (0.8 of the samples), or by a cone
    half off it (the one pdf of both techniques must hold)."""
    half = math.radians(DISC) / 2
    sky = [(0.1, 0.1, 0.1)] * 4
    env = {"spot by the map": (spot_world(), [], None),
           "sun in the map": (sun_world(False), sky, None),
           "sun by its cone": (sun_world(True), sky, (0.0, 0.0, 1.0, half)),
           "sun by a cone half off it": (sun_world(True), sky,
                                         (math.sin(half), 0.0, math.cos(half), half))}[case]
    textures = [(2, 2, np.asarray(env[1], np.float32).ravel(), 1)] if env[1] else []
    v, t = floor(rho=RHO)
    scene = build([(v, t, 0)], [_diffuse()], camera=camera_looking_down(1.0, 0.5), size=(16, 16), max_bounces=0,
                  environment=(ENV_PROGRAM, 256, env[0], textures, env[2]))
    img = render(scene, 16, 16, 16)[..., :3].astype(np.float64)
    assert np.all(np.isfinite(img))
    if case == "spot by the map":
        expected = RHO * (SKY + (100.0 - SKY) * math.sin(math.radians(SPOT)) ** 2)
    else:
        expected = RHO / math.pi * (0.1 * math.pi + sun_irradiance())
    px = img.mean(-1).ravel()
    mean, se = px.mean(), px.std(ddof=1) / math.sqrt(px.size)
    assert abs(mean - expected) < Z * se + 1e-5 * expected, (mean, expected, se)
    # Importance-sampled where the techniques fit the light: a pixel's noise
    # below 10% (the cone half off the disc wastes samples).
    if case != "sun by a cone half off it":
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
