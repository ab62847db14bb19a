"""Transform motion blur (motion.h): a path sees the scene at its own time
in the shutter, so a moving emitter seen by the camera covers each pixel for
the fraction of the shutter it spends there. Against that closed form, for a
translating and a rotating emitter and a moving camera; and a scene without
motion stores none and renders as before."""

import math

import numpy as np

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, emitter, quad, render

W = H = 16
SPP = 256


def xfm(angle=0.0, tx=0.0, ty=0.0):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c, -s, 0, tx, s, c, 0, ty, 0, 0, 1, 0], np.float32)


def moving_square(steps, half=0.15, **kw):
    """A camera 1 above z = 0 seeing [-0.5, 0.5]^2, and an emitting square
    of half-width `half` placed by each of `steps` (3x4 transforms)."""
    v, t = quad(-half, half, -half, half, 0.0)
    meshes = [(v, t, np.zeros(len(t), np.int32))]
    steps = np.asarray(steps, np.float32).reshape(-1, 12)
    motion = {} if len(steps) < 2 else dict(instance_motion_steps=np.array([len(steps)], np.int32),
                                             instance_motion=np.ascontiguousarray(steps))
    return build([], [emitter((1, 1, 1))], size=(W, H), meshes=meshes, instance_mesh=np.zeros(1, np.int32),
                 instance_transforms=steps[len(steps) // 2].copy(), **motion, **kw)


def coverage(steps_of_time, half=0.15, sub=12, times=96, time_of=None):
    """Expected pixel value: the fraction of pixel area x shutter inside the
    square, by midpoint quadrature (its error is far below the test's noise);
    time_of maps the uniform quadrature points to the shutter's times."""
    u = (np.arange(W * sub) + 0.5) / (W * sub) - 0.5
    x, y = np.meshgrid(u, u[::-1] * -1)
    acc = np.zeros_like(x)
    for k in range(times):
        u = (k + 0.5) / times
        m = steps_of_time(time_of(u) if time_of else u)
        # world to object: inverse rotation of (p - t)
        px, py = x - m[3], y - m[7]
        ox = m[0] * px + m[4] * py
        oy = m[1] * px + m[5] * py
        acc += (np.abs(ox) <= half) & (np.abs(oy) <= half)
    acc /= times
    return acc.reshape(H, sub, W, sub).mean(axis=(1, 3))


def assert_coverage(img, expected, spp=SPP):
    # Each sample is 0 or 1: a Bernoulli mean's standard error.
    se = np.sqrt(np.maximum(expected * (1 - expected), 1.0 / spp) / spp)
    z = np.abs(img[..., 0] - expected) / se
    limit = sidak_z(0.01, expected.size)
    assert z.max() < limit, f"max z {z.max():.2f} >= {limit:.2f} at {np.unravel_index(z.argmax(), z.shape)}"


def test_translating_emitter_smears_over_the_shutter():
    a, b = xfm(tx=-0.25), xfm(tx=0.25)
    sc = moving_square([a, b])
    img = render(sc, W, H, SPP)
    expected = coverage(lambda t: xfm(tx=-0.25 + 0.5 * t))
    assert_coverage(img, expected)
    # The smear reaches where the square never is at the frame's time: the
    # top-level box bounds the sweep, not one transform.
    assert img[H // 2, 0, 0] > 0.0 or expected[H // 2, 0] == 0.0
    assert sc.stats()["bytes"] > moving_square([a]).stats()["bytes"]


def test_shutter_table_weights_the_times():
    """A shutter curve rising as t (Cycles' shutter_table, its inverse CDF
    sqrt(u)): the square spends more of the exposure near its end."""
    table = np.sqrt(np.linspace(0.0, 1.0, 257)).astype(np.float32)
    a, b = xfm(tx=-0.25), xfm(tx=0.25)
    sc = moving_square([a, b], shutter_table=table)
    img = render(sc, W, H, SPP)
    expected = coverage(lambda t: xfm(tx=-0.25 + 0.5 * t), times=1024,
                        time_of=lambda u: float(np.interp(u * 256, np.arange(257), table)))
    assert_coverage(img, expected)
    box = coverage(lambda t: xfm(tx=-0.25 + 0.5 * t))
    assert np.abs(expected - box).max() > 0.2  # the test tells the curve from a box
    import pytest
    with pytest.raises(ValueError):
        moving_square([a, b], shutter_table=table[::-1].copy())


def test_rotating_emitter_sweeps_by_slerp():
    steps = [xfm(angle=a) for a in np.linspace(0.0, math.pi / 2, 3)]
    steps = [s + np.array([0, 0, 0, 0.1, 0, 0, 0, 0, 0, 0, 0, 0], np.float32) for s in steps]
    sc = moving_square(steps, half=0.3)
    img = render(sc, W, H, SPP)
    expected = coverage(lambda t: xfm(angle=t * math.pi / 2, tx=0.1), half=0.3)
    assert_coverage(img, expected)


def test_moving_camera_is_the_scene_moving_back():
    cam = camera_looking_down(1.0, 0.5)
    rows = []
    for dx in (-0.2, 0.0, 0.2):
        r = cam[:12].copy()
        r[3] = dx
        rows.append(r)
    sc = moving_square([xfm()], camera=cam, camera_motion=np.ascontiguousarray(rows, np.float32))
    img = render(sc, W, H, SPP)
    expected = coverage(lambda t: xfm(tx=0.2 - 0.4 * t))
    assert_coverage(img, expected)


def test_still_scene_holds_no_motion_and_renders_as_before():
    still = moving_square([xfm(tx=0.1)])
    zero = build([], [emitter((1, 1, 1))], size=(W, H),
                 meshes=[(*quad(-0.15, 0.15, -0.15, 0.15, 0.0), np.zeros(2, np.int32))],
                 instance_mesh=np.zeros(1, np.int32), instance_transforms=xfm(tx=0.1),
                 instance_motion_steps=np.zeros(1, np.int32), instance_motion=np.zeros(0, np.float32))
    assert zero.stats()["bytes"] == still.stats()["bytes"]
    np.testing.assert_array_equal(render(zero, W, H, 16), render(still, W, H, 16))


def test_bad_motion_input_is_refused():
    import pytest
    v, t = quad(-0.1, 0.1, -0.1, 0.1, 0.0)
    kw = dict(size=(W, H), meshes=[(v, t, np.zeros(2, np.int32))], instance_mesh=np.zeros(1, np.int32),
              instance_transforms=xfm())
    with pytest.raises(ValueError):
        build([], [emitter((1, 1, 1))], instance_motion_steps=np.array([3], np.int32),
              instance_motion=np.zeros(24, np.float32), **kw)
    with pytest.raises(ValueError):
        build([], [emitter((1, 1, 1))], camera_motion=np.zeros(13, np.float32), **kw)
    # A singular step drops the instance (counted), not the scene.
    sc = build([], [emitter((1, 1, 1))], instance_motion_steps=np.array([2], np.int32),
               instance_motion=np.concatenate([xfm(), np.zeros(12, np.float32)]), **kw)
    assert sc.stats()["dropped_instances"] == 1


def render_vector(sc, spp=4):
    out = np.empty((H, W, 4), np.float32)
    vec = np.empty((H, W, 5), np.float32)
    sc.render_tile(0, 0, W, H, 0, spp, out, vector=vec)
    return out, vec


def test_vector_pass_is_the_motion_in_pixels_and_the_frame_is_not_blurred():
    """Motion for the Vector pass alone (motion_blur=False): the square at
    the previous, current and next frame 0.25 apart in x is rendered at the
    current one, and its pixels move 0.25 * 16 = 4 pixels a frame, written
    as Cycles writes them: previous - current, current - next."""
    steps = [xfm(tx=-0.25), xfm(), xfm(tx=0.25)]
    sc = moving_square(steps, motion_blur=False)
    img, vec = render_vector(sc)
    still, _ = render_vector(moving_square([xfm()]))
    np.testing.assert_array_equal(img, still)
    hit = vec[..., 4] > 0
    assert hit.sum() > 0 and np.array_equal(hit, img[..., 0] > 0)
    v = vec[hit] / vec[hit][:, 4:5]
    np.testing.assert_allclose(v[:, :4], np.tile([-4.0, 0.0, -4.0, 0.0], (len(v), 1)), atol=1e-3)


def test_vector_pass_of_a_moving_camera():
    cam = camera_looking_down(1.0, 0.5)
    rows = []
    for dy in (-0.125, 0.0, 0.125):
        r = cam[:12].copy()
        r[7] = dy
        rows.append(r)
    sc = moving_square([xfm()], camera=cam, camera_motion=np.ascontiguousarray(rows, np.float32), motion_blur=False)
    _, vec = render_vector(sc)
    hit = vec[..., 4] > 0
    v = vec[hit] / vec[hit][:, 4:5]
    # The camera moving +y makes the still square move -y on the film, 2
    # pixels a frame: previous - current = +2, current - next = +2.
    np.testing.assert_allclose(v[:, :4], np.tile([0.0, 2.0, 0.0, 2.0], (len(v), 1)), atol=1e-3)
