"""World background: the World's node tree as Cycles evaluates it, or the
thesis's six-image cubemap (World > Cubemap, Kajiya's own setting: Blender
has no cubemap node).

The tree's Background (and Emission, Mix and Add Shader of them) compiles
into one shader program of the ray's direction and kind (shader_graph's
compile_world): Environment and Sky Textures, Mapping, Light Path and the
other converter nodes. Two fast paths keep today's cost: a tree that folds
to a constant is a colour, and one equirect image at its default mapping
with a constant strength is the core's image environment.

Returns the constant colour and the core's environment tuple or None:
(kind, width, height, pixels) for an image or cubemap, strength folded in,
or (ENV_PROGRAM, map resolution, program, textures, sun) for a program.
"""

import numpy as np

from .counts import COUNTS
from .images import image_rgb
from .mesh import VIS_CAMERA, VIS_DIFFUSE, VIS_GLOSSY, VIS_TRANSMISSION
from .nodes import node_tree as _node_tree, upstream as _upstream
from .shader_graph import compile_world

ENV_EQUIRECT, ENV_CUBEMAP, ENV_PROGRAM = 1, 2, 3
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


def _plain_image(world, node):
    """The one-image fast path: a Background of constant strength whose
    colour is an equirect Environment Texture at its default mapping;
    None if the world is not that."""
    if node.bl_idname != "ShaderNodeBackground" or node.inputs["Strength"].is_linked:
        return None
    src = _upstream(node.inputs["Color"])
    if (src is None or src.bl_idname != "ShaderNodeTexEnvironment" or src.projection != 'EQUIRECTANGULAR'
            or src.inputs["Vector"].is_linked):
        return None
    rgb = image_rgb(src.image)
    if rgb is None:
        return None  # the program path gives Cycles' magenta and its warning
    h, w = rgb.shape[:2]
    strength = float(node.inputs["Strength"].default_value)
    return (ENV_EQUIRECT, w, h, np.ascontiguousarray(rgb.reshape(-1, 3) * np.float32(strength)))


# The importance map's width when nothing sets it (Cycles' default), and
# with a sky sun left in the map (more than one sun: Cycles' 4096).
MAP_DEFAULT, MAP_UNGUIDED_SUN, MAP_MAX = 1024, 4096, 8192


def _map_resolution(world, wp):
    """World > Settings > Surface > Sampling Map Resolution, as Cycles reads
    it: set by hand (Manual), else the widest Environment Texture's width,
    else 1024; at least 512 with a guided sun, 4096 with an unguided one."""
    cyc = getattr(world, "cycles", None)
    res = 0
    if cyc is not None and getattr(cyc, "sampling_method", 'AUTOMATIC') == 'MANUAL':
        res = int(cyc.sample_map_resolution)
    if res <= 0:
        res = wp.largest_image or MAP_DEFAULT
    if wp.sun is not None:
        res = max(res, 512)
    elif getattr(wp, "n_suns", 0):
        res = max(res, MAP_UNGUIDED_SUN)
    return int(min(max(res, 8), MAP_MAX))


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
    node = _upstream(out.inputs["Surface"]) if out is not None else None
    if node is None:
        return BLACK, None
    env = _plain_image(world, node)
    if env is not None:
        return BLACK, env
    wp, problems = compile_world(out.inputs["Surface"])
    for p in dict.fromkeys(problems):
        warnings.append(f"World '{world.name}': {p}")
    if wp.color is not None:
        rgb = np.array(wp.color, np.float64)
        if not np.all(np.isfinite(rgb)):
            warnings.append(f"World '{world.name}': non-finite colour, rendered black")
            rgb = np.zeros(3)
        return np.maximum(rgb, 0.0).astype(np.float32), None
    if getattr(getattr(world, "cycles", None), "sampling_method", None) == 'NONE':
        warnings.append(f"World '{world.name}': Sampling Method None is not modelled, the world is "
                        "importance-sampled as with Automatic")
    return BLACK, (ENV_PROGRAM, _map_resolution(world, wp), wp.words, wp.textures, wp.sun)


def world_volume(world, warnings):
    """The World's Volume output as a volume row (export/volumes.py), fog
    filling the scene, or (row, density program words) where it varies, or None."""
    from .volumes import read_world_volume
    tree = _node_tree(world) if world is not None else None
    out = (tree.get_output_node('CYCLES') or tree.get_output_node('ALL')) if tree is not None else None
    row, problems = read_world_volume(out)
    for p in dict.fromkeys(problems):
        warnings.append(f"World '{world.name}': not supported yet: {p}")
    return row
