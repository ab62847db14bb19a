"""Issue 18: the Light Path node's Ray Length and per-kind depths (Diffuse,
Glossy, Transmission, Transparent Depth) in materials, as Cycles counts
them (svm/light_path.h, path_state_next): a shading point sees the path's
bounces of each kind so far, a light sample or shadow ray those of the
vertex it leaves (a shadow ray's surfaces one more transparent bounce each),
and Ray Length is the distance along the ray that hit the point (a camera
ray's from the near clip, past transparent surfaces still from its
origin). Before, they read 0 with a warning. Each scene is compared with
Cycles block by block."""

import math

import numpy as np

import bscenes
from bscenes import node_material
from kajiya_test_util import assert_agree, converge, render_to_array


def bounces(scene, n):
    scene.kajiya.max_bounces = n
    c = scene.cycles
    c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = n


def driven(output, build_shader, scale=1.0):
    """A material whose shader, built by build_shader(nt, value), takes the
    Light Path `output` times scale as its value."""
    def build(nt):
        m = nt.nodes.new("ShaderNodeMath")
        m.operation = 'MULTIPLY'
        nt.links.new(nt.nodes.new("ShaderNodeLightPath").outputs[output], m.inputs[0])
        m.inputs[1].default_value = scale
        return build_shader(nt, m.outputs[0])
    return build


def emission_of(color):
    """Emission of `color` whose Strength is the value."""
    def shader(nt, value):
        e = nt.nodes.new("ShaderNodeEmission")
        e.inputs["Color"].default_value = (*color, 1.0)
        nt.links.new(value, e.inputs["Strength"])
        return e
    return shader


def diffuse_ramp(a, b):
    """A Diffuse whose colour mixes a to b by the value (clamped)."""
    def shader(nt, value):
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type, mix.clamp_factor = 'RGBA', True
        nt.links.new(value, mix.inputs["Factor"])
        mix.inputs["A"].default_value, mix.inputs["B"].default_value = (*a, 1.0), (*b, 1.0)
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(mix.outputs["Result"], d.inputs["Color"])
        return d
    return shader


def plus_diffuse(shader, color):
    """shader(nt, value) added to a Diffuse of `color`."""
    def both(nt, value):
        add = nt.nodes.new("ShaderNodeAddShader")
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (*color, 1.0)
        nt.links.new(shader(nt, value).outputs[0], add.inputs[0])
        nt.links.new(d.outputs[0], add.inputs[1])
        return add
    return both


def sun(bpy, scene, energy, rotation):
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy, light.angle = energy, 0.0
    obj = bpy.data.objects.new("Sun", light)
    scene.collection.objects.link(obj)
    obj.rotation_euler = rotation


# An emission driven by a depth the two techniques see differently (a light
# sample the vertex's, a BSDF ray's hit one more bounce) has no engine-free
# expectation: it is its MIS weights'. So the emitters below are driven by a
# count both see alike (Transmission Depth, past delta bounces only) or seen
# by camera rays alone, and Diffuse, Glossy and Transparent Depth drive the
# colours and transparency that every ray reads at the same hit.

def test_diffuse_and_glossy_depth_and_ray_length_agree_with_cycles(bpy_kajiya, tmp_path):
    """A diffuse room: a box that is white at Diffuse Depth 0 and red past a
    diffuse bounce (so it lights the room red), over a floor that turns
    from grey to red by Ray Length (a fog-like falloff), a mirror sphere
    and a cube that is green at Glossy Depth 0 and blue in the mirror."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=24, samples=16)
    bounces(scene, 3)
    bscenes.world(bpy, scene, color=(0.3, 0.3, 0.35), strength=0.4)
    floor = node_material(bpy, driven("Ray Length", diffuse_ramp((0.6, 0.6, 0.6), (0.6, 0.1, 0.05)), 0.2), "Fog")
    bscenes.plane(bpy, scene, "Floor", 10.0, 0.0, floor)
    wall = bscenes.plane(bpy, scene, "Wall", 10.0, 0.0, bscenes.diffuse(bpy, (0.7, 0.7, 0.7), "Wall"))
    wall.rotation_euler.x, wall.location.y = math.radians(90), 2.0
    red = node_material(bpy, driven("Diffuse Depth", diffuse_ramp((0.9, 0.9, 0.9), (0.9, 0.05, 0.05))), "Red")
    box = bscenes.cube(bpy, scene, "Red", red, size=0.7)
    box.location = (-0.9, 0.6, 0.35)
    tint = node_material(bpy, driven("Glossy Depth", diffuse_ramp((0.1, 0.7, 0.1), (0.1, 0.1, 0.8))), "Tint")
    cube = bscenes.cube(bpy, scene, "Tint", tint, size=0.6)
    cube.location = (0.9, -0.2, 0.3)
    mirror = node_material(bpy, bscenes.shader("ShaderNodeBsdfGlossy", Color=(0.9, 0.9, 0.9, 1.0), Roughness=0.0),
                           "Mirror")
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.45, location=(0.2, 0.8, 0.45), segments=24, ring_count=12)
    bpy.context.active_object.data.materials.append(mirror)
    bscenes.camera(bpy, scene, location=(0.0, -3.5, 2.4), rotation=(math.radians(62), 0, 0), lens=30.0)
    sun(bpy, scene, 2.0, (0.5, 0.4, 0.0))
    images = converge(bpy, tmp_path, 24, 64, "room")
    assert_agree(images, 4, label="room")


def transparent_by_depth(nt, value):
    """A Transparent BSDF of colour 0.95 - 0.25 value."""
    inv = nt.nodes.new("ShaderNodeMath")
    inv.operation = 'MULTIPLY_ADD'
    nt.links.new(value, inv.inputs[0])
    inv.inputs[1].default_value, inv.inputs[2].default_value = -0.25, 0.95
    rgb = nt.nodes.new("ShaderNodeCombineColor")
    for k in range(3):
        nt.links.new(inv.outputs[0], rgb.inputs[k])
    t = nt.nodes.new("ShaderNodeBsdfTransparent")
    nt.links.new(rgb.outputs[0], t.inputs["Color"])
    return t


def sheet_stack(bpy, scene, material, y0=-0.2):
    for k in range(3):
        s = bscenes.plane(bpy, scene, f"Sheet{k}", 0.9, 0.0, material)
        s.rotation_euler.x, s.location = math.radians(90), (0.7, y0 + 0.25 * k, 0.7)


def test_transmission_and_transparent_depth_agree_with_cycles(bpy_kajiya, tmp_path):
    """A card that glows by its Transmission Depth seen through a glass slab
    (two transmissions) and lighting the floor (none); a stack of three
    transparent sheets whose transparency falls with Transparent Depth,
    on camera rays and on the sun's shadow rays, which count each sheet
    they cross."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=24, samples=16)
    bounces(scene, 6)
    scene.cycles.transparent_max_bounces = scene.kajiya.transparent_max_bounces = 8
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 10.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6), "Floor"))
    card = bscenes.plane(bpy, scene, "Card", 1.0, 0.0,
                         node_material(bpy, driven("Transmission Depth", plus_diffuse(
                             emission_of((0.3, 1.0, 0.5)), (0.5, 0.5, 0.5)), 0.5), "Card"))
    card.rotation_euler.x, card.location = math.radians(90), (-0.8, 1.0, 0.6)
    slab = bscenes.cube(bpy, scene, "Slab", node_material(bpy, bscenes.shader(
        "ShaderNodeBsdfGlass", Roughness=0.0, IOR=1.45), "Glass"), size=1.0)
    slab.scale, slab.location = (0.7, 0.1, 0.5), (-0.8, 0.2, 0.6)
    sheet_stack(bpy, scene, node_material(bpy, driven("Transparent Depth", transparent_by_depth), "Sheets"))
    bscenes.camera(bpy, scene, location=(0.0, -3.2, 1.6), rotation=(math.radians(72), 0, 0), lens=32.0)
    sun(bpy, scene, 3.0, (math.radians(-40), 0.0, 0.0))
    images = converge(bpy, tmp_path, 24, 64, "stack")
    assert_agree(images, 4, label="stack")


def test_transparent_depth_emission_seen_by_the_camera_agrees_with_cycles(bpy_kajiya, tmp_path):
    """Three sheets that pass 0.95 - 0.25 depth and glow 0.3 depth, over a
    backdrop glowing 0.4 of its Transparent Depth (3 behind the stack, 0
    beside it), seen by camera rays alone (nothing else in the scene)."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=16, samples=16)
    bounces(scene, 2)
    scene.cycles.transparent_max_bounces = scene.kajiya.transparent_max_bounces = 8
    bscenes.world(bpy, scene, strength=0.0)

    def sheet(nt, value):
        e = emission_of((0.9, 0.4, 0.9))(nt, value)
        scale = nt.nodes.new("ShaderNodeMath")
        scale.operation = 'MULTIPLY'
        nt.links.new(value, scale.inputs[0])
        scale.inputs[1].default_value = 0.3
        nt.links.new(scale.outputs[0], e.inputs["Strength"])
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(transparent_by_depth(nt, value).outputs[0], add.inputs[0])
        nt.links.new(e.outputs[0], add.inputs[1])
        return add
    sheet_stack(bpy, scene, node_material(bpy, driven("Transparent Depth", sheet), "Sheets"))
    back = bscenes.plane(bpy, scene, "Back", 3.0, 0.0, node_material(bpy, driven(
        "Transparent Depth", emission_of((1.0, 1.0, 1.0)), 0.4), "Back"))
    back.rotation_euler.x, back.location = math.radians(90), (0.7, 1.2, 0.7)
    bscenes.camera(bpy, scene, location=(0.7, -3.0, 0.7), rotation=(math.radians(90), 0, 0), lens=50.0)
    images = converge(bpy, tmp_path, 16, 64, "glow")
    assert_agree(images, 4, label="glow")
    # The middle sees through all three sheets, whose pixels share one
    # expectation: the sheets' red 0.9 x 0.3 depth and the backdrop's 1.2,
    # each past the transparency of the sheets in front.
    middle = np.concatenate([images["KAJIYA", k][6:10, 6:10, 0].ravel() for k in (1, 2)])
    expected = 0.9 * 0.3 * (1 * 0.95 + 2 * 0.95 * 0.7) + 0.4 * 3 * 0.95 * 0.7 * 0.45
    z = (middle.mean() - expected) / (middle.std(ddof=1) / math.sqrt(middle.size))
    assert abs(z) < 4.0, (middle.mean(), expected, z)


def test_ray_length_of_a_camera_ray_is_measured_from_the_near_clip(bpy_kajiya, tmp_path):
    """An emissive floor of Strength = Ray Length seen straight down from
    z = 3 by a camera whose near clip is 0.5: every pixel of an
    orthographic view reads 2.5, seen through a transparent sheet too (the
    ray keeps its origin)."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=8, samples=2)
    bounces(scene, 0)
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, node_material(bpy, driven("Ray Length", emission_of((1, 1, 1))),
                                                                  "Far"))
    cam = bscenes.top_ortho_camera(bpy, scene, 2.0)
    cam.location.z, cam.data.clip_start = 3.0, 0.5
    for engine in ("KAJIYA", "CYCLES"):
        img = render_to_array(bpy, str(tmp_path / f"{engine}.exr"), engine)
        assert np.allclose(img[..., :3], 2.5, rtol=1e-4), (engine, img[..., :3].mean())
    bscenes.plane(bpy, scene, "Sheet", 100.0, 1.0, node_material(bpy, bscenes.shader(
        "ShaderNodeBsdfTransparent", Color=(0.5, 0.5, 0.5, 1.0)), "Sheet"))
    for engine in ("KAJIYA", "CYCLES"):
        img = render_to_array(bpy, str(tmp_path / f"{engine}s.exr"), engine)
        assert np.allclose(img[..., :3], 1.25, rtol=1e-4), (engine, img[..., :3].mean())


def test_depth_outputs_compile_without_a_warning(bpy_kajiya):
    """Each of the five outputs compiles into the program, asks the core
    for the ray (SVM_FLAG_RAY) and warns of nothing."""
    bpy = bpy_kajiya
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bscenes.empty(bpy)
    flags_at = 3 + 2 * shader_graph.MAX_LOBES + 1  # svm.h's SVM_HEADER_FLAGS
    for output in ("Ray Length", "Diffuse Depth", "Glossy Depth", "Transmission Depth", "Transparent Depth"):
        mat = node_material(bpy, driven(output, diffuse_ramp((0, 0, 0), (1, 1, 1))), output)
        _, problems, program = shader_graph.compile_material(mat, K.LOBE_PHONG, materials.TextureRegistry())
        assert not problems and program.words is not None, (output, problems)
        assert program.words[flags_at] & shader_graph.FLAG_RAY, output
