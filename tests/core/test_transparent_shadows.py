"""Transparent weights in the core (bsdf.h material_t.transparent, svm.h's
transparent register): transparent shadows multiply the weights of the
surfaces a shadow ray crosses, a program's weight acts as the row's, the
film's alpha is 1 - the transmitted throughput, and scenes without anything
transparent render as before."""

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, floor, light_row, material, quad, render
from test_svm import program


def with_transparent(row, t):
    row = row.copy()
    row[_core.MATERIAL_TRANSPARENT:_core.MATERIAL_TRANSPARENT + 3] = t
    return row


LAMBERT = material([(_core.LOBE_LAMBERT, (0.5, 0.5, 0.5), 0, 1.0)])
CLEAR = material()  # no lobes: what the transparent weight lets through, and nothing else


def shadowed_floor(sheet, **kw):
    """A floor seen from z = 0.5 under a point light at z = 2, a sheet at
    z = 1 between them, above the camera (which looks down and never sees
    it): only the shadow rays cross it. Direct light only."""
    v, t = floor()
    sv, st = quad(-5, 5, -5, 5, 1.0)
    light = light_row(_core.LIGHT_POINT, (4.0, 4.0, 4.0), p=(0.2, 0.1, 2.0))
    return build([(v, t, 0), (sv, st, 1)], [LAMBERT, sheet], [light], camera=camera_looking_down(0.5, 0.4),
                 size=(8, 8), max_bounces=0, **kw)


def unshadowed():
    v, t = floor()
    light = light_row(_core.LIGHT_POINT, (4.0, 4.0, 4.0), p=(0.2, 0.1, 2.0))
    return build([(v, t, 0)], [LAMBERT], [light], camera=camera_looking_down(0.5, 0.4), size=(8, 8), max_bounces=0)


def test_a_shadow_through_a_transparent_sheet_is_the_light_times_its_weight():
    """One shadow ray to a point light per hit, the same random numbers:
    each pixel is exactly c times the unshadowed one (c per channel), and
    an opaque sheet (no weight) is black. Kajiya's shadow rays were any-hit:
    the sheet blocked them all."""
    c = (0.2, 0.5, 0.9)
    lit = render(unshadowed(), 8, 8, 4)[..., :3]
    got = render(shadowed_floor(with_transparent(CLEAR, c)), 8, 8, 4)[..., :3]
    np.testing.assert_allclose(got, lit * np.array(c, np.float32), rtol=1e-5)
    assert np.all(render(shadowed_floor(CLEAR), 8, 8, 4)[..., :3] == 0.0)


def test_a_programs_transparent_register_replaces_the_rows_weight():
    """The same sheet with weight 0 in its row and c from its program's
    transparent register (a constant there) casts the same shadow."""
    c = (0.2, 0.5, 0.9)
    words = program([*c], [], [], transparent=0)
    offsets = np.array([-1, 0], np.int32)
    got = render(shadowed_floor(CLEAR, programs=(offsets, words)), 8, 8, 4)[..., :3]
    want = render(shadowed_floor(with_transparent(CLEAR, c)), 8, 8, 4)[..., :3]
    np.testing.assert_allclose(got, want, rtol=1e-6)


@pytest.mark.parametrize("limit, lit", [(0, False), (1, True)])
def test_shadow_rays_count_the_transparent_bounces(limit, lit):
    """A shadow ray may cross as many transparent surfaces as Transparent
    bounces allow (Cycles' max_transparent_hits): the one sheet passes at 1,
    blocks at 0."""
    img = render(shadowed_floor(with_transparent(CLEAR, (1, 1, 1)), transparent_max_bounces=limit), 8, 8, 4)
    assert (img[..., :3].min() > 0.0) if lit else np.all(img[..., :3] == 0.0)


def test_film_alpha_is_one_minus_the_transmitted_throughput():
    """A Lambert sheet of transparent weight 0.7 (Principled Alpha 0.3: its
    lobes times 0.3) filling the view over the world, transparent film:
    the mean alpha is 0.3 within its binomial noise."""
    v, t = quad(-50, 50, -50, 50, 0.0)
    sheet = with_transparent(material([(_core.LOBE_LAMBERT, (0.24, 0.24, 0.24), 0, 1.0)]), (0.7, 0.7, 0.7))
    sc = build([(v, t, 0)], [sheet], camera=camera_looking_down(1.0, 0.5), world=(0.5, 0.5, 0.5), size=(16, 16),
               film_transparent=True)
    n = 64
    a = render(sc, 16, 16, n)[..., 3].astype(np.float64)
    # p = 0.7 / max(1, 0.7 + 0.24): each sample's alpha is 0 or 1, Bernoulli(0.3).
    se = np.sqrt(0.3 * 0.7 / (a.size * n))
    assert abs(a.mean() - 0.3) < sidak_z(0.01, 1) * se, (a.mean(), se)


def test_transparent_bounce_setting_is_checked():
    with pytest.raises(ValueError, match="transparent_max_bounces"):
        shadowed_floor(CLEAR, transparent_max_bounces=-1)
