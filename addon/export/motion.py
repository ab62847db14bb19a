"""Motion blur as Cycles syncs it (intern/cycles/blender/sync.cpp,
object.cpp, camera.cpp): with Render > Motion Blur on, in a final render,
each object whose Motion Blur is on gets its transform at 2^steps + 1 times
spread evenly over the shutter (Cycles' object_motion_steps), read by
stepping the depsgraph to subframes and back; so does the camera. With
Motion Blur off and the Vector pass on, every object and the camera get the
previous, current and next frame's, for the pass alone (mode()). A
transform that does not change over the shutter is no motion.

Deformation motion as Cycles' sync_mesh_motion (blender/mesh.cpp): with an
object's Motion Blur > Deformation on and its mesh deformed (modifiers,
shape keys), its vertices (and corner normals) are read at the same steps;
they are the mesh's motion only if some vertex moves and the vertex count
is the frame's at every step (else Cycles drops it, and the export warns
naming the object)."""

import math

import numpy as np


def object_steps(obj, parent=None):
    """Cycles' object_motion_steps: 0 without motion, else 2^steps + 1
    (one at the frame's time); an instance also needs its instancer's."""
    s = getattr(obj, "kajiya", None)
    if s is None or not s.use_motion_blur:
        return 0
    steps = max(1, int(s.motion_steps))
    if parent is not None and parent != obj:
        p = getattr(parent, "kajiya", None)
        if p is not None and not p.use_motion_blur:
            return 0
        if p is not None:
            steps = max(steps, int(p.motion_steps))
    return (2 << (steps - 1)) + 1


def shutter_position(scene):
    """Start, Center or End: scene.render's in Blender 4.2 and later, Cycles'
    scene settings before."""
    pos = getattr(scene.render, "motion_blur_position", None)
    if pos is None:
        pos = getattr(getattr(scene, "cycles", None), "motion_blur_position", 'CENTER')
    return pos


def step_offsets(scene, n, pass_only=False):
    """The n step times, in frames relative to the current frame (Cycles'
    motion_time with the shutter's position); for the Vector pass alone the
    previous and next frames (Cycles' shutter time 2 for MOTION_PASS)."""
    if pass_only:
        return [2.0 * (i / (n - 1) - 0.5) for i in range(n)]
    shutter = float(scene.render.motion_blur_shutter)
    centre = {'START': 0.5, 'END': -0.5}.get(shutter_position(scene), 0.0) * shutter
    return [centre + shutter * (i / (n - 1) - 0.5) for i in range(n)]


def mode(engine, scene, view_layer):
    """Cycles' Scene::need_motion in a final render: 'BLUR' with Motion
    Blur on, else 'PASS' with the Vector pass on (every object's and the
    camera's transforms at the previous, current and next frame, for the
    pass alone), else None."""
    if getattr(engine, "is_preview", True) or not hasattr(engine, "frame_set"):
        return None
    # A view layer's Filter > Use Motion Blur off turns it off there (Cycles' sync_integrator).
    if (scene.render.use_motion_blur and float(scene.render.motion_blur_shutter) > 0.0
            and getattr(view_layer, "use_motion_blur", True)):
        return 'BLUR'
    if view_layer is not None and getattr(view_layer, "use_pass_vector", False):
        return 'PASS'
    return None


def problems(scene):
    """Shutter settings Kajiya does not model, as warnings."""
    out = []
    cyc = getattr(scene, "cycles", None)
    if cyc is not None and getattr(cyc, "rolling_shutter_type", 'NONE') != 'NONE':
        out.append("Motion blur: Rolling Shutter is not modelled yet (a global shutter is rendered)")
    return out


# Cycles' SHUTTER_TABLE_SIZE and RAMP_TABLE_SIZE.
TABLE_SIZE = 256


def shutter_table(scene):
    """The Shutter Curve's inverse CDF (Cycles' Camera::shutter_table: the
    curve sampled at 256 times, its integral inverted), float32; None for a
    flat curve (a box shutter) or one with no area."""
    mapping = getattr(scene.render, "motion_blur_shutter_curve", None)
    if mapping is None or _flat_curve(mapping):
        return None
    mapping.initialize()
    curve = mapping.curves[0]
    x = np.linspace(0.0, 1.0, TABLE_SIZE)
    f = np.maximum([mapping.evaluate(curve, float(t)) for t in x], 0.0)
    cdf = np.concatenate([[0.0], np.cumsum((f[1:] + f[:-1]) / 2)])
    if not cdf[-1] > 0.0:
        return None
    table = np.interp(np.linspace(0.0, 1.0, TABLE_SIZE), cdf / cdf[-1], x)
    return np.ascontiguousarray(np.clip(np.maximum.accumulate(table), 0.0, 1.0), np.float32)


def _flat_curve(mapping):
    try:
        points = mapping.curves[0].points
        return all(abs(p.location[1] - 1.0) < 1e-6 for p in points)
    except (AttributeError, IndexError):
        return True


def wanted(depsgraph, geometry_types, pass_only=False):
    """{instance key: steps} of the objects and lights with motion on (every
    object, 3 steps, for the Vector pass alone, as Cycles' sync_object),
    {key: object name} of the deforming ones among them with Deformation
    on (modifiers, shape keys; not for the Vector pass alone) and the keys
    of the lights."""
    from . import _instance_key
    from .mesh import _deformed
    out, deforming, seen, lamps = {}, {}, set(), set()
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type not in geometry_types and obj.type != 'LIGHT':
            continue
        key = _keyed(_instance_key(inst), seen)
        n = 3 if pass_only else \
            object_steps(obj.original, inst.parent.original if inst.is_instance and inst.parent else None)
        if n:
            out[key] = n
            if obj.type == 'LIGHT':
                lamps.add(key)
            s = getattr(obj.original, "kajiya", None)
            if obj.type != 'LIGHT' and not pass_only and s is not None and s.use_deform_motion and _deformed(obj):
                deforming[key] = obj.name
    return out, deforming, lamps


def _keyed(key, seen):
    while key in seen:  # as the export tells alike-named instances apart
        key += (None,)
    seen.add(key)
    return key


def sample(engine, depsgraph, wanted, camera_steps, camera_row, types, pass_only=False, deform=()):
    """wanted: {instance key: steps}; returns ({key: (steps, 4, 4) float64},
    camera (steps, 12) float32 or None, {key: [mesh.read_shape at each
    step]} of the keys in deform). camera_row() reads the camera row at
    the depsgraph's current time; types: the object types wanted's keys
    were counted over. The frame is restored afterwards: one evaluation a
    step, shared by the transforms and the shapes."""
    from . import _instance_key  # the export's own instance naming
    from .mesh import read_shape
    scene = depsgraph.scene
    frame, subframe = scene.frame_current, scene.frame_subframe
    counts = sorted(set(wanted.values()) | ({camera_steps} if camera_steps else set()))
    times = sorted({round(o, 9) for n in counts for o in step_offsets(scene, n, pass_only)})
    at, shapes = {}, {}
    cams = {}
    try:
        for off in times:
            t = frame + subframe + off
            f = math.floor(t)
            engine.frame_set(int(f), float(t - f))
            seen = set()
            for inst in depsgraph.object_instances:
                if inst.object.type not in types:
                    continue
                key = _keyed(_instance_key(inst), seen)
                if key in wanted:
                    at[key, off] = np.array(inst.matrix_world, np.float64)
                if key in deform:
                    shapes[key, off] = read_shape(inst.object)
            if camera_steps:
                cams[off] = np.asarray(camera_row()[:12], np.float32)
    finally:
        engine.frame_set(int(frame), float(subframe))
    motion = {}
    for key, n in wanted.items():
        ms = [at.get((key, round(o, 9))) for o in step_offsets(scene, n, pass_only)]
        if any(m is None for m in ms):
            continue  # not there at every step: rendered at the frame's time
        ms = np.stack(ms)
        if not np.allclose(ms, ms[0], rtol=0.0, atol=1e-9 * max(1.0, np.abs(ms).max())):
            motion[key] = ms
    camera = None
    if camera_steps:
        rows = np.stack([cams[round(o, 9)] for o in step_offsets(scene, camera_steps, pass_only)])
        if not np.array_equal(rows, rows[:1].repeat(len(rows), 0)):
            camera = np.ascontiguousarray(rows, np.float32)
    shaped = {}
    for key in deform:
        got = [shapes.get((key, round(o, 9))) for o in step_offsets(scene, wanted[key], pass_only)]
        shaped[key] = None if any(g is None for g in got) else got
    return motion, camera, shaped


def sample_scene(engine, depsgraph, cam_obj, camera_row, geometry_types, warnings, how='BLUR'):
    """The shutter's transforms of everything that moves: ({key: (n, 4, 4)},
    camera (n, 12) or None), with the warnings for what is not modelled.
    how: mode()'s."""
    scene = depsgraph.scene
    pass_only = how == 'PASS'
    if not pass_only:
        warnings += problems(scene)
    types = set(geometry_types) | ({'LIGHT'} if not pass_only else set())
    want, deforming, lamps = wanted(depsgraph, types, pass_only)
    cam_steps = (3 if pass_only else object_steps(cam_obj.original)) if cam_obj is not None else 0
    if not want and not cam_steps:
        return {}, None, {}
    moving, camera, shapes = sample(engine, depsgraph, want, cam_steps, camera_row, types, pass_only, deforming)
    moved_lamps = sorted({k[0] for k in moving if k in lamps})
    if moved_lamps:
        # Cycles syncs a light at the frame's transform alone (blender/object.cpp's
        # sync_object skips lights at the motion steps): checked in bpy 5.0.1, a
        # moving lamp's render is the same with Motion Blur on and off.
        warnings.append("Motion blur of lights: a moving light is rendered at the frame's place, as Cycles renders "
                        "it: " + ", ".join(f"'{n}'" for n in moved_lamps[:10]))
    moving = {k: m for k, m in moving.items() if k not in lamps}
    return moving, camera, {k: (deforming[k], s) for k, s in shapes.items()}


def deformation(local, shapes):
    """A piece's deform (mesh.Piece.deform) from its shapes at the steps
    (mesh.read_shape's), for its frame's local mesh: None if no vertex
    moves; 'topology' if a step's vertex count is not the frame's (Cycles
    then renders the frame's shape). Normals move only where a step's
    triangles are the frame's (else the frame's normals are kept)."""
    if shapes is None or any(s[0].shape != local.co.shape for s in shapes):
        return 'topology'
    co = np.stack([s[0] for s in shapes])
    if np.array_equal(co, np.broadcast_to(local.co, co.shape)):
        return None
    normals = None
    if local.corner_normals is not None and all(
            s[2] is not None and s[2].shape == local.corner_normals.shape and np.array_equal(s[1], local.tris)
            for s in shapes):
        normals = np.stack([s[2] for s in shapes])
    return co, normals


def apply(instances, moving, shapes=None, warnings=None):
    """Sets each cached instance's piece motion (None when still) and
    deformation (shapes: sample_scene's), warning of the deforming objects
    whose topology changes over the shutter."""
    changed = []
    for key, entry in instances.items():
        if entry.piece is not None:
            entry.piece.motion = moving.get(key)
            deform = None
            if shapes and key in shapes:
                name, steps = shapes[key]
                deform = deformation(entry.piece.local, steps)
                if isinstance(deform, str):
                    if name not in changed:
                        changed.append(name)
                    deform = None
            entry.piece.deform = deform
    if changed and warnings is not None:
        warnings.append("Deformation motion blur: the mesh's vertex count changes over the shutter (rendered at the "
                        "frame's shape, as Cycles does): " + ", ".join(f"'{n}'" for n in sorted(changed)[:10])
                        + (" ..." if len(changed) > 10 else ""))
