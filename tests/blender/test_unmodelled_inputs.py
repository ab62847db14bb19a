"""What a material or world holds that Kajiya does not render yet is named
in one warning, not dropped silently: a bump or normal map into a shader's
Normal input, the Material Output's Volume and Displacement, the World
Output's Volume."""

import bscenes


def export_warnings(bpy):
    from addon import export
    return export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings


def scene_with(bpy, link=None):
    """A plane of a Principled material and what link(node_tree, bsdf,
    output) adds to it."""
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)
    mat = bpy.data.materials.new("Asset")
    nt = mat.node_tree
    if link is not None:
        link(nt, nt.nodes["Principled BSDF"], nt.nodes["Material Output"])
    bscenes.plane(bpy, scene, "Plane", 2.0, 0.0, mat)
    return scene


def test_a_normal_map_is_named(bpy_kajiya):
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nt.links.new(nm.outputs["Normal"], bsdf.inputs["Normal"])
    scene_with(bpy, link)
    w = [m for m in export_warnings(bpy) if "Asset" in m]
    assert len(w) == 1 and "Normal input of Principled BSDF" in w[0], w


def test_a_bump_is_named(bpy_kajiya):
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        bump = nt.nodes.new("ShaderNodeBump")
        nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    scene_with(bpy, link)
    assert any("Normal input" in m for m in export_warnings(bpy))


def test_volume_and_displacement_outputs_are_named(bpy_kajiya):
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        vol = nt.nodes.new("ShaderNodeVolumePrincipled")
        nt.links.new(vol.outputs[0], out.inputs["Volume"])
        disp = nt.nodes.new("ShaderNodeDisplacement")
        nt.links.new(disp.outputs[0], out.inputs["Displacement"])
    scene_with(bpy, link)
    w = [m for m in export_warnings(bpy) if "Asset" in m]
    assert len(w) == 1 and "the Volume output" in w[0] and "the Displacement output" in w[0], w


def test_world_fog_is_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    nt = scene.world.node_tree
    vol = nt.nodes.new("ShaderNodeVolumeScatter")
    nt.links.new(vol.outputs[0], nt.nodes["World Output"].inputs["Volume"])
    assert any("World" in m and "Volume output" in m for m in export_warnings(bpy))


def test_a_plain_material_warns_nothing(bpy_kajiya):
    bpy = bpy_kajiya
    scene_with(bpy)
    assert not [m for m in export_warnings(bpy) if "Asset" in m or "'Plane'" in m]


# ---- objects and lights, named until each is modelled ----

def test_shadow_catcher_light_linking_and_hair_are_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    plane = scene.objects["Plane"]
    plane.data.materials[0].node_tree.nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 1.0
    plane.is_shadow_catcher = True
    plane.light_linking.receiver_collection = scene.collection
    hair = plane.modifiers.new("Hair", 'PARTICLE_SYSTEM').particle_system
    hair.settings.type = 'HAIR'
    w = [m for m in export_warnings(bpy) if "'Plane'" in m]
    assert len(w) == 1, w
    assert "shadow catcher" in w[0] and "light linking" in w[0] and "hair" in w[0], w


def test_volume_and_curves_objects_and_motion_blur_are_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    for kind, name in (('VOLUME', "Fog"), ('CURVES', "Fur")):
        data = bpy.data.volumes.new(name) if kind == 'VOLUME' else bpy.data.hair_curves.new(name)
        scene.collection.objects.link(bpy.data.objects.new(name, data))
    scene.render.use_motion_blur = True
    w = export_warnings(bpy)
    assert any("'Fog'" in m and "Volume object" in m for m in w), w
    assert any("'Fur'" in m and "Curves hair" in m for m in w), w
    assert any("Motion blur" in m for m in w), w


def test_a_light_portal_is_skipped_and_named(bpy_kajiya):
    """A portal guides Cycles' sampling of the world and emits nothing."""
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    light = bpy.data.lights.new("Window", 'AREA')
    light.cycles.is_portal = True
    scene.collection.objects.link(bpy.data.objects.new("Window", light))
    from addon import export
    ex = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8)
    assert len(ex.lights) == 0
    assert any("'Window'" in m and "portal" in m for m in ex.warnings), ex.warnings


def test_a_linked_light_is_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    light = bpy.data.objects.new("Key", bpy.data.lights.new("Key", 'POINT'))
    scene.collection.objects.link(light)
    light.light_linking.receiver_collection = scene.collection
    assert any("'Key'" in m and "light linking" in m for m in export_warnings(bpy))


def test_principled_alpha_is_named(bpy_kajiya):
    """A leaf card's alpha cut-out, linked or a value below 1."""
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        bsdf.inputs["Alpha"].default_value = 0.5
    scene_with(bpy, link)
    assert any("Principled alpha" in m for m in export_warnings(bpy))

    def link_image(nt, bsdf, out):
        tex = nt.nodes.new("ShaderNodeTexImage")
        nt.links.new(tex.outputs["Alpha"], bsdf.inputs["Alpha"])
    scene_with(bpy, link_image)
    assert any("Principled alpha" in m for m in export_warnings(bpy))


def test_light_linking_on_an_object_that_emits_nothing_is_not_named(bpy_kajiya):
    """Cycles reads an object's light linking only where it emits."""
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    scene.objects["Plane"].light_linking.receiver_collection = scene.collection
    assert not [m for m in export_warnings(bpy) if "light linking" in m]


def test_view_layer_passes_and_filters_not_applied_are_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    vl = scene.view_layers[0]
    vl.use_pass_vector = vl.use_pass_shadow = vl.use_pass_object_index = vl.use_pass_cryptomatte_object = True
    vl.use_sky = False
    w = export_warnings(bpy)
    assert any("Vector" in m and "Shadow" in m for m in w), w
    assert not any("Object Index" in m or "Cryptomatte" in m for m in w), w
    assert not any("Mist" in m for m in w), w
    assert any("Filter off for Environment" in m for m in w), w


def test_light_nodes_and_new_principled_inputs_are_named(bpy_kajiya):
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        bsdf.inputs["Thin Film Thickness"].default_value = 300.0
        bsdf.inputs["Diffuse Roughness"].default_value = 0.5
    scene = scene_with(bpy, link)
    light = bpy.data.lights.new("Noded", 'POINT')
    light.use_nodes = True
    scene.collection.objects.link(bpy.data.objects.new("Noded", light))
    w = export_warnings(bpy)
    assert any("'Noded'" in m and "node tree" in m for m in w), w
    assert any("thin film" in m and "diffuse roughness" in m for m in w), w
