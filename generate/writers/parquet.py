"""Parquet shards: one row per stereo frame, the columns of docs/DATASET.md."""
from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bodyx.parquet import arrow_schema
from generate.writers.base import WRITERS, EncodedFrame, ShardContext, ShardWriter

ROW_GROUP = 64  # frames per row group: small enough for bounded-memory streaming reads


@WRITERS.register
class ParquetShardWriter(ShardWriter):
    format = "parquet"

    def __init__(self, root, context: ShardContext) -> None:
        super().__init__(root, context)
        self.schema = arrow_schema(len(context.joint_names), context.manifest_header["schema_version"])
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
        cols = [pa.array([_cell(getattr(r, f.name)) for r in rows], f.type) for f in self.schema]
        self._writer.write_table(pa.Table.from_arrays(cols, schema=self.schema))
        self._rows = []

    def _finish(self) -> None:
        if self._writer is not None:
            self._flush()
            self._writer.close()
            self._writer = None


def _cell(value: object) -> object:
    """An EncodedFrame field as pyarrow takes it (arrays as lists)."""
    return value.tolist() if isinstance(value, np.ndarray) else value
