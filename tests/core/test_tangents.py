"""Tangents and the program's shading normal in the core: a tangent-space
normal map shades as the world-space map of the same normal, on the world
mesh and on rotated and mirrored instances; tangents are validated as the
other per-triangle arrays are."""

import numpy as np
import pytest

import _core
from scenes import build, camera_looking_down, light_row, material, quad, render

END = 0
NORMAL_MAP = 36   # svm.h's SVM_NORMAL_MAP
TANGENT, WORLD = 0, 2
LAMBERT = material([(_core.LOBE_LAMBERT, (0.8, 0.8, 0.8), 0, 1.0)])
TILT = 0.5


def normal_map(space, color):
    """A program: NORMAL_MAP of a constant colour at strength 1 into the shading normal."""
    consts = [*color, 1.0]
    code = [NORMAL_MAP, space, 4, 0, 3, END]
    head = [7, len(consts), len(code)] + [-1] * (_core.SVM_HEADER - 3)
    head[_core.SVM_HEADER_NORMAL] = 4
    head[_core.SVM_HEADER_FLAGS] = 1 | 2  # SVM_FLAG_BUMP_CORRECTION, SVM_FLAG_TANGENT
    return np.concatenate([np.array(head, np.int32), np.asarray(consts, np.float32).view(np.int32),
                           np.array(code, np.int32)])


def encode(n):
    return tuple((np.asarray(n, float) + 1.0) / 2.0)


def tangents(t, sign, count):
    return np.tile(np.array([*t, sign] * 3, np.float32), (count, 1))


LIGHTS = [light_row(_core.LIGHT_POINT, (4.0, 4.0, 4.0), p=(0.6, -0.4, 1.5))]


def floor_scene(words, tan=None, **kw):
    v, t = quad(-1, 1, -1, 1, 0.0)
    return build([(v, t, 0)], [LAMBERT], LIGHTS, camera=camera_looking_down(1.0, 0.6), size=(16, 16),
                 programs=(np.array([0], np.int32), words), tangents=tan, **kw)


def instanced_scene(words, xfm, tan):
    v, t = quad(-1, 1, -1, 1, 0.0)
    m = np.asarray(xfm, np.float32).reshape(1, 12)
    return build([], [LAMBERT], LIGHTS, camera=camera_looking_down(1.0, 0.6), size=(16, 16),
                 programs=(np.array([0], np.int32), words),
                 meshes=[(v, t, np.zeros(2, np.int32), None, None, tan)], instance_mesh=np.zeros(1, np.int32),
                 instance_transforms=m)


def test_tangent_space_map_equals_the_world_space_map_of_the_same_normal():
    """Tangent +x, sign +1 on the floor: the tangent-space (sin t, 0, cos t)
    is that world normal; both programs render alike, and unlike the
    untilted floor."""
    n = (np.sin(TILT), 0.0, np.cos(TILT))
    a = render(floor_scene(normal_map(TANGENT, encode(n)), tangents((1, 0, 0), 1.0, 2)), 16, 16, 16)
    b = render(floor_scene(normal_map(WORLD, encode(n))), 16, 16, 16)
    flat = render(floor_scene(normal_map(WORLD, encode((0, 0, 1)))), 16, 16, 16)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert np.abs(a - flat).max() > 1e-2


def test_a_map_without_tangents_leaves_the_normal():
    """No tangents (a mesh without a UV map): the normal stays the mesh's, as
    in Cycles."""
    n = (np.sin(TILT), 0.0, np.cos(TILT))
    a = render(floor_scene(normal_map(TANGENT, encode(n))), 16, 16, 16)
    flat = render(floor_scene(normal_map(WORLD, encode((0, 0, 1)))), 16, 16, 16)
    np.testing.assert_allclose(a, flat, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("kind", ["rotated", "mirrored"])
def test_instanced_tangents_are_carried_to_world_space(kind):
    """An instance turned 90 degrees about z carries the tangent +x to +y;
    one mirrored in x carries it to -x and flips the bitangent: the world
    normals (0, sin t, cos t) and (-sin t, 0, cos t), as the world-space
    maps of those normals render them."""
    n = (np.sin(TILT), 0.0, np.cos(TILT))
    if kind == "rotated":
        xfm, world = [0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0], (0.0, np.sin(TILT), np.cos(TILT))
    else:
        xfm, world = [-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], (-np.sin(TILT), 0.0, np.cos(TILT))
    a = render(instanced_scene(normal_map(TANGENT, encode(n)), xfm, tangents((1, 0, 0), 1.0, 2)), 16, 16, 16)
    b = render(floor_scene(normal_map(WORLD, encode(world))), 16, 16, 16)
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_tangents_are_validated():
    """12 floats a triangle or a ValueError naming them; non-finite ones are
    zeroed (no normal map there) and counted, the render finite."""
    words = normal_map(TANGENT, encode((np.sin(TILT), 0.0, np.cos(TILT))))
    with pytest.raises(ValueError, match="tangents"):
        floor_scene(words, tangents((1, 0, 0), 1.0, 2)[:, :9].copy())
    bad = tangents((1, 0, 0), 1.0, 2)
    bad[1, 5] = np.nan
    sc = floor_scene(words, bad)
    st = sc.stats()
    assert st["tangents"] and st["dropped_tangents"] == 1
    assert np.all(np.isfinite(render(sc, 16, 16, 4)))
    v, t = quad(-1, 1, -1, 1, 0.0)
    with pytest.raises(ValueError, match="tangents"):
        build([], [LAMBERT], LIGHTS, programs=(np.array([0], np.int32), words),
              meshes=[(v, t, np.zeros(2, np.int32), None, None, np.zeros(5, np.float32))],
              instance_mesh=np.zeros(1, np.int32), instance_transforms=np.eye(3, 4, dtype=np.float32).reshape(1, 12))
    assert not floor_scene(words).stats()["tangents"]


def test_object_transforms_are_validated():
    """object_transforms (9 floats each) and tri_transform (one a triangle, in range)
    go together; anything else is an error naming them."""
    words = normal_map(TANGENT, encode((0.0, 0.0, 1.0)))
    eye = np.eye(3, dtype=np.float32).reshape(1, 9)
    ok = floor_scene(words, object_transforms=eye, tri_transform=np.zeros(2, np.int32))
    assert ok.stats()["triangles"] == 2
    for kw, err in ((dict(object_transforms=eye), TypeError), (dict(object_transforms=eye[:, :8].copy(), tri_transform=np.zeros(2, np.int32)), ValueError),
                    (dict(object_transforms=eye, tri_transform=np.zeros(3, np.int32)), ValueError),
                    (dict(object_transforms=eye, tri_transform=np.array([0, 1], np.int32)), ValueError),
                    (dict(object_transforms=eye * np.nan, tri_transform=np.zeros(2, np.int32)), ValueError)):
        with pytest.raises(err, match="object_transforms|tri_transform"):
            floor_scene(words, **kw)
