"""The camera, as Cycles reads it (intern/cycles/blender/camera.cpp)."""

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


PERSPECTIVE, ORTHOGRAPHIC = 0, 1


def export_camera(engine, scene, cam_obj, width, height, warnings, view=None):
    """24 floats: 3x4 camera-to-world (unit axes), viewplane l r b t, clip
    start, end, type, aperture radius, focal distance, blades, blade
    rotation, aperture ratio (camera.h).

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
    plane = viewplane(sensor_fit, sw, sh, lens, sx, sy, xratio, yratio, zoom=zoom, offset=offset)
    matrix = engine.camera_model_matrix(cam_obj) if engine is not None else cam_obj.matrix_world
    m = np.array(matrix, dtype=np.float64)
    rot = m[:3, :3]
    norms = np.linalg.norm(rot, axis=0)
    if not np.all(np.isfinite(m)) or np.any(norms == 0):
        warnings.append(f"Camera '{cam_obj.name}' has a degenerate transform: using the identity")
        rot, norms, m = np.eye(3), np.ones(3), np.eye(4)
    rot = rot / norms
    out = np.empty(24, np.float32)
    out[:12] = np.hstack([rot, m[:3, 3:4]]).ravel()
    out[12:16] = plane
    out[16:18] = clip
    out[18:24] = (kind, aperture, focal, blades, rotation, ratio)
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

