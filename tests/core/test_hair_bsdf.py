"""The hair BSDFs in the core (hair.c through bsdf.c): the Principled Hair
BSDF's Chiang model and the Hair BSDF's Reflection and Transmission, at a
strand of tangent t and offset h given as the integrator gives them
(bsdf_set_hair). sample() against pdf() by chi-square over the sphere in
the fibre's (sin theta, phi) cells; Chiang's white furnace (no absorption:
S integrates to 1 for every roughness, as pbrt's HairBSDF test), estimated
with another hair's samples so that the estimate is not 1 by construction;
reciprocity where the model has it (index 1, no tilt: only TT, whose M_p and
N_p are symmetric); weights f |cos| / pdf; finite values at the extremes."""

import math
import zlib

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from test_bsdf import chi2_pvalue

HAIR = _core.LOBE_HAIR
REFLECTION = _core.LOBE_HAIR_REFLECTION
TRANSMISSION = _core.LOBE_HAIR_TRANSMISSION
COLOR, MELANIN, ABSORPTION = 0, 1, 2
T_AXIS = (1.0, 0.0, 0.0)


def hair_row(kind=HAIR, color=(1.0, 1.0, 1.0), param=ABSORPTION, rgb=(0.0, 0.0, 0.0), roughness=0.3,
             radial=0.3, coat=0.0, ior=1.55, offset=0.0, melanin=0.8, redness=1.0, random_color=0.0,
             random_roughness=0.0):
    """A material row of one hair lobe, laid out as materials.hair_row writes it."""
    row = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    row[3] = 1
    flags = param + 4 * int(round(min(max(random_roughness, 0.0), 1.0) * 65535))
    row[4:4 + _core.LOBE_FLOATS] = (kind, *color, roughness, ior, -1, flags, *rgb, melanin, redness,
                                    random_color, 0, coat, radial, offset)
    return row


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def wo_at(theta_deg, phi_deg=90.0):
    """A view at longitudinal angle theta from the normal plane of t = x, azimuth phi about x
    (90: along the shading normal +z)."""
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return (math.sin(t), math.cos(t) * math.cos(p), math.cos(t) * math.sin(p))


def sample(m, wo, n, seed, h, random=0.5):
    u = np.random.default_rng(seed).random(2 * n, dtype=np.float32)
    wi = np.empty(3 * n, np.float32)
    w = np.empty(3 * n, np.float32)
    p = np.empty(n, np.float32)
    d = np.empty(n, np.int32)
    _core.testing.bsdf_sample(m, tuple(map(float, wo)), u, wi, w, p, d, hair=(*T_AXIS, h, random))
    return wi.reshape(n, 3), w.reshape(n, 3), p, d


def evaluate(m, wo, wi, h, random=0.5):
    """f (n, 3) and pdf (n); S = f |wi.z|."""
    wi = np.ascontiguousarray(np.asarray(wi, np.float32).reshape(-1, 3))
    n = len(wi)
    f = np.empty(3 * n, np.float32)
    p = np.empty(n, np.float32)
    _core.testing.bsdf_eval(m, tuple(map(float, wo)), wi.ravel(), f, p, hair=(*T_AXIS, h, random))
    return f.reshape(n, 3).astype(np.float64), p.astype(np.float64)


def cell_directions(ns, nphi, sub):
    """Midpoints of sub x sub sub-cells of the (theta, phi) grid about t = x,
    theta uniform in [-pi/2, pi/2] (the densities divide by cos theta near
    the poles, which an equal-area grid's midpoints would miss): (directions
    (ns, nphi, sub^2, 3), their solid angles (ns, 1, sub^2))."""
    dth, dph = np.pi / (ns * sub), 2.0 * np.pi / (nphi * sub)
    th = (np.arange(ns * sub) + 0.5) * dth - 0.5 * np.pi
    ph = (np.arange(nphi * sub) + 0.5) * dph - np.pi
    T, P = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(T), np.cos(T) * np.cos(P), np.cos(T) * np.sin(P)], -1)
    d = d.reshape(ns, sub, nphi, sub, 3).transpose(0, 2, 1, 3, 4).reshape(ns, nphi, sub * sub, 3)
    w = (np.cos(T) * dth * dph).reshape(ns, sub, nphi, sub).transpose(0, 2, 1, 3).reshape(ns, nphi, sub * sub)
    return d, w


def cell_mass(m, wo, h, ns, nphi, sub, valued=False):
    """The pdf's mass in each cell; valued: only where S > 0 (the samples
    that do not fail)."""
    dirs, w = cell_directions(ns, nphi, sub)
    f, p = evaluate(m, wo, dirs.reshape(-1, 3), h)
    if valued:
        p = np.where(f[:, 0] > 0, p, 0.0)
    return (p.reshape(w.shape) * w).reshape(ns * nphi, sub * sub).sum(axis=1)


def cell_index(wi, ns, nphi):
    wi = unit(wi)
    th = np.arcsin(np.clip(wi[:, 0], -1.0, 1.0))
    i = np.clip(((th + 0.5 * np.pi) / np.pi * ns).astype(int), 0, ns - 1)
    j = np.clip(((np.arctan2(wi[:, 2], wi[:, 1]) + np.pi) / (2 * np.pi) * nphi).astype(int), 0, nphi - 1)
    return i * nphi + j


N_CHI2 = 200_000
NS, NPHI, SUB = 32, 64, 5

CHI2_CASES = [
    ("chiang", dict(roughness=0.3, radial=0.3), 0.3, 30.0),
    ("chiang-grazing", dict(roughness=0.3, radial=0.3), -0.8, 80.0),
    ("chiang-rough", dict(roughness=0.8, radial=0.9, rgb=(0.2, 0.5, 1.0)), 0.6, 0.0),
    ("chiang-smooth", dict(roughness=0.2, radial=0.25, rgb=(0.5, 1.0, 2.0)), -0.2, 50.0),
    ("chiang-coat", dict(roughness=0.4, radial=0.5, coat=0.7), 0.1, 20.0),
    ("chiang-tilt", dict(roughness=0.35, radial=0.4, offset=math.radians(2.0)), 0.5, 60.0),
    # A large tilt folds the tilted lobes past the poles: the pdf's fold terms.
    ("chiang-tilt-fold", dict(roughness=0.5, radial=0.5, offset=math.radians(12.0)), -0.4, 75.0),
    ("chiang-melanin", dict(param=MELANIN, rgb=(1.0, 0.6, 0.6), melanin=0.5, redness=0.3, random_color=0.5,
                            random_roughness=0.5), 0.2, 40.0),
    ("chiang-color", dict(param=COLOR, rgb=(0.8, 0.4, 0.1)), -0.5, 10.0),
    ("reflection", dict(kind=REFLECTION, roughness=0.3, radial=0.4, offset=math.radians(3.0)), 0.0, 30.0),
    ("reflection-wide", dict(kind=REFLECTION, roughness=0.6, radial=0.9), 0.0, -45.0),
    ("transmission", dict(kind=TRANSMISSION, roughness=0.3, radial=0.4, offset=math.radians(3.0)), 0.0, 30.0),
]
ALPHA_SIDAK = 1.0 - (1.0 - 0.01) ** (1.0 / len(CHI2_CASES))


@pytest.mark.parametrize("name,params,h,theta", CHI2_CASES, ids=[c[0] for c in CHI2_CASES])
def test_sample_matches_pdf_chi2(name, params, h, theta):
    m = hair_row(**params)
    wo = wo_at(theta)
    seed = zlib.crc32(name.encode())
    wi, w, pdf, delta = sample(m, wo, N_CHI2, seed, h)
    ok = pdf > 0
    assert np.all(np.isfinite(w)) and np.all(w >= 0) and np.all(delta[ok] == 0)
    mass = cell_mass(m, wo, h, NS, NPHI, SUB)
    total = mass.sum()
    assert total == pytest.approx(1.0, abs=0.005), f"{name}: the pdf integrates to {total}"
    mass = cell_mass(m, wo, h, NS, NPHI, SUB, valued=True)
    observed = np.bincount(cell_index(wi[ok], NS, NPHI), minlength=NS * NPHI).astype(np.float64)
    if params.get("kind", HAIR) == HAIR:
        assert np.count_nonzero(~ok) < 1e-4 * N_CHI2  # failures: a cell of their own
        observed = np.append(observed, np.count_nonzero(~ok))
        mass = np.append(mass, max(1.0 - mass.sum(), 0.0))
    else:
        # The plain Hair BSDF's samples where its value is 0 fail (Cycles'
        # eval cuts its sides, and the poles' last 0.001 rad, thinner than
        # the quadrature sees): the test is of the distribution given the
        # sample is kept and clear of the polar rows.
        inner = np.repeat((np.arange(NS) > 0) & (np.arange(NS) < NS - 1), NPHI)
        observed, mass = observed[inner], mass[inner]
        mass = mass / mass.sum() * observed.sum() / N_CHI2
    stat, dof, pv = chi2_pvalue(observed, N_CHI2 * mass)
    assert pv >= ALPHA_SIDAK, f"{name}: chi2 = {stat:.1f} on {dof} dof, p = {pv:.3g}"


def test_chi2_rejects_a_wrong_pdf():
    """The test's power: samples at h = 0.3 against the pdf at h = -0.3."""
    m = hair_row(roughness=0.3, radial=0.3)
    wo = wo_at(30.0)
    wi, _, pdf, _ = sample(m, wo, N_CHI2, 7, 0.3)
    mass = cell_mass(m, wo, -0.3, NS, NPHI, SUB)
    observed = np.bincount(cell_index(wi[pdf > 0], NS, NPHI), minlength=NS * NPHI).astype(np.float64)
    _, _, pv = chi2_pvalue(observed, N_CHI2 * mass / mass.sum())
    assert pv < 1e-6


FURNACE = [(r, rr) for r in (0.1, 0.2, 0.4, 0.7, 1.0) for rr in (0.1, 0.3, 0.6, 1.0)]


def test_white_furnace():
    """No absorption, no tilt: the integral of S = f |cos| over the sphere
    is 1 for every roughness and view (Chiang et al. 2016, 4; pbrt-v3's
    HairBSDF WhiteFurnace). Estimated as the mean of S_A / pdf_B over
    samples of B, the same roughness with absorption (its lobes chosen with
    other weights), so it is 1 only if A's M_p, N_p and A_p all integrate as
    they should. z-tests on the measured standard error, Sidak-corrected."""
    rng = np.random.default_rng(11)
    z = sidak_z(0.01, len(FURNACE))
    n = 100_000
    worst = []
    for r, rr in FURNACE:
        a = hair_row(roughness=r, radial=rr)
        b = hair_row(roughness=r, radial=rr, rgb=(0.3, 1.0, 3.0))
        theta = float(rng.uniform(-80, 80))
        h = float(rng.uniform(-0.95, 0.95))
        wo = wo_at(theta, float(rng.uniform(0, 360)))
        wi, _, pdf_b, _ = sample(b, wo, n, zlib.crc32(f"{r}/{rr}".encode()), h)
        keep = pdf_b > 0
        f, _ = evaluate(a, wo, wi[keep], h)
        s = f[:, 1] * np.abs(wi[keep, 2]) / pdf_b[keep]
        est = s.sum() / n
        se = np.sqrt(np.sum((np.concatenate([s, np.zeros(n - len(s))]) - est) ** 2) / (n - 1) / n)
        worst.append((abs(est - 1.0) / max(se, 1e-9), r, rr, est, se))
        assert abs(est - 1.0) <= z * se + 2e-3, f"roughness {r}, radial {rr}: {est:.5f} +- {se:.5f}"


def test_reciprocal_at_index_one():
    """With index 1 and no tilt only TT remains, M_p(theta_i, theta_o) N_p(phi - pi):
    S(wo, wi) = S(wi, wo) with h kept."""
    m = hair_row(roughness=0.4, radial=0.5, ior=1.0)
    rng = np.random.default_rng(3)
    for _ in range(20):
        wo = unit(rng.normal(size=3))
        wi = unit(rng.normal(size=3))
        h = float(rng.uniform(-0.9, 0.9))
        f1, _ = evaluate(m, wo, wi[None], h)
        f2, _ = evaluate(m, wi, wo[None], h)
        s1, s2 = f1[0, 0] * abs(wi[2]), f2[0, 0] * abs(wo[2])
        assert s1 == pytest.approx(s2, rel=2e-3, abs=1e-7)


def test_not_reciprocal_in_general():
    """Documented, not a defect: A_p depends on theta_o and h only (pbrt-v3 9.9)."""
    m = hair_row(roughness=0.4, radial=0.5, rgb=(1.0, 1.0, 1.0))
    wo, wi = unit([0.5, 0.3, 0.8]), unit([-0.2, -0.7, 0.4])
    f1, _ = evaluate(m, wo, wi[None], 0.4)
    f2, _ = evaluate(m, wi, wo[None], 0.4)
    assert abs(f1[0, 0] * abs(wi[2]) - f2[0, 0] * abs(wo[2])) > 1e-4


@pytest.mark.parametrize("kind", [HAIR, REFLECTION, TRANSMISSION])
def test_weight_is_f_cos_over_pdf(kind):
    m = hair_row(kind=kind, roughness=0.4, radial=0.5, rgb=(0.4, 0.8, 1.6))
    wo = wo_at(25.0)
    wi, w, pdf, _ = sample(m, wo, 2000, 5, 0.35)
    ok = pdf > 0
    assert ok.sum() > 500
    f, p = evaluate(m, wo, wi[ok], 0.35)
    np.testing.assert_allclose(p, pdf[ok], rtol=2e-3)
    np.testing.assert_allclose(f * np.abs(wi[ok, 2:3]) / pdf[ok, None], w[ok], rtol=3e-3, atol=1e-6)


def test_plain_hair_albedo_one_on_its_side():
    """The Hair BSDF's value is its density: its sampled weight is its colour where it is not cut."""
    for kind in (REFLECTION, TRANSMISSION):
        m = hair_row(kind=kind, color=(0.8, 0.5, 0.2), roughness=0.3, radial=0.3)
        _, w, pdf, _ = sample(m, wo_at(20.0), 4000, 9, 0.0)
        ok = pdf > 0
        np.testing.assert_allclose(w[ok], np.tile([0.8, 0.5, 0.2], (ok.sum(), 1)), rtol=2e-3)


def test_without_a_strand_the_hair_lobe_is_black():
    m = hair_row()
    f = np.empty(3, np.float32)
    p = np.empty(1, np.float32)
    _core.testing.bsdf_eval(m, (0.0, 0.0, 1.0), np.array([0.0, 0.6, 0.8], np.float32), f, p)
    assert np.all(f == 0) and p[0] == 0


@pytest.mark.parametrize("params", [dict(roughness=0.0, radial=0.0), dict(roughness=1.0, radial=1.0),
                                    dict(roughness=0.001, radial=0.001, rgb=(50.0, 50.0, 50.0)),
                                    dict(ior=1.0), dict(ior=0.5), dict(param=MELANIN, melanin=1.0, redness=0.0)])
def test_extremes_stay_finite(params):
    m = hair_row(**params)
    rng = np.random.default_rng(1)
    for theta in (0.0, 60.0, 89.9, -89.99):
        for h in (-1.0, 0.0, 0.999):
            wi, w, pdf, _ = sample(m, wo_at(theta), 2000, 2, h)
            assert np.all(np.isfinite(w)) and np.all(np.isfinite(pdf)) and np.all(w >= 0)
            f, p = evaluate(m, wo_at(theta), unit(rng.normal(size=(200, 3))), h)
            assert np.all(np.isfinite(f)) and np.all(np.isfinite(p)) and np.all(f >= 0)
