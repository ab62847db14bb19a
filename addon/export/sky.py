"""The Sky Texture's tables, precomputed at export with numpy as Cycles
precomputes them on the CPU at scene build (intern/sky/source/
sky_single_scattering.cpp and sky_multiple_scattering.cpp; its SkyLoader's
512 x 256 image): the sky's radiance over azimuth x elevation, rows spaced by
the square root of the elevation, and the sun disc's radiance at its lowest
and highest points. The core (svm.c's SVM_SKY) looks them up as Cycles'
svm/sky.h does. Here rather than in C: a one-off vectorised computation
over a few million points, which numpy does in about a second and which
keeps the core free of an atmosphere model it never runs per sample.

Both models work in CIE XYZ, converted to linear Rec.709, the scene's
linear space.
"""

import functools
import math

import numpy as np

WIDTH, HEIGHT = 512, 256

# XYZ -> linear Rec.709 as Cycles converts the sky: the OCIO config's
# XYZ D65 -> Rec.709 matrix, the XYZ taken as is (measured: Cycles' sky colours match it to 3 digits).
XYZ_TO_RGB = np.array([[3.2409699, -1.5373832, -0.4986108],
                       [-0.9692436, 1.8759675, 0.0415551],
                       [0.0556301, -0.2039770, 1.0569715]])


def xyz_to_rgb(xyz):
    return np.maximum(np.asarray(xyz, np.float64) @ XYZ_TO_RGB.T, 0.0)


# ---- Single Scattering (Nishita) -------------------------------------------

_RAYLEIGH_SCALE, _MIE_SCALE, _MIE_COEFF, _MIE_G = 8e3, 1.2e3, 2e-5, 0.76
_EARTH_M, _ATMOSPHERE_M = 6360e3, 6420e3
_STEPS = 32
_STEP_LAMBDA = 20.0
_IRRADIANCE = np.array([
    1.45756829855592995315, 1.56596305559738380175, 1.65148449067670455293, 1.71496242737209314555,
    1.75797983805020541226, 1.78256407885924539336, 1.79095108475838560302, 1.78541550133410664714,
    1.76815554864306845317, 1.74122069647250410362, 1.70647127164943679389, 1.66556087452739887134,
    1.61993437242451854274, 1.57083597368892080581, 1.51932335059305478886, 1.46628494965214395407,
    1.41245852740172450623, 1.35844961970384092709, 1.30474913844739281998, 1.25174963272610817455,
    1.19975998755420620867])
_RAYLEIGH_COEFF = np.array([
    5.424820087636473e-05, 4.418549866505454e-05, 3.635151910165377e-05, 3.017929012024763e-05,
    2.526320226989157e-05, 2.130859310621843e-05, 1.809838025320633e-05, 1.547057129129042e-05,
    1.330284977336850e-05, 1.150184784075764e-05, 9.99557429990163e-06, 8.72799973630707e-06,
    7.65513700977967e-06, 6.74217203751443e-06, 5.96134125832052e-06, 5.29034598065810e-06,
    4.71115687557433e-06, 4.20910481110487e-06, 3.77218381260133e-06, 3.39051255477280e-06,
    3.05591531679811e-06])
_OZONE_COEFF = np.array([
    3.25126849861e-09, 5.85395365047e-09, 1.977191155085e-08, 7.309568762914e-08, 2.0084561514287e-07,
    4.0383958096161e-07, 6.3551335912363e-07, 9.6707041180970e-07, 1.54797400424410e-06,
    2.09038647223331e-06, 2.46128056164565e-06, 2.73551299461512e-06, 2.15125863128643e-06,
    1.59051840791988e-06, 1.12356197979857e-06, 7.3527551487574e-07, 4.6450130357806e-07,
    3.3096079921048e-07, 2.2512612292678e-07, 1.4879129266490e-07, 1.6828623364192e-07])
_CMF = np.array([
    [0.00136800000, 0.00003900000, 0.00645000100], [0.01431000000, 0.00039600000, 0.06785001000],
    [0.13438000000, 0.00400000000, 0.64560000000], [0.34828000000, 0.02300000000, 1.74706000000],
    [0.29080000000, 0.06000000000, 1.66920000000], [0.09564000000, 0.13902000000, 0.81295010000],
    [0.00490000000, 0.32300000000, 0.27200000000], [0.06327000000, 0.71000000000, 0.07824999000],
    [0.29040000000, 0.95400000000, 0.02030000000], [0.59450000000, 0.99500000000, 0.00390000000],
    [0.91630000000, 0.87000000000, 0.00165000100], [1.06220000000, 0.63100000000, 0.00080000000],
    [0.85444990000, 0.38100000000, 0.00019000000], [0.44790000000, 0.17500000000, 0.00002000000],
    [0.16490000000, 0.06100000000, 0.00000000000], [0.04677000000, 0.01700000000, 0.00000000000],
    [0.01135916000, 0.00410200000, 0.00000000000], [0.00289932700, 0.00104700000, 0.00000000000],
    [0.00069007860, 0.00024920000, 0.00000000000], [0.00016615050, 0.00006000000, 0.00000000000],
    [0.00004150994, 0.00001499000, 0.00000000000]])
# Gauss-Laguerre nodes and weights (exp folded in) for the optical depth to
# the atmosphere's edge, along 25 scale lengths (Cycles' ray_optical_depth).
_QUAD_NODES = np.array([0.006811185292, 0.03614807107, 0.09004346519, 0.1706680068, 0.2818362161,
                        0.4303406404, 0.6296271457, 0.9145252695])
_QUAD_WEIGHTS = np.array([0.01750893642, 0.04135477391, 0.06678839063, 0.09507698807, 0.1283416365,
                          0.1707430204, 0.2327233347, 0.3562490486])


def _geo(lat, lon):
    lat, lon = np.asarray(lat, np.float64), np.asarray(lon, np.float64)
    return np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat) + 0 * lon], -1)


def _densities(height):
    """Rayleigh, Mie and ozone density factors at heights (m)."""
    return np.stack([np.exp(-height / _RAYLEIGH_SCALE), np.exp(-height / _MIE_SCALE),
                     np.maximum(0.0, 1.0 - np.abs(height - 25000.0) / 15000.0)], -1)


def _atmosphere_exit(pos, d):
    b = 2.0 * np.sum(d * pos, -1)
    c = np.sum(pos * pos, -1) - _ATMOSPHERE_M ** 2
    return (-b + np.sqrt(np.maximum(b * b - 4.0 * c, 0.0))) / 2.0


def _optical_depth(pos, d):
    """(..., 3) optical depth factors from pos along d to the atmosphere's edge."""
    length = _atmosphere_exit(pos, d)
    p = pos[..., None, :] + (_QUAD_NODES[:, None] * length[..., None, None]) * d[..., None, :]
    h = np.linalg.norm(p, axis=-1) - _EARTH_M
    return np.sum(_densities(h) * _QUAD_WEIGHTS[:, None], -2) * length[..., None]


def _single_scattering(dirs, sun_dir, cam, scale):
    """XYZ of the single in-scattering toward each of dirs (n, 3)."""
    length = _atmosphere_exit(cam[None], dirs)
    seg_len = length / _STEPS
    t = (np.arange(_STEPS) + 0.5)[None, :] * seg_len[:, None]
    p = cam[None, None] + t[..., None] * dirs[:, None]
    h = np.linalg.norm(p, axis=-1) - _EARTH_M
    dens = _densities(h) * scale
    depth = np.cumsum(dens * seg_len[:, None, None], axis=1)
    mu = dirs @ sun_dir
    g2 = _MIE_G * _MIE_G
    phase_r = (0.1875 / math.pi) * (1.0 + mu * mu)
    phase_m = (3.0 * (1.0 - g2) * (1.0 + mu * mu)) / (8.0 * math.pi * (2.0 + g2) * (1.0 + g2 - 2.0 * _MIE_G * mu) ** 1.5)
    lit = np.ones(h.shape, bool)
    if sun_dir[2] < 0.0:
        b = -2.0 * np.sum(sun_dir * -p, -1)
        c = np.sum(p * p, -1) - _EARTH_M ** 2
        lit = b * b - 4.0 * c < 0.0
    total = depth + scale * _optical_depth(p, np.broadcast_to(sun_dir, p.shape))
    ext = (total[..., 0:1] * _RAYLEIGH_COEFF + total[..., 1:2] * 1.11 * _MIE_COEFF + total[..., 2:3] * _OZONE_COEFF)
    scat = (dens[..., 0:1] * _RAYLEIGH_COEFF * phase_r[:, None, None] +
            dens[..., 1:2] * _MIE_COEFF * phase_m[:, None, None])
    spectrum = np.sum(np.exp(-ext) * scat * lit[..., None], axis=1) * _IRRADIANCE * seg_len[:, None]
    return spectrum @ _CMF * _STEP_LAMBDA


def single_scattering_table(sun_elevation, altitude, air, aerosol, ozone):
    altitude = min(max(altitude, 1.0), 59999.0)
    cam = np.array([0.0, 0.0, _EARTH_M + altitude])
    sun_dir = _geo(sun_elevation, 0.0)
    scale = np.array([air, aerosol, ozone])
    xyz = np.zeros((HEIGHT, WIDTH, 3))
    half_w, half_h = WIDTH // 2, HEIGHT // 2
    x = np.arange(half_w)
    for y in range(half_h + 1, HEIGHT):
        lat = 0.5 * math.pi * (y / half_h - 1.0) ** 2
        row = _single_scattering(_geo(np.full(half_w, lat), 2.0 * math.pi / WIDTH * x - math.pi), sun_dir, cam, scale)
        xyz[y, :half_w] = row
        xyz[y, WIDTH - 1 - x] = row
    return xyz


def single_scattering_sun(sun_elevation, diameter, altitude, air, aerosol):
    altitude = min(max(altitude, 1.0), 59999.0)
    half = diameter / 2.0
    solid = 2.0 * math.pi * (1.0 - math.cos(half))
    bottom, top = max(sun_elevation - half, 0.0), max(sun_elevation + half, 0.0)
    if not top > 0.0:
        return np.zeros(3), np.zeros(3)
    cam = np.array([0.0, 0.0, _EARTH_M + altitude])
    out = []
    for e in (bottom, top):
        depth = _optical_depth(cam, _geo(e, 0.0))
        tau = _RAYLEIGH_COEFF * depth[0] * air + 1.11 * _MIE_COEFF * depth[1] * aerosol
        out.append((_IRRADIANCE * np.exp(-tau) / solid) @ _CMF * _STEP_LAMBDA)
    return out[0], out[1]


# ---- Multiple Scattering (Garcia Linan) ------------------------------------

_EARTH_KM, _THICKNESS_KM = 6371.0, 100.0
_ATMOSPHERE_KM = _EARTH_KM + _THICKNESS_KM
_T_STEPS, _S_STEPS = 64, 64
_T_RES_X, _T_RES_Y = 256, 64
_SUN_IRR = np.array([1.679, 1.828, 1.986, 1.307])
_MOL_SCAT = np.array([6.605e-3, 1.067e-2, 1.842e-2, 3.156e-2])
_OZONE_XS = np.array([3.472e-25, 3.914e-25, 1.349e-25, 11.03e-27])
_AEROSOL_ABS = np.array([2.8722e-24, 4.6168e-24, 7.9706e-24, 1.3578e-23])
_AEROSOL_SCAT = np.array([1.5908e-22, 1.7711e-22, 2.0942e-22, 2.4033e-22])
_AEROSOL_BASE, _AEROSOL_BACKGROUND, _AEROSOL_SCALE = 1.3681e20, 2e6, 0.73
_SPECTRAL_XYZ = np.array([[53.386917738564668023, 22.981337506691024754, 0.0],
                          [43.904844466369358263, 71.347795700053393866, 0.102506867965741307],
                          [1.6137278251608962005, 18.422960591455485011, 31.742921188390805758],
                          [20.762668673810577145, 2.3614213523314368527, 110.48009643252140334]])
_G = 0.8


def _coefficients(h, dens):
    """(aerosol scattering, total extinction), each (..., 4), at altitudes h (km)."""
    air, aerosol, ozone = dens
    a = _AEROSOL_BASE * (np.exp(-h / _AEROSOL_SCALE) + _AEROSOL_BACKGROUND / _AEROSOL_BASE) * aerosol
    log_h = np.log(np.maximum(h, 1e-4))
    o = 3.78547397e20 * np.exp(-(log_h - 3.22261) ** 2 * 5.55555555 - log_h)
    mol_abs = _OZONE_XS * 334.5 * o[..., None] * ozone
    mol_scat = _MOL_SCAT * np.exp(-0.07771971 * np.power(h, 1.16364243))[..., None] * air
    a_scat = _AEROSOL_SCAT * a[..., None]
    return mol_scat, a_scat, _AEROSOL_ABS * a[..., None] + a_scat + mol_abs + mol_scat


def _ray_sphere(pos, d, radius):
    b = np.sum(pos * d, -1)
    c = np.sum(pos * pos, -1) - radius * radius
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    t = np.where(disc >= b * b, -b + sq, -b - sq)
    return np.where((c > 0.0) & (b > 0.0) | (disc < 0.0), -1.0, t)


def _sun_dir(cos_theta):
    cos_theta = np.asarray(cos_theta, np.float64)
    return np.stack([-np.sqrt(np.maximum(1.0 - cos_theta ** 2, 0.0)), 0.0 * cos_theta, cos_theta], -1)


def _transmittance(cos_theta, norm_alt, dens):
    d = _sun_dir(cos_theta)
    r = _EARTH_KM + (_ATMOSPHERE_KM - _EARTH_KM) * np.asarray(norm_alt, np.float64)
    o = np.stack([0.0 * r, 0.0 * r, r], -1) * np.ones_like(d)
    t_d = _ray_sphere(o, d, _ATMOSPHERE_KM)
    dt = t_d / _T_STEPS
    t = (np.arange(_T_STEPS) + 0.5) * dt[..., None]
    x = o[..., None, :] + t[..., None] * d[..., None, :]
    h = np.maximum(np.linalg.norm(x, axis=-1) - _EARTH_KM, 0.0)
    ext = _coefficients(h, dens)[2]
    return np.exp(-np.sum(ext, axis=-2) * dt[..., None])


class _Lut:
    """The transmittance table over (cos theta, altitude), bilinear as Cycles' lookup_transmittance."""

    def __init__(self, dens):
        u = np.arange(_T_RES_X) / (_T_RES_X - 1)
        v = np.arange(_T_RES_Y) / (_T_RES_Y - 1)
        c, a = np.meshgrid(u * 2.0 - 1.0, v)
        self.t = _transmittance(c, a, dens)  # (res_y, res_x, 4)
        self.flat = self.t.reshape(-1, 4)

    @staticmethod
    def _axis(f, n):
        x = (n - 1) * np.clip(f, 0.0, 1.0)
        i = np.minimum(x.astype(np.intp), n - 1)
        return i, np.minimum(i + 1, n - 1), (x - i)[..., None]

    def lookup(self, cos_theta, norm_alt):
        x1, x2, fx = self._axis(cos_theta * 0.5 + 0.5, _T_RES_X)
        y1, y2, fy = self._axis(norm_alt, _T_RES_Y)
        t, r1, r2 = self.flat, y1 * _T_RES_X, y2 * _T_RES_X
        a, b = t[r1 + x1], t[r1 + x2]
        bottom = a + fx * (b - a)
        a, b = t[r2 + x1], t[r2 + x2]
        return bottom + fy * (a + fx * (b - a) - bottom)

    def at_ground(self, cos_theta):
        x1, x2, fx = self._axis(cos_theta * 0.5 + 0.5, _T_RES_X)
        row = self.t[0]
        return row[x1] + fx * (row[x2] - row[x1])

    def to_sun(self, norm_alt):
        y1, y2, fy = self._axis(norm_alt, _T_RES_Y)
        col = self.t[:, -1]
        return col[y1] + fy * (col[y2] - col[y1])


def _inscattering(lut, sun_dir, origin, dirs, t_d, dens):
    cos_theta = -(dirs @ sun_dir)
    mol_phase = (3.0 / 16.0) / math.pi * (1.0 + cos_theta ** 2)
    den = 1.0 + _G * _G + 2.0 * _G * cos_theta
    aer_phase = (1.0 / (4.0 * math.pi)) * (1.0 - _G * _G) / (den * np.sqrt(den))
    dt = t_d / _S_STEPS
    t = (np.arange(_S_STEPS) + 0.5) * dt[:, None]
    x = origin + t[..., None] * dirs[:, None]
    dist = np.linalg.norm(x, axis=-1)
    zenith = x / dist[..., None]
    h = np.maximum(dist - _EARTH_KM, 0.0)
    nh = h / _THICKNESS_KM
    mu = zenith @ sun_dir
    mol_scat, aer_scat, ext = _coefficients(h, dens)
    t_sun = lut.lookup(mu, nh)
    # Second order from the ground and the fit of the rest (Cycles' lookup_multiscattering).
    omega = 2.0 * math.pi * (1.0 - np.sqrt(1.0 - (_EARTH_KM / dist) ** 2))
    t_ground = lut.at_ground(mu)
    t_g2s = lut.t[0, -1] / lut.to_sun(nh)
    l_ground = (1.0 / (4.0 * math.pi)) * omega[..., None] * (0.3 / math.pi) * t_ground * t_g2s * mu[..., None]
    l_ms = 0.02 * np.array([0.217, 0.347, 0.594, 1.0]) * (1.0 / (1.0 + 5.0 * np.exp(-17.92 * mu)))[..., None]
    ms = l_ms + l_ground
    s = _SUN_IRR * (mol_scat * (mol_phase[:, None, None] * t_sun + ms) + aer_scat * (aer_phase[:, None, None] * t_sun + ms))
    step_t = np.exp(-dt[:, None, None] * ext)
    s_int = (s - s * step_t) / np.maximum(ext, 1e-7)
    trans = np.cumprod(np.concatenate([np.ones_like(step_t[:, :1]), step_t[:, :-1]], axis=1), axis=1)
    return np.sum(trans * s_int, axis=1)


def multiple_scattering_table(sun_elevation, altitude, air, aerosol, ozone):
    dens = (air, aerosol, ozone)
    lut = _Lut(dens)
    altitude = min(max(altitude, 1.0), 99999.0) / 1000.0
    sun_dir = _sun_dir(math.cos(math.pi / 2 - sun_elevation))
    origin = np.array([0.0, 0.0, _EARTH_KM + altitude])
    half_w = WIDTH // 2
    x = np.arange(half_w)
    az = 2.0 * math.pi * (x + 0.5) / WIDTH
    xyz = np.zeros((HEIGHT, WIDTH, 3))
    for y in range(HEIGHT):
        l = (y + 0.5) / HEIGHT * 2.0 - 1.0
        el = math.copysign(l * l, l) * math.pi / 2
        dirs = np.stack([math.cos(el) * np.cos(az), math.cos(el) * np.sin(az), np.full(half_w, math.sin(el))], -1)
        o = np.broadcast_to(origin, dirs.shape)
        atmos = _ray_sphere(o, dirs, _ATMOSPHERE_KM)
        ground = _ray_sphere(o, dirs, _EARTH_KM)
        t_d = np.where(ground < 0.0, atmos, ground)
        row = _inscattering(lut, sun_dir, origin, dirs, t_d, dens) @ _SPECTRAL_XYZ
        xyz[y, :half_w] = row
        xyz[y, WIDTH - 1 - x] = row
    return xyz


def multiple_scattering_sun(sun_elevation, diameter, altitude, air, aerosol, ozone):
    altitude = min(max(altitude, 1.0), 99999.0) / 1000.0
    half = diameter / 2.0
    solid = 2.0 * math.pi * (1.0 - math.cos(half))
    out = []
    for e in (sun_elevation - half, sun_elevation + half):
        t = _transmittance(np.array(math.cos(math.pi / 2 - e)), np.array(altitude / _THICKNESS_KM), (air, aerosol, ozone))
        out.append((_SUN_IRR * t / solid) @ _SPECTRAL_XYZ)
    return out[0], out[1]


# ---- Preetham ----------------------------------------------------------------

def _perez(lam, theta, gamma):
    return (1.0 + lam[0] * math.exp(lam[1] / math.cos(theta))) * (1.0 + lam[2] * math.exp(lam[3] * gamma) +
                                                                 lam[4] * math.cos(gamma) ** 2)


def preetham(sun_direction, turbidity):
    """svm.c's SVM_SKY_PREETHAM parameters (Cycles' sky_texture_precompute_preetham):
    the sun's phi and theta, the zenith Y, x, y over Perez at the zenith, and
    the Perez coefficients of Y, x and y, from the turbidity T."""
    d = [float(x) for x in sun_direction[:3]]
    theta, phi = math.acos(min(max(d[2], -1.0), 1.0)), math.atan2(d[0], d[1])
    t, T = theta, float(turbidity)
    chi = (4.0 / 9.0 - T / 120.0) * (math.pi - 2.0 * t)
    zY = ((4.0453 * T - 4.9710) * math.tan(chi) - 0.2155 * T + 2.4192) * 0.06
    zx = ((0.00166 * t ** 3 - 0.00375 * t ** 2 + 0.00209 * t) * T * T +
          (-0.02903 * t ** 3 + 0.06377 * t ** 2 - 0.03202 * t + 0.00394) * T +
          (0.11693 * t ** 3 - 0.21196 * t ** 2 + 0.06052 * t + 0.25886))
    zy = ((0.00275 * t ** 3 - 0.00610 * t ** 2 + 0.00317 * t) * T * T +
          (-0.04214 * t ** 3 + 0.08970 * t ** 2 - 0.04153 * t + 0.00516) * T +
          (0.15346 * t ** 3 - 0.26756 * t ** 2 + 0.06670 * t + 0.26688))
    cY = [0.1787 * T - 1.4630, -0.3554 * T + 0.4275, -0.0227 * T + 5.3251, 0.1206 * T - 2.5771, -0.0670 * T + 0.3703]
    cx = [-0.0193 * T - 0.2592, -0.0665 * T + 0.0008, -0.0004 * T + 0.2125, -0.0641 * T - 0.8989, -0.0033 * T + 0.0452]
    cy = [-0.0167 * T - 0.2608, -0.0950 * T + 0.0092, -0.0079 * T + 0.2102, -0.0441 * T - 1.6537, -0.0109 * T + 0.0529]
    zY /= _perez(cY, 0.0, theta)
    zx /= _perez(cx, 0.0, theta)
    zy /= _perez(cy, 0.0, theta)
    return [phi, theta, zY, zx, zy] + cY + cx + cy


# ---- Hosek / Wilkie -----------------------------------------------------------

# Cycles' sky_radiance_hosek scales the model's XYZ (W / (m^2 sr nm) summed
# over the CIE observer) by 2 pi / 683; folded into the channel radiances.
_HOSEK_SCALE = 2.0 * math.pi / 683.0


def _hosek_blend(table, width, albedo, turbidity, t):
    """One channel's quantity (width values per control point) at the sun's
    elevation, the paper's equation (Hosek and Wilkie 2012, section 5): a
    quintic Bezier over the 6 control points in t = (elevation / (pi/2))^(1/3),
    linear in the albedo (0 and 1) and between the two integer turbidities."""
    data = np.asarray(table, np.float64).reshape(2, 10, 6, width)
    bern = np.array([math.comb(5, k) * (1.0 - t) ** (5 - k) * t ** k for k in range(6)])
    low = int(turbidity)
    rem = turbidity - low
    out = np.zeros(width)
    for a, wa in ((0, 1.0 - albedo), (1, albedo)):
        for tb, wt in ((low, 1.0 - rem), (low + 1, rem)):
            if wt != 0.0 and 1 <= tb <= 10:
                out += wa * wt * (bern @ data[a, tb - 1])
    return out


def hosek(sun_direction, turbidity, albedo):
    """svm.c's SVM_SKY_HOSEK parameters (Cycles' sky_texture_precompute_hosek):
    the sun's phi and theta (theta clamped to the horizon), the X, Y, Z
    radiance scales, then the 9 coefficients A-I of X, Y and Z."""
    from .sky_hosek_data import COEFFS, RADIANCES
    d = [float(x) for x in sun_direction[:3]]
    theta = min(max(math.acos(min(max(d[2], -1.0), 1.0)), 0.0), math.pi / 2)
    phi = math.atan2(d[0], d[1])
    # Blender's turbidity is 1 to 10 (Cycles clamps at 10; below 1 the dataset has no row).
    turbidity = min(max(float(turbidity), 1.0), 10.0)
    albedo = min(max(float(albedo), 0.0), 1.0)
    t = ((math.pi / 2 - theta) / (math.pi / 2)) ** (1.0 / 3.0)
    configs = [_hosek_blend(COEFFS[c], 9, albedo, turbidity, t) for c in range(3)]
    radiances = [float(_hosek_blend(RADIANCES[c], 1, albedo, turbidity, t)[0]) * _HOSEK_SCALE for c in range(3)]
    return [phi, theta] + radiances + [float(x) for cfg in configs for x in cfg]


def earth_intersection_angle(altitude):
    return math.pi / 2 - math.asin(_EARTH_KM / (_EARTH_KM + altitude / 1000.0))


def simplified_sun(elevation, rotation):
    """The sun's elevation in [-pi/2, pi/2] and rotation as Cycles' kernel
    reads them (SkyTextureNode::simplify_settings)."""
    e = math.fmod(elevation, 2.0 * math.pi)
    if abs(e) >= math.pi:
        e -= math.copysign(2.0, e) * math.pi
    r = rotation
    if e >= math.pi / 2 or e <= -math.pi / 2:
        e = math.copysign(math.pi, e) - e
        r += math.pi
    r = math.fmod(r, 2.0 * math.pi)
    if r < 0.0:
        r += 2.0 * math.pi
    return e, 2.0 * math.pi - r


@functools.lru_cache(maxsize=4)
def _tables(multiple, elevation, altitude, air, aerosol, ozone, diameter):
    if multiple:
        xyz = multiple_scattering_table(elevation, altitude, air, aerosol, ozone)
        bottom, top = multiple_scattering_sun(elevation, diameter, altitude, air, aerosol, ozone)
    else:
        xyz = single_scattering_table(elevation, altitude, air, aerosol, ozone)
        bottom, top = single_scattering_sun(elevation, diameter, altitude, air, aerosol)
    rgb = xyz_to_rgb(xyz.reshape(-1, 3)).reshape(xyz.shape).astype(np.float32)
    return rgb, bottom, top


def aerosol_density(node):
    """Aerosol density: Dust before Blender 5.0."""
    return float(getattr(node, "aerosol_density", getattr(node, "dust_density", 1.0)))


def sky(node):
    """(rgb table float32 (HEIGHT, WIDTH, 3), params: 11 floats of svm.h's
    SVM_SKY_* up to the flags, sun direction, sun half angle or 0, multiple).
    The tables of the last few settings are kept: a viewport edit elsewhere
    does not recompute them."""
    multiple = node.sky_type == 'MULTIPLE_SCATTERING'
    elevation, rotation = simplified_sun(float(node.sun_elevation), float(node.sun_rotation))
    altitude = float(node.altitude)
    air, aerosol, ozone = float(node.air_density), aerosol_density(node), float(node.ozone_density)
    diameter = max(float(node.sun_size), 0.0005)
    rgb, bottom, top = _tables(multiple, elevation, altitude, air, aerosol, ozone, diameter)
    disc = bool(node.sun_disc)
    params = (list(xyz_to_rgb(bottom)) + list(xyz_to_rgb(top)) +
              [elevation, rotation, diameter if disc else -1.0, float(node.sun_intensity),
               -earth_intersection_angle(altitude)])
    ce = math.cos(elevation)
    sun_dir = (-ce * math.sin(rotation), ce * math.cos(rotation), math.sin(elevation))
    return rgb, params, sun_dir, (diameter / 2.0 if disc else 0.0), multiple
