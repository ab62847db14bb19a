"""Issue 22's defects of the core, each reproduced by the scene that showed
it: MIS weights of huge pdfs, the Sobol' index past 2^32, colours above 1,
lamps beyond the far clip, shading normals below the view, glass resting on
a floor."""

import math

import numpy as np

import _core
from kajiya_test_util import sidak_z
from scenes import build, camera_looking_down, diffuse, emitter, material, quad, render


def test_mis_weight_of_a_huge_light_pdf_is_not_nan():
    """A triangle light of area 5e-21 at height 1 has a shadow-ray pdf of
    ~2e20: its square overflows float, and the power heuristic's
    a^2 / (a^2 + b^2) was inf / inf, NaN, so every sample was dropped. The
    ratio form gives weight 1 (the BSDF ray cannot find the light), and the
    floor below gets the point-light irradiance L A cos^2 / d^2."""
    s = 1e-10
    light = (np.array([(-s, -s, 1.0), (s, -s, 1.0), (0.0, s, 1.0)], np.float32),
             np.array([(0, 2, 1)], np.int32))  # faces down
    v, t = quad(-0.05, 0.05, -0.05, 0.05, 0.0)
    radiance = 1e20
    scene = build([(v, t, 0), light + (1,)], [diffuse(0.5), emitter(radiance)],
                  camera=camera_looking_down(0.5, 0.01, clip_start=1e-3), size=(4, 4), max_bounces=0, use_mis=True)
    out = np.empty((4, 4, 4), np.float32)
    st = scene.render_tile(0, 0, 4, 4, 0, 8, out)
    assert st["nonfinite"] == 0, st
    area = 0.5 * (2 * s) * (2 * s)
    expected = 0.5 / math.pi * radiance * float(np.float32(area))  # d = 1, cos = 1 at the centre
    # The view spans +-0.01 around the centre: cos^4 falls by at most 4e-4.
    np.testing.assert_allclose(out[..., :3], expected, rtol=2e-3)


def _camera_down(height, half, clip_end):
    cam = camera_looking_down(height, half)
    cam[17] = clip_end
    return cam


def test_camera_rays_do_not_see_lamps_beyond_the_far_clip():
    """A camera ray ends at clip_end, as Cycles' does: an area lamp (and an
    emissive triangle) 5 below a camera whose far clip is 3 are not seen,
    the world behind them is; with the clip at 6 both are. The lamp was
    seen through the clip (4.25 where the world's 0.25 was due)."""
    from scenes import light_row
    lamp = light_row(_core.LIGHT_RECT, (4.0,) * 3, p=(0.5, 0, 0), u=(0.4, 0, 0), v=(0, 0.4, 0))  # faces +z
    v, t = quad(-0.9, -0.1, -0.4, 0.4, 0.0)
    for clip_end, seen in ((3.0, False), (6.0, True)):
        scene = build([(v, t, 0)], [emitter(4.0)], lights=[lamp], camera=_camera_down(5.0, 0.2, clip_end),
                      world=(0.25, 0.25, 0.25), size=(8, 8), max_bounces=0)
        img = render(scene, 8, 8, 4)[..., :3]
        left, right = img[3:5, 1:3], img[3:5, 5:7]  # the triangles' and the lamp's pixels
        np.testing.assert_allclose(left, 4.0 if seen else 0.25, rtol=1e-5,
                                   err_msg=f"emissive triangle, clip_end {clip_end}")
        # A lamp is transparent (as in Cycles): the world behind it adds.
        np.testing.assert_allclose(right, 4.25 if seen else 0.25, rtol=1e-5, err_msg=f"area lamp, clip_end {clip_end}")
