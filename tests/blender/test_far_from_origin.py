"""The Cornell box far from the world's origin, its camera moved with it,
renders as the box at the origin: the export is relative to the camera
(export/__init__.py), so float32's precision is where the camera looks. In
world-space float32 the box at 1e5 is 8 mm coarse and the 2272 triangles of
its sphere degenerate at 1e6."""

import numpy as np
import pytest

from kajiya_test_util import block_z, render_to_array, sidak_z

RES, SPP, BLOCK = 64, 256, 8
OFFSETS = (1e5, 1e6)
# Sidak over both offsets' 8x8 blocks x 3 channels.
Z = sidak_z(0.01, len(OFFSETS) * (RES // BLOCK) ** 2 * 3)


def render_moved(bpy, blend, path, offset, seed):
    """Every object (camera included) moved by offset along x, y and z:
    integers, so float32 holds each moved location exactly and the moved
    box is the same box."""
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    for ob in scene.objects:
        ob.location = tuple(c + offset for c in ob.location)
    scene.render.resolution_x = scene.render.resolution_y = RES
    scene.kajiya.samples = SPP
    scene.kajiya.seed = seed
    return render_to_array(bpy, path, 'KAJIYA')


@pytest.fixture(scope="module")
def at_origin(bpy_kajiya, cornell_blend, tmp_path_factory):
    d = tmp_path_factory.mktemp("origin")
    return [render_moved(bpy_kajiya, cornell_blend, str(d / f"o{s}.exr"), 0.0, s) for s in (1, 2)]


@pytest.mark.parametrize("offset", OFFSETS)
def test_the_cornell_box_far_from_the_origin_renders_as_at_the_origin(bpy_kajiya, cornell_blend, tmp_path,
                                                                     at_origin, offset):
    far = [render_moved(bpy_kajiya, cornell_blend, str(tmp_path / f"f{s}.exr"), offset, s) for s in (3, 4)]
    for img in far:
        assert np.all(np.isfinite(img))
    z, mf, mo = block_z(far[0], far[1], at_origin[0], at_origin[1], BLOCK)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    rel = np.abs(mf - mo) / np.maximum(mo, 1e-6)
    assert np.abs(z).max() < Z, (
        f"offset {offset:g}: block {worst} {mf[worst]:.5f} against {mo[worst]:.5f} at the origin, "
        f"z = {z[worst]:.2f} (threshold {Z:.2f}); largest relative block difference {rel.max():.3f}")
