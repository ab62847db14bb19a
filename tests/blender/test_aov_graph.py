"""Shader AOVs whose input varies over the surface (an AOV Output fed by a
node graph, one inside a node group) against Cycles' passes: each engine
twice with independent seeds, 4x4 block means within the measured noise
(kajiya_test_util.block_z), Sidak-corrected."""

import numpy as np

from kajiya_test_util import assert_agree, render_to_array
from test_id_passes import ortho_tiles
from test_passes import route_pass

BLOCK = 4


def _aov(nt, name, socket, source):
    out = nt.nodes.new("ShaderNodeOutputAOV")
    out.aov_name = name
    nt.links.new(source, out.inputs[socket])
    return out


def _scene(bpy, samples):
    """ortho_tiles with a value AOV 'mask' and a colour AOV 'tint': on Left
    (M1, whose surface reads no UVs) mask from the world x, tint the UV map;
    on Right (M2) both inside a node group fed by the position's z; on the
    instanced tiles (M3) a Gradient Texture of the instance's Object
    coordinates and the position scaled. None of the surfaces varies."""
    scene = ortho_tiles(bpy, res=16, samples=samples)
    bpy.data.objects["Left"].data.uv_layers.new(name="UVMap")  # the quad's corners at 0 and 1
    vl = scene.view_layers[0]
    for name, kind in (("mask", 'VALUE'), ("tint", 'COLOR')):
        aov = vl.aovs.add()
        aov.name, aov.type = name, kind
    nt = bpy.data.materials["M1"].node_tree
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(nt.nodes.new("ShaderNodeNewGeometry").outputs["Position"], sep.inputs[0])
    math_node = nt.nodes.new("ShaderNodeMath")
    math_node.operation = 'MULTIPLY_ADD'
    math_node.inputs[1].default_value, math_node.inputs[2].default_value = -0.3, 0.2
    nt.links.new(sep.outputs["X"], math_node.inputs[0])
    _aov(nt, "mask", "Value", math_node.outputs[0])
    _aov(nt, "tint", "Color", nt.nodes.new("ShaderNodeTexCoord").outputs["UV"])

    group = bpy.data.node_groups.new("AovGroup", "ShaderNodeTree")
    group.interface.new_socket("Height", in_out='INPUT', socket_type='NodeSocketFloat')
    gin = group.nodes.new("NodeGroupInput")
    _aov(group, "mask", "Value", gin.outputs["Height"])
    _aov(group, "tint", "Color", gin.outputs["Height"])
    nt = bpy.data.materials["M2"].node_tree
    node = nt.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(nt.nodes.new("ShaderNodeNewGeometry").outputs["Position"], sep.inputs[0])
    nt.links.new(sep.outputs["Z"], node.inputs["Height"])

    nt = bpy.data.materials["M3"].node_tree
    grad = nt.nodes.new("ShaderNodeTexGradient")
    nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Object"], grad.inputs["Vector"])
    _aov(nt, "mask", "Value", grad.outputs["Fac"])
    scale = nt.nodes.new("ShaderNodeVectorMath")
    scale.operation = 'SCALE'
    scale.inputs["Scale"].default_value = 0.4
    nt.links.new(nt.nodes.new("ShaderNodeNewGeometry").outputs["Position"], scale.inputs[0])
    _aov(nt, "tint", "Color", scale.outputs["Vector"])
    return scene


def test_varying_shader_aovs_agree_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = _scene(bpy, 64)
    for name in ("mask", "tint"):
        route_pass(bpy, scene, name)
        images = {}
        for engine in ("KAJIYA", "CYCLES"):
            for seed in (1, 2):
                scene.kajiya.seed = scene.cycles.seed = seed
                path = str(tmp_path / f"{name}_{engine}{seed}.exr")
                images[engine, seed] = render_to_array(bpy, path, engine)[..., :3]
        kajiya = images["KAJIYA", 1]
        # Every material writes something that varies (the world nothing).
        for cols in (slice(0, 8), slice(8, 12)):
            assert kajiya[1:15, cols, 0].std() > 0.05, (name, cols)
        assert kajiya[9:15, 12:16, 0].std() > 0.02, name
        np.testing.assert_array_equal(kajiya[:7, 12:], 0.0)
        assert_agree(images, BLOCK, n_tests=2 * (16 // BLOCK) ** 2 * 3, rel_floor=1e-3)


def test_object_info_material_index_is_the_materials_pass_index(bpy_kajiya, tmp_path):
    """Object Info's Material Index into a value AOV on every material: each
    pixel its material's pass_index (3, 7, 2; the world 0), as Cycles'."""
    bpy = bpy_kajiya
    scene = ortho_tiles(bpy, res=16, samples=4)
    aov = scene.view_layers[0].aovs.add()
    aov.name, aov.type = "index", 'VALUE'
    for name in ("M1", "M2", "M3"):
        nt = bpy.data.materials[name].node_tree
        _aov(nt, "index", "Value", nt.nodes.new("ShaderNodeObjectInfo").outputs["Material Index"])
    route_pass(bpy, scene, "index")
    got = {e: render_to_array(bpy, str(tmp_path / f"index_{e}.exr"), e)[..., 0] for e in ("KAJIYA", "CYCLES")}
    want = np.zeros((16, 16), np.float32)
    want[:, :8], want[:, 8:12], want[8:, 12:] = 3, 7, 2
    np.testing.assert_array_equal(got["CYCLES"], want)
    np.testing.assert_array_equal(got["KAJIYA"], want)
