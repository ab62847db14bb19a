"""Shader AOVs (View Layer > Shader AOV, the AOV Output node): each
material's value for each of the view layer's AOVs, as a table the core
reads at the first hit the camera sees, per sample (Cycles' svm_node_aov_value
/ _color under svm_node_aov_check). A value AOV is one float; a colour AOV
is RGBA, alpha 1 where a material writes it, so its mean is the coverage.
A material without an AOV Output of that name writes nothing (0).

AOV Outputs of the material's tree and of its node groups are compiled with
its surface (shader_graph.AovProgram): a constant input goes into the table,
a varying one into the material's AOV program, which the core runs at that
first hit (svm_run_aov) with the view layer's offsets patched in here."""

import numpy as np

from .nodes import node_tree

# The core's cap on the floats of all AOVs together (integrator.h, AOV_MAX_FLOATS).
MAX_FLOATS = 64


def layer_aovs(view_layer):
    """[(name, channels)] of the view layer's valid AOVs, in order (Cycles
    skips the invalid ones: a duplicate or reserved name)."""
    out = []
    for aov in getattr(view_layer, "aovs", ()) if view_layer is not None else ():
        if aov.is_valid:
            out.append((aov.name, 1 if aov.type == 'VALUE' else 4))
    return out


def fit(aovs, warnings):
    """The AOVs that fit in the core's MAX_FLOATS; the others are warned."""
    kept, total = [], 0
    for name, channels in aovs:
        if total + channels > MAX_FLOATS:
            warnings.append(f"Shader AOV '{name}': more than {MAX_FLOATS} AOV channels, not written")
            continue
        kept.append((name, channels))
        total += channels
    return kept


def _constant(socket):
    """The socket's constant value (a float or RGBA tuple), or None if it
    reads something that varies."""
    link = socket.links[0] if socket.is_linked else None
    if link is None or link.is_muted:  # a muted link leaves the socket's own value
        v = socket.default_value
        return float(v) if isinstance(v, float) else tuple(v)
    node = link.from_node
    if node.mute:
        return None
    if node.bl_idname == "ShaderNodeValue":
        return float(node.outputs[0].default_value)
    if node.bl_idname == "ShaderNodeRGB":
        return tuple(node.outputs[0].default_value)
    return None


def _value(v, channels):
    """A constant as the pass stores it: a float (a colour by its luminance,
    as Cycles converts a colour into a float socket: linear_rgb_to_gray), or
    RGB and alpha 1."""
    if channels == 1:
        return [float(v) if isinstance(v, float) else 0.2126 * v[0] + 0.7152 * v[1] + 0.0722 * v[2]]
    rgb = [float(v)] * 3 if isinstance(v, float) else [float(c) for c in v[:3]]
    return rgb + [1.0]


def material_table(materials, material_count, aovs, warnings, programs=()):
    """((material_count, floats) float32, Scene(aov_programs=...) or None):
    each registry row's constant AOV values, and the programs of its varying
    ones (shader_graph.AovProgram, with the view layer's layout patched in).
    materials: registry row -> Blender material (rows not listed, the
    default surface among them, write nothing); programs: the registry's
    MaterialProgram per row, None where it has none."""
    floats = sum(c for _, c in aovs)
    table = np.zeros((material_count, floats), np.float32)
    offset = {}
    at = 0
    for name, channels in aovs:
        offset[name] = (at, channels)
        at += channels
    offsets = np.full(material_count, -1, np.int32)
    code, code_at = [], 0
    for row, mat in materials.items():
        program = programs[row] if row < len(programs) else None
        aov = getattr(program, "aov", None)
        if aov is None:
            _constants_only(mat, offset, table, row, warnings)
            continue
        words = aov.words.copy() if aov.words is not None else None
        last = {name: i for i, (name, _, _) in enumerate(aov.outputs)}  # of one name, the last node writes
        for name, i in last.items():
            if name not in offset:
                continue
            _, color, value = aov.outputs[i]
            start, channels = offset[name]
            v = value if channels == 1 else color
            slot = aov.slots[i][1 if channels == 1 else 0] if aov.slots else None
            if v is not None and v.is_const:
                table[row, start:start + channels] = _value(v.const, channels)
            elif slot is not None and words is not None:
                words[slot] = start
            else:
                warnings.append(f"Material '{mat.name}': shader AOV '{name}' not compiled (written as 0)")
        if words is not None:
            offsets[row] = code_at
            code.append(words)
            code_at += len(words)
    programs_arg = (offsets, np.concatenate(code).astype(np.int32)) if code else None
    return table, programs_arg


def _constants_only(mat, offset, table, row, warnings):
    """The AOV values of a material read without a compiled AovProgram:
    its own tree's AOV Outputs of constant input."""
    tree = node_tree(mat) if mat is not None else None
    if tree is None:
        return
    for node in tree.nodes:
        if node.bl_idname != "ShaderNodeOutputAOV" or node.mute or node.aov_name not in offset:
            continue
        start, channels = offset[node.aov_name]
        v = _constant(node.inputs["Value" if channels == 1 else "Color"])
        if v is None:
            warnings.append(f"Material '{mat.name}': shader AOV '{node.aov_name}' reads a varying "
                            "input: not supported yet (written as 0)")
            continue
        table[row, start:start + channels] = _value(v, channels)
