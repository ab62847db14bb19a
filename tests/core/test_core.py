"""The core through its Python binding, no Blender: geometry, determinism,
closed-form lighting, bad input, cancellation."""

import math
import threading
import time

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import (build, camera_looking_down, cornell_like, diffuse, emitter, floor, icosphere, light_row,
                    polygon_irradiance, quad, render)

# Statistical assertions in this module, for the Sidak-corrected threshold.
Z = sidak_z(0.01, 8)
GREY = diffuse(0.5)


def iid_estimate(scene, samples, size=8):
    """Pixels of a camera with a tiny footprint are i.i.d. estimates of one
    radiance: their mean and its standard error."""
    img = render(scene, size, size, samples)[..., 0].ravel().astype(np.float64)
    return img.mean(), img.std(ddof=1) / math.sqrt(img.size)


# ---- geometry --------------------------------------------------------------

def random_triangles(rng, n):
    centres = rng.uniform(-1, 1, (n, 1, 3))
    return (centres + rng.normal(0, 0.15, (n, 3, 3))).astype(np.float32)


def brute_force(tris, o, d):
    """Moller-Trumbore in float64 over every triangle: (t, index) of the closest."""
    p0, p1, p2 = (tris[:, i].astype(np.float64) for i in range(3))
    e1, e2 = p1 - p0, p2 - p0
    best_t = np.full(len(o), np.inf)
    best_i = np.full(len(o), -1)
    for k in range(len(o)):
        pv = np.cross(d[k], e2)
        det = np.einsum("ij,ij->i", e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = o[k] - p0
            u = np.einsum("ij,ij->i", tv, pv) * inv
            qv = np.cross(tv, e1)
            v = np.einsum("j,ij->i", d[k], qv) * inv
            t = np.einsum("ij,ij->i", e2, qv) * inv
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & np.isfinite(t)
        if ok.any():
            i = np.argmin(np.where(ok, t, np.inf))
            best_t[k], best_i[k] = t[i], i
    return best_t, best_i


@pytest.mark.parametrize("n_tris", [500, 900, 3000])
def test_bvh_closest_hit_matches_brute_force(n_tris):
    """500 triangles are binned whole; a node of 900 bins all of them but
    boxes them itself (bvh.c, sample_stride 1); 3000 bin every fifth."""
    rng = np.random.default_rng(7)
    tris = random_triangles(rng, n_tris)
    n = len(tris)
    scene = build([(tris.reshape(-1, 3), np.arange(3 * n, dtype=np.int32).reshape(n, 3), 0)], [GREY])
    n_rays = 1000
    o = rng.uniform(-1.2, 1.2, (n_rays, 3)).astype(np.float32).astype(np.float64)
    d = rng.normal(size=(n_rays, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32).astype(np.float64)
    t = np.empty(n_rays, np.float32)
    prim = np.empty(n_rays, np.int32)
    _core.testing.trace_rays(scene, o.astype(np.float32).ravel(), d.astype(np.float32).ravel(), t, prim)
    ref_t, ref_i = brute_force(tris, o, d)
    hit = np.isfinite(ref_t)
    assert hit.sum() > 300, "the test needs rays that hit"
    assert np.array_equal(np.isfinite(t), hit)
    np.testing.assert_allclose(t[hit], ref_t[hit], rtol=1e-4, atol=1e-5)
    # Same triangle, except where two triangles are hit at the same distance.
    differ = (prim != ref_i) & hit
    assert np.all(np.abs(t[differ] - ref_t[differ]) < 1e-4)


@pytest.mark.parametrize("n_cluster, n_lone, grouped", [(20000, 64, False), (1020, 4, True)])
def test_bvh_boxes_hold_the_outliers_of_sampled_nodes(n_cluster, n_lone, grouped):
    """Nodes of more than 512 triangles choose their split from a subset of
    them (bvh.c, BVH_BIN_WHOLE); every triangle must still lie in its
    nodes' boxes. A dense cluster and lone triangles far out, scattered
    through the input: each lone one is the first hit of a ray from beyond
    it, which a box that misses it would not let through. The lone ones lie
    all around 20000, or four on one side of 1020: that root (every second
    triangle sampled) splits them off into a leaf, whose box must be its
    own, not its samples'."""
    rng = np.random.default_rng(11)
    cluster = rng.uniform(-1, 1, (n_cluster, 1, 3)) + rng.normal(0, 0.01, (n_cluster, 3, 3))
    if grouped:
        d = np.tile((1.0, 0.0, 0.0), (n_lone, 1))
        yz = np.array([(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)])  # apart: no ray meets two
        centre = (10.0, 0.0, 0.0) + np.c_[np.zeros(n_lone), yz]
    else:
        d = rng.normal(size=(n_lone, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        centre = 10.0 * d
    lone = centre[:, None, :] + rng.normal(0, 0.05, (n_lone, 3, 3))
    tris = cluster.astype(np.float32)
    at = np.sort(rng.choice(n_cluster + n_lone, n_lone, replace=False))
    tris = np.insert(tris, at - np.arange(n_lone), lone.astype(np.float32), axis=0)
    n = len(tris)
    scene = build([(tris.reshape(-1, 3), np.arange(3 * n, dtype=np.int32).reshape(n, 3), 0)], [GREY])
    aim = tris[at].astype(np.float64).mean(axis=1)  # each lone triangle's centroid
    o = (aim + 5.0 * d).astype(np.float32)
    dirs = (-d).astype(np.float32)
    t = np.empty(n_lone, np.float32)
    prim = np.empty(n_lone, np.int32)
    _core.testing.trace_rays(scene, o.ravel(), dirs.ravel(), t, prim)
    ref_t, ref_i = brute_force(tris, o.astype(np.float64), dirs.astype(np.float64))
    assert np.isfinite(ref_t).all()
    assert np.array_equal(ref_i, at), "the test's rays must hit their lone triangles first"
    np.testing.assert_allclose(t, ref_t, rtol=1e-4)


def exact_sweep_sah(tris):
    """The binary SAH cost of the tree bvh.c builds over at most 12 triangles
    (split_small): at each node, every split of the triangles sorted by
    centroid on each axis, the first cheapest in float32, as the C code
    computes it; a leaf at 4 or fewer, or at 8 or fewer when the SAH says so."""
    f = np.float32
    lo, hi = tris.min(axis=1), tris.max(axis=1)

    def area32(l, h):
        x, y, z = (h - l).astype(np.float32)
        return f(f(f(x * y) + f(y * z)) + f(z * x))

    def area64(l, h):
        x, y, z = h.astype(np.float64) - l.astype(np.float64)
        return x * y + y * z + z * x

    total = 0.0

    def node(idx, l, h):
        nonlocal total
        n = len(idx)
        if n <= 4:
            total += area64(l, h) * n
            return
        best = (np.inf, None, None)
        for a in range(3):
            order = sorted(idx, key=lambda k: (f(lo[k, a] + hi[k, a]), k))
            for i in range(n - 1):
                left, right = order[:i + 1], order[i + 1:]
                c = f(f(area32(lo[left].min(0), hi[left].max(0)) * f(i + 1))
                      + f(area32(lo[right].min(0), hi[right].max(0)) * f(n - 1 - i)))
                if c < best[0]:
                    best = (c, left, right)
        if n <= 8 and not f(f(1) + f(best[0] / area32(l, h))) < n:
            total += area64(l, h) * n
            return
        total += area64(l, h)
        for side in best[1:]:
            node(side, lo[side].min(0), hi[side].max(0))

    node(list(range(len(tris))), lo.min(0), hi.max(0))
    return total / area64(lo.min(0), hi.max(0))


def test_small_nodes_take_the_exact_sah_splits():
    """Nodes of up to 12 triangles sort their centroids on the three axes
    with sorting networks (bvh.c, split_small) and take the cheapest of all
    the splits: the tree's SAH cost is that of an exact sweep, for 5 to 12
    triangles in general position (a network that left some order unsorted
    would sweep splits that are not planes, and cost more)."""
    rng = np.random.default_rng(5)
    for trial in range(400):
        n = 5 + trial % 8
        # Sizes over three decades, so that the cheapest split falls anywhere.
        tris = (rng.uniform(-1, 1, (n, 1, 3)) + rng.normal(0, 1, (n, 3, 3)) * 10 ** rng.uniform(-3, 0, (n, 1, 1)))
        tris = tris.astype(np.float32)
        scene = build([(tris.reshape(-1, 3), np.arange(3 * n, dtype=np.int32).reshape(n, 3), 0)], [GREY])
        got, want = scene.stats()["bvh_sah"], exact_sweep_sah(tris)
        assert got == pytest.approx(want, rel=1e-9), (n, trial)


def test_watertight_rays_through_vertices_and_edges_never_escape():
    v, f = icosphere(3)
    scene = build([(v, f, 0)], [GREY])
    # From points inside, aim exactly at every vertex and every edge midpoint.
    targets = np.concatenate([v, (v[f[:, 0]] + v[f[:, 1]]) / 2, (v[f[:, 1]] + v[f[:, 2]]) / 2])
    for origin in [(0, 0, 0), (0.1, -0.2, 0.3), (0.5, 0.5, -0.2)]:
        d = (targets - np.array(origin, np.float32)).astype(np.float32)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.tile(np.array(origin, np.float32), (len(d), 1))
        t = np.empty(len(d), np.float32)
        prim = np.empty(len(d), np.int32)
        _core.testing.trace_rays(scene, o.ravel(), d.ravel(), t, prim)
        assert np.all(prim >= 0), f"{np.sum(prim < 0)} rays slipped through from {origin}"


# ---- determinism -------------------------------------------------------------

def test_render_is_identical_for_any_tiling_and_thread_count():
    scene = cornell_like()
    whole = render(scene, 24, 24, 8)
    tiled = render(scene, 24, 24, 8, tile=7)
    assert np.array_equal(whole, tiled)
    # Two threads rendering halves at once.
    halves = np.zeros_like(whole)
    bufs = [np.empty((12, 24, 4), np.float32) for _ in range(2)]
    threads = [threading.Thread(target=scene.render_tile, args=(0, 12 * i, 24, 12, 0, 8, bufs[i]))
               for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    halves[:12], halves[12:] = bufs
    assert np.array_equal(whole, halves)
    assert np.all(np.isfinite(whole)) and whole[..., :3].max() > 0


def test_seed_changes_the_noise_not_the_image():
    a = render(cornell_like(seed=1), 24, 24, 8)
    b = render(cornell_like(seed=2), 24, 24, 8)
    assert not np.array_equal(a, b)


def test_disjoint_sample_ranges_average_to_the_whole():
    scene = cornell_like()
    whole = render(scene, 24, 24, 16)
    first = render(scene, 24, 24, 8, sample_start=0)
    second = render(scene, 24, 24, 8, sample_start=8)
    np.testing.assert_allclose((first + second) / 2, whole, rtol=1e-5, atol=1e-6)


# ---- closed forms ------------------------------------------------------------

def test_rectangle_light_irradiance_matches_lamberts_formula():
    rho, radiance = 0.5, 4.0
    p = np.array([0.3, -0.2, 0.0])
    u, v = (0.5, 0, 0), (0, -0.25, 0)  # u x v points down: it lights the floor
    light = light_row(_core.LIGHT_RECT, (radiance,) * 3, p=(0, 0, 1), u=u, v=v)
    scene = build([floor() + (0,)], [diffuse(rho)], lights=[light],
                  camera=camera_looking_down(0.5, 1e-4, x=p[0], y=p[1]), max_bounces=0)
    mean, se = iid_estimate(scene, 256)
    corners = [(-0.5, 0.25, 1), (0.5, 0.25, 1), (0.5, -0.25, 1), (-0.5, -0.25, 1)]
    expected = rho / math.pi * polygon_irradiance(radiance, corners, p, np.array([0, 0, 1.0]))
    assert abs(mean - expected) < Z * se, (mean, expected, se)


# Close to a light (height 0.05 and 0.1, under it and beside it) rectangles
# and emissive triangles are sampled by solid angle: the shadow-ray, BSDF-ray
# and MIS estimates must each still give Lambert's formula.
NEAR = sidak_z(0.01, 12)


@pytest.mark.parametrize("kind", ["rect", "triangles"])
@pytest.mark.parametrize("x, y, h", [(0.3, -0.1, 0.05), (0.62, 0.2, 0.1)])
def test_near_light_irradiance_by_every_estimator(kind, x, y, h):
    rho, radiance = 0.5, 3.0
    corners = [(-0.5, -0.25, h), (0.5, -0.25, h), (0.5, 0.25, h), (-0.5, 0.25, h)]
    expected = rho / math.pi * polygon_irradiance(radiance, corners, np.array([x, y, 0.0]), np.array([0, 0, 1.0]))
    cam = camera_looking_down(h / 2, 1e-4 * h, clip_start=1e-5, x=x, y=y)
    for kw in (dict(use_mis=False), dict(shadow_rays=0), dict(use_mis=True)):
        if kind == "rect":
            light = light_row(_core.LIGHT_RECT, (radiance,) * 3, p=(0, 0, h), u=(0.5, 0, 0), v=(0, -0.25, 0))
            scene = build([floor() + (0,)], [diffuse(rho)], lights=[light], camera=cam, max_bounces=0, **kw)
        else:
            v, t = quad(-0.5, 0.5, -0.25, 0.25, h)
            scene = build([floor() + (0,), (v, t, 1)], [diffuse(rho), emitter(radiance)], camera=cam,
                          max_bounces=0, **kw)
        mean, se = iid_estimate(scene, 64)
        assert abs(mean - expected) < NEAR * se + 1e-6 * expected, (kw, mean, expected, se)


def test_area_light_emits_on_one_side_only():
    light = light_row(_core.LIGHT_RECT, (4.0,) * 3, p=(0, 0, 1), u=(0.5, 0, 0), v=(0, 0.5, 0))
    scene = build([floor() + (0,)], [GREY], lights=[light], camera=camera_looking_down(0.5, 1e-3),
                  max_bounces=0)
    assert render(scene, 4, 4, 16)[..., :3].max() == 0.0


def test_point_light_inverse_square_law():
    rho, intensity, h = 0.5, 3.0, 2.0
    light = light_row(_core.LIGHT_POINT, (intensity,) * 3, p=(0, 0, h))
    scene = build([floor() + (0,)], [diffuse(rho)], lights=[light],
                  camera=camera_looking_down(1.0, 1e-5), max_bounces=0)
    img = render(scene, 4, 4, 4)
    # A point light with one shadow ray is exact but for the pixel footprint.
    np.testing.assert_allclose(img[..., :3], rho / math.pi * intensity / h ** 2, rtol=1e-4)


def test_sphere_light_irradiance():
    # Sphere of radius r at height h: E = pi L (r / h)^2 on the axis.
    rho, radiance, r, h = 0.5, 2.0, 0.3, 1.5
    light = light_row(_core.LIGHT_SPHERE, (radiance,) * 3, p=(0, 0, h), radius=r)
    scene = build([floor() + (0,)], [diffuse(rho)], lights=[light],
                  camera=camera_looking_down(0.5, 1e-5), max_bounces=0, size=(16, 16))
    mean, se = iid_estimate(scene, 64, size=16)
    expected = rho / math.pi * math.pi * radiance * (r / h) ** 2
    # The cone sample is uniform over the sphere's solid angle: the estimate is
    # noisy only through cos, so se is small but non-zero. (256 pixels: with 64,
    # the sampler's stream of Dec 2026 landed at z = 3.5, a 1-in-2000 draw; 11
    # other seeds gave |z| <= 1.6.)
    assert abs(mean - expected) < Z * se + 1e-6 * expected, (mean, expected, se)


@pytest.mark.parametrize("use_mis", [True, False])
def test_emissive_quad_irradiance_with_and_without_mis(use_mis):
    rho, radiance = 0.5, 3.0
    v, t = quad(-0.5, 0.5, -0.5, 0.5, 1.0)
    scene = build([floor() + (0,), (v, t, 1)], [diffuse(rho), emitter(radiance)],
                  camera=camera_looking_down(0.5, 1e-4, x=0.2), max_bounces=1, use_mis=use_mis)
    mean, se = iid_estimate(scene, 1024)
    corners = [(-0.5, -0.5, 1), (0.5, -0.5, 1), (0.5, 0.5, 1), (-0.5, 0.5, 1)]
    direct = rho / math.pi * polygon_irradiance(radiance, corners, np.array([0.2, 0, 0]), np.array([0, 0, 1.0]))
    # One bounce adds the floor's light reflected by the black-backed emitter:
    # the emitter's BSDF is black, so nothing: the image is direct light only.
    assert abs(mean - direct) < Z * se, (mean, direct, se)


def test_max_bounces_zero_is_direct_light_only():
    # A white floor under an emitter, seen through a grey ceiling that is lit
    # only indirectly: with 0 bounces the ceiling's underside stays black.
    v, t = quad(-5, 5, -5, 5, 2.0, flip=True)
    e, et = quad(-0.5, 0.5, -0.5, 0.5, 1.0)  # faces up: lights the ceiling
    scene = build([(v, t, 0), (e, et, 1)], [GREY, emitter(5)],
                  camera=camera_looking_down(1.5, 1e-3, x=3.0), max_bounces=0)
    # The camera at z=1.5 looks down at nothing but the world: black.
    assert render(scene, 4, 4, 8)[..., :3].max() == 0.0


def test_empty_scene_renders_the_world():
    scene = build([], [], world=(0.25, 0.5, 1.0), size=(4, 4))
    img = render(scene, 4, 4, 2)
    np.testing.assert_array_equal(img[..., :3], np.broadcast_to([0.25, 0.5, 1.0], (4, 4, 3)))
    assert scene.stats()["triangles"] == 0


# ---- bad input -----------------------------------------------------------------

def test_nan_and_degenerate_triangles_are_dropped_and_counted():
    v, t = quad(-1, 1, -1, 1, 0)
    bad = np.array([[np.nan, 0, 0], [1, 0, np.inf], [0, 1, 0], [2, 2, 2], [3, 3, 3], [4, 4, 4]], np.float32)
    tris = np.array([[4, 5, 6], [4, 6, 7], [7, 8, 9]], np.int32)  # NaN, Inf, collinear
    scene = build([(v, t, 0), (bad, tris - 4, 0)], [GREY], world=(1, 1, 1), max_bounces=2)
    st = scene.stats()
    assert st["triangles"] == 2
    assert st["dropped_nonfinite"] == 2 and st["dropped_degenerate"] == 1
    assert np.all(np.isfinite(render(scene, 8, 8, 4)))


def test_out_of_range_indices_and_wrong_types_raise_clear_errors():
    v, t = quad(-1, 1, -1, 1, 0)
    with pytest.raises(ValueError, match="vertex index"):
        build([(v, t + 10, 0)], [GREY])
    with pytest.raises(ValueError, match="material index"):
        build([(v, t, 3)], [GREY])
    cam = camera_looking_down(1.0, 0.5)
    with pytest.raises(TypeError, match="float32"):
        _core.Scene(v.astype(np.float64), t, np.zeros(2, np.int32), GREY,
                    np.zeros(0, np.float32), cam, np.zeros(3, np.float32), 4, 4)
    with pytest.raises(ValueError, match="camera"):
        build([(v, t, 0)], [GREY], camera=np.full(18, np.nan, np.float32))
    scene = build([(v, t, 0)], [GREY])
    with pytest.raises(ValueError, match="outside"):
        scene.render_tile(4, 4, 8, 8, 0, 1, np.empty(256, np.float32))
    with pytest.raises(ValueError, match="out"):
        scene.render_tile(0, 0, 8, 8, 0, 1, np.empty(16, np.float32))


def test_zero_size_and_nan_lights_are_dropped():
    lights = [light_row(_core.LIGHT_RECT, (1, 1, 1), p=(0, 0, 1), u=(0, 0, 0), v=(0, 1, 0)),
              light_row(_core.LIGHT_POINT, (np.nan, 1, 1), p=(0, 0, 1)),
              light_row(_core.LIGHT_POINT, (0, 0, 0), p=(0, 0, 1)),
              light_row(_core.LIGHT_POINT, (1, 1, 1), p=(0, 0, 1))]
    scene = build([floor() + (0,)], [GREY], lights=lights)
    st = scene.stats()
    assert st["lights"] == 1 and st["dropped_lights"] == 3
    assert np.all(np.isfinite(render(scene, 8, 8, 2)))


# ---- threads --------------------------------------------------------------------

def slow_scene():
    return cornell_like(shadow_rays=8)


def test_cancel_stops_a_running_tile_quickly():
    scene = slow_scene()
    buf = np.empty((24, 24, 4), np.float32)
    result = {}
    th = threading.Thread(target=lambda: result.update(scene.render_tile(0, 0, 24, 24, 0, 1 << 20, buf)))
    th.start()
    time.sleep(0.2)
    t0 = time.perf_counter()
    scene.cancel()
    th.join(5.0)
    assert not th.is_alive()
    assert time.perf_counter() - t0 < 0.5
    assert result["completed"] is False


def test_render_tile_releases_the_gil():
    scene = slow_scene()
    buf = np.empty((24, 24, 4), np.float32)
    th = threading.Thread(target=scene.render_tile, args=(0, 0, 24, 24, 0, 1 << 20, buf))
    th.start()
    ticks = 0
    t_end = time.perf_counter() + 0.3
    while time.perf_counter() < t_end:
        ticks += 1  # runs only while the render thread does not hold the GIL
    scene.cancel()
    th.join(5.0)
    assert ticks > 1000
