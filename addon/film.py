"""The film: per-pixel running sums of the samples a render has taken, so
that passes of samples can be added (progressive, adaptive and time-limited
rendering), and the noise estimated from the samples themselves.

The variance of a pixel's mean is the running variance of its sample
luminances over n; the relative error of a pixel is its standard error over
sqrt(mean^2 + EPSILON), the relMSE convention (verification.md, 4), which
keeps black pixels from dividing by zero.

Alpha (coverage) and the enabled data passes are summed the same way; a
pass that is not enabled has no buffer at all.
"""

import numpy as np


def tiles(width, height, size):
    """(x, y, w, h) tiles of the film, top row first (Blender's y runs up):
    the order a render shows them in."""
    out = []
    for y in range(((height - 1) // size) * size, -1, -size):
        for x in range(0, width, size):
            out.append((x, y, min(size, width - x), min(size, height - y)))
    return out

# relMSE's epsilon on a squared radiance: errors on pixels darker than
# ~0.01 are measured as absolute.
EPSILON = 1e-4
LUMINANCE = np.array((0.2126, 0.7152, 0.0722))  # Rec.709, as the core's

# The passes Kajiya writes: Blender's name (Cycles' list_render_passes) ->
# (channels of render_tile's buffer, its keyword).
DATA_PASSES = {
    "Depth": (1, "depth"),
    "Mist": (1, "mist"),
    "Position": (3, "position"),
    "UV": (3, "uv"),
    "Normal": (3, "normal"),
    "Vector": (5, "vector"),  # 4 channels and the fraction of samples that hit (Cycles' motion weight)
    "Denoising Normal": (3, "denoising_normal"),
    "Denoising Albedo": (3, "albedo"),
    "Emission": (3, "emission"),
    "Environment": (3, "environment"),
    "Ambient Occlusion": (1, "ao"),
    "Object Index": (1, "object_index"),
    "Material Index": (1, "material_index"),
}
for _kind in ("Diffuse", "Glossy", "Transmission"):
    for _part in ("Direct", "Indirect", "Color"):
        DATA_PASSES[f"{_kind} {_part}"] = (3, f"{_kind.lower()}_{_part.lower()}")

# Overwritten by the render's first sample, not averaged (Cycles'
# film_overwrite_pass at sample 0).
FIRST_SAMPLE = ("Depth", "Position", "Object Index", "Material Index")

# Cryptomatte layers (Cycles' names) -> render_tile's keyword. Each keeps,
# per pixel, `slots` (id, summed coverage) pairs that render_tile adds to
# in place; the passes CryptoObject00, 01, ... show them sorted by coverage
# and over the samples, two ranks a pass (RGBA: id, coverage, id, coverage),
# as Cycles' film_cryptomatte_post and film_get_pass_pixel_cryptomatte.
CRYPTO_KEYS = {"CryptoObject": "crypto_object", "CryptoMaterial": "crypto_material",
               "CryptoAsset": "crypto_asset"}


def crypto_pass(name):
    """(layer, rank pair) of a Cryptomatte pass name ("CryptoObject01" -> ("CryptoObject", 1)), or None."""
    layer, digits = name[:-2], name[-2:]
    return (layer, int(digits)) if layer in CRYPTO_KEYS and digits.isdigit() else None

# Direct and Indirect light are stored as the contributions' sums and read
# divided by their Color pass (Cycles' kernel/film/read.h, pass_divide), which
# the film keeps for them even when it is not shown.
DIVIDE_BY = {f"{k} {part}": f"{k} Color" for k in ("Diffuse", "Glossy", "Transmission")
             for part in ("Direct", "Indirect")}


def safe_divide_even_color(a, b):
    """Cycles' safe_divide_even_color (util/math_float3.h): a / b per
    channel, 0 where b is 0, and where some channels of b are 0 those take
    the others' ratio, so a grey stays grey."""
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(b != 0.0, a / np.where(b != 0.0, b, 1.0), 0.0)
    zero = b == 0.0
    nz = (~zero).sum(axis=-1, keepdims=True)
    fill = np.where(nz > 0, (q * ~zero).sum(axis=-1, keepdims=True) / np.maximum(nz, 1), 0.0)
    return np.where(zero, fill, q)

# The shadow catcher's floats a pixel, as render_tile's catcher buffer
# (core/integrator.h: CATCHER_*): the split paths' light, the matte, its
# transparency, the samples that split, the world behind the catcher.
CATCHER_FLOATS = 11
SHADOW_CATCHER = "Shadow Catcher"
# A light group's pass: Combined_<name> (Cycles' list_render_passes).
LIGHTGROUP_PREFIX = "Combined_"
# The core's cap on a render's light groups (core/scene.h MAX_LIGHTGROUPS).
MAX_LIGHTGROUPS = 32


def shadow_catcher_settings(view_layer):
    """Where the view layer's Shadow Catcher pass toggle lives: Cycles'
    (view_layer.cycles, so a Cycles file keeps its pass) where the Cycles
    add-on is enabled, else Kajiya's own; None without a view layer."""
    for name in ("cycles", "kajiya"):
        settings = getattr(view_layer, name, None)
        if hasattr(settings, "use_pass_shadow_catcher"):
            return settings
    return None


def safe_divide_shadow_catcher(a, b):
    """Cycles' safe_divide_shadow_catcher (kernel/film/read.h): a / b per
    channel, 1 where b is 0 (no light to change)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0.0, a / np.where(b != 0.0, b, 1.0), 1.0)


# What Cycles' film reads where no sample met a surface (kernel/film/read.h:
# film_get_pass_pixel_depth): far away, not touching the lens.
DEPTH_MISS = 1e10


class Film:
    def __init__(self, width, height, passes=(), mist=(5.0, 25.0, 2.0), ao_distance=10.0, crypto_slots=0,
                 aovs=(), catcher=None, lightgroups=()):
        self.sum = np.zeros((height, width, 3), np.float64)
        self.sum_sq = np.zeros((height, width), np.float64)
        self.sum_alpha = np.zeros((height, width), np.float64)
        self.n = np.zeros((height, width), np.int64)
        # Depth and Position are the first sample's (as Cycles writes them), the others sums.
        passes = list(passes)
        # The Cryptomatte layers of the passes named, sums of (id, coverage) slots.
        self.crypto = {layer: np.zeros((height, width, crypto_slots, 2), np.float32)
                       for layer in dict.fromkeys(c[0] for c in map(crypto_pass, passes) if c)}
        self.crypto_passes = [n for n in passes if crypto_pass(n)]
        # Shader AOVs [(name, channels)]: one sum of all their channels, in order.
        self.aovs = {}
        at = 0
        for name, channels in aovs:
            self.aovs[name] = (at, channels)
            at += channels
        self.aov_sum = np.zeros((height, width, at), np.float64) if at else None
        # A scene with shadow catchers: their sums, and how Combined shows
        # them (catcher: "approximate", the shadow in the alpha, or
        # "approximate_world", over the world, for an opaque film; "pass",
        # the Shadow Catcher pass holding it; as Cycles' film).
        self.catcher_mode = catcher
        self.catcher = np.zeros((height, width, CATCHER_FLOATS), np.float64) if catcher else None
        # The view layer's light groups, one RGB sum each, in order.
        self.lightgroups = list(lightgroups)
        self.group_sum = np.zeros((height, width, 3 * len(self.lightgroups)), np.float64) if self.lightgroups else None
        passes = [n for n in passes if not crypto_pass(n) and n != SHADOW_CATCHER
                  and not n.startswith(LIGHTGROUP_PREFIX)]
        passes += [DIVIDE_BY[n] for n in passes if n in DIVIDE_BY and DIVIDE_BY[n] not in passes]
        self.passes = {name: np.zeros((height, width, DATA_PASSES[name][0]),
                                      np.float32 if name in FIRST_SAMPLE else np.float64)
                       for name in dict.fromkeys(passes)}
        # What render_tile needs besides the buffers: World > Mist Pass
        # (start, depth, falloff exponent) and the world's AO distance.
        self.settings = {}
        if "Mist" in self.passes:
            self.settings["mist_settings"] = tuple(float(x) for x in mist)
        if "Ambient Occlusion" in self.passes:
            self.settings["ao_distance"] = float(ao_distance)
        if self.crypto:
            self.settings["crypto_slots"] = int(crypto_slots)

    def pass_buffers(self, w, h, first, at=(0, 0)):
        """Fresh render_tile buffers of the enabled passes (keyword -> array);
        the first-sample passes only for the render's first sample; copies of
        the Cryptomatte sums of the tile at `at` (which render_tile adds to);
        and the settings those passes read."""
        bufs = {DATA_PASSES[name][1]: np.empty((h, w, DATA_PASSES[name][0]), np.float32)
                for name in self.passes if first or name not in FIRST_SAMPLE}
        if self.aov_sum is not None:
            bufs["aovs"] = np.empty((h, w, self.aov_sum.shape[-1]), np.float32)
        if self.catcher is not None:
            bufs["catcher"] = np.empty((h, w, CATCHER_FLOATS), np.float32)
        if self.group_sum is not None:
            bufs["lightgroups"] = np.empty((h, w, self.group_sum.shape[-1]), np.float32)
        x, y = at
        for layer, sums in self.crypto.items():
            bufs[CRYPTO_KEYS[layer]] = np.ascontiguousarray(sums[y:y + h, x:x + w])
        return {**bufs, **self.settings} if bufs else bufs

    def add(self, tile, samples, mean_rgba, mean_sq, active=None, aov=None):
        """Adds a tile's pass: `samples` samples per active pixel, their mean
        colour and coverage, mean squared luminance and, in aov (render_tile's
        keyword -> array), the enabled data passes' means."""
        x, y, w, h = tile
        sl = (slice(y, y + h), slice(x, x + w))
        # Only active pixels: the core leaves the others' buffers untouched
        # (uninitialised), and 0 x NaN would still poison the sums.
        # Where every pixel is active, a plain view: no mask to build and apply.
        m = ... if active is None or active.all() else active.astype(bool)
        self.sum[sl][m] += mean_rgba[..., :3][m] * samples
        self.sum_alpha[sl][m] += mean_rgba[..., 3][m] * samples
        self.sum_sq[sl][m] += mean_sq[m] * samples
        self.n[sl][m] += samples
        for name, (_, key) in DATA_PASSES.items():
            if name not in self.passes or aov is None or key not in aov:
                continue
            if name in FIRST_SAMPLE:
                self.passes[name][sl][m] = aov[key][m]
            else:
                self.passes[name][sl][m] += aov[key][m] * samples
        for layer, sums in self.crypto.items():
            if aov is not None and CRYPTO_KEYS[layer] in aov:
                sums[sl][m] = aov[CRYPTO_KEYS[layer]][m]
        if self.aov_sum is not None and aov is not None and "aovs" in aov:
            self.aov_sum[sl][m] += aov["aovs"][m] * samples
        if self.catcher is not None and aov is not None and "catcher" in aov:
            self.catcher[sl][m] += aov["catcher"][m] * samples
        if self.group_sum is not None and aov is not None and "lightgroups" in aov:
            self.group_sum[sl][m] += aov["lightgroups"][m] * samples

    def tile_lightgroup(self, name, tile):
        """A light group's pass of a tile: the mean light of its emitters."""
        x, y, w, h = tile
        g = self.lightgroups.index(name)
        n = np.maximum(self.n[y:y + h, x:x + w], 1)[..., None]
        return (self.group_sum[y:y + h, x:x + w, 3 * g:3 * g + 3] / n).astype(np.float32)

    def tile_aov(self, name, tile):
        """A shader AOV of a tile: the mean of its channels over the samples."""
        x, y, w, h = tile
        start, channels = self.aovs[name]
        n = np.maximum(self.n[y:y + h, x:x + w], 1)[..., None]
        return (self.aov_sum[y:y + h, x:x + w, start:start + channels] / n).astype(np.float32)

    def tile_crypto(self, name, tile):
        """A Cryptomatte pass of a tile, (h, w, 4): ranks 2k and 2k + 1 of the
        pixel's ids by coverage, each (id, coverage over the samples)."""
        layer, pair = crypto_pass(name)
        x, y, w, h = tile
        sums = self.crypto[layer][y:y + h, x:x + w]
        # By coverage, largest first; ties (and the empty slots, all 0) keep their order, as
        # Cycles' insertion sort does.
        order = np.argsort(-sums[..., 1], axis=-1, kind="stable")
        ranked = np.take_along_axis(sums, order[..., None], axis=-2)
        n = np.maximum(self.n[y:y + h, x:x + w], 1)[..., None]
        out = np.zeros((h, w, 4), np.float32)
        for k in range(2):
            r = 2 * pair + k
            if r < ranked.shape[-2]:
                out[..., 2 * k] = ranked[..., r, 0]
                out[..., 2 * k + 1] = ranked[..., r, 1] / n[..., 0]
        return out

    def tile_rgba(self, tile):
        """Combined of a tile; in a scene with shadow catchers, as Cycles'
        film shows it there (its display pass is the catcher's matte)."""
        if self.catcher is not None:
            return self._catcher_combined(tile)
        x, y, w, h = tile
        n = np.maximum(self.n[y:y + h, x:x + w], 1)
        rgba = np.empty((h, w, 4), np.float32)
        rgba[..., :3] = self.sum[y:y + h, x:x + w] / n[..., None]
        rgba[..., 3] = np.where(self.n[y:y + h, x:x + w] > 0, self.sum_alpha[y:y + h, x:x + w] / n, 1.0)
        return rgba

    def tile_shadow_catcher(self, tile):
        """The Shadow Catcher pass (Cycles' film_calculate_shadow_catcher):
        per channel the light the catchers receive with the other objects
        (Combined less the matte) over their light alone (the split paths'),
        1 where no sample met a catcher; alpha-overed on white by Combined's
        transparency, so a pixel the catcher only partly covers fades to 1."""
        x, y, w, h = tile
        cat = self.catcher[y:y + h, x:x + w]
        n = np.maximum(self.n[y:y + h, x:x + w], 1)
        ratio = safe_divide_shadow_catcher(self.sum[y:y + h, x:x + w] - cat[..., 3:6], cat[..., 0:3])
        ratio = np.where(cat[..., 7:8] > 0.0, ratio, 1.0)
        alpha = np.clip(self.sum_alpha[y:y + h, x:x + w] / n, 0.0, 1.0)[..., None]
        return (1.0 - alpha) + alpha * ratio

    def _catcher_combined(self, tile):
        """Cycles' film_calculate_shadow_catcher_matte_with_shadow: the matte
        (the other objects, the catcher transparent), the shadow approximated
        as 1 - the catcher pass's average folded into its alpha, or, with an
        opaque film, that alpha over the world behind the catcher; with the
        Shadow Catcher pass on, the matte alone."""
        x, y, w, h = tile
        cat = self.catcher[y:y + h, x:x + w]
        n = np.maximum(self.n[y:y + h, x:x + w], 1)[..., None]
        matte = cat[..., 3:6] / n
        alpha = np.clip(1.0 - cat[..., 6:7] / n, 0.0, 1.0)
        rgba = np.empty((h, w, 4), np.float32)
        if self.catcher_mode == "pass":
            rgba[..., :3], rgba[..., 3:] = matte, alpha
            return rgba
        shadow = np.clip(self.tile_shadow_catcher(tile).mean(axis=-1, keepdims=True), 0.0, 1.0)
        alpha_matte = (1.0 - alpha) * (1.0 - shadow) + alpha
        if self.catcher_mode == "approximate_world":
            rgba[..., :3] = matte + cat[..., 8:11] / n * (1.0 - alpha_matte)
            rgba[..., 3] = 1.0
        else:
            rgba[..., :3], rgba[..., 3:] = matte, alpha_matte
        return rgba

    def tile_pass(self, name, tile):
        """A pass of a tile as Blender stores it: depth (1e10 on a miss) and
        position of the first sample, mist as 1 - the mean of 1 - mist,
        AO grey, Direct and Indirect over their Color, else the mean."""
        x, y, w, h = tile
        buf = self.passes[name][y:y + h, x:x + w]
        if name == "Depth":
            return np.where(buf > 0.0, buf, DEPTH_MISS).astype(np.float32)
        if name in FIRST_SAMPLE:
            return buf.astype(np.float32)
        if name == "Vector":
            w = buf[..., 4:5]
            return np.where(w > 0, buf[..., :4] / np.maximum(w, 1e-30), 0.0).astype(np.float32)
        if name in DIVIDE_BY:
            return safe_divide_even_color(buf, self.passes[DIVIDE_BY[name]][y:y + h, x:x + w]).astype(np.float32)
        n = np.maximum(self.n[y:y + h, x:x + w], 1)[..., None]
        mean = buf / n
        if name == "Mist":
            return (1.0 - mean).astype(np.float32)
        if name == "Ambient Occlusion":
            return np.repeat(mean, 3, axis=-1).astype(np.float32)
        return mean.astype(np.float32)

    def nbytes(self):
        """Memory of the film's sums: the measure that disabled passes cost nothing."""
        return (self.sum.nbytes + self.sum_sq.nbytes + self.sum_alpha.nbytes + self.n.nbytes
                + sum(b.nbytes for b in self.passes.values()) + sum(b.nbytes for b in self.crypto.values())
                + (self.aov_sum.nbytes if self.aov_sum is not None else 0)
                + (self.catcher.nbytes if self.catcher is not None else 0)
                + (self.group_sum.nbytes if self.group_sum is not None else 0))

    def relative_error(self):
        """Each pixel's estimated relative standard error (inf below 2 samples)."""
        n = self.n.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean_rgb = self.sum / np.maximum(n, 1)[..., None]
            lum = mean_rgb @ LUMINANCE
            var = np.maximum(self.sum_sq / np.maximum(n, 1) - lum * lum, 0.0) * n / np.maximum(n - 1, 1)
            err = np.sqrt(var / np.maximum(n, 1) / (lum * lum + EPSILON))
        return np.where(n >= 2, err, np.inf)

    def image_error(self, err=None):
        """RMS of the pixels' relative errors (relative_error(), or err if
        already computed): the image's estimated relative error."""
        err = self.relative_error() if err is None else err
        finite = np.isfinite(err)
        return float(np.sqrt(np.mean(err[finite] ** 2))) if finite.any() else float("inf")

    def mean_samples(self):
        return float(self.n.mean())
