"""Object Index, Material Index, Cryptomatte (Object, Material, Asset) and UV
against Cycles' and against their definitions; the manifest Blender's
Cryptomatte node reads; nothing exported or stored when they are off."""

import json
import math

import numpy as np

import bscenes
from kajiya_test_util import exr_string_attributes, render_to_array, sidak_z
from test_passes import route_pass


def ortho_tiles(bpy, res=16, samples=4):
    """An orthographic view 4 m wide (16 px of 0.25 m) of planes whose edges
    lie on pixel edges, so every pixel sees one thing whatever its samples:
    Left (x -2..0, index 5, material M1 index 3), Right (0..1, a child of
    Left, index 9, M2 index 7), two collection instances of Tile (index 4,
    M3 index 2) at x 1..1.5 and 1.5..2 in the upper half, and the world in
    the lower half of x 1..2."""
    scene = bscenes.empty(bpy, res=res, samples=samples)
    cam = bscenes.camera(bpy, scene, location=(0, -6, 0), rotation=(math.pi / 2, 0, 0))
    cam.data.type = 'ORTHO'
    cam.data.ortho_scale = 4.0
    bscenes.world(bpy, scene)
    m1 = bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "M1")
    m2 = bscenes.diffuse(bpy, (0.6, 0.4, 0.3), "M2")
    m3 = bscenes.diffuse(bpy, (0.2, 0.4, 0.6), "M3")
    m1.pass_index, m2.pass_index, m3.pass_index = 3, 7, 2
    left = bscenes.mesh(bpy, scene, "Left", [(-2, 0, -2), (0, 0, -2), (0, 0, 2), (-2, 0, 2)], [(0, 1, 2, 3)], m1)
    right = bscenes.mesh(bpy, scene, "Right", [(0, 0, -2), (1, 0, -2), (1, 0, 2), (0, 0, 2)], [(0, 1, 2, 3)], m2)
    left.pass_index, right.pass_index = 5, 9
    right.parent = left
    coll = bpy.data.collections.new("Tiles")
    tile = bpy.data.objects.new("Tile", bpy.data.meshes.new("Tile"))
    tile.data.from_pydata([(0, 0, 0), (0.5, 0, 0), (0.5, 0, 2), (0, 0, 2)], [], [(0, 1, 2, 3)])
    tile.data.materials.append(m3)
    tile.pass_index = 4
    coll.objects.link(tile)
    for i, x in enumerate((1.0, 1.5)):
        e = bpy.data.objects.new(f"Instancer{i}", None)
        e.instance_type, e.instance_collection = 'COLLECTION', coll
        e.location = (x, -0.5, 0)
        scene.collection.objects.link(e)
    return scene


def render(bpy, tmp_path, name, engine, tag=""):
    route_pass(bpy, bpy.context.scene, name)
    path = str(tmp_path / f"{engine}_{name.replace(' ', '_')}{tag}.exr")
    return render_to_array(bpy, path, engine), path


def test_index_passes_are_the_objects_and_materials_pass_index(bpy_kajiya, tmp_path):
    """Each pixel's Object and Material Index is its object's and material's
    pass_index (0 on the world), instances included, exactly as Cycles'."""
    bpy = bpy_kajiya
    scene = ortho_tiles(bpy)
    vl = scene.view_layers[0]
    vl.use_pass_object_index = vl.use_pass_material_index = True
    # Columns (x) of the pixels: Left 0-7, Right 8-11, the tiles 12-15; rows (y up) 8-15 the tiles, 0-7 the world.
    expected = {"Object Index": (5, 9, 4), "Material Index": (3, 7, 2)}
    for name, (a, b, t) in expected.items():
        want = np.zeros((16, 16), np.float32)
        want[:, :8], want[:, 8:12], want[8:, 12:] = a, b, t
        got = {e: render(bpy, tmp_path, name, e)[0][..., 0] for e in ("KAJIYA", "CYCLES")}
        np.testing.assert_array_equal(got["KAJIYA"], want, err_msg=name)
        np.testing.assert_array_equal(got["KAJIYA"], got["CYCLES"], err_msg=name)


def matte(crypto, object_id):
    """The matte of one id, as Blender's Cryptomatte node computes it: the
    coverage of every rank holding that id. crypto: (h, w, ranks, 2)."""
    return np.where(crypto[..., 0] == np.float32(object_id), crypto[..., 1], 0.0).sum(axis=-1)


def crypto_ranks(bpy, tmp_path, layer, engine, passes, tag=""):
    """(h, w, 2 * passes, 2): the layer's (id, coverage) ranks."""
    ranks = []
    for i in range(passes):
        img = render(bpy, tmp_path, f"{layer}{i:02d}", engine, tag)[0]
        ranks += [img[..., 0:2], img[..., 2:4]]
    return np.stack(ranks, axis=-2)


def sphere_scene(bpy, res=24, samples=256):
    """A sphere (material Ball) before a wall (Wall): the sphere's edge is
    partly covered pixels, and every pixel is wholly covered by the two."""
    from test_passes import uv_sphere
    scene = bscenes.empty(bpy, res=res, samples=samples)
    bscenes.camera(bpy, scene, location=(0, -6, 0), lens=35.0)
    bscenes.world(bpy, scene)
    bscenes.mesh(bpy, scene, "Wall", [(-9, 3, -9), (9, 3, -9), (9, 3, 9), (-9, 3, 9)], [(0, 1, 2, 3)],
                 bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "Plaster"))
    uv_sphere(bpy, scene, "Ball", 1.2, (0.3, 0, 0.2), bscenes.diffuse(bpy, (0.8, 0.2, 0.2), "Red"))
    return scene


def test_cryptomatte_ids_coverage_and_matte_match_cycles(bpy_kajiya, tmp_path):
    """Cryptomatte Object and Material with Levels 6 (three passes of two
    ranks): the rank-0 id of each pixel wholly on an object is Cycles' id
    for it (the hash of its name); coverage sums to 1 per pixel; the matte of
    the sphere and of its material equals Cycles' within the noise of a
    coverage fraction at its edge (two binomial estimates, Sidak over the pixels)."""
    from addon.export import ids
    bpy = bpy_kajiya
    samples = 256
    scene = sphere_scene(bpy, samples=samples)
    vl = scene.view_layers[0]
    vl.use_pass_cryptomatte_object = vl.use_pass_cryptomatte_material = True
    vl.pass_cryptomatte_depth = 6
    checks = {"CryptoObject": ("Ball", "Wall"), "CryptoMaterial": ("Red", "Plaster")}
    for layer, (ball, wall) in checks.items():
        k = crypto_ranks(bpy, tmp_path, layer, "KAJIYA", 3)
        c = crypto_ranks(bpy, tmp_path, layer, "CYCLES", 3)
        np.testing.assert_allclose(k[..., 1].sum(axis=-1), 1.0, atol=1e-5, err_msg=layer)
        np.testing.assert_allclose(c[..., 1].sum(axis=-1), 1.0, atol=1e-5, err_msg=layer)
        mk, mc = matte(k, ids.cryptomatte_id(ball)), matte(c, ids.cryptomatte_id(ball))
        whole = (mk == 1.0) & (mc == 1.0)
        assert whole.sum() > 20, layer
        np.testing.assert_array_equal(k[..., 0, 0][whole], np.float32(ids.cryptomatte_id(ball)))
        np.testing.assert_array_equal(k[..., 0, 0][whole], c[..., 0, 0][whole])
        none = (mk == 0.0) & (mc == 0.0)
        np.testing.assert_array_equal(k[..., 0, 0][none], np.float32(ids.cryptomatte_id(wall)))
        np.testing.assert_array_equal(k[..., 0, 0][none], c[..., 0, 0][none])
        # The ranks hold each id once, largest coverage first.
        assert np.all(np.diff(k[..., 1], axis=-1) <= 0.0), layer
        # The edge: binomial coverage estimates, the variance of each p(1 - p) / n about their pooled p.
        edge = ~(whole | none)
        assert edge.sum() > 10, layer
        p = np.clip((mk + mc) / 2, 0.5 / samples, 1 - 0.5 / samples)
        z = (mk - mc)[edge] / np.sqrt(2 * p * (1 - p) / samples)[edge]
        assert np.abs(z).max() < sidak_z(0.01, int(edge.sum())), (layer, np.abs(z).max())


def test_cryptomatte_asset_is_the_topmost_parent_and_the_manifest_names_it(bpy_kajiya, tmp_path):
    """Cryptomatte Asset takes an object's topmost parent (Right is Left's
    child: both are Left), as Cycles'; the EXR's header carries each layer's
    name, hash, conversion and manifest as Cycles writes them."""
    from addon.export import ids
    bpy = bpy_kajiya
    scene = ortho_tiles(bpy)
    vl = scene.view_layers[0]
    vl.use_pass_cryptomatte_object = vl.use_pass_cryptomatte_material = vl.use_pass_cryptomatte_asset = True
    vl.pass_cryptomatte_depth = 2
    asset, path = render(bpy, tmp_path, "CryptoAsset00", "KAJIYA")
    cycles = render(bpy, tmp_path, "CryptoAsset00", "CYCLES")[0]
    np.testing.assert_array_equal(asset, cycles)
    np.testing.assert_array_equal(asset[:, :12, 0], np.float32(ids.cryptomatte_id("Left")))
    np.testing.assert_array_equal(asset[8:, 12:, 0], np.float32(ids.cryptomatte_id("Tile")))
    np.testing.assert_array_equal(asset[:8, 12:], 0.0)   # the world: no id, no coverage
    attrs = exr_string_attributes(path)
    layers = {v: k.rsplit("/", 1)[0] for k, v in attrs.items() if k.startswith("cryptomatte/") and k.endswith("/name")}
    want = {"ViewLayer.CryptoObject": {"Left", "Right", "Tile"}, "ViewLayer.CryptoMaterial": {"M1", "M2", "M3"},
            "ViewLayer.CryptoAsset": {"Left", "Tile"}}
    assert set(layers) == set(want), attrs
    for name, prefix in layers.items():
        assert prefix == f"cryptomatte/{ids.murmur3_32(name.encode()):08x}"[:19]
        assert attrs[prefix + "/hash"] == "MurmurHash3_32"
        assert attrs[prefix + "/conversion"] == "uint32_to_float32"
        manifest = json.loads(attrs[prefix + "/manifest"])
        assert set(manifest) == want[name], (name, manifest)
        for obj, h in manifest.items():
            assert h == f"{ids.murmur3_32(obj.encode()):08x}"


def test_id_passes_off_export_and_store_nothing(bpy_kajiya):
    """Without an index or Cryptomatte pass the export has no identities and
    the film no Cryptomatte sums; with one, it has them."""
    from addon import export
    from addon.film import Film
    bpy = bpy_kajiya
    scene = ortho_tiles(bpy)
    dg = bpy.context.evaluated_depsgraph_get()
    assert export.export_scene(None, dg, 16, 16).identities is None
    assert "tri_object" not in export.export_scene(None, dg, 16, 16).core_args()[1]
    assert Film(16, 16, ["Depth"]).nbytes() == Film(16, 16, ["Depth"], crypto_slots=6).nbytes()
    scene.view_layers[0].use_pass_object_index = True
    dg = bpy.context.evaluated_depsgraph_get()
    kw = export.export_scene(None, dg, 16, 16).core_args()[1]
    assert len(kw["tri_object"]) == 4 and len(kw["instance_object"]) == 2


def test_uv_pass_is_the_first_hits_uv_where_the_mesh_has_a_map(bpy_kajiya, tmp_path):
    """UV: the mean of (u, v, 1) over the samples on a mesh with a UV map
    (Left, u = (x + 2) / 2 and v = (z + 2) / 4: a pixel's mean is its
    centre's UV), 0 on meshes without one and on the world, as Cycles'.
    Per sample u varies by 1/8 across a pixel: 256 samples put the mean
    within 5 sigma = 0.012 of the centre whatever the sampler."""
    bpy = bpy_kajiya
    samples = 256
    scene = ortho_tiles(bpy, samples=samples)
    left = scene.objects["Left"].data
    uv = left.uv_layers.new(name="UVMap")
    for loop in left.loops:
        x, _, z = left.vertices[loop.vertex_index].co
        uv.uv[loop.index].vector = ((x + 2) / 2, (z + 2) / 4)
    scene.view_layers[0].use_pass_uv = True
    centre = (np.arange(16) + 0.5) * 0.25 - 2.0   # pixel centres in x and z
    want = np.zeros((16, 16, 3))
    want[:, :8, 0] = ((centre[:8] + 2) / 2)[None, :]
    want[:, :8, 1] = ((centre + 2) / 4)[:, None]
    want[:, :8, 2] = 1.0
    for engine in ("KAJIYA", "CYCLES"):
        got = render(bpy, tmp_path, "UV", engine)[0][..., :3]
        np.testing.assert_allclose(got[..., :2], want[..., :2], atol=0.012, err_msg=engine)
        np.testing.assert_array_equal(got[..., 2], want[..., 2], err_msg=engine)
        np.testing.assert_array_equal(got[:, 8:], 0.0, err_msg=engine)


def test_shader_aovs_of_constant_inputs_match_cycles(bpy_kajiya, tmp_path):
    """View Layer > Shader AOV: a value AOV from an unlinked AOV Output and a
    colour AOV from an RGB node on Left's material, none on Right's: the
    passes equal Cycles' pixel for pixel (colour alpha 1 where written, 0
    elsewhere); an unlinked AOV Output inside a node group on Right's writes
    its constant as Cycles does (test_aov_graph.py has the varying ones)."""
    bpy = bpy_kajiya
    scene = ortho_tiles(bpy)
    vl = scene.view_layers[0]
    for name, kind in (("mask", 'VALUE'), ("tint", 'COLOR')):
        aov = vl.aovs.add()
        aov.name, aov.type = name, kind
    nt = bpy.data.materials["M1"].node_tree
    out = nt.nodes.new("ShaderNodeOutputAOV")
    out.aov_name = "mask"
    out.inputs["Value"].default_value = 0.25
    out = nt.nodes.new("ShaderNodeOutputAOV")
    out.aov_name = "tint"
    rgb = nt.nodes.new("ShaderNodeRGB")
    rgb.outputs[0].default_value = (0.1, 0.2, 0.3, 1.0)
    nt.links.new(rgb.outputs[0], out.inputs["Color"])
    group = bpy.data.node_groups.new("Masks", "ShaderNodeTree")
    group.nodes.new("ShaderNodeOutputAOV").aov_name = "tint"
    group.nodes[-1].inputs["Color"].default_value = (0.7, 0.5, 0.3, 1.0)
    bpy.data.materials["M2"].node_tree.nodes.new("ShaderNodeGroup").node_tree = group
    for name in ("mask", "tint"):
        k = render(bpy, tmp_path, name, "KAJIYA")[0]
        c = render(bpy, tmp_path, name, "CYCLES")[0]
        np.testing.assert_array_equal(k[:, :12], c[:, :12], err_msg=name)
    mask = render(bpy, tmp_path, "mask", "KAJIYA")[0][..., 0]
    np.testing.assert_array_equal(mask[:, :8], 0.25)
    np.testing.assert_array_equal(mask[:, 8:], 0.0)
    tint = render(bpy, tmp_path, "tint", "KAJIYA")[0]
    np.testing.assert_allclose(tint[:, :8], np.broadcast_to([0.1, 0.2, 0.3, 1.0], (16, 8, 4)), rtol=1e-6)
    np.testing.assert_allclose(tint[:, 8:12], np.broadcast_to([0.7, 0.5, 0.3, 1.0], (16, 4, 4)), rtol=1e-6)


def test_cryptomatte_node_picks_an_object_from_a_kajiya_render_as_from_cycles(bpy_kajiya, tmp_path):
    """Blender's compositor Cryptomatte node, Render source, picking Ball by
    name: its Matte from a Kajiya render is 1 inside the sphere, 0 on the
    wall, and at the edge within binomial noise of Cycles' (Sidak)."""
    bpy = bpy_kajiya
    samples = 256
    scene = sphere_scene(bpy, samples=samples)
    scene.view_layers[0].use_pass_cryptomatte_object = True
    tree = bpy.data.node_groups.new("Crypto", "CompositorNodeTree")
    scene.compositing_node_group = tree
    scene.render.use_compositing = True
    tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    layers = tree.nodes.new("CompositorNodeRLayers")
    node = tree.nodes.new("CompositorNodeCryptomatteV2")
    node.source, node.scene = 'RENDER', scene
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(layers.outputs["Image"], node.inputs["Image"])
    tree.links.new(node.outputs["Matte"], out.inputs[0])
    mattes = {}
    for engine in ("KAJIYA", "CYCLES"):
        scene.render.engine = engine
        node.matte_id = "Ball"
        mattes[engine] = render_to_array(bpy, str(tmp_path / f"node_{engine}.exr"), engine)[..., 0]
    mk, mc = mattes["KAJIYA"], mattes["CYCLES"]
    whole, none = (mk == 1.0) & (mc == 1.0), (mk == 0.0) & (mc == 0.0)
    assert whole.sum() > 20 and none.sum() > 20
    edge = ~(whole | none)
    assert edge.sum() > 10
    p = np.clip((mk + mc) / 2, 0.5 / samples, 1 - 0.5 / samples)
    z = (mk - mc)[edge] / np.sqrt(2 * p * (1 - p) / samples)[edge]
    assert np.abs(z).max() < sidak_z(0.01, int(edge.sum())), np.abs(z).max()
