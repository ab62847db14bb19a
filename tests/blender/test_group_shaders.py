"""Shaders inside node groups (the walk follows a group's closure output to
its Group Output and a Group Input back to the group node, as the value
compiler does): a group holding a Mix Shader of a Diffuse and an Emission,
its colour and factor from the calling tree (a checker, a gradient), nested
in a second group that adds the closure its Group Input brings from the
calling tree (a Diffuse).
Against Cycles block by block within the measured noise, and no warning."""

import bscenes
from kajiya_test_util import assert_agree, render_pairs


def _inner(bpy):
    """Group: Color, Fac in; Mix(Diffuse(Color), Emission(Color x 2), Fac) out."""
    g = bpy.data.node_groups.new("Inner", "ShaderNodeTree")
    g.interface.new_socket("Color", in_out='INPUT', socket_type='NodeSocketColor')
    g.interface.new_socket("Fac", in_out='INPUT', socket_type='NodeSocketFloat')
    g.interface.new_socket("Shader", in_out='OUTPUT', socket_type='NodeSocketShader')
    gi, go = g.nodes.new("NodeGroupInput"), g.nodes.new("NodeGroupOutput")
    d, e, mix = g.nodes.new("ShaderNodeBsdfDiffuse"), g.nodes.new("ShaderNodeEmission"), g.nodes.new("ShaderNodeMixShader")
    e.inputs["Strength"].default_value = 2.0
    g.links.new(gi.outputs["Color"], d.inputs["Color"])
    g.links.new(gi.outputs["Color"], e.inputs["Color"])
    g.links.new(gi.outputs["Fac"], mix.inputs["Fac"])
    g.links.new(d.outputs[0], mix.inputs[1])
    g.links.new(e.outputs[0], mix.inputs[2])
    g.links.new(mix.outputs[0], go.inputs["Shader"])
    return g


def _outer(bpy, inner):
    """Group: Color, Fac, Extra (a closure) in; Add(Inner(Color, Fac), Extra) out."""
    g = bpy.data.node_groups.new("Outer", "ShaderNodeTree")
    g.interface.new_socket("Color", in_out='INPUT', socket_type='NodeSocketColor')
    g.interface.new_socket("Fac", in_out='INPUT', socket_type='NodeSocketFloat')
    g.interface.new_socket("Extra", in_out='INPUT', socket_type='NodeSocketShader')
    g.interface.new_socket("Shader", in_out='OUTPUT', socket_type='NodeSocketShader')
    gi, go = g.nodes.new("NodeGroupInput"), g.nodes.new("NodeGroupOutput")
    node = g.nodes.new("ShaderNodeGroup")
    node.node_tree = inner
    add = g.nodes.new("ShaderNodeAddShader")
    g.links.new(gi.outputs["Color"], node.inputs["Color"])
    g.links.new(gi.outputs["Fac"], node.inputs["Fac"])
    g.links.new(node.outputs[0], add.inputs[0])
    g.links.new(gi.outputs["Extra"], add.inputs[1])
    g.links.new(add.outputs[0], go.inputs["Shader"])
    return g


def _material(bpy):
    outer = _outer(bpy, _inner(bpy))

    def build(nt):
        node = nt.nodes.new("ShaderNodeGroup")
        node.node_tree = outer
        tc = nt.nodes.new("ShaderNodeTexCoord")
        ck = nt.nodes.new("ShaderNodeTexChecker")
        ck.inputs["Scale"].default_value = 3.0
        ck.inputs["Color1"].default_value = (0.8, 0.3, 0.1, 1.0)
        ck.inputs["Color2"].default_value = (0.1, 0.4, 0.8, 1.0)
        gr = nt.nodes.new("ShaderNodeTexGradient")
        nt.links.new(tc.outputs["UV"], ck.inputs["Vector"])
        nt.links.new(tc.outputs["UV"], gr.inputs["Vector"])
        nt.links.new(ck.outputs["Color"], node.inputs["Color"])
        nt.links.new(gr.outputs["Fac"], node.inputs["Fac"])
        gl = nt.nodes.new("ShaderNodeBsdfDiffuse")
        gl.inputs["Color"].default_value = (0.1, 0.1, 0.1, 1.0)
        nt.links.new(gl.outputs[0], node.inputs["Extra"])
        return node
    return bscenes.node_material(bpy, build, "Grouped")


def _scene(bpy, res, spp):
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, color=(0.6, 0.6, 0.6), strength=1.0)
    ob = bscenes.plane(bpy, scene, "Floor", 2.0, 0.0, _material(bpy))
    bscenes.quad_uvs(ob)
    bscenes.top_ortho_camera(bpy, scene, 2.0)
    return scene


def test_shaders_in_node_groups_agree_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    res, spp, block = 48, 16, 4
    images = render_pairs(bpy, tmp_path, lambda seed: _scene(bpy, res, spp))
    assert_agree(images, block, rel_floor=2e-3)


def test_shaders_in_node_groups_give_no_warning(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    _scene(bpy, 16, 1)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not ex.warnings, ex.warnings
