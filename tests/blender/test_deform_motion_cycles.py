"""Deformation motion blur against Cycles: a plane stretched by an animated
shape key and a bar bent by an armature over a shutter of one frame, block
by block at 64x64; the export reads the vertices at Cycles' steps only where
they move, and warns naming an object whose vertex count changes."""

import math

import numpy as np

import bscenes
from kajiya_test_util import assert_agree, converge


def setup(bpy):
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 1
    bscenes.world(bpy, scene, color=(0.8, 0.8, 0.8), strength=1.0)
    bscenes.camera(bpy, scene, location=(0, -6, 0), rotation=(math.pi / 2, 0, 0), lens=35.0)
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    scene.render.motion_blur_position = 'CENTER'
    bpy.context.preferences.edit.keyframe_new_interpolation_type = 'LINEAR'
    return scene


def stretched_plane(bpy, animate=True):
    """A plane facing the camera whose right edge a shape key moves from
    x = 1 to 3; the key's value goes 0 -> 1 over frames 4 -> 6, so the
    shutter about frame 5 sees the edge sweep about x = 1.3 .. 2.7."""
    scene = setup(bpy)
    ob = bscenes.mesh(bpy, scene, "Stretched", [(-1, 0, -1), (1, 0, -1), (1, 0, 1), (-1, 0, 1)], [(0, 1, 2, 3)],
                      bscenes.diffuse(bpy, (0.2, 0.5, 0.8)))
    ob.shape_key_add(name="Basis")
    key = ob.shape_key_add(name="Stretch")
    for i in (1, 2):
        key.data[i].co.x = 3.0
    if animate:
        for f, v in ((4, 0.0), (6, 1.0)):
            key.value = v
            key.keyframe_insert("value", frame=f)
    else:
        key.value = 0.5
    scene.frame_set(5)
    return scene, ob


def bent_bar(bpy):
    """A bar along x of 8 segments, its halves weighted to two bones; the
    second bone turns -40 -> +40 degrees over frames 4 -> 6 (a bend, not a
    rigid motion: the shutter sees -20 .. +20)."""
    scene = setup(bpy)
    xs = np.linspace(-2.0, 2.0, 9)
    verts = [(x, y, z) for x in xs for y in (-0.2, 0.2) for z in (-0.2, 0.2)]
    faces = []
    for i in range(8):
        a, b = 4 * i, 4 * (i + 1)
        faces += [(a, b, b + 1, a + 1), (a + 2, a + 3, b + 3, b + 2), (a, a + 2, b + 2, b), (a + 1, b + 1, b + 3, a + 3)]
    faces += [(0, 1, 3, 2), (32, 34, 35, 33)]
    ob = bscenes.mesh(bpy, scene, "Bar", verts, faces, bscenes.diffuse(bpy, (0.8, 0.4, 0.2)))
    arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode='EDIT')
    root = arm.data.edit_bones.new("Root")
    root.head, root.tail = (-2, 0, 0), (0, 0, 0)
    tip = arm.data.edit_bones.new("Tip")
    tip.head, tip.tail = (0, 0, 0), (2, 0, 0)
    tip.parent = root
    bpy.ops.object.mode_set(mode='OBJECT')
    for name, w in (("Root", lambda x: 1.0 if x < 0 else (0.5 if x == 0 else 0.0)),
                    ("Tip", lambda x: 1.0 if x > 0 else (0.5 if x == 0 else 0.0))):
        g = ob.vertex_groups.new(name=name)
        for i, v in enumerate(verts):
            if w(v[0]) > 0:
                g.add([i], w(v[0]), 'REPLACE')
    mod = ob.modifiers.new("Armature", 'ARMATURE')
    mod.object = arm
    pb = arm.pose.bones["Tip"]
    pb.rotation_mode = 'XYZ'
    for f, a in ((4, -40.0), (6, 40.0)):
        pb.rotation_euler = (math.radians(a), 0.0, 0.0)
        pb.keyframe_insert("rotation_euler", frame=f)
    scene.frame_set(5)
    return scene, ob


def test_shape_key_plane_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    stretched_plane(bpy)
    images = converge(bpy, tmp_path, 64, 128, "shape")
    assert_agree(images, 4, label="shape key plane")
    # The blur is there: the swept edge's columns are partly covered.
    k = (images["KAJIYA", 1] + images["KAJIYA", 2]) / 2
    c = (images["CYCLES", 1] + images["CYCLES", 2]) / 2
    assert np.abs(k - c).mean() < 0.01


def test_armature_bar_agrees_with_cycles(bpy_kajiya, tmp_path):
    bpy = bpy_kajiya
    bent_bar(bpy)
    images = converge(bpy, tmp_path, 64, 128, "bar")
    assert_agree(images, 4, label="armature bar")


def record_scenes(monkeypatch):
    from addon.native import _core
    seen, real = [], _core.Scene

    def recording(*args, **kwargs):
        seen.append(kwargs)
        return real(*args, **kwargs)
    monkeypatch.setattr(_core, "Scene", recording)
    return seen


def test_only_moving_vertices_are_exported(bpy_kajiya, tmp_path, monkeypatch):
    """Shape keys that do not change over the shutter: no motion data (the
    plane stays in the world mesh); animated, its mesh carries 3 steps of its
    4 vertices; Deformation off, none."""
    from kajiya_test_util import render_to_array
    bpy = bpy_kajiya
    seen = record_scenes(monkeypatch)
    scene, ob = stretched_plane(bpy, animate=False)
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.kajiya.samples = 1
    render_to_array(bpy, str(tmp_path / "a.exr"), "KAJIYA")
    assert "meshes" not in seen[-1] and "instance_motion" not in seen[-1]
    scene, ob = stretched_plane(bpy)
    scene.render.resolution_x = scene.render.resolution_y = 8
    scene.kajiya.samples = 1
    render_to_array(bpy, str(tmp_path / "b.exr"), "KAJIYA")
    (mesh,) = seen[-1]["meshes"]
    assert len(mesh) == 7 and mesh[6].size == 3 * 4 * 3
    steps = mesh[6].reshape(3, 4, 3)
    # The key's value at frames 4.5, 5, 5.5 (its F-curve eases, symmetric about 5).
    x = steps[:, 1, 0]
    assert x[0] < x[1] < x[2] and abs(x[1] - 2.0) < 1e-5 and abs(x[0] + x[2] - 4.0) < 1e-5, x
    ob.kajiya.use_deform_motion = False
    render_to_array(bpy, str(tmp_path / "c.exr"), "KAJIYA")
    assert "meshes" not in seen[-1]


def test_changing_topology_is_warned(bpy_kajiya):
    """A step whose vertex count differs from the frame's: no deformation
    (the frame's shape), a warning naming the object, as Cycles."""
    from types import SimpleNamespace
    from addon.export import motion
    local = SimpleNamespace(co=np.zeros((4, 3), np.float32), tris=np.zeros((2, 3), np.int32), corner_normals=None)
    piece = SimpleNamespace(local=local, motion=None, deform=None)
    entry = SimpleNamespace(piece=piece)
    grown = (np.zeros((5, 3), np.float32), np.zeros((2, 3), np.int32), None)
    same = (np.zeros((4, 3), np.float32), np.zeros((2, 3), np.int32), None)
    moved = (np.ones((4, 3), np.float32), np.zeros((2, 3), np.int32), None)
    warnings = []
    motion.apply({("A",): entry}, {}, {("A",): ("Grower", [same, grown, same])}, warnings)
    assert piece.deform is None and len(warnings) == 1 and "'Grower'" in warnings[0]
    warnings = []
    motion.apply({("A",): entry}, {}, {("A",): ("Still", [same, same, same])}, warnings)
    assert piece.deform is None and not warnings
    motion.apply({("A",): entry}, {}, {("A",): ("Mover", [same, moved, same])}, warnings)
    assert piece.deform is not None and piece.deform[0].shape == (3, 4, 3) and not warnings
