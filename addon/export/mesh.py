"""Triangles of every visible object, modifiers applied, instances expanded,
read with foreach_get into numpy and moved to world space."""

from dataclasses import dataclass

import numpy as np

GEOMETRY_TYPES = {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META'}

# Ray visibility bits and the holdout bit of a triangle (core/scene.h).
VIS_CAMERA, VIS_DIFFUSE, VIS_GLOSSY, VIS_TRANSMISSION, VIS_SHADOW = 1, 2, 4, 8, 16
VIS_ALL = 31
TRI_HOLDOUT = 32
_VISIBILITY = (("visible_camera", VIS_CAMERA), ("visible_diffuse", VIS_DIFFUSE), ("visible_glossy", VIS_GLOSSY),
               ("visible_transmission", VIS_TRANSMISSION), ("visible_shadow", VIS_SHADOW))


def object_flags(obj, view_layer):
    """An object's ray visibility bits, and TRI_HOLDOUT if it is a holdout
    (its own Holdout setting or a holdout collection in the view layer)."""
    flags = 0
    for name, bit in _VISIBILITY:
        if getattr(obj, name, True):
            flags |= bit
    original = getattr(obj, "original", obj)
    try:
        holdout = original.holdout_get(view_layer=view_layer) if view_layer is not None else original.is_holdout
    except (TypeError, RuntimeError):
        holdout = getattr(original, "is_holdout", False)
    return flags | (TRI_HOLDOUT if holdout else 0)


def instance_flags(inst, view_layer):
    """As Cycles syncs an instance: its object's visibility within its
    instancer's, a holdout if either is one."""
    flags = object_flags(inst.object, view_layer)
    if inst.is_instance and inst.parent is not None:
        parent = object_flags(inst.parent, view_layer)
        flags = (flags & parent & VIS_ALL) | ((flags | parent) & TRI_HOLDOUT)
    return flags


@dataclass
class Geometry:
    vertices: np.ndarray      # (V, 3) float32, world space
    triangles: np.ndarray     # (T, 3) int32
    tri_material: np.ndarray  # (T,) int32, index into the material registry
    normals: "np.ndarray | None"  # (T, 9) float32 corner normals, only if any face is smooth
    uvs: "np.ndarray | None" = None  # (T, 6) float32, only if a material samples a texture
    caustic_targets: "np.ndarray | None" = None  # (K, 4) bounding spheres of refractive objects
    tri_flags: "np.ndarray | None" = None  # (T,) uint8 ray visibility and holdout, only if any object
    #                                        hides from some rays or holds out


@dataclass
class _LocalMesh:
    co: np.ndarray            # (V, 3) float32, object space
    tris: np.ndarray          # (T, 3) int32
    slot: np.ndarray          # (T,) int32 material slot
    corner_normals: "np.ndarray | None"  # (T, 9) or None if every face is flat
    uvs: "np.ndarray | None"  # (T, 6) from the active UV map, if asked for
    has_uv_map: bool


def _read_mesh(obj, want_uvs):
    """Triangulated object-space arrays of an evaluated object, or None."""
    try:
        me = obj.to_mesh()
    except RuntimeError:
        return None
    if me is None:
        return None
    try:
        me.calc_loop_triangles()
        nv, nt = len(me.vertices), len(me.loop_triangles)
        if nt == 0:
            return _LocalMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                              np.zeros(0, np.int32), None, None, False)
        co = np.empty(nv * 3, np.float32)
        me.vertices.foreach_get("co", co)
        tris = np.empty(nt * 3, np.int32)
        me.loop_triangles.foreach_get("vertices", tris)
        slot = np.empty(nt, np.int32)
        me.loop_triangles.foreach_get("material_index", slot)
        smooth = np.empty(nt, bool)
        me.loop_triangles.foreach_get("use_smooth", smooth)
        normals = None
        if smooth.any():
            normals = np.empty(nt * 9, np.float32)
            me.loop_triangles.foreach_get("split_normals", normals)
            normals = normals.reshape(nt, 9)
        uvs, layer = None, me.uv_layers.active
        if want_uvs and layer is not None:
            loop_uv = np.empty(len(me.loops) * 2, np.float32)
            layer.uv.foreach_get("vector", loop_uv)
            loops = np.empty(nt * 3, np.int32)
            me.loop_triangles.foreach_get("loops", loops)
            uvs = loop_uv.reshape(-1, 2)[loops].reshape(nt, 6)
        return _LocalMesh(co.reshape(nv, 3), tris.reshape(nt, 3), slot, normals, uvs, layer is not None)
    finally:
        obj.to_mesh_clear()


def export_geometry(depsgraph, registry, warnings):
    """World-space triangle soup of every visible object instance."""
    cache = {}
    verts, tris, mats, norms, uvs, flags = [], [], [], [], [], []
    view_layer = getattr(depsgraph, "view_layer", None)
    any_flags = False
    targets = []
    offset = 0
    any_smooth = any_uv = False
    empty_objects, no_material, no_uv_map = [], [], []
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type not in GEOMETRY_TYPES:
            continue
        slots = [s.material for s in obj.material_slots]
        # Slots past the object's material list (or empty slots) use the default surface.
        slot_map = np.array([registry.index(mat) for mat in slots] + [0], np.int32)
        if not slots or all(mat is None for mat in slots):
            if obj.name not in no_material:
                no_material.append(obj.name)
        want_uvs = any(registry.is_textured(int(i)) for i in slot_map)
        key = (obj.original.name_full, obj.data.name_full if obj.data else "", want_uvs)
        if key not in cache:
            cache[key] = _read_mesh(obj, want_uvs)
        local = cache[key]
        if local is None or len(local.tris) == 0:
            if obj.name not in empty_objects:
                empty_objects.append(obj.name)
            continue
        m = np.array(inst.matrix_world, np.float64)
        co = (local.co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
        slot = np.minimum(local.slot, len(slots))
        if want_uvs and not local.has_uv_map and obj.name not in no_uv_map:
            no_uv_map.append(obj.name)
        uvs.append(local.uvs)
        any_uv |= local.uvs is not None
        if any(registry.is_refractive(int(i)) for i in slot_map[np.unique(slot)]):
            finite = co[np.all(np.isfinite(co), axis=1)]
            if len(finite):
                lo, hi = finite.min(axis=0), finite.max(axis=0)
                centre = (lo + hi) / 2
                targets.append((*centre, float(np.linalg.norm(finite - centre, axis=1).max())))
        verts.append(co)
        tris.append(local.tris + offset)
        mats.append(slot_map[slot])
        inst_flags = instance_flags(inst, view_layer)
        holdout_slots = np.array([registry.is_holdout(m) for m in slots] + [False], bool)
        tri_flags = np.where(holdout_slots[slot], inst_flags | TRI_HOLDOUT, inst_flags).astype(np.uint8)
        any_flags |= bool(np.any(tri_flags != VIS_ALL))
        flags.append(tri_flags)
        offset += len(co)
        if local.corner_normals is not None:
            any_smooth = True
            # Normals transform by the inverse transpose of the linear part.
            try:
                nm = np.linalg.inv(m[:3, :3]).T
            except np.linalg.LinAlgError:
                nm = np.eye(3)
            n = local.corner_normals.reshape(-1, 3).astype(np.float64) @ nm.T
            norms.append(n.astype(np.float32).reshape(-1, 9))
        else:
            norms.append(None)
    if empty_objects:
        warnings.append("Objects without faces, skipped: " + ", ".join(sorted(empty_objects)))
    if no_material:
        warnings.append("Objects without a material, rendered as default grey: "
                        + ", ".join(sorted(no_material)))
    if no_uv_map:
        warnings.append("Objects with an image texture but no UV map, textured at (0, 0): "
                        + ", ".join(sorted(no_uv_map)))
    if not verts:
        return Geometry(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                        np.zeros(0, np.int32), None)
    normals = None
    if any_smooth:
        # Flat triangles in a scene with smooth ones carry their face normal.
        filled = []
        base = 0
        for v, t, n in zip(verts, tris, norms):
            if n is None:
                lt = t - base
                fn = np.cross(v[lt[:, 1]] - v[lt[:, 0]], v[lt[:, 2]] - v[lt[:, 0]])
                n = np.tile(fn, (1, 3)).astype(np.float32)
            filled.append(n)
            base += len(v)
        normals = np.ascontiguousarray(np.concatenate(filled), np.float32)
    uv = None
    if any_uv:
        uv = np.ascontiguousarray(np.concatenate(
            [u if u is not None else np.zeros((len(t), 6), np.float32) for u, t in zip(uvs, tris)]), np.float32)
    return Geometry(np.ascontiguousarray(np.concatenate(verts)), np.ascontiguousarray(np.concatenate(tris)),
                    np.ascontiguousarray(np.concatenate(mats)), normals, uv,
                    np.array(targets, np.float32).reshape(-1, 4) if targets else None,
                    np.ascontiguousarray(np.concatenate(flags)) if any_flags else None)
