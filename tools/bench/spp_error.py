"""Kajiya's error at fixed sample counts against a high-spp reference: a
measure of the sampler that does not depend on the machine's load.

    .venv/bin/python tools/bench/spp_error.py render FILE.blend --out DIR
        [--samples 16 64 256] [--seeds 0 1] [--resolution 128 128] [--max-bounces 8]
    .venv/bin/python tools/bench/spp_error.py table --ref REFDIR RUNDIR [RUNDIR ...] [--markdown]

`render` renders with the build of the tree this script lives in (so an old
build's tree renders the reference and the baseline) and writes one .npy per
(samples, seed). `table` reads a reference directory of two or more renders
of independent seeds (e.g. `render --samples 8192 --seeds 101 102`) and
prints relMSE x spp for each run directory, relMSE = mean (I - R)^2 /
(R^2 + 0.01) as in tools/compare.py, averaged over the seeds, with the
reference's own noise (estimated from its halves) subtracted. It also
prints, per run directory's highest sample count, the converged check:
relative mean difference and the largest 8x8 block z against the reference.
`table --markdown` ends with relMSE x spp as a Markdown table under a header
line (date, machine, Kajiya's commit, Cycles' version).
"""

import argparse
import glob
import os
import re
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, ROOT)

from compare import BLOCK, LUMA, REL_EPS  # noqa: E402  (one relMSE definition)


def cmd_render(a):
    import bpy
    import addon
    import compare
    addon.register()
    os.makedirs(a.out, exist_ok=True)
    ns = argparse.Namespace(resolution=tuple(a.resolution), max_bounces=a.max_bounces, adaptive_threshold=None)
    r = compare.Renderer(bpy, os.path.abspath(a.blend), ns, a.out)
    for spp in a.samples:
        for seed in a.seeds:
            run = r.render("KAJIYA", f"k_{spp}_{seed}", seed, spp)
            np.save(os.path.join(a.out, f"k_{spp}_{seed}.npy"), run["image"])
            os.remove(run["path"])
            print(f"spp={spp} seed={seed} time={run['render_time']:.3f}s", flush=True)


def load_runs(d):
    runs = {}
    for p in glob.glob(os.path.join(d, "k_*_*.npy")):
        spp, seed = map(int, re.match(r"k_(\d+)_(\d+)\.npy", os.path.basename(p)).groups())
        runs.setdefault(spp, {})[seed] = np.load(p)
    return runs


def cmd_table(a):
    ref_runs = load_runs(a.ref)
    halves = [img for by_seed in ref_runs.values() for img in by_seed.values()]
    if len(halves) < 2:
        sys.exit("the reference needs two or more renders of independent seeds")
    R = np.mean(halves, axis=0)
    n = len(halves)
    # Variance of the reference mean per pixel, from the spread of its parts.
    ref_var = np.var(halves, axis=0, ddof=1) / n
    w = 1.0 / (R ** 2 + REL_EPS)
    floor = float((ref_var * w).mean())
    print(f"reference: {n} renders, noise relMSE {floor:.3g}")
    LR = R @ LUMA
    md_rows, md_spp = [], set()
    for d in a.runs:
        runs = load_runs(d)
        cells, md_cells = [], {}
        for spp in sorted(runs):
            imgs = runs[spp]
            rel = [float((((img - R) ** 2) * w).mean()) - floor for img in imgs.values()]
            se = np.std(rel) * spp / max(len(rel) - 1, 1) ** 0.5
            cells.append(f"{spp}: {np.mean(rel) * spp:.4f} (+-{se:.4f}, n={len(rel)})")
            md_cells[spp] = f"{np.mean(rel) * spp:.4f} ± {se:.4f} ({len(rel)})"
        md_rows.append((d, md_cells))
        md_spp.update(md_cells)
        print(f"{d}: relMSE x spp  " + "  ".join(cells))
        top = max(runs)
        imgs = list(runs[top].values())
        K = np.mean(imgs, axis=0)
        LK = K @ LUMA
        mean_rel = (LK.mean() - LR.mean()) / LR.mean()
        # Block z: the difference of block means over both sides' noise; the
        # runs' noise from the reference's per-pixel variance scaled by spp.
        hb, wb = LK.shape[0] // BLOCK, LK.shape[1] // BLOCK
        def blocks(x):
            return x[:hb * BLOCK, :wb * BLOCK].reshape(hb, BLOCK, wb, BLOCK).mean(axis=(1, 3))
        ref_spp = sum(ref_runs) // len(ref_runs) * n
        var_l = np.var([h @ LUMA for h in halves], axis=0, ddof=1) / n  # of the reference mean
        var_k = var_l * ref_spp / (top * len(imgs))
        # A floor of 1e-4 relative (and absolute, for black blocks), as in compare.py.
        den = np.sqrt(blocks(var_l + var_k) / BLOCK ** 2 + (1e-4 * np.maximum(blocks(LR), 1.0)) ** 2)
        z = (blocks(LK) - blocks(LR)) / den
        print(f"   converged check at {top} spp x {len(imgs)}: mean rel diff {mean_rel:+.2e}, "
              f"block |z| max {np.abs(z).max():.2f}, rms {np.sqrt((z ** 2).mean()):.2f}, "
              f"over 3 sigma {np.mean(np.abs(z) > 3):.3f} of {z.size}")
    if a.markdown:
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import runinfo
        cols = sorted(md_spp)
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/spp_error.py", sys.argv[1:])))
        print(f"\nrelMSE × spp against {a.ref} ({n} renders, its noise subtracted), mean ± standard error "
              f"(seeds).\n")
        print(runinfo.md_table(["run"] + [f"{c} spp" for c in cols],
                               [[d] + [cells.get(c, "") for c in cols] for d, cells in md_rows]), flush=True)


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render")
    r.add_argument("blend")
    r.add_argument("--out", required=True)
    r.add_argument("--samples", type=int, nargs="+", default=[16, 64, 256])
    r.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    r.add_argument("--resolution", type=int, nargs=2, default=(128, 128))
    r.add_argument("--max-bounces", type=int, default=8)
    t = sub.add_parser("table")
    t.add_argument("--ref", required=True)
    t.add_argument("runs", nargs="+")
    t.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    a = p.parse_args(argv)
    cmd_render(a) if a.cmd == "render" else cmd_table(a)


if __name__ == "__main__":
    main()
