"""Parquet shards (`frames/episode-NNNNNN.parquet`): read a few rows at a time, checked
against the contract's Arrow schema (`bodyx.parquet`)."""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bodyx.contract import IMAGE_COLUMNS, INT_COLUMNS, LIST_COLUMNS, PARQUET_SCHEMA_METADATA_KEY
from bodyx.parquet import arrow_schema
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers import READERS
from bodyx_eval.readers.base import FrameSource, decode_image, first_line

_UNREADABLE = (OSError, pa.ArrowException)   # what a damaged file raises, e.g. a failed page checksum


@READERS.register
class ParquetFrameSource(FrameSource):
    """Parquet shards, a few rows at a time, page checksums verified.

    `pre_buffer=False` (the default pre-buffering loads the whole file) and a positive
    `buffer_size` (without it a whole column chunk, i.e. every PNG of a row group, is
    read at once) keep memory independent of how the writer sized its row groups.
    """

    format = "parquet"
    batch_rows = 8  # rows per read: a handful of PNGs in memory at once
    buffer_bytes = 1 << 20  # read-ahead per column stream

    def _open(self) -> pq.ParquetFile:
        return _open(self.path, self.buffer_bytes)

    def _check_columns(self, pf: pq.ParquetFile, columns: Iterable[str]) -> None:
        have = set(pf.schema_arrow.names)
        missing = [c for c in columns if c not in have]
        if missing:
            raise BodyxError(f"{self.path}: missing column(s) {', '.join(missing)} (docs/DATASET.md)")
        if pf.metadata.num_rows != int(self.shard["rows"]):
            raise BodyxError(f"{self.path}: {pf.metadata.num_rows} rows, the manifest says {self.shard['rows']}")

    def iter_frames(self, columns: Sequence[str], encoded: frozenset[str] = frozenset()) -> Iterator[dict[str, Any]]:
        wanted = list(dict.fromkeys(["episode", "frame", *columns]))
        row = 0
        with self._open() as pf:
            self._check_columns(pf, wanted)
            try:
                for batch in pf.iter_batches(batch_size=self.batch_rows, columns=wanted):
                    decoded = {name: _column_values(name, batch.column(name)) for name in wanted}
                    for i in range(batch.num_rows):
                        frame: dict[str, Any] = {}
                        for name in wanted:
                            value = decoded[name][i]
                            if name in IMAGE_COLUMNS and name not in encoded:
                                value = decode_image(name, value, f"{self.path} row {row}")
                            frame[name] = value
                        row += 1
                        yield frame
            except _UNREADABLE as exc:
                raise BodyxError(f"{self.path}: unreadable at row {row} ({first_line(exc)})") from None

    def joints(self) -> np.ndarray:
        with self._open() as pf:
            self._check_columns(pf, ["joints"])
            try:
                table = pf.read(columns=["joints"])
            except _UNREADABLE as exc:
                raise BodyxError(f"{self.path}: unreadable joints column ({first_line(exc)})") from None
        values = _column_values("joints", table.column("joints").combine_chunks())
        if values.shape[1:] != (self.n_joints,):
            raise BodyxError(
                f"{self.path}: joints has {values.shape[1:]} values per row, the manifest lists {self.n_joints} joints"
            )
        return values.astype(np.float64)

    @classmethod
    def check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
        """Schema, schema-version metadata, row count, episode/frame order and the first row's images."""
        try:
            pf = _open(path, cls.buffer_bytes)
        except BodyxError as exc:
            return [str(exc)]
        with pf:
            return _check_content(pf, path, shard, manifest)


def _open(path: Path, buffer_bytes: int) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path, pre_buffer=False, buffer_size=buffer_bytes, page_checksum_verification=True)
    except _UNREADABLE as exc:
        raise BodyxError(f"{path}: not a readable Parquet file ({first_line(exc)})") from None


def _column_values(name: str, array: pa.Array) -> Any:
    """A batch's column as per-row Python/numpy values (lists -> one 2-D array)."""
    if name in LIST_COLUMNS:
        width = array.type.list_size if pa.types.is_fixed_size_list(array.type) else None
        flat = array.flatten().to_numpy(zero_copy_only=False)
        if width is None:  # a variable-size list: only valid if every row has the same length
            width = len(flat) // max(len(array), 1)
        return flat.reshape(len(array), width)
    if name in INT_COLUMNS:
        return [int(v) for v in array.to_numpy(zero_copy_only=False)]
    return array.to_pylist()


def _check_content(pf: pq.ParquetFile, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
    problems = _schema_problems(pf, path, manifest)
    rows = pf.metadata.num_rows
    if rows != shard.get("rows"):
        problems.append(f"{path}: {rows} rows, the manifest says {shard.get('rows')}")
    if problems:
        return problems
    try:
        table = pf.read(columns=["episode", "frame", "t_ns"])
    except _UNREADABLE as exc:
        return [f"{path}: unreadable ({first_line(exc)})"]
    episode = table.column("episode").to_numpy()
    frame = table.column("frame").to_numpy()
    t_ns = table.column("t_ns").to_numpy()
    if (episode != shard["episode"]).any():
        problems.append(
            f"{path}: episode column holds {sorted(set(episode.tolist()))}, the manifest says {shard['episode']}"
        )
    if rows > 1 and (np.diff(frame) <= 0).any():
        problems.append(f"{path}: rows are not in increasing frame order")
    if rows > 1 and (np.diff(t_ns) < 0).any():
        problems.append(f"{path}: t_ns decreases between rows")
    if rows:
        problems += _check_first_images(pf, path, manifest.get("cameras", {}))
    return problems


def _schema_problems(pf: pq.ParquetFile, path: Path, manifest: dict[str, Any]) -> list[str]:
    """The shard's columns, types and schema-version metadata against the contract."""
    problems = []
    expected = arrow_schema(len(manifest.get("robot", {}).get("joints", [])))
    schema = pf.schema_arrow
    for field in expected:
        if field.name not in schema.names:
            problems.append(f"{path}: missing column {field.name} ({field.type})")
        elif not schema.field(field.name).type.equals(field.type):
            problems.append(f"{path}: column {field.name} is {schema.field(field.name).type}, expected {field.type}")
    extra = [n for n in schema.names if n not in expected.names]
    if extra:
        problems.append(f"{path}: column(s) not in the contract: {', '.join(extra)}")
    version = (schema.metadata or {}).get(PARQUET_SCHEMA_METADATA_KEY.encode())
    if version is None:
        problems.append(f"{path}: no {PARQUET_SCHEMA_METADATA_KEY} in the Parquet schema metadata")
    elif version.decode() != manifest.get("schema_version"):
        problems.append(f"{path}: {PARQUET_SCHEMA_METADATA_KEY} is {version.decode()}, "
                        f"the manifest says {manifest.get('schema_version')}")
    return problems


def _check_first_images(pf: pq.ParquetFile, path: Path, cameras: dict[str, Any]) -> list[str]:
    problems = []
    try:
        first = next(pf.iter_batches(batch_size=1, columns=list(IMAGE_COLUMNS)))
    except _UNREADABLE as exc:   # e.g. a page that fails its checksum
        return [f"{path}: row 0's images are unreadable ({first_line(exc)})"]
    size = (cameras.get("height"), cameras.get("width"))
    for name in IMAGE_COLUMNS:
        try:
            image = decode_image(name, first.column(name)[0].as_py(), f"{path} row 0")
        except BodyxError as exc:
            problems.append(str(exc))
            continue
        if image.shape[:2] != size:
            problems.append(
                f"{path} row 0: {name} is {image.shape[1]}x{image.shape[0]}, the manifest's cameras say {size[1]}x{size[0]}"
            )
    return problems
