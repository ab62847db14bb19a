"""Colour attributes read by the shader program (Color Attribute and
Attribute nodes; mesh.py exports the attribute a material's program reads,
per triangle corner, the core interpolates it as Cycles does): a point-
domain float colour through Color Attribute with no name (the mesh's
default colour), a corner-domain byte colour through Attribute's Color and
Alpha, and a point-domain float through Attribute's Fac as a Mix Shader's
factor, on tiles lit by a white world alone (each pixel its albedo),
against Cycles block by block within the measured noise."""

import numpy as np

import bscenes
from kajiya_test_util import assert_agree, render_pairs

N = 5  # vertices a side of each tile's grid


def _grid(bpy, scene, name, x0, y0, material):
    verts = [(x0 + 1.8 * i / (N - 1), y0 + 1.8 * j / (N - 1), 0.0) for j in range(N) for i in range(N)]
    faces = [(j * N + i, j * N + i + 1, (j + 1) * N + i + 1, (j + 1) * N + i) for j in range(N - 1) for i in range(N - 1)]
    return bscenes.mesh(bpy, scene, name, verts, faces, material)


def _diffuse_from(bpy, name, link):
    def build(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        return link(nt, d) or d
    return bscenes.node_material(bpy, build, name)


def _scene(bpy, res, spp):
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.render.resolution_y = res // 2
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, color=(1.0, 1.0, 1.0), strength=1.0)
    rng = np.random.default_rng(5)

    # A point-domain float colour, the mesh's default: Color Attribute with no name.
    def vertex_color(nt, d):
        ca = nt.nodes.new("ShaderNodeVertexColor")
        nt.links.new(ca.outputs["Color"], d.inputs["Color"])
    ob = _grid(bpy, scene, "Point", -3.0, -1.0, _diffuse_from(bpy, "Point", vertex_color))
    attr = ob.data.color_attributes.new("Col", 'FLOAT_COLOR', 'POINT')
    px = np.ones((N * N, 4), np.float32)
    px[:, :3] = rng.choice([0.05, 0.5, 1.0], size=(N * N, 3))
    attr.data.foreach_set("color", px.ravel())
    ob.data.color_attributes.active_color = attr
    ob.data.attributes.default_color_name = "Col"

    # A corner-domain byte colour by name, its Alpha mixing it with white.
    def corner_color(nt, d):
        at = nt.nodes.new("ShaderNodeAttribute")
        at.attribute_name = "Paint"
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type = 'RGBA'
        mix.inputs["A"].default_value = (1.0, 1.0, 1.0, 1.0)
        nt.links.new(at.outputs["Alpha"], mix.inputs["Factor"])
        nt.links.new(at.outputs["Color"], mix.inputs["B"])
        nt.links.new(mix.outputs["Result"], d.inputs["Color"])
    ob = _grid(bpy, scene, "Corner", -1.0, -1.0, _diffuse_from(bpy, "Corner", corner_color))
    attr = ob.data.color_attributes.new("Paint", 'BYTE_COLOR', 'CORNER')
    n = len(ob.data.loops)
    px = np.ones((n, 4), np.float32)
    px[:, :3] = rng.choice([0.05, 0.5, 1.0], size=(n, 3))
    px[:, 3] = rng.choice([0.2, 1.0], size=n)
    attr.data.foreach_set("color", px.ravel())

    # A point-domain float as a Mix Shader's factor.
    def float_fac(nt, d):
        d.inputs["Color"].default_value = (0.9, 0.2, 0.1, 1.0)
        d2 = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d2.inputs["Color"].default_value = (0.1, 0.3, 0.9, 1.0)
        at = nt.nodes.new("ShaderNodeAttribute")
        at.attribute_name = "weight"
        mix = nt.nodes.new("ShaderNodeMixShader")
        nt.links.new(at.outputs["Fac"], mix.inputs["Fac"])
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(d2.outputs[0], mix.inputs[2])
        return mix
    ob = _grid(bpy, scene, "Float", 1.0, -1.0, _diffuse_from(bpy, "Float", float_fac))
    attr = ob.data.attributes.new("weight", 'FLOAT', 'POINT')
    attr.data.foreach_set("value", rng.uniform(0.0, 1.0, N * N).astype(np.float32))

    bscenes.top_ortho_camera(bpy, scene, 6.0)
    return scene


def test_colour_attributes_agree_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    res, spp, block = 96, 16, 4
    images = render_pairs(bpy, tmp_path, lambda seed: _scene(bpy, res, spp))
    assert_agree(images, block, rel_floor=2e-3)


def test_colour_attributes_export_only_when_read(bpy_kajiya):
    """Exported for the triangles whose material reads an attribute, zero
    elsewhere; a linked duplicate of such a mesh is flattened (the core
    reads colours of world triangles), not instanced; a mesh whose
    materials read none exports none."""
    bpy = bpy_kajiya
    from addon import export
    scene = _scene(bpy, 16, 1)
    twin = bpy.data.objects.new("PointTwin", bpy.data.objects["Point"].data)
    twin.location = (0.0, 1.5, 0.0)
    scene.collection.objects.link(twin)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 8)
    assert not ex.warnings, ex.warnings
    assert not ex.meshes and ex.colors is not None and ex.colors.shape == (len(ex.triangles), 12)
    assert len(ex.triangles) == 4 * 2 * (N - 1) ** 2
    bscenes.empty(bpy)
    bscenes.camera(bpy, bpy.context.scene, location=(0.0, 0.0, 5.0), rotation=(0.0, 0.0, 0.0))
    ob = _grid(bpy, bpy.context.scene, "Plain", 0.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    ob.data.color_attributes.new("Col", 'FLOAT_COLOR', 'POINT')
    assert export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 8).colors is None


def test_a_missing_attribute_warns_naming_it(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene, location=(0.0, 0.0, 5.0), rotation=(0.0, 0.0, 0.0))

    def link(nt, d):
        at = nt.nodes.new("ShaderNodeAttribute")
        at.attribute_name = "nowhere"
        nt.links.new(at.outputs["Color"], d.inputs["Color"])
    _grid(bpy, scene, "Bare", 0.0, 0.0, _diffuse_from(bpy, "Bare", link))
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 8)
    assert any("'nowhere'" in w and "Bare" in w for w in ex.warnings), ex.warnings


def test_the_uv_pass_keeps_the_attributes(bpy_kajiya):
    """The UV pass makes every mesh read its UVs; what the programs read
    besides (the colour attribute) stays read."""
    bpy = bpy_kajiya
    from addon import export
    scene = _scene(bpy, 16, 1)
    scene.view_layers[0].use_pass_uv = True
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 8)
    assert ex.colors is not None and np.any(ex.colors != 0.0)
