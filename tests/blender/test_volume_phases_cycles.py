"""The Volume Scatter node's phase functions against Cycles (export/
volumes.py, core volume.c's phase_eval / phase_sample_cos): a fog box of
each phase function (Fournier-Forand, Draine, Rayleigh, Mie of small and
of large droplets) lit by a point light and a sun, seen at a low angle so
that forward and back scattering both show. Before they were modelled
each rendered as Henyey-Greenstein of its Anisotropy (with a warning).
Block means within the measured noise, Volume Bounces 0 and 2."""

import pytest

import bscenes
from kajiya_test_util import assert_agree, converge
from test_volumes_cycles import point_light, volume_material

PHASES = {
    "fournier_forand": ("FOURNIER_FORAND", {"IOR": 1.1, "Backscatter": 0.05}),
    "draine": ("DRAINE", {"Anisotropy": 0.6, "Alpha": 0.7}),
    "rayleigh": ("RAYLEIGH", {}),
    "mie_fog": ("MIE", {"Diameter": 20.0}),
    "mie_haze": ("MIE", {"Diameter": 0.8}),
}


def scatter(phase, inputs):
    def build(nt):
        s = nt.nodes.new("ShaderNodeVolumeScatter")
        s.phase = phase
        s.inputs["Density"].default_value = 1.2
        s.inputs["Color"].default_value = (0.9, 0.7, 0.5, 1.0)
        for k, v in inputs.items():
            s.inputs[k].default_value = v
        return s
    return build


def phase_scene(bpy, case, bounces):
    scene = bscenes.empty(bpy)
    scene.kajiya.max_bounces = scene.cycles.max_bounces = 4
    scene.kajiya.volume_max_bounces = scene.cycles.volume_bounces = bounces
    bscenes.world(bpy, scene, color=(0.3, 0.4, 0.5), strength=0.3)
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, bscenes.diffuse(bpy, (0.6, 0.6, 0.6)))
    bscenes.camera(bpy, scene, location=(0.0, -5.0, 1.6), rotation=(1.3, 0, 0), lens=30.0)
    point_light(bpy, scene, (0.0, 1.6, 1.4), 300.0)  # behind the box: forward scattering toward the camera
    sun = bpy.data.lights.new("Sun", 'SUN')
    sun.energy, sun.angle = 2.0, 0.05
    ob = bpy.data.objects.new("Sun", sun)
    scene.collection.objects.link(ob)
    ob.rotation_euler = (-0.6, 0.0, 0.0)  # from the camera's side: back scattering
    phase, inputs = PHASES[case]
    box = bscenes.cube(bpy, scene, "Fog", volume_material(bpy, scatter(phase, inputs), case), size=1.6)
    box.location = (0.0, 0.0, 1.0)
    return scene


@pytest.mark.parametrize("case", list(PHASES))
@pytest.mark.parametrize("bounces", [0, 2])
def test_phase_functions_agree_with_cycles(bpy_kajiya, tmp_path, case, bounces):
    bpy = bpy_kajiya
    phase_scene(bpy, case, bounces)
    from addon import export
    assert export.export_scene(None, bpy.context.evaluated_depsgraph_get(), 8, 8).warnings == []
    images = converge(bpy, tmp_path, 32, 256, f"phase{case}{bounces}")
    assert_agree(images, 4, len(PHASES) * 2 * 8 * 8)
