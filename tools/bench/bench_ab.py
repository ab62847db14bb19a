"""Paired A/B of ray casting between builds of the core (and Embree), in one
process, so that a busy machine's drift falls on every build alike.

    .venv/bin/python tools/bench/bench_ab.py OLD.so NEW.so [MORE.so ...]
        [--synthetic N] [--shape sphere|soup] [--rays R] [--rounds K] [--no-embree]

Each .so is a build of addon/core (e.g. `make -C addon/core OUT=/tmp/old.so
PYTHON=...` on another commit); they are loaded side by side under their
own paths. Every build gets the same scene (tools/bench/bench.py's synthetic
mesh) and the same camera and incoherent rays. First the builds' closest
hits (t and triangle) are compared with the first's: a faster traversal
must find the same hits. Then each round traces the rays once through
every build in turn and once through Embree (embreex, if installed), one
thread, timed in the thread's CPU time; the figures are medians over the
rounds, with the median of the per-round ratios to the first build.
Last, path tracing (Scene.render_tile over the image, --spp samples, one
thread, closest and shadow rays): the images are compared with the first
build's (bit for bit), then timed as the rays are.
"""

import argparse
import importlib.machinery
import importlib.util
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench  # noqa: E402


def load_core(path):
    loader = importlib.machinery.ExtensionFileLoader("_core", os.path.abspath(path))
    spec = importlib.util.spec_from_file_location("_core", os.path.abspath(path), loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return bench.register_core(module)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cores", nargs="+", help="builds of the core (.so)")
    p.add_argument("--synthetic", type=int, default=1000000, metavar="N")
    p.add_argument("--shape", choices=("sphere", "soup"), default="sphere")
    p.add_argument("--rays", type=int, default=1 << 20)
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--no-embree", action="store_true")
    p.add_argument("--resolution", type=int, default=64, help="path tracing: a square image of this side")
    p.add_argument("--spp", type=int, default=4)
    args = p.parse_args(argv)
    names = [os.path.basename(c) for c in args.cores]
    scenes = []
    for path, name in zip(args.cores, names):
        core = load_core(path)
        cargs, ckw, settings, (V, T) = bench.synthetic_scene(core, args.synthetic, args.shape, args.resolution,
                                                             args.resolution)
        c0 = time.thread_time()
        scene = core.Scene(*cargs, **ckw, **settings)
        build = time.thread_time() - c0
        st = scene.stats()
        wide = f", wide {st['bvh_sah_wide']:.2f}" if "bvh_sah_wide" in st else ""
        print(f"{name}: build CPU {build:.3f} s, {st['bvh_nodes']:,} BVH nodes, SAH {st['bvh_sah']:.2f}{wide}, "
              f"{st['bytes'] / st['triangles']:.1f} bytes/triangle")
        scenes.append(scene)
    embree = None
    if not args.no_embree:
        try:
            embree = bench.embree_build(V, T)[0]
        except ImportError:
            print("embreex not installed: no Embree column")
    lo, hi = V.min(0), V.max(0)
    rays = {"camera": bench.camera_rays(np.asarray(cargs[5], np.float32), args.rays),
            "incoherent": bench.incoherent_rays(lo, hi, args.rays)}
    print(f"one thread, CPU time, medians of {args.rounds} rounds; load average {os.getloadavg()[0]:.2f}")
    for kind, (o, d) in rays.items():
        n = len(o)
        t = np.empty(n, np.float32)
        prim = np.empty(n, np.int32)
        hits = []
        for scene in scenes:
            bench.trace_rays(scene, o, d, t, prim)
            hits.append((t.copy(), prim.copy()))
        for name, (tk, pk) in zip(names[1:], hits[1:]):
            dt, dp = int((tk != hits[0][0]).sum()), int((pk != hits[0][1]).sum())
            print(f"  {kind}: {name} vs {names[0]}: " +
                  ("identical hits" if dt == 0 and dp == 0 else f"{dt} t and {dp} triangles differ"))
        times = [[] for _ in scenes]
        etimes = []
        for _ in range(args.rounds):
            for i, scene in enumerate(scenes):
                c0 = time.thread_time()
                bench.trace_rays(scene, o, d, t, prim)
                times[i].append(time.thread_time() - c0)
            if embree is not None:
                c0 = time.thread_time()
                bench.embree_trace(embree, o, d)
                etimes.append(time.thread_time() - c0)
        med = [statistics.median(x) for x in times]
        line = f"  {kind:10s} " + "  ".join(f"{name} {n / m / 1e6:.3f}" for name, m in zip(names, med)) + " Mrays/s"
        if embree is not None:
            e = statistics.median(etimes)
            line += f"  Embree {n / e / 1e6:.3f}; over Embree " + " ".join(f"{e / m:.3f}" for m in med)
        for name, x in zip(names[1:], times[1:]):
            line += f"; {name}/{names[0]} speed {statistics.median(a / b for a, b in zip(times[0], x)):.3f}"
        print(line)
    w = args.resolution
    images, times = [], [[] for _ in scenes]
    for scene in scenes:
        buf = np.empty((w, w, 4), np.float32)
        scene.render_tile(0, 0, w, w, 0, args.spp, buf)
        images.append(buf)
    for name, img in zip(names[1:], images[1:]):
        same = np.array_equal(img, images[0])
        print(f"  path tracing {w}x{w}, {args.spp} spp: {name} vs {names[0]}: " +
              ("bit-identical" if same else f"{int(np.any(img != images[0], axis=2).sum())} pixels differ"))
    buf = np.empty((w, w, 4), np.float32)
    for _ in range(args.rounds):
        for i, scene in enumerate(scenes):
            c0 = time.thread_time()
            scene.render_tile(0, 0, w, w, 0, args.spp, buf)
            times[i].append(time.thread_time() - c0)
    med = [statistics.median(x) for x in times]
    line = "  path tracing " + "  ".join(f"{name} {w * w * args.spp / m / 1e6:.3f}" for name, m in zip(names, med))
    line += " Mpaths/s"
    for name, x in zip(names[1:], times[1:]):
        line += f"; {name}/{names[0]} speed {statistics.median(a / b for a, b in zip(times[0], x)):.3f}"
    print(line)


if __name__ == "__main__":
    main()
