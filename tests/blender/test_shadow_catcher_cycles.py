"""Object > Visibility > Shadow Catcher against Cycles: Combined with a
transparent film (the other objects over the catcher's shadow, folded into
alpha), with an opaque one (that shadow over the world), and the Shadow
Catcher pass (the catcher's light with the other objects over its light
without them), block by block within the noise of two seeds per engine."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import block_z, render_to_array, sidak_z
from test_passes import render_pass, uv_sphere

RES, SPP = 24, 64


def catcher_scene(bpy, transparent=True, glossy=False):
    """A grey floor that catches shadows (diffuse, or glossy too: it also
    catches reflections), a sphere and a box on it, a sun and an area light,
    a blue world."""
    scene = bscenes.empty(bpy, res=RES, samples=SPP)
    bscenes.camera(bpy, scene, location=(0, -4.5, 2.4), rotation=(math.radians(64), 0, 0), lens=30.0)
    bscenes.world(bpy, scene, color=(0.15, 0.2, 0.3))
    material = bscenes.diffuse(bpy, (0.6, 0.6, 0.6), "Floor")
    if glossy:
        material = bscenes.node_material(bpy, bscenes.shader(
            "ShaderNodeBsdfPrincipled", Base_Color=(0.6, 0.6, 0.6, 1.0), Roughness=0.25, Metallic=0.6), "Floor")
    floor = bscenes.plane(bpy, scene, "Floor", 10.0, 0.0, material)
    floor.is_shadow_catcher = True
    uv_sphere(bpy, scene, "Ball", 0.7, (-0.8, 0.0, 0.7), bscenes.diffuse(bpy, (0.8, 0.3, 0.2), "Red"))
    box = bscenes.cube(bpy, scene, "Box", bscenes.diffuse(bpy, (0.2, 0.6, 0.3), "Green"), size=0.9)
    box.location = (1.0, 0.4, 0.45)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", 'SUN'))
    sun.data.energy = 5.0
    sun.data.angle = math.radians(5.0)
    sun.rotation_euler = (math.radians(35), 0.0, math.radians(30))
    scene.collection.objects.link(sun)
    area = bpy.data.objects.new("Area", bpy.data.lights.new("Area", 'AREA'))
    area.data.energy = 150.0
    area.data.size = 1.5
    area.location = (-2.0, -1.0, 3.0)
    area.rotation_euler = (math.radians(30), math.radians(-30), 0.0)
    scene.collection.objects.link(area)
    scene.render.film_transparent = transparent
    return scene


def renders(bpy, tmp_path, tag, output=None):
    """{(engine, seed): image} of the Combined result (or a pass), two seeds each."""
    scene = bpy.context.scene
    out = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene.kajiya.seed = scene.cycles.seed = seed
            name = f"{tag}{seed}"
            if output is None:
                img = render_to_array(bpy, str(tmp_path / f"{engine}_{name}.exr"), engine)
            else:
                img = render_pass(bpy, tmp_path, output, engine, name)
            out[engine, seed] = img.astype(np.float64)
    return out


def assert_blocks_agree(images, channels, what):
    """Block means (4 x 4) of the given channels agree with Cycles' within
    the noise measured from two seeds (Sidak over blocks and channels)."""
    pick = lambda a: np.repeat(a[..., channels], 3 // len(channels), axis=-1)  # noqa: E731
    z, mk, mc = block_z(*(pick(images[k]) for k in (("KAJIYA", 1), ("KAJIYA", 2), ("CYCLES", 1), ("CYCLES", 2))),
                        4, rel_floor=1e-3)
    threshold = sidak_z(0.01, z.size)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (what, worst, mk[worst], mc[worst], z[worst], threshold)
    return mk, mc


@pytest.mark.parametrize("glossy", [False, True])
def test_transparent_film_shows_the_shadow_in_alpha_as_cycles(bpy_kajiya, tmp_path, glossy):
    """Film > Transparent: the floor itself vanishes, its shadows stay as
    alpha (1 - the Shadow Catcher pass's average), the objects over them."""
    bpy = bpy_kajiya
    catcher_scene(bpy, glossy=glossy)
    images = renders(bpy, tmp_path, "t")
    mk, mc = assert_blocks_agree(images, [3], "alpha")
    assert_blocks_agree(images, [0, 1, 2], "colour")
    assert mk.max() > 0.5 and mk.min() == 0.0, mk[..., 0]  # the shadow and objects opaque, the lit floor not


def test_opaque_film_shows_the_shadow_over_the_world_as_cycles(bpy_kajiya, tmp_path):
    """An opaque film: the catcher shows the world behind it, darkened by its shadow."""
    bpy = bpy_kajiya
    catcher_scene(bpy, transparent=False)
    images = renders(bpy, tmp_path, "o")
    assert_blocks_agree(images, [0, 1, 2], "colour")
    assert np.all(images["KAJIYA", 1][..., 3] == 1.0)


@pytest.mark.parametrize("transparent, glossy", [(True, False), (False, False), (True, True)])
def test_shadow_catcher_pass_matches_cycles(bpy_kajiya, tmp_path, transparent, glossy):
    """View Layer > Passes > Light > Shadow Catcher: the catcher's light with
    the other objects over its light without them (below 1 in shadow, 1
    where there is no catcher); Combined is then the matte alone, the catcher
    transparent."""
    bpy = bpy_kajiya
    scene = catcher_scene(bpy, transparent, glossy)
    # Cycles' own toggle: a Cycles file keeps its pass (Kajiya's is for a Blender without Cycles).
    scene.view_layers[0].cycles.use_pass_shadow_catcher = True
    images = renders(bpy, tmp_path, f"p{transparent}{glossy}", "Shadow Catcher")
    mk, mc = assert_blocks_agree(images, [0, 1, 2], "Shadow Catcher")
    # Darker in the shadows, brighter than 1 where the objects light the floor.
    assert mk.min() < 0.85 and mk.max() > 1.01, (mk.min(), mk.max())
    combined = renders(bpy, tmp_path, f"c{transparent}{glossy}")
    assert_blocks_agree(combined, [3], "matte alpha")
    assert_blocks_agree(combined, [0, 1, 2], "matte colour")


def test_a_scene_without_catchers_stores_nothing_for_them(bpy_kajiya):
    """The film keeps the catcher's sums only for a scene with a catcher."""
    bpy = bpy_kajiya
    from addon import export
    from addon.film import Film
    scene = catcher_scene(bpy)
    for catcher in (True, False):
        scene.objects["Floor"].is_shadow_catcher = catcher
        exported = export.export_scene(None, bpy.context.evaluated_depsgraph_get(), RES, RES)
        mode = exported.catcher_mode()
        assert mode == ("approximate" if catcher else None)
        film = Film(RES, RES, catcher=mode)
        assert (film.catcher is not None) == catcher
        assert film.nbytes() == Film(RES, RES).nbytes() + (RES * RES * 11 * 8 if catcher else 0)
        assert ("catcher" in film.pass_buffers(RES, RES, True)) == catcher


class _Layout:
    """Records the properties a panel's draw() shows (what the user gets)."""

    def __init__(self, log):
        self.log = log

    def column(self, **_):
        return self

    def prop(self, data, name, **_):
        self.log.append(name)


def test_the_checkbox_and_the_pass_toggle_are_drawn(bpy_kajiya):
    """Object > Visibility > Mask shows Shadow Catcher, as Cycles' panel;
    Passes > Light shows the Shadow Catcher pass."""
    from types import SimpleNamespace

    from addon import ui
    bpy = bpy_kajiya
    scene = catcher_scene(bpy)
    log = []
    layout = _Layout(log)
    panel = SimpleNamespace(layout=layout, split_layout=lambda: layout)
    context = SimpleNamespace(object=scene.objects["Floor"], view_layer=scene.view_layers[0], scene=scene)
    ui.OBJECT_PT_kajiya_visibility.draw(panel, context)
    assert "is_shadow_catcher" in log and "is_holdout" in log
    log.clear()
    ui.VIEWLAYER_PT_kajiya_passes_light.draw(panel, context)
    assert "use_pass_shadow_catcher" in log
    from addon.film import shadow_catcher_settings
    assert shadow_catcher_settings(scene.view_layers[0]) == scene.view_layers[0].cycles
    assert shadow_catcher_settings(SimpleNamespace(kajiya=scene.view_layers[0].kajiya)) == \
        scene.view_layers[0].kajiya


def test_light_passes_stop_at_the_catcher_as_cycles(bpy_kajiya, tmp_path):
    """Cycles writes no light pass past a catcher ("for easier compositing
    back together"): Diffuse Direct and Environment hold the other objects'
    light alone, Diffuse Color the catcher's colour as well."""
    bpy = bpy_kajiya
    scene = catcher_scene(bpy)
    vl = scene.view_layers[0]
    vl.use_pass_diffuse_direct = vl.use_pass_diffuse_color = vl.use_pass_environment = True
    for name in ("Diffuse Direct", "Diffuse Color", "Environment"):
        images = renders(bpy, tmp_path, name.replace(" ", ""), name)
        assert_blocks_agree({k: v[..., :3] for k, v in images.items()}, [0, 1, 2], name)


@pytest.mark.parametrize("transparent", [True, False])
def test_the_viewport_shows_the_catcher_as_the_render_does(bpy_kajiya, tmp_path, transparent):
    """The rendered viewport's last picture is the final render's, the
    catcher approximated as Cycles' viewport always does."""
    from test_viewport import _camera_view, _view_render
    bpy = bpy_kajiya
    scene = catcher_scene(bpy, transparent)
    scene.kajiya.samples = scene.kajiya.preview_samples = 8
    final = render_to_array(bpy, str(tmp_path / "final.exr"), "KAJIYA")
    view = _view_render(bpy)
    try:
        view.update(bpy.context.evaluated_depsgraph_get(), _camera_view(bpy, scene), RES, RES)
        assert view.session.wait(samples=8, timeout=120)
        image, _, samples, done, error = view.session.state()
        assert error is None and done and samples == 8
        np.testing.assert_allclose(image, final, rtol=2e-6, atol=1e-6)
    finally:
        view.stop()
