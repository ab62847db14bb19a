"""Triangles of every visible object, modifiers applied, instances expanded,
read with foreach_get into numpy and moved to world space."""

from dataclasses import dataclass

import numpy as np

GEOMETRY_TYPES = {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META'}


@dataclass
class Geometry:
    vertices: np.ndarray      # (V, 3) float32, world space
    triangles: np.ndarray     # (T, 3) int32
    tri_material: np.ndarray  # (T,) int32, index into the material registry
    normals: "np.ndarray | None"  # (T, 9) float32 corner normals, only if any face is smooth
    uvs: "np.ndarray | None" = None  # (T, 6) float32, only if a material samples a texture
    caustic_targets: "np.ndarray | None" = None  # (K, 4) bounding spheres of refractive objects


@dataclass
class _LocalMesh:
    co: np.ndarray            # (V, 3) float32, object space
    tris: np.ndarray          # (T, 3) int32
    slot: np.ndarray          # (T,) int32 material slot
    corner_normals: "np.ndarray | None"  # (T, 9) or None if every face is flat
    uvs: "np.ndarray | None"  # (T, 6) from the active UV map, if asked for
    has_uv_map: bool


def _face_values(me, name, data_type, dtype, default):
    """A face attribute as an array (what polygons' material_index and
    use_smooth = not sharp_face read), its default where the mesh has none."""
    attr = me.attributes.get(name)
    n = len(me.polygons)
    if attr is None or attr.domain != 'FACE' or attr.data_type != data_type:
        return np.full(n, default, dtype)
    out = np.empty(n, dtype)
    attr.data.foreach_get("value", out)
    return out


def _corner_verts(me):
    """Each corner's vertex: the mesh's ".corner_vert" attribute read in bulk
    (loops' vertex_index, item by item, is 70x slower), if it has one."""
    out = np.empty(len(me.loops), np.int32)
    attr = me.attributes.get(".corner_vert")
    if attr is not None and attr.domain == 'CORNER' and attr.data_type == 'INT':
        attr.data.foreach_get("value", out)
    else:
        me.loops.foreach_get("vertex_index", out)
    return out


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
        # Per-triangle values through the triangles' corners and faces: the
        # face and corner attributes read in bulk, where the loop triangles'
        # own properties (vertices, material_index, use_smooth, split_normals)
        # go item by item: 0.55 of 0.6 s CPU for a million smooth triangles.
        loops = np.empty(nt * 3, np.int32)
        me.loop_triangles.foreach_get("loops", loops)
        tris = _corner_verts(me)[loops]
        tri_face = np.empty(nt, np.int32)
        me.loop_triangle_polygons.foreach_get("value", tri_face)
        slot = _face_values(me, "material_index", 'INT', np.int32, 0)[tri_face]
        smooth = ~_face_values(me, "sharp_face", 'BOOLEAN', bool, False)[tri_face]
        normals = None
        if smooth.any():
            corner_normals = np.empty(len(me.loops) * 3, np.float32)
            me.corner_normals.foreach_get("vector", corner_normals)
            normals = corner_normals.reshape(-1, 3)[loops].reshape(nt, 9)
        uvs, layer = None, me.uv_layers.active
        if want_uvs and layer is not None:
            loop_uv = np.empty(len(me.loops) * 2, np.float32)
            layer.uv.foreach_get("vector", loop_uv)
            uvs = loop_uv.reshape(-1, 2)[loops].reshape(nt, 6)
        return _LocalMesh(co.reshape(nv, 3), tris.reshape(nt, 3), slot, normals, uvs, layer is not None)
    finally:
        obj.to_mesh_clear()


def export_geometry(depsgraph, registry, warnings):
    """World-space triangle soup of every visible object instance."""
    cache = {}
    verts, tris, mats, norms, uvs = [], [], [], [], []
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
                    np.array(targets, np.float32).reshape(-1, 4) if targets else None)
