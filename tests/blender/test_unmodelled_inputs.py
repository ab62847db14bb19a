"""What a material or world holds that Kajiya does not render yet is named
in one warning, not dropped silently: a normal into a Principled's Coat
Normal, an anisotropy varying over a volume, a Vector
Displacement or true displacement, a world volume's blackbody."""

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


def test_a_normal_map_and_a_bump_are_not_named(bpy_kajiya):
    """Normal Map and Bump are modelled (tests/blender/test_normal_maps.py):
    no material warning; the plane without a UV map is named for its
    missing tangents."""
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        nm = nt.nodes.new("ShaderNodeNormalMap")
        bump = nt.nodes.new("ShaderNodeBump")
        nt.links.new(nm.outputs["Normal"], bump.inputs["Normal"])
        nt.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    scene_with(bpy, link)
    w = export_warnings(bpy)
    assert not [m for m in w if "Asset" in m], w
    assert any("tangent-space Normal Map is not read" in m and "Plane (no UV map" in m for m in w), w


def test_a_coat_normal_is_not_named(bpy_kajiya):
    """The coat's own normal is modelled (tests/blender/test_closure_inputs_cycles.py)."""
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        bsdf.inputs["Coat Weight"].default_value = 1.0
        nm = nt.nodes.new("ShaderNodeNormalMap")
        nm.space = 'OBJECT'
        nt.links.new(nm.outputs["Normal"], bsdf.inputs["Coat Normal"])
    scene = scene_with(bpy, link)
    scene.kajiya.glossy_model = 'CYCLES'
    w = [m for m in export_warnings(bpy) if "Asset" in m]
    assert w == [], w


def test_volume_true_and_vector_displacement_are_named(bpy_kajiya):
    """A volume's varying phase parameter (a texture into a Fournier-Forand
    Volume Scatter's Backscatter; a varying density or anisotropy is
    modelled, test_volumes_cycles.py, test_volumes_varying_cycles.py), a
    Vector Displacement and a Displacement method other than Bump Only (the
    Displacement itself is rendered as bump)."""
    bpy = bpy_kajiya

    def link(nt, bsdf, out):
        vol = nt.nodes.new("ShaderNodeVolumeScatter")
        vol.phase = 'FOURNIER_FORAND'
        nt.links.new(vol.outputs[0], out.inputs["Volume"])
        noise = nt.nodes.new("ShaderNodeTexNoise")
        nt.links.new(noise.outputs[0], vol.inputs["Backscatter"])
        disp = nt.nodes.new("ShaderNodeVectorDisplacement")
        nt.links.new(disp.outputs[0], out.inputs["Displacement"])
    scene = scene_with(bpy, link)
    w = [m for m in export_warnings(bpy) if "Asset" in m]
    assert len(w) == 1 and "Backscatter varies over the volume" in w[0] and "Vector Displacement" in w[0], w
    assert "true displacement" not in w[0]
    bpy.data.materials["Asset"].displacement_method = 'DISPLACEMENT'
    w = [m for m in export_warnings(bpy) if "Asset" in m]
    assert len(w) == 1 and "true displacement" in w[0] and "Backscatter varies" in w[0], w
    del scene


def test_world_fog_is_rendered_but_its_blackbody_is_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    nt = scene.world.node_tree
    vol = nt.nodes.new("ShaderNodeVolumeScatter")
    nt.links.new(vol.outputs[0], nt.nodes["World Output"].inputs["Volume"])
    assert not [m for m in export_warnings(bpy) if "World" in m]
    vol = nt.nodes.new("ShaderNodeVolumePrincipled")
    vol.inputs["Blackbody Intensity"].default_value = 1.0
    nt.links.new(vol.outputs[0], nt.nodes["World Output"].inputs["Volume"])
    assert any("World" in m and "Blackbody" in m for m in export_warnings(bpy))


def test_a_plain_material_warns_nothing(bpy_kajiya):
    bpy = bpy_kajiya
    scene_with(bpy)
    assert not [m for m in export_warnings(bpy) if "Asset" in m or "'Plane'" in m]


# ---- objects and lights, named until each is modelled ----

def test_hair_emitter_is_not_named_nor_the_ribbon_shape(bpy_kajiya):
    """Light linking on the emitter, the shadow catcher, particle hair and
    Cycles' Ribbons shape are modelled (test_light_linking_cycles.py,
    test_shadow_catcher.py, test_hair_cycles.py): not named (Ribbons was,
    rendered as 3D Curves, before the curve primitive); the hair of such an
    emitter is, as curves carry none of its emission, catcher or links."""
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    plane = scene.objects["Plane"]
    plane.data.materials[0].node_tree.nodes["Principled BSDF"].inputs["Emission Strength"].default_value = 1.0
    plane.is_shadow_catcher = True
    plane.light_linking.receiver_collection = scene.collection
    hair = plane.modifiers.new("Hair", 'PARTICLE_SYSTEM').particle_system
    hair.settings.type = 'HAIR'
    scene.cycles_curves.shape = 'RIBBONS'
    every = export_warnings(bpy)
    w = [m for m in every if "'Plane'" in m]
    assert not [m for m in w if "shadow catcher" in m or "light linking" in m], w
    assert not any("Ribbons" in m for m in every), every
    assert [m for m in w if m.startswith("Hair of emissive")], w
    scene.cycles_curves.shape = 'THICK'
    assert not any("Ribbons" in m for m in export_warnings(bpy))


def test_volume_and_curves_objects_are_named(bpy_kajiya):
    bpy = bpy_kajiya
    scene = scene_with(bpy)
    for kind, name in (('VOLUME', "Fog"), ('CURVES', "Fur")):
        data = bpy.data.volumes.new(name) if kind == 'VOLUME' else bpy.data.hair_curves.new(name)
        scene.collection.objects.link(bpy.data.objects.new(name, data))
    w = export_warnings(bpy)
    assert any("'Fog'" in m and "Volume object" in m for m in w), w
    assert any("Fur" in m and "without faces" in m for m in w), w  # no strands: named as an empty mesh


def test_principled_alpha_and_transparent_bsdf_are_not_named(bpy_kajiya):
    """Principled Alpha (a value, or an image's alpha) and the Transparent
    BSDF are modelled (test_transparency.py): no warning names them."""
    bpy = bpy_kajiya

    def value(nt, bsdf, out):
        bsdf.inputs["Alpha"].default_value = 0.5
    scene_with(bpy, value)
    assert not [m for m in export_warnings(bpy) if "alpha" in m.lower()]

    def link_image(nt, bsdf, out):
        tex = nt.nodes.new("ShaderNodeTexImage")
        tex.image = bpy.data.images.new("Cut", 4, 4, alpha=True)
        nt.links.new(tex.outputs["Alpha"], bsdf.inputs["Alpha"])
    scene_with(bpy, link_image)
    assert not [m for m in export_warnings(bpy) if "alpha" in m.lower()]

    def transparent(nt, bsdf, out):
        mix = nt.nodes.new("ShaderNodeMixShader")
        clear = nt.nodes.new("ShaderNodeBsdfTransparent")
        nt.links.new(clear.outputs[0], mix.inputs[1])
        nt.links.new(bsdf.outputs[0], mix.inputs[2])
        nt.links.new(mix.outputs[0], out.inputs["Surface"])
    scene_with(bpy, transparent)
    assert not [m for m in export_warnings(bpy) if "Transparent" in m]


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
    vl.use_sky = vl.use_volumes = False  # Environment off is applied (test_view_layer_filter.py)
    w = export_warnings(bpy)
    assert any("Shadow" in m for m in w), w
    assert not any("Object Index" in m or "Cryptomatte" in m or "Vector" in m for m in w), w
    assert not any("Mist" in m for m in w), w
    assert any("Filter off for Volumes" in m for m in w) and not any("Environment" in m for m in w), w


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
