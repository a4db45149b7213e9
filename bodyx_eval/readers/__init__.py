"""Shard readers, one module per format, mirroring `generate/writers/`.

A reader is a `FrameSource` registered under the manifest's shard `format`. Built-in
formats live here as `bodyx_eval/readers/<format>.py` and are imported the first time a
shard of that format is met (MCAP's dependencies are not loaded for a Parquet dataset).
"""
from __future__ import annotations

import importlib

from bodyx_eval.readers.base import FrameSource, decode_image

FRAME_SOURCES: dict[str, type[FrameSource]] = {}


def register_frame_source(cls: type[FrameSource]) -> type[FrameSource]:
    """Class decorator: make `cls` the reader of shards whose manifest `format` is `cls.format`."""
    FRAME_SOURCES[cls.format] = cls
    return cls


def get_frame_source(fmt: str) -> type[FrameSource] | None:
    """The reader for a shard format; imports `bodyx_eval.readers.<fmt>` on first use."""
    if fmt not in FRAME_SOURCES and fmt.isidentifier():
        try:
            importlib.import_module(f"bodyx_eval.readers.{fmt}")
        except ModuleNotFoundError as exc:
            if exc.name != f"bodyx_eval.readers.{fmt}":
                raise
    return FRAME_SOURCES.get(fmt)


__all__ = ["FRAME_SOURCES", "FrameSource", "decode_image", "get_frame_source", "register_frame_source"]
