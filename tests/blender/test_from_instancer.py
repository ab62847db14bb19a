"""Issue 18: Texture Coordinate's and UV Map's From Instancer: an instance
made by a particle system (or geometry nodes, a collection) takes Generated
and UV from its instancer's surface at its emission point, as Cycles sets
them (blender/object.cpp: dupli_generated = 0.5 orco - 0.5, dupli_uv, from
the depsgraph instance's orco and uv); an object that is no instance reads
0. Before, Kajiya used the instance's own coordinates (warned)."""

import math

import numpy as np

import bscenes
from bscenes import node_material
from kajiya_test_util import assert_agree, converge


def instancer_material(bpy):
    """Emission of |From Instancer Generated| plus a Diffuse of the From
    Instancer UV Map's (u, v, 0.2)."""
    def build(nt):
        tc = nt.nodes.new("ShaderNodeTexCoord")
        tc.from_instancer = True
        absolute = nt.nodes.new("ShaderNodeVectorMath")
        absolute.operation = 'ABSOLUTE'
        nt.links.new(tc.outputs["Generated"], absolute.inputs[0])
        e = nt.nodes.new("ShaderNodeEmission")
        nt.links.new(absolute.outputs[0], e.inputs["Color"])
        uv = nt.nodes.new("ShaderNodeUVMap")
        uv.from_instancer = True
        sep = nt.nodes.new("ShaderNodeSeparateXYZ")
        nt.links.new(uv.outputs["UV"], sep.inputs[0])
        rgb = nt.nodes.new("ShaderNodeCombineColor")
        nt.links.new(sep.outputs[0], rgb.inputs[0])
        nt.links.new(sep.outputs[1], rgb.inputs[1])
        rgb.inputs[2].default_value = 0.2
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(rgb.outputs[0], d.inputs["Color"])
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(e.outputs[0], add.inputs[0])
        nt.links.new(d.outputs[0], add.inputs[1])
        return add
    return node_material(bpy, build, "Instanced")


def particle_scene(bpy):
    """40 cubes a particle system scatters over a 3 x 3 plane (hidden), one
    more cube of the same material on its own (no instance: black), seen
    from above under a sun."""
    scene = bscenes.empty(bpy, res=24, samples=16)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, strength=0.0)
    bpy.ops.mesh.primitive_plane_add(size=3.0, location=(0.0, 0.0, 0.0))
    emitter = bpy.context.active_object
    emitter.name = "Emitter"
    cube = bscenes.cube(bpy, scene, "Cube", instancer_material(bpy), size=0.3)
    cube.location = (1.7, 1.7, 0.15)
    emitter.modifiers.new("Scatter", 'PARTICLE_SYSTEM')
    ps = emitter.particle_systems[0].settings
    ps.count, ps.frame_start, ps.frame_end, ps.lifetime = 40, 1, 1, 100
    ps.physics_type = 'NO'
    ps.render_type, ps.instance_object, ps.particle_size = 'OBJECT', cube, 1.0
    emitter.show_instancer_for_render = emitter.show_instancer_for_viewport = False
    bscenes.plane(bpy, scene, "Floor", 10.0, -0.2, bscenes.diffuse(bpy, (0.4, 0.4, 0.4), "Floor"))
    cam = bscenes.top_ortho_camera(bpy, scene, 4.0)
    cam.location.xy = (0.1, 0.1)
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy, light.angle = 2.0, 0.0
    sun = bpy.data.objects.new("Sun", light)
    scene.collection.objects.link(sun)
    sun.rotation_euler = (0.3, 0.2, 0.0)
    return scene


def test_from_instancer_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    particle_scene(bpy)
    images = converge(bpy, tmp_path, 24, 64, "dupli")
    assert_agree(images, 4, label="dupli")


def test_from_instancer_exports_each_instance_s_coordinates(bpy_kajiya):
    """No warning; each instance's object_coords row holds 0.5 orco - 0.5
    and uv of its depsgraph instance, the lone cube's zeros."""
    bpy = bpy_kajiya
    from addon import export
    particle_scene(bpy)
    dg = bpy.context.evaluated_depsgraph_get()
    expected = sorted((round(0.5 * inst.orco[0] - 0.5, 5), round(0.5 * inst.orco[1] - 0.5, 5),
                       round(inst.uv[0], 5), round(inst.uv[1], 5))
                      for inst in dg.object_instances if inst.is_instance and inst.object.name == "Cube")
    assert len(expected) == 40
    exported = export.export_scene(None, dg, 16, 16)
    assert not [w for w in exported.warnings if "Instancer" in w], exported.warnings
    rows = exported.object_coords
    got = sorted((round(float(r[27]), 5), round(float(r[28]), 5), round(float(r[30]), 5), round(float(r[31]), 5))
                 for r in rows if np.any(r[27:] != 0.0))
    assert np.allclose(got, expected, atol=2e-5), (got[:3], expected[:3])
    assert sum(1 for r in rows if not np.any(r[27:] != 0.0)) >= 1  # the lone cube
