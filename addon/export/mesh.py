"""Triangles of every visible object, modifiers applied, instances expanded,
read with foreach_get into numpy. A mesh used by one instance is moved to
world space (the fast path: a scene without instancing is exported as it
always was); a mesh several instances share is exported once, in object
space, with their transforms, and the core gives it its own BVH under a
top-level one, as Cycles does."""

from dataclasses import dataclass, field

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
    # Shared meshes: (vertices, triangles, tri_material, normals | None, uvs | None),
    # object space, and their instances: mesh index (I,) and object-to-world 3x4 (I, 12).
    meshes: list = field(default_factory=list)
    instance_mesh: "np.ndarray | None" = None
    instance_transforms: "np.ndarray | None" = None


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


def _geometry_key(obj):
    """What identifies an instance's evaluated geometry. A mesh object's
    evaluated data is its final mesh (modifiers and geometry nodes applied),
    one ID for every instance of it, whether of a collection, of geometry
    nodes or of particles, and another for a linked duplicate whose modifiers
    differ; session_uid tells those apart where names do not (geometry-nodes
    meshes are all called "Mesh"). Other types (curves, text, metaballs)
    evaluate into a mesh their data does not name, so they are keyed by
    their object as well (Cycles' BKE_object_is_modified rule, simplified)."""
    data_uid = obj.data.session_uid if obj.data is not None else 0
    if obj.type == 'MESH':
        return ('MESH', data_uid)
    return (obj.type, obj.original.session_uid, data_uid)


@dataclass
class _Group:
    """Instances sharing one evaluated mesh and one material mapping."""
    name: str
    local: "_LocalMesh | None"
    slot_map: np.ndarray
    slot: "np.ndarray | None" = None
    count: int = 0
    emissive: bool = False
    refractive: bool = False
    holdout_slots: "np.ndarray | None" = None


def export_geometry(depsgraph, registry, warnings, instancing=True):
    """World-space triangle soup of every instance of a mesh used once (or
    emitting light), and the meshes several instances share, with their
    instances. instancing=False flattens every instance (the reference the
    tests compare instancing against)."""
    cache, groups, entries = {}, {}, []
    view_layer = getattr(depsgraph, "view_layer", None)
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
        geometry = _geometry_key(obj)
        # Object-linked material slots can differ between objects sharing one
        # mesh: such instances form groups of their own, no per-instance materials needed.
        key = (geometry, tuple(slot_map.tolist()), want_uvs)
        group = groups.get(key)
        if group is None:
            if (geometry, want_uvs) not in cache:
                cache[(geometry, want_uvs)] = _read_mesh(obj, want_uvs)
            local = cache[(geometry, want_uvs)]
            group = groups[key] = _Group(obj.name, local, slot_map)
            group.holdout_slots = np.array([registry.is_holdout(m) for m in slots] + [False], bool)
            if local is not None and len(local.tris):
                group.slot = np.minimum(local.slot, len(slots))
                used = slot_map[np.unique(group.slot)]
                group.emissive = any(registry.is_emissive(int(i)) for i in used)
                group.refractive = any(registry.is_refractive(int(i)) for i in used)
        local = group.local
        if local is None or len(local.tris) == 0:
            if obj.name not in empty_objects:
                empty_objects.append(obj.name)
            continue
        if want_uvs and not local.has_uv_map and obj.name not in no_uv_map:
            no_uv_map.append(obj.name)
        group.count += 1
        entries.append((group, np.array(inst.matrix_world, np.float64), instance_flags(inst, view_layer)))
    if empty_objects:
        warnings.append("Objects without faces, skipped: " + ", ".join(sorted(empty_objects)))
    if no_material:
        warnings.append("Objects without a material, rendered as default grey: "
                        + ", ".join(sorted(no_material)))
    if no_uv_map:
        warnings.append("Objects with an image texture but no UV map, textured at (0, 0): "
                        + ", ".join(sorted(no_uv_map)))

    # Emissive meshes stay flattened: each emissive triangle is a light the
    # shadow rays sample (lights.c, LIGHT_TRIANGLE) and must be in world space.
    # So do instances hidden from some rays or holding out: the core keeps
    # those flags per world triangle only.
    def shared(group, inst_flags):
        return (instancing and group.count > 1 and not group.emissive and inst_flags == VIS_ALL
                and not group.holdout_slots.any())

    verts, tris, mats, norms, uvs, flags = [], [], [], [], [], []
    any_flags = False
    targets = []
    mesh_index, meshes, inst_mesh, inst_xfm = {}, [], [], []
    offset = 0
    any_smooth = any_uv = False
    for group, m, inst_flags in entries:
        local = group.local
        if group.refractive:
            co = (local.co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
            finite = co[np.all(np.isfinite(co), axis=1)]
            if len(finite):
                lo, hi = finite.min(axis=0), finite.max(axis=0)
                centre = (lo + hi) / 2
                targets.append((*centre, float(np.linalg.norm(finite - centre, axis=1).max())))
        if shared(group, inst_flags):
            if id(group) not in mesh_index:
                mesh_index[id(group)] = len(meshes)
                meshes.append((local.co, local.tris, np.ascontiguousarray(group.slot_map[group.slot]),
                               local.corner_normals, local.uvs))
            inst_mesh.append(mesh_index[id(group)])
            inst_xfm.append(m[:3, :4].ravel())
            continue
        co = (local.co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
        # A mirroring transform (negative determinant) reverses the winding,
        # and with it the front face the core reads from it: swap two corners
        # so the front stays the mesh's own, as Cycles keeps it (and as an
        # instance's inverse-transpose normal does).
        corners = [0, 2, 1] if np.linalg.det(m[:3, :3]) < 0 else [0, 1, 2]
        uvs.append(local.uvs if local.uvs is None or corners == [0, 1, 2]
                   else np.ascontiguousarray(local.uvs.reshape(-1, 3, 2)[:, corners].reshape(-1, 6)))
        any_uv |= local.uvs is not None
        verts.append(co)
        tris.append(local.tris[:, corners] + offset)
        mats.append(group.slot_map[group.slot])
        tri_flags = np.where(group.holdout_slots[group.slot], inst_flags | TRI_HOLDOUT, inst_flags).astype(np.uint8)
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
            n = local.corner_normals.reshape(-1, 3, 3)[:, corners].reshape(-1, 3).astype(np.float64) @ nm.T
            norms.append(n.astype(np.float32).reshape(-1, 9))
        else:
            norms.append(None)
    instances = {}
    if meshes:
        instances = dict(meshes=meshes, instance_mesh=np.array(inst_mesh, np.int32),
                         instance_transforms=np.ascontiguousarray(inst_xfm, np.float32).reshape(-1, 12))
    caustic_targets = np.array(targets, np.float32).reshape(-1, 4) if targets else None
    if not verts:
        return Geometry(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                        np.zeros(0, np.int32), None, None, caustic_targets, None, **instances)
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
                    np.ascontiguousarray(np.concatenate(mats)), normals, uv, caustic_targets,
                    np.ascontiguousarray(np.concatenate(flags)) if any_flags else None, **instances)
