"""Issue 18: Generated coordinates of a mesh deformed by modifiers or shape
keys are its undeformed ones, as Cycles reads them (blender/mesh.cpp:
CD_ORCO through the original mesh's texture space): a Checker on
Generated sticks to a twisted, displaced, shape-keyed sphere and a waved
grid as it does in Cycles; the maps are affine over each triangle, so a
Bump's offset points read them too. Before, Kajiya mapped the deformed positions
(and warned)."""

import math

import numpy as np

import bscenes
from bscenes import node_material
from kajiya_test_util import assert_agree, converge


def checker(bpy, name, bump=False):
    """Generated -> Checker (scale 3) into a Diffuse's colour, and with
    bump, Generated -> a Wave Texture's bands (smooth at a pixel's scale,
    where a bumped step would depend on each engine's offset distance)
    into a Bump."""
    def build(nt):
        gen = nt.nodes.new("ShaderNodeTexCoord").outputs["Generated"]
        tex = nt.nodes.new("ShaderNodeTexChecker")
        tex.inputs["Scale"].default_value = 3.0
        tex.inputs["Color1"].default_value = (0.8, 0.7, 0.1, 1.0)
        tex.inputs["Color2"].default_value = (0.1, 0.2, 0.7, 1.0)
        nt.links.new(gen, tex.inputs["Vector"])
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        if bump:
            wave = nt.nodes.new("ShaderNodeTexWave")
            wave.inputs["Scale"].default_value = 2.0
            wave.inputs["Distortion"].default_value = 0.0
            nt.links.new(gen, wave.inputs["Vector"])
            b = nt.nodes.new("ShaderNodeBump")
            b.inputs["Distance"].default_value = 0.1
            nt.links.new(wave.outputs["Fac"], b.inputs["Height"])
            nt.links.new(b.outputs["Normal"], d.inputs["Normal"])
        return d
    return node_material(bpy, build, name)


def deformed_scene(bpy):
    """A UV sphere twisted (Simple Deform) and pushed out (Displace), with
    a shape key that stretches it; a grid bent by a Wave modifier; under a sun and a grey world."""
    scene = bscenes.empty(bpy, res=24, samples=16)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    bscenes.world(bpy, scene, color=(0.5, 0.5, 0.55), strength=0.6)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=(-0.6, 0.0, 0.9), segments=32, ring_count=16)
    ball = bpy.context.active_object
    ball.data.materials.append(checker(bpy, "Ball"))
    ball.shape_key_add(name="Basis")
    key = ball.shape_key_add(name="Stretch")
    for d in key.data:
        d.co.z *= 1.4
        d.co.x += 0.3 * d.co.z
    key.value = 1.0
    twist = ball.modifiers.new("Twist", 'SIMPLE_DEFORM')
    twist.deform_method, twist.angle, twist.deform_axis = 'TWIST', math.radians(70), 'Z'
    push = ball.modifiers.new("Push", 'DISPLACE')
    push.strength = 0.2
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=24, y_subdivisions=24, size=1.6, location=(0.9, 0.2, 0.6))
    grid = bpy.context.active_object
    grid.rotation_euler = (math.radians(70), 0.0, math.radians(-20))
    grid.data.materials.append(checker(bpy, "Grid"))
    wave = grid.modifiers.new("Wave", 'WAVE')
    wave.height, wave.width, wave.narrowness = 0.25, 0.8, 1.0
    bscenes.plane(bpy, scene, "Floor", 8.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "Floor"))
    bscenes.camera(bpy, scene, location=(0.0, -4.0, 1.4), rotation=(math.radians(82), 0, 0), lens=35.0)
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy, light.angle = 2.5, 0.0
    sun = bpy.data.objects.new("Sun", light)
    scene.collection.objects.link(sun)
    sun.rotation_euler = (0.6, 0.3, 0.0)
    return scene


def test_generated_of_deformed_meshes_agree_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    deformed_scene(bpy)
    images = converge(bpy, tmp_path, 24, 64, "orco")
    assert_agree(images, 4, label="orco")


def test_deformed_meshes_export_their_maps_without_a_warning(bpy_kajiya):
    """Both objects export a map per triangle and no warning; the sphere's
    maps send its undeformed vertices to the original texture space's
    Generated coordinates, the corners of its mesh's bounds to 0 and 1."""
    bpy = bpy_kajiya
    from addon import export
    deformed_scene(bpy)
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not [w for w in exported.warnings if "Generated" in w], exported.warnings
    g = exported.generated
    assert g is not None and len(g) == len(exported.triangles)
    assert np.isfinite(g).all(axis=1).sum() > 0.5 * len(g)
    ball = bpy.data.objects["Sphere"]
    ev = ball.evaluated_get(bpy.context.evaluated_depsgraph_get())
    from addon.export import mesh
    me = ev.to_mesh()
    me.calc_loop_triangles()
    co = np.array([v.co for v in me.vertices], np.float32)
    tris = np.array([t.vertices for t in me.loop_triangles], np.int32)
    ev.to_mesh_clear()
    maps, why = mesh.generated_maps(ev, co, tris)
    assert why is None
    rest = np.array([v.co for v in ball.data.vertices], np.float64)
    m = maps.reshape(-1, 3, 4).astype(np.float64)
    ok = np.isfinite(m[:, 0, 0])
    corner = co[tris[ok, 0]].astype(np.float64)
    got = np.einsum('tij,tj->ti', m[ok, :, :3], corner) + m[ok, :, 3]
    lo, hi = rest.min(axis=0), rest.max(axis=0)
    want = (rest[tris[ok, 0]] - lo) / (hi - lo)
    assert np.allclose(got, want, atol=2e-4), np.abs(got - want).max()


def test_a_bump_reads_the_maps_at_its_offset_points(bpy_kajiya, tmp_path):
    """A Bump of Generated wave bands on a grid under a Displace of
    Strength 0: the mesh is unchanged, but now Generated comes from the
    per-triangle maps, at the Bump's offset points too. The render equals
    the one without the modifier (same samples; float rounding aside);
    before, the modifier only added a warning."""
    bpy = bpy_kajiya
    from kajiya_test_util import render_to_array
    deformed_scene(bpy)
    grid = bpy.data.objects["Grid"]
    grid.modifiers.clear()
    grid.data.materials[0] = checker(bpy, "Bumped", bump=True)
    bpy.data.objects["Sphere"].hide_render = True
    plain = render_to_array(bpy, str(tmp_path / "plain.exr"), "KAJIYA")
    grid.modifiers.new("Still", 'DISPLACE').strength = 0.0
    still = render_to_array(bpy, str(tmp_path / "still.exr"), "KAJIYA")
    assert np.abs(still - plain).max() < 1e-3 * plain.max(), np.abs(still - plain).max()
    from addon import export
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert exported.generated is not None and np.isfinite(exported.generated).all(axis=1).sum() > 1000
