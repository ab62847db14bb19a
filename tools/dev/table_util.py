"""What the table generators of tools/dev share: the exact dielectric
Fresnel, GGX's visible normals on a stratified grid (Heitz 2018), and the
C initialiser of a table."""

import numpy as np


def fresnel(c, eta):
    """Exact unpolarised dielectric Fresnel, cos c >= 0 on the incident side, eta = n_t / n_i."""
    c2t = eta * eta - 1.0 + c * c
    tir = c2t <= 0.0
    ct = np.sqrt(np.maximum(c2t, 0.0)) / eta
    rp = (eta * c - ct) / (eta * c + ct)
    rs = (c - eta * ct) / (c + eta * ct)
    return np.where(tir, 1.0, 0.5 * (rp * rp + rs * rs))


def visible_normals(alpha, mu, k):
    """(wo, h): the direction of cosine mu in the xz plane and GGX's visible
    normals of it at the k x k cell centres of [0, 1)^2, unit rows."""
    s = np.sqrt(max(0.0, 1.0 - mu * mu))
    wo = np.array([s, 0.0, mu])
    u = (np.arange(k) + 0.5) / k
    u1, u2 = np.meshgrid(u, u, indexing="ij")
    u1, u2 = u1.ravel(), u2.ravel()
    v = np.array([alpha * wo[0], alpha * wo[1], wo[2]])
    v /= np.linalg.norm(v)
    phi = 2 * np.pi * u1
    z = (1.0 - u2) * (1.0 + v[2]) - v[2]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    h = np.stack([r * np.cos(phi) + v[0], r * np.sin(phi) + v[1], z + v[2]], axis=1)
    h = np.stack([alpha * h[:, 0], alpha * h[:, 1], np.maximum(h[:, 2], 0.0)], axis=1)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    return wo, h


def c_array(decl, values, digits=5):
    """The lines of `decl = {...};` for an array of 2 or more dimensions,
    one innermost row a line, nested rows in braces indented by 4."""
    values = np.asarray(values)

    def rows(a, depth):
        pad = "    " * depth
        if a.ndim == 1:
            return [pad + "{" + ", ".join(f"{x:.{digits}f}f" for x in a) + "},"]
        return [pad + "{", *[ln for sub in a for ln in rows(sub, depth + 1)], pad + "},"]
    return [decl + " = {", *[ln for sub in values for ln in rows(sub, 1)], "};"]


def print_header(comment, guard, lines):
    """Prints a generated C header: the comment (its lines), the include
    guard around `lines`."""
    print("\n".join([*comment, f"#ifndef {guard}", f"#define {guard}", "", *lines, "", "#endif"]))
