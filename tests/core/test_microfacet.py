"""The microfacet lobes (microfacet.c): sample() against pdf() by a
chi-square test on the whole sphere, sample weights against f |cos| / pdf,
reciprocity, energy (albedo <= 1), Multiscatter GGX's white furnace, and the
smooth limit against the delta lobes (verification.md, sections 1 and 2)."""

import math
import zlib

import numpy as np
import pytest

import _core
from test_bsdf import chi2_pvalue, direction, evaluate, sample

GGX, GLASS, REFR = _core.LOBE_MICROFACET, _core.LOBE_MICROFACET_GLASS, _core.LOBE_MICROFACET_REFRACTION
BECKMANN, MULTI, SCHLICK = _core.MF_BECKMANN, _core.MF_MULTISCATTER, _core.MF_FRESNEL_SCHLICK


def mf(kind, alpha, color=1.0, ior=1.5, flags=0):
    """A one-lobe material row: alpha in the exponent field, flags in the last."""
    color = (color,) * 3 if np.isscalar(color) else color
    row = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    row[3] = 1
    row[4:12] = (kind, *color, alpha, ior, -1, flags)
    return row


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def frame(axis):
    a = unit(axis)
    helper = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    t = unit(np.cross(helper, a))
    return t, np.cross(a, t), a


class SphereGrid:
    """nr rows x nc columns on the whole sphere around an axis: row k spans
    1 - cos a in 2 [(k/nr)^p, ((k+1)/nr)^p], fine near the axis where a
    peaked lobe is; each cell's pdf integral by kq x kq midpoints (16: the
    refraction lobe out of glass past the critical angle has a sharp edge)."""

    def __init__(self, axis, nr=48, nc=48, p=4.0, kq=16):
        self.t, self.b, self.a = frame(axis)
        self.nr, self.nc, self.p, self.kq = nr, nc, p, kq

    def index(self, v):
        one_minus_c = 0.5 * np.sum((v - self.a) ** 2, axis=1)
        u = np.clip(one_minus_c / 2.0, 0.0, 1.0) ** (1.0 / self.p)
        row = np.clip(np.floor(u * self.nr), 0, self.nr - 1).astype(np.int64)
        phi = np.arctan2(v @ self.b, v @ self.t) % (2 * math.pi)
        col = np.clip(np.floor(phi / (2 * math.pi) * self.nc), 0, self.nc - 1).astype(np.int64)
        return row * self.nc + col

    def expected(self, density):
        """Integral of density over every cell (nr * nc)."""
        nr, nc, kq, p = self.nr, self.nc, self.kq, self.p
        u = (np.arange(nr * kq) + 0.5) / (nr * kq)
        omc = 2.0 * u ** p                        # 1 - cos a
        d_omc = 2.0 * p * u ** (p - 1) / (nr * kq)
        phi = (np.arange(nc * kq) + 0.5) / (nc * kq) * 2 * math.pi
        cos_a = 1.0 - omc
        sin_a = np.sqrt(np.maximum(0.0, omc * (2.0 - omc)))
        v = (sin_a[:, None, None] * (np.cos(phi)[None, :, None] * self.t + np.sin(phi)[None, :, None] * self.b)
             + cos_a[:, None, None] * self.a)
        g = density(v.reshape(-1, 3)).reshape(len(u), len(phi)) * d_omc[:, None] * (2 * math.pi / (nc * kq))
        return g.reshape(nr, kq, nc, kq).sum(axis=(1, 3)).ravel()


def reflect(wo):
    return np.array([-wo[0], -wo[1], wo[2]])


def refract_axis(wo, eta):
    c2 = 1.0 - (1.0 - wo[2] ** 2) / eta ** 2
    if c2 <= 0.0:
        return np.array([0.0, 0.0, -1.0])
    return unit(np.array([-wo[0] / eta, -wo[1] / eta, -math.sqrt(c2)]))


def chi2_case(m, theta, entering, axes, seed, n=300_000, wo=None):
    """axes: a grid's axis for the reflected (wi.z > 0) and the transmitted
    (wi.z < 0) half of the sphere, or None where the lobe sends nothing;
    wo: (theta, phi) of the view if not (theta, 0)."""
    wo32, _ = direction(*(wo or (theta,)))
    wi, w, pdf, delta = sample(m, wo32, n, seed, entering=entering)
    ok = np.any(w != 0.0, axis=1) & (pdf > 0)
    good = wi[ok].astype(np.float64)
    observed, expected = [], []
    for side, axis in zip((1.0, -1.0), axes):
        if axis is None:
            continue
        grid = SphereGrid(axis)
        mine = good[good[:, 2] * side > 0]
        observed.append(np.bincount(grid.index(mine), minlength=grid.nr * grid.nc).astype(float))
        expected.append(n * grid.expected(
            lambda v: evaluate(m, wo32, v, entering=entering)[1].astype(np.float64) * (v[:, 2] * side > 0)))
    observed, expected = np.concatenate(observed), np.concatenate(expected)
    # The failed samples (under the surface, total internal reflection) are one more cell.
    observed = np.append(observed, n - ok.sum())
    expected = np.append(expected, max(n - expected.sum(), 0.0))
    return chi2_pvalue(observed, expected), (wi, w, pdf, ok, wo32)


def _cases():
    out = []
    for alpha in (0.01, 0.09, 0.36, 1.0):
        for theta in (0.0, 45.0, 80.0):
            out.append(("ggx", GGX, 0, alpha, theta, True))
            out.append(("beckmann", GGX, BECKMANN, alpha, theta, True))
    for alpha in (0.01, 0.16, 0.6):
        for theta in (0.0, 45.0, 80.0):
            for entering in (True, False):
                out.append(("glass", GLASS, 0, alpha, theta, entering))
                out.append(("glass-multi", GLASS, MULTI, alpha, theta, entering))
                out.append(("refraction", REFR, 0, alpha, theta, entering))
            out.append(("glass-beckmann", GLASS, BECKMANN, alpha, theta, True))
    return out


CASES = _cases()
ALPHA_SIDAK = 1.0 - (1.0 - 0.01) ** (1.0 / len(CASES))


@pytest.mark.parametrize("name,kind,flags,alpha,theta,entering", CASES,
                         ids=[f"{c[0]}-a{c[3]}-t{c[4]:g}-{'in' if c[5] else 'out'}" for c in CASES])
def test_chi2_sample_against_pdf(name, kind, flags, alpha, theta, entering):
    m = mf(kind, alpha, flags=flags)
    wo = direction(theta)[0].astype(np.float64)
    eta = 1.5 if entering else 1.0 / 1.5
    axes = (reflect(wo) if kind != REFR else None, refract_axis(wo, eta) if kind != GGX else None)
    seed = zlib.crc32(f"{name} {alpha} {theta} {entering}".encode())
    (stat, dof, p), (wi, w, pdf, ok, wo32) = chi2_case(m, theta, entering, axes, seed)
    assert p > ALPHA_SIDAK, f"chi2 {stat:.1f} on {dof} dof, p = {p:.2e}"
    # Every weight is f |cos| / pdf of the same direction, and finite.
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    f, p_eval = evaluate(m, wo32, wi[ok], entering=entering)
    np.testing.assert_allclose(pdf[ok], p_eval, rtol=2e-4)
    np.testing.assert_allclose(w[ok], f * np.abs(wi[ok, 2:3]) / p_eval[:, None], rtol=2e-3, atol=1e-6)


def albedo(m, theta, entering=True, n=400_000, seed=3, phi=0.0):
    wo32, _ = direction(theta, phi)
    _, w, _, _ = sample(m, wo32, n, seed, entering=entering)
    w = w.astype(np.float64)
    return w.mean(axis=0), w.std(axis=0) / math.sqrt(n)


@pytest.mark.parametrize("flags", [0, BECKMANN, SCHLICK])
@pytest.mark.parametrize("alpha", [0.01, 0.09, 0.36, 1.0])
def test_energy_at_most_one(alpha, flags):
    for theta in (0.0, 45.0, 80.0, 89.0):
        a, se = albedo(mf(GGX, alpha, color=0.999, flags=flags), theta)
        assert np.all(a <= 1.0 + 4.0 * se + 1e-4), (theta, a, se)
    for theta in (0.0, 60.0, 85.0):
        # Glass as Cycles has it: reflection and transmission weigh R + T <= 1, into glass and out.
        for entering in (True, False):
            a, se = albedo(mf(GLASS, alpha, flags=flags & BECKMANN), theta, entering)
            assert np.all(a <= 1.0 + 4.0 * se), (theta, entering, a, se)


@pytest.mark.parametrize("alpha", [0.01, 0.09, 0.36, 0.7, 1.0])
def test_multiscatter_white_furnace(alpha):
    """A white Multiscatter GGX lobe reflects all that arrives, at every angle
    (the albedo tables' interpolation within 0.5%)."""
    for theta in (0.0, 30.0, 60.0, 80.0, 88.0):
        a, se = albedo(mf(GGX, alpha, flags=MULTI), theta)
        assert abs(a[0] - 1.0) < 4.0 * se[0] + 5e-3, (theta, a[0], se[0])


def test_multiscatter_coloured_below_white():
    """Kulla-Conty's Fms: a coloured lobe gains less than a white one, never more than 1."""
    for alpha in (0.36, 1.0):
        a, se = albedo(mf(GGX, alpha, color=(0.9, 0.5, 0.1), flags=MULTI), 45.0)
        single, _ = albedo(mf(GGX, alpha, color=(0.9, 0.5, 0.1)), 45.0)
        assert np.all(a <= 1.0 + 4 * se) and np.all(a > single)


def test_reflection_reciprocity():
    rng = np.random.default_rng(5)
    for flags in (0, BECKMANN, SCHLICK):
        for alpha in (0.05, 0.3, 1.0):
            a = unit(rng.normal(size=(200, 3)) * (1, 1, 0.3) + (0, 0, 0.8))
            b = unit(rng.normal(size=(200, 3)) * (1, 1, 0.3) + (0, 0, 0.8))
            a, b = a[(a[:, 2] > 0.01) & (b[:, 2] > 0.01)], b[(a[:, 2] > 0.01) & (b[:, 2] > 0.01)]
            m = mf(GGX, alpha, color=(0.9, 0.6, 0.3), flags=flags)
            fab = np.array([evaluate(m, x.astype(np.float32), y)[0][0] for x, y in zip(a, b)])
            fba = np.array([evaluate(m, y.astype(np.float32), x)[0][0] for x, y in zip(a, b)])
            np.testing.assert_allclose(fab, fba, rtol=1e-3, atol=1e-6)


def test_transmission_reciprocity():
    """Walter's BTDF for radiance has f(wi -> wo) = eta^2 f(wo -> wi), eta
    the index on wi's side over wo's (Veach 1997, 5.2); Cycles' (and so
    Kajiya's) is Walter's times eta^2, so f(wi -> wo) = f(wo -> wi) / eta^2.
    The reversed pair is evaluated from inside, in the frame whose +z faces
    the new wo."""
    rng = np.random.default_rng(9)
    for alpha in (0.05, 0.3, 0.8):
        m = mf(GLASS, alpha)
        wo = unit(rng.normal(size=(300, 3)) * (1, 1, 0.5) + (0, 0, 0.7))
        wi = unit(rng.normal(size=(300, 3)) * (1, 1, 0.5) - (0, 0, 0.7))
        keep = (wo[:, 2] > 0.02) & (wi[:, 2] < -0.02)
        wo, wi = wo[keep], wi[keep]
        f1 = np.array([evaluate(m, x.astype(np.float32), y)[0][0] for x, y in zip(wo, wi)])
        f2 = np.array([evaluate(m, (-y).astype(np.float32), -x, entering=False)[0][0] for x, y in zip(wo, wi)])
        assert np.count_nonzero(f1) > len(f1) // 3
        np.testing.assert_allclose(f2, f1 / 1.5 ** 2, rtol=2e-3, atol=1e-6)


def test_smooth_limit_matches_the_delta_lobes():
    """At alpha near the delta threshold rough glass reflects F and
    transmits 1 - F, as Cycles' sharp glass (no 1 / eta^2); the Refraction
    BSDF transmits everything."""
    for theta in (0.0, 40.0, 70.0):
        for entering in (True, False):
            eta = 1.5 if entering else 1 / 1.5
            F = _core.testing.fresnel_dielectric(math.cos(math.radians(theta)), eta)
            a, se = albedo(mf(GLASS, 1e-3), theta, entering)
            assert abs(a[0] - 1.0) < 4 * se[0] + 2e-3, (theta, entering, a[0], F)
            if F < 1.0:
                a, se = albedo(mf(REFR, 1e-3), theta, entering)
                assert abs(a[0] - 1.0) < 4 * se[0] + 2e-3, (theta, entering, a[0])


def test_rows_parse_and_reject():
    ok = mf(GGX, 0.2, flags=MULTI | SCHLICK)
    evaluate(ok, direction(30.0)[0], np.array([[0.0, 0.0, 1.0]]))
    for bad_flags in (-1.0, 128.0, float("nan")):
        bad = ok.copy()
        bad[11] = bad_flags
        with pytest.raises(Exception):
            evaluate(bad, direction(30.0)[0], np.array([[0.0, 0.0, 1.0]]))


# ---- in the integrator -------------------------------------------------------

def _rough_pane_over_a_light(alpha, seed, **kw):
    """A rough Refraction pane at z = 0 seen from above, an emissive quad
    below it facing up: all the light comes through the pane."""
    from scenes import build, camera_looking_down, emitter, quad
    pane_v, pane_t = quad(-3, 3, -3, 3, 0.0)
    light_v, light_t = quad(-0.4, 0.4, -0.4, 0.4, -0.5)
    mats = [mf(REFR, alpha), emitter(5.0)]
    return build([(pane_v, pane_t, 0), (light_v, light_t, 1)], mats, camera=camera_looking_down(2.0, 0.6),
                 size=(16, 16), seed=seed, max_bounces=2, **kw)


def _two_sample_z(a, b):
    a, b = a.ravel().astype(np.float64), b.ravel().astype(np.float64)
    return (a.mean() - b.mean()) / math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)


@pytest.mark.parametrize("alpha", [0.05, 0.4])
def test_shadow_rays_light_through_rough_transmission(alpha):
    """Shadow rays alone, BSDF rays alone and MIS estimate one image of a
    light seen through a rough pane: shadow rays reach a light on the far
    side of a transmitting lobe (with |cos|), and MIS weighs the BSDF rays
    that hit it against them."""
    from scenes import render
    from kajiya_test_util import sidak_z
    z = sidak_z(0.01, 6)
    images = {name: render(_rough_pane_over_a_light(alpha, seed, **kw), 16, 16, 128)[..., 0]
              for name, seed, kw in [("light", 21, dict(use_mis=False)), ("bsdf", 22, dict(shadow_rays=0)),
                                     ("mis", 23, dict(use_mis=True))]}
    assert images["bsdf"].mean() > 0.05
    for a, b in [("light", "bsdf"), ("light", "mis"), ("bsdf", "mis")]:
        assert abs(_two_sample_z(images[a], images[b])) < z, (a, b, images[a].mean(), images[b].mean())


@pytest.mark.parametrize("alpha", [0.04, 0.16, 0.49, 1.0])
@pytest.mark.parametrize("ior", [1.33, 1.5, 2.4])
def test_multiscatter_glass_loses_nothing(alpha, ior):
    """Multiscatter GGX glass reflects and transmits all that arrives, into
    glass and out (Cycles' convention: R + T = 1), where its table holds
    (1% for its trilinear interpolation); single-scatter glass loses some."""
    m, single = mf(GLASS, alpha, ior=ior, flags=MULTI), mf(GLASS, alpha, ior=ior)
    for entering in (True, False):
        for theta in (0.0, 30.0, 60.0, 80.0):
            a, se = albedo(m, theta, entering, n=200_000)
            assert abs(a[0] - 1.0) < 4 * se[0] + 0.01, (entering, theta, a[0], se[0])
            b, _ = albedo(single, theta, entering, n=200_000)
            assert b[0] <= a[0] + 4 * se[0]


@pytest.mark.parametrize("kind", [GGX, GLASS, REFR])
@pytest.mark.parametrize("flags", [0, BECKMANN, MULTI, SCHLICK])
@pytest.mark.parametrize("alpha", [1e-4, 7.1e-4, 0.3, 1.0, 5.0])
@pytest.mark.parametrize("ior", [1.0, 1.00005, 1.001, 0.7, 4.0])
def test_extremes_stay_finite(kind, flags, alpha, ior):
    """Every f, pdf and sample weight is finite and non-negative, at grazing
    and normal incidence, for roughness and IOR at and past their ends."""
    m = mf(kind, alpha, ior=ior, flags=flags)
    rng = np.random.default_rng(11)
    dirs = unit(rng.normal(size=(2000, 3)))
    dirs = np.concatenate([dirs, [[0, 0, 1], [0, 0, -1], [1, 0, 1e-7], [1, 0, -1e-7], [0.6, 0.8, 0]]])
    for entering in (True, False):
        for theta in (0.0, 1e-3, 45.0, 89.99):
            wo32, _ = direction(theta)
            f, p = evaluate(m, wo32, dirs, entering=entering)
            assert np.all(np.isfinite(f)) and np.all(f >= 0) and np.all(np.isfinite(p)) and np.all(p >= 0)
            wi, w, pdf, _ = sample(m, wo32, 4000, 5, entering=entering)
            assert np.all(np.isfinite(w)) and np.all(w >= 0) and np.all(np.isfinite(pdf))
            assert np.all(np.isfinite(wi))


@pytest.mark.parametrize("kind", [GLASS, REFR])
def test_index_matched_rough_glass_is_invisible(kind):
    """IOR 1: light passes straight through, whatever the roughness (Cycles
    treats |ior - 1| < 1e-4 as a smooth interface); not a path that dies
    for want of a half vector."""
    for theta in (0.0, 50.0):
        a, se = albedo(mf(kind, 0.3, ior=1.0), theta)
        assert abs(a[0] - 1.0) < 1e-4, a
