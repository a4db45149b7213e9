"""Beyond the paper: how much texture the centre patch shows."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, frame_grey, grey


@register
class GradientEnergy(Attribute):
    """Gradient energy: the RMS grey-level gradient magnitude over the centre patch, grey levels / px (M = 1).

    A scalar measure of texture strength: Sobel 3x3 gradients divided by 8 (so a ramp of
    one grey level per pixel gives 1), root of the mean of gx^2 + gy^2 over the patch.
    It depends on how much texture is seen, not on where the texture lies, so a surface
    with a statistically uniform texture keeps it under small gaze shifts.
    """

    name = "gradient_energy"
    columns = ("left_rgb",)

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        g = grey(region.crop(frame["left_rgb"], pad=1))
        gx = cv2.Sobel(g, cv2.CV_64F, 1, 0, ksize=3)[1:-1, 1:-1] / 8.0
        gy = cv2.Sobel(g, cv2.CV_64F, 0, 1, ksize=3)[1:-1, 1:-1] / 8.0
        return np.array([np.sqrt(np.mean(gx * gx + gy * gy))])

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """The same Sobel over the whole image (reflected at the image border, where
        `measure` has no room for its 1 px margin), gx^2 + gy^2 summed per patch."""
        g = frame_grey(frame)
        gx = cv2.Sobel(g, cv2.CV_64F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(g, cv2.CV_64F, 0, 1, ksize=3) / 8.0
        energy = grid.windows(gx * gx + gy * gy).sum(axis=(1, 2)) / (grid.size * grid.size)
        return np.sqrt(energy)[:, None], np.zeros(grid.n, dtype=bool)
