"""The ablation: every dataset × every non-empty subset of the attributes × every classifier.

Per dataset the attributes are computed once, into one `CellTable` (the expensive
part: decoding frames, stereo matching); each subset is a choice of columns of its z,
since each attribute is normalized on its own. Tables are built in a process pool (one
dataset per worker) and cached as .npz under the output directory, keyed by the dataset's
manifest and the build settings, so an interrupted run resumes where it stopped and a
rerun with other classifiers recomputes nothing. Evaluating subsets × classifiers on a
table is cheap and runs in the same worker right after the table is ready.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import os
import sys
import warnings
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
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
from bodyx_eval.dataset import read_manifest, sha256_file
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

    def __post_init__(self) -> None:
        if not self.classifiers:
            object.__setattr__(self, "classifiers", tuple(classifier_names()))
        check_names(self.attributes, self.classifiers)
        get_quantizer(self.quantizer)   # a bad quantizer spec fails here, before any work

    def build_key(self, manifest_sha256: str) -> str:
        """Identity of a cell table: the data (its manifest lists every shard's sha256),
        the build settings and the code's version."""
        ident = {"manifest": manifest_sha256, "attributes": list(self.attributes),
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
def cache_path(dataset_dir: Path, out: Path, settings: AblationSettings) -> Path:
    manifest = Path(dataset_dir) / "manifest.json"
    read_manifest(Path(dataset_dir))   # one clear line if it is not a dataset
    key = settings.build_key(sha256_file(manifest))
    return out / CACHE_DIR / f"{dataset_label(dataset_dir)}-{key}.npz"


def _dataset_task(dataset_dir: str, table_path: str, settings: AblationSettings,
                  progress: bool) -> list[dict[str, Any]]:
    """Worker: load the cached table or build and cache it, then evaluate every row."""
    path = Path(table_path)
    if path.is_file():
        table = CellTable.load(path)
    else:
        table = build_cell_table(dataset_dir, list(settings.attributes), quantizer=settings.quantizer,
                                 max_frames=settings.max_frames, progress=progress, **settings.build)
        path.parent.mkdir(parents=True, exist_ok=True)
        table.save(path)
    return evaluate_table(table, attribute_subsets(settings.attributes), settings.classifiers,
                          seed=settings.seed)


def run_ablation(dataset_dirs: Sequence[str | Path], out: str | Path, settings: AblationSettings,
                 workers: int | None = None, rebuild: bool = False) -> AblationResult:
    """Evaluate every dataset; datasets run in parallel (at most one per core)."""
    if not dataset_dirs:
        raise BodyxError("ablate: at least one dataset directory is needed")
    dirs = [Path(d) for d in dataset_dirs]
    labels = [dataset_label(d) for d in dirs]
    repeated = sorted({n for n in labels if labels.count(n) > 1})
    if repeated:
        raise BodyxError(f"ablate: dataset directory name(s) given twice: {', '.join(repeated)} "
                         f"(rows are keyed by the directory name)")
    out = Path(out)
    paths = [cache_path(d, out, settings) for d in dirs]
    if rebuild:
        for p in paths:
            p.unlink(missing_ok=True)
    n_workers = max(1, min(len(dirs), workers or os.cpu_count() or 1))
    results: dict[int, list[dict[str, Any]]] = {}
    bar = tqdm(total=len(dirs), desc="ablate", unit="dataset", file=sys.stderr)
    try:
        if n_workers == 1:
            for i, d in enumerate(dirs):   # in-process: the table builder shows its frame bar
                results[i] = _dataset_task(str(d), str(paths[i]), settings, progress=True)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=n_workers) as pool:
                futures = {pool.submit(_dataset_task, str(d), str(paths[i]), settings, False): i
                           for i, d in enumerate(dirs)}
                for future in as_completed(futures):
                    results[futures[future]] = future.result()
                    bar.set_postfix_str(labels[futures[future]])
                    bar.update()
    finally:
        bar.close()
    rows = [row for i in range(len(dirs)) for row in results[i]]
    return AblationResult(settings, labels, paths, rows, aggregate(rows, seed=settings.seed))


def settings_record(result: AblationResult, out: Path) -> dict[str, Any]:
    """What `run.json` holds: how the run was made and where each dataset's table is."""
    return {
        "settings": asdict(result.settings),
        "datasets": [{"name": n, "table": os.path.relpath(p, out)}
                     for n, p in zip(result.datasets, result.table_paths)],
        "bodyx": bodyx_eval.__version__,
    }
