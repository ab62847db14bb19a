"""Blender shader nodes -> the core's material rows.

A row is the emitted radiance (Cycles' colour x strength, no pi) and up to
MAX_LOBES weighted lobes (bsdf.h). The walk starts at the Material Output and
follows Mix and Add shaders, folding each branch's weight into its lobes'
colours. What Kajiya does not model is passed through (muted nodes) or
replaced by its socket's default value, with one warning per material.

Roughness r maps to a Phong exponent through alpha = r^2, n = 2 / alpha^2 - 2
(Walter et al. 2007, eq. 4, relating Beckmann alpha to Blinn-Phong n), so
r = 1 is n = 0 (no highlight) and r = 0 the perfect mirror.
"""

import math

import numpy as np

from .. import _core as K
from .nodes import node_tree as _node_tree, upstream as _upstream

# Cycles renders faces without a material with a grey 0.8 diffuse surface.
DEFAULT_COLOR = (0.8, 0.8, 0.8)
# Past this exponent the lobe is narrower than float resolution of a
# direction (cos alpha rounds to 1 within ~3e-4 rad): a mirror.
MAX_EXPONENT = 1e7


def roughness_to_exponent(r):
    """Blender roughness -> Phong exponent n = 2 / alpha^2 - 2, alpha = r^2."""
    r = min(max(float(r), 0.0), 1.0)
    alpha = r * r
    if alpha == 0.0:
        return math.inf
    return max(2.0 / (alpha * alpha) - 2.0, 0.0)


def _lobe(kind, color, exponent=0.0, ior=1.0):
    return [kind, np.asarray(color, np.float64), float(exponent), float(ior)]


class _Reader:
    def __init__(self, glossy_lobe):
        self.glossy_lobe = glossy_lobe
        self.problems = []
        self.lobes = []
        self.emission = np.zeros(3)

    # -- inputs ------------------------------------------------------------
    def _linked_value(self, node, sock, kinds):
        src = _upstream(sock)
        if src is not None and src.bl_idname in kinds:
            return src.outputs[0].default_value
        self.problems.append(f"{src.bl_label if src else 'a link'} into {node.bl_label} {sock.name}")
        return None

    def color(self, node, name):
        sock = node.inputs[name]
        if sock.is_linked:
            v = self._linked_value(node, sock, {"ShaderNodeRGB"})
            if v is not None:
                return np.array(v[:3], np.float64)
        return np.array(sock.default_value[:3], np.float64)

    def value(self, node, name):
        sock = node.inputs[name]
        if sock.is_linked:
            v = self._linked_value(node, sock, {"ShaderNodeValue"})
            if v is not None:
                return float(v)
        return float(sock.default_value)

    # -- shaders -----------------------------------------------------------
    def glossy(self, color, roughness, weight):
        n = roughness_to_exponent(roughness)
        if n > MAX_EXPONENT:
            self.lobes.append(_lobe(K.LOBE_MIRROR, color * weight))
        else:
            self.lobes.append(_lobe(self.glossy_lobe, color * weight, n))

    def shader(self, node, weight):
        if node is None or weight <= 0.0:
            return
        kind = node.bl_idname
        if kind == "ShaderNodeMixShader":
            fac = min(max(self.value(node, "Fac"), 0.0), 1.0)
            self.shader(_upstream(node.inputs[1]), weight * (1.0 - fac))
            self.shader(_upstream(node.inputs[2]), weight * fac)
        elif kind == "ShaderNodeAddShader":
            self.shader(_upstream(node.inputs[0]), weight)
            self.shader(_upstream(node.inputs[1]), weight)
        elif kind == "ShaderNodeBsdfDiffuse":
            self.lobes.append(_lobe(K.LOBE_LAMBERT, self.color(node, "Color") * weight))
        elif kind == "ShaderNodeEmission":
            self.emission += self.color(node, "Color") * self.value(node, "Strength") * weight
        elif kind in ("ShaderNodeBsdfGlossy", "ShaderNodeBsdfAnisotropic"):
            self.glossy(self.color(node, "Color"), self.value(node, "Roughness"), weight)
        elif kind == "ShaderNodeBsdfGlass":
            if self.value(node, "Roughness") > 0.0:
                self.problems.append("rough glass (rendered smooth)")
            self.lobes.append(_lobe(K.LOBE_DIELECTRIC, self.color(node, "Color") * weight, 0.0,
                                    self.value(node, "IOR")))
        elif kind == "ShaderNodeBsdfRefraction":
            if self.value(node, "Roughness") > 0.0:
                self.problems.append("rough refraction (rendered smooth)")
            self.lobes.append(_lobe(K.LOBE_REFRACTION, self.color(node, "Color") * weight, 0.0,
                                    self.value(node, "IOR")))
        elif kind == "ShaderNodeBsdfPrincipled":
            self.principled(node, weight)
        else:
            self.problems.append(f"{node.bl_label} node (rendered as grey diffuse)")
            self.lobes.append(_lobe(K.LOBE_LAMBERT, np.array(DEFAULT_COLOR) * weight))

    def principled(self, node, weight):
        base = self.color(node, "Base Color")
        metallic = min(max(self.value(node, "Metallic"), 0.0), 1.0)
        roughness = self.value(node, "Roughness")
        ior = self.value(node, "IOR")
        transmission = min(max(self.value(node, "Transmission Weight"), 0.0), 1.0)
        for name in ("Subsurface Weight", "Coat Weight", "Sheen Weight"):
            if name in node.inputs and self.value(node, name) > 0.0:
                self.problems.append(f"Principled {name.split()[0].lower()}")
        if metallic > 0.0:
            self.glossy(base, roughness, weight * metallic)
        dielectric = weight * (1.0 - metallic)
        if transmission > 0.0 and dielectric > 0.0:
            if roughness > 0.0:
                self.problems.append("rough transmission (rendered smooth)")
            self.lobes.append(_lobe(K.LOBE_DIELECTRIC, base * dielectric * transmission, 0.0, ior))
        opaque = dielectric * (1.0 - transmission)
        if opaque > 0.0:
            # The specular layer's normal-incidence reflectance of the IOR
            # (scaled by Specular IOR Level, 0.5 = as is), the rest diffuse:
            # k_d + k_s <= 1 as the modified Phong model requires.
            level = self.value(node, "Specular IOR Level") if "Specular IOR Level" in node.inputs else 0.5
            f0 = ((ior - 1.0) / (ior + 1.0)) ** 2 * 2.0 * min(max(level, 0.0), 1.0) if ior > 0 else 0.0
            f0 = min(f0, 1.0)
            if f0 > 0.0:
                self.glossy(np.full(3, f0), roughness, opaque)
            self.lobes.append(_lobe(K.LOBE_LAMBERT, base * (1.0 - f0) * opaque))
        if "Emission Strength" in node.inputs:
            self.emission += self.color(node, "Emission Color") * self.value(node, "Emission Strength") * weight


def _merge(lobes):
    """Sums lobes of the same kind and parameters; keeps the MAX_LOBES brightest."""
    merged = {}
    for kind, color, exponent, ior in lobes:
        key = (kind, round(exponent, 6), round(ior, 6))
        if key in merged:
            merged[key][1] = merged[key][1] + color
        else:
            merged[key] = [kind, color, exponent, ior]
    out = [m for m in merged.values() if np.any(m[1] > 0)]
    out.sort(key=lambda m: -float(np.dot(m[1], (0.2126, 0.7152, 0.0722))))
    return out[:K.MAX_LOBES], len(out) > K.MAX_LOBES


def row_from(lobes, emission):
    row = np.zeros(K.MATERIAL_FLOATS, np.float32)
    row[0:3] = np.maximum(emission, 0.0)
    row[3] = len(lobes)
    for i, (kind, color, exponent, ior) in enumerate(lobes):
        b = 4 + K.LOBE_FLOATS * i
        row[b:b + 8] = (kind, *np.clip(color, 0.0, 1.0), min(exponent, 3e38), ior, -1, 0)
    return row


def default_row():
    return row_from([_lobe(K.LOBE_LAMBERT, DEFAULT_COLOR)], np.zeros(3))


def convert(material, glossy_lobe=K.LOBE_PHONG):
    """Returns (row, problems) for one Blender material."""
    tree = _node_tree(material)
    if tree is None:
        return row_from([_lobe(K.LOBE_LAMBERT, material.diffuse_color[:3])], np.zeros(3)), []
    out = tree.get_output_node('CYCLES') or tree.get_output_node('ALL')
    if out is None:
        return row_from([], np.zeros(3)), ["no Material Output node (rendered black)"]
    reader = _Reader(glossy_lobe)
    # An unconnected surface renders black, as in Cycles.
    reader.shader(_upstream(out.inputs["Surface"]), 1.0)
    lobes, dropped = _merge(reader.lobes)
    if dropped:
        reader.problems.append(f"more than {K.MAX_LOBES} distinct shaders (the faintest dropped)")
    row = row_from(lobes, reader.emission)
    if not np.all(np.isfinite(row)):
        reader.problems.append("non-finite values (rendered as default grey)")
        row = default_row()
    return row, reader.problems


class MaterialRegistry:
    """Global material table; index 0 is the default surface."""

    def __init__(self, warnings, glossy_lobe=K.LOBE_PHONG):
        self.rows = [default_row()]
        self.index_of = {}
        self.warnings = warnings
        self.glossy_lobe = glossy_lobe

    def index(self, material):
        if material is None:
            return 0
        key = material.original.name_full if hasattr(material, "original") else material.name_full
        if key not in self.index_of:
            row, problems = convert(material, self.glossy_lobe)
            if problems:
                self.warnings.append(f"Material '{material.name}': not supported yet: "
                                     + "; ".join(dict.fromkeys(problems)))
            self.index_of[key] = len(self.rows)
            self.rows.append(row)
        return self.index_of[key]

    def array(self):
        return np.array(self.rows, np.float32).reshape(-1, K.MATERIAL_FLOATS)
