"""manifest.json and the generator's resume record (`.progress.json`), one schema for both
halves: the evaluator opens and verifies a dataset through it, the generator reads an
earlier run's record through it before `--resume` keeps a single shard.

Every field a reader or a resuming run relies on has a declared type and a bounded,
sensible range, so a wrong one is one line naming the field and what was expected
(`cameras.K[0][0]`, `shards[3].path`) before any shard is opened:

- numbers are finite and bounded: the camera mirrors the generator's own validation
  (bodyx.schema.config: baseline 0.005..1 m, 0 < near < far <= 65 m, fov
  5..150 degrees), K is a pinhole intrinsic matrix, byte counts fit a JSON number;
- `schema_version` is "MAJOR.MINOR" in ASCII digits (`"².0"` is text, not a version);
- a shard's `path` is exactly `bodyx.contract.shard_path(format, episode)`: one rule that
  refuses absolute, `..`, misplaced and (with the dataset root as context) symlinked
  paths, so no reader or resuming run opens a file the dataset was never given;
- a shard's `format` is a name `shard_path` can place (lower-case letters, digits, `_`,
  `-`): any such format is a valid dataset format, since a dataset written by a plugin
  writer stays readable in its other formats; whether a reader exists for it is the
  reader's question (`bodyx_eval.readers`), so the shared core imports no evaluator code;
- shards agree with the rest of the record: episodes within `totals.episodes` and
  `config.episodes`, rows at most `config.frames_per_episode`, no (episode, format) twice.

Strict types: a JSON string is not a number and `true` is not an integer, so a
generator bug that writes `"0.07"` is caught rather than coerced. Unknown keys are
allowed (a newer minor version may add some).
"""
from __future__ import annotations

import json
import re
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, ValidationError, ValidationInfo, field_validator

from bodyx.contract import MANIFEST_KEYS, READER_KEYS, shard_path
from bodyx.errors import InputError
from bodyx.schema import FiniteFloat, StrictModel, expected, field_name, show

SCHEMA_VERSION_PATTERN = r"^[0-9]+\.[0-9]+$"      # ASCII digits: str.isdigit() also takes "²"
FORMAT_PATTERN = r"^[a-z0-9][a-z0-9_-]{0,31}$"   # a format names a directory and a file suffix
SHA256_PATTERN = r"^[0-9a-f]{64}$"
MAX_EPISODES = 100_000              # bodyx.schema.config: episodes in 1..100000
MAX_FRAMES_PER_EPISODE = 1_000_000  # and frames_per_episode in 1..1000000
MAX_BYTES = 2**53                   # the largest integer every JSON reader holds exactly
MAX_FOCAL_PX = 1e6
MAX_IMAGE_PX = 65_535
MAX_RECORD_BYTES = 2**30            # 100000 episodes of a few formats need well under 100 MB
SEED_MAX = 2**32 - 1                # bodyx.cli.SEED_MAX (numpy's SeedSequence range)
PROGRESS_KEYS = ("schema_version", "generator", "config", "config_sha256", "seed", "pybullet", "robot",
                 "cameras", "episodes")


# ------------------------------------------------------------------------------ paths
def path_problem(root: Path, value: Any) -> str | None:
    """None when `value` names a file inside the dataset directory `root`, else why not."""
    if not isinstance(value, str) or not value:
        return f"expected a relative path inside the dataset, got {show(value)}"
    if "\x00" in value:
        return f"{show(value)} holds a NUL character; expected a path inside the dataset directory"
    rel = PurePosixPath(value)
    if rel.is_absolute() or PureWindowsPath(value).drive or PureWindowsPath(value).root:
        return f"{value!r} is absolute; expected a path relative to the dataset directory"
    if ".." in rel.parts:
        return f"{value!r} contains '..'; expected a path inside the dataset directory"
    try:
        real = (root / rel).resolve()
    except (OSError, RuntimeError) as exc:   # a symlink loop
        return f"{value!r} cannot be resolved ({exc})"
    if not real.is_relative_to(root.resolve()):
        return f"{value!r} resolves to {real}, outside the dataset directory (through a symlink)"
    return None


def _inside(value: str, info: ValidationInfo) -> str:
    root = (info.context or {}).get("root")
    problem = path_problem(Path(root), value) if root is not None else None
    if problem:
        raise ValueError(problem)
    return value


def _matching(pattern: str, what: str) -> AfterValidator:
    """A string check whose message says what is expected in words, not as a regex."""
    def check(value: str) -> str:
        if not re.fullmatch(pattern.strip("^$"), value):
            raise ValueError(f"expected {what}, got {show(value)}")
        return value
    return AfterValidator(check)


DatasetPath = Annotated[str, Field(min_length=1), AfterValidator(_inside)]
Sha256 = Annotated[str, _matching(SHA256_PATTERN, "a sha256 (64 lower-case hex digits)")]
FormatName = Annotated[str, _matching(FORMAT_PATTERN, 'a shard format name (lower-case letters, digits, "_", "-"; '
                                                      'like "parquet")')]
SchemaVersion = Annotated[str, _matching(SCHEMA_VERSION_PATTERN, '"MAJOR.MINOR" in ASCII digits, like "1.0"')]
EpisodeNumber = Annotated[int, Field(ge=0, lt=MAX_EPISODES)]


def _episode_keys(value: dict[str, Any], what: str) -> dict[str, Any]:
    bad = [k for k in value if not re.fullmatch(r"0|[1-9][0-9]{0,5}", k) or int(k) >= MAX_EPISODES]
    if bad:
        raise ValueError(f"keys must be episode numbers (\"0\", \"1\", ...) below {MAX_EPISODES}{what}, "
                         f"got {show(bad[0])}")
    return value


def schema_major(version: Any) -> int | None:
    """The major number of a "MAJOR.MINOR" version in ASCII digits, else None."""
    if isinstance(version, str) and re.fullmatch(SCHEMA_VERSION_PATTERN.strip("^$"), version):
        return int(version.partition(".")[0])
    return None


# ------------------------------------------------------------------------------ models
class Joint(StrictModel):
    name: str
    lower: FiniteFloat
    upper: FiniteFloat


class Part(StrictModel):
    name: str
    texture: str


class Texture(StrictModel):
    file: DatasetPath


class Robot(StrictModel):
    joints: list[Joint] = Field(min_length=1, max_length=1000)
    parts: dict[str, Part] = Field(min_length=1)
    urdf: DatasetPath | None = None
    urdf_sha256: Sha256 | None = None
    textures: dict[str, Texture] = Field(default_factory=dict)

    @field_validator("parts")
    @classmethod
    def _mask_values(cls, parts: dict[str, Part]) -> dict[str, Part]:
        # mask pixels are uint16: a part's key is its value, 1..65535
        bad = [k for k in parts if not re.fullmatch(r"[1-9][0-9]{0,4}", k) or int(k) > 65_535]
        if bad:
            raise ValueError(f"keys must be the positive mask values (\"1\", \"2\", ... up to 65535), got {bad[0]!r}")
        return parts


class Cameras(StrictModel):
    width: int = Field(ge=1, le=MAX_IMAGE_PX)
    height: int = Field(ge=1, le=MAX_IMAGE_PX)
    K: list[Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]] = Field(min_length=3, max_length=3)
    baseline: FiniteFloat = Field(ge=0.005, le=1.0)
    near: Annotated[FiniteFloat, Field(gt=0.0, lt=65.0)] | None = None
    far: Annotated[FiniteFloat, Field(gt=0.0, le=65.0)] | None = None
    fov_y_deg: Annotated[FiniteFloat, Field(ge=5.0, le=150.0)] | None = None
    depth_unit: str | None = None
    convention: str | None = None
    left_to_right: list[FiniteFloat] | None = Field(default=None, min_length=3, max_length=3)

    @field_validator("K")
    @classmethod
    def _pinhole(cls, K: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        (fx, s, cx), (z0, fy, cy), last = K
        width, height = info.data.get("width"), info.data.get("height")
        ok = (s == 0 and z0 == 0 and last == [0, 0, 1] and 0 < fx <= MAX_FOCAL_PX and 0 < fy <= MAX_FOCAL_PX
              and (width is None or 0 <= cx < width) and (height is None or 0 <= cy < height))
        if not ok:
            raise ValueError(f"expected a pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with "
                             f"0 < fx, fy <= {MAX_FOCAL_PX:g} px, cx in [0, width), cy in [0, height), got {show(K)}")
        return K

    @field_validator("far")
    @classmethod
    def _beyond_near(cls, far: float | None, info: ValidationInfo) -> float | None:
        near = info.data.get("near")
        if far is not None and near is not None and not near < far:
            raise ValueError(f"expected metres with 0 < near < far <= 65 (near is {near:g}), got {show(far)}")
        return far


class Shard(StrictModel):
    # episode and format first: the path is checked against them
    episode: EpisodeNumber
    format: FormatName
    path: str
    sha256: Sha256
    bytes: int = Field(ge=0, le=MAX_BYTES)
    rows: int = Field(ge=0, le=MAX_FRAMES_PER_EPISODE)

    @field_validator("path")
    @classmethod
    def _the_contracts_place(cls, path: str, info: ValidationInfo) -> str:
        _inside(path, info)
        fmt, episode = info.data.get("format"), info.data.get("episode")
        if fmt is not None and episode is not None and path != shard_path(fmt, episode):
            raise ValueError(f"expected {shard_path(fmt, episode)!r} (the contract's place for the {fmt} shard "
                             f"of episode {episode}), got {show(path)}")
        return path


class Generator(StrictModel):
    name: str
    version: str


class PyBullet(StrictModel):
    version: str
    renderer: str


class Config(StrictModel):
    """The generator config as the manifest records it: the fields a reader of the
    record relies on (the whole config is bodyx.schema.config's)."""

    seed: int = Field(ge=0, le=SEED_MAX)
    episodes: int = Field(ge=1, le=MAX_EPISODES)
    frames_per_episode: int = Field(ge=1, le=MAX_FRAMES_PER_EPISODE)
    formats: list[FormatName] = Field(min_length=1)


class Totals(StrictModel):
    episodes: int = Field(ge=0, le=MAX_EPISODES)
    frames: int = Field(ge=0, le=MAX_EPISODES * MAX_FRAMES_PER_EPISODE)
    bytes: int = Field(ge=0, le=MAX_BYTES)
    body_at_centre_share: FiniteFloat = Field(ge=0.0, le=1.0)
    per_episode_body_at_centre: dict[str, Annotated[int, Field(ge=0, le=MAX_FRAMES_PER_EPISODE)]]
    seconds: FiniteFloat = Field(ge=0.0)

    @field_validator("per_episode_body_at_centre")
    @classmethod
    def _episode_numbers(cls, value: dict[str, int]) -> dict[str, int]:
        return _episode_keys(value, "")


class _Header(StrictModel):
    schema_version: SchemaVersion
    generator: Generator
    config: Config
    config_sha256: Sha256 | None = None
    seed: int = Field(ge=0, le=SEED_MAX)
    pybullet: PyBullet
    robot: Robot
    cameras: Cameras


class Manifest(_Header):
    """manifest.json. Every top-level key of a finished dataset is required here;
    `schema_problems` leaves absent ones to the caller (a reader needs only READER_KEYS)."""

    shards: list[Shard] = Field(min_length=1)
    totals: Totals


class EpisodeRecord(StrictModel):
    shards: list[Shard]
    frames: int = Field(ge=0, le=MAX_FRAMES_PER_EPISODE)
    body_at_centre: int = Field(ge=0, le=MAX_FRAMES_PER_EPISODE)


class Progress(_Header):
    """`.progress.json`: the manifest's header and every finished episode's shards."""

    config_sha256: Sha256
    episodes: dict[str, EpisodeRecord]

    @field_validator("episodes")
    @classmethod
    def _episode_numbers(cls, value: dict[str, EpisodeRecord]) -> dict[str, EpisodeRecord]:
        return _episode_keys(value, "")


# --------------------------------------------------------------------------- problems
def _agreement(data: dict[str, Any]) -> list[str]:
    """What a schema-valid record says against itself: shards beyond the episodes the
    record counts or longer than an episode, an (episode, format) listed twice, an
    episode's shards filed under another episode's key."""
    config = data.get("config") or {}
    totals = data.get("totals") or {}
    limits = [(n, f"totals.episodes is {n}") for n in [totals.get("episodes")] if n is not None]
    limits += [(n, f"config.episodes is {n}") for n in [config.get("episodes")] if n is not None]
    most = config.get("frames_per_episode")
    if "episodes" in data:
        listed = [(f"episodes.{k}.shards[{i}]", s, int(k)) for k, e in data["episodes"].items()
                  for i, s in enumerate(e["shards"])]
    else:
        listed = [(f"shards[{i}]", s, None) for i, s in enumerate(data.get("shards") or [])]
    out: list[str] = []
    seen: dict[tuple[int, str], str] = {}
    for where, shard, key in listed:
        episode, fmt = shard["episode"], shard["format"]
        for n, why in limits:
            if episode >= n:
                out.append(f"{where}.episode: expected 0..{n - 1} ({why}), got {episode}")
        if key is not None and episode != key:
            out.append(f"{where}.episode: expected {key} (the episode it is listed under), got {episode}")
        if most is not None and shard["rows"] > most:
            out.append(f"{where}.rows: expected at most {most} (config.frames_per_episode), got {shard['rows']}")
        if (episode, fmt) in seen:
            out.append(f"{where}: episode {episode} already has a {fmt} shard ({seen[episode, fmt]})")
        seen.setdefault((episode, fmt), where)
    return out


def record_problems(data: Any, root: Path | None, kind: Literal["manifest", "progress"] = "manifest",
                    required: bool = True) -> list[str]:
    """One line per field of a manifest (`kind` "manifest") or resume record ("progress")
    that breaks the schema, naming it and what was expected; `root` (the dataset
    directory) also checks that paths stay inside it. With `required` False, absent
    top-level keys are not reported (a caller that names them all at once does)."""
    if not isinstance(data, dict):
        return [f"(top level): expected a JSON object, got {show(data)}"]
    model = Manifest if kind == "manifest" else Progress
    try:
        model.model_validate(data, context={"root": root})
    except ValidationError as exc:
        errors = [e for e in exc.errors() if required or not (e["type"] == "missing" and len(e["loc"]) == 1)]
        return [f"{field_name(e['loc'])}: {expected(e)}" for e in errors]
    return _agreement(data)


def schema_problems(manifest: dict[str, Any], root: Path, where: Path) -> list[str]:
    """One line per field of `manifest` that breaks the schema, each prefixed by `where`.
    Absent top-level keys are left to the caller, which names every missing key at once."""
    return [f"{where}: {line}" for line in record_problems(manifest, root, "manifest", required=False)]


def read_record(path: Path, kind: Literal["manifest", "progress"], root: Path) -> dict[str, Any]:
    """The record at `path`, checked against the schema; InputError (one line naming the
    file and the first problem) when it is not UTF-8 JSON or breaks the schema."""
    if not path.is_file():   # a directory, a FIFO (reading it would wait forever), a device
        raise InputError(f"'{path}' is not a regular file; expected a JSON {kind} record")
    if path.stat().st_size > MAX_RECORD_BYTES:
        raise InputError(f"'{path}' is {path.stat().st_size} bytes; a {kind} record is at most {MAX_RECORD_BYTES}")
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise InputError(f"'{path}' is not UTF-8 text (byte {exc.start}); expected a JSON {kind} record") from None
    except ValueError as exc:   # JSONDecodeError, or an integer of more than 4300 digits
        raise InputError(f"'{path}' is not valid JSON ({str(exc).partition(';')[0]})") from None
    except RecursionError:
        raise InputError(f"'{path}' is not a JSON {kind} record (nested too deeply)") from None
    found = record_problems(data, root, kind)
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise InputError(f"'{path}': {found[0]}{more}")
    return data


__all__ = ["MANIFEST_KEYS", "PROGRESS_KEYS", "READER_KEYS", "Manifest", "Progress", "path_problem",
           "read_record", "record_problems", "schema_major", "schema_problems"]
