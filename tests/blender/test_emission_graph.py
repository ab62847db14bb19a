"""Emission driven by a node graph (shader_graph's emission register, the
core's SVM_HEADER_EMISSION) against Cycles: an Image Texture into an
Emission's Color and into a Principled's Emission Color (as Blender's glTF
importer builds an emissive texture), a procedural Strength, an Emission
under a Mix Shader whose factor varies, a Light Path "Is Camera Ray" mix of
two emissions, an Add of a constant and a textured emission, and a
Principled's emission under a varying Alpha. Each
emitter is seen by the camera and lights the floor around it (shadow rays
evaluate it at the sampled point, BSDF rays at their hit); Kajiya and
Cycles agree block by block within their measured noise."""

import numpy as np

import bscenes
from kajiya_test_util import assert_agree, render_pairs

TEXELS = 4


def _image(bpy):
    """Texels of full-range jumps in every channel: a mean colour would not pass."""
    rng = np.random.default_rng(3)
    px = np.ones((TEXELS, TEXELS, 4), np.float32)
    px[..., :3] = rng.choice([0.0, 0.25, 1.0], size=(TEXELS, TEXELS, 3))
    img = bpy.data.images.new("Emissive", TEXELS, TEXELS)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def _tex(nt, image):
    t = nt.nodes.new("ShaderNodeTexImage")
    t.image, t.interpolation = image, 'Closest'
    return t


def _emission(nt, color=(1.0, 1.0, 1.0), strength=3.0):
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (*color, 1.0)
    e.inputs["Strength"].default_value = strength
    return e


def _builders(image):
    def textured_emission(nt):
        e = _emission(nt)
        nt.links.new(_tex(nt, image).outputs["Color"], e.inputs["Color"])
        return e

    def gltf_principled(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        p.inputs["Base Color"].default_value = (0.2, 0.2, 0.2, 1.0)
        p.inputs["Emission Strength"].default_value = 2.5
        nt.links.new(_tex(nt, image).outputs["Color"], p.inputs["Emission Color"])
        return p

    def procedural_strength(nt):
        e = _emission(nt, (1.0, 0.6, 0.2))
        ck = nt.nodes.new("ShaderNodeTexChecker")
        ck.inputs["Scale"].default_value = 3.0
        m = nt.nodes.new("ShaderNodeMath")
        m.operation = 'MULTIPLY'
        m.inputs[1].default_value = 5.0
        nt.links.new(ck.outputs["Fac"], m.inputs[0])
        nt.links.new(m.outputs[0], e.inputs["Strength"])
        return e

    def varying_mix(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        g = nt.nodes.new("ShaderNodeTexGradient")
        tc = nt.nodes.new("ShaderNodeTexCoord")
        nt.links.new(tc.outputs["UV"], g.inputs["Vector"])
        nt.links.new(g.outputs["Fac"], mix.inputs["Fac"])
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(_emission(nt, (0.3, 0.5, 1.0), 4.0).outputs[0], mix.inputs[2])
        return mix

    def camera_ray_mix(nt):
        # The camera sees red; everything else, the floor's light included, blue.
        mix = nt.nodes.new("ShaderNodeMixShader")
        lp = nt.nodes.new("ShaderNodeLightPath")
        nt.links.new(lp.outputs["Is Camera Ray"], mix.inputs["Fac"])
        nt.links.new(_emission(nt, (0.1, 0.2, 1.0), 3.0).outputs[0], mix.inputs[1])
        nt.links.new(_emission(nt, (1.0, 0.1, 0.1), 3.0).outputs[0], mix.inputs[2])
        return mix

    def constant_plus_textured(nt):
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(_emission(nt, (0.2, 0.2, 0.2), 2.0).outputs[0], add.inputs[0])
        nt.links.new(textured_emission(nt).outputs[0], add.inputs[1])
        return add
    def principled_alpha(nt):
        # Cycles' Principled: every closure, emission too, times alpha (a Gradient here).
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        p.inputs["Emission Color"].default_value = (1.0, 0.8, 0.3, 1.0)
        p.inputs["Emission Strength"].default_value = 3.0
        g = nt.nodes.new("ShaderNodeTexGradient")
        nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], g.inputs["Vector"])
        nt.links.new(g.outputs["Fac"], p.inputs["Alpha"])
        return p
    return [textured_emission, gltf_principled, procedural_strength, varying_mix, camera_ray_mix,
            constant_plus_textured, principled_alpha]


def _scene(bpy, res, spp):
    """Seven emissive tiles (1.2 square, mapped 0..1 in UV) at height 0.25
    over a grey floor, in a 4 x 2 grid of cells 2 wide, seen straight down."""
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.render.resolution_y = res // 2
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, color=(0.0, 0.0, 0.0), strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 8.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6), "Floor"))
    for i, build in enumerate(_builders(_image(bpy))):
        x0, y0, s = -4.0 + 2.0 * (i % 4) + 0.4, -2.0 + 2.0 * (i // 4) + 0.4, 1.2
        ob = bscenes.mesh(bpy, scene, f"Tile{i}", [(x0, y0, 0.25), (x0 + s, y0, 0.25), (x0 + s, y0 + s, 0.25),
                                                   (x0, y0 + s, 0.25)], [(0, 1, 2, 3)],
                          bscenes.node_material(bpy, build, f"Tile{i}"))
        bscenes.quad_uvs(ob)
    bscenes.top_ortho_camera(bpy, scene, 8.0)
    return scene


def test_graph_driven_emission_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    res, spp, block = 128, 64, 4
    images = render_pairs(bpy, tmp_path, lambda seed: _scene(bpy, res, spp))
    assert_agree(images, block, rel_floor=2e-3)


def test_graph_driven_emission_gives_no_warning(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    _scene(bpy, 32, 1)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 32, 16)
    assert not [w for w in ex.warnings if "Tile" in w], ex.warnings
