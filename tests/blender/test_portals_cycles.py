"""Light portals: a closed room lit by the world through a hole in its
ceiling, a Cycles portal in the hole. Kajiya samples the world through it
(kernel/light/background.h's portal method): the image agrees with Cycles'
within the measured noise, and at equal samples its noise on the floor is
a fraction of the noise without the portal (where the world is reached by
BSDF rays alone)."""

import numpy as np

import bscenes
from kajiya_test_util import assert_agree, converge, render_to_array


def room(bpy, portal=True):
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, color=(0.6, 0.8, 1.0), strength=2.0)
    grey = bscenes.diffuse(bpy, (0.7, 0.7, 0.7))
    s, h, w = 2.0, 3.0, 0.5  # half width, height, half the hole
    quads = [
        [(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)],                 # floor, facing up
        [(-s, -s, 0), (-s, s, 0), (-s, s, h), (-s, -s, h)],               # walls
        [(s, -s, 0), (s, -s, h), (s, s, h), (s, s, 0)],
        [(-s, -s, 0), (-s, -s, h), (s, -s, h), (s, -s, 0)],
        [(-s, s, 0), (s, s, 0), (s, s, h), (-s, s, h)],
        [(-s, -s, h), (-s, s, h), (-w, s, h), (-w, -s, h)],               # ceiling around the hole
        [(w, -s, h), (w, s, h), (s, s, h), (s, -s, h)],
        [(-w, -s, h), (-w, -w, h), (w, -w, h), (w, -s, h)],
        [(-w, w, h), (-w, s, h), (w, s, h), (w, w, h)],
    ]
    for i, q in enumerate(quads):
        bscenes.mesh(bpy, scene, f"Room{i}", q, [(0, 1, 2, 3)], grey)
    cam = bscenes.camera(bpy, scene, location=(0.0, 0.0, 2.4), rotation=(0, 0, 0), lens=12.0)
    cam.data.clip_start = 0.01
    if portal:
        light = bpy.data.lights.new("Window", 'AREA')
        light.size = 2 * w
        light.cycles.is_portal = True
        ob = bpy.data.objects.new("Window", light)
        scene.collection.objects.link(ob)
        ob.location = (0.0, 0.0, h)  # facing down, into the room
    return scene


def test_portal_is_exported_not_skipped(bpy_kajiya):
    from addon import export
    bpy = bpy_kajiya
    room(bpy)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8)
    assert len(ex.lights) == 0 and ex.portals is not None and len(ex.portals) == 1
    assert not [m for m in ex.warnings if "portal" in m], ex.warnings


def test_portal_room_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    room(bpy)
    images = converge(bpy, tmp_path, 32, 256, "portal")
    assert_agree(images, 4, 3 * 8 * 8)


def test_portal_cuts_the_noise(bpy_kajiya, tmp_path):
    """Per-pixel spread between two seeds on the floor, with and without the
    portal, at 16 samples: the portal's is below half."""
    bpy = bpy_kajiya
    noise = {}
    for portal in (True, False):
        scene = room(bpy, portal)
        scene.render.resolution_x = scene.render.resolution_y = 32
        scene.kajiya.samples = 16
        imgs = []
        for seed in (1, 2):
            scene.kajiya.seed = seed
            imgs.append(render_to_array(bpy, str(tmp_path / f"n{portal}{seed}.exr"), "KAJIYA")[..., :3])
        noise[portal] = float(np.sqrt(np.mean((imgs[0] - imgs[1]) ** 2)) / np.mean(imgs[0] + imgs[1]) * 2)
    assert noise[True] < 0.5 * noise[False], noise
