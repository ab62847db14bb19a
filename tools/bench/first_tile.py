"""Time from pressing Render to the first pixels in the result, Kajiya
against Cycles, on one .blend file (bpy, one process, a median of runs).

    .venv/bin/python tools/bench/first_tile.py scene.blend [--resolution W H] [--runs 5] [--markdown]

Kajiya: from the render operator's call to the end of the first tile's
write into the render result (the moment Blender can show it).
Cycles cannot be observed mid-render from Python, so it gets a bound in its
favour: the whole render of one sample, write included. Its first display
update cannot come earlier than its first sample over the frame (its default
tile is 2048 pixels square, larger than these frames).
--markdown ends with the figures as a Markdown table under a header line
(date, machine, Kajiya's commit, Cycles' version), as docs/benchmarks.md
holds it.
"""

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blend")
    p.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"))
    p.add_argument("--samples", type=int, default=128, help="Kajiya's samples (its first tile does not depend on them)")
    p.add_argument("--runs", type=int, default=5)
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    args = p.parse_args(argv)
    import bpy
    import addon
    from addon.engine import KajiyaRenderEngine
    addon.register()
    first = []
    original = KajiyaRenderEngine._write_tile

    def recording(self, *a, **k):
        original(self, *a, **k)
        if not first:
            first.append(time.perf_counter())
    KajiyaRenderEngine._write_tile = recording

    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend))
    scene = bpy.context.scene
    if args.resolution:
        scene.render.resolution_x, scene.render.resolution_y = args.resolution
        scene.render.resolution_percentage = 100
    scene.kajiya.samples = args.samples
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    times = {"KAJIYA": [], "CYCLES": []}
    for run in range(args.runs + 1):  # the first run of each warms caches (kernels, images)
        for engine in times:
            scene.render.engine = engine
            first.clear()
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            t1 = time.perf_counter()
            if run:
                times[engine].append((first[0] if engine == "KAJIYA" else t1) - t0)
    k, c = statistics.median(times["KAJIYA"]), statistics.median(times["CYCLES"])
    print(f"{os.path.basename(args.blend)} {scene.render.resolution_x}x{scene.render.resolution_y}: "
          f"Kajiya first tile {k * 1000:.0f} ms (runs {min(times['KAJIYA']) * 1000:.0f}-"
          f"{max(times['KAJIYA']) * 1000:.0f}), Cycles one-sample render {c * 1000:.0f} ms "
          f"(runs {min(times['CYCLES']) * 1000:.0f}-{max(times['CYCLES']) * 1000:.0f}), ratio {k / c:.2f}")
    if args.markdown:
        import runinfo
        rows = [["Kajiya", "render call to the first tile in the result"]
                + [f"{x * 1000:.0f}" for x in (k, min(times["KAJIYA"]), max(times["KAJIYA"]))],
                [f"Cycles {bpy.app.version_string}", "the whole render of one sample (a bound in its favour)"]
                + [f"{x * 1000:.0f}" for x in (c, min(times["CYCLES"]), max(times["CYCLES"]))]]
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/first_tile.py", argv)))
        print(f"\n{os.path.basename(args.blend)}, {scene.render.resolution_x}×{scene.render.resolution_y}, "
              f"median of {args.runs} runs after a warm-up; Kajiya/Cycles {k / c:.2f}.\n")
        print(runinfo.md_table(["engine", "what is timed", "median (ms)", "fastest (ms)", "slowest (ms)"], rows),
              flush=True)


if __name__ == "__main__":
    main()
