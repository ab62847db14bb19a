"""Homogeneous volumes against Cycles (export/volumes.py, core volume.c):
a fog box (Principled Volume on the Volume output, Surface unlinked) lit
by a point light above a floor; a glowing absorbing box (Emission and
Volume Absorption added) in front of a lamp; a glass cube filled with
Volume Absorption (coloured glass, the volume entered by refraction); world fog (Volume Scatter
with Volume Absorption on the World's Volume output) around a lit floor.
Block means within the measured noise, Volume bounces 0 (Cycles' default)
and 2. Before volumes were modelled the fog box rendered as a black box
and world fog was dropped with a warning."""

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, converge


def volume_material(bpy, build, name="Fog", surface=None):
    """A material whose Volume is the shader node build(node_tree) returns,
    its Surface unlinked unless given."""
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(build(nt).outputs[0], out.inputs["Volume"])
    if surface is not None:
        nt.links.new(surface(nt).outputs[0], out.inputs["Surface"])
    return mat


def principled_fog(nt):
    v = nt.nodes.new("ShaderNodeVolumePrincipled")
    v.inputs["Density"].default_value = 1.5
    v.inputs["Color"].default_value = (0.9, 0.6, 0.3, 1.0)
    v.inputs["Absorption Color"].default_value = (0.5, 0.7, 0.9, 1.0)
    v.inputs["Anisotropy"].default_value = 0.4
    return v


def glow(nt):
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (1.0, 0.4, 0.1, 1.0)
    e.inputs["Strength"].default_value = 0.6
    a = nt.nodes.new("ShaderNodeVolumeAbsorption")
    a.inputs["Color"].default_value = (0.2, 0.5, 0.8, 1.0)
    a.inputs["Density"].default_value = 2.0
    add = nt.nodes.new("ShaderNodeAddShader")
    nt.links.new(e.outputs[0], add.inputs[0])
    nt.links.new(a.outputs[0], add.inputs[1])
    return add


def absorption(nt):
    a = nt.nodes.new("ShaderNodeVolumeAbsorption")
    a.inputs["Color"].default_value = (0.9, 0.5, 0.2, 1.0)
    a.inputs["Density"].default_value = 1.0
    return a


def glass(nt):
    g = nt.nodes.new("ShaderNodeBsdfGlass")
    g.inputs["Roughness"].default_value = 0.0
    g.inputs["IOR"].default_value = 1.45
    return g


def world_fog(bpy, scene):
    w = bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.5)
    nt = w.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputWorld")
    s = nt.nodes.new("ShaderNodeVolumeScatter")
    s.inputs["Density"].default_value = 0.15
    s.inputs["Anisotropy"].default_value = 0.5
    a = nt.nodes.new("ShaderNodeVolumeAbsorption")
    a.inputs["Density"].default_value = 0.05
    add = nt.nodes.new("ShaderNodeAddShader")
    nt.links.new(s.outputs[0], add.inputs[0])
    nt.links.new(a.outputs[0], add.inputs[1])
    nt.links.new(add.outputs[0], out.inputs["Volume"])


def point_light(bpy, scene, location, energy):
    light = bpy.data.lights.new("Lamp", 'POINT')
    light.energy, light.shadow_soft_size = energy, 0.1
    ob = bpy.data.objects.new("Lamp", light)
    scene.collection.objects.link(ob)
    ob.location = location


@pytest.mark.parametrize("case", ["fog_box", "glow_box", "glass_absorb", "world_fog", "world_fog_spot_area"])
@pytest.mark.parametrize("bounces", [0, 2])
def test_volumes_agree_with_cycles(bpy_kajiya, tmp_path, case, bounces):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.kajiya.volume_max_bounces = scene.cycles.volume_bounces = bounces
    bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.3)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6)))
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 2.0), rotation=(1.1, 0, 0), lens=30.0)
    if case == "world_fog_spot_area":
        spot = bpy.data.lights.new("Spot", 'SPOT')
        spot.energy, spot.shadow_soft_size, spot.spot_size, spot.spot_blend = 400.0, 0.05, 0.8, 0.3
        area = bpy.data.lights.new("Panel", 'AREA')
        area.energy, area.size = 150.0, 0.8
        for light, loc, rot in ((spot, (-0.8, -0.6, 2.5), (0.3, -0.2, 0.0)), (area, (1.0, 0.5, 2.2), (0.0, 0.4, 0.0))):
            ob = bpy.data.objects.new(light.name, light)
            scene.collection.objects.link(ob)
            ob.location, ob.rotation_euler = loc, rot
    else:
        point_light(bpy, scene, (0.5, -0.5, 3.0), 300.0)
    if case == "fog_box":
        box = bscenes.cube(bpy, scene, "FogBox", volume_material(bpy, principled_fog), size=1.6)
        box.location = (0.0, 0.0, 1.0)
    elif case == "glow_box":
        box = bscenes.cube(bpy, scene, "GlowBox", volume_material(bpy, glow), size=1.4)
        box.location = (0.2, 0.3, 0.9)
    elif case == "glass_absorb":
        box = bscenes.cube(bpy, scene, "Glass", volume_material(bpy, absorption, "Tinted", surface=glass), size=1.2)
        box.location, box.rotation_euler = (0.0, 0.0, 0.8), (0.3, 0.2, 0.5)
    else:
        world_fog(bpy, scene)
        bscenes.cube(bpy, scene, "Block", bscenes.diffuse(bpy, (0.7, 0.3, 0.2)), size=1.0).location = (0.0, 0.5, 0.5)
    images = converge(bpy, tmp_path, 32, 256, f"vol{case}{bounces}")
    assert_agree(images, 4, 10 * 3 * 8 * 8)


def cloud(nt, position=False):
    """A Principled Volume whose density is a Noise Texture of Object
    coordinates (or the world Position) through a Color Ramp, times 4 (a cloud)."""
    v = principled_fog(nt)
    tc = nt.nodes.new("ShaderNodeNewGeometry" if position else "ShaderNodeTexCoord")
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 2.5
    noise.inputs["Detail"].default_value = 3.0
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[1].position = 0.4, 0.65
    mul = nt.nodes.new("ShaderNodeMath")
    mul.operation = 'MULTIPLY'
    mul.inputs[1].default_value = 4.0
    nt.links.new(tc.outputs["Position" if position else "Object"], noise.inputs["Vector"])
    nt.links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], mul.inputs[0])
    nt.links.new(mul.outputs[0], v.inputs["Density"])
    return v


def smoke(nt):
    """Volume Scatter and Absorption whose density is a spherical Gradient
    of Generated coordinates (centred by a Mapping), its colour a Color Ramp
    of it; plus Emission whose strength is the gradient's."""
    tc = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Location"].default_value = (-0.5, -0.5, -0.5)
    mapping.inputs["Scale"].default_value = (2.0, 2.0, 2.0)
    grad = nt.nodes.new("ShaderNodeTexGradient")
    grad.gradient_type = 'SPHERICAL'
    nt.links.new(tc.outputs["Generated"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs[0], grad.inputs["Vector"])
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.2, 0.5, 0.9, 1.0)
    ramp.color_ramp.elements[1].color = (0.9, 0.8, 0.3, 1.0)
    nt.links.new(grad.outputs["Fac"], ramp.inputs["Fac"])
    dens = nt.nodes.new("ShaderNodeMath")
    dens.operation = 'MULTIPLY'
    dens.inputs[1].default_value = 5.0
    nt.links.new(grad.outputs["Fac"], dens.inputs[0])
    s = nt.nodes.new("ShaderNodeVolumeScatter")
    s.inputs["Anisotropy"].default_value = -0.3
    nt.links.new(ramp.outputs["Color"], s.inputs["Color"])
    nt.links.new(dens.outputs[0], s.inputs["Density"])
    a = nt.nodes.new("ShaderNodeVolumeAbsorption")
    a.inputs["Color"].default_value = (0.6, 0.6, 0.6, 1.0)
    nt.links.new(dens.outputs[0], a.inputs["Density"])
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (1.0, 0.3, 0.1, 1.0)
    nt.links.new(grad.outputs["Fac"], e.inputs["Strength"])
    add = nt.nodes.new("ShaderNodeAddShader")
    add2 = nt.nodes.new("ShaderNodeAddShader")
    nt.links.new(s.outputs[0], add.inputs[0])
    nt.links.new(a.outputs[0], add.inputs[1])
    nt.links.new(add.outputs[0], add2.inputs[0])
    nt.links.new(e.outputs[0], add2.inputs[1])
    return add2


@pytest.mark.parametrize("case", ["cloud", "smoke", "cloud_point", "cloud_position"])
@pytest.mark.parametrize("bounces", [0, 2])
def test_heterogeneous_volumes_agree_with_cycles(bpy_kajiya, tmp_path, case, bounces):
    """A cloud cube (Noise density of Object coordinates, or of the world Position) and a smoke ball in
    a cube (Gradient density, colour and emission, Generated coordinates),
    rotated and scaled, under a sun (the cloud also under a point light,
    which tracked segments reach by light sampling alone): Kajiya's
    null-collision tracking against Cycles' (kernel/integrator/
    shade_volume.h, unbiased: no step size)."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.kajiya.volume_max_bounces = scene.cycles.volume_bounces = bounces
    bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.3)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6)))
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 2.0), rotation=(1.1, 0, 0), lens=30.0)
    if case == "cloud_point":
        point_light(bpy, scene, (0.6, -0.4, 2.2), 200.0)
    else:
        sun = bpy.data.lights.new("Sun", 'SUN')
        sun.energy, sun.angle = 3.0, 0.05
        ob = bpy.data.objects.new("Sun", sun)
        scene.collection.objects.link(ob)
        ob.rotation_euler = (0.5, 0.3, 0.0)
    build = {"smoke": smoke, "cloud_position": lambda nt: cloud(nt, position=True)}.get(case, cloud)
    box = bscenes.cube(bpy, scene, "Cloud", volume_material(bpy, build, case), size=1.6)
    box.location, box.rotation_euler, box.scale = (0.1, 0.2, 1.0), (0.2, 0.1, 0.6), (1.2, 1.0, 0.9)
    from addon import export
    assert export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings == []
    images = converge(bpy, tmp_path, 32, 256, f"het{case}{bounces}")
    assert_agree(images, 4, 4 * 4 * 8 * 8)


def test_what_heterogeneous_volumes_do_not_model_is_named(bpy_kajiya):
    """A Fournier-Forand Backscatter that varies keeps its default, named
    in its material's one warning, and so does an Image Texture into a World
    volume's density; a varying density of a mesh's volume, an Image
    Texture's included, is not named."""
    from addon import export
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 2.0), rotation=(1.1, 0, 0), lens=30.0)

    def imaged(nt):
        v = principled_fog(nt)
        img = nt.nodes.new("ShaderNodeTexImage")
        img.image = bpy.data.images.new("Smoke", 4, 4)
        nt.links.new(img.outputs["Color"], v.inputs["Density"])
        return v
    def forand(nt):
        s = nt.nodes.new("ShaderNodeVolumeScatter")
        s.phase = 'FOURNIER_FORAND'
        noise = nt.nodes.new("ShaderNodeTexNoise")
        nt.links.new(noise.outputs["Fac"], s.inputs["Backscatter"])
        return s
    bscenes.cube(bpy, scene, "Imaged", volume_material(bpy, imaged, "Imaged"), size=1.0)
    bscenes.cube(bpy, scene, "Forand", volume_material(bpy, forand, "Forand"), size=1.0).location = (-2, 0, 0)
    bscenes.cube(bpy, scene, "Cloud", volume_material(bpy, cloud, "Cloudy"), size=1.0).location = (2, 0, 0)
    w = bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.3)
    nt = w.node_tree
    out = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputWorld")
    s = nt.nodes.new("ShaderNodeVolumeScatter")
    img = nt.nodes.new("ShaderNodeTexImage")
    img.image = bpy.data.images.new("Haze", 4, 4)
    nt.links.new(img.outputs["Color"], s.inputs["Density"])
    nt.links.new(s.outputs[0], out.inputs["Volume"])
    warnings = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings
    assert not any("Imaged" in m for m in warnings), warnings
    forand_w = [m for m in warnings if "'Forand'" in m]
    assert len(forand_w) == 1 and "Backscatter varies" in forand_w[0], warnings
    world_w = [m for m in warnings if "World" in m]
    assert len(world_w) == 1 and "Image Textures in a World volume" in world_w[0], warnings
    assert not any("Cloudy" in m for m in warnings), warnings


@pytest.mark.parametrize("case", ["fog_box", "cloud"])
def test_light_passes_sum_to_combined_with_volumes_beside(bpy_kajiya, case):
    """A floor seen from above, a fog box (homogeneous or a cloud) beside it
    out of view, a sun and a glowing box: the fog's scattered light and its
    emission reach the floor after its first bounce, so they are in Diffuse
    Indirect and Direct, and Combined stays the sum of the light passes."""
    from test_light_passes import ALL_LIGHT, LIGHT, core_render
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = 4
    scene.kajiya.volume_max_bounces = 2
    bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.3)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6)))
    bscenes.camera(bpy, scene, location=(0.0, 0.0, 1.5), rotation=(0.0, 0, 0), lens=60.0)
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy = 3.0
    ob = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(ob)
    ob.rotation_euler = (0.5, 0.3, 0.0)
    build = principled_fog if case == "fog_box" else cloud
    bscenes.cube(bpy, scene, "Fog", volume_material(bpy, build, case), size=1.6).location = (2.2, 0.0, 1.0)
    bscenes.cube(bpy, scene, "Glow", volume_material(bpy, glow, "Glow"), size=1.0).location = (-2.0, 0.5, 0.8)
    _, rgba, p = core_render(bpy, ALL_LIGHT, 16, 16)
    total = p["Emission"] + p["Environment"]
    for k in LIGHT:
        total = total + (p[f"{k} Direct"] + p[f"{k} Indirect"]) * p[f"{k} Color"]
    np.testing.assert_allclose(total, rgba[..., :3], rtol=1e-4, atol=1e-5)
    assert p["Diffuse Indirect"].max() > 0.0
    # Cycles' Volume Direct and Indirect passes are not written: named.
    from addon import export
    bpy.context.view_layer.cycles.use_pass_volume_direct = True
    warnings = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings
    assert any("passes not written yet" in m and "Volume Direct" in m for m in warnings), warnings
