"""Rendered shading in the 3D viewport: progressive path tracing on a
background thread, restarted by edits (with only what changed exported
again, export.ExportCache) and by navigation (a new camera, nothing
exported again).

Everything but the final draw is plain Python and numpy, so the bpy tests
run it with a real depsgraph and no GL context:

- `ViewCamera` describes the viewport's view (perspective, orthographic or
  through the scene camera), read from the SpaceView3D and RegionView3D, and
  turns it into the core's camera row as Cycles does
  (intern/cycles/blender/camera.cpp, blender_camera_from_view);
- `ViewportSession` renders passes of a core scene on a thread and holds the
  latest image (`image()`), one numpy array;
- `ViewportRender` ties them to a RenderEngine's view_update / view_draw.

The core scene is immutable while it renders: a change builds a new one
and cancels the old (Scene.cancel), whose pass is then dropped.
"""

import functools
import math
import os
import threading
import weakref
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from . import denoise, export
from .export import camera as camera_export
from .film import Film, tiles

# Blender's DEFAULT_SENSOR_WIDTH / HEIGHT: the viewport's own "camera"
# (BKE_camera_params_from_view3d).
VIEW_SENSOR = (36.0, 24.0)
# The first pass renders one pixel of every PREVIEW_STEP x PREVIEW_STEP
# block (one sample), shown as blocks: a picture within a sixteenth of a
# full pass's time, before the first full sample.
PREVIEW_STEP = 4
# An RGBA16F texture holds at most 65504: brighter would draw black (inf).
HALF_MAX = 65000.0
TILE = 64
# Seconds between the main thread's looks for a picture not drawn yet.
REDRAW_POLL = 1.0 / 30.0

# Every ViewportRender not stopped yet (stop_all).
_LIVE = weakref.WeakSet()


def camera_zoom(view_camera_zoom):
    """Cycles' "magic zoom formula" for the camera view (BKE_screen_view3d_zoom_to_fac)
    times the viewport's factor 2."""
    f = math.sqrt(2.0) + view_camera_zoom / 50.0
    return 2.0 * (2.0 / (f * f))


@dataclass(frozen=True)
class ViewCamera:
    """What the viewport looks through. kind: 'PERSP', 'ORTHO' or 'CAMERA'
    (RegionView3D.view_perspective). view_matrix: world to view, 16 floats
    row by row. zoom and offset: the camera view's (1 and (0, 0) make the
    region the camera's frame exactly)."""
    kind: str
    view_matrix: tuple
    lens: float = 50.0
    clip_start: float = 0.01
    clip_end: float = 1000.0
    view_distance: float = 10.0
    zoom: float = 2.0
    offset: tuple = (0.0, 0.0)
    camera: "str | None" = None

    @classmethod
    def from_context(cls, context):
        space, rv3d = context.space_data, context.region_data
        kind = rv3d.view_perspective
        matrix = tuple(v for row in rv3d.view_matrix for v in row)
        camera = None
        zoom, offset = 2.0, (0.0, 0.0)
        if kind == 'CAMERA':
            cam = space.camera if space.use_local_camera else context.scene.camera
            if cam is None:
                kind = 'PERSP'
            else:
                camera = cam.name_full
                zoom = camera_zoom(rv3d.view_camera_zoom)
                offset = tuple(rv3d.view_camera_offset)
        return cls(kind, matrix, space.lens, space.clip_start, space.clip_end, rv3d.view_distance,
                   zoom, offset, camera)

    def camera_row(self, depsgraph, width, height, warnings):
        """The core's 24-float camera for a width x height viewport render."""
        if self.kind == 'CAMERA':
            return self._scene_camera_row(depsgraph, width, height, warnings)
        view = np.array(self.view_matrix, np.float64).reshape(4, 4)
        try:
            m = np.linalg.inv(view)
        except np.linalg.LinAlgError:
            m = np.eye(4)
        rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
        pos = m[:3, 3].copy()
        out = np.zeros(24, np.float32)
        lens = max(self.lens, 1e-3)
        if self.kind == 'ORTHO':
            # Cycles: ortho_scale = view distance * sensor / lens, clipping
            # from -clip_end/2 to clip_end/2 around the view's origin; the
            # core clips from 0, so the origin moves back by clip_end/2.
            scale = self.view_distance * VIEW_SENSOR[0] / lens
            plane = camera_export.viewplane('AUTO', scale, scale, 1.0, 0.0, 0.0, width, height, zoom=self.zoom)
            half = 0.5 * self.clip_end
            pos += rot[:, 2] * half
            clip, kind = (0.0, 2.0 * half), camera_export.ORTHOGRAPHIC
        else:
            plane = camera_export.viewplane('AUTO', *VIEW_SENSOR, lens, 0.0, 0.0, width, height, zoom=self.zoom)
            clip, kind = (self.clip_start, self.clip_end), camera_export.PERSPECTIVE
        out[:12] = np.hstack([rot, pos[:, None]]).ravel()
        out[12:16] = plane
        out[16:18] = clip
        out[18:24] = (kind, 0.0, 1.0, 0, 0.0, 1.0)
        return out

    def _scene_camera_row(self, depsgraph, width, height, warnings):
        import bpy
        obj = bpy.data.objects.get(self.camera) if self.camera else None
        if obj is None:
            obj = depsgraph.scene.camera
        if obj is None:
            raise export.ExportError("The viewport looks through a camera that is gone")
        obj = obj.evaluated_get(depsgraph)
        return camera_export.export_camera(None, depsgraph.scene_eval, obj, width, height, warnings,
                                           view=(self.zoom, self.offset))


class ViewportSession:
    """Renders one scene description at a time, progressively, on a thread.

    `restart(exported, settings)` hands it a new export.ExportedScene (its
    camera, width and height included) and the core settings; the thread
    builds the core scene (or, with `rebuild=False`, after navigation or a
    resize, only derives the last one through the new camera: no BVH build,
    Scene.with_camera), renders a sparse one-sample preview, then full
    passes of 1, 1, 2, 4, ... samples up to `samples`, each adding to a Film.
    Sample k of a pixel is the same whatever the pass, so the image after n
    samples is the final render's image of n samples.

    `image()` is the latest image (float32 height x width x 4, not to be written),
    `state()` it with its samples, `converged()` whether it is final. The
    thread never touches Blender data."""

    def __init__(self, threads=None, scene_factory=None):
        self.threads = max(1, threads or os.cpu_count() or 1)
        self._scene_factory = scene_factory
        self._lock = threading.Condition()
        self._job = None           # (generation, exported, settings, geometry)
        self._generation = 0
        self._geometry = 0         # counts restarts that change more than the camera
        self._base = None          # the last core scene built, and its geometry count
        self._base_geometry = -1
        self._current = None       # the core scene rendering now
        self._image = None
        self._shown = 0            # the generation the image is of
        self._samples = 0
        self._done = True
        self._version = 0
        self._error = None
        self._stop = False
        self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="kajiya-view")
        self._thread = threading.Thread(target=self._run, name="kajiya-viewport", daemon=True)
        self._thread.start()

    # -- main thread -------------------------------------------------------
    def restart(self, exported, settings, rebuild=True):
        """rebuild=False: only the camera or the size changed since the last restart."""
        with self._lock:
            self._generation += 1
            self._geometry += bool(rebuild)
            self._job = (self._generation, exported, dict(settings), self._geometry)
            self._done = False
            self._samples = 0
            if self._current is not None:
                self._current.cancel()
            self._lock.notify_all()

    def image(self):
        with self._lock:
            return self._image

    def state(self):
        """(image, version, samples, converged, error): one consistent snapshot."""
        with self._lock:
            return self._image, self._version, self._samples, self._done, self._error

    def converged(self):
        with self._lock:
            return self._done

    def wait(self, samples=None, timeout=60.0):
        """Blocks until the render has `samples` samples (or is done): for tests."""
        with self._lock:
            return self._lock.wait_for(
                lambda: self._error is not None or (self._shown == self._generation and (
                    self._done or (samples is not None and self._samples >= samples))), timeout)

    def stop(self):
        """Stops the thread and waits for it: nothing renders or holds the
        scene afterwards. Safe to call twice."""
        with self._lock:
            self._stop = True
            if self._current is not None:
                self._current.cancel()
            self._lock.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        self._pool.shutdown(wait=True)
        with self._lock:
            self._current = self._base = None

    @property
    def alive(self):
        return self._thread.is_alive()

    # -- the render thread -------------------------------------------------
    def _build(self, exported, settings, geometry):
        if self._base is not None and self._base_geometry == geometry:
            return self._base.with_camera(exported.camera, exported.width, exported.height)
        self._base = None  # free the old scene before building the new one
        from .native import _core
        factory = self._scene_factory or _core.Scene
        args, kwargs = exported.core_args()
        self._base = factory(*args, **kwargs, **settings)
        self._base_geometry = geometry
        return self._base

    def _run(self):
        while True:
            with self._lock:
                self._lock.wait_for(lambda: self._stop or self._job is not None)
                if self._stop:
                    return
                generation, exported, settings, geometry = self._job
                self._job = None
            samples = settings.pop("samples")
            denoising = settings.pop("denoise", None)
            try:
                scene = self._build(exported, settings, geometry)
            except (ValueError, TypeError, MemoryError) as e:
                with self._lock:
                    self._error = f"Kajiya could not build the scene: {e}"
                    self._done = True
                continue
            with self._lock:
                if self._stop or self._generation != generation:
                    continue   # already replaced: drop it unrendered
                self._current = scene
                self._error = None
            self._render(scene, generation, exported.width, exported.height, samples, denoising,
                         exported.catcher_mode())
            with self._lock:
                if self._current is scene:
                    self._current = None
            del scene

    def _publish(self, generation, image, samples, done):
        with self._lock:
            if self._generation != generation or self._stop:
                return False
            self._image, self._samples, self._shown = image, samples, generation
            self._done = done and self._job is None
            self._version += 1
            self._lock.notify_all()
            return True

    def _render(self, scene, generation, width, height, samples, denoising=None, catcher=None):
        """denoising: None, or (input passes, prefilter, start sample) of
        Viewport Denoise: from that sample on each picture is denoised.
        catcher: the film's shadow catcher mode (Film's catcher)."""
        tile_list = tiles(width, height, TILE)
        sparse = np.zeros((height, width), np.uint8)
        sparse[::PREVIEW_STEP, ::PREVIEW_STEP] = 1
        rgba = self._pass(scene, tile_list, 0, 1, sparse)
        if rgba is None:
            return
        # Each rendered pixel fills its block.
        ys = (np.arange(height) // PREVIEW_STEP) * PREVIEW_STEP
        xs = (np.arange(width) // PREVIEW_STEP) * PREVIEW_STEP
        preview = np.ascontiguousarray(rgba[0][ys][:, xs])
        if not self._publish(generation, _displayable(preview), 0, False):
            return
        oidn = denoise.find()[0] if denoising is not None else None
        guides = denoise.GUIDES[denoising[0]] if oidn is not None else ()
        film = Film(width, height, guides, catcher=catcher)
        full = (0, 0, width, height)
        start, batch = 0, 1
        while start < samples:
            batch = min(batch, samples - start)
            result = self._pass(scene, tile_list, start, batch, None, film)
            if result is None:
                return
            for tile, buf, sq, aov in result[1]:
                film.add(tile, batch, buf, sq, None, aov)
            start += batch
            image = film.tile_rgba(full)
            if oidn is not None and start >= denoising[2]:
                try:
                    image[..., :3] = oidn.filter(image[..., :3], *(film.tile_pass(g, full) for g in guides),
                                                 prefilter=denoising[1])
                except RuntimeError:  # OIDN's own error: the noisy picture
                    pass
            if not self._publish(generation, _displayable(image), start, start >= samples):
                return
            # 1, 1, 2, 4, ...: the image refreshes often at first, then each
            # refresh doubles the samples (halves the noise's variance).
            batch = start

    def _pass(self, scene, tile_list, start, batch, active, film=None):
        """One pass over every tile; (full image, [(tile, buf, sq, aov)]) or
        None if cancelled. aov: the film's data passes (the denoiser's guides)."""
        def work(tile):
            x, y, w, h = tile
            buf = np.empty((h, w, 4), np.float32)
            sq = np.empty((h, w), np.float32)
            aov = film.pass_buffers(w, h, start == 0) if film is not None else {}
            mask = None if active is None else np.ascontiguousarray(active[y:y + h, x:x + w])
            if mask is not None and not mask.any():
                buf[:] = 0.0
                return tile, buf, sq, aov, True
            info = scene.render_tile(x, y, w, h, start, batch, buf, sq, mask, **aov)
            return tile, buf, sq, aov, info["completed"]

        if self._stop:
            return None
        futures = [self._pool.submit(work, t) for t in tile_list]
        parts, ok = [], True
        for fut in futures:
            tile, buf, sq, aov, completed = fut.result()
            ok &= completed
            parts.append((tile, buf, sq, aov))
        if not ok or self._stop:
            return None
        height = max(t[1] + t[3] for t in tile_list)
        width = max(t[0] + t[2] for t in tile_list)
        full = np.zeros((height, width, 4), np.float32)
        for (x, y, w, h), buf, _, _ in parts:
            full[y:y + h, x:x + w] = buf
        return full, parts


def _displayable(rgba):
    """Premultiplied RGBA for an RGBA16F texture. Alpha is the film's: a
    transparent film and holdouts let the viewport's background through, as
    in Cycles' viewport."""
    out = np.nan_to_num(rgba, nan=0.0, posinf=HALF_MAX)
    np.clip(out, 0.0, HALF_MAX, out=out)
    np.clip(out[..., 3], 0.0, 1.0, out=out[..., 3])
    return out  # never written again: the session swaps in new arrays


def core_settings(settings, samples=None):
    """The core Scene's keyword settings from scene.kajiya, and the samples."""
    return {
        "shadow_rays": settings.shadow_rays, "max_bounces": settings.max_bounces, "seed": settings.seed,
        "use_mis": settings.use_mis, "branch_rays": settings.branch_rays,
        "caustic_fraction": settings.caustic_fraction if settings.use_caustic_sampling else 0.0,
        "clamp": settings.sample_clamp,
        "transparent_max_bounces": settings.transparent_max_bounces,
        "volume_max_bounces": settings.volume_max_bounces,
        "samples": settings.preview_samples if samples is None else samples,
    }


def preview_denoising(settings):
    """Viewport Denoise's (input passes, prefilter, start sample), or None."""
    if not settings.use_preview_denoising:
        return None
    return (settings.preview_denoising_input_passes, settings.preview_denoising_prefilter,
            settings.preview_denoising_start_sample)


class ViewportRender:
    """A RenderEngine's viewport state: the export cache, the session, the
    view it renders and the texture it draws."""

    def __init__(self, threads=None, scene_factory=None):
        self.cache = export.ExportCache()
        self.session = ViewportSession(threads, scene_factory)
        self.exported = None   # the last export, camera and size of the last restart
        self.view = None
        self.size = None
        self.settings = None
        self.texture = None
        self.texture_version = -1
        self.watching = False  # a _redraw_when_new timer is registered
        # The session stops however this goes: stop(), the engine's __del__,
        # or the last reference dropped without either (an engine whose RNA
        # Blender freed first cannot be relied on to run its code), at exit too.
        # The callback holds the session only, never this object.
        self._finalizer = weakref.finalize(self, self.session.stop)
        _LIVE.add(self)

    def update(self, depsgraph, view, width, height):
        """view_update: export what changed and restart."""
        warnings = []
        exported = self.cache.export(None, depsgraph, width, height, incremental=True, with_camera=False)
        warnings += exported.warnings
        camera = view.camera_row(depsgraph, width, height, warnings)
        settings = core_settings(depsgraph.scene.kajiya)
        settings["denoise"] = preview_denoising(depsgraph.scene.kajiya)
        if settings["denoise"] is not None:
            oidn, why = denoise.find()
            if oidn is None:
                warnings.append(f"Viewport Denoise is on, but {why}")
        # Selecting, renaming, ... also update the depsgraph: restart only
        # if the render would differ.
        same = (not self.cache.changed and self.exported is not None and settings == self.settings
                and (width, height) == self.size and np.array_equal(camera, self.exported.camera))
        self.exported = replace(exported, camera=camera, width=width, height=height)
        self.view, self.size, self.settings = view, (width, height), settings
        if not same:
            self.session.restart(self.exported, self.settings)
        return warnings

    def navigate(self, depsgraph, view, width, height):
        """view_draw: a new view or size restarts with a new camera only.
        Returns True if it restarted."""
        if self.exported is None or (view == self.view and (width, height) == self.size):
            return False
        camera = view.camera_row(depsgraph, width, height, [])
        self.exported = replace(self.exported, camera=camera, width=width, height=height)
        self.view, self.size = view, (width, height)
        self.session.restart(self.exported, self.settings, rebuild=False)
        return True

    def draw(self, engine, context, depsgraph):
        """Draws the latest image over the region (needs Blender's GPU context)."""
        import gpu
        from gpu_extras.presets import draw_texture_2d
        image, version, _, done, error = self.session.state()
        if image is not None:
            if self.texture is None or version != self.texture_version:
                h, w = image.shape[:2]
                pixels = gpu.types.Buffer('FLOAT', w * h * 4, image.ravel())
                self.texture = gpu.types.GPUTexture((w, h), format='RGBA16F', data=pixels)
                self.texture_version = version
            region = context.region
            gpu.state.blend_set('ALPHA_PREMULT')
            # Scene-linear into the viewport's buffer: Blender applies the view transform.
            engine.bind_display_space_shader(depsgraph.scene)
            draw_texture_2d(self.texture, (0, 0), region.width, region.height)
            engine.unbind_display_space_shader()
            gpu.state.blend_set('NONE')
        if error is not None:
            engine.update_stats("", error)
        if not self.watching and not (done or error is not None):
            import bpy
            self.watching = True
            bpy.app.timers.register(functools.partial(_redraw_when_new, weakref.ref(self)),
                                    first_interval=REDRAW_POLL)

    def stop(self):
        self._finalizer()  # once: later calls do nothing
        self.texture = None


def _redraw_when_new(ref):
    """A bpy.app.timers callback: redraws the 3D views when the session has
    published a picture not drawn yet, as Cycles redraws when its session has
    new samples. A tag_redraw at every draw instead redraws as fast as the
    main thread can, for nothing most of the time, on a core the render
    threads need. Unregisters (returns None) once the last picture is drawn
    or the render stopped; the next draw registers it again. It holds the
    ViewportRender by a weak reference and never the engine, whose RNA
    Blender may free at any time."""
    view = ref()
    if view is None or not view._finalizer.alive:
        return None
    image, version, _, done, error = view.session.state()
    drawn = image is None or version == view.texture_version
    if drawn and (done or error is not None):
        view.watching = False
        return None
    if not drawn:
        import bpy
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                if area.type == 'VIEW_3D':
                    for region in area.regions:
                        if region.type == 'WINDOW':
                            region.tag_redraw()
    return REDRAW_POLL


def stop_all():
    """Stops every viewport render (file load, add-on unregister)."""
    for view in list(_LIVE):
        view.stop()

