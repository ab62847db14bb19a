"""The Cornell box far from the world's origin, its camera moved with it,
renders as the box at the origin: the export is relative to the camera
(export/__init__.py), so float32's precision is where the camera looks. In
world-space float32 the box at 1e5 is 8 mm coarse, and at 1e6 (6 cm) the
sphere's small triangles near its poles collapse to zero area."""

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


def test_the_viewport_far_from_the_origin_navigates_as_at_the_origin(bpy_kajiya):
    """The viewport's export takes the scene camera's position as its origin
    and its navigation derives scenes for other cameras (Scene.with_camera)
    in world space: a view moved away from the scene camera, 1e5 from the
    world's origin, sees what the same view sees at the origin (its camera
    row is float32 world space: a few mm off at 1e5, far below a pixel)."""
    bpy = bpy_kajiya
    import bscenes
    from addon.viewport import ViewCamera, ViewportRender
    w, h, block, spp = 24, 16, 4, 64
    images = {}
    for offset in (0.0, 1e5):
        for seed in (1, 2):
            scene = bscenes.empty(bpy, samples=spp)
            scene.render.resolution_x, scene.render.resolution_y = w, h
            scene.kajiya.preview_samples = spp
            scene.kajiya.seed = seed
            bscenes.camera(bpy, scene, location=(0, -6, 1))
            bscenes.world(bpy, scene, color=(0.3, 0.3, 0.35))
            bscenes.cube(bpy, scene, "A", material=bscenes.diffuse(bpy, (0.8, 0.3, 0.2), "MA")).location = (-1, 0, 0.5)
            bscenes.plane(bpy, scene, "Floor", 20, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "MF"))
            light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
            light.data.energy, light.data.shadow_soft_size = 300.0, 0.2
            light.location = (0, -2, 4)
            scene.collection.objects.link(light)
            for ob in scene.objects:
                ob.location = tuple(c + offset for c in ob.location)
            bpy.context.view_layer.update()
            view = ViewportRender(threads=2)
            try:
                dg = bpy.context.evaluated_depsgraph_get()
                m = np.linalg.inv(np.array(scene.camera.matrix_world))
                view.update(dg, ViewCamera('CAMERA', tuple(m.ravel()), zoom=1.0, camera=scene.camera.name), w, h)
                assert view.session.wait(timeout=120)
                m[0, 3] += 0.7  # the view moved sideways, and closer
                m[2, 3] += 1.5
                assert view.navigate(dg, ViewCamera('PERSP', tuple(m.ravel()), lens=40.0), w, h)
                assert view.session.wait(timeout=120)
                image, _, samples, done, error = view.session.state()
                assert error is None and done and samples == spp
                images[offset, seed] = image.copy()
            finally:
                view.stop()
    assert images[0.0, 1][..., :3].mean() > 0.05
    z, mf, mo = block_z(images[1e5, 1], images[1e5, 2], images[0.0, 1], images[0.0, 2], block)
    threshold = sidak_z(0.01, z.size)
    assert np.abs(z).max() < threshold, (float(np.abs(z).max()), threshold)
