"""Kajiya against Cycles on the same .blend: brightness in Cycles' units for
every light type, and the converged Cornell box within the measured noise."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import block_z, render_to_array, sidak_z

LIGHT_CASES = ["point", "soft_point", "sphere", "square", "rectangle_scaled", "disk", "emissive_mesh", "world",
               "spot_edge", "sun", "sun_disk"]
# Sidak over every z score in this module: 4x4 pixel light cases, and the
# Cornell box's 8x8 blocks x 3 channels.
Z_LIGHTS = sidak_z(0.01, len(LIGHT_CASES) + 1)


def lit_floor(bpy, case):
    """A grey floor seen through a long lens from above, lit by one light."""
    scene = bscenes.empty(bpy, res=4, samples=4096)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    cam = bscenes.camera(bpy, scene, location=(0.2, 0.1, 0.5), rotation=(0, 0, 0), lens=2000.0)
    cam.data.clip_start = 0.01
    if case == "world":
        bscenes.world(bpy, scene, color=(0.3, 0.6, 0.9), strength=1.5)
        return scene
    if case == "emissive_mesh":
        bscenes.plane(bpy, scene, "Emitter", 1.0, 1.0, bscenes.emission(bpy, 3.0))
        return scene
    kind = {"point": "POINT", "soft_point": "POINT", "sphere": "POINT", "spot_edge": "SPOT",
            "sun": "SUN", "sun_disk": "SUN"}.get(case, "AREA")
    light = bpy.data.lights.new("Light", kind)
    light.energy = 20.0
    obj = bpy.data.objects.new("Light", light)
    scene.collection.objects.link(obj)
    obj.location = (0.0, 0.0, 1.2)
    if case == "point":
        light.shadow_soft_size = 0.0
    elif case == "soft_point":
        light.shadow_soft_size = 0.2
        assert light.use_soft_falloff  # Blender's default
    elif case == "sphere":
        light.shadow_soft_size = 0.2
        light.use_soft_falloff = False
    elif case == "square":
        light.shape, light.size = 'SQUARE', 0.8
    elif case == "rectangle_scaled":
        light.shape, light.size, light.size_y = 'RECTANGLE', 0.5, 0.3
        obj.scale = (2.0, 1.5, 1.0)
        obj.rotation_euler = (0.2, -0.1, 0.3)
    elif case == "disk":
        light.shape, light.size = 'DISK', 0.7
    elif case == "spot_edge":
        # The floor point sits in the cone's blend: the mask is neither 0 nor 1.
        light.shadow_soft_size = 0.05
        light.spot_size, light.spot_blend = 0.5, 0.6
        obj.rotation_euler = (0.2, 0.0, 0.0)
    elif case in ("sun", "sun_disk"):
        light.energy = 3.0
        light.angle = 0.0 if case == "sun" else 0.3
        obj.rotation_euler = (0.4, 0.3, 0.0)
    return scene


def pixel_stats(img):
    v = img[..., :3].mean(axis=-1).ravel().astype(np.float64)
    return v.mean(), v.std(ddof=1) / math.sqrt(v.size)


@pytest.mark.parametrize("case", LIGHT_CASES)
def test_light_brightness_matches_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    lit_floor(bpy, case)
    k = pixel_stats(render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA"))
    c = pixel_stats(render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES"))
    assert k[0] > 0.01
    # A delta light has no noise here: then float rounding sets the scale.
    se = math.hypot(k[1], c[1]) + 1e-5 * c[0]
    assert abs(k[0] - c[0]) < Z_LIGHTS * se, f"{case}: Kajiya {k}, Cycles {c}"


def test_converged_cornell_box_agrees_with_cycles(bpy_kajiya, cornell_blend, tmp_path):
    """Same file, Cycles with a 1 px box filter and no denoising or clamping,
    linear EXR. Each engine renders twice with independent seeds; the noise of
    every 8x8 block mean comes from those two estimates (kajiya_test_util.block_z),
    so the tolerance is the measured standard error, Sidak-corrected."""
    bpy = bpy_kajiya
    res, spp, block = 64, 1024, 8
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            bpy.ops.wm.open_mainfile(filepath=cornell_blend)
            scene = bpy.context.scene
            scene.render.resolution_x = scene.render.resolution_y = res
            scene.kajiya.samples = scene.cycles.samples = spp
            scene.kajiya.seed = scene.cycles.seed = seed
            scene.kajiya.max_bounces = scene.cycles.max_bounces = 8
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{engine}{seed}.exr"), engine)
    for img in images.values():
        assert np.all(np.isfinite(img))
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        block, rel_floor=1e-3)
    threshold = sidak_z(0.01, z.size)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (
        f"block {worst}: Kajiya {mk[worst]:.5f} vs Cycles {mc[worst]:.5f}, z = {z[worst]:.2f} "
        f"(threshold {threshold:.2f})")
    # And the image as a whole is the same brightness (0.5%: a systematic
    # bias of that size would also show up in the blocks above).
    assert abs(mk.mean() / mc.mean() - 1.0) < 0.005
