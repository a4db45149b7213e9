"""What every shard reader shares: the `FrameSource` interface and the PNG decoding of
the contract's image columns (docs/DATASET.md, `bodyx.contract`)."""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np

from bodyx.contract import column
from bodyx_eval.errors import BodyxError


def decode_image(name: str, data: bytes, where: str = "") -> np.ndarray:
    """PNG bytes of an image column -> array: RGB HxWx3 uint8, or HxW uint16 (depth mm, masks).

    cv2 decodes colour as BGR; the contract's images are RGB, so they are swapped here,
    once, for every frame source.
    """
    spec = column(name)
    channels, dtype = spec.channels, np.dtype(spec.image_dtype)
    image = None
    if data:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise BodyxError(f"{where}: column '{name}' is not a decodable PNG")
    got_channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype != dtype or got_channels != channels:
        raise BodyxError(
            f"{where}: column '{name}' decodes to {got_channels}-channel {image.dtype}, "
            f"expected {channels}-channel {dtype.name} PNG"
        )
    if channels == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


def first_line(exc: BaseException) -> str:
    """A library error as one line (pyarrow's and mcap's messages run over several)."""
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


class FrameSource(ABC):
    """Reads the frames of one shard file, in frame order, decoding only what is asked.

    One instance per shard. `iter_frames` yields dicts with the requested columns plus
    `episode` and `frame` (cheap, and every consumer needs to know where a frame is from).
    Image columns named in `encoded` come back as PNG bytes instead of arrays: a consumer
    that only passes images on (the rerun viewer) then skips a decode and a re-encode.
    `check` is the format's part of `bodyx-eval verify`: it lists problems instead of
    stopping at the first.
    """

    format: ClassVar[str]

    def __init__(self, path: Path, shard: dict[str, Any], n_joints: int) -> None:
        self.path = path
        self.shard = shard
        self.n_joints = n_joints

    @abstractmethod
    def iter_frames(self, columns: Sequence[str], encoded: frozenset[str] = frozenset()) -> Iterator[dict[str, Any]]:
        """Decoded frames of this shard in frame order (`encoded` image columns as PNG bytes)."""

    @abstractmethod
    def joints(self) -> np.ndarray:
        """(rows, n_joints) float64: the joints column alone."""

    @classmethod
    def check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
        """Problems with this shard's content against the contract (for `bodyx-eval verify`)."""
        return []
