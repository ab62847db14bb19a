"""Seconds per sample per megapixel, Kajiya against Cycles, in one process.

    .venv/bin/python tools/bench/speed.py FILE.blend [--resolution W H] [--samples N]
        [--max-bounces N] [--repeats R] [--markdown]

Both engines render the same file at the same settings (Cycles: box filter
1 px, no denoising, adaptive sampling or clamping; see tools/render.py),
alternating, R times each; the median render time is reported. Render time
is the bpy.ops.render.render call, export and BVH build included.
--markdown ends with the table as Markdown under a header line (date,
machine, Kajiya's commit, Cycles' version), as docs/benchmarks.md holds it.
"""

import argparse
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blend")
    p.add_argument("--resolution", type=int, nargs=2, default=(256, 256))
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--max-bounces", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    args = p.parse_args()

    import bpy
    import addon
    addon.register()
    times = {"KAJIYA": [], "CYCLES": []}
    for _ in range(args.repeats):
        for engine in times:
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend))
            scene = bpy.context.scene
            scene.render.engine = engine
            scene.render.resolution_x, scene.render.resolution_y = args.resolution
            scene.render.resolution_percentage = 100
            scene.render.threads_mode = 'AUTO'
            scene.kajiya.samples = scene.cycles.samples = args.samples
            scene.kajiya.max_bounces = args.max_bounces
            c = scene.cycles
            c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = args.max_bounces
            c.pixel_filter_type, c.filter_width = 'BOX', 1.0
            c.use_denoising = c.use_adaptive_sampling = False
            c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            times[engine].append(time.perf_counter() - t0)
    mp = args.resolution[0] * args.resolution[1] / 1e6
    print(f"{os.path.basename(args.blend)}: {args.resolution[0]}x{args.resolution[1]}, {args.samples} spp, "
          f"{args.max_bounces} bounces, {os.cpu_count()} threads, median of {args.repeats}")
    print(f"{'engine':8} {'time_s':>8} {'s/spp/MP':>10} {'Mpaths/s':>9}")
    for engine, ts in times.items():
        t = statistics.median(ts)
        print(f"{engine:8} {t:8.3f} {t / args.samples / mp:10.4f} {args.samples * mp / t:9.3f}")
    k, c = statistics.median(times["KAJIYA"]), statistics.median(times["CYCLES"])
    print(f"Kajiya/Cycles time ratio: {k / c:.3f}")
    if args.markdown:
        import runinfo
        names = {"KAJIYA": "Kajiya", "CYCLES": f"Cycles {bpy.app.version_string}"}
        rows = []
        for engine, ts in times.items():
            t = statistics.median(ts)
            rows.append([names[engine], f"{t:.3f}", f"{t / args.samples / mp:.3f}", f"{args.samples * mp / t:.3f}"])
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/speed.py")))
        print(f"\n{os.path.basename(args.blend)}, {args.resolution[0]}×{args.resolution[1]}, {args.samples} spp, "
              f"{args.max_bounces} bounces, {os.cpu_count()} threads, median of {args.repeats}; "
              f"Kajiya/Cycles time {k / c:.2f}.\n")
        print(runinfo.md_table(["engine", "time (s)", "s/spp/MP", "Mpaths/s"], rows), flush=True)


if __name__ == "__main__":
    main()
