"""The paper's luminance pattern: the grey values of the centre patch."""

from __future__ import annotations

from typing import Any

import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, frame_grey, grey


@register
class Luminance(Attribute):
    """Luminance pattern: the BT.601 grey value of every pixel of the centre patch (M = w*h, 64 for 8x8).

    Its observing variance is the mean squared distance of the pattern to its mean over
    the visits, i.e. the sum of the per-pixel variances. A pattern changes with the
    slightest shift of the gaze on a fine texture (the paper's explanation of C2).
    """

    name = "luminance"
    columns = ("left_rgb",)

    def output_dim(self, region: CentreRegion) -> int:
        return region.width * region.height

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        return grey(region.crop(frame["left_rgb"])).ravel()

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        values = grid.windows(frame_grey(frame)).reshape(grid.n, -1)
        return values, np.zeros(grid.n, dtype=bool)
