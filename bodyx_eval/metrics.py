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
from scipy.stats import bootstrap, rankdata

METRICS = ("balanced_accuracy", "mcc", "precision", "recall", "iou", "auroc",
           "recall_fine", "recall_coarse")
TEXTURES = ("fine", "coarse")


def _ratio(num: float, den: float) -> float:
    return float(num / den) if den > 0 else float("nan")


def auroc(is_body: np.ndarray, score: np.ndarray) -> float:
    """Area under the ROC curve of `score` for the body class: the probability that a
    random body cell scores above a random world cell (ties count half), via the
    Mann-Whitney rank sum. NaN without both classes or with a NaN score."""
    y = np.asarray(is_body, dtype=bool)
    s = np.asarray(score, dtype=np.float64)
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
                 texture: np.ndarray | None = None) -> dict[str, float]:
    """Every metric of METRICS for one judgement of q cells.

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
        "iou": _ratio(tp, tp + fp + fn),
        "auroc": auroc(y, s),
    }
    for kind in TEXTURES:
        part = y & (texture == kind) if texture is not None else np.zeros_like(y)
        out[f"recall_{kind}"] = _ratio(int((part & p).sum()), int(part.sum()))
    return out


def mean_and_ci(values, confidence: float = 0.95, n_resamples: int = 9999,
                seed: int = 0) -> tuple[float, float, float, int]:
    """(mean, low, high, n) over datasets, ignoring NaN (undefined) values.

    The interval is the percentile bootstrap of the mean (scipy.stats.bootstrap):
    with the handful of seeds a benchmark has, BCa's corrections are themselves noisy.
    Fewer than 2 values give no interval (NaN bounds); identical values give a
    zero-width one.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    n = int(v.size)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    mean = float(v.mean())
    if n < 2:
        return mean, float("nan"), float("nan"), n
    if np.ptp(v) == 0:
        return mean, mean, mean, n
    ci = bootstrap((v,), np.mean, confidence_level=confidence, n_resamples=n_resamples,
                   method="percentile", rng=np.random.default_rng(seed)).confidence_interval
    return mean, float(ci.low), float(ci.high), n
