"""A dense run over datasets: per dataset the centre table and the dense table (each
cached under its key, like the ablation's), then every row of bodyx_eval.dense.evaluate
and the fused 3-D body of bodyx_eval.dense.body3d (each cached too). Datasets run in
parallel, one per core, with a bar per kind of work (bodyx_eval.pool): frames read into
tables, rows scored, frames fused into 3-D bodies; each total is counted before any work."""
from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bodyx.files import atomic_path
from bodyx_eval.ablation import (
    CACHE_DIR,
    AblationSettings,
    TablePlan,
    dataset_dirs_and_labels,
    dataset_label,
    load_cached,
    load_or_build_table,
    plan_table,
    require_two_cells,
    scoring_code_version,
)
from bodyx_eval.cells import PostureCells, cell_table_key, code_version
from bodyx_eval.identity import dataset_identity
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.body3d import FUSED_FRAMES, Body3D, RigidBodyError, body_rows, fuse_body
from bodyx_eval.dense.evaluate import (
    DenseSettings,
    aggregate_dense,
    dense_rows,
    dense_rows_per_dataset,
    shown_decisions,
)
from bodyx_eval.dense.table import DenseTable, build_dense_table
from bodyx_eval.errors import BodyxError
from bodyx_eval.pool import Count, map_datasets


@dataclass(frozen=True)
class DensePlan:
    """One dataset of a dense run: its centre table's plan and its dense table's cache."""

    centre: TablePlan
    dense_path: Path
    dense_key: str
    rows_path: Path   # the dataset's scored rows, cached under the tables' keys, settings and scoring code
    body_path: Path   # its fused 3-D body, cached under the same and the fusion's code

    @property
    def frames_to_read(self) -> int:
        """Frames `_dense_task` reads into tables: the dense table's and the centre table's,
        each unless cached, and none for a table that nothing still to do needs."""
        if self.rows_path.is_file():
            return 0 if self.body_path.is_file() or self.dense_path.is_file() else self.centre.frames
        cached = (self.centre.table_path.is_file(), self.dense_path.is_file())
        return self.centre.frames * sum(not c for c in cached)

    def frames_to_fuse(self, settings: DenseSettings) -> int:
        """Frames `fuse_body` fuses (none when the body is cached or not rigid): FUSED_FRAMES
        at most, out of the frames whose posture cell the dense table keeps, which the
        posture cells' visits decide before any frame is read."""
        if self.body_path.is_file():
            return 0
        ds = Dataset.open(self.centre.dataset, verify_checksums=False)
        if bool((ds.manifest.get("config") or {}).get("robot", {}).get("arm_moves", False)):
            return 0
        table = settings.table
        cells = PostureCells.learn(ds, table.quantizer, table.episodes, table.max_frames)
        visits = np.bincount(cells.frame_cell, minlength=cells.n)
        return min(FUSED_FRAMES, int((visits[cells.frame_cell] >= table.min_visits).sum()))


@dataclass
class DenseResult:
    settings: DenseSettings
    datasets: list[str]
    dense_paths: list[Path]
    rows: list[dict[str, Any]]
    aggregates: list[dict[str, Any]] = field(default_factory=list)
    body_paths: list[Path | None] = field(default_factory=list)   # None: no 3-D body (the arm moves)
    bodies: list[dict[str, Any]] = field(default_factory=list)    # bodyx_eval.dense.body3d.body_rows
    identities: dict[str, dict[str, str]] = field(default_factory=dict)   # dataset -> bodyx_eval.identity


def centre_settings(settings: DenseSettings) -> AblationSettings:
    """The ablation settings whose cell table is the centre-only baseline of a dense run."""
    return AblationSettings(table=settings.centre_table(), classifiers=("chance",), seed=settings.seed)


def plan_dense(dataset_dir: Path, out: Path, settings: DenseSettings) -> DensePlan:
    centre = plan_table(dataset_dir, out, centre_settings(settings))
    ds = Dataset.open(dataset_dir, verify_checksums=False)
    key = cell_table_key(ds.manifest, centre.shard_formats, settings.table)
    ident = {"dense": key, "centre": centre.key, "settings": asdict(settings),
             "code": scoring_code_version(settings.classifiers)}
    rows = hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]
    body = hashlib.sha256((rows + code_version(["dense/body3d.py"])).encode()).hexdigest()[:16]
    label = dataset_label(dataset_dir)
    return DensePlan(centre, out / CACHE_DIR / f"{label}-{key}.dense.npz", key,
                     out / CACHE_DIR / f"{label}-{rows}.rows.parquet", out / CACHE_DIR / f"{label}-{body}.body3d.npz")


def load_or_build_dense(plan: DensePlan, settings: DenseSettings,
                        on_frames: Callable[[int], None] | None = None) -> DenseTable:
    """The cached dense table if built under the plan's key, else built and cached (the
    caller checked the shards' sha256: `_dense_task`)."""
    table = load_cached(plan.dense_path, lambda path: DenseTable.load(path, expect_key=plan.dense_key))
    if table is not None:
        return table
    table = build_dense_table(Dataset.open(plan.centre.dataset), settings.table, on_frames=on_frames,
                              key=plan.dense_key)
    plan.dense_path.parent.mkdir(parents=True, exist_ok=True)
    table.save(plan.dense_path)
    return table


def _dense_task(plan: DensePlan, settings: DenseSettings, on_frames: Callable[[int], None] | None = None,
                on_rows: Callable[[int], None] | None = None,
                on_fused: Callable[[int], None] | None = None) -> tuple[list[dict[str, Any]], Body3D | None]:
    """The dataset's rows and 3-D body: cached ones if made under the same keys, settings
    and code (scoring dense keys costs minutes per dataset), else built and cached. No
    3-D body where the body is not rigid (bodyx_eval.dense.body3d). Progress: frames read
    into tables (`on_frames`), rows scored (`on_rows`), frames fused (`on_fused`)."""
    Dataset.open(plan.centre.dataset)   # the shards still match the manifest every cache key covers
    rows = load_cached(plan.rows_path, _read_rows)
    body = Body3D.load(plan.body_path) if plan.body_path.is_file() else None
    if rows is not None and body is not None:
        return rows, body
    dense = load_or_build_dense(plan, settings, on_frames)
    require_two_cells(plan.centre.dataset, dense.n_cells)
    if rows is None:
        centre = load_or_build_table(plan.centre, centre_settings(settings), on_frames)
        rows = dense_rows(dense, centre, settings, scene=plan.centre.scene, on_rows=on_rows)
        with atomic_path(plan.rows_path) as tmp:
            pd.DataFrame(rows).to_parquet(tmp)
    if body is None:
        try:
            body = fuse_body(dense, shown_decisions(dense, settings), on_frames=on_fused)
        except RigidBodyError:
            return rows, None
        body.save(plan.body_path)
    return rows, body


def _read_rows(path: Path) -> list[dict[str, Any]]:
    try:
        return pd.read_parquet(path).to_dict("records")
    except (OSError, ValueError) as exc:
        raise BodyxError(f"{path}: unreadable scored rows ({exc})") from None


def run_dense(dataset_dirs: Sequence[str | Path], out: str | Path, settings: DenseSettings,
              workers: int | None = None, rebuild: bool = False, progress: bool = True) -> DenseResult:
    """Every dataset's rows and the aggregates over seeds per scene."""
    dirs, labels = dataset_dirs_and_labels(dataset_dirs, "dense")
    out = Path(out)
    plans = [plan_dense(d, out, settings) for d in dirs]
    if rebuild:
        for plan in plans:
            plan.centre.table_path.unlink(missing_ok=True)
            plan.dense_path.unlink(missing_ok=True)
            plan.rows_path.unlink(missing_ok=True)
            plan.body_path.unlink(missing_ok=True)
    counts = [Count("frames", "dense read", "frame", sum(p.frames_to_read for p in plans),
                    idle="every table needed is cached"),
              Count("rows", "dense score", "row",
                    dense_rows_per_dataset(settings) * sum(not p.rows_path.is_file() for p in plans),
                    idle="every dataset's rows cached"),
              Count("fused", "dense fuse 3-D", "frame", sum(p.frames_to_fuse(settings) for p in plans),
                    idle="every 3-D body cached, or the arm moves")]
    results = map_datasets(partial(_dense_task, settings=settings), plans, labels, counts, workers, progress)
    rows = [row for rows, _ in results for row in rows]
    bodies = [row for (_, body), label, plan in zip(results, labels, plans) if body is not None
              for row in body_rows(body, label, plan.centre.scene)]
    return DenseResult(settings, labels, [p.dense_path for p in plans], rows, aggregate_dense(rows),
                       [p.body_path if body is not None else None for (_, body), p in zip(results, plans)], bodies,
                       {label: dataset_identity(d) for label, d in zip(labels, dirs)})
