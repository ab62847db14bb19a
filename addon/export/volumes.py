"""A material's or the World's Volume output -> the core's volume rows
(volume.h): homogeneous media as Cycles' volume closures sum them
(intern/cycles/kernel/svm/closure.h): Volume Scatter adds Color x Density
of scattering with a Henyey-Greenstein lobe of its Anisotropy; Volume
Absorption (1 - Color) x Density of absorption; Principled Volume Color x
Density of scattering and max(1 - Color, 0) max(1 - sqrt(Absorption
Color), 0) x Density of absorption, Emission Strength x Emission Color of
emission; Volume Coefficients its three coefficients; Emission its Color x
Strength; Mix and Add Shaders weigh and sum their branches. Inputs are
folded to constants by the shader-graph compiler; what varies over the
volume (a heterogeneous density or colour) is not modelled yet and takes
its socket's default, with a warning."""

import math

import numpy as np

from ..native import _core as K
from .nodes import upstream as _upstream


def _rgb(v):
    return np.array(v if isinstance(v, tuple) else (v, v, v), np.float64)


class _VolumeReader:
    def __init__(self):
        from .materials import TextureRegistry
        from .shader_graph import Compiler
        self.c = Compiler(TextureRegistry())
        self.sigma_a = np.zeros(3)
        self.emission = np.zeros(3)
        self.lobes = {}  # g -> sigma_s
        self.problems = []

    def value(self, node, name, ctx, size):
        from .shader_graph import _socket, _default
        sock = _socket(node, name)
        v = self.c.input(sock, ctx, size)
        if not v.is_const:
            self.problems.append(f"{node.bl_label}'s {name} varies over the volume (heterogeneous media "
                                 "are not modelled yet: its default used)")
            v = _default(sock)
        c = v.const
        return _rgb(c) if size == 3 else float(c)

    def shader(self, socket, weight, ctx=()):
        node, _, ctx = self.c._resolve(socket, ctx)
        if node is None or not np.any(weight > 0):
            return
        kind = node.bl_idname
        val = lambda name, size=1: self.value(node, name, ctx, size)
        if kind == "ShaderNodeMixShader":
            fac = min(max(val(node.inputs[0].identifier), 0.0), 1.0)
            self.shader(node.inputs[1], weight * (1.0 - fac), ctx)
            self.shader(node.inputs[2], weight * fac, ctx)
        elif kind == "ShaderNodeAddShader":
            self.shader(node.inputs[0], weight, ctx)
            self.shader(node.inputs[1], weight, ctx)
        elif kind == "ShaderNodeVolumeAbsorption":
            self.sigma_a += weight * (1.0 - val("Color", 3)) * max(val("Density"), 0.0)
        elif kind == "ShaderNodeVolumeScatter":
            self._phase(node)
            self._lobe(weight * val("Color", 3) * max(val("Density"), 0.0), val("Anisotropy"))
        elif kind == "ShaderNodeVolumePrincipled":
            density = max(val("Density"), 0.0)
            color = val("Color", 3)
            absorption = np.maximum(np.sqrt(np.maximum(val("Absorption Color", 3), 0.0)), 0.0)
            self._lobe(weight * color * density, val("Anisotropy"))
            self.sigma_a += weight * np.maximum(1.0 - color, 0.0) * np.maximum(1.0 - absorption, 0.0) * density
            self.emission += weight * val("Emission Strength") * val("Emission Color", 3)
            if val("Blackbody Intensity") > 0.0:
                self.problems.append("Principled Volume's Blackbody (not modelled yet: no blackbody emission)")
        elif kind == "ShaderNodeVolumeCoefficients":
            self._phase(node)
            self.sigma_a += weight * np.maximum(val("Absorption Coefficients", 3), 0.0)
            self._lobe(weight * np.maximum(val("Scatter Coefficients", 3), 0.0), val("Anisotropy"))
            self.emission += weight * np.maximum(val("Emission Coefficients", 3), 0.0)
        elif kind == "ShaderNodeEmission":
            self.emission += weight * val("Color", 3) * val("Strength")
        else:
            self.problems.append(f"{node.bl_label} on the Volume output (not rendered)")

    def _phase(self, node):
        phase = getattr(node, "phase", "HENYEY_GREENSTEIN")
        if phase != "HENYEY_GREENSTEIN":
            self.problems.append(f"{node.bl_label}'s {phase.replace('_', '-').title()} phase "
                                 "(not modelled yet: Henyey-Greenstein of its Anisotropy)")

    def _lobe(self, sigma_s, g):
        if not np.any(sigma_s > 0):
            return
        g = round(float(g), 6)
        self.lobes[g] = self.lobes.get(g, np.zeros(3)) + np.maximum(sigma_s, 0.0)

    def row(self):
        lobes = sorted(self.lobes.items(), key=lambda kv: -float(np.mean(kv[1])))
        if len(lobes) > K.VOLUME_LOBES:
            self.problems.append(f"more than {K.VOLUME_LOBES} scattering anisotropies in one volume "
                                 "(the faintest join the last)")
            extra = sum(s for _, s in lobes[K.VOLUME_LOBES:])
            lobes = lobes[:K.VOLUME_LOBES]
            lobes[-1] = (lobes[-1][0], lobes[-1][1] + extra)
        row = np.zeros(K.VOLUME_FLOATS, np.float32)
        row[0:3] = np.maximum(self.sigma_a, 0.0)
        row[3:6] = np.maximum(self.emission, 0.0)
        row[6] = len(lobes)
        for i, (g, s) in enumerate(lobes):
            row[7 + 4 * i:11 + 4 * i] = (*s, g)
        if not np.all(np.isfinite(row)):
            self.problems.append("non-finite volume values (the volume dropped)")
            return None
        if not np.any(row[0:6] > 0) and not lobes:
            return None  # nothing absorbs, scatters or emits: a vacuum
        return row


def read_volume(out):
    """(row or None, problems) for an output node's Volume input."""
    if out is None or "Volume" not in out.inputs or _upstream(out.inputs["Volume"]) is None:
        return None, []
    r = _VolumeReader()
    r.shader(out.inputs["Volume"], np.ones(3))
    return r.row(), r.problems + r.c.problems


def surface_unlinked(out):
    """The Surface input has no shader: Cycles treats such a surface as
    only the boundary of its volume (passed through)."""
    return _upstream(out.inputs["Surface"]) is None
