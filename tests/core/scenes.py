"""Small scenes built directly as core arrays, without Blender, and the
geometry and closed forms the core tests share."""

import math

import numpy as np

import _core


def camera_looking_down(height, half_extent, clip_start=1e-3, x=0.0, y=0.0):
    """Camera at (x, y, height) looking down -Z with a square view plane."""
    e = half_extent
    return np.array([1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, height, -e, e, -e, e, clip_start, 1e6], np.float32)


def quad(x0, x1, y0, y1, z, flip=False):
    v = [(x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z)]
    t = [(0, 1, 2), (0, 2, 3)] if not flip else [(0, 2, 1), (0, 3, 2)]
    return np.array(v, np.float32), np.array(t, np.int32)


def light_row(kind, color, p=(0, 0, 0), u=(0, 0, 0), v=(0, 0, 0), radius=0.0):
    row = np.zeros(_core.LIGHT_FLOATS, np.float32)
    row[0] = kind
    row[1:4] = color
    row[4:7], row[7:10], row[10:13] = p, u, v
    row[13] = radius
    return row


def material(lobes=(), emission=(0, 0, 0)):
    """A material row: lobes are (type, (r, g, b), exponent, ior[, texture])."""
    row = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    row[0:3] = emission
    row[3] = len(lobes)
    for i, lobe in enumerate(lobes):
        kind, color, exponent, ior = lobe[:4]
        tex = lobe[4] if len(lobe) > 4 else -1
        base = 4 + _core.LOBE_FLOATS * i
        row[base:base + 8] = (kind, *color, exponent, ior, tex, 0)
    return row


def diffuse(rho):
    rho = (rho,) * 3 if np.isscalar(rho) else rho
    return material([(_core.LOBE_LAMBERT, rho, 0, 1)])


def emitter(radiance):
    radiance = (radiance,) * 3 if np.isscalar(radiance) else radiance
    return material(emission=radiance)


def build(parts, materials, lights=(), camera=None, world=(0, 0, 0), size=(8, 8), **kw):
    """parts: list of (vertices, triangles, material index)."""
    verts, tris, mats = [], [], []
    off = 0
    for v, t, m in parts:
        verts.append(v)
        tris.append(t + off)
        mats.append(np.full(len(t), m, np.int32))
        off += len(v)
    V = np.concatenate(verts) if verts else np.zeros((0, 3), np.float32)
    T = np.concatenate(tris) if tris else np.zeros((0, 3), np.int32)
    TM = np.concatenate(mats) if mats else np.zeros(0, np.int32)
    M = np.array(materials, np.float32).reshape(-1, _core.MATERIAL_FLOATS)
    L = np.array(lights, np.float32).reshape(-1, _core.LIGHT_FLOATS)
    cam = camera if camera is not None else camera_looking_down(1.0, 0.5)
    return _core.Scene(V, T, TM, M, L, cam, np.array(world, np.float32), size[0], size[1], **kw)


def render(scene, width, height, samples, tile=None, sample_start=0):
    out = np.zeros((height, width, 4), np.float32)
    tile = tile or max(width, height)
    for y in range(0, height, tile):
        for x in range(0, width, tile):
            w, h = min(tile, width - x), min(tile, height - y)
            buf = np.empty((h, w, 4), np.float32)
            scene.render_tile(x, y, w, h, sample_start, samples, buf)
            out[y:y + h, x:x + w] = buf
    return out


# ---- shared geometry, cameras and closed forms -----------------------------

def floor(rho=0.5, size=50.0):
    v, t = quad(-size, size, -size, size, 0.0)
    return v, t


def icosphere(subdiv):
    phi = (1 + 5 ** 0.5) / 2
    v = [(-1, phi, 0), (1, phi, 0), (-1, -phi, 0), (1, -phi, 0), (0, -1, phi), (0, 1, phi),
         (0, -1, -phi), (0, 1, -phi), (phi, 0, -1), (phi, 0, 1), (-phi, 0, -1), (-phi, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
         (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    v = [np.array(p, float) / np.linalg.norm(p) for p in v]
    for _ in range(subdiv):
        cache, nf = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = v[a] + v[b]
                v.append(m / np.linalg.norm(m))
                cache[key] = len(v) - 1
            return cache[key]
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return np.array(v, np.float32), np.array(f, np.int32)


def cornell_like(seed=3, **kw):
    parts = [floor() + (0,)]
    v, t = quad(-0.5, 0.5, -0.5, 0.5, 1.0, flip=True)
    parts.append((v, t, 1))
    v, t = quad(-0.2, 0.2, -0.2, 0.2, 0.3)
    parts.append((v, t, 2))
    mats = [diffuse(0.5), emitter(5), diffuse((0.8, 0.2, 0.2))]
    cam = camera_looking_down(2.0, 0.6)
    return build(parts, mats, camera=cam, world=(0.1, 0.2, 0.3), size=(24, 24), seed=seed,
                 max_bounces=4, **kw)


def polygon_irradiance(radiance, corners, p, n):
    """Lambert's formula, E = L/2 sum_i theta_i (n . g_i) (verification.md 3f)."""
    vs = [(np.asarray(c, float) - p) / np.linalg.norm(np.asarray(c, float) - p) for c in corners]
    total = 0.0
    for a, b in zip(vs, vs[1:] + vs[:1]):
        g = np.cross(a, b)
        s = np.linalg.norm(g)
        total += math.atan2(s, a @ b) * (n @ (g / s))
    return radiance / 2.0 * abs(total)


def look_at(eye, target, up=(0, 0, 1), half=0.5, clip_start=1e-3, clip_end=1e6):
    """A camera row: at eye, looking at target, square view plane of half-extent half."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    z = eye - target
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.column_stack([x, y, z, eye])
    return np.concatenate([m.ravel(), [-half, half, -half, half, clip_start, clip_end]]).astype(np.float32)


def frame(n):
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t = np.cross(n, a)
    t /= np.linalg.norm(t)
    return t, np.cross(n, t)


def hemisphere_direction(rng, n, cos_min):
    """A direction around unit n with cos in [cos_min, 1)."""
    t, b = frame(n)
    c = rng.uniform(cos_min, 1.0)
    phi = rng.uniform(0, 2 * math.pi)
    s = math.sqrt(1 - c * c)
    return c * n + s * (math.cos(phi) * t + math.sin(phi) * b)
