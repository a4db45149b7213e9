"""The registry of named body/world classifiers.

A classifier is one module in this package that calls `register(ClassifierSpec(...))`
at import time; `bodyx_eval.classifiers` imports every module, so adding a classifier
is adding one file (or, out of tree, an entry point in the `bodyx.classifiers` group
naming a ClassifierSpec: bodyx.registry). The spec carries what the evaluation protocol
must know about an estimator but cannot read from the scikit-learn API: its role in the
comparison (which orders the tables), whether it learns from the ground truth (then its
scores are cross-validated and tables mark it) and whether it is defined only for one
attribute.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sklearn.base import BaseEstimator

from bodyx.registry import Registry
from bodyx_eval.errors import BodyxError

# Table order, by what a classifier is for: the paper's method, then what it is compared
# with (other unsupervised rules, then the previous work it improves on), then the bounds
# that frame every score, the floor (chance) and the ceilings (supervised oracles).
ROLES = ("method", "baseline", "previous work", "floor", "ceiling")


@dataclass(frozen=True)
class ClassifierSpec:
    """One named classifier.

    factory(random_state) returns an unfitted scikit-learn estimator whose
    `decision_function` is positive for body cells (`classes_ == [0, 1]`, 1 = body).
    """

    name: str
    factory: Callable[[int | None], BaseEstimator]
    summary: str
    role: str  # one of ROLES: where the classifier sits in every table
    uses_labels: bool = False
    single_attribute: bool = False


CLASSIFIERS: Registry[ClassifierSpec] = Registry("classifier", BodyxError, roles=ROLES)

register = CLASSIFIERS.register
classifier_names = CLASSIFIERS.names   # every registered name, in table order
get_classifier = CLASSIFIERS.get


def make_classifier(name: str, random_state: int | None = 0) -> BaseEstimator:
    """A fresh, unfitted estimator for the named classifier."""
    return get_classifier(name).factory(random_state)
