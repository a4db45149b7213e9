"""`lda-oracle`: the upper bound. A linear discriminant trained on the ground truth
(USES LABELS: no robot could do this). It answers "how well can ANY linear rule on
these attributes separate body from world", so a gap between `paper` and the oracle is
the price of learning without labels, and a low oracle means the attributes, not the
method, fail. Evaluated with out-of-fold predictions over spatially grouped folds
(`bodyx_eval.classifiers.protocol`), so it is never scored on cells it was fitted on.
"""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis
from sklearn.utils.multiclass import unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data

from bodyx_eval.classifiers.registry import ClassifierSpec, register


class LdaOracle(ClassifierMixin, BaseEstimator):
    """scikit-learn's LDA with Ledoit-Wolf shrinkage (solver 'lsqr'), which keeps the
    pooled covariance well-conditioned with few cells or an attribute that barely
    varies; only classification is exposed (lsqr has no `transform`). Deterministic.

    Trained on y = is_body (0/1), decision_function > 0 means body, as for every
    classifier here. Labels with a single class are a ValueError: a discriminant
    needs both classes.
    """

    def fit(self, X, y):
        X, y = validate_data(self, X, y)
        if unique_labels(y).size < 2:
            raise ValueError("LdaOracle: the labels hold only one class; a discriminant "
                             "needs body and world cells")
        self.lda_ = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto").fit(X, y)
        self.classes_ = self.lda_.classes_
        return self

    def decision_function(self, X) -> np.ndarray:
        check_is_fitted(self, "lda_")
        return self.lda_.decision_function(validate_data(self, X, reset=False))

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self, "lda_")
        return self.lda_.predict(validate_data(self, X, reset=False))


register(ClassifierSpec(
    name="lda-oracle",
    factory=lambda random_state: LdaOracle(),  # deterministic: no seed
    summary="USES LABELS: supervised linear discriminant, spatially grouped "
            "cross-validation (upper bound)",
    rank=99,
    uses_labels=True,
))
