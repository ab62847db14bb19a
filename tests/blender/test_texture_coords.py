"""Generated and Object texture coordinates (Texture Coordinate's outputs and
every procedural texture's default vector) against Cycles, on flattened
objects and on instances of one shared mesh."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, render_to_array

RES, SPP, BLOCK = 32, 64, 4


def _coords_material(bpy, output):
    """Diffuse whose colour is the Texture Coordinate output, (x, y, z) as
    (r, g, b), mapped from [0, 1] (Generated) or about [-1, 1] (Object) into
    [0.1, 0.9], away from 0 where float rounding would show in a noiseless z;
    or a Noise Texture's Fac with no vector (its default Generated)."""
    def build(nt):
        bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
        if output == "noise":
            noise = nt.nodes.new("ShaderNodeTexNoise")
            noise.inputs["Scale"].default_value = 3.0
            nt.links.new(noise.outputs["Color"], bsdf.inputs["Color"])
            return bsdf
        if output in ("Color", "random_index_alpha"):
            info = nt.nodes.new("ShaderNodeObjectInfo")
            if output == "Color":
                nt.links.new(info.outputs["Color"], bsdf.inputs["Color"])
                return bsdf
            comb, div = nt.nodes.new("ShaderNodeCombineColor"), nt.nodes.new("ShaderNodeMath")
            div.operation = 'DIVIDE'
            div.inputs[1].default_value = 10.0
            nt.links.new(info.outputs["Object Index"], div.inputs[0])
            nt.links.new(info.outputs["Random"], comb.inputs["Red"])
            nt.links.new(div.outputs[0], comb.inputs["Green"])
            nt.links.new(info.outputs["Alpha"], comb.inputs["Blue"])
            nt.links.new(comb.outputs["Color"], bsdf.inputs["Color"])
            return bsdf
        if output == "Location":
            info = nt.nodes.new("ShaderNodeObjectInfo")
            mp = nt.nodes.new("ShaderNodeMapping")
            mp.inputs["Scale"].default_value = (0.05, 0.05, 0.05)
            mp.inputs["Location"].default_value = (0.0, 0.5, 0.0)
            nt.links.new(info.outputs["Location"], mp.inputs["Vector"])
            nt.links.new(mp.outputs["Vector"], bsdf.inputs["Color"])
            return bsdf
        if output == "camera_data":  # the cubes 7-9 m from the camera, within 0.2 of its axis
            cam, comb = nt.nodes.new("ShaderNodeCameraData"), nt.nodes.new("ShaderNodeCombineColor")
            sep = nt.nodes.new("ShaderNodeSeparateXYZ")
            nt.links.new(cam.outputs["View Vector"], sep.inputs[0])
            for out, ch, (k, o) in (("View Distance", "Red", (0.15, -0.7)), ("View Z Depth", "Green", (0.15, -0.6))):
                m = nt.nodes.new("ShaderNodeMath")
                m.operation = 'MULTIPLY_ADD'
                m.inputs[1].default_value, m.inputs[2].default_value = k, o
                nt.links.new(cam.outputs[out], m.inputs[0])
                nt.links.new(m.outputs[0], comb.inputs[ch])
            m = nt.nodes.new("ShaderNodeMath")
            m.operation = 'MULTIPLY_ADD'
            m.inputs[1].default_value, m.inputs[2].default_value = 2.0, 0.5
            nt.links.new(sep.outputs["X"], m.inputs[0])
            nt.links.new(m.outputs[0], comb.inputs["Blue"])
            nt.links.new(comb.outputs["Color"], bsdf.inputs["Color"])
            return bsdf
        mp = nt.nodes.new("ShaderNodeMapping")
        if output == "Camera":  # camera space: x and y within 1.5 of 0, z (ahead) 6-9
            v = nt.nodes.new("ShaderNodeTexCoord").outputs["Camera"]
            mp.inputs["Scale"].default_value = (0.25, 0.25, 0.2)
            mp.inputs["Location"].default_value = (0.5, 0.5, -0.95)
        elif output == "Window":  # the frame's (0, 0) to (1, 1), z 0
            v = nt.nodes.new("ShaderNodeTexCoord").outputs["Window"]
            mp.inputs["Scale"].default_value = (0.8, 0.8, 1.0)
            mp.inputs["Location"].default_value = (0.1, 0.1, 0.5)
        elif output == "other_object":  # an empty's space: the cubes within 2.5 of it
            import mathutils
            frame = bpy.data.objects.new("Frame", None)
            bpy.context.scene.collection.objects.link(frame)
            frame.matrix_world = mathutils.Matrix.LocRotScale(
                (10.6, -2.8, 5.1), mathutils.Euler((0.2, 0.4, 0.1)), (1.5, 1.0, 0.8))
            tc = nt.nodes.new("ShaderNodeTexCoord")
            tc.object = frame
            v = tc.outputs["Object"]
            mp.inputs["Scale"].default_value = (0.2, 0.2, 0.2)
            mp.inputs["Location"].default_value = (0.5, 0.5, 0.5)
        elif output == "Position":  # Geometry's, world space: the cubes' x 9.3-12.5, y -4.5 to -1.5, z 3.8-6.5
            v = nt.nodes.new("ShaderNodeNewGeometry").outputs["Position"]
            mp.inputs["Scale"].default_value = (0.25, 0.25, 0.25)
            mp.inputs["Location"].default_value = (-2.2, 1.2, -0.85)
        else:
            v = nt.nodes.new("ShaderNodeTexCoord").outputs[output]
            s, o = (0.4, 0.5) if output == "Object" else (0.8, 0.1)
            mp.inputs["Scale"].default_value = (s, s, s)
            mp.inputs["Location"].default_value = (o, o, o)
        nt.links.new(v, mp.inputs["Vector"])
        v = mp.outputs["Vector"]
        sep, comb = nt.nodes.new("ShaderNodeSeparateXYZ"), nt.nodes.new("ShaderNodeCombineColor")
        nt.links.new(v, sep.inputs["Vector"])
        for c, ch in zip("XYZ", ("Red", "Green", "Blue")):
            nt.links.new(sep.outputs[c], comb.inputs[ch])
        nt.links.new(comb.outputs["Color"], bsdf.inputs["Color"])
        return bsdf
    return bscenes.node_material(bpy, build, output)


def _scene(bpy, output, instanced, seed):
    """Two cubes, rotated, scaled non-uniformly and moved off the world's
    origin (and the camera off it too, so that the scene's origin matters),
    under a white world: each point's radiance is its albedo. One has an
    off-centre mesh (its auto texture space is not the unit cube), the
    other a manual texture space. Linked duplicates when instanced."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    scene.kajiya.seed = scene.cycles.seed = seed
    scene.cycles.max_bounces = 0
    scene.kajiya.max_bounces = 0
    bscenes.world(bpy, scene, color=(1.0, 1.0, 1.0), strength=1.0)
    bscenes.camera(bpy, scene, location=(10.8, -9.0, 6.5), rotation=(math.radians(77.3), 0.0, 0.0), lens=50.0)
    mat = _coords_material(bpy, output)
    a = bscenes.cube(bpy, scene, "A", mat, size=1.0)
    for v in a.data.vertices:
        v.co.x += 0.3 if v.co.x > 0 else 0.0  # an off-centre box: auto texture space = its bounds
    a.data.update()
    if instanced:
        b = bpy.data.objects.new("B", a.data)
        scene.collection.objects.link(b)
    else:
        b = bscenes.cube(bpy, scene, "B", mat, size=1.0)
        b.data.use_auto_texspace = False
        b.data.texspace_location = (0.2, -0.1, 0.05)
        b.data.texspace_size = (0.8, 0.6, 0.7)
    a.location, a.rotation_euler, a.scale = (10.0, -3.0, 5.0), (0.3, 0.5, 0.7), (1.4, 0.9, 1.2)
    b.location, b.rotation_euler, b.scale = (11.6, -2.6, 5.2), (-0.4, 0.2, 1.1), (0.8, 1.3, 1.0)
    a.color, b.color = (0.9, 0.3, 0.2, 0.6), (0.2, 0.7, 0.4, 0.25)
    a.pass_index, b.pass_index = 3, 7
    return scene


@pytest.mark.parametrize("output", ["Generated", "Object", "noise", "Location", "Color", "random_index_alpha",
                                    "Position", "Camera", "camera_data", "other_object",
                                    "Window"])
@pytest.mark.parametrize("instanced", [False, True])
def test_generated_and_object_coordinates_agree_with_cycles(bpy_kajiya, tmp_path, output, instanced):
    """Each engine twice with independent seeds; 4x4 block means within the
    measured noise (kajiya_test_util.block_z), Sidak-corrected."""
    bpy = bpy_kajiya
    from addon import export
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            _scene(bpy, output, instanced, seed)
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{engine}{seed}.exr"), engine)
    cycles = images["CYCLES", 1][..., :3]
    cubes = np.any(cycles < 0.999, axis=-1)
    assert cubes.mean() > 0.2 and cycles[cubes].std() > 0.02, (cubes.mean(), cycles[cubes].std())
    assert_agree(images, BLOCK, rel_floor=2e-3)
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    assert not [w for w in exported.warnings if "Generated" in w or "Object" in w or "node" in w], exported.warnings
    assert bool(exported.meshes) == instanced
    assert (exported.object_coords is not None) == (output not in ("Position", "Camera", "camera_data",
                                                                     "other_object", "Window"))


def test_only_programs_reading_object_coordinates_store_them(bpy_kajiya):
    """A scene without Generated or Object coordinates exports no
    object_coords; with them the core stores 32 floats an object."""
    bpy = bpy_kajiya
    from addon import export
    from addon.native import _core

    scene = _scene(bpy, "Generated", False, 1)
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert exported.object_coords.shape == (2, 32)
    args, kwargs = exported.core_args()
    with_coords = _core.Scene(*args, **kwargs).stats()["bytes"]
    del kwargs["object_coords"]
    assert with_coords - _core.Scene(*args, **kwargs).stats()["bytes"] == 2 * 32 * 4
    for ob in scene.objects:
        if ob.type == 'MESH':
            ob.material_slots[0].material = bscenes.diffuse(bpy, (0.5, 0.5, 0.5))
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert exported.object_coords is None and exported.object_transforms is None
    assert "object_coords" not in exported.core_args()[1]


def test_generated_on_a_generatively_modified_mesh_warns_naming_it(bpy_kajiya):
    """Cycles maps a deformed mesh's undeformed coordinates (its orco);
    past a modifier that makes new vertices Kajiya maps the deformed ones,
    and says so, naming the object and the modifier (test_generated_deformed
    has the modifiers that keep the vertices, which it models)."""
    bpy = bpy_kajiya
    from addon import export
    scene = _scene(bpy, "noise", False, 1)
    scene.objects["A"].modifiers.new("Twist", 'SIMPLE_DEFORM')
    scene.objects["A"].modifiers.new("Subdiv", 'SUBSURF')
    warnings = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16).warnings
    deformed = [w for w in warnings if "Generated" in w]
    assert len(deformed) == 1 and "A (" in deformed[0] and "Subdiv" in deformed[0] and "Twist" not in deformed[0] \
        and "B" not in deformed[0], warnings


def test_an_incremental_export_follows_an_object_colour_and_index(bpy_kajiya):
    """Object Info reads the object's colour and pass index: editing them
    (no geometry change) reaches an incremental export as a fresh one."""
    bpy = bpy_kajiya
    from addon import export
    from test_viewport import _Updates
    scene = _scene(bpy, "random_index_alpha", False, 1)
    cache = export.ExportCache()
    cache.export(None, bpy.context.evaluated_depsgraph_get(), 16, 16, incremental=True)
    with _Updates(bpy, lambda d: cache.export(None, d, 16, 16, incremental=True)):
        scene.objects["A"].color = (0.1, 0.2, 0.3, 0.9)
        scene.objects["A"].pass_index = 5
        bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    inc, fresh = cache.export(None, dg, 16, 16, incremental=True), export.export_scene(None, dg, 16, 16)
    np.testing.assert_array_equal(inc.object_coords, fresh.object_coords)
    assert 5.0 in inc.object_coords[:, 25]
