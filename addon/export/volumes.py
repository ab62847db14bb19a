"""A material's or the World's Volume output -> the core's volume rows
(volume.h) as Cycles' volume closures sum them
(intern/cycles/kernel/svm/closure.h): Volume Scatter adds Color x Density
of scattering with a Henyey-Greenstein lobe of its Anisotropy; Volume
Absorption (1 - Color) x Density of absorption; Principled Volume Color x
Density of scattering and max(1 - Color, 0) max(1 - sqrt(Absorption
Color), 0) x Density of absorption, Emission Strength x Emission Color of
emission; Volume Coefficients its three coefficients; Emission its Color x
Strength; Mix and Add Shaders weigh and sum their branches.

The sums are built from the shader-graph compiler's values: where they fold
to constants the volume is homogeneous (a row); in a material's volume a
coefficient that varies (a density, colour or emission driven by textures
of Position, Object or Generated coordinates) becomes a density program
whose lobe colour slots give sigma_a (0), emission (1) and each lobe's
sigma_s (2 + k) at a point, run by the core with the bounding object's
coordinates (volume.h). The World's volume, an anisotropy that varies and
Image Textures in a volume stay at their defaults, with a warning."""

import math

import numpy as np

from ..native import _core as K
from .nodes import upstream as _upstream

SLOT_SIGMA_A, SLOT_EMISSION, SLOT_LOBE0 = 0, 1, 2  # volume.h's VOLUME_SLOT_*


def _rgb(v):
    return np.array(v if isinstance(v, tuple) else (v, v, v), np.float64)


class _VolumeReader:
    def __init__(self, heterogeneous=False, why="heterogeneous media are modelled in objects' volumes only"):
        from .materials import TextureRegistry
        from .shader_graph import Compiler, const
        self.c = Compiler(TextureRegistry())
        self.heterogeneous = heterogeneous
        self.why = why
        self.sigma_a = const((0.0, 0.0, 0.0))
        self.emission = const((0.0, 0.0, 0.0))
        self.lobes = {}  # g -> sigma_s
        self.problems = []

    def value(self, node, name, ctx, size, may_vary=True):
        from .shader_graph import _socket, _default, const
        sock = _socket(node, name)
        v = self.c.input(sock, ctx, size)
        if not v.is_const and not (may_vary and self.heterogeneous):
            why = self.why if may_vary else "a varying anisotropy is not modelled yet"
            self.problems.append(f"{node.bl_label}'s {name} varies over the volume ({why}: its default used)")
            v = _default(sock)
            if v.size != size:
                v = const((v.const,) * 3) if size == 3 else const(float(np.mean(v.const)))
        return v

    # Value arithmetic, folded where constant (shader_graph.Compiler).
    def _v3(self, v):
        return self.c.convert(v, 'VALUE', 3)

    def _vop(self, op, a, b):
        return self.c._vector_op(op, self._v3(a), self._v3(b))

    def _max0(self, v):
        from .shader_graph import const
        return self._vop('MAXIMUM', v, const((0.0, 0.0, 0.0)))

    def _one_minus(self, v):
        from .shader_graph import const
        return self._vop('SUBTRACT', const((1.0, 1.0, 1.0)), v)

    def _f(self, v):
        return float(v.const) if v.is_const else None

    def shader(self, socket, weight, ctx=()):
        from .shader_graph import const
        node, _, ctx = self.c._resolve(socket, ctx)
        if node is None or (weight.is_const and not np.any(np.asarray(weight.const) > 0)):
            return
        kind = node.bl_idname
        val = lambda name, size=1, may_vary=True: self.value(node, name, ctx, size, may_vary)
        mul = lambda a, b: self._vop('MULTIPLY', a, b)
        add = lambda a, b: self._vop('ADD', a, b)
        if kind == "ShaderNodeMixShader":
            fac = self.c.clamp01(val(node.inputs[0].identifier))
            self.shader(node.inputs[1], mul(weight, self.c.math('SUBTRACT', const(1.0), fac)), ctx)
            self.shader(node.inputs[2], mul(weight, fac), ctx)
        elif kind == "ShaderNodeAddShader":
            self.shader(node.inputs[0], weight, ctx)
            self.shader(node.inputs[1], weight, ctx)
        elif kind == "ShaderNodeVolumeAbsorption":
            density = self.c.math('MAXIMUM', val("Density"), const(0.0))
            self.sigma_a = add(self.sigma_a, mul(mul(weight, self._one_minus(val("Color", 3))), density))
        elif kind == "ShaderNodeVolumeScatter":
            self._phase(node)
            density = self.c.math('MAXIMUM', val("Density"), const(0.0))
            self._lobe(mul(mul(weight, val("Color", 3)), density), val("Anisotropy", may_vary=False))
        elif kind == "ShaderNodeVolumePrincipled":
            density = self.c.math('MAXIMUM', val("Density"), const(0.0))
            color = val("Color", 3)
            absorption = self._vop('POWER', self._max0(val("Absorption Color", 3)), const((0.5, 0.5, 0.5)))
            self._lobe(mul(mul(weight, color), density), val("Anisotropy", may_vary=False))
            absorb = mul(self._max0(self._one_minus(color)), self._max0(self._one_minus(absorption)))
            self.sigma_a = add(self.sigma_a, mul(mul(weight, absorb), density))
            self.emission = add(self.emission, mul(mul(weight, val("Emission Strength")), val("Emission Color", 3)))
            bb = val("Blackbody Intensity", may_vary=False)
            if bb.const > 0.0:
                self.problems.append("Principled Volume's Blackbody (not modelled yet: no blackbody emission)")
        elif kind == "ShaderNodeVolumeCoefficients":
            self._phase(node)
            self.sigma_a = add(self.sigma_a, mul(weight, self._max0(val("Absorption Coefficients", 3))))
            self._lobe(mul(weight, self._max0(val("Scatter Coefficients", 3))), val("Anisotropy", may_vary=False))
            self.emission = add(self.emission, mul(weight, self._max0(val("Emission Coefficients", 3))))
        elif kind == "ShaderNodeEmission":
            self.emission = add(self.emission, mul(mul(weight, val("Color", 3)), val("Strength")))
        else:
            self.problems.append(f"{node.bl_label} on the Volume output (not rendered)")

    def _phase(self, node):
        phase = getattr(node, "phase", "HENYEY_GREENSTEIN")
        if phase != "HENYEY_GREENSTEIN":
            self.problems.append(f"{node.bl_label}'s {phase.replace('_', '-').title()} phase "
                                 "(not modelled yet: Henyey-Greenstein of its Anisotropy)")

    def _lobe(self, sigma_s, g):
        if sigma_s.is_const and not np.any(np.asarray(sigma_s.const) > 0):
            return
        g = round(float(g.const), 6)
        self.lobes[g] = self._vop('ADD', self.lobes[g], sigma_s) if g in self.lobes else self._max0(sigma_s)

    def varies(self):
        return not (self.sigma_a.is_const and self.emission.is_const and all(v.is_const for v in self.lobes.values()))

    def row(self):
        """The row; a coefficient that varies holds a placeholder there (its
        program slot replaces it)."""
        placeholder = lambda v: np.maximum(_rgb(v.const), 0.0) if v.is_const else np.ones(3)
        lobes = sorted(self.lobes.items(),
                       key=lambda kv: -float(np.mean(kv[1].const)) if kv[1].is_const else -math.inf)
        self.lobe_order = lobes
        if len(lobes) > K.VOLUME_LOBES:
            self.problems.append(f"more than {K.VOLUME_LOBES} scattering anisotropies in one volume "
                                 "(the faintest join the last)")
            extra = lobes[K.VOLUME_LOBES - 1][1]
            for _, s in lobes[K.VOLUME_LOBES:]:
                extra = self._vop('ADD', extra, s)
            lobes = lobes[:K.VOLUME_LOBES - 1] + [(lobes[K.VOLUME_LOBES - 1][0], extra)]
            self.lobe_order = lobes
        row = np.zeros(K.VOLUME_FLOATS, np.float32)
        row[0:3] = placeholder(self.sigma_a)
        row[3:6] = placeholder(self.emission)
        row[6] = len(lobes)
        for i, (g, s) in enumerate(lobes):
            row[7 + 4 * i:11 + 4 * i] = (*placeholder(s), g)
        if not np.all(np.isfinite(row)):
            self.problems.append("non-finite volume values (the volume dropped)")
            return None
        if not self.varies() and not np.any(row[0:6] > 0) and not lobes:
            return None  # nothing absorbs, scatters or emits: a vacuum
        return row

    def program(self):
        """The density program's words (svm.h), or None if nothing varies."""
        if not self.varies():
            return None
        from .shader_graph import Unsupported
        slots = [self.sigma_a, self.emission] + [s for _, s in self.lobe_order]
        pairs = [(None if v.is_const else v, None) for v in slots]
        try:
            self.c.p.finish()
            return self.c.p.words(pairs)
        except Unsupported as e:
            self.problems.append(f"{e} (the volume's defaults used)")
            return False


def read_volume(out, why=None):
    """(row or None, problems) for an output node's Volume input, homogeneous."""
    if out is None or "Volume" not in out.inputs or _upstream(out.inputs["Volume"]) is None:
        return None, []
    r = _VolumeReader() if why is None else _VolumeReader(why=why)
    r.shader(out.inputs["Volume"], _ones())
    return r.row(), r.problems + r.c.problems


def _ones():
    from .shader_graph import const
    return const((1.0, 1.0, 1.0))


def read_volume_program(out):
    """(row or None, program words or None, problems) for a material's
    Volume output: a program where a coefficient varies over the volume."""
    if out is None or "Volume" not in out.inputs or _upstream(out.inputs["Volume"]) is None:
        return None, None, []
    r = _VolumeReader(heterogeneous=True)
    r.shader(out.inputs["Volume"], _ones())
    row = r.row()
    words = r.program() if row is not None else None
    if words is False or (words is not None and r.c.textures.images):
        why = "the volume's program is not modelled" if words is False else "Image Textures in volumes are not modelled yet"
        row, problems = read_volume(out, why)
        return row, None, r.problems + problems if words is False else problems
    return row, words, r.problems + r.c.problems


def surface_unlinked(out):
    """The Surface input has no shader: Cycles treats such a surface as
    only the boundary of its volume (passed through)."""
    return _upstream(out.inputs["Surface"]) is None


def _world_bounds(p, mi, origin):
    """The box of piece p's triangles of material mi, relative to origin, or None."""
    tris = p.local.tris[np.asarray(p.tri_material) == mi]
    if not len(tris):
        return None
    co = p.local.co[np.unique(tris)].astype(np.float64)
    co = co[np.all(np.isfinite(co), axis=1)]
    if not len(co):
        return None
    w = co @ p.matrix[:3, :3].T + p.matrix[:3, 3] - origin
    return w.min(axis=0), w.max(axis=0)


def _coords_row(p, origin):
    """The SVM_OBJECT_COORDS row of piece p (mesh._object_coords), its texture
    space the mesh's bounds where the surface programs did not ask for it."""
    from .mesh import _object_coords, texture_space
    return _object_coords(p, origin, None if p.object_space else texture_space(None, p.local))


def heterogeneous_arg(programs, pieces, origin, warnings):
    """Scene volumes' 4th item, (code, offsets, extras), for volumes'
    programs: per volume (material index, material name, words) or None;
    None if no volume has one. A program is bounded over its material's
    triangles and reads the coordinates of the first object using it."""
    from .shader_graph import FLAG_OBJECT
    if not any(programs):
        return None
    origin = np.asarray(origin, np.float64)
    code, offsets, extras = [], [], []
    at = 0
    for entry in programs:
        e = np.zeros(K.VOLUME_HETERO_FLOATS, np.float32)
        if entry is None:
            offsets.append(-1)
            extras.append(e)
            continue
        mi, name, words = entry
        users = [(p, b) for p in pieces for b in [_world_bounds(p, mi, origin)] if b is not None]
        if users:
            e[0:3] = np.min([b[0] for _, b in users], axis=0)
            e[3:6] = np.max([b[1] for _, b in users], axis=0)
            e[6:] = _coords_row(users[0][0], origin)
            if len(users) > 1 and int(words[K.SVM_HEADER_FLAGS]) & FLAG_OBJECT:
                warnings.append(f"Material '{name}': a heterogeneous volume on {len(users)} objects reads "
                                "Object or Generated coordinates: one object's are used for all")
        offsets.append(at)
        code.append(np.asarray(words, np.int32))
        at += len(words)
        extras.append(e)
    return (np.concatenate(code).astype(np.int32), np.array(offsets, np.int32),
            np.ascontiguousarray(np.concatenate(extras), np.float32))
