"""Blender lights -> the core's light rows, in Cycles' units
(intern/cycles/blender/light.cpp, scene/light.cpp):

- point, radius 0: intensity I = P / (4 pi) W/sr;
- point, radius r: radiance L = P / (4 pi * pi r^2), from a sphere, or with
  soft falloff (Cycles' default) from a disk of radius r facing the shading
  point (kernel/light/point.h);
- area: one-sided, radiance L = P / (pi A), A in world units with scale;
  with a Spread under 180 degrees that radiance is shaped into the cone of
  the spread as Cycles' soft-box grid (kernel/light/area.h), power kept;
- spot: a point light masked by its cone (Cycles does not concentrate the
  power into the cone): smoothstep of the blend, axis along the light's -Z;
- sun: strength is irradiance E (W/m^2); with angle a it is a cone of
  radiance L = E / (pi sin^2(a/2)) toward the light's +Z, exported with
  its half angle a/2 (0: a delta light of irradiance E).
"""

import math

import numpy as np

from ..native import _core as K
from . import light_linking, mesh
from .counts import COUNTS


# The narrowest Spread modelled (Cycles before 4.0 clamped to it too).
_MIN_SPREAD = math.radians(0.1)


def _strength(light):
    color = np.array(light.color[:3], np.float64)
    if getattr(light, "use_temperature", False) and hasattr(light, "temperature_color"):
        color = color * np.array(light.temperature_color[:3])
    return color * light.energy * 2.0 ** getattr(light, "exposure", 0.0)


def light_row(light, matrix, warnings, name):
    """One row of LIGHT_FLOATS floats, or None if the light is skipped."""
    m = np.array(matrix, np.float64)
    row = np.zeros(K.LIGHT_FLOATS, np.float64)
    power = _strength(light)
    normalize = getattr(light, "normalize", True)
    pos = m[:3, 3]
    if light.type == 'SUN':
        half = 0.5 * float(light.angle)
        row[0] = K.LIGHT_SUN
        toward = m[:3, 2] / np.linalg.norm(m[:3, 2])
        row[7:10] = toward
        # The half angle itself: its cosine rounds to 1 in float32 below
        # 0.028 degrees; the core takes 1 - cos = 2 sin^2(half / 2) from it.
        half = min(half, 0.5 * math.pi)
        row[1:4] = power / (math.pi * math.sin(half) ** 2) if half > 0.0 else power
        row[14] = half
        return row
    if light.type in ('POINT', 'SPOT'):
        r = float(light.shadow_soft_size)
        if r > 0.0:
            row[0] = K.LIGHT_POINT_SOFT if getattr(light, "use_soft_falloff", False) else K.LIGHT_SPHERE
            row[1:4] = power / (4.0 * math.pi) / ((math.pi * r * r) if normalize else 1.0)
            row[13] = r
        else:
            row[0] = K.LIGHT_POINT
            row[1:4] = power / (4.0 * math.pi)
        row[4:7] = pos
        if light.type == 'SPOT':
            row[7:10] = -m[:3, 2] / np.linalg.norm(m[:3, 2])
            row[14] = math.cos(0.5 * float(light.spot_size))
            row[15] = float(light.spot_blend)
        return row
    if light.type == 'AREA':
        ellipse = light.shape in {'DISK', 'ELLIPSE'}
        sx = light.size
        sy = light.size_y if light.shape in {'RECTANGLE', 'ELLIPSE'} else light.size
        u = m[:3, 0] * (0.5 * sx)
        # Area lights emit along their local -Z: v = -Y makes u x v point there.
        v = -m[:3, 1] * (0.5 * sy)
        area = float(np.linalg.norm(np.cross(u, v))) * (math.pi if ellipse else 4.0)
        if not (area > 0.0) or not math.isfinite(area):
            warnings.append(f"Light '{name}': zero-size area light, skipped")
            return None
        spread = float(getattr(light, "spread", math.pi))
        if spread < math.pi - 1e-4:
            # Half the spread; Cycles' 0 (a collimated beam) is not modelled.
            if spread < _MIN_SPREAD:
                warnings.append(f"Light '{name}': spread {math.degrees(spread):.2f}° is rendered with "
                                f"{math.degrees(_MIN_SPREAD):.1f}° (a collimated beam is not modelled)")
                spread = _MIN_SPREAD
            row[14], row[15] = 0.5 * spread, 1.0
        row[0] = K.LIGHT_ELLIPSE if ellipse else K.LIGHT_RECT
        row[1:4] = power / (math.pi * (area if normalize else 1.0))
        row[4:7], row[7:10], row[10:13] = pos, u, v
        return row
    warnings.append(f"Light '{name}': {light.type.lower()} lights are not supported yet, skipped")
    return None


# The kinds of ray a light can hide from (Object > Visibility > Ray
# Visibility), as the core's VIS_* bits; a light casts no shadow to hide.
_LIGHT_RAYS = mesh.VIS_CAMERA | mesh.VIS_DIFFUSE | mesh.VIS_GLOSSY | mesh.VIS_TRANSMISSION


def light_instance(inst):
    """What export_lights needs of one light instance of
    depsgraph.object_instances, copied: the instance is only valid while the
    walk is on it. Its ray visibility is its object's within its instancer's."""
    hidden = _LIGHT_RAYS & ~mesh.instance_flags(inst, None)
    # Last: what its light linking needs, (object, receiver and blocker
    # collections), and its Light Group.
    link = (inst.object.original.name_full, *light_linking.object_collections(inst.object), instance_lightgroup(inst))
    return inst.object.data, inst.matrix_world.copy(), inst.object.name, hidden, link


def lightgroup(id_data):
    """An object's or world's Light Group name (Object > Shading > Light
    Group, World > Settings > Light Group), "" for none."""
    # The original's: a change of the name alone does not re-evaluate the object.
    return getattr(getattr(id_data, "original", id_data), "lightgroup", "") if id_data is not None else ""


def instance_lightgroup(inst):
    """An instance's Light Group: its object's, else its instancer's (Cycles' sync_object)."""
    group = lightgroup(inst.object)
    if not group and inst.is_instance and inst.parent is not None:
        group = lightgroup(inst.parent)
    return group


def layer_lightgroups(view_layer):
    """The names of the view layer's light groups, in order: each a pass
    Combined_<name> (Cycles' list_render_passes)."""
    return [g.name for g in getattr(view_layer, "lightgroups", ())] if view_layer is not None else []


def export_lights(instances, warnings, names=None, portals=None, groups=None):
    """instances: light_instance() of every light in the depsgraph, gathered
    by the one walk of depsgraph.object_instances the geometry makes.
    names, a list, receives each row's object (for its light linking);
    portals, a list, the rows of Cycles light portals (else they are
    skipped with a warning); groups, a list, each row's Light Group name."""
    COUNTS["lights",] += 1
    rows = []
    for data, matrix, name, hidden, link in instances:
        if data.type == 'AREA' and getattr(getattr(data, "cycles", None), "is_portal", False):
            # A portal only guides the sampling of the world; it emits nothing.
            row = None if portals is None else light_row(data, matrix, warnings, name)
            if row is None:
                warnings.append(f"Light '{name}': a Cycles light portal, skipped (the world is sampled without it)")
            else:
                row[1:4], row[14:17] = 1.0, 0.0  # no colour, spread or flags of its own
                portals.append(row)
            continue
        if getattr(data, "use_nodes", False) and getattr(data, "node_tree", None) is not None:
            warnings.append(f"Light '{name}': its node tree is not read yet (its colour and power are used)")
        row = light_row(data, matrix, warnings, name)
        if row is None:
            continue
        row[16] = hidden | (0 if getattr(data, "use_shadow", True) else K.LIGHT_NO_SHADOW)
        if not np.all(np.isfinite(row)):
            warnings.append(f"Light '{name}': non-finite transform or strength, skipped")
            continue
        rows.append(row)
        if names is not None:
            names.append(link[0])
        if groups is not None:
            groups.append(link[3] if len(link) > 3 else "")
    return np.array(rows, np.float32).reshape(-1, K.LIGHT_FLOATS)
