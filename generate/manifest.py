"""manifest.json (written last) and .progress.json (the resume record), both atomic; and
what `--resume` may trust and remove in an output directory.

An earlier run's record is read through the shared schema (bodyx.schema.manifest), the
same one the evaluator opens a dataset with, so a damaged or hand-edited record is one
line naming its field before a single shard is kept.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path
from typing import Any

from bodyx.contract import DEFAULT_IMAGE_CODEC, MANIFEST_IMAGE_CODEC, SHARD_LAYOUT, dataset_schema_version
from bodyx.files import atomic_path
from bodyx.schema.manifest import read_record
from generate.lifecycle import LOCK
from generate.bullet import p

import generate
from generate import camera
from generate.config import GeneratorConfig, to_dict
from generate.robot import ARM_JOINTS, PARTS, RobotFiles, arm_limits

MANIFEST = "manifest.json"
PROGRESS = ".progress.json"
WRITE_PROBE = ".bodyx-write-test"   # generate.run.check_output's writability probe

# What a run writes into its output directory before its first resume record: the lock
# (generate.lifecycle), the probe, the assets (generate/assets.py: robot.urdf, meshes/,
# textures/), shards and their temporaries (generate/writers: `<name>.tmp`) and
# bodyx.files.atomic_path's temporaries (`.<name>.<pid>.tmp`).
OWNED_FILES = (LOCK, WRITE_PROBE, "robot.urdf")
ATOMIC_TMP = r"\..+\.[0-9]+\.tmp"
OWNED_DIRS = {
    "meshes": r"[A-Za-z0-9_]+\.obj",
    "textures": r"[A-Za-z0-9_]+\.png",
    **{subdir: rf"episode-[0-9]{{6}}{re.escape(suffix)}(\.tmp)?" for subdir, suffix in SHARD_LAYOUT.values()},
}


def read_resume_record(path: Path, root: Path) -> dict[str, Any]:
    """`path` (a manifest or a resume record in the dataset directory `root`) checked
    against the shared schema; InputError naming the file and its first bad field."""
    return read_record(path, "progress" if path.name == PROGRESS else "manifest", root)


def run_leftovers(out: Path) -> list[Path] | None:
    """Every entry of `out`, files before their directories, when each is a name a run
    writes itself (a run that failed before its first resume record leaves only these);
    None when anything else is there (a symlink included), which is not ours to remove."""
    found: list[Path] = []
    for entry in os.scandir(out):
        if entry.is_symlink():
            return None
        if entry.is_file() and (entry.name in OWNED_FILES or re.fullmatch(ATOMIC_TMP, entry.name)):
            found.append(Path(entry.path))
        elif entry.is_dir() and entry.name in OWNED_DIRS:
            for sub in os.scandir(entry.path):
                if sub.is_symlink() or not sub.is_file() or not (
                        re.fullmatch(OWNED_DIRS[entry.name], sub.name) or re.fullmatch(ATOMIC_TMP, sub.name)):
                    return None
                found.append(Path(sub.path))
            found.append(Path(entry.path))
        else:
            return None
    return found


def links_outside(out: Path) -> list[tuple[Path, Path]]:
    """Symlinks in `out` (its entries and theirs, one level down) that resolve outside
    it, with their targets: a run writing through one would write outside --out."""
    root = out.resolve()
    found = []
    for entry in os.scandir(out):
        paths = [Path(entry.path)]
        if not entry.is_symlink() and entry.is_dir():
            paths += [Path(sub.path) for sub in os.scandir(entry.path)]
        for path in paths:
            if path.is_symlink():
                try:
                    target = path.resolve()
                except (OSError, RuntimeError):   # a loop: nothing can be written through it either
                    target = Path(os.readlink(path))
                if not target.is_relative_to(root):
                    found.append((path, target))
    return found


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temporary file, fsync, then rename over `path`. Strict JSON: a
    non-finite number (Infinity/NaN, which other readers reject) raises instead."""
    text = json.dumps(data, indent=2, allow_nan=False)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write(text)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())


def config_hash(cfg: GeneratorConfig) -> str:
    """Identity of what a run produces: every config field except how it is executed."""
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()


def header(cfg: GeneratorConfig, robot: RobotFiles, joint_names: list[str], renderer: str,
           textures: dict) -> dict[str, Any]:
    """Everything in the manifest except shards and totals (also given to shard writers).
    A PNG dataset has no `image_codec` key and its schema version stays the one before
    codecs (`dataset_schema_version`), so its manifest and shard bytes are as before."""
    r = cfg.robot
    limits = {"head_pan": r.pan_range, "head_tilt": r.tilt_range}
    limits.update(dict(zip(ARM_JOINTS, arm_limits(cfg))))
    cam = cfg.camera
    codec = {} if cfg.image_codec == DEFAULT_IMAGE_CODEC else {MANIFEST_IMAGE_CODEC: cfg.image_codec}
    return {
        "schema_version": dataset_schema_version(cfg.image_codec),
        **codec,
        "generator": {"name": "bodyx-generate", "version": generate.__version__},
        "config": to_dict(cfg),
        "config_sha256": config_hash(cfg),
        "seed": cfg.seed,
        "pybullet": {"version": _pybullet_version(), "renderer": renderer},
        "robot": {
            "urdf": "robot.urdf",
            "urdf_sha256": robot.sha256,
            "joints": [{"name": n, "lower": float(limits[n][0]), "upper": float(limits[n][1])} for n in joint_names],
            "parts": {str(k): v for k, v in PARTS.items()},
            "textures": textures,
        },
        "cameras": {
            "width": cam.width, "height": cam.height,
            "K": camera.intrinsics(cam).tolist(),
            "baseline": cam.baseline, "near": cam.near, "far": cam.far, "fov_y_deg": cam.fov_y_deg,
            "depth_unit": "mm", "convention": "OpenCV",
            "left_to_right": [cam.baseline, 0.0, 0.0],
        },
    }


def _pybullet_version() -> str:
    from importlib.metadata import version

    try:
        return version("pybullet")
    except Exception:  # pragma: no cover - pybullet always has metadata when installed by pip
        return str(p.getAPIVersion())
