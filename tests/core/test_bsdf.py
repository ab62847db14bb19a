"""The BSDFs of the core through its Python binding: sample() against pdf()
by a chi-square test, sample weights against f cos / pdf, albedo by
quadrature, reciprocity, the delta lobes and the grazing extremes
(verification.md, sections 1 and 2)."""

import math
import zlib

import numpy as np
import pytest

import _core
from scenes import material

LAMBERT = _core.LOBE_LAMBERT
PHONG = _core.LOBE_PHONG
BLINN = _core.LOBE_BLINN
MIRROR = _core.LOBE_MIRROR
DIELECTRIC = _core.LOBE_DIELECTRIC
REFRACTION = _core.LOBE_REFRACTION

ANGLES = (0.0, 30.0, 60.0, 85.0, 89.9)
WHITE = (1.0, 1.0, 1.0)


# ---- helpers ---------------------------------------------------------------

def lobe(kind, color=WHITE, exponent=0.0, ior=1.0):
    color = (color,) * 3 if np.isscalar(color) else color
    return (kind, color, exponent, ior)


def mat(*lobes):
    return material(list(lobes))


def direction(theta_deg, phi_deg=0.0):
    """A unit float32 direction, and the same values as a tuple for the binding."""
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    v = np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)], np.float32)
    return v, tuple(float(x) for x in v)


def as_tuple(v):
    return tuple(float(x) for x in np.asarray(v, np.float32))


def sample(m, wo, n, seed, entering=True):
    """n samples: wi (n, 3), weight (n, 3), pdf (n), delta (n)."""
    u = np.random.default_rng(seed).random(2 * n, dtype=np.float32)
    wi = np.empty(3 * n, np.float32)
    w = np.empty(3 * n, np.float32)
    p = np.empty(n, np.float32)
    d = np.empty(n, np.int32)
    _core.testing.bsdf_sample(m, as_tuple(wo), u, wi, w, p, d, entering=entering)
    return wi.reshape(n, 3), w.reshape(n, 3), p, d


def evaluate(m, wo, wi, entering=True):
    """f (n, 3) without the cosine, and the mixture pdf (n), at directions wi (n, 3)."""
    wi = np.ascontiguousarray(np.asarray(wi, np.float32).reshape(-1, 3))
    n = len(wi)
    f = np.empty(3 * n, np.float32)
    p = np.empty(n, np.float32)
    _core.testing.bsdf_eval(m, as_tuple(wo), wi.ravel(), f, p, entering=entering)
    return f.reshape(n, 3), p


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def gammaincc(a, x):
    """Regularized upper incomplete gamma Q(a, x) (Numerical Recipes 6.2):
    the series for x < a + 1, Lentz's continued fraction otherwise."""
    if x <= 0.0:
        return 1.0
    log_front = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        ap, term = a, 1.0 / a
        total = term
        for _ in range(100000):
            ap += 1.0
            term *= x / ap
            total += term
            if abs(term) < abs(total) * 1e-15:
                break
        return max(0.0, 1.0 - total * math.exp(log_front))
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 100000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        step = d * c
        h *= step
        if abs(step - 1.0) < 1e-15:
            break
    return math.exp(log_front) * h


def chi2_pvalue(observed, expected, min_expected=5.0):
    """Pools cells in order of expected count until each group expects at
    least min_expected; returns (chi2, dof, p)."""
    order = np.argsort(expected, kind="stable")
    obs_g, exp_g = [], []
    o_acc = e_acc = 0.0
    for i in order:
        o_acc += observed[i]
        e_acc += expected[i]
        if e_acc >= min_expected:
            obs_g.append(o_acc)
            exp_g.append(e_acc)
            o_acc = e_acc = 0.0
    if obs_g:
        obs_g[-1] += o_acc
        exp_g[-1] += e_acc
    obs_g, exp_g = np.array(obs_g), np.array(exp_g)
    stat = float(np.sum((obs_g - exp_g) ** 2 / exp_g))
    dof = len(obs_g) - 1
    return stat, dof, gammaincc(0.5 * dof, 0.5 * stat)


class Grid:
    """Cells on the full sphere in a frame around axis A: nb rows of equal
    solid angle on the far hemisphere (cos a in [-1, 0]), and nf rows on the
    near one uniform in s = cos^(m+1) a, where the density (m+1)/(2 pi)
    cos^m a is constant; nc columns in phi. For m = 0 this is the equal-area
    (cos, phi) grid, and for the lobe's own exponent every cell of a lobe
    clear of the horizon expects the same count, however peaked."""

    def __init__(self, axis, m, nb=4, nf=40, nc=80):
        self.a = unit(axis)
        helper = np.array([1.0, 0, 0]) if abs(self.a[0]) < 0.9 else np.array([0, 1.0, 0])
        self.t = unit(np.cross(helper, self.a))
        self.b = np.cross(self.a, self.t)
        self.m, self.nb, self.nf, self.nc = float(m), nb, nf, nc
        self.rows = nb + nf
        self.cells = self.rows * nc

    def index(self, v):
        """Cell index of unit directions v (n, 3)."""
        c = v @ self.a
        one_minus_c = 0.5 * np.sum((v - self.a) ** 2, axis=1)  # exact near the axis
        row = np.empty(len(v), np.int64)
        back = one_minus_c >= 1.0
        row[back] = np.clip(np.floor((c[back] + 1.0) * self.nb), 0, self.nb - 1)
        s = np.exp((self.m + 1.0) * np.log1p(-one_minus_c[~back]))
        row[~back] = self.nb + np.clip(np.floor(s * self.nf), 0, self.nf - 1)
        phi = np.arctan2(v @ self.b, v @ self.t) % (2 * math.pi)
        col = np.clip(np.floor(phi / (2 * math.pi) * self.nc), 0, self.nc - 1).astype(np.int64)
        return row * self.nc + col

    def rings(self, k, rows=None):
        """k midpoint rings in each row: row index, cos a, sin a and the
        cos-measure of each ring, flat."""
        rows = np.arange(self.rows) if rows is None else np.asarray(rows)
        sub = (np.arange(k) + 0.5) / k
        row = np.repeat(rows, k)
        x = (rows[:, None] + sub).ravel()
        back = row < self.nb
        cos_a, d_cos = np.empty(len(x)), np.empty(len(x))
        cos_a[back] = -1.0 + x[back] / self.nb
        d_cos[back] = 1.0 / (self.nb * k)
        s = (x[~back] - self.nb) / self.nf
        ls = np.log(s) / (self.m + 1.0)
        cos_a[~back] = np.exp(ls)
        d_cos[~back] = np.exp(ls) / ((self.m + 1.0) * s) / (self.nf * k)   # d cos = cos / ((m+1) s) ds
        sin_a = np.where(back, np.sqrt(np.maximum(0.0, 1.0 - cos_a ** 2)),
                         np.sqrt(-np.expm1(2.0 * np.log(np.where(back, 1.0, cos_a)))))
        return row, cos_a, sin_a, d_cos

    def arc(self, p, q, r, cos_a, sin_a):
        """Where sin a (p cos phi + q sin phi) + r(cos a) > 0 on each ring: the
        arc phi in (psi - w, psi + w), w in [0, pi]."""
        amp = math.hypot(p, q)
        psi = math.atan2(q, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            x = -r / (amp * sin_a)
        x = np.where(amp * sin_a > 0, x, np.where(r > 0, -np.inf, np.inf))
        return np.full_like(cos_a, psi), np.arccos(np.clip(x, -1.0, 1.0))

    def pieces(self, arc, row, cos_a, sin_a):
        """The arc of each ring cut by the columns: (ring, col, lo, length)."""
        psi, w = arc(cos_a, sin_a)
        edges = 2 * math.pi * np.arange(self.nc + 1) / self.nc
        lo = np.stack([np.maximum(edges[:-1], (psi - w)[:, None] + 2 * math.pi * turn) for turn in (-1, 0, 1)])
        hi = np.stack([np.minimum(edges[1:], (psi + w)[:, None] + 2 * math.pi * turn) for turn in (-1, 0, 1)])
        piece = hi > lo
        _, ring, col = np.nonzero(piece)
        return ring, col, lo[piece], (hi - lo)[piece]

    def region_measure(self, arc, k, rows=None):
        """Solid angle of the region in each cell (rows, nc) from k rings a row."""
        row, cos_a, sin_a, d_cos = self.rings(k, rows)
        ring, col, _, length = self.pieces(arc, row, cos_a, sin_a)
        out = np.zeros((self.rows, self.nc))
        np.add.at(out, (row[ring], col), length * d_cos[ring])
        return out

    def integrate(self, density, arc, kr=16, kphi=4, kr_fine=256):
        """Integral of density(v) over each cell's part of the region that
        arc(cos a, sin a) -> (psi, w) describes, ring by ring: kphi midpoints
        on each ring's piece of the arc, so the region's boundary is followed
        exactly in phi. In a, kr rings a row; where the boundary is not
        smooth enough for that (the horizon passing close to the axis, whose
        arc width has a square-root kink), kr_fine rings."""
        bad = np.zeros(0, np.int64)
        if kr_fine:
            coarse = self.region_measure(arc, kr)
            fine = self.region_measure(arc, kr_fine)
            cell = self.region_measure(lambda c, s: (np.zeros_like(c), np.full_like(c, math.pi)), kr)
            bad = np.nonzero(np.max(np.abs(coarse - fine) / cell, axis=1) > 1e-3)[0]
        good = np.setdiff1d(np.arange(self.rows), bad)
        parts = [self.rings(kr, good)] + ([self.rings(kr_fine, bad)] if len(bad) else [])
        row, cos_a, sin_a, d_cos = (np.concatenate(x) for x in zip(*parts))
        ring, col, lo, length = self.pieces(arc, row, cos_a, sin_a)
        phi = lo[:, None] + length[:, None] * ((np.arange(kphi) + 0.5) / kphi)
        ca, sa = cos_a[ring][:, None, None], sin_a[ring][:, None, None]
        v = sa * (np.cos(phi)[..., None] * self.t + np.sin(phi)[..., None] * self.b) + ca * self.a
        g = density(v.reshape(-1, 3)).reshape(phi.shape).sum(axis=1)
        weight = g * length / kphi * d_cos[ring]
        return np.bincount(row[ring] * self.nc + col, weights=weight, minlength=self.cells)

    def above_horizon(self, cos_a, sin_a):
        """v.z > 0 with v = sin a (cos phi t + sin phi b) + cos a A."""
        return self.arc(self.t[2], self.b[2], cos_a * self.a[2], cos_a, sin_a)

    def valid_half_vectors(self, wo):
        """Half vectors h of a reflection into the upper hemisphere: wi = 2 (wo.h) h - wo
        has wi.z > 0, i.e. wo.h > wo.z / (2 h.z) (which implies wo.h > 0)."""
        def arc(cos_a, sin_a):
            with np.errstate(divide="ignore"):
                r = np.where(cos_a > 0, cos_a * wo[2] - wo[2] / (2.0 * cos_a), -np.inf)
            return self.arc(self.t @ wo, self.b @ wo, r, cos_a, sin_a)
        return arc


def half_vector_density(m, wo32):
    """Density of the half vector h = (wo + wi) / |wo + wi| of the non-failed
    samples, from the core's pdf over wi: p(wi(h)) 4 (wo.h)."""
    wo = wo32.astype(np.float64)

    def density(h):
        wo_h = h @ wo
        wi = 2.0 * wo_h[:, None] * h - wo
        _, p = evaluate(m, wo32, wi)
        return p.astype(np.float64) * 4.0 * np.maximum(wo_h, 0.0)

    return density


def direction_density(m, wo32):
    """Density of the non-failed samples over wi: the core's pdf, integrated
    over the upper hemisphere only (the Phong pdf runs on under the surface,
    where its samples fail)."""

    def density(wi):
        return evaluate(m, wo32, wi)[1].astype(np.float64)

    return density


# ---- 1. chi-square: sample() against pdf() --------------------------------

N_CHI2 = 400_000
THIN = (0.0, 60.0, 89.9)   # angles for the sharpest lobes


def _chi2_cases():
    cases = [("lambert", mat(lobe(LAMBERT, 0.8)), "normal", 1.0, ANGLES)]
    for n in (0, 1, 10, 100, 1000, 10000):
        angles = ANGLES if n <= 100 else THIN
        cases.append((f"phong-n{n}", mat(lobe(PHONG, 1.0, n)), "mirror", n, angles))
        cases.append((f"blinn-n{n}", mat(lobe(BLINN, 1.0, n)), "half", n, angles))
    mix = mat(lobe(LAMBERT, 0.5), lobe(PHONG, 0.4, 20))
    # Uniform in cos: the Phong part does not vanish at the horizon like cos^m.
    cases.append(("lambert+phong-n20", mix, "normal", 0.0, ANGLES))
    return [(name, m, space, e, theta) for name, m, space, e, angles in cases for theta in angles]


CHI2_CASES = _chi2_cases()
ALPHA = 0.01
ALPHA_SIDAK = 1.0 - (1.0 - ALPHA) ** (1.0 / len(CHI2_CASES))


def test_chi2_pvalue_machinery():
    # Q(1, x) = e^-x is the chi-square tail at 2 dof; Q(1/2, x) = erfc(sqrt x) at 1 dof.
    for x in (0.01, 0.5, 1.0, 2.0, 7.5, 30.0):
        assert gammaincc(1.0, x) == pytest.approx(math.exp(-x), rel=1e-10)
        assert gammaincc(0.5, x) == pytest.approx(math.erfc(math.sqrt(x)), rel=1e-9)
    # Large dof: the chi-square median is close to dof (1 - 2/(9 dof))^3.
    for dof in (100, 3000):
        median = dof * (1 - 2.0 / (9 * dof)) ** 3
        assert gammaincc(dof / 2.0, median / 2.0) == pytest.approx(0.5, abs=2e-3)
    # Cells with tiny expected counts are pooled.
    stat, dof, p = chi2_pvalue(np.array([3.0, 1, 2, 100, 96]), np.array([2.0, 2.0, 2.0, 100.0, 100.0]))
    assert dof == 2 and p > 0.5


def chi2_sample_against_pdf(m, space, exponent, theta, seed, m_pdf=None, n=N_CHI2):
    """Histograms n samples of m at incidence theta and compares them with
    the pdf of m_pdf (default m) integrated over the cells: (chi2, dof, p,
    failed samples, their expected count). space: "normal" or "mirror" bin
    directions around the normal or the mirror direction; "half" bins half
    vectors around the normal (the half vector is rebuilt from the float
    wi, which loses digits where wo.h -> wo.z / 2 at 89.9 deg: n stays
    moderate)."""
    m_pdf = m if m_pdf is None else m_pdf
    wo32, _ = direction(theta)
    wo = wo32.astype(np.float64)
    if space == "normal":
        grid = Grid((0, 0, 1), exponent)
        density, region = direction_density(m_pdf, wo32), grid.above_horizon
    elif space == "mirror":
        grid = Grid((-wo[0], -wo[1], wo[2]), exponent)
        density, region = direction_density(m_pdf, wo32), grid.above_horizon
    else:
        grid = Grid((0, 0, 1), exponent)
        density, region = half_vector_density(m_pdf, wo32), grid.valid_half_vectors(wo)

    wi, w, pdf, delta = sample(m, wo32, n, seed)
    ok = delta == 0
    assert np.all((delta == 0) | (delta == -1)), "a smooth material drew a delta sample"
    assert np.all(wi[ok, 2] > 0), "a reflection sample under the surface"
    assert np.all(pdf[ok] > 0) and np.all(np.isfinite(w[ok])) and np.all(w[ok] >= 0)
    assert np.all(w[~ok] == 0) and np.all(pdf[~ok] == 0)
    v = unit(wi[ok])
    if space == "half":
        v = unit(v + wo)
    observed = np.bincount(grid.index(v), minlength=grid.cells).astype(np.float64)
    observed = np.append(observed, np.count_nonzero(~ok))       # the failed samples

    mass = grid.integrate(density, region)
    upper = mass.sum()
    assert upper <= 1.0 + 1e-3, f"the pdf integrates to {upper} over the upper hemisphere"
    expected = n * np.append(mass, max(0.0, 1.0 - upper))        # the failed mass
    stat, dof, p = chi2_pvalue(observed, expected)
    return stat, dof, p, observed[-1], expected[-1]


@pytest.mark.parametrize("name,m,space,exponent,theta", CHI2_CASES,
                         ids=[f"{c[0]}-{c[4]:g}deg" for c in CHI2_CASES])
def test_sample_matches_pdf_chi2(name, m, space, exponent, theta):
    seed = zlib.crc32(f"{name}/{theta}".encode())
    stat, dof, p, failed, failed_expected = chi2_sample_against_pdf(m, space, exponent, theta, seed)
    assert p >= ALPHA_SIDAK, (
        f"{name} at {theta} deg: chi2 = {stat:.1f} on {dof} dof, p = {p:.3g} < {ALPHA_SIDAK:.3g}; "
        f"failed {failed:.0f} vs expected {failed_expected:.1f}")


def test_chi2_rejects_a_wrong_pdf():
    """The test has power: samples checked against a slightly different pdf fail."""
    phong10, phong11 = mat(lobe(PHONG, 1.0, 10)), mat(lobe(PHONG, 1.0, 11))
    assert chi2_sample_against_pdf(phong10, "mirror", 10, 30.0, 1, m_pdf=phong11)[2] < 1e-6
    blinn100, blinn105 = mat(lobe(BLINN, 1.0, 100)), mat(lobe(BLINN, 1.0, 105))
    assert chi2_sample_against_pdf(blinn100, "half", 100, 60.0, 2, m_pdf=blinn105)[2] < 1e-6
    # Blinn-Phong at n = 0 has f = 1/pi like Lambert, but not its pdf.
    assert chi2_sample_against_pdf(mat(lobe(LAMBERT, 1.0)), "normal", 1.0, 30.0, 3,
                                   m_pdf=mat(lobe(BLINN, 1.0, 0)))[2] < 1e-6


# ---- 2. sample weight = f cos / pdf ---------------------------------------

WEIGHT_ANGLES = (0.0, 30.0, 60.0, 85.0, 89.9)


@pytest.mark.parametrize("m", [
    mat(lobe(LAMBERT, (0.8, 0.5, 0.2))),
    mat(lobe(PHONG, (0.9, 0.6, 0.3), 0)),
    mat(lobe(PHONG, (0.9, 0.6, 0.3), 10)),
    mat(lobe(PHONG, (0.9, 0.6, 0.3), 10000)),
    mat(lobe(BLINN, (0.9, 0.6, 0.3), 0)),
    mat(lobe(BLINN, (0.9, 0.6, 0.3), 10)),
    mat(lobe(BLINN, (0.9, 0.6, 0.3), 10000)),
    mat(lobe(LAMBERT, 0.5), lobe(PHONG, 0.4, 20)),
    mat(lobe(LAMBERT, (0.3, 0.2, 0.1)), lobe(PHONG, 0.2, 100), lobe(BLINN, (0.1, 0.3, 0.2), 5)),
], ids=["lambert", "phong0", "phong10", "phong1e4", "blinn0", "blinn10", "blinn1e4", "mix2", "mix3"])
def test_sample_weight_is_f_cos_over_pdf(m):
    for theta in WEIGHT_ANGLES:
        wo, _ = direction(theta, 20.0)
        wi, w, pdf, delta = sample(m, wo, 20000, 7)
        ok = delta == 0
        assert np.all(w[~ok] == 0) and np.all(pdf[~ok] == 0)
        assert ok.sum() > 0
        f, p = evaluate(m, wo, wi[ok])
        assert np.allclose(p, pdf[ok], rtol=1e-5, atol=0)
        expect = f.astype(np.float64) * wi[ok, 2:3] / p[:, None]
        assert np.allclose(w[ok], expect, rtol=1e-3, atol=1e-7), f"at {theta} deg"


def test_lambert_weight_is_the_albedo():
    rho = np.array([0.8, 0.5, 0.2])
    m = mat(lobe(LAMBERT, tuple(rho)))
    for theta in ANGLES:
        wo, _ = direction(theta)
        _, w, _, delta = sample(m, wo, 20000, 3)
        assert np.all(delta == 0)
        assert np.allclose(w, rho, rtol=1e-5)


@pytest.mark.parametrize("n", [0, 1, 10, 100, 1000, 10000])
def test_phong_weight_is_ks_n2_over_n1_cos(n):
    ks = np.array([0.9, 0.6, 0.3])
    m = mat(lobe(PHONG, tuple(ks), n))
    for theta in ANGLES:
        wo, _ = direction(theta, 45.0)
        wi, w, _, delta = sample(m, wo, 20000, 5)
        ok = delta == 0
        expect = ks * (n + 2.0) / (n + 1.0) * wi[ok, 2:3].astype(np.float64)
        assert np.allclose(w[ok], expect, rtol=1e-4, atol=1e-7)
        assert np.all(w[~ok] == 0)


# ---- 3. albedo by quadrature ----------------------------------------------

ALBEDO_ANGLES = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0, 89.9)
ALBEDO_N = (0, 1, 10, 100, 1000)


def albedo(m, kind, exponent, theta, rows=256, cols=512):
    """a(wo) = integral of f cos over the upper hemisphere, on a grid that
    follows the lobe: around the mirror direction for Phong, over half
    vectors for Blinn-Phong, around the normal for Lambert."""
    wo32, _ = direction(theta)
    wo = wo32.astype(np.float64)
    if kind == "half":
        grid = Grid((0, 0, 1), exponent, nb=1, nf=rows, nc=cols)
        region = grid.valid_half_vectors(wo)

        def integrand(h):
            wo_h = h @ wo
            wi = 2.0 * wo_h[:, None] * h - wo
            f, _ = evaluate(m, wo32, wi)
            return f[:, 0] * np.maximum(wi[:, 2], 0.0) * 4.0 * np.maximum(wo_h, 0.0)
    else:
        grid = Grid((-wo[0], -wo[1], wo[2]) if kind == "mirror" else (0, 0, 1), exponent, nb=1, nf=rows, nc=cols)
        region = grid.above_horizon

        def integrand(wi):
            f, _ = evaluate(m, wo32, wi)
            return f[:, 0] * np.maximum(wi[:, 2], 0.0)
    # f cos vanishes continuously at the region's edge: no refinement needed.
    return grid.integrate(integrand, region, kr=1, kphi=1, kr_fine=None).sum()


def test_lambert_albedo_is_rho():
    m = mat(lobe(LAMBERT, 1.0))
    for theta in (0.0, 60.0, 89.9):
        assert albedo(m, "normal", 1.0, theta) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("kind,space", [(PHONG, "mirror"), (BLINN, "half")], ids=["phong", "blinn"])
@pytest.mark.parametrize("n", ALBEDO_N)
def test_albedo_never_exceeds_one(kind, space, n):
    m = mat(lobe(kind, 1.0, n))
    values = [albedo(m, space, n, theta) for theta in ALBEDO_ANGLES]
    assert max(values) <= 1.0 + 1e-3, dict(zip(ALBEDO_ANGLES, values))
    # Both lobes are normalised so that the albedo at normal incidence is k_s.
    assert values[0] == pytest.approx(1.0, abs=1e-2)
    assert min(values) >= 0.0


def test_mixture_albedo_at_normal_incidence_is_kd_plus_ks():
    m = mat(lobe(LAMBERT, 0.5), lobe(PHONG, 0.4, 20))
    # Lambert on its own grid, Phong around the mirror direction: f is the sum.
    a_mirror = albedo(mat(lobe(PHONG, 0.4, 20)), "mirror", 20, 0.0)
    a_diffuse = albedo(mat(lobe(LAMBERT, 0.5)), "normal", 1.0, 0.0)
    a_mix = albedo(m, "normal", 1.0, 0.0, rows=512, cols=512)
    assert a_mirror + a_diffuse == pytest.approx(0.9, abs=1e-2)
    assert a_mix == pytest.approx(0.9, abs=1e-2)


# ---- 4. reciprocity --------------------------------------------------------

@pytest.mark.parametrize("m", [
    mat(lobe(LAMBERT, 0.7)),
    mat(lobe(PHONG, 0.8, 10)),
    mat(lobe(PHONG, 0.8, 200)),
    mat(lobe(BLINN, 0.8, 10)),
    mat(lobe(BLINN, 0.8, 200)),
    mat(lobe(LAMBERT, 0.3), lobe(PHONG, 0.3, 5), lobe(BLINN, (0.2, 0.3, 0.1), 50)),
], ids=["lambert", "phong10", "phong200", "blinn10", "blinn200", "mix"])
def test_reciprocity(m):
    rng = np.random.default_rng(11)
    pairs = 10000
    a = rng.normal(size=(pairs, 3))
    b = rng.normal(size=(pairs, 3))
    a[:, 2], b[:, 2] = np.abs(a[:, 2]), np.abs(b[:, 2])
    a, b = unit(a).astype(np.float32), unit(b).astype(np.float32)
    keep = (a[:, 2] > 0) & (b[:, 2] > 0)
    a, b = a[keep], b[keep]
    fab = np.empty((len(a), 3), np.float32)
    fba = np.empty((len(a), 3), np.float32)
    for i in range(len(a)):
        fab[i] = evaluate(m, a[i], b[i:i + 1])[0][0]
        fba[i] = evaluate(m, b[i], a[i:i + 1])[0][0]
    assert np.all(np.isfinite(fab)) and np.all(fab >= 0)
    assert np.allclose(fab, fba, rtol=1e-4, atol=1e-7 * max(1.0, fab.max()))


# ---- 5. delta lobes --------------------------------------------------------

def snell_sin(wi):
    return np.hypot(wi[:, 0].astype(np.float64), wi[:, 1].astype(np.float64))


def test_fresnel_spot_values():
    assert _core.testing.fresnel_dielectric(math.cos(math.radians(80.0)), 1.5) == pytest.approx(0.387704, abs=1e-5)
    assert _core.testing.fresnel_dielectric(1.0, 1.5) == pytest.approx(0.04, abs=1e-6)
    assert _core.testing.fresnel_dielectric(1.0, 100.0) == pytest.approx((99.0 / 101.0) ** 2, abs=1e-5)
    assert _core.testing.fresnel_dielectric(1.0, 100.0) == pytest.approx(0.96079, abs=1e-5)
    # Exiting glass past the critical angle: total internal reflection.
    assert _core.testing.fresnel_dielectric(math.cos(math.radians(45.0)), 1 / 1.5) == 1.0
    for eta in (1e-3, 1 / 1.5, 1.5, 100.0):
        for c in np.linspace(0.0, 1.0, 101):
            F = _core.testing.fresnel_dielectric(float(c), eta)
            assert math.isfinite(F) and 0.0 <= F <= 1.0


def test_mirror_reflects_exactly():
    m = mat(lobe(MIRROR, (0.9, 0.7, 0.5)))
    rng = np.random.default_rng(2)
    for _ in range(50):
        wo = unit(rng.normal(size=3) * [1, 1, 0] + [0, 0, abs(rng.normal()) + 1e-3]).astype(np.float32)
        wi, w, pdf, delta = sample(m, wo, 200, 1)
        assert np.all(delta == 1) and np.all(pdf == 0)
        assert np.allclose(wi, [-wo[0], -wo[1], wo[2]], atol=1e-6, rtol=0)
        assert np.allclose(w, (0.9, 0.7, 0.5), rtol=1e-6)
        f, p = evaluate(m, wo, wi)
        assert np.all(f == 0) and np.all(p == 0)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0, 80.0, 89.0])
def test_dielectric_reflects_with_probability_fresnel(theta):
    n = 200000
    color = (0.9, 0.8, 0.7)
    m = mat(lobe(DIELECTRIC, color, 0, 1.5))
    wo, _ = direction(theta, 30.0)
    wi, w, pdf, delta = sample(m, wo, n, 17)
    assert np.all(delta == 1) and np.all(pdf == 0)
    refl = wi[:, 2] > 0
    F = _core.testing.fresnel_dielectric(float(wo[2]), 1.5)
    sigma = math.sqrt(F * (1 - F) / n)
    assert abs(refl.mean() - F) <= 4 * sigma, (refl.mean(), F)
    assert np.allclose(wi[refl], [-wo[0], -wo[1], wo[2]], atol=1e-6, rtol=0)
    assert np.allclose(w[refl], color, rtol=1e-6)
    t = wi[~refl]
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-6)
    assert np.allclose(1.5 * snell_sin(t), math.sin(math.radians(theta)), atol=1e-5)
    # The tint alone, no 1/eta^2: radiance as Cycles carries it (bsdf.c).
    assert np.allclose(w[~refl], np.array(color), rtol=1e-5)


def test_refraction_direction_obeys_snell():
    m = mat(lobe(REFRACTION, WHITE, 0, 1.5))
    for theta in (0.0, 10.0, 30.0, 45.0, 60.0, 80.0, 85.0, 89.9):
        wo, _ = direction(theta, 70.0)
        wi, w, _, delta = sample(m, wo, 64, 1)
        assert np.all(delta == 1) and np.all(wi[:, 2] < 0)
        assert np.allclose(1.5 * snell_sin(wi), math.sin(math.radians(theta)), atol=1e-5)
        # In the plane of incidence, on the far side of the normal.
        if theta > 0:
            tangential = wi[:, :2] / snell_sin(wi)[:, None]
            assert np.allclose(tangential, -wo[:2] / np.hypot(*wo[:2]), atol=1e-5)
    wo, _ = direction(80.0)
    wi, _, _, _ = sample(m, wo, 1, 1)
    theta_t = math.degrees(math.acos(-float(wi[0, 2])))
    assert theta_t == pytest.approx(41.0364, abs=1e-3)


def test_refracted_weight_entering_and_exiting():
    color = np.array([0.9, 0.6, 0.3])
    for kind in (DIELECTRIC, REFRACTION):
        m = mat(lobe(kind, tuple(color), 0, 1.5))
        for theta in (0.0, 20.0, 40.0):   # below the critical angle 41.81 deg
            wo, _ = direction(theta)
            for entering, eta in ((True, 1.5), (False, 1 / 1.5)):
                wi, w, _, delta = sample(m, wo, 20000, 4, entering=entering)
                t = wi[:, 2] < 0
                assert np.all(delta == 1) and t.any()
                assert np.allclose(w[t], color, rtol=1e-5), (kind, theta, entering)  # no 1/eta^2 (bsdf.c)
                assert np.allclose(eta * snell_sin(wi[t]), math.sin(math.radians(theta)), atol=1e-5)


def test_total_internal_reflection_when_exiting():
    color = (0.9, 0.8, 0.7)
    critical = math.degrees(math.asin(1 / 1.5))
    for theta in (critical + 0.1, 45.0, 60.0, 85.0, 89.9):
        wo, _ = direction(theta, 10.0)
        wi, w, _, delta = sample(mat(lobe(DIELECTRIC, color, 0, 1.5)), wo, 5000, 8, entering=False)
        assert np.all(delta == 1), theta
        assert np.allclose(wi, [-wo[0], -wo[1], wo[2]], atol=1e-6, rtol=0)
        assert np.allclose(w, color, rtol=1e-6)
        # The Refraction BSDF has nowhere to go.
        _, w, _, delta = sample(mat(lobe(REFRACTION, color, 0, 1.5)), wo, 5000, 8, entering=False)
        assert np.all(delta == -1) and np.all(w == 0)


@pytest.mark.parametrize("entering", [True, False])
def test_index_one_is_invisible(entering):
    for theta in (0.0, 30.0, 60.0, 85.0, 89.0):
        wo, _ = direction(theta, 40.0)
        assert _core.testing.fresnel_dielectric(float(wo[2]), 1.0) <= 1e-6, theta
        for kind in (DIELECTRIC, REFRACTION):
            wi, w, _, delta = sample(mat(lobe(kind, WHITE, 0, 1.0)), wo, 20000, 9, entering=entering)
            assert np.all(delta == 1), theta
            assert np.allclose(wi, -wo, atol=1e-6, rtol=0), theta
            assert np.allclose(w, 1.0, rtol=1e-6), theta


def test_index_one_is_invisible_at_grazing():
    """eta = 1 is no interface at any angle: F = 0 and wi = -wo. Near grazing
    1 - cos^2 loses its digits in float, so the refracted cosine drifts and,
    once 1 - cos^2 rounds to 1, Fresnel reports total internal reflection."""
    problems = []
    for c in (math.cos(math.radians(89.9)), 1e-3, 3e-4, 1e-4):
        wo = np.array([math.sqrt(1 - c * c), 0, c], np.float32)
        F = _core.testing.fresnel_dielectric(float(wo[2]), 1.0)
        wi, w, _, delta = sample(mat(lobe(DIELECTRIC, WHITE, 0, 1.0)), wo, 1000, 9)
        reflected = np.mean(wi[:, 2] > 0)
        err = np.abs(wi[wi[:, 2] < 0] + wo).max(initial=0.0)
        if F > 1e-6 or reflected > 0 or err > 1e-6:
            problems.append(f"cos {c:.3g}: F = {F:.3g}, reflected {reflected:.3g}, |wi + wo| = {err:.2g}")
    assert not problems, "; ".join(problems)


@pytest.mark.parametrize("ior", [1e-3, 100.0])
def test_extreme_index_of_refraction(ior):
    for entering in (True, False):
        for theta in (0.0, 0.01, 1.0, 30.0, 60.0, 89.9):
            wo, _ = direction(theta)
            eta = ior if entering else 1.0 / ior
            F = _core.testing.fresnel_dielectric(float(wo[2]), eta)
            assert math.isfinite(F) and 0.0 <= F <= 1.0
            for kind in (DIELECTRIC, REFRACTION):
                wi, w, pdf, delta = sample(mat(lobe(kind, WHITE, 0, ior)), wo, 2000, 6, entering=entering)
                assert np.all(np.isfinite(wi)) and np.all(np.isfinite(w)) and np.all(w >= 0)
                ok = delta == 1
                assert np.all(ok | (delta == -1))
                assert np.allclose(np.linalg.norm(wi[ok], axis=1), 1.0, atol=1e-5)
                t = ok & (wi[:, 2] < 0)
                assert np.allclose(w[t], 1.0, rtol=1e-4)  # no 1/eta^2 (bsdf.c)


def test_refraction_lobe_never_reflects():
    m = mat(lobe(REFRACTION, WHITE, 0, 1.5))
    for theta in ANGLES:
        wo, _ = direction(theta)
        wi, w, _, delta = sample(m, wo, 20000, 12)
        assert np.all(delta == 1) and np.all(wi[:, 2] < 0)
        assert np.allclose(w, 1.0, rtol=1e-5)  # no 1/eta^2 (bsdf.c)


# ---- 6. grazing and extreme exponents ---------------------------------------

EXTREME_MATERIALS = [
    mat(lobe(LAMBERT, 1.0)),
    mat(lobe(PHONG, 1.0, 0)),
    mat(lobe(PHONG, 1.0, 1e6)),
    mat(lobe(BLINN, 1.0, 0)),
    mat(lobe(BLINN, 1.0, 1e6)),
    mat(lobe(LAMBERT, 0.5), lobe(PHONG, 0.5, 1e6)),
    mat(lobe(MIRROR, 1.0)),
    mat(lobe(DIELECTRIC, 1.0, 0, 1.5)),
    mat(lobe(REFRACTION, 1.0, 0, 1.5)),
]
EXTREME_IDS = ["lambert", "phong0", "phong1e6", "blinn0", "blinn1e6", "mix1e6", "mirror", "glass", "refraction"]


@pytest.mark.parametrize("m", EXTREME_MATERIALS, ids=EXTREME_IDS)
def test_grazing_and_extreme_exponents_stay_finite(m):
    rng = np.random.default_rng(5)
    wis = unit(rng.normal(size=(4000, 3))).astype(np.float32)
    for cos_t in (1.0, 0.5, 1e-3, 1e-7, 0.0):
        wo = np.array([math.sqrt(1.0 - cos_t * cos_t), 0.0, cos_t], np.float32)
        for entering in (True, False):
            wi, w, pdf, delta = sample(m, wo, 20000, 13, entering=entering)
            for a in (wi, w, pdf):
                assert np.all(np.isfinite(a)), (cos_t, entering)
            assert np.all(w >= 0) and np.all(pdf >= 0)
            assert np.all(w[delta == -1] == 0)
            if cos_t == 0.0:
                # Lambert does not depend on wo and samples even at grazing
                # (Cycles' bsdf_diffuse_sample); every other lobe fails there.
                lambert = delta >= 0
                if LAMBERT in m[4::_core.LOBE_FLOATS][:int(m[3])]:
                    assert np.all(w[lambert] > 0)
                else:
                    assert np.all(delta == -1)
            good = delta >= 0
            assert np.allclose(np.linalg.norm(wi[good], axis=1), 1.0, atol=1e-4)
            f, p = evaluate(m, wo, wis, entering=entering)
            assert np.all(np.isfinite(f)) and np.all(np.isfinite(p))
            assert np.all(f >= 0) and np.all(p >= 0)
            # Also with wi at grazing.
            f, p = evaluate(m, wo, np.array([[-wo[0], 0, cos_t], [0, 1, 0], [wo[0], 0, cos_t]], np.float32),
                            entering=entering)
            assert np.all(np.isfinite(f)) and np.all(np.isfinite(p)) and np.all(f >= 0)
