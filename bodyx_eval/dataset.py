"""Open a bodyx dataset directory (docs/DATASET.md) and stream its frames.

`Dataset.open` refuses anything it cannot trust before a single frame is read: a missing
or newer-major manifest, a shard that is missing or whose sha256 differs from the
manifest. Each refusal is one `BodyxError` line naming the file, because a run that
fails an hour in on a bad shard wastes the hour.

Frames are streamed, never loaded: a shard is read a few rows at a time and only the
requested columns are decoded, so memory depends on the image size, not on the number of
frames. Shard formats are pluggable: a `FrameSource` per manifest `format`, registered in
`FRAME_SOURCES`. Parquet lives here; another format `X` lives in `bodyx_eval/dataset_X.py`
and registers itself on import (it is imported the first time a shard of that format is met).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar, Iterable, Iterator, Sequence

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from bodyx_eval.errors import BodyxError
from bodyx_eval.manifest import schema_problems

SCHEMA_MAJOR = 1

# The Parquet columns of the contract (docs/DATASET.md) and how each one is decoded.
IMAGE_COLUMNS = {
    # column: (channels, dtype) of the decoded array
    "left_rgb": (3, np.uint8),
    "right_rgb": (3, np.uint8),
    "left_depth": (1, np.uint16),
    "left_mask": (1, np.uint16),
    "right_mask": (1, np.uint16),
}
INT_COLUMNS = ("episode", "frame", "t_ns")
LIST_COLUMNS = ("joints", "base_pose", "T_world_left")
COLUMNS = INT_COLUMNS + LIST_COLUMNS + tuple(IMAGE_COLUMNS)

# Manifest keys a reader needs; `verify` checks the rest of the contract on top.
READER_KEYS = ("schema_version", "robot", "cameras", "shards")
MANIFEST_KEYS = ("schema_version", "generator", "config", "seed", "pybullet", "robot", "cameras", "shards", "totals")
CAMERA_KEYS = (
    "width",
    "height",
    "K",
    "baseline",
    "near",
    "far",
    "fov_y_deg",
    "depth_unit",
    "convention",
    "left_to_right",
)


# ----------------------------------------------------------------------------- decoding
def decode_image(column: str, data: bytes, where: str = "") -> np.ndarray:
    """PNG bytes of an image column -> array: RGB HxWx3 uint8, or HxW uint16 (depth mm, masks).

    cv2 decodes colour as BGR; the contract's images are RGB, so they are swapped here,
    once, for every frame source.
    """
    channels, dtype = IMAGE_COLUMNS[column]
    image = None
    if data:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise BodyxError(f"{where}: column '{column}' is not a decodable PNG")
    got_channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype != dtype or got_channels != channels:
        raise BodyxError(
            f"{where}: column '{column}' decodes to {got_channels}-channel {image.dtype}, "
            f"expected {channels}-channel {np.dtype(dtype).name} PNG"
        )
    if channels == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image


# ----------------------------------------------------------------------- frame sources
class FrameSource(ABC):
    """Reads the frames of one shard file, in frame order, decoding only what is asked.

    One instance per shard. `iter_frames` yields dicts with the requested columns plus
    `episode` and `frame` (cheap, and every consumer needs to know where a frame is from).
    Image columns named in `encoded` come back as PNG bytes instead of arrays: a consumer
    that only passes images on (the rerun viewer) then skips a decode and a re-encode.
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


FRAME_SOURCES: dict[str, type[FrameSource]] = {}


def register_frame_source(cls: type[FrameSource]) -> type[FrameSource]:
    """Class decorator: make `cls` the reader of shards whose manifest `format` is `cls.format`."""
    FRAME_SOURCES[cls.format] = cls
    return cls


def get_frame_source(fmt: str) -> type[FrameSource] | None:
    """The reader for a shard format; imports `bodyx_eval.dataset_<fmt>` on first use."""
    if fmt not in FRAME_SOURCES and fmt.isidentifier():
        try:
            importlib.import_module(f"bodyx_eval.dataset_{fmt}")
        except ModuleNotFoundError as exc:
            if exc.name != f"bodyx_eval.dataset_{fmt}":
                raise
    return FRAME_SOURCES.get(fmt)


@register_frame_source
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
        try:
            return pq.ParquetFile(
                self.path, pre_buffer=False, buffer_size=self.buffer_bytes, page_checksum_verification=True
            )
        except (OSError, pa.ArrowException) as exc:
            raise BodyxError(f"{self.path}: not a readable Parquet file ({_first_line(exc)})") from None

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
            except (OSError, pa.ArrowException) as exc:
                raise BodyxError(f"{self.path}: unreadable at row {row} ({_first_line(exc)})") from None

    def joints(self) -> np.ndarray:
        with self._open() as pf:
            self._check_columns(pf, ["joints"])
            try:
                table = pf.read(columns=["joints"])
            except (OSError, pa.ArrowException) as exc:
                raise BodyxError(f"{self.path}: unreadable joints column ({_first_line(exc)})") from None
        values = _column_values("joints", table.column("joints").combine_chunks())
        if values.shape[1:] != (self.n_joints,):
            raise BodyxError(
                f"{self.path}: joints has {values.shape[1:]} values per row, the manifest lists {self.n_joints} joints"
            )
        return values.astype(np.float64)

    @classmethod
    def check(cls, path: Path, shard: dict[str, Any], manifest: dict[str, Any]) -> list[str]:
        from bodyx_eval.verify import (
            check_parquet_shard,  # the contract's column checks live there
        )

        return check_parquet_shard(path, shard, manifest)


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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


# ------------------------------------------------------------------------------ manifest
def read_manifest(root: Path) -> dict[str, Any]:
    """The parsed manifest.json of a dataset directory, or one BodyxError line."""
    path = root / "manifest.json"
    if not root.is_dir():
        raise BodyxError(f"{root}: not a directory (expected a bodyx dataset directory)")
    if not path.is_file():
        raise BodyxError(f"{path}: missing; a directory without a manifest is not a (finished) dataset")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BodyxError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict):
        raise BodyxError(f"{path}: expected a JSON object at the top level")
    return manifest


def manifest_problems(manifest: dict[str, Any], path: Path, keys: Sequence[str] = READER_KEYS) -> list[str]:
    """Everything wrong with the manifest at `path` (empty = usable), one line each: the
    top-level `keys` present, a schema version this reader knows, and the typed schema
    (bodyx_eval.manifest: every field's type, every path inside the dataset)."""
    problems: list[str] = []
    missing = [k for k in keys if k not in manifest]
    if missing:
        problems.append(f"{path}: missing key(s) {', '.join(missing)}")
    version = manifest.get("schema_version")
    if version is not None:
        major = _schema_major(version)
        if major is None:
            problems.append(f'{path}: schema_version {version!r} is not "MAJOR.MINOR"')
        elif major > SCHEMA_MAJOR:
            problems.append(
                f"{path}: schema_version {version} is newer than this reader (major {SCHEMA_MAJOR}); upgrade bodyx"
            )
        elif major < SCHEMA_MAJOR:
            problems.append(
                f"{path}: schema_version {version} predates schema {SCHEMA_MAJOR}.x; regenerate the dataset"
            )
    problems += schema_problems(manifest, path.parent, path)
    cameras = manifest.get("cameras")
    if keys is MANIFEST_KEYS and isinstance(cameras, dict):   # what verify also requires of a finished dataset
        absent = [k for k in CAMERA_KEYS if k not in cameras]
        if absent:
            problems.append(f"{path}: cameras is missing {', '.join(absent)}")
    return problems


def _schema_major(version: Any) -> int | None:
    if not isinstance(version, str):
        return None
    major, dot, minor = version.partition(".")
    if not (dot and major.isdigit() and minor.isdigit()):
        return None
    return int(major)


def sha256_file(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


# ------------------------------------------------------------------------------- Dataset
class Dataset:
    """A validated dataset directory: metadata as properties, frames as a stream."""

    def __init__(self, root: Path, manifest: dict[str, Any], shards: list[dict[str, Any]]) -> None:
        self.root = root
        self.manifest = manifest
        self._shards = shards  # one per episode, in episode order, of the chosen formats

    @classmethod
    def open(cls, path: str | Path, verify_checksums: bool = True, prefer_format: str = "parquet") -> "Dataset":
        """Validate the manifest and every shard it lists; raise one BodyxError line on the first problem.

        Per episode the shard of `prefer_format` is used if there is one, else any other
        format with a registered reader.
        """
        root = Path(path)
        manifest = read_manifest(root)
        problems = manifest_problems(manifest, root / "manifest.json")
        if problems:
            raise BodyxError(problems[0])
        chosen = _choose_shards(manifest["shards"], prefer_format, root / "manifest.json")
        for shard in chosen:
            file = root / shard["path"]
            if not file.is_file():
                raise BodyxError(f"{file}: missing (listed in the manifest's shards)")
            if verify_checksums and sha256_file(file) != shard["sha256"]:
                raise BodyxError(f"{file}: sha256 differs from the manifest (the file was changed or is corrupt)")
        return cls(root, manifest, chosen)

    # --- metadata -------------------------------------------------------------------
    @property
    def name(self) -> str:
        """The directory's name as given (absolute, links not followed): a linked copy
        keeps its own name, the same one every table and report uses."""
        return Path(os.path.abspath(self.root)).name

    @property
    def cameras(self) -> dict[str, Any]:
        cameras = dict(self.manifest["cameras"])
        cameras["K"] = np.asarray(cameras["K"], dtype=np.float64).reshape(3, 3)
        return cameras

    @property
    def joint_names(self) -> list[str]:
        return [j["name"] for j in self.manifest["robot"]["joints"]]

    @property
    def parts(self) -> dict[int, dict[str, Any]]:
        return {int(k): dict(v) for k, v in sorted(self.manifest["robot"]["parts"].items(), key=lambda kv: int(kv[0]))}

    @property
    def episodes(self) -> list[int]:
        return [int(s["episode"]) for s in self._shards]

    @property
    def n_frames(self) -> int:
        return sum(int(s["rows"]) for s in self._shards)

    @property
    def shards(self) -> list[dict[str, Any]]:
        """The shard entries read, one per episode (the chosen format)."""
        return [dict(s) for s in self._shards]

    # --- data -----------------------------------------------------------------------
    def iter_frames(
        self,
        columns: Sequence[str],
        episodes: Iterable[int] | None = None,
        max_frames: int | None = None,
        encoded: Iterable[str] = (),
    ) -> Iterator[dict[str, Any]]:
        """Frames in (episode, frame) order, each a dict of the decoded `columns` plus
        `episode` and `frame`. Images: left_rgb/right_rgb HxWx3 uint8 RGB, left_depth HxW
        uint16 mm, masks HxW uint16; list columns: 1-D numpy arrays; ints: int.

        Image columns also named in `encoded` are PNG bytes instead (decoding them with
        `decode_image` gives exactly the array). From Parquet these are the stored bytes,
        not decoded or checked (the shard's sha256 was checked on open). From MCAP the
        colour images are the stored PNG bytes too, but depth and masks are stored raw,
        so they are PNG-encoded on read: ask for those encoded only if PNG is what you need.
        """
        unknown = [c for c in columns if c not in COLUMNS]
        if unknown:
            raise BodyxError(f"unknown column(s) {', '.join(unknown)}; valid: {', '.join(COLUMNS)}")
        encoded = frozenset(encoded)
        not_images = sorted(encoded - set(IMAGE_COLUMNS))
        if not_images:
            raise BodyxError(f"encoded: {', '.join(not_images)} not image column(s); valid: {', '.join(IMAGE_COLUMNS)}")
        not_asked = sorted(encoded - set(columns))
        if not_asked:
            raise BodyxError(f"encoded: column(s) {', '.join(not_asked)} not among the requested columns")
        n = 0
        for source in self._sources(episodes):
            for frame in source.iter_frames(columns, encoded):
                if max_frames is not None and n >= max_frames:
                    return
                n += 1
                yield frame

    def joints(self, episodes: Iterable[int] | None = None) -> np.ndarray:
        """(n_frames, N) float64 joint vectors, in iter_frames order; reads only the joints column."""
        parts = [source.joints() for source in self._sources(episodes)]
        return np.concatenate(parts) if parts else np.zeros((0, len(self.joint_names)))

    def _sources(self, episodes: Iterable[int] | None) -> list[FrameSource]:
        shards = self._shards
        if episodes is not None:
            wanted = set(int(e) for e in episodes)
            unknown = sorted(wanted - set(self.episodes))
            if unknown:
                raise BodyxError(f"{self.root}: no episode(s) {unknown}; the dataset has {self.episodes}")
            shards = [s for s in shards if int(s["episode"]) in wanted]
        n_joints = len(self.joint_names)
        return [get_frame_source(s["format"])(self.root / s["path"], s, n_joints) for s in shards]

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, episodes={len(self._shards)}, frames={self.n_frames})"


def _choose_shards(shards: list[dict[str, Any]], prefer_format: str, where: Path) -> list[dict[str, Any]]:
    """One shard per episode: the preferred format if listed, else one with a reader."""
    if get_frame_source(prefer_format) is None:
        raise BodyxError(f"no reader for shard format '{prefer_format}' (readers: {', '.join(sorted(FRAME_SOURCES))})")
    by_episode: dict[int, dict[str, dict[str, Any]]] = {}
    for shard in shards:
        by_episode.setdefault(int(shard["episode"]), {})[str(shard["format"])] = shard
    chosen = []
    for episode in sorted(by_episode):
        formats = by_episode[episode]
        order = [prefer_format] + sorted(f for f in formats if f != prefer_format)
        readable = [f for f in order if f in formats and get_frame_source(f) is not None]
        if not readable:
            raise BodyxError(
                f"{where}: episode {episode} has shards only in format(s) {', '.join(sorted(formats))}, "
                f"which bodyx_eval cannot read (readers: {', '.join(sorted(FRAME_SOURCES))})"
            )
        chosen.append(formats[readable[0]])
    return chosen
