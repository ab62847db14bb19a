"""View layers: each renders into its own layer of the result, with its own
passes, as Cycles renders them."""

import numpy as np

import bscenes
from kajiya_test_util import render_to_array


def two_layer_scene(bpy):
    """A cube in its own collection and a world: layer Front sees the cube,
    layer Back has that collection excluded and writes Depth as well."""
    scene = bscenes.empty(bpy, res=16, samples=4)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)
    coll = bpy.data.collections.new("Cube")
    scene.collection.children.link(coll)
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.8, 0.2, 0.2)))
    for c in cube.users_collection:
        c.objects.unlink(cube)
    coll.objects.link(cube)
    a = scene.view_layers[0]
    a.name = "Front"
    b = scene.view_layers.new("Back")
    b.layer_collection.children["Cube"].exclude = True
    b.use_pass_z = True
    return scene


def layer_image(bpy, tmp_path, scene, layer, tag, engine="KAJIYA"):
    """One view layer of the render, read through the compositor's Render
    Layers node set to that layer."""
    tree = bpy.data.node_groups.new("Layer", "CompositorNodeTree")
    scene.compositing_node_group = tree
    scene.render.use_compositing = True
    tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    node = tree.nodes.new("CompositorNodeRLayers")
    node.layer = layer
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(node.outputs["Image"], out.inputs[0])
    try:
        return render_to_array(bpy, str(tmp_path / f"{tag}.exr"), engine)
    finally:
        scene.compositing_node_group = None
        scene.render.use_compositing = False


def test_each_view_layer_renders_into_its_own_layer(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = two_layer_scene(bpy)
    both_a = layer_image(bpy, tmp_path, scene, "Front", "both_a")
    both_b = layer_image(bpy, tmp_path, scene, "Back", "both_b")
    # Each layer alone (the other not Use for Rendering): the same pixels.
    scene.view_layers["Back"].use = False
    only_a = layer_image(bpy, tmp_path, scene, "Front", "only_a")
    scene.view_layers["Back"].use = True
    scene.view_layers["Front"].use = False
    only_b = layer_image(bpy, tmp_path, scene, "Back", "only_b")
    scene.view_layers["Front"].use = True
    # Render Single Layer: Blender still asks for Back, which must not land in Front.
    scene.render.use_single_layer = True
    single_a = layer_image(bpy, tmp_path, scene, "Front", "single_a")
    scene.render.use_single_layer = False
    np.testing.assert_array_equal(single_a, only_a)
    assert only_a[..., :3].max() > 0 and only_b[..., :3].max() > 0
    assert not np.array_equal(only_a, only_b)  # the cube is in Front only
    np.testing.assert_array_equal(both_a, only_a)
    np.testing.assert_array_equal(both_b, only_b)


def test_each_layer_offers_the_compositor_the_passes_cycles_offers(bpy_kajiya):
    """The Render Layers node of each layer has the outputs Cycles gives it
    (per-layer passes: Depth on Back only)."""
    bpy = bpy_kajiya
    scene = two_layer_scene(bpy)
    tree = bpy.data.node_groups.new("Layer", "CompositorNodeTree")
    scene.compositing_node_group = tree
    node = tree.nodes.new("CompositorNodeRLayers")
    outputs = {}
    for engine in ("KAJIYA", "CYCLES"):
        scene.render.engine = engine
        for layer in ("Front", "Back"):
            node.layer = layer
            scene.view_layers[layer].update_render_passes()
            outputs[engine, layer] = sorted(o.name for o in node.outputs if o.enabled)
    scene.compositing_node_group = None
    assert outputs["KAJIYA", "Front"] == outputs["CYCLES", "Front"]
    assert outputs["KAJIYA", "Back"] == outputs["CYCLES", "Back"]
    assert "Depth" in outputs["KAJIYA", "Back"] and "Depth" not in outputs["KAJIYA", "Front"]
