"""Triangles of every visible object, modifiers applied, instances expanded,
read with foreach_get into numpy and moved to world space."""

from dataclasses import dataclass, field

import numpy as np

from .counts import COUNTS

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


def _read_mesh(obj, want_uvs):
    """Triangulated object-space arrays of an evaluated object, or None."""
    COUNTS["mesh", obj.original.name_full] += 1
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


@dataclass
class Piece:
    """One object instance's triangles in world space, ready to concatenate."""
    vertices: np.ndarray          # (V, 3) float32
    triangles: np.ndarray         # (T, 3) int32, indices into this piece's vertices
    tri_material: np.ndarray      # (T,) int32
    normals: "np.ndarray | None"  # (T, 9) float32, None if every face is flat
    uvs: "np.ndarray | None"
    caustic_target: "tuple | None"  # bounding sphere if the instance is refractive


@dataclass
class Problems:
    """Names for the export's warnings, gathered over every instance."""
    empty_objects: list = field(default_factory=list)
    no_material: list = field(default_factory=list)
    no_uv_map: list = field(default_factory=list)

    def warn(self, warnings):
        if self.empty_objects:
            warnings.append("Objects without faces, skipped: " + ", ".join(sorted(self.empty_objects)))
        if self.no_material:
            warnings.append("Objects without a material, rendered as default grey: "
                            + ", ".join(sorted(self.no_material)))
        if self.no_uv_map:
            warnings.append("Objects with an image texture but no UV map, textured at (0, 0): "
                            + ", ".join(sorted(self.no_uv_map)))


def _note(names, name):
    if name not in names:
        names.append(name)


def mesh_key(obj, registry):
    """(key of the object's local mesh, slot -> material index map, want_uvs)."""
    slots = [s.material for s in obj.material_slots]
    # Slots past the object's material list (or empty slots) use the default surface.
    slot_map = np.array([registry.index(mat) for mat in slots] + [0], np.int32)
    want_uvs = any(registry.is_textured(int(i)) for i in slot_map)
    key = (obj.original.name_full, obj.data.name_full if obj.data else "", want_uvs)
    return key, slot_map, want_uvs


def instance_piece(obj, matrix, registry, local, problems):
    """The world-space Piece of one instance of `obj` (its local mesh
    `local`, from _read_mesh), or None if it has no faces."""
    key, slot_map, want_uvs = mesh_key(obj, registry)
    if len(slot_map) == 1 or all(s.material is None for s in obj.material_slots):
        _note(problems.no_material, obj.name)
    if local is None or len(local.tris) == 0:
        _note(problems.empty_objects, obj.name)
        return None
    COUNTS["instance", obj.original.name_full] += 1
    m = np.array(matrix, np.float64)
    co = (local.co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
    slot = np.minimum(local.slot, len(slot_map) - 1)
    if want_uvs and not local.has_uv_map:
        _note(problems.no_uv_map, obj.name)
    target = None
    if any(registry.is_refractive(int(i)) for i in slot_map[np.unique(slot)]):
        finite = co[np.all(np.isfinite(co), axis=1)]
        if len(finite):
            lo, hi = finite.min(axis=0), finite.max(axis=0)
            centre = (lo + hi) / 2
            target = (*centre, float(np.linalg.norm(finite - centre, axis=1).max()))
    normals = None
    if local.corner_normals is not None:
        # Normals transform by the inverse transpose of the linear part.
        try:
            nm = np.linalg.inv(m[:3, :3]).T
        except np.linalg.LinAlgError:
            nm = np.eye(3)
        n = local.corner_normals.reshape(-1, 3).astype(np.float64) @ nm.T
        normals = n.astype(np.float32).reshape(-1, 9)
    return Piece(co, local.tris, slot_map[slot], normals, local.uvs, target)


def export_geometry(depsgraph, registry, warnings):
    """World-space triangle soup of every visible object instance."""
    cache = {}
    pieces = []
    problems = Problems()
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type not in GEOMETRY_TYPES:
            continue
        key, _, want_uvs = mesh_key(obj, registry)
        if key not in cache:
            cache[key] = _read_mesh(obj, want_uvs)
        pieces.append(instance_piece(obj, inst.matrix_world, registry, cache[key], problems))
    problems.warn(warnings)
    return assemble(pieces)


def assemble(pieces):
    """One Geometry of the pieces (None entries skipped), in their order."""
    pieces = [p for p in pieces if p is not None]
    if not pieces:
        return Geometry(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                        np.zeros(0, np.int32), None)
    verts, tris, offset = [], [], 0
    for p in pieces:
        verts.append(p.vertices)
        tris.append(p.triangles + offset)
        offset += len(p.vertices)
    normals = None
    if any(p.normals is not None for p in pieces):
        # Flat triangles in a scene with smooth ones carry their face normal.
        filled = []
        for p in pieces:
            n = p.normals
            if n is None:
                v, t = p.vertices, p.triangles
                fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
                n = np.tile(fn, (1, 3)).astype(np.float32)
            filled.append(n)
        normals = np.ascontiguousarray(np.concatenate(filled), np.float32)
    uv = None
    if any(p.uvs is not None for p in pieces):
        uv = np.ascontiguousarray(np.concatenate(
            [p.uvs if p.uvs is not None else np.zeros((len(p.triangles), 6), np.float32) for p in pieces]),
            np.float32)
    targets = [p.caustic_target for p in pieces if p.caustic_target is not None]
    return Geometry(np.ascontiguousarray(np.concatenate(verts)), np.ascontiguousarray(np.concatenate(tris)),
                    np.ascontiguousarray(np.concatenate([p.tri_material for p in pieces])), normals, uv,
                    np.array(targets, np.float32).reshape(-1, 4) if targets else None)
