"""Kajiya's render settings, stored on the scene as `scene.kajiya`.

Threads are Blender's own `scene.render.threads_mode` / `threads`, the
settings Cycles' Performance panel shows too.
"""

import bpy
from bpy.props import IntProperty, PointerProperty


class KajiyaRenderSettings(bpy.types.PropertyGroup):
    samples: IntProperty(
        name="Samples",
        description="Camera paths per pixel: more samples, less noise, proportionally more time",
        default=64, min=1, max=1 << 24, soft_max=4096,
    )
    shadow_rays: IntProperty(
        name="Shadow Rays",
        description="Shadow rays toward the lights at every path vertex (the thesis's n): "
                    "smoother penumbrae per sample, more time per sample",
        default=1, min=1, max=1024, soft_max=16,
    )
    max_bounces: IntProperty(
        name="Max Bounces",
        description="Bounces of a path after it leaves the camera, counted as Cycles counts "
                    "them: 0 is direct light only. Fewer bounces are faster but darker",
        default=8, min=0, max=1024,
    )
    seed: IntProperty(
        name="Seed",
        description="Seed of the random numbers: a render is the same for the same seed, "
                    "whatever the thread or tile count",
        default=0, min=0,
    )
    tile_size: IntProperty(
        name="Tile Size",
        description="Width and height of the tiles that render in parallel and appear as they finish",
        default=64, min=8, max=8192, subtype='PIXEL',
    )


classes = (KajiyaRenderSettings,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.kajiya = PointerProperty(type=KajiyaRenderSettings)


def unregister():
    del bpy.types.Scene.kajiya
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
