"""The manifest's typed schema (docs/DATASET.md), checked once where a dataset is opened
or verified: every field a reader relies on has a declared type, so a wrong one is one
line naming the field and what was expected, before anything else is read.

Paths in the manifest (shards, the URDF, the textures) must stay inside the dataset:
relative, without `..`, and not resolving through a symlink to outside the dataset
directory. A manifest is data that may come from anywhere; a path that leaves the
dataset would make `verify` or a reader open (and report on) files it was never given.

Strict types: a JSON string is not a number and `true` is not an integer, so a
generator bug that writes `"0.07"` is caught rather than coerced. Unknown keys are
allowed (a newer minor version may add some).
"""
from __future__ import annotations

import json
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    ValidationError,
    ValidationInfo,
    field_validator,
)


def path_problem(root: Path, value: Any) -> str | None:
    """None when `value` names a file inside the dataset directory `root`, else why not."""
    if not isinstance(value, str) or not value:
        return f"expected a relative path inside the dataset, got {_show(value)}"
    rel = PurePosixPath(value)
    if rel.is_absolute() or PureWindowsPath(value).drive or PureWindowsPath(value).root:
        return f"{value!r} is absolute; expected a path relative to the dataset directory"
    if ".." in rel.parts:
        return f"{value!r} contains '..'; expected a path inside the dataset directory"
    real = (root / rel).resolve()
    if not real.is_relative_to(root.resolve()):
        return f"{value!r} resolves to {real}, outside the dataset directory (through a symlink)"
    return None


def _inside(value: str, info: ValidationInfo) -> str:
    root = (info.context or {}).get("root")
    problem = path_problem(Path(root), value) if root is not None else None
    if problem:
        raise ValueError(problem)
    return value


DatasetPath = Annotated[str, Field(min_length=1), AfterValidator(_inside)]


class _Model(BaseModel):
    model_config = ConfigDict(strict=True, extra="allow")


class Joint(_Model):
    name: str
    lower: float
    upper: float


class Part(_Model):
    name: str
    texture: str


class Texture(_Model):
    file: DatasetPath


class Robot(_Model):
    joints: list[Joint] = Field(min_length=1)
    parts: dict[str, Part] = Field(min_length=1)
    urdf: DatasetPath | None = None
    textures: dict[str, Texture] = Field(default_factory=dict)

    @field_validator("parts")
    @classmethod
    def _mask_values(cls, parts: dict[str, Part]) -> dict[str, Part]:
        bad = [k for k in parts if not (k.isdigit() and int(k) > 0)]
        if bad:
            raise ValueError(f"keys must be the positive mask values (\"1\", \"2\", ...), got {bad[0]!r}")
        return parts


class Cameras(_Model):
    width: PositiveInt
    height: PositiveInt
    K: list[Annotated[list[float], Field(min_length=3, max_length=3)]] = Field(min_length=3, max_length=3)
    baseline: PositiveFloat


class Shard(_Model):
    path: DatasetPath
    format: str = Field(min_length=1)
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    bytes: NonNegativeInt
    rows: NonNegativeInt
    episode: NonNegativeInt


class Manifest(_Model):
    schema_version: str
    robot: Robot
    cameras: Cameras
    shards: list[Shard] = Field(min_length=1)


def schema_problems(manifest: dict[str, Any], root: Path, where: Path) -> list[str]:
    """One line per field of `manifest` that breaks the schema, naming it (`cameras.height`,
    `shards[3].path`) and what was expected. Absent top-level keys are left to the
    caller, which names every missing key at once."""
    try:
        Manifest.model_validate(manifest, context={"root": root})
    except ValidationError as exc:
        return [f"{where}: {_field(e['loc'])}: {_expected(e)}" for e in exc.errors()
                if not (e["type"] == "missing" and len(e["loc"]) == 1)]
    return []


def _field(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _expected(error: dict[str, Any]) -> str:
    """pydantic's message as "expected ..., got <the JSON value>"."""
    if error["type"] == "missing":
        return "missing"
    if error["type"] == "value_error":       # ours: the message names the value already
        return error["msg"].removeprefix("Value error, ")
    if error["type"] in ("dict_type", "model_type", "model_attributes_type"):
        message = "expected an object"
    else:
        message = error["msg"].replace("Input should be ", "expected ")
    return f"{message}, got {_show(error.get('input'))}"


def _show(value: Any) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
