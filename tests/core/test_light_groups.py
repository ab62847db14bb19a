"""Light groups on core scenes: each light's and the world's light lands in
its group, the groups and the ungrouped rest sum to the image, and bad
group arrays are refused with a message."""

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, diffuse, emitter, light_row, quad

RES = 8


def two_lamps(groups, **kw):
    v, t = quad(-3, 3, -3, 3, 0.0)
    e, et = quad(1.2, 1.8, -0.3, 0.3, 1.5, flip=True)  # out of view, lighting the floor
    lamps = [light_row(_core.LIGHT_POINT, (3.0, 1.0, 1.0), p=(0.5, 0.0, 1.0)),
             light_row(_core.LIGHT_POINT, (1.0, 1.0, 3.0), p=(-0.5, 0.0, 1.0))]
    return build([(v, t, 0), (e, et, 1)], [diffuse(0.5), emitter(2.0)], lights=lamps,
                 camera=camera_looking_down(2.0, 0.5), world=(0.1, 0.2, 0.3), size=(RES, RES), seed=5,
                 light_groups=groups, **kw)


def render(scene, groups):
    """(image, light groups (h, w, groups, 3)) of 16 samples."""
    out = np.empty((RES, RES, 4), np.float32)
    lg = np.empty((RES, RES, 3 * groups), np.float32)
    scene.render_tile(0, 0, RES, RES, 0, 16, out, lightgroups=lg)
    return out, lg.reshape(RES, RES, groups, 3)


def test_groups_split_the_image_by_where_the_light_came_from():
    """Lamp 0 and the emitter in group 0, lamp 1 in group 1, the world in 2:
    the three sum to the image; with the world in none, the rest is the world's."""
    tris = np.array([255, 255, 0, 0], np.uint8)
    out, lg = render(two_lamps((np.array([0, 1], np.uint8), tris, 2, 3)), 3)
    assert np.all(lg.sum(axis=(0, 1)) > 0.0)
    np.testing.assert_allclose(lg.sum(axis=2), out[..., :3], rtol=1e-5, atol=1e-6)
    out2, lg2 = render(two_lamps((np.array([0, 1], np.uint8), tris, 255, 3)), 3)
    np.testing.assert_array_equal(lg2[..., :2, :], lg[..., :2, :])  # the same paths
    np.testing.assert_array_equal(lg2[..., 2, :], 0.0)
    np.testing.assert_allclose(out2[..., :3] - lg2.sum(axis=2), lg[..., 2, :], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("groups, message", [
    ((np.array([0], np.uint8), np.zeros(4, np.uint8), 255, 1), "lamp and"),
    ((np.array([0, 1], np.uint8), np.zeros(3, np.uint8), 255, 2), "triangle groups"),
    ((np.array([0, 1], np.uint8), np.zeros(4, np.uint8), 255, 0), "1 to 32"),
    ((np.array([0, 1], np.uint8), np.zeros(4, np.uint8), 5, 2), "1 to 32"),
    ((np.array([0, 1], np.uint8), np.zeros(4, np.uint8)), "expected"),
])
def test_bad_group_arrays_are_refused(groups, message):
    with pytest.raises((ValueError, TypeError), match=message):
        two_lamps(groups)


def test_groups_follow_every_branch_and_the_clamp():
    """Reflection Rays 3 (branching at the first hit) and a clamp: the groups
    still sum to the image."""
    tris = np.array([255, 255, 0, 0], np.uint8)
    for kw in ({"branch_rays": 3}, {"clamp": 0.3}, {"branch_rays": 2, "shadow_rays": 3}):
        out, lg = render(two_lamps((np.array([0, 1], np.uint8), tris, 2, 3), **kw), 3)
        np.testing.assert_allclose(lg.sum(axis=2), out[..., :3], rtol=1e-5, atol=1e-6, err_msg=str(kw))
