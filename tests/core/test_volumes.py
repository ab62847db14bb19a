"""Participating media (addon/core/volume.c, the media in integrator.c)
against closed forms: an absorbing slab's transmittance exp(-sigma d) on a
camera ray and on a shadow ray, an infinite emitting, scattering medium
(the World's volume) whose radiance is E / sigma_t sum_j albedo^j over the
scatterings Volume Bounces allows, and a white furnace: a scattering ball
of albedo 1 in a white world is invisible, per channel (spectral MIS)."""

import math

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, emitter, icosphere, light_row, material, quad, render

Z = 4.0  # a few tests of 3 channels each: |z| < 4 has false-alarm odds below 1e-3 over them all


def box(lo, hi):
    """A closed box with outward faces (12 triangles)."""
    lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
    c = np.array([[hi[i] if (k >> i) & 1 else lo[i] for i in range(3)] for k in range(8)], np.float32)
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = []
    centre = 0.5 * (lo + hi)
    for a, b, cc, d in faces:
        for t in ((a, b, cc), (a, cc, d)):
            n = np.cross(c[t[1]] - c[t[0]], c[t[2]] - c[t[0]])
            if np.dot(n, c[list(t)].mean(0) - centre) < 0:
                t = (t[0], t[2], t[1])
            tris.append(t)
    return c, np.array(tris, np.int32)


def volume_row(sigma_a=(0, 0, 0), lobes=(), emission=(0, 0, 0)):
    """lobes: (sigma_s rgb, g) pairs."""
    row = np.zeros(_core.VOLUME_FLOATS, np.float32)
    row[0:3], row[3:6], row[6] = sigma_a, emission, len(lobes)
    for i, (s, g) in enumerate(lobes):
        row[7 + 4 * i:11 + 4 * i] = (*s, g)
    return row


def volumes_arg(material_volume, rows, world=-1):
    """Scene(volumes=...): material_volume per material (volume, boundary)."""
    mv = np.array(material_volume, np.int32).reshape(-1)
    return mv, np.array(rows, np.float32).reshape(-1), world


def mean_se(img):
    x = img.reshape(-1, img.shape[-1]).astype(np.float64)
    return x.mean(0), x.std(0, ddof=1) / math.sqrt(len(x))


SIGMA = np.array([0.5, 1.0, 2.0])


def test_camera_ray_through_an_absorbing_slab():
    """An emitter (radiance 1) seen through a box of Volume Absorption 0.4
    thick (its Surface output unlinked): exp(-sigma_a 0.4) per channel,
    deterministic (nothing scatters, no distance is sampled)."""
    ev, et = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-3, -3, 0.2), (3, 3, 0.6))
    scene = build([(ev, et, 0), (bv, bt, 1)], [emitter(1.0), material()], camera=camera_looking_down(1.0, 1e-4),
                  max_bounces=0, volumes=volumes_arg([(-1, 0), (0, 1)], [volume_row(SIGMA)]))
    img = render(scene, 8, 8, 4)[..., :3]
    np.testing.assert_allclose(img.reshape(-1, 3), np.tile(np.exp(-SIGMA * 0.4), (64, 1)), rtol=2e-5)


def test_shadow_ray_through_an_absorbing_slab():
    """A white-ish floor under a delta sun overhead (irradiance 2) seen
    through the same slab the sun shines through: rho / pi E exp(-2 sigma d)."""
    fv, ft = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-4, -4, 0.2), (4, 4, 0.6))
    sun = light_row(_core.LIGHT_SUN, (2.0,) * 3, u=(0, 0, 1))
    sun[14] = 0.0
    scene = build([(fv, ft, 0), (bv, bt, 1)], [diffuse(0.5), material()], lights=[sun],
                  camera=camera_looking_down(1.0, 1e-4), max_bounces=0,
                  volumes=volumes_arg([(-1, 0), (0, 1)], [volume_row(SIGMA)]))
    img = render(scene, 8, 8, 4)[..., :3]
    expected = 0.5 / math.pi * 2.0 * np.exp(-2 * SIGMA * 0.4)
    np.testing.assert_allclose(img.reshape(-1, 3), np.tile(expected, (64, 1)), rtol=1e-4)


@pytest.mark.parametrize("bounces", [0, 2, 1000])
def test_infinite_emitting_scattering_medium(bounces):
    """The World's volume: sigma_a 0.5, sigma_s 1.5 (g 0.3), emission 1. A
    segment gathers E / sigma_t, each scattering carries on albedo a of it,
    and Volume Bounces k allows k + 1 scatterings (Cycles' max_volume_bounce
    is k + 1): L = E / sigma_t sum_{j <= k + 1} a^j, E / sigma_a = 2 unbounded."""
    sa, ss, e = 0.5, 1.5, 1.0
    st = sa + ss
    a = ss / st
    scene = build([], [diffuse(0.5)], camera=camera_looking_down(0.0, 0.5), size=(16, 16), max_bounces=5000,
                  volume_max_bounces=bounces,
                  volumes=volumes_arg([(-1, 0)], [volume_row((sa,) * 3, [((ss,) * 3, 0.3)], (e,) * 3)], world=0))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    expected = e / st * sum(a ** j for j in range(min(bounces + 1, 400) + 1))
    assert np.all(np.abs(m - expected) < Z * se + 1e-4 * expected), (m, expected, se)


@pytest.mark.parametrize("lobes", [[((0.5, 2.0, 4.0), 0.6)], [((1.0, 0.5, 2.0), -0.4), ((0.5, 2.0, 0.3), 0.8)]])
def test_white_furnace_scattering_ball(lobes):
    """A ball of a non-absorbing medium (one or two HG lobes, sigma_s
    different per channel) in a white world: every channel sees 1."""
    v, t = icosphere(3)
    scene = build([(v, t, 0)], [material()], camera=camera_looking_down(3.0, 0.5), world=(1, 1, 1), size=(16, 16),
                  max_bounces=5000, volume_max_bounces=5000, volumes=volumes_arg([(0, 1)], [volume_row(lobes=lobes)]))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    assert np.all(se > 0)
    assert np.all(np.abs(m - 1.0) < Z * se + 1e-4), (m, se)


def test_camera_inside_an_absorbing_box():
    """The camera inside the box (its stack starts with the box's volume,
    found along the view axis): the emitter below is seen through 0.7 of
    the medium from the near clip (1e-3) on, as Cycles' camera rays start
    there, not 0.4 or none."""
    ev, et = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-3, -3, 0.3), (3, 3, 2.0))
    scene = build([(ev, et, 0), (bv, bt, 1)], [emitter(1.0), material()], camera=camera_looking_down(1.0, 1e-4),
                  max_bounces=0, volumes=volumes_arg([(-1, 0), (0, 1)], [volume_row(SIGMA)]))
    img = render(scene, 8, 8, 4)[..., :3]
    np.testing.assert_allclose(img.reshape(-1, 3), np.tile(np.exp(-SIGMA * (0.7 - 1e-3)), (64, 1)), rtol=2e-5)


def test_transparent_surface_bounding_a_volume():
    """A Transparent BSDF surface with a volume (not a bare boundary): the
    camera ray enters the volume through it, the sun's shadow ray too:
    rho / pi E exp(-2 sigma d), as through a bare boundary."""
    fv, ft = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-4, -4, 0.2), (4, 4, 0.6))
    sun = light_row(_core.LIGHT_SUN, (2.0,) * 3, u=(0, 0, 1))
    sun[14] = 0.0
    clear = material()
    clear[_core.MATERIAL_TRANSPARENT:_core.MATERIAL_TRANSPARENT + 3] = 1.0
    scene = build([(fv, ft, 0), (bv, bt, 1)], [diffuse(0.5), clear], lights=[sun],
                  camera=camera_looking_down(1.0, 1e-4), max_bounces=0,
                  volumes=volumes_arg([(-1, 0), (0, 0)], [volume_row(SIGMA)]))
    img = render(scene, 8, 8, 4)[..., :3]
    expected = 0.5 / math.pi * 2.0 * np.exp(-2 * SIGMA * 0.4)
    np.testing.assert_allclose(img.reshape(-1, 3), np.tile(expected, (64, 1)), rtol=1e-4)


def test_bad_volume_arguments_are_refused():
    v, t = quad(-1, 1, -1, 1, 0.0)
    good = volume_row(SIGMA)
    with pytest.raises(ValueError):  # one int pair a material
        build([(v, t, 0)], [diffuse(0.5)], volumes=volumes_arg([0], [good]))
    with pytest.raises(ValueError):  # a volume that is not there
        build([(v, t, 0)], [diffuse(0.5)], volumes=volumes_arg([(3, 1)], [good]))
    bad = good.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError):
        build([(v, t, 0)], [diffuse(0.5)], volumes=volumes_arg([(0, 1)], [bad]))
    with pytest.raises(ValueError):
        build([(v, t, 0)], [diffuse(0.5)], volumes=volumes_arg([(-1, 0)], [good], world=2))


@pytest.mark.parametrize("h", [0.05, 0.5])
def test_single_scattering_from_a_point_light(h):
    """A delta point light of intensity I at distance h from a camera ray in
    the World's volume (sigma_s 1 isotropic, sigma_a 0.5), single scattering
    (Volume bounces 0, Max Bounces 0): L = int_0^inf T(t) sigma_s / (4 pi)
    I T(r) / r^2 dt, r(t) = sqrt(h^2 + (t - 1)^2), by quadrature. Free
    flight and equiangular sampling combined by MIS; h = 0.05 is the peaked
    integrand that equiangular sampling is for."""
    ss, sa, intensity = 1.0, 0.5, 2.0
    st = ss + sa
    light = light_row(_core.LIGHT_POINT, (intensity,) * 3, p=(h, 0, -1))
    scene = build([], [diffuse(0.5)], lights=[light], camera=camera_looking_down(0.0, 1e-5), size=(16, 16),
                  max_bounces=0, volume_max_bounces=0,
                  volumes=volumes_arg([(-1, 0)], [volume_row((sa,) * 3, [((ss,) * 3, 0.0)])], world=0))
    img = render(scene, 16, 16, 256)[..., :3]
    m, se = mean_se(img)
    t = np.concatenate([np.linspace(0, 1, 200001)[:-1], 1 + np.geomspace(1e-7, 40, 400001)])
    t = np.concatenate([t, 2 - t[(t < 1)][::-1]])
    t = np.unique(np.clip(t, 0, 41))
    r2 = h * h + (t - 1) ** 2
    f = np.exp(-st * t) * ss / (4 * math.pi) * intensity * np.exp(-st * np.sqrt(r2)) / r2
    expected = np.trapz(f, t)
    assert np.all(np.abs(m - expected) < Z * se + 2e-4 * expected), (m, expected, se)


def test_a_scene_without_volumes_stores_none():
    """Model only what a scene requires: volumes=None and an empty volume
    list store the same bytes and render the same image; one volume costs
    its row and an int pair a material."""
    ev, et = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-3, -3, 0.2), (3, 3, 0.6))
    parts, mats = [(ev, et, 0), (bv, bt, 1)], [emitter(1.0), diffuse(0.5)]
    kw = dict(camera=camera_looking_down(1.0, 0.3), max_bounces=2)
    plain = build(parts, mats, **kw)
    empty = build(parts, mats, volumes=(np.full(4, -1, np.int32), np.zeros(0, np.float32), -1), **kw)
    assert plain.stats()["bytes"] == empty.stats()["bytes"]
    np.testing.assert_array_equal(render(plain, 8, 8, 8), render(empty, 8, 8, 8))
    fog = build(parts, mats, volumes=volumes_arg([(-1, 0), (0, 0)], [volume_row(SIGMA)]), **kw)
    assert 0 < fog.stats()["bytes"] - plain.stats()["bytes"] <= 384  # a volume_t (lobes with their phase functions) and the pairs


def test_phase_sampling_agrees_with_light_sampling():
    """Single scattering of a large emitter's light in forward-scattering
    fog (g 0.7): found by the phase function's samples alone (Shadow Rays
    0) and by light samples alone (MIS off: phase rays that hit it count
    0), the same radiance. A sampler drawing HG of g / 2 while weighing by
    HG of g measured 0.326 against 0.386 (z ~ 17)."""
    ev, et = quad(-3, 3, -3, 3, -2.0)
    rows = [volume_row((0.2,) * 3, [((0.5, 0.6, 0.7), 0.7)])]
    means = []
    for n in (0, 1):
        scene = build([(ev, et, 0)], [emitter(1.0)], camera=camera_looking_down(0.0, 0.6), size=(16, 16),
                      max_bounces=0, volume_max_bounces=0, shadow_rays=n, use_mis=False,
                      volumes=volumes_arg([(-1, 0)], rows, world=0))
        means.append(mean_se(render(scene, 16, 16, 256)[..., :3]))
    (m0, s0), (m1, s1) = means
    assert np.all(np.abs(m0 - m1) < Z * np.hypot(s0, s1)), (m0, m1, s0, s1)


# ---- heterogeneous media: a density program (svm.h words) scales a volume ----

SLOT_SIGMA_A, SLOT_EMISSION, SLOT_LOBE0 = 0, 1, 2  # volume.h's program slots (lobe colour registers)


def density_program(a, b, base, slot=SLOT_SIGMA_A):
    """A program giving slot's coefficient base x (a p.z + b): INPUT
    position -> r5..7; MATH MULTIPLY_ADD r8 = r7 r0 + r1; VECTOR_MATH SCALE
    r9..11 = base (r2..4) x r8."""
    consts = [a, b, *base]
    code = [1, 1, 5, 2, 4, 8, 7, 0, 1, 3, 13, 9, 12, 2, 2, 2, 8, 0]
    lobes = [-1] * (2 * _core.MAX_LOBES)
    lobes[2 * slot] = 9
    head = [13, len(consts), len(code)] + lobes
    head += [-1] * (_core.SVM_HEADER - len(head))
    head[_core.SVM_HEADER_FLAGS] = 0
    return np.concatenate([np.array(head, np.int32), np.asarray(consts, np.float32).view(np.int32),
                           np.array(code, np.int32)])


def hetero_arg(material_volume, rows, programs, bounds, world=-1):
    """volumes=... with density programs: programs per volume (words or None),
    bounds per volume ((lo), (hi)) the box the core bounds the density over."""
    code, offsets, extras = [], [], []
    for prog, bb in zip(programs, bounds):
        offsets.append(-1 if prog is None else sum(len(c) for c in code))
        if prog is not None:
            code.append(prog)
        e = np.zeros(_core.VOLUME_HETERO_FLOATS, np.float32)
        e[0:6] = np.ravel(bb)
        e[6:33] = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 0, 0]
        extras.append(e)
    het = (np.concatenate(code).astype(np.int32) if code else np.zeros(0, np.int32),
           np.array(offsets, np.int32), np.concatenate(extras))
    return (*volumes_arg(material_volume, rows, world), het)


SLAB = (0.2, 0.6)


def slab_optical_depth(a, b):
    """int over the slab of a z + b dz."""
    z0, z1 = SLAB
    return a / 2 * (z1 * z1 - z0 * z0) + b * (z1 - z0)


@pytest.mark.parametrize("bounds_top", [0.6, 0.25])
def test_camera_ray_through_a_slab_of_linear_density(bounds_top):
    """An emitter seen through a box of Volume Absorption whose density is
    4 z + 0.5 (ratio tracking): exp(-sigma int density dz). With the
    majorant's box cut to z < 0.25 the density exceeds the majorant over
    most of the slab: still unbiased (the weights go negative)."""
    a, b = 4.0, 0.5
    ev, et = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-3, -3, SLAB[0]), (3, 3, SLAB[1]))
    scene = build([(ev, et, 0), (bv, bt, 1)], [emitter(1.0), material()], camera=camera_looking_down(1.0, 1e-4),
                  max_bounces=0, size=(16, 16),
                  volumes=hetero_arg([(-1, 0), (0, 1)], [volume_row()], [density_program(a, b, SIGMA)],
                                     [((-3, -3, SLAB[0]), (3, 3, bounds_top))]))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    expected = np.exp(-SIGMA * slab_optical_depth(a, b))
    assert np.all(se > 0)
    assert np.all(np.abs(m - expected) < Z * se), (m, expected, se)


def _floor_under_slab(a, b):
    """The mean and standard error of a diffuse floor (rho 0.5) under a
    delta sun overhead (E 2) through a slab of density a z + b (SLAB, SIGMA),
    seen from above: its camera and shadow rays both cross the slab."""
    fv, ft = quad(-5, 5, -5, 5, 0.0)
    bv, bt = box((-4, -4, SLAB[0]), (4, 4, SLAB[1]))
    sun = light_row(_core.LIGHT_SUN, (2.0,) * 3, u=(0, 0, 1))
    sun[14] = 0.0
    scene = build([(fv, ft, 0), (bv, bt, 1)], [diffuse(0.5), material()], lights=[sun],
                  camera=camera_looking_down(1.0, 1e-4), max_bounces=0, size=(16, 16),
                  volumes=hetero_arg([(-1, 0), (0, 1)], [volume_row()], [density_program(a, b, SIGMA)],
                                     [((-4, -4, SLAB[0]), (4, 4, SLAB[1]))]))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    return m, se


def test_shadow_ray_through_a_slab_of_linear_density():
    """A floor under a delta sun overhead through the same slab: the shadow
    ray's ratio tracking and the camera ray's both: rho / pi E exp(-2 sigma tau)."""
    a, b = 4.0, 0.5
    m, se = _floor_under_slab(a, b)
    expected = 0.5 / math.pi * 2.0 * np.exp(-2 * SIGMA * slab_optical_depth(a, b))
    assert np.all(np.abs(m - expected) < Z * se), (m, expected, se)


@pytest.mark.parametrize("bounds_top", [1.0, 0.0])
def test_white_furnace_ball_of_varying_density(bounds_top):
    """A non-absorbing ball whose density is z + 1.2 (z in [-1, 1]) in a
    white world: invisible per channel, by spectral tracking; also with the
    majorant sampled over the lower half only (the density up to 1.2x
    above it). Far above it the estimate stays unbiased but its variance
    explodes (a majorant of a fifth: blue 2.5 +- 1.0)."""
    v, t = icosphere(3)
    lobes = [((1.0, 1.0, 1.0), 0.6)]  # sigma_s the program's
    scene = build([(v, t, 0)], [material()], camera=camera_looking_down(3.0, 0.5), world=(1, 1, 1), size=(16, 16),
                  max_bounces=5000, volume_max_bounces=5000,
                  volumes=hetero_arg([(0, 1)], [volume_row(lobes=lobes)], [density_program(1.0, 1.2, (0.5, 1.0, 1.5), SLOT_LOBE0)],
                                     [((-1, -1, -1), (1, 1, bounds_top))]))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    assert np.all(se > 0)
    assert np.all(np.abs(m - 1.0) < Z * se + 1e-4), (m, se)


def test_emitting_slab_of_linear_density():
    """Emission 1 in an absorbing slab of density a z + b, seen from above,
    black behind: int_0^d E exp(-sigma tau(s)) ds, tau from the top, by quadrature."""
    a, b = 4.0, 0.5
    bv, bt = box((-3, -3, SLAB[0]), (3, 3, SLAB[1]))
    scene = build([(bv, bt, 0)], [material()], camera=camera_looking_down(1.0, 1e-4), max_bounces=0, size=(16, 16),
                  volumes=hetero_arg([(0, 1)], [volume_row(emission=(1, 1, 1))], [density_program(a, b, SIGMA)],
                                     [((-3, -3, SLAB[0]), (3, 3, SLAB[1]))]))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    z = np.linspace(SLAB[1], SLAB[0], 200001)
    tau = a / 2 * (SLAB[1] ** 2 - z ** 2) + b * (SLAB[1] - z)
    expected = np.array([np.trapz(np.exp(-s * tau), -z) for s in SIGMA])
    assert np.all(np.abs(m - expected) < Z * se), (m, expected, se)


def test_shadow_ray_through_a_slab_dense_in_its_top_only():
    """The majorant grid (volume.h): density 40 (z - 0.5) above z = 0.5 and
    0 below (the program's negative values are 0), so most of the slab's
    cells are empty at the floor bound and the top ones bound the ramp at
    their corners: the floor under the sun stays at rho / pi E exp(-2 sigma tau),
    tau = 20 (0.6 - 0.5)^2."""
    a, b = 40.0, -20.0
    m, se = _floor_under_slab(a, b)
    expected = 0.5 / math.pi * 2.0 * np.exp(-2 * SIGMA * 20.0 * (SLAB[1] - 0.5) ** 2)
    assert np.all(se > 0)
    assert np.all(np.abs(m - expected) < Z * se), (m, expected, se)


def test_white_furnace_ball_dense_in_its_top_only():
    """Spectral tracking through the majorant grid's cells: a non-absorbing
    ball whose density is 3 z above z = 0 and 0 below stays invisible in a
    white world, its camera rays crossing dense cells, then empty ones."""
    v, t = icosphere(3)
    lobes = [((1.0, 1.0, 1.0), 0.6)]
    cam = camera_looking_down(3.0, 0.5)
    scene = build([(v, t, 0)], [material()], camera=cam, world=(1, 1, 1), size=(16, 16),
                  max_bounces=5000, volume_max_bounces=5000,
                  volumes=hetero_arg([(0, 1)], [volume_row(lobes=lobes)], [density_program(3.0, 0.0, (0.5, 1.0, 1.5), SLOT_LOBE0)],
                                     [((-1, -1, -1), (1, 1, 1))]))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    assert np.all(se > 0)
    assert np.all(np.abs(m - 1.0) < Z * se + 1e-4), (m, se)


@pytest.mark.parametrize("a", [0.0, -0.2])
def test_heterogeneous_world_volume_to_infinity(a):
    """The World's volume with a density program (sigma_a = SIGMA (a z + 1),
    emission 1), a camera at z = 0.5 looking down into nothing: every ray is
    tracked toward the World grid's bound (+-10000, volume.h) and gathers
    int E exp(-tau) along it: E / SIGMA for a = 0, by quadrature for the
    density growing downward. Before the World could vary it was the row's
    constant."""
    scene = build([], [diffuse(0.5)], camera=camera_looking_down(0.5, 1e-4), size=(16, 16), max_bounces=0,
                  volumes=hetero_arg([(-1, 0)], [volume_row(emission=(1, 1, 1))], [density_program(a, 1.0, SIGMA)],
                                     [((-1, -1, -1), (1, 1, 1))], world=0))
    img = render(scene, 16, 16, 64)[..., :3]
    m, se = mean_se(img)
    z = np.linspace(0.5, -60.0, 400001)  # down the ray; exp(-tau) is below 1e-12 past it
    dens = a * z + 1.0
    tau = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * -np.diff(z))])
    expected = np.array([np.trapz(np.exp(-s * tau), -z) for s in SIGMA])
    assert np.all(np.abs(m - expected) < Z * se + 1e-3 * expected), (m, expected, se)
