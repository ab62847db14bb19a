"""Motion blur: a cube translating across the frame (shutter 1 starting
at the frame) and a rotating one (shutter 1 centred on it), and a moving camera, against Cycles block by block; the
export samples the transforms at Cycles' steps and restores the frame."""

import math

import pytest

import bscenes
from kajiya_test_util import assert_agree, converge


def moving_cube(bpy, rotate=False, position='CENTER', shutter=0.5):
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, color=(0.8, 0.8, 0.8), strength=1.0)
    bscenes.camera(bpy, scene, location=(0, -6, 0), rotation=(math.pi / 2, 0, 0), lens=35.0)
    ob = bscenes.cube(bpy, scene, "Mover", bscenes.diffuse(bpy, (0.2, 0.5, 0.8)), size=1.0)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = shutter
    scene.render.motion_blur_position = position
    bpy.context.preferences.edit.keyframe_new_interpolation_type = 'LINEAR'
    for f, v in ((1, -1.0), (9, 1.0)):
        scene.frame_set(f)
        if rotate:
            ob.rotation_euler = (0, v * 6.0, 0)
            ob.keyframe_insert("rotation_euler")
        else:
            ob.location = (v * 4.0, 0, 0)
            ob.keyframe_insert("location")
    scene.frame_set(5)
    return scene


def test_translating_cube_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    moving_cube(bpy, position='START', shutter=1.0)
    images = converge(bpy, tmp_path, 32, 256, "motion")
    assert_agree(images, 2, 3 * 16 * 16)
    assert bpy.context.scene.frame_current == 5


def test_rotating_cube_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    moving_cube(bpy, rotate=True, shutter=1.0)
    images = converge(bpy, tmp_path, 32, 256, "motion_rot")
    assert_agree(images, 2, 3 * 16 * 16)


def test_shutter_curve_agrees_with_cycles(bpy_kajiya, tmp_path):
    """A Shutter Curve rising from 0 to 1: the exposure weighs the shutter's
    end, as Cycles' shutter_table does."""
    bpy = bpy_kajiya
    scene = moving_cube(bpy, position='START', shutter=1.0)
    mapping = scene.render.motion_blur_shutter_curve
    mapping.curves[0].points[0].location = (0.0, 0.0)
    mapping.update()
    images = converge(bpy, tmp_path, 32, 256, "motion_curve")
    assert_agree(images, 2, 3 * 16 * 16)


def test_moving_camera_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = moving_cube(bpy, shutter=1.0, position='END')
    ob = bpy.data.objects["Mover"]
    ob.animation_data_clear()
    ob.location = (0.0, 0.0, 0.0)
    cam = scene.camera
    for f, x in ((1, -2.0), (9, 2.0)):
        scene.frame_set(f)
        cam.location = (x, -6.0, 0.0)
        cam.keyframe_insert("location")
    scene.frame_set(5)
    images = converge(bpy, tmp_path, 32, 256, "motion_cam")
    assert_agree(images, 2, 3 * 16 * 16)


def test_export_restores_the_frame_and_stores_motion_only_when_moving(bpy_kajiya, tmp_path):
    from kajiya_test_util import render_to_array
    bpy = bpy_kajiya
    scene = moving_cube(bpy)
    scene.frame_set(5, subframe=0.25)
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.kajiya.samples = 1
    render_to_array(bpy, str(tmp_path / "f.exr"), "KAJIYA")
    assert scene.frame_current == 5 and abs(scene.frame_subframe - 0.25) < 1e-6


def test_unmodelled_motion_is_named(bpy_kajiya, tmp_path, capfd):
    """A moving light is warned (rendered at the frame's place, as Cycles
    does); shape keys that do not move over the shutter are no
    deformation, and not warned."""
    from kajiya_test_util import render_to_array
    bpy = bpy_kajiya
    scene = moving_cube(bpy)
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    scene.collection.objects.link(lamp)
    ob = bpy.data.objects["Mover"]
    ob.shape_key_add(name="Basis")
    ob.shape_key_add(name="Key")
    for f, x in ((1, -1.0), (9, 1.0)):
        scene.frame_set(f)
        lamp.location = (x, -2.0, 2.0)
        lamp.keyframe_insert("location")
    scene.frame_set(5)
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.kajiya.samples = 1
    render_to_array(bpy, str(tmp_path / "w.exr"), "KAJIYA")
    out = capfd.readouterr()
    text = out.out + out.err
    assert "Motion blur of lights" in text and "as Cycles renders it" in text and "'Lamp'" in text, text
    assert "Deformation motion blur" not in text, text


@pytest.mark.parametrize("axis", [0, 2])
def test_vector_pass_agrees_with_cycles(bpy_kajiya, tmp_path, axis):
    """Motion blur off, the Vector pass on: Cycles exports the previous and
    next frames' transforms for it and renders the frame unblurred. The
    cube moves across (x) or up (z, the film's y)."""
    import numpy as np
    from test_passes import render_pass
    bpy = bpy_kajiya
    scene = moving_cube(bpy)
    if axis == 2:
        ob = bpy.data.objects["Mover"]
        ob.animation_data_clear()
        for f, v in ((1, -1.0), (9, 1.0)):
            scene.frame_set(f)
            ob.location = (0.0, 0.0, v * 2.0)
            ob.keyframe_insert("location")
        scene.frame_set(5)
    scene.render.use_motion_blur = False
    scene.view_layers[0].use_pass_vector = True
    scene.render.resolution_x = scene.render.resolution_y = 32
    scene.kajiya.samples = scene.cycles.samples = 16
    k = render_pass(bpy, tmp_path, "Vector", "KAJIYA")[..., :3]
    c = render_pass(bpy, tmp_path, "Vector", "CYCLES")[..., :3]
    assert np.abs(c).max() > 1.0, "Cycles wrote no motion"
    # Where both saw only the cube (pixels on its edge mix it with the world's 0).
    ch = 0 if axis == 0 else 1
    inner = (np.abs(k[..., ch]) > 0.99 * np.abs(c).max()) & (np.abs(c[..., ch]) > 0.99 * np.abs(c).max())
    assert inner.sum() > 10
    np.testing.assert_allclose(k[inner], c[inner], atol=0.02)
    assert np.allclose(k[~inner & (np.abs(c).sum(-1) == 0)], 0.0)


def test_vector_pass_with_motion_blur_is_empty_as_cycles(bpy_kajiya, tmp_path):
    import numpy as np
    from test_passes import render_pass
    bpy = bpy_kajiya
    scene = moving_cube(bpy)
    scene.view_layers[0].use_pass_vector = True
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.kajiya.samples = scene.cycles.samples = 4
    assert np.abs(render_pass(bpy, tmp_path, "Vector", "CYCLES")).max() == 0.0
    assert np.abs(render_pass(bpy, tmp_path, "Vector", "KAJIYA")).max() == 0.0


def test_persistent_data_sees_edits_between_motion_blurred_renders(bpy_kajiya, tmp_path):
    """Stepping to the shutter's subframes re-evaluates the depsgraph: the
    export reads the edits since the last render before it does so."""
    import numpy as np
    from kajiya_test_util import render_to_array
    bpy = bpy_kajiya
    scene = moving_cube(bpy)
    scene.render.use_persistent_data = True
    scene.render.resolution_x = scene.render.resolution_y = 16
    scene.kajiya.samples = 16
    first = render_to_array(bpy, str(tmp_path / "a.exr"), "KAJIYA")
    mat = bpy.data.objects["Mover"].active_material
    bsdf = next(n for n in mat.node_tree.nodes if n.type == 'BSDF_DIFFUSE' or n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs[0].default_value = (1.0, 0.0, 0.0, 1.0)
    second = render_to_array(bpy, str(tmp_path / "b.exr"), "KAJIYA")
    scene.render.use_persistent_data = False
    fresh = render_to_array(bpy, str(tmp_path / "c.exr"), "KAJIYA")
    assert not np.array_equal(first, fresh)
    np.testing.assert_array_equal(second, fresh)


def test_only_what_moves_carries_motion(bpy_kajiya, tmp_path, monkeypatch):
    """Motion Blur on and nothing animated: the scene holds no motion
    arguments and the cube stays in the world mesh; animated, it becomes an
    instance with its 3 steps."""
    from addon.native import _core
    from kajiya_test_util import render_to_array
    bpy = bpy_kajiya
    seen = []
    real = _core.Scene

    def recording(*args, **kwargs):
        seen.append(kwargs)
        return real(*args, **kwargs)
    monkeypatch.setattr(_core, "Scene", recording)
    scene = moving_cube(bpy)
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.kajiya.samples = 1
    ob = bpy.data.objects["Mover"]
    render_to_array(bpy, str(tmp_path / "a.exr"), "KAJIYA")
    moved = seen[-1]
    assert len(moved["instance_motion_steps"]) == 1 and moved["instance_motion_steps"][0] == 3
    assert len(moved["instance_motion"]) == 3 * 12 and "camera_motion" not in moved
    ob.animation_data_clear()
    render_to_array(bpy, str(tmp_path / "b.exr"), "KAJIYA")
    still = seen[-1]
    assert not {"instance_motion_steps", "instance_motion", "camera_motion", "meshes"} & set(still)


def test_moving_light_is_rendered_at_the_frame_as_cycles(bpy_kajiya, tmp_path):
    """Cycles does not blur lights (its sync skips them at the motion steps):
    a point lamp sweeping over a floor during the shutter lights it from the
    frame's place in both."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.camera(bpy, scene, location=(0, 0, 6), rotation=(0, 0, 0), lens=35.0)
    bscenes.plane(bpy, scene, "Floor", 10, 0.0, bscenes.diffuse(bpy, (0.8, 0.8, 0.8)))
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    lamp.data.energy, lamp.data.shadow_soft_size = 200.0, 0.05
    scene.collection.objects.link(lamp)
    for f, x in ((4, -4.0), (6, 4.0)):
        lamp.location = (x, 0.0, 0.5)
        lamp.keyframe_insert("location", frame=f)
    scene.frame_set(5)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    images = converge(bpy, tmp_path, 32, 64, "motion_lamp")
    assert_agree(images, 2, 3 * 16 * 16)


def test_moving_emitter_agrees_with_cycles(bpy_kajiya, tmp_path):
    """An emissive cube crossing the view over a floor: blurred as Cycles
    blurs it, seen directly and in the light it casts (Kajiya's BSDF rays
    find an instance's emission, which its shadow rays do not sample)."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    bscenes.world(bpy, scene, color=(0.05, 0.05, 0.05), strength=1.0)
    bscenes.camera(bpy, scene, location=(0, -6, 0.5), rotation=(math.radians(80), 0, 0), lens=35.0)
    bscenes.plane(bpy, scene, "Floor", 12, -1.0, bscenes.diffuse(bpy, (0.8, 0.8, 0.8)))
    ob = bscenes.cube(bpy, scene, "Glow", bscenes.emission(bpy, 3.0), size=0.8)
    for f, x in ((4, -2.0), (6, 2.0)):
        ob.location = (x, 0.0, -0.4)
        ob.keyframe_insert("location", frame=f)
    scene.frame_set(5)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    images = converge(bpy, tmp_path, 32, 256, "motion_glow")
    assert_agree(images, 2, 3 * 16 * 16)
