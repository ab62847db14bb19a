"""Build the scenes of the efficiency suite that are not the thesis's: the
kinds of scene users render, each made as a Cycles user would make it
(Principled materials, the add-on's default "As Cycles" models, Blender's
own lights), and save one as a .blend file.

Usage:
    python scenes/user_scenes.py NAME OUT.blend
    blender -b --python scenes/user_scenes.py -- NAME OUT.blend

NAME is one of:
- glossy: the open Cornell box's room lit by an area light, with three
  Principled spheres: a rough gold metal, a near-mirror steel and a rough
  plastic (GGX, Multiscatter GGX), on a glossy floor.
- high_poly: four subdivided Suzannes (about 1M triangles in all) on a
  floor under an area light and a grey world.
- interior: a closed room lit only through a window, by a sun and a blue
  sky world behind it: every light path enters through the window.
- many_objects: 400 separate meshes (not instances) of 4,000 triangles each
  on a floor, under an area light.
- textured: a floor with a checker through a Mapping node, roughness from
  a Noise Texture, and a sphere with a packed image texture.

All are 128x128 with 8 bounces, Cycles' box filter of 1 px (as
cornell_box.setup_render sets them up), but with the Glossy Model "As
Cycles" (Kajiya's default for a new scene), not the thesis's.
"""

import math
import os
import sys

import bpy  # must come before bmesh when running as the bpy module
import numpy as np

SCENES_DIR = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, SCENES_DIR)
import cornell_box as cb  # noqa: E402

RESOLUTION = 128


def principled(name, color, roughness, metallic=0.0, ior=1.5):
    mat, nt, out = cb._new_material(name)
    p = nt.nodes.new("ShaderNodeBsdfPrincipled")
    p.inputs["Base Color"].default_value = (*color, 1.0)
    p.inputs["Roughness"].default_value = roughness
    p.inputs["Metallic"].default_value = metallic
    p.inputs["IOR"].default_value = ior
    nt.links.new(p.outputs["BSDF"], out.inputs["Surface"])
    return mat, nt, p


def area_light(scene, location, size, power, rotation=(0.0, 0.0, 0.0)):
    light = bpy.data.lights.new("AreaLight", 'AREA')
    light.shape = 'SQUARE'
    light.size = size
    light.energy = power
    obj = bpy.data.objects.new("AreaLight", light)
    obj.location = location
    obj.rotation_euler = rotation
    scene.collection.objects.link(obj)
    return obj


def world_colour(scene, rgb, strength=1.0):
    world, nt = cb.new_world()
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*rgb, 1.0)
    bg.inputs["Strength"].default_value = strength
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world


def floor(name, half, z, material):
    return cb.quad_object(name, [(-half, -half, z), (half, -half, z), (half, half, z), (-half, half, z)],
                          (0, 0, 1), material)


def camera(scene, location, rotation_deg, lens=35.0):
    data = bpy.data.cameras.new("Camera")
    data.lens = lens
    data.sensor_fit = 'VERTICAL'
    cam = bpy.data.objects.new("Camera", data)
    cam.location = location
    cam.rotation_euler = tuple(math.radians(a) for a in rotation_deg)
    scene.collection.objects.link(cam)
    scene.camera = cam


def finish(scene, path):
    cb.setup_render(scene, bounces=8, resolution=RESOLUTION)
    # A user's scene: Kajiya's default models (properties.py numbers CYCLES 2).
    if hasattr(scene, "kajiya"):
        scene.kajiya.glossy_model = 'CYCLES'
    else:
        scene["kajiya"] = {"glossy_model": 2}
    return cb.save(path)


def build_glossy(scene):
    grey = cb.diffuse_material("Grey", cb.GREY)
    red = cb.diffuse_material("Crimson", cb.CRIMSON)
    green = cb.diffuse_material("ForestGreen", cb.FORESTGREEN)
    floor_mat, _, _ = principled("GlossyFloor", (0.3, 0.3, 0.32), 0.25)
    lo, hi, zb, zt = -2.0, 2.0, -1.0, 3.0
    cb.quad_object("Floor", [(lo, lo, zb), (hi, lo, zb), (hi, hi, zb), (lo, hi, zb)], (0, 0, 1), floor_mat)
    cb.quad_object("Ceiling", [(lo, lo, zt), (hi, lo, zt), (hi, hi, zt), (lo, hi, zt)], (0, 0, -1), grey)
    cb.quad_object("LeftWall", [(lo, lo, zb), (lo, hi, zb), (lo, hi, zt), (lo, lo, zt)], (1, 0, 0), red)
    cb.quad_object("RightWall", [(hi, lo, zb), (hi, hi, zb), (hi, hi, zt), (hi, lo, zt)], (-1, 0, 0), green)
    cb.quad_object("BackWall", [(lo, hi, zb), (hi, hi, zb), (hi, hi, zt), (lo, hi, zt)], (0, -1, 0), grey)
    gold, _, _ = principled("Gold", (1.0, 0.77, 0.34), 0.3, metallic=1.0)
    steel, _, _ = principled("Steel", (0.8, 0.8, 0.82), 0.05, metallic=1.0)
    plastic, _, _ = principled("Plastic", (0.1, 0.25, 0.8), 0.4)
    cb.uv_sphere_object("Gold", (-1.2, 0.3, -0.35), 0.65, gold)
    cb.uv_sphere_object("Steel", (0.0, 0.8, -0.35), 0.65, steel)
    cb.uv_sphere_object("Plastic", (1.2, 0.0, -0.35), 0.65, plastic)
    area_light(scene, (0.0, 0.0, zt - 0.01), 1.2, 250.0)
    world_colour(scene, cb.hex_to_linear(cb.BACKGROUND))
    cb.setup_camera(scene)


def build_high_poly(scene):
    mat, _, _ = principled("Clay", (0.6, 0.55, 0.5), 0.5)
    floor_mat, _, _ = principled("Floor", (0.5, 0.5, 0.5), 0.6)
    floor("Floor", 6.0, 0.0, floor_mat)
    for i, (x, y) in enumerate(((-1.1, -1.1), (1.1, -1.1), (-1.1, 1.1), (1.1, 1.1))):
        bpy.ops.mesh.primitive_monkey_add(size=1.6, location=(x, y, 0.8), rotation=(0.0, 0.0, 0.3 * i))
        obj = bpy.context.object
        obj.name = f"Suzanne{i}"
        mod = obj.modifiers.new("Subdivision", 'SUBSURF')
        mod.levels = mod.render_levels = 4  # 500 faces -> about 250k triangles each
        for poly in obj.data.polygons:
            poly.use_smooth = True
        obj.data.materials.append(mat)
    area_light(scene, (2.0, -2.0, 5.0), 2.0, 250.0, rotation=(math.radians(25), math.radians(20), 0.0))
    world_colour(scene, (0.05, 0.05, 0.05))
    camera(scene, (0.0, -6.5, 3.2), (65.0, 0.0, 0.0), lens=40.0)


def build_interior(scene):
    """A 4 x 4 x 3 m room; the window (1.6 x 1.2 m) is in the wall at y = 2."""
    white = cb.diffuse_material("White", "#c8c8c8")
    wood, _, _ = principled("Wood", (0.35, 0.2, 0.1), 0.45)
    lo, hi, zb, zt = -2.0, 2.0, 0.0, 3.0
    cb.quad_object("Floor", [(lo, lo, zb), (hi, lo, zb), (hi, hi, zb), (lo, hi, zb)], (0, 0, 1), wood)
    cb.quad_object("Ceiling", [(lo, lo, zt), (hi, lo, zt), (hi, hi, zt), (lo, hi, zt)], (0, 0, -1), white)
    cb.quad_object("LeftWall", [(lo, lo, zb), (lo, hi, zb), (lo, hi, zt), (lo, lo, zt)], (1, 0, 0), white)
    cb.quad_object("RightWall", [(hi, lo, zb), (hi, hi, zb), (hi, hi, zt), (hi, lo, zt)], (-1, 0, 0), white)
    cb.quad_object("FrontWall", [(lo, lo, zb), (hi, lo, zb), (hi, lo, zt), (lo, lo, zt)], (0, 1, 0), white)
    wx0, wx1, wz0, wz1 = -0.8, 0.8, 1.0, 2.2
    for name, (x0, x1, z0, z1) in {"WallBelow": (lo, hi, zb, wz0), "WallAbove": (lo, hi, wz1, zt),
                                   "WallLeft": (lo, wx0, wz0, wz1), "WallRight": (wx1, hi, wz0, wz1)}.items():
        cb.quad_object(name, [(x0, hi, z0), (x1, hi, z0), (x1, hi, z1), (x0, hi, z1)], (0, -1, 0), white)
    cb.rotated_box_object("Table", (0.3, 0.2), 0.9, 0.0, 0.75, math.radians(20.0), wood)
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy = 4.0
    sun.angle = math.radians(0.53)
    obj = bpy.data.objects.new("Sun", sun)
    # From behind the window wall (+y), high: the patch falls on the floor.
    obj.rotation_euler = (math.radians(-50.0), 0.0, math.radians(15.0))
    scene.collection.objects.link(obj)
    world_colour(scene, (0.3, 0.5, 0.9), strength=1.5)
    camera(scene, (0.0, -1.9, 1.5), (85.0, 0.0, 0.0), lens=18.0)


def build_many_objects(scene):
    mats = [principled(f"M{i}", c, 0.5)[0] for i, c in
            enumerate(((0.8, 0.2, 0.2), (0.2, 0.7, 0.3), (0.2, 0.3, 0.8), (0.8, 0.8, 0.8)))]
    floor_mat, _, _ = principled("Floor", (0.5, 0.5, 0.5), 0.6)
    floor("Floor", 12.0, 0.0, floor_mat)
    for i in range(400):
        # 45 segments x 45 rings: 2 * 45 * 44 = 3960 triangles, each object its own mesh.
        obj = cb.uv_sphere_object(f"Ball{i}", ((i % 20) - 9.5, (i // 20) - 9.5, 0.4), 0.4, mats[i % 4],
                                  segments=45, rings=45)
        obj.name = f"Ball{i}"
    area_light(scene, (0.0, 0.0, 12.0), 6.0, 8000.0)
    world_colour(scene, (0.05, 0.05, 0.05))
    camera(scene, (0.0, -16.0, 13.0), (50.0, 0.0, 0.0), lens=35.0)


def _packed_image(name, size=64):
    """A packed sRGB image: colour bands under a grid (as a texture asset is)."""
    y, x = np.mgrid[0:size, 0:size] / size
    rgba = np.ones((size, size, 4), np.float32)
    rgba[..., 0] = 0.5 + 0.5 * np.sin(2 * math.pi * x)
    rgba[..., 1] = 0.5 + 0.5 * np.cos(2 * math.pi * y)
    rgba[..., 2] = 0.3
    grid = ((x * 8) % 1 < 0.1) | ((y * 8) % 1 < 0.1)
    rgba[grid, :3] = 0.05
    img = bpy.data.images.new(name, size, size, alpha=True)
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def checker_color(nt, p, scale, rotation_deg, color1, color2):
    """Principled p's Base Color a Checker of its UVs through a Mapping
    (scale, rotation about Z); returns the Texture Coordinate node."""
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (scale, scale, 1.0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(rotation_deg))
    checker = nt.nodes.new("ShaderNodeTexChecker")
    checker.inputs["Color1"].default_value = (*color1, 1.0)
    checker.inputs["Color2"].default_value = (*color2, 1.0)
    nt.links.new(coord.outputs["UV"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs["Vector"], checker.inputs["Vector"])
    nt.links.new(checker.outputs["Color"], p.inputs["Base Color"])
    return coord


def build_textured(scene):
    mat, nt, p = principled("CheckerFloor", (0.5, 0.5, 0.5), 0.4)
    coord = checker_color(nt, p, 6.0, 30.0, (0.8, 0.75, 0.7), (0.1, 0.1, 0.12))
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 8.0
    ramp = nt.nodes.new("ShaderNodeMapRange")
    ramp.inputs["To Min"].default_value = 0.1
    ramp.inputs["To Max"].default_value = 0.6
    nt.links.new(coord.outputs["UV"], noise.inputs["Vector"])
    nt.links.new(noise.outputs["Fac"], ramp.inputs["Value"])
    nt.links.new(ramp.outputs["Result"], p.inputs["Roughness"])
    obj = floor("Floor", 4.0, 0.0, mat)
    obj.data.uv_layers.new(name="UVMap")
    ball, bnt, bp = principled("ImageBall", (1.0, 1.0, 1.0), 0.5)
    tex = bnt.nodes.new("ShaderNodeTexImage")
    tex.image = _packed_image("Bands")
    bnt.links.new(tex.outputs["Color"], bp.inputs["Base Color"])
    sphere = cb.uv_sphere_object("Ball", (0.0, 0.0, 1.0), 1.0, ball)
    # bmesh's UV sphere comes without UVs: a spherical projection, as Blender's own sphere has.
    me = sphere.data
    uv = me.uv_layers.new(name="UVMap")
    co = np.array([me.vertices[i].co[:] for i in (lp.vertex_index for lp in me.loops)])
    u = 0.5 + np.arctan2(co[:, 1], co[:, 0]) / (2 * math.pi)
    v = 0.5 + np.arcsin(np.clip(co[:, 2], -1, 1)) / math.pi
    uv.data.foreach_set("uv", np.column_stack([u, v]).ravel())
    area_light(scene, (1.5, -1.5, 4.0), 2.0, 500.0, rotation=(math.radians(20), math.radians(20), 0.0))
    world_colour(scene, (0.1, 0.1, 0.12))
    camera(scene, (0.0, -5.5, 3.0), (62.0, 0.0, 0.0), lens=35.0)


BUILDERS = {"glossy": build_glossy, "high_poly": build_high_poly, "interior": build_interior,
            "many_objects": build_many_objects, "textured": build_textured}


def build(name, path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = name
    BUILDERS[name](scene)
    return finish(scene, path)


def main(argv=None):
    argv = list(sys.argv if argv is None else argv)
    args = argv[argv.index("--") + 1:] if "--" in argv else argv[1:]
    if len(args) != 2 or args[0] not in BUILDERS:
        sys.stderr.write(f"usage: user_scenes.py {{{','.join(BUILDERS)}}} OUT.blend\n")
        return 2
    print(f"saved {build(*args)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
