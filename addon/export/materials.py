"""Blender shader nodes -> the core's material rows.

A row is the emitted radiance (Cycles' colour x strength, no pi) and up to
MAX_LOBES weighted lobes (bsdf.h). The walk starts at the Material Output and
follows Mix and Add shaders, folding each branch's weight into its lobes'
colours. What Kajiya does not model is passed through (muted nodes) or
replaced by its socket's default value, with one warning per material.

Roughness r maps to a Phong or Blinn-Phong exponent whose highlight at
normal incidence is as wide as Cycles' GGX lobe's of alpha = r^2
(roughness_to_exponent), so that switching the Glossy Model keeps a
highlight's size; r = 0 is the perfect mirror. With the Glossy
Model "As Cycles" the glossy lobes are Cycles' microfacet ones instead
(alpha = r^2, the node's distribution), and rough glass is always one.
"""

import math

import numpy as np

from ..native import _core as K
from .counts import COUNTS
from .images import image_alpha, image_texels
from .nodes import node_tree as _node_tree, upstream as _upstream

# Cycles renders faces without a material with a grey 0.8 diffuse surface.
DEFAULT_COLOR = (0.8, 0.8, 0.8)
# Past this exponent the lobe is narrower than float resolution of a
# direction (cos alpha rounds to 1 within ~3e-4 rad): a mirror.
MAX_EXPONENT = 1e7


def roughness_to_exponent(r, kind=K.LOBE_PHONG):
    """Blender roughness -> the Phong (or Blinn-Phong) exponent whose lobe at
    normal incidence has the half width of GGX's at alpha = r^2; the core's
    bsdf_glossy_exponent (bsdf.c, which says how), the same steps in double."""
    r = min(max(float(r), 0.0), 1.0)
    a2 = (r * r) ** 2
    if a2 == 0.0:
        return math.inf
    k, ln2 = 1.0 / a2 - 1.0, math.log(2.0)
    s = min(0.41421356237309505 / k, 0.45) if k > 0.0 else 0.45
    for _ in range(8):
        c = 1.0 - 2.0 * s
        w = math.sqrt(1.0 + a2 * 4.0 * s * (1.0 - s) / (c * c))
        g = 2.0 * ln2 - 2.0 * math.log1p(s * k) - math.log1p(w)
        dg = -2.0 * k / (1.0 + s * k) - a2 * 2.0 / (c * c * c * w * (1.0 + w))
        nxt = s - g / dg
        s = nxt if 0.0 < nxt < 0.5 else 0.5 * (s + (0.5 if nxt >= 0.5 else 0.0))
    if kind == K.LOBE_BLINN:
        n = (-ln2 - math.log1p(-2.0 * s)) / (0.5 * math.log1p(-s))
    else:
        n = -ln2 / math.log1p(-2.0 * s) - 1.0
    return max(n, 0.0)


def exponent_to_roughness(n, kind=K.LOBE_PHONG):
    """The roughness (a float32, as Blender stores a socket's value) whose
    exponent is nearest n: what a scene sets for an exponent it wants."""
    lo, hi = 0.0, 1.0
    for _ in range(80):  # the exponent falls as the roughness rises
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if roughness_to_exponent(mid, kind) > n else (lo, mid)
    r = np.float32(0.5 * (lo + hi))
    near = [r, np.nextafter(r, np.float32(0)), np.nextafter(r, np.float32(1))]
    return float(min(near, key=lambda x: abs(np.float32(roughness_to_exponent(float(x), kind)) - np.float32(n))))


# A lobe's layer fields (bsdf.h): the Fresnel's f0, the F82 B or coat tint,
# the layer's weight, its id if it is a layer, the ids of the layers above it.
NO_LAYER = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, None, ())
# An anisotropic microfacet lobe's (alpha_y, Rotation in turns); alpha_y 0: isotropic.
ISOTROPIC = (0.0, 0.0)


def _lobe(kind, color, exponent=0.0, ior=1.0, texture=-1, flags=0, layer=NO_LAYER, aniso=ISOTROPIC):
    return [kind, np.asarray(color, np.float64), float(exponent), float(ior), int(texture), int(flags), layer,
            aniso]


def _rgb3(v):
    return tuple(round(float(x), 6) for x in np.asarray(v, np.float64)[:3])


def f0_from_ior(ior):
    return ((ior - 1.0) / (ior + 1.0)) ** 2


def ior_from_f0(f0):
    """Cycles' ior_from_F0 (its F0 clamped to 0.99)."""
    r = math.sqrt(min(max(f0, 0.0), 0.99))
    return (1.0 + r) / (1.0 - r)


def f82_tint_b(f0, tint):
    """Cycles' fresnel_f82tint_B: the F82-tint Fresnel's B, so that F(1/7) =
    tint x Schlick's F(1/7) (Kutz et al. 2021, "Novel aspects of the Adobe
    Standard Material")."""
    f = 6.0 / 7.0
    f5 = f ** 5
    schlick = f0 + (1.0 - f0) * f5
    return schlick * (7.0 / (f5 * f)) * (1.0 - tint)


# Below this alpha (Cycles' alpha_x alpha_y <= 5e-7) a microfacet lobe is a delta.
MF_ALPHA_MIN = 7.1e-4
# The node's distribution -> microfacet.h flags. Ashikhmin-Shirley is not
# modelled: GGX, with a warning.
_DISTRIBUTION_FLAGS = {"GGX": 0, "MULTI_GGX": K.MF_MULTISCATTER, "BECKMANN": K.MF_BECKMANN,
                       "ASHIKHMIN_SHIRLEY": 0}


def roughness_to_alpha(r):
    r = min(max(float(r), 0.0), 1.0)
    return r * r


def principled_aspect(anisotropic):
    """(alpha_x, alpha_y) / alpha of the Principled BSDF's Anisotropic, as
    Cycles' svm/closure.h: aspect sqrt(1 - 0.9 a), alpha_x = alpha / aspect."""
    aspect = math.sqrt(1.0 - 0.9 * min(max(anisotropic, 0.0), 1.0))
    return 1.0 / aspect, aspect


def glossy_aspect(anisotropy):
    """The same for the Glossy BSDF's Anisotropy, clamped to +-0.99 as
    Cycles does: alpha (1 - a) along the tangent and alpha / (1 - a) across
    it (a > 0), the reverse for a < 0; None where it is isotropic (|a| <= 1e-4)."""
    a = min(max(anisotropy, -0.99), 0.99)
    if abs(a) <= 1e-4:
        return None
    return (1.0 / (1.0 + a), 1.0 + a) if a < 0.0 else (1.0 - a, 1.0 / (1.0 - a))


# Cycles' default for an unlinked Tangent input (its LINK_TANGENT socket
# flag): the Geometry node's Tangent, a radial tangent about the object's Z
# from the Generated coordinates (kernel/geom/primitive.h, primitive_tangent).
DEFAULT_TANGENT = ("RADIAL", "Z")


class _Color:
    """A colour input: an RGB value, times an image if `texture` >= 0."""
    def __init__(self, rgb, texture=-1):
        self.rgb = np.asarray(rgb, np.float64)
        self.texture = texture

    def __mul__(self, s):
        return _Color(self.rgb * s, self.texture)


# Principled inputs not modelled yet, and the warning's word for each.
_PRINCIPLED_UNMODELLED = {"Thin Film Thickness": "thin film", "Diffuse Roughness": "diffuse roughness"}
# ... and those that the thesis's Glossy Models do not model either.
_PRINCIPLED_THESIS_UNMODELLED = {"Subsurface Weight": "subsurface", "Coat Weight": "coat", "Sheen Weight": "sheen"}


# Image Texture options as the core samples them (texture.h); Smart is
# Cubic, as in Cycles' CPU kernel.
WRAPS = {'REPEAT': K.WRAP_REPEAT, 'EXTEND': K.WRAP_EXTEND, 'CLIP': K.WRAP_CLIP, 'MIRROR': K.WRAP_MIRROR}
INTERPOLATIONS = {'Linear': K.INTERP_LINEAR, 'Closest': K.INTERP_CLOSEST, 'Cubic': K.INTERP_CUBIC,
                  'Smart': K.INTERP_CUBIC}


def image_problems(node):
    """What of an Image Texture node the core does not sample as asked, and
    what it does instead."""
    out = []
    if node.extension not in WRAPS:
        out.append(f"{node.extension.lower()} extension of {node.bl_label} (repeated)")
    if node.interpolation not in INTERPOLATIONS:
        out.append(f"{node.interpolation} interpolation of {node.bl_label} (linear)")
    if node.projection != 'FLAT':
        out.append(f"{node.projection.lower()} projection of {node.bl_label} (flat)")
    return out


class _Reader:
    # Normal inputs not read: the shading normal stays the mesh's.
    unread_normals = ("Normal", "Coat Normal")

    def __init__(self, glossy_lobe, textures):
        self.glossy_lobe = glossy_lobe
        self.textures = textures
        self.problems = []
        self.lobes = []
        self.emission = np.zeros(3)
        self.transparent = np.zeros(3)  # the Transparent BSDFs' weight (bsdf.h material_t.transparent)
        self.holdout = 0.0              # the Holdout shaders' weight beside other shaders
        self._alpha_read = False        # a Principled whose Alpha the caller took (GraphReader)
        # The anisotropic lobes' tangent: ("RADIAL", axis) or ("UV", UV map, '' the active one), or None.
        self.tangent = None

    # -- inputs ------------------------------------------------------------
    def _linked_value(self, node, sock, kinds):
        src = _upstream(sock)
        if src is not None and src.bl_idname in kinds:
            return src.outputs[0].default_value
        self.problems.append(f"{src.bl_label if src else 'a link'} into {node.bl_label} {sock.name}")
        return None

    def color(self, node, name, textured=True):
        """A _Color; an Image Texture's colour where the core can sample one."""
        sock = node.inputs[name]
        if sock.is_linked:
            src = _upstream(sock)
            if textured and src is not None and src.bl_idname == "ShaderNodeTexImage":
                if src.inputs["Vector"].is_linked:
                    self.problems.append(f"a Vector input of {src.bl_label} (the default UV map is used)")
                self.problems += image_problems(src)
                index = self.textures.of_node(src)
                if index >= 0:
                    return _Color(np.ones(3), index)
                self.problems.append(f"{src.bl_label} without a readable image")
                return _Color(sock.default_value[:3])
            v = self._linked_value(node, sock, {"ShaderNodeRGB"})
            if v is not None:
                return _Color(v[:3])
        return _Color(sock.default_value[:3])

    def rgb(self, node, name):
        """A colour the row holds as a constant (tints)."""
        return self.color(node, name, textured=False).rgb

    def value(self, node, name):
        sock = node.inputs[name]
        if sock.is_linked:
            v = self._linked_value(node, sock, {"ShaderNodeValue"})
            if v is not None:
                return float(v)
        return float(sock.default_value)

    # -- shaders -----------------------------------------------------------
    def fraction(self, node, name):
        """A [0, 1] input that splits the shader's weight between its lobes
        (Principled Metallic, Transmission Weight)."""
        return min(max(self.value(node, name), 0.0), 1.0) if name in node.inputs else 0.0

    def begin_share(self, name, part):
        """Lobes added until end_share take the fraction `name`'s share
        (`part` True) or the rest's; a constant fraction is in their weight."""

    def end_share(self):
        pass

    def begin_scale(self, node, name):
        """Lobes added until end_share take the factor input `name` / its
        row value (Coat Weight, Sheen Weight) where it varies; a constant one
        is in their weight."""

    def vary(self, node, role):
        """The lobe just added is `node`'s `role` (materials' Principled
        closures: "sheen", "coat", "metal", "glass", "specular"; "glossy",
        "dielectric" for those nodes): GraphReader gives the program its
        parameters that vary (the row holds the constant ones)."""

    def begin_normal(self, node, name):
        """Lobes added until end_normal have the normal input `name`
        (the Coat Normal: Cycles' coat closure's N, the surface's where
        unlinked); GraphReader compiles it, this reader warns it unread."""

    def end_normal(self):
        pass

    def tint(self, node, name):
        """A tint that is a lobe's colour (Sheen Tint), not negative."""
        return _Color(np.maximum(self.rgb(node, name), 0.0))

    def add_emission(self, node, color, strength, weight):
        """Cycles' emission closure: colour x strength x weight, radiance with no pi."""
        self.emission = self.emission + self.rgb(node, color) * self.value(node, strength) * weight

    def emits(self, node, strength):
        """The shader may emit: its strength is linked or not zero."""
        return strength in node.inputs and (node.inputs[strength].is_linked or self.value(node, strength) > 0.0)

    def add(self, kind, color, weight, exponent=0.0, ior=1.0, flags=0):
        c = color * weight
        self.lobes.append(_lobe(kind, c.rgb, exponent, ior, c.texture, flags))

    def transparent_color(self, node):
        """A Transparent BSDF's colour: a constant (GraphReader compiles graphs)."""
        return self.color(node, "Color", textured=False)

    def add_transparent(self, color, weight):
        """Cycles' bsdf_transparent: light passes straight through, by color x weight."""
        self.transparent = self.transparent + color.rgb * weight

    def add_holdout(self, weight):
        """Cycles' holdout closure: this share of the camera's view is a hole."""
        self.holdout += weight

    def distribution_flags(self, node):
        d = getattr(node, "distribution", "GGX")
        if d == "ASHIKHMIN_SHIRLEY":
            self.problems.append(f"Ashikhmin-Shirley distribution of {node.bl_label} (rendered as GGX)")
        return _DISTRIBUTION_FLAGS.get(d, 0)

    def glossy(self, color, roughness, weight, node=None, schlick=False, aniso=None):
        """A glossy lobe of the Glossy Model; as Cycles, the node's microfacet
        distribution with F = colour, or Schlick's F from F0 = colour.
        aniso: (alpha_x / alpha, alpha_y / alpha, Rotation) of an anisotropic
        lobe (whose tangent self.tangent gives), or None."""
        if self.glossy_lobe == K.LOBE_MICROFACET:
            alpha = roughness_to_alpha(roughness)
            if alpha <= MF_ALPHA_MIN:
                self.add(K.LOBE_MIRROR, color, weight)
            else:
                flags = (self.distribution_flags(node) if node is not None else 0) | (K.MF_FRESNEL_SCHLICK if schlick else 0)
                ax = alpha * aniso[0] if aniso is not None else alpha
                self.add(K.LOBE_MICROFACET, color, weight, ax, 1.0, flags)
                if aniso is not None:
                    self.lobes[-1][7] = (alpha * aniso[1], float(aniso[2]))
            return
        n = roughness_to_exponent(roughness, self.glossy_lobe)
        if n > MAX_EXPONENT:
            self.add(K.LOBE_MIRROR, color, weight)
        else:
            self.add(self.glossy_lobe, color, weight, n)

    def dielectric(self, node, color, weight, roughness, ior, refraction=False):
        """Glass (or the Refraction BSDF): smooth, or Walter's rough dielectric."""
        alpha = roughness_to_alpha(roughness)
        if alpha <= MF_ALPHA_MIN:
            self.add(K.LOBE_REFRACTION if refraction else K.LOBE_DIELECTRIC, color, weight, 0.0, ior)
            return
        # Multiscatter GGX glass as Cycles' (its albedo table); the Refraction BSDF has none.
        flags = self.distribution_flags(node) & (K.MF_BECKMANN | (0 if refraction else K.MF_MULTISCATTER))
        self.add(K.LOBE_MICROFACET_REFRACTION if refraction else K.LOBE_MICROFACET_GLASS, color, weight,
                 alpha, ior, flags)

    def anisotropic(self, node, aspect, rotation_name):
        """(alpha_x / alpha, alpha_y / alpha, Rotation) for glossy() from an
        aspect pair (None: isotropic), and the node's tangent noted; None
        under the thesis's Glossy Models, which are isotropic (warned)."""
        if aspect is None:
            return None
        if self.glossy_lobe != K.LOBE_MICROFACET:
            self.problems.append(f"anisotropy of {node.bl_label} (rendered isotropic by the "
                                 "thesis's Glossy Model)")
            return None
        tangent = self.tangent_of(node)
        if self.tangent is None:
            self.tangent = tangent
        elif tangent != self.tangent:
            self.problems.append("anisotropic lobes with different tangents (the first one's used for all)")
        return (*aspect, self.value(node, rotation_name))

    def tangent_of(self, node):
        """A BSDF's Tangent input as the export can give it: a Tangent node
        (radial about an axis, or a UV map's), Cycles' default unlinked."""
        sock = node.inputs.get("Tangent")
        if sock is None or not sock.is_linked:
            return DEFAULT_TANGENT
        src = _upstream(sock)
        if src is not None and src.bl_idname == "ShaderNodeTangent":
            if src.direction_type == 'UV_MAP':
                return ("UV", src.uv_map)
            return ("RADIAL", src.axis)
        self.problems.append(f"{src.bl_label if src else 'a link'} into {node.bl_label} Tangent "
                             "(the default radial tangent used)")
        return DEFAULT_TANGENT

    def displacement(self, out, material):
        if "Displacement" in out.inputs and out.inputs["Displacement"].is_linked:
            self.problems.append("the Displacement output (not rendered)")

    def shader_input(self, socket, weight):
        """The shader feeding a closure socket (GraphReader follows it into node groups)."""
        self.shader(_upstream(socket), weight)

    def shader(self, node, weight):
        if node is None or weight <= 0.0:
            return
        kind = node.bl_idname
        # A bump or normal map: the shading normal stays the mesh's.
        for name in self.unread_normals:
            if name in node.inputs and node.inputs[name].is_linked:
                self.problems.append(f"a {name} input of {node.bl_label} (the mesh's normal is used)")
        if kind == "ShaderNodeMixShader":
            fac = min(max(self.value(node, "Fac"), 0.0), 1.0)
            self.shader_input(node.inputs[1], weight * (1.0 - fac))
            self.shader_input(node.inputs[2], weight * fac)
        elif kind == "ShaderNodeAddShader":
            self.shader_input(node.inputs[0], weight)
            self.shader_input(node.inputs[1], weight)
        elif kind == "ShaderNodeBsdfDiffuse":
            self.add(K.LOBE_LAMBERT, self.color(node, "Color"), weight)
        elif kind == "ShaderNodeBsdfTranslucent":
            self.add(K.LOBE_TRANSLUCENT, self.color(node, "Color"), weight)
        elif kind == "ShaderNodeBsdfSheen":
            # Cycles' svm closure: Microfiber the LTC sheen (the Principled's,
            # alone here: nothing lies under it), Ashikhmin the velvet.
            rough = min(max(self.value(node, "Roughness"), 0.0), 1.0)
            if getattr(node, "distribution", "MICROFIBER") == "ASHIKHMIN":
                self.add(K.LOBE_VELVET, self.color(node, "Color"), weight, rough)
            else:
                self.add(K.LOBE_SHEEN, self.color(node, "Color"), weight, max(rough, 1e-3))
            self.vary(node, "sheen node")
        elif kind == "ShaderNodeBsdfMetallic":
            self.metallic(node, weight)
        elif kind == "ShaderNodeBsdfTransparent":
            self.add_transparent(self.transparent_color(node), weight)
        elif kind == "ShaderNodeEmission":
            self.add_emission(node, "Color", "Strength", weight)
        elif kind in ("ShaderNodeBsdfGlossy", "ShaderNodeBsdfAnisotropic"):
            aniso = None
            if "Anisotropy" in node.inputs:
                aniso = self.anisotropic(node, glossy_aspect(self.value(node, "Anisotropy")), "Rotation")
            self.glossy(self.color(node, "Color"), self.value(node, "Roughness"), weight, node, aniso=aniso)
            self.vary(node, "glossy")
        elif kind == "ShaderNodeBsdfGlass":
            self.dielectric(node, self.color(node, "Color"), weight, self.value(node, "Roughness"),
                            self.value(node, "IOR"))
            self.vary(node, "dielectric")
        elif kind == "ShaderNodeBsdfRefraction":
            self.dielectric(node, self.color(node, "Color"), weight, self.value(node, "Roughness"),
                            self.value(node, "IOR"), refraction=True)
            self.vary(node, "dielectric")
        elif kind == "ShaderNodeBsdfPrincipled":
            self.principled(node, weight)
        elif kind == "ShaderNodeHoldout":
            # A Holdout that is the whole surface is a triangle flag
            # (MaterialRegistry.is_holdout); mixed, its weight cuts the alpha.
            self.add_holdout(weight)
        elif kind == "ShaderNodeBsdfHair":
            self.hair(node, weight)
        elif kind == "ShaderNodeBsdfHairPrincipled":
            self.principled_hair(node, weight)
        else:
            self.problems.append(f"{node.bl_label} node (rendered as grey diffuse)")
            self.add(K.LOBE_LAMBERT, _Color(DEFAULT_COLOR), weight)

    def metallic(self, node, weight):
        """Cycles' Metallic BSDF (svm/closure.h, CLOSURE_BSDF_F82_CONDUCTOR and
        _PHYSICAL_CONDUCTOR): a microfacet reflection of colour 1 x weight,
        the Principled's anisotropy (aspect sqrt(1 - 0.9 a)), and either the
        F82-tint Fresnel of Base Color and Edge Tint (the Principled metal's)
        or the conductor Fresnel of the complex index IOR + i Extinction.
        Its inputs but Roughness and Base Color are read as constants (a
        varying graph is warned by value and rgb)."""
        if "Thin Film Thickness" in node.inputs and self.value(node, "Thin Film Thickness") > 0.0:
            self.problems.append("thin film of Metallic BSDF (not modelled)")
        roughness = min(max(self.value(node, "Roughness"), 0.0), 1.0)
        anisotropy = min(max(self.value(node, "Anisotropy"), 0.0), 1.0)
        aniso = self.anisotropic(node, principled_aspect(anisotropy) if anisotropy > 0.0 else None, "Rotation")
        white = _Color(np.ones(3))
        if getattr(node, "fresnel_type", "F82") == "PHYSICAL_CONDUCTOR":
            # Constants only, as the Principled's tints (a link is warned by rgb).
            n = np.maximum(self.rgb(node, "IOR"), 0.0)
            k = np.maximum(self.rgb(node, "Extinction"), 0.0)
            if self.glossy_lobe != K.LOBE_MICROFACET:
                # The thesis's Glossy Models: Schlick from the conductor's F0.
                f0 = ((n - 1) ** 2 + k ** 2) / ((n + 1) ** 2 + k ** 2)
                self.glossy(_Color(f0), roughness, weight, node, schlick=True)
                return
            self.glossy(white, roughness, weight, node, aniso=aniso)
            self.layer(n, k, flags=K.MF_FRESNEL_CONDUCTOR)
            return
        base = self.color(node, "Base Color")
        tint = np.clip(self.rgb(node, "Edge Tint"), 0.0, 1.0)
        varying_base = getattr(base, "value", None) is not None or base.texture >= 0
        if varying_base or self.glossy_lobe != K.LOBE_MICROFACET:
            if np.any(tint != 1.0):
                self.problems.append("Edge Tint of a Metallic BSDF with a varying Base Color or under the "
                                     "thesis's Glossy Models (rendered white)")
            clamped = base if getattr(base, "value", None) is not None else _Color(np.clip(base.rgb, 0.0, 1.0), base.texture)
            self.glossy(clamped, roughness, weight, node, schlick=True, aniso=aniso)
            return
        f0 = np.clip(base.rgb, 0.0, 1.0)
        b = f82_tint_b(f0, tint) if np.any(tint != 1.0) else np.zeros(3)
        self.glossy(white, roughness, weight, node, aniso=aniso)
        self.layer(f0, b, flags=K.MF_FRESNEL_F82)

    def hair_value(self, node, name):
        """A hair BSDF's scalar input as a constant (a varying one: its default, named)."""
        v = self.value(node, name)
        if getattr(v, "value", None) is not None:
            self.problems.append(f"{node.bl_label} {name} from a varying node graph (its default used)")
            return float(node.inputs[name].default_value)
        return float(v)

    def add_hair(self, kind, color, weight, first, ior=1.0, flags=0, rgb=(0.0, 0.0, 0.0), extra=(0.0, 0.0, 0.0),
                 coat=0.0, second=0.0, offset=0.0):
        """A hair lobe in the row's layout core/bsdf.c reads for hair (material_from_row)."""
        self.add(kind, color, weight, first, ior, flags)
        lb = self.lobes[-1]
        lb[6] = (_rgb3(rgb), _rgb3(extra), float(coat), None, ())
        lb[7] = (float(second), float(offset))

    def hair(self, node, weight):
        """Cycles' Hair BSDF (closure/bsdf_hair.h): Reflection or Transmission
        about the strand's tangent; its Tangent input is not read."""
        if node.inputs["Tangent"].is_linked:
            self.problems.append("a Tangent input of Hair BSDF (the strand's tangent used)")
        kind = K.LOBE_HAIR_TRANSMISSION if getattr(node, "component", "Reflection") == "Transmission" \
            else K.LOBE_HAIR_REFLECTION
        self.add_hair(kind, self.color(node, "Color", textured=False), weight, self.hair_value(node, "RoughnessU"),
                      second=self.hair_value(node, "RoughnessV"), offset=self.hair_value(node, "Offset"))

    def principled_hair(self, node, weight):
        """The Principled Hair BSDF's Chiang model (core/hair.c) from its
        inputs as Cycles' svm_node_closure_bsdf reads them; the strand's
        random number (Random unlinked or from Hair Info) varies Random
        Color and Random Roughness in the core."""
        model = getattr(node, "model", 'CHIANG')
        if model != 'CHIANG':
            self.problems.append(f"Principled Hair BSDF's {model.title()} model (rendered as Chiang's, "
                                 "Radial Roughness = Roughness, no Coat)")
        par = getattr(node, "parametrization", 'COLOR')
        code, rgb_name = {'COLOR': (0, "Color"), 'MELANIN': (1, "Tint"),
                          'ABSORPTION': (2, "Absorption Coefficient")}.get(par, (0, "Color"))
        rnd = node.inputs["Random"]
        if rnd.is_linked:
            src = _upstream(rnd)
            if src is None or src.bl_idname != "ShaderNodeHairInfo":
                self.problems.append(f"{src.bl_label if src else 'a link'} into Principled Hair BSDF Random "
                                     "(the strand's random number used)")
        roughness = self.hair_value(node, "Roughness")
        radial = self.hair_value(node, "Radial Roughness") if model == 'CHIANG' else roughness
        coat = self.hair_value(node, "Coat") if model == 'CHIANG' else 0.0
        random_roughness = min(max(self.hair_value(node, "Random Roughness"), 0.0), 1.0)
        extra = (self.hair_value(node, "Melanin"), self.hair_value(node, "Melanin Redness"),
                 self.hair_value(node, "Random Color")) if code == 1 else (0.0, 0.0, 0.0)
        self.add_hair(K.LOBE_HAIR, _Color(np.ones(3)), weight, roughness, self.hair_value(node, "IOR"),
                      code + 4 * int(round(random_roughness * 65535)), self.rgb(node, rgb_name), extra, coat, radial,
                      self.hair_value(node, "Offset"))

    def layer(self, f0=(0.0, 0.0, 0.0), tint=(0.0, 0.0, 0.0), weight=0.0, is_layer=False, under=(), flags=0, ior=None):
        """Sets the layer fields of the lobe just added; returns its layer id (or None)."""
        lb = self.lobes[-1]
        lb[5] |= flags
        if ior is not None:
            lb[3] = float(ior)
        lid = None
        if is_layer:
            lid = ("layer", lb[0], round(lb[2], 6), round(lb[3], 6), _rgb3(f0), _rgb3(tint), round(weight, 6), lb[5])
        lb[6] = (_rgb3(f0), _rgb3(tint), float(weight), lid, tuple(under))
        return lid

    def principled(self, node, weight):
        if "Alpha" in node.inputs and not self._alpha_read:
            # Cycles' Principled: a Transparent BSDF of weight 1 - alpha beside
            # the rest, every other closure (emission too) times alpha.
            alpha = min(max(self.value(node, "Alpha"), 0.0), 1.0)
            if alpha < 1.0:
                self.add_transparent(_Color(np.ones(3)), weight * (1.0 - alpha))
                weight *= alpha
        if self.glossy_lobe == K.LOBE_MICROFACET:
            self.principled_cycles(node, weight)
        else:
            self.principled_thesis(node, weight)

    def principled_cycles(self, node, weight):
        """Cycles' Principled BSDF (kernel/svm/closure.h) as its closures:
        sheen, coat, then metal (F82 tint), transmission and the dielectric
        specular layer, then diffuse, each under the layers above it (the
        lobe's mask; the core scales it by what each layer passes on)."""
        has = node.inputs.__contains__
        base = self.color(node, "Base Color")
        metallic = self.fraction(node, "Metallic")
        roughness = self.value(node, "Roughness")
        ior = max(self.value(node, "IOR"), 1e-5)
        transmission = self.fraction(node, "Transmission Weight")
        for name, what in _PRINCIPLED_UNMODELLED.items():
            if has(name) and self.value(node, name) > 0.0:
                self.problems.append(f"Principled {what}")
        anisotropic = min(max(self.value(node, "Anisotropic"), 0.0), 1.0) if has("Anisotropic") else 0.0
        # Cycles gives the metal and the specular layer the tangent (not the coat, not the glass).
        aniso = self.anisotropic(node, principled_aspect(anisotropic) if anisotropic > 0.0 else None,
                                 "Anisotropic Rotation")
        tint = np.maximum(self.rgb(node, "Specular Tint"), 0.0) if has("Specular Tint") else np.ones(3)
        level = max(self.value(node, "Specular IOR Level"), 0.0) if has("Specular IOR Level") else 0.5
        subsurface = self.fraction(node, "Subsurface Weight")
        coat = max(self.value(node, "Coat Weight"), 0.0) if has("Coat Weight") else 0.0
        multi = self.distribution_flags(node) & K.MF_MULTISCATTER
        varying_base = getattr(base, "value", None) is not None or base.texture >= 0
        clamped = base if getattr(base, "value", None) is not None else _Color(np.minimum(base.rgb, 1.0), base.texture)
        white = _Color(np.ones(3))
        above = []
        sheen = max(self.value(node, "Sheen Weight"), 0.0) if has("Sheen Weight") else 0.0
        if sheen > 0.0:
            # The microfibre sheen over everything (its normal the shading normal: no coat normal).
            sheen_r = min(max(self.value(node, "Sheen Roughness"), 1e-3), 1.0)
            sheen_tint = self.tint(node, "Sheen Tint")
            self.begin_scale(node, "Sheen Weight")
            self.add(K.LOBE_SHEEN, sheen_tint, weight * sheen, sheen_r)
            self.end_share()
            above = [self.layer(sheen * np.maximum(self.rgb(node, "Sheen Tint"), 0.0), weight=1.0, is_layer=True)]
            self.vary(node, "sheen")
        if coat > 0.0:
            coat_r = min(max(self.value(node, "Coat Roughness"), 0.0), 1.0)
            coat_ior = max(self.value(node, "Coat IOR"), 1.0)
            coat_tint = np.maximum(self.rgb(node, "Coat Tint"), 0.0)
            # Always GGX, energy-preserving, with the exact dielectric Fresnel (f0 = F0(ior)).
            self.begin_scale(node, "Coat Weight")
            self.begin_normal(node, "Coat Normal")
            self.glossy(white, coat_r, weight * coat, None)
            self.end_normal()
            self.end_share()
            above = above + [self.layer(np.full(3, f0_from_ior(coat_ior)), coat_tint, min(coat, 1.0), True,
                                        under=above, flags=K.MF_FRESNEL_GENERALIZED | K.MF_MULTISCATTER | K.MF_COAT,
                                        ior=coat_ior)]
            self.vary(node, "coat")
            if self.emits(node, "Emission Strength"):
                self.problems.append("Principled emission under a coat (not attenuated by it)")
        self.begin_share("Metallic", True)
        if metallic > 0.0:
            if varying_base:
                # A textured or varying base colour drives the lobe's colour: Schlick from F0 = colour.
                if np.any(tint != 1.0):
                    self.problems.append("Specular Tint of a metal with a varying Base Color (rendered white)")
                self.glossy(clamped, roughness, weight * metallic, node, schlick=True, aniso=aniso)
                self.layer(under=above)
                self.vary(node, "metal")
            else:
                f0 = np.minimum(clamped.rgb, 1.0)
                b = f82_tint_b(f0, np.minimum(tint, 1.0)) if np.any(tint != 1.0) else np.zeros(3)
                self.glossy(white, roughness, weight * metallic, node, aniso=aniso)
                self.layer(f0, b, under=above, flags=K.MF_FRESNEL_F82)
                self.vary(node, "metal")
        self.end_share()
        self.begin_share("Metallic", False)
        dielectric = weight * (1.0 - metallic)
        self.begin_share("Transmission Weight", True)
        if transmission > 0.0 and dielectric > 0.0:
            if varying_base:
                # The lobe's colour carries the varying base: both reflection and transmission tinted.
                self.dielectric(node, clamped, dielectric * transmission, roughness, ior)
                self.layer(under=above)
                self.vary(node, "dielectric")
            else:
                # Cycles' Principled glass: reflection of F0 x Specular Tint, untinted;
                # transmission tinted by sqrt(base) at each crossing (base through a closed object).
                self.dielectric(node, white, dielectric * transmission, roughness, ior)
                self.layer(np.minimum(f0_from_ior(ior) * tint, 1.0), np.sqrt(clamped.rgb), under=above,
                           flags=K.MF_FRESNEL_GENERALIZED)
                self.vary(node, "glass")
        self.end_share()
        self.begin_share("Transmission Weight", False)
        opaque = dielectric * (1.0 - transmission)
        if opaque > 0.0:
            # Specular IOR Level scales F0 (0.5 = as is), Cycles' "IOR adjustment".
            eta, f0 = ior, f0_from_ior(ior)
            if level != 0.5:
                f0 *= 2.0 * level
                eta = ior_from_f0(f0)
                if ior < 1.0:
                    eta = 1.0 / eta
            spec_above = list(above)
            if eta != 1.0:
                self.glossy(white, roughness, opaque, node, aniso=aniso)
                spec_above.append(self.layer(np.minimum(f0 * tint, 1.0), weight=1.0, is_layer=True, under=above,
                                             flags=K.MF_FRESNEL_GENERALIZED | multi, ior=eta))
                self.vary(node, "specular")
            self.begin_share("Subsurface Weight", True)
            if subsurface > 0.0:
                # Subsurface scattering is not modelled: Cycles' BSSRDF's
                # weight, as a diffuse lobe of its albedo.
                self.problems.append("Principled subsurface (rendered as diffuse)")
                self.add(K.LOBE_LAMBERT, clamped, subsurface * opaque)
                self.layer(under=spec_above)
            self.end_share()
            self.begin_share("Subsurface Weight", False)
            self.add(K.LOBE_LAMBERT, base, (1.0 - subsurface) * opaque)
            self.layer(under=spec_above)
            self.end_share()
        self.end_share()
        self.end_share()
        if "Emission Strength" in node.inputs:
            self.add_emission(node, "Emission Color", "Emission Strength", weight)

    def principled_thesis(self, node, weight):
        base = self.color(node, "Base Color")
        metallic = self.fraction(node, "Metallic")
        roughness = self.value(node, "Roughness")
        ior = self.value(node, "IOR")
        transmission = self.fraction(node, "Transmission Weight")
        for name, what in {**_PRINCIPLED_UNMODELLED, **_PRINCIPLED_THESIS_UNMODELLED}.items():
            if name in node.inputs and self.value(node, name) > 0.0:
                self.problems.append(f"Principled {what}")
        if "Anisotropic" in node.inputs and self.value(node, "Anisotropic") > 0.0:
            self.problems.append("Principled anisotropic (rendered isotropic by the thesis's Glossy Model)")
        tint = self.rgb(node, "Specular Tint") if "Specular Tint" in node.inputs else np.ones(3)
        # Cycles' Principled clamps the base colour to 1 for its metal's F0
        # and its transmission tint (clamped_base_color), not for the
        # diffuse. (An image into Base Color is not clamped here: the core
        # multiplies it in per hit.)
        # A colour from a varying node graph keeps its program (unclamped).
        clamped = base if getattr(base, "value", None) is not None else _Color(np.minimum(base.rgb, 1.0), base.texture)
        self.begin_share("Metallic", True)
        if metallic > 0.0:
            # Cycles' F82-tint Fresnel, with the default white Specular Tint: Schlick from F0 = base.
            if np.any(np.asarray(tint) != 1.0):
                self.problems.append("Specular Tint of a metal (rendered white)")
            self.glossy(clamped, roughness, weight * metallic, node, schlick=True)
        self.end_share()
        self.begin_share("Metallic", False)
        dielectric = weight * (1.0 - metallic)
        self.begin_share("Transmission Weight", True)
        if transmission > 0.0 and dielectric > 0.0:
            if self.glossy_lobe == K.LOBE_MICROFACET:
                self.dielectric(node, clamped, dielectric * transmission, roughness, ior)
            else:
                if roughness > 0.0:
                    self.problems.append("rough transmission (rendered smooth)")
                self.add(K.LOBE_DIELECTRIC, clamped, dielectric * transmission, 0.0, ior)
        self.end_share()
        self.begin_share("Transmission Weight", False)
        opaque = dielectric * (1.0 - transmission)
        if opaque > 0.0:
            # The specular layer's normal-incidence reflectance of the IOR
            # (scaled by Specular IOR Level, 0.5 = as is), the rest diffuse:
            # k_d + k_s <= 1 as the modified Phong model requires.
            level = self.value(node, "Specular IOR Level") if "Specular IOR Level" in node.inputs else 0.5
            f0 = ((ior - 1.0) / (ior + 1.0)) ** 2 * 2.0 * min(max(level, 0.0), 1.0) if ior > 0 else 0.0
            f0 = min(f0, 1.0)
            if f0 > 0.0:
                # Cycles tints the dielectric's F0 by Specular Tint.
                self.glossy(_Color(np.full(3, f0) * np.clip(tint, 0.0, None)), roughness, opaque, node)
            self.add(K.LOBE_LAMBERT, base, (1.0 - f0) * opaque)
        self.end_share()
        self.end_share()
        if "Emission Strength" in node.inputs:
            self.add_emission(node, "Emission Color", "Emission Strength", weight)


def _merge(lobes):
    """Sums lobes of the same kind and parameters; keeps the MAX_LOBES brightest."""
    merged = {}
    for kind, color, exponent, ior, texture, flags, layer, aniso in lobes:
        key = (kind, round(exponent, 6), round(ior, 6), texture, flags, layer, aniso)
        if key in merged:
            merged[key][1] = merged[key][1] + color
        else:
            merged[key] = [kind, color, exponent, ior, texture, flags, layer, aniso]
    out = [m for m in merged.values() if np.any(m[1] > 0)]
    out.sort(key=lambda m: -float(np.dot(m[1], (0.2126, 0.7152, 0.0722))))
    return out[:K.MAX_LOBES], len(out) > K.MAX_LOBES


def row_from(lobes, emission, transparent=(0.0, 0.0, 0.0), holdout=0.0):
    row = np.zeros(K.MATERIAL_FLOATS, np.float32)
    row[K.MATERIAL_HOLDOUT] = max(holdout, 0.0)
    row[0:3] = np.maximum(emission, 0.0)
    row[K.MATERIAL_TRANSPARENT:K.MATERIAL_TRANSPARENT + 3] = np.maximum(transparent, 0.0)
    row[3] = len(lobes)
    ids = [lb[6][3] for lb in lobes]
    for i, (kind, color, exponent, ior, texture, flags, layer, aniso) in enumerate(lobes):
        b = 4 + K.LOBE_FLOATS * i
        f0, tint, weight, _, under = layer
        # The layers above it, by their index here (a dropped layer passes everything).
        mask = sum(1 << j for j, lid in enumerate(ids) if lid is not None and lid in under and j != i)
        # Colours above 1 pass as Cycles takes them (only negative ones are cut).
        row[b:b + 18] = (kind, *np.maximum(color, 0.0), min(exponent, 3e38), ior, texture, flags,
                         *f0, *tint, mask, weight, min(aniso[0], 3e38), aniso[1])
    return row


def default_row():
    return row_from([_lobe(K.LOBE_LAMBERT, DEFAULT_COLOR)], np.zeros(3))


def convert(material, glossy_lobe=K.LOBE_PHONG, textures=None, program=None):
    """Returns (row, problems) for one Blender material. With a
    shader_graph.MaterialProgram, linked inputs are compiled node graphs: the
    row is then the constant fallback and lobe layout, program.words the
    shader program if some input varies over the surface."""
    COUNTS["material", getattr(material, "original", material).name_full] += 1
    textures = textures if textures is not None else TextureRegistry()
    tree = _node_tree(material)
    if tree is None:
        return row_from([_lobe(K.LOBE_LAMBERT, material.diffuse_color[:3])], np.zeros(3)), []
    out = tree.get_output_node('CYCLES') or tree.get_output_node('ALL')
    if out is None:
        return row_from([], np.zeros(3)), ["no Material Output node (rendered black)"]
    reader = _Reader(glossy_lobe, textures) if program is None else program.reader(glossy_lobe, textures)
    # An unconnected surface renders black, as in Cycles.
    surface = _upstream(out.inputs["Surface"])
    if surface is not None and surface.bl_idname == "ShaderNodeHoldout":
        return row_from([], np.zeros(3)), []  # black; the film's alpha is cut by the triangle flag
    reader.displacement(out, material)
    reader.shader_input(out.inputs["Surface"], 1.0)
    lobes, dropped = _merge(reader.lobes) if program is None else program.merge(reader)
    if dropped:
        reader.problems.append(f"more than {K.MAX_LOBES} distinct shaders (the faintest dropped)")
    row = row_from(lobes, reader.emission, reader.transparent, reader.holdout)
    if not np.all(np.isfinite(row)):
        reader.problems.append("non-finite values (rendered as default grey)")
        row = default_row()
    if program is not None:
        program.aniso_tangent = reader.tangent
    return row, reader.problems


class TextureRegistry:
    """Images that materials sample, each exported once."""

    def __init__(self):
        self.images = []
        self.index_of = {}

    def of_node(self, node, straight=False):
        """The index of an Image Texture node's image as the node samples it."""
        return self.index(node.image, *self.sampling(node), straight=straight)

    @staticmethod
    def sampling(node):
        """An Image Texture node's (extension, interpolation) as the core's."""
        return (WRAPS.get(node.extension, K.WRAP_REPEAT), INTERPOLATIONS.get(node.interpolation, K.INTERP_LINEAR))

    def index(self, image, wrap=K.WRAP_REPEAT, interp=K.INTERP_LINEAR, straight=False):
        """The image's index, or -1 if it has no pixels; its colour as the
        Image Texture gives it with its Alpha output unused, or with
        `straight` as a byte image's with it used (images.image_texels)."""
        if image is None:
            return -1
        key = (image.name_full, wrap, interp) + (("straight",) if straight else ())
        if key not in self.index_of:
            texels, srgb = image_texels(image, straight)
            self.index_of[key] = -1 if texels is None else len(self.images)
            if texels is not None:
                h, w = texels.shape[:2]
                self.images.append((w, h, texels.reshape(-1), wrap, interp, int(srgb)))
        return self.index_of[key]

    def alpha_index(self, node):
        """(index, how): an Image Texture node's image's alpha channel as a
        grey image, sampled as the node samples its colour, and how its
        colour goes with it (images.image_alpha); index -1 if it has none
        (alpha 1)."""
        if node.image is None:
            return -1, None
        wrap, interp = self.sampling(node)
        key = (node.image.name_full, wrap, interp, "alpha")
        if key not in self.index_of:
            got = image_alpha(node.image)
            self.index_of[key] = (-1, None) if got is None else (len(self.images), got[1])
            if got is not None:
                h, w = got[0].shape
                self.images.append((w, h, np.repeat(got[0].reshape(-1), 3), wrap, interp, 0))
        return self.index_of[key]


def _material_key(material):
    """The original material's name: evaluated copies and the original are one material."""
    return material.original.name_full if hasattr(material, "original") else material.name_full


class MaterialRegistry:
    """Global material table; index 0 is the default surface."""

    def __init__(self, warnings, glossy_lobe=K.LOBE_PHONG):
        self.rows = [default_row()]
        self.index_of = {}
        self.warnings = warnings
        self.glossy_lobe = glossy_lobe
        self.textures = TextureRegistry()
        self.holdout_of = {}
        self.programs = [None]  # per row: its shader_graph.MaterialProgram, or None
        self.volumes = [None]   # per row: (volume row, surface only its boundary, density program words
        #                         or None, material name) of its Volume output, or None
        self.tangents = [None]  # per row: its anisotropic lobes' tangent (_Reader.tangent), or None

    def index(self, material):
        if material is None:
            return 0
        key = _material_key(material)
        if key not in self.index_of:
            volume, volume_problems = self._volume(material)
            row, program, tangent = self._convert(material, volume_problems)
            self.index_of[key] = len(self.rows)
            self.rows.append(row)
            self.programs.append(program)
            self.volumes.append(volume)
            self.tangents.append(tangent)
        return self.index_of[key]

    def refresh(self, material):
        """Re-reads an edited material into its row, keeping its index (the
        objects' material maps stay valid). Images it no longer samples stay
        in the texture table until the next full export."""
        key = _material_key(material)
        if key not in self.index_of:
            return False
        i = self.index_of[key]
        self.volumes[i], volume_problems = self._volume(material)
        self.rows[i], self.programs[i], self.tangents[i] = self._convert(material, volume_problems)
        self.holdout_of.pop(key, None)  # it may have become, or stopped being, a Holdout
        return True

    def _convert(self, material, volume_problems=()):
        from .shader_graph import compile_material
        row, problems, program = compile_material(material, self.glossy_lobe, self.textures)
        problems = list(problems) + list(volume_problems)
        tangent = getattr(program, "aniso_tangent", None)
        if tangent is not None and tangent[0] == "RADIAL" and program.tangent_maps:
            # One tangent per triangle: a tangent-space Normal Map's UV tangent wins.
            problems.append("a radial anisotropic tangent beside a tangent-space Normal Map "
                            "(the UV map's tangent used for both)")
            tangent = None
        if problems:
            self.warnings.append(f"Material '{material.name}': not supported yet: "
                                 + "; ".join(dict.fromkeys(problems)))
        aov_outputs = getattr(getattr(program, "aov", None), "outputs", None)
        return row, program if program.words is not None or aov_outputs else None, tangent

    def _volume(self, material):
        """((volume row, boundary) of the material's Volume output or None,
        what of it is not modelled)."""
        from .volumes import read_volume_program, surface_unlinked
        tree = _node_tree(material)
        out = (tree.get_output_node('CYCLES') or tree.get_output_node('ALL')) if tree is not None else None
        row, words, problems = read_volume_program(out, self.textures)
        return (None if row is None else (row, surface_unlinked(out), words, material.name)), problems

    def volumes_arg(self, world_volume=None, pieces=(), origin=(0.0, 0.0, 0.0)):
        """Scene(volumes=...): (material_volume, rows, world[, heterogeneous]),
        or None in a scene without volumes (whose paths then run none of
        their code); heterogeneous only if a volume has a density program."""
        from .volumes import heterogeneous_arg
        rows, programs, mv = [], [], np.full((len(self.rows), 2), -1, np.int32)
        mv[:, 1] = 0
        for i, v in enumerate(self.volumes):
            if v is not None:
                mv[i] = (len(rows), int(v[1]))
                rows.append(v[0])
                programs.append(None if v[2] is None else (i, v[3], v[2]))
        world = -1
        if world_volume is not None:
            world = len(rows)
            varying = isinstance(world_volume, tuple)  # (row, density program words): export/volumes.py
            rows.append(world_volume[0] if varying else world_volume)
            programs.append((None, "World", world_volume[1]) if varying else None)
        if not rows:
            return None
        het = heterogeneous_arg(programs, pieces, origin, self.warnings)
        return (mv.ravel(), np.array(rows, np.float32).ravel(), world) + ((het,) if het is not None else ())

    def programs_arg(self):
        """Scene(programs=...): the shader programs of materials whose graphs vary, or None."""
        from .shader_graph import pack
        return pack(self.programs)

    def array(self):
        return np.array(self.rows, np.float32).reshape(-1, K.MATERIAL_FLOATS)

    def is_holdout(self, material):
        """The material's surface is a Holdout shader: a hole in the film where
        the camera sees it (Cycles' SD_HOLDOUT). A holdout mixed with other
        shaders would need partial coverage and is not one."""
        if material is None:
            return False
        key = _material_key(material)
        if key not in self.holdout_of:
            tree = _node_tree(material)
            out = (tree.get_output_node('CYCLES') or tree.get_output_node('ALL')) if tree is not None else None
            node = _upstream(out.inputs["Surface"]) if out is not None else None
            self.holdout_of[key] = node is not None and node.bl_idname == "ShaderNodeHoldout"
        return self.holdout_of[key]

    def _lobe_fields(self, index, field):
        row = self.rows[index]
        n = int(row[3])
        return [row[4 + K.LOBE_FLOATS * i + field] for i in range(n)]

    def is_textured(self, index):
        """Reads UVs: an image in the row, or a program that reads them."""
        p = self.programs[index]
        return any(t >= 0 for t in self._lobe_fields(index, 6)) or (p is not None and p.reads_uv)

    def is_emissive(self, index):
        return any(float(c) != 0.0 for c in self.rows[index][0:3])

    def is_refractive(self, index):
        return any(int(k) in (K.LOBE_DIELECTRIC, K.LOBE_REFRACTION, K.LOBE_MICROFACET_GLASS,
                              K.LOBE_MICROFACET_REFRACTION) for k in self._lobe_fields(index, 0))
