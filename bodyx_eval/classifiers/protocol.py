"""How a classifier is scored on one cell table: the evaluation protocol.

Unsupervised classifiers work as the robot does: fit on all cells of a dataset, judge
those same cells (nothing is held out because no label is used). A classifier that
uses labels is fitted on some cells and scored on the others (out-of-fold; the fold of
each cell is returned, because the fold models' scores are not on one scale and a
ranking metric such as AUROC must be computed within folds). Folds are
groups of spatially contiguous posture cells (blocks of the quantizer grid), because
neighbouring cells look at nearly the same thing: random folds would let the oracle
read the answer off a neighbour. Blocks alone still leave that leak at every block's
edge: the training cells right across the border of a test block look at nearly what
the test block's edge cells look at, so the ceiling would read those answers off the
test block's neighbours. Each fold therefore also drops from its training set every cell
within `BUFFER_CELLS` grid steps (Chebyshev distance) of a test cell (`buffered_train`).

Fits run with one BLAS/OpenMP thread: on a few hundred cells thread start-up costs far
more than the arithmetic (measured ~25x slower EM with the default pool on 2 cores),
and the ablation parallelizes across datasets instead.
"""
from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field

import numpy as np
from sklearn.model_selection import StratifiedGroupKFold
from threadpoolctl import threadpool_limits

from bodyx_eval.classifiers.registry import get_classifier

BLOCKS_PER_AXIS = 4   # the grid is cut into about 4 × 4 blocks of cells (for 2 joints)
MAX_FOLDS = 5
BUFFER_CELLS = 1
"""Training cells within this Chebyshev distance (in grid steps) of any test cell are
left out of that fold's training set: a neighbouring posture cell looks at nearly the
same thing, so without a buffer a ceiling reads the answer off the test block's
neighbours. 0 = no buffer (plain spatially grouped folds)."""
DIAGNOSTICS = ("fit_stability", "n_proper", "bic_gain", "separated")
"""Fit diagnostics copied from a fitted estimator's `<name>_` attribute when it has one
(the mixture classifiers: see `bodyx_eval.classifiers._mixture`)."""


@dataclass(frozen=True)
class CellScores:
    """Decision scores (> 0 = body) for every cell, or NaN with the reason in `note`.

    `fold`: for out-of-fold scores, the test-fold index of each cell. Scores from
    different fold models are not on one scale, so a ranking metric must be computed
    per fold (`bodyx_eval.metrics.cell_metrics(..., fold=)`). None for unsupervised
    classifiers, which are fitted and judged on all cells at once.
    `diagnostics`: how trustworthy the fit is (DIAGNOSTICS that the estimator reports;
    empty when it reports none).
    """

    score: np.ndarray
    note: str = ""
    fold: np.ndarray | None = None
    diagnostics: dict = field(default_factory=dict)

    @property
    def predicted(self) -> np.ndarray:
        return self.score > 0


def spatial_groups(cell_coords: np.ndarray, blocks_per_axis: int = BLOCKS_PER_AXIS) -> np.ndarray:
    """Group id per cell: its block when each grid axis is cut into `blocks_per_axis`
    runs of consecutive indices. A table without grid coordinates (J = 0) gives one
    group per cell, i.e. ordinary stratified folds."""
    coords = np.asarray(cell_coords)
    if coords.ndim != 2 or coords.shape[1] == 0:
        return np.arange(len(coords))
    span = coords.max(axis=0) - coords.min(axis=0) + 1
    size = np.maximum(1, np.ceil(span / blocks_per_axis)).astype(int)
    blocks = (coords - coords.min(axis=0)) // size
    return np.unique(blocks, axis=0, return_inverse=True)[1].reshape(-1)


def buffered_train(train: np.ndarray, test: np.ndarray, cell_coords: np.ndarray,
                   buffer: int = BUFFER_CELLS) -> np.ndarray:
    """The training indices `train` without every cell whose grid coordinates lie within
    Chebyshev distance `buffer` of some test cell (`test` indices; `cell_coords` (q, J)
    integer grid indices). A table without grid coordinates (J = 0), or buffer 0, has no
    buffer: `train` unchanged."""
    coords = np.asarray(cell_coords)
    train, test = np.asarray(train), np.asarray(test)
    if buffer <= 0 or coords.ndim != 2 or coords.shape[1] == 0 or test.size == 0 or train.size == 0:
        return train
    coords = coords.astype(np.int64)
    low = coords.min(axis=0) - buffer
    dims = tuple(int(d) for d in coords.max(axis=0) - low + buffer + 1)
    test_cells = np.unique(coords[test], axis=0)
    offsets = np.array(list(itertools.product(range(-buffer, buffer + 1), repeat=coords.shape[1])))
    near = (test_cells[:, None, :] + offsets[None]).reshape(-1, coords.shape[1])
    near_codes = np.unique(np.ravel_multi_index(tuple((near - low).T), dims))
    train_codes = np.ravel_multi_index(tuple((coords[train] - low).T), dims)
    return train[~np.isin(train_codes, near_codes)]


def score_cells(name: str, z: np.ndarray, is_body: np.ndarray, cell_coords: np.ndarray,
                random_state: int = 0, max_fit: int | None = None,
                params: dict | None = None, buffer: int = BUFFER_CELLS) -> CellScores:
    """Decision scores of classifier `name` on the cells (rows of z).

    `max_fit`: fit on at most this many rows, drawn at random (seeded by
    `random_state`), and score every row: the dense table has ~10^5 keys, where 50 EM
    restarts or a forest per fold on all of them would cost minutes per subset while a
    sample of 2 x 10^4 rows pins a 2-component mixture in 4-D just as well. A supervised
    ceiling samples within each training fold, so held-out rows stay held out.
    `params`: estimator parameters set on every fresh estimator (scikit-learn's
    `set_params`), e.g. fewer trees for a forest on 10^4 rows.
    `buffer`: a supervised ceiling's training cells within this Chebyshev grid distance of
    the fold's test cells are dropped (BUFFER_CELLS; 0 = plain spatial folds)."""
    spec = get_classifier(name)
    factory = spec.factory if not params else (lambda seed: spec.factory(seed).set_params(**params))
    rng = np.random.default_rng(random_state)
    with threadpool_limits(limits=1):
        if not spec.uses_labels:
            estimator = factory(random_state).fit(z[_sample(len(z), max_fit, rng)])
            return CellScores(estimator.decision_function(z), diagnostics=diagnostics(estimator))
        return _out_of_fold(factory, z, np.asarray(is_body, dtype=int), spatial_groups(cell_coords), random_state,
                            lambda rows: rows[_sample(len(rows), max_fit, rng)], cell_coords=cell_coords, buffer=buffer)


def _sample(n: int, max_fit: int | None, rng: np.random.Generator) -> np.ndarray | slice:
    """Indices of at most `max_fit` of n rows, sorted (all of them: a plain slice)."""
    if max_fit is None or n <= max_fit:
        return slice(None)
    return np.sort(rng.choice(n, size=max_fit, replace=False))


def diagnostics(estimator) -> dict:
    """The DIAGNOSTICS the fitted estimator has, as plain Python numbers."""
    out = {}
    for name in DIAGNOSTICS:
        if hasattr(estimator, f"{name}_"):
            value = getattr(estimator, f"{name}_")
            out[name] = value.item() if isinstance(value, np.generic) else value
    return out


def _out_of_fold(factory, z, y, groups, random_state, subsample=lambda rows: rows,
                 cell_coords: np.ndarray | None = None, buffer: int = 0) -> CellScores:
    nan = np.full(len(y), np.nan)
    # scikit-learn refuses more folds than the larger class has members (tiny tables)
    n_folds = min(MAX_FOLDS, len(np.unique(groups)), int(np.bincount(y).max()))
    if n_folds < 2 or len(np.unique(y)) < 2:
        return CellScores(nan, "needs body and world cells in at least 2 spatial blocks")
    score = nan.copy()
    fold = np.full(len(y), -1)
    folds = StratifiedGroupKFold(n_splits=n_folds, shuffle=True, random_state=random_state)
    with warnings.catch_warnings():  # "least populated class has fewer members than n_splits"
        warnings.simplefilter("ignore", UserWarning)
        splits = list(folds.split(z, y, groups))
    for k, (train, test) in enumerate(splits):
        if cell_coords is not None:
            train = buffered_train(train, test, cell_coords, buffer)
        if len(np.unique(y[train])) < 2:
            return CellScores(nan, "a training fold has only one class (too few body blocks)")
        if len(train) <= 2:   # a discriminant needs more samples than classes
            return CellScores(nan, "a training fold has 2 cells or fewer")
        fit = subsample(train)
        score[test] = factory(random_state).fit(z[fit], y[fit]).decision_function(z[test])
        fold[test] = k
    return CellScores(score, fold=fold)
