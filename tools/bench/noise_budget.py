"""Where a scene's noise is, and what the usual remedies do to it: the error
of one sample per pixel, Kajiya's split by path length, with one and four
first-hit Reflection Rays and two first-hit shadow rays, and Cycles' with
its path guiding off and on.

    .venv/bin/python tools/bench/noise_budget.py FILE.blend [FILE ...]
        [--samples 64] [--pairs 2] [--resolution 128 128] [--markdown]

Every render is at --samples, in --pairs pairs of independent seeds, with
tools/compare.py's matched settings (Cycles: box filter, no denoising,
clamping or adaptive sampling; both engines all threads). A render's noise
is half its pair's mean of (a - b)^2 / (R^2 + 0.01), compare.py's relMSE
without a reference; R is the mean of all the full-length renders of both
engines. Times are the engines' own render times (set-up excluded). One
line per file:

- Kajiya relMSE·spp with max bounces 0 (direct light only), 1 and 2, and
  at the file's bounces: how much of the noise each bounce adds;
- Reflection Rays 1 and 4: Kajiya's efficiency 1/(relMSE·t) with that many
  first-hit reflection rays, over its default's (2);
- First Hit 2: its efficiency with two first-hit shadow rays over one's
  (Kajiya's other renders here take one: Shadow Rays › First Hit set to 1);
- Cycles relMSE·spp, Kajiya's over it;
- Cycles guided: its relMSE·spp with Path Guiding on (surface guiding,
  Training Samples = --samples, so the whole render trains), and its
  efficiency over unguided Cycles'.
"""

import argparse
import os
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))
sys.path.insert(0, ROOT)

from compare import REL_EPS  # noqa: E402  (one relMSE definition)

BOUNCES = (0, 1, 2)
BRANCHES = (1, 4)


def measure(bpy, compare, blend, a, exr_dir):
    """{mode: [(image_a, image_b, time_a, time_b), ...]} for one file."""
    ns = argparse.Namespace(resolution=tuple(a.resolution), max_bounces=None, adaptive_threshold=None, kajiya=[])
    r = compare.Renderer(bpy, blend, ns, exr_dir)
    full = r.max_bounces
    guided = {"on": False}
    setup = r._setup

    def setup_guided(engine, seed, samples, time_limit):
        scene = setup(engine, seed, samples, time_limit)
        c = scene.cycles
        c.use_guiding = guided["on"]
        c.use_surface_guiding, c.use_volume_guiding = True, False
        c.guiding_training_samples = samples
        return scene

    r._setup = setup_guided
    # Kajiya's knob: (reflection rays, first-hit shadow rays).
    modes = ([("K", b, (2, 1)) for b in BOUNCES] + [("K", full, (2, 1))] + [("K", full, (m, 1)) for m in BRANCHES] +
             [("K", full, (2, 2)), ("C", full, False), ("C", full, True)])
    out = {m: [] for m in modes}
    for p in range(a.pairs):
        for mode in modes:  # alternating, so that the machine's drift falls on all alike
            engine, bounces, knob = mode
            r.max_bounces = bounces
            pair = []
            for seed in (2 * p + 1, 2 * p + 2):
                if engine == "K":
                    r.overrides = [("branch_rays", str(knob[0])), ("first_hit_shadow_rays", str(knob[1]))]
                    run = r.render("KAJIYA", f"k{bounces}_{knob[0]}_{knob[1]}_{seed}", seed, a.samples)
                else:
                    r.overrides = []
                    guided["on"] = knob
                    run = r.render("CYCLES", f"c{int(knob)}_{seed}", seed, a.samples)
                pair.append(run)
            out[mode].append((pair[0]["image"], pair[1]["image"], pair[0]["render_time"], pair[1]["render_time"]))
    return out, full


def summarise(out, full, spp):
    """The line's figures: relMSE·spp per mode, times, efficiencies."""
    R = np.mean([img for m in out if m[1] == full for q in out[m] for img in q[:2]], axis=0)
    den = R ** 2 + REL_EPS
    noise, t = {}, {}
    for m, q in out.items():
        noise[m] = float(np.mean([((x - y) ** 2 / den).mean() / 2 for x, y, _, _ in q])) * spp
        t[m] = float(np.mean([(ta + tb) / 2 for _, _, ta, tb in q]))
    eff = {m: 1.0 / (noise[m] * t[m]) for m in out}
    k = ("K", full, (2, 1))
    row = [f"{noise[('K', b, (2, 1))]:.4g}" for b in BOUNCES] + [f"{noise[k]:.4g}"]
    row += [f"{eff[('K', full, (m, 1))] / eff[k]:.2f}" for m in BRANCHES]
    row += [f"{eff[('K', full, (2, 2))] / eff[k]:.2f}"]
    c0, c1 = ("C", full, False), ("C", full, True)
    row += [f"{noise[c0]:.4g}", f"{noise[k] / noise[c0]:.2f}", f"{noise[c1]:.4g}", f"{eff[c1] / eff[c0]:.2f}"]
    return row


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", metavar="FILE.blend")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--pairs", type=int, default=2, help="pairs of seeds per mode (default 2)")
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128), metavar=("W", "H"))
    p.add_argument("--markdown", action="store_true", help="print the table in Markdown under a header line")
    a = p.parse_args()
    if a.samples < 1 or a.pairs < 1:
        p.error("--samples and --pairs must be at least 1")
    import bpy
    import addon
    import compare
    import runinfo
    addon.register()
    head = ["scene", "K ≤0 bounces", "K ≤1", "K ≤2", "K all", "Reflection Rays 1 (eff / 2's)",
            "Reflection Rays 4 (eff / 2's)", "First Hit 2 (eff / 1's)", "Cycles", "K / C", "Cycles guided", "guided eff / Cycles'"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="noise_budget_") as exr_dir:
        for blend in a.files:
            out, full = measure(bpy, compare, os.path.abspath(blend), a, exr_dir)
            rows.append([os.path.splitext(os.path.basename(blend))[0]] + summarise(out, full, a.samples))
            print(" ".join(str(c) for c in rows[-1]), flush=True)
    if a.markdown:
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/noise_budget.py", sys.argv[1:])))
        print(f"\n{a.resolution[0]}×{a.resolution[1]}, {a.samples} spp, {a.pairs} pairs of seeds per mode; "
              f"relMSE·spp of one render from its pair's difference.\n")
        print(runinfo.md_table(head, rows), flush=True)


if __name__ == "__main__":
    main()
