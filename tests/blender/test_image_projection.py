"""The Image Texture's Box (with Blend), Sphere and Tube projections against
Cycles: three smooth spheres under a white world (each pixel its albedo),
each engine twice with independent seeds, 4x4 block means within the
measured noise (kajiya_test_util.block_z), Sidak-corrected."""

import math

import bscenes
from kajiya_test_util import assert_agree, render_to_array
from test_image_texture import _image
from test_passes import uv_sphere

RES, SPP, BLOCK = 64, 32, 4


def _material(bpy, image, projection, coords, blend=0.0):
    def build(nt):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image, tex.projection, tex.projection_blend = image, projection, blend
        nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs[coords], tex.inputs["Vector"])
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        return d
    return bscenes.node_material(bpy, build, f"{projection}{blend}")


def _scene(bpy, seed):
    """Box (Blend 0.4, Object coordinates, the sphere rotated and scaled so
    that its normal's object space shows), Sphere and Tube (Generated)."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    scene.kajiya.seed = scene.cycles.seed = seed
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, color=(1.0, 1.0, 1.0), strength=1.0)
    cam = bscenes.camera(bpy, scene, location=(0.0, -8.0, 0.0), rotation=(math.pi / 2, 0.0, 0.0))
    cam.data.type, cam.data.ortho_scale = 'ORTHO', 6.6
    image = _image(bpy, "Texels", "float")
    box = uv_sphere(bpy, scene, "Box", 1.0, (-2.2, 0, 0), _material(bpy, image, 'BOX', "Object", 0.4))
    box.rotation_euler, box.scale = (0.5, 0.3, 0.8), (1.0, 0.8, 1.1)
    uv_sphere(bpy, scene, "Sphere", 1.0, (0, 0, 0), _material(bpy, image, 'SPHERE', "Generated"))
    tube = uv_sphere(bpy, scene, "Tube", 1.0, (2.2, 0, 0), _material(bpy, image, 'TUBE', "Generated"))
    tube.rotation_euler = (0.4, 0.0, 0.3)
    return scene


def test_box_sphere_and_tube_projections_agree_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            _scene(bpy, seed)
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{engine}{seed}.exr"), engine)[..., :3]
    centre = images["CYCLES", 1][24:40]
    assert centre[centre < 0.999].std() > 0.1  # the texels show
    assert_agree(images, BLOCK, rel_floor=2e-3)


def test_projections_no_longer_warn(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    _scene(bpy, 1)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not [w for w in ex.warnings if "projection" in w], ex.warnings


def test_udim_tiles_are_named_in_the_warnings(bpy_kajiya):
    """A UDIM tile added without a fill has no pixels: named (magenta there,
    as Cycles' missing tile); tests/blender/test_udim.py renders tiles."""
    bpy = bpy_kajiya
    from addon import export
    _scene(bpy, 1)
    image = bpy.data.images.new("Tiles", 8, 8, tiled=True)
    image.tiles.new(1002)
    def build(nt):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = image
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        return d
    bpy.data.objects["Sphere"].data.materials[0] = bscenes.node_material(bpy, build, "Udim")
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert any("'Udim'" in w and "UDIM tile 1002 of image 'Tiles' without pixels" in w for w in ex.warnings), \
        ex.warnings
