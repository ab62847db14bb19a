"""Instructions per sample of fixed renders, counted by callgrind: a measure
of the core's cost that does not depend on how busy the machine is (the
shared machine's wall and CPU times do), for changes that keep the
sampling; for those that change it, weigh the count with the relMSE at
fixed spp (tools/bench/spp_error.py).

    .venv/bin/python tools/bench/instructions.py FILE.blend [...] [--spp 16]
        [--resolution 64 64] [--before DIR] [--markdown]

Each file is exported once through bpy (tools/render.py, the add-on's
engine, its core.Scene(...) arguments kept), then the scene is built and
rendered at --spp by the bare core (no bpy) under `valgrind
--tool=callgrind`, counting only Scene.render_tile: one thread, seed 1,
the whole frame as one tile. With --before DIR (a checkout of another
commit with its core built) the same arguments are rendered by DIR's core
too (exported by DIR's add-on, so export changes show as well), and each
cell reads `before -> after`. Prints the image's mean and a hash of its
pixels, which say whether a change kept the image bit for bit. Needs
valgrind.
"""
import argparse
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# Run by bpy's Python: render.py with the engine's core.Scene wrapped to pickle its arguments.
CAPTURE = r"""
import os, pickle, sys
tree, blend, out, w, h = sys.argv[1:6]
sys.path[:0] = [tree, os.path.join(tree, "tools")]
import addon.engine as eng
load = eng._load_core
class Core:
    def __init__(self, core): self._c = core
    def __getattr__(self, name): return getattr(self._c, name)
    def Scene(self, *a, **k):
        with open(out, "wb") as f: pickle.dump((a, k), f)
        return self._c.Scene(*a, **k)
eng._load_core = lambda: Core(load())
import render
render.main([blend, "--engine", "KAJIYA", "--samples", "1", "--resolution", w, h, "--threads", "1",
             "--seed", "1", "--out", out + ".exr"])
"""

# Run under callgrind by the plain Python: the core loaded alone, the scene built, one tile rendered.
REPLAY = r"""
import hashlib, importlib.util, pickle, sys
import numpy as np
so, pkl, w, h, spp = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
spec = importlib.util.spec_from_file_location("_core", so)
core = importlib.util.module_from_spec(spec)
spec.loader.exec_module(core)
a, k = pickle.load(open(pkl, "rb"))
scene = core.Scene(*a, **k)
out, sq = np.zeros((h, w, 4), np.float32), np.zeros((h, w), np.float32)
scene.render_tile(0, 0, w, h, 0, spp, out, sq, np.ones((h, w), np.uint8))
print(f"{out[..., :3].mean():.6g} {hashlib.sha1(out.tobytes()).hexdigest()[:12]}")
"""


def count(tree, blend, a, tmp):
    """(instructions per sample, mean, hash) of tree's core on blend."""
    pkl = os.path.join(tmp, "scene.pkl")
    py = os.path.join(tree, ".venv", "bin", "python")
    w, h = map(str, a.resolution)
    r = subprocess.run([py, "-c", CAPTURE, tree, os.path.abspath(blend), pkl, w, h], cwd=tree,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode or not os.path.exists(pkl):
        sys.exit(f"instructions.py: exporting {blend} with {tree} failed:\n{r.stderr[-2000:]}")
    cg = os.path.join(tmp, "callgrind.out")
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}", "--collect-atstart=no",
                        "--toggle-collect=Scene_render_tile", py, "-c", REPLAY,
                        os.path.join(tree, "addon", "_core.abi3.so"), pkl, w, h, str(a.spp)],
                       capture_output=True, text=True)
    m = re.search(r"Collected : (\d+)", r.stderr)
    if r.returncode or not m:
        sys.exit(f"instructions.py: callgrind on {blend} failed:\n{r.stderr[-2000:]}")
    mean, digest = r.stdout.split()[-2:]
    return int(m.group(1)) / (a.resolution[0] * a.resolution[1] * a.spp), mean, digest


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blends", nargs="+")
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--resolution", type=int, nargs=2, default=(64, 64), metavar=("W", "H"))
    p.add_argument("--before", metavar="DIR", help="a checkout (core built) to count first")
    p.add_argument("--markdown", action="store_true")
    a = p.parse_args(argv)
    trees = ([os.path.abspath(a.before)] if a.before else []) + [ROOT]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for blend in a.blends:
            res = [count(t, blend, a, tmp) for t in trees]
            name = os.path.splitext(os.path.basename(blend))[0]
            cells = [" -> ".join(f"{r[0]:,.0f}" for r in res)]
            if len(res) == 2:
                cells.append(f"{res[1][0] / res[0][0] - 1:+.1%}")
            cells.append(" -> ".join(f"{r[1]} {r[2]}" for r in res))
            rows.append([name, *cells])
            print("  ".join(rows[-1]), flush=True)
    head = ["scene", "instructions / sample"] + (["change"] if a.before else []) + ["mean, pixel hash"]
    if a.markdown:
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import runinfo
        from compare import md_table
        cmd = "tools/bench/instructions.py " + " ".join(sys.argv[1:] if argv is None else argv)
        print("\n" + runinfo.header(cmd) + f"\n\n{a.resolution[0]}×{a.resolution[1]}, {a.spp} spp, one thread; "
              "callgrind's count of Scene.render_tile (build excluded).\n\n" + md_table(head, rows), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
