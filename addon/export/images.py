"""Blender images -> float32 arrays for the core: scene-linear RGB, or an
8-bit sRGB image's encoded values for the core to decode after filtering."""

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


def image_texels(image, straight=False):
    """(texels, srgb): (height, width, 3) float32, rows bottom first, as the
    core filters them, or (None, False) if the image has no pixels. An 8-bit
    sRGB image gives its encoded values with srgb True: the core decodes
    after filtering, as Cycles does (svm_image_texture); any other image is
    scene linear. The colour is as Cycles' Image Texture gives it while its
    Alpha output is unused, associated with (multiplied by) alpha, or with
    `straight` (byte images) as it gives it with the Alpha used. Blender's
    float images hold it associated already; a byte image is associated (or
    unassociated) in its encoding, before the decode: colour-only, a
    straight sRGB image gives decode(c a), not decode(c) a. A Channel Packed
    alpha is no part of the colour."""
    px = _pixels(image)
    if px is None:
        return None, False
    channels = px.shape[2]
    if channels >= 3:
        rgb = px[..., :3].astype(np.float64)
    else:
        rgb = np.repeat(px[..., :1], 3, axis=2).astype(np.float64)
    srgb = False
    if not image.is_float:
        mode = _alpha_mode(image)
        a = px[..., 3:4]
        if mode == 'STRAIGHT' and not straight:
            rgb = rgb * a
        elif mode == 'PREMUL' and straight:
            rgb = np.where(a > 0, rgb / np.maximum(a, 1e-30), 0.0)
        # Byte images hold their colour space's encoded values; float images
        # are already scene linear.
        srgb = image.colorspace_settings.name in ("sRGB", "sRGB OETF")
    return np.ascontiguousarray(rgb, np.float32), srgb


def image_rgb(image, straight=False):
    """image_texels decoded: (height, width, 3) float32 scene linear, or None."""
    texels, srgb = image_texels(image, straight)
    if texels is None or not srgb:
        return texels
    return np.ascontiguousarray(srgb_to_linear(texels.astype(np.float64)), np.float32)


def alpha_use(image):
    """How an image's colour goes with its alpha when the Alpha output is
    used: 'divide' (a float image, held associated: the interpolated colour
    over the interpolated alpha, as Cycles), 'straight' (a byte image:
    image_texels(straight=True)) or 'packed' (Channel Packed, or a data
    colour space such as Non-Color: the colour as it is; Cycles'
    ImageTextureNode unassociates neither)."""
    cs = getattr(image, "colorspace_settings", None)
    if getattr(image, "alpha_mode", "STRAIGHT") == 'CHANNEL_PACKED' or getattr(cs, "is_data", False):
        return 'packed'
    return 'divide' if image.is_float else 'straight'


def image_alpha(image):
    """(height, width) float32 alpha, rows bottom first, and how the colour
    goes with it (alpha_use). None if the image has no alpha or Cycles
    ignores it (alpha 1)."""
    mode = _alpha_mode(image) if image is not None else None
    px = _pixels(image) if mode is not None else None
    if px is None:
        return None
    return np.ascontiguousarray(px[..., 3], np.float32), alpha_use(image)


def _try_load(image):
    try:
        image.reload()
        return image.has_data
    except RuntimeError:
        return False


def udim_tiles(image, read):
    """[(tile number, read(tile image))] over a UDIM (tiled) image's tiles,
    in image.tiles' order, read(...) None where a tile has no pixels.
    Blender's Python reads only an image's first tile (Image.pixels), so
    each later tile is read from a copy of the image whose tiles before it
    are removed: Blender loads that tile as its first, from its file, its
    packed data or its generated fill, in its own size and format, as
    Cycles reads it (BlenderImageLoader, one image per tile)."""
    import bpy
    numbers = [t.number for t in image.tiles]
    if not numbers:
        return []
    out = [(numbers[0], read(image))]
    if len(numbers) > 1:
        copy = image.copy()
        try:
            for n in numbers[1:]:
                copy.tiles.remove(copy.tiles[0])
                out.append((n, read(copy) if copy.tiles and copy.tiles[0].number == n else None))
        finally:
            bpy.data.images.remove(copy)
    return out
