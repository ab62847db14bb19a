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


def block_z(a1, a2, b1, b2, block, rel_floor=0.0):
    """z scores of the block means of two renderers, each rendered twice with
    independent seeds. Each pixel's variance comes from its own two
    estimates, (x1 - x2)^2 / 2 per render, so the tolerance is the measured
    noise, not a guess; a block mean's variance is the sum over its pixels."""
    def stats(x1, x2):
        mean = block_means((x1 + x2) / 2.0, block)
        var_pixel_of_mean = (x1[..., :3] - x2[..., :3]) ** 2 / 4.0
        var = block_means(var_pixel_of_mean, block) / (block * block)
        return mean, var
    ma, va = stats(a1, a2)
    mb, vb = stats(b1, b2)
    floor = (rel_floor * np.maximum(np.abs(ma), np.abs(mb))) ** 2
    return (ma - mb) / np.sqrt(np.maximum(va + vb + floor, 1e-30)), ma, mb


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


def assert_agree(images, block, n_tests):
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        block, rel_floor=1e-4)
    threshold = sidak_z(0.01, n_tests)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (worst, mk[worst], mc[worst], z[worst], threshold)
