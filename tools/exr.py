"""Linear EXR in and out through bpy, and an OpenEXR header reader for the
metadata Blender writes: shared by the tools and the tests."""

import struct

import numpy as np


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


def exr_string_attributes(path):
    """The string attributes of an OpenEXR header (name -> value): enough to
    read the metadata Blender writes, without an EXR library."""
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
