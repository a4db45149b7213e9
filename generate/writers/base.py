"""The writer interface: one implementation per on-disk format.

A writer receives already-encoded frames of one episode and produces one shard file.
It writes to a temporary name next to the final path and renames it only when the
shard is complete, so a killed run never leaves a file that looks finished.
"""
from __future__ import annotations

import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bodyx.contract import shard_path
from bodyx.files import sha256_file
from bodyx.registry import Registry
from generate.errors import ConfigError


@dataclass
class EncodedFrame:
    """One stereo frame, images already encoded in the dataset's image codec (the dataset contract's columns)."""

    episode: int
    frame: int
    t_ns: int
    joints: np.ndarray  # float32 [N], manifest joint order
    base_pose: np.ndarray  # float32 [3]: x, y, yaw
    left_rgb: bytes
    right_rgb: bytes
    left_depth: bytes
    left_mask: bytes
    right_mask: bytes
    T_world_left: np.ndarray  # float64 [16], row-major camera-to-world (OpenCV axes)
    # World poses (4x4, row-major) of named robot links, for formats that carry a
    # transform tree (MCAP). Parquet ignores them.
    link_poses: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class ShardContext:
    """What a writer may need besides the frames: the static part of the manifest."""

    episode: int
    manifest_header: dict[str, Any]  # manifest without shards/totals
    urdf_text: str
    joint_names: list[str]
    link_parents: dict[str, str]  # link frame -> parent frame, for transform trees


@dataclass
class ShardInfo:
    path: str  # relative to the dataset root
    format: str
    sha256: str
    bytes: int
    rows: int
    episode: int


class ShardWriter(ABC):
    """Writes one episode to one file, atomically."""

    format: ClassVar[str]   # a format of the contract's SHARD_LAYOUT, which places its files

    def __init__(self, root: Path, context: ShardContext) -> None:
        self.root = Path(root)
        self.context = context
        self.relpath = shard_path(self.format, context.episode)
        self.final_path = self.root / self.relpath
        self.final_path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp_path = self.final_path.with_name(self.final_path.name + ".tmp")
        self.rows = 0

    @abstractmethod
    def write(self, frame: EncodedFrame) -> None:
        """Append one frame."""

    @abstractmethod
    def _finish(self) -> None:
        """Flush and close the temporary file."""

    def close(self) -> ShardInfo:
        """Finish the temporary file, fsync it and rename it to its final name."""
        self._finish()
        with open(self.tmp_path, "rb") as f:
            os.fsync(f.fileno())
        os.replace(self.tmp_path, self.final_path)
        return ShardInfo(
            path=self.relpath,
            format=self.format,
            sha256=sha256_file(self.final_path),
            bytes=self.final_path.stat().st_size,
            rows=self.rows,
            episode=self.context.episode,
        )

    def abort(self) -> None:
        """Drop the temporary file (the final name is never touched)."""
        try:
            self._finish()
        except Exception:
            pass
        self.tmp_path.unlink(missing_ok=True)


# Shard writers by format name (`--format parquet,mcap`), in the `bodyx.writers`
# entry-point group out of tree; look them up through generate.writers.writers().
WRITERS: Registry[type[ShardWriter]] = Registry("writer", ConfigError, key="format")
