"""The content-addressed dataset store shared by every sweep.

A dataset's address is the sha256 of its fully resolved generator config (seed and
renderer included, since images differ between renderers), so two sweeps, or two points
of one sweep, that resolve to the same config share one dataset and it is rendered once.
The directory name is readable (`<preset>-seed<k>-<hash12>`); the hash is what decides.

Datasets made with `bodyx-generate` can be adopted: their manifest's config is resolved
again through today's config (fields added since take their defaults, which reproduce
what the generator did before they existed) and linked into the store under that address.
Cell tables are cached beside the datasets, under `cache/` (as `bodyx-eval ablate`
caches them under its report), keyed by `bodyx_eval.cells.cell_table_key`, so sweeps over
the same data share them too.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from bodyx_eval.errors import BodyxError
from generate.config import ConfigError, GeneratorConfig, build_config, flatten, to_dict
from generate.manifest import MANIFEST, PROGRESS


def dataset_key(cfg: GeneratorConfig) -> str:
    """The address of the dataset `cfg` makes: sha256 of the whole resolved config."""
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()


def dataset_name(cfg: GeneratorConfig) -> str:
    return f"{cfg.preset}-seed{cfg.seed}-{dataset_key(cfg)[:12]}"


def dataset_path(store: Path, cfg: GeneratorConfig) -> Path:
    return store / dataset_name(cfg)


def is_complete(path: Path) -> bool:
    """A dataset is finished when its manifest exists (the generator writes it last)."""
    return (path / MANIFEST).is_file()


def episodes_rendered(path: Path) -> int:
    """How many episodes a partly rendered dataset has finished (its progress record; 0 when
    there is none or it cannot be read): a rerun renders only the others."""
    try:
        return len(json.loads((path / PROGRESS).read_text())["episodes"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0


def manifest_config(dataset: Path) -> GeneratorConfig:
    """The config a finished dataset was made with, resolved through today's config, with
    `renderer` pinned to the renderer that actually drew it."""
    try:
        manifest = json.loads((dataset / MANIFEST).read_text())
        values = flatten(dict(manifest["config"]))
        renderer = manifest["pybullet"]["renderer"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BodyxError(f"--adopt '{dataset}': not a finished bodyx dataset ({exc})") from None
    preset = values.pop("preset", "paper")
    values["renderer"] = renderer
    try:
        return build_config(preset, overrides=values)
    except ConfigError as exc:
        raise BodyxError(f"--adopt '{dataset}': its config does not resolve today ({exc})") from None


def adopt(dataset: Path, store: Path) -> Path:
    """Link a finished dataset into the store under its address; return the store path.
    An address that is already taken is left alone (its dataset is the same data)."""
    cfg = manifest_config(dataset)
    target = dataset_path(store, cfg)
    if not target.exists():
        store.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(target.name + ".link.tmp")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.path.relpath(dataset.resolve(), store.resolve()), target_is_directory=True)
        os.replace(tmp, target)
    return target
