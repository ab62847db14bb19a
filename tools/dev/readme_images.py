"""Renders the thesis's scenes with Kajiya and Cycles and writes the README's
side-by-side images (docs/images/<scene>_kajiya_cycles.png), printing each
render's time. Both engines render the same .blend at the same settings.

    .venv/bin/python tools/dev/readme_images.py [--samples N] [--resolution N] [scene ...]
"""

import argparse
import os
import runpy
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
SCENES = {"cornell_box": {}, "three_spheres": {}, "glass": {"use_caustic_sampling": True}, "showcase": {}}


def render(bpy, blend, engine, res, samples, kajiya_settings, out):
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    scene.render.engine = engine
    scene.render.resolution_x = scene.render.resolution_y = res
    scene.render.resolution_percentage = 100
    scene.kajiya.samples = scene.cycles.samples = samples
    for k, v in kajiya_settings.items():
        setattr(scene.kajiya, k, v)
    im = scene.render.image_settings
    if hasattr(im, "media_type"):
        im.media_type = 'IMAGE'
    im.file_format, im.color_mode, im.color_depth = 'PNG', 'RGBA', '8'
    scene.render.filepath = out
    scene.render.use_file_extension = False
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t0


def pixels(bpy, path):
    img = bpy.data.images.load(path)
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    out = px.reshape(img.size[1], img.size[0], 4)
    bpy.data.images.remove(img)
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenes", nargs="*", default=list(SCENES))
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--resolution", type=int, default=256)
    args = p.parse_args()
    import bpy
    import addon
    addon.register()
    tmp = tempfile.mkdtemp()
    for name in args.scenes:
        blend = os.path.join(tmp, name + ".blend")
        runpy.run_path(os.path.join(ROOT, "scenes", name + ".py"))["main"]([name + ".py", blend])
        if not hasattr(bpy.types.Scene, "kajiya"):
            addon.register()
        imgs, times = [], []
        for engine in ("KAJIYA", "CYCLES"):
            out = os.path.join(tmp, f"{name}_{engine}.png")
            times.append(render(bpy, blend, engine, args.resolution, args.samples, SCENES[name], out))
            imgs.append(pixels(bpy, out))
        gap = np.ones((imgs[0].shape[0], 8, 4), np.float32)
        both = np.concatenate([imgs[0], gap, imgs[1]], axis=1)
        img = bpy.data.images.new(name, both.shape[1], both.shape[0])
        img.pixels.foreach_set(both.ravel())
        img.filepath_raw = os.path.join(ROOT, "docs", "images", f"{name}_kajiya_cycles.png")
        img.file_format = 'PNG'
        img.save()
        print(f"{name}: {args.resolution}x{args.resolution}, {args.samples} spp: "
              f"Kajiya {times[0]:.1f} s, Cycles {times[1]:.1f} s", flush=True)


if __name__ == "__main__":
    main()
