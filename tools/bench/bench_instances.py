"""Instancing against flattening: memory, export, build and render time of
N geometry-nodes instances of one mesh of about T triangles.

    .venv/bin/python tools/bench/bench_instances.py [--instances 1000] [--triangles 10000]
        [--resolution 64 64] [--spp 4] [--repeats 3] [--markdown]

The scene: a UV sphere of about T triangles (geometry nodes, smooth),
instanced on a cubic grid of N points with a rotation and a non-uniform
scale, over a floor under an area light, seen by a camera framing the grid.
It is exported twice, with instancing (one mesh in object space + N
transforms) and with every instance flattened into world space
(`export_scene(..., instancing=False)`), and each export built into a
`_core.Scene` and rendered. The runs alternate (shared, flat, shared, ...)
and every time is the median of --repeats; memory is `stats()['bytes']`
(everything the core scene owns), exact and load-independent.

Lines:
- export: `export.export_scene` (depsgraph -> numpy) in seconds.
- build: the `_core.Scene(...)` constructor (validation, copies, BVHs), wall
  and process CPU time (one thread builds: CPU time depends less on load).
- --only KIND under `/usr/bin/time -v`: the peak resident memory of one kind,
  export arrays included.
- bytes, triangles: from `stats()`.
- render: `render_tile` of the whole image, one thread; Mrays/s counts every
  ray the integrator traced. The two images agree but for float rounding
  (tests/blender/test_export_instances.py asserts it); the mean is printed.

--markdown ends with the lines as a Markdown table under a header line
(date, machine, Kajiya's commit, Cycles' version), as docs/benchmarks.md
holds it.
"""

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, os.path.join(ROOT, "tests", "blender"))

import bscenes  # noqa: E402  (the tests' scene builders)


def build_scene(bpy, n_instances, n_tris, res):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = 'KAJIYA'
    scene.render.resolution_x, scene.render.resolution_y = res
    k = 1
    while k ** 3 < n_instances:  # the smallest cube grid holding every point, none on another
        k += 1
    pts = [(2.0 * x, 2.0 * y, 2.0 * z + 1.5) for x in range(k) for y in range(k) for z in range(k)][:n_instances]

    def uv_sphere(ng):
        sphere = ng.nodes.new('GeometryNodeMeshUVSphere')
        # A UV sphere of s segments and r rings has 2 s (r - 1) triangles.
        segments = max(3, round(math.sqrt(n_tris)))
        sphere.inputs['Segments'].default_value = segments
        sphere.inputs['Rings'].default_value = max(3, round(n_tris / (2 * segments)) + 1)
        sphere.inputs['Radius'].default_value = 0.7
        return sphere
    bscenes.instance_on_points(bpy, scene, pts, uv_sphere, None, rotation=(0.3, 0.5, 0.1), scale=(1.0, 0.7, 1.3))
    fm = bpy.data.meshes.new("Floor")
    s = 4.0 * k
    fm.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
    scene.collection.objects.link(bpy.data.objects.new("Floor", fm))
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", 'AREA'))
    light.data.energy, light.data.size = 2000.0, 4.0
    light.location = (k, k, 4.0 * k + 4)
    scene.collection.objects.link(light)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (k - 1, -3.0 * k - 4, 2.0 * k + 3)
    cam.rotation_euler = (math.radians(65), 0, 0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--instances", type=int, default=1000)
    p.add_argument("--triangles", type=int, default=10000)
    p.add_argument("--resolution", type=int, nargs=2, default=(64, 64))
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--only", choices=("shared", "flat"),
                   help="one kind only, so the process's peak memory is that kind's")
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    args = p.parse_args()
    import bpy
    import addon
    addon.register()
    from addon import _core, export
    build_scene(bpy, args.instances, args.triangles, args.resolution)
    w, h = args.resolution
    kinds = (args.only,) if args.only else ("shared", "flat")
    times = {k: {"export": [], "build": [], "build_cpu": [], "render": []} for k in kinds}
    info = {}
    for _ in range(args.repeats):
        for kind in kinds:
            depsgraph = bpy.context.evaluated_depsgraph_get()
            t0 = time.perf_counter()
            ex = export.export_scene(None, depsgraph, w, h, instancing=kind == "shared")
            t1 = time.perf_counter()
            a, kw = ex.core_args()
            c1 = time.process_time()
            sc = _core.Scene(*a, **kw, max_bounces=2, seed=1)
            t2 = time.perf_counter()
            times[kind]["build_cpu"].append(time.process_time() - c1)
            out = np.empty((h, w, 4), np.float32)
            st = sc.render_tile(0, 0, w, h, 0, args.spp, out)
            t3 = time.perf_counter()
            times[kind]["export"].append(t1 - t0)
            times[kind]["build"].append(t2 - t1)
            times[kind]["render"].append(t3 - t2)
            info[kind] = (sc.stats(), st["rays"], float(out[..., :3].mean()))
            del sc, ex
    print(f"{args.instances} instances of a {args.triangles}-triangle mesh (about), "
          f"{w}x{h} at {args.spp} spp, medians of {args.repeats}:")
    rows = []
    for kind in reversed(kinds):
        stats, rays, mean = info[kind]
        med = {k: statistics.median(v) for k, v in times[kind].items()}
        rows.append([kind, f"{stats['triangles']:,}", f"{stats['bytes'] / 2**20:.1f}", f"{med['export']:.3f}",
                     f"{med['build']:.3f}", f"{med['build_cpu']:.3f}", f"{med['render']:.2f}",
                     f"{rays / med['render'] / 1e6:.2f}", f"{mean:.5f}"])
        print(f"  {kind:6s}: triangles {stats['triangles']:>10d}  bytes {stats['bytes'] / 2**20:9.1f} MiB  "
              f"export {med['export']:7.3f} s  build {med['build']:7.3f} s (CPU {med['build_cpu']:7.3f} s)  render {med['render']:6.2f} s "
              f"({rays / med['render'] / 1e6:.2f} Mrays/s)  image mean {mean:.5f}")
    if args.markdown:
        import runinfo
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/bench_instances.py")))
        print(f"\n{args.instances} instances of a mesh of about {args.triangles} triangles, {w}×{h} at "
              f"{args.spp} spp, one thread, medians of {args.repeats}.\n")
        print(runinfo.md_table(["export", "triangles", "MiB", "export (s)", "build (s)", "build CPU (s)",
                                "render (s)", "Mrays/s", "image mean"], rows), flush=True)
    addon.unregister()


if __name__ == "__main__":
    main()
