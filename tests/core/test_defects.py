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


# ---- shading normals: the white furnace with a smooth sphere ---------------

def smooth_sphere(mat_index, subdiv=1):
    """An icosphere (subdiv 1: 80 faces) with its vertex normals, and the
    largest angle between a shading and its face's geometric normal."""
    from scenes import icosphere
    v, f = icosphere(subdiv)
    n = v / np.linalg.norm(v, axis=1, keepdims=True)
    normals = n[f].reshape(-1, 9).astype(np.float32)
    ng = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    tilt = np.arccos(np.clip(np.einsum("fk,fvk->fv", ng, n[f]), -1, 1)).max()
    return (v, f, mat_index), normals, float(tilt)


def furnace_bands(img, bands=8):
    """The sphere's pixels (alpha is 1 everywhere: the world is seen) in
    rings by distance from the image centre, rim last."""
    h, w = img.shape[:2]
    y, x = np.mgrid[0:h, 0:w]
    r = np.hypot(x + 0.5 - w / 2, y + 0.5 - h / 2) / (w / 2)
    return r, [(r >= a) & (r < b) for a, b in zip(np.linspace(0, 1, bands + 1)[:-1], np.linspace(0, 1, bands + 1)[1:])]


def render_with_noise(scene, res, spp, seeds=(1, 2)):
    """The mean image of two seeds and its per-pixel variance from them."""
    imgs = []
    for seed in seeds:
        imgs.append(render(scene(seed), res, res, spp)[..., 0].astype(np.float64))
    a, b = imgs
    return (a + b) / 2, (a - b) ** 2 / 4  # variance of the mean of two


def _furnace(material_row, res, spp, max_bounces, world=0.5):
    part, normals, tilt = smooth_sphere(0)

    def scene(seed):
        return build([part], [material_row], camera=camera_looking_down(3.0, 0.36), world=(world,) * 3,
                     size=(res, res), max_bounces=max_bounces, seed=seed, normals=normals)
    return scene, tilt


def _assert_furnace_bands(mean, var, world, lower_loss):
    """Every ring's mean within noise of the world, allowing below it at most
    `lower_loss` (the rays a shading normal sends under the geometric
    surface, which Cycles loses alike); never above it (no energy made)."""
    _, rings = furnace_bands(mean)
    z = sidak_z(0.01, 2 * len(rings))
    for k, ring in enumerate(rings):
        m, se = mean[ring].mean(), math.sqrt(var[ring].sum()) / ring.sum() + 1e-7
        assert m < world + z * se, f"ring {k}: {m} above the world {world} (se {se})"
        assert m > world * (1 - lower_loss) - z * se, f"ring {k}: {m} below the world {world} (se {se})"


def test_smooth_lambert_sphere_in_a_white_furnace_has_no_dark_rim():
    """A white Lambert sphere of 80 smooth-shaded faces in a uniform world:
    where the view is below the interpolated normal the BSDF returned 0, a
    dark rim (25 of 4936 pixels below 0.4 at 80 x 80). As Cycles, the
    Lambert lobe is evaluated and sampled about the shading normal whatever
    the view's side, and a direction under the geometric surface is lost:
    at most the cosine-weighted share of the hemisphere beyond a plane
    tilted by the largest shading-normal tilt d, (1 - cos d) / 2 (the
    projected disk outside an ellipse of semi-axis cos d, on one side)."""
    scene, tilt = _furnace(material([(_core.LOBE_LAMBERT, (1, 1, 1), 0, 1)]), 80, 32, 8)
    mean, var = render_with_noise(scene, 80, 32)
    loss = (1 - math.cos(tilt)) / 2
    assert (mean < 0.4).sum() == 0, f"{(mean < 0.4).sum()} dark pixels"
    _assert_furnace_bands(mean, var, 0.5, loss)


def test_smooth_glass_sphere_in_a_white_furnace_makes_no_energy():
    """The same sphere of IOR 1.5 glass, shaded about Cycles' valid-reflection
    normal: a delta lobe has weight 1 per event and directions on the wrong
    geometric side are lost, so no ring can rise above the world. (Its rim
    against Cycles' is tests/blender/test_defects_vs_cycles.py's.)"""
    scene, _ = _furnace(material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)]), 80, 32, 64)
    mean, var = render_with_noise(scene, 80, 32)
    z = sidak_z(0.01, 8)
    _, rings = furnace_bands(mean)
    for k, ring in enumerate(rings):
        m, se = mean[ring].mean(), math.sqrt(var[ring].sum()) / ring.sum() + 1e-7
        assert m < 0.5 + z * se, f"ring {k}: {m} above the world (se {se})"


# ---- glass resting on a floor -----------------------------------------------

def _cube(z0, s=0.5):
    v = np.array([(x, y, z) for x in (-s, s) for y in (-s, s) for z in (z0, z0 + 2 * s)], np.float32)
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, np.array([tri for a, b, c, d in faces for tri in ((a, b, c), (a, c, d))], np.int32)


def test_glass_resting_on_a_floor_renders_as_glass_touching_it():
    """A glass cube whose bottom face lies in a diffuse floor's plane renders
    as the cube sunk 1 mm into the floor (the floor touching the glass):
    blockwise within the noise of two seeds each. Before, the coin toss
    between the coincident faces and the refracted ray's miss of the floor
    at t = 0 made the front face's view of the contact up to 0.1 brighter
    (the world under the floor seen)."""
    from kajiya_test_util import block_z
    from scenes import look_at
    glass = material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)])
    fv, ft = quad(-5, 5, -5, 5, 0.0)
    cam = look_at((0, -2.4, 1.8), (0, 0, 0.3), half=0.3)
    images = {}
    for lift in (0.0, -0.001):
        cv, ct = _cube(lift)
        for seed in (1, 2):
            scene = build([(fv, ft, 0), (cv, ct, 1)], [diffuse(0.5), glass], camera=cam, world=(1, 1, 1),
                          size=(32, 32), max_bounces=8, seed=seed)
            images[lift, seed] = render(scene, 32, 32, 128)
    z, m_rest, m_sunk = block_z(images[0.0, 1], images[0.0, 2], images[-0.001, 1], images[-0.001, 2], 4,
                                rel_floor=1e-3)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < sidak_z(0.01, z.size), (worst, m_rest[worst], m_sunk[worst], z[worst])
