"""X Window Dump (`xwd`) files to PNG, and the few image checks the GUI
screenshots need (tools/dev/screenshots.sh, tests/binary/test_gui.py).

    python tools/dev/xwd.py IN.xwd OUT.png [--crop X Y W H]

Reads the TrueColor ZPixmap dumps an X server with a 24- or 32-bit visual
writes (Xvfb's `-screen 0 WxHx24`): the XWDFileHeader is 25 big-endian
CARD32s (X11's XWDFile.h), then the window name, then `ncolors` 12-byte
colormap entries, then `height` rows of `bytes_per_line` bytes, each pixel
`bits_per_pixel` wide in the file's `byte_order`, its channels given by the
red/green/blue masks. Writes 8-bit RGB PNG with zlib alone. Needs numpy.
"""

import argparse
import struct
import sys
import zlib

import numpy as np

HEADER_FIELDS = (
    "header_size", "file_version", "pixmap_format", "pixmap_depth", "pixmap_width",
    "pixmap_height", "xoffset", "byte_order", "bitmap_unit", "bitmap_bit_order",
    "bitmap_pad", "bits_per_pixel", "bytes_per_line", "visual_class", "red_mask",
    "green_mask", "blue_mask", "bits_per_rgb", "colormap_entries", "ncolors",
    "window_width", "window_height", "window_x", "window_y", "window_bdrwidth",
)
ZPIXMAP, TRUECOLOR, DIRECTCOLOR = 2, 4, 5


def read_xwd(path):
    """An XWD file as an (height, width, 3) uint8 RGB array."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 100:
        raise ValueError(f"{path}: not an XWD file ({len(data)} bytes)")
    h = dict(zip(HEADER_FIELDS, struct.unpack(">25I", data[:100])))
    if h["file_version"] != 7 or h["pixmap_format"] != ZPIXMAP:
        raise ValueError(f"{path}: XWD version {h['file_version']}, format {h['pixmap_format']}: "
                         "only version 7 ZPixmap is read")
    if h["visual_class"] not in (TRUECOLOR, DIRECTCOLOR) or h["bits_per_pixel"] not in (24, 32):
        raise ValueError(f"{path}: visual class {h['visual_class']}, {h['bits_per_pixel']} bits per "
                         "pixel: only 24/32-bit TrueColor is read")
    width, height, bpl = h["pixmap_width"], h["pixmap_height"], h["bytes_per_line"]
    bpp = h["bits_per_pixel"] // 8
    start = h["header_size"] + 12 * h["ncolors"]
    end = start + bpl * height
    if len(data) < end:
        raise ValueError(f"{path}: truncated ({len(data)} bytes, {end} expected)")
    rows = np.frombuffer(data, np.uint8, bpl * height, start).reshape(height, bpl)
    px = rows[:, :width * bpp].reshape(height, width, bpp).astype(np.uint32)
    # byte_order 0 is LSBFirst: byte i of a pixel holds bits 8i..8i+7.
    order = range(bpp) if h["byte_order"] == 0 else range(bpp - 1, -1, -1)
    value = np.zeros((height, width), np.uint32)
    for shift, i in enumerate(order):
        value |= px[..., i] << np.uint32(8 * shift)
    out = np.empty((height, width, 3), np.uint8)
    for c, mask in enumerate((h["red_mask"], h["green_mask"], h["blue_mask"])):
        if mask == 0:
            raise ValueError(f"{path}: empty colour mask")
        low = (mask & -mask).bit_length() - 1
        bits = bin(mask).count("1")
        channel = (value & np.uint32(mask)) >> np.uint32(low)
        out[..., c] = (channel * 255 // ((1 << bits) - 1)).astype(np.uint8)
    return out


def write_png(path, rgb):
    """An (height, width, 3) uint8 array as an 8-bit RGB PNG (PNG spec, ISO/IEC 15948)."""
    rgb = np.ascontiguousarray(rgb, np.uint8)
    height, width = rgb.shape[:2]
    raw = np.zeros((height, 1 + 3 * width), np.uint8)  # filter type 0 (None) per row
    raw[:, 1:] = rgb.reshape(height, 3 * width)

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    png = (b"\x89PNG\r\n\x1a\n"
           + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
           + chunk(b"IEND", b""))
    with open(path, "wb") as f:
        f.write(png)


def crop(rgb, x, y, w, h):
    """The rectangle at (x, y) from the top left, clipped to the image."""
    H, W = rgb.shape[:2]
    x0, y0 = max(0, x), max(0, y)
    x1, y1 = min(W, x + w), min(H, y + h)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"crop {x} {y} {w} {h} is outside the {W}x{H} image")
    return rgb[y0:y1, x0:x1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("xwd")
    ap.add_argument("png")
    ap.add_argument("--crop", nargs=4, type=int, metavar=("X", "Y", "W", "H"))
    a = ap.parse_args(argv)
    rgb = read_xwd(a.xwd)
    if a.crop:
        rgb = crop(rgb, *a.crop)
    write_png(a.png, rgb)
    print(f"{a.png}: {rgb.shape[1]}x{rgb.shape[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
