"""Parquet shards (`frames/episode-NNNNNN.parquet`): read a few rows at a time, checked
against the contract's Arrow schema (`bodyx.parquet`), every row's episode against the
manifest and every decoded image against the contract (`bodyx_eval.readers.base`), in the
manifest's image codec (`image_codec`: PNG, or raw-zstd from schema 1.2)."""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bodyx.contract import COLUMN_NAMES, IMAGE_COLUMNS, INT_COLUMNS, LIST_COLUMNS, PARQUET_SCHEMA_METADATA_KEY
from bodyx.parquet import arrow_schema
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers import READERS
from bodyx_eval.readers.base import (
    FrameSource,
    ImageContract,
    check_episode,
    decode_image,
    encoded_image,
    first_line,
    frame_where,
)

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
        """The columns to read exist with the contract's types, and the row count is the
        manifest's: once per file, so the per-row code can trust what it converts."""
        schema = pf.schema_arrow
        missing = [c for c in columns if c not in schema.names]
        if missing:
            raise BodyxError(f"{self.path}: missing column(s) {', '.join(missing)} (docs/DATASET.md)")
        expected = arrow_schema(self.n_joints)
        for name in columns:
            got, want = schema.field(name).type, expected.field(name).type
            if not got.equals(want):
                raise BodyxError(f"{self.path}: column {name} is {got}, expected {want} (docs/DATASET.md)")
        if pf.metadata.num_rows != int(self.shard["rows"]):
            raise BodyxError(f"{self.path}: {pf.metadata.num_rows} rows, the manifest says {self.shard['rows']}")

    def iter_frames(self, columns: Sequence[str], encoded: frozenset[str] = frozenset()) -> Iterator[dict[str, Any]]:
        wanted = list(dict.fromkeys(["episode", "frame", *columns]))
        row = 0
        with self._open() as pf:
            self._check_columns(pf, wanted)
            try:
                for batch in pf.iter_batches(batch_size=self.batch_rows, columns=wanted):
                    decoded = {name: _column_values(self.path, name, batch.column(name), row) for name in wanted}
                    for i in range(batch.num_rows):
                        episode, index = decoded["episode"][i], decoded["frame"][i]
                        check_episode(self.path, self.shard, episode, index)
                        where = frame_where(self.path, episode, index)
                        frame: dict[str, Any] = {}
                        for name in wanted:
                            value = decoded[name][i]
                            if name in IMAGE_COLUMNS:
                                if name in encoded:
                                    value = encoded_image(name, value, where, self.images)
                                else:
                                    value = decode_image(name, value, where, self.images)
                            frame[name] = value
                        row += 1
                        yield frame
            except _UNREADABLE as exc:
                raise BodyxError(f"{self.path}: unreadable at row {row} ({first_line(exc)})") from None

    def joints(self) -> np.ndarray:
        """The joints column, each row's episode checked against the manifest's."""
        columns = ["episode", "frame", "joints"]
        with self._open() as pf:
            self._check_columns(pf, columns)
            try:
                table = pf.read(columns=columns)
            except _UNREADABLE as exc:
                raise BodyxError(f"{self.path}: unreadable joints column ({first_line(exc)})") from None
        episode, frame = (table.column(c).combine_chunks() for c in ("episode", "frame"))
        for name, array in (("episode", episode), ("frame", frame)):
            _column_values(self.path, name, array, 0)   # nulls are refused there
        wrong = np.flatnonzero(episode.to_numpy() != int(self.shard["episode"]))
        if len(wrong):
            check_episode(self.path, self.shard, int(episode[wrong[0]].as_py()), frame[wrong[0]].as_py())
        return _column_values(self.path, "joints", table.column("joints").combine_chunks(), 0).astype(np.float64)

    @classmethod
    def check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
        """Schema, schema-version metadata, row count, episode/frame order and the first row's images."""
        try:
            pf = _open(path, cls.buffer_bytes)
        except BodyxError as exc:
            return [str(exc)]
        with pf:
            return _check_content(pf, path, shard, manifest)

    @classmethod
    def deep_check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any], limit: int) -> list[str]:
        """Every column of every row read with page checksums verified (a damaged page
        of `joints` or `T_world_left` fails there), each row's episode and every image
        decoded and checked; goes on past a bad cell, up to `limit` problems. An
        unreadable page ends the shard (nothing after it can be located)."""
        source = cls(path, shard, len(manifest.get("robot", {}).get("joints", [])),
                     ImageContract.from_manifest(manifest))
        problems: list[str] = []
        row, wrong_episode = 0, False
        try:
            with source._open() as pf:
                source._check_columns(pf, COLUMN_NAMES)
                for batch in pf.iter_batches(batch_size=cls.batch_rows, columns=list(COLUMN_NAMES)):
                    decoded = {n: _column_values(path, n, batch.column(n), row) for n in COLUMN_NAMES}
                    for i in range(batch.num_rows):
                        episode, index = decoded["episode"][i], decoded["frame"][i]
                        where = frame_where(path, episode, index)
                        try:
                            if not wrong_episode:
                                check_episode(path, shard, episode, index)
                        except BodyxError as exc:   # said once: a copied shard is wrong in every row
                            problems.append(str(exc))
                            wrong_episode = True
                        for name in IMAGE_COLUMNS:   # each cell on its own: one bad image does not hide the next
                            try:
                                decode_image(name, decoded[name][i], where, source.images)
                            except BodyxError as exc:
                                problems.append(str(exc))
                        row += 1
                        if len(problems) >= limit:
                            return problems + [f"{path}: stopped after {len(problems)} problems (row {row - 1})"]
        except _UNREADABLE as exc:
            problems.append(f"{path}: unreadable at row {row} ({first_line(exc)})")
        except BodyxError as exc:
            problems.append(str(exc))
        return problems


def _open(path: Path, buffer_bytes: int) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path, pre_buffer=False, buffer_size=buffer_bytes, page_checksum_verification=True)
    except _UNREADABLE as exc:
        raise BodyxError(f"{path}: not a readable Parquet file ({first_line(exc)})") from None


def _column_values(path: Path, name: str, array: pa.Array, first_row: int) -> Any:
    """A batch's column as per-row Python/numpy values (lists -> one 2-D array). The type
    was checked against the contract (`_check_columns`); a null cell, which the type
    allows but the contract does not, is refused here naming its row."""
    if array.null_count:
        row = first_row + int(np.flatnonzero(array.is_null().to_numpy(zero_copy_only=False))[0])
        raise BodyxError(f"{path}: row {row} column {name}: expected a value, got null")
    if name in LIST_COLUMNS:   # a fixed_size_list (`_check_columns`): one 2-D array
        if array.values.null_count:
            row = first_row + int(np.flatnonzero(array.values.is_null().to_numpy(zero_copy_only=False))[0]
                                  // array.type.list_size)
            raise BodyxError(f"{path}: row {row} column {name}: expected {array.type.list_size} numbers, "
                             f"got a null item")
        flat = array.flatten().to_numpy(zero_copy_only=False)
        return flat.reshape(len(array), array.type.list_size)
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
    try:   # the reader's own null check, so the comparisons below see integers
        for name in ("episode", "frame", "t_ns"):
            _column_values(path, name, table.column(name).combine_chunks(), 0)
    except BodyxError as exc:
        return [str(exc)]
    episode = table.column("episode").to_numpy()
    frame = table.column("frame").to_numpy()
    t_ns = table.column("t_ns").to_numpy()
    wrong = np.flatnonzero(episode != shard["episode"])
    if len(wrong):   # the reader's own line, for the first row that is wrong
        try:
            check_episode(path, shard, int(episode[wrong[0]]), int(frame[wrong[0]]))
        except BodyxError as exc:
            problems.append(str(exc))
    if rows > 1 and (np.diff(frame) <= 0).any():
        problems.append(f"{path}: rows are not in increasing frame order")
    if rows > 1 and (np.diff(t_ns) < 0).any():
        problems.append(f"{path}: t_ns decreases between rows")
    if rows:
        problems += _check_first_images(pf, path, manifest, int(episode[0]), int(frame[0]))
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


def _check_first_images(pf: pq.ParquetFile, path: Path, manifest: dict[str, Any], episode: int,
                        frame: int) -> list[str]:
    """Row 0's images decoded and checked against the contract (the reader's own check)."""
    problems = []
    try:
        first = next(pf.iter_batches(batch_size=1, columns=list(IMAGE_COLUMNS)))
    except _UNREADABLE as exc:   # e.g. a page that fails its checksum
        return [f"{path}: row 0's images are unreadable ({first_line(exc)})"]
    contract = ImageContract.from_manifest(manifest)
    for name in IMAGE_COLUMNS:
        try:
            decode_image(name, first.column(name)[0].as_py(), frame_where(path, episode, frame), contract)
        except BodyxError as exc:
            problems.append(str(exc))
    return problems
