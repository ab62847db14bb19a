"""Where the wall of a time-limited render goes: the share of threads x wall
that the render's threads spend in the core's render_tile calls (those that
completed, and those dropped at the deadline), and where the rest goes.

    .venv/bin/python tools/bench/overhead.py FILE.blend [...] [--time-limit 4]
        [--resolution 128 128] [--runs 3] [--before DIR] [--markdown]

Each file is rendered as tools/compare.py renders Kajiya in the suite
(its Renderer: a time limit, a sample cap of 2^24, every thread, the
suite's tile size, the image written as EXR), timing the whole
bpy.ops.render.render call; every render_tile call is timed on its
thread. Shares of threads x wall:

- in core: inside render_tile calls whose tiles reached the film
  (dropped: calls cut by the deadline, their samples lost);
- set-up: before the first render_tile (export, BVH build, film);
- gaps: between one thread's calls within a pass (Python, GIL waits);
- pass ends: a thread waiting for the other's last tile of a pass;
- between: from a pass's last tile to the next pass's first;
- tail: after the last render_tile (the report, the EXR).

These are wall-clock shares, so they depend on how busy the machine is
(a loaded machine makes every GIL hand-over dearer); with --before DIR
(a checkout with its core built) each run renders both trees, one after
the other in turn, and cells read `before -> after` (means over the runs,
± the spread of samples per pixel).
"""

import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Run inside each tree's bpy, one process a render: ROOT, blend, time limit, w, h.
CHILD = r'''
import json, os, sys, threading, time, types
root, blend, limit, w, h = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
sys.path[:0] = [root, os.path.join(root, "tools")]
import bpy
import addon
addon.register()
from addon.native import _core
import compare
from exr import exr_string_attributes, set_exr_output
calls = []
real = _core.Scene


class TimedScene:
    def __init__(self, *a, **k):
        self.scene = real(*a, **k)

    def __getattr__(self, name):
        return getattr(self.scene, name)

    def render_tile(self, *a, **k):
        t0 = time.perf_counter()
        info = self.scene.render_tile(*a, **k)
        calls.append((threading.get_ident(), t0, time.perf_counter(), a[4], info["completed"]))
        return info


_core.Scene = TimedScene
args = types.SimpleNamespace(resolution=(w, h), max_bounces=None, adaptive_threshold=None)
R = compare.Renderer(bpy, blend, args, os.path.dirname(sys.argv[6]))
scene = R._setup("KAJIYA", 0, compare.SAMPLE_CAP, limit)
set_exr_output(scene, sys.argv[6])
t0 = time.perf_counter()
bpy.ops.render.render(write_still=True)
wall = time.perf_counter() - t0
spp = float(exr_string_attributes(sys.argv[6])["Kajiya Samples"])
print("OVERHEAD " + json.dumps({"wall": wall, "spp": spp, "threads": len({c[0] for c in calls}),
                                "t0": t0, "calls": calls}))
'''


def shares(r):
    """The shares of threads x wall of one render's record."""
    calls, wall, t0 = r["calls"], r["wall"], r["t0"]
    n = max(r["threads"], 1)
    total = n * wall
    out = dict.fromkeys(("in core", "dropped", "set-up", "gaps", "pass ends", "between", "tail"), 0.0)
    out["in core"] = sum(c[2] - c[1] for c in calls if c[4]) / total
    out["dropped"] = sum(c[2] - c[1] for c in calls if not c[4]) / total
    out["set-up"] = (min(c[1] for c in calls) - t0) / wall
    out["tail"] = (t0 + wall - max(c[2] for c in calls)) / wall
    prev_end = None
    for start in sorted({c[3] for c in calls}):
        cs = [c for c in calls if c[3] == start]
        begin, end = min(c[1] for c in cs), max(c[2] for c in cs)
        if prev_end is not None:
            out["between"] += n * (begin - prev_end) / total
        prev_end = end
        threads = {c[0] for c in cs}
        for th in threads:
            mine = sorted((c for c in cs if c[0] == th), key=lambda c: c[1])
            out["pass ends"] += (end - mine[-1][2] + mine[0][1] - begin) / total
            out["gaps"] += sum(b[1] - a[2] for a, b in zip(mine, mine[1:])) / total
        out["pass ends"] += (n - len(threads)) * (end - begin) / total
    return out


def run(tree, blend, a, out):
    cmd = [os.path.join(ROOT, ".venv", "bin", "python"), "-c", CHILD, tree, blend, str(a.time_limit),
           *map(str, a.resolution), out]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=tree)
    for line in r.stdout.splitlines():
        if line.startswith("OVERHEAD "):
            return json.loads(line[len("OVERHEAD "):])
    sys.exit(f"overhead.py: {tree}: {blend} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("blends", nargs="+")
    p.add_argument("--time-limit", type=float, default=4.0)
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128))
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--before", metavar="DIR", help="a checkout (core built) to render too, in turn")
    p.add_argument("--markdown", action="store_true")
    a = p.parse_args()
    trees = ([os.path.abspath(a.before)] if a.before else []) + [ROOT]
    out = os.path.join("/tmp", f"overhead_{os.getpid()}.exr")
    rows = {}
    for _ in range(a.runs):
        for blend in a.blends:
            for tree in trees:
                r = run(tree, os.path.abspath(blend), a, out)
                rows.setdefault((blend, tree), []).append((r["spp"], r["wall"], shares(r)))
    keys = ("in core", "dropped", "set-up", "gaps", "pass ends", "between", "tail")
    head = ["scene", "spp", "wall s", *keys]
    lines = []
    for blend in a.blends:
        cells = []
        for tree in trees:
            rs = rows[(blend, tree)]
            spp = [x[0] for x in rs]
            mean = sum(spp) / len(spp)
            spread = (max(spp) - min(spp)) / 2
            c = [f"{mean:.1f}±{spread:.1f}", f"{sum(x[1] for x in rs) / len(rs):.2f}"]
            c += [f"{100 * sum(x[2][k] for x in rs) / len(rs):.1f}%" for k in keys]
            cells.append(c)
        row = [" -> ".join(v) for v in zip(*cells)]
        lines.append([os.path.basename(blend).rsplit(".", 1)[0], *row])
    if a.markdown:
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import runinfo
        cmd = "tools/bench/overhead.py " + " ".join(sys.argv[1:])
        print("\n" + runinfo.header(cmd) + f"\n\n{a.resolution[0]}×{a.resolution[1]}, time limit {a.time_limit:g} s, "
              f"{a.runs} runs; shares of threads × wall.\n")
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        for l in lines:
            print("| " + " | ".join(l) + " |")
    else:
        for l in lines:
            print("  ".join(f"{h}: {v}" for h, v in zip(head, l)))
    if os.path.exists(out):
        os.remove(out)


if __name__ == "__main__":
    main()
