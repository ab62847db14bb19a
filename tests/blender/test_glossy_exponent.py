"""The thesis's Glossy Models keep a highlight's size: the modified Phong and
Blinn-Phong exponents the export gives a Roughness have, at normal
incidence, the half width of Cycles' GGX lobe of that roughness (f cos
theta_i at half its peak), measured on the core's own lobes; and the
export's mapping (Python) is the core's (bsdf_glossy_exponent, which a
program's roughness uses)."""

import math

import numpy as np
import pytest

import bscenes
from bscenes import node_material

# The mapping solves the criterion exactly; the measure is float32 lobes
# bisected to 1e-7 rad: what is left is their rounding.
TOLERANCE = 0.005


def glossy_row(bpy, model, roughness):
    from addon.export import materials

    def build(nt):
        n = nt.nodes.new("ShaderNodeBsdfGlossy")
        n.distribution = 'GGX'
        n.inputs["Roughness"].default_value = roughness
        n.inputs["Color"].default_value = (1, 1, 1, 1)
        return n
    row, problems = materials.convert(node_material(bpy, build), glossy_lobe=model)
    assert problems == []
    return row


def half_width(row):
    """The angle theta_i at which f cos theta_i, seen along the normal, falls
    to half its value at theta_i = 0 (bisected on the core's bsdf_eval)."""
    import addon._core as K

    def lobe(theta):
        wi = np.array([math.sin(theta), 0.0, math.cos(theta)], np.float32)
        f, p = np.empty(3, np.float32), np.empty(1, np.float32)
        K.testing.bsdf_eval(row, (0.0, 0.0, 1.0), wi, f, p)
        return float(f[0]) * math.cos(theta)
    peak = lobe(0.0)
    lo, hi = 0.0, math.radians(89.9)
    assert lobe(hi) < 0.5 * peak
    while hi - lo > 1e-7:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if lobe(mid) > 0.5 * peak else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("model", ["PHONG", "BLINN"])
@pytest.mark.parametrize("roughness", [0.1, 0.3, 0.5, 0.7])
def test_thesis_lobe_is_as_wide_as_ggx(bpy_kajiya, model, roughness):
    bpy = bpy_kajiya
    import addon._core as K
    bscenes.empty(bpy)
    kind = K.LOBE_PHONG if model == "PHONG" else K.LOBE_BLINN
    ggx = half_width(glossy_row(bpy, K.LOBE_MICROFACET, roughness))
    ours = half_width(glossy_row(bpy, kind, roughness))
    print(f"{model} r{roughness}: {math.degrees(ours):.4f} deg, GGX {math.degrees(ggx):.4f} deg")
    assert abs(ours / ggx - 1.0) < TOLERANCE, (math.degrees(ours), math.degrees(ggx))


def test_export_mapping_is_the_cores(bpy_kajiya):
    import addon._core as K
    from addon.export import materials
    for kind in (K.LOBE_PHONG, K.LOBE_BLINN):
        for r in np.linspace(0.0, 1.0, 401)[1:]:
            py = materials.roughness_to_exponent(float(r), kind)
            c = K.testing.glossy_exponent(kind, float(r))
            assert py == pytest.approx(c, rel=1e-12, abs=1e-12), (kind, r)
    assert materials.roughness_to_exponent(0.0) == math.inf
    # The thesis's exponents come back from their roughness as float32 can hold them.
    for n in (10.0, 100.0, 10000.0):
        r = materials.exponent_to_roughness(n)
        assert np.float32(materials.roughness_to_exponent(r)) == np.float32(n)


@pytest.mark.parametrize("model", ["PHONG", "BLINN_PHONG"])
@pytest.mark.parametrize("roughness", [0.25, 0.3])
def test_denoising_albedo_splits_at_cycles_roughness(bpy_kajiya, tmp_path, model, roughness):
    """Cycles counts a glossy closure as diffuse-like for the Denoising
    Albedo above alpha 0.075 (roughness 0.274): the thesis's lobes of a
    roughness on either side split as the GGX lobe ("As Cycles") does."""
    bpy = bpy_kajiya
    from test_passes import render_pass
    scene = bscenes.empty(bpy, res=8, samples=16)
    bscenes.world(bpy, scene, color=(0.6, 0.7, 0.8))
    bscenes.camera(bpy, scene, location=(0, 0, 2), rotation=(0, 0, 0), lens=50.0)

    def build(nt):
        n = nt.nodes.new("ShaderNodeBsdfGlossy")
        n.distribution = 'GGX'
        n.inputs["Roughness"].default_value = roughness
        n.inputs["Color"].default_value = (0.9, 0.6, 0.3, 1)
        return n
    bscenes.plane(bpy, scene, "Floor", 20.0, 0.0, node_material(bpy, build))
    scene.view_layers[0].kajiya.denoising_store_passes = True
    scene.view_layers[0].cycles.denoising_store_passes = True
    scene.kajiya.glossy_model = model
    k = render_pass(bpy, tmp_path, "Denoising Albedo", "KAJIYA")[..., :3]
    scene.kajiya.glossy_model = 'CYCLES'
    c = render_pass(bpy, tmp_path, "Denoising Albedo", "KAJIYA")[..., :3]
    np.testing.assert_allclose(k.mean(axis=(0, 1)), c.mean(axis=(0, 1)), rtol=0.02)
