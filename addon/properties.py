"""Kajiya's render settings, stored on the scene as `scene.kajiya`.

Threads are Blender's own `scene.render.threads_mode` / `threads`, the
settings Cycles' Performance panel shows too.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, PointerProperty


# Cycles' Denoising Input Passes and Prefilter (its properties.py).
_DENOISING_INPUT_PASSES = (
    ('RGB', "None", "Don't use utility passes for denoising"),
    ('RGB_ALBEDO', "Albedo", "Use the albedo pass for denoising"),
    ('RGB_ALBEDO_NORMAL', "Albedo and Normal", "Use the albedo and normal passes for denoising"),
)
_DENOISING_PREFILTER = (
    ('NONE', "None", "No prefiltering, use when guiding passes are noise-free"),
    ('FAST', "Fast", "Denoise color and guiding passes together. Improves quality when guiding "
     "passes are noisy using least amount of extra processing time"),
    ('ACCURATE', "Accurate", "Prefilter noisy guiding passes before denoising color. Improves "
     "quality when guiding passes are noisy using extra processing time"),
)


def _update_render_passes(self, context):
    """The passes a view layer offers follow the settings (Noisy Image)."""
    scene = getattr(context, "scene", None)
    for view_layer in scene.view_layers if scene is not None else ():
        view_layer.update_render_passes()


class KajiyaRenderSettings(bpy.types.PropertyGroup):
    samples: IntProperty(
        name="Samples",
        description="Camera paths per pixel: more samples, less noise, proportionally more time",
        default=64, min=1, max=1 << 24, soft_max=4096,
    )
    preview_samples: IntProperty(
        name="Viewport Samples",
        description="Samples per pixel the rendered viewport takes before it stops refining",
        default=1024, min=1, max=1 << 24, soft_max=4096,
    )
    sample_offset: IntProperty(
        name="Sample Offset",
        description="Skip this many samples: with a fixed seed, renders of disjoint sample ranges "
                    "(on several machines) merge into exactly the image of one (tools/merge.py)",
        default=0, min=0, max=1 << 30,
    )
    time_limit: bpy.props.FloatProperty(
        name="Time Limit",
        description="Stop rendering after this many seconds (0: no limit); Samples is then the cap",
        default=0.0, min=0.0, subtype='TIME_ABSOLUTE', unit='TIME_ABSOLUTE',
    )
    use_adaptive_sampling: BoolProperty(
        name="Noise Threshold",
        description="Stop sampling each pixel once its estimated relative error is below the "
                    "threshold; Samples is then the cap",
        default=False,
    )
    adaptive_threshold: bpy.props.FloatProperty(
        name="Noise Threshold",
        description="Relative standard error at which a pixel stops: lower is less noisy and slower",
        default=0.01, min=0.0001, max=1.0, precision=4,
    )
    adaptive_min_samples: IntProperty(
        name="Min Samples",
        description="Samples every pixel takes before its noise is trusted",
        default=16, min=2, max=4096,
    )
    sample_clamp: bpy.props.FloatProperty(
        name="Clamp Samples",
        description="Scale down any sample brighter than this (0: off). Biased: it removes "
                    "fireflies by losing energy",
        default=0.0, min=0.0,
    )
    shadow_rays: IntProperty(
        name="Shadow Rays",
        description="Shadow rays toward the lights at every path vertex (the thesis's n): "
                    "smoother penumbrae per sample, more time per sample. 0: lights are found by "
                    "BSDF rays alone (the same image, far noisier under small lights)",
        default=1, min=0, max=1024, soft_max=16,
    )
    first_hit_shadow_rays: IntProperty(
        name="First-Hit Shadow Rays",
        description="Shadow rays at the first hit of each camera path, whose direct light no reflection "
                    "rays average: more of them remove the noise of large area lights for little time. "
                    "0: Automatic, chosen before the first sample from a probe of the image (Shadow Rays "
                    "where little of the noise is the direct light's, as in closed rooms). Final renders only",
        default=0, min=0, max=1024, soft_max=16,
    )
    branch_rays: IntProperty(
        name="Reflection Rays",
        description="Reflection rays at the first hit of each camera path (the thesis's m): "
                    "less noise from indirect light per sample, more time per sample. 2 costs each "
                    "sample about 1.5 times 1's and takes the least time to a given noise on most scenes",
        default=2, min=1, max=256, soft_max=16,
    )
    use_mis: BoolProperty(
        name="Multiple Importance Sampling",
        description="Weight shadow rays against BSDF rays with the power heuristic: low noise for "
                    "glossy surfaces under small lights and for large lights alike. Off: the thesis's "
                    "plain estimator, emitters reached by shadow rays only (same image, more noise)",
        default=True,
    )
    use_caustic_sampling: BoolProperty(
        name="Caustic Sampling",
        description="Aim a share of the BSDF rays of diffuse and glossy surfaces at refractive "
                    "objects, as the thesis did, so caustics under glass converge faster. Unbiased: "
                    "the mixture's pdf is the one the estimator divides by",
        default=False,
    )
    caustic_fraction: bpy.props.FloatProperty(
        name="Caustic Fraction",
        description="Share of BSDF rays aimed at refractive objects",
        default=0.5, min=0.01, max=0.95, subtype='FACTOR',
    )
    glossy_model: EnumProperty(
        name="Glossy Model",
        description="Lobe that Glossy BSDFs and Principled specular render with. The thesis's "
                    "Phong and Blinn-Phong exponents are chosen so that a highlight is as wide as "
                    "Cycles' GGX highlight of the same Roughness",
        # Numbered: a .blend stores the number (scenes/cornell_box.py writes 0 without the add-on).
        items=(('PHONG', "Modified Phong", "Lafortune & Willems' energy-conserving Phong, sampled "
                "around the mirror direction", 0),
               ('BLINN_PHONG', "Modified Blinn-Phong", "Half-vector lobe, normalised to never "
                "reflect more than arrives", 1),
               ('CYCLES', "As Cycles", "The node's microfacet distribution (GGX, Multiscatter GGX, "
                "Beckmann), as Cycles renders it", 2)),
        default='CYCLES',
    )
    max_bounces: IntProperty(
        name="Max Bounces",
        description="Bounces of a path after it leaves the camera, counted as Cycles counts "
                    "them: 0 is direct light only. Fewer bounces are faster but darker",
        default=8, min=0, max=1024,
    )
    transparent_max_bounces: IntProperty(
        name="Transparent Max Bounces",
        description="Transparent surfaces a path may pass, as Cycles' Transparent bounces: "
                    "the surface past the last one ends the path, and a shadow ray crossing "
                    "that many is blocked",
        default=8, min=0, max=1024,
    )
    volume_max_bounces: IntProperty(
        name="Volume Max Bounces",
        description="Scatterings in volumes a path may take, as Cycles' Volume bounces: "
                    "0 is single scattering (the light a fog scatters once toward the camera)",
        default=0, min=0, max=1024,
    )
    seed: IntProperty(
        name="Seed",
        description="Seed of the random numbers: a render is the same for the same seed, "
                    "whatever the thread or tile count",
        default=0, min=0,
    )
    use_denoising: BoolProperty(
        name="Denoise",
        description="Denoise the finished render with Intel Open Image Denoise, guided by the "
                    "albedo and normal of the first hits (as Cycles denoises)",
        default=False,
        update=_update_render_passes,
    )
    denoising_input_passes: EnumProperty(
        name="Passes",
        description="Passes the denoiser uses to tell noise from shading and geometry detail",
        items=_DENOISING_INPUT_PASSES,
        default='RGB_ALBEDO_NORMAL',
    )
    denoising_prefilter: EnumProperty(
        name="Prefilter",
        description="Prefilter the noisy guiding (albedo and normal) passes to improve denoising quality",
        items=_DENOISING_PREFILTER,
        default='ACCURATE',
    )
    use_preview_denoising: BoolProperty(
        name="Viewport Denoise",
        description="Denoise the rendered viewport's image with Intel Open Image Denoise",
        default=False,
    )
    preview_denoising_input_passes: EnumProperty(
        name="Viewport Passes",
        description="Passes the viewport's denoiser uses to tell noise from shading and geometry detail",
        items=_DENOISING_INPUT_PASSES,
        default='RGB_ALBEDO',
    )
    preview_denoising_prefilter: EnumProperty(
        name="Viewport Prefilter",
        description="Prefilter the noisy guiding (albedo and normal) passes of the viewport",
        items=_DENOISING_PREFILTER,
        default='FAST',
    )
    preview_denoising_start_sample: IntProperty(
        name="Start Sample",
        description="Sample after which the viewport's image is denoised",
        default=1, min=0, max=1 << 24,
    )
    tile_size: IntProperty(
        name="Tile Size",
        description="Width and height of the tiles that render in parallel and appear as they finish",
        default=64, min=8, max=8192, subtype='PIXEL',
    )


CUBEMAP_FACES = ("pos_x", "neg_x", "pos_y", "neg_y", "pos_z", "neg_z")


class KajiyaWorldSettings(bpy.types.PropertyGroup):
    """The thesis lit its scenes with a six-image cubemap; Blender has no
    cubemap node, so the faces are named here (Z up: +Z is the sky)."""
    use_cubemap: BoolProperty(
        name="Cubemap",
        description="Light the scene with the six images below instead of the world's nodes",
        default=False,
    )
    strength: bpy.props.FloatProperty(
        name="Strength", description="Multiplier of the cubemap's radiance", default=1.0, min=0.0,
    )
    cubemap_pos_x: PointerProperty(type=bpy.types.Image, name="+X")
    cubemap_neg_x: PointerProperty(type=bpy.types.Image, name="-X")
    cubemap_pos_y: PointerProperty(type=bpy.types.Image, name="+Y")
    cubemap_neg_y: PointerProperty(type=bpy.types.Image, name="-Y")
    cubemap_pos_z: PointerProperty(type=bpy.types.Image, name="+Z (up)")
    cubemap_neg_z: PointerProperty(type=bpy.types.Image, name="-Z (down)")


class KajiyaViewLayerSettings(bpy.types.PropertyGroup):
    """A view layer's own settings, as Cycles keeps view_layer.cycles."""
    denoising_store_passes: BoolProperty(
        name="Denoising Data",
        description="Store the Denoising Albedo and Denoising Normal passes (as Cycles does), "
                    "for the compositor's Denoise node",
        default=False,
        update=lambda self, context: context.view_layer.update_render_passes() if context.view_layer else None,
    )
    # Used where the Cycles add-on (and its view_layer.cycles toggle) is not enabled.
    use_pass_shadow_catcher: BoolProperty(
        name="Shadow Catcher",
        description="Pass containing shadows and light which is to be multiplied into backdrop (as Cycles'); "
                    "Combined then holds the other objects alone over a transparent catcher",
        default=False,
        update=lambda self, context: context.view_layer.update_render_passes() if context.view_layer else None,
    )


class KajiyaObjectSettings(bpy.types.PropertyGroup):
    """An object's Motion Blur settings, as Cycles keeps them in object.cycles."""
    use_motion_blur: BoolProperty(name="Use Motion Blur", description="Use motion blur for this object",
                                  default=True)
    use_deform_motion: BoolProperty(name="Use Deformation Motion",
                                    description="Use deformation motion blur for this object", default=True)
    motion_steps: IntProperty(name="Motion Steps",
                              description="Control accuracy of motion blur, more steps gives more memory "
                                          "usage (actual number of steps is 2^(steps - 1))",
                              min=1, max=7, default=1)


classes = (KajiyaRenderSettings, KajiyaWorldSettings, KajiyaViewLayerSettings, KajiyaObjectSettings)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.kajiya = PointerProperty(type=KajiyaRenderSettings)
    bpy.types.World.kajiya = PointerProperty(type=KajiyaWorldSettings)
    bpy.types.ViewLayer.kajiya = PointerProperty(type=KajiyaViewLayerSettings)
    bpy.types.Object.kajiya = PointerProperty(type=KajiyaObjectSettings)


def unregister():
    del bpy.types.Object.kajiya
    del bpy.types.ViewLayer.kajiya
    del bpy.types.World.kajiya
    del bpy.types.Scene.kajiya
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
