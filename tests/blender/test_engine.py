"""The engine inside Blender (the bpy module): registration, tiles, cancel,
reproducibility, and bad scenes that must render what they can."""

import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import bscenes
from bscenes import cornell
from kajiya_test_util import render_to_array

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_register_render_unregister_twice_in_one_process(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {ROOT!r})
        sys.path.insert(0, {os.path.join(ROOT, 'tests')!r})
        sys.path.insert(0, {os.path.join(ROOT, 'tests', 'blender')!r})
        import bpy, addon, bscenes
        from kajiya_test_util import render_to_array
        for i in range(2):
            addon.register()
            assert 'KAJIYA' in {{getattr(e, 'bl_idname', '') for e in bpy.types.RenderEngine.__subclasses__()}}
            scene = bscenes.empty(bpy)
            bscenes.camera(bpy, scene)
            bscenes.world(bpy, scene)
            bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
            img = render_to_array(bpy, {str(tmp_path)!r} + f'/r{{i}}.exr')
            assert img.shape == (16, 16, 4) and img[..., :3].max() > 0
            addon.unregister()
            assert not hasattr(bpy.types.Scene, 'kajiya')
        print('REGISTER-CYCLE-OK')
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "REGISTER-CYCLE-OK" in res.stdout


@pytest.mark.parametrize("raised", ["NameError", "RuntimeError"])
def test_a_failing_render_is_an_error_not_a_crash(tmp_path, raised):
    """An exception inside render() (a bug in the export, the core) must reach
    the user as an error: returning with no tile written crashed bpy 5.0.1
    when it wrote the EXR (BKE_image_render_write_exr)."""
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {ROOT!r})
        sys.path.insert(0, {os.path.join(ROOT, 'tests', 'blender')!r})
        import bpy, addon, bscenes
        from addon import export
        addon.register()
        scene = bscenes.empty(bpy)
        bscenes.camera(bpy, scene)
        bscenes.cube(bpy, scene, material=bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
        scene.render.image_settings.file_format = 'OPEN_EXR'
        scene.render.filepath = {str(tmp_path / 'out')!r}
        def fail(*a, **k):
            raise {raised}("injected")
        export.export_scene = fail
        try:
            bpy.ops.render.render(write_still=True)
        except RuntimeError as e:
            print('RENDER-FAILED:', e)
        print('SURVIVED')
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "SURVIVED" in res.stdout
    assert f"Kajiya failed: {raised}: injected" in res.stdout + res.stderr


def test_engine_is_listed_with_cycles_style_panels(bpy_kajiya):
    bpy = bpy_kajiya
    engines = {getattr(e, 'bl_idname', ''): e for e in bpy.types.RenderEngine.__subclasses__()}
    assert engines["KAJIYA"].bl_label == "Kajiya"
    assert engines["KAJIYA"].bl_use_shading_nodes_custom is False
    labels = {p.bl_label for p in bpy.types.Panel.__subclasses__()
              if "KAJIYA" in getattr(p, "COMPAT_ENGINES", ())}
    assert {"Sampling", "Light Paths", "Performance"} <= labels
    scene = bscenes.empty(bpy)
    k = scene.kajiya
    assert (k.samples, k.shadow_rays, k.max_bounces, k.seed) == (4, 1, 8, 0)
    assert scene.render.threads_mode == 'AUTO'  # all cores by default, as in Cycles


def test_reproducible_at_a_fixed_seed_across_threads_and_tiles(bpy_kajiya, cornell_blend, tmp_path):
    bpy = bpy_kajiya
    images = []
    for threads, tile in [(1, 8), (2, 16), (2, 13)]:
        scene = cornell(bpy, cornell_blend, 32, 8, seed=5)
        scene.render.threads_mode = 'FIXED'
        scene.render.threads = threads
        scene.kajiya.tile_size = tile
        images.append(render_to_array(bpy, str(tmp_path / f"t{threads}_{tile}.exr")))
    assert images[0][..., :3].max() > 0
    for other in images[1:]:
        assert np.array_equal(images[0], other)
    scene = cornell(bpy, cornell_blend, 32, 8, seed=6)
    assert not np.array_equal(images[0], render_to_array(bpy, str(tmp_path / "seed6.exr")))


def test_tiles_stream_into_the_result_before_the_render_ends(bpy_kajiya, cornell_blend, monkeypatch):
    bpy = bpy_kajiya
    from addon.engine import KajiyaRenderEngine
    writes = []
    original = KajiyaRenderEngine._write_tile

    def recording(self, film, tile):
        original(self, film, tile)
        x, y, w, h = tile
        writes.append((time.perf_counter(), tile, int(film.n[y:y + h, x:x + w].min())))
    monkeypatch.setattr(KajiyaRenderEngine, "_write_tile", recording)
    scene = cornell(bpy, cornell_blend, 64, 48)
    scene.kajiya.tile_size = 16
    t0 = time.perf_counter()
    assert "FINISHED" in bpy.ops.render.render(write_still=False)
    t1 = time.perf_counter()
    # A first pass of one sample over the whole frame, then the other 47
    # tile by tile (each thread's last tile of a pass in strips).
    counts = [n for _, _, n in writes]
    first = counts.index(48)
    assert counts == [1] * first + [48] * (len(writes) - first)
    assert 16 <= first <= 16 + 3 * 2
    for part in (writes[:first], writes[first:]):
        assert sum(w * h for _, (_, _, w, h), _ in part) == 64 * 64
    # The whole frame is in the result while most of the render is still to come.
    assert writes[first - 1][0] - t0 < 0.5 * (t1 - t0)


def test_cancel_stops_the_render_within_half_a_second(bpy_kajiya, cornell_blend, monkeypatch, capfd):
    bpy = bpy_kajiya
    from addon.engine import KajiyaRenderEngine
    pressed = {}

    def esc_after_a_moment(self):
        now = time.perf_counter()
        start = pressed.setdefault("first_poll", now)
        if now - start > 0.3:
            pressed.setdefault("esc", now)
            return True
        return False
    monkeypatch.setattr(KajiyaRenderEngine, "_should_stop", esc_after_a_moment)
    scene = cornell(bpy, cornell_blend, 128, 1 << 16)  # minutes if not stopped
    bpy.ops.render.render(write_still=False)
    stopped = time.perf_counter()
    assert "esc" in pressed
    assert stopped - pressed["esc"] < 0.5
    # The render ended through its report (tiles still queued were dropped,
    # not raised as errors), so the stats line and metadata are written.
    assert "(cancelled)" in capfd.readouterr().out


def test_stats_line_reports_samples_time_and_ray_rate(bpy_kajiya, cornell_blend, capfd):
    bpy = bpy_kajiya
    cornell(bpy, cornell_blend, 16, 4)
    bpy.ops.render.render(write_still=False)
    out = capfd.readouterr().out
    line = [ln for ln in out.splitlines() if ln.startswith("Kajiya: 16x16")][-1]
    assert "Sample 4/4" in line and "Time 00:" in line and "Mrays/s" in line and "Error" in line
    rate = float(line.split("|")[2].split()[0])
    assert rate > 0


# ---- scenes with problems render what they can ----------------------------------

def test_empty_scene_renders_the_world_and_says_so(bpy_kajiya, tmp_path, capfd):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene, color=(0.25, 0.5, 0.75), strength=2.0)
    img = render_to_array(bpy, str(tmp_path / "empty.exr"))
    np.testing.assert_allclose(img[..., :3], np.broadcast_to([0.5, 1.0, 1.5], (16, 16, 3)), rtol=1e-6)
    assert "Nothing to render" in capfd.readouterr().out


def test_no_camera_is_a_clear_error_not_a_crash(bpy_kajiya, capfd):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.cube(bpy, scene)
    with pytest.raises(RuntimeError, match="[Cc]amera"):
        bpy.ops.render.render(write_still=False)
    # Through the engine itself, as with a camera override of None:
    from addon import export
    with pytest.raises(export.ExportError, match="no camera"):
        export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 16, 16)


def test_faceless_mesh_and_missing_material_are_reported_and_rendered(bpy_kajiya, tmp_path, capfd):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy, res=24)
    bscenes.camera(bpy, scene, location=(0, -4, 0), rotation=(1.5707963, 0, 0))
    bscenes.world(bpy, scene, color=(1, 1, 1), strength=1.0)
    bscenes.mesh(bpy, scene, "Edges", [(0, 0, 0), (1, 0, 0), (1, 1, 0)], [])
    bscenes.cube(bpy, scene, "Bare")  # no material: Cycles' default grey
    img = render_to_array(bpy, str(tmp_path / "bad.exr"))
    out = capfd.readouterr().out
    assert "without faces" in out and "Edges" in out
    assert "without a material" in out and "Bare" in out
    assert np.all(np.isfinite(img))
    centre, corner = img[12, 12, :3], img[0, 0, :3]
    np.testing.assert_allclose(corner, 1.0, rtol=1e-6)  # the world
    assert 0.05 < centre.mean() < 0.95  # the grey cube


def test_nan_vertices_are_dropped_and_reported(bpy_kajiya, tmp_path, capfd):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    bscenes.camera(bpy, scene)
    bscenes.world(bpy, scene)
    nan = float("nan")
    bscenes.mesh(bpy, scene, "Broken", [(nan, 0, 0), (1, 0, 0), (0, 0, 1), (0, 0, 0), (0, 0, 0), (0, 0, 0)],
                 [(0, 1, 2), (3, 4, 5)], bscenes.diffuse(bpy, (0.5, 0.5, 0.5)))
    img = render_to_array(bpy, str(tmp_path / "nan.exr"))
    assert np.all(np.isfinite(img))
    assert "NaN or Inf" in capfd.readouterr().out
