"""Depsgraph -> plain numpy arrays for the core. The only code that reads
Blender data; nothing of bpy crosses into the core.

`export_scene` returns an `ExportedScene` whose fields are the arguments of
`_core.Scene`, and the warnings the user should see in Blender's report.

Positions (vertices, instance translations, lights, caustic targets) are
relative to `origin`, the camera's world position, subtracted in float64
before the cast to float32 (mesh.py); the camera row stays in world space,
and the core subtracts the origin from it, and from the cameras
`Scene.with_camera` is given (the viewport's, which move without an export).
"""

import dataclasses
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..native import _core
from . import aovs, camera, curves, ids, light_linking, lights, materials, mesh, motion, world


class ExportError(Exception):
    """The scene cannot be rendered at all (e.g. no camera)."""


@dataclass
class ExportedScene:
    vertices: np.ndarray
    triangles: np.ndarray
    tri_material: np.ndarray
    normals: "np.ndarray | None"  # (T, 9) corner normals, or with normal_index (R, 3) rows they share
    materials: np.ndarray
    lights: np.ndarray
    camera: np.ndarray
    world: np.ndarray
    width: int
    height: int
    uvs: "np.ndarray | None" = None
    textures: list = field(default_factory=list)
    environment: "tuple | None" = None
    caustic_targets: "np.ndarray | None" = None
    tri_flags: "np.ndarray | None" = None
    film_transparent: bool = False
    world_hidden: int = 0  # VIS_* bits of the rays that do not see the world
    warnings: list = field(default_factory=list)
    meshes: list = field(default_factory=list)   # shared meshes and their instances (mesh.Geometry)
    instance_mesh: "np.ndarray | None" = None
    instance_transforms: "np.ndarray | None" = None
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))  # float64 world position of the arrays' 0
    programs: "tuple | None" = None  # shader programs (offsets, code), materials.MaterialRegistry.programs_arg
    light_links: "tuple | None" = None  # (tri_links, masks) uint8, only if some emitter is linked
    portals: "np.ndarray | None" = None  # light rows of the Cycles light portals, if any
    tangents: "np.ndarray | None" = None  # (T, 12), mesh.Geometry.tangents
    object_transforms: "np.ndarray | None" = None  # (K, 9) and (T,): mesh.Geometry's, for object space
    tri_transform: "np.ndarray | None" = None
    object_coords: "np.ndarray | None" = None  # mesh.Geometry's, for Generated and Object coordinates
    colors: "np.ndarray | None" = None  # mesh.Geometry.colors, for Color Attribute and Attribute nodes
    generated: "np.ndarray | None" = None  # mesh.Geometry.generated: deformed meshes' Generated coordinates
    # Only when the view layer has an index or Cryptomatte pass: Scene's tri_object, instance_object,
    # object_ids, material_ids (ids.Identities.arrays), and the Cryptomatte layers' names.
    identities: "dict | None" = None
    cryptomatte_names: "dict | None" = None
    volumes: "tuple | None" = None  # materials.MaterialRegistry.volumes_arg: only in a scene with volumes
    # View layer Light Groups: Scene's light_groups (lamp groups, triangle groups, world group, count),
    # only if the view layer has a group; and their names, in order.
    light_groups: "tuple | None" = None
    lightgroup_names: list = field(default_factory=list)
    normal_index: "np.ndarray | None" = None  # (T, 3) int32 each corner's row of normals, mesh.Geometry's

    def catcher_mode(self, shadow_catcher_pass=False):
        """How the film shows the scene's shadow catchers (film.Film's
        catcher), None without one: with the Shadow Catcher pass, the matte
        alone (and the pass), else the shadow approximated into Combined,
        over the world for an opaque film (Cycles' use_approximate_shadow_catcher
        = not the pass, always in the viewport)."""
        if self.tri_flags is None or not np.any(self.tri_flags & mesh.TRI_CATCHER):
            return None
        if shadow_catcher_pass:
            return "pass"
        return "approximate" if self.film_transparent else "approximate_world"
    # Motion blur (motion.py), only when something moves: mesh.Geometry's, and the camera's rows.
    instance_motion_steps: "np.ndarray | None" = None
    instance_motion: "np.ndarray | None" = None
    camera_motion: "np.ndarray | None" = None
    motion_blur: bool = True  # False: the motion is only for the Vector pass (motion.mode)
    shutter_table: "np.ndarray | None" = None  # motion.shutter_table, with motion blur and a curve

    def core_args(self):
        """Positional and keyword arguments of `_core.Scene`."""
        args = (self.vertices, self.triangles, self.tri_material, self.materials, self.lights,
                self.camera, self.world, self.width, self.height)
        return args, {"normals": self.normals, "uvs": self.uvs, "textures": self.textures or None,
                      "environment": self.environment, "caustic_targets": self.caustic_targets,
                      "tri_flags": self.tri_flags, "film_transparent": self.film_transparent,
                      "world_hidden": self.world_hidden, "origin": tuple(float(x) for x in self.origin),
                      "programs": self.programs, "light_links": self.light_links,
                      "portals": self.portals, "tangents": self.tangents,
                      "object_transforms": self.object_transforms, "tri_transform": self.tri_transform,
                      **({"object_coords": self.object_coords} if self.object_coords is not None else {}),
                      **({"volumes": self.volumes} if self.volumes is not None else {}),
                      **({"normal_index": self.normal_index} if self.normal_index is not None else {}),
                      **({"colors": self.colors} if self.colors is not None else {}),
                      **({"generated": self.generated} if self.generated is not None else {}),
                      **({"light_groups": self.light_groups} if self.light_groups is not None else {}),
                      **({"instance_motion_steps": self.instance_motion_steps,
                          "instance_motion": self.instance_motion} if self.instance_motion is not None else {}),
                      **({"camera_motion": self.camera_motion} if self.camera_motion is not None else {}),
                      **({"motion_blur": False} if not self.motion_blur else {}),
                      **({"shutter_table": self.shutter_table} if self.shutter_table is not None else {}),
                      **{k: v for k, v in (self.identities or {}).items() if v is not None},
                      **({"meshes": self.meshes, "instance_mesh": self.instance_mesh,
                          "instance_transforms": self.instance_transforms} if self.meshes else {})}


# Object types Kajiya does not render yet, and what the warning calls them.
_UNRENDERED_TYPES = {'VOLUME': "a Volume object (not rendered)",
                     'POINTCLOUD': "a point cloud (not rendered)"}


# View layer settings Kajiya does not honour yet: (attribute, what the
# warning calls it); a pass is named when on, a filter when off.
# The view layer's passes Kajiya does not write (it writes Cycles' light
# passes, Mist, AO, Position, Depth, Normal, UV, Object and Material Index,
# Cryptomatte and the denoising data).
_UNWRITTEN_PASSES = [(f"use_pass_{a}", n) for a, n in (
    ("shadow", "Shadow"), ("subsurface_direct", "Subsurface Direct"), ("subsurface_indirect", "Subsurface Indirect"),
    ("subsurface_color", "Subsurface Color"))]
# Passes Cycles keeps on view_layer.cycles that Kajiya does not write: the
# volume passes (a first vertex in a volume sends its light there).
_UNWRITTEN_CYCLES_PASSES = (("use_pass_volume_direct", "Volume Direct"), ("use_pass_volume_indirect", "Volume Indirect"))
# Environment and Surfaces off are applied (as Cycles' sync_view_layer:
# the world becomes its empty shader, no surface is synced).
_FILTERS = (("use_volumes", "Volumes"),)


def view_layer_problems(view_layer):
    """The view layer's passes Kajiya does not write and filters it does not
    apply, as warnings (the render goes on without them)."""
    out = []
    passes = [n for a, n in _UNWRITTEN_PASSES if getattr(view_layer, a, False)]
    passes += [n for a, n in _UNWRITTEN_CYCLES_PASSES if getattr(getattr(view_layer, "cycles", None), a, False)]
    groups = lights.layer_lightgroups(view_layer)
    if len(groups) > _core.MAX_LIGHTGROUPS:
        passes += [f"light group '{g}'" for g in groups[_core.MAX_LIGHTGROUPS:]]
    if passes:
        out.append(f"View layer '{view_layer.name}': passes not written yet: " + ", ".join(passes))
    filters = [n for a, n in _FILTERS if not getattr(view_layer, a, True)]
    if filters:
        out.append(f"View layer '{view_layer.name}': Filter off for " + ", ".join(filters)
                   + " is not applied yet (rendered as if on)")
    return out


def export_scene(engine, depsgraph, width, height, instancing=True):
    """Everything, read afresh. instancing=False flattens every instance
    (the reference the tests compare instancing against)."""
    return ExportCache(instancing).export(engine, depsgraph, width, height)


def export_camera_row(engine, depsgraph, width, height, warnings):
    scene = depsgraph.scene_eval
    cam_obj = scene.camera
    if engine is not None and getattr(engine, "camera_override", None) is not None:
        cam_obj = engine.camera_override
    if cam_obj is None:
        raise ExportError("Scene has no camera: add one and make it active (Scene > Camera)")
    return camera.export_camera(engine, scene, cam_obj.evaluated_get(depsgraph), width, height, warnings)


def _origin(cam, depsgraph):
    """The world position the export's arrays are relative to: the camera
    row's position, or, for an export without one (the viewport's, whose
    view is its own), the scene camera's, else the world's origin. float32
    values exactly (Blender's matrices are float32), so the camera row's
    translation less the origin is exact."""
    if cam is not None:
        return cam[[3, 7, 11]].astype(np.float64)
    cam_obj = depsgraph.scene_eval.camera
    if cam_obj is None:
        return np.zeros(3)
    t = np.array(cam_obj.evaluated_get(depsgraph).matrix_world, np.float64)[:3, 3]
    return t.astype(np.float32).astype(np.float64) if np.all(np.isfinite(t)) else np.zeros(3)


def _relative_lights(rows, origin):
    """Light rows with their positions less origin, in float64 before the
    cast: every kind but the sun (a direction only) has one at 4:7. The rows
    are float32 of Blender's float32 matrices, so no precision was lost
    before this subtraction."""
    if len(rows) == 0 or not np.any(origin):
        return rows
    out = rows.astype(np.float64)
    positional = out[:, 0] != _core.LIGHT_SUN
    out[positional, 4:7] -= origin
    return out.astype(np.float32)


@dataclass(eq=False)
class _Cached:
    piece: "mesh.Piece | None"   # None: no faces
    mesh_key: tuple
    slot_map: np.ndarray
    matrix: np.ndarray
    flags: int


def _instance_key(inst):
    if inst.is_instance:
        return (inst.object.original.name_full, inst.parent.original.name_full, tuple(inst.persistent_id))
    return (inst.object.original.name_full,)


class ExportCache:
    """The exported scene, kept between exports so that the next one reads
    only what changed (viewport edits; animation frames with Persistent
    Data). `export(..., incremental=True)` reads `depsgraph.updates`:

    - an object whose geometry changed is read again (to_mesh), once for
      all its instances (and every object sharing its evaluated mesh); an
      instance whose matrix or materials changed is made again from the
      cached local mesh, any other instance is reused as it is, its world-
      space arrays too if it is flattened; its ray visibility and holdout
      flags are read every time (they cost no reading);
    - the pieces are then grouped as a fresh export groups them (mesh.assemble):
      meshes several instances share go to the core once, with transforms;
    - an edited material is converted again into its own row (the
      objects' material indices stay valid);
    - lights are exported again if a light changed, the world if it changed;
    - the origin follows the camera: a flattened piece is moved again (no
      reading) when it moves, the lights and instance transforms shifted.

    The result is the same arrays a full export gives (same order), so an
    incremental frame renders exactly as a fresh render of it."""

    def __init__(self, instancing=True):
        self.instancing = instancing
        self.registry = None
        self.override_key = None
        self.changed = True  # whether the last export differs from the one before

    def export(self, engine, depsgraph, width, height, incremental=False, with_camera=True):
        """with_camera=False leaves the camera to the caller (the viewport's own)."""
        scene = depsgraph.scene_eval
        warnings = []
        cam = export_camera_row(engine, depsgraph, width, height, warnings) if with_camera else None
        origin = _origin(cam, depsgraph)
        settings = getattr(scene, "kajiya", None)
        model = settings.glossy_model if settings is not None else 'PHONG'
        glossy = {'BLINN_PHONG': materials.K.LOBE_BLINN, 'CYCLES': materials.K.LOBE_MICROFACET}.get(
            model, materials.K.LOBE_PHONG)
        view_layer = getattr(depsgraph, "view_layer", None)
        override = getattr(view_layer, "material_override", None)
        override_key = override.original.name_full if override is not None else None
        full = (not incremental or self.registry is None or glossy != self.registry.glossy_lobe
                or override_key != self.override_key)
        self.override_key = override_key
        if full:
            self.registry = materials.MaterialRegistry(warnings, glossy)
            self.local, self.local_names, self.instances = {}, {}, {}
            self.lights = self.world = self.world_key = None
            self.film_transparent = None
            changed = _Changes()
        else:
            self.registry.warnings = warnings
            changed = _Changes.of(depsgraph)
        # After the updates are read: stepping to the shutter's subframes
        # re-evaluates the depsgraph, whose updates are then only the last step's.
        moving, camera_motion, shapes = {}, None, {}
        motion_mode = motion.mode(engine, depsgraph.scene, getattr(depsgraph, "view_layer", None)) \
            if with_camera else None
        if motion_mode is not None:
            cam_obj = getattr(engine, "camera_override", None) or scene.camera
            moving, camera_motion, shapes = motion.sample_scene(
                engine, depsgraph, cam_obj, lambda: export_camera_row(engine, depsgraph, width, height, []),
                mesh.GEOMETRY_TYPES, warnings, motion_mode)
        registry = self.registry
        dirty_materials = set()
        self.changed = full
        for mat in changed.materials:
            if registry.refresh(mat):
                dirty_materials.add(registry.index(mat))
        # Local meshes are keyed by their evaluated geometry (shared by every
        # object using it), which an edit may keep (a mesh without modifiers
        # is updated in place): the names that used it say when it is stale.
        for key in [k for k, names in self.local_names.items() if names & changed.geometry]:
            del self.local[key], self.local_names[key]
        problems = mesh.Problems()
        instances, pieces, memo = {}, [], {}
        lights_stale = self.lights is None or changed.lights
        light_instances = []
        # Light linking: every emitter's collections, read each export (no
        # reading of geometry), and the object of each piece.
        emitters, piece_names, piece_groups = {}, [], []
        identities = ids.Identities() if ids.wanted(view_layer) else None
        uv_pass = bool(getattr(view_layer, "use_pass_uv", False))
        unmodelled = {}  # object name -> what of it is not rendered: one warning each
        # View Layer > Filter > Surfaces off: no mesh, curve or text is rendered (lamps are).
        use_solid = getattr(view_layer, "use_solid", True) if view_layer is not None else True
        # Filter > Curves off: no strands (Curves objects, particle hair), as Cycles' sync_hair.
        use_strand = getattr(view_layer, "use_strand", True) if view_layer is not None else True
        for inst in depsgraph.object_instances:
            obj = inst.object
            if obj.type in mesh.GEOMETRY_TYPES and not use_solid:
                continue
            if obj.type == 'CURVES' and not use_strand:
                continue
            if obj.type not in mesh.GEOMETRY_TYPES and obj.type != 'CURVES':
                if obj.type == 'LIGHT':
                    emitters[obj.original.name_full] = light_linking.object_collections(obj)
                    if lights_stale:
                        light_instances.append(lights.light_instance(inst))
                elif obj.type in _UNRENDERED_TYPES:
                    unmodelled.setdefault(obj.name, [_UNRENDERED_TYPES[obj.type]])
                continue
            # An emitter's Show Emitter off (show_self) hides its faces, not
            # its hair (show_particles), as Cycles' sync_object.
            show_self = bool(getattr(inst, "show_self", True)) or obj.type == 'CURVES'
            show_hair = use_strand and (obj.type == 'CURVES' or bool(getattr(inst, "show_particles", True)))
            obj_hair = show_hair and (obj.type == 'CURVES' or bool(curves.hair_systems(obj)))
            if not show_self and not obj_hair:
                continue
            key = _instance_key(inst)
            while key in instances:  # two instances Blender names alike: tell them apart by order
                key += (None,)
            mkey, slot_map, want_uvs = mesh.mesh_key(obj, registry, override, show_hair,
                                                   getattr(depsgraph, "mode", 'RENDER') == 'RENDER', show_self)
            textured = want_uvs
            if uv_pass:  # the UV pass reads every mesh's UVs, textured or not (and keeps what else is read)
                want_uvs = dataclasses.replace(want_uvs, uvs=True)
                mkey = (mkey[0], want_uvs)
            if obj.name not in unmodelled:
                emissive = any(registry.is_emissive(int(i)) for i in slot_map)
                unmodelled[obj.name] = mesh.unmodelled(obj, emissive)
                if emissive:
                    emitters[obj.original.name_full] = light_linking.object_collections(obj)
            if mkey not in self.local:
                self.local[mkey] = mesh._read_mesh(obj, want_uvs)
                self.local_names[mkey] = set()
            names = self.local_names[mkey]
            if ('OBJECT', obj.original.name_full) not in names:  # once an object, not once an instance
                names |= mesh.mesh_names(obj)
            local = self.local[mkey]
            matrix = np.array(inst.matrix_world, np.float64)
            flags = mesh.instance_flags(inst, view_layer)
            if not problems.note(obj, slot_map, textured, local, override):
                local = None
            old = self.instances.get(key)
            if (old is None or old.mesh_key != mkey or not np.array_equal(old.matrix, matrix)
                    or not np.array_equal(old.slot_map, slot_map) or ('OBJECT', obj.original.name_full) in changed.geometry
                    or (inst.is_instance and ('OBJECT', inst.parent.original.name_full) in changed.geometry)
                    or (old.piece.local if old.piece is not None else None) is not local
                    or (old.piece is not None and old.piece.object_space  # Object Info's colour, index
                        and (old.piece.info != mesh.object_info(obj, inst.random_id if inst.is_instance else 0)
                             or old.piece.dupli != mesh.instancer_coords(inst)))
                    or dirty_materials.intersection(slot_map.tolist())):
                piece = None if local is None else \
                    mesh.instance_piece(obj, matrix, registry, mkey, slot_map, local, memo, override,
                                        inst.random_id if inst.is_instance else 0, mesh.instancer_coords(inst))
                old = _Cached(piece, mkey, slot_map, matrix, flags)
                self.changed = True
            elif old.flags != flags:
                old.flags = flags
                self.changed = True
            if old.piece is not None:
                old.piece.flags = flags
                pieces.append(old.piece)
                piece_names.append(obj.original.name_full)
                piece_groups.append(lights.instance_lightgroup(inst))
                if identities is not None:
                    old.piece.object_id = identities.object_row(obj, old.piece.local.has_uv_map)
                    identities.note_materials(mesh.slot_materials(obj, override), slot_map)
            instances[key] = old
        self.changed |= dirty_materials != set() or instances.keys() != self.instances.keys()
        self.instances = instances
        used = {c.mesh_key for c in instances.values()}
        self.local = {k: v for k, v in self.local.items() if k in used}
        self.local_names = {k: v for k, v in self.local_names.items() if k in used}
        problems.warn(warnings)
        for name, what in unmodelled.items():
            if what:
                warnings.append(f"Object '{name}': not supported yet: " + "; ".join(what))
        motion.apply(instances, moving, shapes, warnings)
        # The original scene's: an edit of an add-on's settings leaves scene_eval's stale.
        curves_settings = getattr(getattr(depsgraph, "scene", scene), "cycles_curves", None)
        curve_shape = curves.SHAPES.get(getattr(curves_settings, "shape", 'THICK'), 0)
        self.changed |= curve_shape != getattr(self, "curve_shape", curve_shape)
        self.curve_shape = curve_shape
        if view_layer is not None:
            warnings += view_layer_problems(view_layer)
        links = light_linking.scene_links([(n, r, b) for n, (r, b) in emitters.items()], warnings)
        for p, name in zip(pieces, piece_names):
            link = links.of(name) if links is not None else (0, 0, 0)
            self.changed |= p.link != link
            p.link = link
        still = sorted({n for p, n in zip(pieces, piece_names)
                        if (p.motion is not None or p.deform is not None) and not mesh.can_move(p)})
        if still:
            warnings.append("Motion blur of holdout, shadow-catcher, light-linked, partly ray-visible, colour-attribute "
                            "or deformed Generated-textured objects is not modelled yet (rendered at the frame's time): " + ", ".join(f"'{n}'" for n in still[:10]))
        # A one-off export keeps no world-space copies of its pieces.
        geo = mesh.assemble(pieces, self.instancing, origin, curve_shape, keep_flat=incremental)
        lost = sorted({n for p, n in zip(pieces, piece_names) if p in geo.curve_problems})
        if lost:
            warnings.append("Hair of emissive, holdout, shadow-catcher, light-linked or partly ray-visible objects "
                            "renders as ordinary hair (those settings are not modelled on curves yet): "
                            + ", ".join(f"'{n}'" for n in lost[:10]))
        film_transparent = bool(scene.render.film_transparent)
        self.changed |= film_transparent != self.film_transparent
        self.film_transparent = film_transparent
        if lights_stale:
            self.light_names, self.light_group_names, portals = [], [], []
            self.lights = lights.export_lights(light_instances, warnings, self.light_names, portals,
                                               self.light_group_names)
            self.portals = np.array(portals, np.float32).reshape(-1, _core.LIGHT_FLOATS) if portals else None
            self.changed = True
        light_rows, light_links = _relative_lights(self.lights, origin), None
        if links is not None:
            # A lamp's entry rides in its row's flags (lights.h).
            entries = np.array([links.emitter.get(n, 0) for n in self.light_names], np.float32)
            light_rows = light_rows.copy()
            light_rows[:, 16] += 256.0 * entries
            tri_links = geo.tri_links if geo.tri_links is not None else np.zeros((len(geo.tri_material), 3), np.uint8)
            light_links = (np.ascontiguousarray(tri_links, np.uint8).ravel(), links.masks_array().view(np.uint8).ravel())
        links_key = None if links is None else (tuple(links.masks), tuple(sorted(links.emitter.items())))
        self.changed |= links_key != getattr(self, "links_key", None)
        self.links_key = links_key
        # A view layer's World Override replaces the scene's world (Cycles' sync_world).
        scene_world = getattr(view_layer, "world_override", None) or scene.world
        world_key = scene_world.original.name_full if scene_world is not None else None
        if self.world is None or self.world_key != world_key or changed.world:
            self.world = world.export_world(scene_world, warnings) + (world.world_hidden(scene_world),
                                                                     world.world_volume(scene_world, warnings))
            self.world_key = world_key
            self.changed = True
        world_rgb, environment, world_hidden, world_fog = self.world
        use_sky = getattr(view_layer, "use_sky", True) if view_layer is not None else True
        self.changed |= (use_sky, use_solid) != getattr(self, "filter_key", (True, True))
        self.filter_key = (use_sky, use_solid)
        if not use_sky:
            # Filter > Environment off: the world is Cycles' empty shader, black to every ray.
            world_rgb, environment = np.zeros(3, np.float32), None
        group_names = lights.layer_lightgroups(view_layer)[:_core.MAX_LIGHTGROUPS]
        light_groups = None
        if group_names:
            light_groups = _light_groups(group_names, self.light_group_names, geo, dict(zip(map(id, pieces), piece_groups)),
                                         lights.lightgroup(scene_world))
        id_arrays = names = None
        if identities is not None:
            id_arrays = identities.arrays(len(registry.rows), geo.flat_pieces, geo.instance_pieces,
                                          aovs.fit(aovs.layer_aovs(view_layer), warnings), warnings,
                                          registry.programs)
            used = np.unique(np.concatenate([p.tri_material for p in pieces])) if pieces else ()
            names = identities.manifests(int(m) for m in used)
        return ExportedScene(
            vertices=geo.vertices, triangles=geo.triangles, tri_material=geo.tri_material,
            normals=geo.normals, normal_index=geo.normal_index, materials=registry.array(), lights=light_rows, camera=cam,
            world=world_rgb, width=width, height=height, uvs=geo.uvs, textures=registry.textures.images,
            environment=environment, caustic_targets=geo.caustic_targets, tri_flags=geo.tri_flags,
            film_transparent=film_transparent, world_hidden=world_hidden, warnings=warnings,
            meshes=geo.meshes, instance_mesh=geo.instance_mesh, instance_transforms=geo.instance_transforms,
            origin=origin,
            programs=registry.programs_arg(), light_links=light_links,
            portals=_relative_lights(self.portals, origin) if self.portals is not None else None,
            tangents=geo.tangents, object_transforms=geo.object_transforms,
            tri_transform=geo.tri_transform, object_coords=geo.object_coords, identities=id_arrays, cryptomatte_names=names,
            volumes=registry.volumes_arg(world_fog, pieces, origin),
            colors=geo.colors, generated=geo.generated,
            light_groups=light_groups, lightgroup_names=group_names,
            instance_motion_steps=geo.instance_motion_steps, instance_motion=geo.instance_motion,
            camera_motion=camera_motion, motion_blur=motion_mode == 'BLUR',
            shutter_table=motion.shutter_table(depsgraph.scene) if motion_mode == 'BLUR' and
            (camera_motion is not None or geo.instance_motion is not None
             or any(p.deform is not None for p in geo.instance_pieces)) else None,
        )


def _light_groups(group_names, lamp_groups, geo, piece_groups, world_group):
    """Scene's light_groups: each lamp row's group index and each world
    triangle's (its object's, else its instancer's; emissive objects are
    never instanced, so every emitter is a world triangle), 255 for none, as
    Cycles keeps a name that is not one of the view layer's groups out of
    every group."""
    index = {n: i for i, n in enumerate(group_names)}
    lamps = np.array([index.get(g, 255) for g in lamp_groups], np.uint8)
    tris = [np.full(len(p.tri_material), index.get(piece_groups.get(id(p), ""), 255), np.uint8)
            for p in geo.flat_pieces]
    tris = np.ascontiguousarray(np.concatenate(tris)) if tris else np.zeros(0, np.uint8)
    return lamps, tris, index.get(world_group, 255), len(group_names)


@dataclass
class _Changes:
    """What depsgraph.updates says changed, by original name."""
    geometry: set = field(default_factory=set)     # objects and object data: (id_type, name)
    materials: list = field(default_factory=list)  # evaluated materials
    lights: bool = False
    world: bool = False

    @classmethod
    def of(cls, depsgraph):
        c = cls()
        for u in depsgraph.updates:
            ident = u.id
            # By type and name: an object and its mesh are often named alike.
            name = (ident.id_type, getattr(ident, "original", ident).name_full)
            if isinstance(ident, bpy.types.Object):
                if ident.type == 'LIGHT':
                    c.lights = True
                elif u.is_updated_geometry:
                    c.geometry.add(name)
            elif isinstance(ident, bpy.types.Light):
                c.lights = True
            elif isinstance(ident, bpy.types.Material):
                c.materials.append(ident)
            elif isinstance(ident, bpy.types.World):
                c.world = True
            elif isinstance(ident, bpy.types.ID) and u.is_updated_geometry:
                c.geometry.add(name)  # a mesh, curve, ... datablock
        return c
