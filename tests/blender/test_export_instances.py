"""Instancing through Blender: collection instances and geometry-nodes
instances export one copy of each shared mesh plus its transforms, and the
core renders them as it renders the same instances flattened into world
space (same seed: the same image but for float rounding)."""

import math

import numpy as np

import bscenes

RES, SPP = 24, 8


def render_exported(ex, seed=3, max_bounces=2):
    """Renders an ExportedScene in the core, one tile."""
    from addon import _core
    args, kwargs = ex.core_args()
    scene = _core.Scene(*args, **kwargs, max_bounces=max_bounces, seed=seed)
    out = np.empty((ex.height, ex.width, 4), np.float32)
    scene.render_tile(0, 0, ex.width, ex.height, 0, SPP, out)
    return out, scene.stats()


def both(bpy):
    """The scene exported with instancing and flattened, rendered alike."""
    from addon import export
    depsgraph = bpy.context.evaluated_depsgraph_get()
    shared = export.export_scene(None, depsgraph, RES, RES)
    flat = export.export_scene(None, depsgraph, RES, RES, instancing=False)
    (a, sa), (b, sb) = render_exported(shared), render_exported(flat)
    return shared, flat, a, b, sa, sb


def assert_same_image(a, b):
    """Equal but where float rounding moved a hit across an edge or a
    roulette decision: a few pixels at most, and the mean to 0.2 %."""
    assert b[..., :3].mean() > 0.01
    differ = np.abs(a - b).max(axis=2) > 1e-3 * np.maximum(b.max(axis=2), 1e-2)
    assert differ.mean() < 0.03, f"{differ.sum()} of {differ.size} pixels differ"
    assert abs(a[..., :3].mean() / b[..., :3].mean() - 1) < 2e-3


def lit_stage(bpy):
    """Camera, a grey floor (one object: flattened), a sun-free area light
    from an emissive plane (one object: flattened) and a dim world."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    bscenes.camera(bpy, scene, location=(0, -9, 5), rotation=(math.radians(62), 0, 0), lens=35.0)
    bscenes.world(bpy, scene, color=(0.2, 0.2, 0.2))
    bscenes.plane(bpy, scene, "Floor", 20, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6), "Floor"))
    lamp = bscenes.plane(bpy, scene, "Lamp", 2, 5.0, bscenes.emission(bpy, 8.0))
    lamp.rotation_euler = (math.pi, 0, 0)  # facing down
    return scene


def smooth_sphere(bpy, name, material, location=(0, 0, 0)):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=0.5, location=location)
    ob = bpy.context.active_object
    ob.name = name
    ob.data.materials.append(material)
    bpy.ops.object.shade_smooth()
    return ob


def test_collection_instances_share_one_mesh_and_render_as_flattened(bpy_kajiya):
    """A smooth sphere (two materials) under non-uniform scale, instanced by
    five rotated, non-uniformly scaled empties (one mirrored): one mesh in the
    core, its normals by the inverse transpose, the image of the flattened
    export."""
    bpy = bpy_kajiya
    scene = lit_stage(bpy)
    coll = bpy.data.collections.new("Parts")
    scene.collection.children.link(coll)
    sphere = smooth_sphere(bpy, "Ball", bscenes.diffuse(bpy, (0.8, 0.3, 0.2), "Red"))
    sphere.data.materials.append(bscenes.diffuse(bpy, (0.2, 0.4, 0.8), "Blue"))
    for i, poly in enumerate(sphere.data.polygons):
        poly.material_index = i % 2
    for c in list(sphere.users_collection):
        c.objects.unlink(sphere)
    coll.objects.link(sphere)
    sphere.scale = (1.0, 0.6, 1.4)
    coll.hide_render = False
    bpy.context.view_layer.layer_collection.children["Parts"].exclude = True  # only its instances render
    for k in range(5):
        e = bpy.data.objects.new(f"Instancer{k}", None)
        e.instance_type = 'COLLECTION'
        e.instance_collection = coll
        e.location = (-3.0 + 1.5 * k, 0.3 * k, 1.0 + 0.1 * k)
        e.rotation_euler = (0.3 * k, 0.7 - 0.2 * k, 0.5 * k)
        e.scale = (1.0 + 0.2 * k, 1.0, 0.8 if k != 3 else -0.8)
        scene.collection.objects.link(e)
    shared, flat, a, b, sa, sb = both(bpy)
    assert len(shared.meshes) == 1 and len(shared.instance_mesh) == 5
    n_sphere = len(shared.meshes[0][1])
    assert n_sphere == 16 * 6 * 2 + 2 * 16
    assert shared.meshes[0][3] is not None  # smooth: corner normals, object space
    assert sorted(set(shared.meshes[0][2].tolist())) == [1, 2] or len(set(shared.meshes[0][2].tolist())) == 2
    # One copy in the core; the floor and the lamp stay flattened.
    assert sa["instances"] == 5 and sa["instanced_triangles"] == n_sphere
    assert sa["triangles"] == n_sphere + 4
    assert sb["triangles"] == 5 * n_sphere + 4 and sb["instances"] == 0 and sb["tlas_nodes"] == 0
    assert sa["emissive_triangles"] == sb["emissive_triangles"] == 2
    assert_same_image(a, b)


def ico_sphere(ng):
    node = ng.nodes.new('GeometryNodeMeshIcoSphere')
    node.inputs['Radius'].default_value = 0.5
    node.inputs['Subdivisions'].default_value = 2
    return node


def test_geometry_nodes_instance_on_points_share_one_mesh_and_render_as_flattened(bpy_kajiya):
    bpy = bpy_kajiya
    scene = lit_stage(bpy)
    pts = [(x, y, 1.0 + 0.2 * x) for x in (-3, -1.5, 0, 1.5, 3) for y in (-1, 1)]
    bscenes.instance_on_points(bpy, scene, pts, ico_sphere, bscenes.diffuse(bpy, (0.7, 0.7, 0.3), "Yellow"))
    shared, flat, a, b, sa, sb = both(bpy)
    assert len(shared.meshes) == 1 and len(shared.instance_mesh) == len(pts)
    assert len(shared.meshes[0][1]) == 80
    assert sa["instances"] == len(pts) and sa["triangles"] == 80 + 4
    assert sb["triangles"] == len(pts) * 80 + 4
    assert sa["bytes"] < sb["bytes"] / 3
    assert_same_image(a, b)


def test_different_geometry_nodes_meshes_are_told_apart(bpy_kajiya):
    """One geometry-nodes object instancing two geometries (Pick Instance
    over a sphere and a cone) on alternate points: both evaluated meshes
    are called "Mesh" and belong to one object, so only their evaluated data
    (session_uid) tells them apart."""
    bpy = bpy_kajiya
    scene = lit_stage(bpy)
    mat = bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "Grey")

    def sphere_or_cone(ng):
        cone = ng.nodes.new('GeometryNodeMeshCone')
        cone.inputs['Vertices'].default_value = 12
        join = ng.nodes.new('GeometryNodeGeometryToInstance')
        ng.links.new(ico_sphere(ng).outputs[0], join.inputs[0])
        ng.links.new(cone.outputs[0], join.inputs[0])
        return join
    ob = bscenes.instance_on_points(bpy, scene, [(x, 0, 1) for x in (-2, -1, 0, 1, 2)], sphere_or_cone, mat, smooth=False)
    ob.modifiers["GN"].node_group.nodes["Instance on Points"].inputs['Pick Instance'].default_value = True
    depsgraph = bpy.context.evaluated_depsgraph_get()
    names = {i.object.data.name for i in depsgraph.object_instances if i.is_instance}
    assert names == {"Mesh"}
    shared, flat, a, b, sa, sb = both(bpy)
    counts = sorted(len(m[1]) for m in shared.meshes)
    assert len(counts) == 2 and counts[1] == 80 and counts[0] != 80
    assert sorted(np.bincount(shared.instance_mesh).tolist()) == [2, 3]
    per_mesh = np.bincount(shared.instance_mesh)
    assert sb["triangles"] == sum(n * len(m[1]) for n, m in zip(per_mesh, shared.meshes)) + 4
    assert_same_image(a, b)


def test_particle_instances_share_the_instanced_object(bpy_kajiya):
    """Hair particles rendered as an object: its mesh once, one instance a
    particle (and one for the object itself)."""
    bpy = bpy_kajiya
    scene = lit_stage(bpy)
    emitter = bscenes.plane(bpy, scene, "Emitter", 4, 0.5, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "Ground"))
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, radius=0.3, location=(0, 3, 1))
    ball = bpy.context.active_object
    ball.data.materials.append(bscenes.diffuse(bpy, (0.2, 0.7, 0.3), "Green"))
    ball.scale = (1.0, 1.0, 2.0)
    settings = emitter.modifiers.new("Particles", 'PARTICLE_SYSTEM').particle_system.settings
    settings.type = 'HAIR'
    settings.count = 7
    settings.render_type = 'OBJECT'
    settings.instance_object = ball
    emitter.show_instancer_for_render = True
    shared, flat, a, b, sa, sb = both(bpy)
    assert len(shared.meshes) == 1 and len(shared.instance_mesh) == 8
    assert sa["instanced_triangles"] == 80 and sb["triangles"] == 8 * 80 + 4 + 2
    assert_same_image(a, b)


def test_emissive_instances_stay_flattened_as_light_sources(bpy_kajiya):
    """Instances of an emissive mesh are lights the shadow rays sample: they
    are exported in world space, each triangle a light, not shared."""
    bpy = bpy_kajiya
    scene = lit_stage(bpy)
    pts = [(-2, 0, 3), (0, 0, 3), (2, 0, 3)]

    def grid(ng):
        node = ng.nodes.new('GeometryNodeMeshGrid')
        node.inputs['Vertices X'].default_value = node.inputs['Vertices Y'].default_value = 2
        return node
    bscenes.instance_on_points(bpy, scene, pts, grid, bscenes.emission(bpy, 3.0, name="Glow"), rotation=(math.pi, 0, 0),
                       scale=(0.5, 0.5, 0.5), smooth=False)
    shared, flat, a, b, sa, sb = both(bpy)
    assert not shared.meshes and shared.instance_mesh is None
    assert sa["emissive_triangles"] == sb["emissive_triangles"] == 2 + 2 * len(pts)
    np.testing.assert_array_equal(a, b)


def test_a_scene_without_instancing_exports_as_before(bpy_kajiya):
    """No shared mesh: no meshes, no instances, no top level in the core,
    and the very arrays of the flattened export."""
    bpy = bpy_kajiya
    lit_stage(bpy)
    smooth_sphere(bpy, "Ball", bscenes.diffuse(bpy, (0.8, 0.3, 0.2), "Red"), location=(0, 0, 1))
    shared, flat, a, b, sa, sb = both(bpy)
    assert not shared.meshes and shared.instance_mesh is None and shared.instance_transforms is None
    assert "meshes" not in shared.core_args()[1]
    for field in ("vertices", "triangles", "tri_material", "normals"):
        np.testing.assert_array_equal(getattr(shared, field), getattr(flat, field))
    assert sa["instances"] == sa["tlas_nodes"] == sa["instance_meshes"] == 0
    np.testing.assert_array_equal(a, b)


def test_mirrored_object_keeps_its_front_face(bpy_kajiya):
    """A negative scale reverses the winding: the flattened export swaps two
    corners so each face's normal still points out of the mesh."""
    bpy = bpy_kajiya
    from addon import export
    scene = lit_stage(bpy)
    ob = bscenes.cube(bpy, scene, "Box", bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    ob.scale = (-1.0, 2.0, 1.0)
    ob.location = (0, 0, 2)
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
    v = ex.vertices[ex.triangles].astype(np.float64) + ex.origin  # the export is camera-relative
    centroid = v.mean(axis=1)
    box = np.abs(centroid - (0, 0, 2)).max(axis=1) > 0.45  # the cube's faces (not the floor or lamp)
    box &= np.abs(centroid[:, 2] - 2) < 1.5
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    assert box.sum() == 12
    assert np.all(np.einsum("ij,ij->i", n[box], centroid[box] - (0, 0, 2)) > 0)


def test_instances_hidden_from_some_rays_stay_flattened_with_their_flags(bpy_kajiya):
    """Ray visibility and holdouts are per world triangle in the core: an
    instancer hidden from the camera keeps its instances flattened (with the
    flags), the others still share one mesh, and the image is the flattened
    export's."""
    from addon.export.mesh import VIS_ALL, VIS_CAMERA
    bpy = bpy_kajiya
    scene = lit_stage(bpy)
    coll = bpy.data.collections.new("Parts")
    scene.collection.children.link(coll)
    ball = smooth_sphere(bpy, "Ball", bscenes.diffuse(bpy, (0.8, 0.3, 0.2), "Red"))
    for c in list(ball.users_collection):
        c.objects.unlink(ball)
    coll.objects.link(ball)
    bpy.context.view_layer.layer_collection.children["Parts"].exclude = True
    for k in range(3):
        e = bpy.data.objects.new(f"Instancer{k}", None)
        e.instance_type = 'COLLECTION'
        e.instance_collection = coll
        e.location = (-2.0 + 2.0 * k, 0.0, 1.0)
        scene.collection.objects.link(e)
        if k == 1:
            e.visible_camera = False
    shared, flat, a, b, sa, sb = both(bpy)
    n_ball = len(shared.meshes[0][1])
    assert len(shared.meshes) == 1 and len(shared.instance_mesh) == 2
    assert sa["triangles"] == 2 * n_ball + 4  # one shared copy, the hidden ball flattened, floor, lamp
    flags = shared.tri_flags
    assert flags is not None and (flags == VIS_ALL & ~VIS_CAMERA).sum() == n_ball
    assert_same_image(a, b)
