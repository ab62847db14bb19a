"""BSDF inputs other than colour and roughness from a varying node graph,
as Cycles' svm_node_closure_bsdf reads every input from its stack: the
program gives the lobes' parameters (svm.h's SVM_LOBE_PARAM) as
materials.py gives the row's constant ones. Balls of a Principled BSDF
whose Coat Weight, IOR, Sheen Weight, Anisotropic Rotation, Specular IOR
Level and Tint come from textures, and an anisotropic Glossy BSDF; then
lobes of one material with normals of their own (SVM_LOBE_NORMAL, Cycles'
closure N): a Coat Normal's bump over a smooth base, a Mix Shader of two
differently bumped BSDFs; against Cycles block by block within the
measured noise, and each compiled without a warning."""

import math

import pytest

import bscenes
from bscenes import node_material
from kajiya_test_util import agree_with_cycles

RES, SPP, BLOCK = 32, 512, 4


def _object_coords(nt):
    return nt.nodes.new("ShaderNodeTexCoord").outputs["Object"]


def _checker(nt, scale=3.0, c1=(1, 1, 1, 1), c2=(0, 0, 0, 1)):
    ch = nt.nodes.new("ShaderNodeTexChecker")
    ch.inputs["Scale"].default_value = scale
    ch.inputs["Color1"].default_value, ch.inputs["Color2"].default_value = c1, c2
    nt.links.new(_object_coords(nt), ch.inputs["Vector"])
    return ch


def _ranged(nt, out, lo, hi):
    """out (a 0..1 factor) mapped to lo..hi."""
    mr = nt.nodes.new("ShaderNodeMapRange")
    mr.inputs["To Min"].default_value, mr.inputs["To Max"].default_value = lo, hi
    nt.links.new(out, mr.inputs["Value"])
    return mr.outputs["Result"]


def _gradient(nt):
    g = nt.nodes.new("ShaderNodeTexGradient")
    mp = nt.nodes.new("ShaderNodeMapping")
    mp.inputs["Location"].default_value = (0.5, 0.5, 0.0)
    mp.inputs["Scale"].default_value = (0.5, 0.5, 0.5)
    nt.links.new(_object_coords(nt), mp.inputs["Vector"])
    nt.links.new(mp.outputs["Vector"], g.inputs["Vector"])
    return g.outputs["Fac"]


def _noise(nt):
    n = nt.nodes.new("ShaderNodeTexNoise")
    n.inputs["Scale"].default_value = 2.0
    nt.links.new(_object_coords(nt), n.inputs["Vector"])
    return n.outputs["Fac"]


def _tilt(nt, distance, noise=0.0):
    """A Bump node's Normal from the height x (object space) times distance:
    the plane's normal tilted about its y axis by atan(distance), plus a
    Noise Texture's height of strength `noise`."""
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(_object_coords(nt), sep.inputs["Vector"])
    h = sep.outputs["X"]
    if noise:
        add = nt.nodes.new("ShaderNodeMath")
        add.operation = 'MULTIPLY_ADD'
        nt.links.new(_noise(nt), add.inputs[0])
        add.inputs[1].default_value = noise
        nt.links.new(h, add.inputs[2])
        h = add.outputs[0]
    b = nt.nodes.new("ShaderNodeBump")
    b.inputs["Distance"].default_value = distance
    nt.links.new(h, b.inputs["Height"])
    return b.outputs["Normal"]


def _principled(nt, **inputs):
    p = nt.nodes.new("ShaderNodeBsdfPrincipled")
    for name, value in inputs.items():
        p.inputs[name.replace("_", " ")].default_value = value
    return p


def material(bpy, case):
    def build(nt):
        if case == "coat":
            p = _principled(nt, Base_Color=(0.7, 0.15, 0.1, 1), Roughness=0.5, Coat_Tint=(0.7, 0.85, 1.0, 1))
            nt.links.new(_checker(nt).outputs["Fac"], p.inputs["Coat Weight"])
            nt.links.new(_ranged(nt, _gradient(nt), 0.02, 0.4), p.inputs["Coat Roughness"])
            nt.links.new(_ranged(nt, _noise(nt), 1.3, 2.2), p.inputs["Coat IOR"])
        elif case == "glass":
            p = _principled(nt, Base_Color=(0.9, 0.95, 0.8, 1), Roughness=0.2, Transmission_Weight=1.0)
            nt.links.new(_ranged(nt, _gradient(nt), 1.1, 1.9), p.inputs["IOR"])
        elif case == "sheen":
            p = _principled(nt, Base_Color=(0.15, 0.2, 0.5, 1), Roughness=0.6, Sheen_Roughness=0.3)
            nt.links.new(_ranged(nt, _noise(nt), 0.0, 1.0), p.inputs["Sheen Weight"])
            nt.links.new(_checker(nt, 2.0, (1.0, 0.8, 0.3, 1), (0.3, 1.0, 0.6, 1)).outputs["Color"],
                         p.inputs["Sheen Tint"])
            nt.links.new(_ranged(nt, _gradient(nt), 0.1, 0.9), p.inputs["Sheen Roughness"])
        elif case == "anisotropic":
            p = _principled(nt, Base_Color=(0.9, 0.6, 0.3, 1), Metallic=1.0, Roughness=0.4,
                            Specular_Tint=(1.0, 0.7, 0.5, 1))
            nt.links.new(_ranged(nt, _checker(nt).outputs["Fac"], 0.2, 0.9), p.inputs["Anisotropic"])
            nt.links.new(_gradient(nt), p.inputs["Anisotropic Rotation"])
        elif case == "specular":
            p = _principled(nt, Base_Color=(0.1, 0.3, 0.1, 1), Roughness=0.25, IOR=1.6)
            ch = _checker(nt, 3.0, (1.0, 0.5, 0.2, 1), (0.4, 0.8, 1.0, 1))
            nt.links.new(ch.outputs["Color"], p.inputs["Specular Tint"])
            nt.links.new(_ranged(nt, ch.outputs["Fac"], 0.2, 1.0), p.inputs["Specular IOR Level"])
        elif case == "coat-normal":
            p = _principled(nt, Base_Color=(0.6, 0.1, 0.1, 1), Roughness=0.5, Coat_Weight=1.0, Coat_Roughness=0.15)
            nt.links.new(_tilt(nt, 0.3, 0.1), p.inputs["Coat Normal"])
        elif case == "mix-normals":
            p = nt.nodes.new("ShaderNodeMixShader")
            p.inputs["Fac"].default_value = 0.5
            g = nt.nodes.new("ShaderNodeBsdfGlossy")
            g.inputs["Color"].default_value = (0.9, 0.8, 0.6, 1)
            g.inputs["Roughness"].default_value = 0.2
            nt.links.new(_tilt(nt, 0.3), g.inputs["Normal"])
            d = nt.nodes.new("ShaderNodeBsdfDiffuse")
            d.inputs["Color"].default_value = (0.9, 0.9, 0.9, 1)
            nt.links.new(_tilt(nt, -0.15), d.inputs["Normal"])
            nt.links.new(g.outputs[0], p.inputs[1])
            nt.links.new(d.outputs[0], p.inputs[2])
        else:  # "glossy": the Glossy BSDF's Anisotropy and Rotation
            p = nt.nodes.new("ShaderNodeBsdfAnisotropic" if "ShaderNodeBsdfAnisotropic" in dir(bpy.types)
                             else "ShaderNodeBsdfGlossy")
            p.inputs["Color"].default_value = (0.9, 0.6, 0.3, 1)
            p.inputs["Roughness"].default_value = 0.4
            nt.links.new(_ranged(nt, _noise(nt), -0.9, 0.9), p.inputs["Anisotropy"])
            nt.links.new(_gradient(nt), p.inputs["Rotation"])
        return p
    return node_material(bpy, build, case)


CASES = ["coat", "glass", "sheen", "anisotropic", "specular", "glossy", "coat-normal", "mix-normals"]


def ball_scene(bpy, case, seed):
    scene = bscenes.ball_stage(bpy, RES, SPP, seed, bounces=8)
    from test_anisotropic_cycles import ball
    ball(bpy, scene, material(bpy, case))
    return scene


def plane_scene(bpy, case, seed):
    """A plane of the material seen at a slant, a lamp at the camera's
    mirror point: the lamp's highlight moves with the glossy lobe's normal."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    scene.kajiya.glossy_model = 'CYCLES'
    scene.kajiya.seed = scene.cycles.seed = seed
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.cycles.sample_clamp_direct = 0.0
    bscenes.world(bpy, scene, color=(0.1, 0.12, 0.15), strength=1.0)
    bscenes.camera(bpy, scene, location=(0, -2.2, 1.6), rotation=(math.radians(54), 0, 0), lens=35.0)
    bscenes.mesh(bpy, scene, "Lamp", [(-0.6, 2.2, 2.2), (0.6, 2.2, 2.2), (0.6, 2.2, 1.0), (-0.6, 2.2, 1.0)],
                 [(0, 1, 2, 3)], bscenes.emission(bpy, 6.0))
    bscenes.plane(bpy, scene, "Plane", 3.0, 0.0, material(bpy, case))
    return scene


@pytest.mark.parametrize("case", CASES)
def test_varying_closure_inputs_compile_without_a_warning(bpy_kajiya, case):
    """Each case compiles into a program with lobe parameters and no
    warning; the row keeps the lobes a constant value of each would give."""
    bpy = bpy_kajiya
    import addon._core as K
    from addon.export import materials, shader_graph
    bscenes.empty(bpy)
    row, problems, program = shader_graph.compile_material(material(bpy, case), K.LOBE_MICROFACET,
                                                           materials.TextureRegistry())
    assert problems == [], problems
    words = program.words
    assert words is not None
    code = words[shader_graph.HEADER_WORDS + int(words[1]):]
    if case == "coat":
        # The thesis's Glossy Models keep the Principled's layers constant, warned.
        _, problems, _ = shader_graph.compile_material(material(bpy, case), K.LOBE_PHONG,
                                                       materials.TextureRegistry())
        assert any("Coat Weight from a varying node graph" in p for p in problems), problems
    if "normal" in case:
        assert shader_graph.LOBE_NORMAL in code
    else:
        assert shader_graph.LOBE_PARAM in code or shader_graph.LOBE_PARAM3 in code


@pytest.mark.parametrize("case", CASES)
def test_varying_closure_inputs_agree_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    build = plane_scene if "normal" in case else ball_scene
    agree_with_cycles(bpy, tmp_path, lambda seed: build(bpy, case, seed), BLOCK, len(CASES), case)
