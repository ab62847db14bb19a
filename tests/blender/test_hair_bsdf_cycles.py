"""The hair BSDFs against Cycles: a groom of a few hundred Curves strands
(Cycles' 3D Curves; Kajiya's round tubes) with a Principled Hair BSDF (Chiang)
in each parametrization, and with the Hair BSDF's Reflection and
Transmission, over a floor under a sun and the world, block means within
the measured noise. Before, both BSDFs rendered as a diffuse of their
colour (named in a warning). The export's row and its warnings too."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, converge


def _groom(bpy, scene, material, n=300, seed=4):
    """n strands of 4 points standing on a 1.2 x 0.6 patch, leaning and
    bending at random, radius 0.012."""
    rng = np.random.default_rng(seed)
    root = np.stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.3, 0.3, n), np.zeros(n)], 1)
    lean = rng.normal(0.0, 0.25, (n, 2))
    pts = []
    for k in range(4):
        s = k / 3.0
        p = root + np.stack([lean[:, 0] * s + 0.1 * s * s, lean[:, 1] * s, np.full(n, 1.3 * s - 0.2 * s * s)], 1)
        pts.append(p)
    pts = np.stack(pts, 1).astype(np.float32)
    cv = bpy.data.hair_curves.new("Groom")
    cv.add_curves([4] * n)
    cv.position_data.foreach_set("vector", pts.ravel())
    attr = cv.attributes.new("radius", 'FLOAT', 'POINT')
    attr.data.foreach_set("value", np.full(4 * n, 0.012, np.float32))
    ob = bpy.data.objects.new("Groom", cv)
    ob.location = (0.0, 0.0, 0.05)
    scene.collection.objects.link(ob)
    cv.materials.append(material)
    return ob


def _scene(bpy):
    scene = bscenes.empty(bpy)
    scene.cycles_curves.shape = 'THICK'
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.cycles.transmission_bounces = scene.cycles.glossy_bounces = 4
    bscenes.world(bpy, scene, color=(0.25, 0.3, 0.35), strength=1.0)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.4, 0.4, 0.4), "FloorM"))
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    sun.data.energy = 3.0
    sun.rotation_euler = (0.6, 0.2, 0.4)
    scene.collection.objects.link(sun)
    bscenes.camera(bpy, scene, location=(0.0, -4.0, 0.7), rotation=(math.pi / 2, 0, 0), lens=50.0)
    return scene


def _principled(bpy, parametrization, **inputs):
    mat = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfHairPrincipled"), "Hair")
    node = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfHairPrincipled")
    node.parametrization = parametrization
    for name, value in inputs.items():
        node.inputs[name].default_value = value
    return mat


CASES = {
    "color": ('COLOR', {"Color": (0.6, 0.3, 0.1, 1.0), "Roughness": 0.35, "Radial Roughness": 0.4}),
    "melanin": ('MELANIN', {"Melanin": 0.4, "Melanin Redness": 0.6, "Tint": (1.0, 0.8, 0.8, 1.0),
                            "Random Color": 0.6, "Random Roughness": 0.4, "Coat": 0.3}),
    "absorption": ('ABSORPTION', {"Absorption Coefficient": (0.15, 0.3, 0.8), "Roughness": 0.25,
                                  "Radial Roughness": 0.5, "Offset": math.radians(4.0), "IOR": 1.6}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_principled_hair_groom_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    scene = _scene(bpy)
    par, inputs = CASES[case]
    _groom(bpy, scene, _principled(bpy, par, **inputs))
    images = converge(bpy, tmp_path, 32, 256, case)
    assert_agree(images, 4, 3 * 8 * 8 * len(CASES), label=case)


@pytest.mark.parametrize("component", ['Reflection', 'Transmission'])
def test_hair_bsdf_groom_agrees_with_cycles(bpy_kajiya, tmp_path, component):
    """Direct light of a point-like sun only, which both shade by the
    BSDF's eval alone: Cycles' Hair BSDF samples another function than it
    evaluates (bsdf_hair.h: its sampled weight is 1 on both sides and at
    any azimuth, and its phi pdf reads cos(phi / 2) for cos(phi / (2 r2))),
    so paths that bounce off it differ by what that inconsistency adds
    (docs/architecture.md): 2.6% (Reflection) and 1.3% (Transmission) of
    this groom's image under the world and 4 bounces. Before, the node was
    a diffuse of its colour."""
    bpy = bpy_kajiya
    scene = _scene(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    bpy.data.objects["Sun"].data.angle = 0.0
    mat = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfHair", Color=(0.8, 0.5, 0.3, 1.0),
                                                    RoughnessU=0.2, RoughnessV=0.6,
                                                    Offset=math.radians(3.0)), "Hair")
    next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfHair").component = component
    _groom(bpy, scene, mat)
    images = converge(bpy, tmp_path, 32, 256, component)
    assert_agree(images, 4, 3 * 8 * 8 * 2, label=component)


def test_hair_rows_and_warnings(bpy_kajiya):
    """The rows core/bsdf.c reads for hair; no warning for what is modelled,
    one naming the Huang model and a Random from elsewhere."""
    from addon.export import materials
    K = materials.K
    bpy = bpy_kajiya
    bscenes.empty(bpy)
    warnings = []
    reg = materials.MaterialRegistry(warnings, K.LOBE_MICROFACET)
    par, inputs = CASES["melanin"]
    reg.index(_principled(bpy, par, **inputs))
    row = reg.rows[-1]
    lobe = row[4:4 + K.LOBE_FLOATS]
    assert lobe[0] == K.LOBE_HAIR and row[3] == 1
    np.testing.assert_allclose(lobe[1:4], 1.0)
    assert lobe[7] == 1 + 4 * round(0.4 * 65535)
    np.testing.assert_allclose(lobe[8:11], (1.0, 0.8, 0.8), rtol=1e-6)
    np.testing.assert_allclose(lobe[11:14], (0.4, 0.6, 0.6), rtol=1e-6)
    np.testing.assert_allclose([lobe[4], lobe[5], lobe[15], lobe[16], lobe[17]],
                               [0.3, 1.55, 0.3, 0.3, math.radians(2.0)], rtol=1e-5)
    assert warnings == [], warnings
    mat = _principled(bpy, 'COLOR')
    node = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfHairPrincipled")
    node.model = 'HUANG'
    value = mat.node_tree.nodes.new("ShaderNodeValue")
    mat.node_tree.links.new(value.outputs[0], node.inputs["Random"])
    reg.index(mat)
    assert any("Huang" in w for w in warnings) and any("Random" in w for w in warnings), warnings
    hair = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfHair", RoughnessU=0.2, RoughnessV=0.7,
                                                     Offset=0.1), "Plain")
    warnings.clear()
    reg.index(hair)
    lobe = reg.rows[-1][4:4 + K.LOBE_FLOATS]
    assert lobe[0] == K.LOBE_HAIR_REFLECTION and warnings == []
    np.testing.assert_allclose([lobe[4], lobe[16], lobe[17]], [0.2, 0.7, 0.1], rtol=1e-6)
