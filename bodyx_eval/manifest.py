"""The manifest's typed schema now lives in the shared core, `bodyx.schema.manifest`, so
that the generator's `--resume` and the evaluator read a manifest through one set of
rules; this module re-exports it for code that imported it from here."""
from __future__ import annotations

from bodyx.schema.manifest import Manifest, path_problem, record_problems, schema_major, schema_problems

__all__ = ["Manifest", "path_problem", "record_problems", "schema_major", "schema_problems"]
