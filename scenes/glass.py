"""Build the thesis's Figure 5.3 scene, a glass pyramid and sphere (IOR 1.52)
over a diffuse floor with visible caustics, and save it as a .blend file.

Usage:
    python scenes/glass.py OUT.blend
    blender -b --python scenes/glass.py -- OUT.blend

Coordinates: Z up, metres. The Cornell box of cornell_box.py (x, y in [-2, 2],
z in [-1, 3], front y = -2 open, two ceiling lights) with a crimson left wall,
blueviolet right wall, green back wall, grey floor and ceiling and a black
background. Inside: an inverted square glass pyramid (base z = 1, apex at the
origin) and a glass sphere resting just above the floor.
"""

import os
import sys

import bpy  # must come before bmesh when running as the bpy module
from mathutils import Vector

SCENES_DIR = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, SCENES_DIR)
import cornell_box as cb  # noqa: E402

BLUEVIOLET = "#8a2be2"
GREEN = "#008000"
GLASS_IOR = 1.52
BOUNCES = 12
RESOLUTION = 256

CAMERA_LOCATION = (0.0, -6.0, 2.0)
CAMERA_DIRECTION = (0.0, 1.0, -0.3)


def glass_material(name, ior=GLASS_IOR):
    mat, nt, out = cb._new_material(name)
    bsdf = nt.nodes.new("ShaderNodeBsdfGlass")
    bsdf.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.0
    bsdf.inputs["IOR"].default_value = ior
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (0.9, 0.95, 1.0, 0.3)
    return mat


def pyramid_object(name, material):
    """Inverted square pyramid: base corners (+-1, 0, 1), (0, +-1, 1), apex (0, 0, 0)."""
    verts = [(1.0, 0.0, 1.0), (0.0, 1.0, 1.0), (-1.0, 0.0, 1.0), (0.0, -1.0, 1.0),
             (0.0, 0.0, 0.0)]
    faces = [(0, 1, 2, 3)] + [(i, (i + 1) % 4, 4) for i in range(4)]
    return cb.closed_mesh_object(name, verts, faces, material)


def build(path):
    """Build the glass scene from an empty file and save it to `path`."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "Glass"

    grey = cb.diffuse_material("Grey", cb.GREY)
    red = cb.diffuse_material("Crimson", cb.CRIMSON)
    violet = cb.diffuse_material("BlueViolet", BLUEVIOLET)
    green = cb.diffuse_material("Green", GREEN)
    light = cb.emission_material("Light", cb.LIGHT_STRENGTH)
    glass = glass_material("Glass")

    # The Cornell box walls and lights, exactly as in cornell_box.build().
    lo, hi = -2.0, 2.0
    zb, zt = -1.0, 3.0
    cb.quad_object("Floor", [(lo, lo, zb), (hi, lo, zb), (hi, hi, zb), (lo, hi, zb)],
                   (0, 0, 1), grey)
    cb.quad_object("Ceiling", [(lo, lo, zt), (hi, lo, zt), (hi, hi, zt), (lo, hi, zt)],
                   (0, 0, -1), grey)
    cb.quad_object("LeftWall", [(lo, lo, zb), (lo, hi, zb), (lo, hi, zt), (lo, lo, zt)],
                   (1, 0, 0), red)
    cb.quad_object("RightWall", [(hi, lo, zb), (hi, hi, zb), (hi, hi, zt), (hi, lo, zt)],
                   (-1, 0, 0), violet)
    cb.quad_object("BackWall", [(lo, hi, zb), (hi, hi, zb), (hi, hi, zt), (lo, hi, zt)],
                   (0, -1, 0), green)
    zl = 2.99
    cb.quad_object("LightLeft", [(-1.5, -0.5, zl), (-0.5, -0.5, zl), (-0.5, 0.5, zl), (-1.5, 0.5, zl)],
                   (0, 0, -1), light)
    cb.quad_object("LightRight", [(0.5, -0.5, zl), (1.5, -0.5, zl), (1.5, 0.5, zl), (0.5, 0.5, zl)],
                   (0, 0, -1), light)

    pyramid_object("Pyramid", glass)
    cb.uv_sphere_object("Sphere", (1.0, -1.5, -0.3), 0.5, glass)

    cb.setup_world(scene)
    scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)

    cam = cb.setup_camera(scene)  # vertical FOV, sensor, clipping as the Cornell box
    cam.location = CAMERA_LOCATION
    cam.rotation_mode = 'QUATERNION'
    cam.rotation_quaternion = Vector(CAMERA_DIRECTION).normalized().to_track_quat('-Z', 'Y')

    cb.setup_render(scene, bounces=BOUNCES, resolution=RESOLUTION)
    return cb.save(path)


def main(argv=None):
    return cb.run(build, argv, "glass.py")


if __name__ == "__main__":
    sys.exit(main())
