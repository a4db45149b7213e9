"""PyBullet, imported once with its C-level banner ("pybullet build time ...") silenced,
so that the CLI's stderr carries only our own lines (one-line errors stay one line)."""
from __future__ import annotations

import os

_saved = os.dup(2)
try:
    _null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(_null, 2)
    os.close(_null)
    import pybullet as p  # noqa: E402
finally:
    os.dup2(_saved, 2)
    os.close(_saved)

__all__ = ["p"]
