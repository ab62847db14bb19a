"""Writes addon/core/sheen_tables.h: the microfibre sheen of Zeltner,
Burley and Chiang 2022, "Practical Multiple-Scattering Sheen Using Linearly
Transformed Cosines" (Cycles' bsdf_sheen.h), as a table of its linearly
transformed cosine: per (mu = cos theta_o, roughness r), nodes at
max(0.01, k / 31), the inverse transform's A (diagonal) and B (x from z)
and the reflectance R.

The reference it is fitted to, as the paper's: a non-absorbing slab of unit
thickness and density 1 of fibre-like SGGX microflakes (Heitz et al. 2015,
S = diag(1, 1, sigma^2), sigma = r^2, fibres along the normal), specular
microflake phase function, at most 16 bounces, over nothing. R is the
fraction of random walks that leave through the top; the shape is their
exit directions' histogram (400 000 walks, up to 8 x more where few come back; 32 x 32 in theta_o, phi_o on [0, pi], mirrored,
per unit solid angle: f cos), and A, B minimise the L3 distance of
R D_LTC to it, D_LTC(w) = A^2 w_z / (pi |M^-1 w|^4), M^-1 w = (A w_x + B
w_z, A w_y, w_z), x toward wo, by a grid search refined three times.

    python tools/dev/sheen_tables.py > addon/core/sheen_tables.h
"""

import sys

import numpy as np

from table_util import c_array, print_header

N = 32          # table nodes per axis
PATHS = 400_000  # random walks per node
BOUNCES = 16
HIST = 32


def basis(w):
    """An orthonormal pair perpendicular to unit vectors w (Duff et al. 2017)."""
    s = np.where(w[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (s + w[:, 2])
    b = w[:, 0] * w[:, 1] * a
    t = np.stack([1 + s * w[:, 0] ** 2 * a, s * b, -s * w[:, 0]], axis=1)
    u = np.stack([b, s + w[:, 1] ** 2 * a, -w[:, 1]], axis=1)
    return t, u


def quad(a, b, s):
    """a^T S b for S = diag(s[0], s[1], s[2])."""
    return a[:, 0] * b[:, 0] * s[0] + a[:, 1] * b[:, 1] * s[1] + a[:, 2] * b[:, 2] * s[2]


def sample_vndf(wi, s, u1, u2):
    """A visible normal of the SGGX distribution S = diag(s) seen from wi (Heitz et al. 2015, alg. 3)."""
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    u, v = r * np.sin(phi), r * np.cos(phi)
    w = np.sqrt(np.maximum(0.0, 1.0 - u * u - v * v))
    wk, wj = basis(wi)
    s_kk, s_jj, s_ii = quad(wk, wk, s), quad(wj, wj, s), quad(wi, wi, s)
    s_kj, s_ki, s_ji = quad(wk, wj, s), quad(wk, wi, s), quad(wj, wi, s)
    det = np.abs(s_kk * s_jj * s_ii - s_kj ** 2 * s_ii - s_ki ** 2 * s_jj - s_ji ** 2 * s_kk + 2 * s_kj * s_ki * s_ji)
    inv_sii = 1.0 / np.sqrt(s_ii)
    tmp = np.sqrt(np.maximum(s_jj * s_ii - s_ji ** 2, 1e-300))
    mk = np.sqrt(det) / tmp
    mj_k, mj_j = -inv_sii * (s_ki * s_ji - s_kj * s_ii) / tmp, inv_sii * tmp
    mi_k, mi_j, mi_i = inv_sii * s_ki, inv_sii * s_ji, inv_sii * s_ii
    k = u * mk + v * mj_k + w * mi_k
    j = v * mj_j + w * mi_j
    i = w * mi_i
    m = k[:, None] * wk + j[:, None] * wj + i[:, None] * wi
    return m / np.linalg.norm(m, axis=1, keepdims=True)


def walk(mu, r, n, rng):
    """Exit directions of the walks that leave through the top."""
    s = (1.0, 1.0, (r * r) ** 2)
    d = np.tile([-np.sqrt(1 - mu * mu), 0.0, -mu], (n, 1))
    depth = np.zeros(n)
    out = []
    for bounce in range(BOUNCES):
        st = np.sqrt(np.maximum(quad(d, d, s), 0.0))
        t = -np.log(1.0 - rng.random(len(d))) / np.maximum(st, 1e-300)
        depth = depth + t * -d[:, 2]
        gone = (depth < 0.0) | (depth > 1.0)
        out.append(d[gone & (d[:, 2] > 0)])
        d, depth = d[~gone], depth[~gone]
        if not len(d):
            break
        wi = -d
        m = sample_vndf(wi, s, rng.random(len(d)), rng.random(len(d)))
        d = 2 * np.sum(m * wi, axis=1, keepdims=True) * m - wi
        d /= np.linalg.norm(d, axis=1, keepdims=True)
    out.append(d[d[:, 2] > 0])  # past the last bounce, as the reference: by its direction
    return np.concatenate(out)


def histogram(w, n):
    """f cos per unit solid angle on the HIST x HIST (theta_o, phi_o in [0, pi]) grid."""
    theta = np.arccos(np.clip(w[:, 2], -1, 1))
    phi = np.abs(np.arctan2(w[:, 1], w[:, 0]))
    h, _, _ = np.histogram2d(theta, phi, bins=[HIST, HIST], range=[[0, np.pi / 2], [0, np.pi]],
                             weights=1.0 / np.maximum(np.sin(theta), 1e-9))
    h *= HIST * HIST / (np.pi ** 2 * n)
    h[0, :] = h[0, :].mean()
    return h


THETA = (np.arange(HIST) + 0.5) / HIST * 0.5 * np.pi
PHI = (np.arange(HIST) + 0.5) / HIST * np.pi
_T, _P = np.meshgrid(THETA, PHI, indexing="ij")
DIRS = np.stack([np.sin(_T) * np.cos(_P), np.sin(_T) * np.sin(_P), np.cos(_T)], axis=-1).reshape(-1, 3)


def ltc(a, b, R):
    """R D_LTC at DIRS for candidate arrays a, b: (len(a), HIST * HIST)."""
    x = a[:, None] * DIRS[None, :, 0] + b[:, None] * DIRS[None, :, 2]
    y = a[:, None] * DIRS[None, :, 1]
    z = DIRS[None, :, 2]
    len2 = x * x + y * y + z * z
    return R * a[:, None] ** 2 * z / (np.pi * len2 * len2)


def fit(data, R):
    ref = data.ravel()[None, :]
    lo_a, hi_a, lo_b, hi_b = 0.01, 3.0, -2.0, 1.0
    best = (1.0, 0.0)
    for k in range(4):
        n = 25 if k == 0 else 9
        A, B = np.meshgrid(np.linspace(lo_a, hi_a, n), np.linspace(lo_b, hi_b, n), indexing="ij")
        A, B = A.ravel(), B.ravel()
        loss = np.sum(np.abs(ltc(A, B, R) - ref) ** 3, axis=1)
        i = int(np.argmin(loss))
        best = (A[i], B[i])
        da, db = (hi_a - lo_a) / (n - 1), (hi_b - lo_b) / (n - 1)
        lo_a, hi_a = max(best[0] - da, 1e-3), best[0] + da
        lo_b, hi_b = best[1] - db, best[1] + db
    return best


def tables(paths=PATHS):
    rng = np.random.default_rng(2022)
    nodes = np.maximum(0.01, np.linspace(0, 1, N))
    T = np.zeros((3, N, N))  # [A, B, R][mu][r]
    for j, r in enumerate(nodes):
        for i, mu in enumerate(nodes):
            # More walks where few come back (near normal incidence), up to 8 x,
            # unless the sheen reflects next to nothing there.
            ws, n = [walk(mu, r, paths, rng)], paths
            while 400 < sum(len(w) for w in ws) < 20_000 and n < 8 * paths:
                ws.append(walk(mu, r, paths, rng))
                n += paths
            w = np.concatenate(ws)
            R = len(w) / n
            T[2, i, j] = R
            if R < 3e-6:
                continue
            T[0, i, j], T[1, i, j] = fit(histogram(w, n), R)
        print(f"r {r:.3f} done", file=sys.stderr)
    return T


def main():
    T = tables()
    print_header(["/* Generated by tools/dev/sheen_tables.py: the microfibre sheen's linearly",
                  " * transformed cosine (Zeltner et al. 2022), [A, B, R][mu][r] at nodes",
                  " * max(0.01, k / 31) of mu = cos theta_o and the roughness. */"],
                 "KAJIYA_SHEEN_TABLES_H",
                 [f"#define SHEEN_TABLE_N {N}", "", *c_array(f"static const float sheen_ltc[3][{N}][{N}]", T)])

if __name__ == "__main__":
    main()
