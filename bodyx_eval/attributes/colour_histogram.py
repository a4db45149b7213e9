"""Beyond the paper: the colour distribution of the centre patch."""

from __future__ import annotations

from typing import Any

import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid


@register
class ColourHistogram(Attribute):
    """Colour histogram: soft-binned R, G and B histograms of the centre patch, each summing to 1 (M = 3 * bins).

    Unlike the luminance pattern it ignores where in the patch a colour is, so it is
    invariant to small gaze shifts on a texture whose colours repeat at that scale (a
    fine texture), while it still changes when the world behind the patch changes.
    Each value is split linearly between its two nearest bin centres (bins spaced
    256 / bins apart), so the vector changes continuously with the image instead of
    jumping when noise pushes a pixel across a bin edge.
    """

    name = "colour_histogram"
    columns = ("left_rgb",)

    def __init__(self, bins: int = 8) -> None:
        super().__init__()
        if bins < 2:
            raise ValueError(f"bins must be >= 2, got {bins}")
        self.bins = bins

    def output_dim(self, region: CentreRegion) -> int:
        return 3 * self.bins

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        rgb = region.crop(frame["left_rgb"]).reshape(-1, 3).astype(np.float64)
        lo, hi, w_hi = self._split(rgb)
        out = np.zeros((3, self.bins))
        for c in range(3):
            np.add.at(out[c], lo[:, c], 1.0 - w_hi[:, c])
            np.add.at(out[c], hi[:, c], w_hi[:, c])
        return (out / len(rgb)).ravel()

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """Every patch's histograms at once: one weighted bincount over (patch, channel, bin)."""
        rgb = grid.windows(frame["left_rgb"]).reshape(grid.n, -1, 3).astype(np.float64)
        lo, hi, w_hi = self._split(rgb)
        base = (np.arange(grid.n)[:, None, None] * 3 + np.arange(3)[None, None, :]) * self.bins
        size = grid.n * 3 * self.bins
        out = (np.bincount((base + lo).ravel(), (1.0 - w_hi).ravel(), minlength=size)
               + np.bincount((base + hi).ravel(), w_hi.ravel(), minlength=size))
        return out.reshape(grid.n, -1) / rgb.shape[1], np.zeros(grid.n, dtype=bool)

    def _split(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each value's lower and upper bin and the upper one's weight."""
        # Position in bin-centre units: centre of bin b is (b + 0.5) * 256 / bins.
        pos = np.clip(rgb * (self.bins / 256.0) - 0.5, 0.0, self.bins - 1.0)
        lo = np.floor(pos).astype(np.int64)
        return lo, np.minimum(lo + 1, self.bins - 1), pos - lo
