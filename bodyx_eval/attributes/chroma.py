"""The paper's chroma: mean colour difference over the centre patch."""

from __future__ import annotations

from typing import Any

import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import LUMA, Attribute, CentreRegion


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
        rgb = region.crop(frame["left_rgb"]).reshape(-1, 3).astype(np.float64)
        y = rgb @ LUMA
        u = 0.492 * (rgb[:, 2] - y)
        v = 0.877 * (rgb[:, 0] - y)
        return np.array([u.mean(), v.mean()])
