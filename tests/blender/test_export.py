"""The exporter against Blender's own notion of the same data."""

import os
import subprocess
import sys

import numpy as np
import pytest

import bscenes
from kajiya_test_util import read_exr

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.mark.parametrize("fit,res,shift", [
    ('AUTO', (64, 32), (0.0, 0.0)), ('AUTO', (32, 64), (0.1, -0.2)),
    ('HORIZONTAL', (40, 30), (0.0, 0.3)), ('VERTICAL', (40, 30), (-0.25, 0.0)),
    ('VERTICAL', (30, 40), (0.2, 0.1))])
def test_camera_view_plane_matches_blenders_camera_frame(bpy_kajiya, fit, res, shift):
    bpy = bpy_kajiya
    from addon.export import camera as cam_export
    scene = bscenes.empty(bpy)
    scene.render.resolution_x, scene.render.resolution_y = res
    cam = bscenes.camera(bpy, scene, lens=35.0)
    cam.data.sensor_fit = fit
    cam.data.sensor_width, cam.data.sensor_height = 36.0, 20.0
    cam.data.shift_x, cam.data.shift_y = shift
    bpy.context.view_layer.update()
    params = cam_export.export_camera(None, scene, cam, res[0], res[1], [])
    left, right, bottom, top = params[12:16]
    # view_frame: the frame's corners in camera space on the plane z = -d.
    frame = np.array([tuple(v) for v in cam.data.view_frame(scene=scene)])
    d = -frame[0, 2]
    xs, ys = frame[:, 0] / d, frame[:, 1] / d
    np.testing.assert_allclose([left, right, bottom, top], [xs.min(), xs.max(), ys.min(), ys.max()],
                               rtol=1e-5, atol=1e-6)
    # The camera looks down its local -Z: the rotation part is the object's.
    assert params[18] == 0 and params[19] == 0  # perspective, pinhole
    rot = np.array(params[:12]).reshape(3, 4)[:, :3]
    np.testing.assert_allclose(rot, np.array(cam.matrix_world)[:3, :3], atol=1e-6)
    np.testing.assert_allclose(rot @ [0, 0, -1], [0, 1, 0], atol=1e-6)  # bscenes' camera looks along +Y


@pytest.mark.parametrize("fit,res,shift", [('AUTO', (64, 32), (0.1, 0.0)), ('VERTICAL', (30, 40), (0.0, -0.2))])
def test_orthographic_view_plane_matches_blenders_camera_frame(bpy_kajiya, fit, res, shift):
    bpy = bpy_kajiya
    from addon.export import camera as cam_export
    scene = bscenes.empty(bpy)
    scene.render.resolution_x, scene.render.resolution_y = res
    cam = bscenes.camera(bpy, scene)
    cam.data.type = 'ORTHO'
    cam.data.ortho_scale = 7.5
    cam.data.sensor_fit = fit
    cam.data.shift_x, cam.data.shift_y = shift
    params = cam_export.export_camera(None, scene, cam, res[0], res[1], [])
    frame = np.array([tuple(v) for v in cam.data.view_frame(scene=scene)])
    np.testing.assert_allclose(params[12:16], [frame[:, 0].min(), frame[:, 0].max(), frame[:, 1].min(),
                                               frame[:, 1].max()], rtol=1e-5, atol=1e-6)
    assert params[18] == 1


def test_depth_of_field_parameters_follow_cycles(bpy_kajiya):
    bpy = bpy_kajiya
    from addon.export import camera as cam_export
    scene = bscenes.empty(bpy)
    cam = bscenes.camera(bpy, scene, location=(0, -6, 1), lens=50.0)
    cam.data.dof.use_dof = True
    cam.data.dof.aperture_fstop = 2.0
    cam.data.dof.aperture_blades = 6
    target = bpy.data.objects.new("Target", None)
    scene.collection.objects.link(target)
    target.location = (0.5, 2.0, 1.0)
    cam.data.dof.focus_object = target
    bpy.context.view_layer.update()
    params = cam_export.export_camera(None, scene, cam, 16, 16, [])
    # Radius = lens / (2 f-stop) in metres; focus 8 m along the view axis.
    assert params[19] == pytest.approx(0.05 / 4.0)
    assert params[20] == pytest.approx(8.0, rel=1e-5)
    assert params[21] == 6


def test_instances_and_modifiers_are_exported_in_world_space(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import export
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    cube = bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    cube.modifiers.new("Subdivision", 'SUBSURF').levels = 1
    cube.location = (1.0, 2.0, 3.0)
    # The same cube instanced twice more through a collection instance.
    coll = bpy.data.collections.new("Instanced")
    coll.objects.link(cube)
    for offset in ((10, 0, 0), (-10, 0, 0)):
        inst = bpy.data.objects.new("Instance", None)
        inst.instance_type = 'COLLECTION'
        inst.instance_collection = coll
        inst.location = offset
        scene.collection.objects.link(inst)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    # Shared: the subdivided cube once, in object space, and its three placements.
    ex = export.export_scene(None, depsgraph, 16, 16)
    assert len(ex.triangles) == 0 and len(ex.meshes) == 1
    assert len(ex.meshes[0][1]) == 48
    assert ex.instance_transforms.shape == (3, 12)
    np.testing.assert_allclose(sorted(ex.instance_transforms[:, 3]), [-9.0, 1.0, 11.0], atol=1e-6)
    # Flattened: subdivided cube, 24 quads = 48 triangles, three times.
    ex = export.export_scene(None, depsgraph, 16, 16, instancing=False)
    assert not ex.meshes and ex.instance_mesh is None
    assert len(ex.triangles) == 3 * 48
    # The modifier applied (Catmull-Clark pulls the corners in from 0.5)...
    copy = ex.vertices[ex.triangles[:48].ravel()]
    half = copy[:, 0].max() - 1.0
    assert 0.3 < half < 0.49
    # ...and the copies moved by the instancers' offsets.
    xs = ex.vertices[:, 0]
    np.testing.assert_allclose([xs.min(), xs.max()], [1.0 - half - 10.0, 1.0 + half + 10.0], atol=1e-5)
    assert ex.normals is None  # flat faces: no normals exported


def test_render_tool_writes_a_linear_exr_and_reports_time(bpy_kajiya, cornell_blend, tmp_path):
    bpy = bpy_kajiya
    out = tmp_path / "k.exr"
    res = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "render.py"), cornell_blend,
                          "--engine", "KAJIYA", "--samples", "4", "--resolution", "24", "16",
                          "--max-bounces", "2", "--seed", "3", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    last = res.stdout.strip().splitlines()[-1]
    assert last.startswith("time_s=") and float(last.split("=")[1]) > 0
    img = read_exr(bpy, str(out))
    assert img.shape == (16, 24, 4)
    # Linear values: the light's pixels exceed 1, which a display-referred file cannot hold.
    assert img[..., :3].max() > 1.0


def test_area_light_spread_is_exported_and_zero_reported(bpy_kajiya):
    """A Spread under 180° goes to the row as its half angle (the default:
    none, and no warning); a spread of 0, a collimated beam, renders as
    0.1° and the user is told."""
    import math
    from addon.export.lights import export_lights, light_instance
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    light = bpy.data.lights.new("Panel", 'AREA')
    ob = bpy.data.objects.new("Panel", light)
    scene.collection.objects.link(ob)

    def lamps():
        return [light_instance(i) for i in bpy.context.evaluated_depsgraph_get().object_instances
                if i.object.type == 'LIGHT']
    warnings = []
    rows = export_lights(lamps(), warnings)
    assert len(rows) == 1 and warnings == [] and rows[0, 15] == 0.0
    light.spread = math.radians(30)
    warnings = []
    rows = export_lights(lamps(), warnings)
    assert len(rows) == 1 and warnings == []
    assert rows[0, 15] == 1.0 and abs(rows[0, 14] - math.radians(15)) < 1e-6
    light.spread = 0.0
    rows = export_lights(lamps(), warnings)
    assert len(rows) == 1 and len(warnings) == 1 and "spread 0.00°" in warnings[0]
    assert abs(rows[0, 14] - math.radians(0.05)) < 1e-7


def test_the_render_active_uv_map_is_read(bpy_kajiya):
    """Two UV maps: the one marked for rendering (Cycles' default UV) is
    exported, not the one selected for editing."""
    from addon import export
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    tex = bpy.data.images.new("T", 4, 4, float_buffer=True)
    mat = bpy.data.materials.new("Textured")
    nt = mat.node_tree
    node = nt.nodes.new("ShaderNodeTexImage")
    node.image = tex
    nt.links.new(node.outputs["Color"], nt.nodes["Principled BSDF"].inputs["Base Color"])
    ob = bscenes.plane(bpy, scene, "Plane", 2.0, 0.0, mat)
    edit, render = ob.data.uv_layers.new(name="Edit"), ob.data.uv_layers.new(name="Render")
    for d in render.uv:
        d.vector = (0.25, 0.75)
    for d in edit.uv:
        d.vector = (0.5, 0.5)
    ob.data.uv_layers.active = edit
    render.active_render = True
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8)
    assert ex.uvs is not None
    np.testing.assert_array_equal(np.asarray(ex.uvs).reshape(-1, 2), [[0.25, 0.75]] * (len(ex.uvs) * 3))


def test_a_warning_names_at_most_ten_objects(bpy_kajiya):
    """400 objects without a material are one readable report line: the
    first ten names, sorted, and how many more."""
    bpy = bpy_kajiya
    from addon import export
    scene = bscenes.empty(bpy)
    for i in range(12):
        bscenes.mesh(bpy, scene, f"Bare{i:02d}", [(i, 0, 0), (i + 0.5, 0, 0), (i, 0.5, 0)], [(0, 1, 2)])
    bscenes.camera(bpy, scene)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)
    line = [w for w in ex.warnings if "without a material" in w]
    assert line == ["Objects without a material, rendered as default grey: "
                    + ", ".join(f"Bare{i:02d}" for i in range(10)) + " and 2 more"], ex.warnings


def test_mesh_rows_read_in_bulk_equal_rnas_and_refuse_a_wrong_layout(bpy_kajiya):
    """The export reads loop triangles and normals from the array their RNA
    items point to; what it reads must be what foreach_get reads, and a
    layout its probes disagree with falls back to foreach_get (None)."""
    bpy = bpy_kajiya
    from addon.export import mesh as M
    scene = bscenes.empty(bpy)
    obj = bscenes.cube(bpy, scene)
    obj.modifiers.new("s", 'SUBSURF').levels = 2
    me = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    me.calc_loop_triangles()
    for coll, prop, n, dtype in ((me.loop_triangles, "loops", len(me.loop_triangles), np.int32),
                                 (me.vertex_normals, "vector", len(me.vertices), np.float32),
                                 (me.corner_normals, "vector", len(me.loops), np.float32)):
        raw = M._array_rows(coll, prop, n, 3, dtype)
        rna = np.empty(n * 3, dtype)
        coll.foreach_get(prop, rna)
        assert raw is not None and np.array_equal(raw, rna), prop
    # Normals read as int32: the rows' bits are not RNA's values.
    assert M._array_rows(me.vertex_normals, "vector", len(me.vertices), 3, np.int32) is None
    # Rows of 2: the items' addresses do not step by the row size.
    assert M._array_rows(me.loop_triangles, "loops", len(me.loop_triangles), 2, np.int32) is None
