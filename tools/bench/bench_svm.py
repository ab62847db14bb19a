"""Shader programs' cost: the thesis scenes paired against a build without
them, and a textured scene's cost per sample beside Cycles'.

    .venv/bin/python tools/bench/bench_svm.py --old OLD.so [--res 64] [--spp 8] [--rounds 9]

OLD.so is a build of addon/core from before the programs, e.g.
    git archive c8e31de addon/core | tar -x -C /tmp/base
    make -s -C /tmp/base/addon/core OUT=/tmp/old.so PYTHON=$PWD/.venv/bin/python

1. Constant materials (the thesis scenes, which export no program): each
   scene is exported once by the add-on and built in both cores; each round
   renders it through the old and the new build in turn (alternating which
   goes first), one thread, timed in the thread's CPU time. Printed: the
   median of the per-round ratios new / old and their interquartile range.
2. A textured scene (tests/blender/test_shader_graph.py's checker floor
   through Mapping, mixed with a white diffuse by Layer Weight) against the
   same scene with constant colours: Kajiya's CPU time per sample (one
   thread) and Cycles' (one thread, the difference of two sample counts'
   wall times over their difference, so that its scene sync drops out).
"""

import argparse
import importlib.machinery
import importlib.util
import os
import runpy
import statistics
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests"), os.path.join(ROOT, "tests", "blender")]


def load_core(path):
    loader = importlib.machinery.ExtensionFileLoader("_core", os.path.abspath(path))
    spec = importlib.util.spec_from_file_location("_core", os.path.abspath(path), loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def exported(bpy, width, height):
    from addon import export
    scene = bpy.context.scene
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), width, height)
    args, kw = ex.core_args()
    kw = {k: v for k, v in kw.items() if not (k == "programs" and v is None)}
    k = scene.kajiya
    kw.update(shadow_rays=k.shadow_rays, max_bounces=k.max_bounces, seed=k.seed, use_mis=k.use_mis,
              branch_rays=k.branch_rays, caustic_fraction=k.caustic_fraction if k.use_caustic_sampling else 0.0)
    return args, kw, ex


def cpu_render(scene, res, spp):
    buf = np.empty((res, res, 4), np.float32)
    c0 = time.thread_time()
    scene.render_tile(0, 0, res, res, 0, spp, buf)
    return time.thread_time() - c0, buf


def paired(bpy, old_core, new_core, res, spp, rounds):
    tmp = tempfile.mkdtemp()
    for name in ("cornell_box", "glass", "three_spheres"):
        path = os.path.join(tmp, f"{name}.blend")
        runpy.run_path(os.path.join(ROOT, "scenes", f"{name}.py"))["main"]([f"{name}.py", path])
        bpy.ops.wm.open_mainfile(filepath=path)
        bpy.context.scene.render.engine = 'KAJIYA'
        args, kw, ex = exported(bpy, res, res)
        assert ex.programs is None, name
        scenes = {"old": old_core.Scene(*args, **kw), "new": new_core.Scene(*args, **kw)}
        times = {"old": [], "new": []}
        images = {}
        for r in range(rounds):
            for which in (("old", "new") if r % 2 == 0 else ("new", "old")):
                t, images[which] = cpu_render(scenes[which], res, spp)
                times[which].append(t)
        same = np.array_equal(images["old"], images["new"])
        ratios = sorted(n / o for n, o in zip(times["new"], times["old"]))
        q = statistics.quantiles(ratios, n=4)
        print(f"{name:14s} old {statistics.median(times['old']):.3f} s  new {statistics.median(times['new']):.3f} s"
              f"  new/old median {statistics.median(ratios):.4f} (IQR {q[0]:.4f}-{q[2]:.4f})"
              f"  images {'identical' if same else 'DIFFER'}")


def textured(bpy, res, spp, rounds):
    import test_shader_graph as T
    from addon import _core as core

    def kajiya_per_sample(constant):
        scene = T._floor_scene(bpy, res, spp, mix_layer_weight=True)
        if constant:
            _constant_colours(bpy)
        args, kw, ex = exported(bpy, res, res)
        assert (ex.programs is None) == constant
        sc = core.Scene(*args, **kw)
        return statistics.median(cpu_render(sc, res, spp)[0] for _ in range(rounds)) / (res * res * spp)

    def cycles_per_sample(constant, lo=spp, hi=4 * spp):
        walls = {}
        for n in (lo, hi):
            scene = T._floor_scene(bpy, res, n, mix_layer_weight=True)
            if constant:
                _constant_colours(bpy)
            scene.render.engine = 'CYCLES'
            scene.render.threads_mode, scene.render.threads = 'FIXED', 1
            scene.cycles.device = 'CPU'
            ts = []
            for _ in range(max(3, rounds // 3)):
                t0 = time.perf_counter()
                bpy.ops.render.render()
                ts.append(time.perf_counter() - t0)
            walls[n] = min(ts)
        return (walls[hi] - walls[lo]) / (res * res * (hi - lo))

    k_tex, k_const = kajiya_per_sample(False), kajiya_per_sample(True)
    c_tex, c_const = cycles_per_sample(False), cycles_per_sample(True)
    print(f"textured floor, {res}x{res}, per sample and pixel, one thread:")
    print(f"  Kajiya  program {k_tex * 1e6:.3f} us  constant {k_const * 1e6:.3f} us  ratio {k_tex / k_const:.3f}")
    print(f"  Cycles  textured {c_tex * 1e6:.3f} us  constant {c_const * 1e6:.3f} us  ratio {c_tex / c_const:.3f}")
    print(f"  Kajiya / Cycles: textured {k_tex / c_tex:.3f}, constant {k_const / c_const:.3f}")


def _constant_colours(bpy):
    """The floor's checker and Layer Weight replaced by their mean values:
    the same lobes, no program."""
    nt = bpy.data.materials["Floor"].node_tree
    for node in list(nt.nodes):
        if node.bl_idname in ("ShaderNodeTexChecker", "ShaderNodeLayerWeight"):
            for out in node.outputs:
                for link in list(out.links):
                    nt.links.remove(link)
    for node in nt.nodes:
        if node.bl_idname == "ShaderNodeMixShader":
            node.inputs["Fac"].default_value = 0.5


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--old", required=True, help="a build of the core without shader programs")
    p.add_argument("--res", type=int, default=64)
    p.add_argument("--spp", type=int, default=8)
    p.add_argument("--rounds", type=int, default=9)
    p.add_argument("--skip-paired", action="store_true")
    p.add_argument("--skip-textured", action="store_true")
    args = p.parse_args(argv)
    import bpy
    import addon
    addon.register()
    from addon import _core as new_core
    old_core = load_core(args.old)
    if not args.skip_paired:
        paired(bpy, old_core, new_core, args.res, args.spp, args.rounds)
    if not args.skip_textured:
        textured(bpy, args.res, args.spp, args.rounds)


if __name__ == "__main__":
    main()
