"""The Kajiya RenderEngine: exports the depsgraph, builds the core scene,
renders tiles on a thread pool and streams each into Blender's result.

The engine only schedules and reports: Blender data is read in `export`,
light transport happens in the core.
"""

import os
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

import bpy
import numpy as np

from . import export

# How often the render thread looks at finished tiles and at Esc.
POLL_SECONDS = 0.05


def _load_core():
    try:
        from . import _core
    except ImportError as e:  # not built: a clear message, not a traceback
        raise export.ExportError(f"Kajiya's native core is not built or cannot load ({e}); "
                                 "run ./tools/setup.sh") from e
    return _core


def tiles(width, height, size):
    """(x, y, w, h) tiles, top row first (Blender's y runs up)."""
    out = []
    for y in range(((height - 1) // size) * size, -1, -size):
        for x in range(0, width, size):
            out.append((x, y, min(size, width - x), min(size, height - y)))
    return out


def _format_time(seconds):
    m, s = divmod(seconds, 60.0)
    return f"{int(m):02d}:{s:05.2f}"


class KajiyaRenderEngine(bpy.types.RenderEngine):
    bl_idname = "KAJIYA"
    bl_label = "Kajiya"
    bl_use_shading_nodes_custom = False
    bl_use_preview = False

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)

    def render(self, depsgraph):
        scene = depsgraph.scene
        width, height = self.resolution_x, self.resolution_y
        try:
            core = _load_core()
            exported = export.export_scene(self, depsgraph, width, height)
        except export.ExportError as e:
            self.report({'ERROR'}, str(e))
            self.error_set(str(e))
            return
        for message in exported.warnings:
            self.report({'WARNING'}, message)
        settings = scene.kajiya
        args, kwargs = exported.core_args()
        try:
            core_scene = core.Scene(*args, **kwargs, shadow_rays=settings.shadow_rays,
                                    max_bounces=settings.max_bounces, seed=settings.seed,
                                    use_mis=settings.use_mis, branch_rays=settings.branch_rays,
                                    caustic_fraction=settings.caustic_fraction if settings.use_caustic_sampling
                                    else 0.0)
        except (ValueError, TypeError, MemoryError) as e:
            self.report({'ERROR'}, f"Kajiya could not build the scene: {e}")
            self.error_set(str(e))
            return
        stats = core_scene.stats()
        dropped = stats["dropped_nonfinite"] + stats["dropped_degenerate"]
        if dropped:
            self.report({'WARNING'}, f"Dropped {stats['dropped_nonfinite']} triangles with NaN or Inf "
                                     f"vertices and {stats['dropped_degenerate']} of zero area")
        if stats["dropped_lights"]:
            self.report({'WARNING'}, f"Dropped {stats['dropped_lights']} lights of zero size or power")
        if stats["triangles"] == 0 and stats["lights"] == 0:
            self.report({'WARNING'}, "Nothing to render: no geometry or lights, only the world")
        self._render_tiles(scene, core_scene, width, height, settings)

    def _render_tiles(self, scene, core_scene, width, height, settings):
        samples = settings.samples
        tile_list = tiles(width, height, settings.tile_size)
        threads = scene.render.threads if scene.render.threads_mode == 'FIXED' else (os.cpu_count() or 1)
        threads = max(1, min(threads, len(tile_list)))

        def work(tile):
            x, y, w, h = tile
            buf = np.empty((h, w, 4), np.float32)
            info = core_scene.render_tile(x, y, w, h, 0, samples, buf)
            return tile, buf, info

        t0 = time.perf_counter()
        rays = nonfinite = done = 0
        cancelled = False
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="kajiya") as pool:
            pending = {pool.submit(work, t) for t in tile_list}
            while pending:
                finished, pending = wait(pending, timeout=POLL_SECONDS, return_when=FIRST_COMPLETED)
                for fut in finished:
                    (x, y, w, h), buf, info = fut.result()
                    rays += info["rays"]
                    nonfinite += info["nonfinite"]
                    if not info["completed"]:
                        continue
                    self._write_tile(x, y, w, h, buf)
                    done += 1
                if not cancelled and self._should_stop():
                    cancelled = True
                    core_scene.cancel()
                    for fut in pending:
                        fut.cancel()
                elapsed = time.perf_counter() - t0
                self.update_progress(done / len(tile_list))
                self.update_stats("", self._stats_line(done, len(tile_list), samples, elapsed, rays))
        elapsed = time.perf_counter() - t0
        line = self._stats_line(done, len(tile_list), samples, elapsed, rays)
        self.update_stats("", line)
        print(f"Kajiya: {width}x{height}, {line}" + (" (cancelled)" if cancelled else ""), flush=True)
        if nonfinite:
            self.report({'WARNING'}, f"{nonfinite} samples were NaN or Inf and were discarded")

    def _write_tile(self, x, y, w, h, buf):
        """One finished tile into the render result: it shows at once."""
        result = self.begin_result(x, y, w, h)
        result.layers[0].passes["Combined"].rect.foreach_set(buf.ravel())
        self.end_result(result)

    def _should_stop(self):
        return self.test_break()

    @staticmethod
    def _stats_line(done, total, samples, elapsed, rays):
        rate = rays / elapsed / 1e6 if elapsed > 0 else 0.0
        return (f"Sample {samples}/{samples} | Tiles {done}/{total} | Time {_format_time(elapsed)} | "
                f"{rate:.2f} Mrays/s")


classes = (KajiyaRenderEngine,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
