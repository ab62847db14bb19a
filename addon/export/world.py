"""World background: radiance = colour x strength (Cycles' Background node)."""

import numpy as np

from .nodes import node_tree as _node_tree, upstream as _upstream


def export_world(world, warnings):
    if world is None:
        return np.zeros(3, np.float32)
    tree = _node_tree(world)
    if tree is None:
        return np.array(world.color[:3], np.float32)
    out = tree.get_output_node('CYCLES') or tree.get_output_node('ALL')
    node = _upstream(out.inputs["Surface"]) if out is not None else None
    if node is None:
        return np.zeros(3, np.float32)
    if node.bl_idname != "ShaderNodeBackground":
        warnings.append(f"World '{world.name}': {node.bl_label} node is not supported, "
                        "rendered as a black background")
        return np.zeros(3, np.float32)
    color, strength = node.inputs["Color"], node.inputs["Strength"]
    for sock in (color, strength):
        if sock.is_linked:
            warnings.append(f"World '{world.name}': a node into Background {sock.name} is not "
                            "supported yet, its value is used")
    rgb = np.array(color.default_value[:3], np.float64) * float(strength.default_value)
    if not np.all(np.isfinite(rgb)):
        warnings.append(f"World '{world.name}': non-finite colour, rendered black")
        rgb = np.zeros(3)
    return np.maximum(rgb, 0.0).astype(np.float32)
