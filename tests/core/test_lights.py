"""Lights against closed forms: small suns, small sphere lights, sheared
area lights and the selection among many lights (issue 22)."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, light_row, render

# Šidák over this file's z-tests.
Z = sidak_z(0.01, 32)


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


# ---- (2) small sphere lights and caustic cones ------------------------------

@pytest.mark.parametrize("ratio", [1e-3, 5e-4, 4e-4, 1e-4])
def test_small_sphere_light_irradiance(ratio):
    """A sphere light of radius r at height h over a white floor: on the
    axis E = pi L (r/h)^2. With cos_max in float and 1 - cos_max taken in
    float the estimate was 1.073 of it at r/h = 1e-3, 0.954 at 5e-4, 1.49 at
    4e-4."""
    h, L = 1.0, 1.0 / ratio ** 2
    light = light_row(_core.LIGHT_SPHERE, (L,) * 3, p=(0, 0, h), radius=ratio * h)
    scene = build([floor() + (0,)], [diffuse(1.0)], lights=[light],
                  camera=camera_looking_down(0.5, 1e-6), max_bounces=0)
    mean, se = iid_estimate(scene, 16)
    expected = L * ratio ** 2  # rho / pi * pi L (r/h)^2
    assert abs(mean - expected) <= Z * se + 1e-4 * expected, (mean, expected, se)


def test_sphere_light_mis_halves_sum_to_the_closed_form():
    """Shadow rays and BSDF rays each alone, and MIS of the two, agree with
    the closed form for a sphere light the BSDF rays find often enough."""
    h, r, L = 1.0, 0.05, 1.0
    light = light_row(_core.LIGHT_SPHERE, (L,) * 3, p=(0, 0, h), radius=r)
    expected = L * (r / h) ** 2
    for kw, spp in [(dict(), 64), (dict(use_mis=False), 64), (dict(shadow_rays=0), 8192)]:
        scene = build([floor() + (0,)], [diffuse(1.0)], lights=[light],
                      camera=camera_looking_down(0.5, 1e-6), max_bounces=0, **kw)
        mean, se = iid_estimate(scene, spp)
        assert abs(mean - expected) <= Z * se + 2e-6 * expected, (kw, mean, expected, se)


@pytest.mark.parametrize("ratio", [1e-3, 4e-4])
def test_small_caustic_cone_is_sampled_with_its_pdf(ratio):
    """Caustic cones aimed at a small target: an emissive square inside the
    target's bounding sphere, found by BSDF and cone rays alone (no shadow
    rays), lights the floor with L times its cos-weighted solid angle. The
    cone drawn from float cos_max and weighed by the stable pdf was biased
    by the ratio of the two (up to 1.5 at r/d = 4e-4)."""
    from scenes import emitter, quad, polygon_irradiance
    h = 1.0
    half = ratio * h * 0.7
    L = 1.0 / (4 * half * half)
    v, t = quad(-half, half, -half, half, h, flip=True)
    scene = build([floor() + (0,), (v, t, 1)], [diffuse(1.0), emitter(L)],
                  camera=camera_looking_down(0.5, 1e-6), max_bounces=0, shadow_rays=0,
                  caustic_targets=np.array([[0, 0, h, ratio * h]], np.float32), caustic_fraction=0.5)
    mean, se = iid_estimate(scene, 256)
    corners = [(-half, -half, h), (half, -half, h), (half, half, h), (-half, half, h)]
    expected = polygon_irradiance(L, corners, np.zeros(3), np.array([0, 0, 1.0])) / math.pi
    assert abs(mean - expected) <= Z * se + 1e-4 * expected, (mean, expected, se)


# ---- (3) sheared rectangles and ellipses ------------------------------------

# A sheared light (a rotated, non-uniformly scaled parent): u . v != 0, and
# u x v points down at the floor.
SHEAR_U, SHEAR_V, SHEAR_H = (0.4, 0.0, 0.0), (0.3, -0.25, 0.0), 1.0


def sheared_irradiance(kind, L, x):
    """E at floor point x: Lambert's polygon formula over the parallelogram,
    or over a 512-gon inscribed in the sheared ellipse (scaled out to the
    ellipse's area: 1 - 2.5e-5 of it)."""
    from scenes import polygon_irradiance
    c, u, v = np.array([0, 0, SHEAR_H]), np.array(SHEAR_U), np.array(SHEAR_V)
    if kind == _core.LIGHT_RECT:
        corners = [c - u - v, c + u - v, c + u + v, c - u + v]
        scale = 1.0
    else:
        n = 512
        a = 2 * math.pi * np.arange(n) / n
        corners = [c + math.cos(t) * u + math.sin(t) * v for t in a]
        scale = 1.0 / (n / (2 * math.pi) * math.sin(2 * math.pi / n))
    return scale * polygon_irradiance(L, corners, np.asarray(x, float), np.array([0, 0, 1.0]))


@pytest.mark.parametrize("kind", [_core.LIGHT_RECT, _core.LIGHT_ELLIPSE])
@pytest.mark.parametrize("technique", ["shadow", "bsdf", "mis"])
def test_sheared_area_light_against_lamberts_formula(kind, technique):
    """Shadow rays alone, BSDF rays alone and MIS agree with the closed form
    for a sheared rectangle and ellipse. The hit test took the edges as
    orthogonal while sampling and area did not: shadow rays alone 0.0093,
    BSDF rays alone 0.0158 on one floor."""
    L, x = 1.0, (0.15, -0.1, 0.0)
    light = light_row(kind, (L,) * 3, p=(0, 0, SHEAR_H), u=SHEAR_U, v=SHEAR_V)
    kw = {"shadow": dict(use_mis=False), "bsdf": dict(shadow_rays=0), "mis": dict()}[technique]
    spp = {"shadow": 64, "bsdf": 1024, "mis": 64}[technique]
    scene = build([floor() + (0,)], [diffuse(1.0)], lights=[light],
                  camera=camera_looking_down(0.5, 1e-6, x=x[0], y=x[1]), max_bounces=0, size=(16, 16), **kw)
    mean, se = iid_estimate(scene, spp, size=16)
    expected = sheared_irradiance(kind, L, x) / math.pi
    assert abs(mean - expected) <= Z * se + 1e-4 * expected, (mean, expected, se)


# ---- (4) many lights: the light tree ----------------------------------------

def many_lights(n, kind, seed=1, radius=0.05):
    """n point or sphere lights scattered above a floor, and the floor's
    radiance at x under them (rho = 1): a sphere fully above the horizon
    lights it as a point of intensity L pi r^2."""
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(0.5, 2.0, n)])
    I = rng.uniform(0.1, 1.0, n)
    if kind == _core.LIGHT_POINT:
        rows = [light_row(kind, (I[i],) * 3, p=P[i]) for i in range(n)]
    else:
        rows = [light_row(kind, (I[i] / (math.pi * radius ** 2),) * 3, p=P[i], radius=radius) for i in range(n)]
    x = np.array([0.3, -0.2, 0.0])
    d = P - x
    expected = np.sum(I * d[:, 2] / np.linalg.norm(d, axis=1) ** 3) / math.pi
    return rows, x, expected


def many_lights_scene(rows, x, **kw):
    return build([floor() + (0,)], [diffuse(1.0)], lights=rows, max_bounces=0, size=(16, 16),
                 camera=camera_looking_down(0.5, 1e-6, x=x[0], y=x[1]), **kw)


@pytest.mark.parametrize("n,kind", [(65, _core.LIGHT_POINT), (200, _core.LIGHT_POINT), (10000, _core.LIGHT_POINT),
                                    (200, _core.LIGHT_SPHERE)])
def test_many_lights_against_the_closed_form(n, kind):
    """The tree's choice divided by its pdf is unbiased: point lights (delta:
    shadow rays alone) and sphere lights (MIS with BSDF rays, whose weight
    asks light_select_prob for the tree's probability)."""
    rows, x, expected = many_lights(n, kind)
    mean, se = iid_estimate(many_lights_scene(rows, x), 64, size=16)
    assert abs(mean - expected) <= Z * se, (mean, expected, se)


def test_many_lights_noise():
    """200 point lights: relative variance x spp of one pixel's estimate.
    By power alone (the choice before the tree) it was 3.2; the tree's is
    0.032, the few-lights importance path's at 64 lights 0.032."""
    rows, x, expected = many_lights(200, _core.LIGHT_POINT)
    img = render(many_lights_scene(rows, x), 16, 16, 64)[..., 0].ravel().astype(np.float64)
    rel_var_spp = img.var(ddof=1) / expected ** 2 * 64
    assert rel_var_spp < 0.3, rel_var_spp


def test_many_lights_with_suns_and_mis_off():
    """Suns keep their share by power beside the tree; without MIS the
    sphere lights are shadow rays' alone."""
    rows, x, expected = many_lights(150, _core.LIGHT_SPHERE, seed=4)
    E_sun = 0.5
    rows.append(sun_row(E_sun, math.radians(2.0)))
    mean, se = iid_estimate(many_lights_scene(rows, x, use_mis=False), 64, size=16)
    expected += E_sun / math.pi
    assert abs(mean - expected) <= Z * se, (mean, expected, se)


def test_many_emissive_triangles_with_mis():
    """100 small emissive squares (200 triangle lights, two-sided) in one
    plane above a floor, on a jittered grid (so none hides another): MIS of
    shadow rays through the tree and BSDF rays that hit them adds up to
    Lambert's formula summed over the squares."""
    from scenes import emitter, polygon_irradiance, quad
    rng = np.random.default_rng(7)
    parts, mats, expected = [floor() + (0,)], [diffuse(1.0)], 0.0
    x = np.array([0.3, -0.2, 0.0])
    for i in range(100):
        s, h = rng.uniform(0.05, 0.2), 1.2
        cx, cy = -3 + 0.6 * (i % 10) + rng.uniform(-0.05, 0.05), -3 + 0.6 * (i // 10) + rng.uniform(-0.05, 0.05)
        L = rng.uniform(0.5, 2.0)
        v, t = quad(cx - s, cx + s, cy - s, cy + s, h)
        parts.append((v, t, len(mats)))
        mats.append(emitter(L))
        corners = [(cx - s, cy - s, h), (cx + s, cy - s, h), (cx + s, cy + s, h), (cx - s, cy + s, h)]
        expected += polygon_irradiance(L, corners, x, np.array([0, 0, 1.0])) / math.pi
    scene = build(parts, mats, max_bounces=0, size=(16, 16), camera=camera_looking_down(0.4, 1e-6, x=x[0], y=x[1]))
    assert scene.stats()["lights"] == 0  # all 200 are triangles
    mean, se = iid_estimate(scene, 64, size=16)
    assert abs(mean - expected) <= Z * se, (mean, expected, se)
