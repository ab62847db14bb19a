"""Kajiya's efficiency against Cycles' on a suite of scenes of the kinds users
render: the thesis's three, the closed Cornell box, and the user scenes of
scenes/user_scenes.py (glossy, high-polygon, an interior lit through a
window, many objects, textured) and the README's user scene
(scenes/showcase.py: sky, bump, brushed metal, rough glass, a cloud).

    .venv/bin/python tools/bench/suite.py [--scenes NAME ...] [--budgets 2 4]
        [--reference-samples 2048] [--resolution 128 128] [--out DIR] [--markdown]

Each scene is built into DIR from its script, then measured by
tools/compare.py in a process of its own (equal-time renders alternating
between the engines, errors against a converged reference; see compare.py
and docs/benchmarks.md). three_spheres is measured each engine against its
own reference (its Phong lobes differ from Cycles' by design), the others
against the mean of both. One line per scene, at the largest budget:

- spp: samples per pixel each engine reached in the budget;
- relMSE K, relMSE C: each engine's error at that budget;
- efficiency K/C: (1/(relMSE·t)) of Kajiya over Cycles', how many times
  longer Cycles takes for the same error (the issue's target: >= 3);
  then the same with the reference's own noise (estimated from its two
  seeds' difference) taken from both errors: the ratio against a converged
  image, which the first understates once Kajiya's error nears that noise
  (against the mean reference only, and where Kajiya's error is over twice
  the noise; else –);
- Cycles t / Kajiya t: the same read off the interpolated error curves;
- K-C mean: the converged images' mean relative difference of luminance,
  and blocks |z|>3: the share of 8x8 blocks whose difference is beyond
  noise (0.3% from noise alone): bias, not noise, where these are large.

DIR keeps each scene's .blend and compare.py report (DIR/NAME/report.md).
"""

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))

from compare import md_table  # noqa: E402  (one table format)

# name -> (scene script and its arguments before OUT.blend, compare.py's --reference)
SCENES = {
    "cornell_box": (["cornell_box.py"], "mean"),
    "three_spheres": (["three_spheres.py"], "own"),
    "glass": (["glass.py"], "mean"),
    "closed_box": (["closed_box.py"], "mean"),
    "glossy": (["user_scenes.py", "glossy"], "mean"),
    "high_poly": (["user_scenes.py", "high_poly"], "mean"),
    "interior": (["user_scenes.py", "interior"], "mean"),
    "many_objects": (["user_scenes.py", "many_objects"], "mean"),
    "textured": (["user_scenes.py", "textured"], "mean"),
    "showcase": (["showcase.py"], "mean"),
}


def run(cmd, log):
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT)
    if r.returncode:
        sys.exit(f"suite.py: {' '.join(cmd)} failed ({r.returncode}); see {log}")


def measure(name, a):
    script, reference = SCENES[name]
    d = os.path.join(a.out, name)
    os.makedirs(d, exist_ok=True)
    blend = os.path.join(d, name + ".blend")
    run([sys.executable, os.path.join(ROOT, "scenes", script[0]), *script[1:], blend], os.path.join(d, "build.log"))
    run([sys.executable, os.path.join(ROOT, "tools", "compare.py"), blend, "--report", d,
         "--budgets", *map(str, a.budgets), "--reference-samples", str(a.reference_samples),
         "--resolution", *map(str, a.resolution), "--reference", reference], os.path.join(d, "compare.log"))
    with open(os.path.join(d, "report.json")) as f:
        rep = json.load(f)
    b = a.budgets[-1]
    k, c = rep["runs"][f"KAJIYA/{b:g}"], rep["runs"][f"CYCLES/{b:g}"]
    cm = rep["comparison"][-1]
    ag = rep["agreement"]
    eff = (c["relmse"] * c["wall"]) / (k["relmse"] * k["wall"])
    # Both errors less the reference's own noise (against the mean reference
    # only): the efficiency against a converged image.
    floor = ag["ref_noise_relmse"]
    clean = "–"
    if reference == "mean" and k["relmse"] > 2 * floor:
        clean = f"{((c['relmse'] - floor) * c['wall']) / ((k['relmse'] - floor) * k['wall']):.2f}"
    return [name, f"{k['spp']:.0f}", f"~{c['spp']:.0f}", f"{k['relmse']:.3g}", f"{c['relmse']:.3g}",
            f"{eff:.2f}", clean, f"{cm['speedup']:.2f}" + ("*" if cm["cycles_time_extrapolated"] else ""),
            f"{ag['mean_rel_diff'] * 100:+.2f}%", f"{ag['blocks_over_3sigma'] * 100:.1f}%"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", choices=list(SCENES), default=list(SCENES))
    p.add_argument("--budgets", type=float, nargs="+", default=[2.0, 4.0], metavar="S")
    p.add_argument("--reference-samples", type=int, default=2048, metavar="N")
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128), metavar=("W", "H"))
    p.add_argument("--out", default="/tmp/kajiya_suite", metavar="DIR")
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    a = p.parse_args(argv)
    a.out = os.path.abspath(a.out)
    head = ["scene", "spp K", "spp C", "relMSE K", "relMSE C", "efficiency K/C", "the same, reference noise removed",
            "Cycles t / Kajiya t",
            "K−C mean", "blocks \\|z\\|>3"]
    rows = []
    t0 = time.perf_counter()
    for name in a.scenes:
        rows.append(measure(name, a))
        print("  ".join(rows[-1]), flush=True)
    table = md_table(head, rows)
    print(f"\n{table}\n\nsuite: {time.perf_counter() - t0:.0f} s; reports in {a.out}")
    if a.markdown:
        import runinfo
        cmd = "tools/bench/suite.py " + " ".join(sys.argv[1:] if argv is None else argv)
        print("\n" + runinfo.header(cmd) + f"\n\n{a.resolution[0]}×{a.resolution[1]}, budgets "
              f"{', '.join(f'{b:g}' for b in a.budgets)} s (figures at {a.budgets[-1]:g} s), reference "
              f"{a.reference_samples} spp per engine.\n\n{table}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
