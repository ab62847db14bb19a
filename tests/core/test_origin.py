"""Scene(origin=...): the arrays relative to a world position, the cameras
(Scene's and with_camera's) in world space. A scene given relative to its
camera renders as the same scene given in world space near the origin, and
with_camera moves the camera in world space, as the viewport does."""

import numpy as np
import pytest

import _core
from scenes import camera_looking_down, cornell_like, diffuse, emitter, light_row, quad, render

# Powers of two and small integers: every shift below is exact in float32.
ORIGIN = np.array([4096.0, -2048.0, 1024.0])


def parts():
    floor_v, floor_t = quad(-2, 2, -2, 2, 0.0)
    e_v, e_t = quad(-0.5, 0.5, -0.5, 0.5, 1.5, flip=True)
    b_v, b_t = quad(-0.25, 0.75, -0.5, 0.5, 0.5)
    V = np.concatenate([floor_v, e_v, b_v]).astype(np.float64)
    T = np.concatenate([floor_t, e_t + 4, b_t + 8]).astype(np.int32)
    TM = np.array([0, 0, 1, 1, 2, 2], np.int32)
    M = np.array([diffuse(0.5), emitter(3.0), diffuse((0.8, 0.3, 0.2))], np.float32)
    lights = np.array([light_row(_core.LIGHT_SPHERE, (4, 4, 4), p=(1.0, 1.0, 1.2), radius=0.1)], np.float64)
    return V, T, TM, M, lights


def scene(origin, camera, **kw):
    """The scene at world position + origin (origin None: at the world's
    origin, the old call), given to the core relative to `origin`."""
    V, T, TM, M, L = parts()
    cam = camera.copy()
    if origin is not None:
        cam[[3, 7, 11]] = (cam[[3, 7, 11]].astype(np.float64) + origin).astype(np.float32)
        kw["origin"] = tuple(origin)
    return _core.Scene(V.astype(np.float32), T, TM, M, L.astype(np.float32), cam, np.array([0.1, 0.1, 0.1], np.float32),
                       16, 16, seed=2, max_bounces=3, **kw), cam


def world_camera(cam, origin):
    c = cam.copy()
    c[[3, 7, 11]] = (c[[3, 7, 11]].astype(np.float64) + origin).astype(np.float32)
    return c


def test_a_scene_relative_to_its_origin_renders_as_at_the_world_origin_bit_for_bit():
    cam = camera_looking_down(3.0, 0.8)
    at_zero, _ = scene(None, cam)
    far, _ = scene(ORIGIN, cam)
    assert far.stats()["origin"] == tuple(ORIGIN)
    assert at_zero.stats()["origin"] == (0.0, 0.0, 0.0)
    a, b = render(at_zero, 16, 16, 8), render(far, 16, 16, 8)
    assert a[..., :3].mean() > 0.01
    np.testing.assert_array_equal(a, b)


def test_with_camera_takes_a_world_space_camera_and_applies_the_origin():
    """The viewport derives a scene for a camera somewhere else without an
    export: that camera is in world space, and must see the scene where it
    is, not offset by the base's origin."""
    cam = camera_looking_down(3.0, 0.8)
    other = camera_looking_down(2.5, 0.6, x=0.5, y=-0.25)
    at_zero, _ = scene(None, cam)
    far, _ = scene(ORIGIN, cam)
    a = at_zero.with_camera(other, 12, 10)
    b = far.with_camera(world_camera(other, ORIGIN), 12, 10)
    assert b.stats()["origin"] == tuple(ORIGIN)
    ra, rb = render(a, 12, 10, 8), render(b, 12, 10, 8)
    assert ra[..., :3].mean() > 0.01
    np.testing.assert_array_equal(ra, rb)
    # Derived again from the derived scene: still the base's origin.
    c = b.with_camera(world_camera(cam, ORIGIN), 16, 16)
    np.testing.assert_array_equal(render(c, 16, 16, 8), render(at_zero, 16, 16, 8))


def test_depth_and_normal_passes_do_not_depend_on_the_origin():
    cam = camera_looking_down(3.0, 0.8)
    outs = []
    for origin in (None, ORIGIN):
        s, _ = scene(origin, cam)
        out = np.empty((16, 16, 4), np.float32)
        depth = np.empty((16, 16), np.float32)
        normal = np.empty((16, 16, 3), np.float32)
        s.render_tile(0, 0, 16, 16, 0, 4, out, depth=depth, normal=normal)
        outs.append((depth, normal))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    assert outs[0][0].max() > 1.0


@pytest.mark.parametrize("bad", [(1.0, 2.0), (0.0, float("nan"), 0.0), "abc", (1.0, float("inf"), 0.0)])
def test_a_bad_origin_is_a_value_error(bad):
    with pytest.raises((ValueError, TypeError), match="origin"):
        cornell_like(origin=bad)
