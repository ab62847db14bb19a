"""The camera, as Cycles reads it (intern/cycles/blender/camera.cpp)."""

import math

import numpy as np


def viewplane(sensor_fit, sensor_width, sensor_height, lens, shift_x, shift_y, xratio, yratio,
              zoom=1.0, offset=(0.0, 0.0)):
    """Viewplane (left, right, bottom, top) at distance 1 from the pinhole.

    Cycles' blender_camera_viewplane: the fitted axis spans +-aspectratio and
    the other +-1, scaled by tan(fov/2) = sensor / (2 lens aspectratio);
    shift moves it by 2 aspectratio shift, in the same units. The viewport
    zooms the plane (not the shift) and moves it by its camera-view offset,
    4 offset xaspect (yaspect) in those units.
    """
    if sensor_fit == 'AUTO':
        horizontal = xratio > yratio
        sensor = sensor_width
    elif sensor_fit == 'HORIZONTAL':
        horizontal, sensor = True, sensor_width
    else:
        horizontal, sensor = False, sensor_height
    if horizontal:
        aspect = xratio / yratio
        xaspect, yaspect = aspect, 1.0
    else:
        aspect = yratio / xratio
        xaspect, yaspect = 1.0, aspect
    dx = 2.0 * aspect * shift_x + 4.0 * offset[0] * xaspect
    dy = 2.0 * aspect * shift_y + 4.0 * offset[1] * yaspect
    tan_half = 0.5 * sensor / lens / aspect
    return ((-xaspect * zoom + dx) * tan_half, (xaspect * zoom + dx) * tan_half,
            (-yaspect * zoom + dy) * tan_half, (yaspect * zoom + dy) * tan_half)


PERSPECTIVE, ORTHOGRAPHIC, PANORAMA = 0, 1, 2
# camera.h's PANORAMA_*, by Blender's panorama_type.
PANORAMA_TYPES = {'EQUIRECTANGULAR': 0, 'FISHEYE_EQUIDISTANT': 1, 'FISHEYE_EQUISOLID': 2, 'MIRRORBALL': 3,
                  'FISHEYE_LENS_POLYNOMIAL': 4, 'EQUIANGULAR_CUBEMAP_FACE': 5}
CAMERA_FLOATS = 38


def _panorama(cam, xratio, yratio, warnings):
    """camera.h's floats 24..37 for a panoramic camera: type, fisheye fov
    and lens, the sensor fitted to the render (Cycles' blender_camera_sync),
    the equirectangular range (scene/camera.cpp), the lens polynomial."""
    kind = getattr(cam, "panorama_type", None)
    if kind is None:
        # Blender before 4.x kept the panorama on cam.cycles.
        kind = getattr(getattr(cam, "cycles", None), "panorama_type", 'FISHEYE_EQUISOLID')
    src = cam if hasattr(cam, "fisheye_fov") else getattr(cam, "cycles", cam)
    if kind not in PANORAMA_TYPES:
        warnings.append(f"Camera '{cam.name}': {kind.lower().replace('_', ' ')} panorama is not supported, "
                        "rendered as fisheye equisolid")
        kind = 'FISHEYE_EQUISOLID'
    fit = cam.sensor_fit
    horizontal = xratio > yratio if fit == 'AUTO' else fit == 'HORIZONTAL'
    size = cam.sensor_height if fit == 'VERTICAL' else cam.sensor_width
    sw, sh = (size, size * yratio / xratio) if horizontal else (size * xratio / yratio, size)
    lat0, lat1 = getattr(src, "latitude_min", -0.5 * math.pi), getattr(src, "latitude_max", 0.5 * math.pi)
    lon0, lon1 = getattr(src, "longitude_min", -math.pi), getattr(src, "longitude_max", math.pi)
    poly = [getattr(src, f"fisheye_polynomial_k{i}", 0.0) for i in range(5)]
    return [PANORAMA_TYPES[kind], getattr(src, "fisheye_fov", math.pi), getattr(src, "fisheye_lens", 10.5), sw, sh,
            lon0 - lon1, -lon0, lat0 - lat1, -lat0 + 0.5 * math.pi, *poly]


def export_camera(engine, scene, cam_obj, width, height, warnings, view=None):
    """24 floats: 3x4 camera-to-world (unit axes), viewplane l r b t, clip
    start, end, type, aperture radius, focal distance, blades, blade
    rotation, aperture ratio (camera.h); 38 with a panorama's.

    view: (zoom, offset) of a viewport looking through the camera: the
    region of width x height, not the render, fits the sensor (Cycles'
    blender_camera_viewplane with the region's size), zoomed and offset to
    where Blender draws the camera frame."""
    cam = cam_obj.data
    kind, aperture, focal, blades, rotation, ratio = PERSPECTIVE, 0.0, 1.0, 0, 0.0, 1.0
    if cam_obj.type != 'CAMERA':
        warnings.append(f"Camera '{cam_obj.name}' is a {cam_obj.type.lower()} object: "
                        "rendering from it with a 50 mm lens")
        lens, sensor_fit, sw, sh, sx, sy, clip = 50.0, 'AUTO', 36.0, 24.0, 0.0, 0.0, (0.1, 1000.0)
    else:
        lens, sensor_fit = cam.lens, cam.sensor_fit
        sw, sh, clip = cam.sensor_width, cam.sensor_height, (cam.clip_start, cam.clip_end)
        sx = engine.camera_shift_x(cam_obj) if engine is not None else cam.shift_x
        sy = cam.shift_y
        if cam.type == 'ORTHO':
            # An orthographic view plane is the perspective one with the
            # sensor replaced by ortho_scale at unit "lens" (same fit, shift).
            kind, lens, sw, sh = ORTHOGRAPHIC, 1.0, cam.ortho_scale, cam.ortho_scale
        elif cam.type == 'PANO':
            kind = PANORAMA
        elif cam.type != 'PERSP':
            warnings.append(f"Camera '{cam.name}': {cam.type.lower()} projection is not supported yet, "
                            "rendered as perspective")
        if cam.dof.use_dof:
            # Cycles' aperture radius (blender/camera.cpp), in scene units.
            fstop = max(cam.dof.aperture_fstop, 1e-5)
            aperture = 1.0 / (2.0 * fstop) if kind == ORTHOGRAPHIC else cam.lens * 1e-3 / (2.0 * fstop)
            focal = _focal_distance(cam_obj)
            blades, rotation, ratio = cam.dof.aperture_blades, cam.dof.aperture_rotation, cam.dof.aperture_ratio
    if view is None:
        rd = scene.render
        xratio, yratio, zoom, offset = width * rd.pixel_aspect_x, height * rd.pixel_aspect_y, 1.0, (0.0, 0.0)
    else:
        (zoom, offset), xratio, yratio = view, width, height
    pano = []
    if kind == PANORAMA:
        # The panorama's [0,1]^2 image, moved by the shift (Cycles'
        # blender_camera_viewplane); a viewport shows all of it.
        rd = scene.render
        pano = _panorama(cam, rd.resolution_x * rd.pixel_aspect_x, rd.resolution_y * rd.pixel_aspect_y, warnings)
        plane = (sx, 1.0 + sx, sy, 1.0 + sy)
    else:
        plane = viewplane(sensor_fit, sw, sh, lens, sx, sy, xratio, yratio, zoom=zoom, offset=offset)
    matrix = engine.camera_model_matrix(cam_obj) if engine is not None else cam_obj.matrix_world
    m = np.array(matrix, dtype=np.float64)
    rot = m[:3, :3]
    norms = np.linalg.norm(rot, axis=0)
    if not np.all(np.isfinite(m)) or np.any(norms == 0):
        warnings.append(f"Camera '{cam_obj.name}' has a degenerate transform: using the identity")
        rot, norms, m = np.eye(3), np.ones(3), np.eye(4)
    rot = rot / norms
    out = np.empty(CAMERA_FLOATS if pano else 24, np.float32)
    out[:12] = np.hstack([rot, m[:3, 3:4]]).ravel()
    out[12:16] = plane
    out[16:18] = clip
    out[18:24] = (kind, aperture, focal, blades, rotation, ratio)
    out[24:] = pano
    return out


def _focal_distance(cam_obj):
    """Distance to the plane of focus along the view axis: the focus
    object's, else the focus distance (Cycles' blender_camera_focal_distance)."""
    dof = cam_obj.data.dof
    if dof.focus_object is not None:
        m = np.array(cam_obj.matrix_world)
        view = -m[:3, 2] / np.linalg.norm(m[:3, 2])
        target = np.array(dof.focus_object.matrix_world.translation)
        return max(abs(float(view @ (target - m[:3, 3]))), 1e-5)
    return max(dof.focus_distance, 1e-5)

