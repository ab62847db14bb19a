"""An area light's Spread against Cycles: a floor under a tilted square or
disk lamp of 30 and 90 degrees of spread, block means within the measured
noise. Before the spread was modelled the 30 degree floor got 0.21 of
Cycles' light under the lamp."""

import math

import pytest

import bscenes
from kajiya_test_util import assert_agree, converge


@pytest.mark.parametrize("shape", ["SQUARE", "DISK"])
@pytest.mark.parametrize("degrees", [30, 90])
def test_area_light_spread_agrees_with_cycles(bpy_kajiya, tmp_path, shape, degrees):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.8, 0.8, 0.8)))
    bscenes.camera(bpy, scene, location=(0.0, 0.0, 4.0), rotation=(0, 0, 0), lens=20.0)
    light = bpy.data.lights.new("Panel", 'AREA')
    light.shape, light.size, light.energy = shape, 1.0, 50.0
    light.spread = math.radians(degrees)
    ob = bpy.data.objects.new("Panel", light)
    scene.collection.objects.link(ob)
    ob.location, ob.rotation_euler = (0.3, -0.2, 1.0), (0.3, -0.2, 0.0)
    images = converge(bpy, tmp_path, 32, 256, f"spread{shape}{degrees}")
    assert_agree(images, 4, 3 * 8 * 8)
