"""Small scenes built directly as core arrays, without Blender."""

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
