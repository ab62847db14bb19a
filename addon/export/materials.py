"""Blender shader nodes -> the core's material rows.

Core v1 models Lambert reflection and emission: a row is base colour rgb and
emitted radiance rgb (Cycles' colour x strength, no pi). Anything the core does
not model yet is replaced by the nearest thing it does, with one warning per
material, never a failed render.
"""

import numpy as np

from .nodes import node_tree as _node_tree, upstream as _upstream

# Cycles renders faces without a material with a grey 0.8 diffuse surface.
DEFAULT_ROW = (0.8, 0.8, 0.8, 0.0, 0.0, 0.0)


class _Reader:
    def __init__(self, material):
        self.material = material
        self.problems = []

    def color(self, node, name):
        sock = node.inputs[name]
        if sock.is_linked:
            src = _upstream(sock)
            if src is not None and src.bl_idname == "ShaderNodeRGB":
                return np.array(src.outputs[0].default_value[:3], np.float64)
            self.problems.append(f"{src.bl_label if src else 'a link'} into {node.bl_label} {name}")
        return np.array(sock.default_value[:3], np.float64)

    def value(self, node, name):
        sock = node.inputs[name]
        if sock.is_linked:
            src = _upstream(sock)
            if src is not None and src.bl_idname == "ShaderNodeValue":
                return float(src.outputs[0].default_value)
            self.problems.append(f"{src.bl_label if src else 'a link'} into {node.bl_label} {name}")
        return float(sock.default_value)

    def shader(self, node):
        """(albedo, emission) of a shader node."""
        kind = node.bl_idname
        if kind == "ShaderNodeBsdfDiffuse":
            return self.color(node, "Color"), np.zeros(3)
        if kind == "ShaderNodeEmission":
            return np.zeros(3), self.color(node, "Color") * self.value(node, "Strength")
        if kind == "ShaderNodeBsdfPrincipled":
            albedo = self.color(node, "Base Color")
            metallic = self.value(node, "Metallic")
            transmission = self.value(node, "Transmission Weight")
            if metallic > 0.0 or transmission > 0.0:
                self.problems.append("Principled BSDF metallic and transmission (rendered diffuse)")
            emission = self.color(node, "Emission Color") * self.value(node, "Emission Strength")
            return albedo, emission
        self.problems.append(f"{node.bl_label} node (rendered as grey diffuse)")
        return np.array(DEFAULT_ROW[:3]), np.zeros(3)


def convert(material):
    """Returns (row of 6 floats, list of problems) for one Blender material."""
    tree = _node_tree(material)
    if tree is None:
        return tuple(material.diffuse_color[:3]) + (0.0, 0.0, 0.0), []
    reader = _Reader(material)
    out = tree.get_output_node('CYCLES') or tree.get_output_node('ALL')
    if out is None:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), ["no Material Output node (rendered black)"]
    node = _upstream(out.inputs["Surface"])
    if node is None:
        # Cycles renders an unconnected surface black.
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), []
    albedo, emission = reader.shader(node)
    row = np.concatenate([albedo, emission])
    if not np.all(np.isfinite(row)):
        reader.problems.append("non-finite values (rendered as default grey)")
        row = np.array(DEFAULT_ROW)
    return tuple(float(v) for v in row), reader.problems


class MaterialRegistry:
    """Global material table; index 0 is the default surface."""

    def __init__(self, warnings):
        self.rows = [DEFAULT_ROW]
        self.index_of = {}
        self.warnings = warnings
        self.default_used_by = []

    def index(self, material):
        if material is None:
            return 0
        key = material.original.name_full if hasattr(material, "original") else material.name_full
        if key not in self.index_of:
            row, problems = convert(material)
            if problems:
                self.warnings.append(f"Material '{material.name}': not supported yet: "
                                     + "; ".join(dict.fromkeys(problems)))
            self.index_of[key] = len(self.rows)
            self.rows.append(row)
        return self.index_of[key]

    def array(self):
        return np.array(self.rows, np.float32).reshape(-1, 6)
