"""The Kajiya RenderEngine: exports the depsgraph, builds the core scene,
renders tiles on a thread pool and streams each into Blender's result.

The engine only schedules and reports: Blender data is read in `export`,
light transport happens in the core.
"""

import os
import time
import traceback
from concurrent.futures import ALL_COMPLETED, FIRST_COMPLETED, ThreadPoolExecutor, wait

import bpy
import numpy as np

from . import denoise, export, probe, viewport
from .export import aovs, ids, lights
from .film import (DATA_PASSES, LIGHTGROUP_PREFIX, MAX_LIGHTGROUPS, SHADOW_CATCHER, Film, crypto_pass,
                   shadow_catcher_settings, tiles)

# How often the render thread looks at finished tiles and at Esc.
POLL_SECONDS = 0.05
# A background render's long pass takes this share of the time left after
# the first pass (_render_tiles).
LONG_PASS_SHARE = 0.85
# Each thread's last tile of a pass goes in this many strips of rows (_pass).
TAIL_STRIPS = 4
# Material, light and world previews: few samples and bounces, so the
# thumbnail is there at once (Cycles renders them with few samples too).
PREVIEW_SAMPLES = 16
PREVIEW_MAX_BOUNCES = 4
# The pass that keeps the render as it was before the denoiser (Cycles' name).
NOISY_IMAGE = "Noisy Image"


class _PreviewSettings:
    """scene.kajiya with the preview's samples: every other setting as it is."""

    def __init__(self, settings):
        self._settings = settings

    samples = PREVIEW_SAMPLES
    use_adaptive_sampling = False
    time_limit = 0.0
    sample_offset = 0

    @property
    def max_bounces(self):
        return min(self._settings.max_bounces, PREVIEW_MAX_BOUNCES)

    def __getattr__(self, name):
        return getattr(self._settings, name)


def _load_core():
    try:
        from .native import _core
    except ImportError as e:  # native.py's message says what to run: a report, not a traceback
        raise export.ExportError(str(e)) from e
    return _core


def _threads(scene):
    """Blender's Threads setting: Fixed, or Auto-detect (every core)."""
    return scene.render.threads if scene.render.threads_mode == 'FIXED' else (os.cpu_count() or 1)


# Blender's view-layer toggles of the passes Kajiya writes, in Cycles'
# order (its add-on's engine.py: list_render_passes), with their name,
# channels, channel ids and type.
_LAYER_PASSES = (
    ("use_pass_z", "Depth", 1, "Z", 'VALUE'),
    ("use_pass_mist", "Mist", 1, "Z", 'VALUE'),
    ("use_pass_position", "Position", 3, "XYZ", 'VECTOR'),
    ("use_pass_normal", "Normal", 3, "XYZ", 'VECTOR'),
    ("use_pass_vector", "Vector", 4, "XYZW", 'VECTOR'),
    ("use_pass_uv", "UV", 3, "UVA", 'VECTOR'),
    ("use_pass_object_index", "Object Index", 1, "X", 'VALUE'),
    ("use_pass_material_index", "Material Index", 1, "X", 'VALUE'),
    ("use_pass_diffuse_direct", "Diffuse Direct", 3, "RGB", 'COLOR'),
    ("use_pass_diffuse_indirect", "Diffuse Indirect", 3, "RGB", 'COLOR'),
    ("use_pass_diffuse_color", "Diffuse Color", 3, "RGB", 'COLOR'),
    ("use_pass_glossy_direct", "Glossy Direct", 3, "RGB", 'COLOR'),
    ("use_pass_glossy_indirect", "Glossy Indirect", 3, "RGB", 'COLOR'),
    ("use_pass_glossy_color", "Glossy Color", 3, "RGB", 'COLOR'),
    ("use_pass_transmission_direct", "Transmission Direct", 3, "RGB", 'COLOR'),
    ("use_pass_transmission_indirect", "Transmission Indirect", 3, "RGB", 'COLOR'),
    ("use_pass_transmission_color", "Transmission Color", 3, "RGB", 'COLOR'),
    ("use_pass_emit", "Emission", 3, "RGB", 'COLOR'),
    ("use_pass_environment", "Environment", 3, "RGB", 'COLOR'),
    ("use_pass_ambient_occlusion", "Ambient Occlusion", 3, "RGB", 'COLOR'),
)

# World > Mist Pass > Falloff as Cycles' film reads it: the exponent of the
# normalised distance (blender/sync.cpp, sync_film).
MIST_FALLOFF = {'QUADRATIC': 2.0, 'LINEAR': 1.0, 'INVERSE_QUADRATIC': 0.5}


def film_settings(scene):
    """The world's Mist Pass (start, depth, falloff exponent) and AO distance,
    for the Film's passes: Blender's defaults without a world."""
    world = scene.world
    if world is None:
        return {"mist": (5.0, 25.0, 2.0), "ao_distance": 10.0}
    m = world.mist_settings
    return {"mist": (m.start, m.depth, MIST_FALLOFF.get(m.falloff, 2.0)),
            "ao_distance": world.light_settings.distance}


def render_passes(view_layer, scene=None):
    """(name, channels, channel ids, type) of the passes a view layer asks
    for, named and typed as Cycles registers them (Cycles' addon, engine.py:
    list_render_passes): the data and light passes from Blender's own
    toggles, the Cryptomatte layers' passes (two ranks each, lowercase
    rgba as Cycles names their channels for lossless DWA compression),
    Noisy Image when the render is denoised, the Denoising Data
    passes from view_layer.kajiya.denoising_store_passes."""
    yield "Combined", 4, "RGBA", 'COLOR'
    for toggle, *rest in _LAYER_PASSES:
        if getattr(view_layer, toggle, False):
            yield tuple(rest)
    if hasattr(view_layer, "pass_cryptomatte_depth"):
        for layer in ids.crypto_layers(view_layer):
            for i in range(ids.crypto_depth(view_layer)[0]):
                yield f"{layer}{i:02d}", 4, "rgba", 'COLOR'
    if scene is not None and getattr(scene, "kajiya", None) is not None and scene.kajiya.use_denoising:
        yield NOISY_IMAGE, 4, "RGBA", 'COLOR'
    kajiya = getattr(view_layer, "kajiya", None)
    if kajiya is not None and kajiya.denoising_store_passes:
        yield "Denoising Normal", 3, "XYZ", 'VECTOR'
        yield "Denoising Albedo", 3, "RGB", 'COLOR'
    catcher = shadow_catcher_settings(view_layer)
    if catcher is not None and catcher.use_pass_shadow_catcher:
        yield SHADOW_CATCHER, 3, "RGB", 'COLOR'
    for name, channels in aovs.layer_aovs(view_layer):
        yield (name, 1, "X", 'VALUE') if channels == 1 else (name, 4, "RGBA", 'COLOR')
    for name in lights.layer_lightgroups(view_layer)[:MAX_LIGHTGROUPS]:
        yield LIGHTGROUP_PREFIX + name, 3, "RGB", 'COLOR'


def render_region(rd, width, height):
    """The pixels (x, y, w, h) a render covers: Render Region (use_border)
    as Blender cuts it from the frame, in float32 and truncated, as
    render_init_from_main does (disprect = border * winx); the render result
    is that size, and Blender places it in the frame (or crops to it)."""
    if not rd.use_border:
        return 0, 0, width, height
    f = np.float32
    x0, x1 = int(f(rd.border_min_x) * f(width)), int(f(rd.border_max_x) * f(width))
    y0, y1 = int(f(rd.border_min_y) * f(height)), int(f(rd.border_max_y) * f(height))
    x0, y0 = min(max(x0, 0), width), min(max(y0, 0), height)
    return x0, y0, max(min(x1, width) - x0, 0), max(min(y1, height) - y0, 0)


def remaining_time(elapsed, progress, time_limit=0.0):
    """Seconds left at the rate so far: elapsed * (1 - p) / p at progress p
    (Cycles' progress.cpp estimates it so), capped by a time limit; None
    when not rendering (progress None) or before any progress without one."""
    if progress is None:
        return None
    if not progress > 0.0:
        return None if time_limit <= 0 else max(time_limit - elapsed, 0.0)
    left = elapsed * max(1.0 - progress, 0.0) / progress
    return min(left, max(time_limit - elapsed, 0.0)) if time_limit > 0 else left


def _format_time(seconds):
    m, s = divmod(seconds, 60.0)
    return f"{int(m):02d}:{s:05.2f}"


class KajiyaRenderEngine(bpy.types.RenderEngine):
    bl_idname = "KAJIYA"
    bl_label = "Kajiya"
    bl_use_shading_nodes_custom = False
    bl_use_preview = True

    def update_render_passes(self, scene=None, renderlayer=None):
        for name, channels, chan_id, kind in render_passes(renderlayer, scene):
            self.register_pass(scene, renderlayer, name, channels, chan_id, kind)

    def render(self, depsgraph):
        """A render that fails ends in error_set: bpy 5.0.1 crashes writing
        an EXR (BKE_image_render_write_exr) when render() returns, or raises,
        having written no tile and set no error."""
        try:
            self._render(depsgraph)
        except Exception as e:
            traceback.print_exc()
            message = f"Kajiya failed: {type(e).__name__}: {e}"
            self.report({'ERROR'}, message)
            self.error_set(message)

    def _render(self, depsgraph):
        scene = depsgraph.scene
        width, height = self.resolution_x, self.resolution_y
        region = render_region(scene.render, width, height)
        if region[2] <= 0 or region[3] <= 0:
            self.report({'ERROR'}, "The Render Region is empty")
            self.error_set("The Render Region is empty")
            return
        # Blender calls render() once per view layer Use for Rendering, each
        # with its own depsgraph, and the tiles go into that layer of the
        # result. With Render Single Layer it still calls it for every layer,
        # but the result holds the active one only: skip the others (as
        # Cycles' blender/session.cpp does).
        self._layer = depsgraph.view_layer.name
        # View Layer > Override > Samples: this layer's count, 0 for the scene's.
        self._layer_samples = 0 if self.is_preview else depsgraph.view_layer.samples
        probe = self.begin_result(0, 0, 1, 1, layer=self._layer)
        present = probe is not None and any(l.name == self._layer for l in probe.layers)
        if probe is not None:
            self.end_result(probe, cancel=True, do_merge_results=False)
        if not present:
            return
        passes = [name for name, *_ in render_passes(depsgraph.view_layer)
                  if name in DATA_PASSES or crypto_pass(name) or name == SHADOW_CATCHER]
        self._crypto_slots = ids.crypto_depth(depsgraph.view_layer)[1]
        self._aovs = aovs.fit(aovs.layer_aovs(depsgraph.view_layer), [])
        self._denoise = scene.kajiya.use_denoising and not self.is_preview
        if self._denoise:
            passes += [g for g in denoise.GUIDES[scene.kajiya.denoising_input_passes] if g not in passes]
        try:
            core = _load_core()
            exported = self._export(depsgraph, width, height)
        except export.ExportError as e:
            self.report({'ERROR'}, str(e))
            self.error_set(str(e))
            return
        # Blender's preview scenes hold objects Kajiya cannot read: their
        # warnings are not the user's.
        for message in exported.warnings if not self.is_preview else ():
            self.report({'WARNING'}, message)
        self._crypto_names = exported.cryptomatte_names or {}
        self._catcher = exported.catcher_mode(SHADOW_CATCHER in passes)
        self._lightgroups = exported.lightgroup_names
        settings = _PreviewSettings(scene.kajiya) if self.is_preview else scene.kajiya
        args, kwargs = exported.core_args()
        try:
            scene_settings = viewport.core_settings(settings)
            del scene_settings["samples"]  # the viewport's; a render's samples go to its passes
            core_scene = core.Scene(*args, **kwargs, **scene_settings)
        except (ValueError, TypeError, MemoryError) as e:
            self.report({'ERROR'}, f"Kajiya could not build the scene: {e}")
            self.error_set(str(e))
            return
        stats = core_scene.stats()
        dropped = stats["dropped_nonfinite"] + stats["dropped_degenerate"]
        if dropped:
            self.report({'WARNING'}, f"Dropped {stats['dropped_nonfinite']} triangles with NaN or Inf "
                                     f"vertices and {stats['dropped_degenerate']} of zero area")
        if stats["dropped_instances"]:
            self.report({'WARNING'}, f"Dropped {stats['dropped_instances']} instances with a non-finite "
                                     "or zero-scale transform")
        if stats["dropped_lights"]:
            self.report({'WARNING'}, f"Dropped {stats['dropped_lights']} lights of zero size or power")
        if stats["triangles"] == 0 and stats["lights"] == 0:
            self.report({'WARNING'}, "Nothing to render: no geometry or lights, only the world")
        self._render_tiles(scene, core_scene, region, passes, settings)

    def _export(self, depsgraph, width, height):
        """The scene's arrays. With Persistent Data Blender keeps this engine
        between the frames of an animation (and between renders), and the
        export cache with it: a frame reads only what changed since the last
        (depsgraph.updates). Each view layer has its own depsgraph, so its own
        cache: the layers may see different objects and lights."""
        if depsgraph.scene.render.use_persistent_data and not self.is_preview:
            caches = getattr(self, "_export_caches", None)
            if caches is None:
                caches = self._export_caches = {}
            cache = caches.setdefault(depsgraph.view_layer.name, export.ExportCache())
            return cache.export(self, depsgraph, width, height, incremental=True)
        self._export_caches = None
        return export.export_scene(self, depsgraph, width, height)

    # -- the rendered viewport (viewport.py) --------------------------------
    def view_update(self, context, depsgraph):
        """Depsgraph changes (and the first draw): export what changed, restart."""
        view = getattr(self, "_view", None)
        if view is None:
            threads = _threads(depsgraph.scene)
            view = self._view = viewport.ViewportRender(threads)
        width, height = self._view_size(context, depsgraph.scene)
        try:
            warnings = view.update(depsgraph, viewport.ViewCamera.from_context(context), width, height)
        except export.ExportError as e:
            self.update_stats("", str(e))
            return
        if warnings:
            self.update_stats("", warnings[0])

    def view_draw(self, context, depsgraph):
        """Draws the latest image; navigation and resizing restart the render
        with a new camera, nothing exported again."""
        view = getattr(self, "_view", None)
        if view is None:
            return
        width, height = self._view_size(context, depsgraph.scene)
        try:
            view.navigate(depsgraph, viewport.ViewCamera.from_context(context), width, height)
        except export.ExportError as e:
            self.update_stats("", str(e))
        view.draw(self, context, depsgraph)
        image, _, samples, done, error = view.session.state()
        if error is None:
            self.update_stats("", f"Sample {samples}/{view.settings['samples']}" + (" (done)" if done else ""))

    def _view_size(self, context, scene):
        """The region's size over Blender's viewport Pixel Size (Render > Performance)."""
        px = max(1, self.get_preview_pixel_size(scene))
        return max(1, context.region.width // px), max(1, context.region.height // px)

    def __del__(self):
        # Blender frees the engine (viewport closed, shading changed, file
        # loaded): the render thread stops and is joined before the engine
        # and its data go.
        # If something still held the engine when Blender freed it, its RNA is
        # gone by now and bpy's attribute lookup (hasattr, getattr) raises
        # ReferenceError: read the instance's own dictionary past it. Should
        # even that fail, the ViewportRender stops itself when it is dropped
        # (weakref.finalize), and every one stops on file load and unregister.
        try:
            view = object.__getattribute__(self, "__dict__").get("_view")
        except Exception:
            view = None
        if view is not None:
            view.stop()

    def _render_tiles(self, scene, core_scene, region, passes, settings):
        """Renders in passes of samples over all tiles. Without a time limit
        or noise threshold there is a pass of one sample, then one of all the
        others, and each tile shows as soon as it is done; otherwise passes grow, every pass
        refreshes the image, and each pixel stops once its estimated
        relative error is under the threshold (after Min Samples) or the time
        is up. A sample's random numbers depend only on its index, so the
        passes add up to exactly the one-pass image. Only the region's pixels
        are rendered (tiles and film in its coordinates, the core in the
        frame's), and only the enabled data passes have buffers."""
        self._region = region
        width, height = region[2], region[3]
        cap = getattr(self, "_layer_samples", 0) or settings.samples
        # Sample Offset: this render takes samples [offset, offset + cap), so
        # machines rendering disjoint ranges of one frame can be merged
        # exactly (tools/merge.py).
        self._offset = settings.sample_offset
        adaptive = settings.use_adaptive_sampling
        time_limit = self._time_limit = settings.time_limit
        min_samples = min(settings.adaptive_min_samples, cap)
        tile_list = tiles(width, height, settings.tile_size)
        threads = max(1, min(_threads(scene), len(tile_list)))
        film = Film(width, height, passes, **film_settings(scene), crypto_slots=getattr(self, "_crypto_slots", 0),
                    aovs=getattr(self, "_aovs", ()), catcher=getattr(self, "_catcher", None),
                    lightgroups=getattr(self, "_lightgroups", ()))
        active = np.ones((height, width), bool)
        t0 = time.perf_counter()
        # First-Hit Shadow Rays: the setting's, or the probe's choice, which
        # counts in the render's time (and its time limit) as samples do.
        self._first_hit = settings.shadow_rays
        if not self.is_preview:
            self._first_hit = probe.first_hit_shadow_rays(core_scene, region, settings, cap, threads)
            if self._first_hit != settings.shadow_rays:
                core_scene = core_scene.with_first_shadow_rays(self._first_hit)
        self._rays = self._nonfinite = 0
        # The image's estimated error, once per pass: a full-frame estimate
        # costs too much for every poll of the stats line.
        self._error = float("inf")
        cancelled = False
        # The passes are sized to end at the limit; the deadline is the
        # backstop when the machine slows down mid-pass (tiles still running
        # then are dropped: those pixels keep the samples they have). The
        # first pass always ends, so that no pixel is left without samples.
        deadline = t0 + time_limit if time_limit > 0 else None
        # A first pass of one sample shows the whole image within moments
        # (as Cycles' first sample does); the rest then comes tile by tile.
        start, batch = 0, 1
        if adaptive or time_limit > 0:
            batch = max(1, min(cap, min_samples if adaptive else 4))
        # Nothing shows the passes of a background render: after the first,
        # which measures the rate, one pass takes most of the time left and a
        # last one, sized by that pass's rate, the rest. Each pass ends in a
        # wait for its last tile, so fewer are cheaper.
        few_passes = bpy.app.background and time_limit > 0 and not adaptive
        first_batch = batch
        self._tile_cost = {}
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="kajiya") as pool:
            while start < cap and active.any() and not cancelled:
                if time_limit > 0 and start > 0:
                    # Seconds per pixel-sample of the last pass, its overheads
                    # included: size the pass to end at the limit, never past it.
                    elapsed = time.perf_counter() - t0
                    fit = int((time_limit - elapsed) / (per * active.sum()))
                    if fit < 1:
                        break
                    if few_passes and start == first_batch:
                        # The long pass: 85% of the time left, so that it ends
                        # before the limit even if the machine slows by as
                        # much; the last pass fits the rest at its rate.
                        fit = max(1, int(fit * LONG_PASS_SHARE))
                    batch = min(batch, fit)
                batch = min(batch, cap - start)
                pixels = int(active.sum())
                began = time.perf_counter()
                cancelled, timed_out = self._pass(pool, threads, core_scene, film, tile_list, active, start, batch,
                                                  t0, cap, deadline if start > 0 else None)
                per = (time.perf_counter() - began) / max(pixels * batch, 1)
                if timed_out:
                    break
                start += batch
                err = film.relative_error()
                self._error = film.image_error(err)
                if adaptive and start >= min_samples:
                    active &= ~(err < settings.adaptive_threshold)
                # A pixel stops at the end of the first pass that takes it under
                # the threshold: passes growing by 1/4 end it within 11% of the
                # threshold (doubling would overshoot by up to 29%).
                if adaptive:
                    batch = max(batch + 1, int(batch * 1.25))
                elif few_passes:
                    batch = cap
                else:
                    batch = batch * 2 if time_limit > 0 else cap
        if self._denoise and not cancelled:
            self._denoise_result(film, settings)
        self._report(film, width, height, cap, time.perf_counter() - t0, cancelled)

    def _denoise_result(self, film, settings):
        """The finished image through OpenImageDenoise, guided as Denoising
        Input Passes says, into Combined (Noisy Image keeps the noisy one).
        Without OIDN: a warning, and the noisy image stays."""
        oidn, why = denoise.find()
        if oidn is None:
            self.report({'WARNING'}, f"Denoise is on, but {why}: the image is not denoised")
            return
        height, width = film.n.shape
        full = (0, 0, width, height)
        self.update_stats("", "Denoising")
        rgba = film.tile_rgba(full)
        guides = [film.tile_pass(name, full) for name in denoise.GUIDES[settings.denoising_input_passes]]
        try:
            rgba[..., :3] = oidn.filter(rgba[..., :3], *guides, prefilter=settings.denoising_prefilter)
        except RuntimeError as e:
            self.report({'WARNING'}, f"{e}: the image is not denoised")
            return
        self._write_tile(film, full, combined=rgba)

    def _pass(self, pool, threads, core_scene, film, tile_list, active, start, batch, t0, cap, deadline=None):
        """One pass of `batch` samples from sample `start` over the active
        pixels. Returns (Esc stopped it, the deadline stopped it).

        The first pass goes in display order; later ones dearest tile first
        (by the core's CPU time per sample in the pass before), and the last
        tile of each thread in strips of rows, so that the threads run out of
        work together rather than one waiting for the other's last tile
        (longest processing time first, Graham 1969). A pixel's samples do not
        depend on the rectangle it is rendered in."""
        rx, ry = self._region[:2]
        cost = self._tile_cost

        def work(item):
            tile, (x, y, w, h) = item
            mask = np.ascontiguousarray(active[y:y + h, x:x + w], np.uint8)
            buf = np.empty((h, w, 4), np.float32)
            sq = np.empty((h, w), np.float32)
            aov = film.pass_buffers(w, h, start == 0, (x, y))
            began = time.thread_time()
            info = core_scene.render_tile(rx + x, ry + y, w, h, self._offset + start, batch, buf, sq, mask, **aov)
            return item, time.thread_time() - began, buf, sq, mask, aov, info

        todo = [t for t in tile_list if active[t[1]:t[1] + t[3], t[0]:t[0] + t[2]].any()]
        if start > 0 and all(t in cost for t in todo):
            todo.sort(key=lambda t: -cost[t])
        items = [(t, t) for t in todo[:max(len(todo) - threads, 0)]]
        for t in todo[len(items):]:
            x, y, w, h = t
            rows = -(-h // TAIL_STRIPS)
            items += [(t, (x, y + r, w, min(rows, h - r))) for r in range(0, h, rows)]
        spent = dict.fromkeys(todo, 0.0)
        pending = {pool.submit(work, item) for item in items}
        done, cancelled, timed_out = 0, False, False
        while pending:
            # Woken by each finished tile only once the pass is down to its
            # last ones (which end it); before, every poll takes all that
            # finished: each wake takes the GIL from a thread between tiles.
            finished, pending = wait(pending, timeout=POLL_SECONDS,
                                     return_when=FIRST_COMPLETED if len(pending) <= threads else ALL_COMPLETED)
            for fut in finished:
                if fut.cancelled():  # queued when Esc or the deadline came: never started
                    continue
                (tile, rect), cpu, buf, sq, mask, aov, info = fut.result()
                self._rays += info["rays"]
                self._nonfinite += info["nonfinite"]
                if not info["completed"]:
                    continue
                spent[tile] += cpu
                film.add(rect, batch, buf, sq, mask, aov)
                self._write_tile(film, rect)
                done += 1
            if not (cancelled or timed_out):
                cancelled = self._should_stop()
                timed_out = bool(deadline is not None and pending and time.perf_counter() >= deadline)
            if (cancelled or timed_out) and pending:
                core_scene.cancel()
                for fut in pending:
                    fut.cancel()
            progress = min((start + batch * done / max(len(items), 1)) / cap, 1.0)
            self.update_progress(progress)
            self.update_stats("", self._stats_line(film, time.perf_counter() - t0, cap, progress))
        if not (cancelled or timed_out):
            cost.update((t, spent[t] / batch) for t in todo)
        return cancelled, timed_out

    def _report(self, film, width, height, cap, elapsed, cancelled):
        self._error = film.image_error()  # a pass cut short still added tiles
        line = self._stats_line(film, elapsed, cap)
        self.update_stats("", line)
        print(f"Kajiya: {width}x{height}, {line}" + (" (cancelled)" if cancelled else ""), flush=True)
        # The same figures in the image's metadata (EXR headers, stamps).
        result = self.get_result()
        if result is not None:
            for key, value in (("Samples", f"{film.mean_samples():.2f}"), ("Sample Offset", str(self._offset)),
                               ("Time", f"{elapsed:.3f}"),
                               ("Rays per Second", f"{self._rays / max(elapsed, 1e-9):.0f}"),
                               ("First-Hit Shadow Rays", str(self._first_hit)),
                               ("Relative Error", f"{self._error:.5f}")):
                result.stamp_data_add_field("Kajiya " + key, value)
            # The Cryptomatte manifests, which Blender's Cryptomatte node reads.
            names = getattr(self, "_crypto_names", {})
            for layer in dict.fromkeys(crypto_pass(n)[0] for n in film.crypto_passes):
                for key, value in ids.manifest_fields(self._layer, layer, names.get(layer, ())):
                    result.stamp_data_add_field(key, value)
        if self._nonfinite:
            self.report({'WARNING'}, f"{self._nonfinite} samples were NaN or Inf and were discarded")

    def _write_tile(self, film, tile, combined=None):
        """One finished tile into the render result (in the region's
        coordinates, as begin_result takes them): it shows at once. Every
        pass is written (the result merges all of them, zeros included);
        combined replaces the film's image in Combined (the denoised one),
        Noisy Image keeps the film's."""
        x, y, w, h = tile
        result = self.begin_result(x, y, w, h, layer=self._layer)
        layer = next((l for l in result.layers if l.name == self._layer), result.layers[0])
        rgba = film.tile_rgba(tile)
        layer.passes["Combined"].rect.foreach_set((rgba if combined is None else combined).ravel())
        noisy = layer.passes.get(NOISY_IMAGE)
        if noisy is not None:
            noisy.rect.foreach_set(rgba.ravel())
        for name in film.passes:
            p = layer.passes.get(name)
            if p is not None:
                p.rect.foreach_set(film.tile_pass(name, tile).ravel())
        for name in film.crypto_passes:
            p = layer.passes.get(name)
            if p is not None:
                p.rect.foreach_set(film.tile_crypto(name, tile).ravel())
        p = layer.passes.get(SHADOW_CATCHER)
        if p is not None:  # 1 (no change of light) in a scene without catchers, as Cycles
            sc = film.tile_shadow_catcher(tile) if film.catcher is not None else np.ones((h, w, 3))
            p.rect.foreach_set(sc.astype(np.float32).ravel())
        for name in film.lightgroups:
            p = layer.passes.get(LIGHTGROUP_PREFIX + name)
            if p is not None:
                p.rect.foreach_set(film.tile_lightgroup(name, tile).ravel())
        for name in film.aovs:
            p = layer.passes.get(name)
            if p is not None:
                p.rect.foreach_set(film.tile_aov(name, tile).ravel())
        self.end_result(result)

    def _should_stop(self):
        return self.test_break()

    def _stats_line(self, film, elapsed, cap, progress=None):
        """Cycles' stats line: samples, time, and while rendering the time
        Remaining at the rate measured so far (the time limit's rest if that
        comes first); the estimated error once a pass has measured it."""
        rate = self._rays / elapsed / 1e6 if elapsed > 0 else 0.0
        n = film.mean_samples()
        shown = f"{n:.0f}" if abs(n - round(n)) < 0.05 else f"{n:.1f}"
        line = f"Sample {shown}/{cap} | Time {_format_time(elapsed)}"
        remaining = remaining_time(elapsed, progress, self._time_limit)
        if remaining is not None:
            line += f" | Remaining {_format_time(remaining)}"
        line += f" | {rate:.2f} Mrays/s"
        if np.isfinite(self._error):
            line += f" | Error {self._error * 100:.2f}%"
        return line


classes = (KajiyaRenderEngine,)


@bpy.app.handlers.persistent
def _stop_viewports(*_):
    """A file load frees every engine: no viewport render outlives it, even
    one whose engine something still holds."""
    viewport.stop_all()


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    if _stop_viewports not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_stop_viewports)


def unregister():
    if _stop_viewports in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_stop_viewports)
    viewport.stop_all()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
