"""Shading normals from the node graph: a tangent-space Normal Map, a Bump
and the Material Output's Displacement (as bump) on a Lambert plane under
a sun, against their closed forms and against Cycles; tangents exported
only where a program reads them."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, converge, render_to_array

ALBEDO = 0.8
SUN = 3.0
# The sun's direction toward it: tilted toward +x and -y, so that a normal
# tilted along x (or y) changes the cosine.
SUN_DIR = np.array([0.45, -0.3, 1.0]) / np.linalg.norm([0.45, -0.3, 1.0])


def sun_plane_scene(bpy, surface, res=16, samples=4, displacement=None):
    """A 4 m plane at z = 0 whose material is surface(nt) (a BSDF node),
    seen straight down by an orthographic camera, lit by a sun, in a black
    world; displacement(nt), if given, feeds the Material Output's
    Displacement."""
    scene = bscenes.empty(bpy, res=res, samples=samples)
    cam = bscenes.camera(bpy, scene, location=(0, 0, 5), rotation=(0, 0, 0))
    cam.data.type = 'ORTHO'
    cam.data.ortho_scale = 3.0
    bscenes.world(bpy, scene, color=(0, 0, 0), strength=0.0)
    light = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    light.data.energy = SUN
    light.data.angle = 0.0
    # A sun shines along its -Z: rotate +Z onto SUN_DIR.
    light.rotation_euler = (-math.asin(SUN_DIR[1]), math.atan2(SUN_DIR[0], SUN_DIR[2]), 0.0)
    light.rotation_mode = 'XYZ'
    scene.collection.objects.link(light)
    mat = bpy.data.materials.new("Bumped")
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(surface(nt).outputs[0], out.inputs["Surface"])
    if displacement is not None:
        nt.links.new(displacement(nt).outputs[0], out.inputs["Displacement"])
    plane = bscenes.plane(bpy, scene, "Plane", 4.0, 0.0, mat)
    uv = plane.data.uv_layers.new(name="UVMap")
    uv.uv.foreach_set("vector", np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32).ravel())
    bpy.context.view_layer.update()
    # The sun's actual direction, as Blender placed it.
    d = np.array(light.matrix_world.to_3x3() @ __import__("mathutils").Vector((0, 0, 1)))
    assert np.allclose(d, SUN_DIR, atol=1e-5), d
    return scene


def normal_image(bpy, normals, name="NormalMap"):
    """A float, Non-Color image of tangent-space normals (H, W, 3) as a
    normal map stores them, (n + 1) / 2."""
    h, w = normals.shape[:2]
    img = bpy.data.images.new(name, w, h, alpha=False, float_buffer=True)
    img.colorspace_settings.name = 'Non-Color'
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = (normals + 1.0) / 2.0
    img.pixels.foreach_set(rgba.ravel())
    img.update()
    return img


def normal_mapped(bpy, normals, strength=1.0):
    """A Lambert BSDF whose Normal is a tangent-space Normal Map of an image
    of these normals (made when the scene is, after it is emptied)."""
    def build(nt):
        image = normal_image(bpy, normals)
        diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (ALBEDO, ALBEDO, ALBEDO, 1.0)
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = image
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.inputs["Strength"].default_value = strength
        nt.links.new(tex.outputs["Color"], nm.inputs["Color"])
        nt.links.new(nm.outputs["Normal"], diffuse.inputs["Normal"])
        return diffuse
    return build


def lambert(n, correction=True):
    """Radiance of the Lambert plane of shading normal n under the sun, with
    Cycles' Bump Map Correction (on by default; Conty Estevez et al. 2019):
    times Smith's GGX G1 at the sun's angle to the plane's own normal, of
    alpha^2 = tan^2(n, z) / 8."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    g = 1.0
    if correction and n[2] < 1.0:
        alpha2 = min(0.125 * (1.0 / n[2] ** 2 - 1.0), 1.0)
        ci = SUN_DIR[2]
        g = 2.0 / (1.0 + math.sqrt(1.0 + alpha2 * (1.0 - ci * ci) / (ci * ci)))
    return ALBEDO / math.pi * SUN * max(float(n @ SUN_DIR), 0.0) * g


def x_slope(slope):
    """A height node graph slope * x (world position)."""
    def build(nt):
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        sep = nt.nodes.new("ShaderNodeSeparateXYZ")
        mul = nt.nodes.new("ShaderNodeMath")
        mul.operation = 'MULTIPLY'
        mul.inputs[1].default_value = slope
        nt.links.new(geo.outputs["Position"], sep.inputs["Vector"])
        nt.links.new(sep.outputs["X"], mul.inputs[0])
        return mul
    return build


def bumped(height, distance=1.0, strength=1.0, invert=False, filter_width=None):
    def build(nt):
        diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (ALBEDO, ALBEDO, ALBEDO, 1.0)
        bump = nt.nodes.new("ShaderNodeBump")
        bump.invert = invert
        bump.inputs["Distance"].default_value = distance
        bump.inputs["Strength"].default_value = strength
        if filter_width is not None:
            bump.inputs["Filter Width"].default_value = filter_width
        nt.links.new(height(nt).outputs[0], bump.inputs["Height"])
        nt.links.new(bump.outputs["Normal"], diffuse.inputs["Normal"])
        return diffuse
    return build


def plain_diffuse(nt):
    diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (ALBEDO, ALBEDO, ALBEDO, 1.0)
    return diffuse


def kajiya(bpy, tmp_path, tag):
    return render_to_array(bpy, str(tmp_path / f"{tag}.exr"), "KAJIYA")[..., :3]


@pytest.mark.parametrize("tilt", [0.35, -0.6])
def test_constant_tangent_space_normal_map_is_lambert_about_the_tilted_normal(bpy_kajiya, tmp_path, tilt):
    """A normal map of one tilted normal (sin t, 0, cos t) in tangent space:
    the plane's tangent is +x, its bitangent +y, so the shading normal is
    that vector in world space and the image is 0.8/pi E cos(n, l) times
    the Bump Map Correction everywhere (a sun, a black world: no noise).
    Before, the normal map was dropped (the untilted plane's 0.672 where
    0.734 and 0.382 are due)."""
    bpy = bpy_kajiya
    n = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    sun_plane_scene(bpy, normal_mapped(bpy, np.tile(n, (4, 4, 1))))
    img = kajiya(bpy, tmp_path, "const")
    expected = lambert(n)
    assert abs(lambert((0, 0, 1)) - expected) > 0.05 * expected  # the test can tell
    assert np.allclose(img, expected, rtol=2e-4), (img.min(), img.max(), expected)


def test_bump_map_correction_off_is_plain_lambert(bpy_kajiya, tmp_path):
    """With the material's Bump Map Correction off, the tilted normal's
    cosine alone (before, the correction was not modelled: 0.4% darker
    than Cycles at a tilt of 0.6 when on)."""
    bpy = bpy_kajiya
    n = np.array([math.sin(-0.6), 0.0, math.cos(-0.6)])
    sun_plane_scene(bpy, normal_mapped(bpy, np.tile(n, (4, 4, 1))))
    bpy.data.materials["Bumped"].cycles.use_bump_map_correction = False
    img = kajiya(bpy, tmp_path, "nocorr")
    assert np.allclose(img, lambert(n, correction=False), rtol=2e-4), (img.min(), img.max())
    assert abs(lambert(n) - lambert(n, correction=False)) > 2e-3 * lambert(n)  # the test can tell


def test_normal_map_strength_blends_in_tangent_space(bpy_kajiya, tmp_path):
    """Strength s scales the map's x and y and moves z toward 1 (Cycles'
    svm_node_normal_map): (s x, s y, 1 + s (z - 1)), normalised."""
    bpy = bpy_kajiya
    t, s = 0.5, 0.4
    n = np.array([0.0, math.sin(t), math.cos(t)])
    sun_plane_scene(bpy, normal_mapped(bpy, np.tile(n, (4, 4, 1)), strength=s))
    img = kajiya(bpy, tmp_path, "strength")
    expected = lambert((0.0, s * n[1], 1 + s * (n[2] - 1)))
    assert np.allclose(img, expected, rtol=2e-4), (img.min(), img.max(), expected)


def test_sinusoidal_normal_map_matches_cycles(bpy_kajiya, tmp_path):
    """A normal map whose tilt varies along u and v (a sinusoidal bump's
    normals, both signs of tilt): Kajiya and Cycles agree in 4x4 block
    means within the measured noise."""
    bpy = bpy_kajiya
    h = w = 64
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    gx = 0.8 * np.cos(2 * math.pi * 3 * u)[None, :].repeat(h, 0)
    gy = 0.5 * np.sin(2 * math.pi * 2 * v)[:, None].repeat(w, 1)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    sun_plane_scene(bpy, normal_mapped(bpy, n), res=32)
    assert_agree(converge(bpy, tmp_path, 32, 16, "sin"), 4, (32 // 4) ** 2)


@pytest.mark.parametrize("invert", [False, True])
def test_bump_of_a_linear_height_tilts_by_its_gradient(bpy_kajiya, tmp_path, invert):
    """Height 0.5 x under a Bump of Distance 1: the normal is N - grad h =
    (-0.5, 0, 1) normalised (Invert: +0.5), everywhere; the bump offsets'
    length does not enter. Before, the bump was dropped (the untilted
    plane's 0.672 where 0.465 and 0.735 are due)."""
    bpy = bpy_kajiya
    sun_plane_scene(bpy, bumped(x_slope(0.5), invert=invert))
    img = kajiya(bpy, tmp_path, f"bump{invert}")
    expected = lambert((0.5 if invert else -0.5, 0.0, 1.0))
    assert abs(lambert((0, 0, 1)) - expected) > 0.05 * expected
    assert np.allclose(img, expected, rtol=1e-3), (img.min(), img.max(), expected)


def test_displacement_output_is_rendered_as_bump(bpy_kajiya, tmp_path):
    """The Material Output's Displacement through a Displacement node
    (Height 0.3 y, Midlevel 0.1, Scale 2, World space): Cycles' Bump Only
    tilts the normal by the gradient of the displacement along it,
    2 * 0.3 = 0.6 along y, and makes it the surface's own normal: no Bump
    Map Correction (Cycles renders 0.679921)."""
    bpy = bpy_kajiya

    def displacement(nt):
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        sep = nt.nodes.new("ShaderNodeSeparateXYZ")
        mul = nt.nodes.new("ShaderNodeMath")
        mul.operation = 'MULTIPLY'
        mul.inputs[1].default_value = 0.3
        disp = nt.nodes.new("ShaderNodeDisplacement")
        disp.space = 'WORLD'
        disp.inputs["Midlevel"].default_value = 0.1
        disp.inputs["Scale"].default_value = 2.0
        nt.links.new(geo.outputs["Position"], sep.inputs["Vector"])
        nt.links.new(sep.outputs["Y"], mul.inputs[0])
        nt.links.new(mul.outputs[0], disp.inputs["Height"])
        return disp
    scene = sun_plane_scene(bpy, plain_diffuse, displacement=displacement)
    from addon import export
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not any("Displacement" in w for w in ex.warnings), ex.warnings
    img = kajiya(bpy, tmp_path, "disp")
    expected = lambert((0.0, -0.6, 1.0), correction=False)
    assert np.allclose(img, expected, rtol=1e-4), (img.min(), img.max(), expected)
    bpy.data.materials["Bumped"].displacement_method = 'BOTH'
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert any("true displacement" in w for w in ex.warnings), ex.warnings
    del scene


def test_wave_bump_matches_cycles(bpy_kajiya, tmp_path):
    """A Bump of a Wave texture (bands along x, UV coordinates): Kajiya's
    offsets and Cycles' ray-differential ones give the same normals within
    the measured noise of 4x4 block means. Cycles' Filter Width is made
    0.01: its forward difference over a tenth of a pixel (the default)
    shifts the bands by half of that, 0.2% here in a block, which the sun's
    noiseless light resolves; Kajiya's offsets are far smaller."""
    bpy = bpy_kajiya

    def wave(nt):
        w = nt.nodes.new("ShaderNodeTexWave")
        w.inputs["Scale"].default_value = 2.0
        w.inputs["Distortion"].default_value = 0.0
        w.inputs["Detail"].default_value = 0.0
        coords = nt.nodes.new("ShaderNodeTexCoord")
        nt.links.new(coords.outputs["UV"], w.inputs["Vector"])
        return w
    sun_plane_scene(bpy, bumped(lambda nt: wave(nt), distance=0.05, filter_width=0.01), res=32)
    assert_agree(converge(bpy, tmp_path, 32, 16, "wave"), 4, (32 // 4) ** 2)


def test_tangents_exported_only_for_a_tangent_space_normal_map(bpy_kajiya):
    """No tangents are stored for a scene without a tangent-space normal map
    (a Bump reads none); with one, 12 floats a triangle, and the core
    reports them."""
    bpy = bpy_kajiya
    from addon import export
    from addon.native import _core
    sun_plane_scene(bpy, bumped(x_slope(0.5)))
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert ex.tangents is None and ex.object_transforms is None and ex.tri_transform is None
    args, kw = ex.core_args()
    assert not _core.Scene(*args, **kw).stats()["tangents"]
    n = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    sun_plane_scene(bpy, normal_mapped(bpy, np.tile(n, (2, 2, 1))))
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert ex.tangents is not None and ex.tangents.shape == (len(ex.triangles), 12) and ex.tri_transform is None
    assert np.allclose(ex.tangents.reshape(-1, 4), [1, 0, 0, 1], atol=1e-6)
    args, kw = ex.core_args()
    stats = _core.Scene(*args, **kw).stats()
    assert stats["tangents"] and stats["dropped_tangents"] == 0
    assert not any("Normal" in w for w in ex.warnings), ex.warnings


@pytest.mark.parametrize("instanced", [False, True])
@pytest.mark.parametrize("transform", ["rotated", "mirrored"])
def test_normal_map_on_transformed_and_instanced_objects(bpy_kajiya, tmp_path, transform, instanced):
    """The tilted normal map on a plane turned 90 degrees about z (its
    tangent then +y in world space) or mirrored in x (the tangent -x, the
    bitangent's sign flipped): the world normal is the object-space one
    carried by the object's normal transform, (0, sin t, cos t) or
    (-sin t, 0, cos t), whether the plane is flattened into the world mesh
    or an instance of a mesh two objects share (its tangents in object
    space, carried by the core)."""
    bpy = bpy_kajiya
    from addon import export
    t = 0.5
    n = np.array([math.sin(t), 0.0, math.cos(t)])
    scene = sun_plane_scene(bpy, normal_mapped(bpy, np.tile(n, (4, 4, 1))))
    plane = bpy.data.objects["Plane"]
    if transform == "rotated":
        plane.rotation_euler = (0.0, 0.0, math.pi / 2)
        expected = lambert((0.0, math.sin(t), math.cos(t)))
    else:
        plane.scale = (-1.0, 1.0, 1.0)
        expected = lambert((-math.sin(t), 0.0, math.cos(t)))
    if instanced:  # a linked duplicate out of view: the mesh becomes an instanced one
        twin = bpy.data.objects.new("Twin", plane.data)
        twin.location = (100.0, 0.0, 0.0)
        scene.collection.objects.link(twin)
    bpy.context.view_layer.update()
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert bool(ex.meshes) == instanced
    if instanced:
        assert ex.tangents is None and ex.meshes[0][5] is not None
    img = kajiya(bpy, tmp_path, f"{transform}{instanced}")
    assert np.allclose(img, expected, rtol=2e-4), (img.min(), img.max(), expected)


def test_normal_map_reads_the_tangents_of_the_uv_map_it_names(bpy_kajiya, tmp_path):
    """A second UV map "Turned" (u' = v, v' = 1 - u: its tangent +y) named by
    the Normal Map node, the render-active one left as it is: the tilt
    follows the named map's tangent, (0, sin t, cos t)."""
    bpy = bpy_kajiya
    t = 0.5
    n = np.array([math.sin(t), 0.0, math.cos(t)])
    sun_plane_scene(bpy, normal_mapped(bpy, np.tile(n, (4, 4, 1))))
    me = bpy.data.objects["Plane"].data
    turned = me.uv_layers.new(name="Turned")
    turned.uv.foreach_set("vector", np.array([(0, 1), (0, 0), (1, 0), (1, 1)], np.float32).ravel())
    me.uv_layers["UVMap"].active_render = True
    next(nd for nd in bpy.data.materials["Bumped"].node_tree.nodes if nd.bl_idname == "ShaderNodeNormalMap").uv_map = "Turned"
    img = kajiya(bpy, tmp_path, "turned")
    assert np.allclose(img, lambert((0.0, math.sin(t), math.cos(t))), rtol=2e-4), (img.min(), img.max())


def _png(rgb):
    """An 8-bit RGB PNG of an (H, W, 3) uint8 array, rows top first."""
    import struct
    import zlib
    h, w = rgb.shape[:2]
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def _gltf_plane(path, normal_rgb):
    """A glTF 2.0 file: a 4 m plane (glTF's y up) of one material whose
    normalTexture is a constant tangent-space normal, buffers and image as
    data URIs."""
    import base64
    import json
    pos = np.array([(-2, 0, 2), (2, 0, 2), (2, 0, -2), (-2, 0, -2)], np.float32)
    nrm = np.tile(np.array([0, 1, 0], np.float32), (4, 1))
    uv = np.array([(0, 1), (1, 1), (1, 0), (0, 0)], np.float32)
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blob = pos.tobytes() + nrm.tobytes() + uv.tobytes() + idx.tobytes()
    views = [(0, 48, 34962), (48, 48, 34962), (96, 32, 34962), (128, 12, 34963)]
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "Tile"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2},
                                    "indices": 3, "material": 0}]}],
        "materials": [{"name": "Tile", "normalTexture": {"index": 0},
                       "pbrMetallicRoughness": {"baseColorFactor": [ALBEDO, ALBEDO, ALBEDO, 1.0],
                                                "metallicFactor": 0.0, "roughnessFactor": 1.0}}],
        "textures": [{"source": 0}],
        "images": [{"uri": "data:image/png;base64," + base64.b64encode(
            _png(np.tile(np.asarray(normal_rgb, np.uint8), (4, 4, 1)))).decode()}],
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(blob).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": o, "byteLength": n, "target": t} for o, n, t in views],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [-2, 0, -2], "max": [2, 0, 2]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 3, "componentType": 5123, "count": 6, "type": "SCALAR"}],
    }
    with open(path, "w") as f:
        json.dump(doc, f)


def test_gltf_import_with_a_normal_map_matches_cycles(bpy_kajiya, tmp_path):
    """A glTF plane with a normalTexture, through bpy.ops.import_scene.gltf
    (a Principled BSDF fed by a Normal Map node of the image): exported with
    no warning and its tangents, and, its specular layer off (Kajiya's
    Principled layering is its own), as bright as Cycles renders it,
    exactly (a sun, a black world), and unlike the unmapped plane."""
    bpy = bpy_kajiya
    path = str(tmp_path / "tile.gltf")
    _gltf_plane(path, (200, 128, 230))
    sun_plane_scene(bpy, plain_diffuse)
    bpy.data.objects.remove(bpy.data.objects["Plane"])
    plain = None
    assert "FINISHED" in bpy.ops.import_scene.gltf(filepath=path)
    tile = bpy.data.objects["Tile"]
    mat = tile.material_slots[0].material
    nodes = mat.node_tree.nodes
    assert any(n.bl_idname == "ShaderNodeNormalMap" for n in nodes)
    next(n for n in nodes if n.bl_idname == "ShaderNodeBsdfPrincipled").inputs["Specular IOR Level"].default_value = 0.0
    from addon import export
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not [w for w in ex.warnings if "Tile" in w], ex.warnings
    assert ex.tangents is not None
    k = kajiya(bpy, tmp_path, "gltfK")
    c = render_to_array(bpy, str(tmp_path / "gltfC.exr"), "CYCLES")[..., :3]
    assert np.allclose(k, c, rtol=1e-3), (k.mean(), c.mean())
    plain = lambert((0, 0, 1))
    assert abs(k.mean() - plain) > 0.05 * plain, (k.mean(), plain)


def test_two_uv_maps_for_tangents_and_two_normals_are_named(bpy_kajiya):
    """Two Diffuse BSDFs mixed, each with a normal map of its own UV map:
    each lobe has its own normal (test_closure_inputs_cycles.py), but one
    UV map's tangents serve both maps, named in a warning."""
    bpy = bpy_kajiya
    from addon import export

    def surface(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        for k, uv_map in ((1, "UVMap"), (2, "Turned")):
            d = nt.nodes.new("ShaderNodeBsdfDiffuse")
            nm = nt.nodes.new("ShaderNodeNormalMap")
            nm.uv_map = uv_map
            nm.inputs["Color"].default_value = (0.6, 0.5, 0.9, 1.0)
            nt.links.new(nm.outputs["Normal"], d.inputs["Normal"])
            nt.links.new(d.outputs[0], mix.inputs[k])
        return mix
    sun_plane_scene(bpy, surface)
    me = bpy.data.objects["Plane"].data
    me.uv_layers.new(name="Turned")
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not any("different Normal inputs" in w for w in ex.warnings), ex.warnings
    assert any("Plane (the tangents of UV map 'Turned' used for 'UVMap' too)" in w for w in ex.warnings), ex.warnings
    assert ex.tangents is not None


@pytest.mark.parametrize("instanced", [False, True])
def test_object_space_normal_map_follows_the_object(bpy_kajiya, tmp_path, instanced):
    """An Object-space Normal Map of (sin t, 0, cos t) on a plane turned 90
    degrees about z: the world normal (0, sin t, cos t), by the object's
    normal transform, flattened (each triangle's object transform exported)
    or instanced; as Cycles renders it."""
    bpy = bpy_kajiya
    from addon import export
    t = 0.5

    def surface(nt):
        d = plain_diffuse(nt)
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.space = 'OBJECT'
        nm.inputs["Color"].default_value = (*((np.array([math.sin(t), 0.0, math.cos(t)]) + 1) / 2), 1.0)
        nt.links.new(nm.outputs["Normal"], d.inputs["Normal"])
        return d
    scene = sun_plane_scene(bpy, surface)
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler = (0.0, 0.0, math.pi / 2)
    if instanced:
        twin = bpy.data.objects.new("Twin", plane.data)
        twin.location = (100.0, 0.0, 0.0)
        scene.collection.objects.link(twin)
    bpy.context.view_layer.update()
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not [w for w in ex.warnings if "Bumped" in w], ex.warnings
    assert (ex.tri_transform is None) == instanced and ex.tangents is None
    k = kajiya(bpy, tmp_path, f"obj{instanced}")
    assert np.allclose(k, lambert((0.0, math.sin(t), math.cos(t))), rtol=2e-4), (k.min(), k.max())
    c = render_to_array(bpy, str(tmp_path / f"objC{instanced}.exr"), "CYCLES")[..., :3]
    assert np.allclose(k, c, rtol=2e-4), (k.mean(), c.mean())


def test_object_space_displacement_scales_with_the_object(bpy_kajiya, tmp_path):
    """The default Object-space Displacement on a plane scaled by 2 and
    turned: Cycles' bump is then of twice the world-space height (its
    offset along the object-space normal, carried back to world space);
    Kajiya renders as Cycles does. Before, object space was read as world
    space (a slope of 0.1 where 0.2 is due)."""
    bpy = bpy_kajiya

    def displacement(nt):
        disp = nt.nodes.new("ShaderNodeDisplacement")
        disp.inputs["Midlevel"].default_value = 0.0
        disp.inputs["Scale"].default_value = 1.0
        nt.links.new(x_slope(0.1)(nt).outputs[0], disp.inputs["Height"])
        return disp
    sun_plane_scene(bpy, plain_diffuse, displacement=displacement)
    plane = bpy.data.objects["Plane"]
    plane.scale = (2.0, 2.0, 2.0)
    plane.rotation_euler = (0.0, 0.0, 0.7)
    bpy.context.view_layer.update()
    k = kajiya(bpy, tmp_path, "objdisp")
    c = render_to_array(bpy, str(tmp_path / "objdispC.exr"), "CYCLES")[..., :3]
    assert np.allclose(k, c, rtol=2e-4), (k.mean(), c.mean())
    assert np.allclose(k, lambert((-0.2, 0.0, 1.0), correction=False), rtol=2e-4), k.mean()


def test_an_incremental_export_follows_a_normal_map_in_and_out(bpy_kajiya):
    """Linking a normal map into a material gives its mesh tangents,
    unlinking takes them away: each incremental export equals a fresh one."""
    from addon import export
    from test_viewport import _Updates
    bpy = bpy_kajiya
    sun_plane_scene(bpy, plain_diffuse)
    nt = bpy.data.materials["Bumped"].node_tree
    diffuse = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeBsdfDiffuse")
    cache = export.ExportCache()
    assert cache.export(None, bpy.context.evaluated_depsgraph_get(), 8, 8, incremental=True).tangents is None

    def link():
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.inputs["Color"].default_value = (0.7, 0.5, 0.9, 1.0)
        nt.links.new(nm.outputs["Normal"], diffuse.inputs["Normal"])

    def unlink():
        for l in list(diffuse.inputs["Normal"].links):
            nt.links.remove(l)

    for edit, mapped in ((link, True), (unlink, False)):
        with _Updates(bpy, lambda d: cache.export(None, d, 8, 8, incremental=True)):
            edit()
            bpy.context.view_layer.update()
        dg = bpy.context.evaluated_depsgraph_get()
        inc, fresh = cache.export(None, dg, 8, 8, incremental=True), export.export_scene(None, dg, 8, 8)
        assert (inc.tangents is not None) == mapped == (fresh.tangents is not None)
        if mapped:
            np.testing.assert_array_equal(inc.tangents, fresh.tangents)
            for a, b in zip(inc.programs, fresh.programs):
                np.testing.assert_array_equal(a, b)
