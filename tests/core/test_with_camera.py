"""Scene.with_camera: the viewport's navigation without a BVH build. The
derived scene must render exactly what a scene built with that camera
renders, keep its base alive, and cancel on its own."""

import gc

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, emitter, quad, render


def _parts():
    floor = quad(-2, 2, -2, 2, 0.0)
    ceiling = quad(-0.5, 0.5, -0.5, 0.5, 1.0, flip=True)
    box = quad(-0.2, 0.2, -0.2, 0.2, 0.3)
    return [floor + (0,), ceiling + (1,), box + (2,)], [diffuse(0.5), emitter(5), diffuse((0.8, 0.2, 0.2))]


def _scene(camera, size):
    parts, mats = _parts()
    return build(parts, mats, camera=camera, world=(0.1, 0.2, 0.3), size=size, seed=3, max_bounces=4)


def test_a_scene_through_another_camera_renders_as_one_built_with_it():
    base = _scene(camera_looking_down(2.0, 0.6), (24, 24))
    other = camera_looking_down(1.5, 0.9, x=0.3, y=-0.1)
    derived = base.with_camera(other, 20, 12)
    fresh = _scene(other, (20, 12))
    a, b = render(derived, 20, 12, 8), render(fresh, 20, 12, 8)
    assert np.array_equal(a, b) and a[..., :3].max() > 0
    # The base is unchanged, and a chain of derivations is the same.
    assert np.array_equal(render(base, 24, 24, 8), render(_scene(camera_looking_down(2.0, 0.6), (24, 24)), 24, 24, 8))
    again = derived.with_camera(camera_looking_down(2.0, 0.6), 24, 24)
    assert np.array_equal(render(again, 24, 24, 8), render(base, 24, 24, 8))
    with pytest.raises(ValueError):
        derived.render_tile(0, 0, 24, 24, 0, 1, np.empty((24, 24, 4), np.float32))  # outside 20 x 12


def test_the_derived_scene_keeps_its_base_alive_and_cancels_alone():
    base = _scene(camera_looking_down(2.0, 0.6), (16, 16))
    expected = render(base, 16, 16, 4)
    derived = base.with_camera(camera_looking_down(2.0, 0.6), 16, 16)
    base.cancel()
    del base
    gc.collect()
    assert np.array_equal(render(derived, 16, 16, 4), expected)  # not cancelled, data alive
    derived.cancel()
    info = derived.render_tile(0, 0, 16, 16, 0, 4, np.empty((16, 16, 4), np.float32))
    assert not info["completed"]


def test_a_bad_camera_raises_a_clear_error():
    base = _scene(camera_looking_down(2.0, 0.6), (8, 8))
    with pytest.raises(ValueError, match="camera"):
        base.with_camera(np.zeros(24, np.float32), 8, 8)
    with pytest.raises(ValueError, match="camera"):
        base.with_camera(camera_looking_down(2.0, 0.6), 0, 8)
    with pytest.raises(TypeError):
        base.with_camera(np.zeros(24, np.float64), 8, 8)
