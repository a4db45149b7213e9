"""The attribute registry: every module in this package defines attributes and
registers them with `@register`, so a new attribute is one new file here (or, out of
tree, an entry point in the `bodyx.attributes` group: bodyx.registry).

    ATTRIBUTES["luminance"]               # the class
    get_attribute("disparity", matcher="bm")  # an instance with parameters
"""

from __future__ import annotations

from bodyx.registry import Registry, import_submodules
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, grey
from bodyx_eval.errors import BodyxError

ATTRIBUTES: Registry[type[Attribute]] = Registry("attribute", BodyxError)

# The paper's four attributes, in its order (the rest are the extensions).
PAPER_ATTRIBUTES = ("disparity", "luminance", "chroma", "edge")

register = ATTRIBUTES.register
get_attribute = ATTRIBUTES.create   # an instance by name; bad names or parameters are one BodyxError line

import_submodules(__name__, __path__, skip={"base"})

__all__ = ["ATTRIBUTES", "PAPER_ATTRIBUTES", "Attribute", "CentreRegion", "PatchGrid", "get_attribute", "grey", "register"]
