"""Light and shadow linking in the core (Scene's light_links): a floor in
receiver set 1 under two point lights, one linked to set 1 only, one to set
0 only: the floor gets the first one's irradiance alone (the shadow ray's
choice between them is the only noise). A slab between floor and lamp blocks it only if its blocker set is
in the lamp's shadow mask. Bad buffers are refused."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, floor, light_row, quad, render

ALL = (1 << 64) - 1
Z = sidak_z(0.01, 2)


def links(tri_sets, masks):
    return (np.ascontiguousarray(np.array(tri_sets, np.uint8).ravel()),
            np.ascontiguousarray(np.array(masks, np.uint64).reshape(-1, 2)).view(np.uint8).ravel())


def lamp(intensity, height, entry):
    row = light_row(_core.LIGHT_POINT, (intensity,) * 3, p=(0, 0, height))
    row[16] = 256 * entry
    return row


def floor_value(parts_sets, masks, lights, slab=False, samples=64):
    """The floor's radiance under the camera: mean and standard error of
    16 x 16 i.i.d. pixels."""
    fv, ft = floor()
    parts = [(fv, ft, 0)]
    if slab:
        sv, st = quad(-0.5, 0.5, -0.5, 0.5, 1.0)
        parts.append((sv, st, 0))
    tri_sets = [parts_sets[i] for i, (_, t, _) in enumerate(parts) for _ in range(len(t))]
    scene = build(parts, [diffuse(1.0)], lights=lights, camera=camera_looking_down(0.5, 1e-6), max_bounces=0,
                  size=(16, 16),
                  light_links=links(tri_sets, masks))
    img = render(scene, 16, 16, samples)[..., 0].ravel().astype(np.float64)
    return img.mean(), img.std(ddof=1) / math.sqrt(img.size)


def test_a_lamp_lights_only_its_receivers():
    # Entry 1 lights set 1 only, entry 2 set 0 only.
    masks = [(ALL, ALL), (1 << 1, ALL), (1 << 0, ALL)]
    for sets, intensity in (((1, 0, 0), 4.0), ((0, 0, 0), 7.0)):
        mean, se = floor_value([sets], masks, [lamp(4.0, 2.0, 1), lamp(7.0, 2.0, 2)])
        expected = intensity / 4.0 / math.pi  # I / h^2 / pi
        assert abs(mean - expected) < Z * se + 1e-5 * expected, (mean, expected, se)


@pytest.mark.parametrize("blocks", [True, False])
def test_only_blockers_cast_the_shadow(blocks):
    # The slab is in blocker set 1; entry 1's shadow mask holds set 1 or not.
    masks = [(ALL, ALL), (ALL, (1 << 1) if blocks else (1 << 0))]
    mean, se = floor_value([(0, 0, 0), (0, 1, 0)], masks, [lamp(4.0, 2.0, 1)], slab=True)
    assert mean == 0.0 if blocks else abs(mean - 1.0 / math.pi) < 1e-5, mean


def test_bad_links_are_refused():
    fv, ft = floor()
    with pytest.raises(ValueError):  # 3 bytes a triangle
        build([(fv, ft, 0)], [diffuse(1.0)], light_links=links([(0, 0)], [(ALL, ALL)]))
    with pytest.raises(ValueError):  # entry past the table
        build([(fv, ft, 0)], [diffuse(1.0)], light_links=links([(0, 0, 3)] * 2, [(ALL, ALL)]))
    with pytest.raises(ValueError):  # a lamp naming an entry past the table
        build([(fv, ft, 0)], [diffuse(1.0)], lights=[lamp(1.0, 1.0, 2)], light_links=links([(0, 0, 0)] * 2, [(ALL, ALL)]))
