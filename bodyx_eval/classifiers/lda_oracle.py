"""`lda-oracle`: the linear ceiling. A linear discriminant trained on the ground truth
(USES LABELS: no robot could do this). It answers "how well can a linear rule on
these attributes separate body from world", so a gap between `paper` (itself linear)
and the oracle is the price of learning without labels. It bounds linear rules only:
when the body is not on one side of a plane in z, `forest-oracle` is the ceiling, and
only a low forest says the attributes, not the method, fail. Evaluated with out-of-fold predictions over spatially grouped folds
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

    Equal class priors ([0.5, 0.5] for body/world), not the training shares (~30 %
    body): with the training priors the threshold moves towards the minority class,
    which lowers the body recall and hence balanced accuracy, the very metric the
    oracle is a ceiling for. A ceiling of balanced accuracy must weigh both classes
    alike (uniform priors also for the multi-class data of scikit-learn's checks).

    Trained on y = is_body (0/1), decision_function > 0 means body, as for every
    classifier here. Labels with a single class are a ValueError: a discriminant
    needs both classes.
    """

    def fit(self, X, y):
        X, y = validate_data(self, X, y)
        n_classes = unique_labels(y).size
        if n_classes < 2:
            raise ValueError("LdaOracle: the labels hold only one class; a discriminant "
                             "needs body and world cells")
        self.lda_ = LinearDiscriminantAnalysis(
            solver="lsqr", shrinkage="auto", priors=np.full(n_classes, 1.0 / n_classes)).fit(X, y)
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
    summary="USES LABELS: supervised linear discriminant (equal priors), spatially "
            "grouped cross-validation (linear upper bound)",
    role="ceiling",
    uses_labels=True,
))
