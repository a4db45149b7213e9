"""The attribute registry: every module in this package defines attributes and
registers them with `@register`, so a new attribute is one new file here.

    ATTRIBUTES["luminance"]               # the class
    get_attribute("disparity", matcher="bm")  # an instance with parameters
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from typing import Any

from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, grey
from bodyx_eval.errors import BodyxError

ATTRIBUTES: dict[str, type[Attribute]] = {}

# The paper's four attributes, in its order (the rest are the extensions).
PAPER_ATTRIBUTES = ("disparity", "luminance", "chroma", "edge")


def register(cls: type[Attribute]) -> type[Attribute]:
    """Class decorator adding an attribute to ATTRIBUTES under `cls.name`."""
    if cls.name in ATTRIBUTES and ATTRIBUTES[cls.name] is not cls:
        raise ValueError(f"two attributes named {cls.name!r}")
    ATTRIBUTES[cls.name] = cls
    return cls


def get_attribute(name: str, **params: Any) -> Attribute:
    """An attribute instance by registry name; bad names or parameters are one BodyxError line."""
    if name not in ATTRIBUTES:
        raise BodyxError(f"unknown attribute '{name}'; valid: {', '.join(sorted(ATTRIBUTES))}")
    cls = ATTRIBUTES[name]
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self"}
    unknown = sorted(set(params) - accepted)
    if unknown:
        raise BodyxError(
            f"attribute '{name}': unknown parameter(s) {', '.join(unknown)}; valid: {', '.join(sorted(accepted)) or 'none'}"
        )
    try:
        return cls(**params)
    except (TypeError, ValueError) as exc:
        raise BodyxError(f"attribute '{name}': {exc}") from None


for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["ATTRIBUTES", "PAPER_ATTRIBUTES", "Attribute", "CentreRegion", "PatchGrid", "get_attribute", "grey", "register"]
