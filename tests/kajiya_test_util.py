"""Helpers for tests: rendering through bpy, reading EXRs, and the
statistics that turn measured noise into tolerances."""

import math
import os
from statistics import NormalDist

import numpy as np


def sidak_z(alpha, m):
    """Two-sided z threshold at family-wise level alpha over m tests (Sidak)."""
    alpha_s = 1.0 - (1.0 - alpha) ** (1.0 / m)
    return NormalDist().inv_cdf(1.0 - alpha_s / 2.0)


def read_exr(bpy, path):
    """(h, w, 4) float32, bottom row first, linear as written."""
    img = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, 4)
    finally:
        bpy.data.images.remove(img)


def set_exr_output(scene, path):
    im = scene.render.image_settings
    if hasattr(im, "media_type"):
        im.media_type = 'IMAGE'
    im.file_format = 'OPEN_EXR'
    im.color_depth = '32'
    im.color_mode = 'RGBA'
    scene.render.use_file_extension = False
    scene.render.filepath = path


def render_to_array(bpy, path, engine=None):
    """Renders the current scene to an EXR at path and reads it back."""
    scene = bpy.context.scene
    if engine:
        scene.render.engine = engine
    set_exr_output(scene, path)
    result = bpy.ops.render.render(write_still=True)
    assert "FINISHED" in result
    assert os.path.isfile(path)
    return read_exr(bpy, path)


def block_means(img, block):
    h, w = img.shape[:2]
    hb, wb = h // block, w // block
    return img[:hb * block, :wb * block, :3].reshape(hb, block, wb, block, 3).mean(axis=(1, 3))


def block_z(a1, a2, b1, b2, block, rel_floor=0.0):
    """z scores of the block means of two renderers, each rendered twice with
    independent seeds. Each pixel's variance comes from its own two
    estimates, (x1 - x2)^2 / 2 per render, so the tolerance is the measured
    noise, not a guess; a block mean's variance is the sum over its pixels."""
    def stats(x1, x2):
        mean = block_means((x1 + x2) / 2.0, block)
        var_pixel_of_mean = (x1[..., :3] - x2[..., :3]) ** 2 / 4.0
        var = block_means(var_pixel_of_mean, block) / (block * block)
        return mean, var
    ma, va = stats(a1, a2)
    mb, vb = stats(b1, b2)
    floor = (rel_floor * np.maximum(np.abs(ma), np.abs(mb))) ** 2
    return (ma - mb) / np.sqrt(np.maximum(va + vb + floor, 1e-30)), ma, mb


def is_finite_image(img):
    return bool(np.all(np.isfinite(img)))


def relative(a, b):
    return abs(a - b) / max(abs(b), 1e-30)


__all__ = ["sidak_z", "read_exr", "set_exr_output", "render_to_array", "block_means", "block_z",
           "is_finite_image", "relative", "math"]


def exr_string_attributes(path):
    """The string attributes of an OpenEXR header (name -> value): enough to
    read the metadata Blender writes, without an EXR library."""
    import struct
    data = open(path, "rb").read(1 << 16)
    assert data[:4] == b"\x76\x2f\x31\x01", "not an OpenEXR file"
    pos, attrs = 8, {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        name, kind = data[pos:name_end].decode(), data[name_end + 1:type_end].decode()
        (size,) = struct.unpack("<i", data[type_end + 1:type_end + 5])
        value = data[type_end + 5:type_end + 5 + size]
        if kind == "string":
            attrs[name] = value.decode("utf-8", "replace")
        pos = type_end + 5 + size
    return attrs
