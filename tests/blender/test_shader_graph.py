"""Shader programs (addon/export/shader_graph.py, addon/core/svm.c) against
Blender's own evaluation of the same nodes.

Per node: the node's output drives an Emission shader on a plane that
Cycles renders at 1 sample with a 0.01 px box filter, a point sample at
each pixel's centre; the compiled program runs at the same points
(_core.testing.svm_run). Both evaluate in float32, so they agree to float
precision, except within a hundredth of a pixel of a discontinuity (a
checker's edge, a stepped map), where the two may fall on either side:
those pixels are found by running the program around the centre, and left
out. Then the scene test: a checker floor through a Mapping node, Kajiya
against Cycles block by block within the measured noise."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, render_to_array

RES = 16
FILTER_WIDTH = 0.01  # pixels: Cycles' narrowest box filter
# float32 evaluation of the same maths in two orders: a few ulps of values
# of order 1, plus the transcendental functions' own error (powf, atan2f).
ATOL, RTOL = 5e-6, 2e-5


def _plane_with_uvs(bpy, scene, material):
    ob = bscenes.plane(bpy, scene, "Plane", 2.0, 0.0, material)
    uv = ob.data.uv_layers.new(name="UVMap")
    for i, loop in enumerate(ob.data.loops):
        co = ob.data.vertices[loop.vertex_index].co
        uv.data[i].uv = ((co.x + 1.0) / 2.0, (co.y + 1.0) / 2.0)
    return ob


def _uv_vector(nt, scale=(4.0, 4.0, 1.0), location=(-2.0, -2.0, 0.5)):
    """UV mapped onto [-2, 2]^2 at z = 0.5: both signs, and a zero crossing."""
    tc = nt.nodes.new("ShaderNodeTexCoord")
    mp = nt.nodes.new("ShaderNodeMapping")
    _in(mp, "Scale").default_value = scale
    _in(mp, "Location").default_value = location
    nt.links.new(tc.outputs["UV"], mp.inputs["Vector"])
    return mp.outputs["Vector"]


def _xy(nt, vector):
    sep = nt.nodes.new("ShaderNodeSeparateXYZ")
    nt.links.new(vector, sep.inputs["Vector"])
    return sep.outputs["X"], sep.outputs["Y"]


def _material(bpy, build, shader):
    """build(nt) -> an output socket; it feeds an Emission's (Cycles) or a
    Diffuse's (the program's lobe colour) Color."""
    def b(nt):
        node = nt.nodes.new(shader)
        nt.links.new(build(nt), node.inputs["Color"])
        return node
    return bscenes.node_material(bpy, b, shader)


def _camera(bpy, scene, perspective):
    if perspective:
        cam = bscenes.camera(bpy, scene, location=(0.0, 0.0, 0.6), rotation=(0, 0, 0), lens=12.0)
    else:
        cam = bscenes.camera(bpy, scene, location=(0.0, 0.0, 3.0), rotation=(0, 0, 0))
        cam.data.type = 'ORTHO'
        cam.data.ortho_scale = 2.0
    cam.data.sensor_fit = 'HORIZONTAL'
    return cam


def _hits(cam, perspective, dx=0.0, dy=0.0):
    """Per pixel (rows bottom first, as read_exr returns them) the program's
    inputs where the pixel's centre, moved by (dx, dy) pixels, meets the plane."""
    j, i = np.meshgrid(np.arange(RES), np.arange(RES))
    sx = ((j + 0.5 + dx) / RES) * 2.0 - 1.0
    sy = ((i + 0.5 + dy) / RES) * 2.0 - 1.0
    n = RES * RES
    h = np.zeros((RES, RES, 18), np.float64)
    if perspective:
        half = 0.5 * cam.data.sensor_width / cam.data.lens
        d = np.stack([sx * half, sy * half, -np.ones_like(sx)], -1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        t = -cam.location.z / d[..., 2]
        p = np.array(cam.location)[None, None, :] + d * t[..., None]
        h[..., 12:15] = -d
    else:
        p = np.stack([sx, sy, np.zeros_like(sx)], -1)
        h[..., 12:15] = (0.0, 0.0, 1.0)
    h[..., 0] = (p[..., 0] + 1.0) / 2.0
    h[..., 1] = (p[..., 1] + 1.0) / 2.0
    h[..., 3:6] = p
    h[..., 6:9] = (0.0, 0.0, 1.0)
    h[..., 9:12] = (0.0, 0.0, 1.0)
    return h.reshape(n, 18).astype(np.float32)


def _program(bpy, build, shader="ShaderNodeBsdfDiffuse"):
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    mat = _material(bpy, build, shader) if shader != "roughness" else _roughness_material(bpy, build)
    row, problems, program = shader_graph.compile_material(mat, K.LOBE_PHONG, materials.TextureRegistry())
    assert not problems, problems
    return row, program


def _roughness_material(bpy, build):
    """build's output as a Glossy BSDF's Roughness."""
    def b(nt):
        node = nt.nodes.new("ShaderNodeBsdfGlossy")
        nt.links.new(build(nt), node.inputs["Roughness"])
        return node
    return bscenes.node_material(bpy, b, "Rough")


def _run(words, hits, roughness=False):
    from addon.native import _core as K
    out = np.zeros((len(hits), K.MAX_LOBES, 4), np.float32)
    K.testing.svm_run(words, hits, out)
    if roughness:
        return np.repeat(out[:, 0, 3:4], 3, axis=1).reshape(RES, RES, 3)
    return out[:, 0, :3].reshape(RES, RES, 3)


def check_node(bpy, tmp_path, build, perspective=False, tag="n", roughness=False):
    scene = bscenes.empty(bpy, res=RES, samples=1)
    scene.cycles.filter_width = FILTER_WIDTH
    scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, color=(0, 0, 0), strength=0.0)
    cam = _camera(bpy, scene, perspective)
    _plane_with_uvs(bpy, scene, _material(bpy, build, "ShaderNodeEmission"))
    ref = render_to_array(bpy, str(tmp_path / f"{tag}.exr"), "CYCLES")[..., :3].astype(np.float64)
    row, program = _program(bpy, build, "roughness" if roughness else "ShaderNodeBsdfDiffuse")
    if program.words is None:  # folded: the row's lobe colour is the value
        ours = np.broadcast_to(row[5:8], ref.shape)
        slope = curve = np.zeros(ref.shape)
        jump = np.zeros(ref.shape, bool)
    else:
        run = lambda dx, dy: _run(program.words, _hits(cam, perspective, dx, dy), roughness).astype(np.float64)
        ours = run(0, 0)
        d = 0.01  # pixels
        (px, mx), (py, my) = (run(d, 0), run(-d, 0)), (run(0, d), run(0, -d))
        # Cycles' sample lies within filter_width / 2 of the centre: the
        # value may move by the slope times that, and by the curvature
        # times its square / 2 (the second difference over d^2).
        half = 0.5 * FILTER_WIDTH
        slope = (np.abs(px - mx) + np.abs(py - my)) / (2 * d) * half
        sx, sy = np.abs(px - 2 * ours + mx), np.abs(py - 2 * ours + my)
        curve = (sx + sy) / (d * d) * half * half / 2
        # A discontinuity within d of the centre: a second difference of the
        # order of the first differences (a jump), not a fraction d of them.
        base = ATOL + RTOL * np.abs(ours)
        jump = (sx > 0.5 * (np.abs(px - ours) + np.abs(ours - mx)) + base) | \
               (sy > 0.5 * (np.abs(py - ours) + np.abs(ours - my)) + base)
    ref = np.maximum(ref, 0.0)  # the program's colours are reflectances, never negative
    tol = ATOL + RTOL * np.abs(ref) + slope + curve
    smooth = ~jump
    assert smooth.mean() > 0.5, f"{tag}: discontinuous almost everywhere"
    bad = smooth & ~(np.abs(ours - ref) <= tol)
    worst = np.unravel_index(np.argmax(np.where(smooth, np.abs(ours - ref) - tol, -1)), ref.shape)
    assert not bad.any(), f"{tag}: {bad.sum()} texels differ; worst {worst}: ours {ours[worst]}, Blender {ref[worst]}"
    if program.words is not None:
        _check_folding(bpy, build, roughness, _hits(cam, perspective), ours, smooth, tag)


def _check_folding(bpy, build, roughness, hits, ours, smooth, tag):
    """The Python fold against the core: the same graph compiled with the
    hit inputs of a few smooth pixels as constants gives the program's
    value there (through the row, which cuts only negative colours: above 1
    they pass, as Cycles takes a closure's weight)."""
    from addon.export import shader_graph
    pixels = np.flatnonzero(smooth.all(axis=-1).ravel())[::37][:4]
    real_input = shader_graph.Program.input
    try:
        for px in pixels:
            h = hits[px]
            values = {w: tuple(float(x) for x in h[3 * w:3 * w + 3]) for w in range(6)}
            values[shader_graph.IN_ORIGIN] = (0.0, 0.0, 0.0)  # testing.svm_run's hits: the origin at 0
            shader_graph.Program.input = lambda self, which: shader_graph.const(values[which])
            row, program = _program(bpy, build, "roughness" if roughness else "ShaderNodeBsdfDiffuse")
            want = ours.reshape(-1, 3)[px]
            if program.words is None:
                got = row[8:9].repeat(3) if roughness else row[5:8]
                if roughness:  # folded roughness is the row's exponent: compare through it
                    continue
                want = np.maximum(want, 0.0)
            else:
                got = _run(program.words, np.tile(h, (RES * RES, 1)), roughness)[0, 0]
            np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5, err_msg=f"{tag}: pixel {px}")
    finally:
        shader_graph.Program.input = real_input


def _out(node, identifier):
    return next(s for s in node.outputs if s.identifier == identifier)


def _in(node, identifier):
    """An input by identifier (names repeat, and unavailable sockets are not found by name)."""
    return next(s for s in node.inputs if s.identifier == identifier)


MATH_OPS = ['ADD', 'SUBTRACT', 'MULTIPLY', 'DIVIDE', 'MULTIPLY_ADD', 'POWER', 'LOGARITHM', 'SQRT',
            'INVERSE_SQRT', 'ABSOLUTE', 'EXPONENT', 'MINIMUM', 'MAXIMUM', 'LESS_THAN', 'GREATER_THAN', 'SIGN',
            'COMPARE', 'SMOOTH_MIN', 'SMOOTH_MAX', 'ROUND', 'FLOOR', 'CEIL', 'TRUNC', 'FRACT', 'MODULO',
            'FLOORED_MODULO', 'WRAP', 'SNAP', 'PINGPONG', 'SINE', 'COSINE', 'TANGENT', 'ARCSINE', 'ARCCOSINE',
            'ARCTANGENT', 'ARCTAN2', 'SINH', 'COSH', 'TANH', 'RADIANS', 'DEGREES']


@pytest.mark.parametrize("op", MATH_OPS)
def test_math_node_matches_blender(bpy_kajiya, tmp_path, op):
    def build(nt):
        a, b = _xy(nt, _uv_vector(nt))
        m = nt.nodes.new("ShaderNodeMath")
        m.operation = op
        nt.links.new(a, m.inputs[0])
        nt.links.new(b, m.inputs[1])
        m.inputs[2].default_value = 0.7
        # Shifted up so that most of each result is positive (the comparison is of reflectances).
        add = nt.nodes.new("ShaderNodeMath")
        add.inputs[1].default_value = 1.5
        nt.links.new(m.outputs[0], add.inputs[0])
        return add.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, tag=op)


VECTOR_OPS = ['ADD', 'SUBTRACT', 'MULTIPLY', 'DIVIDE', 'MULTIPLY_ADD', 'CROSS_PRODUCT', 'PROJECT', 'REFLECT',
              'REFRACT', 'FACEFORWARD', 'DOT_PRODUCT', 'DISTANCE', 'LENGTH', 'SCALE', 'NORMALIZE', 'ABSOLUTE',
              'POWER', 'SIGN', 'MINIMUM', 'MAXIMUM', 'FLOOR', 'CEIL', 'FRACTION', 'MODULO', 'WRAP', 'SNAP',
              'SINE', 'COSINE', 'TANGENT']


@pytest.mark.parametrize("op", VECTOR_OPS)
def test_vector_math_node_matches_blender(bpy_kajiya, tmp_path, op):
    def build(nt):
        vm = nt.nodes.new("ShaderNodeVectorMath")
        vm.operation = op
        nt.links.new(_uv_vector(nt), vm.inputs[0])
        nt.links.new(_uv_vector(nt, (-3.0, 2.0, 1.0), (1.2, -0.9, 0.8)), vm.inputs[1])
        vm.inputs[2].default_value = (0.3, -0.6, 0.9)
        _in(vm, "Scale").default_value = 0.8
        out = vm.outputs["Value"] if op in ("DOT_PRODUCT", "DISTANCE", "LENGTH") else vm.outputs["Vector"]
        add = nt.nodes.new("ShaderNodeVectorMath")
        add.inputs[1].default_value = (1.5, 1.5, 1.5)
        nt.links.new(out, add.inputs[0])
        return add.outputs["Vector"]
    check_node(bpy_kajiya, tmp_path, build, tag=op)


BLENDS = ['MIX', 'ADD', 'MULTIPLY', 'SUBTRACT', 'SCREEN', 'OVERLAY', 'DIFFERENCE', 'LIGHTEN', 'DARKEN',
          'DIVIDE', 'EXCLUSION', 'SOFT_LIGHT', 'LINEAR_LIGHT']


def _ramp_colors(nt, vector):
    """Two colours varying over the plane: gradients through two ramps."""
    x, y = _xy(nt, vector)
    a = nt.nodes.new("ShaderNodeCombineColor")
    b = nt.nodes.new("ShaderNodeCombineXYZ")
    nt.links.new(x, a.inputs["Red"])
    nt.links.new(y, a.inputs["Green"])
    a.inputs["Blue"].default_value = 0.4
    nt.links.new(y, b.inputs["X"])
    b.inputs["Y"].default_value = 0.7
    nt.links.new(x, b.inputs["Z"])
    return a.outputs[0], b.outputs[0]


@pytest.mark.parametrize("blend", BLENDS)
@pytest.mark.parametrize("clamp", [False, True])
def test_mix_color_matches_blender(bpy_kajiya, tmp_path, blend, clamp):
    def build(nt):
        v = _uv_vector(nt, (1.4, 1.4, 1.0), (-0.2, -0.2, 0.0))
        a, b = _ramp_colors(nt, v)
        m = nt.nodes.new("ShaderNodeMix")
        m.data_type, m.blend_type, m.clamp_result = 'RGBA', blend, clamp
        m.clamp_factor = not clamp
        x, _ = _xy(nt, _uv_vector(nt, (1.6, 1.0, 1.0), (-0.3, 0.0, 0.0)))
        nt.links.new(x, _in(m, "Factor_Float"))
        nt.links.new(a, _in(m, "A_Color"))
        nt.links.new(b, _in(m, "B_Color"))
        return _out(m, "Result_Color")
    check_node(bpy_kajiya, tmp_path, build, tag=f"{blend}{clamp}")


@pytest.mark.parametrize("kind", ["FLOAT", "VECTOR", "VECTOR_NU"])
def test_mix_float_and_vector_match_blender(bpy_kajiya, tmp_path, kind):
    def build(nt):
        m = nt.nodes.new("ShaderNodeMix")
        m.data_type = 'FLOAT' if kind == "FLOAT" else 'VECTOR'
        m.clamp_factor = kind != "VECTOR"
        x, y = _xy(nt, _uv_vector(nt, (1.6, 1.6, 1.0), (-0.3, -0.3, 0.0)))
        if kind == "VECTOR_NU":
            m.factor_mode = 'NON_UNIFORM'
            nt.links.new(_uv_vector(nt, (1.6, -1.6, 1.0), (-0.3, 1.2, 0.6)), _in(m, "Factor_Vector"))
        else:
            nt.links.new(x, _in(m, "Factor_Float"))
        if kind == "FLOAT":
            nt.links.new(y, _in(m, "A_Float"))
            _in(m, "B_Float").default_value = 0.9
            return _out(m, "Result_Float")
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.3)), _in(m, "A_Vector"))
        _in(m, "B_Vector").default_value = (0.9, 0.1, 0.5)
        return _out(m, "Result_Vector")
    check_node(bpy_kajiya, tmp_path, build, tag=kind)


@pytest.mark.parametrize("kind", ['LINEAR', 'STEPPED', 'SMOOTHSTEP', 'SMOOTHERSTEP'])
@pytest.mark.parametrize("clamp", [False, True])
@pytest.mark.parametrize("reverse", [False, True])
def test_map_range_matches_blender(bpy_kajiya, tmp_path, kind, clamp, reverse):
    def build(nt):
        x, _ = _xy(nt, _uv_vector(nt))
        m = nt.nodes.new("ShaderNodeMapRange")
        m.interpolation_type, m.clamp = kind, clamp
        nt.links.new(x, _in(m, "Value"))
        _in(m, "From Min").default_value, _in(m, "From Max").default_value = (1.0, -1.0) if reverse else (-1.0, 1.0)
        _in(m, "To Min").default_value, _in(m, "To Max").default_value = 0.2, 0.9
        _in(m, "Steps").default_value = 3.0
        return m.outputs["Result"]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{kind}{clamp}{reverse}")


@pytest.mark.parametrize("kind", ['MINMAX', 'RANGE'])
def test_clamp_matches_blender(bpy_kajiya, tmp_path, kind):
    def build(nt):
        x, _ = _xy(nt, _uv_vector(nt))
        c = nt.nodes.new("ShaderNodeClamp")
        c.clamp_type = kind
        nt.links.new(x, c.inputs["Value"])
        c.inputs["Min"].default_value, c.inputs["Max"].default_value = 1.2, 0.3
        add = nt.nodes.new("ShaderNodeMath")
        add.inputs[1].default_value = 0.1
        nt.links.new(c.outputs[0], add.inputs[0])
        return add.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, tag=kind)


@pytest.mark.parametrize("interp", ['CONSTANT', 'LINEAR', 'EASE', 'B_SPLINE', 'CARDINAL'])
def test_color_ramp_matches_blender(bpy_kajiya, tmp_path, interp):
    def build(nt):
        x, _ = _xy(nt, _uv_vector(nt, (1.4, 1.0, 1.0), (-0.2, 0.0, 0.0)))
        r = nt.nodes.new("ShaderNodeValToRGB")
        ramp = r.color_ramp
        ramp.interpolation = interp
        ramp.elements[0].position, ramp.elements[0].color = 0.1, (0.9, 0.1, 0.2, 1.0)
        ramp.elements[1].position, ramp.elements[1].color = 0.8, (0.1, 0.3, 0.9, 1.0)
        e = ramp.elements.new(0.45)
        e.color = (0.2, 0.9, 0.3, 1.0)
        nt.links.new(x, r.inputs["Fac"])
        return r.outputs["Color"]
    check_node(bpy_kajiya, tmp_path, build, tag=interp)


def test_invert_rgb_to_bw_separate_combine_match_blender(bpy_kajiya, tmp_path):
    def build(nt):
        a, b = _ramp_colors(nt, _uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)))
        inv = nt.nodes.new("ShaderNodeInvert")
        x, _ = _xy(nt, _uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)))
        nt.links.new(x, inv.inputs["Fac"])
        nt.links.new(a, inv.inputs["Color"])
        bw = nt.nodes.new("ShaderNodeRGBToBW")
        nt.links.new(b, bw.inputs["Color"])
        sep = nt.nodes.new("ShaderNodeSeparateColor")
        nt.links.new(inv.outputs[0], sep.inputs[0])
        comb = nt.nodes.new("ShaderNodeCombineColor")
        nt.links.new(sep.outputs["Blue"], comb.inputs["Red"])
        nt.links.new(bw.outputs[0], comb.inputs["Green"])
        nt.links.new(sep.outputs["Red"], comb.inputs["Blue"])
        return comb.outputs[0]
    check_node(bpy_kajiya, tmp_path, build)


@pytest.mark.parametrize("mode", ['HSV', 'HSL'])
def test_separate_and_combine_color_hsv_hsl_match_blender(bpy_kajiya, tmp_path, mode):
    """Separate in one mode, the channels rotated, combined in the same
    mode: both conversions, against Blender."""
    def build(nt):
        a, _ = _ramp_colors(nt, _uv_vector(nt, (1.2, 1.2, 1.0), (-0.1, -0.1, 0.0)))
        sep = nt.nodes.new("ShaderNodeSeparateColor")
        sep.mode = mode
        nt.links.new(a, sep.inputs[0])
        comb = nt.nodes.new("ShaderNodeCombineColor")
        comb.mode = mode
        shift = nt.nodes.new("ShaderNodeMath")
        shift.operation = 'FRACT'
        add = nt.nodes.new("ShaderNodeMath")
        add.inputs[1].default_value = 0.3
        nt.links.new(sep.outputs[0], add.inputs[0])
        nt.links.new(add.outputs[0], shift.inputs[0])
        nt.links.new(shift.outputs[0], comb.inputs[0])
        nt.links.new(sep.outputs[1], comb.inputs[1])
        nt.links.new(sep.outputs[2], comb.inputs[2])
        return comb.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, tag=mode)


@pytest.mark.parametrize("node", ["Gamma", "BrightContrast", "HueSaturation"])
@pytest.mark.parametrize("setting", [0, 1, 2])
def test_colour_adjustments_match_blender(bpy_kajiya, tmp_path, node, setting):
    values = {"Gamma": [{"Gamma": 0.45}, {"Gamma": 2.2}, {"Gamma": 0.0}],
              "BrightContrast": [{"Bright": 0.2, "Contrast": 0.5}, {"Bright": -0.1, "Contrast": -0.4},
                                 {"Bright": 0.0, "Contrast": 1.5}],
              "HueSaturation": [{"Hue": 0.3, "Saturation": 1.5, "Value": 0.8, "Fac": 1.0},
                                {"Hue": 0.9, "Saturation": 0.4, "Value": 1.3, "Fac": 0.6},
                                {"Hue": 0.5, "Saturation": 1.0, "Value": 1.0, "Fac": 1.0}]}[node][setting]

    def build(nt):
        a, _ = _ramp_colors(nt, _uv_vector(nt, (1.2, 1.2, 1.0), (-0.1, -0.1, 0.0)))
        n = nt.nodes.new("ShaderNode" + node)
        for k, v in values.items():
            n.inputs[k].default_value = v
        nt.links.new(a, n.inputs["Color"])
        return n.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{node}{setting}")


@pytest.mark.parametrize("kind", ['POINT', 'TEXTURE', 'VECTOR', 'NORMAL'])
@pytest.mark.parametrize("rotation", ["constant", "varying"])
def test_mapping_matches_blender(bpy_kajiya, tmp_path, kind, rotation):
    """Constant location, rotation and scale fold into one matrix; a varying
    rotation is evaluated at each hit."""
    def build(nt):
        mp = nt.nodes.new("ShaderNodeMapping")
        mp.vector_type = kind
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.4)), mp.inputs["Vector"])
        _in(mp, "Location").default_value = (0.3, -0.2, 0.1)
        _in(mp, "Rotation").default_value = (0.4, -0.7, 1.1)
        if rotation == "varying":
            nt.links.new(_uv_vector(nt, (0.8, -1.1, 1.0), (0.4, -0.7, 1.1)), _in(mp, "Rotation"))
        _in(mp, "Scale").default_value = (1.5, 0.7, -1.2)
        add = nt.nodes.new("ShaderNodeVectorMath")
        add.inputs[1].default_value = (1.5, 1.5, 1.5)
        nt.links.new(mp.outputs[0], add.inputs[0])
        return add.outputs["Vector"]
    check_node(bpy_kajiya, tmp_path, build, tag=kind + rotation)


@pytest.mark.parametrize("scale", [1.0, 3.0, 7.5])
def test_checker_matches_blender(bpy_kajiya, tmp_path, scale):
    def build(nt):
        ck = nt.nodes.new("ShaderNodeTexChecker")
        nt.links.new(_uv_vector(nt, (1.0, 1.3, 1.0), (-0.3, 0.1, 0.25)), ck.inputs["Vector"])
        ck.inputs["Scale"].default_value = scale
        ck.inputs["Color1"].default_value = (0.8, 0.3, 0.1, 1.0)
        ck.inputs["Color2"].default_value = (0.1, 0.2, 0.6, 1.0)
        return ck.outputs["Color"]
    check_node(bpy_kajiya, tmp_path, build, tag=str(scale))


@pytest.mark.parametrize("dims", ['1D', '2D', '3D', '4D'])
@pytest.mark.parametrize("output", ["Value", "Color"])
def test_white_noise_matches_blender(bpy_kajiya, tmp_path, dims, output):
    """Blender's hash of the coordinates' float bits: the input is made
    piecewise constant (cells of 2 x 2 pixels) so both evaluate the same bits."""
    def build(nt):
        fl = nt.nodes.new("ShaderNodeVectorMath")
        fl.operation = 'FLOOR'
        nt.links.new(_uv_vector(nt, (8.0, 8.0, 1.0), (-3.0, -5.0, 0.25)), fl.inputs[0])
        wn = nt.nodes.new("ShaderNodeTexWhiteNoise")
        wn.noise_dimensions = dims
        x, y = _xy(nt, fl.outputs[0])
        if dims != '1D':
            nt.links.new(fl.outputs[0], _in(wn, "Vector"))
        if dims in ('1D', '4D'):
            nt.links.new(x if dims == '1D' else y, _in(wn, "W"))
        return wn.outputs[output]
    check_node(bpy_kajiya, tmp_path, build, tag=dims + output)


def test_white_noise_of_constants_folds(bpy_kajiya):
    """The Python copy of the hash gives the core's value: a constant input folds."""
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya
    for dims in ('1D', '2D', '3D', '4D'):
        def varying(nt, folded=False):
            wn = nt.nodes.new("ShaderNodeTexWhiteNoise")
            wn.noise_dimensions = dims
            _in(wn, "W").default_value = 0.37
            if folded:
                v = nt.nodes.new("ShaderNodeCombineXYZ")
                v.inputs[0].default_value, v.inputs[1].default_value, v.inputs[2].default_value = 1.5, -2.25, 3.0
                if dims != '1D':
                    nt.links.new(v.outputs[0], _in(wn, "Vector"))
            else:
                v = nt.nodes.new("ShaderNodeCombineXYZ")
                tc = nt.nodes.new("ShaderNodeTexCoord")
                sep = nt.nodes.new("ShaderNodeSeparateXYZ")
                nt.links.new(tc.outputs["UV"], sep.inputs[0])
                # 1.5 + 0 x u: varies as far as the compiler knows, constant at the hit.
                m = nt.nodes.new("ShaderNodeMath")
                m.operation = 'MULTIPLY_ADD'
                nt.links.new(sep.outputs[0], m.inputs[0])
                m.inputs[1].default_value, m.inputs[2].default_value = 0.0, 1.5
                nt.links.new(m.outputs[0], v.inputs[0])
                v.inputs[1].default_value, v.inputs[2].default_value = -2.25, 3.0
                if dims != '1D':
                    nt.links.new(v.outputs[0], _in(wn, "Vector"))
            return wn.outputs["Color"]
        row_c, prog_c = _program(bpy, lambda nt: varying(nt, True))
        assert prog_c.words is None
        row_v, prog_v = _program(bpy, varying)
        if dims == '1D':  # the vector is unused: W alone, constant, folds either way
            assert prog_v.words is None
            np.testing.assert_array_equal(row_v[5:8], row_c[5:8])
            continue
        out = _run(prog_v.words, np.zeros((RES * RES, 18), np.float32))
        np.testing.assert_array_equal(out[0, 0], row_c[5:8])


NOISE_CASES = ([("3D", t, d, n) for t in ('FBM', 'MULTIFRACTAL', 'HYBRID_MULTIFRACTAL', 'RIDGED_MULTIFRACTAL',
                                         'HETERO_TERRAIN') for d in (0.0, 0.7) for n in (True,)]
               + [(dims, 'FBM', 0.4, n) for dims in ('1D', '2D', '4D') for n in (True, False)]
               + [("4D", 'RIDGED_MULTIFRACTAL', 0.0, True), ("2D", 'HETERO_TERRAIN', 0.3, True)])


@pytest.mark.parametrize("dims,kind,distortion,normalize", NOISE_CASES)
@pytest.mark.parametrize("output", ["Fac", "Color"])
def test_noise_texture_matches_blender(bpy_kajiya, tmp_path, dims, kind, distortion, normalize, output):
    """Blender's Perlin noise, its hash and gradients, with the 4.x fractal
    types, a fractional detail, distortion, and the colour's seeded offsets."""
    def build(nt):
        n = nt.nodes.new("ShaderNodeTexNoise")
        n.noise_dimensions, n.noise_type, n.normalize = dims, kind, normalize
        v = _uv_vector(nt, (1.0, 1.0, 1.0), (-0.5, -0.3, 0.2))
        if dims != '1D':
            nt.links.new(v, _in(n, "Vector"))
        if dims in ('1D', '4D'):
            x, _ = _xy(nt, v)
            nt.links.new(x, _in(n, "W"))
        for name, value in (("Scale", 3.5), ("Detail", 2.5), ("Roughness", 0.6), ("Lacunarity", 2.2),
                            ("Offset", 0.8), ("Gain", 1.3), ("Distortion", distortion)):
            _in(n, name).default_value = value
        # Shifted and scaled into (0, 1) so that the comparison sees the whole range.
        mr = nt.nodes.new("ShaderNodeVectorMath")
        mr.operation = 'MULTIPLY_ADD'
        nt.links.new(n.outputs[output], mr.inputs[0])
        mr.inputs[1].default_value = (0.3, 0.3, 0.3)
        mr.inputs[2].default_value = (0.5, 0.5, 0.5)
        return mr.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{dims}{kind}{distortion}{normalize}{output}")


WAVE_CASES = ([('BANDS', d, p, 0.0) for d in ('X', 'Y', 'Z', 'DIAGONAL') for p in ('SIN',)]
              + [('RINGS', d, 'SIN', 0.0) for d in ('X', 'Y', 'Z', 'SPHERICAL')]
              + [('BANDS', 'DIAGONAL', p, 0.0) for p in ('SAW', 'TRI')]
              + [('BANDS', 'X', 'SIN', 3.0), ('RINGS', 'SPHERICAL', 'TRI', 2.0)])


@pytest.mark.parametrize("kind,direction,profile,distortion", WAVE_CASES)
def test_wave_texture_matches_blender(bpy_kajiya, tmp_path, kind, direction, profile, distortion):
    def build(nt):
        w = nt.nodes.new("ShaderNodeTexWave")
        w.wave_type, w.wave_profile = kind, profile
        if kind == 'BANDS':
            w.bands_direction = direction
        else:
            w.rings_direction = direction
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (-0.4, -0.6, 0.3)), w.inputs["Vector"])
        for name, value in (("Scale", 0.4), ("Distortion", distortion), ("Detail", 2.5), ("Detail Scale", 1.5),
                            ("Detail Roughness", 0.6), ("Phase Offset", 0.7)):
            w.inputs[name].default_value = value
        return w.outputs["Color"]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{kind}{direction}{profile}{distortion}")


@pytest.mark.parametrize("depth", [0, 1, 2, 5, 10])
@pytest.mark.parametrize("distortion", [0.0, 1.0, 2.5])
def test_magic_texture_matches_blender(bpy_kajiya, tmp_path, depth, distortion):
    def build(nt):
        m = nt.nodes.new("ShaderNodeTexMagic")
        m.turbulence_depth = depth
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (-0.4, -0.6, 0.3)), m.inputs["Vector"])
        m.inputs["Scale"].default_value, m.inputs["Distortion"].default_value = 0.25, distortion
        return m.outputs["Color"]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{depth}{distortion}")


@pytest.mark.parametrize("setting", [0, 1, 2])
@pytest.mark.parametrize("output", ["Color", "Fac"])
def test_brick_texture_matches_blender(bpy_kajiya, tmp_path, setting, output):
    values = [dict(offset=0.5, offset_frequency=2, squash=1.0, squash_frequency=2, smooth=0.0, bias=0.0),
              dict(offset=0.3, offset_frequency=3, squash=0.6, squash_frequency=2, smooth=0.4, bias=0.2),
              dict(offset=0.7, offset_frequency=1, squash=1.4, squash_frequency=3, smooth=1.0, bias=-0.3)][setting]

    def build(nt):
        b = nt.nodes.new("ShaderNodeTexBrick")
        b.offset, b.offset_frequency = values["offset"], values["offset_frequency"]
        b.squash, b.squash_frequency = values["squash"], values["squash_frequency"]
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (-0.4, -0.6, 0.3)), b.inputs["Vector"])
        for name, value in (("Scale", 3.0), ("Mortar Size", 0.04), ("Mortar Smooth", values["smooth"]),
                            ("Bias", values["bias"]), ("Brick Width", 0.6), ("Row Height", 0.25)):
            b.inputs[name].default_value = value
        b.inputs["Color1"].default_value = (0.8, 0.3, 0.1, 1.0)
        b.inputs["Color2"].default_value = (0.2, 0.5, 0.9, 1.0)
        b.inputs["Mortar"].default_value = (0.1, 0.1, 0.1, 1.0)
        return b.outputs[output]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{setting}{output}")


VORONOI_CASES = ([("3D", f, "EUCLIDEAN", 0.0, False) for f in ('F1', 'F2', 'SMOOTH_F1', 'DISTANCE_TO_EDGE',
                                                                  'N_SPHERE_RADIUS')]
                 + [("3D", "F1", m, 0.0, False) for m in ('MANHATTAN', 'CHEBYCHEV', 'MINKOWSKI')]
                 + [(d, "F1", "EUCLIDEAN", 0.0, False) for d in ('1D', '2D', '4D')]
                 + [(d, "SMOOTH_F1", "EUCLIDEAN", 0.0, False) for d in ('1D', '2D', '4D')]
                 + [(d, "DISTANCE_TO_EDGE", "EUCLIDEAN", 0.0, False) for d in ('1D', '2D', '4D')]
                 + [(d, "N_SPHERE_RADIUS", "EUCLIDEAN", 0.0, False) for d in ('1D', '2D')]
                 + [("3D", "F1", "EUCLIDEAN", 2.5, True), ("2D", "F2", "MANHATTAN", 1.5, True),
                    ("3D", "SMOOTH_F1", "EUCLIDEAN", 1.5, False), ("2D", "DISTANCE_TO_EDGE", "EUCLIDEAN", 2.5, True)])


def _voronoi_outputs(dims, feature):
    """The outputs a feature gives (W only in 1D and 4D)."""
    out = {"DISTANCE_TO_EDGE": ("Distance",), "N_SPHERE_RADIUS": ("Radius",)}.get(
        feature, ("Distance", "Color", "Position") + (("W",) if dims in ("1D", "4D") else ()))
    return out


@pytest.mark.parametrize("dims,feature,metric,detail,normalize,output",
                         [c + (o,) for c in VORONOI_CASES for o in _voronoi_outputs(c[0], c[1])])
def test_voronoi_texture_matches_blender(bpy_kajiya, tmp_path, dims, feature, metric, detail, normalize, output):
    """Every feature and metric, 1D-4D, fractal detail: Blender's hash of the cells."""

    def build(nt):
        n = nt.nodes.new("ShaderNodeTexVoronoi")
        n.voronoi_dimensions, n.feature, n.distance, n.normalize = dims, feature, metric, normalize
        v = _uv_vector(nt, (1.0, 1.0, 1.0), (-0.5, -0.3, 0.2))
        if dims != '1D':
            nt.links.new(v, _in(n, "Vector"))
        if dims in ('1D', '4D'):
            x, _ = _xy(nt, v)
            nt.links.new(x, _in(n, "W"))
        for name, value in (("Scale", 2.5), ("Detail", detail), ("Roughness", 0.6), ("Lacunarity", 2.2),
                            ("Smoothness", 0.7), ("Exponent", 1.5), ("Randomness", 0.85)):
            _in(n, name).default_value = value
        out = _out(n, output)
        if output in ("Position", "W"):  # into (0, 1)-ish and positive
            mr = nt.nodes.new("ShaderNodeVectorMath")
            mr.operation = 'MULTIPLY_ADD'
            nt.links.new(out, mr.inputs[0])
            mr.inputs[1].default_value = (0.2, 0.2, 0.2)
            mr.inputs[2].default_value = (1.0, 1.0, 1.0)
            return mr.outputs[0]
        return out
    check_node(bpy_kajiya, tmp_path, build, tag=f"{dims}{feature}{metric}{detail}{output}")


@pytest.mark.parametrize("kind", ['AXIS_ANGLE', 'X_AXIS', 'Y_AXIS', 'Z_AXIS', 'EULER_XYZ'])
@pytest.mark.parametrize("invert", [False, True])
def test_vector_rotate_matches_blender(bpy_kajiya, tmp_path, kind, invert):
    def build(nt):
        n = nt.nodes.new("ShaderNodeVectorRotate")
        n.rotation_type, n.invert = kind, invert
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.4)), _in(n, "Vector"))
        _in(n, "Center").default_value = (0.3, -0.2, 0.1)
        if kind == 'AXIS_ANGLE':
            _in(n, "Axis").default_value = (0.3, -0.5, 0.8)
        if kind == 'EULER_XYZ':
            _in(n, "Rotation").default_value = (0.4, -0.7, 1.1)
        else:
            _in(n, "Angle").default_value = 0.9
        add = nt.nodes.new("ShaderNodeVectorMath")
        add.inputs[1].default_value = (1.5, 1.5, 1.5)
        nt.links.new(n.outputs[0], add.inputs[0])
        return add.outputs["Vector"]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{kind}{invert}")


@pytest.mark.parametrize("kind", ['AXIS_ANGLE', 'X_AXIS', 'EULER_XYZ'])
@pytest.mark.parametrize("invert", [False, True])
def test_vector_rotate_folds_as_the_program_runs(bpy_kajiya, kind, invert):
    """Constant inputs fold in Python to the value the core computes for the
    same inputs arriving at run time (0 x UV added to defeat the folding)."""
    bpy = bpy_kajiya

    def build(varying):
        def b(nt):
            n = nt.nodes.new("ShaderNodeVectorRotate")
            n.rotation_type, n.invert = kind, invert
            vec = nt.nodes.new("ShaderNodeVectorMath")
            vec.operation = 'MULTIPLY_ADD'
            vec.inputs[1].default_value = (0.0, 0.0, 0.0)
            vec.inputs[2].default_value = (0.7, 0.2, 0.4)
            if varying:
                nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], vec.inputs[0])
            nt.links.new(vec.outputs[0], _in(n, "Vector"))
            _in(n, "Center").default_value = (0.3, -0.2, 0.1)
            _in(n, "Axis").default_value = (0.3, -0.5, 0.8)
            _in(n, "Rotation").default_value = (0.4, -0.7, 1.1)
            _in(n, "Angle").default_value = 0.9
            # Into (0, 1): the row holds reflectances, clipped there.
            add = nt.nodes.new("ShaderNodeVectorMath")
            add.operation = 'MULTIPLY_ADD'
            add.inputs[1].default_value = add.inputs[2].default_value = (0.5, 0.5, 0.5)
            nt.links.new(n.outputs[0], add.inputs[0])
            return add.outputs["Vector"]
        return b
    row, folded = _program(bpy, build(False))
    assert folded.words is None
    _, program = _program(bpy, build(True))
    got = _run(program.words, np.zeros((RES * RES, 18), np.float32))[0, 0]
    np.testing.assert_allclose(got, row[5:8], rtol=2e-6, atol=2e-6)


@pytest.mark.parametrize("node", ["RGBCurve", "VectorCurve", "FloatCurve"])
@pytest.mark.parametrize("extend", ["EXTRAPOLATED", "HORIZONTAL"])
def test_curves_match_blender(bpy_kajiya, tmp_path, node, extend):
    """Curves bent off the diagonal, inputs beyond the curves' x range on
    both sides (the extension), a factor below 1."""
    def build(nt):
        n = nt.nodes.new("ShaderNode" + node)
        m = n.mapping
        m.extend = extend
        for k, c in enumerate(m.curves):
            p = c.points.new(0.3 + 0.1 * k, 0.7 - 0.15 * k)
            p.handle_type = 'AUTO'
            c.points[0].location = (0.1 * k, 0.2)
        m.update()
        v = _uv_vector(nt, (1.4, 1.3, 1.0), (-0.2, -0.15, 0.4))
        if node == "FloatCurve":
            x, _ = _xy(nt, v)
            nt.links.new(x, _in(n, "Value"))
            _in(n, "Factor").default_value = 0.85
        else:
            nt.links.new(v, n.inputs[1])
            n.inputs["Fac"].default_value = 0.85
        return n.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, tag=f"{node}{extend}")


@pytest.mark.parametrize("kind", ['LINEAR', 'QUADRATIC', 'EASING', 'DIAGONAL', 'SPHERICAL', 'QUADRATIC_SPHERE',
                                  'RADIAL'])
def test_gradient_matches_blender(bpy_kajiya, tmp_path, kind):
    def build(nt):
        g = nt.nodes.new("ShaderNodeTexGradient")
        g.gradient_type = kind
        nt.links.new(_uv_vector(nt, (2.4, 2.4, 1.0), (-1.2, -1.0, 0.2)), g.inputs["Vector"])
        return g.outputs["Color"]
    check_node(bpy_kajiya, tmp_path, build, tag=kind)


@pytest.mark.parametrize("ior", [1.1, 1.45, 2.5])
def test_fresnel_matches_blender(bpy_kajiya, tmp_path, ior):
    def build(nt):
        f = nt.nodes.new("ShaderNodeFresnel")
        f.inputs["IOR"].default_value = ior
        return f.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, perspective=True, tag=str(ior))


@pytest.mark.parametrize("blend", [0.2, 0.5, 0.85])
@pytest.mark.parametrize("output", ["Fresnel", "Facing"])
def test_layer_weight_matches_blender(bpy_kajiya, tmp_path, blend, output):
    def build(nt):
        f = nt.nodes.new("ShaderNodeLayerWeight")
        f.inputs["Blend"].default_value = blend
        return f.outputs[output]
    check_node(bpy_kajiya, tmp_path, build, perspective=True, tag=f"{output}{blend}")


def test_geometry_inputs_match_blender(bpy_kajiya, tmp_path):
    """Position, Incoming and Backfacing, at a perspective camera."""
    def build(nt):
        g = nt.nodes.new("ShaderNodeNewGeometry")
        add = nt.nodes.new("ShaderNodeVectorMath")
        nt.links.new(g.outputs["Position"], add.inputs[0])
        nt.links.new(g.outputs["Incoming"], add.inputs[1])
        m = nt.nodes.new("ShaderNodeVectorMath")
        m.operation = 'MULTIPLY_ADD'
        nt.links.new(add.outputs[0], m.inputs[0])
        m.inputs[1].default_value = (1.0, 1.0, 1.0)
        nt.links.new(g.outputs["Backfacing"], m.inputs[2])
        shift = nt.nodes.new("ShaderNodeVectorMath")
        shift.inputs[1].default_value = (1.5, 1.5, 0.0)
        nt.links.new(m.outputs[0], shift.inputs[0])
        return shift.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, perspective=True)


def test_roughness_from_a_map_range_of_a_texture_reaches_the_glossy_lobe(bpy_kajiya, tmp_path):
    """A Glossy's Roughness from Map Range of a Gradient: the program's
    roughness for the lobe is Blender's value of the Map Range."""
    def build(nt):
        g = nt.nodes.new("ShaderNodeTexGradient")
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)), g.inputs["Vector"])
        m = nt.nodes.new("ShaderNodeMapRange")
        nt.links.new(g.outputs["Fac"], m.inputs[0])
        _in(m, "To Min").default_value, _in(m, "To Max").default_value = 0.15, 0.7
        return m.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, roughness=True)


def test_principled_with_a_checker_colour_and_a_roughness_map_compiles_both(bpy_kajiya):
    """Base Color varies on the diffuse lobe, Roughness on the specular one
    (whose colour, the IOR's reflectance, stays constant)."""
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya

    def build(nt):
        ck = nt.nodes.new("ShaderNodeTexChecker")
        nt.links.new(_uv_vector(nt, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)), ck.inputs["Vector"])
        ck.inputs["Scale"].default_value = 4.0
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        nt.links.new(ck.outputs["Color"], p.inputs["Base Color"])
        m = nt.nodes.new("ShaderNodeMath")
        m.operation = 'MULTIPLY_ADD'
        nt.links.new(ck.outputs["Fac"], m.inputs[0])
        m.inputs[1].default_value, m.inputs[2].default_value = 0.5, 0.2
        nt.links.new(m.outputs[0], p.inputs["Roughness"])
        return p
    row, problems, program = shader_graph.compile_material(bscenes.node_material(bpy, build, "PR"), K.LOBE_PHONG,
                                                           materials.TextureRegistry())
    assert not problems and program.words is not None
    kinds = [int(row[4 + K.LOBE_FLOATS * i]) for i in range(int(row[3]))]
    assert sorted(kinds) == [K.LOBE_LAMBERT, K.LOBE_PHONG]
    # Two hits, one in each kind of checker cell (Fac 0 in the UV origin's cell).
    hits = np.zeros((2, 18), np.float32)
    hits[:, 0:2] = [(0.1, 0.1), (0.35, 0.1)]
    out = np.zeros((2, K.MAX_LOBES, 4), np.float32)
    K.testing.svm_run(program.words, hits, out)
    lam, pho = kinds.index(K.LOBE_LAMBERT), kinds.index(K.LOBE_PHONG)
    np.testing.assert_allclose(out[:, lam, :3], [(0.2, 0.2, 0.2), (0.8, 0.8, 0.8)], atol=1e-6)
    assert np.all(out[:, lam, 3] == -1) and np.all(out[:, pho, :3] == -1)
    np.testing.assert_allclose(out[:, pho, 3], [0.2, 0.7], atol=1e-6)


def test_texture_coordinate_reflection_matches_blender(bpy_kajiya, tmp_path):
    def build(nt):
        tc = nt.nodes.new("ShaderNodeTexCoord")
        add = nt.nodes.new("ShaderNodeVectorMath")
        add.inputs[1].default_value = (1.5, 1.5, 1.5)
        nt.links.new(tc.outputs["Reflection"], add.inputs[0])
        return add.outputs[0]
    check_node(bpy_kajiya, tmp_path, build, perspective=True)


def test_group_reroute_and_muted_node_compile_through(bpy_kajiya, tmp_path):
    """A node group (its Group Input fed from outside, a default on
    another socket), a reroute, and a muted Math node passing its first
    input through, as Blender evaluates them."""
    bpy = bpy_kajiya

    def make_group():
        if "Scaled" in bpy.data.node_groups:
            return bpy.data.node_groups["Scaled"]
        group = bpy.data.node_groups.new("Scaled", "ShaderNodeTree")
        group.interface.new_socket("Value", in_out='INPUT', socket_type='NodeSocketFloat')
        s = group.interface.new_socket("Factor", in_out='INPUT', socket_type='NodeSocketFloat')
        s.default_value = 0.5
        group.interface.new_socket("Result", in_out='OUTPUT', socket_type='NodeSocketFloat')
        gi, go = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
        mul = group.nodes.new("ShaderNodeMath")
        mul.operation = 'MULTIPLY'
        group.links.new(gi.outputs[0], mul.inputs[0])
        group.links.new(gi.outputs[1], mul.inputs[1])
        muted = group.nodes.new("ShaderNodeMath")
        muted.operation = 'SINE'
        muted.mute = True
        group.links.new(mul.outputs[0], muted.inputs[0])
        group.links.new(muted.outputs[0], go.inputs[0])
        return group

    def build(nt):
        x, _ = _xy(nt, _uv_vector(nt, (1.0, 1.0, 1.0), (0.2, 0.0, 0.0)))
        reroute = nt.nodes.new("NodeReroute")
        nt.links.new(x, reroute.inputs[0])
        g = nt.nodes.new("ShaderNodeGroup")
        g.node_tree = make_group()
        g.inputs[1].default_value = 1.7
        nt.links.new(reroute.outputs[0], g.inputs[0])
        return g.outputs[0]
    check_node(bpy, tmp_path, build)


def test_unsupported_node_warns_once_naming_it(bpy_kajiya):
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya
    default = []

    def build(nt):
        gabor = nt.nodes.new("ShaderNodeTexGabor")
        default.extend([gabor.outputs[0].default_value] * 3)
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(gabor.outputs[0], d.inputs["Color"])
        return d
    mat = bscenes.node_material(bpy, build, "Gabor")
    row, problems, program = shader_graph.compile_material(mat, K.LOBE_PHONG, materials.TextureRegistry())
    assert len(problems) == 1 and "Gabor Texture" in problems[0], problems
    assert program.words is None
    # The output socket's default value (a black lobe is dropped from the row).
    if any(default):
        np.testing.assert_allclose(row[5:8], default, atol=1e-6)
    else:
        assert row[3] == 0


@pytest.mark.parametrize("shape", ["deep", "wide"])
def test_a_graph_too_large_for_the_core_warns_and_falls_back(bpy_kajiya, shape):
    """A chain deeper than Python's recursion, or a tree needing more
    registers than the core has: one warning, the constant row, no crash."""
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya

    def build(nt):
        x, _ = _xy(nt, _uv_vector(nt))
        if shape == "deep":
            for _ in range(400):  # some five Python frames a node
                m = nt.nodes.new("ShaderNodeMath")
                nt.links.new(x, m.inputs[0])
                x = m.outputs[0]
        else:
            level = []
            for i in range(530):  # and 529 adds: over 1024 registers
                m = nt.nodes.new("ShaderNodeMath")
                m.operation = 'MULTIPLY'
                nt.links.new(x, m.inputs[0])
                m.inputs[1].default_value = i
                level.append(m.outputs[0])
            while len(level) > 1:
                nxt = []
                for a, b in zip(level[0::2], level[1::2]):
                    m = nt.nodes.new("ShaderNodeMath")
                    nt.links.new(a, m.inputs[0])
                    nt.links.new(b, m.inputs[1])
                    nxt.append(m.outputs[0])
                level = nxt
            x = level[0]
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(x, d.inputs["Color"])
        return d
    row, problems, program = shader_graph.compile_material(bscenes.node_material(bpy, build, shape), K.LOBE_PHONG,
                                                           materials.TextureRegistry())
    assert program.words is None
    assert len(problems) == 1 and ("too deep" in problems[0] or "register file" in problems[0]), problems
    assert row[3] == 1 and np.all(np.isfinite(row))


def test_constant_graph_folds_to_the_row(bpy_kajiya):
    """Math and Mix of constants: no program, the row holds the folded value."""
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya

    def build(nt):
        v = nt.nodes.new("ShaderNodeValue")
        v.outputs[0].default_value = 0.25
        m = nt.nodes.new("ShaderNodeMath")
        m.operation = 'POWER'
        nt.links.new(v.outputs[0], m.inputs[0])
        m.inputs[1].default_value = 0.5
        mix = nt.nodes.new("ShaderNodeMix")
        mix.data_type = 'RGBA'
        nt.links.new(m.outputs[0], _in(mix, "Factor_Float"))
        _in(mix, "A_Color").default_value = (0.2, 0.4, 0.6, 1)
        _in(mix, "B_Color").default_value = (1.0, 0.0, 0.2, 1)
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(_out(mix, "Result_Color"), d.inputs["Color"])
        return d
    row, problems, program = shader_graph.compile_material(bscenes.node_material(bpy, build, "Folded"),
                                                           K.LOBE_PHONG, materials.TextureRegistry())
    assert not problems and program.words is None
    np.testing.assert_allclose(row[5:8], [0.6, 0.2, 0.4], atol=1e-6)


@pytest.mark.parametrize("name", ["cornell_box", "glass", "three_spheres"])
def test_thesis_scenes_export_no_program(bpy_kajiya, tmp_path, name):
    import os
    import runpy
    from addon import export
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = str(tmp_path / f"{name}.blend")
    runpy.run_path(os.path.join(root, "scenes", f"{name}.py"))["main"]([f"{name}.py", path])
    bpy = bpy_kajiya
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    scene.render.engine = 'KAJIYA'
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8)
    assert ex.programs is None


# ---- scenes: Kajiya against Cycles -------------------------------------

def _grid_image(bpy):
    """Blender's generated colour grid, a float (linear) image. (A byte sRGB
    one Cycles interpolates before decoding, Kajiya after: they differ at
    the grid's lines, which is not the program's business.)"""
    img = bpy.data.images.new("Grid", 64, 64, float_buffer=True)
    img.generated_type = 'COLOR_GRID'
    return img


def _floor_scene(bpy, res, spp, mix_layer_weight=False, image=False, noise=False):
    """A checker floor through a Mapping node, seen at a slant under a sky
    and a sun; optionally mixed with a white diffuse by a Layer Weight's
    Facing (Kajiya's glossy lobes are not Cycles' GGX: only diffuse here)."""
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    bscenes.world(bpy, scene, color=(0.6, 0.7, 0.9), strength=1.0)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    sun.data.energy, sun.data.angle = 3.0, 0.1
    sun.rotation_euler = (0.5, 0.2, 0.0)
    scene.collection.objects.link(sun)

    def build(nt):
        mp = nt.nodes.new("ShaderNodeMapping")
        _in(mp, "Scale").default_value = (3.0, 3.0, 3.0)
        _in(mp, "Rotation").default_value = (0.0, 0.0, 0.4)
        tc = nt.nodes.new("ShaderNodeTexCoord")
        nt.links.new(tc.outputs["UV"], mp.inputs["Vector"])
        ck = nt.nodes.new("ShaderNodeTexChecker")
        ck.inputs["Scale"].default_value = 2.0
        ck.inputs["Color1"].default_value = (0.8, 0.25, 0.1, 1.0)
        ck.inputs["Color2"].default_value = (0.1, 0.3, 0.7, 1.0)
        nt.links.new(mp.outputs[0], ck.inputs["Vector"])
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(ck.outputs["Color"], d.inputs["Color"])
        if noise:
            tex = nt.nodes.new("ShaderNodeTexNoise")
            tex.inputs["Scale"].default_value, tex.inputs["Detail"].default_value = 1.5, 4.0
            nt.links.new(mp.outputs[0], tex.inputs["Vector"])
            nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        if image:
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image = _grid_image(bpy)
            nt.links.new(mp.outputs[0], tex.inputs["Vector"])
            nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        if not mix_layer_weight:
            return d
        white = nt.nodes.new("ShaderNodeBsdfDiffuse")
        white.inputs["Color"].default_value = (0.9, 0.9, 0.9, 1.0)
        mix = nt.nodes.new("ShaderNodeMixShader")
        lw = nt.nodes.new("ShaderNodeLayerWeight")
        lw.inputs["Blend"].default_value = 0.4
        nt.links.new(lw.outputs["Facing"], mix.inputs["Fac"])
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(white.outputs[0], mix.inputs[2])
        return mix

    _plane_with_uvs(bpy, scene, bscenes.node_material(bpy, build, "Floor"))
    bscenes.camera(bpy, scene, location=(0.0, -1.6, 1.3), rotation=(0.9, 0.0, 0.0), lens=30.0)
    return scene


@pytest.mark.parametrize("variant", ["checker", "layer_weight_mix", "image_through_mapping", "noise"])
def test_textured_floor_agrees_with_cycles(bpy_kajiya, tmp_path, variant):
    """Each engine twice with independent seeds; 4x4 block means within the
    measured noise (kajiya_test_util.block_z), Sidak-corrected."""
    bpy = bpy_kajiya
    res, spp, block = 32, 256, 4
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene = _floor_scene(bpy, res, spp, mix_layer_weight=variant == "layer_weight_mix",
                                 image=variant == "image_through_mapping", noise=variant == "noise")
            scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{engine}{seed}.exr"), engine)
    assert_agree(images, block, rel_floor=2e-3)


def test_every_shader_node_type_evaluates_or_warns_naming_it(bpy_kajiya):
    """Each ShaderNode type in bpy.types with a value output, feeding a
    Diffuse Color: compiled (the compiler has a handler) or exactly one
    warning that names the node. Nothing is silent."""
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mat = bpy.data.materials.new("Every")
    nt = mat.node_tree
    checked = 0
    for name in sorted(n for n in dir(bpy.types) if n.startswith("ShaderNode")):
        nt.nodes.clear()
        out = nt.nodes.new("ShaderNodeOutputMaterial")
        try:
            node = nt.nodes.new(name)
        except RuntimeError:
            continue  # abstract bases (ShaderNode, ShaderNodeTree, ShaderNodeCustomGroup)
        values = [s for s in node.outputs if s.type not in ('SHADER', 'CLOSURE') and s.enabled]
        if not values:
            continue  # shaders and outputs: materials.py's walk warns for those it does not know
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(values[0], d.inputs["Color"])
        nt.links.new(d.outputs[0], out.inputs["Surface"])
        row, problems, program = shader_graph.compile_material(mat, K.LOBE_PHONG, materials.TextureRegistry())
        checked += 1
        if hasattr(shader_graph.Compiler, "node_" + name) or name == "ShaderNodeTexImage":
            # Compiled; the only warnings allowed are about what it approximates.
            assert all(node.bl_label in p or "Generated" in p for p in problems), (name, problems)
        else:
            assert len(problems) == 1 and node.bl_label in problems[0], (name, problems)
    assert checked > 60


def test_an_incremental_export_follows_a_material_into_and_out_of_a_program(bpy_kajiya):
    """Linking a checker into a material's colour gives it a program (and
    its mesh UVs); unlinking it takes both away: each incremental export
    equals a fresh one."""
    from addon import export
    from test_viewport import _Updates
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=8, samples=1)
    bscenes.camera(bpy, scene, location=(0.0, 0.0, 3.0), rotation=(0, 0, 0))
    mat = bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "Edited")
    _plane_with_uvs(bpy, scene, mat)
    cache = export.ExportCache()
    dg = bpy.context.evaluated_depsgraph_get()
    assert cache.export(None, dg, 8, 8, incremental=True).programs is None
    nt = mat.node_tree
    diffuse = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeBsdfDiffuse")

    def link():
        ck = nt.nodes.new("ShaderNodeTexChecker")
        nt.links.new(_uv_vector(nt), ck.inputs["Vector"])
        nt.links.new(ck.outputs["Color"], diffuse.inputs["Color"])

    def unlink():
        for l in list(diffuse.inputs["Color"].links):
            nt.links.remove(l)

    for edit, has_program in ((link, True), (unlink, False)):
        with _Updates(bpy, lambda d: cache.export(None, d, 8, 8, incremental=True)):
            edit()
            bpy.context.view_layer.update()
        dg = bpy.context.evaluated_depsgraph_get()
        inc, fresh = cache.export(None, dg, 8, 8, incremental=True), export.export_scene(None, dg, 8, 8)
        assert (inc.programs is not None) == has_program == (fresh.programs is not None)
        assert (inc.uvs is not None) == has_program == (fresh.uvs is not None)
        if has_program:
            for a, b in zip(inc.programs, fresh.programs):
                np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("metallic, transmission", [(1.0, 0.0), (0.0, 1.0)])
def test_a_varying_base_colour_reaches_the_metal_and_the_glass(bpy_kajiya, metallic, transmission):
    """Principled clamps its base colour for the metal and transmission
    lobes; a colour from a varying graph must still drive them (it was
    dropped there, silently: a white metal)."""
    from addon.export import materials, shader_graph
    from addon.native import _core as K
    bpy = bpy_kajiya
    bscenes.empty(bpy)

    def build(nt):
        bsdf = nt.nodes.new("ShaderNodeBsdfPrincipled")
        bsdf.inputs["Metallic"].default_value = metallic
        bsdf.inputs["Transmission Weight"].default_value = transmission
        checker = nt.nodes.new("ShaderNodeTexChecker")
        nt.links.new(nt.nodes.new("ShaderNodeTexCoord").outputs["UV"], checker.inputs["Vector"])
        nt.links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])
        return bsdf
    mat = bscenes.node_material(bpy, build)
    row, problems, program = shader_graph.compile_material(mat, K.LOBE_MICROFACET, materials.TextureRegistry())
    assert not problems, problems
    assert program.words is not None
    assert int(program.words[3]) >= 0, "the first lobe's colour is not the program's"


def test_opcode_numbers_are_svm_h_enum():
    """The compiler's opcode numbers are svm.h's: each SVM_<NAME> in the
    opcode enum against shader_graph.<NAME>, so two branches that both
    append an opcode cannot silently share a number."""
    import pathlib
    import re
    from addon.export import shader_graph
    text = (pathlib.Path(__file__).parents[2] / "addon" / "core" / "svm.h").read_text()
    body = re.search(r"enum \{\s*SVM_END = 0,.*?SVM_OP_COUNT", text, re.S)
    assert body, "svm.h's opcode enum not found"
    names = re.findall(r"^\s*SVM_([A-Z0-9_]+)\s*(?:=\s*0\s*)?,", body.group(0), re.M)
    checked = 0
    for number, name in enumerate(names):
        if hasattr(shader_graph, name) and isinstance(getattr(shader_graph, name), int):
            assert getattr(shader_graph, name) == number, f"SVM_{name} is {number} in svm.h"
            checked += 1
    assert checked >= 40
