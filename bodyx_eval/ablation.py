"""The ablation: every dataset × every non-empty subset of the attributes × every classifier.

Per dataset the attributes are computed once, into one `CellTable` (the expensive
part: decoding frames, stereo matching); each subset is a choice of columns of its z,
since each attribute is normalized on its own. Tables are built in a process pool (one
dataset per worker) and cached as .npz under the output directory, keyed by the dataset's
manifest, the shard format read (Parquet or MCAP: the same frames, but a table is only
reused for the format it was built from) and the build settings, so an interrupted run
resumes where it stopped and a rerun with other classifiers recomputes nothing.
Evaluating subsets × classifiers on a table is cheap and runs in the same worker right
after the table is ready. Workers report frames read through a queue, so one bar shows
the frames of every dataset being built (rate and ETA over all workers).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from multiprocessing import Manager
from pathlib import Path
from queue import Empty, Queue
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from tqdm import tqdm

import bodyx_eval
from bodyx_eval.attributes import ATTRIBUTES, PAPER_ATTRIBUTES
from bodyx_eval.cells import TABLE_FORMAT, CellTable, build_cell_table
from bodyx_eval.classifiers import classifier_names, get_classifier
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.classifiers.protocol import score_cells
from bodyx_eval.dataset import Dataset, get_frame_source, sha256_file
from bodyx_eval.errors import BodyxError
from bodyx_eval.metrics import METRICS, cell_metrics, mean_and_ci, texture_of_cells
from bodyx_eval.quantizer import get_quantizer

# The attribute sets the paper shows (Figs. 5-10), reported first.
PAPER_SETS: tuple[tuple[str, ...], ...] = (
    ("disparity",), ("luminance",), ("disparity", "luminance"), tuple(PAPER_ATTRIBUTES),
)
AGGREGATE = "ALL"   # the `dataset` value of aggregate rows
CACHE_DIR = "cache"


@dataclass(frozen=True)
class AblationSettings:
    """What a run computes; everything that changes a cell table is in `build_key`."""

    attributes: tuple[str, ...] = tuple(PAPER_ATTRIBUTES)
    classifiers: tuple[str, ...] = ()          # empty = every registered classifier
    quantizer: str | dict[str, Any] = "grid"
    seed: int = 0                               # classifiers' random_state, CV folds, bootstrap
    max_frames: int | None = None
    build: dict[str, Any] = field(default_factory=dict)   # extra build_cell_table arguments
    prefer_format: str = "parquet"              # shard format read when an episode has several

    def __post_init__(self) -> None:
        if not self.classifiers:
            object.__setattr__(self, "classifiers", tuple(classifier_names()))
        check_names(self.attributes, self.classifiers)
        get_quantizer(self.quantizer)   # a bad quantizer spec fails here, before any work
        if get_frame_source(self.prefer_format) is None:
            raise BodyxError(f"--format: no reader for shard format {self.prefer_format!r}")

    def build_key(self, manifest_sha256: str, shard_formats: Sequence[str]) -> str:
        """Identity of a cell table: the data (its manifest lists every shard's sha256),
        the shard formats actually read, the build settings and the code's version."""
        ident = {"manifest": manifest_sha256, "shard_formats": sorted(shard_formats),
                 "attributes": list(self.attributes),
                 "quantizer": self.quantizer, "max_frames": self.max_frames, "build": self.build,
                 "format": TABLE_FORMAT, "bodyx": bodyx_eval.__version__}
        return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass
class AblationResult:
    settings: AblationSettings
    datasets: list[str]            # short names, in the order given
    table_paths: list[Path]        # the cached CellTable of each dataset
    rows: list[dict[str, Any]]     # one per dataset × subset × classifier
    aggregates: list[dict[str, Any]]   # one per subset × classifier, over datasets

    def tables(self) -> list[CellTable]:
        return [CellTable.load(p) for p in self.table_paths]


def check_names(attributes: Sequence[str], classifiers: Sequence[str]) -> None:
    """Unknown or repeated names are one BodyxError listing the valid ones."""
    if not attributes:
        raise BodyxError("--attributes: at least one attribute is needed")
    unknown = [a for a in attributes if a not in ATTRIBUTES]
    if unknown:
        raise BodyxError(f"unknown attribute(s) {', '.join(unknown)}; valid: {', '.join(sorted(ATTRIBUTES))}")
    for what, names in (("attribute", attributes), ("classifier", classifiers)):
        repeated = sorted({n for n in names if list(names).count(n) > 1})
        if repeated:
            raise BodyxError(f"{what}(s) given twice: {', '.join(repeated)}")
    for name in classifiers:
        get_classifier(name)


def attribute_subsets(attributes: Sequence[str]) -> list[tuple[str, ...]]:
    """Every non-empty subset, smallest first, each in the given attribute order."""
    return [c for k in range(1, len(attributes) + 1) for c in itertools.combinations(attributes, k)]


def subset_label(subset: Sequence[str]) -> str:
    return "+".join(subset)


def dataset_label(table_or_path: CellTable | str | Path) -> str:
    """A dataset's short name: its directory's name (absolute, but links not followed, so
    a linked copy keeps its own name)."""
    path = table_or_path.dataset if isinstance(table_or_path, CellTable) else table_or_path
    return Path(os.path.abspath(path)).name


# ------------------------------------------------------------------ one table, all rows
def evaluate_table(table: CellTable, subsets: Sequence[Sequence[str]], classifiers: Sequence[str],
                   seed: int = 0) -> list[dict[str, Any]]:
    """One row per subset × classifier on one dataset's cells. A single-attribute
    classifier (hebbian) is run on single-attribute subsets only."""
    if table.q < 2:
        raise BodyxError(f"{table.dataset}: only {table.q} posture cell(s) kept; telling body from world "
                         f"needs at least 2 (use a coarser quantizer or lower min_visits)")
    texture = texture_of_cells(table.dominant_part, table.parts)
    common = {
        "dataset": dataset_label(table), "n_cells": table.q, "n_body": int(table.is_body.sum()),
        "n_fine": int((table.is_body & (texture == "fine")).sum()),
        "n_coarse": int((table.is_body & (texture == "coarse")).sum()),
    }
    rows = []
    for subset in subsets:
        z = table.subset(subset)
        for name in classifiers:
            spec = get_classifier(name)
            if spec.single_attribute and len(subset) > 1:
                continue
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", DegenerateInputWarning)
                warnings.simplefilter("always", ConvergenceWarning)
                scores = score_cells(name, z, table.is_body, table.cell_coords, random_state=seed)
            notes = [scores.note] if scores.note else []
            notes += sorted({str(w.message) for w in caught
                             if issubclass(w.category, (DegenerateInputWarning, ConvergenceWarning))})
            rows.append({
                **common, "attributes": subset_label(subset), "n_attributes": len(subset),
                "classifier": name, "uses_labels": spec.uses_labels,
                "predicted_body": int(np.sum(scores.predicted)),
                **cell_metrics(table.is_body, scores.predicted, scores.score, texture),
                "note": "; ".join(notes),
            })
    return rows


def aggregate(rows: Sequence[dict[str, Any]], seed: int = 0) -> list[dict[str, Any]]:
    """Per subset × classifier: the mean over datasets of every metric and its
    bootstrap 95 % interval (`<metric>_ci_low`, `<metric>_ci_high`)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["attributes"], row["classifier"]), []).append(row)
    out = []
    for (attributes, classifier), members in groups.items():
        agg: dict[str, Any] = {
            "dataset": AGGREGATE, "attributes": attributes, "n_attributes": members[0]["n_attributes"],
            "classifier": classifier, "uses_labels": members[0]["uses_labels"],
            "n_datasets": len(members),
        }
        for key in ("n_cells", "n_body", "n_fine", "n_coarse", "predicted_body"):
            agg[key] = int(sum(m[key] for m in members))
        for metric in METRICS:
            mean, low, high, n = mean_and_ci([m[metric] for m in members], seed=seed)
            agg[metric], agg[f"{metric}_ci_low"], agg[f"{metric}_ci_high"] = mean, low, high
            agg[f"{metric}_n"] = n
        agg["note"] = "; ".join(sorted({m["note"] for m in members if m["note"]}))
        out.append(agg)
    return out


# ------------------------------------------------------------------ datasets in a pool
@dataclass(frozen=True)
class _Planned:
    """One dataset of a run, as the parent sees it before any work: where its table is
    cached, which shard formats it reads, and how many frames building it reads."""

    dataset: Path
    table_path: Path
    shard_formats: tuple[str, ...]
    frames: int


def _plan(dataset_dir: Path, out: Path, settings: AblationSettings) -> _Planned:
    """Open the dataset without checksums (the worker checks them before reading frames)."""
    ds = Dataset.open(dataset_dir, verify_checksums=False, prefer_format=settings.prefer_format)
    formats = tuple(sorted({str(s["format"]) for s in ds.shards}))
    key = settings.build_key(sha256_file(Path(dataset_dir) / "manifest.json"), formats)
    episodes = settings.build.get("episodes")
    frames = sum(int(s["rows"]) for s in ds.shards if episodes is None or int(s["episode"]) in set(episodes))
    frames = frames if settings.max_frames is None else min(frames, settings.max_frames)
    return _Planned(Path(dataset_dir), out / CACHE_DIR / f"{dataset_label(dataset_dir)}-{key}.npz", formats, frames)


def _dataset_task(plan: _Planned, settings: AblationSettings,
                  on_frames: Callable[[int], None]) -> list[dict[str, Any]]:
    """Worker: load the cached table (if it was built from the same shard formats) or
    build and cache it, then evaluate every row. `on_frames` gets the frames read: the
    bar itself in-process, a Manager queue's `put` from a worker process."""
    table = CellTable.load(plan.table_path) if plan.table_path.is_file() else None
    if table is None or tuple(table.shard_formats) != plan.shard_formats:
        ds = Dataset.open(plan.dataset, prefer_format=settings.prefer_format)
        table = build_cell_table(ds, list(settings.attributes), quantizer=settings.quantizer,
                                 max_frames=settings.max_frames, on_frames=on_frames, **settings.build)
        plan.table_path.parent.mkdir(parents=True, exist_ok=True)
        table.save(plan.table_path)
    return evaluate_table(table, attribute_subsets(settings.attributes), settings.classifiers,
                          seed=settings.seed)


def run_ablation(dataset_dirs: Sequence[str | Path], out: str | Path, settings: AblationSettings,
                 workers: int | None = None, rebuild: bool = False, progress: bool = True) -> AblationResult:
    """Evaluate every dataset; datasets run in parallel (at most one per core).

    One bar (stderr) counts the frames read by every table being built; cached tables
    read none, so a fully cached run shows only the datasets finished."""
    if not dataset_dirs:
        raise BodyxError("ablate: at least one dataset directory is needed")
    dirs = [Path(d) for d in dataset_dirs]
    labels = [dataset_label(d) for d in dirs]
    repeated = sorted({n for n in labels if labels.count(n) > 1})
    if repeated:
        raise BodyxError(f"ablate: dataset directory name(s) given twice: {', '.join(repeated)} "
                         f"(rows are keyed by the directory name)")
    out = Path(out)
    plans = [_plan(d, out, settings) for d in dirs]
    if rebuild:
        for plan in plans:
            plan.table_path.unlink(missing_ok=True)
    total = sum(p.frames for p in plans if not p.table_path.is_file())
    n_workers = max(1, min(len(dirs), workers or os.cpu_count() or 1))
    results: dict[int, list[dict[str, Any]]] = {}
    bar = tqdm(total=total, desc="ablate", unit="frame", file=sys.stderr, disable=not progress,
               postfix=f"0/{len(dirs)} datasets")

    def finished(i: int, rows: list[dict[str, Any]]) -> None:
        results[i] = rows
        bar.set_postfix_str(f"{len(results)}/{len(dirs)} datasets (last: {labels[i]})")

    try:
        if n_workers == 1:
            for i, plan in enumerate(plans):
                finished(i, _dataset_task(plan, settings, bar.update))
        else:
            with Manager() as manager, ProcessPoolExecutor(max_workers=n_workers) as pool:
                queue = manager.Queue()
                futures = {pool.submit(_dataset_task, plan, settings, queue.put): i for i, plan in enumerate(plans)}
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                    _drain(queue, bar)
                    for future in done:
                        finished(futures[future], future.result())
                _drain(queue, bar)
    finally:
        bar.close()
    rows = [row for i in range(len(dirs)) for row in results[i]]
    return AblationResult(settings, labels, [p.table_path for p in plans], rows,
                          aggregate(rows, seed=settings.seed))


def _drain(queue: Queue, bar: tqdm) -> None:
    """Move the frame counts the workers have reported so far onto the bar."""
    while True:
        try:
            bar.update(queue.get_nowait())
        except Empty:
            return


def settings_record(result: AblationResult, out: Path) -> dict[str, Any]:
    """What `run.json` holds: how the run was made and where each dataset's table is."""
    return {
        "settings": asdict(result.settings),
        "datasets": [{"name": n, "table": os.path.relpath(p, out)}
                     for n, p in zip(result.datasets, result.table_paths)],
        "bodyx": bodyx_eval.__version__,
    }
