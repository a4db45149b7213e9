"""The registry of named body/world classifiers.

A classifier is one module in this package that calls `register(ClassifierSpec(...))`
at import time; `bodyx_eval.classifiers` imports every module, so adding a classifier
is adding one file. The spec carries what the evaluation protocol must know about an
estimator but cannot read from the scikit-learn API: whether it learns from the ground
truth (then its scores are cross-validated and tables mark it) and whether it is
defined only for one attribute.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from sklearn.base import BaseEstimator

from bodyx_eval.errors import BodyxError


@dataclass(frozen=True)
class ClassifierSpec:
    """One named classifier.

    factory(random_state) returns an unfitted scikit-learn estimator whose
    `decision_function` is positive for body cells (`classes_ == [0, 1]`, 1 = body).
    """

    name: str
    factory: Callable[[int | None], BaseEstimator]
    summary: str
    rank: int  # position in tables: the method first, the floor and the oracle last
    uses_labels: bool = False
    single_attribute: bool = False


_CLASSIFIERS: dict[str, ClassifierSpec] = {}


def register(spec: ClassifierSpec) -> ClassifierSpec:
    if spec.name in _CLASSIFIERS:
        raise RuntimeError(f"classifier {spec.name!r} registered twice")
    _CLASSIFIERS[spec.name] = spec
    return spec


def classifier_names() -> list[str]:
    """Every registered name, in table order."""
    return [s.name for s in sorted(_CLASSIFIERS.values(), key=lambda s: (s.rank, s.name))]


def get_classifier(name: str) -> ClassifierSpec:
    try:
        return _CLASSIFIERS[name]
    except KeyError:
        raise BodyxError(
            f"unknown classifier {name!r}; expected one of: {', '.join(classifier_names())}"
        ) from None


def make_classifier(name: str, random_state: int | None = 0) -> BaseEstimator:
    """A fresh, unfitted estimator for the named classifier."""
    return get_classifier(name).factory(random_state)
