"""View Layer > Light Groups: each group a pass Combined_<name> holding the
light of its lamps, emissive objects and world, against Cycles' pass block
by block; the groups and the ungrouped rest sum to Combined; a view layer
without groups stores nothing for them."""

import math

import numpy as np

import bscenes
from kajiya_test_util import block_z, sidak_z
from test_light_passes import core_render
from test_passes import render_pass

RES, SPP = 24, 64


def groups_scene(bpy, third="C"):
    """A floor and a wall, a spot and a sun in group A, an emissive panel in
    A, an area light and the world in B, a point light in `third` ("" for
    no group)."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    bscenes.camera(bpy, scene, location=(0, -6, 1.5), rotation=(math.radians(80), 0, 0), lens=30.0)
    world = bscenes.world(bpy, scene, color=(0.2, 0.25, 0.3))
    bscenes.plane(bpy, scene, "Floor", 12.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6), "Floor"))
    bscenes.mesh(bpy, scene, "Wall", [(-6, 3, 0), (6, 3, 0), (6, 3, 6), (-6, 3, 6)], [(0, 1, 2, 3)],
                 bscenes.diffuse(bpy, (0.5, 0.4, 0.3), "Wall"))
    panel = bscenes.mesh(bpy, scene, "Panel", [(1.5, 2.9, 0.5), (2.5, 2.9, 0.5), (2.5, 2.9, 1.5), (1.5, 2.9, 1.5)],
                         [(0, 3, 2, 1)], bscenes.emission(bpy, 3.0, (1.0, 0.6, 0.3)))
    view_layer = scene.view_layers[0]
    for name in ("A", "B", "C"):
        view_layer.lightgroups.add(name=name)

    def lamp(name, kind, energy, location, rotation=(0, 0, 0), group=""):
        ob = bpy.data.objects.new(name, bpy.data.lights.new(name, kind))
        ob.data.energy = energy
        ob.location, ob.rotation_euler = location, rotation
        ob.lightgroup = group
        scene.collection.objects.link(ob)
        return ob

    lamp("Spot", 'SPOT', 300.0, (-2, -1, 4), (math.radians(20), math.radians(-20), 0), "A")
    lamp("Sun", 'SUN', 1.0, (0, 0, 5), (math.radians(50), 0, math.radians(40)), "A")
    panel.lightgroup = "A"
    area = lamp("Area", 'AREA', 100.0, (1.5, -1, 3), (math.radians(20), 0, 0), "B")
    area.data.size = 1.0
    world.lightgroup = "B"
    lamp("Point", 'POINT', 80.0, (0, 1, 1.5), group=third)
    return scene


def test_light_group_passes_match_cycles(bpy_kajiya, tmp_path):
    """Combined_A, _B and _C against Cycles' passes: block means within the
    noise of two seeds per engine (Sidak over the groups' blocks and channels)."""
    bpy = bpy_kajiya
    scene = groups_scene(bpy)
    zs = {}
    for group in ("A", "B", "C"):
        img = {}
        for engine in ("KAJIYA", "CYCLES"):
            for seed in (1, 2):
                scene.kajiya.seed = scene.cycles.seed = seed
                img[engine, seed] = render_pass(bpy, tmp_path, "Combined_" + group, engine,
                                                f"{seed}").astype(np.float64)[..., :3]
        zs[group] = block_z(img["KAJIYA", 1], img["KAJIYA", 2], img["CYCLES", 1], img["CYCLES", 2], 4,
                            rel_floor=1e-3)
    threshold = sidak_z(0.01, sum(z[0].size for z in zs.values()))
    for group, (z, mk, mc) in zs.items():
        assert mk.max() > 0.01, group  # every group lights something
        worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
        assert np.abs(z).max() < threshold, (group, worst, mk[worst], mc[worst], z[worst], threshold)


def test_the_groups_and_the_rest_sum_to_combined(bpy_kajiya):
    """Every emitter in a group: the groups sum to Combined pixel by pixel
    (the same paths' light, split by where it came from); one lamp in none:
    Combined holds more, the groups are unchanged."""
    bpy = bpy_kajiya
    groups_scene(bpy)
    film, rgba, _ = lightgroup_render(bpy)
    total = sum(film.tile_lightgroup(g, (0, 0, RES, RES)) for g in ("A", "B", "C"))
    np.testing.assert_allclose(total, rgba[..., :3], rtol=1e-4, atol=1e-5)
    bpy.data.objects["Point"].lightgroup = ""
    film2, rgba2, _ = lightgroup_render(bpy)
    rest = rgba2[..., :3] - sum(film2.tile_lightgroup(g, (0, 0, RES, RES)) for g in ("A", "B", "C"))
    assert rest.min() > -1e-5 and rest.mean() > 0.01, rest.mean()
    assert np.all(film2.tile_lightgroup("C", (0, 0, RES, RES)) == 0.0)


def lightgroup_render(bpy):
    """core_render with the view layer's light groups."""
    from addon import export
    from addon.film import Film
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    names = exported.lightgroup_names
    assert names == ["A", "B", "C"]
    return _render(bpy, exported, names)


def _render(bpy, exported, names):
    from addon import engine
    from addon.film import Film
    from addon.native import _core
    from addon.viewport import core_settings
    scene = bpy.context.scene
    args, kwargs = exported.core_args()
    cs = core_settings(scene.kajiya)
    del cs["samples"]
    sc = _core.Scene(*args, **kwargs, **cs)
    film = Film(RES, RES, (), **engine.film_settings(scene), lightgroups=names)
    buf = np.empty((RES, RES, 4), np.float32)
    sq = np.empty((RES, RES), np.float32)
    aov = film.pass_buffers(RES, RES, True)
    sc.render_tile(0, 0, RES, RES, 0, 16, buf, sq, None, **aov)
    film.add((0, 0, RES, RES), 16, buf, sq, None, aov)
    return film, film.tile_rgba((0, 0, RES, RES)), sc


def test_no_light_group_costs_nothing(bpy_kajiya):
    """Without light groups the export gives the core none and the film
    keeps no sum for them; with three, 3 x 3 floats a pixel."""
    bpy = bpy_kajiya
    from addon import export
    from addon.film import Film
    scene = groups_scene(bpy)
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    assert exported.light_groups is not None
    film = Film(RES, RES, lightgroups=exported.lightgroup_names)
    assert film.nbytes() == Film(RES, RES).nbytes() + RES * RES * 9 * 8
    for _ in range(3):
        scene.view_layers[0].lightgroups.remove(scene.view_layers[0].lightgroups[0])
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    assert exported.light_groups is None and exported.lightgroup_names == []
    assert "light_groups" not in exported.core_args()[1]
    film = Film(RES, RES, lightgroups=exported.lightgroup_names)
    assert film.group_sum is None and "lightgroups" not in film.pass_buffers(RES, RES, True)


def test_an_instance_takes_its_instancers_group_where_it_has_none(bpy_kajiya):
    """Cycles' sync_object: an object's Light Group, else its instancer's;
    for an emissive panel and a lamp instanced by a collection instance."""
    bpy = bpy_kajiya
    from addon import export
    scene = groups_scene(bpy)
    coll = bpy.data.collections.new("Lamps")
    panel, point = bpy.data.objects["Panel"], bpy.data.objects["Point"]
    for ob in (panel, point):
        scene.collection.objects.unlink(ob)
        coll.objects.link(ob)
        ob.lightgroup = ""
    empty = bpy.data.objects.new("Instancer", None)
    empty.instance_type, empty.instance_collection = 'COLLECTION', coll
    empty.lightgroup = "C"
    scene.collection.objects.link(empty)
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    lamps, tris, world, count = exported.light_groups
    assert count == 3 and world == 1
    assert sorted(lamps.tolist()) == [0, 0, 1, 2]  # spot, sun in A; area in B; the point in C
    assert (tris == 2).sum() == 2 and (tris == 255).sum() == len(tris) - 2  # the panel's two triangles


def test_groups_past_the_cores_32_are_warned(bpy_kajiya):
    """The core keeps 32 groups; a 33rd is named in the warning and not written."""
    bpy = bpy_kajiya
    from addon import engine, export
    scene = groups_scene(bpy)
    vl = scene.view_layers[0]
    for i in range(30):
        vl.lightgroups.add(name=f"G{i:02d}")
    exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    assert len(exported.lightgroup_names) == 32 and exported.light_groups[3] == 32
    assert any("light group 'G29'" in m for m in exported.warnings), exported.warnings
    assert not any("light group 'G28'" in m for m in exported.warnings)
    names = [n for n, *_ in engine.render_passes(vl) if n.startswith("Combined_")]
    assert len(names) == 32 and "Combined_G29" not in names
