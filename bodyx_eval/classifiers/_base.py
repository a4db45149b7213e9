"""What every unsupervised body/world classifier shares: input checks, the label
convention and the degenerate cases, so each classifier file holds only its rule."""
from __future__ import annotations

import warnings
from typing import ClassVar

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.validation import check_consistent_length, check_is_fitted, validate_data

BODY, WORLD = 1, 0


class DegenerateInputWarning(UserWarning):
    """The cells carry no information to split (e.g. identical observing variances):
    the classifier judges no cell to be body instead of inventing a split."""


def min_two_cells(estimator: BaseEstimator, X: np.ndarray) -> None:
    """Two classes need at least two cells; one cell is an error, not a guess."""
    if X.shape[0] < 2:
        raise ValueError(
            f"{type(estimator).__name__}: need at least 2 posture cells to tell body from "
            f"world, got n_samples={X.shape[0]}"
        )


def no_spread(X: np.ndarray) -> bool:
    """True when every cell has the same observing-variance vector (to rounding)."""
    scale = max(1.0, float(np.max(np.abs(X))))
    return bool(np.all(np.ptp(X, axis=0) <= 1e-12 * scale))


def lower_variance_side(X: np.ndarray, side: np.ndarray) -> bool:
    """Whether the cells where `side` is True have the lower mean observing variance:
    the method's one prior, "the body varies less" (docs/METHOD.md step 5)."""
    return bool(X[side].mean() < X[~side].mean())


class UnsupervisedBodyClassifier(ClassifierMixin, BaseEstimator):
    """Base of the classifiers that never see labels: `fit(z)` (y is accepted and
    ignored, as scikit-learn's clusterers do), `decision_function(z) > 0` = body.

    Subclasses implement `_fit_cells(X)` and `_score(X)`. Input with NaN or inf is
    rejected by scikit-learn's validation (ValueError naming it). For a classifier
    that learns a split from the data (`learns_split`), one cell is a ValueError and
    cells that all have the same z give a `DegenerateInputWarning`, a zero score
    everywhere and hence no body cell (`degenerate_` says why); a fixed rule
    (hebbian, chance) applies to any number of cells. `_fit_cells` may also declare the
    cells degenerate by returning the reason (e.g. the mixture when every EM restart
    collapsed), with the same consequences.
    """

    learns_split: ClassVar[bool] = True

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = False
        return tags

    def fit(self, X, y=None):
        """Fit on the cells' z. y is ignored (no labels), but when given it must have one
        entry per cell, so a caller's mismatch is not silently hidden."""
        X = validate_data(self, X, dtype=np.float64)
        if y is not None:
            check_consistent_length(X, y)
        self.classes_ = np.array([WORLD, BODY])
        if self.learns_split:
            min_two_cells(self, X)
        self.degenerate_ = None
        if self.learns_split and no_spread(X):
            self.n_iter_ = 0
            self._declare_degenerate(
                "all posture cells have identical observing variances: nothing to split, "
                "no cell judged body"
            )
        else:
            reason = self._fit_cells(X)
            if reason is not None:
                self._declare_degenerate(reason)
        return self

    def _declare_degenerate(self, reason: str) -> None:
        """From now on judge no cell body (zero score everywhere), and say why: a
        classifier that cannot find a split must not invent one."""
        self.degenerate_ = reason
        warnings.warn(f"{type(self).__name__}: {reason}", DegenerateInputWarning, stacklevel=3)

    def decision_function(self, X) -> np.ndarray:
        check_is_fitted(self, "classes_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        if self.degenerate_ is not None:
            return np.zeros(X.shape[0])
        return self._score(X)

    def predict(self, X) -> np.ndarray:
        return np.where(self.decision_function(X) > 0, BODY, WORLD)

    def _fit_cells(self, X: np.ndarray) -> str | None:  # pragma: no cover - abstract
        """Fit the rule on the cells. Return None, or the reason why the cells admit no
        split (then the classifier is degenerate: `degenerate_`, a warning, no body)."""
        raise NotImplementedError

    def _score(self, X: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError
