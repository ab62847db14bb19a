"""The render's Denoise (Sampling > Render > Denoise): Intel Open Image
Denoise guided by Kajiya's albedo and normal, as Cycles denoises."""

import os

import numpy as np
import pytest

import bscenes
from kajiya_test_util import render_to_array
from test_passes import route_pass

pytestmark = pytest.mark.skipif("libasan" in os.environ.get("LD_PRELOAD", ""),
                                reason="Blender's OpenImageDenoise aborts under the ASan preload "
                                       "(test_passes.py: Cycles' renders too)")

RES = 96


def _oidn():
    from addon import denoise
    oidn, why = denoise.find()
    if oidn is None:
        pytest.skip(why)
    return oidn


@pytest.fixture(scope="module")
def reference(bpy_kajiya, cornell_blend, tmp_path_factory):
    bscenes.cornell(bpy_kajiya, cornell_blend, RES, 1024, seed=1)
    path = str(tmp_path_factory.mktemp("ref") / "ref.exr")
    return render_to_array(bpy_kajiya, path)[..., :3].astype(np.float64)


def rel_mse(x, ref):
    """relMSE (the suite's epsilon) off the lights, whose clipped edges no
    denoiser keeps."""
    lit = ref.max(axis=-1) < 1.0
    return float(np.mean(((x - ref) ** 2 / (ref ** 2 + 1e-4))[lit]))


def render(bpy, cornell_blend, tmp_path, spp, tag, **denoising):
    scene = bscenes.cornell(bpy, cornell_blend, RES, spp, seed=2)
    # One reflection ray: the noise the measured errors below were taken at.
    scene.kajiya.branch_rays = 1
    for key, value in denoising.items():
        setattr(scene.kajiya, key, value)
    return render_to_array(bpy, str(tmp_path / f"{tag}.exr"))[..., :3].astype(np.float64)


@pytest.mark.parametrize("spp", [16, 64])
def test_denoise_lowers_the_error_against_a_converged_render(bpy_kajiya, cornell_blend, tmp_path, reference, spp):
    """Measured relMSE 0.0106 -> 0.0024 at 16 spp, 0.0023 -> 0.0011 at 64
    (Accurate; Fast 0.0031 and 0.0014); the reference's own is 1e-4."""
    bpy = bpy_kajiya
    _oidn()
    noisy = render(bpy, cornell_blend, tmp_path, spp, "noisy")
    errors = {}
    for prefilter in ('NONE', 'FAST', 'ACCURATE'):
        denoised = render(bpy, cornell_blend, tmp_path, spp, prefilter, use_denoising=True,
                          denoising_prefilter=prefilter)
        errors[prefilter] = rel_mse(denoised, reference)
    noisy_error = rel_mse(noisy, reference)
    assert max(errors.values()) < 0.75 * noisy_error, (noisy_error, errors)
    assert errors['ACCURATE'] < 0.6 * noisy_error, (noisy_error, errors)
    # Without guides OIDN still denoises, less well than with them.
    plain = rel_mse(render(bpy, cornell_blend, tmp_path, spp, "rgb", use_denoising=True,
                           denoising_input_passes='RGB'), reference)
    assert plain < noisy_error and errors['ACCURATE'] < plain, (noisy_error, plain, errors)


def test_denoise_equals_blenders_denoise_node_on_the_same_render(bpy_kajiya, cornell_blend, tmp_path):
    """The same OIDN filter, fed the same passes, as the compositor's Denoise
    node (prefilter Accurate, HDR): the same image to OIDN's float noise;
    Noisy Image holds the render as it was before."""
    bpy = bpy_kajiya
    _oidn()
    scene = bscenes.cornell(bpy, cornell_blend, RES, 16, seed=2)
    scene.view_layers[0].kajiya.denoising_store_passes = True
    noisy = render_to_array(bpy, str(tmp_path / "noisy.exr"))[..., :3]
    tree, layers, out = route_pass(bpy, scene, "Image")
    node = tree.nodes.new("CompositorNodeDenoise")
    tree.links.new(layers.outputs["Image"], node.inputs["Image"])
    tree.links.new(layers.outputs["Denoising Normal"], node.inputs["Normal"])
    tree.links.new(layers.outputs["Denoising Albedo"], node.inputs["Albedo"])
    tree.links.new(node.outputs["Image"], out.inputs[0])
    by_node = render_to_array(bpy, str(tmp_path / "node.exr"))[..., :3]
    scene.compositing_node_group = None
    scene.render.use_compositing = False
    scene.kajiya.use_denoising = True
    ours = render_to_array(bpy, str(tmp_path / "ours.exr"))[..., :3]
    assert np.abs(ours - by_node).max() < 1e-3 * max(1.0, float(by_node.max()))
    assert np.abs(ours - noisy).max() > 0.01
    route_pass(bpy, scene, "Noisy Image")
    np.testing.assert_array_equal(render_to_array(bpy, str(tmp_path / "kept.exr"))[..., :3], noisy)


def test_denoise_passes_are_laid_out_as_cycles(bpy_kajiya):
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    scene.kajiya.use_denoising = scene.cycles.use_denoising = True
    tree = bpy.data.node_groups.new("Layer", "CompositorNodeTree")
    scene.compositing_node_group = tree
    node = tree.nodes.new("CompositorNodeRLayers")
    outputs = {}
    for store in (False, True):
        scene.view_layers[0].kajiya.denoising_store_passes = store
        scene.view_layers[0].cycles.denoising_store_passes = store
        for engine in ("KAJIYA", "CYCLES"):
            scene.render.engine = engine
            scene.view_layers[0].update_render_passes()
            outputs[engine, store] = {o.name for o in node.outputs if o.enabled}
    scene.compositing_node_group = None
    assert outputs["KAJIYA", False] == outputs["CYCLES", False] == {"Image", "Alpha", "Noisy Image"}
    # Cycles also stores Denoising Depth, which Kajiya does not write.
    assert outputs["CYCLES", True] - outputs["KAJIYA", True] <= {"Denoising Depth"}
    assert outputs["KAJIYA", True] <= outputs["CYCLES", True]


def test_without_oidn_the_render_says_so_and_keeps_its_noisy_image(bpy_kajiya, cornell_blend, tmp_path,
                                                                   monkeypatch, capfd):
    bpy = bpy_kajiya
    from addon import denoise
    noisy = render(bpy, cornell_blend, tmp_path, 4, "noisy")
    monkeypatch.setattr(denoise, "find", lambda: (None, "OpenImageDenoise was not found (test)"))
    kept = render(bpy, cornell_blend, tmp_path, 4, "kept", use_denoising=True)
    np.testing.assert_array_equal(kept, noisy)
    assert "the image is not denoised" in capfd.readouterr().out


def test_viewport_denoise_denoises_each_picture_as_the_final_render(bpy_kajiya, cornell_blend, tmp_path):
    """Viewport Denoise: the viewport's last picture at 16 samples is the
    final render of 16 samples denoised with the same passes and prefilter."""
    bpy = bpy_kajiya
    _oidn()
    from addon.viewport import ViewCamera, ViewportRender
    scene = bscenes.cornell(bpy, cornell_blend, RES, 16, seed=2)
    scene.kajiya.use_denoising = True
    scene.kajiya.denoising_input_passes = 'RGB_ALBEDO'
    scene.kajiya.denoising_prefilter = 'FAST'
    final = render_to_array(bpy, str(tmp_path / "final.exr"))
    scene.kajiya.use_denoising = False
    noisy = render_to_array(bpy, str(tmp_path / "noisy.exr"))
    scene.kajiya.preview_samples = 16
    scene.kajiya.use_preview_denoising = True
    scene.kajiya.preview_denoising_input_passes = 'RGB_ALBEDO'
    scene.kajiya.preview_denoising_prefilter = 'FAST'
    scene.kajiya.preview_denoising_start_sample = 4
    m = np.linalg.inv(np.array(scene.camera.matrix_world))
    view = ViewportRender(threads=2)
    published, publish = [], view.session._publish

    def record(generation, image, samples, done):
        published.append((samples, image))
        return publish(generation, image, samples, done)
    view.session._publish = record
    try:
        warnings = view.update(bpy.context.evaluated_depsgraph_get(),
                               ViewCamera('CAMERA', tuple(m.ravel()), zoom=1.0, camera=scene.camera.name), RES, RES)
        assert not any("Denoise" in w for w in warnings)
        assert view.session.wait(samples=16, timeout=300)
        image, _, samples, done, error = view.session.state()
        assert error is None and done and samples == 16
    finally:
        view.stop()
    scale = max(1.0, float(final[..., :3].max()))
    assert np.abs(image[..., :3] - final[..., :3]).max() < 1e-3 * scale
    assert np.abs(image[..., :3] - noisy[..., :3]).max() > 0.01
    # Before the start sample a picture is the film's own: 2 samples are the
    # undenoised render of 2.
    pictures = dict(published)
    assert sorted(pictures) == [0, 1, 2, 4, 8, 16]
    scene.kajiya.samples = 2
    two = render_to_array(bpy, str(tmp_path / "two.exr"))
    np.testing.assert_allclose(pictures[2], two, rtol=2e-6, atol=1e-7)


def test_viewport_without_oidn_says_so(bpy_kajiya, cornell_blend, monkeypatch):
    bpy = bpy_kajiya
    from addon import denoise
    from addon.viewport import ViewCamera, ViewportRender
    monkeypatch.setattr(denoise, "find", lambda: (None, "OpenImageDenoise was not found (test)"))
    scene = bscenes.cornell(bpy, cornell_blend, 16, 2, seed=2)
    scene.kajiya.preview_samples = 2
    scene.kajiya.use_preview_denoising = True
    m = np.linalg.inv(np.array(scene.camera.matrix_world))
    view = ViewportRender(threads=2)
    try:
        warnings = view.update(bpy.context.evaluated_depsgraph_get(),
                               ViewCamera('CAMERA', tuple(m.ravel()), zoom=1.0, camera=scene.camera.name), 16, 16)
        assert any("Viewport Denoise is on, but OpenImageDenoise was not found" in w for w in warnings)
        assert view.session.wait(samples=2, timeout=120)
        assert view.session.state()[4] is None
    finally:
        view.stop()


def test_the_worker_process_denoises_as_in_process_and_fails_cleanly():
    """A library not Blender's own runs in a worker process (a foreign TBB or
    allocator must not abort Blender): the same filter, bit for bit; a
    library that does not load is a RuntimeError, not a crash."""
    from addon import denoise
    oidn = _oidn()
    if not isinstance(oidn, denoise.OIDN):
        pytest.skip("no OIDN in this process to compare with")
    rng = np.random.default_rng(0)
    color = (0.5 + 0.2 * rng.standard_normal((24, 40, 3))).astype(np.float32)
    albedo = np.full_like(color, 0.5)
    normal = np.zeros_like(color)
    normal[..., 2] = 1.0
    worker = denoise.OIDNProcess(oidn.path)
    try:
        for guides in ((), (albedo,), (albedo, normal)):
            for prefilter in ('NONE', 'FAST', 'ACCURATE'):
                np.testing.assert_array_equal(worker.filter(color, *guides, prefilter=prefilter),
                                              oidn.filter(color, *guides, prefilter=prefilter))
    finally:
        worker.close()
    with pytest.raises(RuntimeError, match="cannot open shared object"):
        denoise.OIDNProcess("/nonexistent/libOpenImageDenoise.so.2")


def test_a_dead_worker_is_started_again():
    """A worker that died (killed, crashed) is not kept: the next find()
    starts a new one, so later renders denoise again."""
    from addon import denoise
    oidn = _oidn()
    if not isinstance(oidn, denoise.OIDN):
        pytest.skip("no OIDN in this process to run in a worker")
    saved = dict(denoise._state)
    try:
        dead = denoise.OIDNProcess(oidn.path)
        dead._proc.kill()
        dead._proc.wait()
        denoise._state.clear()
        denoise._state.update(oidn=dead, why="")
        found, _ = denoise.find()
        assert found is not dead and found is not None
        assert found.filter(np.zeros((2, 2, 3), np.float32)).shape == (2, 2, 3)
        if isinstance(found, denoise.OIDNProcess):
            found.close()
    finally:
        denoise._state.clear()
        denoise._state.update(saved)
