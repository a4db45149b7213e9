"""Parquet shards: one row per stereo frame, the columns of docs/DATASET.md."""
from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq

from generate.writers.base import WRITERS, EncodedFrame, ShardContext, ShardWriter

SCHEMA_METADATA_KEY = b"bodyx.schema_version"
ROW_GROUP = 64  # frames per row group: small enough for bounded-memory streaming reads


def schema(n_joints: int, schema_version: str) -> pa.Schema:
    return pa.schema(
        [
            ("episode", pa.int32()),
            ("frame", pa.int32()),
            ("t_ns", pa.int64()),
            ("joints", pa.list_(pa.float32(), n_joints)),
            ("base_pose", pa.list_(pa.float32(), 3)),
            ("left_rgb", pa.binary()),
            ("right_rgb", pa.binary()),
            ("left_depth", pa.binary()),
            ("left_mask", pa.binary()),
            ("right_mask", pa.binary()),
            ("T_world_left", pa.list_(pa.float64(), 16)),
        ],
        metadata={SCHEMA_METADATA_KEY: schema_version.encode()},
    )


@WRITERS.register
class ParquetShardWriter(ShardWriter):
    format = "parquet"
    subdir = "frames"
    suffix = ".parquet"

    def __init__(self, root, context: ShardContext) -> None:
        super().__init__(root, context)
        self.schema = schema(len(context.joint_names), context.manifest_header["schema_version"])
        # Page checksums: silent corruption is caught on read.
        self._writer = pq.ParquetWriter(self.tmp_path, self.schema, compression="none",
                                        write_page_checksum=True)
        self._rows: list[EncodedFrame] = []

    def write(self, frame: EncodedFrame) -> None:
        self._rows.append(frame)
        self.rows += 1
        if len(self._rows) >= ROW_GROUP:
            self._flush()

    def _flush(self) -> None:
        if not self._rows:
            return
        rows = self._rows
        cols = {
            "episode": pa.array([r.episode for r in rows], pa.int32()),
            "frame": pa.array([r.frame for r in rows], pa.int32()),
            "t_ns": pa.array([r.t_ns for r in rows], pa.int64()),
            "joints": pa.array([r.joints.tolist() for r in rows], self.schema.field("joints").type),
            "base_pose": pa.array([r.base_pose.tolist() for r in rows], self.schema.field("base_pose").type),
            "left_rgb": pa.array([r.left_rgb for r in rows], pa.binary()),
            "right_rgb": pa.array([r.right_rgb for r in rows], pa.binary()),
            "left_depth": pa.array([r.left_depth for r in rows], pa.binary()),
            "left_mask": pa.array([r.left_mask for r in rows], pa.binary()),
            "right_mask": pa.array([r.right_mask for r in rows], pa.binary()),
            "T_world_left": pa.array([r.T_world_left.tolist() for r in rows], self.schema.field("T_world_left").type),
        }
        self._writer.write_table(pa.table(cols, schema=self.schema))
        self._rows = []

    def _finish(self) -> None:
        if self._writer is not None:
            self._flush()
            self._writer.close()
            self._writer = None
