"""What a viewport edit, a navigation and an animation frame cost, in bpy:

    .venv/bin/python tools/bench/bench_viewport.py [--objects N] [--faces F] [--size W H] [--repeats R]
        [--markdown]

A scene of N subdivided-grid objects of about F triangles each (and a light,
a world); the viewport camera looks at them. Lines:

- full export: `ExportCache.export` from nothing (every mesh read);
- incremental export: the same cache after one object moved (the
  depsgraph's updates, as view_update gets them): only it is moved again;
  the reads (export.counts) are printed too, they do not depend on load;
- core scene build: `_core.Scene(...)` of the export (BVH), which an edit's
  restart pays; navigation and resizing pay `Scene.with_camera` only;
- first picture / first full sample: from `ViewportSession.restart` to the
  sparse one-sample picture and to the first full pass, at W x H, after an
  edit (a build) and after navigation (a derived scene).

Times are medians of R runs; the machine's load moves them, the counts not.
--markdown ends with them as a Markdown table under a header line (date,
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


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, default=100)
    ap.add_argument("--faces", type=int, default=2000)
    ap.add_argument("--size", type=int, nargs=2, default=(320, 240))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    args = ap.parse_args(argv)

    import bpy
    import numpy as np

    import addon
    from addon import export
    from addon.export.counts import COUNTS
    from addon.native import _core
    from addon.viewport import ViewCamera, ViewportSession, core_settings

    addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = 'KAJIYA'
    cuts = max(1, int(round((args.faces / 2) ** 0.5)) - 1)
    side = int(np.ceil(np.sqrt(args.objects)))
    for i in range(args.objects):
        bpy.ops.mesh.primitive_grid_add(x_subdivisions=cuts + 1, y_subdivisions=cuts + 1, size=0.8,
                                        location=(i % side - side / 2, i // side - side / 2, 0))
    light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    light.location = (0, 0, 5)
    scene.collection.objects.link(light)
    scene.world = bpy.data.worlds.new("World")
    w, h = args.size
    view_matrix = np.eye(4)
    view_matrix[2, 3] = -2.0 * side
    view = ViewCamera('PERSP', tuple(view_matrix.ravel()), lens=50.0)

    full, incremental, build, derive = [], [], [], []
    reads = None
    moved = bpy.data.objects[0]
    for r in range(args.repeats):
        cache = export.ExportCache()
        dg = bpy.context.evaluated_depsgraph_get()
        t = time.perf_counter()
        exported = cache.export(None, dg, w, h, incremental=True, with_camera=False)
        full.append(time.perf_counter() - t)
        tris = len(exported.triangles)

        def handler(scn, depsgraph):
            COUNTS.clear()
            t0 = time.perf_counter()
            cache.export(None, depsgraph, w, h, incremental=True, with_camera=False)
            incremental.append(time.perf_counter() - t0)
            handler.reads = dict(COUNTS)

        bpy.app.handlers.depsgraph_update_post.append(handler)
        moved.location.z += 0.01
        bpy.context.view_layer.update()
        bpy.app.handlers.depsgraph_update_post.remove(handler)
        reads = handler.reads
        exported.camera = view.camera_row(dg, w, h, [])
        a, kw = exported.core_args()
        t = time.perf_counter()
        base = _core.Scene(*a, **kw)
        build.append(time.perf_counter() - t)
        t = time.perf_counter()
        base.with_camera(exported.camera, w, h)
        derive.append(time.perf_counter() - t)

    settings = core_settings(scene.kajiya, samples=1)
    first, full_pass, nav_first = [], [], []
    session = ViewportSession()
    try:
        for r in range(args.repeats):
            t = time.perf_counter()
            session.restart(exported, settings)
            session.wait(samples=0)
            first.append(time.perf_counter() - t)
            session.wait(samples=1)
            full_pass.append(time.perf_counter() - t)
            t = time.perf_counter()
            session.restart(exported, settings, rebuild=False)  # navigation: the camera only
            session.wait(samples=0)
            nav_first.append(time.perf_counter() - t)
    finally:
        session.stop()

    med = statistics.median
    print(f"scene: {args.objects} objects, {tris} triangles; viewport {w}x{h}, {os.cpu_count()} threads")
    print(f"full export:         {med(full) * 1e3:8.1f} ms")
    print(f"incremental export:  {med(incremental) * 1e3:8.1f} ms   reads: {reads}")
    print(f"core scene build:    {med(build) * 1e3:8.1f} ms")
    print(f"Scene.with_camera:   {med(derive) * 1e3:8.3f} ms")
    print(f"edit: first picture: {med(first) * 1e3:8.1f} ms, first full sample {med(full_pass) * 1e3:.1f} ms")
    print(f"navigation: picture: {med(nav_first) * 1e3:8.1f} ms")
    if args.markdown:
        import runinfo
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/bench_viewport.py", argv)))
        print(f"\n{args.objects} objects, {tris} triangles; viewport {w}×{h}; medians of {args.repeats}.\n")
        read = ", ".join(f"{n} {key[0]} read{'s' if n > 1 else ''}" for key, n in sorted((reads or {}).items()))
        print(runinfo.md_table(["step", "ms"], [
            ["full export", f"{med(full) * 1e3:.1f}"],
            [f"incremental export, one object moved ({read or 'nothing read'})", f"{med(incremental) * 1e3:.1f}"],
            ["core scene build (an edit's restart)", f"{med(build) * 1e3:.1f}"],
            ["Scene.with_camera (navigation)", f"{med(derive) * 1e3:.3f}"],
            ["edit: first picture", f"{med(first) * 1e3:.1f}"],
            ["edit: first full sample", f"{med(full_pass) * 1e3:.1f}"],
            ["navigation: first picture", f"{med(nav_first) * 1e3:.1f}"]]), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
