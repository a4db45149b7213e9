"""Open a bodyx dataset directory (docs/DATASET.md) and stream its frames.

`Dataset.open` refuses anything it cannot trust before a single frame is read: a missing
or newer-major manifest, a shard that is missing or whose sha256 differs from the
manifest. Each refusal is one `BodyxError` line naming the file, because a run that
fails an hour in on a bad shard wastes the hour.

Frames are streamed, never loaded: a shard is read a few rows at a time and only the
requested columns are decoded, so memory depends on the image size, not on the number of
frames. How a shard file is read is its format's reader's job (`bodyx_eval/readers/`);
this module knows the manifest and which shard serves which episode.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from bodyx.contract import CAMERA_KEYS, COLUMN_NAMES, IMAGE_COLUMNS, MANIFEST_KEYS, READER_KEYS, SCHEMA_MAJOR
from bodyx.files import sha256_file
from bodyx_eval.errors import BodyxError
from bodyx.schema.manifest import schema_major, schema_problems
from bodyx_eval.readers import FrameSource, get_frame_source, reader_formats
from bodyx_eval.readers.base import ImageContract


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
    except (ValueError, RecursionError) as exc:   # not UTF-8, not JSON, a 4300+ digit integer, nested too deeply
        raise BodyxError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict):
        raise BodyxError(f"{path}: expected a JSON object at the top level")
    return manifest


def manifest_problems(manifest: dict[str, Any], path: Path, keys: Sequence[str] = READER_KEYS) -> list[str]:
    """Everything wrong with the manifest at `path` (empty = usable), one line each: the
    top-level `keys` present, a schema version this reader knows, and the typed schema
    (bodyx.schema.manifest: every field's type, every path inside the dataset)."""
    problems: list[str] = []
    missing = [k for k in keys if k not in manifest]
    if missing:
        problems.append(f"{path}: missing key(s) {', '.join(missing)}")
    version = manifest.get("schema_version")
    if version is not None:
        major = schema_major(version)   # ASCII digits: "².0" is no version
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

        Every row's episode is checked against the manifest's shard entry and every decoded
        image against the contract (codec, the cameras' size, dtype, channels, mask values:
        0 and the robot.parts keys) by the shard's reader as it decodes; a frame that fails
        is one BodyxError line naming the shard, episode, frame and column.

        Image columns also named in `encoded` are PNG bytes instead (decoding them with
        `decode_image` gives exactly the array). From Parquet these are the stored bytes,
        checked as far as their PNG header goes (signature, size, bit depth, channels),
        not decoded (so mask values are not seen). From MCAP the
        colour images are the stored PNG bytes too, but depth and masks are stored raw,
        so they are PNG-encoded on read: ask for those encoded only if PNG is what you need.
        """
        unknown = [c for c in columns if c not in COLUMN_NAMES]
        if unknown:
            raise BodyxError(f"unknown column(s) {', '.join(unknown)}; valid: {', '.join(COLUMN_NAMES)}")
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
        images = ImageContract.from_manifest(self.manifest)   # every reader checks every image against it
        return [get_frame_source(s["format"])(self.root / s["path"], s, n_joints, images) for s in shards]

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, episodes={len(self._shards)}, frames={self.n_frames})"


def _choose_shards(shards: list[dict[str, Any]], prefer_format: str, where: Path) -> list[dict[str, Any]]:
    """One shard per episode: the preferred format if listed, else one with a reader."""
    if get_frame_source(prefer_format) is None:
        raise BodyxError(f"no reader for shard format '{prefer_format}' (readers: {', '.join(reader_formats())})")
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
                f"which bodyx_eval cannot read (readers: {', '.join(reader_formats())})"
            )
        chosen.append(formats[readable[0]])
    return chosen
