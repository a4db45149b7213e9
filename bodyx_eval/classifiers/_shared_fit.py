"""One fit shared by the classifiers that differ only in the decision they take from it.

`paper` and `gmm-map` fit the same mixture (50 EM restarts) and take different decisions
from it. The evaluation scores every classifier on the same rows one after the other,
so the second would repeat the first's fit: on the
dense table (~10^5 keys, per patch row 30 fits per subset) that is most of the
scoring time. A fit is reused only when it is the same computation: the same function,
the same parameters, byte-identical arrays and a seed given as an integer (a
RandomState or None draws differently each time, so it is never reused). Warnings the
fit raised are raised again on every reuse, so the notes a table shows do not depend
on which classifier ran first.
"""
from __future__ import annotations

import hashlib
import numbers
import warnings
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")
KEEP = 4   # such classifiers score back to back: a few entries suffice, memory stays bounded
_FITS: OrderedDict[str, tuple[Any, list[warnings.WarningMessage]]] = OrderedDict()


def shared_fit(fit: Callable[[], T], name: str, arrays: tuple[np.ndarray, ...], params: dict[str, Any]) -> T:
    """fit(), or the result of the same fit made before (see the module docstring).
    The result is shared, not copied: callers only read it."""
    seed = params.get("random_state")
    if not isinstance(seed, numbers.Integral) or isinstance(seed, bool):
        return fit()
    digest = hashlib.sha256(f"{name}|{sorted(params.items())!r}".encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        digest.update(f"{a.dtype}{a.shape}".encode())
        digest.update(a.tobytes())
    key = digest.hexdigest()
    if key in _FITS:
        _FITS.move_to_end(key)
        result, caught = _FITS[key]
    else:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = fit()
        _FITS[key] = (result, list(caught))
        while len(_FITS) > KEEP:
            _FITS.popitem(last=False)
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=3)
    return result
