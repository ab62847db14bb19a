"""The film: per-pixel running sums of the samples a render has taken, so
that passes of samples can be added (progressive, adaptive and time-limited
rendering), and the noise estimated from the samples themselves.

The variance of a pixel's mean is the running variance of its sample
luminances over n; the relative error of a pixel is its standard error over
sqrt(mean^2 + EPSILON), the relMSE convention (verification.md, 4), which
keeps black pixels from dividing by zero.
"""

import numpy as np

# relMSE's epsilon on a squared radiance: errors on pixels darker than
# ~0.01 are measured as absolute.
EPSILON = 1e-4


class Film:
    def __init__(self, width, height):
        self.sum = np.zeros((height, width, 3), np.float64)
        self.sum_sq = np.zeros((height, width), np.float64)
        self.n = np.zeros((height, width), np.int64)

    def add(self, tile, samples, mean_rgba, mean_sq, active=None):
        """Adds a tile's pass: `samples` samples per active pixel, their mean
        colour and mean squared luminance."""
        x, y, w, h = tile
        sl = (slice(y, y + h), slice(x, x + w))
        # Only active pixels: the core leaves the others' buffers untouched
        # (uninitialised), and 0 x NaN would still poison the sums.
        m = np.ones((h, w), bool) if active is None else active.astype(bool)
        self.sum[sl][m] += mean_rgba[..., :3][m] * samples
        self.sum_sq[sl][m] += mean_sq[m] * samples
        self.n[sl][m] += samples

    def tile_rgba(self, tile):
        x, y, w, h = tile
        n = np.maximum(self.n[y:y + h, x:x + w], 1)[..., None]
        rgba = np.ones((h, w, 4), np.float32)
        rgba[..., :3] = self.sum[y:y + h, x:x + w] / n
        return rgba

    def relative_error(self):
        """Each pixel's estimated relative standard error (inf below 2 samples)."""
        n = self.n.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            mean_rgb = self.sum / np.maximum(n, 1)[..., None]
            lum = mean_rgb @ np.array([0.2126, 0.7152, 0.0722])
            var = np.maximum(self.sum_sq / np.maximum(n, 1) - lum * lum, 0.0) * n / np.maximum(n - 1, 1)
            err = np.sqrt(var / np.maximum(n, 1) / (lum * lum + EPSILON))
        return np.where(n >= 2, err, np.inf)

    def image_error(self):
        """RMS of the pixels' relative errors: the image's estimated relative error."""
        err = self.relative_error()
        finite = np.isfinite(err)
        return float(np.sqrt(np.mean(err[finite] ** 2))) if finite.any() else float("inf")

    def mean_samples(self):
        return float(self.n.mean())
