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
coordinates (volume.h), and each lobe's anisotropy its roughness slot.
Image Textures sample the scene's images as a surface's do."""

import math

import numpy as np

from ..native import _core as K
from .nodes import upstream as _upstream

SLOT_SIGMA_A, SLOT_EMISSION, SLOT_LOBE0 = 0, 1, 2  # volume.h's VOLUME_SLOT_*
PHASE_HG, PHASE_FF, PHASE_DRAINE, PHASE_RAYLEIGH = 0, 1, 2, 3  # volume.h's PHASE_*


def mie_parameters(d):
    """Blender's Mie phase of water droplets of diameter d (um) as a mix of
    Henyey-Greenstein and Draine: (g_HG, g_D, alpha, the Draine weight), the
    fits of Jendersie and d'Eon 2023 (An Approximate Mie Scattering Function
    for Fog and Cloud Rendering, supplemental eqs. 7-22), as Cycles'
    phase_mie_fitted_parameters."""
    d = max(d, 0.0)
    if d <= 0.1:
        return 13.8 * d * d, 1.1456 * d * math.sin(9.29044 * d), 250.0, 0.252977 - 312.983 * d ** 4.3
    if d < 1.5:
        ld = math.log(d)
        a = (ld - 0.238604) * (ld + 1.00667)
        b = 0.507522 - 0.15677 * ld
        c = 1.19692 * math.cos(a / b) + 1.37932 * ld + 0.0625835
        return (0.862 - 0.143 * ld * ld, 0.379685 * math.cos(c) + 0.344213, 250.0,
                0.146209 * math.cos(3.38707 * ld + 2.11193) + 0.316072 + 0.0778917 * ld)
    if d < 5.0:
        ld = math.log(d)
        lld = math.log(ld)
        return (0.0604931 * lld + 0.940256, 0.500411 - 0.081287 / (-2.0 * ld + math.tan(ld) + 1.27551),
                7.30354 * ld + 6.31675, 0.026914 * (ld - math.cos(5.68947 * (lld - 0.0292149))) + 0.3764)
    return (math.exp(-0.0990567 / (d - 1.67154)), math.exp(-2.20679 / (d + 3.91029) - 0.428934),
            math.exp(3.62489 - 8.29288 / (d + 5.52825)), math.exp(-0.599085 / (d - 0.641583) - 0.665888))


def _rgb(v):
    return np.array(v if isinstance(v, tuple) else (v, v, v), np.float64)


class _VolumeReader:
    def __init__(self, heterogeneous=False, why="heterogeneous media are modelled in objects' volumes only",
                 textures=None):
        from .materials import TextureRegistry
        from .shader_graph import Compiler, const
        self.c = Compiler(textures if textures is not None else TextureRegistry())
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
            why = self.why if may_vary else f"a varying {name} is not modelled yet"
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
            density = self.c.math('MAXIMUM', val("Density"), const(0.0))
            self._phase_lobes(node, val, mul(mul(weight, val("Color", 3)), density))
        elif kind == "ShaderNodeVolumePrincipled":
            density = self.c.math('MAXIMUM', val("Density"), const(0.0))
            color = val("Color", 3)
            absorption = self._vop('POWER', self._max0(val("Absorption Color", 3)), const((0.5, 0.5, 0.5)))
            self._lobe(mul(mul(weight, color), density), PHASE_HG, val("Anisotropy"))
            absorb = mul(self._max0(self._one_minus(color)), self._max0(self._one_minus(absorption)))
            self.sigma_a = add(self.sigma_a, mul(mul(weight, absorb), density))
            self.emission = add(self.emission, mul(mul(weight, val("Emission Strength")), val("Emission Color", 3)))
            bb = val("Blackbody Intensity", may_vary=False)
            if bb.const > 0.0:
                self.problems.append("Principled Volume's Blackbody (not modelled yet: no blackbody emission)")
        elif kind == "ShaderNodeVolumeCoefficients":
            self.sigma_a = add(self.sigma_a, mul(weight, self._max0(val("Absorption Coefficients", 3))))
            self._phase_lobes(node, val, mul(weight, self._max0(val("Scatter Coefficients", 3))))
            self.emission = add(self.emission, mul(weight, self._max0(val("Emission Coefficients", 3))))
        elif kind == "ShaderNodeEmission":
            self.emission = add(self.emission, mul(mul(weight, val("Color", 3)), val("Strength")))
        else:
            self.problems.append(f"{node.bl_label} on the Volume output (not rendered)")

    def _phase_lobes(self, node, val, sigma_s):
        """The lobes of a Volume Scatter's or Volume Coefficients' phase
        function (Cycles' svm_node_closure_volume): Mie as a Henyey-Greenstein
        and a Draine lobe of its Diameter's fitted parameters."""
        from .shader_graph import const
        phase = getattr(node, "phase", "HENYEY_GREENSTEIN")
        fixed = lambda name: float(val(name, may_vary=False).const)
        if phase == "FOURNIER_FORAND":
            self._lobe(sigma_s, PHASE_FF, const(0.0), fixed("Backscatter"), fixed("IOR"))
        elif phase == "DRAINE":
            self._lobe(sigma_s, PHASE_DRAINE, val("Anisotropy"), fixed("Alpha"))
        elif phase == "RAYLEIGH":
            self._lobe(sigma_s, PHASE_RAYLEIGH, const(0.0))
        elif phase == "MIE":
            g_hg, g_d, alpha, w = mie_parameters(fixed("Diameter"))
            mul = lambda a, b: self._vop('MULTIPLY', a, b)
            self._lobe(mul(sigma_s, const((1.0 - w,) * 3)), PHASE_HG, const(g_hg))
            self._lobe(mul(sigma_s, const((w,) * 3)), PHASE_DRAINE, const(g_d), alpha)
        else:
            if phase != "HENYEY_GREENSTEIN":
                self.problems.append(f"{node.bl_label}'s {phase} phase (not modelled: Henyey-Greenstein)")
            self._lobe(sigma_s, PHASE_HG, val("Anisotropy"))

    def _lobe(self, sigma_s, kind, g, p1=0.0, p2=0.0):
        """Adds sigma_s to the lobe of this phase function; an anisotropy that
        varies gets a lobe of its own (the program's roughness slot carries it)."""
        if sigma_s.is_const and not np.any(np.asarray(sigma_s.const) > 0):
            return
        if g.is_const:
            key, gv = (kind, round(float(g.const), 6), round(p1, 6), round(p2, 6)), None
        else:
            key, gv = (kind, ("varying", len(self.lobes)), round(p1, 6), round(p2, 6)), g
        if key in self.lobes:
            self.lobes[key] = (self._vop('ADD', self.lobes[key][0], sigma_s), gv)
        else:
            self.lobes[key] = (self._max0(sigma_s), gv)

    def varies(self):
        return not (self.sigma_a.is_const and self.emission.is_const and
                    all(s.is_const and g is None for s, g in self.lobes.values()))

    def row(self):
        """The row; a coefficient that varies holds a placeholder there (its
        program slot replaces it)."""
        placeholder = lambda v: np.maximum(_rgb(v.const), 0.0) if v.is_const else np.ones(3)
        lobes = sorted(self.lobes.items(),
                       key=lambda kv: -float(np.mean(kv[1][0].const)) if kv[1][0].is_const else -math.inf)
        self.lobe_order = lobes
        if len(lobes) > K.VOLUME_LOBES:
            self.problems.append(f"more than {K.VOLUME_LOBES} scattering phase functions or anisotropies "
                                 "in one volume (the faintest join the last)")
            extra = lobes[K.VOLUME_LOBES - 1][1][0]
            for _, (s, _g) in lobes[K.VOLUME_LOBES:]:
                extra = self._vop('ADD', extra, s)
            last = lobes[K.VOLUME_LOBES - 1]
            lobes = lobes[:K.VOLUME_LOBES - 1] + [(last[0], (extra, last[1][1]))]
            self.lobe_order = lobes
        row = np.zeros(K.VOLUME_FLOATS, np.float32)
        row[0:3] = placeholder(self.sigma_a)
        row[3:6] = placeholder(self.emission)
        row[6] = len(lobes)
        for i, ((kind, g, p1, p2), (s, _g)) in enumerate(lobes):
            row[7 + 4 * i:11 + 4 * i] = (*placeholder(s), g if isinstance(g, float) else 0.0)
            row[K.VOLUME_PHASE0 + 3 * i:K.VOLUME_PHASE0 + 3 * i + 3] = (kind, p1, p2)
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
        from .shader_graph import const
        pairs = [(None if v.is_const else v, None) for v in (self.sigma_a, self.emission)]
        for _, (s, g) in self.lobe_order:
            # The anisotropy in a roughness slot, clamped to [0, 1] there: (g + 1) / 2.
            enc = None if g is None else self.c.math('MULTIPLY_ADD', g, const(0.5), const(0.5))
            pairs.append((None if s.is_const else s, enc))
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


def read_volume_program(out, textures=None):
    """(row or None, program words or None, problems) for a material's
    Volume output: a program where a coefficient varies over the volume, its
    Image Textures in `textures` (the scene's TextureRegistry)."""
    if out is None or "Volume" not in out.inputs or _upstream(out.inputs["Volume"]) is None:
        return None, None, []
    r = _VolumeReader(heterogeneous=True, textures=textures)
    r.shader(out.inputs["Volume"], _ones())
    row = r.row()
    words = r.program() if row is not None else None
    if words is False:
        row, problems = read_volume(out, "the volume's program is not modelled")
        return row, None, r.problems + problems
    return row, words, r.problems + r.c.problems


def read_world_volume(out):
    """(row or None, problems) for the World's Volume output; where a
    coefficient varies over the scene, (row, program words) in place of the
    row. Its points read Object and Generated coordinates as the world
    Position (a world volume has no object of its own). An Image Texture in
    it keeps the default (the world is exported apart from the scene's
    image table)."""
    if out is None or "Volume" not in out.inputs or _upstream(out.inputs["Volume"]) is None:
        return None, []
    r = _VolumeReader(heterogeneous=True)
    r.shader(out.inputs["Volume"], _ones())
    row = r.row()
    words = r.program() if row is not None else None
    if words is False or (words is not None and r.c.textures.images):
        why = ("the volume's program is not modelled" if words is False
               else "Image Textures in a World volume are not modelled yet")
        row, problems = read_volume(out, why)
        return row, (r.problems if words is False else []) + problems
    return (row if words is None else (row, words)), r.problems + r.c.problems


def world_coords_row(origin):
    """The SVM_OBJECT_COORDS row of the World's volume: world coordinates as
    object and texture space (scene points are relative to origin)."""
    row = np.zeros(K.VOLUME_HETERO_FLOATS - 6, np.float32)  # volume.h: after the bounds
    inv = np.eye(4)[:3, :4].copy()
    inv[:, 3] = origin
    row[0:12] = inv.ravel()
    row[12:15] = 1.0                  # texture space scale; offset 0, location 0
    row[21:25] = 1.0                  # Object Info colour
    return row


def scene_box(pieces, origin):
    """The box of all pieces' triangles, relative to origin, or a unit box."""
    los, his = [], []
    for p in pieces:
        co = p.local.co[np.unique(p.local.tris)].astype(np.float64) if len(p.local.tris) else None
        if co is None or not len(co):
            continue
        co = co[np.all(np.isfinite(co), axis=1)]
        if len(co):
            w = co @ p.matrix[:3, :3].T + p.matrix[:3, 3] - origin
            los.append(w.min(axis=0))
            his.append(w.max(axis=0))
    if not los:
        return -np.ones(3) - origin, np.ones(3) - origin
    return np.min(los, axis=0), np.max(his, axis=0)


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
        if mi is None:  # the World's: over the scene's box (the core's grid grows past it, volume.h)
            e[0:3], e[3:6] = scene_box(pieces, origin)
            e[6:] = world_coords_row(origin)
            offsets.append(at)
            code.append(np.asarray(words, np.int32))
            at += len(words)
            extras.append(e)
            continue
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
