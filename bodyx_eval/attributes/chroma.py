"""The paper's chroma: mean colour difference over the centre patch."""

from __future__ import annotations

from typing import Any

import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import LUMA, Attribute, CentreRegion, PatchGrid


@register
class Chroma(Attribute):
    """Chroma: the mean colour difference (U, V) of the centre patch, BT.601 analogue YUV (M = 2).

    U = 0.492 (B - Y), V = 0.877 (R - Y) in grey levels, computed in floating point
    (no 8-bit rounding, no +128 offset), averaged over the patch. Brightness-only
    changes (exposure) move Y, not U and V, for grey surfaces.
    """

    name = "chroma"
    columns = ("left_rgb",)
    fixed_dim = 2

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        return _uv(region.crop(frame["left_rgb"])).reshape(-1, 2).mean(axis=0)

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """U and V are linear in RGB, so the mean over a patch is U, V of its mean colour
        (integer sums per patch: no per-pixel floating point)."""
        rgb = grid.sums(frame["left_rgb"]) / (grid.size * grid.size)
        return _uv(rgb), np.zeros(grid.n, dtype=bool)


def _uv(rgb: np.ndarray) -> np.ndarray:
    """(..., 2) per pixel U = 0.492 (B - Y), V = 0.877 (R - Y), in floating point."""
    rgb = rgb.astype(np.float64)
    y = rgb @ LUMA
    return np.stack([0.492 * (rgb[..., 2] - y), 0.877 * (rgb[..., 0] - y)], axis=-1)
