"""View Layer > Override: Material Override, World Override and Samples, as
Cycles reads them (blender/geometry.cpp find_used_shaders, sync_world,
the layer's sample count)."""

import numpy as np

import bscenes
from kajiya_test_util import render_to_array


def scene_with_cube(bpy):
    scene = bscenes.empty(bpy, res=16, samples=4)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)
    red = bscenes.diffuse(bpy, (0.8, 0.2, 0.2), "Red")
    cube = bscenes.cube(bpy, scene, material=red)
    cube.data.materials.append(bscenes.diffuse(bpy, (0.2, 0.2, 0.8), "Blue"))
    cube.data.polygons[2].material_index = 1  # the face toward the camera (-y)
    bscenes.plane(bpy, scene, "Floor", 6.0, -0.5)  # no material: Cycles' grey
    return scene


def test_material_override_replaces_every_slot_and_the_default(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = scene_with_cube(bpy)
    plain = render_to_array(bpy, str(tmp_path / "p.exr"))
    green = bscenes.diffuse(bpy, (0.1, 0.7, 0.2), "Green")
    scene.view_layers[0].material_override = green
    overridden = render_to_array(bpy, str(tmp_path / "o.exr"))
    # The same scene with every slot and the slot-less floor given the green material.
    scene.view_layers[0].material_override = None
    for ob in scene.objects:
        if ob.type == 'MESH':
            ob.data.materials.clear()
            ob.data.materials.append(green)
    assigned = render_to_array(bpy, str(tmp_path / "a.exr"))
    assert np.array_equal(overridden, assigned)
    assert not np.array_equal(overridden, plain)


def test_world_override_replaces_the_scenes_world(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = scene_with_cube(bpy)
    other = bscenes.world(bpy, scene, color=(0.9, 0.6, 0.1), strength=2.0)
    first = bpy.data.worlds.new("First")  # the scene's own world, overridden
    scene.world = first
    scene.view_layers[0].world_override = other
    overridden = render_to_array(bpy, str(tmp_path / "o.exr"))
    scene.view_layers[0].world_override = None
    own = render_to_array(bpy, str(tmp_path / "f.exr"))
    scene.world = other
    direct = render_to_array(bpy, str(tmp_path / "d.exr"))
    assert np.array_equal(overridden, direct)
    assert not np.array_equal(overridden, own)


def test_view_layer_samples_override_the_scenes(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = scene_with_cube(bpy)
    scene.kajiya.samples = 16
    scene.view_layers[0].samples = 2
    layer = render_to_array(bpy, str(tmp_path / "l.exr"))
    scene.view_layers[0].samples = 0
    scene.kajiya.samples = 2
    two = render_to_array(bpy, str(tmp_path / "t.exr"))
    scene.kajiya.samples = 16
    sixteen = render_to_array(bpy, str(tmp_path / "s.exr"))
    assert np.array_equal(layer, two)
    assert not np.array_equal(layer, sixteen)
