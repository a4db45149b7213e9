"""`forest-oracle`: the non-linear ceiling. A random forest trained on the ground truth
(USES LABELS: no robot could do this). `lda-oracle` only answers "how well can a
*linear* rule on these attributes separate body from world"; when the body's cells
are not on one side of a plane in z (e.g. two body groups on either side of the
world), a low linear oracle says nothing about the attributes. The forest bounds what
any rule on z could reach, so a gap between it and `lda-oracle` shows the structure is
non-linear, and a low forest means the attributes themselves fail. Scored out of fold
over spatially grouped folds (`bodyx_eval.classifiers.protocol`), like every oracle.
"""
from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.ensemble import RandomForestClassifier
from sklearn.utils.multiclass import check_classification_targets, type_of_target, unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data

from bodyx_eval.classifiers.registry import ClassifierSpec, register


class ForestOracle(ClassifierMixin, BaseEstimator):
    """A class-balanced random forest (`class_weight="balanced"`): body cells are the
    minority (~30 %), and a ceiling for balanced accuracy must not be bought by leaning
    towards the majority class. `min_samples_leaf=2` keeps single cells from being
    memorized as leaves, so the probabilities are not all 0 or 1. 100 trees: on ~150
    cells more trees change the out-of-fold decisions by rounding only, and the
    ablation fits the forest thousands of times. One job: the
    protocol runs single-threaded and parallelizes across datasets.

    Trained on y = is_body; binary only. decision_function = P(classes_[1] | z) − 0.5,
    so > 0 means body when classes_ == [0, 1], as for every classifier here (ties at
    0.5 are world, as for the forest's own predict). Labels with a single class are a
    ValueError: a ceiling needs both classes.
    """

    def __init__(self, n_estimators: int = 100, class_weight="balanced",
                 min_samples_leaf: int = 2, random_state=None):
        self.n_estimators = n_estimators
        self.class_weight = class_weight
        self.min_samples_leaf = min_samples_leaf
        self.random_state = random_state

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False
        return tags

    def fit(self, X, y):
        X, y = validate_data(self, X, y)
        check_classification_targets(y)
        y_type = type_of_target(y, input_name="y", raise_unknown=True)
        if y_type != "binary":
            raise ValueError("ForestOracle: Only binary classification is supported (body "
                             f"or world). The type of the target is {y_type}.")
        if unique_labels(y).size < 2:
            raise ValueError("ForestOracle: the labels hold only one class; a ceiling "
                             "needs body and world cells")
        self.forest_ = RandomForestClassifier(
            n_estimators=self.n_estimators, class_weight=self.class_weight,
            min_samples_leaf=self.min_samples_leaf, random_state=self.random_state, n_jobs=1,
        ).fit(X, y)
        self.classes_ = self.forest_.classes_
        return self

    def predict_proba(self, X) -> np.ndarray:
        check_is_fitted(self, "forest_")
        return self.forest_.predict_proba(validate_data(self, X, reset=False))

    def decision_function(self, X) -> np.ndarray:
        return self.predict_proba(X)[:, 1] - 0.5

    def predict(self, X) -> np.ndarray:
        body = self.decision_function(X) > 0   # checks fitted before classes_ is read
        return self.classes_[body.astype(int)]


register(ClassifierSpec(
    name="forest-oracle",
    factory=lambda random_state: ForestOracle(random_state=random_state),
    summary="USES LABELS: supervised class-balanced random forest, spatially grouped "
            "cross-validation (non-linear upper bound)",
    role="ceiling",
    uses_labels=True,
))
