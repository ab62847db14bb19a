"""Scene.with_camera: the viewport's navigation without a BVH build. The
derived scene must render exactly what a scene built with that camera
renders, keep its base alive, and cancel on its own."""

import gc

import numpy as np
import pytest

from scenes import build, camera_looking_down, diffuse, emitter, icosphere, quad, render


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


def test_a_derived_scene_shares_instances_flags_and_film_with_its_base():
    """Instances (their BVHs and top level), per-triangle visibility flags
    and the transparent film are the base's: the derived scene renders, data
    passes included, what a scene built with its camera renders, and still
    does once the base is gone (the base alone frees them: the sanitized
    run would report a double free or a use after free)."""
    v, t = icosphere(1)
    floor = quad(-1, 1, -1, 1, 0.0)  # the world shows around it
    ceiling = quad(-0.5, 0.5, -0.5, 0.5, 1.0, flip=True)
    hidden = quad(-0.3, 0.3, -0.3, 0.3, 0.6)  # shadows nothing, seen by the camera
    mats = [diffuse(0.5), emitter(5), diffuse((0.8, 0.2, 0.2))]
    xfms = np.array([[0.2, 0, 0, -0.8, 0, 0.2, 0, 0.3, 0, 0, 0.2, 0.2],
                     [0, -0.15, 0, 0.7, 0.15, 0, 0, -0.4, 0, 0, 0.15, 0.15]], np.float32)
    flags = np.array([31, 31, 31, 31, 31 & ~16, 31 & ~16], np.uint8)

    def scene(camera, size):
        return build([floor + (0,), ceiling + (1,), hidden + (2,)], mats, camera=camera, world=(0.1, 0.2, 0.3),
                     size=size, seed=3, max_bounces=4, tri_flags=flags, film_transparent=True,
                     meshes=[(v, t, np.full(len(t), 2, np.int32))], instance_mesh=np.zeros(2, np.int32),
                     instance_transforms=xfms)

    def with_passes(sc, w, h):
        out, depth = np.empty((h, w, 4), np.float32), np.empty((h, w, 1), np.float32)
        normal = np.empty((h, w, 3), np.float32)
        assert sc.render_tile(0, 0, w, h, 0, 8, out, depth=depth, normal=normal)["completed"]
        return out, depth, normal

    base = scene(camera_looking_down(2.0, 0.6), (24, 24))
    assert base.stats()["instances"] == 2
    other = camera_looking_down(1.5, 0.9, x=0.3, y=-0.1)
    derived = base.with_camera(other, 20, 12)
    expected = with_passes(scene(other, (20, 12)), 20, 12)
    for a, b in zip(with_passes(derived, 20, 12), expected):
        assert np.array_equal(a, b)
    alpha = expected[0][..., 3]
    assert alpha.min() == 0.0 and alpha.max() == 1.0  # the film is transparent where the world shows
    del base
    gc.collect()
    again = derived.with_camera(other, 20, 12)
    del derived
    gc.collect()
    for a, b in zip(with_passes(again, 20, 12), expected):
        assert np.array_equal(a, b)
