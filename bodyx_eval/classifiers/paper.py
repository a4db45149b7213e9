"""`paper`: the seed paper's method (Yoshikawa et al. 2004; docs/METHOD.md eq. 2-8).

EM fits a two-component Gaussian mixture to the cells' observing-variance vectors;
the component with the lower mean variance is the body; Fisher's linear discriminant
through the midpoint of the two means decides:

    g(z) = (μ_b − μ_e)ᵀ (w_b Σ_b + w_e Σ_e)⁻¹ (z − (μ_b + μ_e)/2),   body where g > 0.

As κ ∝ (μ_b − μ_e) points towards the body mean, g is positive near μ_b.
(w_b Σ_b + w_e Σ_e is symmetric, so the paper's inverse-transpose is the inverse.)
"""
from __future__ import annotations

import numpy as np

from bodyx_eval.classifiers._mixture import MixtureBodyClassifier
from bodyx_eval.classifiers.registry import ClassifierSpec, register


class PaperClassifier(MixtureBodyClassifier):
    """Gaussian mixture by EM + Fisher discriminant through the midpoint of the means.

    Fitted attributes: those of `MixtureBodyClassifier` (`mixture_`, the best EM
    restart that did not collapse onto a spike of identical cells, `body_component_`,
    `world_component_`, `fit_stability_`, `bic_gain_`, `separated_`, ...) and
    g(z) = z·`coef_` + `intercept_` (eq. 6: κ and κ₀).
    """

    def _fit_decision(self, X: np.ndarray) -> None:
        w, mu, cov = self.mixture_.weights_, self.mixture_.means_, self.mixture_.covariances_
        b, e = self.body_component_, self.world_component_
        pooled = w[b] * cov[b] + w[e] * cov[e]
        self.coef_ = np.linalg.solve(pooled, mu[b] - mu[e])   # κ, eq. (7)
        self.intercept_ = float(-self.coef_ @ (mu[b] + mu[e]) / 2)  # κ₀: the midpoint, eq. (8)

    def _score(self, X: np.ndarray) -> np.ndarray:
        return X @ self.coef_ + self.intercept_


register(ClassifierSpec(
    name="paper",
    factory=lambda random_state: PaperClassifier(random_state=random_state),
    summary="2-component Gaussian mixture by EM; Fisher discriminant through the midpoint "
            "of the means (the paper, eq. 8)",
    role="method",
))
