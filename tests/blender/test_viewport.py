"""The rendered viewport, material previews and animation re-export, in the
bpy module: everything but the GPU draw (no GL context headless) runs with a
real depsgraph. An edit must read only what it changed (export.counts),
navigation nothing, and the progressive image must end as the final render
of the same camera, exactly (a pixel's k-th sample is the same in any pass)."""

import gc
import threading
import weakref

import numpy as np
import pytest

import bscenes
from kajiya_test_util import read_exr, render_to_array

W, H = 24, 16


def _scene(bpy, samples=8):
    scene = bscenes.empty(bpy, samples=samples)
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.kajiya.preview_samples = samples
    bscenes.camera(bpy, scene, location=(0, -6, 1))
    bscenes.world(bpy, scene, color=(0.3, 0.3, 0.35))
    a = bscenes.cube(bpy, scene, "A", material=bscenes.diffuse(bpy, (0.8, 0.3, 0.2), "MA"))
    b = bscenes.cube(bpy, scene, "B", material=bscenes.diffuse(bpy, (0.2, 0.5, 0.8), "MB"))
    a.location, b.location = (-1.0, 0, 0.5), (1.0, 0, 0.5)
    bscenes.plane(bpy, scene, "Floor", 20, 0.0, bscenes.diffuse(bpy, (0.5, 0.5, 0.5), "MF"))
    light = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", 'POINT'))
    light.data.energy, light.data.shadow_soft_size = 300.0, 0.2
    light.location = (0, -2, 4)
    scene.collection.objects.link(light)
    return scene


def _camera_view(bpy, scene):
    """The viewport looking through the scene camera with the camera's frame
    filling the region (zoom 1, no offset)."""
    from addon.viewport import ViewCamera
    m = np.linalg.inv(np.array(scene.camera.matrix_world))
    return ViewCamera('CAMERA', tuple(m.ravel()), zoom=1.0, camera=scene.camera.name)


class _Updates:
    """Runs fn(depsgraph) in depsgraph_update_post, where depsgraph.updates
    holds the edit, as view_update sees it."""

    def __init__(self, bpy, fn):
        self.bpy, self.fn, self.calls = bpy, fn, 0

    def __enter__(self):
        self.bpy.app.handlers.depsgraph_update_post.append(self._handler)
        return self

    def _handler(self, scene, depsgraph):
        self.calls += 1
        self.fn(depsgraph)

    def __exit__(self, *exc):
        self.bpy.app.handlers.depsgraph_update_post.remove(self._handler)


@pytest.fixture
def counts():
    from addon.export.counts import COUNTS
    COUNTS.clear()
    return COUNTS


def _view_render(bpy, **kw):
    from addon.viewport import ViewportRender
    return ViewportRender(threads=2, **kw)


@pytest.mark.parametrize("transparent", [False, True])
def test_progressive_viewport_ends_as_the_final_render(bpy_kajiya, tmp_path, transparent):
    bpy = bpy_kajiya
    scene = _scene(bpy, samples=8)
    # A transparent film: the viewport keeps the film's alpha (the world a hole).
    scene.render.film_transparent = transparent
    final = render_to_array(bpy, str(tmp_path / "final.exr"))
    view = _view_render(bpy)
    # Every picture the session publishes (never written again: it swaps in
    # new arrays), however fast its thread runs ahead of this one; recorded
    # before it is shown, so the last is in the list once wait() returns
    # (nothing restarts this render, so none is refused).
    published, publish = [], view.session._publish

    def record(generation, image, samples, done):
        published.append((samples, image))
        return publish(generation, image, samples, done)
    view.session._publish = record
    try:
        view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), W, H)
        assert view.session.wait(samples=8, timeout=120)
        image, _, samples, done, error = view.session.state()
        assert error is None and done and samples == 8
        # Progressive: the sparse preview (0), then passes doubling the samples.
        assert [s for s, _ in published] == [0, 1, 2, 4, 8]
        assert image.shape == (H, W, 4)
        np.testing.assert_allclose(image, final, rtol=2e-6, atol=1e-7)
        assert (image[..., 3].min() == 0.0) == transparent and image[..., 3].max() == 1.0
        # One sample is a noisier, different image.
        assert not np.allclose(published[1][1], final, rtol=1e-3)
    finally:
        view.stop()


def test_redraws_are_asked_for_only_while_a_new_picture_waits(bpy_kajiya):
    """The main thread's timer (viewport._redraw_when_new; Blender runs it,
    the bpy module has no event loop, so it is called here as Blender would)
    keeps polling while the session has a picture not drawn yet or is still
    rendering, and unregisters once the last picture is drawn or the
    viewport stopped: no redraws for nothing, on the cores the render needs."""
    import weakref
    from addon.viewport import REDRAW_POLL, _redraw_when_new
    bpy = bpy_kajiya
    scene = _scene(bpy, samples=4)
    view = _view_render(bpy)
    ref = weakref.ref(view)
    try:
        view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), W, H)
        assert view.session.wait(samples=4, timeout=120)
        _, version, _, done, _ = view.session.state()
        assert done
        view.watching = True
        assert _redraw_when_new(ref) == REDRAW_POLL  # the last picture is not drawn yet
        assert view.watching
        view.texture_version = version  # what draw() records once it has drawn it
        assert _redraw_when_new(ref) is None and not view.watching
        view.watching = True
        view.texture_version = -1
        view.stop()
        assert _redraw_when_new(ref) is None  # stopped: nothing more to draw
    finally:
        view.stop()
    del view
    gc.collect()
    assert ref() is None and _redraw_when_new(ref) is None  # the timer never keeps it alive


def _same_export(a, b):
    """The same scene: arrays equal, each triangle's material row equal (a
    deleted object's material may keep its row, unused, in the cache)."""
    for name in ("vertices", "triangles", "lights", "world"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.materials[a.tri_material], b.materials[b.tri_material])


def test_an_edit_re_exports_only_what_it_changed(bpy_kajiya, counts):
    bpy = bpy_kajiya
    from addon import export
    scene = _scene(bpy, samples=2)
    view = _view_render(bpy)
    try:
        view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), W, H)
        assert counts["mesh", "A"] == counts["mesh", "Floor"] == 1
        edits = {
            "move A": (lambda: setattr(bpy.data.objects["A"], "location", (-1.2, 0.3, 0.6)),
                       {("instance", "A")}),
            "reshape B": (lambda: bpy.data.objects["B"].data.vertices[0].co.__setitem__(2, -0.9),
                          {("mesh", "B"), ("instance", "B")}),
            "recolour MA": (lambda: bpy.data.materials["MA"].node_tree.nodes["Diffuse BSDF"].inputs[0]
                            .__setattr__("default_value", (0.1, 0.9, 0.1, 1.0)),
                            {("material", "MA"), ("instance", "A")}),
            "light": (lambda: setattr(bpy.data.lights["Lamp"], "energy", 500.0), {("lights",)}),
            "world": (lambda: scene.world.node_tree.nodes["Background"].inputs[1]
                      .__setattr__("default_value", 2.0), {("world",)}),
        }
        for name, (edit, expected) in edits.items():
            counts.clear()
            before = view.session._generation
            with _Updates(bpy, lambda dg: view.update(dg, _camera_view(bpy, scene), W, H)) as up:
                edit()
                bpy.context.view_layer.update()
            assert up.calls >= 1, name
            assert set(counts) == expected, (name, dict(counts))
            assert view.session._generation > before, name
            _same_export(view.exported, export.export_scene(None, bpy.context.evaluated_depsgraph_get(), W, H))
        # Adding and deleting objects: only the new one is read.
        counts.clear()
        with _Updates(bpy, lambda dg: view.update(dg, _camera_view(bpy, scene), W, H)):
            bscenes.cube(bpy, scene, "C", size=0.5).location = (0, -1, 0.3)
            bpy.context.view_layer.update()
        assert {k for k in counts if k[0] == "mesh"} == {("mesh", "C")}
        with _Updates(bpy, lambda dg: view.update(dg, _camera_view(bpy, scene), W, H)):
            bpy.data.objects.remove(bpy.data.objects["B"])
            bpy.context.view_layer.update()
        _same_export(view.exported, export.export_scene(None, bpy.context.evaluated_depsgraph_get(), W, H))
    finally:
        view.stop()


def test_navigation_and_resizing_re_export_nothing_and_free_the_old_scene(bpy_kajiya, counts):
    bpy = bpy_kajiya
    from addon.native import _core
    from addon.viewport import ViewCamera
    scene = _scene(bpy, samples=4)
    scenes = []

    built = []

    class Tracked:
        """A core scene the test can see built and freed."""
        def __init__(self, *a, scene=None, **kw):
            if scene is None:
                built.append(1)
                scene = _core.Scene(*a, **kw)
            self.scene = scene
            scenes.append(weakref.ref(self))

        def render_tile(self, *a):
            return self.scene.render_tile(*a)

        def cancel(self):
            self.scene.cancel()

        def with_camera(self, *a):
            return Tracked(scene=self.scene.with_camera(*a))

    view = _view_render(bpy, scene_factory=Tracked)
    try:
        dg = bpy.context.evaluated_depsgraph_get()
        view.update(dg, _camera_view(bpy, scene), W, H)
        assert view.session.wait(timeout=120)
        first = view.session.image()
        counts.clear()
        m = np.linalg.inv(np.array(scene.camera.matrix_world))
        m[0, 3] += 0.5  # the view moved sideways
        assert view.navigate(dg, ViewCamera('PERSP', tuple(m.ravel()), lens=100.0), W, H)
        assert not view.navigate(dg, ViewCamera('PERSP', tuple(m.ravel()), lens=100.0), W, H)
        assert view.session.wait(timeout=120)
        moved = view.session.image()
        assert moved.shape == first.shape and not np.allclose(moved, first)
        assert view.navigate(dg, ViewCamera('PERSP', tuple(m.ravel()), lens=100.0), 2 * W, H + 3)
        assert view.session.wait(timeout=120)
        assert view.session.image().shape == (H + 3, 2 * W, 4)
        assert not counts  # nothing read from Blender again
        assert len(built) == 1  # and no core scene (BVH) built again: only derived
        gc.collect()
        # Only the base is kept (to derive the next view from); the views
        # rendered and done with are freed, the old size's buffers with them.
        assert len(scenes) == 3 and scenes[0]() is not None and scenes[1]() is None and scenes[2]() is None
    finally:
        view.stop()


def test_stop_joins_the_render_thread_mid_render(bpy_kajiya):
    bpy = bpy_kajiya
    scene = _scene(bpy, samples=1 << 20)
    view = _view_render(bpy)
    view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), W, H)
    assert view.session.wait(samples=1, timeout=120)
    assert not view.session.converged()
    view.stop()
    assert not view.session.alive
    assert not [t for t in threading.enumerate() if t.name.startswith("kajiya-view")]
    view.stop()  # twice is harmless


def test_view_cameras_are_the_cameras_cycles_makes_of_them(bpy_kajiya):
    """A perspective view of lens L is the 36 mm camera of lens L/2 (the
    viewport's zoom 2); an orthographic view at distance d, lens L, the
    orthographic camera of scale 2 d 36 / L, its origin moved back by half
    the clip end; the camera view at zoom 1 is the camera."""
    bpy = bpy_kajiya
    from addon.export import camera as camera_export
    from addon.viewport import ViewCamera, camera_zoom
    scene = _scene(bpy)
    cam = scene.camera
    dg = bpy.context.evaluated_depsgraph_get()
    view_matrix = tuple(np.linalg.inv(np.array(cam.matrix_world)).ravel())
    cam.data.lens, cam.data.sensor_width = 40.0, 36.0
    ref = camera_export.export_camera(None, scene, cam, W, H, [])
    persp = ViewCamera('PERSP', view_matrix, lens=80.0, clip_start=cam.data.clip_start,
                       clip_end=cam.data.clip_end).camera_row(dg, W, H, [])
    np.testing.assert_allclose(persp[:18], ref[:18], rtol=1e-5, atol=1e-6)
    cam.data.type, cam.data.ortho_scale = 'ORTHO', 2 * 7.0 * 36.0 / 50.0
    cam.data.clip_start, cam.data.clip_end = 0.0, 100.0
    ref = camera_export.export_camera(None, scene, cam, W, H, [])
    ortho = ViewCamera('ORTHO', view_matrix, lens=50.0, view_distance=7.0, clip_end=100.0).camera_row(dg, W, H, [])
    np.testing.assert_allclose(ortho[12:16], ref[12:16], rtol=1e-5)
    back = np.array(cam.matrix_world)[:3, 2] / np.linalg.norm(np.array(cam.matrix_world)[:3, 2])
    np.testing.assert_allclose(ortho[[3, 7, 11]], np.array(cam.matrix_world)[:3, 3] + 50.0 * back, rtol=1e-5)
    assert ortho[18] == camera_export.ORTHOGRAPHIC and tuple(ortho[16:18]) == (0.0, 100.0)
    through = _camera_view(bpy, scene).camera_row(bpy.context.evaluated_depsgraph_get(), W, H, [])
    np.testing.assert_allclose(through, ref, rtol=1e-6)
    # Blender's default camera view (zoom 0) shows the frame at half the region's size.
    assert camera_zoom(0.0) == pytest.approx(2.0)


def test_material_preview_renders_with_kajiya(bpy_kajiya, monkeypatch):
    """asset_generate_preview renders Blender's preview scene synchronously,
    headless too, with is_preview set."""
    bpy = bpy_kajiya
    from addon.engine import PREVIEW_SAMPLES, KajiyaRenderEngine
    calls = []
    original = KajiyaRenderEngine._render_tiles

    def spy(self, scene, core_scene, region, passes, settings):
        calls.append((self.is_preview, settings.samples, region[2]))
        return original(self, scene, core_scene, region, passes, settings)

    monkeypatch.setattr(KajiyaRenderEngine, "_render_tiles", spy)
    _scene(bpy)
    mat = bscenes.diffuse(bpy, (0.9, 0.05, 0.05), "Red")
    mat.asset_generate_preview()
    assert calls and all(c[0] and c[1] == PREVIEW_SAMPLES for c in calls)
    preview = mat.preview
    w, h = preview.image_size
    assert w > 0 and h > 0
    px = np.array(preview.image_pixels_float[:], np.float32).reshape(h, w, 4)
    centre = px[h // 3: 2 * h // 3, w // 3: 2 * w // 3]
    assert centre[..., 0].mean() > centre[..., 1].mean() + 0.2  # the red material


def test_animation_with_persistent_data_re_exports_only_what_moves(bpy_kajiya, tmp_path, monkeypatch, counts):
    bpy = bpy_kajiya
    from addon.engine import KajiyaRenderEngine
    from kajiya_test_util import set_exr_output
    scene = _scene(bpy, samples=4)
    a = bpy.data.objects["A"]
    a.location = (-1.0, 0, 0.5)
    a.keyframe_insert("location", frame=1)
    a.location = (-1.0, 0, 1.5)
    a.keyframe_insert("location", frame=3)
    scene.frame_start, scene.frame_end = 1, 3
    frames = []
    original = KajiyaRenderEngine._export

    def spy(self, depsgraph, width, height):
        counts.clear()
        out = original(self, depsgraph, width, height)
        frames.append((self.as_pointer(), dict(counts)))
        return out

    monkeypatch.setattr(KajiyaRenderEngine, "_export", spy)
    scene.render.use_persistent_data = True
    set_exr_output(scene, str(tmp_path / "anim_"))
    scene.render.use_file_extension = False
    scene.render.filepath = str(tmp_path / "anim_####")
    assert "FINISHED" in bpy.ops.render.render(animation=True)
    assert len(frames) == 3
    assert len({f[0] for f in frames}) == 1  # one engine kept for every frame
    assert frames[0][1]["mesh", "B"] == 1
    for _, read in frames[1:]:
        assert read == {("instance", "A"): 1}
    scene.render.use_persistent_data = False
    for f in (1, 2, 3):
        scene.frame_set(f)
        fresh = render_to_array(bpy, str(tmp_path / f"fresh_{f}.exr"))
        np.testing.assert_array_equal(read_exr(bpy, str(tmp_path / f"anim_{f:04d}")), fresh)


def test_an_update_that_changes_nothing_does_not_restart(bpy_kajiya, counts):
    bpy = bpy_kajiya
    scene = _scene(bpy, samples=2)
    view = _view_render(bpy)
    try:
        view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), W, H)
        before = view.session._generation
        with _Updates(bpy, lambda dg: view.update(dg, _camera_view(bpy, scene), W, H)) as up:
            bpy.data.objects["A"].select_set(True)
            bpy.context.view_layer.update()
        assert up.calls >= 1
        assert view.session._generation == before
    finally:
        view.stop()


def _same_arrays(a, b):
    """Everything the core gets is equal: world mesh, flags, shared meshes
    and their instances (material indices compared by their rows)."""
    _same_export(a, b)
    for name in ("normals", "uvs", "tri_flags", "caustic_targets", "instance_mesh", "instance_transforms"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert len(a.meshes) == len(b.meshes)
    for ma, mb in zip(a.meshes, b.meshes):
        for k in (0, 1, 3, 4):
            assert (ma[k] is None) == (mb[k] is None)
            if ma[k] is not None:
                np.testing.assert_array_equal(ma[k], mb[k])
        np.testing.assert_array_equal(a.materials[ma[2]], b.materials[mb[2]])
    assert a.film_transparent == b.film_transparent


def test_the_cache_keeps_instancing_and_visibility_as_a_fresh_export(bpy_kajiya, counts):
    """Two objects sharing one mesh go to the core once with two transforms,
    an object hidden from shadow rays carries its flags, and an incremental
    export after each edit is exactly the fresh export: moving an instance
    or changing an object's ray visibility reads no mesh; editing the
    shared mesh reads it once for both."""
    bpy = bpy_kajiya
    from addon import export
    scene = _scene(bpy, samples=2)
    shared = bpy.data.objects["A"].data
    for name, x in (("D1", -2.5), ("D2", 2.5)):
        ob = bpy.data.objects.new(name, shared)
        ob.location = (x, 1.0, 0.5)
        scene.collection.objects.link(ob)
    bpy.data.objects["A"].data = bpy.data.objects["B"].data.copy()
    bpy.data.objects["B"].visible_shadow = False
    bpy.context.view_layer.update()
    cache = export.ExportCache()
    first = cache.export(None, bpy.context.evaluated_depsgraph_get(), W, H, incremental=True)
    assert len(first.meshes) == 1 and len(first.instance_mesh) == 2
    assert first.tri_flags is not None and set(np.unique(first.tri_flags)) == {31, 31 & ~16}
    edits = {
        "move D1": (lambda: setattr(bpy.data.objects["D1"], "location", (-2.0, 1.5, 0.7)), {("instance", "D1")}),
        "hide D2 from the camera": (lambda: setattr(bpy.data.objects["D2"], "visible_camera", False), set()),
        "show B to shadows": (lambda: setattr(bpy.data.objects["B"], "visible_shadow", True), set()),
        "reshape the shared mesh": (lambda: shared.vertices[0].co.__setitem__(2, -0.9), None),
        "mirror D1": (lambda: setattr(bpy.data.objects["D1"], "scale", (-1.0, 1.0, 1.0)), {("instance", "D1")}),
    }
    for name, (edit, expected) in edits.items():
        counts.clear()
        changed = []
        with _Updates(bpy, lambda dg: changed.append(
                cache.export(None, dg, W, H, incremental=True) and cache.changed)) as up:
            edit()
            bpy.context.view_layer.update()
        assert up.calls >= 1 and any(changed), name
        if expected is None:  # one read of the mesh, for both of its objects
            assert sum(v for k, v in counts.items() if k[0] == "mesh") == 1, (name, dict(counts))
            assert {k for k in counts if k[0] == "instance"} == {("instance", "D1"), ("instance", "D2")}
        else:
            assert set(counts) == expected, (name, dict(counts))
        incremental = cache.export(None, bpy.context.evaluated_depsgraph_get(), W, H, incremental=True)
        _same_arrays(incremental, export.export_scene(None, bpy.context.evaluated_depsgraph_get(), W, H))
        if name == "hide D2 from the camera":
            # D2 is flattened with its flags; D1 alone is still an instance of the mesh.
            assert len(incremental.instance_mesh) == 1 and 31 & ~1 in incremental.tri_flags
        if name == "show B to shadows":
            assert 31 & ~16 not in incremental.tri_flags


def _running(bpy, scene):
    view = _view_render(bpy)
    view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), W, H)
    assert view.session.wait(samples=1, timeout=120)
    assert not view.session.converged()
    return view


def test_the_viewport_thread_stops_however_the_engine_goes(bpy_kajiya):
    """The engine's __del__ stops the render even when Blender freed its
    RNA first (any attribute lookup then raises ReferenceError); a
    ViewportRender dropped without stop() stops itself; a file load stops
    every one, even one whose engine something still holds."""
    bpy = bpy_kajiya
    from addon.engine import KajiyaRenderEngine
    scene = _scene(bpy, samples=1 << 20)

    class Freed:
        """An engine whose RNA is gone, as bpy shows it."""
        def __getattribute__(self, name):
            raise ReferenceError("StructRNA of type KajiyaRenderEngine has been removed")

    view = _running(bpy, scene)
    freed = Freed()
    object.__getattribute__(freed, "__dict__")["_view"] = view
    with pytest.raises(ReferenceError):
        hasattr(freed, "__dict__")
    KajiyaRenderEngine.__del__(freed)
    assert not view.session.alive

    view = _running(bpy, scene)
    session = view.session
    del view
    gc.collect()
    assert not session.alive

    held = _running(bpy, scene)
    bpy.ops.wm.read_homefile(use_empty=True)
    assert not held.session.alive
    assert not [t for t in threading.enumerate() if t.name.startswith("kajiya-view")]
