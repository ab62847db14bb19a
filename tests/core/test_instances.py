"""Instancing: meshes stored once in object space under a top-level BVH of
instance transforms must trace, shade and light exactly as the same
triangles flattened into world space, hold one copy of each mesh, and spawn
rays without self-intersection at any scale and under any transform."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import (build, diffuse, emitter, frame, hemisphere_direction, icosphere, light_row, look_at, material,
                    quad, render)


def rotation(rng):
    """A uniformly random rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_transform(rng, scale=1.0, spread=3.0, anisotropy=4.0):
    """3x4 object-to-world: rotation x non-uniform scale (up to anisotropy
    between axes) x scale, translated by up to spread x scale."""
    s = scale * np.exp(rng.uniform(-1, 1, 3) * math.log(anisotropy) / 2)
    m = np.zeros((3, 4))
    m[:, :3] = rotation(rng) @ rotation(rng) @ np.diag(s) @ rotation(rng).T
    m[:, 3] = rng.uniform(-spread, spread, 3) * scale
    return m.astype(np.float32)


def flatten(v, t, xfms):
    """The instances' triangles in world space, computed here in float64."""
    V, T = [], []
    for k, m in enumerate(xfms):
        m = m.astype(np.float64)
        V.append((v.astype(np.float64) @ m[:, :3].T + m[:, 3]).astype(np.float32))
        T.append(t + k * len(v))
    return np.concatenate(V), np.concatenate(T)


def flat_normals(n9, xfms):
    """Corner normals (T, 9) carried by the inverse transpose, as the exporter does."""
    out = []
    for m in xfms:
        nm = np.linalg.inv(m[:, :3].astype(np.float64)).T
        out.append((n9.reshape(-1, 3).astype(np.float64) @ nm.T).astype(np.float32).reshape(-1, 9))
    return np.concatenate(out)


def sphere_normals(v, t):
    return v[t].reshape(-1, 9).astype(np.float32)  # a unit sphere's corner normals are its vertices


def assert_same_but_rounding(x, y, floor, pixels, mean):
    """Two renders of one scene at one seed that differ by float rounding
    only (a ray's path through another transform): fewer than `pixels` of
    them differ by more than 1e-3 of max(y, floor), and the means by less
    than `mean` relative."""
    differ = np.abs(x - y).max(axis=2) > 1e-3 * np.maximum(y.max(axis=2), floor)
    assert differ.mean() < pixels, f"{differ.sum()} of {differ.size} pixels differ"
    assert abs(x[..., :3].mean() / y[..., :3].mean() - 1) < mean


def instanced(parts, mesh_parts, xfms, mesh_of, mats, **kw):
    """A scene of world parts plus meshes ((v, t, material[, normals]), placed by xfms)."""
    meshes = []
    for p in mesh_parts:
        v, t, m = p[:3]
        tm = np.full(len(t), m, np.int32)
        meshes.append((v, t, tm, p[3]) if len(p) > 3 else (v, t, tm))
    return build(parts, mats, meshes=meshes, instance_mesh=np.asarray(mesh_of, np.int32),
                 instance_transforms=np.asarray(xfms, np.float32).reshape(-1, 12), **kw)


# ---- 1. geometry: the same hits as the flattened triangles -------------------

def test_instanced_rays_hit_what_the_flattened_triangles_hit():
    """Random rays into 30 rotated, non-uniformly scaled icospheres and a
    floor: the instanced scene and the flattened one agree on every hit's t
    (to float rounding), triangle and instance."""
    rng = np.random.default_rng(7)
    v, t = icosphere(2)
    xfms = [random_transform(rng) for _ in range(30)]
    fv, ft = flatten(v, t, xfms)
    floor = quad(-20, 20, -20, 20, -6)
    mats = [diffuse(0.5)]
    inst = instanced([(*floor, 0)], [(v, t, 0)], xfms, [0] * 30, mats)
    flat = build([(*floor, 0), (fv, ft, 0)], mats)
    n = 20000
    o = rng.uniform(-12, 12, (n, 3)).astype(np.float32)
    target = rng.uniform(-4, 4, (n, 3))
    d = (target - o).astype(np.float32)
    ti, pi, ii = np.empty(n, np.float32), np.empty(n, np.int32), np.empty(n, np.int32)
    tf, pf = np.empty(n, np.float32), np.empty(n, np.int32)
    _core.testing.trace_rays(inst, o, d, ti, pi, ii)
    _core.testing.trace_rays(flat, o, d, tf, pf)
    assert np.array_equal(np.isfinite(ti), np.isfinite(tf))
    hit = np.isfinite(tf)
    assert hit.mean() > 0.5
    # Rounding of the two transforms: a few ulps of the coordinates (~10).
    np.testing.assert_allclose(ti[hit], tf[hit], rtol=1e-4)
    # The flattened scene's triangles: the floor's 2, then 320 an instance.
    on_sphere = hit & (ii >= 0)
    assert on_sphere.mean() > 0.2
    assert np.all(pi[hit & (ii < 0)] < 2) and np.all(pf[hit & (ii < 0)] < 2)
    same = pf[on_sphere] == 2 + 320 * ii[on_sphere] + pi[on_sphere]
    # Rays through an edge or vertex may pick either neighbour.
    assert same.mean() > 0.999, same.mean()


def test_stats_hold_one_copy_and_no_instancing_has_no_top_level():
    rng = np.random.default_rng(1)
    v, t = icosphere(3)
    xfms = [random_transform(rng, spread=30) for _ in range(50)]
    mats = [diffuse(0.5)]
    inst = instanced([], [(v, t, 0)], xfms, [0] * 50, mats).stats()
    flat = build([flatten(v, t, xfms) + (0,)], mats).stats()
    plain = build([(v, t, 0)], mats).stats()
    assert inst["instances"] == 50 and inst["instance_meshes"] == 1
    assert inst["triangles"] == inst["instanced_triangles"] == len(t)
    assert flat["triangles"] == 50 * len(t)
    assert inst["bytes"] < flat["bytes"] / 20
    assert inst["tlas_nodes"] > 0
    assert plain["instances"] == plain["tlas_nodes"] == plain["instance_meshes"] == 0
    assert plain["blas_nodes"] == 0


def test_bad_instance_input():
    v, t = quad(0, 1, 0, 1, 0)
    mats = [diffuse(0.5)]
    eye = np.eye(3, 4, dtype=np.float32)
    singular = np.zeros((3, 4), np.float32)
    nan = eye.copy()
    nan[0, 3] = np.nan
    s = instanced([], [(v, t, 0)], [eye, singular, nan], [0, 0, 0], mats).stats()
    assert s["instances"] == 1 and s["dropped_instances"] == 2
    huge = eye * np.float32(1e38)
    huge[:, 3] = 3e38  # its world bounds have no float
    s = instanced([], [(v, t, 0)], [eye, huge], [0, 0], mats).stats()
    assert s["instances"] == 1 and s["dropped_instances"] == 1
    s = instanced([], [(v, t, 0)], [eye, eye], [0, 5], mats).stats()  # no mesh 5
    assert s["instances"] == 1 and s["dropped_instances"] == 1
    with pytest.raises(ValueError, match="mesh 0 triangle 1: vertex index"):
        instanced([], [(v, np.array([[0, 1, 2], [0, 1, 9]], np.int32), 0)], [eye], [0], mats)
    with pytest.raises(ValueError, match="material index"):
        instanced([], [(v, t, 3)], [eye], [0], mats)
    with pytest.raises(ValueError, match="12 an instance"):
        build([], mats, meshes=[(v, t, np.zeros(2, np.int32))], instance_mesh=np.zeros(2, np.int32),
              instance_transforms=np.zeros(12, np.float32))
    with pytest.raises(TypeError, match="go together"):
        build([], mats, meshes=[(v, t, np.zeros(2, np.int32))])


# ---- 2. spawned rays never re-hit their own instanced triangle ----------------

@pytest.mark.parametrize("scale_exp", [-3, -1, 0, 2, 4])
def test_no_self_intersection_on_instanced_triangles(scale_exp):
    """test_extremes' reintersection test through an instance: a random
    object-space triangle placed by a rotation, a non-uniform scale (axes up
    to 100x or 1000x apart) and a translation of 1, 30 or 1000 sizes, the
    whole at 10^k,
    seen at a random point under a point light and a constant world,
    max_bounces 0. Any re-hit of a shadow or world ray darkens the pixel,
    which must equal rho/pi I cos/d^2 + rho W but for footprint and rounding.
    Without the inverse transform's share of the error bound (only the
    forward one) the 10^4 case fails."""
    rng = np.random.default_rng(100 + scale_exp)
    rho, W = 0.5, 0.25
    failures = []
    for j in range(48):
        scale = 10.0 ** (scale_exp + rng.uniform(-0.5, 0.5))
        m = random_transform(rng, scale=scale, spread=[1.0, 30.0, 1e3][j % 3], anisotropy=[100.0, 1e3][j % 2])
        V = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        P = V.astype(np.float64) @ m[:, :3].T.astype(np.float64) + m[:, 3]
        ng = np.cross(P[1] - P[0], P[2] - P[0])
        ng /= np.linalg.norm(ng)
        side = ng if j % 4 < 2 else -ng
        p = rng.dirichlet([2, 2, 2]) @ P
        r = np.abs(P - P.mean(0)).max()
        wc = hemisphere_direction(rng, side, 0.1)
        wl = hemisphere_direction(rng, side, 0.02)
        dc, dl = r * rng.uniform(0.5, 3), r * rng.uniform(0.5, 3)
        light = light_row(_core.LIGHT_POINT, (3.0 * dl * dl,) * 3, p=tuple(p + dl * wl))
        cam = look_at(p + dc * wc, p, up=frame(wc)[0], half=1e-6, clip_start=1e-3 * dc, clip_end=1e3 * dc)
        scene = instanced([], [(V, np.array([[0, 1, 2]], np.int32), 0)], [m], [0], [diffuse(rho)],
                          lights=[light], camera=cam, world=(W,) * 3, size=(2, 2), max_bounces=0, seed=j)
        assert scene.stats()["instances"] == 1
        img = render(scene, 2, 2, 64)[..., 0]
        d = light[4:7].astype(np.float64) - p
        expected = rho / math.pi * float(light[1]) * abs(ng @ d) / math.sqrt(d @ d) / (d @ d) + rho * W
        rel = float(np.abs(img - expected).max() / expected)
        if not rel < 1e-3:
            failures.append((j, scale, rel))
    assert not failures, failures


def test_instances_touching_each_other_do_not_leak_or_self_shadow():
    """Two instances of one unit cube, the second scaled (8, 3, 1e-2),
    rotated and resting on the first's top face at 10^3 from the origin: the
    image must match the flattened scene's but for float rounding (under 2%
    of the pixels, the mean to 0.1%)."""
    lo, hi = np.array([-0.5] * 3), np.array([0.5] * 3)
    cv = np.array([[(hi if (i >> k) & 1 else lo)[k] for k in range(3)] for i in range(8)], np.float32)
    ct = np.array([(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4),
                   (2, 6, 3), (3, 6, 7), (0, 4, 2), (2, 4, 6), (1, 3, 5), (3, 7, 5)], np.int32)
    base = np.float32(1000.0)
    a = np.hstack([np.eye(3) * 10, [[base], [base], [base]]]).astype(np.float32)
    c, s = math.cos(0.3), math.sin(0.3)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    b = np.hstack([rot @ np.diag([8, 3, 1e-2]), [[base], [base], [base + 5 + 0.5e-2]]]).astype(np.float32)
    eye = np.array([base + 2, base - 30, base + 40])
    cam = look_at(eye, (base, base, base + 5), half=0.2)
    light = light_row(_core.LIGHT_POINT, (2000.0,) * 3, p=(base + 3, base - 5, base + 30))
    kw = dict(lights=[light], camera=cam, world=(0.1,) * 3, size=(32, 32), max_bounces=2, seed=4)
    mats = [diffuse(0.7)]
    inst = instanced([], [(cv, ct, 0)], [a, b], [0, 0], mats, **kw)
    flat = build([flatten(cv, ct, [a, b]) + (0,)], mats, **kw)
    x, y = render(inst, 32, 32, 16), render(flat, 32, 32, 16)
    assert x[..., :3].mean() > 0.05
    assert_same_but_rounding(x, y, floor=1e-3, pixels=0.02, mean=1e-3)


# ---- 3. shading: normals, materials, emission ------------------------------------

def test_instanced_smooth_spheres_render_as_the_flattened_scene():
    """Smooth icospheres under non-uniform scale and rotation (their normals
    by the inverse transpose: M itself would tilt them), two materials by
    triangle, a floor, an area light and two bounces: the same seed gives the
    flattened scene's image but for float rounding."""
    rng = np.random.default_rng(5)
    v, t = icosphere(2)
    n9 = sphere_normals(v, t)
    xfms = [random_transform(rng, scale=0.8, spread=2.0, anisotropy=6.0) for _ in range(8)]
    tri_mat = (np.arange(len(t)) % 2).astype(np.int32) + 1
    floor = quad(-8, 8, -8, 8, -3)
    mats = [diffuse(0.6), diffuse((0.8, 0.3, 0.2)), material([(_core.LOBE_PHONG, (0.7, 0.7, 0.7), 50, 1)])]
    light = light_row(_core.LIGHT_RECT, (12.0,) * 3, p=(0, 0, 6), u=(1.5, 0, 0), v=(0, -1.5, 0))
    cam = look_at((0, -14, 8), (0, 0, -1), half=0.35)
    kw = dict(lights=[light], camera=cam, world=(0.05,) * 3, size=(32, 32), max_bounces=2, seed=9)
    fv, ft = flatten(v, t, xfms)
    # World parts with per-triangle materials: build() takes one material a
    # part, so the flattened spheres go in as one part per material.
    parts = [(*floor, 0)]
    for k in (1, 2):
        parts.append((fv, ft[np.tile(tri_mat, len(xfms)) == k], k))
    floor_n = np.tile(np.array([0, 0, 1], np.float32), (2, 3))
    fn = flat_normals(n9, xfms)
    flat_norm = np.concatenate([floor_n] + [fn[np.tile(tri_mat, len(xfms)) == k] for k in (1, 2)])
    flat = build(parts, mats, normals=flat_norm, **kw)
    meshes = [(v, t, tri_mat, n9)]
    inst = build([(*floor, 0)], mats, normals=floor_n, meshes=meshes,
                 instance_mesh=np.zeros(len(xfms), np.int32),
                 instance_transforms=np.asarray(xfms, np.float32).reshape(-1, 12), **kw)
    x, y = render(inst, 32, 32, 16), render(flat, 32, 32, 16)
    assert y[..., :3].mean() > 0.02
    assert_same_but_rounding(x, y, floor=1e-2, pixels=0.03, mean=2e-3)


def test_instanced_emission_is_found_by_bsdf_rays_unbiased():
    """An emissive mesh the core holds instanced is no light source (the
    exporter flattens emissive meshes, which shadow rays sample), but BSDF
    rays still find it with full weight: the floor it lights agrees in
    expectation with the flattened scene's, within the standard error."""
    v, t = quad(-0.5, 0.5, -0.5, 0.5, 0, flip=True)
    xfms = [np.hstack([np.eye(3) * 0.6, [[x], [0], [1.0]]]).astype(np.float32) for x in (-0.5, 0.5)]
    floor = quad(-3, 3, -3, 3, 0)
    mats = [diffuse(0.8), emitter(4.0)]
    cam = look_at((0, -0.01, 3.5), (0, 0, 0), half=0.3)
    size, spp = 16, 64

    def scene(instanced_, seed):
        kw = dict(camera=cam, size=(size, size), max_bounces=1, seed=seed)
        if instanced_:
            return instanced([(*floor, 0)], [(v, t, 1)], xfms, [0, 0], mats, **kw)
        return build([(*floor, 0), flatten(v, t, xfms) + (1,)], mats, **kw)
    a = [render(scene(True, s), size, size, spp)[..., :3] for s in (1, 2)]
    b = [render(scene(False, s), size, size, spp)[..., :3] for s in (3, 4)]
    assert scene(True, 1).stats()["emissive_triangles"] == 0
    assert scene(False, 1).stats()["emissive_triangles"] == 4
    a, b = [x[..., 0] for x in a], [x[..., 0] for x in b]  # grey: one channel
    ma, mb = (a[0] + a[1]) / 2, (b[0] + b[1]) / 2
    va, vb = ((a[0] - a[1]) ** 2 / 4).sum() / ma.size ** 2, ((b[0] - b[1]) ** 2 / 4).sum() / mb.size ** 2
    z = (ma.mean() - mb.mean()) / math.sqrt(va + vb)
    assert ma.mean() > 0.1
    assert abs(z) < sidak_z(0.01, 1), (ma.mean(), mb.mean(), z)


def test_a_mirrored_instance_keeps_its_outside():
    """A glass icosphere (symmetric under x -> -x) placed by diag(-1, 1, 1)
    and by the identity: the same surface, and, since the normal goes by the
    inverse transpose, not by the mirrored winding, the same front face, so
    the same refraction and the same image but for rounding."""
    v, t = icosphere(2)
    glass = material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)])
    floor = quad(-4, 4, -4, 4, -1.2)
    checker = [(*quad(x, x + 1, y, y + 1, -1.19), 1) for x in range(-3, 3) for y in range(-3, 3) if (x + y) % 2]
    light = light_row(_core.LIGHT_RECT, (10.0,) * 3, p=(0, 0, 4), u=(1, 0, 0), v=(0, -1, 0))
    cam = look_at((0.3, -4, 2.5), (0, 0, -0.5), half=0.3)
    kw = dict(lights=[light], camera=cam, world=(0.1,) * 3, size=(24, 24), max_bounces=6, seed=2)
    mats = [diffuse(0.8), diffuse(0.2), glass]
    images = []
    for sx in (1.0, -1.0):
        m = np.hstack([np.diag([sx, 1.0, 1.0]), np.zeros((3, 1))]).astype(np.float32)
        images.append(render(instanced([(*floor, 0)] + checker, [(v, t, 2)], [m], [0],
                                       mats, **kw), 24, 24, 16))
    x, y = images
    assert y[..., :3].mean() > 0.02
    assert_same_but_rounding(x, y, floor=1e-2, pixels=0.05, mean=5e-3)
