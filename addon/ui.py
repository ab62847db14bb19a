"""Render Properties panels, named as Cycles names them."""

import bpy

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


class RENDER_PT_kajiya_sampling(KajiyaPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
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
        layout.prop(k, "preview_samples", text="Viewport Samples")
        col = layout.column(align=True)
        col.prop(k, "shadow_rays")
        col.prop(k, "branch_rays")
        layout.prop(k, "use_mis")
        layout.prop(k, "seed")
        layout.prop(k, "sample_offset")


class RENDER_PT_kajiya_light_paths(KajiyaPanel, bpy.types.Panel):
    bl_label = "Light Paths"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(context.scene.kajiya, "max_bounces")
        layout.prop(context.scene.kajiya, "sample_clamp", text="Clamp Samples (biased)")
        layout.prop(context.scene.kajiya, "glossy_model")
        col = layout.column(heading="Caustics")
        col.prop(context.scene.kajiya, "use_caustic_sampling", text="Sample Refractive Objects")
        sub = col.column()
        sub.active = context.scene.kajiya.use_caustic_sampling
        sub.prop(context.scene.kajiya, "caustic_fraction")


class RENDER_PT_kajiya_performance(KajiyaPanel, bpy.types.Panel):
    bl_label = "Performance"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        rd = context.scene.render
        col = layout.column(align=True)
        col.prop(rd, "threads_mode")
        sub = col.column(align=True)
        sub.enabled = rd.threads_mode == 'FIXED'
        sub.prop(rd, "threads")
        layout.prop(context.scene.kajiya, "tile_size")
        # Cycles' Performance > Final Render: keep the engine and its exported
        # scene between frames, so an animation re-exports what moved only.
        col = layout.column(heading="Final Render")
        col.prop(rd, "use_persistent_data", text="Persistent Data")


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
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        view_layer = context.view_layer
        col = layout.column(heading="Include", align=True)
        col.prop(view_layer, "use_pass_combined")
        col.prop(view_layer, "use_pass_z")
        col.prop(view_layer, "use_pass_normal")
        col.prop(view_layer.kajiya, "denoising_store_passes", text="Denoising Data")


class RENDER_PT_kajiya_film(KajiyaPanel, bpy.types.Panel):
    bl_label = "Film"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(context.scene.render, "film_transparent", text="Transparent")


class OBJECT_PT_kajiya_visibility(KajiyaPanel, bpy.types.Panel):
    """Cycles' Object > Visibility settings that Kajiya honours."""
    bl_label = "Visibility"
    bl_context = "object"
    bl_options = {'DEFAULT_CLOSED'}
    needs = "object"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        ob = context.object
        layout.prop(ob, "hide_render", text="Show in Renders", invert_checkbox=True)
        col = layout.column(heading="Ray Visibility", align=True)
        # A light casts no shadow and holds nothing out: the rays that see it.
        lamp = ob.type == 'LIGHT'
        for name, text in (("visible_camera", "Camera"), ("visible_diffuse", "Diffuse"),
                           ("visible_glossy", "Glossy"), ("visible_transmission", "Transmission"),
                           ("visible_shadow", "Shadow")):
            if not (lamp and name == "visible_shadow"):
                col.prop(ob, name, text=text)
        if not lamp:
            layout.prop(ob, "is_holdout")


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
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column(align=True)
        vis = context.world.cycles_visibility
        for name, text in (("camera", "Camera"), ("diffuse", "Diffuse"), ("glossy", "Glossy"),
                           ("transmission", "Transmission")):
            col.prop(vis, name, text=text)


class DATA_PT_kajiya_light_shadow(KajiyaPanel, bpy.types.Panel):
    """Cycles' Light > Cast Shadow (its CYCLES_LIGHT_PT_light draws it;
    Blender's generic light panel does not)."""
    bl_label = "Shadow"
    bl_context = "data"
    needs = "light"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(context.light, "use_shadow", text="Cast Shadow")


classes = (WORLD_PT_kajiya_cubemap, DATA_PT_kajiya_light_shadow, WORLD_PT_kajiya_ray_visibility, RENDER_PT_kajiya_sampling, RENDER_PT_kajiya_light_paths, RENDER_PT_kajiya_performance,
           RENDER_PT_kajiya_film, VIEWLAYER_PT_kajiya_passes, VIEWLAYER_PT_kajiya_passes_data,
           OBJECT_PT_kajiya_visibility)

# Blender's own panels that read generic data (output, format, colour
# management, camera, light and world settings) and work for any engine.
_BUILTIN_PANELS = (
    "RENDER_PT_format", "RENDER_PT_color_management", "RENDER_PT_color_management_curves",
    "DATA_PT_camera", "DATA_PT_lens", "DATA_PT_camera_display", "DATA_PT_context_camera",
    "DATA_PT_light", "DATA_PT_EEVEE_light", "DATA_PT_context_light",
    "WORLD_PT_context_world", "EEVEE_MATERIAL_PT_context_material", "MATERIAL_PT_preview",
    "EEVEE_MATERIAL_PT_surface", "EEVEE_WORLD_PT_surface", "DATA_PT_context_mesh",
    "DATA_PT_normals", "DATA_PT_uv_texture", "DATA_PT_vertex_colors",
)


def _builtin_panels():
    for name in _BUILTIN_PANELS:
        panel = getattr(bpy.types, name, None)
        if panel is not None and hasattr(panel, "COMPAT_ENGINES"):
            yield panel


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    for panel in _builtin_panels():
        panel.COMPAT_ENGINES.add(ENGINE)


def unregister():
    for panel in _builtin_panels():
        panel.COMPAT_ENGINES.discard(ENGINE)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
