"""Light and shadow linking against Cycles (Object > Shading > Light
Linking). Two boxes on a floor under one lamp, seen from above: the lamp's
receiver collection holds one box (or excludes it), its blocker collection
one of two occluders. With no bounces a box the lamp does not light is
exactly black (closed form), the rest within the measured noise of Cycles."""

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, converge


def linked_scene(bpy, case):
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    grey = bscenes.diffuse(bpy, (0.8, 0.8, 0.8))
    bscenes.camera(bpy, scene, location=(0.0, 0.0, 6.0), rotation=(0, 0, 0), lens=30.0)
    floor = bscenes.plane(bpy, scene, "Floor", 8.0, 0.0, grey)
    a = bscenes.cube(bpy, scene, "A", grey, size=1.0)
    b = bscenes.cube(bpy, scene, "B", grey, size=1.0)
    a.location, b.location = (-1.5, 0.0, 0.5), (1.5, 0.0, 0.5)
    coll = bpy.data.collections.new("Linked")
    if case == "emissive_receiver":
        lamp = bscenes.plane(bpy, scene, "Lamp", 0.8, 0.0, bscenes.emission(bpy, 20.0))
        lamp.location, lamp.rotation_euler = (0.0, -0.5, 3.0), (3.1416, 0.0, 0.0)  # facing down
    else:
        light = bpy.data.lights.new("Lamp", 'AREA')
        light.size, light.energy = 1.5, 300.0
        lamp = bpy.data.objects.new("Lamp", light)
        scene.collection.objects.link(lamp)
        lamp.location = (0.0, -0.5, 3.0)
    if case in ("receiver", "emissive_receiver"):
        coll.objects.link(a)
        coll.objects.link(floor)
        lamp.light_linking.receiver_collection = coll
        dark = [b]
    elif case == "exclude":
        coll.objects.link(b)
        coll.collection_objects[0].light_linking.link_state = 'EXCLUDE'
        lamp.light_linking.receiver_collection = coll
        dark = [b]
    else:  # blocker: a slab over each box; only the one over A is a blocker
        over_a = bscenes.plane(bpy, scene, "OverA", 1.4, 2.0, grey)
        over_b = bscenes.plane(bpy, scene, "OverB", 1.4, 2.0, grey)
        over_a.location.x, over_b.location.x = -1.5, 1.5
        coll.objects.link(over_a)
        coll.objects.link(a)
        coll.objects.link(b)
        coll.objects.link(floor)
        lamp.light_linking.blocker_collection = coll
        dark = []
    return scene, dark


def covered(bpy, scene, obj):
    """Pixels whose whole footprint sees obj's top face (camera straight down)."""
    res = scene.render.resolution_x
    cam = scene.camera
    half = 0.5 * cam.data.sensor_width / cam.data.lens * (cam.location.z - 1.0)  # at the box top, z = 1
    px = (np.arange(res) + 0.5) / res * 2 * half - half
    x, y = np.meshgrid(px, px[::-1])
    m = 0.5 - 2 * half / res
    return (np.abs(x - obj.location.x) < m) & (np.abs(y - obj.location.y) < m)


@pytest.mark.parametrize("case", ["receiver", "exclude", "blocker", "emissive_receiver"])
def test_light_linking_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    scene, dark = linked_scene(bpy, case)
    images = converge(bpy, tmp_path, 32, 256, case)
    assert_agree(images, 4, 3 * 8 * 8)
    for obj in dark:
        mask = covered(bpy, scene, obj)
        assert mask.sum() >= 9
        for key in (("KAJIYA", 1), ("KAJIYA", 2)):
            assert np.all(images[key][mask, :3] == 0.0)
    # The lamp lights the linked box.
    a = covered(bpy, scene, bpy.data.objects["A"])
    assert images["KAJIYA", 1][a, :3].mean() > 0.05
