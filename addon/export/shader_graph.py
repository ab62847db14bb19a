"""A material's node graph -> a shader program for the core (addon/core/svm.h).

It uses materials.py's walk (Mix and Add shaders down to the BSDF nodes)
and compiles each linked input of a BSDF: nodes that depend on no hit input
are folded to constants here, in Python (but the procedural textures, which
have no Python copy), the rest become opcodes over a register file of floats, as Cycles'
SVM compiles its graph (intern/cycles/scene/svm.cpp) with constant folding
(intern/cycles/scene/constant_fold.cpp). A material whose inputs all fold
gets its row alone and runs no program; otherwise the row keeps the lobe
layout with its varying factors at fallback values, and the program gives
per lobe a colour factor (the varying colour times the varying mix weights),
a roughness, the other parameters its BSDF's varying inputs give
(GraphReader.vary: IOR, layer Fresnel, anisotropy, ...) and its own normal
where it differs from the material's, and the transparent weight
(Transparent BSDFs, Principled Alpha) where it varies.

Node groups are inlined (Group Input resolves to the group node's input in
the calling tree), reroutes followed, muted nodes pass their internal link
through. A node that cannot be compiled gives one warning naming it and its
socket's default value.
"""

import math
import struct

import numpy as np

from . import materials as M
from .nodes import node_tree as _node_tree

# Opcodes and input sources: svm.h's enums.
(END, INPUT, MATH, VECTOR_MATH, MIX_FLOAT, MIX_VECTOR, MIX_VECTOR_NU, MIX_COLOR, MAP_RANGE, CLAMP, RAMP,
 INVERT, RGB_TO_BW, AVERAGE, COMBINE, MAPPING, CHECKER, GRADIENT, IMAGE, FRESNEL, LAYER_WEIGHT,
 TRANSFORM, COLOR, WHITE_NOISE, NOISE, WAVE, MAGIC, BRICK, VORONOI, CURVES, FLOAT_CURVE,
 VECTOR_ROTATE) = range(32)
ENV_UV, SKY, LIGHT_PATH, SKY_PREETHAM = 32, 33, 34, 35  # the world's opcodes (svm.h)
NORMAL_MAP, BUMP, OBJECT_VECTOR = 36, 37, 38  # shading normals (svm.h)
AOV_VALUE, AOV_COLOR = 39, 40  # shader AOVs (svm.h)
IMAGE_PROJECT, IMAGE_BOX = 41, 42  # Image Texture projections (svm.h)
CAMERA_POINT, CAMERA_WINDOW = 43, 44  # a point into camera space, onto the film (svm.h)
SKY_HOSEK = 45  # the Hosek / Wilkie sky (svm.h)
LOBE_PARAM, LOBE_PARAM3, LOBE_NORMAL = 46, 47, 48  # a lobe's parameter, its own normal (svm.h)
# svm.h's SVM_PARAM_*: each field's offset among a lobe's parameter floats.
PARAM_IOR, PARAM_F0, PARAM_TINT, PARAM_LAYER_WEIGHT, PARAM_ASPECT, PARAM_ROTATION, PARAM_SHEEN_ROUGHNESS = \
    0, 1, 4, 7, 8, 9, 10
PARAM_VEC3 = (PARAM_F0, PARAM_TINT)
IMAGE_PROJECTIONS = ['SPHERE', 'TUBE']  # svm.h's SVM_IMAGE_*
OBJECT_NORMAL, OBJECT_DISPLACEMENT, OBJECT_POINT, OBJECT_GENERATED, OBJECT_LOCATION, OBJECT_COLOR, OBJECT_INFO = \
    range(7)  # svm.h's SVM_OBJECT_*
OBJECT_DUPLI_GENERATED, OBJECT_DUPLI_UV = 7, 8
VORONOI_FEATURES = ['F1', 'F2', 'SMOOTH_F1', 'DISTANCE_TO_EDGE', 'N_SPHERE_RADIUS']
VORONOI_METRICS = ['EUCLIDEAN', 'MANHATTAN', 'CHEBYCHEV', 'MINKOWSKI']
NOISE_TYPES = ['FBM', 'MULTIFRACTAL', 'HYBRID_MULTIFRACTAL', 'RIDGED_MULTIFRACTAL', 'HETERO_TERRAIN']
COLOR_KINDS = ['GAMMA', 'BRIGHT_CONTRAST', 'HSV_ADJUST', 'RGB_TO_HSV', 'HSV_TO_RGB', 'RGB_TO_HSL', 'HSL_TO_RGB']
IN_UV, IN_POSITION, IN_NORMAL, IN_TRUE_NORMAL, IN_INCOMING, IN_BACKFACING = range(6)
IN_RAY = 6
IN_TANGENT, IN_TANGENT_SIGN, IN_DPDX, IN_DPDY, IN_DUVDX, IN_DUVDY = range(7, 13)
IN_COLOR, IN_COLOR_ALPHA = 13, 14
IN_ORIGIN = 15
NORMAL_MAP_SPACES = ['TANGENT', 'OBJECT', 'WORLD', 'BLENDER_OBJECT', 'BLENDER_WORLD']
MAX_REGS = 1024
# The Light Path outputs the core models (svm.h's SVM_LP_*), in its order.
LIGHT_PATH_OUTPUTS = ['Is Camera Ray', 'Is Shadow Ray', 'Is Diffuse Ray', 'Is Glossy Ray', 'Is Singular Ray',
                      'Is Reflection Ray', 'Is Transmission Ray', 'Ray Depth']
# And those of a surface's shading point only (SVM_IN_DEPTHS, SVM_IN_RAY_LENGTH).
LIGHT_PATH_SURFACE_OUTPUTS = LIGHT_PATH_OUTPUTS + ['Ray Length', 'Diffuse Depth', 'Glossy Depth',
                                                   'Transmission Depth', 'Transparent Depth']
FLAG_BUMP_CORRECTION, FLAG_TANGENT, FLAG_BUMP_OFFSETS, FLAG_SMOOTH_NORMAL, FLAG_OBJECT = 1, 2, 4, 8, 16  # SVM_FLAG_*
FLAG_RAY = 32
FLAG_COLOR = 64
FLAG_CAMERA = 128
RAMP_SIZE = 256
MAX_LOBES = M.K.MAX_LOBES  # the core's (bsdf.h)
# A varying mix factor's stand-in in the row: both branches keep a lobe.
FALLBACK_FAC = 0.5
FALLBACK_ROUGHNESS = 0.5
# BSDF inputs the program gives the lobes' parameters from (GraphReader.vary),
# by node; the row's stand-in for a varying one: a value, or None for the
# socket's default (an IOR of 1, which would drop a layer, as 1.5).
_VARYING_PRINCIPLED = {"Coat Weight": FALLBACK_FAC, "Sheen Weight": FALLBACK_FAC, "Anisotropic": FALLBACK_FAC,
                       "Coat Roughness": FALLBACK_ROUGHNESS, "Specular IOR Level": 0.5, "IOR": None,
                       "Coat IOR": None, "Anisotropic Rotation": None, "Sheen Roughness": None}
_VARYING_INPUTS = {"ShaderNodeBsdfPrincipled": _VARYING_PRINCIPLED,
                   "ShaderNodeBsdfGlossy": {"Anisotropy": FALLBACK_FAC, "Rotation": None},
                   "ShaderNodeBsdfAnisotropic": {"Anisotropy": FALLBACK_FAC, "Rotation": None},
                   "ShaderNodeBsdfGlass": {"IOR": None}, "ShaderNodeBsdfRefraction": {"IOR": None}}
# Colours the row holds as layer constants, whose varying part the program gives.
_VARYING_TINTS = ("Specular Tint", "Coat Tint", "Sheen Tint")

MATH_OPS = ['ADD', 'SUBTRACT', 'MULTIPLY', 'DIVIDE', 'MULTIPLY_ADD', 'POWER', 'LOGARITHM', 'SQRT',
            'INVERSE_SQRT', 'ABSOLUTE', 'EXPONENT', 'MINIMUM', 'MAXIMUM', 'LESS_THAN', 'GREATER_THAN', 'SIGN',
            'COMPARE', 'SMOOTH_MIN', 'SMOOTH_MAX', 'ROUND', 'FLOOR', 'CEIL', 'TRUNC', 'FRACT', 'MODULO',
            'FLOORED_MODULO', 'WRAP', 'SNAP', 'PINGPONG', 'SINE', 'COSINE', 'TANGENT', 'ARCSINE', 'ARCCOSINE',
            'ARCTANGENT', 'ARCTAN2', 'SINH', 'COSH', 'TANH', 'RADIANS', 'DEGREES']
VECTOR_MATH_OPS = ['ADD', 'SUBTRACT', 'MULTIPLY', 'DIVIDE', 'MULTIPLY_ADD', 'CROSS_PRODUCT', 'PROJECT',
                   'REFLECT', 'REFRACT', 'FACEFORWARD', 'DOT_PRODUCT', 'DISTANCE', 'LENGTH', 'SCALE',
                   'NORMALIZE', 'ABSOLUTE', 'POWER', 'SIGN', 'MINIMUM', 'MAXIMUM', 'FLOOR', 'CEIL',
                   'FRACTION', 'MODULO', 'WRAP', 'SNAP', 'SINE', 'COSINE', 'TANGENT']
BLEND_MODES = ['MIX', 'ADD', 'MULTIPLY', 'SUBTRACT', 'SCREEN', 'OVERLAY', 'DIFFERENCE', 'LIGHTEN', 'DARKEN',
               'DIVIDE', 'EXCLUSION', 'SOFT_LIGHT', 'LINEAR_LIGHT']
MAP_RANGE_TYPES = ['LINEAR', 'STEPPED', 'SMOOTHSTEP', 'SMOOTHERSTEP']
MAPPING_TYPES = ['POINT', 'TEXTURE', 'VECTOR', 'NORMAL']
GRADIENT_TYPES = ['LINEAR', 'QUADRATIC', 'EASING', 'DIAGONAL', 'SPHERICAL', 'QUADRATIC_SPHERE', 'RADIAL']
LUMINANCE = (0.2126, 0.7152, 0.0722)


class Unsupported(Exception):
    """A node (or a setting of one) the compiler cannot evaluate."""


# ---- the nodes' maths, for constant folding (mirrors svm.c) --------------

def _f32(x):
    return float(np.float32(x))


def _safe_div(a, b):
    return a / b if b != 0.0 else 0.0


def _wrap(v, hi, lo):
    r = hi - lo
    return v - r * math.floor((v - lo) / r) if r != 0.0 else lo


def _smoothmin(a, b, c):
    if c == 0.0:
        return min(a, b)
    h = max(c - abs(a - b), 0.0) / c
    return min(a, b) - h * h * h * c / 6.0


def _guard(f):
    def g(*a):
        try:
            r = f(*a)
        except (ValueError, OverflowError, ZeroDivisionError):
            return 0.0
        return r if math.isfinite(r) else 0.0
    return g


def _fmod(a, b):
    return math.fmod(a, b) if b != 0.0 else 0.0


def _pow(a, b):
    if a < 0.0 and b != math.floor(b):
        return 0.0
    if a == 0.0 and b < 0.0:
        return 0.0
    return a ** b


_MATH = {
    'ADD': lambda a, b, c: a + b, 'SUBTRACT': lambda a, b, c: a - b, 'MULTIPLY': lambda a, b, c: a * b,
    'DIVIDE': lambda a, b, c: _safe_div(a, b), 'MULTIPLY_ADD': lambda a, b, c: a * b + c,
    'POWER': lambda a, b, c: _pow(a, b),
    'LOGARITHM': lambda a, b, c: _safe_div(math.log(a), math.log(b)) if a > 0 and b > 0 else 0.0,
    'SQRT': lambda a, b, c: math.sqrt(a) if a > 0 else 0.0,
    'INVERSE_SQRT': lambda a, b, c: 1.0 / math.sqrt(a) if a > 0 else 0.0,
    'ABSOLUTE': lambda a, b, c: abs(a), 'EXPONENT': lambda a, b, c: math.exp(a),
    'MINIMUM': lambda a, b, c: min(a, b), 'MAXIMUM': lambda a, b, c: max(a, b),
    'LESS_THAN': lambda a, b, c: float(a < b), 'GREATER_THAN': lambda a, b, c: float(a > b),
    'SIGN': lambda a, b, c: float((a > 0) - (a < 0)),
    'COMPARE': lambda a, b, c: float(a == b or abs(a - b) <= max(c, 1.1920929e-7)),
    'SMOOTH_MIN': lambda a, b, c: _smoothmin(a, b, c), 'SMOOTH_MAX': lambda a, b, c: -_smoothmin(-a, -b, c),
    'ROUND': lambda a, b, c: math.floor(a + 0.5), 'FLOOR': lambda a, b, c: math.floor(a),
    'CEIL': lambda a, b, c: math.ceil(a), 'TRUNC': lambda a, b, c: float(math.trunc(a)),
    'FRACT': lambda a, b, c: a - math.floor(a), 'MODULO': lambda a, b, c: _fmod(a, b),
    'FLOORED_MODULO': lambda a, b, c: a - math.floor(a / b) * b if b != 0 else 0.0,
    'WRAP': lambda a, b, c: _wrap(a, b, c), 'SNAP': lambda a, b, c: math.floor(_safe_div(a, b)) * b,
    'PINGPONG': lambda a, b, c: abs(((a - b) / (2 * b)) % 1.0 * 2 * b - b) if b != 0 else 0.0,
    'SINE': lambda a, b, c: math.sin(a), 'COSINE': lambda a, b, c: math.cos(a),
    'TANGENT': lambda a, b, c: math.tan(a), 'ARCSINE': lambda a, b, c: math.asin(min(max(a, -1.0), 1.0)),
    'ARCCOSINE': lambda a, b, c: math.acos(min(max(a, -1.0), 1.0)), 'ARCTANGENT': lambda a, b, c: math.atan(a),
    'ARCTAN2': lambda a, b, c: math.atan2(a, b), 'SINH': lambda a, b, c: math.sinh(a),
    'COSH': lambda a, b, c: math.cosh(a), 'TANH': lambda a, b, c: math.tanh(a),
    'RADIANS': lambda a, b, c: a * math.pi / 180.0, 'DEGREES': lambda a, b, c: a * 180.0 / math.pi,
}
_MATH = {k: _guard(f) for k, f in _MATH.items()}


def _vnorm(a):
    n = math.sqrt(sum(x * x for x in a))
    return tuple(x / n for x in a) if n > 0 else (0.0, 0.0, 0.0)


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _axis(f, a, b):
    return tuple(f(x, y, 0.0) for x, y in zip(a, b))


def _vector_math(op, a, b, c, s):
    """(vector, value) of Vector Math."""
    z = (0.0, 0.0, 0.0)
    if op == 'ADD': return tuple(x + y for x, y in zip(a, b)), 0.0
    if op == 'SUBTRACT': return tuple(x - y for x, y in zip(a, b)), 0.0
    if op == 'MULTIPLY': return tuple(x * y for x, y in zip(a, b)), 0.0
    if op == 'DIVIDE': return tuple(_safe_div(x, y) for x, y in zip(a, b)), 0.0
    if op == 'MULTIPLY_ADD': return tuple(x * y + w for x, y, w in zip(a, b, c)), 0.0
    if op == 'CROSS_PRODUCT':
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]), 0.0
    if op == 'PROJECT':
        bb = _dot(b, b)
        return (tuple(x * _dot(a, b) / bb for x in b) if bb != 0 else z), 0.0
    if op == 'REFLECT':
        n = _vnorm(b)
        return tuple(x - 2 * _dot(n, a) * y for x, y in zip(a, n)), 0.0
    if op == 'REFRACT':
        n = _vnorm(b)
        d = _dot(n, a)
        k = 1 - s * s * (1 - d * d)
        return (z if k < 0 else tuple(s * x - (s * d + math.sqrt(k)) * y for x, y in zip(a, n))), 0.0
    if op == 'FACEFORWARD': return (a if _dot(c, b) < 0 else tuple(-x for x in a)), 0.0
    if op == 'DOT_PRODUCT': return z, _dot(a, b)
    if op == 'DISTANCE': return z, math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))
    if op == 'LENGTH': return z, math.sqrt(_dot(a, a))
    if op == 'SCALE': return tuple(x * s for x in a), 0.0
    if op == 'NORMALIZE': return _vnorm(a), 0.0
    if op == 'ABSOLUTE': return tuple(abs(x) for x in a), 0.0
    if op == 'POWER': return _axis(_MATH['POWER'], a, b), 0.0
    if op == 'SIGN': return _axis(_MATH['SIGN'], a, b), 0.0
    if op == 'MINIMUM': return tuple(map(min, a, b)), 0.0
    if op == 'MAXIMUM': return tuple(map(max, a, b)), 0.0
    if op == 'FLOOR': return tuple(float(math.floor(x)) for x in a), 0.0
    if op == 'CEIL': return tuple(float(math.ceil(x)) for x in a), 0.0
    if op == 'FRACTION': return tuple(x - math.floor(x) for x in a), 0.0
    if op == 'MODULO': return _axis(_MATH['MODULO'], a, b), 0.0
    if op == 'WRAP': return tuple(_wrap(x, y, w) for x, y, w in zip(a, b, c)), 0.0
    if op == 'SNAP': return _axis(_MATH['SNAP'], a, b), 0.0
    if op == 'SINE': return tuple(math.sin(x) for x in a), 0.0
    if op == 'COSINE': return tuple(math.cos(x) for x in a), 0.0
    if op == 'TANGENT': return tuple(_guard(math.tan)(x) for x in a), 0.0
    raise Unsupported(op)


def _blend(mode, a, b, t):
    tm = 1.0 - t
    if mode == 'MIX': return tm * a + t * b
    if mode == 'ADD': return a + t * b
    if mode == 'MULTIPLY': return a * (tm + t * b)
    if mode == 'SUBTRACT': return a - t * b
    if mode == 'SCREEN': return 1 - (tm + t * (1 - b)) * (1 - a)
    if mode == 'OVERLAY': return a * (tm + 2 * t * b) if a < 0.5 else 1 - (tm + 2 * t * (1 - b)) * (1 - a)
    if mode == 'DIFFERENCE': return tm * a + t * abs(a - b)
    if mode == 'LIGHTEN': return tm * a + t * max(a, b)
    if mode == 'DARKEN': return tm * a + t * min(a, b)
    if mode == 'DIVIDE': return tm * a + t * a / b if b != 0 else a
    if mode == 'EXCLUSION': return max(tm * a + t * (a + b - 2 * a * b), 0.0)
    if mode == 'SOFT_LIGHT': return tm * a + t * ((1 - a) * b * a + a * (1 - (1 - b) * (1 - a)))
    if mode == 'LINEAR_LIGHT': return a + t * (2 * b - 1)
    raise Unsupported(mode)


def _smoothstep(e0, e1, x):
    if x < e0: return 0.0
    if x >= e1: return 1.0
    t = (x - e0) / (e1 - e0)
    return t * t * (3 - 2 * t)


def _smootherstep(e0, e1, x):
    t = min(max(_safe_div(x - e0, e1 - e0), 0.0), 1.0)
    return t * t * t * (t * (t * 6 - 15) + 10)


def _map_range(kind, clamp, v, fmin, fmax, tmin, tmax, steps):
    if kind == 'STEPPED':
        f = _safe_div(v - fmin, fmax - fmin)
        f = math.floor(f * (steps + 1)) / steps if steps > 0 else 0.0
    elif kind == 'SMOOTHSTEP':
        f = 1 - _smoothstep(fmax, fmin, v) if fmin > fmax else _smoothstep(fmin, fmax, v)
    elif kind == 'SMOOTHERSTEP':
        f = 1 - _smootherstep(fmax, fmin, v) if fmin > fmax else _smootherstep(fmin, fmax, v)
    else:
        f = _safe_div(v - fmin, fmax - fmin)
    r = tmin + f * (tmax - tmin)
    if clamp and kind in ('LINEAR', 'STEPPED'):
        lo, hi = (tmax, tmin) if tmin > tmax else (tmin, tmax)
        r = min(max(r, lo), hi)
    return r


def _euler(e, v, inverse=False):
    cx, sx, cy, sy, cz, sz = math.cos(e[0]), math.sin(e[0]), math.cos(e[1]), math.sin(e[1]), math.cos(e[2]), math.sin(e[2])
    rows = ((cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz),
            (cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz),
            (-sy, cy * sx, cy * cx))
    if not inverse:
        return tuple(_dot(r, v) for r in rows)
    return tuple(sum(rows[i][j] * v[i] for i in range(3)) for j in range(3))


def _mapping(kind, v, loc, rot, scale):
    if kind == 'TEXTURE':
        p = _euler(rot, tuple(x - y for x, y in zip(v, loc)), True)
        return tuple(_safe_div(x, s) for x, s in zip(p, scale))
    if kind == 'VECTOR':
        return _euler(rot, tuple(x * s for x, s in zip(v, scale)))
    if kind == 'NORMAL':
        return _vnorm(_euler(rot, tuple(_safe_div(x, s) for x, s in zip(v, scale))))
    return tuple(x + y for x, y in zip(_euler(rot, tuple(x * s for x, s in zip(v, scale))), loc))


def _mapping_matrix(kind, loc, rot, scale):
    """A Mapping of constant location, rotation and scale as a 3x4 affine
    matrix (rows), and whether the result is normalised: the trigonometry
    done once here instead of at every hit."""
    cols = [_mapping('VECTOR' if kind == 'POINT' else kind, e, loc, rot, scale) if kind != 'NORMAL' else None
            for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
    if kind == 'NORMAL':
        inv = [_safe_div(1.0, s) for s in scale]
        cols = [_euler(rot, tuple(inv[i] if i == j else 0.0 for i in range(3))) for j in range(3)]
        t = (0.0, 0.0, 0.0)
    elif kind == 'TEXTURE':
        # (v - loc) through the inverse rotation, then / scale: linear part from the unit
        # vectors with loc zero, the translation as the image of the origin.
        cols = [_mapping('TEXTURE', e, (0.0, 0.0, 0.0), rot, scale)
                for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
        t = _mapping('TEXTURE', (0.0, 0.0, 0.0), loc, rot, scale)
    else:
        t = tuple(loc) if kind == 'POINT' else (0.0, 0.0, 0.0)
    rows = [(cols[0][i], cols[1][i], cols[2][i], t[i]) for i in range(3)]
    return [x for row in rows for x in row], kind == 'NORMAL'


def _checker(p):
    par = [int(abs(math.floor((x + 1e-6) * 0.999999))) % 2 if math.isfinite(x) else 0 for x in p]
    return 1.0 if (par[0] == par[1]) == bool(par[2]) else 0.0


def _gradient(kind, p):
    x, y = p[0], p[1]
    if kind == 'LINEAR': r = x
    elif kind == 'QUADRATIC': r = max(x, 0.0) ** 2
    elif kind == 'EASING':
        t = min(max(x, 0.0), 1.0)
        r = t * t * (3 - 2 * t)
    elif kind == 'DIAGONAL': r = (x + y) * 0.5
    elif kind == 'RADIAL': r = math.atan2(y, x) / (2 * math.pi) + 0.5
    else:
        s = max(0.999999 - math.sqrt(_dot(p, p)), 0.0)
        r = s * s if kind == 'QUADRATIC_SPHERE' else s
    return min(max(r, 0.0), 1.0)


def _rgb_to_hsv(c):
    mx, mn = max(c), min(c)
    d = mx - mn
    s = d / mx if mx != 0 else 0.0
    h = 0.0
    if s != 0:
        k = [(mx - x) / d for x in c]
        h = (k[2] - k[1] if c[0] == mx else 2 + k[0] - k[2] if c[1] == mx else 4 + k[1] - k[0]) / 6
        h += 1.0 if h < 0 else 0.0
    return (h, s, mx)


def _hsv_to_rgb(c):
    h, s, v = c
    if s == 0:
        return (v, v, v)
    h = 0.0 if h == 1.0 else h
    h *= 6
    i = math.floor(h)
    f = h - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][int(min(max(i, 0), 5))]


def _rgb_to_hsl(c):
    mx, mn = max(c), min(c)
    l = (mx + mn) / 2
    if mx == mn:
        return (0.0, 0.0, l)
    d = mx - mn
    s = d / (2 - mx - mn) if l > 0.5 else d / (mx + mn)
    r, g, b = c
    h = (g - b) / d + (6 if g < b else 0) if mx == r else (b - r) / d + 2 if mx == g else (r - g) / d + 4
    return (h / 6, s, l)


def _hsl_to_rgb(c):
    h, s, l = c
    cl = lambda x: min(max(x, 0.0), 1.0)
    n = (cl(abs(h * 6 - 3) - 1), cl(2 - abs(h * 6 - 2)), cl(2 - abs(h * 6 - 4)))
    chroma = (1 - abs(2 * l - 1)) * s
    return tuple((x - 0.5) * chroma + l for x in n)


def _color_op(kind, c, a, b, h, fac):
    if kind == 'GAMMA':
        return (1.0, 1.0, 1.0) if a == 0 else tuple(_guard(lambda x: x ** a if x > 0 else x)(x) for x in c)
    if kind == 'BRIGHT_CONTRAST':
        return tuple(max((1 + b) * x + a - 0.5 * b, 0.0) for x in c)
    if kind == 'HSV_ADJUST':
        hh, ss, vv = _rgb_to_hsv(c)
        o = _hsv_to_rgb((((hh + a + 0.5) % 1.0), min(max(ss * b, 0.0), 1.0), vv * h))
        return tuple(max(x + (y - x) * fac, 0.0) for x, y in zip(c, o))
    return {'RGB_TO_HSV': _rgb_to_hsv, 'HSV_TO_RGB': _hsv_to_rgb, 'RGB_TO_HSL': _rgb_to_hsl,
            'HSL_TO_RGB': _hsl_to_rgb}[kind](c)


def _jenkins(words):
    """svm.c's jenkins_hash of up to four 32-bit words."""
    M = 0xFFFFFFFF
    rot = lambda x, k: ((x << k) | (x >> (32 - k))) & M
    a = b = c = (0xdeadbeef + (len(words) << 2) + 13) & M
    k = list(words)
    if len(k) == 4:
        a, b, c = (a + k[0]) & M, (b + k[1]) & M, (c + k[2]) & M
        for x, y, z, r in ((0, 2, 1, 4), (1, 0, 2, 6), (2, 1, 0, 8), (0, 2, 1, 16), (1, 0, 2, 19), (2, 1, 0, 4)):
            v = [a, b, c]
            v[x] = ((v[x] - v[y]) & M) ^ rot(v[y], r)
            v[y] = (v[y] + v[z]) & M
            a, b, c = v
        a = (a + k[3]) & M
    else:
        if len(k) > 2: c = (c + k[2]) & M
        if len(k) > 1: b = (b + k[1]) & M
        a = (a + k[0]) & M
    for x, y, r in ((2, 1, 14), (0, 2, 11), (1, 0, 25), (2, 1, 16), (0, 2, 4), (1, 0, 14), (2, 1, 24)):
        v = [a, b, c]
        v[x] = ((v[x] ^ v[y]) - rot(v[y], r)) & M
        a, b, c = v
    return c


def _hash_floats(fs):
    words = struct.unpack(f"<{len(fs)}I", struct.pack(f"<{len(fs)}f", *fs))
    return _f32(np.float32(_jenkins(words)) * np.float32(1.0 / 0xFFFFFFFF))


def _white_noise(dims, p, w):
    if dims == 1:
        k = [w]
    elif dims == 2:
        k = [p[0], p[1]]
    elif dims == 3:
        k = list(p)
    else:
        k = [p[0], p[1], p[2], w]
    v = _hash_floats(k)
    if dims == 4:
        return v, (v, _hash_floats([k[2], k[0], k[3], k[1]]), _hash_floats([k[3], k[2], k[1], k[0]]))
    return v, (v, _hash_floats(k + [1.0]), _hash_floats(k + [2.0]))


def _curve_table(mapping, channels, combined):
    """Blender's curve mapping sampled as Cycles samples it
    (intern/cycles/blender/util.h, curvemapping_color_to_array): over the x
    range of the curves' end points, each channel through the combined
    curve first for RGB Curves. Returns (min_x, range_x, rows of 4)."""
    if hasattr(mapping, "initialize"):
        mapping.initialize()
    mapping.update()
    curves = list(mapping.curves)
    used = curves[:channels + (1 if combined else 0)]
    lo = min(c.points[0].location[0] for c in used)
    hi = max(c.points[-1].location[0] for c in used)
    rng = hi - lo
    rows = []
    for i in range(RAMP_SIZE):
        t = _f32(lo + i / (RAMP_SIZE - 1) * rng)
        x = mapping.evaluate(curves[3], t) if combined else t
        vals = [mapping.evaluate(curves[k], x) for k in range(channels)]
        rows.append(tuple(vals + [0.0] * (4 - channels)))
    return lo, rng, rows


def _table_lookup(rows, col, f, extrapolate):
    n = RAMP_SIZE
    if extrapolate and (f < 0 or f > 1):
        t0, t1 = (rows[0][col], rows[1][col]) if f < 0 else (rows[n - 1][col], rows[n - 2][col])
        return t0 + (t0 - t1) * (-f if f < 0 else f - 1) * (n - 1)
    f = min(max(f, 0.0), 1.0) * (n - 1)
    i = min(int(f), n - 1)
    t = f - i
    a = rows[i][col]
    return (1 - t) * a + t * rows[i + 1][col] if t > 0 else a


def _ramp_lookup(table, f, constant):
    f = min(max(f, 0.0), 1.0) * (RAMP_SIZE - 1)
    i = min(int(f), RAMP_SIZE - 1)
    t = f - i
    a = table[i]
    if not constant and t > 0:
        a = tuple((1 - t) * x + t * y for x, y in zip(a, table[i + 1]))
    return a


# ---- values and the program being built ---------------------------------

class Value:
    """A float (size 1) or vec3 (size 3): a Python constant, or a register."""
    __slots__ = ("size", "const", "reg")

    def __init__(self, size, const=None, reg=None):
        self.size, self.const, self.reg = size, const, reg

    @property
    def is_const(self):
        return self.const is not None


def const(x):
    if isinstance(x, (int, float)):
        return Value(1, float(x))
    return Value(3, tuple(float(c) for c in x[:3]))


class Program:
    """Registers, constants and code of one material's program."""

    def __init__(self):
        self.consts = []       # constant registers' values, from register 0
        self.const_reg = {}
        self.code = []         # words: ints, or floats wrapped in a 1-tuple
        self.nregs = 0
        self.inputs = {}       # IN_* -> its Value
        self.reads_uv = False
        # IN_* -> a callable giving the Value that stands for it: a Bump's
        # height at an offset point, the surface under a displacement's normal.
        self.overrides = {}
        self.tangent_maps = set()  # the UV maps ('' the render-active one) whose tangents are read
        self.reads_hit = set()     # IN_* that opcodes read from the hit directly (BUMP's offsets)
        self.reads_object = False  # an object-space node: the core needs each triangle's object transform
        self.reads_generated = False  # the mesh's texture space (mesh.texture_space)
        self.reads_camera = False  # the camera's transform (SVM_FLAG_CAMERA)
        self.coord_memo = {}       # (SVM_OBJECT_* kind, id of its input) -> (input, Value): made once
        self.color_attribute = None  # the mesh attribute IN_COLOR reads ('' the default colour), if any

    # Constants get registers before any temporary: they are laid out first.
    def reg(self, v):
        if not v.is_const:
            return v.reg
        key = v.const if v.size == 3 else (v.const,)
        if key not in self.const_reg:
            self.const_reg[key] = len(self.consts)
            self.consts.extend(key)
        return self.const_reg[key]

    def temp(self, size):
        """A fresh register (or three); the total is checked once, in finish()."""
        r = self.nregs
        self.nregs += size
        return Value(size, reg=r)

    def emit(self, *words):
        for w in words:
            if isinstance(w, Value) and w.is_const:
                self.reg(w)  # into the pool now: it is fixed before the code is laid out
        self.code.extend(words)

    def input(self, which):
        if which in self.overrides:
            return self.overrides[which]()
        if which not in self.inputs:
            v = self.temp(3)
            self.emit(INPUT, which, v)
            self.inputs[which] = v
            self.reads_uv |= which == IN_UV
        return self.inputs[which]

    def words(self, lobe_regs, normal=None, bump_correction=False, smooth_normal=False, transparent=None,
              emission=None):
        """The program as int32 words (svm.h's layout); normal: the shading
        normal's Value (a vec3), or None, whether its Bump Map Correction is
        on and whether it is the surface's own (a Displacement's bump);
        `transparent` the vec3 Value of the transparent weight, or None for
        the row's, `emission` likewise of the emitted radiance."""
        nconst = len(self.consts)
        # Temporaries were numbered from 0 apart from the constants: shift them past.
        out = []
        for w in self.code:
            if isinstance(w, Value):
                out.append(self.reg(w) if w.is_const else w.reg + self._base)
            elif isinstance(w, tuple):
                out.append(struct.unpack("<i", struct.pack("<f", w[0]))[0])
            else:
                out.append(int(w))
        out.append(END)
        header = [self._base + self.nregs, nconst, len(out)]
        for c, r in lobe_regs + [(None, None)] * (MAX_LOBES - len(lobe_regs)):
            header += [-1 if c is None else c.reg + self._base, -1 if r is None else r.reg + self._base]
        header.append(-1 if normal is None else self.reg(normal) if normal.is_const else normal.reg + self._base)
        flags = (FLAG_BUMP_CORRECTION if bump_correction else 0) | (FLAG_TANGENT if self.tangent_maps else 0)
        flags |= FLAG_SMOOTH_NORMAL if smooth_normal else 0
        flags |= FLAG_OBJECT if self.reads_object else 0
        reads = set(self.inputs) | self.reads_hit
        flags |= FLAG_BUMP_OFFSETS if reads & {IN_DPDX, IN_DPDY, IN_DUVDX, IN_DUVDY} else 0
        flags |= FLAG_RAY if IN_RAY in reads else 0
        flags |= FLAG_COLOR if reads & {IN_COLOR, IN_COLOR_ALPHA} else 0
        flags |= FLAG_CAMERA if self.reads_camera else 0
        header.append(flags)
        assert transparent is None or not transparent.is_const
        header.append(-1 if transparent is None else transparent.reg + self._base)  # SVM_HEADER_TRANSPARENT
        assert emission is None or not emission.is_const
        header.append(-1 if emission is None else emission.reg + self._base)  # SVM_HEADER_EMISSION
        assert not any(v is not None and v.is_const for pair in lobe_regs for v in pair)
        consts = np.asarray(self.consts, np.float32).view(np.int32).tolist()
        return np.asarray(header + consts + out, np.int32)

    def finish(self):
        """Fixes the constant pool: no constant may be added after this."""
        self._base = len(self.consts)
        if self._base + self.nregs > MAX_REGS:
            raise Unsupported("a node graph larger than the core's register file")


# ---- the compiler --------------------------------------------------------

def _socket(node, ident):
    for s in node.inputs:
        if s.identifier == ident:
            return s
    for s in node.inputs:
        if s.name == ident:
            return s
    raise KeyError(ident)


def _default(socket):
    v = getattr(socket, "default_value", None)
    if v is None:
        return None
    try:
        return const(tuple(v)) if len(v) >= 3 else const(float(v[0]))
    except TypeError:
        return const(float(v))


_SIZE = {'VALUE': 1, 'INT': 1, 'BOOLEAN': 1, 'RGBA': 3, 'VECTOR': 3}


class Compiler:
    """Compiles the inputs of one material's shader nodes into a Program."""

    def __init__(self, textures):
        self.textures = textures
        self.p = Program()
        self.problems = []
        self.memo = {}
        # Which evaluation the nodes compile for: () the point itself, then a
        # path of bump offsets (1 along dPdx, 2 along dPdy) and 'N' for the
        # surface under a displacement's normal; part of the memo's key.
        self.variant = ()
        self.material_index = 0  # the material's pass_index, set by compile_material

    # -- links -------------------------------------------------------------
    def _resolve(self, socket, ctx):
        """(node, output socket, ctx) feeding `socket`, or (None, socket
        whose default applies, ctx)."""
        for _ in range(10000):
            if not socket.is_linked:
                return None, socket, ctx
            link = socket.links[0]
            if not link.is_valid or getattr(link, "is_muted", False):
                return None, socket, ctx
            node, out = link.from_node, link.from_socket
            if node.bl_idname == "NodeReroute":
                socket = node.inputs[0]
            elif node.mute:
                through = [il.from_socket for il in node.internal_links if il.to_socket.identifier == out.identifier]
                if not through:
                    return None, socket, ctx
                socket = through[0]
            elif node.bl_idname == "NodeGroupInput":
                if not ctx:
                    return None, socket, ctx
                group = ctx[-1]
                ctx = ctx[:-1]
                socket = _socket(group, out.identifier)
            elif node.bl_idname == "ShaderNodeGroup":
                tree = node.node_tree
                outs = [n for n in tree.nodes if n.bl_idname == "NodeGroupOutput"] if tree else []
                outs.sort(key=lambda n: not getattr(n, "is_active_output", False))
                if not outs:
                    self.problems.append(f"group {node.label or node.name} without a Group Output")
                    return None, socket, ctx
                ctx = ctx + (node,)
                socket = _socket(outs[0], out.identifier)
            else:
                return node, out, ctx
        return None, socket, ctx

    def input(self, socket, ctx=(), size=None):
        """The Value of an input socket, converted to `size` floats."""
        node, out, ctx2 = self._resolve(socket, ctx)
        if node is None:
            v = _default(out)
            if v is None:
                v = const(0.0)
            from_type = out.type
        else:
            v = self.output(node, out, ctx2)
            from_type = out.type
        size = size or _SIZE.get(socket.type, v.size)
        return self.convert(v, from_type, size)

    def convert(self, v, from_type, size):
        if v.size == size:
            return v
        if size == 3:  # a float read as a colour or vector
            if v.is_const:
                return const((v.const,) * 3)
            return self.combine(v, v, v)
        # A colour read as a float is its luminance, a vector its average (Cycles' convert nodes).
        if from_type == 'RGBA':
            if v.is_const:
                return const(_dot(v.const, LUMINANCE))
            r = self.p.temp(1)
            self.p.emit(RGB_TO_BW, r, v)
            return r
        if v.is_const:
            return const(sum(v.const) / 3.0)
        r = self.p.temp(1)
        self.p.emit(AVERAGE, r, v)
        return r

    def combine(self, x, y, z):
        if x.is_const and y.is_const and z.is_const:
            return const((x.const, y.const, z.const))
        r = self.p.temp(3)
        self.p.emit(COMBINE, r, x, y, z)
        return r

    def component(self, v, i):
        if v.is_const:
            return const(v.const[i])
        return Value(1, reg=v.reg + i)

    def output(self, node, out, ctx):
        key = (node.as_pointer(), tuple(n.as_pointer() for n in ctx), self.variant)
        if key not in self.memo:
            self.memo[key] = self._node(node, ctx)
        outs = self.memo[key]
        if outs is None or out.identifier not in outs:
            d = _default(out)
            return d if d is not None else const(0.0)
        return outs[out.identifier]

    def _node(self, node, ctx):
        fn = getattr(self, "node_" + node.bl_idname, None)
        if fn is None:
            self.problems.append(f"{node.bl_label} node (its output's default used)")
            return None
        try:
            return fn(node, lambda ident, size=None: self.input(_socket(node, ident), ctx, size))
        except Unsupported as e:
            self.problems.append(f"{node.bl_label} node: {e} (its output's default used)")
            return None
        except (KeyError, AttributeError) as e:  # a socket or setting another Blender names otherwise
            self.problems.append(f"{node.bl_label} node: {e!r} not read (its output's default used)")
            return None

    # Light Path outputs that are exactly 0 where this compiler's program runs, and those it reads.
    light_path_zero = ('Is Volume Scatter Ray', 'Portal Depth')
    light_path_outputs = LIGHT_PATH_SURFACE_OUTPUTS
    where = "in a material"

    def node_ShaderNodeLightPath(self, node, inp):
        """The ray's kind, depths and length at the shading point (svm.c's
        light_path, SVM_IN_RAY); the rest 0, warned by name."""
        outs = {}
        for out in node.outputs:
            if not out.is_linked:
                continue
            if out.name in self.light_path_outputs:
                r = self.p.temp(1)
                self.p.emit(LIGHT_PATH, LIGHT_PATH_SURFACE_OUTPUTS.index(out.name), r)
                self.p.reads_hit.add(IN_RAY)
                outs[out.identifier] = r
            elif out.name in self.light_path_zero:
                outs[out.identifier] = const(0.0)
            else:
                self.problems.append(f"Light Path {out.name} {self.where} (0 used)")
        return outs

    # -- helpers that fold or emit ----------------------------------------
    def math(self, op, a, b=None, c=None):
        b = b or const(0.0)
        c = c or const(0.0)
        if a.is_const and b.is_const and c.is_const:
            return const(_MATH[op](a.const, b.const, c.const))
        r = self.p.temp(1)
        self.p.emit(MATH, MATH_OPS.index(op), r, a, b, c)
        return r

    def clamp01(self, v):
        return self.math('MINIMUM', self.math('MAXIMUM', v, const(0.0)), const(1.0))

    def mul3(self, a, b):
        return self._vector_op('MULTIPLY', a, b)

    def add3(self, a, b):
        return self._vector_op('ADD', a, b)

    def _vector_op(self, op, a, b):
        if a.is_const and b.is_const:
            return const(_vector_math(op, a.const, b.const, a.const, 0.0)[0])
        r = self.p.temp(3)
        self.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index(op), r, self.p.temp(1), a, b, b, const(0.0))
        return r

    def scale3(self, v, s):
        """vec3 v times float s."""
        if v.is_const and s.is_const:
            return const(tuple(x * s.const for x in v.const))
        r = self.p.temp(3)
        self.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index('SCALE'), r, self.p.temp(1), v, v, v, s)
        return r

    # -- inputs at the hit --------------------------------------------------
    def node_ShaderNodeTexCoord(self, node, inp):
        linked = {s.name for s in node.outputs if s.is_linked}
        n = self.p.input(IN_NORMAL) if linked & {"Normal", "Reflection"} else None
        outs = {"UV": self.p.input(IN_UV) if "UV" in linked else None, "Normal": n,
                "Camera": self.camera_position() if "Camera" in linked else None,
                "Window": self.camera_position(CAMERA_WINDOW) if "Window" in linked else None}
        if node.outputs["Generated"].is_linked:
            outs["Generated"] = self.generated()
        if node.from_instancer:
            # The instancer's coordinates at the instance's emission point (Cycles' NODE_TEXCO_DUPLI_*).
            for name, kind in (("Generated", OBJECT_DUPLI_GENERATED), ("UV", OBJECT_DUPLI_UV)):
                if name in linked:
                    outs[name] = self.instancer_coords(kind)
        if node.outputs["Object"].is_linked:
            if node.object is not None:
                # Another object's space: its inverse world matrix now (Cycles' NODE_TEXCO_OBJECT with a transform).
                m = node.object.matrix_world.inverted()
                r = self.p.temp(3)
                self.p.emit(TRANSFORM, 0, r, self.world_position(), *[(float(m[i][j]),) for i in range(3) for j in range(4)])
                outs["Object"] = r
            else:
                outs["Object"] = self.object_position()
        stand_in = {"Normal": "world normal"}
        for name, used in stand_in.items():
            if node.outputs[name].is_linked:
                self.problems.append(f"Texture Coordinate {name} (the {used} used)")
        if node.outputs["Reflection"].is_linked:
            # The incoming direction mirrored about the normal, in world space
            # (Cycles' NODE_TEXCO_REFLECTION): 2 (N . I) N - I = reflect(-I, N).
            minus_i, r = self.p.temp(3), self.p.temp(3)
            i = self.p.input(IN_INCOMING)
            self.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index('SCALE'), minus_i, self.p.temp(1), i, i, i, const(-1.0))
            self.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index('REFLECT'), r, self.p.temp(1), minus_i, n, n, const(0.0))
            outs["Reflection"] = r
        return {k: v for k, v in outs.items() if v is not None}

    def camera_position(self, op=CAMERA_POINT):
        """The hit (or a Bump's offset point) in Cycles' camera space:
        x right, y up, z along the view (kernel_data.cam.worldtocamera); with
        CAMERA_WINDOW, its place on the film (Texture Coordinate's Window)."""
        self.p.reads_camera = True
        r = self.p.temp(3)
        self.p.emit(op, r, self.p.input(IN_POSITION))
        return r

    def node_ShaderNodeCameraData(self, node, inp):
        """Cycles' svm_node_camera: the camera-space point normalised, its z
        and its length."""
        v = self.camera_position()
        return {"View Vector": self._vector_op('NORMALIZE', v, v), "View Z Depth": self.component(v, 2),
                "View Distance": self.vector_math('LENGTH', v, v)[1]}

    def world_position(self):
        """The hit's world position: the core's positions are relative to the
        scene's origin (the camera's, export/__init__.py), added back here so
        that a Bump's offset positions (IN_POSITION overridden) keep it."""
        return self.add3(self.p.input(IN_POSITION), self.p.input(IN_ORIGIN))

    def object_position(self):
        """The hit in its object's space (Cycles' Texture Coordinate Object):
        the scene position, or the Bump's offset one, through the object's
        inverse transform."""
        pos = self.p.input(IN_POSITION)
        key = (OBJECT_POINT, id(pos))
        memo = self.p.coord_memo
        if key not in memo:
            self.p.reads_object = True
            r = self.p.temp(3)
            self.p.emit(OBJECT_VECTOR, OBJECT_POINT, r, pos)
            memo[key] = (pos, r)  # pos kept alive: its id is the key
        return memo[key][1]

    def generated(self):
        """Blender's Generated coordinates: the object-space position mapped
        by the mesh's texture space (mesh.texture_space)."""
        o = self.object_position()
        self.p.reads_generated = True
        key = (OBJECT_GENERATED, id(o))
        memo = self.p.coord_memo
        if key not in memo:
            r = self.p.temp(3)
            self.p.emit(OBJECT_VECTOR, OBJECT_GENERATED, r, o)
            memo[key] = (o, r)
        return memo[key][1]

    def node_ShaderNodeObjectInfo(self, node, inp):
        """The shaded object's location, colour, alpha, pass index and random
        (mesh.object_info), from its object_coords row."""
        linked = {s.name for s in node.outputs if s.is_linked}
        # The shading material's pass_index (Cycles' NODE_INFO_MAT_INDEX): one a material, a constant.
        outs = {"Material Index": const(float(self.material_index))}
        for kind, names in ((OBJECT_LOCATION, ("Location",)), (OBJECT_COLOR, ("Color",)),
                            (OBJECT_INFO, ("Alpha", "Object Index", "Random"))):
            if linked & set(names):
                self.p.reads_object = True
                r = self.p.temp(3)
                self.p.emit(OBJECT_VECTOR, kind, r, const((0.0, 0.0, 0.0)))
                if len(names) == 1:
                    outs[names[0]] = r
                else:
                    outs.update({n: self.component(r, i) for i, n in enumerate(names)})
        return outs

    def instancer_coords(self, kind):
        """From Instancer's Generated or UV, constant over an instance
        (mesh.instancer_coords), from its object_coords row."""
        self.p.reads_object = True
        r = self.p.temp(3)
        self.p.emit(OBJECT_VECTOR, kind, r, const((0.0, 0.0, 0.0)))
        return r

    def node_ShaderNodeUVMap(self, node, inp):
        if node.from_instancer:
            return {"UV": self.instancer_coords(OBJECT_DUPLI_UV)}
        if node.uv_map:
            self.problems.append(f"UV Map '{node.uv_map}' (the render-active map used)")
        return {"UV": self.p.input(IN_UV)}

    def node_ShaderNodeNewGeometry(self, node, inp):
        for name in ("Tangent", "Parametric", "Pointiness", "Random Per Island"):
            if node.outputs[name].is_linked:
                self.problems.append(f"Geometry {name} (0 used)")
        return {"Position": self.world_position(), "Normal": self.p.input(IN_NORMAL),
                "True Normal": self.p.input(IN_TRUE_NORMAL), "Incoming": self.p.input(IN_INCOMING),
                "Backfacing": self.component(self.p.input(IN_BACKFACING), 0)}

    # A world has no mesh attributes (WorldCompiler).
    mesh_attributes = True

    def attribute(self, name):
        """(RGB, alpha) of mesh attribute `name` at the hit ('' the default
        colour attribute), one attribute a program (the mesh carries one
        array per triangle, scene.h's colors)."""
        if not self.mesh_attributes:
            raise Unsupported("a mesh attribute " + self.where)
        if self.p.color_attribute is not None and self.p.color_attribute != name:
            raise Unsupported(f"a second attribute '{name}' in one material (only "
                              f"'{self.p.color_attribute}' is read)")
        self.p.color_attribute = name
        return self.p.input(IN_COLOR), self.component(self.p.input(IN_COLOR_ALPHA), 0)

    def node_ShaderNodeVertexColor(self, node, inp):
        rgb, alpha = self.attribute(node.layer_name)
        return {"Color": rgb, "Alpha": alpha}

    def node_ShaderNodeAttribute(self, node, inp):
        """Geometry attributes as Cycles' svm_node_attr: Color and Vector the
        value, Fac its average, Alpha its alpha (1 but for a colour)."""
        if node.attribute_type != 'GEOMETRY':
            raise Unsupported(f"{node.attribute_type.lower().replace('_', ' ')} attributes")
        rgb, alpha = self.attribute(node.attribute_name)
        return {"Color": rgb, "Vector": rgb, "Fac": self.average(rgb), "Alpha": alpha}

    def average(self, v):
        return self.convert(v, 'VECTOR', 1)

    def node_ShaderNodeValue(self, node, inp):
        return {"Value": const(float(node.outputs[0].default_value))}

    def node_ShaderNodeRGB(self, node, inp):
        return {"Color": const(tuple(node.outputs[0].default_value)[:3])}

    # -- converters ---------------------------------------------------------
    def node_ShaderNodeMath(self, node, inp):
        op = node.operation
        if op not in _MATH:
            raise Unsupported(op.lower())
        r = self.math(op, inp("Value"), inp("Value_001"), inp("Value_002"))
        return {"Value": self.clamp01(r) if node.use_clamp else r}

    def node_ShaderNodeVectorMath(self, node, inp):
        op = node.operation
        if op not in VECTOR_MATH_OPS:
            raise Unsupported(op.lower())
        a, b, c, s = inp("Vector"), inp("Vector_001"), inp("Vector_002"), inp("Scale")
        if all(x.is_const for x in (a, b, c, s)):
            v, f = _vector_math(op, a.const, b.const, c.const, s.const)
            return {"Vector": const(v), "Value": const(f)}
        rv, rf = self.p.temp(3), self.p.temp(1)
        self.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index(op), rv, rf, a, b, c, s)
        return {"Vector": rv, "Value": rf}

    def node_ShaderNodeMix(self, node, inp):
        kind = node.data_type
        if kind == 'FLOAT':
            t, a, b = inp("Factor_Float"), inp("A_Float"), inp("B_Float")
            if all(x.is_const for x in (t, a, b)):
                tt = min(max(t.const, 0.0), 1.0) if node.clamp_factor else t.const
                return {"Result_Float": const(a.const + (b.const - a.const) * tt)}
            r = self.p.temp(1)
            self.p.emit(MIX_FLOAT, int(node.clamp_factor), r, t, a, b)
            return {"Result_Float": r}
        if kind == 'VECTOR':
            uniform = node.factor_mode == 'UNIFORM'
            t = inp("Factor_Float") if uniform else inp("Factor_Vector")
            a, b = inp("A_Vector"), inp("B_Vector")
            if all(x.is_const for x in (t, a, b)):
                ts = (t.const,) * 3 if uniform else t.const
                if node.clamp_factor:
                    ts = tuple(min(max(x, 0.0), 1.0) for x in ts)
                return {"Result_Vector": const(tuple(x + (y - x) * w for x, y, w in zip(a.const, b.const, ts)))}
            r = self.p.temp(3)
            self.p.emit(MIX_VECTOR if uniform else MIX_VECTOR_NU, int(node.clamp_factor), r, t, a, b)
            return {"Result_Vector": r}
        if kind == 'RGBA':
            r = self._mix_color(node.blend_type, node.clamp_factor, node.clamp_result,
                                inp("Factor_Float"), inp("A_Color"), inp("B_Color"))
            return {"Result_Color": r}
        raise Unsupported(f"{kind.lower()} data")

    def node_ShaderNodeMixRGB(self, node, inp):
        return {"Color": self._mix_color(node.blend_type, True, node.use_clamp, inp("Fac"), inp("Color1"), inp("Color2"))}

    def _mix_color(self, mode, clamp_fac, clamp_res, t, a, b):
        if mode not in BLEND_MODES:
            raise Unsupported(f"{mode.lower().replace('_', ' ')} blending")
        if all(x.is_const for x in (t, a, b)):
            tt = min(max(t.const, 0.0), 1.0) if clamp_fac else t.const
            c = tuple(_blend(mode, x, y, tt) for x, y in zip(a.const, b.const))
            if clamp_res:
                c = tuple(min(max(x, 0.0), 1.0) for x in c)
            return const(c)
        r = self.p.temp(3)
        self.p.emit(MIX_COLOR, BLEND_MODES.index(mode), int(clamp_fac), int(clamp_res), r, t, a, b)
        return r

    def node_ShaderNodeMapRange(self, node, inp):
        if node.data_type != 'FLOAT':
            raise Unsupported("vector data")
        kind = node.interpolation_type
        args = [inp(n) for n in ("Value", "From Min", "From Max", "To Min", "To Max", "Steps")]
        if all(a.is_const for a in args):
            return {"Result": const(_map_range(kind, node.clamp, *[a.const for a in args]))}
        r = self.p.temp(1)
        self.p.emit(MAP_RANGE, MAP_RANGE_TYPES.index(kind), int(node.clamp), r, *args)
        return {"Result": r}

    def node_ShaderNodeClamp(self, node, inp):
        v, lo, hi = inp("Value"), inp("Min"), inp("Max")
        rng = node.clamp_type == 'RANGE'
        if all(a.is_const for a in (v, lo, hi)):
            a, b = lo.const, hi.const
            if rng and a > b:
                a, b = b, a
            return {"Result": const(min(max(v.const, a), b))}
        r = self.p.temp(1)
        self.p.emit(CLAMP, int(rng), r, v, lo, hi)
        return {"Result": r}

    def node_ShaderNodeValToRGB(self, node, inp):
        ramp = node.color_ramp
        table = [tuple(ramp.evaluate(i / (RAMP_SIZE - 1))) for i in range(RAMP_SIZE)]
        constant = ramp.interpolation == 'CONSTANT'
        f = inp("Fac")
        if f.is_const:
            c = _ramp_lookup(table, f.const, constant)
            return {"Color": const(c[:3]), "Alpha": const(c[3])}
        rc, ra = self.p.temp(3), self.p.temp(1)
        self.p.emit(RAMP, int(constant), rc, ra, f, *[(x,) for t in table for x in t])
        return {"Color": rc, "Alpha": ra}

    def node_ShaderNodeInvert(self, node, inp):
        t, c = inp("Fac"), inp("Color")
        if t.is_const and c.is_const:
            return {"Color": const(tuple(x + (1 - 2 * x) * t.const for x in c.const))}
        r = self.p.temp(3)
        self.p.emit(INVERT, r, t, c)
        return {"Color": r}

    def node_ShaderNodeRGBToBW(self, node, inp):
        return {"Val": self.convert(inp("Color"), 'RGBA', 1)}

    def _separate(self, v, names):
        return {n: self.component(v, i) for i, n in enumerate(names)}

    def node_ShaderNodeSeparateXYZ(self, node, inp):
        return self._separate(inp("Vector"), ("X", "Y", "Z"))

    def node_ShaderNodeCombineXYZ(self, node, inp):
        return {"Vector": self.combine(inp("X"), inp("Y"), inp("Z"))}

    def color_op(self, kind, c, a=None, b=None, h=None, fac=None):
        args = [x if x is not None else const(0.0) for x in (a, b, h, fac)]
        if c.is_const and all(x.is_const for x in args):
            return const(_color_op(kind, c.const, *[x.const for x in args]))
        r = self.p.temp(3)
        self.p.emit(COLOR, COLOR_KINDS.index(kind), r, c, *args)
        return r

    def node_ShaderNodeSeparateColor(self, node, inp):
        c = inp("Color")
        if node.mode != 'RGB':
            c = self.color_op(f'RGB_TO_{node.mode}', c)
        return self._separate(c, ("Red", "Green", "Blue"))

    def node_ShaderNodeCombineColor(self, node, inp):
        c = self.combine(inp("Red"), inp("Green"), inp("Blue"))
        return {"Color": c if node.mode == 'RGB' else self.color_op(f'{node.mode}_TO_RGB', c)}

    def node_ShaderNodeGamma(self, node, inp):
        return {"Color": self.color_op('GAMMA', inp("Color"), inp("Gamma"))}

    def node_ShaderNodeBrightContrast(self, node, inp):
        return {"Color": self.color_op('BRIGHT_CONTRAST', inp("Color"), inp("Bright"), inp("Contrast"))}

    def node_ShaderNodeHueSaturation(self, node, inp):
        return {"Color": self.color_op('HSV_ADJUST', inp("Color"), inp("Hue"), inp("Saturation"), inp("Value"),
                                       inp("Fac"))}

    def node_ShaderNodeSeparateRGB(self, node, inp):
        return self._separate(inp("Image"), ("R", "G", "B"))

    def node_ShaderNodeCombineRGB(self, node, inp):
        return {"Image": self.combine(inp("R"), inp("G"), inp("B"))}

    def node_ShaderNodeMapping(self, node, inp):
        kind = node.vector_type
        v, loc, rot, sc = inp("Vector"), inp("Location"), inp("Rotation"), inp("Scale")
        if all(a.is_const for a in (v, loc, rot, sc)):
            return {"Vector": const(_mapping(kind, v.const, loc.const, rot.const, sc.const))}
        r = self.p.temp(3)
        if loc.is_const and rot.is_const and sc.is_const:
            matrix, normalize = _mapping_matrix(kind, loc.const, rot.const, sc.const)
            self.p.emit(TRANSFORM, int(normalize), r, v, *[(x,) for x in matrix])
            return {"Vector": r}
        self.p.emit(MAPPING, MAPPING_TYPES.index(kind), r, v, loc, rot, sc)
        return {"Vector": r}

    # -- textures -----------------------------------------------------------
    def _texture_vector(self, node, inp):
        """A texture's Vector input; unlinked, Blender's Generated (an Image
        Texture's, UV)."""
        sock = node.inputs["Vector"]
        if not sock.is_linked:
            return self.p.input(IN_UV) if node.bl_idname == "ShaderNodeTexImage" else self.generated()
        return inp("Vector")

    def node_ShaderNodeTexChecker(self, node, inp):
        v = self._texture_vector(node, inp)
        c1, c2, s = inp("Color1"), inp("Color2"), inp("Scale")
        if all(a.is_const for a in (v, c1, c2, s)):
            f = _checker(tuple(x * s.const for x in v.const))
            return {"Color": c1 if f == 1.0 else c2, "Fac": const(f)}
        rc, rf = self.p.temp(3), self.p.temp(1)
        self.p.emit(CHECKER, rc, rf, v, c1, c2, s)
        return {"Color": rc, "Fac": rf}

    def node_ShaderNodeTexWhiteNoise(self, node, inp):
        dims = {'1D': 1, '2D': 2, '3D': 3, '4D': 4}[node.noise_dimensions]
        v = self._texture_vector(node, inp) if dims > 1 else const((0.0, 0.0, 0.0))
        w = inp("W") if dims in (1, 4) else const(0.0)
        if v.is_const and w.is_const:
            value, color = _white_noise(dims, v.const, w.const)
            return {"Value": const(value), "Color": const(color)}
        rv, rc = self.p.temp(1), self.p.temp(3)
        self.p.emit(WHITE_NOISE, dims, rv, rc, v, w)
        return {"Value": rv, "Color": rc}

    def node_ShaderNodeTexNoise(self, node, inp):
        dims = {'1D': 1, '2D': 2, '3D': 3, '4D': 4}[node.noise_dimensions]
        v = self._texture_vector(node, inp) if dims > 1 else const((0.0, 0.0, 0.0))
        w = inp("W") if dims in (1, 4) else const(0.0)
        args = [inp(n) for n in ("Scale", "Detail", "Roughness", "Lacunarity", "Offset", "Gain", "Distortion")]
        # Not folded when constant (no Python copy of the noise): a constant noise runs in the program.
        rf, rc = self.p.temp(1), self.p.temp(3)
        # Bit 1: the Color output is unlinked, and its two fractals are skipped.
        flags = int(node.normalize) | (0 if node.outputs["Color"].is_linked else 2)
        self.p.emit(NOISE, dims, NOISE_TYPES.index(node.noise_type), flags, rf, rc, v, w, *args)
        return {"Fac": rf, "Color": rc}

    def node_ShaderNodeTexWave(self, node, inp):
        v = self._texture_vector(node, inp)
        rings = node.wave_type == 'RINGS'
        direction = (['X', 'Y', 'Z', 'SPHERICAL'].index(node.rings_direction) if rings
                     else ['X', 'Y', 'Z', 'DIAGONAL'].index(node.bands_direction))
        args = [inp(n) for n in ("Scale", "Distortion", "Detail", "Detail Scale", "Detail Roughness", "Phase Offset")]
        f = self.p.temp(1)
        self.p.emit(WAVE, int(rings), direction, ['SIN', 'SAW', 'TRI'].index(node.wave_profile), f, v, *args)
        return {"Fac": f, "Color": self.convert(f, 'VALUE', 3)}

    def node_ShaderNodeTexMagic(self, node, inp):
        v = self._texture_vector(node, inp)
        rc, rf = self.p.temp(3), self.p.temp(1)
        self.p.emit(MAGIC, int(node.turbulence_depth), rc, rf, v, inp("Scale"), inp("Distortion"))
        return {"Color": rc, "Fac": rf}

    def node_ShaderNodeTexBrick(self, node, inp):
        v = self._texture_vector(node, inp)
        args = [inp(n) for n in ("Color1", "Color2", "Mortar", "Scale", "Mortar Size", "Mortar Smooth", "Bias",
                                 "Brick Width", "Row Height")]
        rc, rf = self.p.temp(3), self.p.temp(1)
        self.p.emit(BRICK, int(node.offset_frequency), int(node.squash_frequency), rc, rf, v, *args,
                    const(float(node.offset)), const(float(node.squash)))
        return {"Color": rc, "Fac": rf}

    def node_ShaderNodeTexVoronoi(self, node, inp):
        dims = {'1D': 1, '2D': 2, '3D': 3, '4D': 4}[node.voronoi_dimensions]
        v = self._texture_vector(node, inp) if dims > 1 else const((0.0, 0.0, 0.0))
        w = inp("W") if dims in (1, 4) else const(0.0)
        args = [inp(n) for n in ("Scale", "Detail", "Roughness", "Lacunarity", "Smoothness", "Exponent",
                                 "Randomness")]
        rd, rc, rp, rw, rr = self.p.temp(1), self.p.temp(3), self.p.temp(3), self.p.temp(1), self.p.temp(1)
        self.p.emit(VORONOI, dims, VORONOI_FEATURES.index(node.feature), VORONOI_METRICS.index(node.distance),
                    int(node.normalize), rd, rc, rp, rw, rr, v, w, *args)
        return {"Distance": rd, "Color": rc, "Position": rp, "W": rw, "Radius": rr}

    def _curves(self, node, fac, v, channels, combined, out):
        lo, rng, rows = _curve_table(node.mapping, channels, combined)
        extrapolate = node.mapping.extend == 'EXTRAPOLATED'
        if channels == 1:
            if fac.is_const and v.is_const:
                y = _table_lookup(rows, 0, _safe_div(v.const - lo, rng), extrapolate)
                return {out: const((1 - fac.const) * v.const + fac.const * y)}
            r = self.p.temp(1)
            self.p.emit(FLOAT_CURVE, int(extrapolate), r, fac, v, const(lo), const(rng),
                        *[(x,) for row in rows for x in row])
            return {out: r}
        if fac.is_const and v.is_const:
            ys = [_table_lookup(rows, k, _safe_div(v.const[k] - lo, rng), extrapolate) for k in range(3)]
            return {out: const(tuple((1 - fac.const) * x + fac.const * y for x, y in zip(v.const, ys)))}
        r = self.p.temp(3)
        self.p.emit(CURVES, int(extrapolate), r, fac, v, const(lo), const(rng), *[(x,) for row in rows for x in row])
        return {out: r}

    def node_ShaderNodeRGBCurve(self, node, inp):
        return self._curves(node, inp("Fac"), inp("Color"), 3, True, "Color")

    def node_ShaderNodeVectorCurve(self, node, inp):
        return self._curves(node, inp("Fac"), inp("Vector"), 3, False, "Vector")

    def node_ShaderNodeFloatCurve(self, node, inp):
        return self._curves(node, inp("Factor"), inp("Value"), 1, False, "Value")

    def node_ShaderNodeVectorRotate(self, node, inp):
        kind = ['AXIS_ANGLE', 'X_AXIS', 'Y_AXIS', 'Z_AXIS', 'EULER_XYZ'].index(node.rotation_type)
        args = [inp("Vector"), inp("Center"), inp("Axis"), inp("Angle"), inp("Rotation")]
        if all(a.is_const for a in args):
            v, c, ax, ang, rot = [a.const for a in args]
            p = tuple(x - y for x, y in zip(v, c))
            if kind == 4:
                out = _euler(rot, p, node.invert)
            else:
                ax = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)][kind - 1] if kind else ax
                n = math.sqrt(_dot(ax, ax))
                if not n > 0:
                    return {"Vector": const(v)}
                ax = tuple(x / n for x in ax)
                ang = -ang if node.invert else ang
                cr = _vector_math('CROSS_PRODUCT', ax, p, p, 0.0)[0]
                k = _dot(ax, p) * (1 - math.cos(ang))
                out = tuple(x * math.cos(ang) + y * math.sin(ang) + a * k for x, y, a in zip(p, cr, ax))
            return {"Vector": const(tuple(x + y for x, y in zip(out, c)))}
        r = self.p.temp(3)
        self.p.emit(VECTOR_ROTATE, kind, int(node.invert), r, *args)
        return {"Vector": r}

    def node_ShaderNodeTexGradient(self, node, inp):
        v = self._texture_vector(node, inp)
        kind = node.gradient_type
        if v.is_const:
            f = const(_gradient(kind, v.const))
        else:
            f = self.p.temp(1)
            self.p.emit(GRADIENT, GRADIENT_TYPES.index(kind), f, v)
        return {"Fac": f, "Color": self.convert(f, 'VALUE', 3)}

    def node_ShaderNodeTexImage(self, node, inp):
        # Every projection is modelled here (image_problems names it for the row's textures).
        self.problems += [p for p in M.image_problems(node) if "projection of" not in p]
        # With the Alpha output used, the alpha channel is an image of its own
        # (grey, alpha in every channel), looked up at the same point, and as
        # Cycles' Image Texture (NODE_IMAGE_ALPHA_UNASSOCIATE) the colour is
        # unassociated: a float image's, interpolated associated, over the
        # interpolated alpha; a byte image's before its sRGB decode, so it is
        # read from a straight copy.
        if node.image is not None and node.image.source == 'TILED':
            index, a_index, how = _udim_textures(self.textures, node, node.outputs["Alpha"].is_linked, self.problems)
        else:
            a_index, how = self.textures.alpha_index(node) if node.outputs["Alpha"].is_linked else (-1, None)
            index = self.textures.of_node(node, straight=a_index >= 0 and how == 'straight')
        if index < 0:
            raise Unsupported("no readable image")
        v = self._texture_vector(node, inp)
        lookup = self._image_lookup(node, v)
        r = lookup(index)
        alpha = const(1.0)
        if a_index >= 0:
            a = lookup(a_index)
            alpha = self.component(a, 0)
            if how == 'divide':
                r = self._vector_op('DIVIDE', r, a)
        return {"Color": r, "Alpha": alpha}

    def _image_lookup(self, node, v):
        """index -> the vec3 Value of that texture looked up at v through the
        node's projection (Cycles' svm_node_tex_image, _box)."""
        def flat(index):
            r = self.p.temp(3)
            self.p.emit(IMAGE, index, r, v)
            return r

        def projected(index):
            r = self.p.temp(3)
            self.p.emit(IMAGE_PROJECT, IMAGE_PROJECTIONS.index(node.projection), index, r, v)
            return r

        def box(index):
            self.p.reads_object = True  # the normal in the object's space
            r = self.p.temp(3)
            self.p.emit(IMAGE_BOX, index, r, v, self.p.input(IN_NORMAL), const(float(node.projection_blend)))
            return r
        if node.projection == 'BOX':
            return box
        return projected if node.projection in IMAGE_PROJECTIONS else flat

    # -- view-dependent -----------------------------------------------------
    def _normal(self, node, inp):
        return inp("Normal") if node.inputs["Normal"].is_linked else self.p.input(IN_NORMAL)

    def node_ShaderNodeFresnel(self, node, inp):
        r = self.p.temp(1)
        self.p.emit(FRESNEL, r, inp("IOR"), self._normal(node, inp))
        return {"Fac": r}

    def node_ShaderNodeLayerWeight(self, node, inp):
        rf, rg = self.p.temp(1), self.p.temp(1)
        self.p.emit(LAYER_WEIGHT, rf, rg, inp("Blend"), self._normal(node, inp))
        return {"Fresnel": rf, "Facing": rg}

    # -- shading normals: Normal Map, Bump, Displacement ---------------------
    def vector_math(self, op, a, b):
        """(vector, value) of Vector Math on two registers or constants."""
        if a.is_const and b.is_const:
            v, f = _vector_math(op, a.const, b.const, b.const, 0.0)
            return const(v), const(f)
        rv, rf = self.p.temp(3), self.p.temp(1)
        self.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index(op), rv, rf, a, b, b, const(0.0))
        return rv, rf

    def at_offset(self, k, compile_fn):
        """compile_fn() compiled for the point moved along the bump offset k
        (1: dPdx, 2: dPdy), as Cycles evaluates a Bump's height sub-graph at
        the shifted positions: the position and UV inputs read as offset,
        each made once, where first read; the rest of the hit as it is."""
        p = self.p
        outer = p.overrides

        def shifted(which, delta):
            made = []

            def value():
                if not made:
                    inner, p.overrides = p.overrides, outer
                    try:
                        made.append(self.vector_math('ADD', p.input(which), p.input(delta))[0])
                    finally:
                        p.overrides = inner
                return made[0]
            return value

        saved = (outer, self.variant)
        p.overrides = {**outer, IN_POSITION: shifted(IN_POSITION, IN_DPDX if k == 1 else IN_DPDY),
                       IN_UV: shifted(IN_UV, IN_DUVDX if k == 1 else IN_DUVDY)}
        self.variant = self.variant + (k,)
        try:
            return compile_fn()
        finally:
            p.overrides, self.variant = saved

    def bump(self, normal, height, strength, distance, invert=False):
        """The bumped normal from height() (a float Value) compiled at the point
        and at its two offsets (svm.c's bump); the normal itself where the
        height is constant."""
        hc = height()
        hx = self.at_offset(1, height)
        hy = self.at_offset(2, height)
        if all(h.is_const for h in (hc, hx, hy)) and hc.const == hx.const == hy.const:
            return normal
        r = self.p.temp(3)
        self.p.reads_hit |= {IN_DPDX, IN_DPDY}
        self.p.emit(BUMP, int(invert), r, normal, hc, hx, hy, strength, distance)
        return r

    def node_ShaderNodeBump(self, node, inp):
        normal = inp("Normal") if node.inputs["Normal"].is_linked else self.p.input(IN_NORMAL)
        # Cycles scales its offsets by Filter Width; Kajiya's are fixed (BUMP_OFFSET in integrator.c).
        fw = node.inputs.get("Filter Width")
        if fw is not None and (fw.is_linked or abs(fw.default_value - 0.1) > 1e-6):
            self.problems.append(f"Filter Width of {node.bl_label} (Kajiya's fixed offsets used)")
        return {"Normal": self.bump(normal, lambda: inp("Height"), inp("Strength"), inp("Distance"), node.invert)}

    def node_ShaderNodeNormalMap(self, node, inp):
        space = node.space
        if space in ('OBJECT', 'BLENDER_OBJECT'):
            self.p.reads_object = True
        if space == 'TANGENT':
            self.p.tangent_maps.add(node.uv_map)  # the opcode reads the hit's tangent itself
        r = self.p.temp(3)
        self.p.emit(NORMAL_MAP, NORMAL_MAP_SPACES.index(space), r, inp("Color"), inp("Strength"))
        return {"Normal": r}

    def node_ShaderNodeDisplacement(self, node, inp):
        # (height - midlevel) scale along the normal; in Object space (the
        # default) the normal goes to object space and the offset back, M M^T n
        # (Cycles' svm_node_displacement).
        normal = inp("Normal") if node.inputs["Normal"].is_linked else self.p.input(IN_NORMAL)
        d = self.math('MULTIPLY', self.math('SUBTRACT', inp("Height"), inp("Midlevel")), inp("Scale"))
        v = self.scale3(normal, d)
        if node.space == 'OBJECT' and not v.is_const:
            self.p.reads_object = True
            r = self.p.temp(3)
            self.p.emit(OBJECT_VECTOR, OBJECT_DISPLACEMENT, r, v)
            v = r
        return {"Displacement": v}


# ---- the reader: materials.py's walk, inputs through the compiler --------

class _TagFloat(float):
    """A varying float input: its fallback value, and the Value it varies by."""


class _TagColor(M._Color):
    def __init__(self, value):
        super().__init__(np.ones(3))
        self.value = value

    def __mul__(self, s):
        c = _TagColor(self.value)
        c.rgb = self.rgb * s
        return c


def _udim_textures(textures, node, with_alpha, problems):
    """(colour index, alpha index, how) of an Image Texture's UDIM image:
    its tiles registered one after another (texture.h's tile and tiles),
    which the core picks by the UV's integer part as Cycles; index -1 if no
    tile has pixels, alpha -1 unless with_alpha. A tile without pixels is
    left out, so that the core gives Cycles' missing magenta there; with the
    Alpha used, a tile without alpha has a 1x1 alpha of 1, and `how`
    (images.alpha_use) is the first tile's for all (Cycles takes every
    tile's metadata from the first)."""
    from .images import alpha_use, image_alpha, image_texels, udim_tiles
    image = node.image
    wrap, interp = textures.sampling(node)
    key = (image.name_full, wrap, interp, "udim", bool(with_alpha))
    if key not in textures.index_of:
        how = alpha_use(image)

        def read(tile_image):
            alpha = image_alpha(tile_image) if with_alpha else None
            texels, srgb = image_texels(tile_image, with_alpha and how == 'straight')
            return None if texels is None else (texels, srgb, alpha)
        tiles = udim_tiles(image, read)
        missing = [str(n) for n, got in tiles if got is None]
        if missing:
            problems.append(f"UDIM tile{'s' if len(missing) > 1 else ''} {', '.join(missing)} of image "
                            f"'{image.name}' without pixels (magenta, as Cycles' missing tile)")
        got = [(n, g) for n, g in tiles if g is not None]
        first = len(textures.images) if got else -1
        for k, (n, (texels, srgb, _)) in enumerate(got):
            h, w = texels.shape[:2]
            textures.images.append((w, h, texels.reshape(-1), wrap, interp, int(srgb), n, len(got) if k == 0 else 0))
        a_first = -1
        if with_alpha and any(g[2] is not None for _, g in got):
            a_first = len(textures.images)
            for k, (n, (_, _, alpha)) in enumerate(got):
                a = alpha[0] if alpha is not None else np.ones((1, 1), np.float32)
                h, w = a.shape
                textures.images.append((w, h, np.repeat(a.reshape(-1), 3), wrap, interp, 0, n,
                                        len(got) if k == 0 else 0))
        textures.index_of[key] = (first, a_first, how if a_first >= 0 else None)
    return textures.index_of[key]


def _plain_image(socket):
    """The Image Texture feeding socket directly with its default UVs (the
    row's texture), its Alpha unused (which would unassociate its colour)."""
    from .nodes import upstream
    src = upstream(socket)
    return (src is not None and src.bl_idname == "ShaderNodeTexImage" and not src.inputs["Vector"].is_linked
            and not src.outputs["Alpha"].is_linked and src.projection == 'FLAT'
            and (src.image is None or src.image.source != 'TILED'))  # UDIM tiles: the compiler's _udim_textures


class GraphReader(M._Reader):
    """materials._Reader whose inputs are compiled node graphs. Per lobe it
    records what varies: the colour, the mix factors above it, the roughness,
    the normal."""

    unread_normals = ()  # a BSDF's Normal input is compiled (shader()), the Coat Normal too (begin_normal)

    def __init__(self, glossy_lobe, textures):
        super().__init__(glossy_lobe, textures)
        self.c = Compiler(textures)
        self.factors = []     # varying mix-weight factors above the shader being read
        # per lobe: (colour Value | None, factors, roughness Value | None, normal Value | None)
        self.tags = []
        self.transparent_tags = []  # per Transparent BSDF: (colour Value | None, factors, rgb weight)
        # per emission closure: (colour Value | None, strength Value | None, factors, rgb): rgb the
        # closure's weight times its constant parts, its varying ones taken as 1
        self.emission_tags = []
        self._roughness = None
        self.base_normal = None  # the Displacement's bumped normal, every BSDF's default
        self.bump_correction = True  # the material's Bump Map Correction (Cycles' setting)
        self._normal = None      # the Normal input of the BSDF being read
        self._saved_normals = []  # begin_normal's stack
        self._fractions = {}     # a varying splitting input's name -> its clamped Value (fraction())
        self._shares = []        # per begin_share: whether it pushed a factor
        self.ctx = ()            # the node groups the shader being read sits in (Compiler's ctx)

    def _value_of(self, node, name, size):
        sock = node.inputs[name]
        try:
            v = self.c.input(sock, self.ctx, size)
        except RecursionError:
            self.c.problems.append(f"a node graph too deep into {node.bl_label} {name} (its default used)")
            v = self.c.convert(_default(sock), sock.type, size)
        self.problems.extend(self.c.problems)
        self.c.problems = []
        return v

    def color(self, node, name, textured=True):
        sock = node.inputs[name]
        if not sock.is_linked or _plain_image(sock):
            return super().color(node, name, textured)
        v = self._value_of(node, name, 3)
        if v.is_const:
            return M._Color(v.const)
        if not textured:
            if name in _VARYING_TINTS and self._varies(node, name):
                return M._Color(sock.default_value[:3])  # the row's stand-in: vary() gives the rest
            self.problems.append(f"{node.bl_label} {name} from a varying node graph (its default used)")
            return M._Color(sock.default_value[:3])
        return _TagColor(v)

    def _varies(self, node, name):
        """Whether vary() gives the program `node`'s input `name` (the
        Principled's only with the microfacet lobes: the thesis's Glossy
        Models keep its layers constant)."""
        if node.bl_idname == "ShaderNodeBsdfPrincipled" and name in _VARYING_TINTS:
            return self.glossy_lobe == M.K.LOBE_MICROFACET
        if name not in _VARYING_INPUTS.get(node.bl_idname, ()):
            return False
        return self.glossy_lobe == M.K.LOBE_MICROFACET or node.bl_idname in ("ShaderNodeBsdfGlass",
                                                                           "ShaderNodeBsdfRefraction")

    def value(self, node, name):
        sock = node.inputs[name]
        if not sock.is_linked:
            return super().value(node, name)
        v = self._value_of(node, name, 1)
        if v.is_const:
            return float(v.const)
        if name == "Roughness" or (name == "Coat Roughness" and self._varies(node, name)):
            t = _TagFloat(FALLBACK_ROUGHNESS)
            t.value = v
            return t
        if self._varies(node, name):
            fallback = _VARYING_INPUTS[node.bl_idname][name]
            if fallback is None:
                fallback = float(sock.default_value)
                if "IOR" in name and abs(fallback - 1.0) < 1e-3:
                    fallback = 1.5
            return _TagFloat(fallback)
        self.problems.append(f"{node.bl_label} {name} from a varying node graph (its default used)")
        return float(sock.default_value)

    def tint(self, node, name):
        sock = node.inputs[name]
        if sock.is_linked and self._varies(node, name):
            v = self._value_of(node, name, 3)
            if not v.is_const:
                return _TagColor(self.c._vector_op('MAXIMUM', v, const((0.0, 0.0, 0.0))))
        return super().tint(node, name)

    def begin_scale(self, node, name):
        sock = node.inputs.get(name)
        v = self._value_of(node, name, 1) if sock is not None and sock.is_linked else None
        self._shares.append(v is not None and not v.is_const)
        if self._shares[-1]:
            fallback = _VARYING_INPUTS[node.bl_idname][name]
            self.factors.append(self.c.math('MULTIPLY', self.c.math('MAXIMUM', v, const(0.0)),
                                            const(1.0 / fallback)))

    def begin_normal(self, node, name):
        self._saved_normals.append(self._normal)
        sock = node.inputs.get(name)
        # Unlinked, the surface's normal (Cycles' LINK_NORMAL socket: sd->N), not the BSDF's Normal.
        self._normal = self._value_of(node, name, 3) if sock is not None and sock.is_linked else None

    def end_normal(self):
        self._normal = self._saved_normals.pop()

    # -- the lobes' parameters from the graph (Cycles' svm_node_closure_bsdf) --
    def _in(self, node, name, size=1):
        """An input's Value (its default where unlinked), or None without the socket."""
        return self._value_of(node, name, size) if name in node.inputs else None

    def _param(self, field, v):
        """The last lobe's parameter `field` is v where v varies (else the row's)."""
        if v is None or v.is_const:
            return
        color, factors, rough, normal, params = self.tags[-1]
        self.tags[-1] = (color, factors, rough, normal, {**params, field: v})

    def _f0(self, ior):
        """F0 = ((ior - 1) / (ior + 1))^2 of a float Value."""
        m = self.c.math
        r = m('DIVIDE', m('SUBTRACT', ior, const(1.0)), m('ADD', ior, const(1.0)))
        return m('MULTIPLY', r, r)

    def _aniso(self, node, role):
        """An anisotropic lobe's aspect alpha_y / alpha_x and Rotation, as materials' principled_aspect and
        glossy_aspect; only where the row's lobe is anisotropic (its tangent is exported)."""
        lobe = self.lobes[-1]
        if lobe[0] != M.K.LOBE_MICROFACET or not lobe[7][0] > 0.0:
            return
        m = self.c.math
        if role == "glossy":
            a = m('MINIMUM', m('MAXIMUM', self._in(node, "Anisotropy"), const(-0.99)), const(0.99))
            p = m('SUBTRACT', const(1.0), m('ABSOLUTE', a))
            p2 = m('MULTIPLY', p, p)
            # (1 - |a|)^2 for a < 0, its inverse for a > 0 (|a| <= 1e-4 is isotropic: about 1 either way).
            aspect = m('ADD', p2, m('MULTIPLY', m('GREATER_THAN', a, const(0.0)),
                                    m('SUBTRACT', m('DIVIDE', const(1.0), p2), p2)))
            rotation = self._in(node, "Rotation")
        else:
            a = self.c.clamp01(self._in(node, "Anisotropic"))
            aspect = m('SUBTRACT', const(1.0), m('MULTIPLY', a, const(0.9)))
            rotation = self._in(node, "Anisotropic Rotation")
        self._param(PARAM_ASPECT, aspect)
        self._param(PARAM_ROTATION, rotation)

    def vary(self, node, role):
        if not self.lobes or len(self.tags) != len(self.lobes):
            return
        c, m = self.c, self.c.math
        if role == "glossy":
            self._aniso(node, role)
        elif role == "dielectric":
            self._param(PARAM_IOR, m('MAXIMUM', self._in(node, "IOR"), const(1e-5)))
        elif role == "sheen node":  # the Sheen BSDF's Roughness (its sigma under Ashikhmin)
            self._param(PARAM_SHEEN_ROUGHNESS, self._in(node, "Roughness"))
        elif role == "sheen":
            self._param(PARAM_SHEEN_ROUGHNESS, self._in(node, "Sheen Roughness"))
            tint = c._vector_op('MAXIMUM', self._in(node, "Sheen Tint", 3), const((0.0, 0.0, 0.0)))
            self._param(PARAM_F0, c.scale3(tint, m('MAXIMUM', self._in(node, "Sheen Weight"), const(0.0))))
        elif role == "coat":
            self._param(PARAM_LAYER_WEIGHT, c.clamp01(self._in(node, "Coat Weight")))
            ior = m('MAXIMUM', self._in(node, "Coat IOR"), const(1.0))
            self._param(PARAM_IOR, ior)
            f0 = self._f0(ior)
            self._param(PARAM_F0, c.combine(f0, f0, f0))
            self._param(PARAM_TINT, c._vector_op('MAXIMUM', self._in(node, "Coat Tint", 3), const((0.0, 0.0, 0.0))))
        elif role == "metal":
            self._aniso(node, role)
            tint = self._in(node, "Specular Tint", 3)
            lobe = self.lobes[-1]
            if self.tags[-1][0] is not None or lobe[4] >= 0:  # a varying base: Schlick from the colour
                if not tint.is_const:
                    self.problems.append("Specular Tint of a metal with a varying Base Color (rendered white)")
                return
            # Cycles' fresnel_f82tint_B: constant f0 x (1 - tint), materials.f82_tint_b.
            f0 = np.asarray(lobe[6][0], np.float64)
            k = M.f82_tint_b(f0, np.zeros(3))
            one_minus = c._vector_op('SUBTRACT', const((1.0, 1.0, 1.0)),
                                     c._vector_op('MINIMUM', c._vector_op('MAXIMUM', tint, const((0.0, 0.0, 0.0))),
                                                  const((1.0, 1.0, 1.0))))
            self._param(PARAM_TINT, c.mul3(const(tuple(float(x) for x in k)), one_minus))
        elif role == "glass":
            ior = m('MAXIMUM', self._in(node, "IOR"), const(1e-5))
            self._param(PARAM_IOR, ior)
            tint = c._vector_op('MAXIMUM', self._in(node, "Specular Tint", 3), const((0.0, 0.0, 0.0)))
            f0 = c._vector_op('MINIMUM', c.scale3(tint, self._f0(ior)), const((1.0, 1.0, 1.0)))
            self._param(PARAM_F0, f0)
        elif role == "specular":
            self._aniso(node, role)
            ior = m('MAXIMUM', self._in(node, "IOR"), const(1e-5))
            level = self._in(node, "Specular IOR Level")
            f0 = self._f0(ior)
            eta = ior
            if not (level.is_const and level.const == 0.5):
                # Cycles' IOR adjustment: f0 x 2 level, eta = ior_from_F0 (F0 clamped to 0.99), inverted below 1.
                f0 = m('MULTIPLY', f0, m('MULTIPLY', m('MAXIMUM', level, const(0.0)), const(2.0)))
                r = m('SQRT', m('MINIMUM', m('MAXIMUM', f0, const(0.0)), const(0.99)))
                eta = m('DIVIDE', m('ADD', const(1.0), r), m('SUBTRACT', const(1.0), r))
                below = m('LESS_THAN', ior, const(1.0))
                eta = m('ADD', eta, m('MULTIPLY', below, m('SUBTRACT', m('DIVIDE', const(1.0), eta), eta)))
            self._param(PARAM_IOR, eta)
            tint = c._vector_op('MAXIMUM', self._in(node, "Specular Tint", 3), const((0.0, 0.0, 0.0)))
            self._param(PARAM_F0, c._vector_op('MINIMUM', c.scale3(tint, f0), const((1.0, 1.0, 1.0))))

    def shader_input(self, socket, weight):
        """Shaders inside node groups, as their values: a group's closure
        output leads to its Group Output's input, a Group Input back to the
        group node's, reroutes and muted nodes passed (Compiler._resolve)."""
        node, _, ctx = self.c._resolve(socket, self.ctx)
        self.problems.extend(self.c.problems)
        self.c.problems = []
        saved, self.ctx = self.ctx, ctx
        try:
            self.shader(node, weight)
        finally:
            self.ctx = saved

    def fraction(self, node, name):
        """A varying Metallic or Transmission Weight splits the weight as a
        Mix Shader's factor does (Cycles' Principled is linear in both): its
        lobes get the fallback 0.5 in the row and the share in the program."""
        self._fractions.pop(name, None)
        sock = node.inputs.get(name)
        if sock is None or not sock.is_linked:
            return super().fraction(node, name)
        v = self._value_of(node, name, 1)
        if v.is_const:
            return min(max(float(v.const), 0.0), 1.0)
        self._fractions[name] = self.c.clamp01(v)
        return FALLBACK_FAC

    def begin_share(self, name, part):
        f = self._fractions.get(name)
        self._shares.append(f is not None)
        if f is not None:
            w = f if part else self.c.math('SUBTRACT', const(1.0), f)
            self.factors.append(self.c.math('MULTIPLY', w, const(1.0 / FALLBACK_FAC)))

    def end_share(self):
        if self._shares.pop():
            self.factors.pop()

    def displacement(self, out, material):
        """The Material Output's Displacement as bump (Cycles' "Bump Only"):
        the height is the displacement along the normal, dot(D, N), at the
        point and at its offsets (Cycles' ShaderGraph bump_from_displacement),
        and the bumped normal becomes the normal every node of the surface
        reads and every BSDF uses by default."""
        cycles = getattr(material, "cycles", None)
        self.bump_correction = bool(getattr(cycles, "use_bump_map_correction", True))
        sock = out.inputs.get("Displacement")
        if sock is None or not sock.is_linked:
            return
        method = getattr(material, "displacement_method", 'BUMP')
        if method != 'BUMP':
            self.problems.append(f"true displacement (Displacement method {method.title()}: rendered as bump)")
        c = self.c

        def height():
            d = c.input(sock, (), 3)
            return c.vector_math('DOT_PRODUCT', d, c.p.input(IN_NORMAL))[1]
        try:
            n = c.bump(c.p.input(IN_NORMAL), height, const(1.0), const(1.0))
        except RecursionError:
            c.problems.append("a node graph too deep into the Displacement (not rendered)")
            n = None
        self.problems.extend(c.problems)
        c.problems = []
        if n is None or n is c.p.input(IN_NORMAL):
            return
        self.base_normal = n
        c.p.overrides = {**c.p.overrides, IN_NORMAL: lambda: n}
        c.variant = c.variant + ('N',)

    def shader(self, node, weight):
        if (node is not None and weight > 0 and node.bl_idname not in ("ShaderNodeMixShader", "ShaderNodeAddShader")
                and "Normal" in node.inputs and node.inputs["Normal"].is_linked):
            # A BSDF's own normal (Cycles gives each closure its N).
            saved = self._normal
            self._normal = self._value_of(node, "Normal", 3)
            try:
                super().shader(node, weight)
            finally:
                self._normal = saved
            return
        if node is not None and node.bl_idname == "ShaderNodeMixShader" and node.inputs["Fac"].is_linked and weight > 0:
            fac = self._value_of(node, "Fac", 1)
            if not fac.is_const:
                # Cycles clamps a Mix Shader's factor (svm_node_mix_closure).
                f = self.c.clamp01(fac)
                for branch, w in ((node.inputs[1], self.c.math('SUBTRACT', const(1.0), f)), (node.inputs[2], f)):
                    self.factors.append(self.c.math('MULTIPLY', w, const(1.0 / FALLBACK_FAC)))
                    self.shader_input(branch, weight * FALLBACK_FAC)
                    self.factors.pop()
                return
        super().shader(node, weight)

    def transparent_color(self, node):
        sock = node.inputs["Color"]
        if not sock.is_linked:
            return super().transparent_color(node)
        v = self._value_of(node, "Color", 3)
        return M._Color(v.const) if v.is_const else _TagColor(v)

    def add_holdout(self, weight):
        if self.factors:
            self.problems.append("a Holdout under a varying Mix Shader factor (its weight at factor 0.5 used)")
        super().add_holdout(weight)

    def add_transparent(self, color, weight):
        super().add_transparent(color, weight)
        self.transparent_tags.append((getattr(color, "value", None), tuple(self.factors), color.rgb * weight))

    def principled(self, node, weight):
        """A varying Alpha mixes a Transparent BSDF with the rest, as a Mix Shader."""
        sock = node.inputs.get("Alpha")
        if sock is None or not sock.is_linked:
            return super().principled(node, weight)
        a = self._value_of(node, "Alpha", 1)
        if a.is_const:
            return super().principled(node, weight)
        a = self.c.clamp01(a)
        self.factors.append(self.c.math('MULTIPLY', self.c.math('SUBTRACT', const(1.0), a), const(1.0 / FALLBACK_FAC)))
        self.add_transparent(M._Color(np.ones(3)), weight * FALLBACK_FAC)
        self.factors[-1] = self.c.math('MULTIPLY', a, const(1.0 / FALLBACK_FAC))
        self._alpha_read = True
        try:
            super().principled(node, weight * FALLBACK_FAC)
        finally:
            self._alpha_read = False
            self.factors.pop()

    def add_emission(self, node, color, strength, weight):
        """An emission closure whose colour, strength or mix weights may vary:
        the row gets its estimate, Cycles' Shader::estimate_emission (a
        varying input counted as 1), which is what chooses an emissive
        triangle as a light; the program gives the exact value at each point
        (the hit, the light sample's point)."""
        c = self._value_of(node, color, 3) if node.inputs[color].is_linked else None
        k = self._value_of(node, strength, 1) if node.inputs[strength].is_linked else None
        c_rgb = np.asarray(c.const if c is not None and c.is_const else
                           (1.0, 1.0, 1.0) if c is not None else node.inputs[color].default_value[:3], np.float64)
        k_val = float(k.const if k is not None and k.is_const else 1.0 if k is not None else
                      node.inputs[strength].default_value)
        c = None if c is None or c.is_const else c
        k = None if k is None or k.is_const else k
        rgb = c_rgb * k_val * weight
        self.emission = self.emission + (np.maximum(rgb, 0.0) if c is not None or k is not None or self.factors
                                         else rgb)
        self.emission_tags.append((c, k, tuple(self.factors), rgb))

    def glossy(self, color, roughness, weight, node=None, schlick=False, aniso=None):
        self._roughness = getattr(roughness, "value", None)
        try:
            super().glossy(color, roughness, weight, node, schlick, aniso)
        finally:
            self._roughness = None

    def dielectric(self, node, color, weight, roughness, ior, refraction=False):
        self._roughness = getattr(roughness, "value", None)
        try:
            super().dielectric(node, color, weight, roughness, ior, refraction)
        finally:
            self._roughness = None

    def add(self, kind, color, weight, exponent=0.0, ior=1.0, flags=0):
        before = len(self.lobes)
        super().add(kind, color, weight, exponent, ior, flags)
        normal = self._normal if self._normal is not None else self.base_normal
        for _ in range(len(self.lobes) - before):
            self.tags.append((getattr(color, "value", None), tuple(self.factors), self._roughness, normal, {}))


def _merge(reader):
    """materials._merge with the varying parts in the key: lobes merge only
    if they vary alike. Returns (lobes, tags, dropped)."""
    merged = {}
    for lobe, tag in zip(reader.lobes, reader.tags):
        # [kind, colour, then the lobe's parameters, however many materials._lobe gives].
        color = lobe[1]
        tkey = (id(tag[0]) if tag[0] is not None else None, tuple(id(f) for f in tag[1]),
                id(tag[2]) if tag[2] is not None else None, id(tag[3]) if tag[3] is not None else None,
                tuple(sorted((f, id(v)) for f, v in tag[4].items())))
        params = tuple(round(float(x), 6) if isinstance(x, float) else x for x in lobe[2:])
        key = (lobe[0], params, tkey)
        if key in merged:
            merged[key][0][1] = merged[key][0][1] + color
        else:
            merged[key] = [list(lobe), tag]
    out = [m for m in merged.values() if np.any(m[0][1] > 0)]
    out.sort(key=lambda m: -float(np.dot(m[0][1], LUMINANCE)))
    return [m[0] for m in out[:MAX_LOBES]], [m[1] for m in out[:MAX_LOBES]], len(out) > MAX_LOBES


class MaterialProgram:
    """One material's compilation: set by materials.convert through
    `reader` and `merge`; `words` is None when everything folded."""

    def __init__(self):
        self.words = None
        self.reads_uv = False
        self.tangent_maps = frozenset()  # UV maps whose tangents the program reads
        self.object_space = False  # reads each triangle's object transform
        self.reads_generated = False
        self.color_attribute = None  # the mesh attribute the program reads (mesh.MeshWants.attributes)
        self.aniso_tangent = None  # its anisotropic lobes' tangent (materials._Reader.tangent)
        self.aov = None  # its AovProgram (compile_material)
        self.material_index = 0  # the material's pass_index (Object Info's Material Index)

    def reader(self, glossy_lobe, textures):
        self._reader = GraphReader(glossy_lobe, textures)
        self._reader.c.material_index = self.material_index
        return self._reader

    def merge(self, reader):
        lobes, tags, dropped = _merge(reader)
        c = reader.c
        outputs = []
        for i, (color, factors, rough, _, params) in enumerate(tags):
            v = color
            for f in factors:
                v = self.scale(c, v, f)
            if PARAM_ASPECT in params and rough is None:
                # The core sets the pair from the roughness and the aspect: the row's roughness, as a register.
                lobe = lobes[i]
                rough = c.p.temp(1)
                c.p.emit(MATH, MATH_OPS.index('ADD'), rough, const(math.sqrt(math.sqrt(lobe[2] * lobe[7][0]))),
                         const(0.0), const(0.0))
            for field, pv in sorted(params.items()):
                c.p.emit(LOBE_PARAM3 if field in PARAM_VEC3 else LOBE_PARAM, i, field, pv)
            outputs.append((v, rough))
        normal = self.normal(reader, tags)
        # Lobes whose normal is not the material's: their own (Cycles' closure N).
        own = self.lobe_normals(reader, tags, normal)
        for i, n in own:
            c.p.emit(LOBE_NORMAL, i, n)
        if normal is not None and normal.is_const:
            c.p.reg(normal)  # into the constant pool before it is fixed
        transparent = self.transparent(reader)
        emission = self.emission(reader)
        if (normal is not None or transparent is not None or emission is not None
                or any(v is not None or r is not None for v, r in outputs) or any(t[4] for t in tags) or own):
            try:
                c.p.finish()
                # Cycles' bump of the Displacement is the surface's own normal
                # (SetNormal): no bump shadowing for it. A BSDF's normal over it
                # is shaded against the mesh's normal, not the displaced one.
                self.words = c.p.words(outputs, normal, reader.bump_correction,
                                       normal is not None and normal is reader.base_normal, transparent,
                                       emission)
                self.reads_uv = c.p.reads_uv
                self.tangent_maps = frozenset(c.p.tangent_maps)
                self.object_space = c.p.reads_object
                self.reads_generated = c.p.reads_generated
                self.color_attribute = c.p.color_attribute
            except Unsupported as e:
                reader.problems.append(f"{e} (rendered with constant inputs)")
                self.words = None
        return lobes, dropped

    def transparent(self, reader):
        """The transparent weight's vec3 Value if it varies (a sum over the
        Transparent BSDFs of weight x colour x varying factors), else None:
        the row's constant serves."""
        c = reader.c
        if not any(color is not None or factors for color, factors, _ in reader.transparent_tags):
            return None
        total = None
        for color, factors, rgb in reader.transparent_tags:
            v = const(tuple(float(x) for x in rgb))
            if color is not None:
                v = c.mul3(v, color)
            for f in factors:
                v = c.scale3(v, f)
            total = v if total is None else c.add3(total, v)
        return None if total.is_const else total

    def emission(self, reader):
        """The emitted radiance's vec3 Value if some emission closure varies
        (the sum of every closure's, the constant ones included), else None:
        the row's constant is then exact."""
        c = reader.c
        if not any(col is not None or k is not None or f for col, k, f, _ in reader.emission_tags):
            return None
        total = None
        for col, k, factors, rgb in reader.emission_tags:
            v = const(tuple(float(x) for x in rgb))
            if col is not None:
                v = c.mul3(v, col)
            if k is not None:
                v = c.scale3(v, k)
            for f in factors:
                v = c.scale3(v, f)
            total = v if total is None else c.add3(total, v)
        return None if total.is_const else total

    @staticmethod
    def lobe_normals(reader, tags, normal):
        """(lobe, normal Value) of the lobes whose normal differs from the
        material's `normal` (None: the mesh's): the core shades each about its own."""
        mesh = reader.c.p.inputs.get(IN_NORMAL)

        def key(n):
            return None if n is None or n is mesh else id(n)
        out = []
        for i, t in enumerate(tags):
            if key(t[3]) != key(normal):
                out.append((i, t[3] if t[3] is not None else reader.c.p.input(IN_NORMAL)))
        return out

    @staticmethod
    def normal(reader, tags):
        """The material's shading normal: the brightest lobe's (the others
        that differ get their own: lobe_normals). None: the mesh's own."""
        normals = [t[3] for t in tags]
        if not normals:
            return reader.base_normal
        n = normals[0]
        if n is not None and not n.is_const and n is reader.c.p.inputs.get(IN_NORMAL):
            return None  # the mesh's normal as it is
        return n

    @staticmethod
    def scale(c, v, f):
        if v is None:
            return c.combine(f, f, f)
        return c.scale3(v, f)


HEADER_WORDS = 3 + 2 * MAX_LOBES + 4  # svm.h's SVM_HEADER


class AovProgram:
    """A material's AOV Output nodes, its own tree's and its node groups'
    (Cycles' OutputAOVNode). `outputs`: per node (aov name, Color Value,
    Value Value), each a constant or a register; `words` the program (svm.h's
    layout, no lobes) of the varying ones, None if all are constant, whose
    SVM_AOV_* index words sit at `slots[i]` = (colour word, value word) of
    outputs[i] (None where that input is constant), -1 until aovs.py sets
    them to the view layer's layout."""

    def __init__(self, material, textures):
        self.outputs, self.slots, self.words, self.problems = [], [], None, []
        self.reads_uv, self.tangent_maps, self.object_space = False, frozenset(), False
        self.reads_generated, self.color_attribute = False, None
        from .nodes import node_tree
        tree = node_tree(material)
        if tree is None:
            return
        c = Compiler(textures)
        c.material_index = int(getattr(material, "pass_index", 0))
        found = []
        self._walk(tree, (), found, set())
        if not found:
            return
        positions = []
        for node, ctx in found:
            try:
                color = c.input(node.inputs["Color"], ctx, 3)
                value = c.input(node.inputs["Value"], ctx, 1)
            except RecursionError:
                self.problems.append(f"shader AOV '{node.aov_name}': a node graph too deep (written as 0)")
                continue
            slot = []
            for op, v in ((AOV_COLOR, color), (AOV_VALUE, value)):
                if v.is_const:
                    slot.append(None)
                else:
                    slot.append(len(c.p.code) + 1)
                    c.p.emit(op, -1, v)
            self.outputs.append((node.aov_name, color, value))
            positions.append(slot)
        self.problems += c.problems
        if not any(x is not None for slot in positions for x in slot):
            return
        try:
            c.p.finish()
            self.words = c.p.words([])
        except Unsupported as e:
            self.problems.append(f"shader AOVs: {e} (written as 0)")
            self.outputs = [(n, col if col.is_const else None, v if v.is_const else None)
                            for n, col, v in self.outputs]
            return
        base = HEADER_WORDS + len(c.p.consts)
        self.slots = [tuple(None if x is None else base + x for x in slot) for slot in positions]
        self.reads_uv = c.p.reads_uv
        self.tangent_maps = frozenset(c.p.tangent_maps)
        self.object_space = c.p.reads_object
        self.reads_generated = c.p.reads_generated
        self.color_attribute = c.p.color_attribute

    @classmethod
    def _walk(cls, tree, ctx, found, seen):
        """The AOV Outputs of tree and, at any depth, of its groups, with the
        group nodes above each (the Compiler's ctx)."""
        for node in tree.nodes:
            if node.mute:
                continue
            if node.bl_idname == "ShaderNodeOutputAOV":
                found.append((node, ctx))
            elif node.bl_idname == "ShaderNodeGroup" and getattr(node, "node_tree", None) is not None:
                key = node.node_tree.name_full
                if key in seen:  # a group inside itself: Blender forbids it, but a file may hold one
                    continue
                cls._walk(node.node_tree, ctx + (node,), found, seen | {key})


def compile_material(material, glossy_lobe, textures):
    """(row, problems, MaterialProgram) for one material."""
    program = MaterialProgram()
    program.material_index = int(getattr(material, "pass_index", 0))
    row, problems = M.convert(material, glossy_lobe, textures, program)
    aov = AovProgram(material, textures)
    program.aov = aov
    if aov.words is not None:
        # The mesh gives what the AOVs read as it does for the surface's program.
        program.reads_uv |= aov.reads_uv
        program.tangent_maps |= aov.tangent_maps
        program.object_space |= aov.object_space
        program.reads_generated |= aov.reads_generated
        if aov.color_attribute is not None:
            if program.color_attribute not in (None, aov.color_attribute):
                aov.problems.append(f"a shader AOV reading colour attribute '{aov.color_attribute}' beside "
                                    f"'{program.color_attribute}' (the latter read for both)")
            else:
                program.color_attribute = aov.color_attribute
    return row, list(problems) + aov.problems, program


def pack(programs):
    """Scene(programs=...) from one MaterialProgram or None per material."""
    offsets, code, at = [], [], 0
    for p in programs:
        if p is None or p.words is None:
            offsets.append(-1)
        else:
            offsets.append(at)
            code.append(p.words)
            at += len(p.words)
    if at == 0:
        return None
    return np.asarray(offsets, np.int32), np.concatenate(code).astype(np.int32)


# ---- the World: its Background as one program of the direction -----------

ENV_PROJECTIONS = ['EQUIRECTANGULAR', 'MIRROR_BALL']
# The Light Path outputs that are exact constants in the world.
LIGHT_PATH_ZERO = ('Is Volume Scatter Ray', 'Transparent Depth', 'Portal Depth')
WRAP_REPEAT, WRAP_EXTEND, WRAP_EQUIRECT = 0, 1, 2  # texture.h


class WorldTextures(M.TextureRegistry):
    """The images a world program reads, as a material's (an Image Texture
    in the world samples as in a material), and the Sky Texture's tables."""

    def __init__(self):
        super().__init__()
        self.largest = 0  # the widest Environment Texture: Cycles' automatic map resolution

    def add(self, key, rgb, wrap):
        if key not in self.index_of:
            h, w = rgb.shape[:2]
            self.index_of[key] = len(self.images)
            self.images.append((w, h, np.ascontiguousarray(rgb, np.float32).reshape(-1), wrap))
        return self.index_of[key]


class WorldCompiler(Compiler):
    """The compiler with the inputs of the world's shading point: the ray's
    direction as Cycles' background sets it up (P = the direction, so
    Generated and Object coordinates are the direction; the normal faces
    back along it) and the ray's kind for the Light Path node."""

    light_path_zero = LIGHT_PATH_ZERO
    light_path_outputs = LIGHT_PATH_OUTPUTS
    where = "in the world"
    mesh_attributes = False

    def __init__(self):
        super().__init__(WorldTextures())
        self.suns = []  # per Sky Texture with a disc: (flags word's index in the code, direction, half angle)

    def node_ShaderNodeTexCoord(self, node, inp):
        d = self.p.input(IN_POSITION)
        outs = {"Generated": d, "Object": d, "Normal": self.p.input(IN_NORMAL), "UV": const((0.0, 0.0, 0.0))}
        for name in ("Camera", "Window", "Reflection"):
            if node.outputs[name].is_linked:
                self.problems.append(f"Texture Coordinate {name} in the world (the direction used)")
                outs[name] = d
        return outs

    def world_position(self):
        return self.p.input(IN_POSITION)  # the direction, as Cycles' background P

    def node_ShaderNodeCameraData(self, node, inp):
        raise Unsupported("in the world")

    def _texture_vector(self, node, inp):
        """Unlinked, a texture's Generated coordinates: the direction."""
        if _socket(node, "Vector").is_linked:  # by iteration: bpy 5.0 finds no Sky Texture "Vector" by key
            return inp("Vector")
        if node.bl_idname == "ShaderNodeTexImage":
            return const((0.0, 0.0, 0.0))  # no UV map in the world, as in Cycles
        return self.p.input(IN_POSITION)

    def node_ShaderNodeTexEnvironment(self, node, inp):
        if node.interpolation != 'Linear':
            self.problems.append(f"{node.interpolation} interpolation of {node.bl_label} (linear)")
        if node.projection not in ENV_PROJECTIONS:
            raise Unsupported(f"{node.projection.lower()} projection")
        # Cycles repeats an environment image (a mirror ball's rim blends with its opposite edge);
        # the equirect poles are clamped, as the image fast path's.
        wrap = WRAP_EQUIRECT if node.projection == 'EQUIRECTANGULAR' else WRAP_REPEAT
        index = self.textures.index(node.image, wrap=wrap)
        if index < 0:
            self.problems.append("an Environment Texture without a readable image (magenta, as in Cycles)")
            return {"Color": const((1.0, 0.0, 1.0)), "Alpha": const(1.0)}
        self.textures.largest = max(self.textures.largest, self.textures.images[index][0])
        v = self._texture_vector(node, inp)
        uv, r = self.p.temp(3), self.p.temp(3)
        self.p.emit(ENV_UV, ENV_PROJECTIONS.index(node.projection), uv, v)
        self.p.emit(IMAGE, index, r, uv)
        return {"Color": r, "Alpha": const(1.0)}

    def node_ShaderNodeTexSky(self, node, inp):
        if node.sky_type == 'PREETHAM':
            from . import sky
            r = self.p.temp(3)
            self.p.emit(SKY_PREETHAM, r, self._texture_vector(node, inp),
                        *[const(float(x)) for x in sky.preetham(node.sun_direction, node.turbidity)])
            return {"Color": r}
        if node.sky_type == 'HOSEK_WILKIE':
            from . import sky
            r = self.p.temp(3)
            self.p.emit(SKY_HOSEK, r, self._texture_vector(node, inp),
                        *[const(float(x)) for x in sky.hosek(node.sun_direction, node.turbidity, node.ground_albedo)])
            return {"Color": r}
        # Blender before 5.0 calls the single scattering model Nishita.
        if node.sky_type not in ('SINGLE_SCATTERING', 'MULTIPLE_SCATTERING', 'NISHITA'):
            raise Unsupported(f"the {node.sky_type.replace('_', ' ').title()} sky type")
        from . import sky
        rgb, params, sun_dir, half_angle, multiple = sky.sky(node)
        key = ("sky", node.sky_type, tuple(params), float(node.sun_elevation), float(node.altitude),
               float(node.air_density), sky.aerosol_density(node), float(node.ozone_density))
        index = self.textures.add(key, rgb, WRAP_EXTEND)
        linked = _socket(node, "Vector").is_linked
        v = self._texture_vector(node, inp)
        r = self.p.temp(3)
        self.p.emit(SKY, index, r, v, *[(float(x),) for x in params])
        self.p.emit((float(1 if multiple else 0),))
        if half_angle > 0.0:
            # A disc seen through a transformed vector is not where sun_dir says: left in the map.
            self.suns.append((len(self.p.code) - 1, sun_dir, half_angle, not linked, multiple))
        return {"Color": r}


def _vec_add(c, a, b):
    if a.is_const and b.is_const:
        return const(tuple(x + y for x, y in zip(a.const, b.const)))
    r = c.p.temp(3)
    c.p.emit(VECTOR_MATH, VECTOR_MATH_OPS.index('ADD'), r, c.p.temp(1), a, b, b, const(0.0))
    return r


def _vec_mix(c, t, a, b):
    if t.is_const and a.is_const and b.is_const:
        return const(tuple(x + (y - x) * t.const for x, y in zip(a.const, b.const)))
    r = c.p.temp(3)
    c.p.emit(MIX_VECTOR, 1, r, t, a, b)
    return r


BLACK3 = (0.0, 0.0, 0.0)


def _world_shader(c, socket, ctx, problems, depth=0):
    """The radiance Value of the shader into socket: Background and Emission
    (colour x strength), Mix Shader and Add Shader of them."""
    node, out, ctx = c._resolve(socket, ctx)
    if node is None or depth > 100:
        return const(BLACK3)
    kind = node.bl_idname
    if kind in ("ShaderNodeBackground", "ShaderNodeEmission"):
        color = c.input(node.inputs["Color"], ctx, 3)
        return c.scale3(color, c.input(node.inputs["Strength"], ctx, 1))
    if kind == "ShaderNodeMixShader":
        t = c.clamp01(c.input(node.inputs["Fac"], ctx, 1))
        a = _world_shader(c, node.inputs[1], ctx, problems, depth + 1)
        b = _world_shader(c, node.inputs[2], ctx, problems, depth + 1)
        return _vec_mix(c, t, a, b)
    if kind == "ShaderNodeAddShader":
        a = _world_shader(c, node.inputs[0], ctx, problems, depth + 1)
        b = _world_shader(c, node.inputs[1], ctx, problems, depth + 1)
        return _vec_add(c, a, b)
    problems.append(f"{node.bl_label} node is not supported in the world (black)")
    return const(BLACK3)


class WorldProgram:
    """A world's compilation: `color` if it folded to a constant, else
    `words` (the program, its radiance in lobe 0's colour), `textures`,
    and `sun` ((x, y, z, half angle) of a guided disc, or None)."""

    def __init__(self):
        self.color = None
        self.words = None
        self.textures = []
        self.sun = None
        self.largest_image = 0


def compile_world(surface_socket):
    """(WorldProgram, problems) for the world output's Surface socket."""
    c = WorldCompiler()
    problems = []
    wp = WorldProgram()
    try:
        v = _world_shader(c, surface_socket, (), problems)
    except RecursionError:
        problems.append("a node graph too deep (black)")
        v = const(BLACK3)
    problems += c.problems
    if v.is_const:
        wp.color = tuple(max(x, 0.0) if math.isfinite(x) else 0.0 for x in v.const)
        return wp, problems
    # Cycles guides one sky sun only; with more, every disc stays in the map.
    guided = [s for s in c.suns if s[3]]
    if len(c.suns) == 1 and guided:
        at, sun_dir, half, _, multiple = guided[0]
        c.p.code[at] = (float((1 if multiple else 0) | 2),)
        wp.sun = tuple(sun_dir) + (half,)
    try:
        c.p.finish()
        wp.words = c.p.words([(v, None)])
    except Unsupported as e:
        problems.append(f"{e} (black)")
        wp.color = BLACK3
        return wp, problems
    wp.textures = c.textures.images
    wp.largest_image = c.textures.largest
    wp.n_suns = len(c.suns)
    return wp, problems
