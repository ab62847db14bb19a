"""First-Hit Shadow Rays: Automatic adds rays where the first hit's direct
light is noisy (a floor with shadows under a large area light) and keeps
Shadow Rays where it is not (a point light: every shadow ray alike); the
probe that chooses leaves no trace in the image; a fixed count is taken
as set."""

import numpy as np
import pytest

from kajiya_test_util import exr_string_attributes, render_to_array
from bscenes import cube, diffuse, empty, plane, top_ortho_camera


def _floor_scene(bpy, light_kind, samples, res=16):
    scene = empty(bpy, res=res, samples=samples)
    top_ortho_camera(bpy, scene, 4.0)
    grey = diffuse(bpy, (0.6, 0.6, 0.6))
    plane(bpy, scene, "Floor", 6.0, 0.0, grey)
    for k, (x, y) in enumerate(((-0.8, -0.6), (0.7, 0.5), (0.2, -0.9))):
        ob = cube(bpy, scene, f"Box{k}", grey, size=0.5)
        ob.location = (x, y, 0.25)
    data = bpy.data.lights.new("Light", light_kind)
    if light_kind == 'AREA':
        data.size, data.energy = 3.0, 300.0
    else:
        data.energy = 300.0
    light = bpy.data.objects.new("Light", data)
    light.location = (0.3, 0.2, 1.5)
    scene.collection.objects.link(light)
    scene.kajiya.max_bounces = 2
    return scene


def _render(bpy, tmp_path, name):
    img = render_to_array(bpy, str(tmp_path / f"{name}.exr"))
    return img, exr_string_attributes(str(tmp_path / f"{name}.exr"))


def test_automatic_adds_rays_under_a_large_area_light(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = _floor_scene(bpy, 'AREA', 1 << 20)
    scene.kajiya.time_limit = 0.5  # a time limit always probes
    _, meta = _render(bpy, tmp_path, "area")
    assert int(meta["Kajiya First-Hit Shadow Rays"]) >= 2


@pytest.mark.parametrize("shadow_rays", [1, 3])
def test_automatic_keeps_shadow_rays_under_a_point_light(bpy_kajiya, tmp_path, shadow_rays):
    bpy = bpy_kajiya
    scene = _floor_scene(bpy, 'POINT', 1 << 20)
    scene.kajiya.time_limit = 0.5
    scene.kajiya.shadow_rays = shadow_rays
    _, meta = _render(bpy, tmp_path, "point")
    assert int(meta["Kajiya First-Hit Shadow Rays"]) == shadow_rays


def test_the_probe_leaves_no_trace_in_the_image(bpy_kajiya, tmp_path):
    # Enough samples that the probe runs (probe.worth_probing): the image
    # is exactly the one rendered with the count it chose, set by hand.
    bpy = bpy_kajiya
    scene = _floor_scene(bpy, 'AREA', 1536)
    auto, meta = _render(bpy, tmp_path, "auto")
    chosen = int(meta["Kajiya First-Hit Shadow Rays"])
    assert chosen >= 2
    scene.kajiya.first_hit_shadow_rays = chosen
    fixed, meta = _render(bpy, tmp_path, "fixed")
    assert int(meta["Kajiya First-Hit Shadow Rays"]) == chosen
    assert np.array_equal(auto, fixed)


def test_a_fixed_count_and_no_shadow_rays_are_kept(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = _floor_scene(bpy, 'AREA', 16)
    scene.kajiya.first_hit_shadow_rays = 5
    _, meta = _render(bpy, tmp_path, "five")
    assert meta["Kajiya First-Hit Shadow Rays"] == "5"
    scene.kajiya.first_hit_shadow_rays = 0
    scene.kajiya.shadow_rays = 0
    scene.kajiya.time_limit = 0.3
    scene.kajiya.samples = 1 << 20
    _, meta = _render(bpy, tmp_path, "none")
    assert meta["Kajiya First-Hit Shadow Rays"] == "0"


def test_choose_weighs_noise_against_rays(bpy_kajiya):
    from addon import probe
    # No direct-light noise: Shadow Rays (at least 1). All of it: many rays.
    assert probe.choose(0.1, 0.0, 6.0, 0.8, 1) == 1
    assert probe.choose(0.1, 0.0, 6.0, 0.8, 3) == 3
    assert probe.choose(0.1, 0.1, 6.0, 0.8, 1) == probe.MAX_RAYS
    # Half of it: about sqrt(V_D (C_1 - c) / (V_rest c)) = 2.5 rays, 3 the better integer.
    assert probe.choose(0.1, 0.05, 6.0, 0.8, 1) == 3
    assert probe.choose(0.1, 0.002, 8.0, 0.7, 1) == 1
