"""What an attribute is: a frame's centre region -> a fixed-length vector of floats.

The paper measures every attribute "at the centre region of the left camera"; the
region is a `CentreRegion` so that the builder, the ground truth and the attributes
agree on exactly which pixels that is.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from bodyx.registry import init_params
from bodyx_eval.errors import BodyxError

# ITU-R BT.601 luma weights (R, G, B): the grey value every attribute works on.
LUMA = np.array([0.299, 0.587, 0.114])


@dataclass(frozen=True)
class CentreRegion:
    """A `width` x `height` pixel rectangle with top-left corner (x0, y0) in the image."""

    x0: int
    y0: int
    width: int
    height: int

    @classmethod
    def centred(cls, image_width: int, image_height: int, size: int | tuple[int, int] = 8) -> "CentreRegion":
        """The region centred on the image centre ((W-1)/2, (H-1)/2, the principal point of
        the contract's cameras). `size` is an int (square) or (width, height)."""
        w, h = (size, size) if isinstance(size, int) else size
        if not (0 < w <= image_width and 0 < h <= image_height):
            raise BodyxError(f"centre region {w}x{h} does not fit a {image_width}x{image_height} image")
        return cls((image_width - w) // 2, (image_height - h) // 2, w, h)

    def crop(self, image: np.ndarray, pad: int = 0) -> np.ndarray:
        """The region grown by `pad` pixels on every side (a view, not a copy)."""
        x0, y0 = self.x0 - pad, self.y0 - pad
        x1, y1 = self.x0 + self.width + pad, self.y0 + self.height + pad
        if x0 < 0 or y0 < 0 or x1 > image.shape[1] or y1 > image.shape[0]:
            raise BodyxError(
                f"centre region {self.width}x{self.height} with a {pad}px margin does not fit "
                f"a {image.shape[1]}x{image.shape[0]} image"
            )
        return image[y0:y1, x0:x1]


@dataclass(frozen=True)
class PatchGrid:
    """Square patches of side `size` every `stride` px over a `width` x `height` image:
    the dense extension of the paper's single centre region (beyond the paper).

    The grid is aligned so that one of its patches is exactly the centre region of the
    same size (`CentreRegion.centred`): the dense pass then measures the centre patch
    too, and a margin narrower than `stride` on each side is left uncovered (it counts
    as judged world). Patch p is row p // cols, column p % cols, row-major.
    """

    width: int
    height: int
    size: int = 8
    stride: int = 8

    def __post_init__(self) -> None:
        if not (0 < self.size <= min(self.width, self.height)) or self.stride < 1:
            raise BodyxError(f"patch grid: a {self.size} px patch every {self.stride} px does not fit a "
                             f"{self.width}x{self.height} image (need 1 <= size <= the image side, stride >= 1)")

    @cached_property
    def x0s(self) -> np.ndarray:
        """Left edges of the patch columns."""
        return _axis_origins(self.width, self.size, self.stride)

    @cached_property
    def y0s(self) -> np.ndarray:
        """Top edges of the patch rows."""
        return _axis_origins(self.height, self.size, self.stride)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of patches."""
        return len(self.y0s), len(self.x0s)

    @property
    def n(self) -> int:
        return len(self.y0s) * len(self.x0s)

    @property
    def rows(self) -> np.ndarray:
        """(n,) the patch row of every patch: world statistics differ by image height."""
        return np.repeat(np.arange(len(self.y0s)), len(self.x0s))

    def region(self, p: int) -> CentreRegion:
        """Patch p as a region, for attributes measured one region at a time."""
        rows, cols = self.shape
        return CentreRegion(int(self.x0s[p % cols]), int(self.y0s[p // cols]), self.size, self.size)

    def windows(self, image: np.ndarray) -> np.ndarray:
        """(n, size, size, ...) every patch of an (H, W, ...) image, as a strided view
        (no copy): the same pixels `region(p).crop(image)` gives, in row-major order."""
        rows, cols = self.shape
        s = self.size
        if self.stride == s:   # tiles: a reshape of the covered block, ~10x faster than strides
            x0, y0 = int(self.x0s[0]), int(self.y0s[0])
            block = image[y0:y0 + rows * s, x0:x0 + cols * s]
            view = block.reshape(rows, s, cols, s, *image.shape[2:]).swapaxes(1, 2)
        else:
            view = sliding_window_view(image, (s, s), axis=(0, 1))[self.y0s][:, self.x0s]
            view = np.moveaxis(view, (-2, -1), (2, 3))   # (rows, cols, size, size, ...)
        return view.reshape(self.n, s, s, *image.shape[2:])

    def sums(self, image: np.ndarray) -> np.ndarray:
        """(n, ...) the sum of an (H, W) or (H, W, <= 4 channels) image over every patch:
        int64 for integer and boolean images (exact), float64 otherwise.

        Tiles are summed by OpenCV's area resize of the covered block (the mean of every
        s x s block, times s^2), one pass over the image and ~10-20x faster than numpy's
        reduction over a strided view. On integers it is exact (the float64 sum of at most
        s^2 small integers, off by rounding far below 0.5, then rounded); on floats, for a
        side that is a power of two (8, the default), it differs from numpy's sum by
        rounding only (~1e-14 relative); other float cases are summed by numpy."""
        integer = image.dtype.kind in "biu"
        rows, cols = self.shape
        s = self.size
        # OpenCV weighs a float block by 1/s^2 in single precision unless s^2 is a power of two
        weight_exact = integer or s & (s - 1) == 0
        if self.stride != s or image.ndim > 3 or (image.ndim == 3 and image.shape[2] > 4) or not weight_exact:
            return self.windows(image).sum(axis=(1, 2), dtype=np.int64 if integer else np.float64)
        x0, y0 = int(self.x0s[0]), int(self.y0s[0])
        block = image[y0:y0 + rows * s, x0:x0 + cols * s]
        work = block if block.dtype == np.float64 else block.astype(np.float64)
        total = cv2.resize(work, (cols, rows), interpolation=cv2.INTER_AREA) * (s * s)
        total = total.reshape(self.n, *image.shape[2:])
        return np.rint(total).astype(np.int64) if integer else total

    @cached_property
    def pixel_patch(self) -> np.ndarray:
        """(H, W) int64: the patch that decides each pixel, -1 where no patch covers it.

        Of the patches covering a pixel (several when stride < size) the one whose centre
        is nearest decides, so composing a mask from per-patch decisions is well defined
        for any stride; with stride == size it is simply the covering patch."""
        col = _nearest(self.width, self.x0s, self.size)
        row = _nearest(self.height, self.y0s, self.size)
        index = row[:, None] * len(self.x0s) + col[None, :]
        return np.where((row[:, None] >= 0) & (col[None, :] >= 0), index, -1)

    def compose_patches(self, patches: np.ndarray, fill: Any = 0) -> np.ndarray:
        """(H, W, ...) image from (n, size, size, ...) patch contents: each pixel takes the
        pixel at its place in the patch that decides it (`pixel_patch`); `fill` elsewhere."""
        patch = np.maximum(self.pixel_patch, 0)
        rows, cols = self.shape
        ys = np.arange(self.height)[:, None] - self.y0s[patch // cols]
        xs = np.arange(self.width)[None, :] - self.x0s[patch % cols]
        out = patches[patch, np.clip(ys, 0, self.size - 1), np.clip(xs, 0, self.size - 1)]
        covered = (self.pixel_patch >= 0).reshape(self.pixel_patch.shape + (1,) * (patches.ndim - 3))
        return np.where(covered, out, np.asarray(fill, dtype=patches.dtype))

    def compose(self, values: np.ndarray, fill: Any = 0) -> np.ndarray:
        """(H, W, ...) image painting each patch's value over the pixels it decides
        (`pixel_patch`), `fill` where no patch does: per-patch decisions -> a mask."""
        values = np.asarray(values)
        out = values[np.maximum(self.pixel_patch, 0)]
        covered = (self.pixel_patch >= 0).reshape(self.pixel_patch.shape + (1,) * (values.ndim - 1))
        return np.where(covered, out, np.asarray(fill, dtype=values.dtype))


def _axis_origins(extent: int, size: int, stride: int) -> np.ndarray:
    """Patch starts along one axis, offset so that a patch starts at the centred one's edge."""
    first = ((extent - size) // 2) % stride
    return np.arange(first, extent - size + 1, stride, dtype=np.int64)


def _nearest(extent: int, starts: np.ndarray, size: int) -> np.ndarray:
    """(extent,) per pixel: the covering patch (along one axis) with the nearest centre, -1 if none."""
    pixels = np.arange(extent)[:, None]
    covers = (pixels >= starts[None, :]) & (pixels < starts[None, :] + size)
    distance = np.where(covers, np.abs(pixels - (starts[None, :] + (size - 1) / 2)), np.inf)
    return np.where(covers.any(axis=1), np.argmin(distance, axis=1), -1)


def grey(rgb: np.ndarray) -> np.ndarray:
    """Float64 BT.601 luma of an RGB uint8 array (no rounding to 8 bits)."""
    return rgb.astype(np.float64) @ LUMA


def frame_grey(frame: dict[str, Any], column: str = "left_rgb") -> np.ndarray:
    """`grey` of a whole image of the frame, computed once per frame and kept on it: the
    dense pass's attributes all start from the same grey image."""
    memo = frame.setdefault("_grey", {})
    if column not in memo:
        memo[column] = grey(frame[column])
    return memo[column]


class Attribute(ABC):
    """One sensory attribute x_i(theta) in R^M, measured on a frame's centre region.

    Subclasses set `name` (the registry key), `columns` (the frame columns they read),
    implement `measure` and, if M depends on the region, `output_dim`. The vector must
    be one on which Euclidean variance is meaningful: a periodic quantity (`period`)
    is returned already embedded (e.g. as a doubled-angle vector), so the observing
    variance never needs special cases. Attributes that can fail to measure
    (`can_fail`, e.g. stereo matching) say so per frame through `evaluate`.
    """

    name: ClassVar[str]
    columns: ClassVar[tuple[str, ...]]
    period: ClassVar[float | None] = None  # period of the underlying quantity, if any
    can_fail: ClassVar[bool] = False
    fixed_dim: ClassVar[int] = 1  # M, unless output_dim is overridden

    def __init__(self) -> None:
        self.region: CentreRegion | None = None
        self.cameras: dict[str, Any] | None = None

    def prepare(self, cameras: dict[str, Any], region: CentreRegion) -> None:
        """Called once before a pass with the dataset's cameras and the centre region."""
        self.cameras = cameras
        self.region = region

    @property
    def dim(self) -> int:
        """M, the vector length for the prepared region."""
        if self.region is None:
            raise RuntimeError(f"attribute '{self.name}': call prepare(cameras, region) before asking for dim")
        return self.output_dim(self.region)

    def output_dim(self, region: CentreRegion) -> int:
        """M for a given region (override when it depends on the region's size)."""
        return self.fixed_dim

    @property
    def params(self) -> dict[str, Any]:
        """The constructor parameters, read back from the attributes `__init__` stores each
        one under (bodyx.registry.init_params): recorded with results, so a table says how
        it was made, and an attribute never writes this by hand."""
        return init_params(self)

    @abstractmethod
    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        """The attribute vector, float64 [M]."""

    def evaluate(self, frame: dict[str, Any], region: CentreRegion) -> tuple[np.ndarray, bool]:
        """(vector, failed): `failed` is True when the measurement did not succeed and the
        vector is NaN: what a failed visit contributes is a failure policy, chosen when the
        observing variance is derived (bodyx_eval.variance.FAILURE_POLICIES)."""
        return self.measure(frame, region), False

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """((n, M) vectors, (n,) failed) for every patch of the grid, NaN rows where failed.

        This default measures one patch at a time with `evaluate`, so every attribute,
        an out-of-tree one included, works densely; the paper's attributes override it
        with a whole-image computation that gives the same vectors (tested)."""
        results = [self.evaluate(frame, grid.region(p)) for p in range(grid.n)]
        values = np.array([np.asarray(v, dtype=np.float64) for v, _ in results])
        return values, np.array([failed for _, failed in results], dtype=bool)

    def grid_support(self, grid: PatchGrid) -> np.ndarray:
        """(n,) the patches this attribute can be measured at at all (all, by default).
        A patch outside it has no value in any frame, which is not a failure: no failure
        policy fills it in (e.g. disparity in the matcher's invalid left band)."""
        return np.ones(grid.n, dtype=bool)

    def failure_range(self) -> tuple[float, float] | None:
        """The range (low, high) of values a naive measurement returns on a failure, for
        the `random` failure policy (a failed visit entered as a uniform value over it, by its expected moments);
        None for attributes that cannot fail."""
        return None

    def __call__(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        return np.asarray(self.evaluate(frame, region)[0], dtype=np.float64)

    @classmethod
    def describe(cls) -> str:
        """The first line of the class docstring: what the attribute measures."""
        return (cls.__doc__ or cls.name).strip().splitlines()[0]

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"
