"""Blender's shader nodes as Kajiya reads them, and mirror, glass, textures
and the cubemap against Cycles or closed forms."""

import math
import os
import runpy

import numpy as np
import pytest

import bscenes
from bscenes import node_material
from kajiya_test_util import assert_agree, converge, render_to_array

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def lobes(row):
    import addon._core as K
    n = int(row[3])
    return [(int(row[4 + K.LOBE_FLOATS * i]), tuple(np.round(row[5 + K.LOBE_FLOATS * i:8 + K.LOBE_FLOATS * i], 5)),
             float(row[8 + K.LOBE_FLOATS * i]), float(row[9 + K.LOBE_FLOATS * i]), int(row[10 + K.LOBE_FLOATS * i]))
            for i in range(n)]


def convert(bpy, build):
    from addon.export import materials
    return materials.convert(node_material(bpy, build))


def test_mix_add_glossy_glass_and_emission_become_weighted_lobes(bpy_kajiya):
    bpy = bpy_kajiya
    import addon._core as K
    bscenes.empty(bpy)

    def build(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.25
        diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (0.8, 0.4, 0.2, 1)
        glossy = nt.nodes.new("ShaderNodeBsdfGlossy")
        glossy.inputs["Color"].default_value = (1, 1, 1, 1)
        glossy.inputs["Roughness"].default_value = 0.5
        add = nt.nodes.new("ShaderNodeAddShader")
        emission = nt.nodes.new("ShaderNodeEmission")
        emission.inputs["Strength"].default_value = 2.0
        nt.links.new(diffuse.outputs[0], mix.inputs[1])
        nt.links.new(glossy.outputs[0], mix.inputs[2])
        nt.links.new(mix.outputs[0], add.inputs[0])
        nt.links.new(emission.outputs[0], add.inputs[1])
        return add
    row, problems = convert(bpy, build)
    assert problems == []
    np.testing.assert_allclose(row[:3], 2.0)
    got = {lb[0]: lb for lb in lobes(row)}
    assert got[K.LOBE_LAMBERT][1] == pytest.approx((0.6, 0.3, 0.15))
    # Roughness 0.5: the Phong exponent as wide as GGX's alpha = 0.25 (test_glossy_exponent.py).
    assert got[K.LOBE_PHONG][1] == pytest.approx((0.25, 0.25, 0.25))
    assert got[K.LOBE_PHONG][2] == pytest.approx(11.2408358, rel=1e-6)

    def glass(nt):
        g = nt.nodes.new("ShaderNodeBsdfGlass")
        g.inputs["IOR"].default_value = 1.52
        g.inputs["Roughness"].default_value = 0.0
        return g
    row, problems = convert(bpy, glass)
    assert problems == [] and lobes(row)[0][0] == K.LOBE_DIELECTRIC and lobes(row)[0][3] == pytest.approx(1.52)

    def mirror(nt):
        g = nt.nodes.new("ShaderNodeBsdfGlossy")
        g.inputs["Roughness"].default_value = 0.0
        return g
    assert lobes(convert(bpy, mirror)[0])[0][0] == K.LOBE_MIRROR


def test_principled_splits_into_metal_glass_specular_and_diffuse(bpy_kajiya):
    bpy = bpy_kajiya
    import addon._core as K
    bscenes.empty(bpy)

    def build(nt):
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        p.inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1)
        p.inputs["Metallic"].default_value = 0.5
        p.inputs["Roughness"].default_value = 0.0
        p.inputs["IOR"].default_value = 1.5
        p.inputs["Emission Color"].default_value = (1, 0, 0, 1)
        p.inputs["Emission Strength"].default_value = 3.0
        return p
    row, problems = convert(bpy, build)
    assert problems == []
    np.testing.assert_allclose(row[:3], (3, 0, 0))
    got = {lb[0]: lb for lb in lobes(row)}
    # Metal half: a mirror of the base colour, plus the dielectric half's
    # specular layer F0 = ((1.5 - 1)/(1.5 + 1))^2 = 0.04, both mirrors: merged.
    assert got[K.LOBE_MIRROR][1] == pytest.approx((0.25 + 0.02,) * 3, abs=1e-4)
    assert got[K.LOBE_LAMBERT][1] == pytest.approx((0.5 * 0.5 * 0.96,) * 3, abs=1e-4)
    total = sum(np.array(lb[1]) for lb in lobes(row))
    assert np.all(total <= 1.0 + 1e-6)  # k_d + k_s <= 1


def test_unsupported_and_muted_nodes_warn_once_and_render(bpy_kajiya, tmp_path, capfd):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)

    def build(nt):
        toon = nt.nodes.new("ShaderNodeBsdfToon")
        noise = nt.nodes.new("ShaderNodeTexNoise")
        nt.links.new(noise.outputs["Color"], toon.inputs["Color"])
        return toon
    mat = node_material(bpy, build, "Toony")
    bscenes.cube(bpy, scene, "A", material=mat)
    bscenes.cube(bpy, scene, "B", material=mat).location = (2, 0, 0)

    def muted(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        d.inputs["Color"].default_value = (0.1, 0.9, 0.1, 1)
        m = nt.nodes.new("ShaderNodeMixShader")
        m.mute = True
        nt.links.new(d.outputs[0], m.inputs[1])
        return m
    bscenes.cube(bpy, scene, "C", material=node_material(bpy, muted, "Muted")).location = (-2, 0, 0)
    img = render_to_array(bpy, str(tmp_path / "r.exr"))
    out = capfd.readouterr().out
    assert out.count("Material 'Toony'") == 1 and "Toon BSDF" in out
    assert "Material 'Muted'" not in out  # a muted node passes through, silently as in Blender
    assert np.all(np.isfinite(img))
    from addon.export import materials
    row, _ = materials.convert(bpy.data.materials["Muted"])
    assert lobes(row)[0][1] == pytest.approx((0.1, 0.9, 0.1))


def checker_image(bpy, name="Checker", n=4, size=32):
    img = bpy.data.images.new(name, size, size, float_buffer=True)
    y, x = np.mgrid[0:size, 0:size]
    on = ((x * n // size + y * n // size) % 2).astype(np.float32)
    px = np.stack([0.1 + 0.8 * on, 0.2 + 0.0 * on, 0.9 - 0.8 * on, np.ones_like(on)], -1)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def textured_plane_scene(bpy):
    scene = bscenes.empty(bpy, res=32, samples=64)
    bscenes.camera(bpy, scene, location=(0, 0, 3), rotation=(0, 0, 0), lens=50)
    bscenes.world(bpy, scene, color=(1, 1, 1), strength=1.0)
    image = checker_image(bpy)

    def build(nt):
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = image
        tex.interpolation = 'Linear'
        nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        return d
    plane = bscenes.plane(bpy, scene, "Textured", 2.0, 0.0, node_material(bpy, build, "Tex"))
    plane.data.uv_layers.new(name="UVMap")
    uv = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32)
    plane.data.uv_layers[0].uv.foreach_set("vector", uv.ravel())
    bscenes.cube(bpy, scene, "Plain", material=bscenes.diffuse(bpy, (0.5, 0.5, 0.5)), size=0.2).location = (5, 0, 0)
    return scene


def test_uvs_and_textures_exported_only_where_a_material_samples_them(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    textured_plane_scene(bpy)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert ex.uvs is not None and ex.uvs.shape == (len(ex.triangles), 6)
    assert len(ex.textures) == 1
    # Without the textured plane there are no UVs and no images at all.
    bpy.data.objects.remove(bpy.data.objects["Textured"])
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 32, 32)
    assert ex.uvs is None and not ex.textures


def test_textured_plane_matches_cycles(bpy_kajiya, tmp_path):
    """A checker texture on a Lambert plane under a white world: the image is
    the texture itself, noisy only where a pixel straddles a texel edge. The
    plane's UVs span exactly [0, 1], so its border rows show the Repeat
    extension wrapping the opposite edge in, as Cycles does."""
    bpy = bpy_kajiya
    textured_plane_scene(bpy)
    images = converge(bpy, tmp_path, 32, 1024, "tex")
    kb = images["KAJIYA", 1][..., :3]
    assert kb[..., 0].max() > 0.85 and kb[..., 2].max() > 0.85  # both checker colours show
    # 8x8 blocks: each holds enough texel-edge pixels, the only noisy ones,
    # for their two-seed variance estimate to be trusted.
    assert_agree(images, 8, 4 * 4 * 3)


def mirror_scene(bpy):
    scene = bscenes.empty(bpy)
    for c in (scene.cycles,):
        c.max_bounces = c.glossy_bounces = c.diffuse_bounces = 4
    scene.kajiya.max_bounces = 4
    bscenes.world(bpy, scene, color=(0.05, 0.05, 0.05))
    bscenes.camera(bpy, scene, location=(0, -4, 2), rotation=(math.radians(60), 0, 0), lens=35)

    def mirror(nt):
        g = nt.nodes.new("ShaderNodeBsdfGlossy")
        g.inputs["Color"].default_value = (0.9, 0.8, 0.7, 1)
        g.inputs["Roughness"].default_value = 0.0
        return g
    bscenes.plane(bpy, scene, "Mirror", 6.0, 0.0, node_material(bpy, mirror, "Mirror"))
    wall = bscenes.mesh(bpy, scene, "Wall", [(-3, 2, 0), (3, 2, 0), (3, 2, 3), (-3, 2, 3)], [(0, 1, 2, 3)],
                        bscenes.diffuse(bpy, (0.7, 0.3, 0.2)))
    wall.data.polygons[0].flip()
    bscenes.cube(bpy, scene, "Block", bscenes.diffuse(bpy, (0.2, 0.6, 0.3)), size=0.8).location = (0.5, 0.5, 0.6)
    light = bpy.data.lights.new("Area", 'AREA')
    light.energy, light.size = 300.0, 1.0
    obj = bpy.data.objects.new("Area", light)
    scene.collection.objects.link(obj)
    obj.location = (0, -1, 3.5)
    return scene


def glass_scene(bpy):
    scene = bscenes.empty(bpy)
    c = scene.cycles
    c.max_bounces = c.glossy_bounces = c.transmission_bounces = c.diffuse_bounces = 12
    scene.kajiya.max_bounces = 12
    bscenes.world(bpy, scene, color=(0.8, 0.9, 1.0))
    bscenes.camera(bpy, scene, location=(0, -5, 0.5), rotation=(math.radians(90), 0, 0), lens=50)
    backdrop = bscenes.mesh(bpy, scene, "Backdrop", [(-4, 2, -1), (4, 2, -1), (4, 2, 3), (-4, 2, 3)],
                            [(0, 1, 2, 3)], bscenes.diffuse(bpy, (0.7, 0.2, 0.2)))
    backdrop.data.polygons[0].flip()
    bscenes.cube(bpy, scene, "Stripe", bscenes.diffuse(bpy, (0.1, 0.5, 0.8)), size=0.6).location = (0.3, 1.5, 0.8)
    bscenes.plane(bpy, scene, "Floor", 10.0, -1.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))

    def glass(nt):
        g = nt.nodes.new("ShaderNodeBsdfGlass")
        g.inputs["IOR"].default_value = 1.52
        g.inputs["Roughness"].default_value = 0.0
        return g
    import bmesh
    me = bpy.data.meshes.new("Ball")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=0.7)
    bm.to_mesh(me)
    bm.free()
    for p in me.polygons:
        p.use_smooth = True
    ball = bpy.data.objects.new("Ball", me)
    scene.collection.objects.link(ball)
    ball.location = (0, 0, 0.5)
    me.materials.append(node_material(bpy, glass, "Glass"))
    return scene


@pytest.mark.parametrize("which", ["mirror", "glass"])
def test_converged_mirror_and_glass_scenes_agree_with_cycles(bpy_kajiya, tmp_path, which):
    bpy = bpy_kajiya
    (mirror_scene if which == "mirror" else glass_scene)(bpy)
    images = converge(bpy, tmp_path, 48, 512, which)
    for img in images.values():
        assert np.all(np.isfinite(img))
    assert_agree(images, 8, 2 * 36 * 3)


def test_cubemap_renders_like_its_equirect_bake(bpy_kajiya, tmp_path):
    """scenes/three_spheres.py writes a cubemap and bakes the same sky into an
    equirect Environment Texture for Cycles: Kajiya must see the same sky
    through either, up to the bake's resampling."""
    bpy = bpy_kajiya
    path = str(tmp_path / "spheres.blend")
    runpy.run_path(os.path.join(ROOT, "scenes", "three_spheres.py"))["main"](["three_spheres.py", path])
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    scene.render.engine = 'KAJIYA'
    scene.render.resolution_x = scene.render.resolution_y = 32
    scene.kajiya.samples = 64
    cube = render_to_array(bpy, str(tmp_path / "cube.exr"))
    scene.world.kajiya.use_cubemap = False
    equi = render_to_array(bpy, str(tmp_path / "equi.exr"))
    kb = cube[..., :3].reshape(4, 8, 4, 8, 3).mean(axis=(1, 3))
    eb = equi[..., :3].reshape(4, 8, 4, 8, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(kb, eb, rtol=0.1)


def test_cubemap_faces_follow_the_scene_scripts_convention(bpy_kajiya):
    """The core reads cubemap faces in the convention scenes/three_spheres.py
    writes them: faces whose texels hold their own (u, v, face) must return,
    for any direction, the script's direction_to_face_uv of it."""
    import addon._core as K
    script = runpy.run_path(os.path.join(ROOT, "scenes", "three_spheres.py"))
    size = 16
    c = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(c, c)  # row 0 is the bottom, as Blender stores images
    faces = np.stack([np.stack([u, v, np.full_like(u, f / 5.0)], -1) for f in range(6)]).astype(np.float32)
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(40, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    face, eu, ev = script["direction_to_face_uv"](dirs)
    # Away from face borders, where the lookup clamps to the edge texels.
    keep = (np.minimum(eu, ev) > 0.1) & (np.maximum(eu, ev) < 0.9)
    assert keep.sum() > 15
    for d, f, uu, vv in zip(dirs[keep], face[keep], eu[keep], ev[keep]):
        # A camera whose pinhole ray looks along d, with a tiny view plane.
        back = -d
        right = np.cross([0.3, 0.5, 0.8], back)
        right /= np.linalg.norm(right)
        up = np.cross(back, right)
        m = np.column_stack([right, up, back, [0, 0, 0]]).astype(np.float32)
        cam = np.concatenate([m.ravel(), [-1e-5, 1e-5, -1e-5, 1e-5, 1e-3, 1e6]]).astype(np.float32)
        scene = K.Scene(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32),
                        np.zeros((0, K.MATERIAL_FLOATS), np.float32), np.zeros((0, K.LIGHT_FLOATS), np.float32),
                        cam, np.zeros(3, np.float32), 1, 1, environment=(2, size, 6 * size, faces.ravel()))
        out = np.empty((1, 1, 4), np.float32)
        scene.render_tile(0, 0, 1, 1, 0, 1, out)
        np.testing.assert_allclose(out[0, 0, :3], [uu, vv, f / 5.0], atol=1e-4)
