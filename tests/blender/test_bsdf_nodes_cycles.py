"""Shader nodes that were rendered as grey diffuse, against Cycles block by
block within the measured noise: the Translucent BSDF (a thin leaf card lit
from behind by a sun; a Mix of Diffuse and Translucent, the classic leaf
material), the Sheen BSDF (Microfiber, Ashikhmin, a varying Roughness,
on a cloth ball) and the Metallic BSDF (F82 and Physical Conductor over
the three distributions, anisotropic or not, on a ball)."""

import math

import pytest

import bscenes
from bscenes import node_material
from kajiya_test_util import agree_with_cycles

RES, SPP, BLOCK = 32, 512, 4
LEAF = (0.25, 0.6, 0.1, 1.0)


def translucent(nt, color=LEAF):
    t = nt.nodes.new("ShaderNodeBsdfTranslucent")
    t.inputs["Color"].default_value = color
    return t


def leaf_material(bpy, case):
    def build(nt):
        if case == "translucent":
            return translucent(nt)
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.4
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.15, 0.4, 0.05, 1.0)
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(translucent(nt).outputs[0], mix.inputs[2])
        return mix
    return node_material(bpy, build, case)


def leaf_scene(bpy, case, seed):
    """A card tilted toward the camera, a sun behind it (below, at a slant),
    a diffuse block in front of it that the card's transmitted and reflected
    light reaches, a dim world."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    scene.kajiya.seed = scene.cycles.seed = seed
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 6
    scene.cycles.sample_clamp_direct = 0.0
    bscenes.world(bpy, scene, color=(0.05, 0.06, 0.08), strength=1.0)
    bscenes.camera(bpy, scene, location=(0, -3.2, 2.2), rotation=(math.radians(55), 0, 0), lens=40.0)
    card = bscenes.plane(bpy, scene, "Leaf", 2.0, 0.0, leaf_material(bpy, case))
    card.rotation_euler = (math.radians(35), 0, 0)
    bscenes.cube(bpy, scene, "Block", bscenes.diffuse(bpy, (0.7, 0.7, 0.7), "Block"), size=0.5).location = (0.9, 0.2, 0.5)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    sun.data.energy = 3.0
    # A sun shines along its -Z: rotated 150 deg about x it shines upward, from behind the card.
    sun.rotation_euler = (math.radians(150), math.radians(20), 0)
    scene.collection.objects.link(sun)
    return scene


LEAF_CASES = ["translucent", "leaf-mix"]


def compiled(bpy, material):
    """The material's compiled row and program, with no warning; the kinds of its lobes."""
    import addon._core as K
    from addon.export import materials, shader_graph
    row, problems, program = shader_graph.compile_material(material, K.LOBE_MICROFACET, materials.TextureRegistry())
    assert problems == [], problems
    return row, program, [int(row[4 + K.LOBE_FLOATS * i]) for i in range(int(row[3]))]


@pytest.mark.parametrize("case", LEAF_CASES)
def test_translucent_compiles_without_a_warning(bpy_kajiya, case):
    bpy = bpy_kajiya
    import addon._core as K
    from addon.export import materials
    bscenes.empty(bpy)
    row, problems = materials.convert(leaf_material(bpy, case), K.LOBE_MICROFACET)
    assert problems == [], problems
    kinds = [int(row[4 + K.LOBE_FLOATS * i]) for i in range(int(row[3]))]
    assert K.LOBE_TRANSLUCENT in kinds


@pytest.mark.parametrize("case", LEAF_CASES)
def test_translucent_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    images = agree_with_cycles(bpy, tmp_path, lambda seed: leaf_scene(bpy, case, seed), BLOCK,
                               len(LEAF_CASES), case)
    # The card fills much of the view and its far side's sun shows through:
    # green well above the world's 0.06 (a card rendered as grey diffuse
    # facing away from the sun would be near it).
    card = images["CYCLES", 1][..., 1] > 0.08
    print(case, "lit share", card.mean(), "mean", images["CYCLES", 1][..., :3].mean(axis=(0, 1)),
          images["KAJIYA", 1][..., :3].mean(axis=(0, 1)))
    assert card.mean() > 0.2



def light_path_world(bpy, scene):
    """A world of strength 2 x Is Diffuse Ray + 0.5 x Is Glossy Ray + 0.1,
    reached by BSDF rays only (Cycles' Sampling None, Kajiya's 0 shadow
    rays: light samples see the world as an emission ray, so their MIS
    weights, which differ between the engines, would change the mean):
    what a Translucent BSDF's ray (Cycles' PATH_RAY_DIFFUSE |
    PATH_RAY_TRANSMIT) sees differs from a glass ray's."""
    w = bscenes.world(bpy, scene, color=(1.0, 1.0, 1.0))
    w.cycles.sampling_method = 'NONE'
    nt = w.node_tree
    lp = nt.nodes.new("ShaderNodeLightPath")
    a = nt.nodes.new("ShaderNodeMath")
    a.operation = 'MULTIPLY_ADD'
    nt.links.new(lp.outputs["Is Diffuse Ray"], a.inputs[0])
    a.inputs[1].default_value = 2.0
    b = nt.nodes.new("ShaderNodeMath")
    b.operation = 'MULTIPLY_ADD'
    nt.links.new(lp.outputs["Is Glossy Ray"], b.inputs[0])
    b.inputs[1].default_value = 0.5
    b.inputs[2].default_value = 0.1
    nt.links.new(b.outputs[0], a.inputs[2])
    nt.links.new(a.outputs[0], nt.nodes["Background"].inputs["Strength"])


def test_translucent_ray_is_diffuse_to_the_light_path_node(bpy_kajiya, tmp_path):
    """A translucent card over a Light Path world, seen from above: through
    the card the world shows its Is Diffuse Ray strength, as in Cycles (it
    showed the Is Glossy Ray one: ratio 0.47)."""
    bpy = bpy_kajiya

    def build(seed):
        scene = bscenes.empty(bpy, res=RES, samples=SPP)
        scene.kajiya.seed = scene.cycles.seed = seed
        scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
        scene.cycles.sample_clamp_direct = 0.0
        light_path_world(bpy, scene)
        scene.kajiya.shadow_rays = 0
        bscenes.top_ortho_camera(bpy, scene, 3.0)
        bscenes.plane(bpy, scene, "Leaf", 2.0, 0.0, leaf_material(bpy, "translucent"))
        return scene
    agree_with_cycles(bpy, tmp_path, build, BLOCK, 1, "light path")

# ---- the Sheen BSDF ------------------------------------------------------------

def sheen_material(bpy, case):
    """A Mix of a dark Diffuse and a Sheen BSDF of the case's distribution
    (a cloth ball); "sheen-varying" has a Roughness from a Gradient."""
    def build(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.6
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.1, 0.05, 0.2, 1.0)
        s = nt.nodes.new("ShaderNodeBsdfSheen")
        s.distribution = 'ASHIKHMIN' if case == "ashikhmin" else 'MICROFIBER'
        s.inputs["Color"].default_value = (0.9, 0.7, 1.0, 1.0)
        s.inputs["Roughness"].default_value = 0.3
        if case == "microfiber-varying":
            g = nt.nodes.new("ShaderNodeTexGradient")
            nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["Object"], g.inputs["Vector"])
            nt.links.new(g.outputs["Fac"], s.inputs["Roughness"])
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(s.outputs[0], mix.inputs[2])
        return mix
    return node_material(bpy, build, case)


def ball_scene(bpy, mat, seed):
    scene = bscenes.ball_stage(bpy, RES, SPP, seed, bounces=8)
    from test_anisotropic_cycles import ball
    ball(bpy, scene, mat(bpy))
    return scene


SHEEN_CASES = ["microfiber", "ashikhmin", "microfiber-varying"]


@pytest.mark.parametrize("case", SHEEN_CASES)
def test_sheen_compiles_without_a_warning(bpy_kajiya, case):
    bpy = bpy_kajiya
    import addon._core as K
    from addon.export import shader_graph
    bscenes.empty(bpy)
    row, program, kinds = compiled(bpy, sheen_material(bpy, case))
    assert (K.LOBE_VELVET if case == "ashikhmin" else K.LOBE_SHEEN) in kinds
    if case == "microfiber-varying":
        words = program.words
        assert words is not None
        assert shader_graph.LOBE_PARAM in words[shader_graph.HEADER_WORDS + int(words[1]):]


@pytest.mark.parametrize("case", SHEEN_CASES)
def test_sheen_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    agree_with_cycles(bpy, tmp_path, lambda seed: ball_scene(bpy, lambda b: sheen_material(b, case), seed), BLOCK,
                      len(SHEEN_CASES), case)


# ---- the Metallic BSDF (Blender 4.3+) -------------------------------------------

METALLIC_CASES = {
    "f82-multiggx": dict(fresnel_type='F82', distribution='MULTI_GGX', Roughness=0.35),
    "f82-beckmann-aniso": dict(fresnel_type='F82', distribution='BECKMANN', Roughness=0.3, Anisotropy=0.6,
                               Rotation=0.15, Edge_Tint=(1.0, 0.6, 0.3, 1.0)),
    "conductor-ggx": dict(fresnel_type='PHYSICAL_CONDUCTOR', distribution='GGX', Roughness=0.3,
                          IOR=(0.18, 0.42, 1.37), Extinction=(3.42, 2.35, 1.77)),  # gold
    "conductor-multiggx-aniso": dict(fresnel_type='PHYSICAL_CONDUCTOR', distribution='MULTI_GGX', Roughness=0.5,
                                     Anisotropy=0.5),
}


def metallic_material(bpy, case):
    def build(nt):
        n = nt.nodes.new("ShaderNodeBsdfMetallic")
        for key, value in METALLIC_CASES[case].items():
            if key in ("fresnel_type", "distribution"):
                setattr(n, key, value)
            else:
                n.inputs[key.replace("_", " ")].default_value = value
        if METALLIC_CASES[case]["fresnel_type"] == "F82":
            n.inputs["Base Color"].default_value = (0.9, 0.65, 0.35, 1.0)
        return n
    return node_material(bpy, build, case)


@pytest.mark.parametrize("case", list(METALLIC_CASES))
def test_metallic_compiles_without_a_warning(bpy_kajiya, case):
    bpy = bpy_kajiya
    import addon._core as K
    bscenes.empty(bpy)
    row, _, _ = compiled(bpy, metallic_material(bpy, case))
    flags = int(row[4 + 7])
    want = K.MF_FRESNEL_CONDUCTOR if "conductor" in case else K.MF_FRESNEL_F82
    assert int(row[4]) == K.LOBE_MICROFACET and flags & want
    assert bool(flags & K.MF_BECKMANN) == ("beckmann" in case)
    assert bool(flags & K.MF_MULTISCATTER) == ("multiggx" in case)


@pytest.mark.parametrize("case", list(METALLIC_CASES))
def test_metallic_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    agree_with_cycles(bpy, tmp_path, lambda seed: ball_scene(bpy, lambda b: metallic_material(b, case), seed), BLOCK,
                      len(METALLIC_CASES), case)


def test_metallic_thin_film_is_warned(bpy_kajiya):
    bpy = bpy_kajiya
    import addon._core as K
    from addon.export import materials, shader_graph
    bscenes.empty(bpy)

    def build(nt):
        n = nt.nodes.new("ShaderNodeBsdfMetallic")
        n.inputs["Thin Film Thickness"].default_value = 300.0
        return n
    _, problems, _ = shader_graph.compile_material(node_material(bpy, build, "film"), K.LOBE_MICROFACET,
                                                   materials.TextureRegistry())
    assert any("thin film of Metallic BSDF" in p for p in problems), problems
