"""Blender images -> linear RGB float32 arrays for the core."""

import numpy as np


def srgb_to_linear(c):
    """The sRGB EOTF (IEC 61966-2-1)."""
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def image_rgb(image):
    """(height, width, 3) float32 linear, rows bottom first, or None if the
    image has no pixels (missing file)."""
    texels, srgb = image_texels(image)
    if texels is None or not srgb:
        return texels
    return np.ascontiguousarray(srgb_to_linear(texels.astype(np.float64)), np.float32)


def image_texels(image):
    """(texels, srgb): (height, width, 3) float32, rows bottom first, as the
    core filters them: an 8-bit sRGB image's encoded values with srgb True
    (decoded after filtering, as Cycles), any other image scene linear;
    (None, False) if the image has no pixels (missing file)."""
    if image is None:
        return None, False
    w, h = image.size
    if w == 0 or h == 0 or not image.has_data and not _try_load(image):
        return None, False
    w, h = image.size
    channels = image.channels
    px = np.empty(w * h * channels, np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(h, w, channels)
    if channels >= 3:
        rgb = px[..., :3]
    else:
        rgb = np.repeat(px[..., :1], 3, axis=2)
    # Byte images hold their colour space's encoded values; float images are
    # already scene linear.
    srgb = not image.is_float and image.colorspace_settings.name in ("sRGB", "sRGB OETF")
    return np.ascontiguousarray(rgb, np.float32), srgb


def _try_load(image):
    try:
        image.reload()
        return image.has_data
    except RuntimeError:
        return False
