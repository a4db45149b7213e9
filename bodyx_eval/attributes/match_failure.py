"""Beyond the paper: whether stereo matching of the centre patch failed, as its own cue."""

from __future__ import annotations

from typing import Any

import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import CentreRegion, PatchGrid
from bodyx_eval.attributes.disparity import Disparity


@register
class MatchFailure(Disparity):
    """Match failure: 1.0 when stereo matching of the centre patch failed on this visit, else 0.0 (M = 1).

    The failure rule is exactly the `disparity` attribute's (this is a Disparity with the
    same constructor parameters, measuring its failure instead of its value; see its
    docstring): fewer than `min_valid_fraction` of the patch pixels have a valid,
    textured match. This attribute never fails itself. Its observing variance over a
    cell's visits is the Bernoulli variance f (1 - f) of the cell's failure share f: 0
    for a surface on which matching always or never fails, at most 1/4 for one on which
    it fails on half the visits.

    Why it exists: the paper explains why disparity misses the coarse texture (C1) by
    matching failures adding variance -- matching fails on the texture's uniform blocks
    on some visits and not on others. The disparity attribute mixes that cue with the
    spread of the disparity values themselves (and its variance depends on the failure
    policy); this attribute isolates the failure cue from the disparity values.
    """

    name = "match_failure"
    can_fail = False
    fixed_dim = 1

    def evaluate(self, frame: dict[str, Any], region: CentreRegion) -> tuple[np.ndarray, bool]:
        _, failed = super().evaluate(frame, region)
        return np.array([1.0 if failed else 0.0]), False

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        return self.evaluate(frame, region)[0]

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """Disparity's per-patch failures (one whole-image match, shared with a `disparity`
        attribute of the same parameters); NaN outside its support."""
        _, failed = super().measure_grid(frame, grid)
        values = np.where(self.grid_support(grid), failed.astype(np.float64), np.nan)
        return values[:, None], np.zeros(grid.n, dtype=bool)

    def failure_range(self) -> None:
        """None: a match failure is this attribute's value, not a failure to measure."""
        return None
