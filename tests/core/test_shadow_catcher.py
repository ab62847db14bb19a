"""The shadow catcher's split (Cycles' integrator_split_shadow_catcher) on
core scenes with exact answers: a catcher alone gets the same light in
both paths, bit for bit; a black occluder's umbra gets none of the lamp's
in the main path and all of it in the split path."""

import numpy as np

import _core
from scenes import build, camera_looking_down, diffuse, light_row, quad

TRI_CATCHER = 64
CATCHER_FLOATS = 11
RES = 16


def render_catcher(scene, samples=16):
    out = np.empty((RES, RES, 4), np.float32)
    cat = np.empty((RES, RES, CATCHER_FLOATS), np.float32)
    scene.render_tile(0, 0, RES, RES, 0, samples, out, catcher=cat)
    return out, cat


def floor_scene(occluder, catcher=True, world=(0.0, 0.0, 0.0), **kw):
    """A floor (a catcher, or not) under a point lamp at (0.6, 0, 1), and a
    black square at z = 0.5 over the origin if `occluder`."""
    parts = [(*quad(-3, 3, -3, 3, 0.0), 0)]
    flags = [TRI_CATCHER | 31 if catcher else 31] * 2
    if occluder:
        parts.append((*quad(-0.1, 0.1, -0.1, 0.1, 0.5, flip=True), 1))
        flags += [31] * 2
    lamp = light_row(_core.LIGHT_POINT, (4.0, 4.0, 4.0), p=(0.6, 0.0, 1.0))
    return build(parts, [diffuse(0.5), diffuse(0.0)], lights=[lamp], camera=camera_looking_down(2.0, 0.5),
                 world=world, size=(RES, RES), seed=3, tri_flags=np.array(flags, np.uint8), **kw)


def test_a_catcher_alone_gets_the_same_light_in_both_paths():
    """Nothing but the catcher: the split path traces the same scene with the
    same random numbers, so its light is Combined's, exactly; the matte is
    empty and every sample split with throughput 1."""
    for film_transparent in (False, True):
        out, cat = render_catcher(floor_scene(False, world=(0.2, 0.3, 0.4), film_transparent=film_transparent))
        assert out[..., :3].min() > 0.0
        np.testing.assert_array_equal(cat[..., 0:3], out[..., :3])
        np.testing.assert_array_equal(cat[..., 3:6], 0.0)
        np.testing.assert_array_equal(cat[..., 6], 1.0)
        np.testing.assert_array_equal(cat[..., 7], 1.0)
        np.testing.assert_allclose(cat[..., 8:11], np.broadcast_to([0.2, 0.3, 0.4], (RES, RES, 3)), rtol=1e-6)


def test_the_umbra_of_an_object_is_dark_only_in_the_main_path():
    """A black square over a point lamp's floor: where the floor is in its
    umbra the main path gets nothing, the split path (which passes through
    the square) the lamp's light; elsewhere the two agree exactly (the
    square reflects nothing). Where the camera sees the square, nothing split."""
    out, cat = render_catcher(floor_scene(True))
    split, light = cat[..., 7], cat[..., 0:3]
    umbra = (split == 1.0) & (out[..., 0] == 0.0)
    assert umbra.sum() >= 4, umbra.sum()
    assert light[umbra].min() > 0.1
    everywhere = split == 1.0
    # The main path's light is the lamp's where it is not blocked, the split
    # path's always: never less, and equal wherever the whole pixel is lit.
    assert np.all(light[everywhere] >= out[..., :3][everywhere])
    assert np.mean(np.all(light == out[..., :3], axis=-1)[everywhere]) > 0.5
    assert (split == 0.0).sum() >= 1  # the square itself


def test_without_catchers_nothing_splits():
    """The same scene with an ordinary floor: no split, the matte is the whole sample."""
    out, cat = render_catcher(floor_scene(True, catcher=False))
    np.testing.assert_array_equal(cat[..., 7], 0.0)
    np.testing.assert_array_equal(cat[..., 0:3], 0.0)
    np.testing.assert_allclose(cat[..., 3:6], out[..., :3], rtol=1e-6)
