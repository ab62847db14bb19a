"""Principled inputs that split its weight between lobes, driven by a node
graph: Metallic (as a glTF metallicRoughness texture feeds it, through
Separate Color) and Transmission Weight. Cycles' Principled is linear in
both, so the compiler treats each as a Mix Shader's factor over the lobes
it weighs. A floor of each, at a slant under a sky and a sun, against
Cycles block by block within the measured noise."""

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, render_pairs


def _image(bpy):
    """A Non-Color metallicRoughness image: metallic (blue) 0, 0.5 or 1 per
    texel, roughness (green) 0.2 to 0.6."""
    rng = np.random.default_rng(11)
    px = np.ones((4, 4, 4), np.float32)
    px[..., 2] = rng.choice([0.0, 0.5, 1.0], size=(4, 4))
    px[..., 1] = rng.choice([0.2, 0.4, 0.6], size=(4, 4))
    px[..., 0] = 0.0
    img = bpy.data.images.new("MetallicRoughness", 4, 4, float_buffer=True)
    img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def _material(bpy, which):
    def build(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        p.inputs["Base Color"].default_value = (0.9, 0.45, 0.15, 1.0)
        if which == "metallic":
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image, tex.interpolation = _image(bpy), 'Closest'
            sep = nt.nodes.new("ShaderNodeSeparateColor")
            nt.links.new(tex.outputs["Color"], sep.inputs["Color"])
            nt.links.new(sep.outputs["Blue"], p.inputs["Metallic"])
            nt.links.new(sep.outputs["Green"], p.inputs["Roughness"])
        else:
            p.inputs["Roughness"].default_value = 0.3
            g = nt.nodes.new("ShaderNodeTexGradient")
            nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], g.inputs["Vector"])
            nt.links.new(g.outputs["Fac"], p.inputs["Transmission Weight"])
        return p
    return bscenes.node_material(bpy, build, which)


def _scene(bpy, res, spp, which):
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.kajiya.glossy_model = 'CYCLES'
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    bscenes.world(bpy, scene, color=(0.6, 0.7, 0.9), strength=1.0)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    sun.data.energy, sun.data.angle = 3.0, 0.1
    sun.rotation_euler = (0.5, 0.2, 0.0)
    scene.collection.objects.link(sun)
    ob = bscenes.plane(bpy, scene, "Floor", 2.0, 0.0, _material(bpy, which))
    bscenes.quad_uvs(ob)
    bscenes.camera(bpy, scene, location=(0.0, -1.6, 1.3), rotation=(0.9, 0.0, 0.0), lens=30.0)
    return scene


@pytest.mark.parametrize("which", ["metallic", "transmission"])
def test_a_varying_split_agrees_with_cycles(bpy_kajiya, tmp_path, which):
    bpy = bpy_kajiya
    res, spp, block = 32, 256, 4
    images = render_pairs(bpy, tmp_path, lambda seed: _scene(bpy, res, spp, which))
    assert_agree(images, block, rel_floor=2e-3)


@pytest.mark.parametrize("which", ["metallic", "transmission"])
def test_a_varying_split_compiles_without_a_warning(bpy_kajiya, which):
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya
    bscenes.empty(bpy)
    for lobe in (K.LOBE_MICROFACET, K.LOBE_PHONG):
        _, problems, program = shader_graph.compile_material(_material(bpy, which), lobe, materials.TextureRegistry())
        # (The thesis's models have no rough transmission: that one warning stays.)
        assert program.words is not None and all("rough transmission" in p for p in problems), problems
