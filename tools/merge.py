"""Merges EXRs rendered by Kajiya from disjoint sample ranges of one frame
(same file, same seed, Sample Offset set per machine, as a render farm such
as Flamenco would split it) into the image one machine would have made.

    .venv/bin/python tools/merge.py PART.exr [PART.exr ...] --out MERGED.exr

Each part's pixels are the mean of its samples; the merge is their mean
weighted by each part's sample count, read from its `Kajiya Samples`
metadata. A sample's random numbers depend only on its index, so the result
equals the single render up to float rounding. The sample ranges must not
overlap (checked from `Kajiya Sample Offset`).
"""

import argparse
import os
import sys

import numpy as np

from exr import exr_string_attributes, read_exr


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("parts", nargs="+")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    import bpy

    total, acc, ranges, size = 0.0, None, [], None
    for path in args.parts:
        meta = exr_string_attributes(path)
        if "Kajiya Samples" not in meta:
            sys.exit(f"merge.py: {path} has no 'Kajiya Samples' metadata: not a Kajiya render")
        n = float(meta["Kajiya Samples"])
        offset = int(meta.get("Kajiya Sample Offset", "0"))
        ranges.append((offset, offset + n, path))
        img = read_exr(bpy, path).astype(np.float64)
        if size is None:
            size, acc = img.shape, np.zeros(img.shape)
        elif img.shape != size:
            sys.exit(f"merge.py: {path} is {img.shape[1]}x{img.shape[0]}, the first part {size[1]}x{size[0]}")
        acc += img * n
        total += n
    ranges.sort()
    for (a0, a1, pa), (b0, b1, pb) in zip(ranges, ranges[1:]):
        if b0 < a1:
            sys.exit(f"merge.py: sample ranges of {pa} [{a0:g}, {a1:g}) and {pb} [{b0:g}, {b1:g}) overlap")
    # Alpha too (transparent film): EXRs hold premultiplied colour, so the
    # sample-weighted mean of every channel is the one render's.
    merged = (acc / total).astype(np.float32)
    h, w = size[:2]
    image = bpy.data.images.new("merged", w, h, alpha=True, float_buffer=True)
    image.pixels.foreach_set(merged.ravel())
    image.filepath_raw = os.path.abspath(args.out)
    image.file_format = 'OPEN_EXR'
    scene = bpy.context.scene
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth, settings.color_mode = 'OPEN_EXR', '32', 'RGBA'
    image.save_render(os.path.abspath(args.out), scene=scene)
    print(f"merged {len(args.parts)} parts, {total:g} samples -> {args.out}")


if __name__ == "__main__":
    main()
