"""View Layer > Filter against Cycles: Environment off makes the world black
to every ray (Cycles' empty background shader), Surfaces off renders no
mesh (lamps still light nothing but themselves)."""

import math

import numpy as np

import bscenes
from kajiya_test_util import assert_agree, converge, render_to_array


def lit_scene(bpy):
    """A floor and a box under a bright world and a sun."""
    scene = bscenes.empty(bpy, res=16, samples=32)
    bscenes.camera(bpy, scene, location=(0, -5, 2.0), rotation=(math.radians(70), 0, 0), lens=30.0)
    bscenes.world(bpy, scene, color=(0.6, 0.7, 0.9))
    bscenes.plane(bpy, scene, "Floor", 10.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6), "Floor"))
    box = bscenes.cube(bpy, scene, "Box", bscenes.diffuse(bpy, (0.7, 0.3, 0.2), "Red"), size=1.0)
    box.location = (0.0, 0.0, 0.5)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    sun.data.energy = 2.0
    sun.rotation_euler = (math.radians(30), 0.0, math.radians(20))
    scene.collection.objects.link(sun)
    return scene


def test_environment_off_leaves_only_the_lamps_light_as_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = lit_scene(bpy)
    scene.view_layers[0].use_sky = False
    images = converge(bpy, tmp_path, 16, 32, "sky")
    assert_agree(images, 4)
    k = images["KAJIYA", 1]
    assert np.all(k[-3:, :, :3] == 0.0), k[-3:, :, :3].max()  # the sky above the horizon (top rows) is black


def test_surfaces_off_renders_the_world_alone_as_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = lit_scene(bpy)
    scene.view_layers[0].use_solid = False
    k = render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA")
    c = render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES")
    np.testing.assert_allclose(k[..., :3], np.broadcast_to([0.6, 0.7, 0.9], k[..., :3].shape), rtol=1e-6)
    np.testing.assert_allclose(k, c, rtol=1e-4, atol=1e-5)
