"""Light transport through the core, without Blender: furnace tests,
estimator variants that must agree, the environment, caustic sampling."""

import math

import numpy as np
import pytest

import _core
from kajiya_test_util import sidak_z
from scenes import (build, camera_looking_down, cornell_like, diffuse, emitter, icosphere, light_row, material, quad,
                    render)

Z = sidak_z(0.01, 18 + 9)


def sphere_part(mat_index, radius=1.0, centre=(0, 0, 0), subdiv=3):
    v, f = icosphere(subdiv)
    return (v * radius + np.array(centre, np.float32)).astype(np.float32), f, mat_index


def front_camera(distance=3.0, half=0.45):
    """Looks down -Z from +Z at the origin: the sphere fills the middle."""
    return camera_looking_down(distance, half)


FURNACE = {
    "lambert": material([(_core.LOBE_LAMBERT, (1, 1, 1), 0, 1)]),
    "mirror": material([(_core.LOBE_MIRROR, (1, 1, 1), 0, 1)]),
    "glass_ior_1": material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.0)]),
    "phong_n0": material([(_core.LOBE_PHONG, (1, 1, 1), 0, 1)]),
}


@pytest.mark.parametrize("name", ["lambert", "mirror", "glass_ior_1"])
def test_white_furnace_is_exactly_the_world(name):
    """A lossless convex object in a uniform world vanishes: with BSDF
    sampling only (a constant world is not light-sampled) every path carries
    weight 1, so every pixel equals the world to float rounding."""
    scene = build([sphere_part(0)], [FURNACE[name]], camera=front_camera(), world=(0.5, 0.5, 0.5),
                  size=(16, 16), max_bounces=8)
    img = render(scene, 16, 16, 8)
    np.testing.assert_allclose(img[..., :3], 0.5, rtol=1e-5)


def test_glass_furnace_within_noise():
    """IOR 1.5 glass in a uniform world: Fresnel splits paths, but the mean
    is the world. Russian roulette never follows a delta bounce, so only the
    paths cut at Max Bounces lose energy: near the rim, where Fresnel
    reflection inside the ball is nearly total, they bounce for long (at 64
    bounces the mean was 0.13% low, 5 standard errors): 1024 makes that loss
    negligible."""
    scene = build([sphere_part(0)], [material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)])],
                  camera=front_camera(half=0.3), world=(0.5, 0.5, 0.5), size=(16, 16), max_bounces=1024)
    img = render(scene, 16, 16, 64)[..., 0].ravel().astype(np.float64)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    assert abs(mean - 0.5) < Z * se + 1e-6, (mean, se)


def test_paths_through_glass_are_never_rouletted():
    """Russian roulette never follows a delta bounce (integrator.c,
    RR_START_BOUNCE): a white glass ball in a uniform world then gives every
    pixel exactly the world (each path's weight is 1 through Fresnel-chosen
    reflections and refractions), where a roulette after glass bounces
    spreads pixels by 1/q (measured: up to 0.06 from the world with the
    former rule, 0.15 from the third bounce on; 6e-8 without it)."""
    scene = build([sphere_part(0)], [material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)])],
                  camera=front_camera(half=0.3), world=(0.5, 0.5, 0.5), size=(16, 16), max_bounces=1024)
    img = render(scene, 16, 16, 64)
    np.testing.assert_allclose(img[..., :3], 0.5, rtol=1e-5)


def test_phong_n0_loses_energy_but_never_gains():
    scene = build([sphere_part(0)], [FURNACE["phong_n0"]], camera=front_camera(), world=(0.5, 0.5, 0.5),
                  size=(16, 16), max_bounces=8)
    img = render(scene, 16, 16, 64)
    assert np.all(np.isfinite(img))
    assert img[..., :3].mean() < 0.5


def inside_sphere(rho, le, max_bounces, **kw):
    """Camera inside a closed sphere that is diffuse with albedo rho and
    emits le: L = le sum_k rho^k over the path's scattering events. Cycles
    (and so Kajiya) counts bounces after the first hit, whose direct light is
    bounce 0: D bounces are D + 1 scattering events, L = le (1 - rho^(D+2)) /
    (1 - rho) (pbrt's depth D + 1)."""
    mat = material([(_core.LOBE_LAMBERT, (rho,) * 3, 0, 1)], emission=(le,) * 3)
    cam = np.array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, -0.5, 0.5, -0.5, 0.5, 1e-3, 1e6], np.float32)
    return build([sphere_part(0, radius=2.0, subdiv=2)], [mat], camera=cam, size=(8, 8),
                 max_bounces=max_bounces, **kw)


@pytest.mark.parametrize("use_mis", [True, False])
@pytest.mark.parametrize("bounces", [0, 3, 64])
def test_inside_an_emitting_diffuse_sphere(use_mis, bounces):
    rho, le = 0.5, 1.0
    img = render(inside_sphere(rho, le, bounces, use_mis=use_mis), 8, 8, 256)[..., 0].ravel()
    expected = le * (1 - rho ** (bounces + 2)) / (1 - rho)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    # The faceted sphere is not quite a sphere, but the closed-form holds for
    # any closed diffuse enclosure of uniform albedo and emission.
    assert abs(mean - expected) < Z * se + 1e-4 * expected, (mean, expected, se)


def two_sample_z(a, b):
    a, b = a.ravel().astype(np.float64), b.ravel().astype(np.float64)
    return (a.mean() - b.mean()) / math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)


def glossy_under_small_light(exponent=50.0, light_half=0.1, **kw):
    floor_v, floor_t = quad(-5, 5, -5, 5, 0.0)
    light_v, light_t = quad(-light_half, light_half, -light_half, light_half, 1.0)
    mats = [material([(_core.LOBE_LAMBERT, (0.3,) * 3, 0, 1), (_core.LOBE_PHONG, (0.6,) * 3, exponent, 1)]),
            emitter(20.0)]
    cam = np.array([1, 0, 0, 0, 0, 0.8, -0.6, -1.5, 0, 0.6, 0.8, 1.0, -0.4, 0.4, -0.4, 0.4, 1e-3, 1e6], np.float32)
    return build([(floor_v, floor_t, 0), (light_v, light_t, 1)], mats, camera=cam, world=(0.05, 0.05, 0.05),
                 size=(16, 16), max_bounces=2, **kw)


def test_mis_and_the_plain_estimator_give_the_same_image():
    a = render(glossy_under_small_light(use_mis=True, seed=1), 16, 16, 64)
    b = render(glossy_under_small_light(use_mis=False, seed=2), 16, 16, 64)
    assert abs(two_sample_z(a[..., 0], b[..., 0])) < Z
    # ... and on a sharp glossy floor under a large light, where shadow rays
    # rarely land in the lobe, MIS is much the less noisy of the two.
    sharp = dict(exponent=5000.0, light_half=1.0)
    pairs = [[render(glossy_under_small_light(use_mis=m, seed=s, **sharp), 16, 16, 16) for s in (7, 8)]
             for m in (True, False)]
    noise = [np.mean((x - y) ** 2) for x, y in pairs]
    assert noise[0] < 0.5 * noise[1], noise


def test_shadow_rays_are_stratified_over_each_light():
    """The shadow rays that choose one of two lamps are a stratified subset
    of the pixel's points, so the points on each lamp are stratified too:
    at 64 spp the variance is 1.3-1.6% of an independent estimate's (1 spp
    variance / 64; measured over seeds 1..17). With the choice drawn from a
    dimension of its own, the points on each lamp were a random subset:
    4.9%. The bound sits between the two, each ~2x away (a variance from
    1024 pixels is good to ~5%)."""
    v, t = quad(-5, 5, -5, 5, 0.0)
    lamps = [light_row(_core.LIGHT_RECT, (5, 5, 5), p=(-0.8, 0, 1.0), u=(0.5, 0, 0), v=(0, -0.5, 0)),
             light_row(_core.LIGHT_RECT, (5, 5, 5), p=(1.5, 0.5, 0.6), u=(0.4, 0, 0), v=(0, -0.4, 0))]

    def pixels(spp, seed):
        scene = build([(v, t, 0)], [diffuse(0.5)], lights=lamps, camera=camera_looking_down(1.0, 1e-4),
                      size=(32, 32), max_bounces=0, use_mis=False, seed=seed)
        return render(scene, 32, 32, spp)[..., 0].ravel().astype(np.float64)

    reduction = pixels(64, 2).var(ddof=1) * 64 / pixels(1, 1).var(ddof=1)
    assert reduction < 0.025, reduction


def test_bsdf_rays_are_stratified_over_each_lobe():
    """A Lambert plus Phong material (Principled's diffuse and specular
    layers) under a white world, found by BSDF rays alone: the rays that
    choose a lobe are a stratified subset of the pixel's points, so at 64
    spp the variance is 0.6% of an independent estimate's (three seeds).
    With the lobe chosen in a dimension of its own it was 70-77%: the
    choice threw the stratification away."""
    v, t = quad(-5, 5, -5, 5, 0.0)
    m = material([(_core.LOBE_LAMBERT, (0.4,) * 3, 0, 1), (_core.LOBE_PHONG, (0.4,) * 3, 20, 1)])

    def pixels(spp, seed):
        scene = build([(v, t, 0)], [m], camera=camera_looking_down(1.0, 1e-4), world=(1, 1, 1), size=(32, 32),
                      max_bounces=0, seed=seed)
        return render(scene, 32, 32, spp)[..., 0].ravel().astype(np.float64)

    reduction = pixels(64, 2).var(ddof=1) * 64 / pixels(1, 1).var(ddof=1)
    assert reduction < 0.05, reduction


def test_branching_reflection_rays_do_not_change_the_image():
    a = render(glossy_under_small_light(branch_rays=1, seed=5), 16, 16, 64)
    b = render(glossy_under_small_light(branch_rays=4, seed=6), 16, 16, 16)
    assert abs(two_sample_z(a[..., 0], b[..., 0])) < Z


# ---- environment -------------------------------------------------------------

def sun_sky(width=256, height=128, sun_dir=(0.3, 0.2, 0.93), sun_radiance=2000.0, sun_radius_deg=2.0):
    """An equirect sky with a small bright sun: (pixels, irradiance on +Z)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    phi = math.pi - 2 * math.pi * uu
    theta = math.pi * (1 - vv)
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    sky = 0.2 + 0.3 * np.clip(d[..., 2], 0, 1)
    s = np.array(sun_dir) / np.linalg.norm(sun_dir)
    sun = (d @ s) > math.cos(math.radians(sun_radius_deg))
    rad = sky + sun * sun_radiance
    pixels = np.repeat(rad[..., None], 3, axis=2).astype(np.float32)
    # Irradiance on an upward plane by quadrature over the texels (the
    # renderer's bilinear lookup smooths the sun's edge: a small error).
    d_omega = (2 * math.pi / width) * (math.pi / height) * np.sin(theta)
    irradiance = float(np.sum(rad * np.clip(d[..., 2], 0, None) * d_omega))
    return pixels, irradiance


def test_environment_irradiance_with_importance_sampling():
    pixels, E = sun_sky()
    h, w = pixels.shape[:2]
    v, t = quad(-5, 5, -5, 5, 0.0)
    scene = build([(v, t, 0)], [diffuse(0.5)], camera=camera_looking_down(1.0, 1e-4), size=(8, 8),
                  max_bounces=0, environment=(1, w, h, pixels.reshape(-1)))
    img = render(scene, 8, 8, 256)[..., 0].ravel().astype(np.float64)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    expected = 0.5 / math.pi * E
    assert abs(mean - expected) < Z * se + 0.01 * expected, (mean, expected, se)
    # The sun does not firefly. BSDF rays alone would find it with probability
    # ~1e-3 a sample: a relative spread near 2 at 256 spp; importance
    # sampling measured 0.05 here.
    assert img.std() / mean < 0.1


def test_cubemap_of_a_constant_sky_is_the_constant_world():
    size = 8
    faces = np.full((6 * size * size, 3), 0.7, np.float32)
    v, t = quad(-5, 5, -5, 5, 0.0)
    scene = build([(v, t, 0)], [diffuse(0.5)], camera=camera_looking_down(1.0, 1e-4), size=(8, 8),
                  max_bounces=0, environment=(2, size, 6 * size, faces.reshape(-1)))
    img = render(scene, 8, 8, 256)[..., 0].ravel().astype(np.float64)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    # E = pi L on an upward plane; L_o = rho / pi * E = rho L.
    assert abs(mean - 0.5 * 0.7) < Z * se + 1e-4, (mean, se)


def test_world_share_of_shadow_rays_is_by_power():
    """An image world and a light split the shadow rays by power: the world's
    is its radiance through the scene's cross-section (pi r^2 x 4 pi L for a
    constant L; r = half the scene box's diagonal), the light's pi A L."""
    L_world, L_light, (w, h) = 0.7, 50.0, (64, 32)
    v, t = quad(-5, 5, -5, 5, 0.0)
    env = (1, w, h, np.full(w * h * 3, L_world, np.float32))
    rect = light_row(_core.LIGHT_RECT, (L_light,) * 3, p=(0, 0, 3), u=(0.25, 0, 0), v=(0, -0.5, 0))
    r2 = 50.0  # (sqrt(10^2 + 10^2) / 2)^2
    world, light = math.pi * r2 * 4 * math.pi * L_world, math.pi * 0.5 * L_light
    scene = build([(v, t, 0)], [diffuse(0.5)], lights=[rect], environment=env)
    # The map's midpoint quadrature of sin(theta) is exact to ~(pi / h)^2 / 24.
    assert scene.stats()["world_select"] == pytest.approx(world / (world + light), rel=1e-3)
    assert build([(v, t, 0)], [diffuse(0.5)], environment=env).stats()["world_select"] == 1.0
    assert build([(v, t, 0)], [diffuse(0.5)], lights=[rect], world=(1, 1, 1)).stats()["world_select"] == 0.0


@pytest.mark.parametrize("sun_strength", [0.3, 30.0])
def test_environment_and_a_sun_add_up_whatever_their_share(sun_strength):
    """A smooth sky and a sun over a Lambert plane: E = E_sky + E_sun cos,
    whether the sky takes most shadow rays (0.3: ~0.9 of them) or few (30:
    ~0.1). BSDF rays that find the sky weigh themselves against the same
    share the shadow rays used; a mismatch (a fixed 1/2 there) measured
    +12% and -0.4% (the tolerance is ~0.3%)."""
    pixels, E = sun_sky(sun_radiance=0.0)
    h, w = pixels.shape[:2]
    v, t = quad(-5, 5, -5, 5, 0.0)
    d = np.array((-0.5, 0.3, 0.8))
    d /= np.linalg.norm(d)
    sun = light_row(_core.LIGHT_SUN, (sun_strength,) * 3, u=d)
    sun[14] = 0.0  # a delta sun (half angle 0): colour is its irradiance
    scene = build([(v, t, 0)], [diffuse(0.5)], lights=[sun], camera=camera_looking_down(1.0, 1e-4), size=(8, 8),
                  max_bounces=0, environment=(1, w, h, pixels.reshape(-1)))
    share = scene.stats()["world_select"]
    img = render(scene, 8, 8, 256)[..., 0].ravel().astype(np.float64)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    expected = 0.5 / math.pi * (E + sun_strength * d[2])
    assert abs(mean - expected) < Z * se + 1e-3 * expected, (mean, expected, se, share)


# ---- caustics ------------------------------------------------------------------

def caustic_scene(fraction, seed):
    """A glass ball lens (r 0.3, 2 above a diffuse floor) under a small light
    (0.4 wide at 6): the floor point under it is in the ball's shadow and lit
    only through the glass, a caustic that BSDF rays rarely find (the ball
    covers 2% of the cosine-weighted hemisphere)."""
    floor_v, floor_t = quad(-6, 6, -6, 6, 0.0)
    light_v, light_t = quad(-0.2, 0.2, -0.2, 0.2, 6.0)
    glass = sphere_part(1, radius=0.3, centre=(0, 0, 2.0), subdiv=4)
    mats = [diffuse(0.8), material([(_core.LOBE_DIELECTRIC, (1, 1, 1), 0, 1.5)]), emitter(200.0)]
    return build([(floor_v, floor_t, 0), glass, (light_v, light_t, 2)], mats,
                 camera=camera_looking_down(0.01, 0.02), size=(8, 8), max_bounces=8, seed=seed,
                 caustic_targets=np.array([[0, 0, 2.0, 0.303]], np.float32), caustic_fraction=fraction)


def caustic_pixels(fraction, seed0):
    """1024 i.i.d. estimates (8x8 pixels of one tiny patch, 16 seeds) at 64 spp."""
    return np.concatenate([render(caustic_scene(fraction, seed0 + k), 8, 8, 64)[..., 0].ravel()
                           for k in range(16)]).astype(np.float64)


def test_caustic_sampling_is_unbiased_and_reduces_the_variance():
    plain, aimed = caustic_pixels(0.0, 1), caustic_pixels(0.5, 101)
    assert plain.mean() > 0.0 and aimed.mean() > 0.0
    assert abs(two_sample_z(plain, aimed)) < Z
    # Measured here: the variance falls 25x at equal samples, for 1.3x the rays.
    assert aimed.var() < 0.2 * plain.var(), (aimed.var(), plain.var())


# ---- estimators that must agree, and converge at the Monte Carlo rate -----------

def test_light_only_bsdf_only_and_mis_give_the_same_image():
    """Shadow rays alone (the thesis's plain estimator), BSDF rays alone
    (shadow_rays = 0) and their MIS combination estimate one image."""
    images = {name: render(glossy_under_small_light(light_half=0.3, seed=seed, **kw), 16, 16, 256)[..., 0]
              for name, seed, kw in [("light", 11, dict(use_mis=False)), ("bsdf", 12, dict(shadow_rays=0)),
                                     ("mis", 13, dict(use_mis=True))]}
    for a, b in [("light", "bsdf"), ("light", "mis"), ("bsdf", "mis")]:
        assert abs(two_sample_z(images[a], images[b])) < Z, (a, b)


# ---- lights some kinds of ray do not see (Object > Visibility > Ray Visibility) ----

VIS_CAMERA, VIS_DIFFUSE, VIS_GLOSSY, VIS_ALL = 1, 2, 4, 31


def lamp(hidden, radiance=20.0, half=0.3):
    row = light_row(_core.LIGHT_RECT, (radiance,) * 3, p=(0, 0, 1), u=(half, 0, 0), v=(0, -half, 0))
    row[16] = hidden
    return row


def glossy_floor_under_a_lamp(hidden, **kw):
    """A Lambert + Phong floor under a rectangle lamp, direct light only, a
    black world: the image is the lamp's light through the lobes it lights."""
    floor_v, floor_t = quad(-5, 5, -5, 5, 0.0)
    mats = [material([(_core.LOBE_LAMBERT, (0.3,) * 3, 0, 1), (_core.LOBE_PHONG, (0.6,) * 3, 50.0, 1)])]
    cam = np.array([1, 0, 0, 0, 0, 0.8, -0.6, -1.5, 0, 0.6, 0.8, 1.0, -0.4, 0.4, -0.4, 0.4, 1e-3, 1e6], np.float32)
    return build([(floor_v, floor_t, 0)], mats, lights=[lamp(hidden)], camera=cam, size=(16, 16), max_bounces=0,
                 **kw)


def test_a_lamp_hidden_from_some_rays_lights_only_the_other_lobes():
    """Hidden from glossy rays, a lamp lights the diffuse lobe only, hidden
    from diffuse rays the glossy one only (Cycles' SHADER_EXCLUDE_* and
    light_visibility_correction): the two images add up to the lamp seen by
    both, hidden from both it lights nothing, and shadow rays alone, BSDF
    rays alone and MIS estimate each the same image (the BSDF rays' share of
    the visible lobes matches the shadow rays' evaluation of them)."""
    def mean_se(img):
        x = img.ravel().astype(np.float64)
        return x.mean(), x.var(ddof=1) / x.size
    means = {}
    for hidden in (0, VIS_DIFFUSE, VIS_GLOSSY):
        images = {name: render(glossy_floor_under_a_lamp(hidden, seed=seed, **kw), 16, 16, 256)[..., 0]
                  for name, seed, kw in [("light", 21, dict(use_mis=False)), ("bsdf", 22, dict(shadow_rays=0)),
                                         ("mis", 23, dict(use_mis=True))]}
        for a, b in [("light", "bsdf"), ("light", "mis")]:
            assert abs(two_sample_z(images[a], images[b])) < Z, (hidden, a, b)
        means[hidden] = mean_se(images["mis"])
    (m0, v0), (md, vd), (mg, vg) = means[0], means[VIS_DIFFUSE], means[VIS_GLOSSY]
    assert md > 0.1 * m0 and mg > 0.1 * m0  # both lobes matter here
    assert abs(md + mg - m0) < Z * math.sqrt(v0 + vd + vg), (md, mg, m0)
    both = render(glossy_floor_under_a_lamp(VIS_DIFFUSE | VIS_GLOSSY), 16, 16, 16)
    assert not both[..., :3].any()


def test_a_lamp_hidden_from_the_camera_is_not_seen_and_lights_as_before():
    up = np.array([1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0.5, -0.1, 0.1, -0.1, 0.1, 1e-3, 1e6], np.float32)
    floor_v, floor_t = quad(-5, 5, -5, 5, 0.0)

    def image(hidden, camera):
        scene = build([(floor_v, floor_t, 0)], [diffuse(0.5)], lights=[lamp(hidden, radiance=7.0)], camera=camera,
                      size=(8, 8), max_bounces=2, seed=4)
        return render(scene, 8, 8, 4)
    seen, hidden = image(0, up), image(VIS_CAMERA, up)
    np.testing.assert_allclose(seen[..., :3], 7.0, rtol=1e-6)  # the lamp fills the view
    assert not hidden[..., :3].any()  # nothing else above the camera: a black world
    down = camera_looking_down(0.5, 0.5)
    np.testing.assert_array_equal(image(0, down), image(VIS_CAMERA, down))


def test_a_lamp_that_casts_no_shadow_lights_through_an_occluder():
    """Light > Cast Shadow off: its shadow rays are never occluded, so with
    shadow rays alone (no MIS) a floor under an occluder is lit exactly as
    without it, while a lamp that casts shadows is blocked."""
    floor_v, floor_t = quad(-5, 5, -5, 5, 0.0)
    block_v, block_t = quad(-2, 2, -2, 2, 0.5)  # between the lamp and the floor, above the camera

    def image(flags, occluder):
        parts = [(floor_v, floor_t, 0)] + ([(block_v, block_t, 0)] if occluder else [])
        scene = build(parts, [diffuse(0.5)], lights=[lamp(flags)], camera=camera_looking_down(0.3, 0.2), size=(8, 8),
                      max_bounces=0, use_mis=False, seed=2)
        return render(scene, 8, 8, 8)
    open_sky = image(0, False)
    assert open_sky[..., :3].min() > 0 and not image(0, True)[..., :3].any()
    np.testing.assert_array_equal(image(16, True), open_sky)


def test_an_emissive_object_hidden_from_diffuse_rays_does_not_light_a_diffuse_floor():
    """Its triangles are lights that diffuse rays pass through and whose
    shadow rays light no diffuse lobe (the emitter's own object visibility,
    as Cycles' mesh lights): nothing reaches a Lambert floor. It used to be
    lit by the shadow rays' MIS share alone."""
    floor_v, floor_t = quad(-5, 5, -5, 5, 0.0)
    light_v, light_t = quad(-0.3, 0.3, -0.3, 0.3, 1.0, flip=True)
    flags = np.array([VIS_ALL] * 2 + [VIS_ALL & ~VIS_DIFFUSE] * 2, np.uint8)
    for kw in (dict(use_mis=True), dict(use_mis=False), dict(shadow_rays=0)):
        scene = build([(floor_v, floor_t, 0), (light_v, light_t, 1)], [diffuse(0.5), emitter(9.0)], size=(8, 8),
                      camera=camera_looking_down(0.5, 0.5), max_bounces=2, tri_flags=flags, **kw)
        assert not render(scene, 8, 8, 16)[..., :3].any(), kw


def test_a_world_hidden_from_some_rays_is_black_to_them():
    """World > Ray Visibility, as Cycles' background visibility: hidden from
    the camera it is black where the camera sees it (alpha 1) and lights the
    floor as before; hidden from diffuse rays, a constant world and an image
    world (its shadow rays too) light no Lambert floor; hidden from glossy
    rays, a Lambert floor is lit bit-identically."""
    floor_v, floor_t = quad(-5, 5, -5, 5, 0.0)
    pixels, _ = sun_sky(64, 32)
    env = (1, 64, 32, pixels.reshape(-1))
    sideways = np.array([1, 0, 0, 0, 0, 0, 1, -4, 0, -1, 0, 0.3, -0.5, 0.5, -0.5, 0.5, 1e-3, 1e6], np.float32)

    def image(hidden, camera, **kw):
        scene = build([(floor_v, floor_t, 0)], [diffuse(0.5)], camera=camera, world=(0.4, 0.5, 0.6), size=(8, 8),
                      max_bounces=2, seed=6, world_hidden=hidden, **kw)
        return render(scene, 8, 8, 8)
    down = camera_looking_down(0.5, 0.5)
    for kw in (dict(), dict(environment=env)):
        seen, hidden = image(0, sideways, **kw), image(VIS_CAMERA, sideways, **kw)
        # The same samples: those that saw the sky are black, the floor's the same.
        assert (hidden[..., :3] <= seen[..., :3]).all() and (hidden[..., 3] == 1).all()
        assert (hidden[..., :3].sum(-1) == 0).sum() >= 8 and (seen[..., :3].min() > 0)
        np.testing.assert_array_equal(image(VIS_CAMERA, down, **kw), image(0, down, **kw))
        np.testing.assert_array_equal(image(VIS_GLOSSY, down, **kw), image(0, down, **kw))
        assert image(0, down, **kw)[..., :3].min() > 0 and not image(VIS_DIFFUSE, down, **kw)[..., :3].any()


def test_disk_light_irradiance_on_its_axis():
    # A disk of radius r at height h: E = pi L r^2 / (r^2 + h^2).
    rho, radiance, r, h = 0.5, 3.0, 0.4, 1.2
    light = light_row(_core.LIGHT_ELLIPSE, (radiance,) * 3, p=(0, 0, h), u=(r, 0, 0), v=(0, -r, 0))
    v, t = quad(-9, 9, -9, 9, 0.0)
    scene = build([(v, t, 0)], [diffuse(rho)], lights=[light], camera=camera_looking_down(0.5, 1e-5),
                  max_bounces=0)
    img = render(scene, 8, 8, 256)[..., 0].ravel().astype(np.float64)
    mean, se = img.mean(), img.std(ddof=1) / math.sqrt(img.size)
    expected = rho / math.pi * math.pi * radiance * r * r / (r * r + h * h)
    assert abs(mean - expected) < Z * se, (mean, expected, se)


def test_convex_lambert_object_in_a_constant_world_is_rho_times_the_world():
    scene = build([sphere_part(0)], [diffuse(0.35)], camera=front_camera(half=0.1), world=(0.8, 0.8, 0.8),
                  size=(16, 16), max_bounces=4)
    np.testing.assert_allclose(render(scene, 16, 16, 4)[..., :3], 0.35 * 0.8, rtol=1e-5)


def test_rmse_falls_at_least_as_one_over_root_spp():
    """log RMSE against a 64x better reference falls with slope at most
    -0.45 in log spp: a plateau would be bias. The scrambled Sobol' points
    (rng.h) fall faster than Monte Carlo's -0.5 (-0.63 measured here, with
    lights sampled by solid angle); steeper than -0.9 would be more than
    randomised QMC gives a discontinuous path integrand, a broken estimator."""
    spps = [4, 16, 64, 256]
    ref = render(cornell_like(seed=99), 24, 24, 16384)[..., :3]
    rmse = [math.sqrt(np.mean((render(cornell_like(seed=s), 24, 24, n)[..., :3] - ref) ** 2))
            for s, n in enumerate(spps)]
    slope = np.polyfit(np.log(spps), np.log(rmse), 1)[0]
    assert -0.9 < slope < -0.45, (slope, rmse)
