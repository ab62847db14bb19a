"""What may vary over a volume beyond its density's procedural textures,
against Cycles: an Image Texture (of Generated coordinates) as a mesh
volume's density, and an anisotropy that varies over the volume (a
Gradient of Generated coordinates from -0.7 to 0.8 into Principled
Volume's Anisotropy and a Draine Volume Scatter's). Before, each kept its
default (the image's density a constant, the anisotropy its socket's value)
with a warning. Block means within the measured noise, Volume Bounces 0
and 2."""

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, converge
from test_volumes_cycles import point_light, principled_fog, volume_material


def stripes_image(bpy):
    """An 8 x 8 float image: stripes and a ramp, linear values 0.05 .. 3."""
    img = bpy.data.images.new("Stripes", 8, 8, float_buffer=True)
    img.colorspace_settings.name = 'Non-Color'
    y, x = np.mgrid[0:8, 0:8]
    v = np.where((x // 2) % 2 == 0, 0.05, 3.0) * (0.4 + 0.6 * y / 7.0)
    px = np.stack([v, v, v, np.ones_like(v)], -1).astype(np.float32)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def imaged(bpy):
    def build(nt):
        v = principled_fog(nt)
        tc = nt.nodes.new("ShaderNodeTexCoord")
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = stripes_image(bpy)
        tex.interpolation = 'Closest'
        nt.links.new(tc.outputs["Generated"], tex.inputs["Vector"])
        nt.links.new(tex.outputs["Color"], v.inputs["Density"])
        return v
    return build


def anisotropic(kind):
    def build(nt):
        tc = nt.nodes.new("ShaderNodeTexCoord")
        grad = nt.nodes.new("ShaderNodeTexGradient")
        nt.links.new(tc.outputs["Generated"], grad.inputs["Vector"])
        rng = nt.nodes.new("ShaderNodeMapRange")
        rng.inputs["To Min"].default_value, rng.inputs["To Max"].default_value = -0.7, 0.8
        nt.links.new(grad.outputs["Fac"], rng.inputs["Value"])
        if kind == "principled":
            v = principled_fog(nt)
        else:
            v = nt.nodes.new("ShaderNodeVolumeScatter")
            v.phase = 'DRAINE'
            v.inputs["Alpha"].default_value = 0.6
            v.inputs["Density"].default_value = 1.5
            v.inputs["Color"].default_value = (0.8, 0.7, 0.5, 1.0)
        nt.links.new(rng.outputs["Result"], v.inputs["Anisotropy"])
        return v
    return build


def varying_scene(bpy, case, bounces):
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.kajiya.volume_max_bounces = scene.cycles.volume_bounces = bounces
    bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.3)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6)))
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 1.6), rotation=(1.3, 0, 0), lens=30.0)
    point_light(bpy, scene, (0.0, 1.6, 1.4), 300.0)
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy, sun.angle = 2.0, 0.05
    ob = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(ob)
    ob.rotation_euler = (-0.6, 0.0, 0.0)
    build = imaged(bpy) if case == "image_density" else anisotropic(case.split("_")[0])
    box = bscenes.cube(bpy, scene, "Fog", volume_material(bpy, build, case), size=1.6)
    box.location, box.rotation_euler = (0.0, 0.0, 1.0), (0.0, 0.0, 0.4)
    return scene


CASES = ["image_density", "principled_anisotropy", "draine_anisotropy"]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("bounces", [0, 2])
def test_varying_volumes_agree_with_cycles(bpy_kajiya, tmp_path, case, bounces):
    bpy = bpy_kajiya
    varying_scene(bpy, case, bounces)
    from addon import export
    assert export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings == []
    images = converge(bpy, tmp_path, 32, 256, f"vary{case}{bounces}")
    assert_agree(images, 4, len(CASES) * 2 * 8 * 8)


def world_volume(bpy, scene, case):
    """The World's Volume: Volume Scatter whose density varies over the
    scene, a Noise Texture of the Position (patchy fog) or a height fog
    (density 0.5 (1 - z) above the floor, none past z = 1) of Generated
    coordinates, which a World volume reads as its position."""
    w = bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.4)
    nt = w.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputWorld")
    s = nt.nodes.new("ShaderNodeVolumeScatter")
    s.inputs["Anisotropy"].default_value = 0.3
    s.inputs["Color"].default_value = (0.9, 0.8, 0.7, 1.0)
    mul = nt.nodes.new("ShaderNodeMath")
    mul.operation = 'MULTIPLY'
    if case == "world_noise":
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        noise = nt.nodes.new("ShaderNodeTexNoise")
        noise.inputs["Scale"].default_value = 0.8
        nt.links.new(geo.outputs["Position"], noise.inputs["Vector"])
        nt.links.new(noise.outputs["Fac"], mul.inputs[0])
        mul.inputs[1].default_value = 0.35
    else:
        tc = nt.nodes.new("ShaderNodeTexCoord")
        sep = nt.nodes.new("ShaderNodeSeparateXYZ")
        nt.links.new(tc.outputs["Generated"], sep.inputs[0])
        rng = nt.nodes.new("ShaderNodeMapRange")  # clamped: 1 - z over [0, 1]
        rng.inputs["To Min"].default_value, rng.inputs["To Max"].default_value = 1.0, 0.0
        nt.links.new(sep.outputs["Z"], rng.inputs["Value"])
        nt.links.new(rng.outputs["Result"], mul.inputs[0])
        mul.inputs[1].default_value = 0.5
    nt.links.new(mul.outputs[0], s.inputs["Density"])
    nt.links.new(s.outputs[0], out.inputs["Volume"])


@pytest.mark.parametrize("case, bounces", [("world_noise", 0), ("world_noise", 2), ("world_height", 0),
                                           ("world_height", 2)])
def test_varying_world_volume_agrees_with_cycles(bpy_kajiya, tmp_path, case, bounces):
    """A World volume that varies, as Cycles (scene/volume.cpp: the World's
    volume octree over +-10000) tracks it: a grid fine over the scene and
    growing past it to that bound (volume.h). Before, its density was the
    socket's value everywhere, with a warning."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.kajiya.volume_max_bounces = scene.cycles.volume_bounces = bounces
    world_volume(bpy, scene, case)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6)))
    bscenes.cube(bpy, scene, "Block", bscenes.diffuse(bpy, (0.7, 0.3, 0.2)), size=1.0).location = (0.0, 0.5, 0.5)
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 1.6), rotation=(1.3, 0, 0), lens=30.0)
    point_light(bpy, scene, (0.8, -0.6, 1.8), 200.0)
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy, sun.angle = 2.0, 0.05
    ob = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(ob)
    ob.rotation_euler = (0.5, 0.3, 0.0)
    from addon import export
    assert export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings == []
    images = converge(bpy, tmp_path, 32, 128, f"world{case}{bounces}")
    assert_agree(images, 4, 4 * 8 * 8)
