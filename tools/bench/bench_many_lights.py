"""Noise at equal time with many small lights, Kajiya against Cycles (issue 22,
"Many lights"): a grey floor under n point lights (radius 0, or --radius) scattered
over it at random heights and strengths, direct light only, so the image's
noise is the light selection's.

    .venv/bin/python tools/bench/bench_many_lights.py [--lights 200 10000]
        [--time 8] [--resolution 96 96] [--max-bounces 0] [--radius 0] [--out /tmp/many_lights]

For each light count and engine it renders two independent seeds with the
same time limit and prints the samples reached and the relative variance
per pixel, mean over pixels of (A - B)^2 / 2 / (m^2 + 0.01) with m the
8x8-block mean of (A + B) / 2 (compare.py's relMSE, noise only), and the
same times the render time (lower is better: equal-time efficiency). It
also prints the mean ratio of the two engines' images (they render the same
thing). The machine's load moves both engines' times: run it on an idle
machine, or read the efficiency column, which is steadier than either.
"""

import argparse
import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, ROOT)

from compare import BLOCK, LUMA, REL_EPS  # noqa: E402


def make_blend(bpy, n, path, res, radius=0.0, seed=1):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = res
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world = world
    mesh = bpy.data.meshes.new("Floor")
    s = 6.0
    mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
    mat = bpy.data.materials.new("Floor")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    diffuse = nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1)
    mat.node_tree.links.new(diffuse.outputs["BSDF"], nodes["Material Output"].inputs["Surface"])
    mesh.materials.append(mat)
    scene.collection.objects.link(bpy.data.objects.new("Floor", mesh))
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.type = 'ORTHO'
    cam.data.ortho_scale = 10.0
    cam.location = (0, 0, 5)
    scene.collection.objects.link(cam)
    scene.camera = cam
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(0.3, 1.5, n)])
    W = rng.uniform(0.2, 1.0, n) * 200.0 / n * 10.0
    for i in range(n):
        light = bpy.data.lights.new(f"L{i}", 'POINT')
        light.energy = float(W[i])
        light.shadow_soft_size = radius
        ob = bpy.data.objects.new(f"L{i}", light)
        ob.location = tuple(P[i])
        scene.collection.objects.link(ob)
    scene.cycles.use_light_tree = True
    bpy.ops.wm.save_as_mainfile(filepath=path)


def block_mean(img, block=BLOCK):
    h, w = img.shape[:2]
    hb, wb = h // block, w // block
    m = img[:hb * block, :wb * block].reshape(hb, block, wb, block).mean(axis=(1, 3))
    return np.repeat(np.repeat(m, block, 0), block, 1)


def noise(a, b):
    la, lb = a @ LUMA, b @ LUMA
    h, w = (la.shape[0] // BLOCK) * BLOCK, (la.shape[1] // BLOCK) * BLOCK
    la, lb = la[:h, :w], lb[:h, :w]
    m = block_mean(0.5 * (la + lb))
    return float(np.mean((la - lb) ** 2 / 2.0 / (m * m + REL_EPS))), float(la.mean() + lb.mean()) / 2.0


def main(argv):
    p = argparse.ArgumentParser()
    p.add_argument("--lights", type=int, nargs="+", default=[200, 10000])
    p.add_argument("--time", type=float, default=8.0)
    p.add_argument("--resolution", type=int, nargs=2, default=[96, 96])
    p.add_argument("--max-bounces", type=int, default=0)
    p.add_argument("--radius", type=float, default=0.0, help="the lights' radius (soft falloff, Blender's default)")
    p.add_argument("--out", default="/tmp/many_lights")
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    a = p.parse_args(argv)
    import bpy
    import addon
    import compare
    addon.register()
    os.makedirs(a.out, exist_ok=True)
    print(f"{'lights':>7} {'engine':>7} {'spp':>7} {'time_s':>7} {'relvar':>10} {'relvar*t':>10} {'mean':>9}")
    rows = []
    for n in a.lights:
        path = os.path.join(a.out, f"many_{n}.blend")
        make_blend(bpy, n, path, tuple(a.resolution), a.radius)
        ns = argparse.Namespace(resolution=tuple(a.resolution), max_bounces=a.max_bounces, adaptive_threshold=None)
        r = compare.Renderer(bpy, path, ns, a.out)
        means = {}
        for engine in ("KAJIYA", "CYCLES"):
            runs = [r.render(engine, f"{engine}_{n}_{s}", s + 1, 1 << 20, time_limit=a.time) for s in (0, 1)]
            for run in runs:
                os.remove(run["path"])
            v, mean = noise(runs[0]["image"], runs[1]["image"])
            t = 0.5 * (runs[0]["render_time"] + runs[1]["render_time"])
            if not math.isfinite(t):
                t = 0.5 * (runs[0]["wall"] + runs[1]["wall"])
            spp = 0.5 * (runs[0]["spp"] + runs[1]["spp"])
            means[engine] = mean
            print(f"{n:7d} {engine:>7} {spp:7.0f} {t:7.2f} {v:10.3e} {v * t:10.3e} {mean:9.5f}", flush=True)
            rows.append([n, engine.capitalize(), f"{spp:.0f}", f"{t:.2f}", f"{v:.3e}", f"{v * t:.3e}", f"{mean:.5f}"])
        print(f"{n:7d}  mean ratio KAJIYA / CYCLES {means['KAJIYA'] / means['CYCLES']:.4f}", flush=True)
    if a.markdown:
        import runinfo
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/bench_many_lights.py", argv)))
        print(f"\nPoint lights of radius {a.radius} over a grey floor, {a.resolution[0]}×{a.resolution[1]}, "
              f"{a.max_bounces} bounces, {a.time:g} s a render, two seeds each; relvar×t: lower is better.\n")
        print(runinfo.md_table(["lights", "engine", "spp", "time (s)", "relvar", "relvar×t", "mean"], rows), flush=True)


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
