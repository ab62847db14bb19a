"""The Volume Scatter node's phase functions (addon/core/volume.c's
phase_eval and phase_sample_cos, Cycles' kernel/closure/volume_util.h):
Henyey-Greenstein, Fournier-Forand, Draine and Rayleigh. Each density
integrates to 1 over the sphere; sampling follows it (chi-square on cells
of cos_theta, fine toward the forward peak); closed forms: Rayleigh's
3 / (16 pi) (1 + mu^2), Draine's first moment, Draine's reductions to
Henyey-Greenstein (alpha 0) and Rayleigh (g 0, alpha 1), and
Fournier-Forand's backscatter fraction, which is its B parameter."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from test_bsdf import chi2_pvalue

HG, FF, DRAINE, RAYLEIGH = 0, 1, 2, 3

# (kind, g, p1, p2): Fournier-Forand (g, B, IOR), Draine (g, alpha).
CASES = [
    (HG, 0.6, 0.0, 0.0),
    (HG, -0.8, 0.0, 0.0),
    (FF, 0.0, 0.1, 1.33),   # Blender's defaults
    (FF, 0.0, 0.3, 1.05),
    (FF, 0.0, 0.02, 1.2),
    (DRAINE, 0.4, 0.8, 0.0),
    (DRAINE, -0.3, 0.3, 0.0),
    (DRAINE, 0.0005, 250.0, 0.0),  # Mie's Draine lobe of small droplets
    (DRAINE, 0.5, 37.0, 0.0),      # and of 50 um ones
    (RAYLEIGH, 0.0, 0.0, 0.0),
]
N = 200_000
P_MIN = 1e-3 / len(CASES)  # family-wise false-alarm odds 1e-3


def evaluate(case, mu):
    mu = np.ascontiguousarray(mu, np.float32)
    pdf = np.zeros_like(mu)
    _core.testing.phase_eval(*case, mu, pdf)
    return pdf.astype(np.float64)


def sample(case, n, seed):
    u = np.random.default_rng(seed).random(n).astype(np.float32)
    c, p = np.zeros_like(u), np.zeros_like(u)
    _core.testing.phase_sample(*case, u, c, p)
    return c.astype(np.float64), p.astype(np.float64)


def mass(case, t0, t1, k=4001):
    """2 pi int p dmu over t = sin^2(theta / 2) in [t0, t1] (dmu = 2 dt), geometric in t."""
    if t0 == 0:
        t = np.linspace(t0, t1, k)
        return float(np.trapz(4.0 * math.pi * evaluate(case, 1.0 - 2.0 * t), t))
    s = np.linspace(math.log(t0), math.log(t1), k)  # in log t: a power law's peak is smooth there
    t = np.exp(s)
    return float(np.trapz(4.0 * math.pi * evaluate(case, 1.0 - 2.0 * t) * t, s))


def ff_cdf(b, ior, t):
    """Fournier-Forand's mass within theta of forward, t = sin^2(theta / 2)
    (Fournier and Jonasz 1999), its slope v from the backscatter fraction B."""
    delta = lambda t: 4 * t / (3 * (ior - 1) ** 2)
    d90, d180 = delta(0.5), delta(1.0)
    v = -math.log(2 * b * (d90 - 1) + 1) / math.log(d90)
    c = (d180 ** -v - 1) / (d180 - 1)
    d, mu = delta(t), 1 - 2 * t
    return (1 - d ** (v + 1) - (1 - d ** v) * t) / ((1 - d) * d ** v) + c / 8 * mu * (1 - mu * mu)


@pytest.mark.parametrize("case", CASES)
def test_phase_integrates_to_one(case):
    t0 = 1e-12
    if case[0] == FF:  # its forward peak: float cosines resolve it coarsely there; the closed form's
        t0 = 1e-6
        assert abs(ff_cdf(case[2], case[3], 1.0) - 1.0) < 1e-9
    total = mass(case, t0, 1.0, 400_001) + (ff_cdf(case[2], case[3], t0) if case[0] == FF else 0.0)
    assert abs(total - 1.0) < 1e-4, total


@pytest.mark.parametrize("case", CASES)
def test_phase_sampling_chi2(case):
    c, pdf = sample(case, N, seed=7)
    assert np.all(np.isfinite(c)) and np.all(np.abs(c) <= 1.0)
    assert np.all(pdf > 0.0), "a sample the density gives 0"
    np.testing.assert_allclose(pdf, evaluate(case, c), rtol=1e-6)
    t = np.clip(0.5 * (1.0 - c), 0.0, 1.0)
    edges = np.concatenate([[0.0], np.geomspace(1e-6, 0.05, 40)[:-1], np.linspace(0.05, 1.0, 60)])
    expected = np.array([mass(case, a, b, 401) for a, b in zip(edges[1:-1], edges[2:])])
    expected = np.concatenate([[1.0 - expected.sum()], expected]) * N  # the first cell: what the rest leave
    observed = np.histogram(t, edges)[0]
    stat, dof, p = chi2_pvalue(observed.astype(np.float64), expected)
    assert p > P_MIN, (stat, dof, p)


def test_rayleigh_closed_form():
    mu = np.linspace(-1, 1, 101)
    np.testing.assert_allclose(evaluate((RAYLEIGH, 0, 0, 0), mu), 3 / (16 * math.pi) * (1 + mu ** 2), rtol=1e-6)
    # Draine with g = 0, alpha = 1 is Rayleigh; with alpha = 0 Henyey-Greenstein.
    np.testing.assert_allclose(evaluate((DRAINE, 0.0, 1.0, 0), mu), 3 / (16 * math.pi) * (1 + mu ** 2), rtol=1e-6)
    np.testing.assert_allclose(evaluate((DRAINE, 0.45, 0.0, 0), mu), evaluate((HG, 0.45, 0, 0), mu), rtol=1e-6)


@pytest.mark.parametrize("case", [c for c in CASES if c[0] == DRAINE])
def test_draine_mean_cosine(case):
    """<mu> = g (1 + alpha (3 + 2 g^2) / 5) / (1 + alpha (1 + 2 g^2) / 3) (Draine 2003, eq. 6)."""
    _, g, alpha, _ = case
    want = g * (1 + alpha * (3 + 2 * g * g) / 5) / (1 + alpha * (1 + 2 * g * g) / 3)
    c, _ = sample(case, N, seed=11)
    z = (c.mean() - want) / (c.std(ddof=1) / math.sqrt(N))
    assert abs(z) < sidak_z(1e-3, 4), (c.mean(), want, z)


@pytest.mark.parametrize("b, ior", [(0.1, 1.33), (0.3, 1.05), (0.02, 1.2), (0.2, 1.15)])
def test_fournier_forand_backscatter_fraction(b, ior):
    """The mass scattered backward, 2 pi int_{-1}^0 p dmu, is the node's Backscatter."""
    case = (FF, 0.0, b, ior)
    assert abs(mass(case, 0.5, 1.0, 20001) - b) < 1e-4
    c, _ = sample(case, N, seed=3)
    back = float(np.mean(c < 0.0))
    z = (back - b) / math.sqrt(b * (1 - b) / N)
    assert abs(z) < sidak_z(1e-3, 4), (back, b, z)
