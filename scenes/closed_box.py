"""Build a closed Cornell box lit by one rectangular area light, the classic
layout of Mitsuba's and Bitterli's boxes, and save it as a .blend file.

Usage:
    python scenes/closed_box.py OUT.blend
    blender -b --python scenes/closed_box.py -- OUT.blend

The room of cornell_box.py (x in [-2, 2], z in [-1, 3]) closed all round: its
depth runs from the back wall (y = 2) to a grey front wall behind the camera
(y = -7), so no path escapes and Russian roulette and long paths decide the
cost. A 1 m square area light under the ceiling replaces the two emissive
squares; the box, the sphere, the camera and the walls' colours are
cornell_box.py's. Cycles and Kajiya read the same light (Cycles' units).
"""

import math
import os
import sys

import bpy  # must come before bmesh when running as the bpy module

SCENES_DIR = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, SCENES_DIR)
import cornell_box as cb  # noqa: E402

FRONT = -7.0
LIGHT_POWER = 150.0   # W: about the open box's brightness on the floor
RESOLUTION = 128


def build(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "ClosedBox"

    grey = cb.diffuse_material("Grey", cb.GREY)
    red = cb.diffuse_material("Crimson", cb.CRIMSON)
    navy = cb.diffuse_material("Navy", cb.NAVY)
    green = cb.diffuse_material("ForestGreen", cb.FORESTGREEN)
    orange = cb.diffuse_material("OrangeRed", cb.ORANGERED)
    blue = cb.diffuse_material("LightBlue", cb.LIGHTBLUE)

    lo, hi, f = -2.0, 2.0, FRONT
    zb, zt = -1.0, 3.0
    # Walls, normals facing into the room.
    cb.quad_object("Floor", [(lo, f, zb), (hi, f, zb), (hi, hi, zb), (lo, hi, zb)], (0, 0, 1), grey)
    cb.quad_object("Ceiling", [(lo, f, zt), (hi, f, zt), (hi, hi, zt), (lo, hi, zt)], (0, 0, -1), grey)
    cb.quad_object("LeftWall", [(lo, f, zb), (lo, hi, zb), (lo, hi, zt), (lo, f, zt)], (1, 0, 0), red)
    cb.quad_object("RightWall", [(hi, f, zb), (hi, hi, zb), (hi, hi, zt), (hi, f, zt)], (-1, 0, 0), navy)
    cb.quad_object("BackWall", [(lo, hi, zb), (hi, hi, zb), (hi, hi, zt), (lo, hi, zt)], (0, -1, 0), green)
    cb.quad_object("FrontWall", [(lo, f, zb), (hi, f, zb), (hi, f, zt), (lo, f, zt)], (0, 1, 0), grey)

    cb.rotated_box_object("Box", (-1.0, 0.0), 1.0, -1.0, 1.0, math.radians(45.0), orange)
    cb.uv_sphere_object("Sphere", (1.0, -1.5, -0.5), 0.5, blue)

    light = bpy.data.lights.new("AreaLight", 'AREA')
    light.shape = 'SQUARE'
    light.size = 1.0
    light.energy = LIGHT_POWER
    obj = bpy.data.objects.new("AreaLight", light)
    obj.location = (0.0, 0.0, zt - 0.01)  # an area light emits along its -Z: down
    scene.collection.objects.link(obj)

    cb.setup_world(scene)
    cb.setup_camera(scene)
    cb.setup_render(scene, bounces=8, resolution=RESOLUTION)
    return cb.save(path)


def main(argv=None):
    return cb.run(build, argv, "closed_box.py")


if __name__ == "__main__":
    sys.exit(main())
