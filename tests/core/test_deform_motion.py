"""Deformation motion blur (bvh.h's motion_verts): a mesh whose vertices
move is met by each path at its own shutter time, its triangles
interpolated linearly between the two steps around it (Cycles' motion
triangles). An emitting square seen by the camera covers each pixel for the
fraction of pixel area x shutter it spends there: against that closed
form for a translating and a stretching square (no transform motion), and
one that also moves as an instance; a mesh without motion stores none."""

import numpy as np
import pytest

from scenes import build, emitter, quad, render
from test_motion import SPP, H, W, assert_coverage, xfm


def deforming_square(shapes, frame=None, transforms=None, normals=False):
    """An emitting square whose 4 vertices at the shutter's steps are
    `shapes` ((steps, 4, 3)), the frame's shape `frame` (default: the
    middle step), under a camera 1 above z = 0 seeing [-0.5, 0.5]^2."""
    shapes = np.ascontiguousarray(shapes, np.float32)
    _, t = quad(0, 1, 0, 1, 0.0)
    v = shapes[len(shapes) // 2] if frame is None else np.asarray(frame, np.float32)
    mesh = (v, t, np.zeros(len(t), np.int32), None, None, None, shapes.reshape(-1))
    if normals:
        up = np.tile(np.array([0, 0, 1], np.float32), (len(shapes), len(t), 3))
        mesh = (v, t, np.zeros(len(t), np.int32), up[0].reshape(-1).copy(), None, None, shapes.reshape(-1),
                up.reshape(-1).copy())
    kw = {}
    xf = xfm()
    if transforms is not None:
        transforms = np.ascontiguousarray(transforms, np.float32).reshape(-1, 12)
        kw = dict(instance_motion_steps=np.array([len(transforms)], np.int32),
                  instance_motion=transforms.reshape(-1).copy())
        xf = transforms[len(transforms) // 2].copy()
    return build([], [emitter((1, 1, 1))], size=(W, H), meshes=[mesh], instance_mesh=np.zeros(1, np.int32),
                 instance_transforms=xf, **kw)


def rect(x0, x1, y0, y1):
    return np.array([(x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0)], np.float32)


def coverage(inside, sub=12, times=96):
    """The fraction of pixel area x shutter where inside(x, y, t), by
    midpoint quadrature (its error is far below the tests' noise)."""
    u = (np.arange(W * sub) + 0.5) / (W * sub) - 0.5
    x, y = np.meshgrid(u, u)  # image row 0 at the film's bottom (-y), as test_motion's
    acc = np.zeros_like(x)
    for k in range(times):
        acc += inside(x, y, (k + 0.5) / times)
    return (acc / times).reshape(H, sub, W, sub).mean(axis=(1, 3))


def test_translating_vertices_smear_as_a_moving_object():
    half = 0.15
    shapes = [rect(-half + dx, half + dx, -half, half) for dx in (-0.25, 0.0, 0.25)]
    img = render(deforming_square(shapes), W, H, SPP)
    expected = coverage(lambda x, y, t: (np.abs(x - (-0.25 + 0.5 * t)) <= half) & (np.abs(y) <= half))
    assert_coverage(img, expected)


def test_stretching_square_covers_its_sweep():
    """Non-rigid: the right edge moves from x = 0.05 to 0.4 while the left
    stays; the frame's shape is the smallest, so the tree's boxes must bound
    the steps, not the frame."""
    shapes = [rect(-0.15, 0.05, -0.15, 0.15), rect(-0.15, 0.4, -0.15, 0.15)]
    sc = deforming_square(shapes, frame=shapes[0])
    img = render(sc, W, H, SPP)
    expected = coverage(lambda x, y, t: (x >= -0.15) & (x <= 0.05 + 0.35 * t) & (np.abs(y) <= 0.15))
    assert_coverage(img, expected)
    assert expected[H // 2, W - 3] > 0.1 and img[H // 2, W - 3, 0] > 0.0


def test_piecewise_steps_and_smooth_normals():
    """Three steps, the right edge out and back: each half of the shutter
    interpolates its own two steps (a lerp of the ends would stay put)."""
    shapes = [rect(-0.15, 0.05, -0.15, 0.15), rect(-0.15, 0.4, -0.15, 0.15), rect(-0.15, 0.05, -0.15, 0.15)]
    img = render(deforming_square(shapes, normals=True), W, H, SPP)
    right = lambda t: 0.05 + 0.35 * (1.0 - abs(2.0 * t - 1.0))  # noqa: E731
    expected = coverage(lambda x, y, t: (x >= -0.15) & (x <= right(t)) & (np.abs(y) <= 0.15))
    assert_coverage(img, expected)


def test_deformation_composes_with_the_instance_motion():
    shapes = [rect(-0.1, 0.1, -0.1, 0.1), rect(-0.2, 0.2, -0.1, 0.1)]
    moves = [xfm(ty=-0.2), xfm(ty=0.2)]
    img = render(deforming_square(shapes, transforms=moves), W, H, SPP)
    expected = coverage(lambda x, y, t: (np.abs(x) <= 0.1 + 0.1 * t) & (np.abs(y - (-0.2 + 0.4 * t)) <= 0.1))
    assert_coverage(img, expected)


def test_still_mesh_stores_no_motion_and_motion_costs_its_steps():
    still = rect(-0.15, 0.15, -0.15, 0.15)
    _, t = quad(0, 1, 0, 1, 0.0)
    plain = build([], [emitter((1, 1, 1))], size=(W, H), meshes=[(still, t, np.zeros(2, np.int32))],
                  instance_mesh=np.zeros(1, np.int32), instance_transforms=xfm())
    moving = deforming_square([still, still + np.float32(0.1)], frame=still)
    # 2 triangles x 2 steps x 9 floats
    assert moving.stats()["bytes"] - plain.stats()["bytes"] == 2 * 2 * 36


@pytest.mark.parametrize("bad", ["one_step", "ragged", "normals_without"])
def test_bad_motion_vertices_are_refused(bad):
    v = rect(-0.1, 0.1, -0.1, 0.1)
    _, t = quad(0, 1, 0, 1, 0.0)
    m = np.zeros(2, np.int32)
    mesh = {"one_step": (v, t, m, None, None, None, v.reshape(-1).copy()),
            "ragged": (v, t, m, None, None, None, np.zeros(25, np.float32)),
            "normals_without": (v, t, m, None, None, None, np.tile(v.reshape(-1), 2),
                                np.zeros(2 * 2 * 9, np.float32))}[bad]
    with pytest.raises(ValueError):
        build([], [emitter((1, 1, 1))], size=(W, H), meshes=[mesh], instance_mesh=np.zeros(1, np.int32),
              instance_transforms=xfm())
