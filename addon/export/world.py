"""World background: radiance = colour x strength (Cycles' Background
node), an equirectangular Environment Texture, or the thesis's six-image
cubemap (World > Cubemap, Kajiya's own setting: Blender has no cubemap node).

Returns the constant colour and, for images, the core's environment tuple
(kind, width, height, pixels), strength folded in.
"""

import numpy as np

from .counts import COUNTS
from .images import image_rgb
from .mesh import VIS_CAMERA, VIS_DIFFUSE, VIS_GLOSSY, VIS_TRANSMISSION
from .nodes import node_tree as _node_tree, upstream as _upstream

ENV_EQUIRECT, ENV_CUBEMAP = 1, 2
FACES = ("pos_x", "neg_x", "pos_y", "neg_y", "pos_z", "neg_z")
BLACK = np.zeros(3, np.float32)


def _cubemap(world, warnings):
    settings = world.kajiya
    faces = [image_rgb(getattr(settings, "cubemap_" + f)) for f in FACES]
    if any(f is None for f in faces):
        missing = [n for n, f in zip(FACES, faces) if f is None]
        warnings.append(f"World '{world.name}': cubemap faces missing or unreadable ({', '.join(missing)}), "
                        "using the world's nodes")
        return None
    size = faces[0].shape[0]
    if any(f.shape[:2] != (size, size) for f in faces):
        warnings.append(f"World '{world.name}': cubemap faces must be square and of one size, "
                        "using the world's nodes")
        return None
    pixels = np.concatenate([f.reshape(-1, 3) for f in faces]) * np.float32(settings.strength)
    return (ENV_CUBEMAP, size, 6 * size, np.ascontiguousarray(pixels, np.float32))


def _environment_texture(world, node, strength, warnings):
    if node.projection != 'EQUIRECTANGULAR':
        warnings.append(f"World '{world.name}': {node.projection.lower()} projection is not supported, "
                        "rendered as equirectangular")
    if node.inputs["Vector"].is_linked:
        warnings.append(f"World '{world.name}': a Vector input of the Environment Texture is not supported "
                        "yet, its default mapping is used")
    rgb = image_rgb(node.image)
    if rgb is None:
        warnings.append(f"World '{world.name}': the Environment Texture has no image, rendered black "
                        "(Cycles shows magenta for a missing image)")
        return None
    h, w = rgb.shape[:2]
    return (ENV_EQUIRECT, w, h, np.ascontiguousarray(rgb.reshape(-1, 3) * np.float32(strength)))


# The kinds of ray World > Settings > Ray Visibility hides the world from,
# as the core's VIS_* bits (Cycles' background visibility).
_RAYS = (("camera", VIS_CAMERA), ("diffuse", VIS_DIFFUSE), ("glossy", VIS_GLOSSY), ("transmission", VIS_TRANSMISSION))


def world_hidden(world):
    """The VIS_* bits of the rays that do not see the world: black to them
    (to the camera too: alpha stays 1, as in Cycles)."""
    vis = getattr(world, "cycles_visibility", None) if world is not None else None
    return 0 if vis is None else sum(bit for name, bit in _RAYS if not getattr(vis, name, True))


def export_world(world, warnings):
    """(constant rgb float32[3], environment tuple or None)."""
    COUNTS["world",] += 1
    if world is None:
        return BLACK, None
    if getattr(world, "kajiya", None) is not None and world.kajiya.use_cubemap:
        env = _cubemap(world, warnings)
        if env is not None:
            return BLACK, env
    tree = _node_tree(world)
    if tree is None:
        return np.array(world.color[:3], np.float32), None
    out = tree.get_output_node('CYCLES') or tree.get_output_node('ALL')
    if out is not None and "Volume" in out.inputs and out.inputs["Volume"].is_linked:
        warnings.append(f"World '{world.name}': the Volume output is not rendered yet (no world fog)")
    node = _upstream(out.inputs["Surface"]) if out is not None else None
    if node is None:
        return BLACK, None
    if node.bl_idname != "ShaderNodeBackground":
        warnings.append(f"World '{world.name}': {node.bl_label} node is not supported, "
                        "rendered as a black background")
        return BLACK, None
    color, strength_sock = node.inputs["Color"], node.inputs["Strength"]
    strength = float(strength_sock.default_value)
    if strength_sock.is_linked:
        warnings.append(f"World '{world.name}': a node into Background Strength is not supported yet, "
                        "its value is used")
    if color.is_linked:
        src = _upstream(color)
        if src is not None and src.bl_idname == "ShaderNodeTexEnvironment":
            env = _environment_texture(world, src, strength, warnings)
            return BLACK, env
        if src is not None and src.bl_idname == "ShaderNodeRGB":
            rgb = np.array(src.outputs[0].default_value[:3], np.float64) * strength
            return np.maximum(rgb, 0.0).astype(np.float32), None
        warnings.append(f"World '{world.name}': {src.bl_label if src else 'a link'} into Background "
                        "Color is not supported yet, its value is used")
    rgb = np.array(color.default_value[:3], np.float64) * strength
    if not np.all(np.isfinite(rgb)):
        warnings.append(f"World '{world.name}': non-finite colour, rendered black")
        rgb = np.zeros(3)
    return np.maximum(rgb, 0.0).astype(np.float32), None
