"""Anisotropic microfacet lobes (microfacet.c, alpha_x along the lobe's
tangent rotated by its Rotation, alpha_y across): sample() against pdf()
by chi-square, f against an independent closed form of anisotropic GGX
(Heitz 2014, eqs. 85 and 80; Cycles' bsdf_microfacet.h), the energy bound
and the Multiscatter albedo (verification.md, sections 1 and 2)."""

import math
import zlib

import numpy as np
import pytest

import _core
from test_bsdf import direction, evaluate
from test_microfacet import BECKMANN, GGX, GLASS, MULTI, albedo, chi2_case, reflect, refract_axis

F = _core.LOBE_FLOATS


def aniso(kind, ax, ay, rotation=0.0, color=1.0, ior=1.5, flags=0):
    """A one-lobe row: alpha_x in the exponent field, alpha_y and the rotation in fields 16, 17."""
    row = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    row[3] = 1
    row[4:12] = (kind, color, color, color, ax, ior, -1, flags)
    row[4 + 16], row[4 + 17] = ay, rotation
    return row


def _cases():
    out = []
    for ax, ay in ((0.05, 0.3), (0.3, 0.05), (0.2, 0.8)):
        for rot in (0.0, 0.125, 0.3):
            for theta, phi in ((0.0, 0.0), (45.0, 30.0), (75.0, 100.0)):
                out.append(("ggx", GGX, 0, ax, ay, rot, theta, phi))
    for theta, phi in ((0.0, 0.0), (60.0, 40.0)):
        out.append(("beckmann", GGX, BECKMANN, 0.1, 0.4, 0.2, theta, phi))
        out.append(("glass", GLASS, 0, 0.1, 0.4, 0.2, theta, phi))
        out.append(("glass-multi", GLASS, MULTI, 0.4, 0.1, 0.7, theta, phi))
    return out


CASES = _cases()
ALPHA_SIDAK = 1.0 - (1.0 - 0.01) ** (1.0 / len(CASES))


@pytest.mark.parametrize("name,kind,flags,ax,ay,rot,theta,phi", CASES,
                         ids=[f"{c[0]}-{c[3]}x{c[4]}-r{c[5]}-t{c[6]:g}-p{c[7]:g}" for c in CASES])
def test_chi2_sample_against_pdf(name, kind, flags, ax, ay, rot, theta, phi):
    m = aniso(kind, ax, ay, rot, flags=flags)
    wo = direction(theta, phi)[0].astype(np.float64)
    axes = (reflect(wo), refract_axis(wo, 1.5) if kind == GLASS else None)
    seed = zlib.crc32(f"{name} {ax} {ay} {rot} {theta} {phi}".encode())
    (stat, dof, p), (wi, w, pdf, ok, wo32) = chi2_case(m, theta, True, axes, seed, wo=(theta, phi))
    assert p > ALPHA_SIDAK, f"chi2 {stat:.1f} on {dof} dof, p = {p:.2e}"
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    f, p_eval = evaluate(m, wo32, wi[ok])
    np.testing.assert_allclose(pdf[ok], p_eval, rtol=2e-4)
    np.testing.assert_allclose(w[ok], f * np.abs(wi[ok, 2:3]) / p_eval[:, None], rtol=2e-3, atol=1e-6)


def ggx_aniso_f(wo, wi, ax, ay, rot):
    """Anisotropic GGX reflection, F = 1: D G2 / (4 cos_o cos_i), alpha_x along
    (cos 2 pi rot, sin 2 pi rot, 0)."""
    c, s = math.cos(2 * math.pi * rot), math.sin(2 * math.pi * rot)

    def tangent_frame(v):
        return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)

    wo, wi = tangent_frame(np.asarray(wo, np.float64)), tangent_frame(np.asarray(wi, np.float64))
    h = wo + wi
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    D = 1.0 / (math.pi * ax * ay * ((h[..., 0] / ax) ** 2 + (h[..., 1] / ay) ** 2 + h[..., 2] ** 2) ** 2)

    def lam(w):
        return 0.5 * (np.sqrt(1.0 + ((ax * w[..., 0]) ** 2 + (ay * w[..., 1]) ** 2) / w[..., 2] ** 2) - 1.0)

    return D / (1.0 + lam(wo) + lam(wi)) / (4.0 * wo[..., 2] * wi[..., 2])


@pytest.mark.parametrize("ax,ay,rot", [(0.05, 0.3, 0.0), (0.3, 0.05, 0.125), (0.2, 0.8, 0.6)])
def test_eval_matches_closed_form(ax, ay, rot):
    """alpha_x lies along the rotated tangent: a highlight stretched across
    it (the closed form with the axes swapped differs by far more)."""
    rng = np.random.default_rng(zlib.crc32(f"{ax} {ay} {rot}".encode()))
    m = aniso(GGX, ax, ay, rot)
    for theta, phi in ((0.0, 0.0), (50.0, 20.0), (80.0, 200.0)):
        wo32, wo = direction(theta, phi)
        wi = rng.normal(size=(2000, 3))
        wi[:, 2] = np.abs(wi[:, 2]) + 1e-3
        wi /= np.linalg.norm(wi, axis=1, keepdims=True)
        f, _ = evaluate(m, wo32, wi)
        want = ggx_aniso_f(wo32, wi, ax, ay, rot)
        np.testing.assert_allclose(f[:, 0], want, rtol=2e-3, atol=1e-6)
        swapped = ggx_aniso_f(wo32, wi, ay, ax, rot)
        assert np.max(np.abs(swapped - want) / (want + 1e-3)) > 0.2


@pytest.mark.parametrize("ax,ay", [(0.05, 0.3), (0.01, 1.0), (0.5, 0.1)])
def test_energy_at_most_one(ax, ay):
    for theta, phi in ((0.0, 0.0), (45.0, 30.0), (80.0, 90.0), (88.0, 10.0)):
        m = aniso(GGX, ax, ay, 0.1, color=0.999)
        a, se = albedo(m, theta, phi=phi)
        assert np.all(a <= 1.0 + 4.0 * se + 1e-4), (theta, a, se)


@pytest.mark.parametrize("ax,ay", [(0.05, 0.3), (0.1, 0.9), (0.5, 0.2)])
def test_multiscatter_compensates_as_cycles(ax, ay):
    """Multiscatter GGX scales an anisotropic lobe as Cycles does, by the
    isotropic tables at roughness sqrt(sqrt(alpha_x alpha_y)): its gain over
    the single-scatter lobe (a factor of wo.z alone, so exact with the same
    samples) is the isotropic lobe's of alpha sqrt(alpha_x alpha_y). Such a
    lobe's albedo is then near 1 only while it is mildly anisotropic
    (measured 0.95 at 0.05 x 0.3, 0.66 at 0.1 x 0.9 at normal incidence)."""
    iso = math.sqrt(ax * ay)
    for theta, phi in ((0.0, 0.0), (45.0, 30.0), (75.0, 70.0)):
        a, _ = albedo(aniso(GGX, ax, ay, 0.2, flags=MULTI), theta, phi=phi)
        single, _ = albedo(aniso(GGX, ax, ay, 0.2), theta, phi=phi)
        a_iso, _ = albedo(aniso(GGX, iso, 0.0, flags=MULTI), theta, phi=phi)
        single_iso, _ = albedo(aniso(GGX, iso, 0.0), theta, phi=phi)
        assert a[0] / single[0] > 1.0
        assert a[0] / single[0] == pytest.approx(a_iso[0] / single_iso[0], rel=1e-4), theta


def test_isotropic_row_unchanged():
    """alpha_y 0 (rows without it) and alpha_y = alpha are the isotropic lobe, any rotation."""
    wo32, _ = direction(40.0, 25.0)
    wi = np.array([[0.3, -0.2, 0.9], [-0.5, 0.1, 0.4]], np.float32)
    base = evaluate(aniso(GGX, 0.2, 0.0, 0.0), wo32, wi)
    for row in (aniso(GGX, 0.2, 0.2, 0.37), aniso(GGX, 0.2, 0.0, 0.37)):
        f, p = evaluate(row, wo32, wi)
        np.testing.assert_array_equal(f, base[0])
        np.testing.assert_array_equal(p, base[1])


# ---- the shading frame: x along the UV map's tangent (integrator.c) ----------

def _floor(lobe_row, tan):
    from scenes import build, camera_looking_down, light_row, quad
    from test_tangents import tangents
    v, t = quad(-1, 1, -1, 1, 0.0)
    lights = [light_row(_core.LIGHT_POINT, (4.0, 4.0, 4.0), p=(0.6, -0.4, 1.5))]
    return build([(v, t, 0)], [lobe_row], lights, camera=camera_looking_down(1.0, 0.6), size=(16, 16),
                 tangents=None if tan is None else tangents(tan, 1.0, 2))


def _render(scene):
    from scenes import render
    return render(scene, 16, 16, 32)[..., :3].astype(np.float64)


def test_tangent_is_the_frames_x_axis():
    """The same metal three ways: tangent +x unrotated, and tangent +y turned
    back by Rotation 0.75, render alike (the same samples, up to rounding);
    tangent +y unrotated is the highlight stretched the other way."""
    a = _render(_floor(aniso(GGX, 0.05, 0.4, 0.0, color=0.8), (1, 0, 0)))
    b = _render(_floor(aniso(GGX, 0.05, 0.4, 0.75, color=0.8), (0, 1, 0)))
    c = _render(_floor(aniso(GGX, 0.05, 0.4, 0.0, color=0.8), (0, 1, 0)))
    other = np.abs(a - c).mean()
    assert other > 0.05 * a.mean(), (other, a.mean())
    assert np.abs(a - b).mean() < 1e-3 * other, (np.abs(a - b).mean(), other)


def test_no_tangent_shades_isotropic_at_the_mean_roughness():
    """A mesh without tangents: the lobe at sqrt(alpha_x alpha_y), isotropic."""
    a = _render(_floor(aniso(GGX, 0.05, 0.4, 0.3, color=0.8), None))
    b = _render(_floor(aniso(GGX, math.sqrt(0.05 * 0.4), 0.0, color=0.8), None))
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_program_roughness_keeps_the_exported_aspect_past_the_clamp():
    """A Glossy of Anisotropy 0.8 whose roughness a program gives: the row
    holds it at the fallback roughness 0.5, alpha_x 0.05 and alpha_y 1.25,
    which the core clamps to 1; a program's roughness 0.3 must still give
    Cycles' pair 0.09 x (0.2, 5) = (0.018, 0.45), the aspect exported."""
    from test_svm import program
    from scenes import build, camera_looking_down, light_row, quad
    from test_tangents import tangents
    v, t = quad(-1, 1, -1, 1, 0.0)
    lights = [light_row(_core.LIGHT_POINT, (4.0, 4.0, 4.0), p=(0.6, -0.4, 1.5))]

    def scene(row, **kw):
        return build([(v, t, 0)], [row], lights, camera=camera_looking_down(1.0, 0.6), size=(16, 16),
                     tangents=tangents((1, 0, 0), 1.0, 2), **kw)
    want = _render(scene(aniso(GGX, 0.018, 0.45, 0.1, color=0.8)))
    # Registers: 0 the roughness, 1..3 the colour factor (1, 1, 1).
    words = program([0.3, 1.0, 1.0, 1.0], [], [(1, 0)])
    got = _render(scene(aniso(GGX, 0.05, 1.25, 0.1, color=0.8), programs=(np.array([0], np.int32), words)))
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)
