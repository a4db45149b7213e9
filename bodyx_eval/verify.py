"""Check a dataset directory against its contract (docs/DATASET.md), collecting every problem.

`Dataset.open` stops at the first problem because a run cannot continue; `verify_dataset`
goes on and lists them all, because someone repairing a dataset wants the whole list.

Without `deep`, a shard's images are decoded on its first row only (CHECKED says what is
checked); `deep` is the reader's `deep_check`: every column of every row read with its
checksums (Parquet pages; every MCAP record in order through mcap's StreamReader, every
message decoded), each row's episode, and every image decoded and checked against the
contract exactly as the readers check it on every read. That reads the whole dataset.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path
from xml.etree import ElementTree
from typing import Any

from tqdm import tqdm

from bodyx.contract import (IMAGE_CODECS, IMAGE_CODECS_SINCE, MANIFEST_IMAGE_CODEC, MANIFEST_KEYS, PNG_CODEC,
                            SCHEMA_MAJOR, manifest_image_codec)
from bodyx.files import sha256_file
from bodyx_eval.dataset import manifest_problems, read_manifest
from bodyx_eval.errors import BodyxError
from bodyx.schema.manifest import path_problem, schema_problems
from bodyx_eval.readers import get_frame_source

CHECKED = ("the manifest's keys, schema version, shard list and totals; every shard's size, sha256, "
           "columns and types, schema metadata, row count, episode/frame order; the images of each "
           "shard's first row (the manifest's image codec, size, dtype, channels, mask values), an MCAP shard's colour-coded "
           "masks against its exact masks there and its time base on every frame; robot.urdf's sha256")
DEEP_CHECKED = ("and every column of every row with its checksums (Parquet pages; every MCAP record, "
                "every message decoded), each row's episode, every image's codec, size, dtype, channels "
                "and mask values, every MCAP colour-coded mask")
MAX_DEEP_PROBLEMS = 10   # per shard: a systematically broken shard does not flood the list


def verify_dataset(path: str | Path, progress: bool = False, deep: bool = False) -> list[str]:
    """Every problem found (one line each, naming the file); an empty list means the
    dataset is sound as far as CHECKED (and with `deep`, DEEP_CHECKED) goes."""
    root = Path(path)
    try:
        manifest = read_manifest(root)
    except BodyxError as exc:
        return [str(exc)]
    manifest_path = root / "manifest.json"
    problems = manifest_problems(manifest, manifest_path, MANIFEST_KEYS)
    if schema_problems(manifest, root, manifest_path):
        return problems   # the files are read only through a manifest that holds its types and paths
    version = manifest.get("schema_version")
    if (
        not isinstance(version, str)
        or not version.partition(".")[0].isdigit()
        or int(version.partition(".")[0]) != SCHEMA_MAJOR
    ):
        return problems  # nothing else can be interpreted under an unknown schema
    codec = _codec_problems(manifest, manifest_path)
    if codec:
        return problems + codec   # no image can be decoded under an unknown codec
    shards = manifest.get("shards")
    if isinstance(shards, list):
        shards = [s for s in shards if isinstance(s, dict) and all(k in s for k in ("path", "format", "episode"))]
        problems += _check_shard_list(shards, manifest, manifest_path)
        for shard in tqdm(shards, desc="verify", unit="shard", file=sys.stderr, disable=not progress):
            problems += _check_shard(root, shard, manifest, deep)
    problems += _check_robot_files(root, manifest, manifest_path)
    return problems


def _codec_problems(manifest: dict[str, Any], where: Path) -> list[str]:
    """The manifest's `image_codec`: one the contract knows, and only in a schema version
    that has it (a 1.1 dataset is PNG, whatever a hand-edited key says)."""
    codec = manifest_image_codec(manifest)
    if codec not in IMAGE_CODECS:
        return [f"{where}: {MANIFEST_IMAGE_CODEC}: expected one of {', '.join(IMAGE_CODECS)}, got {codec!r}"]
    minor = manifest["schema_version"].partition(".")[2]
    if codec != PNG_CODEC and int(minor) < int(IMAGE_CODECS_SINCE.partition(".")[2]):
        return [f"{where}: {MANIFEST_IMAGE_CODEC} {codec} needs schema_version {IMAGE_CODECS_SINCE} or later, "
                f"got {manifest['schema_version']}"]
    return []


def _check_shard_list(shards: list[dict[str, Any]], manifest: dict[str, Any], where: Path) -> list[str]:
    problems = []
    for p, n in Counter(s["path"] for s in shards).items():
        if n > 1:
            problems.append(f"{where}: shard path {p} is listed {n} times")
    for (episode, fmt), n in Counter((s["episode"], s["format"]) for s in shards).items():
        if n > 1:
            problems.append(f"{where}: episode {episode} has {n} shards in format {fmt}")
    totals = manifest.get("totals")
    if isinstance(totals, dict):
        episodes = {s["episode"] for s in shards}
        if totals.get("episodes") != len(episodes):
            problems.append(f"{where}: totals.episodes is {totals.get('episodes')}, the shards cover {len(episodes)}")
        for fmt in sorted({s["format"] for s in shards}):
            rows = sum(int(s.get("rows", 0)) for s in shards if s["format"] == fmt)
            if totals.get("frames") != rows:
                problems.append(f"{where}: totals.frames is {totals.get('frames')}, the {fmt} shards hold {rows} rows")
    return problems


def _check_shard(root: Path, shard: dict[str, Any], manifest: dict[str, Any], deep: bool = False) -> list[str]:
    file = root / shard["path"]
    if not file.is_file():
        return [f"{file}: missing (listed in the manifest's shards)"]
    problems = []
    if "bytes" in shard and file.stat().st_size != shard["bytes"]:
        problems.append(f"{file}: {file.stat().st_size} bytes, the manifest says {shard['bytes']}")
    if "sha256" in shard and sha256_file(file) != shard["sha256"]:
        problems.append(f"{file}: sha256 differs from the manifest (the file was changed or is corrupt)")
    source = get_frame_source(str(shard["format"]))
    if source is None:
        problems.append(f"{file}: no reader for shard format '{shard['format']}'")
    else:
        problems += source.check(file, shard, manifest)
        if deep and not problems:
            problems += source.deep_check(file, shard, manifest, MAX_DEEP_PROBLEMS)
    return problems


def _check_robot_files(root: Path, manifest: dict[str, Any], where: Path) -> list[str]:
    robot = manifest.get("robot")
    if not isinstance(robot, dict) or "urdf" not in robot:
        return [f"{where}: robot.urdf is missing"]
    urdf = root / str(robot["urdf"])
    if not urdf.is_file():
        return [f"{urdf}: missing (robot.urdf in the manifest)"]
    if robot.get("urdf_sha256") != sha256_file(urdf):
        return [f"{urdf}: sha256 differs from robot.urdf_sha256 in the manifest"]
    return urdf_problems(root, urdf)


def urdf_problems(root: Path, urdf: Path) -> list[str]:
    """The URDF's mesh files must lie inside the dataset too (a simulator loading it
    would otherwise read files the dataset was never given), one line each."""
    try:
        tree = ElementTree.parse(urdf)
    except (ElementTree.ParseError, OSError) as exc:
        return [f"{urdf}: not a readable URDF ({exc})"]
    problems = []
    for mesh in tree.iter("mesh"):
        name = mesh.get("filename", "")
        problem = path_problem(urdf.parent, name)   # urdf.parent lies inside root
        if problem:
            problems.append(f"{urdf}: mesh filename {problem}")
    return problems
