"""The two-component Gaussian mixture of observing-variance vectors (METHOD.md eq. 2-5),
shared by `paper` (Fisher midpoint decision) and `gmm-map` (posterior decision)."""
from __future__ import annotations

import numpy as np
from sklearn.mixture import GaussianMixture

from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier


def fit_body_world_mixture(
    X: np.ndarray, *, n_init: int, max_iter: int, tol: float, reg_covar: float,
    random_state: int | np.random.RandomState | None,
) -> tuple[GaussianMixture, int, int]:
    """Fit p(z) = w_b N(μ_b, Σ_b) + w_e N(μ_e, Σ_e) by EM (full covariances, `n_init`
    restarts keeping the best likelihood) and return (mixture, body index, world index).

    The body is the component whose mean has the lower mean observing variance: the
    only prior the method has. `reg_covar` keeps Σ invertible when an attribute has
    (almost) no spread within one component, which happens on real data.
    """
    mixture = GaussianMixture(
        n_components=2, covariance_type="full", n_init=n_init, max_iter=max_iter, tol=tol,
        reg_covar=reg_covar, random_state=random_state,
    ).fit(X)
    body = int(np.argmin(mixture.means_.mean(axis=1)))
    return mixture, body, 1 - body


class MixtureBodyClassifier(UnsupervisedBodyClassifier):
    """Base of the classifiers that fit the body/world mixture; they differ only in the decision."""

    def __init__(self, n_init: int = 5, max_iter: int = 500, tol: float = 1e-4,
                 reg_covar: float = 1e-6, random_state=None):
        self.n_init = n_init
        self.max_iter = max_iter
        self.tol = tol
        self.reg_covar = reg_covar
        self.random_state = random_state

    def _fit_cells(self, X: np.ndarray) -> None:
        self.mixture_, self.body_component_, self.world_component_ = fit_body_world_mixture(
            X, n_init=self.n_init, max_iter=self.max_iter, tol=self.tol,
            reg_covar=self.reg_covar, random_state=self.random_state,
        )
        self.n_iter_ = self.mixture_.n_iter_
