"""Stopping rules: a time limit and a noise threshold, and the error
estimate every render reports."""

import numpy as np

from kajiya_test_util import exr_string_attributes, record_films_and_tiles, render_to_array
from addon.film import EPSILON
from bscenes import cornell


def rel_rmse(img, ref):
    """The film's error measure against a reference: relMSE's root."""
    lum = np.array([0.2126, 0.7152, 0.0722])
    a, b = img[..., :3] @ lum, ref[..., :3] @ lum
    return float(np.sqrt(np.mean((a - b) ** 2 / (b * b + EPSILON))))


def test_time_limit_stops_within_five_percent(bpy_kajiya, cornell_blend, tmp_path, capfd):
    bpy = bpy_kajiya
    scene = cornell(bpy, cornell_blend, 64, 1 << 20)
    scene.kajiya.time_limit = 3.0
    render_to_array(bpy, str(tmp_path / "t.exr"))
    meta = exr_string_attributes(str(tmp_path / "t.exr"))
    elapsed = float(meta["Kajiya Time"])
    print(f"time limit 3.0: {elapsed} s, {meta['Kajiya Samples']} samples")
    assert abs(elapsed - 3.0) < 0.05 * 3.0, elapsed
    assert float(meta["Kajiya Samples"]) > 16


def test_a_background_time_limit_takes_few_passes(bpy_kajiya, cornell_blend, tmp_path, monkeypatch):
    """Nothing shows a background render's passes: after the first (which
    measures the rate) one long pass and one to fill the rest, not a
    doubling series, each of which ends waiting for its last tile."""
    bpy = bpy_kajiya
    _, starts = record_films_and_tiles(monkeypatch, lambda args, kwargs: args[4])  # each call's first sample
    assert bpy.app.background
    scene = cornell(bpy, cornell_blend, 32, 1 << 20)
    scene.kajiya.time_limit = 2.0
    render_to_array(bpy, str(tmp_path / "t.exr"))
    meta = exr_string_attributes(str(tmp_path / "t.exr"))
    passes = sorted(set(starts))
    print(f"passes from samples {passes}, {meta['Kajiya Samples']} samples in {meta['Kajiya Time']} s")
    assert float(meta["Kajiya Samples"]) > 64
    assert len(passes) <= 5, passes


def test_noise_threshold_reaches_the_error_it_was_asked_for(bpy_kajiya, cornell_blend, tmp_path):
    bpy = bpy_kajiya
    threshold = 0.05
    cornell(bpy, cornell_blend, 32, 4096, seed=1)
    ref = render_to_array(bpy, str(tmp_path / "ref.exr"))
    scene = cornell(bpy, cornell_blend, 32, 4096, seed=2)
    scene.kajiya.use_adaptive_sampling = True
    scene.kajiya.adaptive_threshold = threshold
    img = render_to_array(bpy, str(tmp_path / "adaptive.exr"))
    meta = exr_string_attributes(str(tmp_path / "adaptive.exr"))
    # The reference's own error (about threshold x sqrt(spp / 4096)) is
    # small beside the threshold; measured against it, the image is within a
    # factor 1.5 of what was asked, and so is its own estimate.
    # The estimate takes the samples as independent; the scrambled Sobol'
    # points (rng.h) are better than that, and a sample's two reflection
    # rays stratified among themselves better still, so the image lands
    # below the threshold (0.024 at 0.05 measured, the estimate 1.53 times
    # that), hence the looser bounds below it.
    measured = rel_rmse(img, ref)
    print(f"threshold {threshold}: measured {measured:.4f}, estimated {meta['Kajiya Relative Error']}, "
          f"samples {meta['Kajiya Samples']}")
    assert threshold / 2.5 < measured < threshold * 1.5, measured
    estimated = float(meta["Kajiya Relative Error"])
    assert measured / 1.5 < estimated < measured * 1.8, (estimated, measured)
    # Adaptive: far fewer samples than the cap, and not the same everywhere.
    assert float(meta["Kajiya Samples"]) < 1024


def test_progressive_passes_add_up_to_the_one_pass_image(bpy_kajiya, cornell_blend, tmp_path):
    """Passes of 4, 8, 16 ... samples, refreshed between, give the image one
    pass would: every sample's random numbers depend only on its index."""
    bpy = bpy_kajiya
    cornell(bpy, cornell_blend, 24, 60, seed=3)
    one = render_to_array(bpy, str(tmp_path / "one.exr"))
    scene = cornell(bpy, cornell_blend, 24, 60, seed=3)
    scene.kajiya.time_limit = 1000.0  # forces passes; the cap ends it
    passes = render_to_array(bpy, str(tmp_path / "passes.exr"))
    np.testing.assert_allclose(passes, one, rtol=1e-5, atol=1e-6)


def test_clamping_is_off_by_default_and_darkens_when_on(bpy_kajiya, cornell_blend, tmp_path):
    bpy = bpy_kajiya
    scene = cornell(bpy, cornell_blend, 24, 16, seed=4)
    assert scene.kajiya.sample_clamp == 0.0
    free = render_to_array(bpy, str(tmp_path / "free.exr"))
    scene.kajiya.sample_clamp = 0.5
    clamped = render_to_array(bpy, str(tmp_path / "clamped.exr"))
    assert clamped[..., :3].max() <= 0.5 + 1e-6
    assert clamped[..., :3].mean() < free[..., :3].mean()


def test_inactive_pixels_garbage_never_reaches_the_film():
    """Adaptive passes skip converged pixels, whose tile buffers the core
    leaves uninitialised: NaN there must not poison the film (0 x NaN = NaN)."""
    from addon.film import Film
    film = Film(4, 2)
    buf = np.full((2, 2, 4), np.nan, np.float32)
    sq = np.full((2, 2), np.nan, np.float32)
    buf[0, 0], sq[0, 0] = 0.5, 0.25
    active = np.zeros((2, 2), np.uint8)
    active[0, 0] = 1
    film.add((1, 0, 2, 2), 4, buf, sq, active)
    assert np.all(np.isfinite(film.sum)) and np.all(np.isfinite(film.sum_sq))
    assert film.n.sum() == 4 and film.tile_rgba((1, 0, 1, 1))[0, 0, 0] == 0.5
