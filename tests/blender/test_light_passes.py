"""Cycles' light passes (Emission, Environment, Diffuse / Glossy /
Transmission Direct, Indirect and Color) and the data passes Mist, Ambient
Occlusion, Position and UV: their sum against Combined, each against
Cycles' pass or a closed form, and their cost when off."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import sidak_z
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
