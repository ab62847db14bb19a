"""Issue 18: alpha cut-outs and transparency as Cycles renders them. A
leaf card (an image's alpha into Principled Alpha, directly or clipped by a
Math node) and its transparent shadow against Cycles; closed forms for a
constant alpha (the film's alpha) and a Transparent BSDF in front of an
emitter; the Transparent bounces limit on a stack of planes."""

import math

import numpy as np
import pytest

import bscenes
from bscenes import node_material
from kajiya_test_util import assert_agree, converge, render_to_array, sidak_z


def card(bpy, scene, name, size, z, material):
    """A horizontal square at height z with a UV map over [0, 1]^2."""
    s = size / 2
    ob = bscenes.mesh(bpy, scene, name, [(-s, -s, z), (s, -s, z), (s, s, z), (-s, s, z)], [(0, 1, 2, 3)], material)
    uv = ob.data.uv_layers.new(name="UVMap")
    for loop, co in zip(uv.data, [(0, 0), (1, 0), (1, 1), (0, 1)]):
        loop.uv = co
    return ob


def disc_image(bpy, n=32, float_buffer=True):
    """An RGBA image: a colour ramp across u, alpha a soft disc (1 inside
    radius 0.3, 0 past 0.45) with a hole in its middle."""
    y, x = (np.mgrid[0:n, 0:n] + 0.5) / n
    r = np.hypot(x - 0.5, y - 0.5)
    alpha = np.clip((0.45 - r) / 0.15, 0.0, 1.0) * (r > 0.1)
    px = np.stack([0.2 + 0.6 * x, 0.7 - 0.4 * y, 0.2 + 0.0 * x, alpha], axis=-1).astype(np.float32)
    img = bpy.data.images.new("Leaf", n, n, alpha=True, float_buffer=float_buffer)
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def leaf_material(bpy, img, how):
    """Image Texture Color -> Base Color, Alpha -> Alpha; "clip" through a
    Math node as glTF's importer builds an alpha clip (alpha > 0.5); "mix"
    as a Mix Shader's factor between a Transparent BSDF and the Principled."""
    def build(nt):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = img
        p = nt.nodes.new("ShaderNodeBsdfPrincipled")
        p.inputs["Roughness"].default_value = 0.6
        nt.links.new(tex.outputs["Color"], p.inputs["Base Color"])
        alpha = tex.outputs["Alpha"]
        if how == "mix":
            mix = nt.nodes.new("ShaderNodeMixShader")
            nt.links.new(alpha, mix.inputs["Fac"])
            nt.links.new(nt.nodes.new("ShaderNodeBsdfTransparent").outputs[0], mix.inputs[1])
            nt.links.new(p.outputs[0], mix.inputs[2])
            return mix
        if how == "clip":
            m = nt.nodes.new("ShaderNodeMath")
            m.operation = 'GREATER_THAN'
            m.inputs[1].default_value = 0.5
            nt.links.new(alpha, m.inputs[0])
            alpha = m.outputs[0]
        nt.links.new(alpha, p.inputs["Alpha"])
        return p
    return node_material(bpy, build, "Leaf")


def leaf_scene(bpy, how):
    scene = bscenes.empty(bpy, res=24, samples=16)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 3
    bscenes.world(bpy, scene, color=(0.2, 0.3, 0.5), strength=0.5)
    bscenes.plane(bpy, scene, "Floor", 8.0, 0.0, bscenes.diffuse(bpy, (0.8, 0.8, 0.8)))
    card(bpy, scene, "Card", 1.6, 0.8, leaf_material(bpy, disc_image(bpy), how))
    bscenes.camera(bpy, scene, location=(0.0, -3.2, 3.0), rotation=(math.radians(45), 0, 0), lens=35.0)
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy, sun.angle = 3.0, 0.0
    obj = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(obj)
    obj.rotation_euler = (0.0, 0.7, 0.0)  # the shadow falls 0.67 to the side of the card
    return scene


@pytest.mark.parametrize("how", ["blend", "clip", "mix"])
def test_leaf_card_and_its_shadow_agree_with_cycles(bpy_kajiya, tmp_path, how):
    """A card whose image alpha cuts out a holed disc, over a floor, under a
    sun: the card's cut-out against the floor and world and its shadow on
    the floor (light through the transparent part) as Cycles renders them,
    block means within the measured noise. Kajiya rendered the card an
    opaque square and its shadow a square."""
    bpy = bpy_kajiya
    leaf_scene(bpy, how)
    images = converge(bpy, tmp_path, 24, 64, "leaf")
    assert_agree(images, 4, 36)
    # The cut-out is seen at all: the card's centre (its hole) shows the floor.
    k = (images["KAJIYA", 1] + images["KAJIYA", 2])[..., :3] / 2
    c = (images["CYCLES", 1] + images["CYCLES", 2])[..., :3] / 2
    assert abs(k.mean() / c.mean() - 1) < 0.05, (k.mean(), c.mean())


def pixel_stats(values):
    v = np.asarray(values, np.float64).ravel()
    return v.mean(), v.std(ddof=1) / math.sqrt(v.size)


def test_constant_alpha_gives_the_film_its_alpha(bpy_kajiya, tmp_path):
    """A Principled of Alpha 0.3 filling the view before a constant world,
    with Film > Transparent: the film's alpha is 0.3 (Cycles: 1 minus the
    transparent throughput reaching the world). Kajiya gave 1."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=16, samples=32)
    scene.render.film_transparent = True
    bscenes.world(bpy, scene, color=(0.5, 0.5, 0.5))
    mat = node_material(bpy, bscenes.shader("ShaderNodeBsdfPrincipled", Alpha=0.3), "Alpha")
    bscenes.plane(bpy, scene, "Sheet", 100.0, 0.0, mat)
    bscenes.camera(bpy, scene, location=(0, 0, 2), rotation=(0, 0, 0))
    img = render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA")
    mean, se = pixel_stats(img[..., 3])
    assert abs(mean - 0.3) < sidak_z(0.01, 1) * se + 1e-4, (mean, se)


def test_transparent_bsdf_before_an_emitter(bpy_kajiya, tmp_path):
    """A Transparent BSDF of colour c before an emitter of radiance E: the
    camera sees c E (the pass-through is no bounce, so even at Max Bounces 0).
    Kajiya rendered the Transparent BSDF a grey diffuse."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=16, samples=32)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    c, e = (0.2, 0.5, 0.8), 2.0
    glass = node_material(bpy, bscenes.shader("ShaderNodeBsdfTransparent", Color=(*c, 1.0)), "Clear")
    bscenes.plane(bpy, scene, "Sheet", 100.0, 1.0, glass)
    bscenes.plane(bpy, scene, "Emitter", 100.0, 0.0, bscenes.emission(bpy, e))
    bscenes.camera(bpy, scene, location=(0, 0, 2), rotation=(0, 0, 0))
    img = render_to_array(bpy, str(tmp_path / "k.exr"), "KAJIYA")
    z = sidak_z(0.01, 3)
    for ch in range(3):
        mean, se = pixel_stats(img[..., ch])
        assert abs(mean - c[ch] * e) < z * se + 1e-4 * e, (ch, mean, se, c[ch] * e)


def stack_scene(bpy, k, limit):
    """k white Transparent BSDF planes before a world of 0.5, film
    transparent, Transparent bounces = limit."""
    scene = bscenes.empty(bpy, res=8, samples=4)
    scene.render.film_transparent = True
    scene.kajiya.transparent_max_bounces = scene.cycles.transparent_max_bounces = limit
    bscenes.world(bpy, scene, color=(0.5, 0.5, 0.5))
    clear = node_material(bpy, bscenes.shader("ShaderNodeBsdfTransparent", Color=(1.0, 1.0, 1.0, 1.0)), "Clear")
    for i in range(k):
        bscenes.plane(bpy, scene, f"Sheet{i}", 100.0, 0.2 * i, clear)
    bscenes.camera(bpy, scene, location=(0, 0, 2), rotation=(0, 0, 0))
    return scene


@pytest.mark.parametrize("limit", [2, 3, 4, 8])
def test_transparent_bounce_limit_on_a_stack_of_planes(bpy_kajiya, tmp_path, limit):
    """Four clear planes: with Transparent bounces below 4 the path ends at
    the plane past the limit, black and opaque; with 4 or more the world
    shows through, alpha 0 (white planes pass every path: no noise). As
    Cycles renders it, which the same scene checks."""
    bpy = bpy_kajiya
    stack_scene(bpy, 4, limit)
    out = {e: render_to_array(bpy, str(tmp_path / f"{e}.exr"), e) for e in ("KAJIYA", "CYCLES")}
    through = limit >= 4
    for engine, img in out.items():
        assert np.allclose(img[..., 3], 0.0 if through else 1.0, atol=1e-4), (engine, img[..., 3].mean())
        assert np.allclose(img[..., :3], 0.0, atol=1e-4), (engine, img[..., :3].mean())


def test_transparent_bounce_limit_blocks_shadow_rays(bpy_kajiya, tmp_path):
    """Shadow rays count the transparent surfaces they cross against the
    same limit: a floor under a sun behind 3 clear planes is lit with
    Transparent bounces 3 and dark with 2, as in Cycles (whose all-hit
    traversal counts a ray through a quad's diagonal twice: the view keeps
    off it)."""
    bpy = bpy_kajiya
    means = {}
    for limit in (2, 3):
        scene = bscenes.empty(bpy, res=8, samples=4)
        scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
        scene.kajiya.transparent_max_bounces = scene.cycles.transparent_max_bounces = limit
        bscenes.world(bpy, scene, strength=0.0)
        bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
        clear = node_material(bpy, bscenes.shader("ShaderNodeBsdfTransparent", Color=(1.0, 1.0, 1.0, 1.0)), "Clear")
        for i in range(3):
            bscenes.plane(bpy, scene, f"Sheet{i}", 100.0, 1.0 + 0.2 * i, clear)
        bscenes.camera(bpy, scene, location=(0.5, -0.5, 0.5), rotation=(0, 0, 0))
        sun = bpy.data.lights.new("Sun", "SUN")
        sun.energy, sun.angle = 2.0, 0.0
        scene.collection.objects.link(bpy.data.objects.new("Sun", sun))
        for e in ("KAJIYA", "CYCLES"):
            means[e, limit] = render_to_array(bpy, str(tmp_path / f"{e}{limit}.exr"), e)[..., :3].mean()
    lit = 0.5 / math.pi * 2.0
    for e in ("KAJIYA", "CYCLES"):
        assert means[e, 2] < 1e-4, means
        assert abs(means[e, 3] / lit - 1) < 1e-3, means


def test_holdout_mixed_with_a_shader_cuts_its_share_of_alpha(bpy_kajiya, tmp_path):
    """Mix Shader of a Holdout (weight 0.7) and an Emission of E (0.3)
    filling the view: alpha 0.3 and colour 0.3 E, exactly, as Cycles'
    holdout closure (integrate_surface_holdout). Kajiya warned and rendered
    the Holdout black: alpha 1."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=8, samples=4)
    bscenes.world(bpy, scene, strength=0.0)
    e = 2.0

    def build(nt):
        mix = nt.nodes.new("ShaderNodeMixShader")
        mix.inputs["Fac"].default_value = 0.3
        em = nt.nodes.new("ShaderNodeEmission")
        em.inputs["Strength"].default_value = e
        nt.links.new(nt.nodes.new("ShaderNodeHoldout").outputs[0], mix.inputs[1])
        nt.links.new(em.outputs[0], mix.inputs[2])
        return mix
    bscenes.plane(bpy, scene, "Sheet", 100.0, 0.0, node_material(bpy, build, "Cut"))
    bscenes.camera(bpy, scene, location=(0, 0, 2), rotation=(0, 0, 0))
    for engine in ("KAJIYA", "CYCLES"):
        img = render_to_array(bpy, str(tmp_path / f"{engine}.exr"), engine)
        assert np.allclose(img[..., 3], 0.3, atol=1e-4), (engine, img[..., 3].mean())
        assert np.allclose(img[..., :3], 0.3 * e, rtol=1e-4), (engine, img[..., :3].mean())


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.7])
def test_passes_look_through_what_is_less_than_half_opaque(bpy_kajiya, tmp_path, alpha):
    """A sheet of Principled Alpha over a floor of albedo (0.8, 0.4, 0.2):
    the Depth pass (the first sample's) is the sheet's where it is at least
    half opaque (Cycles' Alpha Threshold 0.5); below, the sheet's where that
    sample's path scattered off it and the floor's where it passed, in the
    same share as Cycles'; at alpha 0 the Denoising Albedo is the floor's,
    the features passing the sheet as Cycles passes them. Kajiya wrote the
    sheet's depth and a black albedo at every alpha."""
    from test_passes import render_pass
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=16, samples=4)
    bscenes.world(bpy, scene, color=(0.5, 0.5, 0.5))
    bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, bscenes.diffuse(bpy, (0.8, 0.4, 0.2)))
    sheet = node_material(bpy, bscenes.shader("ShaderNodeBsdfPrincipled", Alpha=alpha), "Sheet")
    bscenes.plane(bpy, scene, "Sheet", 100.0, 1.0, sheet)
    bscenes.camera(bpy, scene, location=(0, 0, 2), rotation=(0, 0, 0))
    scene.view_layers[0].use_pass_z = True
    scene.view_layers[0].kajiya.denoising_store_passes = scene.view_layers[0].cycles.denoising_store_passes = True
    share = {}
    for engine in ("KAJIYA", "CYCLES"):
        depth = render_pass(bpy, tmp_path, "Depth", engine)[..., 0]
        sheet_seen = np.isclose(depth, 1.0, rtol=1e-4)
        assert np.all(sheet_seen | np.isclose(depth, 2.0, rtol=1e-4)), (engine, depth)
        share[engine] = sheet_seen.mean()
        if alpha == 0.0:
            albedo = render_pass(bpy, tmp_path, "Denoising Albedo", engine)[..., :3]
            assert np.allclose(albedo, (0.8, 0.4, 0.2), atol=1e-4), (engine, albedo.mean(axis=(0, 1)))
    if alpha != 0.3:
        assert share["KAJIYA"] == share["CYCLES"] == (alpha >= 0.5), share
    else:
        # Two binomial shares of 256 pixels each.
        p = (share["KAJIYA"] + share["CYCLES"]) / 2
        assert 0.0 < p < 1.0, share
        se = math.sqrt(2 * p * (1 - p) / 256)
        assert abs(share["KAJIYA"] - share["CYCLES"]) < sidak_z(0.01, 1) * se, share


@pytest.mark.parametrize("alpha_linked", [False, True], ids=["colour_only", "alpha_linked"])
def test_an_rgba_byte_image_colour_is_associated_unless_its_alpha_is_used(bpy_kajiya, tmp_path, alpha_linked):
    """A byte (sRGB, straight alpha 0.2) image into a Diffuse colour under a
    sun, direct light only: Cycles associates the colour with its alpha (in
    sRGB, before decoding it) unless the Image Texture's Alpha output is
    used, which unassociates it again (here into a Mix Shader factor of two
    identical Diffuse shaders, so only the colour shows). Kajiya took the
    straight colour in both: 30 times Cycles' red without the Alpha linked."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=4, samples=4)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, strength=0.0)
    img = bpy.data.images.new("Straight", 4, 4, alpha=True)
    # Cycles holds the associated colour in bytes: values whose products
    # with alpha 51/255 are whole bytes keep the comparison exact.
    img.pixels.foreach_set(np.tile([1.0, 150 / 255, 100 / 255, 51 / 255], 16).astype(np.float32))
    img.pack()

    def build(nt):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = img
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        if not alpha_linked:
            return d
        d2 = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex.outputs["Color"], d2.inputs["Color"])
        mix = nt.nodes.new("ShaderNodeMixShader")
        nt.links.new(tex.outputs["Alpha"], mix.inputs["Fac"])
        nt.links.new(d.outputs[0], mix.inputs[1])
        nt.links.new(d2.outputs[0], mix.inputs[2])
        return mix
    floor = bscenes.plane(bpy, scene, "Floor", 100.0, 0.0, node_material(bpy, build, "Straight"))
    uv = floor.data.uv_layers.new(name="UVMap")
    for loop in uv.data:
        loop.uv = (0.5, 0.5)
    bscenes.camera(bpy, scene, location=(0.2, 0.1, 0.5), rotation=(0, 0, 0), lens=2000.0).data.clip_start = 0.01
    sun = bpy.data.lights.new("Sun", "SUN")
    sun.energy, sun.angle = 3.0, 0.0
    scene.collection.objects.link(bpy.data.objects.new("Sun", sun))
    out = {e: render_to_array(bpy, str(tmp_path / f"{e}.exr"), e)[..., :3].mean(axis=(0, 1)) for e in ("KAJIYA", "CYCLES")}
    np.testing.assert_allclose(out["KAJIYA"], out["CYCLES"], rtol=2e-3)


def gltf_card(bpy, path, mode):
    """A glTF file of one card (the leaf_scene's, 1.6 wide at height 0.8)
    whose base colour texture, a PNG of disc_image, carries the alpha, with
    alphaMode `mode` (BLEND, or MASK at cutoff 0.5)."""
    import base64
    import json
    png = path.parent / "leaf.png"
    img = disc_image(bpy, float_buffer=False)
    img.filepath_raw = str(png)
    img.file_format = 'PNG'
    img.save()
    bpy.data.images.remove(img)  # the importer loads the PNG: a byte image, straight alpha
    s = 0.8
    # glTF is Y up: Blender's (x, y, z) is glTF's (x, z, -y).
    pos = np.array([(-s, 0.8, s), (s, 0.8, s), (s, 0.8, -s), (-s, 0.8, -s)], np.float32)
    uv = np.array([(0, 1), (1, 1), (1, 0), (0, 0)], np.float32)  # glTF's v runs down the image
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blob = pos.tobytes() + uv.tobytes() + idx.tobytes()
    views = [(0, pos.nbytes), (pos.nbytes, uv.nbytes), (pos.nbytes + uv.nbytes, idx.nbytes)]
    material = {"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 0.0,
                                         "roughnessFactor": 0.6},
                "alphaMode": mode, "doubleSided": True}
    if mode == "MASK":
        material["alphaCutoff"] = 0.5
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [material], "textures": [{"source": 0, "sampler": 0}],
        "samplers": [{"magFilter": 9729, "minFilter": 9729}], "images": [{"uri": png.name}],
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": o, "byteLength": n} for o, n in views],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": pos.min(0).tolist(), "max": pos.max(0).tolist()},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}],
    }
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("mode", ["BLEND", "MASK"])
def test_a_gltf_alpha_card_imports_and_renders_as_cycles(bpy_kajiya, tmp_path, mode):
    """glTF's importer builds the alpha of a BLEND or MASK material (the
    image's Alpha into Principled Alpha, a MASK through Math nodes): the
    imported card over the leaf scene's floor renders as Cycles renders it,
    with no warning about its alpha. Kajiya rendered the card opaque."""
    import addon_utils
    from test_unmodelled_inputs import export_warnings
    bpy = bpy_kajiya
    addon_utils.enable("io_scene_gltf2")
    path = tmp_path / "card.gltf"
    gltf_card(bpy, path, mode)
    scene = leaf_scene(bpy, "blend")
    bpy.data.objects.remove(scene.objects["Card"])
    bpy.ops.import_scene.gltf(filepath=str(path))
    assert not [m for m in export_warnings(bpy) if "lpha" in m], export_warnings(bpy)
    images = converge(bpy, tmp_path, 24, 64, "gltf")
    assert_agree(images, 4, 36)
