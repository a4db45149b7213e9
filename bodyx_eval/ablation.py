"""The ablation: every dataset × attribute subset × classifier × failure policy × normalization.

Per dataset the attributes are computed once, into one `CellTable` (the expensive
part: decoding frames, stereo matching); each subset is a choice of columns of its z,
since each attribute is normalized on its own, and each failure policy and
normalization is derived from the table's statistics without another pass. Tables are
built in a process pool (one dataset per worker) and cached as .npz under the output
directory, keyed by `cell_table_key` (the shards' sha256, the resolved config, the table
settings and the evaluation code), so an interrupted run resumes where it stopped and a
rerun with other classifiers recomputes nothing. Evaluating on a table is cheap and runs
in the same worker right after the table is ready. Workers report frames read and rows
scored through a queue, so one bar shows the frames of every table being built and another
the rows of every dataset being scored (bodyx_eval.pool).

Every classifier runs under the first normalization (the primary one, the paper's
min-max by default); the others are a sensitivity analysis of the paper's own method and
run `SENSITIVITY_CLASSIFIERS` only (a forest, chance or a rank rule would not change).
Rows carry the metrics on all cells and on pure cells (`<metric>_pure`,
bodyx_eval.groundtruth.pure_cells), and for the mixture classifiers the fit's stability
and evidence for two components. Datasets are grouped into scenes by their generator
preset: the aggregates are per scene, so a control scene (e.g. `static`) sits beside the
reference without mixing into it.
"""
from __future__ import annotations

import itertools
import os
import sys
import warnings
from functools import partial
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from sklearn.exceptions import ConvergenceWarning

import bodyx_eval
from bodyx.progress import stage
from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.cells import (
    CellTable,
    build_cell_table,
    cell_table_key,
    code_version,
    evaluation_code_version,
    out_of_tree_sources,
    sources_digest,
)
from bodyx_eval.classifiers import classifier_names, get_classifier
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.classifiers._mixture import SEPARATION_BIC
from bodyx_eval.classifiers.protocol import CellScores, score_cells
from bodyx_eval.dataset import Dataset
from bodyx_eval.readers import get_frame_source
from bodyx_eval.errors import BodyxError
from bodyx_eval.groundtruth import pure_cells
from bodyx_eval.identity import dataset_identity
from bodyx_eval.metrics import METRICS, cell_metrics, mean_and_ci, texture_of_cells
from bodyx_eval.pool import Count, map_datasets
from bodyx_eval.separation import INVARIANCE_MAX, STABILITY_MIN, bootstrap_stability, invariance_gap
from bodyx_eval.stats import describe, holm, sign_flip_p
from bodyx_eval.table_settings import CellTableSettings
from bodyx_eval.variance import DEFAULT_MIN_VALID, FAILURE_POLICIES, NORMALIZATIONS

T = TypeVar("T")

# The attribute sets the paper shows (Figs. 5-10), reported first.
PAPER_SETS: tuple[tuple[str, ...], ...] = (
    ("disparity",), ("luminance",), ("disparity", "luminance"), tuple(PAPER_ATTRIBUTES),
)
DISPARITY_VARIANTS = ("disparity_bm", "disparity_sgbm")
"""Disparity from other matchers (unfiltered BM, unfiltered SGBM: docs/METHOD.md, "One
measurement model"): each stands in for `disparity` in the paper's sets that hold it, and is
not combined with the other disparities."""
DEFAULT_ATTRIBUTES = (*PAPER_ATTRIBUTES, "match_failure", *DISPARITY_VARIANTS)
SENSITIVITY_CLASSIFIERS = ("paper", "gmm-map")
AGGREGATE = "ALL"   # the `dataset` value of aggregate rows
CACHE_DIR = "cache"
DIAGNOSTICS = ("fit_stability", "n_proper", "bic_gain", "separated")
PURE_FIT_METRICS = ("balanced_accuracy", "auroc", "recall", "fpr")
"""What a supervised ceiling fitted and scored out of fold on the pure cells alone reports
(`<metric>_pure_fit`): a boundary cell's label is ambiguous, so a ceiling trained on all
cells also learns from labels that no invariance cue can match."""
ROW_METRICS = (*METRICS, *(f"{m}_pure" for m in METRICS), *(f"{m}_pure_fit" for m in PURE_FIT_METRICS))
WORLD_CHANGE_MIN = 0.1
"""Least world change (CellTable.world_change, the largest over a subset's attributes)
for a mixture split to count as a body/world separation: the cue's premise, that the
world changed between visits, must be visible in the data before any split of z is read
as body vs world."""
SEPARATION = ("world_change", "separation", "boot_ari", "invariance_gap", "separation_v2")
SEPARATION_CLASSIFIER = "paper"
"""The classifier whose split the label-free gates of rule "separation v2" judge
(bootstrap_stability costs 20 refits): the paper's method."""


def variant_sets(sets: Sequence[tuple[str, ...]], attributes: Sequence[str]) -> list[tuple[str, ...]]:
    """`sets`, then for each disparity variant among `attributes` the sets that hold
    `disparity` with the variant in its place."""
    return [*sets, *(tuple(v if a == "disparity" else a for a in s)
                     for v in attributes if v in DISPARITY_VARIANTS for s in sets if "disparity" in s)]


@dataclass(frozen=True)
class AblationSettings:
    """What a run computes; everything that changes a cell table is in `table` (the cache
    key hashes it, run.json records it whole)."""

    table: CellTableSettings = field(default_factory=lambda: CellTableSettings(DEFAULT_ATTRIBUTES))
    classifiers: tuple[str, ...] = ()          # empty = every registered classifier
    seed: int = 0                               # classifiers' random_state and CV folds
    prefer_format: str = "parquet"              # shard format read when an episode has several
    failure_policies: tuple[str, ...] = FAILURE_POLICIES
    normalizations: tuple[str, ...] = NORMALIZATIONS   # the first is the primary one
    min_valid: int = DEFAULT_MIN_VALID          # `exclude`: fewer valid visits = no value
    subsets: tuple[tuple[str, ...], ...] = ()   # attribute subsets to score; empty = every subset

    def __post_init__(self) -> None:
        if not self.classifiers:
            object.__setattr__(self, "classifiers", tuple(classifier_names()))
        check_classifiers(self.classifiers)
        from bodyx_eval.variance import FAILURE_POLICY_FORMAT, is_failure_policy   # accepts random@W too
        for what, given, known, valid in (
                ("--failure-policy", self.failure_policies, is_failure_policy, FAILURE_POLICY_FORMAT),
                ("--normalization", self.normalizations, NORMALIZATIONS.__contains__, ", ".join(NORMALIZATIONS))):
            bad = [g for g in given if not known(g)]
            if not given or bad:
                raise BodyxError(f"{what}: expected one or more of {valid}, got {', '.join(map(str, given)) or 'none'}")
        if self.min_valid < 1:
            raise BodyxError(f"--min-valid must be >= 1, got {self.min_valid}")
        for subset in self.subsets:
            missing = [a for a in subset if a not in self.table.attributes]
            if not subset or missing:
                raise BodyxError(f"attribute subset {subset_label(subset) or '(empty)'}: every attribute must be "
                                 f"one of the table's attributes ({', '.join(self.table.attributes)})")
        if get_frame_source(self.prefer_format) is None:
            raise BodyxError(f"--format: no reader for shard format {self.prefer_format!r}")

    def scored_subsets(self) -> list[tuple[str, ...]]:
        """The subsets given, or by default every subset of the attributes other than the
        disparity variants, then for each variant the subsets of the paper's four that hold
        `disparity`, with the variant in its place (what the claims read under each
        measurement model)."""
        if self.subsets:
            return [tuple(s) for s in self.subsets]
        attributes = self.table.attributes
        base = [a for a in attributes if a not in DISPARITY_VARIANTS]
        paper = [s for s in attribute_subsets([a for a in base if a in PAPER_ATTRIBUTES]) if "disparity" in s]
        return attribute_subsets(base) + variant_sets(paper, attributes)[len(paper):]

    def evaluations(self) -> list[tuple[str, str, tuple[str, ...]]]:
        """(failure policy, normalization, classifiers) to run on every subset."""
        primary, *others = self.normalizations
        sensitivity = tuple(c for c in self.classifiers if c in SENSITIVITY_CLASSIFIERS)
        return [(policy, norm, self.classifiers if norm == primary else sensitivity)
                for policy in self.failure_policies for norm in (primary, *others)
                if norm == primary or sensitivity]


@dataclass
class AblationResult:
    settings: AblationSettings
    datasets: list[str]            # short names, in the order given
    table_paths: list[Path]        # the cached CellTable of each dataset
    rows: list[dict[str, Any]]     # one per dataset × subset × classifier × policy × normalization
    aggregates: list[dict[str, Any]]   # one per scene × subset × classifier × policy × normalization
    scenes: dict[str, str] = field(default_factory=dict)   # dataset -> scene, in order given
    identities: dict[str, dict[str, str]] = field(default_factory=dict)   # dataset -> bodyx_eval.identity

    def tables(self) -> list[CellTable]:
        return [CellTable.load(p) for p in self.table_paths]

    @property
    def reference_scene(self) -> str:
        """The scene of the first dataset given: the one the claims are judged on."""
        return self.scenes[self.datasets[0]]


def check_classifiers(classifiers: Sequence[str]) -> None:
    """Unknown or repeated names are one BodyxError listing the valid ones (the
    attributes are checked by the table's settings)."""
    repeated = sorted({n for n in classifiers if list(classifiers).count(n) > 1})
    if repeated:
        raise BodyxError(f"classifier(s) given twice: {', '.join(repeated)}")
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
def require_two_cells(dataset: Path | str, cells: int) -> None:
    """Refuse a table of fewer than 2 kept posture cells (a 1 x 1 grid, or min_visits above
    every cell's visits) in one line: no classifier can tell body from world on one cell."""
    if cells < 2:
        raise BodyxError(f"{dataset}: only {cells} posture cell(s) kept; telling body from world "
                         f"needs at least 2 (a grid of more than one cell; where cells have too few visits, a "
                         f"coarser grid or a lower min_visits)")


def judge(name: str, z: np.ndarray, is_body: np.ndarray, cell_coords: np.ndarray, seed: int,
          max_fit: int | None = None, params: dict | None = None) -> CellScores:
    """Scores of `name` on every row (a posture cell, or a dense key). Rows without a
    value for some attribute of the subset (NaN in z: the `exclude` policy with too few
    valid visits, a patch an attribute cannot measure) are not judged: the classifier is
    fitted on the others, and they get score -inf, i.e. no body claim (the robot has
    nothing to judge them by). For out-of-fold scores they are spread over the folds so
    that every fold's AUROC sees its share of them."""
    q = len(z)
    judged = ~np.isnan(z).any(axis=1)
    if judged.sum() < 2:   # one posture cell (a 1 x 1 grid) or all but one without a value: nothing to tell apart
        return CellScores(np.full(q, np.nan), "fewer than 2 posture cells have a value for every attribute")
    if judged.all():
        return score_cells(name, z, is_body, cell_coords, random_state=seed, max_fit=max_fit, params=params)
    inner = score_cells(name, z[judged], is_body[judged], cell_coords[judged], random_state=seed, max_fit=max_fit,
                        params=params)
    score = np.full(q, -np.inf)
    score[judged] = inner.score
    fold = None
    if inner.fold is not None:
        folds = np.unique(inner.fold)
        fold = np.empty(q, dtype=inner.fold.dtype)
        fold[judged] = inner.fold
        fold[~judged] = folds[np.arange(int((~judged).sum())) % len(folds)]
    return CellScores(score, inner.note, fold=fold, diagnostics=inner.diagnostics)


def rows_per_table(settings: AblationSettings) -> int:
    """How many rows `evaluate_table` makes on one table (the scoring bar's unit): every
    subset x classifier of every evaluation, a single-attribute classifier on the
    single-attribute subsets only."""
    subsets = settings.scored_subsets()
    return sum(1 for _, _, classifiers in settings.evaluations() for subset in subsets for name in classifiers
               if len(subset) == 1 or not get_classifier(name).single_attribute)


def evaluate_table(table: CellTable, settings: AblationSettings, scene: str = "",
                   on_rows: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """One row per subset × classifier × failure policy × normalization on one dataset's
    cells (`AblationSettings.evaluations`). A single-attribute classifier (hebbian) runs
    on single-attribute subsets only. Identical inputs are scored once (a subset without
    an attribute that can fail has the same z under every failure policy). `on_rows(n)`
    hears of the n rows made on each subset as they are made (`rows_per_table` in all).

    Whether a split is a body/world separation, two rules side by side (both label-free):
    - `separation` (the old rule): the mixture is `separated_` (ΔBIC ≥ SEPARATION_BIC and
      restart agreement `fit_stability` ≥ SEPARATION_STABILITY) and `world_change` ≥
      WORLD_CHANGE_MIN;
    - `separation_v2`: ΔBIC ≥ SEPARATION_BIC (the BIC part of `separated_` alone),
      `world_change` ≥ WORLD_CHANGE_MIN, `boot_ari` ≥ STABILITY_MIN (median adjusted Rand
      index of bootstrap refits against the full fit, bodyx_eval.separation
      .bootstrap_stability) and `invariance_gap` < INVARIANCE_MAX (the cells called body put
      less of their variance between episodes than those called world,
      bodyx_eval.separation.invariance_gap, over the cells with a value).
    `boot_ari`, `invariance_gap` and `separation_v2` are computed for SEPARATION_CLASSIFIER
    on the paper's sets (and their disparity variants) under the primary normalization
    only (20 refits each; NaN elsewhere); a gate that cannot be evaluated (NaN, e.g. no
    cell called body) fails, as a collapsed mixture fails the old rule.

    Supervised ceilings (`uses_labels`) are also fitted and scored out of fold on the pure
    cells alone (`<metric>_pure_fit` for PURE_FIT_METRICS; NaN for unsupervised
    classifiers)."""
    require_two_cells(table.dataset, table.q)
    seed = settings.seed
    texture = texture_of_cells(table.dominant_part, table.parts)
    pure = pure_cells(table.body_share)
    common = {
        "scene": scene, "dataset": dataset_label(table), "n_cells": table.q, "n_body": int(table.is_body.sum()),
        "n_fine": int((table.is_body & (texture == "fine")).sum()),
        "n_coarse": int((table.is_body & (texture == "coarse")).sum()),
        "n_pure": int(pure.sum()), "n_pure_body": int((pure & table.is_body).sum()),
    }
    subsets = settings.scored_subsets()
    change = table.world_change()
    excess = table.between_excess()
    separation_sets = set(variant_sets(PAPER_SETS, table.attributes))
    memo: dict[tuple[str, bytes], tuple[CellScores, list[str]]] = {}
    pure_memo: dict[tuple[str, bytes], tuple[dict[str, float], list[str]]] = {}
    boot_memo: dict[bytes, float] = {}
    rows = []

    def scored(name: str, z: np.ndarray, cells: np.ndarray) -> tuple[CellScores, list[str]]:
        """judge() on the rows `cells`, with its note and the warnings it raised."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DegenerateInputWarning)
            warnings.simplefilter("always", ConvergenceWarning)
            scores = judge(name, z[cells], table.is_body[cells], table.cell_coords[cells], seed)
        notes = [scores.note] if scores.note else []
        notes += sorted({str(w.message) for w in caught
                         if issubclass(w.category, (DegenerateInputWarning, ConvergenceWarning))})
        return scores, notes

    def pure_fit(name: str, z: np.ndarray) -> tuple[dict[str, float], list[str]]:
        """A ceiling fitted and scored out of fold on the pure cells alone."""
        if pure.sum() < 2:
            return {m: float("nan") for m in PURE_FIT_METRICS}, ["pure-cell ceiling: fewer than 2 pure cells"]
        scores, notes = scored(name, z, pure)
        on = cell_metrics(table.is_body[pure], scores.predicted, scores.score, texture[pure], fold=scores.fold)
        return {m: on[m] for m in PURE_FIT_METRICS}, [f"pure-cell ceiling: {n}" for n in notes]
    for policy, normalization, classifiers in settings.evaluations():
        z_all = table.normalized(policy, normalization, seed=seed, min_valid=settings.min_valid)
        for subset in subsets:
            columns = [table.attributes.index(a) for a in subset]
            z = z_all[:, columns]
            no_value = int(np.isnan(z).any(axis=1).sum())
            world_change = float(np.nanmax(change[columns])) if np.isfinite(change[columns]).any() else float("nan")
            made = 0
            for name in classifiers:
                spec = get_classifier(name)
                if spec.single_attribute and len(subset) > 1:
                    continue
                key = (name, z.tobytes())
                if key not in memo:
                    memo[key] = scored(name, z, np.ones(table.q, bool))
                scores, notes = memo[key]
                fold = scores.fold
                diagnostics = {d: float(scores.diagnostics[d]) if d in scores.diagnostics else float("nan")
                               for d in DIAGNOSTICS}
                metrics = cell_metrics(table.is_body, scores.predicted, scores.score, texture, fold=fold)
                on_pure = cell_metrics(table.is_body[pure], scores.predicted[pure], scores.score[pure],
                                       texture[pure], fold=None if fold is None else fold[pure])
                pure_fit_metrics = {m: float("nan") for m in PURE_FIT_METRICS}
                if spec.uses_labels:
                    if key not in pure_memo:
                        pure_memo[key] = pure_fit(name, z)
                    pure_fit_metrics, pure_notes = pure_memo[key]
                    notes = notes + pure_notes
                boot_ari = gap = separation_v2 = float("nan")
                if (name == SEPARATION_CLASSIFIER and normalization == settings.normalizations[0]
                        and subset in separation_sets and not np.isnan(diagnostics["separated"])):
                    if key[1] not in boot_memo:
                        boot_memo[key[1]] = bootstrap_stability(name, z, seed)
                    boot_ari = boot_memo[key[1]]
                    judged = ~np.isnan(z).any(axis=1)
                    gap = invariance_gap(excess[judged][:, columns], scores.predicted[judged])
                    separation_v2 = float(diagnostics["bic_gain"] >= SEPARATION_BIC
                                          and world_change >= WORLD_CHANGE_MIN
                                          and boot_ari >= STABILITY_MIN and gap < INVARIANCE_MAX)
                rows.append({
                    **common, "attributes": subset_label(subset), "n_attributes": len(subset),
                    "classifier": name, "uses_labels": spec.uses_labels,
                    "failure_policy": policy, "normalization": normalization, "n_no_value": no_value,
                    "predicted_body": int(np.sum(scores.predicted)),
                    **metrics, **{f"{m}_pure": v for m, v in on_pure.items()},
                    **{f"{m}_pure_fit": v for m, v in pure_fit_metrics.items()},
                    **diagnostics, "world_change": world_change,
                    "separation": (float(bool(diagnostics["separated"]) and world_change >= WORLD_CHANGE_MIN)
                                   if not np.isnan(diagnostics["separated"]) else float("nan")),
                    "boot_ari": boot_ari, "invariance_gap": gap, "separation_v2": separation_v2,
                    "note": "; ".join(notes),
                })
                made += 1
            if on_rows is not None:
                on_rows(made)
    return rows


GROUP = ("scene", "attributes", "classifier", "failure_policy", "normalization")


def aggregate(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scene × subset × classifier × policy × normalization: the mean over datasets
    of every metric and diagnostic with its bootstrap percentile interval over datasets
    (`<metric>_ci_low`, `<metric>_ci_high`, `<metric>_n`; bodyx_eval.metrics.mean_and_ci)
    and the distribution over datasets (`<metric>_median`, `<metric>_min`,
    `<metric>_max`), then the comparison with the best supervised ceiling
    (`compare_with_ceiling`)."""
    groups: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in GROUP), []).append(row)
    out = []
    for key, members in groups.items():
        agg: dict[str, Any] = {
            **dict(zip(GROUP, key)), "dataset": AGGREGATE, "n_attributes": members[0]["n_attributes"],
            "uses_labels": members[0]["uses_labels"], "n_datasets": len(members),
        }
        for k in ("n_cells", "n_body", "n_fine", "n_coarse", "n_pure", "n_pure_body", "n_no_value",
                  "predicted_body"):
            agg[k] = int(sum(m[k] for m in members))
        for metric in (*ROW_METRICS, *DIAGNOSTICS, *SEPARATION):
            # rows scored before a column existed (a committed sweep.csv) lack it: undefined
            values = [m.get(metric, float("nan")) for m in members]
            mean, low, high, n = mean_and_ci(values)
            agg[metric], agg[f"{metric}_ci_low"], agg[f"{metric}_ci_high"] = mean, low, high
            agg[f"{metric}_n"] = n
            agg[f"{metric}_median"], agg[f"{metric}_min"], agg[f"{metric}_max"] = describe(values)
        agg["note"] = "; ".join(sorted({m["note"] for m in members if m["note"]}))
        out.append(agg)
    compare_with_ceiling(rows, out)
    return out


ALPHA = 0.05
"""Family-wise error rate of the ceiling comparisons (Holm-adjusted p below it)."""


def compare_with_ceiling(rows: Sequence[dict[str, Any]], aggregates: list[dict[str, Any]],
                         metric: str = "balanced_accuracy") -> None:
    """Add to every unsupervised aggregate its paired difference to the best supervised
    ceiling on the same scene, subset and failure policy (the ceiling with the highest
    mean `metric`; ceilings run under the primary normalization only, and the forest's
    splits do not change under a monotone rescaling of z). A ceiling that is beaten is
    not a ceiling: the report says so.

    - `ceiling` (the ceiling's classifier), `ceiling_gap` (unsupervised − ceiling, mean
      of the per-dataset differences) with its bootstrap percentile interval
      (`ceiling_gap_ci_low`, `ceiling_gap_ci_high`);
    - `ceiling_gap_p`: one-sided exact sign-flip test that the per-dataset differences
      are above 0 (bodyx_eval.stats.sign_flip_p);
    - one family per scene: every unsupervised aggregate of the scene with a ceiling and
      a defined p; `ceiling_family` is its size (0 outside any family) and
      `ceiling_gap_p_holm` the Holm-adjusted p within it;
    - `beats_ceiling` = `ceiling_gap_p_holm` < ALPHA; `beats_ceiling_interval` = the
      whole interval lies above 0 (no correction for the family)."""
    per_dataset = {(tuple(r[k] for k in GROUP), r["dataset"]): r[metric] for r in rows}
    best: dict[tuple[str, ...], dict[str, Any]] = {}
    for agg in aggregates:
        if agg["uses_labels"] and not np.isnan(agg[metric]):
            where = (agg["scene"], agg["attributes"], agg["failure_policy"])
            if where not in best or agg[metric] > best[where][metric]:
                best[where] = agg
    families: dict[str, list[dict[str, Any]]] = {}
    for agg in aggregates:
        agg.update(ceiling="", ceiling_gap=np.nan, ceiling_gap_ci_low=np.nan, ceiling_gap_ci_high=np.nan,
                   ceiling_gap_p=np.nan, ceiling_gap_p_holm=np.nan, ceiling_family=0, beats_ceiling=False,
                   beats_ceiling_interval=False)
        ceiling = best.get((agg["scene"], agg["attributes"], agg["failure_policy"]))
        if agg["uses_labels"] or ceiling is None:
            continue
        own, theirs = tuple(agg[k] for k in GROUP), tuple(ceiling[k] for k in GROUP)
        gaps = [v - per_dataset[(theirs, d)] for (g, d), v in per_dataset.items()
                if g == own and (theirs, d) in per_dataset]
        mean, low, high, _ = mean_and_ci(gaps)
        p = sign_flip_p(gaps, 0.0, "greater")
        agg.update(ceiling=ceiling["classifier"], ceiling_gap=mean, ceiling_gap_ci_low=low,
                   ceiling_gap_ci_high=high, ceiling_gap_p=p,
                   beats_ceiling_interval=bool(not np.isnan(low) and low > 0))
        if not np.isnan(p):
            families.setdefault(agg["scene"], []).append(agg)
    for family in families.values():
        adjusted = holm([agg["ceiling_gap_p"] for agg in family])
        for agg, p_holm in zip(family, adjusted):
            agg.update(ceiling_gap_p_holm=float(p_holm), ceiling_family=len(family),
                       beats_ceiling=bool(p_holm < ALPHA))


# ------------------------------------------------------------------ datasets in a pool
@dataclass(frozen=True)
class TablePlan:
    """One dataset of a run, as the parent sees it before any work: where its table is
    cached, which shard formats it reads, and how many frames building it reads."""

    dataset: Path
    table_path: Path
    shard_formats: tuple[str, ...]
    frames: int
    key: str
    scene: str


def plan_table(dataset_dir: Path, out: Path, settings: AblationSettings) -> TablePlan:
    """Where the dataset's table is cached under `out` and under which key. The dataset is
    opened without checksums (the worker checks them before reading frames)."""
    ds = Dataset.open(dataset_dir, verify_checksums=False, prefer_format=settings.prefer_format)
    formats = tuple(sorted({str(s["format"]) for s in ds.shards}))
    key = cell_table_key(ds.manifest, formats, settings.table)
    episodes = settings.table.episodes
    frames = sum(int(s["rows"]) for s in ds.shards if episodes is None or int(s["episode"]) in set(episodes))
    frames = frames if settings.table.max_frames is None else min(frames, settings.table.max_frames)
    scene = str((ds.manifest.get("config") or {}).get("preset") or dataset_label(dataset_dir))
    return TablePlan(Path(dataset_dir), out / CACHE_DIR / f"{dataset_label(dataset_dir)}-{key}.npz", formats, frames,
                    key, scene)


def load_cached(path: Path, load: Callable[[Path], T]) -> T | None:
    """load(path), or None: when there is no such file, or when it is damaged or stale (one
    line on stderr says so and that it is rebuilt; it is never reused). A cache is keyed by
    the manifest, and the manifest by the shards' sha256, so callers check those first:
    a shard changed since the cache was made is an error, not a reason to trust the cache."""
    if not path.is_file():
        return None
    try:
        return load(path)
    except BodyxError as exc:
        print(f"cache: {exc}; rebuilding it (--rebuild recomputes every cached table)", file=sys.stderr)
        return None


def load_or_build_table(plan: TablePlan, settings: AblationSettings,
                        on_frames: Callable[[int], None] | None = None) -> CellTable:
    """The plan's cached table if it was built under the plan's key, else build it and
    cache it (atomically). `on_frames` gets the frames read: a bar's `update` in-process,
    a queue's `put` from another process."""
    ds = Dataset.open(plan.dataset, prefer_format=settings.prefer_format)   # shards' sha256, cached or not
    table = load_cached(plan.table_path, lambda path: CellTable.load(path, expect_key=plan.key))
    if table is not None:
        return table
    table = build_cell_table(ds, settings.table, on_frames=on_frames, key=plan.key)
    plan.table_path.parent.mkdir(parents=True, exist_ok=True)
    table.save(plan.table_path)
    return table


def _dataset_task(plan: TablePlan, settings: AblationSettings, on_frames: Callable[[int], None] | None = None,
                  on_rows: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """Worker: one dataset's table (cached or built), then every row on it."""
    return evaluate_table(load_or_build_table(plan, settings, on_frames), settings, scene=plan.scene,
                          on_rows=on_rows)


def run_ablation(dataset_dirs: Sequence[str | Path], out: str | Path, settings: AblationSettings,
                 workers: int | None = None, rebuild: bool = False, progress: bool = True) -> AblationResult:
    """Evaluate every dataset; datasets run in parallel (at most one per core).

    Progress on stderr (bodyx.progress): one bar counts the frames read by every table
    being built (cached tables read none), one the rows scored on every dataset
    (`rows_per_table` each), then a stage line while the rows are aggregated."""
    dirs, labels = dataset_dirs_and_labels(dataset_dirs, "ablate")
    out = Path(out)
    plans = [plan_table(d, out, settings) for d in dirs]
    if rebuild:
        for plan in plans:
            plan.table_path.unlink(missing_ok=True)
    counts = [Count("frames", "ablate read", "frame", sum(p.frames for p in plans if not p.table_path.is_file()),
                    idle="every cell table cached"),
              Count("rows", "ablate score", "row", len(plans) * rows_per_table(settings))]
    results = map_datasets(partial(_dataset_task, settings=settings), plans, labels, counts, workers, progress)
    rows = [row for rows in results for row in rows]
    with stage(f"ablate: aggregating {len(rows)} rows over datasets", enabled=progress):
        aggregates = aggregate(rows)
    return AblationResult(settings, labels, [p.table_path for p in plans], rows, aggregates,
                          scenes={label: plan.scene for label, plan in zip(labels, plans)},
                          identities={label: dataset_identity(d) for label, d in zip(labels, dirs)})


def dataset_dirs_and_labels(dataset_dirs: Sequence[str | Path], command: str) -> tuple[list[Path], list[str]]:
    """The directories and their short names; none, a name given twice, or a directory
    that is no readable dataset (its manifest against the schema, its shards present) is
    one error line, before any frame is read."""
    if not dataset_dirs:
        raise BodyxError(f"{command}: at least one dataset directory is needed")
    dirs = [Path(d) for d in dataset_dirs]
    for d in dirs:
        Dataset.open(d, verify_checksums=False)
    labels = [dataset_label(d) for d in dirs]
    repeated = sorted({n for n in labels if labels.count(n) > 1})
    if repeated:
        raise BodyxError(f"{command}: dataset directory name(s) given twice: {', '.join(repeated)} "
                         f"(rows are keyed by the directory name)")
    return dirs, labels


# dense/: the modules rows depend on (the report, the runner and the 3-D fusion do not change a row)
SCORING_CODE = ("ablation.py", "classifiers", "metrics.py", "groundtruth.py", "dense/evaluate.py", "dense/masks.py")


def scoring_code_version(classifiers: Sequence[str] = ()) -> str:
    """sha256 (16 hex digits) of what turns a cell table into rows: the table code
    (`evaluation_code_version`), the classifiers, metrics and this module, and the source of
    any of `classifiers` that is an out-of-tree plugin (its factory and its estimator's
    class). A cached row set (a sweep's score task, a dense run's rows) is reused only under
    the same code, so an edited plugin classifier is scored again. With built-ins only the
    version is the in-package one alone."""
    plugins = out_of_tree_sources([o for name in classifiers for o in _classifier_code(name)])
    return code_version(SCORING_CODE, prefix=evaluation_code_version() + (sources_digest(plugins) if plugins else ""))


def _classifier_code(name: str) -> tuple[Any, Any]:
    """What decides a classifier: its spec's factory and the class of what it builds."""
    spec = get_classifier(name)
    return spec.factory, type(spec.factory(0))


def settings_record(result: AblationResult, out: Path) -> dict[str, Any]:
    """What `run.json` holds: how the run was made and where each dataset's table is."""
    return {
        "settings": asdict(result.settings),
        "datasets": [{"name": n, "scene": result.scenes[n], "table": os.path.relpath(p, out),
                      **({"identity": result.identities[n]} if n in result.identities else {})}
                     for n, p in zip(result.datasets, result.table_paths)],
        "bodyx": bodyx_eval.__version__,
        "evaluation_code": evaluation_code_version(),
    }
