"""The Image Texture node's options against Cycles: every interpolation
(Linear, Closest, Cubic, Smart) with every extension (Repeat, Extend, Clip,
Mirror), and the image's colour space (8-bit sRGB, filtered before it is
decoded, as Cycles does; 8-bit Non-Color; float), straight into a BSDF
and through a Mapping node (the shader program)."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import assert_agree, render_to_array

INTERPOLATIONS = ("Linear", "Closest", "Cubic", "Smart")
EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")
TEXELS = 8


def _image(bpy, name, kind):
    """TEXELS x TEXELS random texels with full-range jumps between them, so
    that every filter and the order of filtering and decoding show."""
    rng = np.random.default_rng(7)
    px = np.ones((TEXELS, TEXELS, 4), np.float32)
    px[..., :3] = rng.choice([0.02, 0.3, 0.95], size=(TEXELS, TEXELS, 3))
    img = bpy.data.images.new(name, TEXELS, TEXELS, float_buffer=kind == "float")
    if kind == "non_color":
        img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set(px.ravel())
    img.pack()
    return img


def _tile(bpy, scene, name, col, row, image, interpolation, extension, mapping):
    """A unit square at (col, row) whose UVs run over [-0.5, 1.5]: a margin
    of half the image outside it on every side, where the extension shows."""
    def build(nt):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image, tex.interpolation, tex.extension = image, interpolation, extension
        if mapping:  # the same UVs, through the program
            tc = nt.nodes.new("ShaderNodeTexCoord")
            mp = nt.nodes.new("ShaderNodeMapping")
            mp.inputs["Scale"].default_value = (2.0, 2.0, 1.0)
            mp.inputs["Location"].default_value = (-0.5, -0.5, 0.0)
            nt.links.new(tc.outputs["UV"], mp.inputs["Vector"])
            nt.links.new(mp.outputs["Vector"], tex.inputs["Vector"])
        d = nt.nodes.new("ShaderNodeBsdfDiffuse")
        nt.links.new(tex.outputs["Color"], d.inputs["Color"])
        return d
    x0, y0 = col - 2.0, row - 2.0
    ob = bscenes.mesh(bpy, scene, name, [(x0, y0, 0), (x0 + 1, y0, 0), (x0 + 1, y0 + 1, 0), (x0, y0 + 1, 0)],
                      [(0, 1, 2, 3)], bscenes.node_material(bpy, build, name))
    uv = ob.data.uv_layers.new(name="UVMap")
    lo, hi = (0.0, 1.0) if mapping else (-0.5, 1.5)
    for i, (u, v) in enumerate(((lo, lo), (hi, lo), (hi, hi), (lo, hi))):
        uv.data[i].uv = (u, v)


def _scene(bpy, res, spp, make_tiles):
    """Up to 16 tiles (make_tiles(bpy) lists them, once the file is empty)
    seen straight down by an orthographic camera, lit by a white world
    alone: each pixel is its texels' albedo."""
    scene = bscenes.empty(bpy, res=res, samples=spp)
    tiles = make_tiles(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 0
    bscenes.world(bpy, scene, color=(1.0, 1.0, 1.0), strength=1.0)
    for i, args in enumerate(tiles):
        _tile(bpy, scene, f"Tile{i}", i % 4, i // 4, *args)
    bscenes.top_ortho_camera(bpy, scene, 4.0)
    return scene, tiles


def _agree(bpy, tmp_path, make_tiles, tag):
    res, spp, block = 128, 16, 4  # 32 px a tile, 2 px a texel
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene, _ = _scene(bpy, res, spp, make_tiles)
            scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{tag}{engine}{seed}.exr"), engine)
    assert_agree(images, block, rel_floor=2e-3)


def test_every_interpolation_and_extension_agrees_with_cycles(bpy_kajiya, tmp_path):
    """An 8-bit sRGB image straight into the BSDF (the material row's texture),
    sixteen tiles: every interpolation down, every extension across."""
    def tiles(bpy):
        image = _image(bpy, "Texels", "srgb")
        return [(image, i, e, False) for i in INTERPOLATIONS for e in EXTENSIONS]
    _agree(bpy_kajiya, tmp_path, tiles, "plain")


def test_colour_spaces_and_the_program_path_agree_with_cycles(bpy_kajiya, tmp_path):
    """Through a Mapping node (the shader program): an sRGB, a Non-Color and a
    float image under each interpolation, and the extensions on sRGB."""
    def tiles(bpy):
        kinds = [_image(bpy, k, k) for k in ("srgb", "non_color", "float")]
        return ([(img, i, 'REPEAT', True) for img in kinds for i in INTERPOLATIONS[:3]]
                + [(kinds[0], 'Linear', e, True) for e in EXTENSIONS[1:]])
    _agree(bpy_kajiya, tmp_path, tiles, "program")


def test_image_options_no_longer_warn(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    _scene(bpy, 16, 1, lambda bpy: [(_image(bpy, "Texels", "srgb"), i, e, m) for i, e, m in
                                    (("Closest", "CLIP", False), ("Cubic", "MIRROR", True), ("Smart", "EXTEND", False))])
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    assert not [w for w in ex.warnings if "interpolation" in w or "extension" in w], ex.warnings
    # Each (image, extension, interpolation) is one texture: the 8-bit sRGB
    # texels as stored, decoded in the core.
    assert sorted(t[3:] for t in ex.textures) == sorted([(3, 1, 1), (4, 2, 1), (1, 2, 1)])
    assert math.isclose(float(ex.textures[0][2].max()), 0.95, abs_tol=0.003)
