"""`chance`: the floor. Each cell is called body with probability `body_rate` (a fair
coin by default: an unsupervised floor cannot know the true body share), independently
of its observing variances. Its expected balanced accuracy and AUROC are 0.5 and its
MCC 0; anything a real classifier reaches must be read against these."""
from __future__ import annotations

import hashlib

import numpy as np
from sklearn.utils import check_random_state

from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier
from bodyx_eval.classifiers.registry import ClassifierSpec, register


class ChanceClassifier(UnsupervisedBodyClassifier):
    """Uniform random score u ∈ [0, 1) per cell; decision_function = body_rate − u.

    u is a hash of the cell's z and of a seed drawn from `random_state` at fit time, so
    the same fitted estimator gives the same answer for the same cell however the cells
    are batched or ordered (as a deterministic estimator must), while different seeds
    give independent coins.
    """

    learns_split = False

    def __init__(self, body_rate: float = 0.5, random_state=None):
        self.body_rate = body_rate
        self.random_state = random_state

    def _fit_cells(self, X: np.ndarray) -> None:
        if not 0.0 <= self.body_rate <= 1.0:
            raise ValueError(f"ChanceClassifier: body_rate must be in [0, 1], got {self.body_rate}")
        self.seed_ = int(check_random_state(self.random_state).randint(2**31 - 1))

    def _score(self, X: np.ndarray) -> np.ndarray:
        key = self.seed_.to_bytes(8, "little")
        u = np.array([
            int.from_bytes(hashlib.blake2b(np.ascontiguousarray(row).tobytes(), key=key,
                                           digest_size=8).digest(), "little") / 2.0**64
            for row in X
        ])
        return self.body_rate - u


register(ClassifierSpec(
    name="chance",
    factory=lambda random_state: ChanceClassifier(random_state=random_state),
    summary="a fair coin per cell, independent of z (the floor)",
    role="floor",
))
