"""Issue 18: the Light Path node in materials, as Cycles evaluates it: a
Mix Shader whose factor is Is Camera Ray, Is Shadow Ray or Ray Depth.
Closed forms on flat sheets under a sun (direct light only: no noise) and
a small scene against Cycles. Before, Light Path in a material was warned
and read 0."""

import math

import numpy as np

import bscenes
from bscenes import node_material
from kajiya_test_util import assert_agree, converge, render_to_array


def light_path_mix(bpy, output, a, b, name):
    """Mix Shader(a, b) with Light Path `output` as its factor; a and b
    build functions of bscenes.shader."""
    def build(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        nt.links.new(nt.nodes.new("ShaderNodeLightPath").outputs[output], mix.inputs["Fac"])
        nt.links.new(a(nt).outputs[0], mix.inputs[1])
        nt.links.new(b(nt).outputs[0], mix.inputs[2])
        return mix
    return node_material(bpy, build, name)


def diffuse(color):
    return bscenes.shader("ShaderNodeBsdfDiffuse", Color=(*color, 1.0))


def transparent():
    return bscenes.shader("ShaderNodeBsdfTransparent", Color=(1.0, 1.0, 1.0, 1.0))


def sun(bpy, scene, energy, rotation=(0.0, 0.0, 0.0)):
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy, light.angle = energy, 0.0
    obj = bpy.data.objects.new("Sun", light)
    scene.collection.objects.link(obj)
    obj.rotation_euler = rotation


def sheet_scene(bpy, camera_z, make_material):
    """A grey floor at z = 0 under a sheet at z = 1 (both far wider than
    the view) under a vertical sun of 2, direct light only, no world; the
    camera looks straight down from camera_z."""
    scene = bscenes.empty(bpy, res=8, samples=4)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    bscenes.plane(bpy, scene, "Sheet", 100.0, 1.0, make_material())
    bscenes.camera(bpy, scene, location=(0.3, -0.2, camera_z), rotation=(0, 0, 0))
    sun(bpy, scene, 2.0)
    return scene


def test_is_shadow_ray_sheet_casts_no_shadow(bpy_kajiya, tmp_path):
    """Mix(Diffuse, Transparent, Is Shadow Ray): the sun's shadow rays pass
    the sheet, so the floor below it is lit in full, 0.5 x 2 / pi; the
    camera sees the sheet diffuse, 0.8 x 2 / pi. Kajiya read Is Shadow Ray
    as 0: the floor was black."""
    bpy = bpy_kajiya
    for camera_z, albedo in ((0.5, 0.5), (2.0, 0.8)):
        sheet_scene(bpy, camera_z, lambda: light_path_mix(
            bpy, "Is Shadow Ray", diffuse((0.8, 0.8, 0.8)), transparent(), "ShadowLess"))
        img = render_to_array(bpy, str(tmp_path / f"k{camera_z}.exr"), "KAJIYA")
        expected = albedo * 2.0 / math.pi
        assert np.allclose(img[..., :3], expected, rtol=1e-3), (camera_z, img[..., :3].mean(), expected)


def test_is_camera_ray_swaps_the_shader_for_the_camera(bpy_kajiya, tmp_path):
    """Mix(red Diffuse, green Diffuse, Is Camera Ray) on a sheet in the sun:
    the camera sees it green, (0, 0.6, 0) x 2 / pi exactly."""
    bpy = bpy_kajiya
    sheet_scene(bpy, 2.0, lambda: light_path_mix(
        bpy, "Is Camera Ray", diffuse((0.6, 0.0, 0.0)), diffuse((0.0, 0.6, 0.0)), "Swap"))
    img = render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA")
    expected = np.array([0.0, 0.6, 0.0]) * 2.0 / math.pi
    assert np.allclose(img[..., :3], expected, rtol=1e-3, atol=1e-5), img[..., :3].mean(axis=(0, 1))


def test_light_path_materials_agree_with_cycles(bpy_kajiya, tmp_path):
    """A floor under a sun and a sky with three objects: a cube that is red
    to the camera and green to every other ray (Is Camera Ray: the floor
    gets green light from it), a card that casts no shadow (Is Shadow Ray
    into a Transparent BSDF) and a sphere that is a mirror at depth 0 and a
    blue diffuse past it (Ray Depth as the factor, which Cycles clamps).
    Block means within the measured noise of both engines."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=24, samples=16)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 3
    bscenes.world(bpy, scene, color=(0.2, 0.3, 0.5), strength=0.5)
    bscenes.plane(bpy, scene, "Floor", 8.0, 0.0, bscenes.diffuse(bpy, (0.8, 0.8, 0.8)))
    swap = light_path_mix(bpy, "Is Camera Ray", diffuse((0.1, 0.8, 0.1)), diffuse((0.8, 0.1, 0.1)), "Swap")
    cube = bscenes.cube(bpy, scene, "Cube", swap, size=0.8)
    cube.location = (-0.9, 0.3, 0.4)
    card = bscenes.plane(bpy, scene, "Card", 1.0, 0.9, light_path_mix(
        bpy, "Is Shadow Ray", diffuse((0.7, 0.7, 0.2)), transparent(), "ShadowLess"))
    card.location.x = 0.8
    mirror = bscenes.shader("ShaderNodeBsdfGlossy", Color=(0.9, 0.9, 0.9, 1.0), Roughness=0.0)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.4, location=(0.1, 0.9, 0.4), segments=24, ring_count=12)
    ball = bpy.context.active_object
    ball.data.materials.append(light_path_mix(bpy, "Ray Depth", mirror, diffuse((0.1, 0.2, 0.8)), "Depth"))
    bscenes.camera(bpy, scene, location=(0.0, -3.2, 3.0), rotation=(math.radians(45), 0, 0), lens=35.0)
    sun(bpy, scene, 3.0, (0.0, 0.7, 0.0))
    images = converge(bpy, tmp_path, 24, 64, "lp")
    assert_agree(images, 4, 36)


def test_light_path_export_flags_and_warnings(bpy_kajiya):
    """A material reading Light Path compiles without a warning and asks the
    core for the ray (SVM_FLAG_RAY), Ray Length too (test_light_path_depths),
    one that does not leaves it unset. An emission under a Light
    Path factor is the program's (SVM_HEADER_EMISSION)."""
    bpy = bpy_kajiya
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bscenes.empty(bpy)

    def compile_(mat):
        return shader_graph.compile_material(mat, K.LOBE_PHONG, materials.TextureRegistry())

    flags_at = 3 + 2 * shader_graph.MAX_LOBES + 1  # svm.h's SVM_HEADER_FLAGS
    _, problems, program = compile_(light_path_mix(bpy, "Is Shadow Ray", diffuse((0.8, 0.8, 0.8)), transparent(), "S"))
    assert not problems and program.words is not None, problems
    assert program.words[flags_at] & shader_graph.FLAG_RAY

    _, problems, program = compile_(light_path_mix(bpy, "Ray Length", diffuse((0.8, 0.8, 0.8)), transparent(), "L"))
    assert not problems and program.words[flags_at] & shader_graph.FLAG_RAY, problems
    emit = bscenes.shader("ShaderNodeEmission", Strength=2.0)
    _, problems, program = compile_(light_path_mix(bpy, "Is Camera Ray", emit, diffuse((0.5, 0.5, 0.5)), "E"))
    assert not problems, problems
    assert program.words[K.SVM_HEADER_EMISSION] >= 0 and program.words[flags_at] & shader_graph.FLAG_RAY

    def textured(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(nt.nodes.new("ShaderNodeNewGeometry").outputs["Normal"], d.inputs["Color"])
        return d
    _, problems, program = compile_(node_material(bpy, textured, "T"))
    assert not problems and program.words is not None and not program.words[flags_at] & shader_graph.FLAG_RAY


def test_a_ray_through_glass_is_glossy(bpy_kajiya, tmp_path):
    """Mix(red Diffuse, green Diffuse, Is Glossy Ray) seen through a glass
    pane: the refracted ray is a glossy one (Cycles sets PATH_RAY_GLOSSY
    with PATH_RAY_TRANSMIT), so the sheet is green with no red at all, in
    both engines. Kajiya read Is Glossy Ray 0 after a transmission: red."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=8, samples=8)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Sheet", 100.0, 0.0, light_path_mix(
        bpy, "Is Glossy Ray", diffuse((0.6, 0.0, 0.0)), diffuse((0.0, 0.6, 0.0)), "Glossy"))
    glass = bscenes.shader("ShaderNodeBsdfGlass", Roughness=0.0, IOR=1.5)
    bscenes.plane(bpy, scene, "Pane", 100.0, 1.5, node_material(bpy, glass, "Glass"))
    bscenes.camera(bpy, scene, location=(0.3, -0.2, 2.0), rotation=(0, 0, 0))
    lamp = bpy.data.lights.new("Lamp", "POINT")
    lamp.energy, lamp.shadow_soft_size = 50.0, 0.0
    obj = bpy.data.objects.new("Lamp", lamp)
    scene.collection.objects.link(obj)
    obj.location = (0.3, -0.2, 1.0)
    for engine in ("KAJIYA", "CYCLES"):
        img = render_to_array(bpy, str(tmp_path / f"{engine}.exr"), engine)
        assert np.all(img[..., 0] == 0.0) and img[..., 1].min() > 0.0, (engine, img[..., :3].mean(axis=(0, 1)))
