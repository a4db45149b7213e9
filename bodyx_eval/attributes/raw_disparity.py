"""Beyond the paper: disparity from real, unfiltered matchers (OpenCV StereoBM and StereoSGBM),
which return a disparity wherever they are asked instead of a failure flag."""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import CentreRegion, PatchGrid
from bodyx_eval.attributes.disparity import Disparity, _to_u8, sgbm


class RawDisparity(Disparity):
    """Disparity from an unfiltered OpenCV matcher: the median of its raw output over the patch, px (M = 1).

    Why: the paper's 2004 matcher was an area-correlation matcher, which returns the
    minimum of its cost wherever it is asked, textured or not. The `disparity` attribute
    instead reports a *failed match* on an untextured patch and leaves what a failure
    contributes to a failure policy (`zero`, `exclude`, `random`: a modelling stand-in
    for what such a matcher would have returned). These attributes measure what a real
    matcher returns there instead: no uniqueness, left-right or speckle filtering and no
    texture test, so a visit never fails and no failure policy applies to them
    (`can_fail` is False, `failure_range()` is None). On an untextured surface the value
    is whatever the cost minimum gives on that visit's sensor noise, and how much it
    spreads over a cell's visits is the matcher's own, measured, contribution to the
    observing variance.

    The value is the median of OpenCV's raw output (int16 / 16 -> px) over ALL the patch
    pixels. OpenCV may still return its invalid code (minDisparity - 1) * 16 = -16, i.e.
    -1 px, at a pixel; such a raw value is part of the median like any other (it is what
    the matcher returned). With the settings here neither matcher has a rule left that
    produces it inside the region of interest's interior, where the patch is (checked on
    synthetic untextured blocks and rendered frames: no patch pixel was invalid); it
    remains in the left band `grid_support` excludes. `patch_disparity` and
    `disparity_image` still return OpenCV's own validity (raw >= 0) as their mask, for
    inspection only: the value ignores it.

    The region of interest, the disparity range (`num_disparities`, by default f * B /
    `min_depth` from the manifest's K and baseline, capped to fit the image), the margin
    and the dense pass (`measure_grid`: one whole-image match per frame, each patch's
    median, NaN outside `grid_support` and never a failure) are the `disparity`
    attribute's.
    """

    can_fail = False
    fixed_dim = 1
    _raw_matcher: ClassVar[str]

    def __init__(self, num_disparities: int | None = None, min_depth: float = 0.2, block_size: int = 5) -> None:
        super().__init__(matcher=self._raw_matcher, num_disparities=num_disparities, min_depth=min_depth,
                         block_size=block_size)
        # Disparity's filtering parameters mean nothing here: gone, so no inherited code
        # path can use them unnoticed.
        del self.uniqueness_ratio, self.texture_threshold, self.min_valid_fraction

    def _match(self, gl: np.ndarray, gr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(disparity px, OpenCV's validity raw >= 0) per pixel: the raw output, no texture test."""
        raw = self._matcher(int(self.num_disparities)).compute(_to_u8(gl), _to_u8(gr))
        return raw.astype(np.float64) / 16.0, raw >= 0

    def _patch_values(self, disparity: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((n,) median over every pixel, invalid codes included; (n,) never failed)."""
        values = np.median(disparity.reshape(len(disparity), -1), axis=1)
        return values, np.zeros(len(values), dtype=bool)

    def evaluate(self, frame: dict[str, Any], region: CentreRegion) -> tuple[np.ndarray, bool]:
        value, _ = super().evaluate(frame, region)
        return value, False

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        """The median of the raw disparity over the patch, px; never NaN."""
        return self.evaluate(frame, region)[0]

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """Each patch's median of one whole-image raw match per frame (kept on the frame
        for other attributes of the same matcher and parameters); NaN outside
        `grid_support`, and no patch ever fails."""
        values, _ = super().measure_grid(frame, grid)
        return values, np.zeros(grid.n, dtype=bool)

    def failure_range(self) -> None:
        """None: a raw matcher never fails, so no failure policy applies."""
        return None


@register
class RawBMDisparity(RawDisparity):
    """Disparity, unfiltered OpenCV StereoBM (SAD block matching): median of the raw output over the patch, px (M = 1).

    `cv2.StereoBM` with uniqueness ratio 0, texture threshold 0 and no speckle filter
    (window 0, range 0), its default prefilter (x-Sobel, cap 31) and no left-right check
    (disp12MaxDiff -1, its default): the SAD minimum over [0, num_disparities) at every
    pixel, sub-pixel interpolated. `block_size` is odd and >= 5 (StereoBM's minimum).
    See RawDisparity for why it exists and how the value is taken.
    """

    name = "disparity_bm"
    _raw_matcher = "bm"
    _match_rule = "disparity_bm"

    def __init__(self, num_disparities: int | None = None, min_depth: float = 0.2, block_size: int = 5) -> None:
        if block_size < 5 or block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and >= 5 (StereoBM), got {block_size}")
        super().__init__(num_disparities=num_disparities, min_depth=min_depth, block_size=block_size)

    def _matcher(self, num_disparities: int) -> Any:
        if self._stereo is None or self._stereo_range != num_disparities:
            stereo = cv2.StereoBM.create(numDisparities=num_disparities, blockSize=self.block_size)
            stereo.setUniquenessRatio(0)
            stereo.setTextureThreshold(0)
            stereo.setSpeckleWindowSize(0)
            stereo.setSpeckleRange(0)
            stereo.setDisp12MaxDiff(-1)
            self._stereo, self._stereo_range = stereo, num_disparities
        return self._stereo


@register
class RawSGBMDisparity(RawDisparity):
    """Disparity, unfiltered OpenCV StereoSGBM: median of the raw output over the patch, px (M = 1).

    The `disparity` attribute's SGBM (P1 = 8 b², P2 = 32 b², preFilterCap 63, single-pass
    5-direction mode, b = `block_size`) with every filter that can be turned off off:
    uniqueness ratio 0, no speckle filter (window 0, range 0), no texture test, and no
    left-right check. OpenCV cannot disable that check with disp12MaxDiff = -1, the
    documented "disabled" value: its SGBM replaces any disp12MaxDiff <= 0 by 1 (so -1
    is the filtered attribute's check, which invalidates pixels of an untextured
    interior). The check is disabled here by a tolerance of `num_disparities`, more than
    any two disparities of the range can differ by. What OpenCV's SGBM does not let a
    caller turn off is the 3x3 median filter it applies to every output; that is part
    of what this matcher returns. Its smoothness term carries the disparity of a
    surface's textured edges into its untextured interior as far as the penalties P1, P2
    outweigh the noise's cost differences: across a small uniform region, not a large
    one (tests/test_raw_matchers.py). See RawDisparity for why it exists and how the
    value is taken.
    """

    name = "disparity_sgbm"
    _raw_matcher = "sgbm"
    _match_rule = "disparity_sgbm"

    def _matcher(self, num_disparities: int) -> Any:
        if self._stereo is None or self._stereo_range != num_disparities:
            # a left-right tolerance of the whole range is never exceeded: no check (-1 would mean 1)
            self._stereo = sgbm(num_disparities, self.block_size, disp12_max_diff=num_disparities,
                                uniqueness_ratio=0)
            self._stereo_range = num_disparities
        return self._stereo
