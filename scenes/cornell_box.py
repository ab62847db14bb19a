"""Build the diffuse Cornell box test scene and save it as a .blend file.

Usage:
    python scenes/cornell_box.py OUT.blend
    blender -b --python scenes/cornell_box.py -- OUT.blend

Coordinates: Z up, metres. The box spans x, y in [-2, 2], z in [-1, 3]; the
front face (y = -2) is open so the world background is visible around it.
"""

import math
import os
import sys

import bpy  # must come before bmesh when running as the bpy module
import bmesh  # noqa: E402
from mathutils import Vector

# sRGB hex colours (converted to linear before being handed to Blender).
GREY = "#808080"
CRIMSON = "#dc143c"
NAVY = "#000080"
FORESTGREEN = "#228b22"
ORANGERED = "#ff4500"
LIGHTBLUE = "#add8e6"
BACKGROUND = "#3a3a3a"

LIGHT_STRENGTH = 10.0
RESOLUTION = 256
FOV_Y_DEG = 60.0


def srgb_to_linear(c):
    """Standard sRGB EOTF for one channel value in [0, 1]."""
    if c <= 0.04045:
        return c / 12.92
    return ((c + 0.055) / 1.055) ** 2.4


def hex_to_linear(hex_str):
    h = hex_str.lstrip("#")
    rgb = [int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)]
    return tuple(srgb_to_linear(c) for c in rgb)


# --------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------

def _new_material(name):
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:  # Blender < 5.0; node trees are always on in 5.0
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.location = (300, 0)
    return mat, nt, out


def diffuse_material(name, hex_colour):
    lin = hex_to_linear(hex_colour)
    mat, nt, out = _new_material(name)
    bsdf = nt.nodes.new("ShaderNodeBsdfDiffuse")
    bsdf.inputs["Color"].default_value = (*lin, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.0
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (*lin, 1.0)  # viewport colour
    return mat


def emission_material(name, strength):
    mat, nt, out = _new_material(name)
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    em.inputs["Strength"].default_value = strength
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


# --------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------

def _face_normal(verts):
    a, b, c = (Vector(v) for v in verts[:3])
    return (b - a).cross(c - a).normalized()


def quad_object(name, verts, normal, material):
    """A single-quad plane object whose face normal points along `normal`."""
    verts = list(verts)
    if _face_normal(verts).dot(Vector(normal)) < 0.0:
        verts.reverse()
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], [(0, 1, 2, 3)])
    mesh.update()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def rotated_box_object(name, centre_xy, size, z0, z1, angle, material):
    """Square prism (size x size footprint) rotated `angle` about Z."""
    cx, cy = centre_xy
    h = size / 2.0
    ca, sa = math.cos(angle), math.sin(angle)
    corners = []
    for (u, v) in ((-h, -h), (h, -h), (h, h), (-h, h)):  # CCW seen from +Z
        corners.append((cx + ca * u - sa * v, cy + sa * u + ca * v))
    verts = [(x, y, z0) for x, y in corners] + [(x, y, z1) for x, y in corners]
    faces = [
        (3, 2, 1, 0),  # bottom (-Z)
        (4, 5, 6, 7),  # top (+Z)
    ]
    for i in range(4):
        j = (i + 1) % 4
        faces.append((i, j, j + 4, i + 4))
    return closed_mesh_object(name, verts, faces, material)


def closed_mesh_object(name, verts, faces, material):
    """A closed convex mesh; every face is turned to point away from the
    centroid of the vertices."""
    centre = sum((Vector(v) for v in verts), Vector()) / len(verts)
    fixed = []
    for f in faces:
        pts = [verts[k] for k in f]
        fc = sum((Vector(p) for p in pts), Vector()) / len(pts)
        if _face_normal(pts).dot(fc - centre) < 0.0:
            f = tuple(reversed(f))
        fixed.append(tuple(f))
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], fixed)
    mesh.update()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def uv_sphere_object(name, centre, radius, material, segments=64, rings=32):
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=segments, v_segments=rings,
                              radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    mesh.update()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    obj.location = centre
    bpy.context.scene.collection.objects.link(obj)
    return obj


# --------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------

def new_world():
    """A world with an empty node tree, in Blender 4.x and 5.x alike."""
    world = bpy.data.worlds.new("World")
    if world.node_tree is None:  # Blender < 5.0
        world.use_nodes = True
    world.node_tree.nodes.clear()
    return world, world.node_tree


def setup_world(scene):
    world, nt = new_world()
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Color"].default_value = (*hex_to_linear(BACKGROUND), 1.0)
    bg.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world


def setup_camera(scene):
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.type = 'PERSP'
    cam_data.sensor_fit = 'VERTICAL'
    cam_data.sensor_height = 24.0
    cam_data.sensor_width = 24.0
    # Vertical FOV 60 deg: lens = (sensor_height / 2) / tan(fov / 2).
    cam_data.lens = (cam_data.sensor_height / 2.0) / math.tan(math.radians(FOV_Y_DEG) / 2.0)
    cam_data.clip_start = 0.01
    cam_data.clip_end = 100.0
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (0.0, -6.0, 1.0)
    cam.rotation_mode = 'XYZ'
    cam.rotation_euler = (math.pi / 2.0, 0.0, 0.0)  # look along +Y, up +Z
    scene.collection.objects.link(cam)
    scene.camera = cam
    return cam


def set_bounces(scene, n):
    """Cycles' total and per-type bounce limits, all n."""
    c = scene.cycles
    c.max_bounces = c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = n
    c.volume_bounces = c.transparent_max_bounces = n


def use_thesis_models(scene):
    """Kajiya's Glossy Model as the thesis has it (modified Phong), not the
    add-on's default "As Cycles". Where the add-on is not registered (a bare
    Blender or bpy), the value waits in the scene's ID properties, where
    scene.kajiya reads it once Kajiya is registered (properties.py numbers
    the enum's items: PHONG is 0)."""
    if hasattr(scene, "kajiya"):
        scene.kajiya.glossy_model = 'PHONG'
    else:
        scene["kajiya"] = {"glossy_model": 0}


def setup_render(scene, bounces=8, resolution=RESOLUTION):
    use_thesis_models(scene)
    r = scene.render
    r.engine = 'CYCLES'
    r.resolution_x = resolution
    r.resolution_y = resolution
    r.resolution_percentage = 100
    r.pixel_aspect_x = 1.0
    r.pixel_aspect_y = 1.0
    r.film_transparent = False
    r.filter_size = 1.0  # EEVEE / generic; Cycles uses cycles.filter_width
    scene.frame_start = scene.frame_end = scene.frame_current = 1

    c = scene.cycles
    c.device = 'CPU'
    c.samples = 64
    c.use_denoising = False
    c.use_adaptive_sampling = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.blur_glossy = 0.0
    set_bounces(scene, bounces)
    c.caustics_reflective = True
    c.caustics_refractive = True
    c.light_sampling_threshold = 0.0  # don't skip low-contribution lights
    c.pixel_filter_type = 'BOX'
    c.filter_width = 1.0
    c.seed = 0
    c.use_animated_seed = False

    vs = scene.view_settings
    vs.view_transform = 'Standard'
    vs.look = 'None'
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.display_settings.display_device = 'sRGB'
    scene.sequencer_colorspace_settings.name = 'sRGB'


def build(path):
    """Build the Cornell box from an empty file and save it to `path`."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = "CornellBox"

    grey = diffuse_material("Grey", GREY)
    red = diffuse_material("Crimson", CRIMSON)
    navy = diffuse_material("Navy", NAVY)
    green = diffuse_material("ForestGreen", FORESTGREEN)
    orange = diffuse_material("OrangeRed", ORANGERED)
    blue = diffuse_material("LightBlue", LIGHTBLUE)
    light = emission_material("Light", LIGHT_STRENGTH)

    lo, hi = -2.0, 2.0
    zb, zt = -1.0, 3.0
    # Walls, normals facing into the box. Front (y = -2) left open.
    quad_object("Floor", [(lo, lo, zb), (hi, lo, zb), (hi, hi, zb), (lo, hi, zb)],
                (0, 0, 1), grey)
    quad_object("Ceiling", [(lo, lo, zt), (hi, lo, zt), (hi, hi, zt), (lo, hi, zt)],
                (0, 0, -1), grey)
    quad_object("LeftWall", [(lo, lo, zb), (lo, hi, zb), (lo, hi, zt), (lo, lo, zt)],
                (1, 0, 0), red)
    quad_object("RightWall", [(hi, lo, zb), (hi, hi, zb), (hi, hi, zt), (hi, lo, zt)],
                (-1, 0, 0), navy)
    quad_object("BackWall", [(lo, hi, zb), (hi, hi, zb), (hi, hi, zt), (lo, hi, zt)],
                (0, -1, 0), green)

    # Emissive squares just below the ceiling, facing down.
    zl = 2.99
    quad_object("LightLeft", [(-1.5, -0.5, zl), (-0.5, -0.5, zl), (-0.5, 0.5, zl), (-1.5, 0.5, zl)],
                (0, 0, -1), light)
    quad_object("LightRight", [(0.5, -0.5, zl), (1.5, -0.5, zl), (1.5, 0.5, zl), (0.5, 0.5, zl)],
                (0, 0, -1), light)

    rotated_box_object("Box", (-1.0, 0.0), 1.0, -1.0, 1.0, math.radians(45.0), orange)
    uv_sphere_object("Sphere", (1.0, -1.5, -0.5), 0.5, blue)

    setup_world(scene)
    setup_camera(scene)
    setup_render(scene)
    return save(path)


def save(path):
    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def run(build_fn, argv, script):
    """The scene scripts' entry point: OUT.blend after `--` or as argv[1]."""
    argv = list(sys.argv if argv is None else argv)
    args = argv[argv.index("--") + 1:] if "--" in argv else argv[1:]
    if not args:
        sys.stderr.write(f"usage: {script} OUT.blend  (or blender -b --python {script} -- OUT.blend)\n")
        return 2
    print(f"saved {build_fn(args[0])}")
    return 0


def main(argv=None):
    return run(build, argv, "cornell_box.py")


if __name__ == "__main__":
    sys.exit(main())
