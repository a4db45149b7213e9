"""What a dataset is, independent of the folder it sits in: the identity a report records.

A report (`run.json`, `dense.json`) names each dataset by its folder, which a copy or a
move changes; the viewer needs to find a dataset's results wherever it lies, and to
refuse another dataset that happens to have the same folder name. Two digests, from the
manifest alone (cheap: no shard is read):

    shards  every shard's path and sha256: the same frames, byte for byte
    config  the resolved generator config and the seed: the same recipe (a dataset
            rendered again, or with other shard formats, has other shards but this)
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from bodyx_eval.dataset import read_manifest

KEYS = ("shards", "config")


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:16]


def manifest_identity(manifest: dict[str, Any]) -> dict[str, str]:
    """{"shards": 16 hex digits, "config": 16 hex digits} of a parsed manifest."""
    shards = sorted((str(s["path"]), str(s["sha256"])) for s in manifest.get("shards") or [])
    recipe = {"config": manifest.get("config"), "seed": manifest.get("seed")}
    return {"shards": _digest(shards), "config": _digest(recipe)}


def dataset_identity(root: str | Path) -> dict[str, str]:
    """The identity of the dataset in `root` (its manifest.json)."""
    return manifest_identity(read_manifest(Path(root)))
