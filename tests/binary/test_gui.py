"""Blender's full interface draws Kajiya's Render Properties, and Blender's
own Output and mesh data panels with Kajiya selected.

tools/dev/screenshots.sh OUT properties,output,mesh: the extension zip installed into the
Blender 4.3.2 of tests/binary's chroot (tools/dev/provision_blender.sh gui adds
Xvfb, Mesa's software OpenGL and xwd to it), the
Cornell box opened in the real GUI under Xvfb, the engine set to Kajiya, the
Properties editor on the Render, Output and (a mesh's) Object Data tabs, the
screen captured with `xwd -root` for each.

What it asserts, and what breaks it:
  - the run succeeds and Blender's console holds no Python traceback (a
    panel whose draw() raises prints one, and its panel stays empty);
  - Blender drew Sampling, its Render subpanel and Light Paths on the Render tab,
    Format, Frame Range and Output on the Output tab, Vertex Groups and Shape
    Keys on the mesh's data tab (the panels open by default)
    (gui_screenshots.py appends a draw function to each panel, which Blender
    runs after the panel's own, even one that raised; a panel whose poll()
    refuses Kajiya, or that is not registered, never runs it);
  - the captured Properties editor is neither black nor flat (a capture
    that missed the GL drawing is uniform).
What breaks each: a `1 / 0` in RENDER_PT_kajiya_light_paths.draw fails the
first (ZeroDivisionError in the console); a watched panel that Kajiya does
not enable, or that is closed by default, the second.

The README's other screenshots (tools/dev/screenshots.sh with every state)
take minutes and are not run here.
"""

import json
import os
import shutil
import struct
import subprocess
import zlib

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCREENSHOTS = os.path.join(ROOT, "tools", "dev", "screenshots.sh")
KAJIYA_PANELS = ["RENDER_PT_kajiya_light_paths", "RENDER_PT_kajiya_sampling", "RENDER_PT_kajiya_sampling_render"]
# Blender's own panels Kajiya had left out (issue 20), open by default.
OUTPUT_PANELS = ["RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_output"]
MESH_PANELS = ["DATA_PT_shape_keys", "DATA_PT_vertex_groups"]


def read_png(path):
    """The 8-bit RGB, filter-0 PNGs tools/dev/xwd.py writes, as (h, w, 3) uint8."""
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    i, idat = 8, b""
    while i < len(data):
        n, kind = struct.unpack(">I4s", data[i:i + 8])
        body = data[i + 8:i + 8 + n]
        if kind == b"IHDR":
            w, h, depth, colour = struct.unpack(">IIBB", body[:10])
            assert (depth, colour) == (8, 2), (depth, colour)
        elif kind == b"IDAT":
            idat += body
        i += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    assert (raw[:, 0] == 0).all()
    return raw[:, 1:].reshape(h, w, 3)


def test_gui_draws_kajiyas_render_panels(tmp_path):
    if os.environ.get("BLENDER"):
        if not (shutil.which("xvfb-run") and shutil.which("xwd")):
            pytest.skip("SKIPPED LOUDLY: the GUI test with $BLENDER needs xvfb-run and xwd on the host")
    elif os.geteuid() != 0 or not all(shutil.which(t) for t in ("chroot", "unshare")):
        pytest.skip("SKIPPED LOUDLY: the GUI test needs root, chroot and unshare for the Blender chroot "
                    "(tools/dev/provision_blender.sh), or BLENDER=/path/to/blender (>= 4.2) and xvfb-run")
    p = subprocess.run(["bash", SCREENSHOTS, str(tmp_path), "properties,output,mesh"], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, f"screenshots.sh exited {p.returncode}\n{p.stdout[-3000:]}\n{p.stderr[-6000:]}"
    states = {}
    for line in p.stderr.splitlines():
        if line.startswith("KAJIYA_GUI_STATE "):
            _, name, data = line.split(" ", 2)
            states[name] = json.loads(data)
    print(f"GUI: {states}")
    for name, panels in (("properties", KAJIYA_PANELS), ("output", OUTPUT_PANELS), ("mesh", MESH_PANELS)):
        state = states[name]
        assert state["engine"] == "KAJIYA"
        assert state["drawn_panels"] == panels, (name, state["drawn_panels"])

        img = read_png(tmp_path / f"gui_{name}.png").astype(np.float64)
        h, w = img.shape[:2]
        assert w >= 300 and h >= 500, (w, h)  # the editor widened and heightened as asked
        # Blender's default theme: dark grey panels (about 40-60), light text and fields.
        assert 15 < img.mean() < 200 and img.std() > 10, (img.mean(), img.std())
        assert (img.max(axis=2) > 200).mean() > 0.002, "no light text in the Properties editor"
