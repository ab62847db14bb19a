"""Equal-time error of Kajiya against Cycles on one .blend.

    .venv/bin/python tools/compare.py FILE.blend --report DIR
        [--budgets 1 2 4 8] [--reference-samples 4096] [--resolution 128 128]
        [--max-bounces N] [--show-budget S] [--adaptive-threshold X]
        [--reference mean|own] [--cycles-calibrate] [--kajiya SETTING=VALUE ...] [--markdown]

Both engines render the file at matched settings (resolution, max bounces,
Cycles with a 1 px box filter, no denoising, clamping or adaptive sampling
unless --adaptive-threshold, light threshold 0, blur glossy 0, CPU; both all
threads) once for every time budget (Kajiya: scene.kajiya.time_limit,
Cycles: scene.cycles.time_limit, both under a sample cap of 2^24, so the
clock stops them), alternating engines so that any load on the machine falls
on both alike. Cycles honours time_limit in background bpy (checked on every
run and reported); if one of its renders misses its budget by more than half,
or with --cycles-calibrate, Cycles renders instead a sample count calibrated
from its measured samples per second, and the report says so.

The reference R is the mean of both engines' converged renders, each
--reference-samples per pixel in two halves of independent seeds (the budget
renders use seed 0, the halves 1 and 2, so the errors are not correlated with
the reference). With --reference own each engine is measured against its own
converged render instead: how fast it converges, not to what, for scenes
whose models differ by design (the thesis's Phong lobes against Cycles'
microfacet ones). The halves give each pixel's noise, hence the reference's own
noise floor and a bias test between the engines.

DIR receives report.md, report.csv, report.json (the figures the tables
show, for tools/bench/suite.py), error_vs_time.png, side_by_side.png,
error_heatmap.png, agreement.png and the EXRs (exr/). The Markdown tables are
printed at the end; with --markdown after a header line (date, machine,
Kajiya's commit, Cycles' version) and the command, as docs/benchmarks.md
holds them.
"""

import argparse
import csv
import json
import math
import os
import re
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENGINES = ("KAJIYA", "CYCLES")
NAMES = {"KAJIYA": "Kajiya", "CYCLES": "Cycles"}
SAMPLE_CAP = 1 << 24
LUMA = np.array([0.2126, 0.7152, 0.0722])
REL_EPS = 0.01  # relMSE = mean (I - R)^2 / (R^2 + REL_EPS)
BLOCK = 8


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blend")
    p.add_argument("--report", required=True, metavar="DIR")
    p.add_argument("--budgets", type=float, nargs="+", default=[1.0, 2.0, 4.0, 8.0], metavar="S",
                   help="render-time budgets in seconds (default 1 2 4 8)")
    p.add_argument("--reference-samples", type=int, default=4096, metavar="N",
                   help="samples per pixel of each engine's converged render (default 4096)")
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128), metavar=("W", "H"))
    p.add_argument("--max-bounces", type=int, help="default: the file's Kajiya Max Bounces")
    p.add_argument("--show-budget", type=float, metavar="S",
                   help="budget of the side-by-side images (default: the middle one)")
    p.add_argument("--adaptive-threshold", type=float, metavar="X",
                   help="turn on adaptive sampling in both engines at this noise threshold")
    p.add_argument("--reference", choices=("mean", "own"), default="mean",
                   help="mean: both engines against the mean of their converged renders (default); own: "
                        "each against its own, for scenes whose models differ by design (convergence, not bias)")
    p.add_argument("--cycles-calibrate", action="store_true",
                   help="give Cycles samples = measured samples/s x budget instead of time_limit")
    p.add_argument("--kajiya", action="append", default=[], metavar="SETTING=VALUE",
                   help="set scene.kajiya.SETTING for Kajiya's renders, e.g. use_caustic_sampling=1 (repeatable)")
    p.add_argument("--markdown", action="store_true",
                   help="end with the tables under a header line (date, machine, commit, Cycles), for docs/benchmarks.md")
    args = p.parse_args(argv)
    try:
        args.kajiya = [kv.split("=", 1) for kv in args.kajiya]
        if any(len(kv) != 2 or not kv[0] for kv in args.kajiya):
            raise ValueError
    except ValueError:
        p.error("--kajiya takes SETTING=VALUE")
    args.budgets = sorted(set(args.budgets))
    if any(b <= 0 for b in args.budgets):
        p.error("budgets must be positive")
    if args.reference_samples < 2:
        p.error("--reference-samples must be at least 2 (two halves)")
    return args


# ---- rendering ---------------------------------------------------------------------------

class Renderer:
    def __init__(self, bpy, blend, args, exr_dir):
        self.bpy, self.blend, self.args, self.exr_dir = bpy, blend, args, exr_dir
        self.stats_lines = []
        # Persistent: open_mainfile clears the other handlers.
        handler = bpy.app.handlers.persistent(lambda *a: self._on_stats(*a))
        bpy.app.handlers.render_stats.append(handler)
        bpy.ops.wm.open_mainfile(filepath=blend)
        scene = bpy.context.scene
        self.overrides = getattr(args, "kajiya", [])  # spp_error.py passes its own args, without them
        for key, value in self.overrides:
            if key not in scene.kajiya.bl_rna.properties or key == "rna_type":
                sys.exit(f"compare.py: error: --kajiya: scene.kajiya has no setting '{key}'")
        self._overrides(scene)
        self.max_bounces = args.max_bounces if args.max_bounces is not None else scene.kajiya.max_bounces
        self.file_settings = {k: getattr(scene.kajiya, k) for k in
                              ("shadow_rays", "branch_rays", "use_mis", "use_caustic_sampling", "glossy_model")}
        self.sampling_pattern = scene.cycles.sampling_pattern
        w, h = args.resolution
        # Enough tiles for every thread (Kajiya renders one tile per thread).
        tile = 64
        while tile > 16 and math.ceil(w / tile) * math.ceil(h / tile) < 4 * (os.cpu_count() or 1):
            tile //= 2
        self.tile_size = tile

    def _overrides(self, scene):
        """--kajiya SETTING=VALUE, converted to the setting's type."""
        k = scene.kajiya
        for key, value in self.overrides:
            current = getattr(k, key)
            if isinstance(current, bool):
                v = value.strip().lower() in ("1", "true", "on", "yes")
            elif isinstance(current, (int, float)):
                v = type(current)(float(value)) if isinstance(current, int) else float(value)
            else:
                v = value
            setattr(k, key, v)

    def _on_stats(self, *a):
        if a and isinstance(a[0], str):
            self.stats_lines.append(a[0])

    def _setup(self, engine, seed, samples, time_limit):
        bpy, args = self.bpy, self.args
        bpy.ops.wm.open_mainfile(filepath=self.blend)
        scene = bpy.context.scene
        scene.render.engine = engine
        r = scene.render
        r.resolution_x, r.resolution_y = args.resolution
        r.resolution_percentage = 100
        r.threads_mode = 'AUTO'
        r.use_persistent_data = False
        n = self.max_bounces
        adaptive = args.adaptive_threshold is not None
        k = scene.kajiya
        self._overrides(scene)
        k.samples, k.time_limit, k.seed = samples, time_limit, seed
        k.max_bounces = n
        k.use_adaptive_sampling = adaptive
        if adaptive:
            k.adaptive_threshold = args.adaptive_threshold
        k.sample_clamp = 0.0
        k.tile_size = self.tile_size
        c = scene.cycles
        c.device = 'CPU'
        c.samples, c.time_limit, c.seed = samples, time_limit, seed
        c.use_animated_seed = False
        c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = n
        c.volume_bounces = c.transparent_max_bounces = n
        c.pixel_filter_type, c.filter_width = 'BOX', 1.0
        c.use_denoising = False
        c.use_adaptive_sampling = adaptive
        if adaptive:
            c.adaptive_threshold = args.adaptive_threshold
        c.sample_clamp_direct = c.sample_clamp_indirect = 0.0
        c.light_sampling_threshold = 0.0
        c.blur_glossy = 0.0
        c.caustics_reflective = c.caustics_refractive = True
        return scene

    def render(self, engine, tag, seed, samples, time_limit=0.0):
        """Renders, returns a dict: image (h, w, 3) float64, wall time,
        engine-reported render time, samples per pixel."""
        from exr import exr_string_attributes, read_exr, set_exr_output
        bpy = self.bpy
        scene = self._setup(engine, seed, samples, time_limit)
        path = os.path.join(self.exr_dir, f"{tag}.exr")
        set_exr_output(scene, path)
        self.stats_lines = []
        t0 = time.perf_counter()
        result = bpy.ops.render.render(write_still=True)
        wall = time.perf_counter() - t0
        if "FINISHED" not in result or not os.path.isfile(path):
            raise RuntimeError(f"{engine} render {tag} failed: {result}")
        img = read_exr(bpy, path)[..., :3].astype(np.float64)
        meta = exr_string_attributes(path)
        if engine == "KAJIYA":
            spp = float(meta.get("Kajiya Samples", "nan"))
            rtime = float(meta.get("Kajiya Time", "nan"))
        else:
            spp = self._cycles_samples(samples)
            rtime = _clock(meta.get("cycles.ViewLayer.render_time")) or float("nan")
        return {"image": img, "wall": wall, "render_time": rtime, "spp": spp, "path": path}

    def _cycles_samples(self, cap):
        """Cycles' stats line reads "Sample N/cap": the last N > 0 is the
        sample count it reached (metadata only holds the cap)."""
        last = None
        for line in self.stats_lines:
            m = re.search(r"Sample (\d+)/(\d+)", line)
            if m and int(m.group(1)) > 0:
                last = int(m.group(1))
        return float("nan") if last is None else float(last)


def _finite(x, fallback):
    return x if isinstance(x, float) and math.isfinite(x) and x > 0 else fallback


def _clock(s):
    """'mm:ss.xx' or 'hh:mm:ss.xx' -> seconds."""
    if not s:
        return None
    try:
        parts = [float(x) for x in s.strip().split(":")]
    except ValueError:
        return None
    t = 0.0
    for x in parts:
        t = 60.0 * t + x
    return t


# ---- metrics -----------------------------------------------------------------------------

def errors(img, ref):
    d2 = (img - ref) ** 2
    mse = float(d2.mean())
    return {"mse": mse, "rmse": math.sqrt(mse), "relmse": float((d2 / (ref ** 2 + REL_EPS)).mean())}


def luminance(img):
    return img @ LUMA


def block_mean(x, b=BLOCK):
    h, w = x.shape[:2]
    hb, wb = h // b, w // b
    return x[:hb * b, :wb * b].reshape(hb, b, wb, b, *x.shape[2:]).mean(axis=(1, 3))


def agreement(k1, k2, c1, c2):
    """Converged Kajiya (mean of halves k1, k2) against converged Cycles:
    relative differences overall and per block, and what noise alone gives."""
    K, C = (k1 + k2) / 2, (c1 + c2) / 2
    LK, LC = luminance(K), luminance(C)
    mean_rel = (LK.mean() - LC.mean()) / max((LK.mean() + LC.mean()) / 2, 1e-12)
    bK, bC = block_mean(LK), block_mean(LC)
    # Variance of a block mean: per pixel (x1 - x2)^2 / 4 for the mean of two
    # halves, summed over the block's pixels / pixels^2.
    vK = block_mean((luminance(k1) - luminance(k2)) ** 2 / 4) / BLOCK ** 2
    vC = block_mean((luminance(c1) - luminance(c2)) ** 2 / 4) / BLOCK ** 2
    scale = np.maximum((bK + bC) / 2, 1e-3 * max(float(np.mean(bK + bC) / 2), 1e-12))
    rel = (bK - bC) / scale
    noise_rel = np.sqrt(vK + vC) / scale
    # A floor of 1e-4 relative: noiseless blocks (a constant world) differ
    # by float rounding (~1e-5 between the engines' colour conversions).
    z = (bK - bC) / np.sqrt(vK + vC + (1e-4 * scale) ** 2)
    i = np.unravel_index(np.argmax(np.abs(rel)), rel.shape)
    # The floors every error curve approaches: the reference's own noise,
    # and (for each engine) half the engines' disagreement, noise removed.
    ref_var = ((k1 - k2) ** 2 + (c1 - c2) ** 2) / 16
    R = (K + C) / 2
    half_gap2 = np.maximum(((K - C) / 2) ** 2 - ((k1 - k2) ** 2 + (c1 - c2) ** 2) / 16, 0)
    return {
        "mean_rel_diff": float(mean_rel),
        "block_rel_max": float(np.abs(rel).max()), "block_rel_rms": float(np.sqrt(np.mean(rel ** 2))),
        "block_rel_max_at": (int(i[1] * BLOCK), int(i[0] * BLOCK)),
        "block_noise_rel_rms": float(np.sqrt(np.mean(noise_rel ** 2))),
        "block_z_max": float(np.abs(z).max()), "block_z_rms": float(np.sqrt(np.mean(z ** 2))),
        "blocks_over_3sigma": float(np.mean(np.abs(z) > 3)), "blocks": int(rel.size),
        "ref_noise_mse": float(ref_var.mean()), "ref_noise_relmse": float((ref_var / (R ** 2 + REL_EPS)).mean()),
        "gap_mse": float(half_gap2.mean()), "gap_relmse": float((half_gap2 / (R ** 2 + REL_EPS)).mean()),
        "rel_map": rel, "z_map": z,
    }


def time_to_error(points, target):
    """Time an engine needs to reach `target` error, from its (time, error)
    points: log-log interpolation between the bracketing budgets, else
    extrapolation from the nearest end at slope -1 (error ~ 1/t).
    Returns (time, extrapolated)."""
    pts = sorted(p for p in points if p[0] > 0 and p[1] > 0)
    if not pts or not target > 0:
        return float("nan"), True
    for (t0, e0), (t1, e1) in zip(pts, pts[1:]):
        if (e0 - target) * (e1 - target) <= 0 and e0 != e1:
            f = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0))), False
    t_end, e_end = pts[0] if target > pts[0][1] else pts[-1]
    return t_end * e_end / target, True


# ---- images ------------------------------------------------------------------------------

def tonemap(img):
    x = np.clip(img, 0.0, 1.0)
    x = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.flipud(x)  # EXR rows come bottom first


def write_images(out, runs, shown, ref, agree, plt):
    k, c = runs[("KAJIYA", shown)], runs[("CYCLES", shown)]
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.4))
    for ax, (title, img) in zip(axes, ((f"Kajiya, {shown:g} s budget\n{k['spp']:.0f} spp, relMSE {k['relmse']:.3g}", k["image"]),
                                       (f"Cycles, {shown:g} s budget\n~{c['spp']:.0f} spp, relMSE {c['relmse']:.3g}", c["image"]),
                                       ("Reference\n(mean of both converged)", ref))):
        ax.imshow(tonemap(img), interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "side_by_side.png"), dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    maps = [((r["image"] - ref) ** 2 / (ref ** 2 + REL_EPS)).mean(axis=2) for r in (k, c)]
    hi = max(float(np.quantile(np.concatenate([m.ravel() for m in maps]), 0.999)), 1e-12)
    lo = hi * 1e-4
    from matplotlib.colors import LogNorm
    for ax, name, m in zip(axes, ("Kajiya", "Cycles"), maps):
        im = ax.imshow(np.flipud(np.clip(m, lo, hi)), norm=LogNorm(lo, hi), cmap="inferno", interpolation="nearest")
        ax.set_title(f"{name} at {shown:g} s: (I-R)^2/(R^2+{REL_EPS})\nmean {m.mean():.3g}", fontsize=10)
        ax.axis("off")
    fig.colorbar(im, ax=axes, shrink=0.85)
    fig.savefig(os.path.join(out, "error_heatmap.png"), dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    rel, z = agree["rel_map"], agree["z_map"]
    a = max(float(np.abs(rel).max()), 1e-6)
    im0 = axes[0].imshow(np.flipud(rel), cmap="RdBu_r", vmin=-a, vmax=a, interpolation="nearest")
    axes[0].set_title(f"converged (Kajiya - Cycles) / mean, {BLOCK}x{BLOCK} blocks\n"
                      f"red: Kajiya brighter; max |d| {a:.3g}", fontsize=10)
    fig.colorbar(im0, ax=axes[0], shrink=0.85)
    zm = max(float(np.abs(z).max()), 3.0)
    im1 = axes[1].imshow(np.flipud(z), cmap="RdBu_r", vmin=-zm, vmax=zm, interpolation="nearest")
    axes[1].set_title("the same in noise sigmas (z)\n|z| > 3 is more than noise", fontsize=10)
    fig.colorbar(im1, ax=axes[1], shrink=0.85)
    for ax in axes:
        ax.axis("off")
    fig.savefig(os.path.join(out, "agreement.png"), dpi=100)
    plt.close(fig)


def write_plot(out, runs, budgets, agree, plt):
    import matplotlib.ticker
    matplotlib = sys.modules["matplotlib"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, key, label, floor_key in ((axes[0], "relmse", "relMSE", "ref_noise_relmse"),
                                      (axes[1], "rmse", "RMSE", "ref_noise_mse")):
        for engine, style in (("KAJIYA", "o-"), ("CYCLES", "s-")):
            t = np.array([runs[(engine, b)]["wall"] for b in budgets])
            e = np.array([runs[(engine, b)][key] for b in budgets])
            ax.loglog(t, e, style, label=NAMES[engine])
            slope = -1.0 if key == "relmse" else -0.5
            tt = np.array([t.min(), t.max()])
            ax.loglog(tt, e[0] * (tt / t[0]) ** slope, ":", color=ax.lines[-1].get_color(), alpha=0.6)
        floor = agree[floor_key] if key == "relmse" else math.sqrt(agree[floor_key])
        ax.axhline(floor, color="grey", ls="--", lw=1, label="reference noise")
        gap = agree["gap_relmse"] if key == "relmse" else math.sqrt(agree["gap_mse"])
        if gap > 0:
            ax.axhline(gap, color="tab:red", ls="--", lw=1, label="half the engines' gap")
        ax.set_xlabel("wall time of the render call (s)")
        ax.set_ylabel(label)
        ax.set_title(f"{label} vs time (dotted: slope {'-1' if key == 'relmse' else '-1/2'})", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "error_vs_time.png"), dpi=100)
    plt.close(fig)


# ---- report ------------------------------------------------------------------------------

def g(x, d=3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{d}g}"


def md_table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---:" if i else "---" for i in range(len(head))) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def main(argv=None):
    args = parse_args(sys.argv[1:] if argv is None else argv)
    blend = os.path.abspath(args.blend)
    if not os.path.isfile(blend):
        sys.exit(f"compare.py: error: no such file: {blend}")
    out = os.path.abspath(args.report)
    exr_dir = os.path.join(out, "exr")
    os.makedirs(exr_dir, exist_ok=True)
    t_start = time.perf_counter()
    load_before = os.getloadavg()[0]

    try:
        import matplotlib
    except ImportError:
        sys.exit("compare.py: error: the report's plots need matplotlib, which tools/requirements.txt "
                 "installs: .venv/bin/pip install -r tools/requirements.txt (or ./tools/setup.sh)")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import bpy
    sys.path.insert(0, ROOT)
    import addon
    addon.register()

    R = Renderer(bpy, blend, args, exr_dir)
    w, h = args.resolution
    # Warm-up: the first render of each engine in a process pays one-off costs.
    old = args.resolution
    args.resolution = (16, 16)
    for engine in ENGINES:
        R.render(engine, f"warmup_{engine.lower()}", 0, 4)
    args.resolution = old

    # Budgets, engines alternating.
    cycles_mode = "calibrated" if args.cycles_calibrate else "time_limit"
    cycles_rate = None
    notes = []
    runs = {}
    for b in args.budgets:
        for engine in ENGINES:
            if engine == "CYCLES" and cycles_mode == "calibrated":
                if cycles_rate is None:
                    probe = R.render("CYCLES", "calibrate_cycles", 0, 64)
                    cycles_rate = 64 / probe["render_time" if probe["render_time"] > 0 else "wall"]
                    notes.append(f"Cycles calibrated: {cycles_rate:.1f} samples/s from a 64-sample render.")
                spp = max(1, int(round(cycles_rate * b)))
                r = R.render(engine, f"cycles_{b:g}s", 0, spp)
                r["spp"] = spp
            else:
                r = R.render(engine, f"{engine.lower()}_{b:g}s", 0, SAMPLE_CAP, time_limit=b)
            runs[(engine, b)] = r
            print(f"compare: {NAMES[engine]} budget {b:g} s: wall {r['wall']:.2f} s, render {r['render_time']:.2f} s, "
                  f"{r['spp']:.1f} spp", flush=True)
            if engine == "CYCLES" and cycles_mode == "time_limit":
                rt = _finite(r["render_time"], r["wall"])
                if not (0.5 * b <= rt <= 1.5 * b + 0.5):
                    cycles_mode = "calibrated"
                    cycles_rate = r["spp"] / rt if r["spp"] > 0 else None
                    notes.append(f"Cycles did not honour time_limit ({rt:.2f} s for a {b:g} s budget): "
                                 "the remaining budgets use calibrated sample counts.")
    if cycles_mode == "time_limit":
        worst = max(abs(_finite(runs[("CYCLES", b)]["render_time"], runs[("CYCLES", b)]["wall"]) - b) / b
                    for b in args.budgets)
        notes.append(f"Cycles honoured time_limit: its reported render time was within {worst * 100:.0f}% "
                     f"of every budget.")

    # References: two halves per engine, independent seeds.
    half = args.reference_samples // 2
    refs = {}
    for engine in ENGINES:
        refs[engine] = [R.render(engine, f"{engine.lower()}_ref_seed{s}", s, half) for s in (1, 2)]
        print(f"compare: {NAMES[engine]} reference {2 * half} spp: "
              f"{sum(r['wall'] for r in refs[engine]):.1f} s", flush=True)
    k1, k2 = (r["image"] for r in refs["KAJIYA"])
    c1, c2 = (r["image"] for r in refs["CYCLES"])
    ref = ((k1 + k2) / 2 + (c1 + c2) / 2) / 2
    agree = agreement(k1, k2, c1, c2)

    own = {"KAJIYA": (k1 + k2) / 2, "CYCLES": (c1 + c2) / 2}
    for (engine, _), r in runs.items():
        r.update(errors(r["image"], own[engine] if args.reference == "own" else ref))
        r["eff_relmse"] = 1.0 / (r["relmse"] * r["wall"])
        r["eff_mse"] = 1.0 / (r["mse"] * r["wall"])

    # Equal-time ratios and equal-error times.
    pts = {e: {m: [(runs[(e, b)]["wall"], runs[(e, b)][m]) for b in args.budgets] for m in ("relmse", "mse")}
           for e in ENGINES}
    comp = []
    for b in args.budgets:
        k, c = runs[("KAJIYA", b)], runs[("CYCLES", b)]
        tk, xk = time_to_error(pts["KAJIYA"]["relmse"], c["relmse"])
        tc, xc = time_to_error(pts["CYCLES"]["relmse"], k["relmse"])
        comp.append({"budget": b, "relmse_ratio": k["relmse"] / c["relmse"], "mse_ratio": k["mse"] / c["mse"],
                     "kajiya_time_to_cycles": tk, "kajiya_time_extrapolated": xk,
                     "cycles_time_to_kajiya": tc, "cycles_time_extrapolated": xc,
                     "speedup": c["wall"] / tk if tk > 0 else float("nan")})

    shown = args.show_budget if args.show_budget in args.budgets else args.budgets[(len(args.budgets) - 1) // 2]
    write_images(out, runs, shown, ref, agree, plt)
    write_plot(out, runs, args.budgets, agree, plt)

    # CSV: one row per engine and budget.
    with open(os.path.join(out, "report.csv"), "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["engine", "budget_s", "wall_s", "render_s", "spp", "rmse", "mse", "relmse",
                     "relmse_minus_ref_noise", "relmse_times_spp", "eff_1_over_relmse_t", "eff_1_over_mse_t",
                     "equal_time_relmse_ratio_k_over_c", "equal_time_mse_ratio_k_over_c",
                     "other_engine_time_to_this_relmse_s", "other_engine_time_extrapolated"])
        for cm in comp:
            b = cm["budget"]
            for engine in ENGINES:
                r = runs[(engine, b)]
                other_t, other_x = ((cm["cycles_time_to_kajiya"], cm["cycles_time_extrapolated"]) if engine == "KAJIYA"
                                    else (cm["kajiya_time_to_cycles"], cm["kajiya_time_extrapolated"]))
                wr.writerow([NAMES[engine], b, f"{r['wall']:.4f}", f"{r['render_time']:.4f}", f"{r['spp']:.2f}",
                             f"{r['rmse']:.6g}", f"{r['mse']:.6g}", f"{r['relmse']:.6g}",
                             f"{r['relmse'] - agree['ref_noise_relmse']:.6g}", f"{r['relmse'] * r['spp']:.6g}",
                             f"{r['eff_relmse']:.6g}", f"{r['eff_mse']:.6g}",
                             f"{cm['relmse_ratio']:.4f}", f"{cm['mse_ratio']:.4f}",
                             f"{other_t:.4f}", int(other_x)])

    with open(os.path.join(out, "report.json"), "w") as f:
        json.dump({"cycles_mode": cycles_mode, "agreement": {k: v for k, v in agree.items() if isinstance(v, (int, float))},
                   "comparison": comp,
                   "runs": {f"{e}/{b:g}": {k: runs[(e, b)][k] for k in ("wall", "render_time", "spp", "mse", "relmse")}
                            for e in ENGINES for b in args.budgets}}, f, indent=1, default=float)

    # Markdown.
    rows1 = []
    for b in args.budgets:
        for engine in ENGINES:
            r = runs[(engine, b)]
            rows1.append([f"{b:g}", NAMES[engine], f"{r['wall']:.2f}", f"{r['render_time']:.2f}",
                          ("~" if engine == "CYCLES" and cycles_mode == "time_limit" else "") + f"{r['spp']:.0f}",
                          g(r["rmse"], 4), g(r["relmse"], 4), g(r["relmse"] * r["spp"], 3),
                          g(r["eff_relmse"], 4), g(r["eff_mse"], 4)])
    t1 = md_table(["budget s", "engine", "wall s", "render s", "spp", "RMSE", "relMSE", "relMSE·spp",
                   "1/(relMSE·t)", "1/(MSE·t)"], rows1)
    rows2 = []
    for cm in comp:
        rows2.append([f"{cm['budget']:g}", f"{cm['relmse_ratio']:.3f}", f"{cm['mse_ratio']:.3f}",
                      f"{cm['kajiya_time_to_cycles']:.2f}" + ("*" if cm["kajiya_time_extrapolated"] else ""),
                      f"{cm['cycles_time_to_kajiya']:.2f}" + ("*" if cm["cycles_time_extrapolated"] else ""),
                      f"{cm['speedup']:.2f}"])
    t2 = md_table(["budget s", "relMSE K/C (equal time)", "MSE K/C (equal time)",
                   "Kajiya s to Cycles' relMSE", "Cycles s to Kajiya's relMSE",
                   "Cycles t / Kajiya t (equal relMSE)"], rows2)
    a = agree
    t3 = md_table(["measure", "value"], [
        ["mean relative difference of luminance, (K − C)/mean", f"{a['mean_rel_diff'] * 100:+.3f}%"],
        [f"{BLOCK}×{BLOCK} block relative difference, max \\|d\\| (at x, y px from bottom left)",
         f"{a['block_rel_max'] * 100:.2f}% at {a['block_rel_max_at']}"],
        [f"{BLOCK}×{BLOCK} block relative difference, RMS", f"{a['block_rel_rms'] * 100:.2f}%"],
        ["  the same expected from noise alone (RMS)", f"{a['block_noise_rel_rms'] * 100:.2f}%"],
        ["block z = difference / noise σ: RMS, max \\|z\\|", f"{a['block_z_rms']:.2f}, {a['block_z_max']:.1f}"],
        ["blocks with \\|z\\| > 3", f"{a['blocks_over_3sigma'] * 100:.1f}% of {a['blocks']} (noise alone: 0.3%)"],
        ["reference noise floor: relMSE, MSE", f"{g(a['ref_noise_relmse'])}, {g(a['ref_noise_mse'])}"],
        ["half the engines' gap (noise removed): relMSE, MSE", f"{g(a['gap_relmse'])}, {g(a['gap_mse'])}"],
    ])
    ref_time = {e: sum(r["wall"] for r in refs[e]) for e in ENGINES}
    fs = R.file_settings
    total = time.perf_counter() - t_start
    cmd = "tools/compare.py " + " ".join(sys.argv[1:] if argv is None else argv)
    md = f"""# Kajiya vs Cycles: equal-time error on `{os.path.basename(blend)}`

`{cmd}`

{w}×{h}, max bounces {R.max_bounces}, {os.cpu_count()} CPUs (both engines all threads),
budgets {', '.join(f'{b:g}' for b in args.budgets)} s, reference {2 * half} spp per engine, errors against
{"each engine's own converged render" if args.reference == "own" else "the mean of both converged renders"}
(Kajiya {ref_time['KAJIYA']:.1f} s, Cycles {ref_time['CYCLES']:.1f} s). Cycles: CPU, box filter 1 px, no denoising, no clamping,
{'adaptive sampling at ' + str(args.adaptive_threshold) if args.adaptive_threshold is not None else 'no adaptive sampling'},
light threshold 0, blur glossy 0, sampling pattern {R.sampling_pattern}. Kajiya: shadow rays {fs['shadow_rays']},
reflection rays {fs['branch_rays']}, MIS {'on' if fs['use_mis'] else 'off'}, caustic sampling
{'on' if fs['use_caustic_sampling'] else 'off'}, glossy model {fs['glossy_model']}, tile {R.tile_size} px.
Cycles mode: **{cycles_mode}**. {' '.join(notes)}
Load average {load_before:.2f} before the run, {os.getloadavg()[0]:.2f} after; total {total:.0f} s.

## Error at equal time

{t1}

{t2}

## Agreement of the converged images

{t3}

![error vs time](error_vs_time.png)

![side by side](side_by_side.png)

![error heat map](error_heatmap.png)

![agreement](agreement.png)

## How to read it

- **Errors** are over all three colour channels (alpha ignored) against the
  reference R, the mean of both engines' converged renders: RMSE =
  √mean (I−R)², relMSE = mean (I−R)²/(R²+{REL_EPS}) (the 0.01 keeps dark pixels
  from dominating). *wall s* is the whole `bpy.ops.render.render` call (export,
  BVH build or Cycles' sync included), the time every derived figure uses;
  *render s* is the engine's own clock, the one its time limit stops.
  Cycles' spp is read from its status line ("Sample N/…"), Kajiya's from its
  EXR metadata (mean over pixels).
- **relMSE·spp** is the error of one sample per pixel (constant if error ∝
  1/samples): it separates how noisy each sample is from how fast samples are
  taken (Cycles' is approximate, its spp being read from the status line).
- **relMSE K/C < 1** means Kajiya is less noisy at equal time. For an
  unbiased renderer MSE ∝ 1/t (the dotted lines), so 1/(relMSE·t), the
  **efficiency**, should be roughly constant over the budgets; the ratio of two
  engines' efficiencies is how many times longer the other needs for the same
  error. At small budgets fixed costs (export, BVH build, kernel set-up) bend
  the curves down.
- **Equal-error times** interpolate each engine's relMSE log-log between its
  budgets; * marks an extrapolation at slope −1 outside the measured range.
  *Cycles t / Kajiya t* > 1: Kajiya reaches Cycles' error at that budget sooner.
- **Floors**: the error against R cannot fall below the reference's own noise
  (estimated from the two halves; every measured error includes it) nor, for
  each engine, below half the engines' systematic gap ((K−C)/2)². When an
  engine's curve flattens near these lines, the reference is not converged
  enough or the engines differ, and the ratios stop meaning noise.
- **Agreement** compares the two converged images: a mean relative
  difference much larger than its noise, or many {BLOCK}×{BLOCK} blocks with |z| > 3,
  is bias (different light transport or material models), not noise; *the
  same expected from noise alone* is what the block RMS would be if the
  engines agreed exactly. agreement.png shows where.
"""
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(md)
    print()
    print(t1)
    print()
    print(t2)
    print()
    print(t3)
    print(f"\ncompare: Cycles mode {cycles_mode}. {' '.join(notes)}")
    print(f"compare: report in {out} ({total:.0f} s)", flush=True)
    if args.markdown:
        import runinfo
        print("\n" + runinfo.header(cmd) + f"\n\n{w}×{h}, max bounces {R.max_bounces}, reference "
              f"{2 * half} spp per engine ({'each against its own' if args.reference == 'own' else 'the mean of both'}), "
              f"Cycles mode {cycles_mode}.\n\n{t2}\n\n{t1}\n\n{t3}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
