"""manifest.json (written last) and .progress.json (the resume record), both atomic."""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from bodyx.contract import SCHEMA_VERSION
from bodyx.files import atomic_path
from generate.bullet import p

import generate
from generate import camera
from generate.config import GeneratorConfig, to_dict
from generate.robot import ARM_JOINTS, PARTS, RobotFiles, arm_limits

MANIFEST = "manifest.json"
PROGRESS = ".progress.json"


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
    """Everything in the manifest except shards and totals (also given to shard writers)."""
    r = cfg.robot
    limits = {"head_pan": r.pan_range, "head_tilt": r.tilt_range}
    limits.update(dict(zip(ARM_JOINTS, arm_limits(cfg))))
    cam = cfg.camera
    return {
        "schema_version": SCHEMA_VERSION,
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
