"""Render a .blend file through bpy, like `blender -b FILE -E ENGINE -o OUT -f 1`.

Usage:
    python tools/render.py FILE.blend --engine KAJIYA|CYCLES [--samples N]
        [--resolution W H] [--max-bounces N] [--seed N] [--threads N]
        [--time-limit SECONDS] [--noise-threshold X] --out FILE.exr|.png

With --time-limit or --noise-threshold, --samples is the cap.

The last line printed to stdout is `time_s=<seconds>` (wall time of the
render call only).
"""

import argparse
import os
import sys
import time

from exr import set_exr_output

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

ENGINES = ("KAJIYA", "CYCLES")
FORMATS = {".exr": "OPEN_EXR", ".png": "PNG"}


def fail(msg, code=2):
    sys.stdout.flush()
    sys.stderr.write(f"render.py: error: {msg}\n")
    sys.stderr.flush()
    sys.exit(code)


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blend", help="input .blend file")
    p.add_argument("--engine", required=True, type=str.upper,
                   help="render engine: KAJIYA or CYCLES")
    p.add_argument("--samples", type=int)
    p.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    p.add_argument("--max-bounces", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--threads", type=int)
    p.add_argument("--sample-offset", type=int, help="skip this many samples (Kajiya; Cycles' sample_offset)")
    p.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop after this many seconds (--samples becomes the cap)")
    p.add_argument("--noise-threshold", type=float, metavar="X",
                   help="adaptive sampling: stop each pixel at relative error X (--samples becomes the cap)")
    p.add_argument("--out", required=True, help="output image (.exr or .png)")
    return p.parse_args(argv)


def load_kajiya():
    if REPO_ROOT not in sys.path:
        sys.path.insert(0, REPO_ROOT)
    try:
        import addon  # noqa: F401  (the Kajiya add-on package)
    except ImportError as e:
        fail(f"cannot import the Kajiya add-on package 'addon' from {REPO_ROOT}: {e}")
    if not hasattr(addon, "register"):
        fail(f"the 'addon' package at {REPO_ROOT} has no register() function")
    addon.register()


def apply_overrides(scene, engine, args):
    if engine == "CYCLES":
        c = scene.cycles
        if args.samples is not None:
            c.samples = args.samples
        if args.max_bounces is not None:
            n = args.max_bounces
            c.max_bounces = n
            c.diffuse_bounces = n
            c.glossy_bounces = n
            c.transmission_bounces = n
            c.volume_bounces = n
            c.transparent_max_bounces = n
        if args.seed is not None:
            c.seed = args.seed
    else:  # KAJIYA
        k = getattr(scene, "kajiya", None)
        if k is None:
            fail("scene.kajiya properties not registered by the add-on")
        for attr, val in (("samples", args.samples),
                          ("max_bounces", args.max_bounces),
                          ("seed", args.seed)):
            if val is None:
                continue
            if not hasattr(k, attr):
                fail(f"scene.kajiya has no property '{attr}'")
            setattr(k, attr, val)

    if args.time_limit is not None or args.noise_threshold is not None:
        if engine == "CYCLES":
            if args.time_limit is not None:
                scene.cycles.time_limit = args.time_limit
            if args.noise_threshold is not None:
                scene.cycles.use_adaptive_sampling = True
                scene.cycles.adaptive_threshold = args.noise_threshold
        else:
            if args.time_limit is not None:
                scene.kajiya.time_limit = args.time_limit
            if args.noise_threshold is not None:
                scene.kajiya.use_adaptive_sampling = True
                scene.kajiya.adaptive_threshold = args.noise_threshold

    if args.sample_offset is not None:
        (scene.cycles if engine == "CYCLES" else scene.kajiya).sample_offset = args.sample_offset

    if args.threads is not None:
        scene.render.threads_mode = 'FIXED'
        scene.render.threads = args.threads

    if args.resolution is not None:
        scene.render.resolution_x, scene.render.resolution_y = args.resolution
        scene.render.resolution_percentage = 100


def set_output(scene, out_path, ext):
    set_exr_output(scene, out_path)
    im = scene.render.image_settings
    if ext == ".exr":
        im.exr_codec = 'ZIP'
    else:
        im.file_format, im.color_depth = 'PNG', '8'


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)

    engine = args.engine
    if engine not in ENGINES:
        fail(f"unknown engine '{args.engine}' (expected one of {', '.join(ENGINES)})")

    blend = os.path.abspath(args.blend)
    if not os.path.isfile(blend):
        fail(f"input file not found: {blend}")

    out_path = os.path.abspath(args.out)
    ext = os.path.splitext(out_path)[1].lower()
    if ext not in FORMATS:
        fail(f"unsupported output extension '{ext}' (use .exr or .png)")
    os.makedirs(os.path.dirname(out_path), exist_ok=True)

    import bpy

    bpy.ops.wm.open_mainfile(filepath=blend)
    if engine == "KAJIYA":
        load_kajiya()

    scene = bpy.context.scene
    try:
        scene.render.engine = engine
    except TypeError as e:
        fail(f"cannot select render engine '{engine}': {e}")
    if scene.render.engine != engine:
        fail(f"render engine '{engine}' is not registered")
    if scene.camera is None:
        fail("scene has no active camera")

    apply_overrides(scene, engine, args)
    set_output(scene, out_path, ext)

    sys.stdout.flush()
    t0 = time.perf_counter()
    result = bpy.ops.render.render(write_still=True)
    dt = time.perf_counter() - t0

    if "FINISHED" not in result:
        fail(f"render failed: {result}")
    if not os.path.isfile(out_path):
        fail(f"render finished but output was not written: {out_path}")

    sys.stdout.flush()
    print(f"time_s={dt:.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
