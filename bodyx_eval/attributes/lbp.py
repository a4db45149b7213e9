"""Beyond the paper: local binary patterns, a texture descriptor immune to exposure."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, frame_grey, grey

# The 8 neighbours at radius 1, in circular order (dy, dx).
_NEIGHBOURS = ((0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1))


def _riu2_table() -> np.ndarray:
    """Ojala et al.'s rotation-invariant uniform mapping for P = 8: code -> 0..9.

    A pattern with at most two 0/1 transitions around the circle is 'uniform' and is
    labelled by its number of ones (0..8); all others share label 9.
    """
    table = np.empty(256, dtype=np.int64)
    for code in range(256):
        bits = [(code >> i) & 1 for i in range(8)]
        transitions = sum(bits[i] != bits[(i + 1) % 8] for i in range(8))
        table[code] = sum(bits) if transitions <= 2 else 9
    return table


_RIU2 = _riu2_table()


@register
class LocalBinaryPatterns(Attribute):
    """Local binary patterns: the normalized histogram of rotation-invariant uniform LBP codes (P=8, R=1) of the patch (M = 10).

    Each pixel compares its 8 neighbours to itself (neighbour >= centre + threshold);
    the codes are mapped to the 10 rotation-invariant uniform labels of Ojala, Pietikainen
    and Maenpaa (2002) and histogrammed over the patch. LBP is invariant to any
    monotonic grey-level change, so exposure changes between episodes do not move it;
    `threshold` (grey levels, default 0 = the classic operator) makes flat, noisy
    surfaces read as flat rather than as random codes.
    """

    name = "lbp"
    columns = ("left_rgb",)
    fixed_dim = 10

    def __init__(self, threshold: float = 0.0) -> None:
        super().__init__()
        if threshold < 0:
            raise ValueError(f"threshold must be >= 0 grey levels, got {threshold}")
        self.threshold = threshold

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        code = self._codes(grey(region.crop(frame["left_rgb"], pad=1)))
        return np.bincount(_RIU2[code].ravel(), minlength=10).astype(np.float64) / code.size

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """Every pixel's label from the whole image (reflected at the image border, where
        `measure` has no room for its 1 px margin), histogrammed per patch."""
        g = cv2.copyMakeBorder(frame_grey(frame), 1, 1, 1, 1, cv2.BORDER_REFLECT_101)
        labels = grid.windows(_RIU2[self._codes(g)]).reshape(grid.n, -1)
        offset = (np.arange(grid.n) * 10)[:, None]
        counts = np.bincount((labels + offset).ravel(), minlength=grid.n * 10).reshape(grid.n, 10)
        return counts / labels.shape[1], np.zeros(grid.n, dtype=bool)

    def _codes(self, g: np.ndarray) -> np.ndarray:
        """(h - 2, w - 2) LBP codes of the interior of a grey image with a 1 px margin."""
        h, w = g.shape[0] - 2, g.shape[1] - 2
        centre = g[1:-1, 1:-1] + self.threshold
        code = np.zeros((h, w), dtype=np.int64)
        for bit, (dy, dx) in enumerate(_NEIGHBOURS):
            code |= (g[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] >= centre).astype(np.int64) << bit
        return code
