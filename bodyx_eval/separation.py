"""Label-free checks that a body/world split of the cells is real (rule "separation v2").

A two-component mixture splits any data, so before a split of z is read as body vs world
the robot needs evidence, from what it knows, that the split is (1) a property of the
cells and not of one fit, and (2) the split the invariance cue predicts. The old rule's
restart agreement (`fit_stability_`, bodyx_eval.classifiers._mixture) judges neither: it
asks whether EM restarts on the *same* cells reach the same labelling, i.e. how
multi-modal the likelihood is, and it is low (0.31-0.40) even where the split is right.
Here instead:

- `bootstrap_stability`: refit the classifier on bootstrap resamples of the cells and
  ask whether each refit labels every cell like the fit on all cells (median adjusted
  Rand index). A split that a resample of the same robot's cells reproduces is a
  property of the cells. Gate: STABILITY_MIN.
- `invariance_gap`: the cue's premise is that the body stays the same while the world
  changes between episodes. So the cells called body must put less of their variance
  between episodes (in excess of chance, `CellTable.between_excess`) than the cells
  called world. Uses when the robot drove, never the labels. Gate: INVARIANCE_MAX.
"""
from __future__ import annotations

import warnings

import numpy as np
from sklearn.metrics import adjusted_rand_score
from threadpoolctl import threadpool_limits

from bodyx_eval.classifiers import get_classifier

N_BOOT = 20
STABILITY_MIN = 0.5
"""Least median adjusted Rand index between the bootstrap refits' labels and the full
fit's labels for the split to count as reproducible (0 = chance agreement, 1 = the same
partition)."""
INVARIANCE_MAX = 0.0
"""The invariance gap (body median − world median of the per-cell between-episode
excess) must lie below this: the cells called body vary less between episodes than the
cells called world."""


def _labels(estimator, z: np.ndarray) -> np.ndarray | None:
    """The estimator's body/world labels of the cells, or None when it is degenerate
    (every cell in one class)."""
    labels = np.asarray(estimator.predict(z))
    return None if len(np.unique(labels)) < 2 else labels


def bootstrap_stability(classifier_name: str, z: np.ndarray, seed: int, n_boot: int = N_BOOT) -> float:
    """Median adjusted Rand index between the labels of `n_boot` refits of the classifier,
    each fitted on a bootstrap resample of the cells (rows of z drawn with replacement,
    numpy's default_rng(seed)) and applied to every cell, and the labels of the fit on all
    cells. Every fit is `get_classifier(name).factory(seed)` with one BLAS thread, as
    bodyx_eval.classifiers.protocol.score_cells fits an unsupervised classifier. A refit
    that raises or labels every cell alike counts as ARI 0 (so does every refit when the
    full fit itself labels every cell alike). Rows with NaN (no value) are left out, as
    bodyx_eval.ablation.judge leaves them out of the fit. NaN for fewer than 2 such rows."""
    z = np.asarray(z, dtype=np.float64)
    z = z[~np.isnan(z).any(axis=1)]
    if len(z) < 2:
        return float("nan")
    spec = get_classifier(classifier_name)
    rng = np.random.default_rng(seed)
    draws = [rng.integers(0, len(z), size=len(z)) for _ in range(n_boot)]
    with threadpool_limits(limits=1), warnings.catch_warnings():
        warnings.simplefilter("ignore")   # degenerate or unconverged refits are scored, not reported
        full = _labels(spec.factory(seed).fit(z), z)
        ari = []
        for rows in draws:
            try:
                labels = _labels(spec.factory(seed).fit(z[rows]), z)
            except (ValueError, np.linalg.LinAlgError, FloatingPointError):
                labels = None
            ari.append(0.0 if labels is None or full is None else float(adjusted_rand_score(full, labels)))
    return float(np.median(ari))


def invariance_gap(between_excess: np.ndarray, predicted: np.ndarray) -> float:
    """Median over the cells predicted body minus median over the cells predicted world of
    each cell's between-episode excess averaged over the subset's attributes.

    `between_excess`: (q, k) per cell and attribute of the subset, the between-episode
    share of the cell's variance minus the chance share (k−1)/(n−1)
    (`CellTable.between_excess`, the subset's columns); `predicted`: (q,) True = body.
    Cells whose excess is NaN for every attribute are left out; NaN when either side has
    no cell left. Negative = the body varies less between episodes than the world."""
    excess = np.asarray(between_excess, dtype=np.float64)
    if excess.ndim == 1:
        excess = excess[:, None]
    predicted = np.asarray(predicted, dtype=bool)
    if excess.shape[0] != predicted.shape[0]:
        raise ValueError(f"between_excess has {excess.shape[0]} cells, predicted {predicted.shape[0]}")
    defined = np.isfinite(excess).any(axis=1)
    per_cell = np.full(len(excess), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        per_cell[defined] = np.nanmean(excess[defined], axis=1)
    body, world = per_cell[defined & predicted], per_cell[defined & ~predicted]
    if body.size == 0 or world.size == 0:
        return float("nan")
    return float(np.median(body) - np.median(world))
