"""Depsgraph -> plain numpy arrays for the core. The only code that reads
Blender data; nothing of bpy crosses into the core.

`export_scene` returns an `ExportedScene` whose fields are the arguments of
`_core.Scene`, and the warnings the user should see in Blender's report.
"""

from dataclasses import dataclass, field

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
    tri_flags: "np.ndarray | None" = None
    film_transparent: bool = False
    warnings: list = field(default_factory=list)
    meshes: list = field(default_factory=list)   # shared meshes and their instances (mesh.Geometry)
    instance_mesh: "np.ndarray | None" = None
    instance_transforms: "np.ndarray | None" = None

    def core_args(self):
        """Positional and keyword arguments of `_core.Scene`."""
        args = (self.vertices, self.triangles, self.tri_material, self.materials, self.lights,
                self.camera, self.world, self.width, self.height)
        return args, {"normals": self.normals, "uvs": self.uvs, "textures": self.textures or None,
                      "environment": self.environment, "caustic_targets": self.caustic_targets,
                      "tri_flags": self.tri_flags, "film_transparent": self.film_transparent,
                      **({"meshes": self.meshes, "instance_mesh": self.instance_mesh,
                          "instance_transforms": self.instance_transforms} if self.meshes else {})}


def export_scene(engine, depsgraph, width, height, instancing=True):
    scene = depsgraph.scene_eval
    cam_obj = scene.camera
    if engine is not None and getattr(engine, "camera_override", None) is not None:
        cam_obj = engine.camera_override
    if cam_obj is None:
        raise ExportError("Scene has no camera: add one and make it active (Scene > Camera)")
    warnings = []
    cam = camera.export_camera(engine, scene, cam_obj.evaluated_get(depsgraph), width, height, warnings)
    settings = getattr(scene, "kajiya", None)
    glossy = materials.K.LOBE_BLINN if settings is not None and settings.glossy_model == 'BLINN_PHONG' \
        else materials.K.LOBE_PHONG
    registry = materials.MaterialRegistry(warnings, glossy)
    geo = mesh.export_geometry(depsgraph, registry, warnings, instancing)
    light_rows = lights.export_lights(depsgraph, warnings)
    world_rgb, environment = world.export_world(scene.world, warnings)
    return ExportedScene(
        vertices=geo.vertices, triangles=geo.triangles, tri_material=geo.tri_material,
        normals=geo.normals, materials=registry.array(), lights=light_rows, camera=cam,
        world=world_rgb, width=width, height=height, uvs=geo.uvs, textures=registry.textures.images,
        environment=environment, caustic_targets=geo.caustic_targets, tri_flags=geo.tri_flags,
        film_transparent=bool(scene.render.film_transparent), warnings=warnings,
        meshes=geo.meshes, instance_mesh=geo.instance_mesh, instance_transforms=geo.instance_transforms,
    )
