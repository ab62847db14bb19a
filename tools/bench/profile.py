"""Where a sample's time goes: perf's CPU-time samples of fixed-spp renders
of .blend files, grouped by the core's parts (traversal, light sampling,
BSDF, shader programs, sampler, integrator, set-up), in ms of CPU.

    .venv/bin/python tools/bench/profile.py FILE.blend [...] [--spp 64]
        [--resolution 128 128] [--before DIR] [--markdown]

Each file is rendered by tools/render.py through Kajiya at --spp, one
thread, seed 1, under `perf record -e cpu-clock` (a software clock: it
counts the process's own CPU time, so the figures do not depend on how
busy the machine is, only on what the caches see). With --before DIR (a
checkout of another commit with its core built) each file is rendered by
both, alternating, and every cell reads `before -> after`. The run
includes bpy's start and the export ("outside the core"); the core's rows
are the render and its set-up. Needs perf (linux-tools).
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HZ = 4000

# The first group whose pattern a symbol of the core (or libm) matches.
GROUPS = [
    ("traversal", r"^(bvh_intersect|bvh_occluded|tri4_candidates|tri4_test|intersect_triangle|intersect_t_in_double|slab4"
                  r"|scene_intersect|scene_occluded|intersect_visible|instance_|inst_|occluded|shadow_transmittance"
                  r"|intersect_shape|top_)"),
    ("light sampling", r"^(sph_rect|sample_shape|light_|finish_area|sph_tri|tri_solid|tri_pdf|spread_|sample_concentric"
                       r"|environment_|env_|sun_|technique_pdf|__ieee754_acos|__ieee754_atan2|__atan2|__acos|acos@plt"
                       r"|lt_|__sincos_fma$)"),
    ("BSDF eval/sample", r"^(bsdf_|microfacet|layered_|layer_albedo|multiscatter|table_2d|fresnel|mf_|eval_layered"
                         r"|pdf_layered|lobe_|sheen|gen_schlick|reflection_fresnel|sample_ggx|sample_beckmann"
                         r"|dielectric_fresnel|glass_|sample_cos|__sincosf|cos_pow|bump_term|split_by_kind|first_hit"
                         r"|first_bounce)"),
    ("shader program, textures", r"^(svm|snoise|fractal|jenkins|noise|perlin|voronoi|texture|image_|tex_|hash_"
                                 r"|musgrave|wave|gradient|checker|ramp|mix_)"),
    ("sampler", r"^(sampler|sobol|pcg|owen|nested_uniform|laine_karras|bounce_dim)"),
    ("integrator, hit points, film", r"^(trace_from|scatter|direct_light|surface_at|hit_point|offset_ray_origin"
                                     r"|render_tile|camera_ray|surface_bsdf|transparent|frame_|anisotropic_frame"
                                     r"|link_receiver|path_|film|denoising|pass_)"),
    ("set-up (BVH build, Scene_init)", r"^(split_|build_|bvh_build|Scene_init|bvh_sah|partition|bin_|sah_|decide"
                                       r"|mesh_|centroid)"),
    ("other in the core (libm's fmin/fmax, ...)", r""),
]
OUTSIDE = "outside the core (Python, bpy start, export)"
CORE = ("_core.abi3.so", "libm.so.6")


def profile(tree, blend, a, tmp):
    data = os.path.join(tmp, "perf.data")
    cmd = ["perf", "record", "-q", "-e", "cpu-clock", "-F", str(HZ), "-o", data,
           os.path.join(tree, ".venv", "bin", "python"), os.path.join(tree, "tools", "render.py"), blend,
           "--engine", "KAJIYA", "--samples", str(a.spp), "--resolution", *map(str, a.resolution),
           "--threads", "1", "--seed", "1", "--out", os.path.join(tmp, "out.exr")]
    r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tree)
    if r.returncode:
        sys.exit(f"profile.py: {' '.join(cmd)} failed:\n{r.stderr[-2000:]}")
    rep = subprocess.run(["perf", "report", "-i", data, "--no-children", "--sort", "dso,symbol", "--stdio",
                          "-F", "sample,dso,symbol"], capture_output=True, text=True).stdout
    ms = {name: 0.0 for name, _ in GROUPS}
    ms[OUTSIDE] = 0.0
    for line in rep.splitlines():
        f = line.split()
        if len(f) < 4 or line.startswith("#") or not f[0].isdigit():
            continue
        n, dso, sym = int(f[0]), f[1], f[3]
        if dso not in CORE:
            ms[OUTSIDE] += 1000.0 * n / HZ
            continue
        ms[next(name for name, rx in GROUPS if re.search(rx, sym))] += 1000.0 * n / HZ
    return ms


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("blends", nargs="+")
    p.add_argument("--spp", type=int, default=64)
    p.add_argument("--resolution", type=int, nargs=2, default=(128, 128))
    p.add_argument("--before", metavar="DIR", help="a checkout (core built) to profile first, alternating")
    p.add_argument("--markdown", action="store_true")
    a = p.parse_args(argv)
    trees = ([os.path.abspath(a.before)] if a.before else []) + [ROOT]
    names = [os.path.splitext(os.path.basename(b))[0] for b in a.blends]
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for blend, name in zip(a.blends, names):
            for t in trees:
                res[(name, t)] = profile(t, os.path.abspath(blend), a, tmp)
                print(f"profile: {name} {t}: core {sum(v for k, v in res[(name, t)].items() if k != OUTSIDE):.0f} ms",
                      file=sys.stderr, flush=True)

    def cell(name, row):
        vals = []
        for t in trees:
            d = res[(name, t)]
            vals.append(sum(v for k, v in d.items() if k != OUTSIDE) if row == "core" else d[row])
        return " → ".join(f"{v:.0f}" for v in vals)

    rows = [g for g, _ in GROUPS] + [OUTSIDE, "core"]
    label = {"core": "**the core in all**"}
    header = f"CPU ms at {a.spp} spp, {a.resolution[0]}×{a.resolution[1]}, 1 thread" + (" (before → after)" if a.before else "")
    lines = [f"| {header} | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for r in rows:
        lines.append(f"| {label.get(r, r)} | " + " | ".join(cell(n, r) for n in names) + " |")
    if a.before:
        ratio = [sum(v for k, v in res[(n, ROOT)].items() if k != OUTSIDE)
                 / max(sum(v for k, v in res[(n, trees[0])].items() if k != OUTSIDE), 1e-9) for n in names]
        lines.append("| the core, after / before | " + " | ".join(f"{x:.2f}" for x in ratio) + " |")
    if not a.markdown:
        print("\n".join(l.replace("|", " ") for l in lines))
        return
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import runinfo
    cmd = "tools/bench/profile.py " + " ".join(sys.argv[1:] if argv is None else argv)
    print(runinfo.header(cmd) + "\n\n" + "\n".join(lines))


if __name__ == "__main__":
    main()
