"""Scores of a body/world judgement of posture cells against the ground truth, and
their aggregation over several datasets (seeds).

Computed from the confusion counts here rather than by calling scikit-learn, so the
undefined cases are explicit: a ratio with an empty denominator is NaN (no body cell
predicted → precision NaN; no true cell of a part → that part's recall NaN), except
MCC which, as in scikit-learn, is 0 when any margin is empty (no information).
tests/test_metrics.py checks every value against scikit-learn on the same labels.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.stats import rankdata

from bodyx_eval.stats import bootstrap_ci

METRICS = ("balanced_accuracy", "mcc", "precision", "recall", "fpr", "iou", "auroc",
           "recall_fine", "recall_coarse")
TEXTURES = ("fine", "coarse")


def _ratio(num: float, den: float) -> float:
    return float(num / den) if den > 0 else float("nan")


def auroc(is_body: np.ndarray, score: np.ndarray, fold: np.ndarray | None = None) -> float:
    """Area under the ROC curve of `score` for the body class: the probability that a
    random body cell scores above a random world cell (ties count half), via the
    Mann-Whitney rank sum. NaN without both classes or with a NaN score.

    With `fold` (the test-fold index of each cell, for out-of-fold scores): the mean of
    the per-fold AUROCs over the folds that hold both classes (NaN if none). Scores of
    different fold models are not on one scale (each model has its own offset and
    spread), so ranking the pooled scores would compare cells across models and
    understate (or overstate) how well each model ranks the cells it was judged on."""
    y = np.asarray(is_body, dtype=bool)
    s = np.asarray(score, dtype=np.float64)
    if fold is not None:
        f = np.asarray(fold)
        if np.isnan(s).any():
            return float("nan")
        per_fold = [auroc(y[f == k], s[f == k]) for k in np.unique(f)]
        per_fold = [a for a in per_fold if not np.isnan(a)]
        return float(np.mean(per_fold)) if per_fold else float("nan")
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0 or np.isnan(s).any():
        return float("nan")
    ranks = rankdata(s)
    return float((ranks[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def texture_of_cells(dominant_part: np.ndarray, parts: Mapping[int, Mapping[str, str]]) -> np.ndarray:
    """The texture kind ('fine', 'coarse', 'plain', or '' for world) of each cell's
    dominant robot part."""
    lookup = {int(k): str(v["texture"]) for k, v in parts.items()}
    return np.array([lookup.get(int(k), "") if k else "" for k in dominant_part], dtype=object)


def cell_metrics(is_body: np.ndarray, predicted: np.ndarray, score: np.ndarray,
                 texture: np.ndarray | None = None,
                 fold: np.ndarray | None = None) -> dict[str, float]:
    """Every metric of METRICS for one judgement of q cells.

    fold (`CellScores.fold`, out-of-fold scores only) makes `auroc` the mean of the
    per-fold AUROCs (see `auroc`); the other metrics read the decisions, which are
    comparable across folds, and are computed over all cells either way.

    texture (from `texture_of_cells`) restricts recall to the true body cells whose
    dominant part has the fine or the coarse texture. A NaN score (a classifier that
    could not be evaluated) makes every metric NaN.
    """
    y = np.asarray(is_body, dtype=bool)
    s = np.asarray(score, dtype=np.float64)
    if np.isnan(s).any():
        return {m: float("nan") for m in METRICS}
    p = np.asarray(predicted, dtype=bool)
    tp, fp = int((y & p).sum()), int((~y & p).sum())
    fn, tn = int((y & ~p).sum()), int((~y & ~p).sum())
    tpr, tnr = _ratio(tp, tp + fn), _ratio(tn, tn + fp)
    defined = [r for r in (tpr, tnr) if not np.isnan(r)]
    margins = float(tp + fp) * (tp + fn) * (tn + fp) * (tn + fn)
    out = {
        "balanced_accuracy": float(np.mean(defined)) if defined else float("nan"),
        "mcc": float((tp * tn - fp * fn) / np.sqrt(margins)) if margins > 0 else 0.0,
        "precision": _ratio(tp, tp + fp),
        "recall": tpr,
        "fpr": _ratio(fp, fp + tn),   # world cells called body: the extraction's false positives
        "iou": _ratio(tp, tp + fp + fn),
        "auroc": auroc(y, s, fold),
    }
    for kind in TEXTURES:
        part = y & (texture == kind) if texture is not None else np.zeros_like(y)
        out[f"recall_{kind}"] = _ratio(int((part & p).sum()), int(part.sum()))
    return out


def mean_and_ci(values, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """(mean, low, high, n) over datasets (seeds), ignoring NaN (undefined) values: the
    seed-level percentile bootstrap of the mean, bodyx_eval.stats.bootstrap_ci (B = 4000
    resamples from a fixed seed, so the same values always give the same interval).

    The metrics are bounded, and this interval never leaves [min, max] of the values,
    hence never a metric's range. At small n it under-covers: at n = 3 seeds it is about
    the seeds' range (roughly a 75 % interval whatever `confidence` says), so it
    describes the spread over seeds; the claim verdicts use the exact sign-flip test
    (bodyx_eval.stats.sign_flip_p) for that reason.
    Fewer than 2 values give no interval (NaN bounds); identical values give a
    zero-width one. A paired difference between two configurations run on the same
    seeds is just mean_and_ci of the per-seed differences.
    """
    return bootstrap_ci(values, confidence)
