"""Build the thesis's Figure 5.2 scene, three mirror spheres with rising exponent n
under a cubemap sky, and save it as a .blend file.

Usage:
    python scenes/three_spheres.py OUT.blend
    blender -b --python scenes/three_spheres.py -- OUT.blend

Coordinates: Z up, metres. A blue diffuse floor at z = -1, one emissive quad at
z = 2.99 and three Glossy spheres (silver n = 10, copper n = 100, gold
n = 10000) lit by a procedural sky with a small sun.

The sky is stored twice:
  * as six square float images on `world.kajiya` (use_cubemap, cubemap_pos_x ..
    cubemap_neg_z), the thesis's cubemap, read by Kajiya;
  * baked into an equirectangular float image behind an Environment Texture in
    the world's node tree, for Cycles (and for Kajiya with use_cubemap off).
All images are packed into the .blend file.

Cubemap face convention (the spec the renderer follows)
-------------------------------------------------------
Face indices: 0 pos_x, 1 neg_x, 2 pos_y, 3 neg_y, 4 pos_z (up, sky), 5 neg_z (down).

Major axis of a direction d = (x, y, z) (need not be normalised): X if
|x| >= |y| and |x| >= |z|; else Y if |y| >= |z|; else Z (ties go X, then Y).
The sign of that component picks the face; m = |d_major|.

Each face has a forward axis F (the major axis), a right axis R and an up axis
U (R = F x U), so that looking from the cube's centre at the face, u grows to
the right and v grows upward:

    face        F     R     U     u                     v
    0 pos_x    +X    -Y    +Z    0.5 * (1 - y / m)     0.5 * (1 + z / m)
    1 neg_x    -X    +Y    +Z    0.5 * (1 + y / m)     0.5 * (1 + z / m)
    2 pos_y    +Y    +X    +Z    0.5 * (1 + x / m)     0.5 * (1 + z / m)
    3 neg_y    -Y    -X    +Z    0.5 * (1 - x / m)     0.5 * (1 + z / m)
    4 pos_z    +Z    -X    +Y    0.5 * (1 - x / m)     0.5 * (1 + y / m)
    5 neg_z    -Z    -X    -Y    0.5 * (1 - x / m)     0.5 * (1 - y / m)

i.e. u = 0.5 * (1 + dot(d, R) / m), v = 0.5 * (1 + dot(d, U) / m); the side
faces have +Z up, the up face (+Z) has +Y at the top of the image, the down
face (-Z) has -Y at the top. Inverse: d = F + (2u - 1) R + (2v - 1) U.

Texels: a W x H face image (W = H) stores pixel (i, j), column i from the left,
row j from the BOTTOM (Blender's row order: v = 0 is the bottom row, and the
flat `image.pixels` array is RGBA, row 0 first), at pixel centre
u = (i + 0.5) / W, v = (j + 0.5) / H. Filtering is bilinear inside one face,
clamped to the face's edge texels (no filtering across faces):
    x = u * W - 0.5, i0 = floor(x), fx = x - i0, i1 = i0 + 1 (both clamped to [0, W-1]);
    y = v * H - 0.5, j0 = floor(y), fy = y - j0, j1 = j0 + 1 (both clamped to [0, H-1]);
    L = (1-fy) * ((1-fx) T[j0,i0] + fx T[j0,i1]) + fy * ((1-fx) T[j1,i0] + fx T[j1,i1]).
The face texels are the sky evaluated at exactly their centre directions.

Equirectangular convention (Blender / Cycles Environment Texture, verified)
--------------------------------------------------------------------------
For a direction d = (x, y, z), |d| = 1:
    u = 0.5 - atan2(y, x) / (2 pi)        (+X at u = 0.5, +Y at u = 0.25, -Y at u = 0.75)
    v = 0.5 + asin(z) / pi = 1 - acos(z) / pi   (zenith v = 1, top row; nadir v = 0)
(the same as Cycles' kernel `direction_to_equirectangular`, u = (atan2(y, x) - pi) / (-2 pi)).
Equirect texel (i, j) of a W x H image, row j from the bottom, has its centre at
u = (i + 0.5) / W, v = (j + 0.5) / H; u wraps, v clamps.
Verified empirically with Cycles (bpy 5.0.1): a W x H Environment Texture whose
texels store their own (u, v) (Closest interpolation), rendered through a
narrow camera aimed at +X, +Y, -Y, -X, +X+Y, 45 deg up/down and two oblique
directions, returned exactly the texel these formulas predict.
`equirect_to_direction` is the inverse used for the bake.
"""

import math
import os
import sys

import bpy  # must come before bmesh when running as the bpy module
import numpy as np
from mathutils import Vector

SCENES_DIR = os.path.dirname(os.path.abspath(__file__))
REPO_ROOT = os.path.dirname(SCENES_DIR)
sys.path.insert(0, SCENES_DIR)
import cornell_box as cb  # noqa: E402

FLOOR = "#4a7cd7"
LIGHT_STRENGTH = 10.0
RESOLUTION = 256

# (name, linear colour, Phong exponent n, centre)
SPHERES = (
    ("Silver", (0.508273, 0.508273, 0.508273), 10.0, (1.5, -1.5, -0.5)),
    ("Copper", (0.580594, 0.223257, 0.0695701), 100.0, (0.5, -0.5, -0.5)),
    ("Gold", (0.797357, 0.723991, 0.208006), 10000.0, (-0.5, 0.5, -0.5)),
)
SPHERE_RADIUS = 0.5

CAMERA_LOCATION = (1.3, -4.0, 1.7)
CAMERA_DIRECTION = (-0.1983, 0.7399, -0.6428)
CAMERA_UP = (-0.1664, 0.6209, 0.7660)

CUBEMAP_SIZE = 128
EQUIRECT_SIZE = (1024, 512)
EQUIRECT_SUPERSAMPLE = 3  # bake each equirect texel as the mean of 3 x 3 lookups

# Sky model (linear radiance).
SKY_HORIZON = np.array((0.75, 0.85, 1.00))
SKY_ZENITH = np.array((0.10, 0.25, 0.75))
GROUND = np.array((0.09, 0.07, 0.05))
SUN_RADIANCE = np.array((80.0, 76.0, 68.0))
SUN_ELEVATION_DEG = 35.0
SUN_AZIMUTH_DEG = 30.0  # from +X toward +Y
SUN_RADIUS_DEG = 2.5
SUN_EDGE_DEG = 0.5  # width of the smoothstep at the disk's rim

FACE_NAMES = ("pos_x", "neg_x", "pos_y", "neg_y", "pos_z", "neg_z")
# Forward, right and up axis of each face (see the module docstring).
FACE_AXES = np.array((
    ((1, 0, 0), (0, -1, 0), (0, 0, 1)),
    ((-1, 0, 0), (0, 1, 0), (0, 0, 1)),
    ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, -1, 0), (-1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (-1, 0, 0), (0, 1, 0)),
    ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
), dtype=np.float64)


def roughness_for_exponent(n):
    """The Roughness whose modified Phong exponent (the scene's Glossy Model)
    Kajiya's export makes n."""
    if REPO_ROOT not in sys.path:
        sys.path.insert(0, REPO_ROOT)
    from addon.export.materials import exponent_to_roughness
    return exponent_to_roughness(n)


# --------------------------------------------------------------------------
# Cubemap and equirect maths (pure numpy; arrays of directions shape (..., 3))
# --------------------------------------------------------------------------

def direction_to_face_uv(d):
    """Direction(s) -> (face index 0..5, u, v) under the module's convention."""
    d = np.asarray(d, dtype=np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    use_x = (ax >= ay) & (ax >= az)
    use_y = ~use_x & (ay >= az)
    use_z = ~use_x & ~use_y
    face = np.where(use_x, np.where(x >= 0, 0, 1),
                    np.where(use_y, np.where(y >= 0, 2, 3),
                             np.where(z >= 0, 4, 5))).astype(np.int64)
    m = np.where(use_x, ax, np.where(use_y, ay, az))
    m = np.where(m > 0.0, m, 1.0)
    r = FACE_AXES[face, 1]
    up = FACE_AXES[face, 2]
    u = 0.5 * (1.0 + np.sum(d * r, axis=-1) / m)
    v = 0.5 * (1.0 + np.sum(d * up, axis=-1) / m)
    return face, u, v


def face_uv_to_direction(face, u, v):
    """Inverse of direction_to_face_uv (unnormalised: F + (2u-1) R + (2v-1) U)."""
    face = np.asarray(face)
    u = np.asarray(u, dtype=np.float64)[..., None]
    v = np.asarray(v, dtype=np.float64)[..., None]
    ax = FACE_AXES[face]
    return ax[..., 0, :] + (2.0 * u - 1.0) * ax[..., 1, :] + (2.0 * v - 1.0) * ax[..., 2, :]


def _bilinear(image, x, y, wrap_x):
    """Bilinear lookup of (..., H, W, C) arrays at texel coordinates x, y
    (texel centres at i + 0.5); x wraps if wrap_x, else clamps; y clamps."""
    h, w = image.shape[-3:-1]
    i0, j0 = np.floor(x - 0.5), np.floor(y - 0.5)
    fx, fy = (x - 0.5 - i0)[..., None], (y - 0.5 - j0)[..., None]
    i0, j0 = i0.astype(np.int64), j0.astype(np.int64)
    i1, j1 = i0 + 1, np.clip(j0 + 1, 0, h - 1)
    i0, i1 = (i0 % w, i1 % w) if wrap_x else (np.clip(i0, 0, w - 1), np.clip(i1, 0, w - 1))
    j0 = np.clip(j0, 0, h - 1)
    bottom = (1.0 - fx) * image[..., j0, i0, :] + fx * image[..., j0, i1, :]
    top = (1.0 - fx) * image[..., j1, i0, :] + fx * image[..., j1, i1, :]
    return (1.0 - fy) * bottom + fy * top


def cubemap_lookup(faces, d):
    """Bilinear lookup of the cubemap `faces` (array (6, H, W, C), rows
    bottom-first, or a sequence of six (H, W, C) arrays) in direction(s) d.
    Filtering stays inside one face, clamped to its edge texels."""
    faces = np.asarray(faces)
    _, h, w, c = faces.shape
    d = np.asarray(d, dtype=np.float64)
    f, u, v = (a.ravel() for a in direction_to_face_uv(d.reshape(-1, 3)))
    out = np.empty((len(f), c))
    for k in range(6):
        m = f == k
        out[m] = _bilinear(faces[k], u[m] * w, v[m] * h, wrap_x=False)
    return out.reshape(d.shape[:-1] + (c,))


def direction_to_equirect(d):
    """Cycles' Environment Texture mapping: direction(s) -> (u, v)."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    u = 0.5 - np.arctan2(d[..., 1], d[..., 0]) / (2.0 * math.pi)
    v = 0.5 + np.arcsin(np.clip(d[..., 2], -1.0, 1.0)) / math.pi
    return u, v


def equirect_to_direction(u, v):
    """Inverse of direction_to_equirect (unit vectors)."""
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    phi = (0.5 - u) * 2.0 * math.pi
    elev = (v - 0.5) * math.pi
    c = np.cos(elev)
    return np.stack((c * np.cos(phi), c * np.sin(phi), np.sin(elev)), axis=-1)


def equirect_lookup(image, d):
    """Bilinear lookup of an equirect array (H, W, C), rows bottom-first,
    wrapping in u and clamping in v (as Cycles does)."""
    image = np.asarray(image)
    h, w, _ = image.shape
    u, v = direction_to_equirect(d)
    return _bilinear(image, u * w, v * h, wrap_x=True)


# --------------------------------------------------------------------------
# Sky
# --------------------------------------------------------------------------

def sun_direction():
    e = math.radians(SUN_ELEVATION_DEG)
    a = math.radians(SUN_AZIMUTH_DEG)
    return np.array((math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)))


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def sky_radiance(d):
    """Linear RGB radiance of the procedural sky in direction(s) d."""
    d = np.asarray(d, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    z = d[..., 2:3]
    t = np.sqrt(np.clip(z, 0.0, 1.0))
    sky = (1.0 - t) * SKY_HORIZON + t * SKY_ZENITH
    # Blend into the ground over ~3 degrees below the horizon (a few texels of
    # a 128 px face, so the cubemap resolves it).
    g = _smoothstep(-0.05, 0.0, z)
    rad = g * sky + (1.0 - g) * GROUND
    r0 = math.radians(SUN_RADIUS_DEG)
    de = math.radians(SUN_EDGE_DEG) / 2.0
    cos_angle = np.sum(d * sun_direction(), axis=-1, keepdims=True)
    w = _smoothstep(math.cos(r0 + de), math.cos(r0 - de), cos_angle)
    return rad + w * SUN_RADIANCE


def make_cubemap(size=CUBEMAP_SIZE):
    """The sky sampled at the texel centres of six faces: (6, size, size, 3)."""
    c = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(c, c)  # u varies along columns, v along rows (row 0 = bottom)
    faces = np.empty((6, size, size, 3))
    for f in range(6):
        faces[f] = sky_radiance(face_uv_to_direction(np.full(u.shape, f), u, v))
    return faces


def bake_equirect(faces, width, height, supersample=EQUIRECT_SUPERSAMPLE):
    """Resample the cubemap into an equirect array (height, width, 3), rows
    bottom-first, each texel the mean of supersample^2 bilinear lookups."""
    out = np.zeros((height, width, 3))
    s = supersample
    for a in range(s):
        for b in range(s):
            u = (np.arange(width) + (a + 0.5) / s) / width
            v = (np.arange(height) + (b + 0.5) / s) / height
            uu, vv = np.meshgrid(u, v)
            out += cubemap_lookup(faces, equirect_to_direction(uu, vv))
    return out / (s * s)


def float_image(name, rgb):
    """A packed float image from an (H, W, 3) array, rows bottom-first."""
    h, w, _ = rgb.shape
    img = bpy.data.images.new(name, w, h, alpha=False, float_buffer=True)
    img.colorspace_settings.name = "Linear Rec.709"
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = rgb
    img.pixels.foreach_set(rgba.ravel())
    img.update()
    img.pack()
    img.use_fake_user = True
    return img


# --------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------

def glossy_material(name, colour, roughness):
    mat, nt, out = cb._new_material(name)
    bsdf = nt.nodes.new("ShaderNodeBsdfGlossy")
    items = bsdf.bl_rna.properties["distribution"].enum_items
    if "BECKMANN" in items.keys():
        bsdf.distribution = 'BECKMANN'
    bsdf.inputs["Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    nt.links.new(bsdf.outputs["BSDF"], out.inputs["Surface"])
    mat.diffuse_color = (*colour, 1.0)
    mat.metallic = 1.0
    mat.roughness = roughness
    return mat


def setup_sky(scene):
    faces = make_cubemap()
    face_images = [float_image(f"Sky_{n}", faces[i]) for i, n in enumerate(FACE_NAMES)]
    w, h = EQUIRECT_SIZE
    equirect = float_image("Sky_equirect", bake_equirect(faces, w, h))

    world, nt = cb.new_world()
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    env.location = (-300, 0)
    env.image = equirect
    env.projection = 'EQUIRECTANGULAR'
    env.interpolation = 'Linear'
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputWorld")
    out.location = (300, 0)
    nt.links.new(env.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])
    scene.world = world

    k = world.kajiya
    k.use_cubemap = True
    k.strength = 1.0
    for name, img in zip(FACE_NAMES, face_images):
        setattr(k, "cubemap_" + name, img)
    return faces


def setup_camera(scene):
    cam = cb.setup_camera(scene)  # vertical FOV, sensor, clipping as the Cornell box
    cam.location = CAMERA_LOCATION
    q = Vector(CAMERA_DIRECTION).normalized().to_track_quat('-Z', 'Y')
    up = q @ Vector((0.0, 1.0, 0.0))
    if up.dot(Vector(CAMERA_UP).normalized()) < 0.999:
        raise RuntimeError(f"camera up {tuple(up)} does not match {CAMERA_UP}")
    cam.rotation_mode = 'QUATERNION'
    cam.rotation_quaternion = q
    return cam


def build(path):
    """Build the three-spheres scene from an empty file and save it to `path`."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # world.kajiya exists only while the add-on is registered (registering
    # before or after read_factory_settings both work; after is the safe order).
    if not hasattr(bpy.types.World, "kajiya"):
        if REPO_ROOT not in sys.path:
            sys.path.insert(0, REPO_ROOT)
        import addon
        addon.register()
    scene = bpy.context.scene
    scene.name = "ThreeSpheres"

    floor = cb.diffuse_material("Floor", FLOOR)
    light = cb.emission_material("Light", LIGHT_STRENGTH)

    zf = -1.0
    cb.quad_object("Floor", [(-1.0, -2.0, zf), (2.0, -2.0, zf), (2.0, 1.5, zf), (-1.0, 1.5, zf)],
                   (0, 0, 1), floor)
    zl = 2.99
    cb.quad_object("Light", [(-1.5, -0.5, zl), (-0.5, -0.5, zl), (-0.5, 0.5, zl), (-1.5, 0.5, zl)],
                   (0, 0, -1), light)

    for name, colour, n, centre in SPHERES:
        mat = glossy_material(name, colour, roughness_for_exponent(n))
        cb.uv_sphere_object(f"Sphere_n{n:g}", centre, SPHERE_RADIUS, mat)

    setup_sky(scene)
    setup_camera(scene)
    cb.setup_render(scene, bounces=8, resolution=RESOLUTION)
    return cb.save(path)


def main(argv=None):
    return cb.run(build, argv, "three_spheres.py")


if __name__ == "__main__":
    sys.exit(main())
