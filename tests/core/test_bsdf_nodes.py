"""Lobes of shader nodes once rendered as grey diffuse. The Translucent
BSDF (LOBE_TRANSLUCENT, Cycles' bsdf_translucent): a cosine-weighted lobe
on the far side of the surface; sample() against pdf() by a chi-square
test over the whole sphere, weights against f |cos| / pdf, a white furnace
through a flat card. The Sheen BSDF's Ashikhmin distribution (LOBE_VELVET,
Cycles' bsdf_ashikhmin_velvet): f against Cycles' formula, reciprocity.
The Metallic BSDF's Physical Conductor (MF_FRESNEL_CONDUCTOR): the exact
complex Fresnel."""

import math
import zlib

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, material, quad, render
from test_bsdf import chi2_pvalue, direction, evaluate, lobe, mat, sample

LAMBERT = _core.LOBE_LAMBERT
TRANSLUCENT = _core.LOBE_TRANSLUCENT
N = 200_000
BINS = 16


def sphere_cells(wi, share_below, bins=BINS):
    """Observed counts in cells equal in probability for a cosine lobe on
    each side: cos^2 theta and phi in `bins` steps, upper cells first; and
    the expected fraction of each cell for a mixture sending share_below of
    its samples under the surface, both cosine-distributed."""
    c2 = np.clip(wi[:, 2].astype(np.float64) ** 2, 0.0, 1.0 - 1e-12)
    phi = (np.arctan2(wi[:, 1], wi[:, 0]) / (2 * math.pi)) % 1.0
    i = np.minimum((c2 * bins).astype(int), bins - 1) * bins + np.minimum((phi * bins).astype(int), bins - 1)
    i = i + (wi[:, 2] < 0) * bins * bins
    observed = np.bincount(i, minlength=2 * bins * bins).astype(np.float64)
    cell = np.full(bins * bins, 1.0 / (bins * bins))
    return observed, np.concatenate([cell * (1 - share_below), cell * share_below])


CASES = [("translucent", mat(lobe(TRANSLUCENT, 0.8)), 1.0),
         ("lambert+translucent", mat(lobe(LAMBERT, 0.3), lobe(TRANSLUCENT, 0.6)), 2.0 / 3.0),
         ("leaf", mat(lobe(LAMBERT, (0.2, 0.5, 0.1)), lobe(TRANSLUCENT, (0.3, 0.6, 0.1))), None)]
ANGLES = (0.0, 45.0, 89.9)
ALPHA_SIDAK = 1.0 - (1.0 - 0.01) ** (1.0 / (len(CASES) * len(ANGLES)))


def _share(m_case):
    name, m, share = m_case
    if share is not None:
        return share
    lum = np.array([0.2126, 0.7152, 0.0722])  # lobe selection by luminance (bsdf_init)
    a, b = lum @ np.array([0.2, 0.5, 0.1]), lum @ np.array([0.3, 0.6, 0.1])
    return float(b / (a + b))


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("theta", ANGLES)
def test_sample_matches_pdf_chi2(case, theta):
    name, m, _ = case
    share = _share(case)
    wo, _ = direction(theta, 30.0)
    wi, w, pdf, delta = sample(m, wo, N, zlib.crc32(f"translucent/{name}/{theta}".encode()))
    assert np.all(delta == 0) and np.all(pdf > 0) and np.all(np.isfinite(w))
    observed, frac = sphere_cells(wi, share)
    stat, dof, p = chi2_pvalue(observed, N * frac)
    assert p >= ALPHA_SIDAK, f"{name} at {theta}: chi2 {stat:.1f} on {dof} dof, p {p:.3g}"
    # The pdf the sampler reports is the mixture's cosine on each side.
    expect = np.abs(wi[:, 2]) / math.pi * np.where(wi[:, 2] < 0, share, 1 - share)
    np.testing.assert_allclose(pdf, expect, rtol=2e-4, atol=1e-7)
    # The weight is f |cos| / pdf with f = colour / pi on the lobe's side.
    f, p_eval = evaluate(m, wo, wi)
    np.testing.assert_allclose(p_eval, pdf, rtol=1e-5)
    np.testing.assert_allclose(w, f * np.abs(wi[:, 2:3]) / pdf[:, None], rtol=1e-3, atol=1e-7)


def test_chi2_rejects_the_wrong_side_share():
    """The test has power: a Lambert + Translucent mixture checked against a
    slightly different split between the sides fails."""
    m = mat(lobe(LAMBERT, 0.5), lobe(TRANSLUCENT, 0.5))
    wi, *_ = sample(m, direction(30.0)[0], N, 5)
    observed, frac = sphere_cells(wi, 0.52)
    assert chi2_pvalue(observed, N * frac)[2] < 1e-6


def test_translucent_f_is_colour_over_pi_below_only():
    m = mat(lobe(TRANSLUCENT, (0.8, 0.4, 0.2)))
    wo, _ = direction(40.0)
    below = np.array([[0.3, 0.1, -0.9], [0.0, 0.0, -1.0], [0.9, 0.0, -0.01]], np.float32)
    below /= np.linalg.norm(below, axis=1, keepdims=True)
    f, p = evaluate(m, wo, below)
    np.testing.assert_allclose(f, np.tile([0.8, 0.4, 0.2], (3, 1)) / math.pi, rtol=1e-6)
    np.testing.assert_allclose(p, -below[:, 2] / math.pi, rtol=1e-6)
    f, p = evaluate(m, wo, below * np.array([1, 1, -1], np.float32))
    assert np.all(f == 0) and np.all(p == 0)
    # Independent of wo's side, as the Lambert lobe (a smooth silhouette's view).
    f, _ = evaluate(m, (0.0, 0.6, -0.8), below)
    np.testing.assert_allclose(f, np.tile([0.8, 0.4, 0.2], (3, 1)) / math.pi, rtol=1e-6)


@pytest.mark.parametrize("lobes", [[(TRANSLUCENT, (1, 1, 1), 0, 1)],
                                   [(LAMBERT, (0.5, 0.5, 0.5), 0, 1), (TRANSLUCENT, (0.5, 0.5, 0.5), 0, 1)]],
                         ids=["translucent", "lambert+translucent"])
def test_white_furnace_through_a_card(lobes):
    """A flat card of albedo 1 split between its two sides, seen from above
    in a uniform world of 0.5: every path leaves to the world on one side or
    the other (the far side through the card's transmission), so each pixel
    is 0.5 within its noise, from shadow rays and BSDF rays alike (MIS)."""
    world, res, spp = 0.5, 8, 64
    v, t = quad(-1, 1, -1, 1, 0.0)
    means = []
    for seed in (1, 2):
        scene = build([(v, t, 0)], [material(lobes)], camera=camera_looking_down(2.0, 0.5), world=(world,) * 3,
                      size=(res, res), max_bounces=4, seed=seed, use_mis=True)
        means.append(render(scene, res, res, spp)[..., :3].astype(np.float64))
    a, b = means
    mean = (a + b) / 2
    se = math.sqrt(((a - b) ** 2 / 4).sum()) / mean.size + 1e-6
    z = sidak_z(0.01, 1)
    assert abs(mean.mean() - world) < z * se + 1e-5, f"{mean.mean()} vs {world} (se {se})"
    # No pixel far off: a card that blocked its far side would show 0.25 or 0.
    assert np.all(np.abs(mean - world) < 0.1), (mean.min(), mean.max())


def test_translucent_card_lit_from_behind_by_a_sun():
    """A card of colour rho lit from below by a sun of irradiance E at
    normal incidence, seen from above: L = rho E / pi, and the sun's shadow
    ray reaches it only through the transmission (0 for a Lambert card)."""
    from scenes import light_row
    v, t = quad(-1, 1, -1, 1, 0.0)
    rho, E = 0.6, 3.0
    out = {}
    for name, kind in (("translucent", TRANSLUCENT), ("lambert", LAMBERT)):
        scene = build([(v, t, 0)], [material([(kind, (rho,) * 3, 0, 1)])],
                      lights=[light_row(_core.LIGHT_SUN, (E,) * 3, u=(0, 0, -1))],
                      camera=camera_looking_down(2.0, 0.5), size=(4, 4), max_bounces=1)
        out[name] = render(scene, 4, 4, 16)[..., :3]
    np.testing.assert_allclose(out["translucent"], rho * E / math.pi, rtol=1e-4)
    assert np.all(out["lambert"] == 0)


# ---- the Sheen BSDF's Ashikhmin distribution (LOBE_VELVET) -------------------

VELVET = _core.LOBE_VELVET


def velvet_reference(sigma, wo, wi):
    """Cycles' bsdf_ashikhmin_velvet_eval in float64: f cos_i, over cos_i."""
    wo, wi = np.asarray(wo, np.float64), np.asarray(wi, np.float64)
    h = wo + wi
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    cos_h, cos_hi = h[..., 2], np.abs(np.sum(wo * h, axis=-1))
    s = max(sigma, 0.01)
    r = np.maximum(cos_h / cos_hi, 1e-5)
    G = np.minimum(1.0, np.minimum(2 * r * wo[..., 2], 2 * r * wi[..., 2]))
    sin2 = 1 - cos_h ** 2
    D = np.exp(-cos_h ** 2 / sin2 / s ** 2) / s ** 2 / math.pi / sin2 ** 2
    return 0.25 * D * G / (wo[..., 2] * wi[..., 2])


@pytest.mark.parametrize("sigma", [0.0, 0.2, 0.5, 1.0])
@pytest.mark.parametrize("theta", [0.0, 45.0, 80.0])
def test_velvet_is_cycles_ashikhmin_velvet(sigma, theta):
    """f against an independent float64 reading of Cycles' formula, the
    uniform pdf 1/(2 pi), the weight f cos / pdf, and no sample below."""
    m = mat(lobe(VELVET, (0.9, 0.5, 0.2), sigma))
    wo, _ = direction(theta, 10.0)
    wi, w, pdf, delta = sample(m, wo, 20000, 11)
    ok = pdf > 0
    assert ok.mean() > 0.99 and np.all(wi[ok, 2] > 0) and np.all(np.isfinite(w))
    np.testing.assert_allclose(pdf[ok], 0.5 / math.pi, rtol=1e-6)
    f, _ = evaluate(m, wo, wi[ok])
    ref = velvet_reference(sigma, wo, wi[ok])
    np.testing.assert_allclose(f[:, 0], 0.9 * ref, rtol=2e-3, atol=1e-6 * ref.max())
    np.testing.assert_allclose(w[ok], f * wi[ok, 2:3] / pdf[ok, None], rtol=1e-3, atol=1e-7)
    # Uniform over the hemisphere: cos theta of the samples is uniform on (0, 1).
    counts = np.bincount(np.minimum((wi[ok, 2] * 20).astype(int), 19), minlength=20)
    stat, dof, p = chi2_pvalue(counts.astype(float), np.full(20, ok.sum() / 20.0))
    assert p > 1e-4


def test_velvet_is_reciprocal():
    m = mat(lobe(VELVET, 1.0, 0.4))
    rng = np.random.default_rng(3)
    a = rng.normal(size=(200, 3)); a[:, 2] = np.abs(a[:, 2]); a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.normal(size=(200, 3)); b[:, 2] = np.abs(b[:, 2]); b /= np.linalg.norm(b, axis=1, keepdims=True)
    fab = np.array([evaluate(m, tuple(float(x) for x in a[i]), b[i:i + 1])[0][0, 0] for i in range(200)])
    fba = np.array([evaluate(m, tuple(float(x) for x in b[i]), a[i:i + 1])[0][0, 0] for i in range(200)])
    np.testing.assert_allclose(fab, fba, rtol=1e-4, atol=1e-6)


# ---- the Metallic BSDF's Physical Conductor (MF_FRESNEL_CONDUCTOR) ------------

def conductor_reference(cos_i, n, k):
    """The exact Fresnel of a complex index n + ik (numpy complex128)."""
    eta = complex(n, k)
    cos_t = np.sqrt(1 - (1 - cos_i ** 2) / eta ** 2 + 0j)
    r_par = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return 0.5 * (abs(r_par) ** 2 + abs(r_perp) ** 2)


def conductor_mirror(n, k, weight=1.0):
    row = material([(MIRROR_LOBE, (weight,) * 3, 0, 1)])
    row[4 + 7] = _core.MF_FRESNEL_CONDUCTOR
    row[4 + 8:4 + 11] = n
    row[4 + 11:4 + 14] = k
    return row


MIRROR_LOBE = _core.LOBE_MIRROR
# Gold, silver, aluminium at about 650, 550, 450 nm (the node's default is
# silver-like), a dielectric (k = 0, total reflection never), n < 1.
METALS = [((0.18, 0.42, 1.37), (3.42, 2.35, 1.77)), ((0.15, 0.13, 0.13), (3.6, 3.3, 2.5)),
          ((1.5, 0.96, 0.6), (7.6, 6.7, 5.4)), ((1.5, 1.5, 1.5), (0.0, 0.0, 0.0)),
          ((2.757, 2.513, 2.231), (3.867, 3.404, 3.009))]


@pytest.mark.parametrize("n,k", METALS)
def test_conductor_mirror_reflects_the_exact_complex_fresnel(n, k):
    """A smooth Physical Conductor's one sample carries F(cos theta_o) per
    channel, against numpy's complex arithmetic (and, at k = 0, the
    dielectric Fresnel)."""
    m = conductor_mirror(n, k, 0.8)
    for theta in (0.0, 30.0, 60.0, 80.0, 89.0):
        wo, _ = direction(theta)
        wi, w, pdf, delta = sample(m, wo, 4, 1)
        assert np.all(delta == 1)
        ref = [0.8 * conductor_reference(float(wo[2]), n[c], k[c]) for c in range(3)]
        np.testing.assert_allclose(w[0], ref, rtol=2e-5, atol=1e-7)
    if k[0] == 0.0:
        for c in (1.0, 0.5, 0.1):
            assert conductor_reference(c, 1.5, 0.0) == pytest.approx(_core.testing.fresnel_dielectric(c, 1.5), rel=1e-5)
