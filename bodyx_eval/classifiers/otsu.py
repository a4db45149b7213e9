"""`otsu`: Otsu's threshold, the classic parameter-free split of a 1-D histogram,
on z itself for one attribute and on the first principal component of z for several.

The threshold maximizes the between-class variance w₀w₁(m₀ − m₁)² over every split
of the sorted values (exact, so no histogram bin count to choose)."""
from __future__ import annotations

import numpy as np
from sklearn.decomposition import PCA

from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier, lower_variance_side
from bodyx_eval.classifiers.registry import ClassifierSpec, register


def otsu_threshold(values: np.ndarray) -> float:
    """The split point (midway between neighbours) maximizing the between-class variance.

    Needs at least two distinct values.
    """
    v = np.sort(np.asarray(values, dtype=np.float64))
    n = v.size
    k = np.arange(1, n)                       # k values below the split
    below = np.cumsum(v)[:-1]
    m0 = below / k
    m1 = (v.sum() - below) / (n - k)
    between = (k / n) * (1 - k / n) * (m0 - m1) ** 2
    between[v[1:] == v[:-1]] = -np.inf        # a split must fall between distinct values
    i = int(np.argmax(between))
    return float((v[i] + v[i + 1]) / 2)


class OtsuClassifier(UnsupervisedBodyClassifier):
    """Otsu on the projection p = (z − mean)·u onto the first principal direction u.

    The body is the side of the threshold whose cells have the lower mean observing
    variance; decision_function is the signed distance to the threshold along u,
    positive on the body side. With one attribute u = ±1, i.e. Otsu on z.
    """

    def _fit_cells(self, X: np.ndarray) -> None:
        pca = PCA(n_components=1, svd_solver="full").fit(X)
        self.center_ = pca.mean_
        self.direction_ = pca.components_[0]
        p = (X - self.center_) @ self.direction_
        self.threshold_ = otsu_threshold(p)
        self.body_below_ = lower_variance_side(X, p < self.threshold_)

    def _score(self, X: np.ndarray) -> np.ndarray:
        distance = (X - self.center_) @ self.direction_ - self.threshold_
        return -distance if self.body_below_ else distance


register(ClassifierSpec(
    name="otsu",
    factory=lambda random_state: OtsuClassifier(),  # deterministic: no seed
    summary="Otsu threshold on z (one attribute) or on its first principal component",
    role="baseline",
))
