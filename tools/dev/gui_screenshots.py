"""Inside Blender's full interface (under Xvfb): Kajiya's screenshots.

    blender FILE.blend --python tools/dev/gui_screenshots.py -- OUTDIR [STATES]

Run by tools/dev/screenshots.sh (which says how it is set up); STATES is a
comma-separated subset of `output,mesh,properties,render,viewport` (all by
default).
Drives the interface with bpy.app.timers, one state after another, and
captures the X screen with `xwd -root` (Blender's own screenshot operator
gives a black image under Xvfb's software OpenGL):

  properties  Properties editor on the Render tab, widened and made taller so
              Kajiya's Sampling and Light Paths panels show;
              the 3D viewport looks through the camera in Solid shading.
  output      The same editor on the Output tab: Blender's Format, Frame
              Range, Output (and the closed Metadata, Post Processing).
  mesh        The same editor on the Object Data tab of a Cornell box mesh:
              Vertex Groups, Shape Keys, UV Maps, Color Attributes,
              Attributes and the closed panels below them.
  render      Render > Render Image (render.render 'INVOKE_DEFAULT'): the
              render window, opened over the main one, captured every
              CAPTURE_SECONDS while Kajiya streams tiles into it; the frame
              about half done is kept (the whole screen; render_window.png is
              the window alone, render_final.png the finished one).
  viewport    The 3D viewport in Rendered shading, looking through the
              camera, captured until it has converged: Kajiya's viewport
              session says it is done and its last picture is drawn (or
              VIEWPORT_SECONDS pass).

Writes OUTDIR/properties.png, output.png, mesh.png and viewport.png (cropped to the editor),
render.png (the screen), *_screen.png (the whole screen of the others),
OUTDIR/shots.json (rectangles, times, which Kajiya panels Blender drew, what
each state saw) and prints KAJIYA_GUI_STATE lines and KAJIYA_GUI_DONE last;
on an error it prints the traceback and KAJIYA_GUI_FAILED and quits.
"""

import json
import os
import subprocess
import sys
import time
import traceback

import bpy
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import xwd  # noqa: E402  (tools/dev/xwd.py, copied next to this script)

CAPTURE_SECONDS = 1.0
RENDER_TIMEOUT = 300.0
VIEWPORT_SECONDS = 150.0
VIEWPORT_SAMPLES = 16
SETTLE_SECONDS = 2.0  # for the interface to redraw after a change
# Long enough for the tiles to arrive one by one over several captures.
RENDER_RESOLUTION, RENDER_SAMPLES, TILE_SIZE = 448, 24, 64

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
OUT = os.path.abspath(args[0] if args else "screenshots")
STATES = (args[1] if len(args) > 1 else "output,mesh,properties,render,viewport").split(",")
os.makedirs(OUT, exist_ok=True)
log = {"blender": bpy.app.version_string, "states": {}}


KAJIYA_PANELS = ("RENDER_PT_kajiya_sampling", "RENDER_PT_kajiya_sampling_render", "RENDER_PT_kajiya_light_paths")
# Blender's own panels (open by default) that Kajiya must show on the Output
# and mesh data tabs, as Cycles does.
OUTPUT_PANELS = ("RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_output")
MESH_PANELS = ("DATA_PT_vertex_groups", "DATA_PT_shape_keys")
drawn = set()  # the watched panels Blender has drawn


def watch_panel(name):
    """Appends a draw function to the panel: Blender runs it after the
    panel's own draw (even one that raised: its traceback goes to the
    console), so it records that the panel was drawn in this editor."""
    def hook(self, context):
        drawn.add(name)
    getattr(bpy.types, name).append(hook)


def capture(name):
    path = os.path.join(OUT, name + ".xwd")
    subprocess.run(["xwd", "-root", "-silent", "-out", path], check=True)
    return path


def screen_rect(window, area=None):
    """(x, y, w, h) on the X screen, from the top left, of a window or one of
    its areas (Blender's area.y runs up from the window's bottom)."""
    if area is None:
        return [window.x, window.y, window.width, window.height]
    top = window.height - (area.y + area.height)
    return [window.x + area.x, window.y + top, area.width, area.height]


def save(name, rgb, rect=None):
    """OUTDIR/name.png: the screen, or the rectangle of it."""
    xwd.write_png(os.path.join(OUT, name + ".png"), rgb if rect is None else xwd.crop(rgb, *rect))


def main_window():
    return bpy.context.window_manager.windows[0]


def find_area(window, kind):
    areas = [a for a in window.screen.areas if a.type == kind]
    if not areas:
        raise RuntimeError(f"no {kind} area in the window's screen {window.screen.name}")
    return max(areas, key=lambda a: a.width * a.height)


def move_edge(window, x, y, delta):
    """Drags the area edge through (x, y) (window coordinates, y up) by
    `delta` pixels, as a mouse would. The operator refuses while the
    screen has an active region (the pointer over one), so the pointer is
    moved onto the edge first and the event loop runs once."""
    window.cursor_warp(x, y)
    yield 0.3
    with bpy.context.temp_override(window=window, screen=window.screen):
        bpy.ops.screen.area_move(x=x, y=y, delta=delta)


_widened = []


def widen_properties(win):
    """Once: widen the right-hand column (the edge left of Properties moves
    left), then give Properties the Outliner's height but for a few rows."""
    if _widened:
        return
    props = find_area(win, 'PROPERTIES')
    yield from move_edge(win, props.x - 1, props.y + props.height // 2, -(460 - props.width))
    outliner = find_area(win, 'OUTLINER')
    yield from move_edge(win, props.x + props.width // 2, props.y + props.height,
                         max(0, outliner.height - 140))
    _widened.append(True)


def properties_tab(name, tab):
    """The Properties editor on `tab`, captured as OUTDIR/name.png."""
    win = main_window()
    scene = bpy.context.scene
    view = find_area(win, 'VIEW_3D')
    yield from widen_properties(win)
    props = find_area(win, 'PROPERTIES')
    props.spaces.active.context = tab
    drawn.clear()
    space = view.spaces.active
    space.shading.type = 'SOLID'
    space.region_3d.view_perspective = 'CAMERA'
    yield SETTLE_SECONDS
    full = xwd.read_xwd(capture(name))
    props = find_area(win, 'PROPERTIES')
    rect = screen_rect(win, props)
    save(name, full, rect)
    save(name + "_screen", full)
    rgb = xwd.crop(full, *rect)
    log["states"][name] = {"rect": rect, "engine": scene.render.engine, "tab": props.spaces.active.context,
                           "drawn_panels": sorted(drawn),
                           "mean": float(rgb.mean()), "std": float(rgb.std())}


def state_properties():
    yield from properties_tab("properties", 'RENDER')


def state_output():
    yield from properties_tab("output", 'OUTPUT')


def state_mesh():
    # The largest mesh of the scene, active and selected: its data tab.
    view_layer = bpy.context.view_layer
    meshes = [o for o in view_layer.objects if o.type == 'MESH']
    if not meshes:
        raise RuntimeError("no mesh object in the scene")
    ob = max(meshes, key=lambda o: len(o.data.polygons))
    selected, active = [o for o in view_layer.objects if o.select_get()], view_layer.objects.active
    for o in view_layer.objects:
        o.select_set(o == ob)
    view_layer.objects.active = ob
    # The editor offers the object's tabs once it has redrawn with it.
    find_area(main_window(), 'PROPERTIES').tag_redraw()
    yield SETTLE_SECONDS
    yield from properties_tab("mesh", 'DATA')
    log["states"]["mesh"]["object"] = ob.name
    # The other states' screenshots show the file's own selection.
    for o in view_layer.objects:
        o.select_set(o in selected)
    view_layer.objects.active = active


def state_render():
    win = main_window()
    view = find_area(win, 'VIEW_3D')
    bpy.context.preferences.view.render_display_type = 'WINDOW'
    # The render window opens centred on the pointer: centre it on the screen.
    win.cursor_warp(win.width // 2, win.height // 2)
    yield 0.3
    with bpy.context.temp_override(window=win, screen=win.screen, area=view):
        bpy.ops.render.render('INVOKE_DEFAULT')
    t0 = time.monotonic()
    frames = []
    while True:
        yield CAPTURE_SECONDS
        running = bpy.app.is_job_running('RENDER')
        frames.append((time.monotonic() - t0, capture(f"render_{len(frames):03d}")))
        if not running:
            break
        if time.monotonic() - t0 > RENDER_TIMEOUT:
            raise RuntimeError(f"the render still runs after {RENDER_TIMEOUT} s")
    rwin = [w for w in bpy.context.window_manager.windows if w != win]
    if not rwin:
        raise RuntimeError("render.render('INVOKE_DEFAULT') opened no render window")
    rwin = rwin[-1]
    rect = screen_rect(rwin)
    final = xwd.crop(xwd.read_xwd(frames[-1][1]), *rect).astype(np.int16)
    # How much of the window already shows its final pixels: the UI around
    # the image is the same from the start, the tiles arrive one by one.
    done = []
    for t, path in frames[:-1]:
        img = xwd.crop(xwd.read_xwd(path), *rect).astype(np.int16)
        done.append(float((np.abs(img - final).max(axis=2) <= 2).mean()))
    if len(done) < 3:
        raise RuntimeError(f"the render took {frames[-1][0]:.1f} s: too fast to catch tiles arriving")
    lo, hi = min(done), max(done)
    pick = min(range(len(done)), key=lambda i: abs(done[i] - (lo + hi) / 2))
    rgb = xwd.read_xwd(frames[pick][1])
    save("render", rgb)  # the whole screen: Kajiya's panels, the render window, the progress bar
    save("render_window", rgb, rect)
    save("render_final", final.astype(np.uint8))
    log["states"]["render"] = {"rect": rect, "frames": len(frames), "seconds": frames[-1][0],
                               "picked": pick, "picked_at_s": frames[pick][0],
                               "done_fraction": done, "picked_done": done[pick]}
    for _, path in frames:
        os.remove(path)
    with bpy.context.temp_override(window=rwin):
        bpy.ops.wm.window_close()


def viewport_converged():
    """Every live viewport render of the add-on (its viewport module, however
    the extension is named) is done and has drawn its last picture."""
    views = [v for name, m in list(sys.modules.items()) if name.endswith(".viewport") and hasattr(m, "_LIVE")
             for v in list(m._LIVE) if v._finalizer.alive]
    if not views:
        return False
    for v in views:
        image, version, _, done, error = v.session.state()
        if error is not None:
            raise RuntimeError(f"the viewport render failed: {error}")
        if not done or version != v.texture_version:
            return False
    return True


def state_viewport():
    win = main_window()
    view = find_area(win, 'VIEW_3D')
    space = view.spaces.active
    space.region_3d.view_perspective = 'CAMERA'
    try:
        space.shading.type = 'RENDERED'
    except TypeError as e:  # the enum lacks RENDERED for an engine without view_draw
        raise RuntimeError("the 3D viewport offers no Rendered shading for Kajiya "
                           f"(the engine has no view_update/view_draw): {e}") from None
    rect = screen_rect(win, view)
    # The viewport asks for a redraw when it has a new picture (a timer of
    # the add-on's); a draw handler counts the redraws.
    draws = []
    handle = bpy.types.SpaceView3D.draw_handler_add(lambda: draws.append(time.monotonic()),
                                                    (), 'WINDOW', 'POST_PIXEL')
    t0 = time.monotonic()
    prev, changes, n = None, [], 0
    try:
        while True:
            yield CAPTURE_SECONDS
            img = xwd.read_xwd(capture("viewport"))
            now = time.monotonic() - t0
            cur = xwd.crop(img, *rect)
            if prev is None or not np.array_equal(prev, cur):
                changes.append(round(now, 1))
            prev = cur
            n += 1
            if (len(changes) > 1 and viewport_converged()) or now > VIEWPORT_SECONDS:
                break
    finally:
        bpy.types.SpaceView3D.draw_handler_remove(handle, 'WINDOW')
    save("viewport", img, rect)
    save("viewport_screen", img)
    # A black or flat area would mean nothing was drawn.
    log["states"]["viewport"] = {"rect": rect, "frames": n, "seconds": round(now, 1),
                                 "changed_at_s": changes, "redraws": len(draws),
                                 "longest_redraw_gap_s": round(max(np.diff(draws), default=0.0), 2),
                                 "converged": not now > VIEWPORT_SECONDS,
                                 "mean": float(cur.mean()), "std": float(cur.std())}
    space.shading.type = 'SOLID'


def setup():
    scene = bpy.context.scene
    try:
        scene.render.engine = 'KAJIYA'
    except TypeError:
        raise RuntimeError("the Kajiya extension is not enabled: no KAJIYA render engine") from None
    scene.render.resolution_x = scene.render.resolution_y = RENDER_RESOLUTION
    scene.render.resolution_percentage = 100
    scene.kajiya.samples = RENDER_SAMPLES
    scene.kajiya.tile_size = TILE_SIZE
    if hasattr(scene.kajiya, "preview_samples"):  # the viewport's own samples
        scene.kajiya.preview_samples = VIEWPORT_SAMPLES
    for name in KAJIYA_PANELS + OUTPUT_PANELS + MESH_PANELS:
        watch_panel(name)


def run():
    setup()
    for name in STATES:
        t = time.monotonic()
        yield from {"properties": state_properties, "output": state_output, "mesh": state_mesh,
                    "render": state_render, "viewport": state_viewport}[name]()
        log["states"][name]["state_seconds"] = round(time.monotonic() - t, 1)
        print(f"KAJIYA_GUI_STATE {name} {json.dumps(log['states'][name])}", flush=True)
    for f in os.listdir(OUT):
        if f.endswith(".xwd"):
            os.remove(os.path.join(OUT, f))
    with open(os.path.join(OUT, "shots.json"), "w") as f:
        json.dump(log, f, indent=1)


steps = run()


def tick():
    try:
        return next(steps)
    except StopIteration:
        print("KAJIYA_GUI_DONE", flush=True)
        bpy.ops.wm.quit_blender()
    except Exception:
        traceback.print_exc()
        print("KAJIYA_GUI_FAILED", flush=True)
        bpy.ops.wm.quit_blender()  # screenshots.sh sees no KAJIYA_GUI_DONE
    return None


# Blender's session files (autosave, quit.blend) go with the work directory,
# not into the chroot's /tmp.
prefs = bpy.context.preferences
prefs.filepaths.temporary_directory = os.path.dirname(OUT)
prefs.filepaths.use_auto_save_temporary_files = False
bpy.app.timers.register(tick, first_interval=SETTLE_SECONDS)
