"""Small Blender scenes for the bpy tests, built from an empty file."""

import math


def empty(bpy, res=16, samples=4):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = 'KAJIYA'
    scene.render.resolution_x = scene.render.resolution_y = res
    scene.render.resolution_percentage = 100
    scene.kajiya.samples = samples
    scene.cycles.samples = samples
    scene.cycles.pixel_filter_type = 'BOX'
    scene.cycles.filter_width = 1.0
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.sample_clamp_indirect = 0.0
    scene.cycles.light_sampling_threshold = 0.0
    scene.cycles.blur_glossy = 0.0  # Filter Glossy blurs caustics: biased
    return scene


def camera(bpy, scene, location=(0, -6, 1), rotation=(math.pi / 2, 0, 0), lens=50.0):
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = location, rotation
    cam.data.lens = lens
    scene.camera = cam
    return cam


def top_ortho_camera(bpy, scene, scale):
    """An orthographic camera at z = 5 looking down, scale wide."""
    cam = camera(bpy, scene, location=(0.0, 0.0, 5.0), rotation=(0.0, 0.0, 0.0))
    cam.data.type, cam.data.ortho_scale = 'ORTHO', scale
    return cam


def quad_uvs(ob):
    """A quad's UV map "UVMap" spanning [0, 1]^2 over its four corners."""
    uv = ob.data.uv_layers.new(name="UVMap")
    for k, (u, v) in enumerate(((0, 0), (1, 0), (1, 1), (0, 1))):
        uv.data[k].uv = (u, v)
    return uv


def world(bpy, scene, color=(0.2, 0.3, 0.4), strength=1.0):
    w = bpy.data.worlds.new("World")
    scene.world = w
    bg = w.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (*color, 1.0)
    bg.inputs["Strength"].default_value = strength
    return w


def mesh(bpy, scene, name, verts, faces, material=None):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    me.update()
    ob = bpy.data.objects.new(name, me)
    scene.collection.objects.link(ob)
    if material is not None:
        me.materials.append(material)
    return ob


def node_material(bpy, build, name="M"):
    """A material whose Surface is the shader node build(node_tree) returns."""
    mat = bpy.data.materials.new(name)
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(build(nt).outputs[0], out.inputs["Surface"])
    return mat


def shader(kind, **inputs):
    """A build function for node_material: one shader node with these inputs."""
    def build(nt):
        node = nt.nodes.new(kind)
        for name, value in inputs.items():
            node.inputs[name.replace("_", " ")].default_value = value
        return node
    return build


def diffuse(bpy, color, name="Diffuse"):
    return node_material(bpy, shader("ShaderNodeBsdfDiffuse", Color=(*color, 1.0)), name)


def emission(bpy, strength, color=(1, 1, 1), name="Emission"):
    return node_material(bpy, shader("ShaderNodeEmission", Color=(*color, 1.0), Strength=strength), name)


def plane(bpy, scene, name, size, z, material=None):
    s = size / 2
    return mesh(bpy, scene, name, [(-s, -s, z), (s, -s, z), (s, s, z), (-s, s, z)], [(0, 1, 2, 3)], material)


def cube(bpy, scene, name="Cube", material=None, size=1.0):
    s = size / 2
    v = [(x, y, z) for x in (-s, s) for y in (-s, s) for z in (-s, s)]
    f = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return mesh(bpy, scene, name, v, f, material)


def cornell(bpy, blend, res, samples, seed=0):
    """Opens the thesis's Cornell box (.blend from scenes/cornell_box.py) for Kajiya."""
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    scene.render.engine = 'KAJIYA'
    scene.render.resolution_x = scene.render.resolution_y = res
    scene.kajiya.samples = samples
    scene.kajiya.seed = seed
    return scene


def transparent_scene(bpy, samples):
    scene = empty(bpy, res=16, samples=samples)
    camera(bpy, scene, location=(0, -6, 0.3), lens=50.0)
    world(bpy, scene, color=(0.5, 0.6, 0.7))
    ob = cube(bpy, scene, material=diffuse(bpy, (0.7, 0.7, 0.7)), size=1.4)
    ob.rotation_euler = (0.3, 0.2, 0.5)
    return scene, ob


def instance_on_points(bpy, scene, points, instance_node, material, rotation=(0.4, 0.2, 0.9),
                       scale=(1.0, 0.5, 1.6), smooth=True):
    """A mesh object of points whose geometry nodes instance instance_node's
    mesh on each point, rotated and non-uniformly scaled; material None keeps
    the mesh's own."""
    me = bpy.data.meshes.new("Points")
    me.from_pydata(points, [], [])
    ob = bpy.data.objects.new("Scatter", me)
    scene.collection.objects.link(ob)
    ng = bpy.data.node_groups.new("Scatter", 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    gi, go = ng.nodes.new('NodeGroupInput'), ng.nodes.new('NodeGroupOutput')
    iop = ng.nodes.new('GeometryNodeInstanceOnPoints')
    src = instance_node(ng)
    geo = src.outputs[0]
    if smooth:
        sm = ng.nodes.new('GeometryNodeSetShadeSmooth')
        ng.links.new(geo, sm.inputs['Geometry'])
        geo = sm.outputs[0]
    if material is not None:
        sm = ng.nodes.new('GeometryNodeSetMaterial')
        sm.inputs['Material'].default_value = material
        ng.links.new(geo, sm.inputs['Geometry'])
        geo = sm.outputs[0]
    ng.links.new(gi.outputs[0], iop.inputs['Points'])
    ng.links.new(geo, iop.inputs['Instance'])
    iop.inputs['Rotation'].default_value = rotation
    iop.inputs['Scale'].default_value = scale
    ng.links.new(iop.outputs[0], go.inputs[0])
    ob.modifiers.new("GN", 'NODES').node_group = ng
    return ob


def ball_stage(bpy, res, spp, seed, bounces):
    """The material-ball stage the Cycles comparisons of BSDFs share: As
    Cycles models, both engines seeded, caustics on and no clamp in Cycles,
    a grey world, a grey floor at z = -1, a square lamp above and a camera
    looking at the origin from -y."""
    scene = empty(bpy, res=res, samples=spp)
    scene.kajiya.glossy_model = 'CYCLES'
    scene.kajiya.seed = scene.cycles.seed = seed
    scene.kajiya.max_bounces = scene.cycles.max_bounces = bounces
    scene.cycles.caustics_reflective = scene.cycles.caustics_refractive = True
    scene.cycles.sample_clamp_direct = 0.0
    world(bpy, scene, color=(0.3, 0.35, 0.4), strength=1.0)
    camera(bpy, scene, location=(0, -4.5, 1.2), rotation=(math.radians(76), 0, 0), lens=50.0)
    plane(bpy, scene, "Floor", 20.0, -1.0, diffuse(bpy, (0.5, 0.5, 0.5), "Floor"))
    mesh(bpy, scene, "Lamp", [(-1, -1, 3), (-1, 1, 3), (1, 1, 3), (1, -1, 3)], [(0, 1, 2, 3)], emission(bpy, 4.0))
    return scene
