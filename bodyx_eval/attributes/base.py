"""What an attribute is: a frame's centre region -> a fixed-length vector of floats.

The paper measures every attribute "at the centre region of the left camera"; the
region is a `CentreRegion` so that the builder, the ground truth and the attributes
agree on exactly which pixels that is.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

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


def grey(rgb: np.ndarray) -> np.ndarray:
    """Float64 BT.601 luma of an RGB uint8 array (no rounding to 8 bits)."""
    return rgb.astype(np.float64) @ LUMA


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
        """The constructor parameters (recorded with results, so a table says how it was made)."""
        return {}

    @abstractmethod
    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        """The attribute vector, float64 [M]."""

    def evaluate(self, frame: dict[str, Any], region: CentreRegion) -> tuple[np.ndarray, bool]:
        """(vector, failed): `failed` is True when the measurement did not succeed and the
        vector is NaN: what a failed visit contributes is a failure policy, chosen when the
        observing variance is derived (bodyx_eval.variance.FAILURE_POLICIES)."""
        return self.measure(frame, region), False

    def failure_range(self) -> tuple[float, float] | None:
        """The range (low, high) of values a naive measurement returns on a failure, for
        the `random` failure policy (a failed visit replaced by a uniform draw from it);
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
