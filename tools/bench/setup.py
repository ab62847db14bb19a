"""Scene set-up before the first sample, Kajiya against Cycles' sync, in one
bpy process (alternating the engines, a median of runs).

    .venv/bin/python tools/bench/setup.py A.blend [B.blend ...] [--mesh N] [--runs 5]
        [--resolution 128 128] [--samples 4] [--markdown]

Each scene is rendered through `bpy.ops.render.render` (as F12) at 1 and at
1 + S samples (S = --samples), Kajiya and Cycles in turn, after one warm-up
render of each (kernels, images, the first touch of memory). --mesh N adds
the bumpy quad sphere of bench.py --export N (one mesh object, about N
triangles after Blender's triangulation) under a camera and an area light.

What each column measures:
- export: Kajiya's `engine._export` (depsgraph -> numpy arrays) inside the
  render call, wall, and the process's CPU time over it (Blender's own
  threads, which triangulate and evaluate, count too);
- build: from the export's end to the first tile's start: the core Scene
  (validation, copies, BVH build), its statistics and the reports; wall
  and the process's CPU time;
- Kajiya set-up: the render call's start to the first tile's start (export
  and build, and what Blender does before calling the engine);
- set-up from the calls: each engine's 1-sample call less the cost of one
  sample, (t(1 + S) - t(1)) / S. Cycles cannot be observed inside its call;
  for it this is its sync (scene, BVH, device) plus Blender's share, what
  Kajiya's set-up is to be read against, and comparable to it only so;
- 1-sample call: the whole render call of one sample, write included.

Wall times on a busy machine drift within seconds: the medians of --runs
runs are the figures, the spread (fastest-slowest) says how far to trust
them. --markdown ends with the figures as a Markdown table under a header
line (date, machine, Kajiya's commit, Cycles' version), as
docs/benchmarks.md holds them.
"""

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, os.path.join(ROOT, "tools", "bench"))


def mesh_scene(n_tris):
    """The current file emptied, then bench.py's quad sphere of about n_tris
    triangles, a camera looking at it and an area light."""
    import bpy
    from bench import quad_sphere, quad_sphere_mesh, quad_sphere_object
    bpy.ops.wm.read_factory_settings(use_empty=True)
    v, q = quad_sphere(n_tris)
    scene = bpy.context.scene
    obj = quad_sphere_object(bpy, scene, quad_sphere_mesh(bpy, v, q))
    obj.data.materials.append(bpy.data.materials.new("grey"))
    light = bpy.data.objects.new("light", bpy.data.lights.new("light", 'AREA'))
    light.location = (0.0, -2.0, 3.0)
    light.data.energy = 200.0
    scene.collection.objects.link(light)
    return f"a quad sphere of {len(q):,} quads"


class KajiyaClock:
    """Hooks the engine's export and its first tile, to split its render
    call (as first_tile.py does)."""

    def __init__(self):
        from addon.engine import KajiyaRenderEngine
        self.marks = {}
        export, tiles = KajiyaRenderEngine._export, KajiyaRenderEngine._render_tiles
        clock = self

        def timed_export(engine, *a, **k):
            c0, t0 = time.process_time(), time.perf_counter()
            try:
                return export(engine, *a, **k)
            finally:
                clock.marks.update(export=(t0, time.perf_counter()), export_cpu=(c0, time.process_time()))

        def timed_tiles(engine, *a, **k):
            clock.marks.update(tiles=time.perf_counter(), tiles_cpu=time.process_time())
            return tiles(engine, *a, **k)
        KajiyaRenderEngine._export, KajiyaRenderEngine._render_tiles = timed_export, timed_tiles


def render_call(bpy, scene, engine, samples, clock):
    scene.render.engine = engine
    scene.kajiya.samples = samples
    scene.cycles.samples = samples
    clock.marks.clear()
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=False)
    t1 = time.perf_counter()
    out = {"call": t1 - t0}
    if engine == "KAJIYA":
        m = clock.marks
        if "export" not in m or "tiles" not in m:
            sys.exit(f"setup.py: Kajiya did not render ({engine} {samples} spp): see its report")
        (e0, e1), (c0, c1) = m["export"], m["export_cpu"]
        out.update(export=e1 - e0, export_cpu=c1 - c0, build=m["tiles"] - e1, build_cpu=m["tiles_cpu"] - c1,
                   setup=m["tiles"] - t0)
    return out


def measure(bpy, scene, clock, runs, extra):
    """{engine: {figure: [per run]}}: the engines alternate, 1 and 1 + extra samples."""
    res = {"KAJIYA": {}, "CYCLES": {}}
    for run in range(runs + 1):  # the first round warms each engine
        for engine in res:
            one = render_call(bpy, scene, engine, 1, clock)
            more = render_call(bpy, scene, engine, 1 + extra, clock)
            if not run:
                continue
            one["from_calls"] = one["call"] - (more["call"] - one["call"]) / extra
            for k, v in one.items():
                res[engine].setdefault(k, []).append(v)
    return res


def fmt(xs):
    return f"{statistics.median(xs):.3f}"


def spread(xs):
    return f"{min(xs):.3f}-{max(xs):.3f}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blend", nargs="*", help=".blend files")
    p.add_argument("--mesh", type=int, action="append", default=[], metavar="N",
                   help="also a single mesh of about N triangles (bench.py --export's)")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--samples", type=int, default=4, help="S: the second call's extra samples")
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128), metavar=("W", "H"))
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    args = p.parse_args(argv)
    if not args.blend and not args.mesh:
        p.error("give a .blend file or --mesh N")
    import bpy
    import addon
    addon.register()
    clock = KajiyaClock()
    rows = []
    for item in [("blend", os.path.abspath(b)) for b in args.blend] + [("mesh", n) for n in args.mesh]:
        if item[0] == "blend":
            bpy.ops.wm.open_mainfile(filepath=item[1])
            name = os.path.splitext(os.path.basename(item[1]))[0]
        else:
            name = mesh_scene(item[1])
        scene = bpy.context.scene
        scene.render.resolution_x, scene.render.resolution_y = args.resolution
        scene.render.resolution_percentage = 100
        scene.render.use_persistent_data = False
        scene.cycles.use_denoising = False
        scene.cycles.use_adaptive_sampling = False
        scene.kajiya.use_denoising = False
        scene.kajiya.time_limit = 0.0
        faces = sum(len(o.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.polygons)
                    for o in scene.objects if o.type == 'MESH')
        res = measure(bpy, scene, clock, args.runs, args.samples)
        k, c = res["KAJIYA"], res["CYCLES"]
        print(f"{name} ({faces:,} faces) {args.resolution[0]}x{args.resolution[1]}, median of {args.runs}:")
        print(f"  Kajiya export {fmt(k['export'])} s (CPU {fmt(k['export_cpu'])}, runs {spread(k['export'])}), "
              f"build {fmt(k['build'])} s (CPU {fmt(k['build_cpu'])}, runs {spread(k['build'])}), "
              f"set-up {fmt(k['setup'])} s")
        print(f"  set-up from the calls: Kajiya {fmt(k['from_calls'])} s, Cycles {fmt(c['from_calls'])} s "
              f"(runs {spread(c['from_calls'])}); 1-sample call: Kajiya {fmt(k['call'])} s, "
              f"Cycles {fmt(c['call'])} s (runs {spread(c['call'])})", flush=True)
        rows.append([name, f"{fmt(k['export'])} ({fmt(k['export_cpu'])})", f"{fmt(k['build'])} ({fmt(k['build_cpu'])})",
                     fmt(k["setup"]), fmt(k["from_calls"]), fmt(c["from_calls"]), fmt(k["call"]), fmt(c["call"])])
    if args.markdown:
        import runinfo
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/setup.py", argv)))
        print(f"\n{args.resolution[0]}×{args.resolution[1]}, medians of {args.runs} runs after a warm-up, "
              f"seconds of wall time (the process's CPU time in brackets); set-up from the calls = "
              f"t(1 spp) - (t({1 + args.samples} spp) - t(1 spp)) / {args.samples}.\n")
        print(runinfo.md_table(["scene", "Kajiya export (CPU)", "Kajiya build (CPU)", "Kajiya set-up",
                                "Kajiya set-up from the calls", "Cycles sync from the calls",
                                "Kajiya 1-spp call", "Cycles 1-spp call"], rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
