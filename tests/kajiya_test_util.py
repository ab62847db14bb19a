"""Helpers for tests: rendering through bpy, and the statistics that turn
measured noise into tolerances (two engines agree within it: converge,
assert_agree). EXR reading lives in tools/exr.py, which the
tools use too."""

import os
from statistics import NormalDist

import numpy as np

from tools.exr import exr_string_attributes, read_exr, set_exr_output  # noqa: F401  (re-exported)


def sidak_z(alpha, m):
    """Two-sided z threshold at family-wise level alpha over m tests (Sidak)."""
    alpha_s = 1.0 - (1.0 - alpha) ** (1.0 / m)
    return NormalDist().inv_cdf(1.0 - alpha_s / 2.0)


def render_to_array(bpy, path, engine=None):
    """Renders the current scene to an EXR at path and reads it back."""
    scene = bpy.context.scene
    if engine:
        scene.render.engine = engine
    set_exr_output(scene, path)
    result = bpy.ops.render.render(write_still=True)
    assert "FINISHED" in result
    assert os.path.isfile(path)
    return read_exr(bpy, path)


def block_means(img, block):
    h, w = img.shape[:2]
    hb, wb = h // block, w // block
    return img[:hb * block, :wb * block, :3].reshape(hb, block, wb, block, 3).mean(axis=(1, 3))


def _t_quantile(z, nu):
    """Student's t quantile of nu degrees of freedom at the tail probability
    of the normal quantile z: the Cornish-Fisher expansion (Abramowitz &
    Stegun 26.7.5), within 2% in tail probability at z = 4 for nu >= 8
    (checked against the integrated density)."""
    g1 = (z ** 3 + z) / 4
    g2 = (5 * z ** 5 + 16 * z ** 3 + 3 * z) / 96
    g3 = (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / 384
    g4 = (79 * z ** 9 + 776 * z ** 7 + 1482 * z ** 5 - 1920 * z ** 3 - 945 * z) / 92160
    return z + g1 / nu + g2 / nu ** 2 + g3 / nu ** 3 + g4 / nu ** 4


def t_to_z(t, nu):
    """The normal score with the same tail probability as Student's t with
    nu degrees of freedom (arrays; nu may be inf): _t_quantile inverted by
    bisection on [0, |t|], where it is increasing."""
    t, nu = np.abs(np.asarray(t, float)), np.broadcast_to(np.asarray(nu, float), np.shape(t))
    lo, hi = np.zeros_like(t), t.copy()
    finite = np.isfinite(nu)
    for _ in range(60):
        mid = (lo + hi) / 2
        above = _t_quantile(mid, np.where(finite, nu, 1.0)) > t
        hi, lo = np.where(above, mid, hi), np.where(above, lo, mid)
    return np.where(finite, (lo + hi) / 2, t)


def block_z(a1, a2, b1, b2, block, rel_floor=0.0):
    """z scores of the block means of two renderers, each rendered twice with
    independent seeds. Each pixel's variance comes from its own two
    estimates, (x1 - x2)^2 / 2 per render, so the tolerance is the measured
    noise, not a guess; a block mean's variance is the sum over its pixels.
    That variance is itself an estimate, of one degree of freedom a pixel,
    so the difference over its square root is Student's t, not normal: its
    degrees of freedom by Welch-Satterthwaite (sum w)^2 / sum w^2 over the
    pixels' variances w of both renderers (32 for two 4x4 blocks alike), and
    the t turned into the normal score of equal tail probability, which the
    callers hold to sidak_z. (Read as normal, a t of 32 degrees of freedom
    passes 3.98 five times as often as the 7 in 10^5 intended.)"""
    def stats(x1, x2):
        mean = block_means((x1 + x2) / 2.0, block)
        var_pixel_of_mean = (x1[..., :3] - x2[..., :3]) ** 2 / 4.0
        var = block_means(var_pixel_of_mean, block) / (block * block)
        sq = block_means(var_pixel_of_mean ** 2, block) / (block * block) ** 3
        return mean, var, sq
    ma, va, sa = stats(a1, a2)
    mb, vb, sb = stats(b1, b2)
    floor = (rel_floor * np.maximum(np.abs(ma), np.abs(mb))) ** 2
    noise = va + vb
    with np.errstate(divide="ignore", invalid="ignore"):
        dof = np.where(sa + sb > 0, noise ** 2 / (sa + sb), np.inf)
    t = (ma - mb) / np.sqrt(np.maximum(noise + floor, 1e-30))
    return np.sign(t) * t_to_z(t, dof), ma, mb


def render_pairs(bpy, tmp_path, build, tag=""):
    """{(engine, seed): image} of Kajiya's and Cycles' renders, seeds 1 and
    2, each of the scene build(seed) sets up (and seeds, if it returns it)."""
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene = build(seed)
            if scene is not None:
                scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{tag}{engine}{seed}.exr"), engine)
    return images


def both(bpy, tmp_path, spp, tag):
    """{(engine, seed): image} of Kajiya's and Cycles' renders of the
    current scene at spp, seeds 1 and 2, each checked finite."""
    images = {}
    scene = bpy.context.scene
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene.kajiya.samples = scene.cycles.samples = spp
            scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{tag}{engine}{seed}.exr"), engine)
    for img in images.values():
        assert np.all(np.isfinite(img))
    return images


def converge(bpy, tmp_path, res, spp, tag):
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene = bpy.context.scene
            scene.render.resolution_x = scene.render.resolution_y = res
            scene.kajiya.samples = scene.cycles.samples = spp
            scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{tag}{engine}{seed}.exr"), engine)
    return images


def agree_with_cycles(bpy, tmp_path, build, block, families, label, rel_floor=1e-3):
    """render_pairs of build(seed), every image finite, then assert_agree;
    returns the images."""
    images = render_pairs(bpy, tmp_path, build)
    for img in images.values():
        assert np.all(np.isfinite(img))
    assert_agree(images, block, rel_floor=rel_floor, families=families, label=label)
    return images


def assert_agree(images, block, n_tests=None, rel_floor=1e-4, families=1, label=None):
    """Kajiya's and Cycles' block means agree within their measured noise
    (block_z), Sidak-corrected over n_tests (by default every block's
    channels, times `families` images tested alike) at family-wise level
    0.01. With a label, prints the image's mean ratio and worst |z|."""
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        block, rel_floor=rel_floor)
    threshold = sidak_z(0.01, z.size * families if n_tests is None else n_tests)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    if label is not None:
        print(f"{label}: mean ratio {mk.mean() / mc.mean():.4f}, max |z| {np.abs(z).max():.2f}")
    assert np.abs(z).max() < threshold, (
        f"block {worst}: Kajiya {mk[worst]} vs Cycles {mc[worst]}, z = {z[worst]:.2f} (threshold {threshold:.2f}); "
        f"whole image {mk.mean() / mc.mean():.4f}")


def record_films_and_tiles(monkeypatch, record=lambda args, kwargs: sorted(kwargs)):
    """(films, calls): every Film the engine makes, and record(args, kwargs)
    of every render_tile call (by default its sorted keyword names, for the
    tests that a pass turned off costs no buffer and no argument)."""
    from addon import engine as engine_module
    from addon.native import _core
    films, calls = [], []
    real_film, real_scene = engine_module.Film, _core.Scene

    def recording_film(*args, **kwargs):
        films.append(real_film(*args, **kwargs))
        return films[-1]

    class RecordingScene:
        def __init__(self, *args, **kwargs):
            self.scene = real_scene(*args, **kwargs)

        def __getattr__(self, name):
            return getattr(self.scene, name)

        def render_tile(self, *args, **kwargs):
            calls.append(record(args, kwargs))
            return self.scene.render_tile(*args, **kwargs)
    monkeypatch.setattr(engine_module, "Film", recording_film)
    monkeypatch.setattr(_core, "Scene", RecordingScene)
    return films, calls
