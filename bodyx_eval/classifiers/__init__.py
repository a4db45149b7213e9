"""Body/world classifiers of posture cells from their observing-variance vectors z.

Label convention for every classifier: `classes_ == [0, 1]`, 1 = body, 0 = world;
`decision_function(z) > 0` exactly where `predict(z) == 1`. The unsupervised ones
(`fit(z)` with y=None) name the body as the side with the lower mean observing variance,
which is the method's only prior (docs/METHOD.md, step 5).
"""
from __future__ import annotations

from bodyx.registry import import_submodules
from bodyx_eval.classifiers.registry import (
    CLASSIFIERS,
    ClassifierSpec,
    classifier_names,
    get_classifier,
    make_classifier,
    register,
)

import_submodules(__name__, __path__, skip={"registry", "protocol"})

__all__ = ["CLASSIFIERS", "ClassifierSpec", "classifier_names", "get_classifier", "make_classifier", "register"]
