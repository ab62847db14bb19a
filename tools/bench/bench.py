"""Throughput of Kajiya's core: BVH build, memory, ray casting, path tracing,
thread scaling, and (with `embreex` installed) the same rays through Embree.

    .venv/bin/python tools/bench/bench.py FILE.blend            [options]
    .venv/bin/python tools/bench/bench.py --synthetic N          [options]

    --shape sphere|soup   synthetic mesh: a bumpy cube-sphere of N triangles
                          (default) or N random small triangles in a cube;
                          both over a 2-triangle floor, lit by one area light
    --rays R              rays per ray-cast test (default 1048576)
    --resolution W H      image of the path-tracing test (default 256 256: 64 tiles of 32 px)
    --spp S               samples per pixel of the path-tracing test (default 4)
    --threads T           "all threads" (default os.cpu_count())
    --no-embree           skip Embree even when installed
    --json FILE           also write every figure as JSON
    --scaling             instead: build and trace the sphere at 10^3..10^6 triangles
                          (same shape, same camera, same rays: only the density grows)
    --export N            instead: a bpy mesh of about N triangles (quads, Blender's own
                          triangulation): time export.export_scene and the core Scene
    --markdown            end with the figures as Markdown tables under a header line
                          (date, machine, Kajiya's commit, Cycles' version), as
                          docs/benchmarks.md holds them

What each line measures:
- export: `export.export_scene` (Blender depsgraph -> numpy), .blend only.
- BVH build: the `_core.Scene(...)` constructor (validation, copies, binned
  SAH BVH), the best of --build-repeats (default 5, as Embree's one-CPU
  build below: a build is a fifth of a second, and this machine's speed
  moves within seconds), and the first (cold: the process's first touch of
  that much fresh memory);
  Mtris/s = triangles / the best time (wall), and its CPU time (the
  thread's own, which a busy machine inflates less). SAH: the tree's cost
  (1 per node visited, 1 per triangle tested, relative to the root box) of
  the binary splits the build makes, and of the wide tree (4- or 8-wide) made of them
  (one visit there tests 4 or 8 boxes, so the two are not comparable).
  BVH nodes: the wide tree's, 128 bytes each (4-wide) or 256 (8-wide).
- memory: `stats()['bytes']` (everything the core scene owns) per triangle.
- camera rays: a pinhole grid of sqrt(R) x sqrt(R) rays through the scene's
  camera (.blend) or a camera framing the scene's bounds (synthetic).
  incoherent rays: origins uniform in the bounding box, directions uniform on
  the sphere. Closest hit via `_core.testing.trace_rays`, which releases the GIL: the
  all-thread figure splits the batch into 16 T slices handed to T threads of a
  ThreadPoolExecutor as they free up. Scaling T/1 (rays and paths): the
  median of 11 alternating one-thread and T-thread runs' time ratios, not a
  ratio of best times (the machine's speed drifts within seconds); the ray
  pairs write into the same output arrays each time (no page faults).
- cached: the camera-ray test on the sphere at 1,000 triangles, whose tree
  and triangles stay in each core's caches, its scaling pairs taken in turn
  with the camera test's: the T-thread ceiling this machine gives the same
  code at that moment, which the camera test's scaling is to be read
  against (docs/benchmarks.md).
- path samples: `Scene.render_tile` over the image in 32x32 tiles, one thread
  vs T threads; Mpaths/s = pixel samples per second, Mrays/s counts every ray
  the integrator traced (camera, shadow, bounce).
- Embree: the same rays through `embreex` (Embree 4, rtcIntersect1 one ray at
  a time, one Python call, so one thread); its BVH build is Embree's own
  (TBB, may use every core), and again on one CPU (a child process pinned
  to it, timing the commit alone, at embreex's default build quality), the
  reference for Kajiya's build, which from 65,536 triangles builds the
  root's subtrees on every core (the speed-up says so). Agreement: the fraction of rays on
  which both agree hit vs miss, the fraction of those hits on the same
  triangle (shared edges and coplanar faces may differ), and the relative t
  difference where both hit (its max is dominated by rays whose origin lies within ~1e-4 of a
  surface; the 99.9th percentile is the typical agreement).

Each timing is the best of --repeats runs (default 2) after one warm-up call
(the build: the best of --build-repeats, the first of them cold); the T-thread
ones (and the cached test's one-thread one), the best of the scaling's 11 pairs.
One-thread ray figures are also given in CPU time (time.thread_time of the
calling thread: Embree's rtcIntersect1 loop runs there too).
"""

import argparse
import json
import math
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
import runinfo  # noqa: E402  (the --markdown header)


# ---- scenes --------------------------------------------------------------------------------

def cube_sphere(n_tris):
    """A closed, bumpy sphere of about n_tris triangles: six k x k grids of a
    cube projected on the unit sphere, displaced by a smooth function of
    position (so the duplicated seam vertices stay welded)."""
    k = max(1, int(round(math.sqrt(n_tris / 12.0))))
    s = np.linspace(-1.0, 1.0, k + 1)
    a, b = np.meshgrid(s, s, indexing="ij")
    a, b = a.ravel(), b.ravel()
    one = np.ones_like(a)
    faces = [(one, a, b), (-one, b, a), (b, one, a), (a, -one, b), (a, b, one), (b, a, -one)]
    idx = np.arange((k + 1) * (k + 1)).reshape(k + 1, k + 1)
    q00, q10, q01, q11 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    base = np.concatenate([np.stack([q00, q10, q11], 1), np.stack([q00, q11, q01], 1)])
    verts, tris = [], []
    for f, (x, y, z) in enumerate(faces):
        verts.append(np.stack([x, y, z], 1))
        tris.append(base + f * len(a))
    v = np.concatenate(verts)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    x, y, z = v.T
    r = 1.0 + 0.08 * np.sin(9 * x + 1) * np.sin(11 * y + 2) * np.sin(13 * z + 3) \
        + 0.02 * np.sin(37 * x) * np.sin(41 * y) * np.sin(43 * z)
    return (v * r[:, None]).astype(np.float32), np.concatenate(tris).astype(np.int32)


def triangle_soup(n_tris, seed=1):
    """n_tris random triangles in [-1, 1]^3, each about 4/n^(1/3) across."""
    rng = np.random.default_rng(seed)
    size = 2.0 / max(n_tris, 1) ** (1.0 / 3.0) * 2.0
    c = rng.uniform(-1, 1, (n_tris, 1, 3))
    v = c + rng.uniform(-0.5, 0.5, (n_tris, 3, 3)) * size
    return v.reshape(-1, 3).astype(np.float32), np.arange(3 * n_tris, dtype=np.int32).reshape(-1, 3)


def look_at_camera(core, eye, target, half_tan, aspect=1.0):
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    right = np.cross(f, (0.0, 0.0, 1.0))
    if np.linalg.norm(right) < 1e-6:
        right = np.cross(f, (0.0, 1.0, 0.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    rot = np.stack([right, up, -f], 1)  # columns: the camera's x, y, z in the world
    m = np.concatenate([rot, np.asarray(eye, float)[:, None]], 1).ravel()
    hx, hy = half_tan * max(aspect, 1.0), half_tan / min(aspect, 1.0)
    cam = np.zeros(getattr(core, "CAMERA_FLOATS", 18), np.float32)
    cam[:18] = [*m, -hx, hx, -hy, hy, 1e-4, 1e6]
    return cam


def synthetic_scene(core, n_tris, shape, width, height):
    v, t = cube_sphere(n_tris) if shape == "sphere" else triangle_soup(n_tris)
    lo, hi = v.min(0), v.max(0)
    fz = lo[2] - 0.05 * (hi[2] - lo[2])
    e = 0.75 * float(np.max(hi - lo))
    floor_v = np.array([(-e, -e, fz), (e, -e, fz), (e, e, fz), (-e, e, fz)], np.float32)
    floor_t = np.array([(0, 1, 2), (0, 2, 3)], np.int32) + len(v)
    V = np.concatenate([v, floor_v])
    T = np.concatenate([t, floor_t])
    TM = np.zeros(len(T), np.int32)
    TM[-2:] = 1
    M = np.zeros((2, core.MATERIAL_FLOATS), np.float32)
    for i, rho in enumerate((0.7, 0.5)):
        M[i, 3] = 1
        M[i, 4:8] = (core.LOBE_LAMBERT, rho, rho, rho)
        M[i, 9] = 1.0  # ior
        M[i, 10] = -1  # no texture
    L = np.zeros((1, core.LIGHT_FLOATS), np.float32)
    top = hi[2] + 1.0
    L[0, 0] = core.LIGHT_RECT
    L[0, 1:4] = 20.0
    L[0, 4:7] = (0.0, 0.0, top)
    L[0, 7:10] = (0.5, 0.0, 0.0)
    L[0, 10:13] = (0.0, -0.5, 0.0)  # u x v points down
    # The camera frames the mesh's bounding sphere (the floor only shows around it).
    centre = (lo + hi) / 2.0
    radius = float(np.linalg.norm(hi - lo)) / 2.0
    d = np.array([0.3, -1.0, 0.6])
    d /= np.linalg.norm(d)
    dist = 2.5 * radius
    cam = look_at_camera(core, centre + dist * d, centre, math.tan(math.asin(radius / dist)), width / height)
    args = (V.ravel(), T.ravel(), TM, M.ravel(), L.ravel(), cam, np.array([0.1, 0.1, 0.1], np.float32),
            width, height)
    return args, {}, {"max_bounces": 8}, (V, T)


def blend_scene(path, width, height):
    """Opens the .blend, registers the add-on, exports. Returns the core
    module, the Scene arguments, the export time and the settings."""
    import bpy
    sys.path.insert(0, ROOT)
    import addon
    addon.register()
    from addon import _core as core, export
    register_core(core)
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path))
    scene = bpy.context.scene
    depsgraph = bpy.context.evaluated_depsgraph_get()
    t0 = time.perf_counter()
    ex = export.export_scene(None, depsgraph, width, height)
    t_export = time.perf_counter() - t0
    args, kw = ex.core_args()
    k = scene.kajiya
    settings = dict(shadow_rays=k.shadow_rays, max_bounces=k.max_bounces, seed=k.seed, use_mis=k.use_mis,
                    branch_rays=k.branch_rays,
                    caustic_fraction=k.caustic_fraction if k.use_caustic_sampling else 0.0, clamp=k.sample_clamp)
    V = np.asarray(ex.vertices, np.float32).reshape(-1, 3)
    T = np.asarray(ex.triangles, np.int32).reshape(-1, 3)
    return core, args, kw, settings, (V, T), t_export, ex.warnings


# ---- rays ----------------------------------------------------------------------------------

def camera_rays(cam, n):
    """A pinhole grid of about n rays through the camera's view plane."""
    side = max(1, int(math.isqrt(n)))
    m = np.asarray(cam[:12], np.float64).reshape(3, 4)
    l, r, b, t = (float(x) for x in cam[12:16])
    xs = l + (r - l) * (np.arange(side) + 0.5) / side
    ys = b + (t - b) * (np.arange(side) + 0.5) / side
    x, y = np.meshgrid(xs, ys)
    x, y = x.ravel(), y.ravel()
    ortho = len(cam) > 18 and cam[18] == 1.0
    if ortho:
        o_cam = np.stack([x, y, np.zeros_like(x)], 1)
        d_cam = np.tile((0.0, 0.0, -1.0), (len(x), 1))
    else:
        o_cam = np.zeros((len(x), 3))
        d_cam = np.stack([x, y, -np.ones_like(x)], 1)
    o = o_cam @ m[:, :3].T + m[:, 3]
    d = d_cam @ m[:, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def incoherent_rays(lo, hi, n, seed=7):
    rng = np.random.default_rng(seed)
    o = rng.uniform(lo, hi, (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def _cpu_best(fn, repeats):
    """Best wall and best thread-CPU time of fn over repeats runs after a warm-up."""
    fn()
    wall = cpu = math.inf
    for _ in range(repeats):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.thread_time() - c0)
    return wall, cpu


def best_time(fn, repeats):
    fn()  # warm-up: page faults, caches, thread start
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def paired_scaling(tests, pairs):
    """For each (one, many) of tests: (the median over `pairs` alternations
    of one thread's time / T threads', the best one-thread and the best
    T-thread time). The machine's speed drifts within seconds here (single
    2T/1T pairs of the same work range 1.65-2.4), and best-of times taken
    apart pair a lucky one-thread run with an unlucky T-thread one, or the
    reverse; several tests take their pairs in turn, round by round, so
    that all see the same machine. The caller has warmed them up."""
    ratios, best_one, best_many = [[] for _ in tests], [math.inf] * len(tests), [math.inf] * len(tests)
    for _ in range(pairs):
        for k, (one, many) in enumerate(tests):
            t0 = time.perf_counter()
            one()
            t1 = time.perf_counter() - t0
            t0 = time.perf_counter()
            many()
            tn = time.perf_counter() - t0
            best_one[k] = min(best_one[k], t1)
            best_many[k] = min(best_many[k], tn)
            ratios[k].append(t1 / tn)
    return [(statistics.median(r), b1, bn) for r, b1, bn in zip(ratios, best_one, best_many)]


SCALING_PAIRS = 11
CACHED_TRIS = 1000
TRACE_SLICES_PER_THREAD = 16


# The test-only module of each loaded core build, by its Scene type:
# bench_ab.py loads several builds side by side (register_core).
TESTING = {}


def register_core(core):
    TESTING[core.Scene] = getattr(core, "testing", None)
    return core


def trace_rays(scene, o, d, t, p):
    """Closest hits (_core.testing.trace_rays; builds older than that
    submodule had it as Scene.trace_rays)."""
    testing = TESTING.get(type(scene))
    if testing is None:
        return scene.trace_rays(o, d, t, p)
    return testing.trace_rays(scene, o, d, t, p)


def trace(scene, o, d, threads, pool, out=None):
    """Closest hits (t, prim) of the rays, into `out` if given (the scaling
    pairs reuse theirs: fresh outputs are page-faulted in by the tracing
    threads, and on the 1M-triangle sphere's camera rays two runs measured
    1.92 and 1.85 with reused outputs, 1.77 and 1.81 with fresh ones)."""
    n = len(o)
    t, p = out if out is not None else (np.empty(n, np.float32), np.empty(n, np.int32))
    if threads <= 1:
        trace_rays(scene, o, d, t, p)
        return t, p
    # Many slices handed out as threads free up, the way render tiles are: T equal slices
    # would measure the batch's imbalance (the camera grid's halves differ by 8% in cost
    # on the synthetic sphere), not the core's scaling.
    cuts = np.linspace(0, n, TRACE_SLICES_PER_THREAD * threads + 1).astype(int)
    list(pool.map(lambda ab: trace_rays(scene, o[ab[0]:ab[1]], d[ab[0]:ab[1]], t[ab[0]:ab[1]], p[ab[0]:ab[1]]),
                  zip(cuts[:-1], cuts[1:])))
    return t, p


def render(scene, width, height, spp, threads, pool, tile=32):
    tiles = [(x, y, min(tile, width - x), min(tile, height - y))
             for y in range(0, height, tile) for x in range(0, width, tile)]
    rays = [0]

    def one(tl):
        x, y, w, h = tl
        buf = np.empty((h, w, 4), np.float32)
        return scene.render_tile(x, y, w, h, 0, spp, buf)["rays"]

    if threads <= 1:
        rays[0] = sum(one(tl) for tl in tiles)
    else:
        rays[0] = sum(pool.map(one, tiles))
    return rays[0]


# ---- Embree --------------------------------------------------------------------------------

def embree_build(V, T):
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh
    t0 = time.perf_counter()
    es = rtcs.EmbreeScene()
    TriangleMesh(es, np.ascontiguousarray(V, np.float32), np.ascontiguousarray(T, np.int32))
    # The scene is committed (its BVH built) by the first query.
    es.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), output=1)
    return es, time.perf_counter() - t0


_EMBREE_ONE_CPU = r"""
import os, sys, time, numpy as np
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # before TBB starts: one worker
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh
V, T = np.load(sys.argv[1]), np.load(sys.argv[2])
best = float("inf")
for _ in range(int(sys.argv[3])):
    es = rtcs.EmbreeScene()
    TriangleMesh(es, V, T)
    t0 = time.perf_counter()
    es.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1]], np.float32), output=1)
    best = min(best, time.perf_counter() - t0)
    del es
print(best)
"""


def embree_build_one_cpu(V, T, repeats):
    """Embree's own BVH build (the commit, without embreex's copy of the mesh)
    on one CPU: in a child process pinned to one, as TBB sizes its pool by
    the affinity it starts with. The reference for the build's Mtris/s."""
    import subprocess
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        pv, pt = os.path.join(d, "v.npy"), os.path.join(d, "t.npy")
        np.save(pv, np.ascontiguousarray(V, np.float32))
        np.save(pt, np.ascontiguousarray(T, np.int32))
        out = subprocess.run([sys.executable, "-c", _EMBREE_ONE_CPU, pv, pt, str(repeats)],
                             capture_output=True, text=True, check=True).stdout
    return float(out.split()[-1])


def embree_trace(es, o, d):
    r = es.run(o, d, output=1)
    t = np.asarray(r["tfar"], np.float32).copy()
    p = np.asarray(r["primID"], np.int32)
    t[p < 0] = np.inf
    return t, p


def agreement(tk, pk, te, pe):
    hk, he = pk >= 0, pe >= 0
    both = hk & he
    rel = np.abs(tk[both] - te[both]) / np.maximum(np.abs(te[both]), 1e-12)
    return {
        "hit_fraction_kajiya": float(hk.mean()), "hit_fraction_embree": float(he.mean()),
        "hit_miss_agree": float((hk == he).mean()),
        "same_triangle": float((pk[both] == pe[both]).mean()) if both.any() else 1.0,
        "max_rel_t_diff": float(rel.max()) if rel.size else 0.0,
        "p999_rel_t_diff": float(np.quantile(rel, 0.999)) if rel.size else 0.0,
    }


# ---- main ----------------------------------------------------------------------------------

def fmt(x, digits=3):
    if x is None:
        return "n/a"
    if isinstance(x, str):
        return x
    if x == 0:
        return "0"
    if abs(x) >= 100:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blend", nargs="?", help="a .blend file (or use --synthetic N)")
    p.add_argument("--synthetic", type=int, metavar="N", help="a built-in mesh of about N triangles")
    p.add_argument("--shape", choices=("sphere", "soup"), default="sphere")
    p.add_argument("--rays", type=int, default=1 << 20)
    p.add_argument("--resolution", type=int, nargs=2, default=(256, 256), metavar=("W", "H"))
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--build-repeats", type=int, default=5)
    p.add_argument("--no-embree", action="store_true")
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--scaling", action="store_true")
    p.add_argument("--export", type=int, metavar="N")
    p.add_argument("--smooth", action="store_true", help="--export: smooth shading (corner normals exported)")
    p.add_argument("--markdown", action="store_true", help="end with the tables as Markdown (docs/benchmarks.md)")
    args = p.parse_args(argv)
    args.command = runinfo.command_line("tools/bench/bench.py", argv)
    if args.scaling:
        return scaling(args)
    if args.export is not None:
        return export_bench(args)
    if (args.blend is None) == (args.synthetic is None):
        p.error("give either FILE.blend or --synthetic N")
    if args.synthetic is not None and args.synthetic < 1:
        p.error("--synthetic N needs N >= 1")
    width, height = args.resolution
    threads = max(1, args.threads)
    t_start = time.perf_counter()
    load_before = os.getloadavg()[0]
    res = {"threads": threads, "cpu_count": os.cpu_count(), "rays": args.rays,
           "resolution": [width, height], "spp": args.spp}

    if args.synthetic is not None:
        sys.path.insert(0, os.path.join(ROOT, "addon"))
        import _core as core
        register_core(core)
        t0 = time.perf_counter()
        cargs, ckw, settings, (V, T) = synthetic_scene(core, args.synthetic, args.shape, width, height)
        res["scene"] = f"synthetic {args.shape}, {args.synthetic:,} requested (+2 floor)"
        res["generate_s"] = time.perf_counter() - t0
        res["export_s"] = None
    else:
        core, cargs, ckw, settings, (V, T), t_export, warnings = blend_scene(args.blend, width, height)
        res["scene"] = os.path.basename(args.blend)
        res["export_s"] = t_export
        if warnings:
            res["export_warnings"] = warnings

    # The best of --build-repeats builds, as Embree's one-CPU build is timed;
    # the first (the process's first touch of that much memory) is kept too.
    builds = []
    for r in range(max(1, args.build_repeats)):
        if r:
            del scene
        c0, t0 = time.thread_time(), time.perf_counter()
        scene = core.Scene(*cargs, **ckw, **settings)
        builds.append((time.perf_counter() - t0, time.thread_time() - c0))
    res["build_s"] = min(b[0] for b in builds)
    res["build_cpu_s"] = min(b[1] for b in builds)
    res["build_first_s"] = builds[0][0]
    res["build_repeats"] = len(builds)
    st = scene.stats()
    ntri = st["triangles"]
    res.update(triangles=ntri, bvh_nodes=st["bvh_nodes"], bytes=st["bytes"], bvh_sah=st.get("bvh_sah"),
               bvh_sah_wide=st.get("bvh_sah_wide"),
               bytes_per_triangle=st["bytes"] / max(ntri, 1), build_mtris_s=ntri / res["build_s"] / 1e6,
               build_mtris_cpu_s=ntri / res["build_cpu_s"] / 1e6)
    cam = np.asarray(cargs[5], np.float32)

    lo, hi = V.min(0), V.max(0)
    rays = {"camera": camera_rays(cam, args.rays), "incoherent": incoherent_rays(lo, hi, args.rays)}
    res["rays_camera"] = len(rays["camera"][0])
    res["rays_incoherent"] = len(rays["incoherent"][0])

    embree = None
    if not args.no_embree:
        try:
            import embreex  # noqa: F401
            es, t_eb = embree_build(V, T)
            embree = es
            res["embree_build_s"] = t_eb
            if hasattr(os, "sched_setaffinity"):
                res["embree_build_1cpu_s"] = embree_build_one_cpu(V, T, max(1, args.build_repeats))
            res["embree_version"] = _embreex_version()
        except ImportError:
            res["embree"] = "embreex not installed"

    # The machine's own T-thread ceiling for this code: the camera-ray test
    # on a sphere small enough for its tree and triangles to stay in each
    # core's caches, its pairs taken in turn with the camera test's.
    cargs_c, ckw_c, settings_c, _ = synthetic_scene(core, CACHED_TRIS, "sphere", width, height)
    cached = core.Scene(*cargs_c, **ckw_c, **settings_c)
    res["cached_triangles"] = cached.stats()["triangles"]
    cached_rays = camera_rays(np.asarray(cargs_c[5], np.float32), args.rays)

    tests = {}
    with ThreadPoolExecutor(max_workers=threads) as pool:
        def scaling_pair(sc, o, d):
            out = (np.empty(len(o), np.float32), np.empty(len(o), np.int32))
            trace(sc, o, d, threads, pool, out)  # warm-up
            return lambda: trace(sc, o, d, 1, pool, out), lambda: trace(sc, o, d, threads, pool, out)

        for name, (o, d) in rays.items():
            n = len(o)
            row = {}
            t1, c1 = _cpu_best(lambda: trace(scene, o, d, 1, pool), args.repeats)
            pairs = [scaling_pair(scene, o, d)]
            if name == "camera":
                pairs.append(scaling_pair(cached, *cached_rays))
            scalings = paired_scaling(pairs, SCALING_PAIRS)
            row["scaling"], _, tn = scalings[0]
            row["kajiya_1t_cpu"] = n / c1 / 1e6
            row["kajiya_1t"] = n / t1 / 1e6
            row["kajiya_nt"] = n / tn / 1e6
            if name == "camera":
                nc, (scale, tc1, tcn) = len(cached_rays[0]), scalings[1]
                tests["cached"] = {"kajiya_1t": nc / tc1 / 1e6, "kajiya_nt": nc / tcn / 1e6, "scaling": scale}
            if embree is not None:
                te, ce = _cpu_best(lambda: embree_trace(embree, o, d), args.repeats)
                row["embree_1t"] = n / te / 1e6
                row["embree_1t_cpu"] = n / ce / 1e6
                row["kajiya_over_embree"] = row["kajiya_1t"] / row["embree_1t"]
                row["kajiya_over_embree_cpu"] = row["kajiya_1t_cpu"] / row["embree_1t_cpu"]
                tk, pk = trace(scene, o, d, threads, pool)
                tE, pE = embree_trace(embree, o, d)
                row["agreement"] = agreement(tk, pk, tE, pE)
            else:
                tk, pk = trace(scene, o, d, threads, pool)
            row["hit_fraction"] = float((pk >= 0).mean())
            tests[name] = row

        counted = {}

        def timed_render(nthreads):
            counted["rays"] = render(scene, width, height, args.spp, nthreads, pool)

        row = {}
        t1 = best_time(lambda: timed_render(1), args.repeats)
        rays1 = counted["rays"]
        timed_render(threads)  # warm-up
        [(scale, _, tn)] = paired_scaling([(lambda: timed_render(1), lambda: timed_render(threads))], SCALING_PAIRS)
        paths = width * height * args.spp
        row.update(kajiya_1t=paths / t1 / 1e6, kajiya_nt=paths / tn / 1e6, scaling=scale,
                   mrays_1t=rays1 / t1 / 1e6, mrays_nt=counted["rays"] / tn / 1e6, rays_per_path=rays1 / paths)
        tests["paths"] = row
    res["tests"] = tests
    res["total_s"] = time.perf_counter() - t_start
    res["loadavg_before"] = load_before
    res["loadavg_after"] = os.getloadavg()[0]

    print_table(res, embree is not None)
    if args.markdown:
        print_markdown(res, embree is not None, args.command)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


def scaling(args):
    """Trace time against triangle count for one shape: the bumpy sphere at
    10^3..10^6 triangles, one camera, the same camera and incoherent rays
    (origins in the same box). A BVH makes the cost per ray grow with log N."""
    sys.path.insert(0, os.path.join(ROOT, "addon"))
    import _core as core
    register_core(core)
    rows = []
    sizes = [1000, 10000, 100000, 1000000]
    o_c = d_c = o_i = d_i = None
    for n in sizes:
        cargs, ckw, settings, (V, T) = synthetic_scene(core, n, "sphere", 64, 64)
        c0, t0 = time.thread_time(), time.perf_counter()
        scene = core.Scene(*cargs, **ckw, **settings)
        build_wall, build_cpu = time.perf_counter() - t0, time.thread_time() - c0
        st = scene.stats()
        if o_c is None:  # the rays of the smallest mesh, for every mesh: same shape, same bounds
            o_c, d_c = camera_rays(np.asarray(cargs[5], np.float32), args.rays)
            o_i, d_i = incoherent_rays(V.min(0), V.max(0), args.rays)
        row = {"triangles": st["triangles"], "build_cpu_s": build_cpu, "build_s": build_wall,
               "bvh_sah": st.get("bvh_sah"), "bytes_per_triangle": st["bytes"] / st["triangles"]}
        for name, (o, d) in (("camera", (o_c, d_c)), ("incoherent", (o_i, d_i))):
            t = np.empty(len(o), np.float32)
            pr = np.empty(len(o), np.int32)
            wall, cpu = _cpu_best(lambda: trace_rays(scene, o, d, t, pr), args.repeats)
            row[name + "_mrays_cpu"] = len(o) / cpu / 1e6
            row[name + "_ns_per_ray_cpu"] = cpu / len(o) * 1e9
            row[name + "_hits"] = float((pr >= 0).mean())
        rows.append(row)
        del scene
    print(f"scaling: bumpy sphere + floor, {len(o_c):,} camera and {len(o_i):,} incoherent rays, one thread, "
          f"CPU time (best of {args.repeats}); load average {os.getloadavg()[0]:.2f}")
    head = ["triangles", "build CPU s", "Mtris/s", "SAH", "B/tri", "camera ns/ray", "incoh. ns/ray",
            "camera hits", "incoh. hits"]
    body = [[f"{r['triangles']:,}", f"{r['build_cpu_s']:.3f}", f"{r['triangles'] / r['build_cpu_s'] / 1e6:.2f}",
             f"{r['bvh_sah']:.2f}" if r["bvh_sah"] is not None else "n/a", f"{r['bytes_per_triangle']:.1f}",
             f"{r['camera_ns_per_ray_cpu']:.0f}", f"{r['incoherent_ns_per_ray_cpu']:.0f}",
             f"{r['camera_hits']:.3f}", f"{r['incoherent_hits']:.3f}"] for r in rows]
    widths = [max(len(x) for x in col) for col in zip(head, *body)]
    for r in [head, ["-" * w for w in widths]] + body:
        print("  ".join(x.rjust(w) for x, w in zip(r, widths)))
    if args.markdown:
        print("\n" + runinfo.header(args.command))
        print(f"\nBumpy sphere + floor, {len(o_c):,} camera and {len(o_i):,} incoherent rays, one thread, "
              f"CPU time (best of {args.repeats}).\n")
        print(runinfo.md_table(head, body), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


def quad_sphere(n_tris):
    """The bumpy cube-sphere of cube_sphere() as quads (Blender's usual
    input): vertices and (Q, 4) corner indices, about n_tris / 2 quads."""
    v, t = cube_sphere(n_tris)
    # cube_sphere lists each face's quads as two halves: (q00, q10, q11) then (q00, q11, q01).
    k = max(1, int(round(math.sqrt(n_tris / 12.0))))
    per_face = k * k
    quads = []
    for f in range(6):
        a = t[2 * per_face * f: 2 * per_face * f + per_face]
        b = t[2 * per_face * f + per_face: 2 * per_face * (f + 1)]
        quads.append(np.stack([a[:, 0], a[:, 1], a[:, 2], b[:, 2]], 1))
    return v, np.concatenate(quads).astype(np.int32)


def quad_sphere_mesh(bpy, v, q, smooth=False):
    """A bpy mesh of quad_sphere's vertices v and quads q."""
    me = bpy.data.meshes.new("sphere")
    me.vertices.add(len(v))
    me.vertices.foreach_set("co", v.ravel())
    me.loops.add(q.size)
    me.loops.foreach_set("vertex_index", q.ravel())
    me.polygons.add(len(q))
    me.polygons.foreach_set("loop_start", np.arange(0, q.size, 4, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(q), 4, np.int32))
    me.polygons.foreach_set("use_smooth", np.full(len(q), bool(smooth)))
    me.update()
    return me


def quad_sphere_object(bpy, scene, me):
    """me as an object of scene, with the scene's camera 4 units in front of it."""
    obj = bpy.data.objects.new("sphere", me)
    scene.collection.objects.link(obj)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.location = (0.0, -4.0, 0.0)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return obj


def export_bench(args):
    """A bpy mesh object of about N triangles: the time of export.export_scene
    (depsgraph -> numpy, Blender's triangulation included) and of the core
    Scene built from it (validation and BVH): what "export plus build" costs."""
    import bpy
    sys.path.insert(0, ROOT)
    import addon
    addon.register()
    from addon import _core as core, export
    register_core(core)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    v, q = quad_sphere(args.export)
    t0 = time.perf_counter()
    me = quad_sphere_mesh(bpy, v, q, args.smooth)
    t_make = time.perf_counter() - t0
    scene = bpy.context.scene
    quad_sphere_object(bpy, scene, me)
    scene.render.engine = "KAJIYA"
    width, height = args.resolution
    depsgraph = bpy.context.evaluated_depsgraph_get()
    rows = []
    for _ in range(max(1, args.repeats)):
        c0, t0 = time.thread_time(), time.perf_counter()
        ex = export.export_scene(None, depsgraph, width, height)
        t_export, c_export = time.perf_counter() - t0, time.thread_time() - c0
        cargs, kw = ex.core_args()
        c0, t0 = time.thread_time(), time.perf_counter()
        sc = core.Scene(*cargs, **kw)
        t_build, c_build = time.perf_counter() - t0, time.thread_time() - c0
        rows.append((t_export, c_export, t_build, c_build, sc.stats()["triangles"]))
        del sc, ex
    best = min(rows, key=lambda r: r[0] + r[2])
    print(f"export bench: bpy mesh of {len(q):,} quads ({'smooth' if args.smooth else 'flat'}), "
          f"made in {t_make:.2f} s; {best[4]:,} triangles exported")
    print(f"  export.export_scene  {best[0]:.3f} s wall  {best[1]:.3f} s CPU")
    print(f"  core Scene (build)   {best[2]:.3f} s wall  {best[3]:.3f} s CPU")
    print(f"  export + build       {best[0] + best[2]:.3f} s wall  {best[1] + best[3]:.3f} s CPU   "
          f"(best of {len(rows)}; load average {os.getloadavg()[0]:.2f})")
    if args.markdown:
        print("\n" + runinfo.header(args.command))
        print(f"\nA bpy mesh of {len(q):,} quads ({'smooth' if args.smooth else 'flat'}), {best[4]:,} triangles "
              f"exported; best of {len(rows)}.\n")
        print(runinfo.md_table(["step", "wall (s)", "CPU (s)"], [
            ["export.export_scene", f"{best[0]:.3f}", f"{best[1]:.3f}"],
            ["core Scene (build)", f"{best[2]:.3f}", f"{best[3]:.3f}"],
            ["export + build", f"{best[0] + best[2]:.3f}", f"{best[1] + best[3]:.3f}"]]), flush=True)
    return 0


def _embreex_version():
    try:
        from importlib.metadata import version
        return "embreex " + version("embreex")
    except Exception:
        return "embreex"


def print_table(res, have_embree):
    T = res["threads"]
    lines = [f"scene        {res['scene']}: {res['triangles']:,} triangles, {res['bvh_nodes']:,} BVH nodes"]
    lines.append("export       " + (f"{res['export_s']:.4f} s   (export.export_scene; the depsgraph evaluated before)"
                                     if res["export_s"] is not None else "n/a"))
    embree = ""
    if have_embree:
        one = res.get("embree_build_1cpu_s")
        embree = (f"   (Embree: {res['embree_build_s']:.3f} s, its own threads"
                  + (f"; its build alone on one CPU {one:.3f} s = {res['triangles'] / one / 1e6:.2f} Mtris/s,"
                     f" Kajiya {one / res['build_s']:.2f}x its speed" if one else "") + ")")
    lines.append(f"BVH build    {res['build_s']:.3f} s (best of {res['build_repeats']})   "
                 f"{res['build_mtris_s']:.2f} Mtris/s; CPU {res['build_cpu_s']:.3f} s "
                 f"= {res['build_mtris_cpu_s']:.2f} Mtris/s; the first {res['build_first_s']:.3f} s" + embree)
    if res.get("bvh_sah") is not None:
        wide = f"; wide tree {res['bvh_sah_wide']:.2f}" if res.get("bvh_sah_wide") is not None else ""
        lines.append(f"BVH SAH      {res['bvh_sah']:.2f} (binary build{wide})   "
                     f"({res['bvh_nodes'] / max(res['triangles'], 1):.3f} nodes/triangle)")
    lines.append(f"memory       {res['bytes_per_triangle']:.1f} bytes/triangle   "
                 f"({res['bytes'] / 2**20:.1f} MiB in the core scene)")
    lines.append("")
    head = ["test", "unit", "Kajiya 1T", f"Kajiya {T}T", f"scaling {T}T/1T"]
    if have_embree:
        head += ["Embree 1T", "Kajiya/Embree 1T"]
    rows = []
    names = {"camera": f"camera rays ({res['rays_camera']:,})",
             "incoherent": f"incoherent rays ({res['rays_incoherent']:,})",
             "cached": f"  (cached: {res['cached_triangles']:,} triangles)",
             "paths": f"path samples ({res['resolution'][0]}x{res['resolution'][1]}, {res['spp']} spp)"}
    for key in ("camera", "cached", "incoherent", "paths"):
        row = res["tests"][key]
        r = [names[key], "Mrays/s" if key != "paths" else "Mpaths/s", fmt(row["kajiya_1t"]),
             fmt(row["kajiya_nt"]), f"{row['scaling']:.2f}x"]
        if have_embree:
            r += [fmt(row.get("embree_1t")) if "embree_1t" in row else "",
                  f"{row['kajiya_over_embree']:.2f}" if "embree_1t" in row else ""]
        rows.append(r)
        if key == "paths":
            r2 = ["  (all rays traced)", "Mrays/s", fmt(row["mrays_1t"]), fmt(row["mrays_nt"]),
                  f"{row['rays_per_path']:.2f} rays/path"]
            if have_embree:
                r2 += ["", ""]
            rows.append(r2)
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    def line(r):
        return "  ".join(str(x).ljust(w) if i == 0 else str(x).rjust(w) for i, (x, w) in enumerate(zip(r, widths)))
    lines.append(line(head))
    lines.append("  ".join("-" * w for w in widths))
    lines += [line(r) for r in rows]
    lines.append("")
    lines.append("one thread, CPU time (the thread's own: less sensitive to a busy machine):")
    for key in ("camera", "incoherent"):
        row = res["tests"][key]
        lines.append(f"  {key:11} Kajiya {fmt(row['kajiya_1t_cpu'])} Mrays/s"
                     + (f"   Embree {fmt(row['embree_1t_cpu'])} Mrays/s   Kajiya/Embree {row['kajiya_over_embree_cpu']:.2f}"
                        if "embree_1t_cpu" in row else ""))
    if have_embree:
        lines.append("")
        lines.append("Kajiya vs Embree, closest hits:")
        for key in ("camera", "incoherent"):
            a = res["tests"][key]["agreement"]
            lines.append(f"  {key:11} hit/miss agree {a['hit_miss_agree'] * 100:.4f}%   "
                         f"hits K {a['hit_fraction_kajiya'] * 100:.2f}% E {a['hit_fraction_embree'] * 100:.2f}%   "
                         f"same triangle {a['same_triangle'] * 100:.3f}%   "
                         f"rel t diff max {a['max_rel_t_diff']:.2e}, 99.9% {a['p999_rel_t_diff']:.2e}")
    lines.append("")
    lines.append(f"{res['cpu_count']} CPUs, {T} threads; best of repeats; total {res['total_s']:.1f} s; "
                 f"load average {res['loadavg_before']:.2f} before, {res['loadavg_after']:.2f} after")
    if res["loadavg_before"] > 0.5:
        lines.append("warning: the machine was busy before the run (load average > 0.5): "
                     "multi-thread figures and scaling are likely contended")
    print("\n".join(lines), flush=True)


def print_markdown(res, have_embree, command):
    """The figures of print_table as Markdown: the scene's, then the
    throughput table, then (with Embree) the agreement of closest hits."""
    T = res["threads"]
    n = max(res["triangles"], 1)
    build = f"{res['build_s']:.3f} s, {res['build_mtris_s']:.2f} Mtris/s (best of {res['build_repeats']}; first {res['build_first_s']:.3f} s)"
    one = res.get("embree_build_1cpu_s") if have_embree else None
    facts = [["scene", f"{res['scene']}: {res['triangles']:,} triangles"],
             ["export", f"{res['export_s']:.4f} s" if res["export_s"] is not None else "n/a"],
             ["BVH build (from 65,536 triangles the root's subtrees on every core)", build]]
    if one:
        facts.append(["Embree's build, one CPU", f"{one:.3f} s, {res['triangles'] / one / 1e6:.2f} Mtris/s "
                                                 f"(Kajiya, on every core from 65,536 triangles, "
                                                 f"{one / res['build_s']:.2f}× its speed)"])
    if res.get("bvh_sah") is not None:
        wide = f"{res['bvh_sah_wide']:.2f}" if res.get("bvh_sah_wide") is not None else "n/a"
        facts.append(["SAH cost, wide tree (binary splits)", f"{wide} ({res['bvh_sah']:.2f})"])
    facts.append(["BVH nodes", f"{res['bvh_nodes']:,} ({res['bvh_nodes'] / n:.3f} per triangle)"])
    facts.append(["memory", f"{res['bytes_per_triangle']:.1f} bytes/triangle ({res['bytes'] / 2**20:.1f} MiB)"])
    head = ["test", "unit", "Kajiya 1T", f"Kajiya {T}T", f"{T}T/1T"]
    if have_embree:
        head += ["Embree 1T", "Kajiya/Embree 1T (CPU time)"]
    names = {"camera": f"camera rays ({res['rays_camera']:,})",
             "cached": f"camera rays, cached ({res['cached_triangles']:,} triangles)",
             "incoherent": f"incoherent rays ({res['rays_incoherent']:,})",
             "paths": f"path samples ({res['resolution'][0]}×{res['resolution'][1]}, {res['spp']} spp)"}
    rows = []
    for key in ("camera", "cached", "incoherent", "paths"):
        row = res["tests"][key]
        r = [names[key], "Mpaths/s" if key == "paths" else "Mrays/s", fmt(row["kajiya_1t"]), fmt(row["kajiya_nt"]),
             f"{row['scaling']:.2f}"]
        if have_embree:
            r += [fmt(row["embree_1t"]) if "embree_1t" in row else "",
                  f"{row['kajiya_over_embree_cpu']:.2f}" if "embree_1t" in row else ""]
        rows.append(r)
    out = ["", runinfo.header(command), "", runinfo.md_table(["measure", "value"], facts), "", runinfo.md_table(head, rows)]
    if have_embree:
        agree = []
        for key in ("camera", "incoherent"):
            a = res["tests"][key]["agreement"]
            agree.append([key, f"{a['hit_miss_agree'] * 100:.4f}%", f"{a['same_triangle'] * 100:.3f}%",
                          f"{a['p999_rel_t_diff']:.1e}"])
        out += ["", runinfo.md_table(["rays", "hit/miss agree", "same triangle", "t rel. diff, 99.9th pct"], agree)]
    print("\n".join(out), flush=True)


if __name__ == "__main__":
    sys.exit(main())
