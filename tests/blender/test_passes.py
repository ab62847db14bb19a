"""Render passes, transparent film, holdout, ray visibility and the render
region, in a real bpy, against Cycles where that is meaningful.

The passes are read back as Blender hands them to the compositor: a
compositor tree routes one Render Layers output to the image that is saved.
"""

import math
import os

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, converge, record_films_and_tiles, render_to_array, sidak_z


def route_pass(bpy, scene, output):
    """The saved image becomes the Render Layers node's `output` socket."""
    tree = bpy.data.node_groups.new("Passes", "CompositorNodeTree")
    scene.compositing_node_group = tree
    scene.render.use_compositing = True
    tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    layers = tree.nodes.new("CompositorNodeRLayers")
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(layers.outputs[output], out.inputs[0])
    return tree, layers, out


def render_pass(bpy, tmp_path, output, engine, tag=""):
    scene = bpy.context.scene
    route_pass(bpy, scene, output)
    return render_to_array(bpy, str(tmp_path / f"{engine}_{output.replace(' ', '_')}{tag}.exr"), engine)


def uv_sphere(bpy, scene, name, radius, location, material=None, smooth=True):
    import bmesh
    me = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bm.loops.layers.uv.new("UVMap")
    bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=radius, calc_uvs=True)
    bm.to_mesh(me)
    bm.free()
    for poly in me.polygons:
        poly.use_smooth = smooth
    ob = bpy.data.objects.new(name, me)
    scene.collection.objects.link(ob)
    ob.location = location
    if material is not None:
        me.materials.append(material)
    return ob


def passes_scene(bpy, res=24, samples=64):
    """A wall facing the camera, a floor seen at a slant and a smooth sphere."""
    scene = bscenes.empty(bpy, res=res, samples=samples)
    bscenes.camera(bpy, scene, location=(0, -6, 1), lens=35.0)
    bscenes.world(bpy, scene, color=(0.6, 0.7, 0.8))
    grey = bscenes.diffuse(bpy, (0.5, 0.5, 0.5))
    bscenes.mesh(bpy, scene, "Wall", [(-6, 3, -3), (6, 3, -3), (6, 3, 5), (-6, 3, 5)], [(0, 1, 2, 3)], grey)
    bscenes.plane(bpy, scene, "Floor", 12.0, -1.0, bscenes.diffuse(bpy, (0.8, 0.4, 0.2), "Orange"))
    uv_sphere(bpy, scene, "Sphere", 1.0, (0.3, 0.0, 0.2), bscenes.diffuse(bpy, (0.2, 0.6, 0.3), "Green"))
    return scene


def neighbourhood_range(img):
    """Per pixel and channel, the range of the values over its 3x3
    neighbourhood (edge pixels: nan). It bounds the spread of a pixel's
    values inside it, which the neighbours' centres enclose."""
    h, w = img.shape[:2]
    stack = np.stack([img[1 + dy:h - 1 + dy, 1 + dx:w - 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    out = np.full(img.shape, np.nan, np.float64)
    out[1:-1, 1:-1] = stack.max(axis=0) - stack.min(axis=0)
    return out


def test_depth_and_normal_passes_match_cycles(bpy_kajiya, tmp_path):
    """Depth is the camera z-depth (distance along the view axis, not along
    the ray) of each pixel's first sample, 1e10 where it met nothing; Normal
    the mean world-space shading normal, as Cycles writes them."""
    bpy = bpy_kajiya
    n = 64
    scene = passes_scene(bpy, samples=n)
    scene.view_layers[0].use_pass_z = True
    scene.view_layers[0].use_pass_normal = True
    kd = render_pass(bpy, tmp_path, "Depth", "KAJIYA")[..., 0].astype(np.float64)
    cd = render_pass(bpy, tmp_path, "Depth", "CYCLES")[..., 0].astype(np.float64)
    kn = render_pass(bpy, tmp_path, "Normal", "KAJIYA")[..., :3].astype(np.float64)
    cn = render_pass(bpy, tmp_path, "Normal", "CYCLES")[..., :3].astype(np.float64)
    hit = (kd < 1e9) & (cd < 1e9)
    # Both agree on which pixels saw the world (the sky above the wall),
    # but for pixels on its edge, whose first samples may fall either side.
    sky = np.pad(kd >= 1e9, 1, mode="edge")
    edge = np.zeros(kd.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= sky[1 + dy:sky.shape[0] - 1 + dy, 1 + dx:sky.shape[1] - 1 + dx] != sky[1:-1, 1:-1]
    assert np.all(((kd >= 1e9) == (cd >= 1e9)) | edge)
    assert (kd >= 1e9).sum() > 0 and hit.sum() > 200
    # Each engine's depth is of one point of the pixel: they differ by at most
    # the spread of depths inside the pixel.
    spread = neighbourhood_range(np.where(hit, kd, np.nan))
    inner = np.isfinite(spread)
    tol = spread[inner] + 1e-5 * kd[inner]
    assert np.all(np.abs(kd[inner] - cd[inner]) <= tol)
    # The wall faces the camera: its depth is the wall's distance along the
    # view axis (9 m), the same over the whole wall, where the distance along
    # the ray would grow toward the edges.
    wall = inner & (spread < 1e-4)
    assert wall.sum() > 40
    np.testing.assert_allclose(kd[wall & (kd > 8.5)], 9.0, rtol=1e-5)
    # Normal: means over n samples. A pixel's sample normals lie in an interval
    # no wider than its neighbourhood's range, so their standard deviation is
    # at most half of it (Popoviciu); Kajiya's stratified samples only do better.
    nrange = neighbourhood_range(np.where(hit[..., None], kn, np.nan))
    ok = np.all(np.isfinite(nrange), axis=-1)
    se = math.sqrt(2.0) * (nrange[ok] / 2.0) / math.sqrt(n) + 1e-5
    z = np.abs(kn[ok] - cn[ok]) / se
    assert z.max() < sidak_z(0.01, z.size), z.max()
    # The flat wall and floor are exact, and face the camera: -Y and +Z.
    flat = ok & np.all(nrange < 1e-6, axis=-1)
    assert flat.sum() > 40
    np.testing.assert_allclose(kn[flat], cn[flat], atol=1e-5)
    assert np.all(np.isclose(kn[flat], [0, -1, 0], atol=1e-5).all(-1) | np.isclose(kn[flat], [0, 0, 1], atol=1e-5).all(-1))


def test_denoising_passes_match_cycles_and_feed_the_denoise_node(bpy_kajiya, tmp_path):
    """Denoising Albedo and Normal (view_layer.kajiya.denoising_store_passes):
    the camera-space normal and the albedo of the first diffuse-like hit, as
    Cycles' Denoising Data."""
    bpy = bpy_kajiya
    n = 64
    scene = passes_scene(bpy, samples=n)
    scene.view_layers[0].kajiya.denoising_store_passes = True
    scene.view_layers[0].cycles.denoising_store_passes = True
    out = {}
    for engine in ("KAJIYA", "CYCLES"):
        for name in ("Denoising Albedo", "Denoising Normal"):
            out[engine, name] = render_pass(bpy, tmp_path, name, engine)[..., :3].astype(np.float64)
    for name in ("Denoising Albedo", "Denoising Normal"):
        k, c = out["KAJIYA", name], out["CYCLES", name]
        spread = neighbourhood_range(k)
        ok = np.all(np.isfinite(spread), axis=-1)
        se = math.sqrt(2.0) * (spread[ok] / 2.0) / math.sqrt(n) + 1e-4
        z = np.abs(k[ok] - c[ok]) / se
        assert z.max() < sidak_z(0.01, z.size), (name, z.max())
    # Diffuse albedo is the colour: the orange floor, the sky is the world's colour.
    albedo = out["KAJIYA", "Denoising Albedo"]
    assert np.any(np.isclose(albedo, [0.8, 0.4, 0.2], atol=1e-5).all(-1))
    assert np.any(np.isclose(albedo, [0.6, 0.7, 0.8], atol=1e-5).all(-1))
    # Camera space: the wall faces the camera, its normal points back at it (-Z).
    assert np.any(np.isclose(out["KAJIYA", "Denoising Normal"], [0, 0, -1], atol=1e-5).all(-1))


# Blender's Denoise node with Normal and Albedo guides aborts the process
# under tools/dev/sanitize.sh's ASan preload, for a Cycles render just as for a
# Kajiya one (measured: both abort, both finish without the preload): a
# problem of Blender's bundled OpenImageDenoise there, not of the core.
@pytest.mark.skipif("libasan" in os.environ.get("LD_PRELOAD", ""),
                    reason="Blender's OpenImageDenoise aborts under the ASan preload (Cycles' renders too)")
def test_compositor_denoise_node_lowers_the_error_of_a_kajiya_render(bpy_kajiya, cornell_blend, tmp_path):
    """Blender's Denoise node (OpenImageDenoise) takes Image, Normal and
    Albedo from a Kajiya render, and its output is closer to the converged
    image than the noisy render is."""
    bpy = bpy_kajiya
    scene = bscenes.cornell(bpy, cornell_blend, 48, 512, seed=1)
    ref = render_to_array(bpy, str(tmp_path / "ref.exr"))[..., :3].astype(np.float64)
    scene = bscenes.cornell(bpy, cornell_blend, 48, 4, seed=2)
    scene.kajiya.branch_rays = 1  # the noise the margin below was measured at
    scene.view_layers[0].kajiya.denoising_store_passes = True
    noisy = render_to_array(bpy, str(tmp_path / "noisy.exr"))[..., :3].astype(np.float64)
    tree, layers, out = route_pass(bpy, scene, "Image")
    denoise = tree.nodes.new("CompositorNodeDenoise")
    tree.links.new(layers.outputs["Image"], denoise.inputs["Image"])
    tree.links.new(layers.outputs["Denoising Normal"], denoise.inputs["Normal"])
    tree.links.new(layers.outputs["Denoising Albedo"], denoise.inputs["Albedo"])
    tree.links.new(denoise.outputs["Image"], out.inputs[0])
    denoised = render_to_array(bpy, str(tmp_path / "denoised.exr"))[..., :3].astype(np.float64)
    assert not np.array_equal(denoised, noisy)  # the node ran

    # relMSE (the suite's epsilon) off the lights, whose clipped edges no
    # denoiser keeps; the reference's own noise (512 spp) is 1/128 of the
    # noisy render's (4 spp: noise, not the denoiser's own blur, dominates;
    # at 8 spp with the Sobol' sampler the margin was 1.8x). Measured: 0.081
    # noisy, 0.029 denoised.
    lit = ref.max(axis=-1) < 1.0

    def rel_mse(x):
        return float(np.mean(((x - ref) ** 2 / (ref ** 2 + 1e-4))[lit]))
    assert rel_mse(denoised) < 0.5 * rel_mse(noisy), (rel_mse(denoised), rel_mse(noisy))


def alpha_z(k, c, n):
    """z scores of two engines' alphas (means of n coverage samples each,
    Bernoulli: variance p(1 - p) / n, floored at one sample's weight)."""
    p = (k + c) / 2.0
    var = 2.0 * p * (1.0 - p) / n + (1.0 / n) ** 2
    return np.abs(k - c) / np.sqrt(var)


def test_transparent_film_alpha_matches_cycles_and_the_world_still_lights(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    n = 256
    scene, _ = bscenes.transparent_scene(bpy, n)
    opaque = render_to_array(bpy, str(tmp_path / "opaque.exr"), "KAJIYA")
    scene.render.film_transparent = True
    k = render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA")
    c = render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES")
    assert np.all(opaque[..., 3] == 1.0)
    sky, full = k[..., 3] == 0.0, k[..., 3] == 1.0
    assert sky.sum() > 50 and full.sum() > 20 and (~sky & ~full).sum() > 5
    # No colour where the film is transparent; where the cube covers the
    # pixel, the paths are those of the opaque film: the same light, exactly.
    assert np.all(k[sky][:, :3] == 0.0)
    assert np.array_equal(k[full], opaque[full])
    assert k[full][:, :3].min() > 0.05
    z = alpha_z(k[..., 3].astype(np.float64), c[..., 3].astype(np.float64), n)
    assert z.max() < sidak_z(0.01, z.size), z.max()


def holdout_by(bpy, scene, blocker, how):
    if how == "object":
        blocker.is_holdout = True
    elif how == "collection":
        coll = bpy.data.collections.new("Holdouts")
        scene.collection.children.link(coll)
        scene.collection.objects.unlink(blocker)
        coll.objects.link(blocker)
        bpy.context.view_layer.layer_collection.children["Holdouts"].holdout = True
    else:
        blocker.data.materials.clear()
        blocker.data.materials.append(bscenes.node_material(
            bpy, lambda nt: nt.nodes.new("ShaderNodeHoldout"), "Holdout"))


@pytest.mark.parametrize("how", ["object", "collection", "shader"])
def test_holdout_cuts_alpha_where_the_camera_sees_it_as_cycles(bpy_kajiya, tmp_path, how):
    """Object > Holdout, a holdout collection and the Holdout shader: a hole
    in the film (alpha 0, no colour) where the camera sees the object, as in
    Cycles."""
    bpy = bpy_kajiya
    n = 256
    scene, cube = bscenes.transparent_scene(bpy, n)
    blocker = bscenes.plane(bpy, scene, "Blocker", 1.2, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "B"))
    blocker.rotation_euler = (math.pi / 2, 0, 0)
    blocker.location = (0.3, -1.5, 0.3)
    holdout_by(bpy, scene, blocker, how)
    k = render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA")
    c = render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES")
    hole = k[..., 3] == 0.0
    # Without a transparent film the sky keeps alpha 1: the holes are the blocker.
    assert 10 < hole.sum() < 200
    assert np.all(k[hole][:, :3] == 0.0)
    z = alpha_z(k[..., 3].astype(np.float64), c[..., 3].astype(np.float64), n)
    assert z.max() < sidak_z(0.01, z.size), z.max()


def render_k(bpy, tmp_path, name):
    return render_to_array(bpy, str(tmp_path / f"{name}.exr"), "KAJIYA")


def test_camera_invisible_objects_are_seen_through_exactly(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=16, samples=4)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene, color=(0.3, 0.5, 0.7))
    empty = render_k(bpy, tmp_path, "empty")
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.9, 0.1, 0.1)), size=2.0)
    seen = render_k(bpy, tmp_path, "seen")
    assert not np.array_equal(seen, empty)
    cube.visible_camera = False
    assert np.array_equal(render_k(bpy, tmp_path, "hidden"), empty)
    # Cycles agrees: the world everywhere.
    c = render_to_array(bpy, str(tmp_path / "c.exr"), "CYCLES")
    np.testing.assert_allclose(c[..., :3], empty[..., :3], rtol=1e-4)


def lit_floor_with_occluder(bpy):
    """A floor under a point light (a delta light: shadow rays alone light
    it), direct light only, and a cube between them outside the view."""
    scene = bscenes.empty(bpy, res=12, samples=8)
    scene.kajiya.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    bscenes.plane(bpy, scene, "Floor", 40.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    bscenes.camera(bpy, scene, location=(0, 0, 0.6), rotation=(0, 0, 0), lens=30.0)
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", 'POINT'))
    light.data.energy, light.data.shadow_soft_size = 200.0, 0.0
    light.location = (0.0, 0.0, 4.0)
    scene.collection.objects.link(light)
    return scene


def test_shadow_invisible_objects_cast_no_shadow(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = lit_floor_with_occluder(bpy)
    lit = render_k(bpy, tmp_path, "lit")
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "C"), size=1.0)
    cube.location = (0.0, 0.0, 2.5)
    cube.visible_camera = False  # out of the picture, still in the light's way
    shadowed = render_k(bpy, tmp_path, "shadowed")
    assert shadowed[..., :3].mean() < 0.5 * lit[..., :3].mean()
    cube.visible_shadow = False
    assert np.array_equal(render_k(bpy, tmp_path, "unshadowed"), lit)


def test_glossy_invisible_objects_vanish_from_mirrors(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=12, samples=4)
    bscenes.world(bpy, scene, color=(0.3, 0.5, 0.7))
    mirror = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfGlossy", Roughness=0.0), "Mirror")
    bscenes.plane(bpy, scene, "Floor", 40.0, 0.0, mirror)
    bscenes.camera(bpy, scene, location=(0, -4, 1.0), rotation=(math.radians(70), 0, 0), lens=35.0)
    alone = render_k(bpy, tmp_path, "alone")
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.9, 0.1, 0.1)), size=1.0)
    cube.location = (0.0, 1.0, 2.5)  # above the camera's view: seen only in the mirror
    cube.visible_camera = False
    reflected = render_k(bpy, tmp_path, "reflected")
    assert not np.array_equal(reflected, alone)
    cube.visible_glossy = False
    assert np.array_equal(render_k(bpy, tmp_path, "unreflected"), alone)


def test_diffuse_and_transmission_invisible_objects_are_passed_by_those_rays(bpy_kajiya, tmp_path):
    """A floor lit by the world alone (BSDF rays only) under a cube hidden
    from diffuse rays, and a cube seen only through a Refraction BSDF of
    IOR 1 and hidden from transmission rays: both images are those without
    the cube, exactly."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=12, samples=4)
    bscenes.world(bpy, scene, color=(0.3, 0.5, 0.7))
    bscenes.plane(bpy, scene, "Floor", 40.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    bscenes.camera(bpy, scene, location=(0, 0, 0.5), rotation=(0, 0, 0), lens=30.0)
    alone = render_k(bpy, tmp_path, "floor")
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.9, 0.1, 0.1), "Red"), size=1.0)
    cube.location = (0.0, 0.0, 1.2)
    cube.visible_camera = False
    occluded = render_k(bpy, tmp_path, "floor_cube")
    assert not np.array_equal(occluded, alone)
    cube.visible_diffuse = False
    assert np.array_equal(render_k(bpy, tmp_path, "floor_no_cube"), alone)

    scene = bscenes.empty(bpy, res=12, samples=4)
    bscenes.world(bpy, scene, color=(0.3, 0.5, 0.7))
    bscenes.camera(bpy, scene, location=(0, -6, 0), lens=50.0)
    pane = bscenes.node_material(bpy, bscenes.shader("ShaderNodeBsdfRefraction", IOR=1.0, Roughness=0.0), "Pane")
    window = bscenes.plane(bpy, scene, "Window", 20.0, 0.0, pane)
    window.rotation_euler = (math.pi / 2, 0, 0)
    window.location = (0, -3, 0)
    alone = render_k(bpy, tmp_path, "window")
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.9, 0.1, 0.1), "Red"), size=1.0)
    seen = render_k(bpy, tmp_path, "window_cube")
    assert not np.array_equal(seen, alone)
    cube.visible_transmission = False
    assert np.array_equal(render_k(bpy, tmp_path, "window_no_cube"), alone)


def half_mirror_floor(bpy):
    """A floor of half diffuse, half mirror, and a camera over it looking
    ahead (a fifth of the view above the horizon)."""
    scene = bscenes.empty(bpy, res=16, samples=4)

    def half_mirror(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.5
        nt.links.new(bscenes.shader("ShaderNodeBsdfDiffuse", Color=(0.8, 0.8, 0.8, 1.0))(nt).outputs[0],
                     mix.inputs[1])
        nt.links.new(bscenes.shader("ShaderNodeBsdfGlossy", Roughness=0.0)(nt).outputs[0], mix.inputs[2])
        return mix
    bscenes.plane(bpy, scene, "Floor", 40.0, 0.0, bscenes.node_material(bpy, half_mirror, "HalfMirror"))
    bscenes.camera(bpy, scene, location=(0, -4, 1.0), rotation=(math.radians(80), 0, 0), lens=35.0)
    return scene


@pytest.mark.parametrize("hidden", ["visible_camera", "visible_diffuse", "visible_glossy"])
def test_lamps_hidden_from_some_rays_match_cycles(bpy_kajiya, tmp_path, hidden):
    """An area lamp in view, lighting the half-mirror floor that also
    reflects it, hidden from one kind of ray: from the camera it is not seen
    (its light stays), from diffuse rays it lights only the mirror, from
    glossy rays only the diffuse half, as in Cycles. The exported row carries
    the kinds it hides from. (A light object's Camera visibility is off by
    default in Blender 5.0: Cycles does not show a new lamp to the camera,
    and neither does Kajiya now.)"""
    from addon.export.lights import light_instance
    bpy = bpy_kajiya
    scene = half_mirror_floor(bpy)
    bscenes.world(bpy, scene, strength=0.0)
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'AREA'))
    lamp.data.energy, lamp.data.size = 60.0, 1.0
    lamp.location, lamp.rotation_euler = (0.0, 3.0, 2.0), (math.radians(-45), 0, 0)  # toward the camera and floor
    scene.collection.objects.link(lamp)
    lamp.visible_camera = True  # a new light object's default is False, in Cycles too
    setattr(lamp, hidden, False)
    bit = {"visible_camera": 1, "visible_diffuse": 2, "visible_glossy": 4}[hidden]
    (_, _, _, exported, _), = [light_instance(i) for i in bpy.context.evaluated_depsgraph_get().object_instances
                            if i.object.type == 'LIGHT']
    assert exported == bit
    images = converge(bpy, tmp_path, 16, 256, hidden)
    assert_agree(images, 4, 3 * 16 * 3)


def test_a_lamp_that_casts_no_shadow_matches_cycles(bpy_kajiya, tmp_path):
    """Light > Cast Shadow off: an area lamp lights the floor through a
    board between them (its shadow rays are not occluded; BSDF rays still
    meet the board), as in Cycles; with shadows the floor is dark."""
    bpy = bpy_kajiya
    scene = lit_floor_with_occluder(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 2
    scene.objects["Light"].data.energy = 0.0
    board = bscenes.plane(bpy, scene, "Board", 6.0, 2.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "B"))
    board.visible_camera = False
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'AREA'))
    lamp.data.energy, lamp.data.size = 300.0, 1.0
    lamp.location = (0.0, 0.0, 3.0)
    scene.collection.objects.link(lamp)
    dark = render_k(bpy, tmp_path, "dark")
    lamp.data.use_shadow = False
    images = converge(bpy, tmp_path, 12, 128, "no_shadow")
    assert images["KAJIYA", 1][..., :3].mean() > 10 * dark[..., :3].mean()
    assert_agree(images, 4, 3 * 9 * 3)


@pytest.mark.parametrize("hidden", ["camera", "diffuse", "glossy"])
def test_a_world_hidden_from_some_rays_matches_cycles(bpy_kajiya, tmp_path, hidden):
    """World > Ray Visibility: the half-mirror floor under a sky colour the
    camera, diffuse or glossy rays do not see, against Cycles (black to the
    camera where it looks at the sky, unlit or unreflected floor)."""
    from addon import export
    bpy = bpy_kajiya
    scene = half_mirror_floor(bpy)
    bscenes.world(bpy, scene, color=(0.4, 0.5, 0.7))
    setattr(scene.world.cycles_visibility, hidden, False)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert ex.world_hidden == {"camera": 1, "diffuse": 2, "glossy": 4}[hidden]
    images = converge(bpy, tmp_path, 16, 128, "world_" + hidden)
    assert_agree(images, 4, 3 * 16 * 3)


def test_hidden_and_excluded_objects_are_not_rendered(bpy_kajiya, tmp_path):
    """hide_render, a collection disabled in renders and one excluded from
    the view layer: the render depsgraph drops them, and the image is exactly
    that of the scene without them."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)
    bscenes.cube(bpy, scene, "Shown", bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    alone = render_k(bpy, tmp_path, "alone")
    red = bscenes.diffuse(bpy, (0.9, 0.1, 0.1), "Red")
    hidden = bscenes.cube(bpy, scene, "Hidden", red, size=3.0)
    shown = render_k(bpy, tmp_path, "hidden_shown")
    assert not np.array_equal(shown, alone)  # the big cube is in the picture
    hidden.hide_render = True
    for name in ("Disabled", "Excluded"):
        coll = bpy.data.collections.new(name)
        scene.collection.children.link(coll)
        ob = bscenes.cube(bpy, scene, name + "Cube", red, size=3.0)
        scene.collection.objects.unlink(ob)
        coll.objects.link(ob)
    bpy.data.collections["Disabled"].hide_render = True
    bpy.context.view_layer.layer_collection.children["Excluded"].exclude = True
    assert np.array_equal(render_k(bpy, tmp_path, "hidden"), alone)


@pytest.mark.parametrize("crop", [True, False])
def test_render_region_equals_the_same_pixels_of_the_full_render(bpy_kajiya, cornell_blend, tmp_path, crop):
    """Render Region (use_border): only those pixels are rendered, and they
    are exactly the full render's (the random streams depend on the pixel).
    Cropped, the image is the region; uncropped, the full frame with the
    region in place."""
    bpy = bpy_kajiya
    from addon.engine import render_region
    scene = bscenes.cornell(bpy, cornell_blend, 40, 4, seed=3)
    scene.render.resolution_y = 30
    scene.kajiya.tile_size = 16
    full = render_k(bpy, tmp_path, "full")
    rd = scene.render
    rd.use_border, rd.use_crop_to_border = True, crop
    rd.border_min_x, rd.border_max_x, rd.border_min_y, rd.border_max_y = 0.23, 0.71, 0.35, 0.9
    x0, y0, w, h = render_region(rd, 40, 30)
    assert (x0, y0) == (9, 10) and 0 < w < 40 and 0 < h < 30
    part = render_k(bpy, tmp_path, f"part{crop}")
    if crop:
        assert part.shape == (h, w, 4)
        assert np.array_equal(part, full[y0:y0 + h, x0:x0 + w])
    else:
        assert part.shape == full.shape
        assert np.array_equal(part[y0:y0 + h, x0:x0 + w], full[y0:y0 + h, x0:x0 + w])
        outside = np.ones(full.shape[:2], bool)
        outside[y0:y0 + h, x0:x0 + w] = False
        assert np.all(part[outside] == 0.0)


def test_only_what_is_used_is_stored(bpy_kajiya, tmp_path, monkeypatch):
    """UVs only for textured materials, corner normals only for smooth
    meshes, visibility flags only when an object hides from some rays (the
    core's bytes), and pass buffers only for enabled passes (the film's)."""
    bpy = bpy_kajiya
    from addon import export
    from addon.native import _core

    def core_bytes():
        exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
        args, kwargs = exported.core_args()
        return _core.Scene(*args, **kwargs).stats()["bytes"], exported

    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)
    sphere = uv_sphere(bpy, scene, "Ball", 1.0, (0, 0, 0), bscenes.diffuse(bpy, (0.5, 0.5, 0.5)), smooth=False)
    base, exported = core_bytes()
    t = len(exported.triangles)
    assert exported.normals is None and exported.uvs is None and exported.tri_flags is None
    # Flags that hide nothing are not stored by the core either.
    args, kwargs = exported.core_args()
    kwargs["tri_flags"] = np.full(t, 31, np.uint8)
    assert _core.Scene(*args, **kwargs).stats()["bytes"] == base
    for poly in sphere.data.polygons:
        poly.use_smooth = True
    sphere.data.update()
    assert core_bytes()[0] == base + 36 * t  # nine floats a triangle
    for poly in sphere.data.polygons:
        poly.use_smooth = False
    sphere.data.update()
    image = bpy.data.images.new("Tex", 4, 4)

    def textured(nt):
        node = nt.nodes.new("ShaderNodeBsdfDiffuse")
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = image
        nt.links.new(tex.outputs["Color"], node.inputs["Color"])
        return node
    sphere.data.materials[0] = bscenes.node_material(bpy, textured, "Textured")
    with_uvs, _ = core_bytes()
    assert with_uvs == base + 24 * t + 12 * 4 * 4  # six floats a triangle, and the texture
    sphere.data.materials[0] = bscenes.diffuse(bpy, (0.5, 0.5, 0.5))
    sphere.visible_shadow = False
    assert core_bytes()[0] == base + t  # one byte a triangle
    sphere.visible_shadow = True
    assert core_bytes()[0] == base

    films, calls = record_films_and_tiles(monkeypatch)
    render_k(bpy, tmp_path, "plain")
    vl = scene.view_layers[0]
    vl.use_pass_z = vl.use_pass_normal = True
    vl.kajiya.denoising_store_passes = True
    render_k(bpy, tmp_path, "passes")
    plain, passes = films
    assert plain.passes == {} and set(passes.passes) == {"Depth", "Normal", "Denoising Normal", "Denoising Albedo"}
    assert passes.nbytes() - plain.nbytes() == 16 * 16 * (4 + 3 * 3 * 8)
    # The plain render passes no pass buffers; with passes, the first pass
    # (sample 0) takes all four, the later ones all but Depth (sample 0's).
    first = calls.index(["albedo", "denoising_normal", "depth", "normal"])
    assert set(map(tuple, calls[:first])) == {()}
    assert set(map(tuple, calls[first + 1:])) <= {("albedo", "denoising_normal", "depth", "normal"),
                                                 ("albedo", "denoising_normal", "normal")}
