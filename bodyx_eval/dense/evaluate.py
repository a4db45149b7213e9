"""Scoring dense keys: the same classifiers, then masks scored per pixel against truth.

Per dataset, failure policy, attribute subset and classifier, three methods side by side:

- `dense`: every (posture cell, patch) key normalized and classified together (pooled);
- `dense-per-row`: normalized and classified separately per patch row, because the
  world's statistics depend on the image height (ceiling at the top, floor at the
  bottom) while the body's invariance does not;
- `centre`: the paper's method, one centre region per posture cell (the ordinary
  CellTable of the same dataset and quantizer), its decision painted over the centre
  region alone: the baseline.

A classifier gets only z rows (bodyx_eval.ablation.judge), never positions; the
supervised ceilings' folds are blocks of posture cells, so a key and its neighbours in
posture space never sit on both sides of a fold. Pixel scores come from
bodyx_eval.dense.masks; key-level balanced accuracy and AUROC are kept beside them.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning

from bodyx_eval.ablation import PAPER_SETS, dataset_label, judge, subset_label
from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.cells import CellTable
from bodyx_eval.classifiers import get_classifier
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.classifiers.protocol import CellScores
from bodyx_eval.dense.masks import PixelTruth, best_key_decisions, cell_masks, centre_masks, centre_pixels, key_pixels
from bodyx_eval.dense.table import DenseTable
from bodyx_eval.errors import BodyxError
from bodyx_eval.metrics import cell_metrics, mean_and_ci, texture_of_cells
from bodyx_eval.table_settings import DEFAULT_CENTRE, CellTableSettings, DenseTableSettings, TableSettings
from bodyx_eval.variance import (
    DEFAULT_MIN_VALID,
    FAILURE_POLICIES,
    FAILURE_POLICY_FORMAT,
    NORMALIZATIONS,
    is_failure_policy,
    normalize,
)

METHODS = ("dense", "dense-per-row", "centre")
DENSE_CLASSIFIERS = ("paper", "gmm-map", "lda-oracle", "forest-oracle", "chance")
PIXEL_METRICS = ("iou", "iou_interior", "iou_band", "iou_centre", "precision", "recall", "precision_interior",
                 "recall_interior", "precision_band", "recall_band",
                 "iou_fine", "recall_fine", "precision_fine", "iou_coarse", "recall_coarse", "precision_coarse",
                 "iou_rest", "recall_rest", "precision_rest", "band_share")
KEY_METRICS = ("key_balanced_accuracy", "key_auroc")
KEY_BOUND = "key-bound"
"""Not a classifier: the best decisions one per key can take (bodyx_eval.dense.masks.
best_key_decisions), read off the truth. A row of every table, marked as using labels:
the IoU bound of the keyed method itself. The fitted ceilings (`lda-oracle`,
`forest-oracle`) bound rules on the attributes learnt out of fold, on posture blocks
they were not fitted on, while the unsupervised classifiers fit the keys they judge:
they can beat a fitted ceiling, never this bound."""
DENSE_MATCHER = "sgbm-half"
"""The disparity attribute's matcher `bodyx-eval dense` uses unless told otherwise
(`--matcher`, or `matcher` in --attribute-params), for the dense table and its centre
baseline alike: one whole-image match per frame is most of a dense pass's time, and at
half resolution it costs about an eighth of the full-resolution SGBM (the ablation's
default). Its cost in IoU: docs/METHOD.md, "The dense body image"; its speed:
reports/bench/dense_throughput.json."""


def dense_attribute_params(params: dict[str, Any], matcher: str | None = None) -> dict[str, Any]:
    """The attribute parameters of a dense run: `params` with the disparity attribute's
    matcher set to `matcher`, else to the one `params` names, else to DENSE_MATCHER, so
    the settings (the tables' keys, dense.json, dense.md) always name the matcher. A
    `matcher` that contradicts `params` is one BodyxError line."""
    disparity = params.get("disparity", {})
    if not isinstance(disparity, dict):
        return params   # the settings say what is wrong with it
    given = disparity.get("matcher")
    if matcher is not None and given is not None and given != matcher:
        raise BodyxError(f"--matcher {matcher}: --attribute-params sets the disparity matcher to {given!r}; give one")
    return {**params, "disparity": {**disparity, "matcher": matcher or given or DENSE_MATCHER}}


def matcher_of(table: TableSettings) -> str | None:
    """The disparity matcher a table was built with (None without the disparity attribute)."""
    if "disparity" not in table.attributes:
        return None
    return str(table.attribute_params.get("disparity", {}).get("matcher", "sgbm"))


DENSE_CLASSIFIER_PARAMS = {"forest-oracle": {"n_estimators": 30}}
"""30 trees, not the forest's 100 (set for ~150 centre cells): on thousands of dense keys a
forest of 30 gives the same masks to rounding (paper seed 0, per patch row, all four
attributes: IoU 0.5647 with 30 trees, 0.5655 with 100) at a third of the cost, and the
per-row forests were most of a dense run's time (150 fits per subset)."""


@dataclass(frozen=True)
class DenseSettings:
    """What a dense run computes: `table` decides the dense table (its cache key hashes
    it, dense.json records it whole); the centre baseline's table is `centre_table()`."""

    table: DenseTableSettings = field(
        default_factory=lambda: DenseTableSettings(PAPER_ATTRIBUTES, dense_attribute_params({})))
    subsets: tuple[tuple[str, ...], ...] = PAPER_SETS
    classifiers: tuple[str, ...] = DENSE_CLASSIFIERS
    failure_policies: tuple[str, ...] = (FAILURE_POLICIES[0],)   # the primary; the others on request
    normalization: str = "minmax"
    centre: int = DEFAULT_CENTRE   # the baseline's centre region, and the pixels `iou_centre` scores
    seed: int = 0
    min_valid: int = DEFAULT_MIN_VALID
    max_fit: int | None = 20_000   # rows a classifier is fitted on (classifiers.protocol.score_cells)
    classifier_params: dict[str, dict[str, Any]] = field(default_factory=lambda: dict(DENSE_CLASSIFIER_PARAMS))

    def __post_init__(self) -> None:
        for subset in self.subsets:
            missing = [a for a in subset if a not in self.table.attributes]
            if not subset or missing:
                raise BodyxError(f"dense: attribute subset {subset_label(subset) or '(empty)'} needs attributes "
                                 f"outside --attributes ({', '.join(self.table.attributes)})")
        bad = [p for p in self.failure_policies if not is_failure_policy(p)]
        if not self.failure_policies or bad:
            raise BodyxError(f"--failure-policy: expected one or more of {FAILURE_POLICY_FORMAT}, "
                             f"got {', '.join(map(str, self.failure_policies)) or 'none'}")
        if self.normalization not in NORMALIZATIONS:
            raise BodyxError(f"--normalization: expected one of {', '.join(NORMALIZATIONS)}, got {self.normalization}")
        for name in self.classifiers:
            get_classifier(name)
        self.centre_table()   # a bad centre is one line naming it, before any work

    def centre_table(self) -> CellTableSettings:
        """The centre baseline's table: the dense table's shared choices (attributes and
        their parameters, quantizer, frames, truth) at the centre region `centre`, so it
        holds the same posture cells as the dense table."""
        shared = {f.name: getattr(self.table, f.name) for f in fields(TableSettings)}
        return CellTableSettings(**shared, centre=self.centre)

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> "DenseSettings":
        """The settings a report recorded (`asdict` in dense.json: tuples became lists)."""
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in record.items() if k in known}
        for name in ("classifiers", "failure_policies"):
            if name in values:
                values[name] = tuple(values[name])
        if "subsets" in values:
            values["subsets"] = tuple(tuple(s) for s in values["subsets"])
        if "table" in values:
            values["table"] = DenseTableSettings(**values["table"])
        return cls(**values)


def dense_rows_per_dataset(settings: DenseSettings) -> int:
    """How many rows `dense_rows` makes on one dataset (the scoring bar's unit): per
    failure policy, method and subset, every classifier (a single-attribute one on a
    single-attribute subset only) and the KEY_BOUND row."""
    per_subset = [1 + sum(1 for name in settings.classifiers
                          if len(subset) == 1 or not get_classifier(name).single_attribute)
                  for subset in settings.subsets]
    return len(settings.failure_policies) * len(METHODS) * sum(per_subset)


def dense_rows(dense: DenseTable, centre: CellTable, settings: DenseSettings, scene: str = "",
               on_rows: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """One row per method x failure policy x subset x classifier on one dataset (and the
    KEY_BOUND row of each method x policy x subset). `on_rows(1)` hears of every row as it
    is made (`dense_rows_per_dataset` in all)."""
    if not np.array_equal(dense.posture_ids, centre.cell_ids):
        raise BodyxError(f"{dense.dataset}: the dense and the centre table hold different posture cells "
                         f"(built with other quantizer or min_visits settings)")
    truth = PixelTruth(dense, settings.centre)
    rows_of_patch = dense.patch_grid.rows[dense.patch]
    key_texture = texture_of_cells(dense.dominant_part, dense.parts)
    cell_texture = texture_of_cells(centre.dominant_part, centre.parts)
    common = {"scene": scene, "dataset": dataset_label(dense), "n_cells": dense.n_cells, "n_keys": dense.q,
              "n_body_keys": int(dense.is_body.sum()), "normalization": settings.normalization,
              "patch": settings.table.patch, "stride": settings.table.stride}
    rows: list[dict[str, Any]] = []
    bounds = _key_bounds(dense, centre, truth, settings.centre)
    memo: dict[tuple, tuple[CellScores, list[str]]] = {}
    floor = float(dense.params.get("floor_ratio", 1e-3))
    for policy in settings.failure_policies:
        variance = dense.observing_variance(policy, min_valid=settings.min_valid)
        z_by_method = {
            "dense": normalize(variance, settings.normalization, floor),
            "dense-per-row": _per_row(variance, rows_of_patch, settings.normalization, floor),
            "centre": centre.normalized(policy, settings.normalization, min_valid=settings.min_valid),
        }
        for method in METHODS:
            table = centre if method == "centre" else dense
            for subset in settings.subsets:
                columns = [table.attributes.index(a) for a in subset]
                z = z_by_method[method][:, columns]
                fails = any(a in table.failing for a in subset)
                for name in settings.classifiers:
                    spec = get_classifier(name)
                    if spec.single_attribute and len(subset) > 1:
                        continue
                    key = (method, name, subset, policy if fails else "")
                    if key not in memo:
                        groups = rows_of_patch if method == "dense-per-row" else None
                        memo[key] = _scores(name, z, table, groups, settings)
                    scores, notes = memo[key]
                    masks = (centre_masks(dense, scores.predicted, settings.centre) if method == "centre"
                             else cell_masks(dense, scores.predicted))
                    texture = cell_texture if method == "centre" else key_texture
                    keys = cell_metrics(table.is_body, scores.predicted, scores.score, texture, fold=scores.fold)
                    rows.append({**common, "method": method, "attributes": subset_label(subset),
                                 "classifier": name, "uses_labels": spec.uses_labels, "failure_policy": policy,
                                 **truth.score(masks), "key_balanced_accuracy": keys["balanced_accuracy"],
                                 "key_auroc": keys["auroc"], "predicted_body_rows": int(scores.predicted.sum()),
                                 "note": "; ".join(notes)})
                    if on_rows is not None:
                        on_rows(1)
                rows.append({**common, "method": method, "attributes": subset_label(subset),
                             "classifier": KEY_BOUND, "uses_labels": True, "failure_policy": policy,
                             **bounds[method], "note": ""})
                if on_rows is not None:
                    on_rows(1)
    return rows


def _key_bounds(dense: DenseTable, centre: CellTable, truth: PixelTruth, centre_px: int) -> dict[str, dict[str, Any]]:
    """Per method, the scores of the best decisions one per key can reach (KEY_BOUND):
    the same for both dense methods (the same keys), and for the centre-only one its
    cells' decisions over the centre region."""
    total = int(truth.robot.sum(dtype=np.int64))
    out = {}
    for method, table, (robot, world) in (("dense", dense, key_pixels(dense, truth)),
                                          ("centre", centre, centre_pixels(truth))):
        best = best_key_decisions(robot, world, total)
        masks = centre_masks(dense, best, centre_px) if method == "centre" else cell_masks(dense, best)
        keys = cell_metrics(table.is_body, best, best.astype(float) - 0.5,
                            texture_of_cells(table.dominant_part, table.parts))
        out[method] = {**truth.score(masks), "key_balanced_accuracy": keys["balanced_accuracy"],
                       "key_auroc": keys["auroc"], "predicted_body_rows": int(best.sum())}
    out["dense-per-row"] = out["dense"]
    return out


def _per_row(variance: np.ndarray, rows: np.ndarray, normalization: str, floor: float) -> np.ndarray:
    """z normalized separately within each patch row."""
    z = np.full_like(variance, np.nan)
    for r in np.unique(rows):
        z[rows == r] = normalize(variance[rows == r], normalization, floor)
    return z


def _scores(name: str, z: np.ndarray, table: CellTable, groups: np.ndarray | None,
            settings: "DenseSettings") -> tuple[CellScores, list[str]]:
    """`judge` on all rows, or separately within each group (patch row): per-group scores
    and folds, concatenated (fold ids made distinct per group), notes collected."""
    fit = (settings.seed, settings.max_fit, settings.classifier_params.get(name))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DegenerateInputWarning)
        warnings.simplefilter("always", ConvergenceWarning)
        if groups is None:
            scores = judge(name, z, table.is_body, table.cell_coords, *fit)
            parts = [scores]
        else:
            score = np.full(len(z), np.nan)
            fold: np.ndarray | None = None
            parts = []
            for g in np.unique(groups):
                at = groups == g
                inner = judge(name, z[at], table.is_body[at], table.cell_coords[at], *fit)
                score[at] = inner.score
                if inner.fold is not None:
                    fold = np.full(len(z), -1) if fold is None else fold
                    fold[at] = inner.fold + 100 * int(g)
                parts.append(inner)
            scores = CellScores(score, fold=fold)
    notes = sorted({p.note for p in parts if p.note} |
                   {str(w.message) for w in caught if issubclass(w.category, (DegenerateInputWarning, ConvergenceWarning))})
    return scores, notes


def shown_decisions(table: DenseTable, settings: DenseSettings, classifier: str = "paper") -> np.ndarray:
    """(q,) the decisions the report's figures and the viewer show: `classifier` on the
    last attribute subset (the paper's all four), the first failure policy, pooled."""
    subset = list(settings.subsets[-1])
    z = table.subset(subset, settings.failure_policies[0], settings.normalization, min_valid=settings.min_valid)
    return _scores(classifier, z, table, None, settings)[0].predicted


GROUP = ("scene", "method", "attributes", "classifier", "failure_policy")


def aggregate_dense(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scene x method x subset x classifier x policy: the mean over datasets of every
    pixel and key metric with its 95 % bootstrap percentile interval (`<m>_ci_low`,
    `<m>_ci_high`, `<m>_n`)."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in GROUP), []).append(row)
    out = []
    for key, members in groups.items():
        agg: dict[str, Any] = {**dict(zip(GROUP, key)), "dataset": "ALL", "n_datasets": len(members),
                               "uses_labels": members[0]["uses_labels"]}
        for metric in (*PIXEL_METRICS, *KEY_METRICS):
            mean, low, high, n = mean_and_ci([m[metric] for m in members])
            agg.update({metric: mean, f"{metric}_ci_low": low, f"{metric}_ci_high": high, f"{metric}_n": n})
        agg["note"] = "; ".join(sorted({m["note"] for m in members if m["note"]}))
        out.append(agg)
    return out
