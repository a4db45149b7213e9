"""Body/world classifiers of posture cells from their observing-variance vectors z.

Label convention for every classifier: `classes_ == [0, 1]`, 1 = body, 0 = world;
`decision_function(z) > 0` exactly where `predict(z) == 1`. The unsupervised ones
(`fit(z)` with y=None) name the body as the side with the lower mean observing variance,
which is the method's only prior (docs/METHOD.md, step 5).
"""
from __future__ import annotations

import importlib
import pkgutil

from bodyx_eval.classifiers.registry import (
    ClassifierSpec,
    classifier_names,
    get_classifier,
    make_classifier,
    register,
)

_INFRASTRUCTURE = {"registry", "protocol"}
for _module in pkgutil.iter_modules(__path__):
    if not _module.name.startswith("_") and _module.name not in _INFRASTRUCTURE:
        importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["ClassifierSpec", "classifier_names", "get_classifier", "make_classifier", "register"]
