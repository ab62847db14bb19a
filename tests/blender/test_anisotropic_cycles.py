"""Anisotropic Glossy and Principled BSDFs as Kajiya exports them with the
Glossy Model "As Cycles": alpha_x / alpha_y and Rotation as Cycles'
svm/closure.h maps them, the tangent from a Tangent node (radial about an
axis, a UV map's) or Cycles' default (radial about Z from the Generated
coordinates), exported only for materials that need one; then anisotropic
metal balls against Cycles, block by block within the measured noise."""

import math

import numpy as np
import pytest

import bscenes
from bscenes import node_material
from kajiya_test_util import agree_with_cycles


def lobes(row):
    import addon._core as K
    out = []
    for i in range(int(row[3])):
        b = 4 + K.LOBE_FLOATS * i
        out.append((int(row[b]), float(row[b + 4]), float(row[b + 16]), float(row[b + 17])))
    return out


def convert(bpy, build, model=None):
    import addon._core as K
    from addon.export import shader_graph
    row, problems, program = shader_graph.compile_material(node_material(bpy, build),
                                                           model or K.LOBE_MICROFACET, None)
    return row, problems, program


def node(kind, tangent=None, **inputs):
    def build(nt):
        n = nt.nodes.new(kind)
        for name, value in inputs.items():
            n.inputs[name.replace("_", " ")].default_value = value
        if tangent is not None:
            t = nt.nodes.new("ShaderNodeTangent")
            t.direction_type, value = tangent
            if value is not None:
                setattr(t, "axis" if t.direction_type == 'RADIAL' else "uv_map", value)
            nt.links.new(t.outputs["Tangent"], n.inputs["Tangent"])
        return n
    return build


def test_principled_and_glossy_anisotropy_map_as_cycles(bpy_kajiya):
    bpy = bpy_kajiya
    import addon._core as K
    bscenes.empty(bpy)
    r = 0.4
    row, problems, program = convert(bpy, node("ShaderNodeBsdfPrincipled", Metallic=1.0, Roughness=r,
                                               Anisotropic=0.8, Anisotropic_Rotation=0.25))
    assert problems == [] and program.aniso_tangent == ("RADIAL", "Z")
    [(kind, ax, ay, rot)] = lobes(row)
    aspect = math.sqrt(1.0 - 0.9 * 0.8)
    assert kind == K.LOBE_MICROFACET
    assert (ax, ay, rot) == pytest.approx((r * r / aspect, r * r * aspect, 0.25), rel=1e-6)
    for a, (fx, fy) in ((0.8, (0.2, 5.0)), (-0.5, (2.0, 0.5)), (1.0, (0.01, 100.0))):
        row, problems, program = convert(bpy, node("ShaderNodeBsdfGlossy", ("RADIAL", "X"), Roughness=r,
                                                   Anisotropy=a, Rotation=0.1))
        assert problems == [] and program.aniso_tangent == ("RADIAL", "X")
        [(kind, ax, ay, rot)] = lobes(row)
        assert (ax, ay, rot) == pytest.approx((r * r * fx, r * r * fy, 0.1), rel=1e-5)
    # Isotropic: no tangent asked for, the row as before.
    row, problems, program = convert(bpy, node("ShaderNodeBsdfGlossy", Roughness=r, Anisotropy=0.0))
    assert program.aniso_tangent is None and lobes(row)[0][2:] == (0.0, 0.0)
    # A UV map's tangent.
    row, problems, program = convert(bpy, node("ShaderNodeBsdfGlossy", ("UV_MAP", "UVMap"), Roughness=r,
                                               Anisotropy=0.5))
    assert problems == [] and program.aniso_tangent == ("UV", "UVMap")


def test_unmodelled_anisotropic_inputs_are_warned(bpy_kajiya):
    bpy = bpy_kajiya
    import addon._core as K
    bscenes.empty(bpy)
    # The thesis's Phong lobe is isotropic.
    _, problems, program = convert(bpy, node("ShaderNodeBsdfGlossy", Roughness=0.4, Anisotropy=0.5), K.LOBE_PHONG)
    assert any("anisotropy of Glossy BSDF" in p for p in problems) and program.aniso_tangent is None

    def textured(nt):
        n = nt.nodes.new("ShaderNodeBsdfPrincipled")
        n.inputs["Metallic"].default_value = 1.0
        noise = nt.nodes.new("ShaderNodeTexNoise")
        nt.links.new(noise.outputs["Fac"], n.inputs["Anisotropic Rotation"])
        n.inputs["Anisotropic"].default_value = 0.5
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        nt.links.new(geo.outputs["Normal"], n.inputs["Tangent"])
        return n
    _, problems, program = convert(bpy, textured)
    # A varying Rotation is the program's (test_closure_inputs_cycles); the Tangent stays warned.
    assert not any("Anisotropic Rotation" in p for p in problems), problems
    assert any("Geometry into Principled BSDF Tangent" in p for p in problems), problems
    assert program.aniso_tangent == ("RADIAL", "Z")


def test_radial_tangents_exported_only_for_anisotropic_materials(bpy_kajiya):
    """A moved, scaled cube: its triangles' corner tangents are Cycles'
    radial ones about Z from its Generated coordinates, taken through the
    object's normal transform; none without anisotropy."""
    bpy = bpy_kajiya
    from addon import export
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    mat = node_material(bpy, node("ShaderNodeBsdfGlossy", Roughness=0.3, Anisotropy=0.0))
    ob = bscenes.cube(bpy, scene, "Cube", mat, size=1.0)
    ob.location, ob.scale = (0.3, -0.2, 0.1), (1.0, 2.0, 0.5)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert ex.tangents is None
    mat.node_tree.nodes["Glossy BSDF"].inputs["Anisotropy"].default_value = 0.6
    bpy.context.view_layer.update()
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert ex.tangents is not None and ex.tangents.shape == (len(ex.triangles), 12)
    me = ob.data
    lo, hi = np.min([v.co for v in me.vertices], axis=0), np.max([v.co for v in me.vertices], axis=0)
    # Generated of each world corner: back to object space, then the texture space (its bounds).
    m = np.array(ob.matrix_world)
    origin = np.asarray(ex.origin, np.float64) if hasattr(ex, "origin") else np.zeros(3)
    p_world = ex.vertices[ex.triangles].reshape(-1, 3).astype(np.float64) + origin
    p_obj = (p_world - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    g = (p_obj - lo) / (hi - lo)
    want = np.stack([-(g[:, 1] - 0.5), g[:, 0] - 0.5, np.zeros(len(g))], axis=1) @ np.linalg.inv(m[:3, :3])
    got = ex.tangents.reshape(-1, 4)[:, :3]
    np.testing.assert_allclose(got, want, atol=1e-5)


# ---- anisotropic metal balls against Cycles ----------------------------------------------

RES, SPP, BLOCK = 32, 1024, 4
CASES = ["principled-default", "glossy-radial-x", "glossy-uv"]


def ball(bpy, scene, material, uv=False, radius=1.0, nu=48, nv=24):
    import bmesh
    me = bpy.data.meshes.new("Ball")
    bm = bmesh.new()
    if uv:
        bm.loops.layers.uv.new("UVMap")
    bmesh.ops.create_uvsphere(bm, u_segments=nu, v_segments=nv, radius=radius, calc_uvs=uv)
    bm.to_mesh(me)
    bm.free()
    for poly in me.polygons:
        poly.use_smooth = True
    me.materials.append(material)
    ob = bpy.data.objects.new("Ball", me)
    ob.rotation_euler = (0.3, 0.2, 0.0)  # the object's Z is not the world's: the radial tangent follows the object
    scene.collection.objects.link(ob)
    return ob


def aniso_scene(bpy, case, seed):
    scene = bscenes.ball_stage(bpy, RES, SPP, seed, bounces=16)
    if case == "principled-default":
        mat = node_material(bpy, node("ShaderNodeBsdfPrincipled", Metallic=1.0, Roughness=0.4,
                                      Base_Color=(0.8, 0.5, 0.2, 1), Anisotropic=0.8, Anisotropic_Rotation=0.25))
    elif case == "glossy-radial-x":
        mat = node_material(bpy, node("ShaderNodeBsdfGlossy", ("RADIAL", "X"), Roughness=0.4,
                                      Color=(0.9, 0.6, 0.3, 1), Anisotropy=0.8, Rotation=0.25))
    else:
        mat = node_material(bpy, node("ShaderNodeBsdfGlossy", ("UV_MAP", ""), Roughness=0.4,
                                      Color=(0.9, 0.6, 0.3, 1), Anisotropy=-0.8, Rotation=0.25))
    ball(bpy, scene, mat, uv=case == "glossy-uv")
    return scene


@pytest.mark.parametrize("case", CASES)
def test_anisotropic_ball_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    agree_with_cycles(bpy, tmp_path, lambda seed: aniso_scene(bpy, case, seed), BLOCK, len(CASES), case)
