"""First-Hit Shadow Rays at Automatic: how many shadow rays the first hit of
each camera path takes, chosen from a probe of the image before its first
sample.

The first hit's direct light is averaged over no reflection rays: under a
large area light it holds much of the noise (40-60% on the open scenes of
docs/benchmarks.md, noise-budget), in a closed room little of it. With k
rays there a pixel's error is V_rest + V_D / k, V_D the direct light's at
one ray, and a sample costs C_1 + (k - 1) c rays; the k that maximises
1 / (error x cost) is taken.

The probe measures both where renders are, at tens of samples, whose
Sobol' points make the error fall faster than the spread of single
samples says (a smooth light's faster than its shadows'): on a grid of
about PROBE_PIXELS of the region's pixels, PROBE_SAMPLES samples with one
first-hit ray over two sample ranges (their difference: the whole error)
and with MORE rays over the first range. That run draws every number of
the first one's but the first hit's light points, which are scrambled
apart (PROBE_START), so their difference is the direct light's error
alone. Rays are counted, not timed. The sample indices are ones no
render reaches: the choice depends on the scene and the region alone,
not on the render's samples or offset, so renders of disjoint sample
ranges choose alike and still merge exactly (tools/merge.py).
"""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .film import LUMINANCE

PROBE_PIXELS = 1024
PROBE_SAMPLES = 16
# Sample indices no render reaches, the last the core takes (sample_start
# + count < 2^31). Three first-hit rays of these samples are sub-paths
# 3 x index + i, past 2^32: a scramble of their own (rng.h,
# sobol_block_hash), independent of the one-ray runs' light points.
PROBE_START = (1 << 31) - 1 - 2 * PROBE_SAMPLES
MORE = 3  # the first-hit rays of the third run
MAX_RAYS = 16
REL_EPS = 0.01  # relMSE's (tools/compare.py)


def probe_cost(pixels):
    """Samples the probe renders."""
    return 3 * min(pixels, PROBE_PIXELS) * PROBE_SAMPLES


def worth_probing(pixels, samples, time_limit):
    """Whether a render is large enough for the probe to cost little of it
    (at most 1/32 of its samples; a time limit of its own, of a second or
    more, is tens of times the probe's)."""
    return time_limit > 0 or pixels * samples >= 32 * probe_cost(pixels)


def probe_rows(region):
    """The probed pixels of region (x, y, w, h): for each probed row, its y
    and the x offsets of its pixels."""
    x, y, w, h = region
    step = max(1, round(math.sqrt(w * h / PROBE_PIXELS)))
    xs = np.arange(step // 2, w, step)
    return [(y + j, xs) for j in range(step // 2, h, step)]


def measure(core_scene, region, threads=1):
    """Renders the probe: (V_T, V_D, rays a sample with one first-hit ray,
    rays each further one adds), the errors relative (relMSE x spp), or
    None if it was cancelled or found no pixel."""
    one, more = core_scene.with_first_shadow_rays(1), core_scene.with_first_shadow_rays(MORE)
    x0, w = region[0], region[2]
    n = PROBE_SAMPLES

    def row(y, xs):
        """The row's three renders' luminances and rays, None if cancelled."""
        out = np.empty((1, w, 4), np.float32)
        mask = np.zeros((1, w), np.uint8)
        mask[0, xs] = 1
        lum, rays = [], []
        for scene, start in ((one, PROBE_START), (one, PROBE_START + n), (more, PROBE_START)):
            info = scene.render_tile(x0, y, w, 1, start, n, out, None, mask)
            if not info["completed"]:
                return None
            lum.append(out[0, xs, :3].astype(np.float64) @ LUMINANCE)
            rays.append(info["rays"])
        return lum, rays

    with ThreadPoolExecutor(max_workers=max(1, threads), thread_name_prefix="kajiya-probe") as pool:
        rows = list(pool.map(lambda r: row(*r), probe_rows(region)))
    v_t = v_d = 0.0
    rays = [0, 0]
    pixels = 0
    for r in rows:
        if r is None:
            return None
        (a, b, c), (ra, _, rc) = r
        rays[0] += ra
        rays[1] += rc
        den = ((a + b) / 2) ** 2 + REL_EPS
        ok = np.isfinite(a) & np.isfinite(b) & np.isfinite(c)
        v_t += float(((a - b) ** 2 / 2 / den)[ok].sum())
        # a - c: the direct light's error at one ray plus, independent of
        # it, at MORE, 1 + 1/MORE times one's.
        v_d += float(((a - c) ** 2 / (1 + 1 / MORE) / den)[ok].sum())
        pixels += len(a)
    if pixels == 0:
        return None
    r1, r3 = (r / (pixels * n) for r in rays)
    return v_t * n / pixels, v_d * n / pixels, r1, (r3 - r1) / (MORE - 1)


def choose(v_t, v_d, rays_one, rays_more, shadow_rays):
    """The first-hit count of the most efficient render, at least
    shadow_rays (and 1)."""
    low = max(1, shadow_rays)
    if not (v_d > 0.0 and rays_more > 0.0):
        return low
    v_rest = max(v_t - v_d, 0.0)
    return max(range(low, max(low, MAX_RAYS) + 1),
               key=lambda k: 1.0 / ((v_rest + v_d / k) * (rays_one + (k - 1) * rays_more)))


def first_hit_shadow_rays(core_scene, region, settings, samples, threads=1):
    """The render's first-hit shadow rays: the setting's, or at Automatic
    (0) the probe's choice; Shadow Rays where the probe would cost too much
    of the render, and 0 where Shadow Rays is 0 (BSDF sampling only)."""
    n = settings.shadow_rays
    if settings.first_hit_shadow_rays > 0:
        return settings.first_hit_shadow_rays
    if n == 0 or not worth_probing(region[2] * region[3], samples, settings.time_limit):
        return n
    m = measure(core_scene, region, threads)
    return n if m is None else choose(*m, n)
