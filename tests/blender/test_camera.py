"""Orthographic cameras and depth of field against Cycles, on the thesis's
Cornell box."""

import pytest

from kajiya_test_util import assert_agree, converge


@pytest.mark.parametrize("setup", ["orthographic", "depth_of_field"])
def test_camera_models_agree_with_cycles(bpy_kajiya, cornell_blend, tmp_path, setup):
    bpy = bpy_kajiya
    bpy.ops.wm.open_mainfile(filepath=cornell_blend)
    scene = bpy.context.scene
    cam = scene.camera.data
    if setup == "orthographic":
        cam.type = 'ORTHO'
        cam.ortho_scale = 5.0
        cam.shift_x = 0.05
    else:
        # f/0.25 at a 20.8 mm lens: a 42 mm wide lens, the walls far out of
        # focus, the sphere (7.5 m away) in it; hexagonal bokeh.
        cam.dof.use_dof = True
        cam.dof.aperture_fstop = 0.25
        cam.dof.aperture_blades = 6
        cam.dof.aperture_rotation = 0.3
        cam.dof.focus_object = bpy.data.objects["Sphere"]
    images = converge(bpy, tmp_path, 48, 512, setup)
    assert_agree(images, 8, 2 * 36 * 3)
