"""Depsgraph -> plain numpy arrays for the core. The only code that reads
Blender data; nothing of bpy crosses into the core.

`export_scene` returns an `ExportedScene` whose fields are the arguments of
`_core.Scene`, and the warnings the user should see in Blender's report.
"""

from dataclasses import dataclass, field

import bpy
import numpy as np

from . import camera, lights, materials, mesh, world


class ExportError(Exception):
    """The scene cannot be rendered at all (e.g. no camera)."""


@dataclass
class ExportedScene:
    vertices: np.ndarray
    triangles: np.ndarray
    tri_material: np.ndarray
    normals: "np.ndarray | None"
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
    warnings: list = field(default_factory=list)

    def core_args(self):
        """Positional and keyword arguments of `_core.Scene`."""
        args = (self.vertices, self.triangles, self.tri_material, self.materials, self.lights,
                self.camera, self.world, self.width, self.height)
        return args, {"normals": self.normals, "uvs": self.uvs, "textures": self.textures or None,
                      "environment": self.environment, "caustic_targets": self.caustic_targets}


def export_scene(engine, depsgraph, width, height):
    """Everything, read afresh."""
    return ExportCache().export(engine, depsgraph, width, height)


def export_camera_row(engine, depsgraph, width, height, warnings):
    scene = depsgraph.scene_eval
    cam_obj = scene.camera
    if engine is not None and getattr(engine, "camera_override", None) is not None:
        cam_obj = engine.camera_override
    if cam_obj is None:
        raise ExportError("Scene has no camera: add one and make it active (Scene > Camera)")
    return camera.export_camera(engine, scene, cam_obj.evaluated_get(depsgraph), width, height, warnings)


@dataclass
class _Cached:
    piece: "mesh.Piece | None"
    mesh_key: tuple
    slot_map: np.ndarray
    matrix: np.ndarray


def _instance_key(inst):
    if inst.is_instance:
        return (inst.object.original.name_full, inst.parent.original.name_full, tuple(inst.persistent_id))
    return (inst.object.original.name_full,)


class ExportCache:
    """The exported scene, kept between exports so that the next one reads
    only what changed (viewport edits; animation frames with Persistent
    Data). `export(..., incremental=True)` reads `depsgraph.updates`:

    - an object whose geometry changed is read again (to_mesh), once for
      all its instances; an instance whose matrix or materials changed is
      moved to world space again from the cached local mesh, any other
      instance is reused as it is;
    - an edited material is converted again into its own row (the
      objects' material indices stay valid);
    - lights are exported again if a light changed, the world if it changed.

    The result is the same arrays a full export gives (same order), so an
    incremental frame renders exactly as a fresh render of it."""

    def __init__(self):
        self.registry = None
        self.changed = True  # whether the last export differs from the one before

    def export(self, engine, depsgraph, width, height, incremental=False, with_camera=True):
        """with_camera=False leaves the camera to the caller (the viewport's own)."""
        scene = depsgraph.scene_eval
        warnings = []
        cam = export_camera_row(engine, depsgraph, width, height, warnings) if with_camera else None
        settings = getattr(scene, "kajiya", None)
        glossy = materials.K.LOBE_BLINN if settings is not None and settings.glossy_model == 'BLINN_PHONG' \
            else materials.K.LOBE_PHONG
        full = not incremental or self.registry is None or glossy != self.registry.glossy_lobe
        if full:
            self.registry = materials.MaterialRegistry(warnings, glossy)
            self.local, self.instances = {}, {}
            self.lights = self.world = self.world_key = None
            changed = _Changes()
        else:
            self.registry.warnings = warnings
            changed = _Changes.of(depsgraph)
        registry = self.registry
        dirty_materials = set()
        self.changed = full
        for mat in changed.materials:
            if registry.refresh(mat):
                dirty_materials.add(registry.index(mat))
        for key in [k for k in self.local if k[0] in changed.geometry or k[1] in changed.geometry]:
            del self.local[key]
        problems = mesh.Problems()
        instances, pieces = {}, []
        for inst in depsgraph.object_instances:
            obj = inst.object
            if obj.type not in mesh.GEOMETRY_TYPES:
                continue
            key = _instance_key(inst)
            mkey, slot_map, want_uvs = mesh.mesh_key(obj, registry)
            if mkey not in self.local:
                self.local[mkey] = mesh._read_mesh(obj, want_uvs)
            matrix = np.array(inst.matrix_world, np.float32)
            old = self.instances.get(key)
            if (old is None or old.mesh_key != mkey or not np.array_equal(old.matrix, matrix)
                    or not np.array_equal(old.slot_map, slot_map) or obj.original.name_full in changed.geometry
                    or (inst.is_instance and inst.parent.original.name_full in changed.geometry)
                    or dirty_materials.intersection(slot_map.tolist())):
                old = _Cached(mesh.instance_piece(obj, inst.matrix_world, registry, self.local[mkey], problems),
                              mkey, slot_map, matrix)
                self.changed = True
            instances[key] = old
            pieces.append(old.piece)
        self.changed |= dirty_materials != set() or instances.keys() != self.instances.keys()
        self.instances = instances
        used = {c.mesh_key for c in instances.values()}
        self.local = {k: v for k, v in self.local.items() if k in used}
        problems.warn(warnings)
        geo = mesh.assemble(pieces)
        if self.lights is None or changed.lights:
            self.lights = lights.export_lights(depsgraph, warnings)
            self.changed = True
        world_key = scene.world.original.name_full if scene.world is not None else None
        if self.world is None or self.world_key != world_key or changed.world:
            self.world = world.export_world(scene.world, warnings)
            self.world_key = world_key
            self.changed = True
        world_rgb, environment = self.world
        return ExportedScene(
            vertices=geo.vertices, triangles=geo.triangles, tri_material=geo.tri_material,
            normals=geo.normals, materials=registry.array(), lights=self.lights, camera=cam,
            world=world_rgb, width=width, height=height, uvs=geo.uvs, textures=registry.textures.images,
            environment=environment, caustic_targets=geo.caustic_targets, warnings=warnings,
        )


@dataclass
class _Changes:
    """What depsgraph.updates says changed, by original name."""
    geometry: set = field(default_factory=set)     # objects and object data
    materials: list = field(default_factory=list)  # evaluated materials
    lights: bool = False
    world: bool = False

    @classmethod
    def of(cls, depsgraph):
        c = cls()
        for u in depsgraph.updates:
            ident = u.id
            name = getattr(ident, "original", ident).name_full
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
