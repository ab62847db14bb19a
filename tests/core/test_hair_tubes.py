"""Hair strands as the export tessellates them (addon/export/curves.py),
traced by the core: a straight tube's silhouette against the closed form
of its mean width (Cauchy: a convex section's width averaged over view
directions is its perimeter over pi, the circle's 2 r), a tapered one's
against its trapezoid, and the tube's normals and winding."""

import math
import os
import sys

import numpy as np

import _core
from scenes import build, diffuse

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
from addon.export import curves  # noqa: E402

N_RAYS = 20000  # a regular grid of offsets: coverage exact to 1 / N_RAYS of the span


def _tube(radii, length=2.0):
    pts = np.array([[-length / 2, 0.0, 0.0], [length / 2, 0.0, 0.0]])
    return curves.tubes(pts, np.array(radii, np.float64), np.array([0, 2]), np.array([0], np.int32))


def _width(scene, phi, span, x=0.0):
    """The tube's width seen along -(0, cos phi, sin phi) from afar at x: the
    covered share of N_RAYS parallel rays over `span` times span."""
    view = np.array([0.0, math.cos(phi), math.sin(phi)])
    side = np.array([0.0, -math.sin(phi), math.cos(phi)])
    s = (np.arange(N_RAYS) + 0.5) / N_RAYS * span - span / 2
    o = np.array([x, 0.0, 0.0]) + 5.0 * view + s[:, None] * side
    d = np.tile(-view, (N_RAYS, 1))
    t = np.empty(N_RAYS, np.float32)
    prim = np.empty(N_RAYS, np.int32)
    _core.testing.trace_rays(scene, o.astype(np.float32).ravel(), d.astype(np.float32).ravel(), t, prim)
    return np.isfinite(t).mean() * span


def test_tube_silhouette_mean_width_is_the_circles():
    r = 0.1
    co, tris, slot, normals, _ = _tube([r, r])
    scene = build([(co, tris, 0)], [diffuse(0.5)], normals=normals)
    widths = np.array([_width(scene, phi, 0.4) for phi in np.linspace(0, math.pi, 120, endpoint=False)])
    n = curves.SIDES
    ring = r * math.pi / (n * math.sin(math.pi / n))  # the widened circumradius
    # Each view between the polygon's narrowest and widest width, the mean the circle's.
    # (N even: the apothem's and the circumradius' diameters).
    assert widths.min() > 2 * ring * math.cos(math.pi / n) - 1e-4
    assert widths.max() < 2 * ring + 1e-4
    assert abs(widths.mean() - 2 * r) < 2e-4 * 2 * r + 0.4 / N_RAYS


def test_tapered_tube_width_is_linear_in_the_radius():
    co, tris, slot, normals, _ = _tube([0.15, 0.05])
    scene = build([(co, tris, 0)], [diffuse(0.5)], normals=normals)
    for x, r in ((-0.5, 0.125), (0.0, 0.1), (0.5, 0.075)):
        mean = np.mean([_width(scene, phi, 0.4, x) for phi in np.linspace(0, 2 * math.pi, 24, endpoint=False)])
        assert abs(mean - 2 * r) < 0.01 * 2 * r


def test_tube_normals_are_radial_and_faces_outward():
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.3, 0.0, 1.8], [0.3, 0.5, 2.2]])
    co, tris, slot, normals, _ = curves.tubes(pts, np.full(4, 0.05), np.array([0, 4]), np.array([2], np.int32))
    pts, _, _ = curves.catmull_rom(pts, np.full(4, 0.05), np.array([0, 4]))
    n_seg = len(pts) - 1
    assert n_seg > 3 and len(tris) == n_seg * 2 * curves.SIDES and np.all(slot == 2)
    n = normals.reshape(-1, 3, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=2), 1.0, atol=1e-5)
    p = co[tris].astype(np.float64)
    g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(np.einsum("ij,ij->i", g, n.mean(axis=1)) > 0)  # counter-clockwise from outside
    # Each segment's corner normals point away from its axis.
    seg = np.tile(np.repeat(np.arange(n_seg), curves.SIDES), 2).reshape(2, n_seg, -1).transpose(1, 0, 2).ravel()
    a, b = pts[seg], pts[seg + 1]
    axis = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    centre = p.mean(axis=1)
    off = centre - a - np.einsum("ij,ij->i", centre - a, axis)[:, None] * axis
    assert np.all(np.einsum("ij,ij->i", off, n.mean(axis=1)) > 0)


def test_closed_tip_and_degenerate_strands_give_no_zero_area_triangles():
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    co, tris, slot, normals, _ = curves.tubes(pts, np.array([0.1, 0.0, 0.1, 0.1, 0.1]), np.array([0, 2, 4, 5]),
                                           np.zeros(3, np.int32))
    p = co[tris].astype(np.float64)
    assert np.all(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1) > 0)
    assert len(tris) == curves.SIDES  # the closed tip's: one triangle a side; a zero-length segment, none
    assert np.all(np.isfinite(normals))


def test_catmull_rom_goes_through_the_points_and_refines_only_bends():
    # A quarter circle of 4 points (30 degrees apart) and a straight strand.
    ang = np.radians([0.0, 30.0, 60.0, 90.0])
    bent = np.stack([np.cos(ang), np.sin(ang), np.zeros(4)], axis=1)
    straight = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [0.0, 0.0, 3.0]])
    pts, rad, off = curves.catmull_rom(np.concatenate([bent, straight]), np.array([0.1, 0.2, 0.3, 0.4, 1, 1, 1.0]),
                                       np.array([0, 4, 7]))
    assert off[2] - off[1] == 3  # the straight strand is not cut
    b = pts[off[0]:off[1]]
    for p in bent:  # every control point is on the refined curve
        assert np.min(np.linalg.norm(b - p, axis=1)) < 1e-12
    d = np.diff(b, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    turn = np.degrees(np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=1), -1, 1)))
    # Seven pieces for the 90 degrees (ends' tangents 15 apart, the middle's 30), none turning by 20.
    assert len(b) == 8 and turn.max() < 20.0
    # Between its points the curve bulges out of the chords towards the circle.
    assert np.all(np.linalg.norm(b[:, :2], axis=1) > 0.98)
    assert np.all(np.diff(rad[off[0]:off[1]]) > 0)  # the radius on the same basis, monotone here
