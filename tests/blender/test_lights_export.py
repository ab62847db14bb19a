"""Blender's lights through the exporter into the core, against closed
forms (issue 22's light items)."""

import math

import numpy as np
import pytest

import bscenes


def _lamps(bpy):
    from addon.export.lights import light_instance
    return [light_instance(i) for i in bpy.context.evaluated_depsgraph_get().object_instances
            if i.object.type == 'LIGHT']


def _floor_radiance(rows, samples=16):
    """A white floor's radiance under the exported lights, seen by a camera
    of tiny footprint (the core alone, direct light only)."""
    from addon.native import _core
    v = np.array([(-50, -50, 0), (50, -50, 0), (50, 50, 0), (-50, 50, 0)], np.float32)
    t = np.array([(0, 1, 2), (0, 2, 3)], np.int32)
    mat = np.zeros(_core.MATERIAL_FLOATS, np.float32)
    mat[3] = 1
    mat[4:12] = (_core.LOBE_LAMBERT, 1, 1, 1, 0, 1, -1, 0)
    cam = np.array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, -1e-4, 1e-4, -1e-4, 1e-4, 1e-3, 1e6], np.float32)
    scene = _core.Scene(v, t, np.zeros(2, np.int32), mat[None], rows, cam, np.zeros(3, np.float32), 8, 8,
                        max_bounces=0)
    out = np.empty((8, 8, 4), np.float32)
    scene.render_tile(0, 0, 8, 8, 0, samples, out)
    return out[..., 0].astype(np.float64)


@pytest.mark.parametrize("degrees", [0.02, 0.05, 0.1, 0.2])
def test_small_sun_exports_its_angle(bpy_kajiya, degrees):
    """A sun of strength 1 straight down on a white floor gives 1/pi at any
    angle. The exporter wrote float32 cos(angle/2), which is 1 below 0.028
    degrees (the floor rendered 3.3e6 at 0.02) and quantised 1 - cos above
    (0.553 at 0.03 degrees, 0.299 at 0.1)."""
    from addon.export.lights import export_lights
    bpy = bpy_kajiya
    scene = bscenes.empty(bpy)
    light = bpy.data.lights.new("Sun", 'SUN')
    light.energy = 1.0
    light.angle = math.radians(degrees)
    scene.collection.objects.link(bpy.data.objects.new("Sun", light))
    warnings = []
    rows = export_lights(_lamps(bpy), warnings)
    assert warnings == [] and len(rows) == 1
    img = _floor_radiance(rows)
    # The cone's cos varies by 1 - cos(a/2) < 2e-6: the estimate is all but exact.
    np.testing.assert_allclose(img, 1.0 / math.pi, rtol=1e-4)
