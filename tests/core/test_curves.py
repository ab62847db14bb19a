"""The core's curve primitive (addon/core/curve.c) as the scene traces it:
an instance mesh ("curves", keys, offsets, curve_material, shape, random).
Silhouette widths against their closed forms (exact in every view, where
the tessellated tubes' widths swing with the polygon), the white furnace
(every spawned ray escapes: no self-intersection in either shape),
instancing, bad input, and the memory per million segments against the
tubes' (test_hair_tubes.py)."""

import math
import os
import sys

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, material, render

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
from addon.export import curves  # noqa: E402

N_RAYS = 20000
IDENTITY = np.array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], np.float32)


def curve_mesh(keys, offsets, shape=0, mats=None):
    keys = np.ascontiguousarray(keys, np.float32).reshape(-1, 4)
    offsets = np.ascontiguousarray(offsets, np.int32)
    nc = len(offsets) - 1
    mats = np.zeros(nc, np.int32) if mats is None else np.ascontiguousarray(mats, np.int32)
    return ("curves", keys, offsets, mats, shape, curves.hash_random(nc))


def curve_scene(meshes, xfms=(IDENTITY,), materials=None, **kw):
    return build([], materials or [diffuse(0.5)], meshes=meshes,
                 instance_mesh=np.zeros(len(xfms), np.int32) if len(meshes) == 1 else np.arange(len(meshes), dtype=np.int32),
                 instance_transforms=np.ascontiguousarray(xfms, np.float32).reshape(-1, 12), **kw)


def _width(scene, phi, span, x=0.0):
    view = np.array([0.0, math.cos(phi), math.sin(phi)])
    side = np.array([0.0, -math.sin(phi), math.cos(phi)])
    s = (np.arange(N_RAYS) + 0.5) / N_RAYS * span - span / 2
    o = np.array([x, 0.0, 0.0]) + 5.0 * view + s[:, None] * side
    d = np.tile(-view, (N_RAYS, 1))
    t = np.empty(N_RAYS, np.float32)
    prim = np.empty(N_RAYS, np.int32)
    _core.testing.trace_rays(scene, o.astype(np.float32).ravel(), d.astype(np.float32).ravel(), t, prim)
    return np.isfinite(t).mean() * span


@pytest.mark.parametrize("shape", [0, 1], ids=["thick", "ribbon"])
def test_straight_curve_is_2r_wide_in_every_view(shape):
    """Tubes of 12 sides: each view's width within [2 r' cos(pi/12), 2 r']
    of the widened circumradius r' (test_hair_tubes), 3.4% apart; the curve
    is the circle's 2 r in each view to the grid's 1/N_RAYS."""
    r = 0.1
    scene = curve_scene([curve_mesh([[-1, 0, 0, r], [1, 0, 0, r]], [0, 2], shape)])
    for phi in np.linspace(0, math.pi, 24, endpoint=False):
        assert abs(_width(scene, phi, 0.4) - 2 * r) <= 1.5 * 0.4 / N_RAYS


@pytest.mark.parametrize("shape", [0, 1], ids=["thick", "ribbon"])
def test_tapered_curve_width_is_the_radius_along_it(shape):
    """Radius 0.15 to 0.05 on two keys: the Catmull-Rom radius (ends
    doubled) is linear along the straight axis, so the width at x is
    2 (0.1 - 0.05 x) in every view (the tubes': within 1% on average)."""
    scene = curve_scene([curve_mesh([[-1, 0, 0, 0.15], [1, 0, 0, 0.05]], [0, 2], shape)])
    for x in (-0.5, 0.0, 0.5):
        for phi in (0.0, 0.7, 2.0):
            assert abs(_width(scene, phi, 0.4, x) - 2 * (0.1 - 0.05 * x)) <= 1.5 * 0.4 / N_RAYS


@pytest.mark.parametrize("shape", [0, 1], ids=["thick", "ribbon"])
@pytest.mark.parametrize("strand", ["straight", "arc"])
def test_white_furnace_on_curves_is_exactly_the_world(shape, strand):
    """A white Lambert strand in a uniform world: every bounce's weight is
    1, so every pixel is the world exactly but for paths cut at Max
    Bounces. A straight tapered strand (thick: a cone, convex) with Max
    Bounces 0: each camera ray's one BSDF ray must escape, so a spawned ray
    meeting its own strand (self-intersection) darkens its pixel; a half
    circle with Max Bounces 64: rays between its parts may bounce, none may
    stay trapped."""
    if strand == "straight":
        keys, bounces = [[-0.4, -0.2, -0.05, 0.08], [0.4, 0.2, 0.05, 0.03]], 0
    else:
        ang = np.radians(np.arange(0, 181, 30))
        keys = [[0.4 * math.cos(a), 0.4 * math.sin(a) - 0.2, 0.0, 0.06 - 0.006 * i] for i, a in enumerate(ang)]
        bounces = 64
    lam = material([(_core.LOBE_LAMBERT, (1, 1, 1), 0, 1)])
    kw = dict(camera=camera_looking_down(3.0, 0.45), world=(0.5, 0.5, 0.5), size=(32, 32), max_bounces=bounces)
    img = render(curve_scene([curve_mesh(keys, [0, len(keys)], shape)], materials=[lam], **kw), 32, 32, 8)
    np.testing.assert_allclose(img[..., :3], 0.5, rtol=1e-5)
    # The strand is in the picture: with a grey material its pixels are darker than the world.
    grey = render(curve_scene([curve_mesh(keys, [0, len(keys)], shape)], materials=[diffuse(0.5)], **kw), 32, 32, 8)
    assert (grey[..., 0] < 0.49).sum() > 15


def test_instances_of_a_curves_mesh_and_shadow_rays():
    """Two instances of one curves mesh: rays meet each (prim: the segment,
    in input order), the mesh is held once, and shadow rays see curves."""
    mesh = curve_mesh([[0, 0, -1, 0.1], [0, 0, 0, 0.1], [0, 0, 1, 0.1]], [0, 3])
    shifted = IDENTITY.copy()
    shifted[3] = 2.0
    one = curve_scene([mesh])
    two = curve_scene([mesh], xfms=(IDENTITY, shifted))
    o = np.array([[0.0, -5, -0.5], [2.0, -5, 0.5], [1.0, -5, 0.0]], np.float32)
    d = np.tile(np.array([0.0, 1, 0], np.float32), (3, 1))
    t = np.empty(3, np.float32)
    prim = np.empty(3, np.int32)
    inst = np.empty(3, np.int32)
    _core.testing.trace_rays(two, o.ravel(), d.ravel(), t, prim, inst)
    np.testing.assert_allclose(t[:2], 4.9, rtol=1e-5)
    assert list(prim[:2]) == [0, 1] and list(inst[:2]) == [0, 1] and not np.isfinite(t[2])
    s1, s2 = one.stats(), two.stats()
    assert s2["instances"] == 2 and s2["instance_meshes"] == 1 and s2["bytes"] - s1["bytes"] < 200
    # A strand between a floor and a sun (toward +x +z) shadows the floor beside it, in either shape.
    from scenes import light_row, quad
    v, tri = quad(-3, 3, -3, 3, -0.2)
    sun = light_row(_core.LIGHT_SUN, (3, 3, 3), u=(math.sqrt(0.5), 0, math.sqrt(0.5)))
    kw = dict(lights=[sun], camera=camera_looking_down(3.0, 0.05), size=(8, 8), max_bounces=0)
    lit = render(build([(v, tri, 0)], [diffuse(0.5)], **kw), 8, 8, 4)[4, 4, 0]
    assert lit > 0.1
    for shape in (0, 1):
        strand = curve_mesh([[0.2, -1, 0, 0.05], [0.2, 1, 0, 0.05]], [0, 2], shape)
        shaded = build([(v, tri, 0)], [diffuse(0.5)], meshes=[strand], instance_mesh=np.array([0], np.int32),
                       instance_transforms=IDENTITY.reshape(1, 12), **kw)
        assert render(shaded, 8, 8, 4)[4, 4, 0] == 0.0


def test_bad_curves_input_is_refused_or_dropped():
    good = [[0, 0, 0, 0.1], [1, 0, 0, 0.1], [np.nan, 0, 0, 0.1], [2, 0, 0, 0.1]]
    scene = curve_scene([curve_mesh(good, [0, 2, 4])])
    assert scene.stats()["dropped_nonfinite"] == 1
    with pytest.raises(ValueError, match="offsets"):
        curve_scene([curve_mesh(good, [0, 3, 2])])
    with pytest.raises(ValueError, match="material index"):
        curve_scene([curve_mesh(good, [0, 2, 4], mats=[0, 5])])
    with pytest.raises(ValueError, match="shape"):
        curve_scene([curve_mesh(good, [0, 2, 4], shape=3)])
    with pytest.raises(TypeError, match="curves"):
        curve_scene([("curves", np.zeros(4, np.float32))])


def _groom(n_strands, keys_per_strand, rng):
    """Wavy strands of a groom: roots on a unit square, 0.2 long."""
    root = np.c_[rng.uniform(-1, 1, (n_strands, 2)), np.zeros(n_strands)]
    s = np.linspace(0, 1, keys_per_strand)
    pts = root[:, None, :] + np.stack([0.02 * np.sin(7 * s + rng.uniform(0, 6, (n_strands, 1))),
                                       0.02 * np.cos(5 * s + rng.uniform(0, 6, (n_strands, 1))),
                                       0.2 * np.broadcast_to(s, (n_strands, keys_per_strand))], axis=-1)
    radii = np.broadcast_to(0.002 * (1 - 0.8 * s), (n_strands, keys_per_strand))
    return pts.reshape(-1, 3), radii.reshape(-1), np.arange(n_strands + 1) * keys_per_strand


def test_memory_per_million_segments():
    """Bytes the scene holds per segment (BVH, keys, per-segment and
    per-curve rows: stats()["bytes"] over an empty scene's), scaled to a
    million segments, against the tubes' per segment of the same groom
    (12-sided rings: 2.4 kB a straight segment, more where they bend)."""
    rng = np.random.default_rng(5)
    n, k = 25000, 9
    pts, radii, offsets = _groom(n, k, rng)
    keys = np.c_[pts, radii].astype(np.float32)
    base = build([], [diffuse(0.5)]).stats()["bytes"]
    scene = curve_scene([curve_mesh(keys, offsets)])
    segments = n * (k - 1)
    per_segment = (scene.stats()["bytes"] - base) / segments
    # The tubes of a tenth of the strands, per segment.
    m = n // 10
    co, tris, slot, normals, _ = curves.tubes(pts[:m * k], radii[:m * k], offsets[:m + 1], np.zeros(m, np.int32))
    tubes = build([(co, tris, 0)], [diffuse(0.5)], normals=normals)
    tube_per_segment = (tubes.stats()["bytes"] - base) / (m * (k - 1))
    print(f"curves: {per_segment:.1f} B a segment, {per_segment:.1f} MB a million; "
          f"tubes: {tube_per_segment:.0f} B a segment ({tube_per_segment / per_segment:.0f}x)")
    assert per_segment < 64
    assert tube_per_segment > 20 * per_segment
