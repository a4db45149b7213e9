"""The paper's disparity: stereo matching of the rectified pair at the centre region."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, frame_grey, grey
from bodyx_eval.errors import BodyxError

MATCHERS = ("sgbm", "bm", "sgbm-half", "bm-half")


@register
class Disparity(Attribute):
    """Disparity: OpenCV block matching (SGBM or BM) of the left/right pair, median over the centre patch, px (M = 1).

    Computed from the images only, never from the simulator's depth. The matcher runs on
    a region of interest around the centre patch, extended to the left by the disparity
    range (OpenCV leaves the leftmost `num_disparities` columns of its input invalid).

    A pixel's match is valid when OpenCV returns one (SGBM: uniqueness ratio and
    left-right consistency `disp12MaxDiff`; BM: uniqueness ratio) AND the pixel's
    matching window has texture: mean |dI/dx| (central difference, grey levels) over the
    block >= `texture_threshold`. The texture test is BM's `textureThreshold` idea
    applied to both matchers in one unit, so an untextured surface (a uniform block of
    the coarse texture, a plain robot part, a blank wall) FAILS instead of receiving a
    disparity hallucinated by SGBM's smoothness term. The default 2.0 is about twice
    the mean |dI/dx| that sensor noise of sigma = 2 grey levels produces on its own.

    A visit is a **failed match** when fewer than `min_valid_fraction` of the patch
    pixels have a valid match (a median of a minority is not robust). Failures are
    reported, not filled in: on a failed match `evaluate` returns ([nan], True) (and
    `measure` / calling the attribute return [nan]); this attribute only says whether
    the match failed. What a failed visit means for the observing variance -- the
    failure policy `zero`, `exclude` or `random` -- is chosen at evaluation time (see
    bodyx_eval.variance): the caller skips failed visits in the variance, counts them
    (so every cell reports its failed-match share) and applies the policy afterwards.
    `failure_range()` gives the range a naive matcher's output spans, [0,
    num_disparities] px, for the `random` policy. Why failures matter at all: the paper
    explains why the coarse texture is missed by disparity (C1) by matching that fails
    on some visits and not on others; the `match_failure` attribute isolates that cue.

    `num_disparities` (a multiple of 16) defaults to the range needed for depths down to
    `min_depth` metres, f * B / min_depth from the manifest's K and baseline, capped so
    the region of interest fits the image.

    `matcher` `sgbm-half` / `bm-half` match at half resolution: both images averaged
    over 2x2 pixel blocks, matched over num_disparities / 2 (so num_disparities is then a
    multiple of 32) with the same `block_size` (a window of twice the side in full-
    resolution pixels), and the half-resolution disparity doubled and repeated over each
    block. The texture test stays at full resolution, over the matching window's full-
    resolution extent. Why: the match costs in proportion to pixels x disparities, so
    a half-resolution match costs about 1/8 of the full one; what it loses is
    disparity detail finer than 2 px, such as a thin part's outline (its accuracy cost
    in the dense pass: docs/METHOD.md, "The dense body image").
    """

    name = "disparity"
    columns = ("left_rgb", "right_rgb")
    can_fail = True
    # Which `_match` rule makes the frame's whole-image match (`disparity_image`'s memo
    # key, with the parameters): match_failure inherits it and shares disparity's match;
    # a subclass with its own `_match` sets its own.
    _match_rule: ClassVar[str] = "disparity"

    def __init__(
        self,
        matcher: str = "sgbm",
        num_disparities: int | None = None,
        min_depth: float = 0.2,
        block_size: int = 5,
        uniqueness_ratio: int = 10,
        texture_threshold: float = 2.0,
        min_valid_fraction: float = 0.5,
    ) -> None:
        super().__init__()
        if matcher not in MATCHERS:
            raise ValueError(f"matcher must be one of {', '.join(MATCHERS)}, got {matcher!r}")
        scale = 2 if matcher.endswith("-half") else 1
        if num_disparities is not None and (num_disparities < 16 * scale or num_disparities % (16 * scale)):
            raise ValueError(f"num_disparities must be a positive multiple of {16 * scale} (matcher {matcher}), "
                             f"got {num_disparities}")
        if block_size < 3 or block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and >= 3, got {block_size}")
        if not 0.0 < min_valid_fraction <= 1.0:
            raise ValueError(f"min_valid_fraction must be in (0, 1], got {min_valid_fraction}")
        if min_depth <= 0:
            raise ValueError(f"min_depth must be > 0 m, got {min_depth}")
        self.matcher = matcher
        self.num_disparities = num_disparities
        self.min_depth = min_depth
        self.block_size = block_size
        self.uniqueness_ratio = uniqueness_ratio
        self.texture_threshold = texture_threshold
        self.min_valid_fraction = min_valid_fraction
        self._stereo: Any = None
        self._stereo_range: int | None = None

    @property
    def scale(self) -> int:
        """The image side over the matched image's side: 1 at full resolution, 2 at half."""
        return 2 if self.matcher.endswith("-half") else 1

    def prepare(self, cameras: dict[str, Any], region: CentreRegion) -> None:
        super().prepare(cameras, region)
        if self.num_disparities is None:
            fx = float(np.asarray(cameras["K"], dtype=np.float64).reshape(3, 3)[0, 0])
            needed = fx * float(cameras["baseline"]) / self.min_depth
            step = 16 * self.scale   # the matched image's range is a multiple of 16
            room = region.x0 - self._pad - self.scale + 1  # columns available left of the patch
            fits = step * (room // step)
            if fits < step:
                raise BodyxError(
                    f"disparity: a {int(cameras['width'])} px wide image leaves no room for a {step} px disparity "
                    f"range left of the centre region"
                )
            self.num_disparities = int(min(step * math.ceil(needed / step), fits))

    @property
    def _pad(self) -> int:
        # Margin around the region of interest: the matching window plus SGBM's
        # aggregation context, so the patch pixels are not at the ROI border (in
        # full-resolution pixels: a half-resolution window spans twice the side).
        return self.block_size * self.scale

    def _matcher(self, num_disparities: int) -> Any:
        if self._stereo is None or self._stereo_range != num_disparities:
            bs = self.block_size
            if self.matcher.startswith("sgbm"):
                self._stereo = sgbm(num_disparities, bs, disp12_max_diff=1, uniqueness_ratio=self.uniqueness_ratio)
            else:
                self._stereo = cv2.StereoBM.create(numDisparities=num_disparities, blockSize=bs)
                self._stereo.setUniquenessRatio(self.uniqueness_ratio)
                self._stereo.setTextureThreshold(0)  # the texture test below applies to both matchers
                self._stereo.setSpeckleWindowSize(0)
            self._stereo_range = num_disparities
        return self._stereo

    def patch_disparity(self, frame: dict[str, Any], region: CentreRegion) -> tuple[np.ndarray, np.ndarray]:
        """(disparity px, valid mask) for every pixel of the centre patch."""
        if self.num_disparities is None:
            raise RuntimeError("disparity: call prepare(cameras, region) first or pass num_disparities")
        nd, pad, scale = self.num_disparities, self._pad, self.scale
        left, right = frame["left_rgb"], frame["right_rgb"]
        x0, x1 = region.x0 - nd - pad, region.x0 + region.width + pad
        y0, y1 = region.y0 - pad, region.y0 + region.height + pad
        # at half resolution the ROI starts on even pixels, as the whole image's 2x2 blocks do
        x0, y0 = x0 - x0 % scale, y0 - y0 % scale
        x1, y1 = x1 + (x0 - x1) % scale, y1 + (y0 - y1) % scale
        if x0 < 0 or y0 < 0 or x1 > left.shape[1] or y1 > left.shape[0]:
            raise BodyxError(
                f"disparity: the region of interest ({nd} px range + {pad} px margin) does not fit a "
                f"{left.shape[1]}x{left.shape[0]} image; lower num_disparities or min_depth"
            )
        disparity, valid = self._match(grey(left[y0:y1, x0:x1]), grey(right[y0:y1, x0:x1]))
        rows = slice(region.y0 - y0, region.y0 - y0 + region.height)
        cols = slice(region.x0 - x0, region.x0 - x0 + region.width)
        return disparity[rows, cols], valid[rows, cols]

    def _match(self, gl: np.ndarray, gr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(disparity px, valid) per pixel of a rectified grey pair: OpenCV's match where it
        returns one AND the matching window has texture (see the class docstring)."""
        if self.scale == 1:
            raw = self._matcher(int(self.num_disparities)).compute(_to_u8(gl), _to_u8(gr))
            disparity = raw.astype(np.float64) / 16.0
        else:
            raw = self._matcher(int(self.num_disparities) // 2).compute(_to_u8(_half(gl)), _to_u8(_half(gr)))
            raw = _double(raw, gl.shape)
            disparity = raw.astype(np.float64) / 8.0   # / 16 fixed point, x 2 half-resolution px
        # Texture: mean |central difference| over the matching window.
        dx = np.zeros_like(gl)
        dx[:, 1:-1] = 0.5 * np.abs(gl[:, 2:] - gl[:, :-2])
        side = self.block_size * self.scale
        texture = cv2.blur(dx, (side, side), borderType=cv2.BORDER_REPLICATE)
        return disparity, (raw >= 0) & (texture >= self.texture_threshold)

    def _patch_values(self, disparity: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((n,) median over the valid pixels, (n,) failed) from (n, h, w) patches."""
        valid = valid.reshape(len(valid), -1)
        n_valid = valid.sum(axis=1)
        failed = n_valid < self.min_valid_fraction * valid.shape[1]
        # The median of the valid pixels: invalid ones sort last as +inf (np.nanmedian is
        # ~10x slower on many short rows).
        ordered = np.sort(np.where(valid, disparity.reshape(len(valid), -1), np.inf), axis=1)
        lo = np.take_along_axis(ordered, np.maximum(n_valid - 1, 0)[:, None] // 2, axis=1)[:, 0]
        hi = np.take_along_axis(ordered, (n_valid // 2)[:, None], axis=1)[:, 0]
        with np.errstate(invalid="ignore"):
            return np.where(failed, np.nan, 0.5 * (lo + hi)), failed

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """One match of the whole image per frame (not one per patch), then each patch's
        median as in `evaluate`. The whole-image match aggregates SGBM's smoothness over
        more context than the centre region of interest, so the centre patch's value can
        differ slightly from `evaluate`'s. Patches outside `grid_support` (the matcher's
        invalid left band) get NaN and are not failures. The match is kept on the frame
        for the frame's other stereo attributes with the same parameters (match_failure)."""
        disparity, valid = self.disparity_image(frame)
        support = self.grid_support(grid)
        values, failed = np.full(grid.n, np.nan), np.zeros(grid.n, dtype=bool)
        values[support], failed[support] = self._patch_values(grid.windows(disparity)[support],
                                                              grid.windows(valid)[support])
        return values[:, None], failed

    def disparity_image(self, frame: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) disparity px and valid mask of the whole left image, one match per frame
        (kept on the frame for its other stereo attributes with the same parameters).
        Columns left of `num_disparities` + half a window are never valid."""
        if self.num_disparities is None:
            raise RuntimeError("disparity: call prepare(cameras, region) first or pass num_disparities")
        memo = frame.setdefault("_stereo_matches", {})
        # Keyed by the matching rule AND its parameters: equal parameters of two rules
        # (disparity and the raw matchers, raw_disparity.py) must not share a match.
        key = (self._match_rule, tuple(sorted(self.params.items())))
        if key not in memo:
            memo[key] = self._match(frame_grey(frame, "left_rgb"), frame_grey(frame, "right_rgb"))
        return memo[key]

    def grid_support(self, grid: PatchGrid) -> np.ndarray:
        """Patches wholly right of the band OpenCV leaves invalid: the leftmost
        num_disparities columns plus half a matching window."""
        if self.num_disparities is None:
            raise RuntimeError("disparity: call prepare(cameras, region) first or pass num_disparities")
        band = self.num_disparities + self.scale * (self.block_size // 2)
        rows, cols = grid.shape
        return np.tile(grid.x0s >= band, rows)

    def evaluate(self, frame: dict[str, Any], region: CentreRegion) -> tuple[np.ndarray, bool]:
        disparity, valid = self.patch_disparity(frame, region)
        value, failed = self._patch_values(disparity[None], valid[None])
        return value, bool(failed[0])

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        """The median disparity over the valid pixels, px; [nan] on a failed match."""
        return self.evaluate(frame, region)[0]

    def failure_range(self) -> tuple[float, float]:
        """(0, num_disparities) px: the range of the matcher's search, which a naive
        measurement (e.g. the median of invalid matches) falls in on a failure."""
        if self.num_disparities is None:
            raise RuntimeError("disparity: call prepare(cameras, region) first or pass num_disparities")
        return 0.0, float(self.num_disparities)


def sgbm(num_disparities: int, block_size: int, disp12_max_diff: int, uniqueness_ratio: int) -> Any:
    """OpenCV's SGBM as every disparity attribute here builds it (smoothness penalties
    P1 = 8 b², P2 = 32 b², no speckle filter); the callers differ in the left-right
    tolerance and the uniqueness ratio only."""
    return cv2.StereoSGBM.create(
        minDisparity=0, numDisparities=num_disparities, blockSize=block_size,
        P1=8 * block_size * block_size, P2=32 * block_size * block_size, disp12MaxDiff=disp12_max_diff,
        preFilterCap=63, uniquenessRatio=uniqueness_ratio, speckleWindowSize=0, speckleRange=0,
        mode=cv2.StereoSGBM_MODE_SGBM)


def _half(g: np.ndarray) -> np.ndarray:
    """The mean of every 2x2 block of an image (an odd last row or column left out)."""
    h, w = g.shape[0] // 2 * 2, g.shape[1] // 2 * 2
    return 0.25 * (g[0:h:2, 0:w:2] + g[1:h:2, 0:w:2] + g[0:h:2, 1:w:2] + g[1:h:2, 1:w:2])


def _double(raw: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A half-resolution image repeated over 2x2 blocks, to `shape` (an odd last row or
    column copies its neighbour)."""
    full = np.repeat(np.repeat(raw, 2, axis=0), 2, axis=1)
    return np.pad(full, ((0, shape[0] - full.shape[0]), (0, shape[1] - full.shape[1])), mode="edge")


def _to_u8(g: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(g), 0, 255).astype(np.uint8)
