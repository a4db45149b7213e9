"""`hebbian`: the previous work's rule (Yoshikawa et al., the baseline the paper extends;
docs/METHOD.md "The previous work"). There, Hebbian learning strengthens the connection
between a posture node and a sensor node the more consistently they fire together, so
a connection weight grows as the sensation at that posture varies less: thresholding
the weight is thresholding the observing variance. The rule had two limits the paper
removes, and this baseline keeps both on purpose:

- one attribute only: the first column of z is used (the ablation runs `hebbian` on
  single-attribute subsets only);
- a threshold set by the designer, not learned: here fixed ONCE, before any data, at
  the middle of the normalized log-variance range (`HEBBIAN_THRESHOLD`), and never
  adapted to a dataset or an embodiment.
"""
from __future__ import annotations

import numpy as np

from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier
from bodyx_eval.classifiers.registry import ClassifierSpec, register

HEBBIAN_THRESHOLD = 0.5
"""Body where the normalized log observing variance is below this, i.e. in the lower
half of the common range to which `bodyx_eval` scales every attribute. Chosen a priori
as the one neutral value a designer could set without seeing a robot; not tuned."""


class HebbianClassifier(UnsupervisedBodyClassifier):
    """Fixed threshold on one attribute: decision_function = threshold − z[:, 0].

    fit learns nothing (it only checks the input): the threshold is the designer's.
    """

    learns_split = False

    def __init__(self, threshold: float = HEBBIAN_THRESHOLD):
        self.threshold = threshold

    def _fit_cells(self, X: np.ndarray) -> None:
        """Nothing to learn."""

    def _score(self, X: np.ndarray) -> np.ndarray:
        return self.threshold - X[:, 0]


register(ClassifierSpec(
    name="hebbian",
    factory=lambda random_state: HebbianClassifier(),  # deterministic: no seed
    summary="previous work: one attribute, threshold fixed a priori at the middle of "
            "the normalized range",
    role="previous work",
    single_attribute=True,
))
