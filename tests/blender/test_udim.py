"""UDIM (tiled) images in the Image Texture node against Cycles: a plane
UV-mapped over 2 x 2 tiles of different colours and sizes, with a column
past them where no tile is (Cycles' missing magenta) and one left of u = 0
(still the first tile's column, wrapped by its extension: Cycles truncates
the UV to find the tile); 8-bit sRGB PNG tiles and float OpenEXR tiles in
a Non-Color image; generated tiles; the Alpha output; a missing tile named
in a warning."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import block_z, both, sidak_z

RES, BLOCK = 32, 4
# Tile number -> (width, height, colour at its lower-left, colour at its upper-right).
TILES = {1001: (6, 4, (0.9, 0.1, 0.1), (0.6, 0.5, 0.0)), 1002: (5, 7, (0.1, 0.8, 0.2), (0.0, 0.3, 0.9)),
         1011: (8, 8, (0.1, 0.2, 0.9), (0.9, 0.9, 0.9)), 1012: (3, 5, (0.9, 0.8, 0.1), (0.2, 0.0, 0.4))}


def tile_pixels(w, h, lo, hi, alpha=False):
    """A bilinear ramp from lo to hi over the tile, so a wrong offset or size shows."""
    y, x = np.mgrid[0:h, 0:w]
    t = ((x + 0.5) / w + (y + 0.5) / h)[..., None] / 2.0
    px = np.ones((h, w, 4), np.float32)
    px[..., :3] = np.asarray(lo) * (1.0 - t) + np.asarray(hi) * t
    if alpha:
        px[..., 3] = 0.3 + 0.6 * (x + 0.5) / w
    return px


def udim_image(bpy, tmp_path, ext, alpha=False):
    """The tiles written as one file each (name.<tile>.ext) and loaded as one tiled image."""
    fmt = {"png": 'PNG', "exr": 'OPEN_EXR'}[ext]
    for n, (w, h, lo, hi) in TILES.items():
        im = bpy.data.images.new(f"t{n}", w, h, alpha=True, float_buffer=(ext == "exr"))
        im.pixels.foreach_set(tile_pixels(w, h, lo, hi, alpha).ravel())
        im.filepath_raw, im.file_format = str(tmp_path / f"tex.{n}.{ext}"), fmt
        im.save()
        bpy.data.images.remove(im)
    img = bpy.data.images.load(str(tmp_path / f"tex.1001.{ext}"))
    img.source = 'TILED'
    assert sorted(t.number for t in img.tiles) == sorted(TILES)
    if ext == "exr":
        img.colorspace_settings.name = 'Non-Color'
    return img


def udim_plane(bpy, scene, img, interpolation='Linear', use_alpha=False):
    """An emissive plane whose UVs run over u in [-0.5, 2.5], v in [0, 2]:
    the camera sees the texture itself, lit by nothing."""
    def build(nt):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image, tex.interpolation = img, interpolation
        em = nt.nodes.new("ShaderNodeEmission")
        nt.links.new(tex.outputs["Color"], em.inputs["Color"])
        if not use_alpha:
            return em
        mix, tr = nt.nodes.new("ShaderNodeMixShader"), nt.nodes.new("ShaderNodeBsdfTransparent")
        nt.links.new(tex.outputs["Alpha"], mix.inputs["Fac"])
        nt.links.new(tr.outputs[0], mix.inputs[1])
        nt.links.new(em.outputs[0], mix.inputs[2])
        return mix
    mat = bscenes.node_material(bpy, build, name="UDIM")
    # A grid with a vertex inside every tile: Cycles' final renders load only
    # the tiles some UV vertex falls in (ImageTextureNode::cull_tiles).
    us, vs = (-0.5, 0.5, 1.5, 2.5), (0.0, 0.5, 1.5, 2.0)
    verts = [(u - 1.0, v - 1.0, 0.0) for v in vs for u in us]
    faces = [(j * 4 + i, j * 4 + i + 1, (j + 1) * 4 + i + 1, (j + 1) * 4 + i) for j in range(3) for i in range(3)]
    ob = bscenes.mesh(bpy, scene, "Plane", verts, faces, mat)
    uv = ob.data.uv_layers.new(name="UVMap")
    for loop in ob.data.loops:
        x, y, _ = verts[loop.vertex_index]
        uv.data[loop.index].uv = (x + 1.0, y + 1.0)
    bscenes.top_ortho_camera(bpy, scene, 3.0)
    return ob


CASES = [("png", 'Linear', False), ("png", 'Closest', False), ("exr", 'Linear', False), ("exr", 'Linear', True)]
Z_ALL = (len(CASES) + 1) * (RES // BLOCK) ** 2 * 3


def assert_agree(images):
    # A relative floor of 0.5%: where a tile's edge crosses a pixel the two
    # engines' stratified samples land differently; a wrong tile or offset is
    # tens of percent of a block.
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        BLOCK, rel_floor=5e-3)
    threshold = sidak_z(0.01, Z_ALL)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (worst, mk[worst], mc[worst], z[worst], threshold)
    return mk, mc


@pytest.mark.parametrize("ext,interpolation,use_alpha", CASES)
def test_udim_tiles_match_cycles(bpy_kajiya, tmp_path, ext, interpolation, use_alpha):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=16)
    bscenes.world(bpy, scene, color=(0.0, 0.0, 0.0))
    img = udim_image(bpy, tmp_path, ext, alpha=use_alpha)
    udim_plane(bpy, scene, img, interpolation, use_alpha)
    images = both(bpy, tmp_path, 16, f"udim{ext}{interpolation}")
    mk, mc = assert_agree(images)
    # The column past tiles 1002 and 1012 (u in [2, 2.5], the frame's right sixth) is magenta.
    if not use_alpha:
        right = images["KAJIYA", 1][8:24, -4:, :3].reshape(-1, 3)
        assert np.allclose(right, (1.0, 0.0, 1.0), atol=1e-3), right[:3]
    print(f"udim {ext} {interpolation} alpha {use_alpha}: mean {mk.mean():.4f} vs {mc.mean():.4f}")


def test_generated_udim_tiles_match_cycles(bpy_kajiya, tmp_path):
    """Tiles Blender generates (Image > New with tiles, Add Tile with Fill),
    read through the image itself as Cycles does."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=16)
    bscenes.world(bpy, scene, color=(0.0, 0.0, 0.0))
    img = bpy.data.images.new("Generated", 8, 8, tiled=True, float_buffer=True)
    img.tiles[0].generated_color = (0.8, 0.3, 0.1, 1.0)
    with bpy.context.temp_override(edit_image=img):
        for n, col, kind in ((1002, (0.1, 0.7, 0.3, 1.0), 'BLANK'), (1011, (0.2, 0.2, 0.9, 1.0), 'COLOR_GRID'),
                             (1012, (0.9, 0.9, 0.2, 1.0), 'UV_GRID')):
            assert 'FINISHED' in bpy.ops.image.tile_add(number=n, count=1, fill=True, color=col, generated_type=kind,
                                                         width=16, height=16, float=True)
    udim_plane(bpy, scene, img)
    images = both(bpy, tmp_path, 16, "generated")
    mk, mc = assert_agree(images)
    print(f"udim generated: mean {mk.mean():.4f} vs {mc.mean():.4f}")


def test_udim_exports_its_tiles_and_names_a_missing_one(bpy_kajiya, tmp_path):
    """Each tile its own texture in the core's table, its number and size;
    no 'first tile' warning; a tile whose file is gone named once."""
    bpy = bpy_kajiya
    from addon.export import shader_graph as SG
    scene = bscenes.empty(bpy, res=RES)
    img = udim_image(bpy, tmp_path, "png")
    udim_plane(bpy, scene, img)
    (tmp_path / "tex.1011.png").unlink()  # still in image.tiles, its file gone
    assert 1011 in [t.number for t in img.tiles]
    textures = SG.M.TextureRegistry()
    problems = []
    index, a_index, how = SG._udim_textures(textures, bpy.data.materials["UDIM"].node_tree.nodes["Image Texture"],
                                            False, problems)
    entries = textures.images[index:]
    assert [(e[6], e[0], e[1]) for e in entries] == [(n, TILES[n][0], TILES[n][1]) for n in (1001, 1002, 1012)]
    assert entries[0][7] == 3 and all(e[7] == 0 for e in entries[1:])
    assert all(e[5] == 1 for e in entries)  # 8-bit sRGB: decoded after filtering
    assert a_index == -1
    assert len(problems) == 1 and "1011" in problems[0] and "magenta" in problems[0], problems


@pytest.mark.parametrize("colorspace", ['Non-Color', 'Linear Rec.709'])
def test_alpha_of_a_plain_image_in_a_data_colour_space_matches_cycles(bpy_kajiya, tmp_path, colorspace):
    """Not UDIM alone: with the Alpha output used, Cycles unassociates the
    colour of a float image but not of one in a data colour space
    (Non-Color): there it is the colour as stored, alpha already in it."""
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=RES, samples=16)
    bscenes.world(bpy, scene, color=(0.0, 0.0, 0.0))
    w, h, lo, hi = TILES[1001]
    im = bpy.data.images.new("plain", w, h, alpha=True, float_buffer=True)
    im.pixels.foreach_set(tile_pixels(w, h, lo, hi, alpha=True).ravel())
    im.filepath_raw, im.file_format = str(tmp_path / "plain.exr"), 'OPEN_EXR'
    im.save()
    bpy.data.images.remove(im)
    img = bpy.data.images.load(str(tmp_path / "plain.exr"))
    img.colorspace_settings.name = colorspace
    udim_plane(bpy, scene, img, use_alpha=True)
    images = both(bpy, tmp_path, 16, "plain")
    mk, mc = assert_agree(images)
    print(f"plain {colorspace} alpha: mean {mk.mean():.4f} vs {mc.mean():.4f}")
