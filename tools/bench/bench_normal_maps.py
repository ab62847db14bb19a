"""Shading normals' cost: Kajiya's CPU time per sample and pixel (one
thread) of tests/blender/test_normal_maps.py's sun-lit plane with a plain
Diffuse, a normal-mapped one (an image through a tangent-space Normal Map),
a Bump of a Wave texture (its height compiled three times) and the
Displacement output as bump, beside Cycles' for the same scenes (the
difference of two sample counts' wall times over their difference, so its
scene sync drops out).

    .venv/bin/python tools/bench/bench_normal_maps.py [--res 64] [--spp 16] [--rounds 5]
"""

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests"), os.path.join(ROOT, "tests", "blender")]


def cases(T, bpy):
    def wave(nt):
        w = nt.nodes.new("ShaderNodeTexWave")
        w.inputs["Scale"].default_value = 2.0
        coords = nt.nodes.new("ShaderNodeTexCoord")
        nt.links.new(coords.outputs["UV"], w.inputs["Vector"])
        return w

    def displacement(nt):
        d = nt.nodes.new("ShaderNodeDisplacement")
        nt.links.new(wave(nt).outputs["Fac"], d.inputs["Height"])
        return d
    h = w = 64
    u = (np.arange(w) + 0.5) / w
    g = 0.8 * np.cos(2 * math.pi * 3 * u)[None, :].repeat(h, 0)
    n = np.stack([-g, np.zeros_like(g), np.ones_like(g)], axis=2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return {"plain": (T.plain_diffuse, None), "normal map": (T.normal_mapped(bpy, n), None),
            "wave bump": (T.bumped(wave, distance=0.05), None), "displacement": (T.plain_diffuse, displacement)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=int, default=64)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    import bpy
    import addon
    addon.register()
    import test_normal_maps as T
    from addon import _core as core
    from addon import export
    for name, (surface, disp) in cases(T, bpy).items():
        scene = T.sun_plane_scene(bpy, surface, res=a.res, samples=a.spp, displacement=disp)
        ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), a.res, a.res)
        args, kw = ex.core_args()
        sc = core.Scene(*args, **kw)
        buf = np.empty((a.res, a.res, 4), np.float32)
        ts = []
        for _ in range(a.rounds):
            c0 = time.thread_time()
            sc.render_tile(0, 0, a.res, a.res, 0, a.spp, buf)
            ts.append(time.thread_time() - c0)
        k = statistics.median(ts) / (a.res * a.res * a.spp)
        scene.render.engine = 'CYCLES'
        scene.render.threads_mode, scene.render.threads = 'FIXED', 1
        walls = {}
        for spp in (a.spp, 4 * a.spp):
            scene.cycles.samples = spp
            best = math.inf
            for _ in range(3):
                t0 = time.perf_counter()
                bpy.ops.render.render()
                best = min(best, time.perf_counter() - t0)
            walls[spp] = best
        c = (walls[4 * a.spp] - walls[a.spp]) / (a.res * a.res * 3 * a.spp)
        print(f"{name:13s} Kajiya {k * 1e6:7.3f} us  Cycles {c * 1e6:7.3f} us  Kajiya / Cycles {k / c:.3f}")


if __name__ == "__main__":
    main()
