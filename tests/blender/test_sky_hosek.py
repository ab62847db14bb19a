"""The Hosek / Wilkie Sky Texture against Cycles: its radiance over the
whole sphere (an equirectangular camera at the origin) at several sun
directions, turbidities and ground albedos, and a scene lit by it; no sun
disc (Cycles' Hosek has none) and no warning."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import block_z, both, sidak_z
from test_microfacet_cycles import uv_sphere

BLOCK = 4


def hosek_world(bpy, scene, elevation, azimuth, turbidity, albedo, strength=1.0):
    w = bscenes.world(bpy, scene, strength=strength)
    nt = w.node_tree
    sky = nt.nodes.new("ShaderNodeTexSky")
    sky.sky_type, sky.turbidity, sky.ground_albedo = 'HOSEK_WILKIE', turbidity, albedo
    e, a = math.radians(elevation), math.radians(azimuth)
    sky.sun_direction = (math.cos(e) * math.sin(a), math.cos(e) * math.cos(a), math.sin(e))
    nt.links.new(sky.outputs[0], nt.nodes["Background"].inputs["Color"])
    return w


def agree(images, n_tests, rel_floor):
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        BLOCK, rel_floor=rel_floor)
    threshold = sidak_z(0.01, n_tests)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (worst, mk[worst], mc[worst], z[worst], threshold)
    return mk, mc


# (sun elevation and azimuth in degrees, turbidity, ground albedo): low and
# high sun, clear and hazy (10 is the dataset's last row), dark and white
# ground, and a sun below the horizon (Cycles clamps it to the horizon).
VIEW_CASES = [(5.0, 30.0, 2.2, 0.3), (35.0, -70.0, 6.5, 0.0), (70.0, 160.0, 10.0, 1.0), (-10.0, 0.0, 3.7, 0.5)]
W, H = 64, 32
Z_VIEW = len(VIEW_CASES) * (W // BLOCK) * (H // BLOCK) * 3


@pytest.mark.parametrize("elevation,azimuth,turbidity,albedo", VIEW_CASES)
def test_hosek_sky_over_the_sphere_matches_cycles(bpy_kajiya, tmp_path, elevation, azimuth, turbidity, albedo):
    """Every direction, seen through an equirectangular camera: the
    sky's radiance, the bright aureole around the sun and the horizon
    band, agree with Cycles block by block. A relative floor of 0.2%: the
    two evaluate the same formula in float, where a pixel's samples land
    differently the stratification leaves ~1e-4."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, samples=16)
    scene.render.resolution_x, scene.render.resolution_y = W, H
    hosek_world(bpy, scene, elevation, azimuth, turbidity, albedo)
    cam = bscenes.camera(bpy, scene, location=(0, 0, 0), rotation=(math.pi / 2, 0, 0))
    cam.data.type, cam.data.panorama_type = 'PANO', 'EQUIRECTANGULAR'
    images = both(bpy, tmp_path, 16, "view")
    mk, mc = agree(images, Z_VIEW, rel_floor=2e-3)
    assert mk.mean() > 1e-3
    print(f"hosek view {elevation, turbidity, albedo}: mean {mk.mean():.4f} vs {mc.mean():.4f}, "
          f"max {mk.max():.3f} vs {mc.max():.3f}")


LIT_CASES = [(25.0, 40.0, 3.0, 0.3), (60.0, -120.0, 8.0, 0.8)]
RES = 16
Z_LIT = len(LIT_CASES) * (RES // BLOCK) ** 2 * 3


@pytest.mark.parametrize("elevation,azimuth,turbidity,albedo", LIT_CASES)
def test_hosek_sky_lights_a_plane_and_sphere_as_in_cycles(bpy_kajiya, tmp_path, elevation, azimuth, turbidity,
                                                          albedo):
    """A grey floor and ball lit by the sky alone, the importance map built
    from the evaluated world: block by block as in Cycles."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=64)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    hosek_world(bpy, scene, elevation, azimuth, turbidity, albedo)
    grey = bscenes.diffuse(bpy, (0.5, 0.5, 0.5))
    bscenes.plane(bpy, scene, "Floor", 40.0, 0.0, grey)
    ball = uv_sphere(bpy, scene, grey, radius=1.0, nu=32, nv=16)
    ball.location = (0.0, 0.0, 1.0)
    bscenes.camera(bpy, scene, location=(0.0, -7.0, 5.0), rotation=(math.radians(55), 0.0, 0.0), lens=35.0)
    images = both(bpy, tmp_path, 128, "lit")
    mk, mc = agree(images, Z_LIT, rel_floor=1e-3)
    assert mk.mean() > 1e-2
    print(f"hosek lit {elevation, turbidity, albedo}: mean {mk.mean():.4f} vs {mc.mean():.4f}")


def test_hosek_sky_exports_without_a_warning(bpy_kajiya):
    """The sky compiles into the world's program (its SVM_SKY_HOSEK) with
    no 'not supported' warning and no sun for the light sampler (no disc)."""
    bpy = bpy_kajiya
    from addon.export.world import ENV_PROGRAM, export_world
    scene = bscenes.empty(bpy)
    w = hosek_world(bpy, scene, 30.0, 0.0, 4.0, 0.2)
    warnings = []
    color, env = export_world(w, warnings)
    assert warnings == []
    assert env is not None and env[0] == ENV_PROGRAM
    assert env[4] is None
