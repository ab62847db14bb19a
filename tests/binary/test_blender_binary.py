"""The packaged extension in a real Blender binary.

Debian trixie's Blender 4.3.2 (Python 3.13) in a cached chroot
(tools/dev/provision_blender.sh; $BLENDER, a Blender >= 4.2 executable, is used
instead when set). The test builds dist/kajiya-<v>-linux_x64.zip
(tools/build_extension.sh), validates it with Blender's validator, installs it
with `blender --command extension install-file -r user_default -e`, and
renders a 32x32, 16-sample Cornell box with `blender -b FILE -E KAJIYA -o
//out_ -F OPEN_EXR -f 1`. The same .blend is then rendered by the bpy module
(Blender 5.0.1, Python 3.11) with the add-on and wheel unpacked from the same
zip, and the two EXRs must agree.

The .blend is made by the binary itself: Blender 5.0 writes a file header
4.3 cannot read ("incomplete header, may be from a newer version of
Blender"), while 5.0 opens 4.3's files.

Agreement: both renders run the same core binary (the wheel's
_core.abi3.so) with the same seed and samples, and a Kajiya sample's random
numbers depend only on its pixel and index, so the images are the same up to
what the two Blenders hand the core: float32 vertices, matrices and colours
computed by different builds (and numpy 1.x vs 2.x in the export). A last-bit
difference in an input moves hit points by an ulp, which changes the radiance
of a path by about 1e-6 relatively, except where it flips a discrete choice
(a Russian-roulette or BSDF-lobe draw, a ray grazing an edge): then one of the
16 samples in that pixel takes another path. So: the mean absolute
difference relative to the mean pixel value must be below 1e-4, and at most
2% of the pixels (20 of 1024) may differ by more than 1e-4 relatively.
Measured on this machine: bit-identical (0 differing pixels).

Runtime, two cores: about 7 s with the chroot cached (the core compiled
afresh included); about 2 min 50 s on a machine without it, which creates
the 1.4 GB chroot (debootstrap and apt-get from Debian's mirror) first.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import zipfile

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PROVISION = os.path.join(ROOT, "tools", "dev", "provision_blender.sh")
BUILD = os.path.join(ROOT, "tools", "build_extension.sh")
VENV_PY = os.path.join(ROOT, ".venv", "bin", "python")
RESOLUTION, SAMPLES, SEED = 32, 16, 0
REFERENCE_SAMPLES = 1024  # the denoise check's converged image
MEAN_REL_TOL, PIXEL_REL_TOL, MAX_PIXEL_FRACTION = 1e-4, 1e-4, 0.02

# Inside Blender: Kajiya's settings on the Cornell box (the add-on is enabled
# by then; scenes/cornell_box.py resets to factory settings, so it runs first,
# in its own process).
SETTINGS_PY = f"""
import sys, bpy
out = sys.argv[sys.argv.index("--") + 1]
s = bpy.context.scene
s.render.engine = 'KAJIYA'
assert s.render.engine == 'KAJIYA', "the Kajiya extension is not enabled"
s.render.resolution_x = s.render.resolution_y = {RESOLUTION}
s.render.resolution_percentage = 100
s.kajiya.samples = {SAMPLES}
s.kajiya.seed = {SEED}
im = s.render.image_settings
if hasattr(im, "media_type"):
    im.media_type = 'IMAGE'
im.file_format = 'OPEN_EXR'
im.color_mode = 'RGBA'
im.color_depth = '32'
im.exr_codec = 'ZIP'
bpy.ops.wm.save_as_mainfile(filepath=out)
print("KAJIYA_SAVED", out)
"""

# In the bpy module: the add-on and its wheel as unpacked from the zip, the
# .blend rendered as `blender -b` would, both EXRs read back into .npy.
BPY_RENDER_PY = """
import sys
pkgs, site, blend, out, exr_other, npy_out, npy_other = sys.argv[1:8]
sys.path[:0] = [pkgs, site]
import numpy as np
import bpy
bpy.ops.wm.open_mainfile(filepath=blend)
import kajiya
kajiya.register()
import kajiya.native
assert kajiya.native._core.__name__ == "kajiya_core._core", kajiya.native._core
s = bpy.context.scene
assert s.render.engine == 'KAJIYA'
s.render.use_file_extension = False
s.render.filepath = out
assert 'FINISHED' in bpy.ops.render.render(write_still=True)

def read(path, npy):
    img = bpy.data.images.load(path, check_existing=False)
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    np.save(npy, px.reshape(h, w, 4))

read(out, npy_out)
read(exr_other, npy_other)
"""


# Denoise on in the installed extension: Debian's Blender has no OIDN of its
# own, so this is the extension's oidn wheel, in its worker process.
DENOISE_PY = """
import sys
import bpy
out, denoise, samples = sys.argv[sys.argv.index("--") + 1:]
s = bpy.context.scene
assert s.render.engine == 'KAJIYA'
s.kajiya.use_denoising = denoise == "1"
s.kajiya.samples = int(samples)
s.render.resolution_x = s.render.resolution_y = 64  # OIDN wants more than the 32 px of the check above
s.render.use_file_extension = False
s.render.filepath = out
assert 'FINISHED' in bpy.ops.render.render(write_still=True)
"""

READ_PY = """
import sys
import bpy
import numpy as np
for src, dst in zip(sys.argv[1::2], sys.argv[2::2]):
    img = bpy.data.images.load(src, check_existing=False)
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    np.save(dst, px.reshape(img.size[1], img.size[0], 4))
"""


# Inside Blender: a user's scene of what Kajiya models beyond the thesis,
# built with the Blender that renders it (4.3's API): a Principled with coat,
# sheen, an image's alpha and a normal map, a Noise roughness on Generated
# coordinates, a Light Path mix, a Sky Texture world, an area light's Spread,
# light and data passes and Cryptomatte, then the same through an
# equirectangular camera. Plain lists, not numpy: the binary's Python is its own.
USER_SCENE_PY = """
import sys, math, bpy
out = sys.argv[sys.argv.index("--") + 1]
for o in list(bpy.data.objects):  # the startup file's; a factory reset would disable the extension
    bpy.data.objects.remove(o)
s = bpy.context.scene
s.render.engine = 'KAJIYA'
s.render.resolution_x = s.render.resolution_y = 32
s.kajiya.samples = 4
w = bpy.data.worlds.new("Sky")
w.use_nodes = True
sky = w.node_tree.nodes.new("ShaderNodeTexSky")
w.node_tree.links.new(sky.outputs["Color"], w.node_tree.nodes["Background"].inputs["Color"])
s.world = w
def image(name, rgba, non_color=False):
    img = bpy.data.images.new(name, 4, 4, alpha=True)
    if non_color:
        img.colorspace_settings.name = "Non-Color"
    img.pixels.foreach_set([c for i in range(16) for c in rgba(i)])
    return img
m = bpy.data.materials.new("User")
m.use_nodes = True
nt = m.node_tree
p = nt.nodes["Principled BSDF"]
p.inputs["Coat Weight"].default_value = 0.5
p.inputs["Sheen Weight"].default_value = 0.5
tex = nt.nodes.new("ShaderNodeTexImage")
tex.image = image("Leaf", lambda i: (0.8, 0.3 + 0.04 * i, 0.1, 1.0 if i % 3 else 0.0))
tex.interpolation, tex.extension = 'Cubic', 'MIRROR'
nt.links.new(tex.outputs["Color"], p.inputs["Base Color"])
nt.links.new(tex.outputs["Alpha"], p.inputs["Alpha"])
ntex = nt.nodes.new("ShaderNodeTexImage")
ntex.image = image("Bumps", lambda i: (0.5 + 0.02 * i, 0.5, 1.0, 1.0), non_color=True)
nmap = nt.nodes.new("ShaderNodeNormalMap")
nt.links.new(ntex.outputs["Color"], nmap.inputs["Color"])
nt.links.new(nmap.outputs["Normal"], p.inputs["Normal"])
noise = nt.nodes.new("ShaderNodeTexNoise")
nt.links.new(noise.outputs["Fac"], p.inputs["Roughness"])
lp = nt.nodes.new("ShaderNodeLightPath")
mix = nt.nodes.new("ShaderNodeMixShader")
clear = nt.nodes.new("ShaderNodeBsdfTransparent")
out_node = nt.nodes["Material Output"]
nt.links.new(lp.outputs["Is Shadow Ray"], mix.inputs["Fac"])
nt.links.new(p.outputs[0], mix.inputs[1])
nt.links.new(clear.outputs[0], mix.inputs[2])
nt.links.new(mix.outputs[0], out_node.inputs["Surface"])
bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0)
bpy.context.object.data.materials.append(m)
bpy.ops.mesh.primitive_plane_add(size=10.0, location=(0.0, 0.0, -1.0))
light = bpy.data.lights.new("Soft", 'AREA')
light.energy, light.size, light.spread = 500.0, 2.0, math.radians(60.0)
lamp = bpy.data.objects.new("Soft", light)
lamp.location = (1.0, -1.0, 4.0)
s.collection.objects.link(lamp)
cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
cam.location, cam.rotation_euler = (0.0, -6.0, 1.0), (math.radians(85.0), 0.0, 0.0)
s.collection.objects.link(cam)
s.camera = cam
vl = s.view_layers[0]
for name in ("use_pass_diffuse_direct", "use_pass_glossy_indirect", "use_pass_mist", "use_pass_ambient_occlusion",
             "use_pass_object_index", "use_pass_cryptomatte_object"):
    setattr(vl, name, True)
im = s.render.image_settings
s.render.use_file_extension = False
for fmt, path in (('OPEN_EXR', out), ('OPEN_EXR_MULTILAYER', out.replace(".exr", "_layers.exr"))):
    im.file_format = fmt
    s.render.filepath = path
    assert 'FINISHED' in bpy.ops.render.render(write_still=True)
cam.data.type = 'PANO'
cam.data.panorama_type = 'EQUIRECTANGULAR'
im.file_format = 'OPEN_EXR'
s.render.filepath = out.replace(".exr", "_pano.exr")
assert 'FINISHED' in bpy.ops.render.render(write_still=True)
print("KAJIYA_USER_SCENE_DONE")
"""


def _run(cmd, timeout=600, env=None, stderr=True):
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if p.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited {p.returncode}\n--- stdout\n{p.stdout[-4000:]}"
                             f"\n--- stderr\n{p.stderr[-4000:]}")
    return p.stdout + p.stderr if stderr else p.stdout


class Blender:
    """A Blender >= 4.2 binary: Debian trixie's in the chroot, or $BLENDER.
    `work` is a host directory the binary sees at `inner(path)`."""

    def __init__(self):
        self.external = bool(os.environ.get("BLENDER"))
        if not self.external and os.geteuid() != 0:
            pytest.skip("SKIPPED LOUDLY: the Blender binary test needs root to create its chroot "
                        "(tools/dev/provision_blender.sh), or BLENDER=/path/to/blender (>= 4.2)")
        if not self.external and not all(shutil.which(t) for t in ("chroot", "unshare")):
            pytest.skip("SKIPPED LOUDLY: the Blender binary test needs chroot and unshare "
                        "(or BLENDER=/path/to/blender)")
        # Provisioning failures (no network, no disk) are failures, not skips:
        # on CI's machine the chroot is cached and must be there.
        out = _run(["bash", PROVISION], timeout=1800, stderr=False).strip().splitlines()
        self.location = out[-1]
        base = tempfile.gettempdir() if self.external else os.path.join(self.location, "tmp")
        self.work = tempfile.mkdtemp(prefix="kajiya-binary-", dir=base)
        self.home = os.path.join(self.work, "home")
        os.makedirs(self.home)

    def inner(self, path):
        """`path` (under work) as the binary sees it."""
        if self.external:
            return path
        return "/" + os.path.relpath(path, self.location)

    def __call__(self, *args, timeout=600):
        env = dict(os.environ, KAJIYA_BLENDER_HOME=self.inner(self.home))
        if self.external:
            env["HOME"] = self.home  # keep the user's preferences and extensions out of it
        return _run(["bash", PROVISION, "run", *args], timeout=timeout, env=env)

    def close(self):
        shutil.rmtree(self.work, ignore_errors=True)


@pytest.fixture(scope="module")
def blender():
    b = Blender()
    yield b
    b.close()


@pytest.fixture(scope="module")
def extension_zip():
    out = _run(["bash", BUILD], timeout=600, stderr=False)
    path = out.strip().splitlines()[-1]
    assert os.path.isfile(path) and path.endswith("-linux_x64.zip"), out
    return path


def test_zip_layout(extension_zip):
    import tomllib
    with zipfile.ZipFile(extension_zip) as z:
        names = set(z.namelist())
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
        wheel_name = manifest["wheels"][0][len("./"):]
        wheel = zipfile.ZipFile(z.open(wheel_name))
    assert manifest["platforms"] == ["linux-x64"]
    # PyPI's oidn wheel beside the core: Blender builds without OIDN (Debian's) denoise through it.
    assert any(w.startswith("./wheels/oidn-") for w in manifest["wheels"][1:]), manifest["wheels"]
    assert wheel_name.startswith(f"wheels/kajiya_core-{manifest['version']}-cp311-abi3-")
    assert wheel_name.endswith(("-manylinux_2_28_x86_64.whl", "-linux_x86_64.whl"))
    assert {"__init__.py", "native.py", "engine.py", "export/lights.py", wheel_name} <= names
    assert not [n for n in names if n.startswith("core/") or "__pycache__" in n or n.endswith((".so", ".pyc"))]
    wnames = set(wheel.namelist())
    info = f"kajiya_core-{manifest['version']}.dist-info/"
    assert {"kajiya_core/__init__.py", "kajiya_core/_core.abi3.so", info + "METADATA",
            info + "WHEEL", info + "RECORD"} <= wnames
    assert "Root-Is-Purelib: false" in wheel.read(info + "WHEEL").decode()


def test_blender_binary_renders_like_bpy(blender, extension_zip, tmp_path):
    work = blender.work
    zip_in = os.path.join(work, os.path.basename(extension_zip))
    shutil.copy(extension_zip, zip_in)
    shutil.copy(os.path.join(ROOT, "scenes", "cornell_box.py"), os.path.join(work, "cornell_box.py"))
    with open(os.path.join(work, "settings.py"), "w") as f:
        f.write(SETTINGS_PY)
    I = blender.inner

    out = blender("--version")
    assert "Blender" in out
    version = out.split("Blender", 1)[1].split()[0]
    print(f"binary: Blender {version} ({'$BLENDER' if blender.external else blender.location})")

    out = blender("-noaudio", "--command", "extension", "validate", I(zip_in))
    assert "Success" in out, out
    out = blender("-noaudio", "--command", "extension", "install-file", "-r", "user_default", "-e", I(zip_in))
    assert 'Installed "kajiya"' in out, out

    base, blend = os.path.join(work, "base.blend"), os.path.join(work, "cornell.blend")
    blender("-b", "--factory-startup", "-noaudio", "--python", I(os.path.join(work, "cornell_box.py")),
            "--", I(base))
    out = blender("-b", "-noaudio", I(base), "--python", I(os.path.join(work, "settings.py")), "--", I(blend))
    assert "KAJIYA_SAVED" in out, out
    out = blender("-b", "-noaudio", I(blend), "-E", "KAJIYA", "-o", "//out_", "-F", "OPEN_EXR", "-f", "1")
    exr_binary = os.path.join(work, "out_0001.exr")
    assert os.path.isfile(exr_binary), out
    assert "Error" not in out.replace("| Error ", ""), out  # "| Error x%" is the stats line's estimate

    # The bpy module renders the same file with the add-on and wheel from the same zip.
    pkgs, site = tmp_path / "pkgs", tmp_path / "site"
    with zipfile.ZipFile(extension_zip) as z:
        z.extractall(pkgs / "kajiya")
    wheel = next((pkgs / "kajiya" / "wheels").glob("kajiya_core-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    script = tmp_path / "bpy_render.py"
    script.write_text(BPY_RENDER_PY)
    npy_bpy, npy_bin = tmp_path / "bpy.npy", tmp_path / "binary.npy"
    _run([VENV_PY if os.path.exists(VENV_PY) else sys.executable, str(script), str(pkgs), str(site), blend,
          str(tmp_path / "bpy.exr"), exr_binary, str(npy_bpy), str(npy_bin)])
    a, b = np.load(npy_bpy), np.load(npy_bin)

    assert a.shape == b.shape == (RESOLUTION, RESOLUTION, 4)
    assert np.isfinite(a).all() and np.isfinite(b).all()
    rgb_a, rgb_b = a[..., :3].astype(np.float64), b[..., :3].astype(np.float64)
    assert rgb_a.mean() > 1e-3, "the bpy render is black"
    diff = np.abs(rgb_a - rgb_b)
    mean_rel = diff.mean() / rgb_a.mean()
    pixel_rel = diff.max(axis=2) / np.maximum(np.maximum(rgb_a, rgb_b).max(axis=2), 1e-3)
    off = int((pixel_rel > PIXEL_REL_TOL).sum())
    print(f"binary vs bpy: bit-identical pixels {int((diff.max(axis=2) == 0).sum())}/{RESOLUTION**2}, "
          f"max abs diff {diff.max():.3g}, mean rel diff {mean_rel:.3g}, pixels off by >{PIXEL_REL_TOL:g}: {off}")
    assert mean_rel < MEAN_REL_TOL, mean_rel
    assert off <= MAX_PIXEL_FRACTION * RESOLUTION ** 2, off
    np.testing.assert_array_equal(a[..., 3], b[..., 3])

    # Denoise in the real Blender, through the extension's oidn wheel.
    with open(os.path.join(work, "denoise.py"), "w") as f:
        f.write(DENOISE_PY)
    exr_noisy, exr_denoised, exr_ref = (os.path.join(work, f"{n}.exr") for n in ("noisy", "denoised", "reference"))
    blender("-b", "-noaudio", I(blend), "--python", I(os.path.join(work, "denoise.py")), "--",
            I(exr_noisy), "0", str(SAMPLES))
    out = blender("-b", "-noaudio", I(blend), "--python", I(os.path.join(work, "denoise.py")), "--",
                  I(exr_denoised), "1", str(SAMPLES))
    assert os.path.isfile(exr_denoised), out
    assert "Denoising" in out and "not denoised" not in out and "was not found" not in out, out
    blender("-b", "-noaudio", I(blend), "--python", I(os.path.join(work, "denoise.py")), "--",
            I(exr_ref), "0", str(REFERENCE_SAMPLES))
    read = tmp_path / "read.py"
    read.write_text(READ_PY)
    npys = [tmp_path / f"{n}.npy" for n in ("noisy", "denoised", "reference")]
    _run([VENV_PY if os.path.exists(VENV_PY) else sys.executable, str(read), exr_noisy, str(npys[0]),
          exr_denoised, str(npys[1]), exr_ref, str(npys[2])])
    noisy, denoised, ref = (np.load(n)[..., :3].astype(np.float64) for n in npys)
    assert np.isfinite(denoised).all()
    # relMSE as tools/compare.py takes it, away from the emitters (radiance 10,
    # and the pixel around them): their edges are not what a denoiser is for.
    lit = ref.max(axis=2) > 1.0
    near = lit.copy()
    for axis in (0, 1):
        for shift in (-1, 1):
            near |= np.roll(lit, shift, axis=axis)
    away = ~near
    err_noisy, err_denoised = (float(np.mean(((x - ref) ** 2 / (ref ** 2 + 0.01))[away])) for x in (noisy, denoised))
    print(f"binary denoise: relMSE against {REFERENCE_SAMPLES} spp, away from the lights, "
          f"{err_noisy:.3g} -> {err_denoised:.3g}")
    assert err_denoised < 0.5 * err_noisy, (err_noisy, err_denoised)


def test_blender_binary_renders_a_users_scene(blender, extension_zip, tmp_path):
    """What this Blender's API builds of the features beyond the thesis
    exports and renders without an error: finite, lit images, its passes in
    the multilayer EXR."""
    work = blender.work
    zip_in = os.path.join(work, os.path.basename(extension_zip))
    shutil.copy(extension_zip, zip_in)
    I = blender.inner
    out = blender("-noaudio", "--command", "extension", "install-file", "-r", "user_default", "-e", I(zip_in))
    assert "kajiya" in out, out
    with open(os.path.join(work, "user_scene.py"), "w") as f:
        f.write(USER_SCENE_PY)
    exr = os.path.join(work, "user.exr")
    out = blender("-b", "-noaudio", "--python", I(os.path.join(work, "user_scene.py")), "--", I(exr))
    assert "KAJIYA_USER_SCENE_DONE" in out and "Traceback" not in out, out
    assert "Error" not in out.replace("| Error ", ""), out
    read = tmp_path / "read.py"
    read.write_text(READ_PY)
    npys = [tmp_path / "user.npy", tmp_path / "pano.npy"]
    _run([VENV_PY if os.path.exists(VENV_PY) else sys.executable, str(read), exr, str(npys[0]),
          exr.replace(".exr", "_pano.exr"), str(npys[1])])
    for n in npys:
        img = np.load(n)
        assert np.isfinite(img).all() and img[..., :3].mean() > 1e-3, (n, img[..., :3].mean())
    channels = _exr_channels(exr.replace(".exr", "_layers.exr"))
    layers = {c.split(".")[-2] for c in channels if c.count(".") >= 2}
    assert {"Diffuse Direct", "Glossy Indirect", "Mist", "Ambient Occlusion", "Object Index",
            "CryptoObject00"} <= layers, sorted(layers)


def _exr_channels(path):
    """The channel names of an EXR's first header (its chlist attribute)."""
    with open(path, "rb") as f:
        data = f.read(1 << 20)
    at = data.index(b"channels\x00chlist\x00") + len(b"channels\x00chlist\x00") + 4
    names = []
    while data[at] != 0:
        end = data.index(b"\x00", at)
        names.append(data[at:end].decode())
        at = end + 1 + 16  # the name's pixel type, linearity, reserved and sampling
    return names
