"""Blender images -> linear RGB float32 arrays for the core."""

import numpy as np


def srgb_to_linear(c):
    """The sRGB EOTF (IEC 61966-2-1)."""
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _pixels(image):
    """(height, width, channels) float32, rows bottom first, or None if the
    image has no pixels (missing file)."""
    if image is None:
        return None
    w, h = image.size
    if w == 0 or h == 0 or not image.has_data and not _try_load(image):
        return None
    w, h = image.size
    px = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(px)
    return px.reshape(h, w, image.channels)


def _alpha_mode(image):
    """How Cycles reads the image's alpha: None if it has none or ignores it
    (alpha 1), else Blender's alpha_mode (STRAIGHT, PREMUL, CHANNEL_PACKED)."""
    if image.channels < 4 or getattr(image, "alpha_mode", "STRAIGHT") == 'NONE':
        return None
    return getattr(image, "alpha_mode", "STRAIGHT")


def image_rgb(image):
    """(height, width, 3) float32 linear, rows bottom first, or None if the
    image has no pixels: the colour as Cycles' Image Texture gives it while
    its Alpha output is unused, associated with (multiplied by) alpha
    (Cycles' image loader associates it; Blender's float images hold it so
    already). A Channel Packed alpha is no part of the colour."""
    px = _pixels(image)
    if px is None:
        return None
    channels = px.shape[2]
    if channels >= 3:
        rgb = px[..., :3]
    else:
        rgb = np.repeat(px[..., :1], 3, axis=2)
    space = image.colorspace_settings.name
    # Byte images hold their colour space's encoded values; float images are
    # already scene linear.
    if not image.is_float and space in ("sRGB", "sRGB OETF"):
        rgb = srgb_to_linear(rgb.astype(np.float64))
    if _alpha_mode(image) == 'STRAIGHT' and not image.is_float:
        rgb = rgb * px[..., 3:4]
    return np.ascontiguousarray(rgb, np.float32)


def image_alpha(image):
    """(height, width) float32 alpha, rows bottom first, and whether the
    colour (image_rgb) is associated with it, or None if the image has no
    alpha or Cycles ignores it (alpha 1)."""
    mode = _alpha_mode(image) if image is not None else None
    px = _pixels(image) if mode is not None else None
    if px is None:
        return None
    return np.ascontiguousarray(px[..., 3], np.float32), mode != 'CHANNEL_PACKED'


def _try_load(image):
    try:
        image.reload()
        return image.has_data
    except RuntimeError:
        return False
