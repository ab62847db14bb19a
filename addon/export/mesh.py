"""Triangles of every visible object, modifiers applied, instances expanded,
read with foreach_get into numpy. Each instance becomes a Piece (the cache
keeps them between exports, export.ExportCache) and `assemble` joins them:
a mesh used by one instance is moved to world space (the fast path: a
scene without instancing is exported as it always was); a mesh several instances share is exported once, in object
space, with their transforms, and the core gives it its own BVH under a
top-level one, as Cycles does.

Everything positional is relative to an origin the export puts at the
camera, subtracted in float64 before the cast to float32: float32's
precision is finest where the camera looks, however far the scene is from
the world's origin (at 1e5 a world-space float32 is 8 mm coarse)."""

import ctypes
from contextlib import contextmanager
from dataclasses import replace, dataclass, field

import numpy as np

from . import curves
from .counts import COUNTS

GEOMETRY_TYPES = {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META'}

# Ray visibility bits and the holdout bit of a triangle (core/scene.h).
VIS_CAMERA, VIS_DIFFUSE, VIS_GLOSSY, VIS_TRANSMISSION, VIS_SHADOW = 1, 2, 4, 8, 16
VIS_ALL = 31
TRI_HOLDOUT = 32
TRI_CATCHER = 64
_VISIBILITY = (("visible_camera", VIS_CAMERA), ("visible_diffuse", VIS_DIFFUSE), ("visible_glossy", VIS_GLOSSY),
               ("visible_transmission", VIS_TRANSMISSION), ("visible_shadow", VIS_SHADOW))


def object_flags(obj, view_layer):
    """An object's ray visibility bits, TRI_HOLDOUT if it is a holdout
    (its own Holdout setting or a holdout collection in the view layer),
    TRI_CATCHER if it is a Shadow Catcher."""
    flags = 0
    for name, bit in _VISIBILITY:
        if getattr(obj, name, True):
            flags |= bit
    original = getattr(obj, "original", obj)
    try:
        holdout = original.holdout_get(view_layer=view_layer) if view_layer is not None else original.is_holdout
    except (TypeError, RuntimeError):
        holdout = getattr(original, "is_holdout", False)
    catcher = TRI_CATCHER if getattr(obj, "is_shadow_catcher", False) else 0
    return flags | (TRI_HOLDOUT if holdout else 0) | catcher


def instance_flags(inst, view_layer):
    """As Cycles syncs an instance: its object's visibility within its
    instancer's, a holdout (a shadow catcher) if either is one."""
    flags = object_flags(inst.object, view_layer)
    if inst.is_instance and inst.parent is not None:
        parent = object_flags(inst.parent, view_layer)
        flags = (flags & parent & VIS_ALL) | ((flags | parent) & (TRI_HOLDOUT | TRI_CATCHER))
    return flags


@dataclass
class Geometry:
    vertices: np.ndarray      # (V, 3) float32, world space relative to the origin
    triangles: np.ndarray     # (T, 3) int32
    tri_material: np.ndarray  # (T,) int32, index into the material registry
    normals: "np.ndarray | None"  # (T, 9) float32 corner normals, only if any face is smooth;
    #                               with normal_index, (R, 3) rows the corners share
    uvs: "np.ndarray | None" = None  # (T, 6) float32, only if a material samples a texture
    caustic_targets: "np.ndarray | None" = None  # (K, 4) bounding spheres of refractive objects (centre relative)
    tri_flags: "np.ndarray | None" = None  # (T,) uint8 ray visibility and holdout, only if any object
    #                                        hides from some rays or holds out
    # Shared meshes: (vertices, triangles, tri_material, normals | None, uvs | None,
    # tangents | None), object space, and their instances: mesh index (I,) and object-to-world
    # 3x4 (I, 12), the translation relative to the origin.
    meshes: list = field(default_factory=list)
    instance_mesh: "np.ndarray | None" = None
    instance_transforms: "np.ndarray | None" = None
    tri_links: "np.ndarray | None" = None  # (T, 3) uint8 light linking sets, only if any object is linked
    tangents: "np.ndarray | None" = None  # (T, 12) per corner tangent and bitangent sign, only if a
    #                                       material's program reads them (a tangent-space Normal Map)
    object_transforms: "np.ndarray | None" = None  # (K, 9) each flattened object's 3x3 object to world,
    tri_transform: "np.ndarray | None" = None  # and (T,) each triangle's, only if a program reads object space
    instance_motion_steps: "np.ndarray | None" = None  # (I,) int32 steps of each instance, 0 if still
    instance_motion: "np.ndarray | None" = None  # (sum of steps * 12,) float32 3x4 rows, as instance_transforms
    object_coords: "np.ndarray | None" = None  # (K + I, 32) per flattened object then instance: _object_coords
    colors: "np.ndarray | None" = None  # (T, 12) per corner RGBA of the attribute a program reads, if any
    generated: "np.ndarray | None" = None  # (T, 12) float32 per triangle generated_maps, NaN rows where none
    normal_index: "np.ndarray | None" = None  # (T, 3) int32 each corner's row of normals (or the triangles)
    # The pieces in the order their triangles and instances were laid out,
    # for arrays made per piece after the fact (ids.Identities.arrays).
    flat_pieces: list = field(default_factory=list)
    curve_problems: list = field(default_factory=list)  # pieces whose hair loses flags, holdout, links or emission
    instance_pieces: list = field(default_factory=list)


@dataclass
class _LocalMesh:
    co: np.ndarray            # (V, 3) float32, object space
    tris: np.ndarray          # (T, 3) int32
    slot: np.ndarray          # (T,) int32 material slot
    # Its normals, None if every face is flat: the distinct ones (N, 3)
    # float32 (a vertex's or a corner's), and each triangle corner's row of
    # them, normal_index (T, 3) (None: the rows are the corners, N = 3 T).
    normal_rows: "np.ndarray | None"
    uvs: "np.ndarray | None"  # (T, 6) from the active UV map, if asked for
    has_uv_map: bool
    tangents: "np.ndarray | None" = None  # (T, 12) of MeshWants.tangent_map, if asked for and found
    tangent_problem: "str | None" = None  # why the asked-for tangents are missing
    colors: "np.ndarray | None" = None  # (T, 12) RGBA per corner of MeshWants.attributes, if asked for
    attribute_problem: "str | None" = None  # which asked-for attributes the mesh does not have
    generated: "np.ndarray | None" = None  # (T, 12) generated_maps of a deformed mesh, if asked for and made
    generated_problem: "str | None" = None  # why a deformed mesh's undeformed coordinates are not read
    strands: "curves.Strands | None" = None  # its hair (Curves object, particle hair) for the curve primitive
    normal_index: "np.ndarray | None" = None
    _corner_normals: "np.ndarray | None" = field(default=None, repr=False, compare=False)

    @property
    def corner_normals(self):
        """(T, 9) float32 normals of each triangle's corners, or None if every face is flat."""
        if self.normal_rows is None:
            return None
        if self._corner_normals is None:
            rows = self.normal_rows.reshape(-1, 3)
            self._corner_normals = np.ascontiguousarray(
                (rows[self.normal_index] if self.normal_index is not None else rows).reshape(-1, 9))
        return self._corner_normals


@dataclass(frozen=True)
class MeshWants:
    """What of a mesh its materials read besides its geometry: UVs (its
    truth value, as the flag it replaces) and the tangents of one UV map
    ('' the render-active one, None none)."""
    uvs: bool
    tangent_map: "str | None" = None
    other_maps: tuple = ()  # further UV maps named for tangents, not read
    attributes: tuple = ()  # per material slot, the attribute its program reads ('' the default colour), or None
    # Per slot (as the slot map), the axis of an anisotropic material's
    # radial tangent ('' none): those triangles' tangents are radial instead.
    radial: tuple = ()
    generated: bool = field(default=False, compare=False)  # a program reads Generated: not the mesh's business
    # Strands (Curves objects, particle hair) are read (View Layer > Filter >
    # Curves), and the depsgraph's mode, which decides particle hair's Steps.
    hair: bool = True
    render: bool = True
    surface: bool = True  # the object's own faces (off: an emitter hidden under its hair, show_self)
    orco: bool = False  # a program reads Generated of a mesh deformed by modifiers or shape keys

    def __bool__(self):
        return self.uvs


def _tangents(me, loops, layer, name, normals):
    """(T, 12) per triangle corner (tangent, bitangent sign) of UV map
    `name` ('' the render-active `layer`): Blender's MikkTSpace tangents, as
    Cycles reads them (Mesh.calc_tangents), or (None, why)."""
    uv_name = name or (layer.name if layer is not None else None)
    if uv_name is None or uv_name not in me.uv_layers:
        return None, (f"no UV map '{name}'" if name else "no UV map") + ": its normal unmapped"
    n = len(me.loops)
    try:
        me.calc_tangents(uvmap=uv_name)
    except RuntimeError:
        return _face_tangents(me, loops, uv_name, normals), None
    t = np.empty(n * 3, np.float32)
    sign = np.empty(n, np.float32)
    me.loops.foreach_get("tangent", t)
    me.loops.foreach_get("bitangent_sign", sign)
    out = np.concatenate([t.reshape(-1, 3)[loops], sign[loops, None]], axis=1)
    return np.ascontiguousarray(out.reshape(-1, 12), np.float32), None


def _face_tangents(me, loops, uv_name, normals):
    """Per-triangle tangents where calc_tangents refuses (a mesh with
    n-gons): each triangle's dP/du made orthogonal to the corner's normal,
    the sign that of dP/dv against cross(N, T), as MikkTSpace gives them on
    a flat, linearly mapped face (it would also average them over faces)."""
    co = _positions(me)
    uv = np.empty(len(me.loops) * 2, np.float32)
    me.uv_layers[uv_name].uv.foreach_get("vector", uv)
    p = co.reshape(-1, 3)[_corner_verts(me)[loops]].reshape(-1, 3, 3).astype(np.float64)
    w = uv.reshape(-1, 2)[loops].reshape(-1, 3, 2).astype(np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = w[:, 1] - w[:, 0], w[:, 2] - w[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=det != 0)[:, None]
    dpdu = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    dpdv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    nrm = normals.reshape(-1, 3, 3) if normals is not None else np.repeat(np.cross(e1, e2)[:, None], 3, axis=1)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=2, keepdims=True), 1e-30)
    t = dpdu[:, None] - nrm * np.sum(nrm * dpdu[:, None], axis=2, keepdims=True)
    t /= np.maximum(np.linalg.norm(t, axis=2, keepdims=True), 1e-30)
    sign = np.where(np.sum(np.cross(nrm, t) * dpdv[:, None], axis=2) < 0, -1.0, 1.0)
    return np.ascontiguousarray(np.concatenate([t, sign[..., None]], axis=2).reshape(-1, 12), np.float32)


def _radial_tangents(obj, co, tris, slot, radial, tangents):
    """`tangents` (or zeros) with the triangles of slots that name an axis
    in `radial` given Cycles' radial tangent about it (the Tangent node's
    Radial, and an unlinked Tangent's default about Z; kernel/svm/
    tex_coord.h): with g the Generated coordinates, (0, -(g_z - 0.5),
    g_y - 0.5) about X, (-(g_z - 0.5), 0, g_x - 0.5) about Y, (-(g_y - 0.5),
    g_x - 0.5, 0) about Z, taken as an object-space vector. Linear in the
    position, so the corners' values interpolate to it exactly."""
    axes = np.asarray(radial)[np.minimum(slot, len(radial) - 1)]
    if not np.any(axes != ''):
        return tangents
    out = tangents if tangents is not None else np.zeros((len(tris), 12), np.float32)
    scale, offset = texture_space(obj, _Points(co))
    g = co[tris].astype(np.float64) * scale + offset - 0.5  # (T, 3 corners, 3)
    zero = np.zeros(g.shape[:2])
    per_axis = {'X': (zero, -g[..., 2], g[..., 1]), 'Y': (-g[..., 2], zero, g[..., 0]),
                'Z': (-g[..., 1], g[..., 0], zero)}
    for axis, (tx, ty, tz) in per_axis.items():
        m = axes == axis
        if np.any(m):
            t = np.stack([tx[m], ty[m], tz[m], np.ones_like(tx[m])], axis=-1)
            out[m] = t.reshape(-1, 12).astype(np.float32)
    return out


@dataclass
class _Points:
    co: np.ndarray  # what texture_space reads of a mesh without a texture space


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


def _array_rows(collection, prop, n, width, dtype):
    """(n * width,) copy of a collection whose n items are rows of `width`
    `dtype` values laid out as one array (a mesh's loop triangles, vertex
    and corner normals: RNA iterates them as a C array, item i at the
    first's address + i * row size), read at once from the memory the
    items point to; None where the items' addresses say they are not such
    an array, or where the first, middle and last rows differ from RNA's
    `prop` of those items (then the caller reads them with foreach_get,
    which goes item by item through RNA for these collections, 50-100x
    slower)."""
    dtype = np.dtype(dtype)
    row = dtype.itemsize * width
    if n == 0:
        return np.empty(0, dtype)
    probes = sorted({0, n // 2, n - 1})
    try:
        first = collection[0].as_pointer()
        if first == 0 or any(collection[i].as_pointer() != first + i * row for i in probes[1:]):
            return None
        out = np.frombuffer((ctypes.c_char * (n * row)).from_address(first), dtype).copy()
        rows = out.reshape(n, width)
        if any(not np.array_equal(rows[i], np.asarray(getattr(collection[i], prop), dtype)) for i in probes):
            return None
    except (AttributeError, IndexError, TypeError, ValueError):
        return None
    return out


def _read_rows(collection, prop, n, width, dtype):
    """foreach_get of `prop` (width values an item) into a new (n * width,)
    array, read as one array where the items are one (_array_rows)."""
    out = _array_rows(collection, prop, n, width, dtype)
    if out is None:
        out = np.empty(n * width, dtype)
        collection.foreach_get(prop, out)
    return out


def _positions(me):
    """The vertices' positions (n * 3,), float32, through the "position"
    attribute (read in bulk; vertices' co goes through RNA item by item)."""
    n = len(me.vertices)
    out = np.empty(n * 3, np.float32)
    attr = me.attributes.get("position")
    if attr is not None and attr.domain == 'POINT' and attr.data_type == 'FLOAT_VECTOR' and len(attr.data) == n:
        attr.data.foreach_get("vector", out)
    else:
        me.vertices.foreach_get("co", out)
    return out


def _corner_verts(me):
    """Each corner's vertex: the mesh's ".corner_vert" attribute read in bulk
    (loops' vertex_index goes item by item), if it has one."""
    out = np.empty(len(me.loops), np.int32)
    attr = me.attributes.get(".corner_vert")
    if attr is not None and attr.domain == 'CORNER' and attr.data_type == 'INT':
        attr.data.foreach_get("value", out)
    else:
        me.loops.foreach_get("vertex_index", out)
    return out


def _attribute_rgba(me, name, loops, tri_face):
    """(T * 3, 4) float32 per triangle corner of attribute `name` ('' the
    mesh's default colour attribute, as Cycles' Color Attribute node with
    no name reads), as Cycles' Attribute node reads it: a colour's RGBA
    (byte colours in linear, as Cycles decodes them before interpolating),
    a vector's (x, y, z, 1), a float's (v, v, v, 1); or None if the mesh has
    none of that name, domain and type."""
    if not name:
        colors = getattr(me, "color_attributes", None)
        name = getattr(colors, "default_color_name", "") if colors is not None else ""
        if not name and colors is not None and 0 <= colors.render_color_index < len(colors):
            name = colors[colors.render_color_index].name
    attr = me.attributes.get(name) if name else None
    if attr is None or attr.domain not in ('POINT', 'CORNER', 'FACE'):
        return None
    kinds = {'FLOAT_COLOR': ("color", 4), 'BYTE_COLOR': ("color", 4), 'FLOAT_VECTOR': ("vector", 3),
             'FLOAT2': ("vector", 2), 'FLOAT': ("value", 1)}
    if attr.data_type not in kinds:
        return None
    prop, width = kinds[attr.data_type]
    raw = np.empty(len(attr.data) * width, np.float32)
    attr.data.foreach_get(prop, raw)
    raw = raw.reshape(-1, width)
    rgba = np.zeros((len(raw), 4), np.float32)
    rgba[:, 3] = 1.0
    if width == 1:
        rgba[:, :3] = raw
    else:
        rgba[:, :width] = raw
    if attr.domain == 'POINT':
        corner = _corner_verts(me)[loops]
    elif attr.domain == 'CORNER':
        corner = loops
    else:
        corner = np.repeat(tri_face, 3)
    return rgba[corner]


def _read_colors(me, loops, tri_face, slot, attributes):
    """(T, 12) per triangle corner RGBA of the attribute its slot's material
    reads (zero where none, or where the mesh lacks it), and the names it
    lacks (None if none)."""
    nt = len(slot)
    out = np.zeros((nt * 3, 4), np.float32)
    slot = np.minimum(slot, len(attributes) - 1)
    missing = []
    for name in sorted({a for a in attributes if a is not None}):
        tris = np.isin(slot, [i for i, a in enumerate(attributes) if a == name])
        rgba = _attribute_rgba(me, name, loops, tri_face)
        if rgba is None:
            missing.append(f"'{name}'" if name else "a colour attribute")
            continue
        rows = np.repeat(tris, 3)
        out[rows] = rgba[rows]
    return out.reshape(nt, 12), (", ".join(missing) if missing else None)


def _read_mesh(obj, want_uvs):
    """Triangulated object-space arrays of an evaluated object, or None; a
    Curves object's strands and a mesh's particle hair as its strands
    (curves.py) unless want_uvs.hair is off."""
    hair = getattr(want_uvs, "hair", True)
    if obj.type == 'CURVES':
        strands = curves.read_curves(obj) if hair else None
        if strands is None:
            return None
        return _LocalMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32), None,
                          None, False, strands=strands)
    if getattr(want_uvs, "surface", True):
        local = _read_surface(obj, want_uvs)
    else:
        local = _LocalMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32),
                           None, None, False)
    if local is not None and hair and curves.hair_systems(obj):
        strands = curves.read_particle_hair(obj, getattr(want_uvs, "render", True))
        if strands is not None:
            local = replace(local, strands=strands)
    return local


@contextmanager
def _triangulated(obj):
    """The evaluated object's temporary mesh with its loop triangles, or
    None where it has none; cleared on leaving."""
    try:
        me = obj.to_mesh()
    except RuntimeError:
        me = None
    if me is None:
        yield None
        return
    try:
        me.calc_loop_triangles()
        yield me
    finally:
        obj.to_mesh_clear()


def _read_surface(obj, want_uvs):
    COUNTS["mesh", obj.original.name_full] += 1
    with _triangulated(obj) as me:
        if me is None:
            return None
        nv, nt = len(me.vertices), len(me.loop_triangles)
        if nt == 0:
            return _LocalMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                              np.zeros(0, np.int32), None, None, False)
        co = _positions(me)
        # Per-triangle values through the triangles' corners and faces: the
        # face and corner attributes read in bulk, where the loop triangles'
        # own properties (vertices, material_index, use_smooth, split_normals)
        # go item by item.
        loops = _read_rows(me.loop_triangles, "loops", nt, 3, np.int32)
        corner_verts = _corner_verts(me)
        tris = corner_verts[loops].reshape(nt, 3)
        tri_face = np.empty(nt, np.int32)
        me.loop_triangle_polygons.foreach_get("value", tri_face)
        slot = _face_values(me, "material_index", 'INT', np.int32, 0)[tri_face]
        smooth = ~_face_values(me, "sharp_face", 'BOOLEAN', bool, False)[tri_face]
        normal_rows = normal_index = None
        if smooth.any() and getattr(me, "normals_domain", None) == 'POINT':
            # Blender's corner normals are then its vertex normals gathered
            # by corner (Mesh::corner_normals): kept per vertex.
            normal_rows = _read_rows(me.vertex_normals, "vector", nv, 3, np.float32).reshape(nv, 3)
            normal_index = tris  # the very array: assemble tells vertex normals by it
        elif smooth.any():
            normal_rows = _read_rows(me.corner_normals, "vector", len(me.loops), 3, np.float32).reshape(-1, 3)
            normal_index = loops.reshape(nt, 3)
        # The render-active UV map (the camera icon in Object Data > UV
        # Maps), which Cycles' default UV reads; the edit-active one only
        # where none is marked.
        layer = next((l for l in me.uv_layers if l.active_render), me.uv_layers.active)
        uvs = None
        if want_uvs and layer is not None:
            loop_uv = np.empty(len(me.loops) * 2, np.float32)
            layer.uv.foreach_get("vector", loop_uv)
            uvs = loop_uv.reshape(-1, 2)[loops].reshape(nt, 6)
        tangents, why = None, None
        tangent_map = getattr(want_uvs, "tangent_map", None)
        if tangent_map is not None:
            normals = None if normal_rows is None else normal_rows[normal_index].reshape(nt, 9)
            tangents, why = _tangents(me, loops, layer, tangent_map, normals)
            if tangents is not None and not np.all(np.isfinite(tangents)):
                bad = ~np.all(np.isfinite(tangents), axis=1)
                tangents[bad] = 0.0  # no tangent: the core leaves the normal unmapped there
                why = f"non-finite tangents on {int(bad.sum())} triangles (not normal-mapped there)"
        colors, missing = None, None
        attributes = getattr(want_uvs, "attributes", ())
        if any(a is not None for a in attributes):
            colors, missing = _read_colors(me, loops, tri_face, slot, attributes)
        radial = getattr(want_uvs, "radial", ())
        if radial:
            tangents = _radial_tangents(obj, co.reshape(nv, 3), tris.reshape(nt, 3), slot, radial, tangents)
        generated, no_generated = None, None
        if getattr(want_uvs, "orco", False):
            generated, no_generated = generated_maps(obj, co.reshape(nv, 3), tris.reshape(nt, 3))
        return _LocalMesh(co.reshape(nv, 3), tris, slot, normal_rows, uvs, layer is not None,
                          tangents, why, colors, missing, generated, no_generated, normal_index=normal_index)


def read_shape(obj):
    """The evaluated object's shape for deformation motion (motion.py):
    (vertices (V, 3) float32 object space, the loop triangles' vertices
    (T, 3) int32, their corner normals (T, 9) float32 or None if every face
    is flat), or None if it has no mesh; what _read_surface reads of the
    geometry, at one of the shutter's steps."""
    with _triangulated(obj) as me:
        if me is None:
            return None
        nv, nt = len(me.vertices), len(me.loop_triangles)
        co = _positions(me)
        loops = _read_rows(me.loop_triangles, "loops", nt, 3, np.int32)
        tris = _corner_verts(me)[loops].reshape(nt, 3)
        normals = None
        if nt and not _face_values(me, "sharp_face", 'BOOLEAN', bool, False).all():
            corner_normals = _read_rows(me.corner_normals, "vector", len(me.loops), 3, np.float32)
            normals = corner_normals.reshape(-1, 3)[loops].reshape(nt, 9)
        return co.reshape(nv, 3), tris, normals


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
    if obj.type == 'MESH' and not curves.hair_systems(obj):  # particle hair is the object's
        return ('MESH', data_uid)
    return (obj.type, obj.original.session_uid, data_uid)


def unmodelled(obj, emissive):
    """What of an object Kajiya does not render yet, as phrases for the
    export's warning (empty: nothing)."""
    return []


def slot_materials(obj, override=None):
    """The material of each of the object's slots, then the one for faces
    past them (None: the default surface). A view layer's Material Override
    takes every slot, and the faces past them too, as in Cycles
    (blender/geometry.cpp, find_used_shaders)."""
    slots = [s.material for s in obj.material_slots]
    if override is not None:
        return [override] * (len(slots) + 1)
    return slots + [None]


def _programs(registry, slot_map):
    return [p for p in (registry.programs[int(i)] for i in slot_map if int(i) < len(registry.programs))
            if p is not None]


def tangent_maps(registry, slot_map):
    """The UV maps whose tangents the programs of these materials read."""
    out = set()
    for p in _programs(registry, slot_map):
        out |= p.tangent_maps
    return out


def mesh_key(obj, registry, override=None, hair=True, render=True, surface=True):
    """(key of the object's local mesh: its geometry and what its materials
    read, slot -> material index map, MeshWants). Tangents are read only
    for a material whose program reads them, of one UV map an object (the
    first by name where its materials name several)."""
    slot_map = np.array([registry.index(mat) for mat in slot_materials(obj, override)], np.int32)
    maps = sorted(tangent_maps(registry, slot_map))
    attributes = tuple(getattr(registry.programs[int(i)], "color_attribute", None) if int(i) < len(registry.programs)
                       else None for i in slot_map)
    # Anisotropic materials' tangents: a UV map's joins the Normal Maps'; a radial one is made per slot.
    known = getattr(registry, "tangents", ())
    aniso = [known[int(i)] if int(i) < len(known) else None for i in slot_map]
    maps = sorted(set(maps) | {t[1] for t in aniso if t is not None and t[0] == "UV"})
    radial = tuple(t[1] if t is not None and t[0] == "RADIAL" else '' for t in aniso)
    radial = radial if any(radial) else ()
    want = MeshWants(any(registry.is_textured(int(i)) for i in slot_map), maps[0] if maps else None,
                     tuple(maps[1:]), attributes if any(a is not None for a in attributes) else (), radial,
                     bool(radial) or any(p.reads_generated for p in _programs(registry, slot_map)), hair, render, surface,
                     orco=obj.type == 'MESH' and any(p.reads_generated for p in _programs(registry, slot_map))
                     and _deformed(obj))
    return (_geometry_key(obj), want), slot_map, want


def mesh_names(obj):
    """The original IDs, (id_type, name), whose geometry updates make an
    object's local mesh stale."""
    names = {('OBJECT', obj.original.name_full)}
    if obj.data is not None:
        names.add((obj.data.id_type, obj.data.original.name_full))
    return names


@dataclass
class Problems:
    """Names for the export's warnings, gathered over every instance."""
    empty_objects: list = field(default_factory=list)
    no_material: list = field(default_factory=list)
    no_uv_map: list = field(default_factory=list)
    tangents: list = field(default_factory=list)  # (object, what of its tangents is missing)
    deformed_generated: list = field(default_factory=list)
    attributes: list = field(default_factory=list)  # (object, the attributes it lacks)

    def note(self, obj, slot_map, want_uvs, local, override=None):
        """Notes what is wrong with one instance; False if it has no faces."""
        if override is None and (len(slot_map) == 1 or all(s.material is None for s in obj.material_slots)):
            _note(self.no_material, obj.name)
        if local is None or (len(local.tris) == 0 and local.strands is None):
            _note(self.empty_objects, obj.name)
            return False
        if want_uvs and not local.has_uv_map:
            _note(self.no_uv_map, obj.name)
        if getattr(want_uvs, "generated", False) and _deformed(obj) and local.generated is None:
            _note(self.deformed_generated, f"{obj.name} ({local.generated_problem or 'not a mesh object'})")
        if local.tangent_problem is not None:
            _note(self.tangents, f"{obj.name} ({local.tangent_problem})")
        if local.attribute_problem is not None:
            _note(self.attributes, f"{obj.name} ({local.attribute_problem})")
        if getattr(want_uvs, "other_maps", ()):
            names = ", ".join(f"'{m}'" for m in want_uvs.other_maps)
            _note(self.tangents, f"{obj.name} (the tangents of UV map '{want_uvs.tangent_map or 'active'}' "
                                 f"used for {names} too)")
        return True

    def warn(self, warnings):
        if self.empty_objects:
            warnings.append("Objects without faces, skipped: " + listed(self.empty_objects))
        if self.no_material:
            warnings.append("Objects without a material, rendered as default grey: " + listed(self.no_material))
        if self.no_uv_map:
            warnings.append("Objects with an image texture but no UV map, textured at (0, 0): "
                            + listed(self.no_uv_map))
        if self.deformed_generated:
            # Cycles maps the undeformed coordinates (CD_ORCO, blender/mesh.cpp); Python reads them only
            # where the modifiers keep the mesh's vertices (generated_maps).
            warnings.append("Objects whose Generated coordinates follow the deformed mesh (Cycles' "
                            "undeformed ones not modelled): " + listed(self.deformed_generated))
        if self.tangents:
            warnings.append("Objects whose tangent-space Normal Map is not read as asked "
                            "(nor their anisotropic lobes' tangent): "
                            + listed(self.tangents))
        if self.attributes:
            # Cycles reads a missing attribute as 0.
            warnings.append("Objects without the attribute their material reads (0 used): "
                            + listed(self.attributes))


# Modifiers that keep a mesh's vertices, in order, and move them at most:
# its undeformed coordinates are then the original mesh's (Blender's
# BKE_mesh_orco_verts_get, which Cycles reads as CD_ORCO).
KEEPS_VERTICES = {'ARMATURE', 'CAST', 'CURVE', 'DISPLACE', 'HOOK', 'LAPLACIANDEFORM', 'LATTICE', 'MESH_DEFORM',
                  'SHRINKWRAP', 'SIMPLE_DEFORM', 'SMOOTH', 'CORRECTIVE_SMOOTH', 'LAPLACIANSMOOTH', 'SURFACE_DEFORM',
                  'WARP', 'WAVE', 'MESH_CACHE', 'NORMAL_EDIT', 'WEIGHTED_NORMAL', 'UV_PROJECT', 'UV_WARP',
                  'VERTEX_WEIGHT_EDIT', 'VERTEX_WEIGHT_MIX', 'VERTEX_WEIGHT_PROXIMITY'}


def generated_maps(obj, co, tris):
    """((T, 12) float32, None) or (None, why): per triangle the affine map
    (3x4 rows) from the deformed mesh's object space to its Generated
    coordinates, as Cycles makes them from the undeformed ones (blender/
    mesh.cpp: CD_ORCO through the original mesh's texture space, then
    interpolated over the triangle): the original mesh's vertex positions
    (before shape keys and modifiers) mapped by its texture space, where
    every modifier keeps the vertices. Affine in the triangle's plane, so a
    Bump's offset points read it too; a degenerate triangle's row is NaN
    (the texture space of the deformed mesh there)."""
    original = getattr(obj, "original", obj)
    data = getattr(original, "data", None)
    changed = [m.name for m in getattr(original, "modifiers", ()) if m.show_render and m.type not in KEEPS_VERTICES]
    if changed:
        return None, "modifiers that change its vertices: " + ", ".join(changed)
    if data is None or len(data.vertices) != len(co):
        return None, "its vertex count differs from its mesh's"
    rest = np.empty(len(co) * 3, np.float32)
    data.vertices.foreach_get("co", rest)
    scale, offset = texture_space(original, None)
    g = (rest.reshape(-1, 3).astype(np.float64) * scale + offset)[tris]  # (T, 3 corners, 3)
    q = co[tris].astype(np.float64)
    e1, e2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    basis = np.stack([e1, e2, np.cross(e1, e2)], axis=1)  # rows: B^T
    diff = np.stack([g[:, 1] - g[:, 0], g[:, 2] - g[:, 0], np.zeros_like(e1)], axis=1)  # rows: D^T
    ok = np.abs(np.linalg.det(basis)) > 0.0
    out = np.full((len(tris), 12), np.nan, np.float64)
    if ok.any():
        lin = np.transpose(np.linalg.solve(basis[ok], diff[ok]), (0, 2, 1))  # L = D B^-1, solved as B^T L^T = D^T
        t = g[ok, 0] - np.einsum('tij,tj->ti', lin, q[ok, 0])
        out[ok] = np.concatenate([lin, t[:, :, None]], axis=2).reshape(-1, 12)
    return np.ascontiguousarray(out, np.float32), None


def _deformed(obj):
    """Whether obj's evaluated mesh may differ from its undeformed one: any
    modifier enabled for render, or shape keys."""
    original = getattr(obj, "original", obj)
    keys = getattr(getattr(original, "data", None), "shape_keys", None)
    return any(m.show_render for m in getattr(original, "modifiers", ())) or \
        (keys is not None and len(keys.key_blocks) > 1)


def listed(names, most=10):
    """Names for a report line: sorted, the first `most` and how many more
    (a scene of 400 objects without a material is one readable line)."""
    names = sorted(names)
    if len(names) <= most:
        return ", ".join(names)
    return ", ".join(names[:most]) + f" and {len(names) - most} more"


def _note(names, name):
    if name not in names:
        names.append(name)


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


@dataclass(eq=False)
class Piece:
    """One object instance with faces: its local mesh, materials and
    transform, all `assemble` needs to place it either as an instance of a
    shared mesh or flattened into the world mesh. `flags` (ray visibility,
    holdout) is set on every export: it costs no reading."""
    group: tuple                  # (mesh key, slot map): instances that may share one mesh
    local: _LocalMesh
    slot_map: np.ndarray
    slot: np.ndarray              # (T,) each triangle's slot, past-the-end slots clamped
    tri_material: np.ndarray      # (T,) int32 material index
    matrix: np.ndarray            # (4, 4) float64 object to world
    emissive: bool
    holdout_slots: np.ndarray     # (slots + 1,) bool
    caustic_target: "tuple | None"  # bounding sphere (float64 world centre, radius) if refractive
    flags: int = VIS_ALL
    link: tuple = (0, 0, 0)       # light linking: receiver set, blocker set, emitter entry (light_linking.py)
    object_space: bool = False    # a material's program reads the object's transform
    object_id: int = 0            # its row of the identities (ids.py), set on exports that want them
    texspace: tuple = ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0))  # Generated = object co * scale + offset
    info: tuple = (0.0,) * 6      # Object Info: colour (4), pass index, random (object_info)
    dupli: tuple = (0.0,) * 5     # From Instancer: Generated (3) and UV (2), instancer_coords
    motion: "np.ndarray | None" = None  # (n, 4, 4) object to world at the shutter's steps (motion.py)
    # Deformation motion (motion.py): the local mesh's vertices at the
    # shutter's steps (n, V, 3) float32, and its corner normals (n, T, 9) or None.
    deform: "tuple | None" = None
    _flat: "tuple | None" = None  # world-space arrays, made when first flattened
    _flat_origin: "tuple | None" = None  # the origin they are relative to

    def _linear(self):
        """(mirrored, corner order, the normals' matrix) of the transform.
        A mirroring transform (negative determinant) reverses the winding,
        and with it the front face the core reads from it: two corners are
        swapped so the front stays the mesh's own, as Cycles keeps it (and
        as an instance's inverse-transpose normal does). The determinant
        and inverse transpose by cofactors: np.linalg's LAPACK calls wake
        BLAS threads, which on a busy machine cost more than the object's
        export."""
        m = self.matrix
        r = m[:3, :3].tolist()
        # The rows' cross products (as np.cross computes them, a fraction of its per-call cost).
        cof = np.array([_cross(r[1], r[2]), _cross(r[2], r[0]), _cross(r[0], r[1])])
        det = float(m[0, :3] @ cof[0])
        mirrored = det < 0
        # Normals transform by the inverse transpose of the linear part.
        nm = cof / det if det != 0 and np.isfinite(det) else np.eye(3)
        return mirrored, ([0, 2, 1] if mirrored else [0, 1, 2]), nm

    def normal_count(self):
        """Rows the piece gives the world normals: its distinct normals, or
        a face normal a triangle if it has none."""
        rows = self.local.normal_rows
        return len(rows) if rows is not None else len(self.local.tris)

    def write_flat(self, origin, v0, co_out, tris_out, r0=0, rows_out=None, index_out=None, uvs_out=None,
                   tangents_out=None, keep=True):
        """Writes the piece in world space relative to origin (float64 (3,))
        into its rows of the world arrays: vertices (V, 3), triangles (T, 3)
        (numbered from v0), and, where given, the normals: its rows of them
        (rows_out, normal_count() rows from r0; a piece without normals its
        face normals) and each triangle corner's row (index_out (T, 3), None
        where every piece's rows are its vertices' and the triangles index
        them); UVs (T, 6) and tangents (T, 12) (zero where it has none).
        keep: the piece keeps its world arrays, so that the next export with
        the same origin copies them (ExportCache)."""
        origin = tuple(float(x) for x in origin)
        local = self.local
        if self._flat is not None and self._flat_origin == origin:
            co, tris, rows, index, uvs, tangents = self._flat
            co_out[...] = co
        else:
            m = self.matrix
            # Cast on assignment, as astype(np.float32) rounds.
            co_out[...] = local.co.astype(np.float64) @ m[:3, :3].T + (m[:3, 3] - origin)
            mirrored, corners, nm = self._linear()
            tris = local.tris if not mirrored else np.ascontiguousarray(local.tris[:, corners])
            uvs = local.uvs if local.uvs is None or not mirrored \
                else np.ascontiguousarray(local.uvs.reshape(-1, 3, 2)[:, corners].reshape(-1, 6))
            rows = index = tangents = None
            if local.normal_rows is not None:
                # Each distinct normal (a vertex's, or a corner's) transformed once;
                # the corners name their rows (the core gathers them).
                rows = local.normal_rows.astype(np.float64) @ nm.T
                if keep or rows_out is None:
                    rows = rows.astype(np.float32)
                index = local.normal_index
                if index is None:  # the rows are the corners
                    index = np.arange(3 * len(tris), dtype=np.int32).reshape(-1, 3)
                if mirrored:
                    index = np.ascontiguousarray(index[:, corners])
            if local.tangents is not None:
                # Tangents as the normals (the inverse transpose), so that the
                # tangent frame is the object-space one carried as Cycles carries
                # the mapped normal; a mirror flips the bitangent's sign, which
                # cross(N, T) of the carried vectors would not.
                t = local.tangents.reshape(-1, 3, 4)[:, corners].reshape(-1, 4).astype(np.float64)
                t[:, :3] = t[:, :3] @ nm.T
                if mirrored:
                    t[:, 3] = -t[:, 3]
                tangents = t.astype(np.float32).reshape(-1, 12)
            if keep:
                self._flat = (co_out.copy(), tris, rows, index, uvs, tangents)
                self._flat_origin = origin
        np.add(tris, np.int32(v0), out=tris_out)
        if rows_out is not None:
            if rows is not None:
                rows_out[...] = rows
                if index_out is not None:
                    np.add(index, np.int32(r0), out=index_out)
            else:
                # Flat triangles in a scene with smooth ones carry their face normal.
                v = co_out
                rows_out[...] = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
                index_out[...] = np.arange(r0, r0 + len(tris), dtype=np.int32)[:, None]
        if uvs_out is not None:
            uvs_out[...] = uvs if uvs is not None else 0.0
        if tangents_out is not None:
            tangents_out[...] = tangents if tangents is not None else 0.0

    def flat_colors(self):
        """The colour attribute's (T, 12) corners in flat()'s corner order, or None."""
        c = self.local.colors
        if c is None or np.linalg.det(self.matrix[:3, :3]) >= 0:
            return c
        return np.ascontiguousarray(c.reshape(-1, 3, 4)[:, [0, 2, 1]].reshape(-1, 12))

    def tri_flags(self):
        return np.where(self.holdout_slots[self.slot], self.flags | TRI_HOLDOUT, self.flags).astype(np.uint8)


def instancer_coords(inst):
    """Texture Coordinate's and UV Map's From Instancer of an instance: its
    instancer's Generated and UV at the instance's emission point, as Cycles
    sets them (blender/object.cpp: dupli_generated 0.5 orco - 0.5, dupli_uv),
    zeros for an object that is no instance."""
    if not inst.is_instance:
        return (0.0,) * 5
    orco, uv = tuple(inst.orco), tuple(inst.uv)
    return tuple(float(np.float32(0.5) * np.float32(c) - np.float32(0.5)) for c in orco) + tuple(map(float, uv))


def instance_piece(obj, matrix, registry, mkey, slot_map, local, memo=None, override=None, random_id=0,
                   dupli=(0.0,) * 5):
    """The Piece of one instance of `obj` (its local mesh `local`, from
    _read_mesh, with faces). memo: a dict kept over one export, so that the
    instances of one mesh share its per-triangle arrays (computed once, not
    once an instance)."""
    COUNTS["instance", obj.original.name_full] += 1
    m = np.asarray(matrix, np.float64)
    group = (mkey, tuple(slot_map.tolist()))
    shared = memo.get(group) if memo is not None else None
    if shared is None or shared[0] is not local:
        slot = np.minimum(local.slot, len(slot_map) - 1)
        seen = np.zeros(len(slot_map), bool)  # the slots in use (a scatter: np.unique sorts)
        seen[slot] = True
        if local.strands is not None:
            seen[np.minimum(local.strands.slot, len(slot_map) - 1)] = True
        used = slot_map[seen]
        holdout_slots = np.array([registry.is_holdout(m) for m in slot_materials(obj, override)], bool)
        shared = (local, slot, np.ascontiguousarray(slot_map[slot]), holdout_slots,
                  any(registry.is_emissive(int(i)) for i in used), any(registry.is_refractive(int(i)) for i in used),
                  any(p.object_space for p in _programs(registry, used)))
        if memo is not None:
            memo[group] = shared
    _, slot, tri_material, holdout_slots, emissive, refractive, object_space = shared
    target = None
    if refractive:
        co = local.co.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        finite = co[np.all(np.isfinite(co), axis=1)]
        if len(finite):
            lo, hi = finite.min(axis=0), finite.max(axis=0)
            centre = (lo + hi) / 2
            target = (*map(float, centre), float(np.linalg.norm(finite - centre, axis=1).max()))
    return Piece(group, local, slot_map, slot, tri_material, m, emissive, holdout_slots, target,
                 object_space=object_space, texspace=texture_space(obj, local) if object_space else Piece.texspace,
                 info=object_info(obj, random_id) if object_space else Piece.info,
                 dupli=dupli if object_space else Piece.dupli)


def _hash_uint2(kx, ky):
    """Cycles' hash_uint2 of two ints (curves.hash_uint2)."""
    return int(curves.hash_uint2(kx, ky))


def _hash_string(name):
    """Cycles' hash_string: i = i * 37 + c over the bytes, 32-bit."""
    i = 0
    for ch in name.encode():
        i = (i * 37 + ch) & 0xFFFFFFFF
    return i


def object_info(obj, random_id=0):
    """The Object Info node's colour (RGBA), Object Index and Random of obj:
    Random is Cycles' random_id / 0xFFFFFFFF (scene/object.cpp), the
    instance's own random_id for a dupli, else hash_uint2(hash_string(name),
    0) as Cycles' blender/object.cpp gives a plain object."""
    original = getattr(obj, "original", obj)
    rid = random_id or _hash_uint2(_hash_string(original.name), 0)
    rnd = float(np.float32(rid) * np.float32(1.0 / 0xFFFFFFFF))
    return (*map(float, obj.color), float(obj.pass_index), rnd)


def texture_space(obj, local):
    """(scale, offset) mapping an object-space point to Generated coordinates,
    as Cycles' mesh_texture_space: (co - texspace_location) / (2 texspace_size)
    + 0.5, a zero size taken as 1. The evaluated data's texture space (its
    bounds when Auto Texture Space is on), or the mesh's bounds if the data
    has none."""
    data = getattr(obj, "data", None)
    if data is not None and hasattr(data, "texspace_location"):
        loc, size = np.array(data.texspace_location, np.float64), np.array(data.texspace_size, np.float64)
    else:
        co = local.co[np.all(np.isfinite(local.co), axis=1)].astype(np.float64)
        lo, hi = (co.min(axis=0), co.max(axis=0)) if len(co) else (np.zeros(3), np.zeros(3))
        loc, size = (lo + hi) / 2, (hi - lo) / 2
    size = np.where(size == 0.0, 1.0, size)
    scale = 0.5 / size
    return tuple(map(float, scale)), tuple(map(float, 0.5 - loc * scale))


def _object_coords(p, origin, texspace=None):
    """p's row of the core's object_coords (svm.h's SVM_OBJECT_COORDS): the
    world-to-object 3x4 transform of scene points (relative to origin), its
    texture space's scale and offset (p.texspace unless given), then the
    Object Info node's world location, colour, pass index and random, and
    the instancer's coordinates (p.dupli)."""
    m = p.matrix.copy()
    m[:3, 3] -= origin
    try:
        inv = np.linalg.inv(m)[:3, :4]
    except np.linalg.LinAlgError:
        inv = np.eye(4)[:3, :4]
    scale, offset = p.texspace if texspace is None else texspace
    return np.concatenate([inv.ravel(), scale, offset, p.matrix[:3, 3], p.info, p.dupli])


def can_move(p):
    """Whether the piece may be an instance (a moving object must be one).
    An emissive one only if it moves or deforms: the core samples no light
    on instances, so its emission is found by BSDF rays alone (unbiased,
    noisier than the shadow rays a still emitter's triangles get)."""
    moving = p.motion is not None or p.deform is not None
    return ((not p.emissive or moving) and p.flags == VIS_ALL and not p.holdout_slots.any()
            and p.link == (0, 0, 0) and p.local.colors is None
            and p.local.generated is None)


def assemble(pieces, instancing=True, origin=(0.0, 0.0, 0.0), curve_shape=0, keep_flat=True):
    """One Geometry of the pieces, in their order: the instances of a mesh
    several share (object-linked materials equal too) as that mesh, once,
    and their transforms; every other piece flattened into world space.
    A piece's strands are always an instance of its curves mesh (curve_shape:
    curves.SHAPES). Positions are relative to origin (float64 (3,), world space)."""
    origin = np.asarray(origin, np.float64)
    count = {}
    for p in pieces:
        count[p.group] = count.get(p.group, 0) + 1

    # Emissive meshes stay flattened: each emissive triangle is a light the
    # shadow rays sample (lights.c, LIGHT_TRIANGLE) and must be in world space
    # (a moving one is an instance: can_move).
    # So do instances hidden from some rays or holding out, or light linked:
    # the core keeps those flags and sets per world triangle only.
    def shared(p):
        return ((instancing and count[p.group] > 1) or p.motion is not None or p.deform is not None) and can_move(p)

    flat, targets = [], []
    mesh_index, meshes, inst_mesh, inst_xfm, inst_pieces = {}, [], [], [], []
    curve_problems = []
    for p in pieces:
        if p.caustic_target is not None:
            targets.append((*(np.array(p.caustic_target[:3]) - origin), p.caustic_target[3]))
        if p.local.strands is not None:
            # Hair: the core's curve primitive, an instance of the object's curves mesh.
            key = ("curves", p.group)
            if key not in mesh_index:
                mesh_index[key] = len(meshes)
                meshes.append(p.local.strands.core_mesh(p.slot_map, curve_shape))
            inst_mesh.append(mesh_index[key])
            inst_pieces.append(p)
            xfm = p.matrix[:3, :4].copy()
            xfm[:, 3] -= origin
            inst_xfm.append(xfm.ravel())
            if not can_move(p) or p.emissive:
                curve_problems.append(p)
            if len(p.local.tris) == 0:
                continue
        if shared(p):
            # A deforming piece's mesh is its own: its steps are its object's.
            group = p.group if p.deform is None else id(p)
            if group not in mesh_index:
                mesh_index[group] = len(meshes)
                row = (p.local.co, p.local.tris, p.tri_material, p.local.corner_normals, p.local.uvs,
                       p.local.tangents)
                if p.deform is not None:
                    co, nrm = p.deform
                    row += (np.ascontiguousarray(co, np.float32).reshape(-1),)
                    if nrm is not None and p.local.corner_normals is not None:
                        row += (np.ascontiguousarray(nrm, np.float32).reshape(-1),)
                meshes.append(row)
            inst_mesh.append(mesh_index[group])
            inst_pieces.append(p)
            xfm = p.matrix[:3, :4].copy()
            xfm[:, 3] -= origin
            inst_xfm.append(xfm.ravel())
            continue
        flat.append(p)
    instances = {}
    if meshes:
        instances = dict(meshes=meshes, instance_mesh=np.array(inst_mesh, np.int32), instance_pieces=inst_pieces,
                         instance_transforms=np.ascontiguousarray(inst_xfm, np.float32).reshape(-1, 12))
        if any(p.motion is not None for p in inst_pieces):
            # Each moving instance's steps, 3x4 rows relative to the origin as its transform.
            steps = [0 if p.motion is None else len(p.motion) for p in inst_pieces]
            rows = [m[:3, :4] - np.c_[np.zeros((3, 3)), origin] for p in inst_pieces if p.motion is not None
                    for m in p.motion]
            instances.update(instance_motion_steps=np.array(steps, np.int32),
                             instance_motion=np.ascontiguousarray(rows, np.float32).reshape(-1))
    caustic_targets = np.array(targets, np.float32).reshape(-1, 4) if targets else None
    coords = None
    if any(p.object_space for p in flat + inst_pieces):
        # Generated and Object coordinates: a row per flattened object (when
        # they have object_transforms' rows, below) then one per instance.
        rows = [_object_coords(p, origin)
                for p in (flat if any(p.object_space for p in flat) else []) + inst_pieces]
        coords = np.ascontiguousarray(rows, np.float32).reshape(-1, 32)
    generated = None
    if any(p.local.generated is not None for p in flat):
        generated = np.ascontiguousarray(np.concatenate(
            [p.local.generated if p.local.generated is not None else np.full((len(p.tri_material), 12), np.nan)
             for p in flat]), np.float32)
    if not flat:
        return Geometry(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                        np.zeros(0, np.int32), None, None, caustic_targets, None, **instances,
                        object_coords=coords, curve_problems=curve_problems)
    # One array of each kind for all flattened pieces, each piece written
    # into its rows (no per-piece world arrays joined after).
    nvs = np.array([len(p.local.co) for p in flat], np.int64)
    nts = np.array([len(p.local.tris) for p in flat], np.int64)
    v_at = np.concatenate([[0], np.cumsum(nvs)])
    t_at = np.concatenate([[0], np.cumsum(nts)])
    nt = int(t_at[-1])
    verts = np.empty((int(v_at[-1]), 3), np.float32)
    tris = np.empty((nt, 3), np.int32)
    # Normals, if any piece is smooth: rows (a vertex's or a corner's, or a
    # flat piece's face normals) and each corner's row; the triangles
    # themselves where every piece's rows are its vertices'.
    normals = normal_index = None
    r_at = v_at
    if any(p.local.normal_rows is not None for p in flat):
        if all(p.local.normal_index is p.local.tris for p in flat):
            normal_index = tris
        else:
            r_at = np.concatenate([[0], np.cumsum([p.normal_count() for p in flat])])
            normal_index = np.empty((nt, 3), np.int32)
        normals = np.empty((int(r_at[-1]), 3), np.float32)
    uv = np.empty((nt, 6), np.float32) if any(p.local.uvs is not None for p in flat) else None
    # Triangles without tangents: zero, no tangent (their normal maps leave the normal as it is).
    tangents = np.empty((nt, 12), np.float32) if any(p.local.tangents is not None for p in flat) else None
    for p, v0, v1, t0, t1, r0, r1 in zip(flat, v_at[:-1], v_at[1:], t_at[:-1], t_at[1:], r_at[:-1], r_at[1:]):
        p.write_flat(origin, int(v0), verts[v0:v1], tris[t0:t1], int(r0), None if normals is None else normals[r0:r1],
                     None if normal_index is None or normal_index is tris else normal_index[t0:t1],
                     None if uv is None else uv[t0:t1], None if tangents is None else tangents[t0:t1], keep_flat)
    colors = None
    if any(p.local.colors is not None for p in flat):
        # Colour attributes, of world triangles only (pieces reading one are not shared, above).
        colors = np.ascontiguousarray(np.concatenate(
            [c if c is not None else np.zeros((len(p.local.tris), 12), np.float32)
             for c, p in zip((p.flat_colors() for p in flat), flat)]), np.float32)
    # Ray visibility and holdouts, links: only for a scene whose objects use them.
    tri_flags = None
    if any(p.flags != VIS_ALL or p.holdout_slots.any() for p in flat):
        tri_flags = np.ascontiguousarray(np.concatenate([p.tri_flags() for p in flat]))
        if not np.any(tri_flags != VIS_ALL):
            tri_flags = None
    tri_links = None
    if any(p.link != (0, 0, 0) for p in flat):
        tri_links = np.repeat(np.array([p.link for p in flat], np.uint8).reshape(-1, 3), nts, axis=0)
    objects = tri_object = None
    if any(p.object_space for p in flat):
        # Object-space nodes read their object's transform (Cycles' sd->object).
        objects = np.ascontiguousarray([p.matrix[:3, :3].ravel() for p in flat], np.float32).reshape(-1, 9)
        tri_object = np.repeat(np.arange(len(flat), dtype=np.int32), nts)
    return Geometry(verts, tris, np.ascontiguousarray(np.concatenate([p.tri_material for p in flat]), np.int32),
                    normals, uv, caustic_targets, tri_flags, **instances, normal_index=normal_index,
                    tri_links=tri_links, tangents=tangents, object_transforms=objects, tri_transform=tri_object,
                    object_coords=coords, flat_pieces=flat, colors=colors, generated=generated,
                    curve_problems=curve_problems)
