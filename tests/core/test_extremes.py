"""Numerical stability at the extremes: scene scale from 1e-4 to 1e5 and far
from the origin, spawned rays on triangles of any size, grazing light and
view, extreme exponents, IORs and emission, junk input, huge images, leaks."""

import math
import os

import numpy as np
import pytest

import _core
from kajiya_test_util import block_z, sidak_z
from scenes import (build, camera_looking_down, diffuse, emitter, floor, frame, hemisphere_direction, icosphere,
                    light_row, look_at, material, polygon_irradiance, quad, render)

# Statistical assertions in this module, for the Sidak-corrected threshold:
# the scale sweep's 6 cases x 8 x 8 blocks x 3 channels, the grazing light's
# 6 cases, the grazing view, the 4 exponents' energy bounds and IOR 100's.
SCALE_TESTS = 6 * 8 * 8 * 3
Z = sidak_z(0.01, SCALE_TESTS + 6 + 1 + 4 + 1)


# ---- helpers ---------------------------------------------------------------

def rect(p0, e1, e2):
    """The parallelogram p0, p0 + e1, p0 + e1 + e2, p0 + e2 (float64)."""
    p0, e1, e2 = (np.asarray(a, np.float64) for a in (p0, e1, e2))
    return np.array([p0, p0 + e1, p0 + e1 + e2, p0 + e2]), np.array([(0, 1, 2), (0, 2, 3)], np.int32)


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[(hi if (i >> k) & 1 else lo)[k] for k in range(3)] for i in range(8)])
    f = [(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4),
         (2, 6, 3), (3, 6, 7), (0, 4, 2), (2, 4, 6), (1, 3, 5), (3, 7, 5)]
    return v, np.array(f, np.int32)


def f32(parts):
    return [(v.astype(np.float32), t, m) for v, t, m in parts]


def rect_light_irradiance(radiance, p0, u, v, x, n, order=48):
    """E = L int cos_x cos_l / d^2 dA over the light p0 + a u + b v, a, b in
    [-1, 1], by Gauss-Legendre quadrature in float64. Lambert's formula
    loses its digits when the light is seen edge-on (its two long edges'
    terms cancel to 1e-14: 1.5% off at elevation 1e-7); the integrand stays
    smooth."""
    t, w = np.polynomial.legendre.leggauss(order)
    a, b = np.meshgrid(t, t)
    P = p0 + a[..., None] * u + b[..., None] * v - x
    d2 = np.einsum("...i,...i", P, P)
    nl = np.cross(u, v)
    area = 4.0 * np.linalg.norm(nl)
    nl /= np.linalg.norm(nl)
    f = np.clip(P @ n, 0, None) * np.clip(-(P @ nl), 0, None) / d2 ** 2
    return radiance * area / 4.0 * float(w @ f @ w)


def mean_se(img):
    x = img.ravel().astype(np.float64)
    return x.mean(), x.std(ddof=1) / math.sqrt(x.size)


# ---- 1. scene scale ------------------------------------------------------------

def unit_room():
    """A floor, a wall meeting it, a box standing on it and a ball resting on
    it, under an emissive quad and a rectangle light: shadows, contact edges
    and a corner where acne or leaks would show. Features are >= 0.4 units,
    far above float32's ulp (0.0078) at 1e5 from the origin."""
    sv, sf = icosphere(2)
    return [rect((-2, -2, 0), (4, 0, 0), (0, 4, 0)) + (0,),
            rect((-2, -2, 0), (0, 4, 0), (0, 0, 2)) + (0,),
            box((-0.2, -0.3, 0), (0.8, 0.7, 1)) + (1,),
            (sv * 0.4 + np.array([-1.0, 1.0, 0.4]), sf, 1),
            rect((0.5, -1.5, 2.5), (1, 0, 0), (0, 1, 0)) + (2,)]


ROOM_MATERIALS = [diffuse(0.6), diffuse((0.7, 0.4, 0.3)), emitter(8.0)]
ROOM_SIZE, ROOM_SPP = 32, 256


def room(s=1.0, offset=(0, 0, 0), seed=0):
    """The unit room scaled by s and moved by offset, camera and lights with
    it; radiance is scale-invariant, so the image must not change."""
    off = np.asarray(offset, np.float64)
    parts = [(v * s + off, t, m) for v, t, m in unit_room()]
    light = light_row(_core.LIGHT_RECT, (10,) * 3, p=tuple(np.array([-1, -1, 2.2]) * s + off),
                      u=(0.3 * s, 0, 0), v=(0, -0.3 * s, 0))
    cam = look_at(np.array([3.5, -3.0, 3.0]) * s + off, np.array([-0.3, 0.2, 0.4]) * s + off, half=0.6,
                  clip_start=1e-3 * s, clip_end=1e6 * s)
    return build(f32(parts), ROOM_MATERIALS, lights=[light], camera=cam, size=(ROOM_SIZE, ROOM_SIZE),
                 seed=seed, max_bounces=3)


def room_render(s=1.0, offset=(0, 0, 0), seed=0):
    img = render(room(s, offset, seed), ROOM_SIZE, ROOM_SIZE, ROOM_SPP)
    assert np.all(np.isfinite(img)), (s, offset)
    return img


def test_scene_scale_and_offset_do_not_change_the_image():
    ref = [room_render(seed=k) for k in (1, 2)]
    assert ref[0][..., :3].mean() > 0.05
    cases = [(s, (0, 0, 0)) for s in (1e-4, 1e-2, 1e2, 1e4, 1e5)] + [(1.0, (1e5, 1e5, 0))]
    assert len(cases) * 8 * 8 * 3 == SCALE_TESTS
    worst = []
    for i, (s, off) in enumerate(cases):
        a = [room_render(s, off, seed=10 * (i + 1) + k) for k in (1, 2)]
        z, ma, mb = block_z(a[0], a[1], ref[0], ref[1], 4)
        worst.append((float(np.abs(z).max()), s, off))
    assert max(worst)[0] < Z, worst


@pytest.mark.parametrize("k", [-14, -7, 7, 17])
def test_power_of_two_scale_renders_bit_identically(k):
    """Scaling by 2^k is exact in float, and every bound, offset and pdf of
    the core scales with the scene, so the same seed gives the same bits."""
    scaled = render(room(2.0 ** k, seed=5), ROOM_SIZE, ROOM_SIZE, 16)
    unit = render(room(1.0, seed=5), ROOM_SIZE, ROOM_SIZE, 16)
    differ = np.any(scaled != unit, axis=2)
    assert not differ.any(), f"{differ.sum()} pixels differ, by up to {np.abs(scaled - unit).max()}"
    assert unit[..., :3].max() > 0


# ---- 2. spawned rays never re-hit their own triangle ----------------------------

def test_no_self_intersection_on_triangles_from_1e_minus_8_to_1e8():
    """pbrt's Triangle.Reintersect through the renderer: a random triangle of
    size 10^U(-8, 8) (sometimes a sliver, sometimes 10-1000 sizes from the
    origin) seen by a pinhole of tiny footprint at a random point on it, under
    a point light and a constant world, max_bounces 0. Each sample's shadow
    ray and cosine-sampled world ray leave the triangle: any re-hit would
    darken the pixel, so it must equal rho/pi I cos/d^2 + rho W exactly but
    for the footprint and rounding."""
    rng = np.random.default_rng(2024)
    rho, W = 0.5, 0.25
    failures, checked = [], 0
    for k in range(-8, 9):
        for j in range(8):
            r = 10.0 ** (k + rng.uniform(-0.5, 0.5))
            far = 10.0 ** rng.uniform(1, 2) if j % 2 else 1.0
            centre = rng.uniform(-1, 1, 3) * r * far
            squash = [1, 1, 1] if j % 3 else [1, 1e-3, 1]
            V = (centre + rng.uniform(-r, r, (3, 3)) * squash).astype(np.float32)
            P = V.astype(np.float64)
            ng = np.cross(P[1] - P[0], P[2] - P[0])
            ng /= np.linalg.norm(ng)
            side = ng if j % 4 < 2 else -ng
            p = rng.dirichlet([2, 2, 2]) @ P
            wc = hemisphere_direction(rng, side, 0.1)
            wl = hemisphere_direction(rng, side, 0.02)
            dc, dl = r * rng.uniform(0.5, 3), r * rng.uniform(0.5, 3)
            light = light_row(_core.LIGHT_POINT, (3.0 * dl * dl,) * 3, p=tuple(p + dl * wl))
            cam = look_at(p + dc * wc, p, up=frame(wc)[0], half=1e-6, clip_start=1e-3 * dc, clip_end=1e3 * dc)
            scene = build([(V, np.array([[0, 1, 2]], np.int32), 0)], [diffuse(rho)], lights=[light], camera=cam,
                          world=(W,) * 3, size=(2, 2), max_bounces=0, seed=j)
            assert scene.stats()["triangles"] == 1
            img = render(scene, 2, 2, 64)[..., 0]
            d = light[4:7].astype(np.float64) - p
            expected = rho / math.pi * float(light[1]) * abs(ng @ d) / math.sqrt(d @ d) / (d @ d) + rho * W
            rel = float(np.abs(img - expected).max() / expected)
            checked += 1
            if not rel < 1e-3:
                failures.append((k, j, rel))
    assert checked == 17 * 8
    assert not failures, failures


# ---- 3. grazing incidence -------------------------------------------------------

@pytest.mark.parametrize("elevation", [1e-7, 1e-5, 1e-3])
@pytest.mark.parametrize("tilt", [0.0, 1e-3])
def test_grazing_light_matches_lamberts_formula(elevation, tilt):
    """A strip light at distance 1, nearly perpendicular to the floor, seen
    from the floor at elevation ~1e-7: cos at the receiver ~1e-7, E ~ 1e-14.
    Finite, non-negative, and equal to the closed form."""
    rho, radiance = 0.5, 5.0
    n = np.array([-math.cos(tilt), 0, -math.sin(tilt)])           # faces the origin, tilted down
    v = np.array([-math.sin(tilt), 0, math.cos(tilt)]) * elevation / 2
    u = np.cross(v, n)
    u *= 0.5 / np.linalg.norm(u)
    if np.cross(u, v) @ n < 0:
        u = -u
    c = np.array([1.0, 0, elevation])
    light = light_row(_core.LIGHT_RECT, (radiance,) * 3, p=tuple(c), u=tuple(u), v=tuple(v))
    floor = rect((-1000, -1000, 0), (2000, 0, 0), (0, 2000, 0)) + (0,)
    scene = build(f32([floor]), [diffuse(rho)], lights=[light], camera=camera_looking_down(0.5, 1e-5),
                  max_bounces=0, size=(8, 8))
    assert scene.stats()["lights"] == 1
    img = render(scene, 8, 8, 64)
    assert np.all(np.isfinite(img)) and img[..., :3].min() >= 0.0
    L32 = light[4:13].astype(np.float64)
    expected = rho / math.pi * rect_light_irradiance(radiance, L32[0:3], L32[3:6], L32[6:9], np.zeros(3),
                                                     np.array([0, 0, 1.0]))
    mean, se = mean_se(img[..., 0])
    assert expected > 0 and abs(mean - expected) < Z * se + 1e-4 * expected, (mean, expected, se)


def test_grazing_view_of_a_lambertian_floor():
    """A camera 1e-3 above the floor looking along it (cos ~1e-3 at the
    floor) under a large light: finite, non-negative, and the Lambertian
    floor's radiance is rho / pi E whatever the view angle."""
    rho, radiance, h = 0.5, 2.0, 1e-3
    light = light_row(_core.LIGHT_RECT, (radiance,) * 3, p=(0, 0, 1), u=(100, 0, 0), v=(0, -100, 0))
    floor = rect((-50, -50, 0), (100, 0, 0), (0, 100, 0)) + (0,)
    scene = build(f32([floor]), [diffuse(rho)], lights=[light], camera=look_at((0, 0, h), (1, 0, 0), half=h / 2),
                  max_bounces=0, size=(16, 16))
    img = render(scene, 16, 16, 64)
    assert np.all(np.isfinite(img)) and img[..., :3].min() >= 0.0
    corners = [(-100, -100, 1), (100, -100, 1), (100, 100, 1), (-100, 100, 1)]
    # The floor points seen are 0.7 to 2 from the origin; E varies by < 1e-4 there.
    expected = rho / math.pi * polygon_irradiance(radiance, corners, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]))
    mean, se = mean_se(img[..., 0])
    assert abs(mean - expected) < Z * se + 2e-4 * expected, (mean, expected, se)


def grazing_rays(half_size, height, n=64):
    """Rays from height above a square floor of half_size, to floor points 0.5
    to 2 away: (scene, origins, directions, exact distances)."""
    floor = rect((-half_size, -half_size, 0), (2 * half_size, 0, 0), (0, 2 * half_size, 0)) + (0,)
    scene = build(f32([floor]), [diffuse(0.5)])
    rng = np.random.default_rng(11)
    target = np.column_stack([rng.uniform(0.5, 2, n), rng.uniform(-1, 1, n), np.zeros(n)])
    o = np.tile([0, 0, height], (n, 1)).astype(np.float32).astype(np.float64)
    d = (target - o).astype(np.float32).astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = d.astype(np.float32).astype(np.float64)
    return scene, o, d, -o[:, 2] / d[:, 2]


def trace(scene, o, d):
    t = np.empty(len(o), np.float32)
    prim = np.empty(len(o), np.int32)
    _core.testing.trace_rays(scene, o.astype(np.float32).ravel(), d.astype(np.float32).ravel(), t, prim)
    return t, prim


@pytest.mark.parametrize("half_size,height", [(50, 1e-1), (50, 1e-4), (1000, 1e-2)])
def test_grazing_rays_hit_a_large_floor(half_size, height):
    scene, o, d, t_exact = grazing_rays(half_size, height)
    t, prim = trace(scene, o, d)
    assert np.all(prim >= 0), f"{np.sum(prim < 0)} of {len(prim)} rays missed"
    np.testing.assert_allclose(t, t_exact, rtol=1e-3)


@pytest.mark.parametrize("half_size,height", [(50, 1e-5), (1000, 1e-3), (1000, 1e-5)])
def test_grazing_rays_hit_a_floor_a_million_times_their_height(half_size, height):
    """The true rounding error of t is ~1e-4 here (t ~ 1). pbrt-v4's bound in
    intersect_triangle grew like 2e-6 * half_size / angle and exceeded t once
    half_size / height > ~5e5: a camera or a contact point 1 mm above a 1 km
    ground plane saw through it, until the shear term was bounded by |s| max|z|."""
    scene, o, d, t_exact = grazing_rays(half_size, height)
    t, prim = trace(scene, o, d)
    assert np.all(prim >= 0), f"{np.sum(prim < 0)} of {len(prim)} rays missed"
    np.testing.assert_allclose(t, t_exact, rtol=1e-3)


# ---- 4. extreme glossy exponents --------------------------------------------------

KS = 0.8


def glossy_floor(lobe, cam, size, seed=1):
    """A floor of one lobe under a large rectangle light of radiance 1 that
    fills almost all of its hemisphere."""
    light = light_row(_core.LIGHT_RECT, (1,) * 3, p=(0, 0, 1), u=(10, 0, 0), v=(0, -10, 0))
    floor = rect((-50, -50, 0), (100, 0, 0), (0, 100, 0)) + (0,)
    return build(f32([floor]), [material([lobe])], lights=[light], camera=cam, max_bounces=1,
                 size=(size, size), seed=seed)


def pixel_centre_directions(cam, size):
    m = cam[:12].reshape(3, 4).astype(np.float64)
    left, right = float(cam[12]), float(cam[13])
    c = left + (right - left) * (np.arange(size) + 0.5) / size
    x, y = np.meshgrid(c, c)
    d = x[..., None] * m[:, 0] + y[..., None] * m[:, 1] - m[:, 2]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


@pytest.mark.parametrize("kind,exponent", [(_core.LOBE_PHONG, 0.0), (_core.LOBE_BLINN, 0.0),
                                           (_core.LOBE_PHONG, 1e6), (_core.LOBE_BLINN, 1e6)])
def test_extreme_exponents_are_finite_and_conserve_energy(kind, exponent):
    cam = look_at((0, -0.3, 0.5), (0, 0.1, 0), half=0.3)
    img = render(glossy_floor((kind, (KS,) * 3, exponent, 1), cam, 16), 16, 16, 64)
    assert np.all(np.isfinite(img)) and img[..., :3].min() >= 0.0
    mean, se = mean_se(img[..., 0])
    assert 0.0 < mean < KS + Z * se, (mean, se)


def test_exponent_1e6_approaches_the_mirror():
    """At normal incidence Phong and Blinn-Phong of n = 1e6 reflect k_s L,
    as the mirror does. Off normal, the models' own albedos take over: the
    modified Phong lobe's is k_s cos(theta) (n+2)/(n+1) and the normalised
    Blinn-Phong's tends to k_s cos^2(theta) (bsdf.c), so the images are the
    mirror's times those factors, pixel by pixel."""
    mirror = (_core.LOBE_MIRROR, (KS,) * 3, 0, 1)
    phong = (_core.LOBE_PHONG, (KS,) * 3, 1e6, 1)
    blinn = (_core.LOBE_BLINN, (KS,) * 3, 1e6, 1)
    down = camera_looking_down(0.5, 1e-4)
    ref = render(glossy_floor(mirror, down, 8), 8, 8, 16)[..., 0]
    np.testing.assert_allclose(ref, KS, rtol=1e-5)
    for lobe in (phong, blinn):
        mean, se = mean_se(render(glossy_floor(lobe, down, 8), 8, 8, 64)[..., 0])
        assert abs(mean / KS - 1) < 0.01, (lobe, mean)
    cam = look_at((0, -0.3, 0.5), (0, 0.1, 0), half=0.3)
    cos = np.abs(pixel_centre_directions(cam, 16)[..., 2])
    ref = render(glossy_floor(mirror, cam, 16), 16, 16, 16)[..., 0]
    np.testing.assert_allclose(ref, KS, rtol=1e-5)
    for lobe, factor in ((phong, cos), (blinn, cos ** 2)):
        img = render(glossy_floor(lobe, cam, 16), 16, 16, 256)[..., 0]
        ratio = img.mean() / (ref * factor).mean()
        assert abs(ratio - 1) < 0.02, (lobe, ratio)


# ---- 5. index of refraction ---------------------------------------------------------

def glass_over_background(ior=None, seed=1):
    """A glass ball in front of two emissive quads, red and green, meeting
    behind its centre, in a blue world: every path's value is exactly one of
    three colours, so the image does not depend on the random numbers."""
    parts = [rect((-3, -3, -2), (3, 0, 0), (0, 6, 0)) + (0,), rect((0, -3, -2), (3, 0, 0), (0, 6, 0)) + (1,)]
    if ior is not None:
        sv, sf = icosphere(3)
        parts.append((sv * 0.8, sf, 2))
    mats = [emitter((1, 0.2, 0.1)), emitter((0.1, 0.9, 0.2)),
            material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, ior if ior is not None else 1.5)])]
    return build(f32(parts), mats, camera=camera_looking_down(3.0, 0.5), world=(0.1, 0.2, 0.4), size=(32, 32),
                 seed=seed, max_bounces=16)


def test_ior_1_glass_is_invisible():
    with_ball = render(glass_over_background(1.0), 32, 32, 16)
    without = render(glass_over_background(None), 32, 32, 16)
    # Fresnel is exactly 0 and the refracted direction is -wo: the ball only
    # moves ray origins by its spawn offsets, ~1e-7, never across an edge here.
    assert np.array_equal(with_ball, without)
    # ... and the background seen through the ball has both colours.
    centre = with_ball[12:20, 12:20, :3].reshape(-1, 3)
    assert (centre[:, 0] == 1.0).any() and (centre[:, 1] == np.float32(0.9)).any()


@pytest.mark.parametrize("ior", [1e-3, 100.0])
def test_extreme_ior_renders_finite(ior):
    img = render(glass_over_background(ior), 32, 32, 16)
    assert np.all(np.isfinite(img)) and img[..., :3].min() >= 0.0 and img[..., :3].max() > 0.0
    # In a white furnace the ball never adds energy: every path's weight is
    # 1 (the 1/eta^2 of entering undone on leaving). IOR 1e-3 reflects all
    # but a 0.08-degree cone totally, so it is exact; IOR 100 loses the
    # paths still trapped (exit cone 0.57 degrees) when roulette ends them.
    sv, sf = icosphere(3)
    furnace = build([(sv * 0.8, sf, 0)], [material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, ior)])],
                    camera=camera_looking_down(3.0, 0.3), world=(0.5,) * 3, size=(16, 16), max_bounces=64)
    mean, se = mean_se(render(furnace, 16, 16, 64)[..., 0])
    if ior < 1:
        assert abs(mean - 0.5) < 1e-5, mean
    else:
        assert 0.45 < mean < 0.5 + Z * se + 1e-6, (mean, se)


# ---- 6. emission ----------------------------------------------------------------------

def lit_floor(e, seed=3):
    """An emissive quad, a rectangle, a sphere and a point light, all scaled by e."""
    parts = [rect((-3, -3, 0), (6, 0, 0), (0, 6, 0)) + (0,), rect((-0.5, -0.5, 1), (1, 0, 0), (0, 1, 0)) + (1,)]
    lights = [light_row(_core.LIGHT_RECT, (2 * e,) * 3, p=(1.5, 0, 0.8), u=(0.2, 0, 0), v=(0, -0.2, 0)),
              light_row(_core.LIGHT_SPHERE, (0.5 * e,) * 3, p=(-1.5, 0, 0.8), radius=0.1),
              light_row(_core.LIGHT_POINT, (0.3 * e,) * 3, p=(0, 1.5, 0.8))]
    return build(f32(parts), [diffuse(0.5), emitter(e)], lights=lights, camera=look_at((0, -3, 2.5), (0, 0, 0.3), half=0.7),
                 size=(24, 24), seed=seed, max_bounces=4)


def test_emission_from_1e_minus_6_to_1e6_scales_the_image_linearly():
    lo = render(lit_floor(1e-6), 24, 24, 16)[..., :3].astype(np.float64)
    hi = render(lit_floor(1e6), 24, 24, 16)[..., :3].astype(np.float64)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    lit = hi > 0
    assert lit.mean() > 0.5 and np.array_equal(lit, lo > 0)
    # Light selection, MIS and roulette see only ratios of emission: the same
    # seed draws the same paths, so the images differ by the factor alone.
    np.testing.assert_allclose(hi[lit] / lo[lit], 1e12, rtol=1e-3)


# ---- 7. junk input ----------------------------------------------------------------------

def test_junk_lights_are_dropped_and_counted_and_change_nothing():
    floor = rect((-5, -5, 0), (10, 0, 0), (0, 10, 0)) + (0,)
    good = [light_row(_core.LIGHT_RECT, (4,) * 3, p=(0, 0, 1), u=(0.5, 0, 0), v=(0, -0.5, 0)),
            light_row(_core.LIGHT_POINT, (2,) * 3, p=(1, 0, 1))]
    R, E, S = _core.LIGHT_RECT, _core.LIGHT_ELLIPSE, _core.LIGHT_SPHERE
    junk = [light_row(R, (4,) * 3, p=(0, 0, 1), u=(0, 0, 0), v=(0, 0.5, 0)),          # zero area
            light_row(R, (4,) * 3, p=(0, 0, 1), u=(0.5, 0, 0), v=(-1, 0, 0)),          # parallel axes
            light_row(E, (4,) * 3, p=(0, 0, 1), u=(0.5, 0, 0), v=(0, 0, 0)),           # zero-area ellipse
            light_row(R, (4,) * 3, p=(np.nan, 0, 1), u=(0.5, 0, 0), v=(0, -0.5, 0)),   # NaN position
            light_row(R, (4,) * 3, p=(0, 0, 1), u=(np.inf, 0, 0), v=(0, -0.5, 0)),     # Inf size
            light_row(S, (4,) * 3, p=(0, 0, 1), radius=np.nan),                         # NaN radius
            light_row(_core.LIGHT_POINT, (np.inf, 1, 1), p=(0, 0, 1)),                 # Inf colour
            light_row(_core.LIGHT_POINT, (-1, -2, -3), p=(0, 0, 1)),                   # negative: no power
            light_row(R, (1e30,) * 3, p=(0, 0, 1), u=(1e20, 0, 0), v=(0, -1e20, 0)),   # power overflows
            light_row(99, (1,) * 3, p=(0, 0, 1))]                                       # unknown type
    kw = dict(camera=look_at((0, -2, 2), (0, 0, 0), half=0.8), size=(16, 16), max_bounces=2, seed=4)
    clean = build(f32([floor]), [diffuse(0.5)], lights=good, **kw)
    dirty = build(f32([floor]), [diffuse(0.5)], lights=junk[:5] + good[:1] + junk[5:] + good[1:], **kw)
    assert clean.stats()["lights"] == 2 and clean.stats()["dropped_lights"] == 0
    assert dirty.stats()["lights"] == 2 and dirty.stats()["dropped_lights"] == len(junk)
    a, b = render(clean, 16, 16, 8), render(dirty, 16, 16, 8)
    assert np.all(np.isfinite(b)) and b[..., :3].max() > 0
    assert np.array_equal(a, b)
    # A sphere light of negative radius is a point light, as radius 0 is
    # (light_from_row): kept, and rendering the same bits.
    point = build(f32([floor]), [diffuse(0.5)], lights=[light_row(_core.LIGHT_POINT, (2,) * 3, p=(1, 0, 1))], **kw)
    negative = build(f32([floor]), [diffuse(0.5)], lights=[light_row(S, (2,) * 3, p=(1, 0, 1), radius=-0.3)], **kw)
    assert negative.stats()["lights"] == 1 and negative.stats()["dropped_lights"] == 0
    assert np.array_equal(render(point, 16, 16, 4), render(negative, 16, 16, 4))


def room_geometry():
    """Axis-aligned faces only, so every geometric normal is exact."""
    return [rect((-2, -2, 0), (4, 0, 0), (0, 4, 0)) + (0,), box((-0.5, -0.5, 0), (0.5, 0.5, 1)) + (1,),
            rect((-0.5, -0.5, 2), (1, 0, 0), (0, 1, 0)) + (2,)]


def test_junk_triangles_are_dropped_and_counted_and_change_nothing():
    parts = room_geometry()
    junk_v = np.array([[np.nan, 0, 0], [1, 0, 0], [0, 1, 0],        # NaN
                       [0, 0, np.inf], [1, 0, 0], [0, 1, 0],        # Inf
                       [-np.inf, 0, 0], [1, 0, 0], [0, 1, 0],       # -Inf
                       [0.3, 0.3, 0.5], [0.3, 0.3, 0.5], [1, 1, 1],  # repeated vertex
                       [0, 0, 0.5], [1, 1, 1.5], [2, 2, 2.5],       # collinear
                       [0, 0, 0], [1e-30, 0, 0], [0, 1e-30, 0],     # area^2 underflows
                       [1e20, 0, 0], [0, 1e20, 0], [0, 0, 1e20]])   # area^2 overflows
    junk_t = np.arange(len(junk_v), dtype=np.int32).reshape(-1, 3)
    mats = [diffuse(0.5), diffuse((0.2, 0.6, 0.3)), emitter(5.0)]
    kw = dict(camera=look_at((2, -3, 2.5), (0, 0, 0.5), half=0.7), size=(16, 16), max_bounces=3, seed=8)
    clean = build(f32(parts), mats, **kw)
    # Junk, emissive junk included, interleaved with the good triangles.
    dirty_parts = parts[:1] + [(junk_v, junk_t, 0)] + parts[1:] + [(junk_v, junk_t, 2)]
    dirty = build(f32(dirty_parts), mats, **kw)
    st = dirty.stats()
    assert st["triangles"] == clean.stats()["triangles"] == 16
    assert st["dropped_nonfinite"] == 2 * 3 and st["dropped_degenerate"] == 2 * 4
    assert st["emissive_triangles"] == clean.stats()["emissive_triangles"] == 2
    a, b = render(clean, 16, 16, 8), render(dirty, 16, 16, 8)
    assert np.all(np.isfinite(b)) and b[..., :3].max() > 0
    assert np.array_equal(a, b)


def test_unusable_corner_normals_fall_back_to_the_geometric_normal():
    parts = room_geometry()
    mats = [diffuse(0.5), diffuse((0.2, 0.6, 0.3)), emitter(5.0)]
    kw = dict(camera=look_at((2, -3, 2.5), (0, 0, 0.5), half=0.7), size=(16, 16), max_bounces=3, seed=8)
    flat = build(f32(parts), mats, **kw)
    V = np.concatenate([p[0][p[1]] for p in parts])                  # (t, 3, 3) corners
    ng = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    n = np.repeat(ng[:, None, :], 3, axis=1)                          # exact: same as flat
    n[0::4] = 0.0                                                     # zero length
    n[1::4] = np.nan                                                  # NaN
    n[2::4, 1] = np.inf                                               # Inf corner
    n[3::8] *= -1.0                                                   # flipped: faces the ray anyway
    smooth = build(f32(parts), mats, normals=n.astype(np.float32).ravel(), **kw)
    assert smooth.stats()["smooth_normals"]
    a, b = render(flat, 16, 16, 8), render(smooth, 16, 16, 8)
    assert np.all(np.isfinite(b)) and b[..., :3].max() > 0
    assert np.array_equal(a, b)


def test_normal_rows_shared_by_corners_render_as_the_corner_normals():
    """normal_index: each corner names a row of normals (a vertex's normal,
    as the export passes a smooth mesh's), the same image as the corners'
    own (T, 9) normals; a row out of range or a short index is refused."""
    v, t = icosphere(2)
    v = v.astype(np.float32) * 0.4 + np.float32([0, 0, 0.5])
    rows = (v - np.float32([0, 0, 0.5])) / np.linalg.norm(v - np.float32([0, 0, 0.5]), axis=1, keepdims=True)
    rows = rows.astype(np.float32)
    fl, ft = floor()
    parts = [(v, t, 0), (fl, ft, 0)]
    # The floor's corners name rows of their own after the sphere's: its face normal, straight up.
    up = np.tile(np.float32([0, 0, 1]), (len(ft), 1))
    all_rows = np.concatenate([rows, up]).astype(np.float32)
    index = np.concatenate([t, np.repeat(len(rows) + np.arange(len(ft), dtype=np.int32)[:, None], 3, axis=1)])
    corners = all_rows[index].reshape(-1, 9)
    kw = dict(camera=look_at((1.5, -2, 1.5), (0, 0, 0.4), half=0.6), size=(16, 16), max_bounces=3, seed=3,
              lights=[light_row(_core.LIGHT_POINT, (20, 20, 20), p=(1, -1, 3))])
    a = render(build(parts, [diffuse(0.6)], normals=np.ascontiguousarray(corners).ravel(), **kw), 16, 16, 4)
    shared = build(parts, [diffuse(0.6)], normals=all_rows.ravel(), normal_index=index.astype(np.int32).ravel(), **kw)
    assert shared.stats()["smooth_normals"]
    assert np.array_equal(a, render(shared, 16, 16, 4))
    for bad in (index.ravel()[:-1], np.where(index == 0, len(all_rows), index).ravel(),
                np.where(index == 0, -1, index).ravel()):
        with pytest.raises(ValueError):
            build(parts, [diffuse(0.6)], normals=all_rows.ravel(), normal_index=bad.astype(np.int32), **kw)
    with pytest.raises(ValueError):  # an index needs rows
        build(parts, [diffuse(0.6)], normal_index=index.astype(np.int32).ravel(), **kw)


# ---- 8. image size ----------------------------------------------------------------------

QUADRANTS = [((1, 0, 0), -1, 0, -1, 0), ((0, 1, 0), 0, 1, -1, 0), ((0, 0, 1), -1, 0, 0, 1), ((1, 1, 0), 0, 1, 0, 1)]


def quadrant_scene(w, h):
    parts = [quad(x0, x1, y0, y1, 0.0) + (i,) for i, (_, x0, x1, y0, y1) in enumerate(QUADRANTS)]
    return build(parts, [emitter(c) for c, *_ in QUADRANTS], camera=camera_looking_down(1.0, 0.9),
                 world=(0.5, 0.5, 0.5), size=(w, h))


def test_a_1x1_image():
    scene = quadrant_scene(1, 1)
    out = np.full((1, 1, 4), np.nan, np.float32)
    st = scene.render_tile(0, 0, 1, 1, 0, 16, out)
    assert st["completed"] and st["nonfinite"] == 0 and st["rays"] >= 16
    # Every sample lands on one of the four emitters meeting at the centre.
    assert np.all(np.isfinite(out)) and out[0, 0, 3] == 1.0
    assert 0 < out[0, 0, :3].sum() and out[0, 0, :3].max() <= 1.0
    world = build([], [], world=(0.25, 0.5, 1.0), size=(1, 1))
    np.testing.assert_array_equal(render(world, 1, 1, 3)[0, 0], [0.25, 0.5, 1.0, 1.0])


def test_an_8192x8192_scene_renders_corner_tiles_without_per_pixel_memory():
    big, small = quadrant_scene(8192, 8192), quadrant_scene(8, 8)
    assert big.stats()["bytes"] == small.stats()["bytes"]
    for (x, y), quadrant in (((0, 0), 0), ((8192 - 16, 0), 1), ((0, 8192 - 16), 2), ((8192 - 16, 8192 - 16), 3)):
        out = np.empty((16, 16, 4), np.float32)
        assert big.render_tile(x, y, 16, 16, 0, 2, out)["completed"]
        # y is up from the bottom row: tile (0, 0) sees the (-x, -y) quadrant.
        np.testing.assert_array_equal(out[..., :3], np.broadcast_to(QUADRANTS[quadrant][0], (16, 16, 3)))
        np.testing.assert_array_equal(out[..., 3], 1.0)
    with pytest.raises(ValueError, match="outside"):
        big.render_tile(8192 - 15, 0, 16, 16, 0, 1, np.empty((16, 16, 4), np.float32))


# ---- 9. leaks ------------------------------------------------------------------------------

PAGE = os.sysconf("SC_PAGE_SIZE")


def resident_bytes():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


def assert_no_growth(step, warmup=10, iterations=100):
    rng = np.random.default_rng(0)
    for _ in range(warmup):
        step(rng)
    before = resident_bytes()
    for _ in range(iterations):
        step(rng)
    after = resident_bytes()
    assert after - before < 0.01 * before, (before, after)


SPHERE = icosphere(3)


def full_scene(rng):
    """Every optional input, each large enough (>= 30 KB, fresh arrays each
    time) that leaking it, or a buffer view keeping it alive, would grow the
    process by more than 1% over 100 builds."""
    sv, sf = SPHERE
    V = (sv * 0.5 + np.array([0, 0, 0.5])).astype(np.float32)
    floor = quad(-2, 2, -2, 2, 0.0)
    nt = len(floor[1]) + len(sf)
    normals = np.zeros((nt, 3, 3), np.float32)
    normals[:, :, 2] = 1.0
    normals[2:] = V[sf]
    mats = [material([(_core.LOBE_LAMBERT, (0.8,) * 3, 0, 1, 0)]),
            material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)]), emitter(3.0)]
    e = quad(-0.3, 0.3, -0.3, 0.3, 2.0)
    lights = [light_row(_core.LIGHT_SPHERE, (5,) * 3, p=(1, 1, 2), radius=0.2)]
    scene = build([floor + (0,), (V, sf, 1), e + (2,)], mats, lights=lights, camera=camera_looking_down(3, 0.5),
                  size=(4, 4), max_bounces=3, normals=np.concatenate([normals.ravel(), np.zeros(18, np.float32)]),
                  uvs=rng.uniform(0, 1, (nt + 2) * 6).astype(np.float32),
                  textures=[(128, 128, rng.uniform(0, 1, 128 * 128 * 3).astype(np.float32)),
                            (64, 64, rng.uniform(0, 1, 64 * 64 * 3).astype(np.float32), 1)],
                  environment=(1, 128, 64, rng.uniform(0, 1, 128 * 64 * 3).astype(np.float32)),
                  caustic_targets=np.tile(np.array([0, 0, 0.5, 0.51], np.float32), 2048), caustic_fraction=0.2)
    return scene


def test_building_and_rendering_does_not_leak():
    def step(rng):
        scene = full_scene(rng)
        img = render(scene, 4, 4, 2)
        assert np.all(np.isfinite(img))
        t = np.empty(64, np.float32)
        prim = np.empty(64, np.int32)
        _core.testing.trace_rays(scene, rng.uniform(-1, 1, 192).astype(np.float32), rng.normal(size=192).astype(np.float32), t, prim)
        assert scene.stats()["triangles"] > 1000
    assert_no_growth(step)


def test_errors_do_not_leak():
    """Each failure path, from argument parsing to the last optional input,
    with fresh large buffers that a missed release would keep alive."""
    def step(rng):
        # 360 KB of vertices, 100 small triangles using a few of them (a fast build).
        n = 100
        V = rng.uniform(-1, 1, (30000, 3)).astype(np.float32)
        V[:3 * n] = (rng.uniform(-1, 1, (n, 1, 3)) + rng.uniform(-0.01, 0.01, (n, 3, 3))).reshape(-1, 3)
        T = np.arange(3 * n, dtype=np.int32).reshape(n, 3)
        TM = np.zeros(n, np.int32)
        M = diffuse(0.5)
        L = np.zeros(0, np.float32)
        cam = camera_looking_down(1.0, 0.5)
        W = np.zeros(3, np.float32)
        big = rng.uniform(0, 1, 128 * 128 * 3).astype(np.float32)
        ok = dict(textures=[(128, 128, big)], environment=(1, 64, 32, big[:64 * 32 * 3].copy()))

        def scene(*args, **kw):
            a = [V, T, TM, M, L, cam, W, 8, 8]
            for i, x in args:
                a[i] = x
            return _core.Scene(*a, **kw)

        cases = [
            (TypeError, dict(args=[(0, V.astype(np.float64))])),
            (TypeError, dict(args=[(2, TM.astype(np.int64))])),
            (ValueError, dict(args=[(1, T + len(V) - 3 * n + 1)])),                 # vertex index
            (ValueError, dict(args=[(2, TM + 1)])),                                  # material index
            (ValueError, dict(args=[(3, np.full_like(M, np.nan))])),                 # material
            (ValueError, dict(args=[(5, np.full(18, np.nan, np.float32))])),         # camera
            (ValueError, dict(args=[(6, np.array([-1, 0, 0], np.float32))])),        # world
            (ValueError, dict(kw=dict(normals=np.zeros(9 * n - 1, np.float32)))),
            (ValueError, dict(kw=dict(uvs=np.zeros(5, np.float32)))),
            (ValueError, dict(kw=dict(shadow_rays=-1))),
            (ValueError, dict(kw=dict(ok, textures=[(128, 128, big), (0, 1, big)]))),
            (TypeError, dict(kw=dict(ok, textures=[(128, 128, big.astype(np.float64))]))),
            # UDIM: a tile number out of 1001-2000, more tiles than follow, a set without a tile number.
            (ValueError, dict(kw=dict(ok, textures=[(128, 128, big, 0, 0, 0, 999, 1)]))),
            (ValueError, dict(kw=dict(ok, textures=[(128, 128, big, 0, 0, 0, 1001, 3),
                                                     (128, 128, big, 0, 0, 0, 1002)]))),
            (ValueError, dict(kw=dict(ok, textures=[(128, 128, big, 0, 0, 0, 0, 1)]))),
            (ValueError, dict(kw=dict(ok, environment=(3, 128, 128, big)))),            # kind
            (ValueError, dict(kw=dict(ok, environment=(1, 64, 64, big)))),             # wrong size
            (ValueError, dict(kw=dict(ok, caustic_targets=np.zeros(4 * 1000 + 1, np.float32)))),
            (TypeError, dict(kw=dict(ok, caustic_targets=np.zeros(4000, np.float64)))),
        ]
        for exc, case in cases:
            with pytest.raises(exc):
                scene(*case.get("args", []), **case.get("kw", {}))
        good = scene(**ok)
        scene(textures=[(128, 128, big, 0, 0, 0, 1001, 2), (128, 128, big, 1, 2, 1, 1012)])
        with pytest.raises(RuntimeError):
            good.__init__(V, T, TM, M, L, cam, W, 8, 8)
        with pytest.raises(ValueError):
            good.render_tile(0, 0, 8, 8, 0, 1, np.empty(8 * 8 * 4 - 1, np.float32))
        with pytest.raises(TypeError):
            good.render_tile(0, 0, 8, 8, 0, 1, np.empty(8 * 8 * 4, np.float64))
        with pytest.raises(ValueError):
            _core.testing.trace_rays(good, V[:100].ravel(), V[:100].ravel(), np.empty(99, np.float32), np.empty(100, np.int32))
        with pytest.raises(TypeError):
            _core.testing.trace_rays(good, V[:100].ravel(), V[:100].ravel(), np.empty(100, np.float32), np.empty(100, np.float32))
    assert_no_growth(step)
