"""The World's node tree as Cycles evaluates it: a Sky Texture, an HDRI
rotated by a Mapping node, a Light Path mix, each against Cycles or a
closed form; the importance map follows the evaluated world; constant and
plain-image worlds keep their fast paths."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import block_z, both, render_to_array, sidak_z
from test_microfacet_cycles import uv_sphere

RES, BLOCK = 16, 4


def sky_world(bpy, scene, kind='MULTIPLE_SCATTERING', elevation=15.0, disc=True, strength=1.0):
    w = bscenes.world(bpy, scene, strength=strength)
    nt = w.node_tree
    sky = nt.nodes.new("ShaderNodeTexSky")
    sky.sky_type, sky.sun_elevation, sky.sun_rotation, sky.sun_disc = kind, math.radians(elevation), 0.6, disc
    e = math.radians(elevation)
    sky.sun_direction = (math.cos(e) * math.sin(0.6), math.cos(e) * math.cos(0.6), math.sin(e))  # Preetham's
    nt.links.new(sky.outputs[0], nt.nodes["Background"].inputs["Color"])
    return w


def plane_and_sphere(bpy, scene):
    """A grey floor and a grey ball on it, the camera looking down at both."""
    grey = bscenes.diffuse(bpy, (0.5, 0.5, 0.5))
    bscenes.plane(bpy, scene, "Floor", 40.0, 0.0, grey)
    ball = uv_sphere(bpy, scene, grey, radius=1.0, nu=32, nv=16)
    ball.location = (0.0, 0.0, 1.0)
    bscenes.camera(bpy, scene, location=(0.0, -7.0, 5.0), rotation=(math.radians(55), 0.0, 0.0), lens=35.0)


def assert_agree(images, n_tests, rel_floor=1e-3):
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        BLOCK, rel_floor=rel_floor)
    threshold = sidak_z(0.01, n_tests)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (worst, mk[worst], mc[worst], z[worst], threshold)
    return mk, mc


SKY_CASES = [('MULTIPLE_SCATTERING', 15.0), ('MULTIPLE_SCATTERING', 50.0), ('SINGLE_SCATTERING', 30.0),
             ('PREETHAM', 40.0)]
VIEW_CASES = ['MULTIPLE_SCATTERING', 'SINGLE_SCATTERING', 'PREETHAM']
# Sidak over every block and channel of every sky case and view.
Z_SKY = (len(SKY_CASES) + len(VIEW_CASES)) * (RES // BLOCK) ** 2 * 3


@pytest.mark.parametrize("kind,elevation", SKY_CASES)
def test_sky_lights_a_plane_and_sphere_as_in_cycles(bpy_kajiya, tmp_path, kind, elevation):
    """The sky (and the sun disc of the scattering models, a 0.55 degree
    cone) lights the scene as in Cycles; the disc's own sampling cone keeps
    the noise low (in the 1024 x 512 map it is a cell or two, for BSDF rays
    alone a firefly)."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=64)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    # Scaled down (Preetham less): a sky in W/m^2 outshines everything by orders of magnitude.
    sky_world(bpy, scene, kind, elevation, strength=0.1 if kind == 'PREETHAM' else 1e-3)
    plane_and_sphere(bpy, scene)
    images = both(bpy, tmp_path, 128, "sky")
    mk, mc = assert_agree(images, Z_SKY)
    assert mk.mean() > 1e-3
    # The sun is sampled: two independent renders agree within 2% over the image.
    k1, k2 = images["KAJIYA", 1][..., :3].mean(), images["KAJIYA", 2][..., :3].mean()
    assert abs(k1 - k2) < 0.02 * (k1 + k2) / 2, (k1, k2)


@pytest.mark.parametrize("kind", VIEW_CASES)
def test_sky_seen_by_the_camera_matches_cycles(bpy_kajiya, tmp_path, kind):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=16)
    sky_world(bpy, scene, kind, 20.0, disc=False)
    bscenes.camera(bpy, scene, location=(0, 0, 1), rotation=(math.radians(85), 0, 0.4), lens=12.0)
    images = both(bpy, tmp_path, 16, "view")
    mk, _ = assert_agree(images, Z_SKY, rel_floor=2e-3)
    assert mk.mean() > 0.1


def spot_image(bpy, name="Spot", w=64, h=32):
    """An equirect image: dim blue sky, one bright 3x3 texel spot at u = 0.25, v = 0.7."""
    img = bpy.data.images.new(name, w, h, float_buffer=True)
    px = np.zeros((h, w, 4), np.float32)
    px[..., :3] = (0.05, 0.07, 0.1)
    px[..., 3] = 1.0
    cx, cy = w // 4, int(0.7 * h)
    px[cy - 1:cy + 2, cx - 1:cx + 2, :3] = (200.0, 180.0, 150.0)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def rotated_hdri_world(bpy, scene, image, angle):
    w = bscenes.world(bpy, scene)
    nt = w.node_tree
    tc, mp, env = (nt.nodes.new(k) for k in ("ShaderNodeTexCoord", "ShaderNodeMapping", "ShaderNodeTexEnvironment"))
    env.image = image
    mp.inputs["Rotation"].default_value = (0.0, 0.0, angle)
    nt.links.new(tc.outputs["Generated"], mp.inputs["Vector"])
    nt.links.new(mp.outputs["Vector"], env.inputs["Vector"])
    nt.links.new(env.outputs["Color"], nt.nodes["Background"].inputs["Color"])
    return w


def hdri_scene(bpy, angle):
    scene = bscenes.empty(bpy, res=RES, samples=64)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    rotated_hdri_world(bpy, scene, spot_image(bpy), angle)
    ball = uv_sphere(bpy, scene, bscenes.diffuse(bpy, (0.8, 0.8, 0.8)), radius=1.0, nu=32, nv=16)
    ball.location = (0.0, 0.0, 0.0)
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 0.0), rotation=(math.radians(90), 0.0, 0.0), lens=20.0)
    return scene


def test_hdri_rotated_by_a_mapping_node_matches_cycles(bpy_kajiya, tmp_path):
    """The spot, turned 90 degrees about Z by the Mapping node, lights the
    ball from its new side; the camera sees the background turned too."""
    bpy = bpy_kajiya
    hdri_scene(bpy, math.radians(90))
    images = both(bpy, tmp_path, 256, "hdri")
    assert_agree(images, (RES // BLOCK) ** 2 * 3)


def test_importance_map_follows_the_rotation(bpy_kajiya, tmp_path):
    """Rendered with the rotation in the node tree and with the image itself
    rotated (today's image path, whose map follows its pixels), the ball's
    noise is alike: the program's map has the spot where the program puts
    it. A map of the unrotated image would miss the spot and be many times
    noisier."""
    bpy = bpy_kajiya

    def noise(tag):
        """The per-pixel variance of a render (from two seeds), the image's mean and its standard error."""
        a = render_to_array(bpy, str(tmp_path / f"{tag}1.exr"), "KAJIYA")[..., :3].astype(np.float64)
        bpy.context.scene.kajiya.seed = 2
        b = render_to_array(bpy, str(tmp_path / f"{tag}2.exr"), "KAJIYA")[..., :3].astype(np.float64)
        var = (a - b) ** 2 / 2.0
        return float(var.mean()), float((a + b).mean() / 2.0), math.sqrt(var.sum() / 2.0) / a.size

    scene = hdri_scene(bpy, math.radians(90))
    scene.kajiya.samples = 32
    program_noise, program_mean, program_se = noise("program")
    # The same world as one image: the rotation about Z by 90 degrees looks
    # the image up at R d, so the spot moves to u + 1/4 (u = 0.5 - atan2(y, x) / 2 pi).
    img = bpy.data.images["Spot"]
    w, h = img.size
    px = np.array(img.pixels[:], np.float32).reshape(h, w, 4)
    shifted = bpy.data.images.new("Shifted", w, h, float_buffer=True)
    shifted.pixels.foreach_set(np.roll(px, w // 4, axis=1).ravel())
    shifted.pack()
    nt = scene.world.node_tree
    env = nt.nodes["Environment Texture"]
    env.image = shifted
    for link in list(env.inputs["Vector"].links):
        nt.links.remove(link)
    scene.kajiya.seed = 1
    image_noise, image_mean, image_se = noise("image")
    assert abs(program_mean - image_mean) < sidak_z(0.01, 2) * math.hypot(program_se, image_se), (
        program_mean, image_mean, program_se, image_se)
    assert program_noise < 2.0 * image_noise, (program_noise, image_noise)


def light_path_world(bpy, scene, camera_color, light_color):
    """Cycles' classic split: Mix Shader by Is Camera Ray, the camera sees
    one Background, every other ray the other."""
    w = bpy.data.worlds.new("Split")
    scene.world = w
    nt = w.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    lp, mix = nt.nodes.new("ShaderNodeLightPath"), nt.nodes.new("ShaderNodeMixShader")
    lit, seen = nt.nodes.new("ShaderNodeBackground"), nt.nodes.new("ShaderNodeBackground")
    lit.inputs["Color"].default_value = (*light_color, 1.0)
    seen.inputs["Color"].default_value = (*camera_color, 1.0)
    nt.links.new(lp.outputs["Is Camera Ray"], mix.inputs["Fac"])
    nt.links.new(lit.outputs[0], mix.inputs[1])
    nt.links.new(seen.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], out.inputs["Surface"])
    return w


def test_light_path_is_camera_ray_splits_what_the_camera_sees_from_the_light(bpy_kajiya, tmp_path):
    """A plane of albedo 0.5 under a world the camera sees as A and every
    other ray as B: the background pixels are A exactly, the plane's are
    0.5 B (an infinite plane sees the upper hemisphere of a uniform B)."""
    bpy = bpy_kajiya
    a, b = (0.9, 0.2, 0.1), (0.1, 0.4, 0.8)
    scene = bscenes.empty(bpy, res=RES, samples=64)
    light_path_world(bpy, scene, a, b)
    bscenes.plane(bpy, scene, "Floor", 1e4, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    # Looking at the horizon: the upper half sky, the lower half floor.
    bscenes.camera(bpy, scene, location=(0.0, 0.0, 1.0), rotation=(math.radians(90), 0.0, 0.0), lens=30.0)
    img = render_to_array(bpy, str(tmp_path / "lp.exr"), "KAJIYA")[..., :3]
    floor, sky = img[:RES // 2 - 2], img[RES // 2 + 2:]  # rows bottom first
    np.testing.assert_allclose(sky.reshape(-1, 3), np.broadcast_to(a, (sky.size // 3, 3)), rtol=1e-5)
    pixels = floor.reshape(-1, 3).astype(np.float64)
    mean, se = pixels.mean(0), pixels.std(0, ddof=1) / math.sqrt(len(pixels)) + 1e-6
    z = (mean - 0.5 * np.array(b)) / se
    assert np.abs(z).max() < sidak_z(0.01, 3), (mean, 0.5 * np.array(b), z)


def test_constant_and_plain_image_worlds_keep_their_fast_paths(bpy_kajiya):
    from addon.export import world as world_export
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    warnings = []
    # A Mix of two constant Backgrounds folds to a colour: no program.
    w = bscenes.world(bpy, scene, color=(0.2, 0.4, 0.6), strength=2.0)
    nt = w.node_tree
    other, mix = nt.nodes.new("ShaderNodeBackground"), nt.nodes.new("ShaderNodeMixShader")
    other.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    mix.inputs["Fac"].default_value = 0.25
    nt.links.new(nt.nodes["Background"].outputs[0], mix.inputs[1])
    nt.links.new(other.outputs[0], mix.inputs[2])
    nt.links.new(mix.outputs[0], nt.nodes["World Output"].inputs["Surface"])
    rgb, env = world_export.export_world(w, warnings)
    assert env is None and not warnings
    np.testing.assert_allclose(rgb, 0.75 * np.array([0.4, 0.8, 1.2]) + 0.25, rtol=1e-6)
    # One equirect image at its default mapping: the core's image environment.
    w2 = rotated_hdri_world(bpy, scene, spot_image(bpy), 0.0)
    env_node = w2.node_tree.nodes["Environment Texture"]
    for link in list(env_node.inputs["Vector"].links):
        w2.node_tree.links.remove(link)
    rgb, env = world_export.export_world(w2, warnings)
    assert env[0] == world_export.ENV_EQUIRECT and env[1:3] == (64, 32) and not warnings
    # Rotated, it is a program whose map has Cycles' automatic resolution (the image's width).
    w3 = rotated_hdri_world(bpy, scene, spot_image(bpy, "Spot2"), 1.0)
    rgb, env = world_export.export_world(w3, warnings)
    assert env[0] == world_export.ENV_PROGRAM and env[1] == 64 and env[4] is None and not warnings
    # A sky with its disc: a guided sun, the map at least 512 wide.
    w4 = sky_world(bpy, scene, elevation=30.0)
    rgb, env = world_export.export_world(w4, warnings)
    assert env[0] == world_export.ENV_PROGRAM and env[1] == 1024 and not warnings
    sun = np.array(env[4][:3])
    assert abs(math.degrees(math.asin(sun[2])) - 30.0) < 1e-3 and abs(env[4][3] - 0.009512 / 2) < 1e-5


def test_mirror_ball_environment_seen_by_the_camera_matches_cycles(bpy_kajiya, tmp_path):
    """An Environment Texture in Mirror Ball projection through a Mapping
    rotation, seen by the camera: Cycles' direction_to_mirrorball."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=16)
    n = 32
    img = bpy.data.images.new("Ball", n, n, float_buffer=True)
    y, x = np.mgrid[0:n, 0:n] / (n - 1.0)
    px = np.stack([x, y, 1.0 - x * y, np.ones_like(x)], -1).astype(np.float32)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    w = rotated_hdri_world(bpy, scene, img, 0.7)
    w.node_tree.nodes["Environment Texture"].projection = 'MIRROR_BALL'
    bscenes.camera(bpy, scene, location=(0, 0, 0), rotation=(math.radians(70), 0.0, 0.3), lens=14.0)
    images = both(bpy, tmp_path, 16, "ball")
    mk, _ = assert_agree(images, (RES // BLOCK) ** 2 * 3, rel_floor=2e-3)
    assert mk.mean() > 0.1
