"""What a microfacet vertex costs beside a modified Phong one.

    .venv/bin/python tools/bench/bench_microfacet.py [--rounds K] [--size W] [--spp N] [--samples N]

Two figures per lobe, each the median over K alternating rounds of one
thread's CPU time:
  * sample: bsdf_sample (lobe choice, direction, and the mixture's f and pdf
    of it) through _core.testing, per call, at incidences spread over the
    hemisphere;
  * paths: Scene.render_tile of a glossy ball on a glossy floor under an
    emissive quad (every vertex glossy: shadow rays evaluate the lobe, BSDF
    rays sample it): rays (closest and shadow) per second, which divides out
    the lobes' different path lengths under Russian roulette, and the time
    per ray over Phong's.
The lobes share Roughness 0.3: Phong and Blinn-Phong of the exponents the
export gives it (bsdf_glossy_exponent: as wide as GGX's highlight), GGX,
Multiscatter GGX and Beckmann with alpha = 0.09.
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path[:0] = [os.path.join(ROOT, "addon"), os.path.join(ROOT, "tests", "core")]
import _core  # noqa: E402
from scenes import build, camera_looking_down, emitter, icosphere, quad  # noqa: E402

ALPHA = 0.09
PHONG_N = _core.testing.glossy_exponent(_core.LOBE_PHONG, 0.3)
BLINN_N = _core.testing.glossy_exponent(_core.LOBE_BLINN, 0.3)


def lobe_row(kind, color, param, flags=0):
    row = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    row[3] = 1
    row[4:12] = (kind, *color, param, 1.0, -1, flags)
    return row


LOBES = {
    "phong": lambda c: lobe_row(_core.LOBE_PHONG, c, PHONG_N),
    "blinn-phong": lambda c: lobe_row(_core.LOBE_BLINN, c, BLINN_N),
    "ggx": lambda c: lobe_row(_core.LOBE_MICROFACET, c, ALPHA),
    "multi-ggx": lambda c: lobe_row(_core.LOBE_MICROFACET, c, ALPHA, _core.MF_MULTISCATTER),
    "beckmann": lambda c: lobe_row(_core.LOBE_MICROFACET, c, ALPHA, _core.MF_BECKMANN),
}


def scene_for(name, size):
    v, f = icosphere(4)
    ball = (v * 0.6 + np.array([0, 0, 0.6], np.float32)).astype(np.float32), f, 0
    fv, ft = quad(-4, 4, -4, 4, 0.0)
    lv, lt = quad(1.6, 2.6, -0.5, 0.5, 2.5, flip=True)  # outside the view
    mats = [LOBES[name]((0.9, 0.7, 0.4)), LOBES[name]((0.6, 0.6, 0.6)), emitter(10.0)]
    return build([ball, (fv, ft, 1), (lv, lt, 2)], mats, camera=camera_looking_down(3.0, 0.5),
                 world=(0.1, 0.1, 0.1), size=(size, size), max_bounces=4, seed=1)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--size", type=int, default=48)
    p.add_argument("--spp", type=int, default=16)
    p.add_argument("--samples", type=int, default=200_000)
    p.add_argument("--markdown", action="store_true", help="end with the table as Markdown (docs/benchmarks.md)")
    args = p.parse_args()

    n = args.samples
    rng = np.random.default_rng(1)
    u = rng.random(2 * n, dtype=np.float32)
    wi, w = np.empty(3 * n, np.float32), np.empty(3 * n, np.float32)
    pdf, delta = np.empty(n, np.float32), np.empty(n, np.int32)
    wos = [(float(np.sin(t)), 0.0, float(np.cos(t))) for t in np.radians([0, 30, 60, 80])]
    scenes = {name: scene_for(name, args.size) for name in LOBES}
    buf = np.empty((args.size, args.size, 4), np.float32)
    t_sample = {name: [] for name in LOBES}
    t_paths = {name: [] for name in LOBES}
    rays = {}
    for _ in range(args.rounds):
        for name, make in LOBES.items():
            m = make((0.9, 0.7, 0.4))
            c0 = time.thread_time()
            for wo in wos:
                _core.testing.bsdf_sample(m, wo, u, wi, w, pdf, delta)
            t_sample[name].append((time.thread_time() - c0) / (n * len(wos)))
            c0 = time.thread_time()
            rays[name] = scenes[name].render_tile(0, 0, args.size, args.size, 0, args.spp, buf)["rays"]
            t_paths[name].append(time.thread_time() - c0)
    paths = args.size * args.size * args.spp
    per_ray = {name: statistics.median(t_paths[name]) / rays[name] for name in LOBES}
    print(f"{'lobe':12s} {'sample ns':>10s} {'rays/path':>10s} {'Mrays/s':>8s} {'ray time/phong':>15s}")
    for name in LOBES:
        ts = statistics.median(t_sample[name])
        print(f"{name:12s} {ts * 1e9:10.1f} {rays[name] / paths:10.2f} {1e-6 / per_ray[name]:8.2f} "
              f"{per_ray[name] / per_ray['phong']:15.3f}")
    if args.markdown:
        sys.path.insert(0, os.path.join(ROOT, "tools"))
        import runinfo
        rows = [[name, f"{statistics.median(t_sample[name]) * 1e9:.1f}", f"{rays[name] / paths:.2f}",
                 f"{1e-6 / per_ray[name]:.2f}", f"{per_ray[name] / per_ray['phong']:.3f}"] for name in LOBES]
        print("\n" + runinfo.header(runinfo.command_line("tools/bench/bench_microfacet.py")))
        print(f"\nOne thread, medians of {args.rounds} rounds; a {args.size}×{args.size} glossy scene at {args.spp} spp.\n")
        print(runinfo.md_table(["lobe", "sample (ns)", "rays/path", "Mrays/s", "ray time / Phong"], rows))


if __name__ == "__main__":
    main()
