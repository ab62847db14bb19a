"""Intel Open Image Denoise for Kajiya's renders, through its C API (ctypes).

The library is the one Blender itself links where it ships it (official
builds and the bpy module carry lib/libOpenImageDenoise.so.2), loaded into
Blender's process; else the one in the `oidn` wheel (PyPI, pure Python with
OIDN's library bundled) if the extension installs it, or the system's,
each run in a worker process (`python denoise.py LIBRARY`, Blender's own
Python): a library built against another TBB and allocator than Blender's
can abort Blender (Debian's Blender 4.3 links jemalloc and its TBB; both
OIDN 1.4.3 and 2.5.1 from PyPI abort it in oidnNewDevice), a worker only
itself. Where none is found `find()` says why, and the render keeps its
noisy image.

The filter is OIDN's "RT" (ray-traced beauty, HDR), guided by Kajiya's
Denoising Albedo and Normal as Cycles guides it
(intern/cycles/integrator/denoiser_oidn.cpp): the prefilter NONE trusts the
guides as clean, FAST lets the filter treat them as noisy, ACCURATE denoises
each guide first with its own filter (OIDN's "cleanAux" workflow).
"""

import ctypes
import glob
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import threading

import numpy as np

# The film passes that guide the denoiser, by Cycles' Denoising Input Passes.
GUIDES = {'RGB': (), 'RGB_ALBEDO': ("Denoising Albedo",),
          'RGB_ALBEDO_NORMAL': ("Denoising Albedo", "Denoising Normal")}

# OIDN's C enums (include/OpenImageDenoise/oidn.h), the same in 1.4 and 2.x.
_DEVICE_TYPE_CPU = 1
_FORMAT_FLOAT3 = 3
_ERROR_NONE = 0


def _candidates():
    """(library, in Blender's process) to try, Blender's own first."""
    dirs = []
    try:
        import bpy
        # The version directory (blender/4.3, or bpy/5.0 in the bpy module)
        # sits beside lib/.
        local = bpy.utils.resource_path('LOCAL')
        if local:
            dirs.append(os.path.join(os.path.dirname(os.path.normpath(local)), "lib"))
        binary = getattr(bpy.app, "binary_path", "")
        if binary:
            dirs.append(os.path.join(os.path.dirname(os.path.realpath(binary)), "lib"))
    except ImportError:
        pass
    out = [(os.path.join(d, "libOpenImageDenoise.so.2"), True) for d in dirs]
    spec = importlib.util.find_spec("oidn")
    if spec is not None and spec.origin:
        out += [(p, False) for p in sorted(glob.glob(os.path.join(os.path.dirname(spec.origin), "lib*",
                                                                  "libOpenImageDenoise.so*")))]
    # The system's, by soname (dlopen searches; ctypes.util.find_library
    # would fork ldconfig from inside Blender).
    return out + [("libOpenImageDenoise.so.2", False), ("libOpenImageDenoise.so.1", False)]


class OIDN:
    """One CPU device of a loaded OIDN library: filter() denoises an image."""

    def __init__(self, lib, path):
        self.path = path
        self._lib = lib
        c = ctypes
        lib.oidnNewDevice.restype = c.c_void_p
        lib.oidnNewDevice.argtypes = [c.c_int]
        lib.oidnCommitDevice.argtypes = [c.c_void_p]
        lib.oidnReleaseDevice.argtypes = [c.c_void_p]
        lib.oidnGetDeviceError.restype = c.c_int
        lib.oidnGetDeviceError.argtypes = [c.c_void_p, c.POINTER(c.c_char_p)]
        lib.oidnNewFilter.restype = c.c_void_p
        lib.oidnNewFilter.argtypes = [c.c_void_p, c.c_char_p]
        lib.oidnSetSharedFilterImage.argtypes = [c.c_void_p, c.c_char_p, c.c_void_p, c.c_int, c.c_size_t,
                                                 c.c_size_t, c.c_size_t, c.c_size_t, c.c_size_t]
        # OIDN 2 renamed oidnSetFilter1b to oidnSetFilterBool.
        self._set_bool = getattr(lib, "oidnSetFilterBool", None) or lib.oidnSetFilter1b
        self._set_bool.argtypes = [c.c_void_p, c.c_char_p, c.c_bool]
        for name in ("oidnCommitFilter", "oidnExecuteFilter", "oidnReleaseFilter"):
            getattr(lib, name).argtypes = [c.c_void_p]
        self._device = lib.oidnNewDevice(_DEVICE_TYPE_CPU)
        if not self._device:
            raise OSError(f"{path}: no OpenImageDenoise CPU device")
        lib.oidnCommitDevice(self._device)
        self._check()
        self._lock = threading.Lock()  # one device, one filter at a time

    def _check(self):
        message = ctypes.c_char_p()
        if self._lib.oidnGetDeviceError(self._device, ctypes.byref(message)) != _ERROR_NONE:
            raise RuntimeError("OpenImageDenoise: " + (message.value or b"error").decode(errors="replace"))

    def _run(self, images, output, clean_aux=False):
        """One RT filter over (h, w, 3) float32 arrays: images maps OIDN's
        names (color, albedo, normal) to inputs, output is written."""
        lib = self._lib
        h, w = output.shape[:2]
        f = lib.oidnNewFilter(self._device, b"RT")
        try:
            for name, arr in list(images.items()) + [("output", output)]:
                assert arr.dtype == np.float32 and arr.flags.c_contiguous and arr.shape == (h, w, 3)
                lib.oidnSetSharedFilterImage(f, name.encode(), arr.ctypes.data, _FORMAT_FLOAT3, w, h, 0, 12, 12 * w)
            self._set_bool(f, b"hdr", "color" in images)
            if clean_aux:
                self._set_bool(f, b"cleanAux", True)
            lib.oidnCommitFilter(f)
            lib.oidnExecuteFilter(f)
            self._check()
        finally:
            lib.oidnReleaseFilter(f)

    def filter(self, color, albedo=None, normal=None, prefilter='ACCURATE'):
        """The denoised (h, w, 3) color. albedo and normal guide it (normal
        only with albedo, as OIDN requires); prefilter is Cycles' NONE, FAST
        or ACCURATE."""
        f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
        images = {"color": f32(color)}
        if albedo is not None:
            images["albedo"] = f32(albedo)
            if normal is not None:
                images["normal"] = f32(normal)
        out = np.empty_like(images["color"])
        with self._lock:
            clean = prefilter in ('NONE', 'ACCURATE') and len(images) > 1
            if prefilter == 'ACCURATE':
                for name in [n for n in images if n != "color"]:
                    clean_guide = np.empty_like(images[name])
                    self._run({name: images[name]}, clean_guide)
                    images[name] = clean_guide
            self._run(images, out, clean_aux=clean)
        return out


class OIDNProcess:
    """OIDN in a worker process: the same filter() as OIDN's, its arrays
    sent through a pipe. A worker that dies raises RuntimeError."""

    def __init__(self, path):
        self.path = path
        self._lock = threading.Lock()
        self._log = tempfile.TemporaryFile()  # not a pipe: a chatty worker must not block on it
        self._proc = subprocess.Popen([sys.executable, "-I", os.path.abspath(__file__), path],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log)
        self.filter(np.zeros((1, 1, 3), np.float32))  # the library loads, or this raises

    def filter(self, color, albedo=None, normal=None, prefilter='ACCURATE'):
        images = [np.ascontiguousarray(a, np.float32) for a in (color, albedo, normal) if a is not None]
        if albedo is None:
            images = images[:1]
        h, w = images[0].shape[:2]
        header = json.dumps({"width": w, "height": h, "images": len(images), "prefilter": prefilter})
        with self._lock:
            try:
                self._proc.stdin.write(header.encode() + b"\n" + b"".join(a.tobytes() for a in images))
                self._proc.stdin.flush()
                data = self._proc.stdout.read(h * w * 12)
            except OSError:
                data = b""
            if len(data) != h * w * 12:
                self._proc.kill()
                self._proc.wait()
                self._log.seek(0)
                err = self._log.read().decode(errors="replace").strip().splitlines()
                raise RuntimeError(f"OpenImageDenoise ({self.path}) failed: {err[-1] if err else 'no output'}")
        return np.frombuffer(data, np.float32).reshape(h, w, 3).copy()

    def close(self):
        if self._proc.poll() is None:
            self._proc.stdin.close()
            self._proc.wait(timeout=10)


def _serve(path):
    """The worker: filters what OIDNProcess sends, until stdin closes."""
    oidn = OIDN(ctypes.CDLL(path), path)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    for line in iter(stdin.readline, b""):
        job = json.loads(line)
        h, w = job["height"], job["width"]
        images = [np.frombuffer(stdin.read(h * w * 12), np.float32).reshape(h, w, 3) for _ in range(job["images"])]
        stdout.write(oidn.filter(*images, prefilter=job["prefilter"]).tobytes())
        stdout.flush()


_state = {}


def find():
    """(OIDN or None, why not): the library loaded once per process; a
    worker that has died is started again at the next call."""
    worker = _state.get("oidn")
    if isinstance(worker, OIDNProcess) and worker._proc.poll() is not None:
        _state.clear()
    if "oidn" not in _state:
        errors = []
        for path, in_process in _candidates():
            if not os.path.exists(path) and os.sep in path:
                continue
            try:
                _state["oidn"] = OIDN(ctypes.CDLL(path), path) if in_process else OIDNProcess(path)
                break
            except (OSError, AttributeError, RuntimeError) as e:
                if os.sep in path or "cannot open shared object" not in str(e):  # a soname not found is no news
                    errors.append(f"{path}: {e}")
        else:
            _state["oidn"] = None
        _state["why"] = ("OpenImageDenoise was not found: Blender ships none here and the extension's "
                         "oidn wheel is not installed" + (" (" + "; ".join(errors) + ")" if errors else ""))
    return _state["oidn"], _state["why"]


if __name__ == "__main__":
    _serve(sys.argv[1])
