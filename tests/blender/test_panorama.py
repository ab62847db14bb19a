"""Panoramic cameras against Cycles: the camera inside a box whose faces
are emissive quads of distinct colours, so that every pixel's value is the
direction its rays leave in, and the edges between quads place the
projection to a fraction of a pixel. Outside a fisheye's circle both are
black and opaque."""

import math

import numpy as np
import pytest

import bscenes
from kajiya_test_util import block_z, render_to_array, sidak_z

# Blender's default lens polynomial but k1, 4.5x wider: the 190 degree circle inside the frame.
POLY = (-1.1735e-05, -0.09, -1.8645e-06, 2.9538e-08, -2.4432e-11)


def emissive_box(bpy, scene, half=5.0):
    """Six faces, each split into 2 x 2 quads of distinct colours."""
    axes = [(0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]
    base = [(1, 0.2, 0.1), (0.1, 1, 0.2), (0.2, 0.1, 1), (1, 1, 0.1), (0.1, 1, 1), (1, 0.1, 1)]
    for f, ((axis, sign), col) in enumerate(zip(axes, base)):
        a, b = [k for k in range(3) if k != axis]
        for q in range(4):
            lo_a, lo_b = (q % 2) - 1, (q // 2) - 1
            verts = []
            for da, db in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = [0.0, 0.0, 0.0]
                p[axis] = sign * half
                p[a], p[b] = (lo_a + da) * half, (lo_b + db) * half
                verts.append(tuple(p))
            strength = 0.4 + 0.2 * q
            mat = bscenes.emission(bpy, strength, col, name=f"E{f}{q}")
            bscenes.mesh(bpy, scene, f"F{f}{q}", verts, [(0, 1, 2, 3)], mat)


def render_pairs(bpy, scene, tmp_path, w, h, spp, tag):
    """Kajiya and Cycles, two seeds each, at w x h (converge's, not square)."""
    images = {}
    for engine in ("KAJIYA", "CYCLES"):
        for seed in (1, 2):
            scene.render.resolution_x, scene.render.resolution_y = w, h
            scene.kajiya.samples = scene.cycles.samples = spp
            scene.kajiya.seed = scene.cycles.seed = seed
            images[engine, seed] = render_to_array(bpy, str(tmp_path / f"{tag}{engine}{seed}.exr"), engine)
    return images


CASES = {
    "equirectangular": (64, 32, dict(panorama_type='EQUIRECTANGULAR', latitude_min=-1.2, latitude_max=1.4,
                                     longitude_min=-2.5, longitude_max=3.0)),
    "fisheye_equidistant": (48, 40, dict(panorama_type='FISHEYE_EQUIDISTANT', fisheye_fov=math.radians(200))),
    "fisheye_equisolid": (56, 40, dict(panorama_type='FISHEYE_EQUISOLID', fisheye_lens=8.0,
                                       fisheye_fov=math.radians(170))),
    "mirror_ball": (40, 40, dict(panorama_type='MIRRORBALL')),
    # Depth of field on a panorama: the lens normal to each ray (camera_sample_panorama).
    "fisheye_equidistant_dof": (48, 40, dict(panorama_type='FISHEYE_EQUIDISTANT', fisheye_fov=math.radians(160),
                                             dof=dict(use_dof=True, focus_distance=1.0, aperture_fstop=0.2))),
    "equiangular_cubemap_face": (40, 40, dict(panorama_type='EQUIANGULAR_CUBEMAP_FACE')),
    "fisheye_lens_polynomial": (56, 40, dict(panorama_type='FISHEYE_LENS_POLYNOMIAL', fisheye_fov=math.radians(190),
                                             **{f"fisheye_polynomial_k{i}": k for i, k in enumerate(POLY)})),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_panoramic_camera_agrees_with_cycles(bpy_kajiya, tmp_path, case):
    bpy = bpy_kajiya
    w, h, props = CASES[case]
    scene = bscenes.empty(bpy)
    cam = bscenes.camera(bpy, scene, location=(0.3, -0.4, 0.2), rotation=(1.2, 0.3, 0.5))
    cam.data.type = 'PANO'
    for k, v in props.items():
        if k == "dof":
            for dk, dv in v.items():
                setattr(cam.data.dof, dk, dv)
        else:
            setattr(cam.data, k, v)
    cam.data.clip_start = 0.01
    emissive_box(bpy, scene)
    images = render_pairs(bpy, scene, tmp_path, w, h, 128, case)
    # A relative floor of 0.5%: where a quad's edge clips a pixel, the
    # stratified samples of two seeds agree to ~1e-4 and float rounding of
    # the projection (Cycles' against ours) moves the edge by more; a wrong
    # projection moves edges by pixels, tens of percent of a block.
    z, mk, mc = block_z(images["KAJIYA", 1], images["KAJIYA", 2], images["CYCLES", 1], images["CYCLES", 2],
                        4, rel_floor=5e-3)
    threshold = sidak_z(0.01, z.size)
    worst = np.unravel_index(np.argmax(np.abs(z)), z.shape)
    assert np.abs(z).max() < threshold, (worst, mk[worst], mc[worst], z[worst], threshold)
    for img in images.values():
        assert np.all(img[..., 3] == 1.0)
    if case not in ("equirectangular", "equiangular_cubemap_face"):
        # The corners are outside the image circle: black in both.
        for img in images.values():
            assert np.all(img[[0, 0, -1, -1], [0, -1, 0, -1], :3] == 0.0)
