"""Hair: the Curves object and particle hair as strands of keys (position
and radius) for the core's curve primitive (addon/core/curve.h), which
sweeps the uniform Catmull-Rom curve through them as Cycles' thick curves do,
in either of Cycles' shapes (Render > Curves > Shape: "3D Curves", round
tubes open at the ends; "Ribbons", flat and facing the ray).

Radii as Cycles reads them: a Curves object's `radius` point attribute
(0.005 without one); particle hair's Hair Shape (root and tip diameter
times Radius Scale, halved; Shape's exponent over the strand's length; a
closed tip has radius 0) along the evaluated strand keys, the children's too.
Each strand's Hair Info > Random is Cycles' hash_uint2_to_float(index, 0).

tubes() tessellates the same strands into `SIDES`-sided tubes of
triangles (the export's form before the curve primitive; the tests compare
the two): straight pieces follow the curve (catmull_rom: a piece per 10
degrees the tangent turns), the ring's circumradius widened by pi / (SIDES
sin(pi / SIDES)) so its projected width, averaged over view directions, is
the circle's 2 r (a polygon's mean width is its perimeter over pi).
"""

from dataclasses import dataclass

import numpy as np

from .counts import COUNTS

SIDES = 12
_WIDEN = np.pi / (SIDES * np.sin(np.pi / SIDES))
# Cycles' radius of a Curves object's points without a radius attribute.
DEFAULT_RADIUS = 0.005
# The core's shapes (curve.h): Render > Curves > Shape.
SHAPES = {'THICK': 0, 'RIBBONS': 1}


@dataclass(eq=False)
class Strands:
    """Curves in object space, as the core's curve meshes take them."""
    keys: np.ndarray     # (P, 4) float32: x, y, z, radius
    offsets: np.ndarray  # (C + 1,) int32: curve c's keys are [offsets[c], offsets[c + 1])
    slot: np.ndarray     # (C,) int32 material slot
    random: np.ndarray   # (C,) float32 Hair Info > Random

    def core_mesh(self, slot_map, shape):
        """The item of the core's `meshes` (module.c, curves_mesh)."""
        mat = np.ascontiguousarray(slot_map[np.minimum(np.maximum(self.slot, 0), len(slot_map) - 1)], np.int32)
        return ("curves", self.keys, self.offsets, mat, int(shape), self.random)


def strands(points, radii, offsets, curve_slot):
    """Strands of float64 points (P, 3), radii (P,), offsets (C + 1,) and a
    slot per curve."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    radii = np.maximum(np.asarray(radii, np.float64).reshape(-1), 0.0)
    keys = np.ascontiguousarray(np.concatenate([points, radii[:, None]], axis=1), np.float32)
    offsets = np.ascontiguousarray(offsets, np.int32)
    return Strands(keys, offsets, np.ascontiguousarray(curve_slot, np.int32), hash_random(len(offsets) - 1))


def join_strands(parts):
    """One Strands of several, offsets renumbered."""
    base = np.cumsum([0] + [len(p.keys) for p in parts[:-1]])
    offsets = np.concatenate([parts[0].offsets[:1]] + [p.offsets[1:] + np.int32(b) for p, b in zip(parts, base)])
    slot = np.concatenate([p.slot for p in parts])
    return Strands(np.ascontiguousarray(np.concatenate([p.keys for p in parts])), offsets.astype(np.int32),
                   slot, hash_random(len(slot)))


def hash_uint2(kx, ky=0):
    """Cycles' hash_uint2 (util/hash.h: Bob Jenkins' lookup3 final mix over
    (kx, ky)), vectorized over kx; uint64 arrays of 32-bit values."""
    kx = np.asarray(kx, np.uint64) & np.uint64(0xFFFFFFFF)
    m = np.uint64(0xFFFFFFFF)

    def rot(x, k):
        return ((x << np.uint64(k)) | (x >> np.uint64(32 - k))) & m
    a = b = c = np.full(kx.shape, (0xDEADBEEF + (2 << 2) + 13) & 0xFFFFFFFF, np.uint64)
    a = (a + kx) & m
    b = (b + np.uint64(ky & 0xFFFFFFFF)) & m
    v = [a, b, c]
    with np.errstate(over='ignore'):  # the 32-bit subtraction wraps
        for x, y, z, k in ((2, 1, 0, 14), (0, 2, 1, 11), (1, 0, 2, 25), (2, 1, 0, 16), (0, 2, 1, 4),
                           (1, 0, 2, 14), (2, 1, 0, 24)):
            v[x] = v[x] ^ v[y]
            v[x] = (v[x] - rot(v[y], k)) & m
    return v[2]


def hash_uint2_to_float(kx, ky=0):
    """Cycles' hash_uint2_to_float, vectorized over kx."""
    return (hash_uint2(kx, ky).astype(np.float32) * np.float32(1.0 / 0xFFFFFFFF)).astype(np.float32)


def hash_random(n):
    """Hair Info > Random of strands 0 .. n - 1: hash_uint2_to_float(i, 0)."""
    return hash_uint2_to_float(np.arange(n))


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0), n[..., 0]


# A straight piece of tube per this much turn between a segment's end tangents.
_TURN = np.radians(10.0)
_MAX_PIECES = 16


def catmull_rom(points, radii, offsets):
    """The polylines refined along the uniform Catmull-Rom curve through
    their points, as Cycles' thick curves sweep it (end points doubled, the
    radius on the same basis): each segment cut into a piece per _TURN of
    the turn between its end tangents; a straight segment stays one piece.
    Returns (points, radii, offsets)."""
    counts = np.diff(offsets)
    curve_of = np.repeat(np.arange(len(counts)), counts)
    first, last = offsets[:-1][curve_of], offsets[1:][curve_of] - 1
    idx = np.arange(len(points))
    seg = idx[idx < last]
    if len(seg) == 0:
        return points, radii, offsets
    i0, i1, i2, i3 = np.maximum(seg - 1, first[seg]), seg, seg + 1, np.minimum(seg + 2, last[seg])
    ta, _ = _unit(points[i2] - points[i0])
    tb, _ = _unit(points[i3] - points[i1])
    turn = np.arccos(np.clip(np.sum(ta * tb, axis=1), -1.0, 1.0))
    pieces = np.clip(np.ceil(turn / _TURN), 1, _MAX_PIECES).astype(np.int64)
    if np.all(pieces == 1):
        return points, radii, offsets
    s_of = np.repeat(np.arange(len(seg)), pieces)
    start = np.concatenate([[0], np.cumsum(pieces)[:-1]])
    u = ((np.arange(len(s_of)) - start[s_of]) / pieces[s_of])[:, None]
    q = np.concatenate([points, radii[:, None]], axis=1)
    q0, q1, q2, q3 = (q[i[s_of]] for i in (i0, i1, i2, i3))
    val = 0.5 * (2 * q1 + (q2 - q0) * u + (2 * q0 - 5 * q1 + 4 * q2 - q3) * u ** 2
                 + (3 * q1 - q0 - 3 * q2 + q3) * u ** 3)
    # Each curve's pieces, then its last point.
    ends = offsets[1:][counts >= 2] - 1
    key = np.concatenate([curve_of[seg][s_of] * 2.0, curve_of[ends] * 2.0 + 1.0])
    order = np.argsort(key, kind="stable")
    out = np.concatenate([val, q[ends]])[order]
    new_counts = np.bincount(curve_of[seg][s_of], minlength=len(counts)) + (counts >= 2)
    return out[:, :3], np.maximum(out[:, 3], 0.0), np.concatenate([[0], np.cumsum(new_counts)])


def tubes(points, radii, offsets, curve_slot, first_curve=0):
    """(co (V, 3) float32, tris (T, 3) int32, slot (T,) int32, corner normals
    (T, 9) float32, corner tangents (T, 12) float32: the axis tangent and
    the strand's random, of curve index first_curve + c) of tubes around the Catmull-Rom curves through
    points[offsets[c]:offsets[c + 1]] (float64 (P, 3)), radius per point, open at the ends as Cycles' are; curves of
    fewer than 2 points and zero-length segments give nothing."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    radii = np.maximum(np.asarray(radii, np.float64).reshape(-1), 0.0)
    offsets = np.asarray(offsets, np.int64)
    points, radii, offsets = catmull_rom(points, radii, offsets)
    counts = np.diff(offsets)
    curve_of = np.repeat(np.arange(len(counts)), counts)
    first = offsets[:-1][curve_of]
    last = offsets[1:][curve_of] - 1
    idx = np.arange(len(points))
    # Tangent at a point: central difference, one-sided at the ends.
    nxt = np.minimum(idx + 1, last)
    prv = np.maximum(idx - 1, first)
    t, _ = _unit(points[nxt] - points[prv])
    # A frame carried along each strand by parallel transport (no twist,
    # so ring vertex j of one ring meets vertex j of the next): the first
    # point's from the axis least along its tangent, then each next point's
    # the previous one's with its tangent component removed.
    u = np.zeros_like(points)
    heads = offsets[:-1][counts > 0]
    th = t[heads]
    axis = np.eye(3)[np.argmin(np.abs(th), axis=1)]
    u[heads], _ = _unit(np.cross(th, axis))
    for k in range(1, int(counts.max()) if len(counts) else 0):
        at = offsets[:-1][counts > k] + k
        prev = u[at - 1]
        cand, n = _unit(prev - np.sum(prev * t[at], axis=1, keepdims=True) * t[at])
        # A strand folding back on itself: keep a frame perpendicular to the new tangent.
        bad = n < 1e-6
        if bad.any():
            alt = np.eye(3)[np.argmin(np.abs(t[at][bad]), axis=1)]
            cand[bad], _ = _unit(np.cross(t[at][bad], alt))
        u[at] = cand
    w = np.cross(t, u)
    ang = 2.0 * np.pi * np.arange(SIDES) / SIDES
    ring = np.cos(ang)[None, :, None] * u[:, None, :] + np.sin(ang)[None, :, None] * w[:, None, :]  # (P, S, 3)
    co = points[:, None, :] + (_WIDEN * radii)[:, None, None] * ring
    # Segments (i, i + 1) inside a curve, of non-zero length.
    seg = idx[idx < last]
    seg = seg[np.linalg.norm(points[seg + 1] - points[seg], axis=1) > 0]
    j = np.arange(SIDES)
    j1 = (j + 1) % SIDES
    a = seg[:, None] * SIDES + j[None, :]
    b = seg[:, None] * SIDES + j1[None, :]
    c = (seg[:, None] + 1) * SIDES + j1[None, :]
    d = (seg[:, None] + 1) * SIDES + j[None, :]
    # Counter-clockwise seen from outside: u, w, t is right-handed.
    tris = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=1).reshape(-1, 3)
    slot = np.repeat(np.asarray(curve_slot, np.int32)[curve_of[seg]], 2 * SIDES)
    flat_co = co.reshape(-1, 3)
    flat_n = ring.reshape(-1, 3)
    # A ring of radius 0 (a closed tip) makes one of each quad's triangles a line.
    c32 = flat_co.astype(np.float32).astype(np.float64)
    e = np.cross(c32[tris[:, 1]] - c32[tris[:, 0]], c32[tris[:, 2]] - c32[tris[:, 0]])
    keep = np.linalg.norm(e, axis=1) > 0
    tris, slot = tris[keep], slot[keep]
    normals = flat_n[tris].reshape(-1, 9)
    point = tris // SIDES
    rnd = hash_uint2_to_float(first_curve + np.arange(len(counts)))
    tangents = np.concatenate([t[point], rnd[curve_of[point]][..., None]], axis=-1).reshape(-1, 12)
    return (flat_co.astype(np.float32), tris.astype(np.int32), slot.astype(np.int32),
            normals.astype(np.float32), tangents.astype(np.float32))


def read_curves(obj):
    """The Strands of an evaluated Curves object in object space; None if
    it has no points."""
    COUNTS["mesh", obj.original.name_full] += 1
    cv = obj.data
    n_pts, n_cv = len(cv.points), len(cv.curves)
    if n_pts == 0 or n_cv == 0:
        return None
    pos = np.empty(n_pts * 3, np.float32)
    cv.position_data.foreach_get("vector", pos)
    offsets = np.empty(n_cv + 1, np.int32)
    cv.curve_offset_data.foreach_get("value", offsets)
    radius = np.full(n_pts, DEFAULT_RADIUS, np.float32)
    attr = cv.attributes.get("radius")
    if attr is not None and attr.domain == 'POINT' and attr.data_type == 'FLOAT':
        attr.data.foreach_get("value", radius)
    slot = np.zeros(n_cv, np.int32)
    mi = cv.attributes.get("material_index")
    if mi is not None and mi.domain == 'CURVE' and mi.data_type == 'INT':
        mi.data.foreach_get("value", slot)
    return strands(pos.astype(np.float64), radius, offsets, np.maximum(slot, 0))


def shape_radius(shape, root, tip, time):
    """Cycles' shaperadius (blender/curves.cpp): Hair Shape's exponent on
    the fraction `time` of the strand's length."""
    r = 1.0 - np.asarray(time, np.float64)
    if shape < 0.0:
        r = r ** (1.0 + shape)
    elif shape > 0.0:
        r = r ** (1.0 / (1.0 - shape))
    return r * (root - tip) + tip


def hair_systems(obj):
    """The particle systems of obj rendered as hair strands."""
    return [ps for ps in getattr(obj, "particle_systems", ())
            if ps.settings.type == 'HAIR' and ps.settings.render_type == 'PATH']


def read_particle_hair(obj, render=True):
    """The Strands of obj's hair particle systems in object space, or None
    without strands. Strand keys are the evaluated paths
    (ParticleSystem.co_hair: parents, then children, in world space), 2^Steps
    + 1 a strand: the render's Steps in a render depsgraph, the viewport's
    in a viewport one (its cache has no more)."""
    world_to_obj = np.linalg.inv(np.array(obj.matrix_world, np.float64))
    parts = []
    for ps in hair_systems(obj):
        st = ps.settings
        n = len(ps.particles) + len(ps.child_particles)
        steps = (1 << (st.render_step if render else st.display_step)) + 1
        keys = []
        for p in range(n):
            strand = [tuple(ps.co_hair(obj, particle_no=p, step=k)) for k in range(steps)]
            keys.append(strand)
        if not keys:
            continue
        pts = np.array(keys, np.float64).reshape(n, steps, 3)
        # co_hair gives (0, 0, 0) past a strand's cached keys: drop such strands.
        ok = ~np.all(pts == 0.0, axis=(1, 2))
        pts = pts[ok]
        if len(pts) == 0:
            continue
        pts = pts @ world_to_obj[:3, :3].T + world_to_obj[:3, 3]
        seg = np.linalg.norm(np.diff(pts, axis=1), axis=2)
        length = np.concatenate([np.zeros((len(pts), 1)), np.cumsum(seg, axis=1)], axis=1)
        total = length[:, -1:]
        time = np.where(total > 0, length / np.where(total > 0, total, 1.0), 0.0)
        root = st.root_radius * st.radius_scale * 0.5
        tip = st.tip_radius * st.radius_scale * 0.5
        radii = shape_radius(st.shape, root, tip, time)
        if st.use_close_tip:
            radii[:, -1] = 0.0
        m = len(pts)
        offsets = np.arange(m + 1) * steps
        slot = np.full(m, max(st.material - 1, 0), np.int32)
        parts.append(strands(pts.reshape(-1, 3), radii.reshape(-1), offsets, slot))
    if not parts:
        return None
    return join_strands(parts)


def join(parts):
    """One (co, tris, slot, normals, tangents) of several, tris renumbered."""
    base = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    return (np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] + np.int32(b) for p, b in zip(parts, base)]).astype(np.int32),
            np.concatenate([p[2] for p in parts]), np.concatenate([p[3] for p in parts]),
            np.concatenate([p[4] for p in parts]))


def face_normals(co, tris):
    """Each triangle's geometric normal at its three corners (T, 9)."""
    p = co[tris].astype(np.float64)
    n, _ = _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    return np.repeat(n, 3, axis=0).reshape(-1, 9).astype(np.float32)
