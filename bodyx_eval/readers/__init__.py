"""Shard readers, one module per format, mirroring `generate/writers/`.

A reader is a `FrameSource` registered in `READERS` under the manifest's shard `format`.
The built-in formats live here as `bodyx_eval/readers/<format>.py` and are imported the
first time a shard of that format is met (MCAP's dependencies are not loaded for a
Parquet dataset); an out-of-tree reader is an entry point in the `bodyx.readers` group.
"""
from __future__ import annotations

import importlib

from bodyx.registry import Registry
from bodyx_eval.errors import BodyxError
from bodyx_eval.readers.base import FrameSource, decode_image

READERS: Registry[type[FrameSource]] = Registry("reader", BodyxError, key="format")
BUILTIN_FORMATS = ("parquet", "mcap")


def get_frame_source(fmt: str) -> type[FrameSource] | None:
    """The reader for a shard format, or None if there is none."""
    if fmt in BUILTIN_FORMATS:
        importlib.import_module(f"bodyx_eval.readers.{fmt}")
    return READERS.get(fmt) if fmt in READERS else None


def reader_formats() -> list[str]:
    """Every format with a reader (the built-ins imported, so that all are listed)."""
    for fmt in BUILTIN_FORMATS:
        get_frame_source(fmt)
    return sorted(READERS.names())


__all__ = ["BUILTIN_FORMATS", "READERS", "FrameSource", "decode_image", "get_frame_source", "reader_formats"]
