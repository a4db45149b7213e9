"""The generator's named choices as `bodyx-generate --help` lists them, standard library
only: the help must answer before pydantic and the schema load (`generate.cli`).

The values themselves live with the config (`generate.config.PRESETS`,
`bodyx.schema.config.RENDERERS`), which checks them when the config is built;
tests/test_startup.py keeps these names equal to those.
"""
from __future__ import annotations

PRESET_NAMES = ("paper", "static", "large-room", "paper-160", "moving-arm", "tiny")
RENDERERS = ("auto", "egl", "tiny")
