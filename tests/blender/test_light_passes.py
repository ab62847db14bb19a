"""Cycles' light passes (Emission, Environment, Diffuse / Glossy /
Transmission Direct, Indirect and Color) and the data passes Mist, Ambient
Occlusion, Position and UV: their sum against Combined, each against
Cycles' pass or a closed form, and their cost when off."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import record_films_and_tiles, sidak_z
from test_passes import render_pass, uv_sphere

LIGHT = ("Diffuse", "Glossy", "Transmission")


def mixed_scene(bpy, res=24, samples=16):
    """A diffuse floor and wall, a glossy metal sphere, a glass sphere and pane, an
    emissive panel and a world: every light pass has something."""
    scene = bscenes.empty(bpy, res=res, samples=samples)
    bscenes.camera(bpy, scene, location=(0, -6, 1), lens=35.0)
    bscenes.world(bpy, scene, color=(0.5, 0.6, 0.7))
    bscenes.plane(bpy, scene, "Floor", 12.0, -1.0, bscenes.diffuse(bpy, (0.8, 0.5, 0.3), "Orange"))
    bscenes.mesh(bpy, scene, "Wall", [(-6, 3, -1), (6, 3, -1), (6, 3, 5), (-6, 3, 5)], [(0, 1, 2, 3)],
                 bscenes.diffuse(bpy, (0.4, 0.5, 0.4), "Grey"))
    metal = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfGlossy", Roughness=0.3,
                                                     Color=(0.9, 0.8, 0.6, 1.0)), "Metal")
    uv_sphere(bpy, scene, "Metal", 0.8, (-1.2, 0.0, -0.2), metal)
    glass = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfGlass", Roughness=0.0), "Glass")
    uv_sphere(bpy, scene, "Glass", 0.8, (1.2, 0.0, -0.2), glass)
    # A pane of glass, one face: light through it is reached at the first
    # bounce, Transmission Direct (through the sphere it is indirect).
    bscenes.mesh(bpy, scene, "Pane", [(0.2, -2, -1), (2.5, -2, -1), (2.5, -2, 2.5), (0.2, -2, 2.5)],
                 [(0, 1, 2, 3)], glass)
    bscenes.mesh(bpy, scene, "Panel", [(-1, 2.5, 3), (1, 2.5, 3), (1, 1, 3), (-1, 1, 3)], [(0, 1, 2, 3)],
                 bscenes.emission(bpy, 4.0))
    return scene


ALL_LIGHT = ["Emission", "Environment"] + [f"{k} {p}" for k in LIGHT for p in ("Direct", "Indirect", "Color")]


def core_render(bpy, names, res, samples, seed=0, **settings):
    """Renders the current scene through the core directly, into a Film with
    the named passes: (film, rgba, {name: pass})."""
    from addon import engine, export
    from addon.film import Film, tiles
    from addon.native import _core
    from addon.viewport import core_settings
    scene = bpy.context.scene
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), res, res)
    args, kwargs = exported.core_args()
    cs = core_settings(scene.kajiya)
    del cs["samples"]
    cs.update(seed=seed, **settings)
    sc = _core.Scene(*args, **kwargs, **cs)
    film = Film(res, res, names, **engine.film_settings(scene))
    tile = (0, 0, res, res)
    buf = np.empty((res, res, 4), np.float32)
    sq = np.empty((res, res), np.float32)
    aov = film.pass_buffers(res, res, True)
    sc.render_tile(0, 0, res, res, 0, samples, buf, sq, None, **aov)
    film.add(tile, samples, buf, sq, None, aov)
    return film, film.tile_rgba(tile), {n: film.tile_pass(n, tile) for n in names}


def test_combined_is_the_sum_of_the_light_passes(bpy_kajiya):
    """(Direct + Indirect) x Color over diffuse, glossy and transmission,
    plus Emission and Environment, is Combined pixel by pixel: the passes
    split the same paths' contributions."""
    bpy = bpy_kajiya
    mixed_scene(bpy)
    for settings in ({}, {"branch_rays": 3}, {"clamp": 2.0}):
        _, rgba, p = core_render(bpy, ALL_LIGHT, 24, 16, **settings)
        total = p["Emission"] + p["Environment"]
        for k in LIGHT:
            total = total + (p[f"{k} Direct"] + p[f"{k} Indirect"]) * p[f"{k} Color"]
        np.testing.assert_allclose(total, rgba[..., :3], rtol=1e-4, atol=1e-5, err_msg=str(settings))
        # Every pass holds something in this scene.
        for name in ALL_LIGHT:
            assert p[name].max() > 0.0, (name, settings)


def passes_z(bpy, tmp_path, name, tag=""):
    """Block z scores of Kajiya's pass `name` against Cycles', each engine
    rendered with two seeds (the noise measured from them, kajiya_test_util.block_z)."""
    from kajiya_test_util import block_z
    scene = bpy.context.scene
    img = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene.kajiya.seed = scene.cycles.seed = seed
            img[engine, seed] = render_pass(bpy, tmp_path, name, engine, f"{tag}{seed}").astype(np.float64)
    return block_z(img["KAJIYA", 1], img["KAJIYA", 2], img["CYCLES", 1], img["CYCLES", 2], 4, rel_floor=1e-3)


def enable(view_layer, toggles):
    for t in toggles:
        setattr(view_layer, "use_pass_" + t, True)


LIGHT_TOGGLES = ("emit", "environment") + tuple(f"{k}_{p}" for k in ("diffuse", "glossy", "transmission")
                                                for p in ("direct", "indirect", "color"))


def test_light_passes_match_cycles(bpy_kajiya, tmp_path):
    """Each light pass against Cycles' on the mixed scene: block means agree
    within the noise measured from two seeds of each engine (Sidak over all
    passes, blocks and channels)."""
    bpy = bpy_kajiya
    scene = mixed_scene(bpy, res=24, samples=64)
    enable(scene.view_layers[0], LIGHT_TOGGLES)
    zs = {name: passes_z(bpy, tmp_path, name) for name in ALL_LIGHT}
    threshold = sidak_z(0.01, sum(z[0].size for z in zs.values()))
    for name, (z, mk, mc) in zs.items():
        worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
        assert np.abs(z).max() < threshold, (name, worst, mk[worst], mc[worst], z[worst], threshold)


def ortho_over_floor(bpy, res, samples, height=10.0, scale=4.0):
    """An orthographic camera `height` above a diffuse floor at z = 0,
    looking straight down, the floor's edge inside the view (sky beyond)."""
    scene = bscenes.empty(bpy, res=res, samples=samples)
    cam = bscenes.camera(bpy, scene, location=(0, 0, height), rotation=(0, 0, 0))
    cam.data.type = 'ORTHO'
    cam.data.ortho_scale = scale
    bscenes.world(bpy, scene, color=(0.3, 0.3, 0.3))
    bscenes.mesh(bpy, scene, "Floor", [(-3, -3, 0), (1, -3, 0), (1, 3, 0), (-3, 3, 0)], [(0, 1, 2, 3)],
                 bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    return scene


@pytest.mark.parametrize("falloff, exponent", [('QUADRATIC', 2.0), ('LINEAR', 1.0), ('INVERSE_QUADRATIC', 0.5)])
def test_mist_is_cycles_closed_form(bpy_kajiya, tmp_path, falloff, exponent):
    """World > Mist Pass: ((distance - start) / depth)^falloff, clamped to
    [0, 1] (Cycles' film_write_data_passes); an orthographic camera 10 m
    over a floor sees distance 10 everywhere on it, and 1 on the sky."""
    bpy = bpy_kajiya
    scene = ortho_over_floor(bpy, 16, 4)
    scene.view_layers[0].use_pass_mist = True
    mist = scene.world.mist_settings
    mist.start, mist.depth, mist.falloff = 4.0, 24.0, falloff
    m = render_pass(bpy, tmp_path, "Mist", "KAJIYA", falloff)[..., 0]
    expected = ((10.0 - 4.0) / 24.0) ** exponent
    floor = m[:, :11]       # pixels wholly at x < 1 m (the floor's edge) of the 4 m view
    sky = m[:, 13:]         # wholly beyond it: the sky
    np.testing.assert_allclose(floor, expected, rtol=1e-5)
    np.testing.assert_allclose(sky, 1.0, rtol=1e-6)


@pytest.mark.parametrize("ceiling", [True, False])
def test_ambient_occlusion_is_the_closed_form(bpy_kajiya, tmp_path, ceiling):
    """A floor under a parallel ceiling h above, AO distance D > h: a cosine-
    distributed ray is unoccluded when cos theta < h / D, of probability
    (h / D)^2 (cos^2 theta is uniform under the cosine density). Without the
    ceiling, 1. The pass is grey."""
    bpy = bpy_kajiya
    n = 64
    scene = bscenes.empty(bpy, res=16, samples=n)
    bscenes.camera(bpy, scene, location=(0, 0, 0.5), rotation=(0, 0, 0), lens=20.0)
    bscenes.world(bpy, scene)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    if ceiling:
        bscenes.plane(bpy, scene, "Ceiling", 20.0, 1.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "Ceil"))
    scene.world.light_settings.distance = 2.0
    scene.view_layers[0].use_pass_ambient_occlusion = True
    ao = render_pass(bpy, tmp_path, "Ambient Occlusion", "KAJIYA", str(ceiling))[..., :3].astype(np.float64)
    np.testing.assert_array_equal(ao[..., 0], ao[..., 1])
    np.testing.assert_array_equal(ao[..., 0], ao[..., 2])
    p = 0.25 if ceiling else 1.0
    # Bernoulli(p) samples: the image mean's standard error, and each pixel's.
    se = math.sqrt(p * (1 - p) / (ao[..., 0].size * n))
    if not ceiling:
        np.testing.assert_allclose(ao, 1.0, rtol=1e-6)
        return
    assert abs(ao[..., 0].mean() - p) < 4.0 * se, (ao[..., 0].mean(), se)
    z = np.abs(ao[..., 0] - p) / math.sqrt(p * (1 - p) / n)
    assert z.max() < sidak_z(0.01, z.size), z.max()


def test_position_is_the_first_samples_world_hit(bpy_kajiya, tmp_path):
    """Position: the world-space point of the first sample's hit (within
    the pixel's footprint), 0 on the sky, as Cycles writes it."""
    bpy = bpy_kajiya
    scene = ortho_over_floor(bpy, 16, 4, height=3.0)
    scene.objects["Floor"].location = (0.0, 0.0, 1.25)  # the export's origin is the camera: world space is read back
    scene.view_layers[0].use_pass_position = True
    pos = render_pass(bpy, tmp_path, "Position", "KAJIYA")[..., :3].astype(np.float64)
    px = 4.0 / 16
    xs = (np.arange(16) + 0.5) * px - 2.0
    floor, sky = pos[:, :11], pos[:, 13:]
    np.testing.assert_allclose(floor[..., 2], 1.25, atol=1e-5)
    assert np.all(np.abs(floor[..., 0] - xs[None, :11]) <= px / 2 + 1e-5)
    assert np.all(np.abs(floor[..., 1] - xs[:, None]) <= px / 2 + 1e-5)
    np.testing.assert_array_equal(sky, 0.0)


def test_light_and_data_passes_cost_nothing_when_off(bpy_kajiya, tmp_path, monkeypatch):
    """With the passes off, the film holds no buffer for them and render_tile
    is given none; each one on adds its own buffer only (a Direct pass its
    Color, which it is divided by)."""
    bpy = bpy_kajiya
    films, calls = record_films_and_tiles(monkeypatch)
    scene = mixed_scene(bpy, res=16, samples=4)
    render_pass(bpy, tmp_path, "Image", "KAJIYA", "off")
    assert films[-1].passes == {} and set(map(tuple, calls)) == {()}
    vl = scene.view_layers[0]
    calls.clear()
    vl.use_pass_glossy_direct = vl.use_pass_mist = vl.use_pass_ambient_occlusion = True
    render_pass(bpy, tmp_path, "Glossy Direct", "KAJIYA", "on")
    film = films[-1]
    assert set(film.passes) == {"Glossy Direct", "Glossy Color", "Mist", "Ambient Occlusion"}
    assert film.nbytes() - films[0].nbytes() == 16 * 16 * 8 * (3 + 3 + 1 + 1)
    assert set(map(tuple, calls)) == {("ao", "ao_distance", "glossy_color", "glossy_direct", "mist", "mist_settings")}
