"""Disjoint sample ranges rendered apart merge into the single render."""

import os
import subprocess
import sys

import numpy as np

import bscenes
from kajiya_test_util import read_exr

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(*args):
    res = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-1500:] + res.stderr[-1500:]
    return res


def split_and_merge(bpy, tmp_path, args):
    """Renders 12 samples at once, and as 5 + 7 from Sample Offsets 0 and 5
    merged by tools/merge.py: (whole, merged, the first part)."""
    render = os.path.join(ROOT, "tools", "render.py")
    common = [*args, "--engine", "KAJIYA"]
    run(render, *common, "--samples", "12", "--out", str(tmp_path / "whole.exr"))
    run(render, *common, "--samples", "5", "--sample-offset", "0", "--out", str(tmp_path / "a.exr"))
    run(render, *common, "--samples", "7", "--sample-offset", "5", "--out", str(tmp_path / "b.exr"))
    run(os.path.join(ROOT, "tools", "merge.py"), str(tmp_path / "a.exr"), str(tmp_path / "b.exr"),
        "--out", str(tmp_path / "merged.exr"))
    return tuple(read_exr(bpy, str(tmp_path / f"{name}.exr")) for name in ("whole", "merged", "a"))


def test_merged_sample_subsets_equal_one_render(bpy_kajiya, cornell_blend, tmp_path):
    whole, merged, a = split_and_merge(bpy_kajiya, tmp_path, [cornell_blend, "--resolution", "24", "16",
                                                              "--seed", "7"])
    assert not np.allclose(a, whole, rtol=1e-3)  # a part alone is a different (noisier) image
    np.testing.assert_allclose(merged, whole, rtol=1e-5, atol=1e-6)


def test_overlapping_ranges_are_refused(bpy_kajiya, cornell_blend, tmp_path):
    render = os.path.join(ROOT, "tools", "render.py")
    common = [cornell_blend, "--engine", "KAJIYA", "--resolution", "8", "8", "--samples", "4"]
    run(render, *common, "--sample-offset", "0", "--out", str(tmp_path / "a.exr"))
    run(render, *common, "--sample-offset", "2", "--out", str(tmp_path / "b.exr"))
    res = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "merge.py"), str(tmp_path / "a.exr"),
                          str(tmp_path / "b.exr"), "--out", str(tmp_path / "m.exr")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "overlap" in res.stderr


def test_merged_transparent_film_keeps_its_alpha(bpy_kajiya, tmp_path):
    """Partial coverage (alpha between 0 and 1) merges like colour: the
    sample-weighted mean of each part's alpha is the one render's."""
    scene, _ = bscenes.transparent_scene(bpy_kajiya, 12)
    scene.render.film_transparent = True
    blend = str(tmp_path / "transparent.blend")
    bpy_kajiya.ops.wm.save_as_mainfile(filepath=blend)
    whole, merged, _ = split_and_merge(bpy_kajiya, tmp_path, [blend, "--seed", "3"])
    assert ((whole[..., 3] > 0) & (whole[..., 3] < 1)).sum() > 5  # edges: partial coverage
    np.testing.assert_allclose(merged, whole, rtol=1e-5, atol=1e-6)
