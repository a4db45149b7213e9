"""`kmeans`: k-means with k = 2 on z, the plainest unsupervised split. Unlike the
paper's mixture it assumes equal, spherical spreads for body and world."""
from __future__ import annotations

import numpy as np
from sklearn.cluster import KMeans

from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier
from bodyx_eval.classifiers.registry import ClassifierSpec, register


class KMeansClassifier(UnsupervisedBodyClassifier):
    """Two k-means clusters; the body is the one whose centre has the lower mean
    observing variance. decision_function = ‖z − c_world‖² − ‖z − c_body‖², positive
    where z is nearer the body centre (a linear function of z: the bisecting plane)."""

    def __init__(self, n_init: int = 10, max_iter: int = 300, random_state=None):
        self.n_init = n_init
        self.max_iter = max_iter
        self.random_state = random_state

    def _fit_cells(self, X: np.ndarray) -> None:
        self.kmeans_ = KMeans(n_clusters=2, n_init=self.n_init, max_iter=self.max_iter,
                              random_state=self.random_state).fit(X)
        self.n_iter_ = self.kmeans_.n_iter_
        centres = self.kmeans_.cluster_centers_
        b = int(np.argmin(centres.mean(axis=1)))
        self.body_centre_, self.world_centre_ = centres[b], centres[1 - b]

    def _score(self, X: np.ndarray) -> np.ndarray:
        return (((X - self.world_centre_) ** 2).sum(axis=1)
                - ((X - self.body_centre_) ** 2).sum(axis=1))


register(ClassifierSpec(
    name="kmeans",
    factory=lambda random_state: KMeansClassifier(random_state=random_state),
    summary="k-means (k = 2); body = the centre with the lower mean variance",
    role="baseline",
))
