"""`gmm-map`: the paper's mixture with the Bayes (maximum a posteriori) decision instead
of the Fisher midpoint line. It shows what the linear, midpoint simplification costs:
with unequal covariances or weights the posterior boundary is quadratic and shifted."""
from __future__ import annotations

import numpy as np
from scipy.stats import multivariate_normal

from bodyx_eval.classifiers._mixture import MixtureBodyClassifier
from bodyx_eval.classifiers.registry import ClassifierSpec, register


class GmmMapClassifier(MixtureBodyClassifier):
    """Body where the posterior p(body | z) > p(world | z).

    decision_function is the log posterior odds
    log w_b N(z; μ_b, Σ_b) − log w_e N(z; μ_e, Σ_e), computed in log space so that
    cells far in the tails keep a finite, ordered score (AUROC needs it).
    """

    def _log_joint(self, X: np.ndarray, k: int) -> np.ndarray:
        m = self.mixture_
        return np.log(m.weights_[k]) + multivariate_normal(
            m.means_[k], m.covariances_[k], allow_singular=True).logpdf(X).reshape(-1)

    def _score(self, X: np.ndarray) -> np.ndarray:
        return self._log_joint(X, self.body_component_) - self._log_joint(X, self.world_component_)


register(ClassifierSpec(
    name="gmm-map",
    factory=lambda random_state: GmmMapClassifier(random_state=random_state),
    summary="the same mixture, maximum-posterior decision",
    role="baseline",
))
