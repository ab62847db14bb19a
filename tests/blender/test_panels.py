"""Kajiya's Properties editor against Cycles': the panels either engine
draws, enumerated from bpy.types.Panel, differ by ui.LEFT_OUT alone."""

import pytest

import bscenes


def _path(bpy, panel):
    """(tab, "Parent/Child" labels) of a panel: what the user sees."""
    labels = [panel.bl_label]
    while getattr(panel, "bl_parent_id", ""):
        panel = getattr(bpy.types, panel.bl_parent_id)
        labels.insert(0, panel.bl_label)
    return panel.bl_context, "/".join(labels)


def _engine_panels(bpy, engine):
    return [p for p in bpy.types.Panel.__subclasses__()
            if getattr(p, "bl_space_type", "") == 'PROPERTIES' and getattr(p, "bl_region_type", "") == 'WINDOW'
            and engine in getattr(p, "COMPAT_ENGINES", ())]


def _drawn(bpy, engine, scene, **members):
    """The panels whose poll passes for `engine` in a Properties editor
    showing `members` (Blender's own poll functions, in a real context)."""
    scene.render.engine = engine
    out = []
    with bpy.context.temp_override(scene=scene, **members):
        for p in _engine_panels(bpy, engine):
            try:
                ok = p.poll(bpy.context) if hasattr(p, "poll") else True
            except AttributeError:  # a context member of another data kind: not drawn here
                ok = False
            if ok:
                out.append(p)
    return out


def test_the_panels_differ_from_cycles_by_the_left_out_list(bpy_kajiya):
    bpy = bpy_kajiya
    from addon import ui
    kajiya = {_path(bpy, p) for p in _engine_panels(bpy, "KAJIYA")}
    cycles = {_path(bpy, p) for p in _engine_panels(bpy, "CYCLES")}
    assert sorted(cycles - kajiya) == sorted(ui.LEFT_OUT)
    assert kajiya - cycles == {("world", "Cubemap")}  # the thesis's six-image environment
    for name in ui.EXCLUDED_PANELS:
        panel = getattr(bpy.types, name, None)
        assert panel is None or "KAJIYA" not in getattr(panel, "COMPAT_ENGINES", ()), name


def test_panels_the_issue_found_missing_are_there(bpy_kajiya):
    bpy = bpy_kajiya
    names = {p.__name__ for p in _engine_panels(bpy, "KAJIYA")}
    assert {"RENDER_PT_frame_range", "RENDER_PT_output", "RENDER_PT_stamp", "RENDER_PT_post_processing",
            "DATA_PT_vertex_groups", "DATA_PT_shape_keys", "DATA_PT_mesh_attributes", "DATA_PT_uv_texture",
            "DATA_PT_customdata", "OBJECT_PT_custom_props", "DATA_PT_custom_props_mesh",
            "PHYSICS_PT_add", "PARTICLE_PT_context_particles", "DATA_PT_camera_dof",
            "DATA_PT_camera_dof_aperture"} <= names


def test_kajiyas_own_panels_are_ordered_as_cycles(bpy_kajiya):
    bpy = bpy_kajiya
    import cycles.ui
    from addon import ui
    cycles_order = [_path(bpy, p) for p in cycles.ui.classes
                    if issubclass(p, bpy.types.Panel) and getattr(p, "bl_region_type", "") == "WINDOW"]
    ours = [_path(bpy, p) for p in ui.classes if _path(bpy, p) in cycles_order]
    assert len(ours) == len(ui.classes) - 1  # all but the Cubemap have a Cycles counterpart
    assert ours == sorted(ours, key=cycles_order.index)


@pytest.mark.parametrize("kind", ["SPOT", "AREA", "SUN", "camera", "mesh"])
def test_each_data_kind_draws_as_with_cycles(bpy_kajiya, kind):
    """One Light panel with one type selector (not two), the spot's shape, the
    camera's depth of field, the mesh's vertex groups: what Cycles draws for
    the object, less LEFT_OUT, with no panel twice."""
    bpy = bpy_kajiya
    from addon import ui
    scene = bscenes.empty(bpy)
    if kind == "camera":
        data = bpy.data.cameras.new("C")
        members = {"camera": data}
    elif kind == "mesh":
        data = bpy.data.meshes.new("M")
        members = {"mesh": data}
    else:
        data = bpy.data.lights.new("L", kind)
        members = {"light": data}
    ob = bpy.data.objects.new("O", data)
    scene.collection.objects.link(ob)
    members.update(object=ob, world=scene.world)
    try:
        drawn = {}
        for engine in ("KAJIYA", "CYCLES"):
            panels = [p for p in _drawn(bpy, engine, scene, **members)
                      if _path(bpy, p)[0] == "data"]
            keys = [_path(bpy, p) for p in panels]
            assert len(keys) == len(set(keys)) or engine == "CYCLES", sorted(keys)
            drawn[engine] = set(keys)
        assert drawn["CYCLES"] - drawn["KAJIYA"] <= set(ui.LEFT_OUT) | set(ui.LEFT_OUT_WHEN)
        assert drawn["KAJIYA"] - drawn["CYCLES"] == set()
        if kind in ("SPOT", "AREA", "SUN"):
            assert ("data", "Light") in drawn["KAJIYA"]
        if kind == "SPOT":
            assert any(path.startswith("Light/") and path.endswith("Shape") for _, path in drawn["KAJIYA"])
        if kind == "camera":
            assert ("data", "Depth of Field") in drawn["KAJIYA"]
        if kind == "mesh":
            assert {("data", "Vertex Groups"), ("data", "Shape Keys"), ("data", "Attributes"),
                    ("data", "Custom Properties")} <= drawn["KAJIYA"]
    finally:
        scene.render.engine = "KAJIYA"
        bpy.data.objects.remove(ob)
