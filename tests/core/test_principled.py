"""The Principled BSDF's layers in the core (bsdf.c, microfacet.c): the
dielectric specular layer (generalized Schlick Fresnel) over a diffuse
scaled by 1 - the layer's directional albedo, a coat over everything
(its tint along the refracted path) and the F82-tint metal. sample()
against pdf() by a chi-square test, weights against f |cos| / pdf, white
furnaces (no energy gained under a coat or a specular layer), the F82
metal's reciprocity and its Fresnel against the closed form."""

import math
import zlib

import numpy as np
import pytest

import _core
from test_bsdf import evaluate, sample, direction
from test_microfacet import chi2_case, reflect, albedo

GGX, LAMBERT, MIRROR = _core.LOBE_MICROFACET, _core.LOBE_LAMBERT, _core.LOBE_MIRROR
MULTI, GEN, F82, COAT = _core.MF_MULTISCATTER, _core.MF_FRESNEL_GENERALIZED, _core.MF_FRESNEL_F82, _core.MF_COAT


def row(*lobes):
    """lobes: dicts of kind, color, alpha, ior, flags, f0, tint, above (indices), weight."""
    r = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    r[3] = len(lobes)
    for i, lb in enumerate(lobes):
        b = 4 + _core.LOBE_FLOATS * i
        c = lb.get("color", 1.0)
        c = (c,) * 3 if np.isscalar(c) else c
        f0 = lb.get("f0", 0.0)
        f0 = (f0,) * 3 if np.isscalar(f0) else f0
        tint = lb.get("tint", (1.0, 1.0, 1.0))
        mask = sum(1 << j for j in lb.get("above", ()))
        r[b:b + 16] = (lb["kind"], *c, lb.get("alpha", 0.0), lb.get("ior", 1.0), -1, lb.get("flags", 0),
                       *f0, *tint, mask, lb.get("weight", 0.0))
    return r


def f0_of(ior):
    return ((ior - 1) / (ior + 1)) ** 2


def spec(alpha, ior=1.5, flags=GEN | MULTI, above=(), f0=None):
    return dict(kind=GGX, alpha=alpha, ior=ior, flags=flags, f0=f0_of(ior) if f0 is None else f0, weight=1.0,
                above=above)


def coat(alpha, ior=1.5, tint=(1.0, 1.0, 1.0), weight=1.0):
    return dict(kind=GGX, color=weight, alpha=alpha, ior=ior, flags=GEN | MULTI | COAT, f0=f0_of(ior),
                tint=tint, weight=weight)


def lambert(color=1.0, above=()):
    return dict(kind=LAMBERT, color=color, above=above)


def metal(alpha, f0, b=(0.0, 0.0, 0.0), flags=F82, above=()):
    return dict(kind=GGX, alpha=alpha, flags=flags, f0=f0, tint=b, above=above)


MATERIALS = {
    "plastic-r0.3": row(spec(0.09), lambert(0.8, above=(0,))),
    "plastic-r0.8-ggx": row(spec(0.64, flags=GEN), lambert(0.5, above=(0,))),
    "coat-plastic": row(coat(0.09, tint=(0.9, 0.7, 0.5)), spec(0.25, above=(0,)), lambert(0.8, above=(0, 1))),
    "metal-f82": row(metal(0.16, (0.9, 0.6, 0.3), (0.5, 0.2, 0.0))),
    "coat-metal": row(coat(0.01), metal(0.36, (0.9, 0.6, 0.3), flags=F82 | MULTI, above=(0,))),
}
CASES = [(name, theta) for name in MATERIALS for theta in (0.0, 45.0, 80.0)]
ALPHA_SIDAK = 1.0 - (1.0 - 0.01) ** (1.0 / len(CASES))


@pytest.mark.parametrize("name,theta", CASES, ids=[f"{n}-t{t:g}" for n, t in CASES])
def test_chi2_sample_against_pdf(name, theta):
    m = MATERIALS[name]
    wo = direction(theta)[0].astype(np.float64)
    seed = zlib.crc32(f"{name} {theta}".encode())
    (stat, dof, p), (wi, w, pdf, ok, wo32) = chi2_case(m, theta, True, (reflect(wo), None), seed, n=200_000)
    assert p > ALPHA_SIDAK, f"chi2 {stat:.1f} on {dof} dof, p = {p:.2e}"
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    f, p_eval = evaluate(m, wo32, wi[ok])
    np.testing.assert_allclose(pdf[ok], p_eval, rtol=2e-4)
    np.testing.assert_allclose(w[ok], f * np.abs(wi[ok, 2:3]) / p_eval[:, None], rtol=2e-3, atol=1e-6)


@pytest.mark.parametrize("theta", (0.0, 30.0, 60.0, 85.0))
@pytest.mark.parametrize("name,m", [
    ("spec over white diffuse", row(spec(0.25), lambert(1.0, above=(0,)))),
    ("coat over white diffuse", row(coat(0.09), lambert(1.0, above=(0,)))),
    ("coat over spec over white diffuse", row(coat(0.3 ** 2), spec(0.16, above=(0,)), lambert(1.0, above=(0, 1)))),
    ("smooth coat over white diffuse", row(dict(coat(0.0), kind=MIRROR), lambert(1.0, above=(0,)))),
])
def test_layers_gain_no_energy(name, m, theta):
    """A white furnace: the albedo under layers stays at most 1, and they
    take little (Cycles' layering loses what the diffuse does not see again)."""
    a, se = albedo(m, theta)
    assert np.all(a <= 1.0 + 4 * se + 1e-3), (name, theta, a, se)
    assert np.all(a > 0.85), (name, theta, a)


def test_diffuse_is_scaled_by_one_minus_the_layer_albedo():
    """The diffuse lobe under the specular layer is (1 - A(wo)) rho / pi, A
    growing toward grazing views as the Fresnel does; a smooth layer's A is
    the dielectric Fresnel itself."""
    wi = np.array([[0.0, 0.0, 1.0]])
    smooth = row(dict(kind=MIRROR, ior=1.5, flags=GEN, f0=0.04, weight=1.0), lambert(1.0, above=(0,)))
    for theta in (0.0, 60.0, 80.0):
        wo32, _ = direction(theta)
        f, _ = evaluate(smooth, wo32, wi)
        F = _core.testing.fresnel_dielectric(math.cos(math.radians(theta)), 1.5)
        # The table interpolates linearly in mu between nodes 1 / 15 apart, as Cycles.
        assert f[0, 0] * math.pi == pytest.approx(1.0 - F, abs=6e-3), theta
    rough, alone = row(spec(0.25), lambert(1.0, above=(0,))), row(spec(0.25))
    scale = [(evaluate(rough, direction(t)[0], wi)[0][0, 0] - evaluate(alone, direction(t)[0], wi)[0][0, 0]) * math.pi
             for t in (0.0, 60.0, 85.0)]
    assert scale[0] < 0.97 and scale[0] > scale[1] > scale[2], scale


def test_coat_tint_follows_the_refracted_path():
    """Under a perfectly transparent coat (ior 1: no reflection), the base is
    tinted by tint^(1 / cos theta_t) (Beer's law)."""
    tint = (0.5, 0.8, 1.0)
    m = row(dict(coat(0.09, ior=1.0 + 1e-7, tint=tint)), lambert(1.0, above=(0,)))
    wi = np.array([[0.0, 0.0, 1.0]])
    for theta in (0.0, 60.0):
        wo32, _ = direction(theta)
        f, _ = evaluate(m, wo32, wi)
        expect = np.array(tint) ** (1.0 / math.cos(math.radians(theta))) / math.pi
        np.testing.assert_allclose(f[0], expect, rtol=2e-3)


def test_f82_metal_is_reciprocal_and_has_its_edge():
    """Single-scatter F82 GGX is reciprocal; its Fresnel at cos = 1/7 is the
    tint times Schlick's (B chosen so), at normal incidence F0."""
    f0, tint = np.array([0.9, 0.6, 0.3]), np.array([0.5, 1.0, 0.2])
    fr = 6 / 7
    b = (f0 + (1 - f0) * fr ** 5) * 7 / fr ** 6 * (1 - tint)
    m = row(metal(0.2, f0, b))
    rng = np.random.default_rng(5)
    for _ in range(20):
        wo, wi = (rng.normal(size=3) for _ in range(2))
        wo, wi = wo / np.linalg.norm(wo), wi / np.linalg.norm(wi)
        wo[2], wi[2] = abs(wo[2]), abs(wi[2])
        a = evaluate(m, tuple(wo.astype(np.float32)), wi[None])[0][0]
        c = evaluate(m, tuple(wi.astype(np.float32)), wo[None])[0][0]
        np.testing.assert_allclose(a, c, rtol=1e-4, atol=1e-7)
    # Mirror configuration: h = n, so wo.h = wo.z; the ratio to the F = 1 lobe is F.
    white = row(dict(kind=GGX, alpha=0.2))
    for cos_t, expect in ((1.0, f0), (1.0 / 7.0, tint * (f0 + (1 - f0) * fr ** 5))):
        s = math.sqrt(1 - cos_t ** 2)
        wo = (s, 0.0, cos_t)
        wi = np.array([[-s, 0.0, cos_t]])
        ratio = evaluate(m, wo, wi)[0][0] / evaluate(white, wo, wi)[0][0]
        np.testing.assert_allclose(ratio, expect, rtol=1e-3, atol=1e-5)


GLASS, DIELECTRIC = _core.LOBE_MICROFACET_GLASS, _core.LOBE_DIELECTRIC


def pglass(kind, alpha, tint=(1.0, 1.0, 1.0), f0=None, flags=GEN | MULTI):
    return dict(kind=kind, alpha=alpha, ior=1.5, flags=flags, f0=f0_of(1.5) if f0 is None else f0, tint=tint)


GLASS_CASES = [(alpha, theta, entering) for alpha in (0.09, 0.5) for theta in (0.0, 60.0) for entering in (True, False)]


@pytest.mark.parametrize("alpha,theta,entering", GLASS_CASES,
                         ids=[f"a{a}-t{t:g}-{'in' if e else 'out'}" for a, t, e in GLASS_CASES])
def test_principled_glass_chi2(alpha, theta, entering):
    """The Principled glass (R = mix(f0 tint, 1, s), T = sqrt(base) (1 - R))
    samples as its pdf says, and its weights are f |cos| / pdf."""
    from test_microfacet import refract_axis
    m = row(pglass(GLASS, alpha, tint=(0.9, 0.7, 0.4), f0=(0.04, 0.03, 0.02)))
    wo = direction(theta)[0].astype(np.float64)
    eta = 1.5 if entering else 1 / 1.5
    seed = zlib.crc32(f"pglass {alpha} {theta} {entering}".encode())
    (stat, dof, p), (wi, w, pdf, ok, wo32) = chi2_case(m, theta, entering, (reflect(wo), refract_axis(wo, eta)), seed,
                                                        n=200_000)
    assert p > 0.01 / len(GLASS_CASES), f"chi2 {stat:.1f} on {dof} dof, p = {p:.2e}"
    f, p_eval = evaluate(m, wo32, wi[ok], entering=entering)
    np.testing.assert_allclose(w[ok], f * np.abs(wi[ok, 2:3]) / p_eval[:, None], rtol=2e-3, atol=1e-6)


@pytest.mark.parametrize("kind,alpha", [(GLASS, 0.16), (DIELECTRIC, 0.0)])
def test_principled_glass_of_white_tint_is_the_glass(kind, alpha):
    """With f0 = F0(ior) and a white tint the generalized Schlick is the exact
    Fresnel: the same weights as the Glass BSDF's, sample for sample."""
    a = row(pglass(kind, alpha))
    b = row(dict(kind=kind, alpha=alpha, ior=1.5, flags=MULTI if kind == GLASS else 0))
    for entering in (True, False):
        wo32, _ = direction(50.0)
        wa = sample(a, wo32, 20_000, 7, entering=entering)[1]
        wb = sample(b, wo32, 20_000, 7, entering=entering)[1]
        np.testing.assert_allclose(wa, wb, rtol=1e-4, atol=1e-6)


def test_principled_glass_tints_only_transmission():
    """Smooth Principled glass: reflection weights are mix(f0, 1, s) / F,
    untinted by the base; transmissions carry the tint."""
    tint = np.array([0.9, 0.7, 0.4])
    m = row(pglass(DIELECTRIC, 0.0, tint=tuple(tint)))
    wo32, _ = direction(30.0)
    wi, w, _, delta = sample(m, wo32, 20_000, 3)
    up = wi[:, 2] > 0
    assert up.any() and (~up).any()
    np.testing.assert_allclose(w[up], 1.0, rtol=1e-5)
    np.testing.assert_allclose(w[~up], np.broadcast_to(tint, w[~up].shape), rtol=1e-5)


SHEEN = _core.LOBE_SHEEN


def sheen(r, color=1.0, f0=1.0):
    """A sheen lobe: roughness in the exponent field, its weight x tint (the layering's) in f0."""
    return dict(kind=SHEEN, color=color, alpha=r, f0=f0)


SHEEN_CASES = [(r, theta) for r in (0.1, 0.5, 1.0) for theta in (0.0, 45.0, 80.0)]


@pytest.mark.parametrize("r,theta", SHEEN_CASES, ids=[f"r{r}-t{t:g}" for r, t in SHEEN_CASES])
def test_sheen_chi2(r, theta):
    """The sheen's transformed cosine samples as its pdf says (alone and over
    a diffuse it attenuates), weights f |cos| / pdf."""
    for m in (row(sheen(r)), row(sheen(r, color=0.5, f0=0.5), lambert(0.8, above=(0,)))):
        wo = direction(theta)[0].astype(np.float64)
        seed = zlib.crc32(f"sheen {r} {theta}".encode())
        (stat, dof, p), (wi, w, pdf, ok, wo32) = chi2_case(m, theta, True, (np.array([0.0, 0.0, 1.0]), None), seed,
                                                            n=200_000)
        assert p > 0.01 / (2 * len(SHEEN_CASES)), f"chi2 {stat:.1f} on {dof} dof, p = {p:.2e}"
        f, p_eval = evaluate(m, wo32, wi[ok])
        np.testing.assert_allclose(w[ok], f * np.abs(wi[ok, 2:3]) / p_eval[:, None], rtol=2e-3, atol=1e-6)


@pytest.mark.parametrize("theta", (0.0, 45.0, 80.0))
@pytest.mark.parametrize("r", (0.2, 0.6, 1.0))
def test_sheen_gains_no_energy(r, theta):
    """A white sheen reflects at most the fibre layer's R <= 1 and, over a
    white diffuse, the two at most 1: the diffuse loses what the sheen takes."""
    a, se = albedo(row(sheen(r)), theta)
    assert np.all(a <= 1.0 + 4 * se) and np.all(a > 0.0), (a, se)
    b, se2 = albedo(row(sheen(r), lambert(1.0, above=(0,))), theta)
    assert np.all(b <= 1.0 + 4 * se2 + 2e-3), (b, se2)
    assert np.all(b > a), (a, b)


def test_sheen_albedo_is_the_fibre_layers():
    """The lobe's albedo (f |cos| over the hemisphere) is the reflectance of
    the reference random walk through the fibre layer (tools/dev/sheen_tables.py),
    less what the transformed cosine puts under the horizon, within 5%."""
    import os
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tools", "dev"))
    import sheen_tables
    rng = np.random.default_rng(11)
    for r, mu in ((0.5, 0.5), (1.0, 0.8), (0.3, 0.2)):
        R = len(sheen_tables.walk(mu, r, 200_000, rng)) / 200_000
        a, se = albedo(row(sheen(r)), math.degrees(math.acos(mu)))
        assert a[0] <= R * 1.02 + 4 * se[0] and a[0] > 0.95 * R - 4 * se[0], (r, mu, a[0], R)
