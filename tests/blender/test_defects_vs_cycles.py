"""Issue 22's defects against Cycles in the same process: colours above 1,
shading normals at the silhouette, glass resting on a floor, glass modelled
as one plane."""

import math

import numpy as np
import pytest

import bscenes
from bscenes import node_material
from kajiya_test_util import block_z, render_to_array, sidak_z


def pixel_stats(img):
    v = img[..., :3].mean(axis=-1).ravel().astype(np.float64)
    return v.mean(), v.std(ddof=1) / math.sqrt(v.size)


def bright_floor(bpy, case):
    """A floor of albedo 1.2 (a Diffuse colour, or a float image of 1.2 into
    it) under a sun, seen from above; direct light only."""
    scene = bscenes.empty(bpy, res=4, samples=64)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    if case == "color":
        mat = bscenes.diffuse(bpy, (1.2, 1.2, 1.2))
    else:
        img = bpy.data.images.new("Bright", 4, 4, float_buffer=True)
        img.pixels.foreach_set(np.tile([1.2, 1.2, 1.2, 1.0], 16).astype(np.float32))
        img.pack()

        def build(nt):
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image = img
            d = nt.nodes.new("ShaderNodeBsdfDiffuse")
            nt.links.new(tex.outputs["Color"], d.inputs["Color"])
            return d
        mat = node_material(bpy, build, "BrightTexture")
    bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, mat)
    cam = bscenes.camera(bpy, scene, location=(0.2, 0.1, 0.5), rotation=(0, 0, 0), lens=2000.0)
    cam.data.clip_start = 0.01
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy, light.angle = 3.0, 0.0
    obj = bpy.data.objects.new("Sun", light)
    scene.collection.objects.link(obj)
    obj.rotation_euler = (0.4, 0.3, 0.0)
    return scene


@pytest.mark.parametrize("case", ["color", "texture"])
def test_a_colour_above_one_is_not_clamped(bpy_kajiya, tmp_path, case):
    """Cycles takes a Diffuse colour of 1.2 (or an image brighter than
    white) as given; Kajiya clamped it to 1, 17% darker. A sun at angle 0
    and one bounce: noiseless up to float rounding."""
    bpy = bpy_kajiya
    bright_floor(bpy, case)
    k = pixel_stats(render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA"))
    c = pixel_stats(render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES"))
    expected = 1.2 / math.pi * 3.0 * math.cos(0.4) * math.cos(0.3)  # E = 3 cos(theta), f = 1.2 / pi
    assert abs(c[0] / expected - 1) < 1e-3, (c, expected)  # Cycles does not clamp either
    se = math.hypot(k[1], c[1]) + 1e-5 * c[0]
    assert abs(k[0] - c[0]) < sidak_z(0.01, 2) * se, f"{case}: Kajiya {k}, Cycles {c}"


# ---- shading normals: smooth spheres in a white furnace, against Cycles ----

def furnace_sphere(bpy, kind, res, spp):
    """An 80-face smooth-shaded icosphere of white Lambert or IOR 1.5 glass
    in a uniform world of 0.5, filling most of the view."""
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 64
    for name in ("diffuse_bounces", "glossy_bounces", "transmission_bounces", "transparent_max_bounces"):
        setattr(scene.cycles, name, 64)
    scene.cycles.caustics_reflective = scene.cycles.caustics_refractive = True
    bscenes.world(bpy, scene, color=(0.5, 0.5, 0.5))
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=1.0)
    ob = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    if kind == "glass":
        mat = node_material(bpy, bscenes.shader("ShaderNodeBsdfGlass", Color=(1, 1, 1, 1), Roughness=0.0, IOR=1.5))
    else:
        mat = bscenes.diffuse(bpy, (1, 1, 1))
    ob.data.materials.append(mat)
    cam = bscenes.camera(bpy, scene, location=(0, 0, 3), rotation=(0, 0, 0))
    cam.data.sensor_fit, cam.data.sensor_width, cam.data.lens = 'HORIZONTAL', 36.0, 50.0
    return scene


def rings(shape, n=8):
    h, w = shape
    y, x = np.mgrid[0:h, 0:w]
    r = np.hypot(x + 0.5 - w / 2, y + 0.5 - h / 2) / (w / 2)
    return [(r >= a) & (r < a + 1.0 / n) for a in np.arange(n) / n]


@pytest.mark.parametrize("kind", ["lambert", "glass"])
def test_smooth_sphere_in_a_furnace_agrees_with_cycles_ring_by_ring(bpy_kajiya, tmp_path, kind):
    """The view below the interpolated normal at a smooth silhouette: Kajiya
    returned 0 there, Cycles shades it. Each engine renders twice with
    independent seeds, each ring's noise from the two (as block_z does);
    before, the rim ring was darker than Cycles' (glass: 104 pixels below
    0.4 against Cycles' 64; Lambert: 8 against none)."""
    bpy = bpy_kajiya
    res, spp = 64, 64
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene = furnace_sphere(bpy, kind, res, spp)
            scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{engine}{seed}.exr"), engine)[..., :3].mean(-1)
    z_max = sidak_z(0.01, 8 * 2)
    for k, ring in enumerate(rings((res, res))):
        stats = {}
        for engine in ("KAJIYA", "CYCLES"):
            a, b = images[engine, 1].astype(np.float64), images[engine, 2].astype(np.float64)
            stats[engine] = (((a + b) / 2)[ring].mean(), ((a - b) ** 2 / 4)[ring].sum() / ring.sum() ** 2)
        (mk, vk), (mc, vc) = stats["KAJIYA"], stats["CYCLES"]
        z = (mk - mc) / math.sqrt(vk + vc + (1e-4 * mc) ** 2)
        assert abs(z) < z_max, f"{kind} ring {k}: Kajiya {mk:.5f}, Cycles {mc:.5f}, z = {z:.2f}"


# ---- glass radiance scaling: a pane as one plane, a camera inside glass ----

def glass_view(bpy, case):
    """An emitter of strength 2 seen through glass of IOR 1.5, world black:
    a pane modelled as one plane (the ray enters glass and never leaves),
    or the camera inside a closed glass box looking out."""
    scene = bscenes.empty(bpy, res=4, samples=256)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 8
    scene.cycles.transmission_bounces = scene.cycles.glossy_bounces = 8
    scene.cycles.caustics_reflective = scene.cycles.caustics_refractive = True
    bscenes.world(bpy, scene, strength=0.0)
    glass = node_material(bpy, bscenes.shader("ShaderNodeBsdfGlass", Color=(1, 1, 1, 1), Roughness=0.0, IOR=1.5))
    bscenes.plane(bpy, scene, "Emitter", 20.0, -3.0, bscenes.emission(bpy, 2.0))
    if case == "pane":
        bscenes.plane(bpy, scene, "Pane", 20.0, 0.0, glass)
    else:
        bscenes.cube(bpy, scene, "Box", glass, size=2.0).location = (0, 0, 1.0)  # spans z in [0, 2]
    cam = bscenes.camera(bpy, scene, location=(0.05, 0.02, 1.0), rotation=(0, 0, 0), lens=2000.0)
    cam.data.clip_start = 0.01
    return scene


@pytest.mark.parametrize("case", ["pane", "camera_inside"])
def test_radiance_through_unclosed_glass_is_as_cycles(bpy_kajiya, tmp_path, case):
    """Kajiya carries radiance as Cycles does, without the 1/eta^2 of basic
    radiance (bsdf.c): through a pane of one plane it scaled by 1/2.25
    (0.853 where Cycles gives 1.92), from inside glass by 2.25. At normal
    incidence both give (1 - F) L = 0.96 x 2."""
    bpy = bpy_kajiya
    glass_view(bpy, case)
    k = pixel_stats(render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA"))
    c = pixel_stats(render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES"))
    assert abs(c[0] - 0.96 * 2.0) < 5 * c[1] + 2e-3, c
    se = math.hypot(k[1], c[1]) + 1e-5 * c[0]
    assert abs(k[0] - c[0]) < sidak_z(0.01, 2) * se, f"{case}: Kajiya {k}, Cycles {c}"


# ---- glass resting on a floor -----------------------------------------------

def glass_on_floor(bpy, offset, res=32, spp=128, floor="diffuse"):
    """A unit glass cube (IOR 1.5) whose bottom face is `offset` above a
    floor's plane (0: resting on it, the common case), under a white-blue
    world, seen from above at an angle."""
    scene = bscenes.empty(bpy, res=res, samples=spp)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 8
    scene.cycles.caustics_reflective = scene.cycles.caustics_refractive = True
    if floor == "emission":
        bscenes.world(bpy, scene, strength=0.0)
        mat = bscenes.emission(bpy, 1.0)
    else:
        bscenes.world(bpy, scene, color=(0.8, 0.9, 1.0))
        mat = bscenes.diffuse(bpy, (0.5, 0.5, 0.5))
    bscenes.plane(bpy, scene, "Floor", 10.0, 0.0, mat)
    glass = node_material(bpy, bscenes.shader("ShaderNodeBsdfGlass", Color=(1, 1, 1, 1), Roughness=0.0, IOR=1.5))
    bscenes.cube(bpy, scene, "Glass", glass, size=1.0).location = (0, 0, 0.5 + offset)
    bscenes.camera(bpy, scene, location=(0, -2.4, 1.8), rotation=(math.radians(55), 0, 0), lens=50)
    return scene


def two_seeds(bpy, tmp_path, engine, offset, tag, **kw):
    out = []
    for seed in (1, 2):
        scene = glass_on_floor(bpy, offset, **kw)
        scene.kajiya.seed = scene.cycles.seed = seed
        out.append(render_to_array(bpy, str(tmp_path / f"{tag}{engine}{seed}.exr"), engine))
    return out


def test_an_emitting_floor_under_resting_glass_is_seen_as_cycles_sees_it(bpy_kajiya, tmp_path):
    """The ray inside the glass meets the floor and the glass's bottom face at
    the same t: when the face won, the refracted ray, spawned on the floor's
    plane, met the floor at t = 0 (no hit) and passed under it. An emitting
    floor seen straight through the resting cube: before 0.29 against
    Cycles' 0.960 = (1 - F) L through the top face alone; both engines see
    the floor in contact."""
    bpy = bpy_kajiya
    scene = glass_on_floor(bpy, 0.0, res=4, spp=256, floor="emission")
    cam = scene.camera
    cam.location, cam.rotation_euler, cam.data.lens = (0.05, 0.02, 3.0), (0, 0, 0), 400.0
    k = pixel_stats(render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA"))
    c = pixel_stats(render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES"))
    se = math.hypot(k[1], c[1]) + 1e-5 * c[0]
    assert abs(k[0] - c[0]) < sidak_z(0.01, 1) * se, f"Kajiya {k}, Cycles {c}"


@pytest.mark.parametrize("offset", [0.0, 0.001])
def test_glass_resting_on_a_floor_renders_as_touching(bpy_kajiya, tmp_path, offset):
    """Resting (offset 0): Kajiya's coin toss between the coincident faces
    made it speckled grey (a block 0.63 where the touching cube gives 0.39).
    Now it renders as touching: as Cycles renders the cube sunk into the
    floor by 1 mm, blockwise within the noise of two seeds each. (Cycles'
    own resting cube is darker still, 0.28: its rays spawned on the shared
    plane meet the other surface at t = 0 and the floor under the glass
    receives no light at all, not even from a lamp inside the glass; that
    is not reproduced.) Lifted by 1 mm both engines agree as before."""
    bpy = bpy_kajiya
    k = two_seeds(bpy, tmp_path, "KAJIYA", offset, "k")
    c = two_seeds(bpy, tmp_path, "CYCLES", -0.001 if offset == 0.0 else offset, "c")
    z, mk, mc = block_z(k[0], k[1], c[0], c[1], 4, rel_floor=2e-3)
    threshold = sidak_z(0.01, z.size * 2)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (worst, mk[worst], mc[worst], z[worst], threshold)


def test_principled_clamps_above_one_only_where_cycles_does(bpy_kajiya):
    """Cycles' Principled BSDF keeps a base colour of 1.2 in its diffuse but
    clamps it to 1 for the metal's F0 and the transmission tint
    (clamped_base_color in svm/closure.h): the export does the same."""
    bpy = bpy_kajiya
    import addon._core as K
    from addon.export import materials
    bscenes.empty(bpy)
    rows = {}
    for case, inputs in (("diffuse", {}), ("metal", {"Metallic": 1.0}), ("glass", {"Transmission Weight": 1.0})):
        build = bscenes.shader("ShaderNodeBsdfPrincipled", Base_Color=(1.2, 1.2, 1.2, 1.0), Roughness=0.5,
                               Specular_IOR_Level=0.0, **inputs)
        row, _ = materials.convert(node_material(bpy, build, case))
        rows[case] = {int(row[4 + K.LOBE_FLOATS * i]): float(row[5 + K.LOBE_FLOATS * i]) for i in range(int(row[3]))}
    assert rows["diffuse"][K.LOBE_LAMBERT] == pytest.approx(1.2)
    assert max(rows["metal"].values()) == pytest.approx(1.0)
    assert rows["glass"][K.LOBE_DIELECTRIC] == pytest.approx(1.0)


@pytest.mark.parametrize("clip_end", [3.0, 6.0])
def test_camera_sees_an_area_lamp_only_within_the_far_clip_as_cycles(bpy_kajiya, tmp_path, clip_end):
    """A square lamp facing a camera 5 away: past a far clip of 3 neither
    engine shows it (Kajiya did: 3.98 over a black world), within 6 both do."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=4, samples=16)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    light = bpy.data.lights.new("Lamp", "AREA")
    light.shape, light.size, light.energy = 'SQUARE', 2.0, 50.0
    obj = bpy.data.objects.new("Lamp", light)
    scene.collection.objects.link(obj)  # at the origin, emitting down -z, toward the camera
    obj.visible_camera = True
    cam = bscenes.camera(bpy, scene, location=(0.05, 0.02, -5.0), rotation=(math.pi, 0, 0), lens=200.0)
    cam.data.clip_end = clip_end
    k = pixel_stats(render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA"))
    c = pixel_stats(render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES"))
    assert (c[0] > 0.1) == (clip_end > 5.0), c
    assert abs(k[0] - c[0]) < sidak_z(0.01, 2) * (math.hypot(k[1], c[1]) + 1e-4 * c[0] + 1e-6), (k, c)
