"""Render Properties panels, named as Cycles names them."""

import bpy
from bl_ui.properties_view_layer import (ViewLayerAOVPanelHelper, ViewLayerCryptomattePanelHelper,
                                        ViewLayerLightgroupsPanelHelper)

from .film import shadow_catcher_settings

ENGINE = "KAJIYA"


class KajiyaPanel:
    """A Properties editor panel shown for Kajiya (Render tab unless bl_context says otherwise)."""
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "render"
    COMPAT_ENGINES = {ENGINE}
    needs = None  # the context member the panel draws ("object", "world", "light"), if any

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES and (cls.needs is None or getattr(context, cls.needs, None) is not None)

    def split_layout(self):
        """The panel's layout with labels beside the fields and no keyframe
        decorators, as Cycles' panels draw."""
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return layout


class RENDER_PT_kajiya_sampling(KajiyaPanel, bpy.types.Panel):
    """Cycles' Sampling: its settings in the Viewport, Render, Lights and
    Advanced subpanels."""
    bl_label = "Sampling"

    def draw(self, context):
        pass


class RENDER_PT_kajiya_sampling_viewport(KajiyaPanel, bpy.types.Panel):
    bl_label = "Viewport"
    bl_parent_id = "RENDER_PT_kajiya_sampling"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.kajiya, "preview_samples", text="Max Samples")


class RENDER_PT_kajiya_sampling_viewport_denoise(KajiyaPanel, bpy.types.Panel):
    """Cycles' Viewport > Denoise: each picture of the rendered viewport
    through Intel Open Image Denoise (addon/denoise.py)."""
    bl_label = "Denoise"
    bl_parent_id = "RENDER_PT_kajiya_sampling_viewport"
    bl_options = {'DEFAULT_CLOSED'}

    def draw_header(self, context):
        self.layout.prop(context.scene.kajiya, "use_preview_denoising", text="")

    def draw(self, context):
        _draw_denoising(self.layout, context.scene.kajiya, "use_preview_denoising", "preview_denoising_")
        self.layout.prop(context.scene.kajiya, "preview_denoising_start_sample")


def _draw_denoising(layout, k, toggle, prefix):
    from . import denoise
    layout.use_property_split = True
    layout.use_property_decorate = False
    col = layout.column()
    col.active = getattr(k, toggle)
    # Looking OIDN up loads it (or starts its worker): only once Denoise is on.
    if col.active and denoise.find()[0] is None:
        col.label(text="OpenImageDenoise not found: images stay noisy", icon='ERROR')
    col.prop(k, prefix + "input_passes", text="Passes")
    sub = col.column()
    sub.active = getattr(k, prefix + "input_passes") != 'RGB'
    sub.prop(k, prefix + "prefilter", text="Prefilter")


class RENDER_PT_kajiya_sampling_render(KajiyaPanel, bpy.types.Panel):
    bl_label = "Render"
    bl_parent_id = "RENDER_PT_kajiya_sampling"

    def draw(self, context):
        layout = self.split_layout()
        k = context.scene.kajiya
        col = layout.column(heading="Noise Threshold", align=True)
        row = col.row(align=True)
        row.prop(k, "use_adaptive_sampling", text="")
        sub = row.row()
        sub.active = k.use_adaptive_sampling
        sub.prop(k, "adaptive_threshold", text="")
        col.prop(k, "samples", text="Max Samples" if k.use_adaptive_sampling or k.time_limit > 0 else "Samples")
        sub = col.column(align=True)
        sub.active = k.use_adaptive_sampling
        sub.prop(k, "adaptive_min_samples")
        col.prop(k, "time_limit")


class RENDER_PT_kajiya_sampling_render_denoise(KajiyaPanel, bpy.types.Panel):
    """Cycles' Render > Denoise: Intel Open Image Denoise (addon/denoise.py)."""
    bl_label = "Denoise"
    bl_parent_id = "RENDER_PT_kajiya_sampling_render"
    bl_options = {'DEFAULT_CLOSED'}

    def draw_header(self, context):
        self.layout.prop(context.scene.kajiya, "use_denoising", text="")

    def draw(self, context):
        _draw_denoising(self.layout, context.scene.kajiya, "use_denoising", "denoising_")


class RENDER_PT_kajiya_sampling_lights(KajiyaPanel, bpy.types.Panel):
    """The thesis's shadow rays per vertex and their weighting against BSDF rays."""
    bl_label = "Lights"
    bl_parent_id = "RENDER_PT_kajiya_sampling"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.split_layout()
        k = context.scene.kajiya
        layout.prop(k, "shadow_rays")
        row = layout.row()
        row.active = k.shadow_rays > 0 or k.first_hit_shadow_rays > 0
        row.prop(k, "first_hit_shadow_rays", text="First Hit")
        layout.prop(k, "use_mis")


class RENDER_PT_kajiya_sampling_advanced(KajiyaPanel, bpy.types.Panel):
    bl_label = "Advanced"
    bl_parent_id = "RENDER_PT_kajiya_sampling"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.split_layout()
        k = context.scene.kajiya
        layout.prop(k, "branch_rays")
        layout.prop(k, "seed")
        layout.prop(k, "sample_offset")


class RENDER_PT_kajiya_light_paths(KajiyaPanel, bpy.types.Panel):
    bl_label = "Light Paths"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.kajiya, "glossy_model")


class RENDER_PT_kajiya_light_paths_max_bounces(KajiyaPanel, bpy.types.Panel):
    bl_label = "Max Bounces"
    bl_parent_id = "RENDER_PT_kajiya_light_paths"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.kajiya, "max_bounces", text="Total")
        layout.prop(context.scene.kajiya, "transparent_max_bounces", text="Transparent")
        layout.prop(context.scene.kajiya, "volume_max_bounces", text="Volume")


class RENDER_PT_kajiya_light_paths_clamping(KajiyaPanel, bpy.types.Panel):
    bl_label = "Clamping"
    bl_parent_id = "RENDER_PT_kajiya_light_paths"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.kajiya, "sample_clamp", text="Clamp Samples (biased)")


class RENDER_PT_kajiya_light_paths_caustics(KajiyaPanel, bpy.types.Panel):
    bl_label = "Caustics"
    bl_parent_id = "RENDER_PT_kajiya_light_paths"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.split_layout()
        k = context.scene.kajiya
        layout.prop(k, "use_caustic_sampling", text="Sample Refractive Objects")
        sub = layout.column()
        sub.active = k.use_caustic_sampling
        sub.prop(k, "caustic_fraction")


def _blenders(name, method):
    """A method of Blender's own panel `name`, drawn in one of Kajiya's."""
    def call(self, context):
        getattr(getattr(bpy.types, name), method)(self, context)
    return call


class RENDER_PT_kajiya_simplify(KajiyaPanel, bpy.types.Panel):
    """Blender's Simplify panels, drawn by Blender's own code, in Kajiya's
    own so that they sit where Cycles puts its Simplify (after Light
    Paths), not above Sampling. Max Subdivision and Child Particles act in
    the depsgraph, which Kajiya exports."""
    bl_label = "Simplify"
    bl_options = {'DEFAULT_CLOSED'}
    draw_header = _blenders("RENDER_PT_simplify", "draw_header")

    def draw(self, context):
        pass


class RENDER_PT_kajiya_simplify_viewport(KajiyaPanel, bpy.types.Panel):
    bl_label = "Viewport"
    bl_parent_id = "RENDER_PT_kajiya_simplify"
    draw = _blenders("RENDER_PT_simplify_viewport", "draw")


class RENDER_PT_kajiya_simplify_render(KajiyaPanel, bpy.types.Panel):
    bl_label = "Render"
    bl_parent_id = "RENDER_PT_kajiya_simplify"
    draw = _blenders("RENDER_PT_simplify_render", "draw")


class RENDER_PT_kajiya_simplify_greasepencil(KajiyaPanel, bpy.types.Panel):
    bl_label = "Grease Pencil"
    bl_parent_id = "RENDER_PT_kajiya_simplify"
    bl_options = {'DEFAULT_CLOSED'}
    draw_header = _blenders("RENDER_PT_simplify_greasepencil", "draw_header")
    draw = _blenders("RENDER_PT_simplify_greasepencil", "draw")


class RENDER_PT_kajiya_film(KajiyaPanel, bpy.types.Panel):
    bl_label = "Film"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.render, "film_transparent", text="Transparent")


class RENDER_PT_kajiya_performance(KajiyaPanel, bpy.types.Panel):
    bl_label = "Performance"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        pass


class RENDER_PT_kajiya_performance_threads(KajiyaPanel, bpy.types.Panel):
    bl_label = "Threads"
    bl_parent_id = "RENDER_PT_kajiya_performance"

    def draw(self, context):
        layout = self.split_layout()
        rd = context.scene.render
        col = layout.column(align=True)
        col.prop(rd, "threads_mode")
        sub = col.column(align=True)
        sub.enabled = rd.threads_mode == 'FIXED'
        sub.prop(rd, "threads")


class RENDER_PT_kajiya_performance_memory(KajiyaPanel, bpy.types.Panel):
    bl_label = "Memory"
    bl_parent_id = "RENDER_PT_kajiya_performance"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.kajiya, "tile_size")


class RENDER_PT_kajiya_performance_final_render(KajiyaPanel, bpy.types.Panel):
    """Keep the engine and its exported scene between frames, so an
    animation re-exports what moved only."""
    bl_label = "Final Render"
    bl_parent_id = "RENDER_PT_kajiya_performance"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.render, "use_persistent_data", text="Persistent Data")


class RENDER_PT_kajiya_performance_viewport(KajiyaPanel, bpy.types.Panel):
    bl_label = "Viewport"
    bl_parent_id = "RENDER_PT_kajiya_performance"

    def draw(self, context):
        layout = self.split_layout()
        layout.prop(context.scene.render, "preview_pixel_size", text="Pixel Size")


class VIEWLAYER_PT_kajiya_passes(KajiyaPanel, bpy.types.Panel):
    bl_label = "Passes"
    bl_context = "view_layer"

    def draw(self, context):
        pass


class VIEWLAYER_PT_kajiya_passes_data(KajiyaPanel, bpy.types.Panel):
    """The data passes Kajiya writes, with Blender's own view-layer toggles."""
    bl_label = "Data"
    bl_context = "view_layer"
    bl_parent_id = "VIEWLAYER_PT_kajiya_passes"

    def draw(self, context):
        layout = self.split_layout()
        view_layer = context.view_layer
        col = layout.column(heading="Include", align=True)
        col.prop(view_layer, "use_pass_combined")
        col.prop(view_layer, "use_pass_z")
        col.prop(view_layer, "use_pass_mist")
        col.prop(view_layer, "use_pass_position")
        col.prop(view_layer, "use_pass_normal")
        col.prop(view_layer, "use_pass_uv")
        col.prop(view_layer.kajiya, "denoising_store_passes", text="Denoising Data")
        col = layout.column(heading="Indexes", align=True)
        col.prop(view_layer, "use_pass_object_index")
        col.prop(view_layer, "use_pass_material_index")


class VIEWLAYER_PT_kajiya_passes_light(KajiyaPanel, bpy.types.Panel):
    """Cycles' light passes, with Blender's own view-layer toggles, and the
    AO distance the Ambient Occlusion pass reads (Cycles draws it under Fast
    GI Approximation, which Kajiya has not)."""
    bl_label = "Light"
    bl_context = "view_layer"
    bl_parent_id = "VIEWLAYER_PT_kajiya_passes"

    def draw(self, context):
        layout = self.split_layout()
        view_layer = context.view_layer
        for heading, kind in (("Diffuse", "diffuse"), ("Glossy", "glossy"), ("Transmission", "transmission")):
            col = layout.column(heading=heading, align=True)
            for part in ("Direct", "Indirect", "Color"):
                col.prop(view_layer, f"use_pass_{kind}_{part.lower()}", text=part)
        col = layout.column(heading="Other", align=True)
        col.prop(view_layer, "use_pass_emit", text="Emission")
        col.prop(view_layer, "use_pass_environment")
        col.prop(view_layer, "use_pass_ambient_occlusion", text="Ambient Occlusion")
        catcher = shadow_catcher_settings(view_layer)
        if catcher is not None:
            col.prop(catcher, "use_pass_shadow_catcher")
        world = context.scene.world
        if world is not None:
            sub = layout.column()
            sub.active = view_layer.use_pass_ambient_occlusion
            sub.prop(world.light_settings, "distance", text="AO Distance")


class VIEWLAYER_PT_kajiya_passes_crypto(KajiyaPanel, ViewLayerCryptomattePanelHelper, bpy.types.Panel):
    """Cryptomatte Object, Material, Asset and Levels: Blender's own panel body, as Cycles'."""
    bl_label = "Cryptomatte"
    bl_context = "view_layer"
    bl_parent_id = "VIEWLAYER_PT_kajiya_passes"


class VIEWLAYER_PT_kajiya_passes_aov(KajiyaPanel, ViewLayerAOVPanelHelper, bpy.types.Panel):
    """The view layer's shader AOVs: Blender's own list, as Cycles'."""
    bl_label = "Shader AOV"
    bl_context = "view_layer"
    bl_parent_id = "VIEWLAYER_PT_kajiya_passes"


class VIEWLAYER_PT_kajiya_passes_lightgroups(KajiyaPanel, ViewLayerLightgroupsPanelHelper, bpy.types.Panel):
    """The view layer's light groups: Blender's own list, as Cycles'."""
    bl_label = "Light Groups"
    bl_context = "view_layer"
    bl_parent_id = "VIEWLAYER_PT_kajiya_passes"


class VIEWLAYER_PT_kajiya_filter(KajiyaPanel, bpy.types.Panel):
    """Cycles' View Layer > Filter: Environment, Surfaces, Curves and Motion
    Blur are applied; Volumes off is warned, not applied."""
    bl_label = "Filter"
    bl_options = {'DEFAULT_CLOSED'}
    bl_context = "view_layer"

    def draw(self, context):
        layout = self.split_layout()
        view_layer = context.view_layer
        col = layout.column(heading="Include")
        col.prop(view_layer, "use_sky", text="Environment")
        col.prop(view_layer, "use_solid", text="Surfaces")
        col.prop(view_layer, "use_strand", text="Curves")
        col.prop(view_layer, "use_volumes", text="Volumes")
        if hasattr(view_layer, "use_grease_pencil"):  # not a property of every Blender version
            col.prop(view_layer, "use_grease_pencil", text="Grease Pencil")
        col = layout.column(heading="Use")
        sub = col.row()
        sub.prop(view_layer, "use_motion_blur", text="Motion Blur")
        sub.active = context.scene.render.use_motion_blur


def draw_lightgroup(layout, id_data, view_layer):
    """An object's or world's Light Group field, with Cycles' button that
    adds the typed name to the view layer's groups."""
    layout.use_property_split = True
    row = layout.row(align=True)
    row.use_property_decorate = False
    sub = row.column(align=True)
    sub.prop_search(id_data, "lightgroup", view_layer, "lightgroups", text="Light Group",
                    results_are_suggestions=True)
    sub = row.column(align=True)
    sub.enabled = bool(id_data.lightgroup) and not any(g.name == id_data.lightgroup for g in view_layer.lightgroups)
    sub.operator("scene.view_layer_add_lightgroup", icon='ADD', text="").name = id_data.lightgroup


class OBJECT_PT_kajiya_lightgroup(KajiyaPanel, bpy.types.Panel):
    """Object > Shading > Light Group, as Cycles'."""
    bl_label = "Light Group"
    bl_parent_id = "OBJECT_PT_shading"
    bl_context = "object"
    bl_options = {'DEFAULT_CLOSED'}
    needs = "object"

    def draw(self, context):
        draw_lightgroup(self.layout, context.object, context.view_layer)


class RENDER_PT_kajiya_motion_blur(KajiyaPanel, bpy.types.Panel):
    """Cycles' Render > Motion Blur: the shutter (export/motion.py)."""
    bl_label = "Motion Blur"
    bl_options = {'DEFAULT_CLOSED'}

    def draw_header(self, context):
        self.layout.prop(context.scene.render, "use_motion_blur", text="")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        rd = context.scene.render
        layout.active = rd.use_motion_blur
        col = layout.column()
        if hasattr(rd, "motion_blur_position"):
            col.prop(rd, "motion_blur_position", text="Position")
        elif hasattr(getattr(context.scene, "cycles", None), "motion_blur_position"):
            col.prop(context.scene.cycles, "motion_blur_position", text="Position")
        col.prop(rd, "motion_blur_shutter")


class RENDER_PT_kajiya_motion_blur_curve(KajiyaPanel, bpy.types.Panel):
    """Cycles' Shutter Curve: how the exposure weighs the shutter's times."""
    bl_label = "Shutter Curve"
    bl_parent_id = "RENDER_PT_kajiya_motion_blur"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        rd = context.scene.render
        layout.active = rd.use_motion_blur
        layout.column().template_curve_mapping(rd, "motion_blur_shutter_curve")
        row = layout.column(align=True).row(align=True)
        for shape, icon in (('SMOOTH', 'SMOOTHCURVE'), ('ROUND', 'SPHERECURVE'), ('ROOT', 'ROOTCURVE'),
                            ('SHARP', 'SHARPCURVE'), ('LINE', 'LINCURVE'), ('MAX', 'NOCURVE')):
            row.operator("render.shutter_curve_preset", icon=icon, text="").shape = shape


class OBJECT_PT_kajiya_motion_blur(KajiyaPanel, bpy.types.Panel):
    """Cycles' Object > Motion Blur: whether and how finely an object moves."""
    bl_label = "Motion Blur"
    bl_context = "object"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        ob = context.object
        return (super().poll(context) and ob is not None and hasattr(ob, "kajiya")
                and ob.type in {'MESH', 'CURVE', 'SURFACE', 'FONT', 'META', 'LATTICE', 'ARMATURE', 'CAMERA',
                                'CURVES', 'POINTCLOUD', 'VOLUME'})

    def draw_header(self, context):
        layout = self.layout
        layout.active = context.scene.render.use_motion_blur
        layout.prop(context.object.kajiya, "use_motion_blur", text="")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        s = context.object.kajiya
        layout.active = context.scene.render.use_motion_blur and s.use_motion_blur
        col = layout.column()
        col.prop(s, "use_deform_motion", text="Deformation")
        col.prop(s, "motion_steps", text="Steps")


class OBJECT_PT_kajiya_visibility(KajiyaPanel, bpy.types.Panel):
    """Cycles' Object > Visibility settings that Kajiya honours."""
    bl_label = "Visibility"
    bl_context = "object"
    bl_options = {'DEFAULT_CLOSED'}
    needs = "object"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        ob = context.object
        layout.prop(ob, "hide_select", text="Selectable", invert_checkbox=True, toggle=False)
        col = layout.column(heading="Show In")
        col.prop(ob, "hide_viewport", text="Viewports", invert_checkbox=True, toggle=False)
        col.prop(ob, "hide_render", text="Renders", invert_checkbox=True, toggle=False)
        if ob.type != 'LIGHT':
            col = layout.column(heading="Mask")
            col.prop(ob, "is_shadow_catcher")
            col.prop(ob, "is_holdout")


class OBJECT_PT_kajiya_visibility_ray_visibility(KajiyaPanel, bpy.types.Panel):
    bl_label = "Ray Visibility"
    bl_context = "object"
    bl_parent_id = "OBJECT_PT_kajiya_visibility"
    needs = "object"

    def draw(self, context):
        layout = self.split_layout()
        ob = context.object
        col = layout.column(align=True)
        # A light casts no shadow and holds nothing out: the rays that see it.
        lamp = ob.type == 'LIGHT'
        for name, text in (("visible_camera", "Camera"), ("visible_diffuse", "Diffuse"),
                           ("visible_glossy", "Glossy"), ("visible_transmission", "Transmission"),
                           ("visible_shadow", "Shadow")):
            if not (lamp and name == "visible_shadow"):
                col.prop(ob, name, text=text)


class WORLD_PT_kajiya_cubemap(KajiyaPanel, bpy.types.Panel):
    bl_label = "Cubemap"
    bl_context = "world"
    needs = "world"

    def draw_header(self, context):
        self.layout.prop(context.world.kajiya, "use_cubemap", text="")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        k = context.world.kajiya
        layout.active = k.use_cubemap
        layout.prop(k, "strength")
        col = layout.column(align=True)
        for face in ("pos_x", "neg_x", "pos_y", "neg_y", "pos_z", "neg_z"):
            col.template_ID(k, "cubemap_" + face, open="image.open")


class WORLD_PT_kajiya_mist(KajiyaPanel, bpy.types.Panel):
    """Cycles' World > Mist Pass: shown while a view layer writes Mist."""
    bl_label = "Mist Pass"
    bl_context = "world"
    bl_options = {'DEFAULT_CLOSED'}

    needs = "world"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and any(vl.use_pass_mist for vl in context.scene.view_layers)

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        mist = context.world.mist_settings
        col = layout.column(align=True)
        col.prop(mist, "start")
        col.prop(mist, "depth")
        layout.column().prop(mist, "falloff")


class WORLD_PT_kajiya_ray_visibility(KajiyaPanel, bpy.types.Panel):
    """Cycles' World > Settings > Ray Visibility (world.cycles_visibility,
    registered by the Cycles add-on: absent without it)."""
    bl_label = "Ray Visibility"
    bl_context = "world"
    bl_options = {'DEFAULT_CLOSED'}

    needs = "world"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and hasattr(context.world, "cycles_visibility")

    def draw(self, context):
        layout = self.split_layout()
        col = layout.column(align=True)
        vis = context.world.cycles_visibility
        for name, text in (("camera", "Camera"), ("diffuse", "Diffuse"), ("glossy", "Glossy"),
                           ("transmission", "Transmission")):
            col.prop(vis, name, text=text)


class WORLD_PT_kajiya_settings(KajiyaPanel, bpy.types.Panel):
    """Cycles' World > Settings: its Surface subpanel is what Kajiya reads."""
    bl_label = "Settings"
    bl_context = "world"
    bl_options = {'DEFAULT_CLOSED'}
    needs = "world"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and hasattr(context.world, "cycles")

    def draw(self, context):
        pass


class WORLD_PT_kajiya_settings_light_group(KajiyaPanel, bpy.types.Panel):
    """World > Settings > Light Group, as Cycles'."""
    bl_label = "Light Group"
    bl_parent_id = "WORLD_PT_kajiya_settings"
    bl_context = "world"
    needs = "world"

    def draw(self, context):
        draw_lightgroup(self.layout, context.world, context.view_layer)


class WORLD_PT_kajiya_settings_surface(KajiyaPanel, bpy.types.Panel):
    """Cycles' World > Settings > Surface: the importance map's Sampling
    Method and Map Resolution (world.cycles, registered by the Cycles add-on)."""
    bl_label = "Surface"
    bl_context = "world"
    bl_parent_id = "WORLD_PT_kajiya_settings"
    needs = "world"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and hasattr(context.world, "cycles")

    def draw(self, context):
        layout = self.split_layout()
        cworld = context.world.cycles
        col = layout.column()
        col.prop(cworld, "sampling_method", text="Sampling")
        sub = col.column()
        sub.active = cworld.sampling_method != 'NONE'
        if cworld.sampling_method == 'MANUAL':
            sub.prop(cworld, "sample_map_resolution")


class DATA_PT_kajiya_light(KajiyaPanel, bpy.types.Panel):
    """Cycles' Light panel: the settings export/lights.py reads."""
    bl_label = "Light"
    bl_context = "data"
    needs = "light"

    def draw(self, context):
        layout = self.layout
        light = context.light
        layout.row().prop(light, "type", expand=True)
        layout.use_property_split = True
        col = layout.column()
        row = col.column(align=True, heading="Temperature").row(align=True)
        row.use_property_decorate = False
        row.prop(light, "use_temperature", text="")
        sub = row.row()
        sub.active = light.use_temperature
        sub.prop(light, "temperature", text="")
        row.prop_decorator(light, "temperature")
        col.prop(light, "color", text="Tint" if light.use_temperature else "Color")
        layout.separator()
        col = layout.column()
        col.prop(light, "energy")
        col.prop(light, "exposure")
        col.prop(light, "normalize")
        layout.separator()
        col = layout.column()
        if light.type in {'POINT', 'SPOT'}:
            col.prop(light, "shadow_soft_size", text="Radius")
            col.prop(light, "use_soft_falloff")
        elif light.type == 'SUN':
            col.prop(light, "angle")
        elif light.type == 'AREA':
            col.prop(light, "shape", text="Shape")
            sub = col.column(align=True)
            if light.shape in {'SQUARE', 'DISK'}:
                sub.prop(light, "size")
            else:
                sub.prop(light, "size", text="Size X")
                sub.prop(light, "size_y", text="Y")


class DATA_PT_kajiya_light_beam_shape(KajiyaPanel, bpy.types.Panel):
    """The spot cone (an area light's Spread is not modelled: the export warns)."""
    # Blender's own spot panel's label: "Spot Shape" in 4.3, "Beam Shape" in 5.0.
    bl_label = getattr(getattr(bpy.types, "DATA_PT_spot", None), "bl_label", "Beam Shape")
    bl_context = "data"
    bl_parent_id = "DATA_PT_kajiya_light"
    needs = "light"

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.light.type == 'SPOT'

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        light = context.light
        col = layout.column()
        col.prop(light, "spot_size", text="Angle")
        col.prop(light, "spot_blend", text="Blend", slider=True)
        col.prop(light, "show_cone")


class DATA_PT_kajiya_light_settings(KajiyaPanel, bpy.types.Panel):
    """Cycles' Light > Settings: Cast Shadow."""
    bl_label = "Settings"
    bl_context = "data"
    bl_options = {'DEFAULT_CLOSED'}
    needs = "light"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(context.light, "use_shadow", text="Cast Shadow")


class WORLD_PT_kajiya_preview(KajiyaPanel, bpy.types.Panel):
    bl_label = "Preview"
    bl_context = "world"
    bl_options = {'DEFAULT_CLOSED'}
    needs = "world"

    def draw(self, context):
        self.layout.template_preview(context.world)


# Cycles' order (its ui.classes), Kajiya's own panels last.
classes = (
    RENDER_PT_kajiya_sampling, RENDER_PT_kajiya_sampling_viewport, RENDER_PT_kajiya_sampling_viewport_denoise,
    RENDER_PT_kajiya_sampling_render, RENDER_PT_kajiya_sampling_render_denoise,
    RENDER_PT_kajiya_sampling_lights, RENDER_PT_kajiya_sampling_advanced,
    RENDER_PT_kajiya_light_paths, RENDER_PT_kajiya_light_paths_max_bounces,
    RENDER_PT_kajiya_light_paths_clamping, RENDER_PT_kajiya_light_paths_caustics,
    RENDER_PT_kajiya_simplify, RENDER_PT_kajiya_simplify_viewport, RENDER_PT_kajiya_simplify_render,
    RENDER_PT_kajiya_simplify_greasepencil,
    RENDER_PT_kajiya_motion_blur, RENDER_PT_kajiya_motion_blur_curve,
    RENDER_PT_kajiya_film,
    RENDER_PT_kajiya_performance, RENDER_PT_kajiya_performance_threads, RENDER_PT_kajiya_performance_memory,
    RENDER_PT_kajiya_performance_final_render, RENDER_PT_kajiya_performance_viewport,
    VIEWLAYER_PT_kajiya_passes, VIEWLAYER_PT_kajiya_passes_data, VIEWLAYER_PT_kajiya_passes_light,
    VIEWLAYER_PT_kajiya_passes_crypto, VIEWLAYER_PT_kajiya_passes_aov, VIEWLAYER_PT_kajiya_passes_lightgroups,
    VIEWLAYER_PT_kajiya_filter, OBJECT_PT_kajiya_motion_blur, OBJECT_PT_kajiya_lightgroup, OBJECT_PT_kajiya_visibility,
    OBJECT_PT_kajiya_visibility_ray_visibility,
    DATA_PT_kajiya_light, DATA_PT_kajiya_light_settings, DATA_PT_kajiya_light_beam_shape,
    WORLD_PT_kajiya_preview, WORLD_PT_kajiya_mist, WORLD_PT_kajiya_ray_visibility, WORLD_PT_kajiya_settings,
    WORLD_PT_kajiya_settings_surface, WORLD_PT_kajiya_settings_light_group,
    WORLD_PT_kajiya_cubemap,
)

# Blender's panels for any engine (COMPAT_ENGINES holds BLENDER_RENDER),
# collected as Cycles' ui.get_panels() collects them, less these:
EXCLUDED_PANELS = {
    # Replaced by Kajiya's own, as Cycles replaces them.
    "DATA_PT_light",              # DATA_PT_kajiya_light (type only in Blender's)
    "DATA_PT_spot",               # DATA_PT_kajiya_light_beam_shape (its parent is EEVEE's light panel)
    # The node editor's copies share their COMPAT_ENGINES set with the two above.
    "NODE_DATA_PT_light", "NODE_DATA_PT_spot",
    "OBJECT_PT_visibility",       # OBJECT_PT_kajiya_visibility (Cycles' ray visibility)
    "VIEWLAYER_PT_layer_passes",  # VIEWLAYER_PT_kajiya_passes (the passes Kajiya writes)
    "VIEWLAYER_PT_filter",        # VIEWLAYER_PT_kajiya_filter (Cycles' Filter)
    # RENDER_PT_kajiya_simplify draws them (Blender's own registered first would
    # put Simplify above Sampling).
    "RENDER_PT_simplify", "RENDER_PT_simplify_viewport", "RENDER_PT_simplify_render",
    "RENDER_PT_simplify_greasepencil",
    # Kajiya renders one view: no stereo or multiview camera.
    "RENDER_PT_stereoscopy", "RENDER_PT_output_views", "DATA_PT_camera_stereoscopy",
    # Kajiya renders no volume objects (the export warns about them).
    "DATA_PT_volume_render",
}

# Blender's panels for other engines whose settings Kajiya renders as they
# draw them (Cycles draws the same settings in panels of its own).
ADDED_PANELS = (
    "DATA_PT_camera_dof", "DATA_PT_camera_dof_aperture",  # thin-lens depth of field (export/camera.py)
    "MATERIAL_PT_preview", "EEVEE_MATERIAL_PT_context_material",
    "EEVEE_MATERIAL_PT_surface", "EEVEE_WORLD_PT_surface",  # the node tree's Surface input
    "EEVEE_MATERIAL_PT_volume", "EEVEE_WORLD_PT_volume",    # its Volume input (export/volumes.py)
    "VIEWLAYER_PT_override",  # material and world override (export), samples (engine)
)


# What Cycles shows that Kajiya does not, as (tab, panel path) -> why: the
# difference tests/blender/test_panels.py finds between the two engines.
LEFT_OUT = {
    # Features Kajiya does not have.
    ("render", "Sampling/Path Guiding"): "no path guiding",
    ("render", "Sampling/Path Guiding/Debug"): "no path guiding",
    ("render", "Sampling/Advanced/Sample Subset"): "Sample Offset is in Advanced; no subset length",
    ("render", "Light Paths/Fast GI Approximation"): "unbiased only: no AO approximation",
    ("render", "Volumes"): "volumes are tracked without bias (null scattering): no step rate or step count",
    ("render", "Curves"): "hair is always Cycles' 3D Curves, tessellated: no shape or subdivisions",
    ("render", "Curves/Viewport Display"): "hair is always Cycles' 3D Curves, tessellated: no shape or subdivisions",
    ("render", "Subdivision"): "no adaptive subdivision (modifiers are applied by the depsgraph)",
    ("render", "Film/Transparent"): "Film draws Transparent itself; no transparent glass",
    ("render", "Film/Pixel Filter"): "box filter only",
    ("render", "Performance/Acceleration Structure"): "one BVH, no settings",
    ("render", "Performance/Compositor"): "Cycles' scene.cycles compositor device settings",
    ("render", "Performance/Compositor/Denoise Nodes"): "Cycles' scene.cycles compositor device settings",
    ("render", "Simplify/Culling"): "no camera or distance culling",
    ("render", "Bake"): "no baking",
    ("render", "Bake/Influence"): "no baking",
    ("render", "Bake/Selected to Active"): "no baking",
    ("render", "Bake/Output"): "no baking",
    ("render", "Bake/Output/Margin"): "no baking",
    ("render", "Debug"): "Cycles' debug flags",
    ("output", "Stereoscopy"): "one view: no multiview",
    ("output", "Output/Views"): "one view: no multiview",
    ("data", "Stereoscopy"): "one view: no multiview",
    ("data", "Lens/Parameters"): "no OSL custom cameras",
    ("data", "Nodes"): "no light node trees",
    ("data", "Render"): "no volume objects",
    ("object", "Visibility/Culling"): "no culling",
    ("object", "Shading/Shadow Terminator"): "no shadow terminator offsets",
    ("object", "Shading/Fast GI Approximation"): "unbiased only: no AO approximation",
    ("object", "Shading/Caustics"): "no manifold next-event estimation",
    ("material", "Displacement"): "no displacement",
    ("material", "Settings"): "Cycles' per-material sampling settings",
    ("material", "Settings/Surface"): "Cycles' per-material sampling settings",
    ("material", "Settings/Volume"): "volumes are tracked without bias: no volume sampling, interpolation or step settings",
    ("world", "Settings/Volume"): "volumes are tracked without bias: no volume sampling, interpolation or step settings",
}

# Panels Kajiya shows, but not for everything Cycles shows them for.
LEFT_OUT_WHEN = {
    ("data", "Light/" + DATA_PT_kajiya_light_beam_shape.bl_label):
        "area lights: Spread is not modelled (the export warns and renders 180 degrees)",
}


def get_panels():
    """Blender's panels Kajiya shows, as Cycles' get_panels() finds its own."""
    panels = [p for p in bpy.types.Panel.__subclasses__()
              if "BLENDER_RENDER" in getattr(p, "COMPAT_ENGINES", ()) and p.__name__ not in EXCLUDED_PANELS]
    panels += [p for p in (getattr(bpy.types, name, None) for name in ADDED_PANELS)
               if p is not None and hasattr(p, "COMPAT_ENGINES") and p not in panels]
    return panels


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    for panel in get_panels():
        panel.COMPAT_ENGINES.add(ENGINE)


def unregister():
    for panel in get_panels():
        panel.COMPAT_ENGINES.discard(ENGINE)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
